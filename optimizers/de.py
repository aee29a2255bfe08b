"""Differential evolution: scipy's, vectorised over the batched objective, held to the budget.

scipy runs its own loop, so this is not ask/tell: the budget wrapper stops it from inside with
:class:`~optimizers.base.BudgetExhausted`, and the runner reports the best it recorded. If scipy
converges before the budget is spent, DE restarts from a fresh population.
"""

from __future__ import annotations

import numbers
from typing import Any, ClassVar

import numpy as np
from scipy.optimize import differential_evolution

from .base import BudgetedObjective, Optimizer, Option, check_size
from .registry import register

__all__ = ["DifferentialEvolution"]

STRATEGIES = (
    "best1bin", "best1exp", "rand1bin", "rand1exp", "rand2bin", "rand2exp",
    "randtobest1bin", "randtobest1exp", "currenttobest1bin", "currenttobest1exp",
    "best2bin", "best2exp",
)  # fmt: skip

_MUTATION_ALLOWED = "a number in [0, 2) or a pair (low, high) with 0 <= low <= high < 2"


def _mutation(value: Any) -> float | tuple[float, float]:
    def ok(v: Any) -> bool:
        return isinstance(v, numbers.Real) and not isinstance(v, bool) and 0.0 <= v < 2.0

    if ok(value):
        return float(value)
    if isinstance(value, list | tuple) and len(value) == 2 and all(map(ok, value)):
        low, high = float(value[0]), float(value[1])
        if low <= high:
            return (low, high)
    raise ValueError(_MUTATION_ALLOWED)


@register("de")
class DifferentialEvolution(Optimizer):
    """scipy.optimize.differential_evolution, vectorised, without polishing, restarted if done."""

    description = "differential evolution (scipy), vectorised, restarted while budget remains"
    kind = "population"
    options: ClassVar[dict[str, Option]] = {
        "strategy": Option("best1bin", "scipy's mutation strategy", "str", choices=STRATEGIES),
        "popsize": Option(15, "population = popsize x dim (at least 5)", "int", low=1),
        "mutation": Option(
            (0.5, 1.0),
            "differential weight F, or a dithering range",
            check=_mutation,
            allowed_text=_MUTATION_ALLOWED,
        ),
        "recombination": Option(0.7, "crossover probability CR", "float", low=0.0, high=1.0),
        "tol": Option(
            0.01, "relative convergence tolerance of scipy (then restart)", "float", low=0.0
        ),
        "init": Option(
            "latinhypercube",
            "initial population",
            "str",
            choices=("latinhypercube", "sobol", "halton", "random"),
        ),
    }

    @classmethod
    def check_options(cls, options: dict[str, Any], dim: int, budget: int) -> None:
        size = options["popsize"]
        rows = max(5, size * dim)  # scipy's population
        what = "a population (max(5, popsize x dim) points)"
        check_size(cls.name or cls.__name__, "popsize", size, rows, dim, what)

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        c = self.config

        def batched(x: np.ndarray) -> np.ndarray:
            # scipy hands a vectorised objective an array (dim, S)
            return objective(np.asarray(x, dtype=float).reshape(self.dim, -1).T)

        self.extra = {"restarts": 0, "generations": []}
        while not objective.exhausted:
            result = differential_evolution(
                batched,
                [(-1.0, 1.0)] * self.dim,
                strategy=c["strategy"],
                maxiter=self.budget,  # the budget, not the generation count, ends the run
                popsize=c["popsize"],
                tol=c["tol"],
                mutation=c["mutation"],
                recombination=c["recombination"],
                rng=self.rng,
                polish=False,
                init=c["init"],
                updating="deferred",
                vectorized=True,
            )
            self.extra["generations"].append(int(result.nit))
            if not objective.exhausted:
                self.extra["restarts"] += 1
