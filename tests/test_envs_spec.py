"""Environment specs round-trip through JSON: dataclass arguments come back as mappings."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from test_envs import assert_same, rollout

import mount_env
from mount_env import PAPER_ENGINE, PAPER_SPACE
from mount_env.envs import ENV_IDS, EngineRanges

REFINE = "mount_env/EngineMountRefine-v0"
RANDOMIZED = "mount_env/EngineMountRandomized-v0"

ENGINE = dataclasses.replace(PAPER_ENGINE, speed_rad_s=170.0, mount_damping_s=0.007)
SPACE = dataclasses.replace(
    PAPER_SPACE,
    lower=(0.25, *PAPER_SPACE.lower[1:]),
    upper=(*PAPER_SPACE.upper[:-1], 90.0),
)


def custom_kwargs(env_id: str) -> dict[str, Any]:
    """Every argument away from its default, dataclasses included."""
    kwargs: dict[str, Any] = {
        "engine": ENGINE,
        "design_space": SPACE,
        "reward_weights": {"value": 0.5},
    }
    if "Refine" in env_id:
        kwargs |= {"max_steps": 3, "max_step": 0.25}
    if env_id == RANDOMIZED:
        kwargs["ranges"] = EngineRanges(speed=(0.9, 1.3), mount_damping=(1.0, 1.0))
    return kwargs


def round_trip(spec: EnvSpec) -> EnvSpec:
    return EnvSpec.from_json(spec.to_json())


def vector_rollout(envs: gym.vector.VectorEnv, seed: int, steps: int) -> list[Any]:
    envs.action_space.seed(seed)
    record: list[Any] = [envs.reset(seed=seed)]
    record += [envs.step(envs.action_space.sample()) for _ in range(steps)]
    return record


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_accepts_its_own_json_spec_and_behaves_the_same(env_id):
    env = gym.make(env_id, **custom_kwargs(env_id))
    spec = round_trip(env.spec)
    assert isinstance(spec.kwargs["engine"], dict)  # what Gymnasium hands back
    assert isinstance(spec.kwargs["design_space"], dict)
    again = gym.make(spec)
    unwrapped = again.unwrapped
    engine = unwrapped.base_engine if env_id == RANDOMIZED else unwrapped.engine
    assert engine == ENGINE and unwrapped.design_space == SPACE
    if env_id == RANDOMIZED:
        assert unwrapped.ranges == custom_kwargs(env_id)["ranges"]
    assert json.loads(again.spec.to_json()) == json.loads(env.spec.to_json())
    record = rollout(env, 7, 6)
    assert_same(record, rollout(again, 7, 6))
    # The arguments matter, so a round trip that dropped them would not pass the line above.
    default_rewards = [r[1] for r in rollout(gym.make(env_id), 7, 6) if len(r) == 5]
    assert [r[1] for r in record if len(r) == 5] != default_rewards


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_make_vec_accepts_its_own_json_spec_and_behaves_the_same(env_id):
    envs = gym.make_vec(
        env_id, num_envs=3, vectorization_mode="vector_entry_point", **custom_kwargs(env_id)
    )
    again = gym.make_vec(round_trip(envs.spec))
    assert type(again) is type(envs) and again.num_envs == 3
    assert again.unwrapped.design_space == SPACE
    assert_same(vector_rollout(envs, 5, 4), vector_rollout(again, 5, 4))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_mapping_with_only_some_fields_takes_the_defaults_for_the_rest(env_id):
    env = gym.make(env_id, engine={"speed_rad_s": 170.0, "mount_damping_s": 0.007})
    unwrapped = env.unwrapped
    assert (unwrapped.base_engine if env_id == RANDOMIZED else unwrapped.engine) == ENGINE


UNKNOWN_KEYS = [
    ("engine", {**PAPER_ENGINE.as_dict(), "speed_rpm": 2500}, "speed_rpm"),
    ("design_space", {**dataclasses.asdict(PAPER_SPACE), "bounds": None}, "bounds"),
]


@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_unknown_keys_raise_value_error_naming_the_key(env_id, vector):
    cases = list(UNKNOWN_KEYS)
    if env_id == RANDOMIZED:
        cases.append(("ranges", {"speed": (0.9, 1.1), "temperature": (1.0, 2.0)}, "temperature"))
    for argument, mapping, key in cases:
        with pytest.raises(ValueError, match=rf"{argument} has unknown key '{key}'"):
            if vector:
                gym.make_vec(env_id, 2, "vector_entry_point", **{argument: mapping})
            else:
                gym.make(env_id, **{argument: mapping})


def test_incomplete_or_malformed_mappings_raise_value_error():
    env_id = "mount_env/EngineMount-v0"
    with pytest.raises(ValueError, match=r"design_space lacks the keys \['units', 'lower'"):
        gym.make(env_id, design_space={"names": PAPER_SPACE.names})
    with pytest.raises(ValueError, match="speed_rad_s"):
        gym.make(env_id, engine={"speed_rad_s": -1.0})
    with pytest.raises(ValueError, match="engine has unknown key 3"):
        gym.make(env_id, engine={3: 1.0})


def test_round_tripped_values_are_bit_identical():
    """JSON writes floats with repr, which reads back exactly: the rebuilt engine hashes equal."""
    env = gym.make(RANDOMIZED, **custom_kwargs(RANDOMIZED))
    again = gym.make(round_trip(env.spec))
    assert hash(again.unwrapped.base_engine) == hash(ENGINE)
    np.testing.assert_array_equal(again.unwrapped.design_space.lower_array, SPACE.lower_array)


@pytest.mark.parametrize("name", sorted(mount_env.ENGINES))
@pytest.mark.parametrize("env_id", [i for i in ENV_IDS if i != RANDOMIZED])
def test_every_preset_round_trips_through_the_spec_and_as_dict(env_id, name):
    """A preset with a pressure cycle used to fail: as_dict and JSON write the cycle as a
    mapping {"samples_pa": [...]}, which EngineSpec refused. (The randomized environment's
    default ranges do not fit every preset's masses; its round trip is tested above.)"""
    engine = mount_env.ENGINES[name]
    space = mount_env.DesignSpace.paper(n_cylinders=engine.n_cylinders)
    env = gym.make(env_id, engine=engine, design_space=space)
    assert gym.make(round_trip(env.spec)).unwrapped.engine == engine
    assert gym.make(env_id, engine=engine.as_dict(), design_space=space).unwrapped.engine == engine
