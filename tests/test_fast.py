"""The compiled kernel against the NumPy path: the same algorithm, so the same numbers."""

import numpy as np
import pytest
from hypothesis import given
from strategies import engines, normalized_designs

from mount_env import PAPER_SPACE, evaluate, peak_displacement
from mount_env.response import _resolve_backend


@given(normalized_designs(40), engines())
def test_numba_and_numpy_backends_agree_to_1e_12(a, engine):
    designs = PAPER_SPACE.to_physical(np.concatenate([a, 1.7 * a[:5]]))  # some outside the box
    fast = evaluate(designs, engine, backend="numba", with_frequencies=False)
    reference = evaluate(designs, engine, backend="numpy", with_frequencies=False)
    assert np.allclose(fast.mount_peaks_m, reference.mount_peaks_m, rtol=1e-12, atol=0.0)


def test_a_design_gives_the_same_bits_alone_and_in_a_batch():
    designs = PAPER_SPACE.sample(11, 200)
    batch = evaluate(designs, backend="numba").mount_peaks_m
    for i in range(0, 200, 37):
        single = evaluate(designs[i], backend="numba").mount_peaks_m[0]
        assert np.array_equal(single, batch[i])


def test_backend_choice_and_environment_variable(monkeypatch):
    design = PAPER_SPACE.sample(3)
    monkeypatch.setenv("MOUNT_ENV_BACKEND", "numpy")
    assert _resolve_backend(None) == "numpy"
    monkeypatch.setenv("MOUNT_ENV_BACKEND", "fortran")
    with pytest.raises(ValueError, match=r"backend must be one of \('auto', 'numba', 'numpy'\)"):
        peak_displacement(design)
    monkeypatch.delenv("MOUNT_ENV_BACKEND")
    assert _resolve_backend("auto") == "numba"
    with pytest.raises(ValueError, match="got 'gpu'"):
        peak_displacement(design, backend="gpu")
