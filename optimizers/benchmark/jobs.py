"""Jobs: one optimiser run with one seed on one environment, and the executors that run them.

The same :func:`run_job` runs serially in-process, on a local process pool, or on a Dask cluster
through ``Client.get_executor()``; the record depends only on the job, never on where it ran
(wall time aside).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import multiprocessing
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..base import to_jsonable
from .store import RunStore

__all__ = [
    "ExecutionReport",
    "JobSpec",
    "add_execution_arguments",
    "compress_trace",
    "execute",
    "execute_in",
    "expand_trace",
    "positive_flag",
    "run_job",
]


@dataclass(frozen=True)
class JobSpec:
    """What identifies a run: a rerun with the same spec is skipped."""

    optimizer: str
    seed: int
    budget: int
    env_id: str
    version: str
    options: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "optimizer": self.optimizer,
            "options": to_jsonable(self.options),
            "seed": int(self.seed),
            "budget": int(self.budget),
            "env_id": self.env_id,
            "version": self.version,
        }

    @property
    def key(self) -> str:
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:24]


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
    for (count, value), following in zip(trace, [*trace[1:], [length + 1, np.nan]], strict=True):
        start, stop = int(count) - 1, min(int(following[0]) - 1, length)
        out[start:stop] = value
    if trace:
        last_count = int(trace[-1][0])
        out[last_count - 1 :] = trace[-1][1]
    return out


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


def run_job(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one job and return its JSON record. Top-level, so that every executor can pickle it."""
    import gymnasium as gym

    import mount_env  # noqa: F401  (registers the environments)
    import optimizers

    job = JobSpec(**spec)
    kind = optimizers.available()[job.optimizer].kind
    env = gym.make(job.env_id)
    try:
        with _torch_threads(kind):
            result = optimizers.run(
                job.optimizer, env, budget=job.budget, seed=job.seed, **job.options
            )
    finally:
        env.close()
    return {
        "key": job.key,
        **job.to_dict(),
        "resolved_options": to_jsonable(dict(result.options)),
        "best_D_um": float(result.best_value),
        "best_design": None if result.best_design is None else result.best_design.tolist(),
        "best_x": result.best_x.tolist(),
        "evaluations": int(result.evaluations),
        "wall_time_s": float(result.wall_time_s),
        "trace": compress_trace(result.history[:, 2]),
    }


@dataclass
class ExecutionReport:
    records: list[dict[str, Any]]
    """The records of every requested job, in the order of the specs."""
    ran: int
    skipped: int
    repaired_lines: list[int]


def _worker_init() -> None:
    # Two worker processes on two cores: each keeps to one compiled-kernel thread.
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")


@contextmanager
def _executor(workers: int, scheduler: str | None) -> Iterator[cf.Executor | None]:
    if scheduler is not None:
        from distributed import Client

        client = Client(scheduler, timeout="30s")
        try:
            yield client.get_executor(pure=False)
        finally:
            client.close()
    elif workers <= 1:
        yield None
    else:
        context = multiprocessing.get_context("spawn")
        with cf.ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init) as pool:
            yield pool


def execute(
    specs: Sequence[JobSpec],
    store: RunStore,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    description: str = "runs",
) -> ExecutionReport:
    """Run every spec whose key is not yet in the store, appending each record as it finishes."""
    from tqdm import tqdm

    done = store.load()
    repaired = list(store.dropped_lines)
    pending = [spec for spec in specs if spec.key not in done]
    unique = list({spec.key: spec for spec in pending}.values())
    with (
        tqdm(
            total=len(unique), desc=description, file=sys.stderr, disable=not progress or not unique
        ) as bar,
        _executor(workers, scheduler) as executor,
    ):
        if executor is None:
            for spec in unique:
                record = run_job(spec.to_dict())
                store.append(record)
                done[record["key"]] = record
                bar.update()
        else:
            futures = [executor.submit(run_job, spec.to_dict()) for spec in unique]
            try:
                for future in cf.as_completed(futures):
                    record = future.result()
                    store.append(record)
                    done[record["key"]] = record
                    bar.update()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
    return ExecutionReport(
        records=[done[spec.key] for spec in specs],
        ran=len(unique),
        skipped=len(specs) - len(pending),
        repaired_lines=repaired,
    )


def execute_in(
    out: Path,
    specs: Sequence[JobSpec],
    *,
    fresh: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = True,
    description: str = "runs",
) -> ExecutionReport:
    """:func:`execute` on ``out/runs.jsonl`` (emptied first when ``fresh``), saying on stderr
    what it repaired, ran and skipped: what every experiment script does."""
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out / "runs.jsonl")
    if fresh and store.path.exists():
        store.path.unlink()
    report = execute(
        specs,
        store,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        description=description,
    )
    if report.repaired_lines:
        print(
            f"runs.jsonl: removed {len(report.repaired_lines)} torn or corrupt line(s) "
            f"{report.repaired_lines}; their runs were redone",
            file=sys.stderr,
        )
    print(
        f"{report.ran} run(s) executed, {report.skipped} skipped (already in {store.path})",
        file=sys.stderr,
    )
    return report


def positive_flag(flag: str, value: int) -> int:
    """A command-line count that must be at least 1, or the ValueError that says so."""
    if value < 1:
        raise ValueError(f"{flag} must be an integer >= 1, got {value}")
    return value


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
    parser.add_argument("--fresh", action="store_true", help="discard runs.jsonl and start over")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
