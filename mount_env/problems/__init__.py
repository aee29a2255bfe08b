"""Problems: scenarios + design space + objective + constraints + best known (docs/model.md §12).

>>> from mount_env import problems
>>> problem = problems.get("paper")
>>> problem.dim, problem.unit
(22, 'µm')

``available()`` lists every problem as a table; ``get(name)`` returns one; ``register`` adds one
(a :class:`Problem`, or ``@register("name")`` on a function building it), and third parties
register through the entry-point group ``mount_env.problems`` (see :mod:`.registry` and
``examples/third_party_problem``). See :mod:`.core` for the conventions (physical designs in
``evaluate``, normalised ones in ``problem(X)``) and the penalty.
"""

from __future__ import annotations

from . import suite  # noqa: F401  (registers the built-in problems)
from .core import (
    NO_EQUILIBRIUM_G,
    OBJECTIVES,
    BestKnown,
    Constraint,
    Decoupling,
    FrequencyBand,
    Objective,
    Problem,
    ProblemEvaluation,
    StaticDeflection,
    decoupling,
    frequency_band,
    static_deflection,
)
from .registry import (
    ENTRY_POINT_GROUP,
    PluginError,
    ProblemCatalogue,
    ProblemInfo,
    available,
    get,
    names,
    register,
)
from .scenarios import speed_scenarios, stiffness_tolerance_scenarios
from .suite import car_space

__all__ = [
    "ENTRY_POINT_GROUP",
    "NO_EQUILIBRIUM_G",
    "OBJECTIVES",
    "BestKnown",
    "Constraint",
    "Decoupling",
    "FrequencyBand",
    "Objective",
    "PluginError",
    "Problem",
    "ProblemCatalogue",
    "ProblemEvaluation",
    "ProblemInfo",
    "StaticDeflection",
    "available",
    "car_space",
    "decoupling",
    "frequency_band",
    "get",
    "names",
    "register",
    "speed_scenarios",
    "static_deflection",
    "stiffness_tolerance_scenarios",
]
