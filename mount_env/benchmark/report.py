"""Tables and plots of a comparison: results.md, results.csv, convergence.png and ecdf.png."""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .stats import SummaryRow, best_so_far_matrix, group_by_optimizer, run_length_ecdf
from .store import atomic_output, atomic_write_text

__all__ = [
    "TIMING_FIELDS",
    "markdown_table",
    "plot_convergence",
    "plot_ecdf",
    "timings_table",
    "wall_time_shares",
    "write_csv",
    "write_grouped_csv",
]


def _number(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def _p_value(value: float | None) -> str:
    if value is None:
        return "—"
    return f"{value:.2g}" if value >= 1e-3 else f"{value:.1e}"


def _cell(value: Any) -> Any:
    """A CSV cell: "" for None, the runs' values space-separated (``repr``: exact round trip)."""
    if value is None:
        return ""
    if isinstance(value, tuple):
        return " ".join(repr(float(v)) for v in value)
    return value


def markdown_table(
    rows: Sequence[SummaryRow],
    target_value: float | None,
    symbol: str = "D",
    unit: str = "µm",
    *,
    feasible_column: bool | None = None,
    wall_time_column: bool = False,
) -> str:
    """The comparison table, one row per optimiser, best first; values are the best *feasible*
    ones, labelled with the problem's objective ``symbol`` and ``unit``. A column "feasible"
    (share of runs that found a feasible design) is added when ``feasible_column`` is true, or,
    by default (None), when some run found none. ``target_value`` None (a problem with neither a
    best known nor a feasible run) shows the target column as "—".

    Only what the runs determine: the same runs give the same table on any machine. The wall
    times, which depend on the machine, are in :func:`timings_table`; ``wall_time_column`` adds
    the median wall time per run all the same (the suite's per-problem pages, so that a fast and
    a slow optimiser are compared both ways), before "feasible". It is not in the CSV
    (:func:`write_csv` leaves it out), so ``--verify``, which compares the CSV, never sees it.
    """
    if feasible_column is None:
        feasible_column = any(row.feasible_rate < 1.0 for row in rows)
    feasible = feasible_column
    reached = "target" if target_value is None else f"{target_value:.2f} {unit}"
    lines = [
        f"| optimiser | runs | median {symbol} ({unit}) [IQR] | best {symbol} ({unit}) "
        f"| reached {reached} | median evals to target | rank-sum p vs best |"
        + (" median wall time / run (s) |" if wall_time_column else "")
        + (" feasible |" if feasible else ""),
        "|---|---:|---:|---:|---:|---:|---:|"
        + ("---:|" if wall_time_column else "")
        + ("---:|" if feasible else ""),
    ]
    for row in rows:
        lines.append(
            f"| {row.optimizer} | {row.runs} | {row.median_value:.2f} "
            f"[{row.q25_value:.2f}, {row.q75_value:.2f}] | {row.best_value:.2f} "
            f"| {'—' if target_value is None else f'{row.success_rate:.0%}'} "
            f"| {_number(row.median_evals_to_target, 0)} "
            f"| {_p_value(row.p_value_vs_best)} |"
            + (f" {row.median_wall_time_s:.2f} |" if wall_time_column else "")
            + (f" {row.feasible_rate:.0%} |" if feasible else "")
        )
    return "\n".join(lines) + "\n"


TIMING_FIELDS = ("optimizer", "runs", "median_wall_time_s")
"""The machine-dependent columns: they go to timings.{md,csv}, which are not committed."""


def timings_table(rows: Sequence[SummaryRow]) -> str:
    """Median wall time per run of each optimiser (the optimisation alone: workers are warmed
    up before their first job, so no start-up is charged to it)."""
    lines = ["| optimiser | runs | median wall time / run (s) |", "|---|---:|---:|"]
    lines += [f"| {row.optimizer} | {row.runs} | {row.median_wall_time_s:.3f} |" for row in rows]
    return "\n".join(lines) + "\n"


def write_csv(
    path: Path,
    rows: Sequence[SummaryRow],
    extra: Mapping[str, Any],
    fields: Sequence[str] | None = None,
) -> None:
    """The same figures as the Markdown table, machine-readable, plus constant columns.

    ``fields`` picks the row's columns (default: all but the wall time, see
    :data:`TIMING_FIELDS`).
    """
    if fields is None:
        fields = [f for f in SummaryRow.__dataclass_fields__ if f != "median_wall_time_s"]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*fields, *extra], lineterminator="\n")
    writer.writeheader()
    for row in rows:
        values = {k: _cell(v) for k, v in row.as_dict().items() if k in fields}
        writer.writerow({**values, **extra})
    atomic_write_text(path, buffer.getvalue())


def write_grouped_csv(
    path: Path,
    groups: Sequence[tuple[Mapping[str, Any], Sequence[SummaryRow]]],
    fields: Sequence[str] | None = None,
    first: Sequence[str] = ("problem",),
) -> None:
    """Several tables in one CSV: each group's rows with its constant columns (e.g. its problem).

    The columns named in ``first`` lead, then the row's ``fields`` (as in :func:`write_csv`),
    then the remaining constants. Every group must have the same constant columns.
    """
    if fields is None:
        fields = [f for f in SummaryRow.__dataclass_fields__ if f != "median_wall_time_s"]
    keys = [list(extra) for extra, _ in groups]
    if any(sorted(k) != sorted(keys[0]) for k in keys):
        raise ValueError(f"every group needs the same constant columns, got {keys}")
    rest = [k for k in (keys[0] if keys else []) if k not in first]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*first, *fields, *rest], lineterminator="\n")
    writer.writeheader()
    for extra, rows in groups:
        for row in rows:
            values = {k: _cell(v) for k, v in row.as_dict().items() if k in fields}
            writer.writerow({**values, **extra})
    atomic_write_text(path, buffer.getvalue())


def wall_time_shares(records: Sequence[Mapping[str, Any]]) -> list[tuple[str, int, float, float]]:
    """(optimiser, runs, total wall time in s, share of all runs' time), most expensive first."""
    totals: dict[str, list[float]] = {}
    for record in records:
        totals.setdefault(record["optimizer"], []).append(float(record["wall_time_s"]))
    grand = sum(sum(t) for t in totals.values()) or 1.0
    out = [(name, len(t), float(sum(t)), float(sum(t)) / grand) for name, t in totals.items()]
    return sorted(out, key=lambda item: -item[2])


def _figure(width: float = 7.0, height: float = 4.5) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(figure)
    return figure, figure.add_subplot()


def _save(figure: Any, path: Path) -> None:
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format="png")


def plot_convergence(
    path: Path,
    records: Sequence[Mapping[str, Any]],
    budget: int,
    *,
    best_known: float | None = None,
    title: str = "",
    label_of: Callable[[str, Sequence[Mapping[str, Any]]], str] | None = None,
    value_label: str = "peak mount displacement D (µm)",
) -> None:
    """Median best-feasible-so-far value against evaluations (log x) with the interquartile band.

    A run that has found no feasible design yet counts as +inf, as in the tables: the median is
    drawn from the evaluation at which half the runs have a feasible design (so it never rises),
    and the band where both quartiles are finite. ``value_label`` is the problem's objective
    name and unit (``Problem.value_label``).
    """
    figure, axes = _figure()
    evaluations = np.arange(1, budget + 1)
    drawn = best_known is not None
    for name, runs in group_by_optimizer(records).items():
        best = best_so_far_matrix(runs, budget)
        best[np.isnan(best)] = np.inf  # no feasible design yet
        with np.errstate(invalid="ignore"):  # inf − inf between two infeasible runs
            median = np.median(best, axis=0)
            low, high = np.percentile(best, [25, 75], axis=0)
        median, low, high = (np.where(np.isfinite(a), a, np.nan) for a in (median, low, high))
        drawn = drawn or bool(np.isfinite(median).any())
        label = label_of(name, runs) if label_of else f"{name} ({len(runs)} runs)"
        (line,) = axes.plot(evaluations, median, label=label, lw=1.6)
        axes.fill_between(evaluations, low, high, color=line.get_color(), alpha=0.18, lw=0)
    if best_known is not None:
        axes.axhline(best_known, color="k", ls=":", lw=1, label=f"best known {best_known:.2f}")
    axes.set_xscale("log")
    axes.set_xlim(1, max(budget, 2))
    if drawn:  # a log axis needs something to scale: not so when no median is feasible
        axes.set_yscale("log")
    axes.set_xlabel("objective evaluations")
    axes.set_ylabel(f"best feasible {value_label} so far")
    axes.set_title(title or "Convergence: median and interquartile range over seeds")
    axes.grid(True, which="both", alpha=0.3)
    if axes.get_legend_handles_labels()[0]:  # nothing to label when no run found a feasible design
        axes.legend(fontsize=8)
    figure.tight_layout()
    _save(figure, path)


def plot_ecdf(
    path: Path,
    records: Sequence[Mapping[str, Any]],
    targets: np.ndarray,
    budget: int,
    *,
    title: str = "",
    unit: str = "µm",
) -> None:
    """COCO-style run-length distribution: share of (run, target) pairs reached."""
    figure, axes = _figure()
    evaluations = np.arange(1, budget + 1)
    for name, runs in group_by_optimizer(records).items():
        axes.step(evaluations, run_length_ecdf(runs, targets, budget), where="post", label=name)
    axes.set_xscale("log")
    axes.set_ylim(0.0, 1.0)
    axes.set_xlabel("objective evaluations")
    axes.set_ylabel("fraction of (run, target) pairs reached")
    axes.set_title(
        title
        or f"{len(targets)} targets from {targets[0]:.0f} {unit} down to {targets[-1]:.2f} {unit}"
    )
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8, loc="upper left")
    figure.tight_layout()
    _save(figure, path)


# --- general helpers for experiment scripts (appended) ---------------------------------------


def regroup(
    records: Sequence[Mapping[str, Any]], group_of: Callable[[Mapping[str, Any]], object]
) -> list[dict[str, Any]]:
    """Copies of the records with ``"optimizer"`` set to ``group_of(record)``.

    The plots and summaries here group runs by optimiser; relabelling lets them group by anything
    else (a parameter cell, a single run) without a second implementation of each.
    """
    return [{**record, "optimizer": str(group_of(record))} for record in records]


def simple_markdown_table(
    headers: Sequence[str], rows: Sequence[Sequence[Any]], *, right: Sequence[bool] | None = None
) -> str:
    """A plain Markdown table of preformatted cells; ``right`` marks right-aligned columns."""
    if right is None:
        right = [False] + [True] * (len(headers) - 1)
    if len(right) != len(headers) or any(len(row) != len(headers) for row in rows):
        raise ValueError(f"every row and the alignment need {len(headers)} cells")
    lines = [
        "| " + " | ".join(str(h) for h in headers) + " |",
        "|" + "|".join("---:" if r else "---" for r in right) + "|",
    ]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


__all__ += ["regroup", "simple_markdown_table"]
