"""An amortised design network trained through the physics gradient (issue 21, item 6).

A network maps an engine's observation (what ``reset(seed=s)`` of ``EngineMountRandomized-v0``
returns) to a normalised design in [-1, 1]^dim (a ``tanh`` output: the environment's action),
and is trained by Adam on the mean over freshly drawn engines of log(penalised value), whose
exact gradient :func:`mount_env.torch_physics.penalized_value` gives. It sees the same engines,
observations and action map as PPO and SAC on that environment, and pays for its training in
the same unit: one penalised value with its gradient of one design on one engine is one
evaluation, as one environment step is. So it is the bar reinforcement learning must clear at
equal simulator calls: RL has to learn from the reward alone what this baseline is told by the
gradient.

The log is what the RL experiments train on too (their reward −log penalised): engines' values
differ by orders of magnitude, and a plain mean would let the loudest engines decide the
gradient. Samples whose value or gradient is not finite (the kernel leaves a derivative
undefined at a rigid-body mode or a repeated eigenvalue) are left out of that batch's mean and
counted in :attr:`PhysicsPolicy.skipped`; their evaluations are still spent.

Training engines are drawn with seeds from [0, 10 000 000), disjoint from the held-out seeds
(≥ 10 000 000) of :mod:`.amortized`. Training leaves torch's global random state and thread
count as it found them (a forked RNG, one thread for these tiny networks).
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..envs import EngineRanges
from .amortized import ENV_ID, TEST_SEED_BASE, AmortizedSettings, HeldOut, held_out, make_env

__all__ = [
    "DEFAULT_BATCH_ENGINES",
    "DEFAULT_HIDDEN",
    "DEFAULT_LR",
    "BatchLoss",
    "PhysicsPolicy",
    "backward_loss",
    "build_network",
    "cosine_lr",
    "draw_engines",
    "family_settings",
    "load",
    "save",
    "train_physics_policy",
]

DEFAULT_BATCH_ENGINES = 16
DEFAULT_LR = 1e-2
"""Adam's rate: on i4-car with wide engine ranges (seeds 0 and 1, 20 000 evaluations, batch 16)
1e-2 ended lowest (mean log penalised over the last 1000 evaluations 3.9 and 3.7, against 4.5
and 4.9 for 3e-3; both rates with loss spikes on the way); 3e-2 saturated the tanh output and
stalled at ≈ 8.4. ``lr_final`` (a cosine decay) smooths the
curve but ties it to the budget: its midpoints are not what a shorter run would give."""
DEFAULT_HIDDEN = (64, 64)
_ENV_KEYS = ("problem", "problems", "ranges")
_DTYPES = ("float64", "float32")


# --- the family and its engines -----------------------------------------------------------------


def family_settings(env_kwargs: Mapping[str, Any]) -> AmortizedSettings:
    """The amortised experiment's settings for the environment arguments ``env_kwargs``
    (``problem=`` or ``problems=``, and ``ranges=``): the one description of a family that
    :func:`~.amortized.held_out` turns engines of, and that a JSON file can hold."""
    if not isinstance(env_kwargs, Mapping):
        raise ValueError(f"env_kwargs must be a mapping, got {env_kwargs!r}")
    unknown = sorted(set(env_kwargs) - set(_ENV_KEYS))
    if unknown:
        raise ValueError(
            f"env_kwargs: unknown key(s) {', '.join(map(repr, unknown))}; allowed: "
            f"{', '.join(_ENV_KEYS)}"
        )
    if "problem" in env_kwargs and "problems" in env_kwargs:
        raise ValueError("env_kwargs: give 'problem' or 'problems', not both")
    if "problem" in env_kwargs:
        names: Any = (env_kwargs["problem"],)
    else:
        names = env_kwargs.get("problems", ("paper",))
        names = (names,) if isinstance(names, str) else tuple(names)
    if not all(isinstance(name, str) for name in names):
        raise ValueError(f"env_kwargs: problems must be registered names, got {names!r}")
    ranges = env_kwargs.get("ranges", EngineRanges())
    if isinstance(ranges, Mapping):
        ranges = EngineRanges(**{k: tuple(v) for k, v in ranges.items()})
    return AmortizedSettings(problems=names, ranges=ranges, progress=False)


def draw_engines(settings: AmortizedSettings, seeds: Sequence[int], env: Any) -> list[HeldOut]:
    """The engines ``env.reset(seed=s)`` draws for each seed, as :class:`~.amortized.HeldOut`
    (problem, observation, action map) built on the one environment ``env``."""
    return [held_out(settings, int(s), env) for s in seeds]


# --- the network and its loss -------------------------------------------------------------------


def build_network(obs_dim: int, act_dim: int, hidden: Sequence[int], dtype: str) -> Any:
    """An MLP obs → tanh(action): tanh hidden layers (smooth, as the gradient path wants) and a
    tanh output, so every design stays in the box without clipping. Initialised from torch's
    global RNG: call it inside a seeded fork."""
    import torch

    layers: list[Any] = []
    width = obs_dim
    for h in hidden:
        layers += [torch.nn.Linear(width, h), torch.nn.Tanh()]
        width = h
    layers += [torch.nn.Linear(width, act_dim), torch.nn.Tanh()]
    return torch.nn.Sequential(*layers).to(getattr(torch, dtype))


def _member_design(engine: HeldOut, action: Any) -> Any:
    """The member's normalised design of a family action (a torch row), as ``design_of`` maps it."""
    import torch

    if engine.layout is None:
        return action
    return action[torch.as_tensor(np.array(engine.layout.takes[engine.member_index]))]


@dataclass(frozen=True)
class BatchLoss:
    """What one batch cost and gave: its mean loss over the finite samples."""

    mean_loss: float
    """Mean of log(penalised value) over the samples kept (NaN when none was)."""
    kept: int
    skipped: int
    """Samples with a non-finite value or gradient, left out of the mean."""


def backward_loss(net: Any, engines: Sequence[HeldOut]) -> BatchLoss:
    """Accumulate into ``net``'s ``.grad`` the gradient of the mean of log(penalised value) of
    the net's designs over ``engines`` (the finite samples only): one ``penalized_value`` call,
    one evaluation, per engine.

    The designs are cut from the graph at the network's output, so that every engine's gradient
    row can be checked for NaN before it reaches the weights (one NaN would poison them all).
    """
    import torch

    from ..torch_physics import penalized_value

    dtype = next(net.parameters()).dtype
    obs = torch.as_tensor(np.stack([e.observation for e in engines]), dtype=dtype)
    actions = net(obs)
    leaf = actions.detach().requires_grad_(True)
    losses = torch.stack(
        [
            torch.log(penalized_value(e.problem, _member_design(e, leaf[i])))
            for i, e in enumerate(engines)
        ]
    )
    losses.sum().backward()
    grad = leaf.grad
    assert grad is not None
    ok = torch.isfinite(losses) & torch.isfinite(grad).all(dim=1)
    kept = int(ok.sum())
    if kept:
        upstream = torch.where(ok[:, None], grad, torch.zeros_like(grad)) / kept
        actions.backward(upstream)
        mean = float(losses.detach()[ok].mean())
    else:
        mean = math.nan
    return BatchLoss(mean_loss=mean, kept=kept, skipped=len(engines) - kept)


# --- the result ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class PhysicsPolicy:
    """A network trained through the physics and what its training cost."""

    net: Any
    """The torch module (CPU), observation (n, obs_dim) → normalised design (n, act_dim)."""
    settings: Mapping[str, Any]
    """What it was trained on and with: the family (env_id, problems, ranges), seed,
    batch_engines, lr, lr_final, hidden, dtype, obs_dim, act_dim (JSON values)."""
    evaluations: int
    """Penalised values with gradient spent (one design on one engine each)."""
    skipped: int
    """Of those, samples left out of their batch's loss (non-finite value or gradient)."""
    wall_time_s: float
    cpu_time_s: float
    loss_curve: tuple[tuple[int, float], ...]
    """(evaluations spent after the batch, the batch's mean log penalised value) per step; the
    batch's loss is that of the weights before the step."""
    loaded: bool = False

    def predict(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action (float64) for one observation (obs_dim,) → (act_dim,) or a
        batch (n, obs_dim) → (n, act_dim), like SB3's ``model.predict(obs, True)[0]``."""
        import torch

        obs = np.asarray(observation, dtype=np.float64)
        obs_dim = int(self.settings["obs_dim"])
        if obs.ndim not in (1, 2) or obs.shape[-1] != obs_dim:
            raise ValueError(
                f"observation must have shape ({obs_dim},) or (n, {obs_dim}), got {obs.shape}"
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation must be finite")
        dtype = next(self.net.parameters()).dtype
        with torch.no_grad():
            out = self.net(torch.as_tensor(np.atleast_2d(obs), dtype=dtype))
        action = out.numpy().astype(np.float64)
        return action if obs.ndim == 2 else action[0]


# --- training -----------------------------------------------------------------------------------


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _finite_number(value: Any) -> bool:
    return (
        not isinstance(value, bool)
        and isinstance(value, int | float | np.floating)
        and math.isfinite(value)
    )


def _check(
    evaluations: Any,
    seed: Any,
    batch_engines: Any,
    lr: Any,
    lr_final: Any,
    hidden: Any,
    dtype: Any,
) -> tuple[int, int, int, float, float | None, tuple[int, ...], str]:
    evaluations = _positive_int(evaluations, "evaluations")
    batch_engines = _positive_int(batch_engines, "batch_engines")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not _finite_number(lr) or lr <= 0:
        raise ValueError(f"lr must be a finite number > 0, got {lr!r}")
    if lr_final is not None and (not _finite_number(lr_final) or not 0 <= lr_final <= lr):
        raise ValueError(
            f"lr_final must be None or a finite number in [0, lr] = [0, {lr!r}], got {lr_final!r}"
        )
    if isinstance(hidden, str | bytes) or not isinstance(hidden, Sequence):
        raise ValueError(f"hidden must be a sequence of layer widths >= 1, got {hidden!r}")
    widths = tuple(_positive_int(h, "hidden widths") for h in hidden)
    if dtype not in _DTYPES:
        raise ValueError(f"dtype must be one of {', '.join(_DTYPES)}, got {dtype!r}")
    final = None if lr_final is None else float(lr_final)
    return evaluations, int(seed), batch_engines, float(lr), final, widths, dtype


def cosine_lr(step: int, steps: int, lr: float, lr_final: float | None) -> float:
    """The learning rate of Adam step ``step`` of ``steps`` (0-based): ``lr`` throughout for
    ``lr_final=None``, else a cosine from ``lr`` at the first step to ``lr_final`` at the last.
    A constant rate keeps jumping between the kinks of the penalised value (the active mount
    peak, a constraint switching on); a falling one lets the network settle."""
    if lr_final is None or steps <= 1:
        return lr
    return lr_final + (lr - lr_final) * 0.5 * (1.0 + math.cos(math.pi * step / (steps - 1)))


@contextlib.contextmanager
def _local_torch(seed: int) -> Iterator[None]:
    """Torch seeded with ``seed`` in a forked RNG, on one thread; both restored on exit."""
    import torch

    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        torch.set_num_threads(1)
        try:
            yield
        finally:
            torch.set_num_threads(threads)


def train_physics_policy(
    env_kwargs: Mapping[str, Any],
    *,
    evaluations: int,
    seed: int,
    batch_engines: int = DEFAULT_BATCH_ENGINES,
    lr: float = DEFAULT_LR,
    lr_final: float | None = None,
    hidden: Sequence[int] = DEFAULT_HIDDEN,
    dtype: str = "float64",
    callback: Callable[[int, float, Callable[[np.ndarray], np.ndarray]], None] | None = None,
) -> PhysicsPolicy:
    """Train the network on engines of ``EngineMountRandomized-v0(**env_kwargs)`` until exactly
    ``evaluations`` are spent (the last batch is cut to what is left).

    ``callback(evaluations, wall_s, predict)``, if given, is called before the first step and
    after every step with the evaluations spent so far, the wall time since the start and the
    current network's deterministic ``predict`` (observations (n, obs_dim) → actions), for a
    learning curve on engines of the caller's choice; what it evaluates is not counted.

    Each step draws ``batch_engines`` fresh engines (seeds from ``np.random.default_rng(seed)``
    in [0, 10 000 000)), takes one Adam step on their mean log penalised value (learning rate
    :func:`cosine_lr`), and records it in the loss curve. The same arguments give the same
    weights.
    """
    import torch

    evaluations, seed, batch_engines, lr, lr_final, widths, dtype = _check(
        evaluations, seed, batch_engines, lr, lr_final, hidden, dtype
    )
    settings = family_settings(env_kwargs)
    env = make_env(ENV_ID, settings.env_kwargs)
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        obs_dim = int(np.prod(env.observation_space.shape))
        act_dim = int(np.prod(env.action_space.shape))
        rng = np.random.default_rng(seed)
        curve: list[tuple[int, float]] = []
        spent = skipped = 0
        with _local_torch(seed):
            net = build_network(obs_dim, act_dim, widths, dtype)
            optimiser = torch.optim.Adam(net.parameters(), lr=lr)
            steps = -(-evaluations // batch_engines)

            def current(obs: np.ndarray) -> np.ndarray:
                with torch.no_grad():
                    out = net(torch.as_tensor(np.atleast_2d(obs), dtype=net_dtype))
                return out.numpy().astype(np.float64)

            net_dtype = next(net.parameters()).dtype
            if callback is not None:
                callback(0, time.perf_counter() - wall, current)
            while spent < evaluations:
                n = min(batch_engines, evaluations - spent)
                seeds = rng.integers(0, TEST_SEED_BASE, size=n)
                engines = draw_engines(settings, seeds, env)
                optimiser.zero_grad()
                batch = backward_loss(net, engines)
                if batch.kept:
                    for group in optimiser.param_groups:
                        group["lr"] = cosine_lr(len(curve), steps, lr, lr_final)
                    optimiser.step()
                spent += n
                skipped += batch.skipped
                curve.append((spent, batch.mean_loss))
                if callback is not None:
                    callback(spent, time.perf_counter() - wall, current)
    finally:
        env.close()
    net.eval()
    return PhysicsPolicy(
        net=net,
        settings={
            **settings.family,
            "seed": seed,
            "batch_engines": batch_engines,
            "lr": lr,
            "lr_final": lr_final,
            "hidden": list(widths),
            "dtype": dtype,
            "obs_dim": obs_dim,
            "act_dim": act_dim,
        },
        evaluations=spent,
        skipped=skipped,
        wall_time_s=time.perf_counter() - wall,
        cpu_time_s=time.process_time() - cpu,
        loss_curve=tuple(curve),
    )


# --- save and load ------------------------------------------------------------------------------


def _paths(path_stem: str | Path) -> tuple[Path, Path]:
    stem = Path(path_stem)
    return stem.with_name(stem.name + ".pt"), stem.with_name(stem.name + ".json")


def save(result: PhysicsPolicy, path_stem: str | Path) -> tuple[Path, Path]:
    """Write ``<stem>.pt`` (the state_dict) and ``<stem>.json`` (settings, cost, loss curve, and
    the package versions and platform the cost was measured on); returns both paths."""
    import torch

    from .provenance import package_versions, platform_info

    weights, meta = _paths(path_stem)
    weights.parent.mkdir(parents=True, exist_ok=True)
    torch.save(result.net.state_dict(), weights)
    record = {
        "settings": dict(result.settings),
        "evaluations": result.evaluations,
        "skipped": result.skipped,
        "wall_time_s": result.wall_time_s,
        "cpu_time_s": result.cpu_time_s,
        "loss_curve": [[e, None if math.isnan(v) else v] for e, v in result.loss_curve],
        "versions": package_versions(),
        "platform": platform_info(),
    }
    meta.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return weights, meta


def load(path_stem: str | Path) -> PhysicsPolicy:
    """The policy :func:`save` wrote at ``path_stem`` (``loaded=True``)."""
    import torch

    weights, meta = _paths(path_stem)
    record = json.loads(meta.read_text(encoding="utf-8"))
    s = record["settings"]
    with _local_torch(0):  # the throwaway initialisation draws from a fork, not the caller's RNG
        net = build_network(int(s["obs_dim"]), int(s["act_dim"]), tuple(s["hidden"]), s["dtype"])
    net.load_state_dict(torch.load(weights, weights_only=True))
    net.eval()
    return PhysicsPolicy(
        net=net,
        settings=s,
        evaluations=int(record["evaluations"]),
        skipped=int(record["skipped"]),
        wall_time_s=float(record["wall_time_s"]),
        cpu_time_s=float(record["cpu_time_s"]),
        loss_curve=tuple(
            (int(e), math.nan if v is None else float(v)) for e, v in record["loss_curve"]
        ),
        loaded=True,
    )
