"""Statics, modal kinetic energy and the torque roll axis (docs/model.md §11) vs closed forms."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mount_env import (
    ENGINES,
    PAPER_DESIGNS,
    PAPER_ENGINE,
    PAPER_SPACE,
    DesignSpace,
    evaluate,
    modal_energy,
    natural_frequencies,
    peak_displacement,
    rigid_body_modes,
    static_deflection,
    torque_roll_axis,
)
from mount_env.design import DesignParts
from mount_env.response import _energy

# Mounts whose (y, z) centroid is the mass centre's, which lies inside their triangle: under a
# vertical load the vertical springs make no moment about it.
CENTRED = np.array([[0.30, 0.15, 0.20], [0.25, 0.10, -0.20], [0.35, -0.25, 0.00]])
GRAVITY_ONLY = dataclasses.replace(PAPER_ENGINE, gas_pressure_pa=0.0)


def _design(space: DesignSpace, positions, angles=None, leads=None, stiffness=None) -> np.ndarray:
    n = len(positions)
    parts = DesignParts(
        np.asarray(positions, float),
        np.zeros((n, 3)) if angles is None else np.asarray(angles, float),
        np.zeros(space.n_cylinders) if leads is None else np.asarray(leads, float),
        None if stiffness is None else np.asarray(stiffness, float),
    )
    return space.join(parts)


def test_gravity_on_equal_upright_mounts_around_the_mass_centre_is_a_pure_translation():
    design = _design(PAPER_SPACE, CENTRED)
    result = static_deflection(design, GRAVITY_ONLY)
    k_vertical = GRAVITY_ONLY.mount_stiffness_n_m[0]
    sag = GRAVITY_ONLY.mass_kg * 9.81 / (3 * k_vertical)
    assert result.equilibrium is True
    np.testing.assert_allclose(result.deflection_m, sag, rtol=1e-12)
    np.testing.assert_allclose(result.displacement, [-sag, 0, 0, 0, 0, 0], rtol=0, atol=1e-12 * sag)


def test_per_mount_stiffness_statics_only_feel_the_vertical_stiffness_under_vertical_load():
    space = DesignSpace.paper(n_mounts=4).with_stiffness(1e4, 1e7)
    positions = [[0.3, 0.2, 0.2], [0.3, -0.2, 0.2], [0.2, 0.2, -0.2], [0.2, -0.2, -0.2]]
    stiffness = [[2e5, 1e5, 3e5], [2e5, 4e5, 6e4], [2e5, 7e4, 9e5], [2e5, 2e6, 1e5]]
    design = _design(space, positions, stiffness=stiffness)
    result = static_deflection(design, GRAVITY_ONLY, space=space)
    sag = GRAVITY_ONLY.mass_kg * 9.81 / (4 * 2e5)
    np.testing.assert_allclose(result.deflection_m, sag, rtol=1e-12)
    evaluated = evaluate(design, GRAVITY_ONLY, space=space)
    np.testing.assert_allclose(evaluated.static_deflection_m[0], sag, rtol=1e-12)


def test_gravity_along_another_axis_follows_the_field():
    sideways = dataclasses.replace(GRAVITY_ONLY, gravity_m_s2=(0.0, -9.81, 0.0))
    design = _design(PAPER_SPACE, CENTRED)
    q = static_deflection(design, sideways).displacement
    load = np.array([0.0, -9.81 * sideways.mass_kg, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(_stiffness(design, sideways, PAPER_SPACE) @ q, load, atol=1e-9)
    assert q[1] < 0.0 and abs(q[0]) < 1e-12  # it sags along −Y now, not along X


def test_a_singular_stiffness_has_no_equilibrium_reported_as_such_not_as_inf():
    coincident = _design(PAPER_SPACE, [[0.3, 0.1, 0.1]] * 3)
    result = static_deflection(coincident)
    assert result.equilibrium is False
    assert np.isnan(result.deflection_m).all() and np.isnan(result.displacement).all()
    assert not np.isinf(result.deflection_m).any()
    batch = evaluate(np.stack([coincident, PAPER_SPACE.sample(0)]))
    assert batch.static_equilibrium.tolist() == [False, True]
    assert np.isnan(batch.static_deflection_m[0]).all()
    assert np.isfinite(batch.static_deflection_m[1]).all()
    assert np.isfinite(batch.peak_m).all()  # the forced response is still defined (mass)
    assert np.isfinite(peak_displacement(coincident))


def test_the_mean_force_loads_the_statics():
    engine = ENGINES["i4-car"]
    space = DesignSpace.paper(engine.n_cylinders)
    design = space.sample(2)
    weightless = dataclasses.replace(engine, gravity_m_s2=(0.0, 0.0, 0.0))
    q = static_deflection(design, weightless, space=space).displacement
    from mount_env.excitation import force_mean

    solved = np.linalg.solve(_stiffness(design, weightless, space), force_mean(weightless))
    np.testing.assert_allclose(q, solved, rtol=1e-10, atol=1e-14)
    assert abs(force_mean(weightless)[5]) > 1.0  # the mean gas torque


def _stiffness(design, engine, space):
    from mount_env import steady_state

    return steady_state(design, engine, space=space).stiffness


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), name=st.sampled_from(["paper", "i3-car", "v8-crossplane"]))
def test_every_column_of_the_modal_energy_sums_to_one(seed, name):
    engine = ENGINES[name]
    space = DesignSpace.paper(engine.n_cylinders, 4).with_stiffness(1e4, 1e6)
    designs = space.sample(np.random.default_rng(seed), 3)
    result = modal_energy(designs, engine, space=space)
    np.testing.assert_allclose(result.energy.sum(axis=-2), 1.0, rtol=0, atol=1e-12)
    if np.count_nonzero(engine.mass_matrix - np.diag(np.diag(engine.mass_matrix))) == 0:
        assert np.all(result.energy >= -1e-12)  # shares; with products of inertia E_jr < 0 can be
    assert np.all(result.decoupling <= 1.0 + 1e-12) and result.dominant.shape == (3, 6)


def test_the_modal_energy_does_not_depend_on_how_the_mode_shapes_are_scaled():
    designs = PAPER_SPACE.sample(4, 5)
    modes = modal_energy(designs)
    scale = np.random.default_rng(0).uniform(-5.0, 5.0, size=(5, 1, 6))
    np.testing.assert_allclose(
        _energy(modes.shapes * scale, PAPER_ENGINE.mass_matrix), modes.energy, rtol=1e-12
    )


def test_a_mount_system_symmetric_about_a_plane_decouples_the_coordinates_it_separates():
    """Mirrored in z = 0 (mounts at ±z with angles (−θx, −θy, θz)), with a diagonal inertia:
    every mode lives either in (x, y, θz) or in (z, θx, θy)."""
    space = DesignSpace.paper(n_mounts=4).with_stiffness(1e4, 1e6)
    a, b = np.array([0.3, 0.12, 0.18]), np.array([0.22, -0.1, 0.25])
    angles_a, angles_b = np.array([4.0, -3.0, 7.0]), np.array([-2.0, 5.0, 1.5])
    mirror = np.array([1.0, 1.0, -1.0])
    flip = np.array([-1.0, -1.0, 1.0])
    design = _design(
        space,
        [a, a * mirror, b, b * mirror],
        angles=[angles_a, angles_a * flip, angles_b, angles_b * flip],
        stiffness=[[2e5, 1e5, 3e5]] * 2 + [[5e4, 4e5, 1e5]] * 2,
    )
    energy = modal_energy(design, space=space).energy
    in_plane = energy[[0, 1, 5]].sum(axis=0)
    np.testing.assert_allclose(np.minimum(in_plane, 1.0 - in_plane), 0.0, atol=1e-10)
    assert 0 < np.round(in_plane).sum() < 6  # both families of modes are there
    # Breaking the symmetry couples them.
    skewed = design.copy()
    skewed[2] += 0.05
    coupled = modal_energy(skewed, space=space).energy[[0, 1, 5]].sum(axis=0)
    assert np.minimum(coupled, 1.0 - coupled).max() > 1e-4


def test_the_torque_roll_axis_is_the_inertia_s_response_to_a_torque_about_the_crank():
    tilted = dataclasses.replace(
        PAPER_ENGINE, inertia_kg_m2=((11.0, 0.0, 1.5), (0.0, 15.0, -0.8), (1.5, -0.8, 9.0))
    )
    axis = torque_roll_axis(tilted).axis
    expected = np.linalg.solve(np.asarray(tilted.inertia_kg_m2), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(axis, expected / np.linalg.norm(expected), rtol=1e-12)
    assert torque_roll_axis(PAPER_ENGINE).angle_deg is None
    np.testing.assert_allclose(torque_roll_axis(PAPER_ENGINE).axis, [0, 0, 1], atol=1e-15)


def test_a_roll_mode_about_the_crank_axis_is_at_zero_degrees_from_the_tra():
    """Isotropic mounts at (±x0, ±y0, ±z0) with Σ r = 0 and Σ x y = Σ x z = Σ y z = 0 give a
    diagonal K; with a diagonal inertia every mode is one coordinate, the roll mode is θz."""
    space = DesignSpace.paper(n_mounts=4).with_stiffness(1e4, 1e6)
    x0, y0, z0 = 0.3, 0.2, 0.25
    positions = [[x0, y0, z0], [x0, -y0, -z0], [-x0, y0, -z0], [-x0, -y0, z0]]
    design = _design(space, positions, stiffness=[[1e5, 1e5, 1e5]] * 4)
    result = torque_roll_axis(PAPER_ENGINE, design, space=space)
    assert result.angle_deg == pytest.approx(0.0, abs=1e-6)
    energy = modal_energy(design, space=space).energy
    assert energy[5, result.roll_mode] == pytest.approx(1.0, abs=1e-12)
    evaluated = evaluate(design, space=space).roll_axis_angle_deg
    assert evaluated[0] == pytest.approx(0.0, abs=1e-6)


def test_the_roll_angle_is_the_angle_to_the_roll_mode_s_rotation():
    designs = PAPER_SPACE.sample(9, 6)
    result = torque_roll_axis(PAPER_ENGINE, designs)
    modes = modal_energy(designs)
    for b in range(6):
        roll = int(np.argmax(modes.energy[b, 5]))
        assert result.roll_mode[b] == roll
        rotation = modes.shapes[b, 3:, roll]
        cosine = abs(rotation[2]) / np.linalg.norm(rotation)
        assert result.angle_deg[b] == pytest.approx(np.degrees(np.arccos(cosine)), abs=1e-9)
        assert 0.0 <= result.angle_deg[b] <= 90.0


def _one_stiff_mount(factor: float, mount: int = 0):
    factors = [[1.0, 1.0, 1.0] for _ in range(3)]
    factors[mount] = [factor] * 3
    return dataclasses.replace(PAPER_ENGINE, mount_stiffness_factors=factors)


@pytest.mark.parametrize("mount", [0, 1, 2])
@pytest.mark.parametrize("run", sorted(PAPER_DESIGNS))
def test_a_mount_1e9_times_stiffer_leaves_no_rigid_mode_and_a_static_equilibrium(run, mount):
    """The rigid-mode test compared ω² with 1e-9 of the largest, so a wide stiffness spread made
    the three soft modes (0.1-2 Hz) look rigid and the statics NaN."""
    design = np.array(PAPER_DESIGNS[run])
    stiffer = _one_stiff_mount(1e9, mount)
    assert not rigid_body_modes(design, stiffer).any()
    statics = static_deflection(design, stiffer)
    assert statics.equilibrium is True and np.isfinite(statics.deflection_m).all()
    # The soft modes and D approach their pinned-mount limits as 1/factor (D by about 1e-4 per
    # decade here); the eigensolver's rounding at this spread, 2.2e-16 ω²_max/ω², is below
    # 1e-3 of the soft ω², so the frequencies agree with a tenfold softer mount to 2e-3.
    np.testing.assert_allclose(
        natural_frequencies(design, stiffer)[:3],
        natural_frequencies(design, _one_stiff_mount(1e8, mount))[:3],
        rtol=2e-3,
    )
    assert peak_displacement(design, stiffer) == pytest.approx(
        peak_displacement(design, _one_stiff_mount(1e10, mount)), rel=1e-4
    )


@pytest.mark.parametrize(
    ("positions", "count"),
    [
        ([[0.3, 0.1, 0.1]] * 3, 3),
        ([[0.3, 0.1, -0.1], [0.3, 0.1, 0.1], [0.3, 0.1, 0.3]], 1),
        ([[0.3, 0.1, -0.1], [0.3, 0.1, 0.1], [0.3, 0.1, 0.1]], 1),
    ],
)
@given(exponent=st.floats(0.0, 6.0), mount=st.integers(0, 2))
@settings(max_examples=20, deadline=None)
def test_coincident_and_collinear_mounts_stay_rigid_under_any_stiffness_spread(
    positions, count, exponent, mount
):
    design = _design(PAPER_SPACE, positions)
    engine = _one_stiff_mount(10.0**exponent, mount)
    flags = rigid_body_modes(design, engine)
    assert flags.sum() == count and flags[:count].all()
    assert static_deflection(design, engine).equilibrium is False


@given(
    design=st.sampled_from(sorted(PAPER_DESIGNS)).map(lambda r: np.array(PAPER_DESIGNS[r]))
    | st.integers(0, 10_000).map(PAPER_SPACE.sample),
    exponent=st.floats(0.0, 11.0),
    mount=st.integers(0, 2),
)
@settings(max_examples=60, deadline=None)
def test_a_stiffness_spread_gives_no_rigid_mode_or_says_it_is_beyond_resolution(
    design, exponent, mount
):
    """Sound layouts never get a rigid flag, whatever one mount's stiffness; a spread whose soft
    modes the eigensolver cannot resolve is a ValueError saying so, not a wrong flag."""
    engine = _one_stiff_mount(10.0**exponent, mount)
    try:
        result = evaluate(design, engine)
    except ValueError as error:
        assert "beyond what the model resolves" in str(error)
        return
    assert not result.rigid_body_modes.any()
    assert result.static_equilibrium.all() and np.isfinite(result.static_deflection_m).all()
    assert np.isfinite(result.roll_axis_angle_deg).all()


def test_nearly_coincident_mounts_inside_the_box_are_flagged_rigid_not_refused():
    """Mounts 1.2e-7 m apart (a design inside the paper box, found by hypothesis through an
    environment step) leave modes of ~1e-7 Hz, below what the eigensolver resolves: they are free
    motions to the model's resolution, flagged rigid, and the step must not raise."""
    import gymnasium as gym

    env = gym.make("mount_env/EngineMount-v0")
    env.reset(seed=0)
    action = np.full(env.action_space.shape, 8.21536503e-07)
    action[0] = 0.0
    _, reward, _, _, info = env.step(action)
    assert np.isfinite(reward)
    assert int(np.sum(info["rigid_body_modes"])) >= 1
    env.close()
