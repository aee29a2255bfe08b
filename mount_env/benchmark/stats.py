"""Summary statistics of benchmark runs: medians with quartiles, success against a target, the
evaluations needed to reach it, rank-sum tests and COCO-style run-length distributions."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.stats import mannwhitneyu

from .jobs import expand_trace

__all__ = [
    "SummaryRow",
    "best_so_far_matrix",
    "evaluations_to_reach",
    "group_by_optimizer",
    "run_length_ecdf",
    "summarize",
    "target_ladder",
]


def group_by_optimizer(records: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """Records grouped by optimiser name, in order of first appearance."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for record in records:
        groups.setdefault(record["optimizer"], []).append(record)
    return groups


def best_so_far_matrix(records: Sequence[Mapping[str, Any]], budget: int) -> np.ndarray:
    """(runs, budget) best-so-far D after 1 … budget evaluations."""
    return np.stack([expand_trace(r["trace"], budget) for r in records])


def evaluations_to_reach(trace: Sequence[Sequence[float]], target: float) -> int | None:
    """Evaluations a run needed before its best was ≤ target, or None if it never got there."""
    for count, value in trace:
        if value <= target:
            return int(count)
    return None


@dataclass(frozen=True)
class SummaryRow:
    optimizer: str
    runs: int
    median_value: float
    q25_value: float
    q75_value: float
    best_value: float
    success_rate: float
    """Share of runs whose best reached the target."""
    median_evals_to_target: float | None
    """Median over the successful runs; None when no run succeeded."""
    median_wall_time_s: float
    p_value_vs_best: float | None
    """Two-sided Mann–Whitney rank-sum p-value of best D against the best optimiser's (None for
    the best itself)."""
    feasible_rate: float = 1.0
    """Share of runs that found a feasible design (their best value is the best feasible one;
    a run without one counts as +inf in the medians and ranks)."""
    run_values: tuple[float, ...] = ()
    """Each run's best feasible value (+inf without one), in seed order: what a verifier on
    another machine needs to test its rerun against these runs, not only their quartiles."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _final(record: Mapping[str, Any]) -> float:
    """A run's best feasible value; +inf for a run that found no feasible design."""
    if record.get("feasible_found", True) is False:
        return np.inf
    return float(record["best_value"])


def _percentile(values: np.ndarray, q: float) -> float:
    """A percentile that may be +inf (runs without a feasible design) without a warning."""
    with np.errstate(invalid="ignore"):
        result = float(np.percentile(values, q))
    return math.inf if math.isnan(result) and np.isinf(values).any() else result


def _seed(runs: Sequence[Mapping[str, Any]], item: tuple[int, float]) -> tuple[int, int]:
    """Sort key of a run's value: its seed, then its position (records without a seed)."""
    seed = runs[item[0]].get("seed")
    return (seed if isinstance(seed, int) else item[0], item[0])


def summarize(records: Sequence[Mapping[str, Any]], target_value: float) -> list[SummaryRow]:
    """One row per optimiser, ranked by median best feasible value (ties by the best).

    A run without a feasible design counts as +inf. A non-finite value of a run that claims a
    feasible design is refused: NaN sorts anywhere, and would put its optimiser first.
    """
    bad = [
        r
        for r in records
        if r.get("feasible_found", True) is not False
        and not (r["best_value"] is not None and np.isfinite(float(r["best_value"])))
    ]
    if bad:
        raise ValueError(
            f"cannot rank runs with a non-finite best value: {bad[0]['optimizer']} seed "
            f"{bad[0].get('seed')} has best_value={bad[0]['best_value']!r}"
        )
    groups = group_by_optimizer(records)
    finals = {name: np.array([_final(r) for r in runs]) for name, runs in groups.items()}
    order = sorted(groups, key=lambda name: (np.median(finals[name]), finals[name].min()))
    leader = order[0]
    rows = []
    for name in order:
        runs, values = groups[name], finals[name]
        reached = [evaluations_to_reach(r["trace"], target_value) for r in runs]
        hits = [n for n in reached if n is not None]
        p_value = None
        if name != leader:
            p_value = float(mannwhitneyu(values, finals[leader], alternative="two-sided").pvalue)
        rows.append(
            SummaryRow(
                optimizer=name,
                runs=len(runs),
                median_value=float(np.median(values)),
                q25_value=_percentile(values, 25),
                q75_value=_percentile(values, 75),
                best_value=float(values.min()),
                success_rate=len(hits) / len(runs),
                median_evals_to_target=float(np.median(hits)) if hits else None,
                median_wall_time_s=float(np.median([r["wall_time_s"] for r in runs])),
                p_value_vs_best=p_value,
                feasible_rate=float(np.mean(np.isfinite(values))),
                run_values=tuple(
                    float(v) for _, v in sorted(enumerate(values), key=lambda iv: _seed(runs, iv))
                ),
            )
        )
    return rows


def target_ladder(best_known_um: float, easy_um: float, n_targets: int = 31) -> np.ndarray:
    """Targets spaced log-uniformly in (D − best known), from the easy value down to best known·1.01
    (COCO spaces its targets the same way in the precision f − f_opt)."""
    if not easy_um > best_known_um > 0:
        raise ValueError(
            f"targets need easy_um > best_known_um > 0, got easy_um={easy_um!r}, "
            f"best_known_um={best_known_um!r}"
        )
    precision = np.geomspace(easy_um - best_known_um, 0.01 * best_known_um, n_targets)
    return best_known_um + precision


def run_length_ecdf(
    records: Sequence[Mapping[str, Any]], targets: np.ndarray, budget: int
) -> np.ndarray:
    """Share of (run, target) pairs reached after 1 … budget evaluations, shape (budget,)."""
    best = best_so_far_matrix(records, budget)  # (runs, budget)
    with np.errstate(invalid="ignore"):
        reached = best[:, :, None] <= np.asarray(targets)[None, None, :]
    return reached.mean(axis=(0, 2))
