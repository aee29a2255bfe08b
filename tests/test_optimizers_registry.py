"""The registry: names, declarations, entry points, the example plugin, and bad input."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

import optimizers
from optimizers import AskTellOptimizer, Option, registry

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "third_party_optimizer"
BUILTINS = {"aca", "aca-sym", "cmaes", "de", "random", "ppo", "sac"}


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum(X**2, axis=1)


class Walker(AskTellOptimizer):
    """A throwaway optimiser for registration tests."""

    description = "test walker"
    kind = "sequential"
    options: ClassVar[dict[str, Option]] = {"step": Option(0.1, "step", "float", low=0.0)}

    def ask(self) -> np.ndarray:
        return self.rng.uniform(-1, 1, (1, self.dim))

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        pass


class FakeEntryPoint:
    """Stands in for importlib.metadata.EntryPoint: a name, a value and load()."""

    def __init__(self, name: str, target: Any = None, error: Exception | None = None) -> None:
        self.name, self.value, self.group = name, f"fake_module:{name}", registry.ENTRY_POINT_GROUP
        self._target, self._error = target, error

    def load(self) -> Any:
        if self._error is not None:
            raise self._error
        return self._target


@pytest.fixture
def scratch_registry(monkeypatch):
    """A copy of the registry that the test may change freely."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(registry, "_LOADED_ENTRY_POINTS", set(registry._LOADED_ENTRY_POINTS))
    monkeypatch.setattr(registry, "_entry_points", lambda: [])
    return registry


# --- names and declarations -----------------------------------------------------------------


def test_builtins_are_available_with_kind_and_description():
    catalogue = optimizers.available()
    assert BUILTINS <= set(catalogue)
    for name, (description, kind) in catalogue.items():
        assert description and "\n" not in description
        assert kind in optimizers.KINDS
        assert optimizers.get(name).name == name
    assert catalogue["aca"].kind == "population" and catalogue["ppo"].kind == "rl"
    table = str(catalogue)
    assert table.splitlines()[0].startswith("| name") and "| cmaes " in table


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown optimiser 'nope'") as info:
        optimizers.get("nope")
    assert "aca-sym" in str(info.value) and "cmaes" in str(info.value)
    with pytest.raises(ValueError, match=r"known optimisers: .*random"):
        optimizers.minimize("nope", sphere, dim=2, budget=10, seed=0)


def test_register_refuses_a_taken_name(scratch_registry):
    with pytest.raises(ValueError, match=r"'cmaes' is already taken"):
        optimizers.register("cmaes")(type("Other", (Walker,), {}))
    optimizers.register("walker")(Walker)
    assert optimizers.get("walker") is Walker and Walker.name == "walker"
    with pytest.raises(ValueError, match=r"'walker' is already taken"):
        optimizers.register("walker")(type("Again", (Walker,), {}))
    result = optimizers.minimize("walker", sphere, dim=2, budget=7, seed=0)
    assert result.evaluations == 7 and result.options == {"step": 0.1}


def test_register_checks_the_declaration(scratch_registry):
    with pytest.raises(ValueError, match="kind"):
        optimizers.register("odd")(type("Odd", (Walker,), {"kind": "magic"}))
    with pytest.raises(ValueError, match="description"):
        optimizers.register("mute")(type("Mute", (Walker,), {"description": ""}))
    with pytest.raises(TypeError, match=r"not an optimizers\.Optimizer"):
        optimizers.register("thing")(dict)


# --- entry points ---------------------------------------------------------------------------


def test_entry_point_naming_a_class_is_registered_lazily(scratch_registry, monkeypatch):
    cls = type("Lazy", (Walker,), {})
    monkeypatch.setattr(registry, "_entry_points", lambda: [FakeEntryPoint("lazy", cls)])
    assert "lazy" not in registry._REGISTRY  # nothing loads until the registry is asked
    assert optimizers.available()["lazy"].description == "test walker"
    assert optimizers.get("lazy") is cls
    assert optimizers.minimize("lazy", sphere, dim=3, budget=5, seed=1).evaluations == 5


def test_entry_point_of_the_example_package_in_process(scratch_registry, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    from mount_env_example_optimizer import HillClimb

    plugin = FakeEntryPoint("hill-climb", HillClimb)
    monkeypatch.setattr(registry, "_entry_points", lambda: [plugin])
    result = optimizers.minimize("hill-climb", sphere, dim=4, budget=300, seed=0)
    assert result.evaluations == 300 and result.best_value < 0.05


def test_a_failing_plugin_raises_naming_its_entry_point(scratch_registry, monkeypatch):
    broken = FakeEntryPoint("broken-plugin", error=ImportError("no module named 'nowhere'"))
    monkeypatch.setattr(registry, "_entry_points", lambda: [broken])
    for call in (optimizers.available, lambda: optimizers.get("cmaes")):
        with pytest.raises(optimizers.PluginError, match=r"'broken-plugin'.*failed to load"):
            call()  # every time, never silently missing
    with pytest.raises(optimizers.PluginError, match="broken-plugin"):
        optimizers.minimize("cmaes", sphere, dim=2, budget=10, seed=0)


def test_a_plugin_that_registers_nothing_or_clashes_is_an_error(scratch_registry, monkeypatch):
    module_like = object()
    monkeypatch.setattr(registry, "_entry_points", lambda: [FakeEntryPoint("ghost", module_like)])
    with pytest.raises(optimizers.PluginError, match=r"'ghost'.*registered no optimiser"):
        optimizers.available()
    clash = FakeEntryPoint("cmaes", type("Impostor", (Walker,), {}))
    monkeypatch.setattr(registry, "_entry_points", lambda: [clash])
    with pytest.raises(optimizers.PluginError, match=r"'cmaes'.*already taken"):
        optimizers.available()


def _can_build_offline() -> bool:
    """The venv's setuptools builds wheels by itself from 70.1 on (older ones need `wheel`)."""
    try:
        major, minor = (int(p) for p in importlib.metadata.version("setuptools").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


def test_the_example_package_installs_and_runs(tmp_path):
    """pip-install the example into a scratch target (not the shared venv, so nothing is left
    to uninstall) and run it from a fresh interpreter, which finds it through its entry point.
    The build is offline when the venv's setuptools can build wheels by itself."""
    src, site = tmp_path / "src", tmp_path / "site"
    shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    pip = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps"]
    if _can_build_offline():
        pip += ["--no-index", "--no-build-isolation"]
    pip += ["--target", str(site), str(src)]
    subprocess.run(pip, check=True, capture_output=True, timeout=120)
    script = textwrap.dedent(
        """
        import json, numpy as np, optimizers
        info = optimizers.available()["hill-climb"]
        r = optimizers.minimize("hill-climb", lambda X: np.sum(X**2, axis=1), 3, 200, seed=0)
        print(json.dumps({"kind": info.kind, "n": r.evaluations, "best": r.best_value}))
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, cwd=tmp_path, check=True,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["kind"] == "sequential" and report["n"] == 200 and report["best"] < 0.1


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize("budget", [0, -5, 2.5, 10.0, "10", True, None])
def test_bad_budgets(budget):
    with pytest.raises(ValueError, match="budget must be a positive integer"):
        optimizers.minimize("random", sphere, dim=2, budget=budget, seed=0)


@pytest.mark.parametrize("dim", [0, -1, 1.5])
def test_bad_dims(dim):
    with pytest.raises(ValueError, match="dim must be a positive integer"):
        optimizers.minimize("random", sphere, dim=dim, budget=10, seed=0)


@pytest.mark.parametrize("seed", [-1, 1.5, "x"])
def test_bad_seeds(seed):
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        optimizers.minimize("random", sphere, dim=2, budget=10, seed=seed)


@pytest.mark.parametrize(
    ("name", "options", "pattern"),
    [
        ("aca", {"p_c": 1.5}, r"'p_c'=1\.5 .*in \[0, 1\]"),
        ("aca", {"p_m": -0.1}, r"'p_m'=-0\.1 .*in \[0, 1\]"),
        ("aca", {"n_ants": 3}, r"'n_ants'=3 .*integer >= 4"),
        ("aca", {"n_ants": 20.0}, r"'n_ants'=20\.0 .*an integer"),
        ("aca", {"k1": 0.01, "k2": 0.02}, r"'k1'=0\.01 .*k1 > k2"),
        ("aca", {"superior_fraction": 0.5}, r"fraction.*=0\.9 .*summing to 1"),
        ("aca", {"superior_fraction": 0.05, "crossover_fraction": 0.85},
         r"'superior_fraction'=0\.05 .*at least 2 superior"),
        ("aca", {"superior_fraction": 0.2, "crossover_fraction": 0.7},
         r"'crossover_fraction'=0\.7 .*no more crossover slots"),
        ("aca", {"pc": 0.5}, r"unknown option\(s\) 'pc'; accepted options: b, crossover_fraction"),
        ("aca-sym", {"b": float("nan")}, r"'b'=nan .*>= 0"),
        ("cmaes", {"sigma0": 0}, r"'sigma0'=0 .*\(0, 2\]"),
        ("cmaes", {"x0": "centre"}, r"'x0'='centre' .*one of 'random', 'zero'"),
        ("cmaes", {"popsize": 1}, r"'popsize'=1 .*>= 2 or None"),
        ("random", {"sampler": "halton"}, r"'sampler'='halton' .*one of 'uniform', 'sobol'"),
        ("random", {"batch_size": 0}, r"'batch_size'=0"),
        ("de", {"mutation": (1.5, 0.5)}, r"'mutation'=\(1\.5, 0\.5\) .*pair \(low, high\)"),
        ("de", {"strategy": "best9bin"}, r"'strategy'='best9bin' .*one of 'best1bin'"),
        ("ppo", {"net_arch": (0, 8)}, r"'net_arch'=\(0, 8\) .*positive integers"),
        ("sac", {"learning_rate": -1.0}, r"'learning_rate'=-1\.0 .*> 0"),
    ],
)  # fmt: skip
def test_bad_options_name_option_value_and_what_is_allowed(name, options, pattern):
    with pytest.raises(ValueError, match=pattern):
        optimizers.minimize(name, sphere, dim=3, budget=10, seed=0, **options)


@pytest.mark.parametrize("name", ["random", "aca", "cmaes", "de", "ppo"])
@pytest.mark.parametrize(
    ("objective", "pattern"),
    [
        (lambda X: np.full(len(X), np.nan), "non-finite value"),
        (lambda X: np.sum(X**2, axis=1)[:, None], r"shape \(\d+,\) .*got shape \(\d+, 1\)"),
        (lambda X: np.zeros(len(X) + 1), "must return an array of shape"),
    ],
    ids=["nan", "column", "too-many"],
)
def test_bad_objectives_raise_value_error_through_any_optimiser(name, objective, pattern):
    with pytest.raises(ValueError, match=pattern):
        optimizers.minimize(name, objective, dim=3, budget=40, seed=0)


def test_a_non_callable_objective_is_refused():
    with pytest.raises(TypeError, match="callable"):
        optimizers.minimize("random", [1, 2], dim=2, budget=10, seed=0)
