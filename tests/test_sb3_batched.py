"""``mount_env.sb3.batched``, rl-zoo3's ``vec_env_wrapper`` (issue 21, item 8).

rl-zoo3 builds its VecEnv with SB3's ``make_vec_env(make_env, n_envs, seed=, monitor_dir=, ...)``
over ``spec.make`` (``ExperimentManager.create_envs``); these tests build it the same way, without
rl-zoo3, and compare the adapter ``batched`` makes of one such VecEnv with a second one kept as it
is. The training run through ``rl_zoo3.train`` is in tests/test_rl_zoo.py.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
from stable_baselines3.common.monitor import load_results
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import mount_env  # noqa: F401  (registers the environments)
from mount_env.envs import ENV_IDS
from mount_env.sb3 import MountVecEnv, batched

KWARGS: dict[str, dict[str, Any]] = {
    "mount_env/EngineMount-v0": {"problem": "paper"},
    "mount_env/EngineMountRandomized-v0": {},
    "mount_env/EngineMountRefine-v0": {"max_steps": 3},
    "mount_env/EngineMountRefine-v1": {"max_steps": 3},
}


def zoo_vec_env(
    env_id: str, n_envs: int, seed: int, monitor_dir: Path | None = None, **kwargs: Any
) -> DummyVecEnv:
    """The VecEnv rl-zoo3's ``create_envs`` builds (its ``make_env`` over ``spec.make``)."""
    spec = gym.spec(env_id)

    def make_env(**env_kwargs: Any) -> gym.Env:
        return spec.make(**env_kwargs)

    return sb3_make_vec_env(
        make_env,
        n_envs=n_envs,
        seed=seed,
        env_kwargs=kwargs.pop("env_kwargs", KWARGS.get(env_id, {})),
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
        **kwargs,
    )


def _same_info(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key == "episode":  # SB3's Monitor (one env) against its VecMonitor (the adapter)
            _same_episode(a[key], b[key])
        elif isinstance(a[key], dict):
            _same_info(a[key], b[key])
        else:
            np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


def _same_episode(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Monitor sums an episode's rewards as Python floats and rounds to 6 decimals, VecMonitor
    sums the float32 rewards of the VecEnv: over a few steps they agree to float32 rounding (a
    relative 1e-6 is 8 float32 ulps). "t" is the wall time since each monitor started."""
    assert a.keys() == b.keys() == {"r", "l", "t"}
    assert int(a["l"]) == int(b["l"])
    np.testing.assert_allclose(float(a["r"]), float(b["r"]), rtol=1e-6)


@pytest.mark.parametrize(("env_id", "seed"), [(i, 11 * k + 3) for k, i in enumerate(ENV_IDS)])
def test_the_adapter_steps_as_the_zoos_dummy_vec_env_and_keeps_its_monitor_record(
    tmp_path, env_id, seed
):
    n_envs, steps = 3, 7
    kept = zoo_vec_env(env_id, n_envs, seed, tmp_path / "dummy")
    replaced = zoo_vec_env(env_id, n_envs, seed, tmp_path / "batched")
    assert sorted(p.name for p in (tmp_path / "batched").iterdir()) == [
        f"{i}.monitor.csv" for i in range(n_envs)
    ]
    adapter = batched(replaced)
    assert isinstance(adapter, VecMonitor) and isinstance(adapter.venv, MountVecEnv)
    assert adapter.num_envs == n_envs
    assert adapter.venv.venv.spec.id == env_id
    # the Monitors' empty files are replaced by the one file of the VecMonitor, in their folder
    assert [p.name for p in (tmp_path / "batched").iterdir()] == ["monitor.csv"]
    assert all(m.results_writer.file_handler.closed for m in replaced.envs)  # closed
    np.testing.assert_array_equal(kept.reset(), adapter.reset())
    for i in range(n_envs):
        _same_info(kept.reset_infos[i], adapter.venv.reset_infos[i])
    ended = 0
    for _ in range(steps):
        # each side samples from its own action space: the zoo seeded it, the adapter kept it
        actions = np.stack([kept.action_space.sample() for _ in range(n_envs)])
        np.testing.assert_array_equal(
            actions, np.stack([adapter.action_space.sample() for _ in range(n_envs)])
        )
        obs_a, rew_a, done_a, info_a = kept.step(actions)
        obs_b, rew_b, done_b, info_b = adapter.step(actions)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        assert rew_a.dtype == rew_b.dtype
        np.testing.assert_array_equal(done_a, done_b)
        for a, b in zip(info_a, info_b, strict=True):
            _same_info(a, b)
        ended += int(done_a.sum())
    assert ended >= n_envs  # episodes ended: autoreset and the monitor record were compared
    kept.close()
    adapter.close()
    episodes = {name: load_results(str(tmp_path / name)) for name in ("dummy", "batched")}
    assert len(episodes["dummy"]) > 0

    dummy, adapter_rows = (
        episodes[name].sort_values(["l", "r"]).reset_index() for name in ("dummy", "batched")
    )
    np.testing.assert_array_equal(dummy["l"], adapter_rows["l"])
    np.testing.assert_allclose(dummy["r"], adapter_rows["r"], rtol=1e-6)  # as _same_episode


def test_the_eval_env_of_the_zoo_without_a_log_folder_gets_the_adapter_with_no_file(tmp_path):
    adapter = batched(zoo_vec_env("mount_env/EngineMount-v0", 1, 0))
    assert isinstance(adapter.venv, MountVecEnv) and adapter.results_writer is None
    adapter.reset()
    _, _, dones, infos = adapter.step(np.zeros((1, *adapter.action_space.shape), np.float32))
    assert dones[0] and "episode" in infos[0]
    adapter.close()


def test_the_zoos_info_keywords_are_recorded(tmp_path):
    venv = zoo_vec_env(
        "mount_env/EngineMount-v0", 2, 0, tmp_path, monitor_kwargs={"info_keywords": ("D_um",)}
    )
    adapter = batched(venv)
    assert adapter.info_keywords == ("D_um",)
    adapter.reset()
    _, _, _, infos = adapter.step(np.zeros((2, *adapter.action_space.shape), np.float32))
    adapter.close()
    frame = load_results(str(tmp_path))
    np.testing.assert_allclose(frame["D_um"], [info["D_um"] for info in infos], rtol=1e-6)


def _refused(venv: Any, *words: str) -> None:
    with pytest.raises(ValueError, match="batched") as caught:
        batched(venv)
    for word in words:
        assert word in str(caught.value), (word, str(caught.value))


def test_a_vec_env_other_than_a_dummy_vec_env_is_refused():
    adapter = batched(zoo_vec_env("mount_env/EngineMount-v0", 2, 0))
    _refused(adapter, "VecMonitor", "DummyVecEnv")
    _refused(adapter.venv, "MountVecEnv", "DummyVecEnv")
    adapter.close()


def test_an_environment_of_another_package_is_refused_naming_the_package_ids():
    venv = sb3_make_vec_env("CartPole-v1", n_envs=2, seed=0)
    _refused(venv, "'CartPole-v1'", str(list(ENV_IDS)))
    venv.close()


def test_an_env_wrapper_hyperparameter_is_refused_naming_it():
    venv = zoo_vec_env("mount_env/EngineMount-v0", 2, 0, wrapper_class=gym.wrappers.ClipAction)
    _refused(venv, "ClipAction", "env_wrapper")


def test_a_wrapper_that_leaves_no_trace_in_the_spec_is_refused_too():
    class Quiet(gym.Wrapper):
        @property
        def spec(self):  # as a wrapper that hides itself would
            return self.env.spec

    venv = zoo_vec_env("mount_env/EngineMount-v0", 2, 0, wrapper_class=Quiet)
    _refused(venv, "Quiet", "env_wrapper")


def test_sub_environments_without_the_zoos_monitor_are_refused():
    venv = DummyVecEnv([lambda: gym.make("mount_env/EngineMount-v0") for _ in range(2)])
    _refused(venv, "[]", "Monitor")


def test_sub_environments_that_differ_are_refused():
    from stable_baselines3.common.monitor import Monitor

    venv = DummyVecEnv(
        [
            lambda: Monitor(gym.make("mount_env/EngineMount-v0", problem="paper")),
            lambda: Monitor(gym.make("mount_env/EngineMount-v0", problem="i4-car")),
        ]
    )
    _refused(venv, "sub-environment 1", "'i4-car'")


def test_a_spec_other_than_the_registered_one_is_refused():
    venv = zoo_vec_env("mount_env/EngineMount-v0", 2, 0, env_kwargs={"max_episode_steps": 5})
    _refused(venv, "spec.max_episode_steps = 5", "None")


def test_monitor_reset_keywords_are_refused():
    venv = zoo_vec_env(
        "mount_env/EngineMount-v0", 2, 0, monitor_kwargs={"reset_keywords": ("options",)}
    )
    _refused(venv, "reset_keywords", "'options'")


_ORDER_SCRIPT = """
import sys
first, second = sys.argv[1:]
import importlib
importlib.import_module(first)
importlib.import_module(second)
import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from mount_env.sb3 import batched
import rl_zoo3.gym_patches
venv = batched(make_vec_env("mount_env/EngineMountRefine-v1", n_envs=2, seed=0))
venv.reset()
ended = False
for _ in range(20):  # the registered 20-step limit: the episodes end by time
    _, _, dones, _ = venv.step(np.zeros((2, venv.action_space.shape[0]), np.float32))
    ended = ended or bool(dones.all())
env, names = gym.make("mount_env/EngineMountRefine-v1"), []
while isinstance(env, gym.Wrapper):
    names.append(type(env).__name__)
    env = env.env
print("PatchedTimeLimit" in names, ended)
"""


@pytest.mark.parametrize(
    "order", [("mount_env.sb3", "rl_zoo3.gym_patches"), ("rl_zoo3.gym_patches", "mount_env.sb3")]
)
def test_the_adapter_accepts_rl_zoos_patched_time_limit_in_either_import_order(order):
    """rl_zoo3.gym_patches swaps gymnasium's TimeLimit for its PatchedTimeLimit when imported;
    the adapter's wrapper check once froze the class at its own import, so importing it first
    refused every rl-zoo3 environment with a time limit. Fresh interpreters: the order is a
    process's history."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", _ORDER_SCRIPT, *order], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True", "True"]
