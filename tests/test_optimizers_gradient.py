"""Gradient optimisers (kind "gradient"): slsqp on analytic minimax problems with known optima,
its seeding, the budget's GRADIENT_COST accounting, the refusals, and a real problem."""

from __future__ import annotations

import random

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import optimizers
from mount_env import problems
from optimizers import GRADIENT_COST, ConstrainedValues, GradientValues
from optimizers.base import BudgetedObjective, BudgetExhausted


class Quadratics:
    """max_p ‖x − c_p‖² + b_p, optionally with g = a·x − β <= 0; counts its calls."""

    def __init__(
        self,
        centres: np.ndarray,
        offsets: np.ndarray,
        a: np.ndarray | None = None,
        beta: float = 0.0,
    ) -> None:
        self.c, self.b = np.asarray(centres, float), np.asarray(offsets, float)
        self.a, self.beta = (None if a is None else np.asarray(a, float)), beta
        self.value_calls = 0
        self.gradient_rows = 0

    def _pieces(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = X[:, None, :] - self.c[None]
        return (d**2).sum(-1) + self.b, 2.0 * d

    def _g(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.a is None:
            return np.zeros((len(X), 0)), np.zeros((len(X), 0, X.shape[1]))
        return (X @ self.a - self.beta)[:, None], np.broadcast_to(self.a, (len(X), 1, len(self.a)))

    def __call__(self, X: np.ndarray) -> ConstrainedValues:
        self.value_calls += 1
        p, _ = self._pieces(X)
        g, _ = self._g(X)
        v = p.max(1)
        return ConstrainedValues(v, g, v + 10.0 * np.clip(g, 0.0, None).sum(1))

    def value_and_gradient(self, X: np.ndarray) -> GradientValues:
        self.gradient_rows += len(X)
        p, dp = self._pieces(X)
        g, dg = self._g(X)
        v = p.max(1)
        return GradientValues(v, g, v + 10.0 * np.clip(g, 0.0, None).sum(1), p, dp, g, dg)


def _kinked() -> Quadratics:
    """Optimum x = (0, 0.2), value 0.29: two pieces and the constraint x_1 >= 0.2 active."""
    return Quadratics(
        [[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5]], [0.0, 0.0, -0.2], a=[0.0, -1.0], beta=-0.2
    )


def test_slsqp_finds_a_constrained_minimax_optimum_at_a_kink() -> None:
    r = optimizers.minimize("slsqp", _kinked(), 2, 400, seed=1)
    assert r.feasible_found
    # the margin (1e-6 on g) moves the optimum by 1e-6 in x_1: 0.29 + 0.4e-6
    assert abs(r.best_feasible_value - 0.29) < 1e-5
    np.testing.assert_allclose(r.best_feasible_x, [0.0, 0.2], atol=1e-5)
    assert r.extra["starts"] >= 2  # restarted until the budget was spent


@given(
    centres=st.lists(
        st.tuples(*[st.floats(-0.6, 0.6)] * 3), min_size=1, max_size=4, unique=True
    ).map(np.array)
)
def test_slsqp_unconstrained_minimax_reaches_the_minimum(centres: np.ndarray) -> None:
    """Equal offsets: the minimax of ‖x − c_p‖² is the squared radius of the smallest ball
    enclosing the centres (convex, its centre in the box): no point of a fine grid does better."""
    f = Quadratics(centres, np.zeros(len(centres)))
    r = optimizers.minimize("slsqp", f, 3, 120, seed=0, first_start="random")
    radius2 = r.best_feasible_value
    grid = np.stack(np.meshgrid(*[np.linspace(-0.6, 0.6, 31)] * 3), -1).reshape(-1, 3)
    best_grid = f(grid).value.min()
    assert radius2 <= best_grid + 1e-9


def test_slsqp_same_seed_same_run_and_no_global_random_state() -> None:
    state, pystate = np.random.get_state(), random.getstate()  # noqa: NPY002
    runs = [
        optimizers.minimize("slsqp", _kinked(), 2, 200, seed=s, first_start="random")
        for s in (3, 3, 4)
    ]
    np.testing.assert_array_equal(runs[0].history, runs[1].history)
    assert not np.array_equal(runs[0].history[:4], runs[2].history[:4])
    assert random.getstate() == pystate
    after = np.random.get_state()  # noqa: NPY002
    assert after[0] == state[0] and np.array_equal(after[1], state[1])


@pytest.mark.parametrize("budget", [4 * GRADIENT_COST, 100, 101, 103])
def test_budget_counts_gradient_cost_per_design(budget: int) -> None:
    f = _kinked()
    r = optimizers.minimize("slsqp", f, 2, budget, seed=0)
    # every value-and-gradient row costs GRADIENT_COST; a remainder too small is left unspent
    assert f.value_calls == 0
    assert r.evaluations == f.gradient_rows * GRADIENT_COST
    assert budget - GRADIENT_COST < r.evaluations <= budget
    assert len(r.history) == r.evaluations == len(r.feasible)
    # each design takes GRADIENT_COST consecutive, equal entries of the record
    values = r.history[:, 1].reshape(-1, GRADIENT_COST)
    assert np.all(values == values[:, :1])


def test_budgeted_value_and_gradient_cuts_a_batch_and_stops() -> None:
    f = _kinked()
    objective = BudgetedObjective(f, 2, 3 * GRADIENT_COST + 1, gradient_fn=f.value_and_gradient)
    out = objective.value_and_gradient(np.zeros((2, 2)))
    assert out.pieces.shape == (2, 3) and out.pieces_jacobian.shape == (2, 3, 2)
    with pytest.raises(BudgetExhausted):
        objective.value_and_gradient(np.zeros((2, 2)))  # one fits, the second does not
    assert objective.evaluations == 3 * GRADIENT_COST and f.gradient_rows == 3
    objective(np.zeros((1, 2)))  # the remainder is still there for a value
    assert objective.exhausted


@given(
    budget=st.integers(1, 60),
    batches=st.lists(st.tuples(st.booleans(), st.integers(0, 9)), min_size=1, max_size=12),
)
def test_gradient_and_value_calls_share_one_budget(budget: int, batches: list) -> None:
    """Value rows cost 1, value-and-gradient rows GRADIENT_COST; what fits is evaluated, the
    record has one entry per evaluation counted, and the budget is never exceeded."""
    f = _kinked()
    objective = BudgetedObjective(f, 2, budget, gradient_fn=f.value_and_gradient)
    rng = np.random.default_rng(budget)
    value_rows = 0
    for gradient, n in batches:
        X = rng.uniform(-1, 1, (n, 2))
        before = objective.evaluations
        try:
            if gradient:
                objective.value_and_gradient(X)
            else:
                objective(X)
        except BudgetExhausted:
            pass
        spent = objective.evaluations - before
        cost = GRADIENT_COST if gradient else 1
        assert spent % cost == 0 and spent // cost <= n
        # rows are cut only when they do not fit whole
        assert spent // cost == n or objective.remaining < cost
        value_rows += 0 if gradient else spent
    assert objective.evaluations <= budget
    assert objective.evaluations == f.gradient_rows * GRADIENT_COST + value_rows
    assert objective.values.size == objective.evaluations


def test_value_and_gradient_output_is_checked() -> None:
    def bad(X: np.ndarray) -> GradientValues:
        n = len(X)
        v = np.zeros(n)
        return GradientValues(
            v,
            np.zeros((n, 0)),
            v,
            v[:, None],
            np.zeros((n, 1, 5)),
            np.zeros((n, 0)),
            np.zeros((n, 0, 2)),
        )

    objective = BudgetedObjective(lambda X: np.zeros(len(X)), 2, 100, gradient_fn=bad)
    with pytest.raises(ValueError, match="pieces_jacobian"):
        objective.value_and_gradient(np.zeros((1, 2)))


def test_a_gradient_optimiser_without_gradients_is_refused() -> None:
    with pytest.raises(ValueError, match=r"kind 'gradient'.*value_and_gradient"):
        optimizers.minimize("slsqp", lambda X: (X**2).sum(1), 2, 100, seed=0)
    env = gym.make("mount_env/EngineMount-v0")
    try:
        with pytest.raises(ValueError, match=r"kind 'gradient'.*environment"):
            optimizers.run("slsqp", env, budget=100, seed=0)
    finally:
        env.close()
    objective = BudgetedObjective(lambda X: np.zeros(len(X)), 2, 100)
    with pytest.raises(ValueError, match="no value_and_gradient"):
        objective.value_and_gradient(np.zeros((1, 2)))


def test_slsqp_is_listed_as_a_gradient_optimiser() -> None:
    info = optimizers.available()["slsqp"]
    assert info.kind == "gradient" and info.status == "ok" and info.handles_constraints
    assert "gradient" in optimizers.KINDS


def test_slsqp_on_paper_beats_the_centre_and_random_search() -> None:
    problem = problems.get("paper")
    budget = 50 * GRADIENT_COST
    r = optimizers.minimize("slsqp", problem, problem.dim, budget, seed=0)
    rs = optimizers.minimize("random", problem, problem.dim, budget, seed=0)
    centre = problem.evaluate(problem.space.to_physical(np.zeros(problem.dim))).value[0]
    assert r.feasible_found and r.best_feasible_value < centre
    assert r.best_feasible_value < rs.best_feasible_value
    # the recorded best design is what the problem says it is
    again = problem.evaluate(problem.space.to_physical(r.best_feasible_x)).value[0]
    assert again == pytest.approx(r.best_feasible_value, rel=1e-12)


def test_slsqp_finds_a_feasible_design_on_a_constrained_problem() -> None:
    problem = problems.get("paper-admissible")
    r = optimizers.minimize("slsqp", problem, problem.dim, 60 * GRADIENT_COST, seed=0)
    assert r.feasible_found
    assert problem.evaluate(problem.space.to_physical(r.best_feasible_x)).feasible[0]


# --- ipopt (cyipopt is not installable here: pip finds no Ipopt library to build against) -------


def _fresh_ipopt_module(monkeypatch: pytest.MonkeyPatch, cyipopt: object) -> object:
    import importlib
    import sys

    monkeypatch.setitem(sys.modules, "cyipopt", cyipopt)
    monkeypatch.delitem(sys.modules, "optimizers.external.cyipopt_ipopt", raising=False)
    return importlib.import_module("optimizers.external.cyipopt_ipopt")


def test_ipopt_without_cyipopt_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    from optimizers.registry import OptionalDependencyMissing

    with pytest.raises(OptionalDependencyMissing, match=r"cyipopt.*mount-env\[ipopt\]"):
        _fresh_ipopt_module(monkeypatch, None)  # None in sys.modules: "not installed"


def test_ipopt_drives_cyipopt_with_the_epigraph(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in cyipopt (SciPy's SLSQP behind minimize_ipopt's interface) checks the wiring:
    bounds, the constraint, the options; the multi-start loop is slsqp's, tested above."""
    import types

    from scipy.optimize import minimize

    seen: list[dict] = []

    def minimize_ipopt(fun, x0, jac, bounds, constraints, options):
        seen.append(options)
        assert all(np.isfinite(b).all() for b in bounds)  # Ipopt wants numbers, 1e20 = none
        scipy_bounds = [tuple(None if abs(b) >= 1e20 else b for b in pair) for pair in bounds]
        return minimize(
            fun,
            x0,
            jac=jac,
            bounds=scipy_bounds,
            constraints=constraints,
            method="SLSQP",
            options={"maxiter": options["max_iter"]},
        )

    module = _fresh_ipopt_module(monkeypatch, types.SimpleNamespace(minimize_ipopt=minimize_ipopt))
    objective = BudgetedObjective(_kinked(), 2, 200, gradient_fn=_kinked().value_and_gradient)
    solver = module.Ipopt(dim=2, budget=200, rng=np.random.default_rng(0))
    with pytest.raises(BudgetExhausted):
        solver.optimize(objective)
    assert abs(objective.best_feasible_value - 0.29) < 1e-5
    assert seen[0]["hessian_approximation"] == "limited-memory" and seen[0]["max_iter"] == 100


def test_a_worker_warms_up_the_gradient_kernel_for_gradient_optimisers(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Else the first slsqp job of each worker would time the gradient kernel's compilation."""
    from mount_env.benchmark.jobs import warm_up

    calls: list[int] = []
    original = problems.Problem.value_and_gradient
    monkeypatch.setattr(
        problems.Problem,
        "value_and_gradient",
        lambda self, X: calls.append(len(X)) or original(self, X),
    )
    warm_up((), problem_names=("paper",), optimizer_names=("random",))
    assert calls == []
    warm_up((), problem_names=("paper",), optimizer_names=("random", "slsqp"))
    assert calls == [1, 64]
