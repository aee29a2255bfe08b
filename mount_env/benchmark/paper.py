"""The paper's experiment behind ``experiments/reproduce_paper.py`` (docs/model.md §8, GitHub
issue 5): Figs 6–10 and Table 4.

    python experiments/reproduce_paper.py [--budget 2000] [--seeds 3] [--runs 5]
        [--out out/paper] [--update] [--workers N] [--scheduler tcp://HOST:PORT]
        [--connect-timeout 10] [--worker-timeout 60] [--fresh] [--no-progress]

1. D of the five Table 4 designs under this model (docs/model.md), beside the paper's reported D.
2. The P_c × P_m sweep of ``aca`` (seeds 0..S-1 per cell): one convergence plot per P_c (Figs 6–9).
3. ``--runs`` runs at P_c = 0.8, P_m = 0.05: a Fig. 10 plot and a Table 4 of the best designs.
4. The same for ``aca-sym``, the corrected variant, and the two side by side.
5. ``OUT/paper.md`` with every table, the plots and the headline numbers.

Every run goes through the benchmark executor into ``OUT/runs.jsonl``: a rerun skips the finished
runs, and a killed run loses nothing that had finished. The reports are rebuilt from the store.
It lives in the package (not in the script) so that tests and other code import it.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mount_env._help import HelpFormatter

from . import provenance
from .comparison import BEST_KNOWN_PATH, _version, load_best_known
from .jobs import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_JOB_TIMEOUT_S,
    DEFAULT_WORKER_TIMEOUT_S,
    JobSpec,
    add_execution_arguments,
    execute_in,
    execution_of,
    execution_settings,
    open_output,
    out_path,
    positive_flag,
    result_provenance,
    verifying_main,
)
from .outputs import add_update_flag, default_out, resolve_out
from .report import plot_convergence, regroup, simple_markdown_table
from .store import atomic_write_text
from .verify import PAPER_ROUNDING, Tolerances

__all__ = ["Facts", "Settings", "main", "parse_args", "run"]

ENV_ID = "mount_env/EngineMount-v0"
VARIANTS = ("aca", "aca-sym")
P_C = (0.6, 0.7, 0.8, 0.85)
P_M = (0.02, 0.03, 0.04, 0.05)
FIVE_RUN_CELL = (0.8, 0.05)
"""The paper's chosen P_c and P_m (Fig. 10, Table 4)."""
FIGURE_OF_P_C = {0.6: 6, 0.7: 7, 0.8: 8, 0.85: 9}
PAPER_D_RANGE_UM = (81.45, 81.67)
"""The spread of D over the paper's five runs (Table 4)."""
TRANSIENT_SECONDS = 1.0
"""Length of the from-rest RK45 run that shows how transients change D."""


DEFAULT_OUT = default_out("paper")
"""The default ``--out``, which git ignores; the committed results/paper needs ``--update``."""


@dataclass(frozen=True)
class Settings:
    """What one reproduction runs and where: the command line's flags, checked."""

    budget: int = 2000
    seeds: int = 3
    runs: int = 5
    out: Path = DEFAULT_OUT
    workers: int = 1
    scheduler: str | None = None
    fresh: bool = False
    progress: bool = True
    best_known_path: Path = BEST_KNOWN_PATH
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S
    worker_timeout: float = DEFAULT_WORKER_TIMEOUT_S
    job_timeout: float = DEFAULT_JOB_TIMEOUT_S


def cell_options(p_c: float, p_m: float) -> dict[str, float]:
    return {"p_c": p_c, "p_m": p_m}


def sweep_specs(
    settings: Settings, variant: str, version: str
) -> dict[tuple[float, float], list[JobSpec]]:
    """Seeds 0..S-1 for every (P_c, P_m) cell."""
    return {
        (p_c, p_m): [
            JobSpec(variant, seed, settings.budget, ENV_ID, version, cell_options(p_c, p_m))
            for seed in range(settings.seeds)
        ]
        for p_c in P_C
        for p_m in P_M
    }


def five_run_specs(settings: Settings, variant: str, version: str) -> list[JobSpec]:
    """Seeds 0..R-1 at the paper's cell: the sweep's runs of that cell are the same jobs."""
    options = cell_options(*FIVE_RUN_CELL)
    return [
        JobSpec(variant, seed, settings.budget, ENV_ID, version, options)
        for seed in range(settings.runs)
    ]


# --- physics facts for the report ----------------------------------------------------------


def table4_rows() -> list[dict[str, Any]]:
    """Per-mount peaks and D (µm) of each Table 4 design under this model (docs/model.md)."""
    from mount_env import PAPER_DESIGNS, mount_peaks, peak_displacement
    from mount_env.design import PAPER_TABLE_4_D_UM

    return [
        {
            "name": name,
            "paper_d_um": float(PAPER_TABLE_4_D_UM[name]),
            "mount_peaks_um": (np.asarray(mount_peaks(design)) * 1e6).tolist(),
            "d_um": float(peak_displacement(design)) * 1e6,
        }
        for name, design in PAPER_DESIGNS.items()
    ]


def mass_control_floor(samples: int = 4096) -> dict[str, float]:
    """The secondary shaking force, the block's mass-controlled response to it, and the modes.

    Well above the mount resonances the block moves as a free mass: the second-order inertia
    force of the four pistons, 4·m_rec·r·ω²·A₂ along X at 2ω, displaces the mass centre by
    F / (m (2ω)²) whatever the mounts are. This is why no mount layout gets far below it. The
    highest natural frequency of Table 4 and of random designs in the bounds shows how far above
    the resonances 2ω is.
    """
    from mount_env import PAPER_DESIGNS, PAPER_SPACE, natural_frequencies
    from mount_env import PAPER_ENGINE as engine

    a2 = engine.fourier_constants[0]
    omega = engine.speed_rad_s
    force = engine.n_cylinders * engine.reciprocating_mass_kg * engine.crank_radius_m
    force *= omega**2 * a2
    table4 = np.stack(list(PAPER_DESIGNS.values()))
    return {
        "force_n": force,
        "floor_um": force / (engine.mass_kg * (2.0 * omega) ** 2) * 1e6,
        "table4_top_mode_hz": float(np.max(natural_frequencies(table4))),
        "random_top_mode_hz": float(np.max(natural_frequencies(PAPER_SPACE.sample(0, samples)))),
        "random_samples": float(samples),
        "order_2_hz": 2.0 * omega / (2.0 * np.pi),
    }


def transient_peak_um(name: str = "paper-run-1", seconds: float = TRANSIENT_SECONDS) -> float:
    """D of an RK45 run from rest over ``seconds``: what a "specified period" from rest measures."""
    from mount_env import PAPER_DESIGNS, simulate_rk45

    result = simulate_rk45(PAPER_DESIGNS[name], duration_s=seconds, rtol=1e-7, atol=1e-11)
    return result.peak() * 1e6


# --- tables --------------------------------------------------------------------------------


def cell_summary(
    cells: Mapping[tuple[float, float], Sequence[Mapping[str, Any]]],
) -> dict[tuple[float, float], dict[str, float]]:
    """Median, quartiles and best of the final D of every cell."""
    out = {}
    for cell, runs in cells.items():
        values = np.array([r["best_value"] for r in runs])
        out[cell] = {
            "median": float(np.median(values)),
            "q25": float(np.percentile(values, 25)),
            "q75": float(np.percentile(values, 75)),
            "best": float(values.min()),
        }
    return out


def cell_ranks(summary: Mapping[tuple[float, float], Mapping[str, float]]) -> dict[tuple, int]:
    """Rank 1 for the lowest median final D; ties go to the best run, then to the grid order."""
    order = sorted(summary, key=lambda cell: (summary[cell]["median"], summary[cell]["best"]))
    return {cell: rank for rank, cell in enumerate(order, start=1)}


def best_cell(summary: Mapping[tuple[float, float], Mapping[str, float]]) -> tuple[float, float]:
    ranks = cell_ranks(summary)
    return min(ranks, key=ranks.__getitem__)


def cells_differ_p_value(
    cells: Mapping[tuple[float, float], Sequence[Mapping[str, Any]]],
) -> float | None:
    """Kruskal–Wallis p-value of final D across the cells: do P_c and P_m matter at all?

    None with one seed per cell or identical values, where the test says nothing.
    """
    from scipy.stats import kruskal

    groups = [[r["best_value"] for r in runs] for runs in cells.values()]
    if min(len(g) for g in groups) < 2:
        return None
    try:
        return float(kruskal(*groups).pvalue)
    except ValueError:
        return None


def pooled_comparison(pooled: Mapping[str, Sequence[float]]) -> str:
    """One sentence comparing the variants over all their sweep runs (median, best, rank-sum p)."""
    from scipy.stats import mannwhitneyu

    parts = [
        f"`{v}` median {np.median(x):.2f} µm, best {np.min(x):.2f} µm ({len(x)} runs)"
        for v, x in pooled.items()
    ]
    text = "Over all sweep runs: " + "; ".join(parts) + "."
    values = list(pooled.values())
    if len(values) == 2 and min(len(values[0]), len(values[1])) >= 2:
        p_value = float(mannwhitneyu(values[0], values[1], alternative="two-sided").pvalue)
        text += f" Two-sided Mann–Whitney rank-sum test between them: p = {p_value:.2g}."
    return text


def sweep_grid_table(summary: Mapping[tuple[float, float], Mapping[str, float]]) -> str:
    """Median final D [IQR] with P_c down and P_m across, as in the paper's Figs 6–9."""
    rows = [
        [
            f"{p_c:g}",
            *(
                f"{summary[p_c, p_m]['median']:.2f} "
                f"[{summary[p_c, p_m]['q25']:.2f}, {summary[p_c, p_m]['q75']:.2f}]"
                for p_m in P_M
            ),
        ]
        for p_c in P_C
    ]
    return simple_markdown_table(["P_c \\ P_m", *(f"{p_m:g}" for p_m in P_M)], rows)


def side_by_side_table(summaries: Mapping[str, Mapping[tuple[float, float], Any]]) -> str:
    """Median and best final D of every cell for every variant, with each variant's rank."""
    ranks = {variant: cell_ranks(s) for variant, s in summaries.items()}
    headers = ["P_c", "P_m"]
    for variant in summaries:
        headers += [f"{variant} median D (µm)", f"{variant} best D (µm)", f"{variant} rank"]
    rows = []
    for p_c in P_C:
        for p_m in P_M:
            row = [f"{p_c:g}", f"{p_m:g}"]
            for variant, s in summaries.items():
                cell = s[p_c, p_m]
                row += [
                    f"{cell['median']:.2f}",
                    f"{cell['best']:.2f}",
                    str(ranks[variant][p_c, p_m]),
                ]
            rows.append(row)
    return simple_markdown_table(headers, rows)


def design_table(records: Sequence[Mapping[str, Any]]) -> tuple[str, list[float]]:
    """Table 4 of our runs: positions in cm, angles in degrees, D in µm (one column per run).

    D is the stored best and is re-evaluated from the stored design, so the table checks itself.
    """
    from mount_env import PAPER_SPACE, peak_displacement

    designs = np.array([r["best_design"] for r in records], dtype=float)
    stored = np.array([r["best_value"] for r in records])
    again = np.array([float(peak_displacement(d)) * 1e6 for d in designs])
    mismatch = np.abs(again - stored) > 1e-6 * stored
    if np.any(mismatch):
        print(
            f"warning: stored D of run(s) {list(np.flatnonzero(mismatch) + 1)} differs from a "
            "re-evaluation of the stored design; the table shows the stored D",
            file=sys.stderr,
        )
    rows = []
    for index, name in enumerate(PAPER_SPACE.names):
        unit = PAPER_SPACE.units[index]
        scale, label = (100.0, f"{name} (cm)") if unit == "m" else (1.0, f"{name} (°)")
        rows.append([label, *(f"{v * scale:.1f}" for v in designs[:, index])])
    rows.append(["**D (µm)**", *(f"**{v:.2f}**" for v in stored)])
    headers = ["run (seed)", *(f"{i + 1} ({r['seed']})" for i, r in enumerate(records))]
    return simple_markdown_table(headers, rows), stored.tolist()


def table4_table(rows: Sequence[Mapping[str, Any]]) -> str:
    body = [
        [
            row["name"],
            *(f"{v:.2f}" for v in row["mount_peaks_um"]),
            f"{row['d_um']:.2f}",
            f"{row['paper_d_um']:.2f}",
            f"{row['d_um'] - row['paper_d_um']:+.2f}",
        ]
        for row in rows
    ]
    n = len(rows[0]["mount_peaks_um"])
    headers = [
        "design",
        *(f"D_{i + 1} (µm)" for i in range(n)),
        "D here (µm)",
        "D paper (µm)",
        "here − paper",
    ]
    return simple_markdown_table(headers, body)


# --- plots ---------------------------------------------------------------------------------


def sweep_plot_name(variant: str, p_c: float) -> str:
    return f"fig{FIGURE_OF_P_C[p_c]}_pc{p_c:g}_{variant}.png"


def five_run_plot_name(variant: str) -> str:
    return f"fig10_pc{FIVE_RUN_CELL[0]:g}_pm{FIVE_RUN_CELL[1]:g}_{variant}.png"


def write_plots(
    out: Path,
    settings: Settings,
    variant: str,
    cells: Mapping[tuple[float, float], Sequence[Mapping[str, Any]]],
    five: Sequence[Mapping[str, Any]],
    best_known_um: float | None,
) -> None:
    """Figs 6–9 (one curve per P_m, median and IQR over seeds) and Fig. 10 (one curve per run)."""
    for p_c in P_C:
        runs = [r for p_m in P_M for r in cells[p_c, p_m]]
        plot_convergence(
            out / sweep_plot_name(variant, p_c),
            regroup(runs, lambda r: f"P_m = {r['options']['p_m']:g}"),
            settings.budget,
            best_known=best_known_um,
            title=f"Fig. {FIGURE_OF_P_C[p_c]}: {variant}, P_c = {p_c:g} "
            f"(median and IQR over {settings.seeds} seed(s))",
            label_of=lambda name, group: (
                f"{name}: final median {np.median([g['best_value'] for g in group]):.2f} µm"
            ),
        )
    plot_convergence(
        out / five_run_plot_name(variant),
        regroup(five, lambda r: f"run {r['seed'] + 1} (seed {r['seed']})"),
        settings.budget,
        best_known=best_known_um,
        title=f"Fig. 10: {variant}, P_c = {FIVE_RUN_CELL[0]:g}, P_m = {FIVE_RUN_CELL[1]:g}, "
        f"{len(five)} runs",
        label_of=lambda name, group: f"{name}: {group[0]['best_value']:.2f} µm",
    )


# --- the experiment ------------------------------------------------------------------------


def run(settings: Settings) -> dict[str, Any]:
    """Run what is missing, then rebuild every plot and table from the store.

    The best-known file and the output folder are checked first; the folder stays locked until
    the report is written.
    """
    out = settings.out
    version = _version()
    sweeps = {v: sweep_specs(settings, v, version) for v in VARIANTS}
    fives = {v: five_run_specs(settings, v, version) for v in VARIANTS}
    wanted = [s for v in VARIANTS for specs in sweeps[v].values() for s in specs] + [
        s for v in VARIANTS for s in fives[v]
    ]
    unique = list({spec.key: spec for spec in wanted}.values())
    best_known = load_best_known(ENV_ID, settings.best_known_path)
    with open_output(out, "--out") as store:
        report = execute_in(store, unique, description="paper", **execution_of(settings))
        return _report(settings, sweeps, fives, report, best_known)


def _report(
    settings: Settings,
    sweeps: Mapping[str, Mapping[tuple[float, float], Sequence[JobSpec]]],
    fives: Mapping[str, Sequence[JobSpec]],
    report: Any,
    best_known: dict[str, Any] | None,
) -> dict[str, Any]:
    """Every plot and OUT/paper.md from the stored runs."""
    out = settings.out
    by_key = {r["key"]: r for r in report.records}
    best_known_um = None if best_known is None else float(best_known["D_um"])
    summaries, five_records, five_tables, p_values, pooled = {}, {}, {}, {}, {}
    for variant in VARIANTS:
        cells = {cell: [by_key[s.key] for s in specs] for cell, specs in sweeps[variant].items()}
        five_records[variant] = [by_key[s.key] for s in fives[variant]]
        summaries[variant] = cell_summary(cells)
        p_values[variant] = cells_differ_p_value(cells)
        pooled[variant] = [r["best_value"] for runs in cells.values() for r in runs]
        five_tables[variant] = design_table(five_records[variant])
        write_plots(out, settings, variant, cells, five_records[variant], best_known_um)

    facts = Facts(
        table4=table4_rows(),
        floor=mass_control_floor(),
        transient_um=transient_peak_um(),
        best_known=best_known,
    )
    headline = headline_table(facts, five_records)
    text = paper_markdown(
        settings,
        facts,
        summaries,
        p_values,
        pooled,
        five_tables,
        headline,
    )
    prov = result_provenance()
    atomic_write_text(out / "paper.md", text.rstrip("\n") + "\n\n" + provenance.markdown(prov))
    return {
        "ran": report.ran,
        "skipped": report.skipped,
        "headline": headline,
        "facts": facts,
        "summaries": summaries,
        "five_records": five_records,
    }


@dataclass(frozen=True)
class Facts:
    """The physics behind the report's comparison with the paper, computed, never typed in."""

    table4: list[dict[str, Any]]
    floor: dict[str, float]
    transient_um: float
    best_known: dict[str, Any] | None

    @property
    def best_known_um(self) -> float | None:
        return None if self.best_known is None else float(self.best_known["D_um"])

    @property
    def table4_range_um(self) -> tuple[float, float]:
        values = [row["d_um"] for row in self.table4]
        return min(values), max(values)


def headline_table(facts: Facts, five: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """Our D next to the paper's: the numbers a reader wants first."""
    low, high = facts.table4_range_um
    rows = [
        ["paper, Table 4 (its own model)", f"{PAPER_D_RANGE_UM[0]:.2f}–{PAPER_D_RANGE_UM[1]:.2f}"],
        ["Table 4 designs under this model (docs/model.md)", f"{low:.2f}–{high:.2f}"],
    ]
    for variant, records in five.items():
        values = np.array([r["best_value"] for r in records])
        rows.append(
            [
                f"our {len(records)} runs of {variant} at P_c = {FIVE_RUN_CELL[0]:g}, "
                f"P_m = {FIVE_RUN_CELL[1]:g}: best (median, worst)",
                f"{values.min():.2f} ({np.median(values):.2f}, {values.max():.2f})",
            ]
        )
    if facts.best_known_um is not None:
        rows.append(
            [
                "best known (long CMA-ES search, mount_env/problems/data/best_known.json)",
                f"{facts.best_known_um:.2f}",
            ]
        )
    rows.append(
        ["free-mass response to the 2ω force, F₂ / (m (2ω)²)", f"{facts.floor['floor_um']:.2f}"]
    )
    return simple_markdown_table(["D (µm)", "value"], rows)


def _kruskal_sentence(p_value: float | None) -> str:
    if p_value is None:
        return "(Too few seeds per cell for a test of whether the cells differ.)"
    verdict = (
        "the cells differ beyond seed noise"
        if p_value < 0.05
        else "the seeds cannot tell the cells apart"
    )
    return f"Kruskal–Wallis test of final D across the cells: p = {p_value:.2g} ({verdict})."


def why_they_differ(facts: Facts) -> str:
    """The paragraph on the gap to the paper's 81 µm, with every number computed here."""
    low, high = facts.table4_range_um
    floor = facts.floor
    best_known = ""
    if facts.best_known is not None:
        starts = facts.best_known.get("all_starts_D_um") or [facts.best_known_um]
        best_known = (
            f" The best D known for this model is {facts.best_known_um:.2f} µm: a long CMA-ES "
            "search (`mount_env/problems/data/best_known.json`) ended there from "
            f"{len(starts)} start(s), all "
            f"within {max(starts) - min(starts):.4f} µm of each other."
        )
    return (
        "Under this model (docs/model.md) the paper's own Table 4 designs give "
        f"{low:.1f}–{high:.1f} µm, "
        f"not {PAPER_D_RANGE_UM[0]:.2f}–{PAPER_D_RANGE_UM[1]:.2f} µm, so the gap lies in the "
        f"model, not in the optimiser.{best_known} The floor is set by mass control: the highest "
        f"mount mode is {floor['table4_top_mode_hz']:.1f} Hz for the Table 4 designs (at most "
        f"{floor['random_top_mode_hz']:.1f} Hz over {floor['random_samples']:.0f} random designs "
        f"in the bounds), far below the second engine order at {floor['order_2_hz']:.1f} Hz. "
        "There the block answers the secondary shaking force 4·m_rec·r·ω²·A₂ = "
        f"{floor['force_n'] / 1000:.2f} kN as a free mass, with F / (m (2ω)²) = "
        f"{floor['floor_um']:.1f} µm at the mass centre whatever the mounts do; the mount layout "
        "changes D only through the rotations it lets the block make, which move the mount "
        "points by more or less than the mass centre. The paper's model differs: "
        "it leaves the inertia and the damping unstated (docs/model.md §2 assumes them, with the "
        "other *assumed* values), its eq (5) divides the forces by the mass alone "
        "(translation only), "
        'and it integrates Runge–Kutta from rest over a "specified period", which includes the '
        f"transients (from rest, Table 4 run 1 peaks at {facts.transient_um:.0f} µm within "
        f"{TRANSIENT_SECONDS:g} s here, against {facts.table4[0]['d_um']:.1f} µm in steady "
        "state). So 81 µm is not reachable under this model; what can be compared with the paper "
        "is the shape of the convergence and the ranking of the control parameters, not the "
        "level of D.\n"
    )


def paper_markdown(
    settings: Settings,
    facts: Facts,
    summaries: Mapping[str, Mapping[tuple[float, float], Mapping[str, float]]],
    p_values: Mapping[str, float | None],
    pooled: Mapping[str, Sequence[float]],
    five_tables: Mapping[str, tuple[str, list[float]]],
    headline: str,
) -> str:
    """OUT/paper.md: the headline, every table and a link to every plot.

    Only what the runs determine (how many were run now or taken from the store goes to stderr):
    a rebuild from the same runs writes the same file.
    """
    p_c5, p_m5 = FIVE_RUN_CELL
    lines = [
        f"# The paper's experiment on `{ENV_ID}`",
        "",
        f"- budget {settings.budget} evaluations per run; seeds 0–{settings.seeds - 1} per sweep "
        f"cell; {settings.runs} runs (seeds 0–{settings.runs - 1}) at P_c = {p_c5:g}, "
        f"P_m = {p_m5:g}, of which the first ones are the sweep's runs of that cell; "
        f"mount-env {_version()}",
        "- `aca` is the algorithm as the paper states it, `aca-sym` the corrected variant "
        "(docs/model.md §8)",
        "",
        "## Headline",
        "",
        headline,
        "## 1. The Table 4 designs under this model (docs/model.md)",
        "",
        "Positions and orientation angles as printed in Table 4, lead angles 0 (docs/model.md §6). "
        "D_i is the steady-state peak of mount i, D = max_i D_i.",
        "",
        table4_table(facts.table4),
    ]
    section = 2
    for variant in VARIANTS:
        s = summaries[variant]
        cell = best_cell(s)
        lines += [
            f"## {section}. P_c × P_m sweep of `{variant}` (Figs 6–9)",
            "",
            f"Median final D (µm) [interquartile range] over {settings.seeds} seed(s). Best cell: "
            f"P_c = {cell[0]:g}, P_m = {cell[1]:g} ({s[cell]['median']:.2f} µm); the paper's "
            f"P_c = {p_c5:g}, P_m = {p_m5:g} ranks {cell_ranks(s)[FIVE_RUN_CELL]} of {len(s)}. "
            f"{_kruskal_sentence(p_values[variant])} The cells share seeds 0–"
            f"{settings.seeds - 1}, so their first colony of ants is the same.",
            "",
            sweep_grid_table(s),
            *(
                f"![Fig. {FIGURE_OF_P_C[p_c]} {variant}]({sweep_plot_name(variant, p_c)})\n"
                for p_c in P_C
            ),
        ]
        section += 1
    best = {variant: best_cell(s) for variant, s in summaries.items()}
    lines += [
        f"## {section}. Paper-literal and corrected algorithm side by side",
        "",
        "Best cell per variant: "
        + "; ".join(f"`{v}` P_c = {c[0]:g}, P_m = {c[1]:g}" for v, c in best.items())
        + ". Rank 1 is the lowest median final D (ties by the best run, then by order). With a "
        "few seeds per cell, nearby ranks are within the seed-to-seed spread.",
        "",
        pooled_comparison(pooled),
        "",
        side_by_side_table(summaries),
    ]
    section += 1
    for variant in VARIANTS:
        table, values = five_tables[variant]
        lines += [
            f"## {section}. Repeated runs of `{variant}` at P_c = {p_c5:g}, P_m = {p_m5:g} "
            f"(Fig. 10, Table 4): {len(values)} runs",
            "",
            f"Best D {min(values):.2f} µm, range {min(values):.2f}–{max(values):.2f} µm "
            f"(the paper: {PAPER_D_RANGE_UM[0]:.2f}–{PAPER_D_RANGE_UM[1]:.2f} µm). Positions in "
            "cm, orientation and lead angles in degrees; D is the stored best of each run, which "
            "equals a re-evaluation of its design.",
            "",
            f"![Fig. 10 {variant}]({five_run_plot_name(variant)})",
            "",
            table,
        ]
        section += 1
    lines += [f"## {section}. Why our numbers differ from the paper's", "", why_they_differ(facts)]
    return "\n".join(lines)


# --- command line --------------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> Settings | VerifySettings:
    defaults = Settings()
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog="experiments/reproduce_paper.py",
        description="Reproduce the paper's ACA experiment (Figs 6-10, Table 4) for aca and "
        "aca-sym, resumably; writes OUT/paper.md, the PNG plots and OUT/runs.jsonl.",
    )
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help=f"objective evaluations per run, >= 1 (default {defaults.budget})",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="runs per (P_c, P_m) cell of the sweep, seeds 0..N-1, >= 1 "
        f"(default {defaults.seeds})",
    )
    parser.add_argument(
        "--runs",
        type=int,
        default=None,
        help="runs at P_c = 0.8, P_m = 0.05 for Fig. 10 and Table 4, seeds 0..N-1, >= 1 "
        f"(default {defaults.runs}, as in the paper)",
    )
    parser.add_argument(
        "--out",
        type=out_path,
        default=None,
        help=f"output folder for runs.jsonl, paper.md and the plots (default {defaults.out}; "
        "committed results such as results/paper need --update)",
    )
    add_update_flag(parser)
    parser.add_argument(
        "--verify",
        type=out_path,
        metavar="DIR",
        help="rerun the reproduction committed in DIR (e.g. results/paper) with the settings its "
        "paper.md states, into --verify-out, and check it: where DIR's provenance gives the "
        "versions and platform found here every line of paper.md must be equal; otherwise the "
        f"Table 4 designs within {PAPER_ROUNDING:g} µm and each repeated-runs D row by the exact "
        f"two-sided rank-sum test, p >= {Tolerances().rank_sum_alpha:g} (the 3-run sweep cells are "
        "not checked). Exit 0 when it agrees, 1 with the differences listed",
    )
    parser.add_argument(
        "--verify-out",
        type=out_path,
        metavar="DIR",
        help="where the rerun of --verify writes (default out/verify/<name of DIR>, git-ignored)",
    )
    add_execution_arguments(parser)
    args = parser.parse_args(argv)
    execution = execution_settings(args)
    if args.verify is not None:
        return _verify_settings(args, execution)
    if args.verify_out is not None:
        raise ValueError(f"--verify-out ({args.verify_out}) needs --verify DIR")
    return Settings(
        budget=positive_flag("--budget", defaults.budget if args.budget is None else args.budget),
        seeds=positive_flag("--seeds", defaults.seeds if args.seeds is None else args.seeds),
        runs=positive_flag("--runs", defaults.runs if args.runs is None else args.runs),
        out=resolve_out(args.out, defaults.out, args.update),
        **execution,
    )


@dataclass(frozen=True)
class VerifySettings:
    """``--verify``: rerun the reproduction committed in ``committed`` into ``out``, then check."""

    committed: Path
    out: Path
    execution: Mapping[str, Any]


_HEADER = re.compile(
    r"- budget (\d+) evaluations per run; seeds 0–(\d+) per sweep cell; (\d+) runs"
)


def _verify_settings(args: argparse.Namespace, execution: Mapping[str, Any]) -> VerifySettings:
    given = [
        flag
        for flag, value in (
            ("--budget", args.budget),
            ("--seeds", args.seeds),
            ("--runs", args.runs),
            ("--out", args.out),
        )
        if value is not None
    ]
    if given:
        raise ValueError(
            f"--verify {args.verify} reruns with the settings its paper.md states; drop "
            + ", ".join(given)
        )
    committed = Path(args.verify)
    if not (committed / "paper.md").is_file():
        raise ValueError(f"--verify {committed}: no paper.md (not a reproduce_paper.py result)")
    out = (
        Path("out/verify") / committed.resolve().name
        if args.verify_out is None
        else args.verify_out
    )
    if out.resolve() == committed.resolve() or committed.resolve() in out.resolve().parents:
        raise ValueError(
            f"--verify-out {out} is inside the committed folder {committed}; the rerun must not "
            "write into it"
        )
    return VerifySettings(committed, out, dict(execution))


def verify(settings: VerifySettings) -> tuple[bool, str]:
    """Rerun the committed reproduction and check its paper.md: (every check agrees, report),
    the report also written to ``OUT/verify.md``."""
    from . import provenance
    from . import verify as checks_lib

    committed_md = (settings.committed / "paper.md").read_text(encoding="utf-8")
    found = _HEADER.search(committed_md)
    if found is None:
        raise ValueError(
            f"{settings.committed / 'paper.md'}: cannot read its budget, seeds and runs"
        )
    budget, seeds, runs = int(found.group(1)), int(found.group(2)) + 1, int(found.group(3))
    run(Settings(budget=budget, seeds=seeds, runs=runs, out=settings.out, **settings.execution))
    rerun_md = (settings.out / "paper.md").read_text(encoding="utf-8")
    here = {"versions": provenance.package_versions(), "platform": provenance.platform_info()}
    why = checks_lib.exact_mode(checks_lib.read_provenance(settings.committed), here)
    if why:
        found_checks = checks_lib.check_paper(committed_md, rerun_md)
        preamble = [
            "Mode: **tolerance**, because:",
            "",
            *(f"- {w}" for w in why),
            "",
            f"Tolerances: the Table 4 designs are deterministic, every D within {PAPER_ROUNDING:g} "
            "µm (paper.md rounds to 2 decimals); each repeated-runs D row by the exact two-sided "
            f"rank-sum test, p ≥ {Tolerances().rank_sum_alpha:g}. The sweep cells (3 runs, "
            "median [IQR] only) are not checked.",
        ]
    else:
        found_checks = checks_lib.check_lines_exact(committed_md, rerun_md, "paper.md")
        preamble = ["Mode: **exact**: every line of paper.md (but its provenance) must be equal."]
    text = checks_lib.render(
        found_checks, committed=settings.committed, rerun=settings.out, preamble=preamble
    )
    atomic_write_text(settings.out / "verify.md", text)
    return all(c.ok for c in found_checks), text


def main(argv: list[str] | None = None) -> int:
    return verifying_main(
        parse_args,
        VerifySettings,
        verify,
        run,
        lambda result: result["headline"],
        argv,
        "experiments/reproduce_paper.py",
    )
