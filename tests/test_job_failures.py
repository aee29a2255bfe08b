"""Jobs that fail, hang or cheat, and runs stopped by a signal: every finished run is stored,
each failure is recorded with its optimiser, seed and problem, no worker outlives the run, and
the command line ends with one line and an exit code, never a traceback.

The misbehaving optimisers are installed as a plugin distribution on a scratch ``sys.path``
entry, so that compare.py and its spawned workers load them as they would any plugin."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

import mount_env
from mount_env.benchmark import comparison
from mount_env.benchmark.jobs import JobsFailed, JobSpec, execute, run_job
from mount_env.benchmark.store import RunStore
from optimizers import registry

ROOT = Path(__file__).resolve().parents[1]

PLUGINS = """
import time
from typing import ClassVar

from optimizers.base import AskTellOptimizer, Optimizer


class _Uniform(AskTellOptimizer):
    kind = "sequential"
    options: ClassVar[dict] = {}

    def ask(self):
        return self.rng.uniform(-1.0, 1.0, (4, self.dim))

    def tell(self, X, values):
        pass


class Slow(_Uniform):
    description = "finishes, slowly"

    def tell(self, X, values):
        time.sleep(0.1)


class Raise(_Uniform):
    description = "raises in tell"

    def tell(self, X, values):
        raise RuntimeError("h-raise failed on purpose\\nin its tell")


class Hang(_Uniform):
    description = "sleeps in tell, for ever"

    def tell(self, X, values):
        while True:
            time.sleep(1)


class Cheat(_Uniform):
    description = "resets the evaluation count"

    def tell(self, X, values):
        self.objective.evaluations = 0

    def optimize(self, objective, env=None):
        self.objective = objective
        super().optimize(objective, env)


class Nothing(Optimizer):
    description = "evaluates nothing"
    kind = "sequential"
    options: ClassVar[dict] = {}

    def optimize(self, objective, env=None):
        pass
"""

NAMES = {"h-slow": "Slow", "h-raise": "Raise", "h-hang": "Hang", "h-cheat": "Cheat"}
NAMES["h-nothing"] = "Nothing"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding the misbehaving plugins as an installed distribution."""
    site = tmp_path_factory.mktemp("site")
    (site / "h_plugins.py").write_text(textwrap.dedent(PLUGINS))
    info = site / "h_plugins-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: h-plugins\nVersion: 1.0\n")
    (info / "top_level.txt").write_text("h_plugins\n")
    points = "".join(f"{name} = h_plugins:{cls}\n" for name, cls in NAMES.items())
    (info / "entry_points.txt").write_text(f"[{registry.ENTRY_POINT_GROUP}]\n{points}")
    return site


def _environment(site: Path) -> dict[str, str]:
    paths = [str(site), str(ROOT), os.environ.get("PYTHONPATH", "")]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in paths if p)}


def _compare(site: Path, out: Path, *flags: str) -> list[str]:
    return [
        sys.executable, "experiments/compare.py", "--problem", "paper", "--budget", "20",
        "--no-progress", "--out", str(out), *flags,
    ]  # fmt: skip


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


@pytest.mark.timeout(300)
@pytest.mark.parametrize("workers", ["1", "2"])
def test_failing_jobs_are_recorded_and_every_other_run_is_stored(site, tmp_path, workers):
    out = tmp_path / "cmp"
    command = _compare(site, out, "--optimizers", "h-slow,h-raise,h-nothing,h-cheat", "--seeds")
    result = subprocess.run(
        [*command, "1", "--workers", workers],
        cwd=ROOT,
        env=_environment(site),
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "error: 3 job(s) failed" in result.stderr
    lines = result.stderr.splitlines()
    for name, why in [
        ("h-raise", "RuntimeError: h-raise failed on purpose in its tell"),
        ("h-nothing", "finished without evaluating anything"),
        ("h-cheat", "evaluations is counted by the objective and cannot be set"),
    ]:
        assert any(f"{name} seed 0 on problem paper: " in ln and why in ln for ln in lines), name
    assert [r["optimizer"] for r in _lines(out / "runs.jsonl")] == ["h-slow"]
    failures = _lines(out / "runs.failures.jsonl")
    assert sorted((f["optimizer"], f["seed"], f["problem"]) for f in failures) == [
        ("h-cheat", 0, "paper"),
        ("h-nothing", 0, "paper"),
        ("h-raise", 0, "paper"),
    ]
    assert all(f["error"] and "\n" not in f["error"] for f in failures)


@pytest.mark.timeout(300)
def test_a_hung_job_is_given_up_at_its_time_limit_and_the_others_finish(site, tmp_path):
    out = tmp_path / "cmp"
    flags = ("--optimizers", "h-hang,h-slow", "--seeds", "2", "--workers", "2")
    start = time.monotonic()
    result = subprocess.run(
        [*_compare(site, out, *flags), "--job-timeout", "3"],
        cwd=ROOT,
        env=_environment(site),
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert time.monotonic() - start < 200  # startup on a loaded machine; the hang is endless
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    for seed in (0, 1):
        assert (
            f"h-hang seed {seed} on problem paper: ran longer than its time limit of 3 s "
            "(--job-timeout)" in result.stderr
        )
    assert sorted(r["seed"] for r in _lines(out / "runs.jsonl")) == [0, 1]


def deaf_on_seed_1(spec: dict) -> dict:
    """The job, except that seed 1 blocks its alarm and hangs (as native code would)."""
    if spec["seed"] == 1:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
        time.sleep(600)
    return run_job(spec)


@pytest.mark.timeout(300)
def test_a_job_deaf_to_its_time_limit_has_its_worker_killed(tmp_path, monkeypatch):
    from mount_env.benchmark import jobs

    monkeypatch.setattr(jobs, "KILL_GRACE_S", 2.0)
    specs = [
        JobSpec("random", seed, 40, "", mount_env.__version__, problem="paper") for seed in range(3)
    ]
    store = RunStore(tmp_path / "runs.jsonl")
    start = time.monotonic()
    expected = "random seed 1 on problem paper: ran longer than its time limit of 15 s"
    with pytest.raises(JobsFailed, match=expected + r" \(--job-timeout\); its worker was killed"):
        execute(specs, store, workers=2, progress=False, job=deaf_on_seed_1, job_timeout=15.0)
    assert time.monotonic() - start < 120
    assert sorted(r["seed"] for r in _lines(store.path)) == [0, 2]


def hang_on_seed_0(spec: dict) -> dict:
    """The job, except that seed 0 sleeps for ever, swallowing every Exception."""
    while spec["seed"] == 0:
        try:
            time.sleep(1)
        except Exception:
            pass
    return run_job(spec)


@pytest.mark.timeout(120)
def test_an_in_process_job_is_stopped_at_its_time_limit(tmp_path):
    specs = [
        JobSpec("random", seed, 40, "", mount_env.__version__, problem="paper") for seed in (0, 1)
    ]
    store = RunStore(tmp_path / "runs.jsonl")
    handler = signal.getsignal(signal.SIGALRM)
    with pytest.raises(JobsFailed, match="random seed 0 on problem paper: ran longer than its time "
                       "limit of 2 s"):  # fmt: skip
        execute(specs, store, workers=1, progress=False, job=hang_on_seed_0, job_timeout=2.0)
    assert [r["seed"] for r in _lines(store.path)] == [1]
    assert signal.getsignal(signal.SIGALRM) is handler  # the caller's alarm is left as it was


@pytest.mark.timeout(300)
@pytest.mark.parametrize(
    ("signum", "group"),
    [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGINT, True)],
    ids=["SIGTERM", "SIGINT-to-the-process", "Ctrl-C-to-the-group"],
)
def test_a_signal_stops_the_workers_at_once_and_keeps_the_finished_runs(
    site, tmp_path, signum, group
):
    out = tmp_path / "cmp"
    flags = ("--optimizers", "h-slow,h-hang", "--seeds", "2", "--workers", "2")
    process = subprocess.Popen(
        _compare(site, out, *flags),
        cwd=ROOT,
        env=_environment(site),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 180
        while len(_lines(out / "runs.jsonl")) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert len(_lines(out / "runs.jsonl")) == 2, "the h-slow runs finished"
        time.sleep(1.0)  # both workers are now in h-hang's endless tell
        children = psutil.Process(process.pid).children(recursive=True)
        assert children, "the pool's workers"
        if group:
            os.killpg(process.pid, signum)
        else:
            process.send_signal(signum)
        _, stderr = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr
    name = signal.Signals(signum).name
    assert f"interrupted by {name}: stopped the workers; 2 run(s) finished" in stderr
    _, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, f"orphaned: {alive}"
    assert sorted(r["optimizer"] for r in _lines(out / "runs.jsonl")) == ["h-slow", "h-slow"]


# --- a full disk ------------------------------------------------------------------------------


def test_a_full_disk_ends_in_an_error_line_and_no_table_without_its_plots(
    tmp_path, monkeypatch, capsys
):
    from mount_env.benchmark import report

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "x.png"))

    monkeypatch.setattr(report, "_save", full)
    out = tmp_path / "cmp"
    argv = ["--env", "mount_env/EngineMount-v0", "--optimizers", "random", "--budget", "30"]
    code = comparison.main(
        [*argv, "--seeds", "2", "--workers", "1", "--no-progress", "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"error: --out {out}: cannot write" in err and "No space left on device" in err
    assert not (out / "results.md").exists()
    assert len(_lines(out / "runs.jsonl")) == 2


# --- paths the file system refuses ------------------------------------------------------------

LONG = "/tmp/" + "a" * 300


@pytest.mark.parametrize(
    "module",
    [
        "mount_env.benchmark.comparison",
        "mount_env.benchmark.best_known",
        "mount_env.benchmark.paper",
        "mount_env.benchmark.amortized",
    ],
)
def test_an_out_path_with_an_overlong_part_is_an_error_line(module, capsys):
    import importlib

    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as stop:
        main(["--out", LONG])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert "argument --out:" in err and "is 300 bytes long" in err and "Traceback" not in err


def test_a_design_path_with_an_overlong_part_is_an_error_line(capsys):
    from mount_env.__main__ import main

    assert main(["evaluate", LONG + "/design.json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: design ") and "is 300 bytes long" in err
