"""What the two RL experiments (:mod:`.amortized`, :mod:`.refinement`) share: the settings'
checks, the order of designs and the anytime values, the run store, training and loading the
policies, the report's pieces and the command line's plumbing.

One module serves both so that a convention (the median run, a store key, a saved policy's
identity, a flag's message) is written once.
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..problems import Problem
from ..training_signal import check_signal
from . import provenance
from .jobs import out_path, result_provenance
from .outputs import add_update_flag, resolve_out
from .report import _figure, _save, simple_markdown_table
from .store import RunStore, StoreError, atomic_output, atomic_write_text

SETTINGS_VERSION = 1
"""Bumped whenever a change alters what a stored run or a saved policy means."""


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


def _jsonable(value: Any) -> Any:
    from optimizers.base import to_jsonable

    return json.loads(json.dumps(to_jsonable(value), allow_nan=False))


def _hash(identity: Mapping[str, Any]) -> str:
    text = json.dumps(_jsonable(identity), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _version() -> str:
    import mount_env

    return mount_env.__version__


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


def policy_stem(algorithm: str, identity: Mapping[str, Any], steps: int, seed: int) -> str:
    """The file name (without suffix) of a saved policy: its algorithm, training steps, seed and
    a digest of everything else it was trained on, so that two identities never share a file and
    a run with other settings never overwrites another's policy."""
    return f"{algorithm}-{int(steps)}steps-seed{int(seed)}-{_hash(identity)[:12]}"


def policy_path(settings: Any, algorithm: str, identity: Mapping[str, Any]) -> Path:
    """Where :func:`train_policies` keeps ``algorithm``'s policy trained on ``identity``."""
    steps, seed = settings.train_steps[algorithm], settings.train_seed
    stem = policy_stem(algorithm, _jsonable(identity), steps, seed)
    return Path(settings.out) / "policies" / f"{stem}.zip"


def committed_policy(folder: Path, algorithm: str) -> Path:
    """The one saved ``algorithm`` policy under ``folder/policies`` (any identity), for
    re-evaluating a committed result; ``folder/policies/<algorithm>-*.zip`` when there is not
    exactly one (the caller reports it missing or ambiguous)."""
    found = sorted((Path(folder) / "policies").glob(f"{algorithm}-*steps-seed*.zip"))
    return found[0] if len(found) == 1 else Path(folder) / "policies" / f"{algorithm}-*.zip"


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
    """The policy ``folder/<stem>.zip`` (:func:`policy_stem`) if its JSON says it was trained on
    ``identity``; otherwise train it (``steps`` environment steps on ``make_venv()``, SB3 seeded
    with ``seed``) and save both atomically under that name."""
    identity = _jsonable(identity)
    stem = policy_stem(algorithm, identity, steps, seed)
    zip_path, meta_path = folder / f"{stem}.zip", folder / f"{stem}.json"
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
        twin = make_venv()
        try:  # on a twin: the rollout of the check must not step the training environment
            check_signal(
                _log_reward(twin) if reward == "log" else twin,
                int(options.get("n_steps", 64)),
                seed,
                what=f"{algorithm} of {folder} (reward {reward!r})",
            )
        finally:
            twin.close()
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


def untrained_model(
    algorithm: str,
    make_venv: Callable[[], Any],
    seed: int,
    options: Mapping[str, Any],
    steps: int,
    reward: str = "log",
) -> Any:
    """The SB3 model exactly as :func:`train_or_load` builds it before learning (same vector
    environment, seed and options), never trained: the untrained-policy baseline, which says how
    much of a policy's design its training made. The global and torch random states are kept, so
    that building it changes no other result."""
    with _quiet_torch():
        venv = make_venv()
        if reward == "log":
            venv = _log_reward(venv)
        model = _build_model(algorithm, venv, seed, options, steps)
        venv.close()
    return model


def untrained_models(settings: Any, env_id: str) -> dict[str, Any]:
    """Every algorithm's SB3 model of an experiment's settings as training builds it (the
    settings' vector environment of ``env_id``, seed and options), not trained
    (:func:`untrained_model`)."""
    from ..sb3 import make_vec_env

    def make_venv() -> Any:
        return make_vec_env(
            env_id, settings.n_envs, seed=settings.train_seed, **settings.env_kwargs
        )

    return {
        name: untrained_model(
            name,
            make_venv,
            settings.train_seed,
            settings.algorithm_options[name],
            settings.train_steps[name],
            settings.reward,
        )
        for name in settings.algorithms
    }


def predict_model(model: Any, observation: np.ndarray) -> np.ndarray:
    """An SB3 model's deterministic action for one observation (random states kept)."""
    with _quiet_torch():
        action, _ = model.predict(observation, deterministic=True)
    return np.asarray(action, dtype=np.float64).reshape(-1)


def predict(policy: TrainedPolicy, observation: np.ndarray) -> np.ndarray:
    """The policy's deterministic action for one observation."""
    with _quiet_torch():
        action, _ = policy.model.predict(observation, deterministic=True)
    return np.asarray(action, dtype=np.float64).reshape(-1)


def _progress(settings: Any, text: str) -> None:
    if settings.progress:
        print(text, file=sys.stderr, flush=True)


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


def _num(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "—"
    if math.isinf(x):
        return "∞"
    return f"{x:.{digits}g}"


def value_cell(cell: Mapping[str, Any]) -> str:
    """A table cell: the value (or ``infeasible, penalised P``) and the design's index."""
    if cell["feasible"]:
        return f"{cell['value']:.4g} [#{cell['design_index']}]"
    return f"× {cell['penalized']:.4g} [#{cell['design_index']}]"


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


def from_finite_json(value: Any) -> Any:
    """The inverse of :func:`_finite_json` on what ``results.json`` holds: "inf"/"-inf" back to
    floats (for re-rendering a committed result)."""
    if value in ("inf", "-inf"):
        return float(value)
    if isinstance(value, Mapping):
        return {k: from_finite_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_finite_json(v) for v in value]
    return value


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


# --- command line -------------------------------------------------------------------------------


def parse_mapping(text: str, flag: str) -> dict[str, int]:
    """``ppo=200000,sac=50000`` → {"ppo": 200000, "sac": 50000} (ValueError naming ``flag``)."""
    out: dict[str, int] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        try:
            number = int(value)
        except ValueError:
            sep = ""
        if not sep:
            raise ValueError(f"{flag}: expected NAME=INTEGER items, got {item!r}")
        name = name.strip()
        if name in out:  # the last one would silently win
            raise ValueError(
                f"{flag}: {name!r} given twice ({name}={out[name]}, {name}={number}); give each "
                "name once"
            )
        out[name] = number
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


# --- what both settings check ---------------------------------------------------------------------


def check_training_fields(settings: Any) -> None:
    """Check and normalise (in place, on a frozen settings object) the training fields both
    experiments share: algorithms, train_steps, algorithm_options, n_envs, train_seed and
    test_seeds, the last disjoint from the training seeds (ValueError naming the field)."""
    allowed = tuple(ALGORITHM_DEFAULTS)
    algorithms = _names(settings.algorithms, "algorithms", allowed)
    object.__setattr__(settings, "algorithms", algorithms)
    raw = settings.train_steps
    steps = dict(raw) if isinstance(raw, Mapping) else None
    if steps is None:
        raise ValueError(f"train_steps must map algorithm to steps, got {raw!r}")
    for name in algorithms:
        if name not in steps or not _is_int(steps[name]) or steps[name] < 1:
            raise ValueError(
                f"train_steps[{name!r}] must be an integer >= 1, got {steps.get(name)!r}"
            )
    object.__setattr__(settings, "train_steps", {k: int(steps[k]) for k in algorithms})
    options = settings.algorithm_options
    if not isinstance(options, Mapping):
        raise ValueError(f"algorithm_options must be a mapping, got {options!r}")
    for key in options:
        if key not in ALGORITHM_DEFAULTS:
            raise ValueError(
                f"algorithm_options: unknown algorithm {key!r}; allowed: {', '.join(allowed)}"
            )
    resolved = {
        name: _check_options(name, options.get(name, {}), "algorithm_options")
        for name in algorithms
    }
    object.__setattr__(settings, "algorithm_options", resolved)
    if not _is_int(settings.n_envs) or settings.n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {settings.n_envs!r}")
    if not _is_int(settings.train_seed) or settings.train_seed < 0:
        raise ValueError(f"train_seed must be an integer >= 0, got {settings.train_seed!r}")
    test_seeds = _int_tuple(settings.test_seeds, "test_seeds", low=0)
    object.__setattr__(settings, "test_seeds", test_seeds)
    check_seed_disjointness(test_seeds, int(settings.train_seed), int(settings.n_envs))


def check_baseline_fields(settings: Any, allowed: Sequence[str]) -> None:
    """Check and normalise ``baselines`` (names out of ``allowed``) and ``baseline_seeds``."""
    object.__setattr__(settings, "baselines", _names(settings.baselines, "baselines", allowed))
    seeds = _int_tuple(settings.baseline_seeds, "baseline_seeds", low=0)
    object.__setattr__(settings, "baseline_seeds", seeds)


def check_output_fields(settings: Any) -> None:
    """Check ``reward`` and ``out`` (made a Path)."""
    if settings.reward not in REWARDS:
        raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {settings.reward!r}")
    if not str(settings.out).strip():
        raise ValueError("out must not be empty; give an output folder")
    object.__setattr__(settings, "out", Path(settings.out))


def run_fields(settings: Any) -> dict[str, Any]:
    """The settings' fields of training, held-out seeds and baselines, as JSON values (the
    middle of both experiments' ``to_dict``)."""
    return {
        "algorithms": list(settings.algorithms),
        "train_steps": dict(settings.train_steps),
        "algorithm_options": _jsonable(settings.algorithm_options),
        "n_envs": settings.n_envs,
        "train_seed": settings.train_seed,
        "test_seeds": list(settings.test_seeds),
        "budgets": list(settings.budgets),
        "baselines": list(settings.baselines),
        "baseline_seeds": list(settings.baseline_seeds),
    }


def run_fields_of(stored: Mapping[str, Any]) -> dict[str, Any]:
    """The settings' arguments that :func:`run_fields` and ``reward`` stored in a results.json,
    read back (tuples again) for a committed result's ``--verify`` and ``--rerender``. The
    budgets are left to each experiment: refinement's settings take them as multiples of K."""
    return {
        "algorithms": tuple(stored["algorithms"]),
        "train_steps": stored["train_steps"],
        "algorithm_options": stored["algorithm_options"],
        "n_envs": stored["n_envs"],
        "train_seed": stored["train_seed"],
        "test_seeds": tuple(stored["test_seeds"]),
        "baselines": tuple(stored["baselines"]),
        "baseline_seeds": tuple(stored["baseline_seeds"]),
        "reward": stored["reward"],
    }


# --- what both experiments run --------------------------------------------------------------------


def make_env(env_id: str, kwargs: Mapping[str, Any]) -> Any:
    """``gym.make(env_id, **kwargs)`` with the package's environments registered."""
    import gymnasium as gym

    import mount_env  # noqa: F401  (registers the environments)

    return gym.make(env_id, **kwargs)


def held_out_instances(
    settings: Any, env_id: str, instance_of: Callable[[Any, int, Any], Any]
) -> list[Any]:
    """``instance_of(settings, seed, env)`` for every held-out seed, on one environment."""
    env = make_env(env_id, settings.env_kwargs)
    try:
        return [instance_of(settings, seed, env) for seed in settings.test_seeds]
    finally:
        env.close()


@contextmanager
def locked_store(out: Path) -> Iterator[RunStore]:
    """The experiment's run store in ``out`` (created), locked and checked writable."""
    store = open_store(out)
    out.mkdir(parents=True, exist_ok=True)
    with store.locked():
        store.check_writable()
        yield store


def run_missing(
    settings: Any,
    store: RunStore,
    done: Mapping[str, Mapping[str, Any]],
    todo: Sequence[tuple[Any, str, int]],
    fields_of: Callable[[Any, str, int], dict[str, Any]],
    label_of: Callable[[Any, str, int], str],
    run_one: Callable[[Any, str, int], Mapping[str, Any]],
) -> dict[str, Any]:
    """Every (instance, optimizer, seed) run of ``todo`` by its key: from ``done`` (the store's
    finished runs) if there, else ``run_one`` and appended to the store."""
    records: dict[str, Any] = {}
    ran = 0
    for n, (instance, optimizer, seed) in enumerate(todo, start=1):
        fields = fields_of(instance, optimizer, seed)
        if fields["key"] in done:
            records[fields["key"]] = done[fields["key"]]
            continue
        _progress(settings, f"[{n}/{len(todo)}] {label_of(instance, optimizer, seed)}")
        record = {**fields, **run_one(instance, optimizer, seed)}
        store.append(record)
        records[fields["key"]] = record
        ran += 1
    _progress(settings, f"{ran} baseline run(s) executed, {len(todo) - ran} from {store.path}")
    return records


def training_identity(
    settings: Any, experiment: str, algorithm: str, **extra: Any
) -> dict[str, Any]:
    """What a saved policy was trained on (``extra``: the experiment's own environment fields)."""
    from importlib.metadata import version

    return {
        "experiment": experiment,
        "version": SETTINGS_VERSION,
        "mount_env": _version(),
        "stable_baselines3": version("stable-baselines3"),
        **settings.family,
        **extra,
        "algorithm": algorithm,
        "options": settings.algorithm_options[algorithm],
        "train_steps": settings.train_steps[algorithm],
        "n_envs": settings.n_envs,
        "train_seed": settings.train_seed,
        "reward": settings.reward,
    }


def train_policies(
    settings: Any,
    env_id: str,
    identity_of: Callable[[str], Mapping[str, Any]],
    *,
    say_outcome: bool,
) -> dict[str, TrainedPolicy]:
    """Every algorithm's policy on ``env_id`` (the settings' vector environment), trained or
    loaded (see :func:`train_or_load`); ``say_outcome``: report "loaded"/"trained" after each."""
    from ..sb3 import make_vec_env

    def make_venv() -> Any:
        return make_vec_env(
            env_id, settings.n_envs, seed=settings.train_seed, **settings.env_kwargs
        )

    out = {}
    for algorithm in settings.algorithms:
        _progress(settings, f"policy {algorithm}: {settings.train_steps[algorithm]} steps …")
        out[algorithm] = train_or_load(
            settings.out / "policies",
            algorithm,
            identity_of(algorithm),
            make_venv,
            settings.train_steps[algorithm],
            settings.train_seed,
            settings.algorithm_options[algorithm],
            settings.reward,
        )
        if say_outcome:
            how = "loaded" if out[algorithm].loaded else "trained"
            _progress(settings, f"policy {algorithm}: {how} ({out[algorithm].evaluations} steps)")
    return out


def median_runs_by_budget(
    runs: Sequence[Mapping[str, Any]], budgets: Sequence[int]
) -> list[tuple[int, int, Mapping[str, Any]]]:
    """(budget, seed, entry) of the median run over ``runs`` (one per seed) at each budget."""
    out = []
    for k, budget in enumerate(budgets):
        median = median_run([r["at_budgets"][k] for r in runs])
        seed = next(r["seed"] for r in runs if r["at_budgets"][k] is median)
        out.append((budget, seed, median))
    return out


# --- what both reports show -----------------------------------------------------------------------


def amortisation_text(
    value: float, upper_bound: bool, unit: str, *, all_feasible: bool = True
) -> str:
    """``never``, or the instances after which training pays off (``< N`` for a bound). A
    policy with an infeasible design gets no such claim (issue 21): its break-even compares an
    unusable design. "never" stays: a negative statement holds for it too."""
    if not math.isfinite(value):
        return "never"
    if not all_feasible:
        return "no claim (infeasible designs)"
    return ("< " if upper_bound else "") + f"{value:.0f} {unit}"


def training_time_text(summary: Mapping[str, Any]) -> str:
    return (
        f"{summary['training_wall_time_s']:.0f} s wall, {summary['training_cpu_time_s']:.0f} s CPU"
    )


def baseline_tables(
    settings: Any, rows: Sequence[Mapping[str, Any]], seed_key: str, seed_header: str
) -> list[str]:
    """One table per baseline: an instance a row, its median run's cell at each budget."""
    lines: list[str] = []
    for optimizer in settings.baselines:
        headers = [seed_header] + [f"@{b}" for b in settings.budgets]
        table = [
            [str(row[seed_key])] + [value_cell(c) for c in row["baselines"][optimizer]]
            for row in rows
        ]
        lines += [
            f"### {optimizer} (median run over seeds)",
            "",
            simple_markdown_table(headers, table),
        ]
    return lines


def write_results(
    out: Path,
    text: str,
    results: Mapping[str, Any],
    prov: tuple[Mapping[str, Any], str] | None = None,
) -> None:
    """``results.md`` (the report's text) and ``results.json`` (∞ as "inf") in ``out``, each
    with the provenance of the numbers (command, commit, versions, platform); ``prov``: another
    provenance (record, markdown section), e.g. :func:`rerendered_provenance`."""
    if prov is None:
        record = result_provenance()
        prov = (record, provenance.markdown(record))
    record, section = prov
    atomic_write_text(out / "results.md", text.rstrip("\n") + "\n\n" + section)
    stored = {**results, "provenance": record}
    atomic_write_text(out / "results.json", json.dumps(_finite_json(stored), indent=1) + "\n")


def rerender_inputs(
    folder: Path,
    *,
    done_key: str,
    what: str,
    script: str,
    command: str | None,
    settings_of: Callable[[Path, Mapping[str, Any]], Any],
    rerendered: str,
) -> tuple[dict[str, Any], Any, tuple[dict[str, Any], str]]:
    """What a ``--rerender`` of a committed result starts from: its results.json (ValueError if
    it is missing, or already holds ``done_key``: its ``what``), the settings ``settings_of``
    reads from it, and the new provenance (:func:`rerendered_provenance`; the command defaults
    to ``python experiments/<script> --rerender --out <folder>``)."""
    path = Path(folder) / "results.json"
    if not path.is_file():
        raise ValueError(f"--out {folder}: no results.json to re-render")
    results = from_finite_json(json.loads(path.read_text(encoding="utf-8")))
    if done_key in results:
        raise ValueError(f"--out {folder}: results.json has its {what} already")
    settings = settings_of(Path(folder), results)
    command = command or f"python experiments/{script} --rerender --out {folder}"
    prov = rerendered_provenance(folder, results.pop("provenance", {}), command, rerendered)
    return results, settings, prov


def rerendered_provenance(
    folder: Path, old: Mapping[str, Any], command: str, what: str
) -> tuple[dict[str, Any], str]:
    """The provenance of a committed result whose tables are re-rendered from its results.json
    (no training, no baseline run): the old record and its results.md lines kept (they still
    say how the runs and policies were made), this rendering's command, commit, versions and
    platform added with ``what`` it changed."""
    now = provenance.collect(command)
    record = dict(old) if "made" in old else {"made": dict(old)}
    if "rendered" in record:
        raise ValueError(f"{folder}: its results were re-rendered already ({record['rendered']})")
    record["rendered"] = {**now, "what": what}
    md = (Path(folder) / "results.md").read_text(encoding="utf-8")
    kept = md.split("## Provenance", 1)[1].strip().splitlines() if "## Provenance" in md else []
    versions = ", ".join(f"{k} {v}" for k, v in now["versions"].items() if v is not None)
    plat = now["platform"]
    lines = ["## Provenance", "", *(line for line in kept if line.startswith("- "))]
    lines += [
        f"- re-rendered by `{command}` at mount-env commit `{now['commit']}`: {what}",
        f"- re-rendered with: {versions}",
        f"- re-rendered on: {plat.get('cpu')}, {plat.get('cores')} logical cores, "
        f"{plat.get('os')}, Python {plat.get('python')}",
    ]
    return record, "\n".join(lines) + "\n"


def csv_names(text: str) -> tuple[str, ...]:
    """``a, b,,c`` → ("a", "b", "c")."""
    return tuple(part.strip() for part in text.split(",") if part.strip())


def add_training_flags(parser: argparse.ArgumentParser, default: Any, example: str) -> None:
    """--algorithms, --train-steps (help: ``example``), --n-envs and --train-seed."""
    parser.add_argument(
        "--algorithms",
        default=",".join(default.algorithms),
        help="comma-separated RL algorithms to train (stable-baselines3: ppo, sac)",
    )
    parser.add_argument(
        "--train-steps",
        default=",".join(f"{k}={v}" for k, v in default.train_steps.items()),
        help=f"environment steps per algorithm, e.g. {example}",
    )
    parser.add_argument(
        "--n-envs",
        type=int,
        default=default.n_envs,
        help="sub-environments the policy trains on, evaluated in one batched call per step",
    )
    parser.add_argument(
        "--train-seed",
        type=int,
        default=default.train_seed,
        help="seed of the training; sub-environment i resets with seed TRAIN_SEED + i, "
        "disjoint from the held-out seeds",
    )


def add_output_flags(parser: argparse.ArgumentParser, default: Any) -> None:
    """--reward, --out, --update and --no-progress."""
    parser.add_argument(
        "--reward",
        choices=REWARDS,
        default=default.reward,
        help="what the policy trains on: log = -log(penalized value), the same optimum with "
        "gradients not swamped by the penalties of random designs; raw = -penalized value",
    )
    parser.add_argument(
        "--out",
        type=out_path,
        default=None,
        help=f"output folder (default {default.out}, which git ignores; committed results "
        "such as results/... need --update)",
    )
    add_update_flag(parser)
    parser.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress lines on stderr",
    )
    parser.add_argument(
        "--verify",
        action="store_true",
        help="no training and no baseline run: re-evaluate every stored design of "
        "OUT/results.json (value within 1e-9 relative, feasibility equal) and re-predict the "
        "committed policies' designs (value within 1e-4 relative: float32 networks); exit 0 when "
        "all agree, 1 with the differences listed. Takes only --out",
    )
    parser.add_argument(
        "--rerender",
        action="store_true",
        help="no training and no baseline run: add the one-evaluation baselines (centre, "
        "nominal design, untrained policy, ...) to a committed OUT/results.json made before "
        "they existed and write its report again (the committed runs' store is not kept). "
        "Takes only --out",
    )


def checked_out(args: argparse.Namespace, default: Any) -> Path:
    """``--out`` (default: the settings' own), refused if it holds committed results without
    ``--update`` (:func:`~mount_env.benchmark.outputs.resolve_out`)."""
    return resolve_out(args.out, default.out, args.update)


def baseline_fields(
    settings: Any, instance: Mapping[str, Any], optimizer: str, options: Any, seed: int
) -> dict[str, Any]:
    """A baseline run's identity (JSON values) and its store key, the hash of that identity."""
    fields = _jsonable(
        {
            "version": SETTINGS_VERSION,
            "family": settings.family,
            "instance": instance,
            "optimizer": optimizer,
            "options": options,
            "seed": int(seed),
            "budgets": list(settings.budgets),
        }
    )
    return {"key": baseline_record_key(fields), **fields}


# --- --verify of a committed result ---------------------------------------------------------------


def verify_main(
    args: Sequence[str],
    default_out: Path,
    verify: Callable[[Path], tuple[bool, str]],
    flag: str = "--verify",
) -> int:
    """``--verify [--out DIR]`` of a policy experiment (or another ``flag`` of that form, such as
    ``--rerender``): only these flags (the settings come from ``DIR/results.json``); exit 0 when
    every check agrees, 1 when one differs, 2 on bad input."""
    rest = [a for a in args if a != flag]
    folder = Path(default_out)
    if rest[:1] == ["--out"] and len(rest) == 2:
        folder, rest = Path(rest[1]), []
    try:
        if rest:
            raise ValueError(
                f"{flag} reads every setting from OUT/results.json and takes only --out DIR; "
                f"drop {' '.join(rest)}"
            )
        agrees, text = verify(folder)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(text, end="")
    return 0 if agrees else 1
