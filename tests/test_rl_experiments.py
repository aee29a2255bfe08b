"""The RL research experiments (issue 14) end to end at a tiny budget, and their pieces.

Every reported value must be the problem's value of the reported design; a rerun must skip the
finished runs and load the trained policies; a torn store line must be redone, and give the same
result (the runs are seeded).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from provenance_check import assert_record, assert_section
from tolerances import RECORDED_RTOL

import optimizers
from mount_env import problems
from mount_env.benchmark import amortized as A
from mount_env.benchmark import refinement as R

TINY_AMORTIZED: dict[str, Any] = {
    "algorithms": ("ppo", "sac"),
    "train_steps": {"ppo": 128, "sac": 48},
    "algorithm_options": {
        "ppo": {"n_steps": 32, "batch_size": 32, "n_epochs": 1, "net_arch": (16,)},
        "sac": {"learning_starts": 16, "batch_size": 16, "net_arch": (16,)},
    },
    "n_envs": 2,
    "test_seeds": (10_000_000, 10_000_001),
    "budgets": (1, 10),
    "baseline_seeds": (0, 1),
    "progress": False,
}

TINY_REFINEMENT: dict[str, Any] = {
    "steps": 3,
    "train_steps": {"ppo": 96},
    "algorithm_options": {"ppo": {"n_steps": 16, "batch_size": 32, "n_epochs": 1}},
    "n_envs": 2,
    "test_seeds": (20_000_000, 20_000_001),
    "budget_multiples": (1, 3),
    "baseline_seeds": (0, 1),
    "progress": False,
}


def _close(a: float, b: float) -> bool:
    """A committed value (computed on another machine) against its re-evaluation here: equal to
    round-off (tests/tolerances.py); the absolute floor is for a value that is zero."""
    return math.isclose(a, b, rel_tol=RECORDED_RTOL, abs_tol=1e-9)


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def _check_design_entries(results: dict[str, Any], problem_of) -> None:
    """Every entry of ``designs`` re-evaluates to its value, penalised value and feasibility."""
    assert results["designs"]
    for entry in results["designs"]:
        ev = problem_of(entry).evaluate(np.asarray(entry["design"], dtype=float))
        assert _close(float(ev.value[0]), entry["value"]), entry
        assert _close(float(ev.penalized[0]), entry["penalized"]), entry
        assert bool(ev.feasible[0]) == entry["feasible"]


def _cells(node: Any) -> list[dict[str, Any]]:
    """Every reported value (a dict with a design index) in a results subtree."""
    if isinstance(node, dict):
        found = [node] if "design_index" in node else []
        return found + [c for v in node.values() for c in _cells(v)]
    if isinstance(node, list):
        return [c for v in node for c in _cells(v)]
    return []


def _check_cells(results: dict[str, Any], rows: str, instance: str) -> None:
    """Each reported value is its design's, and that design belongs to the row's instance."""
    designs = results["designs"]
    for row in results[rows]:
        cells = _cells(row)
        assert cells
        for cell in cells:
            entry = designs[cell["design_index"]]
            assert entry[instance] == row[instance]
            assert entry["value"] == cell["value"]
            assert entry["penalized"] == cell["penalized"]
            assert entry["feasible"] == cell["feasible"]


# --- amortised design ----------------------------------------------------------------------------


@pytest.mark.parametrize("members", [("i4-car",), ("i4-car", "i3-car")])
def test_held_out_problem_is_the_environment_reward(members: tuple[str, ...]) -> None:
    settings = A.AmortizedSettings(problems=members, out=Path("unused"))
    env = gym.make(A.ENV_ID, **settings.env_kwargs)
    rng = np.random.default_rng(3)
    for seed in (10_000_000, 10_000_001, 10_000_002, 10_000_005):
        held = A.held_out(settings, seed)
        assert held.problem.name.endswith(f"@{seed}")
        assert held.problem.best_known is None
        obs, _ = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, held.observation)
        action = rng.uniform(-1.2, 1.2, env.action_space.shape).astype(np.float32)
        _, reward, *_, info = env.step(action)
        problem = A.held_out_problem(settings, seed)
        ev = problem.evaluate(held.design_of(action))
        assert _close(reward, -float(ev.penalized[0]))
        assert _close(info["value"], float(ev.value[0]))
    if members == ("i4-car",):  # the engines really vary: one design, two values
        design = held.problem.random_designs(1, 0)
        a = A.held_out_problem(settings, 10_000_000).evaluate(design)
        b = A.held_out_problem(settings, 10_000_001).evaluate(design)
        assert a.value[0] != b.value[0]


def _run_quiet(fn, settings) -> dict[str, Any]:
    with contextlib.redirect_stderr(io.StringIO()):
        return fn(settings)


def test_amortized_end_to_end(tmp_path: Path) -> None:
    settings = A.AmortizedSettings(out=tmp_path / "am", **TINY_AMORTIZED)
    results = _run_quiet(A.run, settings)
    out = settings.out
    for name in ("results.md", "results.json", "value_vs_budget.png", "runs.jsonl"):
        assert (out / name).is_file(), name
    paths = A.policy_paths(settings)
    for algo in ("ppo", "sac"):
        assert paths[algo].is_file()
        meta = json.loads(paths[algo].with_suffix(".json").read_text())
        assert meta["evaluations"] >= TINY_AMORTIZED["train_steps"][algo]
    saved = json.loads((out / "results.json").read_text())
    assert len(saved["engines"]) == 2
    assert_record(saved["provenance"])
    assert_section((out / "results.md").read_text())
    problem_of = {s: A.held_out_problem(settings, s) for s in settings.test_seeds}
    _check_design_entries(saved, lambda entry: problem_of[entry["engine_seed"]])
    _check_cells(saved, "engines", "engine_seed")
    for row in saved["engines"]:
        feasible = [c["value"] for c in _cells(row) if c["feasible"]]
        assert row["best_known"] == (min(feasible) if feasible else None)
        # one baseline cell per budget, the value at the larger budget no worse
        for optimizer in settings.baselines:
            cells = row["baselines"][optimizer]
            assert [c["budget"] for c in cells] == list(settings.budgets)
            keys = [A.rank_key(c) for c in cells]
            assert keys == sorted(keys, reverse=True)
    # the zero-shot design is the saved policy's deterministic action on the engine's observation
    from stable_baselines3 import PPO

    model = PPO.load(paths["ppo"], device="cpu")
    env = gym.make(A.ENV_ID, **settings.env_kwargs)
    for row in saved["engines"]:
        obs, _ = env.reset(seed=row["engine_seed"])
        action, _ = model.predict(obs, deterministic=True)
        _, reward, *_, info = env.step(action)
        assert _close(info["value"], row["policies"]["ppo"]["value"])
        assert _close(-reward, row["policies"]["ppo"]["penalized"])
    assert len(_lines(out / "runs.jsonl")) == 2 * 2 * 2  # engines × baselines × seeds
    assert results["summary"]["ppo"]["training_evaluations"] >= 128
    # no amortisation is claimed for a policy with an infeasible design (issue 21)
    report = (out / "results.md").read_text()
    for name, summary in results["summary"].items():
        [line] = [x for x in report.splitlines() if x.startswith(f"| {name} |")]
        if summary["feasible_share"] < 1 and math.isfinite(summary["amortisation"]):
            assert "no claim (infeasible designs)" in line, line
        if summary["feasible_share"] == 1:
            assert "no claim" not in line, line

    # a rerun loads the policies and skips every stored run: same store, same results
    store_before = (out / "runs.jsonl").read_bytes()
    zip_mtime = paths["ppo"].stat().st_mtime_ns
    json_before = (out / "results.json").read_text()
    _run_quiet(A.run, settings)
    assert (out / "runs.jsonl").read_bytes() == store_before
    assert paths["ppo"].stat().st_mtime_ns == zip_mtime
    assert (out / "results.json").read_text() == json_before

    # a torn last line is set aside and its run redone, to the same record
    lines = _lines(out / "runs.jsonl")
    (out / "runs.jsonl").write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:40])
    _run_quiet(A.run, settings)
    assert len(_lines(out / "runs.jsonl")) == len(lines)
    assert (out / "results.json").read_text() == json_before
    redone = json.loads(_lines(out / "runs.jsonl")[-1])
    assert redone["at_budgets"] == json.loads(lines[-1])["at_budgets"]


def test_amortized_retrains_when_the_training_settings_change(tmp_path: Path) -> None:
    folder = tmp_path / "policies"
    settings = A.AmortizedSettings(out=tmp_path, **TINY_AMORTIZED)
    from mount_env.sb3 import make_vec_env

    def make() -> Any:
        return make_vec_env(A.ENV_ID, 2, seed=0, **settings.env_kwargs)

    options = settings.algorithm_options["ppo"]
    first = A.train_or_load(folder, "ppo", {"a": 1}, make, 64, 0, options)
    again = A.train_or_load(folder, "ppo", {"a": 1}, make, 64, 0, options)
    other = A.train_or_load(folder, "ppo", {"a": 2}, make, 64, 0, options)
    assert not first.loaded and again.loaded and not other.loaded
    # another identity, or other steps or seed, is saved beside it: the first is still there
    shorter = A.train_or_load(folder, "ppo", {"a": 1}, make, 32, 0, options)
    assert not shorter.loaded and len({first.path, other.path, shorter.path}) == 3
    assert A.train_or_load(folder, "ppo", {"a": 1}, make, 64, 0, options).loaded
    obs = np.zeros(8, dtype=np.float32)
    np.testing.assert_array_equal(A.predict(first, obs), A.predict(again, obs))


def _sb3_untrained(algorithm: str, settings: Any, env_id: str = A.ENV_ID) -> Any:
    """The model training starts from, built here straight from SB3 (not through the module's
    builder): the settings' vector environment, seed and options."""
    from stable_baselines3 import PPO, SAC

    from mount_env.benchmark._policy_experiments import _log_reward
    from mount_env.sb3 import make_vec_env

    options = dict(settings.algorithm_options[algorithm])
    net_arch = list(options.pop("net_arch"))
    if algorithm == "sac":
        options["buffer_size"] = settings.train_steps["sac"]
        options["learning_starts"] = min(options["learning_starts"], settings.train_steps["sac"])
    venv = make_vec_env(env_id, settings.n_envs, seed=settings.train_seed, **settings.env_kwargs)
    cls = {"ppo": PPO, "sac": SAC}[algorithm]
    return cls(
        "MlpPolicy",
        _log_reward(venv),
        seed=settings.train_seed,
        device="cpu",
        verbose=0,
        policy_kwargs={"net_arch": net_arch},
        **options,
    )


def test_amortized_one_evaluation_baselines(tmp_path: Path) -> None:
    """Each one-evaluation row is what its definition says, computed here another way: the
    centre is the environment's step with action 0, the nominal design is i4-car's best known
    on the engine, random @1 the median random run's first cell, the untrained policy a freshly
    built SB3 model's action; building the untrained models leaves the random states alone."""
    import random

    import torch

    settings = A.AmortizedSettings(out=tmp_path / "am", **TINY_AMORTIZED)
    legacy = np.random.get_state  # the global state is what must be kept
    states = (random.getstate(), legacy()[1].copy(), torch.get_rng_state().clone())
    A.untrained_policies(settings)
    assert random.getstate() == states[0]
    np.testing.assert_array_equal(legacy()[1], states[1])
    assert torch.equal(torch.get_rng_state(), states[2])
    results = _run_quiet(A.run, settings)
    saved = json.loads((settings.out / "results.json").read_text())
    env = gym.make(A.ENV_ID, **settings.env_kwargs)
    nominal = np.asarray(problems.get("i4-car").best_known.design)
    models = {a: _sb3_untrained(a, settings) for a in settings.algorithms}
    for row in saved["engines"]:
        one = row["one_evaluation"]
        assert list(one) == [
            "centre",
            "nominal design",
            "random @1",
            "ppo untrained",
            "sac untrained",
        ]
        obs, _ = env.reset(seed=row["engine_seed"])
        _, reward, *_, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert _close(info["value"], one["centre"]["value"])
        assert _close(-reward, one["centre"]["penalized"])
        ev = A.held_out_problem(settings, row["engine_seed"]).evaluate(nominal[None, :])
        assert _close(float(ev.value[0]), one["nominal design"]["value"])
        assert bool(ev.feasible[0]) == one["nominal design"]["feasible"]
        first = row["baselines"]["random"][0]
        assert first["budget"] == 1 and one["random @1"] == first
        for algorithm, model in models.items():
            action, _ = model.predict(obs, deterministic=True)
            env.reset(seed=row["engine_seed"])
            _, reward, *_, info = env.step(action)
            # float32 networks on another thread count: an action's last bits may differ
            cell = one[f"{algorithm} untrained"]
            assert math.isclose(info["value"], cell["value"], rel_tol=A.POLICY_RTOL)
            assert math.isclose(-reward, cell["penalized"], rel_tol=A.POLICY_RTOL)
        if one["nominal design"]["feasible"]:  # it counts for the best known
            assert row["best_known"] <= one["nominal design"]["value"]
    summary = saved["one_evaluation"]
    for name, entry in summary.items():
        gaps = [
            math.inf
            if r["one_evaluation"][name]["gap"] is None
            else r["one_evaluation"][name]["gap"]
            for r in saved["engines"]
        ]
        median = A.quantile(gaps, 0.5)
        assert entry["median_gap"] == ("inf" if math.isinf(median) else median)
    assert saved["fixed_design_gap"] == summary["nominal design"]["median_gap"]

    def order(entry: dict[str, Any]) -> tuple[float, float]:
        return tuple(
            math.inf if entry[k] == "inf" else entry[k] for k in ("median_gap", "median_ratio")
        )

    best = saved["best_one_evaluation"]
    assert order(summary[best]) == min(order(e) for e in summary.values())
    assert f"Best one-evaluation baseline: {best}" in results["table"]
    assert "Fixed-design gap" in results["table"]

    # --verify re-predicts the untrained policies; a changed untrained value is caught
    agrees, text = A.verify(settings.out)
    assert agrees, text
    assert text.count("untrained (built as training builds it)") == 2 * len(saved["engines"])
    saved["engines"][0]["one_evaluation"]["sac untrained"]["value"] *= 1.01
    (settings.out / "results.json").write_text(json.dumps(saved))
    agrees, text = A.verify(settings.out)
    assert not agrees and text.count("| DIFFERS |") == 1 and "sac untrained" in text


def test_amortized_rerender_of_an_old_result_gives_a_fresh_run_s_numbers(tmp_path: Path) -> None:
    """A result made before the one-evaluation baselines (their cells and summaries removed, the
    best known of the searches alone) re-rendered from results.json: the same rows, best known
    and summaries as a fresh run, no training, no baseline run."""
    settings = A.AmortizedSettings(out=tmp_path / "am", **TINY_AMORTIZED)
    _run_quiet(A.run, settings)
    fresh = json.loads((settings.out / "results.json").read_text())
    old = json.loads(json.dumps(fresh))
    for key in ("one_evaluation", "fixed_design_gap", "best_one_evaluation"):
        del old[key]
    del old["policies_beat_best_one_evaluation"], old["nominal_is_best_known"]
    for row in old["engines"]:
        del row["one_evaluation"]
        cells = list(row["policies"].values()) + [c for cs in row["baselines"].values() for c in cs]
        feasible = [c["value"] for c in cells if c["feasible"]]
        row["best_known"] = min(feasible) if feasible else None  # two seeds: the median is the best
    (settings.out / "results.json").write_text(json.dumps(old))
    (settings.out / "runs.jsonl").unlink()  # no baseline may run: there is no store
    text = A.rerender(settings.out)
    assert not (settings.out / "runs.jsonl").exists()
    again = json.loads((settings.out / "results.json").read_text())
    assert again["provenance"]["rendered"]["what"] == A.RERENDERED
    keys = ("one_evaluation", "fixed_design_gap", "best_one_evaluation", "nominal_is_best_known")
    for key in (*keys, "summary", "curves", "spread"):
        assert again[key] == fresh[key], key
    for a, b in zip(again["engines"], fresh["engines"], strict=True):
        assert a["best_known"] == b["best_known"]
        for name, cell in b["one_evaluation"].items():
            mine = a["one_evaluation"][name]
            assert (
                again["designs"][mine["design_index"]]["design"]
                == (fresh["designs"][cell["design_index"]]["design"])
            )
            assert {k: v for k, v in mine.items() if k != "design_index"} == {
                k: v for k, v in cell.items() if k != "design_index"
            }
    assert "Best one-evaluation baseline" in text
    with pytest.raises(ValueError, match="already"):
        A.rerender(settings.out)


# --- sequential refinement -----------------------------------------------------------------------


def test_refinement_end_to_end(tmp_path: Path) -> None:
    settings = R.RefinementSettings(out=tmp_path / "ref", **TINY_REFINEMENT)
    _run_quiet(R.run, settings)
    out = settings.out
    for name in ("results.md", "results.json", "value_vs_budget.png", "runs.jsonl"):
        assert (out / name).is_file(), name
    policy = R.policy_paths(settings)["ppo"]
    assert policy.is_file()
    assert sorted((out / "policies").iterdir()) == sorted([policy, policy.with_suffix(".json")])
    saved = json.loads((out / "results.json").read_text())
    assert_record(saved["provenance"])
    assert_section((out / "results.md").read_text())
    problem = problems.get(settings.problem)
    _check_design_entries(saved, lambda entry: problem)
    _check_cells(saved, "starts", "start_seed")
    assert saved["settings"]["budgets"] == [3, 9]
    # cmaes: one run per seed; powell is deterministic: one run
    assert len(_lines(out / "runs.jsonl")) == 2 * (2 + 1)
    for line in _lines(out / "runs.jsonl"):
        record = json.loads(line)
        assert record["evaluations"] <= 9
    env = gym.make(R.ENV_ID, **settings.env_kwargs)
    from stable_baselines3 import PPO

    model = PPO.load(policy, device="cpu")
    for row in saved["starts"]:
        obs, info = env.reset(seed=row["start_seed"])
        assert saved["designs"][row["start"]["design_index"]]["design"] == info["design"].tolist()
        for _ in range(settings.steps):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, _, truncated, info = env.step(action)
        assert truncated
        assert _close(info["value"], row["policies"]["ppo"]["final"]["value"])
        # the baselines know the start for free: never worse than it
        for cells in row["baselines"].values():
            assert all(A.rank_key(c) <= A.rank_key(row["start"]) for c in cells)

    store_before = (out / "runs.jsonl").read_bytes()
    zip_mtime = policy.stat().st_mtime_ns
    json_before = (out / "results.json").read_text()
    _run_quiet(R.run, settings)
    assert (out / "runs.jsonl").read_bytes() == store_before
    assert policy.stat().st_mtime_ns == zip_mtime
    assert (out / "results.json").read_text() == json_before


def test_refinement_baselines_at_the_policy_s_budget(tmp_path: Path) -> None:
    """The centre and the nominal design are the problem's evaluations of the normalised 0 and
    of its best-known design; the untrained policy's episode is a freshly built SB3 model's K
    steps in the environment; --verify re-runs it; --rerender of a result without them gives the
    same numbers, and no other number changes."""
    settings = R.RefinementSettings(out=tmp_path / "ref", **TINY_REFINEMENT)
    _run_quiet(R.run, settings)
    out = settings.out
    saved = json.loads((out / "results.json").read_text())
    problem = problems.get(settings.problem)
    centre = problem.evaluate(problem.space.to_physical(np.zeros((1, problem.dim))))
    nominal = problem.evaluate(np.asarray(problem.best_known.design)[None, :])
    model = _sb3_untrained("ppo", settings, R.ENV_ID)
    env = gym.make(R.ENV_ID, **settings.env_kwargs)
    for row in saved["starts"]:
        assert _close(row["references"]["centre"]["value"], float(centre.value[0]))
        assert row["references"]["centre"]["feasible"] == bool(centre.feasible[0])
        assert _close(row["references"]["nominal design"]["value"], float(nominal.value[0]))
        obs, _ = env.reset(seed=row["start_seed"])
        for _ in range(settings.steps):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, _, _, info = env.step(action)
        # float32 networks on another thread count: the last bits of an action may differ
        cell = row["untrained"]["ppo"]["final"]
        assert math.isclose(info["value"], cell["value"], rel_tol=R.POLICY_RTOL)
    _check_cells(saved, "starts", "start_seed")
    stats = {
        "start": saved["start"],
        **saved["references"],
        "ppo untrained": saved["untrained"]["ppo"],
    }
    best = saved["best_reference"]
    assert all(
        A.rank_key(stats[best]["median_run"]) <= A.rank_key(s["median_run"]) for s in stats.values()
    )
    assert f"Best of them: {best}" in (out / "results.md").read_text()
    agrees, text = R.verify(out)
    assert agrees and text.count("ppo untrained final") == len(saved["starts"]), text

    old = json.loads(json.dumps(saved))
    for key in ("references", "untrained", "best_reference", "policies_beat_best_reference"):
        del old[key]
    for row in old["starts"]:
        del row["references"], row["untrained"]
    old["designs"] = old["designs"][
        : min(c["design_index"] for r in saved["starts"] for c in r["references"].values())
    ]
    (out / "results.json").write_text(json.dumps(old))
    (out / "runs.jsonl").unlink()  # no baseline may run: there is no store
    R.rerender(out)
    again = json.loads((out / "results.json").read_text())
    assert not (out / "runs.jsonl").exists()
    for key in (
        "references",
        "untrained",
        "best_reference",
        "summary",
        "curves",
        "start",
        "starts",
    ):
        assert again[key] == saved[key], key
    assert again["designs"] == saved["designs"]
    with pytest.raises(ValueError, match="already"):
        R.rerender(out)


def test_cmaes_starts_at_the_start_design() -> None:
    problem = problems.get("i4-car")
    x0 = np.random.default_rng(1).uniform(-0.9, 0.9, problem.dim)
    recorder = A.Recorder(problem, offset=x0)
    optimizers.minimize("cmaes", recorder, problem.dim, 24, seed=0, x0="zero", sigma0=0.01)
    points, *_ = recorder.arrays()
    assert len(points) == 24
    assert np.abs(points - x0).max() < 0.1  # a step size of 0.01 around the start


def test_local_search_spends_its_budget_and_gets_the_start_free() -> None:
    problem = problems.get("i4-car")
    x0 = np.random.default_rng(2).uniform(-1, 1, problem.dim)
    recorder = R.run_local_search(problem, x0, 7, {"method": "Powell"})
    points, *_ = recorder.arrays()
    assert recorder.count == 7
    assert not any(np.array_equal(p, x0) for p in points)


# --- the order of designs, medians, quantiles ----------------------------------------------------


def _entry(feasible: bool, value: float, penalized: float | None = None) -> dict[str, Any]:
    return {
        "feasible": feasible,
        "value": value,
        "penalized": value if penalized is None else penalized,
    }


def test_median_run_and_break_even_by_hand() -> None:
    a, b, c = _entry(True, 5.0), _entry(False, 1.0, 9.0), _entry(True, 7.0)
    assert A.median_run([a, b, c]) is c  # order: 5, 7, then the infeasible one
    assert A.median_run([b, a]) is a  # even count: the lower middle one
    assert A.median_run([b]) is b
    policy = _entry(True, 6.0)
    by_budget = [
        {"budget": 1, **_entry(False, 3.0, 8.0)},
        {"budget": 10, **_entry(True, 6.5)},
        {"budget": 30, **_entry(True, 6.0)},
    ]
    assert A.break_even(policy, by_budget) == 30
    assert A.break_even(_entry(False, 1.0, 9.0), by_budget) == 1
    assert A.break_even(_entry(True, 1.0), by_budget) is None
    assert A.amortisation(1000, 101.0, 1) == 10.0
    assert A.amortisation(1000, 10.0, 10) == math.inf


@given(st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=12), st.floats(0.0, 1.0))
def test_quantile_matches_numpy_on_finite_values(values: list[float], q: float) -> None:
    assert math.isclose(A.quantile(values, q), float(np.percentile(values, 100 * q)), abs_tol=1e-9)


def test_quantile_with_infinities() -> None:
    assert A.quantile([1.0, 2.0, math.inf], 0.5) == 2.0
    assert A.quantile([1.0, 2.0, math.inf], 0.75) == math.inf
    assert A.quantile([1.0, math.inf, math.inf, math.inf], 0.5) == math.inf
    assert A.quantile([1.0, 3.0, math.inf, math.inf], 0.25) == 2.5  # 1 + (3 - 1) · 0.75


@given(
    st.lists(
        st.tuples(st.booleans(), st.floats(1.0, 100.0), st.floats(0.0, 50.0)),
        min_size=1,
        max_size=15,
    ),
    st.lists(st.integers(1, 20), min_size=1, max_size=4, unique=True),
    st.one_of(st.none(), st.tuples(st.booleans(), st.floats(1.0, 100.0))),
)
def test_best_at_budgets_is_the_best_prefix_entry(rows, budgets, prior) -> None:
    problem = problems.get("paper")
    budgets = sorted(budgets)
    feasible = np.array([r[0] for r in rows])
    values = np.array([r[1] for r in rows])
    penalized = values + np.where(feasible, 0.0, np.array([r[2] for r in rows]) + 1e-3)
    points = np.linspace(-1, 1, len(rows))[:, None] * np.ones(problem.dim)
    prior_entry = None
    if prior is not None:
        prior_entry = {
            **_entry(prior[0], prior[1], prior[1] + (0 if prior[0] else 5)),
            "design": list(problem.space.to_physical(np.zeros((1, problem.dim)))[0]),
        }
    got = A.best_at_budgets(problem, points, values, penalized, feasible, budgets, prior_entry)
    for entry, budget in zip(got, budgets, strict=True):
        candidates = [
            (
                A.rank_key(
                    {"feasible": bool(feasible[i]), "value": values[i], "penalized": penalized[i]}
                ),
                i + 1,
            )
            for i in range(min(budget, len(rows)))
        ]
        if prior_entry is not None:
            candidates.append((A.rank_key(prior_entry), 0))
        best_key = min(k for k, _ in candidates)
        assert A.rank_key(entry) == best_key
        assert entry["budget"] == budget
        if entry["evaluation"]:
            i = entry["evaluation"] - 1
            assert entry["design"] == problem.space.to_physical(points[i][None])[0].tolist()


# --- settings and flags --------------------------------------------------------------------------


def test_held_out_seeds_must_be_disjoint_from_training() -> None:
    with pytest.raises(ValueError, match=r"test_seeds .*overlap the training seeds"):
        A.AmortizedSettings(train_seed=10_000_000 - 3, n_envs=4)
    A.AmortizedSettings(train_seed=10_000_000 - 3, n_envs=3)  # 9_999_997 … 9_999_999: fine
    with pytest.raises(ValueError, match=r"test_seeds .*overlap the training seeds"):
        R.RefinementSettings(train_seed=20_000_019, n_envs=1)
    with pytest.raises(ValueError, match="test_seeds must not repeat"):
        A.AmortizedSettings(test_seeds=(10_000_000, 10_000_000))


@pytest.mark.parametrize(
    ("cls", "field", "value", "needle"),
    [
        (A.AmortizedSettings, "problems", ("nope",), "problems: unknown 'nope'"),
        (A.AmortizedSettings, "algorithms", ("dqn",), "algorithms: unknown 'dqn'"),
        (A.AmortizedSettings, "train_steps", {"ppo": 0, "sac": 1}, "train_steps['ppo']"),
        (A.AmortizedSettings, "algorithm_options", {"ppo": {"lr": 1}}, "unknown option 'lr'"),
        (A.AmortizedSettings, "n_envs", 0, "n_envs must be"),
        (A.AmortizedSettings, "budgets", (10, 1), "budgets must be increasing"),
        (A.AmortizedSettings, "budgets", (), "budgets must not be empty"),
        (A.AmortizedSettings, "baselines", ("de",), "baselines: unknown 'de'"),
        (A.AmortizedSettings, "baseline_seeds", (-1,), "baseline_seeds must hold"),
        (A.AmortizedSettings, "reward", "exp", "reward must be one of"),
        (R.RefinementSettings, "steps", 0, "steps must be"),
        (R.RefinementSettings, "max_step", 2.5, "max_step must be"),
        (R.RefinementSettings, "problem", "nope", "problem: unknown 'nope'"),
        (R.RefinementSettings, "cmaes_sigma0", 0.0, "cmaes_sigma0 must be"),
        (R.RefinementSettings, "budget_multiples", (5, 1), "budget_multiples must be increasing"),
        (R.RefinementSettings, "baselines", ("random",), "baselines: unknown 'random'"),
    ],
)
def test_bad_settings_name_the_field(cls, field: str, value: Any, needle: str) -> None:
    with pytest.raises(ValueError) as error:
        cls(**{field: value})
    assert needle in str(error.value)


@pytest.mark.parametrize(
    ("main", "argv", "needle"),
    [
        (A.main, ["--test-engines", "0"], "--test-engines"),
        (A.main, ["--budgets", "10,1"], "--budgets must be increasing"),
        (A.main, ["--budgets", "1,x"], "--budgets"),
        (A.main, ["--train-steps", "ppo"], "--train-steps"),
        (A.main, ["--n-envs", "0"], "--n-envs must be"),
        (A.main, ["--problems", "nope"], "--problems: unknown 'nope'"),
        (R.main, ["--max-step", "3"], "--max-step must be"),
        (R.main, ["--budget-multiples", "0"], "--budget-multiples"),
        (R.main, ["--test-starts", "0"], "--test-starts"),
        (R.main, ["--train-steps", "ppo=10,ppo=20"], "--train-steps: 'ppo' given twice"),
        (A.main, ["--train-steps", "ppo=10,sac=5,ppo=20"], "--train-steps: 'ppo' given twice"),
        (R.main, ["--out", "results/refinement"], "pass --update"),
        (A.main, ["--out", "results/amortized"], "pass --update"),
    ],
)
def test_scripts_exit_2_naming_the_flag(main, argv: list[str], needle: str) -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main([*argv, "--no-progress"])
    assert code == 2
    text = err.getvalue()
    assert needle in text, text
    assert text.count("\n") == 1 and "Traceback" not in text


@pytest.mark.parametrize("script", ["amortized", "refinement"])
def test_an_empty_out_flag_exits_2_before_anything_is_written(
    script, tmp_path, monkeypatch, capsys
):
    """``--out ""`` would be the current folder: it is refused, and nothing lands there."""
    import importlib

    monkeypatch.chdir(tmp_path)
    module = importlib.import_module(f"mount_env.benchmark.{script}")
    with pytest.raises(SystemExit) as stop:
        module.main(["--out", "", "--no-progress"])
    assert stop.value.code == 2
    assert "--out" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# results/amortized* are family studies of rl_baselines.py since issue 21 (test_rl_baselines
# checks their networks and designs); refinement's committed result is this module's
@pytest.mark.parametrize("folder", ["refinement"])
def test_a_rerun_with_the_committed_settings_finds_the_committed_policies(folder: str) -> None:
    """The committed policies are named by their identity: a rerun of the committed command
    (its settings, read back from results.json) loads them instead of training again."""
    root = Path(__file__).resolve().parents[1] / "results" / folder
    if not (root / "results.json").is_file():
        pytest.skip(f"results/{folder} is not committed")
    saved = json.loads((root / "results.json").read_text(encoding="utf-8"))["settings"]
    if folder == "refinement":
        settings: Any = R.RefinementSettings(
            problem=saved["problem"],
            steps=saved["steps"],
            max_step=saved["max_step"],
            train_steps=saved["train_steps"],
            algorithm_options=saved["algorithm_options"],
            n_envs=saved["n_envs"],
            train_seed=saved["train_seed"],
            reward=saved["reward"],
            out=root,
        )
        paths = R.policy_paths(settings)
    else:
        settings = A.AmortizedSettings(
            problems=tuple(saved["problems"]),
            algorithms=tuple(saved["algorithms"]),
            train_steps=saved["train_steps"],
            algorithm_options=saved["algorithm_options"],
            n_envs=saved["n_envs"],
            train_seed=saved["train_seed"],
            reward=saved["reward"],
            out=root,
        )
        paths = A.policy_paths(settings)
    for algorithm, path in paths.items():
        assert path.is_file(), f"{algorithm}: {path} missing"
        meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
        assert meta["identity"]["train_steps"] == saved["train_steps"][algorithm]
    assert sorted(p.name for p in (root / "policies").iterdir()) == sorted(
        name for p in paths.values() for name in (p.name, p.with_suffix(".json").name)
    )


def test_the_committed_results_re_evaluate():
    """Every design reported in results/refinement is the problem's value of that design
    (results/amortized* are rl_baselines.py's, re-checked by its --verify in
    test_rl_baselines)."""
    refinement = Path(__file__).resolve().parents[1] / "results" / "refinement" / "results.json"
    if not refinement.is_file():
        pytest.skip("the experiment's result is not committed")
    refined = json.loads(refinement.read_text(encoding="utf-8"))
    problem = problems.get(refined["problem"])
    _check_design_entries(refined, lambda entry: problem)


@given(
    st.floats(1.0, 1e6) | st.just(math.inf),
    st.booleans(),
    st.booleans(),
)
def test_amortisation_is_claimed_only_for_feasible_policies(value, upper, feasible) -> None:
    from mount_env.benchmark._policy_experiments import amortisation_text

    text = amortisation_text(value, upper, "engines", all_feasible=feasible)
    if math.isinf(value):
        assert text == "never"  # a negative statement holds for any policy
    elif not feasible:
        assert text == "no claim (infeasible designs)"
    else:
        assert text == ("< " if upper else "") + f"{value:.0f} engines"


@given(
    st.lists(
        st.tuples(st.sampled_from(["ppo", "sac", "td3"]), st.integers(1, 10**6)),
        min_size=1,
        max_size=5,
    )
)
def test_train_steps_take_each_algorithm_once(items: list[tuple[str, int]]) -> None:
    """``ppo=10,ppo=20`` must not silently keep the last value (issue 18): a repeated name is
    refused, naming it; distinct names parse to exactly what was written."""
    from mount_env.benchmark._policy_experiments import parse_mapping

    text = ",".join(f"{name}={steps}" for name, steps in items)
    names = [name for name, _ in items]
    repeated = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if repeated is None:
        assert parse_mapping(text, "--train-steps") == dict(items)
    else:
        with pytest.raises(ValueError, match=f"--train-steps: '{repeated}' given twice"):
            parse_mapping(text, "--train-steps")
