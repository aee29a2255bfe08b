"""python -m mount_env sensitivity: each printed effect against a central difference of the
problem's own value (or constraint), the active set against the constraints' values."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mount_env import problems
from mount_env.problems.sensitivity import ACTIVE_TOLERANCE, sensitivity

ROOT = Path(__file__).resolve().parents[1]


def _central(problem, design, index, h, what):
    """(f(v + h e_i) − f(v − h e_i)) / 2h of the value or of constraint ``what`` (its worst
    scenario); also whether the one-sided differences agree (no kink in between)."""

    def f(v):
        r = problem.evaluate(v)
        if what is None:
            return float(r.value[0])
        return float(r.per_scenario_constraints[0, :, what].max())

    up, down = design.copy(), design.copy()
    up[index] += h
    down[index] -= h
    f0, fu, fd = f(design), f(up), f(down)
    forward, backward = (fu - f0) / h, (f0 - fd) / h
    smooth = abs(forward - backward) <= 1e-3 * max(abs(forward), abs(backward), 1e-12)
    return (fu - fd) / (2 * h), smooth


@pytest.mark.parametrize("name", ["i4-car", "paper-admissible", "v6-60"])
def test_every_listed_effect_is_the_step_times_the_central_difference(name):
    problem = problems.get(name)
    design = np.array(problem.best_known.design)
    report = sensitivity(problem, design)
    index = {n: i for i, n in enumerate(problem.space.names)}
    steps = {"m": 1e-7, "deg": 1e-5, "N/m": None}
    checked = 0
    quantities = [(None, report.value_effects)] + [
        (problem.constraint_names.index(c), effects) for c, _, effects in report.constraints
    ]
    for what, effects in quantities:
        for effect in effects[:4]:
            i = index[effect.variable]
            unit = problem.space.units[i]
            h = steps[unit] if steps[unit] is not None else 1e-7 * design[i]
            slope, smooth = _central(problem, design, i, h, what)
            if not smooth:
                continue  # a kink between the two sides: the gradient is one-sided there
            step = {"m": 1e-3, "deg": 1.0}.get(unit, 0.1 * design[i])
            assert effect.change == pytest.approx(slope * step, rel=1e-4, abs=1e-9)
            checked += 1
    assert checked >= 3
    # the active constraints are exactly those within the tolerance of their limit
    g = problem.evaluate(design).per_scenario_constraints[0].max(axis=0)
    listed = {c for c, _, _ in report.constraints}
    for j, c in enumerate(problem.constraint_names):
        assert (c in listed) == (g[j] >= -ACTIVE_TOLERANCE)


def test_the_command_prints_the_table_and_draws_the_plot(tmp_path):
    png = tmp_path / "s.png"
    command = [sys.executable, "-m", "mount_env", "sensitivity", "--problem", "i4-car"]
    result = subprocess.run(
        [*command, "--plot", str(png)], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "largest effects on the value (N per step)" in result.stdout
    assert "per 1 mm" in result.stdout and "per 10 %" in result.stdout
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    bad = subprocess.run(
        [sys.executable, "-m", "mount_env", "sensitivity", "--problem", "nope"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "--problem 'nope' is unknown; allowed:" in bad.stderr
