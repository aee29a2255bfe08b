"""The engine: a frozen specification of the block, its crank train and its mounts' rubber.

Field names follow ``docs/model.md`` §2 and §9. Every value the paper leaves out is a field here,
never a literal in the physics, so that users can change it with :func:`dataclasses.replace`.

Each field declares its role in its metadata: ``force`` says whether (and how) it enters the
excitation f(t): ``"shape"`` fields fix the shape of the force harmonics, ``"scale"`` fields
multiply parts of them (the force is linear in each), and ``None`` fields (mass, inertia, mounts,
gravity) do not touch f(t) at all. The force caches are keyed on these roles, derived from the
dataclass fields, so a new field cannot be forgotten in a hand-written key. ``bound`` and
``batch`` give the per-field rule of a scalar, used by the constructor on one engine and by
:func:`replace_batch` on a column of engines.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any, TypeVar

import numpy as np

from ._checks import check_resolved, describe, integer, real_array, real_scalar
from ._checks import out_of_range as _out_of_range
from .pressure import PressureCycle

__all__ = [
    "BATCH_FIELDS",
    "FORCE_FIELDS",
    "FORCE_SCALE_FIELDS",
    "FORCE_SHAPE_FIELDS",
    "PAPER_ENGINE",
    "EngineSpec",
    "cached",
    "derived_masses",
    "force_key",
    "replace_batch",
]

_T = TypeVar("_T")

_BOUNDS: dict[str, dict[str, float]] = {
    "positive": {"above": 0.0},
    "non_negative": {"at_least": 0.0},
}
"""Scalar rules: keyword arguments of :func:`real_scalar`, and the column test below."""

_STIFFNESS_RULE = "positive"
"""The rule of each entry of ``mount_stiffness_n_m``."""

TDC_TOLERANCE_DEG = 1e-9
"""How far (θ_f + φ_j − γ_j) mod 360 may sit from 0 for a firing angle to count as a TDC."""


def _column_ok(array: np.ndarray, bound: str) -> np.ndarray:
    """The rule ``bound`` applied to every entry of a column at once (finite and in range,
    the resolved range :data:`RESOLVED_MAGNITUDE` included)."""
    rule = _BOUNDS[bound]
    ok = np.isfinite(array)
    if "above" in rule:
        ok &= array > rule["above"]
    if "at_least" in rule:
        ok &= array >= rule["at_least"]
    with np.errstate(invalid="ignore"):  # NaN is refused by isfinite already
        ok &= ~_out_of_range(array, "above" in rule)
    return ok


def _role(force: str | None, bound: str | None = None, batch: bool = False) -> dict[str, Any]:
    return {"force": force, "bound": bound, "batch": batch}


def _f(default: Any, force: str | None, bound: str | None = None, batch: bool = False) -> Any:
    return field(default=default, metadata=_role(force, bound, batch))


@dataclass(frozen=True)
class EngineSpec:
    """An engine on elastomeric mounts (docs/model.md §2 and §9).

    All quantities are SI; angles are in degrees. The block is a rigid body whose body frame sits at
    its mass centre: X along the (upright) cylinder axis, Z along the crank axis, Y completing the
    frame. At the defaults of the §9 fields this is the paper's inline engine.

    Every physical magnitude must lie within :data:`mount_env._checks.RESOLVED_MAGNITUDE`
    (1e-20 to 1e20 in SI units; 0 allowed where the field allows it): beyond it the forces,
    statics or modes would overflow, so the field is refused by name.
    """

    mass_kg: float = _f(250.0, None, "positive")
    """Mass m of the whole engine."""
    inertia_kg_m2: tuple[tuple[float, float, float], ...] = _f(
        ((11.0, 0.0, 0.0), (0.0, 15.0, 0.0), (0.0, 0.0, 9.0)), None
    )
    """Inertia tensor J about the mass centre in the body frame (assumed: diag(11, 15, 9))."""
    n_cylinders: int = _f(4, "shape")
    """Number of cylinders n."""
    crank_phases_deg: tuple[float, ...] = _f((0.0, 180.0, 180.0, 0.0), "shape")
    """Crank-throw phase φ_j of cylinders 1..n (firing order 1-3-4-2, delta = 180 deg)."""
    cylinder_pitch_m: float = _f(0.090, "shape", "non_negative")
    """Cylinder spacing along Z when ``cylinder_z_m`` is None: z_j = (j − (n + 1)/2) · pitch."""
    rotating_mass_kg: float = _f(1.935, "scale", "positive", batch=True)
    """Rotating mass per cylinder m_rot (Table 2 as printed)."""
    reciprocating_mass_kg: float = _f(2.94, "scale", "positive", batch=True)
    """Reciprocating mass per cylinder m_rec (Table 2 as printed)."""
    piston_mass_kg: float = _f(1.5, "scale", "positive", batch=True)
    """Piston mass m_p in the slap formula (m_3 of Table 2)."""
    crank_radius_m: float = _f(0.030, "shape", "positive")
    """Crank radius r."""
    rod_length_m: float = _f(0.120, "shape", "positive")
    """Connecting-rod length L."""
    speed_rad_s: float = _f(159.0, "scale", "positive", batch=True)
    """Crank speed omega (Table 2 as printed; 2500 rpm would be 261.8 rad/s)."""
    gas_pressure_pa: float = _f(500e3, "scale", "non_negative", batch=True)
    """Constant cylinder pressure p_gas of the piston-slap formula (unused with a cycle)."""
    bore_m: float = _f(0.080, "shape", "positive")
    """Cylinder bore D (assumed)."""
    balance_mass_radius_kg_m: float = _f(1.935 * 0.030, "scale", "non_negative", batch=True)
    """Balance mass times radius per throw U_b (assumed m_rot * r)."""
    mount_stiffness_n_m: tuple[float, float, float] = _f((35e3, 79e3, 35e3), None, batch=True)
    """Local stiffness (k_x, k_y, k_z) of each mount along its own axes."""
    mount_damping_s: float = _f(0.005, None, "non_negative", batch=True)
    """Stiffness-proportional damping beta_d of each mount: C_i = beta_d K_i (assumed)."""
    bank_angles_deg: tuple[float, ...] | None = _f(None, "shape")
    """Bank angle γ_j of each cylinder's axis, rotated about Z from X; None: all 0 (inline).

    All zeros are stored as None, so that ``dataclasses.replace(engine, n_cylinders=...)`` on an
    inline engine needs no bank angles restated; :attr:`banks_deg` gives the n angles."""
    cylinder_z_m: tuple[float, ...] | None = _f(None, "shape")
    """Explicit crank-axis positions z_j of the throws; None keeps the pitch rule."""
    crank_axis_m: tuple[float, float] = _f((0.0, 0.0), "shape")
    """(x_c, y_c): where the crank axis crosses the body frame's XY plane."""
    firing_angles_deg: tuple[float, ...] | None = _f(None, "shape")
    """Crank angle θ = ωt in [0, 720) at which cylinder j is at firing TDC; needed by a cycle."""
    pressure_cycle: PressureCycle | None = _f(None, "shape")  # noqa: RUF009
    """None: constant ``gas_pressure_pa`` (the paper); otherwise the four-stroke cycle (§10).
    A mapping ``{"samples_pa": [...]}`` (what :meth:`as_dict` and a JSON env spec write) is
    accepted and stored as the :class:`PressureCycle` it describes."""
    secondary_balancer: float = _f(0.0, "scale")
    """s in [0, 1]: share of the second-order reciprocating force a Lanchester pair cancels."""
    gravity_m_s2: tuple[float, float, float] = _f((-9.81, 0.0, 0.0), None)
    """Gravity in the body frame (X up: the cylinders stand upright); enters the statics only."""
    side_force_couple: bool = _f(False, "shape")
    """True: the piston side force's reaction acts at the crank point (a torque, no net force)."""
    mount_stiffness_factors: tuple[tuple[float, float, float], ...] | None = _f(None, None)
    """None, or one (f_x, f_y, f_z) per mount multiplying that mount's local stiffness (the
    design's stiffness variables, else ``mount_stiffness_n_m``) element by element: a stiffness
    tolerance scenario (issue 12). It touches K (and C = β_d K) only, never f(t)."""

    def __post_init__(self) -> None:
        # Every field goes through one of the shared checks, which refuse bools, complex numbers,
        # None, strings and non-finite values; scalars are stored as floats and sequences as
        # tuples of floats so that equal specs compare and hash equally.
        for spec_field in fields(self):
            bound = spec_field.metadata.get("bound")
            if bound is not None:
                value = real_scalar(
                    getattr(self, spec_field.name),
                    f"EngineSpec.{spec_field.name}",
                    **_BOUNDS[bound],
                )
                check_resolved(
                    value, f"EngineSpec.{spec_field.name}", positive="above" in _BOUNDS[bound]
                )
                object.__setattr__(self, spec_field.name, value)
        n_cylinders = integer(self.n_cylinders, "EngineSpec.n_cylinders", at_least=1)
        object.__setattr__(self, "n_cylinders", n_cylinders)
        phases = self._per_cylinder("crank_phases_deg", "finite angles in degrees")
        stiffness = _check_stiffness_row(self.mount_stiffness_n_m)
        inertia = real_array(
            self.inertia_kg_m2, "EngineSpec.inertia_kg_m2", (3, 3), allowed="a finite 3x3 matrix"
        )
        if not np.allclose(inertia, inertia.T, rtol=1e-12, atol=0.0):
            raise ValueError(
                f"EngineSpec.inertia_kg_m2 must be symmetric, got {inertia.tolist()!r}"
            )
        eigenvalues = np.linalg.eigvalsh(inertia)
        smallest = float(eigenvalues[0])
        if not smallest > 0.0:
            raise ValueError(
                "EngineSpec.inertia_kg_m2 must be positive definite (all eigenvalues > 0), "
                f"got smallest eigenvalue {smallest!r} for {inertia.tolist()!r}"
            )
        check_resolved(eigenvalues, "EngineSpec.inertia_kg_m2 eigenvalues", positive=True)
        if not self.crank_radius_m < self.rod_length_m:
            raise ValueError(
                "EngineSpec crank_radius_m / rod_length_m (lambda) must be < 1, got "
                f"{self.crank_radius_m!r} / {self.rod_length_m!r} = "
                f"{self.crank_radius_m / self.rod_length_m!r}"
            )
        object.__setattr__(self, "crank_phases_deg", phases)
        object.__setattr__(self, "mount_stiffness_n_m", stiffness)
        object.__setattr__(
            self, "inertia_kg_m2", tuple(tuple(float(v) for v in row) for row in inertia)
        )
        self._check_family_fields()

    def _per_cylinder(self, name: str, what: str, *, optional: bool = False) -> tuple | None:
        value = getattr(self, name)
        if value is None and optional:
            return None
        n = self.n_cylinders
        array = real_array(
            value,
            f"EngineSpec.{name}",
            (n,),
            allowed=f"n_cylinders={n} {what}" + (" (or None)" if optional else ""),
        )
        return tuple(float(v) for v in array)

    def _check_family_fields(self) -> None:
        """The §9 fields: shapes, ranges, and the rules that tie them to each other."""
        n = self.n_cylinders
        banks = self._per_cylinder(
            "bank_angles_deg", "finite bank angles in degrees", optional=True
        )
        if banks is not None and not any(banks):
            banks = None  # inline: the default, so that a change of n_cylinders keeps it
        z = self._per_cylinder("cylinder_z_m", "finite crank-axis positions in m", optional=True)
        axis = real_array(
            self.crank_axis_m,
            "EngineSpec.crank_axis_m",
            (2,),
            allowed="two finite numbers (x_c, y_c) in m",
        )
        gravity = real_array(
            self.gravity_m_s2,
            "EngineSpec.gravity_m_s2",
            (3,),
            allowed="three finite numbers (g_x, g_y, g_z) in m/s² in the body frame",
        )
        for name, values in (
            ("cylinder_z_m", z),
            ("crank_axis_m", axis),
            ("gravity_m_s2", gravity),
        ):
            if values is not None:
                check_resolved(values, f"EngineSpec.{name}", positive=False)
        balancer = real_scalar(
            self.secondary_balancer, "EngineSpec.secondary_balancer", at_least=0.0
        )
        if balancer > 1.0:
            raise ValueError(
                f"EngineSpec.secondary_balancer must be a share in [0, 1], got {balancer!r}"
            )
        if balancer > 0.0 and banks is not None:
            raise ValueError(
                f"EngineSpec.secondary_balancer={balancer!r} needs an inline engine (all "
                f"bank_angles_deg 0), got bank_angles_deg={list(banks)!r}; a Lanchester "
                "balancer is only modelled on inline engines (allowed: secondary_balancer=0)"
            )
        if not isinstance(self.side_force_couple, bool | np.bool_):
            raise ValueError(
                f"EngineSpec.side_force_couple must be True or False, got "
                f"{describe(self.side_force_couple)}"
            )
        cycle = _check_cycle(self.pressure_cycle)
        firing = self._per_cylinder(
            "firing_angles_deg", "finite firing angles in [0, 720) degrees", optional=True
        )
        if cycle is not None and firing is None:
            raise ValueError(
                "EngineSpec.firing_angles_deg must be given (n_cylinders="
                f"{n} angles in [0, 720)) when pressure_cycle is set, got None: each cylinder "
                "needs the crank angle of its firing TDC"
            )
        if firing is not None:
            for j, (theta, phase, bank) in enumerate(
                zip(firing, self.crank_phases_deg, banks or (0.0,) * n, strict=True)
            ):
                if not 0.0 <= theta < 720.0:
                    raise ValueError(
                        f"EngineSpec.firing_angles_deg[{j}] (cylinder {j + 1}) must be in "
                        f"[0, 720) degrees, got {theta!r}"
                    )
                rest = (theta + phase - bank) % 360.0
                if min(rest, 360.0 - rest) > TDC_TOLERANCE_DEG:
                    tdc = [(bank - phase) % 360.0, (bank - phase) % 360.0 + 360.0]
                    raise ValueError(
                        f"EngineSpec.firing_angles_deg[{j}]={theta!r} is not a TDC of cylinder "
                        f"{j + 1} (crank phase {phase!r}°, bank angle {bank!r}°): allowed "
                        f"{tdc[0]!r} or {tdc[1]!r}, where (θ_f + φ_j − γ_j) mod 360 = 0"
                    )
        object.__setattr__(self, "bank_angles_deg", banks)
        object.__setattr__(self, "cylinder_z_m", z)
        object.__setattr__(self, "crank_axis_m", tuple(float(v) for v in axis))
        object.__setattr__(self, "gravity_m_s2", tuple(float(v) for v in gravity))
        object.__setattr__(self, "secondary_balancer", balancer)
        object.__setattr__(self, "side_force_couple", bool(self.side_force_couple))
        object.__setattr__(self, "firing_angles_deg", firing)
        object.__setattr__(self, "pressure_cycle", cycle)
        object.__setattr__(
            self, "mount_stiffness_factors", _check_factors(self.mount_stiffness_factors)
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
    def banks_deg(self) -> tuple[float, ...]:
        """γ_j of every cylinder: ``bank_angles_deg``, or n zeros for an inline engine (None)."""
        if self.bank_angles_deg is None:
            return (0.0,) * self.n_cylinders
        return self.bank_angles_deg

    @property
    def throw_z_m(self) -> np.ndarray:
        """Z position of each crank throw: ``cylinder_z_m``, or the pitch rule about the centre."""
        if self.cylinder_z_m is not None:
            return np.asarray(self.cylinder_z_m, dtype=float)
        j = np.arange(1, self.n_cylinders + 1, dtype=float)
        return (j - (self.n_cylinders + 1) / 2.0) * self.cylinder_pitch_m

    @property
    def has_cycle(self) -> bool:
        """Whether f(t) has period 4π/ω (a pressure cycle) rather than 2π/ω."""
        return self.pressure_cycle is not None

    @property
    def period_s(self) -> float:
        """Period of the excitation and the steady state: 720° with a cycle, else 360°."""
        return (4.0 if self.has_cycle else 2.0) * np.pi / self.speed_rad_s

    @cached_property
    def mass_matrix(self) -> np.ndarray:
        """M = blockdiag(m I3, J), 6x6."""
        m = np.zeros((6, 6))
        m[:3, :3] = np.eye(3) * self.mass_kg
        m[3:, 3:] = np.asarray(self.inertia_kg_m2)
        m.setflags(write=False)
        return m

    def as_dict(self) -> dict[str, object]:
        """Plain-Python view of every field, for JSON records (a cycle as its samples)."""
        out: dict[str, object] = {}
        for spec_field in fields(self):
            value = getattr(self, spec_field.name)
            if isinstance(value, PressureCycle):
                value = {"samples_pa": list(value.samples_pa)}
            out[spec_field.name] = value
        return out


def _fields_with(role: str, values: tuple) -> tuple[str, ...]:
    return tuple(f.name for f in fields(EngineSpec) if f.metadata.get(role) in values)


FORCE_SHAPE_FIELDS: tuple[str, ...] = _fields_with("force", ("shape",))
"""Fields that fix the shape of the force harmonics (the key of the unit-part cache)."""
FORCE_SCALE_FIELDS: tuple[str, ...] = _fields_with("force", ("scale",))
"""Fields the force is linear in (through ω² m_rot, ω² m_rec, ω² m_p, p_gas, ω² U_b, s ω² m_rec)."""
FORCE_FIELDS: tuple[str, ...] = FORCE_SHAPE_FIELDS + FORCE_SCALE_FIELDS
"""Every field that affects f(t); the others (mass, inertia, mounts, gravity) do not."""


def force_key(engine: EngineSpec, names: tuple[str, ...] = FORCE_SHAPE_FIELDS) -> tuple:
    """The values of ``names`` (by default the force-shape fields): a hashable cache key."""
    return tuple(getattr(engine, name) for name in names)


def _check_cycle(value: object) -> PressureCycle | None:
    """None, a PressureCycle, or the mapping ``{"samples_pa": ...}`` that :meth:`as_dict` writes."""
    if value is None or isinstance(value, PressureCycle):
        return value
    if isinstance(value, Mapping) and set(value) == {"samples_pa"}:
        return PressureCycle(samples_pa=value["samples_pa"])
    raise ValueError(
        "EngineSpec.pressure_cycle must be None or a mount_env.PressureCycle (or the mapping "
        f'{{"samples_pa": [...]}} that EngineSpec.as_dict writes), got {describe(value)}'
    )


def _check_stiffness_row(value: object) -> tuple[float, float, float]:
    """The rule of ``mount_stiffness_n_m``: three finite values > 0."""
    stiffness = real_array(
        value,
        "EngineSpec.mount_stiffness_n_m",
        (3,),
        allowed="three values (k_x, k_y, k_z), each a finite number > 0",
    )
    ok = np.isfinite(stiffness) & (stiffness > 0.0)
    for axis in range(3):
        if not ok[axis]:
            raise ValueError(
                f"EngineSpec.mount_stiffness_n_m[{axis}] (k_{'xyz'[axis]}) must be a "
                f"finite number > 0, got {float(stiffness[axis])!r}"
            )
    check_resolved(stiffness, "EngineSpec.mount_stiffness_n_m", positive=True)
    return tuple(float(k) for k in stiffness)  # type: ignore[return-value]


def _check_factors(value: object) -> tuple[tuple[float, float, float], ...] | None:
    """The rule of ``mount_stiffness_factors``: None, or (n_mounts, 3) finite values > 0."""
    if value is None:
        return None
    allowed = "None or one (f_x, f_y, f_z) triple per mount, each a finite number > 0"
    factors = real_array(value, "EngineSpec.mount_stiffness_factors", allowed=allowed)
    if factors.ndim != 2 or factors.shape[0] < 1 or factors.shape[1] != 3:
        raise ValueError(
            f"EngineSpec.mount_stiffness_factors must be {allowed}, got shape {factors.shape}"
        )
    ok = np.isfinite(factors) & (factors > 0.0)
    if not ok.all():
        mount, axis = (int(i) for i in np.argwhere(~ok)[0])
        raise ValueError(
            f"EngineSpec.mount_stiffness_factors[{mount}][{axis}] (f_{'xyz'[axis]} of mount "
            f"{mount + 1}) must be a finite number > 0, got {float(factors[mount, axis])!r}"
        )
    check_resolved(factors, "EngineSpec.mount_stiffness_factors", positive=True)
    return tuple(tuple(float(v) for v in row) for row in factors)  # type: ignore[misc]


def cached(engine: EngineSpec, key: Hashable, build: Callable[[EngineSpec], _T]) -> _T:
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
    given = {
        "m1_kg": m1_kg,
        "m2_kg": m2_kg,
        "m3_kg": m3_kg,
        "a_m": a_m,
        "b_m": b_m,
        "c_m": c_m,
        "crank_radius_m": crank_radius_m,
        "rod_length_m": rod_length_m,
    }
    v = {name: real_scalar(x, f"derived_masses: {name}", above=0.0) for name, x in given.items()}
    m_rot = v["m1_kg"] * v["c_m"] / v["crank_radius_m"] + v["m2_kg"] * v["b_m"] / v["rod_length_m"]
    m_rec = v["m3_kg"] + v["m2_kg"] * v["a_m"] / v["rod_length_m"]
    return m_rot, m_rec


PAPER_ENGINE = EngineSpec()
"""The case-study engine of the paper (Table 2) with the assumptions of docs/model.md."""


BATCH_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(EngineSpec) if f.metadata["batch"])
"""The fields :func:`replace_batch` varies: scale parameters whose checks involve no other field."""


def _column_rule(name: str) -> str:
    """The per-entry rule of a batchable field: its scalar bound, or the stiffness entries' rule."""
    bound = EngineSpec.__dataclass_fields__[name].metadata["bound"]
    return bound if bound is not None else _STIFFNESS_RULE


def replace_batch(engine: EngineSpec, **columns: np.ndarray) -> list[EngineSpec]:
    """The engines ``dataclasses.replace(engine, **{f: columns[f][i] for f in columns})``, i < B.

    Why: ``EngineSpec.__post_init__`` checks every field of every engine (the inertia's
    eigenvalues among them), tens of µs each, which dominated drawing a thousand random engines
    per vector-environment step. Here the changed fields (of :data:`BATCH_FIELDS`, each (B,), or
    (B, 3) for ``mount_stiffness_n_m``) are checked in one vectorised pass with the constructor's
    own per-field rules (the ``bound`` metadata), the other fields are the base engine's, already
    valid, and the engines share its mass matrix. Any row the vectorised pass refuses is rebuilt
    by ``dataclasses.replace``, so it raises exactly the error building it alone would. The
    engines equal those of the loop.
    """
    import dataclasses

    if not isinstance(engine, EngineSpec):
        raise ValueError(f"engine must be an EngineSpec, got {type(engine).__name__}")
    unknown = sorted(set(columns) - set(BATCH_FIELDS))
    if unknown:
        raise ValueError(
            f"replace_batch: fields {unknown} cannot be batched; allowed: {list(BATCH_FIELDS)}"
        )
    arrays: dict[str, np.ndarray] = {}
    n: int | None = None
    for name, value in columns.items():
        shape_tail = (3,) if name == "mount_stiffness_n_m" else ()
        array = np.asarray(value)
        if array.dtype.kind not in "iuf" or array.ndim != 1 + len(shape_tail):
            raise ValueError(
                f"replace_batch: {name} must be a real array of shape (B{', 3' * bool(shape_tail)})"
                f", got dtype {array.dtype}, shape {array.shape}"
            )
        if array.shape[1:] != shape_tail or (n is not None and array.shape[0] != n):
            raise ValueError(
                f"replace_batch: {name} has shape {array.shape}; every column needs the same "
                f"batch length{f' {n}' if n is not None else ''} (and (B, 3) for stiffness)"
            )
        n = array.shape[0]
        arrays[name] = array.astype(float)
    if n is None:
        return []
    valid = np.ones(n, dtype=np.bool_)
    for name, array in arrays.items():
        valid &= _column_ok(array, _column_rule(name)).reshape(n, -1).all(axis=1)
    names = list(arrays)
    lists = [
        list(map(tuple, array.tolist())) if array.ndim == 2 else array.tolist()
        for array in arrays.values()
    ]
    base = {f.name: getattr(engine, f.name) for f in fields(EngineSpec)}
    base["mass_matrix"] = engine.mass_matrix  # mass_kg and inertia_kg_m2 are never batched
    specs: list[EngineSpec] = []
    for ok, values in zip(valid.tolist(), zip(*lists, strict=True), strict=True):
        if not ok:  # rebuilt in full: raises the constructor's own error
            specs.append(dataclasses.replace(engine, **dict(zip(names, values, strict=True))))
            continue
        spec = object.__new__(EngineSpec)  # frozen: fill __dict__ instead of calling __init__
        state = spec.__dict__
        state.update(base)
        state.update(zip(names, values, strict=True))
        specs.append(spec)
    return specs
