"""Command line: ``python -m mount_env evaluate DESIGN``.

DESIGN is a preset name (``paper-run-1`` … ``paper-run-5``), a JSON file (a list of 22 numbers,
or an object mapping the design-space names to values) or a CSV file (one row of 22 numbers,
optionally under a header row of names). Errors exit with status 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from .design import PAPER_DESIGNS, PAPER_SPACE, DesignSpace
from .engine import PAPER_ENGINE
from .response import evaluate


def _from_mapping(mapping: dict, space: DesignSpace, source: str) -> np.ndarray:
    unknown = sorted(set(mapping) - set(space.names))
    missing = [name for name in space.names if name not in mapping]
    if unknown or missing:
        raise ValueError(
            f"{source}: design names must be exactly {list(space.names)}; "
            f"unknown {unknown}, missing {missing}"
        )
    try:
        return np.array([float(mapping[name]) for name in space.names])
    except (TypeError, ValueError):
        raise ValueError(f"{source}: every design value must be a number") from None


def load_design(spec: str, space: DesignSpace = PAPER_SPACE) -> np.ndarray:
    """Resolve a preset name or a JSON/CSV file into one physical design of shape (d,)."""
    if spec in PAPER_DESIGNS:
        return np.array(PAPER_DESIGNS[spec])
    path = Path(spec)
    if not path.is_file():
        raise ValueError(
            f"design {spec!r} is neither a preset ({', '.join(PAPER_DESIGNS)}) nor an existing file"
        )
    text = path.read_text()
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f"{spec}: not valid JSON ({error})") from None
        if isinstance(data, dict):
            return _from_mapping(data, space, spec)
        values = np.asarray(data, dtype=float)
    elif path.suffix.lower() == ".csv":
        rows = [row for row in csv.reader(text.splitlines()) if row]
        if len(rows) == 2:
            return _from_mapping(dict(zip(rows[0], rows[1], strict=False)), space, spec)
        if len(rows) != 1:
            raise ValueError(f"{spec}: a CSV design is one row of values, optionally under names")
        try:
            values = np.asarray([float(v) for v in rows[0]])
        except ValueError:
            raise ValueError(f"{spec}: CSV values must be numbers, got {rows[0]!r}") from None
    else:
        raise ValueError(f"{spec}: the design file must end in .json or .csv")
    if values.shape != (space.dim,):
        raise ValueError(f"{spec}: a design must hold {space.dim} values, got shape {values.shape}")
    return values


def _evaluate(args: argparse.Namespace) -> None:
    design = load_design(args.design)
    result = evaluate(design[None], PAPER_ENGINE)
    peaks_um = result.mount_peaks_m[0] * 1e6
    print(f"design: {args.design}")
    for i, peak in enumerate(peaks_um, start=1):
        print(f"  mount {i} peak displacement D_{i}: {peak:10.3f} µm")
    print(f"  peak displacement D (max over mounts): {result.peak_m[0] * 1e6:10.3f} µm")
    frequencies = ", ".join(
        f"{f:.3f}" + (" (rigid-body mode)" if rigid else "")
        for f, rigid in zip(
            result.natural_frequencies_hz[0], result.rigid_body_modes[0], strict=True
        )
    )
    print(f"  natural frequencies (Hz): {frequencies}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mount_env", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    evaluate_parser = commands.add_parser(
        "evaluate", help="print the per-mount peaks, D and the natural frequencies of a design"
    )
    evaluate_parser.add_argument(
        "design", help="a preset (paper-run-1 … paper-run-5) or a .json/.csv design file"
    )
    evaluate_parser.set_defaults(run=_evaluate)
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
