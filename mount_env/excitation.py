"""Forces on the block: inertia of the crank train, balance masses and piston slap (MODEL.md §3).

The time-domain force is the single statement of the physics. The harmonic solver takes its Fourier
coefficients by FFT, and the RK45 reference integrates it directly, so the two share one model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from functools import lru_cache

import numpy as np

from .engine import EngineSpec, cached

__all__ = [
    "MAX_ORDER",
    "force_harmonics",
    "force_parts",
    "generalized_force",
]

MAX_ORDER = 6
"""Highest engine order in the force: the A6 cos 6ψ term of the reciprocating series."""

_N_SAMPLES = 32
"""Samples per revolution for the FFT; exact because 32 > 2 * MAX_ORDER."""


def _wrench(points: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Stack forces (..., 3) applied at points (..., 3) into (force, moment about origin)."""
    return np.concatenate([forces, np.cross(points, forces)], axis=-1)


def _crank_train_force(psi: np.ndarray, engine: EngineSpec) -> np.ndarray:
    """Inertia and slap wrench of each cylinder, shape (..., n_cyl, 6), for crank angles psi."""
    w2 = engine.speed_rad_s**2
    r = engine.crank_radius_m
    lam = engine.lambda_ratio
    a2, a4, a6 = engine.fourier_constants
    m_rot, m_rec = engine.rotating_mass_kg, engine.reciprocating_mass_kg
    cos, sin = np.cos(psi), np.sin(psi)

    f_x = (m_rot + m_rec) * r * w2 * cos + m_rec * r * w2 * (
        a2 * np.cos(2 * psi) - a4 * np.cos(4 * psi) + a6 * np.cos(6 * psi)
    )
    f_y = m_rot * r * w2 * sin
    gas_force = np.pi / 4.0 * engine.bore_m**2 * engine.gas_pressure_pa
    f_slap = (
        lam * sin * (gas_force - engine.piston_mass_kg * r * w2 * (cos + lam * np.cos(2 * psi)))
    )

    z = np.broadcast_to(engine.cylinder_z_m, psi.shape)
    zeros = np.zeros_like(psi)
    axis_point = np.stack([zeros, zeros, z], axis=-1)
    pin_point = np.stack([zeros + engine.rod_length_m, zeros, z], axis=-1)
    inertia = _wrench(axis_point, np.stack([f_x, f_y, zeros], axis=-1))
    slap = _wrench(pin_point, np.stack([zeros, f_slap, zeros], axis=-1))
    return inertia + slap


def _balance_force(psi: np.ndarray, lead_rad: np.ndarray, engine: EngineSpec) -> np.ndarray:
    """Wrench of each throw's balance mass, (..., n_cyl, 6); lead 0 is opposite the crank pin."""
    angle = psi + np.pi + lead_rad
    amplitude = engine.balance_mass_radius_kg_m * engine.speed_rad_s**2
    z = np.broadcast_to(engine.cylinder_z_m, angle.shape)
    zeros = np.zeros_like(angle)
    point = np.stack([zeros, zeros, z], axis=-1)
    force = np.stack([amplitude * np.cos(angle), amplitude * np.sin(angle), zeros], axis=-1)
    return _wrench(point, force)


def _lead_angles(lead_angles_deg: np.ndarray, engine: EngineSpec) -> np.ndarray:
    lead = np.asarray(lead_angles_deg, dtype=float)
    if lead.shape[-1:] != (engine.n_cylinders,):
        raise ValueError(
            f"lead_angles_deg must have a last axis of length n_cylinders={engine.n_cylinders}, "
            f"got shape {lead.shape}"
        )
    return np.deg2rad(lead)


def generalized_force(
    t_s: np.ndarray | float, lead_angles_deg: np.ndarray, engine: EngineSpec
) -> np.ndarray:
    """Generalised force f(t) = (F_x, F_y, F_z, M_x, M_y, M_z) about the mass centre.

    ``t_s`` has shape (N,) (or is a scalar) and ``lead_angles_deg`` shape (..., n_cyl); the result
    has shape (..., N, 6) (or (..., 6) for a scalar time).
    """
    t = np.asarray(t_s, dtype=float)
    lead = _lead_angles(lead_angles_deg, engine)
    phases = np.deg2rad(np.asarray(engine.crank_phases_deg))
    # psi: (N, n_cyl); lead broadcast to (..., 1, n_cyl).
    psi = engine.speed_rad_s * t[..., None] + phases
    train = _crank_train_force(psi, engine).sum(axis=-2)
    balance = _balance_force(psi, lead[..., None, :] if t.ndim else lead, engine).sum(axis=-2)
    return train + balance


def _harmonic_basis(engine: EngineSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """FFT of the lead-independent force and of each throw's balance force at leads 0 and 90 deg.

    The balance force is linear in (cos α_j, sin α_j), so F_k(α) = base + cos α · C + sin α · S
    holds exactly. Returns (mean (6,), base (K, 6), C (n_cyl, K, 6), S (n_cyl, K, 6)) with K orders.
    """
    tau = 2.0 * np.pi * np.arange(_N_SAMPLES) / _N_SAMPLES
    phases = np.deg2rad(np.asarray(engine.crank_phases_deg))
    psi = tau[:, None] + phases  # (N, n_cyl)
    train = _crank_train_force(psi, engine).sum(axis=-2)  # (N, 6)
    zero = _balance_force(psi, np.zeros_like(psi), engine)  # (N, n_cyl, 6)
    quarter = _balance_force(psi, np.full_like(psi, np.pi / 2.0), engine)

    def orders(samples: np.ndarray) -> np.ndarray:
        # f(t) = Re sum_k F_k e^{ik tau}  =>  F_k = 2 fft_k / N for k >= 1.
        spectrum = np.fft.rfft(samples, axis=0) * (2.0 / _N_SAMPLES)
        return np.moveaxis(spectrum[1 : MAX_ORDER + 1], 0, -2)

    mean = (train.mean(axis=0) + zero.sum(axis=1).mean(axis=0)).real
    # Residual mean of the balance force is zero for any lead: a pure first-order term.
    base = orders(train)
    cos_part = orders(zero)  # (n_cyl, K, 6)
    sin_part = orders(quarter)
    for array in (mean, base, cos_part, sin_part):
        array.setflags(write=False)
    return mean, base, cos_part, sin_part


_SCALES = ("rotating_mass_kg", "reciprocating_mass_kg", "piston_mass_kg", "gas_pressure_pa")
"""The force is linear in ω²·m_rot, ω²·m_rec, ω²·m_p, p_gas and (balance) ω²·U_b."""


def _scale_coefficients(engines: Sequence[EngineSpec]) -> tuple[np.ndarray, np.ndarray]:
    """Per engine: (ω² m_rot, ω² m_rec, ω² m_p, p_gas), shape (B, 4), and ω² U_b, shape (B,)."""
    rows = np.array(
        [
            (
                e.speed_rad_s,
                e.rotating_mass_kg,
                e.reciprocating_mass_kg,
                e.piston_mass_kg,
                e.gas_pressure_pa,
                e.balance_mass_radius_kg_m,
            )
            for e in engines
        ]
    )
    w2 = rows[:, 0] ** 2
    scales = np.column_stack([w2 * rows[:, 1], w2 * rows[:, 2], w2 * rows[:, 3], rows[:, 4]])
    return scales, w2 * rows[:, 5]


def _geometry(engine: EngineSpec) -> tuple:
    """What the unit force parts depend on: everything in the force but its scale parameters."""
    return (
        engine.n_cylinders,
        engine.crank_phases_deg,
        engine.cylinder_pitch_m,
        engine.crank_radius_m,
        engine.rod_length_m,
        engine.bore_m,
    )


@lru_cache(maxsize=32)
def _unit_parts(geometry: tuple) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Harmonics of the force per unit of each scale parameter, from the one force function.

    Returns (parts (4, K, 6) for ω² m_rot, ω² m_rec, ω² m_p and p_gas; the real and imaginary
    balance parts (2 n_cyl, K, 6) per unit ω² U_b for cos α_j and sin α_j). The FFT of the
    time-domain force at a few valid engines, differenced, isolates each part: the force is
    linear in each scale.
    """
    n, phases, pitch, r, rod, bore = geometry
    unit = {name: 1.0 for name in _SCALES} | {"gas_pressure_pa": 0.0}
    reference = EngineSpec(
        n_cylinders=n,
        crank_phases_deg=phases,
        cylinder_pitch_m=pitch,
        crank_radius_m=r,
        rod_length_m=rod,
        bore_m=bore,
        speed_rad_s=1.0,
        balance_mass_radius_kg_m=1.0,
        **unit,
    )
    _, base, cos_part, sin_part = _harmonic_basis(reference)
    parts = np.stack(
        [
            _harmonic_basis(replace(reference, **{name: unit[name] + 1.0}))[1] - base
            for name in _SCALES
        ]
    )
    balance = np.concatenate([cos_part, sin_part])
    # Real and imaginary parts, contiguous: two real einsums beat one complex einsum threefold.
    balance = (np.ascontiguousarray(balance.real), np.ascontiguousarray(balance.imag))
    for array in (parts, *balance):
        array.setflags(write=False)
    return parts, balance


def _shared_scales(engine: EngineSpec) -> tuple:
    scales, balance_scale = _scale_coefficients((engine,))  # the batch path's own arithmetic
    return (*_unit_parts(_geometry(engine)), scales[0], balance_scale[0])


def force_parts(
    engine: EngineSpec | Sequence[EngineSpec],
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
    """(parts (4, K, 6), balance parts (real, imaginary) (2 n_cyl, K, 6), scales (4,) or (B, 4),
    ω² U_b () or (B,)).

    The force harmonics are Σ_j scales_j parts_j + ω² U_b Σ_j (cos α, sin α)_j balance_j; a
    sequence of engines gives one row of scales per design and must share the crank geometry.
    """
    if isinstance(engine, EngineSpec):
        return cached(engine, "force_scales", _shared_scales)
    engines = tuple(engine)
    geometry = _geometry(engines[0])
    if any(_geometry(e) != geometry for e in engines[1:]):
        raise ValueError(
            "engine: engines evaluated in one batch must share n_cylinders, crank_phases_deg, "
            "cylinder_pitch_m, crank_radius_m, rod_length_m and bore_m"
        )
    return (*_unit_parts(geometry), *_scale_coefficients(engines))


def force_harmonics(
    lead_angles_deg: np.ndarray, engine: EngineSpec | Sequence[EngineSpec]
) -> np.ndarray:
    """Complex harmonics F_k, k = 1..MAX_ORDER, of f(t) = Re Σ F_k e^{ikωt}: shape (..., K, 6).

    ``engine`` is one engine, or one per design (a sequence as long as the batch) sharing a crank
    geometry. Either way every design's harmonics come from the same sums in the same order, so
    a design gives the same bits alone, in a batch, or beside other engines.
    """
    first = engine if isinstance(engine, EngineSpec) else next(iter(engine))
    lead = _lead_angles(lead_angles_deg, first)
    if not isinstance(engine, EngineSpec) and (lead.ndim != 2 or len(engine) != lead.shape[0]):
        raise ValueError(
            f"engine: a sequence of engines needs one engine per design; got {len(engine)} "
            f"engines for lead angles of shape {lead.shape}"
        )
    parts, balance, scales, balance_scale = force_parts(engine)
    # einsum's own loops rather than a BLAS product: a design's harmonics then do not depend, to
    # the last bit, on the batch it is evaluated in.
    trig = np.concatenate([np.cos(lead), np.sin(lead)], axis=-1)  # (..., 2 n_cyl)
    real, imag = balance
    out = np.empty((*trig.shape[:-1], *real.shape[1:]), dtype=complex)
    out.real = np.einsum("...j,jkc->...kc", trig, real)
    out.imag = np.einsum("...j,jkc->...kc", trig, imag)
    out *= np.asarray(balance_scale)[..., None, None]
    out += np.einsum("...j,jkc->...kc", scales, parts)
    return out


def force_mean(engine: EngineSpec) -> np.ndarray:
    """Mean of f(t) over a revolution (zero for the paper engine); the harmonic model drops it."""
    return cached(engine, "harmonic_basis", _harmonic_basis)[0]
