"""Problem-level gradients: value pieces, the constraints' jacobians, the chain rule to the
normalised box and the penalised gradient, each against central differences of the Problem's
own values (issue 20, item 2). tests/test_gradients.py tests the kernel's jacobians; here it is
the Problem's work on top of them: the pieces' order and units, the active mode, sag and
scenario, the caps, the chain rule through ``space.to_physical`` and the penalty's pieces.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

import mount_env.problems.core as core
from mount_env import problems

RTOL = 1e-4
"""Agreement asked of the Problem layer: wrong wiring (piece, active mode, sag or scenario,
factor, sign) is wrong by O(1); the kernel's own accuracy (1e-6) is tests/test_gradients.py's."""

NAMES = ("paper", "paper-admissible", "i3-car", "v6-60")


def _differences(f, x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, backward and central differences of f (array-valued) at x, per variable."""
    f0 = f(x)
    fwd, bwd = [], []
    for j in range(len(x)):
        e = np.zeros_like(x)
        e[j] = h[j]
        fwd.append((f(x + e) - f0) / h[j])
        bwd.append((f0 - f(x - e)) / h[j])
    fwd, bwd = np.moveaxis(np.array(fwd), 0, -1), np.moveaxis(np.array(bwd), 0, -1)
    return fwd, bwd, (fwd + bwd) / 2.0


def _agree(jac: np.ndarray, fwd: np.ndarray, bwd: np.ndarray, rtol: float) -> None:
    """jac equals the central difference wherever the one-sided ones agree (away from kinks).

    Errors are relative to the entry, floored at 1e-5 of the largest entry: a derivative a
    million times smaller than the others is mostly the differences' round-off.
    """
    scale = np.maximum(np.abs(fwd) + np.abs(bwd), 1e-5 * np.abs(fwd).max())
    smooth = (np.abs(fwd - bwd) <= 1e-3 * scale) & np.isfinite(jac)
    assert smooth.mean() > 0.5, "most entries should be away from kinks"
    central = (fwd + bwd) / 2.0
    err = np.abs(jac - central)[smooth] / scale[smooth]
    assert err.max() <= rtol, f"worst relative error {err.max():.2e}"


@pytest.mark.parametrize("name", NAMES)
def test_pieces_max_is_the_value_bit_for_bit(name: str) -> None:
    problem = problems.get(name)
    X = problem.random_designs(3, seed=5)
    plain = problem.evaluate(X)
    grad = problem.evaluate(X, gradient=True)
    assert grad.value_pieces.shape == (3, len(problem.scenarios) * problem.space.n_mounts)
    np.testing.assert_array_equal(grad.value_pieces.max(axis=1), grad.value)
    # gradient=True changes none of the values' bits
    for field in ("value", "constraints", "penalized", "per_scenario_constraints"):
        np.testing.assert_array_equal(getattr(grad, field), getattr(plain, field))
    assert plain.value_pieces is None and plain.constraints_jacobian is None
    assert grad.value_pieces_jacobian.shape == (*grad.value_pieces.shape, problem.dim)
    assert grad.constraints_jacobian.shape == (
        3,
        len(problem.scenarios),
        problem.n_constraints,
        problem.dim,
    )


@pytest.mark.parametrize("name", NAMES)
def test_physical_jacobians_match_differences_of_the_problem(name: str) -> None:
    problem = problems.get(name)
    x = problem.random_designs(1, seed=11)[0]
    h = 1e-6 * (problem.space.upper_array - problem.space.lower_array)
    r = problem.evaluate(x, gradient=True)
    fwd, bwd, _ = _differences(lambda v: problem.evaluate(v, gradient=True).value_pieces[0], x, h)
    _agree(r.value_pieces_jacobian[0], fwd, bwd, RTOL)
    if problem.n_constraints:
        fwd, bwd, _ = _differences(lambda v: problem.evaluate(v).per_scenario_constraints[0], x, h)
        _agree(r.constraints_jacobian[0], fwd, bwd, RTOL)


@pytest.mark.parametrize("name", ("paper-admissible", "i3-car"))
def test_normalised_and_penalised_gradients_match_differences(name: str) -> None:
    problem = problems.get(name)
    a = np.random.default_rng(2).uniform(-0.8, 0.8, problem.dim)
    h = np.full(problem.dim, 1e-6)
    out = problem.value_and_gradient(a[None, :])
    fwd, bwd, _ = _differences(lambda z: problem.value_and_gradient(z[None, :]).pieces[0], a, h)
    _agree(out.pieces_jacobian[0], fwd, bwd, RTOL)
    fwd, bwd, _ = _differences(
        lambda z: problem.value_and_gradient(z[None, :]).constraint_pieces[0], a, h
    )
    _agree(out.constraint_pieces_jacobian[0], fwd, bwd, RTOL)
    value, grad = problem.penalized_and_gradient(a[None, :])
    np.testing.assert_array_equal(value, problem.evaluate(problem.space.to_physical(a)).penalized)
    fwd, bwd, _ = _differences(lambda z: problem.penalized_and_gradient(z[None, :])[0], a, h)
    _agree(grad, fwd, bwd, RTOL)


def _evaluation(**fields: np.ndarray) -> types.SimpleNamespace:
    return types.SimpleNamespace(**fields)


def test_decoupling_takes_the_active_mode() -> None:
    energy = np.zeros((2, 6, 6))
    energy[0, 0] = [0.1, 0.7, 0.2, 0, 0, 0]  # x: mode 1 dominates
    energy[1, 0] = [0.6, 0.1, 0.3, 0, 0, 0]  # x: mode 0
    dE = np.random.default_rng(0).normal(size=(2, 6, 6, 4))
    ev = _evaluation(modal_energy=energy, jacobians={"modal_energy": dE})
    jac = core.decoupling(0.85, "x").jacobian(ev)
    assert jac.shape == (2, 1, 4)
    np.testing.assert_array_equal(jac[0, 0], -dE[0, 0, 1])
    np.testing.assert_array_equal(jac[1, 0], -dE[1, 0, 0])


def test_static_deflection_cap_and_no_equilibrium_give_zero_rows() -> None:
    s_max = 1e-3
    sag = np.array([[2e-4, 5e-4, 1e-4], [0.5, 0.2, 0.1], [np.nan, np.nan, np.nan]])
    ds = np.random.default_rng(1).normal(size=(3, 3, 2))
    ev = _evaluation(
        static_deflection_m=sag,
        static_equilibrium=np.array([True, True, False]),
        jacobians={"static_deflection_m": ds},
    )
    c = core.static_deflection(s_max)
    g = c.values(ev)[:, 0]
    assert g[1] == core.NO_EQUILIBRIUM_G and g[2] == core.NO_EQUILIBRIUM_G
    jac = c.jacobian(ev)
    np.testing.assert_array_equal(jac[0, 0], ds[0, 1] / s_max)  # the largest sag: mount 1
    np.testing.assert_array_equal(jac[1:], 0.0)


def test_frequency_band_jacobian() -> None:
    df = np.random.default_rng(3).normal(size=(2, 6, 5))
    ev = _evaluation(
        natural_frequencies_hz=np.ones((2, 6)), jacobians={"natural_frequencies_hz": df}
    )
    jac = core.frequency_band(2.0, 20.0).jacobian(ev)
    np.testing.assert_array_equal(jac[:, 0], -df[:, 0] / 2.0)
    np.testing.assert_array_equal(jac[:, 1], df[:, -1] / 20.0)


def test_a_jacobian_without_gradient_is_a_clear_error() -> None:
    problem = problems.get("paper-admissible")
    r = problem.evaluate(problem.random_designs(1))
    with pytest.raises(ValueError, match="gradient=True"):
        problem.constraints[0].jacobian(r.evaluation)


def test_gradient_flag_must_be_a_bool() -> None:
    problem = problems.get("paper")
    with pytest.raises(ValueError, match="gradient must be True or False"):
        problem.evaluate(problem.random_designs(1), gradient=1)
