"""The optimisers on functions nobody here wrote: COCO's BBOB suite (cocoex), in 10-D.

Each objective maps [-1, 1]^10 onto the problem's bounds and returns f(x) − f_opt. cocoex has no
public f_opt; its unofficial ``_best_parameter("print")`` writes x_opt to a file, and
``final_target_hit`` after evaluating there confirms that f(x_opt) is the optimum.
"""

from __future__ import annotations

import numpy as np
import pytest

import optimizers

cocoex = pytest.importorskip("cocoex")

FUNCTIONS = {1: "sphere", 2: "ellipsoid", 8: "rosenbrock", 15: "rastrigin"}
POPULATION_METHODS = ["aca", "aca-sym", "cmaes", "de"]
SEEDS = range(5)
BUDGET = 2000
DIM = 10


class BBOB:
    """A cocoex problem as a batched objective on [-1, 1]^d returning f − f_opt."""

    def __init__(self, problem, f_opt: float) -> None:
        self.problem = problem
        self.f_opt = f_opt
        self.lo = np.asarray(problem.lower_bounds)
        self.hi = np.asarray(problem.upper_bounds)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        Z = self.lo + (X + 1.0) * (self.hi - self.lo) / 2.0
        return np.array([self.problem(z) for z in Z]) - self.f_opt


@pytest.fixture(scope="module")
def bbob(tmp_path_factory):
    suite = cocoex.Suite(
        "bbob", "", f"function_indices:{','.join(map(str, FUNCTIONS))} dimensions:{DIM} "
        "instance_indices:1"
    )  # fmt: skip
    out = tmp_path_factory.mktemp("coco")
    objectives = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(out)  # _best_parameter writes its file into the working directory
        for index in range(len(suite)):
            problem = suite.get_problem(index)
            problem._best_parameter("print")
            x_opt = np.loadtxt(out / "._bbob_problem_best_parameter.txt")
            f_opt = float(problem(x_opt))
            assert problem.final_target_hit, f"x_opt of {problem.id} is not optimal"
            objectives[problem.id_function] = BBOB(problem, f_opt)
    yield objectives
    suite.free()


def _medians(objective: BBOB, name: str, budget: int = BUDGET) -> float:
    return float(
        np.median([optimizers.minimize(name, objective, DIM, budget, seed=s).best_value
                   for s in SEEDS])
    )  # fmt: skip


@pytest.fixture(scope="module")
def random_medians(bbob):
    return {fid: _medians(objective, "random") for fid, objective in bbob.items()}


def test_the_mapping_reaches_the_optimum(bbob):
    for objective in bbob.values():
        assert np.all(objective.lo == -5.0) and np.all(objective.hi == 5.0)
        assert objective(np.zeros((1, DIM)))[0] > 0.0


# make test keeps the sphere for every method; the harder functions are slow (make test-long).
@pytest.mark.parametrize("name", POPULATION_METHODS)
@pytest.mark.parametrize(
    "fid",
    [
        pytest.param(f, id=f"f{f}-{n}", marks=[pytest.mark.slow] if f != 1 else [])
        for f, n in FUNCTIONS.items()
    ],
)
def test_population_methods_beat_random_search(bbob, random_medians, fid, name):
    median = _medians(bbob[fid], name)
    assert median < random_medians[fid], (
        f"{name} on f{fid} ({FUNCTIONS[fid]}): median best {median:.4g} "
        f"vs random {random_medians[fid]:.4g} at {BUDGET} evaluations"
    )


def test_cmaes_reaches_the_sphere_optimum(bbob):
    for seed in SEEDS:
        result = optimizers.minimize("cmaes", bbob[1], DIM, 3000, seed=seed)
        assert result.best_value <= 1e-8, f"seed {seed}: f - f_opt = {result.best_value:.3g}"
