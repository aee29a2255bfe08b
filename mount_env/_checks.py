"""Input checks shared by the engine, the design space and the solver.

NumPy and ``float()`` quietly turn ``True`` into 1.0, ``"0000"`` into four zeros, a complex number
into its real part and a date into a count of days; these helpers refuse all of that, so a typo
becomes a ``ValueError`` that names the argument instead of a plausible wrong number.
"""

from __future__ import annotations

import math
import numbers
import os

import numpy as np

__all__ = [
    "RESOLVED_MAGNITUDE",
    "check_resolved",
    "describe",
    "entry",
    "integer",
    "long_path",
    "out_of_range",
    "real_array",
    "real_scalar",
    "short_path",
]

_NUMERIC_KINDS = "iuf"

NAME_MAX = 255
"""Bytes in one file name on Linux file systems (ext4, xfs, btrfs, tmpfs)."""
PATH_MAX = 4096
"""Bytes in a whole path on Linux, the terminating NUL included."""


def long_path(path: str | os.PathLike[str]) -> str | None:
    """Why the file system would refuse ``path`` for its length alone (ENAMETOOLONG), or None.

    ``Path.exists()`` and ``is_file()`` raise on such a path instead of answering False, so the
    command lines check it before anything else looks at the path.
    """
    data = os.fsencode(path)
    for part in data.split(b"/"):
        if len(part) > NAME_MAX:
            start = part[:16].decode("utf-8", errors="replace")
            return (
                f"its part {start!r}... is {len(part)} bytes long; a file or folder name may "
                f"have at most {NAME_MAX}"
            )
    if len(data) >= PATH_MAX:
        return f"it is {len(data)} bytes long; a path may have at most {PATH_MAX - 1}"
    return None


def short_path(path: str | os.PathLike[str], limit: int = 60) -> str:
    """A path for a message, cut in the middle when long."""
    text = os.fspath(path)
    return text if len(text) <= limit else f"{text[: limit // 2]}...{text[-limit // 4 :]}"


def describe(value: object) -> str:
    """A one-line description for messages: small values by repr, arrays and long lists by size."""
    if isinstance(value, np.ndarray) and value.size > 1:
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    if isinstance(value, list | tuple) and len(value) > 4:
        return f"a {type(value).__name__} of {len(value)} items"
    text = " ".join(repr(value).split())
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} (type {type(value).__name__})"


def entry(index: tuple[int, ...]) -> str:
    """An array index as it would be written in Python, e.g. [2, 0]."""
    return "[" + ", ".join(str(int(i)) for i in index) + "]"


def _is_real(item: object) -> bool:
    if isinstance(item, bool | np.bool_):
        return False
    if isinstance(item, numbers.Real):
        return True
    return isinstance(item, np.ndarray) and item.ndim == 0 and item.dtype.kind in _NUMERIC_KINDS


def real_scalar(
    value: object,
    name: str,
    *,
    above: float | None = None,
    at_least: float | None = None,
    allow_inf: bool = False,
) -> float:
    """``value`` as a float, or a ValueError naming ``name``.

    Refuses bools, complex numbers, None, strings and arrays of more than one value, NaN and (unless
    ``allow_inf``) ±inf; ``above`` and ``at_least`` add a strict or inclusive lower bound.
    """
    bound = f" > {above:g}" if above is not None else ""
    bound += f" >= {at_least:g}" if at_least is not None else ""
    kind = "a real number (inf allowed)" if allow_inf else "a finite number"
    if type(value) not in (float, int) and not _is_real(value):  # the first test is the fast path
        raise ValueError(f"{name} must be {kind}{bound}, got {describe(value)}")
    number = float(value)  # type: ignore[arg-type]
    ok = not math.isnan(number) and (allow_inf or math.isfinite(number))
    ok = ok and (above is None or number > above) and (at_least is None or number >= at_least)
    if not ok:
        raise ValueError(f"{name} must be {kind}{bound}, got {value!r}")
    return number


def integer(value: object, name: str, *, at_least: int | None = None) -> int:
    """``value`` as an int, or a ValueError naming ``name``: no bools, floats or strings."""
    bound = f" >= {at_least}" if at_least is not None else ""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer{bound}, got {describe(value)}")
    if at_least is not None and value < at_least:
        raise ValueError(f"{name} must be an integer{bound}, got {value!r}")
    return int(value)


def _plain(value: object, depth: int = 2) -> bool:
    """A list or tuple (of lists or tuples, to ``depth``) of Python ints and floats only."""
    if not isinstance(value, list | tuple):
        return False
    return all(type(v) in (float, int) or (depth > 1 and _plain(v, depth - 1)) for v in value)


def _array_problem(value: object) -> tuple[np.ndarray | None, str]:
    """The value as an array of numbers, or None and what is wrong with it."""
    if isinstance(value, str | bytes):
        return None, "a string is not an array of numbers"
    if isinstance(value, np.ndarray) and value.dtype.kind in _NUMERIC_KINDS:
        return value, ""
    if isinstance(value, np.ndarray) and value.dtype.kind != "O":
        kinds = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "bytes"}
        kinds |= {"M": "datetimes", "m": "timedeltas", "V": "structured records"}
        return (
            None,
            f"it holds {kinds.get(value.dtype.kind, value.dtype.name)} (dtype {value.dtype})",
        )
    if _plain(value):  # the common case, tuples of floats, without the element-by-element walk
        try:
            return np.array(value, dtype=float), ""
        except ValueError:
            pass  # ragged: the walk below says where
    try:
        # dtype=object keeps every element as given, so a stray True or "1.5" stays visible.
        items = np.asarray(value, dtype=object)
    except (TypeError, ValueError):
        return None, "it is not a rectangular array (rows of different lengths?)"
    if items.ndim == 0 and not _is_real(items[()]):
        return None, "it is not an array of numbers"
    for index in np.ndindex(items.shape):
        item = items[index]
        if not _is_real(item):
            where = f" {entry(index)}" if items.ndim else ""
            what = (
                "a nested sequence (rows of different lengths?)"
                if isinstance(item, list | tuple | np.ndarray)
                else describe(item)
            )
            return None, f"entry{where} is {what}, not a real number"
    return items.astype(float), ""


def real_array(
    value: object,
    name: str,
    shape: tuple[int, ...] | None = None,
    *,
    allowed: str | None = None,
    finite: bool = True,
) -> np.ndarray:
    """``value`` as a float64 array (of ``shape``, if given), or a ValueError naming ``name``.

    Refuses strings, bools, complex, object, datetime and structured data, ragged nesting, a wrong
    shape and (with ``finite``) NaN or ±inf. ``allowed`` says in words what the caller accepts.
    """
    allowed = allowed or (
        "a finite real array" + (f" of shape {shape}" if shape is not None else "")
    )
    array, problem = _array_problem(value)
    if array is None:
        raise ValueError(f"{name} must be {allowed}, got {describe(value)}: {problem}")
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name} must be {allowed}, got shape {array.shape}: {describe(value)}")
    array = np.asarray(array, dtype=float)
    if finite and not np.all(np.isfinite(array)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(
            f"{name} must be {allowed}; entry {entry(bad)} is {float(array[bad])!r} "
            "(allowed: any finite real number)"
        )
    return array


RESOLVED_MAGNITUDE: tuple[float, float] = (1e-20, 1e20)
"""(smallest, largest) magnitude, in SI units, of a non-zero physical value of an engine (its
scalars, inertia eigenvalues, gravity, lengths, pressures, stiffnesses and stiffness factors).

Why: the model's forces are products such as m r ω² and p π D²/4, its statics K⁻¹(m g + F₀) and
its modes need M⁻¹ and J⁻¹; within this range none of them comes near floating-point overflow
(1.8e308) or underflow, beyond it a result would be inf, NaN or quietly wrong. Anything physical,
and any scaling of it by many orders of magnitude, lies inside."""


def out_of_range(array: np.ndarray, positive: bool) -> np.ndarray:
    """Entries whose magnitude lies beyond :data:`RESOLVED_MAGNITUDE`: above its largest, or,
    for a ``positive`` quantity (a mass, a length, a stiffness), below its smallest. A signed or
    non-negative quantity may be 0 or tiny: it only makes its term small."""
    low, high = RESOLVED_MAGNITUDE
    size = np.abs(array)
    return (size > high) | (size < low) if positive else size > high


def check_resolved(value: object, name: str, *, positive: bool) -> None:
    """A ValueError naming ``name`` when some entry of ``value`` is beyond the resolved range."""
    low, high = RESOLVED_MAGNITUDE
    if type(value) is float:  # the fast path of the scalar fields
        if abs(value) <= high and (not positive or abs(value) >= low):
            return
    array = np.asarray(value, dtype=float)
    bad = out_of_range(array, positive)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        where = "".join(f"[{i}]" for i in index)
        allowed = f"{low:g} to {high:g}" if positive else f"up to {high:g}"
        raise ValueError(
            f"{name}{where}={float(array[index])!r} is beyond what the model resolves: "
            f"allowed magnitudes {allowed} (SI units), so that forces, statics and modes stay "
            "clear of floating-point overflow and underflow"
        )
