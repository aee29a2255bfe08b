"""The solver's inner loops, written once: K and T_i, the harmonic solve and the peak search.

This module is plain Python on NumPy arrays and scalars. :mod:`mount_env._fast` compiles these very
functions with numba for every result the package reports; the "numpy" backend runs the same
source in the interpreter (slow, for a machine without numba and for the tests that check the
compiled code against its own source). There is no second implementation to drift.

Conventions (docs/model.md §4, §5, §11): T_i = [I | −[r_i]×], K_i = R_i diag(k_i) R_iᵀ and
K = Σ T_iᵀ K_i T_i; harmonics are numbered 1..H in a peak variable τ (τ = ωt without a pressure
cycle, ωt/2 with one), so harmonic k has angular frequency w_k = k·ω_base, and
Q_k = ((1 + i w_k β) K − w_k² M)⁻¹ F_k.
"""

from __future__ import annotations

import math

import numpy as np

from .mounts import rotation_entries

try:  # compiled callers see these as numba functions; the interpreter sees plain Python
    from numba import prange
    from numba.extending import register_jitable

    def jitable(function):
        return register_jitable(error_model="numpy")(function)

    def inlined(function):  # small helpers: inlined, so no call or reference-count traffic
        return register_jitable(error_model="numpy", inline="always")(function)

    register_jitable(inline="always")(rotation_entries)
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the fallback alive
    prange = range

    def jitable(function):
        return function

    inlined = jitable


@jitable
def mount_system(
    positions: np.ndarray,
    angles_deg: np.ndarray,
    k_local: np.ndarray,
    stiffness: np.ndarray,
    maps: np.ndarray,
    local: np.ndarray,
) -> None:
    """K (6, 6), T_i (n_m, 3, 6) and the body-frame K_i (n_m, 3, 3) of one design, in place.

    positions and angles are (n_m, 3), k_local (n_m, 3). The blocks of T_iᵀ K_i T_i are K_i,
    −K_i S_i, S_i K_i and −S_i K_i S_i with S_i = [r_i]×; K is symmetrised exactly.
    """
    n_mounts = positions.shape[0]
    for i in range(6):
        for j in range(6):
            stiffness[i, j] = 0.0
    rot = np.empty((3, 3))
    skew = np.empty((3, 3))
    ks = np.empty((3, 3))
    for m in range(n_mounts):
        rx, ry, rz = positions[m, 0], positions[m, 1], positions[m, 2]
        ax = math.radians(angles_deg[m, 0])
        ay = math.radians(angles_deg[m, 1])
        az = math.radians(angles_deg[m, 2])
        entries = rotation_entries(
            math.cos(ax), math.cos(ay), math.cos(az), math.sin(ax), math.sin(ay), math.sin(az)
        )
        for index in range(9):
            rot[index // 3, index % 3] = entries[index]
        for i in range(3):
            for j in range(3):
                total = 0.0
                for c in range(3):
                    total += rot[i, c] * k_local[m, c] * rot[j, c]
                local[m, i, j] = total
        skew[0, 0], skew[0, 1], skew[0, 2] = 0.0, -rz, ry
        skew[1, 0], skew[1, 1], skew[1, 2] = rz, 0.0, -rx
        skew[2, 0], skew[2, 1], skew[2, 2] = -ry, rx, 0.0
        t = maps[m]
        for i in range(3):
            for j in range(3):
                t[i, j] = 1.0 if i == j else 0.0
                t[i, 3 + j] = -skew[i, j]
        for i in range(3):
            for j in range(3):
                total = 0.0
                for c in range(3):
                    total += local[m, i, c] * skew[c, j]
                ks[i, j] = total  # K_i S_i
        for i in range(3):
            for j in range(3):
                stiffness[i, j] += local[m, i, j]
                stiffness[i, 3 + j] -= ks[i, j]
                sk = 0.0  # (S_i K_i)_ij
                sks = 0.0  # (S_i K_i S_i)_ij
                for c in range(3):
                    sk += skew[i, c] * local[m, c, j]
                    sks += skew[i, c] * ks[c, j]
                stiffness[3 + i, j] += sk
                stiffness[3 + i, 3 + j] -= sks
    for i in range(6):
        for j in range(i + 1, 6):
            mean = 0.5 * (stiffness[i, j] + stiffness[j, i])
            stiffness[i, j] = mean
            stiffness[j, i] = mean


@jitable
def design_forces(
    leads_deg: np.ndarray,
    real: np.ndarray,
    imag: np.ndarray,
    balance_scale: float,
    engine_forces: np.ndarray,
    out: np.ndarray,
) -> None:
    """F_k (H, 6) of one design into out, from its lead angles (deg): ω² U_b Σ_j trig_j
    (real_j + i imag_j) + Σ_s scales_s parts_s, with trig = (cos α_j, sin α_j) and the
    design-free term ``engine_forces`` (H, 6) given.

    :func:`excitation.combine`'s arithmetic (its einsum loops sum over j in order from zero, then
    scale and add), written once here so that the compiled paths give a design the same
    harmonics whether it is evaluated alone or in a batch of any size.
    """
    n_cylinders = leads_deg.shape[0]
    trig = np.empty(2 * n_cylinders)
    for j in range(n_cylinders):
        angle = math.radians(leads_deg[j])
        trig[j] = math.cos(angle)
        trig[n_cylinders + j] = math.sin(angle)
    scale = complex(balance_scale, 0.0)
    for h in range(real.shape[1]):
        for c in range(real.shape[2]):
            re = 0.0
            im = 0.0
            for j in range(2 * n_cylinders):
                re += trig[j] * real[j, h, c]
                im += trig[j] * imag[j, h, c]
            out[h, c] = complex(re, im) * scale + engine_forces[h, c]


def forces_batch(
    leads_deg: np.ndarray,
    real: np.ndarray,
    imag: np.ndarray,
    balance_scale: np.ndarray,
    engine_forces: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`design_forces` for a batch: leads (B, n_cyl), ω² U_b (E,) and the design-free
    term (E, H, 6) for E = 1 or B engines, into out (B, H, 6)."""
    shared = balance_scale.shape[0] == 1
    for b in range(leads_deg.shape[0]):
        e = 0 if shared else b
        design_forces(leads_deg[b], real, imag, balance_scale[e], engine_forces[e], out[b])


@jitable
def add_congruence(a: np.ndarray, skew: np.ndarray, out: np.ndarray) -> None:
    """out (6, 6) = T_iᵀ A T_i for T_i = [I | −S] (S = skew): the blocks A, −A S, S A, −S A S."""
    for i in range(3):
        for j in range(3):
            a_s = 0.0  # (A S)_ij
            s_a = 0.0  # (S A)_ij
            s_a_s = 0.0  # (S A S)_ij
            for c in range(3):
                a_s += a[i, c] * skew[c, j]
                s_a += skew[i, c] * a[c, j]
                for e in range(3):
                    s_a_s += skew[i, c] * a[c, e] * skew[e, j]
            out[i, j] = a[i, j]
            out[i, 3 + j] = -a_s
            out[3 + i, j] = s_a
            out[3 + i, 3 + j] = -s_a_s


@jitable
def stiffness_derivatives(
    positions: np.ndarray,
    angles_deg: np.ndarray,
    k_scale: np.ndarray,
    local: np.ndarray,
    n_leads: int,
    d_local: np.ndarray,
    d_stiffness: np.ndarray,
) -> None:
    """∂K/∂x (dim, 6, 6) for every design variable x of the layout (positions in m, angles and
    leads in degrees, stiffness variables in N/m; the leads' rows are zero), and the body-frame
    ∂K_i/∂x of each mount's own angles (d_local[i, 0:3]) and stiffness variables
    (d_local[i, 3:6], zero without them), from the K_i (``local``) of :func:`mount_system`.

    k_scale (n_m, 3) is ∂k_local/∂(stiffness variable): the engine's stiffness factors.
    With ∂R/∂θ_a = [ω_a]× R (ω_z = e_z, ω_y = R_z e_y, ω_x = R_z R_y e_x for R = R_z R_y R_x),
    ∂K_i/∂θ_a = [ω_a]× K_i − K_i [ω_a]×; a position moves S_i = [r_i]× by [e_c]×.
    """
    n_mounts = positions.shape[0]
    dim = d_stiffness.shape[0]
    with_k = dim > 6 * n_mounts + n_leads
    per_degree = math.pi / 180.0
    for v in range(dim):
        for i in range(6):
            for j in range(6):
                d_stiffness[v, i, j] = 0.0
    skew = np.empty((3, 3))
    rot = np.empty((3, 3))
    axis = np.empty((3, 3))
    spin = np.empty((3, 3))
    a = np.empty((3, 3))
    for m in range(n_mounts):
        rx, ry, rz = positions[m, 0], positions[m, 1], positions[m, 2]
        skew[0, 0], skew[0, 1], skew[0, 2] = 0.0, -rz, ry
        skew[1, 0], skew[1, 1], skew[1, 2] = rz, 0.0, -rx
        skew[2, 0], skew[2, 1], skew[2, 2] = -ry, rx, 0.0
        ax = math.radians(angles_deg[m, 0])
        ay = math.radians(angles_deg[m, 1])
        az = math.radians(angles_deg[m, 2])
        cx, cy, cz = math.cos(ax), math.cos(ay), math.cos(az)
        sx, sy, sz = math.sin(ax), math.sin(ay), math.sin(az)
        entries = rotation_entries(cx, cy, cz, sx, sy, sz)
        for index in range(9):
            rot[index // 3, index % 3] = entries[index]
        axis[0, 0], axis[0, 1], axis[0, 2] = cz * cy, sz * cy, -sy
        axis[1, 0], axis[1, 1], axis[1, 2] = -sz, cz, 0.0
        axis[2, 0], axis[2, 1], axis[2, 2] = 0.0, 0.0, 1.0
        k_i = local[m]
        for c in range(3):  # positions: [0, −K_i E; E K_i, −E K_i S − S K_i E], E = [e_c]×
            row = d_stiffness[3 * m + c]
            for i in range(3):
                for j in range(3):
                    e_k = 0.0  # (E K_i)_ij
                    e_k_s = 0.0  # (E K_i S)_ij
                    s_k_e = 0.0  # (S K_i E)_ij
                    for p in range(3):
                        e_ip = _levi(c, p, i)  # E_ip = (e_c × e_p)_i
                        e_k += e_ip * k_i[p, j]
                        for t in range(3):
                            e_k_s += e_ip * k_i[p, t] * skew[t, j]
                            s_k_e += skew[i, p] * k_i[p, t] * _levi(c, j, t)
                    row[3 + i, j] = e_k
                    row[j, 3 + i] = e_k  # (−K_i E)_ji = (E K_i)_ij, K_i symmetric
                    row[3 + i, 3 + j] = -(e_k_s + s_k_e)
        for c in range(3):  # angles
            w0, w1, w2 = axis[c, 0], axis[c, 1], axis[c, 2]
            spin[0, 0], spin[0, 1], spin[0, 2] = 0.0, -w2, w1
            spin[1, 0], spin[1, 1], spin[1, 2] = w2, 0.0, -w0
            spin[2, 0], spin[2, 1], spin[2, 2] = -w1, w0, 0.0
            for i in range(3):
                for j in range(3):
                    total = 0.0
                    for p in range(3):
                        total += spin[i, p] * k_i[p, j] - k_i[i, p] * spin[p, j]
                    a[i, j] = per_degree * total
                    d_local[m, c, i, j] = a[i, j]
            add_congruence(a, skew, d_stiffness[3 * n_mounts + 3 * m + c])
        for c in range(3):  # stiffness variables: k_scale R_c R_cᵀ
            for i in range(3):
                for j in range(3):
                    a[i, j] = k_scale[m, c] * rot[i, c] * rot[j, c] if with_k else 0.0
                    d_local[m, 3 + c, i, j] = a[i, j]
            if with_k:
                add_congruence(a, skew, d_stiffness[6 * n_mounts + n_leads + 3 * m + c])


@jitable
def _levi(i: int, j: int, k: int) -> float:
    """(e_i × e_j)_k, the Levi-Civita symbol ε_ijk: ([e_c]×)_ip = ε_cpi."""
    if i == j or j == k or i == k:
        return 0.0
    return 1.0 if (j - i) % 3 == 1 else -1.0


@jitable
def solve_in_place(a: np.ndarray, n: int) -> bool:
    """Gaussian elimination with partial pivoting on the augmented matrix a (n, n + r): the
    solutions overwrite columns n … n + r − 1 (the diagonal then holds the pivots' reciprocals).

    Each right-hand side sees the same operations in the same order whatever r is, so the
    gradient path's a (6, 13) (F_k and the identity, for Z_k⁻¹) gives Q_k the value path's bits.
    """
    width = a.shape[1]
    for col in range(n):
        pivot = col
        largest = a[col, col].real ** 2 + a[col, col].imag ** 2
        for row in range(col + 1, n):
            size = a[row, col].real ** 2 + a[row, col].imag ** 2
            if size > largest:
                largest, pivot = size, row
        if not largest > 0.0:
            return False
        if pivot != col:
            for j in range(col, width):
                a[col, j], a[pivot, j] = a[pivot, j], a[col, j]
        p = a[col, col]
        if largest < 1e300:  # 1/p = conj(p)/|p|²: one real division instead of a complex one
            scale = 1.0 / largest
            inverse = complex(p.real * scale, -p.imag * scale)
        else:  # |p|² would overflow
            inverse = 1.0 / p
        a[col, col] = inverse  # kept for the back substitution (the column below is done)
        for row in range(col + 1, n):
            factor = a[row, col] * inverse
            if factor != 0.0:
                for j in range(col + 1, width):
                    a[row, j] -= factor * a[col, j]
    for rhs in range(n, width):
        for row in range(n - 1, -1, -1):
            total = a[row, rhs]
            for j in range(row + 1, n):
                total -= a[row, j] * a[j, rhs]
            a[row, rhs] = total * a[row, row]
    return True


@jitable
def solve_harmonics(
    stiffness: np.ndarray,
    forces: np.ndarray,
    multipliers: np.ndarray,
    mass: np.ndarray,
    omega_base: float,
    beta: float,
    augmented: np.ndarray,
    q: np.ndarray,
    inverse: np.ndarray,
) -> bool:
    """Q_k into q (K, 6) from F_k (K, 6) at w_k = m_k ω_base; False if an impedance is singular.

    With ``inverse`` (K, 6, 6) (not (0, 6, 6)) and augmented (6, 13), Z_k⁻¹ too: the adjoint
    solves of the gradient need it, and it costs one elimination with six more columns.
    """
    invert = inverse.shape[0] > 0
    for k in range(forces.shape[0]):
        kw = multipliers[k] * omega_base
        damping = kw * beta
        for r in range(6):
            for c in range(6):
                # (1 + ikωβ) K − (kω)² M, built from its real and imaginary parts.
                augmented[r, c] = complex(
                    stiffness[r, c] - kw * kw * mass[r, c], damping * stiffness[r, c]
                )
            augmented[r, 6] = forces[k, r]
        if invert:
            for r in range(6):
                for c in range(6):
                    augmented[r, 7 + c] = 1.0 if r == c else 0.0
        if not solve_in_place(augmented, 6):
            return False
        for r in range(6):
            q[k, r] = augmented[r, 6]
        if invert:
            for r in range(6):
                for c in range(6):
                    inverse[k, r, c] = augmented[r, 7 + c]
    return True


@inlined
def quartic_start(g_2: float, g_1: float, g0: float, g1: float, g2: float) -> float:
    """Where (in grid steps, within ±1) the quartic through five grid values peaks: a start for
    Newton's method a few digits closer than the parabola's, which saves one evaluation."""
    # p(u) = c0 + c1 u + c2 u² + c3 u³ + c4 u⁴ through the values at u = −2 … 2; these are
    # c1, 2 c2, 3 c3 and 4 c4, the coefficients of p′.
    d1 = (g_2 - 8.0 * g_1 + 8.0 * g1 - g2) * (1.0 / 12.0)
    d2 = (-g_2 + 16.0 * g_1 - 30.0 * g0 + 16.0 * g1 - g2) * (1.0 / 12.0)
    d3 = (-g_2 + 2.0 * g_1 - 2.0 * g1 + g2) * 0.25
    d4 = (g_2 - 4.0 * g_1 + 6.0 * g0 - 4.0 * g1 + g2) * (1.0 / 6.0)
    bend = g_1 - 2.0 * g0 + g1
    if not bend < 0.0:
        return 0.0
    u = min(max(0.5 * (g_1 - g1) / bend, -1.0), 1.0)  # the parabola's peak
    curve = d2 + u * (2.0 * d3 + u * 3.0 * d4)  # one Newton step on p′: cheap, no trigonometry
    if curve < 0.0:
        u = min(max(u - (d1 + u * (d2 + u * (d3 + u * d4))) / curve, -1.0), 1.0)
    return u


@inlined
def turn(base: complex, delta: float) -> complex:
    """base · e^{iδ} for |δ| ≤ 0.1, e^{iδ} by its Taylor series to δ¹¹ (error < 2e-21): the peak
    search's points sit within a grid step of a grid point whose e^{iτ_n} is computed once."""
    x = delta * delta
    cos = 1.0 - x / 2.0 * (1.0 - x / 12.0 * (1.0 - x / 30.0 * (1.0 - x / 56.0 * (1.0 - x / 90.0))))
    sin = delta * (
        1.0 - x / 6.0 * (1.0 - x / 20.0 * (1.0 - x / 42.0 * (1.0 - x / 72.0 * (1.0 - x / 110.0))))
    )
    return base * complex(cos, sin)


CONVERGED = 1e-9
"""Newton stops once its step is below this (rad of τ): ‖d‖² is then within ~(g''/g)·1e-18 of
the local maximum, far below rounding of the result."""


@jitable
def peak_squared(
    harmonics: np.ndarray,
    multipliers: np.ndarray,
    cos_table: np.ndarray,
    sin_table: np.ndarray,
    newton_steps: int,
    d: np.ndarray,
    g: np.ndarray,
) -> tuple:
    """(max, argmax) over a period of ‖d(τ)‖² for d(τ) = Re Σ_k H_k e^{i m_k τ}, harmonics
    (K, 3), with the grid's cos m_k τ_n and sin m_k τ_n tables (K, N) and scratch d (3, N)
    and g (N,).

    d is summed on the grid (the loop over n vectorises), then each grid local maximum n is a
    candidate: it brackets a true local maximum τ* within ±h (h = 2π/N). The grid point nearest
    τ* is n or a neighbour, no higher than g_n, and at most h/2 away, so ‖d(τ*)‖² ≤ g_n + C h²/8
    with C = 2 (A₁² + A₀ A₂) ≥ max |g″|, A_p = Σ_k m_k^p ‖H_k‖. Candidates that cannot beat the
    best value found so far that way are skipped (the grid's maximum is polished first); the
    others are polished by Newton's method on τ, started from the quartic through five grid
    values. Every value taken is ‖d‖² at a real instant, so the result never exceeds the true
    peak and is at least the grid's maximum. The instant τ* where the maximum was taken is
    returned with it: the gradient is taken there (envelope theorem).
    """
    n_orders = harmonics.shape[0]
    grid = cos_table.shape[1]
    step = 2.0 * math.pi / grid
    x, y, z = d[0], d[1], d[2]
    for n in range(grid):
        x[n] = y[n] = z[n] = 0.0
    for k in range(n_orders):  # the three components together: each table entry loaded once
        r0, i0 = harmonics[k, 0].real, harmonics[k, 0].imag
        r1, i1 = harmonics[k, 1].real, harmonics[k, 1].imag
        r2, i2 = harmonics[k, 2].real, harmonics[k, 2].imag
        cos_k, sin_k = cos_table[k], sin_table[k]
        for n in range(grid):
            c, s = cos_k[n], sin_k[n]
            x[n] += r0 * c - i0 * s
            y[n] += r1 * c - i1 * s
            z[n] += r2 * c - i2 * s
    for n in range(grid):
        g[n] = x[n] * x[n] + y[n] * y[n] + z[n] * z[n]
    s0 = s1 = s2 = 0.0
    for k in range(n_orders):
        size = 0.0
        for c in range(3):
            size += harmonics[k, c].real ** 2 + harmonics[k, c].imag ** 2
        size = math.sqrt(size)
        s0 += size
        s1 += multipliers[k] * size
        s2 += multipliers[k] * multipliers[k] * size
    curvature = 2.0 * (s1 * s1 + s0 * s2)
    best = g[0]
    top = 0
    for n in range(1, grid):
        if g[n] > best:
            best = g[n]
            top = n
    tau = step * top
    margin = curvature * step * step / 8.0
    for visit in range(grid + 1):  # the grid's maximum first, then the other grid maxima
        n = top if visit == 0 else visit - 1
        if (visit > 0 and n == top) or g[n] + margin < best:
            continue
        left = g[n - 1] if n > 0 else g[grid - 1]
        right = g[n + 1] if n + 1 < grid else g[0]
        if g[n] < left or g[n] < right:
            continue
        base = complex(math.cos(step * n), math.sin(step * n))
        offset = step * quartic_start(
            g[n - 2] if n > 1 else g[n - 2 + grid],
            left,
            g[n],
            right,
            g[n + 2] if n + 2 < grid else g[n + 2 - grid],
        )
        for iteration in range(newton_steps + 1):
            # ‖d‖², g′ = 2 d·d′ and g″ = 2 (d′·d′ + d·d″) at τ_n + offset, with e^{i m_k τ}
            # by repeated products of z = e^{iτ} (written out here: this is the hot loop).
            z = turn(base, offset)
            phase = complex(1.0, 0.0)
            power = 0
            d0 = d1 = d2 = 0.0
            v0 = v1 = v2 = 0.0
            a0 = a1 = a2 = 0.0
            for k in range(n_orders):
                while power < multipliers[k]:
                    phase *= z
                    power += 1
                m = float(multipliers[k])
                h0 = harmonics[k, 0] * phase
                h1 = harmonics[k, 1] * phase
                h2 = harmonics[k, 2] * phase
                d0 += h0.real
                d1 += h1.real
                d2 += h2.real
                v0 -= m * h0.imag  # Re(i m H e^{imτ})
                v1 -= m * h1.imag
                v2 -= m * h2.imag
                a0 -= m * m * h0.real
                a1 -= m * m * h1.real
                a2 -= m * m * h2.real
            value = d0 * d0 + d1 * d1 + d2 * d2
            if value > best:
                best = value
                tau = step * n + offset
            if iteration == newton_steps:
                break
            g1 = 2.0 * (d0 * v0 + d1 * v1 + d2 * v2)
            g2 = 2.0 * (v0 * v0 + v1 * v1 + v2 * v2 + d0 * a0 + d1 * a1 + d2 * a2)
            if g2 < 0.0:
                newton = -g1 / g2
            else:
                newton = (1.0 if g1 > 0.0 else (-1.0 if g1 < 0.0 else 0.0)) * step
            newton = min(max(newton, -step), step)
            offset = min(max(offset + newton, -step), step)
            if abs(newton) < CONVERGED:
                break  # ‖d‖² here is already within rounding of the local maximum
    return best, tau


@jitable
def peak_gradient(
    mount: int,
    tau: float,
    with_force: bool,
    q: np.ndarray,
    positions: np.ndarray,
    local: np.ndarray,
    inverse: np.ndarray,
    multipliers: np.ndarray,
    omega_base: float,
    beta: float,
    d_forces: np.ndarray,
    d_stiffness: np.ndarray,
    d_local: np.ndarray,
    work: tuple,
    out: np.ndarray,
) -> None:
    """dD_i/dx (or, ``with_force``, dP_i/dx) into out (dim,) at the peak instant τ* = ``tau``.

    Envelope theorem: with y(τ) = Re Σ_k γ_k' Y_k (Y_k = T_i Q_k for D_i, c_k K_i T_i Q_k for
    P_i, c_k = 1 + i w_k β) and its peak ‖y(τ*)‖, dD/dx = y*·∂y(τ*)/∂x / ‖y*‖. The part through
    Q_k = Z_k⁻¹ F_k is one adjoint per harmonic, λ_k = γ_k Z_k⁻¹ T_iᵀ u (Z_k is symmetric; u = y*
    for D_i, K_i y* for P_i, γ_k = e^{i m_k τ*}, times c_k for P_i): it adds Re Σ_k λ_kᵀ ∂F_k
    (the leads) and −⟨∂K, W⟩ with W = Re Σ_k c_k λ_k Q_kᵀ. T_i's dependence on r_i and (for P_i)
    K_i's on the mount's angles and stiffness are the direct terms. NaN where the peak is 0.
    """
    phases, h, weights = work
    n_orders, n_mounts, dim = q.shape[0], positions.shape[0], out.shape[0]
    n_leads = d_forces.shape[0]
    first_k = 6 * n_mounts + n_leads
    k_i = local[mount]
    rx, ry, rz = positions[mount, 0], positions[mount, 1], positions[mount, 2]
    y0 = y1 = y2 = 0.0
    for k in range(n_orders):
        angle = multipliers[k] * tau
        phases[k] = complex(math.cos(angle), math.sin(angle))
        ax, ay, az = q[k, 3], q[k, 4], q[k, 5]
        h[k, 0] = q[k, 0] + (ay * rz - az * ry)
        h[k, 1] = q[k, 1] + (az * rx - ax * rz)
        h[k, 2] = q[k, 2] + (ax * ry - ay * rx)
        if with_force:
            phases[k] *= complex(1.0, multipliers[k] * omega_base * beta)
            g0 = k_i[0, 0] * h[k, 0] + k_i[0, 1] * h[k, 1] + k_i[0, 2] * h[k, 2]
            g1 = k_i[1, 0] * h[k, 0] + k_i[1, 1] * h[k, 1] + k_i[1, 2] * h[k, 2]
            g2 = k_i[2, 0] * h[k, 0] + k_i[2, 1] * h[k, 1] + k_i[2, 2] * h[k, 2]
        else:
            g0, g1, g2 = h[k, 0], h[k, 1], h[k, 2]
        y0 += (phases[k] * g0).real
        y1 += (phases[k] * g1).real
        y2 += (phases[k] * g2).real
    size = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    if not size > 0.0:
        for v in range(dim):
            out[v] = np.nan
        return
    if with_force:
        u0 = k_i[0, 0] * y0 + k_i[0, 1] * y1 + k_i[0, 2] * y2
        u1 = k_i[1, 0] * y0 + k_i[1, 1] * y1 + k_i[1, 2] * y2
        u2 = k_i[2, 0] * y0 + k_i[2, 1] * y1 + k_i[2, 2] * y2
    else:
        u0, u1, u2 = y0, y1, y2
    # T_iᵀ u = (u, r_i × u)
    v0, v1, v2 = u0, u1, u2
    v3, v4, v5 = ry * u2 - rz * u1, rz * u0 - rx * u2, rx * u1 - ry * u0
    for a in range(6):
        for b in range(6):
            weights[a, b] = 0.0
    for v in range(dim):
        out[v] = 0.0
    t0 = t1 = t2 = 0.0  # Re Σ γ_k θ_k
    s0 = s1 = s2 = 0.0  # Re Σ γ_k T_i Q_k (P_i's direct K_i term)
    for k in range(n_orders):
        gamma = phases[k]
        c_k = complex(1.0, multipliers[k] * omega_base * beta)
        z = inverse[k]
        for a in range(6):
            lam = gamma * (
                z[a, 0] * v0
                + z[a, 1] * v1
                + z[a, 2] * v2
                + z[a, 3] * v3
                + z[a, 4] * v4
                + z[a, 5] * v5
            )
            scaled = c_k * lam
            for b in range(6):
                weights[a, b] += (scaled * q[k, b]).real
            for j in range(n_leads):
                out[6 * n_mounts + j] += (lam * d_forces[j, k, a]).real
        t0 += (gamma * q[k, 3]).real
        t1 += (gamma * q[k, 4]).real
        t2 += (gamma * q[k, 5]).real
        s0 += (gamma * h[k, 0]).real
        s1 += (gamma * h[k, 1]).real
        s2 += (gamma * h[k, 2]).real
    for v in range(dim):
        if 6 * n_mounts <= v < first_k:
            continue  # the leads: K does not depend on them
        total = 0.0
        for a in range(6):
            for b in range(6):
                total += d_stiffness[v, a, b] * weights[a, b]
        out[v] -= total
    # T_i's r_i: y*·Re Σ γ_k (θ_k × e_c) = (u × Re Σ γ_k θ_k)_c
    out[3 * mount] += u1 * t2 - u2 * t1
    out[3 * mount + 1] += u2 * t0 - u0 * t2
    out[3 * mount + 2] += u0 * t1 - u1 * t0
    if with_force:  # K_i's angles and stiffness: y*ᵀ ∂K_i Re Σ γ_k T_i Q_k
        for c in range(6):
            if c >= 3 and dim <= first_k:
                break
            total = 0.0
            for a in range(3):
                y_a = y0 if a == 0 else (y1 if a == 1 else y2)
                total += y_a * (
                    d_local[mount, c, a, 0] * s0
                    + d_local[mount, c, a, 1] * s1
                    + d_local[mount, c, a, 2] * s2
                )
            index = 3 * n_mounts + 3 * mount + c if c < 3 else first_k + 3 * mount + c - 3
            out[index] += total
    scale = 1.0 / size
    for v in range(dim):
        out[v] *= scale


@jitable
def one_design(
    positions: np.ndarray,
    angles_deg: np.ndarray,
    k_local: np.ndarray,
    forces: np.ndarray,
    multipliers: np.ndarray,
    mass: np.ndarray,
    omega_base: float,
    beta: float,
    cos_table: np.ndarray,
    sin_table: np.ndarray,
    newton_steps: int,
    want_forces: bool,
    stiffness: np.ndarray,
    peaks: np.ndarray,
    force_peaks: np.ndarray,
    q: np.ndarray,
    scratch: tuple,
    gradient: tuple,
) -> None:
    """Everything for one design: K into ``stiffness``, D_i into ``peaks``, Q_k into ``q`` and,
    with ``want_forces``, P_i (the peak of K_i d_i + C_i ḋ_i) into ``force_peaks``.

    ``gradient`` is None, or (k_scale (n_m, 3), ∂F_k/∂α (n_leads, K, 6), ∂K/∂x (dim, 6, 6),
    dD_i/dx (n_m, dim), dP_i/dx (n_m, dim)), the last three then written too
    (:func:`stiffness_derivatives`, :func:`peak_gradient`); the values' arithmetic is the same.
    numba prunes the ``is None`` branches when it compiles a value run, so that run carries no
    gradient code (with the code in and a flag, the value path was about 8 % slower than before
    the gradient; this way within about 4 %).
    A singular impedance matrix gives NaN peaks and Q; the caller reports it.
    """
    maps, local, augmented, harmonics, d, g, _, wide, inverse, d_local, work = scratch
    # inverse is (0, 6, 6) in a value run's scratch: solve_harmonics then leaves it alone
    n_orders, n_mounts = forces.shape[0], positions.shape[0]
    mount_system(positions, angles_deg, k_local, stiffness, maps, local)
    if gradient is not None:
        k_scale, d_forces, d_stiffness, jac_peaks, jac_force_peaks = gradient
        stiffness_derivatives(
            positions, angles_deg, k_scale, local, d_forces.shape[0], d_local, d_stiffness
        )
        solved = solve_harmonics(
            stiffness, forces, multipliers, mass, omega_base, beta, wide, q, inverse
        )
    else:
        solved = solve_harmonics(
            stiffness, forces, multipliers, mass, omega_base, beta, augmented, q, inverse
        )
    if not solved:
        for i in range(n_mounts):
            peaks[i] = np.nan
            if want_forces:
                force_peaks[i] = np.nan
        for k in range(n_orders):
            for r in range(6):
                q[k, r] = np.nan
        return
    for i in range(n_mounts):
        rx, ry, rz = positions[i, 0], positions[i, 1], positions[i, 2]
        for k in range(n_orders):
            # T_i Q_k = u + θ × r_i (the rows of T_i = [I | −[r_i]×], without its zeros)
            ax, ay, az = q[k, 3], q[k, 4], q[k, 5]
            harmonics[k, 0] = q[k, 0] + (ay * rz - az * ry)
            harmonics[k, 1] = q[k, 1] + (az * rx - ax * rz)
            harmonics[k, 2] = q[k, 2] + (ax * ry - ay * rx)
        squared, tau = peak_squared(
            harmonics, multipliers, cos_table, sin_table, newton_steps, d, g
        )
        peaks[i] = math.sqrt(max(squared, 0.0))
        if gradient is not None:
            peak_gradient(
                i, tau, False, q, positions, local, inverse, multipliers, omega_base, beta,
                d_forces, d_stiffness, d_local, work, jac_peaks[i],
            )  # fmt: skip
        if want_forces:
            # F_i = K_i (d_i + β ḋ_i): harmonic k is K_i (1 + i k ω β) T_i Q_k.
            for k in range(n_orders):
                factor = complex(1.0, multipliers[k] * omega_base * beta)
                d0, d1, d2 = harmonics[k, 0], harmonics[k, 1], harmonics[k, 2]
                for c in range(3):
                    harmonics[k, c] = factor * (
                        local[i, c, 0] * d0 + local[i, c, 1] * d1 + local[i, c, 2] * d2
                    )
            squared, tau = peak_squared(
                harmonics, multipliers, cos_table, sin_table, newton_steps, d, g
            )
            force_peaks[i] = math.sqrt(max(squared, 0.0))
            if gradient is not None:
                peak_gradient(
                    i, tau, True, q, positions, local, inverse, multipliers, omega_base, beta,
                    d_forces, d_stiffness, d_local, work, jac_force_peaks[i],
                )  # fmt: skip


@jitable
def new_scratch(n_mounts: int, n_orders: int, grid: int, want_gradient: bool) -> tuple:
    orders = n_orders if want_gradient else 0
    return (
        np.empty((n_mounts, 3, 6)),
        np.empty((n_mounts, 3, 3)),
        np.empty((6, 7), dtype=np.complex128),
        np.empty((n_orders, 3), dtype=np.complex128),
        np.empty((3, grid)),
        np.empty(grid),
        np.empty((n_orders, 6), dtype=np.complex128),
        np.empty((6, 13), dtype=np.complex128),  # the gradient's: F_k and the identity
        np.empty((orders, 6, 6), dtype=np.complex128),  # Z_k⁻¹
        np.empty((n_mounts, 6, 3, 3)),  # ∂K_i of each mount's angles and stiffness
        (
            np.empty(orders, dtype=np.complex128),
            np.empty((orders, 3), dtype=np.complex128),
            np.empty((6, 6)),
        ),
    )


def design_batch(
    positions: np.ndarray,
    angles_deg: np.ndarray,
    k_local: np.ndarray,
    forces: np.ndarray,
    multipliers: np.ndarray,
    mass: np.ndarray,
    omega_base: np.ndarray,
    beta: np.ndarray,
    cos_table: np.ndarray,
    sin_table: np.ndarray,
    newton_steps: int,
    want_forces: bool,
    want_q: bool,
    stiffness: np.ndarray,
    peaks: np.ndarray,
    force_peaks: np.ndarray,
    q: np.ndarray,
    k_scale: np.ndarray | None,
    d_forces: np.ndarray | None,
    d_stiffness: np.ndarray | None,
    jac_peaks: np.ndarray | None,
    jac_force_peaks: np.ndarray | None,
    n_chunks: int,
) -> None:
    """The whole batch: positions and angles (B, n_m, 3), k_local (B or 1, n_m, 3), F_k (B, K, 6)
    at the integer multipliers m_k (K,) of ω_base;
    mass (E, 6, 6), ω_base and β_d (E,) with E = 1 or B engines. Writes K (B, 6, 6), D_i and
    P_i (B, n_m) and, with ``want_q``, Q_k (B, H, 6) (else q may be (0, H, 6)). Designs are
    split into ``n_chunks`` runs, each with its own scratch arrays (one allocation per run).

    The gradient's five arrays are None for a value run (numba then compiles it without the
    gradient). Else k_scale (B or 1, n_m, 3) is ∂k_local/∂(stiffness variable), d_forces
    (B, n_leads, K, 6) is ∂F_k/∂α_j per degree, and ∂K/∂x (B, dim, 6, 6), dD_i/dx and dP_i/dx
    (B, n_m, dim) are written (dP_i/dx only with ``want_forces``).
    """
    n_designs, n_mounts = positions.shape[0], positions.shape[1]
    n_orders, grid = forces.shape[1], cos_table.shape[1]
    shared = omega_base.shape[0] == 1  # one engine for all designs, or one per design
    shared_k = k_local.shape[0] == 1
    size = (n_designs + n_chunks - 1) // n_chunks
    for chunk in prange(n_chunks):
        scratch = new_scratch(n_mounts, n_orders, grid, d_stiffness is not None)
        first = np.int64(chunk) * size  # prange's index may be unsigned; keep indices signed
        for index in range(first, min(first + size, n_designs)):
            b = np.int64(index)
            e = np.int64(0) if shared else b
            kk = np.int64(0) if shared_k else b
            q_b = q[b] if want_q else scratch[6]
            if d_stiffness is None:  # a value run: compiled without the branch below
                gradient = None
            else:
                gradient = (
                    k_scale[np.int64(0) if k_scale.shape[0] == 1 else b],
                    d_forces[b],
                    d_stiffness[b],
                    jac_peaks[b],
                    jac_force_peaks[b],
                )
            one_design(
                positions[b],
                angles_deg[b],
                k_local[kk],
                forces[b],
                multipliers,
                mass[e],
                omega_base[e],
                beta[e],
                cos_table,
                sin_table,
                newton_steps,
                want_forces,
                stiffness[b],
                peaks[b],
                force_peaks[b],
                q_b,
                scratch,
                gradient,
            )


def harmonic_peaks(
    harmonics: np.ndarray,
    multipliers: np.ndarray,
    cos_table: np.ndarray,
    sin_table: np.ndarray,
    newton_steps: int,
    out: np.ndarray,
) -> None:
    """max_τ ‖Re Σ_k H_k e^{i m_k τ}‖ for each row of harmonics (N, K, 3), into out (N,)."""
    d = np.empty((3, cos_table.shape[1]))
    g = np.empty(cos_table.shape[1])
    for row in range(harmonics.shape[0]):
        squared, _ = peak_squared(
            harmonics[row], multipliers, cos_table, sin_table, newton_steps, d, g
        )
        out[row] = math.sqrt(max(squared, 0.0))


def stiffness_batch(
    positions: np.ndarray, angles_deg: np.ndarray, k_local: np.ndarray, stiffness: np.ndarray
) -> None:
    """K (B, 6, 6) of a batch, without the forced response; k_local is (B or 1, n_m, 3)."""
    n_designs, n_mounts = positions.shape[0], positions.shape[1]
    maps = np.empty((n_mounts, 3, 6))
    local = np.empty((n_mounts, 3, 3))
    shared_k = k_local.shape[0] == 1
    for b in range(n_designs):
        kk = 0 if shared_k else b
        mount_system(positions[b], angles_deg[b], k_local[kk], stiffness[b], maps, local)
