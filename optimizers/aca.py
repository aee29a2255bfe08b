"""The paper's ant colony algorithm (its §3) exactly as docs/model.md §8 states it, and a variant.

Each operator is a small function of arrays and a ``np.random.Generator``, so each can be checked
on a fixed stream. Everything works on the normalised box [-1, 1], whose range is 2: a local step
of K1 "in units of each variable's range" moves a variable by 2·K1.

The colony is an ask/tell optimiser driven by a generator that yields each batch the algorithm
can evaluate at once: the initial colony, the ants changed by the global search, and the
local-search candidates of the superior ants. A generation may be left part-done when the budget
runs out.

Where docs/model.md §8 is silent, this module decides:
- a trail-diffusion child is a new ant, so like a crossover copy it starts at P = 1, A = 0;
- the superior ants of the local search are those of the sort in step 1 (no re-sort after
  step 5);
- the relative change of eq (11) divides by |S_old| (identical for the positive D of the paper),
  and by 1 where S_old = 0;
- T is the share of the budget spent when the mutation is applied;
- the ant counts round the fractions half up: n_superior = ⌊0.6·n + ½⌋, n_crossover likewise,
  and the diffusion slots take the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from typing import Any, ClassVar

import numpy as np

from .base import AskTellOptimizer, Option, check_size, option_error
from .registry import register

__all__ = [
    "AntColony",
    "AntColonySymmetric",
    "blend",
    "colony_sizes",
    "crossover",
    "diffuse",
    "local_candidates",
    "local_update",
    "mutate",
    "mutate_symmetric",
    "mutation_step",
    "pheromone_literal",
    "pheromone_symmetric",
    "relative_change",
    "sort_colony",
    "step_length",
]

LOW, HIGH = -1.0, 1.0
RANGE = HIGH - LOW

Mutation = Callable[[np.ndarray, float, float, float, np.random.Generator], np.ndarray]
Pheromone = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def colony_sizes(
    n_ants: int, superior_fraction: float, crossover_fraction: float
) -> tuple[int, int, int]:
    """(superior, crossover slots, diffusion slots); 20 ants at 0.6/0.3/0.1 give (12, 6, 2)."""
    n_sup = math.floor(superior_fraction * n_ants + 0.5)
    n_cross = math.floor(crossover_fraction * n_ants + 0.5)
    return n_sup, n_cross, n_ants - n_sup - n_cross


# --- step 1 --------------------------------------------------------------------------------


def sort_colony(
    X: np.ndarray, S: np.ndarray, P: np.ndarray, A: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The colony by ascending value; each ant keeps its pheromone and age (stable for ties)."""
    order = np.argsort(S, kind="stable")
    return X[order], S[order], P[order], A[order]


# --- step 2 --------------------------------------------------------------------------------


def crossover(
    X: np.ndarray,
    P: np.ndarray,
    A: np.ndarray,
    n_superior: int,
    slots: np.ndarray,
    p_c: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random walk: with probability p_c a slot becomes a copy of a not-yet-chosen superior ant.

    Returns new (X, P, A) and the replaced slots; a copy starts with P = 1 and A = 0.
    """
    X, P, A = X.copy(), P.copy(), A.copy()
    unchosen = list(range(n_superior))
    replaced = []
    for slot in slots:
        if rng.random() < p_c:
            source = unchosen.pop(int(rng.integers(len(unchosen))))
            X[slot] = X[source]
            P[slot], A[slot] = 1.0, 0.0
            replaced.append(int(slot))
    return X, P, A, np.array(replaced, dtype=int)


# --- step 3 --------------------------------------------------------------------------------


def mutation_step(R: np.ndarray, r: np.ndarray, T: float, b: float) -> np.ndarray:
    """Non-uniform step Δ = R(1 − r^((1−T)^b)), paper eq (7): in [0, R], shrinking as T → 1."""
    return R * (1.0 - r ** ((1.0 - T) ** b))


def mutate(X: np.ndarray, T: float, p_m: float, b: float, rng: np.random.Generator) -> np.ndarray:
    """The paper's mutation of every variable: subtract Δ (R = V − V_min) if u < p_m, else add Δ.

    Taking R = V − V_min when subtracting keeps the step inside the bounds (docs/model.md §8).
    """
    r = rng.random(X.shape)
    u = rng.random(X.shape)
    down = u < p_m
    R = np.where(down, X - LOW, HIGH - X)
    delta = mutation_step(R, r, T, b)
    return np.clip(np.where(down, X - delta, X + delta), LOW, HIGH)


def mutate_symmetric(
    X: np.ndarray, T: float, p_m: float, b: float, rng: np.random.Generator
) -> np.ndarray:
    """aca-sym: each variable mutates with probability p_m, down or up with equal chance."""
    r = rng.random(X.shape)
    touched = rng.random(X.shape) < p_m
    down = rng.random(X.shape) < 0.5
    R = np.where(down, X - LOW, HIGH - X)
    delta = np.where(touched, mutation_step(R, r, T, b), 0.0)
    return np.clip(np.where(down, X - delta, X + delta), LOW, HIGH)


# --- step 4 --------------------------------------------------------------------------------


def blend(p1: np.ndarray, p2: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Trail diffusion per variable: α ≤ 0.5 → αP1 + (1−α)P2 (eq 8); ≤ 0.75 → P1; else P2."""
    mixed = alpha * p1 + (1.0 - alpha) * p2
    return np.where(alpha <= 0.5, mixed, np.where(alpha <= 0.75, p1, p2))


def diffuse(superior: np.ndarray, n_children: int, rng: np.random.Generator) -> np.ndarray:
    """One child per slot from two distinct superior parents, with a fresh α per variable."""
    children = np.empty((n_children, superior.shape[1]))
    for k in range(n_children):
        i, j = rng.choice(len(superior), size=2, replace=False)
        children[k] = blend(superior[i], superior[j], rng.random(superior.shape[1]))
    return children


# --- step 6 --------------------------------------------------------------------------------


def step_length(A: np.ndarray, k1: float, k2: float) -> np.ndarray:
    """L_s = clip(K1 − A·K2, 0.001, 0.5) in units of the range (eq 10): older ants step less."""
    return np.clip(k1 - np.asarray(A, dtype=float) * k2, 0.001, 0.5)


def local_candidates(
    X: np.ndarray, A: np.ndarray, k1: float, k2: float, rng: np.random.Generator
) -> np.ndarray:
    """Move every variable by ±L_s·range: add where a fresh U(0,1) > 0.5, else subtract; clip."""
    step = (step_length(A, k1, k2) * RANGE)[:, None]
    sign = np.where(rng.random(X.shape) > 0.5, 1.0, -1.0)
    return np.clip(X + sign * step, LOW, HIGH)


def relative_change(S_old: np.ndarray, S_new: np.ndarray) -> np.ndarray:
    """(S_new − S_old)/|S_old|; at S_old = 0 the absolute change (the paper divides by S > 0)."""
    S_old = np.asarray(S_old, dtype=float)
    scale = np.where(S_old != 0.0, np.abs(S_old), 1.0)
    return (np.asarray(S_new, dtype=float) - S_old) / scale


def pheromone_literal(P: np.ndarray, S_old: np.ndarray, S_new: np.ndarray) -> np.ndarray:
    """Eq (11) taken literally: P ← P + (S_new − S_old)/S_old (so improving lowers P)."""
    return P + relative_change(S_old, S_new)


def pheromone_symmetric(P: np.ndarray, S_old: np.ndarray, S_new: np.ndarray) -> np.ndarray:
    """aca-sym: P ← clip(P + (S_old − S_new)/S_old, 0, 1), so pheromone rises with improvement."""
    return np.clip(P - relative_change(S_old, S_new), 0.0, 1.0)


def local_update(
    X: np.ndarray,
    S: np.ndarray,
    P: np.ndarray,
    A: np.ndarray,
    candidates: np.ndarray,
    S_new: np.ndarray,
    pheromone: Pheromone = pheromone_literal,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A better candidate (S_new < S) replaces its ant and ages it by +1; else the ant stays at
    −1 age. Either way the pheromone is updated from (S_old, S_new)."""
    better = S_new < S
    X_out = np.where(better[:, None], candidates, X)
    S_out = np.where(better, S_new, S)
    A_out = A + np.where(better, 1.0, -1.0)
    P_out = pheromone(P, S, S_new)
    return X_out, S_out, P_out, A_out


# --- the optimiser -------------------------------------------------------------------------

_FRACTION = {"kind": "float", "low": 0.0, "high": 1.0}


@register("aca")
class AntColony(AskTellOptimizer):
    """The ant colony algorithm as the paper states it (docs/model.md §8)."""

    description = "ant colony algorithm of the paper, taken literally (docs/model.md §8)"
    kind = "population"
    options: ClassVar[dict[str, Option]] = {
        "n_ants": Option(20, "ants in the colony", "int", low=4),
        "superior_fraction": Option(0.6, "share of superior ants", **_FRACTION),
        "crossover_fraction": Option(0.3, "share of crossover / random-walk slots", **_FRACTION),
        "diffusion_fraction": Option(0.1, "share of trail-diffusion slots", **_FRACTION),
        "p_c": Option(0.8, "crossover probability P_c", **_FRACTION),
        "p_m": Option(0.05, "mutation probability P_m", **_FRACTION),
        "b": Option(5.0, "non-uniform mutation exponent", "float", low=0.0),
        "k1": Option(0.1, "local step K1, in units of the range", "float", low=0.0, low_open=True),
        "k2": Option(0.01, "local step decrement K2 per unit age", "float", low=0.0),
    }

    mutation: ClassVar[Mutation] = staticmethod(mutate)
    pheromone: ClassVar[Pheromone] = staticmethod(pheromone_literal)

    @classmethod
    def check_options(cls, options: dict[str, Any], dim: int, budget: int) -> None:
        fractions = ("superior_fraction", "crossover_fraction", "diffusion_fraction")
        total = sum(options[f] for f in fractions)
        if not math.isclose(total, 1.0, abs_tol=1e-9):
            raise option_error(
                cls.name,
                "superior_fraction + crossover_fraction + diffusion_fraction",
                round(total, 12),
                "fractions summing to 1",
            )
        if options["k1"] <= options["k2"]:
            raise option_error(cls.name, "k1", options["k1"], f"k1 > k2 = {options['k2']}")
        n = options["n_ants"]
        check_size(cls.name or cls.__name__, "n_ants", n, n, dim, "a colony (n_ants points)")
        n_sup, n_cross, n_diff = colony_sizes(
            n, options["superior_fraction"], options["crossover_fraction"]
        )
        if n_sup < 2:
            raise option_error(
                cls.name,
                "superior_fraction",
                options["superior_fraction"],
                f"at least 2 superior ants of n_ants={n} (it gives {n_sup})",
            )
        if n_diff < 0:
            raise option_error(
                cls.name,
                "crossover_fraction",
                options["crossover_fraction"],
                f"a split of n_ants={n} that leaves no negative diffusion slots",
            )
        if n_cross > n_sup:
            raise option_error(
                cls.name,
                "crossover_fraction",
                options["crossover_fraction"],
                f"no more crossover slots ({n_cross}) than superior ants ({n_sup})",
            )

    def __init__(self, dim: int, budget: int, rng: np.random.Generator, **options: Any) -> None:
        super().__init__(dim, budget, rng, **options)
        c = self.config
        self.sizes = colony_sizes(c["n_ants"], c["superior_fraction"], c["crossover_fraction"])
        self.spent = 0
        self.iterations = 0
        self._steps = self._algorithm()
        self._next: np.ndarray | None = None
        self._asked: np.ndarray | None = None
        self._done = False
        self._colony: tuple[np.ndarray, ...] | None = None
        self.extra = {
            "n_superior": self.sizes[0],
            "n_crossover": self.sizes[1],
            "n_diffusion": self.sizes[2],
        }

    # ask/tell on top of the generator
    def ask(self) -> np.ndarray:
        if self._asked is not None:
            raise RuntimeError("tell() the values of the previous batch before asking again")
        if self._next is None:
            self._next = next(self._steps)
        self._asked, self._next = self._next, None
        return self._asked.copy()

    def tell(self, X: np.ndarray, values: np.ndarray) -> None:
        if self._asked is None or np.shape(X) != self._asked.shape:
            raise RuntimeError("tell() must get the batch that ask() returned")
        values = np.asarray(values, dtype=float)
        self.spent += len(values)
        self._asked = None
        try:
            self._next = self._steps.send(values)
        except StopIteration:
            self._done = True

    def stop(self) -> bool:
        return self._done

    @property
    def fraction_spent(self) -> float:
        """T of the paper: the share of the evaluation budget already spent."""
        return min(1.0, self.spent / self.budget)

    def _publish(self, X: np.ndarray, S: np.ndarray, P: np.ndarray, A: np.ndarray) -> None:
        self._colony = (X, S, P, A)
        self.extra.update(
            iterations=self.iterations,
            colony_values=S.tolist(),
            pheromone=P.tolist(),
            age=A.tolist(),
        )

    def _algorithm(self) -> Generator[np.ndarray, np.ndarray, None]:
        c, rng = self.config, self.rng
        n = c["n_ants"]
        n_sup, n_cross, _ = self.sizes
        cross_slots = np.arange(n_sup, n_sup + n_cross)
        diffusion_slots = np.arange(n_sup + n_cross, n)

        X = rng.uniform(LOW, HIGH, (n, self.dim))
        S = np.array((yield X), dtype=float)
        P, A = np.ones(n), np.zeros(n)
        self._publish(X, S, P, A)
        idle = 0
        while idle < self.max_empty_asks:
            self.iterations += 1
            # 1. sort; 2. crossover / random walk; 3. mutation; 4. trail diffusion
            X, S, P, A = sort_colony(X, S, P, A)
            X, P, A, replaced = crossover(X, P, A, n_sup, cross_slots, c["p_c"], rng)
            if replaced.size:
                X[replaced] = self.mutation(X[replaced], self.fraction_spent, c["p_m"], c["b"], rng)
            if diffusion_slots.size:
                X[diffusion_slots] = diffuse(X[:n_sup], diffusion_slots.size, rng)
                P[diffusion_slots], A[diffusion_slots] = 1.0, 0.0
            # 5. evaluate the changed ants in one batch
            changed = np.concatenate([replaced, diffusion_slots])
            if changed.size:
                S[changed] = yield X[changed]
            # 6. local search of the superior ants (those of step 1), all candidates in one batch
            p_avg = float(np.mean(P[:n_sup]))
            searching = np.flatnonzero(rng.random(n_sup) < p_avg)
            if searching.size:
                candidates = local_candidates(X[searching], A[searching], c["k1"], c["k2"], rng)
                S_new = np.array((yield candidates), dtype=float)
                X[searching], S[searching], P[searching], A[searching] = local_update(
                    X[searching],
                    S[searching],
                    P[searching],
                    A[searching],
                    candidates,
                    S_new,
                    self.pheromone,
                )
            # 7. the best ant is recorded by the budget wrapper
            self._publish(X, S, P, A)
            idle = 0 if (changed.size or searching.size) else idle + 1


@register("aca-sym")
class AntColonySymmetric(AntColony):
    """The paper's algorithm with its two odd points fixed (docs/model.md §8, variant aca-sym)."""

    description = "ant colony with symmetric mutation and improvement-raised pheromone"

    mutation: ClassVar[Mutation] = staticmethod(mutate_symmetric)
    pheromone: ClassVar[Pheromone] = staticmethod(pheromone_symmetric)
