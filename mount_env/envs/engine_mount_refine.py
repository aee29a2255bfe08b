"""EngineMountRefine-v0: refine a mount design step by step, rewarded by −D in µm at every step."""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from ..design import DesignSpace
from ..engine import EngineSpec
from ..problems import Problem
from ._core import (
    CONTEXT_FIELDS,
    MountEnvBase,
    MountVectorEnvBase,
    check_actions,
    check_start_designs,
    context_reference,
    engine_context,
    merge_infos,
    peak_observation,
    resolve_problem,
    row,
    scatter,
    take,
)

__all__ = ["EngineMountRefineEnv", "EngineMountRefineVectorEnv"]

DEFAULT_MAX_STEPS = 20
"""The default ``max_steps`` (the episode's horizon) of EngineMountRefine-v0 and -v1."""


def _check_refine_args(max_steps: Any, max_step: Any) -> None:
    if isinstance(max_steps, bool) or not isinstance(max_steps, numbers.Integral) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    if (
        isinstance(max_step, bool)
        or not isinstance(max_step, numbers.Real)
        or not (np.isfinite(max_step) and 0.0 < max_step <= 2.0)
    ):
        raise ValueError(
            f"max_step must be a finite number in (0, 2] (a move in normalised units per step), "
            f"got {max_step!r}"
        )


def _observation_space(design_space: DesignSpace) -> spaces.Box:
    size = len(CONTEXT_FIELDS) + design_space.dim + design_space.n_mounts
    return spaces.Box(-1.0, 1.0, (size,), dtype=np.float32)


def _observations(
    context: np.ndarray, normalized: np.ndarray, mount_peaks_um: np.ndarray
) -> np.ndarray:
    """(B, 8 + d + n_mounts) float32: context, current normalised design, normalised peaks."""
    n = normalized.shape[0]
    return np.concatenate(
        [
            np.broadcast_to(context, (n, context.shape[0])),
            normalized.astype(np.float32),
            peak_observation(mount_peaks_um),
        ],
        axis=1,
    )


def _without_reward(batch: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in batch.items() if key != "reward_terms"}


class EngineMountRefineEnv(MountEnvBase):
    """
    ## Description

    The engine-mount problem of `EngineMount-v0` (docs/model.md) as a sequential task: start from a
    design and improve it by bounded moves, as a designer or a local optimiser would. Each step
    changes every normalised design variable by at most `max_step` and is rewarded by the new
    design's reward (−D for the paper; −penalized of `problem=`, see `EngineMount-v0`), so the
    return favours reaching a good design quickly and staying there.

    ## Action Space

    `Box(-1, 1, (22,), float32)`: a move. The new normalised design is
    `clip(current + max_step * clip(action, -1, 1), -1, 1)`, mapped to the physical design by the
    design space (see `EngineMount-v0` for the 22 variables and their bounds). Finite values
    outside [−1, 1] are clipped; NaN or infinite entries and a wrong shape raise `ValueError`.

    ## Observation Space

    `Box(-1, 1, (8 + d + n_mounts,), float32)`, (33,) for the paper, in three parts:

    | Num   | Observation                                                                   |
    |-------|-------------------------------------------------------------------------------|
    | 0–7   | engine context, log(p / p_paper) / log 4 clipped (see `EngineMount-v0`)       |
    | 8–29  | the current normalised design (the physical design is `info["design"]`)       |
    | 30–32 | per-mount peaks, log10(D_i / 100 µm) / 1.5 clipped: 0 at 100 µm, ±1 at ×10^±1.5 |

    The peaks use a log scale because good designs differ by a few µm near 90 µm while random
    designs reach 1.4 mm.

    ## Rewards

    At every step, Σ_k w_k · term_k over `info["reward_terms"]` (see `EngineMount-v0`): by
    default −penalized of the new design (−D in micrometres for the paper). The observed per-mount
    peaks are displacements D_i whatever the problem's objective (worst case over its scenarios).

    ## Starting State

    A uniformly random design drawn from `self.np_random`, or the physical design given by
    `reset(options={"design": design})`, which must be finite, of shape (22,) and inside the
    design space (else `ValueError`).

    ## Episode End

    Truncation after `max_steps` steps (`truncated=True`, `terminated=False`): there is no goal
    state, only a budget.

    ## Info

    After `step`: the keys of `EngineMount-v0` (`"design"`, `"value"`, `"penalized"`,
    `"feasible"`, `"constraints"`, `"mount_peaks_um"`, `"D_um"`, `"natural_frequencies_hz"`,
    `"rigid_body_modes"`, `"reward_terms"`). `reset` returns the same keys for the start design,
    without `"reward_terms"`.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import mount_env
    >>> env = gym.make("mount_env/EngineMountRefine-v0", max_steps=20, max_step=0.1)
    >>> obs, info = env.reset(seed=0, options={"design": mount_env.PAPER_DESIGNS["paper-run-1"]})

    ```

    | Parameter        | Type           | Default        | Description                       |
    |------------------|----------------|----------------|-----------------------------------|
    | `engine`         | `EngineSpec`   | `PAPER_ENGINE` | the engine and its mount rubber   |
    | `design_space`   | `DesignSpace`  | `PAPER_SPACE`  | maps designs to [−1, 1]           |
    | `max_steps`      | `int`          | `20`           | steps per episode (≥ 1)           |
    | `max_step`       | `float`        | `0.1`          | largest move per variable, (0, 2] |
    | `render_mode`    | `str` or None  | `None`         | `"rgb_array"` or `"human"`        |
    | `reward_weights` | `dict` or None | 1.0 each       | weights of `reward_terms`         |
    | `reward`         | `str`          | `"value"`      | or `"log"`, `"normalized"`        |
    | `problem`        | `str`, `Problem` or None | `"paper"` | the problem (not with `engine`) |

    `engine` and `design_space` may also be mappings of their fields, as `env.spec.to_json()`
    writes them; a problem given by name round-trips through the spec, a `Problem` object does
    not serialise.

    ## Vectorized environment

    `gym.make_vec("mount_env/EngineMountRefine-v0", num_envs=N)` gives
    :class:`EngineMountRefineVectorEnv`: one batched evaluation per step for all N designs and
    for the start designs of the sub-environments it autoresets (`AutoresetMode.SAME_STEP`).

    ## Version History

    * v0: Initial version.
    """

    def __init__(
        self,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        max_step: float = 0.1,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        reward: str = "value",
    ) -> None:
        _check_refine_args(max_steps, max_step)
        resolved = resolve_problem(problem, engine, design_space)
        self._setup(resolved, render_mode, reward_weights, reward)
        self.max_steps = int(max_steps)
        self.max_step = float(max_step)
        self.observation_space = self._observation_space_of(resolved)
        self._context = engine_context(self.engine, context_reference(problem, resolved))
        self._normalized: np.ndarray | None = None
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options) if options else {}
        design = options.pop("design", None)
        if options:
            raise ValueError(f"options may only hold 'design', got extra keys {list(options)}")
        if design is None:
            normalized = self.np_random.uniform(-1.0, 1.0, size=self.design_space.dim)[None]
            designs = self.design_space.to_physical(normalized)
        else:
            designs = check_start_designs(design, self.design_space)
            normalized = np.clip(self.design_space.to_normalized(designs), -1.0, 1.0)
        batch, _ = self._evaluate(designs)
        self._normalized = normalized[0]
        self._design = designs[0].copy()
        self._steps = 0
        obs = self._observe(normalized, batch, np.zeros(1, dtype=np.int64))[0]
        if self.render_mode == "human":
            self.render()
        return obs, row(_without_reward(batch), 0)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._normalized is None:
            raise ResetNeeded("Call reset before step (EngineMountRefine-v0 needs a start design)")
        move = check_actions(action, self.action_space.shape)
        normalized = np.clip(self._normalized + self.max_step * move, -1.0, 1.0)[None]
        batch, rewards = self._evaluate(self.design_space.to_physical(normalized))
        self._normalized = normalized[0]
        self._design = batch["design"][0].copy()
        self._steps += 1
        obs = self._observe(normalized, batch, np.full(1, self._steps, dtype=np.int64))[0]
        if self.render_mode == "human":
            self.render()
        truncated = self._steps >= self.max_steps
        return obs, float(rewards[0]), False, truncated, row(batch, 0)

    @staticmethod
    def _observation_space_of(problem: Problem) -> spaces.Box:
        """The observation space on ``problem``; overridden, with :meth:`_observe`, by v1."""
        return _observation_space(problem.space)

    def _observe(
        self, normalized: np.ndarray, batch: dict[str, Any], steps: np.ndarray
    ) -> np.ndarray:
        """Observations (B, size) of designs (B, d) after ``steps`` (B,) steps of their episodes;
        the hook through which EngineMountRefine-v1 adds its slacks and time feature."""
        return _observations(self._context, normalized, batch["mount_peaks_um"])

    def _caption(self) -> str:
        return f"{super()._caption()}  step {self._steps}/{self.max_steps}"


class EngineMountRefineVectorEnv(MountVectorEnvBase):
    """N copies of :class:`EngineMountRefineEnv` sharing one batched evaluation per step.

    Equal, for equal seeds and actions, to ``SyncVectorEnv`` over N ``EngineMountRefineEnv`` with
    ``autoreset_mode=AutoresetMode.SAME_STEP``. ``reset(options={"design": ...})`` takes one
    design (22,) for all sub-environments or one per sub-environment (N, 22).
    """

    def __init__(
        self,
        num_envs: int = 1,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        max_step: float = 0.1,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        reward: str = "value",
    ) -> None:
        _check_refine_args(max_steps, max_step)
        resolved = resolve_problem(problem, engine, design_space)
        self._setup(
            num_envs,
            resolved,
            render_mode,
            reward_weights,
            self._observation_space_of(resolved),
            reward,
        )
        design_space = resolved.space
        self.max_steps = int(max_steps)
        self.max_step = float(max_step)
        self._context = engine_context(self.engine, context_reference(problem, resolved))
        self._normalized = np.zeros((self.num_envs, design_space.dim))
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._started = False

    def _draw_starts(self, mask: np.ndarray) -> np.ndarray:
        """Uniform normalised start designs for the masked sub-environments, each from its rng."""
        d = self.design_space.dim
        draws = [self._rng(i).uniform(-1.0, 1.0, size=d) for i in np.flatnonzero(mask)]
        return np.array(draws).reshape(len(draws), d)

    def _start(self, mask: np.ndarray, normalized: np.ndarray, batch: dict[str, Any]) -> None:
        self._normalized[mask] = normalized
        self._designs[mask] = batch["design"]
        self._has_design[mask] = True
        self._steps[mask] = 0
        self._observations[mask] = self._observe(normalized, batch, self._steps[mask])

    _observation_space_of = staticmethod(EngineMountRefineEnv._observation_space_of)
    _observe = EngineMountRefineEnv._observe

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        mask, options = self._reset_mask(seed, options)
        design = options.pop("design", None)
        if options:
            raise ValueError(f"options may only hold 'design', got extra keys {list(options)}")
        if design is None:
            normalized = self._draw_starts(mask)
            designs = self.design_space.to_physical(normalized)
        else:
            designs = check_start_designs(design, self.design_space, batch=self.num_envs)
            designs = np.broadcast_to(designs, (self.num_envs, designs.shape[1]))[mask]
            normalized = np.clip(self.design_space.to_normalized(designs), -1.0, 1.0)
        batch, _ = self._evaluate(designs)
        batch = _without_reward(batch)
        self._start(mask, normalized, batch)
        self._started = True
        return self._observations.copy(), merge_infos({}, scatter(batch, mask), mask)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise ResetNeeded("Call reset before step (EngineMountRefine-v0 needs start designs)")
        move = self._check_batch_actions(actions)
        normalized = np.clip(self._normalized + self.max_step * move, -1.0, 1.0)
        self._steps += 1
        done = self._steps >= self.max_steps
        starts = self._draw_starts(done)
        # One batched evaluation for the N moved designs and the autoreset start designs.
        n = self.num_envs
        designs = self.design_space.to_physical(
            np.concatenate([normalized, starts]) if done.any() else normalized
        )
        everything, all_rewards = self._evaluate(designs)
        batch, rewards = take(everything, slice(0, n)), all_rewards[:n]
        observations = self._observe(normalized, batch, self._steps)
        self._normalized[:] = normalized
        self._designs[:] = batch["design"]
        self._observations[:] = observations
        infos = self._final_infos({}, observations, batch, done)
        infos = merge_infos(infos, batch, ~done)
        if done.any():
            reset_batch = _without_reward(take(everything, slice(n, None)))
            self._start(done, starts, reset_batch)
            infos = merge_infos(infos, scatter(reset_batch, done), done)
        return (
            self._observations.copy(),
            rewards,
            np.zeros(n, dtype=np.bool_),
            done,
            infos,
        )
