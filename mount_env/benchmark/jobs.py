"""Jobs: one optimiser run with one seed on one environment, and the executors that run them.

The same :func:`run_job` runs serially in-process, on a local process pool, or on a Dask cluster
through ``Client.get_executor()``; the record depends only on the job, never on where it ran
(wall time aside).

A job's key covers everything that decides its result: the optimiser, its *fully resolved*
options (defaults included, so changing a default makes new runs), the distribution and version
that provide the optimiser, the seed, the budget, the environment and the mount-env version.
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures as cf
import datetime
import errno
import functools
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import shlex
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager, nullcontext
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mount_env._checks import long_path, short_path
from optimizers.base import to_jsonable

from . import provenance
from .store import RunStore, StoreError

__all__ = [
    "DEFAULT_CONNECT_TIMEOUT_S",
    "DEFAULT_JOB_TIMEOUT_S",
    "DEFAULT_WORKER_TIMEOUT_S",
    "ExecutionReport",
    "JobFailure",
    "JobSpec",
    "JobTimeout",
    "JobsFailed",
    "RunInterrupted",
    "SchedulerError",
    "add_execution_arguments",
    "check_record",
    "compress_trace",
    "connect_scheduler",
    "execute",
    "execute_in",
    "execution_of",
    "execution_settings",
    "expand_trace",
    "guarded",
    "invoked_as",
    "open_output",
    "optimizer_label",
    "out_path",
    "positive_flag",
    "positive_seconds",
    "result_provenance",
    "run_job",
    "spec_key",
    "verifying_main",
    "warm_up",
]

DEFAULT_CONNECT_TIMEOUT_S = 10.0
DEFAULT_WORKER_TIMEOUT_S = 60.0
DEFAULT_JOB_TIMEOUT_S = 3600.0
"""A job's time limit unless ``--job-timeout``: six times the longest committed run (cmaes at
150 000 evaluations in ``results/best_known_runs.jsonl``, 575 s), so only a hung job meets it."""
KILL_GRACE_S = 30.0
"""How long past its time limit a pool job may take to stop (the limit is an alarm in its
worker) before the pool's workers are killed: a job stuck in native code never sees the alarm."""
MAX_FRUITLESS_POOL_RESTARTS = 3
"""A local pool that breaks this many times more in a row without finishing a job gives up."""
MAX_WORKER_DEATHS_PER_JOB = 3
"""A job running when its worker died this many times more is given up (it kills its worker)."""

KEY_FIELDS = (
    "optimizer",
    "resolved_options",
    "provider",
    "seed",
    "budget",
    "env_id",
    "problem",
    "version",
)
"""What a run's key hashes. The options as written are not among them: ``aca`` and
``aca(p_m=0.05)`` resolve to the same run."""


def spec_key(fields: Mapping[str, Any]) -> str:
    """The store key of a job (or of a record, which holds the job's fields)."""
    identity = {name: to_jsonable(fields[name]) for name in KEY_FIELDS}
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


ENV_PROBLEMS = {"mount_env/EngineMount-v0": "paper"}
"""The problem an environment id (made with no arguments) is; other envs are named by their id."""


def problem_of(env_id: str) -> str:
    """The problem name a job on ``env_id`` records (``paper`` for the default environment)."""
    return ENV_PROBLEMS.get(env_id, env_id)


def job_dim(env_id: str, problem: str) -> int:
    """The optimiser's ``dim``: the environment's action dimension, or the problem's."""
    if env_id:
        return action_dim(env_id)
    from mount_env import problems

    return problems.get(problem).dim


@functools.cache
def action_dim(env_id: str) -> int:
    """The action dimension of a registered environment (the optimiser's ``dim``)."""
    import gymnasium as gym

    import mount_env  # noqa: F401  (registers the environments)

    env = gym.make(env_id)
    try:
        return int(np.prod(env.action_space.shape))
    finally:
        env.close()


@functools.cache
def _provider_of(name: str, cls: type) -> tuple[str, str]:
    from optimizers.registry import provider

    del cls  # part of the cache key only: a re-registered name is looked up again
    return provider(name)


def _provider(name: str) -> tuple[str, str]:
    from optimizers.registry import get

    return _provider_of(name, get(name))


def optimizer_label(name: str, options: Mapping[str, Any]) -> str:
    """``name`` or ``name(k=v, ...)``: how a configuration is written on the command line and
    shown in the tables."""
    if not options:
        return name
    return f"{name}(" + ", ".join(f"{k}={v!r}" for k, v in options.items()) + ")"


@dataclass(frozen=True)
class JobSpec:
    """What identifies a run: a rerun with the same key is skipped.

    A job runs either on an environment (``env_id``; ``problem`` is then filled in with the
    problem that environment is, see :func:`problem_of`) or on a registered problem through its
    normalised objective and ``optimizers.minimize`` (``env_id`` empty, ``problem`` its name), so
    that constraint-handling optimisers get the constraints. ``options`` are the options as given;
    ``resolved_options`` (every option, defaults included,
    validated by the optimiser's ``resolve_options``) and ``provider`` (distribution, version) are
    filled in on construction when not given.
    """

    optimizer: str
    seed: int
    budget: int
    env_id: str
    version: str
    options: dict[str, Any] = field(default_factory=dict)
    resolved_options: dict[str, Any] | None = None
    provider: tuple[str, str] | None = None
    problem: str = ""

    def __post_init__(self) -> None:
        if not self.env_id and not self.problem:
            raise ValueError("a job needs an env_id or a problem")
        if self.env_id and not self.problem:
            object.__setattr__(self, "problem", problem_of(self.env_id))
        if self.resolved_options is None or self.provider is None:
            from optimizers.registry import get

            cls = get(self.optimizer)
            resolved = cls.resolve_options(
                dict(self.options), dim=job_dim(self.env_id, self.problem), budget=int(self.budget)
            )
            object.__setattr__(self, "resolved_options", to_jsonable(resolved))
            object.__setattr__(self, "provider", _provider(self.optimizer))
        object.__setattr__(self, "provider", tuple(str(p) for p in self.provider))

    @property
    def label(self) -> str:
        return optimizer_label(self.optimizer, self.options)

    def to_dict(self) -> dict[str, Any]:
        return {
            "optimizer": self.optimizer,
            "options": to_jsonable(self.options),
            "resolved_options": to_jsonable(self.resolved_options),
            "provider": list(self.provider),
            "seed": int(self.seed),
            "budget": int(self.budget),
            "env_id": self.env_id,
            "problem": self.problem,
            "version": self.version,
        }

    @property
    def key(self) -> str:
        return spec_key(self.to_dict())


# --- the record schema ---------------------------------------------------------------------


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _finite_list(value: Any) -> bool:
    return isinstance(value, list) and all(_is_finite(v) for v in value)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_SCHEMA: dict[str, tuple[Callable[[Any], bool], str]] = {
    "key": (lambda v: isinstance(v, str), "a string"),
    "optimizer": (lambda v: isinstance(v, str) and bool(v), "a non-empty string"),
    "options": (lambda v: isinstance(v, dict), "an object"),
    "resolved_options": (lambda v: isinstance(v, dict), "an object"),
    "provider": (
        lambda v: isinstance(v, list) and len(v) == 2 and all(isinstance(p, str) for p in v),
        "[distribution, version]",
    ),
    "seed": (lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    "budget": (lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    "env_id": (lambda v: isinstance(v, str), "a string (empty for a problem job)"),
    "problem": (lambda v: isinstance(v, str) and bool(v), "a non-empty string"),
    "version": (lambda v: isinstance(v, str), "a string"),
    "feasible_found": (lambda v: isinstance(v, bool), "true or false"),
    "best_value": (
        lambda v: v is None or _is_finite(v),
        "null (no feasible design) or a finite number",
    ),
    "best_design": (lambda v: v is None or _finite_list(v), "null or a list of finite numbers"),
    "best_x": (lambda v: _finite_list(v) and len(v) > 0, "a non-empty list of finite numbers"),
    "evaluations": (lambda v: _is_int(v) and v >= 1, "an integer >= 1"),
    "wall_time_s": (lambda v: _is_finite(v) and v >= 0, "a finite number >= 0"),
    "trace": (
        lambda v: (
            isinstance(v, list)
            and all(isinstance(p, list) and len(p) == 2 for p in v)
            and all(_is_int(p[0]) and _is_finite(p[1]) for p in v)
        ),
        "a list of [evaluations, finite best feasible value] pairs",
    ),
}


def check_record(record: Mapping[str, Any]) -> None:
    """The one schema of a stored run; raises ValueError saying what is wrong.

    Every field must be present with its type and range; ``best_value`` is the best *feasible*
    value (null, with an empty trace, when ``feasible_found`` is false); the trace of the best
    feasible so far must be consistent with it and the evaluations; and the key must be the hash
    of the record's own job fields.
    """
    for name, (ok, what) in _SCHEMA.items():
        if name not in record:
            raise ValueError(f"missing field {name!r}")
        if not ok(record[name]):
            raise ValueError(f"field {name!r} must be {what}, got {_short(record[name])}")
    if record["evaluations"] > record["budget"]:
        raise ValueError(
            f"'evaluations' {record['evaluations']} exceeds the budget {record['budget']}"
        )
    if not record["env_id"] and not record["problem"]:
        raise ValueError("'env_id' and 'problem' are both empty")
    trace = record["trace"]
    if not record["feasible_found"]:
        if record["best_value"] is not None or trace:
            raise ValueError(
                "a record with 'feasible_found' false needs 'best_value' null and an empty 'trace'"
            )
        if record["key"] != spec_key(record):
            raise ValueError(
                f"'key' {record['key']!r} is not the hash of the record's job ({spec_key(record)})"
            )
        return
    if record["best_value"] is None or not trace:
        raise ValueError(
            "a record with 'feasible_found' true needs a finite 'best_value' and a non-empty "
            "'trace'"
        )
    counts = [p[0] for p in trace]
    values = [p[1] for p in trace]
    if counts[0] < 1 or any(b <= a for a, b in itertools.pairwise(counts)):
        raise ValueError("'trace' evaluation counts must start at >= 1 and increase")
    if counts[-1] != record["evaluations"]:
        raise ValueError(
            f"'trace' ends at {counts[-1]} evaluations, not at 'evaluations' "
            f"{record['evaluations']}"
        )
    if any(b > a for a, b in itertools.pairwise(values)):
        raise ValueError("'trace' best-so-far values must not increase")
    if values[-1] != record["best_value"]:
        raise ValueError(
            f"'trace' ends at {values[-1]!r}, not at 'best_value' {record['best_value']!r}"
        )
    expected = spec_key(record)
    if record["key"] != expected:
        raise ValueError(
            f"'key' {record['key']!r} is not the hash of the record's job ({expected})"
        )


# --- traces --------------------------------------------------------------------------------


def feasible_trace(values: np.ndarray, feasible: np.ndarray) -> list[list[float]]:
    """The compressed trace of the best *feasible* value so far; empty if none was feasible.

    Evaluations before the first feasible one have no best feasible value and are left out.
    """
    values = np.asarray(values, dtype=float)
    masked = np.where(np.asarray(feasible, dtype=bool), values, np.inf)
    points = compress_trace(np.minimum.accumulate(masked))
    return [p for p in points if np.isfinite(p[1])]


def compress_trace(best_so_far: np.ndarray) -> list[list[float]]:
    """(evaluations used, best so far) at every improvement and at the end: lossless and short."""
    best = np.asarray(best_so_far, dtype=float)
    if best.size == 0:
        return []
    changes = np.flatnonzero(np.r_[True, best[1:] != best[:-1]])
    points = [[int(i + 1), float(best[i])] for i in changes]
    if points[-1][0] != best.size:
        points.append([int(best.size), float(best[-1])])
    return points


def expand_trace(trace: Sequence[Sequence[float]], length: int) -> np.ndarray:
    """Best so far after 1 … length evaluations (NaN before the first)."""
    out = np.full(length, np.nan)
    if not trace:  # a run that found no feasible design: no best so far at any count
        return out
    for (count, value), following in zip(trace, [*trace[1:], [length + 1, np.nan]], strict=True):
        start, stop = int(count) - 1, min(int(following[0]) - 1, length)
        out[start:stop] = value
    if trace:
        last_count = int(trace[-1][0])
        out[last_count - 1 :] = trace[-1][1]
    return out


# --- one job -------------------------------------------------------------------------------


@contextmanager
def _torch_threads(kind: str) -> Iterator[None]:
    """RL runs use one torch thread: results then do not depend on the machine's core count."""
    if kind != "rl":
        yield
        return
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    """One BLAS thread during a job, wherever it runs.

    Jobs already run one per core; BLAS threads on top of them contend, and the small dense
    algebra of CMA-ES (an eigendecomposition of the dim × dim covariance every few generations)
    then runs 4–8 times slower (cmaes on i4-car at 3100 evaluations: 9.3 s with two OpenBLAS
    threads, 2.0 s with one, on this 2-core machine). The same limit on every executor keeps
    their results alike.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def run_job(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one job and return its JSON record. Top-level, so that every executor can pickle it.

    The worker first resolves the job itself: a worker with another mount-env or plugin version
    (a Dask node set up differently) refuses the job rather than store a run under a wrong key.
    """
    import gymnasium as gym

    import mount_env
    import optimizers

    job = JobSpec(**spec)
    here = JobSpec(
        job.optimizer,
        job.seed,
        job.budget,
        job.env_id,
        job.version,
        job.options,
        problem=job.problem,
    )
    if mount_env.__version__ != job.version or here.key != job.key:
        raise RuntimeError(
            f"this worker cannot run job {job.label} seed {job.seed} as planned: it has "
            f"mount-env {mount_env.__version__} and {here.provider[0]} {here.provider[1]}, "
            f"the job was planned with mount-env {job.version} and {job.provider[0]} "
            f"{job.provider[1]} (options {here.resolved_options} vs {job.resolved_options})"
        )
    kind = optimizers.get(job.optimizer).kind
    problem = None
    if job.env_id:
        env = gym.make(job.env_id)
        try:
            with _torch_threads(kind), _one_blas_thread():
                result = optimizers.run(
                    job.optimizer, env, budget=job.budget, seed=job.seed, **job.options
                )
        finally:
            env.close()
    else:
        from mount_env import problems

        problem = problems.get(job.problem)
        with _one_blas_thread():
            result = optimizers.minimize(
                job.optimizer, problem, problem.dim, budget=job.budget, seed=job.seed, **job.options
            )
    if to_jsonable(dict(result.options)) != job.resolved_options:
        raise RuntimeError(
            f"{job.label}: the run used options {to_jsonable(dict(result.options))}, but the "
            f"job resolved them to {job.resolved_options}"
        )
    return {"key": job.key, **job.to_dict(), **_outcome(result, problem)}


def _outcome(result: Any, problem: Any) -> dict[str, Any]:
    """The record fields of a run: best feasible value, design and trace, in display units."""
    found = bool(result.feasible_found)
    if result.n_constraints:
        trace = feasible_trace(result.objective_values, result.feasible)
    else:
        trace = compress_trace(result.history[:, 2])
    x = result.best_feasible_x if found else result.best_x
    design = result.best_feasible_design if found else None
    if design is None and found and problem is not None:
        design = problem.space.to_physical(np.asarray(x)[None, :])[0]
    return {
        "feasible_found": found,
        "best_value": float(result.best_feasible_value) if found else None,
        "best_design": None if design is None else np.asarray(design, dtype=float).tolist(),
        "best_x": np.asarray(x, dtype=float).tolist(),
        "evaluations": int(result.evaluations),
        "wall_time_s": float(result.wall_time_s),
        "trace": trace,
    }


def warm_up(
    env_ids: Sequence[str],
    rl: bool = False,
    problem_names: Sequence[str] = (),
    optimizer_names: Sequence[str] = (),
) -> None:
    """Load what a worker's first job would otherwise pay for inside its timed run (and its
    time limit).

    Imports the package and the jobs' optimisers (the first registry lookup loads the plugins:
    seconds), builds each environment and scores a batch of one and a batch of 64 designs
    (compiling the kernel the worker's thread count selects), scores each problem the same way
    (with its gradient too for gradient optimisers), and imports torch and SB3 for RL jobs.
    """
    import gymnasium as gym

    import mount_env  # noqa: F401
    import optimizers

    gradient = False
    for name in optimizer_names:
        gradient |= optimizers.get(name).kind == "gradient"
    if problem_names:
        from mount_env import problems

        for name in problem_names:
            problem = problems.get(name)
            for n in (1, 64):
                problem(np.zeros((n, problem.dim)))
                if gradient:  # the gradient kernel compiles apart from the value kernel
                    problem.value_and_gradient(np.zeros((n, problem.dim)))

    for env_id in env_ids:
        env = gym.make(env_id)
        try:
            env.reset(seed=0)
            batch = getattr(env.unwrapped, "reward_batch", None)
            space = env.action_space
            for n in (1, 64):
                actions = np.zeros((n, *space.shape), dtype=space.dtype)
                if callable(batch):
                    batch(actions)
                else:
                    env.step(actions[0])
        finally:
            env.close()
    if rl:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401


_STARTED: Any = None
"""In a pool worker, the queue on which it tells the parent each job's key as the job starts."""


def _worker_init(
    env_ids: Sequence[str],
    rl: bool,
    problem_names: Sequence[str],
    optimizer_names: Sequence[str],
    started: Any = None,
) -> None:
    # Two worker processes on two cores: each keeps to one compiled-kernel thread. numba fixes
    # NUMBA_NUM_THREADS when it is imported (possibly while this job's arguments were unpickled),
    # so setting the variable here can clash with threads already launched; the runtime limit
    # is the supported switch, and the kernel's results do not depend on the thread count.
    import numba

    # A Ctrl-C reaches the whole process group: the parent alone decides, and stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    numba.set_num_threads(1)
    warm_up(env_ids, rl, problem_names, optimizer_names)
    global _STARTED
    _STARTED = started


class SchedulerError(ValueError):
    """The Dask scheduler given with ``--scheduler`` cannot be used (the scripts exit 2)."""


async def _identity(address: str, timeout: float) -> dict[str, Any]:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def connect_scheduler(address: str, *, connect_timeout: float, worker_timeout: float) -> Any:
    """A ``distributed.Client`` on ``address`` with at least one worker, or SchedulerError.

    Distributed's own ``timeout`` does not bound a peer that accepts the connection and never
    answers, so the scheduler is first asked for its identity under a hard deadline.
    """
    from distributed import Client

    def bounded() -> Any:
        return asyncio.wait_for(_identity(address, connect_timeout), connect_timeout)

    try:
        identity = asyncio.run(bounded())
    except (asyncio.TimeoutError, OSError) as error:  # silent, refused or unreachable
        detail = f": {error}" if str(error) else ""
        raise SchedulerError(
            f"--scheduler {address}: no Dask scheduler answered within {connect_timeout:g} s "
            f"(--connect-timeout){detail}"
        ) from None
    except Exception as error:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({error})") from None
    if not isinstance(identity, dict) or identity.get("type") != "Scheduler":
        raise SchedulerError(f"--scheduler {address}: the peer is not a Dask scheduler")
    try:
        client = Client(address, timeout=f"{connect_timeout}s")
    except (OSError, asyncio.TimeoutError, TimeoutError) as error:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({error})") from None
    try:
        client.wait_for_workers(1, timeout=worker_timeout)
    except (asyncio.TimeoutError, TimeoutError):
        client.close()
        raise SchedulerError(
            f"--scheduler {address}: no Dask worker joined the scheduler within "
            f"{worker_timeout:g} s (--worker-timeout)"
        ) from None
    return client


@dataclass
class ExecutionReport:
    records: list[dict[str, Any]]
    """The records of every requested job, in the order of the specs."""
    ran: int
    skipped: int
    repaired_lines: list[int]
    rejected: list[tuple[int, str]] = field(default_factory=list)
    """(line, reason) of every stored line set aside on load; their runs were redone."""


Warm = tuple[tuple[str, ...], bool, tuple[str, ...], tuple[str, ...]]
"""What :func:`warm_up` loads: environment ids, RL or not, problems, optimisers."""


def _kinds(specs: Sequence[JobSpec]) -> set[str]:
    from optimizers.registry import get

    return {get(spec.optimizer).kind for spec in specs}


# --- failures, time limits and signals ------------------------------------------------------


class JobTimeout(BaseException):
    """Raised inside a job that ran past its time limit.

    A BaseException, so that a plugin's ``except Exception`` cannot swallow it; ``args`` is
    (limit in seconds, whether the worker had to be killed).
    """


def _timed_job(
    job: Callable[[dict[str, Any]], dict[str, Any]], limit: float | None, spec: dict[str, Any]
) -> dict[str, Any]:
    """``job(spec)`` under an alarm of ``limit`` seconds, where it runs (a pool worker, or this
    process); without a limit off the main thread (a Dask worker), where no alarm can be set.

    A pool worker first tells the parent that the job started (its warm-up is not the job's
    time), so that the parent's own deadline, for a job deaf to the alarm, starts there too."""
    if _STARTED is not None:
        _STARTED.put(spec_key(spec))
    if limit is None or threading.current_thread() is not threading.main_thread():
        return job(spec)

    def expire(signum: int, frame: Any) -> None:
        raise JobTimeout(limit, False)

    previous = signal.signal(signal.SIGALRM, expire)
    start = time.monotonic()
    outer, interval = signal.setitimer(signal.ITIMER_REAL, limit)
    try:
        return job(spec)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if outer > 0:  # the caller's own alarm (pytest-timeout's): re-armed for what is left
            left = max(outer - (time.monotonic() - start), 1e-3)
            signal.setitimer(signal.ITIMER_REAL, left, interval)


def _error_line(error: BaseException | str) -> str:
    """One line for a failure: the error's type and message, as a traceback's last line."""
    if isinstance(error, str):
        return error
    if isinstance(error, JobTimeout):
        limit, killed = error.args
        how = "its worker was killed" if killed else "stopped"
        return f"ran longer than its time limit of {limit:g} s (--job-timeout); {how}"
    text = " ".join(str(error).split())
    line = f"{type(error).__name__}: {text}" if text else type(error).__name__
    return line if len(line) <= 400 else line[:397] + "..."


@dataclass(frozen=True)
class JobFailure:
    """A job that ended without a run to store, and the last line of its error."""

    spec: JobSpec
    error: str

    def describe(self) -> str:
        target = self.spec.env_id or f"problem {self.spec.problem}"
        return f"{self.spec.label} seed {self.spec.seed} on {target}: {self.error}"

    def to_dict(self) -> dict[str, Any]:
        return {
            "key": self.spec.key,
            "optimizer": self.spec.label,
            "seed": int(self.spec.seed),
            "problem": self.spec.problem,
            "env_id": self.spec.env_id,
            "budget": int(self.spec.budget),
            "error": self.error,
            "time": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        }


class JobsFailed(RuntimeError):
    """Some jobs failed (each recorded in the store's failures file); every other job finished
    and is stored. The scripts exit 1 with this message."""

    def __init__(self, failures: Sequence[JobFailure], finished: int, store: RunStore) -> None:
        self.failures = list(failures)
        lines = [
            f"{len(self.failures)} job(s) failed; the {finished} other run(s) of this call "
            f"finished and are stored in {store.path}; the failures are recorded in "
            f"{store.failures_path}:",
            *(f"  {failure.describe()}" for failure in self.failures),
        ]
        super().__init__("\n".join(lines))


class RunInterrupted(BaseException):
    """SIGINT or SIGTERM stopped a run: the workers are stopped, every finished run is stored.

    ``status`` is the exit code a shell gives a process ended by that signal (130, 143).
    """

    def __init__(self, signum: int, finished: int, left: int, path: Path) -> None:
        self.signum = signum
        self.status = 128 + signum
        super().__init__(
            f"{signal.Signals(signum).name}: stopped the workers; {finished} run(s) finished "
            f"and are stored in {path}, {left} not run (the same command runs them)"
        )


class _Stop(BaseException):
    pass


@contextmanager
def _stop_on_signals() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`_Stop` once; later ones are ignored while it unwinds,
    so that one Ctrl-C stops the run and a second cannot interrupt the clean-up."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stopping = False

    def stop(signum: int, frame: Any) -> None:
        nonlocal stopping
        if not stopping:
            stopping = True
            raise _Stop(signum)

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


# --- executors ------------------------------------------------------------------------------


def _stop_pool(pool: cf.ProcessPoolExecutor, clean: bool) -> None:
    """Shut a pool down: wait for idle workers after a clean round, else kill them at once.

    ``shutdown(wait=True)`` would wait for jobs still running (a hung one forever), and the
    workers would outlive this process, orphaned with the resource tracker.
    """
    if clean:
        try:
            pool.shutdown(wait=True)
            return
        except BaseException:  # a signal while idle workers are let go
            _kill_pool(pool)
            raise
    _kill_pool(pool)


def _kill_pool(pool: cf.ProcessPoolExecutor) -> None:
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(5)
        if process.is_alive():
            process.kill()
            process.join(5)


def _harvest(
    in_flight: Mapping[cf.Future, str],
    remaining: dict[str, JobSpec],
    finish: Callable[[JobSpec, dict[str, Any]], None],
    fail: Callable[[JobSpec, BaseException | str], None],
) -> list[str]:
    """Keep what finished among ``in_flight``; the keys of the jobs lost with their worker."""
    lost = []
    for future, key in in_flight.items():
        error = future.exception() if future.done() and not future.cancelled() else None
        if future.done() and not future.cancelled() and error is None:
            finish(remaining.pop(key), future.result())
        elif error is not None and not isinstance(error, BrokenProcessPool):
            fail(remaining.pop(key), error)
        else:
            lost.append(key)
    return lost


def _pool_round(
    remaining: dict[str, JobSpec],
    order: Sequence[str],
    slots: int,
    warm: Warm,
    job: Callable[[dict[str, Any]], dict[str, Any]],
    finish: Callable[[JobSpec, dict[str, Any]], None],
    fail: Callable[[JobSpec, BaseException | str], None],
    limit: float | None,
) -> list[str] | None:
    """Run ``order`` on one fresh pool with at most ``slots`` jobs in flight (so the jobs in
    flight are the ones running).

    None when the round ended normally (every job finished or failed), or because a job ignored
    its time limit by :data:`KILL_GRACE_S`: then it failed, the pool was killed and the other
    jobs in flight are left in ``remaining`` to run again. Else the keys in flight when a worker
    died (BrokenProcessPool), after keeping every job that had finished.
    """
    context = multiprocessing.get_context("spawn")
    queue = list(order)
    started_queue = context.SimpleQueue()
    pool = cf.ProcessPoolExecutor(
        slots, mp_context=context, initializer=_worker_init, initargs=(*warm, started_queue)
    )
    in_flight: dict[cf.Future, str] = {}
    started: dict[str, float] = {}
    clean = False
    try:
        while queue or in_flight:
            while queue and len(in_flight) < slots:
                try:
                    future = pool.submit(_timed_job, job, limit, remaining[queue[0]].to_dict())
                except BrokenProcessPool:  # a worker died since the last wait
                    return _harvest(in_flight, remaining, finish, fail)
                in_flight[future] = queue.pop(0)
            wait = None
            if limit is not None:
                while not started_queue.empty():
                    started[started_queue.get()] = time.monotonic()
                running = [started[k] for k in in_flight.values() if k in started]
                wait = 1.0 if len(running) < len(in_flight) else None  # poll for starts
                if running:
                    left = min(running) + limit + KILL_GRACE_S - time.monotonic()
                    wait = max(0.0, left if wait is None else min(wait, left))
            done, _ = cf.wait(in_flight, timeout=wait, return_when=cf.FIRST_COMPLETED)
            if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                return _harvest(in_flight, remaining, finish, fail)
            for future in done:
                key = in_flight.pop(future)
                error = future.exception()
                if error is None:
                    finish(remaining.pop(key), future.result())
                else:
                    fail(remaining.pop(key), error)
            if limit is not None:
                now = time.monotonic()
                stuck = [
                    f
                    for f, key in in_flight.items()
                    if key in started and now >= started[key] + limit + KILL_GRACE_S
                ]
                if stuck:  # deaf to its alarm (native code): kill the pool, rerun the others
                    for future in stuck:
                        fail(remaining.pop(in_flight.pop(future)), JobTimeout(limit, True))
                    _harvest(in_flight, remaining, finish, fail)
                    return None
        clean = True
        return None
    finally:
        _stop_pool(pool, clean)


def _run_on_pool(
    pending: Mapping[str, JobSpec],
    workers: int,
    warm: Warm,
    job: Callable[[dict[str, Any]], dict[str, Any]],
    finish: Callable[[JobSpec, dict[str, Any]], None],
    fail: Callable[[JobSpec, BaseException | str], None],
    limit: float | None,
) -> None:
    """Run the jobs on a local process pool that survives the death of a worker.

    When a worker dies (``kill -9``, a crash in native code), the pool breaks: what finished is
    kept, and the jobs that were running are resubmitted on a fresh pool, each alone, so that a
    job that kills its worker every time is found, fails after
    :data:`MAX_WORKER_DEATHS_PER_JOB` more deaths, and takes no other job with it.
    """
    remaining = dict(pending)
    deaths: dict[str, int] = {}
    fruitless = 0
    while remaining:
        fresh = [key for key in remaining if key not in deaths]
        if fresh:  # the jobs no worker death touched, side by side
            order, slots = fresh, min(workers, len(fresh))
        else:  # the suspects, one at a time: a death is then the running job's own
            order, slots = list(remaining), 1
        before = len(remaining)
        lost = _pool_round(remaining, order, slots, warm, job, finish, fail, limit)
        if lost is None:
            continue
        for key in lost:
            deaths[key] = deaths.get(key, 0) + 1
            if deaths[key] > MAX_WORKER_DEATHS_PER_JOB:
                fail(
                    remaining.pop(key),
                    f"killed its worker process {MAX_WORKER_DEATHS_PER_JOB + 1} times, the last "
                    "times running alone; given up",
                )
        progressed = len(remaining) < before
        fruitless = 0 if progressed else fruitless + 1
        if fruitless > MAX_FRUITLESS_POOL_RESTARTS:
            for key in list(remaining):
                fail(
                    remaining.pop(key),
                    f"not run: the local worker pool broke {fruitless} times in a row without "
                    "finishing a job (a worker process died each time)",
                )
            return
        if remaining:
            print(
                f"warning: a local worker process died; resubmitting {len(lost)} lost job(s) "
                "on a fresh pool (finished runs are kept)",
                file=sys.stderr,
            )


def execute(
    specs: Sequence[JobSpec],
    store: RunStore,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    description: str = "runs",
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S,
    worker_timeout: float = DEFAULT_WORKER_TIMEOUT_S,
    job_timeout: float | None = DEFAULT_JOB_TIMEOUT_S,
    job: Callable[[dict[str, Any]], dict[str, Any]] = run_job,
) -> ExecutionReport:
    """Run every spec whose key is not yet in the store, appending each record as it finishes.

    Each worker is warmed up (:func:`warm_up`) before its first job, so that the recorded wall
    times are those of the runs alone. ``job`` is the job function (a test seam).

    A job that raises, returns an invalid record, runs past ``job_timeout`` seconds (locally;
    not on Dask) or keeps killing its worker fails alone: it is recorded in the store's
    failures file, the other jobs run on, and :class:`JobsFailed` is raised at the end.
    SIGINT or SIGTERM stops the workers at once and raises :class:`RunInterrupted`; every
    finished run is in the store either way.
    """
    from tqdm import tqdm

    if store.validate is None:
        store.validate = check_record
    if job_timeout is not None:
        job_timeout = positive_seconds("job_timeout", job_timeout)
    done = store.load()
    pending = {spec.key: spec for spec in specs if spec.key not in done}
    kinds = _kinds(list(pending.values()))
    warm: Warm = (
        tuple(sorted({spec.env_id for spec in pending.values() if spec.env_id})),
        "rl" in kinds,
        tuple(sorted({spec.problem for spec in pending.values() if not spec.env_id})),
        tuple(sorted({spec.optimizer for spec in pending.values()})),
    )
    failures: list[JobFailure] = []
    finished = 0

    def fail(spec: JobSpec, error: BaseException | str) -> None:
        failure = JobFailure(spec, _error_line(error))
        store.record_failure(failure.to_dict())
        failures.append(failure)

    try:
        with (
            _stop_on_signals(),
            tqdm(
                total=len(pending),
                desc=description,
                file=sys.stderr,
                # None: tqdm's own convention, off when stderr is not a terminal (a log file)
                disable=None if progress and pending else True,
            ) as bar,
        ):

            def finish(spec: JobSpec, record: dict[str, Any]) -> None:
                nonlocal finished
                try:
                    check_record(record)
                    if record["key"] != spec.key:
                        raise ValueError(f"key {record['key']!r} is not the job's key {spec.key!r}")
                except ValueError as error:
                    fail(spec, f"returned an invalid record: {error}")
                    return
                store.append(record)
                done[record["key"]] = record
                finished += 1
                bar.update()

            if not pending:
                pass  # nothing to run: no pool, no cluster
            elif scheduler is not None:
                _run_on_dask(
                    pending, scheduler, connect_timeout, worker_timeout, warm, job, finish, fail
                )
            elif workers <= 1:
                warm_up(*warm)
                for spec in pending.values():
                    try:
                        record = _timed_job(job, job_timeout, spec.to_dict())
                    except (Exception, JobTimeout) as error:
                        fail(spec, error)
                        continue
                    finish(spec, record)
            else:
                _run_on_pool(pending, workers, warm, job, finish, fail, job_timeout)
    except _Stop as stop:
        left = len(pending) - finished - len(failures)
        raise RunInterrupted(stop.args[0], finished, left, store.path) from None
    if failures:
        raise JobsFailed(failures, finished, store)
    return ExecutionReport(
        records=[done[spec.key] for spec in specs],
        ran=len(pending),
        skipped=sum(spec.key not in pending for spec in specs),
        repaired_lines=list(store.dropped_lines),
        rejected=list(store.rejected),
    )


def _run_on_dask(
    pending: Mapping[str, JobSpec],
    scheduler: str,
    connect_timeout: float,
    worker_timeout: float,
    warm: Warm,
    job: Callable[[dict[str, Any]], dict[str, Any]],
    finish: Callable[[JobSpec, dict[str, Any]], None],
    fail: Callable[[JobSpec, BaseException | str], None],
) -> None:
    client = connect_scheduler(
        scheduler, connect_timeout=connect_timeout, worker_timeout=worker_timeout
    )
    try:
        try:
            client.run(warm_up, *warm)
        except Exception as error:
            raise SchedulerError(
                f"--scheduler {scheduler}: the workers cannot run the jobs ({error!r}); "
                "is mount-env installed where they run?"
            ) from None
        executor = client.get_executor(pure=False)
        futures = {executor.submit(job, s.to_dict()): s for s in pending.values()}
        try:
            for future in cf.as_completed(futures):
                try:
                    record = future.result()
                except Exception as error:
                    fail(futures[future], error)
                    continue
                finish(futures[future], record)
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    finally:
        client.close()


@contextmanager
def open_output(
    folder: str | os.PathLike[str], flag: str = "--out", store_name: str = "runs.jsonl"
) -> Iterator[RunStore]:
    """The run store in an output folder, checked and locked for the whole run.

    Refuses (:class:`StoreError`, naming ``flag``) an empty path, a path that is a file, a
    folder that cannot be created, a store another process holds, and a store that is not
    writable: all before any job runs.
    """
    if not str(folder).strip():
        raise StoreError(f"{flag} must not be empty; give an output folder")
    path = Path(folder)
    if why := long_path(path):
        raise StoreError(f"{flag} {short_path(path)} cannot be used: {why}")
    if path.exists() and not path.is_dir():
        raise StoreError(f"{flag} {path}: is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise StoreError(
            f"{flag} {path}: cannot create this folder ({error.strerror or error})"
        ) from None
    store = RunStore(path / store_name, validate=check_record)
    with store.locked():
        store.check_writable()
        yield store


def execute_in(
    out: Path | RunStore,
    specs: Sequence[JobSpec],
    *,
    fresh: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    description: str = "runs",
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S,
    worker_timeout: float = DEFAULT_WORKER_TIMEOUT_S,
    job_timeout: float | None = DEFAULT_JOB_TIMEOUT_S,
) -> ExecutionReport:
    """:func:`execute` on a store (emptied first when ``fresh``), saying on stderr what it set
    aside, ran and skipped: what every experiment script does.

    ``out`` is a store already opened with :func:`open_output`, or a folder, which is then
    opened (checked and locked) for the duration of this call only.
    """
    if not isinstance(out, RunStore):
        with open_output(out) as store:
            return execute_in(
                store,
                specs,
                fresh=fresh,
                workers=workers,
                scheduler=scheduler,
                progress=progress,
                description=description,
                connect_timeout=connect_timeout,
                worker_timeout=worker_timeout,
                job_timeout=job_timeout,
            )
    store = out
    if fresh and store.path.exists():
        store.path.unlink()
    try:
        report = execute(
            specs,
            store,
            workers=workers,
            scheduler=scheduler,
            progress=progress,
            description=description,
            connect_timeout=connect_timeout,
            worker_timeout=worker_timeout,
            job_timeout=job_timeout,
        )
    except (JobsFailed, RunInterrupted):
        _report_rejected(store)
        raise
    _report_rejected(store)
    print(
        f"{report.ran} run(s) executed, {report.skipped} skipped (already in {store.path})",
        file=sys.stderr,
    )
    return report


def _report_rejected(store: RunStore) -> None:
    """Say on stderr which stored lines the last load set aside (their runs were redone)."""
    report = store
    if report.rejected:
        print(
            f"{store.path.name}: removed {len(report.rejected)} torn, corrupt or invalid "
            f"line(s) (kept in {store.rejected_path.name}); their runs were redone:",
            file=sys.stderr,
        )
        for number, reason in report.rejected[:10]:
            print(f"  line {number}: {reason}", file=sys.stderr)
        if len(report.rejected) > 10:
            print(f"  … and {len(report.rejected) - 10} more", file=sys.stderr)


def positive_flag(flag: str, value: int) -> int:
    """A command-line count that must be at least 1, or the ValueError that says so."""
    if value < 1:
        raise ValueError(f"{flag} must be an integer >= 1, got {value}")
    return value


def positive_seconds(flag: str, value: float) -> float:
    """A command-line duration that must be finite and > 0, or the ValueError that says so."""
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{flag} must be a number of seconds > 0, got {value}")
    return float(value)


def out_path(text: str) -> Path:
    """argparse type of an output path: an empty one would silently mean the current folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty; give an output path")
    if why := long_path(text):
        raise argparse.ArgumentTypeError(f"{short_path(text)} cannot be used: {why}")
    return Path(text)


def add_execution_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags every experiment script shares: where jobs run and whether to start over."""
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="local worker processes, >= 1 (default: the number of cores; 1 runs in this process)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run the jobs on a Dask cluster at this address (tcp://HOST:PORT) instead",
    )
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=DEFAULT_CONNECT_TIMEOUT_S,
        metavar="SECONDS",
        help="with --scheduler: give up (exit 2) if the scheduler does not answer within this "
        f"time (default {DEFAULT_CONNECT_TIMEOUT_S:g})",
    )
    parser.add_argument(
        "--worker-timeout",
        type=float,
        default=DEFAULT_WORKER_TIMEOUT_S,
        metavar="SECONDS",
        help="with --scheduler: give up (exit 2) if no worker has joined within this time "
        f"(default {DEFAULT_WORKER_TIMEOUT_S:g})",
    )
    parser.add_argument(
        "--job-timeout",
        type=float,
        default=DEFAULT_JOB_TIMEOUT_S,
        metavar="SECONDS",
        help="give up a job that runs longer than this (local workers; it is recorded as "
        f"failed, the other jobs run on; default {DEFAULT_JOB_TIMEOUT_S:g})",
    )
    parser.add_argument("--fresh", action="store_true", help="discard runs.jsonl and start over")
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress bar on stderr (there is none anyway when stderr is not a terminal)",
    )


def execution_of(settings: Any) -> dict[str, Any]:
    """The :func:`execution_settings` keys read back from a script's settings object, ready to
    pass to :func:`execute_in` (the scripts keep them as fields of their own dataclasses)."""
    return {name: getattr(settings, name) for name in EXECUTION_KEYS}


EXECUTION_KEYS = (
    "workers",
    "scheduler",
    "connect_timeout",
    "worker_timeout",
    "job_timeout",
    "fresh",
    "progress",
)
"""The keys of :func:`execution_settings`, which :func:`execute_in` takes as keywords."""


def execution_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The checked values of :func:`add_execution_arguments`' flags (ValueError naming a flag)."""
    return {
        "workers": positive_flag("--workers", args.workers),
        "scheduler": args.scheduler,
        "connect_timeout": positive_seconds("--connect-timeout", args.connect_timeout),
        "worker_timeout": positive_seconds("--worker-timeout", args.worker_timeout),
        "job_timeout": positive_seconds("--job-timeout", args.job_timeout),
        "fresh": args.fresh,
        "progress": not args.no_progress,
    }


_COMMAND: ContextVar[str | None] = ContextVar("mount_env_command", default=None)


@contextmanager
def invoked_as(script: str, argv: Sequence[str] | None) -> Iterator[str]:
    """Within the block, :func:`result_provenance` names ``python <script> <argv>``: the command
    to retype for what the block writes (this process's own command line when ``argv`` is None,
    i.e. when the script was started from a shell)."""
    if argv is None:
        command = provenance.command_line()
    else:
        command = " ".join(["python", script, shlex.join(list(argv))]).rstrip()
    token = _COMMAND.set(command)
    try:
        yield command
    finally:
        _COMMAND.reset(token)


def result_provenance() -> dict[str, Any]:
    """:func:`provenance.collect` for a committed result: the command of the running script
    (:func:`invoked_as`), else this process's command line."""
    return provenance.collect(_COMMAND.get())


def script_main(
    parse_args: Callable[[list[str] | None], Any],
    run: Callable[[Any], Any],
    render: Callable[[Any], str],
    argv: list[str] | None,
    script: str | None = None,
) -> int:
    """A script's ``main``: ``render(run(parse_args(argv)))`` on stdout (exit code 0), or a bad
    flag's ``error: …`` line on stderr (exit code 2); see :func:`guarded` for the rest.
    ``script`` (``experiments/x.py``) names the command in the provenance of what ``run``
    writes."""

    def body() -> int:
        try:
            with invoked_as(script, argv) if script else nullcontext():
                result = run(parse_args(argv))
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        print(render(result), end="")
        return 0

    return guarded(body)


def verifying_main(
    parse_args: Callable[[list[str] | None], Any],
    verify_settings: type,
    verify: Callable[[Any], tuple[bool, str]],
    run: Callable[[Any], Any],
    render: Callable[[Any], str],
    argv: list[str] | None,
    script: str,
) -> int:
    """:func:`script_main` for a script with a ``--verify`` mode: settings of type
    ``verify_settings`` print ``verify``'s report and exit 0 when it agrees, 1 when it does not."""

    def body() -> int:
        try:
            settings = parse_args(argv)
            with invoked_as(script, argv):
                if isinstance(settings, verify_settings):
                    agrees, text = verify(settings)
                    print(text, end="")
                    return 0 if agrees else 1
                result = run(settings)
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        print(render(result), end="")
        return 0

    return guarded(body)


_FILE_SYSTEM_ERRORS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.ENAMETOOLONG}
"""Errors of the file system (not of the code) that a script reports as ``error:`` lines."""


def guarded(body: Callable[[], int]) -> int:
    """Run a script's body; what ends it early is one line on stderr and an exit code, no
    traceback: failed jobs exit 1, SIGINT 130 and SIGTERM 143 (finished runs are stored), and a
    full disk or an unusable path 2."""
    try:
        return body()
    except JobsFailed as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except RunInterrupted as error:
        print(f"interrupted by {error}", file=sys.stderr)
        return error.status
    except KeyboardInterrupt:
        print("interrupted by SIGINT", file=sys.stderr)
        return 128 + signal.SIGINT
    except OSError as error:
        if error.errno not in _FILE_SYSTEM_ERRORS:
            raise
        where = f"{error.filename}: " if error.filename else ""
        print(f"error: {where}{error.strerror or error}", file=sys.stderr)
        return 2
