"""A (1+1) hill climber, shipped as a third-party optimiser through the entry-point group.

The class is not decorated: the registry of mount-env registers it under its entry-point name
("hill-climb") the first time anyone asks for the list of optimisers.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from optimizers import AskTellOptimizer, Option

__all__ = ["HillClimb"]


class HillClimb(AskTellOptimizer):
    """Gaussian steps from the best point; the step grows on success and shrinks on failure."""

    description = "(1+1) hill climber with a one-fifth success rule (example plugin)"
    kind = "sequential"
    options: ClassVar[dict[str, Option]] = {
        "step": Option(0.2, "initial step size", "float", low=0.0, low_open=True, high=2.0),
    }

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        self.step = self.config["step"]
        self.x: np.ndarray | None = None
        self.fx = math.inf

    def ask(self) -> np.ndarray:
        if self.x is None:
            return self.rng.uniform(-1.0, 1.0, (1, self.dim))
        move = self.step * self.rng.standard_normal(self.dim)
        return np.clip(self.x + move, -1.0, 1.0)[None, :]

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        # One success in five keeps the step: x1.5 on success, x1.5^(-1/4) on failure.
        if values[0] < self.fx:
            self.x, self.fx = X[0].copy(), float(values[0])
            self.step = min(2.0, self.step * 1.5)
        else:
            self.step = max(1e-12, self.step * 1.5**-0.25)
