"""The solver's public functions: hostile designs and times, design lengths, empty batches."""

import dataclasses
import re
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import hostile_arrays, hostile_scalars

from mount_env import (
    PAPER_DESIGNS,
    PAPER_ENGINE,
    PAPER_SPACE,
    DesignSpace,
    evaluate,
    mount_peaks,
    natural_frequencies,
    peak_displacement,
    rigid_body_modes,
    simulate_rk45,
    static_deflection,
    steady_state,
)

DESIGN = np.array(PAPER_DESIGNS["paper-run-2"])
BATCH_FUNCTIONS = [evaluate, peak_displacement, mount_peaks, natural_frequencies, rigid_body_modes]
SINGLE_FUNCTIONS = [steady_state, simulate_rk45]


def call(function, design, **kwargs):
    if function is simulate_rk45:
        kwargs.setdefault("duration_s", 0.01)
    return function(design, **kwargs)


HOSTILE_DESIGNS = {
    "complex": (DESIGN + 1e-3j, "complex numbers"),
    "complex, zero imaginary part": (DESIGN.astype(complex), "complex numbers"),
    "datetime64": (np.zeros(22, "datetime64[s]"), "datetimes"),
    "timedelta64": (np.zeros(22, "timedelta64[s]"), "timedeltas"),
    "bool array": (np.ones(22, bool), "booleans"),
    "strings": ([str(v) for v in DESIGN], r"entry \[0\] is '0\.23'"),
    "string array": (DESIGN.astype(str), "strings"),
    "a bool in a list": ([*DESIGN[:5].tolist(), True, *DESIGN[6:].tolist()], r"\[5\] is True"),
    "ragged": ([DESIGN.tolist(), DESIGN[:5].tolist()], "rows of different lengths"),
    "None": (None, "not an array"),
    "a string": ("paper-run-1", "string"),
    "a None entry": ([None, *DESIGN[1:].tolist()], r"entry \[0\] is None"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_DESIGNS))
@pytest.mark.parametrize("function", BATCH_FUNCTIONS + SINGLE_FUNCTIONS)
def test_non_real_designs_are_value_errors_naming_the_argument(function, case):
    design, problem = HOSTILE_DESIGNS[case]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no ComplexWarning on the way to the error
        with pytest.raises(ValueError, match=r"^designs? must be real numbers") as info:
            call(function, design)
    assert re.search(problem, str(info.value)), str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("length", [10, 16, 28, 21, 23, 0])
@pytest.mark.parametrize("function", BATCH_FUNCTIONS + SINGLE_FUNCTIONS)
def test_a_design_of_another_length_is_not_read_as_another_number_of_mounts(function, length):
    with pytest.raises(ValueError, match=rf"\(22,\).*got shape \({length},\).*3 mounts"):
        call(function, np.zeros(length))


@pytest.mark.parametrize("function", BATCH_FUNCTIONS + SINGLE_FUNCTIONS)
def test_space_sets_the_layout_and_the_paper_space_changes_nothing(function):
    four = DesignSpace(
        tuple(f"v{i}" for i in range(28)), ("-",) * 28, (-1.0,) * 28, (1.0,) * 28, n_mounts=4
    )
    positions, angles = DESIGN[:9].reshape(3, 3), DESIGN[9:18].reshape(3, 3)
    # A fourth mount on top of the third, turned the same way: it moves exactly as the third.
    design_4 = np.concatenate(
        [positions.ravel(), positions[2], angles.ravel(), angles[2], DESIGN[18:]]
    )
    result = call(function, design_4, space=four)
    with pytest.raises(ValueError, match=r"\(28,\).*got shape \(22,\).*4 mounts"):
        call(function, DESIGN, space=four)
    if function is mount_peaks:
        assert result.shape == (4,) and result[3] == pytest.approx(result[2], rel=1e-12)
    if function is not simulate_rk45:
        default, explicit = call(function, DESIGN), call(function, DESIGN, space=PAPER_SPACE)
        for a, b in zip(np.atleast_1d(default), np.atleast_1d(explicit), strict=True):
            assert np.array_equal(getattr(a, "peak_m", a), getattr(b, "peak_m", b))
    three_cylinders = DesignSpace(
        PAPER_SPACE.names[:-1],
        PAPER_SPACE.units[:-1],
        PAPER_SPACE.lower[:-1],
        PAPER_SPACE.upper[:-1],
        n_cylinders=3,
    )
    with pytest.raises(ValueError, match=r"space\.n_cylinders=3 must equal engine\.n_cylinders=4"):
        call(function, DESIGN[:-1], space=three_cylinders)
    with pytest.raises(ValueError, match="space must be a DesignSpace or None, got str"):
        call(function, DESIGN, space="paper")


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_zero_length_batch_gives_empty_results_of_the_right_shapes(backend):
    empty = np.zeros((0, 22))
    result = evaluate(empty, backend=backend)
    assert result.mount_peaks_m.shape == (0, 3) and result.peak_m.shape == (0,)
    assert result.natural_frequencies_hz.shape == (0, 6)
    assert result.rigid_body_modes.shape == (0, 6) and result.rigid_body_modes.dtype == bool
    assert evaluate(empty, with_frequencies=False, backend=backend).natural_frequencies_hz is None
    assert peak_displacement(empty, backend=backend).shape == (0,)
    assert mount_peaks(empty, backend=backend).shape == (0, 3)
    assert natural_frequencies(empty).shape == (0, 6)
    assert rigid_body_modes(empty).shape == (0, 6)
    with pytest.raises(ValueError, match=r"\(B, 22\), got shape \(0, 21\)"):
        peak_displacement(np.zeros((0, 21)))
    with pytest.raises(ValueError, match=r"one engine per design \(0\), got 1"):
        evaluate(empty, [PAPER_ENGINE])


def test_lists_and_object_arrays_of_numbers_give_the_same_bits_as_float_arrays():
    batch = PAPER_SPACE.sample(4, 5)
    reference = evaluate(batch)
    for same in (batch.tolist(), list(batch), batch.astype(object), batch.astype(np.float32)):
        result = evaluate(same)
        expected = evaluate(np.asarray(same, dtype=float))
        assert np.array_equal(result.mount_peaks_m, expected.mount_peaks_m)
    assert np.array_equal(evaluate(batch.tolist()).mount_peaks_m, reference.mount_peaks_m)


@given(hostile_arrays((22,)))
def test_any_hostile_design_is_a_value_error_naming_it(design):
    with pytest.raises(ValueError, match=r"^designs must "):
        peak_displacement(design)


def test_with_frequencies_must_be_a_bool():
    with pytest.raises(ValueError, match="with_frequencies must be True or False, got 'no'"):
        evaluate(DESIGN, with_frequencies="no")


# Times ----------------------------------------------------------------------------------------

RESPONSE = steady_state(DESIGN)
TIME_METHODS = [RESPONSE.q, RESPONSE.mount_displacements, RESPONSE.force]


@pytest.mark.parametrize("method", TIME_METHODS, ids=lambda m: m.__name__)
@pytest.mark.parametrize(
    "t_s",
    [np.nan, np.inf, [0.0, np.nan], "0.1", ["0.1"], 1j, np.array([1j]), True, None, [[0.0], []]],
)
def test_non_real_or_non_finite_times_are_value_errors_naming_t_s(method, t_s):
    with pytest.raises(ValueError, match=r"^t_s must be "):
        method(t_s)


@given(hostile_scalars)
def test_state_refuses_any_hostile_time(t_s):
    with pytest.raises(ValueError, match=r"^t_s must be a finite number"):
        RESPONSE.state(t_s)


@pytest.mark.parametrize("derivative", [-1, 1.5, True, "2", None])
def test_q_derivative_must_be_a_non_negative_integer(derivative):
    with pytest.raises(ValueError, match="derivative must be an integer >= 0"):
        RESPONSE.q(0.0, derivative=derivative)


def test_valid_times_keep_their_shapes_and_values():
    t = np.linspace(0.0, RESPONSE.period_s, 5)
    assert RESPONSE.q(t).shape == (5, 6) and RESPONSE.q(0.1).shape == (6,)
    assert np.array_equal(RESPONSE.q(t.tolist()), RESPONSE.q(t))
    assert np.array_equal(RESPONSE.state(np.float64(0.1)), RESPONSE.state(0.1))
    assert RESPONSE.mount_displacements(np.zeros((2, 3))).shape == (2, 3, 3, 3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"duration_s": True}, r"^duration_s must be a finite number > 0, got True"),
        ({"duration_s": "1"}, r"^duration_s must be a finite number > 0"),
        ({"duration_s": np.nan}, r"^duration_s must be a finite number > 0, got nan"),
        ({"samples_per_period": 2.5}, r"^samples_per_period must be an integer >= 2"),
        ({"samples_per_period": True}, r"^samples_per_period must be an integer >= 2"),
        ({"rtol": 0.0}, r"^rtol must be a finite number > 0"),
        ({"atol": np.nan}, r"^atol must be a finite number > 0"),
        ({"max_step": "big"}, r"^max_step must be a real number \(inf allowed\) > 0"),
        ({"max_step": 0.0}, r"^max_step must be"),
        ({"initial_state": np.ones(12, bool)}, r"^initial_state must be .*booleans"),
        ({"initial_state": np.zeros(12, complex)}, r"^initial_state must be .*complex"),
        ({"initial_state": np.zeros(6)}, r"^initial_state must be .*shape \(6,\)"),
        ({"t_eval": [0.0, np.nan]}, r"^t_eval must be .*entry \[1\] is nan"),
        ({"t_eval": ["0.0"]}, r"^t_eval must be"),
        ({"t_eval": [0.005, 0.001]}, r"^t_eval must be a sorted 1-D array"),
        ({"t_eval": [[0.001]]}, r"^t_eval must be a sorted 1-D array"),
        ({"t_eval": [0.0, 0.02]}, r"^t_eval must lie in \[0, duration_s=0\.01\]"),
    ],
)
def test_simulate_rk45_names_every_bad_argument(kwargs, message):
    with pytest.raises(ValueError, match=message):
        simulate_rk45(DESIGN, **({"duration_s": 0.01} | kwargs))


def test_rk45_result_peaks_refuse_a_non_real_since_s():
    run = simulate_rk45(DESIGN, duration_s=0.01, samples_per_period=16)
    assert run.peak(np.float64(0.0)) == run.peak(0)
    for bad in (np.nan, "0", None, 1j):
        with pytest.raises(ValueError, match=r"^since_s must be a finite number"):
            run.peak(bad)


@given(st.sampled_from(BATCH_FUNCTIONS), st.integers(1, 40).filter(lambda n: n != 22))
def test_every_wrong_length_names_it_and_the_expected_one(function, length):
    with pytest.raises(ValueError, match=rf"\(B, 22\), got shape \(2, {length}\)"):
        function(np.zeros((2, length)))


def test_an_engine_that_is_not_an_engine_is_still_refused_before_the_design():
    with pytest.raises(ValueError, match="engine must be an EngineSpec"):
        steady_state(DESIGN, dataclasses.asdict(PAPER_ENGINE))


@given(exponent=st.floats(1.0, 20.0))
def test_statics_and_d_stay_finite_up_to_the_largest_resolved_speed(exponent):
    """static_deflection at speed 1e100 returned inf with equilibrium=True; within the
    resolved range (EngineSpec refuses beyond 1e20 rad/s) every figure is finite and D sits at
    the mass-controlled limit, which does not depend on the speed (force ∝ ω², inertia ∝ ω²)."""
    fast = dataclasses.replace(PAPER_ENGINE, speed_rad_s=10.0**exponent)
    result = evaluate(DESIGN, fast)
    for name in ("peak_m", "static_deflection_m", "static_displacement", "natural_frequencies_hz"):
        assert np.isfinite(getattr(result, name)).all(), name
    if exponent >= 8.0:  # far above every natural frequency (< 1e3 rad/s): mass controlled
        limit = peak_displacement(DESIGN, dataclasses.replace(PAPER_ENGINE, speed_rad_s=1e12))
        assert result.peak_m[0] == pytest.approx(limit, rel=1e-6)


def test_gravity_and_speed_at_the_resolved_edge_give_finite_statics():
    edge = dataclasses.replace(PAPER_ENGINE, gravity_m_s2=(-1e20, 0.0, 0.0), speed_rad_s=1e20)
    statics = static_deflection(DESIGN, edge)
    assert statics.equilibrium is True and np.isfinite(statics.deflection_m).all()


@pytest.mark.parametrize("factor", [1e12, 1e20])
def test_a_stiffness_spread_beyond_resolution_is_refused_not_a_wrong_d(factor):
    """A mount 1e20 times stiffer gave D = 0.8 µm instead of its pinned limit (~18 µm)."""
    factors = ((factor,) * 3, (1.0,) * 3, (1.0,) * 3)
    engine = dataclasses.replace(PAPER_ENGINE, mount_stiffness_factors=factors)
    for call in (peak_displacement, evaluate, steady_state, static_deflection):
        with pytest.raises(ValueError, match=r"span .* beyond what the model resolves \(at most"):
            call(DESIGN, engine)


def test_design_stiffness_variables_beyond_the_resolved_range_or_spread_are_refused():
    space = PAPER_SPACE.with_stiffness(1e4, 1e6)
    design = space.to_physical(np.zeros(space.dim))
    assert np.isfinite(peak_displacement(design, space=space))
    huge = design.copy()
    huge[-1] = 1e300
    with pytest.raises(ValueError, match=r"k_z3 \(a mount stiffness\) must be > 0 N/m and within"):
        peak_displacement(huge, space=space)
    spread = design.copy()
    spread[-1] = design[-1] * 1e13
    with pytest.raises(ValueError, match=r"design 0: the mounts' local stiffness values"):
        peak_displacement(spread, space=space)
