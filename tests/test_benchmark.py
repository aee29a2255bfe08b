"""The comparison machinery: the run store, traces, statistics, outputs, resuming, SIGKILL, Dask."""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mount_env.benchmark import RunStore, comparison
from mount_env.benchmark.comparison import ComparisonSettings, run
from mount_env.benchmark.jobs import compress_trace, expand_trace
from mount_env.benchmark.stats import evaluations_to_reach, summarize

ROOT = Path(__file__).resolve().parents[1]
COMPARE = ROOT / "experiments" / "compare.py"


def small_settings(out: Path, **overrides) -> ComparisonSettings:
    values = {
        "optimizers": ("random", "cmaes"),
        "budget": 120,
        "seeds": 2,
        "env_id": "mount_env/EngineMount-v0",
        "out": out,
        "workers": 1,
        "progress": False,
    }
    values.update(overrides)
    return ComparisonSettings(**values)


@given(st.lists(st.floats(1.0, 1e3), min_size=1, max_size=60))
def test_trace_compression_is_lossless(values):
    best = np.minimum.accumulate(np.array(values))
    trace = compress_trace(best)
    assert np.array_equal(expand_trace(trace, best.size), best)
    assert len(trace) <= best.size
    assert all(a[1] > b[1] for a, b in itertools.pairwise(trace[:-1]))


def test_evaluations_to_reach_reads_the_first_crossing():
    trace = [[1, 500.0], [7, 200.0], [40, 99.0], [100, 99.0]]
    assert evaluations_to_reach(trace, 200.0) == 7
    assert evaluations_to_reach(trace, 150.0) == 40
    assert evaluations_to_reach(trace, 50.0) is None


def test_store_repairs_a_torn_last_line_and_reports_it(tmp_path):
    store = RunStore(tmp_path / "runs.jsonl")
    store.append({"key": "a", "v": 1})
    store.append({"key": "b", "v": 2})
    with open(store.path, "a") as stream:
        stream.write('{"key": "c", "v"')  # killed mid-write
    records = store.load()
    assert set(records) == {"a", "b"}
    assert store.dropped_lines == [3]
    assert store.path.read_text().count("\n") == 2
    store.append({"key": "c", "v": 3})
    assert set(store.load()) == {"a", "b", "c"} and store.dropped_lines == []


def test_store_drops_a_corrupt_middle_line_and_keeps_the_first_duplicate(tmp_path):
    path = tmp_path / "runs.jsonl"
    path.write_text('{"key": "a", "v": 1}\nnot json\n{"key": "a", "v": 2}\n')
    store = RunStore(path)
    assert store.load() == {"a": {"key": "a", "v": 1}}
    assert store.dropped_lines == [2]


def test_small_comparison_writes_consistent_outputs_and_a_rerun_runs_nothing(tmp_path):
    out = tmp_path / "cmp"
    first = run(small_settings(out))
    assert first["ran"] == 4 and first["skipped"] == 0
    for name in ("runs.jsonl", "results.md", "results.csv", "convergence.png", "ecdf.png"):
        assert (out / name).stat().st_size > 0
    lines = (out / "runs.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    assert len(records) == 4
    assert {(r["optimizer"], r["seed"]) for r in records} == {
        (o, s) for o in ("random", "cmaes") for s in (0, 1)
    }
    for record in records:
        assert record["evaluations"] == 120
        assert record["trace"][-1] == [120, record["best_value"]]
        assert len(record["best_design"]) == 22
    # The tables agree with the stored runs.
    rows = summarize(records, first["target_value"])
    with open(out / "results.csv") as stream:
        table = {row["optimizer"]: row for row in csv.DictReader(stream)}
    markdown = (out / "results.md").read_text()
    for row in rows:
        values = [r["best_value"] for r in records if r["optimizer"] == row.optimizer]
        assert row.median_value == pytest.approx(np.median(values))
        assert float(table[row.optimizer]["median_value"]) == pytest.approx(row.median_value)
        assert float(table[row.optimizer]["best_value"]) == pytest.approx(min(values))
        assert f"| {row.optimizer} | 2 | {row.median_value:.2f} " in markdown
    # A rerun executes nothing and rewrites the same table.
    second = run(small_settings(out))
    assert second["ran"] == 0 and second["skipped"] == 4
    assert second["table"] == first["table"]
    assert (out / "runs.jsonl").read_text().splitlines() == lines
    # --fresh starts over.
    third = run(small_settings(out, fresh=True))
    assert third["ran"] == 4


SCRIPTS = {
    "compare": (
        COMPARE,
        [
            "--env",
            "mount_env/EngineMount-v0",
            "--optimizers",
            "random,aca",
            "--budget",
            "400",
            "--seeds",
            "4",
            "--workers",
            "1",
        ],
        8,
    ),
    "reproduce_paper": (
        ROOT / "experiments" / "reproduce_paper.py",
        ["--budget", "60", "--seeds", "1", "--runs", "2", "--workers", "1"],
        34,
    ),
}


# slow: tests/test_suite_compare.py and tests/test_reproduce_paper.py kill both scripts in make test
@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", list(SCRIPTS))
def test_sigkill_at_random_moments_loses_nothing_and_duplicates_nothing(
    tmp_path, name, run_with_kills
):
    script, flags, n_runs = SCRIPTS[name]
    out = tmp_path / name
    command = [sys.executable, str(script), *flags, "--no-progress", "--out", str(out)]
    rng = np.random.default_rng(12)
    # Up to eight kills at random moments (start-up, mid-run, while writing reports), then let
    # the last attempt finish.
    kills = run_with_kills(
        command, ROOT, rng, kills=8, moments=(1.0, 5.0), final_timeout=300, what=name
    )
    assert kills >= 1
    store = out / "runs.jsonl"
    records = [json.loads(line) for line in store.read_text().splitlines()]  # none corrupt
    keys = [r["key"] for r in records]
    assert len(keys) == len(set(keys)) == n_runs
    # A kill in the middle of a write leaves a torn last line: the next run reports it, drops
    # it and redoes that run.
    lines = store.read_text().splitlines(keepends=True)
    store.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    final = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
    assert final.returncode == 0, final.stderr
    assert "removed 1 torn, corrupt or invalid line(s)" in final.stderr
    assert f"1 run(s) executed, {n_runs - 1} skipped" in final.stderr
    again = [json.loads(line)["key"] for line in store.read_text().splitlines()]
    assert sorted(again) == sorted(keys)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _without_wall_time(records):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in records]


# slow (a Dask cluster, every optimiser): make test keeps the suite's serial = pool = Dask test
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_every_optimiser_is_bit_identical_serially_on_a_pool_and_on_dask(tmp_path):
    import optimizers

    # on an environment: every optimiser but the gradient ones, which need a problem
    names = tuple(n for n, i in optimizers.available().items() if i.kind != "gradient")
    assert {"aca", "aca-sym", "cmaes", "random", "de", "ppo", "sac"} <= set(names)
    settings = {"optimizers": names, "budget": 64, "seeds": 1}
    serial = run(small_settings(tmp_path / "serial", **settings))["records"]
    pooled = run(small_settings(tmp_path / "pool", workers=2, **settings))["records"]
    assert _without_wall_time(pooled) == _without_wall_time(serial)

    dask = shutil.which("dask", path=os.path.dirname(sys.executable)) or shutil.which("dask")
    if dask is None:
        pytest.fail("the dask command line is not installed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    worker = subprocess.Popen(
        [dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        cwd=tmp_path,
    )
    try:
        from distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        remote = run(small_settings(tmp_path / "dask", scheduler=address, **settings))
    finally:
        worker.terminate()
        scheduler.terminate()
        for process in (worker, scheduler):
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
    assert remote["ran"] == len(names)
    assert _without_wall_time(remote["records"]) == _without_wall_time(serial)
    # Different seeds do give different runs: the comparison above could fail.
    other = run(small_settings(tmp_path / "other", optimizers=("random",), seeds=2, budget=64))
    assert other["records"][0]["best_value"] != other["records"][1]["best_value"]


def test_command_line_errors_exit_2(tmp_path):
    errors = [
        (["--optimizers", "aca,nope"], "unknown optimiser 'nope'; known optimisers: "),
        (["--budget", "0"], "--budget must be an integer >= 1"),
        (["--env", "mount_env/Nope-v0"], "known: mount_env/EngineMount-v0"),
        (["--env", "mount_env/EngineMountRefine-v0"], "not a one-step design environment"),
    ]
    # The script as a command once (each start imports everything, seconds on a loaded
    # machine), then the same main() in this process for each error.
    flags, message = errors[0]
    result = subprocess.run(
        [sys.executable, str(COMPARE), "--out", str(tmp_path), *flags],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert result.returncode == 2, flags
    assert message in result.stderr, (flags, result.stderr)
    for flags, message in errors:
        err = io.StringIO()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            try:
                code = comparison.main(["--out", str(tmp_path), *flags])
            except SystemExit as exit_:  # argparse
                code = exit_.code
        assert code == 2, flags
        assert message in err.getvalue(), (flags, err.getvalue())
    help_text = subprocess.run(
        [sys.executable, str(COMPARE), "--help"], capture_output=True, text=True, cwd=ROOT
    ).stdout
    for flag in (
        "--optimizers",
        "--budget",
        "--seeds",
        "--env",
        "--out",
        "--workers",
        "--scheduler",
        "--connect-timeout",
        "--worker-timeout",
        "--job-timeout",
        "--fresh",
    ):
        assert flag in help_text
