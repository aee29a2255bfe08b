"""Where a benchmark run goes, and what it says about the machine it ran on.

A run is written to ``out/benchmarks/`` (git-ignored), so that running a benchmark never changes
the repository; the committed reference run (``benchmarks/last_*.json``, quoted in the manual)
is replaced only when asked for with ``--update``. Every run records the platform and package
versions (:mod:`mount_env.benchmark.provenance`), the UTC date and the load average at its start
and end: absolute figures are figures of that machine at that load, ratios measured side by side
in one run are what carries over.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
from typing import Any

from mount_env.benchmark.provenance import collect

REPO = Path(__file__).resolve().parents[1]
RUNS = REPO / "out" / "benchmarks"
"""The git-ignored place every run is written to."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--output`` (a file instead of out/benchmarks/) and ``--update`` (the committed run)."""
    parser.add_argument(
        "--output", type=Path, default=None, help="the JSON file (default: out/benchmarks/)"
    )
    parser.add_argument(
        "--update",
        action="store_true",
        help="also replace the committed reference run in benchmarks/ (the manual quotes it)",
    )


def _load() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # not available on this platform
        return None


def start() -> dict[str, Any]:
    """The provenance of a run about to start: command, commit, versions, platform, date, load."""
    record = collect()
    record["date_utc"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M")
    record["load_average_at_start"] = _load()
    return record


def machine_line(record: dict[str, Any]) -> str:
    """One line for a table caption: CPU, cores, date and load."""
    platform = record.get("platform", {})
    load = record.get("load_average_at_start")
    shown = f", load {load[0]:g} at the start" if load else ""
    return (
        f"{platform.get('cpu', '?')}, {platform.get('cores', '?')} cores, "
        f"{record.get('date_utc', '?')} UTC{shown}"
    )


def write(result: dict[str, Any], name: str, args: argparse.Namespace) -> list[Path]:
    """Write the run to ``--output`` or ``out/benchmarks/<name>.json``, and with ``--update`` to
    the committed ``benchmarks/<name>.json`` too; return the paths written."""
    provenance = result.get("provenance")
    if isinstance(provenance, dict):
        provenance["load_average_at_end"] = _load()
    text = json.dumps(result, indent=2) + "\n"
    target = args.output
    if target is None:
        RUNS.mkdir(parents=True, exist_ok=True)
        target = RUNS / f"{name}.json"
    paths = [target]
    if args.update:
        paths.append(REPO / "benchmarks" / f"{name}.json")
    for path in paths:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return paths
