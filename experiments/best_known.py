"""A long multi-start search for the best known D of an environment, stored for compare.py.

    python experiments/best_known.py [--env mount_env/EngineMount-v0] [--budget 40000]
        [--starts 8] [--workers N] [--out results/best_known.json]

Each start is an IPOP-CMA-ES run (restarts with growing population) with its own seed; the best
design found becomes the environment's entry in the JSON file, with the command that produced it.
The runs themselves are kept in results/best_known_runs.jsonl, so an interrupted search resumes.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

from optimizers.benchmark import JobSpec, RunStore, atomic_write_text, execute
from optimizers.benchmark.comparison import BEST_KNOWN_PATH, DEFAULT_ENV, _version
from optimizers.benchmark.jobs import positive_flag


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiments/best_known.py", description=__doc__)
    parser.add_argument("--env", default=DEFAULT_ENV, help=f"environment (default {DEFAULT_ENV})")
    parser.add_argument("--budget", type=int, default=40_000, help="evaluations per start")
    parser.add_argument("--starts", type=int, default=8, help="independent seeded starts")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=BEST_KNOWN_PATH)
    args = parser.parse_args(argv)
    try:
        for flag in ("--budget", "--starts", "--workers"):
            positive_flag(flag, getattr(args, flag[2:]))
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    specs = [
        JobSpec("cmaes", seed, args.budget, args.env, _version(), {"sigma0": 0.3})
        for seed in range(args.starts)
    ]
    store = RunStore(args.out.with_name("best_known_runs.jsonl"))
    report = execute(specs, store, workers=args.workers, description="best known")
    best = min(report.records, key=lambda r: r["best_D_um"])
    entries = json.loads(args.out.read_text()) if args.out.exists() else {}
    entries[args.env] = {
        "D_um": best["best_D_um"],
        "design": best["best_design"],
        "optimizer": "cmaes (IPOP restarts)",
        "budget_per_start": args.budget,
        "starts": args.starts,
        "all_starts_D_um": sorted(r["best_D_um"] for r in report.records),
        "mount_env_version": _version(),
        "command": "python experiments/best_known.py " + shlex.join(argv or sys.argv[1:]),
    }
    atomic_write_text(args.out, json.dumps(entries, indent=2) + "\n")
    print(f"best known D on {args.env}: {best['best_D_um']:.4f} µm (seed {best['seed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
