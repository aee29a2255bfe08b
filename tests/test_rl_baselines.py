"""The RL baseline table (issue 21): its statistics against independent computations, its splits,
its reading of the shipped rl-zoo3 files, and a tiny end-to-end run that resumes from its store."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import trim_mean

from mount_env.benchmark import rl_baselines as rb
from mount_env.benchmark.jobs import compress_trace, expand_trace
from mount_env.envs import EngineRanges

scores_2d = st.integers(2, 6).flatmap(
    lambda runs: st.integers(1, 5).flatmap(
        lambda tasks: st.lists(
            st.floats(0.0, 2.0, allow_nan=False), min_size=runs * tasks, max_size=runs * tasks
        ).map(lambda v: np.array(v).reshape(runs, tasks))
    )
)


@settings(max_examples=30, deadline=None)
@given(scores_2d)
def test_the_iqm_is_the_quarter_trimmed_mean_and_lies_in_its_interval(scores):
    iqm, low, high = rb.iqm_interval(scores, reps=200)
    assert iqm == pytest.approx(trim_mean(scores.reshape(-1), 0.25), rel=1e-12, abs=1e-12)
    assert low <= iqm + 1e-12 and iqm - 1e-12 <= high


def test_the_bootstrap_resamples_runs_within_each_engine_only():
    # every engine's runs agree: resampling within an engine changes nothing, so a stratified
    # bootstrap has no spread, while a pooled one (runs of all engines mixed) would
    scores = np.tile(np.array([[0.1, 0.4, 0.5, 0.9]]), (5, 1))
    iqm, low, high = rb.iqm_interval(scores, reps=500)
    assert low == pytest.approx(iqm) and high == pytest.approx(iqm)
    pooled = np.random.default_rng(0).choice(scores.reshape(-1), (500, scores.size))
    assert np.ptp([trim_mean(row, 0.25) for row in pooled]) > 0.05
    # and runs that disagree give an interval of positive width
    noisy = scores + np.random.default_rng(1).normal(0.0, 0.1, scores.shape)
    _, low, high = rb.iqm_interval(noisy, reps=500)
    assert high - low > 0.01


def test_one_run_per_engine_gives_no_interval_and_bad_scores_are_refused():
    one = np.array([[0.2, 0.3, 0.9, 0.4]])
    assert rb.iqm_interval(one) == pytest.approx((0.35, 0.35, 0.35))
    for bad in (np.array([1.0, 2.0]), np.array([[np.inf, 1.0]]), np.empty((0, 3))):
        with pytest.raises(ValueError, match="scores"):
            rb.iqm_interval(bad)


def test_the_performance_profile_is_the_share_above_each_threshold():
    scores = np.array([[0.2, 0.5], [0.5, 1.0]])
    taus = np.array([0.0, 0.2, 0.5, 0.99, 1.0])
    assert rb.performance_profile(scores, taus).tolist() == [1.0, 0.75, 0.25, 0.25, 0.0]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.lists(st.floats(1.0, 100.0), min_size=1, max_size=30), min_size=1, max_size=5),
    st.floats(1.0, 100.0),
)
def test_break_even_is_the_first_count_a_run_gets_there_median_over_runs(runs, value):
    traces = [compress_trace(np.minimum.accumulate(np.array(r))) for r in runs]
    brute = []
    for r, trace in zip(runs, traces, strict=True):
        best = expand_trace(trace, len(r))
        hits = np.flatnonzero(best <= value)
        brute.append(float(hits[0] + 1) if hits.size else math.inf)
    expected = sorted(brute)[(len(brute) - 1) // 2]
    assert rb.break_even_evaluations(value, traces) == expected


def test_a_break_even_past_the_budget_is_printed_as_a_bound_and_infeasible_gets_no_claim():
    assert rb._evals(math.inf, 3000) == "> 3000"
    assert rb._amortisation(30_000, math.inf, 3000).startswith("< ")
    assert rb._amortisation(30_000, math.nan, 3000).startswith("no claim")
    assert rb._amortisation(30_000, 1001.0, 3000) == "30.0 engines"


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_the_zoo_hyperparameters_are_the_shipped_files(algorithm):
    path = Path(rb.__file__).parents[1] / "hyperparams" / f"{algorithm}.yml"
    entry = yaml.safe_load(path.read_text())[rb.ENV_ID]
    read = rb.zoo_hyperparameters(algorithm)
    # rl-zoo3 evaluates the policy_kwargs string (with torch's nn in scope); the literal reader
    # must give the same dict, and sb3_kwargs the same classes
    from torch import nn

    evaluated = eval(entry.pop("policy_kwargs"), {"dict": dict, "nn": nn})
    assert rb.sb3_kwargs(read["policy_kwargs"]) == evaluated
    assert {k: v for k, v in read.items() if k != "policy_kwargs"} == entry


@pytest.mark.parametrize(
    "text",
    ["__import__('os')", "dict(a=open('x'))", "[1, 2]", "dict(1)", "dict(a=nn.Module)", "dict("],
)
def test_policy_kwargs_that_are_not_a_literal_dict_call_are_refused(text):
    with pytest.raises(ValueError, match="policy_kwargs must be a dict"):
        rb._literal_dict_call(text)


def test_nested_dicts_and_activations_read_as_rl_zoo3_evaluates_them():
    from torch import nn

    text = "dict(net_arch=dict(pi=[64], vf=[64, 64]), activation_fn=nn.ReLU, log_std_init=-1.0)"
    read = rb._literal_dict_call(text)
    assert read["activation_fn"] == "nn.ReLU"  # JSON in a policy's identity
    assert rb.sb3_kwargs(read) == eval(text, {"dict": dict, "nn": nn})


def test_the_ood_ranges_lie_outside_the_training_ranges_and_the_seeds_are_disjoint():
    for name in EngineRanges.names():
        low, high = getattr(rb.TRAIN_RANGES, name)
        o_low, o_high = getattr(rb.OOD_RANGES, name)
        if low != high:  # every factor that varies in training is out of range in ood
            assert o_low >= high or o_high <= low, name
    bases = sorted([rb.VALIDATION_SEED_BASE, *(base for _, base in rb.SPLITS.values())])
    assert all(b - a >= 1_000_000 for a, b in itertools.pairwise(bases))
    assert rb.VALIDATION_SEED_BASE >= 1_000_000  # above every training seed
    held = rb.engines(rb.OOD_RANGES, [rb.SPLITS["ood"][1]])
    problem = held[0].problem
    base = rb.nominal_design()  # the drawn engine is the i4-car with its factors in OOD ranges
    speeds = [s.speed_rad_s for s in problem.scenarios]
    from mount_env import problems

    nominal_speeds = [s.speed_rad_s for s in problems.get("i4-car").scenarios]
    ratio = {round(a / b, 9) for a, b in zip(speeds, nominal_speeds, strict=True)}
    assert len(ratio) == 1 and rb.OOD_RANGES.speed[0] <= ratio.pop() <= rb.OOD_RANGES.speed[1]
    assert base.shape == (problem.dim,)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("algorithms", ("dqn",), "algorithms"),
        ("train_steps", {"ppo": 0, "sac": 1}, "train_steps"),
        ("n_test", 0, "n_test"),
        ("reference_budget", 1, "reference_budget"),
        ("train_seeds", (0, 0), "train_seeds"),
        ("reference_seeds", (), "reference_seeds"),
        ("physics_evaluations", -1, "physics_evaluations"),
        ("family", "trucks", "family"),
    ],
)
def test_bad_settings_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        rb.RLBaselineSettings(**{field: value})


TINY = [
    *("--algorithms", "sac", "--train-steps", "sac=16", "--physics-evaluations", "32"),
    *("--train-seeds", "0,1", "--n-test", "1", "--n-validation", "1", "--curve-points", "1"),
    *("--reference-budget", "8", "--reference-seeds", "0", "--polish-rounds", "0"),
    "--no-progress",
]
"""rl_baselines.py in seconds: SAC only, 16 steps, two seeds, one engine per split, 8-evaluation
reference runs and no polish round; the same training, references, statistics and report."""


@pytest.mark.timeout(300)
def test_a_tiny_run_reports_every_baseline_and_resumes_from_its_store(tmp_path, capsys):
    out = tmp_path / "rlb"
    assert rb.main([*TINY, "--out", str(out)]) == 0
    report = (out / "results.md").read_text()
    rows = ("centre", "nominal design", "random @1", "sac untrained", "| sac |", "cmaes @8")
    for row in (*rows, "physics untrained", "| physics |"):
        assert row in report, row
    assert "Fixed-design gap" in report and "Best one-evaluation baseline" in report
    assert "## Provenance" in report
    results = json.loads((out / "results.json").read_text())
    assert set(results["splits"]) == {"id", "ood"}
    for split in results["splits"].values():
        rows = split["rows"]
        assert rows["sac"]["runs"] == 2 and rows["centre"]["runs"] == 1
        # the reference is the best feasible value on the engine: no row's feasible design beats it
        for row in rows.values():
            for run in row["entries"]:
                for entry, ref in zip(run, split["reference"], strict=True):
                    assert not entry["feasible"] or entry["value"] >= ref
    # a rerun reads every run and policy instead of redoing them
    stored = (out / "runs.jsonl").read_text()
    policies = {p: p.stat().st_mtime_ns for p in (out / "policies").iterdir()}
    assert rb.main([*TINY, "--out", str(out)]) == 0
    assert (out / "runs.jsonl").read_text() == stored
    assert {p: p.stat().st_mtime_ns for p in (out / "policies").iterdir()} == policies
    again = json.loads((out / "results.json").read_text())
    assert again["splits"] == results["splits"]
    assert results["made"]["policies_trained"] == 4 and results["made"]["policies_read"] == 0
    assert again["made"]["reference_records_computed"] == 0
    assert again["made"]["policies_trained"] == 0 and again["made"]["policies_read"] == 4
    assert again["made"]["reference_records_read"] == results["made"]["reference_records_computed"]
    # --verify re-checks it without training or searching, and catches a changed value
    assert rb.main(["--verify", "--out", str(out)]) == 0
    assert "checks agree" in capsys.readouterr().out
    data = json.loads((out / "results.json").read_text())
    data["splits"]["id"]["rows"]["nominal design"]["entries"][0][0]["value"] *= 1.001
    (out / "results.json").write_text(json.dumps(data))
    assert rb.main(["--verify", "--out", str(out)]) == 1
    assert "id nominal design run 0" in capsys.readouterr().out
    # a corrupt store line is a difference, and verify leaves the folder as it was
    lines = stored.splitlines(keepends=True)
    (out / "runs.jsonl").write_text("".join([lines[0][:-20] + "\n", *lines[1:]]))
    before = sorted(p.name for p in out.iterdir())
    assert rb.main(["--verify", "--out", str(out)]) == 1
    assert "runs.jsonl line 1" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == before


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--n-test", "0"], "--n-test"),
        (["--train-seeds", "1,1"], "--train-seeds"),
        (["--train-steps", "ppo=x"], "--train-steps"),
        (["--reference-seeds", "a"], "--reference-seeds"),
        (["--family", "trucks"], "--family"),
        (["--table", ""], "--table"),
        (["--table", "no/such/folder"], "no results.json in no/such/folder"),
    ],
)
def test_a_bad_flag_exits_2_naming_the_flag(argv, flag, capsys):
    assert rb.main([*argv, "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and flag in err and "Traceback" not in err


# --- families -----------------------------------------------------------------------------------


def test_a_mixed_family_draws_every_member_and_gives_each_engine_its_members_baselines():
    """``cars`` mixes three layouts in one action: each engine is its member's problem, the box
    centre (action 0 of the union layout) is the member's centre, and the nominal design is the
    member's own best known, feasible on the nominal engine."""
    from mount_env import problems

    held = rb.engines(rb.TRAIN_RANGES, range(10_000_000, 10_000_012), "cars")
    members = {rb.member_of(h) for h in held}
    assert members == set(rb.FAMILIES["cars"])
    for h in held:
        member = problems.get(rb.member_of(h))
        assert h.problem.dim == member.dim and h.layout is not None
        assert rb._action_dim(h) == h.layout.dim >= member.dim  # the V6 is the largest
        centre = h.design_of(np.zeros(rb._action_dim(h)))
        np.testing.assert_array_equal(
            centre, member.space.to_physical(np.zeros((1, member.dim)))[0]
        )
        nominal = rb.nominal_design(rb.member_of(h))
        assert member.evaluate(nominal[None, :]).feasible[0]
    # one problem keeps the identity it had before families existed (the committed records)
    single = rb.RLBaselineSettings().identity()
    assert single["problem"] == "i4-car" and "problems" not in single
    mixed = rb.RLBaselineSettings(family="cars").identity()
    assert mixed["problems"] == list(rb.FAMILIES["cars"]) and "problem" not in mixed


@pytest.mark.timeout(300)
def test_a_tiny_mixed_family_run_verifies_and_the_table_copies_its_numbers(tmp_path, capsys):
    cars, single = tmp_path / "cars", tmp_path / "single"
    tiny = [a for a in TINY if a != "--no-progress"] + ["--no-progress"]
    assert rb.main([*tiny, "--family", "cars", "--out", str(cars)]) == 0
    assert rb.main([*tiny, "--out", str(single)]) == 0
    report = (cars / "results.md").read_text()
    assert "family `cars`" in report and "mixed layouts" in report
    assert rb.main(["--verify", "--out", str(cars)]) == 0
    assert "checks agree" in capsys.readouterr().out
    table = tmp_path / "table"
    assert rb.main(["--table", f"{single},{cars}", "--out", str(table)]) == 0
    text = (table / "results.md").read_text()
    assert "## Provenance" in text and "What is learned that no baseline reaches" in text
    data = json.loads((table / "results.json").read_text())
    assert [(r["family"], r["split"]) for r in data["families"]] == [
        ("i4-car", "id"),
        ("i4-car", "ood"),
        ("cars", "id"),
        ("cars", "ood"),
    ]
    for record in data["families"]:
        source = json.loads(
            ((single if record["family"] == "i4-car" else cars) / "results.json").read_text()
        )
        rows = source["splits"][record["split"]]["rows"]
        assert record["fixed_design_gap"] == rows["nominal design"]["median_gap"]
        best = max(
            ("centre", "nominal design", "random @1", "sac untrained", "physics untrained"),
            key=lambda k: rows[k]["iqm"],
        )
        assert record["best_baseline"] == best
        for name, learner in record["learners"].items():
            assert learner["iqm"] == rows[name]["iqm"] and learner["ci"] == rows[name]["ci"]
            low, high = learner["ci"]
            above, below = low > rows[best]["ci"][1], high < rows[best]["ci"][0]
            assert learner["verdict"].startswith(
                "beats" if above else "is beaten" if below else "is not"
            )
    # a folder that is not a family study is refused, naming it
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "results.json").write_text(json.dumps({"runs": []}))
    assert rb.main(["--table", str(tmp_path / "other"), "--out", str(table)]) == 2
    assert "not a result of experiments/rl_baselines.py" in capsys.readouterr().err


# --- the committed family studies and their table ----------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ("amortized", "amortized-cars")


@pytest.mark.parametrize("folder", COMMITTED)
def test_the_committed_family_studies_carry_what_issue_21_asks(folder):
    """Five seeds per learner, every baseline row, a fixed-design gap of at least 25 % on the
    in-distribution engines, each reference the best feasible value of its rows, and the
    committed table holding the same numbers (JSON only: --verify re-evaluates, below)."""
    path = ROOT / "results" / folder / "results.json"
    if not path.is_file():
        pytest.skip(f"results/{folder} is not committed")
    data = json.loads(path.read_text())
    assert set(data["policies"]) == {"ppo", "sac", "physics"}
    for d in data["splits"].values():
        rows = d["rows"]
        for name in ("centre", "nominal design", "random @1"):
            assert rows[name]["runs"] >= 1
        for name in data["policies"]:
            assert rows[name]["runs"] >= 5 and rows[f"{name} untrained"]["runs"] >= 5
            assert len(rows[name]["break_even"]) == rows[name]["runs"]
        for j, ref in enumerate(d["reference"]):
            found = [run[j] for row in rows.values() for run in row["entries"]]
            assert all(not e["feasible"] or e["value"] >= ref for e in found)
    gap = data["splits"]["id"]["rows"]["nominal design"]["median_gap"]
    assert gap == "inf" or gap >= 0.25
    table = ROOT / "results" / "rl-baselines" / "results.json"
    if table.is_file():
        family = data["settings"].get("family", "i4-car")
        records = [r for r in json.loads(table.read_text())["families"] if r["family"] == family]
        assert {r["split"] for r in records} == set(data["splits"])
        for r in records:
            rows = data["splits"][r["split"]]["rows"]
            for name, learner in r["learners"].items():
                assert learner["iqm"] == rows[name]["iqm"] and learner["ci"] == rows[name]["ci"]


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.parametrize("folder", COMMITTED)
def test_the_committed_family_studies_verify(folder, capsys):
    if not (ROOT / "results" / folder / "results.json").is_file():
        pytest.skip(f"results/{folder} is not committed")
    assert rb.main(["--verify", "--out", str(ROOT / "results" / folder)]) == 0
    assert "checks agree" in capsys.readouterr().out


@pytest.mark.parametrize("folder", COMMITTED)
def test_the_committed_learners_trained_on_a_signal_that_varies(folder):
    """Issue 28: every committed PPO and SAC network records the first rollout its training saw,
    with rewards that vary and none clipped, on the reward its zoo entry names, and its table
    has the sampled-action row beside the deterministic one."""
    path = ROOT / "results" / folder / "results.json"
    if not path.is_file():
        pytest.skip(f"results/{folder} is not committed")
    data = json.loads(path.read_text())
    for name in ("ppo", "sac"):
        for meta in data["policies"][name].values():
            signal, identity = meta["signal"], meta["identity"]
            assert signal["clipped_share"] == 0.0 and signal["std"] > 1e-3 * max(
                1.0, abs(signal["mean"])
            )
            normalize = identity["hyperparameters"].get("normalize") or {}
            assert not (identity["reward"] == "log" and normalize.get("norm_reward"))
        for d in data["splits"].values():
            sampled = d["rows"][rb.stochastic_row(name)]
            assert sampled["runs"] == rb.STOCHASTIC_SAMPLES * d["rows"][name]["runs"]
