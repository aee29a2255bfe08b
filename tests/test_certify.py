"""The KKT certificate of the epigraph form, on minimax problems whose optima and multipliers
are known in closed form."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mount_env.problems.certify import CERTIFIED_RESIDUAL, kkt_residual

NO_C = (np.zeros(0), np.zeros((0, 2)))


def _two_bowls(x):
    """max((x0 − 0.3)² + x1², (x0 + 0.3)² + x1²): the minimax optimum is 0 with μ = (½, ½)."""
    pieces = np.array([(x[0] - 0.3) ** 2 + x[1] ** 2, (x[0] + 0.3) ** 2 + x[1] ** 2])
    jac = np.array([[2 * (x[0] - 0.3), 2 * x[1]], [2 * (x[0] + 0.3), 2 * x[1]]])
    return pieces, jac


def test_the_minimax_optimum_of_two_bowls_is_certified_with_equal_multipliers():
    x = np.zeros(2)
    report = kkt_residual(x, *_two_bowls(x), *NO_C)
    assert report.residual < 1e-12 and report.certified
    assert report.active_pieces == (0, 1)
    np.testing.assert_allclose(report.piece_multipliers, [0.5, 0.5], atol=1e-12)


def test_a_point_beside_it_is_not():
    x = np.array([0.1, 0.0])
    report = kkt_residual(x, *_two_bowls(x), *NO_C)
    # one active piece with gradient g: min_μ≥0 ‖(μ g/‖g‖, μ − 1)‖ = 1/√2 at μ = ½
    assert report.residual == pytest.approx(2**-0.5, rel=1e-12)
    assert report.active_pieces == (1,) and not report.certified


def test_an_active_constraint_carries_its_multiplier():
    # min (x0 − 1)² + (x1 − 1)² subject to x0 + x1 − 1 ≤ 0: optimum (½, ½), λ = 1
    x = np.array([0.5, 0.5])
    pieces = np.array([(x[0] - 1) ** 2 + (x[1] - 1) ** 2])
    jac = np.array([[2 * (x[0] - 1), 2 * (x[1] - 1)]])
    report = kkt_residual(x, pieces, jac, np.array([x.sum() - 1.0]), np.array([[1.0, 1.0]]))
    assert report.residual < 1e-12 and report.certified
    assert report.active_constraints == (0,)
    assert report.constraint_multipliers[0] == pytest.approx(1.0, rel=1e-12)


def test_an_active_bound_closes_the_conditions():
    # min (x0 − 2)² + x1² on the box: optimum at x0 = 1, held by the bound x0 ≤ 1
    x = np.array([1.0, 0.0])
    pieces, jac = np.array([1.0]), np.array([[-2.0, 0.0]])
    report = kkt_residual(x, pieces, jac, *NO_C)
    assert report.active_bounds == (0,) and report.residual < 1e-12
    inside = kkt_residual(np.array([0.9, 0.0]), np.array([1.21]), np.array([[-2.2, 0.0]]), *NO_C)
    assert inside.residual == pytest.approx(2**-0.5, rel=1e-12)  # no bound to hold it


def test_a_round_off_violation_or_an_undefined_derivative_is_not_certified():
    x = np.array([0.5, 0.5])
    pieces, jac = np.array([0.5]), np.array([[-1.0, -1.0]])
    violated = kkt_residual(x, pieces, jac, np.array([1e-12]), np.array([[1.0, 1.0]]))
    assert violated.residual < 1e-12 and not violated.feasible and not violated.certified
    undefined = kkt_residual(x, pieces, jac, np.array([0.0]), np.array([[np.nan, 1.0]]))
    assert np.isnan(undefined.residual) and not undefined.certified


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 6), dim=st.integers(1, 8))
def test_constructed_kkt_points_are_found_and_a_common_slope_breaks_them(seed, n, dim):
    rng = np.random.default_rng(seed)
    mu = rng.dirichlet(np.ones(n))
    grads = rng.standard_normal((n, dim))
    grads -= (mu @ grads) / mu.sum()  # now Σ μ_k ∇p_k = 0
    x = rng.uniform(-0.5, 0.5, dim)
    pieces = np.full(n, 3.0)
    report = kkt_residual(x, pieces, grads, np.zeros(0), np.zeros((0, dim)))
    assert report.residual < 1e-9
    slope = rng.standard_normal(dim)
    # longer than every gradient: then each tilted gradient, and so every convex combination,
    # has a positive component along the slope and none can vanish
    slope *= 2.0 * np.linalg.norm(grads, axis=1).max() / np.linalg.norm(slope)
    tilted = kkt_residual(x, pieces, grads + slope, np.zeros(0), np.zeros((0, dim)))
    assert tilted.residual > CERTIFIED_RESIDUAL  # every piece now descends along −slope


def test_polish_reaches_a_near_kkt_optimum_of_the_paper_problem():
    from mount_env import problems
    from mount_env.problems.certify import certify, polish

    problem = problems.get("paper")
    start = problem.space.to_normalized(np.array(problem.best_known.design))
    polished = polish(problem, start)
    assert polished.feasible and polished.value <= problem.best_known.value * (1 + 1e-12)
    report = certify(problem, np.array(polished.design))
    # near a KKT point: the stored best known is itself a polished end (residual ~1e-3, at a
    # near-tie of two peak instants, which the epigraph form cannot resolve exactly)
    assert report.feasible and report.residual < 1e-2, report
    # from elsewhere the polish descends: a random start ends far lower and still feasible
    rng = np.random.default_rng(5)
    x = rng.uniform(-0.5, 0.5, problem.dim)
    before = float(problem.evaluate(problem.space.to_physical(x)).value[0])
    after = polish(problem, x, rounds=5)
    assert after.feasible and after.value < 0.9 * before
    assert polish(problem, x, rounds=5) == after  # deterministic


def test_distinct_optima_groups_values_within_the_tolerance():
    from mount_env.problems.certify import distinct_optima

    assert distinct_optima([1.0, 1.00001, 1.2, 1.20001, 1.5]) == 3
    assert distinct_optima([]) == 0
