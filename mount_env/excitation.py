"""Forces on the block: crank train, balance masses, slap, balancer (docs/model.md §9).

The force is stated once, as a sum of *terms*, each the wrench of one physical effect per unit of
the scale it is linear in (ω² m_rot, ω² m_rec, ω² m_p, the gas pressure, s ω² m_rec, and ω² U_b
for the balance masses, which are also linear in (cos α_j, sin α_j)). The time-domain force
:func:`generalized_force` sums the terms at the requested instants; the harmonic solver takes the
terms' Fourier coefficients by FFT and sums those with the same scales. RK45, the harmonic solver
and the compiled kernel therefore share one model.

With a pressure cycle the force has period 4π/ω and is described by half orders h (frequency
h ω / 2, h = 1 … 26, sampled at 64 points over 720°); without one it has period 2π/ω and the whole
engine orders 1 … 6 (half orders 2, 4, … 12, sampled at 32 points over 360°).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .engine import FORCE_SHAPE_FIELDS, EngineSpec, cached, force_key
from .pressure import MAX_HALF_ORDER as PRESSURE_HALF_ORDERS

__all__ = [
    "MAX_HALF_ORDER",
    "MAX_ORDER",
    "combine",
    "force_harmonics",
    "force_mean",
    "force_parts",
    "force_spectrum",
    "generalized_force",
    "half_orders",
    "solved_harmonics",
]

MAX_ORDER = 6
"""Highest engine order of a constant-pressure engine: the A6 cos 6ψ term of the series."""

MAX_HALF_ORDER = PRESSURE_HALF_ORDERS + 2
"""Highest half order with a cycle: the cycle's 24 times the sin ψ of the slap (26)."""

_SAMPLES = {False: 32, True: 64}
"""FFT samples per period (360° without a cycle, 720° with one): above twice the highest order."""

NOISE = 1e-12
"""A harmonic whose force, in every part, is below this share of what the part would be if nothing
cancelled across the cylinders is rounding noise of a cancellation (the third order of a flat-crank
four, say). It depends on the crank geometry alone, not on the scales or the lead angles."""


SCALES = ("rotating", "reciprocating", "piston", "gas", "balancer")
"""The scale terms, in the order of :func:`force_parts`' rows."""


def half_orders(engine: EngineSpec) -> np.ndarray:
    """The half orders h of the engine's harmonics: 1 … 26 with a cycle, else 2, 4, … 12."""
    if engine.has_cycle:
        return np.arange(1, MAX_HALF_ORDER + 1)
    return 2 * np.arange(1, MAX_ORDER + 1)


def _wrench(points: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Stack forces (..., 3) applied at points (..., 3) into (force, moment about origin)."""
    return np.concatenate([forces, np.cross(points, forces)], axis=-1)


def _planar(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.stack([x, y, np.zeros_like(x)], axis=-1)


@dataclass(frozen=True)
class _Terms:
    """Unit wrenches at crank angles θ (T,): ``scaled`` (5, T, 6) in the order of SCALES and the
    balance masses per cylinder at leads 0 and 90°, ``balance`` (2, T, n, 6)."""

    scaled: np.ndarray
    balance: np.ndarray
    sizes: np.ndarray
    """Per scaled part, then the balance masses: max over θ of Σ_j |cylinder j's wrench| (largest
    component), the size each part would have if nothing cancelled across the cylinders."""


def _terms(theta: np.ndarray, engine: EngineSpec) -> _Terms:
    """Every term of §9 per unit scale, at crank angles θ = ωt (radians), shape (T,)."""
    r, rod, lam = engine.crank_radius_m, engine.rod_length_m, engine.lambda_ratio
    a2, a4, a6 = engine.fourier_constants
    gamma = np.deg2rad(np.asarray(engine.banks_deg))
    crank = theta[:, None] + np.deg2rad(np.asarray(engine.crank_phases_deg))  # a_j
    psi = crank - gamma  # (T, n): the crank angle from each cylinder's own axis
    x_c, y_c = engine.crank_axis_m
    z = engine.throw_z_m
    n = engine.n_cylinders
    axis = np.stack([np.cos(gamma), np.sin(gamma), np.zeros(n)], axis=-1)  # e_j (n, 3)
    normal = np.stack([-np.sin(gamma), np.cos(gamma), np.zeros(n)], axis=-1)  # n_j
    point = np.stack([np.full(n, x_c), np.full(n, y_c), z], axis=-1)  # c_j (n, 3)
    pin = point + rod * axis
    cos, sin = np.cos(psi), np.sin(psi)

    sizes: list[float] = []

    def summed(per_cylinder: np.ndarray) -> np.ndarray:
        sizes.append(float(np.abs(per_cylinder).sum(axis=-2).max(initial=0.0)))
        return per_cylinder.sum(axis=-2)  # over cylinders: (T, 6)

    reciprocating = r * (cos + a2 * np.cos(2 * psi) - a4 * np.cos(4 * psi) + a6 * np.cos(6 * psi))
    rotating = r * _planar(np.cos(crank), np.sin(crank))
    side_piston = -lam * sin * r * (cos + lam * np.cos(2 * psi))  # per unit ω² m_p
    if engine.pressure_cycle is None:
        pressure = np.ones_like(psi)  # per unit p_gas
    else:
        firing = np.deg2rad(np.asarray(engine.firing_angles_deg))
        pressure = engine.pressure_cycle.pressure_pa(theta[:, None] - firing)
    side_gas = lam * sin * (np.pi / 4.0 * engine.bore_m**2) * pressure

    def side(force: np.ndarray) -> np.ndarray:
        if not engine.side_force_couple:  # the paper: eq 3's force alone, along +n_j at the pin
            return _wrench(pin, force[..., None] * normal)
        # The block takes the piston's thrust on the wall, −f_s n_j at the pin (during the power
        # stroke the rod leans to +n_j, so the wall pushes the piston to +n_j), and the rod's
        # load on the main bearings, +f_s n_j at the crank: the reaction to the crank torque.
        return _wrench(point, force[..., None] * normal) - _wrench(pin, force[..., None] * normal)

    centre = np.array([x_c, y_c, z.mean()])
    lanchester = -r * a2 * np.cos(2 * psi)  # per cylinder, per unit s ω² m_rec
    scaled = np.stack(
        [
            summed(_wrench(point, rotating)),
            summed(_wrench(point, reciprocating[..., None] * axis)),
            summed(side(side_piston)),
            summed(side(side_gas)),
            summed(_wrench(centre, _planar(lanchester, np.zeros_like(lanchester)))),
        ]
    )
    balance = np.stack(
        [
            _wrench(point, _planar(np.cos(crank + lead), np.sin(crank + lead)))
            for lead in (np.pi, 1.5 * np.pi)  # u(a + π + α) = cos α u(a + π) + sin α u(a + 3π/2)
        ]
    )
    sizes.append(float(np.abs(balance).max(initial=0.0)))
    return _Terms(scaled, balance, np.array(sizes))


def _lead_angles(lead_angles_deg: np.ndarray, engine: EngineSpec) -> np.ndarray:
    lead = np.asarray(lead_angles_deg, dtype=float)
    if lead.shape[-1:] != (engine.n_cylinders,):
        raise ValueError(
            f"lead_angles_deg must have a last axis of length n_cylinders={engine.n_cylinders}, "
            f"got shape {lead.shape}"
        )
    return np.deg2rad(lead)


def _scale_rows(engines: Sequence[EngineSpec]) -> tuple[np.ndarray, np.ndarray]:
    """Per engine: the five scales of SCALES, (B, 5), and ω² U_b, (B,)."""
    rows = np.array(
        [
            (
                e.speed_rad_s,
                e.rotating_mass_kg,
                e.reciprocating_mass_kg,
                e.piston_mass_kg,
                1.0 if e.has_cycle else e.gas_pressure_pa,  # a cycle carries its own pascals
                e.balance_mass_radius_kg_m,
                e.secondary_balancer,
            )
            for e in engines
        ]
    )
    with np.errstate(over="ignore", invalid="ignore"):  # the solver reports non-finite forces
        return _scale_products(rows)


def _scale_products(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w2 = rows[:, 0] ** 2
    scales = np.column_stack(
        [
            w2 * rows[:, 1],
            w2 * rows[:, 2],
            w2 * rows[:, 3],
            rows[:, 4],
            rows[:, 6] * w2 * rows[:, 2],
        ]
    )
    return scales, w2 * rows[:, 5]


def generalized_force(
    t_s: np.ndarray | float, lead_angles_deg: np.ndarray, engine: EngineSpec
) -> np.ndarray:
    """Generalised force f(t) = (F_x, F_y, F_z, M_x, M_y, M_z) about the mass centre.

    ``t_s`` has shape (N,) (or is a scalar) and ``lead_angles_deg`` shape (..., n_cyl); the result
    has shape (..., N, 6) (or (..., 6) for a scalar time). It includes the mean of f.
    """
    t = np.asarray(t_s, dtype=float)
    lead = _lead_angles(lead_angles_deg, engine)
    terms = _terms(np.atleast_1d(engine.speed_rad_s * t).reshape(-1), engine)
    scales, balance_scale = _scale_rows((engine,))
    total = np.tensordot(scales[0], terms.scaled, axes=(0, 0))  # (N, 6)
    trig = np.stack([np.cos(lead), np.sin(lead)], axis=-2)  # (..., 2, n)
    total = total + balance_scale[0] * np.einsum("...pj,ptjc->...tc", trig, terms.balance)
    if t.ndim == 0:
        return total[..., 0, :]
    return total.reshape(*total.shape[:-2], *t.shape, 6)


@lru_cache(maxsize=64)
def _unit_parts(key: tuple) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Harmonics of each unit term, from an FFT of the one force statement over one period.

    ``key`` is the engine's force-shape fields (:data:`FORCE_SHAPE_FIELDS`). Returns (means
    (5, 6) and harmonics (5, H, 6) of the scale terms; the balance harmonics' real and imaginary
    parts (2 n, H, 6) per unit ω² U_b, rows cos α_j then sin α_j).
    """
    engine = _SHAPES[key]
    n_samples = _SAMPLES[engine.has_cycle]
    span = (4.0 if engine.has_cycle else 2.0) * np.pi
    theta = span * np.arange(n_samples) / n_samples
    terms = _terms(theta, engine)
    # f = mean + Re Σ_h F_h e^{i h θ / 2}; an FFT over the period gives F = 2 fft / N at index h
    # (with a cycle) or at the engine order h / 2 (without one).
    index = half_orders(engine) // (1 if engine.has_cycle else 2)
    scaled = np.fft.rfft(terms.scaled, axis=1)
    means = scaled[:, 0].real / n_samples
    parts = scaled[:, index] * (2.0 / n_samples)  # (5, H, 6)
    balance = np.fft.rfft(terms.balance, axis=1)[:, index] * (2.0 / n_samples)  # (2, H, n, 6)
    balance = np.moveaxis(balance, 2, 1).reshape(-1, *parts.shape[1:])  # (2n, H, 6)
    # Real and imaginary parts, contiguous: two real einsums beat one complex einsum threefold.
    split = (np.ascontiguousarray(balance.real), np.ascontiguousarray(balance.imag))
    # The harmonics kept by the solver: those above NOISE of some part's uncancelled size.
    size = np.abs(parts).max(axis=-1) / np.maximum(terms.sizes[:5, None], np.finfo(float).tiny)
    size = np.vstack([size, np.abs(balance).max(axis=(0, -1)) / max(terms.sizes[5], 1e-300)])
    solved = np.flatnonzero((size > NOISE).any(axis=0))
    for array in (means, parts, *split, solved):
        array.setflags(write=False)
    _SOLVED[key] = solved
    return means, parts, split


_SOLVED: dict[tuple, np.ndarray] = {}
"""The solved harmonics of each force-shape key, filled by :func:`_unit_parts`."""

_SHAPES: dict[tuple, EngineSpec] = {}
"""An engine for each force-shape key, so the lru_cache key stays a plain tuple of field values."""


def _parts_for(engine: EngineSpec) -> tuple:
    key = force_key(engine)
    _SHAPES.setdefault(key, engine)
    if len(_SHAPES) > 256:  # a bounded memo; _unit_parts keeps its own 64
        _SHAPES.clear()
        _SHAPES[key] = engine
    return _unit_parts(key)


def _shared_scales(engine: EngineSpec) -> tuple:
    scales, balance_scale = _scale_rows((engine,))  # the batch path's own arithmetic
    return (*_parts_for(engine), scales[0], balance_scale[0])


def force_parts(engine: EngineSpec | Sequence[EngineSpec]) -> tuple:
    """(means (5, 6), parts (5, H, 6), balance parts (real, imaginary) (2 n_cyl, H, 6),
    scales (5,) or (B, 5), ω² U_b () or (B,)).

    The force harmonics are Σ_s scales_s parts_s + ω² U_b Σ_j (cos α, sin α)_j balance_j; a
    sequence of engines gives one row of scales per design and must share every force-shape field.
    """
    if isinstance(engine, EngineSpec):
        return cached(engine, "force_scales", _shared_scales)
    engines = tuple(engine)
    key = force_key(engines[0])
    for e in engines[1:]:
        if force_key(e) != key:
            differ = [
                f for f, a, b in zip(FORCE_SHAPE_FIELDS, key, force_key(e), strict=True) if a != b
            ]
            raise ValueError(
                "engine: engines evaluated in one batch must share the fields that shape the "
                f"force ({', '.join(FORCE_SHAPE_FIELDS)}); these differ: {', '.join(differ)}"
            )
    return (*_parts_for(engines[0]), *_scale_rows(engines))


def solved_harmonics(engine: EngineSpec | Sequence[EngineSpec]) -> np.ndarray:
    """Positions (into :func:`half_orders`) of the harmonics the solver keeps: every one with a
    part above :data:`NOISE` of its uncancelled size. The others cancel exactly (to rounding)
    for any scales and lead angles (the lead angles only move the first order), so a design gets
    the same harmonics alone or beside other engines."""
    first = engine if isinstance(engine, EngineSpec) else next(iter(engine))
    key = force_key(first)
    _parts_for(first)
    if key not in _SOLVED:  # evicted from the memo: rebuild it
        _unit_parts.cache_clear()
        _parts_for(first)
    return _SOLVED[key]


def _select(parts: np.ndarray, balance: tuple, harmonics: tuple[int, ...]) -> tuple:
    index = list(harmonics)
    chosen = np.ascontiguousarray(parts[:, index])
    real, imag = (np.ascontiguousarray(b[:, index]) for b in balance)
    for array in (chosen, real, imag):
        array.setflags(write=False)
    return chosen, (real, imag)


@lru_cache(maxsize=64)
def _selected_for_key(key: tuple, harmonics: tuple[int, ...]) -> tuple:
    _, parts, balance = _unit_parts(key)
    return _select(parts, balance, harmonics)


def _selected(
    engine: EngineSpec | Sequence[EngineSpec],
    parts: np.ndarray,
    balance: tuple,
    harmonics: np.ndarray,
) -> tuple:
    """The unit parts at some harmonics only, contiguous and kept (a per-call copy would cost as
    much as the sums)."""
    chosen = tuple(int(h) for h in harmonics)
    if isinstance(engine, EngineSpec):
        return cached(engine, ("selected", chosen), lambda e: _select(parts, balance, chosen))
    first = next(iter(engine))
    _parts_for(first)
    return _selected_for_key(force_key(first), chosen)


def force_harmonics(
    lead_angles_deg: np.ndarray,
    engine: EngineSpec | Sequence[EngineSpec],
    harmonics: np.ndarray | None = None,
) -> np.ndarray:
    """Complex harmonics F_h of f(t) = mean + Re Σ_h F_h e^{ihωt/2}: shape (..., H, 6), for the
    half orders :func:`half_orders` (the whole orders 1..6 without a cycle).

    ``engine`` is one engine, or one per design (a sequence as long as the batch) sharing the
    force-shape fields. Either way every design's harmonics come from the same sums in the same
    order, so a design gives the same bits alone, in a batch, or beside other engines.
    ``harmonics`` (positions into :func:`half_orders`) selects some of them.
    """
    first = engine if isinstance(engine, EngineSpec) else next(iter(engine))
    lead = _lead_angles(lead_angles_deg, first)
    if not isinstance(engine, EngineSpec) and (lead.ndim != 2 or len(engine) != lead.shape[0]):
        raise ValueError(
            f"engine: a sequence of engines needs one engine per design; got {len(engine)} "
            f"engines for lead angles of shape {lead.shape}"
        )
    _, parts, balance, scales, balance_scale = force_parts(engine)
    if harmonics is not None:
        parts, balance = _selected(engine, parts, balance, harmonics)
    return combine(lead, parts, balance, scales, balance_scale)


def combine(
    lead_rad: np.ndarray,
    parts: np.ndarray,
    balance: tuple[np.ndarray, np.ndarray],
    scales: np.ndarray,
    balance_scale: np.ndarray | float,
) -> np.ndarray:
    """Σ_s scales_s parts_s + ω² U_b Σ_j (cos α_j, sin α_j) balance_j, (..., H, 6): the force
    harmonics from the unit parts of :func:`force_parts` (or some harmonics of them)."""
    # einsum's own loops rather than a BLAS product: a design's harmonics then do not depend, to
    # the last bit, on the batch it is evaluated in.
    trig = np.concatenate([np.cos(lead_rad), np.sin(lead_rad)], axis=-1)  # (..., 2 n_cyl)
    real, imag = balance
    out = np.empty((*trig.shape[:-1], *real.shape[1:]), dtype=complex)
    out.real = np.einsum("...j,jkc->...kc", trig, real)
    out.imag = np.einsum("...j,jkc->...kc", trig, imag)
    out *= np.asarray(balance_scale)[..., None, None]
    out += np.einsum("...j,jkc->...kc", scales, parts)
    return out


def force_mean(engine: EngineSpec | Sequence[EngineSpec]) -> np.ndarray:
    """Mean F_0 of f(t) over its period, (6,) or (B, 6) for a sequence of engines.

    The balance masses have no mean (a pure first order), so the mean does not depend on the
    lead angles: it is the mean gas torque of a cycle, zero for the paper engine.
    """
    means, _, _, scales, _ = force_parts(engine)
    return np.asarray(scales) @ means


def force_spectrum(
    engine: EngineSpec, leads_deg: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(half orders (H,), F_h (..., H, 6) complex, mean (6,)): f = mean + Re Σ_h F_h e^{ihωt/2}.

    Without a pressure cycle the half orders are the even numbers 2 … 12 (engine orders 1 … 6).
    """
    if not isinstance(engine, EngineSpec):
        raise ValueError(f"engine must be an EngineSpec, got {type(engine).__name__}")
    return half_orders(engine), force_harmonics(leads_deg, engine), force_mean(engine)
