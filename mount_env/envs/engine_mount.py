"""EngineMount-v0: one design per episode for a problem (by default the paper's: −D in µm)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

from ..design import DesignSpace
from ..engine import EngineSpec
from ..problems import Problem
from ._core import (
    CONTEXT_FIELDS,
    MountEnvBase,
    MountVectorEnvBase,
    context_reference,
    engine_context,
    merge_infos,
    resolve_problem,
)

__all__ = ["EngineMountEnv", "EngineMountVectorEnv"]


def _context_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, (len(CONTEXT_FIELDS),), dtype=np.float32)


class EngineMountEnv(MountEnvBase):
    """
    ## Description

    A four-cylinder engine block sits on three elastomeric mounts (Ramachandran & Padmanaban,
    "Multibody Modelling of Engine and Minimization of Engine Mount Vibration using Ant Colony
    Algorithm Optimization"; the model is docs/model.md). Each episode is one design decision:
    place and orient the three mounts and choose the four balance-mass lead angles. The
    environment solves the harmonic steady state and rewards a small peak mount displacement
    D = max_i max_t ‖d_i(t)‖.

    It is a one-step (contextual bandit) problem, which makes it the common ground of black-box
    optimisers and RL agents: :meth:`reward_batch` scores a whole population in one batched call.

    With `problem=` (a name of `mount_env.problems.names()` or a `Problem`) the environment is
    that problem: its design space, its scenarios (the worst case over them is the value), its
    objective and its constraints. Without it, it is the `paper` problem, whose numbers are those
    of the environment before problems existed.

    ## Action Space

    `Box(-1, 1, (problem.dim,), float32)`, (22,) for the paper: the normalised design a, mapped
    to the physical design by the problem's design space, v = lo + (a + 1)(hi − lo)/2
    (docs/model.md §6). For the paper's space:

    | Num   | Design variables        | Physical range (PAPER_SPACE)          |
    |-------|-------------------------|---------------------------------------|
    | 0–8   | x₁ y₁ z₁ … x₃ y₃ z₃ (m) | x 0.20–0.50, y 0.00–0.20, z −0.10–0.30 |
    | 9–17  | θx₁ θy₁ θz₁ … θz₃ (°)   | −10 – +10                             |
    | 18–21 | α₁ … α₄ lead angles (°) | −180 – +180                           |

    Finite values outside [−1, 1] are clipped to it. NaN or infinite entries, non-numeric
    actions and a wrong shape raise `ValueError`.

    ## Observation Space

    `Box(-1, 1, (8,), float32)`: the context of the (first scenario's) engine, so that policies
    trained here and on
    `EngineMountRandomized-v0` read the same vector. Entry j is log(p_j / p_j,paper) / log 4,
    clipped to [−1, 1], for the parameters p = (speed, rotating mass, reciprocating mass, gas
    pressure, mount stiffness k_x, k_y, k_z, mount damping β_d). It is constant for a fixed engine
    (zeros for `PAPER_ENGINE`).

    ## Rewards

    The reward is Σ_k w_k · term_k over `info["reward_terms"]`, the terms that
    :meth:`reward_terms` computes from the problem's evaluation: `value` = −(the problem's value
    in its display units, the worst case over its scenarios) and `penalty` = −(the problem's
    constraint penalty, `penalized − value`, 0 on a feasible design). With the default weights
    (1, 1) the reward is −`problem.evaluate(design).penalized`; for the paper, −D in µm (random
    designs score about −100 to −1400, the paper's Table 4 designs about −93). Subclass and
    override `reward_terms` (and `reward_term_names`, `default_reward_weights`) to shape it.

    `reward=` puts that sum W on another scale (`mount_env.envs.REWARD_MODES`): `"value"` (the
    default) is W itself; `"log"` is −log(−W), −log(penalized) by default; `"normalized"` is
    (log m − log(−W)) / (log m − log b), 0 at the median m of 1024 seeded random designs and 1 at
    the problem's best-known value b, so rewards are of order one on every problem (about −0.3
    to 1 for random designs to the best known). Whatever the scale, `info["cost"]` is the
    constraint violation Σ_j max(0, g_j) and `info["feasible"]` whether it is 0 (the
    constrained-MDP convention), so a safe-RL method can use the constraints instead of the
    penalty.

    ## Starting State

    Nothing to start from: `reset` returns the context; the design is the first action.

    ## Episode End

    Termination after the single step (`terminated=True`, `truncated=False`). Stepping again
    without `reset` simply evaluates another design.

    ## Info

    After `step`: `"design"` (physical, float64 (d,)), `"value"` (the problem's value, display
    units), `"penalized"`, `"feasible"` (bool), `"cost"` (Σ_j max(0, g_j), 0.0 when feasible),
    `"constraints"` (dict of g by constraint name,
    g <= 0 feasible; `env.unwrapped.constraint_names` lists them), `"mount_peaks_um"` (D_i,
    (n_mounts,)) and `"D_um"` (float, both the worst case over the scenarios),
    `"natural_frequencies_hz"` (six undamped modes, (6,)), `"rigid_body_modes"` (bool (6,): True
    for a mode the mounts leave free, e.g. all three mounts at one point, whose frequency is
    rounding noise; both of the first scenario) and `"reward_terms"` (dict of named terms).
    `reset` returns an empty info.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import mount_env
    >>> env = gym.make("mount_env/EngineMount-v0", render_mode="rgb_array")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    ```

    | Parameter        | Type                 | Default        | Description                     |
    |------------------|----------------------|----------------|---------------------------------|
    | `engine`         | `EngineSpec`         | `PAPER_ENGINE` | the engine and its mount rubber |
    | `design_space`   | `DesignSpace`        | `PAPER_SPACE`  | maps actions to designs         |
    | `render_mode`    | `str` or None        | `None`         | `"rgb_array"` or `"human"`      |
    | `reward_weights` | `dict` or None       | 1.0 each       | weights of `reward_terms`       |
    | `problem`        | `str`, `Problem`, None | `"paper"`    | the problem (not with `engine`) |
    | `reward`         | `str`                | `"value"`      | or `"log"`, `"normalized"`      |

    `engine=`/`design_space=` build a one-scenario, unconstrained problem of D; they cannot be
    combined with `problem=`. They may also be mappings of their fields (what
    `env.spec.to_json()` writes), so `gym.make(EnvSpec.from_json(env.spec.to_json()))` rebuilds
    the same environment; an unknown key raises `ValueError`. A problem given by name round-trips
    through the spec too; a `Problem` object given directly does not serialise (register it and
    pass its name). The action that gives a physical design `v` (such as
    `mount_env.PAPER_DESIGNS["paper-run-1"]`) is `env.unwrapped.design_space.to_normalized(v)`.

    `env.unwrapped.reward_batch(actions)` returns the rewards (n,) of actions (n, d), checked and
    clipped as in `step`, in one batched evaluation and without touching the environment's state;
    `env.unwrapped.constrained_batch(actions)` returns the problem's value, constraints and
    `penalized` = −reward as an `optimizers.ConstrainedValues`, which `optimizers.run` hands to
    constraint-handling optimisers.

    ## Vectorized environment

    `gym.make_vec("mount_env/EngineMount-v0", num_envs=N, vectorization_mode="vector_entry_point")`
    gives :class:`EngineMountVectorEnv`, which evaluates all N designs in one call and autoresets
    in the same step (`AutoresetMode.SAME_STEP`), so no step is wasted on a reset.

    ## Version History

    * v0: Initial version. `reward=` and `info["cost"]` were added without changing the default
      rewards, observations or actions.
    """

    _env_name = "EngineMount-v0"

    def __init__(
        self,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        reward: str = "value",
    ) -> None:
        resolved = resolve_problem(problem, engine, design_space)
        self._setup(resolved, render_mode, reward_weights, reward)
        self.observation_space = _context_space()
        self._reference = context_reference(problem, resolved)
        self._context = engine_context(self.engine, self._reference)

    def _draw_scenarios(self, rng: np.random.Generator) -> dict[str, Any]:
        """The hook a randomized environment overrides to draw this episode's engines with
        ``rng`` at reset (setting ``_scenarios``, ``engine`` and ``_context``); returns the reset
        info. Here the problem's scenarios are fixed: nothing to draw."""
        return {}

    def _episode_info(self) -> dict[str, Any]:
        """What the step info adds about the episode's engines (the randomized env's factors)."""
        return {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options:
            raise ValueError(
                f"options must be empty for {self._env_name}, got keys {list(options)}"
            )
        info = self._draw_scenarios(self.np_random)
        self._design = None
        if self.render_mode == "human":
            self.render()
        return self._context.copy(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        return self._design_step(action, self._episode_info())

    def reward_batch(self, actions: np.ndarray) -> np.ndarray:
        """Rewards (n,) of actions (n, d), clipped and checked as in ``step``; state untouched."""
        return self._rewards_only(actions)

    def constrained_batch(self, actions: np.ndarray) -> Any:
        """The problem's value (n,), constraints (n, m) and ``penalized`` = −reward (n,) of
        actions (n, d), an ``optimizers.ConstrainedValues``; state untouched."""
        return self._constrained_only(actions)


class EngineMountVectorEnv(MountVectorEnvBase):
    """N copies of :class:`EngineMountEnv` evaluated in one batched call per step.

    Equal, for equal seeds and actions, to ``SyncVectorEnv`` over N ``EngineMountEnv`` with
    ``autoreset_mode=AutoresetMode.SAME_STEP``: every step is terminal, so every step returns the
    rewards of N real evaluations, the step infos under ``infos["final_info"]`` and the (constant)
    context as the next observation.
    """

    _env_name = "EngineMount-v0"

    def __init__(
        self,
        num_envs: int = 1,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        reward: str = "value",
    ) -> None:
        resolved = resolve_problem(problem, engine, design_space)
        self._setup(num_envs, resolved, render_mode, reward_weights, _context_space(), reward)
        self._reference = context_reference(problem, resolved)
        self._observations[:] = engine_context(self.engine, self._reference)

    def _draw_scenarios_batch(self, mask: np.ndarray) -> dict[str, Any]:
        """The hook of :meth:`EngineMountEnv._draw_scenarios` for the masked sub-environments
        (each from its own generator, in one vectorised pass); returns a batch of infos."""
        return {}

    def _episode_scenarios(self) -> list[tuple[EngineSpec, ...]] | None:
        """Each sub-environment's scenarios for this step (None: the problem's, shared)."""
        return None

    def _episode_batch(self) -> dict[str, Any]:
        return {}

    def _evaluate_actions(self, normalized: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
        """The step's info batch and rewards (N,) for checked, clipped actions (N, action dim)
        (a family of problems overrides it: one evaluation per member present)."""
        return self._evaluate(self.design_space.to_physical(normalized), self._episode_scenarios())

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        mask, options = self._reset_mask(seed, options)
        if options:
            raise ValueError(
                f"options must be empty for {self._env_name}, got keys {list(options)}"
            )
        self._has_design[mask] = False
        reset_batch = self._draw_scenarios_batch(mask)
        return self._observations.copy(), merge_infos({}, reset_batch, mask)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        normalized = self._check_batch_actions(actions)
        batch, rewards = self._evaluate_actions(normalized)
        batch.update(self._episode_batch())
        done = np.ones(self.num_envs, dtype=np.bool_)
        infos = self._final_infos({}, self._observations, batch, done)
        self._designs[:] = batch["design"]
        self._has_design[:] = True
        self._after_step()
        infos = merge_infos(infos, self._draw_scenarios_batch(done), done)
        return (
            self._observations.copy(),
            rewards,
            done,
            np.zeros(self.num_envs, dtype=np.bool_),
            infos,
        )

    def _after_step(self) -> None:
        """Called after a step's evaluation, before the autoreset draws (rendering keeps the
        engines the designs were evaluated on)."""
