"""The harmonic solver against the equation of motion, RK45, scipy and dense sampling."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import engines, normalized_designs, physical_designs

from mount_env import (
    PAPER_DESIGNS,
    PAPER_ENGINE,
    PAPER_SPACE,
    evaluate,
    mount_peaks,
    natural_frequencies,
    peak_displacement,
    simulate_rk45,
    steady_state,
)


@given(physical_designs(), engines(), st.floats(0.0, 10.0))
def test_harmonic_solution_satisfies_the_equation_of_motion(design, engine, t0):
    response = steady_state(design, engine)
    t = t0 + np.linspace(0.0, response.period_s, 9)
    q, qd, qdd = (response.q(t, derivative=n) for n in range(3))
    lhs = qdd @ engine.mass_matrix.T + qd @ response.damping.T + q @ response.stiffness.T
    force = response.force(t)
    scale = max(np.abs(force).max(), np.abs(qdd @ engine.mass_matrix.T).max())
    assert np.abs(lhs - force).max() <= 1e-9 * scale


# RK45 over many periods takes seconds: make test integrates one design, make test-long both.
@pytest.mark.parametrize(
    "name", ["paper-run-1", pytest.param("paper-run-4", marks=pytest.mark.slow)]
)
def test_rk45_from_the_harmonic_state_reproduces_the_orbit_and_d(name):
    design = PAPER_DESIGNS[name]
    response = steady_state(design)
    run = simulate_rk45(
        design,
        duration_s=3 * response.period_s,
        initial_state=response.state(0.0),
        samples_per_period=20_000,
        rtol=1e-10,
        atol=1e-14,
    )
    reference = response.mount_displacements(run.t_s)
    assert np.abs(run.mount_displacements - reference).max() <= 1e-6 * np.abs(reference).max()
    assert run.peak() == pytest.approx(response.peak_m, rel=1e-6)
    assert np.allclose(run.mount_peaks(), response.mount_peaks_m, rtol=1e-6)


@pytest.mark.slow  # 2.5 s of motion at rtol 1e-7, the longest test; the orbit one stays
def test_rk45_from_rest_on_a_heavily_damped_engine_converges_to_the_harmonic_d():
    # β_d = 0.2 s gives the lowest mode (≈ 1.1 Hz) a damping ratio of about 0.7.
    engine = dataclasses.replace(PAPER_ENGINE, mount_damping_s=0.2)
    design = PAPER_DESIGNS["paper-run-2"]
    harmonic = peak_displacement(design, engine)
    run = simulate_rk45(design, engine, duration_s=2.5, samples_per_period=1000, rtol=1e-7)
    early = run.peak(since_s=0.0)
    late = run.peak(since_s=2.0)
    assert late == pytest.approx(harmonic, rel=1e-4)
    assert abs(early / harmonic - 1.0) > 1e-2  # the start-up transient is really there


@given(physical_designs(), st.floats(1e-3, 1e3))
def test_scaling_every_force_scales_d(design, s):
    e = PAPER_ENGINE
    scaled = dataclasses.replace(
        e,
        rotating_mass_kg=e.rotating_mass_kg * s,
        reciprocating_mass_kg=e.reciprocating_mass_kg * s,
        piston_mass_kg=e.piston_mass_kg * s,
        balance_mass_radius_kg_m=e.balance_mass_radius_kg_m * s,
        gas_pressure_pa=e.gas_pressure_pa * s,
    )
    assert peak_displacement(design, scaled) == pytest.approx(
        s * peak_displacement(design, e), rel=1e-10
    )
    assert np.allclose(mount_peaks(design, scaled), s * mount_peaks(design, e), rtol=1e-10)


@given(normalized_designs(6), engines())
def test_batch_equals_one_at_a_time(a, engine):
    designs = PAPER_SPACE.to_physical(a)
    batch = evaluate(designs, engine)
    for i, design in enumerate(designs):
        assert peak_displacement(design, engine) == pytest.approx(batch.peak_m[i], rel=1e-12)
        assert np.allclose(mount_peaks(design, engine), batch.mount_peaks_m[i], rtol=1e-12)
        # Rigid-body (zero) modes are rounding noise of order 1e-7 Hz, whichever path built K.
        assert np.allclose(
            natural_frequencies(design, engine), batch.natural_frequencies_hz[i], atol=1e-6
        )
        assert steady_state(design, engine).peak_m == pytest.approx(batch.peak_m[i], rel=1e-12)
    assert np.array_equal(batch.peak_m, batch.mount_peaks_m.max(axis=1))


@settings(max_examples=12)
@given(physical_designs(), engines())
def test_peak_search_agrees_with_dense_sampling(design, engine):
    response = steady_state(design, engine)
    t = np.linspace(0.0, response.period_s, 100_001)
    dense = np.linalg.norm(response.mount_displacements(t), axis=-1).max(axis=0)
    peaks = response.mount_peaks_m
    # Never worse than dense sampling by more than 1e-6 …
    assert np.all(peaks >= dense * (1 - 1e-6))
    # … and never above the true peak, which dense samples (spacing 6e-5 rad of order ≤ 6)
    # can miss by at most ½(6 · 6.3e-5)² ≈ 7e-8 of it.
    assert np.all(peaks <= dense * (1 + 1e-7))


@pytest.mark.parametrize("shift", [0.0371, 1.234, 2.9])
def test_peak_search_finds_the_higher_of_two_nearly_equal_lobes(shift):
    # d(τ) = (cos τ' + 0.3 cos 3τ', −0.2 sin 2τ', 0) with τ' = τ − shift has two nearly equal
    # lobes, half a turn apart and off the search grid.
    from mount_env.response import _orbit_peaks

    harmonics = np.zeros((6, 3), complex)
    harmonics[0, 0], harmonics[2, 0], harmonics[1, 1] = 1.0, 0.3, 0.2j
    harmonics *= np.exp(-1j * np.arange(1, 7) * shift)[:, None]
    tau = np.linspace(0, 2 * np.pi, 400_001)
    d = np.real(np.exp(1j * np.outer(tau, np.arange(1, 7))) @ harmonics)
    assert _orbit_peaks(harmonics) == pytest.approx(np.linalg.norm(d, axis=-1).max(), rel=1e-9)


@given(physical_designs(), engines())
def test_natural_frequencies_match_scipy_generalized_eigenproblem(design, engine):
    stiffness = steady_state(design, engine).stiffness
    eigenvalues = scipy.linalg.eigh(stiffness, engine.mass_matrix, eigvals_only=True)
    expected = np.sqrt(np.clip(eigenvalues, 0, None)) / (2 * np.pi)
    # Zero (mechanism) modes carry rounding noise of order sqrt(eps · λ_max) / 2π ≈ 1e-7 Hz.
    assert np.allclose(natural_frequencies(design, engine), expected, rtol=1e-8, atol=1e-6)


def test_table_4_designs_behave_as_model_md_says():
    d_um = {name: peak_displacement(d) * 1e6 for name, d in PAPER_DESIGNS.items()}
    values = np.array(list(d_um.values()))
    # Within a few µm of each other, of the order of the paper's 81–82 µm.
    assert values.max() - values.min() < 5.0
    assert np.all((values > 40.0) & (values < 160.0))
    # A uniformly random design is typically several hundred µm.
    random_d = peak_displacement(PAPER_SPACE.sample(0, 500)) * 1e6
    assert np.median(random_d) > 300.0
    assert np.median(random_d) > 3 * values.max()
    # Modes below 1 Hz with damping ratios β_d ω_n / 2 under 1 %.
    lowest = min(natural_frequencies(d)[0] for d in PAPER_DESIGNS.values())
    assert lowest < 1.0
    assert PAPER_ENGINE.mount_damping_s * 2 * np.pi * lowest / 2 < 0.01


def test_single_design_returns_a_float_and_a_batch_an_array():
    design = PAPER_DESIGNS["paper-run-1"]
    assert isinstance(peak_displacement(design), float)
    assert peak_displacement(design[None]).shape == (1,)
    assert mount_peaks(design).shape == (3,)
    assert natural_frequencies(np.stack([design] * 4)).shape == (4, 6)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros(21), r"shape \(22,\) or \(B, 22\)"),
        (np.zeros((2, 3, 22)), "shape"),
        (np.full(22, np.nan), "finite"),
        (np.r_[np.zeros(21), np.inf], "finite"),
    ],
)
def test_bad_designs_are_rejected(bad, message):
    for function in (peak_displacement, mount_peaks, natural_frequencies, steady_state):
        with pytest.raises(ValueError, match=message):
            function(bad)


def test_rk45_rejects_bad_arguments():
    design = PAPER_DESIGNS["paper-run-1"]
    with pytest.raises(ValueError, match="duration_s"):
        simulate_rk45(design, duration_s=0.0)
    with pytest.raises(ValueError, match="initial_state"):
        simulate_rk45(design, duration_s=0.01, initial_state=np.zeros(6))
    with pytest.raises(ValueError, match="design must have shape"):
        simulate_rk45(np.stack([design, design]), duration_s=0.01)
