"""EngineMountRefine-v1: EngineMountRefine-v0 whose observation also holds the constraint slacks
and the fraction of steps left, with its horizon registered as ``max_episode_steps``."""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from ..design import DesignSpace
from ..engine import EngineSpec
from ..problems import Problem
from ._core import CONTEXT_FIELDS, merge_infos
from .engine_mount_refine import (
    DEFAULT_MAX_STEPS,
    EngineMountRefineEnv,
    EngineMountRefineVectorEnv,
    _observations,
)

__all__ = ["HORIZON", "EngineMountRefineV1Env", "EngineMountRefineV1VectorEnv"]

HORIZON = DEFAULT_MAX_STEPS
"""The default ``max_steps`` of EngineMountRefine-v1 (v0's) and its registered
``max_episode_steps``."""


def _observation_space(design_space: DesignSpace, n_constraints: int) -> spaces.Box:
    size = len(CONTEXT_FIELDS) + design_space.dim + design_space.n_mounts + n_constraints + 1
    return spaces.Box(-1.0, 1.0, (size,), dtype=np.float32)


def slack_observation(
    constraints: Mapping[str, np.ndarray], names: tuple[str, ...], n: int
) -> np.ndarray:
    """The g_j of n designs, (n, m) in ``names`` order, as float32 in [-1, 1]: ``clip(g, -1, 1)``.

    Clipping, not a squashing function, because every registered g is already relative (the
    violation or margin as a fraction of its bound, e.g. (f_lo − f_1)/f_lo), so on [−1, 1], the
    range a refinement acts in, the observed slack is g itself, and its sign (g ≤ 0 feasible) is
    kept everywhere; only the size of a violation beyond 100 % of the bound saturates.
    """
    if not names:
        return np.zeros((n, 0), dtype=np.float32)
    g = np.stack([np.asarray(constraints[name], dtype=np.float64) for name in names], axis=1)
    return np.clip(g, -1.0, 1.0).astype(np.float32)


def time_observation(steps: np.ndarray, max_steps: int) -> np.ndarray:
    """The fraction of the episode's steps left, (B, 1) float32: 1 at reset, 0 after the last."""
    left = (max_steps - np.asarray(steps, dtype=np.float64)) / max_steps
    return left.astype(np.float32)[:, None]


def _v1_observations(
    env: Any, normalized: np.ndarray, batch: dict[str, Any], steps: np.ndarray
) -> np.ndarray:
    """v0's observation rows, then the slacks and the time feature (shared by both classes)."""
    base = _observations(env._context, normalized, batch["mount_peaks_um"])
    slacks = slack_observation(batch["constraints"], env.problem.constraint_names, len(base))
    return np.concatenate([base, slacks, time_observation(steps, env.max_steps)], axis=1)


def _check_max_episode_steps(max_episode_steps: Any, max_steps: int) -> None:
    if max_episode_steps is None:
        return
    if (
        isinstance(max_episode_steps, bool)
        or not isinstance(max_episode_steps, numbers.Integral)
        or max_episode_steps < 1
    ):
        raise ValueError(
            f"max_episode_steps must be None or an integer >= 1, got {max_episode_steps!r}"
        )
    if max_episode_steps < max_steps:
        raise ValueError(
            f"max_episode_steps={max_episode_steps!r} must be >= max_steps={max_steps!r}: the "
            "episode would be cut before its time feature reaches 0 (pass max_episode_steps="
            "max_steps to gymnasium.make_vec with a max_steps above the registered "
            f"{HORIZON})"
        )


class EngineMountRefineV1Env(EngineMountRefineEnv):
    """
    ## Description

    `EngineMountRefine-v0` (start from a design, improve it by bounded moves, rewarded by the new
    design at every step) with an observation that is Markov: v0's observation shows the
    constraints the reward penalises only through the design (a policy must learn g from it) and
    omits the time left, which a finite horizon makes part of the state. v1 observes both; the
    dynamics, rewards and infos are v0's.

    ## Action Space

    As v0: `Box(-1, 1, (d,), float32)` (d = 22 for the paper), a move of at most `max_step` per
    normalised variable; the new normalised design is `clip(current + max_step * action, -1, 1)`.

    ## Observation Space

    `Box(-1, 1, (8 + d + n_mounts + m + 1,), float32)` with m the problem's constraints: (34,) for
    the paper (m = 0), (48,) for `i4-car` (d = 31, m = 5).

    | Num                      | Observation                                                   |
    |--------------------------|---------------------------------------------------------------|
    | 0–7                      | engine context, as v0                                         |
    | 8 … 8+d−1                | the current normalised design, as v0                          |
    | next n_mounts            | per-mount peaks, log10(D_i / 100 µm) / 1.5 clipped, as v0      |
    | next m                   | constraint slacks clip(g_j, −1, 1), g_j ≤ 0 feasible          |
    | last                     | fraction of steps left, (max_steps − t) / max_steps           |

    g_j is the problem's constraint j of the current design, worst case over its scenarios
    (`info["constraints"]`, in `problem.constraint_names` order). The registered g are relative to
    their bounds, so clipping keeps them exact on [−1, 1] and only saturates violations beyond
    100 % (see :func:`slack_observation`). The time feature is 1 at reset and 0 in the last step's
    observation.

    ## Rewards

    As v0: Σ_k w_k · term_k over `info["reward_terms"]`, by default −penalized of the new design
    (−D in µm for the paper), on the scale of `reward=`.

    ## Starting State

    As v0: a uniformly random design from `self.np_random`, or `reset(options={"design": ...})`.

    ## Episode End

    Truncation after `max_steps` steps (`truncated=True`, `terminated=False`), the step whose
    observation has time feature 0. The horizon is registered: `gym.make` wraps `TimeLimit` with
    `max_episode_steps` = 20, the default `max_steps`, so `env.spec.max_episode_steps` states it
    and both truncate at the same step. The env truncates by itself too (so it is complete
    without `gym.make`). For another horizon pass both, `gym.make(id, max_steps=k,
    max_episode_steps=k)`: a `max_steps` above the `TimeLimit` would be cut before its time
    feature reaches 0 (the single env cannot see its wrapper, so that is not checked here; the
    vector twin, which gymnasium hands `max_episode_steps`, refuses it).

    ## Info

    v0's keys (including `"cost"`, `"feasible"` and `"constraints"`), plus `"steps_left"`, the
    int max_steps − t (t steps taken).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import mount_env
    >>> env = gym.make("mount_env/EngineMountRefine-v1", problem="i4-car")
    >>> env.spec.max_episode_steps, env.observation_space.shape
    (20, (48,))

    ```

    As v0 (`engine`, `design_space`, `max_steps` = 20, `max_step` = 0.1, `render_mode`,
    `reward_weights`, `reward`, `problem`); the vector twin also takes `max_episode_steps`
    (gymnasium passes the registered 20), which must be None or ≥ `max_steps`.

    ## Vectorized environment

    `gym.make_vec("mount_env/EngineMountRefine-v1", num_envs=N)` gives
    :class:`EngineMountRefineV1VectorEnv`, equal for equal seeds to N single environments with
    same-step autoreset, in one batched evaluation per step.

    ## Version History

    * v1: observation adds constraint slacks and the fraction of steps left; horizon registered.
    * v0: Initial version.
    """

    # __init__ is v0's: the same arguments, max_steps defaulting to HORIZON

    @staticmethod
    def _observation_space_of(problem: Problem) -> spaces.Box:
        return _observation_space(problem.space, problem.n_constraints)

    def _observe(
        self, normalized: np.ndarray, batch: dict[str, Any], steps: np.ndarray
    ) -> np.ndarray:
        return _v1_observations(self, normalized, batch, steps)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        info["steps_left"] = self.max_steps - self._steps
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        info["steps_left"] = self.max_steps - self._steps
        return obs, reward, terminated, truncated, info


class EngineMountRefineV1VectorEnv(EngineMountRefineVectorEnv):
    """N copies of :class:`EngineMountRefineV1Env` sharing one batched evaluation per step.

    Equal, for equal seeds and actions, to N ``gym.make("mount_env/EngineMountRefine-v1")`` with
    same-step autoreset. ``max_episode_steps`` is what ``gymnasium.make_vec`` hands a vector entry
    point from the spec (20 unless given); it must be None or at least ``max_steps``, the horizon
    at which this environment truncates.
    """

    def __init__(
        self,
        num_envs: int = 1,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        max_steps: int = HORIZON,
        max_step: float = 0.1,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        reward: str = "value",
        max_episode_steps: int | None = None,
    ) -> None:
        super().__init__(
            num_envs,
            engine,
            design_space,
            max_steps,
            max_step,
            render_mode,
            reward_weights,
            problem,
            reward,
        )
        _check_max_episode_steps(max_episode_steps, self.max_steps)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)

    _observation_space_of = staticmethod(EngineMountRefineV1Env._observation_space_of)
    _observe = EngineMountRefineV1Env._observe

    def _steps_left(self, mask: np.ndarray) -> dict[str, np.ndarray]:
        left = np.where(mask, self.max_steps - self._steps, 0).astype(np.int64)
        return {"steps_left": left}

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, infos = super().reset(seed=seed, options=options)  # checks options["reset_mask"]
        mask = (options or {}).get("reset_mask", np.ones(self.num_envs, dtype=np.bool_))
        return obs, merge_infos(infos, self._steps_left(mask), mask)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, rewards, terminated, truncated, infos = super().step(actions)
        every = np.ones(self.num_envs, dtype=np.bool_)
        infos = merge_infos(infos, self._steps_left(every), every)
        if truncated.any():  # the ended episodes' last infos: no step left
            zeros = {"steps_left": np.zeros(self.num_envs, dtype=np.int64)}
            infos["final_info"] = merge_infos(infos["final_info"], zeros, truncated)
        return obs, rewards, terminated, truncated, infos
