import dataclasses
import pickle

import numpy as np
import pytest

from mount_env import PAPER_ENGINE, EngineSpec, derived_masses


def test_paper_preset_matches_model_md_table():
    e = PAPER_ENGINE
    assert e.mass_kg == 250.0
    assert np.allclose(e.inertia_kg_m2, np.diag([11.0, 15.0, 9.0]))
    assert e.n_cylinders == 4
    assert e.crank_phases_deg == (0.0, 180.0, 180.0, 0.0)
    assert e.rotating_mass_kg == 1.935 and e.reciprocating_mass_kg == 2.94
    assert e.speed_rad_s == 159.0
    assert e.lambda_ratio == pytest.approx(0.25)
    assert e.balance_mass_radius_kg_m == pytest.approx(e.rotating_mass_kg * e.crank_radius_m)
    assert e.mount_stiffness_n_m == (35e3, 79e3, 35e3)
    assert np.allclose(e.cylinder_z_m, [-0.135, -0.045, 0.045, 0.135])


def test_fourier_constants_are_the_lambda_series():
    lam = 0.25
    a2, a4, a6 = PAPER_ENGINE.fourier_constants
    assert a2 == pytest.approx(lam + lam**3 / 4 + 15 * lam**5 / 128)
    assert a4 == pytest.approx(lam**3 / 4 + 3 * lam**5 / 16)
    assert a6 == pytest.approx(9 * lam**5 / 128)


def test_derived_masses_follow_the_formulas_and_differ_from_the_printed_values():
    # Table 2: m1 = 2.35, m2 = 1.1, m3 = 1.5 kg; a = 36, b = 81, c = 10, r = 30, L = 120 mm.
    m_rot, m_rec = derived_masses(2.35, 1.1, 1.5, 0.036, 0.081, 0.010, 0.030, 0.120)
    assert m_rot == pytest.approx(2.35 * 0.010 / 0.030 + 1.1 * 0.081 / 0.120)
    assert m_rec == pytest.approx(1.5 + 1.1 * 0.036 / 0.120)
    assert m_rot == pytest.approx(1.526, abs=1e-3)
    assert m_rec == pytest.approx(1.830, abs=1e-3)
    assert abs(m_rot - PAPER_ENGINE.rotating_mass_kg) > 0.3
    assert abs(m_rec - PAPER_ENGINE.reciprocating_mass_kg) > 1.0
    with pytest.raises(ValueError, match="c_m"):
        derived_masses(2.35, 1.1, 1.5, 0.036, 0.081, 0.0, 0.030, 0.120)


def test_replace_changes_one_parameter_and_pickles():
    fast = dataclasses.replace(PAPER_ENGINE, speed_rad_s=261.8)
    assert fast.speed_rad_s == 261.8 and fast.mass_kg == PAPER_ENGINE.mass_kg
    assert pickle.loads(pickle.dumps(fast)) == fast
    assert hash(fast) == hash(dataclasses.replace(PAPER_ENGINE, speed_rad_s=261.8))
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.speed_rad_s = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("mass_kg", 0.0, r"mass_kg must be a finite number > 0, got 0\.0"),
        ("mass_kg", float("nan"), "mass_kg"),
        ("rotating_mass_kg", -1.0, "rotating_mass_kg"),
        ("reciprocating_mass_kg", 0.0, "reciprocating_mass_kg"),
        ("piston_mass_kg", -0.1, "piston_mass_kg"),
        ("crank_radius_m", 0.0, "crank_radius_m"),
        ("rod_length_m", -0.1, "rod_length_m"),
        ("bore_m", 0.0, "bore_m"),
        ("speed_rad_s", 0.0, "speed_rad_s"),
        ("speed_rad_s", float("inf"), "speed_rad_s"),
        ("mount_stiffness_n_m", (35e3, 0.0, 35e3), r"k_y.*> 0"),
        ("mount_stiffness_n_m", (35e3, 35e3), "three values"),
        ("mount_damping_s", -0.1, "mount_damping_s.*>= 0"),
        ("gas_pressure_pa", -1.0, "gas_pressure_pa"),
        ("cylinder_pitch_m", -0.01, "cylinder_pitch_m"),
        ("crank_radius_m", 0.120, r"lambda\) must be < 1"),
        ("crank_phases_deg", (0.0, 180.0, 180.0), "n_cylinders=4"),
        ("n_cylinders", 0, "n_cylinders must be an integer >= 1"),
        ("inertia_kg_m2", ((11, 1, 0), (0, 15, 0), (0, 0, 9)), "symmetric"),
        ("inertia_kg_m2", ((11, 0, 0), (0, -15, 0), (0, 0, 9)), "positive definite"),
        ("inertia_kg_m2", ((11, 0), (0, 15)), "3x3"),
    ],
)
def test_invalid_engines_are_rejected_with_the_field_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(PAPER_ENGINE, **{field: value})


def test_zero_damping_and_no_balance_masses_are_valid():
    engine = EngineSpec(mount_damping_s=0.0, balance_mass_radius_kg_m=0.0)
    assert engine.mount_damping_s == 0.0
