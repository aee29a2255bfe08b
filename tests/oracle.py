"""An independent, slow statement of the model (docs/model.md §3–§5, §9–§11), used only by tests.

Nothing here imports the package's physics: forces are written per cylinder straight from the
formulas, sampled densely over 720°, transformed by a plain FFT, solved order by order with
scipy, and the peaks are found on a dense time grid refined by a bounded scalar search. It reads
an ``EngineSpec`` only through its documented field names, and a design only through its parts
(positions, angles, lead angles, optional per-mount stiffness), so it shares no layout either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.optimize import minimize_scalar

N_TIME = 2048
"""Force samples over 720°: far above twice the highest half order (26)."""


def _field(engine, name, default):
    return getattr(engine, name, default) if hasattr(engine, name) else default


def crank_z(engine) -> np.ndarray:
    explicit = _field(engine, "cylinder_z_m", None)
    if explicit is not None and not callable(explicit) and np.ndim(explicit) == 1:
        # A field of explicit positions (or the older derived property returning an array).
        return np.asarray(explicit, dtype=float)
    j = np.arange(1, engine.n_cylinders + 1)
    return (j - (engine.n_cylinders + 1) / 2.0) * engine.cylinder_pitch_m


def cylinder_pressure(engine, j: int, theta_rad: np.ndarray) -> np.ndarray:
    """p_j at crank angle θ = ωt: the cycle's truncated interpolant, or the constant pressure."""
    cycle = _field(engine, "pressure_cycle", None)
    if cycle is None:
        return np.full_like(theta_rad, engine.gas_pressure_pa)
    samples = np.asarray(cycle.samples_pa, dtype=float)
    n = samples.size
    firing = np.radians(engine.firing_angles_deg[j])
    local = theta_rad - firing
    c = np.fft.rfft(samples)[:25] / n
    h = np.arange(1, 25)
    return c[0].real + 2.0 * np.real(np.exp(1j * np.outer(local, h) / 2.0) @ c[1:])


def generalized_force(engine, leads_deg: np.ndarray, theta_rad: np.ndarray) -> np.ndarray:
    """f at crank angles θ = ωt, shape (len(θ), 6): forces and moments about the mass centre."""
    w2 = engine.speed_rad_s**2
    r = engine.crank_radius_m
    rod = engine.rod_length_m
    lam = r / rod
    a2 = lam + lam**3 / 4 + 15 * lam**5 / 128
    a4 = lam**3 / 4 + 3 * lam**5 / 16
    a6 = 9 * lam**5 / 128
    n = engine.n_cylinders
    banks = _field(engine, "bank_angles_deg", None)  # None: inline
    banks = np.radians(np.zeros(n) if banks is None else np.asarray(banks, dtype=float))
    xc, yc = np.asarray(_field(engine, "crank_axis_m", (0.0, 0.0)), dtype=float)
    couple = bool(_field(engine, "side_force_couple", False))
    balancer = float(_field(engine, "secondary_balancer", 0.0))
    z = crank_z(engine)
    total = np.zeros((theta_rad.size, 6))
    lanchester = np.zeros(theta_rad.size)

    def add(point: np.ndarray, force: np.ndarray) -> None:
        total[:, :3] += force
        total[:, 3:] += np.cross(point, force)

    for j in range(n):
        gamma = banks[j]
        e = np.array([np.cos(gamma), np.sin(gamma), 0.0])
        normal = np.array([-np.sin(gamma), np.cos(gamma), 0.0])
        a = theta_rad + np.radians(engine.crank_phases_deg[j])
        psi = a - gamma
        crank = np.array([xc, yc, z[j]])
        recip = (
            engine.reciprocating_mass_kg
            * r
            * w2
            * (np.cos(psi) + a2 * np.cos(2 * psi) - a4 * np.cos(4 * psi) + a6 * np.cos(6 * psi))
        )
        add(crank, np.outer(recip, e))
        rot = engine.rotating_mass_kg * r * w2
        add(crank, rot * np.column_stack([np.cos(a), np.sin(a), 0 * a]))
        lead = a + np.pi + np.radians(leads_deg[j])
        ub = engine.balance_mass_radius_kg_m * w2
        add(crank, ub * np.column_stack([np.cos(lead), np.sin(lead), 0 * a]))
        pressure = cylinder_pressure(engine, j, theta_rad)
        slap = (
            lam
            * np.sin(psi)
            * (
                np.pi / 4 * engine.bore_m**2 * pressure
                - engine.piston_mass_kg * r * w2 * (np.cos(psi) + lam * np.cos(2 * psi))
            )
        )
        if couple:  # the block takes the reaction: −f_s n at the pin, +f_s n at the crank
            add(crank + rod * e, -np.outer(slap, normal))
            add(crank, np.outer(slap, normal))
        else:  # the paper's eq 3 as written: +f_s n at the pin alone
            add(crank + rod * e, np.outer(slap, normal))
        lanchester += engine.reciprocating_mass_kg * r * w2 * a2 * np.cos(2 * psi)
    if balancer:
        centre = np.array([xc, yc, z.mean()])
        add(centre, -balancer * np.outer(lanchester, [1.0, 0.0, 0.0]))
    return total


def rotation(angles_deg: np.ndarray) -> np.ndarray:
    ax, ay, az = np.radians(angles_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


def point_map(position: np.ndarray) -> np.ndarray:
    """T_i = [I | -[r]x]: the displacement of a body point for the six motions."""
    x, y, z = position
    skew = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.hstack([np.eye(3), -skew])


@dataclass
class OracleResult:
    mount_peaks_m: np.ndarray
    mount_force_peaks_n: np.ndarray
    static_deflection_m: np.ndarray | None
    frequencies_hz: np.ndarray
    energy: np.ndarray
    q_static: np.ndarray | None

    @property
    def peak_displacement_m(self) -> float:
        return float(self.mount_peaks_m.max())

    @property
    def peak_force_n(self) -> float:
        return float(self.mount_force_peaks_n.max())


def mass_matrix(engine) -> np.ndarray:
    m = np.zeros((6, 6))
    m[:3, :3] = engine.mass_kg * np.eye(3)
    m[3:, 3:] = np.asarray(engine.inertia_kg_m2, dtype=float)
    return m


def _dense_peak(series, period: float, samples: int = 8192) -> float:
    """max over one period of a smooth periodic function, grid then bounded refinement."""
    t = np.linspace(0.0, period, samples, endpoint=False)
    values = series(t)
    k = int(np.argmax(values))
    step = period / samples
    found = minimize_scalar(
        lambda s: -float(series(np.array([s]))[0]),
        bounds=(t[k] - step, t[k] + step),
        method="bounded",
        options={"xatol": 1e-14 * period},
    )
    return max(float(values[k]), -float(found.fun))


def solve(
    engine,
    positions_m: np.ndarray,
    angles_deg: np.ndarray,
    leads_deg: np.ndarray,
    stiffness_n_m: np.ndarray | None = None,
) -> OracleResult:
    """Every quantity of the model for one design, the slow way."""
    positions_m = np.asarray(positions_m, dtype=float)
    n_mounts = positions_m.shape[0]
    if stiffness_n_m is None:
        stiffness_n_m = np.tile(np.asarray(engine.mount_stiffness_n_m, dtype=float), (n_mounts, 1))
    beta = engine.mount_damping_s
    maps, k_local = [], []
    K = np.zeros((6, 6))
    for i in range(n_mounts):
        rot = rotation(np.asarray(angles_deg[i], dtype=float))
        ki = rot @ np.diag(stiffness_n_m[i]) @ rot.T
        ti = point_map(positions_m[i])
        K += ti.T @ ki @ ti
        maps.append(ti)
        k_local.append(ki)
    C = beta * K
    M = mass_matrix(engine)
    omega = engine.speed_rad_s

    theta = 4 * np.pi * np.arange(N_TIME) / N_TIME
    force = generalized_force(engine, np.asarray(leads_deg, dtype=float), theta)
    spectrum = np.fft.rfft(force, axis=0) / N_TIME
    mean = spectrum[0].real
    harmonics = 2.0 * spectrum[1:40]  # half orders 1..39, f = Re Σ F_h e^{i h ω t / 2}
    half = np.arange(1, 40)
    q_h = np.array(
        [
            scipy.linalg.solve(K - (h * omega / 2) ** 2 * M + 1j * (h * omega / 2) * C, f_h)
            for h, f_h in zip(half, harmonics, strict=True)
        ]
    )
    period = 4 * np.pi / omega

    def motion(t: np.ndarray, derivative: int) -> np.ndarray:
        phase = np.exp(1j * np.outer(t, half * omega / 2))
        factor = (1j * half * omega / 2) ** derivative
        return np.real(phase @ (q_h * factor[:, None]))  # (T, 6)

    d_peaks, f_peaks = [], []
    for i in range(n_mounts):
        ti, ki = maps[i], k_local[i]

        def disp(t, ti=ti):
            return np.linalg.norm(motion(t, 0) @ ti.T, axis=1)

        def transmitted(t, ti=ti, ki=ki):
            d = motion(t, 0) @ ti.T
            v = motion(t, 1) @ ti.T
            return np.linalg.norm(d @ ki.T + beta * v @ ki.T, axis=1)

        d_peaks.append(_dense_peak(disp, period))
        f_peaks.append(_dense_peak(transmitted, period))

    gravity = np.asarray(_field(engine, "gravity_m_s2", (-9.81, 0.0, 0.0)), dtype=float)
    load = np.concatenate([engine.mass_kg * gravity, np.zeros(3)]) + mean
    if np.linalg.matrix_rank(K) < 6:
        q_static, sag = None, None
    else:
        q_static = scipy.linalg.solve(K, load, assume_a="sym")
        sag = np.array([np.linalg.norm(t @ q_static) for t in maps])
    eigenvalues, vectors = scipy.linalg.eigh(K, M)
    frequencies = np.sqrt(np.clip(eigenvalues, 0.0, None)) / (2 * np.pi)
    energy = vectors * (M @ vectors) / np.einsum("jr,jk,kr->r", vectors, M, vectors)
    return OracleResult(
        mount_peaks_m=np.array(d_peaks),
        mount_force_peaks_n=np.array(f_peaks),
        static_deflection_m=sag,
        frequencies_hz=frequencies,
        energy=energy,
        q_static=q_static,
    )


def torque_roll_axis(engine) -> np.ndarray:
    axis = np.linalg.solve(np.asarray(engine.inertia_kg_m2, dtype=float), [0.0, 0.0, 1.0])
    return axis / np.linalg.norm(axis)
