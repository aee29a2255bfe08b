"""The comparison behind ``experiments/compare.py``: every optimiser × seed on one target (an
environment or a problem), or on every (problem, optimiser, seed) of the problem suite at once.

The suite (:func:`run_suite`, the default of ``compare.py``) keeps one resumable store for all its
jobs, writes per problem the table of a one-target comparison, and across problems the ranking,
the aggregated runtime ECDF and the data profile of :mod:`.suite_stats`.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import re
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mount_env._help import HelpFormatter

from . import provenance
from .jobs import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_JOB_TIMEOUT_S,
    DEFAULT_WORKER_TIMEOUT_S,
    JobSpec,
    add_execution_arguments,
    execute_in,
    execution_of,
    execution_settings,
    guarded,
    invoked_as,
    job_dim,
    open_output,
    optimizer_label,
    out_path,
    positive_flag,
    result_provenance,
)
from .outputs import add_update_flag, default_out, resolve_out
from .report import (
    markdown_table,
    plot_convergence,
    plot_ecdf,
    simple_markdown_table,
    timings_table,
    wall_time_shares,
    write_csv,
    write_grouped_csv,
)
from .stats import summarize, target_ladder
from .store import StoreError, atomic_write_text
from .verify import Tolerances

__all__ = [
    "DEFAULT_BUDGET",
    "DEFAULT_BUDGET_PER_DIM",
    "Budget",
    "ComparisonSettings",
    "SuiteSettings",
    "VerifySettings",
    "load_best_known",
    "main",
    "parse_optimizer_list",
    "random_design_median",
    "read_best_known",
    "resolve_optimizers",
    "run",
    "run_suite",
    "suite_optimizers",
    "suite_problems",
    "verify",
]

DEFAULT_ENV = "mount_env/EngineMount-v0"
DEFAULT_OUT = default_out("compare")
"""Where a one-target comparison (``--env`` or ``--problem``) writes by default (git-ignored; the
committed one is results/compare, rewritten only with ``--out results/compare --update``)."""
DEFAULT_SUITE_OUT = default_out("suite")
"""Where the suite comparison writes by default (git-ignored; the committed suite is
results/suite, rewritten only with ``--out results/suite --update``)."""
DEFAULT_BUDGET = 2000
"""Evaluations per run of a one-target comparison, unless ``--budget``/``--budget-per-dim``."""
DEFAULT_BUDGET_PER_DIM = 20
"""Evaluations per run of the suite, per dimension of the problem (COCO's convention): 440 on
the 22-variable paper problems, 840 on ``v6-60``. Chosen so that ``make compare`` (every
optimiser, seeds 0–4) finishes within 15 minutes on a 2-core machine (docs/benchmarks.md): optuna's
TPE costs about 0.1 s per trial after a few hundred trials, growing with its history, so its
runs take most of the time and grow with the square of the budget."""
SUITE_EXTRA_CONFIGURATIONS = ("cmaes(bipop=True)",)
"""Configurations the suite runs besides every registered optimiser with its defaults (each only
when its optimiser offers the option)."""
BEST_KNOWN_PATH = Path(__file__).resolve().parents[1] / "problems" / "data" / "best_known.json"
"""The best-known file in the source tree, where ``experiments/best_known.py`` writes: package
data (``mount_env.problems.suite.BEST_KNOWN_RESOURCE`` reads it), so an installed wheel has it."""
TARGET_MARGIN = 0.01
"""A run succeeds when its best D is within 1 % of the best known D."""


def _version() -> str:
    import mount_env

    return mount_env.__version__


# --- optimiser configurations: "aca,aca(p_m=0.02),cmaes" ------------------------------------


def _split_top_level(text: str) -> list[str]:
    """Split at the commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"":
            quote = char
        elif char in "([{":
            depth += 1
        elif char in ")]}":
            depth -= 1
        elif char == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return parts


def _parse_item(item: str, flag: str) -> tuple[str, dict[str, Any]]:
    item = item.strip()
    if "(" not in item:
        return item, {}
    name, _, rest = item.partition("(")
    name = name.strip()
    if not name or not rest.endswith(")"):
        raise ValueError(f"{flag}: cannot read {item!r}; write NAME or NAME(option=value, ...)")
    try:
        call = ast.parse(f"f({rest}", mode="eval").body
        assert isinstance(call, ast.Call)
        if call.args:
            raise ValueError("positional values")
        options = {kw.arg: ast.literal_eval(kw.value) for kw in call.keywords}
        if None in options:
            raise ValueError("**")
    except (SyntaxError, ValueError, AssertionError) as error:
        raise ValueError(
            f"{flag}: cannot read the options of {item!r} ({error}); write "
            "NAME(option=value, ...) with Python literals, e.g. aca(p_m=0.02)"
        ) from None
    return name, options


def parse_optimizer_list(text: str, flag: str = "--optimizers") -> list[tuple[str, dict[str, Any]]]:
    """``"aca,aca(p_m=0.02, p_c=0.7),cmaes"`` → [(name, options), ...], in order."""
    items = [item for item in _split_top_level(text) if item.strip()]
    if not items:
        raise ValueError(f"{flag}: no optimiser named in {text!r}")
    return [_parse_item(item, flag) for item in items]


def _usable_optimizers(env: bool = False) -> list[str]:
    """Every registered optimiser that can run; broken plugins are skipped with a warning.

    ``env``: for an environment target, without the gradient optimisers (an environment offers
    no gradients; they run on problems).
    """
    import optimizers

    names = []
    for name, info in optimizers.available().items():
        if getattr(info, "broken", False):
            print(f"warning: skipping broken optimiser {name!r}: {info.status}", file=sys.stderr)
            continue
        if env and info.kind == "gradient":
            continue
        names.append(name)
    return names


def resolve_optimizers(
    configs: Sequence[str | tuple[str, Mapping[str, Any]]],
    env_id: str,
    budget: int,
    flag: str = "--optimizers",
    problem: str = "",
) -> list[tuple[str, str, dict[str, Any]]]:
    """(label, name, options) of each configuration, checked before anything runs.

    Each name must name a working optimiser (an unknown name or a broken plugin is a ValueError
    naming it) and its options must pass the optimiser's own ``resolve_options``. A
    configuration listed twice, or two that resolve to the same options, are refused: each run
    would be counted twice.
    """
    import optimizers

    version, dim = _version(), job_dim(env_id, problem)
    out: list[tuple[str, str, dict[str, Any]]] = []
    seen: dict[str, str] = {}
    for config in configs:
        if isinstance(config, str):
            [(name, options)] = parse_optimizer_list(config, flag)
        else:
            name, options = config[0], dict(config[1])
        label = optimizer_label(name, options)
        try:
            cls = optimizers.get(name)
        except (optimizers.PluginError, KeyError, ValueError) as error:
            raise ValueError(f"{flag}: optimiser {name!r} cannot be used: {error}") from None
        if env_id and cls.kind == "gradient":
            raise ValueError(
                f"{flag}: optimiser {name!r} is of kind 'gradient' and needs a problem's exact "
                f"gradients, which the environment {env_id!r} does not offer; run it on a "
                "problem (--problem NAME, or the suite)"
            )
        try:
            cls.resolve_options(options, dim=dim, budget=budget)
        except (TypeError, ValueError) as error:
            raise ValueError(f"{flag}: {label}: {error}") from None
        key = JobSpec(name, 0, budget, env_id, version, options, problem=problem).key
        if key in seen:
            same = "is listed twice" if seen[key] == label else f"is the same as {seen[key]!r}"
            raise ValueError(
                f"{flag}: {label!r} {same} (the same resolved options); list each "
                "configuration once"
            )
        seen[key] = label
        out.append((label, name, dict(options)))
    return out


# --- the best known D ------------------------------------------------------------------------


def read_best_known(path: Path = BEST_KNOWN_PATH) -> dict[str, dict[str, Any]]:
    """The whole best-known file (env id → entry), checked; a ValueError names the file.

    A missing file is an empty mapping. Every entry needs a finite ``D_um`` > 0.
    """
    path = Path(path)
    if not path.exists():
        return {}
    if path.is_dir():
        raise ValueError(f"best-known file {path} is a folder, not a JSON file")
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise ValueError(f"best-known file {path} cannot be read as JSON: {error}") from None
    if not isinstance(entries, dict):
        raise ValueError(
            f"best-known file {path} must hold a JSON object (env id → entry), "
            f"not {type(entries).__name__}"
        )
    for env_id, entry in entries.items():
        # An environment's entry holds D_um; a problem's (keyed by its name) holds value.
        key = "D_um" if not isinstance(entry, dict) or "value" not in entry else "value"
        value = entry.get(key) if isinstance(entry, dict) else None
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and value > 0):
            raise ValueError(
                f"best-known file {path}: entry {env_id!r} needs a finite {key!r} > 0, "
                f"got {value!r}"
            )
    return entries


def load_best_known(env_id: str, path: Path = BEST_KNOWN_PATH) -> dict[str, Any] | None:
    """The stored result of ``experiments/best_known.py`` for this environment, if there is one."""
    return read_best_known(path).get(env_id)


def random_design_median(env_id: str, n: int = 10_000, seed: int = 0, problem: str = "") -> float:
    """Median value of uniformly random actions (D in µm on the default environment), or of
    uniformly random normalised designs of ``problem`` when ``env_id`` is empty (their value,
    feasible or not): the easy end of the target ladder."""
    if not env_id:
        from mount_env import problems

        p = problems.get(problem)
        return float(np.median(p.evaluate(p.random_designs(n, seed)).value))
    import gymnasium as gym

    import mount_env  # noqa: F401

    env = gym.make(env_id)
    try:
        env.reset(seed=seed)
        actions = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, env.action_space.shape[0]))
        return float(np.median(-env.unwrapped.reward_batch(actions.astype(np.float32))))
    finally:
        env.close()


# --- the comparison ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ComparisonSettings:
    optimizers: tuple[str, ...]
    """Configurations: a name, or ``name(option=value, ...)``."""
    budget: int
    seeds: int
    env_id: str
    out: Path
    workers: int
    problem: str = ""
    """A registered problem run through its objective (then ``env_id`` is empty)."""
    scheduler: str | None = None
    fresh: bool = False
    progress: bool = True
    best_known_path: Path = BEST_KNOWN_PATH
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S
    worker_timeout: float = DEFAULT_WORKER_TIMEOUT_S
    job_timeout: float = DEFAULT_JOB_TIMEOUT_S
    budget_per_dim: int | None = None
    """Set when ``budget`` was given as evaluations per dimension (the tables then say so)."""

    def configurations(self) -> list[tuple[str, str, dict[str, Any]]]:
        """(label, name, options) of every configuration, checked (ValueError otherwise)."""
        return resolve_optimizers(self.optimizers, self.env_id, self.budget, problem=self.problem)

    def labelled_specs(self) -> list[tuple[str, JobSpec]]:
        """(label, job) for every configuration × seed."""
        version = _version()
        return [
            (
                label,
                JobSpec(
                    name, seed, self.budget, self.env_id, version, options, problem=self.problem
                ),
            )
            for label, name, options in self.configurations()
            for seed in range(self.seeds)
        ]

    def specs(self) -> list[JobSpec]:
        return [spec for _, spec in self.labelled_specs()]

    @property
    def target_name(self) -> str:
        """What the tables name: the environment id, or ``problem NAME``."""
        return f"`{self.env_id}`" if self.env_id else f"problem `{self.problem}`"

    def labels(self) -> tuple[str, str, str]:
        """(symbol, unit, axis label) of the objective: D in µm on an environment."""
        if self.env_id:
            return "D", "µm", "peak mount displacement D (µm)"
        from mount_env import problems

        p = problems.get(self.problem)
        symbol = {"peak_displacement": "D", "peak_force": "P"}.get(p.objective, "value")
        return symbol, p.unit, p.value_label

    def best_known(self) -> tuple[float | None, str]:
        """(stored best known value, where it comes from)."""
        if self.env_id:
            stored = load_best_known(self.env_id, self.best_known_path)
            return (None, "") if stored is None else (float(stored["D_um"]), "")
        from mount_env import problems

        bk = problems.get(self.problem).best_known
        return (None, "") if bk is None else (bk.value, bk.command)


def run(settings: ComparisonSettings) -> dict[str, Any]:
    """Run what is missing, then rewrite the tables and plots from every run in the store.

    Everything is checked before any job runs: the configurations, the best-known file and the
    output folder (which stays locked until the reports are written).
    """
    out = settings.out
    labelled = settings.labelled_specs()
    specs = [spec for _, spec in labelled]
    label_of = {spec.key: label for label, spec in labelled}
    stored = settings.best_known()
    with open_output(out, "--out") as store:
        report = execute_in(store, specs, description="compare", **execution_of(settings))
        records = [{**r, "optimizer": label_of[r["key"]]} for r in report.records]
        with _writing_reports(out):
            result = _write_reports(settings, records, stored)
    return {**result, "ran": report.ran, "skipped": report.skipped, "records": records}


@contextmanager
def _writing_reports(out: Path) -> Iterator[None]:
    """A file that cannot be written (a full disk) is a StoreError naming it: the runs are
    stored; each table is written after its plots, so none points at a plot that is missing."""
    try:
        yield
    except OSError as error:
        where = f" {error.filename}" if error.filename else ""
        raise StoreError(
            f"--out {out}: cannot write{where} ({error.strerror or error}); every run is stored "
            "in runs.jsonl, the same command writes the tables once there is room"
        ) from None


def _reference(
    records: Sequence[Mapping[str, Any]], stored: float | None
) -> tuple[float | None, str]:
    """(best known value the target rests on, "" or why it is not the stored one).

    The stored best known, unless a run here beat it or there is none: then the best feasible
    value of these runs. None when there is neither.
    """
    feasible = [r["best_value"] for r in records if r["feasible_found"]]
    best_here = min(feasible) if feasible else None
    if stored is not None and (best_here is None or stored <= best_here):
        return stored, ""
    if best_here is not None:
        why = "beats the stored best known" if stored is not None else "no stored best known"
        return best_here, f"this comparison ({why})"
    return None, ""


def _write_reports(
    settings: ComparisonSettings,
    records: list[dict[str, Any]],
    stored: tuple[float | None, str],
) -> dict[str, Any]:
    out = settings.out
    symbol, unit, axis_label = settings.labels()
    stored_value, command = stored
    best_known, source = _reference(records, stored_value)
    if best_known is None:
        raise ValueError(
            f"no run found a feasible design of {settings.target_name} and it has no best known; "
            "raise --budget"
        )
    if not source:
        source = "experiments/best_known.py" if settings.env_id else f"`{command}`"
    target = best_known * (1.0 + TARGET_MARGIN)
    easy = random_design_median(settings.env_id, problem=settings.problem)
    targets = target_ladder(best_known, easy)
    rows = summarize(records, target)

    table = markdown_table(rows, target, symbol, unit)
    budget = f"{settings.budget} evaluations per run"
    if settings.budget_per_dim is not None:
        budget = f"{settings.budget_per_dim} × dim = {budget}"
    header = [
        f"# Optimiser comparison on {settings.target_name}",
        "",
        f"- budget: {budget}; seeds 0–{settings.seeds - 1}; mount-env {_version()}",
        f"- best known {symbol}: {best_known:.3f} {unit} (from {source}); target = best known "
        f"+ 1 % = {target:.3f} {unit}",
        f"- median {symbol} of a uniformly random design: {easy:.1f} {unit}",
        f"- median {symbol} [IQR] is over seeds; the p-value is the two-sided Mann–Whitney "
        f"rank-sum test of each optimiser's best {symbol} against the best optimiser's",
        "- wall times depend on the machine: they are in `timings.md` and `timings.csv` beside "
        "this file, which are not committed",
        "",
        table,
        "![convergence](convergence.png)",
        "",
        "![ecdf](ecdf.png)",
        "",
    ]
    plot_convergence(
        out / "convergence.png",
        [r for r in records if r["feasible_found"]],
        settings.budget,
        best_known=best_known,
        value_label=axis_label,
    )
    plot_ecdf(out / "ecdf.png", records, targets, settings.budget, unit=unit)
    prov = result_provenance()
    atomic_write_text(out / "results.md", "\n".join(header) + "\n" + provenance.markdown(prov))
    write_provenance(out, prov)
    constants = {
        "env_id": settings.env_id or settings.problem,
        "budget": settings.budget,
        "target_value": target,
        "best_known_value": best_known,
    }
    write_csv(out / "results.csv", rows, constants)
    timings = timings_table(rows)
    atomic_write_text(
        out / "timings.md",
        f"# Wall times of the comparison on {settings.target_name} (this machine)\n\n"
        f"Budget {settings.budget} evaluations per run. Each worker is warmed up (imports, "
        "compiled kernels) before its first job, so a run's time is its optimisation alone.\n\n"
        + timings,
    )
    write_csv(
        out / "timings.csv",
        rows,
        {"env_id": settings.env_id or settings.problem, "budget": settings.budget},
        fields=["optimizer", "runs", "median_wall_time_s"],
    )
    return {
        "rows": rows,
        "table": table,
        "timings": timings,
        "target_value": target,
        "best_known_value": best_known,
    }


# --- the suite: every (problem, configuration, seed) ------------------------------------------


@dataclass(frozen=True)
class Budget:
    """Evaluations per run: a fixed count, or so many per dimension of the problem (COCO's
    convention, which gives a 42-variable problem twice the evaluations of a 21-variable one)."""

    evaluations: int | None = None
    per_dim: int | None = None

    def __post_init__(self) -> None:
        if (self.evaluations is None) == (self.per_dim is None):
            raise ValueError(
                "a Budget needs exactly one of evaluations and per_dim, got "
                f"evaluations={self.evaluations!r}, per_dim={self.per_dim!r}"
            )
        name = "evaluations" if self.per_dim is None else "per_dim"
        value = getattr(self, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"Budget {name} must be an integer >= 1, got {value!r}")

    def of(self, dim: int) -> int:
        """The evaluations of one run on a problem of dimension ``dim``."""
        return self.evaluations if self.per_dim is None else self.per_dim * int(dim)

    def describe(self) -> str:
        """What the tables say: "K × dim evaluations per run" or "N evaluations per run"."""
        if self.per_dim is None:
            return f"{self.evaluations} evaluations per run"
        return f"{self.per_dim} × dim evaluations per run"


def suite_problems() -> tuple[str, ...]:
    """The suite: every registered, working problem of :mod:`mount_env.problems`.

    That is the built-in problems (in the manual's order) and then, by name, every other
    registered one: third-party plugins of the entry-point group ``mount_env.problems`` and
    problems registered in this process. A broken plugin is skipped with a warning.
    """
    from mount_env import problems
    from mount_env.problems.suite import CAR_PROBLEMS

    catalogue = problems.available()
    for name, info in catalogue.items():
        if info.broken:
            print(f"warning: skipping broken problem {name!r}: {info.status}", file=sys.stderr)
    usable = [name for name, info in catalogue.items() if not info.broken]
    built_in = [n for n in ("paper", "paper-admissible", *CAR_PROBLEMS) if n in usable]
    return (*built_in, *sorted(set(usable) - set(built_in)))


def suite_optimizers() -> tuple[str, ...]:
    """The suite's configurations: every usable registered optimiser with its defaults (an RL
    optimiser trains on the problem's objective as a one-step environment with a constant
    observation, which is `EngineMount-v0` on that problem), then
    :data:`SUITE_EXTRA_CONFIGURATIONS` whose option the optimiser offers."""
    import optimizers

    configs = list(_usable_optimizers())
    for config in SUITE_EXTRA_CONFIGURATIONS:
        [(name, options)] = parse_optimizer_list(config)
        if name in configs and set(options) <= set(optimizers.get(name).options):
            configs.append(config)
    return tuple(configs)


def _folder_name(problem: str) -> str:
    """The sub-folder of a problem's report: its name, with anything but [A-Za-z0-9._-] → _."""
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", problem).strip(".") or "_"
    return name


@dataclass(frozen=True)
class SuiteSettings:
    """Every configuration × seed on every problem: one store, one executor, one report."""

    optimizers: tuple[str, ...]
    """Configurations: a name, or ``name(option=value, ...)``."""
    problems: tuple[str, ...]
    budget: Budget
    seeds: int
    out: Path = DEFAULT_SUITE_OUT
    workers: int = 1
    scheduler: str | None = None
    fresh: bool = False
    progress: bool = True
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S
    worker_timeout: float = DEFAULT_WORKER_TIMEOUT_S
    job_timeout: float = DEFAULT_JOB_TIMEOUT_S

    def __post_init__(self) -> None:
        if not self.problems:
            raise ValueError("--problems: no problem named; give at least one")
        twice = sorted({p for p in self.problems if self.problems.count(p) > 1})
        if twice:
            raise ValueError(f"--problems: {', '.join(map(repr, twice))} listed twice")
        folders: dict[str, str] = {}
        for problem in self.problems:
            other = folders.setdefault(_folder_name(problem), problem)
            if other != problem:
                raise ValueError(
                    f"--problems: {other!r} and {problem!r} would share the report folder "
                    f"{_folder_name(problem)!r}"
                )
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ValueError(f"--seeds must be an integer >= 1, got {self.seeds!r}")

    def budget_of(self, problem: str) -> int:
        return self.budget.of(job_dim("", problem))

    def configurations(self) -> dict[str, list[tuple[str, str, dict[str, Any]]]]:
        """Per problem, (label, name, options) of every configuration, checked on that problem
        (its dimension and budget), before anything runs."""
        return {
            problem: resolve_optimizers(
                self.optimizers, "", self.budget_of(problem), problem=problem
            )
            for problem in self.problems
        }

    def labelled_specs(self) -> list[tuple[str, JobSpec]]:
        """(label, job) of every problem × configuration × seed.

        The costliest problems (budget × scenarios) come first, so that a pool ends on short
        jobs rather than waiting for one long one; the tables do not depend on the order.
        """
        from mount_env import problems

        version = _version()
        configurations = self.configurations()

        def cost(problem: str) -> int:
            return self.budget_of(problem) * len(problems.get(problem).scenarios)

        order = sorted(self.problems, key=lambda p: -cost(p))
        return [
            (
                label,
                JobSpec(name, seed, self.budget_of(problem), "", version, options, problem=problem),
            )
            for problem in order
            for label, name, options in configurations[problem]
            for seed in range(self.seeds)
        ]

    def specs(self) -> list[JobSpec]:
        return [spec for _, spec in self.labelled_specs()]


def run_suite(settings: SuiteSettings) -> dict[str, Any]:
    """Run every (problem, configuration, seed) that is not in ``OUT/runs.jsonl`` yet, all
    submitted at once to the executor, then rewrite every table and plot from the store.

    Everything is checked first: the problems, the configurations on each problem, the output
    folder (locked until the reports are written).
    """
    labelled = settings.labelled_specs()
    specs = [spec for _, spec in labelled]
    label_of = {spec.key: label for label, spec in labelled}
    with open_output(settings.out, "--out") as store:
        report = execute_in(store, specs, description="suite", **execution_of(settings))
        records = [{**r, "optimizer": label_of[r["key"]]} for r in report.records]
        with _writing_reports(settings.out):
            result = _write_suite_reports(settings, records)
    return {**result, "ran": report.ran, "skipped": report.skipped, "records": records}


PROBLEM_NOTES = {
    "paper": "the paper's problem without constraints; its optimum puts the four lead angles "
    "equal and most orientation angles on their bounds, so it rewards going to the box's faces "
    "(where the paper-literal ACA's upward drift happens to lead)",
    "paper-admissible": "the same D with orientations ±45°, every natural frequency in 1–12 Hz "
    "and a sag of at most 25 mm; 15 random designs in 20 000 are feasible, so it rewards finding "
    "the feasible region at all and then descending along its boundary",
    "i4-car": "the worst mount force over five speeds with stiffness variables and five "
    "constraints no random design meets; rewards constraint handling on a smooth, interior "
    "optimum (no variable of the best known design on a bound)",
    "i3-car": "as i4-car on a three-cylinder engine with a first-order rocking couple; long "
    "searches (150 000 evaluations) end between 25 and 80 N, so it rewards global search and "
    "restarts",
    "v6-60": "the largest space (42 variables, four mounts); long searches (150 000 "
    "evaluations) end between 20 and 61 N, so it rewards scaling with the dimension and "
    "restarts",
    "i4-car-robust": "i4-car's worst case over 40 scenarios (±15 % stiffness draws): a kinked "
    "maximum of many smooth functions, eight times costlier per evaluation",
}
"""One line per built-in problem on what it rewards (docs/problems.md; a plugin problem shows
its own description instead)."""

ECDF_POINTS = 200
"""Budgets at which the aggregated ECDFs and the data profile are drawn (log-spaced)."""
DATA_PROFILE_TAU = 1e-2
"""The data profile's tolerance: a run solves its problem once it has closed 99 % of the gap from
the random-design median to the best known."""


def write_provenance(out: Path, prov: Mapping[str, Any]) -> None:
    """``provenance.json`` beside a results.md: how the tables were made, for
    :func:`provenance.compare` to say whether a rerun may be asked to agree exactly."""
    atomic_write_text(out / "provenance.json", json.dumps(prov, indent=2) + "\n")


def centre_entry(problem: Any) -> dict[str, Any]:
    """The box centre's verdict (normalised design 0, one deterministic evaluation): the
    reference line of a problem's table, what a design with no search at all gets."""
    ev = problem.evaluate(problem.space.to_physical(np.zeros((1, problem.dim))))
    return {
        "value": float(ev.value[0]),
        "penalized": float(ev.penalized[0]),
        "feasible": bool(ev.feasible[0]),
    }


def _centre_row(centre: Mapping[str, Any], target: float | None, symbol: str) -> str:
    """The centre as a table line under the optimisers' rows (same columns; not ranked)."""
    value = centre["value"]
    if centre["feasible"]:
        shown = f"{value:.2f} [{value:.2f}, {value:.2f}] | {value:.2f}"
        reached = target is not None and value <= target
    else:
        shown = f"inf (infeasible, {symbol} {value:.2f}) | inf"
        reached = False
    hit = "—" if target is None else ("100%" if reached else "0%")
    feasible = "100%" if centre["feasible"] else "0%"
    return (
        f"| *centre* (reference: one evaluation, not ranked) | 1 | {shown} | {hit} "
        f"| {'1' if reached else '—'} | — | — | {feasible} |\n"
    )


def _problem_section(
    settings: SuiteSettings,
    problem_name: str,
    records: list[dict[str, Any]],
    prov: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """One problem's report in ``OUT/<problem>/``: the one-target table (with the share of runs
    that found a feasible design), its convergence plot and its ECDF; what the suite needs."""
    from mount_env import problems

    problem = problems.get(problem_name)
    folder = settings.out / _folder_name(problem_name)
    symbol = {"peak_displacement": "D", "peak_force": "P"}.get(problem.objective, "value")
    unit = problem.unit
    budget = settings.budget_of(problem_name)
    stored = None if problem.best_known is None else float(problem.best_known.value)
    best_known, why = _reference(records, stored)
    easy = random_design_median("", problem=problem_name)
    target = None if best_known is None else best_known * (1.0 + TARGET_MARGIN)
    rows = summarize(records, -math.inf if target is None else target)
    table = markdown_table(rows, target, symbol, unit, feasible_column=True, wall_time_column=True)
    centre = centre_entry(problem)
    if best_known is None:
        reference = (
            f"- best known {symbol}: none, and no run found a feasible design: no target "
            "(raise the budget, or run `experiments/best_known.py --problem "
            f"{problem_name}`)"
        )
    else:
        source = why or f"`{problem.best_known.command}`"
        reference = (
            f"- best known {symbol}: {best_known:.3f} {unit} (from {source}); target = best "
            f"known + 1 % = {target:.3f} {unit}"
        )
    lines = [
        f"# Optimiser comparison on problem `{problem_name}`",
        "",
        f"Part of the [suite comparison](../results.md): {problem.description}.",
        "",
        f"- budget: {_budget_text(settings.budget, budget)} (dim {problem.dim}); seeds "
        f"0–{settings.seeds - 1}; mount-env {_version()}",
        reference,
        f"- median {symbol} of a uniformly random design (feasible or not): {easy:.1f} {unit}",
        f"- median {symbol} [IQR] over seeds of each run's best *feasible* {symbol}; a run that "
        'found no feasible design counts as +inf ("feasible" is the share of runs that found '
        f"one); the p-value is the two-sided Mann–Whitney rank-sum test of each optimiser's "
        f"best {symbol} against the best optimiser's",
        "- median wall time / run: on the machine that made the table (its provenance below), "
        "each run's optimisation alone; not reproducible, so it is not in `results.csv` and "
        "`--verify` does not compare it (`../timings.md` has the totals)",
        "- *centre*: the design at the centre of the box (normalised 0), one deterministic "
        "evaluation, as a reference line under the optimisers (not ranked; random search at "
        "the same budget is one of the optimisers)",
        "",
        table + _centre_row(centre, target, symbol),
        "![convergence](convergence.png)",
        "",
    ]
    plot_convergence(
        folder / "convergence.png",
        records,
        budget,
        best_known=best_known,
        value_label=problem.value_label,
        title=f"{problem_name}: median and IQR of the best feasible value so far",
    )
    if best_known is not None and easy > best_known * (1.0 + TARGET_MARGIN):
        plot_ecdf(folder / "ecdf.png", records, target_ladder(best_known, easy), budget, unit=unit)
        lines += ["![ecdf](ecdf.png)", ""]
    if prov is not None:
        lines += [provenance.markdown(prov)]
    atomic_write_text(folder / "results.md", "\n".join(lines))
    return {
        "problem": problem,
        "rows": rows,
        "table": table,
        "budget": budget,
        "symbol": symbol,
        "stored_best_known": stored,
        "best_known": best_known,
        "target": target,
        "random_median": easy,
        "centre": centre,
    }


def _problems_count(names: Sequence[str]) -> str:
    return f"{len(names)} problem" + ("" if len(names) == 1 else "s")


def _budget_text(budget: Budget, evaluations: int) -> str:
    """ "K × dim = N evaluations per run" or "N evaluations per run"."""
    if budget.per_dim is None:
        return f"{evaluations} evaluations per run"
    return f"{budget.per_dim} × dim = {evaluations} evaluations per run"


def _suite_left_out(section: Mapping[str, Any]) -> str:
    """Why a problem gives nothing to the aggregated ECDF and data profile ("" if it does)."""
    if section["stored_best_known"] is None:
        return "it has no best known yet"
    if not section["random_median"] > section["best_known"] * (1.0 + TARGET_MARGIN):
        return "its random-design median is within 1 % of its best known"
    return ""


def _write_suite_reports(settings: SuiteSettings, records: list[dict[str, Any]]) -> dict[str, Any]:
    from .suite_stats import (
        data_profile,
        plot_data_profile,
        plot_runtime_ecdf,
        rank_optimizers,
        ranking_table,
        runtime_ecdf,
        suite_targets,
    )

    out = settings.out
    by_problem = {p: [r for r in records if r["problem"] == p] for p in settings.problems}
    records = [r for runs in by_problem.values() for r in runs]  # the problems' order
    prov = result_provenance()
    sections = {p: _problem_section(settings, p, runs, prov) for p, runs in by_problem.items()}
    dims = {p: s["problem"].dim for p, s in sections.items()}
    left_out = {p: why for p, s in sections.items() if (why := _suite_left_out(s))}
    counted = [p for p in settings.problems if p not in left_out]

    ranking = rank_optimizers(records)
    ranks = ranking_table(ranking)
    figures: list[str] = []
    if counted:
        pooled = [r for r in records if r["problem"] in counted]
        targets = {
            p: suite_targets(sections[p]["random_median"], sections[p]["best_known"])
            for p in counted
        }
        most = max(sections[p]["budget"] for p in counted)
        budgets = np.geomspace(1.0, most, ECDF_POINTS)
        plot_runtime_ecdf(
            runtime_ecdf(pooled, targets, budgets),
            budgets,
            out / "ecdf.png",
            "objective evaluations",
            title=f"{_problems_count(counted)} × 31 targets, from the random-design median to best "
            "known + 1 %",
        )
        per_dim = np.geomspace(
            1.0 / max(dims[p] for p in counted),
            max(sections[p]["budget"] / dims[p] for p in counted),
            ECDF_POINTS,
        )
        plot_runtime_ecdf(
            runtime_ecdf(pooled, targets, per_dim, dims={p: dims[p] for p in counted}),
            per_dim,
            out / "ecdf_per_dim.png",
            "objective evaluations / dim",
            title=f"{_problems_count(counted)} × 31 targets, budget per dimension",
        )
        alphas = np.linspace(  # the data profile's budget axis is linear
            0.0, max(sections[p]["budget"] / (dims[p] + 1) for p in counted), ECDF_POINTS
        )
        plot_data_profile(
            data_profile(
                pooled,
                {p: sections[p]["best_known"] for p in counted},
                {p: sections[p]["random_median"] for p in counted},
                {p: dims[p] for p in counted},
                alphas,
                tau=DATA_PROFILE_TAU,
            ),
            alphas,
            out / "data_profile.png",
            DATA_PROFILE_TAU,
            title=f"Data profile over {_problems_count(counted)}, τ = {DATA_PROFILE_TAU:g}",
        )
        figures = [
            "![aggregated runtime ECDF](ecdf.png)",
            "",
            "![aggregated runtime ECDF per dimension](ecdf_per_dim.png)",
            "",
            "![data profile](data_profile.png)",
            "",
        ]
    else:
        for name in ("ecdf.png", "ecdf_per_dim.png", "data_profile.png"):
            (out / name).unlink(missing_ok=True)  # a stale plot would belie the text

    header = _suite_markdown(settings, sections, ranks, counted, left_out, figures)
    atomic_write_text(out / "results.md", header + "\n\n" + provenance.markdown(prov))
    write_provenance(out, prov)
    write_grouped_csv(
        out / "results.csv",
        [
            (
                {
                    "problem": p,
                    "dim": dims[p],
                    "budget": s["budget"],
                    "target_value": "" if s["target"] is None else s["target"],
                    "best_known_value": "" if s["best_known"] is None else s["best_known"],
                    "random_median": s["random_median"],
                    "centre_value": s["centre"]["value"],
                    "centre_feasible": int(s["centre"]["feasible"]),
                },
                s["rows"],
            )
            for p, s in sections.items()
        ],
    )
    _write_suite_timings(settings, sections, records)
    return {
        "sections": sections,
        "ranking": ranking,
        "table": ranks,
        "left_out": left_out,
        "counted": counted,
    }


def _suite_markdown(
    settings: SuiteSettings,
    sections: Mapping[str, Mapping[str, Any]],
    ranks: str,
    counted: Sequence[str],
    left_out: Mapping[str, str],
    figures: Sequence[str],
) -> str:
    budgets = sorted({s["budget"] for s in sections.values()})
    budget_range = f"{budgets[0]}" if len(budgets) == 1 else f"{budgets[0]}–{budgets[-1]}"
    rows = []
    for p, s in sections.items():
        problem = s["problem"]
        leader = s["rows"][0]
        stored = s["stored_best_known"]
        best = "—" if stored is None else f"{stored:.2f} {problem.unit}"
        centre = s["centre"]
        rows.append(
            (
                f"[`{p}`]({_folder_name(p)}/results.md)",
                problem.dim,
                s["budget"],
                best,
                f"{s['random_median']:.0f} {problem.unit}",
                f"{centre['value']:.2f} {problem.unit}"
                + ("" if centre["feasible"] else " (infeasible)"),
                f"{leader.optimizer} ({leader.median_value:.2f} {problem.unit})",
                PROBLEM_NOTES.get(p, problem.description),
            )
        )
    problems_table = simple_markdown_table(
        (
            "problem",
            "dim",
            "budget",
            "best known",
            "random median",
            "centre",
            "best median",
            "rewards",
        ),
        rows,
        right=(False, True, True, True, True, True, False, False),
    )
    excluded = "".join(
        f"- `{p}` is not in the ECDFs and the data profile: {why}.\n" for p, why in left_out.items()
    )
    lines = [
        "# Optimiser comparison on the problem suite",
        "",
        f"- problems: {', '.join(f'`{p}`' for p in settings.problems)} (every registered "
        "problem of `mount_env.problems`, plugins included, unless `--problems` names some)",
        f"- budget: {settings.budget.describe()} ({budget_range} evaluations); seeds "
        f"0–{settings.seeds - 1}; mount-env {_version()}",
        f"- configurations: {', '.join(f'`{o}`' for o in settings.optimizers)}",
        "- values are each run's best *feasible* value in the problem's units; a run that "
        "found no feasible design counts as +inf; wall times are in `timings.md` (not "
        "committed)",
        "",
        "## Ranking",
        "",
        "Each configuration's median best feasible value on each problem, ranked per problem "
        "(1 = best, ties averaged); the Friedman test asks whether the mean ranks differ at all, "
        "and two mean ranks further apart than the Nemenyi critical difference differ at "
        "α = 0.05.",
        "",
        ranks,
        "## Runtime distributions and data profile",
        "",
        "For each problem 31 targets, log-spaced in (target − best known) from the median of "
        "10 000 uniformly random designs down to the best known + 1 %; the curves give the share "
        "of (run, problem, target) triples reached against evaluations, and against evaluations "
        "per dimension. The data profile (Moré & Wild) gives the share of (problem, run) pairs "
        f"that closed {1 - DATA_PROFILE_TAU:.0%} of the gap from the random-design median to the "
        "best known, against the budget in simplex gradients (dim + 1 evaluations).",
        "",
        excluded,
        *figures,
        "## Problems",
        "",
        "Each problem's table (median [IQR], best, share reaching the target, evaluations to "
        "target, rank-sum p, share of runs with a feasible design) is behind its link; "
        "*centre* is the box centre's value (one evaluation, a reference, not ranked).",
        "",
        problems_table,
    ]
    return "\n".join(lines)


def _write_suite_timings(
    settings: SuiteSettings,
    sections: Mapping[str, Mapping[str, Any]],
    records: Sequence[Mapping[str, Any]],
) -> None:
    """timings.md/.csv: what depends on the machine (git ignores them)."""
    shares = wall_time_shares(records)
    total = sum(item[2] for item in shares)
    share_table = simple_markdown_table(
        ("optimiser", "runs", "total wall time (s)", "share"),
        [(name, n, f"{t:.1f}", f"{share:.0%}") for name, n, t, share in shares],
        right=(False, True, True, True),
    )
    per_problem = simple_markdown_table(
        ("problem", "optimiser", "runs", "median wall time / run (s)"),
        [
            (f"`{p}`", row.optimizer, row.runs, f"{row.median_wall_time_s:.3f}")
            for p, s in sections.items()
            for row in s["rows"]
        ],
        right=(False, False, True, True),
    )
    atomic_write_text(
        settings.out / "timings.md",
        "# Wall times of the suite comparison (this machine)\n\n"
        f"Budget {settings.budget.describe()}. Each worker is warmed up (imports, compiled "
        "kernels) before its first job, so a run's time is its optimisation alone. All runs "
        f"together: {total:.1f} s of worker time.\n\n" + share_table + "\n" + per_problem,
    )
    write_grouped_csv(
        settings.out / "timings.csv",
        [({"problem": p, "budget": s["budget"]}, s["rows"]) for p, s in sections.items()],
        fields=["optimizer", "runs", "median_wall_time_s"],
    )


# --- command line ----------------------------------------------------------------------------


def _single_step_env(env_id: str, flag: str = "--env") -> str:
    """A registered one-step design environment, or the ValueError naming ``flag``."""
    import gymnasium as gym

    import mount_env  # noqa: F401

    known = sorted(k for k in gym.registry if k.startswith("mount_env/"))
    if env_id not in gym.registry:
        raise ValueError(f"{flag}: unknown environment {env_id!r}; known: {', '.join(known)}")
    try:
        env = gym.make(env_id)
    except Exception as error:
        raise ValueError(f"{flag}: environment {env_id!r} cannot be made: {error}") from None
    try:
        from optimizers.runner import check_design_env  # the runner's own check: one rule for both

        check_design_env(env, flag)
    finally:
        env.close()
    return env_id


def _optimizer_list(
    text: str | None, env_id: str, budget: int, problem: str = ""
) -> tuple[str, ...]:
    if text is None:
        configs: list[Any] = _usable_optimizers(env=bool(env_id))
    else:
        configs = parse_optimizer_list(text)
    return tuple(
        label for label, _, _ in resolve_optimizers(configs, env_id, budget, problem=problem)
    )


def _problem_name(name: str, flag: str = "--problem") -> str:
    """A registered, working problem, or the ValueError naming ``flag`` and the known ones."""
    from mount_env import problems

    try:
        problems.get(name)
    except (problems.PluginError, ValueError) as error:
        raise ValueError(f"{flag}: {error}") from None
    return name


def _problem_list(text: str) -> tuple[str, ...]:
    """``"paper,i4-car"`` → the registered, working problems it names, in order."""
    names = tuple(name.strip() for name in text.split(","))
    if not any(names):
        raise ValueError(f"--problems: no problem named in {text!r}; give NAME,NAME,...")
    if not all(names):
        raise ValueError(f"--problems: an empty name in {text!r}; give NAME,NAME,...")
    return tuple(_problem_name(name, "--problems") for name in names)


def _budget(args: argparse.Namespace, suite: bool) -> Budget:
    """The checked ``--budget`` / ``--budget-per-dim`` (one at most; the mode's default else)."""
    if args.budget is not None and args.budget_per_dim is not None:
        raise ValueError(
            f"--budget ({args.budget}) and --budget-per-dim ({args.budget_per_dim}) exclude each "
            "other: give evaluations per run, or per dimension, not both"
        )
    if args.budget is not None:
        return Budget(evaluations=positive_flag("--budget", args.budget))
    if args.budget_per_dim is not None:
        return Budget(per_dim=positive_flag("--budget-per-dim", args.budget_per_dim))
    return Budget(per_dim=DEFAULT_BUDGET_PER_DIM) if suite else Budget(DEFAULT_BUDGET)


def _suite_optimizer_list(
    text: str | None, problem_names: Sequence[str], budget: Budget
) -> tuple[str, ...]:
    configs: list[Any] = list(suite_optimizers()) if text is None else parse_optimizer_list(text)
    labels: tuple[str, ...] = ()
    for problem in problem_names:  # each configuration must work on every problem
        dim = job_dim("", problem)
        resolved = resolve_optimizers(configs, "", budget.of(dim), problem=problem)
        labels = labels or tuple(label for label, _, _ in resolved)
    return labels


@dataclass(frozen=True)
class VerifySettings:
    """``--verify``: rerun the comparison committed in ``committed`` into ``out``, then check."""

    committed: Path
    out: Path
    execution: Mapping[str, Any]
    """The execution flags (workers, scheduler, fresh, progress, timeouts) of the rerun."""


VERIFY_OUT = Path("out/verify")
"""Where ``--verify DIR`` reruns by default: ``out/verify/<name of DIR>`` (git-ignored)."""


def _verify_settings(args: argparse.Namespace, execution: Mapping[str, Any]) -> VerifySettings:
    """The checked ``--verify`` settings: the committed folder's own settings choose what runs,
    so no flag that chooses it may be given, and the rerun never writes into that folder."""
    chosen = {
        "--optimizers": args.optimizers,
        "--budget": args.budget,
        "--budget-per-dim": args.budget_per_dim,
        "--seeds": args.seeds,
        "--problems": args.problems,
        "--env": args.env,
        "--problem": args.problem,
        "--out": args.out,
    }
    given = [flag for flag, value in chosen.items() if value is not None]
    if given:
        raise ValueError(
            f"--verify {args.verify} reruns with the settings its results.md states; drop "
            + ", ".join(given)
        )
    committed = Path(args.verify)
    if not committed.is_dir():
        raise ValueError(f"--verify {committed}: not a folder")
    out = VERIFY_OUT / committed.resolve().name if args.verify_out is None else args.verify_out
    inside = out.resolve()
    if inside == committed.resolve() or committed.resolve() in inside.parents:
        raise ValueError(
            f"--verify-out {out} is inside the committed folder {committed}; the rerun must not "
            "write into it"
        )
    return VerifySettings(committed=committed, out=out, execution=dict(execution))


def verify(settings: VerifySettings) -> tuple[bool, str]:
    """Rerun the committed comparison, then check it: (whether every check agrees, report).

    The report is also written to ``OUT/verify.md``.
    """
    from . import provenance
    from . import verify as checks_lib

    committed = checks_lib.read_committed(settings.committed)
    rerun = parse_args([*committed.argv(), "--out", str(settings.out)])
    rerun = dataclasses.replace(rerun, **settings.execution)
    if isinstance(rerun, SuiteSettings):
        run_suite(rerun)
    else:
        run(rerun)
    ours = checks_lib.read_table((settings.committed / "results.csv").read_text(encoding="utf-8"))
    theirs = checks_lib.read_table((settings.out / "results.csv").read_text(encoding="utf-8"))
    here = {"versions": provenance.package_versions(), "platform": provenance.platform_info()}
    why = checks_lib.exact_mode(checks_lib.read_provenance(settings.committed), here)
    if why:
        ranked = checks_lib.mean_ranks(ours)
        tables = {t for t, _ in ours}
        cd = None
        if committed.suite and len(ranked) >= 2 and len(tables) >= 2:
            from .suite_stats import nemenyi_critical_difference

            cd = nemenyi_critical_difference(len(ranked), len(tables))
        found = checks_lib.check_tolerance(ours, theirs, critical_difference=cd)
    else:
        found = checks_lib.check_exact(ours, theirs)
    text = checks_lib.render(
        found, committed=settings.committed, rerun=settings.out, why_not_exact=why
    )
    atomic_write_text(settings.out / "verify.md", text)
    return all(c.ok for c in found), text


def parse_args(
    argv: list[str] | None = None,
) -> ComparisonSettings | SuiteSettings | VerifySettings:
    """The checked settings: a :class:`SuiteSettings` unless ``--env`` or ``--problem`` names
    one target (then a :class:`ComparisonSettings`)."""
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="experiments/compare.py",
        description="Benchmark every optimiser on every problem of the suite (or on one "
        "environment or problem) and write tables and plots.",
    )
    parser.add_argument(
        "--optimizers",
        metavar="LIST",
        help="comma-separated configurations, each NAME or NAME(option=value, ...), e.g. "
        '"aca,aca(p_m=0.02),cmaes" (default: every usable registered optimiser with its '
        "defaults, the RL ones included, which train on the problem as a one-step environment; "
        "plus " + ", ".join(SUITE_EXTRA_CONFIGURATIONS) + " in the suite)",
    )
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help=f"objective evaluations per run (default {DEFAULT_BUDGET} with --env or --problem)",
    )
    parser.add_argument(
        "--budget-per-dim",
        type=int,
        default=None,
        metavar="K",
        help="objective evaluations per run per dimension of the problem, COCO's convention "
        f"(default {DEFAULT_BUDGET_PER_DIM} for the suite); excludes --budget",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="runs per optimiser, seeds 0..N-1 (default 5)"
    )
    target = parser.add_mutually_exclusive_group()
    target.add_argument(
        "--problems",
        metavar="LIST",
        help="comma-separated registered problems to run as a suite (default, when neither "
        "--env nor --problem is given: every registered problem of mount_env.problems, "
        "plugins included)",
    )
    target.add_argument(
        "--env",
        default=None,
        help=f"one one-step environment id, e.g. {DEFAULT_ENV} (the problem 'paper' as an "
        "environment)",
    )
    target.add_argument(
        "--problem",
        metavar="NAME",
        help="one registered problem (mount_env.problems), run through its objective on the "
        "normalised box so that constraint-handling optimisers get its constraints",
    )
    parser.add_argument(
        "--out",
        type=out_path,
        default=None,
        help="folder for runs.jsonl, results.md/.csv, timings.md/.csv and the plots (default "
        f"{DEFAULT_SUITE_OUT} for the suite, {DEFAULT_OUT} with --env or --problem; committed "
        "results such as results/suite need --update)",
    )
    add_update_flag(parser)
    verify = parser.add_argument_group(
        "verification",
        "--verify DIR reruns the comparison committed in DIR with the settings its results.md "
        "states, into --verify-out, and checks the rerun table by table: exit 0 when it agrees, "
        "1 with the differences listed. Where DIR's provenance gives the versions and platform "
        "found here every number must be equal; otherwise (or with no provenance) "
        + "; ".join(Tolerances().describe())
        + ".",
    )
    verify.add_argument(
        "--verify",
        type=out_path,
        metavar="DIR",
        help="a committed compare.py result (e.g. results/suite or results/compare) to rerun "
        "and check; it is only read. Excludes the flags that choose what to run",
    )
    verify.add_argument(
        "--verify-out",
        type=out_path,
        metavar="DIR",
        help="where the rerun writes its store and tables (default out/verify/<name of DIR>, "
        "git-ignored); a rerun there resumes",
    )
    parser.add_argument(
        "--export",
        nargs=2,
        metavar=("FORMAT", "DIR"),
        default=None,
        help="also write this comparison's runs to DIR in FORMAT once they are done; FORMAT "
        "'ioh' is the IOHprofiler format that IOHanalyzer and iohinspector read "
        "(mount_env/benchmark/ioh.py; default: no export)",
    )
    add_execution_arguments(parser)
    args = parser.parse_args(argv)
    execution = execution_settings(args)
    _export_flag(args.export, args.update)
    if args.verify is not None:
        if args.export is not None:
            raise ValueError(
                "--export with --verify: export a run folder instead, e.g. "
                "experiments/compare.py --export ioh DIR (after the run it names)"
            )
        return _verify_settings(args, execution)
    if args.verify_out is not None:
        raise ValueError(f"--verify-out ({args.verify_out}) needs --verify DIR")
    suite = args.env is None and args.problem is None
    budget = _budget(args, suite)
    seeds = positive_flag("--seeds", 5 if args.seeds is None else args.seeds)
    if suite:
        names = suite_problems() if args.problems is None else _problem_list(args.problems)
        settings = SuiteSettings(
            optimizers=(),
            problems=names,
            budget=budget,
            seeds=seeds,
            out=resolve_out(args.out, DEFAULT_SUITE_OUT, args.update),
            **execution,
        )
        configs = _suite_optimizer_list(args.optimizers, names, budget)
        return dataclasses.replace(settings, optimizers=configs)
    if args.problem is not None:
        problem, env_id = _problem_name(args.problem), ""
    else:
        problem, env_id = "", _single_step_env(args.env)
    evaluations = budget.of(job_dim(env_id, problem))
    return ComparisonSettings(
        optimizers=_optimizer_list(args.optimizers, env_id, evaluations, problem),
        budget=evaluations,
        seeds=seeds,
        env_id=env_id,
        out=resolve_out(args.out, DEFAULT_OUT, args.update),
        problem=problem,
        budget_per_dim=budget.per_dim,
        **execution,
    )


EXPORT_FORMATS = ("ioh",)


def _export_flag(value: Sequence[str] | None, update: bool) -> tuple[str, Path] | None:
    """``--export FORMAT DIR``, checked before anything runs: a known format and a folder that
    may be written (committed results only with ``--update``, as ``--out``)."""
    if value is None:
        return None
    fmt, folder = value
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"--export: unknown format {fmt!r}; known: {', '.join(EXPORT_FORMATS)}")
    try:
        path = out_path(folder)
    except argparse.ArgumentTypeError as error:
        raise ValueError(f"--export DIR {folder!r}: {error}") from None
    return fmt, resolve_out(path, path, update, flag="--export DIR")


def _export(argv: list[str] | None, records: Sequence[Mapping[str, Any]]) -> None:
    """The export ``--export`` asks for, of the records this run reports."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--export", nargs=2, default=None)
    parser.add_argument("--update", action="store_true")
    known = parser.parse_known_args(argv)[0]
    chosen = _export_flag(known.export, known.update)
    if chosen is None:
        return
    from . import ioh

    written = ioh.export(records, chosen[1])
    print(f"{chosen[0]} export: {len(written)} files under {chosen[1]}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    return guarded(lambda: _main(argv))


def _main(argv: list[str] | None) -> int:
    try:
        settings = parse_args(argv)
        with invoked_as("experiments/compare.py", argv):
            if isinstance(settings, VerifySettings):
                agrees, text = verify(settings)
                print(text, end="")
                return 0 if agrees else 1
            if isinstance(settings, SuiteSettings):
                result = run_suite(settings)
                print(result["table"], end="")
                print(f"tables and plots: {settings.out / 'results.md'}", file=sys.stderr)
                _export(argv if argv is not None else sys.argv[1:], result["records"])
                return 0
            result = run(settings)
            _export(argv if argv is not None else sys.argv[1:], result["records"])
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(result["table"], end="")
    return 0
