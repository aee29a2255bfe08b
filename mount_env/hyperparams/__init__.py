"""rl-zoo3 hyperparameter files of the mount_env environments, shipped with the package.

``<algo>.yml`` holds one entry per environment id in rl-zoo3's format; the modules
:mod:`mount_env.hyperparams.ppo` and :mod:`mount_env.hyperparams.sac` expose the same entries as
``hyperparams``, which is what rl-zoo3 reads from a module, so that

    python -m rl_zoo3.train --algo ppo --env mount_env/EngineMount-v0 --gym-packages mount_env \\
        --conf-file mount_env.hyperparams.ppo

works from any directory once mount-env is installed, without knowing where the files are.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["ALGORITHMS", "load", "path"]

ALGORITHMS: tuple[str, ...] = ("ppo", "sac")
"""The algorithms with a hyperparameter file (``<algo>.yml``)."""


def _check(algo: Any) -> str:
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {list(ALGORITHMS)}, got {algo!r}")
    return str(algo)


def path(algo: str) -> Path:
    """The installed ``<algo>.yml``, for rl-zoo3's ``--conf-file`` (ValueError for another algo)."""
    return Path(str(resources.files(__name__).joinpath(f"{_check(algo)}.yml")))


def load(algo: str) -> dict[str, dict[str, Any]]:
    """The entries of ``<algo>.yml``: environment id → rl-zoo3 hyperparameters (a fresh dict).

    Needs PyYAML (a dependency of rl-zoo3 and of dask).
    """
    import yaml

    text = resources.files(__name__).joinpath(f"{_check(algo)}.yml").read_text(encoding="utf-8")
    return yaml.safe_load(text)
