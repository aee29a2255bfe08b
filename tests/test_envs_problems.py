"""The environments on every registered problem: checkers, rewards, infos, vector twins, hooks."""

from __future__ import annotations

import dataclasses
import pickle
import warnings
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from test_envs import assert_same, rollout

import optimizers
from mount_env import problems
from mount_env.envs import (
    ENV_IDS,
    EngineMountEnv,
    EngineMountRandomizedEnv,
    EngineMountRandomizedVectorEnv,
    EngineMountVectorEnv,
    EngineRanges,
)

PROBLEMS = problems.names()
ONE_STEP = ("mount_env/EngineMount-v0", "mount_env/EngineMountRandomized-v0")
RANDOMIZED = "mount_env/EngineMountRandomized-v0"
NARROW = EngineRanges(
    speed=(0.9, 1.1),
    rotating_mass=(0.95, 1.05),
    reciprocating_mass=(0.95, 1.05),
    gas_pressure=(0.9, 1.1),
    mount_stiffness=(0.9, 1.1),
    mount_damping=(0.9, 1.1),
)


def make(env_id: str, name: str, **kwargs: Any) -> gym.Env:
    if env_id == RANDOMIZED:
        kwargs.setdefault("ranges", NARROW)
    return gym.make(env_id, problem=name, **kwargs)


def make_vec(env_id: str, name: str, n: int, **kwargs: Any) -> gym.vector.VectorEnv:
    if env_id == RANDOMIZED:
        kwargs.setdefault("ranges", NARROW)
    return gym.make_vec(
        env_id, num_envs=n, vectorization_mode="vector_entry_point", problem=name, **kwargs
    )


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_both_checkers_stay_silent_on_every_problem(env_id, name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", ".*is out of date", DeprecationWarning)  # v0: v1 exists
        env = make(env_id, name)
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
        env.close()


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_spaces_follow_the_problem(env_id, name):
    problem = problems.get(name)
    env = make(env_id, name)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (problem.dim,), np.float32)
    assert env.unwrapped.design_space == problem.space
    assert env.unwrapped.problem.name == name
    assert env.unwrapped.constraint_names == problem.constraint_names


@pytest.mark.parametrize("name", PROBLEMS)
def test_reward_and_info_are_the_problems_verdict_on_the_design(name):
    problem = problems.get(name)
    env = gym.make("mount_env/EngineMount-v0", problem=name)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for action in rng.uniform(-1.2, 1.2, (4, problem.dim)).astype(np.float32):
        _, reward, *_, info = env.step(action)
        design = problem.space.to_physical(np.clip(action.astype(np.float64), -1, 1)[None])
        verdict = problem.evaluate(design)
        np.testing.assert_array_equal(info["design"], design[0])
        assert reward == pytest.approx(-verdict.penalized[0], rel=1e-12, abs=1e-12)
        assert info["value"] == pytest.approx(verdict.value[0], rel=1e-12)
        assert info["penalized"] == pytest.approx(verdict.penalized[0], rel=1e-12)
        assert info["feasible"] is bool(verdict.feasible[0])
        assert list(info["constraints"]) == list(problem.constraint_names)
        np.testing.assert_allclose(
            list(info["constraints"].values()), verdict.constraints[0], rtol=1e-12, atol=1e-12
        )
        terms = info["reward_terms"]
        assert terms["value"] == -info["value"]
        assert terms["penalty"] == pytest.approx(info["value"] - info["penalized"], abs=1e-9)
        assert reward == terms["value"] + terms["penalty"]


def test_an_infeasible_design_is_penalised_in_the_reward():
    problem = problems.get("paper-admissible")
    env = gym.make("mount_env/EngineMount-v0", problem="paper-admissible")
    env.reset(seed=0)
    # All mounts at one point: a rigid-body mode, so the frequency band is violated.
    _, reward, *_, info = env.step(np.zeros(problem.dim, dtype=np.float32))
    assert info["feasible"] is False and max(info["constraints"].values()) > 0
    assert info["penalized"] > info["value"]
    assert reward < -info["value"]


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_vector_twin_matches_the_single_environments_step_for_step(env_id, name):
    n, steps = 3, 3
    vec = make_vec(env_id, name, n)
    singles = [make(env_id, name) for _ in range(n)]
    obs, _ = vec.reset(seed=5)
    single_obs = [env.reset(seed=5 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs, np.stack(single_obs))
    rng = np.random.default_rng(0)
    for _ in range(steps):
        actions = rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32)
        obs, rewards, *_, infos = vec.step(actions)
        for i, env in enumerate(singles):
            o, r, term, trunc, info = env.step(actions[i])
            assert rewards[i] == r
            step_infos = infos["final_info"] if term or trunc else infos
            assert step_infos["value"][i] == info["value"]
            assert step_infos["feasible"][i] == info["feasible"]
            for key, g in info["constraints"].items():
                assert step_infos["constraints"][key][i] == g
            if term or trunc:
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[i], o)


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_rollouts_and_pickles_are_deterministic(env_id, name):
    assert_same(rollout(make(env_id, name), 3, 3), rollout(make(env_id, name), 3, 3))
    env = make(env_id, name)
    env.reset(seed=2)
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    assert_same(env.step(action), clone.step(action))


@pytest.mark.parametrize("name", PROBLEMS)
@pytest.mark.parametrize("env_id", ONE_STEP)
def test_constrained_batch_is_the_problems_values_and_minus_the_reward(env_id, name):
    problem = problems.get(name)
    env = make(env_id, name)
    env.reset(seed=0)
    actions = np.random.default_rng(2).uniform(-1, 1, (5, problem.dim)).astype(np.float32)
    out = env.unwrapped.constrained_batch(actions)
    assert isinstance(out, optimizers.ConstrainedValues)
    assert out.constraints.shape == (5, problem.n_constraints)
    np.testing.assert_array_equal(out.penalized, -env.unwrapped.reward_batch(actions))
    if env_id != RANDOMIZED:  # the randomized env scores the drawn engine, not the nominal one
        verdict = problem.evaluate(problem.space.to_physical(actions.astype(np.float64)))
        np.testing.assert_allclose(out.value, verdict.value, rtol=1e-12)
        np.testing.assert_allclose(out.constraints, verdict.constraints, rtol=1e-12, atol=1e-12)


def test_the_runner_hands_cmaes_the_constraints_of_a_constrained_problem():
    env = gym.make("mount_env/EngineMount-v0", problem="paper-admissible")
    result = optimizers.run("cmaes", env, budget=40, seed=0)
    assert result.n_constraints == problems.get("paper-admissible").n_constraints
    assert len(result.feasible) == result.evaluations == 40


def test_no_problem_is_the_paper_problem_bit_for_bit():
    default, paper = (
        gym.make("mount_env/EngineMount-v0"),
        gym.make("mount_env/EngineMount-v0", problem="paper"),
    )
    assert_same(rollout(default, 4, 4), rollout(paper, 4, 4))


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_problem_given_by_name_round_trips_through_the_spec(env_id):
    env = gym.make(env_id, problem="paper-admissible")
    again = gym.make(EnvSpec.from_json(env.spec.to_json()))
    assert again.unwrapped.problem.name == "paper-admissible"
    assert_same(rollout(env, 1, 2), rollout(again, 1, 2))


@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_bad_problem_arguments_raise_value_error_naming_them(env_id, vector):
    build = (
        (
            lambda **kw: gym.make_vec(
                env_id, num_envs=2, vectorization_mode="vector_entry_point", **kw
            )
        )
        if vector
        else (lambda **kw: gym.make(env_id, **kw))
    )
    with pytest.raises(ValueError, match="paper-admissible"):  # the known names are listed
        build(problem="no-such-problem")
    with pytest.raises(ValueError, match="problem must be"):
        build(problem=3)
    with pytest.raises(ValueError, match="not both"):
        build(problem="paper", engine=problems.get("paper").scenarios[0])


# Reward terms a subclass overrides ------------------------------------------------------------


class _Shaped:
    """Reward terms of the evaluation, not of D: a bonus for feasibility and a halved value."""

    reward_term_names: ClassVar[tuple[str, ...]] = ("value", "penalty", "feasible_bonus")
    default_reward_weights: ClassVar[dict[str, float]] = {
        "value": 0.5,
        "penalty": 1.0,
        "feasible_bonus": 10.0,
    }

    def reward_terms(self, evaluation: Any) -> dict[str, np.ndarray]:
        terms = super().reward_terms(evaluation)  # type: ignore[misc]
        terms["feasible_bonus"] = np.asarray(evaluation.feasible, dtype=np.float64)
        return terms


class ShapedEnv(_Shaped, EngineMountEnv):
    pass


class ShapedVectorEnv(_Shaped, EngineMountVectorEnv):
    pass


def test_a_subclass_overriding_the_reward_terms_changes_the_reward():
    plain, shaped = EngineMountEnv(problem="paper"), ShapedEnv(problem="paper")
    actions = np.random.default_rng(4).uniform(-1, 1, (3, 22)).astype(np.float32)
    plain.reset(seed=0)
    shaped.reset(seed=0)
    for action in actions:
        _, r_plain, *_, info_plain = plain.step(action)
        _, r_shaped, *_, info = shaped.step(action)
        assert info["reward_terms"]["feasible_bonus"] == 1.0  # paper: no constraints
        assert r_shaped == 0.5 * -info["value"] + 0.0 + 10.0
        assert r_plain == -info_plain["value"] and r_shaped != r_plain
    np.testing.assert_array_equal(
        shaped.reward_batch(actions), 0.5 * plain.reward_batch(actions) + 10.0
    )
    weighted = ShapedEnv(problem="paper", reward_weights={"feasible_bonus": 1.0})
    weighted.reset(seed=0)
    assert weighted.step(actions[0])[1] == 1.0


def test_a_vector_subclass_overriding_the_reward_terms_matches_the_single_one():
    vec, single = (
        ShapedVectorEnv(num_envs=2, problem="paper-admissible"),
        ShapedEnv(problem="paper-admissible"),
    )
    actions = np.random.default_rng(5).uniform(-1, 1, (2, 22)).astype(np.float32)
    vec.reset(seed=0)
    _, rewards, *_, infos = vec.step(actions)
    single.reset(seed=0)
    for i in range(2):
        _, r, *_, info = single.step(actions[i])
        assert rewards[i] == r
        bonus = 10.0 * float(info["feasible"])
        assert r == pytest.approx(
            -0.5 * info["value"] - (info["penalized"] - info["value"]) + bonus
        )
        assert infos["final_info"]["reward_terms"]["feasible_bonus"][i] == float(info["feasible"])


def test_reward_weights_of_an_undeclared_term_raise():
    with pytest.raises(ValueError, match="feasible_bonus"):
        EngineMountEnv(reward_weights={"feasible_bonus": 1.0})


# The randomized environment on a problem ---------------------------------------------------


def test_randomized_env_is_the_one_step_env_with_a_draw_hook():
    assert issubclass(EngineMountRandomizedEnv, EngineMountEnv)
    assert issubclass(EngineMountRandomizedVectorEnv, EngineMountVectorEnv)
    own = {k for k in vars(EngineMountRandomizedEnv) if not k.startswith("__")}
    assert {"step", "reset", "reward_batch"}.isdisjoint(own)


def test_randomized_on_a_problem_scales_every_scenario_and_observes_the_drawn_engine():
    problem = problems.get("paper-admissible")
    env = gym.make(RANDOMIZED, problem="paper-admissible")
    obs, info = env.reset(seed=3)
    drawn = env.unwrapped.scenarios
    assert len(drawn) == len(problem.scenarios)
    factors = info["engine_factors"]
    assert drawn[0] == EngineRanges.apply(problem.scenarios[0], factors)
    assert np.any(obs != 0) and obs in env.observation_space
    action = np.random.default_rng(0).uniform(-1, 1, problem.dim).astype(np.float32)
    _, reward, *_, step_info = env.step(action)
    design = problem.space.to_physical(action.astype(np.float64)[None])
    verdict = dataclasses.replace(problem, scenarios=drawn).evaluate(design)
    assert reward == pytest.approx(-verdict.penalized[0], rel=1e-12)
    assert step_info["feasible"] is bool(verdict.feasible[0])


def _multi_scenario_problem() -> problems.Problem:
    paper = problems.get("paper-admissible")
    return dataclasses.replace(
        paper,
        name="paper-three-speeds",
        scenarios=problems.speed_scenarios(paper.scenarios[0], (120.0, 159.0, 200.0)),
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_a_problem_with_several_scenarios_takes_their_worst_case(env_id):
    problem = _multi_scenario_problem()
    env = gym.make(env_id, problem=problem, **({"ranges": NARROW} if env_id == RANDOMIZED else {}))
    vec = gym.make_vec(
        env_id,
        num_envs=2,
        vectorization_mode="vector_entry_point",
        problem=problem,
        **({"ranges": NARROW} if env_id == RANDOMIZED else {}),
    )
    env.reset(seed=0)
    vec.reset(seed=0)
    actions = np.random.default_rng(7).uniform(-1, 1, (2, problem.dim)).astype(np.float32)
    _, rewards, *_ = vec.step(actions)
    _, reward, *_, info = env.step(actions[0])
    assert rewards[0] == reward
    scenarios = getattr(env.unwrapped, "scenarios", problem.scenarios)
    if "Refine" in env_id:
        design = info["design"][None]
    else:
        design = problem.space.to_physical(actions[:1].astype(np.float64))
    verdict = dataclasses.replace(problem, scenarios=scenarios).evaluate(design)
    assert reward == pytest.approx(-verdict.penalized[0], rel=1e-12)
    assert info["value"] == pytest.approx(verdict.per_scenario_value[0].max(), rel=1e-12)
    assert len(set(verdict.per_scenario_value[0])) == 3  # the scenarios differ


class _NaNConstraint(problems.Constraint):
    """A plugin's constraint that returns NaN: what a buggy third-party problem may do."""

    names = ("broken",)

    def values(self, evaluation):
        return np.full((evaluation.peak_m.shape[0], 1), np.nan)


def _nan_problem() -> problems.Problem:
    paper = problems.get("paper")
    return problems.Problem(
        name="nan-plugin",
        space=paper.space,
        scenarios=paper.scenarios,
        constraints=(_NaNConstraint(),),
        penalty_scale=100.0,
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("vector", [False, True])
def test_a_problem_returning_nan_is_refused_naming_it_not_a_silent_nan_reward(env_id, vector):
    """The environments used to hand the NaN on as the reward; the optimiser runner refused it."""
    kwargs: dict[str, Any] = {"ranges": NARROW} if env_id == RANDOMIZED else {}
    if vector:
        env = gym.make_vec(
            env_id,
            num_envs=2,
            vectorization_mode="vector_entry_point",
            problem=_nan_problem(),
            **kwargs,
        )
    else:
        env = gym.make(env_id, problem=_nan_problem(), disable_env_checker=True, **kwargs)
    with pytest.raises(ValueError, match=r"problem 'nan-plugin' returned a non-finite"):
        env.reset(seed=0)
        env.step(env.action_space.sample())


@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.parametrize(
    ("make_design", "needle"),
    [
        (lambda x: [str(v) for v in x], r"entry \[0\] is '.*' \(type str\)"),
        (lambda x: np.ones(x.shape, dtype=bool), "booleans"),
        (lambda x: x + 0j, "complex"),
    ],
)
def test_refine_start_designs_go_through_the_shared_check(vector, make_design, needle):
    """reset(options={"design": ...}) used np.asarray(dtype=float): strings and bools became
    numbers and a complex design lost its imaginary part with a ComplexWarning."""
    env_id = "mount_env/EngineMountRefine-v0"
    if vector:
        env = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
    else:
        env = gym.make(env_id, disable_env_checker=True)
    design = np.asarray(problems.get("paper").best_known.design)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", ".*is out of date", DeprecationWarning)  # v0: v1 exists
        with pytest.raises(ValueError, match=rf'options\["design"\] must be .*{needle}'):
            env.reset(seed=0, options={"design": make_design(design)})


@pytest.mark.parametrize("bad", ["12", ("0.9", True), (True, 2.0), (1.0, 1 + 1j), "ab"])
def test_engine_ranges_refuse_strings_bools_and_complex(bad):
    """EngineRanges(speed="12") used to give (1.0, 2.0) and ("0.9", True) (0.9, 1.0)."""
    with pytest.raises(ValueError, match=r"EngineRanges\.speed must be a pair"):
        EngineRanges(speed=bad)
