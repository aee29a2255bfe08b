"""The pieces every optimiser shares: options, the ask/tell protocol, the budget and the result.

The runner, not the plugin, owns the budget. A plugin only ever sees a :class:`BudgetedObjective`,
which counts every row it evaluates, evaluates only the rows that still fit, and then raises
:class:`BudgetExhausted`. So no plugin can spend more than its budget, whatever it does.

Constraints. An objective may return plain values (unconstrained) or a :class:`ConstrainedValues`
(the objective's value, the constraint values g, feasible when every g <= 0, and the penalised
value that the *problem* defines). Each design is evaluated once, whichever way it is read:

- an optimiser with ``handles_constraints = False`` (the default) sees only the penalised value:
  ``objective(X)`` and ``tell(X, values)``;
- an optimiser with ``handles_constraints = True`` sees the objective's values and the constraint
  values separately: ``objective.constrained(X)`` returns a :class:`ConstrainedValues`, and an
  ask/tell optimiser is told ``tell(X, values, constraints)`` (``constraints`` has shape (n, m),
  with m = 0 on an unconstrained problem).

Whichever the optimiser, the record (and so :class:`RunResult`) keeps the best penalised value,
the best feasible value and design, and the feasibility of every evaluation.
"""

from __future__ import annotations

import abc
import math
import numbers
import random
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

__all__ = [
    "GRADIENT_COST",
    "KINDS",
    "AskTellOptimizer",
    "BudgetExhausted",
    "BudgetedObjective",
    "ConstrainedValues",
    "GradientValues",
    "Optimizer",
    "Option",
    "RunResult",
]

#: The kinds an optimiser may declare: population (batched ask/tell), sequential, rl, and
#: gradient (needs :meth:`BudgetedObjective.value_and_gradient`, which only an objective with a
#: ``value_and_gradient`` method, such as a :class:`~mount_env.problems.Problem`, offers).
KINDS = ("population", "sequential", "rl", "gradient")

#: What one value-and-gradient evaluation of one design costs, in value evaluations of the budget:
#: the larger measured cost ratio of benchmarks/bench_eval.py (gradient_over_value_time_ratio_*:
#: ×3.3 on paper, ×2.8 on i4-car, benchmarks/last_run.json), rounded up.
GRADIENT_COST = 4

#: Points may stray this far outside [-1, 1] (round-off) before the budget wrapper rejects them.
BOX_TOLERANCE = 1e-9


class BudgetExhausted(Exception):
    """Raised by the budget wrapper once the budget is spent; the runner catches it."""


def _spending_counter(budget: int) -> Callable[..., int]:
    """``charge(n)``: add n evaluations and return the total (``charge(0)`` reads it;
    ``charge(n, check=True)`` only checks that n more would fit).

    The count lives in this closure, not in an attribute, so that a plugin cannot reset or lower
    it; more than ``budget`` in all is a RuntimeError.
    """
    spent = 0

    def charge(n: int, check: bool = False) -> int:
        nonlocal spent
        if n < 0 or spent + n > budget:
            raise RuntimeError(
                f"the optimiser tampered with the budget: {spent + n} evaluations asked for, "
                f"the budget is {budget}"
            )
        if not check:
            spent += n
        return spent

    return charge


@contextmanager
def global_random_kept() -> Iterator[None]:
    """Put Python's and numpy's legacy global random states back as they were on leaving.

    Importing some libraries draws from them (nevergrad draws constants at import, SB3's import
    seeds or draws from ``random``); the plugins import those libraries lazily, inside a user's
    run, where nothing may move the user's global random state.
    """
    saved = random.getstate(), np.random.get_state()  # noqa: NPY002  (saving it is the point)
    try:
        yield
    finally:
        random.setstate(saved[0])
        np.random.set_state(saved[1])  # noqa: NPY002


# ---------------------------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------------------------


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _fmt(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class Option:
    """One option an optimiser accepts: its default, its type and its allowed range.

    ``kind`` is one of "int", "float", "str", "bool", "ints" (a sequence of positive integers,
    e.g. hidden-layer sizes). ``check`` replaces the built-in validation for odd shapes; it takes
    the value and returns the normalised value, or raises ValueError with a description of what
    is allowed; ``allowed_text`` then says the same in words, for :meth:`allowed` (the catalogue
    and the error messages).
    """

    default: Any
    doc: str = ""
    kind: str = "float"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[Any, ...] | None = None
    none_ok: bool = False
    check: Callable[[Any], Any] | None = None
    allowed_text: str = ""

    def allowed(self) -> str:
        """A human description of the allowed values, used in error messages and the catalogue."""
        if self.allowed_text:
            text = self.allowed_text
        elif self.choices is not None:
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        else:
            noun = {
                "int": "an integer",
                "float": "a finite number",
                "str": "a string",
                "bool": "True or False",
                "ints": "a sequence of positive integers",
            }[self.kind]
            if self.low is not None and self.high is not None:
                lb = "(" if self.low_open else "["
                rb = ")" if self.high_open else "]"
                text = f"{noun} in {lb}{_fmt(self.low)}, {_fmt(self.high)}{rb}"
            elif self.low is not None:
                text = f"{noun} {'>' if self.low_open else '>='} {_fmt(self.low)}"
            elif self.high is not None:
                text = f"{noun} {'<' if self.high_open else '<='} {_fmt(self.high)}"
            else:
                text = noun
        return text + (" or None" if self.none_ok else "")

    def validate(self, value: Any) -> Any:
        """Return the normalised value, or raise ValueError(what is allowed)."""
        if value is None and self.none_ok:
            return None
        if self.check is not None:
            return self.check(value)
        bad = ValueError(self.allowed())
        if self.kind == "int":
            if not _is_int(value):
                raise bad
            value = int(value)
        elif self.kind == "float":
            if not _is_real(value) or not math.isfinite(float(value)):
                raise bad
            value = float(value)
        elif self.kind == "str":
            if not isinstance(value, str):
                raise bad
        elif self.kind == "bool":
            if not isinstance(value, bool | np.bool_):
                raise bad
            value = bool(value)
        elif self.kind == "ints":
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise bad
            if not all(_is_int(v) and v >= 1 for v in value):
                raise bad
            return tuple(int(v) for v in value)
        else:  # pragma: no cover - a declaration error, caught by the registry tests
            raise TypeError(f"unknown option kind {self.kind!r}")
        if self.choices is not None and value not in self.choices:
            raise bad
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            raise bad
        if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
            raise bad
        return value


def option_error(owner: str, name: str, value: Any, allowed: str) -> ValueError:
    """The one wording of a bad option: who, which option, which value, what is allowed."""
    return ValueError(f"{owner}: option {name!r}={value!r} is not allowed; expected {allowed}")


#: The most numbers one array of points an optimiser builds may hold: 2**26 float64, 512 MiB
#: (7.4 million designs of the paper's nine variables). It bounds the size options (batch,
#: population, colony), which would otherwise die in a MemoryError, or first swap the machine,
#: for sizes nobody can evaluate in one call. A fixed limit, not this machine's free memory, so
#: that an option accepted on one machine is accepted on all (jobs travel to pool workers and
#: Dask clusters).
MAX_POINT_NUMBERS = 2**26


def check_size(owner: str, name: str, value: int, rows: int, dim: int, what: str) -> None:
    """Refuse a size option that makes an array of more than :data:`MAX_POINT_NUMBERS` numbers.

    ``rows`` is the number of points of ``dim`` numbers the option makes the optimiser build in
    one array; ``what`` names that array and how it follows from the option (for the message).
    """
    if rows * dim > MAX_POINT_NUMBERS:
        raise option_error(
            owner,
            name,
            value,
            f"{what} of at most {MAX_POINT_NUMBERS // dim} points at dim={dim} (2**26 numbers, "
            f"512 MiB of float64, in one array); this one would have {rows} points",
        )


# ---------------------------------------------------------------------------------------------
# Constrained values
# ---------------------------------------------------------------------------------------------


class ConstrainedValues(NamedTuple):
    """What a constrained objective returns for n designs.

    ``value`` (n,) is the objective; ``constraints`` (n, m) are the constraint values g, a design
    being feasible when all its g <= 0; ``penalized`` (n,) is the value an unconstrained optimiser
    minimises instead. The problem, not the optimiser, defines the penalty: it should equal
    ``value`` on feasible designs and exceed it on infeasible ones. Any object with these three
    attributes (a problem's evaluation, say) is accepted in its place.
    """

    value: np.ndarray
    constraints: np.ndarray
    penalized: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        """(n,) True where every constraint is <= 0 (always True when m = 0)."""
        return np.all(np.asarray(self.constraints) <= 0.0, axis=1)


class GradientValues(NamedTuple):
    """What a ``value_and_gradient`` objective returns for n designs (normalised variables).

    The first three fields are those of :class:`ConstrainedValues`. A minimax objective is given
    by its smooth pieces: ``value`` is ``pieces.max(1)``, ``pieces`` (n, P) with
    ``pieces_jacobian`` (n, P, dim); ``constraint_pieces`` (n, C) are the smooth constraints (a
    problem's every g of every scenario), each of ``constraints`` being the max of some of them,
    with ``constraint_pieces_jacobian`` (n, C, dim). Jacobians may hold NaN where a derivative is
    undefined (a repeated eigenvalue); values may not.
    """

    value: np.ndarray
    constraints: np.ndarray
    penalized: np.ndarray
    pieces: np.ndarray
    pieces_jacobian: np.ndarray
    constraint_pieces: np.ndarray
    constraint_pieces_jacobian: np.ndarray

    @property
    def feasible(self) -> np.ndarray:
        """(n,) True where every constraint is <= 0."""
        return np.all(np.asarray(self.constraints) <= 0.0, axis=1)


def is_constrained_output(out: Any) -> bool:
    """True for a :class:`ConstrainedValues` or anything shaped like one (duck-typed)."""
    return all(hasattr(out, a) for a in ("value", "constraints", "penalized"))


# ---------------------------------------------------------------------------------------------
# The budgeted objective
# ---------------------------------------------------------------------------------------------


class BudgetedObjective:
    """A batched objective on [-1, 1]^dim that refuses to spend more than ``budget`` evaluations.

    Called with an array (n, dim) it returns n values: the penalised values, which are the plain
    values of an unconstrained objective. :meth:`constrained` evaluates the same way but returns
    the whole :class:`ConstrainedValues` (for optimisers that handle constraints). The wrapped
    ``fn`` returns either n values or a :class:`ConstrainedValues`, with the same number m of
    constraints at every call (a plain array is m = 0). A batch larger than what is left is cut:
    the rows that fit are evaluated and recorded, then :class:`BudgetExhausted` is raised, and so
    is every later call. Every evaluation is recorded in order (penalised value, objective value,
    feasibility), with the best penalised and the best feasible so far.

    ``evaluate(X, fn)`` does the same with another batch function ``fn``; the RL plugins use it to
    run an environment step through the same counter. ``point_dtype`` (an environment's action
    dtype) rounds the points before they are evaluated and recorded, so ``best_x`` is exactly the
    action that was scored.

    On a sequential environment (an RL plugin training on moves, not designs) the runner sets
    ``designs_from_steps``: :class:`~optimizers.runner.BudgetedEnv` then keeps the design each
    step reached (``info["design"]``), and ``best_design`` is that of the best step.
    """

    def __init__(
        self,
        fn: Callable[[np.ndarray], Any],
        dim: int,
        budget: int,
        to_physical: Callable[[np.ndarray], np.ndarray] | None = None,
        point_dtype: Any = None,
        gradient_fn: Callable[[np.ndarray], Any] | None = None,
    ) -> None:
        self._fn = fn
        self._gradient_fn = gradient_fn
        self.dim = dim
        self.budget = budget
        self.to_physical = to_physical
        self.point_dtype = point_dtype
        self._charge = _spending_counter(budget)
        self.stopped = False
        self.failure: Exception | None = None
        self.best_value = math.inf
        self.best_x: np.ndarray | None = None
        self.best_feasible_value = math.inf
        self.best_feasible_x: np.ndarray | None = None
        #: m, the number of constraints; None until the first evaluation fixes it.
        self.n_constraints: int | None = None
        self._values: list[np.ndarray] = []
        self._objective_values: list[np.ndarray] = []
        self._feasible: list[np.ndarray] = []
        self.designs_from_steps = False
        self.best_design: np.ndarray | None = None
        self.to_normalized: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def evaluations(self) -> int:
        """Rows evaluated so far; counted by the objective, so read-only."""
        return self._charge(0)

    @evaluations.setter
    def evaluations(self, value: Any) -> None:
        raise AttributeError(
            f"BudgetedObjective.evaluations is counted by the objective and cannot be set "
            f"(an optimiser tried to set it to {value!r})"
        )

    @property
    def remaining(self) -> int:
        return self.budget - self.evaluations

    @property
    def exhausted(self) -> bool:
        return self.evaluations >= self.budget

    @property
    def feasible_found(self) -> bool:
        return self.best_feasible_x is not None

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """The penalised values of the rows of X (the plain values when unconstrained)."""
        return self.evaluate(X, self._fn)

    def constrained(self, X: np.ndarray) -> ConstrainedValues:
        """The rows of X evaluated once, as value, constraints (n, m) and penalised value."""
        return self.evaluate_constrained(X, self._fn)

    @property
    def has_gradient(self) -> bool:
        """Whether :meth:`value_and_gradient` is available (the runner gave a gradient)."""
        return self._gradient_fn is not None

    def value_and_gradient(self, X: np.ndarray) -> GradientValues:
        """The rows of X with their pieces and jacobians (:class:`GradientValues`).

        Each row costs :data:`GRADIENT_COST` evaluations of the budget and takes that many
        consecutive entries of the record (all with its values), so that the history stays one
        entry per evaluation counted. Rows that do not fit whole are not evaluated: the rows that
        fit are, then :class:`BudgetExhausted` is raised.
        """
        if self._gradient_fn is None:
            raise self._fail(
                ValueError(
                    "this objective has no value_and_gradient: the runner gives one only to "
                    "optimisers of kind 'gradient' on an objective with a value_and_gradient "
                    "method (a mount_env Problem)"
                )
            )
        X = self._check_points(X)
        n, cost = X.shape[0], GRADIENT_COST
        fit = min(n, self.remaining // cost)
        if (fit == 0 and n > 0) or self.remaining <= 0:
            self.stopped = True
            raise BudgetExhausted(
                f"the budget of {self.budget} evaluations is spent ({self.remaining} left, a "
                f"value and gradient costs {cost})"
            )
        rows = X[:fit]
        try:
            self._charge(fit * cost, check=True)
        except RuntimeError as exc:
            raise self._fail(exc) from None
        out = self._gradient_fn(rows.copy())
        checked = self._check_output(out, fit)
        gradient = self._check_gradient(out, checked, fit)
        if fit == 0:  # an empty batch: nothing to record
            return gradient
        repeat = np.repeat
        self._record(
            repeat(rows, cost, axis=0),
            ConstrainedValues(
                repeat(checked.value, cost),
                repeat(checked.constraints, cost, axis=0),
                repeat(checked.penalized, cost),
            ),
        )
        if fit < n:
            self.stopped = True
            raise BudgetExhausted(
                f"the budget of {self.budget} evaluations is spent "
                f"({n - fit} of {n} points were not evaluated)"
            )
        return gradient

    def _check_gradient(self, out: Any, checked: ConstrainedValues, n: int) -> GradientValues:
        """The pieces and jacobians of a value_and_gradient output, checked and copied."""
        arrays = []
        for name in ("pieces", "constraint_pieces"):
            try:
                a = np.asarray(getattr(out, name), dtype=float)
                jac = np.asarray(getattr(out, f"{name}_jacobian"), dtype=float)
            except (AttributeError, TypeError, ValueError) as exc:
                raise self._fail(
                    ValueError(
                        f"value_and_gradient must return GradientValues with numeric {name} and "
                        f"{name}_jacobian, got {type(out).__name__}: {exc}"
                    )
                ) from None
            if a.ndim != 2 or a.shape[0] != n or jac.shape != (n, a.shape[1], self.dim):
                raise self._fail(
                    ValueError(
                        f"value_and_gradient: {name} must have shape ({n}, k) and "
                        f"{name}_jacobian ({n}, k, {self.dim}); got {a.shape} and {jac.shape}"
                    )
                )
            if not np.all(np.isfinite(a)):
                raise self._fail(ValueError(f"value_and_gradient returned non-finite {name}"))
            arrays += [a.copy(), jac.copy()]
        if arrays[0].shape[1] == 0:
            raise self._fail(ValueError("value_and_gradient returned no pieces (P = 0)"))
        return GradientValues(
            checked.value.copy(), checked.constraints.copy(), checked.penalized.copy(), *arrays
        )

    def _fail(self, exc: Exception) -> Exception:
        # Kept so the runner re-raises it even if a library (scipy) wraps or swallows it.
        self.failure = exc
        return exc

    def _check_points(self, X: Any) -> np.ndarray:
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise self._fail(
                ValueError(f"points must have shape (n, {self.dim}), got an array {X.shape}")
            )
        if not np.all(np.isfinite(X)):
            raise self._fail(ValueError("points must be finite, got NaN or infinity"))
        if np.any(np.abs(X) > 1.0 + BOX_TOLERANCE):
            raise self._fail(
                ValueError(
                    f"points must lie in [-1, 1]^{self.dim}, got |x| up to {np.abs(X).max()}"
                )
            )
        X = np.clip(X, -1.0, 1.0)
        if self.point_dtype is not None:  # record exactly the action the environment sees
            X = X.astype(self.point_dtype).astype(float)
        return X

    def _check_values(self, values: Any, n: int, what: str = "the objective") -> np.ndarray:
        try:
            values = np.asarray(values, dtype=float)
        except (TypeError, ValueError) as exc:
            raise self._fail(ValueError(f"{what} must return {n} numbers, got {values!r}")) from exc
        if values.shape != (n,):
            raise self._fail(
                ValueError(
                    f"{what} must return an array of shape ({n},) for {n} points, "
                    f"got shape {values.shape}"
                )
            )
        bad = ~np.isfinite(values)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise self._fail(
                ValueError(
                    f"{what} returned a non-finite value ({values[i]}) for row {i}; "
                    "values must be finite numbers"
                )
            )
        return values

    def _check_output(self, out: Any, n: int) -> ConstrainedValues:
        """The objective's output for n rows as checked, copied :class:`ConstrainedValues`."""
        if is_constrained_output(out):
            value = self._check_values(out.value, n, "the objective's ConstrainedValues.value")
            penalized = self._check_values(
                out.penalized, n, "the objective's ConstrainedValues.penalized"
            )
            try:
                g = np.asarray(out.constraints, dtype=float)
            except (TypeError, ValueError) as exc:
                raise self._fail(
                    ValueError(
                        "the objective's ConstrainedValues.constraints must be numbers, "
                        f"got {out.constraints!r}"
                    )
                ) from exc
            if g.ndim != 2 or g.shape[0] != n:
                raise self._fail(
                    ValueError(
                        "the objective's ConstrainedValues.constraints must have shape (n, m) = "
                        f"({n}, m) for {n} points, got shape {g.shape}"
                    )
                )
            if not np.all(np.isfinite(g)):
                i, j = (int(k[0]) for k in np.nonzero(~np.isfinite(g)))
                raise self._fail(
                    ValueError(
                        f"the objective returned a non-finite constraint value ({g[i, j]}) for "
                        f"row {i}, constraint {j}; constraint values must be finite numbers"
                    )
                )
            result = ConstrainedValues(value.copy(), g.copy(), penalized.copy())
        else:
            value = self._check_values(out, n).copy()
            result = ConstrainedValues(value, np.empty((n, 0)), value.copy())
        m = result.constraints.shape[1]
        if self.n_constraints is None:
            self.n_constraints = m
        elif m != self.n_constraints:
            raise self._fail(
                ValueError(
                    f"the objective returned {m} constraint(s) per point, but "
                    f"{self.n_constraints} earlier; the number of constraints must not change "
                    "(plain values count as 0)"
                )
            )
        return result

    def evaluate(self, X: Any, fn: Callable[[np.ndarray], Any]) -> np.ndarray:
        """Evaluate the rows of X that fit in the budget with ``fn``; their penalised values.

        The run stops after the rows that fit (see the class docstring).
        """
        return self.evaluate_constrained(X, fn).penalized

    def evaluate_constrained(self, X: Any, fn: Callable[[np.ndarray], Any]) -> ConstrainedValues:
        """As :meth:`evaluate`, returning value, constraints and penalised value of each row."""
        X = self._check_points(X)
        n = X.shape[0]
        if self.remaining <= 0:
            self.stopped = True
            raise BudgetExhausted(f"the budget of {self.budget} evaluations is spent")
        if n == 0:
            m = self.n_constraints or 0
            return ConstrainedValues(np.empty(0), np.empty((0, m)), np.empty(0))
        fit = min(n, self.remaining)
        rows = X[:fit]
        try:
            self._charge(fit, check=True)  # before the objective runs: a tampered budget spends
        except RuntimeError as exc:  # nothing
            raise self._fail(exc) from None
        # copies both ways: the objective can alter neither the record nor the optimiser's state
        out = self._check_output(fn(rows.copy()), fit)
        self._record(rows, out)
        if fit < n:
            self.stopped = True
            raise BudgetExhausted(
                f"the budget of {self.budget} evaluations is spent "
                f"({n - fit} of {n} points were not evaluated)"
            )
        return ConstrainedValues(out.value.copy(), out.constraints.copy(), out.penalized.copy())

    def _record(self, X: np.ndarray, out: ConstrainedValues) -> None:
        values = out.penalized
        feasible = out.feasible
        self._charge(len(values))
        self._values.append(values)
        self._objective_values.append(out.value)
        self._feasible.append(feasible)
        i = int(np.argmin(values))
        if values[i] < self.best_value:
            self.best_value = float(values[i])
            self.best_x = X[i].copy()
        if np.any(feasible):
            masked = np.where(feasible, out.value, np.inf)
            j = int(np.argmin(masked))
            if masked[j] < self.best_feasible_value:
                self.best_feasible_value = float(masked[j])
                self.best_feasible_x = X[j].copy()

    @property
    def values(self) -> np.ndarray:
        """Every penalised value evaluated so far, in order (the plain values if unconstrained)."""
        return np.concatenate(self._values) if self._values else np.empty(0)

    @property
    def objective_values(self) -> np.ndarray:
        """The objective's (unpenalised) value of every evaluation so far, in order."""
        return np.concatenate(self._objective_values) if self._objective_values else np.empty(0)

    @property
    def feasible(self) -> np.ndarray:
        """Whether each evaluation so far was feasible (all constraints <= 0), in order."""
        return np.concatenate(self._feasible) if self._feasible else np.empty(0, dtype=bool)

    def history(self) -> np.ndarray:
        """An (n, 3) array of (index, value, best so far) for every evaluation in order."""
        v = self.values
        return np.column_stack([np.arange(v.size, dtype=float), v, np.minimum.accumulate(v)])


# ---------------------------------------------------------------------------------------------
# Optimisers
# ---------------------------------------------------------------------------------------------


class Optimizer(abc.ABC):
    """An optimiser of a batched objective on [-1, 1]^dim, with declared, validated options.

    Subclasses declare ``description`` (one line), ``kind`` (one of :data:`KINDS`) and
    ``options`` (name -> :class:`Option`); ``name`` is set by :func:`optimizers.register`.
    Every random draw comes from ``self.rng``, so one seed gives one result.

    ``handles_constraints`` says whether the method treats constraints itself. If False (the
    default) it minimises the penalised value the problem defines, ``objective(X)``; if True it
    reads ``objective.constrained(X)`` (value and constraints apart) or, for ask/tell, is told
    ``tell(X, values, constraints)``. On an unconstrained problem both views agree (m = 0).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    kind: ClassVar[str] = "population"
    options: ClassVar[Mapping[str, Option]] = {}
    handles_constraints: ClassVar[bool] = False

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        self.dim = dim
        self.budget = budget
        self.rng = rng
        self.config = self.resolve_options(options, dim=dim, budget=budget)
        self.extra: dict[str, Any] = {}

    @classmethod
    def resolve_options(cls, options: Mapping[str, Any], dim: int, budget: int) -> dict[str, Any]:
        """Defaults updated by ``options``, each validated; unknown names are refused."""
        owner = cls.name or cls.__name__
        unknown = sorted(set(options) - set(cls.options))
        if unknown:
            accepted = ", ".join(sorted(cls.options)) or "none"
            raise ValueError(
                f"{owner}: unknown option(s) {', '.join(map(repr, unknown))}; "
                f"accepted options: {accepted}"
            )
        resolved: dict[str, Any] = {}
        for key, spec in cls.options.items():
            value = options.get(key, spec.default)
            try:
                resolved[key] = spec.validate(value)
            except ValueError as exc:
                raise option_error(owner, key, value, str(exc)) from None
        cls.check_options(resolved, dim=dim, budget=budget)
        return resolved

    @classmethod
    def check_options(cls, options: dict[str, Any], dim: int, budget: int) -> None:
        """Cross-option constraints (raise ValueError via :func:`option_error`); none by default."""
        del options, dim, budget

    @abc.abstractmethod
    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        """Minimise ``objective`` until its budget stops the run (or the method is done).

        ``env`` is the Gymnasium environment when the run came from :func:`optimizers.run`;
        only the RL plugins use it, everyone else sees the objective alone.
        """


class AskTellOptimizer(Optimizer):
    """The ask/tell protocol (pycma's model): ask() proposes rows, tell() receives their values.

    An optimiser with ``handles_constraints = False`` is told ``tell(X, values)`` with the
    penalised values; one with ``handles_constraints = True`` is told
    ``tell(X, values, constraints)``: the objective's values (n,) and the constraint values (n, m),
    feasible where every g <= 0 (m = 0 on an unconstrained problem). Either way each row of X was
    evaluated once.
    """

    #: An optimiser that asks for nothing this many times in a row is stuck; the run fails.
    max_empty_asks: ClassVar[int] = 1000

    @abc.abstractmethod
    def ask(self) -> np.ndarray:
        """The next batch of points, shape (n, dim), inside [-1, 1]^dim."""

    @abc.abstractmethod
    def tell(
        self, X: np.ndarray, values: np.ndarray, constraints: np.ndarray | None = None
    ) -> None:
        """The values of the batch the last ask() returned, in the same order.

        ``constraints`` (n, m) is passed only to an optimiser that ``handles_constraints``, and
        ``values`` are then the objective's own values, not the penalised ones.
        """

    def stop(self) -> bool:
        """True when the method has nothing more to do (the budget aside)."""
        return False

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        empty = 0
        while not self.stop():
            X = np.asarray(self.ask(), dtype=float)
            if self.handles_constraints:
                out = objective.constrained(X)
                values, told = out.value, (out.value, out.constraints)
            else:
                values = objective(X)
                told = (values,)
            empty = empty + 1 if len(values) == 0 else 0
            if empty >= self.max_empty_asks:
                raise RuntimeError(
                    f"{self.name}: asked for no points {empty} times in a row; it is stuck"
                )
            self.tell(X, *told)


# ---------------------------------------------------------------------------------------------
# The result
# ---------------------------------------------------------------------------------------------


def to_jsonable(obj: Any) -> Any:
    """Arrays, numpy scalars and tuples become lists and Python numbers, recursively."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    return obj


def _array_or_none(value: Any) -> np.ndarray | None:
    return None if value is None else np.asarray(value, dtype=float)


@dataclass
class RunResult:
    """What one optimisation run produced.

    ``history`` is an (evaluations, 3) array of (index, value, best so far), one row for every
    evaluation in order, where the value is the penalised value the optimisers compare (the plain
    value on an unconstrained problem). ``best_x`` is normalised; ``best_design`` is physical
    (None without a design space); ``best_value`` is the best penalised value. ``options`` are the
    resolved options, defaults included.

    The constrained view: ``n_constraints`` (m; 0 when unconstrained), ``feasible`` (one bool per
    evaluation: all constraints <= 0), ``objective_values`` (the objective's unpenalised value of
    each evaluation), and the best *feasible* evaluation, ``best_feasible_value``,
    ``best_feasible_x``, ``best_feasible_design``. When no feasible design was seen,
    ``feasible_found`` is False, the value is NaN and the designs are None. On an unconstrained
    problem every design is feasible, so the best feasible is the best.

    Fields left at None when constructing an unconstrained result (``n_constraints == 0``) are
    derived from that meaning; a constrained result must give them all.
    """

    best_x: np.ndarray
    best_design: np.ndarray | None
    best_value: float
    history: np.ndarray
    evaluations: int
    wall_time_s: float
    seed: int
    options: dict[str, Any]
    optimizer: str
    budget: int
    extra: dict[str, Any] = field(default_factory=dict)
    n_constraints: int = 0
    feasible: np.ndarray | None = None
    objective_values: np.ndarray | None = None
    best_feasible_value: float = math.nan
    best_feasible_x: np.ndarray | None = None
    best_feasible_design: np.ndarray | None = None
    feasible_found: bool | None = None

    def __post_init__(self) -> None:
        n = len(self.history)
        if self.n_constraints == 0:  # every design is feasible: the best is the best feasible
            if self.feasible is None:
                self.feasible = np.ones(n, dtype=bool)
            if self.objective_values is None:
                self.objective_values = np.asarray(self.history, dtype=float)[:, 1].copy()
            if self.feasible_found is None:
                self.feasible_found = n > 0
                if n > 0:
                    self.best_feasible_value = float(self.best_value)
                    self.best_feasible_x = self.best_x
                    self.best_feasible_design = self.best_design
        missing = [
            name
            for name in ("feasible", "objective_values", "feasible_found")
            if getattr(self, name) is None
        ]
        if missing:
            raise ValueError(
                f"RunResult with n_constraints={self.n_constraints} needs {', '.join(missing)}"
            )
        self.feasible = np.asarray(self.feasible, dtype=bool)
        self.objective_values = np.asarray(self.objective_values, dtype=float)
        self.feasible_found = bool(self.feasible_found)
        if not self.feasible_found:
            self.best_feasible_value = math.nan

    def feasible_trace(self) -> np.ndarray:
        """The best feasible objective value after each evaluation; NaN before the first one."""
        masked = np.where(self.feasible, self.objective_values, np.inf)
        best = np.minimum.accumulate(masked) if masked.size else masked
        return np.where(np.isinf(best), np.nan, best)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (arrays become lists; no NaN: a missing feasible is None)."""
        return {
            "optimizer": self.optimizer,
            "best_x": to_jsonable(self.best_x),
            "best_design": to_jsonable(self.best_design),
            "best_value": float(self.best_value),
            "history": to_jsonable(self.history),
            "evaluations": int(self.evaluations),
            "budget": int(self.budget),
            "wall_time_s": float(self.wall_time_s),
            "seed": int(self.seed),
            "options": to_jsonable(self.options),
            "extra": to_jsonable(self.extra),
            "n_constraints": int(self.n_constraints),
            "feasible": to_jsonable(self.feasible),
            "objective_values": to_jsonable(self.objective_values),
            "feasible_found": bool(self.feasible_found),
            "best_feasible_value": (
                float(self.best_feasible_value) if self.feasible_found else None
            ),
            "best_feasible_x": to_jsonable(self.best_feasible_x),
            "best_feasible_design": to_jsonable(self.best_feasible_design),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunResult:
        """The inverse of :meth:`to_dict` (arrays come back as numpy arrays).

        A dict written before constraints existed loads as the unconstrained result it was.
        """
        feasible = data.get("feasible")
        best_feasible = data.get("best_feasible_value")
        return cls(
            best_x=np.asarray(data["best_x"], dtype=float),
            best_design=_array_or_none(data.get("best_design")),
            best_value=float(data["best_value"]),
            history=np.asarray(data["history"], dtype=float).reshape(-1, 3),
            evaluations=int(data["evaluations"]),
            wall_time_s=float(data["wall_time_s"]),
            seed=int(data["seed"]),
            options=dict(data["options"]),
            optimizer=str(data["optimizer"]),
            budget=int(data["budget"]),
            extra=dict(data.get("extra", {})),
            n_constraints=int(data.get("n_constraints", 0)),
            feasible=None if feasible is None else np.asarray(feasible, dtype=bool),
            objective_values=_array_or_none(data.get("objective_values")),
            best_feasible_value=math.nan if best_feasible is None else float(best_feasible),
            best_feasible_x=_array_or_none(data.get("best_feasible_x")),
            best_feasible_design=_array_or_none(data.get("best_feasible_design")),
            feasible_found=data.get("feasible_found"),
        )
