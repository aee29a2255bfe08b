"""The design vector: names, units, bounds and the map from the normalised box (docs/model.md §6).

A physical design is (x₁ y₁ z₁ … | θx₁ θy₁ θz₁ … | α₁ … α_n | k_x1 k_y1 k_z1 …): mount positions in
metres, mount orientation angles in degrees, balance-mass lead angles in degrees and, optionally,
per-mount local stiffness in N/m (docs/model.md §11). :class:`DesignSpace` owns this layout and
:meth:`DesignSpace.split` is the one place that cuts a vector into its parts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from ._checks import describe, entry, integer, real_array, real_scalar

__all__ = [
    "PAPER_DESIGNS",
    "PAPER_SPACE",
    "DesignParts",
    "DesignSpace",
    "check_designs",
]


def check_designs(
    designs: np.ndarray, size: int, name: str = "designs", context: str = ""
) -> np.ndarray:
    """Return designs as a float array of shape (size,) or (B, size), or raise ValueError.

    Bools, strings, complex numbers, dates and ragged lists are refused rather than converted.
    ``context`` is appended to the shape error to say where ``size`` comes from.
    """
    allowed = f"real numbers of shape ({size},) or (B, {size})"
    array = real_array(designs, name, allowed=allowed, finite=False)
    if array.ndim not in (1, 2) or array.shape[-1] != size:
        raise ValueError(
            f"{name} must have shape ({size},) or (B, {size}), got shape {array.shape}{context}"
        )
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(
            f"{name} must be finite; entry {entry(tuple(bad))} is "
            f"{float(array[tuple(bad)])!r} (allowed: any finite real number)"
        )
    return array


class DesignParts(NamedTuple):
    """A design vector cut into its named parts (leading batch axes kept)."""

    positions_m: np.ndarray
    """Mount positions r_i, shape (..., n_mounts, 3), in m."""
    angles_deg: np.ndarray
    """Mount orientation angles (θx, θy, θz), shape (..., n_mounts, 3), in degrees."""
    leads_deg: np.ndarray
    """Balance-mass lead angles α_j, shape (..., n_cylinders), in degrees."""
    stiffness_n_m: np.ndarray | None
    """Per-mount local stiffness (k_x, k_y, k_z), shape (..., n_mounts, 3), in N/m; None when the
    space has no stiffness variables (the engine's ``mount_stiffness_n_m`` then applies)."""


PAPER_POSITION_BOUNDS_M = ((0.20, 0.00, -0.10), (0.50, 0.20, 0.30))
"""(lower, upper) of each mount's (x, y, z) in the paper's design space (docs/model.md §6)."""


@dataclass(frozen=True)
class DesignSpace:
    """Names, units and box bounds of the design vector, its layout, and the map from [−1, 1]^d.

    The space owns the layout of the vector: (x₁ y₁ z₁ … | θx₁ θy₁ θz₁ … | α₁ … α_n | k_x1 k_y1
    k_z1 …), the last block only with ``stiffness_variables``; everything else reads a design
    through :meth:`split`. Positions, angles and leads map affinely from [−1, 1]; the stiffness
    variables (N/m) map logarithmically, since a stiffness is a scale (×2 and ×½ alike).
    ``to_physical`` and ``to_normalized`` do not clip: a normalised value outside [−1, 1] maps
    outside the bounds, which is still a physical design. Callers that want clipping (the
    environments) do it themselves and say so.
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    n_mounts: int = 3
    n_cylinders: int = 4
    stiffness_variables: bool = False
    """Whether the vector ends with 3 local stiffness values per mount (log scale, N/m)."""

    def __post_init__(self) -> None:
        n_mounts = integer(self.n_mounts, "DesignSpace.n_mounts", at_least=1)
        n_cylinders = integer(self.n_cylinders, "DesignSpace.n_cylinders", at_least=1)
        if not isinstance(self.stiffness_variables, bool | np.bool_):
            raise ValueError(
                "DesignSpace.stiffness_variables must be True or False, got "
                f"{describe(self.stiffness_variables)}"
            )
        stiffness = bool(self.stiffness_variables)
        size = 6 * n_mounts + n_cylinders + (3 * n_mounts if stiffness else 0)
        rule = "6*n_mounts + n_cylinders" + (" + 3*n_mounts" if stiffness else "")
        for field_name in ("names", "units", "lower", "upper"):
            value = getattr(self, field_name)
            if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
                raise ValueError(
                    f"DesignSpace.{field_name} must be a sequence of {size} entries, "
                    f"got {describe(value)}"
                )
            if len(value) != size:
                raise ValueError(
                    f"DesignSpace.{field_name} must have length {rule} = {size}, got {len(value)}"
                )
        for field_name in ("names", "units"):
            for i, text in enumerate(getattr(self, field_name)):
                if not isinstance(text, str):
                    raise ValueError(
                        f"DesignSpace.{field_name}[{i}] must be a string, got {describe(text)}"
                    )
        if len(set(self.names)) != size:
            repeated = sorted({n for n in self.names if list(self.names).count(n) > 1})
            raise ValueError(f"DesignSpace.names must be unique, got repeated {repeated}")
        lower = [real_scalar(v, f"DesignSpace.lower[{i}]") for i, v in enumerate(self.lower)]
        upper = [real_scalar(v, f"DesignSpace.upper[{i}]") for i, v in enumerate(self.upper)]
        for i, (lo, hi) in enumerate(zip(lower, upper, strict=True)):
            if not lo < hi:
                raise ValueError(
                    f"DesignSpace bounds of {self.names[i]!r} must be finite with lower < upper, "
                    f"got lower={lo!r}, upper={hi!r}"
                )
        if stiffness:
            first = 6 * n_mounts + n_cylinders
            for i in range(first, size):
                if not lower[i] > 0.0:
                    raise ValueError(
                        f"DesignSpace.lower[{i}] ({self.names[i]!r}, a stiffness on a log scale) "
                        f"must be > 0 N/m, got {lower[i]!r}"
                    )
        object.__setattr__(self, "n_mounts", n_mounts)
        object.__setattr__(self, "n_cylinders", n_cylinders)
        object.__setattr__(self, "stiffness_variables", stiffness)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "units", tuple(self.units))
        object.__setattr__(self, "lower", tuple(lower))
        object.__setattr__(self, "upper", tuple(upper))

    @classmethod
    def paper(
        cls,
        n_cylinders: int = 4,
        n_mounts: int = 3,
        *,
        angle_limit_deg: float = 10.0,
        lead_limit_deg: float = 180.0,
    ) -> DesignSpace:
        """The paper's bounds (docs/model.md §6) for any number of cylinders and mounts.

        Every mount gets the paper's position box and ±``angle_limit_deg`` orientation angles
        (10° in the paper; issue 12's problems widen it), every throw a lead angle in
        ±``lead_limit_deg``. ``DesignSpace.paper()`` is :data:`PAPER_SPACE`.
        """
        n_cylinders = integer(n_cylinders, "n_cylinders", at_least=1)
        n_mounts = integer(n_mounts, "n_mounts", at_least=1)
        angle = real_scalar(angle_limit_deg, "angle_limit_deg", above=0.0)
        lead = real_scalar(lead_limit_deg, "lead_limit_deg", above=0.0)
        names, units, lower, upper = [], [], [], []
        low_position, high_position = PAPER_POSITION_BOUNDS_M
        for i in range(1, n_mounts + 1):
            for axis, lo, hi in zip("xyz", low_position, high_position, strict=True):
                names.append(f"{axis}{i}")
                units.append("m")
                lower.append(lo)
                upper.append(hi)
        for i in range(1, n_mounts + 1):
            for axis in "xyz":
                names.append(f"theta_{axis}{i}")
                units.append("deg")
                lower.append(-angle)
                upper.append(angle)
        for j in range(1, n_cylinders + 1):
            names.append(f"alpha{j}")
            units.append("deg")
            lower.append(-lead)
            upper.append(lead)
        return cls(
            tuple(names),
            tuple(units),
            tuple(lower),
            tuple(upper),
            n_mounts=n_mounts,
            n_cylinders=n_cylinders,
        )

    def with_stiffness(
        self,
        low_n_m: float | tuple[float, float, float],
        high_n_m: float | tuple[float, float, float],
    ) -> DesignSpace:
        """This space plus the local stiffness (k_x, k_y, k_z) of every mount as variables.

        ``low_n_m`` and ``high_n_m`` are one bound for all three axes or one per axis (N/m);
        the variables are named ``k_x1``, ``k_y1``, ``k_z1``, … and map logarithmically.
        """
        if self.stiffness_variables:
            raise ValueError("with_stiffness: this space already has stiffness variables")
        bounds = []
        for name, value in (("low_n_m", low_n_m), ("high_n_m", high_n_m)):
            array = real_array(
                value,
                f"with_stiffness: {name}",
                allowed="a finite stiffness > 0 N/m, or three (k_x, k_y, k_z)",
            )
            array = np.broadcast_to(array, (3,)) if array.ndim == 0 else array
            if array.shape != (3,) or not np.all(array > 0.0):
                raise ValueError(
                    f"with_stiffness: {name} must be a stiffness > 0 N/m or three of them, got "
                    f"{np.asarray(value).tolist()!r}"
                )
            bounds.append(array)
        names = [f"k_{axis}{i}" for i in range(1, self.n_mounts + 1) for axis in "xyz"]
        return DesignSpace(
            (*self.names, *names),
            (*self.units, *(["N/m"] * len(names))),
            (*self.lower, *np.tile(bounds[0], self.n_mounts).tolist()),
            (*self.upper, *np.tile(bounds[1], self.n_mounts).tolist()),
            n_mounts=self.n_mounts,
            n_cylinders=self.n_cylinders,
            stiffness_variables=True,
        )

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def lower_array(self) -> np.ndarray:
        return np.asarray(self.lower)

    @property
    def upper_array(self) -> np.ndarray:
        return np.asarray(self.upper)

    @cached_property
    def log_scale(self) -> np.ndarray:
        """Which variables map logarithmically from [−1, 1] (the stiffness variables)."""
        flags = np.zeros(self.dim, dtype=bool)
        if self.stiffness_variables:
            flags[6 * self.n_mounts + self.n_cylinders :] = True
        flags.setflags(write=False)
        return flags

    def split(self, designs: np.ndarray) -> DesignParts:
        """The named parts of physical design(s) of shape (..., dim): views, no copies.

        A vector of another length (a 4-mount design for a 3-mount space, say) is a ValueError
        that names the length this space expects.
        """
        if not (isinstance(designs, np.ndarray) and designs.dtype == np.float64):
            designs = real_array(
                designs, "designs", allowed=f"real numbers of shape (..., {self.dim})", finite=False
            )
        if designs.ndim == 0 or designs.shape[-1] != self.dim:
            raise ValueError(
                f"designs must have a last axis of length {self.dim} for this space "
                f"({self.n_mounts} mounts x 6 values + {self.n_cylinders} lead angles"
                + (f" + {3 * self.n_mounts} stiffness values" if self.stiffness_variables else "")
                + f"), got shape {designs.shape}"
            )
        return self._cut(designs)

    def _cut(self, vector: np.ndarray) -> DesignParts:
        n, lead = self.n_mounts, self.n_cylinders
        head = vector.shape[:-1]
        positions = vector[..., : 3 * n].reshape(*head, n, 3)
        angles = vector[..., 3 * n : 6 * n].reshape(*head, n, 3)
        leads = vector[..., 6 * n : 6 * n + lead]
        stiffness = (
            vector[..., 6 * n + lead :].reshape(*head, n, 3) if self.stiffness_variables else None
        )
        return DesignParts(positions, angles, leads, stiffness)

    @cached_property
    def part_names(self) -> DesignParts:
        """The variable names cut like a design: e.g. ``part_names.stiffness_n_m[2, 0]`` is
        ``"k_x3"``; for messages that name a variable found through :meth:`split`."""
        return self._cut(np.asarray(self.names, dtype=object))

    def join(self, parts: DesignParts) -> np.ndarray:
        """The inverse of :meth:`split`: one vector (..., dim) from its parts."""
        pieces = [parts.positions_m, parts.angles_deg]
        head = np.shape(parts.leads_deg)[:-1]
        flat = [np.reshape(p, (*head, -1)) for p in pieces] + [np.asarray(parts.leads_deg)]
        if self.stiffness_variables:
            if parts.stiffness_n_m is None:
                raise ValueError("join: this space needs stiffness_n_m, got None")
            flat.append(np.reshape(parts.stiffness_n_m, (*head, -1)))
        out = np.concatenate([np.asarray(f, dtype=float) for f in flat], axis=-1)
        check_designs(out.reshape(-1, out.shape[-1]), self.dim, name="parts")
        return out

    def to_physical(self, a: np.ndarray) -> np.ndarray:
        """v = lo + (a + 1)(hi − lo)/2 for one normalised design (d,) or a batch (B, d); the
        stiffness variables map the same way on log k."""
        a = check_designs(a, self.dim, name="a")
        lo, hi = self._box()
        # The convex form hits the bounds exactly at a = ±1, and the clip only absorbs rounding
        # for a inside the box; a outside it maps linearly outside the bounds.
        v = ((1.0 - a) * lo + (1.0 + a) * hi) / 2.0
        inside = np.abs(a) <= 1.0
        v = np.where(inside, np.clip(v, lo, hi), v)
        if self.stiffness_variables:
            log = self.log_scale
            lower, upper = self.lower_array[log], self.upper_array[log]
            k = np.exp(v[..., log])
            k = np.where(inside[..., log], np.clip(k, lower, upper), k)
            # exp(log k) is not k to the last bit: the corners of the box are the bounds exactly.
            k = np.where(a[..., log] == 1.0, upper, np.where(a[..., log] == -1.0, lower, k))
            v[..., log] = k
        return v

    def to_normalized(self, v: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_physical`."""
        v = check_designs(v, self.dim, name="v")
        if self.stiffness_variables:
            log = self.log_scale
            bad = v[..., log] <= 0.0
            if np.any(bad):
                raise ValueError(
                    "v: a stiffness variable must be > 0 N/m to map to the normalised box, got "
                    f"{float(v[..., log][bad][0])!r}"
                )
            v = v.copy()
            v[..., log] = np.log(v[..., log])
        lo, hi = self._box()
        return 2.0 * (v - lo) / (hi - lo) - 1.0

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds in the coordinates the map is affine in (log k for stiffness variables)."""
        return self._affine_box

    @cached_property
    def _affine_box(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_box`, built once (read-only): rebuilding two arrays from the bound tuples cost
        a one-design environment step about 30 µs."""
        lo, hi = self.lower_array, self.upper_array
        if self.stiffness_variables:
            lo[self.log_scale] = np.log(lo[self.log_scale])
            hi[self.log_scale] = np.log(hi[self.log_scale])
        lo.setflags(write=False)
        hi.setflags(write=False)
        return lo, hi

    def contains(self, v: np.ndarray) -> np.ndarray | bool:
        """Whether physical design(s) lie inside the bounds (inclusive)."""
        v = check_designs(v, self.dim, name="v")
        inside = np.all((v >= self.lower_array) & (v <= self.upper_array), axis=-1)
        return bool(inside) if inside.ndim == 0 else inside

    def sample(self, rng: np.random.Generator | int | None, n: int | None = None) -> np.ndarray:
        """Uniform physical design(s) in the bounds: shape (d,) when n is None, else (n, d);
        log-uniform for the stiffness variables."""
        rng = np.random.default_rng(rng)
        shape = (self.dim,) if n is None else (integer(n, "n", at_least=0), self.dim)
        return self.to_physical(rng.uniform(-1.0, 1.0, size=shape))


PAPER_SPACE = DesignSpace.paper()
"""The 22-variable design space of docs/model.md §6."""

# Table 4 of the paper: positions in cm, orientation angles in degrees; lead angles omitted (0).
_TABLE_4 = {
    1: ([42, 15, 14, 42, 13, 14, 26, 5, -5], [3, 2, 1, 3, 2, 1, 1, 6, 1]),
    2: ([23, 13, 8, 48, 11, 8, 20, 4, -6], [1, 1, 0, 2, 5, 2, 7, 3, 0]),
    3: ([40, 13, 18, 47, 11, 18, 43, 7, -7], [6, 4, 1, 5, 2, 2, 6, 5, 1]),
    4: ([35, 15, 18, 30, 15, 28, 35, 6, -9], [3, 2, 1, 3, 2, 1, 1, 6, 0]),
    5: ([44, 14, 17, 41, 10, 17, 34, 6, -9], [2, 0, 0, 5, 1, 2, 0, 1, 0]),
}

PAPER_TABLE_4_D_UM = MappingProxyType(
    {
        "paper-run-1": 81.45,
        "paper-run-2": 81.64,
        "paper-run-3": 81.65,
        "paper-run-4": 81.60,
        "paper-run-5": 81.67,
    }
)
"""The peak displacements the paper reports for its Table 4 designs, in µm."""


def _paper_designs() -> MappingProxyType:
    designs = {}
    for run, (positions_cm, angles_deg) in _TABLE_4.items():
        vector = np.concatenate(
            [np.asarray(positions_cm, float) / 100.0, np.asarray(angles_deg, float), np.zeros(4)]
        )
        vector.setflags(write=False)
        designs[f"paper-run-{run}"] = vector
    return MappingProxyType(designs)


PAPER_DESIGNS = _paper_designs()
"""Table 4's five designs as read-only physical arrays of shape (22,), lead angles 0."""
