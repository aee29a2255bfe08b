"""The exact jacobians of ``evaluate(..., gradient=True)`` (issue 20, items 1 and 3).

They are held to central differences of the values themselves, on every registered problem's
space and scenarios, at random designs and at the committed best knowns; to a closed form (the
bounce frequency of a symmetric block); to the interpreted kernel; and gradient=True must not move
a bit of the values.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mount_env
from mount_env import PAPER_ENGINE, DesignSpace, evaluate, problems
from mount_env.response import REPEATED_EIGENVALUE_GAP, REPEATED_FREQUENCY_GAP

FIELDS = (
    "mount_peaks_m",
    "mount_force_peaks_n",
    "natural_frequencies_hz",
    "modal_energy",
    "static_deflection_m",
)
AGREE = 1e-4
"""One-sided differences (forward and backward, steps h and h/2) that disagree by more than this
share mark a kink (two peak instants tie, a mode crossing): such entries are skipped, the
derivative there is one side's."""
TOLERANCE = 1e-6
"""The issue's bound on the relative error against a central difference."""
ROUNDING = 64
"""The difference's own rounding, in ε·|F|/h: the values round at up to ~20 ε (a peak sums a
dozen harmonics before its square root; the eigensolver) and the extrapolated difference
amplifies that by 3."""


def _step(space: DesignSpace, design: np.ndarray, j: int) -> float:
    """Central-difference steps per unit, where truncation (∝ h²) and rounding (∝ 1/h) of the
    difference both stay below 1e-7 of the derivative: 10 µm of a position (the model's lengths
    are ~0.1 m), 0.01° of an angle (a lead angle's force turns over 360°), 1e-5 of a stiffness.
    Smaller steps (1e-6 m, 1e-4°) let the rounding of tiny derivatives (a peak that hardly moves
    with a variable) exceed 1e-6."""
    unit = space.units[j]
    if unit == "m":
        return 1e-5
    if unit == "deg":
        return 1e-2
    return 1e-5 * design[j]  # a stiffness, N/m: a relative step


def _compare(
    space: DesignSpace, designs: np.ndarray, engine: object, tolerance: float | None = None
) -> int:
    """Assert every jacobian entry away from kinks against central differences; how many
    entries were compared."""
    tolerance = TOLERANCE if tolerance is None else tolerance
    ev = evaluate(designs, engine, space=space, gradient=True)
    compared = 0
    for j in range(space.dim):
        h = np.array([_step(space, row, j) for row in designs])
        plus, minus = designs.copy(), designs.copy()
        plus[:, j] += h
        minus[:, j] -= h
        up = evaluate(plus, engine, space=space)
        down = evaluate(minus, engine, space=space)
        plus[:, j] -= h / 2
        minus[:, j] += h / 2
        half_up = evaluate(plus, engine, space=space)
        half_down = evaluate(minus, engine, space=space)
        for field in FIELDS:
            here, hi, lo = getattr(ev, field), getattr(up, field), getattr(down, field)
            shape = (-1,) + (1,) * (here.ndim - 1)
            step = h.reshape(shape)
            one_sided = np.stack(
                [
                    (hi - here) / step,
                    (here - lo) / step,
                    (getattr(half_up, field) - here) / (step / 2),
                    (here - getattr(half_down, field)) / (step / 2),
                ]
            )
            # Richardson's extrapolation of two central differences: its truncation is O(h⁴),
            # so that a strongly curved share (two modes close together) is still resolved.
            half = (getattr(half_up, field) - getattr(half_down, field)) / step
            central = (4.0 * half - (hi - lo) / (2 * step)) / 3.0
            jac = ev.jacobians[field][..., j]
            # The field's own scale for this variable (one unit): a derivative far below the
            # largest of them is measured against that (differences round at ε·|F|/h, not at
            # the derivative's size).
            floor = 1e-3 * np.nanmax(np.abs(jac), initial=0.0)
            spread = one_sided.max(axis=0) - one_sided.min(axis=0)  # NaN where any is NaN
            smooth = spread <= AGREE * np.maximum(np.abs(central), floor)
            ok = smooth & np.isfinite(jac) & np.isfinite(central)
            # A difference cannot resolve better than its own rounding, a few ε·|F|/h with |F|
            # the design's largest value of the field (an eigensolver rounds at ε·ω²_max, a
            # share at ε of its column's sum of 1).
            size = np.abs(here).reshape(here.shape[0], -1).max(axis=-1)
            frequencies = ev.natural_frequencies_hz
            if field == "modal_energy":  # eigenvectors round at ε·ω²_max / (the closest gap)
                size = size / _closest_gap(frequencies)
            if field == "static_deflection_m":  # K q_s = load rounds at ε·cond(K) ~ ε·ω²_max/ω²_min
                size = size * (frequencies[:, -1] / frequencies[:, 0]) ** 2
            size = size.reshape(shape)
            if field == "natural_frequencies_hz":  # ω² rounds at ε·ω²_max: f_r at ε f_max²/2f_r
                size = size**2 / (2.0 * here)
            rounding = ROUNDING * np.finfo(float).eps * size / step
            allowed = tolerance * np.maximum(np.abs(central), floor) + rounding
            error = np.abs(jac - central) / allowed
            assert np.all(error[ok] <= 1.0), (
                f"{field} d/d{space.names[j]}: error {error[ok].max():.3g} times the allowed "
                f"(relative {tolerance:g} plus the difference's rounding)"
            )
            compared += int(ok.sum())
    return compared


def _closest_gap(frequencies: np.ndarray) -> np.ndarray:
    """The smallest gap between two modes' ω², as a share of the largest ω², per row."""
    squared = np.sort(frequencies**2, axis=-1)
    return np.diff(squared, axis=-1).min(axis=-1) / squared[:, -1]


def _rows(problem: problems.Problem, designs: np.ndarray) -> tuple[np.ndarray, list]:
    """Every design in every scenario, one engine per row (as Problem.evaluate batches them)."""
    engines = list(problem.scenarios)
    return np.repeat(designs, len(engines), axis=0), engines * len(designs)


@pytest.mark.parametrize("name", problems.names())
@settings(max_examples=2, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_jacobians_match_central_differences_on_every_problem(name, seed):
    problem = problems.get(name)
    designs, engines = _rows(problem, problem.space.sample(seed, 1))
    assert _compare(problem.space, designs, engines) > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", problems.names())
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4))
def test_jacobians_match_central_differences_on_many_designs(name, seed, n):
    problem = problems.get(name)
    designs, engines = _rows(problem, problem.space.sample(seed, n))
    assert _compare(problem.space, designs, engines) > 0


NEAR_KINK_TOLERANCE = 1e-4
"""At a best known, a minimax optimum the gradient polish reached, a mount's peak often sits
within a difference step of a tie between two instants: the one-sided differences still agree
to AGREE there while the central difference mixes the two branches at ~1e-5. The derivatives
are held to 1e-4 there (the random designs above, away from such ties, to 1e-6)."""


@pytest.mark.parametrize("name", problems.names())
def test_jacobians_match_central_differences_at_the_best_knowns(name):
    problem = problems.get(name)
    if problem.best_known is None:
        pytest.skip("no best known")
    design = np.asarray(problem.best_known.design, dtype=float)[None, :]
    designs, engines = _rows(problem, design)
    assert _compare(problem.space, designs, engines, NEAR_KINK_TOLERANCE) > 0


def _symmetric_block(k: np.ndarray) -> tuple[DesignSpace, np.ndarray]:
    """Four identical mounts at (±0.3, ±0.2, 0) under the block's centre, no tilt, stiffness k
    (3,) each: the bounce (z) mode is decoupled with ω² = 4 k_z / m."""
    space = DesignSpace.paper(n_mounts=4).with_stiffness(1e3, 1e8)
    positions = [(0.3, 0.2, 0.0), (-0.3, 0.2, 0.0), (0.3, -0.2, 0.0), (-0.3, -0.2, 0.0)]
    design = np.concatenate([np.ravel(positions), np.zeros(12), np.zeros(4), np.tile(k, 4)])
    return space, design


@settings(max_examples=10, deadline=None)
@given(
    kx=st.floats(2e4, 2e5),
    ky=st.floats(2e4, 2e5),
    kz=st.floats(2e4, 2e5),
)
def test_bounce_frequency_derivative_is_the_closed_form(kx, ky, kz):
    space, design = _symmetric_block(np.array([kx, ky, kz]))
    ev = evaluate(design, PAPER_ENGINE, space=space, gradient=True)
    f = np.sqrt(4 * kz / PAPER_ENGINE.mass_kg) / (2 * np.pi)
    energy = ev.modal_energy[0]
    bounce = int(np.argmax(energy[2]))  # the mode all in z
    assert energy[2, bounce] == pytest.approx(1.0, abs=1e-9)
    assert ev.natural_frequencies_hz[0, bounce] == pytest.approx(f, rel=1e-12)
    jac = ev.jacobians["natural_frequencies_hz"][0, bounce]
    omega2 = (2 * np.pi * ev.natural_frequencies_hz[0]) ** 2
    others = np.delete(omega2, bounce)
    if np.min(np.abs(others - omega2[bounce])) < REPEATED_FREQUENCY_GAP * omega2.max():
        assert np.isnan(jac).all()  # k_z = k_x, say: the bounce repeats another mode
        return
    names = space.names
    for i in range(1, 5):
        # f = √(Σ k_z / m) / 2π: d f / d k_zi = f / (2 Σ k_z); k_x and k_y do not move it.
        assert jac[names.index(f"k_z{i}")] == pytest.approx(f / (8 * kz), rel=1e-9)
        assert abs(jac[names.index(f"k_x{i}")]) <= 1e-12 * f / kz
        assert abs(jac[names.index(f"k_y{i}")]) <= 1e-12 * f / kz


def test_repeated_eigenvalues_give_nan_share_derivatives_and_only_there():
    # A square layout with k_x = k_y and I_xx = I_yy: the two horizontal pairs of modes repeat.
    engine = mount_env.EngineSpec(inertia_kg_m2=((10.0, 0, 0), (0, 10.0, 0), (0, 0, 14.0)))
    space = DesignSpace.paper(n_mounts=4).with_stiffness(1e3, 1e8)
    positions = [(0.2, 0.2, 0.05), (-0.2, 0.2, 0.05), (0.2, -0.2, 0.05), (-0.2, -0.2, 0.05)]
    k = [5e4, 5e4, 9e4]
    design = np.concatenate([np.ravel(positions), np.zeros(16), np.tile(k, 4)])
    ev = evaluate(design, engine, space=space, gradient=True)
    omega2 = (2 * np.pi * ev.natural_frequencies_hz[0]) ** 2
    gaps = np.abs(omega2[:, None] - omega2[None, :]) + np.diag(np.full(6, np.inf))
    repeated = gaps.min(axis=1) < REPEATED_EIGENVALUE_GAP * omega2.max()
    assert repeated.sum() >= 2  # the construction does repeat them
    energy_jac = ev.jacobians["modal_energy"][0]  # (6, 6, dim): [j, r, x]
    assert np.isnan(energy_jac[:, repeated]).all()
    assert np.isfinite(energy_jac[:, ~repeated]).all()
    assert np.isfinite(ev.jacobians["mount_peaks_m"]).all()


def test_rigid_body_modes_give_nan_rows():
    # Three collinear mounts: the block turns freely about their line; no equilibrium.
    design = np.array([0.2, 0.1, 0.0, 0.3, 0.1, 0.0, 0.4, 0.1, 0.0] + [0.0] * 13)
    ev = evaluate(design, PAPER_ENGINE, gradient=True)
    rigid = ev.rigid_body_modes[0]
    assert rigid.any() and not ev.static_equilibrium[0]
    assert np.isnan(ev.jacobians["natural_frequencies_hz"][0, rigid]).all()
    assert np.isnan(ev.jacobians["modal_energy"][0][:, rigid]).all()
    assert np.isnan(ev.jacobians["static_deflection_m"]).all()
    assert np.isfinite(ev.jacobians["natural_frequencies_hz"][0, ~rigid]).all()


@pytest.mark.parametrize("n", [1, 3, 70])  # 70: the threaded kernel
def test_gradient_leaves_every_value_bit_unchanged(n):
    problem = problems.get("i4-car-robust")
    designs, engines = _rows(problem, problem.space.sample(3, n))
    for engine in (engines, problem.scenarios[0]):
        with_gradient = evaluate(designs, engine, space=problem.space, gradient=True)
        without = evaluate(designs, engine, space=problem.space)
        for field in (*FIELDS, "static_displacement", "roll_axis_angle_deg"):
            np.testing.assert_array_equal(getattr(with_gradient, field), getattr(without, field))
    one = problems.get("paper").space.sample(4)  # (d,): the one-design path without gradient
    with_gradient, without = evaluate(one, gradient=True), evaluate(one)
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(with_gradient, field), getattr(without, field))
        assert with_gradient.jacobians[field].shape == (*getattr(without, field).shape, 22)
    assert without.jacobians is None


@pytest.mark.parametrize("name", ["paper", "i4-car-robust"])
def test_interpreted_kernel_gives_the_compiled_jacobians(name):
    problem = problems.get(name)
    designs, engines = _rows(problem, problem.space.sample(11, 1))
    fast = evaluate(designs, engines, space=problem.space, gradient=True, backend="numba")
    slow = evaluate(designs, engines, space=problem.space, gradient=True, backend="numpy")
    for field in FIELDS:
        # The same source and operations; only the compiler's rounding differs (the Newton
        # peak instant and the eigensolver's input agree to ~1e-15), hence 1e-9 relative to
        # each output's largest derivative.
        a, b = fast.jacobians[field], slow.jacobians[field]
        scale = np.nanmax(np.abs(a), axis=-1, keepdims=True)
        np.testing.assert_allclose(b / scale, a / scale, rtol=0, atol=1e-9)


def test_empty_batch_and_without_frequencies_or_forces():
    empty = evaluate(np.zeros((0, 22)), gradient=True)
    assert set(empty.jacobians) == set(FIELDS)
    assert empty.jacobians["modal_energy"].shape == (0, 6, 6, 22)
    bare = evaluate(
        problems.get("paper").space.sample(1, 2),
        gradient=True,
        with_frequencies=False,
        with_forces=False,
    )
    assert set(bare.jacobians) == {"mount_peaks_m"}
    assert bare.jacobians["mount_peaks_m"].shape == (2, 3, 22)


def test_gradient_flag_must_be_a_bool():
    with pytest.raises(ValueError, match="gradient must be True or False"):
        evaluate(np.zeros(22), gradient="yes")
