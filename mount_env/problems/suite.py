"""The built-in problems (docs/problems.md; docs/model.md §12)."""

from __future__ import annotations

import json
import math
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..design import PAPER_SPACE, DesignSpace
from ..engine import PAPER_ENGINE, EngineSpec
from ..presets import ENGINES, SPEED_RANGES_RAD_S
from .core import BestKnown, Problem, decoupling, frequency_band, static_deflection
from .registry import register
from .scenarios import speed_scenarios, stiffness_tolerance_scenarios

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

__all__ = [
    "BEST_KNOWN_RESOURCE",
    "CAR_LIMITS",
    "CAR_PENALTY_SCALE_N",
    "CAR_PROBLEMS",
    "PAPER_ADMISSIBLE_LIMITS",
    "PAPER_ENV_ID",
    "ROBUST_DRAWS",
    "ROBUST_SEED",
    "ROBUST_TOLERANCE",
    "car_space",
    "i3_car",
    "i4_car",
    "i4_car_robust",
    "paper",
    "paper_admissible",
    "v6_60",
]

BEST_KNOWN_RESOURCE: Traversable = files(__package__).joinpath("data", "best_known.json")
"""The best knowns of the problems and of the paper's environment (``experiments/best_known.py``
writes them), package data so that an installed wheel has its targets; read through
``importlib.resources`` so that any installer's layout (a zip too) serves it."""
PAPER_ENV_ID = "mount_env/EngineMount-v0"
"""The environment that is the ``paper`` problem (its key in the best-known file)."""


def _read_entry(key: str, path: Path | Traversable | None) -> object:
    """Entry ``key`` of the best-known file (:data:`BEST_KNOWN_RESOURCE` by default), or None."""
    source = BEST_KNOWN_RESOURCE if path is None else path
    try:
        if not source.is_file():
            return None
        return json.loads(source.read_text(encoding="utf-8")).get(key)
    except (OSError, ValueError, AttributeError):
        return None


def _paper_best_known(path: Path | Traversable | None = None) -> BestKnown | None:
    """The ``paper`` entry of the best-known file, or None when there is none."""
    entry = _read_entry(PAPER_ENV_ID, path)
    try:
        value, design = float(entry["D_um"]), entry["design"]
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None
    if not math.isfinite(value) or len(design) != PAPER_SPACE.dim:
        return None
    return BestKnown(value, tuple(design), f"python experiments/best_known.py --env {PAPER_ENV_ID}")


@register("paper")
def paper() -> Problem:
    """The paper's problem, unchanged: D at 159 rad/s on PAPER_SPACE, no constraints."""
    return Problem(
        name="paper",
        space=PAPER_SPACE,
        scenarios=(PAPER_ENGINE,),
        objective="peak_displacement",
        best_known=_paper_best_known(),
        description="the paper's engine at 159 rad/s, 3 mounts, minimise D (µm); no constraints",
    )


PAPER_ADMISSIBLE_LIMITS = {"f_lo_hz": 1.0, "f_hi_hz": 12.0, "s_max_m": 0.025}
"""The limits of ``paper-admissible``. Calibration (20 000 uniform random designs, seed 2, on
:data:`PAPER_ADMISSIBLE_SPACE`): the median f_1 is under 1 Hz (1.6 % of designs reach it), 96 % of
designs have f_6 ≤ 12 Hz, 0.8 % sag at most 25 mm, and 15 in 20 000 meet all three. No Table 4
design is feasible (f_1 0.08–1.09 Hz, sag 30–205 mm); CMA-ES on D alone (5000 evaluations, seeds
0, 1) ends on designs with f_1 under 1 Hz and a sag over 25 mm, while constrained CMA-ES finds
feasible designs of 90.6–90.7 µm. So the limits exclude the mechanism-like designs the paper
rewards (a mode under 1 Hz, a sag over 25 mm on these soft mounts) at little cost in D."""

PAPER_ADMISSIBLE_ANGLE_LIMIT_DEG = 45.0
"""Orientation bounds of ``paper-admissible``. On the paper's ±10° the constrained optimum puts
every orientation angle on a bound (15 of its 18 non-periodic variables at bounds); at ±45°, as in
the car problems, the best known keeps 5 of 18 there (the three y positions on the paper box's
y = 0 face among them)."""

PAPER_ADMISSIBLE_SPACE = DesignSpace.paper(angle_limit_deg=PAPER_ADMISSIBLE_ANGLE_LIMIT_DEG)
"""The paper's position box and lead angles, orientations ±45°."""


@register("paper-admissible")
def paper_admissible() -> Problem:
    """The paper's engine and position box, with orientations ±45°, a frequency band and a
    static-deflection limit."""
    lim = PAPER_ADMISSIBLE_LIMITS
    best = _best_known("paper-admissible")
    if best is not None and len(best.design) != PAPER_ADMISSIBLE_SPACE.dim:
        best = None
    return Problem(
        name="paper-admissible",
        space=PAPER_ADMISSIBLE_SPACE,
        scenarios=(PAPER_ENGINE,),
        objective="peak_displacement",
        constraints=(
            frequency_band(lim["f_lo_hz"], lim["f_hi_hz"]),
            static_deflection(lim["s_max_m"]),
        ),
        penalty_scale=PAPER_ADMISSIBLE_PENALTY_SCALE_UM,
        best_known=best,
        description="paper, with every natural frequency in a band and a bounded static sag",
    )


PAPER_ADMISSIBLE_PENALTY_SCALE_UM = 700.0
"""The penalty reference of ``paper-admissible``: about the median D of random designs (721 µm)."""


# --- the car problems --------------------------------------------------------------------------
#
# Frame (mount_env/presets.py): the powertrain's mass centre, X up, Z along the crank towards the
# gearbox, Y = Z × X (for a transverse engine, the car's longitudinal axis). The layout is the
# usual three-point mounting of a transverse powertrain: one mount over the timing end, one over
# the gearbox, and a low roll restrictor (torque rod) fore or aft; four mounts add a second
# restrictor on the other side. Each mount has its own position box, so the mounts cannot swap
# roles (no permutation symmetry) and no two can meet.

CAR_MOUNT_BOXES_M: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "timing": ((-0.05, -0.15, -0.45), (0.25, 0.15, -0.20)),
    "gearbox": ((-0.05, -0.15, 0.20), (0.25, 0.15, 0.45)),
    "rear restrictor": ((-0.30, 0.15, -0.15), (0.00, 0.40, 0.15)),
    "front restrictor": ((-0.30, -0.40, -0.15), (0.00, -0.15, 0.15)),
}
"""(lower, upper) of (x, y, z) per mount role, in m about the mass centre (*assumed*: the size of
a 1.0–3.2 L transverse powertrain, about 0.6 m along the crank and 0.5 m high)."""
CAR_ANGLE_LIMIT_DEG = 45.0
"""Orientation bounds ±45°: wide enough that no calibrated optimum sits on them."""
CAR_STIFFNESS_BOUNDS_N_M = (5e4, 2e6)
"""Per-mount, per-axis local stiffness bounds (log scale), around the 10⁵–10⁶ N/m car class."""
CAR_SPEEDS = 5
"""Speed scenarios per car problem: geometrically spaced from idle to the high speed."""


def car_space(n_cylinders: int, n_mounts: int) -> DesignSpace:
    """The design space of the car problems, public so that a new car problem can reuse it.

    Per mount role a position box about the powertrain's mass centre
    (:data:`CAR_MOUNT_BOXES_M`; three mounts are timing end, gearbox end and rear restrictor,
    four add the front restrictor), orientations ±45°, one lead angle per cylinder (±180°,
    periodic) and each mount's local stiffness (k_x, k_y, k_z) on a log scale within
    :data:`CAR_STIFFNESS_BOUNDS_N_M`: 6 × mounts + cylinders + 3 × mounts variables. The boxes
    keep the mounts in their roles, so no two designs differ by a swap of mounts.

    >>> from mount_env.problems import car_space
    >>> space = car_space(n_cylinders=4, n_mounts=3)
    >>> space.dim, space.names[:3], space.names[-3:]
    (31, ('x1', 'y1', 'z1'), ('k_x3', 'k_y3', 'k_z3'))
    >>> from mount_env import problems
    >>> problems.get("i4-car").space == space
    True
    """
    if n_mounts not in (3, 4):
        raise ValueError(f"car_space: n_mounts must be 3 or 4, got {n_mounts!r}")
    base = DesignSpace.paper(n_cylinders, n_mounts, angle_limit_deg=CAR_ANGLE_LIMIT_DEG)
    roles = list(CAR_MOUNT_BOXES_M.values())[:n_mounts]
    lower, upper = list(base.lower), list(base.upper)
    for i, (lo, hi) in enumerate(roles):
        lower[3 * i : 3 * i + 3], upper[3 * i : 3 * i + 3] = lo, hi
    space = DesignSpace(base.names, base.units, tuple(lower), tuple(upper), n_mounts, n_cylinders)
    return space.with_stiffness(*CAR_STIFFNESS_BOUNDS_N_M)


def car_speeds_rad_s(preset: str, n: int = CAR_SPEEDS) -> tuple[float, ...]:
    """n speeds from the preset's idle to its high speed, geometrically spaced (rad/s)."""
    low, high = SPEED_RANGES_RAD_S[preset]
    return tuple(float(w) for w in np.geomspace(low, high, n))


CAR_LIMITS: dict[str, dict[str, float]] = {
    "i4-car": {"f_lo_hz": 5.0, "f_hi_hz": 25.0, "eta": 0.85, "s_max_m": 0.003},
    "i3-car": {"f_lo_hz": 5.0, "f_hi_hz": 25.0, "eta": 0.85, "s_max_m": 0.003},
    "v6-60": {"f_lo_hz": 5.0, "f_hi_hz": 25.0, "eta": 0.85, "s_max_m": 0.003},
}
"""The constraint limits of the car problems. Calibration (``experiments/calibrate_problems.py``:
5000 uniform random designs, seed 2; CMA-ES 3000 evaluations, seeds 0 and 1; results in
results/problems/calibration.json): f1 >= 5 Hz holds for 78–99 % of random designs, f6 <= 25 Hz
for 14–30 %, each decoupling (η = 0.85 on bounce x and roll rz) for 0.4–3 % and sag <= 3 mm for
20–44 %; no random design of 5000 meets them all on any car problem. Constrained CMA-ES finds
feasible designs on every one (i4-car 34.8 N, i3-car 83.3 N, v6-60 146 N, i4-car-robust 65.5 N);
CMA-ES on P alone reaches 12–27 N by designs that sag over 3 mm on soft mounts and, on i3, v6 and
robust, fail a decoupling (and f1 >= 5 Hz on i3, i4 and robust). So every limit binds somewhere:
the sag and f1 limits forbid the softest mounts that minimise P, the decoupling ties the layout,
and f6 keeps the mounts below the excitation. Engineering reading: a 5–25 Hz rigid-body band,
85 % pure bounce and roll modes and a 3 mm static sag are usual targets for a car mount system."""
CAR_PENALTY_SCALE_N: dict[str, float] = {
    "i4-car": 2400.0,
    "i3-car": 2600.0,
    "v6-60": 3800.0,
    "i4-car-robust": 4000.0,
}
"""The penalty reference of each car problem: about its random-design median P (N): 2371, 2628,
3812 and 4042 N (5000 designs, seed 2)."""
DECOUPLED_DOFS = ("x", "rz")
"""The bounce (x, vertical) and roll (rz, about the crank) coordinates that must own a mode."""
ROBUST_TOLERANCE = 0.15
"""±15 % on every local stiffness of every mount in ``i4-car-robust``."""
ROBUST_DRAWS = 8
"""Tolerance draws per speed in ``i4-car-robust`` (the same draws at every speed)."""
ROBUST_SEED = 12
"""The seed of the tolerance draws (common random numbers, fixed with the problem)."""


def _best_known(name: str, path: Path | Traversable | None = None) -> BestKnown | None:
    """The ``name`` entry of the best-known file (value, design, command), or None."""
    entry = _read_entry(name, path)
    try:
        return BestKnown(float(entry["value"]), tuple(entry["design"]), str(entry["command"]))
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def _car_problem(
    name: str,
    preset: str,
    n_mounts: int,
    scenarios: tuple[EngineSpec, ...],
    labels: tuple[str, ...],
    description: str,
    limits_of: str | None = None,
    seed: int | None = None,
) -> Problem:
    lim = CAR_LIMITS[limits_of or name]
    space = car_space(ENGINES[preset].n_cylinders, n_mounts)
    best = _best_known(name)
    if best is not None and len(best.design) != space.dim:
        best = None
    return Problem(
        name=name,
        space=space,
        scenarios=scenarios,
        objective="peak_force",
        constraints=(
            frequency_band(lim["f_lo_hz"], lim["f_hi_hz"]),
            decoupling(lim["eta"], DECOUPLED_DOFS),
            static_deflection(lim["s_max_m"]),
        ),
        penalty_scale=CAR_PENALTY_SCALE_N[name],
        best_known=best,
        description=description,
        scenario_labels=labels,
        seed=seed,
    )


def _rpm_labels(speeds: tuple[float, ...]) -> tuple[str, ...]:
    return tuple(f"{w * 60.0 / (2.0 * math.pi):.0f} rpm" for w in speeds)


def _speed_problem(name: str, preset: str, n_mounts: int, description: str) -> Problem:
    speeds = car_speeds_rad_s(preset)
    scenarios = speed_scenarios(ENGINES[preset], speeds)
    return _car_problem(name, preset, n_mounts, scenarios, _rpm_labels(speeds), description)


@register("i4-car")
def i4_car() -> Problem:
    """The 1.6 L inline four on 3 mounts: minimise the worst peak mount force P over 5 speeds.

    Calibration (see :data:`CAR_LIMITS`): random median 2371 N, 0 of 5000 random designs
    feasible; constrained CMA-ES (3000 evaluations) 34.8–42.3 N; the unconstrained optimum
    (12.1 N) violates f1 >= 5 Hz and the sag limit.
    """
    return _speed_problem(
        "i4-car",
        "i4-car",
        3,
        "1.6 L inline four, 3 mounts with stiffness variables, idle to 6000 rpm, minimise P (N)",
    )


@register("i3-car")
def i3_car() -> Problem:
    """The 1.0 L inline three on 3 mounts: minimise the worst P over 5 speeds.

    Calibration (see :data:`CAR_LIMITS`): random median 2628 N, 0 of 5000 random designs
    feasible; constrained CMA-ES (3000 evaluations) 83.3–122 N; the unconstrained optimum
    (16.1 N) violates f1 >= 5 Hz, E_x and the sag limit.
    """
    return _speed_problem(
        "i3-car",
        "i3-car",
        3,
        "1.0 L inline three, 3 mounts with stiffness variables, idle to 6000 rpm, minimise P (N)",
    )


@register("v6-60")
def v6_60() -> Problem:
    """The 3.2 L 60° V6 on 4 mounts (two top mounts, two restrictors): the worst P over 5 speeds.

    Calibration (see :data:`CAR_LIMITS`): random median 3812 N, 0 of 5000 random designs
    feasible; constrained CMA-ES (3000 evaluations) 146–236 N; the unconstrained optimum
    (27.5 N) violates E_x, E_rz and the sag limit.
    """
    return _speed_problem(
        "v6-60",
        "v6-60",
        4,
        "3.2 L 60° V6, 4 mounts with stiffness variables, idle to high speed, minimise P (N)",
    )


@register("i4-car-robust")
def i4_car_robust() -> Problem:
    """``i4-car`` with every local stiffness within ±15 %: the worst case over 5 speeds × 8 draws.

    The draws (:func:`~.scenarios.tolerance_factors`, seed :data:`ROBUST_SEED`) are the same at
    every speed and fixed with the problem (common random numbers); the limits are ``i4-car``'s.
    Calibration: random median 4042 N, 0 of 5000 feasible; constrained CMA-ES 65.5–119 N; the
    unconstrained optimum (12.0 N) violates f1 >= 5 Hz, E_x and the sag limit.
    """
    speeds = car_speeds_rad_s("i4-car")
    scenarios = stiffness_tolerance_scenarios(
        speed_scenarios(ENGINES["i4-car"], speeds), 3, ROBUST_TOLERANCE, ROBUST_DRAWS, ROBUST_SEED
    )
    labels = tuple(
        f"{rpm}, tolerance draw {d}" for rpm in _rpm_labels(speeds) for d in range(ROBUST_DRAWS)
    )
    return _car_problem(
        "i4-car-robust",
        "i4-car",
        3,
        scenarios,
        labels,
        "i4-car with every mount stiffness within ±15 % (8 seeded draws per speed), minimise P",
        limits_of="i4-car",
        seed=ROBUST_SEED,
    )


CAR_PROBLEMS = ("i4-car", "i3-car", "v6-60", "i4-car-robust")
"""The car problems, in the manual's order (docs/problems.md)."""
