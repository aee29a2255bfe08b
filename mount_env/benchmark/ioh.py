"""The stored runs of a comparison in the IOHprofiler format, for IOHanalyzer and iohinspector.

One folder per optimiser configuration, and in it, per problem, the JSON description
``IOHprofiler_f<id>_<problem>.json`` and the data file
``data_f<id>_<problem>/IOHprofiler_f<id>_DIM<d>.dat``, as IOHexperimenter's ``Analyzer``
logger writes them. Each run is a block of lines ``evaluations raw_y`` (the header repeated
before each run): its first line is evaluation 1, then one line per improvement of the best
feasible value so far, which is what the store's ``trace`` holds. Before its first feasible
design a run's best is ``inf`` (minimisation, so nothing is reached); a run that never found
one is the single line ``1 inf`` and its ``best.y`` in the JSON is null.

Problems are numbered 1, 2, … in the order of their names (the ids are this export's, not
BBOB's); every run is instance 1, its seed the run's place. ``best.x`` is the optimiser's best
normalised design in [-1, 1]^d, the space the optimisers search.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .store import atomic_write_text

IOH_VERSION = "0.3.18"
"""The IOHexperimenter format version the files declare (the JSON layout of its Analyzer)."""

ATTRIBUTES = ("evaluations", "raw_y")


def _label(record: Mapping[str, Any]) -> str:
    """The optimiser configuration: its name and, when set, its options (a folder per one);
    a record a comparison labelled already (``cmaes(bipop=True)``) keeps its label."""
    options = record.get("options") or {}
    if not options or "(" in str(record["optimizer"]):
        return str(record["optimizer"])
    inner = ",".join(f"{key}={options[key]}" for key in sorted(options))
    return f"{record['optimizer']}({inner})"


def _target(record: Mapping[str, Any]) -> str:
    return str(record["problem"] or record["env_id"])


def _safe(name: str) -> str:
    """A file-name form of a problem or optimiser label."""
    return re.sub(r"[^A-Za-z0-9._=,()-]+", "_", name)


def _run_lines(record: Mapping[str, Any]) -> list[str]:
    trace = [(int(e), float(y)) for e, y in record["trace"]]
    lines = [" ".join(ATTRIBUTES)]
    if not trace or trace[0][0] > 1:
        lines.append("1 inf")
    lines += [f"{e} {y!r}" for e, y in trace]
    return lines


def export(records: Sequence[Mapping[str, Any]], out: Path) -> list[Path]:
    """Write ``records`` (checked store records) under ``out``; returns the JSON files written.

    Files are replaced whole (atomically); other files in ``out`` are left alone.
    """
    out = Path(out)
    targets = sorted({_target(r) for r in records})
    ids = {name: i for i, name in enumerate(targets, start=1)}
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for record in records:
        groups.setdefault((_label(record), _target(record)), []).append(record)
    written = []
    for (label, target), runs in sorted(groups.items()):
        runs = sorted(runs, key=lambda r: (len(r["best_x"]), r["seed"]))
        fid, folder = ids[target], out / _safe(label)
        by_dim: dict[int, list[Mapping[str, Any]]] = {}
        for record in runs:
            by_dim.setdefault(len(record["best_x"]), []).append(record)
        scenarios = []
        for dim, dim_runs in sorted(by_dim.items()):
            data = f"data_f{fid}_{_safe(target)}/IOHprofiler_f{fid}_DIM{dim}.dat"
            lines = [line for record in dim_runs for line in _run_lines(record)]
            atomic_write_text(folder / data, "\n".join(lines) + "\n")
            scenarios.append(
                {
                    "dimension": dim,
                    "path": data,
                    "runs": [_run_entry(record) for record in dim_runs],
                }
            )
        description = {
            "version": IOH_VERSION,
            "suite": "mount-env",
            "function_id": fid,
            "function_name": target,
            "maximization": False,
            "algorithm": {"name": label, "info": record_provider(runs)},
            "attributes": list(ATTRIBUTES),
            "experiment_attributes": [{"budget": str(runs[0]["budget"])}],
            "scenarios": scenarios,
        }
        path = folder / f"IOHprofiler_f{fid}_{_safe(target)}.json"
        atomic_write_text(path, json.dumps(description, indent=1) + "\n")
        written.append(path)
    return written


def record_provider(runs: Sequence[Mapping[str, Any]]) -> str:
    distribution, version = runs[0]["provider"]
    return f"{distribution} {version}"


def _run_entry(record: Mapping[str, Any]) -> dict[str, Any]:
    trace = record["trace"]
    if trace:
        best_evals, best_y = int(trace[-1][0]), float(trace[-1][1])
    else:
        best_evals, best_y = int(record["evaluations"]), None  # JSON has no inf: null
    return {
        "instance": 1,
        "evals": int(record["evaluations"]),
        "best": {"evals": best_evals, "x": list(record["best_x"]), "y": best_y},
    }
