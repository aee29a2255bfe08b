"""Where a committed result came from: command, commit, versions and platform.

A number in ``results/`` is worth what its provenance says: the same command on the same
versions and platform must reproduce it exactly, and anything else only within a stated
tolerance. Every writer of a committed result calls :func:`collect` once and stores the dict
(``results.json`` / ``best_known.json``) and :func:`markdown` (``results.md``) beside the numbers;
:func:`compare` tells a verifier whether an exact agreement can be expected.
"""

from __future__ import annotations

import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

# The distributions whose version can change a number in a committed result.
PACKAGES: tuple[str, ...] = (
    "mount-env",
    "numpy",
    "scipy",
    "numba",
    "llvmlite",
    "cma",
    "optuna",
    "cmaes",
    "nevergrad",
    "torch",
    "stable-baselines3",
    "gymnasium",
    "matplotlib",
)

_REPO = Path(__file__).resolve().parents[2]


def package_versions(packages: Sequence[str] = PACKAGES) -> dict[str, str | None]:
    """Installed version of each distribution, ``None`` where it is not installed."""
    out: dict[str, str | None] = {}
    for name in packages:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def platform_info() -> dict[str, Any]:
    """CPU model, cores, machine, OS and Python: what can make two runs differ in the last bits."""
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "os": platform.platform(),
        "python": platform.python_version(),
    }


RESULT_PATHS: tuple[str, ...] = ("results", "mount_env/problems/data", "benchmarks/last_*.json")
"""Committed results, not code: a writer rewriting them (its plots before its table) does not make
the commit it records dirty."""


def git_commit(repo: Path | None = None) -> str | None:
    """The mount-env commit (``+dirty`` if tracked code differs; :data:`RESULT_PATHS` do not
    count), ``None`` outside a checkout."""
    root = Path(repo) if repo is not None else _REPO
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--", "."]
            + [f":(exclude){path}" for path in RESULT_PATHS],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}+dirty" if dirty else head


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command as a user would retype it: ``python <script relative to the repo> args``."""
    args = list(sys.argv if argv is None else argv)
    if args:
        script = Path(args[0])
        try:
            args[0] = str(script.resolve().relative_to(_REPO))
        except (ValueError, OSError):
            args[0] = script.name
    return "python " + shlex.join(args)


def collect(command: str | None = None) -> dict[str, Any]:
    """Everything a committed result records about how it was made."""
    return {
        "command": command if command is not None else command_line(),
        "commit": git_commit(),
        "versions": package_versions(),
        "platform": platform_info(),
    }


def markdown(prov: Mapping[str, Any]) -> str:
    """A short ``## Provenance`` section for a ``results.md``."""
    versions = ", ".join(f"{k} {v}" for k, v in prov.get("versions", {}).items() if v is not None)
    plat = prov.get("platform", {})
    lines = [
        "## Provenance",
        "",
        f"- command: `{prov.get('command')}`",
        f"- mount-env commit: `{prov.get('commit')}`",
        f"- versions: {versions}",
        (
            f"- platform: {plat.get('cpu')}, {plat.get('cores')} logical cores, "
            f"{plat.get('os')}, Python {plat.get('python')}"
        ),
    ]
    return "\n".join(lines) + "\n"


def compare(committed: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """What differs between two provenances in versions or platform (empty: an exact rerun).

    The commit and the command are not compared: a rerun at another commit that changes no
    number is still expected to agree exactly, and :func:`compare` says only whether bit-identity
    may be asked for.
    """
    diffs: list[str] = []
    a, b = committed.get("versions", {}), current.get("versions", {})
    for name in sorted(set(a) | set(b)):
        if name == "mount-env":
            continue
        if a.get(name) != b.get(name):
            diffs.append(f"{name}: committed {a.get(name)}, here {b.get(name)}")
    pa, pb = committed.get("platform", {}), current.get("platform", {})
    for field in ("cpu", "machine", "python"):
        if pa.get(field) != pb.get(field):
            diffs.append(f"{field}: committed {pa.get(field)}, here {pb.get(field)}")
    return diffs
