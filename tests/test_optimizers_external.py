"""The optimisers users would pick instead: nevergrad's NGOpt, optuna's TPE and CMA-ES, and
cmaes's two restart strategies checked against pycma's own ``cma.fmin2``.

The external plugins are registered through this distribution's entry points, so they are tested
as a third party's plugin is: through ``optimizers.registry.get``, ``minimize`` and ``run``. The
independent truths are the libraries driven directly (a plain optuna or nevergrad loop, pycma's
``fmin2``) and COCO's BBOB sphere.
"""

from __future__ import annotations

import importlib.metadata
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any
from unittest import mock

import cma
import gymnasium as gym
import numpy as np
import pytest

import mount_env  # noqa: F401  (registers the environments)
import optimizers
from mount_env import problems
from optimizers import registry
from optimizers.registry import MissingDependencyError, OptionalDependencyMissing, requires

ROOT = Path(__file__).resolve().parents[1]
EXTERNAL = {
    "ngopt": "optimizers.external.nevergrad_ngopt:NGOpt",
    "optuna-tpe": "optimizers.external.optuna_samplers:OptunaTPE",
    "optuna-cmaes": "optimizers.external.optuna_samplers:OptunaCMAES",
}
LIBRARY = {"ngopt": "nevergrad", "optuna-tpe": "optuna", "optuna-cmaes": "optuna"}
INSTALL = "pip install 'mount-env[extra-optimizers]'"

# nevergrad and the libraries it drives chat (scipy's COBYLA on its tolerance): not our concern
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def needs(name: str) -> None:
    pytest.importorskip(LIBRARY[name])
    if name == "optuna-cmaes":
        pytest.importorskip("cmaes")


@pytest.fixture(scope="module")
def paper() -> problems.Problem:
    return problems.get("paper")


class Counting:
    """The objective, counting the rows of every call."""

    def __init__(self, fn: Any) -> None:
        self.fn, self.calls = fn, []

    def __call__(self, X: np.ndarray) -> Any:
        self.calls.append(len(X))
        return self.fn(X)


def global_state() -> tuple[np.ndarray, int]:
    state = np.random.get_state()  # noqa: NPY002  (checking it is left alone is the point)
    return state[1].copy(), state[2]


# --- registration ---------------------------------------------------------------------------


def test_the_plugins_are_entry_points_with_an_extra():
    pyproject = (ROOT / "pyproject.toml").read_text()
    group = pyproject.split(f'[project.entry-points."{registry.ENTRY_POINT_GROUP}"]', 1)[1]
    for name, target in EXTERNAL.items():
        assert f'{name} = "{target}"' in group.split("\n[", 1)[0]
    assert 'extra-optimizers = ["nevergrad>=1.0", "optuna>=3.5", "cmaes>=0.10"]' in pyproject
    installed = {ep.name: ep.value for ep in registry._entry_points()}
    assert {k: installed.get(k) for k in EXTERNAL} == EXTERNAL  # the editable install has them
    assert '-e ".[dev,extra-optimizers]"' in (ROOT / "Makefile").read_text()


@pytest.mark.parametrize("name", list(EXTERNAL))
def test_listed_with_kind_options_and_the_wrapped_library_version(name):
    needs(name)
    info = optimizers.available()[name]
    assert info.status == "ok" and not info.handles_constraints
    assert info.kind == {"ngopt": "sequential", "optuna-tpe": "sequential"}.get(name, "population")
    cls = registry.get(name)
    assert cls.__module__ == EXTERNAL[name].split(":")[0] and cls.name == name
    distribution, version = registry.provider(name)
    library = LIBRARY[name]
    assert distribution == "mount-env"
    assert f"+{library}-{importlib.metadata.version(library)}" in version


# --- the runs: budget, batches, seed ---------------------------------------------------------

# (name, options, expected batch sizes for a budget of 61 on the 22-variable paper problem)
RUNS = [
    ("ngopt", {}, [1] * 61),
    ("ngopt", {"num_workers": 8}, [8] * 7 + [5]),
    ("optuna-tpe", {}, [1] * 61),
    ("optuna-tpe", {"batch_size": 4}, [4] * 15 + [1]),
    # one start-up trial, a generation of 4 + 3 ln 22 = 13, then each generation's first alone
    ("optuna-cmaes", {}, [1, 13, 1, 12, 1, 12, 1, 12, 1, 7]),
]


@pytest.mark.parametrize(("name", "options", "batches"), RUNS, ids=[str(r[:2]) for r in RUNS])
def test_the_budget_is_honoured_in_batches_and_the_seed_fixes_the_run(
    paper, name, options, batches
):
    needs(name)
    counting = Counting(paper)
    before = global_state()
    first = optimizers.minimize(name, counting, paper.dim, 61, seed=7, **options)
    assert counting.calls == batches  # never more than the budget, and never a cut batch
    assert first.evaluations == len(first.history) == sum(counting.calls) == 61
    after = global_state()
    assert np.array_equal(before[0], after[0]) and before[1] == after[1]
    np.random.seed(12345)  # noqa: NPY002  (the run must not depend on numpy's global state)
    again = optimizers.minimize(name, paper, paper.dim, 61, seed=7, **options)
    assert np.array_equal(first.history, again.history) and first.best_value == again.best_value
    assert np.array_equal(first.best_x, again.best_x)
    other = optimizers.minimize(name, paper, paper.dim, 61, seed=8, **options)
    assert not np.array_equal(first.history, other.history)
    assert first.options == {**registry.get(name).resolve_options({}, paper.dim, 61), **options}
    assert first.best_value == pytest.approx(float(paper(first.best_x[None])[0]), rel=1e-12)


@pytest.mark.parametrize("name", list(EXTERNAL))
def test_they_run_on_the_paper_environment(name):
    needs(name)
    env = gym.make("mount_env/EngineMount-v0")
    try:
        result = optimizers.run(name, env, budget=30, seed=0)
    finally:
        env.close()
    assert result.evaluations == 30 and result.best_design.shape == (22,)
    assert np.isfinite(result.best_value)


def test_ngopt_from_the_centre_at_a_small_budget_is_cobyla_and_seed_independent(paper):
    """NGOpt's own choice, not a seeding bug: Cobyla is deterministic and starts at the init."""
    needs("ngopt")
    runs = [optimizers.minimize("ngopt", paper, paper.dim, 40, s, init="centre") for s in (0, 1)]
    assert [r.extra["ngopt_choice"] for r in runs] == ["Cobyla", "Cobyla"]
    assert runs[0].extra["nevergrad_seed"] != runs[1].extra["nevergrad_seed"]
    assert np.array_equal(runs[0].history, runs[1].history)
    assert np.array_equal(runs[0].history[0, 1:2], paper(np.zeros((1, 22))))  # the centre first


def test_ngopt_equals_nevergrad_driven_directly(paper):
    needs("ngopt")
    import nevergrad as ng

    result = optimizers.minimize("ngopt", paper, paper.dim, 50, seed=3, init="centre")
    parametrization = ng.p.Array(init=np.zeros(22), mutable_sigma=False)
    parametrization.set_mutation(sigma=1.0 / 3.0)
    parametrization.random_state = np.random.RandomState(result.extra["nevergrad_seed"])
    parametrization.set_bounds(-1.0, 1.0)
    direct = ng.optimizers.NGOpt(parametrization=parametrization, budget=50, num_workers=1)
    values = []
    for _ in range(50):
        candidate = direct.ask()
        values.append(float(paper(candidate.value[None])[0]))
        direct.tell(candidate, values[-1])
    assert np.array_equal(result.history[:, 1], values)


@pytest.mark.parametrize(("name", "options"), [("optuna-tpe", {}), ("optuna-cmaes", {})])
def test_optuna_plugins_equal_a_sequential_optuna_loop(paper, name, options):
    """Batched asks (a generation at a time for CMA-ES) give the sequential loop's run."""
    needs(name)
    import optuna

    result = optimizers.minimize(name, paper, paper.dim, 45, seed=5, **options)
    seed = result.extra["optuna_seed"]
    sampler = (
        optuna.samplers.TPESampler(seed=seed)
        if name == "optuna-tpe"
        else optuna.samplers.CmaEsSampler(seed=seed, popsize=13)
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        study = optuna.create_study(sampler=sampler)
        space = {f"x{i:02d}": optuna.distributions.FloatDistribution(-1.0, 1.0) for i in range(22)}
        values = []
        for _ in range(45):
            trial = study.ask(space)
            x = np.array([trial.params[f"x{i:02d}"] for i in range(22)])
            values.append(float(paper(x[None])[0]))
            study.tell(trial, values[-1])
    finally:
        optuna.logging.set_verbosity(optuna.logging.INFO)
    assert np.array_equal(result.history[:, 1], values)


def test_optuna_is_quiet_during_a_run_and_its_verbosity_is_restored(paper, capfd):
    needs("optuna-tpe")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.INFO)
    capfd.readouterr()
    optimizers.minimize("optuna-tpe", paper, paper.dim, 12, seed=0)
    err = capfd.readouterr().err
    assert "A new study created" not in err and "Trial" not in err  # optuna's INFO lines
    assert optuna.logging.get_verbosity() == optuna.logging.INFO


def test_nevergrads_own_global_draws_are_seeded_and_leave_the_caller_alone(monkeypatch):
    """Some nevergrad methods draw from numpy's global generator: here every ask does."""
    needs("ngopt")
    import nevergrad as ng

    draws: list[float] = []
    original = ng.optimizers.base.Optimizer.ask

    def ask(self):
        draws.append(float(np.random.rand()))  # noqa: NPY002  (what nevergrad's methods do)
        return original(self)

    monkeypatch.setattr(ng.optimizers.base.Optimizer, "ask", ask)
    runs = []
    for global_seed, seed in ((1, 0), (2, 0), (1, 5)):
        np.random.seed(global_seed)  # noqa: NPY002
        before = global_state()
        draws.clear()
        optimizers.minimize("ngopt", lambda X: np.sum(X**2, axis=1), 3, 20, seed=seed)
        after = global_state()
        assert np.array_equal(before[0], after[0]) and before[1] == after[1]
        runs.append(list(draws))
    assert len(runs[0]) >= 20 and runs[0] == runs[1]  # whatever the caller's global state
    assert runs[0] != runs[2]  # but fixed by the run's seed


def test_no_nevergrad_worker_thread_outlives_a_run(paper):
    """Cobyla runs in a nevergrad thread waiting for its next tell; a live one blocks exit."""
    needs("ngopt")
    before = set(threading.enumerate())
    result = optimizers.minimize("ngopt", paper, paper.dim, 30, seed=0)
    assert result.extra["ngopt_choice"] == "Cobyla"  # run in a worker thread
    deadline = time.monotonic() + 5.0
    while set(threading.enumerate()) - before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not set(threading.enumerate()) - before


def _cobyla_tol0_warnings() -> list[str]:
    """SciPy's warnings for COBYLA called as nevergrad calls it (``tol=0``)."""
    from scipy.optimize import minimize

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        x0 = np.ones(2)
        minimize(lambda x: float(x @ x), x0, method="COBYLA", tol=0, options={"maxiter": 20})
    return [str(w.message) for w in caught]


def test_an_ngopt_run_emits_no_warning_and_leaves_scipys_cobyla_warning_alone(paper):
    """SciPy warns "COBYLA: Invalid RHOEND" at every Cobyla run of nevergrad (its tol=0); the
    plugin ignores exactly that warning during its runs, and only there."""
    needs("ngopt")
    rhoend = [m for m in _cobyla_tol0_warnings() if m.startswith("COBYLA: Invalid RHOEND")]
    if not rhoend:
        pytest.skip("this SciPy's COBYLA does not warn about tol=0")
    filters = list(warnings.filters)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning in nevergrad's worker thread fails the run
        result = optimizers.minimize("ngopt", paper, 22, 200, 0)
    assert result.extra["ngopt_choice"] == "Cobyla" and result.evaluations == 200
    assert warnings.filters == filters  # the caller's filters are back
    assert rhoend == [m for m in _cobyla_tol0_warnings() if m.startswith("COBYLA: Invalid")]


def test_the_meta_model_runs_under_numpy_2_4():
    """nevergrad's meta-model converts a one-element array with float(); numpy 2.4 refuses."""
    needs("ngopt")
    result = optimizers.minimize("ngopt", lambda X: np.sum((X - 0.3) ** 2, axis=1), 2, 150, 0)
    assert result.extra["ngopt_choice"] == "MetaModel"
    assert result.evaluations == 150 and result.best_value < 1e-8


@pytest.mark.parametrize(
    ("name", "options", "dim", "pattern"),
    [
        ("ngopt", {"num_workers": 0}, 3, r"ngopt: option 'num_workers'=0 .*integer >= 1"),
        ("ngopt", {"init": "middle"}, 3, r"option 'init'='middle' .*'centre', 'random'"),
        ("optuna-tpe", {"batch_size": 0}, 3, r"option 'batch_size'=0 .*integer >= 1"),
        ("optuna-tpe", {"n_startup_trials": -1}, 3, r"'n_startup_trials'=-1 .*integer >= 0"),
        ("optuna-cmaes", {"popsize": 1}, 3, r"option 'popsize'=1 .*integer >= 2 or None"),
        ("optuna-cmaes", {}, 1, r"optuna-cmaes: dim=1 is not allowed; expected dim >= 2"),
        ("ngopt", {"sigma": 1.0}, 3, r"unknown option\(s\) 'sigma'; accepted options: init"),
    ],
)
def test_bad_options_are_refused_naming_them(name, options, dim, pattern):
    needs(name)
    with pytest.raises(ValueError, match=pattern):
        optimizers.minimize(name, lambda X: np.sum(X**2, axis=1), dim, 10, seed=0, **options)


# --- without the extra ----------------------------------------------------------------------


@pytest.fixture
def fresh_registry(monkeypatch):
    """The registry as a fresh process has it: built-ins only, the real entry points unloaded."""
    builtins = {k: v for k, v in registry._REGISTRY.items() if k not in EXTERNAL}
    monkeypatch.setattr(registry, "_REGISTRY", builtins)
    monkeypatch.setattr(registry, "_LOADED_ENTRY_POINTS", set())
    monkeypatch.setattr(registry, "_BROKEN", {})
    monkeypatch.setattr(registry, "_MISSING", {})
    for module in ("optimizers.external.nevergrad_ngopt", "optimizers.external.optuna_samplers"):
        monkeypatch.delitem(sys.modules, module, raising=False)
    return registry


@pytest.mark.parametrize(
    ("absent", "gone", "kept"),
    [
        ("optuna", {"optuna-tpe", "optuna-cmaes"}, {"ngopt"}),
        ("cmaes", {"optuna-tpe", "optuna-cmaes"}, {"ngopt"}),
        ("nevergrad", {"ngopt"}, {"optuna-tpe", "optuna-cmaes"}),
    ],
)
def test_without_the_extra_they_are_absent_and_naming_one_says_what_to_install(
    fresh_registry, monkeypatch, absent, gone, kept
):
    for name in kept:
        needs(name)
    monkeypatch.setitem(sys.modules, absent, None)  # import of it fails: "not installed"
    catalogue = optimizers.available()
    assert not gone & set(catalogue) and kept <= set(catalogue.usable())
    assert not catalogue.broken() and {"cmaes", "random"} <= set(catalogue)
    for name in gone:
        pattern = rf"{name!r} is a plugin that needs the Python package {absent!r}.*{INSTALL}"
        for _ in range(2):  # every time
            with pytest.raises(MissingDependencyError, match=pattern.replace("[", r"\[")):
                optimizers.get(name)
        with pytest.raises(optimizers.PluginError, match=r"not installed"):
            optimizers.minimize(name, lambda X: np.sum(X**2, axis=1), 3, 10, seed=0)
    assert optimizers.minimize("random", lambda X: np.sum(X**2, axis=1), 3, 10, 0).evaluations == 10


def test_only_a_missing_module_counts_as_missing(tmp_path, monkeypatch):
    assert requires("json") is sys.modules["json"]
    with pytest.raises(OptionalDependencyMissing, match=r"'no_such_pkg_x' is not installed; pip"):
        requires("no_such_pkg_x")
    with pytest.raises(OptionalDependencyMissing) as info:
        requires("no_such_pkg_x.sub", install="pip install thing")
    assert info.value.module == "no_such_pkg_x.sub" and info.value.install == "pip install thing"
    # installed, but its own import fails on something else: not "missing", its own error
    (tmp_path / "half_installed_x.py").write_text("import another_absent_module_x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ModuleNotFoundError, match="another_absent_module_x") as error:
        requires("half_installed_x")
    assert not isinstance(error.value, OptionalDependencyMissing)


class FakeEntryPoint:
    def __init__(self, name: str, error: Exception) -> None:
        self.name, self.value, self.group = name, f"fake:{name}", registry.ENTRY_POINT_GROUP
        self.error = error

    def load(self) -> Any:
        raise self.error


def test_a_plugin_failing_otherwise_stays_broken(fresh_registry, monkeypatch):
    points = [
        FakeEntryPoint("wants-extra", OptionalDependencyMissing("somelib", "pip install x")),
        FakeEntryPoint("half-installed", ModuleNotFoundError("No module named 'dep'", name="dep")),
    ]
    monkeypatch.setattr(registry, "_entry_points", lambda: points)
    catalogue = optimizers.available()
    assert "wants-extra" not in catalogue
    assert catalogue["half-installed"].status.startswith("broken: ModuleNotFoundError")
    with pytest.raises(MissingDependencyError, match=r"'somelib', which is not installed.*x$"):
        optimizers.get("wants-extra")
    with pytest.raises(optimizers.PluginError, match="half-installed") as error:
        optimizers.get("half-installed")
    assert not isinstance(error.value, MissingDependencyError)
    with pytest.raises(ValueError, match=r"unknown optimiser 'nope'"):
        optimizers.get("nope")


# --- cmaes: IPOP and BIPOP, against pycma's fmin2 ------------------------------------------


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((np.asarray(X) - 0.2) ** 2, axis=1)


def rastrigin(X: np.ndarray) -> np.ndarray:
    Z = 3.0 * np.asarray(X)
    return 10.0 * Z.shape[1] + np.sum(Z**2 - 10.0 * np.cos(2.0 * np.pi * Z), axis=1)


class _Spent(Exception):
    pass


def fmin2_values(fn, dim: int, budget: int, seed: int, popsize: int, bipop: bool) -> np.ndarray:
    """pycma's fmin2 with restarts, from the same Generator as cmaes: its first ``budget`` values.

    Its BIPOP draws from numpy's global ``uniform``, here patched to draw from that Generator.
    """
    rng = np.random.default_rng(seed)
    values: list[float] = []

    def batch(X: list[np.ndarray]) -> list[float]:
        if len(values) >= budget:
            raise _Spent
        f = fn(np.array(X))
        values.extend(f.tolist())
        return [float(v) for v in f]

    opts = {"bounds": [-1.0, 1.0], "seed": np.nan, "verbose": -9, "verb_disp": 0, "verb_log": 0,
            "randn": lambda *shape: rng.standard_normal(shape), "popsize": popsize,
            "eval_final_mean": False}  # fmt: skip
    with mock.patch("numpy.random.uniform", lambda *args: rng.uniform(*args)):
        try:
            cma.fmin2(None, lambda: rng.uniform(-1.0, 1.0, dim), 0.3, opts, restarts=10**6,
                      bipop=bipop, parallel_objective=batch)  # fmt: skip
        except _Spent:
            pass
    return np.array(values[:budget])


@pytest.mark.parametrize(
    ("fn", "dim", "budget", "seed", "popsize", "bipop"),
    [
        (sphere, 5, 3000, 0, 8, False),
        (sphere, 5, 3000, 0, 8, True),
        (rastrigin, 3, 6000, 1, 6, True),
        (rastrigin, 3, 4000, 2, 6, False),
    ],
    ids=["ipop-sphere", "bipop-sphere", "bipop-rastrigin", "ipop-rastrigin"],
)
def test_cmaes_restarts_equal_pycmas_fmin2(fn, dim, budget, seed, popsize, bipop):
    result = optimizers.minimize("cmaes", fn, dim, budget, seed=seed, popsize=popsize, bipop=bipop)
    reference = fmin2_values(fn, dim, budget, seed, popsize, bipop)
    assert reference.size == result.evaluations == budget
    assert np.array_equal(result.history[:, 1], reference)
    assert result.extra["restarts"] >= 2  # the restarts were exercised
    if bipop:
        regimes = result.extra["regimes"]
        assert regimes[:2] == ["small", "large"] and "small" in regimes[2:]
        small = [p for p, r in zip(result.extra["popsizes"], regimes, strict=True) if r == "small"]
        assert all(p < 2 * popsize for p in small[1:])  # grown by less than a large restart
    else:
        assert "regimes" not in result.extra
        popsizes = result.extra["popsizes"]
        assert popsizes == [popsize * 2**k for k in range(len(popsizes))]


def test_both_cmaes_variants_run_and_differ_in_their_resolved_options():
    ipop = optimizers.minimize("cmaes", rastrigin, 3, 4000, seed=0)
    bipop = optimizers.minimize("cmaes", rastrigin, 3, 4000, seed=0, bipop=True)
    assert ipop.options["bipop"] is False and bipop.options["bipop"] is True
    assert {k: v for k, v in ipop.options.items() if k != "bipop"} == {
        k: v for k, v in bipop.options.items() if k != "bipop"
    }
    assert ipop.evaluations == bipop.evaluations == 4000
    # the same first two runs (the first is on BIPOP's small account, the second doubled), then
    # BIPOP goes local where IPOP doubles again
    assert ipop.extra["popsizes"][:3] == [7, 14, 28]
    assert bipop.extra["popsizes"][:2] == [7, 14] and bipop.extra["regimes"][2] == "small"
    shared = sum(ipop.extra["run_evaluations"][:2])
    assert bipop.extra["run_evaluations"][:2] == ipop.extra["run_evaluations"][:2]
    assert np.array_equal(ipop.history[:shared], bipop.history[:shared])
    assert not np.array_equal(ipop.history[shared:], bipop.history[shared:])
    again = optimizers.minimize("cmaes", rastrigin, 3, 4000, seed=0, bipop=True)
    assert np.array_equal(bipop.history, again.history)


def test_bipop_runs_small_exactly_while_the_small_runs_spent_less():
    """fmin2's rule, recomputed from the record: run 0 is small; run i is small iff the small
    runs before it spent fewer evaluations than max(1, the large runs before it)."""
    result = optimizers.minimize("cmaes", rastrigin, 3, 20000, seed=3, bipop=True)
    regimes, spent = result.extra["regimes"], result.extra["run_evaluations"]
    assert len(regimes) == len(spent) == result.extra["restarts"] + 1
    # every evaluation but those of the batch the budget cut, which no run was told
    assert 0 <= 20000 - sum(spent) < result.extra["popsizes"][-1]
    assert regimes[0] == "small" and {"small", "large"} <= set(regimes[1:])
    for i in range(1, len(regimes)):
        small = sum(e for e, r in zip(spent[:i], regimes, strict=False) if r == "small")
        large = sum(e for e, r in zip(spent[:i], regimes, strict=False) if r == "large")
        assert regimes[i] == ("small" if small < max(1, large) else "large"), i
    # large runs double the first population; small ones never exceed the next large one
    large_pops = [p for p, r in zip(result.extra["popsizes"][1:], regimes[1:], strict=True)
                  if r == "large"]  # fmt: skip
    assert large_pops == [7 * 2 ** (k + 1) for k in range(len(large_pops))]


def test_bipop_needs_restarts():
    with pytest.raises(ValueError, match=r"cmaes: option 'bipop'=True .*restarts=False"):
        optimizers.minimize("cmaes", sphere, 3, 100, seed=0, bipop=True, restarts=False)


def test_bipop_leaves_numpys_global_state_alone():
    before = global_state()
    optimizers.minimize("cmaes", rastrigin, 3, 2500, seed=0, bipop=True)
    after = global_state()
    assert np.array_equal(before[0], after[0]) and before[1] == after[1]


# --- on functions nobody here wrote: COCO's BBOB sphere -------------------------------------


@pytest.mark.slow  # ngopt's own runs and equivalence with nevergrad stay in make test
def test_ngopt_beats_random_search_on_the_bbob_sphere(tmp_path, monkeypatch):
    needs("ngopt")
    cocoex = pytest.importorskip("cocoex")
    suite = cocoex.Suite("bbob", "", "function_indices:1 dimensions:5 instance_indices:1")
    try:
        problem = suite.get_problem(0)
        monkeypatch.chdir(tmp_path)  # _best_parameter writes its file into the working directory
        problem._best_parameter("print")
        x_opt = np.loadtxt(tmp_path / "._bbob_problem_best_parameter.txt")
        f_opt = float(problem(x_opt))
        lo, hi = np.asarray(problem.lower_bounds), np.asarray(problem.upper_bounds)

        def objective(X: np.ndarray) -> np.ndarray:
            Z = lo + (X + 1.0) * (hi - lo) / 2.0
            return np.array([problem(z) for z in Z]) - f_opt

        ngopt = optimizers.minimize("ngopt", objective, 5, 400, seed=0)
        random = min(optimizers.minimize("random", objective, 5, 400, seed=s).best_value
                     for s in (0, 1))  # fmt: skip
    finally:
        suite.free()
    assert ngopt.evaluations == 400
    assert ngopt.best_value < 1e-6 < 1e-2 * random
