"""experiments/tune_rl.py: the rl-zoo3 command it runs, and the cost cap it adds."""

from __future__ import annotations

import argparse
import importlib.util
import math
from pathlib import Path

import numpy as np
import optuna
import pytest

from mount_env.benchmark import rl_baselines as rb

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("tune_rl", ROOT / "experiments" / "tune_rl.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


tune = _script()


@pytest.mark.parametrize("family", list(rb.FAMILIES))
def test_the_env_kwargs_survive_rl_zoo3s_command_line_and_build_the_family(family):
    """rl-zoo3 parses ``--env-kwargs key:value`` with its StoreDict; what comes back builds the
    same environment as the RL table's training (same members, ranges and reward)."""
    from rl_zoo3.utils import StoreDict

    args = tune.parse_args(["--algo", "ppo", "--family", family])
    argv = tune.zoo_argv(args, tune.family_env_kwargs(family, "normalized"))
    values = argv[argv.index("--env-kwargs") + 1 :]
    parser = argparse.ArgumentParser()
    parser.add_argument("--env-kwargs", nargs="+", action=StoreDict)
    parsed = parser.parse_args(["--env-kwargs", *values]).env_kwargs
    import gymnasium as gym

    expected = gym.make(
        rb.ENV_ID,
        **{
            **rb.RLBaselineSettings(family=family).env_kwargs(rb.TRAIN_RANGES),
            "reward": "normalized",
        },
    )
    made = gym.make(rb.ENV_ID, **parsed)
    assert made.unwrapped.ranges == expected.unwrapped.ranges
    assert made.unwrapped.reward_mode == "normalized"
    a, _ = made.reset(seed=7)
    b, _ = expected.reset(seed=7)
    np.testing.assert_array_equal(a, b)
    assert "--max-total-trials" in argv and argv[argv.index("--conf-file") + 1].endswith("ppo")


@pytest.mark.parametrize(
    ("n_steps", "batch_size", "n_envs", "steps"),
    [(64, 256, 16, 50_000), (32, 4, 16, 5_000), (2048, 1000, 16, 50_000), (100, 64, 3, 1_000)],
)
def test_the_ppo_cost_counts_the_minibatches_sb3_draws(n_steps, batch_size, n_envs, steps):
    """Against SB3's own RolloutBuffer: minibatches per epoch, times epochs, times the rollouts
    that ``learn`` collects until it has ``steps`` (it stops at the first rollout past them)."""
    from gymnasium import spaces
    from stable_baselines3.common.buffers import RolloutBuffer

    buffer = RolloutBuffer(
        n_steps, spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (1,)), device="cpu", n_envs=n_envs
    )
    buffer.full = True
    per_epoch = sum(1 for _ in buffer.get(batch_size))
    rollouts = math.ceil(steps / (n_steps * n_envs))
    params = {"n_steps": n_steps, "batch_size": batch_size, "n_epochs": 5}
    assert tune.trial_cost("ppo", params, steps, n_envs) == 5 * per_epoch * rollouts


def test_a_trial_past_the_cap_is_pruned_before_it_trains_and_records_its_cost():
    def sampler(trial, n_actions, n_envs, additional):
        return {
            "n_steps": 64,
            "batch_size": trial.suggest_int("batch_size", 8, 1024),
            "n_epochs": 20,
            "policy_kwargs": {},
        }

    capped = tune.capped("ppo", sampler, 50_000)
    cheap = optuna.trial.FixedTrial({"batch_size": 1024, "log_std_init": -1.5})
    params = capped(cheap, 1, 16, {})  # 20 epochs · 1 minibatch · 49 rollouts
    assert params["batch_size"] == 1024 and params["policy_kwargs"]["log_std_init"] == -1.5
    assert cheap.user_attrs["cost"] == 980
    dear = optuna.trial.FixedTrial({"batch_size": 8, "log_std_init": -1.0})  # 128 a rollout
    with pytest.raises(optuna.TrialPruned, match=r"cost 125440 > cap 10000 before training"):
        capped(dear, 1, 16, {})


def test_sac_cost_is_its_gradient_steps_times_the_batch():
    """One gradient step per transition, as capped() trains SAC: 15 000 at 15 000 steps."""
    params = {"train_freq": 6, "gradient_steps": 24, "batch_size": 256}
    assert tune.trial_cost("sac", params, 15_000, 4) == 15_000 * 256
    assert tune.trial_cost("sac", params, 15_000, 4) <= tune.CAPS["sac"]
    assert tune.trial_cost("sac", {**params, "batch_size": 512}, 15_000, 4) > tune.CAPS["sac"]


def test_capped_sac_takes_one_gradient_step_per_transition_whatever_train_freq():
    def sampler(trial, n_actions, n_envs, additional):
        freq = trial.suggest_int("train_freq", 1, 10)
        return {"train_freq": freq, "gradient_steps": freq, "batch_size": 64}

    trial = optuna.trial.FixedTrial({"train_freq": 7, "ent_coef_init": 0.01, "log_std_init": -1})
    params = tune.capped("sac", sampler, 15_000)(trial, 1, 4, {})
    assert params["gradient_steps"] == 28 and params["ent_coef"] == "auto_0.01"
    assert trial.user_attrs["cost"] == 15_000 * 64


def test_bad_flags_are_refused_naming_them(capsys):
    with pytest.raises(SystemExit) as stop:
        tune.parse_args(["--algo", "ppo", "--trials", "0"])
    assert stop.value.code == 2 and "--trials must be >= 1, got 0" in capsys.readouterr().err


def test_the_enqueued_start_is_the_untuned_shipped_ppo_entry():
    """SHIPPED_START, converted as a tuned trial is, gives the PPO settings the zoo file shipped
    before tuning (the EngineMount-v0 entry keeps them), in a form the RL table reads back."""
    from torch import nn

    from mount_env import hyperparams

    shipped = hyperparams.load("ppo")["mount_env/EngineMount-v0"]
    entry = tune.zoo_entry("ppo", tune.SHIPPED_START["ppo"])
    for key in ("batch_size", "n_steps", "n_epochs", "learning_rate", "clip_range"):
        assert entry[key] == shipped[key], key
    read = rb._literal_dict_call(entry["policy_kwargs"])
    assert rb.sb3_kwargs(read) == {
        **eval(shipped["policy_kwargs"], {"dict": dict}),
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "activation_fn": nn.Tanh,
    }


def test_the_sac_start_converts_to_settings_sb3_accepts():
    """SAC's enqueued start in zoo-file keys: the shipped batch, rate, τ and gradient step per
    transition (4 per vector step), the entropy coefficient as SB3's "auto_<start>"; SB3 builds
    a model from them."""
    from stable_baselines3 import SAC

    entry = tune.zoo_entry("sac", tune.SHIPPED_START["sac"])
    assert entry["ent_coef"] == "auto_1" and (entry["train_freq"], entry["gradient_steps"]) == (
        1,
        4,
    )
    assert entry["batch_size"] == 256 and entry["learning_rate"] == 3e-4 and entry["tau"] == 0.005
    kwargs = rb.sb3_kwargs(rb._literal_dict_call(entry.pop("policy_kwargs")))
    model = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=kwargs, device="cpu", **entry)
    assert model.policy.actor.latent_pi[0].out_features == 64
    assert float(model.log_ent_coef.exp()) == pytest.approx(1.0)
