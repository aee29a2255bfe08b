"""Random search: the baseline every other method has to beat at the same budget."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy.stats import qmc

from .base import AskTellOptimizer, Option
from .registry import register

__all__ = ["RandomSearch"]


@register("random")
class RandomSearch(AskTellOptimizer):
    """Uniform points, or a scrambled Sobol' sequence, evaluated ``batch_size`` at a time."""

    description = "random search: uniform or scrambled Sobol' points in the box"
    kind = "sequential"
    options: ClassVar[dict[str, Option]] = {
        "sampler": Option("uniform", "point generator", "str", choices=("uniform", "sobol")),
        "batch_size": Option(
            64, "points per objective call (a power of 2 suits Sobol')", "int", low=1
        ),
    }

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        self._sobol = (
            qmc.Sobol(dim, scramble=True, rng=rng) if self.config["sampler"] == "sobol" else None
        )

    def ask(self) -> np.ndarray:
        n = self.config["batch_size"]
        if self._sobol is None:
            return self.rng.uniform(-1.0, 1.0, (n, self.dim))
        return 2.0 * self._sobol.random(n) - 1.0

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        """Nothing to learn: the budget wrapper keeps the best."""
