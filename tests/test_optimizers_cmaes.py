"""cmaes without constraints is what it was before constraints existed.

Before the constrained protocol (commit ce1fc63), ``optimizers/cmaes.py`` was pycma's ask/tell
loop with IPOP restarts: a fresh strategy from a new uniform x0 whenever pycma stopped, with twice
the population. :func:`ipop_before` writes that loop out here, fed by the same seeded Generator,
and each case asserts that today's ``cmaes`` gives the same run, evaluation for evaluation.

Both sides run here, on this machine and with these versions of pycma and numpy, so the
comparison is exact: bit-identity is a property of one machine (the same seed gives the same
run), not of two. An earlier version compared against values and SHA-256 digests recorded on the
development machine; those differed in the 11th digit on another CPU, whose linear algebra
rounds differently, and pycma's eigendecomposition carries that into every later step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cma
import numpy as np
import pytest

import optimizers


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((X - 0.2) ** 2, axis=1)


def rosenbrock(X: np.ndarray) -> np.ndarray:
    Z = 1.5 * X
    return np.sum(100.0 * (Z[:, 1:] - Z[:, :-1] ** 2) ** 2 + (1.0 - Z[:, :-1]) ** 2, axis=1)


def ipop_before(
    fn: Callable[[np.ndarray], np.ndarray],
    dim: int,
    budget: int,
    seed: int,
    *,
    x0: str = "random",
    popsize: int | None = None,
    restarts: bool = True,
) -> tuple[np.ndarray, int, list[int]]:
    """The pre-constraint cmaes (ce1fc63) as one loop: its values, restarts and populations.

    The runner evaluates only the rows that fit in the budget and then stops, so the last batch
    is cut and never told; the same happens here.
    """
    rng = np.random.default_rng(seed)

    def start(pop: int | None) -> cma.CMAEvolutionStrategy:
        mean = rng.uniform(-1.0, 1.0, dim) if x0 == "random" else np.zeros(dim)
        opts: dict[str, Any] = {"bounds": [-1.0, 1.0], "seed": np.nan, "verbose": -9,
                                "verb_disp": 0, "verb_log": 0,
                                "randn": lambda *shape: rng.standard_normal(shape)}  # fmt: skip
        if pop is not None:
            opts["popsize"] = pop
        if dim == 1:
            opts["maxstd"] = np.inf  # the same pycma 4.x 1-D work-around as then
        return cma.CMAEvolutionStrategy(mean, 0.3, opts)

    es = start(popsize)
    popsizes = [int(es.popsize)]
    values: list[float] = []
    n_restarts = 0
    while True:
        if es.stop():
            if not restarts:
                break
            n_restarts += 1
            es = start(round(popsizes[-1] * 2.0))
            popsizes.append(int(es.popsize))
        asked = es.ask()
        room = budget - len(values)
        values.extend(fn(np.array(asked[:room])).tolist())
        if len(values) >= budget:
            break
        es.tell(asked, values[-len(asked) :])
    return np.array(values), n_restarts, popsizes


# (objective, dim, budget, seed, options): the cases the recorded values once covered (restarts
# in sphere 2-D and 1-D, a fixed population from the centre, no restarts), and a run that stops
# before its budget because restarts are off.
CASES = [
    (sphere, 3, 300, 0, {}),
    (sphere, 2, 3000, 1, {}),
    (rosenbrock, 5, 1500, 2, {"x0": "zero", "popsize": 6}),
    (sphere, 1, 400, 3, {}),
    (rosenbrock, 4, 800, 4, {"restarts": False}),
    (sphere, 2, 3000, 5, {"restarts": False}),
]


@pytest.mark.parametrize(
    ("fn", "dim", "budget", "seed", "options"),
    CASES,
    ids=[f"{c[0].__name__}-{c[1]}d-{c[2]}-seed{c[3]}" for c in CASES],
)
def test_unconstrained_cmaes_is_the_run_before_constraints(fn, dim, budget, seed, options):
    values, restarts, popsizes = ipop_before(fn, dim, budget, seed, **options)
    result = optimizers.minimize("cmaes", fn, dim, budget, seed=seed, **options)
    assert result.evaluations == values.size
    assert np.array_equal(result.history[:, 1], values)
    assert result.best_value == values.min()
    assert np.array_equal(fn(result.best_x[None, :]), [values.min()])
    assert result.extra["restarts"] == restarts
    assert result.extra["popsizes"] == popsizes
    assert "al_lam" not in result.extra  # the augmented Lagrangian was never built
    assert result.n_constraints == 0 and result.feasible.all() and result.feasible_found
    assert result.best_feasible_value == result.best_value
    assert np.array_equal(result.best_feasible_x, result.best_x)


def test_the_cases_exercise_restarts_and_an_early_stop():
    """The cases above would prove little if none restarted or none stopped before its budget."""
    restarted = stopped = False
    for fn, dim, budget, seed, options in CASES:
        values, restarts, _ = ipop_before(fn, dim, budget, seed, **options)
        restarted |= restarts > 0
        stopped |= values.size < budget
    assert restarted and stopped


def test_unconstrained_cmaes_equals_pycma_driven_directly():
    """The same seed through pycma's own ask/tell loop, written out here, gives the same run."""
    dim, budget, seed = 4, 700, 11
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-1.0, 1.0, dim)
    opts = {"bounds": [-1.0, 1.0], "seed": np.nan, "verbose": -9, "verb_disp": 0, "verb_log": 0,
            "randn": lambda *shape: rng.standard_normal(shape)}  # fmt: skip
    es = cma.CMAEvolutionStrategy(x0, 0.3, opts)
    values: list[float] = []
    while len(values) < budget and not es.stop():
        asked = es.ask()
        f = rosenbrock(np.array(asked))
        values.extend(f.tolist())
        es.tell(asked, [float(v) for v in f])
    reference = np.array(values[:budget])

    result = optimizers.minimize("cmaes", rosenbrock, dim, budget, seed=seed, restarts=False)
    assert result.evaluations == reference.size  # pycma did not stop early at this budget
    assert np.array_equal(result.history[:, 1], reference)
    assert result.best_value == reference.min()
