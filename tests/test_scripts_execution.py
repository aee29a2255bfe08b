"""Where the jobs run: an unreachable or worker-less Dask scheduler ends in time with exit 2, a
killed pool worker costs nothing, workers are warm before their first timed job, and two
processes on one store never run a job twice. Only loopback addresses are used."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import mount_env
from mount_env.benchmark import RunStore, check_record
from mount_env.benchmark.jobs import JobsFailed, JobSpec, execute, run_job

ROOT = Path(__file__).resolve().parents[1]
ENV = "mount_env/EngineMount-v0"
SCRIPTS = {
    "compare": [
        "experiments/compare.py",
        "--env",
        ENV,
        "--optimizers",
        "random",
        "--budget",
        "40",
        "--seeds",
        "1",
    ],
    "reproduce_paper": [
        "experiments/reproduce_paper.py",
        "--budget",
        "40",
        "--seeds",
        "1",
        "--runs",
        "1",
    ],
    "best_known": ["experiments/best_known.py", "--env", ENV, "--budget", "40", "--starts", "1"],
}


# The scripts share their Dask start-up code: make test starts compare.py, make test-long all three.
SCRIPT_PARAMS = [
    pytest.param(name, marks=[] if name == "compare" else [pytest.mark.slow]) for name in SCRIPTS
]


def _script(name: str, tmp_path: Path, *flags: str) -> subprocess.CompletedProcess:
    command, *rest = SCRIPTS[name]
    out = tmp_path / ("best_known.json" if name == "best_known" else "out")
    return subprocess.run(
        [sys.executable, command, *rest, "--no-progress", "--out", str(out), *flags],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


# --- an unusable scheduler -------------------------------------------------------------------


@pytest.fixture
def silent_server():
    """A loopback address that accepts connections and never answers."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join()
    for conn in held:
        conn.close()
    server.close()


@pytest.fixture(scope="module")
def workerless_scheduler():
    """A real distributed.Scheduler on loopback with no worker."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=0, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", SCRIPT_PARAMS)
def test_a_silent_scheduler_ends_in_time_with_exit_2(tmp_path, silent_server, name):
    start = time.monotonic()
    result = _script(name, tmp_path, "--scheduler", silent_server, "--connect-timeout", "1.5")
    assert time.monotonic() - start < 60
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert f"--scheduler {silent_server}: no Dask scheduler answered within 1.5 s" in result.stderr
    assert "(--connect-timeout)" in result.stderr


@pytest.mark.timeout(300)
def test_a_refused_connection_ends_in_time_with_exit_2(tmp_path):
    with socket.socket() as sock:  # a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    result = _script("compare", tmp_path, "--scheduler", address, "--connect-timeout", "1")
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "(--connect-timeout)" in result.stderr


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", SCRIPT_PARAMS)
def test_a_scheduler_without_workers_ends_in_time_with_exit_2(tmp_path, workerless_scheduler, name):
    start = time.monotonic()
    result = _script(name, tmp_path, "--scheduler", workerless_scheduler, "--worker-timeout", "1.5")
    assert time.monotonic() - start < 60
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert "no Dask worker joined the scheduler within 1.5 s (--worker-timeout)" in result.stderr


# --- a killed pool worker --------------------------------------------------------------------

MARKERS = "MOUNT_ENV_TEST_MARKERS"


def die_once_on_seed_1(spec: dict) -> dict:
    """The job, except that the worker running seed 1 kills itself (SIGKILL) the first time."""
    marker = Path(os.environ[MARKERS]) / "died"
    if spec["seed"] == 1 and not marker.exists():
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    return run_job(spec)


def die_always_on_seed_1(spec: dict) -> dict:
    if spec["seed"] == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_job(spec)


def _specs(n: int) -> list[JobSpec]:
    return [JobSpec("random", seed, 400, ENV, mount_env.__version__) for seed in range(n)]


@pytest.mark.timeout(300)
def test_a_killed_pool_worker_is_replaced_and_its_job_resubmitted(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(MARKERS, str(tmp_path))
    store = RunStore(tmp_path / "runs.jsonl")
    report = execute(_specs(4), store, workers=2, progress=False, job=die_once_on_seed_1)
    assert (tmp_path / "died").exists(), "a worker was killed"
    assert report.ran == 4
    assert "a local worker process died; resubmitting" in capsys.readouterr().err
    lines = store.path.read_text().splitlines()
    assert sorted(json.loads(line)["seed"] for line in lines) == [0, 1, 2, 3]
    serial = [run_job(spec.to_dict()) for spec in _specs(4)]
    assert [r["best_value"] for r in report.records] == [r["best_value"] for r in serial]


@pytest.mark.slow  # a pool rebuilt twice; make test keeps the replaced worker's resubmission
@pytest.mark.timeout(300)
def test_a_job_that_always_kills_its_worker_fails_clearly_and_keeps_the_rest(tmp_path):
    store = RunStore(tmp_path / "runs.jsonl")
    with pytest.raises(JobsFailed, match=f"random seed 1 on {ENV}: killed its worker process 4"):
        execute(_specs(3), store, workers=2, progress=False, job=die_always_on_seed_1)
    kept = [json.loads(line) for line in store.path.read_text().splitlines()]
    assert sorted(r["seed"] for r in kept) == [0, 2]
    [failure] = [json.loads(line) for line in store.failures_path.read_text().splitlines()]
    assert (failure["optimizer"], failure["seed"], failure["problem"]) == ("random", 1, "paper")
    for record in kept:
        check_record(record)


# --- warm workers ----------------------------------------------------------------------------


def report_if_warm(spec: dict) -> dict:
    """The job, noting first whether this worker had loaded the compiled kernels already."""
    import numba

    # A pool worker keeps to one kernel thread (two workers on two cores), so the serial kernel
    # is the one its jobs run, and it must be compiled before the first timed job.
    fast = sys.modules.get("mount_env._fast")
    warm = fast is not None and bool(fast._design_serial.signatures)
    warm = warm and numba.get_num_threads() == 1
    note = Path(os.environ[MARKERS]) / f"seed{spec['seed']}-pid{os.getpid()}.json"
    note.write_text(json.dumps(warm))
    return run_job(spec)


@pytest.mark.timeout(300)
def test_pool_workers_are_warm_before_their_first_timed_job(tmp_path, monkeypatch):
    notes = tmp_path / "notes"
    notes.mkdir()
    monkeypatch.setenv(MARKERS, str(notes))
    store = RunStore(tmp_path / "runs.jsonl")
    execute(_specs(4), store, workers=2, progress=False, job=report_if_warm)
    seen = {path.name: json.loads(path.read_text()) for path in notes.iterdir()}
    assert len(seen) == 4 and all(seen.values()), seen


# --- two processes on one store --------------------------------------------------------------


@pytest.mark.slow  # two long runs; the store's lock is refused in-process in make test
@pytest.mark.timeout(300)
def test_two_processes_on_one_store_never_run_a_job_twice(tmp_path):
    out = tmp_path / "cmp"
    command = [
        sys.executable, "experiments/compare.py", "--env", ENV, "--optimizers", "aca",
        "--budget", "20000",
        "--seeds", "6", "--workers", "1", "--no-progress", "--out", str(out),
    ]  # fmt: skip
    first = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not (out / "runs.jsonl.lock").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    second = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=200)
    first_still_running = first.poll() is None
    _, first_err = first.communicate(timeout=200)
    assert first.returncode == 0, first_err.decode()
    if first_still_running:
        assert second.returncode == 2, second.stderr
        assert "is in use by another run" in second.stderr
    else:  # the first finished before the second started: the second skips everything
        assert second.returncode in (0, 2), second.stderr
    keys = [json.loads(line)["key"] for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(keys) == len(set(keys)) == 6
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
