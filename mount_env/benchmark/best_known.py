"""The best-known search behind ``experiments/best_known.py``: long multi-start runs whose best
design becomes the reference value of the problems and of the paper's environment.

    python experiments/best_known.py [--problem NAME ...] [--env ENV_ID] [--budget N]
        [--starts 8] [--report] [--out mount_env/problems/data/best_known.json]
        [--force] [--update] [--workers N]
        [--scheduler tcp://HOST:PORT] [--connect-timeout 10] [--worker-timeout 60] [--fresh]

Without ``--env`` or ``--problem`` it searches every problem of :func:`default_problems` (every
registered problem but ``paper``, whose best known is the entry of its environment), each with
its own budget per start from :data:`BUDGETS` (unlisted problems: :data:`EVALUATIONS_PER_DIM`
× dim); ``--budget`` sets one budget for all. ``--env`` searches an environment (``--problem
paper`` is its environment), with :data:`ENV_BUDGET` evaluations per start by default.

Each start is an IPOP-CMA-ES run (restarts with growing population) with its own seed; the best
design becomes the entry in the JSON file: keyed by env id (``D_um``), or by problem name
(``value`` in the problem's unit, the best **feasible** design, constrained runs through pycma's
augmented Lagrangian), with the command that reproduces it and how well the starts agree. Each
target's entry is written as soon as its starts are done.

A best known only gets better: an entry already in the file is replaced only by a lower value
(or with ``--force``); otherwise it is kept and the output says so. A short search therefore
cannot raise the targets of every later comparison.

The runs are kept in best_known_runs.jsonl beside the JSON file, so an interrupted search resumes.
When the JSON file holds committed results (the default, :data:`BEST_KNOWN_PATH`), its committed
runs are read but new runs go to the git-ignored :data:`SCRATCH_OUT`; the runs behind an entry
that is written are then added to the committed store, so that the entry's command finds them.
``--report`` then writes ``problems/best_known_report.json`` beside the JSON file
(:func:`best_known_report`). The default JSON file is package data (:data:`BEST_KNOWN_PATH`); its
runs and report stay in ``results/`` (:func:`results_folder`), out of the package. A committed
JSON file is written only with ``--update``: without it the search says what it would store.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mount_env._help import HelpFormatter

from .comparison import BEST_KNOWN_PATH, DEFAULT_ENV, _single_step_env, _version, read_best_known
from .jobs import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_JOB_TIMEOUT_S,
    DEFAULT_WORKER_TIMEOUT_S,
    ENV_PROBLEMS,
    JobSpec,
    add_execution_arguments,
    check_record,
    execute_in,
    execution_of,
    execution_settings,
    open_output,
    out_path,
    positive_flag,
    result_provenance,
    verifying_main,
)
from .outputs import committed_reason, default_out
from .provenance import markdown as provenance_markdown
from .store import RunStore, atomic_write_text
from .verify import BEST_KNOWN_RTOL, Check, check_best_known, render

__all__ = [
    "BUDGETS",
    "ENV_BUDGET",
    "EVALUATIONS_PER_DIM",
    "BestKnownSettings",
    "Target",
    "at_bounds",
    "best_known_report",
    "budget_for",
    "default_problems",
    "main",
    "parse_args",
    "results_folder",
    "run",
]

OPTIMIZER = "cmaes"
OPTIONS = {"sigma0": 0.3}
"""The optimiser and its options: part of every run's store key, so changing them reruns all."""
STORE_NAME = "best_known_runs.jsonl"
REPORT_NAME = "best_known_report.json"
RESULTS_DIR = Path(__file__).resolve().parents[2] / "results"
"""The source tree's results folder: the run store and the report of the default search."""
REPORT_PATH = RESULTS_DIR / "problems" / REPORT_NAME
"""Where the report of the committed best-known file goes."""
SCRIPT = "python experiments/best_known.py"
SCRATCH_OUT = default_out("best_known")
"""Where the new runs of a search go when the best-known file holds committed results."""
DEFAULT_STARTS = 8
DEFAULT_GRADIENT_STARTS = 4
"""Uniform random starts (seeded by :data:`GRADIENT_SEED`) polished by the gradient method, besides
the CMA-ES starts, each of which is polished too."""
GRADIENT_SEED = 20261217
ENV_BUDGET = 40_000
"""Evaluations per start on an environment (the paper's: all 8 starts agree to 0.0014 µm)."""
BUDGETS: dict[str, int] = {
    "paper-admissible": 60_000,
    "i4-car": 50_000,
    "i3-car": 150_000,
    "v6-60": 150_000,
    "i4-car-robust": 25_000,
}
"""Evaluations per start of each built-in problem, those of the searches behind the committed
best knowns (so that a rerun finds their starts in the store): more where the 8
starts of a shorter search disagreed (i3-car and v6-60 spread 150 % and 250 % over the best at
50 000), fewer where a scenario-heavy evaluation is slow (i4-car-robust: 40 scenarios per
design)."""
EVALUATIONS_PER_DIM = 2000
"""A problem not in :data:`BUDGETS` (a third party's) gets this many evaluations per variable."""
ENV_OF_PROBLEM = {problem: env_id for env_id, problem in ENV_PROBLEMS.items()}
"""The problems that are an environment (``paper``): their best known is the environment's."""


def results_folder(out: Path) -> Path:
    """Where the run store and report of a search writing ``out`` go: beside ``out``, but
    :data:`RESULTS_DIR` for the package's own best-known file, so that the package holds no
    store (a wheel would ship it)."""
    out = Path(out)
    return RESULTS_DIR if out.resolve() == BEST_KNOWN_PATH.resolve() else out.parent


def budget_for(name: str, dim: int) -> int:
    """The default evaluations per start of problem ``name`` with ``dim`` variables."""
    return BUDGETS.get(name, EVALUATIONS_PER_DIM * dim)


def default_problems() -> list[str]:
    """Every registered problem that keeps its own best-known entry, in name order.

    That is each one that has constraints or is not an environment's problem: ``paper``'s best
    known is its environment's entry (``mount_env.problems.suite``), which ``--env`` computes.
    Broken plugins are skipped with a warning on stderr.
    """
    from mount_env import problems

    names = []
    for name in problems.names():
        try:
            problem = problems.get(name)
        except problems.PluginError as error:
            print(f"warning: skipping broken problem {name!r}: {error}", file=sys.stderr)
            continue
        if problem.constraints or name not in ENV_OF_PROBLEM:
            names.append(name)
    return names


@dataclass(frozen=True)
class Target:
    """One best-known entry to compute: a problem (by name) or an environment (``env_id``)."""

    name: str
    """The key of its entry: the problem's name, or the env id."""
    budget: int
    env_id: str = ""

    def spec(self, seed: int, version: str) -> JobSpec:
        """The job of one start. Its key must not change: finished runs are found by it."""
        if self.env_id:
            return JobSpec(OPTIMIZER, seed, self.budget, self.env_id, version, dict(OPTIONS))
        return JobSpec(OPTIMIZER, seed, self.budget, "", version, dict(OPTIONS), problem=self.name)

    def command(self, starts: int, gradient_starts: int | None = None) -> str:
        """The command that computes this entry alone (execution flags do not change it);
        ``gradient_starts`` None: a search without the polish (``--no-polish``)."""
        what = f"--env {self.env_id}" if self.env_id else f"--problem {self.name}"
        polish = f"--gradient-starts {gradient_starts}" if gradient_starts is not None else ""
        polish = polish or "--no-polish"
        return f"{SCRIPT} {what} --budget {self.budget} --starts {starts} {polish}"

    @property
    def problem_name(self) -> str:
        """The problem whose physics the entry is (``paper`` for the paper's environment)."""
        return ENV_PROBLEMS.get(self.env_id, self.name) if self.env_id else self.name


@dataclass(frozen=True)
class BestKnownSettings:
    """What one search computes and where (the command line's flags, checked)."""

    targets: tuple[Target, ...]
    starts: int = DEFAULT_STARTS
    out: Path = BEST_KNOWN_PATH
    report: bool = False
    workers: int = 1
    scheduler: str | None = None
    fresh: bool = False
    progress: bool = True
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S
    worker_timeout: float = DEFAULT_WORKER_TIMEOUT_S
    force: bool = False
    """Replace an entry even by a worse one (``--force``); otherwise only a better one does."""
    update: bool = False
    """Allow writing into a committed best-known file (``--update``)."""
    job_timeout: float = DEFAULT_JOB_TIMEOUT_S
    gradient_starts: int = DEFAULT_GRADIENT_STARTS
    """Random starts polished by the gradient method besides the CMA-ES starts (0: none)."""
    polish: bool = True
    """Polish the starts by the gradient method (``--no-polish``: the CMA-ES starts alone)."""
    polish_only: bool = False
    """``--polish-only``: run no CMA-ES start; polish each stored entry's design (and the
    gradient starts) and keep the better."""

    @property
    def report_path(self) -> Path:
        return results_folder(self.out) / "problems" / REPORT_NAME


# --- the report of the best-known designs -------------------------------------------------------


def at_bounds(problem: Any, design: np.ndarray, share: float = 1e-3) -> tuple[int, int]:
    """(non-periodic variables within ``share`` of their range from a bound, how many there are).

    A design pressed on its bounds says the bounds, not the physics, set the best known. The lead
    angles (±180°) are periodic and not counted; the stiffness variables are measured on their
    log scale, the axis the optimiser moves on.
    """
    space = problem.space
    periodic = np.zeros(space.dim, dtype=bool)
    periodic[6 * space.n_mounts : 6 * space.n_mounts + space.n_cylinders] = True
    a = space.to_normalized(np.asarray(design, dtype=float))
    near = (np.abs(np.abs(a) - 1.0) <= 2.0 * share) & ~periodic
    return int(near.sum()), int((~periodic).sum())


def best_known_report(
    names: list[str] | None = None, path: Path = BEST_KNOWN_PATH
) -> list[dict[str, Any]]:
    """Per problem with an entry in ``path``: the re-evaluated value, the agreement of the starts,
    feasibility, rigid-body modes and variables at bounds of its best-known design.

    ``names`` defaults to every registered problem (broken plugins skipped); names without an
    entry are left out. A design that does not fit its problem is a ValueError naming the file.
    """
    from mount_env import problems
    from mount_env.response import rigid_body_modes

    entries = read_best_known(Path(path))
    if names is None:
        names = [n for n in problems.available().usable() if n in entries]
    rows = []
    for name in names:
        entry = entries.get(name)
        if entry is None or "value" not in entry:
            continue
        problem = problems.get(name)
        x = np.asarray(entry.get("design"), dtype=float)
        if x.shape != (problem.dim,):
            raise ValueError(
                f"best-known file {path}: entry {name!r} has a design of shape {x.shape}, "
                f"problem {name!r} has {problem.dim} variables"
            )
        ev = problem.evaluate(x)
        rigid = any(
            bool(np.any(rigid_body_modes(x, e, space=problem.space))) for e in problem.scenarios
        )
        n_at, n_free = at_bounds(problem, x)
        rows.append(
            {
                "problem": name,
                "value": float(ev.value[0]),
                "feasible": bool(ev.feasible[0]),
                "rigid_body_mode": rigid,
                "at_bounds": n_at,
                "non_periodic": n_free,
                "starts": entry.get("starts"),
                "feasible_starts": entry.get("feasible_starts"),
                "all_starts_value": entry.get("all_starts_value"),
                "budget_per_start": entry.get("budget_per_start"),
                "wall_time_s": entry.get("wall_time_s"),
                "constraints": dict(
                    zip(problem.constraint_names, ev.constraints[0].tolist(), strict=True)
                ),
            }
        )
    return rows


def write_report(rows: list[dict[str, Any]], path: Path = REPORT_PATH) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(rows, indent=2) + "\n")


# --- the search ---------------------------------------------------------------------------------


def _problem_entry(target: Target, unit: str, starts: int, records: list[dict]) -> dict | None:
    """The entry of a problem (its best feasible start), or None when no start was feasible."""
    found = [r for r in records if r["feasible_found"]]
    if not found:
        return None
    best = min(found, key=lambda r: r["best_value"])
    values = sorted(r["best_value"] for r in found)
    return {
        "value": best["best_value"],
        "unit": unit,
        "design": best["best_design"],
        "optimizer": "cmaes (IPOP restarts, augmented Lagrangian)",
        "budget_per_start": target.budget,
        "starts": starts,
        "feasible_starts": len(found),
        "all_starts_value": values,
        "agreement": {
            "median": values[len(values) // 2],
            "worst": values[-1],
            "spread_over_best": (values[-1] - values[0]) / values[0],
        },
        "wall_time_s": sum(r["wall_time_s"] for r in records),
        "mount_env_version": _version(),
        "command": target.command(starts),
        "provenance": result_provenance(),
    }


def _env_entry(target: Target, starts: int, records: list[dict]) -> dict:
    best = min(records, key=lambda r: r["best_value"])
    return {
        "D_um": best["best_value"],
        "design": best["best_design"],
        "optimizer": "cmaes (IPOP restarts)",
        "budget_per_start": target.budget,
        "starts": starts,
        "all_starts_D_um": sorted(r["best_value"] for r in records),
        "mount_env_version": _version(),
        "command": target.command(starts),
        "provenance": result_provenance(),
    }


# --- the gradient polish and the certificate ----------------------------------------------------

POLISH_METHOD = (
    "slsqp on the epigraph form with exact gradients, a trust region "
    "(mount_env.problems.certify.polish)"
)


def _polish_job(name: str, x0: list[float]) -> dict[str, Any]:
    """One polish, in a worker process (the problem by name, so plugins work too). An end with a
    rigid-body mode in any scenario (mounts near a line or a point, a mechanism whose neighbours
    the model may refuse to resolve) is not admissible as a best known: it counts as infeasible."""
    from mount_env import problems
    from mount_env.problems.certify import polish
    from mount_env.response import rigid_body_modes

    problem = problems.get(name)
    result = polish(problem, np.asarray(x0, dtype=float))
    design = np.asarray(result.design)
    try:
        rigid = any(
            bool(np.any(rigid_body_modes(design, e, space=problem.space)))
            for e in problem.scenarios
        )
    except ValueError:  # frequencies the model does not resolve: a near-mechanism
        rigid = True
    feasible = result.feasible and not rigid
    return {"design": list(result.design), "value": result.value, "feasible": feasible}


def _scenario_labels(problem: Any) -> list[str]:
    return list(problem.scenario_labels or (f"scenario {s}" for s in range(len(problem.scenarios))))


def _piece_labels(problem: Any) -> list[str]:
    labels = _scenario_labels(problem)
    return [f"{label}, mount {i + 1}" for label in labels for i in range(problem.space.n_mounts)]


def polish_starts(
    name: str,
    records: list[dict[str, Any]],
    gradient_starts: int,
    workers: int = 1,
    designs: list[list[float]] | None = None,
) -> dict[str, Any]:
    """The physical ``designs`` given, every CMA-ES start's best design and ``gradient_starts``
    seeded uniform starts, each polished by
    :func:`mount_env.problems.certify.polish`; the best feasible end with its KKT certificate
    and how the ends agree (None for ``best`` when no end is feasible)."""
    from concurrent.futures import ProcessPoolExecutor

    from mount_env import problems
    from mount_env.problems.certify import certify, distinct_optima

    problem = problems.get(name)
    rng = np.random.default_rng(GRADIENT_SEED)
    starts = [
        problem.space.to_normalized(np.asarray(d, dtype=float)).tolist() for d in designs or []
    ]
    starts += [list(map(float, r["best_x"])) for r in sorted(records, key=lambda r: r["seed"])]
    starts += rng.uniform(-1.0, 1.0, (gradient_starts, problem.dim)).tolist()
    if workers > 1 and len(starts) > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            ends = list(pool.map(_polish_job, [name] * len(starts), starts))
    else:
        ends = [_polish_job(name, x0) for x0 in starts]
    feasible = [e for e in ends if e["feasible"]]
    out: dict[str, Any] = {
        "method": POLISH_METHOD,
        "cmaes_starts": len(records),
        "gradient_starts": gradient_starts,
        "gradient_seed": GRADIENT_SEED,
        "feasible_ends": len(feasible),
        "values": sorted(e["value"] for e in feasible),
        "best": None,
    }
    if not feasible:
        return out
    best = min(feasible, key=lambda e: e["value"])
    report = certify(problem, np.asarray(best["design"]))
    labels = _piece_labels(problem)
    names = [
        f"{label}: {c}" for label in _scenario_labels(problem) for c in problem.constraint_names
    ]
    out["best"] = best
    out["starts_within_1pct"] = sum(e["value"] <= best["value"] * 1.01 for e in feasible)
    out["distinct_local_optima"] = distinct_optima([e["value"] for e in feasible])
    out["certificate"] = {
        "kkt_residual": report.residual,
        "certified": report.certified,
        "active_pieces": [labels[i] for i in report.active_pieces],
        "active_constraints": [names[i] for i in report.active_constraints],
        "active_bounds": [problem.space.names[i] for i in report.active_bounds],
    }
    return out


def _with_polish(entry: dict[str, Any], polished: dict[str, Any], key: str) -> dict[str, Any]:
    """The entry with the polish recorded, and its design replaced where the polish is better."""
    entry = {**entry, "polish": {k: v for k, v in polished.items() if k != "best"}}
    best = polished.get("best")
    if best is not None and best["value"] < entry[key]:
        entry[key], entry["design"] = best["value"], best["design"]
        entry["optimizer"] = entry["optimizer"] + ", then polished (see polish)"
    return entry


def _polish_only(target: Target, out: Path, settings: BestKnownSettings, protected: bool) -> str:
    """``--polish-only`` for one target: its stored design, its committed CMA-ES starts and the
    gradient starts polished; the entry gains the polish record (and the polished design when
    that is better)."""
    entries = _checked_out(out)
    old = entries.get(target.name)
    if not isinstance(old, dict) or old.get("design") is None:
        return f"{target.name}: no stored entry to polish (run the search without --polish-only)"
    key = "D_um" if target.env_id else "value"
    # the committed CMA-ES starts of this target (its budget) are polished too: how their
    # polished ends spread is the measure of how multimodal the problem is
    records = _committed_starts(results_folder(out) / STORE_NAME, target)
    polished = polish_starts(
        target.problem_name, records, settings.gradient_starts, settings.workers, [old["design"]]
    )
    entry = _with_polish(old, polished, key)
    entry["polish"]["started_from"] = (
        f"the stored best-known design, its {len(records)} committed CMA-ES starts "
        f"({target.budget} evaluations each), then the gradient starts"
    )
    entry["polish"]["command"] = (
        f"{SCRIPT} {'--env ' + target.env_id if target.env_id else '--problem ' + target.name} "
        f"--polish-only --gradient-starts {settings.gradient_starts}"
    )
    entry["provenance"] = result_provenance()
    certificate = polished.get("certificate") or {}
    line = (
        f"{target.name}: {old[key]:.6g} -> {entry[key]:.6g}; KKT residual "
        f"{certificate.get('kkt_residual', float('nan')):.2g} "
        f"({'certified' if certificate.get('certified') else 'NOT certified'}), "
        f"{polished.get('starts_within_1pct', 0)}/{polished['feasible_ends']} ends within 1 %, "
        f"{polished.get('distinct_local_optima', 0)} distinct optima"
    )
    if protected and not settings.update:
        return line + f"; not written: {out} holds committed results (pass --update to store it)"
    entries[target.name] = entry
    atomic_write_text(out, json.dumps(entries, indent=2) + "\n")
    return line


def _checked_out(path: Path) -> dict[str, Any]:
    """The existing entries of ``--out`` (a JSON file), or the ValueError naming the flag."""
    if Path(path).is_dir():
        raise ValueError(f"--out {path}: is a folder; give the JSON file to write")
    try:
        return read_best_known(Path(path))
    except ValueError as error:
        raise ValueError(f"--out: {error}") from None


def _check_report_path(path: Path) -> None:
    for folder in (path.parent, *path.parent.parents):
        if folder.exists():
            if not folder.is_dir():
                raise ValueError(f"--report: {folder} is a file, so {path} cannot be written")
            break
    if path.is_dir():
        raise ValueError(f"--report: {path} is a folder, so the report cannot be written there")


def _valid_records(path: Path) -> Iterator[dict[str, Any]]:
    """The valid records of the committed store ``path`` (none if it is absent), read without
    repairing it: a bad line is skipped (its run is simply redone in the scratch store)."""
    if not path.is_file():
        return
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            record = json.loads(line)
            check_record(record)
        except ValueError:
            continue
        yield record


def _committed_runs(path: Path, specs: list[JobSpec]) -> list[dict[str, Any]]:
    """The valid records of ``specs`` in the committed store ``path``, the first one per key."""
    wanted = {spec.key for spec in specs}
    found: dict[str, dict[str, Any]] = {}
    for record in _valid_records(path):
        if record["key"] in wanted:
            found.setdefault(record["key"], record)
    return list(found.values())


def _committed_starts(path: Path, target: Target) -> list[dict[str, Any]]:
    """The CMA-ES starts of ``target`` at its budget in the store ``path``, one per seed,
    matched by what they ran (problem or env, optimiser, budget) rather than by key: a key
    also covers the optimiser's resolved options, which grew since those starts ran."""
    found: dict[int, dict[str, Any]] = {}
    for record in _valid_records(path):
        same = (record.get("env_id") or "") == target.env_id and (
            target.env_id or record.get("problem") == target.name
        )
        if same and record["optimizer"] == OPTIMIZER and record["budget"] == target.budget:
            found.setdefault(int(record["seed"]), record)
    return [found[seed] for seed in sorted(found)]


def _value_of(entry: dict[str, Any] | None) -> float | None:
    if not isinstance(entry, dict):
        return None
    return float(entry["value"] if "value" in entry else entry["D_um"])


def _verdict(name: str, old: dict | None, new: dict, unit: str, force: bool) -> tuple[bool, str]:
    """(write the new entry?, what to say): only a lower value replaces a stored one, unless
    ``force``."""
    before, after = _value_of(old), float(new["value"] if "value" in new else new["D_um"])
    if before is None:
        return True, ""
    if after < before:
        return True, f"; replaces the stored {before:.6g} {unit}"
    if force:
        return True, f"; replaces the better stored {before:.6g} {unit} (--force)"
    how = "equals" if after == before else "is worse than"
    return False, (
        f"; kept the stored entry of {name}: this result {how} its {before:.6g} {unit} "
        "(a best known only gets better; --force replaces it)"
    )


def run(settings: BestKnownSettings) -> list[str]:
    """Run the missing starts of every target, updating its entry as soon as it is done (only
    to a better value, unless ``force``).

    The JSON file and the report path are checked first; the run store (and with it the JSON
    file, which is re-read before each update so that other entries are kept) stays locked for
    the whole search. Returns one line per target.
    """
    from mount_env import problems

    out = Path(settings.out)
    _checked_out(out)
    if settings.report:
        _check_report_path(settings.report_path)
    version = _version()
    execution = execution_of(settings)
    committed = RunStore(results_folder(out) / STORE_NAME, validate=check_record)
    protected = bool(committed_reason(out) or committed_reason(committed.path))
    folder = SCRATCH_OUT if protected else results_folder(out)
    lines = []
    with open_output(folder, "--out", store_name=STORE_NAME) as store:
        fresh = execution.pop("fresh")
        if fresh and store.path.exists():
            store.path.unlink()  # once, not per target; a committed store is never deleted
        for target in settings.targets:
            if settings.polish_only:
                lines.append(_polish_only(target, out, settings, protected))
                continue
            specs = [target.spec(seed, version) for seed in range(settings.starts)]
            if protected and not fresh:
                have = store.load()
                store.extend(
                    r for r in _committed_runs(committed.path, specs) if r["key"] not in have
                )
            report = execute_in(store, specs, description=f"best known {target.name}", **execution)
            records = list(report.records)
            entries = _checked_out(out)  # re-read: keep every other entry
            polished = (
                polish_starts(
                    target.problem_name, records, settings.gradient_starts, settings.workers
                )
                if settings.polish
                else None
            )
            if target.env_id:
                entry = _env_entry(target, settings.starts, records)
                if polished is not None:
                    entry = _with_polish(entry, polished, "D_um")
                    entry["command"] = target.command(settings.starts, settings.gradient_starts)
                best = min(records, key=lambda r: r["best_value"])
                line = (
                    f"best known D on {target.env_id}: {entry['D_um']:.4f} µm (CMA-ES seed "
                    f"{best['seed']}: {best['best_value']:.4f})"
                )
                unit = "µm"
            else:
                unit = problems.get(target.name).unit
                entry = _problem_entry(target, unit, settings.starts, records)
                if entry is None and (polished is None or polished.get("best") is None):
                    lines.append(f"{target.name}: no start found a feasible design")
                    continue
                if entry is None:  # only a polished start is feasible
                    entry = {"value": math.inf, "unit": unit, "design": None, "optimizer": "cmaes"}
                if polished is not None:
                    entry = _with_polish(entry, polished, "value")
                    entry["command"] = target.command(settings.starts, settings.gradient_starts)
                cmaes_best = min(
                    (r["best_value"] for r in records if r["feasible_found"]), default=math.inf
                )
                line = (
                    f"best known on {target.name}: {entry['value']:.6g} {unit} "
                    f"({entry.get('feasible_starts', 0)}/{len(records)} CMA-ES starts feasible, "
                    f"best {cmaes_best:.6g})"
                )
            certificate = entry.get("polish", {}).get("certificate")
            if certificate is not None:
                line += (
                    f"; polished: KKT residual {certificate['kkt_residual']:.2g} "
                    f"({'certified' if certificate['certified'] else 'NOT certified'}), "
                    f"{entry['polish']['starts_within_1pct']}/{entry['polish']['feasible_ends']} "
                    f"ends within 1 %, {entry['polish']['distinct_local_optima']} distinct optima"
                )
            write, note = _verdict(
                target.name, entries.get(target.name), entry, unit, settings.force
            )
            if write and protected and not settings.update:
                write = False
                note += f"; not written: {out} holds committed results (pass --update to store it)"
            lines.append(line + note)
            if not write:
                continue
            entries[target.name] = entry
            atomic_write_text(out, json.dumps(entries, indent=2) + "\n")
            if protected:  # the committed entry's command must find its runs in the committed store
                known = {r["key"] for r in _committed_runs(committed.path, specs)}
                committed.extend(r for r in records if r["key"] not in known)
        if settings.report:
            rows = best_known_report(path=out)
            write_report(rows, settings.report_path)
            lines.append(f"wrote {settings.report_path} ({len(rows)} problem(s))")
    return lines


# --- command line -------------------------------------------------------------------------------


def _targets(env: str | None, names: list[str], budget: int | None) -> tuple[Target, ...]:
    """The checked targets of ``--env``/``--problem`` (default: :func:`default_problems`)."""
    from mount_env import problems

    env_ids, chosen = [], []
    if env is not None:
        env_ids.append(_single_step_env(env))
    for name in names if names or env is not None else default_problems():
        try:
            problem = problems.get(name)
        except (problems.PluginError, ValueError) as error:
            raise ValueError(f"--problem {name!r}: {error}") from None
        if name in ENV_OF_PROBLEM and not problem.constraints:
            env_ids.append(ENV_OF_PROBLEM[name])  # its best known is its environment's entry
        else:
            chosen.append(problem)
    targets = [Target(e, ENV_BUDGET if budget is None else budget, e) for e in env_ids]
    targets += [
        Target(p.name, budget_for(p.name, p.dim) if budget is None else budget) for p in chosen
    ]
    return tuple(dict.fromkeys(targets))  # each once, in order


@dataclass(frozen=True)
class VerifyBestKnown:
    """``--verify``: re-evaluate the stored designs of ``path``; no search."""

    path: Path
    local_check: bool = False
    """``--local-check``: also start a finite-difference SLSQP search from every stored design
    (:func:`mount_env.problems.certify.finite_difference_check`); it may gain at most
    :data:`LOCAL_CHECK_GAIN`."""


LOCAL_CHECK_GAIN = 1e-3
"""The most that an independent local search (SLSQP, central-difference jacobians) started at a
best known may improve it, relative, for the best known to pass ``--verify --local-check``: the
gradient issue's 0.1 %. More says the stored design is not a local optimum."""


def _local_checks(entries: dict[str, Any]) -> list[Check]:
    """One check per entry: what a finite-difference SLSQP search from its design gains."""
    from mount_env import problems
    from mount_env.problems.certify import finite_difference_check

    checks = []
    for key, entry in entries.items():
        problem = problems.get(ENV_PROBLEMS.get(key, key))
        found = finite_difference_check(problem, np.asarray(entry["design"], dtype=float))
        checks.append(
            Check(
                key,
                f"FD-SLSQP from it gains <= {LOCAL_CHECK_GAIN:.1%}",
                f"{found.start_value:.6g}",
                f"{found.value:.6g} ({found.improvement:.2e} better, "
                f"{found.evaluations} evaluations)",
                found.improvement <= LOCAL_CHECK_GAIN,
            )
        )
    return checks


def _evaluate_entry(key: str, design: np.ndarray) -> tuple[float, bool]:
    """(value, feasible) of a stored design: a problem's entry by its problem, an environment's
    entry by the problem it is (``paper`` for EngineMount-v0)."""
    from mount_env import problems

    name = ENV_PROBLEMS.get(key, key)
    problem = problems.get(name)
    if design.shape != (problem.dim,):
        raise ValueError(
            f"entry {key!r} has a design of shape {design.shape}, problem {name!r} has "
            f"{problem.dim} variables"
        )
    ev = problem.evaluate(design)
    return float(ev.value[0]), bool(ev.feasible[0])


def verify(settings: VerifyBestKnown) -> tuple[bool, str]:
    """Every stored best-known design re-evaluated and checked: (all agree, the report)."""
    path = settings.path
    if not path.is_file():
        raise ValueError(f"--out {path}: no best-known file to verify")
    entries = read_best_known(path)
    checks = check_best_known(entries, _evaluate_entry)
    preamble = [
        "Each stored design re-evaluated here (no search is rerun): its value must be "
        f"within {BEST_KNOWN_RTOL:g} relative of the stored one (only the order of "
        "floating-point sums may differ) and the design feasible."
    ]
    if settings.local_check:
        checks += _local_checks(entries)
        preamble.append(
            "With --local-check, SciPy's SLSQP on the epigraph form (min t: every mount peak "
            "<= t, every g <= 0, the box) starts at each design with jacobians by central "
            "differences of the values (not the kernel's derivatives); the best feasible point "
            f"it evaluates may beat the stored value by at most {LOCAL_CHECK_GAIN:.1%} relative."
        )
    text = render(
        checks,
        committed=path,
        rerun=None,
        preamble=preamble,
    )
    if settings.local_check:  # a report to keep: say what made it
        text += "\n" + provenance_markdown(result_provenance()) + "\n"
    return all(c.ok for c in checks), text


def parse_args(argv: list[str] | None = None) -> BestKnownSettings | VerifyBestKnown:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="experiments/best_known.py",
        description="Long multi-start IPOP-CMA-ES searches for the best known value of every "
        "problem (default), of --problem NAME or of --env ENV_ID; resumable.",
    )
    parser.add_argument(
        "--env",
        default=None,
        help=f"a one-step design environment, e.g. {DEFAULT_ENV} (the problem 'paper'), "
        f"{ENV_BUDGET} evaluations per start by default",
    )
    parser.add_argument(
        "--problem",
        action="append",
        default=[],
        help="a registered problem (repeatable); print(mount_env.problems.available()) lists "
        "them. Default without --env: every problem but 'paper'",
    )
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help="evaluations per start for every target (default: each problem's own, from "
        f"mount_env.benchmark.best_known.BUDGETS, else {EVALUATIONS_PER_DIM} x dim)",
    )
    parser.add_argument(
        "--starts",
        type=int,
        default=None,
        help=f"independent seeded starts (default {DEFAULT_STARTS})",
    )
    parser.add_argument(
        "--no-polish",
        action="store_true",
        help="keep the CMA-ES starts as they end (no gradient polish, no certificate): the "
        "search as it was before the gradients",
    )
    parser.add_argument(
        "--polish-only",
        action="store_true",
        help="run no CMA-ES start: polish each stored entry's design and the gradient starts "
        "by the gradient method, and record the polish and its KKT certificate in the entry",
    )
    parser.add_argument(
        "--gradient-starts",
        type=int,
        default=None,
        help="uniform random starts polished by the gradient method besides the CMA-ES starts, "
        f"each of which is polished too (default {DEFAULT_GRADIENT_STARTS}; 0: none)",
    )
    parser.add_argument(
        "--out",
        type=out_path,
        default=BEST_KNOWN_PATH,
        help=f"the JSON file of best-known entries (default {BEST_KNOWN_PATH}); the runs go to "
        f"{STORE_NAME} beside it ({RESULTS_DIR} for the default)",
    )
    parser.add_argument(
        "--report",
        action="store_true",
        help=f"after the search, write problems/{REPORT_NAME} beside --out ({REPORT_PATH} for "
        "the default): per problem its "
        "value, feasibility, rigid-body modes and variables at bounds",
    )
    parser.add_argument(
        "--verify",
        action="store_true",
        help="run no search: re-evaluate every stored design of --out and check that its value "
        f"is within {BEST_KNOWN_RTOL:g} relative of the stored one and that it is feasible "
        "(exit 0 when all are, 1 with the differences listed); excludes --env, --problem, "
        "--budget, --starts and --report",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace a stored entry even by a worse result (default: a stored best known is "
        "replaced only by a better one, and kept otherwise)",
    )
    parser.add_argument(
        "--update",
        action="store_true",
        help="allow writing into a committed best-known file (the default --out is one); "
        "without it a search on a committed file only says what it would store",
    )
    parser.add_argument(
        "--local-check",
        action="store_true",
        help="with --verify: also start a finite-difference SLSQP search from every stored "
        f"design and fail an entry it improves by more than {LOCAL_CHECK_GAIN:.1%}% (minutes; "
        "the report ends with its provenance)",
    )
    add_execution_arguments(parser)
    args = parser.parse_args(argv)
    execution = execution_settings(args)
    if args.local_check and not args.verify:
        raise ValueError("--local-check checks the stored designs: it needs --verify")
    if args.verify:
        chosen = {
            "--env": args.env,
            "--problem": args.problem or None,
            "--budget": args.budget,
            "--starts": args.starts,
            "--gradient-starts": args.gradient_starts,
            "--report": args.report or None,
        }
        given = [flag for flag, value in chosen.items() if value is not None]
        if given:
            raise ValueError(
                f"--verify re-evaluates the stored designs only; drop {', '.join(given)}"
            )
        return VerifyBestKnown(Path(args.out), local_check=args.local_check)
    budget = None if args.budget is None else positive_flag("--budget", args.budget)
    starts = positive_flag("--starts", DEFAULT_STARTS if args.starts is None else args.starts)
    gradient_starts = (
        DEFAULT_GRADIENT_STARTS if args.gradient_starts is None else args.gradient_starts
    )
    if gradient_starts < 0:
        raise ValueError(f"--gradient-starts must be an integer >= 0, got {gradient_starts}")
    return BestKnownSettings(
        gradient_starts=gradient_starts,
        polish_only=args.polish_only,
        polish=not args.no_polish,
        targets=_targets(args.env, list(args.problem), budget),
        starts=starts,
        out=args.out,
        report=args.report,
        force=args.force,
        update=args.update,
        **execution,
    )


def main(argv: list[str] | None = None) -> int:
    return verifying_main(
        parse_args,
        VerifyBestKnown,
        verify,
        run,
        lambda lines: "\n".join(lines) + "\n",
        argv,
        "experiments/best_known.py",
    )
