"""Response of the block: harmonic steady state, peaks, forces, statics, modes, RK45 reference.

The harmonic solver (docs/model.md §5, §10, §11) is the one path every result takes: the kernel of
:mod:`mount_env._kernel`, compiled by :mod:`mount_env._fast` (the "numpy" backend runs the same
source in the interpreter). RK45 integrates the same equation of motion, built from the same force
function and the kernel's stiffness, and exists to check it.

Every public function takes one design (d,) or a batch (B, d), one engine or one engine per design,
and ``space=`` (the :class:`~mount_env.design.DesignSpace` whose layout the designs follow;
default ``DesignSpace.paper(n_cylinders=engine.n_cylinders)``, which is ``PAPER_SPACE`` for the
paper's engine).

What the model resolves, and refuses beyond with a ValueError rather than an inf, a NaN or a
quietly wrong number: engine magnitudes within ``RESOLVED_MAGNITUDE`` (1e-20 to 1e20 SI, checked
by ``EngineSpec``), the mounts' local stiffness within a spread of :data:`STIFFNESS_SPREAD`
(1e12), and natural frequencies whose ω² lie within :data:`RESOLVED_FREQUENCY_SHARE` (1e-13) of
the largest, rigid-body modes apart.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any, NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from . import _kernel
from ._checks import RESOLVED_MAGNITUDE, integer, out_of_range, real_array, real_scalar
from .design import DesignParts, DesignSpace, check_designs
from .engine import PAPER_ENGINE, EngineSpec, cached
from .excitation import (
    combine,
    force_mean,
    force_parts,
    generalized_force,
    half_orders,
    solved_harmonics,
)
from .mounts import kinematic_maps

__all__ = [
    "Evaluation",
    "ModalEnergy",
    "RK45Result",
    "StaticResult",
    "SteadyStateResponse",
    "TorqueRollAxis",
    "evaluate",
    "modal_energy",
    "mount_peaks",
    "natural_frequencies",
    "peak_displacement",
    "peak_force",
    "rigid_body_modes",
    "simulate_rk45",
    "static_deflection",
    "steady_state",
    "torque_roll_axis",
]

GRID = {False: 64, True: 128}
"""Peak-grid points per period of the peak variable: 64 over 360° for whole orders (‖d‖² has order
≤ 12 there), 128 over 720° with a pressure cycle (the same density per revolution)."""
_NEWTON_STEPS = 5
DOFS = ("x", "y", "z", "rx", "ry", "rz")
"""Names of the six coordinates of q, in order."""

EngineArg = EngineSpec | Sequence[EngineSpec]


# Engines and layouts ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Engines:
    """What the solver reads from the engine: one shared engine, or one engine per design.

    Shared values carry a leading axis of 1 and per-design values one of B; both broadcast
    through the same formulas, so a design gets the same bits either way.
    """

    specs: EngineSpec | tuple[EngineSpec, ...]
    first: EngineSpec
    omega: np.ndarray
    """ω, shape (E,)."""
    omega_base: np.ndarray
    """Angular frequency of harmonic 1: ω without a cycle, ω/2 with one, shape (E,)."""
    beta: np.ndarray
    """β_d, shape (E,)."""
    stiffness: np.ndarray
    """Local mount stiffness (k_x, k_y, k_z), shape (E, 3)."""
    mass: np.ndarray
    """M, shape (E, 6, 6)."""
    mass_chol_inv: np.ndarray
    """L⁻¹ with M = L Lᵀ, shape (E, 6, 6)."""
    weight: np.ndarray
    """m g, shape (E, 3)."""
    solved: np.ndarray
    """Positions into ``half_orders`` of the harmonics solved (the others are rounding noise)."""
    multipliers: np.ndarray
    """Their frequencies as integer multiples m_k of ω_base, shape (K,)."""
    forces: tuple
    """(parts, balance, scales, ω² U_b) of the solved harmonics, for :func:`excitation.combine`."""
    tables: tuple[np.ndarray, np.ndarray]
    """The peak grid's cos m_k τ_n and sin m_k τ_n."""
    k_local: dict
    """Per number of mounts, the engine's local stiffness as (E, n_m, 3), built once."""
    factors: np.ndarray | None = None
    """``mount_stiffness_factors`` per engine (E, n_m, 3), ones where an engine has None; None
    when no engine has factors (then nothing is multiplied: the default's bits are untouched)."""

    @property
    def has_cycle(self) -> bool:
        return self.first.has_cycle

    @property
    def n_harmonics(self) -> int:
        return len(self.multipliers)

    @staticmethod
    def rows(value: np.ndarray) -> np.ndarray:
        """A per-engine value as a column (E, 1)."""
        return np.reshape(value, (-1, 1))


def _view(specs: EngineSpec | tuple[EngineSpec, ...], engines: Sequence[EngineSpec]) -> _Engines:
    masses = np.stack([e.mass_matrix for e in engines])
    omega = np.array([e.speed_rad_s for e in engines])
    solved = solved_harmonics(specs)
    multipliers = half_orders(engines[0])[solved] // (1 if engines[0].has_cycle else 2)
    multipliers = multipliers.astype(np.int64)
    multipliers.setflags(write=False)
    return _Engines(
        specs=specs,
        first=engines[0],
        omega=omega,
        omega_base=omega / (2.0 if engines[0].has_cycle else 1.0),
        beta=np.array([e.mount_damping_s for e in engines]),
        stiffness=np.array([e.mount_stiffness_n_m for e in engines]),
        mass=masses,
        mass_chol_inv=np.linalg.inv(np.linalg.cholesky(masses)),
        weight=np.array([np.multiply(e.mass_kg, e.gravity_m_s2) for e in engines]),
        solved=solved,
        multipliers=multipliers,
        forces=_solved_forces(specs, solved),
        tables=_tables(multipliers, engines[0].has_cycle),
        k_local={},
        factors=_stiffness_factors(engines),
    )


def _stiffness_factors(engines: Sequence[EngineSpec]) -> np.ndarray | None:
    """The engines' ``mount_stiffness_factors`` as (E, n_m, 3), or None when none has any."""
    given = [e.mount_stiffness_factors for e in engines]
    present = [f for f in given if f is not None]
    if not present:
        return None
    counts = sorted({len(f) for f in present})
    if len(counts) > 1:
        raise ValueError(
            "engine: mount_stiffness_factors of the engines in one batch must all have the same "
            f"number of mounts, got {counts}"
        )
    ones = np.ones((counts[0], 3))
    return np.stack([ones if f is None else np.asarray(f, dtype=float) for f in given])


def _solved_forces(specs: EngineSpec | tuple[EngineSpec, ...], solved: np.ndarray) -> tuple:
    _, parts, balance, scales, balance_scale = force_parts(specs)
    index = list(solved)
    chosen = np.ascontiguousarray(parts[:, index])
    real, imag = (np.ascontiguousarray(b[:, index]) for b in balance)
    return chosen, (real, imag), scales, balance_scale


def _engines(engine: EngineArg, n: int) -> _Engines:
    if isinstance(engine, EngineSpec):
        return cached(engine, "solver_view", lambda e: _view(e, (e,)))
    specs = tuple(engine)
    if len(specs) != n:
        raise ValueError(
            f"engine: a sequence of engines needs one engine per design ({n}), got {len(specs)}"
        )
    return _view(specs, specs)


def _first_engine(engine: object) -> EngineSpec:
    if isinstance(engine, EngineSpec):
        return engine
    if isinstance(engine, Sequence) and engine and all(isinstance(e, EngineSpec) for e in engine):
        n_cylinders = {e.n_cylinders for e in engine}
        if len(n_cylinders) > 1:
            raise ValueError(
                f"engine: engines in one batch must share n_cylinders, got {sorted(n_cylinders)}"
            )
        return engine[0]
    raise ValueError(
        "engine must be an EngineSpec or a non-empty sequence of EngineSpec (one per design), "
        f"got {type(engine).__name__}"
    )


def _single_engine(engine: object) -> EngineSpec:
    if not isinstance(engine, EngineSpec):
        raise ValueError(f"engine must be an EngineSpec, got {type(engine).__name__}")
    return engine


@cache
def _default_space(n_cylinders: int) -> DesignSpace:
    return DesignSpace.paper(n_cylinders=n_cylinders)


def _layout(engine: EngineSpec, space: DesignSpace | None) -> tuple[DesignSpace, str]:
    """The design space in use, and a sentence on where its length comes from.

    The layout is never read off the design itself: a design of 16 or 28 values for a 3-mount
    space is an error, not a two- or four-mount layout.
    """
    if space is None:
        space, label = _default_space(engine.n_cylinders), "the default paper layout (space=None)"
    elif isinstance(space, DesignSpace):
        if space.n_cylinders != engine.n_cylinders:
            raise ValueError(
                f"space.n_cylinders={space.n_cylinders} must equal "
                f"engine.n_cylinders={engine.n_cylinders} (one lead angle per crank throw)"
            )
        label = "the given space"
    else:
        raise ValueError(f"space must be a DesignSpace or None, got {type(space).__name__}")
    extra = f" + {3 * space.n_mounts} stiffness values" if space.stiffness_variables else ""
    return space, (
        f"; {label} has {space.n_mounts} mounts x 6 values + {engine.n_cylinders} lead angles"
        f"{extra} = {space.dim} values (pass space=DesignSpace.paper(n_mounts=...) or another "
        "DesignSpace for another layout)"
    )


class _Batch(NamedTuple):
    designs: np.ndarray
    """(B, d) finite floats."""
    single: bool
    space: DesignSpace
    parts: DesignParts


def _as_batch(
    designs: np.ndarray, engine: object, space: DesignSpace | None, name: str = "designs"
) -> _Batch:
    """Designs as a finite float batch (B, d) of the space's length, cut into its parts."""
    space, context = _layout(_first_engine(engine), space)
    array = check_designs(designs, space.dim, name=name, context=context)
    batch = np.atleast_2d(array)
    parts = space.split(batch)
    if parts.stiffness_n_m is not None:
        k = parts.stiffness_n_m
        ok = (k > 0.0) & ~out_of_range(k, positive=True)
        if not np.all(ok):
            bad = np.argwhere(~ok)[0]
            variable = space.part_names.stiffness_n_m[int(bad[1]), int(bad[2])]
            low, high = RESOLVED_MAGNITUDE
            raise ValueError(
                f"{name}: design {int(bad[0])}'s {variable} (a mount stiffness) must be "
                f"> 0 N/m and within what the model resolves ({low:g} to {high:g} N/m), got "
                f"{float(k[tuple(bad)])!r}"
            )
    return _Batch(batch, array.ndim == 1, space, parts)


def _local_stiffness(parts: DesignParts, engines: _Engines) -> np.ndarray:
    """k_local per design (B, n_m, 3) from the design, or per engine (E, n_m, 3), times the
    engines' ``mount_stiffness_factors`` when they have any: the one place a stiffness
    tolerance enters the model (K, and C = β_d K through it)."""
    n_mounts = parts.positions_m.shape[-2]
    factors = engines.factors
    if factors is not None and factors.shape[1] != n_mounts:
        raise ValueError(
            f"EngineSpec.mount_stiffness_factors has {factors.shape[1]} triples, but the design "
            f"space has n_mounts={n_mounts}; give one (f_x, f_y, f_z) per mount"
        )
    if parts.stiffness_n_m is not None:
        k_design = parts.stiffness_n_m if factors is None else parts.stiffness_n_m * factors
        _check_spread(k_design, "design")
        return np.ascontiguousarray(k_design)
    k_local = engines.k_local.get(n_mounts)
    if k_local is None:  # checked once per engine (view) and layout, then cached
        shape = (engines.stiffness.shape[0], n_mounts, 3)
        k_local = np.broadcast_to(engines.stiffness[:, None, :], shape)
        if factors is not None:
            k_local = k_local * factors
        _check_spread(k_local, "engine")
        k_local = np.ascontiguousarray(k_local)
        k_local.setflags(write=False)
        engines.k_local[n_mounts] = k_local
    return k_local


def _check_spread(k_local: np.ndarray, what: str) -> None:
    """Refuse local stiffness values (rows, n_m, 3) spread wider than :data:`STIFFNESS_SPREAD`."""
    with np.errstate(over="ignore"):
        ratio = k_local.max(axis=(-1, -2)) / k_local.min(axis=(-1, -2))
    if np.any(ratio > STIFFNESS_SPREAD):
        bad = int(np.flatnonzero(ratio > STIFFNESS_SPREAD)[0])
        where = "the engine" if what == "engine" and len(ratio) == 1 else f"{what} {bad}"
        raise ValueError(
            f"{where}: the mounts' local stiffness values (with mount_stiffness_factors) "
            f"span {k_local[bad].min():.3g} to {k_local[bad].max():.3g} N/m, a ratio of "
            f"{ratio[bad]:.3g}, beyond what the model resolves (at most {STIFFNESS_SPREAD:g})"
        )


# The kernel -------------------------------------------------------------------------------------

BACKENDS = ("auto", "numba", "numpy")


@cache
def _numba_available() -> bool:
    try:
        from . import _fast  # noqa: F401
    except ImportError:
        return False
    return True


_BACKEND_VARIABLE = "MOUNT_ENV_BACKEND"


def _backend_setting() -> str:
    """$MOUNT_ENV_BACKEND, "auto" when unset, read anew on every call.

    ``os.environ.get`` raises and catches two KeyErrors when the variable is unset (the common
    case), about 5 µs of a 50 µs one-design call; the mapping's own store answers without them.
    """
    environ = os.environ
    try:
        raw = environ._data.get(environ.encodekey(_BACKEND_VARIABLE))  # type: ignore[attr-defined]
    except AttributeError:  # not CPython's os._Environ: the public way
        return environ.get(_BACKEND_VARIABLE, "auto")
    return "auto" if raw is None else environ.decodevalue(raw)  # type: ignore[attr-defined]


def _resolve_backend(backend: str | None) -> str:
    """``None`` reads $MOUNT_ENV_BACKEND (default "auto"); "auto" takes numba when it imports.

    "numpy" runs the kernel's own source in the interpreter: the same algorithm, about a
    thousand times slower, for machines without numba and for the tests that compare the two.
    """
    name = _backend_setting() if backend is None else backend
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if name == "auto":
        return "numba" if _numba_available() else "numpy"
    if name == "numba" and not _numba_available():
        raise ValueError("backend='numba' needs the numba package, which does not import here")
    return name


@cache
def _cached_tables(multipliers: tuple[int, ...], grid: int) -> tuple[np.ndarray, np.ndarray]:
    angles = np.outer(multipliers, 2.0 * np.pi * np.arange(grid) / grid)
    return np.cos(angles), np.sin(angles)


def _tables(multipliers: np.ndarray, has_cycle: bool) -> tuple[np.ndarray, np.ndarray]:
    """cos m_k τ_n and sin m_k τ_n, (K, N), on the peak grid τ_n = 2πn/N."""
    return _cached_tables(tuple(int(m) for m in multipliers), GRID[has_cycle])


class _Solution(NamedTuple):
    stiffness: np.ndarray
    """K (B, 6, 6)."""
    peaks: np.ndarray
    """D_i (B, n_m)."""
    force_peaks: np.ndarray | None
    """P_i (B, n_m)."""
    q: np.ndarray | None
    """Q_k (B, H, 6)."""
    d_stiffness: np.ndarray | None = None
    """∂K/∂x (B, dim, 6, 6) (with the gradient)."""
    peaks_jacobian: np.ndarray | None = None
    """dD_i/dx (B, n_m, dim) (with the gradient)."""
    force_peaks_jacobian: np.ndarray | None = None
    """dP_i/dx (B, n_m, dim) (with the gradient and the forces)."""


def _lead_force_derivatives(leads_deg: np.ndarray, forces: tuple) -> np.ndarray:
    """∂F_k/∂α_j per degree, (B, n_leads, K, 6): the derivative of :func:`excitation.combine`,
    whose lead angles enter only through ω² U_b (cos α_j, sin α_j) of the balance parts."""
    _, (real, imag), _, balance_scale = forces
    lead_rad = np.deg2rad(leads_deg)
    n_leads = lead_rad.shape[-1]
    parts = real + 1j * imag  # (2 n_leads, K, 6): the cos rows, then the sin rows
    scale = np.reshape(np.asarray(balance_scale, dtype=float), (-1, 1, 1, 1)) * (np.pi / 180.0)
    out = (
        -np.sin(lead_rad)[..., None, None] * parts[None, :n_leads]
        + np.cos(lead_rad)[..., None, None] * parts[None, n_leads:]
    )
    return np.ascontiguousarray(out * scale)


def _solve(
    batch: _Batch,
    engines: _Engines,
    backend: str,
    *,
    want_forces: bool = False,
    want_q: bool = False,
    want_gradient: bool = False,
) -> _Solution:
    """Run the kernel on a batch; K must be finite and the response too (else a ValueError).

    ``want_gradient`` adds ∂K/∂x and the jacobians of D_i (and P_i) from the same kernel run,
    with respect to the physical design variables of the batch's space."""
    parts = batch.parts
    n_designs, n_mounts = parts.positions_m.shape[:2]
    n_harmonics = engines.n_harmonics
    cos_table, sin_table = engines.tables
    forces = _forces(parts.leads_deg, engines, backend)
    stiffness = np.empty((n_designs, 6, 6))
    peaks = np.empty((n_designs, n_mounts))
    force_peaks = np.empty((n_designs, n_mounts))
    q = np.empty((n_designs if want_q else 0, n_harmonics, 6), dtype=complex)
    gradient: tuple = (None,) * 5  # a value run: the kernel is compiled without the gradient
    if want_gradient:
        dim = batch.space.dim
        factors = engines.factors
        gradient = (
            np.ones((1, n_mounts, 3)) if factors is None else np.ascontiguousarray(factors),
            _lead_force_derivatives(parts.leads_deg, engines.forces),
            np.empty((n_designs, dim, 6, 6)),
            np.empty((n_designs, n_mounts, dim)),
            np.empty((n_designs, n_mounts, dim)),
        )
    args = (
        np.ascontiguousarray(parts.positions_m),
        np.ascontiguousarray(parts.angles_deg),
        _local_stiffness(parts, engines),
        forces,
        engines.multipliers,
        engines.mass,
        engines.omega_base,
        engines.beta,
        cos_table,
        sin_table,
        _NEWTON_STEPS,
        bool(want_forces),
        bool(want_q),
        stiffness,
        peaks,
        force_peaks,
        q,
        *gradient,
    )
    with np.errstate(all="ignore"):  # overflow and singular cases are reported below
        if backend == "numba":
            from . import _fast

            _fast.run(*args)
        else:
            _kernel.design_batch(*args, 1)
    _check_stiffness(stiffness, batch, engines)
    _check_finite(peaks, "peak displacement")
    if want_forces:
        _check_finite(force_peaks, "peak transmitted force")
    if not want_gradient:
        return _Solution(
            stiffness, peaks, force_peaks if want_forces else None, q if want_q else None
        )
    return _Solution(
        stiffness,
        peaks,
        force_peaks if want_forces else None,
        q if want_q else None,
        gradient[2],
        gradient[3],
        gradient[4] if want_forces else None,
    )


def _forces(leads_deg: np.ndarray, engines: _Engines, backend: str) -> np.ndarray:
    """F_k (B, H, 6) of a batch: :func:`excitation.combine`, compiled for the numba backend
    (``_kernel.forces_batch``, the loop the one-design path runs, so that a design's harmonics
    do not depend on the batch it is in); overflow is reported by the caller's checks."""
    parts, (real, imag), scales, balance_scale = engines.forces
    with np.errstate(over="ignore", invalid="ignore"):
        if backend != "numba":
            return combine(np.deg2rad(leads_deg), parts, (real, imag), scales, balance_scale)
        engine_forces = np.einsum("...j,jkc->...kc", scales, parts)  # combine's design-free term
    n_harmonics = real.shape[1]
    forces = np.empty((leads_deg.shape[0], n_harmonics, 6), dtype=complex)
    _compiled().forces_batch(
        np.ascontiguousarray(leads_deg, dtype=float),
        real,
        imag,
        np.ascontiguousarray(np.reshape(balance_scale, -1), dtype=float),
        np.ascontiguousarray(np.reshape(engine_forces, (-1, n_harmonics, 6))),
        forces,
    )
    return forces


def _check_stiffness(stiffness: np.ndarray, batch: _Batch, engines: _Engines) -> None:
    """K must be finite, and a forced response needs a non-singular dynamic stiffness."""
    finite = np.isfinite(stiffness).all(axis=(-1, -2))
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        k_rows = _local_stiffness(batch.parts, engines)
        raise ValueError(
            f"design {bad}: the stiffness matrix K overflows for mount positions "
            f"{batch.parts.positions_m[bad].reshape(-1).tolist()} m with mount stiffness "
            f"{k_rows[min(bad, len(k_rows) - 1)].tolist()} N/m; K = Σ k r² must stay below 1.8e308"
        )
    if np.min(engines.beta * engines.omega) < _RESONANCE_DAMPING:
        _check_resonance(stiffness, engines)


_RESONANCE_DAMPING = 1e-6
"""Below this β_d ω a design can sit so close to an undamped resonance that Z_k is singular."""
_RESONANCE_GAP = 1e-9
"""|ω_n² − (kω)²| + kω β_d ω_n² below this share of (kω)² counts as singular."""


def _check_resonance(stiffness: np.ndarray, engines: _Engines) -> None:
    """Refuse designs whose dynamic stiffness is singular: an (almost) undamped natural
    frequency exactly on a harmonic of the excitation. Near, not on, the answer is large and
    correct."""
    omega_n2 = (2.0 * np.pi * _modes(stiffness, engines)[0]) ** 2  # (B, 6)
    order_w = (engines.multipliers * engines.rows(engines.omega_base))[:, None, :]  # (E, 1, K)
    beta = engines.rows(engines.beta)[:, :, None]
    gap = np.abs(omega_n2[:, :, None] - order_w**2) + order_w * beta * omega_n2[:, :, None]
    singular = gap <= _RESONANCE_GAP * order_w**2
    if singular.any():
        design, mode, order = (int(i) for i in np.argwhere(singular)[0])
        row = min(design, order_w.shape[0] - 1)
        f_n = np.sqrt(omega_n2[design, mode]) / (2 * np.pi)
        f_order = order_w[row, 0, order] / (2 * np.pi)
        m = int(engines.multipliers[order])
        what = f"half order {m}" if engines.has_cycle else f"engine order {m}"
        raise ValueError(
            f"design {design}: natural frequency {f_n:.6g} Hz sits on {what} "
            f"({f_order:.6g} Hz) with mount_damping_s={float(engines.beta[row])!r}: the steady "
            "state is unbounded (singular dynamic stiffness); add damping (mount_damping_s > 0), "
            "change the speed or move the mounts"
        )


def _check_finite(values: np.ndarray, what: str) -> None:
    """No silent NaN or inf: say which design overflowed (or was singular) instead."""
    finite = np.isfinite(values).reshape(values.shape[0], -1).all(axis=-1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(
            f"design {bad}: the {what} is not finite; the engine's forces or the dynamic "
            "stiffness overflow or are singular for this design (check very large speeds, "
            "masses or positions)"
        )


def _orbit_peaks(
    harmonics: np.ndarray, multipliers: np.ndarray | None = None, has_cycle: bool = False
) -> np.ndarray:
    """max over a period of ‖Re Σ_k H_k e^{i m_k τ}‖ for harmonics (..., K, 3) (default
    m_k = 1..K), by the kernel's own peak search."""
    harmonics = np.asarray(harmonics, dtype=complex)
    flat = np.ascontiguousarray(harmonics.reshape(-1, *harmonics.shape[-2:]))
    out = np.empty(flat.shape[0])
    if multipliers is None:
        multipliers = np.arange(1, flat.shape[1] + 1)
    multipliers = np.asarray(multipliers, dtype=np.int64)
    cos_table, sin_table = _tables(multipliers, has_cycle)
    if _resolve_backend(None) == "numba":
        from . import _fast

        _fast.harmonic_peaks(flat, multipliers, cos_table, sin_table, _NEWTON_STEPS, out)
    else:
        with np.errstate(all="ignore"):
            _kernel.harmonic_peaks(flat, multipliers, cos_table, sin_table, _NEWTON_STEPS, out)
    return out.reshape(harmonics.shape[:-2])


# Modes, statics -----------------------------------------------------------------------------------

_RIGID_SPREAD = 1e-7
"""Mounts whose spread off a point (off a line) is below this share of their distance from the
origin (of their extent along the line) count as coincident (collinear): see :func:`_rigid_count`.
A lateral offset ε over a span L leaves a mode of ω² ∝ (ε/L)², which at 1e-7 is at the rounding
level of the other modes' ω² and cannot be told from a free motion."""

_NEAR_RIGID_SPREAD = 1e-4
"""Mounts this close (relative) to one point or one line leave modes that may be too soft to
resolve; such modes are flagged rigid rather than refused (see :func:`_rigid`)."""

_SUSPECT_SHARE = 1e-9
"""Only a design whose lowest ω² is below this share of its largest can be rigid or unresolved,
so only then is the geometry looked at (a cost the common case does not pay)."""

RESOLVED_FREQUENCY_SHARE = 1e-13
"""The smallest ω² of a mode that is not rigid, as a share of the largest, that the symmetric
eigensolver resolves: its absolute error is about ε‖M^-1/2 K M^-T/2‖ = 2.2e-16 ω²_max, so at this
share a frequency is good to about 0.1 %. A wider spread (a mount 1e10 times stiffer than the
others, a mass 1e20 times the inertia) is a ValueError, not a wrong frequency."""

STIFFNESS_SPREAD = 1e12
"""The largest ratio of the mounts' local stiffness values (k_x, k_y, k_z of every mount, times
``mount_stiffness_factors``) the harmonic solve resolves: the dynamic stiffness is then
conditioned to about 1e12 and D is good to about 1e-4 (a mount 1e14 times stiffer than the
others still gives D within 1e-4 of its pinned limit, 1e20 gives a wrong D)."""


def _modes(stiffness: np.ndarray, engines: _Engines) -> tuple[np.ndarray, np.ndarray]:
    """(natural frequencies (B, 6) in Hz, ascending; mode shapes φ (B, 6, 6), columns
    M-orthonormal) from K φ = ω² M φ, solved as the symmetric problem of L⁻¹ K L⁻ᵀ."""
    chol_inv = engines.mass_chol_inv
    with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported just below
        reduced = chol_inv @ stiffness @ np.swapaxes(chol_inv, -1, -2)
        reduced = 0.5 * (reduced + np.swapaxes(reduced, -1, -2))
    _check_finite(reduced, "mass-normalised stiffness M^-1/2 K M^-T/2")
    eigenvalues, vectors = np.linalg.eigh(reduced)
    shapes = np.swapaxes(chol_inv, -1, -2) @ vectors
    return np.sqrt(np.clip(eigenvalues, 0.0, None)) / (2.0 * np.pi), shapes


def _rigid_count(positions: np.ndarray, share: float = _RIGID_SPREAD) -> np.ndarray:
    """How many rigid-body modes each layout (B, n_m, 3) leaves free: 3 (coincident mounts),
    1 (collinear mounts) or 0.

    Why geometry and not the size of ω²: every K_i is positive definite (all local stiffness
    values > 0), so K q = 0 exactly when T_i q = 0 for every mount, i.e. u + θ × r_i = 0: when
    the mounts sit at one point (θ free) or on one line (θ along it). That is independent of the
    stiffness, the mass and the units, so a wide spread of them (a mount 1e9 times stiffer, a
    heavy block) cannot make a soft mode look rigid, as a threshold on ω²/ω²_max did.
    """
    n_designs, n_mounts = positions.shape[:2]
    if n_mounts == 1:
        return np.full(n_designs, 3)
    offsets = positions[:, 1:, :] - positions[:, :1, :]
    spread = np.linalg.svd(offsets, compute_uv=False)  # (B, min(n_m - 1, 3)), descending
    size = np.abs(positions).max(axis=(-1, -2))
    coincident = spread[:, 0] <= share * size
    collinear = spread[:, 1] <= share * spread[:, 0] if spread.shape[1] > 1 else True
    return np.where(coincident, 3, np.where(collinear, 1, 0))


def _rigid(frequencies: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The rigid-body flags (B, 6): the lowest :func:`_rigid_count` modes. The other modes' ω²
    must be resolved (:data:`RESOLVED_FREQUENCY_SHARE` of the largest), else a ValueError."""
    squared = frequencies**2
    if not np.any(squared[:, 0] <= _SUSPECT_SHARE * squared[:, -1]):
        return np.zeros(frequencies.shape, dtype=bool)  # the common case, without the geometry
    count = _rigid_count(positions)
    first_free = np.take_along_axis(squared, np.minimum(count, 5)[:, None], axis=-1)[:, 0]
    unresolved = first_free < RESOLVED_FREQUENCY_SHARE * squared[:, -1]
    if unresolved.any():
        # Mounts within _NEAR_RIGID_SPREAD of a point or a line leave modes too soft to resolve
        # (ω² ∝ (offset/span)²): those are free motions to the model's resolution, so flagged
        # rigid, not refused. A design inside the box may sit there; only a wide spread of
        # stiffness or mass, on a layout that is not near-degenerate, is refused.
        below = np.sum(squared < RESOLVED_FREQUENCY_SHARE * squared[:, -1:], axis=-1)
        near = _rigid_count(positions, _NEAR_RIGID_SPREAD)
        soft = unresolved & (below <= near)
        count = np.where(soft, below, count)
        unresolved &= ~soft
    if unresolved.any():
        bad = int(np.flatnonzero(unresolved)[0])
        raise ValueError(
            f"design {bad}: its natural frequencies span {frequencies[bad, 0]:.3g} to "
            f"{frequencies[bad, -1]:.3g} Hz, beyond what the model resolves: the smallest "
            f"non-rigid ω² must be at least {RESOLVED_FREQUENCY_SHARE:g} of the largest (the "
            "mounts' stiffness, the mass and inertia or the mount positions differ by too many "
            "orders of magnitude)"
        )
    return np.arange(6) < count[:, None]


def _energy(shapes: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """E_jr = φ_jr (M φ_r)_j / (φ_rᵀ M φ_r), (B, 6, 6): each column sums to 1."""
    weighted = mass @ shapes
    return shapes * weighted / np.einsum("...jr,...jr->...r", shapes, weighted)[..., None, :]


def _statics(
    stiffness: np.ndarray, rigid: np.ndarray, parts: DesignParts, engines: _Engines
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s_i (B, n_m), q_s (B, 6), equilibrium (B,)) for K q_s = [m g; 0] + F_0.

    A K with a rigid-body mode (see :func:`rigid_body_modes`) has no static equilibrium: its
    row is NaN and ``equilibrium`` False, never an inf or a silent NaN.
    """
    n_designs = stiffness.shape[0]
    load = np.zeros((engines.weight.shape[0], 6))
    load[:, :3] = engines.weight
    load = np.broadcast_to(load + force_mean(engines.specs), (n_designs, 6))
    equilibrium = ~rigid.any(axis=-1)
    q_s = np.full((n_designs, 6), np.nan)
    if equilibrium.any():
        q_s[equilibrium] = np.linalg.solve(stiffness[equilibrium], load[equilibrium][..., None])[
            ..., 0
        ]
    with np.errstate(over="ignore", invalid="ignore"):  # reported just below
        deflection = np.linalg.norm(
            kinematic_maps(parts.positions_m) @ q_s[:, None, :, None], axis=-2
        )[..., 0]
    finite = np.isfinite(deflection).all(axis=-1) & np.isfinite(q_s).all(axis=-1)
    if not np.all(finite | ~equilibrium):
        bad = int(np.flatnonzero(~finite & equilibrium)[0])
        raise ValueError(
            f"design {bad}: the static deflection under gravity and the mean force is not "
            "finite (it overflows); the engine's weight, mean force or mount stiffness is beyond "
            "what the model resolves for this design"
        )
    return deflection, q_s, equilibrium


REPEATED_EIGENVALUE_GAP = 1e-6
"""Modes whose ω² lies within this share of the largest ω² of another mode's count as repeated
for the modal energy's derivative: its eigenvector derivative φ_s φ_sᵀ ∂K φ_r / (ω_r² − ω_s²)
does not exist at a repeated eigenvalue (the eigenvectors are not unique there) and near one it
grows like the inverse gap, so those modes' share derivatives are NaN, not a large wrong number."""

REPEATED_FREQUENCY_GAP = 1e-8
"""The same for the frequencies' derivatives φ_rᵀ ∂K φ_r: closer than this the two ω² are equal
to the eigensolver's rounding, the sorted frequencies have a kink and the derivative is NaN."""


def _left(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A_b X_bv for a (B, 6, 6) and x (B, dim, 6, 6), as B products of 6 × 6·dim (a stack of
    B·dim 6 × 6 products costs NumPy several times more)."""
    n, dim = x.shape[:2]
    wide = np.ascontiguousarray(np.swapaxes(x, 1, 2)).reshape(n, 6, dim * 6)
    return np.swapaxes((a @ wide).reshape(n, 6, dim, 6), 1, 2)


def _right(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    """X_bv A_b for x (B, dim, 6, 6) and a (B, 6, 6), as B products of 6·dim × 6."""
    n, dim = x.shape[:2]
    return (x.reshape(n, dim * 6, 6) @ a).reshape(n, dim, 6, 6)


def _modal_jacobians(
    frequencies: np.ndarray,
    shapes: np.ndarray,
    rigid: np.ndarray,
    d_stiffness: np.ndarray,
    mass: np.ndarray,
) -> dict[str, np.ndarray]:
    """d f_r/dx (B, 6, dim) and dE_jr/dx (B, 6, 6, dim) from the kernel's ∂K/∂x (B, dim, 6, 6).

    With M-orthonormal φ and M independent of the design, dω_r² = φ_rᵀ ∂K φ_r and (the modal
    expansion, exact for six coordinates) dφ_r = Σ_{s≠r} φ_s φ_sᵀ ∂K φ_r / (ω_r² − ω_s²). E is
    invariant to the scale of φ_r, so the φ_r component of dφ_r does not matter.
    """
    phi = shapes[:, None]  # (B, 1, 6, 6)
    # G_sr = φ_sᵀ ∂K φ_r (B, dim, 6, 6)
    projected = _left(np.swapaxes(shapes, -1, -2), _right(d_stiffness, shapes))
    omega2 = (2.0 * np.pi * frequencies) ** 2  # (B, 6)
    d_omega2 = np.diagonal(projected, axis1=-2, axis2=-1)  # (B, dim, 6)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_freq = d_omega2 / (8.0 * np.pi**2 * frequencies[:, None, :])
    gap = np.abs(omega2[:, :, None] - omega2[:, None, :])  # (B, 6, 6)
    scale = omega2.max(axis=-1)[:, None, None]
    np.einsum("...ii->...i", gap)[...] = np.inf
    closest = gap.min(axis=-1) / scale[..., 0]  # (B, 6), relative
    bad_freq = rigid | (closest < REPEATED_FREQUENCY_GAP)
    bad_energy = rigid | (closest < REPEATED_EIGENVALUE_GAP)
    d_freq = np.where(bad_freq[:, None, :], np.nan, d_freq)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inverse_gap = 1.0 / (omega2[:, None, :] - omega2[:, :, None])  # [s, r]: 1/(ω_r² − ω_s²)
    # The diagonal, and a repeated pair's inf (its columns are NaN below anyway), contribute 0.
    inverse_gap[~np.isfinite(inverse_gap)] = 0.0
    np.einsum("...ii->...i", inverse_gap)[...] = 0.0
    d_phi = _left(shapes, projected * inverse_gap[:, None])  # (B, dim, 6, 6), column r = dφ_r
    mass_b = np.broadcast_to(mass, shapes.shape)
    weighted = (mass_b @ shapes)[:, None]  # M φ
    # E_jr = φ_jr (M φ_r)_j / φ_rᵀ M φ_r; the denominator is 1 and stays 1 to first order
    # (φ_rᵀ M dφ_r = 0 in the modal expansion).
    d_energy = d_phi * weighted + phi * _left(mass_b, d_phi)
    if bad_energy.any():
        d_energy = np.where(bad_energy[:, None, None, :], np.nan, d_energy)
    return {
        "natural_frequencies_hz": np.moveaxis(d_freq, 1, -1),
        "modal_energy": np.moveaxis(d_energy, 1, -1),
    }


def _static_jacobian(
    q_s: np.ndarray,
    equilibrium: np.ndarray,
    stiffness: np.ndarray,
    d_stiffness: np.ndarray,
    parts: DesignParts,
) -> np.ndarray:
    """ds_i/dx (B, n_m, dim) for s_i = ‖T_i q_s‖, K q_s = load (the load does not depend on the
    design): ∂q_s = −K⁻¹ ∂K q_s, plus T_i's dependence on r_i. NaN rows without equilibrium."""
    positions = parts.positions_m
    n_designs, n_mounts = positions.shape[:2]
    dim = d_stiffness.shape[1]
    out = np.full((n_designs, n_mounts, dim), np.nan)
    rows = np.flatnonzero(equilibrium)
    if rows.size == 0:
        return out
    q = q_s[rows]
    r = positions[rows]  # (b, n, 3)
    rhs = (d_stiffness[rows].reshape(len(rows), dim * 6, 6) @ q[..., None]).reshape(-1, dim, 6)
    d_q = -(np.linalg.inv(stiffness[rows])[:, None] @ rhs[..., None])[..., 0]  # (b, dim, 6)
    maps = kinematic_maps(r)  # T_i (b, n, 3, 6)
    y = (maps @ q[:, None, :, None])[..., 0]  # T_i q_s (b, n, 3)
    size = np.linalg.norm(y, axis=-1)  # (b, n)
    # y_i·T_i dq = (T_iᵀ y_i)·dq: one (b, n, 6) by (b, 6, dim) product
    pulled = (np.swapaxes(maps, -1, -2) @ y[..., None])[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        d_s = (pulled @ np.swapaxes(d_q, 1, 2)) / size[..., None]
        direct = np.cross(y, q[:, None, 3:]) / size[..., None]  # ∂s_i/∂r_i = (y_i × θ)/s_i
    for i in range(n_mounts):
        d_s[:, i, 3 * i : 3 * i + 3] += direct[:, i]
    out[rows] = d_s
    return out


def _roll_angle(shapes: np.ndarray, energy: np.ndarray, axis: np.ndarray) -> tuple:
    """(angle in degrees in [0, 90] between the TRA and the roll mode's rotation, roll mode)."""
    roll = np.argmax(energy[:, 5, :], axis=-1)  # the mode with the largest share in θz
    rotation = np.take_along_axis(shapes[:, 3:, :], roll[:, None, None], axis=-1)[..., 0]
    cosine = np.abs(rotation @ axis) / np.linalg.norm(rotation, axis=-1)
    return np.degrees(np.arccos(np.clip(cosine, 0.0, 1.0))), roll


# Results ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Evaluation:
    """Figures of merit for a batch of designs (lengths in metres, forces in newtons).

    Fields after ``peak_m`` are None when not asked for (``with_frequencies`` gives the modes,
    the modal energy, the statics and the roll-axis angle; ``with_forces`` the force peaks).
    """

    mount_peaks_m: np.ndarray
    """D_i, shape (B, n_mounts)."""
    peak_m: np.ndarray
    """D = max_i D_i, shape (B,)."""
    natural_frequencies_hz: np.ndarray | None
    """Six undamped natural frequencies per design, ascending, shape (B, 6)."""
    rigid_body_modes: np.ndarray | None = None
    """Which of those modes are rigid-body (near-zero) modes of a mechanism, shape (B, 6)."""
    mount_force_peaks_n: np.ndarray | None = None
    """P_i = max_t ‖K_i d_i + C_i ḋ_i‖, shape (B, n_mounts)."""
    peak_force_n: np.ndarray | None = None
    """P = max_i P_i, shape (B,)."""
    modal_energy: np.ndarray | None = None
    """E (B, 6, 6): E[b, j, r] is coordinate j's share of mode r's kinetic energy."""
    static_deflection_m: np.ndarray | None = None
    """s_i = ‖T_i q_s‖ under gravity and the mean force, shape (B, n_mounts); NaN where the
    design has no static equilibrium (``static_equilibrium`` False)."""
    static_equilibrium: np.ndarray | None = None
    """Whether K is non-singular (no rigid-body mode), so that q_s exists, shape (B,)."""
    static_displacement: np.ndarray | None = None
    """q_s, shape (B, 6); NaN rows where there is no equilibrium."""
    roll_axis_angle_deg: np.ndarray | None = None
    """Angle between the torque roll axis and the roll mode's rotation, shape (B,)."""
    jacobians: dict[str, np.ndarray] | None = None
    """With ``evaluate(..., gradient=True)``: for each field F computed among
    ``mount_peaks_m``, ``mount_force_peaks_n``, ``natural_frequencies_hz``, ``modal_energy`` and
    ``static_deflection_m``, ``jacobians["F"]`` of shape (*F.shape, dim) is dF/dx with respect to
    the physical design variables in the space's units (m, deg, N/m). None without the gradient.

    D_i and P_i are differentiated at the peak instant (envelope theorem); where two instants
    tie for the peak the value has a kink and the derivative is one side's. Derivatives are NaN
    where they do not exist: a zero peak; a rigid-body mode's frequency and shares (and every
    s_i when there is no equilibrium); the shares of modes whose ω² lies within
    :data:`REPEATED_EIGENVALUE_GAP` (relative) of another's, and their frequencies when within
    :data:`REPEATED_FREQUENCY_GAP` (a repeated eigenvalue: the sorted frequency has a kink)."""


def _check_flag(value: object, name: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def evaluate(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    with_frequencies: bool = True,
    with_forces: bool = True,
    backend: str | None = None,
    space: DesignSpace | None = None,
    gradient: bool = False,
) -> Evaluation:
    """Evaluate designs in one pass: D, and (optionally) P, modes, E, statics, the TRA angle.

    ``engine`` is one engine for the whole batch or a sequence with one engine per design (they
    must share the fields that shape the force), still evaluated in one pass. ``backend`` is
    "numba" (the compiled kernel), "numpy" (the same kernel interpreted; slow), or "auto"/None
    (numba when it imports, overridable with $MOUNT_ENV_BACKEND). ``space`` fixes the layout
    (default: the paper's 3 mounts for the engine's cylinders); a design of another length is a
    ValueError. ``with_frequencies=False`` and ``with_forces=False`` skip what they name.
    ``gradient=True`` adds :attr:`Evaluation.jacobians`, the exact derivatives of D_i, P_i, the
    frequencies, the modal energy and the static deflection from the same kernel run (the
    values are the same bits as without it).
    """
    with_frequencies = _check_flag(with_frequencies, "with_frequencies")
    with_forces = _check_flag(with_forces, "with_forces")
    gradient = _check_flag(gradient, "gradient")
    if not gradient:
        one = _fast_one(designs, engine, space, backend, with_forces)
        if one is not None:
            return _evaluation(
                one.batch(), one.engines, one.solution, with_frequencies, with_forces
            )
    batch = _as_batch(designs, engine, space)
    return _evaluate_batch(
        batch, engine, with_frequencies, with_forces, _resolve_backend(backend), gradient
    )


def _empty(
    batch: _Batch, with_frequencies: bool, with_forces: bool, gradient: bool = False
) -> Evaluation:
    n_mounts = batch.space.n_mounts
    zeros = np.zeros
    forces = (zeros((0, n_mounts)), zeros(0)) if with_forces else (None, None)
    if not with_frequencies:
        empty = Evaluation(zeros((0, n_mounts)), zeros(0), None, None, *forces)
    else:
        empty = _empty_modal(n_mounts, forces)
    if not gradient:
        return empty
    jacobians = {}
    for name in _JACOBIAN_FIELDS:
        value = getattr(empty, name)
        if value is not None:
            jacobians[name] = zeros((*value.shape, batch.space.dim))
    return dataclasses.replace(empty, jacobians=jacobians)


_JACOBIAN_FIELDS = (
    "mount_peaks_m",
    "mount_force_peaks_n",
    "natural_frequencies_hz",
    "modal_energy",
    "static_deflection_m",
)
"""The fields that ``evaluate(..., gradient=True)`` differentiates (the maxima D and P are not
smooth where two pieces tie; their pieces are)."""


def _empty_modal(n_mounts: int, forces: tuple) -> Evaluation:
    zeros = np.zeros
    return Evaluation(
        zeros((0, n_mounts)),
        zeros(0),
        zeros((0, 6)),
        zeros((0, 6), dtype=bool),
        *forces,
        zeros((0, 6, 6)),
        zeros((0, n_mounts)),
        zeros(0, dtype=bool),
        zeros((0, 6)),
        zeros(0),
    )


def _evaluate_batch(
    batch: _Batch,
    engine: EngineArg,
    with_frequencies: bool,
    with_forces: bool,
    backend: str,
    gradient: bool = False,
) -> Evaluation:
    engines = _engines(engine, batch.designs.shape[0])
    if batch.designs.shape[0] == 0:  # the solver's reshapes need a design; keep the shapes
        return _empty(batch, with_frequencies, with_forces, gradient)
    solution = _solve(batch, engines, backend, want_forces=with_forces, want_gradient=gradient)
    return _evaluation(batch, engines, solution, with_frequencies, with_forces)


def _evaluation(
    batch: _Batch,
    engines: _Engines,
    solution: _Solution,
    with_frequencies: bool,
    with_forces: bool,
) -> Evaluation:
    """The figures of merit from the kernel's solution (the general and one-design paths)."""
    peaks = solution.peaks
    forces = solution.force_peaks
    force_fields = (forces, forces.max(axis=-1)) if with_forces else (None, None)
    jacobians = None
    if solution.peaks_jacobian is not None:
        jacobians = {"mount_peaks_m": solution.peaks_jacobian}
        if with_forces:
            jacobians["mount_force_peaks_n"] = solution.force_peaks_jacobian
    if not with_frequencies:
        return Evaluation(peaks, peaks.max(axis=-1), None, None, *force_fields, jacobians=jacobians)
    frequencies, shapes = _modes(solution.stiffness, engines)
    rigid = _rigid(frequencies, batch.parts.positions_m)
    energy = _energy(shapes, engines.mass)
    deflection, q_s, equilibrium = _statics(solution.stiffness, rigid, batch.parts, engines)
    axis = cached(engines.first, "torque_roll_axis", _frozen_tra)  # the same bits, once
    angle, _ = _roll_angle(shapes, energy, axis)
    if jacobians is not None:
        jacobians.update(
            _modal_jacobians(frequencies, shapes, rigid, solution.d_stiffness, engines.mass)
        )
        jacobians["static_deflection_m"] = _static_jacobian(
            q_s, equilibrium, solution.stiffness, solution.d_stiffness, batch.parts
        )
    return Evaluation(
        peaks,
        peaks.max(axis=-1),
        frequencies,
        rigid,
        *force_fields,
        modal_energy=energy,
        static_deflection_m=deflection,
        static_equilibrium=equilibrium,
        static_displacement=q_s,
        roll_axis_angle_deg=angle,
        jacobians=jacobians,
    )


def _unbatch(value: np.ndarray, single: bool) -> np.ndarray:
    return value[0] if single else value


# One design, one engine: the per-call path ----------------------------------------------------
#
# An optimiser or an environment asks for one design at a time, and the general path's Python
# (checks written for batches, the layout message, three einsums, per-batch error scans) costs ten
# times the kernel then. This path takes only inputs the general checks would accept, runs the
# same arithmetic on the same arrays (so the same bits), and hands everything else, including every
# input that the general path refuses and every result that needs its error messages, back to it.


@cache
def _compiled() -> types.ModuleType:
    """:mod:`mount_env._fast`, imported once (an import statement per call costs a microsecond)."""
    from . import _fast

    return _fast


class _OneDesign(NamedTuple):
    """What the one-design path reads for one (engine, space) pair, built once."""

    space: DesignSpace
    engines: _Engines
    engine_forces: np.ndarray
    """Σ_s scales_s parts_s of :func:`excitation.combine`: the part of the force harmonics that
    does not depend on the design, computed by the same einsum, (H, 6)."""
    balance_scale: float
    """ω² U_b."""
    plain: bool
    """False when the general path must run anyway: the resonance check applies to this
    engine (β_d ω below :data:`_RESONANCE_DAMPING`)."""
    k_local: np.ndarray | None
    """The engine's local stiffness for this space's mounts (None: the design's own)."""
    first_lead: int
    """Where the lead angles start in a design of this space."""


_ONE_DESIGN_SPACES = 16
"""Spaces remembered per engine by the one-design path (a new space beyond that starts over)."""


def _one_design_setup(engine: EngineSpec, space: DesignSpace | None) -> _OneDesign | None:
    """The cached set-up for (engine, space), or None when the general path must decide.

    Keyed by the space's identity: the entry holds the space, so the id cannot be reused while
    the entry exists, and hashing a frozen DesignSpace on every call would cost microseconds.
    """
    if space is None:
        space = _default_space(engine.n_cylinders)
    elif type(space) is not DesignSpace or space.n_cylinders != engine.n_cylinders:
        return None
    store = cached(engine, "one_design", lambda _: {})
    entry = store.get(id(space))
    if entry is None or entry.space is not space:
        if len(store) >= _ONE_DESIGN_SPACES:
            store.clear()
        engines = _engines(engine, 1)
        parts, _, scales, balance_scale = engines.forces
        with np.errstate(over="ignore", invalid="ignore"):
            engine_forces = np.einsum("...j,jkc->...kc", scales, parts)
        engine_forces.setflags(write=False)  # kept on the engine and shared by every call
        plain = bool(np.min(engines.beta * engines.omega) >= _RESONANCE_DAMPING)
        if space.stiffness_variables:
            k_local = None
        else:
            try:
                k_local = _local_stiffness(space._cut(np.zeros((1, space.dim))), engines)
            except ValueError:  # factors for another number of mounts: the general path says so
                k_local, plain = None, False
        first_lead = 6 * space.n_mounts
        scale = float(balance_scale)
        entry = _OneDesign(space, engines, engine_forces, scale, plain, k_local, first_lead)
        store[id(space)] = entry
    return entry


def _fast_one(
    design: object,
    engine: object,
    space: DesignSpace | None,
    backend: str | None,
    want_forces: bool,
) -> _OneSolution | None:
    """:func:`_solve_one` when the compiled kernel is asked for (a backend the general path
    would refuse goes to it, so that its checks run in their order and say what is wrong)."""
    name = _backend_setting() if backend is None else backend
    if name not in ("auto", "numba") or not _numba_available():
        return None
    return _solve_one(design, engine, space, "numba", want_forces)


class _OneSolution(NamedTuple):
    row: np.ndarray
    """The design as a batch of one, (1, d)."""
    single: bool
    space: DesignSpace
    engines: _Engines
    solution: _Solution

    def batch(self) -> _Batch:
        """The design as the general path holds it (cut only when a caller needs its parts)."""
        return _Batch(self.row, self.single, self.space, self.space._cut(self.row))


def _solve_one(
    design: object,
    engine: object,
    space: DesignSpace | None,
    backend: str,
    want_forces: bool,
) -> _OneSolution | None:
    """The kernel on one checked design, or None: then the general path gives the answer (or
    the error) instead. A design (d,) or a batch of one (1, d), float64, finite, one engine."""
    if not (
        type(design) is np.ndarray
        and design.dtype == np.float64
        and type(engine) is EngineSpec
        and backend == "numba"
    ):
        return None
    setup = _one_design_setup(engine, space)
    if setup is None or not setup.plain:
        return None
    space = setup.space
    dim = space.dim
    if design.shape == (dim,):
        row = design[None, :]
    elif design.shape == (1, dim):
        row = design
    else:
        return None
    flat = design if design.ndim == 1 else design[0]
    if setup.k_local is None:  # stiffness variables: k_local is the design's own
        if not np.isfinite(flat).all():  # (the kernel checks the other designs itself)
            return None
        parts = space._cut(row)  # the checks of DesignSpace.split were just made
        k = parts.stiffness_n_m
        if not (k.min() >= RESOLVED_MAGNITUDE[0] and k.max() <= RESOLVED_MAGNITUDE[1]):
            return None  # _as_batch's refusal, with its message
        k_local = _local_stiffness(parts, setup.engines)
    else:
        k_local = setup.k_local
    engines = setup.engines
    n_mounts = space.n_mounts
    _, (real, imag), _, _ = engines.forces
    out = np.empty(36 + 2 * n_mounts)
    finite = _compiled().one_design(  # non-finite inputs or results: the general path decides
        flat if flat.flags.c_contiguous else np.ascontiguousarray(flat),
        n_mounts,
        k_local,
        setup.first_lead,
        real,
        imag,
        setup.balance_scale,
        setup.engine_forces,
        engines.multipliers,
        engines.mass,
        engines.omega_base,
        engines.beta,
        *engines.tables,
        _NEWTON_STEPS,
        bool(want_forces),
        out,
    )
    if not finite:
        return None
    solution = _Solution(
        out[:36].reshape(1, 6, 6),
        out[36 : 36 + n_mounts].reshape(1, n_mounts),
        out[36 + n_mounts :].reshape(1, n_mounts) if want_forces else None,
        None,
    )
    return _OneSolution(row, design.ndim == 1, space, engines, solution)


class OneDesignModes(NamedTuple):
    """What a one-design environment step reports of one design on one engine."""

    mount_peaks_m: np.ndarray
    """D_i, (n_mounts,)."""
    natural_frequencies_hz: np.ndarray
    """(6,), ascending."""
    rigid_body_modes: np.ndarray
    """(6,) bool."""


@cache
def _eigh_gufunc() -> Any:
    """The gufunc behind ``np.linalg.eigh(a)`` (UPLO "L"), or None where NumPy has no such
    private module: its wrapper's type checks cost a 6×6 problem 10 µs of 20."""
    try:
        from numpy.linalg import _umath_linalg
    except ImportError:  # pragma: no cover - another NumPy layout
        return None
    return getattr(_umath_linalg, "eigh_lo", None)


def _eigenvalues(matrix: np.ndarray) -> np.ndarray:
    """The eigenvalues ``np.linalg.eigh`` gives for a real symmetric float64 matrix, by its own
    LAPACK call (with vectors, the driver ``_modes`` uses); NaN where it does not converge."""
    gufunc = _eigh_gufunc()
    if gufunc is None:  # pragma: no cover - another NumPy layout
        try:
            return np.linalg.eigh(matrix)[0]
        except np.linalg.LinAlgError:
            return np.full(matrix.shape[-1], np.nan)
    return gufunc(matrix, signature="d->dd")[0]


def one_design_modes(
    design: np.ndarray, engine: EngineSpec, space: DesignSpace
) -> OneDesignModes | None:
    """D_i, the natural frequencies and the rigid-body flags of one design, or None when the
    general :func:`evaluate` must run (it then gives the answer or the error).

    The environments' step reports these and nothing else of an unconstrained problem, so the
    modal energy, the statics and the roll angle that ``evaluate(..., with_frequencies=True)``
    adds are not computed, nor the mode shapes. What is computed takes the operations of
    :func:`_modes` and :func:`_rigid` on the one 6×6 problem instead of a stack of one, which
    LAPACK and BLAS solve by the same calls (tests/test_envs_fast.py compares the bits).
    """
    one = _fast_one(design, engine, space, None, False)
    if one is None:
        return None
    chol_inv = one.engines.mass_chol_inv[0]
    with np.errstate(all="ignore"):  # anything non-finite: the general path says what
        reduced = chol_inv @ one.solution.stiffness[0] @ chol_inv.T
        reduced = 0.5 * (reduced + reduced.T)
        if not math.isfinite(np.add.reduce(reduced, axis=None)):  # conservative: a sum
            return None
        eigenvalues = _eigenvalues(reduced)
    values = eigenvalues.tolist()
    if not math.isfinite(sum(values)):  # LAPACK did not converge
        return None
    if min(values) > 0.0:  # _modes in Python floats: the same IEEE operations
        hz = [math.sqrt(value) / _TWO_PI for value in values]
        squared = [f * f for f in hz]
        frequencies = np.array(hz)
        common = min(squared) > _SUSPECT_SHARE * max(squared)
    else:  # a zero or negative eigenvalue: NumPy's own maximum decides the sign of zero
        frequencies = np.sqrt(np.maximum(eigenvalues, 0.0)) / _TWO_PI  # np.clip(·, 0, None)
        common = False
    if common:
        rigid = np.zeros(6, dtype=bool)  # what _rigid gives in the common case
    else:  # the geometry decides, as on the general path
        try:
            rigid = _rigid(frequencies[None, :], one.batch().parts.positions_m)[0]
        except ValueError:
            return None  # unresolved: the general path raises it
    return OneDesignModes(one.solution.peaks[0], frequencies, rigid)


_TWO_PI = 2.0 * np.pi


def mount_peaks(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    backend: str | None = None,
    space: DesignSpace | None = None,
) -> np.ndarray:
    """Peak displacement D_i of each mount over one period, in metres: shape (..., n_mounts)."""
    one = _fast_one(designs, engine, space, backend, False)
    if one is not None:
        return _unbatch(one.solution.peaks, one.single)
    batch = _as_batch(designs, engine, space)
    result = _evaluate_batch(batch, engine, False, False, _resolve_backend(backend))
    return _unbatch(result.mount_peaks_m, batch.single)


def peak_displacement(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    backend: str | None = None,
    space: DesignSpace | None = None,
) -> float | np.ndarray:
    """D = max_i D_i in metres: a float for one design (d,), an array (B,) for a batch (B, d)."""
    one = _fast_one(designs, engine, space, backend, False)
    if one is not None:
        if one.single:  # the largest of a few finite floats, exactly as ndarray.max
            return max(one.solution.peaks[0].tolist())
        return one.solution.peaks.max(axis=-1)
    batch = _as_batch(designs, engine, space)
    peak = _evaluate_batch(batch, engine, False, False, _resolve_backend(backend)).peak_m
    return float(peak[0]) if batch.single else peak


def peak_force(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    per_mount: bool = False,
    backend: str | None = None,
    space: DesignSpace | None = None,
) -> float | np.ndarray:
    """P = max_i max_t ‖K_i d_i(t) + C_i ḋ_i(t)‖ in newtons (dynamic part only, docs/model.md §11):
    a float for one design, (B,) for a batch; ``per_mount`` gives P_i, (..., n_mounts)."""
    per_mount = _check_flag(per_mount, "per_mount")
    one = _fast_one(designs, engine, space, backend, True)
    if one is not None:
        batch = one.batch()
        result = _evaluation(batch, one.engines, one.solution, False, True)
    else:
        batch = _as_batch(designs, engine, space)
        result = _evaluate_batch(batch, engine, False, True, _resolve_backend(backend))
    if per_mount:
        return _unbatch(result.mount_force_peaks_n, batch.single)
    return float(result.peak_force_n[0]) if batch.single else result.peak_force_n


def _stiffness_only(batch: _Batch, engines: _Engines) -> np.ndarray:
    """K (B, 6, 6) from the kernel's own assembly, without the forced response."""
    parts = batch.parts
    stiffness = np.empty((parts.positions_m.shape[0], 6, 6))
    args = (
        np.ascontiguousarray(parts.positions_m),
        np.ascontiguousarray(parts.angles_deg),
        _local_stiffness(parts, engines),
        stiffness,
    )
    with np.errstate(all="ignore"):  # overflow is reported just below
        if _resolve_backend(None) == "numba":
            from . import _fast

            _fast.stiffness_batch(*args)
        else:
            _kernel.stiffness_batch(*args)
    finite = np.isfinite(stiffness).all(axis=(-1, -2))
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise ValueError(
            f"design {bad}: the stiffness matrix K overflows for mount positions "
            f"{parts.positions_m[bad].reshape(-1).tolist()} m; K = Σ k r² must stay below 1.8e308"
        )
    return stiffness


def _modal_batch(designs: np.ndarray, engine: EngineArg, space: DesignSpace | None) -> tuple:
    batch = _as_batch(designs, engine, space)
    engines = _engines(engine, batch.designs.shape[0])
    if batch.designs.shape[0] == 0:
        return batch, engines, np.zeros((0, 6, 6)), np.zeros((0, 6)), np.zeros((0, 6, 6))
    stiffness = _stiffness_only(batch, engines)
    frequencies, shapes = _modes(stiffness, engines)
    return batch, engines, stiffness, frequencies, shapes


def natural_frequencies(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    space: DesignSpace | None = None,
) -> np.ndarray:
    """The six undamped natural frequencies in Hz, ascending: shape (..., 6)."""
    batch, _, _, frequencies, _ = _modal_batch(designs, engine, space)
    return _unbatch(frequencies, batch.single)


def rigid_body_modes(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    space: DesignSpace | None = None,
) -> np.ndarray:
    """Which of the six modes (ascending frequency) are rigid-body modes, shape (..., 6).

    Coincident or collinear mounts leave the block free to turn about a point or a line: such
    modes have zero stiffness, and their "frequency" is rounding noise. The flags come from the
    mount positions (:func:`_rigid_count`), so no stiffness or mass spread fakes one; a spread so
    wide that the other modes are not resolved (ω² below :data:`RESOLVED_FREQUENCY_SHARE` of the
    largest) is a ValueError.
    """
    batch, _, _, frequencies, _ = _modal_batch(designs, engine, space)
    if frequencies.shape[0] == 0:
        return np.zeros((0, 6), dtype=bool)
    return _unbatch(_rigid(frequencies, batch.parts.positions_m), batch.single)


class ModalEnergy(NamedTuple):
    """Natural frequencies and the modal kinetic-energy distribution (KED) of docs/model.md §11."""

    frequencies_hz: np.ndarray
    """(..., 6), ascending."""
    energy: np.ndarray
    """E (..., 6, 6): E[..., j, r] = φ_jr (M φ_r)_j / (φ_rᵀ M φ_r); each column sums to 1."""
    shapes: np.ndarray
    """Mode shapes φ (..., 6, 6), M-orthonormal columns."""

    @property
    def decoupling(self) -> np.ndarray:
        """max_j E_jr per mode r, (..., 6)."""
        return self.energy.max(axis=-2)

    @property
    def dominant(self) -> np.ndarray:
        """Index of each mode's dominant coordinate (see :data:`DOFS`), (..., 6)."""
        return self.energy.argmax(axis=-2)


def modal_energy(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    space: DesignSpace | None = None,
) -> ModalEnergy:
    """Frequencies (Hz) and the 6×6 kinetic-energy matrix E per design (docs/model.md §11)."""
    batch, engines, _, frequencies, shapes = _modal_batch(designs, engine, space)
    energy = _energy(shapes, engines.mass) if shapes.shape[0] else np.zeros((0, 6, 6))
    return ModalEnergy(
        _unbatch(frequencies, batch.single),
        _unbatch(energy, batch.single),
        _unbatch(shapes, batch.single),
    )


class StaticResult(NamedTuple):
    """Static equilibrium under gravity and the mean excitation: K q_s = [m g; 0] + F_0.

    Where K is singular (a rigid-body mode, see :func:`rigid_body_modes`) there is no
    equilibrium: ``equilibrium`` is False and that design's ``deflection_m`` and
    ``displacement`` are NaN, on purpose, never inf.
    """

    deflection_m: np.ndarray
    """s_i = ‖T_i q_s‖ per mount, (..., n_mounts)."""
    displacement: np.ndarray
    """q_s, (..., 6): translations in m, rotations in rad."""
    equilibrium: np.ndarray | bool
    """Whether q_s exists, (...,) or a bool for one design."""


def static_deflection(
    designs: np.ndarray,
    engine: EngineArg = PAPER_ENGINE,
    *,
    space: DesignSpace | None = None,
) -> StaticResult:
    """The static sag of every mount under gravity and the mean force (docs/model.md §11)."""
    batch, engines, stiffness, frequencies, _ = _modal_batch(designs, engine, space)
    if stiffness.shape[0] == 0:
        n = batch.space.n_mounts
        return StaticResult(np.zeros((0, n)), np.zeros((0, 6)), np.zeros(0, dtype=bool))
    rigid = _rigid(frequencies, batch.parts.positions_m)
    deflection, q_s, equilibrium = _statics(stiffness, rigid, batch.parts, engines)
    if batch.single:
        return StaticResult(deflection[0], q_s[0], bool(equilibrium[0]))
    return StaticResult(deflection, q_s, equilibrium)


def _tra(engine: EngineSpec) -> np.ndarray:
    axis = np.linalg.solve(np.asarray(engine.inertia_kg_m2), [0.0, 0.0, 1.0])
    return axis / np.linalg.norm(axis)


def _frozen_tra(engine: EngineSpec) -> np.ndarray:
    """:func:`_tra` read-only, to be kept on the engine (16 µs of every evaluation otherwise)."""
    axis = _tra(engine)
    axis.setflags(write=False)
    return axis


class TorqueRollAxis(NamedTuple):
    """The torque roll axis, and how far the designs' roll modes turn from it."""

    axis: np.ndarray
    """J⁻¹ e_Z normalised, (3,), in the body frame."""
    angle_deg: np.ndarray | float | None
    """Angle in [0°, 90°] between the axis and the rotation part of each design's roll mode
    (the mode with the largest θz energy share); None without designs."""
    roll_mode: np.ndarray | int | None
    """Index (ascending frequency) of that roll mode; None without designs."""


def torque_roll_axis(
    engine: EngineSpec = PAPER_ENGINE,
    designs: np.ndarray | None = None,
    *,
    space: DesignSpace | None = None,
) -> TorqueRollAxis:
    """The TRA J⁻¹ e_Z / ‖J⁻¹ e_Z‖: the axis the free block turns about under a torque about the
    crank axis; with designs, the angle between it and each roll mode (docs/model.md §11)."""
    engine = _single_engine(engine)
    axis = _tra(engine)
    if designs is None:
        return TorqueRollAxis(axis, None, None)
    batch, engines, _, _, shapes = _modal_batch(designs, engine, space)
    if shapes.shape[0] == 0:
        return TorqueRollAxis(axis, np.zeros(0), np.zeros(0, dtype=int))
    angle, roll = _roll_angle(shapes, _energy(shapes, engines.mass), axis)
    if batch.single:
        return TorqueRollAxis(axis, float(angle[0]), int(roll[0]))
    return TorqueRollAxis(axis, angle, roll)


# Time histories -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class SteadyStateResponse:
    """The periodic steady state of one design: q(t) = Re Σ_k Q_k e^{i w_k t}, d_i(t) = T_i q(t).

    Harmonic k has angular frequency w_k = ``orders[k]`` · ω: the engine orders 1 … 6 without a
    pressure cycle, the half orders ½, 1, … 13 with one (period 720°).
    """

    design: np.ndarray
    engine: EngineSpec
    orders: np.ndarray
    """Frequencies of the harmonics in multiples of ω, shape (H,)."""
    harmonics: np.ndarray
    """Complex Q_k, shape (H, 6): translations in m, rotations in rad."""
    mount_harmonics: np.ndarray
    """Complex T_i Q_k, shape (n_mounts, H, 3), in m."""
    stiffness: np.ndarray
    """K, shape (6, 6), in N/m, N and N·m/rad."""
    space: DesignSpace | None = None
    """The layout of ``design``."""

    @property
    def omega_rad_s(self) -> float:
        return self.engine.speed_rad_s

    @property
    def half_orders(self) -> np.ndarray:
        """The half orders h = 2 · orders (integers)."""
        return np.rint(2.0 * self.orders).astype(int)

    @property
    def period_s(self) -> float:
        """360° of crank angle without a pressure cycle, 720° with one."""
        return self.engine.period_s

    @property
    def damping(self) -> np.ndarray:
        """C = β_d K."""
        return self.engine.mount_damping_s * self.stiffness

    def _series(self, coefficients: np.ndarray, t_s: np.ndarray, derivative: int) -> np.ndarray:
        t = _times(t_s)
        derivative = integer(derivative, "derivative", at_least=0)
        w = self.orders * self.omega_rad_s
        factor = (1j * w) ** derivative
        phase = np.exp(1j * np.multiply.outer(t, w)) * factor
        return np.tensordot(phase, coefficients, axes=([-1], [-2])).real

    def q(self, t_s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """q(t) or its ``derivative``-th time derivative: shape (*t.shape, 6)."""
        return self._series(self.harmonics, t_s, derivative)

    def state(self, t_s: float = 0.0) -> np.ndarray:
        """First-order state (q, q̇) at t, shape (12,): the RK45 initial state on the orbit."""
        t_s = real_scalar(t_s, "t_s")
        return np.concatenate([self.q(t_s), self.q(t_s, derivative=1)])

    def mount_displacements(self, t_s: np.ndarray) -> np.ndarray:
        """d_i(t) for every mount: shape (*t.shape, n_mounts, 3), in m."""
        t = _times(t_s)
        coefficients = np.moveaxis(self.mount_harmonics, 0, -2)  # (H, n_m, 3)
        factor = np.exp(1j * np.multiply.outer(t, self.orders * self.omega_rad_s))
        return np.tensordot(factor, coefficients, axes=([-1], [0])).real

    def force(self, t_s: np.ndarray) -> np.ndarray:
        """The dynamic generalised force f(t) minus its mean, shape (*t.shape, 6)."""
        space = self.space or _default_space(self.engine.n_cylinders)
        lead = space.split(self.design).leads_deg
        t_s = _times(t_s)
        return generalized_force(t_s, lead, self.engine) - force_mean(self.engine)

    @property
    def mount_peaks_m(self) -> np.ndarray:
        base = 2.0 if self.engine.has_cycle else 1.0
        multipliers = np.rint(self.orders * base).astype(np.int64)
        return _orbit_peaks(self.mount_harmonics, multipliers, self.engine.has_cycle)

    @property
    def peak_m(self) -> float:
        return float(self.mount_peaks_m.max())


def _times(t_s: object) -> np.ndarray:
    """Times in seconds: finite real numbers of any shape."""
    return real_array(t_s, "t_s", allowed="finite real times in seconds (a number or an array)")


def _one_design(design: np.ndarray, engine: object, space: DesignSpace | None) -> _Batch:
    engine = _single_engine(engine)
    batch = _as_batch(design, engine, space, name="design")
    if not batch.single:
        raise ValueError(
            f"design must have shape ({batch.designs.shape[-1]},), got {batch.designs.shape}"
        )
    return batch


def steady_state(
    design: np.ndarray,
    engine: EngineSpec = PAPER_ENGINE,
    *,
    space: DesignSpace | None = None,
    backend: str | None = None,
) -> SteadyStateResponse:
    """The harmonic steady-state response of one physical design (the kernel's own solve)."""
    batch = _one_design(design, engine, space)
    engines = _engines(engine, 1)
    solution = _solve(batch, engines, _resolve_backend(backend), want_q=True)
    q_harmonics = solution.q
    _check_finite(q_harmonics, "steady-state response")
    maps = kinematic_maps(batch.parts.positions_m[0])  # (n_m, 3, 6)
    return SteadyStateResponse(
        design=batch.designs[0].copy(),
        engine=engine,
        orders=half_orders(engine)[engines.solved] / 2.0,
        harmonics=q_harmonics[0],
        mount_harmonics=np.einsum("mcj,kj->mkc", maps, q_harmonics[0]),
        stiffness=solution.stiffness[0],
        space=batch.space,
    )


@dataclass(frozen=True)
class RK45Result:
    """Time histories from scipy's RK45 on the first-order form of M q̈ + C q̇ + K q = f(t)."""

    t_s: np.ndarray
    """Sample times, shape (N,)."""
    q: np.ndarray
    """Generalised displacement, shape (N, 6)."""
    q_dot: np.ndarray
    """Generalised velocity, shape (N, 6)."""
    mount_displacements: np.ndarray
    """d_i(t) = T_i q(t), shape (N, n_mounts, 3), in m."""
    n_evaluations: int
    """Right-hand-side evaluations used by the integrator."""

    def mount_peaks(self, since_s: float = 0.0) -> np.ndarray:
        """Largest sampled ‖d_i‖ at times ≥ since_s, per mount, in m."""
        since_s = real_scalar(since_s, "since_s")
        keep = self.t_s >= since_s
        if not np.any(keep):
            raise ValueError(
                f"since_s must not exceed the last sample time {self.t_s[-1]!r}, got {since_s!r}"
            )
        return np.linalg.norm(self.mount_displacements[keep], axis=-1).max(axis=0)

    def peak(self, since_s: float = 0.0) -> float:
        """Largest sampled ‖d_i‖ over all mounts at times ≥ since_s, in m."""
        return float(self.mount_peaks(since_s).max())


#: The most samples :func:`simulate_rk45` returns without ``t_eval``: 2**22, over a gigabyte of
#: histories (time, state, velocity, mount displacements, and solve_ivp's copies). More would
#: die in a MemoryError (or swap the machine first) after a long integration; a fixed limit, the
#: same on every machine.
MAX_RK45_SAMPLES = 2**22


def simulate_rk45(
    design: np.ndarray,
    engine: EngineSpec = PAPER_ENGINE,
    duration_s: float = 1.0,
    initial_state: np.ndarray | None = None,
    *,
    space: DesignSpace | None = None,
    t_eval: np.ndarray | None = None,
    samples_per_period: int = 256,
    rtol: float = 1e-9,
    atol: float = 1e-13,
    max_step: float = np.inf,
) -> RK45Result:
    """Integrate the equation of motion with ``solve_ivp(method="RK45")``.

    It starts from rest unless ``initial_state`` = (q, q̇), shape (12,), is given (for instance
    ``steady_state(design).state(0.0)``). The force is f(t) minus its mean over its period, the
    same dynamic excitation the harmonic solver uses. Histories are sampled at ``t_eval`` or, by
    default, ``samples_per_period`` times per period (720° with a pressure cycle, else 360°), at
    most :data:`MAX_RK45_SAMPLES` samples in all.
    """
    batch = _one_design(design, engine, space)
    duration_s = real_scalar(duration_s, "duration_s", above=0.0)
    samples_per_period = integer(samples_per_period, "samples_per_period", at_least=2)
    if t_eval is None:
        _check_rk45_samples(duration_s, samples_per_period, engine.period_s)
    rtol = real_scalar(rtol, "rtol", above=0.0)
    atol = real_scalar(atol, "atol", above=0.0)
    max_step = real_scalar(max_step, "max_step", above=0.0, allow_inf=True)
    if initial_state is None:
        y0 = np.zeros(12)
    else:
        y0 = real_array(
            initial_state,
            "initial_state",
            (12,),
            allowed="a finite array (q, q_dot) of shape (12,)",
        )
    if t_eval is not None:
        t_eval = real_array(
            t_eval, "t_eval", allowed=f"a sorted 1-D array of finite times in [0, {duration_s!r}]"
        )
        if t_eval.ndim != 1 or np.any(np.diff(t_eval) < 0.0):
            raise ValueError(f"t_eval must be a sorted 1-D array of times, got {t_eval!r}")
        if t_eval.size and (t_eval[0] < 0.0 or t_eval[-1] > duration_s):
            raise ValueError(
                f"t_eval must lie in [0, duration_s={duration_s!r}], got times from "
                f"{t_eval[0]!r} to {t_eval[-1]!r}"
            )
    engines = _engines(engine, 1)
    stiffness = _stiffness_only(batch, engines)[0]
    maps = kinematic_maps(batch.parts.positions_m[0])
    lead = batch.parts.leads_deg[0]
    damping = engine.mount_damping_s * stiffness
    mass_inv = np.linalg.inv(engine.mass_matrix)
    mean = force_mean(engine)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, v = y[:6], y[6:]
        f = generalized_force(t, lead, engine) - mean
        return np.concatenate([v, mass_inv @ (f - damping @ v - stiffness @ q)])

    if t_eval is None:
        n = _rk45_samples(duration_s, samples_per_period, engine.period_s)
        t_eval = np.linspace(0.0, duration_s, n)
    solution = solve_ivp(
        rhs,
        (0.0, float(duration_s)),
        y0,
        method="RK45",
        t_eval=np.asarray(t_eval, dtype=float),
        rtol=rtol,
        atol=atol,
        max_step=max_step,
    )
    if not solution.success:
        raise RuntimeError(f"RK45 failed: {solution.message}")
    q = solution.y[:6].T
    return RK45Result(
        t_s=solution.t,
        q=q,
        q_dot=solution.y[6:].T,
        mount_displacements=np.einsum("mcj,nj->nmc", maps, q),
        n_evaluations=int(solution.nfev),
    )


def _rk45_samples(duration_s: float, samples_per_period: int, period_s: float) -> int:
    """The default number of samples: ``samples_per_period`` per period over ``duration_s``."""
    return max(2, int(np.ceil(duration_s / period_s * samples_per_period)) + 1)


def _check_rk45_samples(duration_s: float, samples_per_period: int, period_s: float) -> None:
    """Refuse default sampling beyond :data:`MAX_RK45_SAMPLES`, naming what to lower."""
    args = duration_s, samples_per_period, period_s
    if samples_per_period > MAX_RK45_SAMPLES:  # before a float product could overflow
        raise ValueError(
            f"samples_per_period must be an integer in [2, {MAX_RK45_SAMPLES}] (2**22, the most "
            f"samples simulate_rk45 returns), got {samples_per_period!r}"
        )
    samples = duration_s / period_s * samples_per_period  # a float, inf for a huge duration
    if not samples <= MAX_RK45_SAMPLES or _rk45_samples(*args) > MAX_RK45_SAMPLES:
        raise ValueError(
            f"duration_s={duration_s!r} with samples_per_period={samples_per_period!r} gives "
            f"{samples + 1.0:.6g} samples ({duration_s / period_s:.6g} periods of "
            f"{period_s:.6g} s); allowed: at most {MAX_RK45_SAMPLES} (2**22, over a gigabyte of "
            "histories). Lower duration_s or samples_per_period, or pass t_eval"
        )
