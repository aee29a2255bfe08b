"""Run any registered optimiser on a batched objective or on a Gymnasium environment.

Both entry points build a :class:`~optimizers.base.BudgetedObjective`, hand it to the plugin and
turn what it recorded into a :class:`~optimizers.base.RunResult`. The plugin never touches the
counter, so the budget holds whatever the plugin does.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from .base import BudgetedObjective, BudgetExhausted, Optimizer, RunResult, _is_int
from .registry import get

__all__ = ["BudgetedEnv", "env_objective", "minimize", "run"]


def _positive_int(what: str, value: Any) -> int:
    if not _is_int(value) or value < 1:
        raise ValueError(f"{what} must be a positive integer, got {value!r}")
    return int(value)


def _resolve_seed(seed: Any) -> int:
    """None draws fresh entropy; the drawn seed is kept in the result so the run can be replayed."""
    if seed is None:
        return int(np.random.SeedSequence().entropy % 2**63)
    if not _is_int(seed) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    return int(seed)


def _execute(
    cls: type[Optimizer],
    objective: BudgetedObjective,
    seed: int,
    options: dict[str, Any],
    env: Any = None,
) -> RunResult:
    rng = np.random.default_rng(seed)
    optimizer = cls(dim=objective.dim, budget=objective.budget, rng=rng, **options)
    start = time.perf_counter()
    try:
        optimizer.optimize(objective, env=env)
    except BudgetExhausted:
        pass
    except Exception:
        # A library may wrap our exceptions (scipy turns ValueError into RuntimeError): surface
        # the objective's own error, and treat anything raised after the stop as the stop.
        if objective.failure is not None:
            raise objective.failure from None
        if not objective.stopped:
            raise
    wall = time.perf_counter() - start
    if objective.failure is not None:  # raised, then swallowed by the plugin
        raise objective.failure
    if objective.best_x is None:
        raise RuntimeError(f"optimiser {cls.name!r} finished without evaluating anything")
    best_x = objective.best_x
    design = None
    if objective.to_physical is not None:
        design = np.asarray(objective.to_physical(best_x[None, :]), dtype=float)[0]
    return RunResult(
        best_x=best_x,
        best_design=design,
        best_value=objective.best_value,
        history=objective.history(),
        evaluations=objective.evaluations,
        wall_time_s=wall,
        seed=seed,
        options=dict(optimizer.config),
        optimizer=cls.name,
        budget=objective.budget,
        extra=dict(optimizer.extra),
    )


def minimize(
    name: str,
    objective: Callable[[np.ndarray], Any],
    dim: int,
    budget: int,
    seed: int | None = None,
    **options: Any,
) -> RunResult:
    """Minimise a batched black box on [-1, 1]^dim with the optimiser ``name``.

    ``objective`` takes an array (n, dim) and returns n finite values. ``budget`` counts
    evaluations (rows); the run stops the moment it is spent. ``seed`` fixes every random draw
    (None draws one and records it in the result).
    """
    cls = get(name)
    dim = _positive_int("dim", dim)
    budget = _positive_int("budget", budget)
    seed = _resolve_seed(seed)
    if not callable(objective):
        raise TypeError(f"objective must be callable, got {objective!r}")
    return _execute(cls, BudgetedObjective(objective, dim, budget), seed, options)


def _action_dim(env: Any) -> int:
    space = getattr(env, "action_space", None)
    ok = (
        isinstance(space, gym.spaces.Box)
        and len(space.shape) == 1
        and np.all(space.low == -1.0)
        and np.all(space.high == 1.0)
    )
    if not ok:
        raise ValueError(f"the environment's action space must be Box(-1, 1, (d,)), got {space!r}")
    return int(space.shape[0])


def env_objective(env: gym.Env, seed: int) -> Callable[[np.ndarray], np.ndarray]:
    """The environment as a batched objective: value = -reward (D in µm for this project's env).

    It uses ``env.unwrapped.reward_batch`` when the environment has it, else one reset and one
    step per row (the episodes are single-step).
    """
    dtype = env.action_space.dtype
    env.reset(seed=seed)
    batch = getattr(env.unwrapped, "reward_batch", None)
    if callable(batch):

        def values(X: np.ndarray) -> np.ndarray:
            return -np.asarray(batch(X.astype(dtype)), dtype=float)

        return values

    def values_by_step(X: np.ndarray) -> np.ndarray:
        out = np.empty(len(X))
        for i, a in enumerate(X.astype(dtype)):
            env.reset()
            _, reward, *_ = env.step(a)
            out[i] = -float(reward)
        return out

    return values_by_step


class BudgetedEnv(gym.Wrapper):
    """An environment whose every step is charged to a :class:`BudgetedObjective` and recorded.

    The RL plugins train on this, so their environment steps are the budget's evaluations.
    """

    def __init__(self, env: gym.Env, objective: BudgetedObjective) -> None:
        super().__init__(env)
        self.objective = objective

    def step(self, action: Any) -> Any:
        out: list[Any] = []

        def one_step(X: np.ndarray) -> np.ndarray:
            out[:] = self.env.step(X[0].astype(self.env.action_space.dtype))
            return np.array([-float(out[1])])

        self.objective.evaluate(np.asarray(action, dtype=float).reshape(1, -1), one_step)
        return tuple(out)


def run(
    name: str,
    env: gym.Env,
    budget: int,
    seed: int | None = None,
    **options: Any,
) -> RunResult:
    """Run the optimiser ``name`` on a single-step Gymnasium environment of this project.

    The value of an action is -reward (D in µm for ``mount_env/EngineMount-v0``); every row is
    one environment step and counts against ``budget``. ``best_design`` is the physical design
    when the environment has a ``design_space``.
    """
    cls = get(name)
    dim = _action_dim(env)
    budget = _positive_int("budget", budget)
    seed = _resolve_seed(seed)
    space = getattr(env.unwrapped, "design_space", None)
    to_physical = getattr(space, "to_physical", None)
    # The environment's own randomness gets a stream independent of the optimiser's.
    env_seed = int(np.random.SeedSequence([seed, 1]).generate_state(1)[0])
    fn = env_objective(env, env_seed)
    objective = BudgetedObjective(
        fn, dim, budget, to_physical=to_physical, point_dtype=env.action_space.dtype
    )
    return _execute(cls, objective, seed, options, env=env)
