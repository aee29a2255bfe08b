"""The compiled kernel against the NumPy path: the same algorithm, so the same numbers."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import engines, normalized_designs

from mount_env import PAPER_ENGINE, PAPER_SPACE, evaluate, peak_displacement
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


@given(normalized_designs(12), st.lists(engines(), min_size=12, max_size=12))
def test_one_engine_per_design_equals_each_design_with_its_own_engine(a, drawn):
    # Engines evaluated in one batch share the crank geometry; vary everything else.
    base = drawn[0]
    same_geometry = [
        dataclasses.replace(
            e,
            crank_radius_m=base.crank_radius_m,
            rod_length_m=base.rod_length_m,
            bore_m=base.bore_m,
            cylinder_pitch_m=base.cylinder_pitch_m,
            mount_stiffness_n_m=tuple(k * (1 + i / 7) for k in e.mount_stiffness_n_m),
        )
        for i, e in enumerate(drawn)
    ]
    designs = PAPER_SPACE.to_physical(a)
    batch = evaluate(designs, same_geometry)
    for i, (design, engine) in enumerate(zip(designs, same_geometry, strict=True)):
        alone = evaluate(design, engine)
        assert np.array_equal(batch.mount_peaks_m[i], alone.mount_peaks_m[0])
        assert np.allclose(batch.natural_frequencies_hz[i], alone.natural_frequencies_hz[0])
    numpy_path = evaluate(designs, same_geometry, backend="numpy", with_frequencies=False)
    assert np.allclose(numpy_path.mount_peaks_m, batch.mount_peaks_m, rtol=1e-12, atol=0)


def test_a_list_of_engines_must_match_the_batch_and_share_the_geometry():
    designs = PAPER_SPACE.sample(0, 3)
    with pytest.raises(ValueError, match=r"one engine per design \(3\), got 2"):
        evaluate(designs, [PAPER_ENGINE] * 2)
    other = dataclasses.replace(PAPER_ENGINE, bore_m=0.09)
    with pytest.raises(ValueError, match="must share n_cylinders, crank_phases_deg"):
        evaluate(designs, [PAPER_ENGINE, PAPER_ENGINE, other])
    with pytest.raises(ValueError, match="engine must be an EngineSpec or a non-empty sequence"):
        evaluate(designs, "paper")


@given(normalized_designs(30), engines())
def test_the_compiled_kernel_builds_the_same_stiffness_as_mounts_py(a, engine):
    from mount_env.design import split_design
    from mount_env.mounts import mount_matrices
    from mount_env.response import _compiled_evaluation, _engines

    designs = PAPER_SPACE.to_physical(a)
    compiled, _ = _compiled_evaluation(designs, _engines(engine, len(designs)))
    positions, angles, _ = split_design(designs, engine.n_cylinders)
    reference, _ = mount_matrices(positions, angles, engine.mount_stiffness_n_m)
    scale = np.abs(reference).max(axis=(-1, -2), keepdims=True)
    assert np.all(np.abs(compiled - reference) <= 1e-12 * scale)


def test_the_kernel_and_the_numpy_path_use_one_peak_grid():
    from mount_env import _fast, response

    assert _fast.GRID == response._GRID
    assert response._fast_tables()[0].shape == (13, _fast.GRID)


def test_the_threaded_kernel_compiles_first_in_a_fresh_process(tmp_path):
    # numba types a prange body differently when nothing else is compiled yet; a fresh cache
    # and a large first batch is what CI meets.
    import subprocess
    import sys

    script = (
        "import numpy as np, mount_env as me\n"
        "x = me.PAPER_SPACE.sample(0, 200)\n"
        "batch = me.peak_displacement(x)\n"
        "alone = np.array([me.peak_displacement(d) for d in x[:5]])\n"
        "assert np.array_equal(batch[:5], alone)\n"
        "print('ok')\n"
    )
    env = {**__import__("os").environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300
    )
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-2000:]
