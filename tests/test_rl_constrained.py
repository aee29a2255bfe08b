"""RL runs on constrained design environments: training steps and batched calls agree.

The truth is the environment's own ``constrained_batch``, the call ``optimizers.run`` scores every
non-RL search (and the RL final policy) with: each training step must be recorded as it would
score that action, constraints included, whatever ``n_envs``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mount_env  # noqa: F401  (registers the environments)
import optimizers
from optimizers import BudgetedObjective
from optimizers.runner import BudgetedEnv, env_objective

ENV = "mount_env/EngineMount-v0"


class NoInfo(gym.Wrapper):
    """The same environment, its step infos emptied: a design env that reports nothing."""

    def step(self, action: Any) -> Any:
        obs, reward, terminated, truncated, _ = self.env.step(action)
        return obs, reward, terminated, truncated, {}


def budgeted(env: gym.Env, budget: int) -> BudgetedObjective:
    return BudgetedObjective(
        env_objective(env, seed=0),
        env.action_space.shape[0],
        budget,
        point_dtype=env.action_space.dtype,
    )


@pytest.fixture(scope="module")
def admissible() -> gym.Env:
    return gym.make(ENV, problem="paper-admissible")


@settings(max_examples=10)
@given(
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(1, 4),
    strip=st.booleans(),
)
def test_budgeted_env_records_steps_as_constrained_batch_scores_them(
    admissible: gym.Env, seed: int, steps: int, strip: bool
) -> None:
    env = NoInfo(admissible) if strip else admissible
    objective = budgeted(env, budget=steps + 1)
    wrapped = BudgetedEnv(env, objective)
    wrapped.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, objective.dim)).astype(np.float32)
    for action in actions:
        wrapped.step(action)
        wrapped.reset()
    truth = admissible.unwrapped.constrained_batch(actions)
    m = admissible.unwrapped.problem.n_constraints
    assert m > 0 and objective.n_constraints == m
    # the same arithmetic on the same float32 actions: one design at a time or in a batch
    np.testing.assert_allclose(objective.values, truth.penalized, rtol=1e-12)
    np.testing.assert_allclose(objective.objective_values, truth.value, rtol=1e-12)
    np.testing.assert_array_equal(objective.feasible, truth.feasible)
    # and a batched call after the steps is accepted: the m constraints did not change
    objective(actions[:1].astype(float))
    assert objective.evaluations == steps + 1


@pytest.mark.parametrize(
    ("name", "problem", "options"),
    [
        ("ppo", "paper-admissible", {"n_steps": 4, "batch_size": 4, "n_epochs": 1}),
        ("sac", "i4-car", {"learning_starts": 4, "batch_size": 4}),
    ],
)
def test_rl_run_on_a_constrained_env_with_one_env(
    name: str, problem: str, options: dict[str, Any]
) -> None:
    env = gym.make(ENV, problem=problem)
    budget = 9
    result = optimizers.run(name, env, budget=budget, seed=0, **options)  # n_envs=1, the default
    assert result.options["n_envs"] == 1
    m = env.unwrapped.problem.n_constraints
    assert result.evaluations == budget and result.n_constraints == m > 0
    assert result.feasible.shape == (budget,)
    # the final policy was scored by the same batched call as the training steps were recorded
    final = np.asarray([result.extra["final_action"]], dtype=np.float32)
    truth = env.unwrapped.constrained_batch(final)
    np.testing.assert_allclose(result.extra["final_value"], truth.penalized[0], rtol=1e-12)
    np.testing.assert_allclose(result.history[-1, 1], truth.penalized[0], rtol=1e-12)
    # the best feasible is what the record says it is
    if result.feasible_found:
        best = result.objective_values[result.feasible].min()
        assert result.best_feasible_value == best
