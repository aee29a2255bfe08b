"""Command line: ``python -m mount_env evaluate DESIGN [--engine NAME] [--mounts N]`` and
``python -m mount_env sensitivity --problem NAME [--design best|FILE] [--plot PNG]``.

DESIGN is a preset name (``paper-run-1`` … ``paper-run-5``, for the paper layout), a JSON file (a
list of the design space's numbers, 22 for the paper, or an object mapping the design-space names
to values) or a CSV file (one row of numbers, optionally under a header row of names). The design
space is ``DesignSpace.paper(n_cylinders of the engine, N mounts)``. Errors exit with status 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from ._checks import long_path, short_path
from ._help import HelpFormatter
from .design import PAPER_DESIGNS, PAPER_SPACE, DesignSpace
from .presets import ENGINES
from .response import DOFS, evaluate

_JSON_TYPES = {str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


def _allowed(space: DesignSpace) -> str:
    return (
        f"{space.dim} finite numbers, one per design variable {space.names[0]} … {space.names[-1]}"
    )


def _finite(number: float, source: str, where: str, value: object, space: DesignSpace) -> float:
    if not math.isfinite(number):
        shown = repr(value) if isinstance(value, str | float) else "a number beyond float range"
        raise ValueError(f"{source}: {where} is {shown}, not finite (allowed: {_allowed(space)})")
    return number


def _json_number(value: object, source: str, where: str, space: DesignSpace) -> float:
    """A JSON number as a float: true/false, strings, null, lists and objects are refused."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(
            f"{source}: {where} is {json.dumps(value)[:60]}, not a number "
            f"(allowed: {_allowed(space)})"
        )
    try:
        number = float(value)
    except OverflowError:  # a JSON integer beyond float range
        number = math.inf
    return _finite(number, source, where, value, space)


def _csv_number(text: str, source: str, where: str, space: DesignSpace) -> float:
    try:
        number = float(text)
    except ValueError:
        raise ValueError(
            f"{source}: {where} is {text!r}, not a number (allowed: {_allowed(space)})"
        ) from None
    return _finite(number, source, where, text, space)


def _from_json(data: object, space: DesignSpace, source: str) -> np.ndarray:
    if isinstance(data, dict):
        _check_names(list(data), space, source, "the JSON object's keys")
        return np.array(
            [_json_number(data[n], source, f"the value of {n!r}", space) for n in space.names]
        )
    if not isinstance(data, list):
        raise ValueError(
            f"{source}: a JSON design is a list of {space.dim} numbers or an object mapping the "
            f"design-variable names to numbers, got a JSON {_JSON_TYPES.get(type(data), 'value')}"
        )
    if len(data) != space.dim:
        raise ValueError(
            f"{source}: a JSON design list must hold {space.dim} values, got {len(data)} "
            f"(allowed: {_allowed(space)})"
        )
    return np.array(
        [
            _json_number(v, source, f"list item {i + 1} ({space.names[i]})", space)
            for i, v in enumerate(data)
        ]
    )


def _check_names(names: list[str], space: DesignSpace, source: str, what: str) -> None:
    repeated = sorted({name for name in names if names.count(name) > 1})
    unknown = sorted(set(names) - set(space.names))
    missing = [name for name in space.names if name not in names]
    if repeated or unknown or missing:
        raise ValueError(
            f"{source}: {what} must be exactly the design names {list(space.names)}, each once; "
            f"unknown {unknown}, missing {missing}, repeated {repeated}"
        )


def _from_csv(text: str, space: DesignSpace, source: str) -> np.ndarray:
    try:
        rows = [[cell.strip() for cell in row] for row in csv.reader(text.splitlines())]
    except csv.Error as error:
        raise ValueError(f"{source}: not a readable CSV file ({error})") from None
    rows = [row for row in rows if any(row)]
    shape = f"one row of {space.dim} numbers, optionally under a header row of the names"
    if len(rows) == 2:
        header, values = rows
        if len(header) != len(values):
            raise ValueError(
                f"{source}: row 1 (the header) has {len(header)} names but row 2 has "
                f"{len(values)} values; a CSV design is {shape}"
            )
        _check_names(header, space, source, "the header row (row 1)")
        numbers = {
            name: _csv_number(cell, source, f"row 2, field {i + 1} ({name})", space)
            for i, (name, cell) in enumerate(zip(header, values, strict=True))
        }
        return np.array([numbers[name] for name in space.names])
    if len(rows) != 1:
        raise ValueError(f"{source}: a CSV design is {shape}; got {len(rows)} non-empty rows")
    (row,) = rows
    if set(row) <= set(space.names):
        raise ValueError(f"{source}: row 1 is a header of names with no row of values under it")
    if len(row) != space.dim:
        raise ValueError(f"{source}: row 1 holds {len(row)} values; a CSV design is {shape}")
    return np.array(
        [
            _csv_number(cell, source, f"row 1, field {i + 1} ({space.names[i]})", space)
            for i, cell in enumerate(row)
        ]
    )


def _read_text(path: Path, source: str) -> str:
    """The file as text; unreadable and non-UTF-8 (binary) files are a ValueError naming it."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ValueError(f"{source}: cannot read the file ({error.strerror or error})") from None
    try:
        return data.decode("utf-8-sig")  # tolerate the byte-order mark spreadsheets write
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{source}: not a UTF-8 text file (byte {error.start} is 0x{data[error.start]:02x}); "
            "a design file is JSON or CSV text"
        ) from None


def load_design(spec: str, space: DesignSpace = PAPER_SPACE) -> np.ndarray:
    """Resolve a preset name or a JSON/CSV file into one physical design of shape (d,).

    Anything but exactly ``space.dim`` finite numbers (no booleans, strings, nested lists, extra
    or missing values) is a ValueError naming the file, the entry and what is allowed.
    """
    if spec in PAPER_DESIGNS:
        if space.dim != PAPER_SPACE.dim:
            raise ValueError(
                f"design {spec!r} is a paper design of {PAPER_SPACE.dim} values (3 mounts, 4 "
                f"cylinders); this design space needs {space.dim} values "
                f"({space.n_mounts} mounts, {space.n_cylinders} cylinders): give a design file"
            )
        return np.array(PAPER_DESIGNS[spec])
    if why := long_path(spec):
        raise ValueError(f"design {short_path(spec)!r} cannot be read: {why}")
    path = Path(spec)
    if not path.is_file():
        raise ValueError(
            f"design {spec!r} is neither a preset ({', '.join(PAPER_DESIGNS)}) nor an existing file"
        )
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise ValueError(f"{spec}: the design file must end in .json or .csv")
    text = _read_text(path, spec)
    if suffix == ".csv":
        return _from_csv(text, space, spec)
    try:
        data = json.loads(text)
    except ValueError as error:  # JSONDecodeError, or an integer of more than 4300 digits
        raise ValueError(f"{spec}: not valid JSON ({error})") from None
    except RecursionError:
        raise ValueError(f"{spec}: not a design (JSON nested too deeply)") from None
    return _from_json(data, space, spec)


def _evaluate(args: argparse.Namespace) -> None:
    if args.engine not in ENGINES:
        raise ValueError(f"--engine {args.engine!r} is unknown; allowed: {', '.join(ENGINES)}")
    if args.mounts not in (3, 4):
        raise ValueError(f"--mounts must be 3 or 4, got {args.mounts}")
    engine = ENGINES[args.engine]
    space = DesignSpace.paper(n_cylinders=engine.n_cylinders, n_mounts=args.mounts)
    design = load_design(args.design, space)
    result = evaluate(design[None], engine, space=space)
    peaks_um = result.mount_peaks_m[0] * 1e6
    print(f"design: {args.design}")
    print(f"engine: {args.engine} ({space.n_mounts} mounts, {space.dim} design values)")
    for i, peak in enumerate(peaks_um, start=1):
        print(f"  mount {i} peak displacement D_{i}: {peak:10.3f} µm")
    print(f"  peak displacement D (max over mounts): {result.peak_m[0] * 1e6:10.3f} µm")
    print(f"  peak transmitted force P (max over mounts): {result.peak_force_n[0]:10.3f} N")
    if result.static_equilibrium[0]:
        sag = ", ".join(f"{s * 1e3:.3f}" for s in result.static_deflection_m[0])
        print(f"  static deflection s_i under gravity (mm): {sag}")
    else:
        print("  static deflection: no static equilibrium (K is singular: a rigid-body mode)")
    energy = result.modal_energy[0]
    frequencies = ", ".join(
        f"{f:.3f}"
        + (
            " (rigid-body mode)"
            if rigid
            else f" [{DOFS[int(energy[:, r].argmax())]} {energy[:, r].max():.0%}]"
        )
        for r, (f, rigid) in enumerate(
            zip(result.natural_frequencies_hz[0], result.rigid_body_modes[0], strict=True)
        )
    )
    print(f"  natural frequencies (Hz) [dominant coordinate, its energy share]: {frequencies}")


def program_name(argv0: str | None = None) -> str:
    """How the user called this: the ``mount-env`` console script or ``python -m mount_env``,
    so that the usage line shows a command that works as typed."""
    name = Path(sys.argv[0] if argv0 is None else argv0).name
    return "mount-env" if name in ("mount-env", "mount-env.exe") else "python -m mount_env"


def _sensitivity(args: argparse.Namespace) -> None:
    from .problems import get, names
    from .problems import sensitivity as sens

    if args.problem not in names():
        raise ValueError(f"--problem {args.problem!r} is unknown; allowed: {', '.join(names())}")
    if args.top < 1:
        raise ValueError(f"--top must be an integer >= 1, got {args.top}")
    problem = get(args.problem)
    if args.design == "best":
        if problem.best_known is None:
            raise ValueError(f"problem {args.problem!r} has no best-known design; give --design")
        design = np.array(problem.best_known.design)
    else:
        design = load_design(args.design, problem.space)
    report = sens.sensitivity(problem, design)
    print(sens.table(report, top=args.top), end="")
    if args.plot is not None:
        sens.plot(report, args.plot, top=max(args.top, 12))
        print(f"plot: {args.plot}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter,
        prog=program_name(),
        description="Evaluate one design, or show what moves a problem's value and constraints.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    evaluate_parser = commands.add_parser(
        "evaluate",
        help="print the per-mount peaks, D and the natural frequencies of a design",
        description="Print the per-mount peaks, D and the natural frequencies of a design.\n\n"
        + __doc__.split("\n\n", 1)[1].strip(),
        formatter_class=HelpFormatter,
    )
    evaluate_parser.add_argument(
        "design", help="a preset (paper-run-1 … paper-run-5) or a .json/.csv design file"
    )
    evaluate_parser.add_argument(
        "--engine",
        default="paper",
        help=f"an engine preset, one of {', '.join(ENGINES)}",
    )
    evaluate_parser.add_argument(
        "--mounts",
        type=int,
        default=3,
        help="number of mounts of the design space: 3 or 4",
    )
    evaluate_parser.set_defaults(run=_evaluate)
    sensitivity_parser = commands.add_parser(
        "sensitivity",
        help="which variables move a problem's value and each active constraint most, per mm, "
        "per degree or per 10 %% of stiffness (exact gradients)",
        description="Print which variables move a problem's value and each active constraint "
        "most, first order, per mm of a position, per degree of an angle and per 10 % of a "
        "stiffness (mount_env/problems/sensitivity.py).",
        formatter_class=HelpFormatter,
    )
    sensitivity_parser.add_argument(
        "--problem", required=True, help="a registered problem (mount_env.problems.names())"
    )
    sensitivity_parser.add_argument(
        "--design",
        default="best",
        help="'best' (the problem's best-known design) or a .json/.csv design file of the "
        "problem's space",
    )
    sensitivity_parser.add_argument(
        "--top", type=int, default=8, help="effects listed per quantity"
    )
    sensitivity_parser.add_argument(
        "--plot", metavar="PNG", default=None, help="also draw the effects into this PNG file"
    )
    sensitivity_parser.set_defaults(run=_sensitivity)
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
