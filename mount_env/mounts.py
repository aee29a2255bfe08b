"""Mount geometry: rotations, the kinematic maps T_i and the assembled K and C (MODEL.md §4).

Every function takes a batch of mount layouts: positions (..., n_mounts, 3) in metres and
orientation angles (..., n_mounts, 3) in degrees.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "assemble_stiffness",
    "kinematic_maps",
    "local_stiffness",
    "rotation_matrices",
    "skew",
]


def rotation_matrices(angles_deg: np.ndarray) -> np.ndarray:
    """R = Rz(θz) Ry(θy) Rx(θx) for angles (..., 3); the columns are the mount's local axes."""
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    cx, cy, cz = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sx, sy, sz = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    rot = np.empty((*a.shape[:-1], 3, 3))
    rot[..., 0, 0] = cz * cy
    rot[..., 0, 1] = cz * sy * sx - sz * cx
    rot[..., 0, 2] = cz * sy * cx + sz * sx
    rot[..., 1, 0] = sz * cy
    rot[..., 1, 1] = sz * sy * sx + cz * cx
    rot[..., 1, 2] = sz * sy * cx - cz * sx
    rot[..., 2, 0] = -sy
    rot[..., 2, 1] = cy * sx
    rot[..., 2, 2] = cy * cx
    return rot


def skew(v: np.ndarray) -> np.ndarray:
    """[v]× such that [v]× w = v × w, for v of shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def kinematic_maps(positions_m: np.ndarray) -> np.ndarray:
    """T_i = [I3 | −[r_i]×], shape (..., n_mounts, 3, 6), so that d_i = u + θ × r_i = T_i q."""
    r = np.asarray(positions_m, dtype=float)
    t = np.zeros((*r.shape[:-1], 3, 6))
    t[..., :, :3] = np.eye(3)
    t[..., :, 3:] = -skew(r)
    return t


def local_stiffness(angles_deg: np.ndarray, stiffness_n_m: np.ndarray) -> np.ndarray:
    """K_i = R_i diag(k) R_iᵀ in the body frame, shape (..., n_mounts, 3, 3)."""
    rot = rotation_matrices(angles_deg)
    k = np.asarray(stiffness_n_m, dtype=float)
    local = np.einsum("...ia,a,...ja->...ij", rot, k, rot)
    return 0.5 * (local + np.swapaxes(local, -1, -2))


def assemble_stiffness(
    positions_m: np.ndarray, angles_deg: np.ndarray, stiffness_n_m: np.ndarray
) -> np.ndarray:
    """K = Σ_i T_iᵀ K_i T_i, shape (..., 6, 6). Damping is β_d times this (C_i = β_d K_i)."""
    t = kinematic_maps(positions_m)
    k_local = local_stiffness(angles_deg, stiffness_n_m)
    total = np.einsum("...mai,...mab,...mbj->...ij", t, k_local, t)
    # Rounding leaves the einsum a few ulps from symmetric; symmetric solvers need it exact.
    return 0.5 * (total + np.swapaxes(total, -1, -2))
