"""Engine presets: the paper's engine and six car powertrains (docs/model.md §13).

Why a module of its own: a preset is data plus provenance. Every value of every preset carries
its source (a manufacturer's data sheet, a paper, the model's own §10 cycle) or is marked
*assumed* with the reasoning, in :data:`PRESETS`; the engine table of the manual
(docs/engines.md) is rendered from those records (:func:`readme_table`) and a test keeps the two
equal.

Conventions shared by the car presets (all *assumed* where no source is named):

- The body frame is the powertrain's (engine + gearbox) mass centre: X up, Z along the crank
  from the timing end to the flywheel (gearbox) end, Y = Z × X. The crank turns about +Z
  (clockwise seen from the timing end, the usual direction). The gearbox makes the mass centre
  sit towards the flywheel end and above the crank axis, so the cylinders sit at negative z and
  the crank axis below the mass centre (``crank_axis_m`` = (x_c < 0, 0)).
- Firing angles follow from the firing order at even intervals of 720°/n; the throw phases are
  the crank's own layout, and every pair satisfies the TDC rule (θ_f + φ − γ) mod 360 = 0.
- Balance masses (U_b per cylinder, at lead angle 0 opposite its pin): inline engines balance
  the rotating mass only, U_b = m_rot r (the inline four's and six's primary reciprocating forces
  cancel between cylinders; the three's primary couple is left, as on engines without a balance
  shaft). V engines carry U_b = (m_rot + m_rec/2) r per cylinder: the forward-rotating half of
  each cylinder's primary force is balanced too, which for a 90° V8 is the textbook full
  counterweight of a throw, (2 m_rot + m_rec) r for its two cylinders.
- m_rot is two thirds of the connecting rod (its big end), m_rec the piston assembly plus a third
  of the rod, m_p the piston assembly; values are scaled from the mass class of [chrysler-2.4].
- Mounts: one rubber for the three mounts of a preset, compression (k_x) to shear (k_y, k_z)
  2.5 : 1, the vertical rate chosen so that three mounts alone give √(3 k_x / m) / 2π ≈ 11–12 Hz
  (13–14 Hz on the three-mount layout of tests/test_presets.py, where bounce couples with pitch),
  in the 10⁵–10⁶ N/m class of car mounts [mount-194]. Damping β_d = 2.4e-4 s gives the loss factor
  η = β_d ω ≈ 0.15 of filled rubber at the second order of 3000 rpm (lighter at the rigid-body
  modes, heavier at high orders: the model has one viscous parameter).
- The cylinder pressure is the §10 synthetic gasoline cycle with the engine's own rod ratio and
  compression ratio [model-10] (the i4-car uses §10's ε = 10.5 exactly); ``gas_pressure_pa`` is
  then unused and left at its default.
- Speed: the reference ``speed_rad_s`` is 3000 rpm; :data:`SPEED_RANGES_RAD_S` spans a typical
  idle to the rated-power (or maximum) speed, for scenario sweeps.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from types import MappingProxyType

from .engine import PAPER_ENGINE, EngineSpec
from .pressure import synthetic_pressure_cycle

__all__ = [
    "ENGINES",
    "PRESETS",
    "REFERENCES",
    "SPEED_RANGES_RAD_S",
    "PresetInfo",
    "firing_angles_from_order",
    "readme_table",
    "rpm_to_rad_s",
]


def rpm_to_rad_s(rpm: float) -> float:
    """Crank speed in rad/s for a speed in revolutions per minute."""
    return float(rpm) * 2.0 * math.pi / 60.0


def firing_angles_from_order(firing_order: Sequence[int]) -> tuple[float, ...]:
    """θ_f per cylinder (index order) for an evenly spaced firing order, cylinder numbers from 1.

    The k-th cylinder of the order fires at k·720°/n after the first: e.g. (1, 3, 4, 2) gives
    cylinders 1–4 the angles (0, 540, 180, 360).
    """
    order = list(firing_order)
    n = len(order)
    integers = all(isinstance(c, int) and not isinstance(c, bool) for c in order)
    if not integers or sorted(order) != list(range(1, n + 1)):
        raise ValueError(
            f"firing_order must name each cylinder 1..{n} exactly once, got {list(firing_order)!r}"
        )
    angles = [0.0] * n
    for k, cylinder in enumerate(order):
        angles[cylinder - 1] = k * 720.0 / n
    return tuple(angles)


REFERENCES: Mapping[str, str] = MappingProxyType(
    {
        "paper": "Ramachandran & Padmanaban, Table 2, as adopted in docs/model.md §2.",
        "model-10": "docs/model.md §10: single-zone synthetic gasoline cycle (κ = 1.32, 1 bar "
        "intake, Π = 5, Wiebe burn from −15° over 50°).",
        "ford-1.0": "Ford 1.0 EcoBoost (Fox) data: 71.9 × 82.0 mm, 999 cc, firing order 1-2-3, "
        "compression ratio 10.0:1, 125 PS at 6000 rpm, engine weight 97 kg.",
        "ford-sigma": "Ford 1.6 Duratec Ti-VCT (Sigma) data: 79.0 × 81.4 mm, 1596 cc, 123 hp at "
        "6000 rpm, dry weight 90 kg; inline-four firing order 1-3-4-2.",
        "bmw-n52": "BMW N52B30 data: 85.0 × 88.0 mm, 2996 cc, maximum engine speed 7000 rpm; the "
        "BMW M52B20 straight-six data sheet: firing order 1-5-3-6-2-4, weight ~158 kg.",
        "gm-hfv6": "GM/Holden 3.2 L Alloytec (High Feature) V6 service data: 60° V6, 89.0 × 85.6 "
        "mm, 3195 cc, compression ratio 10.2:1, firing order 1-2-3-4-5-6, connecting rod 150.4 mm, "
        "169 kW.",
        "gm-ls": "GM Gen III/IV small-block V8 data: bore spacing 4.400 in, bank offset 0.9488 in, "
        "connecting rod 6.098 in, firing order 1-8-7-2-6-5-4-3, dry weight 182–210 kg; LS3 "
        "103.25 × 92.0 mm, 6162 cc, compression ratio 10.7:1.",
        "chrysler-2.4": "Chrysler 2.4 L (87.5 mm bore) service data: piston 345–355 g, connecting "
        "rod 566 g (the mass class the assumed piston and rod masses are scaled from).",
        "mount-194": "Mehmedov, Hristov & Tenev, 'Dynamic stiffness determination of a modified "
        "engine mount', AIP Conf. Proc. 2439, 020008 (2021): average static stiffness of a car "
        "engine mount 194 N/mm (maximum 238 N/mm).",
    }
)
"""Citations behind the ``[key]`` markers of :attr:`PresetInfo.sources`."""


@dataclass(frozen=True)
class PresetInfo:
    """One preset and its provenance.

    ``sources`` maps every ``EngineSpec`` field to where its value comes from: text naming one or
    more ``[key]`` of :data:`REFERENCES`, or starting with ``*assumed*`` and saying why.
    """

    name: str
    engine: EngineSpec
    description: str
    layout: str
    """Cylinder layout and crank, e.g. ``"inline, flat-plane crank"``."""
    speed_range_rad_s: tuple[float, float]
    """Idle to high speed (rad/s), for speed scenarios; ``engine.speed_rad_s`` lies inside."""
    sources: Mapping[str, str]
    speed_range_source: str
    firing_order: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))


# ---------------------------------------------------------------------------------------------
# Shared helpers for the car presets
# ---------------------------------------------------------------------------------------------

_REFERENCE_RPM = 3000.0
_COMPRESSION_TO_SHEAR = 2.5
_DAMPING_S = 2.4e-4  # η = β_d ω ≈ 0.15 at 2 × 3000 rpm


def _inertia(jxx: float, jyy: float, jzz: float, jxz: float) -> tuple[tuple[float, ...], ...]:
    return ((jxx, 0.0, jxz), (0.0, jyy, 0.0), (jxz, 0.0, jzz))


def _mounts(vertical_n_m: float) -> tuple[float, float, float]:
    shear = vertical_n_m / _COMPRESSION_TO_SHEAR
    return (vertical_n_m, shear, shear)


def _cycle(compression_ratio: float, crank_radius_m: float, rod_length_m: float):
    return synthetic_pressure_cycle(
        compression_ratio=compression_ratio,
        polytropic_exponent=1.32,
        intake_pa=1e5,
        combustion_ratio=5.0,
        burn_start_deg=-15.0,
        burn_duration_deg=50.0,
        rod_ratio=crank_radius_m / rod_length_m,
    )


def _inline_z(n: int, pitch_m: float, offset_m: float) -> tuple[float, ...]:
    return tuple(round((j - (n - 1) / 2.0) * pitch_m + offset_m, 12) for j in range(n))


def _v_z(n_throws: int, pitch_m: float, bank_offset_m: float, offset_m: float):
    """Cylinders 2k+1 and 2k+2 share throw k: the odd one bank_offset/2 ahead, the even behind."""
    z: list[float] = []
    for k in range(n_throws):
        centre = (k - (n_throws - 1) / 2.0) * pitch_m + offset_m
        z += [round(centre - bank_offset_m / 2.0, 12), round(centre + bank_offset_m / 2.0, 12)]
    return tuple(z)


_COMMON_SOURCES = {
    "inertia_kg_m2": "*assumed*: powertrain inertia of the class of published 6-DOF mount models "
    "(roll about the crank smallest); the product J_xz > 0 puts the gearbox low at the flywheel "
    "end and tilts the torque roll axis a few degrees off the crank",
    "gas_pressure_pa": "unused: the pressure cycle replaces the constant pressure (default kept)",
    "mount_stiffness_n_m": "*assumed*: k_x (compression, vertical at zero mount angles) such that "
    "√(3 k_x / m) / 2π ≈ 11–12 Hz, shear k_y = k_z = k_x / 2.5; 10⁵–10⁶ N/m class [mount-194]",
    "mount_damping_s": "*assumed*: loss factor η = β_d ω ≈ 0.15 (filled rubber) at the second "
    "order of 3000 rpm",
    "speed_rad_s": "*assumed*: reference speed 3000 rpm",
    "gravity_m_s2": "default: g = 9.81 m/s² downwards, the cylinders upright (X up)",
    "mount_stiffness_factors": "default None: the nominal mounts (tolerance scenarios of the "
    "robust problems set it)",
    "side_force_couple": "§9: the side thrust is returned through the crank as a torque (every "
    "car preset)",
    "crank_axis_m": "*assumed*: crank axis below the powertrain's mass centre (x_c < 0), in its "
    "vertical plane (y_c = 0)",
}


def _sources(**specific: str) -> dict[str, str]:
    """The common car sources overridden by the preset's own (tests check every field is there)."""
    merged = dict(_COMMON_SOURCES)
    merged.update(specific)
    return merged


# ---------------------------------------------------------------------------------------------
# The presets
# ---------------------------------------------------------------------------------------------


def _paper() -> PresetInfo:
    model2 = "[paper]"
    sources = {
        "mass_kg": f"{model2} Table 2",
        "inertia_kg_m2": "*assumed* (docs/model.md §2)",
        "n_cylinders": f"{model2} Table 2",
        "crank_phases_deg": f"{model2}: firing order 1-3-4-2, δ = 180° (§7.5)",
        "cylinder_pitch_m": "*assumed* (docs/model.md §2)",
        "rotating_mass_kg": f"{model2} Table 2 as printed (§7.1)",
        "reciprocating_mass_kg": f"{model2} Table 2 as printed (§7.1)",
        "piston_mass_kg": f"{model2} Table 2 (m₃)",
        "crank_radius_m": f"{model2} Table 2",
        "rod_length_m": f"{model2} Table 2",
        "speed_rad_s": f"{model2} Table 2 as printed (§7.2)",
        "gas_pressure_pa": f"{model2} Table 2",
        "bore_m": "*assumed* (docs/model.md §2)",
        "balance_mass_radius_kg_m": "*assumed*: m_rot r (docs/model.md §2)",
        "mount_stiffness_n_m": f"{model2} Table 2",
        "mount_damping_s": "*assumed* (docs/model.md §7.4)",
    }
    for f in fields(EngineSpec):
        sources.setdefault(f.name, "default: the paper's model (docs/model.md §9 defaults)")
    return PresetInfo(
        name="paper",
        engine=PAPER_ENGINE,
        description="The paper's four-cylinder engine on soft mounts, constant gas pressure",
        layout="inline, flat-plane crank",
        speed_range_rad_s=(159.0, rpm_to_rad_s(2500.0)),
        speed_range_source="[paper]: the two speeds Table 2 prints, 159 rad/s and 2500 rpm (§7.2)",
        sources=sources,
        firing_order=(1, 3, 4, 2),
    )


def _i3_car() -> PresetInfo:
    bore, stroke, rod = 0.0719, 0.0820, 0.137
    r = stroke / 2.0
    m_rot, m_rec, m_p = 0.30, 0.47, 0.32
    order = (1, 2, 3)
    engine = EngineSpec(
        mass_kg=140.0,
        inertia_kg_m2=_inertia(7.0, 7.5, 5.0, 0.4),
        n_cylinders=3,
        crank_phases_deg=(0.0, 120.0, 240.0),
        cylinder_pitch_m=0.080,
        rotating_mass_kg=m_rot,
        reciprocating_mass_kg=m_rec,
        piston_mass_kg=m_p,
        crank_radius_m=r,
        rod_length_m=rod,
        speed_rad_s=rpm_to_rad_s(_REFERENCE_RPM),
        bore_m=bore,
        balance_mass_radius_kg_m=m_rot * r,
        mount_stiffness_n_m=_mounts(2.75e5),
        mount_damping_s=_DAMPING_S,
        bank_angles_deg=(0.0, 0.0, 0.0),
        cylinder_z_m=_inline_z(3, 0.080, -0.10),
        crank_axis_m=(-0.07, 0.0),
        firing_angles_deg=firing_angles_from_order(order),
        pressure_cycle=_cycle(10.0, r, rod),
        secondary_balancer=0.0,
        side_force_couple=True,
    )
    sources = _sources(
        mass_kg="*assumed*: 97 kg engine [ford-1.0] + ~40 kg manual gearbox and fluids",
        n_cylinders="[ford-1.0]",
        crank_phases_deg="[ford-1.0]: throws at 120°, order 1-2-3",
        cylinder_pitch_m="*assumed*: bore spacing 80 mm (71.9 mm bore)",
        cylinder_z_m="*assumed*: 80 mm spacing, block centre 0.10 m from the mass centre towards "
        "the timing end",
        rotating_mass_kg="*assumed*: 2/3 of a 0.45 kg rod [chrysler-2.4] class",
        reciprocating_mass_kg="*assumed*: piston assembly 0.32 kg + 1/3 of the rod",
        piston_mass_kg="*assumed*: piston, pin and rings for a 71.9 mm bore [chrysler-2.4] class",
        crank_radius_m="[ford-1.0]: half the 82.0 mm stroke",
        rod_length_m="*assumed*: 137 mm (λ = 0.30)",
        bore_m="[ford-1.0]",
        balance_mass_radius_kg_m="*assumed*: m_rot r (rotating masses balanced, primary couple "
        "left)",
        bank_angles_deg="inline: all 0",
        firing_angles_deg="[ford-1.0]: order 1-2-3 at 240° intervals",
        pressure_cycle="[model-10] with ε = 10.0 [ford-1.0] and λ of this crank",
        secondary_balancer="none (a balancer acts on the second-order force, which a three "
        "cancels)",
    )
    return PresetInfo(
        name="i3-car",
        engine=engine,
        description="1.0 L three-cylinder gasoline engine (Ford 1.0 EcoBoost class), 240° firing",
        layout="inline, 120° crank",
        speed_range_rad_s=(rpm_to_rad_s(850.0), rpm_to_rad_s(6000.0)),
        speed_range_source="*assumed* idle 850 rpm; 6000 rpm rated-power speed [ford-1.0]",
        sources=sources,
        firing_order=order,
    )


def _i4_car(balancer: bool) -> PresetInfo:
    bore, stroke, rod = 0.0790, 0.0814, 0.136
    r = stroke / 2.0
    m_rot, m_rec, m_p = 0.32, 0.52, 0.36
    order = (1, 3, 4, 2)
    engine = EngineSpec(
        mass_kg=155.0,
        inertia_kg_m2=_inertia(8.0, 8.5, 5.5, 0.5),
        n_cylinders=4,
        crank_phases_deg=(0.0, 180.0, 180.0, 0.0),
        cylinder_pitch_m=0.084,
        rotating_mass_kg=m_rot,
        reciprocating_mass_kg=m_rec,
        piston_mass_kg=m_p,
        crank_radius_m=r,
        rod_length_m=rod,
        speed_rad_s=rpm_to_rad_s(_REFERENCE_RPM),
        bore_m=bore,
        balance_mass_radius_kg_m=m_rot * r,
        mount_stiffness_n_m=_mounts(3.0e5),
        mount_damping_s=_DAMPING_S,
        bank_angles_deg=(0.0, 0.0, 0.0, 0.0),
        cylinder_z_m=_inline_z(4, 0.084, -0.10),
        crank_axis_m=(-0.08, 0.0),
        firing_angles_deg=firing_angles_from_order(order),
        pressure_cycle=_cycle(10.5, r, rod),
        secondary_balancer=1.0 if balancer else 0.0,
        side_force_couple=True,
    )
    sources = _sources(
        mass_kg="*assumed*: 90 kg dry engine [ford-sigma] + ~65 kg gearbox, fluids and ancillaries",
        n_cylinders="[ford-sigma]",
        crank_phases_deg="[ford-sigma]: flat-plane crank (0°, 180°, 180°, 0°), order 1-3-4-2",
        cylinder_pitch_m="*assumed*: bore spacing 84 mm (79 mm bore)",
        cylinder_z_m="*assumed*: 84 mm spacing, block centre 0.10 m from the mass centre towards "
        "the timing end",
        rotating_mass_kg="*assumed*: 2/3 of a 0.48 kg rod [chrysler-2.4] class",
        reciprocating_mass_kg="*assumed*: piston assembly 0.36 kg + 1/3 of the rod",
        piston_mass_kg="*assumed*: piston, pin and rings for a 79 mm bore [chrysler-2.4] class",
        crank_radius_m="[ford-sigma]: half the 81.4 mm stroke",
        rod_length_m="*assumed*: 136 mm (λ = 0.30)",
        bore_m="[ford-sigma]",
        balance_mass_radius_kg_m="*assumed*: m_rot r (rotating masses balanced)",
        bank_angles_deg="inline: all 0",
        firing_angles_deg="[ford-sigma]: order 1-3-4-2 at 180° intervals",
        pressure_cycle="[model-10]: ε = 10.5 as §10 states, λ of this crank",
        secondary_balancer=(
            "*assumed*: a Lanchester pair cancelling the whole second-order force (s = 1)"
            if balancer
            else "none, as on the engine [ford-sigma]"
        ),
    )
    name = "i4-car-balancer" if balancer else "i4-car"
    description = "1.6 L gasoline inline four (Ford 1.6 Sigma class)"
    if balancer:
        description += " with a Lanchester second-order balancer"
    return PresetInfo(
        name=name,
        engine=engine,
        description=description,
        layout="inline, flat-plane crank" + (", Lanchester balancer" if balancer else ""),
        speed_range_rad_s=(rpm_to_rad_s(800.0), rpm_to_rad_s(6000.0)),
        speed_range_source="*assumed* idle 800 rpm; 6000 rpm rated-power speed [ford-sigma]",
        sources=sources,
        firing_order=order,
    )


def _i6() -> PresetInfo:
    bore, stroke, rod = 0.0850, 0.0880, 0.14435
    r = stroke / 2.0
    m_rot, m_rec, m_p = 0.37, 0.60, 0.42
    order = (1, 5, 3, 6, 2, 4)
    engine = EngineSpec(
        mass_kg=240.0,
        inertia_kg_m2=_inertia(24.0, 26.0, 9.0, 1.2),
        n_cylinders=6,
        crank_phases_deg=(0.0, 240.0, 120.0, 120.0, 240.0, 0.0),
        cylinder_pitch_m=0.091,
        rotating_mass_kg=m_rot,
        reciprocating_mass_kg=m_rec,
        piston_mass_kg=m_p,
        crank_radius_m=r,
        rod_length_m=rod,
        speed_rad_s=rpm_to_rad_s(_REFERENCE_RPM),
        bore_m=bore,
        balance_mass_radius_kg_m=m_rot * r,
        mount_stiffness_n_m=_mounts(4.0e5),
        mount_damping_s=_DAMPING_S,
        bank_angles_deg=(0.0,) * 6,
        cylinder_z_m=_inline_z(6, 0.091, -0.12),
        crank_axis_m=(-0.10, 0.0),
        firing_angles_deg=firing_angles_from_order(order),
        pressure_cycle=_cycle(10.5, r, rod),
        secondary_balancer=0.0,
        side_force_couple=True,
    )
    sources = _sources(
        mass_kg="*assumed*: ~160 kg engine ([bmw-n52] class) + ~80 kg longitudinal gearbox and "
        "fluids",
        n_cylinders="[bmw-n52]",
        crank_phases_deg="[bmw-n52]: mirror-symmetric 120° crank (1&6, 2&5, 3&4 paired), order "
        "1-5-3-6-2-4",
        cylinder_pitch_m="*assumed*: bore spacing 91 mm (85 mm bore)",
        cylinder_z_m="*assumed*: 91 mm spacing, block centre 0.12 m ahead of the mass centre "
        "(gearbox behind)",
        rotating_mass_kg="*assumed*: 2/3 of a 0.55 kg rod [chrysler-2.4] class",
        reciprocating_mass_kg="*assumed*: piston assembly 0.42 kg + 1/3 of the rod",
        piston_mass_kg="*assumed*: piston, pin and rings for an 85 mm bore [chrysler-2.4] class",
        crank_radius_m="[bmw-n52]: half the 88.0 mm stroke",
        rod_length_m="*assumed*: 144.35 mm (λ = 0.30)",
        bore_m="[bmw-n52]",
        balance_mass_radius_kg_m="*assumed*: m_rot r (rotating masses balanced)",
        bank_angles_deg="inline: all 0",
        firing_angles_deg="[bmw-n52]: order 1-5-3-6-2-4 at 120° intervals",
        pressure_cycle="[model-10] with λ of this crank (ε = 10.5 *assumed*)",
        secondary_balancer="none: an inline six has no free second-order force",
    )
    return PresetInfo(
        name="i6",
        engine=engine,
        description="3.0 L gasoline inline six (BMW N52 class), longitudinal",
        layout="inline, 120° crank",
        speed_range_rad_s=(rpm_to_rad_s(700.0), rpm_to_rad_s(7000.0)),
        speed_range_source="*assumed* idle 700 rpm; 7000 rpm maximum engine speed [bmw-n52]",
        sources=sources,
        firing_order=order,
    )


def _v6_60() -> PresetInfo:
    bore, stroke, rod = 0.0890, 0.0856, 0.1504
    r = stroke / 2.0
    m_rot, m_rec, m_p = 0.39, 0.64, 0.45
    order = (1, 2, 3, 4, 5, 6)
    banks = (-30.0, 30.0, -30.0, 30.0, -30.0, 30.0)
    engine = EngineSpec(
        mass_kg=235.0,
        inertia_kg_m2=_inertia(11.0, 12.0, 9.0, 0.6),
        n_cylinders=6,
        crank_phases_deg=(330.0, 270.0, 90.0, 30.0, 210.0, 150.0),
        cylinder_pitch_m=0.103,
        rotating_mass_kg=m_rot,
        reciprocating_mass_kg=m_rec,
        piston_mass_kg=m_p,
        crank_radius_m=r,
        rod_length_m=rod,
        speed_rad_s=rpm_to_rad_s(_REFERENCE_RPM),
        bore_m=bore,
        balance_mass_radius_kg_m=(m_rot + m_rec / 2.0) * r,
        mount_stiffness_n_m=_mounts(4.0e5),
        mount_damping_s=_DAMPING_S,
        bank_angles_deg=banks,
        cylinder_z_m=_v_z(3, 0.103, 0.030, -0.10),
        crank_axis_m=(-0.08, 0.0),
        firing_angles_deg=firing_angles_from_order(order),
        pressure_cycle=_cycle(10.2, r, rod),
        secondary_balancer=0.0,
        side_force_couple=True,
    )
    sources = _sources(
        mass_kg="*assumed*: ~165 kg engine + ~70 kg transverse automatic gearbox and fluids",
        n_cylinders="[gm-hfv6]",
        crank_phases_deg="derived: split-pin crank, the two pins of a throw 60° apart, so that "
        "firing is even at 120° on a 60° V [gm-hfv6]",
        cylinder_pitch_m="*assumed*: bore spacing 103 mm within a bank (89 mm bore)",
        cylinder_z_m="*assumed*: throws 103 mm apart, the odd bank 30 mm ahead of the even one, "
        "block centre 0.10 m from the mass centre towards the timing end",
        rotating_mass_kg="*assumed*: 2/3 of a 0.58 kg rod [chrysler-2.4] class",
        reciprocating_mass_kg="*assumed*: piston assembly 0.45 kg + 1/3 of the rod",
        piston_mass_kg="*assumed*: piston, pin and rings for an 89 mm bore [chrysler-2.4] class",
        crank_radius_m="[gm-hfv6]: half the 85.6 mm stroke",
        rod_length_m="[gm-hfv6]",
        bore_m="[gm-hfv6]",
        balance_mass_radius_kg_m="*assumed*: (m_rot + m_rec/2) r per cylinder, which balances "
        "the primary forces and couples of this crank completely",
        bank_angles_deg="[gm-hfv6]: 60° V, ±30° from vertical; odd cylinders on the −30° bank so "
        "that the split pins fire evenly in the crank's sense of rotation",
        firing_angles_deg="[gm-hfv6]: order 1-2-3-4-5-6 at 120° intervals",
        pressure_cycle="[model-10] with ε = 10.2 [gm-hfv6] and λ of this crank",
        secondary_balancer="none (§9 allows a balancer only on inline engines)",
    )
    return PresetInfo(
        name="v6-60",
        engine=engine,
        description="3.2 L 60° V6 gasoline engine (GM Alloytec class), even firing, transverse",
        layout="60° V, split-pin crank",
        speed_range_rad_s=(rpm_to_rad_s(700.0), rpm_to_rad_s(6500.0)),
        speed_range_source="*assumed* idle 700 rpm and 6500 rpm high speed",
        sources=sources,
        firing_order=order,
    )


def _v8_crossplane() -> PresetInfo:
    inch = 0.0254
    bore, stroke, rod = 0.10325, 0.0920, 6.098 * inch
    r = stroke / 2.0
    m_rot, m_rec, m_p = 0.42, 0.80, 0.60
    order = (1, 8, 7, 2, 6, 5, 4, 3)
    engine = EngineSpec(
        mass_kg=270.0,
        inertia_kg_m2=_inertia(26.0, 28.0, 11.0, 1.5),
        n_cylinders=8,
        crank_phases_deg=(45.0, 45.0, 135.0, 135.0, 315.0, 315.0, 225.0, 225.0),
        cylinder_pitch_m=4.400 * inch,
        rotating_mass_kg=m_rot,
        reciprocating_mass_kg=m_rec,
        piston_mass_kg=m_p,
        crank_radius_m=r,
        rod_length_m=rod,
        speed_rad_s=rpm_to_rad_s(_REFERENCE_RPM),
        bore_m=bore,
        balance_mass_radius_kg_m=(m_rot + m_rec / 2.0) * r,
        mount_stiffness_n_m=_mounts(5.0e5),
        mount_damping_s=_DAMPING_S,
        bank_angles_deg=(45.0, -45.0) * 4,
        cylinder_z_m=_v_z(4, 4.400 * inch, 0.9488 * inch, -0.12),
        crank_axis_m=(-0.09, 0.0),
        firing_angles_deg=firing_angles_from_order(order),
        pressure_cycle=_cycle(10.7, r, rod),
        secondary_balancer=0.0,
        side_force_couple=True,
    )
    sources = _sources(
        mass_kg="*assumed*: ~200 kg engine (182–210 kg dry [gm-ls]) + ~70 kg gearbox and fluids",
        n_cylinders="[gm-ls]",
        crank_phases_deg="[gm-ls]: cross-plane crank, throws at 0°, 90°, 270°, 180° (here +45°), "
        "each shared by cylinders 2k+1 and 2k+2",
        cylinder_pitch_m="[gm-ls]: bore spacing 4.400 in",
        cylinder_z_m="[gm-ls]: 4.400 in throw spacing, bank offset 0.9488 in (odd cylinders "
        "ahead); *assumed* block centre 0.12 m ahead of the mass centre",
        rotating_mass_kg="*assumed*: 2/3 of a 0.63 kg rod [chrysler-2.4] class",
        reciprocating_mass_kg="*assumed*: piston assembly 0.60 kg + 1/3 of the rod",
        piston_mass_kg="*assumed*: piston, pin and rings for a 103 mm bore [chrysler-2.4] class",
        crank_radius_m="[gm-ls]: half the 92.0 mm stroke",
        rod_length_m="[gm-ls]: 6.098 in",
        bore_m="[gm-ls]",
        balance_mass_radius_kg_m="*assumed*: (m_rot + m_rec/2) r per cylinder, the textbook "
        "full counterweight (2 m_rot + m_rec) r of a 90° V throw",
        bank_angles_deg="[gm-ls]: 90° V, ±45°; odd cylinders (left bank) at +45°",
        firing_angles_deg="[gm-ls]: order 1-8-7-2-6-5-4-3 at 90° intervals",
        pressure_cycle="[model-10] with ε = 10.7 [gm-ls] and λ of this crank",
        secondary_balancer="none (§9 allows a balancer only on inline engines)",
    )
    return PresetInfo(
        name="v8-crossplane",
        engine=engine,
        description="6.2 L 90° V8 gasoline engine (GM LS3 class), cross-plane crank, longitudinal",
        layout="90° V, cross-plane crank",
        speed_range_rad_s=(rpm_to_rad_s(600.0), rpm_to_rad_s(6000.0)),
        speed_range_source="*assumed* idle 600 rpm and 6000 rpm high speed",
        sources=sources,
        firing_order=order,
    )


PRESETS: Mapping[str, PresetInfo] = MappingProxyType(
    {
        info.name: info
        for info in (
            _paper(),
            _i3_car(),
            _i4_car(balancer=False),
            _i4_car(balancer=True),
            _i6(),
            _v6_60(),
            _v8_crossplane(),
        )
    }
)
"""Every preset with its provenance, by name."""

ENGINES: Mapping[str, EngineSpec] = MappingProxyType(
    {name: info.engine for name, info in PRESETS.items()}
)
"""The preset engines by name (read-only); ``ENGINES["paper"] is PAPER_ENGINE``."""

SPEED_RANGES_RAD_S: Mapping[str, tuple[float, float]] = MappingProxyType(
    {name: info.speed_range_rad_s for name, info in PRESETS.items()}
)
"""(idle, high) crank speed of each preset in rad/s, for speed scenarios."""


# ---------------------------------------------------------------------------------------------
# The manual's table (docs/engines.md)
# ---------------------------------------------------------------------------------------------

_KEY = re.compile(r"\[([a-z0-9.\-]+)\]")


def _mark(*texts: str) -> str:
    """The provenance marker of a table cell: its reference numbers, else *assumed*."""
    order = list(REFERENCES)
    keys: list[str] = []
    for text in texts:
        for key in _KEY.findall(text):
            if key in REFERENCES and key not in keys:
                keys.append(key)
    if keys:
        marks = "".join(f"[{order.index(k) + 1}]" for k in keys)
        assumed = any(text.startswith("*assumed*") for text in texts)
        return marks + (" *assumed*" if assumed else "")
    return "*assumed*"


def _mm(metres: float) -> str:
    return f"{metres * 1e3:.2f}".rstrip("0").rstrip(".")


def _rpm(rad_s: float) -> str:
    return f"{rad_s * 60.0 / (2.0 * math.pi):.0f}"


def readme_table() -> str:
    """The preset table of docs/engines.md and its numbered sources, from :data:`PRESETS`."""
    head = (
        "| preset | cylinders | layout | bore × stroke (mm) | mass (kg) | speed (rpm): idle – "
        "high, reference | mounts (k_x, k_y, k_z) kN/m |\n"
        "|---|---:|---|---|---:|---|---|"
    )
    rows = [head]
    for name, info in PRESETS.items():
        e, s = info.engine, info.sources
        order = "-".join(map(str, info.firing_order)) if info.firing_order else "—"
        firing = s.get("firing_angles_deg", "")
        if e.firing_angles_deg is None:
            firing = s["crank_phases_deg"]
        low, high = info.speed_range_rad_s
        k = e.mount_stiffness_n_m
        stiffness_class = "10⁵–10⁶ N/m class" if min(k) >= 1e5 else "paper's soft mounts"
        cells = [
            f"`{name}`",
            f"{e.n_cylinders} {_mark(s['n_cylinders'])}",
            f"{info.layout}, order {order} {_mark(s['crank_phases_deg'], firing)}",
            f"{_mm(e.bore_m)} × {_mm(2.0 * e.crank_radius_m)} "
            f"{_mark(s['bore_m'], s['crank_radius_m'])}",
            f"{e.mass_kg:.0f} {_mark(s['mass_kg'])}",
            f"{_rpm(low)} – {_rpm(high)} {_mark(info.speed_range_source)}, "
            f"{_rpm(e.speed_rad_s)} {_mark(s['speed_rad_s'])}",
            f"{k[0] / 1e3:.0f}, {k[1] / 1e3:.0f}, {k[2] / 1e3:.0f} ({stiffness_class}) "
            f"{_mark(s['mount_stiffness_n_m'])}",
        ]
        rows.append("| " + " | ".join(cells) + " |")
    notes = [f"{i}. {text}" for i, text in enumerate(REFERENCES.values(), start=1)]
    return "\n".join(rows) + "\n\n" + "\n".join(notes) + "\n"
