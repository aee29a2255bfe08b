"""The package against tests/oracle.py, an independent slow statement of docs/model.md §3–§5, §9–§11
(forces sampled over 720°, scipy solves per half order, dense peaks, statics, modal energy).

Every quantity of ``evaluate`` (D, P, static deflection, frequencies, E) must agree to 1e-6
relative on random designs for: the paper engine; an engine with bank angles, a crank-axis offset
and explicit throw positions; a four-stroke cycle engine with the side-force couple and a
Lanchester balancer; and 4-mount spaces with per-mount stiffness variables.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import oracle
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mount_env import (
    PAPER_ENGINE,
    PAPER_SPACE,
    DesignSpace,
    evaluate,
    modal_energy,
    natural_frequencies,
    peak_force,
    static_deflection,
    synthetic_pressure_cycle,
)

BANKED = dataclasses.replace(
    PAPER_ENGINE,
    bank_angles_deg=(30.0, -30.0, 30.0, -30.0),
    crank_axis_m=(-0.05, 0.02),
    cylinder_z_m=(-0.16, -0.05, 0.03, 0.14),
)
"""Bank angles, an offset crank axis and explicit throw positions, at constant pressure."""

CYCLE = dataclasses.replace(
    PAPER_ENGINE,
    firing_angles_deg=(0.0, 540.0, 180.0, 360.0),  # order 1-3-4-2 on the flat crank
    pressure_cycle=synthetic_pressure_cycle(10.5, 1.32, 1e5, 5.0, -15.0, 50.0, 0.25),
    side_force_couple=True,
    secondary_balancer=0.6,
    crank_axis_m=(-0.06, 0.0),
    mount_stiffness_n_m=(2.0e5, 4.0e5, 2.0e5),
)
"""A four-stroke gasoline cycle, the side-force couple and a 60 % Lanchester balancer."""

CASES = {
    "paper": (PAPER_ENGINE, PAPER_SPACE),
    "banked, offset crank axis": (BANKED, PAPER_SPACE),
    "cycle, couple, balancer": (CYCLE, PAPER_SPACE),
    "cycle, 4 mounts, per-mount stiffness": (
        CYCLE,
        DesignSpace.paper(n_mounts=4).with_stiffness(5e4, 2e6),
    ),
    "banked, 4 mounts, per-mount stiffness": (
        BANKED,
        DesignSpace.paper(n_mounts=4, angle_limit_deg=30.0).with_stiffness(2e4, 5e5),
    ),
}

RTOL = 1e-6


def _check_against_oracle(engine, space, designs) -> None:
    result = evaluate(designs, engine, space=space)
    for b, design in enumerate(designs):
        parts = space.split(design)
        expected = oracle.solve(
            engine, parts.positions_m, parts.angles_deg, parts.leads_deg, parts.stiffness_n_m
        )
        np.testing.assert_allclose(result.mount_peaks_m[b], expected.mount_peaks_m, rtol=RTOL)
        np.testing.assert_allclose(
            result.mount_force_peaks_n[b], expected.mount_force_peaks_n, rtol=RTOL
        )
        np.testing.assert_allclose(
            result.natural_frequencies_hz[b], expected.frequencies_hz, rtol=RTOL
        )
        assert result.static_equilibrium[b]
        np.testing.assert_allclose(
            result.static_deflection_m[b], expected.static_deflection_m, rtol=RTOL
        )
        np.testing.assert_allclose(result.static_displacement[b], expected.q_static, rtol=RTOL)
        np.testing.assert_allclose(result.modal_energy[b], expected.energy, rtol=0, atol=RTOL)


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_quantity_agrees_with_the_oracle_on_two_random_designs(case):
    """Every case in make test, on one draw; the slow test below draws six times as many."""
    engine, space = CASES[case]
    designs = space.sample(np.random.default_rng(2024), 2)
    _check_against_oracle(engine, space, designs)


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(CASES))
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_every_quantity_agrees_with_the_oracle_on_random_designs(case, seed):
    engine, space = CASES[case]
    designs = space.sample(np.random.default_rng(seed), 2)
    _check_against_oracle(engine, space, designs)


def test_the_paper_designs_agree_with_the_oracle():
    from mount_env import PAPER_DESIGNS

    _check_against_oracle(PAPER_ENGINE, PAPER_SPACE, np.stack(list(PAPER_DESIGNS.values())))


def test_the_single_quantity_functions_are_evaluate_s_fields():
    engine, space = CASES["cycle, 4 mounts, per-mount stiffness"]
    designs = space.sample(3, 4)
    result = evaluate(designs, engine, space=space)
    np.testing.assert_array_equal(peak_force(designs, engine, space=space), result.peak_force_n)
    np.testing.assert_array_equal(
        peak_force(designs, engine, space=space, per_mount=True), result.mount_force_peaks_n
    )
    statics = static_deflection(designs, engine, space=space)
    np.testing.assert_array_equal(statics.deflection_m, result.static_deflection_m)
    np.testing.assert_array_equal(statics.equilibrium, result.static_equilibrium)
    modes = modal_energy(designs, engine, space=space)
    np.testing.assert_allclose(modes.energy, result.modal_energy, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        natural_frequencies(designs, engine, space=space), result.natural_frequencies_hz, rtol=1e-12
    )
    one = peak_force(designs[0], engine, space=space)
    assert isinstance(one, float) and one == result.peak_force_n[0]
