import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from mount_env.mounts import (
    assemble_stiffness,
    kinematic_maps,
    local_stiffness,
    rotation_matrices,
)

angles = arrays(np.float64, (3,), elements=st.floats(-90.0, 90.0))
positions = arrays(np.float64, (3, 3), elements=st.floats(-0.5, 0.5))
mount_angles = arrays(np.float64, (3, 3), elements=st.floats(-30.0, 30.0))
stiffness = arrays(np.float64, (3,), elements=st.floats(1e3, 1e6))


@given(angles)
def test_rotation_is_rz_ry_rx_as_scipy_builds_it(a):
    expected = Rotation.from_euler("ZYX", [a[2], a[1], a[0]], degrees=True).as_matrix()
    assert np.allclose(rotation_matrices(a), expected, atol=1e-14)


@given(positions, mount_angles, stiffness)
def test_stiffness_is_symmetric_positive_semidefinite(r, a, k):
    big_k = assemble_stiffness(r, a, k)
    assert np.allclose(big_k, big_k.T, rtol=1e-13, atol=0.0)
    assert np.linalg.eigvalsh(big_k).min() >= -1e-9 * np.abs(big_k).max()


@given(positions, mount_angles, stiffness, arrays(np.float64, (6,), elements=st.floats(-1, 1)))
def test_strain_energy_equals_the_sum_over_mounts(r, a, k, q):
    # ½ qᵀKq must equal Σ ½ d_iᵀ K_i d_i with d_i = u + θ × r_i, computed without T_i.
    d = q[:3] + np.cross(q[3:], r)
    local = local_stiffness(a, k)
    energy_mounts = 0.5 * np.einsum("mi,mij,mj->", d, local, d)
    energy = 0.5 * q @ assemble_stiffness(r, a, k) @ q
    assert np.isclose(energy, energy_mounts, rtol=1e-10, atol=1e-12 * np.abs(local).max())


@given(positions, arrays(np.float64, (6,), elements=st.floats(-1, 1)))
def test_kinematic_map_is_translation_plus_rotation_cross_position(r, q):
    maps = kinematic_maps(r)
    assert np.allclose(maps @ q, q[:3] + np.cross(q[3:], r), atol=1e-14)


@given(
    st.floats(-60, 60),
    st.floats(-60, 60),
    st.floats(-60, 60),
    st.floats(1e3, 1e5),
    st.floats(1e3, 1e5),
)
def test_equal_stiffness_on_two_axes_is_invariant_to_rotation_about_the_third(
    first, second, spin, k_equal, k_other
):
    # Rx is applied first, so with k_y = k_z spinning about local x changes nothing …
    about_x = np.array([k_other, k_equal, k_equal])
    assert np.allclose(
        local_stiffness([spin, first, second], about_x),
        local_stiffness([0.0, first, second], about_x),
    )
    # … with k_x = k_z (the paper's mounts) spinning about y changes nothing when θx = 0 …
    about_y = np.array([k_equal, k_other, k_equal])
    assert np.allclose(
        local_stiffness([0.0, spin, second], about_y),
        local_stiffness([0.0, 0.0, second], about_y),
    )
    # … and with k_x = k_y spinning about z changes nothing when θx = θy = 0.
    about_z = np.array([k_equal, k_equal, k_other])
    assert np.allclose(local_stiffness([0.0, 0.0, spin], about_z), np.diag(about_z))
    # A mount with three different stiffnesses does change.
    distinct = np.array([k_equal, 2.5 * k_equal + 1.0, 4.0 * k_equal + 3.0])
    if abs(spin) > 1.0:
        assert not np.allclose(
            local_stiffness([spin, 0.0, 0.0], distinct), np.diag(distinct), rtol=1e-6
        )


@given(positions, stiffness)
def test_zero_angles_put_the_summed_local_stiffness_on_the_diagonal(r, k):
    big_k = assemble_stiffness(r, np.zeros((3, 3)), k)
    assert np.isclose(big_k[0, 0], 3 * k[0])
    assert np.isclose(big_k[1, 1], 3 * k[1])
    assert np.isclose(big_k[2, 2], 3 * k[2])


def test_batch_assembly_matches_one_at_a_time():
    rng = np.random.default_rng(3)
    r = rng.uniform(-0.5, 0.5, (8, 3, 3))
    a = rng.uniform(-10, 10, (8, 3, 3))
    k = np.array([35e3, 79e3, 35e3])
    batch = assemble_stiffness(r, a, k)
    for i in range(8):
        assert np.array_equal(batch[i], assemble_stiffness(r[i], a[i], k))
