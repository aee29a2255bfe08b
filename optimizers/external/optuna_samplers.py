"""optuna's TPE and CMA-ES samplers behind the ask/tell interface, on [-1, 1]^dim.

Each variable is a bounded ``FloatDistribution(-1, 1)``, asked through ``study.ask(space)`` and
told through ``study.tell(trial, value)`` (optuna's ask-and-tell interface), on an in-memory study.
The samplers are optuna's defaults, seeded from ``self.rng`` (``TPESampler(seed=)``,
``CmaEsSampler(seed=)``), so one seed gives one run, and numpy's global generator is not used.

Batches. ``optuna-cmaes`` asks a generation at a time after its one random start-up trial. optuna's
CMA-ES sampler keeps its state in the trials: the first trial of a generation finds the last one
complete, updates the strategy and stores it; the others restore it from there. So the first
generation is asked whole, and each later one as its first trial, then the rest together: asked
whole, the rest would find no stored state yet and rebuild it, drawing from the sampler's
generator again. Either way it is optuna's CMA-ES; this way the run is exactly the one a
sequential optuna loop gives (tested), with batched evaluation. ``optuna-tpe`` asks one trial at
a time (TPE is sequential) unless ``batch_size`` says otherwise; optuna's constant liar then keeps
the trials of a batch apart.

Logging. optuna logs every trial at INFO level on its library logger, ``optuna``; its verbosity is
process-wide state with no per-study switch. It is raised to WARNING only while this module calls
optuna (building the study, ask, tell) and restored afterwards, so the caller's setting stands.
"""

from __future__ import annotations

import abc
import contextlib
import math
from collections.abc import Iterator
from typing import Any, ClassVar

import numpy as np

from ..base import AskTellOptimizer, BudgetedObjective, Option
from ..registry import requires

optuna = requires("optuna")
requires("cmaes")  # the backend of optuna's CmaEsSampler, which optuna imports only when sampling

__all__ = ["OptunaCMAES", "OptunaTPE"]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """optuna at WARNING for the duration of the block (its verbosity is process-wide)."""
    previous = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        yield
    finally:
        optuna.logging.set_verbosity(previous)


def cmaes_popsize(dim: int) -> int:
    """The default population of optuna's CMA-ES (the ``cmaes`` package): 4 + floor(3 ln dim)."""
    return 4 + math.floor(3 * math.log(dim))


class _OptunaSampler(AskTellOptimizer):
    """An optuna sampler on an in-memory study; subclasses build the sampler and size a batch."""

    wraps: ClassVar[tuple[str, ...]] = ("optuna",)
    #: trials asked one at a time before batching (the sampler's random start-up)
    startup_trials: ClassVar[int] = 0

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        seed = int(self.rng.integers(2**32))
        self.extra["optuna_seed"] = seed
        width = len(str(dim - 1))
        self._names = [f"x{i:0{width}d}" for i in range(dim)]
        self._space = {n: optuna.distributions.FloatDistribution(-1.0, 1.0) for n in self._names}
        with _quiet():
            self._study = optuna.create_study(direction="minimize", sampler=self._sampler(seed))
        self._trials: list[Any] = []
        self._asked = 0

    @abc.abstractmethod
    def _sampler(self, seed: int) -> Any:
        """The seeded optuna sampler."""

    @abc.abstractmethod
    def _batch_size(self) -> int:
        """Trials asked together once the start-up trials are done."""

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        with _quiet():
            super().optimize(objective, env=env)

    def ask(self) -> np.ndarray:
        size = 1 if self._asked < self.startup_trials else self._batch_size()
        n = min(size, self.budget - self._asked)
        self._trials = [self._study.ask(self._space) for _ in range(n)]
        self._asked += n
        rows = [[trial.params[name] for name in self._names] for trial in self._trials]
        return np.array(rows, dtype=float).reshape(n, self.dim)

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        for trial, value in zip(self._trials, values, strict=True):
            self._study.tell(trial, float(value))
        self._trials = []

    def stop(self) -> bool:
        return self._asked >= self.budget


class OptunaTPE(_OptunaSampler):
    """optuna's default sampler, TPE (multivariate and with constant liar in optuna 4 and later)."""

    description = "optuna's TPE sampler (its default), through ask/tell"
    kind = "sequential"
    options: ClassVar[dict[str, Option]] = {
        "n_startup_trials": Option(10, "random trials before TPE starts (optuna's)", "int", low=0),
        "batch_size": Option(
            1, "trials asked per batch (constant liar keeps them apart)", "int", low=1
        ),
    }

    def _sampler(self, seed: int) -> Any:
        return optuna.samplers.TPESampler(
            n_startup_trials=self.config["n_startup_trials"], seed=seed
        )

    def _batch_size(self) -> int:
        return self.config["batch_size"]


class OptunaCMAES(_OptunaSampler):
    """optuna's CMA-ES sampler (``cmaes`` backend, no restarts), a generation per batch."""

    description = "optuna's CMA-ES sampler (no restarts), batched by generation"
    kind = "population"
    wraps: ClassVar[tuple[str, ...]] = ("optuna", "cmaes")
    startup_trials = 1  # CmaEsSampler's n_startup_trials: one random trial, then CMA-ES
    options: ClassVar[dict[str, Option]] = {
        "popsize": Option(
            None,
            "population (= batch) size; None is the cmaes default 4 + floor(3 ln dim)",
            "int",
            low=2,
            none_ok=True,
        ),
    }

    @classmethod
    def check_options(cls, options: dict[str, Any], dim: int, budget: int) -> None:
        if dim < 2:
            # optuna's CMA-ES falls back to random sampling on a one-dimensional search space
            raise ValueError(
                f"{cls.name or cls.__name__}: dim={dim} is not allowed; expected dim >= 2 "
                "(optuna's CMA-ES sampler samples at random in one dimension)"
            )

    def _popsize(self) -> int:
        given = self.config["popsize"]
        return cmaes_popsize(self.dim) if given is None else given

    def _sampler(self, seed: int) -> Any:
        return optuna.samplers.CmaEsSampler(
            n_startup_trials=self.startup_trials, popsize=self._popsize(), seed=seed
        )

    def _batch_size(self) -> int:
        popsize = self._popsize()
        after = self._asked - self.startup_trials  # trials asked since the start-up
        if after < popsize:
            return popsize - after  # the first generation, whole
        position = (after - popsize) % popsize
        return 1 if position == 0 else popsize - position  # a generation's first, then the rest
