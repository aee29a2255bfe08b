"""Whether a learner's training signal carries information, checked before it trains.

A reward can reach the learner flattened by a wrapper. SB3's ``VecNormalize(norm_reward=True)``
divides each reward by the running standard deviation of the discounted return *without
subtracting a mean*, then clips it to ``±clip_reward``. On ``reward="log"`` (about −8.5 on the car
problems, spread about 0.5) every reward lands near −15 and is clipped to exactly −10: zero
variance, zero advantage, a network that never moves. This module steps a vector environment as
the learner will see it (every wrapper included) for one rollout and refuses a signal that

- does not vary: standard deviation below :data:`MIN_RELATIVE_STD` × max(1, |mean|), or
- is clipped: more than :data:`MAX_CLIPPED_SHARE` of the rewards at a ``VecNormalize``'s
  ``±clip_reward``.

:func:`check_signal` takes a built ``VecEnv``; :func:`check_zoo_signal` builds it from an rl-zoo3
hyperparameter entry exactly as the project's drivers do (:func:`mount_env.sb3.make_vec_env`,
then ``VecNormalize`` with the entry's ``normalize``). The rollout's actions are uniform in the
action box, drawn from ``seed`` (or a ``policy``'s, e.g. the untrained model's stochastic ones).

>>> from mount_env.training_signal import check_zoo_signal
>>> entry = {"n_envs": 4, "normalize": {"norm_obs": False, "norm_reward": True}}
>>> check_zoo_signal("mount_env/EngineMount-v0", entry, {"problem": "i4-car", "reward": "log"})
Traceback (most recent call last):
...
mount_env.training_signal.SignalError: ...
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "MAX_CLIPPED_SHARE",
    "MIN_RELATIVE_STD",
    "SignalError",
    "SignalReport",
    "check_signal",
    "check_zoo_signal",
    "reward_clip",
    "rollout_rewards",
]

MAX_CLIPPED_SHARE = 0.01
"""At most this share of one rollout's rewards may sit at a ``VecNormalize``'s clip bound."""

MIN_RELATIVE_STD = 1e-3
"""The rewards vary when their standard deviation is at least this × max(1, |their mean|)."""

ROLLOUT_STEPS = 64
"""Vector steps of the checked rollout when none is given (one PPO rollout of the zoo files)."""


class SignalError(ValueError):
    """A training signal that would not train: constant or clipped rewards."""


@dataclass(frozen=True)
class SignalReport:
    """What one rollout's rewards look like to the learner."""

    rewards: int
    """How many rewards the rollout gave (vector steps × sub-environments)."""
    mean: float
    std: float
    clip: float | None
    """The reward clip bound of a ``VecNormalize(norm_reward=True)`` in the chain, else None."""
    clipped_share: float
    """The share of rewards with |r| at the clip bound (0 without one)."""

    def problems(
        self,
        max_clipped_share: float = MAX_CLIPPED_SHARE,
        min_relative_std: float = MIN_RELATIVE_STD,
    ) -> list[str]:
        """What is wrong with the signal (empty when it trains)."""
        found = []
        if not self.std >= min_relative_std * max(1.0, abs(self.mean)):
            found.append(
                f"the rewards do not vary (std {self.std:.3g} around mean {self.mean:.4g}, "
                f"below {min_relative_std:g} x max(1, |mean|))"
            )
        if self.clipped_share > max_clipped_share:
            found.append(
                f"{self.clipped_share:.1%} of the rewards are clipped at ±{self.clip:g} "
                f"(at most {max_clipped_share:.0%} allowed)"
            )
        return found

    def summary(self) -> str:
        clip = "no reward clipping" if self.clip is None else f"clip ±{self.clip:g}"
        return (
            f"{self.rewards} rewards, mean {self.mean:.4g}, std {self.std:.3g}, {clip}, "
            f"{self.clipped_share:.1%} clipped"
        )


def reward_clip(venv: Any) -> float | None:
    """The ``clip_reward`` of the first ``VecNormalize`` with ``norm_reward`` in the chain."""
    from stable_baselines3.common.vec_env import VecNormalize

    while venv is not None:
        if isinstance(venv, VecNormalize) and venv.norm_reward:
            return float(venv.clip_reward)
        venv = getattr(venv, "venv", None)
    return None


def rollout_rewards(
    venv: Any,
    steps: int = ROLLOUT_STEPS,
    seed: int = 0,
    policy: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    """The rewards (steps, n_envs) of ``steps`` vector steps, as the learner receives them.

    Steps ``venv`` itself: a ``VecNormalize`` in it updates its statistics, so check on a twin
    of the training environment, not on the one that will train.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    rng = np.random.default_rng(seed)
    space = venv.action_space
    low = np.broadcast_to(space.low, space.shape)
    high = np.broadcast_to(space.high, space.shape)
    obs = venv.reset()
    out = np.empty((steps, venv.num_envs), dtype=np.float64)
    for t in range(steps):
        if policy is None:
            actions = rng.uniform(low, high, size=(venv.num_envs, *space.shape))
        else:
            actions = np.clip(np.asarray(policy(obs), dtype=np.float64), low, high)
        obs, rewards, _, _ = venv.step(actions.astype(space.dtype))
        out[t] = rewards
    return out


def check_signal(
    venv: Any,
    steps: int = ROLLOUT_STEPS,
    seed: int = 0,
    policy: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    max_clipped_share: float = MAX_CLIPPED_SHARE,
    what: str = "the training environment",
) -> SignalReport:
    """One rollout's :class:`SignalReport`; :class:`SignalError` naming ``what`` when it would
    not train (see the module's thresholds)."""
    rewards = rollout_rewards(venv, steps, seed, policy).ravel()
    clip = reward_clip(venv)
    clipped = 0.0 if clip is None else float(np.mean(np.abs(rewards) >= clip * (1 - 1e-6)))
    report = SignalReport(
        rewards=int(rewards.size),
        mean=float(np.mean(rewards)),
        std=float(np.std(rewards)),
        clip=clip,
        clipped_share=clipped,
    )
    found = report.problems(max_clipped_share)
    if found:
        raise SignalError(
            f"{what} gives a training signal that cannot train: {'; '.join(found)} "
            f"[{report.summary()}]. VecNormalize(norm_reward=True) scales rewards without "
            "centring them, so use it only with rewards it can scale (reward='value'), or train "
            "without it on a reward of order one (reward='normalized')"
        )
    return report


def check_zoo_signal(
    env_id: str,
    entry: Mapping[str, Any],
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    seed: int = 0,
    steps: int | None = None,
) -> SignalReport:
    """:func:`check_signal` of an rl-zoo3 hyperparameter ``entry`` on ``env_id``: its ``n_envs``
    sub-environments with the entry's ``env_kwargs`` (updated by ``env_kwargs``, as rl-zoo3's
    ``--env-kwargs`` replaces them), wrapped in ``VecNormalize`` as its ``normalize`` says, one
    rollout of its ``n_steps`` (or :data:`ROLLOUT_STEPS`) vector steps."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .sb3 import make_vec_env

    kwargs = dict(entry.get("env_kwargs") or {})
    if env_kwargs is not None:
        kwargs = dict(env_kwargs)
    n_envs = int(entry.get("n_envs", 1))
    venv = make_vec_env(env_id, n_envs, seed=seed, **kwargs)
    normalize = entry.get("normalize", False)
    if isinstance(normalize, str):
        raise ValueError(
            f"normalize must be a mapping or a bool in the entry, got the string {normalize!r}"
        )
    if normalize:
        venv = VecNormalize(venv, **(dict(normalize) if isinstance(normalize, Mapping) else {}))
    reward = kwargs.get("reward", "value")
    try:
        return check_signal(
            venv,
            int(steps if steps is not None else entry.get("n_steps", ROLLOUT_STEPS)),
            seed,
            what=f"{env_id} with reward={reward!r} and normalize={normalize!r}",
        )
    finally:
        venv.close()
