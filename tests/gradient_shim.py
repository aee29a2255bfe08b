"""A stand-in for the kernel's exact jacobians until they are on this branch (issue 20).

``mount_env.evaluate`` gains ``gradient=True`` with the kernel's derivatives (helper g1-kernel);
before that, the fixture :func:`exact` patches the Problem layer's ``evaluate`` with central
differences of the kernel's own values, so that the Problem-level code above it can be tested.
Once the kernel has the flag, the fixture does nothing and the tests use the exact derivatives.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

import mount_env.problems.core as core
from mount_env.response import evaluate as kernel_evaluate

KERNEL_HAS_GRADIENT = "gradient" in inspect.signature(kernel_evaluate).parameters
FIELDS = (
    "mount_peaks_m",
    "mount_force_peaks_n",
    "natural_frequencies_hz",
    "modal_energy",
    "static_deflection_m",
)


def _difference_evaluate(
    rows: Any, engine: Any, *, gradient: bool = False, space: Any = None, **kw: Any
) -> Any:
    """evaluate() with central-difference jacobians (steps 1e-6 of each variable's range)."""
    if not gradient:
        return kernel_evaluate(rows, engine, space=space, **kw)
    rows = np.asarray(rows, dtype=float)
    n, dim = rows.shape
    h = 1e-6 * (space.upper_array - space.lower_array)
    shifted = [rows]
    for j in range(dim):
        for sign in (1.0, -1.0):
            x = rows.copy()
            x[:, j] += sign * h[j]
            shifted.append(x)
    engines = engine if isinstance(engine, list) else [engine] * n
    ev = kernel_evaluate(np.concatenate(shifted), engines * (2 * dim + 1), space=space, **kw)
    base = {f.name: getattr(ev, f.name) for f in dataclasses.fields(ev)}
    out = {k: (None if v is None else v[:n]) for k, v in base.items()}
    jacobians = {}
    for name in FIELDS:
        v = base[name]
        if v is None:
            continue
        v = v.reshape(2 * dim + 1, n, *v.shape[1:])
        d = (v[1::2] - v[2::2]) / (2.0 * h.reshape(dim, *([1] * (v.ndim - 1))))
        jacobians[name] = np.moveaxis(d, 0, -1)
    return types.SimpleNamespace(**out, jacobians=jacobians)


@pytest.fixture
def exact(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The kernel's exact jacobians when it has them, else a central-difference stand-in."""
    if not KERNEL_HAS_GRADIENT:
        monkeypatch.setattr(core, "evaluate", _difference_evaluate)
    yield
