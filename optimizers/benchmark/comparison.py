"""The comparison behind ``experiments/compare.py``: every optimiser × seed on one environment."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .jobs import JobSpec, add_execution_arguments, execute_in, positive_flag
from .report import markdown_table, plot_convergence, plot_ecdf, write_csv
from .stats import summarize, target_ladder
from .store import atomic_write_text

__all__ = ["ComparisonSettings", "load_best_known", "main", "random_design_median", "run"]

DEFAULT_ENV = "mount_env/EngineMount-v0"
BEST_KNOWN_PATH = Path(__file__).resolve().parents[2] / "results" / "best_known.json"
TARGET_MARGIN = 0.01
"""A run succeeds when its best D is within 1 % of the best known D."""


def _version() -> str:
    import mount_env

    return mount_env.__version__


@dataclass(frozen=True)
class ComparisonSettings:
    optimizers: tuple[str, ...]
    budget: int
    seeds: int
    env_id: str
    out: Path
    workers: int
    scheduler: str | None = None
    fresh: bool = False
    progress: bool = True
    best_known_path: Path = BEST_KNOWN_PATH

    def specs(self) -> list[JobSpec]:
        version = _version()
        return [
            JobSpec(name, seed, self.budget, self.env_id, version)
            for name in self.optimizers
            for seed in range(self.seeds)
        ]


def load_best_known(env_id: str, path: Path = BEST_KNOWN_PATH) -> dict[str, Any] | None:
    """The stored result of ``experiments/best_known.py`` for this environment, if there is one."""
    if not path.exists():
        return None
    return json.loads(path.read_text()).get(env_id)


def random_design_median(env_id: str, n: int = 10_000, seed: int = 0) -> float:
    """Median D (µm) of uniformly random actions: the easy end of the target ladder."""
    import gymnasium as gym

    import mount_env  # noqa: F401

    env = gym.make(env_id)
    try:
        env.reset(seed=seed)
        actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, env.action_space.shape[0]))
        return float(np.median(-env.unwrapped.reward_batch(actions.astype(np.float32))))
    finally:
        env.close()


def run(settings: ComparisonSettings) -> dict[str, Any]:
    """Run what is missing, then rewrite the tables and plots from every run in the store."""
    out = settings.out
    report = execute_in(
        out,
        settings.specs(),
        fresh=settings.fresh,
        workers=settings.workers,
        scheduler=settings.scheduler,
        progress=settings.progress,
        description="compare",
    )
    records = report.records
    best_here = min(r["best_D_um"] for r in records)
    stored = load_best_known(settings.env_id, settings.best_known_path)
    if stored is not None:
        best_known, source = min(float(stored["D_um"]), best_here), "experiments/best_known.py"
        if best_here < float(stored["D_um"]):
            source = "this comparison (beats the stored best known)"
    else:
        best_known, source = best_here, "this comparison (no stored best known)"
    target = best_known * (1.0 + TARGET_MARGIN)
    easy = random_design_median(settings.env_id)
    targets = target_ladder(best_known, easy)
    rows = summarize(records, target)

    table = markdown_table(rows, target)
    header = [
        f"# Optimiser comparison on `{settings.env_id}`",
        "",
        f"- budget: {settings.budget} evaluations per run; seeds 0–{settings.seeds - 1}; "
        f"mount-env {_version()}",
        f"- best known D: {best_known:.3f} µm (from {source}); target = best known + 1 % "
        f"= {target:.3f} µm",
        f"- median D of a uniformly random design: {easy:.1f} µm",
        "- median D [IQR] is over seeds; the p-value is the two-sided Mann–Whitney rank-sum test "
        "of each optimiser's best D against the best optimiser's",
        "",
        table,
        "![convergence](convergence.png)",
        "",
        "![ecdf](ecdf.png)",
        "",
    ]
    atomic_write_text(out / "results.md", "\n".join(header))
    write_csv(
        out / "results.csv",
        rows,
        {
            "env_id": settings.env_id,
            "budget": settings.budget,
            "target_d_um": target,
            "best_known_d_um": best_known,
        },
    )
    plot_convergence(out / "convergence.png", records, settings.budget, best_known_um=best_known)
    plot_ecdf(out / "ecdf.png", records, targets, settings.budget)
    return {
        "rows": rows,
        "table": table,
        "ran": report.ran,
        "skipped": report.skipped,
        "target_d_um": target,
        "best_known_d_um": best_known,
        "records": records,
    }


def _optimizer_list(text: str | None) -> tuple[str, ...]:
    import optimizers

    known = list(optimizers.available())
    if text is None:
        return tuple(known)
    names = tuple(name.strip() for name in text.split(",") if name.strip())
    unknown = [name for name in names if name not in known]
    if not names or unknown:
        raise ValueError(
            f"--optimizers: unknown optimiser(s) {unknown or [text]}; known: {', '.join(known)}"
        )
    return names


def _single_step_env(env_id: str) -> str:
    import gymnasium as gym

    import mount_env  # noqa: F401

    known = sorted(k for k in gym.registry if k.startswith("mount_env/"))
    if env_id not in gym.registry:
        raise ValueError(f"--env: unknown environment {env_id!r}; known: {', '.join(known)}")
    env = gym.make(env_id)
    try:
        if not hasattr(env.unwrapped, "reward_batch"):
            raise ValueError(
                f"--env: {env_id!r} is not a one-step design environment; use one of "
                + ", ".join(k for k in known if "Refine" not in k)
            )
    finally:
        env.close()
    return env_id


def parse_args(argv: list[str] | None = None) -> ComparisonSettings:
    parser = argparse.ArgumentParser(
        prog="experiments/compare.py",
        description="Benchmark every optimiser on the same environment and write tables and plots.",
    )
    parser.add_argument(
        "--optimizers",
        help="comma-separated optimiser names (default: every registered optimiser)",
    )
    parser.add_argument(
        "--budget", type=int, default=2000, help="objective evaluations per run (default 2000)"
    )
    parser.add_argument(
        "--seeds", type=int, default=5, help="runs per optimiser, seeds 0..N-1 (default 5)"
    )
    parser.add_argument(
        "--env", default=DEFAULT_ENV, help=f"a one-step environment id (default {DEFAULT_ENV})"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/compare"),
        help="folder for runs.jsonl, results.md/.csv and the plots (default results/compare)",
    )
    add_execution_arguments(parser)
    args = parser.parse_args(argv)
    return ComparisonSettings(
        optimizers=_optimizer_list(args.optimizers),
        budget=positive_flag("--budget", args.budget),
        seeds=positive_flag("--seeds", args.seeds),
        env_id=_single_step_env(args.env),
        out=args.out,
        workers=positive_flag("--workers", args.workers),
        scheduler=args.scheduler,
        fresh=args.fresh,
        progress=not args.no_progress,
    )


def main(argv: list[str] | None = None) -> int:
    try:
        settings = parse_args(argv)
        result = run(settings)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(result["table"], end="")
    return 0
