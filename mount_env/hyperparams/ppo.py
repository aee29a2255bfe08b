"""rl-zoo3's ``--conf-file mount_env.hyperparams.ppo``: ``ppo.yml`` as ``hyperparams``."""

from __future__ import annotations

from typing import Any

from . import load

hyperparams: dict[str, dict[str, Any]] = load("ppo")
"""Environment id → rl-zoo3 hyperparameters for PPO (rl-zoo3 reads this name from the module)."""
