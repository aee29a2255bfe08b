"""RL against the baselines it must beat, on families of engines whose optimum moves (issue 21).

The one-seed amortisation study (:mod:`.amortized`) ran on a family whose optimum barely moves:
the base problem's best-known design, applied unchanged, beat every policy there. This
experiment asks the question so that the answer can be trusted. Its family studies are the
committed ``results/amortized`` (``--family i4-car``) and ``results/amortized-cars``
(``--family cars``); ``--table`` gathers them into the RL baseline table
(``results/rl-baselines``).

- **The family** (:data:`FAMILIES`) is ``i4-car``, or ``cars`` (the inline four, the inline
  three and the V6 mixed in one action layout), on ``EngineMountRandomized-v0`` with wide ranges
  (:data:`TRAIN_RANGES`: crank speed ×0.6–1.5 of every scenario, masses, gas pressure and damping),
  so that one engine's best design is not another's. How much amortisation is possible at all is
  the **fixed-design gap**: the median gap of the nominal best-known design (each engine's
  member's) on the test engines.
- **Splits** (CARL's convention of named context sets): training engines come from the training
  environments' own random stream (``make_vec_env`` seeds ``seed + i``); ``validation`` engines
  (reset seeds 5 000 000 + i) draw the learning curves; ``id`` test engines (10 000 000 + i) are
  drawn from the training ranges; ``ood`` test engines (20 000 000 + i) from
  :data:`OOD_RANGES`, every varied factor outside its training range.
- **Strong references** per test engine: the best feasible value of three CMA-ES runs of 3000
  evaluations, the exact-gradient trust-region polish (:func:`~mount_env.problems.certify.polish`)
  of the best CMA-ES end and of the nominal design, and every design evaluated here.
- **Baselines at the policies' budget** (one evaluation per engine): the box centre, the nominal
  best-known design, random search with one evaluation, and each algorithm's untrained policy
  (the seeded network before any step). A learned policy's claim is stated against the best of
  them.
- **Learned designs**: PPO and SAC with the shipped rl-zoo3 hyperparameters
  (``mount_env/hyperparams/{ppo,sac}.yml``, the ``EngineMountRandomized-v0`` entries, tuned by
  ``experiments/tune_rl.py``), trained on the reward and normalisation those entries name, after
  :mod:`mount_env.training_signal` has checked one rollout of the untrained model on a twin of
  the training environment (the run refuses constant or clipped rewards); scored on their
  deterministic action, with a ``(sampled)`` row of sampled actions beside it; and a network
  trained through the physics gradient (:mod:`.physics_policy`) at 30 000 simulator calls (the
  untuned SAC entry's number; the tuned one trains 15 000 steps, and the equal-cost table compares
  every learner at the cheapest one's calls). Five training seeds each.
- **Statistics**: per (run, engine) the score q = reference / penalised value (1 at the reference,
  ½ for twice its peak; an infeasible design's large penalised value gives a small q). The
  interquartile mean (rliable's ``aggregate_iqm``) over runs × engines, with a 95 % stratified
  percentile bootstrap (runs resampled within each engine, SciPy's ``bootstrap`` with one sample
  per engine), and performance profiles. rliable's own bootstrap (``rliable.library``) cannot be
  used with this environment's pandas 3: its arch ≤ 7 fails to import and arch 8 rejects its
  ``random_state`` argument.
- **Break-even** per (run, engine): the exact number of evaluations after which a CMA-ES run's
  best feasible value so far is at least as good as the policy's design (from the lossless
  traces), the median over the CMA-ES seeds; "> 3000" when the median run never gets there. No
  amortisation is claimed for a run whose designs are not all feasible.

Everything is resumable: reference runs and polishes go to ``out/runs.jsonl`` (a rerun skips the
finished ones), trained networks to ``out/policies/`` with what they were trained on.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
import re
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mount_env._help import HelpFormatter

from ..envs import EngineRanges
from . import provenance
from ._policy_experiments import (
    _hash,
    _is_int,
    _jsonable,
    _quiet_torch,
    csv_names,
    evaluate_design,
    make_env,
    parse_ints,
    parse_mapping,
    rank_key,
    write_results,
)
from .jobs import script_main
from .outputs import add_update_flag, default_out, resolve_out
from .report import _save as save_figure
from .report import simple_markdown_table
from .store import RunStore, StoreError, atomic_output, atomic_write_text

__all__ = [
    "OOD_RANGES",
    "SPLITS",
    "TRAIN_RANGES",
    "RLBaselineSettings",
    "break_even_evaluations",
    "iqm_interval",
    "main",
    "parse_args",
    "performance_profile",
    "run",
    "zoo_hyperparameters",
]

ENV_ID = "mount_env/EngineMountRandomized-v0"
PROBLEM = "i4-car"
FAMILIES: Mapping[str, tuple[str, ...]] = {
    "i4-car": ("i4-car",),
    "cars": ("i4-car", "i3-car", "v6-60"),
}
"""The families this experiment runs on: one problem (its engines randomised) or several mixed
layouts (``EngineMountRandomized-v0`` with ``problems=``: each reset draws a member, the action
is the union layout and the observation carries the member's one-hot). Every member takes the
same engine ranges."""
VERSION = 1
"""Bumped whenever a change alters what a stored run or a saved policy means."""

TRAIN_RANGES = EngineRanges(
    speed=(0.6, 1.5),
    rotating_mass=(0.8, 1.25),
    reciprocating_mass=(0.6, 1.6),
    gas_pressure=(0.5, 2.0),
    mount_stiffness=(1.0, 1.0),
    mount_damping=(0.5, 2.0),
)
"""The training (and in-distribution test) family. The speed factor scales all five scenarios of
``i4-car`` (idle to high speed), so ×0.6–1.5 moves every excitation order across the mounts'
resonances; the mount stiffness factor stays 1 because the car's design variables include the
mounts' local stiffness, which replace the engine's."""

OOD_RANGES = EngineRanges(
    speed=(1.5, 1.8),
    rotating_mass=(1.25, 1.4),
    reciprocating_mass=(1.6, 2.0),
    gas_pressure=(2.0, 2.5),
    mount_stiffness=(1.0, 1.0),
    mount_damping=(2.0, 3.0),
)
"""The out-of-distribution test family: every factor that varies lies outside (above) its
training range: faster, heavier, more loaded and more damped engines than any seen in training."""

SPLITS: Mapping[str, tuple[EngineRanges, int]] = {
    "id": (TRAIN_RANGES, 10_000_000),
    "ood": (OOD_RANGES, 20_000_000),
}
"""Test splits: their ranges and the first reset seed of their engines."""
VALIDATION_SEED_BASE = 5_000_000
"""First reset seed of the validation engines (training ranges) of the learning curves."""

PHYSICS_LR_FINAL = 1e-4
"""The physics-gradient network's learning rate decays from
:data:`~.physics_policy.DEFAULT_LR` to this on a cosine over its budget. At the constant rate its
designs swing late in training: on ``cars`` (seed 0, 30 000 calls) the validation
geometric-mean penalised value reached 48.7 N at 15 000 calls and ended at 1609 N, all infeasible;
with the decay it fell to 46.1 N (seed 1: 52.8 N), every design feasible. So a learning-curve
point is on this schedule, not what a shorter training would end at."""

ALGORITHMS = ("ppo", "sac")
REFERENCE_OPTIMIZERS = ("cmaes", "random")


def family_out(family: str) -> Path:
    """The default (git-ignored) output of a family study: ``out/rl-baselines-<family>``."""
    return default_out(f"rl-baselines-{family}")


DEFAULT_OUT = family_out(PROBLEM)
TABLE_OUT = default_out("rl-baselines")
"""The default ``--out`` of ``--table`` (git-ignored; the committed results/rl-baselines needs
``--update``)."""


def _default_steps() -> dict[str, int]:
    """Each algorithm's ``n_timesteps`` in its shipped zoo entry (PPO 1e5, SAC 1.5e4)."""
    return {a: int(zoo_hyperparameters(a)["n_timesteps"]) for a in ALGORITHMS}


@dataclass(frozen=True)
class RLBaselineSettings:
    """Everything the experiment depends on (validated; ValueError names the field).

    The training steps default to the shipped rl-zoo3 files' ``n_timesteps`` (PPO 1e5, SAC
    1.5e4). One family study takes a few hours of one core: 10 trainings of 2–10 minutes, the
    physics networks, 24 engines × (3 CMA-ES and 3 random-search runs of 3000 evaluations and two
    polishes) of about a minute each.
    """

    family: str = PROBLEM
    """A name of :data:`FAMILIES`."""
    algorithms: tuple[str, ...] = ALGORITHMS
    train_steps: Mapping[str, int] = field(default_factory=_default_steps)
    physics_evaluations: int = 30_000
    """Simulator calls of the physics-gradient network (0: none)."""
    train_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    n_test: int = 12
    """Engines per test split."""
    n_validation: int = 8
    curve_points: int = 10
    reference_budget: int = 3000
    reference_seeds: tuple[int, ...] = (0, 1, 2)
    polish_rounds: int = 8
    out: Path = DEFAULT_OUT
    progress: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.family, str) or self.family not in FAMILIES:
            raise ValueError(f"family: {self.family!r} is not one of {list(FAMILIES)}")
        algorithms = tuple(self.algorithms)
        for name in algorithms:
            if name not in ALGORITHMS:
                raise ValueError(f"algorithms: {name!r} is not one of {list(ALGORITHMS)}")
        object.__setattr__(self, "algorithms", algorithms)
        steps = dict(self.train_steps)
        for name in algorithms:
            value = steps.get(name)
            if not _is_int(value) or value < 1:
                raise ValueError(f"train_steps[{name!r}] must be an integer >= 1, got {value!r}")
        object.__setattr__(self, "train_steps", {k: int(steps[k]) for k in algorithms})
        for name, low in (
            ("physics_evaluations", 0),
            ("n_test", 1),
            ("n_validation", 1),
            ("curve_points", 1),
            ("reference_budget", 2),
            ("polish_rounds", 0),
        ):
            value = getattr(self, name)
            if not _is_int(value) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        for name in ("train_seeds", "reference_seeds"):
            seeds = tuple(getattr(self, name))
            if not seeds or not all(_is_int(s) and 0 <= s < 1_000_000 for s in seeds):
                raise ValueError(
                    f"{name} must be a non-empty list of integers in [0, 1000000), got {seeds!r}"
                )
            if len(set(seeds)) != len(seeds):
                raise ValueError(f"{name} must not repeat a seed, got {seeds!r}")
            object.__setattr__(self, name, tuple(int(s) for s in seeds))
        if max(self.train_seeds) + 64 > VALIDATION_SEED_BASE:  # pragma: no cover - bounded above
            raise ValueError("train_seeds must stay below the validation seeds")
        object.__setattr__(self, "out", Path(self.out))

    def identity(self) -> dict[str, Any]:
        """What decides the engines and the reference runs (part of every stored record)."""
        ranges = {
            split: {n: list(getattr(r, n)) for n in EngineRanges.names()}
            for split, (r, _) in {"train": (TRAIN_RANGES, 0), **SPLITS}.items()
        }
        # one problem keeps the key it had before families existed, so that the committed
        # results/amortized (i4-car) keeps its records and networks
        members = FAMILIES[self.family]
        problem = {"problem": members[0]} if len(members) == 1 else {"problems": list(members)}
        return {"version": VERSION, "env_id": ENV_ID, **problem, "ranges": ranges}

    def env_kwargs(self, ranges: EngineRanges) -> dict[str, Any]:
        """The environment's arguments for this family with ``ranges``."""
        return _Family(ranges, FAMILIES[self.family]).env_kwargs

    def to_dict(self) -> dict[str, Any]:
        return _jsonable(
            {
                **self.identity(),
                **{
                    f.name: getattr(self, f.name)
                    for f in dataclasses.fields(self)
                    if f.name not in ("out", "progress")
                },
            }
        )


def _say(settings: RLBaselineSettings, text: str) -> None:
    if settings.progress:
        print(text, file=sys.stderr, flush=True)


# --- engines --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Family:
    """The two attributes :func:`.amortized.held_out` reads of its settings."""

    ranges: EngineRanges
    members: tuple[str, ...]

    @property
    def env_kwargs(self) -> dict[str, Any]:
        if len(self.members) == 1:
            return {"problem": self.members[0], "ranges": self.ranges}
        return {"problems": list(self.members), "ranges": self.ranges}


def engines(ranges: EngineRanges, seeds: Sequence[int], family: str = PROBLEM) -> list[Any]:
    """The engines ``reset(seed=s)`` draws from ``ranges`` (in the family of that name), as
    :class:`.amortized.HeldOut`."""
    from .amortized import held_out

    family = _Family(ranges, FAMILIES[family])
    env = make_env(ENV_ID, family.env_kwargs)
    try:
        return [held_out(family, int(s), env) for s in seeds]
    finally:
        env.close()


def member_of(engine: Any) -> str:
    """The registered problem an engine was drawn of (its problem is named ``member@seed``)."""
    return str(engine.problem.name).split("@", 1)[0]


def nominal_design(problem: str = PROBLEM) -> np.ndarray:
    """A member's best-known (physical) design: the fixed design of the baselines (in a mixed
    family, each engine gets its own member's)."""
    from .. import problems

    known = problems.get(problem).best_known
    assert known is not None
    return np.asarray(known.design, dtype=float)


# --- rl-zoo3 hyperparameters ---------------------------------------------------------------------


def zoo_hyperparameters(algorithm: str) -> dict[str, Any]:
    """The shipped rl-zoo3 entry of ``EngineMountRandomized-v0`` for ``algorithm``, as SB3
    arguments plus rl-zoo3's own keys (``n_envs``, ``n_timesteps``, ``normalize``); the
    ``policy_kwargs`` string (rl-zoo3 evaluates it) is read as a literal ``dict(...)`` call."""
    from importlib.resources import files

    import yaml

    text = files("mount_env.hyperparams").joinpath(f"{algorithm}.yml").read_text("utf-8")
    entry = dict(yaml.safe_load(text)[ENV_ID])
    if "policy_kwargs" in entry:
        entry["policy_kwargs"] = _literal_dict_call(entry["policy_kwargs"])
    return entry


ACTIVATIONS: tuple[str, ...] = ("Tanh", "ReLU", "ELU", "LeakyReLU")
"""The ``nn.<name>`` activation classes a zoo file's ``policy_kwargs`` may name (rl-zoo3's
optuna samplers choose among these)."""


def _literal_dict_call(text: str) -> dict[str, Any]:
    """``dict(key=value, ...)`` of literals, nested ``dict(...)`` calls and ``nn.<activation>``
    (kept as the string ``"nn.<name>"``, so that the identity stays JSON; :func:`sb3_kwargs`
    makes it the class): the subset of Python that the zoo files use, read without ``eval``."""

    def value(node: ast.AST) -> Any:
        if isinstance(node, ast.Call):
            return call(node)
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id == "nn"
            and node.attr in ACTIVATIONS
        ):
            return f"nn.{node.attr}"
        if isinstance(node, ast.List | ast.Tuple):
            return [value(x) for x in node.elts]
        return ast.literal_eval(node)

    def call(node: ast.AST) -> dict[str, Any]:
        if not (
            isinstance(node, ast.Call)
            and getattr(node.func, "id", None) == "dict"
            and not node.args
            and all(kw.arg for kw in node.keywords)
        ):
            raise ValueError(f"policy_kwargs must be a dict(key=literal, ...) call, got {text!r}")
        return {str(kw.arg): value(kw.value) for kw in node.keywords}

    try:
        return call(ast.parse(text, mode="eval").body)
    except (SyntaxError, ValueError) as error:
        raise ValueError(
            f"policy_kwargs must be a dict(key=literal, ...) call, got {text!r}"
        ) from error


def sb3_kwargs(policy_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``policy_kwargs`` for SB3: ``"nn.<name>"`` made the torch class."""
    from torch import nn

    out = dict(policy_kwargs)
    name = out.get("activation_fn")
    if isinstance(name, str) and name.startswith("nn."):
        out["activation_fn"] = getattr(nn, name[3:])
    return out


# --- learning curves ------------------------------------------------------------------------------


class _Validation:
    """The validation engines' observations and problems: a policy's deterministic designs on
    them, scored by their geometric-mean penalised value (the training reward's scale)."""

    def __init__(self, held: Sequence[Any]) -> None:
        self.held = list(held)
        self.observations = np.stack([h.observation for h in self.held])

    def score(self, actions: np.ndarray) -> dict[str, float]:
        penalized, feasible = [], []
        for h, a in zip(self.held, actions, strict=True):
            ev = h.problem.evaluate(h.design_of(a)[None, :])
            penalized.append(float(ev.penalized[0]))
            feasible.append(bool(ev.feasible[0]))
        return {
            "geomean_penalized": float(np.exp(np.mean(np.log(penalized)))),
            "feasible_share": float(np.mean(feasible)),
        }


def _sb3_predict(model: Any, observations: np.ndarray) -> np.ndarray:
    with _quiet_torch():
        actions, _ = model.predict(np.asarray(observations, dtype=np.float32), deterministic=True)
    return np.asarray(actions, dtype=np.float64)


STOCHASTIC_SAMPLES = 4
"""Sampled actions per (seed, engine) of an SB3 policy's stochastic row: PPO and SAC train on
the rewards of sampled actions, so the table scores those too, beside the deterministic action
(the Gaussian's mean, or SAC's squashed mean) that the learner rows use."""


def _sb3_samples(model: Any, observations: np.ndarray, seed: int) -> np.ndarray:
    """:data:`STOCHASTIC_SAMPLES` sampled actions (k, n, d) per observation, from torch's
    generator seeded with ``seed`` (the caller's random states are kept)."""
    import torch

    obs = np.asarray(observations, dtype=np.float32)
    with _quiet_torch():
        torch.manual_seed(int(seed))
        draws = [model.predict(obs, deterministic=False)[0] for _ in range(STOCHASTIC_SAMPLES)]
    return np.asarray(draws, dtype=np.float64)


def _stochastic_actions(
    model: Any, tests: Mapping[str, Sequence[Any]], seed: int
) -> dict[str, list[list[list[float]]]]:
    return {
        split: _sb3_samples(model, np.stack([h.observation for h in held]), seed).tolist()
        for split, held in tests.items()
    }


def zoo_reward(hyper: Mapping[str, Any]) -> str:
    """The reward scale of a zoo entry: its ``env_kwargs`` ``reward`` (the env's default
    ``"value"`` without one)."""
    return str((hyper.get("env_kwargs") or {}).get("reward", "value"))


def _policy_files(out: Path, name: str, identity: Mapping[str, Any], seed: int) -> Path:
    return out / "policies" / f"{name}-seed{seed}-{_hash(_jsonable(identity))[:12]}"


def train_sb3(
    settings: RLBaselineSettings,
    algorithm: str,
    seed: int,
    validation: _Validation | None,
    tests: Mapping[str, Sequence[Any]],
    *,
    load_only: bool = False,
) -> dict[str, Any]:
    """Train (or load) one SB3 policy with the zoo's hyperparameters; its learning curve on the
    validation engines, its test actions and its untrained network's test actions."""
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from ..sb3 import make_vec_env

    steps = settings.train_steps[algorithm]
    hyper = zoo_hyperparameters(algorithm)
    reward = zoo_reward(hyper)
    # a JSON copy: SB3 adds keys to the policy_kwargs it is given (use_sde), and the identity
    # must stay what the files say
    identity = _jsonable(
        {
            **settings.identity(),
            "algorithm": algorithm,
            "hyperparameters": hyper,
            "steps": steps,
            "reward": reward,
            "n_validation": settings.n_validation,
            "curve_points": settings.curve_points,
        }
    )
    stem = _policy_files(settings.out, algorithm, identity, seed)
    meta_path, zip_path = stem.with_suffix(".json"), stem.with_suffix(".zip")
    cls = {"ppo": PPO, "sac": SAC}[algorithm]
    if meta_path.is_file() and zip_path.is_file():
        meta = json.loads(meta_path.read_text("utf-8"))
        if meta.get("identity") == _jsonable(identity):
            with _quiet_torch():
                model = cls.load(zip_path, device="cpu")
            actions = _test_actions(lambda o: _sb3_predict(model, o), tests)
            sampled = _stochastic_actions(model, tests, seed)
            return {**meta, "actions": actions, "stochastic_actions": sampled, "loaded": True}
    if load_only or validation is None:
        raise ValueError(f"no saved {algorithm} policy of seed {seed} trained on these settings")
    rest = json.loads(json.dumps(hyper))
    n_envs = int(rest.pop("n_envs"))
    rest.pop("n_timesteps", None)
    rest.pop("env_kwargs", None)  # the family's arguments below, with the entry's reward
    rest.pop("vec_env_wrapper", None)  # make_vec_env below is that batched adapter already
    normalize = rest.pop("normalize", None)
    policy = rest.pop("policy")
    if "policy_kwargs" in rest:
        rest["policy_kwargs"] = sb3_kwargs(rest["policy_kwargs"])
    if algorithm == "sac":
        rest["buffer_size"] = min(int(rest.get("buffer_size", steps)), steps)
        rest["learning_starts"] = min(int(rest.get("learning_starts", 100)), steps)
    every = max(1, steps // settings.curve_points)
    curve: list[dict[str, float]] = []

    class Curve(BaseCallback):
        def __init__(self, start: float) -> None:
            super().__init__()
            self.start, self.next = start, every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += every
                point = validation.score(_sb3_predict(self.model, validation.observations))
                curve.append(
                    {
                        "evaluations": int(self.num_timesteps),
                        "wall_time_s": time.perf_counter() - self.start,
                        **point,
                    }
                )
            return True

    def make_venv() -> Any:
        venv = make_vec_env(
            ENV_ID, n_envs, seed=seed, reward=reward, **settings.env_kwargs(TRAIN_RANGES)
        )
        return VecNormalize(venv, **dict(normalize)) if normalize else venv

    _say(settings, f"train {algorithm} seed {seed}: {steps} steps …")
    with _quiet_torch():
        venv = make_venv()
        model = cls(policy, venv, seed=int(seed), device="cpu", verbose=0, **rest)
    signal = _checked_signal(model, make_venv, seed, int(rest.get("n_steps", 64)), algorithm)
    _say(settings, f"train {algorithm} seed {seed}: training signal {signal.summary()}")
    untrained = _test_actions(lambda o: _sb3_predict(model, o), tests)
    start = validation.score(_sb3_predict(model, validation.observations))
    curve.append({"evaluations": 0, "wall_time_s": 0.0, **start})
    wall, cpu = time.perf_counter(), time.process_time()
    with _quiet_torch():
        model.learn(total_timesteps=steps, callback=Curve(wall))
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    venv.close()
    meta = {
        "identity": _jsonable(identity),
        "evaluations": int(model.num_timesteps),
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "curve": curve,
        "untrained_actions": untrained,
        "signal": dataclasses.asdict(signal),
    }
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(zip_path) as tmp, _quiet_torch():
        model.save(tmp, exclude=["env"])
    atomic_write_text(meta_path, json.dumps(meta) + "\n")
    actions = _test_actions(lambda o: _sb3_predict(model, o), tests)
    sampled = _stochastic_actions(model, tests, seed)
    return {**meta, "actions": actions, "stochastic_actions": sampled, "loaded": False}


def _checked_signal(
    model: Any, make_venv: Callable[[], Any], seed: int, steps: int, algorithm: str
) -> Any:
    """One rollout of the untrained model's sampled actions on a twin of its training
    environment (every wrapper included): :class:`~mount_env.training_signal.SignalError`
    before any training when the rewards it would learn from are constant or clipped. Torch's
    generator is forked, so the check changes nothing of the training."""
    import torch

    from ..training_signal import check_signal

    with _quiet_torch(), torch.random.fork_rng():
        twin = make_venv()
        try:
            return check_signal(
                twin,
                steps,
                seed,
                lambda obs: model.predict(obs, deterministic=False)[0],
                what=f"{algorithm} on {ENV_ID}",
            )
        finally:
            twin.close()


def _test_actions(
    predict: Callable[[np.ndarray], np.ndarray], tests: Mapping[str, Sequence[Any]]
) -> dict[str, list[list[float]]]:
    return {
        split: np.asarray(predict(np.stack([h.observation for h in held])), dtype=float).tolist()
        for split, held in tests.items()
    }


def train_physics(
    settings: RLBaselineSettings,
    seed: int,
    validation: _Validation | None,
    tests: Mapping[str, Sequence[Any]],
    *,
    load_only: bool = False,
) -> dict[str, Any]:
    """Train (or load) the physics-gradient network (:mod:`.physics_policy`) at
    ``settings.physics_evaluations`` simulator calls; the same outputs as :func:`train_sb3`."""
    from . import physics_policy

    identity = {
        **settings.identity(),
        "algorithm": "physics",
        "evaluations": settings.physics_evaluations,
        "trainer": {
            "batch_engines": physics_policy.DEFAULT_BATCH_ENGINES,
            "lr": physics_policy.DEFAULT_LR,
            "lr_final": PHYSICS_LR_FINAL,
            "hidden": list(physics_policy.DEFAULT_HIDDEN),
        },
        "n_validation": settings.n_validation,
        "curve_points": settings.curve_points,
    }
    stem = _policy_files(settings.out, "physics", identity, seed)
    meta_path = stem.with_suffix(".json")
    if meta_path.is_file():
        meta = json.loads(meta_path.read_text("utf-8"))
        if meta.get("identity") == _jsonable(identity):
            trained = physics_policy.load(stem.with_name(stem.name + "-net"))
            return {**meta, "actions": _test_actions(trained.predict, tests), "loaded": True}
    if load_only or validation is None:
        raise ValueError(f"no saved physics policy of seed {seed} trained on these settings")
    _say(settings, f"train physics seed {seed}: {settings.physics_evaluations} evaluations …")
    curve: list[dict[str, float]] = []
    untrained: dict[str, Any] = {}
    every = max(1, settings.physics_evaluations // settings.curve_points)

    def checkpoint(evaluations: int, wall_s: float, predict: Callable) -> None:
        if evaluations == 0:
            untrained.update(_test_actions(predict, tests))
        if evaluations == 0 or evaluations >= (len(curve)) * every:
            point = validation.score(predict(validation.observations))
            curve.append({"evaluations": int(evaluations), "wall_time_s": wall_s, **point})

    trained = physics_policy.train_physics_policy(
        settings.env_kwargs(TRAIN_RANGES),
        evaluations=settings.physics_evaluations,
        seed=seed,
        lr_final=PHYSICS_LR_FINAL,
        callback=checkpoint,
    )
    physics_policy.save(trained, stem.with_name(stem.name + "-net"))
    meta = {
        "identity": _jsonable(identity),
        "evaluations": int(trained.evaluations),
        "wall_time_s": float(trained.wall_time_s),
        "cpu_time_s": float(trained.cpu_time_s),
        "curve": curve,
        "untrained_actions": untrained,
    }
    atomic_write_text(meta_path, json.dumps(meta) + "\n")
    return {**meta, "actions": _test_actions(trained.predict, tests), "loaded": False}


# --- references ----------------------------------------------------------------------------------


def _record_key(fields: Mapping[str, Any]) -> str:
    return _hash(_jsonable(fields))


def _check_record(record: Mapping[str, Any]) -> None:
    """The schema of a stored reference run or polish (ValueError with the reason): a line that
    fails it is set aside by the store and its work redone."""
    kind = record.get("kind")
    if kind not in ("run", "polish"):
        raise ValueError(f"kind must be 'run' or 'polish', got {kind!r}")
    if record.get("split") not in SPLITS or not _is_int(record.get("engine")):
        raise ValueError("a record needs its split and its engine's seed")
    if kind == "run":
        budgets = record.get("at_budgets")
        if (
            not isinstance(budgets, list)
            or not budgets
            or not isinstance(record.get("trace"), list)
        ):
            raise ValueError("a run needs at_budgets and its trace")
        if any(not isinstance(b, dict) or len(b.get("design", ())) == 0 for b in budgets):
            raise ValueError("every at_budgets entry needs its design")
    else:
        if not isinstance(record.get("feasible"), bool) or not isinstance(
            record.get("value"), int | float
        ):
            raise ValueError("a polish needs its value and feasibility")
        if not isinstance(record.get("design"), list) or not record["design"]:
            raise ValueError("a polish needs its design")


@contextmanager
def reference_store(out: Path) -> Iterator[RunStore]:
    """The experiment's store ``out/runs.jsonl`` (created), locked and checked writable."""
    if out.exists() and not out.is_dir():
        raise StoreError(f"out {out}: is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out / "runs.jsonl", validate=_check_record)
    with store.locked():
        store.check_writable()
        yield store


def references(
    settings: RLBaselineSettings, tests: Mapping[str, Sequence[Any]], store: RunStore
) -> tuple[dict[str, Any], int]:
    """Every reference run and polish of every test engine, by key: from the store if there,
    else run and appended (a crash loses nothing finished); and how many this call computed."""
    from ..problems.certify import polish
    from .amortized import run_baseline

    done = store.load()
    out: dict[str, Any] = {}
    held_all = [(split, h) for split, held in tests.items() for h in held]

    computed: list[str] = []

    def kept(fields: dict[str, Any], label: str, work: Callable[[], dict[str, Any]]) -> Any:
        key = _record_key(fields)
        if key not in done:
            _say(settings, label)
            done[key] = {"key": key, **fields, **work()}
            computed.append(key)
            store.append(done[key])
        out[key] = done[key]
        return done[key]

    for n, (split, h) in enumerate(held_all, start=1):
        where = f"[{n}/{len(held_all)}] {split} engine {h.seed}"
        cmaes = []
        for opt in REFERENCE_OPTIMIZERS:
            for s in settings.reference_seeds:
                fields = {
                    **settings.identity(),
                    "kind": "run",
                    "split": split,
                    "engine": h.seed,
                    "optimizer": opt,
                    "seed": s,
                    "budget": settings.reference_budget,
                }
                record = kept(
                    fields,
                    f"{where}: {opt} seed {s}",
                    lambda opt=opt, s=s, h=h: run_baseline(
                        h.problem,
                        opt,
                        s,
                        settings.reference_budget,
                        [1, settings.reference_budget],
                        {},
                    ),
                )
                if opt == "cmaes":
                    cmaes.append(record)
        best_cmaes = min((r["at_budgets"][-1] for r in cmaes), key=rank_key)
        starts = {
            "nominal": nominal_design(member_of(h)),
            "cmaes-best": np.asarray(best_cmaes["design"]),
        }
        for start, design in starts.items():
            fields = {
                **settings.identity(),
                "kind": "polish",
                "split": split,
                "engine": h.seed,
                "start": start,
                "start_design": np.asarray(design).tolist(),
                "rounds": settings.polish_rounds,
            }

            def polished(design: np.ndarray = design, h: Any = h) -> dict[str, Any]:
                t = time.perf_counter()
                x0 = h.problem.space.to_normalized(np.asarray(design)[None, :])[0]
                p = polish(h.problem, x0, rounds=settings.polish_rounds)
                return {
                    "design": list(p.design),
                    "value": p.value,
                    "feasible": p.feasible,
                    "message": p.message,
                    "wall_time_s": time.perf_counter() - t,
                }

            record = kept(fields, f"{where}: polish from {start}", polished)
            _say(
                settings,
                f"{where}: polish from {start} -> {record['value']:.4g} "
                f"({'feasible' if record['feasible'] else 'infeasible'})",
            )
    return out, len(computed)


# --- statistics ----------------------------------------------------------------------------------


def iqm_interval(
    scores: np.ndarray, *, seed: int = 0, reps: int = 2000, confidence: float = 0.95
) -> tuple[float, float, float]:
    """IQM of scores (runs, tasks) with its stratified percentile bootstrap interval: each task's
    runs resampled with replacement on their own (SciPy's ``bootstrap`` with one sample per
    task), the IQM (rliable's ``aggregate_iqm``, the 25 % trimmed mean) of the pooled resample.
    One run per task gives no interval: (iqm, iqm, iqm)."""
    from rliable import metrics
    from scipy.stats import bootstrap

    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or scores.size == 0 or not np.isfinite(scores).all():
        raise ValueError(f"scores must be a finite (runs, tasks) array, got shape {scores.shape}")
    point = float(metrics.aggregate_iqm(scores))
    if scores.shape[0] < 2:
        return point, point, point

    def statistic(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = np.concatenate(columns, axis=axis)
        return np.apply_along_axis(metrics.aggregate_iqm, axis, pooled)

    result = bootstrap(
        tuple(scores.T),
        statistic,
        n_resamples=reps,
        confidence_level=confidence,
        method="percentile",
        paired=False,
        vectorized=True,
        rng=np.random.default_rng(seed),
    )
    low, high = result.confidence_interval
    return point, float(low), float(high)


def performance_profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The share of (run, task) scores above each threshold τ (rliable's score distribution)."""
    scores = np.asarray(scores, dtype=float).reshape(-1)
    return np.array([(scores > t).mean() for t in np.asarray(taus, dtype=float)])


def break_even_evaluations(value: float, traces: Sequence[Sequence[Sequence[float]]]) -> float:
    """The median over CMA-ES runs of the first evaluation count at which the run's best
    feasible value so far is ≤ ``value`` (exact: the traces hold every improvement); ∞ for a
    run that never gets there, so a median of ∞ means "more than the runs' budget"."""
    firsts = []
    for trace in traces:
        first = next((int(e) for e, best in trace if best <= value), None)
        firsts.append(math.inf if first is None else float(first))
    return _lower_median(firsts)


def _lower_median(values: Sequence[float]) -> float:
    """The lower middle value (an element, so ∞ stays ∞ and no two are averaged)."""
    ordered = sorted(values)
    return float(ordered[(len(ordered) - 1) // 2])


# --- analysis -----------------------------------------------------------------------------------


def _action_dim(h: Any) -> int:
    return int(h.problem.dim if h.layout is None else h.layout.dim)


def _entry(h: Any, action: Sequence[float] | None = None, design: Any = None) -> dict[str, Any]:
    design = h.design_of(np.asarray(action)) if design is None else np.asarray(design)
    return evaluate_design(h.problem, design)


def analyse(
    settings: RLBaselineSettings,
    tests: Mapping[str, Sequence[Any]],
    refs: Mapping[str, Any],
    policies: Mapping[str, Mapping[int, Mapping[str, Any]]],
) -> dict[str, Any]:
    """Every row's per-(run, engine) entries, the references, the scores and the statistics."""
    results: dict[str, Any] = {"settings": settings.to_dict(), "splits": {}}
    for split, held in tests.items():
        rows: dict[str, list[list[dict[str, Any]]]] = {}
        # the box centre: action 0 of the family's layout is 0 in every member's entries
        rows["centre"] = [[_entry(h, action=np.zeros(_action_dim(h))) for h in held]]
        rows["nominal design"] = [[_entry(h, design=nominal_design(member_of(h))) for h in held]]
        by_engine: dict[tuple[int, str], list[Mapping[str, Any]]] = {}
        polished: dict[int, list[Mapping[str, Any]]] = {}
        for r in refs.values():
            if r["split"] != split:
                continue
            if r["kind"] == "run":
                by_engine.setdefault((r["engine"], r["optimizer"]), []).append(r)
            else:
                polished.setdefault(r["engine"], []).append(r)
        for opt in REFERENCE_OPTIMIZERS:
            for index, label in ((0, f"{opt} @1"), (-1, f"{opt} @{settings.reference_budget}")):
                runs = []
                for s in settings.reference_seeds:
                    row = []
                    for h in held:
                        rec = next(r for r in by_engine[(h.seed, opt)] if r["seed"] == s)
                        cell = rec["at_budgets"][index]
                        row.append({k: cell[k] for k in ("feasible", "value", "penalized")})
                        row[-1]["design"] = cell["design"]
                    runs.append(row)
                if opt == "random" or index == -1:
                    rows[label] = runs
        for name, per_seed in policies.items():
            seeds = sorted(per_seed)
            rows[f"{name} untrained"] = [
                [
                    _entry(h, action=a)
                    for h, a in zip(held, per_seed[s]["untrained_actions"][split], strict=True)
                ]
                for s in seeds
            ]
            rows[name] = [
                [
                    _entry(h, action=a)
                    for h, a in zip(held, per_seed[s]["actions"][split], strict=True)
                ]
                for s in seeds
            ]
            if all("stochastic_actions" in per_seed[s] for s in seeds):
                # one run per (seed, sample): the actions the learner was rewarded for
                rows[stochastic_row(name)] = [
                    [_entry(h, action=a) for h, a in zip(held, draw, strict=True)]
                    for s in seeds
                    for draw in per_seed[s]["stochastic_actions"][split]
                ]
        # the reference: the best feasible value any row or polish found on the engine
        reference, source = [], []
        for j, h in enumerate(held):
            cands = [(run[j], label) for label, runs in rows.items() for run in runs]
            cands += [
                (
                    {"feasible": p["feasible"], "value": p["value"], "penalized": p["value"]},
                    f"polish of {p['start']}",
                )
                for p in polished.get(h.seed, [])
            ]
            feasible = [(c["value"], label) for c, label in cands if c["feasible"]]
            if not feasible:
                raise ValueError(f"no feasible design on {split} engine {h.seed}")
            value, label = min(feasible)
            reference.append(value)
            source.append(label)
        traces = [[r["trace"] for r in by_engine[(h.seed, "cmaes")]] for h in held]
        table = {}
        for label, runs in rows.items():
            scores = np.array(
                [[reference[j] / c["penalized"] for j, c in enumerate(run)] for run in runs]
            )
            gaps = np.array(
                [
                    [
                        c["value"] / reference[j] - 1.0 if c["feasible"] else math.inf
                        for j, c in enumerate(run)
                    ]
                    for run in runs
                ]
            )
            feasible = np.array([[c["feasible"] for c in run] for run in runs])
            iqm, low, high = iqm_interval(scores)
            stats: dict[str, Any] = {
                "runs": len(runs),
                "iqm": iqm,
                "ci": [low, high],
                "median_gap": float(np.median(gaps)),
                "feasible_share": float(feasible.mean()),
                "scores": scores.tolist(),
                "entries": runs,
            }
            if label in policies:
                per_run = []
                for i, run in enumerate(runs):
                    evens = [
                        break_even_evaluations(c["value"], traces[j]) if c["feasible"] else math.nan
                        for j, c in enumerate(run)
                    ]
                    all_feasible = bool(feasible[i].all())
                    median = _lower_median(evens) if all_feasible else math.nan
                    per_run.append(
                        {"break_even": evens, "median": median, "all_feasible": all_feasible}
                    )
                stats["break_even"] = per_run
            table[label] = stats
        results["splits"][split] = {
            "engines": [h.seed for h in held],
            "reference": reference,
            "reference_source": source,
            "rows": table,
        }
    results["policies"] = {
        name: {
            str(s): {k: v for k, v in meta.items() if not k.endswith("actions")}
            for s, meta in per_seed.items()
        }
        for name, per_seed in policies.items()
    }
    return results


def stochastic_row(name: str) -> str:
    """The row of a learner's sampled actions (:data:`STOCHASTIC_SAMPLES` per seed and engine)."""
    return f"{name} (sampled)"


# --- report -----------------------------------------------------------------------------------


BASELINE_ROWS = ("centre", "nominal design", "random @1")


def _pct(x: float) -> str:
    if math.isinf(x):
        return "∞"
    return f"{100 * x:.1f} %"


def _evals(x: float, budget: int) -> str:
    if math.isnan(x):
        return "—"
    return f"> {budget}" if math.isinf(x) else f"{x:.0f}"


def _amortisation(train: int, even: float, budget: int) -> str:
    """Training evaluations / (break-even − 1) engines: a bound when break-even is one."""
    if math.isnan(even):
        return "no claim (infeasible designs)"
    if math.isinf(even):
        return f"< {train / (budget - 1):.1f} engines"
    if even <= 1:
        return "never (CMA-ES matches it at once)"
    return f"{train / (even - 1):.1f} engines"


def write_report(settings: RLBaselineSettings, results: Mapping[str, Any]) -> str:
    from .physics_policy import DEFAULT_LR

    budget = settings.reference_budget
    lines = [
        "# RL against its baselines on engines whose optimum moves",
        "",
        f"- family `{settings.family}`: "
        + ", ".join(f"`{m}`" for m in FAMILIES[settings.family])
        + (
            " (mixed layouts: each engine draws a member)"
            if len(FAMILIES[settings.family]) > 1
            else ""
        )
        + f" on `{ENV_ID}`; training and `id` ranges "
        + _ranges_text(TRAIN_RANGES)
        + "; `ood` ranges "
        + _ranges_text(OOD_RANGES),
        f"- test engines: {settings.n_test} per split (`id`: reset seeds {SPLITS['id'][1]}…, "
        f"`ood`: {SPLITS['ood'][1]}…); validation engines {settings.n_validation} (seeds "
        f"{VALIDATION_SEED_BASE}…); training seeds {list(settings.train_seeds)}",
        "- reference per engine: the best feasible value of CMA-ES "
        f"({len(settings.reference_seeds)} seeds × {budget} evaluations), the exact-gradient "
        "polish of the best CMA-ES end and of the nominal design, and every design of this table",
        "- score q = reference / penalised value (1 = the reference); IQM over runs × engines, "
        "[95 % stratified bootstrap interval]; gap = value / reference − 1 (∞ if infeasible)",
        "- this run: {reference_records_computed} reference runs and polishes computed, "
        "{reference_records_read} read from `runs.jsonl`; {policies_trained} policies trained, "
        "{policies_read} read from `policies/` (made with the same identity)".format(
            **results.get("made", {})
        )
        if "made" in results
        else "",
        "- break-even per run: the median over the split's engines of the CMA-ES evaluations "
        f"that match the run's design (the median of the {len(settings.reference_seeds)} CMA-ES "
        "runs per engine), `—` for a "
        "run with an infeasible design; amortisation is claimed only when every break-even of "
        "every run is known",
        "- PPO and SAC: the shipped rl-zoo3 hyperparameters "
        f"(`mount_env/hyperparams/*.yml`, steps {dict(settings.train_steps)}); "
        + _sb3_training_text(results)
        + "; physics: a network trained through the physics gradient, "
        f"{settings.physics_evaluations} simulator calls, Adam with its rate decaying from "
        f"{DEFAULT_LR:g} to {PHYSICS_LR_FINAL:g} on a cosine",
        "",
    ]
    for split, data in results["splits"].items():
        rows = data["rows"]
        fixed = rows["nominal design"]["median_gap"]
        lines += [
            f"## Split `{split}`",
            "",
            f"**Fixed-design gap** (the nominal design's median gap to the references): "
            f"{_pct(fixed)}.",
            "",
        ]
        table = []
        for label, s in rows.items():
            ci = "" if s["runs"] < 2 else f" [{s['ci'][0]:.3f}, {s['ci'][1]:.3f}]"
            row = [
                label,
                str(s["runs"]),
                f"{s['iqm']:.3f}{ci}",
                _pct(s["median_gap"]),
                f"{100 * s['feasible_share']:.0f} %",
            ]
            if "break_even" in s:
                medians = [r["median"] for r in s["break_even"]]
                shown = sorted(medians, key=lambda x: (math.isnan(x), x))
                even = _lower_median(medians) if not any(map(math.isnan, medians)) else math.nan
                name = label
                train = results["policies"][name]
                evaluations = int(np.median([m["evaluations"] for m in train.values()]))
                row += [
                    ", ".join(_evals(x, budget) for x in shown),
                    _amortisation(evaluations, even, budget),
                ]
            else:
                row += ["", ""]
            table.append(row)
        lines.append(
            simple_markdown_table(
                [
                    "design",
                    "runs",
                    "IQM of q [95 % CI]",
                    "median gap",
                    "feasible",
                    "break-even per run",
                    "amortises after",
                ],
                table,
            ).rstrip("\n")
        )
        best = best_baseline(rows, list(results["policies"]))
        lines += ["", f"Best one-evaluation baseline: **{best}** (IQM {rows[best]['iqm']:.3f})."]
        for name in results["policies"]:
            s = rows[name]
            low, high = s["ci"]
            verdict = _verdict(s, rows[best])
            lines.append(
                f"- {name}: IQM {s['iqm']:.3f} [{low:.3f}, {high:.3f}] {verdict}"
                f"{_feasibility_caveat(s, rows[best])}."
            )
        lines.append("")
    lines += ["## Training cost, and the learning curves at equal cost", ""]
    cost = []
    for name, per_seed in results["policies"].items():
        walls = [m["wall_time_s"] for m in per_seed.values()]
        cpus = [m["cpu_time_s"] for m in per_seed.values()]
        evals = [m["evaluations"] for m in per_seed.values()]
        cost.append(
            [
                name,
                str(len(walls)),
                f"{int(np.median(evals))}",
                f"{np.median(walls):.0f} s",
                f"{np.median(cpus):.0f} s",
            ]
        )
    lines.append(
        simple_markdown_table(
            ["policy", "seeds", "simulator calls", "wall time (median)", "CPU time (median)"], cost
        ).rstrip("\n")
    )
    lines += ["", *_equal_cost(results["policies"])]
    lines += [
        "",
        "![learning curves](learning_curves.png)",
        "",
        "![performance profiles](profiles.png)",
        "",
    ]
    return "\n".join(lines) + "\n"


def _sb3_training_text(results: Mapping[str, Any]) -> str:
    """How the SB3 learners were trained, read from their stored identities: the reward, the
    reward normalisation and the training signal that :func:`_checked_signal` measured."""
    parts = []
    for name, per_seed in results["policies"].items():
        if name == "physics" or not per_seed:
            continue
        metas = list(per_seed.values())
        identity = metas[0]["identity"]
        normalize = identity["hyperparameters"].get("normalize") or {}
        scaled = "VecNormalize rewards" if normalize.get("norm_reward") else "raw rewards"
        text = f'{name} on `reward="{identity["reward"]}"` ({scaled})'
        signals = [m["signal"] for m in metas if "signal" in m]
        if len(signals) == len(metas):
            std = min(s["std"] for s in signals)
            clipped = max(s["clipped_share"] for s in signals)
            text += (
                f", its first rollout's rewards std ≥ {std:.3g} and {100 * clipped:.0f} % "
                "clipped over the seeds"
            )
        parts.append(text)
    return (
        "; ".join(parts)
        + "; a learner's row scores its deterministic action (SB3's `predict(deterministic="
        f"True)`), its `(sampled)` row {STOCHASTIC_SAMPLES} sampled actions per seed and engine"
    )


def best_baseline(rows: Mapping[str, Mapping[str, Any]], policies: Sequence[str]) -> str:
    """The one-evaluation baseline row (centre, nominal design, random @1, an untrained policy)
    with the highest IQM: what a learned policy's claim is stated against."""
    names = BASELINE_ROWS + tuple(f"{p} untrained" for p in policies)
    return max((k for k in names if k in rows), key=lambda k: rows[k]["iqm"])


def _feasibility_caveat(row: Mapping[str, Any], baseline: Mapping[str, Any]) -> str:
    """What the score hides when a row is ahead on it: its infeasible designs (q counts one by
    its penalised value, so a slightly infeasible design scores about as well as a feasible one
    of that value)."""
    share, other = row["feasible_share"], baseline["feasible_share"]
    if _side(row, baseline) != "above" or share >= other:
        return ""
    return (
        f", but only {100 * share:.0f} % of its designs are feasible (the baseline's "
        f"{100 * other:.0f} %), so it is no design one could use in its place"
    )


VERDICTS = {
    "above": "beats it (interval above)",
    "below": "is beaten by it (interval below)",
    "overlapping": "is not distinguishable from it (intervals overlap)",
}
"""A row's interval against the best baseline's, and how a report says it."""


def _side(row: Mapping[str, Any], baseline: Mapping[str, Any]) -> str:
    low, high = row["ci"]
    if low > baseline["ci"][1]:
        return "above"
    if high < baseline["ci"][0]:
        return "below"
    return "overlapping"


def _verdict(row: Mapping[str, Any], baseline: Mapping[str, Any]) -> str:
    return VERDICTS[_side(row, baseline)]


def _position(verdict: str) -> str:
    """The side a stored verdict (a value of :data:`VERDICTS`) names."""
    return next(side for side, text in VERDICTS.items() if text == verdict)


def curve_at(curve: Sequence[Mapping[str, float]], key: str, x: float) -> Mapping[str, float]:
    """The learning curve's last point with ``key`` (evaluations or wall_time_s) at most x: what
    the training had reached by then (its start if nothing)."""
    reached = [p for p in curve if p[key] <= x]
    return reached[-1] if reached else curve[0]


def _equal_cost(policies: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[str]:
    """The validation engines' geometric-mean penalised value of each policy at the simulator
    calls and at the wall time of the cheapest training (median over seeds)."""
    calls = min(int(np.median([m["evaluations"] for m in p.values()])) for p in policies.values())
    wall = min(float(np.median([m["wall_time_s"] for m in p.values()])) for p in policies.values())
    rows = []
    for name, per_seed in policies.items():
        at_calls = [curve_at(m["curve"], "evaluations", calls) for m in per_seed.values()]
        at_wall = [curve_at(m["curve"], "wall_time_s", wall) for m in per_seed.values()]
        rows.append(
            [
                name,
                f"{np.median([p['geomean_penalized'] for p in at_calls]):.4g} "
                f"({100 * np.median([p['feasible_share'] for p in at_calls]):.0f} %)",
                f"{np.median([p['geomean_penalized'] for p in at_wall]):.4g} "
                f"({100 * np.median([p['feasible_share'] for p in at_wall]):.0f} %)",
            ]
        )
    head = [
        "policy",
        f"after {calls} simulator calls",
        f"after {wall:.0f} s of training",
    ]
    return [
        "Validation engines' geometric-mean penalised value (feasible share), median over "
        "seeds, at the last learning-curve point within the cheapest training's simulator calls "
        "and wall time (the curves have "
        "a point every tenth of a training, so a point may lie up to that much before). The "
        "trainings shared the machine's two cores with each other, so wall times are longer "
        "than the CPU times and vary with the load; the simulator calls are exact:",
        "",
        simple_markdown_table(head, rows).rstrip("\n"),
    ]


def _ranges_text(r: EngineRanges) -> str:
    return ", ".join(
        f"{n} {lo:g}–{hi:g}"
        for n in EngineRanges.names()
        for lo, hi in [getattr(r, n)]
        if lo != hi or n == "speed"
    )


def _figures(n: int) -> tuple[Any, list[Any]]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(5.5 * n, 4.2), dpi=110, layout="constrained")
    FigureCanvasAgg(figure)
    return figure, [figure.add_subplot(1, n, i + 1) for i in range(n)]


def plot(settings: RLBaselineSettings, results: Mapping[str, Any]) -> None:
    """learning_curves.png (validation geometric-mean penalised value against simulator calls and
    wall time, median and min–max band over seeds) and profiles.png (performance profiles)."""
    fig, axes = _figures(2)
    for name, per_seed in results["policies"].items():
        curves = [m["curve"] for m in per_seed.values()]
        n = min(len(c) for c in curves)
        for ax, key in zip(axes, ("evaluations", "wall_time_s"), strict=True):
            x = np.median([[p[key] for p in c[:n]] for c in curves], axis=0)
            y = np.array([[p["geomean_penalized"] for p in c[:n]] for c in curves])
            (line,) = ax.plot(x, np.median(y, axis=0), label=name)
            ax.fill_between(x, y.min(axis=0), y.max(axis=0), alpha=0.2, color=line.get_color())
    for ax, label in zip(axes, ("simulator calls", "wall time (s)"), strict=True):
        ax.set_xlabel(label)
        ax.set_yscale("log")
        ax.set_ylabel("validation geometric-mean penalised value")
        ax.legend()
    save_figure(fig, settings.out / "learning_curves.png")
    taus = np.linspace(0.0, 1.05, 106)
    fig, axes = _figures(len(results["splits"]))
    for ax, (split, data) in zip(axes, results["splits"].items(), strict=True):
        for label, s in data["rows"].items():
            if label.endswith(f"@{settings.reference_budget}"):
                continue
            ax.plot(taus, performance_profile(np.array(s["scores"]), taus), label=label)
        ax.set_title(f"split {split}")
        ax.set_xlabel("score τ (reference / penalised value)")
        ax.set_ylabel("share of runs × engines with q > τ")
    axes[-1].legend(fontsize=7)
    save_figure(fig, settings.out / "profiles.png")


# --- the experiment ------------------------------------------------------------------------------


def run(settings: RLBaselineSettings) -> dict[str, Any]:
    """Train (or load) every policy, run (or read) the references, analyse and report."""
    with reference_store(settings.out) as store:
        tests = {
            split: engines(ranges, [base + i for i in range(settings.n_test)], settings.family)
            for split, (ranges, base) in SPLITS.items()
        }
        validation = _Validation(
            engines(
                TRAIN_RANGES,
                [VALIDATION_SEED_BASE + i for i in range(settings.n_validation)],
                settings.family,
            )
        )
        refs, computed = references(settings, tests, store)
        policies: dict[str, dict[int, Mapping[str, Any]]] = {}
        for algorithm in settings.algorithms:
            policies[algorithm] = {
                s: train_sb3(settings, algorithm, s, validation, tests)
                for s in settings.train_seeds
            }
        if settings.physics_evaluations:
            policies["physics"] = {
                s: train_physics(settings, s, validation, tests) for s in settings.train_seeds
            }
        results = analyse(settings, tests, refs, policies)
        trained = sum(not m["loaded"] for per in policies.values() for m in per.values())
        results["made"] = {
            "reference_records_computed": computed,
            "reference_records_read": len(refs) - computed,
            "policies_trained": trained,
            "policies_read": sum(len(per) for per in policies.values()) - trained,
        }
        results["table"] = write_report(settings, results)
        plot(settings, results)
        write_results(settings.out, results["table"], results)
    return results


def parse_args(argv: list[str] | None = None) -> RLBaselineSettings:
    """The settings of ``experiments/rl_baselines.py`` (ValueError naming the flag)."""
    default = RLBaselineSettings()
    parser = argparse.ArgumentParser(
        prog="experiments/rl_baselines.py",
        formatter_class=HelpFormatter,
        description="Train PPO, SAC and a physics-gradient network over a wide engine family "
        "and state them against the centre, the nominal design, random search and the untrained "
        "policy, on in- and out-of-distribution test engines.",
    )
    parser.add_argument(
        "--family",
        default=default.family,
        help=f"the engine family: {', '.join(FAMILIES)} (cars: the inline four, the inline "
        "three and the V6 mixed, one layout)",
    )
    parser.add_argument(
        "--algorithms",
        default=",".join(default.algorithms),
        help="comma-separated SB3 algorithms to train with the shipped rl-zoo3 files (ppo, sac)",
    )
    parser.add_argument(
        "--train-steps",
        default=",".join(f"{k}={v}" for k, v in default.train_steps.items()),
        help="environment steps per algorithm (default: the zoo files' n_timesteps, "
        "ppo=100000,sac=15000)",
    )
    parser.add_argument(
        "--physics-evaluations",
        type=int,
        default=default.physics_evaluations,
        help="simulator calls of the physics-gradient network (0: none)",
    )
    parser.add_argument(
        "--train-seeds",
        default=",".join(map(str, default.train_seeds)),
        help="comma-separated training seeds, one policy per algorithm and seed",
    )
    parser.add_argument("--n-test", type=int, default=default.n_test, help="engines per test split")
    parser.add_argument(
        "--n-validation",
        type=int,
        default=default.n_validation,
        help="validation engines (training ranges) that score the learning curves",
    )
    parser.add_argument(
        "--curve-points",
        type=int,
        default=default.curve_points,
        help="learning-curve points per training (besides the untrained start)",
    )
    parser.add_argument(
        "--reference-budget",
        type=int,
        default=default.reference_budget,
        help="evaluations of each per-engine CMA-ES and random-search reference run",
    )
    parser.add_argument(
        "--reference-seeds",
        default=",".join(map(str, default.reference_seeds)),
        help="comma-separated seeds of the reference runs",
    )
    parser.add_argument(
        "--polish-rounds",
        type=int,
        default=default.polish_rounds,
        help="trust-region rounds of each exact-gradient polish (0: none)",
    )
    parser.add_argument(
        "--out",
        default=None,
        help="output folder (default out/rl-baselines-FAMILY, which git ignores; committed "
        "results such as results/amortized need --update)",
    )
    add_update_flag(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    parser.add_argument(
        "--table",
        metavar="DIR,DIR",
        help="no training and no search: gather the family studies in these folders (e.g. "
        "results/amortized,results/amortized-cars) into the RL baseline table in OUT (default "
        f"{TABLE_OUT}); takes only --out and --update",
    )
    parser.add_argument(
        "--verify",
        action="store_true",
        help="no training and no search: re-evaluate every design of OUT/results.json, "
        "re-predict the committed networks' designs and recompute the references and IQMs; "
        "exit 0 when all agree, 1 with the differences listed. Takes only --out",
    )
    args = parser.parse_args(argv)

    out = resolve_out(args.out, family_out(str(args.family)), args.update)
    try:
        return _settings_of_flags(args, out)
    except ValueError as error:  # name the flag, not the field
        text = str(error)
        for f in dataclasses.fields(RLBaselineSettings):
            text = re.sub(rf"^{f.name}\b", "--" + f.name.replace("_", "-"), text)
        raise ValueError(text) from None


def _settings_of_flags(args: argparse.Namespace, out: Path) -> RLBaselineSettings:
    return RLBaselineSettings(
        family=args.family,
        algorithms=csv_names(args.algorithms),
        train_steps=parse_mapping(args.train_steps, "--train-steps"),
        physics_evaluations=args.physics_evaluations,
        train_seeds=parse_ints(args.train_seeds, "--train-seeds"),
        n_test=args.n_test,
        n_validation=args.n_validation,
        curve_points=args.curve_points,
        reference_budget=args.reference_budget,
        reference_seeds=parse_ints(args.reference_seeds, "--reference-seeds"),
        polish_rounds=args.polish_rounds,
        out=out,
        progress=not args.no_progress,
    )


# --- --table: the RL baseline table over families -----------------------------------------------


def _num(value: Any) -> float:
    """A number of results.json: "inf" is ∞ and null (a NaN: no break-even) is NaN."""
    if value is None:
        return math.nan
    return _inf(value)


def _ci_text(row: Mapping[str, Any]) -> str:
    if row["runs"] < 2:
        return f"{row['iqm']:.3f}"
    return f"{row['iqm']:.3f} [{row['ci'][0]:.3f}, {row['ci'][1]:.3f}]"


def _link(target: Path, out: Path | None) -> str:
    import os

    return str(target) if out is None else os.path.relpath(target.resolve(), out.resolve())


def family_table(folders: Sequence[Path], out: Path | None = None) -> tuple[str, dict[str, Any]]:
    """The RL baseline table of the family studies in ``folders`` (each a results.json of this
    experiment): per family and split the fixed-design gap, the best one-evaluation baseline,
    each learner's IQM [95 % interval] and verdict against that baseline, its feasible share
    and break-even, and per-engine CMA-ES at the reference budget. Numbers are copied, not
    recomputed (``--verify`` on each folder re-checks them); links are relative to ``out``.
    ValueError for a folder that is not one of this experiment's results."""
    records: list[dict[str, Any]] = []
    sources: list[dict[str, Any]] = []
    for folder in folders:
        path = Path(folder) / "results.json"
        if not path.is_file():
            raise ValueError(f"--table: no results.json in {folder}")
        data = json.loads(path.read_text("utf-8"))
        if not isinstance(data.get("splits"), dict) or "policies" not in data:
            raise ValueError(f"--table: {path} is not a result of experiments/rl_baselines.py")
        settings = data["settings"]
        family = settings.get("family", PROBLEM)
        budget = int(settings["reference_budget"])
        prov = data.get("provenance", {})
        sources.append(
            {
                "folder": str(folder),
                "family": family,
                "commit": prov.get("commit"),
                "command": prov.get("command"),
            }
        )
        learners = list(data["policies"])
        for split, d in data["splits"].items():
            rows = d["rows"]
            best = best_baseline(rows, learners)
            record: dict[str, Any] = {
                "family": family,
                "members": list(FAMILIES.get(family, (family,))),
                "split": split,
                "engines": len(d["engines"]),
                "fixed_design_gap": _num(rows["nominal design"]["median_gap"]),
                "best_baseline": best,
                "best_baseline_iqm": rows[best]["iqm"],
                "best_baseline_feasible": rows[best]["feasible_share"],
                "cmaes": {
                    "budget": budget,
                    "iqm": rows[f"cmaes @{budget}"]["iqm"],
                    "ci": rows[f"cmaes @{budget}"]["ci"],
                },
                "learners": {},
            }
            for name in learners:
                row = rows[name]
                medians = [_num(r["median"]) for r in row["break_even"]]
                even = math.nan if any(map(math.isnan, medians)) else _lower_median(medians)
                record["learners"][name] = {
                    "runs": row["runs"],
                    "iqm": row["iqm"],
                    "ci": row["ci"],
                    "feasible_share": row["feasible_share"],
                    "median_gap": _num(row["median_gap"]),
                    "break_even": even,
                    "verdict": _verdict(row, rows[best]),
                }
                sampled = rows.get(stochastic_row(name))
                if sampled is not None:
                    record["learners"][name]["sampled"] = {
                        "runs": sampled["runs"],
                        "iqm": sampled["iqm"],
                        "ci": sampled["ci"],
                        "feasible_share": sampled["feasible_share"],
                    }
            records.append(record)
    if not records:
        raise ValueError("--table: give at least one folder")
    learners = sorted(
        {n for r in records for n in r["learners"]}, key=lambda n: (n == "physics", n)
    )
    head = ["family", "split", "fixed-design gap", "best baseline: IQM of q"]
    head += [f"{n}: IQM of q [95 % CI]" for n in learners] + ["CMA-ES per engine"]
    table = []
    for r in records:
        row = [
            f"`{r['family']}`",
            f"`{r['split']}`",
            _pct(r["fixed_design_gap"]),
            f"{r['best_baseline']}: {r['best_baseline_iqm']:.3f}",
        ]
        for n in learners:
            x = r["learners"].get(n)
            row.append("" if x is None else _ci_text(x))
        row.append(f"@{r['cmaes']['budget']}: {r['cmaes']['iqm']:.3f}")
        table.append(row)
    detail = []
    for r in records:
        for n in learners:
            x = r["learners"].get(n)
            if x is None:
                continue
            detail.append(
                [
                    f"`{r['family']}`",
                    f"`{r['split']}`",
                    n,
                    str(x["runs"]),
                    f"{100 * x['feasible_share']:.0f} %",
                    _pct(x["median_gap"]),
                    _evals(x["break_even"], r["cmaes"]["budget"]),
                    f"interval {_position(x['verdict'])} {r['best_baseline']}'s",
                    (
                        f"{_ci_text(x['sampled'])} ({100 * x['sampled']['feasible_share']:.0f} %)"
                        if "sampled" in x
                        else "—"
                    ),
                ]
            )
    beaten = [
        f"{n} on `{r['family']}`/`{r['split']}` (IQM {x['iqm']:.3f} [{x['ci'][0]:.3f}, "
        f"{x['ci'][1]:.3f}] against the {r['best_baseline']}'s {r['best_baseline_iqm']:.3f}; "
        f"{100 * x['feasible_share']:.0f} % of its designs feasible, against "
        f"{100 * r['best_baseline_feasible']:.0f} %)"
        for r in records
        for n, x in r["learners"].items()
        if _position(x["verdict"]) == "above"
    ]
    lines = [
        "# The RL baseline table",
        "",
        "Each family study (a folder below, made by `experiments/rl_baselines.py --family …`) "
        "trains PPO and SAC (the shipped rl-zoo3 files, each on the reward its entry names) "
        "and a network through the physics gradient, five seeds each, and scores every design "
        "on held-out engines by q = reference / penalised value (1 = the engine's strong "
        "reference: long CMA-ES and exact-gradient polishes). IQM over runs × engines with 95 % "
        "stratified bootstrap intervals. The best baseline is the best of the one-evaluation "
        "designs: the box centre, the nominal best-known design applied unchanged, random "
        "search's first evaluation and each untrained network. The fixed-design gap (the "
        "nominal design's median gap) is how much room amortisation has.",
        "",
        simple_markdown_table(head, table).rstrip("\n"),
        "",
        "Per learner: the share of feasible designs, the median gap to the references, the "
        "median break-even (per-engine CMA-ES evaluations that match the design; `> B` a bound, "
        "`—` when some design is infeasible, so no amortisation is claimed), the verdict "
        "against the best baseline (intervals apart or overlapping), all of the deterministic "
        "action (the network's mean, which the table above scores), and the score of "
        f"{STOCHASTIC_SAMPLES} sampled actions per seed and engine (the actions PPO and SAC are "
        "rewarded for in training):",
        "",
        simple_markdown_table(
            [
                "family",
                "split",
                "learner",
                "seeds",
                "feasible",
                "median gap",
                "break-even",
                "against the best baseline",
                "sampled actions: IQM of q [95 % CI] (feasible)",
            ],
            detail,
        ).rstrip("\n"),
        "",
        "**What is learned that no baseline reaches** (an interval above the best baseline's): "
        + (
            "; ".join(beaten)
            + "."
            + (
                " A win with fewer feasible designs than the baseline's is one on the score "
                "only: q counts an infeasible design by its penalised value, so a slightly "
                "infeasible design can score well, and a network whose designs are not all "
                "feasible cannot stand in for a fixed design that is feasible on every engine."
                if any(
                    _position(x["verdict"]) == "above"
                    and x["feasible_share"] < r["best_baseline_feasible"]
                    for r in records
                    for x in r["learners"].values()
                )
                else ""
            )
            if beaten
            else "nothing. No learner's interval lies above the best one-evaluation baseline's on "
            "any family or split."
        ),
        "",
        "Sources:",
        "",
        *[
            f"- [`{x['folder']}`]({_link(Path(x['folder']) / 'results.md', out)}) "
            f"(family `{x['family']}`): `{x['command']}` at commit `{x['commit']}`"
            for x in sources
        ],
        "",
    ]
    return "\n".join(lines) + "\n", {"families": records, "sources": sources}


def table_main(args: Sequence[str]) -> int:
    """``--table DIR,DIR [--out OUT] [--update]``: write the RL baseline table of those family
    studies to OUT/results.md and OUT/results.json, with provenance; exit 2 on bad input."""
    from .jobs import invoked_as

    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> None:  # type: ignore[override]
            raise ValueError(f"--table takes only --out and --update: {message}")

    parser = Parser(prog="experiments/rl_baselines.py --table", add_help=False)
    parser.add_argument("--table", required=True, help="comma-separated family-study folders")
    parser.add_argument("--out", default=None)
    parser.add_argument("--no-progress", action="store_true", help="accepted; nothing to show")
    add_update_flag(parser)
    try:
        ns = parser.parse_args(list(args))
        out = resolve_out(ns.out, TABLE_OUT, ns.update)
        folders = [Path(f) for f in csv_names(ns.table)]
        with invoked_as("experiments/rl_baselines.py", list(args)):
            text, data = family_table(folders, out)
            out.mkdir(parents=True, exist_ok=True)
            write_results(out, text, data)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(text, end="")
    return 0


# --- --verify -----------------------------------------------------------------------------------


VALUE_RTOL = 1e-9
"""A stored design re-evaluates to its value within this (the model is deterministic; the
tolerance covers another CPU's last bits)."""
POLICY_RTOL = 1e-4
"""A committed network's design re-predicted here evaluates to the stored value within this:
float32 networks may differ in their last bits across CPUs and BLAS builds."""


def _settings_from(folder: Path, stored: Mapping[str, Any]) -> RLBaselineSettings:
    names = {f.name for f in dataclasses.fields(RLBaselineSettings)} - {"out", "progress"}
    fields = {k: v for k, v in stored.items() if k in names}
    for key in ("algorithms", "train_seeds", "reference_seeds"):
        fields[key] = tuple(fields[key])
    settings = RLBaselineSettings(**fields, out=folder, progress=False)
    if settings.identity() != {k: stored.get(k) for k in settings.identity()}:
        raise ValueError(
            f"{folder}/results.json was made with other ranges, problem or version than this "
            "code's; verify it with the code of its commit"
        )
    return settings


def _inf(value: Any) -> float:
    return math.inf if value == "inf" else float(value)


def verify(folder: Path) -> tuple[bool, str]:
    """Re-check a committed result without training or searching: every stored design
    re-evaluates to its value (:data:`VALUE_RTOL`) and feasibility; every trained network of
    ``policies/`` re-predicts designs that evaluate to the stored ones (:data:`POLICY_RTOL`);
    each engine's reference is the best feasible value among the table's designs and the stored
    polishes; and the scores, IQMs and intervals follow from the stored values."""
    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ValueError(f"--verify: no results.json in {folder}")
    data = json.loads(path.read_text("utf-8"))
    settings = _settings_from(Path(folder), data["settings"])
    tests = {
        split: engines(ranges, [base + i for i in range(settings.n_test)], settings.family)
        for split, (ranges, base) in SPLITS.items()
    }
    # read only: a verify must not change a committed folder, so a line a run would set aside
    # (torn, not JSON, failing _check_record) is a difference here
    store = RunStore(Path(folder) / "runs.jsonl", validate=_check_record)
    stored_records, bad = store.read()
    polishes = [r for r in stored_records.values() if r["kind"] == "polish"]
    problems = [f"{store.path.name} line {number}: {reason}" for number, reason in bad]
    if not store.path.is_file():
        problems.append(f"{store.path}: missing (the references' runs and polishes)")
    checks = len(problems)
    # the bootstrap resamples with a fixed seed: the same bits on the versions that made it; on
    # others (numpy's generator or SciPy's bootstrap changed) its Monte-Carlo error, about 0.005
    # at 2000 resamples of these scores, is what the interval may move by
    same = data.get("provenance", {}).get("versions") == provenance.package_versions()
    ci_atol = 0.0 if same else 0.02

    def check(ok: bool, what: str) -> None:
        nonlocal checks
        checks += 1
        if not ok:
            problems.append(what)

    for split, d in data["splits"].items():
        held = tests[split]
        check([h.seed for h in held] == d["engines"], f"{split}: the engines' seeds")
        for label, row in d["rows"].items():
            for i, run in enumerate(row["entries"]):
                for h, entry in zip(held, run, strict=True):
                    again = evaluate_design(h.problem, np.asarray(entry["design"]))
                    check(
                        again["feasible"] == entry["feasible"]
                        and math.isclose(again["value"], entry["value"], rel_tol=VALUE_RTOL),
                        f"{split} {label} run {i} engine {h.seed}: stored {entry['value']!r}, "
                        f"re-evaluated {again['value']!r}",
                    )
            scores = np.array(
                [
                    [ref / e["penalized"] for ref, e in zip(d["reference"], run, strict=True)]
                    for run in row["entries"]
                ]
            )
            iqm, low, high = iqm_interval(scores)
            check(
                math.isclose(iqm, row["iqm"], rel_tol=1e-9)
                and np.allclose([low, high], row["ci"], rtol=1e-9, atol=ci_atol),
                f"{split} {label}: IQM {row['iqm']!r} and interval {row['ci']!r} from the stored "
                f"values (recomputed {iqm!r}, [{low!r}, {high!r}])",
            )
        for j, h in enumerate(held):
            found = [
                run[j]["value"]
                for row in d["rows"].values()
                for run in row["entries"]
                if run[j]["feasible"]
            ]
            found += [
                p["value"]
                for p in polishes
                if p["split"] == split and p["engine"] == h.seed and p["feasible"]
            ]
            check(
                bool(found) and math.isclose(min(found), d["reference"][j], rel_tol=VALUE_RTOL),
                f"{split} engine {h.seed}: the reference is the best feasible value found",
            )
    for name in data["policies"]:
        for seed in settings.train_seeds:
            if name == "physics":
                meta = train_physics(settings, seed, None, tests, load_only=True)
            else:
                meta = train_sb3(settings, name, seed, None, tests, load_only=True)
            index = list(settings.train_seeds).index(seed)
            for split, d in data["splits"].items():
                pairs = [(meta["actions"][split], d["rows"][name]["entries"][index])]
                sampled = d["rows"].get(stochastic_row(name))
                if sampled is not None:
                    k = len(meta["stochastic_actions"][split])
                    pairs += [
                        (draw, sampled["entries"][index * k + i])
                        for i, draw in enumerate(meta["stochastic_actions"][split])
                    ]
                for h, action, entry in (
                    (h, a, e)
                    for actions, stored in pairs
                    for h, a, e in zip(tests[split], actions, stored, strict=True)
                ):
                    again = evaluate_design(h.problem, h.design_of(np.asarray(action)))
                    check(
                        again["feasible"] == entry["feasible"]
                        and math.isclose(
                            again["penalized"], entry["penalized"], rel_tol=POLICY_RTOL
                        ),
                        f"{split} {name} seed {seed} engine {h.seed}: stored "
                        f"{entry['penalized']!r}, re-predicted {again['penalized']!r}",
                    )
    lines = [f"# Verification of {folder}", ""]
    if problems:
        lines += [f"{len(problems)} of {checks} checks differ:", ""]
        lines += [f"- {p}" for p in problems]
    else:
        lines.append(
            f"All {checks} checks agree: every stored design re-evaluates (to {VALUE_RTOL:g} "
            f"relative), every committed network re-predicts its designs (to {POLICY_RTOL:g}), "
            "the references and the IQMs follow from the stored values; nothing was trained or "
            "searched."
        )
    return not problems, "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from ._policy_experiments import verify_main

    args = list(sys.argv[1:] if argv is None else argv)
    wants_help = bool({"-h", "--help"} & set(args))
    if not wants_help and any(a == "--table" or a.startswith("--table=") for a in args):
        return table_main(args)
    if "--verify" in args:
        return verify_main(args, DEFAULT_OUT, verify)
    return script_main(
        parse_args, run, lambda r: r["table"], argv, script="experiments/rl_baselines.py"
    )
