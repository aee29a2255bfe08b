"""``ipopt``: the epigraph of the minimax (as ``slsqp``) with Ipopt, through cyipopt, as the solver.

The same multi-starts, restart rule, margin and budget accounting as ``slsqp``
(:class:`~optimizers.gradient.EpigraphMultiStart`); each start is one
``cyipopt.minimize_ipopt`` call (its SciPy-style interface) with the exact jacobians, Ipopt's own
quasi-Newton Hessian (``hessian_approximation="limited-memory"``: no second derivatives exist)
and ``max_iter``/``tol`` from the options. cyipopt needs the Ipopt library, so it comes with the
optional extra ``pip install 'mount-env[ipopt]'``; without it ``ipopt`` is absent from
``optimizers.available()`` and naming it says what to install.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..gradient import EpigraphMultiStart
from ..registry import requires

INSTALL = "pip install 'mount-env[ipopt]' (cyipopt needs the Ipopt library, e.g. from conda-forge)"
cyipopt = requires("cyipopt", INSTALL)

__all__ = ["Ipopt"]

#: Ipopt reads a bound of this size or more as no bound.
_INFINITE = 1e20


class Ipopt(EpigraphMultiStart):
    """Ipopt (interior point, limited-memory Hessian) on the minimax epigraph, multi-started."""

    description = (
        "Ipopt (cyipopt) on the minimax epigraph with exact gradients, random multi-starts"
    )
    wraps = ("cyipopt",)

    def solve(
        self,
        fun: Any,
        jac: Any,
        z0: np.ndarray,
        bounds: list[tuple[float, float]],
        ineq: Any,
        ineq_jac: Any,
    ) -> str:
        finite = [tuple(float(np.clip(b, -_INFINITE, _INFINITE)) for b in pair) for pair in bounds]
        result = cyipopt.minimize_ipopt(
            fun,
            z0,
            jac=jac,
            bounds=finite,
            constraints=[{"type": "ineq", "fun": ineq, "jac": ineq_jac}],
            options={
                "max_iter": self.config["max_iterations"],
                "tol": self.config["tolerance"],
                "hessian_approximation": "limited-memory",
                "print_level": 0,
                "sb": "yes",
            },
        )
        return str(result.message)
