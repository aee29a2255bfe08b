"""EngineMountRandomized-v0: one design per episode for an engine (of a family of problems) drawn
at random at each reset."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from .._checks import real_array
from ..design import DesignParts, DesignSpace
from ..engine import EngineSpec, replace_batch
from ..problems import Problem
from ..problems import get as get_problem
from ..problems import names as problem_names
from ._core import (
    CONTEXT_FIELDS,
    CONTEXT_SPAN,
    engine_context,
    engine_contexts,
    engine_parameters,
    evaluate_problem,
    evaluation_batch,
    from_mapping,
    merge_infos,
    reward_reference,
    scatter,
)
from .engine_mount import EngineMountEnv, EngineMountVectorEnv

__all__ = [
    "DEFAULT_ENGINE_RANGES",
    "FAMILIES",
    "EngineMountRandomizedEnv",
    "EngineMountRandomizedVectorEnv",
    "EngineRanges",
    "FamilyLayout",
    "resolve_family",
]


@dataclass(frozen=True)
class EngineRanges:
    """Ranges (low, high) of the engine parameters drawn at each reset, as factors of a base engine.

    Each factor is drawn log-uniformly in its range (these are scale parameters: ×0.5 and ×2 are
    equally likely under (0.5, 2)); ``low == high`` fixes it. The mount stiffness factor scales
    k_x, k_y and k_z together; the balance mass stays the base engine's, as a design choice made
    for the nominal engine would.
    """

    speed: tuple[float, float] = (0.6, 1.7)
    """Crank speed ω: 95–270 rad/s around the paper's 159, taking in 2500 rpm (262 rad/s)."""
    rotating_mass: tuple[float, float] = (0.9, 1.1)
    """Rotating mass per cylinder m_rot (manufacturing spread)."""
    reciprocating_mass: tuple[float, float] = (0.8, 1.2)
    """Reciprocating mass per cylinder m_rec (e.g. piston variants)."""
    gas_pressure: tuple[float, float] = (0.5, 1.5)
    """Cylinder pressure p_gas of the piston-slap model (load)."""
    mount_stiffness: tuple[float, float] = (0.5, 2.0)
    """Mount rubber stiffness (k_x, k_y, k_z), one common factor (compound and temperature)."""
    mount_damping: tuple[float, float] = (0.5, 2.0)
    """Mount damping β_d (the paper gives no value; docs/model.md assumes one)."""

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            # The package's shared check: "12" or (0.9, True) is refused, not read as numbers.
            low, high = real_array(
                value,
                f"EngineRanges.{field.name}",
                (2,),
                allowed="a pair (low, high) of finite factors with 0 < low <= high",
            ).tolist()
            if not (math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high):
                raise ValueError(
                    f"EngineRanges.{field.name} must be finite factors with 0 < low <= high, "
                    f"got {value!r}"
                )
            object.__setattr__(self, field.name, (low, high))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The factor names, in the order of :meth:`sample` and ``info["engine_factors"]``."""
        return tuple(field.name for field in dataclasses.fields(cls))

    @property
    def lower(self) -> np.ndarray:
        return np.array([getattr(self, name)[0] for name in self.names()])

    @property
    def upper(self) -> np.ndarray:
        return np.array([getattr(self, name)[1] for name in self.names()])

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """Factors (6,) drawn log-uniformly in the ranges with ``rng``."""
        return np.exp(rng.uniform(np.log(self.lower), np.log(self.upper)))

    def sample_batch(self, rngs: Sequence[np.random.Generator]) -> np.ndarray:
        """Factors (n, 6), row i drawn with ``rngs[i]``: equal to ``sample(rngs[i])`` row by row.

        One ``random`` call per generator and one vectorised map, instead of ``uniform`` with
        array bounds per generator: ``Generator.uniform(low, high)`` is low + (high − low) ·
        ``random()`` for each entry, so the draws and the generators' states are the same bits.
        """
        low, high = np.log(self.lower), np.log(self.upper)
        unit = np.empty((len(rngs), low.size))
        for i, rng in enumerate(rngs):
            rng.random(out=unit[i])
        return np.exp(low + (high - low) * unit)

    @staticmethod
    def apply(engine: EngineSpec, factors: np.ndarray) -> EngineSpec:
        """The engine with its parameters scaled by ``factors`` (in :meth:`names` order)."""
        speed, m_rot, m_rec, pressure, stiffness, damping = (float(f) for f in factors)
        return dataclasses.replace(
            engine,
            speed_rad_s=engine.speed_rad_s * speed,
            rotating_mass_kg=engine.rotating_mass_kg * m_rot,
            reciprocating_mass_kg=engine.reciprocating_mass_kg * m_rec,
            gas_pressure_pa=engine.gas_pressure_pa * pressure,
            mount_stiffness_n_m=tuple(k * stiffness for k in engine.mount_stiffness_n_m),
            mount_damping_s=engine.mount_damping_s * damping,
        )

    @staticmethod
    def apply_batch(engine: EngineSpec, factors: np.ndarray) -> tuple[list[EngineSpec], np.ndarray]:
        """``[apply(engine, f) for f in factors]`` for factors (n, 6), built and validated in one
        vectorised pass (:func:`mount_env.engine.replace_batch`), and their raw context
        parameters (n, 8) (:func:`engine_parameters` of each), to observe them without a loop."""
        factors = np.asarray(factors, dtype=np.float64).reshape(-1, len(EngineRanges.names()))
        speed, m_rot, m_rec, pressure, stiffness, damping = factors.T
        columns = {
            "speed_rad_s": engine.speed_rad_s * speed,
            "rotating_mass_kg": engine.rotating_mass_kg * m_rot,
            "reciprocating_mass_kg": engine.reciprocating_mass_kg * m_rec,
            "gas_pressure_pa": engine.gas_pressure_pa * pressure,
            "mount_stiffness_n_m": np.asarray(engine.mount_stiffness_n_m) * stiffness[:, None],
            "mount_damping_s": engine.mount_damping_s * damping,
        }
        parameters = np.column_stack(
            [
                columns["speed_rad_s"],
                columns["rotating_mass_kg"],
                columns["reciprocating_mass_kg"],
                columns["gas_pressure_pa"],
                columns["mount_stiffness_n_m"],
                columns["mount_damping_s"],
            ]
        )
        return replace_batch(engine, **columns), parameters


DEFAULT_ENGINE_RANGES = EngineRanges()
"""The documented default ranges of :class:`EngineMountRandomizedEnv`."""


FAMILIES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "cars": ("i4-car", "i3-car", "v6-60"),
        "inline-cars": ("i4-car", "i3-car"),
        "i4-car": ("i4-car",),
    }
)
"""Named families of problems for ``problems=``: ``"cars"`` mixes the inline four, the inline
three (one lead angle less) and the 60° V6 (four mounts, six leads), whose optima move with the
engine; ``"inline-cars"`` the two inline engines; ``"i4-car"`` the inline four alone (its
engines drawn from the ranges). All work with :data:`DEFAULT_ENGINE_RANGES`."""


_BLOCKS = DesignParts._fields
"""The blocks of a design vector, in their order (:meth:`DesignSpace.split`)."""


@dataclass(frozen=True)
class FamilyLayout:
    """The block-wise union of the design spaces of a family: the family's action layout.

    A design vector is cut into blocks (:meth:`DesignSpace.split`: mount positions, mount angles,
    lead angles, local stiffness). The family's action has, per block, the largest size over the
    members, the blocks in that order; member k takes the leading entries of each block it has
    (its mounts 1…n, its throws 1…n_cylinders) and ignores the rest. So an inline three in a
    family with an inline four ignores the fourth lead angle, and a three-mount car in a family
    with the V6 ignores the fourth mount's position, angles and stiffness. With one layout for all
    members this is the identity.
    """

    spaces: tuple[DesignSpace, ...]

    def __post_init__(self) -> None:
        spaces_ = tuple(self.spaces)
        if not spaces_ or not all(isinstance(s, DesignSpace) for s in spaces_):
            raise ValueError(
                f"FamilyLayout.spaces must be a non-empty sequence of DesignSpace, got {spaces_!r}"
            )
        object.__setattr__(self, "spaces", spaces_)

    @cached_property
    def _member_blocks(self) -> tuple[tuple[np.ndarray, ...], ...]:
        """Per member and block, the member's indices of that block's entries."""
        out = []
        for space in self.spaces:
            parts = space.split(np.arange(space.dim, dtype=np.float64))
            out.append(
                tuple(
                    np.zeros(0, dtype=np.intp)
                    if part is None
                    else np.asarray(part).reshape(-1).astype(np.intp)
                    for part in parts
                )
            )
        return tuple(out)

    @cached_property
    def block_sizes(self) -> tuple[int, ...]:
        """The family's size of each block (:data:`DesignParts` order): the members' largest."""
        return tuple(
            max(blocks[b].size for blocks in self._member_blocks) for b in range(len(_BLOCKS))
        )

    @property
    def dim(self) -> int:
        """The family's action dimension, the sum of :attr:`block_sizes`."""
        return sum(self.block_sizes)

    @cached_property
    def takes(self) -> tuple[np.ndarray, ...]:
        """Per member k, the family index of each of its entries, (spaces[k].dim,) increasing:
        ``family_action[takes[k]]`` is member k's normalised design."""
        offsets = np.concatenate([[0], np.cumsum(self.block_sizes)[:-1]]).astype(np.intp)
        out = []
        for space, blocks in zip(self.spaces, self._member_blocks, strict=True):
            take = np.empty(space.dim, dtype=np.intp)
            for b, idx in enumerate(blocks):
                take[idx] = offsets[b] + np.arange(idx.size)
            take.setflags(write=False)
            out.append(take)
        return tuple(out)

    @cached_property
    def n_mounts(self) -> int:
        """The largest number of mounts of a member (the length of ``info["mount_peaks_um"]``)."""
        return max(space.n_mounts for space in self.spaces)

    def member_part(self, values: np.ndarray, k: int) -> np.ndarray:
        """Member k's entries (..., spaces[k].dim) of family-layout vectors (..., dim): its
        normalised design of a family action, its physical design of ``info["design"]``."""
        return np.asarray(values)[..., self.takes[k]]

    def embed(self, values: np.ndarray, k: int, fill: float = 0.0) -> np.ndarray:
        """Member k's vectors (..., spaces[k].dim) in the family layout (..., dim), ``fill`` at
        the entries member k ignores: the inverse of :meth:`member_part`. On member k's
        normalised design it gives a family action that member k reads as that design."""
        values = np.asarray(values, dtype=np.float64)
        if values.ndim == 0 or values.shape[-1] != self.spaces[k].dim:
            raise ValueError(
                f"embed: values must have a last axis of length spaces[{k}].dim = "
                f"{self.spaces[k].dim}, got shape {values.shape}"
            )
        out = np.full((*values.shape[:-1], self.dim), fill, dtype=np.float64)
        out[..., self.takes[k]] = values
        return out


def _as_ranges(ranges: Any) -> EngineRanges:
    """The ranges, as EngineRanges (built from a mapping of its fields, as ``EnvSpec.to_json``
    writes them)."""
    if isinstance(ranges, Mapping):
        ranges = from_mapping(EngineRanges, ranges, "ranges")
    if not isinstance(ranges, EngineRanges):
        raise ValueError(
            f"ranges must be an EngineRanges or a mapping of its fields, got "
            f"{type(ranges).__name__}: {ranges!r}"
        )
    return ranges


def _check_span(engine: Any, ranges: EngineRanges, reference: np.ndarray, who: str) -> None:
    """Raise ValueError unless the context tells every engine of the ranges apart (no clipping);
    ``who`` names the engine the message reports."""
    if not isinstance(engine, EngineSpec):
        return  # the engine is reported by the common checks
    for factors in (ranges.lower, ranges.upper):
        ratio = engine_parameters(EngineRanges.apply(engine, factors)) / reference
        bad = (ratio > 0.0) & ((ratio < 1.0 / CONTEXT_SPAN) | (ratio > CONTEXT_SPAN))
        if bad.any():
            j = int(np.argmax(bad))
            raise ValueError(
                f"ranges reach {CONTEXT_FIELDS[j]} = {ratio[j]:.3g} × the reference engine's "
                f"{who}, outside the observable ×1/{CONTEXT_SPAN:g}…×{CONTEXT_SPAN:g}; narrow "
                "ranges or change the base engine"
                + (" (or the family's members)" if "problems[" in who else "")
            )


def _check_ranges(ranges: Any, members: Sequence[Any], reference: np.ndarray, family: bool):
    """The ranges (see :func:`_as_ranges`), checked for the first scenario of every member."""
    ranges = _as_ranges(ranges)
    for i, member in enumerate(members):
        engine = member.scenarios[0] if isinstance(member, Problem) else member
        if family:
            who = (
                f"for problems[{i}] ({member.name!r}; reference: the first scenario of "
                f"problems[0], {members[0].name!r})"
            )
        else:
            who = "(the paper's, or the problem's first scenario with problem=)"
        _check_span(engine, ranges, reference, who)
    return ranges


def resolve_family(
    problems: Any, problem: Any = None, engine: Any = None, design_space: Any = None
) -> tuple[Problem, ...]:
    """The members of ``problems=``: a name of :data:`FAMILIES`, or a sequence of registered
    problem names and/or :class:`Problem` objects (at least one, no name twice). ``problem=``,
    ``engine=`` and ``design_space=`` cannot be combined with it."""
    if problem is not None:
        raise ValueError(
            "problems: give either problem= or problems=, not both, got "
            f"problem={problem!r} and problems={problems!r}"
        )
    if engine is not None or design_space is not None:
        raise ValueError(
            "problems: give either problems= or engine=/design_space=, not both (the members fix "
            f"their engines and spaces), got problems={problems!r}"
        )
    if isinstance(problems, str):
        if problems not in FAMILIES:
            raise ValueError(
                f"problems: unknown family {problems!r}; known families: {', '.join(FAMILIES)} "
                "(or give a sequence of problem names, e.g. ['i4-car', 'i3-car'])"
            )
        problems = FAMILIES[problems]
    if isinstance(problems, Problem | Mapping) or not isinstance(problems, Sequence):
        raise ValueError(
            "problems must be a family name of FAMILIES or a sequence of problem names or "
            f"Problems, got {type(problems).__name__}: {problems!r}"
        )
    members: list[Problem] = []
    for i, item in enumerate(problems):
        if isinstance(item, str):
            try:
                members.append(get_problem(item))
            except ValueError as error:
                raise ValueError(f"problems[{i}]: {error}") from error
        elif isinstance(item, Problem):
            members.append(item)
        else:
            raise ValueError(
                f"problems[{i}] must be a registered problem name or a Problem, got "
                f"{type(item).__name__}: {item!r}"
            )
    if not members:
        raise ValueError(
            f"problems must name at least one problem, got {list(problems)!r}; "
            f"known problems: {', '.join(problem_names())}"
        )
    names = [m.name for m in members]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"problems must not list a problem twice, got {twice} more than once")
    return tuple(members)


def _one_hot(indices: np.ndarray, size: int) -> np.ndarray:
    """Rows (n, size) float32 with a 1 at each index: which member a sub-environment drew."""
    out = np.zeros((np.size(indices), size), dtype=np.float32)
    out[np.arange(np.size(indices)), np.asarray(indices, dtype=np.intp).reshape(-1)] = 1.0
    return out


def _observation_space(n_members: int) -> spaces.Box:
    extra = n_members if n_members > 1 else 0
    return spaces.Box(-1.0, 1.0, (len(CONTEXT_FIELDS) + extra,), dtype=np.float32)


def _pad_batch(batch: dict[str, Any], layout: FamilyLayout, k: int) -> dict[str, Any]:
    """Member k's info batch in the family's shapes: ``design`` in the family layout and
    ``mount_peaks_um`` over the family's mounts, 0 where member k has no such entry (no NaN, so
    that infos compare equal, as Gymnasium's checker requires of deterministic steps)."""
    batch["design"] = layout.embed(batch["design"], k)
    peaks = batch["mount_peaks_um"]
    if peaks.shape[1] < layout.n_mounts:
        padded = np.zeros((peaks.shape[0], layout.n_mounts))
        padded[:, : peaks.shape[1]] = peaks
        batch["mount_peaks_um"] = padded
    return batch


def _set_family(env: Any, members: tuple[Problem, ...] | None, ranges: Any) -> None:
    """The family attributes both twins share, set once their base class has resolved the problem:
    ``problems`` (the members a reset draws from; the one problem without ``problems=``),
    ``layout`` (the family's action layout; the identity of the one space without it),
    ``ranges`` (checked for every member) and ``base_engine``."""
    env._family = members is not None
    env.problems = members if members is not None else (env.problem,)
    env.layout = FamilyLayout(tuple(m.space for m in env.problems))
    env.ranges = _check_ranges(
        ranges, env.problems if env._family else [env.engine], env._reference, env._family
    )
    env.base_engine = env.engine
    if env.reward_mode == "normalized":  # every member's anchors, so that a missing one says so now
        for member in env.problems:
            reward_reference(member)


class EngineMountRandomizedEnv(EngineMountEnv):
    """
    ## Description

    `EngineMount-v0` with domain randomisation: every `reset` draws a new engine around the base
    engine (speed, rotating and reciprocating mass, gas pressure, mount stiffness and damping, see
    :class:`EngineRanges`) and the observation tells which. A policy therefore learns a map from
    engine to design, rather than one design, and can be asked for a design for an engine it has
    not seen. It is `EngineMount-v0` with one hook overridden (`_draw_scenarios`).

    With `problem=` the family is that problem around its engines: the same drawn factors scale
    every scenario of the problem (all its speeds, tolerance draws and so on), the design space,
    objective and constraints are the problem's, and the observation is the context of the drawn
    first scenario.

    With `problems=` (a sequence of problem names or `Problem` objects, or a name of
    :data:`FAMILIES` such as `"cars"`) the family spans several problems: each `reset` draws a
    member uniformly, then the factors, and scales that member's scenarios. Reward, objective,
    constraints, design space and info are then the drawn member's (`env.unwrapped.problem`,
    `env.unwrapped.design_space`; all members in `env.unwrapped.problems`). Members may differ in
    dimension (see Action Space) and in objective (the reward is in the drawn member's units).

    ## Action Space

    `Box(-1, 1, (problem.dim,), float32)`: the normalised design, as in `EngineMount-v0`. Finite
    values outside [−1, 1] are clipped; NaN or infinite entries and a wrong shape raise
    `ValueError`.

    For a family, `Box(-1, 1, (layout.dim,), float32)` with `layout = env.unwrapped.layout`, a
    :class:`FamilyLayout`: the blocks of a design (mount positions, mount angles, lead angles,
    local stiffness), each as long as the longest over the members, in that order. The drawn
    member takes the leading entries of each block (its mounts 1…n, its throws) and ignores the
    rest; `layout.takes[k]` are member k's indices. For `"cars"` that is (42,): 12 positions,
    12 angles, 6 leads, 12 stiffness values; the inline three ignores mount 4 and leads 4–6.

    ## Observation Space

    `Box(-1, 1, (8,), float32)`: the drawn engine's context, log(p / p_ref) / log 4 for
    p = (speed, rotating mass, reciprocating mass, gas pressure, k_x, k_y, k_z, β_d), the same
    encoding as `EngineMount-v0` (p_ref: the paper engine's, or the problem's first scenario with
    `problem=`). The constructor refuses ranges whose engines would be clipped.

    For a family of P > 1 members, `Box(-1, 1, (8 + P,), float32)`: the context of the drawn
    member's (drawn) first scenario relative to the first member's first scenario (the same
    reference for all, so engines compare), then P one-hot entries, 1 at the drawn member's index
    `info["problem_index"]`. The constructor refuses ranges that would clip any member's context,
    naming the member and the parameter. With `DEFAULT_ENGINE_RANGES`, every family of `i4-car`,
    `i3-car`, `v6-60` and `i4-car-robust` works; `paper` (or `paper-admissible`) mixes only with
    each other, not with the cars (×6 the masses, ×1/9 the stiffness).

    ## Rewards

    Σ_k w_k · term_k over `info["reward_terms"]` (see `EngineMount-v0`): by default
    −penalized of the (drawn) problem on the drawn engines (−D in micrometres for the paper).

    ## Starting State

    The engine is `ranges.apply(engine, ranges.sample(self.np_random))`: factors drawn
    log-uniformly in each range. Default ranges (factors of the base engine): speed 0.6–1.7,
    rotating mass 0.9–1.1, reciprocating mass 0.8–1.2, gas pressure 0.5–1.5, mount stiffness
    0.5–2.0, mount damping 0.5–2.0. For a family of P > 1 members the draw order is: the member
    index `np_random.integers(P)` first, then the factors (one member: no index draw, so
    `problems=["i4-car"]` draws what `problem="i4-car"` draws).

    ## Episode End

    Termination after the single step (`terminated=True`, `truncated=False`).

    ## Info

    After `step`: the keys of `EngineMount-v0` and `"engine_factors"` ((6,), in
    `EngineRanges.names()` order). `reset` returns `"engine_factors"`. `env.unwrapped.engine`
    is the drawn (first-scenario) engine, `env.unwrapped.scenarios` all drawn scenarios and
    `env.unwrapped.base_engine` the engine the factors scale.

    With `problems=`, `reset` and `step` also return `"problem"` (the drawn member's name) and
    `"problem_index"` (its index in `env.unwrapped.problems`), and the step info has the family's
    shapes, so that infos of different members stack: `"design"` is the physical design in the
    family layout (0 at the entries the member ignores;
    `layout.member_part(info["design"], info["problem_index"])` is the member's physical design)
    and `"mount_peaks_um"` has `layout.n_mounts` entries (0 for mounts the member lacks);
    `"constraints"` holds the member's own constraints.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> from mount_env.envs import EngineRanges
    >>> env = gym.make("mount_env/EngineMountRandomized-v0", ranges=EngineRanges(speed=(0.8, 1.2)))
    >>> obs, info = env.reset(seed=0)
    >>> cars = gym.make("mount_env/EngineMountRandomized-v0", problems="cars")
    >>> obs, info = cars.reset(seed=0)
    >>> obs.shape, cars.action_space.shape, info["problem"]
    ((11,), (42,), 'v6-60')

    ```

    | Parameter        | Type             | Default        | Description                       |
    |------------------|------------------|----------------|-----------------------------------|
    | `engine`         | `EngineSpec`     | `PAPER_ENGINE` | base engine the factors scale     |
    | `design_space`   | `DesignSpace`    | `PAPER_SPACE`  | maps actions to designs           |
    | `ranges`         | `EngineRanges`   | default ranges | factor ranges drawn at reset      |
    | `render_mode`    | `str` or None    | `None`         | `"rgb_array"` or `"human"`        |
    | `reward_weights` | `dict` or None   | 1.0 each       | weights of `reward_terms`         |
    | `reward`         | `str`            | `"value"`      | or `"log"`, `"normalized"`        |
    | `problem`        | `str`, `Problem` | `"paper"`      | the problem whose engines vary    |
    | `problems`       | `str`, sequence  | None           | a family (names, Problems or a    |
    |                  |                  |                | `FAMILIES` name); not `problem=`  |

    `engine`, `design_space` and `ranges` may also be mappings of their fields, as
    `env.spec.to_json()` writes them; problems given by name round-trip through the spec too.

    `env.unwrapped.reward_batch(actions)` and `constrained_batch(actions)` score actions (n, d)
    for the current engines (of a family: the current drawn member) in one batched call without
    changing the environment's state.

    ## Vectorized environment

    :class:`EngineMountRandomizedVectorEnv` (`AutoresetMode.SAME_STEP`) evaluates the N
    sub-environments, each with its own engine, in one batched call per step (for a family, one
    per member present in the batch), and draws the engines of the sub-environments it resets in
    one vectorised pass (per member).

    ## Version History

    * v0: Initial version.
    """

    _env_name = "EngineMountRandomized-v0"
    problems: tuple[Problem, ...]
    layout: FamilyLayout
    ranges: EngineRanges
    base_engine: EngineSpec

    def __init__(
        self,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        ranges: EngineRanges = DEFAULT_ENGINE_RANGES,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        problems: str | Sequence[str | Problem] | None = None,
        reward: str = "value",
    ) -> None:
        members = None
        if problems is not None:
            members = resolve_family(problems, problem, engine, design_space)
            problem = members[0]
        super().__init__(engine, design_space, render_mode, reward_weights, problem, reward)
        _set_family(self, members, ranges)
        self._factors = np.ones(len(EngineRanges.names()))
        self._member = 0
        if self._family:
            self.action_space = spaces.Box(-1.0, 1.0, (self.layout.dim,), dtype=np.float32)
            self.observation_space = _observation_space(len(self.problems))
            self._context = self._observe(self._context, 0)

    @property
    def scenarios(self) -> tuple[EngineSpec, ...]:
        """The current episode's engines (the problem's scenarios before the first reset)."""
        return self.problem.scenarios if self._scenarios is None else self._scenarios

    @property
    def problem_index(self) -> int:
        """The index in :attr:`problems` of the current (drawn) member."""
        return self._member

    def _observe(self, context: np.ndarray, k: int) -> np.ndarray:
        if len(self.problems) == 1:
            return context
        return np.concatenate([context, _one_hot(np.array([k]), len(self.problems))[0]])

    def _draw_scenarios(self, rng: np.random.Generator) -> dict[str, Any]:
        """Draw the member (a family of several), then the factors, with ``rng``, and scale every
        scenario of the member by them."""
        if len(self.problems) > 1:
            self._member = int(rng.integers(len(self.problems)))
        member = self.problems[self._member]
        self.problem, self.design_space = member, member.space
        self.base_engine = member.scenarios[0]
        self._factors = self.ranges.sample(rng)
        self._scenarios = tuple(
            EngineRanges.apply(engine, self._factors) for engine in member.scenarios
        )
        self.engine = self._scenarios[0]
        self._context = self._observe(engine_context(self.engine, self._reference), self._member)
        return self._episode_info()

    def _episode_info(self) -> dict[str, Any]:
        info: dict[str, Any] = {"engine_factors": self._factors.copy()}
        if self._family:
            info |= {"problem": self.problem.name, "problem_index": self._member}
        return info

    def _to_designs(self, normalized: np.ndarray) -> np.ndarray:
        if not self._family:
            return super()._to_designs(normalized)
        return self.design_space.to_physical(self.layout.member_part(normalized, self._member))

    def _evaluate(self, designs: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
        batch, rewards = super()._evaluate(designs)
        if self._family:
            batch = _pad_batch(batch, self.layout, self._member)
        return batch, rewards


class EngineMountRandomizedVectorEnv(EngineMountVectorEnv):
    """N copies of :class:`EngineMountRandomizedEnv`, each drawing its engines from its own rng.

    Equal, for equal seeds and actions, to ``SyncVectorEnv`` over N ``EngineMountRandomizedEnv``
    with ``autoreset_mode=AutoresetMode.SAME_STEP``. A step is one batched ``evaluate`` call with
    one engine per design; for a family (``problems=``), one call per member present in the batch,
    the sub-environments holding different members (``problem_indices``).
    """

    _env_name = "EngineMountRandomized-v0"
    problems: tuple[Problem, ...]
    layout: FamilyLayout
    ranges: EngineRanges
    base_engine: EngineSpec

    def __init__(
        self,
        num_envs: int = 1,
        engine: EngineSpec | None = None,
        design_space: DesignSpace | None = None,
        ranges: EngineRanges = DEFAULT_ENGINE_RANGES,
        render_mode: str | None = None,
        reward_weights: Mapping[str, float] | None = None,
        problem: str | Problem | None = None,
        problems: str | Sequence[str | Problem] | None = None,
        reward: str = "value",
    ) -> None:
        members = None
        if problems is not None:
            members = resolve_family(problems, problem, engine, design_space)
            problem = members[0]
        super().__init__(
            num_envs, engine, design_space, render_mode, reward_weights, problem, reward
        )
        _set_family(self, members, ranges)
        self._scenarios: list[tuple[EngineSpec, ...]] = [self.problem.scenarios] * self.num_envs
        self._rendered_engines: list[EngineSpec] = [s[0] for s in self._scenarios]
        self._factors = np.ones((self.num_envs, len(EngineRanges.names())))
        self._members = np.zeros(self.num_envs, dtype=np.int64)
        self._rendered_members = self._members.copy()
        self._step_parts: list[tuple[np.ndarray, dict[str, Any]]] = []
        if self._family:
            self.single_action_space = spaces.Box(-1.0, 1.0, (self.layout.dim,), dtype=np.float32)
            self.action_space = batch_space(self.single_action_space, self.num_envs)
            self.single_observation_space = _observation_space(len(self.problems))
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
            context = engine_context(self.engine, self._reference)
            self._observations = np.zeros(self.observation_space.shape, dtype=np.float32)
            self._observations[:, : context.size] = context
            if len(self.problems) > 1:
                self._observations[:, context.size :] = _one_hot(self._members, len(self.problems))
            self._designs = np.full((self.num_envs, self.layout.dim), np.nan)

    @property
    def engines(self) -> tuple[EngineSpec, ...]:
        """The current (first-scenario) engine of each sub-environment."""
        return tuple(s[0] for s in self._scenarios)

    @property
    def scenarios(self) -> tuple[tuple[EngineSpec, ...], ...]:
        """The current engines of each sub-environment, one per problem scenario."""
        return tuple(self._scenarios)

    @property
    def problem_indices(self) -> np.ndarray:
        """The index in :attr:`problems` of each sub-environment's current member, (N,) int64."""
        return self._members.copy()

    @property
    def constraint_names(self) -> tuple[str, ...]:
        """The constraint names of the members, each once, in member order."""
        return tuple(dict.fromkeys(n for m in self.problems for n in m.constraint_names))

    def _draw_scenarios_batch(self, mask: np.ndarray) -> dict[str, Any]:
        """New members (a family of several) and engines for the masked sub-environments, each
        from its own generator (member index, then factors, as one ``reset`` of each single env),
        built and validated in one vectorised pass per member and scenario."""
        index = np.flatnonzero(mask)
        if index.size:
            rngs = [self._rng(int(i)) for i in index]
            n_members = len(self.problems)
            if n_members > 1:
                self._members[index] = [int(rng.integers(n_members)) for rng in rngs]
            factors = self.ranges.sample_batch(rngs)
            self._factors[index] = factors
            members = self._members[index]
            for k in np.unique(members).tolist():
                mine = members == k
                rows, own = index[mine], factors[mine]
                drawn = [EngineRanges.apply_batch(b, own) for b in self.problems[k].scenarios]
                for j, i in enumerate(rows.tolist()):
                    self._scenarios[i] = tuple(engines[j] for engines, _ in drawn)
                context = engine_contexts(drawn[0][1], self._reference)
                self._observations[rows, : context.shape[1]] = context
                if n_members > 1:
                    self._observations[rows, context.shape[1] :] = _one_hot(
                        np.full(rows.size, k), n_members
                    )
        return self._episode_batch()

    def _episode_scenarios(self) -> list[tuple[EngineSpec, ...]]:
        return self._scenarios

    def _episode_batch(self) -> dict[str, Any]:
        batch: dict[str, Any] = {"engine_factors": self._factors.copy()}
        if self._family:
            names = np.empty(self.num_envs, dtype=object)
            names[:] = [self.problems[k].name for k in self._members.tolist()]
            batch |= {"problem": names, "problem_index": self._members.copy()}
        return batch

    def _evaluate_actions(self, normalized: np.ndarray) -> tuple[dict[str, Any], np.ndarray]:
        """One ``evaluate`` call per member present: its sub-environments' designs on their own
        engines; the infos in the family's shapes (see :func:`_pad_batch`)."""
        if not self._family:
            return super()._evaluate_actions(normalized)
        rewards = np.empty(self.num_envs)
        union: dict[str, Any] = {}
        self._step_parts = []
        for k in np.unique(self._members).tolist():
            rows = np.flatnonzero(self._members == k)
            member = self.problems[k]
            designs = member.space.to_physical(self.layout.member_part(normalized[rows], k))
            result = evaluate_problem(member, designs, [self._scenarios[i] for i in rows])
            batch = _pad_batch(evaluation_batch(designs, result), self.layout, k)
            batch["reward_terms"], rewards[rows] = self._rewards(result, member)
            mask = np.zeros(self.num_envs, dtype=np.bool_)
            mask[rows] = True
            part = scatter(batch, mask)
            self._step_parts.append((mask, part))
            union = merge_infos(union, part, mask)
        return _without_masks(union), rewards

    def _final_infos(
        self,
        infos: dict[str, Any],
        observations: np.ndarray,
        step_batch: dict[str, Any],
        done: np.ndarray,
    ) -> dict[str, Any]:
        """As the base, except that a family merges each member's infos with its own rows, so a
        constraint only some members have is masked as ``SyncVectorEnv`` masks it."""
        infos = super()._final_infos(infos, observations, step_batch, done)
        if self._family and done.any():
            final: dict[str, Any] = {}
            for mask, part in self._step_parts:
                final = merge_infos(final, part, mask & done)
            episode = {key: step_batch[key] for key in self._episode_batch()}
            infos["final_info"] = merge_infos(final, episode, done)
        return infos

    def _after_step(self) -> None:
        self._rendered_engines = [s[0] for s in self._scenarios]
        self._rendered_members = self._members.copy()

    def _engines_for_render(self) -> list[EngineSpec]:
        return self._rendered_engines

    def _design_for_render(self, i: int) -> tuple[np.ndarray | None, DesignSpace]:
        k = int(self._rendered_members[i])
        design = self._designs[i][self.layout.takes[k]] if self._has_design[i] else None
        return design, self.problems[k].space


def _without_masks(infos: dict[str, Any]) -> dict[str, Any]:
    """Vector-style infos without their ``_key`` masks: a batch again."""
    return {
        key: _without_masks(value) if isinstance(value, Mapping) else value
        for key, value in infos.items()
        if not key.startswith("_")
    }
