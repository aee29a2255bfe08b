"""Does a rerun agree with a committed comparison? Table by table, exactly or within tolerances.

A committed table is a claim about what its command gives. On the machine and versions that made
it (:func:`mount_env.benchmark.provenance.compare` finds no difference) the claim is exact: every
number of the rerun must equal the committed one. Anywhere else floating point takes other paths
and a stochastic optimiser's runs are other draws of the same distribution, so the rerun is held
to statistical tolerances instead (:class:`Tolerances`, stated in every report).

Everything here is pure: it reads committed text, compares parsed tables and renders the verdict;
running the rerun is the caller's (``compare.py --verify``).
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import fisher_exact, mannwhitneyu, rankdata

from . import provenance as provenance_lib

__all__ = [
    "BEST_KNOWN_RTOL",
    "Check",
    "CommittedComparison",
    "Tolerances",
    "check_best_known",
    "check_exact",
    "check_lines_exact",
    "check_paper",
    "check_tolerance",
    "exact_mode",
    "mean_ranks",
    "rank_sum_p",
    "read_committed",
    "read_provenance",
    "read_table",
    "render",
    "section_rows",
    "without_provenance",
]

Key = tuple[str, str]
"""(table, optimiser): a table is a problem of the suite, or the one target of a comparison."""


@dataclass(frozen=True)
class Tolerances:
    """How far a rerun on another machine or other versions may move and still agree.

    Five runs per optimiser cannot tell small shifts apart, so each check is set to raise a false
    alarm rarely when the rerun's runs come from the same distribution as the committed ones.
    """

    rank_sum_alpha: float = 0.01
    """Per (table, optimiser), with the committed runs' values: the exact two-sided rank-sum
    (Mann–Whitney) permutation test of committed against rerun values must give p ≥ this. With
    5 runs a side only a complete separation fails (p = 2/252 ≈ 0.0079)."""
    iqr_fence: float = 3.0
    """Without the committed runs' values (older tables): the rerun median must lie in the
    committed [q25 − f·IQR, q75 + f·IQR]. The bare IQR (f = 0) is no test at 5 runs: two 5-run
    samples of one distribution put a median outside the other's IQR about half the time; f = 3
    does so 4–6 % of the time (normal, exponential, lognormal, t₃)."""
    feasible_alpha: float = 0.01
    """The share of runs that found a feasible design: the two-sided Fisher exact test of the
    committed against the rerun counts must give p ≥ this (at 5 runs a side only 0/5 against
    5/5 fails)."""
    constant_rtol: float = 1e-6
    """The table's constants that no optimiser makes (target, best known, random-design median)
    to this relative tolerance; counts (runs, dim, budget) exactly."""

    def describe(self) -> list[str]:
        """One line per check, as the report and ``--help`` state them."""
        return [
            "per optimiser, with the committed runs' values: exact two-sided rank-sum "
            f"permutation test of committed vs rerun values, p ≥ {self.rank_sum_alpha:g}",
            "per optimiser, without them: rerun median inside the committed IQR widened by "
            f"{self.iqr_fence:g} IQR each side (a median of +inf on one side only is left to "
            "the feasible share)",
            "per optimiser: feasible share, two-sided Fisher exact test of the counts, "
            f"p ≥ {self.feasible_alpha:g}",
            "per optimiser (suite): mean rank over the problems moves by at most the committed "
            "Nemenyi critical difference (α = 0.05)",
            f"per table: target, best known and random-design median within {self.constant_rtol:g}"
            " relative; runs, dim and budget equal; the same optimisers",
        ]


@dataclass(frozen=True)
class Check:
    """One line of the verdict."""

    table: str
    check: str
    committed: str
    rerun: str
    ok: bool


# --- reading committed results -------------------------------------------------------------


def _number(text: str) -> float | None:
    text = text.strip()
    if text == "":
        return None
    return float(text)


_COUNTS = ("runs", "dim", "budget")


def read_table(text: str) -> dict[Key, dict[str, Any]]:
    """A comparison's ``results.csv`` → {(table, optimiser): row}, numbers parsed.

    A suite's csv names its table in ``problem``; a one-target csv in ``env_id``. The column
    ``run_values`` (each run's value, space-separated) becomes a tuple; tables written before it
    existed have none.
    """
    rows = list(csv.DictReader(io.StringIO(text)))
    out: dict[Key, dict[str, Any]] = {}
    for row in rows:
        table = row.get("problem") or row.get("env_id") or ""
        parsed: dict[str, Any] = {}
        for name, value in row.items():
            if name in ("problem", "env_id", "optimizer"):
                parsed[name] = value
            elif name in _COUNTS and value.strip():
                parsed[name] = int(float(value))
            elif name == "run_values":
                parsed[name] = tuple(float(v) for v in value.split()) if value else ()
            else:
                try:
                    parsed[name] = _number(value)
                except ValueError:
                    parsed[name] = value
        key = (table, row["optimizer"])
        if key in out:
            raise ValueError(f"results.csv lists {row['optimizer']!r} on {table!r} twice")
        out[key] = parsed
    return out


@dataclass(frozen=True)
class CommittedComparison:
    """What a rerun needs from a committed comparison folder: its settings, read from its
    ``results.md``/``results.csv`` (the same flags give the same jobs)."""

    suite: bool
    optimizers: tuple[str, ...]
    seeds: int
    problems: tuple[str, ...] = ()
    """The suite's problems (empty for one target)."""
    env_id: str = ""
    problem: str = ""
    """The one target: an environment id, or a problem name."""
    budget: int | None = None
    budget_per_dim: int | None = None

    def argv(self) -> list[str]:
        """The flags of ``compare.py`` that rerun it (without ``--out`` and execution flags)."""
        args = ["--optimizers", ",".join(self.optimizers), "--seeds", str(self.seeds)]
        if self.budget_per_dim is not None:
            args += ["--budget-per-dim", str(self.budget_per_dim)]
        else:
            args += ["--budget", str(self.budget)]
        if self.suite:
            return ["--problems", ",".join(self.problems), *args]
        if self.problem:
            return ["--problem", self.problem, *args]
        return ["--env", self.env_id, *args]


def _backticked(line: str) -> tuple[str, ...]:
    return tuple(re.findall(r"`([^`]+)`", line))


def _line(md: str, prefix: str, where: Path) -> str:
    for line in md.splitlines():
        if line.startswith(prefix):
            return line
    raise ValueError(f"{where}: no line starting {prefix!r}; is this a compare.py result?")


def _seeds(line: str, where: Path) -> int:
    found = re.search(r"seeds 0–(\d+)", line)
    if not found:
        raise ValueError(f"{where}: cannot read the seeds from {line!r}")
    return int(found.group(1)) + 1


def read_committed(folder: Path) -> CommittedComparison:
    """The settings of the comparison committed in ``folder`` (ValueError naming what is
    missing)."""
    folder = Path(folder)
    md_path, csv_path = folder / "results.md", folder / "results.csv"
    for path in (md_path, csv_path):
        if not path.is_file():
            raise ValueError(f"--verify {folder}: no {path.name} (not a compare.py result folder)")
    md = md_path.read_text(encoding="utf-8")
    table = read_table(csv_path.read_text(encoding="utf-8"))
    if not table:
        raise ValueError(f"--verify {folder}: {csv_path.name} has no rows")
    budget_line = _line(md, "- budget:", md_path)
    seeds = _seeds(budget_line, md_path)
    per_dim = re.search(r"budget: (\d+) × dim", budget_line)
    fixed = re.search(r"budget: (\d+) evaluations per run", budget_line)
    if per_dim is None and fixed is None:
        raise ValueError(f"{md_path}: cannot read the budget from {budget_line!r}")
    budget = {
        "budget_per_dim": int(per_dim.group(1)) if per_dim else None,
        "budget": int(fixed.group(1)) if fixed and not per_dim else None,
    }
    if md.startswith("# Optimiser comparison on the problem suite"):
        problems = _backticked(_line(md, "- problems:", md_path).split(" (")[0])
        configs = _backticked(_line(md, "- configurations:", md_path))
        return CommittedComparison(True, configs, seeds, problems=problems, **budget)
    title = md.splitlines()[0]
    target = re.match(r"# Optimiser comparison on (problem )?`([^`]+)`", title)
    if target is None:
        raise ValueError(f"{md_path}: cannot read the target from {title!r}")
    optimizers = tuple(dict.fromkeys(opt for _, opt in table))
    if target.group(1):
        return CommittedComparison(False, optimizers, seeds, problem=target.group(2), **budget)
    return CommittedComparison(False, optimizers, seeds, env_id=target.group(2), **budget)


_PLATFORM = re.compile(r"- platform: (.*), (\S+) logical cores, (.*), Python (\S+)\s*$")


def read_provenance(folder: Path) -> dict[str, Any] | None:
    """The committed provenance (:func:`provenance.collect`'s dict), or None when it has none.

    Looked for in ``provenance.json``, in ``results.json``'s ``provenance`` field, then in the
    ``## Provenance`` section of ``results.md`` or ``paper.md`` (versions, CPU and Python).
    """
    folder = Path(folder)
    for name, field in (("provenance.json", None), ("results.json", "provenance")):
        path = folder / name
        if path.is_file():
            data = json.loads(path.read_text(encoding="utf-8"))
            data = data.get(field) if field and isinstance(data, dict) else data
            if isinstance(data, dict) and "versions" in data:
                return data
    md_path = next((folder / n for n in ("results.md", "paper.md") if (folder / n).is_file()), None)
    if md_path is None:
        return None
    md = md_path.read_text(encoding="utf-8")
    if "## Provenance" not in md:
        return None
    section = md.split("## Provenance", 1)[1]
    prov: dict[str, Any] = {"versions": {}, "platform": {}}
    for line in section.splitlines():
        if line.startswith("- versions:"):
            for item in line.split(":", 1)[1].split(","):
                parts = item.split()
                if len(parts) == 2:
                    prov["versions"][parts[0]] = parts[1]
        elif found := _PLATFORM.match(line):
            prov["platform"] = {"cpu": found.group(1), "python": found.group(4)}
        elif line.startswith("## "):
            break
    return prov


def exact_mode(committed: Mapping[str, Any] | None, current: Mapping[str, Any]) -> list[str]:
    """Why an exact agreement cannot be asked for (empty: it can).

    No committed provenance means versions and platform unknown. A provenance read from a
    ``results.md`` lacks some platform fields; only those it records are compared. Versions of
    packages the committed provenance does not list are not compared either.
    """
    if committed is None:
        return ["the committed result records no provenance (versions and platform unknown)"]
    versions, plat = current.get("versions", {}), current.get("platform", {})
    here = {
        "versions": {k: versions.get(k) for k in committed.get("versions", {})},
        "platform": {k: plat.get(k) for k in committed.get("platform", {})},
    }
    return provenance_lib.compare(committed, here)


# --- checks ----------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    if value is None:
        return "—"
    if isinstance(value, tuple):
        return " ".join(_fmt(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _same(a: Any, b: Any) -> bool:
    """Equal, to the bit for floats (NaN equals NaN)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def _key_checks(committed: Mapping[Key, Any], rerun: Mapping[Key, Any]) -> list[Check]:
    checks = []
    for key in sorted(set(committed) - set(rerun)):
        checks.append(Check(key[0], f"{key[1]}: row", "present", "missing", False))
    for key in sorted(set(rerun) - set(committed)):
        checks.append(Check(key[0], f"{key[1]}: row", "missing", "present", False))
    return checks


def check_exact(
    committed: Mapping[Key, Mapping[str, Any]], rerun: Mapping[Key, Mapping[str, Any]]
) -> list[Check]:
    """Every cell of every row must be equal, floats to the last bit: one check per row (the
    cells that differ named in it)."""
    checks = _key_checks(committed, rerun)
    for key in [k for k in committed if k in rerun]:
        a, b = committed[key], rerun[key]
        differ = [
            name
            for name in sorted(set(a) | set(b))
            if name in a and not _same(a[name], b.get(name))
        ]
        if not differ:
            checks.append(Check(key[0], f"{key[1]}: every cell equal", "", "", True))
        for name in differ:
            checks.append(
                Check(key[0], f"{key[1]}: {name}", _fmt(a.get(name)), _fmt(b.get(name)), False)
            )
    return checks


def rank_sum_p(a: Sequence[float], b: Sequence[float], max_exact: int = 200_000) -> float:
    """Two-sided permutation p-value of the rank-sum difference between ``a`` and ``b``.

    Exact (every split of the pooled runs) up to ``max_exact`` splits; ties and +inf values are
    ranked with averaged ranks, so runs without a feasible design count as tied worst. Larger
    samples use the normal approximation of the Mann–Whitney statistic.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.size == 0 or y.size == 0:
        raise ValueError(f"rank_sum_p needs runs on both sides, got {x.size} and {y.size}")
    ranks = rankdata(np.concatenate([x, y]))
    n, total = x.size, ranks.size
    expected = n * (total + 1) / 2.0
    observed = abs(ranks[:n].sum() - expected)
    if math.comb(total, n) <= max_exact:
        splits = np.array(list(itertools.combinations(range(total), n)))
        sums = np.abs(ranks[splits].sum(axis=1) - expected)
        return float(np.mean(sums >= observed - 1e-9))
    return float(mannwhitneyu(x, y, alternative="two-sided").pvalue)


def _inside_fence(row: Mapping[str, Any], median: float, fence: float) -> tuple[bool, str]:
    q25, q75 = float(row["q25_value"]), float(row["q75_value"])
    committed_median = float(row["median_value"])
    if math.isinf(committed_median) != math.isinf(median):
        return True, "one median is +inf: judged by the feasible share"
    if math.isinf(committed_median):
        return True, "both +inf"
    width = q75 - q25
    low = -math.inf if math.isinf(width) else q25 - fence * width
    high = math.inf if math.isinf(width) else q75 + fence * width
    return low <= median <= high, f"[{low:.6g}, {high:.6g}]"


def mean_ranks(table: Mapping[Key, Mapping[str, Any]]) -> dict[str, float]:
    """Each optimiser's mean over the tables of its rank by median (1 = best, ties averaged),
    as the suite's ranking; only optimisers present in every table."""
    tables = list(dict.fromkeys(t for t, _ in table))
    names = list(dict.fromkeys(o for _, o in table))
    names = [o for o in names if all((t, o) in table for t in tables)]
    if not tables or not names:
        return {}
    scores = np.array([[float(table[(t, o)]["median_value"]) for o in names] for t in tables])
    ranks = rankdata(scores, axis=1).mean(axis=0)
    return {o: float(r) for o, r in zip(names, ranks, strict=True)}


def check_tolerance(
    committed: Mapping[Key, Mapping[str, Any]],
    rerun: Mapping[Key, Mapping[str, Any]],
    tolerances: Tolerances = Tolerances(),
    critical_difference: float | None = None,
) -> list[Check]:
    """The statistical checks of :class:`Tolerances`, one line each.

    ``critical_difference`` is the committed ranking's Nemenyi CD; None skips the rank check
    (a one-target comparison has no ranking).
    """
    tol = tolerances
    checks = _key_checks(committed, rerun)
    tables = list(dict.fromkeys(t for t, _ in committed))
    for table in tables:
        keys = [k for k in committed if k[0] == table and k in rerun]
        if not keys:
            continue
        first_a, first_b = committed[keys[0]], rerun[keys[0]]
        for name in ("runs", "dim", "budget"):
            for key in keys if name == "runs" else keys[:1]:
                if name in committed[key]:
                    a, b = committed[key][name], rerun[key].get(name)
                    label = f"{key[1]}: runs" if name == "runs" else name
                    checks.append(Check(table, label, _fmt(a), _fmt(b), _same(a, b)))
        for name in ("target_value", "best_known_value", "random_median", "centre_value"):
            a, b = first_a.get(name), first_b.get(name)
            if a is None and b is None:
                continue
            ok = a is not None and b is not None and math.isclose(a, b, rel_tol=tol.constant_rtol)
            checks.append(Check(table, name, _fmt(a), _fmt(b), ok))
        for key in keys:
            a, b = committed[key], rerun[key]
            optimiser = key[1]
            values_a, values_b = a.get("run_values") or (), b.get("run_values") or ()
            if values_a and values_b:
                p = rank_sum_p(values_a, values_b)
                checks.append(
                    Check(
                        table,
                        f"{optimiser}: rank-sum p ≥ {tol.rank_sum_alpha:g}",
                        f"median {_fmt(a['median_value'])}",
                        f"median {_fmt(b['median_value'])} (p = {p:.3g})",
                        p >= tol.rank_sum_alpha,
                    )
                )
            else:
                ok, fence = _inside_fence(a, float(b["median_value"]), tol.iqr_fence)
                checks.append(
                    Check(
                        table,
                        f"{optimiser}: median inside IQR ± {tol.iqr_fence:g} IQR",
                        f"{_fmt(a['median_value'])} {fence}",
                        _fmt(b["median_value"]),
                        ok,
                    )
                )
            if a.get("feasible_rate") is not None and b.get("feasible_rate") is not None:
                na, nb = int(a["runs"]), int(b["runs"])
                ka, kb = round(a["feasible_rate"] * na), round(b["feasible_rate"] * nb)
                p = float(fisher_exact([[ka, na - ka], [kb, nb - kb]]).pvalue)
                checks.append(
                    Check(
                        table,
                        f"{optimiser}: feasible share, Fisher p ≥ {tol.feasible_alpha:g}",
                        f"{ka}/{na}",
                        f"{kb}/{nb} (p = {p:.3g})",
                        p >= tol.feasible_alpha,
                    )
                )
    if critical_difference is not None and len(tables) > 1:
        ranks_a, ranks_b = mean_ranks(committed), mean_ranks(rerun)
        for name, rank in ranks_a.items():
            other = ranks_b.get(name)
            ok = other is not None and abs(other - rank) <= critical_difference
            checks.append(
                Check(
                    "ranking",
                    f"{name}: mean rank moves ≤ CD {critical_difference:.2f}",
                    f"{rank:.2f}",
                    "—" if other is None else f"{other:.2f}",
                    ok,
                )
            )
    return checks


BEST_KNOWN_RTOL = 1e-9
"""A stored best-known value against its design re-evaluated: one evaluation of a fixed design,
where only the order of floating-point sums differs (one design or a batch, BLAS, CPU), which
moves it by about 1e-15 relative; 1e-9 keeps a wide margin and still catches any change of the
model or of the problem's definition."""


def check_best_known(
    entries: Mapping[str, Mapping[str, Any]],
    evaluate: Callable[[str, np.ndarray], tuple[float, bool]],
    rtol: float = BEST_KNOWN_RTOL,
) -> list[Check]:
    """Each entry's design re-evaluated (``evaluate(key, design)`` → (value, feasible)): its
    value within ``rtol`` relative of the stored one (``value``, or ``D_um`` of an environment)
    and the design feasible."""
    checks = []
    for key, entry in entries.items():
        stored = entry.get("value", entry.get("D_um"))
        value, feasible = evaluate(key, np.asarray(entry["design"], dtype=float))
        ok = stored is not None and math.isclose(float(stored), value, rel_tol=rtol)
        checks.append(Check(key, f"value within {rtol:g} relative", _fmt(stored), _fmt(value), ok))
        checks.append(
            Check(
                key,
                "design feasible",
                "feasible",
                "feasible" if feasible else "infeasible",
                bool(feasible),
            )
        )
    return checks


# --- a Markdown report (reproduce_paper.py's paper.md) -----------------------------------------


def without_provenance(md: str) -> str:
    """``md`` without its ``## Provenance`` section (its commit and command differ by design)."""
    out, skipping = [], False
    for line in md.splitlines():
        if line.startswith("## "):
            skipping = line.strip() == "## Provenance"
        if not skipping:
            out.append(line)
    return "\n".join(out)


def check_lines_exact(committed: str, rerun: str, table: str) -> list[Check]:
    """Two reports line by line, the provenance section left out: one check per differing line
    (or one that says all are equal)."""
    a, b = without_provenance(committed).splitlines(), without_provenance(rerun).splitlines()
    checks = [
        Check(table, f"line {i + 1}", x or "(none)", y or "(none)", False)
        for i, (x, y) in enumerate(itertools.zip_longest(a, b, fillvalue=""))
        if x != y
    ]
    return checks or [Check(table, f"all {len(a)} lines equal", "", "", True)]


def section_rows(md: str, heading: str) -> list[list[str]]:
    """The cells of every Markdown table row in the ``## `` section whose title starts with
    ``heading`` (header and rule rows left out)."""
    rows, inside, seen_header = [], False, False
    for line in md.splitlines():
        if line.startswith("## "):
            inside, seen_header = line[3:].startswith(heading), False
            continue
        if inside and line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not seen_header:
                seen_header = True  # the header row
            elif not all(set(c) <= set("-:") for c in cells):
                rows.append(cells)
    return rows


def _float(cell: str) -> float:
    return float(cell.strip("*").replace("−", "-").replace("+", ""))


PAPER_ROUNDING = 0.01
"""paper.md prints D to 2 decimals: a deterministic value that moved in its last bits may still
round to the neighbouring hundredth."""


def check_paper(committed: str, rerun: str, tolerances: Tolerances = Tolerances()) -> list[Check]:
    """Tolerance checks of a ``paper.md``: the Table 4 designs (deterministic: every number
    within :data:`PAPER_ROUNDING`) and each repeated-runs section's five D values (the rank-sum
    test of :class:`Tolerances`). The sweep grids print 3 runs per cell as median [IQR] only,
    which no test can judge both strictly and rarely wrongly; they are not checked."""
    checks: list[Check] = []
    table4_a, table4_b = section_rows(committed, "1."), section_rows(rerun, "1.")
    if len(table4_a) != len(table4_b) or not table4_a:
        checks.append(
            Check("Table 4 designs", "rows", str(len(table4_a)), str(len(table4_b)), False)
        )
    for row_a, row_b in zip(table4_a, table4_b, strict=False):
        ok = row_a[0] == row_b[0] and len(row_a) == len(row_b)
        worst = 0.0
        if ok:
            worst = max(
                abs(_float(x) - _float(y)) for x, y in zip(row_a[1:], row_b[1:], strict=True)
            )
            ok = worst <= PAPER_ROUNDING + 1e-9
        checks.append(
            Check(
                "Table 4 designs",
                f"{row_a[0]}: every D within {PAPER_ROUNDING:g} µm",
                " ".join(row_a[1:]),
                " ".join(row_b[1:]),
                ok,
            )
        )
    for section in ("5.", "6."):
        d_a = [r for r in section_rows(committed, section) if r[0].strip("*").startswith("D ")]
        d_b = [r for r in section_rows(rerun, section) if r[0].strip("*").startswith("D ")]
        title = f"section {section[:-1]} (repeated runs)"
        if not d_a or not d_b:
            checks.append(Check(title, "the D row", str(bool(d_a)), str(bool(d_b)), False))
            continue
        a = [_float(c) for c in d_a[0][1:]]
        b = [_float(c) for c in d_b[0][1:]]
        p = rank_sum_p(a, b)
        checks.append(
            Check(
                title,
                f"D of the runs: rank-sum p ≥ {tolerances.rank_sum_alpha:g}",
                " ".join(f"{x:.2f}" for x in a),
                f"{' '.join(f'{x:.2f}' for x in b)} (p = {p:.3g})",
                p >= tolerances.rank_sum_alpha and len(a) == len(b),
            )
        )
    return checks


def render(
    checks: Sequence[Check],
    *,
    committed: Path,
    rerun: Path | None,
    why_not_exact: Sequence[str] = (),
    tolerances: Tolerances = Tolerances(),
    preamble: Sequence[str] | None = None,
) -> str:
    """The verdict as Markdown: mode, tolerances, the table of checks, then the differences.

    ``preamble`` replaces the mode and tolerance lines (a check that has one mode only).
    """
    exact = not why_not_exact
    against = "" if rerun is None else f" against a rerun in `{rerun}`"
    lines = [f"# Verification of `{committed}`{against}", ""]
    if preamble is not None:
        lines += [*preamble, ""]
    elif exact:
        lines += [
            "Mode: **exact** (the committed versions and platform are those here): every number "
            "must be equal.",
            "",
        ]
    else:
        lines += ["Mode: **tolerance**, because:", ""]
        lines += [f"- {why}" for why in why_not_exact]
        lines += ["", "Tolerances:", ""]
        lines += [f"- {line}" for line in tolerances.describe()]
        lines += [""]
    lines += ["| table | check | committed | rerun | verdict |", "|---|---|---|---|---|"]
    for c in checks:
        cells = [c.table, c.check, c.committed, c.rerun, "agrees" if c.ok else "DIFFERS"]
        lines.append("| " + " | ".join(s.replace("|", "\\|") for s in cells) + " |")
    bad = [c for c in checks if not c.ok]
    lines.append("")
    if bad:
        lines.append(f"{len(bad)} of {len(checks)} checks differ:")
        lines += [f"- {c.table}: {c.check}: committed {c.committed}, rerun {c.rerun}" for c in bad]
    else:
        lines.append(f"All {len(checks)} checks agree.")
    return "\n".join(lines) + "\n"
