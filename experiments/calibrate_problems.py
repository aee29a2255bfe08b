"""Calibrate the limits of the constrained problems: does each limit mean something?

    python experiments/calibrate_problems.py [--problems i4-car,i3-car,...] [--random 5000]
        [--budget 3000] [--seeds 2] [--out out/problems] [--update]

Per problem it measures, and writes to ``calibration.json`` and ``calibration.md`` in ``--out``:

- the random-design statistics: median value (the penalty scale is set about it), the share of
  feasible designs, and per constraint its median g and the share of designs satisfying it;
- a feasible design exists: the best feasible value of short constrained CMA-ES runs
  (``optimizers.minimize("cmaes", problem, ...)``, pycma's augmented Lagrangian);
- the unconstrained optimum violates a constraint: CMA-ES on the objective alone, and the
  constraints its best design violates.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

import optimizers
from mount_env import problems
from mount_env._help import HelpFormatter
from mount_env.benchmark import provenance
from mount_env.benchmark.best_known import REPORT_NAME, best_known_report, write_report
from mount_env.benchmark.jobs import invoked_as, out_path, result_provenance
from mount_env.benchmark.outputs import add_update_flag, default_out, resolve_out
from mount_env.problems.core import Problem

DEFAULT_OUT = default_out("problems")

DEFAULT_PROBLEMS = ("paper-admissible", "i4-car", "i3-car", "v6-60", "i4-car-robust")
RANDOM_SEED = 2


def _objective_only(problem: Problem):
    """The problem's worst-case value on normalised designs, its constraints ignored."""

    def f(X: np.ndarray) -> np.ndarray:
        return problem.evaluate(problem.space.to_physical(np.atleast_2d(X))).value

    return f


def calibrate(problem: Problem, n_random: int, budget: int, seeds: int) -> dict[str, Any]:
    """The calibration record of one problem (see the module docstring)."""
    start = time.perf_counter()
    X = problem.random_designs(n_random, seed=RANDOM_SEED)
    ev = problem.evaluate(X)
    g = ev.constraints
    record: dict[str, Any] = {
        "problem": problem.name,
        "dim": problem.dim,
        "scenarios": len(problem.scenarios),
        "unit": problem.unit,
        "random": {
            "n": n_random,
            "seed": RANDOM_SEED,
            "median_value": float(np.median(ev.value)),
            "feasible_share": float(ev.feasible.mean()),
            "constraints": {
                name: {
                    "median_g": float(np.median(g[:, j])),
                    "satisfied_share": float((g[:, j] <= 0).mean()),
                }
                for j, name in enumerate(problem.constraint_names)
            },
        },
    }
    constrained = []
    for seed in range(seeds):
        result = optimizers.minimize("cmaes", problem, problem.dim, budget, seed)
        entry: dict[str, Any] = {"seed": seed, "feasible_found": bool(result.feasible_found)}
        if result.feasible_found:
            entry["best_feasible_value"] = float(result.best_feasible_value)
        constrained.append(entry)
    record["constrained_cmaes"] = {"budget": budget, "runs": constrained}
    unconstrained = []
    for seed in range(seeds):
        result = optimizers.minimize("cmaes", _objective_only(problem), problem.dim, budget, seed)
        best = problem.evaluate(problem.space.to_physical(np.asarray(result.best_x)[None, :]))
        violated = [
            name
            for name, gj in zip(problem.constraint_names, best.constraints[0], strict=True)
            if gj > 0
        ]
        unconstrained.append(
            {
                "seed": seed,
                "value": float(best.value[0]),
                "constraints": dict(
                    zip(problem.constraint_names, best.constraints[0].tolist(), strict=True)
                ),
                "violated": violated,
            }
        )
    record["unconstrained_cmaes"] = {"budget": budget, "runs": unconstrained}
    feasible_values = [r["best_feasible_value"] for r in constrained if r["feasible_found"]]
    record["checks"] = {
        "feasible_design_exists": bool(feasible_values),
        "unconstrained_optimum_violates": all(r["violated"] for r in unconstrained),
    }
    record["wall_time_s"] = time.perf_counter() - start
    return record


def markdown(records: list[dict[str, Any]]) -> str:
    """One table row per problem."""
    rows = [
        "| problem | dim | scenarios | random median | feasible share | best feasible "
        "(constrained CMA-ES) | unconstrained optimum | it violates |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in records:
        unit = r["unit"]
        feasible = [
            x["best_feasible_value"] for x in r["constrained_cmaes"]["runs"] if x["feasible_found"]
        ]
        best = f"{min(feasible):.4g} {unit}" if feasible else "none found"
        free = min(r["unconstrained_cmaes"]["runs"], key=lambda x: x["value"])
        rows.append(
            f"| `{r['problem']}` | {r['dim']} | {r['scenarios']} | "
            f"{r['random']['median_value']:.4g} {unit} | {r['random']['feasible_share']:.2%} | "
            f"{best} | {free['value']:.4g} {unit} | {', '.join(free['violated']) or 'nothing'} |"
        )
    lines = ["\n".join(rows), ""]
    for r in records:
        lines.append(f"`{r['problem']}`, random designs: share satisfying each constraint")
        lines.append("")
        for name, c in r["random"]["constraints"].items():
            lines.append(f"- {name}: {c['satisfied_share']:.1%} (median g {c['median_g']:+.3f})")
        lines.append("")
    # a rerun of some problems keeps the others' records: each run's provenance, with its problems
    made: dict[str, tuple[list[str], dict[str, Any]]] = {}
    for r in records:
        prov = r.get("provenance") or {}
        made.setdefault(json.dumps(prov, sort_keys=True), ([], prov))[0].append(r["problem"])
    for names, prov in made.values():
        if len(made) > 1:
            lines += [f"Problems {', '.join(f'`{n}`' for n in names)}:", ""]
        lines.append(provenance.markdown(prov) if prov else "## Provenance\n\nnot recorded\n")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    with invoked_as("experiments/calibrate_problems.py", argv):
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter, prog="experiments/calibrate_problems.py", description=__doc__
    )
    parser.add_argument(
        "--problems",
        default=",".join(DEFAULT_PROBLEMS),
        help="comma-separated registered problems to calibrate",
    )
    parser.add_argument("--random", type=int, default=5000, help="uniform random designs")
    parser.add_argument("--budget", type=int, default=3000, help="evaluations per CMA-ES run")
    parser.add_argument("--seeds", type=int, default=2, help="CMA-ES runs of each kind")
    parser.add_argument(
        "--out",
        type=out_path,
        default=DEFAULT_OUT,
        help=f"output folder (default {DEFAULT_OUT}, git-ignored; the committed results/problems "
        "needs --update)",
    )
    add_update_flag(parser)
    parser.add_argument(
        "--best-known",
        action="store_true",
        help=f"instead: report the best-known designs of --problems ({REPORT_NAME}; "
        "mount_env.benchmark.best_known.best_known_report, as best_known.py --report)",
    )
    args = parser.parse_args(argv)
    try:
        args.out = resolve_out(args.out, DEFAULT_OUT, args.update)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.best_known:
        names = [n for n in args.problems.split(",") if n]
        try:
            for name in names:
                problems.get(name)
        except (problems.PluginError, ValueError) as error:
            print(f"error: --problems: {error}", file=sys.stderr)
            return 2
        try:
            rows = best_known_report(names)
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        write_report(rows, args.out / REPORT_NAME)
        for row in rows:
            print(json.dumps(row))
        return 0
    names = [n for n in args.problems.split(",") if n]
    for flag, value in (
        ("--random", args.random),
        ("--budget", args.budget),
        ("--seeds", args.seeds),
    ):
        if value < 1:
            print(f"error: {flag} must be an integer >= 1, got {value}", file=sys.stderr)
            return 2
    try:
        chosen = [problems.get(n) for n in names]
    except (KeyError, ValueError) as error:
        print(f"error: --problems: {error}", file=sys.stderr)
        return 2
    if args.out.exists() and not args.out.is_dir():
        print(f"error: --out {args.out}: is a file; give a folder", file=sys.stderr)
        return 2
    records = []
    for problem in chosen:
        record = calibrate(problem, args.random, args.budget, args.seeds)
        record["provenance"] = result_provenance()
        records.append(record)
        print(json.dumps({k: record[k] for k in ("problem", "random", "checks")}), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "calibration.json"
    old: dict[str, Any] = {}
    if path.is_file():
        old = json.loads(path.read_text(encoding="utf-8"))
    old.update({r["problem"]: r for r in records})
    path.write_text(json.dumps(old, indent=2) + "\n", encoding="utf-8")
    (args.out / "calibration.md").write_text(markdown(list(old.values())) + "\n", encoding="utf-8")
    print(f"wrote {path} and calibration.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
