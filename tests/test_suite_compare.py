"""compare.py over the problem suite (issue 13): flags, outputs, one store for every
(problem, optimiser, seed), bit-identical on every executor, exactly once after SIGKILL."""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from provenance_check import assert_record, assert_section

import optimizers
from mount_env import problems
from mount_env.benchmark import comparison
from mount_env.benchmark.comparison import (
    DEFAULT_BUDGET_PER_DIM,
    Budget,
    ComparisonSettings,
    SuiteSettings,
    parse_args,
    run_suite,
    suite_optimizers,
    suite_problems,
)
from mount_env.problems import registry

ROOT = Path(__file__).resolve().parents[1]
COMPARE = ROOT / "experiments" / "compare.py"
TWO = ("paper", "paper-admissible")
PNG = b"\x89PNG\r\n\x1a\n"
SUITE_FILES = ("results.md", "results.csv", "ecdf.png", "ecdf_per_dim.png", "data_profile.png")
PROBLEM_FILES = ("results.md", "convergence.png")


def tiny(out: Path, **overrides) -> SuiteSettings:
    """2 problems × 2 optimisers × 2 seeds at 3 evaluations per dimension (66 per run)."""
    values = {
        "optimizers": ("random", "cmaes"),
        "problems": TWO,
        "budget": Budget(per_dim=3),
        "seeds": 2,
        "out": out,
        "workers": 1,
        "progress": False,
    }
    values.update(overrides)
    return SuiteSettings(**values)


def _call(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = comparison.main(argv)
        except SystemExit as exit_:  # argparse
            code = exit_.code
    return code, out.getvalue(), err.getvalue()


def _fails(argv: list[str], *needles: str) -> str:
    code, _, stderr = _call(argv)
    assert code == 2, (argv, stderr)
    for needle in needles:
        assert needle in stderr, (argv, needle, stderr)
    assert "Traceback" not in stderr
    return stderr


def _without_wall_time(records):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


WALL_TIME_HEADER = "median wall time / run (s)"


def _without_wall_time_column(data: bytes) -> bytes:
    """A table file without its wall-time column (a measurement of the machine, not of the runs:
    it differs between any two runs, so the bit-identity below is that of everything else)."""
    lines, column = data.decode("utf-8").split("\n"), None
    for i, line in enumerate(lines):
        cells = line.split("|")
        if WALL_TIME_HEADER in line:
            column = [c.strip() for c in cells].index(WALL_TIME_HEADER)
        if not line.startswith("|"):
            column = None
        elif column is not None:
            lines[i] = "|".join(cells[:column] + cells[column + 1 :])
    return "\n".join(lines).encode("utf-8")


def _outputs(out: Path, names=TWO) -> dict[str, bytes]:
    files = {name: (out / name).read_bytes() for name in SUITE_FILES}
    for problem in names:
        for name in PROBLEM_FILES:
            files[f"{problem}/{name}"] = (out / problem / name).read_bytes()
    return {
        name: _without_wall_time_column(data) if name.endswith(".md") else data
        for name, data in files.items()
    }


# --- flags -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("flags", "needles"),
    [
        (["--problems", "paper,nope"], ["--problems: unknown problem 'nope'", "paper-admissible"]),
        (["--problems", "paper,paper"], ["--problems", "'paper' listed twice"]),
        (["--problems", ","], ["--problems: no problem named"]),
        (["--problems", "paper,"], ["--problems: an empty name"]),
        (
            ["--budget", "100", "--budget-per-dim", "5"],
            ["--budget (100)", "--budget-per-dim (5)", "not both"],
        ),
        (["--budget-per-dim", "0"], ["--budget-per-dim must be an integer >= 1, got 0"]),
        (["--budget-per-dim", "-3"], ["--budget-per-dim must be an integer >= 1, got -3"]),
        (["--problems", "paper", "--env", "mount_env/EngineMount-v0"], ["not allowed with"]),
    ],
)
def test_bad_suite_flags_exit_2_before_anything_runs(tmp_path, flags, needles):
    out = tmp_path / "suite"
    _fails([*flags, "--seeds", "1", "--no-progress", "--out", str(out)], *needles)
    assert not out.exists()


def test_the_default_is_the_whole_suite_with_a_per_dimension_budget():
    settings = parse_args([])
    assert isinstance(settings, SuiteSettings)
    assert settings.problems == suite_problems()
    assert settings.problems[:6] == (
        "paper",
        "paper-admissible",
        "i4-car",
        "i3-car",
        "v6-60",
        "i4-car-robust",
    )
    assert settings.budget == Budget(per_dim=DEFAULT_BUDGET_PER_DIM)
    assert settings.out == Path("out/suite") and settings.seeds == 5  # git-ignored
    assert settings.budget_of("v6-60") == DEFAULT_BUDGET_PER_DIM * 42
    names = [comparison.parse_optimizer_list(c)[0][0] for c in settings.optimizers]
    assert set(names) == set(optimizers.available())  # every usable optimiser, RL ones too
    assert {"aca", "cmaes", "random", "ppo", "sac"} <= set(names)
    bipop = "bipop" in optimizers.available()["cmaes"].options
    assert ("cmaes(bipop=True)" in settings.optimizers) == bipop
    assert settings.optimizers == suite_optimizers()


def test_one_target_modes_keep_their_budget_and_folder_and_take_a_per_dim_budget():
    env = parse_args(["--env", "mount_env/EngineMount-v0"])
    assert isinstance(env, ComparisonSettings)
    assert (env.budget, env.out, env.budget_per_dim) == (2000, Path("out/compare"), None)
    one = parse_args(["--problem", "i4-car", "--budget-per-dim", "10", "--optimizers", "random"])
    assert isinstance(one, ComparisonSettings)
    assert (one.budget, one.budget_per_dim, one.problem) == (310, 10, "i4-car")
    suite = parse_args(["--problems", "v6-60,paper", "--budget", "50", "--optimizers", "random"])
    assert isinstance(suite, SuiteSettings) and suite.problems == ("v6-60", "paper")
    assert [suite.budget_of(p) for p in suite.problems] == [50, 50]


def test_budget_is_one_of_evaluations_or_per_dim():
    assert Budget(evaluations=7).of(30) == 7 and Budget(per_dim=7).of(30) == 210
    assert Budget(per_dim=4).describe() == "4 × dim evaluations per run"
    assert Budget(evaluations=9).describe() == "9 evaluations per run"
    for bad in ({}, {"evaluations": 5, "per_dim": 5}, {"per_dim": 0}, {"evaluations": True}):
        with pytest.raises(ValueError, match="Budget"):
            Budget(**bad)


@pytest.fixture
def scratch_problems(monkeypatch):
    """A scratch copy of the problem registry (what a test registers stays in the test)."""
    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))
    monkeypatch.setattr(registry, "_BUILT", dict(registry._BUILT))
    monkeypatch.setattr(registry, "_LOADED_ENTRY_POINTS", set())
    monkeypatch.setattr(registry, "_BROKEN", {})
    monkeypatch.setattr(registry, "_ENTRY_POINT_NAMES", set())
    return monkeypatch


def test_the_suite_takes_in_plugin_problems_and_skips_broken_ones(scratch_problems, capsys):
    import importlib.metadata

    example = ROOT / "examples" / "third_party_problem" / "src"
    scratch_problems.syspath_prepend(str(example))
    scratch_problems.delitem(sys.modules, "tiny_mount_problem", raising=False)
    points = [
        importlib.metadata.EntryPoint(
            "paper-slow", "tiny_mount_problem:make_problem", registry.ENTRY_POINT_GROUP
        ),
        importlib.metadata.EntryPoint(
            "broken-one", "no_such_module:make", registry.ENTRY_POINT_GROUP
        ),
    ]
    scratch_problems.setattr(registry, "_entry_points", lambda: points)
    names = suite_problems()
    assert "paper-slow" in names and "broken-one" not in names
    assert names.index("paper-slow") > names.index("i4-car-robust")  # built-ins first
    assert "skipping broken problem 'broken-one'" in capsys.readouterr().err


# --- a small suite run ---------------------------------------------------------------------------


def _finals(records, problem, label):
    runs = [r for r in records if r["problem"] == problem and r["optimizer"] == label]
    return np.array([r["best_value"] if r["feasible_found"] else np.inf for r in runs])


def test_a_small_suite_writes_every_output_from_one_store_and_reruns_nothing(tmp_path):
    out = tmp_path / "suite"
    first = run_suite(tiny(out))
    assert (first["ran"], first["skipped"]) == (8, 0)
    for name, data in _outputs(out).items():
        assert data, name
        if name.endswith(".png"):
            assert data.startswith(PNG), name
    stored = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted((r["problem"], r["optimizer"], r["seed"]) for r in stored) == sorted(
        (p, o, s) for p in TWO for o in ("random", "cmaes") for s in (0, 1)
    )
    for record in stored:
        assert record["budget"] == 3 * problems.get(record["problem"]).dim == 66
        assert record["evaluations"] <= record["budget"]
        assert record["env_id"] == ""
        if record["feasible_found"]:
            assert len(record["best_design"]) == 22 and math.isfinite(record["best_value"])
    # results.csv: one row per (problem, optimiser), agreeing with the stored runs
    with open(out / "results.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert sorted((r["problem"], r["optimizer"]) for r in rows) == sorted(
        (p, o) for p in TWO for o in ("random", "cmaes")
    )
    for row in rows:
        finals = _finals(stored, row["problem"], row["optimizer"])
        assert float(row["median_value"]) == pytest.approx(np.median(finals))
        assert float(row["feasible_rate"]) == np.isfinite(finals).mean()
        assert int(row["budget"]) == 66 and int(row["dim"]) == 22
    text = (out / "results.md").read_text()
    assert "budget: 3 × dim evaluations per run (66 evaluations)" in text
    assert_section(text)
    assert_record(json.loads((out / "provenance.json").read_text()))
    assert "[`paper`](paper/results.md)" in text
    assert "[`paper-admissible`](paper-admissible/results.md)" in text
    assert first["table"] in text and "| optimiser | mean rank | paper | paper-admissible |" in text
    if problems.get("paper-admissible").best_known is None:
        assert "`paper-admissible` is not in the ECDFs and the data profile" in text
    for problem in TWO:
        page = (out / problem / "results.md").read_text()
        assert "budget: 3 × dim = 66 evaluations per run (dim 22)" in page
        assert_section(page)
        header = next(ln for ln in page.splitlines() if ln.startswith("| optimiser |"))
        assert header.endswith("| median wall time / run (s) | feasible |"), header
        for label in ("random", "cmaes"):  # the stored runs' median wall time, on the page
            walls = [
                r["wall_time_s"]
                for r in stored
                if r["problem"] == problem and r["optimizer"] == label
            ]
            line = next(ln for ln in page.splitlines() if ln.startswith(f"| {label} | 2 |"))
            assert line.split("|")[-3].strip() == f"{np.median(walls):.2f}", line
        for label in ("random", "cmaes"):
            finals = _finals(stored, problem, label)
            share = f"{np.isfinite(finals).mean():.0%}"
            line = next(ln for ln in page.splitlines() if ln.startswith(f"| {label} | 2 |"))
            assert line.endswith(f" {share} |"), line
    assert "| cmaes |" in (out / "timings.md").read_text()
    assert "wall" not in (out / "results.csv").read_text()  # what --verify compares: no times
    before = _outputs(out)
    (out / "results.md").unlink()  # rewritten from the store alone
    # A rerun runs nothing and writes the same bytes.
    second = run_suite(tiny(out))
    assert (second["ran"], second["skipped"]) == (0, 8)
    assert _without_wall_time(second["records"]) == _without_wall_time(first["records"])
    assert _outputs(out) == before


def test_a_problem_without_a_best_known_is_left_out_of_the_aggregates(tmp_path, scratch_problems):
    paper = problems.get("paper")
    problems.register(dataclasses.replace(paper, name="paper-unknown", best_known=None))
    both = run_suite(tiny(tmp_path / "both", problems=("paper", "paper-unknown")))
    alone = run_suite(tiny(tmp_path / "alone", problems=("paper",)))
    assert both["left_out"] == {"paper-unknown": "it has no best known yet"}
    text = (tmp_path / "both" / "results.md").read_text()
    assert "`paper-unknown` is not in the ECDFs and the data profile: it has no best known" in text
    # its runs are the paper's, yet the aggregated plots are those of `paper` alone
    for name in ("ecdf.png", "ecdf_per_dim.png", "data_profile.png"):
        assert (tmp_path / "both" / name).read_bytes() == (tmp_path / "alone" / name).read_bytes()
    # while the ranking counts both problems
    assert both["ranking"].problems == ("paper", "paper-unknown")
    assert alone["ranking"].problems == ("paper",)


# --- executors and kills ------------------------------------------------------------------


@pytest.mark.timeout(300)
def test_a_suite_is_bit_identical_serially_on_a_pool_and_on_a_dask_local_cluster(tmp_path):
    from distributed import LocalCluster

    serial = run_suite(tiny(tmp_path / "serial"))
    pooled = run_suite(tiny(tmp_path / "pool", workers=2))
    assert pooled["ran"] == 8
    assert _without_wall_time(pooled["records"]) == _without_wall_time(serial["records"])
    assert _outputs(tmp_path / "pool") == _outputs(tmp_path / "serial")
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_suite(tiny(tmp_path / "dask", scheduler=cluster.scheduler_address))
    assert remote["ran"] == 8
    assert _without_wall_time(remote["records"]) == _without_wall_time(serial["records"])
    assert _outputs(tmp_path / "dask") == _outputs(tmp_path / "serial")
    # the comparison could fail: the seeds give different runs
    finals = [r["best_value"] for r in serial["records"] if r["problem"] == "paper"]
    assert len(set(finals)) == len(finals)


@pytest.mark.slow  # tests/test_benchmark.py kills compare.py runs at random moments too
@pytest.mark.timeout(300)
def test_sigkill_during_a_suite_run_then_a_rerun_gives_each_job_exactly_once(
    tmp_path, run_with_kills
):
    out = tmp_path / "suite"
    command = [
        sys.executable, str(COMPARE), "--problems", ",".join(TWO), "--optimizers", "random,cmaes",
        "--seeds", "2", "--budget-per-dim", "100", "--workers", "1", "--no-progress",
        "--out", str(out),
    ]  # fmt: skip
    rng = np.random.default_rng(3)
    # three kills at random moments at most, then let it finish
    kills = run_with_kills(
        command, ROOT, rng, kills=3, moments=(1.5, 4.5), final_timeout=240, what="the suite run"
    )
    assert kills >= 1
    store = out / "runs.jsonl"
    records = [json.loads(line) for line in store.read_text().splitlines()]
    jobs = [(r["problem"], r["optimizer"], r["seed"]) for r in records]
    expected = {(p, o, s) for p in TWO for o in ("random", "cmaes") for s in (0, 1)}
    assert len(jobs) == len(set(jobs)) == 8 and set(jobs) == expected
    assert all(r["budget"] == 100 * 22 for r in records)
    for name in SUITE_FILES:
        assert (out / name).stat().st_size > 0
    # a torn last line (a kill mid-write) is reported and that one run redone
    lines = store.read_text().splitlines(keepends=True)
    store.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    final = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    assert final.returncode == 0, final.stderr
    assert "removed 1 torn, corrupt or invalid line(s)" in final.stderr
    assert "1 run(s) executed, 7 skipped" in final.stderr
    again = [json.loads(line) for line in store.read_text().splitlines()]
    assert sorted((r["problem"], r["optimizer"], r["seed"]) for r in again) == sorted(jobs)


def test_a_job_runs_with_one_blas_thread_and_gives_the_threads_back(monkeypatch):
    """Two jobs on two cores with BLAS threads on top contend: CMA-ES then runs 4–8× slower."""
    from threadpoolctl import threadpool_info

    from mount_env.benchmark.jobs import JobSpec, run_job

    seen = []
    real = optimizers.minimize

    def spy(*args, **kwargs):
        seen.extend(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
        return real(*args, **kwargs)

    monkeypatch.setattr(optimizers, "minimize", spy)
    before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    spec = JobSpec("random", 0, 16, "", comparison._version(), problem="paper")
    record = run_job(spec.to_dict())
    assert record["evaluations"] == 16
    assert seen and set(seen) == {1}
    assert [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"] == before


def test_the_readme_shows_the_committed_suite_ranking_and_links_every_problem():
    results = ROOT / "results" / "suite" / "results.md"
    if not results.is_file():
        pytest.skip("results/suite has not been generated (make compare)")
    text = results.read_text(encoding="utf-8")
    start = text.index("| optimiser | mean rank |")
    end = text.index("\n", text.index("Friedman", start))
    ranking = text[start:end]
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Results", 1)[1].split("\n## ", 1)[0]
    assert ranking in section, "README's ranking table differs from results/suite/results.md"
    assert f"budget: {DEFAULT_BUDGET_PER_DIM} × dim evaluations per run" in text
    assert f"{DEFAULT_BUDGET_PER_DIM} × dim evaluations" in section
    assert "(results/suite/ecdf.png)" in section
    linked = [line.split("](", 1)[0][4:-1] for line in text.splitlines() if line.startswith("| [`")]
    assert linked and set(linked) <= set(problems.names())
    for problem in linked:
        assert f"(results/suite/{problem}/results.md)" in section, problem
        assert (ROOT / "results" / "suite" / problem / "results.md").is_file(), problem


def test_each_problem_table_ends_with_the_box_centre_as_an_unranked_reference(tmp_path):
    """The centre line is the problem's own evaluation of the normalised design 0, computed here;
    it is in results.csv (so --verify compares it) and in the suite's problems table, and the
    ranking does not count it as an optimiser."""
    settings = tiny(tmp_path / "suite", optimizers=("random",), seeds=1)
    with contextlib.redirect_stderr(io.StringIO()):
        run_suite(settings)
    rows = list(csv.DictReader((settings.out / "results.csv").open(encoding="utf-8")))
    suite_md = (settings.out / "results.md").read_text(encoding="utf-8")
    assert "centre" not in suite_md.split("## Ranking", 1)[1].split("## Runtime", 1)[0]
    for name in TWO:
        problem = problems.get(name)
        ev = problem.evaluate(problem.space.to_physical(np.zeros((1, problem.dim))))
        value, feasible = float(ev.value[0]), bool(ev.feasible[0])
        row = next(r for r in rows if r["problem"] == name)
        assert math.isclose(float(row["centre_value"]), value, rel_tol=1e-12)
        assert int(row["centre_feasible"]) == int(feasible)
        page = (settings.out / name / "results.md").read_text(encoding="utf-8")
        line = next(x for x in page.splitlines() if x.startswith("| *centre*"))
        assert f"{value:.2f}" in line
        assert line.endswith("| 100% |" if feasible else "| 0% |")
        assert line.count("|") == page.splitlines()[page.splitlines().index(line) - 1].count("|")
        shown = f"{value:.2f} {problem.unit}" + ("" if feasible else " (infeasible)")
        assert f"[`{name}`]" in suite_md and f"| {shown} |" in suite_md
