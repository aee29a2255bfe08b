"""The registry: names, declarations, entry points, the example plugin, and bad input."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import re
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
    monkeypatch.setattr(registry, "_BROKEN", dict(registry._BROKEN))
    monkeypatch.setattr(registry, "_entry_points", lambda: [])
    return registry


# --- names and declarations -----------------------------------------------------------------


def test_builtins_are_available_with_kind_and_description():
    catalogue = optimizers.available()
    assert BUILTINS <= set(catalogue)
    for name, info in catalogue.items():
        assert info.description and "\n" not in info.description
        assert info.kind in optimizers.KINDS and info.status == "ok" and not info.broken
        assert optimizers.get(name).name == name
        assert dict(info.options) == dict(optimizers.get(name).options)
    assert catalogue["aca"].kind == "population" and catalogue["ppo"].kind == "rl"
    table = str(catalogue)
    assert table.splitlines()[0].startswith("| name") and "| cmaes " in table


def test_the_catalogue_shows_kind_status_and_every_option_with_default_and_range():
    catalogue = optimizers.available()
    header = [c.strip() for c in catalogue.table().splitlines()[0].strip("|").split("|")]
    assert header == ["name", "kind", "status", "constraints", "description", "options"]
    rows = {line.split("|")[1].strip(): line for line in catalogue.table().splitlines()[2:]}
    for name, info in catalogue.items():
        for key, spec in info.options.items():
            assert f"{key}={spec.default!r} ({spec.allowed()})" in rows[name]
    cmaes = rows["cmaes"]
    assert "| population |" in cmaes and "| ok " in cmaes and "| handled " in cmaes
    assert "| penalised " in rows["de"] and "| penalised " in rows["random"]
    assert "sigma0=0.3 (a finite number in (0, 2])" in cmaes
    assert "popsize=None (an integer >= 2 or None)" in cmaes
    # an option with its own check says in words what it allows, not a generic noun
    assert "mutation=(0.5, 1.0) (a number in [0, 2) or a pair (low, high)" in rows["de"]
    assert catalogue.usable() == catalogue and not catalogue.broken()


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


def _real_entry_point(name: str, value: str) -> importlib.metadata.EntryPoint:
    return importlib.metadata.EntryPoint(name=name, value=value, group=registry.ENTRY_POINT_GROUP)


@pytest.fixture
def broken_plugins(scratch_registry, monkeypatch, tmp_path):
    """Two real entry points that fail: a module that does not exist, one that raises on import."""
    (tmp_path / "exploding_plugin_module.py").write_text(
        "raise RuntimeError('the plugin exploded at import')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "exploding_plugin_module", raising=False)
    points = [
        _real_entry_point("ghost-plugin", "no_such_module_for_mount_env:Ghost"),
        _real_entry_point("exploding-plugin", "exploding_plugin_module:Thing"),
    ]
    monkeypatch.setattr(registry, "_entry_points", lambda: points)
    return {
        "ghost-plugin": r"ModuleNotFoundError.*no_such_module_for_mount_env",
        "exploding-plugin": r"RuntimeError\('the plugin exploded at import'\)",
    }


def test_a_broken_plugin_leaves_the_builtins_working(broken_plugins):
    catalogue = optimizers.available()  # no error: the others are listed as always
    assert BUILTINS <= set(catalogue.usable())
    assert optimizers.get("cmaes") is optimizers.cmaes.CMAES
    assert optimizers.minimize("aca", sphere, dim=2, budget=40, seed=0).evaluations == 40
    for name, reason in broken_plugins.items():
        info = catalogue[name]
        assert info.broken and re.match(r"broken: " + reason, info.status), info.status
    assert set(catalogue.broken()) == set(broken_plugins)
    table = catalogue.table()
    assert re.search(r"\| ghost-plugin +\| \? +\| broken: ModuleNotFoundError", table)
    assert re.search(r"\| exploding-plugin +\| \? +\| broken: RuntimeError", table)


def test_naming_a_broken_plugin_raises_its_error_every_time(broken_plugins):
    env = _design_env()
    calls = {
        "get": lambda name: optimizers.get(name),
        "minimize": lambda name: optimizers.minimize(name, sphere, dim=2, budget=10, seed=0),
        "run": lambda name: optimizers.run(name, env, budget=10, seed=0),
    }
    for name, reason in broken_plugins.items():
        for what, call in calls.items():
            for _ in range(2):  # every time, never silently missing
                with pytest.raises(optimizers.PluginError, match=rf"'{name}'.*{reason}") as info:
                    call(name)
                assert "failed to load" in str(info.value), what
                assert isinstance(info.value.__cause__, ModuleNotFoundError | RuntimeError)


def _design_env():
    """A minimal design environment (the action is the design, scored by reward_batch)."""
    import gymnasium as gym

    class Env(gym.Env):
        action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        observation_space = gym.spaces.Box(0.0, 1.0, (1,), dtype=np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(1, dtype=np.float32), {}

        def step(self, action):
            return np.zeros(1, dtype=np.float32), -float(sphere(action[None])[0]), True, False, {}

        def reward_batch(self, actions):
            return -sphere(actions)

    return Env()


def test_a_plugin_that_registers_nothing_or_clashes_is_broken_alone(scratch_registry, monkeypatch):
    points = [
        FakeEntryPoint("ghost", object()),
        FakeEntryPoint("cmaes", type("Impostor", (Walker,), {})),
        FakeEntryPoint("fine", type("Fine", (Walker,), {})),
    ]
    monkeypatch.setattr(registry, "_entry_points", lambda: points)
    catalogue = optimizers.available()
    assert re.match(r"broken: .*'ghost'.*registered no optimiser", catalogue["ghost"].status)
    with pytest.raises(optimizers.PluginError, match=r"'ghost'.*registered no optimiser"):
        optimizers.get("ghost")
    # the clash is listed beside the built-in, which keeps its name and works
    assert re.match(r"broken: .*'cmaes'.*already taken", catalogue["cmaes (plugin)"].status)
    assert optimizers.get("cmaes") is optimizers.cmaes.CMAES and catalogue["cmaes"].status == "ok"
    assert catalogue["fine"].status == "ok" and optimizers.get("fine").name == "fine"
    with pytest.raises(ValueError, match=r"unknown optimiser 'nope'; known optimisers: .*ghost"):
        optimizers.get("nope")


def _can_build_offline() -> bool:
    """The venv's setuptools builds wheels by itself from 70.1 on (older ones need `wheel`)."""
    try:
        major, minor = (int(p) for p in importlib.metadata.version("setuptools").split(".")[:2])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) >= (70, 1) or importlib.util.find_spec("wheel") is not None


@pytest.mark.slow  # pip builds the example; its entry point is found in-process in make test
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
