"""mount_env.benchmark.best_known: which problems the default search covers and with what budget,
entries that re-evaluate to their value, the report (variables at bounds), resuming, and store
keys that find the finished runs of earlier searches."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import shlex
from pathlib import Path

import numpy as np
import pytest
from provenance_check import assert_record

from mount_env import problems
from mount_env.benchmark import best_known as bk
from mount_env.benchmark.jobs import JobSpec
from mount_env.problems import registry

ROOT = Path(__file__).resolve().parents[1]
ENV = "mount_env/EngineMount-v0"
OPTIMIZER = bk.OPTIMIZER
ENTRY_KEYS = {
    "value",
    "unit",
    "design",
    "optimizer",
    "budget_per_start",
    "starts",
    "feasible_starts",
    "all_starts_value",
    "agreement",
    "wall_time_s",
    "mount_env_version",
    "command",
    "provenance",
}
"""The documented format of a problem's entry in mount_env/problems/data/best_known.json."""
QUIET = ["--workers", "1", "--no-progress", "--no-polish"]  # polish: tests/test_scripts_cli.py


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = bk.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def scratch_registry(monkeypatch):
    """A registry copy for the test: problems registered in it vanish afterwards."""
    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))
    monkeypatch.setattr(registry, "_BUILT", dict(registry._BUILT))


def _loose(name: str) -> problems.Problem:
    """A cheap third-party problem that almost every design satisfies (paper engine and space)."""
    base = problems.get("paper-admissible")
    return dataclasses.replace(
        base,
        name=name,
        constraints=(problems.frequency_band(1e-3, 1e4), problems.static_deflection(10.0)),
        best_known=None,
    )


# --- what the default search covers ------------------------------------------------------------


def test_the_default_problems_are_every_problem_with_its_own_entry():
    registered = problems.available().usable()
    chosen = bk.default_problems()
    for name, info in registered.items():
        if info.constraints:
            assert name in chosen, name
    assert "paper" not in chosen  # its best known is the environment's entry
    assert set(chosen) == set(registered) - {"paper"}
    targets = bk.parse_args([]).targets
    assert [t.name for t in targets] == chosen
    for target in targets:
        dim = problems.get(target.name).dim
        expected = bk.BUDGETS[target.name] if target.name in bk.BUDGETS else 2000 * dim
        assert target.budget == expected and not target.env_id


def test_the_budget_table_holds_the_budgets_of_the_committed_best_knowns():
    """A rerun of ``best_known.py`` searches at the budgets behind the committed best knowns."""
    entries = json.loads(
        (ROOT / "mount_env" / "problems" / "data" / "best_known.json").read_text(encoding="utf-8")
    )
    for name, budget in bk.BUDGETS.items():
        assert entries[name]["budget_per_start"] == budget, name
    for name in bk.BUDGETS:
        assert name in problems.names(), name


def test_a_third_party_problem_gets_the_default_budget(scratch_registry):
    mine = problems.register(_loose("mine"))
    plain = problems.register(dataclasses.replace(problems.get("paper"), name="plain"))
    chosen = bk.default_problems()
    assert "mine" in chosen and "plain" in chosen  # unconstrained, but not the environment
    budgets = {t.name: t.budget for t in bk.parse_args([]).targets}
    assert budgets["mine"] == bk.EVALUATIONS_PER_DIM * mine.dim == 2000 * 22
    assert budgets["plain"] == 2000 * plain.dim
    assert budgets["i4-car"] == bk.BUDGETS["i4-car"]
    overridden = bk.parse_args(["--budget", "77"]).targets
    assert {t.budget for t in overridden} == {77} and len(overridden) == len(budgets)


def test_problem_paper_is_its_environment_and_env_and_problems_combine():
    assert bk.parse_args(["--problem", "paper"]).targets == (bk.Target(ENV, bk.ENV_BUDGET, ENV),)
    targets = bk.parse_args(["--env", ENV, "--problem", "i4-car", "--problem", "paper"]).targets
    assert targets == (bk.Target(ENV, 40_000, ENV), bk.Target("i4-car", bk.BUDGETS["i4-car"]))


def test_the_store_keys_are_those_of_the_search_as_documented():
    """Finished starts are found by key: a start is cmaes(sigma0=0.3) at the problem's budget."""
    for name, budget in bk.BUDGETS.items():
        target = bk.Target(name, budget)
        for seed in (0, 7):
            spec = JobSpec("cmaes", seed, budget, "", "0.1.0", {"sigma0": 0.3}, problem=name)
            assert target.spec(seed, "0.1.0").key == spec.key
            assert target.spec(seed, "0.1.0").key != target.spec(seed + 1, "0.1.0").key
    env = bk.Target(ENV, 40_000, ENV).spec(3, "0.1.0")
    assert env.key == JobSpec("cmaes", 3, 40_000, ENV, "0.1.0", {"sigma0": 0.3}).key


# --- the search --------------------------------------------------------------------------------


def test_a_tiny_search_writes_entries_that_re_evaluate_and_resumes(tmp_path, scratch_registry):
    for name in ("loose-a", "loose-b"):
        problems.register(_loose(name))
    out = tmp_path / "best_known.json"
    out.write_text(json.dumps({"elsewhere": {"D_um": 2.0}}))
    flags = ["--problem", "loose-a", "--problem", "loose-b", "--budget", "120", "--starts", "2"]
    code, stdout, stderr = _main([*flags, *QUIET, "--out", str(out)])
    assert code == 0, stderr
    entries = json.loads(out.read_text())
    assert entries["elsewhere"] == {"D_um": 2.0}
    store = tmp_path / "best_known_runs.jsonl"
    records = [json.loads(line) for line in store.read_text().splitlines()]
    assert len(records) == 4
    for name in ("loose-a", "loose-b"):
        entry = entries[name]
        assert set(entry) == ENTRY_KEYS
        problem = problems.get(name)
        again = problem.evaluate(np.array(entry["design"]))
        assert again.value[0] == pytest.approx(entry["value"], rel=1e-12)
        assert again.feasible[0]
        mine = [r for r in records if r["problem"] == name]
        assert entry["value"] == min(r["best_value"] for r in mine if r["feasible_found"])
        assert entry["budget_per_start"] == 120 and entry["starts"] == 2
        assert entry["command"] == (
            f"python experiments/best_known.py --problem {name} --budget 120 --starts 2 --no-polish"
        )
        argv = [*flags, *QUIET, "--out", str(out)]
        assert_record(entry["provenance"], "python experiments/best_known.py " + shlex.join(argv))
        assert f"best known on {name}: {entry['value']:.6g} µm" in stdout
    # A rerun executes nothing; one more start runs only that start.
    code, _, stderr = _main([*flags, *QUIET, "--out", str(out)])
    assert code == 0 and stderr.count("0 run(s) executed, 2 skipped") == 2, stderr
    assert len(store.read_text().splitlines()) == 4
    more = [*flags[:-1], "3"]
    code, _, stderr = _main([*more, *QUIET, "--out", str(out)])
    assert code == 0 and stderr.count("1 run(s) executed, 2 skipped") == 2, stderr
    assert len(store.read_text().splitlines()) == 6
    # the entry changes only if the third start beat the first two; --force takes the search's
    runs = [json.loads(line) for line in store.read_text().splitlines()]
    third = next(r for r in runs if r["problem"] == "loose-a" and r["seed"] == 2)
    better = third["feasible_found"] and third["best_value"] < entries["loose-a"]["value"]
    assert json.loads(out.read_text())["loose-a"]["starts"] == (3 if better else 2)
    code, stdout, stderr = _main([*more, *QUIET, "--force", "--out", str(out)])
    assert code == 0 and json.loads(out.read_text())["loose-a"]["starts"] == 3, stderr
    # --fresh starts over once, not once per problem: both problems' runs stay.
    code, _, stderr = _main([*flags, *QUIET, "--fresh", "--out", str(out)])
    assert code == 0, stderr
    kept = [json.loads(line)["problem"] for line in store.read_text().splitlines()]
    assert sorted(kept) == ["loose-a", "loose-a", "loose-b", "loose-b"]


def test_a_worse_search_keeps_the_stored_entry_and_force_replaces_it(tmp_path, scratch_registry):
    """A best known only gets better: a short search cannot raise the stored value (issue 18)."""
    problems.register(_loose("loose-k"))
    out = tmp_path / "best_known.json"
    flags = ["--problem", "loose-k", "--budget", "60", "--starts", "1", *QUIET, "--out", str(out)]
    code, stdout, stderr = _main(flags)
    assert code == 0, stderr
    found = json.loads(out.read_text())["loose-k"]
    # A stored entry better than this search: kept byte for byte, and the output says so.
    out.write_text(json.dumps({"loose-k": {**found, "value": found["value"] / 2}}))
    text = out.read_text()
    code, stdout, stderr = _main(flags)
    assert code == 0 and out.read_text() == text, stderr
    assert "kept the stored entry of loose-k" in stdout and "--force replaces it" in stdout

    # --force replaces it; a worse stored entry is replaced without it.
    def numbers(entry):  # the provenance names the command, which differs by --force
        return {k: v for k, v in entry.items() if k != "provenance"}

    code, stdout, _ = _main([*flags, "--force"])
    assert code == 0 and numbers(json.loads(out.read_text())["loose-k"]) == numbers(found)
    assert "(--force)" in stdout
    out.write_text(json.dumps({"loose-k": {**found, "value": found["value"] * 2}}))
    code, stdout, _ = _main(flags)
    assert code == 0 and numbers(json.loads(out.read_text())["loose-k"]) == numbers(found)
    assert "replaces the stored" in stdout


def test_a_committed_best_known_file_gets_no_runs_from_a_search_that_is_not_better(
    tmp_path, scratch_registry, monkeypatch
):
    """With --out a committed file, new runs go to the git-ignored scratch store, nothing is
    written without --update, and the committed store gains the runs of an entry only when that
    entry is written."""
    problems.register(_loose("loose-c"))
    folder = tmp_path / "committed"
    folder.mkdir()
    out, store = folder / "best_known.json", folder / bk.STORE_NAME
    monkeypatch.setattr(bk, "committed_reason", lambda path: "a test says so")
    monkeypatch.chdir(tmp_path)
    flags = ["--problem", "loose-c", "--budget", "60", "--starts", "1", *QUIET, "--out", str(out)]
    code, stdout, stderr = _main(flags)  # without --update: only says what it would store
    assert code == 0 and "pass --update" in stdout, stderr
    assert not out.exists() and not store.exists()
    flags.append("--update")
    code, _, stderr = _main(flags)  # no entry yet: written, and its run added to the store
    assert code == 0, stderr
    assert len(store.read_text().splitlines()) == 1
    scratch = tmp_path / bk.SCRATCH_OUT / bk.STORE_NAME
    assert scratch.is_file()
    code, _, stderr = _main([*flags[:5], "2", *flags[6:]])  # one more start, found in the store
    assert code == 0 and "1 run(s) executed, 1 skipped" in stderr, stderr
    entry = json.loads(out.read_text())["loose-c"]
    written = entry["starts"] == 2
    assert len(store.read_text().splitlines()) == (2 if written else 1)


def test_the_report_flag_writes_a_row_per_problem_entry(tmp_path, scratch_registry):
    problems.register(_loose("loose-r"))
    out = tmp_path / "bk.json"
    argv = ["--problem", "loose-r", "--budget", "60", "--starts", "1", "--report", *QUIET]
    code, stdout, stderr = _main([*argv, "--out", str(out)])
    assert code == 0, stderr
    report = tmp_path / "problems" / "best_known_report.json"
    [row] = json.loads(report.read_text())
    entry = json.loads(out.read_text())["loose-r"]
    assert row["problem"] == "loose-r" and row["value"] == pytest.approx(entry["value"])
    assert row["feasible"] is True and row["starts"] == 1
    assert set(row["constraints"]) == set(problems.get("loose-r").constraint_names)
    assert str(report) in stdout
    # A report path that cannot be written is refused before anything runs.
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / "problems").write_text("a file")
    code, _, stderr = _main([*argv, "--out", str(blocked / "bk.json")])
    assert code == 2 and "--report" in stderr and "is a file" in stderr
    assert sorted(p.name for p in blocked.iterdir()) == ["problems"]


# --- the report --------------------------------------------------------------------------------


def test_at_bounds_counts_by_hand():
    problem = problems.get("i4-car")  # 3 mounts, 4 cylinders, stiffness variables
    space = problem.space
    a = np.zeros(space.dim)
    leads = slice(6 * 3, 6 * 3 + 4)
    a[0], a[1] = 1.0, -1.0  # a position on each bound: counted
    a[7] = -0.9995  # 0.025 % of the range from the lower bound: counted
    a[5] = 1.0 - 3e-3  # 0.15 % from the bound: not counted
    a[leads] = 1.0  # lead angles are periodic: never counted
    a[-1] = 1.0 - 1e-3  # a log-scale stiffness, 0.05 % from its upper bound: counted
    design = space.to_physical(a)
    assert bk.at_bounds(problem, design) == (4, 3 * (3 + 3 + 3))
    assert bk.at_bounds(problem, design, share=2e-3) == (5, 27)  # now a[5] is close enough


def test_the_report_reads_a_hand_built_entry(tmp_path):
    problem = problems.get("i4-car")
    a = np.zeros(problem.dim)
    a[[0, 2, 9]] = [1.0, -1.0, 1.0]
    x = problem.space.to_physical(a)
    ev = problem.evaluate(x)
    path = tmp_path / "bk.json"
    entry = {"value": float(ev.value[0]), "design": x.tolist(), "starts": 3, "budget_per_start": 9}
    path.write_text(json.dumps({"i4-car": entry, ENV: {"D_um": 90.0}}))
    [row] = bk.best_known_report(path=path)
    assert row["problem"] == "i4-car" and row["at_bounds"] == 3 and row["non_periodic"] == 27
    assert row["value"] == pytest.approx(float(ev.value[0]), rel=1e-12)
    assert row["feasible"] == bool(ev.feasible[0])
    assert row["starts"] == 3 and row["budget_per_start"] == 9
    assert list(row["constraints"].values()) == pytest.approx(ev.constraints[0].tolist())
    assert bk.best_known_report(["i3-car"], path) == []  # no entry, no row
    path.write_text(json.dumps({"i4-car": {**entry, "design": [0.1, 0.2]}}))
    with pytest.raises(ValueError, match=r"entry 'i4-car' has a design of shape \(2,\)"):
        bk.best_known_report(path=path)


# --- where the files go ------------------------------------------------------------------------


def test_the_default_search_keeps_its_runs_and_report_out_of_the_package(tmp_path, monkeypatch):
    """The best-known file is package data; a store or report beside it would ship in a wheel."""
    package = Path(bk.__file__).resolve().parents[1]
    assert bk.BEST_KNOWN_PATH.is_relative_to(package)
    settings = bk.parse_args(["--problem", "i4-car"])
    assert settings.out == bk.BEST_KNOWN_PATH
    for path in (bk.results_folder(settings.out), settings.report_path):
        assert not path.is_relative_to(package), path
    assert bk.results_folder(settings.out) == bk.RESULTS_DIR
    assert settings.report_path == bk.REPORT_PATH
    monkeypatch.chdir(package / "problems")  # the same file by a relative path is the same
    assert bk.results_folder(Path("data") / bk.BEST_KNOWN_PATH.name) == bk.RESULTS_DIR
    other = tmp_path / "bk.json"  # any other --out keeps its runs and report beside it
    assert bk.results_folder(other) == tmp_path
    assert bk.parse_args(["--out", str(other)]).report_path.parent.parent == tmp_path


def test_the_problems_read_the_package_data_that_best_known_py_writes():
    from mount_env.problems import suite

    assert Path(str(suite.BEST_KNOWN_RESOURCE)).resolve() == bk.BEST_KNOWN_PATH
    entries = json.loads(bk.BEST_KNOWN_PATH.read_text(encoding="utf-8"))
    for name in problems.available().usable():
        key = bk.ENV_OF_PROBLEM.get(name, name)
        if key in entries:
            best = problems.get(name).best_known
            assert best is not None, name
            assert best.value == entries[key].get("value", entries[key].get("D_um")), name


def test_polish_only_polishes_the_stored_design_and_the_stored_cmaes_starts(
    tmp_path, scratch_registry, monkeypatch
):
    from mount_env.problems import certify

    full = certify.polish  # short rounds: which starts are polished is the point here
    monkeypatch.setattr(certify, "polish", lambda p, x0: full(p, x0, rounds=2, iterations=10))
    problems.register(dataclasses.replace(problems.get("paper"), name="loose-p", best_known=None))
    out = tmp_path / "best_known.json"
    flags = ["--problem", "loose-p", "--budget", "60", "--starts", "2"]
    code, _, stderr = _main([*flags, *QUIET, "--out", str(out)])
    assert code == 0, stderr
    before = json.loads(out.read_text())["loose-p"]
    polish = ["--polish-only", "--gradient-starts", "0", "--workers", "1", "--no-progress"]
    code, stdout, stderr = _main([*flags[:4], *polish, "--out", str(out)])
    assert code == 0, stderr
    entry = json.loads(out.read_text())["loose-p"]
    record = entry["polish"]
    assert record["cmaes_starts"] == 2 and record["gradient_starts"] == 0
    assert "its 2 committed CMA-ES starts (60 evaluations each)" in record["started_from"]
    # three ends: the stored design and both starts (the stored one is one of them)
    assert record["feasible_ends"] <= 3 and len(record["values"]) == record["feasible_ends"]
    assert entry["value"] <= before["value"]
    assert min(record["values"]) == pytest.approx(entry["value"], rel=1e-12)
    assert "loose-p:" in stdout and "KKT residual" in stdout
