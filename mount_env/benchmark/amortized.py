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
- **Best known** per engine: the best feasible value any method found on it (policies
  included). Gap = value / best known − 1; an infeasible design has no gap (∞ in the medians).
- **Break-even** per engine: the smallest budget at which the median CMA-ES run is at least as
  good as the policy's design; the report gives the median over engines ("> B" for never).
- **Amortisation**: training evaluations / (break-even − evaluations the policy spends per
  engine): the number of engines after which training plus the policy's own evaluations cost
  less than CMA-ES's break-even budget on each.

Everything is resumable: baseline runs are appended to ``out/runs.jsonl`` through a
:class:`~.store.RunStore` (a rerun skips the finished ones) and a trained policy is kept in
``out/policies/<algorithm>.zip`` with the JSON of what it was trained on (a rerun with the same
settings loads it instead of training again).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..envs import EngineRanges
from ..problems import Problem
from .jobs import feasible_trace
from .report import _figure, _save, simple_markdown_table
from .store import RunStore, StoreError, atomic_output, atomic_write_text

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
SETTINGS_VERSION = 1
"""Bumped whenever a change alters what a stored run or a saved policy means."""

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
REWARDS = ("log", "raw")
"""``log``: the policy is trained on −log(penalized) (a monotone transform, the same optimum per
engine, but gradients not dominated by the huge penalties of random designs); ``raw``:
−penalized."""

ALGORITHM_DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {
        "learning_rate": 3e-4,
        "n_steps": 64,
        "batch_size": 256,
        "n_epochs": 10,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "ent_coef": 0.0,
        "clip_range": 0.2,
        "net_arch": (64, 64),
    },
    "sac": {
        "learning_rate": 3e-4,
        "batch_size": 256,
        "learning_starts": 1000,
        "train_freq": 1,
        "gradient_steps": -1,
        "gamma": 0.99,
        "tau": 0.005,
        "net_arch": (64, 64),
    },
}
"""SB3 hyperparameters per algorithm (``n_steps`` per sub-environment; SAC's ``gradient_steps=-1``
is one gradient step per environment step; its replay buffer holds all training steps)."""

BASELINE_OPTIONS: dict[str, dict[str, Any]] = {"cmaes": {}, "random": {}}
"""The baselines' options: the registered plugins' defaults (CMA-ES: sigma0 0.3, a uniform random
start, IPOP restarts; random search: uniform points)."""


# --- small checks --------------------------------------------------------------------------------


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _int_tuple(value: Any, name: str, *, low: int, unique: bool = True) -> tuple[int, ...]:
    """A non-empty tuple of integers >= low (distinct when ``unique``), or a ValueError."""
    if isinstance(value, str) or not isinstance(value, Iterable):
        raise ValueError(f"{name} must be a sequence of integers >= {low}, got {value!r}")
    items = tuple(value)
    if not items:
        raise ValueError(f"{name} must not be empty")
    for item in items:
        if not _is_int(item) or item < low:
            raise ValueError(f"{name} must hold integers >= {low}, got {item!r} in {items!r}")
    items = tuple(int(i) for i in items)
    if unique and len(set(items)) != len(items):
        raise ValueError(f"{name} must not repeat a value, got {items!r}")
    return items


def _names(value: Any, name: str, allowed: Sequence[str]) -> tuple[str, ...]:
    items = (value,) if isinstance(value, str) else tuple(value)
    if not items:
        raise ValueError(f"{name} must name at least one of {', '.join(allowed)}")
    for item in items:
        if item not in allowed:
            raise ValueError(f"{name}: unknown {item!r}; allowed: {', '.join(allowed)}")
    if len(set(items)) != len(items):
        raise ValueError(f"{name} must not repeat a name, got {items!r}")
    return items


def _budgets(value: Any, name: str) -> tuple[int, ...]:
    budgets = _int_tuple(value, name, low=1)
    if list(budgets) != sorted(budgets):
        raise ValueError(f"{name} must be increasing, got {budgets!r}")
    return budgets


def _check_options(algorithm: str, options: Any, name: str) -> dict[str, Any]:
    """The algorithm's resolved hyperparameters: defaults updated by ``options``."""
    if not isinstance(options, Mapping):
        raise ValueError(f"{name}[{algorithm!r}] must be a mapping of options, got {options!r}")
    allowed = ALGORITHM_DEFAULTS[algorithm]
    for key in options:
        if key not in allowed:
            raise ValueError(
                f"{name}[{algorithm!r}]: unknown option {key!r}; allowed: {', '.join(allowed)}"
            )
    resolved = {**allowed, **options}
    resolved["net_arch"] = tuple(int(n) for n in resolved["net_arch"])
    return resolved


def check_seed_disjointness(
    test_seeds: Sequence[int], train_seed: int, n_envs: int, name: str = "test_seeds"
) -> None:
    """Refuse held-out seeds that a training sub-environment is seeded with.

    The SB3 vector environment seeds sub-environment i with ``train_seed + i`` (i < n_envs) and
    every later episode continues that generator, so a held-out engine drawn with one of those
    seeds would be the first engine some sub-environment trained on.
    """
    training = range(train_seed, train_seed + n_envs)
    shared = sorted(s for s in test_seeds if s in training)
    if shared:
        raise ValueError(
            f"{name} {shared[:5]} overlap the training seeds {train_seed}…"
            f"{train_seed + n_envs - 1} (train_seed + sub-environment index); held-out seeds "
            "must be disjoint from them"
        )


# --- settings -----------------------------------------------------------------------------------


def _default_train_steps() -> dict[str, int]:
    return {"ppo": 200_000, "sac": 50_000}


def _default_options() -> dict[str, dict[str, Any]]:
    return {name: {} for name in ALGORITHM_DEFAULTS}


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
    out: Path = Path("results/amortized")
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
        object.__setattr__(self, "algorithms", _names(self.algorithms, "algorithms", ALGORITHMS))
        steps = dict(self.train_steps) if isinstance(self.train_steps, Mapping) else None
        if steps is None:
            raise ValueError(f"train_steps must map algorithm to steps, got {self.train_steps!r}")
        for name in self.algorithms:
            if name not in steps or not _is_int(steps[name]) or steps[name] < 1:
                raise ValueError(
                    f"train_steps[{name!r}] must be an integer >= 1, got {steps.get(name)!r}"
                )
        object.__setattr__(self, "train_steps", {k: int(steps[k]) for k in self.algorithms})
        options = self.algorithm_options
        if not isinstance(options, Mapping):
            raise ValueError(f"algorithm_options must be a mapping, got {options!r}")
        for key in options:
            if key not in ALGORITHM_DEFAULTS:
                raise ValueError(
                    f"algorithm_options: unknown algorithm {key!r}; allowed: "
                    f"{', '.join(ALGORITHM_DEFAULTS)}"
                )
        resolved = {
            name: _check_options(name, options.get(name, {}), "algorithm_options")
            for name in self.algorithms
        }
        object.__setattr__(self, "algorithm_options", resolved)
        if not _is_int(self.n_envs) or self.n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {self.n_envs!r}")
        if not _is_int(self.train_seed) or self.train_seed < 0:
            raise ValueError(f"train_seed must be an integer >= 0, got {self.train_seed!r}")
        object.__setattr__(self, "test_seeds", _int_tuple(self.test_seeds, "test_seeds", low=0))
        check_seed_disjointness(self.test_seeds, int(self.train_seed), int(self.n_envs))
        object.__setattr__(self, "budgets", _budgets(self.budgets, "budgets"))
        object.__setattr__(self, "baselines", _names(self.baselines, "baselines", BASELINES))
        object.__setattr__(
            self, "baseline_seeds", _int_tuple(self.baseline_seeds, "baseline_seeds", low=0)
        )
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {self.reward!r}")
        if not str(self.out).strip():
            raise ValueError("out must not be empty; give an output folder")
        object.__setattr__(self, "out", Path(self.out))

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
            "algorithms": list(self.algorithms),
            "train_steps": dict(self.train_steps),
            "algorithm_options": _jsonable(self.algorithm_options),
            "n_envs": self.n_envs,
            "train_seed": self.train_seed,
            "test_seeds": list(self.test_seeds),
            "budgets": list(self.budgets),
            "baselines": list(self.baselines),
            "baseline_seeds": list(self.baseline_seeds),
            "reward": self.reward,
        }


def _jsonable(value: Any) -> Any:
    from optimizers.base import to_jsonable

    return json.loads(json.dumps(to_jsonable(value), allow_nan=False))


def _hash(identity: Mapping[str, Any]) -> str:
    text = json.dumps(_jsonable(identity), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _version() -> str:
    import mount_env

    return mount_env.__version__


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
    import gymnasium as gym

    import mount_env  # noqa: F401  (registers the environments)

    return gym.make(ENV_ID, **settings.env_kwargs)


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


# --- the order of designs and the anytime values -------------------------------------------------


def rank_key(entry: Mapping[str, Any]) -> tuple[int, float]:
    """The order of designs: feasible first (by value), then infeasible (by penalised value)."""
    if entry["feasible"]:
        return (0, float(entry["value"]))
    return (1, float(entry["penalized"]))


def median_run(entries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
    """The median entry in :func:`rank_key` order (the lower middle one for an even count)."""
    if not entries:
        raise ValueError("median_run needs at least one entry")
    ordered = sorted(entries, key=rank_key)
    return ordered[(len(ordered) - 1) // 2]


def quantile(values: Sequence[float], q: float) -> float:
    """The linear-interpolation quantile, with ∞ allowed (∞ wherever a neighbour is ∞)."""
    x = np.sort(np.asarray(values, dtype=float))
    if x.size == 0:
        return math.nan
    pos = q * (x.size - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    if lo == hi or x[lo] == x[hi]:
        return float(x[lo])
    if not math.isfinite(x[hi]):
        return math.inf
    return float(x[lo] + (x[hi] - x[lo]) * (pos - lo))


class Recorder:
    """A baseline's objective on normalised points: evaluates ``clip(Z + offset)`` on the problem
    and keeps every evaluation (the runner only passes the rows its budget allows).

    ``offset`` starts a search on the box [-1, 1] at a given normalised design (the refinement
    experiment's CMA-ES starts at the centre ``Z = 0``).
    """

    def __init__(self, problem: Problem, offset: np.ndarray | None = None) -> None:
        self.problem = problem
        self.offset = None if offset is None else np.asarray(offset, dtype=float)
        self.points: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.penalized: list[np.ndarray] = []
        self.feasible: list[np.ndarray] = []

    def normalized(self, Z: np.ndarray) -> np.ndarray:
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        return np.clip(Z if self.offset is None else Z + self.offset, -1.0, 1.0)

    def evaluate_normalized(self, X: np.ndarray) -> Any:
        """Evaluate normalised designs (n, d), record them, return what the runner expects."""
        ev = self.problem.evaluate(self.problem.space.to_physical(X))
        self.points.append(X.copy())
        self.values.append(ev.value.copy())
        self.penalized.append(ev.penalized.copy())
        self.feasible.append(ev.feasible.copy())
        if not self.problem.constraints:
            return ev.value
        from optimizers import ConstrainedValues

        return ConstrainedValues(ev.value, ev.constraints, ev.penalized)

    def __call__(self, Z: np.ndarray) -> Any:
        return self.evaluate_normalized(self.normalized(Z))

    @property
    def count(self) -> int:
        return int(sum(len(v) for v in self.values))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        d = self.problem.dim
        if not self.values:
            return np.empty((0, d)), np.empty(0), np.empty(0), np.empty(0, dtype=bool)
        return (
            np.concatenate(self.points),
            np.concatenate(self.values),
            np.concatenate(self.penalized),
            np.concatenate(self.feasible),
        )


def best_at_budgets(
    problem: Problem,
    points: np.ndarray,
    values: np.ndarray,
    penalized: np.ndarray,
    feasible: np.ndarray,
    budgets: Sequence[int],
    prior: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """The best design (in :func:`rank_key` order) among the first b evaluations, for each b.

    ``points`` are the normalised designs evaluated in order; ``prior`` an entry known before the
    run for free (the start design of a refinement), which competes at every budget. Each entry:
    budget, ``evaluation`` (1-based; 0 for the prior), feasible, value, penalized and the physical
    design.
    """
    out = []
    for budget in budgets:
        n = min(int(budget), len(values))
        best: dict[str, Any] | None = None
        if n:
            ok = feasible[:n]
            if ok.any():
                i = int(np.argmin(np.where(ok, values[:n], np.inf)))
            else:
                i = int(np.argmin(penalized[:n]))
            best = {
                "evaluation": i + 1,
                "feasible": bool(feasible[i]),
                "value": float(values[i]),
                "penalized": float(penalized[i]),
                "design": problem.space.to_physical(points[i][None, :])[0].tolist(),
            }
        if prior is not None and (best is None or rank_key(prior) < rank_key(best)):
            best = {
                "evaluation": 0,
                "feasible": bool(prior["feasible"]),
                "value": float(prior["value"]),
                "penalized": float(prior["penalized"]),
                "design": [float(v) for v in prior["design"]],
            }
        if best is None:
            raise ValueError(f"no evaluation within budget {budget} and no prior")
        out.append({"budget": int(budget), **best})
    return out


def evaluate_design(problem: Problem, design: np.ndarray) -> dict[str, Any]:
    """A design's verdict as a report entry: feasible, value, penalized and the design."""
    ev = problem.evaluate(np.asarray(design, dtype=float)[None, :])
    return {
        "feasible": bool(ev.feasible[0]),
        "value": float(ev.value[0]),
        "penalized": float(ev.penalized[0]),
        "design": np.asarray(design, dtype=float).tolist(),
    }


# --- the run store ------------------------------------------------------------------------------

RECORD_IDENTITY = ("version", "family", "instance", "optimizer", "options", "seed", "budgets")
"""What a stored run's key hashes: everything that decides its result."""


def baseline_record_key(fields: Mapping[str, Any]) -> str:
    """The store key of a baseline run (a hash of :data:`RECORD_IDENTITY`)."""
    return _hash({name: fields[name] for name in RECORD_IDENTITY})


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def check_baseline_record(record: Mapping[str, Any]) -> None:
    """The schema of a stored baseline run (ValueError with the reason), for :class:`RunStore`."""
    for name in (*RECORD_IDENTITY, "at_budgets", "evaluations", "wall_time_s", "trace"):
        if name not in record:
            raise ValueError(f"record has no {name!r}")
    if record["key"] != baseline_record_key(record):
        raise ValueError(f"'key' {record['key']!r} is not the hash of the record's identity")
    budgets = record["budgets"]
    entries = record["at_budgets"]
    if not isinstance(entries, list) or [e.get("budget") for e in entries] != list(budgets):
        raise ValueError("'at_budgets' must hold one entry per budget, in order")
    for entry in entries:
        if not isinstance(entry.get("feasible"), bool):
            raise ValueError("an 'at_budgets' entry has no boolean 'feasible'")
        if not (_finite(entry.get("value")) and _finite(entry.get("penalized"))):
            raise ValueError("an 'at_budgets' entry has a missing or non-finite value")
        design = entry.get("design")
        if not isinstance(design, list) or not design or not all(_finite(v) for v in design):
            raise ValueError("an 'at_budgets' entry has no finite design")
    if not _is_int(record["evaluations"]) or record["evaluations"] < 1:
        raise ValueError(f"'evaluations' must be a positive integer, got {record['evaluations']!r}")


def open_store(out: Path, name: str = "runs.jsonl") -> RunStore:
    """The experiment's run store (not yet locked)."""
    if out.exists() and not out.is_dir():
        raise StoreError(f"out {out}: is a file, not a folder")
    return RunStore(out / name, validate=check_baseline_record)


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


# --- policies -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainedPolicy:
    """A trained (or loaded) SB3 model and what its training cost."""

    algorithm: str
    model: Any
    evaluations: int
    """Environment steps of training (each one evaluation of a design)."""
    wall_time_s: float
    cpu_time_s: float
    loaded: bool
    path: Path


@contextmanager
def _quiet_torch() -> Iterator[None]:
    """One torch thread and the caller's global random states kept (SB3 seeds them)."""
    from optimizers.rl import _isolated_global_state

    with _isolated_global_state():
        yield


def _log_reward(venv: Any) -> Any:
    """The vector env with rewards −log(−r) (r = −penalized < 0): see :data:`REWARDS`."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class LogReward(VecEnvWrapper):
        def reset(self) -> Any:
            return self.venv.reset()

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = self.venv.step_wait()
            cost = np.maximum(-np.asarray(rewards, dtype=np.float64), 1e-12)
            return obs, (-np.log(cost)).astype(np.float32), dones, infos

    return LogReward(venv)


def _model_class(algorithm: str) -> Any:
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[algorithm]


def _build_model(algorithm: str, venv: Any, seed: int, options: Mapping[str, Any], steps: int):
    kwargs = dict(options)
    policy_kwargs = {"net_arch": list(kwargs.pop("net_arch"))}
    if algorithm == "sac":
        kwargs["buffer_size"] = max(1, int(steps))
        kwargs["learning_starts"] = min(int(kwargs["learning_starts"]), int(steps))
    return _model_class(algorithm)(
        "MlpPolicy",
        venv,
        seed=int(seed),
        device="cpu",
        verbose=0,
        policy_kwargs=policy_kwargs,
        **kwargs,
    )


def train_or_load(
    folder: Path,
    algorithm: str,
    identity: Mapping[str, Any],
    make_venv: Callable[[], Any],
    steps: int,
    seed: int,
    options: Mapping[str, Any],
    reward: str = "log",
) -> TrainedPolicy:
    """The policy ``folder/<algorithm>.zip`` if its JSON says it was trained on ``identity``;
    otherwise train it (``steps`` environment steps on ``make_venv()``, SB3 seeded with ``seed``)
    and save both atomically."""
    zip_path, meta_path = folder / f"{algorithm}.zip", folder / f"{algorithm}.json"
    identity = _jsonable(identity)
    cls = _model_class(algorithm)
    if zip_path.is_file() and meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except ValueError:
            meta = {}
        if meta.get("identity") == identity:
            with _quiet_torch():
                model = cls.load(zip_path, device="cpu")
            return TrainedPolicy(
                algorithm,
                model,
                int(meta["evaluations"]),
                float(meta["wall_time_s"]),
                float(meta["cpu_time_s"]),
                True,
                zip_path,
            )
    with _quiet_torch():
        venv = make_venv()
        if reward == "log":
            venv = _log_reward(venv)
        model = _build_model(algorithm, venv, seed, options, steps)
        wall, cpu = time.perf_counter(), time.process_time()
        model.learn(total_timesteps=int(steps))
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        buffer = io.BytesIO()
        model.save(buffer, exclude=["env"])
        venv.close()
    folder.mkdir(parents=True, exist_ok=True)
    with atomic_output(zip_path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    meta = {
        "identity": identity,
        "evaluations": int(model.num_timesteps),
        "wall_time_s": wall,
        "cpu_time_s": cpu,
    }
    atomic_write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    return TrainedPolicy(algorithm, model, int(model.num_timesteps), wall, cpu, False, zip_path)


def predict(policy: TrainedPolicy, observation: np.ndarray) -> np.ndarray:
    """The policy's deterministic action for one observation."""
    with _quiet_torch():
        action, _ = policy.model.predict(observation, deterministic=True)
    return np.asarray(action, dtype=np.float64).reshape(-1)


def _progress(settings: Any, text: str) -> None:
    if settings.progress:
        print(text, file=sys.stderr, flush=True)


# --- the experiment -----------------------------------------------------------------------------


def _training_identity(settings: AmortizedSettings, algorithm: str) -> dict[str, Any]:
    from importlib.metadata import version

    return {
        "experiment": "amortized",
        "version": SETTINGS_VERSION,
        "mount_env": _version(),
        "stable_baselines3": version("stable-baselines3"),
        **settings.family,
        "algorithm": algorithm,
        "options": settings.algorithm_options[algorithm],
        "train_steps": settings.train_steps[algorithm],
        "n_envs": settings.n_envs,
        "train_seed": settings.train_seed,
        "reward": settings.reward,
    }


def train_policies(settings: AmortizedSettings) -> dict[str, TrainedPolicy]:
    """Every algorithm's policy on the family, trained or loaded (see :func:`train_or_load`)."""
    from ..sb3 import make_vec_env

    def make_venv() -> Any:
        return make_vec_env(
            ENV_ID, settings.n_envs, seed=settings.train_seed, **settings.env_kwargs
        )

    out = {}
    for algorithm in settings.algorithms:
        _progress(settings, f"policy {algorithm}: {settings.train_steps[algorithm]} steps …")
        out[algorithm] = train_or_load(
            settings.out / "policies",
            algorithm,
            _training_identity(settings, algorithm),
            make_venv,
            settings.train_steps[algorithm],
            settings.train_seed,
            settings.algorithm_options[algorithm],
            settings.reward,
        )
        how = "loaded" if out[algorithm].loaded else "trained"
        _progress(settings, f"policy {algorithm}: {how} ({out[algorithm].evaluations} steps)")
    return out


def _baseline_fields(
    settings: AmortizedSettings, engine: HeldOut, optimizer: str, seed: int
) -> dict[str, Any]:
    fields = {
        "version": SETTINGS_VERSION,
        "family": settings.family,
        "instance": {"engine_seed": engine.seed, "problem": engine.problem.name},
        "optimizer": optimizer,
        "options": BASELINE_OPTIONS[optimizer],
        "seed": int(seed),
        "budgets": list(settings.budgets),
    }
    fields = _jsonable(fields)
    return {"key": baseline_record_key(fields), **fields}


def run_baselines(
    settings: AmortizedSettings, engines: Sequence[HeldOut], store: RunStore
) -> dict[str, dict[str, Any]]:
    """Every (engine, baseline, seed) run, from the store when finished, else run and appended."""
    done = store.load()
    if store.rejected:
        _progress(settings, f"{store.path.name}: set aside {len(store.rejected)} bad line(s)")
    records: dict[str, dict[str, Any]] = {}
    todo = [
        (engine, optimizer, seed)
        for engine in engines
        for optimizer in settings.baselines
        for seed in settings.baseline_seeds
    ]
    ran = 0
    for n, (engine, optimizer, seed) in enumerate(todo, start=1):
        fields = _baseline_fields(settings, engine, optimizer, seed)
        if fields["key"] in done:
            records[fields["key"]] = done[fields["key"]]
            continue
        _progress(settings, f"[{n}/{len(todo)}] {optimizer} seed {seed} on {engine.problem.name}")
        result = run_baseline(
            engine.problem,
            optimizer,
            seed,
            settings.budgets[-1],
            settings.budgets,
            BASELINE_OPTIONS[optimizer],
        )
        record = {**fields, **result}
        store.append(record)
        records[fields["key"]] = record
        ran += 1
    _progress(settings, f"{ran} baseline run(s) executed, {len(todo) - ran} from {store.path}")
    return records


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


def break_even(policy: Mapping[str, Any], by_budget: Sequence[Mapping[str, Any]]) -> int | None:
    """The first budget whose (median-run) entry is at least as good as ``policy``, or None."""
    target = rank_key(policy)
    for entry in by_budget:
        if rank_key(entry) <= target:
            return int(entry["budget"])
    return None


def amortisation(train_evaluations: int, breakeven: float, own: int) -> float:
    """Instances after which training pays off: T / (break-even − the policy's own evaluations);
    ∞ when the baseline matches the policy within the policy's own budget."""
    saved = breakeven - own
    if saved <= 0:
        return math.inf
    return train_evaluations / saved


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


def analyse(
    settings: AmortizedSettings,
    engines: Sequence[HeldOut],
    policies: Mapping[str, TrainedPolicy],
    records: Mapping[str, Mapping[str, Any]],
) -> dict[str, Any]:
    """The results (everything ``results.json`` holds) from the policies and the stored runs."""
    designs = _Designs()
    per_engine = []
    summary: dict[str, Any] = {}
    best_of: dict[int, dict[str, Any]] = {}
    cmaes_final: dict[int, list[list[float]]] = {}
    curves: dict[str, dict[str, list[Any]]] = {}
    breakevens: dict[str, list[float]] = {a: [] for a in policies}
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
        candidates = [e for e in zero_shot.values() if e["feasible"]]
        candidates += [
            a for rs in runs.values() for r in rs for a in r["at_budgets"] if a["feasible"]
        ]
        best_entry = min(candidates, key=rank_key) if candidates else None
        best = None if best_entry is None else float(best_entry["value"])
        best_of[engine.seed] = {
            "value": best,
            "design": None if best_entry is None else best_entry["design"],
        }
        row: dict[str, Any] = {**instance, "best_known": best, "policies": {}, "baselines": {}}
        for name, entry in zero_shot.items():
            row["policies"][name] = _cell(entry, best, designs.add(instance, entry))
        for optimizer, rs in runs.items():
            cells = []
            for k, budget in enumerate(settings.budgets):
                median = median_run([r["at_budgets"][k] for r in rs])
                seed = next(r["seed"] for r in rs if r["at_budgets"][k] is median)
                cell = _cell(median, best, designs.add(instance, median))
                cells.append({"budget": budget, "seed": seed, **cell})
            row["baselines"][optimizer] = cells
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
            row["break_even"] = {}
            for name, entry in zero_shot.items():
                b = break_even(entry, by_budget)
                row["break_even"][name] = b
                breakevens[name].append(math.inf if b is None else float(b))
        per_engine.append(row)
    for optimizer in settings.baselines:
        curve: dict[str, list[Any]] = {
            "budget": list(settings.budgets),
            **{f"{q}_{n}": [] for n in ("gap", "ratio") for q in ("median", "q25", "q75")},
            "feasible_share": [],
        }
        for k in range(len(settings.budgets)):
            cells = [row["baselines"][optimizer][k] for row in per_engine]
            for n in ("gap", "ratio"):
                for key, value in _quartiles([_gap_or_inf(c, n) for c in cells], n).items():
                    curve[key].append(value)
            curve["feasible_share"].append(float(np.mean([c["feasible"] for c in cells])))
        curves[optimizer] = curve
    for name, policy in policies.items():
        cells = [row["policies"][name] for row in per_engine]
        entry: dict[str, Any] = {
            **_quartiles([_gap_or_inf(c) for c in cells], "gap"),
            **_quartiles([_gap_or_inf(c, "ratio") for c in cells], "ratio"),
            "feasible_share": float(
                np.mean([row["policies"][name]["feasible"] for row in per_engine])
            ),
            "training_evaluations": policy.evaluations,
            "training_wall_time_s": policy.wall_time_s,
            "training_cpu_time_s": policy.cpu_time_s,
        }
        if "cmaes" in settings.baselines:
            median_be = quantile(breakevens[name], 0.5)
            entry["break_even_median"] = median_be
            entry["break_even_never_share"] = float(np.mean(np.isinf(breakevens[name])))
            largest = settings.budgets[-1]
            # never within the largest budget: training pays off after fewer engines than this
            entry["amortisation"] = amortisation(
                policy.evaluations, largest if math.isinf(median_be) else median_be, 1
            )
            entry["amortisation_is_upper_bound"] = math.isinf(median_be)
        summary[name] = entry
    return {
        "experiment": "amortized",
        "settings": settings.to_dict(),
        "mount_env": _version(),
        "summary": summary,
        "curves": curves,
        "spread": _spread(engines, best_of, cmaes_final),
        "engines": per_engine,
        "designs": designs.items,
    }


# --- report -------------------------------------------------------------------------------------


def _num(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "—"
    if math.isinf(x):
        return "∞"
    return f"{x:.{digits}g}"


def _pct(x: float | None) -> str:
    if x is None:
        return "infeasible"
    if math.isinf(x):
        return "∞"
    return f"{100 * x:.1f} %"


def value_cell(cell: Mapping[str, Any]) -> str:
    """A table cell: the value (or ``infeasible, penalised P``) and the design's index."""
    if cell["feasible"]:
        return f"{cell['value']:.4g} [#{cell['design_index']}]"
    return f"× {cell['penalized']:.4g} [#{cell['design_index']}]"


def _budget_text(b: float, largest: int) -> str:
    return f"> {largest}" if math.isinf(b) else f"{b:g}"


def _plot(
    path: Path,
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    lines: Mapping[str, float | None],
    *,
    key: str,
    ylabel: str,
    title: str,
) -> None:
    """Median (IQR band) of ``key`` over instances against the per-instance budget, log-log, for
    each baseline; each entry of ``lines`` (a policy's median) a horizontal line; infinite
    medians are left out."""
    figure, ax = _figure()
    for optimizer, curve in curves.items():
        x = np.asarray(curve["budget"], dtype=float)
        med, lo, hi = (
            np.asarray(curve[f"{q}_{key}"], dtype=float) for q in ("median", "q25", "q75")
        )
        med, lo, hi = (np.where(np.isfinite(a), a, np.nan) for a in (med, lo, hi))
        (line,) = ax.plot(x, med, marker="o", label=optimizer)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
    styles = iter(["--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1))] * 4)
    for label, value in lines.items():
        if value is not None and math.isfinite(value):
            ax.axhline(value, linestyle=next(styles), color="black", label=label)
    budgets = [b for curve in curves.values() for b in curve["budget"]]
    if budgets:
        ax.set_xlim(min(budgets) / 1.5, max(budgets) * 1.5)
    ax.set_xscale("log")
    drawn = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]
    if any(np.isfinite(y).any() and np.nanmin(y) > 0 for y in drawn):
        ax.set_yscale("log")
    else:
        ax.text(
            0.5,
            0.5,
            "nothing finite to draw (no feasible design)",
            ha="center",
            transform=ax.transAxes,
        )
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    for axis in (ax.xaxis, ax.yaxis):  # plain numbers: no mathtext (and no font search)
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(NullFormatter())
    if ax.get_yscale() == "log":
        ax.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.set_xlabel("evaluations per instance")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    figure.tight_layout()
    _save(figure, path)


def write_report(settings: AmortizedSettings, results: Mapping[str, Any]) -> str:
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
        "on it; gap = value / best known − 1 (∞ if infeasible); ratio = penalised value / best "
        "known (= 1 + gap when feasible; the plot's axis)",
        "- break-even: per engine, the smallest budget at which the median CMA-ES run is at least "
        "as good as the policy's design; amortisation = training evaluations / (break-even − 1), "
        "the engines after which the policy's training has paid off",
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
            else (
                ("< " if s["amortisation_is_upper_bound"] else "") + f"{amort:.0f} engines"
                if math.isfinite(amort)
                else "never"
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
                f"{s['training_wall_time_s']:.0f} s wall, {s['training_cpu_time_s']:.0f} s CPU",
            ]
        )
    lines += [simple_markdown_table(headers, rows), "## Baselines (median over engines)", ""]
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
    lines += ["## Does the optimum move with the engine?", ""]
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
    for optimizer in settings.baselines:
        headers = ["engine seed"] + [f"@{b}" for b in settings.budgets]
        rows = [
            [str(row["engine_seed"])] + [value_cell(c) for c in row["baselines"][optimizer]]
            for row in results["engines"]
        ]
        lines += [
            f"### {optimizer} (median run over seeds)",
            "",
            simple_markdown_table(headers, rows),
        ]
    text = "\n".join(lines)
    atomic_write_text(out / "results.md", text)
    atomic_write_text(out / "results.json", json.dumps(_finite_json(results), indent=1) + "\n")
    _plot(
        out / "value_vs_budget.png",
        results["curves"],
        {f"{n} policy (zero-shot)": s["median_ratio"] for n, s in results["summary"].items()},
        key="ratio",
        ylabel="penalised value / best known (median over engines, IQR)",
        title="zero-shot policies vs per-engine optimisation",
    )
    return text


def policies_of(results: Mapping[str, Any]) -> list[str]:
    return list(results["summary"])


def _finite_json(value: Any) -> Any:
    """JSON without NaN/∞: ∞ becomes the string "inf" (a break-even never reached)."""
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if math.isnan(value):
            return None
        return value
    if isinstance(value, Mapping):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_json(v) for v in value]
    return value


def run(settings: AmortizedSettings) -> dict[str, Any]:
    """The whole experiment: train (or load) the policies, run (or read) the baselines, report."""
    store = open_store(settings.out)
    settings.out.mkdir(parents=True, exist_ok=True)
    with store.locked():
        store.check_writable()
        env = _make_env(settings)
        try:
            engines = [held_out(settings, seed, env) for seed in settings.test_seeds]
        finally:
            env.close()
        policies = train_policies(settings)
        records = run_baselines(settings, engines, store)
        results = analyse(settings, engines, policies, records)
        results["table"] = write_report(settings, results)
    return results


# --- command line -------------------------------------------------------------------------------


def parse_mapping(text: str, flag: str) -> dict[str, int]:
    """``ppo=200000,sac=50000`` → {"ppo": 200000, "sac": 50000} (ValueError naming ``flag``)."""
    out: dict[str, int] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = int(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"{flag}: expected NAME=INTEGER items, got {item!r}")
    return out


def parse_ints(text: str, flag: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated integers, got {text!r}") from None


def settings_from_flags(cls: type, flags: Mapping[str, str], **kwargs: Any) -> Any:
    """``cls(**kwargs)``, its ValueError reworded to name the command-line flag of the field it
    names (``flags`` maps field to flag), so that a script's message names what the user typed."""
    try:
        return cls(**kwargs)
    except ValueError as error:
        message = str(error)
        for name in sorted(flags, key=len, reverse=True):
            if message.startswith(name) and message[len(name) : len(name) + 1] in (" ", "[", ":"):
                raise ValueError(flags[name] + message[len(name) :]) from None
        raise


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
    parser.add_argument("--algorithms", default=",".join(default.algorithms))
    parser.add_argument(
        "--train-steps",
        default=",".join(f"{k}={v}" for k, v in default.train_steps.items()),
        help="environment steps per algorithm, e.g. ppo=200000,sac=50000",
    )
    parser.add_argument("--n-envs", type=int, default=default.n_envs)
    parser.add_argument("--train-seed", type=int, default=default.train_seed)
    parser.add_argument(
        "--test-engines",
        type=int,
        default=len(default.test_seeds),
        help=f"held-out engines, reset seeds {TEST_SEED_BASE} + i",
    )
    parser.add_argument("--budgets", default=",".join(map(str, default.budgets)))
    parser.add_argument("--baselines", default=",".join(default.baselines))
    parser.add_argument(
        "--baseline-seeds",
        type=int,
        default=len(default.baseline_seeds),
        help="seeds 0 … N-1 per baseline and engine",
    )
    parser.add_argument("--reward", choices=REWARDS, default=default.reward)
    parser.add_argument("--out", type=Path, default=default.out)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    steps = parse_mapping(args.train_steps, "--train-steps")
    if args.test_engines < 1:
        raise ValueError(f"--test-engines must be an integer >= 1, got {args.test_engines}")
    if args.baseline_seeds < 1:
        raise ValueError(f"--baseline-seeds must be an integer >= 1, got {args.baseline_seeds}")
    return settings_from_flags(
        AmortizedSettings,
        AMORTIZED_FLAGS,
        problems=tuple(p.strip() for p in args.problems.split(",") if p.strip()),
        algorithms=tuple(a.strip() for a in args.algorithms.split(",") if a.strip()),
        train_steps=steps,
        n_envs=args.n_envs,
        train_seed=_nonneg("--train-seed", args.train_seed),
        test_seeds=tuple(TEST_SEED_BASE + i for i in range(args.test_engines)),
        budgets=parse_ints(args.budgets, "--budgets"),
        baselines=tuple(b.strip() for b in args.baselines.split(",") if b.strip()),
        baseline_seeds=tuple(range(args.baseline_seeds)),
        reward=args.reward,
        out=args.out,
        progress=not args.no_progress,
    )


def main(argv: list[str] | None = None) -> int:
    try:
        settings = parse_args(argv)
        results = run(settings)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(results["table"])
    return 0
