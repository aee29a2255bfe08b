"""Amortised design across engines (issue 14): does one policy, trained once over a family of
engines, pay for its training against optimising every engine anew?

PPO and SAC train on ``EngineMountRandomized-v0`` over a family (a problem's engines with their
parameters drawn from :class:`AmortizedSettings.ranges`, or a family of problems). Each held-out
engine (drawn by ``reset(seed=s)`` for seeds disjoint from the training seeds) then gets

- the policy's *zero-shot* design: one deterministic prediction from the engine's observation,
  one evaluation;
- per-engine CMA-ES (pycma's augmented Lagrangian on the constraints) and random search, one run
  per baseline seed at the largest budget. The value at a smaller budget is that run's best so
  far there: anytime curves of one run per seed, not independent runs per budget.

Conventions (shared with :mod:`.refinement`):

- **Order of designs.** A feasible design beats an infeasible one; feasible designs compare by
  value, infeasible ones by penalised value. "Best so far" and "matches" use this order.
- **Median over seeds** is the *median run* in that order (the lower middle one for an even
  count), so that every reported value is the problem's value of a reported design.
- **Best known** per engine: the best feasible value any method found on it (policies and
  the one-evaluation baselines included).
- **One-evaluation baselines** (:data:`ONE_EVALUATION`, the policies' budget): the box centre,
  the nominal best-known design applied unchanged, random search's first evaluation and the
  untrained policy. A policy's claim is stated against the best of them; the nominal design's
  median gap is the *fixed-design gap*, the room there is for amortisation.
- Gap = value / best known − 1; an infeasible design has no gap (∞ in the medians).
- **Break-even** per engine: the smallest budget at which the median CMA-ES run is at least as
  good as the policy's design; the report gives the median over engines ("> B" for never).
- **Amortisation**: training evaluations / (break-even − evaluations the policy spends per
  engine): the number of engines after which training plus the policy's own evaluations cost
  less than CMA-ES's break-even budget on each.

Everything is resumable: baseline runs are appended to ``out/runs.jsonl`` through a
:class:`~.store.RunStore` (a rerun skips the finished ones) and a trained policy is kept in
``out/policies/<algorithm>-<steps>steps-seed<seed>-<digest>.zip`` with the JSON of what it was
trained on (:func:`policy_paths`; a rerun with the same settings loads it instead of training
again, and other settings never overwrite it). ``out`` defaults to the git-ignored
``out/amortized``; the command line refuses a folder of committed results without ``--update``.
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

from ..envs import EngineRanges
from ..problems import Problem
from ._policy_experiments import (
    ALGORITHM_DEFAULTS,
    Recorder,
    TrainedPolicy,
    _budgets,
    _names,
    _num,
    _plot,
    _progress,
    _version,
    add_output_flags,
    add_training_flags,
    amortisation,
    amortisation_text,
    baseline_fields,
    baseline_record_key,
    baseline_tables,
    best_at_budgets,
    break_even,
    check_baseline_fields,
    check_baseline_record,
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
    train_or_load,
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
    "ALGORITHM_DEFAULTS",
    "FAMILY_RANGES",
    "AmortizedSettings",
    "HeldOut",
    "TrainedPolicy",
    "baseline_record_key",
    "best_at_budgets",
    "check_baseline_record",
    "held_out",
    "held_out_problem",
    "main",
    "median_run",
    "parse_args",
    "rank_key",
    "run",
    "train_or_load",
]

ENV_ID = "mount_env/EngineMountRandomized-v0"

FAMILY_RANGES = EngineRanges(
    speed=(1.0, 1.0),
    rotating_mass=(0.9, 1.1),
    reciprocating_mass=(0.7, 1.3),
    gas_pressure=(0.7, 1.3),
    mount_stiffness=(1.0, 1.0),
    mount_damping=(0.7, 1.4),
)
"""The default family: factors of the car problem's engines. Speed is fixed (×1) because the car
problems' five scenarios already span idle to high speed; rotating mass ±10 % (manufacturing
spread), reciprocating mass and gas pressure ±30 % (piston variants, load), damping 0.7–1.4
(compound and temperature). The mount stiffness factor is fixed because the car design spaces
carry the local stiffness as design variables, which replace the engine's."""

TEST_SEED_BASE = 10_000_000
DEFAULT_TEST_SEEDS = tuple(TEST_SEED_BASE + i for i in range(20))
DEFAULT_BUDGETS = (1, 10, 30, 100, 300, 1000, 3000)
ALGORITHMS = ("ppo", "sac")
BASELINES = ("cmaes", "random")


BASELINE_OPTIONS: dict[str, dict[str, Any]] = {"cmaes": {}, "random": {}}
"""The baselines' options: the registered plugins' defaults (CMA-ES: sigma0 0.3, a uniform random
start, IPOP restarts; random search: uniform points)."""


# --- settings -----------------------------------------------------------------------------------


def _default_train_steps() -> dict[str, int]:
    return {"ppo": 200_000, "sac": 50_000}


def _default_options() -> dict[str, dict[str, Any]]:
    return {name: {} for name in ALGORITHM_DEFAULTS}


DEFAULT_OUT = default_out("amortized")
"""The default ``--out``, which git ignores. The committed ``results/amortized*`` are family
studies of :mod:`.rl_baselines` (five seeds, strong references, the physics baseline) since
issue 21; this one-seed study with its anytime curves is a quick tool beside them."""


@dataclass(frozen=True)
class AmortizedSettings:
    """Everything the amortised-design experiment depends on (validated; ValueError names the
    field).

    ``problems``: one registered problem (its engines are randomised), several (a family; the
    observation then carries the member's one-hot, see ``EngineMountRandomized-v0``) or the name
    of a family of ``FAMILIES`` (e.g. ``("cars",)``: the inline four, the inline three and the V6).

    The defaults take about 18 minutes of one core (PPO 200 000 steps ≈ 1.7 ms each, SAC 50 000
    ≈ 6 ms each, 60 CMA-ES runs of 3000 evaluations ≈ 7 s each, 60 random-search runs ≈ 0.7 s),
    measured as process CPU time on small runs of each part.
    """

    problems: tuple[str, ...] = ("i4-car",)
    ranges: EngineRanges = FAMILY_RANGES
    algorithms: tuple[str, ...] = ALGORITHMS
    train_steps: Mapping[str, int] = field(default_factory=_default_train_steps)
    algorithm_options: Mapping[str, Mapping[str, Any]] = field(default_factory=_default_options)
    n_envs: int = 16
    train_seed: int = 0
    test_seeds: tuple[int, ...] = DEFAULT_TEST_SEEDS
    budgets: tuple[int, ...] = DEFAULT_BUDGETS
    baselines: tuple[str, ...] = BASELINES
    baseline_seeds: tuple[int, ...] = (0, 1, 2)
    reward: str = "log"
    out: Path = DEFAULT_OUT
    progress: bool = True

    def __post_init__(self) -> None:
        from .. import problems as registry
        from ..envs.engine_mount_randomized import FAMILIES

        known = registry.names()
        members = (self.problems,) if isinstance(self.problems, str) else tuple(self.problems)
        if len(members) == 1 and members[0] in FAMILIES:
            members = tuple(FAMILIES[members[0]])
        object.__setattr__(self, "problems", _names(members, "problems", known))
        if not isinstance(self.ranges, EngineRanges):
            raise ValueError(f"ranges must be an EngineRanges, got {self.ranges!r}")
        check_training_fields(self)
        object.__setattr__(self, "budgets", _budgets(self.budgets, "budgets"))
        check_baseline_fields(self, BASELINES)
        check_output_fields(self)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """The environment's arguments: ``problem=`` for one problem, ``problems=`` for several."""
        if len(self.problems) == 1:
            return {"problem": self.problems[0], "ranges": self.ranges}
        return {"problems": list(self.problems), "ranges": self.ranges}

    @property
    def family(self) -> dict[str, Any]:
        """What decides the held-out engines (part of every stored run's key)."""
        ranges = {name: list(getattr(self.ranges, name)) for name in EngineRanges.names()}
        return {"env_id": ENV_ID, "problems": list(self.problems), "ranges": ranges}

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.family,
            **run_fields(self),
            "reward": self.reward,
        }


# --- held-out engines ---------------------------------------------------------------------------


@dataclass(frozen=True)
class HeldOut:
    """One held-out engine: its problem, the observation the policy sees and the action map."""

    seed: int
    problem: Problem
    observation: np.ndarray
    member_index: int
    layout: Any
    """The family's action layout (``env.unwrapped.layout``), or None for one problem."""

    def design_of(self, action: np.ndarray) -> np.ndarray:
        """The physical design a policy's action (the family layout) means on this engine, as the
        environment maps it: clipped to [-1, 1], the member's entries, the member's space."""
        normalized = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if self.layout is not None:
            normalized = np.asarray(self.layout.member_part(normalized, self.member_index))
        return self.problem.space.to_physical(normalized[None, :])[0]


def _make_env(settings: AmortizedSettings) -> Any:
    return make_env(ENV_ID, settings.env_kwargs)


def held_out(settings: AmortizedSettings, seed: int, env: Any = None) -> HeldOut:
    """The engine(s) ``reset(seed=seed)`` of the randomized environment draws, as a
    :class:`HeldOut` whose problem is the drawn member with those scenarios."""
    import dataclasses

    own = env is None
    env = _make_env(settings) if own else env
    try:
        obs, _ = env.reset(seed=int(seed))
        inner = env.unwrapped
        member = inner.problem
        family = len(getattr(inner, "problems", (member,))) > 1
        fixed_speed = settings.ranges.speed == (1.0, 1.0)
        problem = dataclasses.replace(
            member,
            name=f"{member.name}@{int(seed)}",
            scenarios=tuple(inner.scenarios),
            best_known=None,
            scenario_labels=member.scenario_labels if fixed_speed else None,
            description=f"{member.name} with the engine factors drawn by reset(seed={seed})",
        )
        return HeldOut(
            seed=int(seed),
            problem=problem,
            observation=np.asarray(obs, dtype=np.float32).copy(),
            member_index=int(getattr(inner, "problem_index", 0)),
            layout=inner.layout if family else None,
        )
    finally:
        if own:
            env.close()


def held_out_problem(settings: AmortizedSettings, seed: int) -> Problem:
    """The engine(s) a ``reset(seed=seed)`` of ``EngineMountRandomized-v0`` (with the settings'
    family) draws, as a Problem named like ``i4-car@10000003`` without a best known: the base
    problem with those scenarios, so that the environment's reward for a design is
    −``evaluate(design).penalized``."""
    return held_out(settings, seed).problem


def run_baseline(
    problem: Problem,
    optimizer: str,
    seed: int,
    budget: int,
    budgets: Sequence[int],
    options: Mapping[str, Any],
) -> dict[str, Any]:
    """One baseline run of a registered optimiser (its defaults updated by ``options``) at
    ``budget`` evaluations; the best design at each of ``budgets`` and the feasible trace."""
    import optimizers

    recorder = Recorder(problem)
    start = time.perf_counter()
    optimizers.minimize(optimizer, recorder, problem.dim, budget, seed=seed, **dict(options))
    wall = time.perf_counter() - start
    points, values, penalized, feasible = recorder.arrays()
    return {
        "evaluations": int(values.size),
        "wall_time_s": float(wall),
        "at_budgets": best_at_budgets(problem, points, values, penalized, feasible, budgets),
        "trace": feasible_trace(values, feasible),
    }


# --- the experiment -----------------------------------------------------------------------------


def _training_identity(settings: AmortizedSettings, algorithm: str) -> dict[str, Any]:
    return training_identity(settings, "amortized", algorithm)


def policy_paths(settings: Any) -> dict[str, Path]:
    """Where each policy is saved: named by its identity, so other settings use other files."""
    return {
        name: policy_path(settings, name, _training_identity(settings, name))
        for name in settings.algorithms
    }


def train_policies(settings: AmortizedSettings) -> dict[str, TrainedPolicy]:
    """Every algorithm's policy on the family, trained or loaded (see :func:`train_or_load`)."""
    return shared_train_policies(
        settings,
        ENV_ID,
        lambda algorithm: _training_identity(settings, algorithm),
        say_outcome=True,
    )


def _baseline_fields(
    settings: AmortizedSettings, engine: HeldOut, optimizer: str, seed: int
) -> dict[str, Any]:
    instance = {"engine_seed": engine.seed, "problem": engine.problem.name}
    return baseline_fields(settings, instance, optimizer, BASELINE_OPTIONS[optimizer], seed)


def run_baselines(
    settings: AmortizedSettings, engines: Sequence[HeldOut], store: RunStore
) -> dict[str, dict[str, Any]]:
    """Every (engine, baseline, seed) run, from the store when finished, else run and appended."""
    done = store.load()
    if store.rejected:
        _progress(settings, f"{store.path.name}: set aside {len(store.rejected)} bad line(s)")
    todo = [
        (engine, optimizer, seed)
        for engine in engines
        for optimizer in settings.baselines
        for seed in settings.baseline_seeds
    ]

    def run_one(engine: HeldOut, optimizer: str, seed: int) -> dict[str, Any]:
        return run_baseline(
            engine.problem,
            optimizer,
            seed,
            settings.budgets[-1],
            settings.budgets,
            BASELINE_OPTIONS[optimizer],
        )

    return run_missing(
        settings,
        store,
        done,
        todo,
        lambda engine, optimizer, seed: _baseline_fields(settings, engine, optimizer, seed),
        lambda engine, optimizer, seed: f"{optimizer} seed {seed} on {engine.problem.name}",
        run_one,
    )


class _Designs:
    """The results' design list: every reported value points at one entry."""

    def __init__(self) -> None:
        self.items: list[dict[str, Any]] = []

    def add(self, instance: Mapping[str, Any], entry: Mapping[str, Any]) -> int:
        self.items.append(
            {
                **instance,
                "design": [float(v) for v in entry["design"]],
                "feasible": bool(entry["feasible"]),
                "value": float(entry["value"]),
                "penalized": float(entry["penalized"]),
            }
        )
        return len(self.items) - 1


def _cell(entry: Mapping[str, Any], best: float | None, index: int) -> dict[str, Any]:
    """A reported value: the entry's verdict, its gap to ``best`` (feasible only), its penalised
    value over ``best`` (the plotted ratio: value / best on a feasible design, more on an
    infeasible one) and its design's index."""
    feasible = bool(entry["feasible"])
    gap = ratio = None
    if best is not None:
        ratio = float(entry["penalized"]) / best
        if feasible:
            gap = float(entry["value"]) / best - 1.0
    return {
        "feasible": feasible,
        "value": float(entry["value"]),
        "penalized": float(entry["penalized"]),
        "gap": gap,
        "ratio": ratio,
        "design_index": index,
    }


def _gap_or_inf(cell: Mapping[str, Any], key: str = "gap") -> float:
    return math.inf if cell[key] is None else float(cell[key])


def _quartiles(values: Sequence[float], name: str) -> dict[str, float]:
    quantiles = (("median", 0.5), ("q25", 0.25), ("q75", 0.75))
    return {f"{q}_{name}": quantile(values, p) for q, p in quantiles}


def _spread(engines: Sequence[HeldOut], best: Mapping[int, dict[str, Any]], cmaes_final) -> dict:
    """How far the per-engine best designs move, and what one engine's best costs on another.

    Per member problem: the RMS distance (normalised units) between the best designs of two
    engines against that between the final CMA-ES designs of two seeds on one engine (the noise
    floor), and the *cross gap*: engine i's best design evaluated on engine j (i ≠ j).
    """
    out: dict[str, Any] = {}
    groups: dict[str, list[HeldOut]] = {}
    for engine in engines:
        groups.setdefault(engine.problem.name.split("@")[0], []).append(engine)
    for member, group in groups.items():
        with_best = [e for e in group if best[e.seed]["design"] is not None]
        if len(with_best) < 2:
            out[member] = {"engines": len(with_best)}
            continue
        space = with_best[0].problem.space
        designs = np.array([best[e.seed]["design"] for e in with_best])
        normalized = space.to_normalized(designs)
        diffs = normalized[:, None, :] - normalized[None, :, :]
        rms = np.sqrt((diffs**2).mean(axis=-1))
        iu = np.triu_indices(len(with_best), 1)
        seed_rms = []
        for e in with_best:
            finals = [np.asarray(d) for d in cmaes_final.get(e.seed, [])]
            for a in range(len(finals)):
                for b in range(a + 1, len(finals)):
                    za, zb = space.to_normalized(np.array([finals[a], finals[b]]))
                    seed_rms.append(float(np.sqrt(((za - zb) ** 2).mean())))
        cross, infeasible = [], 0
        for j, target in enumerate(with_best):
            ev = target.problem.evaluate(designs)
            b = best[target.seed]["value"]
            for i in range(len(with_best)):
                if i == j:
                    continue
                if ev.feasible[i]:
                    cross.append(float(ev.value[i]) / b - 1.0)
                else:
                    cross.append(math.inf)
                    infeasible += 1
        out[member] = {
            "engines": len(with_best),
            "median_rms_between_engines": float(np.median(rms[iu])),
            "median_rms_between_cmaes_seeds": float(np.median(seed_rms)) if seed_rms else None,
            "cross_gap_median": quantile(cross, 0.5),
            "cross_gap_q75": quantile(cross, 0.75),
            "cross_infeasible_share": infeasible / len(cross),
        }
    return out


ONE_EVALUATION = ("centre", "nominal design", "random @1")
"""The baselines that spend the policies' budget, one evaluation per engine (with each
algorithm's untrained policy after them): the box centre (action 0), the base problem's
best-known design applied unchanged (for a family, each member's own), and the median random
search run's first evaluation."""


def nominal_design(problem_name: str) -> np.ndarray | None:
    """The registered problem's best-known physical design (``i4-car@10000003`` → i4-car's):
    the one fixed design a policy must beat to have learnt anything engine-specific."""
    from .. import problems as registry

    known = registry.get(problem_name.split("@")[0]).best_known
    return None if known is None else np.asarray(known.design, dtype=float)


def untrained_policies(settings: AmortizedSettings) -> dict[str, Any]:
    """Every algorithm's SB3 model as training builds it (same vector environment, seed and
    options), not trained (:func:`~._policy_experiments.untrained_model`)."""
    return untrained_models(settings, ENV_ID)


def one_evaluation_entries(engine: HeldOut, untrained: Mapping[str, Any]) -> dict[str, Any]:
    """The centre's, the nominal design's and each untrained policy's design on ``engine``, each
    evaluated once (random @1 comes from the stored random-search runs)."""
    problem = engine.problem
    centre = problem.space.to_physical(np.zeros((1, problem.dim)))[0]
    out = {"centre": evaluate_design(problem, centre)}
    nominal = nominal_design(problem.name)
    if nominal is not None:
        out["nominal design"] = evaluate_design(problem, nominal)
    for name, model in untrained.items():
        action = predict_model(model, engine.observation)
        out[f"{name} untrained"] = evaluate_design(problem, engine.design_of(action))
    return out


def _random_at_one(row: Mapping[str, Any]) -> dict[str, Any] | None:
    """The median random-search run's cell at budget 1, if the row has one."""
    for cell in row["baselines"].get("random", []):
        if cell["budget"] == 1:
            return dict(cell)
    return None


def _rescore(cell: Mapping[str, Any], best: float | None) -> dict[str, Any]:
    """``cell`` with its gap and ratio against ``best`` (its other keys kept)."""
    return {**cell, **_cell(cell, best, int(cell["design_index"]))}


def _row_cells(row: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    cells = list(row["policies"].values()) + list(row.get("one_evaluation", {}).values())
    return cells + [c for cs in row["baselines"].values() for c in cs]


def _best_known(
    row: dict[str, Any], designs: Sequence[Mapping[str, Any]], searched: Mapping[str, Any] | None
) -> dict[str, Any]:
    """Set the row's best known, the best feasible value of its cells and of ``searched`` (the
    best entry of every baseline run, not only the median ones), and every cell's gap and ratio
    against it; return that value and its design (for :func:`_spread`)."""
    found = [
        {"value": c["value"], "design": designs[c["design_index"]]["design"]}
        for c in _row_cells(row)
        if c["feasible"]
    ]
    found += [] if searched is None else [searched]
    best = min(found, key=lambda e: e["value"]) if found else {"value": None, "design": None}
    value = None if best["value"] is None else float(best["value"])
    row["best_known"] = value
    row["policies"] = {n: _rescore(c, value) for n, c in row["policies"].items()}
    row["one_evaluation"] = {n: _rescore(c, value) for n, c in row["one_evaluation"].items()}
    row["baselines"] = {o: [_rescore(c, value) for c in cs] for o, cs in row["baselines"].items()}
    return {"value": value, "design": best["design"]}


def _add_one_evaluation(
    row: dict[str, Any],
    engine: HeldOut,
    untrained: Mapping[str, Any],
    designs: _Designs,
) -> None:
    """The row's one-evaluation baselines (cells without gaps yet: :func:`_best_known`)."""
    instance = {"engine_seed": engine.seed, "problem": engine.problem.name}
    entries = one_evaluation_entries(engine, untrained)
    cells = {n: _cell(e, None, designs.add(instance, e)) for n, e in entries.items()}
    random_one = _random_at_one(row)
    if random_one is not None:
        cells["random @1"] = random_one
    order = [*ONE_EVALUATION, *(f"{n} untrained" for n in untrained)]
    row["one_evaluation"] = {n: cells[n] for n in order if n in cells}


def _gap_summary(cells: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    return {
        **_quartiles([_gap_or_inf(c) for c in cells], "gap"),
        **_quartiles([_gap_or_inf(c, "ratio") for c in cells], "ratio"),
        "feasible_share": float(np.mean([c["feasible"] for c in cells])),
    }


def _better(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Summary ``a`` better than ``b``: a lower median gap (∞ if infeasible), then ratio."""
    return (a["median_gap"], a["median_ratio"]) < (b["median_gap"], b["median_ratio"])


def _summarise(
    settings: AmortizedSettings,
    per_engine: Sequence[Mapping[str, Any]],
    training: Mapping[str, Mapping[str, Any]],
) -> dict[str, Any]:
    """Curves, policy summaries and one-evaluation summaries from the rows' cells; ``training``:
    each policy's training_evaluations, training_wall_time_s and training_cpu_time_s."""
    curves: dict[str, dict[str, list[Any]]] = {}
    for optimizer in settings.baselines:
        curve: dict[str, list[Any]] = {
            "budget": list(settings.budgets),
            **{f"{q}_{n}": [] for n in ("gap", "ratio") for q in ("median", "q25", "q75")},
            "feasible_share": [],
        }
        for k in range(len(settings.budgets)):
            cells = [row["baselines"][optimizer][k] for row in per_engine]
            for key, value in _gap_summary(cells).items():
                curve[key].append(value)
        curves[optimizer] = curve
    summary: dict[str, Any] = {}
    for name, trained in training.items():
        entry: dict[str, Any] = {
            **_gap_summary([row["policies"][name] for row in per_engine]),
            "training_evaluations": int(trained["training_evaluations"]),
            "training_wall_time_s": float(trained["training_wall_time_s"]),
            "training_cpu_time_s": float(trained["training_cpu_time_s"]),
        }
        if "cmaes" in settings.baselines:
            breakevens = [
                math.inf if row["break_even"][name] is None else float(row["break_even"][name])
                for row in per_engine
            ]
            median_be = quantile(breakevens, 0.5)
            entry["break_even_median"] = median_be
            entry["break_even_never_share"] = float(np.mean(np.isinf(breakevens)))
            largest = settings.budgets[-1]
            # never within the largest budget: training pays off after fewer engines than this
            entry["amortisation"] = amortisation(
                entry["training_evaluations"], largest if math.isinf(median_be) else median_be, 1
            )
            entry["amortisation_is_upper_bound"] = math.isinf(median_be)
        summary[name] = entry
    one = {
        name: _gap_summary([row["one_evaluation"][name] for row in per_engine])
        for name in per_engine[0]["one_evaluation"]
        if all(name in row["one_evaluation"] for row in per_engine)
    }
    best_one = None
    for name, entry in one.items():
        if best_one is None or _better(entry, one[best_one]):
            best_one = name
    return {
        "summary": summary,
        "curves": curves,
        "one_evaluation": one,
        "fixed_design_gap": one.get("nominal design", {}).get("median_gap"),
        "nominal_is_best_known": sum(
            row["one_evaluation"].get("nominal design", {}).get("gap") == 0.0 for row in per_engine
        ),
        "best_one_evaluation": best_one,
        "policies_beat_best_one_evaluation": {
            name: None if best_one is None else _better(entry, one[best_one])
            for name, entry in summary.items()
        },
    }


def analyse(
    settings: AmortizedSettings,
    engines: Sequence[HeldOut],
    policies: Mapping[str, TrainedPolicy],
    records: Mapping[str, Mapping[str, Any]],
    untrained: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The results (everything ``results.json`` holds) from the policies and the stored runs;
    ``untrained``: the untrained models (:func:`untrained_policies` when None)."""
    untrained = untrained_policies(settings) if untrained is None else untrained
    designs = _Designs()
    per_engine = []
    cmaes_final: dict[int, list[list[float]]] = {}
    best_of: dict[int, dict[str, Any]] = {}
    for engine in engines:
        instance = {"engine_seed": engine.seed, "problem": engine.problem.name}
        zero_shot = {
            name: evaluate_design(engine.problem, engine.design_of(predict(p, engine.observation)))
            for name, p in policies.items()
        }
        runs = {
            optimizer: [
                records[_baseline_fields(settings, engine, optimizer, seed)["key"]]
                for seed in settings.baseline_seeds
            ]
            for optimizer in settings.baselines
        }
        if "cmaes" in runs:
            cmaes_final[engine.seed] = [
                r["at_budgets"][-1]["design"]
                for r in runs["cmaes"]
                if r["at_budgets"][-1]["feasible"]
            ]
        row: dict[str, Any] = {**instance, "best_known": None, "policies": {}, "baselines": {}}
        for name, entry in zero_shot.items():
            row["policies"][name] = _cell(entry, None, designs.add(instance, entry))
        for optimizer, rs in runs.items():
            cells = []
            for budget, seed, median in median_runs_by_budget(rs, settings.budgets):
                cell = _cell(median, None, designs.add(instance, median))
                cells.append({"budget": budget, "seed": seed, **cell})
            row["baselines"][optimizer] = cells
        searched = [a for rs in runs.values() for r in rs for a in r["at_budgets"] if a["feasible"]]
        _add_one_evaluation(row, engine, untrained, designs)
        _best_known(row, designs.items, min(searched, key=rank_key) if searched else None)
        # the spread is of what the searches found (the nominal design is one for all engines)
        found = searched + [e for e in zero_shot.values() if e["feasible"]]
        best_found = min(found, key=rank_key) if found else None
        best_of[engine.seed] = {
            "value": None if best_found is None else float(best_found["value"]),
            "design": None if best_found is None else best_found["design"],
        }
        if "cmaes" in runs:
            by_budget = [
                {
                    "budget": c["budget"],
                    "feasible": c["feasible"],
                    "value": c["value"],
                    "penalized": c["penalized"],
                }
                for c in row["baselines"]["cmaes"]
            ]
            row["break_even"] = {name: break_even(e, by_budget) for name, e in zero_shot.items()}
        per_engine.append(row)
    training = {
        name: {
            "training_evaluations": p.evaluations,
            "training_wall_time_s": p.wall_time_s,
            "training_cpu_time_s": p.cpu_time_s,
        }
        for name, p in policies.items()
    }
    parts = _summarise(settings, per_engine, training)
    return {
        "experiment": "amortized",
        "settings": settings.to_dict(),
        "mount_env": _version(),
        "summary": parts.pop("summary"),
        "curves": parts.pop("curves"),
        "spread": _spread(engines, best_of, cmaes_final),
        "engines": per_engine,
        "designs": designs.items,
        **parts,
    }


# --- report -------------------------------------------------------------------------------------


def _pct(x: float | None) -> str:
    if x is None:
        return "infeasible"
    if math.isinf(x):
        return "∞"
    return f"{100 * x:.1f} %"


def _budget_text(b: float, largest: int) -> str:
    return f"> {largest}" if math.isinf(b) else f"{b:g}"


def write_report(
    settings: AmortizedSettings,
    results: Mapping[str, Any],
    prov: tuple[Mapping[str, Any], str] | None = None,
) -> str:
    """``results.md``, ``results.json`` and ``value_vs_budget.png`` in ``settings.out``."""
    out = settings.out
    largest = settings.budgets[-1]
    lines = [
        "# Amortised design across engines",
        "",
        f"- family: {', '.join(settings.problems)} on `{ENV_ID}`, factors "
        + ", ".join(
            f"{n} {lo:g}–{hi:g}"
            for n, (lo, hi) in ((n, getattr(settings.ranges, n)) for n in EngineRanges.names())
        ),
        f"- {len(settings.test_seeds)} held-out engines (reset seeds {settings.test_seeds[0]}…"
        f"{settings.test_seeds[-1]}), disjoint from the training seeds {settings.train_seed}…"
        f"{settings.train_seed + settings.n_envs - 1}; mount-env {_version()}",
        f"- baselines {', '.join(settings.baselines)}: one run per seed "
        f"{list(settings.baseline_seeds)} at {largest} evaluations; the value at a smaller budget "
        "is that run's best so far (anytime curves); the cell is the median run",
        "- order of designs: feasible before infeasible, then by value (infeasible: by penalised "
        "value, shown as `× P`); best known per engine = the best feasible value any method found "
        "on it (the one-evaluation baselines included); gap = value / best known − 1 (∞ if "
        "infeasible); ratio = penalised value / best known (= 1 + gap when feasible; the plot's "
        "axis)",
        "- break-even: per engine, the smallest budget at which the median CMA-ES run is at least "
        "as good as the policy's design; amortisation = training evaluations / (break-even − 1), "
        "the engines after which the policy's training has paid off",
        "- one-evaluation baselines (the policies' budget): the box centre (action 0), the nominal "
        "design (the base problem's best-known design, unchanged on every engine), the median "
        "random-search run's first evaluation, and each policy untrained (built as its training "
        "builds it, same seed); the fixed-design gap is the nominal design's median gap",
        "",
        "## Policies",
        "",
    ]
    headers = [
        "policy",
        "median gap [IQR]",
        "median ratio",
        "feasible",
        "break-even (median)",
        "never matched",
        "amortises after",
        "training evaluations",
        "training time",
    ]
    rows = []
    for name, s in results["summary"].items():
        be = s.get("break_even_median")
        amort = s.get("amortisation")
        amort_text = (
            "—"
            if amort is None
            else amortisation_text(
                amort,
                s["amortisation_is_upper_bound"],
                "engines",
                all_feasible=s["feasible_share"] == 1.0,
            )
        )
        rows.append(
            [
                name,
                f"{_pct(s['median_gap'])} [{_pct(s['q25_gap'])}, {_pct(s['q75_gap'])}]",
                _num(s["median_ratio"], 4),
                f"{100 * s['feasible_share']:.0f} %",
                "—" if be is None else _budget_text(be, largest),
                "—" if be is None else f"{100 * s['break_even_never_share']:.0f} %",
                amort_text,
                str(s["training_evaluations"]),
                training_time_text(s),
            ]
        )
    lines += [simple_markdown_table(headers, rows)]
    lines += one_evaluation_lines(results)
    lines += ["## Baselines (median over engines)", ""]
    headers = ["budget"] + [f"{o} median gap [IQR] (feasible); ratio" for o in results["curves"]]
    rows = []
    for k, budget in enumerate(settings.budgets):
        row = [str(budget)]
        for curve in results["curves"].values():
            row.append(
                f"{_pct(curve['median_gap'][k])} [{_pct(curve['q25_gap'][k])}, "
                f"{_pct(curve['q75_gap'][k])}] ({100 * curve['feasible_share'][k]:.0f} %); "
                f"{_num(curve['median_ratio'][k], 4)}"
            )
        rows.append(row)
    lines += [simple_markdown_table(headers, rows), "![value vs budget](value_vs_budget.png)", ""]
    lines += [
        "## Does the optimum move with the engine?",
        "",
        "Of the best design the searches (policies, CMA-ES and random-search runs) found per "
        "engine; the one-evaluation baselines are left out (the nominal design is one design for "
        "every engine).",
        "",
    ]
    for member, s in results["spread"].items():
        if "median_rms_between_engines" not in s:
            lines.append(f"- {member}: fewer than two engines with a feasible design")
            continue
        lines.append(
            f"- {member} ({s['engines']} engines): RMS distance between two engines' best designs "
            f"(normalised units) median {s['median_rms_between_engines']:.3f}, between two CMA-ES "
            f"seeds on one engine {_num(s['median_rms_between_cmaes_seeds'])}; one engine's best "
            f"design on another engine: median gap {_pct(s['cross_gap_median'])} "
            f"(75th percentile {_pct(s['cross_gap_q75'])}), infeasible "
            f"{100 * s['cross_infeasible_share']:.0f} %"
        )
    lines += [
        "",
        "## Per engine",
        "",
        "Values in the problem's unit; `[#i]` is the index of the design in "
        "`results.json` (`designs[i]`); `× P`: infeasible, penalised value P.",
        "",
    ]
    headers = ["engine seed", "problem", "best known"] + [
        f"{n} zero-shot" for n in policies_of(results)
    ]
    headers += [f"{n} break-even" for n in policies_of(results) if "cmaes" in settings.baselines]
    rows = []
    for row in results["engines"]:
        cells = [str(row["engine_seed"]), row["problem"], _num(row["best_known"], 5)]
        cells += [value_cell(row["policies"][n]) for n in policies_of(results)]
        if "cmaes" in settings.baselines:
            cells += [
                _budget_text(math.inf if b is None else b, largest)
                for b in row["break_even"].values()
            ]
        rows.append(cells)
    lines += [simple_markdown_table(headers, rows)]
    if results.get("one_evaluation"):
        names = list(results["one_evaluation"])
        table = [
            [str(row["engine_seed"])] + [value_cell(row["one_evaluation"][n]) for n in names]
            for row in results["engines"]
        ]
        lines += [
            "### One-evaluation baselines",
            "",
            simple_markdown_table(["engine seed", *names], table),
        ]
    lines += baseline_tables(settings, results["engines"], "engine_seed", "engine seed")
    text = "\n".join(lines)
    write_results(out, text, results, prov)
    _plot(
        out / "value_vs_budget.png",
        results["curves"],
        {f"{n} policy (zero-shot)": s["median_ratio"] for n, s in results["summary"].items()},
        key="ratio",
        ylabel="penalised value / best known (median over engines, IQR)",
        title="zero-shot policies vs per-engine optimisation",
    )
    return text


def one_evaluation_lines(results: Mapping[str, Any]) -> list[str]:
    """The one-evaluation baselines' table (the policies' budget) and the verdict line."""
    one = results.get("one_evaluation")
    if not one:
        return []
    headers = ["baseline (one evaluation per engine)", "median gap [IQR]", "median ratio"]
    headers.append("feasible")
    rows = [
        [
            name,
            f"{_pct(s['median_gap'])} [{_pct(s['q25_gap'])}, {_pct(s['q75_gap'])}]",
            _num(s["median_ratio"], 4),
            f"{100 * s['feasible_share']:.0f} %",
        ]
        for name, s in one.items()
    ]
    lines = ["### One-evaluation baselines", "", simple_markdown_table(headers, rows)]
    best = results["best_one_evaluation"]
    verdicts = [
        f"{name} {'better' if beats else 'worse'} than it (median gap "
        f"{_pct(results['summary'][name]['median_gap'])})"
        for name, beats in results["policies_beat_best_one_evaluation"].items()
    ]
    lines.append(
        f"Best one-evaluation baseline: {best} (median gap {_pct(one[best]['median_gap'])}, "
        f"ratio {_num(one[best]['median_ratio'], 4)}); " + ", ".join(verdicts) + "."
    )
    if results.get("fixed_design_gap") is not None:
        lines.append(
            f"Fixed-design gap (the nominal design's median gap, the room amortisation has): "
            f"{_pct(results['fixed_design_gap'])}; it is the best known on "
            f"{results['nominal_is_best_known']} of {len(results['engines'])} engines (no "
            "search here beat it there)."
        )
    return [*lines, ""]


def policies_of(results: Mapping[str, Any]) -> list[str]:
    return list(results["summary"])


def run(settings: AmortizedSettings) -> dict[str, Any]:
    """The whole experiment: train (or load) the policies, run (or read) the baselines, report."""
    with locked_store(settings.out) as store:
        engines = held_out_instances(settings, ENV_ID, held_out)
        policies = train_policies(settings)
        records = run_baselines(settings, engines, store)
        results = analyse(settings, engines, policies, records)
        results["table"] = write_report(settings, results)
    return results


# --- command line -------------------------------------------------------------------------------


AMORTIZED_FLAGS = {
    "problems": "--problems",
    "algorithms": "--algorithms",
    "train_steps": "--train-steps",
    "n_envs": "--n-envs",
    "train_seed": "--train-seed",
    "test_seeds": "--test-engines (held-out seeds)",
    "budgets": "--budgets",
    "baselines": "--baselines",
    "baseline_seeds": "--baseline-seeds",
    "reward": "--reward",
    "out": "--out",
}
"""The flag of each settings field, for error messages."""


def _nonneg(flag: str, value: int) -> int:
    if value < 0:
        raise ValueError(f"{flag} must be an integer >= 0, got {value}")
    return value


def parse_args(argv: list[str] | None = None) -> AmortizedSettings:
    """The settings of ``experiments/amortized.py`` (ValueError naming the flag)."""
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="experiments/amortized.py",
        description="Train PPO/SAC over a family of engines and compare their zero-shot designs "
        "with per-engine CMA-ES and random search on held-out engines.",
    )
    default = AmortizedSettings()
    parser.add_argument(
        "--problems",
        default=",".join(default.problems),
        help="one problem (its engines vary) or a comma-separated family",
    )
    add_training_flags(parser, default, "ppo=200000,sac=50000")
    parser.add_argument(
        "--test-engines",
        type=int,
        default=len(default.test_seeds),
        help=f"held-out engines, reset seeds {TEST_SEED_BASE} + i",
    )
    parser.add_argument(
        "--budgets",
        default=",".join(map(str, default.budgets)),
        help="comma-separated per-engine evaluation budgets at which the baselines are read",
    )
    parser.add_argument(
        "--baselines",
        default=",".join(default.baselines),
        help=f"comma-separated per-engine optimisers, of {', '.join(BASELINES)}",
    )
    parser.add_argument(
        "--baseline-seeds",
        type=int,
        default=len(default.baseline_seeds),
        help="seeds 0 … N-1 per baseline and engine",
    )
    add_output_flags(parser, default)
    args = parser.parse_args(argv)
    steps = parse_mapping(args.train_steps, "--train-steps")
    if args.test_engines < 1:
        raise ValueError(f"--test-engines must be an integer >= 1, got {args.test_engines}")
    if args.baseline_seeds < 1:
        raise ValueError(f"--baseline-seeds must be an integer >= 1, got {args.baseline_seeds}")
    return settings_from_flags(
        AmortizedSettings,
        AMORTIZED_FLAGS,
        problems=csv_names(args.problems),
        algorithms=csv_names(args.algorithms),
        train_steps=steps,
        n_envs=args.n_envs,
        train_seed=_nonneg("--train-seed", args.train_seed),
        test_seeds=tuple(TEST_SEED_BASE + i for i in range(args.test_engines)),
        budgets=parse_ints(args.budgets, "--budgets"),
        baselines=csv_names(args.baselines),
        baseline_seeds=tuple(range(args.baseline_seeds)),
        reward=args.reward,
        out=checked_out(args, default),
        progress=not args.no_progress,
    )


POLICY_RTOL = 1e-4
"""A committed policy's design re-predicted here: its value within this relative tolerance of the
stored one. The network computes in float32, whose last bits may differ between CPUs and torch
builds; 1e-4 of the value is far below the gaps the tables report (percent and more)."""


def _settings_of(folder: Path, results: Mapping[str, Any]) -> AmortizedSettings:
    """The settings that decide the held-out engines of a committed ``results.json``."""
    if "splits" in results:  # a family study of rl_baselines.py (results/amortized* since 21)
        raise ValueError(
            f"{folder}/results.json is a family study of experiments/rl_baselines.py, not a "
            f"result of amortized.py; check it with python experiments/rl_baselines.py --verify "
            f"--out {folder}"
        )
    stored = results["settings"]
    ranges = EngineRanges(**{name: tuple(v) for name, v in stored["ranges"].items()})
    return AmortizedSettings(
        problems=tuple(stored["problems"]),
        ranges=ranges,
        budgets=tuple(stored["budgets"]),
        **run_fields_of(stored),
        out=folder,
        progress=False,
    )


RERENDERED = (
    "one-evaluation baselines (centre, nominal design, random @1 from the stored cells, untrained "
    "policies) added and every gap recomputed against the new best known, from results.json and "
    "the committed policies; no training, no baseline run"
)


def rerender(folder: Path, command: str | None = None) -> str:
    """Add the one-evaluation baselines to a committed result made before they existed, from its
    ``results.json`` (no training, no baseline run: the runs' stores are not committed), and
    write its report again; the report's text."""
    from ._policy_experiments import rerender_inputs

    results, settings, prov = rerender_inputs(
        Path(folder),
        done_key="one_evaluation",
        what="one-evaluation baselines",
        script="amortized.py",
        command=command,
        settings_of=_settings_of,
        rerendered=RERENDERED,
    )
    env = _make_env(settings)
    try:
        engines = {seed: held_out(settings, seed, env) for seed in settings.test_seeds}
    finally:
        env.close()
    untrained = untrained_policies(settings)
    designs = _Designs()
    designs.items = results["designs"]
    for row in results["engines"]:
        engine = engines[row["engine_seed"]]
        old = row["best_known"]
        searched = None
        if old is not None:
            same = [
                d["design"]
                for d in designs.items
                if d["engine_seed"] == engine.seed and d["feasible"] and d["value"] == old
            ]
            searched = {"value": old, "design": same[0] if same else None}
        _add_one_evaluation(row, engine, untrained, designs)
        _best_known(row, designs.items, searched)
    training = {
        name: {
            k: s[k] for k in ("training_evaluations", "training_wall_time_s", "training_cpu_time_s")
        }
        for name, s in results["summary"].items()
    }
    parts = _summarise(settings, results["engines"], training)
    results.update(parts)  # the spread is of the searches' designs: unchanged
    return write_report(settings, results, prov)


def verify(folder: Path) -> tuple[bool, str]:
    """Re-evaluate a committed amortised result: no training, no baseline run.

    Every stored design on its held-out engine (value within ``BEST_KNOWN_RTOL`` relative,
    feasibility equal), and each committed policy's design re-predicted on each held-out engine
    (value within :data:`POLICY_RTOL` relative of the stored one). (all agree, the report).
    """
    import json

    from ._policy_experiments import _model_class, _quiet_torch, committed_policy
    from .verify import BEST_KNOWN_RTOL, Check, render

    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ValueError(f"--out {folder}: no results.json to verify")
    results = json.loads(path.read_text(encoding="utf-8"))
    settings = _settings_of(Path(folder), results)
    env = _make_env(settings)
    try:
        engines = {seed: held_out(settings, seed, env) for seed in settings.test_seeds}
    finally:
        env.close()
    designs = results["designs"]
    checks: list[Check] = []
    for seed, engine in engines.items():
        mine = [d for d in designs if d["engine_seed"] == seed]
        worst, flipped = 0.0, 0
        for entry in mine:
            again = evaluate_design(engine.problem, np.asarray(entry["design"], dtype=float))
            worst = max(worst, abs(again["value"] / entry["value"] - 1.0))
            flipped += again["feasible"] != entry["feasible"]
        checks.append(
            Check(
                engine.problem.name,
                f"{len(mine)} stored designs: values within {BEST_KNOWN_RTOL:g} relative, "
                "feasibility equal",
                f"{len(mine)} designs",
                f"worst relative difference {worst:.2g}, {flipped} feasibility changed",
                bool(mine) and worst <= BEST_KNOWN_RTOL and flipped == 0,
            )
        )
    for algorithm in settings.algorithms:
        zip_path = committed_policy(Path(folder), algorithm)
        if not zip_path.is_file():
            checks.append(Check(algorithm, "committed policy", str(zip_path), "missing", False))
            continue
        with _quiet_torch():
            model = _model_class(algorithm).load(zip_path, device="cpu")
        for row in results["engines"]:
            cell = row["policies"][algorithm]
            engine = engines[row["engine_seed"]]
            with _quiet_torch():
                action, _ = model.predict(engine.observation, deterministic=True)
            again = evaluate_design(engine.problem, engine.design_of(np.asarray(action)))
            ok = math.isclose(again["value"], cell["value"], rel_tol=POLICY_RTOL) and (
                again["feasible"] == cell["feasible"]
            )
            checks.append(
                Check(
                    engine.problem.name,
                    f"{algorithm} policy's design: value within {POLICY_RTOL:g} relative",
                    f"{cell['value']!r}{'' if cell['feasible'] else ' (infeasible)'}",
                    f"{again['value']!r}{'' if again['feasible'] else ' (infeasible)'}",
                    ok,
                )
            )
    if any("one_evaluation" in row for row in results["engines"]):
        untrained = untrained_policies(settings)
        for row in results["engines"]:
            engine = engines[row["engine_seed"]]
            for algorithm, model in untrained.items():
                cell = row["one_evaluation"].get(f"{algorithm} untrained")
                if cell is None:
                    continue
                action = predict_model(model, engine.observation)
                again = evaluate_design(engine.problem, engine.design_of(action))
                ok = math.isclose(again["value"], cell["value"], rel_tol=POLICY_RTOL) and (
                    again["feasible"] == cell["feasible"]
                )
                checks.append(
                    Check(
                        engine.problem.name,
                        f"{algorithm} untrained (built as training builds it): value within "
                        f"{POLICY_RTOL:g} relative",
                        f"{cell['value']!r}{'' if cell['feasible'] else ' (infeasible)'}",
                        f"{again['value']!r}{'' if again['feasible'] else ' (infeasible)'}",
                        ok,
                    )
                )
    text = render(
        checks,
        committed=Path(folder),
        rerun=None,
        preamble=[
            "No training and no baseline run: each stored design re-evaluated on its held-out "
            f"engine (values within {BEST_KNOWN_RTOL:g} relative, feasibility equal), and each "
            f"committed and untrained policy's design re-predicted (value within {POLICY_RTOL:g} "
            "relative)."
        ],
    )
    return all(c.ok for c in checks), text


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--verify" in args:
        return verify_main(args, AmortizedSettings().out, verify)
    if "--rerender" in args:
        return verify_main(
            args, AmortizedSettings().out, lambda f: (True, rerender(f) + "\n"), "--rerender"
        )
    return script_main(
        parse_args, run, lambda results: results["table"] + "\n", argv, "experiments/amortized.py"
    )
