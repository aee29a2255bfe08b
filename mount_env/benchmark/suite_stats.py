"""Suite-level aggregation of benchmark runs across problems (issue 13).

Three views of the same runs, each a pure function of a list of stored records
(:func:`mount_env.benchmark.jobs.check_record` is their schema):

* a COCO-style runtime ECDF: the share of (run, problem, target) triples reached against the
  evaluations spent, optionally per dimension (:func:`runtime_ecdf`, :func:`suite_targets`);
* a data profile after Moré & Wild (2009): the share of (problem, run) pairs solved to a
  tolerance against the budget in simplex gradients (:func:`data_profile`);
* a ranking: mean rank over problems, the Friedman test and the Nemenyi critical difference
  (Demšar 2006) of the mean ranks (:func:`rank_optimizers`, :func:`ranking_table`).

A record's label is ``record["optimizer"]`` as given: a caller that compares configurations
relabels the records first (``report.regroup``). A run that found no feasible design reaches no
target, solves nothing and scores +inf.
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import friedmanchisquare, rankdata, studentized_range

from .report import _figure, _save
from .stats import group_by_optimizer, target_ladder

__all__ = [
    "Ranking",
    "data_profile",
    "nemenyi_critical_difference",
    "plot_data_profile",
    "plot_runtime_ecdf",
    "rank_optimizers",
    "ranking_table",
    "runtime_ecdf",
    "suite_targets",
]

Record = Mapping[str, Any]


# --- targets -------------------------------------------------------------------------------


def suite_targets(
    random_median: float, best_known: float, n: int = 31, margin: float = 0.01
) -> np.ndarray:
    """``n`` targets from the random-design median down to ``best_known·(1 + margin)``.

    Log-spaced in the precision (target − best known), as COCO spaces its targets in f − f_opt
    and as :func:`stats.target_ladder` does (for ``margin=0.01`` they are the same ladder). The
    random-design median anchors the easy end so that "reaching the first target" means "doing
    better than half of the random designs" on every problem alike. Strictly descending; the two
    ends are set exactly.
    """
    try:
        n = operator.index(n)
    except TypeError:
        raise ValueError(f"n must be an integer >= 2, got {n!r}") from None
    if n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n}")
    if not (math.isfinite(margin) and margin > 0):
        raise ValueError(f"margin must be a finite number > 0, got {margin!r}")
    if not (math.isfinite(best_known) and best_known > 0):
        raise ValueError(f"best_known must be a finite number > 0, got {best_known!r}")
    hardest = best_known * (1.0 + margin)
    if not (math.isfinite(random_median) and random_median > hardest):
        raise ValueError(
            f"random_median must exceed best_known*(1+margin) = {hardest!r}, got {random_median!r}"
        )
    if margin == 0.01:
        targets = target_ladder(best_known, random_median, n)
    else:
        targets = best_known + np.geomspace(random_median - best_known, margin * best_known, n)
    targets[0], targets[-1] = random_median, hardest
    return targets


# --- validation helpers ----------------------------------------------------------------------


def _problems(records: Sequence[Record]) -> list[str]:
    """Problems in order of first appearance."""
    return list(dict.fromkeys(r["problem"] for r in records))


def _require_keys(mapping: Mapping[str, Any], problems: Sequence[str], name: str) -> None:
    missing = [p for p in problems if p not in mapping]
    if missing:
        raise ValueError(f"{name} has no entry for the problem(s) {missing} found in the records")


def _dims(dims: Mapping[str, int], problems: Sequence[str]) -> dict[str, int]:
    _require_keys(dims, problems, "dims")
    bad = {p: dims[p] for p in problems if isinstance(dims[p], bool) or not _positive_int(dims[p])}
    if bad:
        raise ValueError(f"dims must be positive integers, got {bad}")
    return {p: int(dims[p]) for p in problems}


def _positive_int(value: Any) -> bool:
    try:
        return operator.index(value) > 0
    except TypeError:
        return False


def _nonnegative_grid(values: Any, name: str) -> np.ndarray:
    grid = np.asarray(values, dtype=float)
    if grid.size == 0 or np.isnan(grid).any() or (grid < 0).any():
        raise ValueError(f"{name} must be a non-empty array of numbers >= 0, got {values!r}")
    return grid


def _first_counts(record: Record, reached: np.ndarray) -> np.ndarray:
    """Evaluations after which ``record`` first met each criterion; +inf where it never did.

    ``reached`` is (len(trace), n_criteria): whether each trace point meets each criterion.
    """
    counts = np.array([p[0] for p in record["trace"]], dtype=float)
    if counts.size == 0:
        return np.full(reached.shape[1], np.inf)
    first = np.argmax(reached, axis=0)
    return np.where(reached.any(axis=0), counts[first], np.inf)


def _trace_values(record: Record) -> np.ndarray | None:
    """Best-feasible-so-far values of a run's trace; None for a run with no feasible design."""
    if record.get("feasible_found", True) is False or not record["trace"]:
        return None
    return np.array([p[1] for p in record["trace"]], dtype=float)


# --- runtime ECDF ----------------------------------------------------------------------------


def runtime_ecdf(
    records: Sequence[Record],
    targets: Mapping[str, np.ndarray],
    budgets: np.ndarray,
    dims: Mapping[str, int] | None = None,
) -> dict[str, np.ndarray]:
    """Label → share of (run, problem, target) triples reached within each budget.

    A run reaches a target within ``b`` evaluations when its best feasible value so far is
    ≤ the target after at most ``b`` evaluations. With ``dims`` the budgets are in evaluations
    per dimension: a run on problem p gets ``b·dims[p]`` evaluations. The triples are pooled as
    in COCO, so a problem weighs by its runs × targets, not equally; give every problem the same
    runs and the same number of targets to weigh them equally. Each curve has
    ``budgets.shape`` and lies in [0, 1]; labels come in order of first appearance.
    """
    grid = _nonnegative_grid(budgets, "budgets")
    problems = _problems(records)
    _require_keys(targets, problems, "targets")
    ladders: dict[str, np.ndarray] = {}
    for p in problems:
        ladder = np.asarray(targets[p], dtype=float)
        if ladder.ndim != 1 or ladder.size == 0 or np.isnan(ladder).any():
            raise ValueError(f"targets[{p!r}] must be a non-empty 1-D array without NaN")
        ladders[p] = ladder
    scale = _dims(dims, problems) if dims is not None else dict.fromkeys(problems, 1)
    flat = grid.reshape(-1)
    curves: dict[str, np.ndarray] = {}
    for label, runs in group_by_optimizer(records).items():
        hits, scales = [], []
        for record in runs:
            ladder = ladders[record["problem"]]
            values = _trace_values(record)
            if values is None:
                hits.append(np.full(ladder.size, np.inf))
            else:
                hits.append(_first_counts(record, values[:, None] <= ladder[None, :]))
            scales.append(np.full(ladder.size, float(scale[record["problem"]])))
        h, s = np.concatenate(hits), np.concatenate(scales)
        reached = h[:, None] <= flat[None, :] * s[:, None]
        curves[label] = reached.mean(axis=0).reshape(grid.shape)
    return curves


# --- data profile ----------------------------------------------------------------------------


def data_profile(
    records: Sequence[Record],
    best_known: Mapping[str, float],
    random_median: Mapping[str, float],
    dims: Mapping[str, int],
    alphas: np.ndarray,
    tau: float = 1e-2,
) -> dict[str, np.ndarray]:
    """Label → share of (problem, run) pairs solved within ``alpha·(dims[p] + 1)`` evaluations.

    Moré & Wild (2009): a run solves its problem once its best feasible value f satisfies
    ``f0 − f ≥ (1 − tau)(f0 − fL)``. Moré & Wild take f0 at the common starting point and fL as
    the best any compared solver found; our optimisers have no common starting point, so f0 is
    the problem's random-design median (what a solver must beat to have done anything), and fL is
    the best known value (so the profile does not change when another solver joins the
    comparison). A budget of ``dims[p] + 1`` evaluations is one simplex gradient. Pairs are
    pooled over runs as in :func:`runtime_ecdf`; each curve has ``alphas.shape``.
    """
    grid = _nonnegative_grid(alphas, "alphas")
    if not (math.isfinite(tau) and 0 < tau < 1):
        raise ValueError(f"tau must be in (0, 1), got {tau!r}")
    problems = _problems(records)
    _require_keys(best_known, problems, "best_known")
    _require_keys(random_median, problems, "random_median")
    dim = _dims(dims, problems)
    for p in problems:
        f0, fl = float(random_median[p]), float(best_known[p])
        if not (math.isfinite(f0) and math.isfinite(fl) and f0 > fl):
            raise ValueError(
                f"random_median[{p!r}] must be finite and exceed best_known[{p!r}], "
                f"got {f0!r} and {fl!r}"
            )
    flat = grid.reshape(-1)
    curves: dict[str, np.ndarray] = {}
    for label, runs in group_by_optimizer(records).items():
        solved_at, gradient = [], []
        for record in runs:
            p = record["problem"]
            f0, fl = float(random_median[p]), float(best_known[p])
            values = _trace_values(record)
            if values is None:
                solved_at.append(np.inf)
            else:
                met = (f0 - values) >= (1.0 - tau) * (f0 - fl)
                solved_at.append(float(_first_counts(record, met[:, None])[0]))
            gradient.append(dim[p] + 1)
        at, g = np.array(solved_at), np.array(gradient, dtype=float)
        curves[label] = (at[:, None] <= flat[None, :] * g[:, None]).mean(axis=0).reshape(grid.shape)
    return curves


# --- ranking ---------------------------------------------------------------------------------


def nemenyi_critical_difference(k: int, n_problems: int, alpha: float = 0.05) -> float:
    """Nemenyi critical difference of mean ranks of ``k`` optimisers over ``n_problems``.

    ``q_alpha·sqrt(k(k+1)/(6N))`` with q_alpha the studentized range quantile over sqrt(2)
    (Demšar 2006): two mean ranks further apart than this differ at level alpha.
    """
    if not _positive_int(k) or k < 2:
        raise ValueError(f"k must be an integer >= 2, got {k!r}")
    if not _positive_int(n_problems):
        raise ValueError(f"n_problems must be a positive integer, got {n_problems!r}")
    if not (isinstance(alpha, numbers.Real) and 0 < alpha < 1):
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    q = float(studentized_range.ppf(1.0 - alpha, k, np.inf)) / math.sqrt(2.0)
    return q * math.sqrt(k * (k + 1) / (6.0 * n_problems))


@dataclass(frozen=True)
class Ranking:
    """Mean ranks of optimisers over problems, with the Friedman test and Nemenyi CD."""

    optimizers: tuple[str, ...]
    """Best (lowest mean rank) first; ties keep the order of first appearance."""
    mean_rank: tuple[float, ...]
    problems: tuple[str, ...]
    ranks: np.ndarray
    """(n_problems, n_optimizers) ranks in ``optimizers`` order; 1 = best, ties averaged."""
    friedman_statistic: float | None
    """None with fewer than 3 optimisers or 2 problems, or when every problem is a full tie."""
    friedman_p: float | None
    critical_difference: float | None
    """Nemenyi CD at ``alpha``; None with fewer than 2 optimisers or 2 problems."""
    alpha: float
    left_out: tuple[tuple[str, str], ...] = field(default=())
    """(optimizer, problem) pairs without runs: such an optimiser is not ranked at all."""


def _final(record: Record) -> float:
    if record.get("feasible_found", True) is False:
        return math.inf
    value = record["best_value"]
    if value is None or not math.isfinite(float(value)):
        raise ValueError(
            f"cannot rank a feasible run with a non-finite best value: {record['optimizer']} on "
            f"{record['problem']} seed {record.get('seed')} has best_value={value!r}"
        )
    return float(value)


def rank_optimizers(records: Sequence[Record], alpha: float = 0.05) -> Ranking:
    """Rank the optimisers on every problem by their median best feasible value.

    A run with no feasible design counts as +inf (so the median of an optimiser with most runs
    infeasible is +inf, tied with others alike). Ranks come from ``scipy.stats.rankdata`` (ties
    averaged, 1 = best) and the Friedman test treats problems as blocks. Only optimisers with runs
    on every problem are ranked: the missing pairs are listed in ``left_out``.
    """
    if not (isinstance(alpha, numbers.Real) and 0 < alpha < 1):
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    if not records:
        raise ValueError("records is empty: nothing to rank")
    problems = _problems(records)
    finals: dict[tuple[str, str], list[float]] = {}
    for record in records:
        finals.setdefault((record["optimizer"], record["problem"]), []).append(_final(record))
    labels = list(group_by_optimizer(records))
    left_out = tuple((o, p) for o in labels for p in problems if (o, p) not in finals)
    missing = {o for o, _ in left_out}
    kept = [o for o in labels if o not in missing]
    if not kept:
        raise ValueError(f"no optimizer has runs on every problem; missing pairs: {left_out}")
    scores = np.array([[np.median(finals[(o, p)]) for o in kept] for p in problems])
    ranks = rankdata(scores, axis=1)
    order = np.argsort(ranks.mean(axis=0), kind="stable")
    ranks = np.ascontiguousarray(ranks[:, order])
    ranks.setflags(write=False)
    k, n = len(kept), len(problems)
    statistic = p_value = None
    full_tie = bool(np.all(ranks == ranks[:, :1]))
    if k >= 3 and n >= 2 and not full_tie:
        result = friedmanchisquare(*ranks.T)
        statistic, p_value = float(result.statistic), float(result.pvalue)
    cd = nemenyi_critical_difference(k, n, alpha) if k >= 2 and n >= 2 else None
    return Ranking(
        optimizers=tuple(kept[i] for i in order),
        mean_rank=tuple(float(r) for r in ranks.mean(axis=0)),
        problems=tuple(problems),
        ranks=ranks,
        friedman_statistic=statistic,
        friedman_p=p_value,
        critical_difference=cd,
        alpha=float(alpha),
        left_out=left_out,
    )


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def ranking_table(ranking: Ranking) -> str:
    """Markdown: one row per optimiser (best first) with its mean rank and rank on each problem,
    then a line with the Friedman χ², its p-value and the Nemenyi critical difference."""
    header = ["optimiser", "mean rank", *(_cell(p) for p in ranking.problems)]
    lines = [
        "| " + " | ".join(header) + " |",
        "|---|" + "---:|" * (len(header) - 1),
    ]
    for j, name in enumerate(ranking.optimizers):
        cells = [_cell(name), f"{ranking.mean_rank[j]:.2f}"]
        cells += [f"{r:g}" for r in ranking.ranks[:, j]]
        lines.append("| " + " | ".join(cells) + " |")
    k, n = len(ranking.optimizers), len(ranking.problems)
    if ranking.friedman_statistic is None:
        friedman = "Friedman test: — (needs ≥ 3 optimisers, ≥ 2 problems and not all tied)"
    else:
        p = ranking.friedman_p
        p_text = f"{p:.2g}" if p is not None and p >= 1e-3 else f"{p:.1e}"
        friedman = f"Friedman χ² = {ranking.friedman_statistic:.2f} (df {k - 1}), p = {p_text}"
    if ranking.critical_difference is None:
        cd = "Nemenyi CD: —"
    else:
        cd = f"Nemenyi CD (α = {ranking.alpha:g}) = {ranking.critical_difference:.2f}"
    lines += ["", f"{friedman}; {cd}; k = {k} optimisers, N = {n} problems."]
    if ranking.left_out:
        pairs = ", ".join(f"{o} on {p}" for o, p in ranking.left_out)
        lines.append(f"Not ranked (no runs): {pairs}.")
    return "\n".join(lines) + "\n"


# --- plots -----------------------------------------------------------------------------------


def _check_curves(curves: Mapping[str, np.ndarray], x: np.ndarray, name: str) -> None:
    if x.ndim != 1 or x.size == 0 or not np.isfinite(x).all():
        raise ValueError(f"{name} must be a non-empty 1-D array of finite numbers")
    for label, curve in curves.items():
        if np.shape(curve) != x.shape:
            raise ValueError(
                f"curve {label!r} has shape {np.shape(curve)}, {name} has shape {x.shape}"
            )


def _step_plot(
    curves: Mapping[str, np.ndarray],
    x: np.ndarray,
    path: str | Path,
    *,
    log_x: bool,
    xlabel: str,
    ylabel: str,
    title: str,
) -> None:
    """Step curves of fractions (0 to 1) against ``x`` as a PNG: what both suite plots draw."""
    figure, axes = _figure()
    for label, curve in curves.items():
        axes.step(x, curve, where="post", label=label)
    if log_x:
        axes.set_xscale("log")
    axes.set_ylim(0.0, 1.0)
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.set_title(title)
    axes.grid(True, which="both" if log_x else "major", alpha=0.3)
    axes.legend(fontsize=8, loc="upper left")
    figure.tight_layout()
    _save(figure, Path(path))


def plot_runtime_ecdf(
    curves: Mapping[str, np.ndarray],
    budgets: np.ndarray,
    path: str | Path,
    xlabel: str,
    title: str = "",
) -> None:
    """The aggregated runtime ECDF of :func:`runtime_ecdf` as a PNG, log budget axis."""
    x = np.asarray(budgets, dtype=float)
    _check_curves(curves, x, "budgets")
    if (x <= 0).any():
        raise ValueError("budgets must be > 0 on a log axis")
    _step_plot(
        curves,
        x,
        path,
        log_x=True,
        xlabel=xlabel,
        ylabel="fraction of (run, problem, target) triples reached",
        title=title or "Runtime ECDF over the suite",
    )


def plot_data_profile(
    curves: Mapping[str, np.ndarray],
    alphas: np.ndarray,
    path: str | Path,
    tau: float,
    title: str = "",
) -> None:
    """The data profile of :func:`data_profile` as a PNG, budget in simplex gradients."""
    x = np.asarray(alphas, dtype=float)
    _check_curves(curves, x, "alphas")
    _step_plot(
        curves,
        x,
        path,
        log_x=False,
        xlabel="budget in simplex gradients α (evaluations / (dim + 1))",
        ylabel="fraction of (problem, run) pairs solved",
        title=title or f"Data profile, τ = {tau:g}",
    )
