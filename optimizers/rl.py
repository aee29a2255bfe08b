"""Reinforcement learning as black-box search: stable-baselines3's PPO and SAC.

The agent trains on the environment (or, for a plain objective, on a one-step environment whose
action is the point and whose observation is constant) for budget − 1 steps; the last evaluation
is the final deterministic policy's action. So the environment steps are exactly the budget, and
the result is the best design seen in training, with the final policy reported in ``extra``.
On a constrained design environment every training step is recorded with its constraints, as the
environment's ``constrained_batch`` scores it (:class:`~optimizers.runner.BudgetedEnv`), so the
result reports feasibility whatever ``n_envs``.

On a sequential environment (``EngineMountRefine-v0``: the action is a move, not a design) the
agent trains on its steps all the same; the runner then reports the best design *visited*
(``info["design"]``), and the final evaluation is one step of the final policy from a fresh reset.

With ``n_envs`` > 1 the agent trains on ``n_envs`` one-step environments at once over the
objective itself (:func:`objective_vec_env`): each step scores the ``n_envs`` actions in one
batched objective call (for a design environment, its ``reward_batch``), and the observation is a
constant, as in :class:`OneStepEnv`. The step that would pass the training steps is cut to them,
so the budget is spent exactly. A sequential environment (whose steps cannot be batched through
the objective) trains only with ``n_envs`` = 1.

SB3 seeds Python's, numpy's and torch's global generators from its ``seed``; those states are
saved and restored around the run, so a run leaves the caller's global random state as it was.
stable-baselines3 (and torch) are imported only when an RL run starts, inside that guard (SB3's
import draws from Python's ``random``).
"""

from __future__ import annotations

import abc
import functools
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from .base import BudgetedObjective, Optimizer, Option, global_random_kept
from .registry import register
from .runner import BudgetedEnv

__all__ = ["PPO", "SAC", "OneStepEnv", "objective_vec_env"]


class OneStepEnv(gym.Env):
    """A plain objective as an environment: one step per episode, reward = −value."""

    def __init__(self, objective: BudgetedObjective) -> None:
        self.objective = objective
        self.action_space = gym.spaces.Box(-1.0, 1.0, (objective.dim,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: Any) -> Any:
        value = float(self.objective(np.asarray(action, dtype=float).reshape(1, -1))[0])
        return np.zeros(1, dtype=np.float32), -value, True, False, {"value": value}


def objective_vec_env(objective: BudgetedObjective, n_envs: int, limit: int | None = None) -> Any:
    """``n_envs`` :class:`OneStepEnv` of ``objective`` as one SB3 ``VecEnv``, batched.

    It returns what ``DummyVecEnv([lambda: OneStepEnv(objective)] * n_envs)`` would (zero
    observations, reward −value, every step done, infos ``{"value", "TimeLimit.truncated",
    "terminal_observation"}``) but scores the ``n_envs`` actions in ONE objective call. After
    ``limit`` evaluations in all, the rows beyond it are not evaluated: they get reward 0 and no
    ``"value"``, for the step that crosses the limit is the last one an agent should take (the
    plugins' callback stops training there, before the step is stored).
    """
    return _objective_vec_env_class()(objective, n_envs, limit)


@functools.cache
def _objective_vec_env_class() -> type:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    class ObjectiveVecEnv(VecEnv):
        def __init__(self, objective: BudgetedObjective, n_envs: int, limit: int | None) -> None:
            self.objective = objective
            self.limit = limit
            self.evaluated = 0
            single = OneStepEnv(objective)
            super().__init__(n_envs, single.observation_space, single.action_space)
            self._actions: np.ndarray | None = None

        def reset(self) -> np.ndarray:
            self._reset_seeds()
            self._reset_options()
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return np.zeros((self.num_envs, 1), dtype=np.float32)

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self) -> Any:
            n = self.num_envs
            actions = np.asarray(self._actions, dtype=float).reshape(n, self.objective.dim)
            fit = n if self.limit is None else max(0, min(n, self.limit - self.evaluated))
            values = self.objective(actions[:fit]) if fit else np.empty(0)
            self.evaluated += fit
            rewards = np.zeros(n, dtype=np.float32)
            rewards[:fit] = -values
            infos: list[dict[str, Any]] = [
                {"TimeLimit.truncated": False, "terminal_observation": np.zeros(1, np.float32)}
                for _ in range(n)
            ]
            for i in range(fit):
                infos[i] = {"value": float(values[i]), **infos[i]}
            obs = np.zeros((n, 1), dtype=np.float32)
            return obs, rewards, np.ones(n, dtype=np.bool_), infos

        def close(self) -> None:
            pass

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            if attr_name == "render_mode":
                return [None for _ in self._get_indices(indices)]
            raise AttributeError(f"ObjectiveVecEnv has no sub-environment attribute {attr_name!r}")

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            raise NotImplementedError(f"ObjectiveVecEnv: set_attr({attr_name!r}) is not supported")

        def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any) -> Any:
            raise NotImplementedError(
                f"ObjectiveVecEnv: env_method({method_name!r}) is not supported"
            )

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

    return ObjectiveVecEnv


@contextmanager
def _isolated_global_state() -> Iterator[None]:
    """Save and restore the global RNGs SB3 seeds; one torch thread suits these tiny networks.

    Python's and numpy's states are saved before torch and SB3 are imported: SB3's first import
    draws from ``random``.
    """
    with global_random_kept():
        import torch

        torch_state = torch.get_rng_state()
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            yield
        finally:
            torch.set_rng_state(torch_state)
            torch.set_num_threads(threads)


_COMMON: dict[str, Option] = {
    "learning_rate": Option(3e-4, "Adam learning rate", "float", low=0.0, low_open=True),
    "net_arch": Option((32, 32), "hidden layer sizes of policy and value networks", "ints"),
    "n_envs": Option(
        1,
        "parallel one-step environments; their actions are scored in one batched call",
        "int",
        low=1,
    ),
}


class _StableBaselines(Optimizer):
    """Train an SB3 agent for budget − 1 steps, then spend the last step on its final policy."""

    kind = "rl"

    @abc.abstractmethod
    def _model(self, env: gym.Env, seed: int, train_steps: int) -> Any:
        """The SB3 model, built on ``env`` with ``seed``."""

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        with _isolated_global_state():
            self._optimize(objective, env)

    def _optimize(self, objective: BudgetedObjective, env: Any) -> None:
        from stable_baselines3.common.callbacks import BaseCallback

        class StopAfter(BaseCallback):
            def __init__(self, steps: int) -> None:
                super().__init__()
                self.steps = steps

            def _on_step(self) -> bool:
                return self.num_timesteps < self.steps

        n_envs = self.config["n_envs"]
        train_steps = self.budget - 1
        if n_envs > 1:
            if objective.designs_from_steps:
                raise objective._fail(
                    ValueError(
                        f"{self.name}: option 'n_envs'={n_envs} needs a design environment or a "
                        "plain objective (its actions scored in one batched call); on a "
                        "sequential environment, whose steps are moves, use n_envs=1"
                    )
                )
            train_env: Any = objective_vec_env(objective, n_envs, limit=train_steps)
        elif env is not None:
            train_env = BudgetedEnv(env, objective)
        else:
            train_env = OneStepEnv(objective)
        seed = int(self.rng.integers(2**31 - 1))
        self.extra["training_steps"] = train_steps
        model = self._model(train_env, seed, train_steps)
        if train_steps > 0:
            model.learn(total_timesteps=train_steps, callback=StopAfter(train_steps))
        if n_envs > 1:
            obs = np.zeros(1, dtype=np.float32)
        else:
            obs, _ = train_env.reset()
        action, _ = model.predict(obs, deterministic=True)
        action = np.clip(np.asarray(action, dtype=float).reshape(1, -1), -1.0, 1.0)
        self.extra["final_action"] = action[0].tolist()
        if objective.designs_from_steps:  # a move: step it, and report the design it reaches
            _, reward, *_, info = train_env.step(action[0])
            self.extra["final_design"] = np.asarray(info["design"], dtype=float).ravel().tolist()
            self.extra["final_value"] = -float(reward)
            return
        self.extra["final_design"] = (
            None
            if objective.to_physical is None
            else np.asarray(objective.to_physical(action), dtype=float)[0].tolist()
        )
        self.extra["final_value"] = float(objective(action)[0])


@register("ppo")
class PPO(_StableBaselines):
    """stable-baselines3 PPO; n_steps and batch_size shrink to fit a small budget."""

    description = "PPO (stable-baselines3) trained for the budget in environment steps"
    options: ClassVar[dict[str, Option]] = {
        **_COMMON,
        "n_steps": Option(64, "steps per rollout and environment", "int", low=2),
        "batch_size": Option(32, "minibatch size", "int", low=2),
        "n_epochs": Option(5, "optimisation epochs per rollout", "int", low=1),
        "ent_coef": Option(0.0, "entropy bonus", "float", low=0.0),
        "clip_range": Option(0.2, "PPO clipping", "float", low=0.0, low_open=True),
    }

    def _model(self, env: gym.Env, seed: int, train_steps: int) -> Any:
        from stable_baselines3 import PPO as SB3PPO

        c = self.config
        n_steps, batch_size, n_envs = c["n_steps"], c["batch_size"], c["n_envs"]
        if train_steps < n_steps * n_envs:  # a small budget: one rollout of it all, one batch
            n_steps = max(2, -(-train_steps // n_envs))
            batch_size = n_steps * n_envs
        self.extra.update(n_steps_used=n_steps, batch_size_used=batch_size)
        return SB3PPO(
            "MlpPolicy",
            env,
            learning_rate=c["learning_rate"],
            n_steps=n_steps,
            batch_size=batch_size,
            n_epochs=c["n_epochs"],
            ent_coef=c["ent_coef"],
            clip_range=c["clip_range"],
            policy_kwargs={"net_arch": list(c["net_arch"])},
            seed=seed,
            device="cpu",
            verbose=0,
        )


@register("sac")
class SAC(_StableBaselines):
    """stable-baselines3 SAC; learning_starts is capped at the training steps."""

    description = "SAC (stable-baselines3) trained for the budget in environment steps"
    options: ClassVar[dict[str, Option]] = {
        **_COMMON,
        "learning_starts": Option(100, "random steps before learning (capped)", "int", low=0),
        "batch_size": Option(64, "minibatch size", "int", low=1),
        "buffer_size": Option(
            None, "replay buffer; None holds the whole budget", "int", low=1, none_ok=True
        ),
        "tau": Option(0.005, "target network update rate", "float", low=0.0, high=1.0),
        "train_freq": Option(1, "environment steps between updates", "int", low=1),
        "gradient_steps": Option(1, "gradient steps per update", "int", low=1),
    }

    def _model(self, env: gym.Env, seed: int, train_steps: int) -> Any:
        from stable_baselines3 import SAC as SB3SAC

        c = self.config
        learning_starts = min(c["learning_starts"], train_steps)
        self.extra["learning_starts_used"] = learning_starts
        return SB3SAC(
            "MlpPolicy",
            env,
            learning_rate=c["learning_rate"],
            buffer_size=c["buffer_size"] or max(1, self.budget),
            learning_starts=learning_starts,
            batch_size=c["batch_size"],
            tau=c["tau"],
            train_freq=c["train_freq"],
            gradient_steps=c["gradient_steps"],
            policy_kwargs={"net_arch": list(c["net_arch"])},
            seed=seed,
            device="cpu",
            verbose=0,
        )
