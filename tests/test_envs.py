"""The Gymnasium environments: API conventions, checkers, physics agreement, vector twins."""

from __future__ import annotations

import dataclasses
import pickle
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from mount_env import (
    PAPER_DESIGNS,
    PAPER_ENGINE,
    PAPER_SPACE,
    DesignSpace,
    peak_displacement,
    rigid_body_modes,
)
from mount_env.envs import ENV_IDS, EngineMountRefineEnv, EngineRanges, register_envs
from mount_env.envs import _core as core
from mount_env.problems import core as problem_core

ONE_STEP_IDS = ("mount_env/EngineMount-v0", "mount_env/EngineMountRandomized-v0")
REFINE = "mount_env/EngineMountRefine-v0"
REFINE_V1 = "mount_env/EngineMountRefine-v1"
REFINES = (REFINE, REFINE_V1)
RANDOMIZED = "mount_env/EngineMountRandomized-v0"
INFO_KEYS = {
    "design",
    "mount_peaks_um",
    "D_um",
    "natural_frequencies_hz",
    "rigid_body_modes",
    "reward_terms",
    "value",
    "penalized",
    "feasible",
    "cost",
    "constraints",
}


def assert_same(a: Any, b: Any, path: str = "") -> None:
    """Exact equality of nested results: same types, keys, shapes, dtypes and values."""
    assert type(a) is type(b), f"{path}: {type(a)} != {type(b)}"
    if isinstance(a, dict):
        assert a.keys() == b.keys(), f"{path}: keys differ by {a.keys() ^ b.keys()}"
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, tuple | list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert (a.shape, a.dtype) == (b.shape, b.dtype), f"{path}: {a.shape, a.dtype, b.shape}"
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                assert_same(x, y, f"{path}[{i}]")
        else:
            np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"


def rollout(env: gym.Env, seed: int, steps: int) -> list[Any]:
    """Everything a seeded rollout returns, resetting whenever an episode ends."""
    env.action_space.seed(seed)
    record: list[Any] = [env.reset(seed=seed)]
    for _ in range(steps):
        result = env.step(env.action_space.sample())
        record.append(result)
        if result[2] or result[3]:
            record.append(env.reset())
    return record


# Registration and the checkers ---------------------------------------------------------------


def test_every_id_is_registered_once_with_a_vector_entry_point():
    assert set(ENV_IDS) <= set(gym.registry)
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.vector_entry_point is not None
        # v0 episodes end by themselves (no TimeLimit); v1 registers its horizon
        assert spec.max_episode_steps == (20 if env_id == REFINE_V1 else None)
    assert {i for i in gym.registry if i.startswith("mount_env/")} == set(ENV_IDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # re-registering would warn "Overriding environment"
        register_envs()
        register_envs()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", ".*is out of date", DeprecationWarning)  # v0: v1 exists
        env = gym.make(env_id)
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
        env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spaces_are_float32_and_fixed(env_id):
    env = gym.make(env_id)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (22,), np.float32)
    assert env.observation_space.dtype == np.float32
    assert np.all(env.observation_space.low == -1) and np.all(env.observation_space.high == 1)
    spaces_before = (env.action_space, env.observation_space)
    rollout(env, 0, 3)
    assert (env.action_space, env.observation_space) == spaces_before
    assert env.unwrapped.design_space is PAPER_SPACE
    assert env.unwrapped.metadata["render_modes"] == ["rgb_array", "human"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_step_returns_python_types_and_the_documented_info(env_id):
    env = gym.make(env_id)
    env.reset(seed=3)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs in env.observation_space
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert INFO_KEYS <= info.keys()
    assert info["design"].dtype == np.float64 and info["design"].shape == (22,)
    assert info["mount_peaks_um"].shape == (3,) and info["natural_frequencies_hz"].shape == (6,)
    assert type(info["D_um"]) is float and info["D_um"] == info["mount_peaks_um"].max()
    weights = env.unwrapped.reward_weights
    assert reward == sum(weights[k] * v for k, v in info["reward_terms"].items())
    assert info["reward_terms"] == {"value": -info["D_um"], "penalty": 0.0}
    assert info["value"] == info["D_um"] and info["penalized"] == info["D_um"]
    assert info["feasible"] is True and info["constraints"] == {}


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_rollouts_are_identical(env_id):
    first = rollout(gym.make(env_id), 11, 25)
    assert_same(first, rollout(gym.make(env_id), 11, 25))
    assert first[1][1] != rollout(gym.make(env_id), 12, 25)[1][1]  # other seed, other actions


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_pickled_environment_behaves_the_same(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    rollout(env, 5, 7)
    clone = pickle.loads(pickle.dumps(env))
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(6, 22)).astype(np.float32)
    for a in actions:
        first, second = env.step(a), clone.step(a)
        assert_same(first, second)
        if first[2] or first[3]:
            assert_same(env.reset(), clone.reset())
    assert_same(env.render(), clone.render())


# Physics agreement ---------------------------------------------------------------------------

unbounded_actions = arrays(
    np.float64, (22,), elements=st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
)


@pytest.mark.parametrize("env_id", ONE_STEP_IDS)
@given(action=unbounded_actions)
def test_reward_is_minus_the_peak_displacement_in_um_of_the_clipped_design(env_id, action):
    env = gym.make(env_id)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(action)
    design = PAPER_SPACE.to_physical(np.clip(action, -1.0, 1.0))
    engine = env.unwrapped.engine
    np.testing.assert_array_equal(info["design"], design)
    assert reward == pytest.approx(-peak_displacement(design, engine) * 1e6, rel=1e-12)
    assert (terminated, truncated) == (True, False)


@pytest.mark.parametrize("env_id", ONE_STEP_IDS)
def test_paper_designs_give_their_peak_displacement(env_id):
    env = gym.make(env_id)
    for design in PAPER_DESIGNS.values():
        env.reset(seed=1)
        action = PAPER_SPACE.to_normalized(design)
        _, reward, *_ = env.step(action)
        expected = peak_displacement(design, env.unwrapped.engine) * 1e6
        assert reward == pytest.approx(-expected, rel=1e-9)


COINCIDENT = PAPER_SPACE.to_physical(np.zeros(22))  # all three mounts at one point


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_flags_the_rigid_body_modes_of_the_design(env_id):
    """Coincident mounts leave three free rotations; a paper design leaves none."""
    for design, n_free in ((COINCIDENT, 3), (PAPER_DESIGNS["paper-run-2"], 0)):
        env = gym.make(env_id)
        if env_id in REFINES:
            _, info = env.reset(seed=0, options={"design": design})
        else:
            env.reset(seed=0)
            info = env.step(PAPER_SPACE.to_normalized(design))[4]
        flags = info["rigid_body_modes"]
        assert flags.dtype == np.bool_ and flags.shape == (6,) and flags.sum() == n_free
        np.testing.assert_array_equal(flags, rigid_body_modes(info["design"], env.unwrapped.engine))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_infos_flag_the_rigid_body_modes_of_each_design(env_id):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    designs = np.stack([COINCIDENT, PAPER_DESIGNS["paper-run-2"]])
    if env_id in REFINES:
        _, infos = envs.reset(seed=0, options={"design": designs})
    else:
        envs.reset(seed=0)
        engines = envs.unwrapped.engines if env_id == RANDOMIZED else envs.unwrapped.engine
        infos = envs.step(PAPER_SPACE.to_normalized(designs))[4]["final_info"]
    flags = infos["rigid_body_modes"]
    assert flags.dtype == np.bool_ and flags.shape == (2, 6)
    assert flags.sum(axis=1).tolist() == [3, 0]
    if env_id not in REFINES:
        np.testing.assert_array_equal(flags, rigid_body_modes(infos["design"], engines))


@pytest.mark.parametrize("env_id", ONE_STEP_IDS)
@given(
    actions=arrays(
        np.float64, st.tuples(st.integers(0, 6), st.just(22)), elements=st.floats(-3.0, 3.0)
    )
)
def test_reward_batch_matches_step_and_leaves_state_alone(env_id, actions):
    env = gym.make(env_id)
    env.reset(seed=4)
    unwrapped = env.unwrapped
    rng_state = unwrapped.np_random.bit_generator.state
    engine = unwrapped.engine
    rewards = unwrapped.reward_batch(actions)
    assert rewards.shape == (actions.shape[0],) and rewards.dtype == np.float64
    assert unwrapped.np_random.bit_generator.state == rng_state and unwrapped.engine is engine
    for a, r in zip(actions, rewards, strict=True):
        assert env.step(a)[1] == pytest.approx(r, rel=1e-12)


@pytest.mark.parametrize("env_id", ONE_STEP_IDS)
def test_reward_batch_rejects_bad_batches(env_id):
    unwrapped = gym.make(env_id).unwrapped
    unwrapped.reset(seed=0)
    for bad in (np.zeros(22), np.zeros((3, 21)), np.full((2, 22), np.nan), [["a"] * 22]):
        with pytest.raises(ValueError, match="actions"):
            unwrapped.reward_batch(bad)


# Bad and out-of-range actions ----------------------------------------------------------------


@st.composite
def non_finite_actions(draw):
    action = draw(arrays(np.float64, (22,), elements=st.floats(-1.0, 1.0)))
    index = draw(st.integers(0, 21))
    action[index] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return action


@pytest.mark.parametrize("env_id", ENV_IDS)
@given(action=non_finite_actions())
def test_non_finite_actions_raise_value_error(env_id, action):
    env = gym.make(env_id, disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action.*finite") as error:
        env.step(action)
    assert "clipped" in str(error.value)  # says what is allowed


@pytest.mark.parametrize("env_id", ENV_IDS)
@given(shape=array_shapes(min_dims=0, max_dims=3, max_side=23).filter(lambda s: s != (22,)))
def test_wrongly_shaped_actions_raise_value_error(env_id, shape):
    env = gym.make(env_id, disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(22,\), got shape"):
        env.step(np.zeros(shape))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_non_numeric_actions_raise_value_error(env_id):
    env = gym.make(env_id, disable_env_checker=True)
    env.reset(seed=0)
    for bad in (["x"] * 22, np.zeros(22, dtype=complex), None):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


@pytest.mark.parametrize("env_id", ENV_IDS)
@given(action=unbounded_actions)
def test_out_of_range_actions_are_clipped(env_id, action):
    first, second = gym.make(env_id), gym.make(env_id)
    first.reset(seed=8)
    second.reset(seed=8)
    assert_same(first.step(action), second.step(np.clip(action, -1.0, 1.0)))


# Constructor arguments -----------------------------------------------------------------------

_SHORT_SPACE = DesignSpace(
    PAPER_SPACE.names[:-1],
    PAPER_SPACE.units[:-1],
    PAPER_SPACE.lower[:-1],
    PAPER_SPACE.upper[:-1],
    n_cylinders=3,
)

COMMON_BAD_ARGS = [
    ({"engine": "paper"}, "engine"),
    ({"design_space": "wide"}, "design_space"),
    ({"design_space": _SHORT_SPACE}, "design_space.n_cylinders"),
    ({"render_mode": "ascii"}, "render_mode"),
    ({"reward_weights": {"comfort": 1.0}}, "reward_weights"),
    ({"reward_weights": {"value": float("nan")}}, "reward_weights"),
    ({"reward_weights": {}}, "reward_weights"),
]
_REFINE_BAD_ARGS = [
    ({"max_steps": 0}, "max_steps"),
    ({"max_steps": 2.5}, "max_steps"),
    ({"max_steps": True}, "max_steps"),
    ({"max_step": 0.0}, "max_step"),
    ({"max_step": float("nan")}, "max_step"),
    ({"max_step": 2.5}, "max_step"),
]
SPECIFIC_BAD_ARGS = {
    REFINE: _REFINE_BAD_ARGS,
    REFINE_V1: _REFINE_BAD_ARGS,
    RANDOMIZED: [
        ({"ranges": "wide"}, "ranges"),
        ({"ranges": EngineRanges(mount_stiffness=(0.1, 1.0))}, "ranges reach"),
    ],
}


@pytest.mark.parametrize(
    ("env_id", "kwargs", "name"),
    [(env_id, kwargs, name) for env_id in ENV_IDS for kwargs, name in COMMON_BAD_ARGS]
    + [(env_id, k, n) for env_id, cases in SPECIFIC_BAD_ARGS.items() for k, n in cases],
)
@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
def test_bad_constructor_arguments_raise_value_error_naming_them(env_id, kwargs, name, vector):
    with pytest.raises(ValueError, match=name):
        if vector:
            gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
        else:
            gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_env_rejects_bad_num_envs(env_id):
    for num_envs in (0, -1, 1.5):
        with pytest.raises(ValueError, match="num_envs"):
            gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point")


def test_engine_ranges_validate_their_fields():
    for bad in ((2.0, 1.0), (0.0, 1.0), (1.0, float("inf")), (1.0,), "ab"):
        with pytest.raises(ValueError, match=r"EngineRanges\.speed"):
            EngineRanges(speed=bad)
    assert EngineRanges(speed=[1, 2]).speed == (1.0, 2.0)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unknown_reset_options_raise(env_id):
    env = gym.make(env_id, disable_env_checker=True)
    with pytest.raises(ValueError, match="options"):
        env.reset(seed=0, options={"desing": None})


# EngineMount-v0 ------------------------------------------------------------------------------


def test_context_is_constant_zeros_for_the_paper_engine_and_tells_engines_apart():
    env = gym.make("mount_env/EngineMount-v0")
    obs, info = env.reset(seed=0)
    assert info == {}
    np.testing.assert_array_equal(obs, np.zeros(8, dtype=np.float32))
    assert_same(env.step(env.action_space.sample())[0], obs)
    fast = dataclasses.replace(PAPER_ENGINE, speed_rad_s=2 * PAPER_ENGINE.speed_rad_s)
    fast_obs, _ = gym.make("mount_env/EngineMount-v0", engine=fast).reset(seed=0)
    assert fast_obs[0] == pytest.approx(0.5) and np.all(fast_obs[1:] == 0.0)
    quiet = dataclasses.replace(PAPER_ENGINE, gas_pressure_pa=0.0, mount_damping_s=0.0)
    quiet_obs, _ = gym.make("mount_env/EngineMount-v0", engine=quiet).reset(seed=0)
    assert quiet_obs[3] == -1.0 and quiet_obs[7] == -1.0


def test_custom_engine_is_used_for_the_reward():
    soft = dataclasses.replace(PAPER_ENGINE, mount_stiffness_n_m=(20e3, 40e3, 20e3))
    env = gym.make("mount_env/EngineMount-v0", engine=soft)
    env.reset(seed=0)
    design = PAPER_DESIGNS["paper-run-2"]
    _, reward, *_ = env.step(PAPER_SPACE.to_normalized(design))
    assert env.unwrapped.engine is soft
    assert reward == pytest.approx(-peak_displacement(design, soft) * 1e6, rel=1e-9)


# EngineMountRefine-v0 ------------------------------------------------------------------------


def test_refine_starts_from_a_given_physical_design():
    env = gym.make(REFINE)
    design = PAPER_DESIGNS["paper-run-3"]
    obs, info = env.reset(seed=0, options={"design": design})
    assert info.keys() == INFO_KEYS - {"reward_terms"}
    np.testing.assert_array_equal(info["design"], design)
    np.testing.assert_allclose(obs[8:30], PAPER_SPACE.to_normalized(design), atol=1e-6)
    assert info["D_um"] == pytest.approx(peak_displacement(design) * 1e6, rel=1e-12)
    np.testing.assert_array_equal(obs[30:], core.peak_observation(info["mount_peaks_um"]))


def test_refine_draws_its_start_design_from_its_seed():
    first, _ = gym.make(REFINE).reset(seed=21)
    again, _ = gym.make(REFINE).reset(seed=21)
    other, _ = gym.make(REFINE).reset(seed=22)
    assert_same(first, again)
    assert not np.array_equal(first, other)


@pytest.mark.parametrize(
    "design",
    [
        np.zeros(21),
        np.zeros((2, 22)),
        np.where(np.arange(22) == 4, np.nan, PAPER_DESIGNS["paper-run-1"]),
        np.where(np.arange(22) == 0, 0.9, PAPER_DESIGNS["paper-run-1"]),  # x1 beyond 0.5 m
        "paper-run-1",
    ],
)
def test_refine_rejects_invalid_start_designs(design):
    env = gym.make(REFINE, disable_env_checker=True)
    with pytest.raises(ValueError, match=r'options\["design"\]'):
        env.reset(seed=0, options={"design": design})


@given(
    moves=arrays(np.float64, (5, 22), elements=st.floats(-3.0, 3.0)),
    max_step=st.floats(0.01, 0.5),
)
def test_refine_moves_by_at_most_max_step_and_rewards_the_new_design(moves, max_step):
    env = gym.make(REFINE, max_steps=5, max_step=max_step)
    obs, info = env.reset(seed=2)
    current = PAPER_SPACE.to_normalized(info["design"])
    for t, move in enumerate(moves, start=1):
        obs, reward, terminated, truncated, info = env.step(move)
        expected = np.clip(current + max_step * np.clip(move, -1.0, 1.0), -1.0, 1.0)
        np.testing.assert_allclose(PAPER_SPACE.to_normalized(info["design"]), expected, atol=1e-9)
        assert np.all(np.abs(expected - current) <= max_step + 1e-12)
        assert reward == pytest.approx(-peak_displacement(info["design"]) * 1e6, rel=1e-12)
        np.testing.assert_array_equal(obs[8:30], expected.astype(np.float32))
        assert terminated is False and truncated is (t == 5)
        current = expected


def test_refine_step_before_reset_raises():
    with pytest.raises(ResetNeeded):
        EngineMountRefineEnv().step(np.zeros(22))


# EngineMountRandomized-v0 --------------------------------------------------------------------


def test_randomized_draws_engines_in_the_ranges_and_observes_them():
    ranges = EngineRanges()
    env = gym.make(RANDOMIZED, ranges=ranges)
    engines = set()
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        factors = info["engine_factors"]
        assert np.all(factors >= ranges.lower) and np.all(factors <= ranges.upper)
        engine = env.unwrapped.engine
        assert engine == EngineRanges.apply(PAPER_ENGINE, factors)
        assert env.unwrapped.base_engine is PAPER_ENGINE
        np.testing.assert_array_equal(obs, core.engine_context(engine))
        _, reward, *_, step_info = env.step(np.zeros(22))
        np.testing.assert_array_equal(step_info["engine_factors"], factors)
        design = PAPER_SPACE.to_physical(np.zeros(22))
        assert reward == pytest.approx(-peak_displacement(design, engine) * 1e6, rel=1e-12)
        engines.add(engine)
    assert len(engines) == 20


def test_randomized_with_fixed_ranges_is_the_base_engine():
    fixed = EngineRanges(**{name: (1.0, 1.0) for name in EngineRanges.names()})
    env = gym.make(RANDOMIZED, ranges=fixed)
    obs, info = env.reset(seed=0)
    assert env.unwrapped.engine == PAPER_ENGINE
    np.testing.assert_array_equal(obs, np.zeros(8, dtype=np.float32))
    np.testing.assert_array_equal(info["engine_factors"], np.ones(6))


def test_engine_ranges_sample_log_uniformly():
    ranges = EngineRanges(mount_stiffness=(0.5, 2.0))
    rng = np.random.default_rng(0)
    stiffness = np.array([ranges.sample(rng)[4] for _ in range(4000)])
    assert np.mean(stiffness < 1.0) == pytest.approx(0.5, abs=0.03)  # the geometric midpoint


# Vector environments -------------------------------------------------------------------------


def _make_vec(env_id: str, n: int, mode: str, **kwargs: Any) -> gym.vector.VectorEnv:
    if mode == "sync":
        kwargs["vector_kwargs"] = {"autoreset_mode": AutoresetMode.SAME_STEP}
    return gym.make_vec(env_id, num_envs=n, vectorization_mode=mode, **kwargs)


def _vector_rollout(envs: gym.vector.VectorEnv, seed: int, steps: int) -> list[Any]:
    envs.action_space.seed(seed)
    record: list[Any] = [envs.reset(seed=seed)]
    for t in range(steps):
        record.append(envs.step(envs.action_space.sample()))
        if t == steps // 2:  # a partial reset puts sub-environments out of phase
            mask = np.arange(envs.num_envs) % 2 == 0
            record.append(envs.reset(seed=seed + 100, options={"reset_mask": mask}))
    return record


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_entry_point_equals_sync_vector_env(env_id):
    kwargs = {"max_steps": 3} if env_id in REFINES else {}
    vector = _vector_rollout(_make_vec(env_id, 5, "vector_entry_point", **kwargs), 3, 9)
    sync = _vector_rollout(_make_vec(env_id, 5, "sync", **kwargs), 3, 9)
    assert_same(vector, sync)


def _unbatch(infos: dict[str, Any], i: int) -> dict[str, Any]:
    """Sub-environment i's info out of vector-style infos (keys whose mask is set).

    The autoreset's ``final_obs`` and ``final_info`` are left out: they belong to the ended episode.
    """
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or key in ("final_obs", "final_info") or not infos[f"_{key}"][i]:
            continue
        if isinstance(value, dict):
            out[key] = _unbatch(value, i)
        elif value.dtype == object:
            out[key] = value[i]
        else:
            out[key] = value[i].item() if value.ndim == 1 else value[i]
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_entry_point_equals_n_single_environments(env_id):
    n, seed, steps = 4, 30, 7
    kwargs = {"max_steps": 3} if env_id in REFINES else {}
    envs = _make_vec(env_id, n, "vector_entry_point", **kwargs)
    singles = [gym.make(env_id, **kwargs) for _ in range(n)]
    obs, infos = envs.reset(seed=seed)
    for i, env in enumerate(singles):
        single_obs, single_info = env.reset(seed=seed + i)
        assert_same(obs[i], single_obs)
        assert_same(_unbatch(infos, i), single_info)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        actions = rng.uniform(-1.2, 1.2, size=(n, 22)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = envs.step(actions)
        assert rewards.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_
        for i, env in enumerate(singles):
            single_obs, reward, term, trunc, info = env.step(actions[i])
            assert (rewards[i], terminated[i], truncated[i]) == (reward, term, trunc)
            if term or trunc:
                assert_same(infos["final_obs"][i], single_obs)
                assert_same(_unbatch(infos["final_info"], i), info)
                single_obs, info = env.reset()
            assert_same(obs[i], single_obs)
            assert_same(_unbatch(infos, i), info)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_envs_autoreset_in_the_same_step(env_id):
    envs = _make_vec(env_id, 3, "vector_entry_point")
    assert envs.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    assert isinstance(envs.unwrapped, gym.vector.VectorEnv)
    assert envs.single_action_space == gym.make(env_id).action_space
    assert envs.single_observation_space == gym.make(env_id).observation_space


@pytest.mark.parametrize("env_id", ONE_STEP_IDS)
def test_one_step_vector_envs_waste_no_step(env_id):
    envs = _make_vec(env_id, 6, "vector_entry_point")
    envs.reset(seed=0)
    for _ in range(4):
        actions = np.random.default_rng(1).uniform(-1, 1, size=(6, 22))
        _, rewards, terminated, truncated, infos = envs.step(actions)
        assert terminated.all() and not truncated.any()
        d_um = infos["final_info"]["D_um"]
        np.testing.assert_array_equal(rewards, -d_um)  # every reward is a real evaluation
        assert np.all(d_um > 0.0)


def _count_evaluations(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls: list[int] = []
    real = problem_core.evaluate  # every environment scores through Problem.evaluate

    def counting(designs, engine=PAPER_ENGINE, **kwargs):
        calls.append(len(designs))
        return real(designs, engine, **kwargs)

    monkeypatch.setattr(problem_core, "evaluate", counting)
    return calls


@pytest.mark.parametrize("env_id", ["mount_env/EngineMount-v0", REFINE])
def test_vector_step_is_one_batched_evaluation(env_id, monkeypatch):
    kwargs = {"max_steps": 2} if env_id == REFINE else {}
    envs = _make_vec(env_id, 8, "vector_entry_point", **kwargs)
    envs.reset(seed=0)
    calls = _count_evaluations(monkeypatch)
    for t in range(1, 5):
        calls.clear()
        envs.step(np.zeros((8, 22)))
        truncating = env_id == REFINE and t % 2 == 0
        assert calls == [16 if truncating else 8]  # the autoreset starts share the call


def test_randomized_vector_step_makes_one_call_for_all_engines(monkeypatch):
    envs = _make_vec(RANDOMIZED, 8, "vector_entry_point")
    envs.reset(seed=0)
    assert len(set(envs.unwrapped.engines)) == 8
    calls = _count_evaluations(monkeypatch)
    envs.step(np.zeros((8, 22)))
    assert calls == [8]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_envs_reject_bad_actions_and_seeds(env_id):
    envs = _make_vec(env_id, 3, "vector_entry_point")
    envs.reset(seed=[1, 2, 3])
    assert envs.unwrapped.np_random_seed == (1, 2, 3)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 22\)"):
        envs.step(np.zeros(22))
    bad = np.zeros((3, 22))
    bad[1, 5] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 5\]"):
        envs.step(bad)
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.zeros(3, dtype=bool)})


def test_refine_vector_env_takes_one_or_n_start_designs():
    envs = _make_vec(REFINE, 2, "vector_entry_point")
    one = PAPER_DESIGNS["paper-run-1"]
    _, infos = envs.reset(seed=0, options={"design": one})
    np.testing.assert_array_equal(infos["design"], np.stack([one, one]))
    two = np.stack([PAPER_DESIGNS["paper-run-4"], PAPER_DESIGNS["paper-run-5"]])
    _, infos = envs.reset(seed=0, options={"design": two})
    np.testing.assert_array_equal(infos["design"], two)
    with pytest.raises(ValueError, match=r'options\["design"\]'):
        envs.reset(options={"design": np.zeros((3, 22))})
