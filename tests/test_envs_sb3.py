"""Stable-Baselines3 learns on EngineMount-v0, and the README section's examples run."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import mount_env

README_SECTION = Path(mount_env.__file__).parent / "envs" / "README_SECTION.md"
EVAL_SEED, EVAL_EPISODES = 123, 200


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


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.DOTALL)


@pytest.mark.timeout(120)
def test_readme_section_examples_run(capsys):
    blocks = _python_blocks(README_SECTION.read_text(encoding="utf-8"))
    assert len(blocks) == 3
    sb3 = blocks[-1]
    assert len([line for line in sb3.splitlines() if line.strip()]) <= 12
    for block in blocks:
        # Keep the training example short here; it is the same code with fewer steps.
        code = re.sub(r"total_timesteps=[\d_]+", "total_timesteps=256", block)
        exec(compile(code, str(README_SECTION), "exec"), {"__name__": "readme"})
    assert "PPO design: D =" in capsys.readouterr().out
