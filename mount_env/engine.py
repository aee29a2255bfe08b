"""The engine: a frozen specification of the block, its crank train and its mounts' rubber.

Field names follow ``MODEL.md`` section 2. Every value the paper leaves out is a field here, never a
literal in the physics, so that users can change it with :func:`dataclasses.replace`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import cached_property
from typing import TypeVar

import numpy as np

__all__ = ["PAPER_ENGINE", "EngineSpec", "cached", "derived_masses"]

_T = TypeVar("_T")


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"EngineSpec.{name} must be a finite number > 0, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"EngineSpec.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class EngineSpec:
    """An inline engine on elastomeric mounts (MODEL.md section 2).

    All quantities are SI; angles are in degrees. The block is a rigid body whose body frame sits at
    its mass centre: X along the cylinder axis, Z along the crank axis, Y completing the frame.
    """

    mass_kg: float = 250.0
    """Mass m of the whole engine."""
    inertia_kg_m2: tuple[tuple[float, float, float], ...] = (
        (11.0, 0.0, 0.0),
        (0.0, 15.0, 0.0),
        (0.0, 0.0, 9.0),
    )
    """Inertia tensor J about the mass centre in the body frame (assumed: diag(11, 15, 9))."""
    n_cylinders: int = 4
    """Number of cylinders n, in line (V-angle 0)."""
    crank_phases_deg: tuple[float, ...] = (0.0, 180.0, 180.0, 0.0)
    """Crank-throw phase of cylinders 1..n (firing order 1-3-4-2, delta = 180 deg)."""
    cylinder_pitch_m: float = 0.090
    """Cylinder spacing along Z; cylinder j sits at z_j = (j - (n + 1)/2) * pitch (assumed)."""
    rotating_mass_kg: float = 1.935
    """Rotating mass per cylinder m_rot (Table 2 as printed)."""
    reciprocating_mass_kg: float = 2.94
    """Reciprocating mass per cylinder m_rec (Table 2 as printed)."""
    piston_mass_kg: float = 1.5
    """Piston mass m_p in the slap formula (m_3 of Table 2)."""
    crank_radius_m: float = 0.030
    """Crank radius r."""
    rod_length_m: float = 0.120
    """Connecting-rod length L."""
    speed_rad_s: float = 159.0
    """Crank speed omega (Table 2 as printed; 2500 rpm would be 261.8 rad/s)."""
    gas_pressure_pa: float = 500e3
    """Constant cylinder pressure p_gas used by the piston-slap formula."""
    bore_m: float = 0.080
    """Cylinder bore D (assumed)."""
    balance_mass_radius_kg_m: float = 1.935 * 0.030
    """Balance mass times radius per throw U_b (assumed m_rot * r)."""
    mount_stiffness_n_m: tuple[float, float, float] = (35e3, 79e3, 35e3)
    """Local stiffness (k_x, k_y, k_z) of each mount along its own axes."""
    mount_damping_s: float = 0.005
    """Stiffness-proportional damping beta_d of each mount: C_i = beta_d K_i (assumed)."""

    def __post_init__(self) -> None:
        for name in (
            "mass_kg",
            "rotating_mass_kg",
            "reciprocating_mass_kg",
            "piston_mass_kg",
            "crank_radius_m",
            "rod_length_m",
            "speed_rad_s",
            "bore_m",
        ):
            _positive(name, float(getattr(self, name)))
        for name in (
            "cylinder_pitch_m",
            "gas_pressure_pa",
            "balance_mass_radius_kg_m",
            "mount_damping_s",
        ):
            _non_negative(name, float(getattr(self, name)))
        if not isinstance(self.n_cylinders, int | np.integer) or self.n_cylinders < 1:
            raise ValueError(
                f"EngineSpec.n_cylinders must be an integer >= 1, got {self.n_cylinders!r}"
            )
        phases = tuple(float(p) for p in self.crank_phases_deg)
        if len(phases) != self.n_cylinders or not all(math.isfinite(p) for p in phases):
            raise ValueError(
                f"EngineSpec.crank_phases_deg must hold n_cylinders={self.n_cylinders} finite "
                f"angles, got {self.crank_phases_deg!r}"
            )
        stiffness = tuple(float(k) for k in self.mount_stiffness_n_m)
        if len(stiffness) != 3:
            raise ValueError(
                "EngineSpec.mount_stiffness_n_m must hold three values (k_x, k_y, k_z), "
                f"got {self.mount_stiffness_n_m!r}"
            )
        for axis, k in zip("xyz", stiffness, strict=True):
            if not (math.isfinite(k) and k > 0.0):
                raise ValueError(
                    f"EngineSpec.mount_stiffness_n_m[{'xyz'.index(axis)}] (k_{axis}) must be a "
                    f"finite number > 0, got {k!r}"
                )
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise ValueError(
                f"EngineSpec.inertia_kg_m2 must be a finite 3x3 matrix, got {self.inertia_kg_m2!r}"
            )
        if not np.allclose(inertia, inertia.T, rtol=1e-12, atol=0.0):
            raise ValueError(
                f"EngineSpec.inertia_kg_m2 must be symmetric, got {inertia.tolist()!r}"
            )
        smallest = float(np.linalg.eigvalsh(inertia)[0])
        if not smallest > 0.0:
            raise ValueError(
                "EngineSpec.inertia_kg_m2 must be positive definite (all eigenvalues > 0), "
                f"got smallest eigenvalue {smallest!r} for {inertia.tolist()!r}"
            )
        if not self.crank_radius_m < self.rod_length_m:
            raise ValueError(
                "EngineSpec crank_radius_m / rod_length_m (lambda) must be < 1, got "
                f"{self.crank_radius_m!r} / {self.rod_length_m!r} = "
                f"{self.crank_radius_m / self.rod_length_m!r}"
            )
        # Normalise sequences to plain tuples of floats so that equal specs hash equally.
        object.__setattr__(self, "crank_phases_deg", phases)
        object.__setattr__(self, "mount_stiffness_n_m", stiffness)
        object.__setattr__(
            self, "inertia_kg_m2", tuple(tuple(float(v) for v in row) for row in inertia)
        )

    # Derived quantities. cached_property writes to __dict__, which a frozen dataclass allows.
    @property
    def lambda_ratio(self) -> float:
        """lambda = r / L."""
        return self.crank_radius_m / self.rod_length_m

    @property
    def fourier_constants(self) -> tuple[float, float, float]:
        """(A2, A4, A6) of the reciprocating-inertia series in lambda."""
        lam = self.lambda_ratio
        a2 = lam + lam**3 / 4.0 + 15.0 * lam**5 / 128.0
        a4 = lam**3 / 4.0 + 3.0 * lam**5 / 16.0
        a6 = 9.0 * lam**5 / 128.0
        return a2, a4, a6

    @property
    def cylinder_z_m(self) -> np.ndarray:
        """Z position of each cylinder's crank throw, symmetric about the mass centre."""
        j = np.arange(1, self.n_cylinders + 1, dtype=float)
        return (j - (self.n_cylinders + 1) / 2.0) * self.cylinder_pitch_m

    @cached_property
    def mass_matrix(self) -> np.ndarray:
        """M = blockdiag(m I3, J), 6x6."""
        m = np.zeros((6, 6))
        m[:3, :3] = np.eye(3) * self.mass_kg
        m[3:, 3:] = np.asarray(self.inertia_kg_m2)
        m.setflags(write=False)
        return m

    def as_dict(self) -> dict[str, object]:
        """Plain-Python view of every field, for JSON records."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def cached(engine: EngineSpec, key: str, build: Callable[[EngineSpec], _T]) -> _T:
    """Arrays derived from an engine, computed once and kept on the immutable spec itself.

    Hashing a whole EngineSpec for an lru_cache costs microseconds on every call; the instance's
    own ``__dict__`` costs nothing, and a spec made by ``dataclasses.replace`` starts empty.
    """
    store = engine.__dict__.setdefault("_derived", {})
    if key not in store:
        store[key] = build(engine)
    return store[key]


def derived_masses(
    m1_kg: float,
    m2_kg: float,
    m3_kg: float,
    a_m: float,
    b_m: float,
    c_m: float,
    crank_radius_m: float,
    rod_length_m: float,
) -> tuple[float, float]:
    """Rotating and reciprocating mass per cylinder from the paper's formulas (eq. 2 notes).

    m_rot = m1 c / r + m2 b / L and m_rec = m3 + m2 a / L. With Table 2's inputs these give about
    1.53 kg and 1.83 kg, not the printed 1.935 kg and 2.94 kg that ``PAPER_ENGINE`` uses.
    """
    values = {
        "m1_kg": m1_kg,
        "m2_kg": m2_kg,
        "m3_kg": m3_kg,
        "a_m": a_m,
        "b_m": b_m,
        "c_m": c_m,
        "crank_radius_m": crank_radius_m,
        "rod_length_m": rod_length_m,
    }
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"derived_masses: {name} must be a finite number > 0, got {value!r}")
    m_rot = m1_kg * c_m / crank_radius_m + m2_kg * b_m / rod_length_m
    m_rec = m3_kg + m2_kg * a_m / rod_length_m
    return m_rot, m_rec


PAPER_ENGINE = EngineSpec()
"""The case-study engine of the paper (Table 2) with MODEL.md's assumptions."""
