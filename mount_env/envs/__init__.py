"""Gymnasium environments of the engine-mount problem, registered under the ``mount_env`` namespace.

Importing :mod:`mount_env` registers them (once, however often it is imported or reloaded):

- ``mount_env/EngineMount-v0``: one design per episode, reward −D in µm;
- ``mount_env/EngineMountRefine-v0``: bounded refinement moves over ``max_steps`` steps;
- ``mount_env/EngineMountRefine-v1``: the same task observing the constraint slacks and the
  fraction of steps left, its horizon registered (``max_episode_steps`` 20, see
  :data:`MAX_EPISODE_STEPS`);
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
from .engine_mount_refine_v1 import HORIZON, EngineMountRefineV1Env, EngineMountRefineV1VectorEnv

__all__ = [
    "CONTEXT_FIELDS",
    "CONTEXT_SPAN",
    "DEFAULT_ENGINE_RANGES",
    "ENV_IDS",
    "FAMILIES",
    "MAX_EPISODE_STEPS",
    "PEAK_DECADES",
    "PEAK_SCALE_UM",
    "REWARD_MODES",
    "REWARD_TERMS",
    "EngineMountEnv",
    "EngineMountRandomizedEnv",
    "EngineMountRandomizedVectorEnv",
    "EngineMountRefineEnv",
    "EngineMountRefineV1Env",
    "EngineMountRefineV1VectorEnv",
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
    "mount_env/EngineMountRefine-v1": (
        "engine_mount_refine_v1",
        "EngineMountRefineV1Env",
        "EngineMountRefineV1VectorEnv",
    ),
}

MAX_EPISODE_STEPS: dict[str, int] = {"mount_env/EngineMountRefine-v1": HORIZON}
"""The registered ``max_episode_steps`` (``gym.make`` wraps ``TimeLimit``); the v0 ids have none.
EngineMount-v0 and EngineMountRandomized-v0 end after one step by themselves, and a ``TimeLimit``
of 1 would change their steps' output (``truncated=True`` beside ``terminated=True``) and make
``gym.make_vec`` hand their vector twins a ``max_episode_steps`` argument; EngineMountRefine-v0
keeps its in-env truncation at ``max_steps`` unregistered, as its committed results were made."""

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
            max_episode_steps=MAX_EPISODE_STEPS.get(env_id),
        )


register_envs()
