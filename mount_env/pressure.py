"""The four-stroke cylinder-pressure cycle (docs/model.md §10).

A cycle is held as samples over 720° of crank angle from firing TDC; the model's pressure is their
trigonometric interpolant truncated at half-order 24, so that the excitation stays band-limited and
an FFT of the force over 720° is exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ._checks import check_resolved

__all__ = ["MAX_HALF_ORDER", "MIN_SAMPLES", "PressureCycle", "synthetic_pressure_cycle"]

MAX_HALF_ORDER = 24
"""Highest half order kept in the pressure interpolant (twelve engine orders)."""

MIN_SAMPLES = 2 * MAX_HALF_ORDER + 2
"""Fewest samples that resolve every kept half order without aliasing (50)."""


def _real_scalar(owner: str, name: str, value: Any, low: float, high: float, *, open_low: bool):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{owner}: {name} must be a real number, got {value!r}")
    number = float(value)
    above = number > low if open_low else number >= low
    if not (math.isfinite(number) and above and number <= high):
        bracket = "(" if open_low else "["
        raise ValueError(f"{owner}: {name} must be in {bracket}{low}, {high}], got {value!r}")
    return number


@dataclass(frozen=True, eq=True)
class PressureCycle:
    """Cylinder pressure over one four-stroke cycle: N ≥ 50 uniform samples (Pa) over 720°.

    Sample k is the pressure at θ = k·720°/N after firing TDC. Two cycles with the same samples are
    equal and hash equally, so a cycle can be part of a cache key.
    """

    samples_pa: tuple[float, ...]
    """Pressure samples in pascal, starting at firing TDC, uniformly spaced over 720°."""

    def __post_init__(self) -> None:
        raw = self.samples_pa
        if isinstance(raw, (str, bytes)) or raw is None:
            raise ValueError(
                f"PressureCycle.samples_pa must be a sequence of real numbers, got {raw!r}"
            )
        array = np.asarray(raw)
        if array.dtype.kind not in "iuf" or array.ndim != 1:
            raise ValueError(
                "PressureCycle.samples_pa must be a 1-D sequence of real numbers, got an array "
                f"of dtype {array.dtype} and shape {array.shape}"
            )
        if array.size < MIN_SAMPLES:
            raise ValueError(
                f"PressureCycle.samples_pa must have at least {MIN_SAMPLES} samples over 720°, "
                f"got {array.size}"
            )
        array = array.astype(float)
        bad = np.flatnonzero(~np.isfinite(array) | (array < 0.0))
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                "PressureCycle.samples_pa must be finite and >= 0 Pa, got "
                f"{float(array[k])!r} at sample {k}"
            )
        check_resolved(array, "PressureCycle.samples_pa", positive=False)
        object.__setattr__(self, "samples_pa", tuple(array.tolist()))

    def __hash__(self) -> int:
        # Computed once: a cycle is part of the force cache key, hashed on every lookup.
        value = self.__dict__.get("_hash")
        if value is None:
            value = hash(self.samples_pa)
            self.__dict__["_hash"] = value
        return value

    @property
    def n_samples(self) -> int:
        return len(self.samples_pa)

    @cached_property
    def coefficients(self) -> np.ndarray:
        """c_h for h = 0 … 24: ``rfft(samples)[:25] / N`` (read-only, complex)."""
        samples = np.asarray(self.samples_pa)
        c = np.fft.rfft(samples)[: MAX_HALF_ORDER + 1] / samples.size
        c.setflags(write=False)
        return c

    @property
    def mean_pa(self) -> float:
        return float(self.coefficients[0].real)

    def pressure_pa(self, theta_rad: Any) -> np.ndarray:
        """p(θ) = c₀ + 2 Re Σ_{h=1}^{24} c_h e^{ihθ/2}, θ in radians after firing TDC."""
        theta = np.asarray(theta_rad, dtype=float)
        h = np.arange(1, MAX_HALF_ORDER + 1)
        phase = np.exp(1j * np.multiply.outer(theta, h) / 2.0)
        return self.coefficients[0].real + 2.0 * (phase @ self.coefficients[1:]).real

    def __repr__(self) -> str:
        peak = max(self.samples_pa)
        return (
            f"PressureCycle(n_samples={self.n_samples}, mean_pa={self.mean_pa:.6g}, "
            f"peak_pa={peak:.6g})"
        )


def synthetic_pressure_cycle(
    compression_ratio: float,
    polytropic_exponent: float,
    intake_pa: float,
    combustion_ratio: float,
    burn_start_deg: float,
    burn_duration_deg: float,
    rod_ratio: float,
    wiebe_a: float = 5.0,
    wiebe_m: float = 2.0,
    n_samples: int = 720,
) -> PressureCycle:
    """A single-zone cycle: polytropic compression and expansion, Wiebe heat release.

    For a gasoline engine (ε = 10.5, κ = 1.32, 1 bar intake, Π = 5, burn from −15° over 50°) the
    peak is about 64 bar near 17° after TDC. The gas exchange strokes sit at the intake pressure.
    """
    owner = "synthetic_pressure_cycle"
    eps = _real_scalar(owner, "compression_ratio", compression_ratio, 1.0, 100.0, open_low=True)
    kappa = _real_scalar(
        owner, "polytropic_exponent", polytropic_exponent, 1.0, 2.0, open_low=False
    )
    p_in = _real_scalar(owner, "intake_pa", intake_pa, 0.0, 1e8, open_low=True)
    ratio = _real_scalar(owner, "combustion_ratio", combustion_ratio, 1.0, 100.0, open_low=False)
    start = _real_scalar(owner, "burn_start_deg", burn_start_deg, -180.0, 180.0, open_low=False)
    duration = _real_scalar(
        owner, "burn_duration_deg", burn_duration_deg, 0.0, 360.0, open_low=True
    )
    lam = _real_scalar(owner, "rod_ratio", rod_ratio, 0.0, 0.999, open_low=True)
    a = _real_scalar(owner, "wiebe_a", wiebe_a, 0.0, 100.0, open_low=True)
    m = _real_scalar(owner, "wiebe_m", wiebe_m, 0.0, 20.0, open_low=False)
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)):
        raise ValueError(
            f"{owner}: n_samples must be an integer >= {MIN_SAMPLES}, got {n_samples!r}"
        )
    if n_samples < MIN_SAMPLES:
        raise ValueError(f"{owner}: n_samples must be an integer >= {MIN_SAMPLES}, got {n_samples}")

    theta_deg = np.arange(n_samples) * 720.0 / n_samples
    theta_deg = np.where(theta_deg >= 360.0, theta_deg - 720.0, theta_deg)
    theta = np.radians(theta_deg)
    sin = np.sin(theta)
    volume = 1.0 + 0.5 * (eps - 1.0) * (
        1.0 - np.cos(theta) + (1.0 - np.sqrt(1.0 - lam**2 * sin**2)) / lam
    )
    motored = p_in * (eps / volume) ** kappa
    progress = np.clip((theta_deg - start) / duration, 0.0, None)
    burned = np.where(theta_deg >= start, 1.0 - np.exp(-a * progress ** (m + 1.0)), 0.0)
    pressure = np.where(np.abs(theta_deg) <= 180.0, motored * (1.0 + (ratio - 1.0) * burned), p_in)
    return PressureCycle(tuple(pressure.tolist()))
