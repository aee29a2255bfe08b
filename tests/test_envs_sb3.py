"""Stable-Baselines3 learns on EngineMount-v0."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import mount_env  # noqa: F401  (registers the environments)

EVAL_SEED, EVAL_EPISODES = 123, 200


@pytest.mark.slow  # PPO training; seeded SB3 runs stay in make test (tests/test_sb3_adapter.py)
@pytest.mark.timeout(120)
def test_ppo_beats_a_uniformly_random_policy():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    # Rewards of order one keep PPO's value loss from swamping its clipped gradient.
    env = gym.wrappers.TransformReward(gym.make("mount_env/EngineMount-v0"), lambda r: r / 100.0)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=256,
        batch_size=64,
        n_epochs=10,
        learning_rate=1e-3,
        policy_kwargs={"log_std_init": -1.0},
        seed=0,
        device="cpu",
    )
    # Each policy answers the same EVAL_EPISODES observations; reward_batch scores the answers in
    # one batched call with the clipping and checks of step (raw reward, −D in µm).
    scorer = gym.make("mount_env/EngineMount-v0").unwrapped
    obs = np.repeat(scorer.reset(seed=EVAL_SEED)[0][None], EVAL_EPISODES, axis=0)

    def mean_reward(actions: np.ndarray) -> float:
        return float(scorer.reward_batch(actions).mean())

    def stochastic() -> float:
        model.set_random_seed(EVAL_SEED)
        return mean_reward(model.predict(obs, deterministic=False)[0])

    untrained = stochastic()
    model.learn(total_timesteps=4096)
    trained = stochastic()
    deterministic = mean_reward(model.predict(obs, deterministic=True)[0])
    uniform = mean_reward(np.random.default_rng(EVAL_SEED).uniform(-1, 1, (EVAL_EPISODES, 22)))
    assert trained > uniform and deterministic > uniform
    assert trained > untrained + 50.0  # it learnt, not merely started near the box centre
