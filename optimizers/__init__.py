"""Black-box optimisers behind one interface and one budget.

>>> import numpy as np, optimizers
>>> result = optimizers.minimize("cmaes", lambda X: np.sum(X**2, axis=1), dim=3, budget=200, seed=1)
>>> result.evaluations
200

Built-ins: ``aca``, ``aca-sym``, ``cmaes``, ``de``, ``random``, ``slsqp``, ``ppo``, ``sac``
(see :func:`available`). Third parties register through the entry-point group
``mount_env.optimizers`` or the :func:`register` decorator; a plugin that fails to load is
listed as broken and affects only itself.

A constrained objective returns :class:`ConstrainedValues` (value, constraints g <= 0 feasible,
penalised value); optimisers that do not handle constraints (``available()`` says which) minimise
the penalised value, and every result reports the best feasible design too.
"""

from __future__ import annotations

# Importing the built-in plugins registers them.
from . import aca, cmaes, de, gradient, random_search, rl  # noqa: F401
from .base import (
    GRADIENT_COST,
    KINDS,
    AskTellOptimizer,
    BudgetedObjective,
    BudgetExhausted,
    ConstrainedValues,
    GradientValues,
    Optimizer,
    Option,
    RunResult,
)
from .registry import (
    ENTRY_POINT_GROUP,
    Catalogue,
    OptimizerInfo,
    PluginError,
    available,
    get,
    register,
)
from .runner import check_design_env, is_design_env, minimize, run

__all__ = [
    "ENTRY_POINT_GROUP",
    "GRADIENT_COST",
    "KINDS",
    "AskTellOptimizer",
    "BudgetExhausted",
    "BudgetedObjective",
    "Catalogue",
    "ConstrainedValues",
    "GradientValues",
    "Optimizer",
    "OptimizerInfo",
    "Option",
    "PluginError",
    "RunResult",
    "available",
    "check_design_env",
    "get",
    "is_design_env",
    "minimize",
    "register",
    "run",
]
