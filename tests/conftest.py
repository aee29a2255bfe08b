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
    """Drop what a test registered (problems, optimisers) once it ends.

    Under pytest-xdist a worker runs tests in an order that changes from run to run; a name one
    test registers must not reach a later one (the wheel test compares the registry with what an
    installed package ships). Entries built lazily for names that were already there are kept.
    """
    from mount_env.problems import registry as problem_registry
    from optimizers import registry as optimizer_registry

    problems_before = dict(problem_registry._FACTORIES)
    optimizers_before = dict(optimizer_registry._REGISTRY)
    yield
    for table, before in (
        (problem_registry._FACTORIES, problems_before),
        (optimizer_registry._REGISTRY, optimizers_before),
    ):
        for name in set(table) - set(before):
            del table[name]
        table.update(before)
    for name in set(problem_registry._BUILT) - set(problems_before):
        del problem_registry._BUILT[name]
