"""The single environment's fast step (envs/_core.py, ``_fast_design_step``) against the general
step, both computed here: the same reward, observation and info, to the bit, and the same
refusals; and the cases it must leave to the general step."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import mount_env
from mount_env import ENGINES, PAPER_ENGINE, PAPER_SPACE, DesignSpace, evaluate, response
from mount_env.envs import EngineMountEnv, _core
from mount_env.envs._core import check_actions, check_one_action

DIM = PAPER_SPACE.dim


def _same(fast, general, where="info"):
    """Equal types, and equal bits for floats (the sign of a zero included) and arrays."""
    assert type(fast) is type(general), (where, type(fast), type(general))
    if isinstance(general, dict):
        assert list(fast) == list(general), where
        for key in general:
            _same(fast[key], general[key], f"{where}[{key!r}]")
    elif isinstance(general, tuple):
        assert len(fast) == len(general), where
        for i, (f, g) in enumerate(zip(fast, general, strict=True)):
            _same(f, g, f"{where}[{i}]")
    elif isinstance(general, np.ndarray):
        assert (fast.dtype, fast.shape) == (general.dtype, general.shape), where
        assert fast.tobytes() == general.tobytes(), where
        assert fast.flags.writeable and general.flags.writeable, where
    elif isinstance(general, float):
        assert np.float64(fast).tobytes() == np.float64(general).tobytes(), (where, fast, general)
    else:
        assert fast == general, where


def _general_step(env, action, monkeypatch):
    with monkeypatch.context() as patch:
        patch.setattr(_core, "_fast_design_step", lambda *args: None)
        return env.step(action)


def _compare(env, action, monkeypatch):
    general = _general_step(env, action, monkeypatch)
    general_design = env.unwrapped._design.copy()
    assert _core._fast_design_step(env.unwrapped, action, {}) is not None  # the path is taken
    fast = env.step(action)
    assert len(general) == 5
    _same(fast, general, "step()")
    assert env.unwrapped._design.tobytes() == general_design.tobytes()


@pytest.fixture(scope="module")
def paper_env():
    env = gym.make("mount_env/EngineMount-v0")
    env.reset(seed=0)
    yield env
    env.close()


actions = arrays(
    st.sampled_from([np.float32, np.float64]),
    DIM,
    elements=st.one_of(
        st.floats(-3.0, 3.0, width=32), st.sampled_from([-1.0, 1.0, 0.0, -0.0, 2.0**100])
    ),
)


@settings(max_examples=60, deadline=None)
@given(actions)
def test_the_fast_step_gives_the_general_steps_bits(paper_env, action):
    with pytest.MonkeyPatch.context() as monkeypatch:
        _compare(paper_env, action, monkeypatch)


def test_the_fast_step_gives_the_general_steps_bits_on_rigid_and_integer_designs(
    paper_env, monkeypatch
):
    """All mounts at one point (rigid-body modes: zero or negative eigenvalues), mounts on a
    line, and integer actions (the corners of the box)."""
    normalized = np.zeros(DIM)
    _compare(paper_env, normalized.astype(np.float32), monkeypatch)  # one point: 3 free modes
    line = normalized.copy()
    line[0:9:3] = [-1.0, 0.0, 1.0]  # x varies, y and z shared: mounts on a line
    _compare(paper_env, line, monkeypatch)
    assert paper_env.step(normalized)[4]["rigid_body_modes"].any()  # the rigid branch ran
    for corner in (np.ones(DIM, dtype=np.int64), -np.ones(DIM, dtype=np.int32)):
        _compare(paper_env, corner, monkeypatch)


def test_the_fast_step_gives_the_general_steps_bits_on_other_plain_problems(monkeypatch):
    """A one-scenario unconstrained problem of another engine, of a space with stiffness
    variables, and reward weights other than the default."""
    engine = ENGINES["i4-car"]
    space = DesignSpace.paper(engine.n_cylinders).with_stiffness(1e5, 1e6)
    rng = np.random.default_rng(3)
    for kwargs in (
        {"engine": engine, "design_space": DesignSpace.paper(engine.n_cylinders)},
        {"engine": engine, "design_space": space},
        {"reward_weights": {"value": 0.3}},
        {"reward_weights": {"value": 2.0, "penalty": -1.5}},
    ):
        env = gym.make("mount_env/EngineMount-v0", **kwargs)
        env.reset(seed=1)
        for _ in range(5):
            _compare(env, rng.uniform(-1.2, 1.2, env.action_space.shape), monkeypatch)
        env.close()


bad_actions = [
    np.full(DIM, np.nan),
    np.r_[np.zeros(DIM - 1), np.inf],
    np.zeros(DIM - 1),
    np.zeros((1, DIM)),
    np.zeros(DIM, dtype=complex),
    np.zeros(DIM, dtype=bool),
    np.array(["a"] * DIM),
    np.zeros(DIM, dtype=object),
    [0.0] * (DIM - 1) + [float("nan")],
    "not an action",
    None,
]


@pytest.mark.parametrize("index", range(len(bad_actions)))
def test_the_fast_step_refuses_what_the_general_step_refuses(paper_env, monkeypatch, index):
    action = bad_actions[index]
    with pytest.raises(ValueError) as general:
        _general_step(paper_env, action, monkeypatch)
    with pytest.raises(ValueError) as fast:
        paper_env.step(action)
    assert str(fast.value) == str(general.value)


class _Subclass(np.ndarray):
    pass


def test_the_fast_step_accepts_what_the_general_step_accepts(paper_env, monkeypatch):
    """A list, a float16 array, an array subclass and huge finite entries (whose sum
    overflows) go through ``check_actions``: the same verdict."""
    huge = np.full(DIM, 1e308)
    subclass = np.full(DIM, 0.5).view(_Subclass)
    for action in ([0.25] * DIM, np.full(DIM, 0.5, dtype=np.float16), subclass, huge):
        _same(paper_env.step(action), _general_step(paper_env, action, monkeypatch), "step()")


@settings(max_examples=100, deadline=None)
@given(
    arrays(
        st.sampled_from([np.float16, np.float32, np.float64, np.int8, np.int64]),
        st.sampled_from([(DIM,), (DIM - 1,), (1, DIM)]),
    )
)
def test_check_one_action_is_check_actions(action):
    try:
        expected = check_actions(action, (DIM,))
    except ValueError as error:
        with pytest.raises(ValueError) as refused:
            check_one_action(action, (DIM,))
        assert str(refused.value) == str(error)
    else:
        got = check_one_action(action, (DIM,))
        assert got.dtype == expected.dtype and got.tobytes() == expected.tobytes()


class _ShapedReward(EngineMountEnv):
    def reward_terms(self, evaluation):
        return {"value": -2.0 * np.asarray(evaluation.value), "penalty": 0 * evaluation.value}


def test_the_general_step_runs_where_the_fast_step_would_not_reproduce_it(monkeypatch):
    """Constraints, several scenarios, another objective, a subclass's reward, a randomized
    engine, or a backend other than the compiled kernel: no fast step."""
    action = np.zeros(DIM)
    cases = [
        EngineMountEnv(problem="paper-admissible"),
        EngineMountEnv(problem="i4-car"),
        _ShapedReward(),
        gym.make("mount_env/EngineMountRandomized-v0").unwrapped,
    ]
    for env in cases:
        env.reset(seed=0)
        step = np.zeros(env.action_space.shape)
        assert _core._fast_design_step(env, step, {}) is None, type(env)
    shaped = _ShapedReward()
    shaped.reset(seed=0)
    assert shaped.step(action)[1] == 2.0 * EngineMountEnv().step(action)[1]
    plain = EngineMountEnv()
    plain.reset(seed=0)
    assert _core._fast_design_step(plain, action, {}) is not None
    other_space = EngineMountEnv()
    other_space.design_space = DesignSpace.paper(4)  # equal, not the problem's own object
    assert _core._fast_design_step(other_space, action, {}) is None
    baseline = EngineMountEnv()
    baseline._general_step = True  # what benchmarks/bench_eval.py times the fast step against
    assert _core._fast_design_step(baseline, action, {}) is None
    _same(baseline.step(action), plain.step(action), "step()")
    monkeypatch.setenv("MOUNT_ENV_BACKEND", "numpy")
    assert _core._fast_design_step(plain, action, {}) is None
    plain.problem = mount_env.problems.get("paper-admissible")  # decided anew for a new problem
    monkeypatch.delenv("MOUNT_ENV_BACKEND")
    assert _core._fast_design_step(plain, action, {}) is None


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_one_design_modes_are_evaluates_bits(seed):
    designs = PAPER_SPACE.sample(seed, 3)
    designs[2, 3:9] = designs[2, 0:3].tolist() * 2  # all mounts at one point: rigid modes
    for design in designs:
        row = design[None]
        general = evaluate(row, PAPER_ENGINE, space=PAPER_SPACE, with_forces=False)
        modes = response.one_design_modes(row, PAPER_ENGINE, PAPER_SPACE)
        assert modes.mount_peaks_m.tobytes() == general.mount_peaks_m[0].tobytes()
        assert modes.natural_frequencies_hz.tobytes() == general.natural_frequencies_hz[0].tobytes()
        assert modes.rigid_body_modes.tobytes() == general.rigid_body_modes[0].tobytes()
    assert evaluate(designs[2], with_forces=False).rigid_body_modes.any()


def test_the_design_spaces_box_is_built_once_and_read_only():
    space = PAPER_SPACE.with_stiffness(1e5, 1e6)
    lo, hi = space._box()
    assert space._box()[0] is lo and not lo.flags.writeable and not hi.flags.writeable
    log = space.log_scale
    np.testing.assert_array_equal(lo[~log], space.lower_array[~log])
    np.testing.assert_array_equal(lo[log], np.log(space.lower_array[log]))
    np.testing.assert_array_equal(hi[log], np.log(space.upper_array[log]))
    space.lower_array[:] = 0.0  # the public arrays stay fresh copies: the box is untouched
    assert space._box()[0].tobytes() == lo.tobytes()
    a = np.linspace(-1.0, 1.0, space.dim)
    # The map and its inverse still agree (to rounding: the log, exp and affine steps).
    np.testing.assert_allclose(space.to_normalized(space.to_physical(a)), a, rtol=0, atol=1e-14)
