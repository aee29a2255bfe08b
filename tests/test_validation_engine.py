"""EngineSpec, DesignSpace and derived_masses refuse hostile values with the field named."""

import dataclasses
import json
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import hostile_arrays, hostile_scalars

from mount_env import PAPER_ENGINE, PAPER_SPACE, DesignSpace, EngineSpec, derived_masses

SCALAR_FIELDS = [
    "mass_kg",
    "rotating_mass_kg",
    "reciprocating_mass_kg",
    "piston_mass_kg",
    "crank_radius_m",
    "rod_length_m",
    "speed_rad_s",
    "bore_m",
    "cylinder_pitch_m",
    "gas_pressure_pa",
    "balance_mass_radius_kg_m",
    "mount_damping_s",
]
ARRAY_FIELDS = {
    "crank_phases_deg": (4,),
    "mount_stiffness_n_m": (3,),
    "inertia_kg_m2": (3, 3),
}


def rejects(field, value):
    with pytest.raises(ValueError, match=rf"EngineSpec\.{field}") as info:
        dataclasses.replace(PAPER_ENGINE, **{field: value})
    assert "\n" not in str(info.value)
    return str(info.value)


@pytest.mark.parametrize("field", SCALAR_FIELDS)
@pytest.mark.parametrize(
    "value", [None, 1 + 2j, "abc", "250", True, np.bool_(False), float("nan"), [1.0]]
)
def test_scalar_fields_refuse_non_real_values_naming_the_field(field, value):
    message = rejects(field, value)
    assert "finite number" in message


@pytest.mark.parametrize(
    ("field", "value", "problem"),
    [
        ("crank_phases_deg", "0000", "string"),
        ("crank_phases_deg", None, "not an array"),
        ("crank_phases_deg", (0.0, True, 180.0, 0.0), r"entry \[1\] is True"),
        ("crank_phases_deg", (0.0, 180.0, 1j, 0.0), "complex"),
        ("crank_phases_deg", np.zeros(4, "datetime64[s]"), "datetimes"),
        ("crank_phases_deg", ((0.0, 180.0), (180.0, 0.0)), r"shape \(2, 2\)"),
        ("crank_phases_deg", (0.0, 180.0, float("nan"), 0.0), r"entry \[2\] is nan"),
        ("mount_stiffness_n_m", 5.0, r"got shape \(\)"),
        ("mount_stiffness_n_m", None, "not an array"),
        ("mount_stiffness_n_m", "abc", "string"),
        ("mount_stiffness_n_m", np.array([True, True, True]), "booleans"),
        ("mount_stiffness_n_m", (1e4, [2e4], 3e4), "nested sequence"),
        ("inertia_kg_m2", [[11, 0, 0], [0, 15, 0], [0, 0, "9"]], r"entry \[2, 2\] is '9'"),
        ("inertia_kg_m2", np.eye(3, dtype=complex), "complex"),
        ("inertia_kg_m2", [[11, 0, 0], [0, 15], [0, 0, 9]], "rows of different lengths"),
    ],
)
def test_array_fields_refuse_strings_bools_complex_dates_and_wrong_shapes(field, value, problem):
    assert re.search(problem, rejects(field, value))


@pytest.mark.parametrize("value", [True, 4.0, "4", None, np.float64(4.0)])
def test_n_cylinders_must_be_an_integer_not_a_bool_or_float(value):
    assert "must be an integer >= 1" in rejects("n_cylinders", value)


@given(st.sampled_from(SCALAR_FIELDS), hostile_scalars)
def test_any_hostile_scalar_is_a_value_error_naming_its_field(field, value):
    rejects(field, value)


@given(st.data())
def test_any_hostile_array_is_a_value_error_naming_its_field(data):
    field = data.draw(st.sampled_from(sorted(ARRAY_FIELDS)))
    rejects(field, data.draw(hostile_arrays(ARRAY_FIELDS[field])))


def test_numpy_and_integer_values_give_the_same_engine_with_plain_float_fields():
    engine = EngineSpec(
        mass_kg=np.int64(250),
        speed_rad_s=np.float64(159.0),
        n_cylinders=np.int64(4),
        crank_phases_deg=np.array([0, 180, 180, 0]),
        mount_stiffness_n_m=[35_000, 79_000, 35_000],
        inertia_kg_m2=np.diag([11.0, 15.0, 9.0]),
    )
    assert engine == PAPER_ENGINE and hash(engine) == hash(PAPER_ENGINE)
    assert type(engine.mass_kg) is float and type(engine.n_cylinders) is int
    json.dumps(engine.as_dict())  # plain Python values only


def test_derived_masses_refuse_non_real_arguments_by_name():
    good = (2.35, 1.1, 1.5, 0.036, 0.081, 0.010, 0.030, 0.120)
    for index, name in enumerate(["m1_kg", "m2_kg", "m3_kg", "a_m", "b_m", "c_m"]):
        for bad in ("abc", True, None, 1j):
            args = list(good)
            args[index] = bad
            with pytest.raises(ValueError, match=f"derived_masses: {name} must be"):
                derived_masses(*args)


def space_with(**changes):
    fields = {
        "names": PAPER_SPACE.names,
        "units": PAPER_SPACE.units,
        "lower": PAPER_SPACE.lower,
        "upper": PAPER_SPACE.upper,
    }
    return DesignSpace(**(fields | changes))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"n_mounts": True}, r"DesignSpace\.n_mounts must be an integer >= 1"),
        ({"n_mounts": 0}, r"DesignSpace\.n_mounts must be an integer >= 1"),
        ({"n_cylinders": 4.0}, r"DesignSpace\.n_cylinders must be an integer"),
        ({"lower": (*PAPER_SPACE.lower[:-1], "x")}, r"DesignSpace\.lower\[21\]"),
        ({"upper": (*PAPER_SPACE.upper[:-1], 1j)}, r"DesignSpace\.upper\[21\]"),
        ({"lower": (*PAPER_SPACE.lower[:-1], float("nan"))}, r"DesignSpace\.lower\[21\]"),
        ({"names": (*PAPER_SPACE.names[:-1], 7)}, r"DesignSpace\.names\[21\] must be a string"),
        ({"names": (*PAPER_SPACE.names[:-1], "x1")}, r"unique.*\['x1'\]"),
        ({"units": "m" * 22}, r"DesignSpace\.units must be a sequence"),
    ],
)
def test_design_space_fields_are_checked(changes, message):
    with pytest.raises(ValueError, match=message):
        space_with(**changes)


@pytest.mark.parametrize("n", [-1, 2.5, True, "3"])
def test_sample_size_must_be_a_non_negative_integer(n):
    with pytest.raises(ValueError, match="n must be an integer >= 0"):
        PAPER_SPACE.sample(0, n)


POSITIVE_FIELDS = [
    f for f in SCALAR_FIELDS if EngineSpec.__dataclass_fields__[f].metadata["bound"] == "positive"
]


@given(
    field=st.sampled_from(SCALAR_FIELDS),
    exponent=st.floats(20.5, 307.0),
    sign=st.sampled_from([1.0, -1.0]),
)
def test_magnitudes_beyond_the_resolved_range_are_value_errors_naming_the_field(
    field, exponent, sign
):
    """bore_m=1e200 used to raise OverflowError deep in the excitation; speed_rad_s=1e153 gave a
    wrong D. Every scalar beyond RESOLVED_MAGNITUDE is refused at construction, by name."""
    from mount_env._checks import RESOLVED_MAGNITUDE

    big = 10.0**exponent
    assert big > RESOLVED_MAGNITUDE[1]
    changes = {field: big}
    if field == "crank_radius_m":
        changes["rod_length_m"] = 2.0 * big if 2.0 * big < 1e308 else big
    with pytest.raises(ValueError, match=rf"EngineSpec\.{field}"):
        dataclasses.replace(PAPER_ENGINE, **changes)
    if field in POSITIVE_FIELDS:
        with pytest.raises(ValueError, match=rf"EngineSpec\.{field}=.*beyond what the model"):
            dataclasses.replace(PAPER_ENGINE, **{field: 1.0 / big})


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"bore_m": 1e200}, r"EngineSpec\.bore_m=1e\+200 is beyond what the model resolves"),
        ({"speed_rad_s": 1e153}, r"EngineSpec\.speed_rad_s=1e\+153 is beyond"),
        ({"mass_kg": 1e-300}, r"EngineSpec\.mass_kg=1e-300 is beyond"),
        ({"gravity_m_s2": (1e200, 0, 0)}, r"EngineSpec\.gravity_m_s2\[0\]=1e\+200 is beyond"),
        (
            {"inertia_kg_m2": ((1e300, 0, 0), (0, 1e300, 0), (0, 0, 1e300))},
            r"EngineSpec\.inertia_kg_m2 eigenvalues\[0\]=.*beyond",
        ),
        ({"mount_stiffness_n_m": (1e300, 1e5, 1e5)}, r"mount_stiffness_n_m\[0\]=1e\+300"),
        (
            {"mount_stiffness_factors": ((1e300, 1, 1), (1, 1, 1), (1, 1, 1))},
            r"mount_stiffness_factors\[0\]\[0\]=1e\+300 is beyond",
        ),
        ({"cylinder_z_m": (0, 0, 0, 1e30)}, r"EngineSpec\.cylinder_z_m\[3\]=1e\+30 is beyond"),
    ],
)
def test_the_issue_s_overflowing_engines_are_refused_by_field(changes, needle):
    with pytest.raises(ValueError, match=needle):
        dataclasses.replace(PAPER_ENGINE, **changes)


def test_replace_batch_refuses_what_the_constructor_refuses():
    from mount_env.engine import replace_batch

    speeds = np.array([170.0, 1e153])
    with pytest.raises(ValueError, match=r"EngineSpec\.speed_rad_s=1e\+153 is beyond"):
        replace_batch(PAPER_ENGINE, speed_rad_s=speeds)
    stiffness = np.array([[1e300, 1e5, 1e5]])
    with pytest.raises(ValueError, match=r"mount_stiffness_n_m\[0\]=1e\+300 is beyond"):
        replace_batch(PAPER_ENGINE, mount_stiffness_n_m=stiffness)
    # Zero pressure and zero damping stay allowed (only positive fields have a smallest size).
    (engine,) = replace_batch(PAPER_ENGINE, gas_pressure_pa=np.array([0.0]))
    assert engine == dataclasses.replace(PAPER_ENGINE, gas_pressure_pa=0.0)


def test_a_pressure_cycle_beyond_the_resolved_range_is_refused():
    from mount_env import PressureCycle

    with pytest.raises(ValueError, match=r"PressureCycle\.samples_pa\[3\]=1e\+250 is beyond"):
        PressureCycle(tuple(1e250 if k == 3 else 1e5 for k in range(60)))
