"""Response of the block: harmonic steady state, peak search, natural frequencies, RK45 reference.

The harmonic solver is the fast path used everywhere (MODEL.md §5). RK45 integrates the same
equation of motion, built from the same force function and mount matrices, and exists to check it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .design import check_designs, split_design
from .engine import PAPER_ENGINE, EngineSpec
from .excitation import MAX_ORDER, force_harmonics, force_mean, generalized_force
from .mounts import assemble_stiffness, kinematic_maps

__all__ = [
    "Evaluation",
    "RK45Result",
    "SteadyStateResponse",
    "evaluate",
    "mount_peaks",
    "natural_frequencies",
    "peak_displacement",
    "simulate_rk45",
    "steady_state",
]

ORDERS = np.arange(1, MAX_ORDER + 1)
_GRID = 64
"""Samples per revolution of the coarse peak grid; ‖d‖² has order ≤ 2·MAX_ORDER = 12."""
_CANDIDATES = 12
"""Grid maxima refined by Newton's method: ‖d‖² of order 12 has at most 12 local maxima."""
_NEWTON_STEPS = 8


def _design_size(engine: EngineSpec, n_mounts: int = 3) -> int:
    return 6 * n_mounts + engine.n_cylinders


def _as_batch(designs: np.ndarray, engine: EngineSpec) -> tuple[np.ndarray, bool]:
    if not isinstance(engine, EngineSpec):
        raise ValueError(f"engine must be an EngineSpec, got {type(engine).__name__}")
    array = np.asarray(designs, dtype=float)
    size = array.shape[-1] if array.ndim in (1, 2) else _design_size(engine)
    if (size - engine.n_cylinders) < 6 or (size - engine.n_cylinders) % 6:
        size = _design_size(engine)
    array = check_designs(array, size)
    return np.atleast_2d(array), array.ndim == 1


def _system(designs: np.ndarray, engine: EngineSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stiffness K (B, 6, 6), kinematic maps T (B, n_m, 3, 6) and lead angles (B, n_cyl)."""
    positions, angles, lead = split_design(designs, engine.n_cylinders)
    stiffness = assemble_stiffness(positions, angles, engine.mount_stiffness_n_m)
    return stiffness, kinematic_maps(positions), lead


def _harmonic_solution(stiffness: np.ndarray, lead: np.ndarray, engine: EngineSpec) -> np.ndarray:
    """Q_k = (K − k²ω²M + ikωC)⁻¹ F_k for every design and order: shape (B, K, 6)."""
    w = engine.speed_rad_s
    k = ORDERS[:, None, None]
    impedance = (1.0 + 1j * k * w * engine.mount_damping_s) * stiffness[:, None] - (
        (k * w) ** 2 * engine.mass_matrix
    )
    forces = force_harmonics(lead, engine)
    return np.linalg.solve(impedance, forces[..., None])[..., 0]


def _mount_harmonics(q_harmonics: np.ndarray, maps: np.ndarray) -> np.ndarray:
    """Harmonics of each mount displacement T_i Q_k: shape (B, n_m, K, 3)."""
    return np.einsum("bmcj,bkj->bmkc", maps, q_harmonics)


def _orbit_peaks(harmonics: np.ndarray) -> np.ndarray:
    """max over a period of ‖Re Σ_k H_k e^{ikτ}‖ for harmonics (..., K, 3) of orders 1..K.

    A 64-point grid brackets every local maximum of ‖d‖²; Newton's method on τ then polishes
    each grid maximum. Every value taken is ‖d‖ at a real instant, so the result never exceeds the
    true peak, and it is at least the grid's maximum.
    """
    k = np.arange(1, harmonics.shape[-2] + 1)
    step = 2.0 * np.pi / _GRID
    tau = step * np.arange(_GRID)
    basis = np.exp(1j * np.outer(k, tau))  # (K, N)
    samples = np.einsum("...kc,kn->...nc", harmonics, basis).real
    g = np.einsum("...nc,...nc->...n", samples, samples)
    local_max = (g >= np.roll(g, 1, axis=-1)) & (g >= np.roll(g, -1, axis=-1))
    ranked = np.where(local_max, g, -1.0)
    n_cand = min(_CANDIDATES, _GRID)
    index = np.argpartition(-ranked, n_cand - 1, axis=-1)[..., :n_cand]
    t = step * index.astype(float)  # (..., C)
    ik = 1j * k
    for _ in range(_NEWTON_STEPS):
        phase = np.exp(1j * t[..., None] * k)  # (..., C, K)
        d0 = np.einsum("...kc,...jk->...jc", harmonics, phase).real
        d1 = np.einsum("...kc,...jk->...jc", harmonics * ik[:, None], phase).real
        d2 = np.einsum("...kc,...jk->...jc", harmonics * (-(k**2))[:, None], phase).real
        g1 = 2.0 * np.einsum("...c,...c->...", d0, d1)
        g2 = 2.0 * (np.einsum("...c,...c->...", d1, d1) + np.einsum("...c,...c->...", d0, d2))
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = np.where(g2 < 0.0, -g1 / np.where(g2 < 0.0, g2, -1.0), np.sign(g1) * step)
        t = t + np.clip(newton, -step, step)
    phase = np.exp(1j * t[..., None] * k)
    d0 = np.einsum("...kc,...jk->...jc", harmonics, phase).real
    refined = np.einsum("...jc,...jc->...j", d0, d0).max(axis=-1)
    return np.sqrt(np.maximum(refined, g.max(axis=-1)))


@dataclass(frozen=True)
class Evaluation:
    """Figures of merit for a batch of designs (lengths in metres)."""

    mount_peaks_m: np.ndarray
    """D_i, shape (B, n_mounts)."""
    peak_m: np.ndarray
    """D = max_i D_i, shape (B,)."""
    natural_frequencies_hz: np.ndarray | None
    """Six undamped natural frequencies per design, ascending, shape (B, 6), if asked for."""


def _natural_frequencies(stiffness: np.ndarray, engine: EngineSpec) -> np.ndarray:
    chol_inv = np.linalg.inv(np.linalg.cholesky(engine.mass_matrix))
    reduced = chol_inv @ stiffness @ chol_inv.T
    reduced = 0.5 * (reduced + np.swapaxes(reduced, -1, -2))
    eigenvalues = np.linalg.eigvalsh(reduced)
    return np.sqrt(np.clip(eigenvalues, 0.0, None)) / (2.0 * np.pi)


def evaluate(
    designs: np.ndarray, engine: EngineSpec = PAPER_ENGINE, *, with_frequencies: bool = True
) -> Evaluation:
    """Evaluate a batch (B, d) of physical designs in one vectorised pass."""
    batch, _ = _as_batch(designs, engine)
    stiffness, maps, lead = _system(batch, engine)
    q_harmonics = _harmonic_solution(stiffness, lead, engine)
    peaks = _orbit_peaks(_mount_harmonics(q_harmonics, maps))
    frequencies = _natural_frequencies(stiffness, engine) if with_frequencies else None
    return Evaluation(peaks, peaks.max(axis=-1), frequencies)


def mount_peaks(designs: np.ndarray, engine: EngineSpec = PAPER_ENGINE) -> np.ndarray:
    """Peak displacement D_i of each mount over one revolution, in metres: shape (..., n_mounts)."""
    batch, single = _as_batch(designs, engine)
    peaks = evaluate(batch, engine, with_frequencies=False).mount_peaks_m
    return peaks[0] if single else peaks


def peak_displacement(designs: np.ndarray, engine: EngineSpec = PAPER_ENGINE) -> float | np.ndarray:
    """D = max_i D_i in metres: a float for one design (d,), an array (B,) for a batch (B, d)."""
    batch, single = _as_batch(designs, engine)
    peak = evaluate(batch, engine, with_frequencies=False).peak_m
    return float(peak[0]) if single else peak


def natural_frequencies(designs: np.ndarray, engine: EngineSpec = PAPER_ENGINE) -> np.ndarray:
    """The six undamped natural frequencies in Hz, ascending: shape (..., 6)."""
    batch, single = _as_batch(designs, engine)
    stiffness, _, _ = _system(batch, engine)
    frequencies = _natural_frequencies(stiffness, engine)
    return frequencies[0] if single else frequencies


@dataclass(frozen=True)
class SteadyStateResponse:
    """The periodic steady state of one design: q(t) = Re Σ_k Q_k e^{ikωt} and d_i(t) = T_i q(t)."""

    design: np.ndarray
    engine: EngineSpec
    orders: np.ndarray
    """Engine orders k of the harmonics, shape (K,)."""
    harmonics: np.ndarray
    """Complex Q_k, shape (K, 6): translations in m, rotations in rad."""
    mount_harmonics: np.ndarray
    """Complex T_i Q_k, shape (n_mounts, K, 3), in m."""
    stiffness: np.ndarray
    """K, shape (6, 6), in N/m, N and N·m/rad."""

    @property
    def omega_rad_s(self) -> float:
        return self.engine.speed_rad_s

    @property
    def period_s(self) -> float:
        return 2.0 * np.pi / self.engine.speed_rad_s

    @property
    def damping(self) -> np.ndarray:
        """C = β_d K."""
        return self.engine.mount_damping_s * self.stiffness

    def _series(self, coefficients: np.ndarray, t_s: np.ndarray, derivative: int) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        factor = (1j * self.orders * self.omega_rad_s) ** derivative
        phase = np.exp(1j * np.multiply.outer(t, self.orders * self.omega_rad_s)) * factor
        return np.tensordot(phase, coefficients, axes=([-1], [-2])).real

    def q(self, t_s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """q(t) or its ``derivative``-th time derivative: shape (*t.shape, 6)."""
        return self._series(self.harmonics, t_s, derivative)

    def state(self, t_s: float = 0.0) -> np.ndarray:
        """First-order state (q, q̇) at t, shape (12,): the RK45 initial state on the orbit."""
        return np.concatenate([self.q(t_s), self.q(t_s, derivative=1)])

    def mount_displacements(self, t_s: np.ndarray) -> np.ndarray:
        """d_i(t) for every mount: shape (*t.shape, n_mounts, 3), in m."""
        t = np.asarray(t_s, dtype=float)
        coefficients = np.moveaxis(self.mount_harmonics, 0, -2)  # (K, n_m, 3)
        factor = np.exp(1j * np.multiply.outer(t, self.orders * self.omega_rad_s))
        return np.tensordot(factor, coefficients, axes=([-1], [0])).real

    def force(self, t_s: np.ndarray) -> np.ndarray:
        """The dynamic generalised force f(t) minus its mean, shape (*t.shape, 6)."""
        lead = split_design(self.design, self.engine.n_cylinders)[2]
        return generalized_force(t_s, lead, self.engine) - force_mean(self.engine)

    @property
    def mount_peaks_m(self) -> np.ndarray:
        return _orbit_peaks(self.mount_harmonics)

    @property
    def peak_m(self) -> float:
        return float(self.mount_peaks_m.max())


def steady_state(design: np.ndarray, engine: EngineSpec = PAPER_ENGINE) -> SteadyStateResponse:
    """The harmonic steady-state response of one physical design."""
    batch, single = _as_batch(design, engine)
    if not single:
        raise ValueError(f"design must have shape ({batch.shape[-1]},), got {batch.shape}")
    stiffness, maps, lead = _system(batch, engine)
    q_harmonics = _harmonic_solution(stiffness, lead, engine)
    return SteadyStateResponse(
        design=batch[0].copy(),
        engine=engine,
        orders=ORDERS.copy(),
        harmonics=q_harmonics[0],
        mount_harmonics=_mount_harmonics(q_harmonics, maps)[0],
        stiffness=stiffness[0],
    )


@dataclass(frozen=True)
class RK45Result:
    """Time histories from scipy's RK45 on the first-order form of M q̈ + C q̇ + K q = f(t)."""

    t_s: np.ndarray
    """Sample times, shape (N,)."""
    q: np.ndarray
    """Generalised displacement, shape (N, 6)."""
    q_dot: np.ndarray
    """Generalised velocity, shape (N, 6)."""
    mount_displacements: np.ndarray
    """d_i(t) = T_i q(t), shape (N, n_mounts, 3), in m."""
    n_evaluations: int
    """Right-hand-side evaluations used by the integrator."""

    def mount_peaks(self, since_s: float = 0.0) -> np.ndarray:
        """Largest sampled ‖d_i‖ at times ≥ since_s, per mount, in m."""
        keep = self.t_s >= since_s
        if not np.any(keep):
            raise ValueError(
                f"since_s must not exceed the last sample time {self.t_s[-1]!r}, got {since_s!r}"
            )
        return np.linalg.norm(self.mount_displacements[keep], axis=-1).max(axis=0)

    def peak(self, since_s: float = 0.0) -> float:
        """Largest sampled ‖d_i‖ over all mounts at times ≥ since_s, in m."""
        return float(self.mount_peaks(since_s).max())


def simulate_rk45(
    design: np.ndarray,
    engine: EngineSpec = PAPER_ENGINE,
    duration_s: float = 1.0,
    initial_state: np.ndarray | None = None,
    *,
    t_eval: np.ndarray | None = None,
    samples_per_period: int = 256,
    rtol: float = 1e-9,
    atol: float = 1e-13,
    max_step: float = np.inf,
) -> RK45Result:
    """Integrate the equation of motion with ``solve_ivp(method="RK45")``.

    It starts from rest unless ``initial_state`` = (q, q̇), shape (12,), is given (for instance
    ``steady_state(design).state(0.0)``). The force is f(t) minus its mean over a revolution, the
    same dynamic excitation the harmonic solver uses. Histories are sampled at ``t_eval`` or, by
    default, ``samples_per_period`` times per revolution from the integrator's dense output.
    """
    batch, single = _as_batch(design, engine)
    if not single:
        raise ValueError(f"design must have shape ({batch.shape[-1]},), got {batch.shape}")
    if not (np.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be a finite number > 0, got {duration_s!r}")
    if int(samples_per_period) < 2:
        raise ValueError(f"samples_per_period must be an integer >= 2, got {samples_per_period!r}")
    if initial_state is None:
        y0 = np.zeros(12)
    else:
        y0 = np.asarray(initial_state, dtype=float)
        if y0.shape != (12,) or not np.all(np.isfinite(y0)):
            raise ValueError(
                f"initial_state must be a finite array (q, q_dot) of shape (12,), got {y0!r}"
            )
    stiffness, maps, lead = _system(batch, engine)
    stiffness, maps, lead = stiffness[0], maps[0], lead[0]
    damping = engine.mount_damping_s * stiffness
    mass_inv = np.linalg.inv(engine.mass_matrix)
    mean = force_mean(engine)

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        q, v = y[:6], y[6:]
        f = generalized_force(t, lead, engine) - mean
        return np.concatenate([v, mass_inv @ (f - damping @ v - stiffness @ q)])

    if t_eval is None:
        period = 2.0 * np.pi / engine.speed_rad_s
        n = max(2, int(np.ceil(duration_s / period * int(samples_per_period))) + 1)
        t_eval = np.linspace(0.0, duration_s, n)
    solution = solve_ivp(
        rhs,
        (0.0, float(duration_s)),
        y0,
        method="RK45",
        t_eval=np.asarray(t_eval, dtype=float),
        rtol=rtol,
        atol=atol,
        max_step=max_step,
    )
    if not solution.success:
        raise RuntimeError(f"RK45 failed: {solution.message}")
    q = solution.y[:6].T
    return RK45Result(
        t_s=solution.t,
        q=q,
        q_dot=solution.y[6:].T,
        mount_displacements=np.einsum("mcj,nj->nmc", maps, q),
        n_evaluations=int(solution.nfev),
    )
