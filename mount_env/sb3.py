"""The batched vector environments as a Stable-Baselines3 ``VecEnv``.

SB3's ``DummyVecEnv`` steps N single environments one after the other, each step one batch-of-one
evaluation; :class:`MountVecEnv` steps the project's vector twin (``vector_entry_point``), which
evaluates all N in one batched call. Everything SB3 sees is the same as through ``DummyVecEnv``
over ``gym.make(env_id, **env_kwargs)`` (same seeds, same actions): observations, float32 rewards,
``dones = terminated | truncated``, one info dict per sub-environment with
``"TimeLimit.truncated"`` and, when an episode ended, ``"terminal_observation"``, and the
``reset_infos``. Swapping one for the other changes only the speed.

This works because the vector twins autoreset in the same step (``AutoresetMode.SAME_STEP``), as
``DummyVecEnv`` does: the step's info of an ended episode sits in ``infos["final_info"]``, its
last observation in ``infos["final_obs"]`` and the new episode's reset info in ``infos``.

Importing this module imports stable-baselines3 (and torch); ``import mount_env`` does not. That
import leaves Python's and numpy's global random states as they were.
"""

from __future__ import annotations

import copy
import numbers
import os
import random
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from .envs import ENV_IDS

# SB3's first import draws from Python's global ``random``: this import must leave it as it was.
_caller_random = random.getstate(), np.random.get_state()  # noqa: NPY002
try:
    from stable_baselines3.common.vec_env.base_vec_env import (
        VecEnv,
        VecEnvIndices,
        VecEnvStepReturn,
    )
finally:
    random.setstate(_caller_random[0])
    np.random.set_state(_caller_random[1])  # noqa: NPY002
    del _caller_random

__all__ = ["MountVecEnv", "batched", "make_vec_env"]

_PER_ENV_ATTRIBUTES = ("np_random", "np_random_seed")
"""Vector-env attributes that hold one value per sub-environment (indexed by ``get_attr``)."""


def make_vec_env(
    env_id: str,
    n_envs: int,
    *,
    seed: int | None = None,
    monitor: bool = True,
    **env_kwargs: Any,
) -> VecEnv:
    """``n_envs`` sub-environments of ``env_id`` as one SB3 ``VecEnv`` stepped in one batched call.

    ``env_kwargs`` go to the environment (``problem=``, ``max_steps=``, ...). ``seed`` is applied
    at the first reset, sub-environment i getting ``seed + i``, as SB3's own ``make_vec_env`` and
    ``VecEnv.seed`` do; it also seeds the action space. With ``monitor`` (the default) the adapter
    is wrapped in SB3's ``VecMonitor``, so that an agent logs ``ep_rew_mean``/``ep_len_mean`` and
    ``evaluate_policy`` reads whole episodes, as SB3's own ``make_vec_env`` gives with its
    ``Monitor`` per env; ``monitor=False`` returns the bare :class:`MountVecEnv`. Raises
    ValueError for ``n_envs < 1``, an unregistered id (listing this package's ids) or an id
    without a vector entry point.
    """
    if isinstance(n_envs, bool) or not isinstance(n_envs, numbers.Integral) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    if seed is not None and (
        isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0
    ):
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
    if not isinstance(monitor, bool | np.bool_):
        raise ValueError(f"monitor must be True or False, got {monitor!r}")
    if not isinstance(env_id, str) or env_id not in gym.registry:
        raise ValueError(
            f"env_id {env_id!r} is not a registered Gymnasium id; mount_env ids: {list(ENV_IDS)}"
        )
    if gym.registry[env_id].vector_entry_point is None:
        with_vector = [i for i, spec in gym.registry.items() if spec.vector_entry_point is not None]
        raise ValueError(
            f"env_id {env_id!r} has no vector_entry_point, so it cannot be stepped in one batched "
            f"call; ids with one: {sorted(with_vector)}"
        )
    venv = gym.make_vec(
        env_id, num_envs=int(n_envs), vectorization_mode="vector_entry_point", **env_kwargs
    )
    adapter = MountVecEnv(venv)
    if seed is not None:
        adapter.seed(int(seed))
        adapter.action_space.seed(int(seed))
    if monitor:
        from stable_baselines3.common.vec_env import VecMonitor

        return VecMonitor(adapter)
    return adapter


_MONITOR_ENTRY_POINT = "stable_baselines3.common.monitor:Monitor"
_SPEC_FIELDS = (
    "entry_point",
    "vector_entry_point",
    "max_episode_steps",
    "order_enforce",
    "disable_env_checker",
    "reward_threshold",
    "nondeterministic",
)
"""The ``EnvSpec`` fields a sub-environment must share with the registry: the vector twin is
built from the registered id, so a sub-environment made otherwise would not be reproduced."""


_TIME_LIMIT = gym.wrappers.common.TimeLimit
"""The TimeLimit class at this module's import: gymnasium's own, or rl-zoo3's PatchedTimeLimit
when ``rl_zoo3.gym_patches`` was imported first (on gymnasium 1.x it patches this very module)."""


def _make_wrappers() -> frozenset[type]:
    """The wrappers ``gym.make`` adds by the spec, which the vector twin's ``make_vec``
    reproduces. Read at each check, not at import: ``rl_zoo3.gym_patches`` (imported by rl-zoo3's
    train and enjoy) replaces ``gymnasium.wrappers.TimeLimit`` and the registry's with its
    ``PatchedTimeLimit``, so which class ``gym.make`` wraps with depends on what was imported
    when; both are accepted, in either order."""
    from gymnasium.envs import registration

    limits = {_TIME_LIMIT, gym.wrappers.TimeLimit, getattr(registration, "TimeLimit", _TIME_LIMIT)}
    return frozenset({*limits, gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker})


def _wrapper_chain(env: gym.Env) -> list[type]:
    chain = []
    while isinstance(env, gym.Wrapper):
        chain.append(type(env))
        env = env.env
    return chain


def batched(venv: VecEnv) -> VecEnv:
    """rl-zoo3's ``vec_env_wrapper``: the zoo's ``DummyVecEnv`` replaced by the batched adapter.

    rl-zoo3 builds a ``DummyVecEnv`` of ``Monitor``-wrapped single environments and then calls
    the hyperparameter ``vec_env_wrapper`` on it (``vec_env_wrapper: mount_env.sb3.batched``), for
    the training env and the evaluation env alike. This returns a :class:`MountVecEnv` of the same
    id, environment kwargs (read from the sub-environments' ``spec``) and number of environments,
    with the seeds and reset options the zoo set for the next reset and the zoo's (seeded) action
    space, wrapped in a ``VecMonitor`` that keeps the Monitors' record: with the Monitors' files
    (``<save path>/<i>.monitor.csv``, deleted as they are still empty) one ``monitor.csv`` in the
    same folder, which rl-zoo3's plots and ``load_results`` read, and their ``info_keywords``. The
    ``DummyVecEnv`` is closed. Since the adapter gives what the ``DummyVecEnv`` would, training
    changes only in speed.

    Raises ValueError, naming what, for anything it cannot reproduce: a ``VecEnv`` other than a
    ``DummyVecEnv``, an id that is not this package's, sub-environments that differ from each
    other or from the registered spec, or wrappers besides the zoo's ``Monitor`` (an
    ``env_wrapper`` hyperparameter: the adapter has no single environments to wrap).
    """
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    if not isinstance(venv, DummyVecEnv):
        raise ValueError(
            "batched (rl-zoo3's vec_env_wrapper) replaces rl-zoo3's DummyVecEnv of single "
            f"environments, got a {type(venv).__name__}; drop vec_env_wrapper to keep it "
            "(rl_zoo3.enjoy uses a SubprocVecEnv for --n-envs > 1: pass --n-envs 1)"
        )
    specs = venv.get_attr("spec")
    spec = specs[0]
    if spec is None or spec.id not in ENV_IDS:
        raise ValueError(
            f"batched: the environment {None if spec is None else spec.id!r} is not one of "
            f"mount_env's ids {list(ENV_IDS)}"
        )
    registered = gym.spec(spec.id)
    for i, sub in enumerate(specs):
        if sub is None or sub.id != spec.id or not _same_options(sub.kwargs, spec.kwargs):
            raise ValueError(
                f"batched: sub-environment {i} is {sub!r}, not the same environment as "
                f"sub-environment 0 ({spec.id!r} with kwargs {spec.kwargs!r})"
            )
        for field in _SPEC_FIELDS:
            if getattr(sub, field) != getattr(registered, field):
                raise ValueError(
                    f"batched: sub-environment {i} has spec.{field} = {getattr(sub, field)!r}, "
                    f"the registered {spec.id!r} has {getattr(registered, field)!r}; the batched "
                    "adapter is built from the registered id"
                )
        wrappers = [w.entry_point for w in sub.additional_wrappers]
        chain = _wrapper_chain(venv.envs[i])  # also wrappers that leave no trace in the spec
        inner = type(venv.envs[i].unwrapped)
        if (
            wrappers != [_MONITOR_ENTRY_POINT]
            or chain[0] is not Monitor
            or not set(chain[1:]) <= _make_wrappers()
            or f"{inner.__module__}:{inner.__name__}" != registered.entry_point
        ):
            names = [f"{w.__module__}:{w.__name__}" for w in chain]
            raise ValueError(
                f"batched: sub-environment {i} has the wrappers {names} (outermost first; in its "
                f"spec, outermost last: {wrappers}) around a {inner.__name__}; the batched "
                f"adapter reproduces only rl-zoo3's Monitor ({_MONITOR_ENTRY_POINT!r}) around "
                "what gym.make builds: drop the env_wrapper hyperparameter or the vec_env_wrapper"
            )
    monitors: list[Monitor] = list(venv.envs)
    if any(m.reset_keywords for m in monitors):
        raise ValueError(
            "batched: the Monitors have reset_keywords "
            f"{monitors[0].reset_keywords!r}, which VecMonitor does not record"
        )
    info_keywords = tuple(monitors[0].info_keywords)
    files = [m.results_writer.file_handler.name for m in monitors if m.results_writer is not None]
    folders = {os.path.dirname(f) for f in files}
    if files and (len(files) != len(monitors) or len(folders) != 1):
        raise ValueError(f"batched: the Monitors write {files}, not one file each in one folder")

    adapter = make_vec_env(spec.id, venv.num_envs, monitor=False, **spec.kwargs)
    for name in ("observation_space", "action_space"):
        if getattr(adapter, name) != getattr(venv, name):
            adapter.close()
            raise ValueError(
                f"batched: the vector environment's {name} {getattr(adapter, name)} is not the "
                f"sub-environments' {getattr(venv, name)}"
            )
    adapter.action_space = venv.action_space  # seeded by the zoo (SB3 make_vec_env: seed + 0)
    adapter._seeds = list(venv._seeds)
    adapter._options = copy.deepcopy(list(venv._options))
    venv.close()
    for name in files:
        with open(name, encoding="utf-8") as handle:
            empty = sum(1 for _ in handle) <= 2  # the JSON line and the CSV header: no episode
        if empty:
            os.remove(name)
    filename = os.path.join(folders.pop(), Monitor.EXT) if files else None
    return VecMonitor(adapter, filename=filename, info_keywords=info_keywords)


def _same_options(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    if a.keys() != b.keys():
        return False
    for key in a:
        x, y = a[key], b[key]
        if isinstance(x, np.ndarray | list | tuple) or isinstance(y, np.ndarray | list | tuple):
            try:
                if not np.array_equal(np.asarray(x), np.asarray(y)):
                    return False
            except (TypeError, ValueError):  # ragged or odd objects: compare as they are
                if x is not y:
                    return False
        elif x != y:
            return False
    return True


def _columns(infos: Mapping[str, Any], n: int, skip: Iterable[str] = ()) -> list[dict[str, Any]]:
    """Gymnasium's batched infos (``key`` arrays with ``_key`` masks) as n per-env info dicts.

    Each value is what the single environment returns: a (n,) array gives Python scalars
    (``.tolist()``, as ``.item()``), a (n, ...) array one copied row per env, a nested dict a
    nested dict; a sub-environment gets a key only where its mask ``_key`` is set.
    """
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    skip = set(skip)
    for key, value in infos.items():
        if key in skip or (key.startswith("_") and key[1:] in infos):
            continue
        mask = infos.get(f"_{key}")
        rows = range(n) if mask is None else np.flatnonzero(mask).tolist()
        if isinstance(value, Mapping):
            nested = _columns(value, n)
            for i in rows:
                out[i][key] = nested[i]
            continue
        array = np.asarray(value)
        values = array.tolist() if array.ndim == 1 else list(array.copy())
        for i in rows:
            out[i][key] = values[i]
    return out


class MountVecEnv(VecEnv):
    """A Gymnasium ``VectorEnv`` with same-step autoreset presented as an SB3 ``VecEnv``.

    ``venv`` is the vector environment (``self.venv``); see :func:`make_vec_env`. Attributes
    the sub-environments share (``problem``, ``design_space``, ``max_steps``, ...) are read with
    ``get_attr`` and set for all with ``set_attr``; per-sub-environment state cannot be changed one
    sub-environment at a time, since they are rows of one vector environment.
    """

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        if not isinstance(venv, gym.vector.VectorEnv):
            raise ValueError(f"venv must be a gymnasium VectorEnv, got {type(venv).__name__}")
        mode = venv.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"venv must autoreset in the same step (metadata['autoreset_mode'] == "
                f"AutoresetMode.SAME_STEP, as DummyVecEnv does), got {mode!r}"
            )
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.metadata = dict(venv.metadata)
        self._actions: np.ndarray | None = None
        self._all = np.ones(self.num_envs, dtype=np.bool_)

    # --- reset and step ------------------------------------------------------------------------

    def _option_groups(self) -> list[tuple[np.ndarray, dict[str, Any]]]:
        """Sub-environments with equal pending options, each group reset in one call."""
        groups: list[tuple[np.ndarray, dict[str, Any]]] = []
        for i, options in enumerate(self._options):
            options = options or {}
            for mask, shared in groups:
                if _same_options(shared, options):
                    mask[i] = True
                    break
            else:
                mask = np.zeros(self.num_envs, dtype=np.bool_)
                mask[i] = True
                groups.append((mask, dict(options)))
        return groups

    def reset(self) -> np.ndarray:
        """Reset every sub-environment with the pending seeds and options (then forgotten)."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        groups = self._option_groups()
        obs = None
        for mask, options in groups:
            if len(groups) > 1:
                options = {**options, "reset_mask": mask}
            obs, infos = self.venv.reset(seed=seeds, options=options or None)
            rows = _columns(infos, self.num_envs)
            for i in np.flatnonzero(mask):
                self.reset_infos[i] = rows[i]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait called without step_async")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, infos = self.venv.step(actions)
        terminated = np.asarray(terminated, dtype=np.bool_)
        truncated = np.asarray(truncated, dtype=np.bool_)
        dones = terminated | truncated
        n = self.num_envs
        out = _columns(infos, n, skip=("final_obs", "final_info"))
        if dones.any():
            ended = _columns(infos.get("final_info", {}), n)
            final_obs = infos.get("final_obs")
            for i in np.flatnonzero(dones).tolist():
                self.reset_infos[i] = out[i]
                ended[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                ended[i]["terminal_observation"] = final_obs[i]
                out[i] = ended[i]
        for i in np.flatnonzero(~dones).tolist():
            out[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, out

    def close(self) -> None:
        self.venv.close()

    # --- attributes and methods ----------------------------------------------------------------

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        chosen = list(self._get_indices(indices))
        for i in chosen:
            if (
                isinstance(i, bool)
                or not isinstance(i, numbers.Integral)
                or not (0 <= i < self.num_envs)
            ):
                raise ValueError(
                    f"indices must be sub-environment indices in [0, {self.num_envs}), got {i!r}"
                )
        return [int(i) for i in chosen]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector environment's attribute once per index (shared by its sub-environments);
        ``np_random`` and ``np_random_seed`` give each sub-environment its own."""
        chosen = self._indices(indices)
        value = getattr(self.venv, attr_name)  # AttributeError if absent, as has_attr expects
        if attr_name in _PER_ENV_ATTRIBUTES:
            return [value[i] for i in chosen]
        return [value for _ in chosen]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set a shared attribute of the vector environment; only for all sub-environments."""
        chosen = self._indices(indices)
        if sorted(set(chosen)) != list(range(self.num_envs)):
            raise NotImplementedError(
                f"set_attr({attr_name!r}) on indices {chosen}: the {self.num_envs} "
                "sub-environments are rows of one vector environment and share its attributes; "
                "set it for all (indices=None)"
            )
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Only ``render`` (each sub-environment's picture): no sub-environment exists as an
        object of its own to call a method on; call ``self.venv``'s batched methods instead."""
        chosen = self._indices(indices)
        if method_name == "render" and not method_args and not method_kwargs:
            images = self.get_images()
            return [images[i] for i in chosen]
        raise NotImplementedError(
            f"env_method({method_name!r}): the sub-environments are rows of one vector "
            "environment, not objects with methods; only 'render' is supported (call the vector "
            f"environment's own methods on .venv, a {type(self.venv.unwrapped).__name__})"
        )

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """False for each: the sub-environments are not single environments to wrap."""
        del wrapper_class
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but this method assumes it is "
                "`rgb_array` to obtain images.",
                stacklevel=2,
            )
            return [None for _ in range(self.num_envs)]
        return list(self.venv.render())
