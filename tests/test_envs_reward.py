"""reward= (value, log, normalized) and info["cost"]: each scale against its formula computed here
from Problem.evaluate, the checkers on every id, the fast step, the vector twins and families."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st

import mount_env
from mount_env import problems
from mount_env.envs import ENV_IDS, REWARD_MODES
from mount_env.envs._core import REWARD_REFERENCE_DESIGNS


def _reference(problem) -> tuple[float, float]:
    """(random median, best known) computed here, not by the environment's code."""
    designs = problem.random_designs(REWARD_REFERENCE_DESIGNS, seed=0)
    return float(np.median(problem.evaluate(designs).penalized)), problem.best_known.value


def _expected(mode: str, penalized: float, problem) -> float:
    if mode == "value":
        return -penalized
    if mode == "log":
        return -math.log(penalized)
    median, best = _reference(problem)
    return (math.log(median) - math.log(penalized)) / (math.log(median) - math.log(best))


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("mode", ["log", "normalized"])
def test_every_id_passes_the_checker_on_every_scale(env_id, mode):
    env = gym.make(env_id, reward=mode)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("mode", REWARD_MODES)
@pytest.mark.parametrize("name", ["paper", "paper-admissible", "i4-car-robust"])
@settings(max_examples=4, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_each_scale_is_its_formula_and_cost_is_the_violation(mode, name, seed):
    problem = problems.get(name)
    env = gym.make("mount_env/EngineMount-v0", problem=name, reward=mode)
    env.reset(seed=seed)
    action = env.action_space.sample()
    _, reward, _, _, info = env.step(action)
    result = problem.evaluate(info["design"])
    penalized = float(result.penalized[0])
    assert reward == pytest.approx(_expected(mode, penalized, problem), rel=1e-12, abs=1e-12)
    violation = float(np.clip(result.constraints[0], 0.0, None).sum())
    assert info["cost"] == pytest.approx(violation, rel=1e-12, abs=0.0)
    assert info["feasible"] == (info["cost"] == 0.0)
    # the constrained view optimisers get is the problem's, on any scale
    constrained = env.unwrapped.constrained_batch(action[None])
    assert constrained.penalized[0] == pytest.approx(penalized, rel=1e-12)


@pytest.mark.parametrize("name", ["paper", "i4-car"])
def test_normalized_is_one_at_the_best_known_and_zero_at_the_random_median(name):
    problem = problems.get(name)
    env = gym.make("mount_env/EngineMount-v0", problem=name, reward="normalized")
    env.reset(seed=0)
    best = problem.space.to_normalized(np.array(problem.best_known.design))
    _, reward, _, _, _ = env.step(best.astype(np.float64))
    assert reward == pytest.approx(1.0, abs=1e-6)  # the stored best-known value is rounded
    actions = problem.space.to_normalized(problem.random_designs(REWARD_REFERENCE_DESIGNS, seed=0))
    rewards = env.unwrapped.reward_batch(actions)
    # the anchor designs themselves: their median is 0 up to the two middle designs' spread (an
    # even count's median averages them, on the log scale here, on the linear scale there)
    assert abs(float(np.median(rewards))) < 1e-4
    assert -3.0 < rewards.min() and rewards.max() <= 1.0 + 1e-6  # order one


@pytest.mark.parametrize("mode", ["log", "normalized"])
def test_the_fast_step_and_the_general_step_agree_on_every_scale(mode):
    fast = gym.make("mount_env/EngineMount-v0", reward=mode)
    general = gym.make("mount_env/EngineMount-v0", reward=mode)
    general.unwrapped._general_step = True
    for seed in range(5):
        fast.reset(seed=seed)
        general.reset(seed=seed)
        action = fast.action_space.sample()
        a, b = fast.step(action), general.step(action)
        assert a[1] == b[1]
        assert a[4]["cost"] == b[4]["cost"] == 0.0
        assert list(a[4]) == list(b[4])


@pytest.mark.parametrize("mode", REWARD_MODES)
def test_the_vector_twin_gives_the_single_environments_rewards(mode):
    n = 4
    vec = gym.make_vec(
        "mount_env/EngineMount-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        problem="paper-admissible",
        reward=mode,
    )
    vec.reset(seed=1)
    actions = vec.action_space.sample()
    _, rewards, _, _, infos = vec.step(actions)
    infos = infos["final_info"]  # every episode ends in its step (SAME_STEP autoreset)
    single = gym.make("mount_env/EngineMount-v0", problem="paper-admissible", reward=mode)
    single.reset(seed=1)
    for i in range(n):
        _, reward, _, _, info = single.step(actions[i])
        assert rewards[i] == pytest.approx(reward, rel=1e-12, abs=1e-12)
        assert infos["cost"][i] == pytest.approx(info["cost"], rel=1e-12, abs=0.0)


def test_a_family_scales_each_member_by_its_own_anchors():
    vec = gym.make_vec(
        "mount_env/EngineMountRandomized-v0",
        num_envs=6,
        vectorization_mode="vector_entry_point",
        problems="inline-cars",
        reward="log",
    )
    vec.reset(seed=3)
    _, rewards, _, _, infos = vec.step(vec.action_space.sample())
    infos = infos["final_info"]
    # log: −log(penalized) of each member's own evaluation, whichever member it is
    assert np.allclose(rewards, -np.log(infos["penalized"]), rtol=1e-12, atol=0.0)
    env = gym.make(
        "mount_env/EngineMountRandomized-v0", problems="inline-cars", reward="normalized"
    )
    seen = set()
    for seed in range(12):
        env.reset(seed=seed)
        _, reward, _, _, info = env.step(env.action_space.sample())
        member = problems.get(info["problem"])
        seen.add(member.name)
        median, best = _reference(member)
        expected = (math.log(median) - math.log(info["penalized"])) / (
            math.log(median) - math.log(best)
        )
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert seen == {"i4-car", "i3-car"}


def test_bad_scales_are_refused_with_the_allowed_values():
    with pytest.raises(ValueError, match=r"reward must be one of \['value', 'log', 'normalized'\]"):
        gym.make("mount_env/EngineMount-v0", reward="linear")
    no_best = problems.Problem(
        name="no-best", space=mount_env.PAPER_SPACE, scenarios=(mount_env.PAPER_ENGINE,)
    )
    with pytest.raises(ValueError, match=r"needs a best-known value.*'no-best'"):
        gym.make("mount_env/EngineMount-v0", problem=no_best, reward="normalized")
    env = gym.make("mount_env/EngineMount-v0", problem=no_best, reward="log")  # log needs none
    env.reset(seed=0)
    assert np.isfinite(env.step(env.action_space.sample())[1])
