"""One solver: the compiled kernel is mount_env/_kernel.py's own source, compiled; the "numpy"
backend runs that same source in the interpreter. These tests hold the two to each other and
check the properties of the compiled path (bits per design, engine lists, threads)."""

import dataclasses
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import engines, normalized_designs

from mount_env import (
    ENGINES,
    PAPER_ENGINE,
    PAPER_SPACE,
    DesignSpace,
    evaluate,
    peak_displacement,
    steady_state,
)
from mount_env.response import _resolve_backend


@settings(max_examples=10, deadline=None)
@given(normalized_designs(3), engines())
def test_the_interpreted_kernel_gives_the_compiled_kernels_numbers(a, engine):
    designs = PAPER_SPACE.to_physical(np.concatenate([a, 1.7 * a[:1]]))  # one outside the box
    fast = evaluate(designs, engine, backend="numba")
    slow = evaluate(designs, engine, backend="numpy")
    for field in ("mount_peaks_m", "mount_force_peaks_n", "natural_frequencies_hz"):
        np.testing.assert_allclose(getattr(slow, field), getattr(fast, field), rtol=1e-13)


@pytest.mark.parametrize("name", ["i4-car-balancer", "v6-60"])
def test_the_interpreted_kernel_agrees_on_cycle_engines_with_per_mount_stiffness(name):
    engine = ENGINES[name]
    space = DesignSpace.paper(engine.n_cylinders, 4).with_stiffness(1e5, 1e6)
    designs = space.sample(5, 2)
    fast = evaluate(designs, engine, space=space, backend="numba")
    slow = evaluate(designs, engine, space=space, backend="numpy")
    np.testing.assert_allclose(slow.mount_peaks_m, fast.mount_peaks_m, rtol=1e-13)
    np.testing.assert_allclose(slow.mount_force_peaks_n, fast.mount_force_peaks_n, rtol=1e-13)
    one_fast = steady_state(designs[0], engine, space=space, backend="numba")
    one_slow = steady_state(designs[0], engine, space=space, backend="numpy")
    scale = np.abs(one_fast.harmonics).max()
    np.testing.assert_allclose(one_slow.harmonics, one_fast.harmonics, rtol=0, atol=1e-13 * scale)


def test_a_design_gives_the_same_bits_alone_and_in_a_batch():
    designs = PAPER_SPACE.sample(11, 200)
    batch = evaluate(designs, backend="numba")
    for i in range(0, 200, 37):
        single = evaluate(designs[i], backend="numba")
        assert np.array_equal(single.mount_peaks_m[0], batch.mount_peaks_m[i])
        assert np.array_equal(single.mount_force_peaks_n[0], batch.mount_force_peaks_n[i])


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
    # Engines evaluated in one batch share the force-shape fields; vary everything else.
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
        assert np.array_equal(batch.mount_force_peaks_n[i], alone.mount_force_peaks_n[0])
        assert np.allclose(batch.natural_frequencies_hz[i], alone.natural_frequencies_hz[0])


def test_a_list_of_engines_must_match_the_batch_and_share_the_force_shape():
    designs = PAPER_SPACE.sample(0, 3)
    with pytest.raises(ValueError, match=r"one engine per design \(3\), got 2"):
        evaluate(designs, [PAPER_ENGINE] * 2)
    other = dataclasses.replace(PAPER_ENGINE, bore_m=0.09)
    with pytest.raises(ValueError, match=r"must share the fields that shape the force.*: bore_m$"):
        evaluate(designs, [PAPER_ENGINE, PAPER_ENGINE, other])
    with pytest.raises(ValueError, match="engine must be an EngineSpec or a non-empty sequence"):
        evaluate(designs, "paper")


@given(normalized_designs(30), engines())
def test_the_kernels_stiffness_is_the_oracles_assembly(a, engine):
    import oracle

    from mount_env.mounts import mount_matrices
    from mount_env.response import _as_batch, _engines, _solve

    designs = PAPER_SPACE.to_physical(a)
    batch = _as_batch(designs, engine, None)
    compiled = _solve(batch, _engines(engine, len(designs)), "numba").stiffness
    parts = PAPER_SPACE.split(designs)
    k_local = np.diag(engine.mount_stiffness_n_m)
    for b in range(len(designs)):
        reference = np.zeros((6, 6))
        for r, angles in zip(parts.positions_m[b], parts.angles_deg[b], strict=True):
            rot, t = oracle.rotation(angles), oracle.point_map(r)
            reference += t.T @ rot @ k_local @ rot.T @ t
        scale = np.abs(reference).max()
        assert np.all(np.abs(compiled[b] - reference) <= 1e-12 * scale)
    via_mounts, _ = mount_matrices(parts.positions_m, parts.angles_deg, engine.mount_stiffness_n_m)
    np.testing.assert_array_equal(via_mounts, compiled)  # mounts.py is the kernel's assembly


def test_the_peak_grid_tables_are_the_kernels_harmonics_on_the_grid():
    from mount_env import response

    cos_table, sin_table = response._tables(np.array([1, 2, 4, 6]), False)
    assert cos_table.shape == (4, response.GRID[False]) == sin_table.shape
    tau = 2 * np.pi * np.arange(response.GRID[False]) / response.GRID[False]
    np.testing.assert_allclose(cos_table[2], np.cos(4 * tau), atol=1e-15)
    assert response._tables(np.arange(1, 27), True)[0].shape == (26, response.GRID[True])


@pytest.mark.slow  # a fresh interpreter compiles every kernel; their results stay in make test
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


# The one-design path (response._solve_one): one design, one engine, straight to the kernel. ---

from mount_env import response  # noqa: E402
from mount_env.response import mount_peaks, peak_force  # noqa: E402


def _one_design_cases():
    """(engine, space) pairs that reach every branch of the one-design set-up: the paper's
    default space, a cycle engine with four mounts, stiffness variables, stiffness factors."""
    cycle = ENGINES["i4-car"]
    factors = dataclasses.replace(
        PAPER_ENGINE, mount_stiffness_factors=((1.1, 0.9, 1.0), (1.0, 1.2, 0.8), (0.95, 1.0, 1.05))
    )
    return [
        (PAPER_ENGINE, None),
        (cycle, DesignSpace.paper(cycle.n_cylinders, 4)),
        (
            ENGINES["v6-60"],
            DesignSpace.paper(ENGINES["v6-60"].n_cylinders).with_stiffness(1e5, 1e6),
        ),
        (factors, PAPER_SPACE),
    ]


@pytest.mark.parametrize("case", range(4))
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_one_design_path_gives_the_batched_paths_bits(case, seed):
    engine, space = _one_design_cases()[case]
    layout = space or DesignSpace.paper(engine.n_cylinders)
    designs = layout.sample(seed, 5)
    designs[4] = layout.to_physical(1.5 * layout.to_normalized(designs[4]))  # outside the box
    batch = evaluate(designs, engine, space=space, backend="numba")
    batch_d = peak_displacement(designs, engine, space=space, backend="numba")
    for i in range(5):
        design = designs[i].copy()
        # The path is taken (else this test would compare the general path with itself).
        assert response._fast_one(design, engine, space, None, True) is not None
        assert peak_displacement(design, engine, space=space) == batch_d[i]
        assert np.array_equal(mount_peaks(design, engine, space=space), batch.mount_peaks_m[i])
        forces = peak_force(design, engine, space=space, per_mount=True)
        assert np.array_equal(forces, batch.mount_force_peaks_n[i])
        # The modes and statics come from NumPy's linear algebra, whose bits may depend on the
        # batch; the one-design path must give those of the general path on the same design.
        alone = evaluate(design, engine, space=space)
        with mock.patch.object(response, "_solve_one", lambda *args: None):
            general = evaluate(design, engine, space=space)
        for field in dataclasses.fields(alone):
            value = getattr(alone, field.name)
            if value is None:  # jacobians, without gradient=True
                assert getattr(general, field.name) is None, field
                continue
            assert np.array_equal(value, getattr(general, field.name), equal_nan=True), field
        one_row = evaluate(design[None], engine, space=space, with_frequencies=False)
        assert np.array_equal(one_row.peak_m, batch.peak_m[i : i + 1])


def _general_error(monkeypatch, function, *args, **kwargs) -> str:
    """The message of the general path, with the one-design path switched off."""
    with monkeypatch.context() as patch:
        patch.setattr(response, "_solve_one", lambda *a, **k: None)
        with pytest.raises(ValueError) as error:
            function(*args, **kwargs)
    return str(error.value)


def _bad_inputs():
    good = np.array(PAPER_SPACE.sample(0, 1)[0])
    stiff_space = PAPER_SPACE.with_stiffness(1e5, 1e6)
    stiff = stiff_space.sample(0, 1)[0]
    negative = stiff.copy()
    negative[-2] = -1.0
    cases = []
    for index, value in ((0, np.nan), (21, np.inf), (5, -np.inf)):
        bad = good.copy()
        bad[index] = value
        cases.append((bad, PAPER_ENGINE, {}))
    cases += [
        (good[:-1], PAPER_ENGINE, {}),  # too short
        (np.concatenate([good, good]), PAPER_ENGINE, {}),  # two designs' worth
        (good.reshape(2, 11), PAPER_ENGINE, {}),
        (good.astype(np.complex128), PAPER_ENGINE, {}),
        (good > 0, PAPER_ENGINE, {}),
        (good, PAPER_ENGINE, {"backend": "fortran"}),
        (good, PAPER_ENGINE, {"space": DesignSpace.paper(6)}),  # six lead angles, four cylinders
        (good, "PAPER_ENGINE", {}),
        (negative, PAPER_ENGINE, {"space": stiff_space}),
        (np.full(22, 1e200), PAPER_ENGINE, {}),  # K overflows
    ]
    return cases


@pytest.mark.parametrize("function", [peak_displacement, evaluate, mount_peaks, peak_force])
@pytest.mark.parametrize("case", range(13))
def test_the_one_design_path_refuses_what_the_general_path_refuses(monkeypatch, function, case):
    design, engine, kwargs = _bad_inputs()[case]
    expected = _general_error(monkeypatch, function, design, engine, **kwargs)
    with pytest.raises(ValueError) as error:
        function(design, engine, **kwargs)
    assert str(error.value) == expected


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.3, 1e-300, 1e154, 1e300, np.nan, np.inf]),
        min_size=22,
        max_size=22,
    ),
    st.booleans(),
)
def test_whenever_the_one_design_path_answers_the_general_checks_accept(values, as_row):
    design = np.array(values)[None] if as_row else np.array(values)
    answered = response._fast_one(design, PAPER_ENGINE, None, None, False) is not None
    if answered:
        response._as_batch(design, PAPER_ENGINE, None)  # must not raise
        assert np.isfinite(design).all()


def test_the_one_design_path_reads_the_backend_variable_on_every_call(monkeypatch):
    design = PAPER_SPACE.sample(4, 1)[0]
    assert response._fast_one(design, PAPER_ENGINE, None, None, False) is not None
    monkeypatch.setenv("MOUNT_ENV_BACKEND", "numpy")
    assert response._fast_one(design, PAPER_ENGINE, None, None, False) is None
    assert response._backend_setting() == "numpy"
    monkeypatch.setenv("MOUNT_ENV_BACKEND", "fortran")
    with pytest.raises(ValueError, match="backend must be one of"):
        peak_displacement(design)
    monkeypatch.delenv("MOUNT_ENV_BACKEND")
    assert response._backend_setting() == "auto"


def test_the_one_design_set_up_follows_the_space_object_not_its_address():
    engine = dataclasses.replace(PAPER_ENGINE)
    first = DesignSpace.paper(4, 3)
    design = first.sample(1, 1)[0]
    assert response._fast_one(design, engine, first, None, False) is not None
    entry = response._one_design_setup(engine, first)
    assert entry.space is first
    other = DesignSpace.paper(4, 4)
    assert response._one_design_setup(engine, other).space is other
    assert response._fast_one(design, engine, other, None, False) is None  # 22 values, 4 mounts


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40))
def test_the_compiled_force_harmonics_are_excitation_combine(seed, n):
    """The numba paths build F_k with _kernel.forces_batch, combine's arithmetic in a loop; on
    this machine's NumPy it may differ from combine's einsum only where einsum fuses a
    multiply-add (some CPUs), i.e. by a few units in the last place of the largest term: the
    tolerance, 1e-13 of the size of the terms, allows that and nothing a formula error gives."""
    from mount_env import excitation
    from mount_env.response import _engines, _forces

    rng = np.random.default_rng(seed)
    engine = [PAPER_ENGINE, ENGINES["i4-car"], ENGINES["v6-60"]][seed % 3]
    engines = _engines(engine, n)
    leads = rng.uniform(-360.0, 360.0, (n, engine.n_cylinders))
    compiled = _forces(leads, engines, "numba")
    reference = excitation.combine(np.deg2rad(leads), *engines.forces)
    size = (
        np.abs(engines.forces[1][0]).max() * abs(float(engines.forces[3]))
        + np.abs(np.einsum("...j,jkc->...kc", engines.forces[2], engines.forces[0])).max()
    )
    assert np.abs(compiled - reference).max() <= 1e-13 * size * 2 * engine.n_cylinders
    # One design alone gives the batch's bits (both from the same compiled loop).
    alone = _forces(leads[-1:], engines, "numba")
    assert alone.tobytes() == compiled[-1:].tobytes()
