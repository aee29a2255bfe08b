"""The problem (docs/model.md §12): scenarios + design space + objective + constraints + best known.

A :class:`Problem` is everything an optimiser or an agent needs. Its *value* for a design is the
objective's **worst case over the scenarios** (a list of :class:`~mount_env.engine.EngineSpec`:
speeds, stiffness tolerances, or both), in display units (µm for D, N for P). Its constraints are
g_j(x) <= 0, each scaled to be of order one at its limit, and reduced over the scenarios by their
worst case too (the max of each g_j).

Conventions
-----------
- :meth:`Problem.evaluate` takes **physical** designs (the space's units), one (d,) or a batch
  (B, d); the result is always batched (B = 1 for one design).
- :meth:`Problem.objective_fn` and ``problem(X)`` take **normalised** designs in [-1, 1]^dim (the
  box the optimiser runner works on), mapped with ``space.to_physical``; they return an
  :class:`optimizers.ConstrainedValues` on a constrained problem and the plain values (B,)
  otherwise, so ``optimizers.minimize(name, problem, problem.dim, budget)`` just works.

The penalty
-----------
Unconstrained optimisers minimise ::

    penalized = value + penalty_weight * penalty_scale * sum_j max(0, g_j)

``penalty_scale`` is a reference value of the objective in display units (the suite uses the
median of random designs), ``penalty_weight`` a dimensionless weight (default 1). So one unit of
scaled violation costs about one typical objective value: continuous in the design, equal to the
value on feasible designs and strictly larger on infeasible ones.

The worst case over the scenarios is one batched :func:`~mount_env.response.evaluate` call with
one engine per (design, scenario) row (row ``b * S + s``), never a loop over scenarios.

Gradients
---------
``evaluate(designs, gradient=True)`` adds the smooth pieces of the minimax and their exact
jacobians (the kernel's, in the same call): ``value_pieces`` (B, S × n_mounts), whose max is the
value, ``value_pieces_jacobian`` and ``constraints_jacobian`` (B, S, m, dim), with respect to the
physical variables. :meth:`Problem.value_and_gradient` gives the same on normalised designs for
the gradient optimisers (kind "gradient"), :meth:`Problem.penalized_and_gradient` the gradient of
the penalised value (what :mod:`mount_env.torch_physics` backpropagates).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import DesignSpace, check_designs
from ..engine import EngineSpec, force_key
from ..response import DOFS, Evaluation, evaluate

__all__ = [
    "OBJECTIVES",
    "BestKnown",
    "Constraint",
    "Decoupling",
    "FrequencyBand",
    "Objective",
    "Problem",
    "ProblemEvaluation",
    "StaticDeflection",
    "decoupling",
    "frequency_band",
    "penalized_gradient",
    "static_deflection",
]


# --- objectives --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Objective:
    """An objective: which :class:`Evaluation` field, its display unit and scale (SI × scale)."""

    name: str
    label: str
    unit: str
    scale: float
    field: str
    needs_forces: bool


OBJECTIVES: dict[str, Objective] = {
    "peak_displacement": Objective(
        "peak_displacement", "peak mount displacement D", "µm", 1e6, "peak_m", False
    ),
    "peak_force": Objective(
        "peak_force", "peak transmitted mount force P", "N", 1.0, "peak_force_n", True
    ),
}
"""The objectives a problem may minimise: D (the paper's) and P."""


# --- constraints -------------------------------------------------------------------------------


def _positive(value: Any, what: str) -> float:
    ok = isinstance(value, int | float | np.floating | np.integer) and not isinstance(value, bool)
    if not ok or not math.isfinite(float(value)) or float(value) <= 0.0:
        raise ValueError(f"{what} must be a finite number > 0, got {value!r}")
    return float(value)


NO_EQUILIBRIUM_G = 100.0
"""The static-deflection g of a design without static equilibrium (a rigid-body mode), and the cap
of every static-deflection g: a sag approaching infinity approaches this value, so g stays
continuous (and finite) as a design becomes a mechanism."""


class Constraint:
    """A family of constraint values g (<= 0 feasible), computed from one :class:`Evaluation`.

    Subclasses set ``names`` (one label per g) and implement :meth:`values`.
    """

    names: tuple[str, ...] = ()

    @property
    def count(self) -> int:
        return len(self.names)

    def values(self, evaluation: Evaluation) -> np.ndarray:  # pragma: no cover - abstract
        """g of every row of ``evaluation``, shape (N, count)."""
        raise NotImplementedError

    def jacobian(self, evaluation: Evaluation) -> np.ndarray:  # pragma: no cover - abstract
        """dg/dx of every row, shape (N, count, dim), from an evaluation made with
        ``gradient=True`` (physical design variables; NaN where the kernel leaves it undefined).
        """
        raise NotImplementedError


def _jacobians(evaluation: Evaluation, field: str) -> np.ndarray:
    """The kernel's jacobian of one field, batched; a clear error without ``gradient=True``."""
    jacobians = getattr(evaluation, "jacobians", None)
    if not jacobians or field not in jacobians:
        raise ValueError(
            f"the evaluation has no jacobian of {field!r}: evaluate with gradient=True "
            "(and with_frequencies=True for the modes and the statics)"
        )
    return np.asarray(jacobians[field], dtype=float)


def _take_rows(jac: np.ndarray, index: np.ndarray) -> np.ndarray:
    """jac (N, k, dim) at entry index (N,) of its second axis: (N, dim)."""
    return np.take_along_axis(jac, index[:, None, None], axis=1)[:, 0, :]


@dataclass(frozen=True)
class FrequencyBand(Constraint):
    """All six natural frequencies in [f_lo, f_hi]: g = (f_lo − f_1)/f_lo and (f_6 − f_hi)/f_hi.

    Keeps the mounts soft enough to isolate (f_6 below the excitation) and stiff enough to carry
    the engine (f_1 above the body's modes); a rigid-body mode (f_1 = 0) gives g = 1.
    """

    f_lo_hz: float
    f_hi_hz: float

    def __post_init__(self) -> None:
        lo = _positive(self.f_lo_hz, "frequency_band: f_lo_hz")
        hi = _positive(self.f_hi_hz, "frequency_band: f_hi_hz")
        if not lo < hi:
            raise ValueError(f"frequency_band: f_lo_hz={lo!r} must be < f_hi_hz={hi!r}")
        object.__setattr__(self, "f_lo_hz", lo)
        object.__setattr__(self, "f_hi_hz", hi)

    @property
    def names(self) -> tuple[str, ...]:  # type: ignore[override]
        return (f"f1 >= {self.f_lo_hz:g} Hz", f"f6 <= {self.f_hi_hz:g} Hz")

    def values(self, evaluation: Evaluation) -> np.ndarray:
        f = evaluation.natural_frequencies_hz
        return np.column_stack(
            [(self.f_lo_hz - f[:, 0]) / self.f_lo_hz, (f[:, -1] - self.f_hi_hz) / self.f_hi_hz]
        )

    def jacobian(self, evaluation: Evaluation) -> np.ndarray:
        """−(df_1/dx)/f_lo and (df_6/dx)/f_hi; NaN where the kernel's df is (a repeated f_1 or
        f_6, a rigid-body mode)."""
        df = _jacobians(evaluation, "natural_frequencies_hz")
        return np.stack([-df[:, 0, :] / self.f_lo_hz, df[:, -1, :] / self.f_hi_hz], axis=1)


@dataclass(frozen=True)
class Decoupling(Constraint):
    """Each listed coordinate dominates one mode: g_j = η − max_r E_jr (docs/model.md §11–§12).

    ``dofs`` are names from x, y, z, rx, ry, rz; η in (0, 1].
    """

    eta: float
    dofs: tuple[str, ...]

    def __post_init__(self) -> None:
        eta = _positive(self.eta, "decoupling: eta")
        if eta > 1.0:
            raise ValueError(f"decoupling: eta must be in (0, 1], got {self.eta!r}")
        dofs = (self.dofs,) if isinstance(self.dofs, str) else tuple(self.dofs)
        if not dofs:
            raise ValueError(f"decoupling: dofs must name at least one of {', '.join(DOFS)}")
        for dof in dofs:
            if dof not in DOFS:
                raise ValueError(f"decoupling: unknown dof {dof!r}; allowed: {', '.join(DOFS)}")
        if len(set(dofs)) != len(dofs):
            raise ValueError(f"decoupling: dofs {dofs} lists a coordinate twice")
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "dofs", dofs)

    @property
    def names(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(f"E_{dof} >= {self.eta:g}" for dof in self.dofs)

    def values(self, evaluation: Evaluation) -> np.ndarray:
        energy = evaluation.modal_energy
        rows = [DOFS.index(dof) for dof in self.dofs]
        return self.eta - energy[:, rows, :].max(axis=-1)

    def jacobian(self, evaluation: Evaluation) -> np.ndarray:
        """−dE_jr*/dx for the active mode r* = argmax_r E_jr (the first on a tie, where g has a
        kink and this is one of its one-sided derivatives)."""
        energy = evaluation.modal_energy
        dE = _jacobians(evaluation, "modal_energy")  # (N, 6, 6, dim)
        out = []
        for dof in self.dofs:
            j = DOFS.index(dof)
            r = np.argmax(energy[:, j, :], axis=-1)
            out.append(-_take_rows(dE[:, j], r))
        return np.stack(out, axis=1)


@dataclass(frozen=True)
class StaticDeflection(Constraint):
    """The largest static sag under gravity and the mean force: g = (max_i s_i − s_max)/s_max,
    capped at :data:`NO_EQUILIBRIUM_G`; no static equilibrium gives that cap (violated)."""

    s_max_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "s_max_m", _positive(self.s_max_m, "static_deflection: s_max_m"))

    @property
    def names(self) -> tuple[str, ...]:  # type: ignore[override]
        return (f"sag <= {self.s_max_m * 1e3:g} mm",)

    def values(self, evaluation: Evaluation) -> np.ndarray:
        sag = evaluation.static_deflection_m
        ok = evaluation.static_equilibrium & np.all(np.isfinite(sag), axis=-1)
        worst = np.where(ok, np.max(np.where(ok[:, None], sag, 0.0), axis=-1), np.inf)
        g = np.minimum((worst - self.s_max_m) / self.s_max_m, NO_EQUILIBRIUM_G)
        return g[:, None]

    def jacobian(self, evaluation: Evaluation) -> np.ndarray:
        """(ds_i*/dx)/s_max for the largest sag i*; a ZERO row where g sits at its cap (a sag of
        more than (1 + cap)·s_max, or no static equilibrium): the cap is flat there, and near a
        design without equilibrium the sag grows without bound, so g stays at the cap around it.
        """
        sag = evaluation.static_deflection_m
        ds = _jacobians(evaluation, "static_deflection_m")  # (N, n_mounts, dim)
        ok = evaluation.static_equilibrium & np.all(np.isfinite(sag), axis=-1)
        i = np.argmax(np.where(ok[:, None], sag, 0.0), axis=-1)
        capped = ~ok | (self.values(evaluation)[:, 0] >= NO_EQUILIBRIUM_G)
        row = _take_rows(np.where(ok[:, None, None], ds, 0.0), i) / self.s_max_m
        return np.where(capped[:, None], 0.0, row)[:, None, :]


_PIECES_FIELD = {"peak_m": "mount_peaks_m", "peak_force_n": "mount_force_peaks_n"}
"""The objective's field → the per-mount field whose max over the mounts it is."""


def penalized_gradient(out: Any, n_scenarios: int, weight: float) -> np.ndarray:
    """The gradient (B, dim) of value + weight·Σ_j max(0, max_s g_sj) from a GradientValues
    whose constraint pieces are ordered ``s * m + j`` (see :meth:`Problem.penalized_and_gradient`).
    """
    pieces_jac = np.asarray(out.pieces_jacobian, dtype=float)
    n = pieces_jac.shape[0]
    grad = _take_rows(pieces_jac, np.argmax(np.asarray(out.pieces), axis=1))
    g = np.asarray(out.constraint_pieces, dtype=float)
    if g.shape[1] == 0:
        return grad
    m = g.shape[1] // n_scenarios
    g = g.reshape(n, n_scenarios, m)
    g_jac = np.asarray(out.constraint_pieces_jacobian, dtype=float).reshape(n, n_scenarios, m, -1)
    worst = np.argmax(g, axis=1)  # (n, m): the worst scenario of each constraint
    active = np.take_along_axis(g, worst[:, None, :], axis=1)[:, 0, :] > 0.0
    for j in range(m):
        rows = _take_rows(g_jac[:, :, j, :], worst[:, j])
        grad = grad + np.where(active[:, j, None], weight * rows, 0.0)
    return grad


def frequency_band(f_lo_hz: float, f_hi_hz: float) -> FrequencyBand:
    """Every natural frequency within [f_lo_hz, f_hi_hz]."""
    return FrequencyBand(f_lo_hz, f_hi_hz)


def decoupling(eta: float, dofs: Sequence[str] | str) -> Decoupling:
    """Each coordinate in ``dofs`` has a mode holding at least ``eta`` of its kinetic energy."""
    return Decoupling(eta, tuple(dofs) if not isinstance(dofs, str) else (dofs,))


def static_deflection(s_max_m: float) -> StaticDeflection:
    """No mount sags more than ``s_max_m`` under gravity and the mean force."""
    return StaticDeflection(s_max_m)


# --- best known --------------------------------------------------------------------------------


@dataclass(frozen=True)
class BestKnown:
    """The best known value (display units), its physical design and the command that found it."""

    value: float
    design: tuple[float, ...]
    command: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", float(self.value))
        object.__setattr__(self, "design", tuple(float(v) for v in self.design))
        if not math.isfinite(self.value):
            raise ValueError(f"best_known.value must be finite, got {self.value!r}")
        if not all(math.isfinite(v) for v in self.design):
            raise ValueError("best_known.design must hold finite numbers")


# --- the problem -------------------------------------------------------------------------------


@dataclass(frozen=True)
class ProblemEvaluation:
    """A problem's verdict on B designs (S scenarios, m constraint values).

    ``value`` (B,) is the worst case over the scenarios in display units; ``constraints`` (B, m)
    the worst case (max) of each g; ``feasible`` (B,) all g <= 0; ``penalized`` (B,) the value
    unconstrained optimisers minimise. ``per_scenario_value`` (B, S) and
    ``per_scenario_constraints`` (B, S, m) are the detail; ``evaluation`` the raw
    :class:`Evaluation` of the B·S rows, row ``b * S + s`` for design b in scenario s.
    """

    value: np.ndarray
    constraints: np.ndarray
    feasible: np.ndarray
    penalized: np.ndarray
    per_scenario_value: np.ndarray
    per_scenario_constraints: np.ndarray
    evaluation: Evaluation
    constraint_names: tuple[str, ...] = ()
    value_pieces: np.ndarray | None = None
    """(B, P), P = S × n_mounts, only with ``gradient=True``: every scenario's every mount peak in
    display units, piece ``s * n_mounts + i``; ``value_pieces.max(1)`` is ``value`` bit for bit."""
    value_pieces_jacobian: np.ndarray | None = None
    """(B, P, dim): d value_pieces / d physical design (NaN where the kernel leaves it
    undefined)."""
    constraints_jacobian: np.ndarray | None = None
    """(B, S, m, dim): d per_scenario_constraints / d physical design (each constraint's
    ``jacobian`` says what it does at its kinks and caps)."""


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or not name.strip() or name != name.strip():
        raise ValueError(
            f"Problem.name must be a non-empty string without edge spaces, got {name!r}"
        )
    return name


@dataclass(frozen=True)
class Problem:
    """One design problem (see the module docstring for conventions and the penalty).

    ``scenarios`` are the engines the design must work in; they must share the crank geometry
    (:data:`~mount_env.engine.FORCE_SHAPE_FIELDS`), so that one batch evaluates them all, and the
    space's number of cylinders. ``penalty_scale`` (display units) is required when there are
    constraints.
    """

    name: str
    space: DesignSpace
    scenarios: tuple[EngineSpec, ...]
    objective: str = "peak_displacement"
    constraints: tuple[Constraint, ...] = ()
    penalty_weight: float = 1.0
    penalty_scale: float | None = None
    best_known: BestKnown | None = None
    description: str = ""
    scenario_labels: tuple[str, ...] | None = None
    """An optional label per scenario (e.g. "idle", "2000 rpm, tolerance draw 3")."""
    seed: int | None = None
    """The seed the stiffness tolerances were drawn from, when there are any."""

    def __post_init__(self) -> None:
        _check_name(self.name)
        where = f"problem {self.name!r}"
        if not isinstance(self.space, DesignSpace):
            raise ValueError(
                f"{where}: space must be a DesignSpace, got {type(self.space).__name__}"
            )
        if isinstance(self.scenarios, EngineSpec):
            object.__setattr__(self, "scenarios", (self.scenarios,))
        scenarios = tuple(self.scenarios)
        if not scenarios:
            raise ValueError(f"{where}: scenarios is empty; give at least one EngineSpec")
        for i, engine in enumerate(scenarios):
            if not isinstance(engine, EngineSpec):
                raise ValueError(
                    f"{where}: scenarios[{i}] must be an EngineSpec, got {type(engine).__name__}"
                )
            if engine.n_cylinders != self.space.n_cylinders:
                raise ValueError(
                    f"{where}: scenarios[{i}] has n_cylinders={engine.n_cylinders} but the space "
                    f"has n_cylinders={self.space.n_cylinders} (one lead angle per crank throw)"
                )
            factors = getattr(engine, "mount_stiffness_factors", None)
            if factors is not None and len(factors) != self.space.n_mounts:
                raise ValueError(
                    f"{where}: scenarios[{i}].mount_stiffness_factors has {len(factors)} mounts, "
                    f"the space has n_mounts={self.space.n_mounts}"
                )
            if force_key(engine) != force_key(scenarios[0]):
                raise ValueError(
                    f"{where}: scenarios[{i}] has another crank geometry than scenarios[0] "
                    "(the force-shape fields differ), so they cannot share one batch; "
                    "scenarios may differ in speed, masses, pressure, mounts and damping only"
                )
        object.__setattr__(self, "scenarios", scenarios)
        if self.objective not in OBJECTIVES:
            raise ValueError(
                f"{where}: objective {self.objective!r} is unknown; "
                f"allowed: {', '.join(OBJECTIVES)}"
            )
        constraints = tuple(self.constraints)
        for i, c in enumerate(constraints):
            if not isinstance(c, Constraint):
                raise ValueError(
                    f"{where}: constraints[{i}] must be a constraint (frequency_band, decoupling, "
                    f"static_deflection), got {type(c).__name__}"
                )
        object.__setattr__(self, "constraints", constraints)
        _positive(self.penalty_weight, f"{where}: penalty_weight")
        if self.penalty_scale is not None:
            _positive(self.penalty_scale, f"{where}: penalty_scale")
        elif constraints:
            raise ValueError(
                f"{where}: penalty_scale (a typical objective value, in "
                f"{OBJECTIVES[self.objective].unit}) is required with constraints"
            )
        if self.best_known is not None:
            if not isinstance(self.best_known, BestKnown):
                raise ValueError(f"{where}: best_known must be a BestKnown or None")
            if len(self.best_known.design) != self.space.dim:
                raise ValueError(
                    f"{where}: best_known.design has {len(self.best_known.design)} values, the "
                    f"space has dim={self.space.dim}"
                )
        if self.scenario_labels is not None and len(self.scenario_labels) != len(scenarios):
            raise ValueError(
                f"{where}: scenario_labels has {len(self.scenario_labels)} labels for "
                f"{len(scenarios)} scenarios"
            )

    # --- what it is -------------------------------------------------------------------------

    @property
    def dim(self) -> int:
        return self.space.dim

    @property
    def objective_info(self) -> Objective:
        return OBJECTIVES[self.objective]

    @property
    def unit(self) -> str:
        """The display unit of the value ("µm" for D, "N" for P)."""
        return self.objective_info.unit

    @property
    def scale(self) -> float:
        """Display value = SI value × scale (1e6 for D in µm, 1 for P in N)."""
        return self.objective_info.scale

    @property
    def value_label(self) -> str:
        """An axis label: objective name and unit, e.g. "peak mount displacement D (µm)"."""
        return f"{self.objective_info.label} ({self.unit})"

    @property
    def constraint_names(self) -> tuple[str, ...]:
        return tuple(name for c in self.constraints for name in c.names)

    @property
    def n_constraints(self) -> int:
        return len(self.constraint_names)

    # --- evaluation -------------------------------------------------------------------------

    def evaluate(
        self,
        designs: np.ndarray,
        backend: str | None = None,
        *,
        scenarios: Sequence[Sequence[EngineSpec]] | None = None,
        with_frequencies: bool | None = None,
        gradient: bool = False,
    ) -> ProblemEvaluation:
        """Value, constraints, feasibility and penalised value of physical designs (d,) or (B, d).

        One batched :func:`evaluate` call over every (design, scenario) pair (row ``b * S + s``).
        ``scenarios`` may give each design its own S engines instead of the problem's (the
        randomized environments draw them); ``with_frequencies`` (default: only when there are
        constraints) also computes the modes, which the environments report. ``gradient=True``
        also fills ``value_pieces`` and the jacobians (physical variables) from the kernel's
        exact derivatives, in the same call; without it nothing else changes.
        """
        if not isinstance(gradient, bool | np.bool_):
            raise ValueError(f"gradient must be True or False, got {gradient!r}")
        gradient = bool(gradient)
        try:
            shape = np.shape(designs)
        except ValueError:  # ragged: check_designs below says so
            shape = (self.dim,)
        if len(shape) not in (1, 2) or shape[-1] != self.dim:
            raise ValueError(
                f"problem {self.name!r}: designs must have shape (B, {self.dim}) or "
                f"({self.dim},), got {shape}"
            )
        # The package's one design check: it refuses complex, bool, date and ragged input
        # instead of casting it, and non-finite values.
        X = check_designs(designs, self.dim, name=f"problem {self.name!r}: designs")
        if X.ndim == 1:
            X = X[None, :]
        n, m = X.shape[0], self.n_constraints
        if scenarios is None or n == 0:
            s = len(self.scenarios)
            if s == 1 or n == 0:  # one shared engine: the very call (and bits) of peak_displacement
                # (an empty batch needs an engine for its layout, not one per row)
                rows, engine = X, self.scenarios[0]
            else:
                rows, engine = np.repeat(X, s, axis=0), list(self.scenarios) * n
        else:
            s = len(scenarios[0])
            rows = X if s == 1 else np.repeat(X, s, axis=0)
            engine = [e for per_design in scenarios for e in per_design]
            if engine and all(e is engine[0] for e in engine):
                engine = engine[0]  # one shared engine: the same call as without scenarios
        info = self.objective_info
        # the flag goes to the kernel only when asked for: a value call is the very call of before
        extra = {"gradient": True} if gradient else {}
        ev = evaluate(
            rows,
            engine,
            space=self.space,
            with_frequencies=bool(self.constraints) or bool(with_frequencies),
            with_forces=info.needs_forces,
            backend=backend,
            **extra,
        )
        per_value = (np.asarray(getattr(ev, info.field)) * info.scale).reshape(n, s)
        if m:
            g = np.concatenate([c.values(ev) for c in self.constraints], axis=1)
            per_g = g.reshape(n, s, m)
        else:
            per_g = np.zeros((n, s, 0))
        value = per_value.max(axis=1)
        g_worst = per_g.max(axis=1)
        pieces = self._gradient_fields(ev, n, s) if gradient else {}
        return ProblemEvaluation(
            value=value,
            constraints=g_worst,
            feasible=np.all(g_worst <= 0.0, axis=1),
            penalized=self.penalize(value, g_worst),
            per_scenario_value=per_value,
            per_scenario_constraints=per_g,
            evaluation=ev,
            constraint_names=self.constraint_names,
            **pieces,
        )

    def _gradient_fields(self, ev: Evaluation, n: int, s: int) -> dict[str, np.ndarray]:
        """value_pieces and the jacobians of a ``gradient=True`` evaluation of n designs × s."""
        info, dim, m = self.objective_info, self.dim, self.n_constraints
        field = _PIECES_FIELD[info.field]
        peaks = np.asarray(getattr(ev, field), dtype=float)
        n_mounts = peaks.shape[-1] if peaks.ndim == 2 else self.space.n_mounts
        # × scale commutes with the max (rounding is monotone), so the pieces' max is the value
        pieces = (peaks * info.scale).reshape(n, s * n_mounts)
        if n == 0:
            return {
                "value_pieces": pieces,
                "value_pieces_jacobian": np.zeros((0, s * n_mounts, dim)),
                "constraints_jacobian": np.zeros((0, s, m, dim)),
            }
        jac = _jacobians(ev, field).reshape(n * s, n_mounts, dim) * info.scale
        if m:
            g_jac = np.concatenate([c.jacobian(ev) for c in self.constraints], axis=1)
        else:
            g_jac = np.zeros((n * s, 0, dim))
        return {
            "value_pieces": pieces,
            "value_pieces_jacobian": jac.reshape(n, s * n_mounts, dim),
            "constraints_jacobian": g_jac.reshape(n, s, m, dim),
        }

    def value_and_gradient(self, X: np.ndarray) -> Any:
        """Normalised designs (B, dim) → :class:`optimizers.GradientValues`, for gradient methods.

        Values as ``problem(X)`` gives them, plus the pieces (B, P) whose max is the value, every
        scenario's every constraint (B, S·m; piece ``s * m + j``) and their jacobians with
        respect to the NORMALISED variables: the physical jacobians times d(physical)/dX, the
        box's half-widths (× k for the stiffness variables, which map on log k).
        """
        from optimizers import GradientValues

        name = f"problem {self.name!r}: normalised designs X"
        X = np.atleast_2d(check_designs(X, self.dim, name=name))
        V = self.space.to_physical(X)
        r = self.evaluate(V, gradient=True)
        dv = self._physical_derivative(V)  # (B, dim)
        n, s, m = X.shape[0], len(self.scenarios), self.n_constraints
        assert r.value_pieces_jacobian is not None and r.constraints_jacobian is not None
        return GradientValues(
            value=r.value,
            constraints=r.constraints,
            penalized=r.penalized,
            pieces=r.value_pieces,
            pieces_jacobian=r.value_pieces_jacobian * dv[:, None, :],
            constraint_pieces=r.per_scenario_constraints.reshape(n, s * m),
            constraint_pieces_jacobian=(r.constraints_jacobian * dv[:, None, None, :]).reshape(
                n, s * m, self.dim
            ),
        )

    def _physical_derivative(self, V: np.ndarray) -> np.ndarray:
        """d(space.to_physical)/dX at physical designs V (B, dim): the map is diagonal."""
        lo, hi = self.space.lower_array, self.space.upper_array
        log = self.space.log_scale
        half = (hi - lo) / 2.0
        if np.any(log):
            half[log] = (np.log(hi[log]) - np.log(lo[log])) / 2.0
        return np.where(log, V * half, half)

    def penalized_and_gradient(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The penalised value (B,) of normalised designs and its gradient (B, dim) in X.

        penalized = value + weight·scale·Σ_j max(0, max_s g_sj) is piecewise smooth: its gradient
        is that of the active piece (the largest mount peak) plus weight·scale times that of the
        worst scenario's g_j for every violated j (g_j = 0 counts as not violated: the one-sided
        derivative from the feasible side). Ties take the first piece or scenario.
        """
        out = self.value_and_gradient(X)
        return out.penalized, penalized_gradient(
            out, len(self.scenarios), self.penalty_weight * float(self.penalty_scale or 0.0)
        )

    def penalize(self, value: np.ndarray, constraints: np.ndarray) -> np.ndarray:
        """value + penalty_weight · penalty_scale · Σ_j max(0, g_j) (the module docstring)."""
        value = np.asarray(value, dtype=float)
        if not self.constraints:
            return value.copy()
        violation = np.clip(np.asarray(constraints, dtype=float), 0.0, None).sum(axis=-1)
        return value + self.penalty_weight * float(self.penalty_scale) * violation

    def objective_fn(self) -> Callable[[np.ndarray], Any]:
        """A batched objective on NORMALISED designs in [-1, 1]^dim, for ``optimizers.minimize``."""
        return self.__call__

    def __call__(self, X: np.ndarray) -> Any:
        """Normalised designs (B, dim) → ConstrainedValues (constrained) or values (B,).

        ``X`` goes through the check of :meth:`evaluate` (no strings, bools or complex numbers,
        finite), under its own name, before it is mapped to physical designs.
        """
        name = f"problem {self.name!r}: normalised designs X"
        X = check_designs(X, self.dim, name=name)
        result = self.evaluate(self.space.to_physical(np.atleast_2d(X)))
        if not self.constraints:
            return result.value
        from optimizers import ConstrainedValues

        return ConstrainedValues(result.value, result.constraints, result.penalized)

    def random_designs(self, n: int, seed: int = 0) -> np.ndarray:
        """n physical designs uniform in the normalised box (a seeded Generator)."""
        a = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, self.dim))
        return self.space.to_physical(a)
