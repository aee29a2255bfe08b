"""Gradient optimisers (kind "gradient"): the epigraph of the minimax, solved by SciPy's SLSQP.

A problem's value is the max of smooth pieces (every mount's peak in every scenario) and its
constraints the max of smooth ones (every g of every scenario), so the minimax is the smooth
problem in (x, t) ::

    minimise t  subject to  piece_p(x) <= t  for every p,   g_c(x) <= -margin  for every c,
                            x in [-1, 1]^dim

with the exact jacobians of :meth:`~optimizers.base.BudgetedObjective.value_and_gradient`. The
small ``margin`` keeps the converged point on the feasible side of its active constraints (the
record counts a design as feasible only when every g <= 0, and SLSQP converges onto g = 0 to
within round-off, from either side).

Multi-starts and the restart rule: the first start is the box centre (``first_start="centre"``,
the default) or a uniform point; whenever SLSQP stops, whether it converged, failed or ran out of
iterations, a new start is drawn uniformly from the box with ``self.rng``, until the budget is
spent. A start where a jacobian holds NaN (a derivative the kernel leaves undefined: a rigid-body
mode, a repeated eigenvalue; the centre of the paper's space is a mechanism) is skipped after its
one evaluation: the solver could not leave it. Later NaN entries are replaced by 0 (see
:class:`EpigraphMultiStart`). Every point the solver evaluates goes through the budgeted
objective, so the runner records the best feasible design of all starts, as for every optimiser.
``ipopt`` (optimizers/external/cyipopt_ipopt.py) is the same with Ipopt as the local solver.
"""

from __future__ import annotations

import abc
import math
from collections import Counter
from typing import Any, ClassVar

import numpy as np

from .base import BudgetedObjective, GradientValues, Optimizer, Option
from .registry import register

__all__ = ["SLSQP", "EpigraphMultiStart", "epigraph_constraints"]


class _Cache:
    """One value_and_gradient call per distinct point: SLSQP asks for the constraints and their
    jacobian at the same x separately, and each call costs the budget."""

    def __init__(self, objective: BudgetedObjective) -> None:
        self.objective = objective
        self.key: bytes | None = None
        self.out: GradientValues | None = None
        self.nan_entries = 0

    def at(self, x: np.ndarray) -> GradientValues:
        x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
        key = x.tobytes()
        if key != self.key or self.out is None:
            out = self.objective.value_and_gradient(x[None, :])
            self.key, self.out = key, out
            bad = int(np.count_nonzero(np.isnan(out.pieces_jacobian)))
            bad += int(np.count_nonzero(np.isnan(out.constraint_pieces_jacobian)))
            self.nan_entries += bad
        return self.out


def epigraph_constraints(at: Any, dim: int, ref: float, margin: float) -> tuple[Any, Any]:
    """``ineq(z) >= 0`` and its jacobian for the epigraph variables z = (x, t): t − piece_p/ref
    for every piece and −g_c − margin for every constraint, from ``at(x)`` (a GradientValues of
    one design); NaN jacobian entries become 0. Shared with mount_env.problems.certify.polish."""

    def ineq(z: np.ndarray) -> np.ndarray:
        out = at(z[:dim])
        return np.concatenate([z[dim] - out.pieces[0] / ref, -out.constraint_pieces[0] - margin])

    def ineq_jac(z: np.ndarray) -> np.ndarray:
        out = at(z[:dim])
        dp = np.nan_to_num(out.pieces_jacobian[0], nan=0.0) / ref
        dg = np.nan_to_num(out.constraint_pieces_jacobian[0], nan=0.0)
        top = np.column_stack([-dp, np.ones(len(dp))])
        bottom = np.column_stack([-dg, np.zeros(len(dg))])
        return np.vstack([top, bottom])

    return ineq, ineq_jac


def _unit(dim: int) -> Any:
    """The gradient of t, the last of the dim + 1 epigraph variables."""
    e_t = np.zeros(dim + 1)
    e_t[dim] = 1.0
    return lambda z: e_t


class EpigraphMultiStart(Optimizer):
    """The epigraph of the minimax, solved from start after start until the budget ends.

    Subclasses name the local solver (:meth:`solve`). The pieces are divided by the largest piece
    at each start (at least 1e-12), so that t is of order one like the constraints and the box;
    NaN entries of a jacobian met after the start (a repeated eigenvalue on the way) are replaced
    by 0 and counted in ``extra["nan_jacobian_entries"]``.
    """

    kind = "gradient"
    handles_constraints = True
    options: ClassVar[dict[str, Option]] = {
        "max_iterations": Option(100, "the local solver's iterations per start", "int", low=1),
        "tolerance": Option(
            1e-8,
            "the local solver's tolerance (on t / the start's value)",
            "float",
            low=0.0,
            low_open=True,
        ),
        "margin": Option(
            1e-6,
            "every g must reach <= -margin (g is of order one at its limit)",
            "float",
            low=0.0,
        ),
        "first_start": Option(
            "centre",
            "the first start: the box centre or a uniform point",
            "str",
            choices=("centre", "random"),
        ),
    }

    @abc.abstractmethod
    def solve(
        self,
        fun: Any,
        jac: Any,
        z0: np.ndarray,
        bounds: list[tuple[float, float]],
        ineq: Any,
        ineq_jac: Any,
    ) -> str:
        """Minimise fun(z) subject to ineq(z) >= 0 within bounds from z0; the solver's message."""

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        del env
        cache = _Cache(objective)
        statuses: Counter[str] = Counter()
        self.extra = {"starts": 0, "skipped_starts": 0, "statuses": {}, "nan_jacobian_entries": 0}
        margin, dim = self.config["margin"], self.dim
        first = self.config["first_start"] == "centre"
        bounds = [(-1.0, 1.0)] * dim + [(-math.inf, math.inf)]
        try:
            while True:
                x0 = np.zeros(dim) if first else self.rng.uniform(-1.0, 1.0, dim)
                first = False
                start = cache.at(x0)
                if (
                    np.isnan(start.pieces_jacobian).any()
                    or np.isnan(start.constraint_pieces_jacobian).any()
                ):
                    self.extra["skipped_starts"] += 1
                    continue
                ref = max(float(np.max(np.abs(start.pieces))), 1e-12)
                z0 = np.append(x0, float(start.value[0]) / ref)

                ineq, ineq_jac = epigraph_constraints(cache.at, dim, ref, margin)

                self.extra["starts"] += 1
                message = self.solve(_last, _unit(dim), z0, bounds, ineq, ineq_jac)
                statuses[message] += 1
                self._note(statuses, cache)
        finally:
            self._note(statuses, cache)

    def _note(self, statuses: Counter[str], cache: _Cache) -> None:
        self.extra["statuses"] = dict(sorted(statuses.items()))
        self.extra["nan_jacobian_entries"] = cache.nan_entries


def _last(z: np.ndarray) -> float:
    """t, the epigraph's objective: the last variable."""
    return float(z[-1])


@register("slsqp")
class SLSQP(EpigraphMultiStart):
    """SciPy's SLSQP on the epigraph (see the module docstring), ``maxiter`` and ``ftol`` being
    the options ``max_iterations`` and ``tolerance``."""

    description = "SLSQP on the minimax epigraph with exact gradients, random multi-starts"

    def solve(
        self,
        fun: Any,
        jac: Any,
        z0: np.ndarray,
        bounds: list[tuple[float, float]],
        ineq: Any,
        ineq_jac: Any,
    ) -> str:
        from scipy.optimize import minimize

        result = minimize(
            fun,
            z0,
            jac=jac,
            method="SLSQP",
            bounds=[tuple(b if math.isfinite(b) else None for b in pair) for pair in bounds],
            constraints=[{"type": "ineq", "fun": ineq, "jac": ineq_jac}],
            options={"maxiter": self.config["max_iterations"], "ftol": self.config["tolerance"]},
        )
        return str(result.message)
