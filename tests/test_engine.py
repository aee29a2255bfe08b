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
    assert e.cylinder_z_m is None
    assert np.allclose(e.throw_z_m, [-0.135, -0.045, 0.045, 0.135])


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


# The engine family fields (docs/model.md §9) -----------------------------------------------

FLAT_FOUR_FIRING = (0.0, 540.0, 180.0, 360.0)  # order 1-3-4-2 on phases 0, 180, 180, 0


def _cycle():
    from mount_env import synthetic_pressure_cycle

    return synthetic_pressure_cycle(10.5, 1.32, 1e5, 5.0, -15.0, 50.0, 0.25)


def test_the_family_fields_default_to_the_paper_engine():
    e = PAPER_ENGINE
    assert e.bank_angles_deg is None and e.banks_deg == (0.0,) * 4 and e.cylinder_z_m is None
    assert e.crank_axis_m == (0.0, 0.0) and e.firing_angles_deg is None
    assert e.pressure_cycle is None and e.secondary_balancer == 0.0
    assert e.gravity_m_s2 == (-9.81, 0.0, 0.0) and e.side_force_couple is False
    assert e.period_s == pytest.approx(2 * np.pi / 159.0)
    explicit = dataclasses.replace(e, cylinder_z_m=(-0.2, 0.0, 0.1, 0.3))
    np.testing.assert_array_equal(explicit.throw_z_m, [-0.2, 0.0, 0.1, 0.3])
    cycle = dataclasses.replace(e, pressure_cycle=_cycle(), firing_angles_deg=FLAT_FOUR_FIRING)
    assert cycle.period_s == pytest.approx(4 * np.pi / 159.0) and cycle.has_cycle
    assert hash(cycle) == hash(dataclasses.replace(cycle))
    assert pickle.loads(pickle.dumps(cycle)) == cycle


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"bank_angles_deg": (0.0, 0.0, 0.0)},
            r"EngineSpec\.bank_angles_deg must be n_cylinders=4",
        ),
        ({"bank_angles_deg": (0.0, 0.0, np.nan, 0.0)}, r"bank_angles_deg.*entry \[2\] is nan"),
        ({"bank_angles_deg": "zero"}, r"EngineSpec\.bank_angles_deg must be"),
        ({"cylinder_z_m": (0.1,)}, r"EngineSpec\.cylinder_z_m must be n_cylinders=4 finite"),
        ({"crank_axis_m": (0.0, 0.0, 0.0)}, r"EngineSpec\.crank_axis_m must be two finite"),
        ({"gravity_m_s2": (0.0, np.inf, 0.0)}, r"EngineSpec\.gravity_m_s2 .*inf"),
        ({"secondary_balancer": 1.5}, r"secondary_balancer must be a share in \[0, 1\], got 1\.5"),
        ({"secondary_balancer": -0.1}, r"secondary_balancer must be a finite number >= 0"),
        ({"secondary_balancer": True}, r"secondary_balancer must be a finite number"),
        ({"side_force_couple": 1}, r"side_force_couple must be True or False, got 1"),
        ({"pressure_cycle": (1e5,) * 60}, r"pressure_cycle must be None or a mount_env\.Press"),
        (
            {"firing_angles_deg": (0.0, 540.0, 180.0, 720.0)},
            r"firing_angles_deg\[3\] \(cylinder 4\) must be in \[0, 720\) degrees, got 720\.0",
        ),
        (
            {"firing_angles_deg": (0.0, 540.0, 190.0, 360.0)},
            r"firing_angles_deg\[2\]=190\.0 is not a TDC of cylinder 3 .*allowed 180\.0 or 540\.0",
        ),
        (
            {"bank_angles_deg": (30.0, -30.0, 30.0, -30.0), "secondary_balancer": 1.0},
            r"secondary_balancer=1\.0 needs an inline engine.*\[30\.0, -30\.0, 30\.0, -30\.0\]",
        ),
    ],
)
def test_bad_family_fields_are_value_errors_naming_field_value_and_what_is_allowed(
    changes, message
):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(PAPER_ENGINE, **changes)


def test_a_pressure_cycle_needs_firing_angles():
    with pytest.raises(ValueError, match=r"EngineSpec\.firing_angles_deg must be given"):
        dataclasses.replace(PAPER_ENGINE, pressure_cycle=_cycle())
    banked = dataclasses.replace(
        PAPER_ENGINE,
        bank_angles_deg=(30.0, -30.0, 30.0, -30.0),
        firing_angles_deg=(30.0, 510.0, 210.0, 330.0),
        pressure_cycle=_cycle(),
    )
    assert banked.firing_angles_deg == (30.0, 510.0, 210.0, 330.0)  # TDCs of banked cylinders


def test_the_pressure_cycle_refuses_short_or_nan_samples():
    from mount_env import PressureCycle

    with pytest.raises(ValueError, match="at least 50 samples"):
        PressureCycle((1e5,) * 49)
    with pytest.raises(ValueError, match="nan at sample 3"):
        PressureCycle((1e5,) * 3 + (np.nan,) + (1e5,) * 60)


def test_replace_batch_applies_the_constructors_rules_to_columns():
    from mount_env.engine import BATCH_FIELDS, replace_batch

    assert {f.name for f in dataclasses.fields(EngineSpec) if f.metadata["batch"]} == set(
        BATCH_FIELDS
    )
    columns = {"speed_rad_s": np.array([150.0, -1.0]), "mount_damping_s": np.array([0.0, 0.1])}
    with pytest.raises(ValueError, match=r"EngineSpec\.speed_rad_s must be a finite number > 0"):
        replace_batch(PAPER_ENGINE, **columns)
    good = replace_batch(PAPER_ENGINE, mount_damping_s=np.array([0.0, 0.2]))
    assert good == [dataclasses.replace(PAPER_ENGINE, mount_damping_s=v) for v in (0.0, 0.2)]


def test_changing_the_cylinder_count_of_an_inline_engine_needs_no_default_restated():
    """The constructor used to store bank_angles_deg=None as (0, 0, 0, 0), which replace then
    passed back with the new n_cylinders=3 and the constructor refused."""
    three = dataclasses.replace(PAPER_ENGINE, n_cylinders=3, crank_phases_deg=(0, 240, 120))
    assert three.n_cylinders == 3 and three.bank_angles_deg is None
    assert three.banks_deg == (0.0, 0.0, 0.0)
    # Explicit zeros are the inline default too: equal, equally hashed, same force.
    zeros = dataclasses.replace(PAPER_ENGINE, bank_angles_deg=(0.0, 0.0, 0.0, 0.0))
    assert zeros == PAPER_ENGINE and hash(zeros) == hash(PAPER_ENGINE)
    assert zeros.bank_angles_deg is None
    # A V engine keeps its banks; changing its cylinder count must restate them, and says so.
    vee = dataclasses.replace(PAPER_ENGINE, bank_angles_deg=(30.0, -30.0, 30.0, -30.0))
    assert vee.banks_deg == (30.0, -30.0, 30.0, -30.0)
    with pytest.raises(ValueError, match=r"bank_angles_deg must be n_cylinders=3 .*\(or None\)"):
        dataclasses.replace(vee, n_cylinders=3, crank_phases_deg=(0, 240, 120))
