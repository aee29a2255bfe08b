"""Compiled kernels for the hot path: the harmonic solve and the peak search, per design.

They take the matrices the physics modules assemble (K, F_k, M and the maps T_i) and do only the
linear algebra and the peak search of :mod:`mount_env.response`, step for step the same algorithm
as its NumPy path, so that the two agree to rounding. Importing this module requires numba.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, error_model="numpy")
def _solve_in_place(a: np.ndarray, n: int) -> bool:
    """Gaussian elimination with partial pivoting on the augmented matrix a (n, n + 1)."""
    for col in range(n):
        pivot = col
        largest = a[col, col].real ** 2 + a[col, col].imag ** 2
        for row in range(col + 1, n):
            size = a[row, col].real ** 2 + a[row, col].imag ** 2
            if size > largest:
                largest, pivot = size, row
        if largest == 0.0:
            return False
        if pivot != col:
            for j in range(col, n + 1):
                a[col, j], a[pivot, j] = a[pivot, j], a[col, j]
        inverse = 1.0 / a[col, col]
        for row in range(col + 1, n):
            factor = a[row, col] * inverse
            if factor != 0.0:
                for j in range(col, n + 1):
                    a[row, j] -= factor * a[col, j]
    for row in range(n - 1, -1, -1):
        total = a[row, n]
        for j in range(row + 1, n):
            total -= a[row, j] * a[j, n]
        a[row, n] = total / a[row, row]
    return True


@nb.njit(cache=True, error_model="numpy")
def _derivatives(coefficients: np.ndarray, t: float) -> tuple[float, float, float]:
    """‖d‖² and its first two τ-derivatives at τ = t from its harmonics G_m."""
    z = complex(math.cos(t), math.sin(t))
    phase = complex(1.0, 0.0)
    g0 = g1 = g2 = 0.0
    for m in range(coefficients.shape[0]):
        value = coefficients[m] * phase
        g0 += value.real
        g1 -= m * value.imag  # Re(i m G e^{imτ})
        g2 -= m * m * value.real
        phase *= z
    return g0, g1, g2


@nb.njit(cache=True, error_model="numpy")
def _peak_squared(
    coefficients: np.ndarray, cos_table: np.ndarray, sin_table: np.ndarray, newton_steps: int
) -> float:
    """max ‖d‖² from its harmonics G_m, with the grid's cos mτ_n and sin mτ_n tables (2K+1, N)."""
    n_coef, grid = cos_table.shape
    step = 2.0 * math.pi / grid
    g = np.zeros(grid)
    slope = np.zeros(grid)
    curvature = 0.0
    for m in range(n_coef):
        re, im = coefficients[m].real, coefficients[m].imag
        curvature += m * m * abs(coefficients[m])
        for n in range(grid):
            g[n] += re * cos_table[m, n] - im * sin_table[m, n]
            slope[n] -= m * (re * sin_table[m, n] + im * cos_table[m, n])
    best = g.max()
    grid_max = best
    for n in range(grid):
        if g[n] < g[n - 1] or g[n] < g[(n + 1) % grid]:
            continue
        if g[n] + abs(slope[n]) * step + 0.5 * curvature * step * step < grid_max:
            continue
        start = step * n
        offset = 0.0
        for _ in range(newton_steps):
            _, g1, g2 = _derivatives(coefficients, start + offset)
            if g2 < 0.0:
                newton = -g1 / g2
            else:
                newton = (1.0 if g1 > 0.0 else (-1.0 if g1 < 0.0 else 0.0)) * step
            newton = min(max(newton, -step), step)
            offset = min(max(offset + newton, -step), step)
        value, _, _ = _derivatives(coefficients, start + offset)
        if value > best:
            best = value
    return best


def _mount_peaks(
    stiffness: np.ndarray,
    forces: np.ndarray,
    mass: np.ndarray,
    maps: np.ndarray,
    omega: np.ndarray,
    beta: np.ndarray,
    cos_table: np.ndarray,
    sin_table: np.ndarray,
    newton_steps: int,
) -> np.ndarray:
    """D_i for every design: stiffness (B, 6, 6), forces F_k (B, K, 6), mass (B, 6, 6), maps T_i
    (B, n_m, 3, 6), ω and β_d (B,); the last three may be broadcast views of one engine.

    A design whose impedance matrix is exactly singular gets NaN peaks; the caller reports it.
    """
    n_designs, n_orders = forces.shape[0], forces.shape[1]
    n_mounts = maps.shape[1]
    out = np.empty((n_designs, n_mounts))
    for b in nb.prange(n_designs):
        augmented = np.empty((6, 7), dtype=np.complex128)
        q = np.empty((n_orders, 6), dtype=np.complex128)
        singular = False
        for k in range(n_orders):
            kw = (k + 1) * omega[b]
            factor = complex(1.0, kw * beta[b])
            for r in range(6):
                for c in range(6):
                    augmented[r, c] = factor * stiffness[b, r, c] - kw * kw * mass[b, r, c]
                augmented[r, 6] = forces[b, k, r]
            if not _solve_in_place(augmented, 6):
                singular = True
                break
            for r in range(6):
                q[k, r] = augmented[r, 6]
        if singular:
            for i in range(n_mounts):
                out[b, i] = np.nan
            continue
        harmonics = np.empty((n_orders, 3), dtype=np.complex128)
        coefficients = np.empty(2 * n_orders + 1, dtype=np.complex128)
        for i in range(n_mounts):
            for k in range(n_orders):
                for c in range(3):
                    total = complex(0.0, 0.0)
                    for j in range(6):
                        total += maps[b, i, c, j] * q[k, j]
                    harmonics[k, c] = total
            for m in range(2 * n_orders + 1):
                coefficients[m] = 0.0
            for k in range(n_orders):
                for l in range(n_orders):
                    dot = complex(0.0, 0.0)
                    cross = complex(0.0, 0.0)
                    for c in range(3):
                        dot += harmonics[k, c] * harmonics[l, c]
                        cross += harmonics[k, c] * harmonics[l, c].conjugate()
                    coefficients[k + l + 2] += 0.5 * dot  # orders k+1 and l+1
                    if k > l:
                        coefficients[k - l] += cross
                    elif k == l:
                        coefficients[0] += 0.5 * cross
            out[b, i] = math.sqrt(_peak_squared(coefficients, cos_table, sin_table, newton_steps))
    return out


_parallel = nb.njit(cache=True, parallel=True, error_model="numpy")(_mount_peaks)
_serial = nb.njit(cache=True, error_model="numpy")(_mount_peaks)
_PARALLEL_FROM = 64
"""Below this batch size threads cost more than they save, and on a loaded machine far more."""


def mount_peaks_kernel(*args: object) -> np.ndarray:
    """D_i for a batch: the serial kernel for small batches, the threaded one for large.

    Both compile the same per-design arithmetic with no reductions across designs, so a design's D
    is the same to the last bit whichever runs it and whatever batch it is in (a test checks it).
    """
    kernel = _parallel if args[0].shape[0] >= _PARALLEL_FROM else _serial
    return kernel(*args)
