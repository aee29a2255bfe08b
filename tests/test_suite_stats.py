"""Suite-level aggregation: runtime ECDF, data profile and Friedman ranking against values
computed by hand, closed forms and published tables."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mount_env.benchmark.stats import target_ladder
from mount_env.benchmark.suite_stats import (
    Ranking,
    data_profile,
    nemenyi_critical_difference,
    plot_data_profile,
    plot_runtime_ecdf,
    rank_optimizers,
    ranking_table,
    runtime_ecdf,
    suite_targets,
)


def rec(optimizer: str, problem: str, seed: int, trace: list[list[float]] | None) -> dict:
    """A minimal record; ``trace=None`` is a run that found no feasible design."""
    feasible = trace is not None
    return {
        "optimizer": optimizer,
        "problem": problem,
        "seed": seed,
        "budget": 100,
        "feasible_found": feasible,
        "best_value": trace[-1][1] if feasible else None,
        "trace": trace or [],
        "evaluations": trace[-1][0] if feasible else 100,
    }


# Problem A (dim 2) and B (dim 4); optimisers x and y, two runs each.
STORE = [
    rec("x", "A", 0, [[1, 12], [3, 8], [6, 4], [10, 1.5]]),
    rec("x", "A", 1, [[2, 9], [20, 3]]),
    rec("x", "B", 0, [[1, 120], [4, 60], [8, 40]]),
    rec("x", "B", 1, None),
    rec("y", "A", 0, [[5, 1.0]]),
    rec("y", "A", 1, [[1, 50], [50, 4.0]]),
    rec("y", "B", 0, [[2, 30]]),
    rec("y", "B", 1, [[1, 200], [7, 99]]),
]
TARGETS = {"A": np.array([10.0, 5.0, 2.0]), "B": np.array([100.0, 50.0])}
DIMS = {"A": 2, "B": 4}


# --- targets -------------------------------------------------------------------------------


def test_suite_targets_ends_spacing_and_agreement_with_target_ladder():
    t = suite_targets(100.0, 2.0)
    assert t.shape == (31,)
    assert t[0] == 100.0 and t[-1] == 2.0 * 1.01
    assert np.all(np.diff(t) < 0)
    ratios = np.diff(np.log(t - 2.0))
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-9)
    np.testing.assert_allclose(t, target_ladder(2.0, 100.0, 31), rtol=1e-12)
    wide = suite_targets(10.0, 1.0, n=3, margin=0.09)
    np.testing.assert_allclose(wide, [10.0, 1.9, 1.09], rtol=1e-12)  # precision 9, 0.9, 0.09


@pytest.mark.parametrize(
    ("args", "word"),
    [
        ((2.02, 2.0), "random_median"),
        ((1.0, 2.0), "random_median"),
        ((10.0, 0.0), "best_known"),
        ((10.0, -1.0), "best_known"),
        ((10.0, 1.0, 1), "n"),
        ((10.0, 1.0, 2.5), "n"),
        ((10.0, 1.0, 5, 0.0), "margin"),
        ((float("nan"), 1.0), "random_median"),
    ],
)
def test_suite_targets_bad_input(args, word):
    with pytest.raises(ValueError, match=word):
        suite_targets(*args)


# --- runtime ECDF ----------------------------------------------------------------------------


def test_runtime_ecdf_hand_computed():
    # first hits (evals): x = A 3,6,10 | 2,20,- ; B 4,8 | -,-   (10 triples, pooled)
    #                     y = A 5,5,5 | 50,50,- ; B 2,2 | 7,-
    budgets = np.array([1, 2, 4, 10, 100])
    curves = runtime_ecdf(STORE, TARGETS, budgets)
    assert list(curves) == ["x", "y"]
    np.testing.assert_array_equal(curves["x"], np.array([0, 1, 3, 6, 7]) / 10)
    np.testing.assert_array_equal(curves["y"], np.array([0, 2, 2, 6, 8]) / 10)


def test_runtime_ecdf_per_dimension_hand_computed():
    # budgets per dim 0.5, 1, 2.5 -> A gets 1, 2, 5 evaluations, B gets 2, 4, 10
    budgets = np.array([0.5, 1.0, 2.5])
    curves = runtime_ecdf(STORE, TARGETS, budgets, dims=DIMS)
    np.testing.assert_array_equal(curves["x"], np.array([0, 2, 4]) / 10)
    np.testing.assert_array_equal(curves["y"], np.array([2, 2, 6]) / 10)


def test_runtime_ecdf_keeps_budget_shape_and_pools_triples():
    grid = np.array([[1.0, 10.0], [100.0, 1000.0]])
    assert runtime_ecdf(STORE, TARGETS, grid)["x"].shape == (2, 2)
    # doubling B's targets makes B weigh more: x reaches 2 of B's 4 triples at 10 evaluations
    more = {"A": TARGETS["A"], "B": np.repeat(TARGETS["B"], 2)}
    assert runtime_ecdf(STORE, more, np.array([10]))["x"][0] == (4 + 4) / 14


def test_infeasible_run_reaches_nothing():
    only = [rec("z", "A", 0, None)]
    assert runtime_ecdf(only, TARGETS, np.array([1e9]))["z"][0] == 0.0


def test_runtime_ecdf_bad_input():
    with pytest.raises(ValueError, match=r"targets.*'B'"):
        runtime_ecdf(STORE, {"A": TARGETS["A"]}, np.array([1]))
    with pytest.raises(ValueError, match=r"dims.*'B'"):
        runtime_ecdf(STORE, TARGETS, np.array([1]), dims={"A": 2})
    with pytest.raises(ValueError, match="dims must be positive"):
        runtime_ecdf(STORE, TARGETS, np.array([1]), dims={"A": 2, "B": 0})
    with pytest.raises(ValueError, match="budgets"):
        runtime_ecdf(STORE, TARGETS, np.array([1, -1]))
    with pytest.raises(ValueError, match="budgets"):
        runtime_ecdf(STORE, TARGETS, np.array([np.nan]))
    with pytest.raises(ValueError, match=r"targets\['A'\]"):
        runtime_ecdf(STORE, {"A": np.array([]), "B": TARGETS["B"]}, np.array([1]))


@st.composite
def stores(draw):
    records = []
    for i in range(draw(st.integers(1, 6))):
        problem = draw(st.sampled_from(["p", "q"]))
        if draw(st.booleans()) and i:
            records.append(rec(draw(st.sampled_from("ab")), problem, i, None))
            continue
        steps = draw(st.lists(st.integers(1, 9), min_size=1, max_size=5))
        drops = draw(st.lists(st.floats(0, 5), min_size=len(steps), max_size=len(steps)))
        counts = np.cumsum(steps)
        values = 20.0 - np.cumsum(drops)
        trace = [[int(c), float(v)] for c, v in zip(counts, values, strict=True)]
        records.append(rec(draw(st.sampled_from("ab")), problem, i, trace))
    return records


def brute_force_ecdf(records, targets, budgets):
    """Best so far after b evaluations = value of the last trace point with count <= b."""
    out = {}
    for label in dict.fromkeys(r["optimizer"] for r in records):
        total = 0
        rows = np.zeros(len(budgets))
        for r in (r for r in records if r["optimizer"] == label):
            for t in targets[r["problem"]]:
                total += 1
                for j, b in enumerate(budgets):
                    done = [v for c, v in r["trace"] if c <= b]
                    rows[j] += bool(done) and done[-1] <= t
        out[label] = rows / total
    return out


@given(
    stores(),
    st.lists(st.floats(-5, 25), min_size=1, max_size=4),
    st.lists(st.integers(0, 60), min_size=1, max_size=6),
)
def test_runtime_ecdf_property(records, ladder, budgets):
    targets = {"p": np.array(ladder), "q": np.array(ladder[::-1]) - 1.0}
    grid = np.sort(np.array(budgets, dtype=float))
    curves = runtime_ecdf(records, targets, grid)
    expected = brute_force_ecdf(records, targets, grid)
    for label, curve in curves.items():
        assert np.all((curve >= 0) & (curve <= 1))
        assert np.all(np.diff(curve) >= 0)
        np.testing.assert_allclose(curve, expected[label], rtol=0, atol=1e-12)


# --- data profile ----------------------------------------------------------------------------

BEST = {"A": 1.0, "B": 20.0}
MEDIAN = {"A": 11.0, "B": 220.0}


def test_data_profile_hand_computed():
    # tau = 0.25: A solved when f <= 11 - 0.75*10 = 3.5, B when f <= 220 - 0.75*200 = 70
    # solved at: x = A 10, 20; B 4, never.  y = A 5, never; B 2, never
    # alpha*(dim+1) evaluations: A 3*alpha, B 5*alpha
    alphas = np.array([0.5, 1, 2, 5, 10])
    curves = data_profile(STORE, BEST, MEDIAN, DIMS, alphas, tau=0.25)
    np.testing.assert_array_equal(curves["x"], np.array([0, 1, 1, 2, 3]) / 4)
    np.testing.assert_array_equal(curves["y"], np.array([1, 1, 2, 2, 2]) / 4)


def test_data_profile_tolerance_matters():
    # with tau = 0.01 A needs f <= 1.1 (only y seed 0 at 5) and B f <= 22 (nobody)
    curves = data_profile(STORE, BEST, MEDIAN, DIMS, np.array([100.0]))
    assert curves["x"][0] == 0.0
    assert curves["y"][0] == 0.25


def test_data_profile_bad_input():
    alphas = np.array([1.0])
    with pytest.raises(ValueError, match=r"best_known.*'B'"):
        data_profile(STORE, {"A": 1.0}, MEDIAN, DIMS, alphas)
    with pytest.raises(ValueError, match=r"random_median.*'A'"):
        data_profile(STORE, BEST, {"B": 220.0}, DIMS, alphas)
    with pytest.raises(ValueError, match=r"dims.*'A'"):
        data_profile(STORE, BEST, MEDIAN, {"B": 4}, alphas)
    with pytest.raises(ValueError, match=r"random_median\['A'\]"):
        data_profile(STORE, BEST, {"A": 1.0, "B": 220.0}, DIMS, alphas)
    for tau in (0.0, 1.0, float("nan")):
        with pytest.raises(ValueError, match="tau"):
            data_profile(STORE, BEST, MEDIAN, DIMS, alphas, tau=tau)
    with pytest.raises(ValueError, match="alphas"):
        data_profile(STORE, BEST, MEDIAN, DIMS, np.array([-1.0]))


@given(stores(), st.lists(st.floats(0, 30), min_size=1, max_size=6), st.floats(0.01, 0.99))
def test_data_profile_monotone(records, alphas, tau):
    grid = np.sort(np.array(alphas))
    curves = data_profile(
        records, {"p": 1.0, "q": 2.0}, {"p": 15.0, "q": 18.0}, {"p": 1, "q": 3}, grid, tau=tau
    )
    for curve in curves.values():
        assert np.all((curve >= 0) & (curve <= 1)) and np.all(np.diff(curve) >= 0)


# --- ranking ---------------------------------------------------------------------------------


def finals_store(table: dict[str, list[float | None]]) -> list[dict]:
    """One run per (optimizer, problem) with the given best value (None: infeasible)."""
    out = []
    for name, values in table.items():
        for i, v in enumerate(values):
            out.append(rec(name, f"P{i}", 0, None if v is None else [[1, v]]))
    return out


def test_dominant_optimizer_first_with_closed_form_friedman():
    # strict order best < mid < worst on 6 problems: rank sums 6, 12, 18, so
    # chi2 = 12/(N k (k+1)) * sum R^2 - 3 N (k+1) = 12/72 * 504 - 72 = 12, p = exp(-12/2) (df 2)
    table = {
        "worst": [9.0, 8, 7, 9, 9, 5],
        "best": [1.0, 2, 1, 0.5, 3, 1],
        "mid": [5.0, 3, 4, 2, 4, 2],
    }
    ranking = rank_optimizers(finals_store(table))
    assert ranking.optimizers == ("best", "mid", "worst")
    assert ranking.mean_rank == (1.0, 2.0, 3.0)
    assert ranking.ranks.shape == (6, 3)
    assert ranking.problems == tuple(f"P{i}" for i in range(6))
    assert ranking.friedman_statistic == pytest.approx(12.0, rel=1e-12)
    assert ranking.friedman_p == pytest.approx(math.exp(-6), rel=1e-9)
    assert ranking.friedman_p < 0.01
    assert ranking.left_out == ()


def test_dominant_optimizer_first_when_others_alternate():
    table = {"a": [3.0, 2, 3, 2], "b": [2.0, 3, 2, 3], "top": [1.0, 1, 1, 1]}
    ranking = rank_optimizers(finals_store(table))
    assert ranking.optimizers[0] == "top" and ranking.mean_rank[0] == 1.0
    assert ranking.mean_rank[1:] == (2.5, 2.5)
    assert ranking.optimizers[1:] == ("a", "b")  # ties keep first appearance


def test_ties_and_infeasible_give_average_ranks():
    table = {"a": [1.0, None], "b": [1.0, None], "c": [2.0, 5.0]}
    ranking = rank_optimizers(finals_store(table))
    by_name = dict(zip(ranking.optimizers, ranking.ranks.T, strict=True))
    np.testing.assert_array_equal(by_name["a"], [1.5, 2.5])
    np.testing.assert_array_equal(by_name["b"], [1.5, 2.5])
    np.testing.assert_array_equal(by_name["c"], [3.0, 1.0])


def test_score_is_median_over_runs():
    # x: A runs 1.5, 3 -> 2.25 (beats y's 2.5); B runs 40, infeasible -> inf (loses to 64.5)
    ranking = rank_optimizers(STORE)
    assert ranking.optimizers == ("x", "y")  # mean ranks tie at 1.5
    np.testing.assert_array_equal(ranking.ranks, [[1.0, 2.0], [2.0, 1.0]])
    assert ranking.friedman_statistic is None and ranking.friedman_p is None
    assert ranking.critical_difference == pytest.approx(1.960 * math.sqrt(2 * 3 / 12), abs=1e-3)


def test_optimizer_missing_a_problem_is_left_out():
    records = [*STORE, rec("z", "A", 0, [[1, 0.1]])]
    ranking = rank_optimizers(records)
    assert "z" not in ranking.optimizers
    assert ranking.left_out == (("z", "B"),)
    assert "z on B" in ranking_table(ranking)


def test_full_tie_has_no_friedman():
    ranking = rank_optimizers(finals_store({"a": [1.0, 2.0], "b": [1.0, 2.0], "c": [1.0, 2.0]}))
    assert ranking.friedman_statistic is None
    assert ranking.mean_rank == (2.0, 2.0, 2.0)


DEMSAR_Q05 = [1.960, 2.343, 2.569, 2.728, 2.850, 2.949, 3.031, 3.102, 3.164]


@pytest.mark.parametrize(("k", "q"), list(zip(range(2, 11), DEMSAR_Q05, strict=True)))
def test_critical_difference_matches_demsar_table(k, q):
    n = 7
    cd = nemenyi_critical_difference(k, n, 0.05)
    assert cd / math.sqrt(k * (k + 1) / (6 * n)) == pytest.approx(q, abs=1e-3)


def test_ranking_carries_the_critical_difference():
    table = {"w": [9.0, 8, 7, 9, 9, 5], "b": [1.0, 2, 1, 0.5, 3, 1], "m": [5.0, 3, 4, 2, 4, 2]}
    ranking = rank_optimizers(finals_store(table), alpha=0.05)
    assert ranking.critical_difference == pytest.approx(2.343 * math.sqrt(12 / 36), abs=1e-3)
    assert isinstance(ranking, Ranking) and ranking.alpha == 0.05


def test_ranking_table_lists_ranks_and_tests():
    table = {"w": [9.0, 8, 7, 9, 9, 5], "b": [1.0, 2, 1, 0.5, 3, 1], "m": [5.0, 3, 4, 2, 4, 2]}
    text = ranking_table(rank_optimizers(finals_store(table)))
    lines = text.splitlines()
    assert lines[0] == "| optimiser | mean rank | P0 | P1 | P2 | P3 | P4 | P5 |"
    assert lines[2] == "| b | 1.00 | 1 | 1 | 1 | 1 | 1 | 1 |"
    assert lines[4].startswith("| w | 3.00 |")
    assert "Friedman χ² = 12.00 (df 2), p = 0.0025" in text
    assert "Nemenyi CD (α = 0.05) = 1.35" in text


def test_rank_optimizers_bad_input():
    with pytest.raises(ValueError, match="empty"):
        rank_optimizers([])
    for alpha in (0.0, 1.0, "0.05"):
        with pytest.raises(ValueError, match="alpha"):
            rank_optimizers(STORE, alpha=alpha)
    bad = [{**STORE[0], "best_value": float("nan")}, *STORE[1:]]
    with pytest.raises(ValueError, match="best_value=nan"):
        rank_optimizers(bad)
    with pytest.raises(ValueError, match="every problem"):
        rank_optimizers([rec("a", "A", 0, [[1, 1.0]]), rec("b", "B", 0, [[1, 1.0]])])
    with pytest.raises(ValueError, match="k must"):
        nemenyi_critical_difference(1, 5)


# --- plots -----------------------------------------------------------------------------------

PNG = b"\x89PNG\r\n\x1a\n"


def test_plots_write_png(tmp_path):
    budgets = np.array([1.0, 2, 4, 10, 100])
    ecdf = tmp_path / "ecdf.png"
    plot_runtime_ecdf(runtime_ecdf(STORE, TARGETS, budgets), budgets, ecdf, "evaluations")
    assert ecdf.read_bytes()[:8] == PNG
    alphas = np.array([0.0, 0.5, 1, 2, 5, 10])
    profile = tmp_path / "profile.png"
    curves = data_profile(STORE, BEST, MEDIAN, DIMS, alphas, tau=0.25)
    plot_data_profile(curves, alphas, str(profile), tau=0.25, title="t")
    assert profile.read_bytes()[:8] == PNG


def test_plots_bad_input(tmp_path):
    with pytest.raises(ValueError, match="shape"):
        plot_runtime_ecdf({"x": np.zeros(3)}, np.array([1.0, 2.0]), tmp_path / "a.png", "e")
    with pytest.raises(ValueError, match="> 0"):
        plot_runtime_ecdf({"x": np.zeros(2)}, np.array([0.0, 2.0]), tmp_path / "a.png", "e")
    with pytest.raises(ValueError, match="alphas"):
        plot_data_profile({"x": np.zeros(1)}, np.array([[1.0]]), tmp_path / "b.png", 0.1)
