"""Where the experiment scripts write: a git-ignored place under ``out/`` by default, and never
into committed results unless the command line asks for it.

A script's default ``--out`` is ``out/<script>`` (``out/`` is in ``.gitignore``), so that trying a
script with other settings cannot replace a committed table, plot or trained policy. A folder or
file that holds committed results (anything under the repository's ``results/`` folder, or any
file git tracks) is refused with a message naming the path and the flag that allows it
(``--update``), which is how the committed results are regenerated on purpose.
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

from .store import StoreError

__all__ = [
    "OUT_ROOT",
    "REPO_ROOT",
    "RESULTS_DIR",
    "OutputError",
    "add_update_flag",
    "committed_reason",
    "default_out",
    "resolve_out",
    "tracked_files",
]

REPO_ROOT = Path(__file__).resolve().parents[2]
"""The source checkout this package runs from (in an installed wheel: site-packages)."""
RESULTS_DIR = REPO_ROOT / "results"
"""The committed results of the experiments."""
OUT_ROOT = Path("out")
"""The git-ignored root of every script's default output (relative to the current folder)."""


class OutputError(StoreError):
    """An output path that holds committed results, given without the flag that allows it.

    A ValueError (through :class:`StoreError`), so that the scripts exit with status 2.
    """


def default_out(name: str) -> Path:
    """``out/<name>``: a script's default output, which git ignores."""
    return OUT_ROOT / name


def _existing_ancestor(path: Path) -> Path:
    for folder in (path, *path.parents):
        if folder.is_dir():
            return folder
    return Path("/")


def tracked_files(path: str | Path) -> list[str]:
    """The files git tracks at or under ``path`` (empty without git or outside a repository).

    Asks the repository that contains ``path`` (or its nearest existing parent), so that a
    clone elsewhere is protected as well as this checkout.
    """
    path = Path(path).absolute()
    try:
        listed = subprocess.run(
            [
                "git",
                "-C",
                str(_existing_ancestor(path)),
                "ls-files",
                "-z",
                "--full-name",
                "--",
                str(path),
            ],
            capture_output=True,
            timeout=30,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return []
    if listed.returncode != 0:
        return []  # not in a repository, or outside the one around it
    return [name for name in listed.stdout.decode("utf-8", "replace").split("\0") if name]


def _within(path: Path, folder: Path) -> bool:
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def committed_reason(path: str | Path) -> str:
    """Why ``path`` holds committed results ("" when it does not)."""
    resolved = Path(path).resolve()
    if _within(resolved, RESULTS_DIR.resolve()):
        return f"it is under the committed results folder {RESULTS_DIR}"
    tracked = tracked_files(resolved)
    if tracked:
        shown = ", ".join(tracked[:3]) + (
            f" and {len(tracked) - 3} more" if len(tracked) > 3 else ""
        )
        return f"git tracks {shown}"
    return ""


def resolve_out(
    out: str | Path | None,
    default: str | Path,
    update: bool,
    *,
    flag: str = "--out",
    update_flag: str = "--update",
) -> Path:
    """The output path of a script: ``out``, or ``default`` when None.

    Refuses (:class:`OutputError`, naming the path and ``update_flag``) a path that holds
    committed results unless ``update`` is set: a run with other settings would otherwise
    replace them without a word.
    """
    path = Path(default if out is None else out)
    if not str(path).strip():
        raise OutputError(f"{flag} must not be empty; give an output path")
    if not update:
        reason = committed_reason(path)
        if reason:
            raise OutputError(
                f"{flag} {path}: holds committed results ({reason}); pass {update_flag} to "
                f"rewrite them on purpose, or give another {flag} (the default is under "
                f"{OUT_ROOT}/, which git ignores)"
            )
    return path


def add_update_flag(parser: argparse.ArgumentParser) -> None:
    """``--update``: allow writing into committed results (regenerating them on purpose)."""
    parser.add_argument(
        "--update",
        action="store_true",
        help="allow --out to be a folder of committed results (under results/, or tracked by "
        "git) and rewrite them; without it such a folder is refused",
    )
