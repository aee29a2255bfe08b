"""Run any registered optimiser on a batched objective or on a Gymnasium environment.

Both entry points build a :class:`~optimizers.base.BudgetedObjective`, hand it to the plugin and
turn what it recorded into a :class:`~optimizers.base.RunResult`. The plugin never touches the
counter, so the budget holds whatever the plugin does.

What :func:`run` accepts depends on the optimiser's ``kind``:

- ``population`` and ``sequential`` optimisers search over actions, so the action must *be* the
  design: the environment must score actions directly with ``env.unwrapped.reward_batch``
  (:func:`check_design_env`). A sequential environment such as ``EngineMountRefine-v0``, whose
  action is a move from the current design, is refused: its "best action" is no design at all.
- ``rl`` optimisers train on environment steps, so they also accept a sequential environment.
  There the result is the best *design visited* (each step's ``info["design"]``) and its value;
  ``best_x`` is that design normalised with ``design_space.to_normalized``.

Constraints (see :mod:`optimizers.base`): the objective of :func:`minimize` may return a
:class:`~optimizers.base.ConstrainedValues`. The runner hands unconstrained optimisers its
penalised value and constraint-handling ones (``handles_constraints = True``) the objective's value
and the constraint values apart, and reports the best penalised and the best feasible design. A
design environment may offer the same through ``env.unwrapped.constrained_batch(actions)``
(see :func:`env_objective`); without it, its actions are unconstrained, as today.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from .base import (
    BudgetedObjective,
    BudgetExhausted,
    ConstrainedValues,
    Optimizer,
    RunResult,
    _is_int,
)
from .registry import get

__all__ = [
    "BudgetedEnv",
    "check_design_env",
    "design_env_ids",
    "env_objective",
    "is_design_env",
    "minimize",
    "run",
]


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
    # The count and the budget as the runner handed them over: what the plugin reports is checked
    # against these after the run, since a plugin can rebind any attribute of the objective.
    charge, budget = objective._charge, objective.budget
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
    spent = charge(0)
    if (
        objective._charge is not charge
        or objective.budget != budget
        or objective.values.size != spent
    ):
        raise RuntimeError(
            f"optimiser {cls.name!r} tampered with the objective's record: {spent} evaluations "
            f"were counted on a budget of {budget}, the objective now holds "
            f"{objective.values.size} values, a budget of {objective.budget!r} and a count of "
            f"{objective.evaluations!r}"
        )
    if objective.best_x is None:
        raise RuntimeError(f"optimiser {cls.name!r} finished without evaluating anything")
    best_x = objective.best_x
    design = None
    if objective.designs_from_steps:  # the action was a move: report the design it led to
        design = objective.best_design
        if design is not None and objective.to_normalized is not None:
            best_x = np.clip(objective.to_normalized(design[None, :])[0], -1.0, 1.0)
    elif objective.to_physical is not None:
        design = np.asarray(objective.to_physical(best_x[None, :]), dtype=float)[0]
    m = objective.n_constraints or 0
    feasible_x = objective.best_feasible_x if m else best_x
    feasible_design = design if not m else _physical(objective, feasible_x)
    return RunResult(
        best_x=best_x,
        best_design=design,
        best_value=objective.best_value,
        history=objective.history(),
        evaluations=spent,
        wall_time_s=wall,
        seed=seed,
        options=dict(optimizer.config),
        optimizer=cls.name,
        budget=budget,
        extra=dict(optimizer.extra),
        n_constraints=m,
        feasible=objective.feasible,
        objective_values=objective.objective_values,
        best_feasible_value=objective.best_feasible_value if m else objective.best_value,
        best_feasible_x=feasible_x,
        best_feasible_design=feasible_design,
        feasible_found=feasible_x is not None,
    )


def _physical(objective: BudgetedObjective, x: np.ndarray | None) -> np.ndarray | None:
    if x is None or objective.to_physical is None:
        return None
    return np.asarray(objective.to_physical(x[None, :]), dtype=float)[0]


def minimize(
    name: str,
    objective: Callable[[np.ndarray], Any],
    dim: int,
    budget: int,
    seed: int | None = None,
    **options: Any,
) -> RunResult:
    """Minimise a batched black box on [-1, 1]^dim with the optimiser ``name``.

    ``objective`` takes an array (n, dim) and returns n finite values, or, for a constrained
    problem, a :class:`~optimizers.base.ConstrainedValues` (value (n,), constraints (n, m) with
    g <= 0 feasible, and the problem's penalised value (n,)). An optimiser that does not handle
    constraints minimises the penalised value; one that does gets value and constraints apart.
    ``budget`` counts evaluations (rows; each design once, whoever reads which part); the run
    stops the moment it is spent. ``seed`` fixes every random draw (None draws one and records it
    in the result). The result has the best penalised and the best feasible design.
    """
    cls = get(name)
    dim = _positive_int("dim", dim)
    budget = _positive_int("budget", budget)
    seed = _resolve_seed(seed)
    if not callable(objective):
        raise TypeError(f"objective must be callable, got {objective!r}")
    gradient_fn = None
    if cls.kind == "gradient":
        gradient_fn = getattr(objective, "value_and_gradient", None)
        if not callable(gradient_fn):
            raise ValueError(
                f"optimiser {name!r} is of kind 'gradient' and needs exact gradients: the "
                "objective must have a value_and_gradient(X) method returning "
                "optimizers.GradientValues (a mount_env Problem has one), got "
                f"{type(objective).__name__}"
            )
    objective_ = BudgetedObjective(objective, dim, budget, gradient_fn=gradient_fn)
    return _execute(cls, objective_, seed, options)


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


def _env_label(env: Any) -> str:
    spec = getattr(env, "spec", None)
    return repr(spec.id) if spec is not None else type(getattr(env, "unwrapped", env)).__name__


def is_design_env(env: Any) -> bool:
    """True when the action is the design: the environment scores actions with ``reward_batch``.

    ``reward_batch(actions)`` exists only where the reward is a function of the action alone (a
    one-step design environment), which is what a black-box search over actions needs.
    """
    return callable(getattr(getattr(env, "unwrapped", env), "reward_batch", None))


def design_env_ids(namespace: str | None = "mount_env") -> list[str]:
    """The registered Gymnasium ids in ``namespace`` whose environment is a design environment.

    Read from the registry's entry points, without building an environment.
    """
    from gymnasium.envs.registration import load_env_creator

    ids = []
    for env_id, spec in gym.registry.items():
        if spec.namespace != namespace:
            continue
        try:
            creator = spec.entry_point
            creator = load_env_creator(creator) if isinstance(creator, str) else creator
        except Exception:  # an entry point that does not load is no choice to offer
            continue
        if callable(getattr(creator, "reward_batch", None)):
            ids.append(env_id)
    return sorted(ids)


def check_design_env(env: Any, what: str = "env", hint: str = "") -> None:
    """Refuse an environment whose action is not a design; ``what`` names the parameter or flag.

    The one check behind :func:`run` and ``experiments/compare.py``: on a sequential environment
    the best action is a move from some start, so its "design" and value would be wrong.
    """
    if is_design_env(env):
        return
    spec = getattr(env, "spec", None)
    namespace = spec.namespace if spec is not None and spec.namespace else "mount_env"
    allowed = ", ".join(design_env_ids(namespace)) or "none registered"
    raise ValueError(
        f"{what}: {_env_label(env)} is not a one-step design environment (its action is not a "
        "design: env.unwrapped has no reward_batch(actions)), so the best action would not be "
        f"the best design; allowed: a design environment, e.g. {allowed}{hint}"
    )


def env_objective(env: gym.Env, seed: int) -> Callable[[np.ndarray], Any]:
    """A design environment as a batched objective: value = -reward (D in µm for this project).

    It scores whole batches with ``env.unwrapped.reward_batch`` after one ``reset(seed=seed)``;
    an environment without it is refused (:func:`check_design_env`).

    A constrained design environment may also define ``constrained_batch(actions)``, returning a
    :class:`~optimizers.base.ConstrainedValues` for the batch in one evaluation (its ``penalized``
    being -``reward_batch(actions)``); the runner then uses it instead of ``reward_batch``, so
    constraint-handling optimisers see the constraints and the result reports feasibility.
    """
    check_design_env(env)
    dtype = env.action_space.dtype
    env.reset(seed=seed)
    constrained = getattr(env.unwrapped, "constrained_batch", None)
    if callable(constrained):

        def constrained_values(X: np.ndarray) -> Any:
            return constrained(X.astype(dtype))

        return constrained_values
    batch = env.unwrapped.reward_batch

    def values(X: np.ndarray) -> np.ndarray:
        return -np.asarray(batch(X.astype(dtype)), dtype=float)

    return values


def _steps_only(X: np.ndarray) -> np.ndarray:
    raise ValueError(
        "on a sequential environment an action is a move, not a design: only environment steps "
        "(BudgetedEnv.step) can be evaluated"
    )


class BudgetedEnv(gym.Wrapper):
    """An environment whose every step is charged to a :class:`BudgetedObjective` and recorded.

    The RL plugins train on this, so their environment steps are the budget's evaluations.

    On a constrained design environment (one with ``constrained_batch``, which :func:`run` then
    scores with) a step is recorded as that environment scores a batch: the step's value and
    constraints with −reward as the penalised value. Plain −rewards there would record a
    constrained problem as unconstrained (m = 0), and the run would fail at the first batched
    evaluation (the final policy's), which reports the m constraints.
    """

    def __init__(self, env: gym.Env, objective: BudgetedObjective) -> None:
        super().__init__(env)
        self.objective = objective

    def _scored(self, action: np.ndarray, reward: float, info: Any) -> Any:
        """The step as the objective records it: −reward, or value, constraints and −reward."""
        penalized = np.array([-reward])
        unwrapped = self.env.unwrapped
        constrained = getattr(unwrapped, "constrained_batch", None)
        if self.objective.designs_from_steps or not callable(constrained):
            return penalized
        names = getattr(unwrapped, "constraint_names", None)
        reported = info.get("constraints") if isinstance(info, dict) else None
        if (
            names is not None
            and isinstance(reported, dict)
            and "value" in info
            and all(name in reported for name in names)
        ):
            value = np.array([float(info["value"])])
            g = np.array([[float(reported[name]) for name in names]]).reshape(1, len(names))
        else:  # the step's info does not say: score the action as run() does (state untouched)
            scored = constrained(action[None, :])
            value, g = np.asarray(scored.value, dtype=float), scored.constraints
        return ConstrainedValues(value, np.asarray(g, dtype=float), penalized)

    def step(self, action: Any) -> Any:
        out: list[Any] = []
        objective = self.objective
        before = objective.best_value

        def one_step(X: np.ndarray) -> Any:
            a = X[0].astype(self.env.action_space.dtype)
            out[:] = self.env.step(a)
            return self._scored(a, float(out[1]), out[4] if len(out) > 4 else None)

        objective.evaluate(np.asarray(action, dtype=float).reshape(1, -1), one_step)
        if objective.designs_from_steps:  # the action was a move: keep the design it reached
            info = out[4] if len(out) > 4 else None
            design = info.get("design") if isinstance(info, dict) else None
            if design is None:
                raise objective._fail(
                    ValueError(
                        "a sequential environment must report the design it reached in "
                        "info['design'] at every step"
                    )
                )
            if objective.best_value < before:
                objective.best_design = np.asarray(design, dtype=float).reshape(-1).copy()
        return tuple(out)


def run(
    name: str,
    env: gym.Env,
    budget: int,
    seed: int | None = None,
    **options: Any,
) -> RunResult:
    """Run the optimiser ``name`` on a Gymnasium environment of this project.

    The value of an action is -reward (D in µm for ``mount_env/EngineMount-v0``); every row is
    one environment step and counts against ``budget``. ``best_design`` is the physical design
    when the environment has a ``design_space``. Population and sequential optimisers need a
    design environment (the action is the design, scored by ``reward_batch``; anything else is a
    ValueError naming the environment); RL optimisers may also train on a sequential environment
    (e.g. ``EngineMountRefine-v0``), whose result is then the best design visited.
    """
    cls = get(name)
    if cls.kind == "gradient":
        raise ValueError(
            f"optimiser {name!r} is of kind 'gradient' and needs exact gradients, which an "
            f"environment ({_env_label(env)}) does not offer; run it on the environment's "
            "problem instead: optimizers.minimize(name, problem, problem.dim, budget)"
        )
    dim = _action_dim(env)
    budget = _positive_int("budget", budget)
    seed = _resolve_seed(seed)
    space = getattr(env.unwrapped, "design_space", None)
    to_physical = getattr(space, "to_physical", None)
    # The environment's own randomness gets a stream independent of the optimiser's.
    env_seed = int(np.random.SeedSequence([seed, 1]).generate_state(1)[0])
    steps_only = cls.kind == "rl" and not is_design_env(env)
    if steps_only:
        to_normalized = getattr(space, "to_normalized", None)
        if not callable(to_normalized):
            raise ValueError(
                f"env: {_env_label(env)} is a sequential environment; an RL optimiser may train "
                "on it only if env.unwrapped.design_space has to_normalized (to report the best "
                "design visited)"
            )
        env.reset(seed=env_seed)
        objective = BudgetedObjective(
            _steps_only, dim, budget, to_physical=to_physical, point_dtype=env.action_space.dtype
        )
        objective.designs_from_steps = True
        objective.to_normalized = to_normalized
    else:
        check_design_env(
            env,
            f"optimizers.run({name!r}, env)",
            f" (only RL optimisers, kind 'rl', train on a sequential environment; {name!r} is "
            f"kind {cls.kind!r})",
        )
        fn = env_objective(env, env_seed)
        objective = BudgetedObjective(
            fn, dim, budget, to_physical=to_physical, point_dtype=env.action_space.dtype
        )
    return _execute(cls, objective, seed, options, env=env)
