"""The problem object, its registry and the built-in problems (issue 12)."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from strategies import hostile_arrays
from tolerances import RECORDED_RTOL

import mount_env
import optimizers
from mount_env import PAPER_ENGINE, PAPER_SPACE, DesignSpace, problems
from mount_env.problems import Problem, registry
from mount_env.problems.core import NO_EQUILIBRIUM_G
from mount_env.response import DOFS, modal_energy, natural_frequencies, static_deflection

SUITE = problems.names()


def _designs(problem: Problem, n: int = 24, seed: int = 3) -> np.ndarray:
    return problem.random_designs(n, seed)


@pytest.fixture(params=SUITE)
def problem(request) -> Problem:
    return problems.get(request.param)


# --- the registry ----------------------------------------------------------------------------


def test_available_lists_the_suite_as_a_table():
    catalogue = problems.available()
    assert {"paper", "paper-admissible"} <= set(catalogue)
    info = catalogue["paper"]
    assert (info.dim, info.objective, info.unit, info.scenarios) == (
        22,
        "peak_displacement",
        "µm",
        1,
    )
    assert info.constraints == ()
    table = catalogue.table()
    assert table.splitlines()[0].startswith("| name")
    assert "paper-admissible" in table and "sag <= 25 mm" in table


def test_an_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown problem 'nope'.*paper, paper-admissible"):
        problems.get("nope")


def test_register_refuses_a_taken_name(monkeypatch):
    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))
    with pytest.raises(ValueError, match="'paper' is already registered"):
        problems.register(dataclasses.replace(problems.get("paper")))


def test_register_a_problem_and_a_factory(monkeypatch):
    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))
    monkeypatch.setattr(registry, "_BUILT", dict(registry._BUILT))
    mine = dataclasses.replace(problems.get("paper"), name="mine", best_known=None)
    problems.register(mine)
    assert problems.get("mine") is mine

    @problems.register("built")
    def build() -> Problem:
        return dataclasses.replace(mine, name="built")

    assert problems.get("built").name == "built"


# --- the paper problem is unchanged ----------------------------------------------------------


def test_paper_values_equal_peak_displacement_bit_for_bit():
    paper = problems.get("paper")
    X = _designs(paper, 300)
    result = paper.evaluate(X)
    assert np.array_equal(result.value, mount_env.peak_displacement(X) * 1e6)
    assert np.array_equal(result.penalized, result.value)
    assert result.constraints.shape == (300, 0) and result.feasible.all()


def test_paper_objective_on_the_normalised_box_matches_the_environment():
    import gymnasium as gym

    paper = problems.get("paper")
    env = gym.make("mount_env/EngineMount-v0")
    try:
        env.reset(seed=0)
        a = np.random.default_rng(0).uniform(-1, 1, (16, paper.dim)).astype(np.float32)
        assert np.allclose(paper(a.astype(float)), -env.unwrapped.reward_batch(a), rtol=1e-12)
    finally:
        env.close()


# --- every problem ---------------------------------------------------------------------------


def test_best_known_re_evaluates_to_its_stored_value(problem):
    if problem.best_known is None:
        pytest.skip(f"{problem.name} has no best known yet")
    result = problem.evaluate(np.array(problem.best_known.design))
    # recorded on another machine: equal to round-off, not to the bit (tests/tolerances.py)
    assert result.value[0] == pytest.approx(problem.best_known.value, rel=RECORDED_RTOL)
    assert result.feasible[0]


def test_a_batch_equals_one_at_a_time(problem):
    X = _designs(problem, 7)
    batch = problem.evaluate(X)
    for i, x in enumerate(X):
        one = problem.evaluate(x)
        assert one.value[0] == batch.value[i]
        assert np.array_equal(one.constraints[0], batch.constraints[i])
        assert one.penalized[0] == batch.penalized[i]


def test_constraints_equal_those_computed_from_the_physics_directly(problem):
    if problem.dim == PAPER_SPACE.dim:
        X = np.vstack([_designs(problem, 20), PAPER_SPACE.to_physical(np.zeros(22))[None]])
    else:
        X = _designs(problem, 21)
    result = problem.evaluate(X)
    for s, engine in enumerate(problem.scenarios):
        f = natural_frequencies(X, engine, space=problem.space)
        energy = modal_energy(X, engine, space=problem.space).energy
        statics = static_deflection(X, engine, space=problem.space)
        columns = []
        for c in problem.constraints:
            if isinstance(c, problems.FrequencyBand):
                columns += [(c.f_lo_hz - f[:, 0]) / c.f_lo_hz, (f[:, 5] - c.f_hi_hz) / c.f_hi_hz]
            elif isinstance(c, problems.Decoupling):
                columns += [c.eta - energy[:, DOFS.index(d), :].max(axis=-1) for d in c.dofs]
            elif isinstance(c, problems.StaticDeflection):
                worst = np.where(statics.equilibrium, statics.deflection_m.max(axis=1), np.inf)
                columns.append(np.minimum((worst - c.s_max_m) / c.s_max_m, NO_EQUILIBRIUM_G))
        if columns:
            expected = np.column_stack(columns)
            assert np.allclose(
                result.per_scenario_constraints[:, s, :], expected, rtol=1e-9, atol=1e-12
            )


def test_the_worst_case_is_the_max_of_the_scenarios_one_at_a_time(problem):
    X = _designs(problem, 9)
    result = problem.evaluate(X)
    field = problem.objective_info.field
    per = []
    for engine in problem.scenarios:
        ev = mount_env.evaluate(X, engine, space=problem.space)
        per.append(getattr(ev, field) * problem.scale)
    per = np.column_stack(per)
    assert np.allclose(result.per_scenario_value, per, rtol=1e-12)
    assert np.allclose(result.value, per.max(axis=1), rtol=1e-12)


def test_penalized_equals_value_where_feasible_and_exceeds_it_elsewhere(problem):
    X = _designs(problem, 200)
    result = problem.evaluate(X)
    feasible = result.feasible
    assert np.array_equal(result.penalized[feasible], result.value[feasible])
    assert np.all(result.penalized[~feasible] > result.value[~feasible])
    if problem.constraints:
        assert (~feasible).any()


def test_the_objective_returns_constrained_values_on_constrained_problems(problem):
    a = np.random.default_rng(1).uniform(-1, 1, (5, problem.dim))
    out = problem(a)
    direct = problem.evaluate(problem.space.to_physical(a))
    if problem.constraints:
        assert isinstance(out, optimizers.ConstrainedValues)
        assert np.array_equal(out.constraints, direct.constraints)
        assert np.array_equal(out.penalized, direct.penalized)
    else:
        assert np.array_equal(out, direct.value)


# --- paper-admissible calibration -------------------------------------------------------------


def test_paper_admissible_excludes_the_unconstrained_optimum_and_admits_a_design():
    admissible = problems.get("paper-admissible")
    best = problems.get("paper").best_known
    assert not admissible.evaluate(np.array(best.design)).feasible[0]
    for design in mount_env.PAPER_DESIGNS.values():
        assert not admissible.evaluate(np.asarray(design)).feasible[0]
    run = optimizers.minimize("cmaes", admissible, admissible.dim, budget=3000, seed=0)
    assert run.feasible_found
    design = admissible.space.to_physical(run.best_feasible_x[None])
    assert admissible.evaluate(design).feasible[0]


# --- speed scenarios: one batch ---------------------------------------------------------------


def _two_speeds() -> Problem:
    return Problem(
        name="two-speeds",
        space=PAPER_SPACE,
        scenarios=problems.speed_scenarios(PAPER_ENGINE, [120.0, 159.0, 200.0]),
        objective="peak_force",
        constraints=(problems.frequency_band(0.5, 15.0), problems.decoupling(0.5, ["x", "rz"])),
        penalty_scale=100.0,
    )


def test_a_multi_scenario_problem_is_one_batched_call(monkeypatch):
    problem = _two_speeds()
    from mount_env.problems import core

    calls = []
    real = core.evaluate

    def counting(*args, **kwargs):
        calls.append(len(args[1]))
        return real(*args, **kwargs)

    monkeypatch.setattr(core, "evaluate", counting)
    X = _designs(problem, 5)
    result = problem.evaluate(X)
    assert calls == [15]
    assert result.per_scenario_value.shape == (5, 3)
    assert result.per_scenario_constraints.shape == (5, 3, 4)
    assert problem.unit == "N" and problem.scale == 1.0
    for s, engine in enumerate(problem.scenarios):
        p = mount_env.evaluate(X, engine).peak_force_n
        assert np.allclose(result.per_scenario_value[:, s], p, rtol=1e-12)


# --- bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"scenarios": ()}, "scenarios is empty"),
        (
            {"space": DesignSpace.paper(n_cylinders=3)},
            "n_cylinders=4 but the space has n_cylinders=3",
        ),
        (
            {"scenarios": (PAPER_ENGINE, dataclasses.replace(PAPER_ENGINE, crank_radius_m=0.04))},
            "another crank geometry",
        ),
        ({"objective": "comfort"}, "objective 'comfort' is unknown; allowed: peak_displacement"),
        ({"constraints": ("f < 3",)}, r"constraints\[0\] must be a constraint"),
        ({"constraints": (problems.static_deflection(0.01),)}, "penalty_scale"),
        ({"penalty_scale": -1.0}, "penalty_scale must be a finite number > 0"),
        ({"penalty_weight": 0.0}, "penalty_weight must be a finite number > 0"),
        ({"name": ""}, "Problem.name"),
        ({"space": "paper"}, "space must be a DesignSpace"),
        (
            {"best_known": problems.BestKnown(1.0, (0.0,) * 3, "x")},
            "best_known.design has 3 values",
        ),
    ],
)
def test_inconsistent_parts_are_a_value_error_naming_the_part(change, needle):
    parts = {"name": "bad", "space": PAPER_SPACE, "scenarios": (PAPER_ENGINE,)}
    with pytest.raises(ValueError, match=needle):
        Problem(**{**parts, **change})


@pytest.mark.parametrize(
    ("build", "needle"),
    [
        (lambda: problems.frequency_band(0.0, 10.0), "f_lo_hz must be a finite number > 0"),
        (lambda: problems.frequency_band(10.0, 10.0), "f_lo_hz=10.0 must be < f_hi_hz=10.0"),
        (lambda: problems.frequency_band(12.0, 3.0), "must be < f_hi_hz"),
        (lambda: problems.static_deflection(0.0), "s_max_m must be a finite number > 0"),
        (lambda: problems.static_deflection(float("nan")), "s_max_m"),
        (lambda: problems.decoupling(0.0, ["z"]), "eta must be a finite number > 0"),
        (lambda: problems.decoupling(1.5, ["z"]), r"eta must be in \(0, 1\]"),
        (lambda: problems.decoupling(0.8, ["pitch"]), "unknown dof 'pitch'; allowed: x, y, z"),
        (lambda: problems.decoupling(0.8, []), "at least one"),
        (lambda: problems.speed_scenarios(PAPER_ENGINE, []), "speeds_rad_s is empty"),
    ],
)
def test_bad_constraint_and_scenario_arguments_name_the_parameter(build, needle):
    with pytest.raises(ValueError, match=needle):
        build()


def test_bad_designs_are_refused_with_the_expected_shape():
    with pytest.raises(ValueError, match=r"shape \(B, 22\)"):
        problems.get("paper").evaluate(np.zeros((2, 21)))


# --- third-party problems --------------------------------------------------------------------

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "third_party_problem"


@pytest.fixture
def problem_plugin(monkeypatch):
    """The example package, registered through a (monkeypatched) entry point."""
    monkeypatch.syspath_prepend(str(EXAMPLE / "src"))
    monkeypatch.delitem(sys.modules, "tiny_mount_problem", raising=False)
    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))
    monkeypatch.setattr(registry, "_BUILT", dict(registry._BUILT))
    monkeypatch.setattr(registry, "_LOADED_ENTRY_POINTS", set())
    monkeypatch.setattr(registry, "_BROKEN", {})
    monkeypatch.setattr(registry, "_ENTRY_POINT_NAMES", set())
    points = [
        importlib.metadata.EntryPoint(
            "paper-slow", "tiny_mount_problem:make_problem", registry.ENTRY_POINT_GROUP
        ),
        importlib.metadata.EntryPoint(
            "broken-one", "no_such_module_here:make", registry.ENTRY_POINT_GROUP
        ),
    ]
    monkeypatch.setattr(registry, "_entry_points", lambda: points)


def test_the_example_pyproject_declares_the_entry_point():
    text = (EXAMPLE / "pyproject.toml").read_text()
    assert '[project.entry-points."mount_env.problems"]' in text
    assert 'paper-slow = "tiny_mount_problem:make_problem"' in text


def test_a_plugin_problem_is_listed_and_evaluates_and_a_broken_one_affects_only_itself(
    problem_plugin,
):
    catalogue = problems.available()
    assert catalogue["paper-slow"].scenarios == 2 and not catalogue["paper-slow"].broken
    assert catalogue["broken-one"].status.startswith("broken: ModuleNotFoundError")
    assert not catalogue["paper"].broken
    with pytest.raises(problems.PluginError, match="broken-one"):
        problems.get("broken-one")
    slow = problems.get("paper-slow")
    X = _designs(slow, 4)
    result = slow.evaluate(X)
    assert np.allclose(result.value, result.per_scenario_value.max(axis=1))
    assert np.array_equal(
        problems.get("paper").evaluate(X).value, mount_env.peak_displacement(X) * 1e6
    )


def test_a_plugin_problem_runs_through_compare(problem_plugin, tmp_path, capsys):
    from mount_env.benchmark import RunStore, check_record, comparison

    out = tmp_path / "cmp"
    code = comparison.main(
        [
            "--problem",
            "paper-slow",
            "--optimizers",
            "random,cmaes",
            "--budget",
            "60",
            "--seeds",
            "2",
            "--workers",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0, capsys.readouterr().err
    records = list(RunStore(out / "runs.jsonl").load().values())
    assert len(records) == 4
    slow = problems.get("paper-slow")
    for record in records:
        check_record(record)
        assert record["problem"] == "paper-slow" and record["env_id"] == ""
        if record["feasible_found"]:
            again = slow.evaluate(np.array(record["best_design"]))
            assert again.feasible[0]
            assert again.value[0] == pytest.approx(record["best_value"], rel=1e-12)
    text = (out / "results.md").read_text()
    assert "problem `paper-slow`" in text and "median D (µm)" in text


def test_compare_refuses_an_unknown_problem(tmp_path, capsys):
    from mount_env.benchmark import comparison

    assert comparison.main(["--problem", "nope", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "--problem: unknown problem 'nope'; known problems:" in err and "paper" in err


def test_an_rl_optimiser_runs_on_a_constrained_problem_within_its_budget():
    """PPO trains on the problem's objective (a one-step environment) and reports feasibility."""
    problem = problems.get("paper-admissible")
    run = optimizers.minimize("ppo", problem, problem.dim, budget=40, seed=0)
    assert run.evaluations == 40
    if run.feasible_found:
        design = problem.space.to_physical(run.best_feasible_x[None])
        assert problem.evaluate(design).value[0] == pytest.approx(run.best_feasible_value)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (np.zeros((2, 22)) + 1j, "complex"),
        (np.full(22, np.nan), "finite"),
        (np.zeros(23), r"shape \(B, 22\)"),
        (np.array(["a"] * 22), "string"),
    ],
)
def test_problem_evaluate_refuses_what_the_physics_refuses(bad, match):
    with pytest.raises(ValueError, match=match) as info:
        problems.get("paper").evaluate(bad)
    assert "problem 'paper': designs" in str(info.value)


@settings(max_examples=60, deadline=None)
@given(bad=hostile_arrays((22,)))
def test_the_objective_refuses_what_evaluate_refuses(bad):
    """problem(X) used np.asarray(X, dtype=float): it read "0.1" as 0.1, True as 1.0 and dropped
    an imaginary part (ComplexWarning) where problem.evaluate refused all three."""
    paper = problems.get("paper")
    with pytest.raises(ValueError):
        paper.evaluate(bad)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ComplexWarning would be a silent cast
        with pytest.raises(ValueError, match=r"problem 'paper': normalised designs X"):
            paper(bad)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda x: np.array([str(v) for v in x]), "strings"),
        (lambda x: np.ones(x.shape, dtype=bool), "booleans"),
        (lambda x: x + 0j, "complex"),
        (lambda x: np.where(np.arange(x.size) == 3, np.nan, x), r"entry \[3\] is nan"),
    ],
)
def test_the_objective_names_x_and_what_is_wrong(make, needle):
    paper = problems.get("paper")
    with pytest.raises(ValueError, match=rf"normalised designs X .*{needle}"):
        paper(make(np.zeros(paper.dim)))
