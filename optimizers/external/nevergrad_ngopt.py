"""nevergrad's NGOpt, its recommended default optimiser, behind the ask/tell interface.

NGOpt chooses an algorithm from the dimension, the budget and ``num_workers`` (CMA-ES, Cobyla,
a meta-model, a portfolio, ...). Four things make it behave like a built-in:

- **The seed.** nevergrad draws from the parametrization's ``numpy.random.RandomState``; left
  unset, nevergrad seeds it from numpy's *global* generator. Here it is seeded from ``self.rng``
  before anything reads it (setting the bounds does).
- **numpy's global generator.** Some of nevergrad's methods still draw from it (the meta-model,
  some DE and portfolio variants; nevergrad issue 966), and its module draws constants from it
  at import. So every call into nevergrad (building, ask, tell) runs with a private global state
  seeded from ``self.rng``, swapped in for the call and out after it, and the import runs with a
  fixed one (and Python's ``random``, which the import also draws from, is put back after it);
  the caller's global state is put back each time, and the objective is evaluated
  under it. One seed then gives one run whatever the caller's global state, which is left as it
  was. (The swap is process-wide for its duration: threads drawing from numpy's global
  generator at the same moment would see it.)
- **numpy 2.4.** nevergrad's meta-model converts a one-element array with ``float``, which
  numpy 2.4 no longer allows; that module is given the old conversion (see ``_scalar``).
- **The budget.** NGOpt is told the budget (it plans with it), and never asked for more points
  than remain. nevergrad runs scipy-style methods (Cobyla, Powell) in a worker thread waiting
  for the next ``tell``; that thread is stopped at the end of the run, however it ends.
- **SciPy's COBYLA warning.** nevergrad calls ``scipy.optimize.minimize(method="COBYLA",
  tol=0)`` (run until the budget, never stop on a tolerance); SciPy's COBYLA (PRIMA) reads
  ``tol=0`` as an invalid RHOEND, replaces it with the smallest valid one (what nevergrad means)
  and warns "COBYLA: Invalid RHOEND" at every run; near the end of a budget nevergrad also asks
  for fewer evaluations than PRIMA's minimum (dim + 2), which PRIMA raises with "COBYLA: Invalid
  MAXFUN". Those two warnings are ignored during a run, nothing else, and the caller's warning
  filters are put back after it. The filter spans the whole run, not each ask/tell: the worker
  thread warns after evaluating its start point, i.e. while the caller's thread may already have
  left the ``tell`` that released it. (Warning filters are process-wide, so other threads'
  warnings of that text are ignored meanwhile too.)

One choice of NGOpt escapes all this: ``ParametrizedMetaModel(CmaFmin2)`` (a few to ten
variables, a few hundred evaluations) runs pycma's ``fmin`` in its worker thread without a seed,
and pycma then seeds numpy's global generator from the clock (nevergrad issue 1572). Those runs
cannot be reproduced; ``extra["ngopt_choice"]`` records what NGOpt chose.

The bounds are nevergrad's own for a box: the mutation step is a sixth of the range (what
``ng.p.Array(lower=, upper=)`` picks; that constructor reads the global generator, so the same
parametrization is built by hand). The search starts at a point drawn from ``self.rng``, as
``cmaes`` does, or at the centre of the box (nevergrad's default) with ``init="centre"``: at small
budgets NGOpt picks Cobyla, which is deterministic, so from the centre every seed would give the
same run.
"""

from __future__ import annotations

import contextlib
import traceback
import warnings
from collections.abc import Iterator
from typing import Any, ClassVar

import numpy as np

from ..base import AskTellOptimizer, BudgetedObjective, Option, global_random_kept
from ..registry import requires

#: The global state nevergrad is imported under: its import draws constants from it.
IMPORT_SEED = 0

#: SciPy's COBYLA warnings about nevergrad's ``tol=0`` and about a last call with fewer evaluations
#: than PRIMA's minimum (a regex matched at the message's start).
COBYLA_RHOEND_WARNING = r"COBYLA: Invalid (RHOEND|MAXFUN)"


def _swap_global_state(state: Any) -> Any:
    """Give numpy's legacy global generator ``state``; return the state it had."""
    previous = np.random.get_state()  # noqa: NPY002  (saving the global state is the point)
    np.random.set_state(state)  # noqa: NPY002
    return previous


def _import_nevergrad() -> Any:
    caller = _swap_global_state(np.random.RandomState(IMPORT_SEED).get_state())
    try:
        with global_random_kept():  # its import also draws from Python's ``random``
            return requires("nevergrad")
    finally:
        _swap_global_state(caller)


ng = _import_nevergrad()


def _scalar(value: Any) -> float:
    """``float`` as numpy before 2.4 had it: a one-element array converts to its element."""
    if isinstance(value, np.ndarray) and value.size == 1:
        return float(value.reshape(-1)[0])
    return float(value)


# nevergrad's meta-model (NGOpt's choice for small dimensions at moderate budgets) scores its
# surrogate with float(model.predict(row)), a one-element array, which numpy 2.4 refuses
# (TypeError); the run would fail. Its module's `float` is given the conversion numpy had.
ng.optimization.metamodel.float = _scalar

__all__ = ["NGOpt"]


@contextlib.contextmanager
def _quiet_cobyla() -> Iterator[None]:
    """Ignore SciPy's two COBYLA argument warnings inside (see the module's docstring)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=COBYLA_RHOEND_WARNING, category=UserWarning)
        yield


def _stop_worker_threads(root: Any) -> None:
    """Stop the worker thread of every recast optimiser reachable from ``root``."""
    base = ng.optimizers.base.Optimizer
    stack, seen = [root], set()
    while stack:
        optimizer = stack.pop()
        if id(optimizer) in seen:
            continue
        seen.add(id(optimizer))
        state = vars(optimizer)  # attributes only: a property could build a sub-optimiser now
        thread = state.get("_messaging_thread")
        if thread is not None:
            thread.stop()
        for value in state.values():  # sub-optimisers sit in attributes, lists or dicts
            if isinstance(value, dict):
                items = list(value.values())
            elif isinstance(value, list | tuple):
                items = list(value)
            else:
                items = [value]
            stack.extend(item for item in items if isinstance(item, base))


class NGOpt(AskTellOptimizer):
    """nevergrad's NGOpt on [-1, 1]^dim, asked ``num_workers`` points at a time."""

    description = "nevergrad's NGOpt (its recommended default), through ask/tell"
    kind = "sequential"  # NGOpt's default is one point at a time; num_workers batches
    wraps: ClassVar[tuple[str, ...]] = ("nevergrad",)
    options: ClassVar[dict[str, Option]] = {
        "num_workers": Option(
            1,
            "points asked per batch (nevergrad's num_workers; NGOpt picks its method with it)",
            "int",
            low=1,
        ),
        "init": Option(
            "random",
            "starting point: drawn from the run's seed, or the centre (nevergrad's default)",
            "str",
            choices=("centre", "random"),
        ),
    }

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        seed, global_seed = (int(v) for v in self.rng.integers(2**32, size=2))
        self._global_state = np.random.RandomState(global_seed).get_state()
        init = np.zeros(dim) if self.config["init"] == "centre" else self.rng.uniform(-1, 1, dim)
        with self._nevergrad_globals():
            parametrization = ng.p.Array(init=init, mutable_sigma=False)
            parametrization.set_mutation(sigma=2.0 / 6.0)  # a sixth of the range, as nevergrad's
            parametrization.random_state = np.random.RandomState(seed)  # before the bounds
            parametrization.set_bounds(-1.0, 1.0)
            self._ng = ng.optimizers.NGOpt(
                parametrization=parametrization,
                budget=budget,
                num_workers=self.config["num_workers"],
            )
        self._pending: list[Any] = []
        self._asked = 0
        self.extra["nevergrad_seed"] = seed

    @contextlib.contextmanager
    def _nevergrad_globals(self) -> Iterator[None]:
        """numpy's global state is this run's private one inside, the caller's outside."""
        caller = _swap_global_state(self._global_state)
        try:
            with _quiet_cobyla():  # ask and tell called directly, outside optimize()
                yield
        finally:
            self._global_state = _swap_global_state(caller)

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        with _quiet_cobyla():  # the whole run: the worker thread warns between tell and ask
            try:
                super().optimize(objective, env=env)
            except Exception as exc:
                # frames in the traceback may hold optimisers whose threads still wait for a tell
                traceback.clear_frames(exc.__traceback__)
                raise
            finally:
                with self._nevergrad_globals():
                    if self._asked:  # what NGOpt chose (it exists once something was asked)
                        self.extra["ngopt_choice"] = str(self._ng.optim.name)
                    _stop_worker_threads(self._ng)

    def ask(self) -> np.ndarray:
        n = min(self.config["num_workers"], self.budget - self._asked)
        with self._nevergrad_globals():
            self._pending = [self._ng.ask() for _ in range(n)]
        self._asked += n
        return np.array([c.value for c in self._pending], dtype=float).reshape(n, self.dim)

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        with self._nevergrad_globals():
            for candidate, value in zip(self._pending, values, strict=True):
                self._ng.tell(candidate, float(value))
        self._pending = []

    def stop(self) -> bool:
        return self._asked >= self.budget
