"""Sequential refinement (issue 14): a policy that improves a random start design in K steps,
against CMA-ES and a local search started from the same designs.

PPO trains on ``EngineMountRefine-v0`` (K = ``steps`` moves of at most ``max_step`` per
normalised variable, rewarded at every step) on a suite problem. Each held-out start (the design
``reset(seed=s)`` draws, for seeds disjoint from the training seeds) then gets

- the policy's refinement: K deterministic steps, K evaluations; its result is the design it
  ends on (the best design it visited is reported beside it);
- CMA-ES started at the start design (the plugin's mean at the centre of a box shifted onto the
  start: the search point z maps to ``clip(start + z, -1, 1)``, so z = 0 is the start; step size
  ``cmaes_sigma0``), one run per baseline seed;
- a local search: scipy's Powell method from the start design (bounds [-1, 1], on the penalised
  value), deterministic, so one run.

Every baseline runs at the largest budget (``budget_multiples`` × K) and is read at each smaller
one (anytime curves). Every method knows the start's evaluation for free (the policy observes its
peaks): it competes at every budget, and the budgets count the evaluations after it.

The order of designs, the median run, the break-even budget and the amortisation (training
evaluations / (break-even − K)) are those of :mod:`.amortized`. Runs are resumable the same way:
``out/runs.jsonl`` and ``out/policies/`` (:func:`policy_paths`), ``out`` by default the
git-ignored ``out/refinement``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mount_env._help import HelpFormatter

from ..problems import Problem
from ._policy_experiments import (
    Recorder,
    TrainedPolicy,
    _budgets,
    _is_int,
    _names,
    _num,
    _plot,
    _version,
    add_output_flags,
    add_training_flags,
    amortisation,
    amortisation_text,
    baseline_fields,
    baseline_tables,
    best_at_budgets,
    break_even,
    check_baseline_fields,
    check_output_fields,
    check_training_fields,
    checked_out,
    csv_names,
    evaluate_design,
    held_out_instances,
    locked_store,
    make_env,
    median_run,
    median_runs_by_budget,
    parse_ints,
    parse_mapping,
    policy_path,
    predict,
    predict_model,
    quantile,
    rank_key,
    run_fields,
    run_fields_of,
    run_missing,
    settings_from_flags,
    training_identity,
    training_time_text,
    untrained_models,
    value_cell,
    verify_main,
    write_results,
)
from ._policy_experiments import train_policies as shared_train_policies
from .jobs import feasible_trace, script_main
from .outputs import default_out
from .report import simple_markdown_table
from .store import RunStore

__all__ = [
    "RefinementSettings",
    "Start",
    "main",
    "parse_args",
    "rollout",
    "run",
    "run_local_search",
    "start_of",
]

ENV_ID = "mount_env/EngineMountRefine-v0"
TEST_SEED_BASE = 20_000_000
DEFAULT_TEST_SEEDS = tuple(TEST_SEED_BASE + i for i in range(20))
BASELINES = ("cmaes", "powell")
DETERMINISTIC = ("powell",)
"""Baselines without randomness: one run (seed 0) stands for all seeds."""


def _default_train_steps() -> dict[str, int]:
    return {"ppo": 800_000}


def _default_options() -> dict[str, dict[str, Any]]:
    return {"ppo": {}}


DEFAULT_OUT = default_out("refinement")
"""The default ``--out``, which git ignores; the committed results/refinement needs ``--update``."""


@dataclass(frozen=True)
class RefinementSettings:
    """Everything the refinement experiment depends on (validated; ValueError names the field).

    The defaults take about 12 minutes of one core (PPO 800 000 steps ≈ 0.76 ms each, 60 CMA-ES
    runs of 300 evaluations ≈ 0.6 s each, 20 Powell runs ≈ 2.3 s each), measured as process CPU
    time on small runs of each part.
    """

    problem: str = "i4-car"
    steps: int = 10
    """K: the policy's moves per episode, and the baselines' smallest budget."""
    max_step: float = 0.2
    """The largest move per normalised variable and step (the box is 2 wide)."""
    algorithms: tuple[str, ...] = ("ppo",)
    train_steps: Mapping[str, int] = field(default_factory=_default_train_steps)
    algorithm_options: Mapping[str, Mapping[str, Any]] = field(default_factory=_default_options)
    n_envs: int = 16
    train_seed: int = 0
    test_seeds: tuple[int, ...] = DEFAULT_TEST_SEEDS
    budget_multiples: tuple[int, ...] = (1, 2, 5, 10, 30)
    baselines: tuple[str, ...] = BASELINES
    baseline_seeds: tuple[int, ...] = (0, 1, 2)
    cmaes_sigma0: float = 0.1
    reward: str = "log"
    out: Path = DEFAULT_OUT
    progress: bool = True

    def __post_init__(self) -> None:
        from .. import problems as registry

        _names(self.problem, "problem", registry.names())
        if not _is_int(self.steps) or self.steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {self.steps!r}")
        ok = isinstance(self.max_step, int | float) and not isinstance(self.max_step, bool)
        if not ok or not (math.isfinite(self.max_step) and 0.0 < self.max_step <= 2.0):
            raise ValueError(f"max_step must be a number in (0, 2], got {self.max_step!r}")
        check_training_fields(self)
        multiples = _budgets(self.budget_multiples, "budget_multiples")
        object.__setattr__(self, "budget_multiples", multiples)
        check_baseline_fields(self, BASELINES)
        sigma = self.cmaes_sigma0
        ok = isinstance(sigma, int | float) and not isinstance(sigma, bool)
        if not ok or not (math.isfinite(sigma) and 0.0 < sigma <= 2.0):
            raise ValueError(f"cmaes_sigma0 must be a number in (0, 2], got {sigma!r}")
        check_output_fields(self)

    @property
    def budgets(self) -> tuple[int, ...]:
        """The baselines' budgets: K × each multiple (K, 2K, 5K, 10K, 30K by default)."""
        return tuple(self.steps * m for m in self.budget_multiples)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {"problem": self.problem, "max_steps": self.steps, "max_step": float(self.max_step)}

    @property
    def family(self) -> dict[str, Any]:
        """What decides the held-out starts (part of every stored run's key)."""
        return {"env_id": ENV_ID, "problem": self.problem}

    def baseline_options(self, optimizer: str) -> dict[str, Any]:
        if optimizer == "cmaes":
            return {"x0": "zero", "sigma0": float(self.cmaes_sigma0)}
        return {"method": "Powell", "xtol": 1e-4, "ftol": 1e-6}

    def seeds_of(self, optimizer: str) -> tuple[int, ...]:
        return (0,) if optimizer in DETERMINISTIC else self.baseline_seeds

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.family,
            "steps": self.steps,
            "max_step": float(self.max_step),
            **run_fields(self),
            "cmaes_sigma0": float(self.cmaes_sigma0),
            "reward": self.reward,
        }


# --- starts and rollouts ------------------------------------------------------------------------


@dataclass(frozen=True)
class Start:
    """One held-out start: its seed, the start entry (design and verdict) and the first
    observation."""

    seed: int
    entry: dict[str, Any]
    observation: np.ndarray


def _make_env(settings: RefinementSettings) -> Any:
    return make_env(ENV_ID, settings.env_kwargs)


def start_of(settings: RefinementSettings, seed: int, env: Any = None) -> Start:
    """The start design ``reset(seed=seed)`` of the Refine environment draws, and its verdict."""
    own = env is None
    env = _make_env(settings) if own else env
    try:
        obs, info = env.reset(seed=int(seed))
        problem = env.unwrapped.problem
        entry = evaluate_design(problem, np.asarray(info["design"], dtype=float))
        return Start(int(seed), entry, np.asarray(obs, dtype=np.float32).copy())
    finally:
        if own:
            env.close()


def rollout(
    settings: RefinementSettings, policy: TrainedPolicy | Any, seed: int, env: Any
) -> dict[str, Any]:
    """K deterministic steps of the policy (a :class:`TrainedPolicy` or an SB3 model) from the
    start of ``seed``: the final and the best visited design (start included), each re-evaluated
    on the problem."""
    problem = env.unwrapped.problem
    obs, info = env.reset(seed=int(seed))
    visited = [evaluate_design(problem, np.asarray(info["design"], dtype=float))]
    for _ in range(settings.steps):
        if isinstance(policy, TrainedPolicy):
            action = predict(policy, obs)
        else:
            action = predict_model(policy, obs)
        obs, _, _, _, info = env.step(action.astype(np.float32))
        visited.append(evaluate_design(problem, np.asarray(info["design"], dtype=float)))
    return {"final": visited[-1], "best_visited": min(visited, key=rank_key)}


# --- baselines ----------------------------------------------------------------------------------


class _Spent(Exception):
    """The local search's budget is spent."""


def run_local_search(
    problem: Problem, start: np.ndarray, budget: int, options: Mapping[str, Any]
) -> Recorder:
    """scipy's ``minimize`` (``options["method"]``, bounds [-1, 1]) on the penalised value from
    the normalised ``start``, stopped after ``budget`` evaluations; the start itself is free."""
    from scipy.optimize import minimize

    recorder = Recorder(problem)
    start = np.asarray(start, dtype=float)
    start_value = float(problem.evaluate(problem.space.to_physical(start[None, :])).penalized[0])

    def objective(x: np.ndarray) -> float:
        x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
        if np.array_equal(x, start):
            return start_value
        if recorder.count >= budget:
            raise _Spent
        out = recorder.evaluate_normalized(x[None, :])
        return float(getattr(out, "penalized", out)[0])

    opts = {k: v for k, v in options.items() if k != "method"}
    try:
        minimize(
            objective,
            start,
            method=options["method"],
            bounds=[(-1.0, 1.0)] * problem.dim,
            options={"maxfev": 10 * budget + 10, **opts},
        )
    except _Spent:
        pass
    return recorder


def run_baseline(
    settings: RefinementSettings, problem: Problem, start: Start, optimizer: str, seed: int
) -> dict[str, Any]:
    """One baseline run from the start at the largest budget, read at every budget."""
    import optimizers

    budget = settings.budgets[-1]
    options = settings.baseline_options(optimizer)
    x0 = np.clip(problem.space.to_normalized(np.asarray(start.entry["design"])[None, :])[0], -1, 1)
    began = time.perf_counter()
    if optimizer == "cmaes":
        recorder = Recorder(problem, offset=x0)
        optimizers.minimize("cmaes", recorder, problem.dim, budget, seed=seed, **options)
    else:
        recorder = run_local_search(problem, x0, budget, options)
    wall = time.perf_counter() - began
    points, values, penalized, feasible = recorder.arrays()
    return {
        "evaluations": int(values.size),
        "wall_time_s": float(wall),
        "at_budgets": best_at_budgets(
            problem, points, values, penalized, feasible, settings.budgets, prior=start.entry
        ),
        "trace": feasible_trace(values, feasible),
    }


def _fields(settings: RefinementSettings, start: Start, optimizer: str, seed: int) -> dict:
    options = settings.baseline_options(optimizer)
    return baseline_fields(settings, {"start_seed": start.seed}, optimizer, options, seed)


def run_baselines(
    settings: RefinementSettings, problem: Problem, starts: Sequence[Start], store: RunStore
) -> dict[str, dict[str, Any]]:
    """Every (start, baseline, seed) run, read from the store when finished."""
    done = store.load()
    todo = [
        (start, optimizer, seed)
        for start in starts
        for optimizer in settings.baselines
        for seed in settings.seeds_of(optimizer)
    ]
    return run_missing(
        settings,
        store,
        done,
        todo,
        lambda start, optimizer, seed: _fields(settings, start, optimizer, seed),
        lambda start, optimizer, seed: f"{optimizer} seed {seed} from start {start.seed}",
        lambda start, optimizer, seed: run_baseline(settings, problem, start, optimizer, seed),
    )


# --- the experiment -----------------------------------------------------------------------------


def _training_identity(settings: RefinementSettings, algorithm: str) -> dict[str, Any]:
    extra = {"steps": settings.steps, "max_step": float(settings.max_step)}
    return training_identity(settings, "refinement", algorithm, **extra)


def policy_paths(settings: Any) -> dict[str, Path]:
    """Where the policy is saved: named by its identity, so other settings use another file."""
    return {
        name: policy_path(settings, name, _training_identity(settings, name))
        for name in settings.algorithms
    }


def train_policies(settings: RefinementSettings) -> dict[str, TrainedPolicy]:
    return shared_train_policies(
        settings,
        ENV_ID,
        lambda algorithm: _training_identity(settings, algorithm),
        say_outcome=False,
    )


def _cell(entry: Mapping[str, Any], designs: list[dict[str, Any]], start: int) -> dict[str, Any]:
    designs.append(
        {
            "start_seed": start,
            "design": list(entry["design"]),
            "feasible": bool(entry["feasible"]),
            "value": float(entry["value"]),
            "penalized": float(entry["penalized"]),
        }
    )
    return {
        "feasible": bool(entry["feasible"]),
        "value": float(entry["value"]),
        "penalized": float(entry["penalized"]),
        "design_index": len(designs) - 1,
    }


def _stats(cells: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    penalized = [c["penalized"] for c in cells]
    median = median_run(cells)
    return {
        "median_penalized": quantile(penalized, 0.5),
        "q25_penalized": quantile(penalized, 0.25),
        "q75_penalized": quantile(penalized, 0.75),
        "feasible_share": float(np.mean([c["feasible"] for c in cells])),
        "median_run": dict(median),
    }


def analyse(
    settings: RefinementSettings,
    problem: Problem,
    starts: Sequence[Start],
    policies: Mapping[str, TrainedPolicy],
    records: Mapping[str, Mapping[str, Any]],
) -> dict[str, Any]:
    """The results (everything ``results.json`` holds)."""
    designs: list[dict[str, Any]] = []
    rows = []
    breakevens: dict[str, dict[str, list[float]]] = {
        a: {b: [] for b in settings.baselines} for a in policies
    }
    env = _make_env(settings)
    try:
        outcomes = {
            start.seed: {
                name: rollout(settings, p, start.seed, env) for name, p in policies.items()
            }
            for start in starts
        }
    finally:
        env.close()
    for start in starts:
        row: dict[str, Any] = {
            "start_seed": start.seed,
            "start": _cell(start.entry, designs, start.seed),
            "policies": {},
            "baselines": {},
            "break_even": {},
        }
        for name, outcome in outcomes[start.seed].items():
            row["policies"][name] = {
                "final": _cell(outcome["final"], designs, start.seed),
                "best_visited": _cell(outcome["best_visited"], designs, start.seed),
            }
        for optimizer in settings.baselines:
            runs = [
                records[_fields(settings, start, optimizer, seed)["key"]]
                for seed in settings.seeds_of(optimizer)
            ]
            cells = [
                {"budget": budget, "seed": seed, **_cell(median, designs, start.seed)}
                for budget, seed, median in median_runs_by_budget(runs, settings.budgets)
            ]
            row["baselines"][optimizer] = cells
            for name in policies:
                b = break_even(outcomes[start.seed][name]["final"], cells)
                row["break_even"].setdefault(name, {})[optimizer] = b
                breakevens[name][optimizer].append(math.inf if b is None else float(b))
        rows.append(row)
    curves = {}
    for optimizer in settings.baselines:
        curve: dict[str, list[Any]] = {
            "budget": list(settings.budgets),
            "median_penalized": [],
            "q25_penalized": [],
            "q75_penalized": [],
            "feasible_share": [],
        }
        for k in range(len(settings.budgets)):
            s = _stats([row["baselines"][optimizer][k] for row in rows])
            for key in ("median_penalized", "q25_penalized", "q75_penalized", "feasible_share"):
                curve[key].append(s[key])
        curves[optimizer] = curve
    summary: dict[str, Any] = {}
    largest = settings.budgets[-1]
    for name, policy in policies.items():
        final = _stats([row["policies"][name]["final"] for row in rows])
        entry: dict[str, Any] = {
            **final,
            "best_visited": _stats([row["policies"][name]["best_visited"] for row in rows]),
            "training_evaluations": policy.evaluations,
            "training_wall_time_s": policy.wall_time_s,
            "training_cpu_time_s": policy.cpu_time_s,
            "break_even": {},
        }
        for optimizer in settings.baselines:
            median_be = quantile(breakevens[name][optimizer], 0.5)
            entry["break_even"][optimizer] = {
                "median": median_be,
                "never_share": float(np.mean(np.isinf(breakevens[name][optimizer]))),
                "amortisation": amortisation(
                    policy.evaluations,
                    largest if math.isinf(median_be) else median_be,
                    settings.steps,
                ),
                "amortisation_is_upper_bound": math.isinf(median_be),
            }
        summary[name] = entry
    start_stats = _stats([row["start"] for row in rows])
    results = {
        "experiment": "refinement",
        "settings": settings.to_dict(),
        "mount_env": _version(),
        "problem": problem.name,
        "unit": problem.unit,
        "start": start_stats,
        "summary": summary,
        "curves": curves,
        "starts": rows,
        "designs": designs,
    }
    add_references(settings, problem, results, untrained_policies(settings))
    return results


REFERENCES = ("centre", "nominal design")
"""The one-evaluation designs every start is compared with: the box centre and the problem's
best-known design (which a refinement of any start is measured against)."""


def untrained_policies(settings: RefinementSettings) -> dict[str, Any]:
    """Every algorithm's SB3 model as training builds it, not trained
    (:func:`~._policy_experiments.untrained_model`)."""
    return untrained_models(settings, ENV_ID)


def add_references(
    settings: RefinementSettings,
    problem: Problem,
    results: dict[str, Any],
    untrained: Mapping[str, Any],
) -> None:
    """The baselines at the policy's budget, into ``results`` (its rows, designs and
    summaries): the centre and the nominal design (one evaluation each, the same for every
    start) and each untrained policy's episode from each start; which of them (the start
    included) is best, and whether each policy's final design beats it (median runs)."""
    designs = results["designs"]
    fixed = {
        "centre": evaluate_design(problem, problem.space.to_physical(np.zeros((1, problem.dim)))[0])
    }
    if problem.best_known is not None:
        fixed["nominal design"] = evaluate_design(problem, np.asarray(problem.best_known.design))
    env = _make_env(settings)
    try:
        for row in results["starts"]:
            seed = row["start_seed"]
            row["references"] = {n: _cell(e, designs, seed) for n, e in fixed.items()}
            row["untrained"] = {}
            for name, model in untrained.items():
                outcome = rollout(settings, model, seed, env)
                row["untrained"][name] = {
                    "final": _cell(outcome["final"], designs, seed),
                    "best_visited": _cell(outcome["best_visited"], designs, seed),
                }
    finally:
        env.close()
    rows = results["starts"]
    results["references"] = {n: _stats([r["references"][n] for r in rows]) for n in fixed}
    results["untrained"] = {
        name: {
            **_stats([r["untrained"][name]["final"] for r in rows]),
            "best_visited": _stats([r["untrained"][name]["best_visited"] for r in rows]),
        }
        for name in untrained
    }
    candidates = {"start": results["start"], **results["references"]}
    candidates.update({f"{n} untrained": s for n, s in results["untrained"].items()})
    best = min(candidates, key=lambda n: rank_key(candidates[n]["median_run"]))
    results["best_reference"] = best
    results["policies_beat_best_reference"] = {
        name: rank_key(s["median_run"]) < rank_key(candidates[best]["median_run"])
        for name, s in results["summary"].items()
    }


def _reference_lines(settings: RefinementSettings, results: Mapping[str, Any]) -> list[str]:
    """The table of the baselines at the policy's budget and the verdict line."""
    if "references" not in results:
        return []
    headers = ["baseline", "evaluations", "design (median)", "best visited (median)"]
    rows = [["start (free)", "0", _median_text(results["start"]), "—"]]
    rows += [[n, "1", _median_text(s), "—"] for n, s in results["references"].items()]
    rows += [
        [f"{n} untrained", str(settings.steps), _median_text(s), _median_text(s["best_visited"])]
        for n, s in results["untrained"].items()
    ]
    best = results["best_reference"]
    stats = {"start": results["start"], **results["references"]}
    stats.update({f"{n} untrained": s for n, s in results["untrained"].items()})
    verdicts = [
        f"{n} {'better' if beats else 'worse'} than it (final design "
        f"{_median_text(results['summary'][n])})"
        for n, beats in results["policies_beat_best_reference"].items()
    ]
    return [
        f"### Baselines at the policy's budget (at most K = {settings.steps} evaluations)",
        "",
        simple_markdown_table(headers, rows),
        f"Best of them: {best} ({_median_text(stats[best])}); " + ", ".join(verdicts) + ".",
        "",
    ]


def _median_text(stats: Mapping[str, Any]) -> str:
    run = stats["median_run"]
    head = f"{run['value']:.4g}" if run["feasible"] else f"× {run['penalized']:.4g}"
    return f"{head} [#{run['design_index']}] (feasible {100 * stats['feasible_share']:.0f} %)"


def write_report(
    settings: RefinementSettings,
    results: Mapping[str, Any],
    prov: tuple[Mapping[str, Any], str] | None = None,
) -> str:
    """``results.md``, ``results.json`` and ``value_vs_budget.png`` in ``settings.out``."""
    out = settings.out
    largest = settings.budgets[-1]
    unit = results["unit"]
    lines = [
        f"# Sequential refinement on {results['problem']}",
        "",
        f"- `{ENV_ID}` with K = {settings.steps} steps of at most {settings.max_step:g} per "
        f"normalised variable; {len(settings.test_seeds)} held-out starts (reset seeds "
        f"{settings.test_seeds[0]}…{settings.test_seeds[-1]}), disjoint from the training seeds "
        f"{settings.train_seed}…{settings.train_seed + settings.n_envs - 1}; "
        f"mount-env {_version()}",
        f"- baselines from the same start: CMA-ES (σ0 = {settings.cmaes_sigma0:g}, seeds "
        f"{list(settings.baseline_seeds)}) and Powell (scipy, deterministic), one run each at "
        f"{largest} evaluations read at {list(settings.budgets)} (anytime curves); the start's "
        "evaluation is free for every method",
        "- order of designs: feasible before infeasible, then by value; `× P`: infeasible with "
        f"penalised value P ({unit}); a median is the median run in that order",
        "- break-even: per start, the smallest budget at which the baseline's median run is at "
        "least as good as the policy's final design; amortisation = training evaluations / "
        f"(break-even − {settings.steps})",
        "",
        f"Start designs: median {_median_text(results['start'])}.",
        "",
        "## Policies",
        "",
    ]
    headers = ["policy", "final design (median)", "best visited (median)"]
    headers += [f"break-even vs {b} (never)" for b in settings.baselines]
    headers += [f"amortises after (vs {b})" for b in settings.baselines]
    headers += ["training evaluations", "training time"]
    rows = []
    for name, s in results["summary"].items():
        row = [name, _median_text(s), _median_text(s["best_visited"])]
        for b in settings.baselines:
            be = s["break_even"][b]
            text = f"> {largest}" if math.isinf(be["median"]) else f"{be['median']:g}"
            row.append(f"{text} ({100 * be['never_share']:.0f} %)")
        for b in settings.baselines:
            be = s["break_even"][b]
            upper = be["amortisation_is_upper_bound"]
            feasible = s["feasible_share"] == 1.0  # the final designs', which are compared
            row.append(
                amortisation_text(be["amortisation"], upper, "starts", all_feasible=feasible)
            )
        row += [str(s["training_evaluations"]), training_time_text(s)]
        rows.append(row)
    lines += [simple_markdown_table(headers, rows)]
    lines += _reference_lines(settings, results)
    lines += ["## Baselines (median over starts)", ""]
    headers = ["budget"] + [f"{b} median penalised [IQR] (feasible)" for b in results["curves"]]
    rows = []
    for k, budget in enumerate(settings.budgets):
        row = [str(budget)]
        for curve in results["curves"].values():
            row.append(
                f"{_num(curve['median_penalized'][k], 4)} [{_num(curve['q25_penalized'][k], 4)}, "
                f"{_num(curve['q75_penalized'][k], 4)}] ({100 * curve['feasible_share'][k]:.0f} %)"
            )
        rows.append(row)
    lines += [simple_markdown_table(headers, rows), "![value vs budget](value_vs_budget.png)", ""]
    lines += ["## Per start", "", "`[#i]` is `designs[i]` in `results.json`.", ""]
    names = list(results["summary"])
    headers = ["start seed", "start"] + [f"{n} final" for n in names]
    headers += [f"{n} best visited" for n in names]
    untrained = list(results.get("untrained", {}))
    headers += [f"{n} untrained final" for n in untrained]
    rows = []
    for row in results["starts"]:
        cells = [str(row["start_seed"]), value_cell(row["start"])]
        cells += [value_cell(row["policies"][n]["final"]) for n in names]
        cells += [value_cell(row["policies"][n]["best_visited"]) for n in names]
        cells += [value_cell(row["untrained"][n]["final"]) for n in untrained]
        rows.append(cells)
    lines.append(simple_markdown_table(headers, rows))
    lines += baseline_tables(settings, results["starts"], "start_seed", "start seed")
    text = "\n".join(lines)
    write_results(out, text, results, prov)
    lines_ = {f"{n} policy (final)": s["median_penalized"] for n, s in results["summary"].items()}
    lines_["start designs"] = results["start"]["median_penalized"]
    _plot(
        out / "value_vs_budget.png",
        results["curves"],
        lines_,
        key="penalized",
        ylabel=f"penalised value ({unit}), median over starts, IQR",
        title=f"refinement in K = {settings.steps} steps vs per-start optimisation",
    )
    return text


def run(settings: RefinementSettings) -> dict[str, Any]:
    """The whole experiment: train (or load) the policy, run (or read) the baselines, report."""
    from .. import problems as registry

    problem = registry.get(settings.problem)
    with locked_store(settings.out) as store:
        starts = held_out_instances(settings, ENV_ID, start_of)
        policies = train_policies(settings)
        records = run_baselines(settings, problem, starts, store)
        results = analyse(settings, problem, starts, policies, records)
        results["table"] = write_report(settings, results)
    return results


# --- command line -------------------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> RefinementSettings:
    """The settings of ``experiments/refinement.py`` (ValueError naming the flag)."""
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="experiments/refinement.py",
        description="Train PPO to refine a random start design in K steps and compare it with "
        "CMA-ES and Powell started from the same designs.",
    )
    default = RefinementSettings()
    parser.add_argument(
        "--problem",
        default=default.problem,
        help="the registered problem whose designs are refined (EngineMountRefine-v0 on it)",
    )
    parser.add_argument("--steps", type=int, default=default.steps, help="K, steps per episode")
    parser.add_argument(
        "--max-step",
        type=float,
        default=default.max_step,
        help="the largest move per normalised variable and step, in (0, 2]",
    )
    add_training_flags(parser, default, "ppo=800000")
    parser.add_argument(
        "--test-starts",
        type=int,
        default=len(default.test_seeds),
        help=f"held-out starts, reset seeds {TEST_SEED_BASE} + i",
    )
    parser.add_argument(
        "--budget-multiples",
        default=",".join(map(str, default.budget_multiples)),
        help="baseline budgets as multiples of K",
    )
    parser.add_argument(
        "--baselines",
        default=",".join(default.baselines),
        help=f"comma-separated optimisers started at each start design, of {', '.join(BASELINES)}",
    )
    parser.add_argument(
        "--baseline-seeds",
        type=int,
        default=len(default.baseline_seeds),
        help="seeds 0 … N-1 per baseline and start (Powell, deterministic, runs once)",
    )
    parser.add_argument(
        "--cmaes-sigma0",
        type=float,
        default=default.cmaes_sigma0,
        help="CMA-ES's initial step on the normalised box, in (0, 2]: a local search about the "
        "start design",
    )
    add_output_flags(parser, default)
    args = parser.parse_args(argv)
    if args.test_starts < 1:
        raise ValueError(f"--test-starts must be an integer >= 1, got {args.test_starts}")
    if args.baseline_seeds < 1:
        raise ValueError(f"--baseline-seeds must be an integer >= 1, got {args.baseline_seeds}")
    if args.train_seed < 0:
        raise ValueError(f"--train-seed must be an integer >= 0, got {args.train_seed}")
    flags = {
        "problem": "--problem",
        "steps": "--steps",
        "max_step": "--max-step",
        "algorithms": "--algorithms",
        "train_steps": "--train-steps",
        "n_envs": "--n-envs",
        "train_seed": "--train-seed",
        "test_seeds": "--test-starts (held-out seeds)",
        "budget_multiples": "--budget-multiples",
        "baselines": "--baselines",
        "baseline_seeds": "--baseline-seeds",
        "cmaes_sigma0": "--cmaes-sigma0",
        "reward": "--reward",
        "out": "--out",
    }
    return settings_from_flags(
        RefinementSettings,
        flags,
        problem=args.problem,
        steps=args.steps,
        max_step=args.max_step,
        algorithms=csv_names(args.algorithms),
        train_steps=parse_mapping(args.train_steps, "--train-steps"),
        n_envs=args.n_envs,
        train_seed=args.train_seed,
        test_seeds=tuple(TEST_SEED_BASE + i for i in range(args.test_starts)),
        budget_multiples=parse_ints(args.budget_multiples, "--budget-multiples"),
        baselines=csv_names(args.baselines),
        baseline_seeds=tuple(range(args.baseline_seeds)),
        cmaes_sigma0=args.cmaes_sigma0,
        reward=args.reward,
        out=checked_out(args, default),
        progress=not args.no_progress,
    )


POLICY_RTOL = 1e-4
"""A committed policy's rollout re-run here: the values of its final and best visited designs
within this relative tolerance of the stored ones. The network computes in float32, whose last
bits may differ between CPUs and torch builds, over K steps; 1e-4 of the value is far below the
gaps the tables report."""


def _settings_of(folder: Path, results: Mapping[str, Any]) -> RefinementSettings:
    """The settings of a committed ``results.json`` (what decides its starts and its policy)."""
    stored = results["settings"]
    steps = int(stored["steps"])
    return RefinementSettings(
        problem=stored["problem"],
        steps=steps,
        max_step=float(stored["max_step"]),
        budget_multiples=tuple(int(b) // steps for b in stored["budgets"]),
        cmaes_sigma0=float(stored["cmaes_sigma0"]),
        **run_fields_of(stored),
        out=folder,
        progress=False,
    )


RERENDERED = (
    "baselines at the policy's budget (centre, nominal design, untrained policy's episodes) added "
    "from results.json; no training, no baseline run, no other number changed"
)


def rerender(folder: Path, command: str | None = None) -> str:
    """Add the baselines at the policy's budget to a committed result made before they existed,
    from its ``results.json`` (the runs' store is not committed), and write its report again."""
    from .. import problems as registry
    from ._policy_experiments import rerender_inputs

    results, settings, prov = rerender_inputs(
        Path(folder),
        done_key="references",
        what="policy-budget baselines",
        script="refinement.py",
        command=command,
        settings_of=_settings_of,
        rerendered=RERENDERED,
    )
    problem = registry.get(settings.problem)
    add_references(settings, problem, results, untrained_policies(settings))
    return write_report(settings, results, prov)


def verify(folder: Path) -> tuple[bool, str]:
    """Re-evaluate a committed refinement result: no training, no baseline run.

    Every stored design on the problem (value within ``BEST_KNOWN_RTOL`` relative, feasibility
    equal), and each committed policy's rollout from each held-out start (final and best visited
    values within :data:`POLICY_RTOL` relative). (all agree, the report).
    """
    import json

    from .. import problems as registry
    from ._policy_experiments import _model_class, _quiet_torch, committed_policy
    from .verify import BEST_KNOWN_RTOL, Check, render

    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ValueError(f"--out {folder}: no results.json to verify")
    results = json.loads(path.read_text(encoding="utf-8"))
    stored = results["settings"]
    settings = _settings_of(Path(folder), results)
    problem = registry.get(settings.problem)
    checks: list[Check] = []
    worst, flipped = 0.0, 0
    for entry in results["designs"]:
        again = evaluate_design(problem, np.asarray(entry["design"], dtype=float))
        worst = max(worst, abs(again["value"] / entry["value"] - 1.0))
        flipped += again["feasible"] != entry["feasible"]
    n = len(results["designs"])
    checks.append(
        Check(
            settings.problem,
            f"{n} stored designs: values within {BEST_KNOWN_RTOL:g} relative, feasibility equal",
            f"{n} designs",
            f"worst relative difference {worst:.2g}, {flipped} feasibility changed",
            n > 0 and worst <= BEST_KNOWN_RTOL and flipped == 0,
        )
    )
    env = _make_env(settings)
    try:
        for algorithm in stored["algorithms"]:
            zip_path = committed_policy(Path(folder), algorithm)
            if not zip_path.is_file():
                checks.append(Check(algorithm, "committed policy", str(zip_path), "missing", False))
                continue
            with _quiet_torch():
                model = _model_class(algorithm).load(zip_path, device="cpu")
            policy = TrainedPolicy(algorithm, model, 0, 0.0, 0.0, True, zip_path)
            for row in results["starts"]:
                outcome = rollout(settings, policy, row["start_seed"], env)
                for which in ("final", "best_visited"):
                    cell, again = row["policies"][algorithm][which], outcome[which]
                    ok = math.isclose(again["value"], cell["value"], rel_tol=POLICY_RTOL) and (
                        again["feasible"] == cell["feasible"]
                    )
                    checks.append(
                        Check(
                            f"start {row['start_seed']}",
                            f"{algorithm} {which.replace('_', ' ')}: value within "
                            f"{POLICY_RTOL:g} relative",
                            f"{cell['value']!r}{'' if cell['feasible'] else ' (infeasible)'}",
                            f"{again['value']!r}{'' if again['feasible'] else ' (infeasible)'}",
                            ok,
                        )
                    )
        if any("untrained" in row for row in results["starts"]):
            for algorithm, model in untrained_policies(settings).items():
                for row in results["starts"]:
                    cell = row["untrained"].get(algorithm, {}).get("final")
                    if cell is None:
                        continue
                    again = rollout(settings, model, row["start_seed"], env)["final"]
                    ok = math.isclose(again["value"], cell["value"], rel_tol=POLICY_RTOL) and (
                        again["feasible"] == cell["feasible"]
                    )
                    checks.append(
                        Check(
                            f"start {row['start_seed']}",
                            f"{algorithm} untrained final: value within {POLICY_RTOL:g} relative",
                            f"{cell['value']!r}{'' if cell['feasible'] else ' (infeasible)'}",
                            f"{again['value']!r}{'' if again['feasible'] else ' (infeasible)'}",
                            ok,
                        )
                    )
    finally:
        env.close()
    text = render(
        checks,
        committed=Path(folder),
        rerun=None,
        preamble=[
            "No training and no baseline run: each stored design re-evaluated (values within "
            f"{BEST_KNOWN_RTOL:g} relative, feasibility equal), and each committed (and "
            f"untrained) policy's rollout re-run from each start (values within {POLICY_RTOL:g} "
            "relative)."
        ],
    )
    return all(c.ok for c in checks), text


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--verify" in args:
        return verify_main(args, RefinementSettings().out, verify)
    if "--rerender" in args:
        return verify_main(
            args, RefinementSettings().out, lambda f: (True, rerender(f) + "\n"), "--rerender"
        )
    return script_main(
        parse_args, run, lambda results: results["table"] + "\n", argv, "experiments/refinement.py"
    )
