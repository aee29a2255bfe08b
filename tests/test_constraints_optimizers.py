"""Constrained objectives: the runner's protocol, cmaes's augmented Lagrangian, the result.

The problems are analytic, with optima derived by hand (KKT) and checked with scipy's SLSQP, so
the truth does not come from the code under test.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import pytest
from scipy.optimize import minimize as scipy_minimize

import optimizers
from optimizers import AskTellOptimizer, BudgetedObjective, ConstrainedValues, Optimizer, registry

PENALTY = 1e3  # the problems' own penalty weight: an exact L1 penalty, above every multiplier


def penalised(value: np.ndarray, g: np.ndarray) -> np.ndarray:
    return value + PENALTY * np.maximum(g, 0.0).sum(axis=1)


class HalfSpace:
    """min ‖x‖² s.t. x₀ ≥ 0.5 (g = 0.5 − x₀ ≤ 0): optimum 0.25 at (0.5, 0, …, 0)."""

    optimum = 0.25

    def __init__(self, dim: int = 4) -> None:
        self.dim = dim
        self.x_opt = np.zeros(dim)
        self.x_opt[0] = 0.5
        self.rows: list[np.ndarray] = []

    def f(self, X: np.ndarray) -> np.ndarray:
        return np.sum(X**2, axis=1)

    def g(self, X: np.ndarray) -> np.ndarray:
        return (0.5 - X[:, 0])[:, None]

    def __call__(self, X: np.ndarray) -> ConstrainedValues:
        self.rows.append(X.copy())
        f, g = self.f(X), self.g(X)
        return ConstrainedValues(f, g, penalised(f, g))


class TwoConstraints(HalfSpace):
    """min (x₀+½)² + (x₁+½)² + x₂² + x₃² s.t. x₀ + x₁ ≥ ¼ and x₁ + x₂ ≥ 0.3; both active.

    KKT: x − c = (λ₁n₁ + λ₂n₂)/2 with n₁ = (1,1,0,0), n₂ = (0,1,1,0); the two active constraints
    give λ₁ + λ₂/2 = 5/4 and λ₁/2 + λ₂ = 4/5, so λ₁ = 17/15, λ₂ = 7/30 (both > 0), x* = (1/15,
    11/60, 7/60, 0) and f* = ((34² + 41² + 7²)/3600) = 2886/3600.
    """

    optimum = 2886 / 3600
    centre = np.array([-0.5, -0.5, 0.0, 0.0])

    def __init__(self) -> None:
        super().__init__(4)
        self.x_opt = np.array([1 / 15, 11 / 60, 7 / 60, 0.0])

    def f(self, X: np.ndarray) -> np.ndarray:
        return np.sum((X - self.centre) ** 2, axis=1)

    def g(self, X: np.ndarray) -> np.ndarray:
        return np.column_stack([0.25 - X[:, 0] - X[:, 1], 0.3 - X[:, 1] - X[:, 2]])


class Never(HalfSpace):
    """Constraints no point of the box satisfies: g₀ = 1 + x₀² > 0, g₁ = 2 − x₁ > 0."""

    def g(self, X: np.ndarray) -> np.ndarray:
        return np.column_stack([1.0 + X[:, 0] ** 2, 2.0 - X[:, 1]])


@pytest.mark.parametrize("problem", [HalfSpace(), TwoConstraints()], ids=["one", "two"])
def test_the_hand_derived_optima_agree_with_slsqp(problem):
    cons = [
        {"type": "ineq", "fun": lambda x, j=j: -problem.g(x[None])[0, j]}
        for j in range(problem.g(problem.x_opt[None]).shape[1])
    ]
    found = scipy_minimize(
        lambda x: problem.f(x[None])[0],
        np.full(problem.dim, 0.9),
        constraints=cons,
        bounds=[(-1, 1)] * problem.dim,
        method="SLSQP",
    )
    assert found.success
    assert found.fun == pytest.approx(problem.optimum, abs=1e-8)
    assert np.allclose(found.x, problem.x_opt, atol=1e-5)
    assert problem.f(problem.x_opt[None])[0] == pytest.approx(problem.optimum, rel=1e-12)
    assert np.all(problem.g(problem.x_opt[None]) <= 1e-12)


# --- cmaes with pycma's augmented Lagrangian ------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("make", [HalfSpace, TwoConstraints], ids=["one", "two"])
def test_cmaes_al_reaches_the_feasible_optimum(make, seed):
    problem = make()
    result = optimizers.minimize("cmaes", problem, problem.dim, 2000, seed=seed)
    assert result.n_constraints == problem.g(problem.x_opt[None]).shape[1]
    assert result.feasible_found
    assert np.all(problem.g(result.best_feasible_x[None]) <= 0.0)
    assert problem.optimum - 1e-12 <= result.best_feasible_value <= problem.optimum + 1e-5
    assert np.allclose(result.best_feasible_x, problem.x_opt, atol=5e-3)
    # the AL really ran: its multipliers exist, one per constraint, near the KKT ones
    assert len(result.extra["al_lam"]) == result.n_constraints


def test_cmaes_al_writes_no_files(tmp_path, monkeypatch):
    # pycma's AL logs to ./outcmaes/ unless told not to; a library run must leave the cwd alone.
    monkeypatch.chdir(tmp_path)
    problem = TwoConstraints()
    optimizers.minimize("cmaes", problem, problem.dim, 300, seed=0)
    assert list(tmp_path.iterdir()) == []


def test_cmaes_al_multipliers_approach_the_kkt_multipliers():
    # For f + λ·g with g = 0.5 − x₀, stationarity gives λ = 2·x₀* = 1 (HalfSpace);
    # λ₁ = 17/15, λ₂ = 7/30 for TwoConstraints (see its docstring).
    for problem, kkt in ((HalfSpace(), [1.0]), (TwoConstraints(), [17 / 15, 7 / 30])):
        result = optimizers.minimize("cmaes", problem, problem.dim, 1500, seed=0, restarts=False)
        assert np.allclose(result.extra["al_lam"], kkt, rtol=0.05), result.extra["al_lam"]


def test_cmaes_al_is_fed_the_cached_evaluations_once_each(monkeypatch):
    """Every AL fitness comes from a row the runner evaluated: no extra objective calls."""
    calls: list[int] = []
    original = optimizers.cmaes.CMAES._al_fitness

    def spy(self, values, constraints):
        calls.append(len(values))
        return original(self, values, constraints)

    monkeypatch.setattr(optimizers.cmaes.CMAES, "_al_fitness", spy)
    problem = TwoConstraints()
    result = optimizers.minimize("cmaes", problem, 4, 333, seed=5)
    evaluated = sum(len(r) for r in problem.rows)
    assert evaluated == result.evaluations == 333
    # each told batch is a whole evaluated batch, in order; the last one, cut by the budget, is
    # never told
    sizes = [len(r) for r in problem.rows]
    assert calls == sizes[:-1] and sizes[-1] < sizes[0]


def test_cmaes_al_with_restarts_spends_the_exact_budget_and_reproduces():
    problem = HalfSpace(2)
    a = optimizers.minimize("cmaes", problem, 2, 3000, seed=3)
    assert a.extra["restarts"] >= 1  # the restarts are exercised
    assert a.evaluations == len(a.history) == sum(len(r) for r in problem.rows) == 3000
    b = optimizers.minimize("cmaes", HalfSpace(2), 2, 3000, seed=3)
    c = optimizers.minimize("cmaes", HalfSpace(2), 2, 3000, seed=4)
    assert _comparable(a) == _comparable(b)
    assert not np.array_equal(a.history, c.history)
    assert a.best_feasible_value == pytest.approx(0.25, abs=1e-6)


def test_cmaes_al_differs_from_cmaes_on_the_penalised_value(monkeypatch):
    """The constrained route is not the penalised one in disguise."""
    al = optimizers.minimize("cmaes", TwoConstraints(), 4, 600, seed=1)
    monkeypatch.setattr(optimizers.cmaes.CMAES, "handles_constraints", False)
    penal = optimizers.minimize("cmaes", TwoConstraints(), 4, 600, seed=1)
    assert "al_lam" not in penal.extra
    assert not np.array_equal(al.history, penal.history)


# --- unconstrained optimisers on the penalised value ---------------------------------------


@pytest.mark.parametrize("name", ["de", "aca-sym", "random"])
def test_an_unconstrained_optimiser_on_the_penalised_value_ends_feasible(name):
    problem = TwoConstraints()
    result = optimizers.minimize(name, problem, 4, 1500, seed=0)
    assert result.feasible_found
    assert np.all(problem.g(result.best_feasible_x[None]) <= 0.0)
    tolerance = 0.3 if name == "random" else 0.02
    assert problem.optimum <= result.best_feasible_value <= problem.optimum + tolerance
    # best_value is the best penalised value, which on feasible rows is the value itself
    assert result.best_value == result.history[:, 1].min()
    assert result.best_value <= result.best_feasible_value


class Spy(AskTellOptimizer):
    """Records what tell() is given."""

    description = "spy"
    kind = "population"
    told: ClassVar[list[tuple]] = []

    def ask(self) -> np.ndarray:
        return self.rng.uniform(-1, 1, (9, self.dim))

    def tell(self, X: np.ndarray, *args: Any) -> None:
        type(self).told.append((X.copy(), *(np.array(a) for a in args)))


@pytest.fixture
def scratch_registry(monkeypatch):
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    return registry


@pytest.mark.parametrize("handles", [False, True])
def test_the_runner_tells_penalised_values_or_values_and_constraints(scratch_registry, handles):
    cls = type("S", (Spy,), {"told": [], "handles_constraints": handles})
    optimizers.register("spy")(cls)
    problem = TwoConstraints()
    result = optimizers.minimize("spy", problem, 4, 45, seed=0)
    assert result.evaluations == 45 and len(cls.told) == 5
    for X, *args in cls.told:
        g, f = problem.g(X), problem.f(X)
        if handles:
            values, constraints = args
            assert np.array_equal(values, f) and np.array_equal(constraints, g)
        else:
            (values,) = args
            assert np.array_equal(values, penalised(f, g))
    assert optimizers.available()["spy"].handles_constraints is handles


def test_a_constraint_handler_on_an_unconstrained_problem_gets_no_constraints(scratch_registry):
    cls = type("S", (Spy,), {"told": [], "handles_constraints": True})
    optimizers.register("spy")(cls)
    result = optimizers.minimize("spy", lambda X: np.sum(X**2, axis=1), 3, 18, seed=0)
    assert result.n_constraints == 0 and result.feasible.all()
    for X, values, constraints in cls.told:
        assert constraints.shape == (9, 0) and np.array_equal(values, np.sum(X**2, axis=1))


def test_an_optimize_plugin_reads_value_and_constraints_from_the_objective(scratch_registry):
    seen: list[ConstrainedValues] = []

    @optimizers.register("direct")
    class Direct(Optimizer):
        description = "reads the constrained objective itself"
        kind = "sequential"
        handles_constraints = True

        def optimize(self, objective: BudgetedObjective, env: Any = None) -> None:
            while True:
                seen.append(objective.constrained(self.rng.uniform(-1, 1, (4, self.dim))))

    problem = HalfSpace(3)
    result = optimizers.minimize("direct", problem, 3, 10, seed=0)
    assert result.evaluations == 10 and [len(s.value) for s in seen] == [4, 4]
    X = np.concatenate(problem.rows)
    assert np.array_equal(np.concatenate([s.constraints for s in seen]), problem.g(X)[:8])


# --- what the result reports ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["cmaes", "de", "aca", "random"])
def test_the_record_matches_the_evaluated_rows(name):
    problem = TwoConstraints()
    result = optimizers.minimize(name, problem, 4, 257, seed=2)
    X = np.concatenate(problem.rows)
    assert len(X) == result.evaluations == result.budget == 257
    f, g = problem.f(X), problem.g(X)
    feasible = np.all(g <= 0.0, axis=1)
    assert np.array_equal(result.feasible, feasible)
    assert np.array_equal(result.objective_values, f)
    assert np.array_equal(result.history[:, 1], penalised(f, g))
    assert result.best_value == penalised(f, g).min()
    assert result.best_feasible_value == f[feasible].min()
    # best_feasible_value is the value of best_feasible_x re-evaluated
    assert problem.f(result.best_feasible_x[None])[0] == result.best_feasible_value
    trace = result.feasible_trace()
    first = int(np.argmax(feasible))
    assert np.all(np.isnan(trace[:first])) and trace[-1] == result.best_feasible_value
    assert np.array_equal(
        trace[first:], np.minimum.accumulate(np.where(feasible, f, np.inf))[first:]
    )


@pytest.mark.parametrize("name", ["cmaes", "random", "de"])
def test_never_feasible_is_reported_as_such(name):
    result = optimizers.minimize(name, Never(), 4, 400, seed=0)
    assert result.evaluations == 400
    assert result.feasible_found is False and not result.feasible.any()
    assert math.isnan(result.best_feasible_value)
    assert result.best_feasible_x is None and result.best_feasible_design is None
    assert np.isfinite(result.best_value)  # the best penalised design is still reported
    assert np.all(np.isnan(result.feasible_trace()))
    data = result.to_dict()
    assert data["best_feasible_value"] is None and data["feasible_found"] is False
    back = optimizers.RunResult.from_dict(json.loads(json.dumps(data, allow_nan=False)))
    assert back.feasible_found is False and math.isnan(back.best_feasible_value)


def _comparable(result: optimizers.RunResult) -> dict:
    data = result.to_dict()
    del data["wall_time_s"]
    return data


def test_a_constrained_result_round_trips_through_json():
    result = optimizers.minimize("cmaes", TwoConstraints(), 4, 300, seed=0)
    text = json.dumps(result.to_dict(), allow_nan=False)
    back = optimizers.RunResult.from_dict(json.loads(text))
    assert _comparable(back) == _comparable(result)
    assert back.feasible.dtype == bool and back.n_constraints == 2
    assert np.array_equal(back.best_feasible_x, result.best_feasible_x)


def test_a_result_written_before_constraints_existed_still_loads():
    result = optimizers.minimize("random", lambda X: np.sum(X**2, axis=1), 3, 64, seed=0)
    old = result.to_dict()
    for key in ("n_constraints", "feasible", "objective_values", "feasible_found",
                "best_feasible_value", "best_feasible_x", "best_feasible_design"):  # fmt: skip
        del old[key]
    back = optimizers.RunResult.from_dict(old)
    assert back.n_constraints == 0 and back.feasible_found and back.feasible.all()
    assert back.best_feasible_value == result.best_value
    assert np.array_equal(back.best_feasible_x, result.best_x)
    assert np.array_equal(back.objective_values, result.history[:, 1])
    assert _comparable(back) == _comparable(result)


def test_a_constrained_result_without_its_feasibility_is_refused():
    with pytest.raises(ValueError, match="n_constraints=2 needs feasible"):
        optimizers.RunResult(np.zeros(2), None, 1.0, np.zeros((1, 3)), 1, 0.0, 0, {}, "x", 1,
                             n_constraints=2)  # fmt: skip


# --- bad objectives -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("out", "match"),
    [
        (lambda X: ConstrainedValues(X[:, 0], X[:, 0], X[:, 0]),
         r"ConstrainedValues\.constraints must have shape \(n, m\) = \(3, m\).*got shape \(3,\)"),
        (lambda X: ConstrainedValues(X[:, 0], X[:, :1] * np.nan, X[:, 0]),
         r"non-finite constraint value \(nan\) for row 0, constraint 0"),
        (lambda X: ConstrainedValues(X[:, 0], X[:, :1], X[:2, 0]),
         r"ConstrainedValues\.penalized must return an array of shape \(3,\)"),
        (lambda X: ConstrainedValues(X[:, 0] * np.inf, X[:, :1], X[:, 0]),
         r"ConstrainedValues\.value returned a non-finite value"),
    ],
    ids=["constraints-1d", "constraints-nan", "penalized-short", "value-inf"],
)  # fmt: skip
def test_a_malformed_constrained_output_is_a_clear_error(out, match):
    with pytest.raises(ValueError, match=match):
        optimizers.minimize("random", out, 2, 10, seed=0, batch_size=3)


def test_the_number_of_constraints_may_not_change():
    calls = iter(range(10))

    def shifty(X):
        m = 1 if next(calls) == 0 else 2
        return ConstrainedValues(X[:, 0], np.zeros((len(X), m)), X[:, 0])

    with pytest.raises(ValueError, match=r"returned 2 constraint\(s\) per point, but 1 earlier"):
        optimizers.minimize("random", shifty, 2, 10, seed=0, batch_size=3)


def test_a_duck_typed_evaluation_is_accepted():
    class Evaluation:  # e.g. a problem's evaluation with extra fields
        def __init__(self, X):
            self.value = np.sum(X**2, axis=1)
            self.constraints = (0.5 - X[:, 0])[:, None]
            self.penalized = penalised(self.value, self.constraints)
            self.detail = "per-scenario detail"

    result = optimizers.minimize("cmaes", Evaluation, 4, 1200, seed=0)
    assert result.n_constraints == 1
    assert result.best_feasible_value == pytest.approx(0.25, abs=1e-5)


def test_handles_constraints_must_be_a_bool(scratch_registry):
    with pytest.raises(ValueError, match=r"handles_constraints='yes'; allowed: True or False"):
        optimizers.register("odd")(type("Odd", (Spy,), {"handles_constraints": "yes"}))


def test_the_catalogue_says_who_handles_constraints():
    catalogue = optimizers.available()
    assert catalogue["cmaes"].handles_constraints
    assert not any(catalogue[n].handles_constraints for n in ("aca", "aca-sym", "de", "random"))


# --- an environment that reports constraints ------------------------------------------------


class Space:
    def __init__(self, dim: int) -> None:
        self.lo, self.hi = np.full(dim, 10.0), np.full(dim, 30.0)

    def to_physical(self, a: np.ndarray) -> np.ndarray:
        return self.lo + (np.asarray(a) + 1.0) * (self.hi - self.lo) / 2.0


class ConstrainedDesignEnv(gym.Env):
    """A one-step design environment offering constrained_batch beside reward_batch."""

    def __init__(self) -> None:
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float64)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
        self.design_space = Space(3)
        self.reward_rows = 0

    def value(self, designs: np.ndarray) -> np.ndarray:  # physical units: optimum at 20 with g
        return np.sum((designs - 15.0) ** 2, axis=1)

    def g(self, designs: np.ndarray) -> np.ndarray:
        return (20.0 - designs[:, :1]) / 20.0  # design₀ ≥ 20

    def constrained_batch(self, actions: np.ndarray) -> ConstrainedValues:
        d = self.design_space.to_physical(actions)
        v, g = self.value(d), self.g(d)
        return ConstrainedValues(v, g, penalised(v, g))

    def reward_batch(self, actions: np.ndarray) -> np.ndarray:
        self.reward_rows += len(actions)
        return -self.constrained_batch(actions).penalized

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: Any) -> Any:
        raise AssertionError("a design run scores batches, not steps")


def test_a_design_env_with_constrained_batch_reports_the_best_feasible_design():
    env = ConstrainedDesignEnv()
    result = optimizers.run("cmaes", env, budget=1200, seed=0)
    assert env.reward_rows == 0 and result.evaluations == 1200 and result.n_constraints == 1
    design = result.best_feasible_design
    assert np.allclose(design, env.design_space.to_physical(result.best_feasible_x))
    assert env.value(design[None])[0] == pytest.approx(result.best_feasible_value, rel=1e-12)
    assert env.g(design[None])[0, 0] <= 0.0
    # the feasible optimum: design = (20, 15, 15), value 25
    assert result.best_feasible_value == pytest.approx(25.0, abs=1e-3)
    assert np.allclose(design, [20.0, 15.0, 15.0], atol=0.05)


def test_the_manual_table_shows_who_handles_constraints():
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "docs" / "optimizers.md").read_text()
    for name, info in optimizers.available().usable().items():
        if name == "hill-climb":  # the example plugin, when it happens to be installed
            continue
        word = "handled" if info.handles_constraints else "penalised"
        assert re.search(rf"\| `{re.escape(name)}` +\| {info.kind} +\| {word} +\|", readme), name
