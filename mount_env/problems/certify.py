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
a numerical optimum meets its active set only approximately: the pieces of a CMA-ES or SLSQP
optimum tie to about 1e-5 relative, and :func:`polish` keeps every g at about −1e-5.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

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
    piece_tol: float = 1e-4,
    constraint_tol: float = 1e-4,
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


def certify(problem, design: np.ndarray) -> KKTReport:
    """The KKT certificate of a problem's physical ``design`` (dim,), from its exact gradients
    on the normalised box (:meth:`Problem.value_and_gradient`)."""
    x = problem.space.to_normalized(np.asarray(design, dtype=float))
    out = problem.value_and_gradient(x[None, :])
    return kkt_residual(
        x,
        out.pieces[0],
        out.pieces_jacobian[0],
        out.constraint_pieces[0],
        out.constraint_pieces_jacobian[0],
    )


@dataclass(frozen=True)
class Polished:
    """A local solve of the epigraph form from one start."""

    design: tuple[float, ...]
    """The physical design reached."""
    value: float
    feasible: bool
    message: str
    """SciPy's message."""


POLISH_MARGIN = 1e-5
"""The polish asks every g ≤ −this (g is relative, of order one at its limit), so that the
point a round stops at, converged or not, is feasible: SLSQP's iterates meet their constraints
only to about 1e-6."""


def _epigraph_slsqp(at, x0: np.ndarray, lower, upper, iterations: int, margin: float):
    """SciPy's SLSQP on the epigraph form (min t: every piece/ref <= t, every g <= -margin) from
    ``x0`` within [lower, upper] (normalised), ``at(x)`` giving the pieces, constraints and their
    jacobians of one design as a GradientValues does; ref is the start's largest |piece|. The
    solver shared by :func:`polish` (exact jacobians) and :func:`finite_difference_check`."""
    from scipy.optimize import minimize

    from optimizers.gradient import epigraph_constraints

    dim = x0.shape[0]
    start = at(x0)
    ref = max(float(np.max(np.abs(start.pieces))), 1e-12)
    ineq, ineq_jac = epigraph_constraints(at, dim, ref, margin)
    e_t = np.zeros(dim + 1)
    e_t[dim] = 1.0
    return minimize(
        lambda z: float(z[-1]),
        np.append(x0, float(np.max(start.pieces[0])) / ref),
        jac=lambda z: e_t,
        method="SLSQP",
        bounds=[(float(lo), float(hi)) for lo, hi in zip(lower, upper, strict=True)]
        + [(None, None)],
        constraints=[{"type": "ineq", "fun": ineq, "jac": ineq_jac}],
        options={"maxiter": iterations, "ftol": 1e-14},
    )


def _local_solve(problem, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray, iterations: int):
    """One SLSQP solve of the epigraph form from ``x0`` within [lower, upper] (normalised)."""
    cache: dict[bytes, object] = {}

    def at(x: np.ndarray):
        x = np.clip(np.asarray(x, dtype=float), -1.0, 1.0)
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = problem.value_and_gradient(x[None, :])
        return cache[key]

    result = _epigraph_slsqp(at, x0, lower, upper, iterations, POLISH_MARGIN)
    return np.clip(result.x[: problem.dim], lower, upper), str(result.message)


POLISH_RADIUS = 1.0
"""Half-width of the first round's box around its start (normalised units): the whole box, a
plain SLSQP solve, which converges where the problem is benign (``paper``); where SLSQP's first
steps (with an identity Hessian) leap away and fail, the later rounds' smaller boxes hold it."""


def polish(
    problem,
    x0: np.ndarray,
    *,
    rounds: int = 40,
    iterations: int = 100,
    radius: float = POLISH_RADIUS,
) -> Polished:
    """The local optimum a normalised start ``x0`` leads to: a trust region of SciPy's SLSQP
    on the epigraph form with the exact jacobians. Each round solves within a box of half-width
    r around the best design so far; a round that ends feasible and better is taken (and r
    doubled, up to 1), any other round is discarded (and r divided by 4). It stops after
    ``rounds`` rounds, when r falls below 1e-4, or when a taken round gains less than 1e-10
    relative. From an infeasible start a round is taken when it lowers the penalised value.

    Deterministic (no randomness). A start where a jacobian is undefined (NaN) is returned as
    it is.
    """
    x = np.clip(np.asarray(x0, dtype=float), -1.0, 1.0)
    start = problem.value_and_gradient(x[None, :])
    best = problem.evaluate(problem.space.to_physical(x))
    if np.isnan(start.pieces_jacobian).any() or np.isnan(start.constraint_pieces_jacobian).any():
        return Polished(
            tuple(problem.space.to_physical(x).tolist()),
            float(best.value[0]),
            bool(best.feasible[0]),
            "undefined derivative at the start",
        )
    message, r = "", radius
    for _ in range(rounds):
        lower, upper = np.maximum(x - r, -1.0), np.minimum(x + r, 1.0)
        end, message = _local_solve(problem, x, lower, upper, iterations)
        ev = problem.evaluate(problem.space.to_physical(end))
        if best.feasible[0]:
            better = bool(ev.feasible[0]) and ev.value[0] < best.value[0]
        else:  # from an infeasible start: first reach the feasible set, then improve
            better = bool(ev.feasible[0]) or ev.penalized[0] < best.penalized[0]
        if not better:
            r /= 4.0
            if r < 1e-4:
                break
            continue
        gain = (best.value[0] - ev.value[0]) / abs(best.value[0])
        x, best, r = end, ev, min(2.0 * r, 1.0)
        if best.feasible[0] and gain < 1e-10:
            break
    return Polished(
        tuple(problem.space.to_physical(x).tolist()),
        float(best.value[0]),
        bool(best.feasible[0]),
        message,
    )


def distinct_optima(values: list[float], rtol: float = 1e-4) -> int:
    """How many distinct values (local optima) a sorted-or-not list holds: values within
    ``rtol`` relative of the smallest of their group count once."""
    count, anchor = 0, None
    for value in sorted(values):
        if anchor is None or value > anchor * (1.0 + rtol):
            count, anchor = count + 1, value
    return count


@dataclass(frozen=True)
class FiniteDifferenceCheck:
    """What an independent local search from a design finds: SLSQP on the epigraph form with
    central finite-difference jacobians of the values (not the kernel's derivatives)."""

    start_value: float
    value: float
    """The best feasible value of every point the search evaluated (the start's if none is
    better): what an optimiser started there would record."""
    design: tuple[float, ...]
    """The physical design of ``value``."""
    improvement: float
    """(start_value − value) / start_value: 0 when the search found nothing better."""
    evaluations: int
    """Designs evaluated (each jacobian costs 2·dim of them)."""
    message: str


FD_STEP = 1e-6
"""Central-difference step in normalised units (the box is [−1, 1]): the truncation error is
O(h²) ≈ 1e-12 relative and the round-off ≈ 1e-13·value/h ≈ 1e-7 relative, well below what moves
an SLSQP step."""


def finite_difference_check(
    problem, design: np.ndarray, *, step: float = FD_STEP, iterations: int = 300
) -> FiniteDifferenceCheck:
    """SLSQP on the epigraph form (min t s.t. every piece ≤ t, every g ≤ 0, the box) from the
    physical ``design``, with jacobians by central differences of ``problem.evaluate``'s values.

    The check the gradient issue asks of a best known: if such a search improves it by more than
    a little, the best known is not a local optimum. Every point evaluated (iterates and
    difference stencils alike) is a candidate, as in a budgeted run; only feasible ones (every
    g ≤ 0) count. Deterministic.
    """
    from .core import _PIECES_FIELD

    dim = problem.dim
    info = problem.objective_info
    x0 = problem.space.to_normalized(np.asarray(design, dtype=float))
    best = {"value": np.inf, "x": x0.copy(), "count": 0}

    def values(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.clip(X, -1.0, 1.0)
        r = problem.evaluate(problem.space.to_physical(X))
        n = X.shape[0]
        peaks = np.asarray(getattr(r.evaluation, _PIECES_FIELD[info.field]), dtype=float)
        pieces = (peaks * info.scale).reshape(n, -1)
        g = r.per_scenario_constraints.reshape(n, -1)
        ok = r.feasible & (r.value < best["value"])
        if ok.any():
            i = int(np.argmin(np.where(ok, r.value, np.inf)))
            best["value"], best["x"] = float(r.value[i]), X[i].copy()
        best["count"] += n
        return pieces, g

    cache: dict[bytes, SimpleNamespace] = {}

    def at(x: np.ndarray) -> SimpleNamespace:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            cache.clear()
            # one batch: the point and its 2·dim stencil; a stencil point beyond the box is
            # taken on the box's side (one-sided there), as the clip in values() requires
            h = np.where(x + step > 1.0, -step, step)
            stencil = np.vstack([x, x + np.diag(h), x - np.diag(h)])
            pieces, g = values(stencil)
            cache[key] = SimpleNamespace(  # the fields of a GradientValues of one design
                pieces=pieces[:1],
                pieces_jacobian=((pieces[1 : dim + 1] - pieces[dim + 1 :]).T / (2.0 * h))[None],
                constraint_pieces=g[:1],
                constraint_pieces_jacobian=((g[1 : dim + 1] - g[dim + 1 :]).T / (2.0 * h))[None],
            )
        return cache[key]

    start_value = float(problem.evaluate(np.asarray(design, dtype=float)).value[0])
    box = np.ones(dim)
    result = _epigraph_slsqp(at, x0, -box, box, iterations, 0.0)
    values(np.clip(result.x[:dim], -1.0, 1.0)[None, :])  # the end point is a candidate too
    value = min(best["value"], start_value)
    x = best["x"] if best["value"] < start_value else x0
    return FiniteDifferenceCheck(
        start_value=start_value,
        value=value,
        design=tuple(problem.space.to_physical(x).tolist()),
        improvement=(start_value - value) / abs(start_value),
        evaluations=int(best["count"]),
        message=str(result.message),
    )
