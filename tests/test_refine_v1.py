"""EngineMountRefine-v1: v0's refinement task observing its constraint slacks and the fraction of
steps left, with the horizon registered as ``max_episode_steps``."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from test_envs import _unbatch  # the vector infos' sub-environment i, as test_envs reads them

import mount_env  # noqa: F401  (registers the environments)
from mount_env import problems
from mount_env.envs import (
    ENV_IDS,
    MAX_EPISODE_STEPS,
    EngineMountRefineEnv,
    EngineMountRefineV1Env,
    EngineMountRefineV1VectorEnv,
)
from mount_env.envs._core import peak_observation

V0 = "mount_env/EngineMountRefine-v0"
V1 = "mount_env/EngineMountRefine-v1"
# float32 rounding of a value in [-1, 1] moves it by at most 6e-8; 1e-6 also covers the last
# bits in which the env's evaluation (frequencies always on) may differ from Problem.evaluate.
SLACK_ATOL = 1e-6


def _parts(obs: np.ndarray, problem: problems.Problem) -> dict[str, np.ndarray]:
    d, k, m = problem.dim, problem.space.n_mounts, problem.n_constraints
    return {
        "context": obs[:8],
        "design": obs[8 : 8 + d],
        "peaks": obs[8 + d : 8 + d + k],
        "slacks": obs[8 + d + k : 8 + d + k + m],
        "time": obs[8 + d + k + m :],
    }


def _independent_slacks(problem: problems.Problem, design: np.ndarray) -> np.ndarray:
    g = problem.evaluate(np.asarray(design)[None]).constraints[0]
    return np.clip(g, -1.0, 1.0)


def test_v1_is_registered_with_its_horizon_and_a_vector_twin():
    assert V1 in ENV_IDS
    spec = gym.spec(V1)
    assert spec.max_episode_steps == MAX_EPISODE_STEPS[V1] == 20
    assert spec.vector_entry_point is not None
    env = gym.make(V1)
    assert env.spec.max_episode_steps == 20 == env.unwrapped.max_steps
    assert any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(env))
    for env_id in ENV_IDS:  # the v0 ids keep their unregistered, in-env episode ends
        if env_id != V1:
            assert gym.spec(env_id).max_episode_steps is None


def _wrappers(env: gym.Env) -> list[gym.Env]:
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(env)
        env = env.env
    return out


@pytest.mark.parametrize("name", ["paper", "i4-car"])
def test_both_checkers_stay_silent(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(V1, problem=name)
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
        env.close()


@pytest.mark.parametrize(("name", "size"), [("paper", 8 + 22 + 3 + 0 + 1), ("i4-car", 48)])
def test_observation_space_holds_v0_parts_slacks_and_time(name, size):
    problem = problems.get(name)
    assert size == 8 + problem.dim + problem.space.n_mounts + problem.n_constraints + 1
    env = gym.make(V1, problem=name)
    assert env.observation_space == gym.spaces.Box(-1.0, 1.0, (size,), np.float32)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (size,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)


@pytest.mark.parametrize("name", ["paper", "paper-admissible", "i4-car"])
@settings(max_examples=6)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.2, 3.0))
def test_slacks_are_the_clipped_constraints_of_the_current_design(name, seed, scale):
    problem = problems.get(name)
    env = gym.make(V1, problem=name, max_steps=4, max_step=0.5)
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for t in range(5):
        parts = _parts(obs, problem)
        expected = _independent_slacks(problem, info["design"])
        assert parts["slacks"].shape == (problem.n_constraints,)
        np.testing.assert_allclose(parts["slacks"], expected, rtol=0, atol=SLACK_ATOL)
        # the sign survives the scale: all slacks <= 0 exactly when the design is feasible
        raw = [info["constraints"][c] for c in problem.constraint_names]
        assert np.array_equal(parts["slacks"] <= 0, np.asarray(raw) <= 0)
        assert info["feasible"] == bool(np.all(np.asarray(raw) <= 0))
        if t == 4:
            break
        action = (scale * rng.standard_normal(problem.dim)).astype(np.float32)
        obs, _, _, _, info = env.step(action)


def test_slacks_saturate_instead_of_leaving_the_box():
    """The corners of i4-car's box violate (or clear) some bounds by more than 100 % (the lower
    corner's soft mounts sag far beyond 3 mm): those slacks observe as ±1, inside the box."""
    problem = problems.get("i4-car")
    env = gym.make(V1, problem="i4-car")
    for design in (problem.space.lower_array, problem.space.upper_array):
        obs, info = env.reset(seed=0, options={"design": design})
        raw = np.array([info["constraints"][c] for c in problem.constraint_names])
        slacks = _parts(obs, problem)["slacks"]
        assert env.observation_space.contains(obs)
        beyond = np.abs(raw) > 1
        assert beyond.any()
        np.testing.assert_array_equal(slacks[beyond], np.sign(raw[beyond]))
        np.testing.assert_allclose(slacks, np.clip(raw, -1, 1), rtol=0, atol=SLACK_ATOL)


@settings(max_examples=12)
@given(max_steps=st.integers(1, 9), seed=st.integers(0, 1000))
def test_time_feature_runs_from_1_to_0_and_the_episode_ends_there(max_steps, seed):
    env = gym.make(V1, max_steps=max_steps)
    for _ in range(2):  # two episodes: the TimeLimit and the env both restart at reset
        obs, info = env.reset(seed=seed)
        assert obs[-1] == 1.0 and info["steps_left"] == max_steps
        for t in range(1, max_steps + 1):
            obs, _, terminated, truncated, info = env.step(env.action_space.sample())
            assert obs[-1] == np.float32((max_steps - t) / max_steps)
            assert info["steps_left"] == max_steps - t
            assert not terminated and truncated == (t == max_steps)
        assert obs[-1] == 0.0


def test_timelimit_and_the_env_truncate_at_the_same_step():
    wrapped = gym.make(V1)  # TimeLimit(max_episode_steps=20) around the env
    bare = EngineMountRefineV1Env()  # the env's own truncation, at max_steps=20
    limit = wrapped.spec.max_episode_steps
    assert limit == bare.max_steps
    for env in (wrapped, bare):
        env.reset(seed=3)
    actions = np.random.default_rng(3).uniform(-1, 1, (limit, 22)).astype(np.float32)
    for t, action in enumerate(actions, start=1):
        a = wrapped.step(action)
        b = bare.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4] and a[3] == (t == limit)


@settings(max_examples=6)
@given(k=st.integers(21, 30))
def test_a_longer_horizon_is_both_max_steps_and_max_episode_steps(k):
    env = gym.make(V1, max_steps=k, max_episode_steps=k)
    assert env.spec.max_episode_steps == k == env.unwrapped.max_steps
    env.reset(seed=0)
    truncations = [env.step(env.action_space.sample())[3] for _ in range(k)]
    assert truncations == [False] * (k - 1) + [True]


def test_vector_twin_gets_max_episode_steps_from_gymnasium_and_refuses_a_shorter_one():
    envs = gym.make_vec(V1, num_envs=2, vectorization_mode="vector_entry_point")
    assert envs.unwrapped.max_episode_steps == 20 == envs.unwrapped.max_steps
    assert gym.make_vec(V1, num_envs=2, max_steps=5).unwrapped.max_steps == 5
    with pytest.raises(ValueError, match="max_episode_steps=20 must be >= max_steps=30"):
        gym.make_vec(V1, num_envs=2, max_steps=30)
    longer = gym.make_vec(V1, num_envs=2, max_steps=30, max_episode_steps=30)
    assert longer.unwrapped.max_steps == 30
    for bad in (0, 2.5, True, "20"):
        with pytest.raises(ValueError, match="max_episode_steps"):
            EngineMountRefineV1VectorEnv(2, max_episode_steps=bad)


def _assert_same_info(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_info(a[key], b[key])
        else:
            np.testing.assert_array_equal(a[key], b[key])


@pytest.mark.parametrize("name", ["paper", "i4-car"])
def test_vector_twin_equals_n_single_environments(name):
    n, seed, max_steps = 3, 40, 4
    envs = gym.make_vec(V1, num_envs=n, problem=name, max_steps=max_steps)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    singles = [gym.make(V1, problem=name, max_steps=max_steps) for _ in range(n)]
    obs, infos = envs.reset(seed=seed)
    for i, env in enumerate(singles):
        single_obs, single_info = env.reset(seed=seed + i)
        np.testing.assert_array_equal(obs[i], single_obs)
        _assert_same_info(_unbatch(infos, i), single_info)
    dim = problems.get(name).dim
    rng = np.random.default_rng(1)
    for t in range(10):
        if t == 5:  # a partial reset puts the sub-environments out of phase
            mask = np.array([True, False, True])
            obs, infos = envs.reset(seed=seed + 50, options={"reset_mask": mask})
            for i in np.flatnonzero(mask):
                single_obs, single_info = singles[i].reset(seed=seed + 50 + int(i))
                np.testing.assert_array_equal(obs[i], single_obs)
                _assert_same_info(_unbatch(infos, i), single_info)
        actions = rng.uniform(-1, 1, (n, dim)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        for i, env in enumerate(singles):
            single_obs, reward, term, trunc, info = env.step(actions[i])
            assert (rewards[i], terminated[i], truncated[i]) == (reward, term, trunc)
            if trunc:
                np.testing.assert_array_equal(infos["final_obs"][i], single_obs)
                assert single_obs[-1] == 0.0
                _assert_same_info(_unbatch(infos["final_info"], i), info)
                single_obs, info = env.reset()
            np.testing.assert_array_equal(obs[i], single_obs)
            _assert_same_info(_unbatch(infos, i), info)


def test_info_keeps_v0_keys_and_adds_steps_left():
    v0, v1 = gym.make(V0, problem="i4-car"), gym.make(V1, problem="i4-car")
    _, info0 = v0.reset(seed=1)
    _, info1 = v1.reset(seed=1)
    assert set(info1) == set(info0) | {"steps_left"}
    action = np.full(31, 0.3, dtype=np.float32)
    info0, info1 = v0.step(action)[4], v1.step(action)[4]
    assert set(info1) == set(info0) | {"steps_left"}
    assert {"cost", "feasible", "constraints"} <= set(info1)
    for key in info0:
        if isinstance(info0[key], dict):
            _assert_same_info(info0[key], info1[key])
        else:
            np.testing.assert_array_equal(info0[key], info1[key])


def test_pickled_environment_continues_the_same_episode():
    env = gym.make(V1, problem="i4-car", max_steps=6)
    env.reset(seed=9)
    for _ in range(2):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = np.linspace(-1, 1, 31).astype(np.float32)
    for _ in range(4):
        a, b = env.step(action), clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:4] == b[1:4] and a[4]["steps_left"] == b[4]["steps_left"]
    assert a[3]


@pytest.mark.parametrize("name", ["paper", "i4-car"])
def test_v0_observation_is_unchanged_and_is_v1s_prefix(name):
    problem = problems.get(name)
    envs = [
        gym.make(V0, problem=name),
        EngineMountRefineEnv(problem=name),
        gym.make(V1, problem=name),
    ]
    size = 8 + problem.dim + problem.space.n_mounts
    assert envs[0].observation_space.shape == envs[1].observation_space.shape == (size,)
    results = [env.reset(seed=12) for env in envs]
    rng = np.random.default_rng(5)
    for _ in range(3):
        (made, info), (direct, _), (v1, _) = results
        np.testing.assert_array_equal(made, direct)
        np.testing.assert_array_equal(made, v1[:size])
        # v0's observation: the problem's own engine (zeros), the normalised design, log peaks
        expected = np.concatenate(
            [
                np.zeros(8),
                np.clip(problem.space.to_normalized(info["design"][None])[0], -1, 1),
                peak_observation(info["mount_peaks_um"]),
            ]
        ).astype(np.float32)
        np.testing.assert_allclose(made, expected, rtol=0, atol=1e-6)
        action = rng.uniform(-1, 1, problem.dim).astype(np.float32)
        results = [(step[0], step[4]) for step in (env.step(action) for env in envs)]
