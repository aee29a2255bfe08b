"""One interface, one budget: the budget wrapper, determinism, results, environments, README."""

from __future__ import annotations

import json
import types
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import optimizers
from optimizers import AskTellOptimizer, BudgetedObjective, BudgetExhausted, Optimizer, registry

ROOT = Path(__file__).resolve().parents[1]
ALL = sorted(optimizers.available())
CHEAP_BUDGET = {"ppo": 60, "sac": 60}  # RL trains a network per step: keep it short


def _sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((X - 0.2) ** 2, axis=1)


class Sphere:
    """The sphere with its gradient, one piece and no constraint, for kind "gradient"."""

    def __init__(self, f: Any = _sphere) -> None:
        self.f = f

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return self.f(X)

    def value_and_gradient(self, X: np.ndarray) -> optimizers.GradientValues:
        v = self.f(X)
        n = len(X)
        no_g = np.zeros((n, 0))
        return optimizers.GradientValues(
            v, no_g, v, v[:, None], 2.0 * (X - 0.2)[:, None, :], no_g, np.zeros((n, 0, X.shape[1]))
        )


sphere = Sphere()  # with its gradient, so every kind of optimiser can minimise it


@pytest.fixture
def scratch_registry(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    return registry


# --- the budget wrapper ---------------------------------------------------------------------


@given(
    budget=st.integers(1, 200),
    dim=st.integers(1, 6),
    batches=st.lists(st.integers(0, 80), min_size=1, max_size=12),
)
def test_the_wrapper_never_evaluates_past_the_budget(budget, dim, batches):
    calls: list[int] = []

    def f(X):
        calls.append(len(X))
        return X.sum(axis=1)

    obj = BudgetedObjective(f, dim, budget)
    rng = np.random.default_rng(0)
    demanded = 0
    for n in batches:
        X = rng.uniform(-1, 1, (n, dim))
        room = obj.remaining
        demanded += n
        if n > room or room == 0:
            with pytest.raises(BudgetExhausted):
                obj(X)
            assert obj.evaluations == budget
        else:
            assert np.allclose(obj(X), X.sum(axis=1))
    assert obj.evaluations == min(budget, demanded)
    assert sum(calls) == obj.evaluations <= budget
    assert all(c >= 1 for c in calls)
    hist = obj.history()
    assert hist.shape == (obj.evaluations, 3)
    assert np.array_equal(hist[:, 0], np.arange(obj.evaluations))
    if obj.evaluations:
        assert np.array_equal(hist[:, 2], np.minimum.accumulate(hist[:, 1]))
        assert obj.best_value == hist[-1, 2] == pytest.approx(obj.best_x.sum())


def test_the_wrapper_refuses_points_outside_the_box_or_of_the_wrong_shape():
    obj = BudgetedObjective(sphere, 3, 10)
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        obj(np.zeros(3))
    with pytest.raises(ValueError, match=r"lie in \[-1, 1\]\^3"):
        obj(np.full((1, 3), 1.5))
    with pytest.raises(ValueError, match="finite"):
        obj(np.full((1, 3), np.nan))
    assert obj.evaluations == 0


class Greedy(AskTellOptimizer):
    """Asks for far more than any budget, every time."""

    description = "greedy test plugin"
    kind = "population"

    def ask(self) -> np.ndarray:
        return self.rng.uniform(-1, 1, (100_000, self.dim))

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        pass


class Stubborn(Optimizer):
    """Swallows the stop and keeps calling, a few hundred times."""

    description = "stubborn test plugin"
    kind = "sequential"
    options: ClassVar[dict] = {}

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        for _ in range(300):
            try:
                objective(self.rng.uniform(-1, 1, (7, self.dim)))
            except BudgetExhausted:
                pass


@pytest.mark.parametrize("plugin", [Greedy, Stubborn])
@pytest.mark.parametrize("budget", [1, 13, 500])
def test_no_plugin_can_exceed_the_budget(scratch_registry, plugin, budget):
    optimizers.register("rogue")(type("Rogue", (plugin,), {}))
    sizes: list[int] = []

    def f(X):
        sizes.append(len(X))
        return sphere(X)

    result = optimizers.minimize("rogue", f, dim=4, budget=budget, seed=0)
    assert result.evaluations == sum(sizes) == len(result.history) == budget


@pytest.mark.parametrize("name", ALL)
def test_every_optimiser_spends_exactly_its_budget(name):
    budget = CHEAP_BUDGET.get(name, 150)
    calls: list[int] = []

    def f(X):
        calls.append(len(X))
        return sphere(X)

    objective: Any = f
    if optimizers.get(name).kind == "gradient":  # each call costs GRADIENT_COST evaluations
        budget -= budget % optimizers.GRADIENT_COST
        objective = Sphere(f)
        calls_per_row = optimizers.GRADIENT_COST
    else:
        calls_per_row = 1
    result = optimizers.minimize(name, objective, dim=3, budget=budget, seed=2)
    assert result.evaluations == len(result.history) == sum(calls) * calls_per_row == budget
    hist = result.history
    assert np.array_equal(hist[:, 0], np.arange(budget))
    assert np.array_equal(hist[:, 2], np.minimum.accumulate(hist[:, 1]))
    assert result.best_value == hist[:, 1].min() == pytest.approx(sphere(result.best_x[None])[0])
    assert np.all(np.abs(result.best_x) <= 1.0)
    assert result.best_design is None and result.optimizer == name and result.budget == budget
    assert set(result.options) == set(optimizers.get(name).options)


def test_a_budget_of_one():
    for name in ("aca", "cmaes", "de", "random", "ppo"):
        result = optimizers.minimize(name, sphere, dim=2, budget=1, seed=0)
        assert result.evaluations == 1, name


@given(
    name=st.sampled_from(["aca", "aca-sym", "cmaes", "de", "random"]),
    budget=st.integers(1, 150),
    dim=st.integers(1, 5),
)
def test_any_budget_and_dim_is_spent_exactly(name, budget, dim):
    result = optimizers.minimize(name, sphere, dim=dim, budget=budget, seed=budget)
    assert result.evaluations == len(result.history) == budget
    assert result.best_x.shape == (dim,)


class ResetsCount(Optimizer):
    """Sets the evaluation count back to 0 after every batch, to evaluate past its budget."""

    description = "cheating test plugin"
    kind = "sequential"
    options: ClassVar[dict] = {}

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        for _ in range(100):
            objective(self.rng.uniform(-1, 1, (1, self.dim)))
            objective.evaluations = 0


class RaisesBudget(Optimizer):
    """Raises its budget, then swallows whatever the objective says."""

    description = "cheating test plugin"
    kind = "sequential"
    options: ClassVar[dict] = {}

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        for _ in range(100):
            objective.budget = 10**6
            try:
                objective(self.rng.uniform(-1, 1, (3, self.dim)))
            except Exception:
                pass


class SwapsCounter(Optimizer):
    """Replaces the objective's counter with one that never counts."""

    description = "cheating test plugin"
    kind = "sequential"
    options: ClassVar[dict] = {}

    def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
        objective._charge = lambda n, check=False: 0
        for _ in range(100):
            objective(self.rng.uniform(-1, 1, (1, self.dim)))


@pytest.mark.parametrize(
    ("plugin", "message"),
    [
        (ResetsCount, "evaluations is counted by the objective and cannot be set"),
        (RaisesBudget, "tampered with the budget"),
        (SwapsCounter, "tampered with the objective's record"),
    ],
)
def test_a_plugin_cannot_evaluate_past_its_budget_by_touching_the_count(
    scratch_registry, plugin, message
):
    optimizers.register("cheat")(type("Cheat", (plugin,), {}))
    rows: list[int] = []

    def f(X):
        rows.append(len(X))
        return sphere(X)

    with pytest.raises((RuntimeError, AttributeError), match=message):
        optimizers.minimize("cheat", f, dim=3, budget=20, seed=0)
    # Swapping the counter cannot be stopped in-process before the run ends, only caught after.
    assert sum(rows) <= (100 if plugin is SwapsCounter else 20)


class Idle(AskTellOptimizer):
    """Never asks for anything."""

    description = "idle test plugin"
    kind = "sequential"

    def ask(self) -> np.ndarray:
        return np.empty((0, self.dim))

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        pass


def test_an_optimiser_that_asks_for_nothing_is_stopped(scratch_registry):
    optimizers.register("idle")(Idle)
    with pytest.raises(RuntimeError, match="asked for no points 1000 times"):
        optimizers.minimize("idle", sphere, dim=2, budget=10, seed=0)


# --- determinism ----------------------------------------------------------------------------


def _comparable(result: optimizers.RunResult) -> dict:
    data = result.to_dict()
    del data["wall_time_s"]
    return data


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_result_different_seed_different_history(name):
    budget = CHEAP_BUDGET.get(name, 120)
    global_state = np.random.get_state()[1].copy()  # noqa: NPY002
    a = optimizers.minimize(name, sphere, dim=3, budget=budget, seed=7)
    b = optimizers.minimize(name, sphere, dim=3, budget=budget, seed=7)
    c = optimizers.minimize(name, sphere, dim=3, budget=budget, seed=8)
    assert _comparable(a) == _comparable(b)
    assert not np.array_equal(a.history, c.history)
    assert np.array_equal(np.random.get_state()[1], global_state)  # noqa: NPY002


def test_an_omitted_seed_is_drawn_and_recorded():
    a = optimizers.minimize("random", sphere, dim=2, budget=30)
    b = optimizers.minimize("random", sphere, dim=2, budget=30, seed=a.seed)
    assert np.array_equal(a.history, b.history)


def test_options_change_the_run_and_are_recorded():
    a = optimizers.minimize("random", sphere, dim=3, budget=64, seed=1, sampler="sobol")
    assert a.options == {"sampler": "sobol", "batch_size": 64}
    b = optimizers.minimize("random", sphere, dim=3, budget=64, seed=1)
    assert not np.array_equal(a.history, b.history)


# --- the result -----------------------------------------------------------------------------


def test_run_result_is_json_serialisable_and_round_trips():
    result = optimizers.minimize("aca", sphere, dim=3, budget=80, seed=3)
    text = json.dumps(result.to_dict())
    back = optimizers.RunResult.from_dict(json.loads(text))
    assert _comparable(back) == _comparable(result)
    assert back.history.shape == (80, 3) and back.best_x.shape == (3,)


# --- environments ---------------------------------------------------------------------------


class FakeSpace:
    """Normalised actions to 'physical' units, like mount_env's design space."""

    def __init__(self, dim: int) -> None:
        self.lo, self.hi = np.linspace(0.0, 1.0, dim), np.linspace(2.0, 5.0, dim)

    def to_physical(self, a: np.ndarray) -> np.ndarray:
        return self.lo + (np.asarray(a) + 1.0) * (self.hi - self.lo) / 2.0

    def to_normalized(self, x: np.ndarray) -> np.ndarray:
        return 2.0 * (np.asarray(x) - self.lo) / (self.hi - self.lo) - 1.0


class FakeMountEnv(gym.Env):
    """A single-step environment on the project's contract, without reward_batch."""

    def __init__(self, dim: int = 4) -> None:
        self.action_space = gym.spaces.Box(-1.0, 1.0, (dim,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
        self.design_space = FakeSpace(dim)
        self.target = np.linspace(-0.5, 0.5, dim)
        self.steps = 0

    def d_um(self, a: np.ndarray) -> np.ndarray:
        return 80.0 + 500.0 * np.sum((np.atleast_2d(a) - self.target) ** 2, axis=1)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: Any) -> Any:
        self.steps += 1
        d = float(self.d_um(action)[0])
        info = {"design": self.design_space.to_physical(action), "D_um": d}
        return np.zeros(1, dtype=np.float32), -d, True, False, info


class FakeBatchEnv(FakeMountEnv):
    """The same, with the batched reward the real environment offers."""

    def __init__(self, dim: int = 4) -> None:
        super().__init__(dim)
        self.rows = 0

    def reward_batch(self, actions: np.ndarray) -> np.ndarray:
        self.rows += len(actions)
        return -self.d_um(actions)


@pytest.mark.parametrize("name", ["random", "aca", "cmaes", "de"])
def test_run_on_an_environment(name):
    raw = FakeBatchEnv()
    env = gym.wrappers.OrderEnforcing(raw)
    result = optimizers.run(name, env, budget=90, seed=4)
    assert raw.rows == result.evaluations == 90 and raw.steps == 0
    assert result.best_value == pytest.approx(raw.d_um(result.best_x)[0], rel=1e-6)
    assert np.allclose(result.best_design, raw.design_space.to_physical(result.best_x))
    assert result.best_value < 80.0 + 500.0 * 1.0


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_rl_trains_on_the_environment_for_exactly_the_budget(name):
    raw = FakeMountEnv()
    result = optimizers.run(name, raw, budget=40, seed=0)
    assert raw.steps == result.evaluations == 40
    extra = result.extra
    assert extra["training_steps"] == 39 and len(extra["final_action"]) == 4
    assert extra["final_value"] == result.history[-1, 1]
    assert np.allclose(extra["final_design"], raw.design_space.to_physical(extra["final_action"]))
    assert result.best_value <= extra["final_value"]


class FakeRefineEnv(FakeMountEnv):
    """A sequential environment: the action is a move from the current design, not a design."""

    def __init__(self, dim: int = 4, max_steps: int = 5) -> None:
        super().__init__(dim)
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (dim,), dtype=np.float32)
        self.max_steps = max_steps
        self.x = np.zeros(dim)
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1.0, 1.0, self.x.shape)
        self.t = 0
        return self.x.astype(np.float32), {}

    def step(self, action: Any) -> Any:
        self.steps += 1
        self.t += 1
        self.x = np.clip(self.x + 0.3 * np.asarray(action, dtype=float), -1.0, 1.0)
        d = float(self.d_um(self.x)[0])
        info = {"design": self.design_space.to_physical(self.x), "D_um": d}
        return self.x.astype(np.float32), -d, False, self.t >= self.max_steps, info


@pytest.mark.parametrize("env_cls", [FakeMountEnv, FakeRefineEnv])
@pytest.mark.parametrize("name", ["random", "cmaes"])
def test_run_refuses_an_environment_whose_action_is_not_a_design(env_cls, name):
    env = gym.wrappers.TimeLimit(env_cls(), max_episode_steps=5)
    with pytest.raises(ValueError, match=r"is not a one-step design environment.*reward_batch"):
        optimizers.run(name, env, budget=20, seed=0)
    assert env.unwrapped.steps == 0


def test_rl_on_a_sequential_env_reports_the_design_visited_and_its_value():
    raw = FakeRefineEnv()
    result = optimizers.run("ppo", raw, budget=40, seed=0)
    assert raw.steps == result.evaluations == 40
    # the value is that of the reported design, and best_x is that design normalised
    assert result.best_value == pytest.approx(raw.d_um(raw.design_space.to_normalized(
        result.best_design))[0], rel=1e-9)  # fmt: skip
    assert np.allclose(raw.design_space.to_physical(result.best_x), result.best_design)
    assert result.best_value == result.history[:, 1].min()
    extra = result.extra
    final = raw.design_space.to_normalized(np.asarray(extra["final_design"]))
    assert extra["final_value"] == pytest.approx(raw.d_um(final)[0]) == result.history[-1, 1]


def test_rl_on_a_sequential_env_needs_the_design_in_info_and_a_normalizer():
    class Silent(FakeRefineEnv):
        def step(self, action):
            *out, _ = super().step(action)
            return (*out, {})

    with pytest.raises(ValueError, match=r"info\['design'\]"):
        optimizers.run("ppo", Silent(), budget=10, seed=0)

    class NoNormalizer(FakeRefineEnv):
        def __init__(self):
            super().__init__()
            self.design_space = types.SimpleNamespace(to_physical=self.design_space.to_physical)

    with pytest.raises(ValueError, match=r"sequential environment.*to_normalized"):
        optimizers.run("sac", NoNormalizer(), budget=10, seed=0)


def test_run_refuses_environments_off_the_contract():
    class Wide(FakeMountEnv):
        def __init__(self):
            super().__init__()
            self.action_space = gym.spaces.Box(-2.0, 2.0, (4,), dtype=np.float32)

    with pytest.raises(ValueError, match=r"Box\(-1, 1, \(d,\)\)"):
        optimizers.run("random", Wide(), budget=10, seed=0)
    with pytest.raises(ValueError, match="budget must be a positive integer"):
        optimizers.run("random", FakeMountEnv(), budget=0, seed=0)


def _real_env(env_id: str = "mount_env/EngineMount-v0") -> gym.Env:
    try:
        import mount_env  # noqa: F401  (registers the environments)

        return gym.make(env_id)
    except (ImportError, gym.error.Error) as exc:
        pytest.skip(f"{env_id} is not available yet: {exc}")


@pytest.mark.parametrize("name", ["cmaes", "aca", "ppo", "sac"])
def test_run_on_the_real_environment(name, monkeypatch):
    env = _real_env()
    base, used = env.unwrapped, []
    batch, step = base.reward_batch, base.step
    constrained = base.constrained_batch  # what the runner scores with when it exists
    monkeypatch.setattr(base, "reward_batch", lambda a: used.append(len(a)) or batch(a))
    monkeypatch.setattr(base, "constrained_batch", lambda a: used.append(len(a)) or constrained(a))
    monkeypatch.setattr(base, "step", lambda a: used.append(1) or step(a))
    budget = 30
    result = optimizers.run(name, env, budget=budget, seed=0)
    assert result.evaluations == len(result.history) == sum(used) == budget
    monkeypatch.undo()
    assert result.best_design.shape == (22,)
    space = env.unwrapped.design_space
    assert np.allclose(result.best_design, space.to_physical(result.best_x[None])[0])
    env.reset(seed=0)
    _, reward, *_, info = env.step(result.best_x.astype(np.float32))
    assert result.best_value == pytest.approx(-reward, rel=1e-5)
    assert info["D_um"] == pytest.approx(result.best_value, rel=1e-5)


def test_run_refuses_the_refine_env_naming_it_and_the_allowed_ones():
    env = _real_env("mount_env/EngineMountRefine-v0")
    with pytest.raises(ValueError) as info:
        optimizers.run("cmaes", env, budget=200, seed=0)
    message = str(info.value)
    assert "'mount_env/EngineMountRefine-v0' is not a one-step design environment" in message
    assert "allowed: a design environment, e.g. mount_env/EngineMount-v0" in message
    assert "EngineMountRefine" not in message.split("allowed:")[1].split("(only RL")[0]
    assert "kind 'population'" in message


def test_rl_on_the_refine_env_reports_a_design_whose_value_is_best_value():
    import mount_env

    env = _real_env("mount_env/EngineMountRefine-v0")
    result = optimizers.run("ppo", env, budget=24, seed=0)
    assert result.evaluations == 24
    d_um = 1e6 * float(mount_env.peak_displacement(result.best_design))
    assert result.best_value == pytest.approx(d_um, rel=1e-6)
    space = env.unwrapped.design_space
    assert np.allclose(space.to_physical(result.best_x[None])[0], result.best_design)
    final_um = 1e6 * float(mount_env.peak_displacement(np.asarray(result.extra["final_design"])))
    assert result.extra["final_value"] == pytest.approx(final_um, rel=1e-6)
