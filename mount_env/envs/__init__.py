"""Gymnasium environments of the engine-mount problem, registered under the ``mount_env`` namespace.

Importing :mod:`mount_env` registers them (once, however often it is imported or reloaded):

- ``mount_env/EngineMount-v0``: one design per episode, reward −D in µm;
- ``mount_env/EngineMountRefine-v0``: bounded refinement moves over ``max_steps`` steps;
- ``mount_env/EngineMountRandomized-v0``: one design per episode for a randomly drawn engine
  (with ``problems=``, of a member drawn from a family of problems, see :data:`FAMILIES`).

Each takes ``problem=`` (a name of :func:`mount_env.problems.names` or a Problem): its space,
scenarios, objective and constraints; the reward is then −penalized (see :mod:`._core`).
Each has a vector twin (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
that evaluates all sub-environments in one batched call and autoresets in the same step.
"""

from __future__ import annotations

import gymnasium

from ._core import (
    CONTEXT_FIELDS,
    CONTEXT_SPAN,
    PEAK_DECADES,
    PEAK_SCALE_UM,
    REWARD_MODES,
    REWARD_TERMS,
)
from .engine_mount import EngineMountEnv, EngineMountVectorEnv
from .engine_mount_randomized import (
    DEFAULT_ENGINE_RANGES,
    FAMILIES,
    EngineMountRandomizedEnv,
    EngineMountRandomizedVectorEnv,
    EngineRanges,
    FamilyLayout,
)
from .engine_mount_refine import EngineMountRefineEnv, EngineMountRefineVectorEnv

__all__ = [
    "CONTEXT_FIELDS",
    "CONTEXT_SPAN",
    "DEFAULT_ENGINE_RANGES",
    "ENV_IDS",
    "FAMILIES",
    "PEAK_DECADES",
    "PEAK_SCALE_UM",
    "REWARD_MODES",
    "REWARD_TERMS",
    "EngineMountEnv",
    "EngineMountRandomizedEnv",
    "EngineMountRandomizedVectorEnv",
    "EngineMountRefineEnv",
    "EngineMountRefineVectorEnv",
    "EngineMountVectorEnv",
    "EngineRanges",
    "FamilyLayout",
    "register_envs",
]

_ENTRY_POINTS = {
    "mount_env/EngineMount-v0": ("engine_mount", "EngineMountEnv", "EngineMountVectorEnv"),
    "mount_env/EngineMountRefine-v0": (
        "engine_mount_refine",
        "EngineMountRefineEnv",
        "EngineMountRefineVectorEnv",
    ),
    "mount_env/EngineMountRandomized-v0": (
        "engine_mount_randomized",
        "EngineMountRandomizedEnv",
        "EngineMountRandomizedVectorEnv",
    ),
}

ENV_IDS: tuple[str, ...] = tuple(_ENTRY_POINTS)
"""Every environment id this package registers."""


def register_envs() -> None:
    """Register every id with Gymnasium unless already registered (re-import, reload, plugins)."""
    for env_id, (module, single, vector) in _ENTRY_POINTS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point=f"mount_env.envs.{module}:{single}",
            vector_entry_point=f"mount_env.envs.{module}:{vector}",
        )


register_envs()
