"""rl-zoo3's ``--conf-file mount_env.hyperparams.sac``: ``sac.yml`` as ``hyperparams``."""

from __future__ import annotations

from typing import Any

from . import load

hyperparams: dict[str, dict[str, Any]] = load("sac")
"""Environment id → rl-zoo3 hyperparameters for SAC (rl-zoo3 reads this name from the module)."""
