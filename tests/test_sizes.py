"""Size options are bounded: by the budget where a larger size means nothing, else refused.

A refusal is a ValueError naming the option, its value and the limit, raised before anything is
allocated (the old behaviour was a MemoryError, or minutes of swapping first).
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mount_env
import optimizers
from mount_env import PAPER_ENGINE
from mount_env.response import (
    MAX_RK45_SAMPLES,
    _check_rk45_samples,
    _rk45_samples,
    simulate_rk45,
)
from optimizers.base import MAX_POINT_NUMBERS


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum(X**2, axis=1)


@settings(max_examples=25)
@given(
    sampler=st.sampled_from(["uniform", "sobol"]),
    budget=st.integers(1, 150),
    batch_size=st.one_of(st.integers(1, 300), st.integers(10**6, 10**15)),
    seed=st.integers(0, 2**16),
)
def test_random_batches_are_bounded_by_the_budget(
    sampler: str, budget: int, batch_size: int, seed: int
) -> None:
    # Both generators draw row after row from one stream, so the points evaluated do not depend
    # on how the stream is cut into batches: one point per call is the truth.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "The balance properties of Sobol", UserWarning)
        ours = optimizers.minimize(
            "random", sphere, 3, budget, seed=seed, sampler=sampler, batch_size=batch_size
        )
        truth = optimizers.minimize(
            "random", sphere, 3, budget, seed=seed, sampler=sampler, batch_size=1
        )
    assert ours.evaluations == budget
    np.testing.assert_array_equal(ours.history, truth.history)
    np.testing.assert_array_equal(ours.best_x, truth.best_x)


def test_sobol_batches_keep_a_power_of_2() -> None:
    # a budget of 20 draws 32 Sobol' points (balanced), not 20: no balance warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = optimizers.minimize("random", sphere, 3, 20, seed=0, sampler="sobol")
    assert result.evaluations == 20


LIMIT = MAX_POINT_NUMBERS


@pytest.mark.parametrize(
    ("name", "options", "dim", "budget", "pattern"),
    [
        ("random", {"batch_size": 10**12}, 9, 10**12, r"'batch_size'=1000000000000 .*at most "),
        ("random", {"batch_size": 10**12, "sampler": "sobol"}, 9, 10**9, r"'batch_size'="),
        ("cmaes", {"popsize": 10**7}, 9, 20, r"'popsize'=10000000 .*at most the budget, 20"),
        ("cmaes", {"popsize": 21}, 9, 20, r"'popsize'=21 .*at most the budget, 20"),
        ("cmaes", {"popsize": 10**7}, 9, 10**8, r"'popsize'=10000000 .*at most 7456540 points"),
        ("aca", {"n_ants": 10**8}, 9, 20, r"'n_ants'=100000000 .*at most 7456540 points"),
        ("de", {"popsize": 10**7}, 9, 20, r"'popsize'=10000000 .*at most 7456540 points"),
    ],
)
def test_sizes_that_cannot_fit_are_refused(
    name: str, options: dict, dim: int, budget: int, pattern: str
) -> None:
    with pytest.raises(ValueError, match=pattern) as caught:
        optimizers.minimize(name, sphere, dim, budget, seed=0, **options)
    assert f"{name}: option" in str(caught.value)
    assert "2**26 numbers" in str(caught.value) or "budget" in str(caught.value)


@pytest.mark.parametrize(
    ("name", "option", "rows"),
    [
        ("random", "batch_size", lambda n: n),
        ("cmaes", "popsize", lambda n: n),
        ("aca", "n_ants", lambda n: n),
        ("de", "popsize", lambda n: n * 7),
    ],
)
def test_the_size_limit_is_exact(name: str, option: str, rows) -> None:
    dim, cls = 7, optimizers.get(name)
    largest = LIMIT // dim if name != "de" else LIMIT // dim // dim
    budget = 10 * LIMIT  # the budget does not bound these
    cls.resolve_options({option: largest}, dim=dim, budget=budget)  # accepted, not allocated
    assert rows(largest) * dim <= LIMIT < rows(largest + 1) * dim
    with pytest.raises(ValueError, match=rf"'{option}'={largest + 1} "):
        cls.resolve_options({option: largest + 1}, dim=dim, budget=budget)


def test_cmaes_popsize_up_to_the_budget_runs() -> None:
    result = optimizers.minimize("cmaes", sphere, 3, 12, seed=0, popsize=12)
    assert result.evaluations == 12 and result.extra["popsizes"][0] == 12


DESIGN = mount_env.PAPER_DESIGNS["paper-run-1"]


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"samples_per_period": 10**12}, r"samples_per_period .*\[2, 4194304\].*1000000000000"),
        ({"samples_per_period": 10**400}, r"samples_per_period .*\[2, 4194304\]"),
        ({"duration_s": 1e9}, r"duration_s=1000000000\.0 with samples_per_period=256 .*4194304"),
        ({"duration_s": 1e308}, r"duration_s=1e\+308 .*inf samples"),
    ],
)
def test_simulate_rk45_refuses_samples_that_cannot_fit(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        simulate_rk45(DESIGN, **kwargs)


@given(samples_per_period=st.integers(2, MAX_RK45_SAMPLES), slack=st.floats(0.0, 3.0))
def test_simulate_rk45_sample_limit_is_exact(samples_per_period: int, slack: float) -> None:
    period = PAPER_ENGINE.period_s
    duration = (MAX_RK45_SAMPLES - 1 - slack) / samples_per_period * period
    args = (duration, samples_per_period, period)
    n = _rk45_samples(*args)
    if n <= MAX_RK45_SAMPLES:
        _check_rk45_samples(*args)
    else:
        with pytest.raises(ValueError, match=re.escape(f"at most {MAX_RK45_SAMPLES}")):
            _check_rk45_samples(*args)


def test_simulate_rk45_with_t_eval_is_not_bounded_by_samples_per_period() -> None:
    # t_eval says where to sample: the default sampling's limit does not apply
    t = np.linspace(0.0, 0.01, 5)
    result = simulate_rk45(DESIGN, duration_s=0.01, t_eval=t, samples_per_period=10**12)
    np.testing.assert_array_equal(result.t_s, t)
