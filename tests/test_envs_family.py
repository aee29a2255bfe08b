"""EngineMountRandomized-v0 over a family of problems (``problems=``): the member draw, the
block-wise union action layout, the one-hot observation, the vector twin and bad input."""

from __future__ import annotations

import itertools
import math
import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from test_envs import _vector_rollout, assert_same, rollout

from mount_env import problems
from mount_env.envs import EngineRanges
from mount_env.envs import engine_mount_randomized as randomized
from mount_env.envs._core import engine_context, engine_parameters
from mount_env.envs.engine_mount_randomized import FAMILIES, FamilyLayout

RANDOMIZED = "mount_env/EngineMountRandomized-v0"
CARS = ("i4-car", "i3-car", "v6-60")
MIXED = ("paper", "paper-admissible")  # one layout, different constraints (and none)


def make(members: Any, **kwargs: Any) -> gym.Env:
    return gym.make(RANDOMIZED, problems=members, **kwargs)


def make_vec(members: Any, n: int, mode: str = "vector_entry_point", **kwargs: Any):
    if mode == "sync":
        kwargs["vector_kwargs"] = {"autoreset_mode": AutoresetMode.SAME_STEP}
    return gym.make_vec(RANDOMIZED, num_envs=n, vectorization_mode=mode, problems=members, **kwargs)


def cars_member_action(action: np.ndarray, name: str) -> np.ndarray:
    """By hand: the family action of "cars" is 12 positions | 12 angles | 6 leads | 12 stiffness
    values (the V6's layout); a member takes the leading entries of each block."""
    space = problems.get(name).space
    n, c = 3 * space.n_mounts, space.n_cylinders
    blocks = [action[..., 0:n], action[..., 12 : 12 + n], action[..., 24 : 24 + c]]
    return np.concatenate([*blocks, action[..., 30 : 30 + n]], axis=-1)


def seed_drawing(env: gym.Env, name: str) -> int:
    """The first seed whose reset draws the member ``name``."""
    for seed in range(100):
        if env.reset(seed=seed)[1]["problem"] == name:
            return seed
    raise AssertionError(f"no seed < 100 draws {name}")


# The checkers and the spaces ------------------------------------------------------------------


@pytest.mark.parametrize("members", [CARS, MIXED, ("i4-car",)])
def test_both_checkers_stay_silent_on_a_family(members):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = make(list(members))
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
        env.close()


def test_the_cars_layout_is_the_block_wise_union_of_the_members():
    env = make("cars")
    layout = env.unwrapped.layout
    assert layout.block_sizes == (12, 12, 6, 12)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (42,), np.float32)
    assert env.observation_space == gym.spaces.Box(-1.0, 1.0, (8 + 3,), np.float32)
    action = np.arange(42.0)
    for k, name in enumerate(CARS):
        np.testing.assert_array_equal(
            layout.member_part(action, k), cars_member_action(action, name)
        )
    # The inline three ignores mount 4 (x4 y4 z4, its angles and stiffness) and leads 4-6.
    ignored = sorted(set(range(42)) - set(layout.takes[1].tolist()))
    assert ignored == [9, 10, 11, 21, 22, 23, 27, 28, 29, 39, 40, 41]
    same = FamilyLayout((problems.get("i4-car").space, problems.get("i4-car-robust").space))
    assert same.dim == 31 and all((t == np.arange(31)).all() for t in same.takes)


CARS_LAYOUT = FamilyLayout(tuple(problems.get(n).space for n in CARS))


@given(values=arrays(np.float64, 42, elements=st.floats(-5, 5)), k=st.sampled_from([0, 1, 2]))
def test_embed_inverts_member_part_and_fills_the_ignored_entries(values, k):
    layout = CARS_LAYOUT
    member = values[: layout.spaces[k].dim]
    padded = layout.embed(member, k, fill=np.nan)
    np.testing.assert_array_equal(layout.member_part(padded, k), member)
    np.testing.assert_array_equal(padded[~np.isnan(padded)], member)  # the order is kept
    assert np.count_nonzero(layout.embed(member + 10.0, k)) == member.size  # 0 elsewhere
    with pytest.raises(ValueError, match=r"spaces\[1\]\.dim = 30"):
        layout.embed(values[:31], 1)


def test_a_one_member_family_is_the_problem_bit_for_bit():
    family, single = make(["i4-car"]), gym.make(RANDOMIZED, problem="i4-car")
    a, b = rollout(family, 4, 3), rollout(single, 4, 3)
    for x, y in zip(a, b, strict=True):  # the same draws, observations and rewards
        assert_same(x[:-1], y[:-1])
        info = x[-1]
        assert info.pop("problem") == "i4-car" and info.pop("problem_index") == 0
        assert_same(info, y[-1])


@pytest.mark.parametrize("name", list(FAMILIES))
def test_every_named_family_works_with_the_default_ranges(name):
    env = make(name)
    assert [p.name for p in env.unwrapped.problems] == list(FAMILIES[name])
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space


def test_every_family_of_the_car_problems_works_with_the_default_ranges():
    cars = ("i4-car", "i3-car", "v6-60", "i4-car-robust")
    for r in (2, 3, 4):
        for members in itertools.permutations(cars, r):
            make(list(members))  # no ValueError: no member's context is clipped


# The draw ------------------------------------------------------------------------------------


def test_the_member_is_drawn_first_then_the_factors_with_the_envs_rng():
    env = make("cars")
    for seed in range(6):
        _, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)  # what Gymnasium seeds np_random with
        k = int(rng.integers(3))
        assert info["problem_index"] == k and info["problem"] == CARS[k]
        np.testing.assert_array_equal(info["engine_factors"], EngineRanges().sample(rng))
        member = problems.get(CARS[k])
        expected = tuple(EngineRanges.apply(e, info["engine_factors"]) for e in member.scenarios)
        assert env.unwrapped.scenarios == expected
        assert env.unwrapped.problem.name == CARS[k] and env.unwrapped.problem_index == k
        assert env.unwrapped.design_space == member.space


def test_the_member_draw_is_seeded_and_uniform():
    def draws(seed: int, n: int) -> list[int]:
        env = make("cars")
        out = [env.reset(seed=seed)[1]["problem_index"]]
        out += [env.reset()[1]["problem_index"] for _ in range(n - 1)]
        return out

    assert draws(3, 50) == draws(3, 50)
    assert draws(3, 50) != draws(4, 50)
    assert set(draws(3, 50)) == {0, 1, 2}
    n = 600
    counts = np.bincount(draws(0, n), minlength=3)
    sigma = math.sqrt(n * (1 / 3) * (2 / 3))  # binomial(n, 1/3) for each member
    assert np.all(np.abs(counts - n / 3) < 4.5 * sigma), counts


# Observations and rewards ---------------------------------------------------------------------


def test_the_observation_is_the_context_then_the_one_hot_member():
    env = make("cars")
    reference = engine_parameters(problems.get("i4-car").scenarios[0])
    seen = set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(obs[:8], engine_context(env.unwrapped.engine, reference))
        np.testing.assert_array_equal(obs[8:], np.eye(3, dtype=np.float32)[info["problem_index"]])
        obs, *_, step_info = env.step(env.action_space.sample())
        assert obs[8 + step_info["problem_index"]] == 1.0 and obs[8:].sum() == 1.0
        seen.add(info["problem"])
    assert seen == set(CARS)


def test_the_reward_is_minus_the_drawn_members_penalized_on_the_drawn_engines():
    env = make("cars")
    rng = np.random.default_rng(1)
    seen = set()
    for seed in [seed_drawing(env, name) for name in CARS] + [40, 41, 42]:
        _, info = env.reset(seed=seed)
        name, drawn = info["problem"], env.unwrapped.scenarios
        member = problems.get(name)
        action = rng.uniform(-1.2, 1.2, 42).astype(np.float32)
        _, reward, *_, step_info = env.step(action)
        clipped = np.clip(action.astype(np.float64), -1.0, 1.0)
        design = member.space.to_physical(cars_member_action(clipped, name)[None])
        verdict = member.evaluate(design, scenarios=[drawn])
        assert reward == pytest.approx(-verdict.penalized[0], rel=1e-12)
        assert step_info["value"] == pytest.approx(verdict.value[0], rel=1e-12)
        assert list(step_info["constraints"]) == list(member.constraint_names)
        got = step_info["design"]
        assert got.shape == (42,)
        np.testing.assert_array_equal(cars_member_action(got, name), design[0])
        layout = env.unwrapped.layout
        np.testing.assert_array_equal(got, layout.embed(design[0], info["problem_index"]))
        peaks = step_info["mount_peaks_um"]
        n_mounts = member.space.n_mounts
        assert peaks.shape == (4,) and np.all(peaks[:n_mounts] > 0) and not peaks[n_mounts:].any()
        assert step_info["D_um"] > 0
        assert step_info["problem"] == name
        seen.add(name)
    assert seen == set(CARS)


_I3_IN_CARS: list[gym.Env] = []


def i3_in_cars() -> gym.Env:
    """A "cars" env that drew the inline three (built once: stepping it draws nothing new)."""
    if not _I3_IN_CARS:
        env = make("cars")
        seed_drawing(env, "i3-car")
        _I3_IN_CARS.append(env)
    return _I3_IN_CARS[0]


@settings(max_examples=15, deadline=None)
@given(junk=arrays(np.float32, 12, elements=st.floats(-3.0, 3.0, width=32)))
def test_the_entries_a_member_ignores_do_not_change_its_reward(junk):
    env = i3_in_cars()
    ignored = [9, 10, 11, 21, 22, 23, 27, 28, 29, 39, 40, 41]  # mount 4, leads 4-6
    action = np.random.default_rng(0).uniform(-1, 1, 42).astype(np.float32)
    other = action.copy()
    other[ignored] = junk
    used = action.copy()
    used[5] = -used[5]  # a used entry (z2) does change it
    rewards = env.unwrapped.reward_batch(np.stack([action, other, used]))
    assert rewards[0] == rewards[1] != rewards[2]
    assert env.step(other)[1] == rewards[0]


def test_batch_scores_are_the_drawn_members():
    env = make("cars")
    seed_drawing(env, "v6-60")
    member = problems.get("v6-60")
    actions = np.random.default_rng(2).uniform(-1, 1, (4, 42))
    out = env.unwrapped.constrained_batch(actions)
    np.testing.assert_array_equal(out.penalized, -env.unwrapped.reward_batch(actions))
    scenarios = [env.unwrapped.scenarios] * 4
    verdict = member.evaluate(member.space.to_physical(actions), scenarios=scenarios)
    np.testing.assert_allclose(out.value, verdict.value, rtol=1e-12)
    assert out.constraints.shape == (4, member.n_constraints)
    with pytest.raises(ValueError, match=r"\(n, 42\)"):
        env.unwrapped.reward_batch(actions[:, :31])


# The vector twin -----------------------------------------------------------------------------


@pytest.mark.parametrize("members", [CARS, MIXED])
def test_vector_entry_point_equals_sync_vector_env(members):
    vector = _vector_rollout(make_vec(list(members), 6), 2, 5)
    sync = _vector_rollout(make_vec(list(members), 6, "sync"), 2, 5)
    assert_same(vector, sync)  # observations, rewards and infos (masks, paddings) alike
    indices = [r[-1]["problem_index"] for r in vector if "problem_index" in r[-1]]
    assert len(np.unique(np.concatenate(indices))) == len(members)


def test_the_vector_env_evaluates_once_per_member_present(monkeypatch):
    envs = make_vec("cars", 8)
    envs.reset(seed=0)
    present = set(envs.unwrapped.problem_indices.tolist())
    calls = []
    real = randomized.evaluate_problem

    def counting(problem, designs, scenarios=None, **kwargs):
        calls.append((problem.name, len(designs)))
        return real(problem, designs, scenarios, **kwargs)

    monkeypatch.setattr(randomized, "evaluate_problem", counting)
    obs, _, *_, infos = envs.step(np.zeros((8, 42)))
    assert sorted(name for name, _ in calls) == sorted(CARS[k] for k in present)
    assert sum(n for _, n in calls) == 8 and len(present) > 1
    final = infos["final_info"]
    for i, k in enumerate(envs.unwrapped.problem_indices.tolist()):
        assert obs[i, 8 + k] == 1.0  # the autoreset's draw
    assert final["problem"].dtype == object and set(final["problem"]) == {CARS[k] for k in present}


def test_family_envs_render_the_drawn_members_design():
    env = make("cars", render_mode="rgb_array")
    seed_drawing(env, "i3-car")
    env.step(env.action_space.sample())
    assert env.render().shape[2] == 3
    envs = make_vec("cars", 3, render_mode="rgb_array")
    envs.reset(seed=0)
    envs.step(np.zeros((3, 42)))
    frames = envs.render()
    assert len(frames) == 3 and all(f.ndim == 3 for f in frames)


# Specs and pickles ---------------------------------------------------------------------------


@pytest.mark.parametrize("members", [["i4-car", "i3-car"], "cars"])
def test_a_family_round_trips_through_the_spec_and_pickles(members):
    env = make(members)
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert [p.name for p in again.unwrapped.problems] == [p.name for p in env.unwrapped.problems]
    assert_same(rollout(env, 1, 3), rollout(again, 1, 3))
    envs = make_vec(members, 2)
    vec_again = gym.make_vec(EnvSpec.from_json(envs.spec.to_json()))
    assert vec_again.single_action_space == envs.single_action_space
    env.reset(seed=5)
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    assert_same(env.step(action), clone.step(action))


# Bad input -----------------------------------------------------------------------------------


@pytest.mark.parametrize("vector", [False, True])
def test_bad_problems_raise_value_error_naming_the_parameter(vector):
    def build(**kwargs: Any) -> Any:
        if vector:
            return gym.make_vec(RANDOMIZED, 2, vectorization_mode="vector_entry_point", **kwargs)
        return gym.make(RANDOMIZED, **kwargs)

    with pytest.raises(ValueError, match=r"problems\[1\]: unknown problem 'nope'; known .*i3-car"):
        build(problems=["i4-car", "nope"])
    with pytest.raises(ValueError, match="problems must name at least one problem"):
        build(problems=[])
    with pytest.raises(ValueError, match=r"problems must not list a problem twice.*'i4-car'"):
        build(problems=["i4-car", "i3-car", "i4-car"])
    with pytest.raises(ValueError, match="problem= or problems=, not both"):
        build(problem="i4-car", problems=["i4-car"])
    with pytest.raises(ValueError, match="problems= or engine=/design_space="):
        build(problems=["paper"], engine=problems.get("paper").scenarios[0])
    with pytest.raises(ValueError, match="unknown family 'trucks'; known families: cars"):
        build(problems="trucks")
    with pytest.raises(ValueError, match=r"problems\[0\] must be a registered problem name"):
        build(problems=[3])
    with pytest.raises(ValueError, match="problems must be a family name"):
        build(problems=problems.get("paper"))


def test_ranges_that_clip_a_members_context_raise_naming_member_and_field():
    # k_x: i3-car 2.75e5, v6-60 4.0e5 N/m, so ×3.2 on v6-60 is 4.65 × the reference (i3-car's).
    stiff = EngineRanges(mount_stiffness=(0.5, 3.2))
    make(["i3-car"], ranges=stiff)  # alone it stays inside ×4
    with pytest.raises(ValueError, match=r"mount_stiffness_x_n_m = 4.65 .*problems\[1\] \('v6-60'"):
        make(["i3-car", "v6-60"], ranges=stiff)
    with pytest.raises(ValueError, match=r"rotating_mass_kg .*problems\[1\] \('paper'"):
        make(["i4-car", "paper"])  # the paper's masses are ×6 a car's
