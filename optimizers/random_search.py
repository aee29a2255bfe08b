"""Random search: the baseline every other method has to beat at the same budget."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy.stats import qmc

from .base import AskTellOptimizer, Option, check_size
from .registry import register

__all__ = ["RandomSearch"]


@register("random")
class RandomSearch(AskTellOptimizer):
    """Uniform points, or a scrambled Sobol' sequence, evaluated ``batch_size`` at a time.

    A batch is never drawn larger than the budget left (for Sobol', than the power of 2 that
    holds it, keeping its balance): the rows beyond it would never be evaluated, and the rows
    that are evaluated are the same as those of the full batch (both generators draw row by row).
    """

    description = "random search: uniform or scrambled Sobol' points in the box"
    kind = "sequential"
    options: ClassVar[dict[str, Option]] = {
        "sampler": Option("uniform", "point generator", "str", choices=("uniform", "sobol")),
        "batch_size": Option(
            64, "points per objective call (a power of 2 suits Sobol')", "int", low=1
        ),
    }

    @classmethod
    def check_options(cls, options: dict[str, Any], dim: int, budget: int) -> None:
        size = options["batch_size"]
        if options["sampler"] == "sobol":
            rows = min(size, _power_of_two_above(budget))
            what = "a batch (min(batch_size, the budget rounded up to a power of 2))"
        else:
            rows, what = min(size, budget), "a batch (min(batch_size, budget))"
        check_size(cls.name or cls.__name__, "batch_size", size, rows, dim, what)

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        self._sobol = (
            qmc.Sobol(dim, scramble=True, rng=rng) if self.config["sampler"] == "sobol" else None
        )
        self._asked = 0

    def ask(self) -> np.ndarray:
        left = max(1, self.budget - self._asked)
        if self._sobol is None:
            n = min(self.config["batch_size"], left)
            points = self.rng.uniform(-1.0, 1.0, (n, self.dim))
        else:
            n = min(self.config["batch_size"], _power_of_two_above(left))
            points = 2.0 * self._sobol.random(n) - 1.0
        self._asked += n
        return points

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        """Nothing to learn: the budget wrapper keeps the best."""


def _power_of_two_above(n: int) -> int:
    """The smallest power of 2 >= n (n >= 1)."""
    return 1 << (n - 1).bit_length()
