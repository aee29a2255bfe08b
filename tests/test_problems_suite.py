"""The car problems of issue 12 and the stiffness tolerance they rest on."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from tolerances import RECORDED_RTOL

import mount_env
from mount_env import problems
from mount_env.presets import ENGINES
from mount_env.problems.suite import (
    CAR_PROBLEMS,
    ROBUST_DRAWS,
    ROBUST_SEED,
    ROBUST_TOLERANCE,
    car_space,
)
from mount_env.response import rigid_body_modes

ROOT = Path(__file__).resolve().parents[1]
FACTORS = ((1.1, 0.9, 1.05), (0.87, 1.13, 1.0), (1.0, 0.95, 1.14))


@pytest.fixture(params=CAR_PROBLEMS)
def car(request) -> problems.Problem:
    return problems.get(request.param)


# --- the stiffness tolerance ------------------------------------------------------------------


def _same(a: mount_env.Evaluation, b: mount_env.Evaluation) -> None:
    for field in ("mount_peaks_m", "peak_force_n", "natural_frequencies_hz"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    np.testing.assert_array_equal(a.static_deflection_m, b.static_deflection_m)


def test_factors_multiply_the_designs_stiffness_variables_exactly():
    space = car_space(4, 3)
    X = space.sample(np.random.default_rng(5), 6)
    engine = ENGINES["i4-car"]
    tolerant = dataclasses.replace(engine, mount_stiffness_factors=FACTORS)
    scaled = X.copy()
    scaled[:, space.log_scale] *= np.asarray(FACTORS).reshape(-1)
    kwargs = {"space": space, "with_forces": True, "with_frequencies": True}
    _same(mount_env.evaluate(X, tolerant, **kwargs), mount_env.evaluate(scaled, engine, **kwargs))


def test_factors_multiply_the_engines_stiffness_when_the_space_has_none():
    engine = mount_env.PAPER_ENGINE
    X = mount_env.PAPER_SPACE.sample(np.random.default_rng(6), 5)
    tolerant = dataclasses.replace(engine, mount_stiffness_factors=FACTORS)
    space = mount_env.PAPER_SPACE.with_stiffness(1e3, 1e6)
    k = np.asarray(engine.mount_stiffness_n_m) * np.asarray(FACTORS)
    with_k = np.hstack([X, np.tile(k.reshape(-1), (len(X), 1))])
    kwargs = {"with_forces": True, "with_frequencies": True}
    _same(
        mount_env.evaluate(X, tolerant, **kwargs),
        mount_env.evaluate(with_k, engine, space=space, **kwargs),
    )
    # per-design engines (one batch of mixed engines) agree with the shared one
    mixed = mount_env.evaluate(X, [tolerant, engine] * 2 + [tolerant], **kwargs)
    alone = mount_env.evaluate(X, tolerant, **kwargs)
    np.testing.assert_array_equal(mixed.mount_peaks_m[::2], alone.mount_peaks_m[::2])


def test_unit_factors_change_no_bit():
    X = mount_env.PAPER_SPACE.sample(np.random.default_rng(7), 4)
    ones = dataclasses.replace(mount_env.PAPER_ENGINE, mount_stiffness_factors=((1.0,) * 3,) * 3)
    kwargs = {"with_forces": True, "with_frequencies": True}
    _same(mount_env.evaluate(X, ones, **kwargs), mount_env.evaluate(X, **kwargs))


@pytest.mark.parametrize(
    "factors, needle",
    [
        (((1.0, 1.0),), "mount_stiffness_factors"),
        (((1.0, -0.1, 1.0),), r"mount_stiffness_factors\[0\]\[1\]"),
        (((1.0, 1.0, float("nan")),), "mount_stiffness_factors"),
        ((), "mount_stiffness_factors"),
        ("abc", "mount_stiffness_factors"),
    ],
)
def test_bad_factors_are_a_value_error_naming_the_field(factors, needle):
    with pytest.raises(ValueError, match=needle):
        dataclasses.replace(mount_env.PAPER_ENGINE, mount_stiffness_factors=factors)


def test_factors_for_another_number_of_mounts_are_refused():
    engine = dataclasses.replace(mount_env.PAPER_ENGINE, mount_stiffness_factors=FACTORS[:2])
    with pytest.raises(ValueError, match=r"mount_stiffness_factors has 2 .*n_mounts=3"):
        mount_env.evaluate(mount_env.PAPER_SPACE.sample(0, 2), engine)


def test_factors_are_not_a_force_field():
    from mount_env.engine import FORCE_FIELDS, force_key

    assert "mount_stiffness_factors" not in FORCE_FIELDS
    engine = dataclasses.replace(ENGINES["i4-car"], mount_stiffness_factors=FACTORS)
    assert force_key(engine) == force_key(ENGINES["i4-car"])


# --- the robust problem -----------------------------------------------------------------------


def test_the_robust_problem_draws_its_tolerances_once_from_its_seed():
    robust, nominal = problems.get("i4-car-robust"), problems.get("i4-car")
    speeds = [e.speed_rad_s for e in nominal.scenarios]
    assert robust.seed == ROBUST_SEED
    assert len(robust.scenarios) == len(speeds) * ROBUST_DRAWS and ROBUST_DRAWS >= 8
    factors = np.array([e.mount_stiffness_factors for e in robust.scenarios])
    assert factors.shape == (len(speeds) * ROBUST_DRAWS, 3, 3)
    assert np.all(np.abs(factors - 1.0) <= ROBUST_TOLERANCE)
    assert np.ptp(factors) > ROBUST_TOLERANCE  # they do spread over the band
    by_speed = factors.reshape(len(speeds), ROBUST_DRAWS, 3, 3)
    assert all(np.array_equal(by_speed[0], d) for d in by_speed)  # common random numbers
    again = problems.suite.i4_car_robust()
    assert again.scenarios == robust.scenarios
    assert [e.speed_rad_s for e in robust.scenarios[::ROBUST_DRAWS]] == speeds


def test_a_robust_scenario_is_the_nominal_problem_with_scaled_stiffness():
    robust, nominal = problems.get("i4-car-robust"), problems.get("i4-car")
    X = robust.random_designs(4, seed=9)
    per = robust.evaluate(X).per_scenario_value
    for s in (0, 5, 13, len(robust.scenarios) - 1):
        scaled = X.copy()
        scaled[:, robust.space.log_scale] *= np.asarray(
            robust.scenarios[s].mount_stiffness_factors
        ).reshape(-1)
        speed = s // ROBUST_DRAWS
        np.testing.assert_array_equal(
            per[:, s], nominal.evaluate(scaled).per_scenario_value[:, speed]
        )


# --- the car problems -------------------------------------------------------------------------


def test_the_car_problems_are_what_the_issue_asks(car):
    assert car.objective == "peak_force" and car.unit == "N"
    assert car.space.stiffness_variables
    assert car.space.n_mounts == (4 if car.name == "v6-60" else 3)
    names = car.constraint_names
    assert any(n.startswith("f1 >=") for n in names) and any(n.startswith("sag") for n in names)
    assert {"E_x >= 0.85", "E_rz >= 0.85"} <= set(names)
    speeds = sorted({e.speed_rad_s for e in car.scenarios})
    assert len(speeds) >= 4 and speeds[-1] / speeds[0] > 5  # idle to high speed
    angles = np.asarray(car.space.upper)[3 * car.space.n_mounts : 6 * car.space.n_mounts]
    assert np.all(angles >= 45.0)
    k_lo = np.asarray(car.space.lower)[car.space.log_scale]
    k_hi = np.asarray(car.space.upper)[car.space.log_scale]
    assert np.all(k_lo <= 1e5) and np.all(k_hi >= 1e6)


def test_the_sag_limit_binds_at_the_best_known(car):
    """The limits mean something: 10 % softer mounts everywhere break the static-sag limit."""
    if car.best_known is None:
        pytest.skip(f"{car.name} has no best known yet")
    x = np.array(car.best_known.design)
    soft = x.copy()
    soft[car.space.log_scale] *= 0.9
    best, softer = car.evaluate(x), car.evaluate(soft)
    sag = [i for i, n in enumerate(car.constraint_names) if n.startswith("sag")]
    assert best.feasible[0]
    assert np.all(softer.constraints[0, sag] > 0.0)


@pytest.mark.parametrize("name", ("paper-admissible", *CAR_PROBLEMS))
def test_the_best_known_is_feasible_rigid_and_mostly_off_its_bounds(name):
    """Issue 12's test of every constrained problem's best known (found by 8 long runs)."""
    car = problems.get(name)
    if car.best_known is None:
        pytest.skip(f"{car.name} has no best known yet")
    x = np.array(car.best_known.design)
    result = car.evaluate(x)
    # recorded on another machine: equal to round-off, not to the bit (tests/tolerances.py)
    assert result.value[0] == pytest.approx(car.best_known.value, rel=RECORDED_RTOL)
    assert result.feasible[0]
    for engine in car.scenarios[:: max(1, len(car.scenarios) // 5)]:
        assert not rigid_body_modes(x, engine, space=car.space).any()
    space = car.space
    periodic = np.zeros(space.dim, dtype=bool)
    periodic[6 * space.n_mounts : 6 * space.n_mounts + space.n_cylinders] = True  # lead angles
    a = space.to_normalized(x)
    at_bound = (np.abs(np.abs(a) - 1.0) <= 2e-3) & ~periodic  # within 0.1 % of the range
    assert at_bound.sum() <= (~periodic).sum() / 3


def test_the_manual_documents_every_car_problem():
    text = (ROOT / "docs" / "problems.md").read_text(encoding="utf-8")
    assert "## The six problems" in text
    section = text.split("## The six problems", 1)[1].split("\n## ", 1)[0]
    for name in ("paper", "paper-admissible", *CAR_PROBLEMS):
        assert f"`{name}`" in section, name
    for word in ("random-design median", "feasible share", "best known", "at bounds"):
        assert word in section.lower(), word
    calibration = ROOT / "results" / "problems" / "calibration.json"
    if calibration.is_file():
        records = json.loads(calibration.read_text(encoding="utf-8"))
        for name in CAR_PROBLEMS:
            median = records[name]["random"]["median_value"]
            assert f"{median:.0f} N" in section, (name, median)


# --- the best-known search ----------------------------------------------------------------------


@pytest.mark.slow  # tests/test_best_known_lib.py runs the same search on tiny problems
def test_best_known_on_a_problem_writes_an_entry_the_problem_reads(tmp_path, capsys):
    from mount_env.problems.suite import _best_known

    out = tmp_path / "best_known.json"
    from mount_env.benchmark import best_known as script

    flags = ["--problem", "i4-car", "--budget", "2000", "--starts", "2", "--workers", "1"]
    flags += ["--gradient-starts", "0"]
    assert script.main([*flags, "--no-progress", "--out", str(out)]) == 0
    entry = json.loads(out.read_text(encoding="utf-8"))["i4-car"]
    assert entry["starts"] == 2 and len(entry["all_starts_value"]) == entry["feasible_starts"]
    assert entry["value"] <= min(entry["all_starts_value"])  # the polish only improves
    best = _best_known("i4-car", out)
    problem = problems.get("i4-car")
    result = problem.evaluate(np.array(best.design))
    assert result.value[0] == pytest.approx(best.value, rel=1e-12) and result.feasible[0]
    assert "--problem i4-car" in best.command
    capsys.readouterr()
    assert script.main([*flags, "--no-progress", "--out", str(out)]) == 0  # resumes
    assert "0 run(s) executed, 2 skipped" in capsys.readouterr().err


def test_best_known_refuses_an_unknown_problem(tmp_path, capsys):
    from mount_env.benchmark import best_known as script

    code = script.main(["--problem", "no-such", "--out", str(tmp_path / "b.json")])
    assert code == 2
    err = capsys.readouterr().err
    assert "--problem 'no-such'" in err and "i4-car" in err


@pytest.mark.parametrize("name", problems.names())
def test_an_empty_batch_gives_empty_results_on_every_problem(name):
    """i3-car, i4-car, i4-car-robust and v6-60 used to raise "engine must be an EngineSpec or a
    non-empty sequence" for zero designs, where paper returned shape (0,)."""
    problem = problems.get(name)
    result = problem.evaluate(np.zeros((0, problem.dim)))
    assert result.value.shape == (0,) and result.penalized.shape == (0,)
    assert result.constraints.shape == (0, problem.n_constraints)
    assert result.per_scenario_value.shape == (0, len(problem.scenarios))
    out = problem(np.zeros((0, problem.dim)))
    values = out.value if problem.constraints else out
    assert np.shape(values) == (0,)
