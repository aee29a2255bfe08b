"""Shared hypothesis profile (a fixed derandomised profile keeps CI reproducible) and the
kill-at-random-moments runner of the crash-safety tests."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "mount-env",
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("mount-env")


def _run_with_kills(
    command: Sequence[str],
    cwd: Path,
    rng: np.random.Generator,
    *,
    kills: int,
    moments: tuple[float, float],
    final_timeout: float,
    what: str,
) -> int:
    """Run ``command`` up to ``kills`` times, each SIGKILLed after a random number of seconds
    in ``moments`` unless it finishes first, then once to the end (within ``final_timeout``);
    fail unless it finishes with exit code 0. The number of kills."""
    killed = 0
    for attempt in range(kills + 1):
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd)
        try:
            process.wait(timeout=float(rng.uniform(*moments)) if attempt < kills else final_timeout)
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGKILL)
            process.wait()
            killed += 1
            continue
        assert process.returncode == 0, process.stderr.read().decode()
        break
    else:
        pytest.fail(f"{what} never finished")
    return killed


@pytest.fixture
def run_with_kills() -> Callable[..., int]:
    """:func:`_run_with_kills`: a script killed at random moments, then let finish."""
    return _run_with_kills


@pytest.fixture(autouse=True)
def _registries_as_they_were():
    """Drop what a test registered by hand (problems, optimisers) once it ends.

    Under pytest-xdist a worker runs tests in an order that changes from run to run; a name one
    test registers must not reach a later one (the wheel test compares the registry with what an
    installed package ships). Plugins that the registries load from their entry points during
    the test stay (they load once per process), and so do problems built lazily.
    """
    from mount_env.problems import registry as problem_registry
    from optimizers import registry as optimizer_registry

    tables = (
        (problem_registry._FACTORIES, problem_registry._LOADED_ENTRY_POINTS),
        (optimizer_registry._REGISTRY, optimizer_registry._LOADED_ENTRY_POINTS),
    )
    before = [(dict(table), set(loaded)) for table, loaded in tables]
    yield
    for (table, loaded), (old, old_loaded) in zip(tables, before, strict=True):
        for name in set(table) - set(old) - (loaded - old_loaded):
            del table[name]
        table.update(old)
    for name in set(problem_registry._BUILT) - set(problem_registry._FACTORIES):
        del problem_registry._BUILT[name]
