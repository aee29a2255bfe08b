"""First-order optimality of a design: is it a KKT point of the problem's epigraph form?

A problem minimises the largest of its smooth pieces p_k(x) (every mount's peak in every
scenario) subject to its smooth constraints c_j(x) ≤ 0 (every g of every scenario) and the box
−1 ≤ x_i ≤ 1 (normalised variables). Its epigraph form, min t subject to p_k(x) ≤ t, c_j(x) ≤ 0
and the box, is smooth, and a local optimum x* (with t* = max_k p_k(x*)) satisfies the KKT
conditions: there are multipliers μ_k ≥ 0 on the active pieces, λ_j ≥ 0 on the active
constraints and ν_i ≥ 0 on the active bounds with

    Σ_k μ_k ∇p_k + Σ_j λ_j ∇c_j + Σ_i ν_i s_i e_i = 0   and   Σ_k μ_k = 1

(s_i = ±1, the side of the bound). :func:`kkt_residual` finds the multipliers that come closest
(non-negative least squares, :func:`scipy.optimize.nnls`) and reports how far from zero that
closest combination is, relative to the size of the pieces' gradients, so that the number is
dimensionless and comparable between problems: 0 at an exact KKT point, of order 1 where a
descent direction exists. Nothing here depends on how the design was found.

"Active" is decided with explicit tolerances (a piece within ``piece_tol`` of the largest, a
constraint within ``constraint_tol`` of zero, a variable within ``bound_tol`` of a bound), since
a numerical optimum meets its active set only to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

CERTIFIED_RESIDUAL = 1e-3
"""A design whose relative KKT residual is at most this is reported as a certified local
optimum (first order): no direction decreases the value by more than 0.1 % of the pieces'
gradient scale per unit step."""


@dataclass(frozen=True)
class KKTReport:
    """The first-order certificate of one design (normalised variables)."""

    residual: float
    """‖Σ μ∇p + Σ λ∇c + Σ νs e‖ (and |1 − Σ μ|) at the best multipliers, relative to the
    largest active piece gradient; 0 at an exact KKT point."""
    feasible: bool
    """Every constraint ≤ 0 (exactly: a round-off violation is a violation)."""
    active_pieces: tuple[int, ...]
    active_constraints: tuple[int, ...]
    active_bounds: tuple[int, ...]
    piece_multipliers: tuple[float, ...]
    constraint_multipliers: tuple[float, ...]

    @property
    def certified(self) -> bool:
        """Feasible and a KKT point to :data:`CERTIFIED_RESIDUAL`."""
        return self.feasible and self.residual <= CERTIFIED_RESIDUAL


def kkt_residual(
    x: np.ndarray,
    pieces: np.ndarray,
    pieces_jacobian: np.ndarray,
    constraints: np.ndarray,
    constraints_jacobian: np.ndarray,
    *,
    piece_tol: float = 1e-6,
    constraint_tol: float = 1e-6,
    bound_tol: float = 1e-9,
) -> KKTReport:
    """The KKT certificate of the design ``x`` (dim,) in [-1, 1]^dim.

    ``pieces`` (P,) and ``pieces_jacobian`` (P, dim), ``constraints`` (C,) and
    ``constraints_jacobian`` (C, dim), all at ``x`` and with respect to the normalised
    variables. ``piece_tol`` is relative to the largest piece; ``constraint_tol`` absolute (the
    problems' g are relative already). Jacobian rows with NaN (an undefined derivative) that are
    active make the residual NaN: such a design cannot be certified.
    """
    x = np.asarray(x, dtype=float)
    pieces = np.asarray(pieces, dtype=float)
    pj = np.asarray(pieces_jacobian, dtype=float)
    constraints = np.asarray(constraints, dtype=float).reshape(-1)
    cj = np.asarray(constraints_jacobian, dtype=float).reshape(constraints.shape[0], x.shape[0])
    top = float(pieces.max())
    active_p = np.flatnonzero(pieces >= top - piece_tol * max(abs(top), 1e-300))
    active_c = np.flatnonzero(constraints >= -constraint_tol)
    active_b = np.flatnonzero(np.abs(x) >= 1.0 - bound_tol)
    feasible = bool(np.all(constraints <= 0.0))
    scale = float(np.max(np.linalg.norm(pj[active_p], axis=1)))
    if not np.isfinite(scale):
        residual = float("nan")
        mu = np.full(active_p.size, np.nan)
        lam = np.full(active_c.size, np.nan)
    else:
        scale = scale if scale > 0.0 else 1.0
        columns = [pj[active_p].T / scale]
        c_rows = cj[active_c]
        c_norm = np.linalg.norm(c_rows, axis=1)
        c_norm = np.where(c_norm > 0.0, c_norm, 1.0)
        columns.append(c_rows.T / c_norm)
        bounds = np.zeros((x.shape[0], active_b.size))
        bounds[active_b, np.arange(active_b.size)] = np.sign(x[active_b])
        columns.append(bounds)
        top_rows = np.hstack(columns)
        sum_row = np.concatenate([np.ones(active_p.size), np.zeros(active_c.size + active_b.size)])
        matrix = np.vstack([top_rows, sum_row])
        target = np.zeros(matrix.shape[0])
        target[-1] = 1.0
        if not np.all(np.isfinite(matrix)):
            residual = float("nan")
            weights = np.full(matrix.shape[1], np.nan)
        else:
            weights, residual = nnls(matrix, target)
            residual = float(residual)
        # back to the multipliers of the unscaled conditions: μ_k as found (Σ μ = 1 fixes their
        # scale) times 1/scale folded into the pieces' gradients, λ_j rescaled by their norms
        mu = weights[: active_p.size]
        lam = weights[active_p.size : active_p.size + active_c.size] * scale / c_norm
    return KKTReport(
        residual=residual,
        feasible=feasible,
        active_pieces=tuple(int(i) for i in active_p),
        active_constraints=tuple(int(i) for i in active_c),
        active_bounds=tuple(int(i) for i in active_b),
        piece_multipliers=tuple(float(v) for v in mu),
        constraint_multipliers=tuple(float(v) for v in lam),
    )
