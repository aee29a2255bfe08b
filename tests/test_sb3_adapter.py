"""mount_env.sb3: the batched vector envs as an SB3 VecEnv, equal to DummyVecEnv; n_envs for RL.

The truth is SB3's own ``DummyVecEnv`` over ``gym.make`` single environments: the adapter must
give the same observations, rewards, dones, infos (terminal observations included) and reset
infos, exactly (the batched evaluation runs the same arithmetic, so no tolerance is needed).
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor

import mount_env
import optimizers
from mount_env.envs import ENV_IDS
from mount_env.sb3 import MountVecEnv, make_vec_env
from optimizers.rl import OneStepEnv, objective_vec_env

REFINE = "mount_env/EngineMountRefine-v0"
KWARGS: dict[str, dict[str, Any]] = {  # episodes end within the test
    REFINE: {"max_steps": 2},
    "mount_env/EngineMountRefine-v1": {"max_steps": 2},
}


def raw_vec_env(*args, **kwargs):
    """The bare adapter (make_vec_env's default wraps it in VecMonitor, which adds infos)."""
    return make_vec_env(*args, monitor=False, **kwargs)


def assert_same(a: Any, b: Any, path: str = "") -> None:
    """Equal values of equal types, recursively (arrays: equal dtype and exactly equal)."""
    assert type(a) is type(b), f"{path}: {type(a).__name__} != {type(b).__name__}"
    if isinstance(a, dict):
        assert a.keys() == b.keys(), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def dummy(env_id: str, n: int, **kwargs: Any) -> DummyVecEnv:
    return DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(n)])


def assert_same_steps(ours: MountVecEnv, theirs: DummyVecEnv, steps: int, seed: int) -> int:
    """Reset both, step both with the same random actions; every output equal. Returns the
    number of episode ends seen."""
    assert_same(ours.reset(), theirs.reset(), "reset obs")
    assert_same(ours.reset_infos, theirs.reset_infos, "reset_infos")
    rng = np.random.default_rng(seed)
    ends = 0
    for t in range(steps):
        actions = rng.uniform(-1.2, 1.2, (ours.num_envs, *ours.action_space.shape))
        actions = actions.astype(np.float32)
        mine, yours = ours.step(actions), theirs.step(actions)
        for name, a, b in zip(("obs", "rewards", "dones", "infos"), mine, yours, strict=True):
            assert_same(a, b, f"step {t} {name}")
        assert_same(ours.reset_infos, theirs.reset_infos, f"step {t} reset_infos")
        ends += int(mine[2].sum())
    return ends


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_the_adapter_equals_dummy_vec_env_step_for_step(env_id):
    kwargs = KWARGS.get(env_id, {})
    ours, theirs = raw_vec_env(env_id, 3, **kwargs), dummy(env_id, 3, **kwargs)
    assert ours.observation_space == theirs.observation_space
    assert ours.action_space == theirs.action_space
    assert ours.seed(11) == theirs.seed(11) == [11, 12, 13]
    ends = assert_same_steps(ours, theirs, steps=5, seed=0)
    assert ends >= 3  # episode ends were crossed (terminal observations compared)
    # seed() is used once: a second reset continues each sub-environment's generator
    assert_same_steps(ours, theirs, steps=2, seed=1)


def test_make_vec_env_seed_is_the_first_reset_seed():
    ours = raw_vec_env(REFINE, 2, seed=7, max_steps=3)
    theirs = dummy(REFINE, 2, max_steps=3)
    theirs.seed(7)
    assert_same_steps(ours, theirs, steps=4, seed=2)


def test_options_equal_dummy_vec_env_for_all_and_for_each():
    designs = list(mount_env.PAPER_DESIGNS.values())
    ours, theirs = raw_vec_env(REFINE, 3, max_steps=2), dummy(REFINE, 3, max_steps=2)
    for options in (
        {"design": designs[0]},  # one dict for all: one reset call
        [{"design": designs[0]}, {}, {"design": designs[1]}],  # three groups, one mask each
        [{"design": designs[1]}, {"design": designs[1].copy()}, {}],  # equal arrays group
    ):
        ours.seed(3), theirs.seed(3)
        ours.set_options(options), theirs.set_options(options)
        assert_same_steps(ours, theirs, steps=3, seed=4)
    start = ours.reset_infos[0]["design"]
    np.testing.assert_array_equal(start, theirs.reset_infos[0]["design"])


def test_sb3_wrappers_and_the_vec_env_protocol():
    env = VecMonitor(VecCheckNan(raw_vec_env("mount_env/EngineMount-v0", 4, seed=0)))
    env.reset()
    actions = np.zeros((4, 22), dtype=np.float32)
    _, rewards, dones, infos = env.step(actions)
    assert rewards.dtype == np.float32 and dones.dtype == np.bool_ and dones.all()
    assert [info["episode"]["l"] for info in infos] == [1, 1, 1, 1]  # VecMonitor read the dones
    assert infos[0]["episode"]["r"] == pytest.approx(rewards[0], rel=1e-6)

    raw = raw_vec_env(REFINE, 3, seed=5)
    raw.reset()
    assert raw.get_attr("render_mode") == [None, None, None]
    assert raw.get_attr("max_steps", indices=[0, 2]) == [20, 20]
    assert raw.get_attr("np_random_seed") == [5, 6, 7]
    assert raw.get_attr("np_random_seed", indices=1) == [6]
    assert raw.has_attr("design_space") and not raw.has_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        raw.get_attr("no_such_attribute")
    raw.set_attr("max_step", 0.05)
    assert raw.venv.max_step == 0.05
    with pytest.raises(NotImplementedError, match=r"set_attr\('max_step'\) on indices \[1\]"):
        raw.set_attr("max_step", 0.2, indices=[1])
    with pytest.raises(NotImplementedError, match=r"env_method\('reset'\).*only 'render'"):
        raw.env_method("reset")
    with pytest.raises(ValueError, match=r"indices must be .* \[0, 3\), got 3"):
        raw.get_attr("max_steps", indices=[3])
    assert raw.env_is_wrapped(gym.Wrapper) == [False, False, False]
    assert raw.env_is_wrapped(gym.Wrapper, indices=[2]) == [False]


def test_render_tiles_one_picture_per_sub_environment():
    env = raw_vec_env("mount_env/EngineMount-v0", 2, seed=0, render_mode="rgb_array")
    env.reset()
    env.step(np.zeros((2, 22), dtype=np.float32))
    images = env.get_images()
    assert len(images) == 2 and images[0].ndim == 3 and images[0].dtype == np.uint8
    tiled = env.render(mode="rgb_array")
    height, width, _ = images[0].shape
    assert tiled.shape == (2 * height, width, 3)  # 2 images: a 2 x 1 tiling
    np.testing.assert_array_equal(tiled[:height], images[0])
    assert env.env_method("render", indices=[1])[0].shape == images[1].shape


def test_bad_input_is_a_clear_value_error():
    with pytest.raises(ValueError, match=r"n_envs must be an integer >= 1, got 0"):
        make_vec_env("mount_env/EngineMount-v0", 0)
    with pytest.raises(ValueError, match=r"n_envs must be an integer >= 1, got True"):
        make_vec_env("mount_env/EngineMount-v0", True)
    with pytest.raises(ValueError, match=r"n_envs must be an integer >= 1, got 2.0"):
        make_vec_env("mount_env/EngineMount-v0", 2.0)
    with pytest.raises(ValueError, match=r"seed must be None or an integer >= 0, got -1"):
        make_vec_env("mount_env/EngineMount-v0", 2, seed=-1)
    with pytest.raises(
        ValueError,
        match=r"env_id 'mount_env/Nope-v0' is not a registered.*"
        r"mount_env/EngineMountRefine-v0",
    ):
        make_vec_env("mount_env/Nope-v0", 2)
    gym.register(id="h5test/NoVector-v0", entry_point="mount_env.envs:EngineMountEnv")
    try:
        with pytest.raises(ValueError, match=r"'h5test/NoVector-v0' has no vector_entry_point"):
            make_vec_env("h5test/NoVector-v0", 2)
    finally:
        del gym.registry["h5test/NoVector-v0"]
    sync = gym.make_vec("mount_env/EngineMount-v0", num_envs=2, vectorization_mode="sync")
    with pytest.raises(ValueError, match=r"SAME_STEP"):
        MountVecEnv(sync)
    with pytest.raises(ValueError, match=r"venv must be a gymnasium VectorEnv"):
        MountVecEnv(gym.make("mount_env/EngineMount-v0"))


def _ppo(env: Any) -> PPO:
    return PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=2, seed=0, device="cpu")


def _train(env: Any) -> tuple[list[torch.Tensor], np.ndarray]:
    torch.set_num_threads(1)
    model = _ppo(env)
    model.learn(total_timesteps=64)
    obs = np.linspace(-1.0, 1.0, 4 * env.observation_space.shape[0], dtype=np.float32)
    actions = model.predict(obs.reshape(4, -1), deterministic=True)[0]
    return [p.detach().clone() for p in model.policy.parameters()], actions


@pytest.mark.parametrize("env_id", ["mount_env/EngineMount-v0", REFINE])
def test_seeded_ppo_is_reproducible_and_the_same_as_through_dummy_vec_env(env_id):
    kwargs = {"max_steps": 3} if env_id == REFINE else {}
    first = _train(raw_vec_env(env_id, 2, **kwargs))
    second = _train(raw_vec_env(env_id, 2, **kwargs))
    through_dummy = _train(dummy(env_id, 2, **kwargs))
    untrained = _ppo(raw_vec_env(env_id, 2, **kwargs))
    initial = [p.detach().clone() for p in untrained.policy.parameters()]
    for run in (second, through_dummy):
        for p, q in zip(first[0], run[0], strict=True):
            assert torch.equal(p, q)
        np.testing.assert_array_equal(first[1], run[1])
    assert any(not torch.equal(p, q) for p, q in zip(first[0], initial, strict=True))  # it trained


# --- n_envs for the ppo and sac plugins -----------------------------------------------------------


class Counting:
    """A sphere that records the size of every batch it is asked for."""

    def __init__(self) -> None:
        self.batches: list[int] = []

    def __call__(self, X: np.ndarray) -> np.ndarray:
        self.batches.append(len(X))
        return np.sum((X - 0.3) ** 2, axis=1)


@pytest.mark.parametrize(
    ("name", "options"),
    [("ppo", {"n_steps": 8, "batch_size": 16, "n_epochs": 2}), ("sac", {"learning_starts": 8})],
)
def test_rl_with_n_envs_spends_the_budget_exactly_in_batches(name, options):
    budget, n_envs = 47, 4
    f = Counting()
    result = optimizers.minimize(name, f, dim=3, budget=budget, seed=3, n_envs=n_envs, **options)
    assert result.evaluations == budget == sum(f.batches)
    # 46 training steps: 11 batches of 4, the 12th cut to the 2 left, then the final policy's 1
    assert f.batches == [4] * 11 + [2, 1]
    assert result.options["n_envs"] == n_envs
    again = optimizers.minimize(name, Counting(), dim=3, budget=budget, seed=3, n_envs=4, **options)
    np.testing.assert_array_equal(result.history, again.history)
    assert result.extra == again.extra
    other = optimizers.minimize(name, Counting(), dim=3, budget=budget, seed=4, n_envs=4, **options)
    assert not np.array_equal(result.history, other.history)


def test_ppo_with_n_envs_on_a_design_environment():
    env = gym.make("mount_env/EngineMount-v0")
    result = optimizers.run("ppo", env, budget=21, seed=0, n_envs=8, n_steps=2, batch_size=8)
    assert result.evaluations == 21 and result.history.shape == (21, 3)
    assert result.extra["final_value"] == result.history[-1, 1]
    assert result.best_value == result.history[:, 1].min()


def test_n_envs_default_is_one_and_bad_values_are_refused():
    assert optimizers.get("ppo").options["n_envs"].default == 1
    assert optimizers.get("sac").options["n_envs"].default == 1
    with pytest.raises(ValueError, match=r"option 'n_envs'=0 is not allowed; expected .*>= 1"):
        optimizers.minimize("ppo", Counting(), dim=2, budget=5, seed=0, n_envs=0)
    with pytest.raises(ValueError, match=r"'n_envs'=2 needs a design environment"):
        optimizers.run("sac", gym.make(REFINE), budget=5, seed=0, n_envs=2)


def test_objective_vec_env_equals_dummy_vec_env_over_one_step_envs():
    def fn(X):
        return np.sum(X**2, axis=1)

    ours = objective_vec_env(optimizers.base.BudgetedObjective(fn, 2, 100), 3)
    theirs = DummyVecEnv([lambda: OneStepEnv(optimizers.base.BudgetedObjective(fn, 2, 100))] * 3)
    assert_same(ours.reset(), theirs.reset())
    actions = np.array([[0.5, -0.25], [1.0, 0.0], [-0.75, 0.125]], dtype=np.float32)
    for a, b in zip(ours.step(actions), theirs.step(actions), strict=True):
        assert_same(a, b)
    limited = objective_vec_env(optimizers.base.BudgetedObjective(fn, 2, 100), 3, limit=2)
    limited.reset()
    _, rewards, _, infos = limited.step(actions)
    np.testing.assert_array_equal(rewards, np.float32([-0.3125, -1.0, 0.0]))
    assert "value" in infos[1] and "value" not in infos[2] and limited.evaluated == 2


def test_make_vec_env_monitors_episodes_by_default_so_ppo_logs_them():
    from stable_baselines3.common.evaluation import evaluate_policy

    env = make_vec_env("mount_env/EngineMount-v0", 4, seed=0)
    assert isinstance(env, VecMonitor) and isinstance(env.venv, MountVecEnv)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=32)
    assert len(model.ep_info_buffer) == 32  # one-step episodes: every one was recorded
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # evaluate_policy warns when the env is not monitored
        mean, _ = evaluate_policy(model, env, n_eval_episodes=4)
    assert np.isfinite(mean)
    with pytest.raises(ValueError, match="monitor must be True or False, got 'yes'"):
        make_vec_env("mount_env/EngineMount-v0", 2, monitor="yes")
