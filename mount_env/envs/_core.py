"""What the mount_env environments share: engine context, action checks, infos, rewards, bases.

Every environment is built on a :class:`~mount_env.problems.Problem` (``problem=`` a registered
name or a Problem; without it, the ``paper`` problem, or a one-scenario problem of ``engine=`` and
``design_space=``). The environments meet the physics only through one batched
:func:`mount_env.response.evaluate` call per step (:func:`evaluate_problem`): a single environment
evaluates a batch of one design, a vector environment a batch of N, each over all its scenarios,
so the two run the same arithmetic and agree to the last bit. (A single environment on an
unconstrained one-scenario problem takes a shorter road to the same bits, the fast step at the
end of this module.)

The reward is ``Σ_k reward_weights[k] · terms[k]`` over the named terms that
:meth:`RewardMixin.reward_terms` computes from the problem's evaluation (by default
``value = −value`` and ``penalty = −(penalized − value)``, so the reward is −penalized); a subclass
overrides ``reward_terms`` (and ``reward_term_names``, ``default_reward_weights``) to shape it.
``reward=`` (:data:`REWARD_MODES`) then puts that sum on another scale: ``"log"`` or
``"normalized"`` (order one); ``info["cost"]`` and ``info["feasible"]`` carry the constraints in
the constrained-MDP convention whatever the scale.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .._checks import real_array
from ..design import PAPER_SPACE, DesignSpace
from ..engine import PAPER_ENGINE, EngineSpec
from ..problems import Problem, ProblemEvaluation
from ..problems import get as get_problem
from ..response import one_design_modes

__all__ = [
    "CONTEXT_FIELDS",
    "CONTEXT_SPAN",
    "PEAK_DECADES",
    "PEAK_SCALE_UM",
    "REWARD_MODES",
    "REWARD_TERMS",
    "MountEnvBase",
    "MountVectorEnvBase",
    "RewardMixin",
    "as_design_space",
    "as_engine",
    "check_actions",
    "check_engine_and_space",
    "context_reference",
    "engine_context",
    "engine_contexts",
    "engine_parameters",
    "evaluate_problem",
    "from_mapping",
    "peak_observation",
    "resolve_problem",
]

CONTEXT_FIELDS: tuple[str, ...] = (
    "speed_rad_s",
    "rotating_mass_kg",
    "reciprocating_mass_kg",
    "gas_pressure_pa",
    "mount_stiffness_x_n_m",
    "mount_stiffness_y_n_m",
    "mount_stiffness_z_n_m",
    "mount_damping_s",
)
"""The engine parameters an observation's context describes, in order."""

CONTEXT_SPAN = 4.0
"""A context entry is log(p / p_paper) / log(CONTEXT_SPAN), clipped to [-1, 1]: ×¼ … ×4 of paper."""

PEAK_SCALE_UM = 100.0
"""Peak observations are log10(D_i / PEAK_SCALE_UM) / PEAK_DECADES, clipped to [-1, 1]."""

PEAK_DECADES = 1.5
"""So the observable peaks run from 100 µm / 10^1.5 ≈ 3.2 µm to 100 µm · 10^1.5 ≈ 3.2 mm."""

REWARD_TERMS: tuple[str, ...] = ("value", "penalty")
"""The default named reward terms: ``value`` = −(the problem's value, display units) and
``penalty`` = −(penalized − value), the problem's constraint penalty (0 on feasible designs). The
reward is the weighted sum of those present in ``reward_weights`` (default weight 1 each, so the
reward is −penalized)."""

_DEFAULT_WEIGHTS = {"value": 1.0, "penalty": 1.0}

REWARD_MODES: tuple[str, ...] = ("value", "log", "normalized")
"""The scales of ``reward=``, applied to W, the weighted sum of the reward terms (W = −penalized
with the default weights): ``"value"`` W itself (the default, unchanged); ``"log"`` −log(−W);
``"normalized"`` (log m − log(−W)) / (log m − log b), with m the median penalized value of
:data:`REWARD_REFERENCE_DESIGNS` uniformly random designs of the problem (seed 0, its nominal
scenarios) and b its best-known value: 0 at the random median, 1 at the best known, and of order
one for anything a random draw gives (the random designs' worst on ``paper-admissible``, 34× their
median, scores about −1.1). The logarithmic scales need −W > 0, which every registered problem's
value is; a plugin problem's zero or negative value raises a ``ValueError``."""

REWARD_REFERENCE_DESIGNS = 1024
"""Random designs whose median penalized value anchors ``reward="normalized"``."""


def engine_parameters(engine: EngineSpec) -> np.ndarray:
    """The raw values of :data:`CONTEXT_FIELDS` for one engine, float64 (8,)."""
    kx, ky, kz = engine.mount_stiffness_n_m
    return np.array(
        [
            engine.speed_rad_s,
            engine.rotating_mass_kg,
            engine.reciprocating_mass_kg,
            engine.gas_pressure_pa,
            kx,
            ky,
            kz,
            engine.mount_damping_s,
        ],
        dtype=np.float64,
    )


_PAPER_PARAMETERS = engine_parameters(PAPER_ENGINE)


def engine_context(engine: EngineSpec, reference: np.ndarray | None = None) -> np.ndarray:
    """Normalised engine parameters, float32 (8,) in [-1, 1]; zeros for the reference engine
    (raw parameters ``reference``, by default ``PAPER_ENGINE``'s; see :func:`context_reference`).

    A log scale because the parameters act as scale factors: doubling and halving the mount
    stiffness are equally far from the paper engine. A parameter of zero (no gas pressure, no
    damping) maps to -1.
    """
    return engine_contexts(engine_parameters(engine)[None], reference)[0]


def engine_contexts(parameters: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """:func:`engine_context` of a batch of raw parameters (B, 8) (see :func:`engine_parameters`),
    float32 (B, 8): one formula for one engine and for a thousand drawn at once."""
    ratio = parameters / (_PAPER_PARAMETERS if reference is None else reference)
    with np.errstate(divide="ignore"):
        context = np.log(ratio) / np.log(CONTEXT_SPAN)
    return np.clip(context, -1.0, 1.0).astype(np.float32)


def peak_observation(mount_peaks_um: np.ndarray) -> np.ndarray:
    """Per-mount peaks (µm) as float32 observations in [-1, 1] on a log scale (see PEAK_SCALE_UM).

    A log scale because good designs differ by a few µm near 80–100 µm while random designs reach
    1.4 mm; a linear scale would squash the region that matters.
    """
    with np.errstate(divide="ignore"):
        value = np.log10(np.asarray(mount_peaks_um) / PEAK_SCALE_UM) / PEAK_DECADES
    return np.clip(value, -1.0, 1.0).astype(np.float32)


def check_actions(actions: Any, shape: tuple[int | None, ...], name: str = "action") -> np.ndarray:
    """Validate a (batch of) normalised action(s) and clip it to [-1, 1], as float64.

    ``shape`` may hold None for a free batch axis. Raises ValueError for a non-numeric array, a
    wrong shape or a non-finite entry: those are bugs in the caller, whereas a finite value outside
    the box is simply clipped to it.
    """
    shown = (
        "("
        + ", ".join("n" if s is None else str(s) for s in shape)
        + (",)" if len(shape) == 1 else ")")
    )
    allowed = f"allowed: finite real numbers, shape {shown}; values outside [-1, 1] are clipped"
    try:
        array = np.asarray(actions)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be a numeric array ({allowed}), got {actions!r}") from error
    if array.dtype.kind not in "iuf":
        raise ValueError(
            f"{name} must be a real numeric array ({allowed}), got dtype {array.dtype}"
        )
    if len(array.shape) != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        raise ValueError(f"{name} must have shape {shown}, got shape {array.shape} ({allowed})")
    array = array.astype(np.float64)
    finite = np.isfinite(array)
    if not finite.all():
        index = tuple(int(i) for i in np.argwhere(~finite)[0])
        raise ValueError(
            f"{name} must be finite; {name}[{', '.join(map(str, index))}] is {array[index]!r} "
            f"({allowed})"
        )
    return np.clip(array, -1.0, 1.0)


def check_start_designs(
    designs: Any, design_space: DesignSpace, batch: int | None = None
) -> np.ndarray:
    """Validate physical start design(s) given through ``reset(options={"design": ...})``.

    Accepts shape (d,), or also (batch, d) when ``batch`` is given; returns float64 (batch, d) or
    (1, d). Every variable must be finite and inside the design space's bounds.
    """
    name = 'options["design"]'
    d = design_space.dim
    shapes = f"({d},)" + ("" if batch is None else f" or ({batch}, {d})")
    # The package's one check (that of Problem.evaluate): no strings, bools or complex numbers.
    array = real_array(designs, name, allowed=f"a physical design of shape {shapes}", finite=False)
    if array.shape == (d,):
        array = array[None]
    elif batch is None or array.shape != (batch, d):
        raise ValueError(f"{name} must have shape {shapes}, got shape {array.shape}")
    finite = np.isfinite(array)
    if not finite.all():
        index = tuple(int(i) for i in np.argwhere(~finite)[0])
        raise ValueError(f"{name} must be finite; entry {index} is {array[index]!r}")
    lower, upper = design_space.lower_array, design_space.upper_array
    outside = (array < lower) | (array > upper)
    if outside.any():
        r, j = (int(i) for i in np.argwhere(outside)[0])
        raise ValueError(
            f"{name} must lie inside the design space; {design_space.names[j]} (index {j}) is "
            f"{array[r, j]!r}, allowed [{lower[j]!r}, {upper[j]!r}]"
        )
    return array.copy()


def from_mapping(cls: type, value: Mapping[str, Any], name: str) -> Any:
    """``cls(**value)`` for a mapping of field names, as ``EnvSpec.to_json`` writes a dataclass.

    Gymnasium serialises dataclass arguments (``dataclasses.asdict``, tuples as JSON lists), so
    ``gym.make(EnvSpec.from_json(spec.to_json()))`` hands them back as dicts. Missing keys take
    the field defaults; an unknown key raises ValueError naming it. The class validates values.
    """
    fields = dataclasses.fields(cls)
    allowed = [field.name for field in fields]
    for key in value:
        if key not in allowed:
            raise ValueError(
                f"{name} has unknown key {key!r} (not a field of {cls.__name__}); "
                f"allowed keys: {allowed}"
            )
    missing = [
        field.name
        for field in fields
        if field.name not in value
        and field.default is dataclasses.MISSING
        and field.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ValueError(f"{name} lacks the keys {missing} that {cls.__name__} requires")
    try:
        return cls(**value)
    except TypeError as error:  # a value the class cannot even inspect
        raise ValueError(f"{name}: cannot build {cls.__name__} from {value!r}: {error}") from error


def as_engine(engine: Any) -> Any:
    """An EngineSpec as given, or built from a mapping of its fields (see :func:`from_mapping`)."""
    return from_mapping(EngineSpec, engine, "engine") if isinstance(engine, Mapping) else engine


def as_design_space(design_space: Any) -> Any:
    """A DesignSpace as given, or built from a mapping of its fields (see :func:`from_mapping`)."""
    if isinstance(design_space, Mapping):
        return from_mapping(DesignSpace, design_space, "design_space")
    return design_space


def check_engine_and_space(engine: Any, design_space: Any) -> None:
    """Raise ValueError unless engine and design space have the right types and agree."""
    if not isinstance(engine, EngineSpec):
        raise ValueError(
            f"engine must be an EngineSpec or a mapping of its fields, got "
            f"{type(engine).__name__}: {engine!r}"
        )
    if not isinstance(design_space, DesignSpace):
        raise ValueError(
            f"design_space must be a DesignSpace or a mapping of its fields, got "
            f"{type(design_space).__name__}: {design_space!r}"
        )
    if design_space.n_cylinders != engine.n_cylinders:
        raise ValueError(
            f"design_space.n_cylinders={design_space.n_cylinders} must equal "
            f"engine.n_cylinders={engine.n_cylinders} (one lead angle per crank throw)"
        )


def _check_reward_weights(
    reward_weights: Mapping[str, float] | None,
    terms: Sequence[str] = REWARD_TERMS,
    defaults: Mapping[str, float] = _DEFAULT_WEIGHTS,
) -> dict[str, float]:
    if reward_weights is None:
        return dict(defaults)
    if not isinstance(reward_weights, Mapping) or not reward_weights:
        raise ValueError(
            f"reward_weights must be a non-empty mapping of term name to weight, "
            f"got {reward_weights!r}"
        )
    weights = {}
    for key, value in reward_weights.items():
        if key not in terms:
            raise ValueError(f"reward_weights has unknown term {key!r}; known terms: {list(terms)}")
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"reward_weights[{key!r}] must be a real number, got {value!r}")
        if not np.isfinite(value):
            raise ValueError(f"reward_weights[{key!r}] must be finite, got {value!r}")
        weights[key] = float(value)
    return weights


def _check_reward_mode(reward: Any) -> str:
    if not isinstance(reward, str) or reward not in REWARD_MODES:
        raise ValueError(f"reward must be one of {list(REWARD_MODES)}, got {reward!r}")
    return reward


_REFERENCES: dict[int, tuple[Problem, float, float]] = {}


def reward_reference(problem: Problem) -> tuple[float, float]:
    """(m, b) of ``reward="normalized"`` (:data:`REWARD_MODES`) for a problem, computed once per
    problem object: m from one batched evaluation of the seeded random designs."""
    known = _REFERENCES.get(id(problem))
    if known is not None and known[0] is problem:
        return known[1], known[2]
    if problem.best_known is None:
        raise ValueError(
            f'reward="normalized" needs a best-known value, and problem {problem.name!r} has '
            'none (register one with its best_known, or use reward="log")'
        )
    designs = problem.random_designs(REWARD_REFERENCE_DESIGNS, seed=0)
    median = float(np.median(evaluate_problem(problem, designs, with_frequencies=False).penalized))
    best = float(problem.best_known.value)
    if not 0.0 < best < median:
        raise ValueError(
            f'reward="normalized" needs 0 < best known < the random median on problem '
            f"{problem.name!r}, got best known {best!r} and median {median!r}"
        )
    if len(_REFERENCES) >= 64:
        _REFERENCES.clear()
    _REFERENCES[id(problem)] = (problem, median, best)
    return median, best


def _check_render_mode(render_mode: Any, modes: Sequence[str]) -> None:
    if render_mode is not None and render_mode not in modes:
        raise ValueError(f"render_mode must be None or one of {list(modes)}, got {render_mode!r}")


def context_reference(problem: Any, resolved: Problem) -> np.ndarray:
    """The raw parameters the context is relative to: the problem's nominal engine (its first
    scenario) when ``problem=`` is given, else ``PAPER_ENGINE``'s (``engine=`` or the default, as
    before problems existed). So a problem's own engine observes as zeros, whatever its size."""
    return _PAPER_PARAMETERS if problem is None else engine_parameters(resolved.scenarios[0])


def resolve_problem(problem: Any, engine: Any, design_space: Any) -> Problem:
    """The environment's problem: ``problem`` (a registered name or a :class:`Problem`), or, when
    it is None, the ``paper`` problem (no engine nor space given) or a one-scenario problem of the
    given engine and space (mappings of their fields accepted, as ``EnvSpec.to_json`` writes)."""
    if problem is not None:
        if engine is not None or design_space is not None:
            raise ValueError(
                "problem: give either problem= or engine=/design_space=, not both (a problem "
                f"fixes its engines and space), got problem={problem!r}"
            )
        if isinstance(problem, str):
            return get_problem(problem)  # ValueError listing the known names
        if not isinstance(problem, Problem):
            raise ValueError(
                f"problem must be a registered problem name or a Problem, got "
                f"{type(problem).__name__}: {problem!r}"
            )
        return problem
    if engine is None and design_space is None:
        return get_problem("paper")
    engine = PAPER_ENGINE if engine is None else as_engine(engine)
    design_space = PAPER_SPACE if design_space is None else as_design_space(design_space)
    check_engine_and_space(engine, design_space)
    return Problem(name="custom", space=design_space, scenarios=(engine,))


def evaluate_problem(
    problem: Problem,
    designs: np.ndarray,
    scenarios: Sequence[Sequence[EngineSpec]] | None = None,
    *,
    with_frequencies: bool = True,
) -> ProblemEvaluation:
    """The problem's verdict on physical designs (B, d) in ONE :func:`evaluate` call.

    As :meth:`Problem.evaluate` (row ``b * S + s`` for design b in scenario s, worst case over
    the scenarios, the problem's penalty), except that ``scenarios`` may give each design its own
    S engines (the randomized environments draw them) and that the natural frequencies are
    computed whenever ``with_frequencies`` is set (the infos report them), not only when the
    problem has constraints.
    """
    result = problem.evaluate(designs, scenarios=scenarios, with_frequencies=with_frequencies)
    _check_result(problem, result)
    return result


def _check_result(problem: Problem, result: ProblemEvaluation) -> None:
    """No silent NaN reward: a problem (a plugin's, say) whose value, penalised value or
    constraints are not finite is refused, as the optimiser runner refuses them."""
    for what, values in (
        ("value", result.value),
        ("penalized", result.penalized),
        ("constraints", result.constraints),
    ):
        bad = ~np.isfinite(np.asarray(values, dtype=float))
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            column = ""
            if len(index) > 1:
                names = result.constraint_names
                label = names[index[1]] if index[1] < len(names) else str(index[1])
                column = f", constraint {label!r}"
            raise ValueError(
                f"problem {problem.name!r} returned a non-finite {what} "
                f"({float(np.asarray(values)[index])!r}) for design {index[0]}{column}; "
                "an environment needs finite values for its reward (fix the problem's "
                "evaluate or constraints)"
            )


def evaluation_batch(designs: np.ndarray, result: ProblemEvaluation) -> dict[str, Any]:
    """The per-design info values of a batch, as arrays with a leading batch axis.

    ``value``, ``penalized``, ``feasible`` and ``constraints`` (a dict by constraint name) are
    the problem's; ``mount_peaks_um`` and ``D_um`` are the worst case over the scenarios;
    ``natural_frequencies_hz`` and ``rigid_body_modes`` (B, 6) are those of the first scenario
    (the nominal engine); ``rigid_body_modes`` flags the modes that are free rigid-body motions
    (coincident or collinear mounts), whose "frequency" is rounding noise.
    """
    ev = result.evaluation
    n = designs.shape[0]
    s = result.per_scenario_value.shape[1]
    peaks_um = (ev.mount_peaks_m * 1e6).reshape(n, s, -1).max(axis=1)
    batch: dict[str, Any] = {
        "design": designs,
        "mount_peaks_um": peaks_um,
        "D_um": (ev.peak_m * 1e6).reshape(n, s).max(axis=1),
    }
    if ev.natural_frequencies_hz is not None:
        batch["natural_frequencies_hz"] = ev.natural_frequencies_hz[::s]
        batch["rigid_body_modes"] = ev.rigid_body_modes[::s]
    batch["value"] = result.value
    batch["penalized"] = result.penalized
    batch["feasible"] = result.feasible
    # Σ_j max(0, g_j) of the worst case over the scenarios: the constrained-MDP cost (0 feasible)
    batch["cost"] = np.clip(result.constraints, 0.0, None).sum(axis=-1)
    batch["constraints"] = {
        name: result.constraints[:, j] for j, name in enumerate(result.constraint_names)
    }
    return batch


class RewardMixin:
    """The reward as a weighted sum of named terms of the problem's evaluation (overridable).

    A subclass shapes the reward by overriding :meth:`reward_terms` and declaring its terms in
    ``reward_term_names`` and their default weights in ``default_reward_weights``;
    ``reward_weights`` (the constructor argument) may then weight any declared term.
    """

    reward_term_names: ClassVar[tuple[str, ...]] = REWARD_TERMS
    default_reward_weights: ClassVar[Mapping[str, float]] = _DEFAULT_WEIGHTS
    reward_weights: dict[str, float]
    reward_mode: str = "value"
    """``reward=``: the scale of the reward (:data:`REWARD_MODES`)."""
    problem: Problem

    def reward_terms(self, evaluation: ProblemEvaluation) -> dict[str, np.ndarray]:
        """Named reward terms of a batch (each (B,) float64; larger is better): ``value`` =
        −value and ``penalty`` = −(penalized − value)."""
        value = np.asarray(evaluation.value, dtype=np.float64)
        penalized = np.asarray(evaluation.penalized, dtype=np.float64)
        return {"value": -value, "penalty": -(penalized - value)}

    def _weighted(self, evaluation: ProblemEvaluation) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The terms and their weighted sum W (B,), before ``reward=`` rescales it."""
        terms = self.reward_terms(evaluation)
        missing = [key for key in self.reward_weights if key not in terms]
        if missing:
            raise ValueError(
                f"reward_weights weights the terms {missing} that reward_terms does not return "
                f"(it returns {list(terms)})"
            )
        return terms, weighted_reward(terms, self.reward_weights)

    def _rewards(
        self, evaluation: ProblemEvaluation, problem: Problem | None = None
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The terms and the rewards (B,) of a batch of ``problem`` (default: the env's)."""
        terms, weighted = self._weighted(evaluation)
        return terms, self._scaled(weighted, self.problem if problem is None else problem)

    def _scaled(self, weighted: np.ndarray, problem: Problem) -> np.ndarray:
        """W on the scale ``reward=`` names (:data:`REWARD_MODES`)."""
        if self.reward_mode == "value":
            return weighted
        cost = -np.asarray(weighted, dtype=np.float64)
        if not np.all(cost > 0.0):
            bad = int(np.flatnonzero(~(cost > 0.0))[0])
            raise ValueError(
                f'reward="{self.reward_mode}" needs a positive penalized value (minus the '
                f"weighted reward terms), got {cost[bad]!r} on problem {problem.name!r}"
            )
        log_cost = np.log(cost)
        if self.reward_mode == "log":
            return -log_cost
        median, best = reward_reference(problem)
        return (math.log(median) - log_cost) / (math.log(median) - math.log(best))


def weighted_reward(terms: Mapping[str, np.ndarray], weights: Mapping[str, float]) -> np.ndarray:
    """Σ weight · term over the weighted terms, (B,) float64."""
    total = np.zeros_like(np.asarray(next(iter(terms.values())), dtype=np.float64))
    for key, weight in weights.items():
        total = total + weight * terms[key]
    return total


def row(batch: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Row i of a batch of infos as one environment's info: arrays copied, (B,) → Python floats."""
    info: dict[str, Any] = {}
    for key, value in batch.items():
        if isinstance(value, Mapping):
            info[key] = row(value, i)
        elif value.ndim == 1:
            info[key] = value[i].item()
        else:
            info[key] = np.array(value[i])
    return info


def take(batch: Mapping[str, Any], rows: Any) -> dict[str, Any]:
    """The rows (an index or mask) of every array of a batch of infos."""
    return {
        key: take(value, rows) if isinstance(value, Mapping) else value[rows]
        for key, value in batch.items()
    }


def scatter(batch: Mapping[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """Spread a batch over the True rows of ``mask`` (zeros elsewhere), for :func:`merge_infos`."""
    out: dict[str, Any] = {}
    for key, value in batch.items():
        if isinstance(value, Mapping):
            out[key] = scatter(value, mask)
        else:
            full = np.zeros((mask.shape[0], *value.shape[1:]), dtype=value.dtype)
            full[mask] = value
            out[key] = full
    return out


def _batch_seeds(seed: int | Sequence[int | None] | None, n: int) -> list[int | None]:
    """Per-environment seeds, as SyncVectorEnv derives them: s → s, s+1, …, s+n-1."""
    if seed is None:
        return [None] * n
    if isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(n)]
    seeds = list(seed)
    if len(seeds) != n:
        raise ValueError(f"seed must be None, an int or {n} seeds (one per env), got {seed!r}")
    return seeds


def merge_infos(
    infos: dict[str, Any], batch: Mapping[str, Any], mask: np.ndarray
) -> dict[str, Any]:
    """Add the rows ``mask`` of a batch of infos to vector-style infos, with ``_key`` masks.

    This is what ``VectorEnv._add_info`` does one environment at a time, done for all at once:
    values of unmasked rows stay zero and a key nobody has is left out.
    """
    if not mask.any():
        return infos
    for key, value in batch.items():
        if isinstance(value, Mapping):
            infos[key] = merge_infos(infos.get(key, {}), value, mask)
        else:
            if key in infos:
                array = infos[key]
            elif value.dtype == object:  # as VectorEnv._add_info: None where no env has a value
                array = np.full(value.shape, None, dtype=object)
            else:
                array = np.zeros_like(value)
            array[mask] = value[mask]
            infos[key] = array
        infos[f"_{key}"] = infos.get(f"_{key}", np.zeros(mask.shape, dtype=np.bool_)) | mask
    return infos


def _title(env: Any) -> str:
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else type(env).__name__


class MountEnvBase(RewardMixin, gym.Env[np.ndarray, np.ndarray]):
    """Construction checks, evaluation, rewards, rendering and pickling of the single envs."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def _setup(
        self,
        problem: Problem,
        render_mode: str | None,
        reward_weights: Mapping[str, float] | None,
        reward: str = "value",
    ) -> None:
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.reward_mode = _check_reward_mode(reward)
        if self.reward_mode == "normalized":
            reward_reference(problem)  # computed once per problem; a missing best known says so
        self.problem: Problem = problem
        self.engine: EngineSpec = problem.scenarios[0]
        self.design_space: DesignSpace = problem.space
        self.render_mode = render_mode
        self.reward_weights: dict[str, float] = _check_reward_weights(
            reward_weights, self.reward_term_names, self.default_reward_weights
        )
        self.action_space = spaces.Box(-1.0, 1.0, (problem.dim,), dtype=np.float32)
        self._scenarios: tuple[EngineSpec, ...] | None = None  # None: the problem's own
        self._design: np.ndarray | None = None
        self._viewer: Any = None

    @property
    def constraint_names(self) -> tuple[str, ...]:
        """The names of the problem's constraints, the keys of ``info["constraints"]``."""
        return self.problem.constraint_names

    def _problem_evaluation(
        self, designs: np.ndarray, with_frequencies: bool = True
    ) -> ProblemEvaluation:
        scenarios = None if self._scenarios is None else [self._scenarios] * designs.shape[0]
        return evaluate_problem(self.problem, designs, scenarios, with_frequencies=with_frequencies)

    def _evaluate(self, designs: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
        """Evaluate physical designs (B, d): the info batch and the rewards (B,)."""
        result = self._problem_evaluation(designs)
        batch = evaluation_batch(designs, result)
        terms, rewards = self._rewards(result)
        batch["reward_terms"] = terms
        return batch, rewards

    def _design_step(
        self, action: np.ndarray, extra: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The one-design episode's only step: evaluate the clipped action, end the episode."""
        fast = _fast_design_step(self, action, extra)
        if fast is not None:
            return fast
        normalized = check_actions(action, self.action_space.shape)
        designs = self._to_designs(normalized[None])
        batch, rewards = self._evaluate(designs)
        info = row(batch, 0) | (extra or {})
        self._design = designs[0].copy()
        if self.render_mode == "human":
            self.render()
        return self._context.copy(), float(rewards[0]), True, False, info

    needs_frequencies: ClassVar[bool] = False
    """Whether :meth:`reward_terms` reads the natural frequencies or modal energies; when False,
    ``reward_batch`` skips computing them on a problem without constraints."""

    def _to_designs(self, normalized: np.ndarray) -> np.ndarray:
        """Physical designs (B, d) of checked, clipped actions (B, action dim): the design space's
        map, or a family's member taking its entries of the action (EngineMountRandomized-v0)."""
        return self.design_space.to_physical(normalized)

    def _batch_evaluation(self, actions: Any) -> ProblemEvaluation:
        clipped = check_actions(actions, (None, self.action_space.shape[0]), name="actions")
        designs = self._to_designs(clipped)
        return self._problem_evaluation(designs, with_frequencies=self.needs_frequencies)

    def _rewards_only(self, actions: Any) -> np.ndarray:
        """Rewards (n,) of actions (n, d), checked and clipped as in ``step``, in one batched
        evaluation and without touching the environment's state (current engine(s) kept)."""
        result = self._batch_evaluation(actions)
        if result.value.shape[0] == 0:
            return np.zeros(0)
        return self._rewards(result)[1]

    def _constrained_only(self, actions: Any) -> Any:
        """The problem's value (n,), constraints (n, m) and ``penalized`` = −reward (n,) of actions
        (n, d), as an :class:`optimizers.ConstrainedValues`, in one evaluation (state untouched):
        what ``optimizers.run`` hands constraint-handling optimisers."""
        from optimizers import ConstrainedValues

        result = self._batch_evaluation(actions)
        n, m = result.value.shape[0], self.problem.n_constraints
        weighted = self._weighted(result)[1] if n else np.zeros(0)  # on any reward= scale
        return ConstrainedValues(
            np.asarray(result.value, dtype=float).copy(),
            np.asarray(result.constraints, dtype=float).reshape(n, m).copy(),
            -weighted,
        )

    def render(self) -> np.ndarray | None:
        """The current design on its block as an (H, W, 3) uint8 picture (None in human mode)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render() without a render mode; pass render_mode='rgb_array' "
                f"or 'human' to gymnasium.make({_title(self)!r}, ...)"
            )
            return None
        from ..render import HumanViewer, render_design

        frame = render_design(self._design, self.engine, self.design_space, title=self._caption())
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer(self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def _caption(self) -> str:
        return _title(self)

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_viewer"] = None  # a window does not travel
        return state


class MountVectorEnvBase(RewardMixin, VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """Seeding, partial resets, info batching and rendering shared by the vector environments.

    Autoreset is SAME_STEP: a sub-environment whose episode ends is reset within that step, so
    every step is a real evaluation (a one-step episode wastes none) and the observation returned
    is the new episode's first, with the ended one's last in ``infos["final_obs"]``.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 4,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def _setup(
        self,
        num_envs: int,
        problem: Problem,
        render_mode: str | None,
        reward_weights: Mapping[str, float] | None,
        single_observation_space: spaces.Box,
        reward: str = "value",
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        _check_render_mode(render_mode, self.metadata["render_modes"])
        self.reward_mode = _check_reward_mode(reward)
        if self.reward_mode == "normalized":
            reward_reference(problem)
        design_space = problem.space
        self.num_envs = int(num_envs)
        self.problem: Problem = problem
        self.engine: EngineSpec = problem.scenarios[0]
        self.design_space: DesignSpace = design_space
        self.render_mode = render_mode
        self.reward_weights: dict[str, float] = _check_reward_weights(
            reward_weights, self.reward_term_names, self.default_reward_weights
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (design_space.dim,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = single_observation_space
        self.observation_space = batch_space(single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._seeds: list[int | None] = [None] * self.num_envs
        self._observations = np.zeros(self.observation_space.shape, dtype=np.float32)
        self._designs = np.full((self.num_envs, design_space.dim), np.nan)
        self._has_design = np.zeros(self.num_envs, dtype=np.bool_)

    # Seeding mirrors SyncVectorEnv over N single environments: env i owns a generator.
    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """One generator per sub-environment (created with a random seed if never seeded)."""
        return tuple(self._rng(i) for i in range(self.num_envs))

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """One seed per sub-environment (a random one if never seeded)."""
        for i in range(self.num_envs):
            self._rng(i)
        return tuple(self._seeds)

    def _rng(self, i: int) -> np.random.Generator:
        if self._rngs[i] is None:
            self._rngs[i], self._seeds[i] = seeding.np_random()
        return self._rngs[i]

    def _reset_mask(
        self, seed: int | Sequence[int | None] | None, options: dict[str, Any] | None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reseed the masked sub-environments; return the mask and the remaining options."""
        options = dict(options) if options else {}
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if "reset_mask" in options:
            mask = options.pop("reset_mask")
            if not (
                isinstance(mask, np.ndarray)
                and mask.dtype == np.bool_
                and mask.shape == (self.num_envs,)
                and mask.any()
            ):
                raise ValueError(
                    f"options['reset_mask'] must be a numpy bool array of shape ({self.num_envs},)"
                    f" with at least one True, got {mask!r}"
                )
        for i, s in enumerate(_batch_seeds(seed, self.num_envs)):
            if mask[i] and (s is not None or self._rngs[i] is None):
                self._rngs[i], self._seeds[i] = seeding.np_random(s)
        return mask, options

    def _check_batch_actions(self, actions: Any) -> np.ndarray:
        return check_actions(actions, self.action_space.shape, name="actions")

    @property
    def constraint_names(self) -> tuple[str, ...]:
        """The names of the problem's constraints, the keys of ``infos["constraints"]``."""
        return self.problem.constraint_names

    def _evaluate(
        self,
        designs: np.ndarray,
        scenarios: Sequence[Sequence[EngineSpec]] | None = None,
    ) -> tuple[dict[str, Any], np.ndarray]:
        """Evaluate physical designs (B, d) in one ``evaluate`` call, with its own scenarios per
        design where the sub-environments drew their own."""
        result = evaluate_problem(self.problem, designs, scenarios)
        batch = evaluation_batch(designs, result)
        terms, rewards = self._rewards(result)
        batch["reward_terms"] = terms
        return batch, rewards

    def _final_infos(
        self,
        infos: dict[str, Any],
        observations: np.ndarray,
        step_batch: dict[str, Any],
        done: np.ndarray,
    ) -> dict[str, Any]:
        """Record the ended episodes' last observations and infos, as SAME_STEP autoreset does."""
        if done.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = observations[i].copy()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = done.copy()
            infos["final_info"] = merge_infos({}, step_batch, done)
            infos["_final_info"] = done.copy()
        return infos

    def _engines_for_render(self) -> Sequence[EngineSpec]:
        return [self.engine] * self.num_envs

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One (H, W, 3) uint8 picture per sub-environment, as SyncVectorEnv returns them."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render() without a render mode; pass render_mode='rgb_array' "
                "to gymnasium.make_vec(...)"
            )
            return None
        from ..render import render_design

        engines = self._engines_for_render()
        frames = []
        for i in range(self.num_envs):
            design, space = self._design_for_render(i)
            frames.append(render_design(design, engines[i], space, title=f"{_title(self)} [{i}]"))
        return tuple(frames)

    def _design_for_render(self, i: int) -> tuple[np.ndarray | None, DesignSpace]:
        """Sub-environment i's last design (None before its first step) and its design space."""
        return (self._designs[i] if self._has_design[i] else None), self.design_space


# One design, one engine: the single environment's step without the batch machinery -------------
#
# A single EngineMount-v0 step on an unconstrained one-scenario problem reports D_i, D, the modes
# and the rigid-body flags; the general step computes everything ``evaluate`` can (statics, roll
# angle, modal energy) for a batch of one and then takes its row apart again. This path computes
# only what the info holds, by the same operations on the same arrays (so the same bits:
# tests/test_envs_fast.py compares it with the general step), and leaves every other case, every
# action it does not accept outright and every design the one-design kernel path declines, to the
# general step.


def check_one_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """:func:`check_actions` for one action of a fixed ``shape``: a real, finite ndarray of that
    shape is cast and clipped here; anything else goes to ``check_actions`` (same refusals)."""
    if type(action) is np.ndarray and action.shape == shape and action.dtype.kind in "iuf":
        array = action.astype(np.float64)
        if np.logical_and.reduce(np.isfinite(array)):
            np.maximum(array, -1.0, out=array)  # np.clip(array, -1, 1) for finite values
            return np.minimum(array, 1.0, out=array)
    return check_actions(action, shape)


def _plain_problem(problem: Problem) -> bool:
    """Whether a problem's step verdict is its D alone: no constraints, one scenario, D."""
    objective = problem.objective_info
    return (
        type(problem) is Problem
        and not problem.constraints
        and len(problem.scenarios) == 1
        and type(problem.space) is DesignSpace
        and objective.field == "peak_m"
        and not objective.needs_forces
    )


_FAST_METHODS = (
    "_to_designs",
    "_evaluate",
    "_problem_evaluation",
    "reward_terms",
    "_rewards",
    "_weighted",
    "_scaled",
)
"""The hooks whose base versions the fast step reproduces; a subclass overriding one of them
takes the general step."""


def _fast_class(cls: type) -> bool:
    ok = cls.__dict__.get("_fast_step_class")
    if ok is None:  # decided once per class, stored on it
        ok = cls.reward_term_names == REWARD_TERMS and all(
            getattr(cls, name) is getattr(MountEnvBase, name) for name in _FAST_METHODS
        )
        cls._fast_step_class = ok  # type: ignore[attr-defined]
    return bool(ok)


def _fast_design_step(
    env: MountEnvBase, action: Any, extra: dict[str, Any] | None
) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]] | None:
    """:meth:`MountEnvBase._design_step` for a plain problem, or None (take the general step).

    An environment with an instance attribute ``_general_step`` (any value) always takes the
    general step: the baseline that benchmarks/bench_eval.py times this path against.
    """
    problem = env.problem
    if env._scenarios is not None or not _fast_class(type(env)) or "_general_step" in env.__dict__:
        return None
    decided = env.__dict__.get("_fast_problem")
    if decided is None or decided[0] is not problem:
        decided = env.__dict__["_fast_problem"] = (problem, _plain_problem(problem))
    if (
        not decided[1]
        or env.design_space is not problem.space  # the general step maps with the env's space
        or any(key not in _DEFAULT_WEIGHTS for key in env.reward_weights)
    ):
        return None
    normalized = check_one_action(action, env.action_space.shape)
    space = problem.space
    if space.stiffness_variables:
        design = space.to_physical(normalized[None])
    else:  # to_physical's arithmetic for a clipped action (every entry inside the box)
        lo, hi = space._box()
        design = ((1.0 - normalized) * lo + (1.0 + normalized) * hi) / 2.0
        design = np.minimum(np.maximum(design, lo, out=design), hi, out=design)[None]
    modes = one_design_modes(design, problem.scenarios[0], space)
    if modes is None:
        return None
    peaks = modes.mount_peaks_m
    peak = max(peaks.tolist())  # D: the largest of a few finite floats, exactly as ndarray.max
    value = peak * problem.objective_info.scale
    terms = {"value": -value, "penalty": -(value - value)}
    reward = 0.0
    for key, weight in env.reward_weights.items():  # weighted_reward, term by term
        reward = reward + weight * terms[key]
    if env.reward_mode != "value":  # the general step's arithmetic on a batch of one
        reward = float(env._scaled(np.array([reward]), problem)[0])
    info: dict[str, Any] = {
        "design": design[0].copy(),
        "mount_peaks_um": peaks * 1e6,
        "D_um": peak * 1e6,
        "natural_frequencies_hz": modes.natural_frequencies_hz,
        "rigid_body_modes": modes.rigid_body_modes,
        "value": value,
        "penalized": value,
        "feasible": True,
        "cost": 0.0,
        "constraints": {},
        "reward_terms": terms,
    }
    if extra:
        info |= extra
    env._design = design[0].copy()
    if env.render_mode == "human":
        env.render()
    return env._context.copy(), reward, True, False, info
