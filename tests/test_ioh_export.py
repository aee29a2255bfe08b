"""compare.py --export ioh: the runs in the IOHprofiler format, read back by iohinspector."""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from mount_env.benchmark import ioh

ROOT = Path(__file__).resolve().parents[1]
COMPARE = ROOT / "experiments" / "compare.py"


def _load(folder: Path):
    import iohinspector

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # iohinspector warns (and skips) a file it cannot read
        manager = iohinspector.DataManager()
        manager.add_folder(str(folder))
        return manager.overview, manager.load(monotonic=True)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A small comparison (runs.jsonl is git-ignored, so the committed suite's runs are not in
    a clone): two optimisers, three seeds, on a constrained problem, exported as it runs."""
    tmp = tmp_path_factory.mktemp("ioh")
    out, export = tmp / "run", tmp / "ioh"
    command = [
        sys.executable, str(COMPARE), "--problem", "paper-admissible", "--optimizers",
        "random,cmaes", "--budget", "40", "--seeds", "3", "--no-progress", "--out", str(out),
        "--export", "ioh", str(export),
    ]  # fmt: skip
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return out, export, result


def test_every_run_reads_back_with_its_evaluations_and_best(small_run, tmp_path):
    out, _, _ = small_run
    records = [json.loads(line) for line in (out / "runs.jsonl").open()]
    ioh.export(records, tmp_path)
    overview, data = _load(tmp_path)
    assert len(overview) == len(records) == 6
    by_run = {}
    for row in data.iter_rows(named=True):
        by_run.setdefault(row["data_id"], []).append(row)
    for row in overview.iter_rows(named=True):
        matches = [
            r
            for r in records
            if ioh._label(r) == row["algorithm_name"]
            and (r["problem"] or r["env_id"]) == row["function_name"]
            and len(r["best_x"]) == row["dimension"]
        ]
        assert len(matches) == 3  # seeds 0-2 of that optimiser on that problem
        matches.sort(key=lambda r: r["seed"])
        record = matches[row["run_id"] - 1]  # runs are written in seed order
        assert row["evals"] == record["evaluations"]
        lines = by_run[row["data_id"]]
        assert lines[0]["evaluations"] == 1  # a run starts at evaluation 1, as IOH's do
        best = min(line["raw_y"] for line in lines)
        if record["feasible_found"]:
            assert best == record["best_value"] == row["best_y"]
            # the evaluation of the last improvement (monotonic loading drops repeated values)
            reached = min(e for e, y in record["trace"] if y == record["best_value"])
            assert lines[-1]["evaluations"] == reached
        else:
            assert best == np.inf and row["best_y"] is None


def test_compare_py_exports_what_it_ran(small_run):
    _, export, result = small_run
    assert "ioh export: 2 files" in result.stderr
    overview, _ = _load(export)
    assert sorted(overview["algorithm_name"].to_list()) == ["cmaes"] * 3 + ["random"] * 3
    assert set(overview["evals"].to_list()) == {40}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--export", "csv", "out/x"], "--export: unknown format 'csv'; known: ioh"),
        (["--export", "ioh", "results/suite"], "--export DIR results/suite: holds committed"),
        (["--verify", "results/suite", "--export", "ioh", "out/x"], "--export with --verify"),
    ],
)
def test_a_bad_export_exits_2_before_anything_runs(extra, message):
    command = [sys.executable, str(COMPARE), "--problem", "paper", "--budget", "10", *extra]
    if "--verify" in extra:
        command = [sys.executable, str(COMPARE), *extra]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-2000:]
    assert message in result.stderr
