"""The training-signal check (issue 28): every shipped (environment, reward, hyperparameter file)
combination gives rewards that vary and are not clipped, and the combination the RL table was
trained on before (``reward="log"`` under ``VecNormalize(norm_reward=True)``) is refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mount_env import hyperparams
from mount_env.benchmark import rl_baselines as rb
from mount_env.training_signal import (
    MAX_CLIPPED_SHARE,
    SignalError,
    SignalReport,
    check_signal,
    check_zoo_signal,
    reward_clip,
    rollout_rewards,
)

SHIPPED = [(algo, env_id) for algo in hyperparams.ALGORITHMS for env_id in hyperparams.load(algo)]
"""Every entry of the shipped zoo files, each with the env_kwargs (and so the reward) it names."""

CLIPPED_ENTRY = {"n_envs": 16, "n_steps": 64, "normalize": {"norm_obs": False, "norm_reward": True}}
"""The normalisation the RL table's PPO and SAC trained under before issue 28."""


def _family_kwargs(family: str, reward: str) -> dict:
    return {**rb.RLBaselineSettings(family=family).env_kwargs(rb.TRAIN_RANGES), "reward": reward}


@pytest.mark.parametrize(("algo", "env_id"), SHIPPED)
def test_every_shipped_zoo_entry_gives_a_signal_that_trains(algo, env_id):
    entry = hyperparams.load(algo)[env_id]
    report = check_zoo_signal(env_id, entry, seed=3)
    assert report.clipped_share <= MAX_CLIPPED_SHARE and report.std > 0


@pytest.mark.parametrize("family", list(rb.FAMILIES))
@pytest.mark.parametrize("algo", rb.ALGORITHMS)
def test_the_rl_tables_families_train_on_a_signal_that_varies(family, algo):
    """As rl_baselines.train_sb3 builds them: the zoo entry's n_envs and normalize, its reward,
    the family's members and training ranges."""
    entry = rb.zoo_hyperparameters(algo)
    report = check_zoo_signal(
        rb.ENV_ID, entry, _family_kwargs(family, rb.zoo_reward(entry)), seed=1
    )
    assert report.clipped_share == 0.0 and report.std > 1e-3


@pytest.mark.parametrize(
    ("env_id", "env_kwargs"),
    [
        ("mount_env/EngineMount-v0", {"problem": "i4-car", "reward": "log"}),
        ("mount_env/EngineMount-v0", {"problem": "paper", "reward": "log"}),
        (rb.ENV_ID, _family_kwargs("i4-car", "log")),
        (rb.ENV_ID, _family_kwargs("cars", "log")),
    ],
)
def test_log_rewards_under_vecnormalize_are_refused_as_clipped(env_id, env_kwargs):
    with pytest.raises(SignalError, match=r"clipped at ±10") as caught:
        check_zoo_signal(env_id, CLIPPED_ENTRY, env_kwargs)
    assert "do not vary" in str(caught.value) and "reward='log'" in str(caught.value)


def test_the_check_sees_the_rewards_the_learner_sees():
    """rollout_rewards returns what VecNormalize hands on (against a replay of the same raw
    rewards through SB3's own running statistics), and reward_clip finds it in the chain."""
    from stable_baselines3.common.vec_env import VecNormalize

    from mount_env.sb3 import make_vec_env

    raw_env = make_vec_env("mount_env/EngineMount-v0", 4, seed=0, problem="i4-car")
    raw = rollout_rewards(raw_env, 8, seed=5)
    wrapped = VecNormalize(
        make_vec_env("mount_env/EngineMount-v0", 4, seed=0, problem="i4-car"), norm_obs=False
    )
    seen = rollout_rewards(wrapped, 8, seed=5)
    assert reward_clip(wrapped) == 10.0 and reward_clip(raw_env) is None
    replay = VecNormalize(make_vec_env("mount_env/EngineMount-v0", 4, seed=0), norm_obs=False)
    expected = []
    for row in raw:  # every step ends its episode: the discounted return is the reward itself
        replay.ret_rms.update(row)
        expected.append(np.clip(row / np.sqrt(replay.ret_rms.var + replay.epsilon), -10, 10))
    np.testing.assert_allclose(seen, np.array(expected), rtol=1e-5)


@settings(max_examples=60, deadline=None)
@given(
    mean=st.floats(-1e4, 1e4),
    std=st.floats(0.0, 1e3),
    clipped=st.floats(0.0, 1.0),
)
def test_a_report_names_each_problem_at_its_stated_threshold(mean, std, clipped):
    report = SignalReport(rewards=100, mean=mean, std=std, clip=10.0, clipped_share=clipped)
    found = " ".join(report.problems())
    assert ("do not vary" in found) == (std < 1e-3 * max(1.0, abs(mean)))
    assert ("clipped" in found) == (clipped > MAX_CLIPPED_SHARE)


def test_a_constant_policy_gives_a_constant_signal_and_is_refused():
    """Actions outside the box are clipped to it (as SB3 clips them): 5.0 plays the same corner
    design as 1.0, every step the same reward, which the check refuses."""
    from mount_env.sb3 import make_vec_env

    corner = rollout_rewards(
        make_vec_env("mount_env/EngineMount-v0", 2, seed=0),
        3,
        policy=lambda obs: np.full((2, 22), 1.0),
    )
    outside = rollout_rewards(
        make_vec_env("mount_env/EngineMount-v0", 2, seed=0),
        3,
        policy=lambda obs: np.full((2, 22), 5.0),
    )
    np.testing.assert_array_equal(corner, outside)
    with pytest.raises(SignalError, match="do not vary"):
        check_signal(
            make_vec_env("mount_env/EngineMount-v0", 2, seed=0),
            3,
            policy=lambda obs: np.full((2, 22), 5.0),
        )
    with pytest.raises(ValueError, match="steps must be an integer >= 1, got 0"):
        rollout_rewards(make_vec_env("mount_env/EngineMount-v0", 2, seed=0), 0)


def test_the_rl_table_refuses_to_train_on_a_clipped_signal(tmp_path, monkeypatch, capsys):
    """train_sb3 checks before training: with the old entry it exits 2 naming the cause, and
    no policy is saved."""
    from test_rl_baselines import TINY

    old = rb.zoo_hyperparameters

    def clipped(algorithm):
        entry = old(algorithm)
        entry["env_kwargs"] = {"reward": "log"}
        entry["normalize"] = {"norm_obs": False, "norm_reward": True}
        return entry

    monkeypatch.setattr(rb, "zoo_hyperparameters", clipped)
    out = tmp_path / "rlb"
    assert rb.main([*TINY, "--physics-evaluations", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cannot train" in err and "clipped at ±10" in err
    assert not list((out / "policies").glob("*.zip")) if (out / "policies").exists() else True


def test_a_trained_policy_records_its_signal(tmp_path):
    from test_rl_baselines import TINY

    out = tmp_path / "rlb"
    assert rb.main([*TINY, "--physics-evaluations", "0", "--out", str(out)]) == 0
    metas = [json.loads(p.read_text()) for p in (out / "policies").glob("sac-*.json")]
    assert metas and all(m["signal"]["clipped_share"] == 0.0 for m in metas)
    assert all(
        m["identity"]["reward"] == rb.zoo_reward(rb.zoo_hyperparameters("sac")) for m in metas
    )
    results = json.loads((out / "results.json").read_text())
    sampled = results["splits"]["id"]["rows"][rb.stochastic_row("sac")]
    assert sampled["runs"] == 2 * rb.STOCHASTIC_SAMPLES
