"""Which design variables move a problem's value and its active constraints, in engineers' units.

After an optimisation an NVH engineer asks what holds the design where it is: which mount
coordinate, which angle, which rubber stiffness moves the peak (µm or N) and each constraint
that is at its limit, and by how much per millimetre, per degree or per 10 % of stiffness. That
is the exact gradient of the active value piece (the mount and scenario whose peak is the value)
and of every active constraint (g within ``tolerance`` of 0 in its worst scenario), scaled to
those steps: ∂f/∂x · 1 mm for a position, ∂f/∂θ · 1° for an angle, ∂f/∂k · 0.1 k for a
stiffness. A step is a linearisation: valid while the value stays on the same piece.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .core import Problem

ACTIVE_TOLERANCE = 1e-3
"""A constraint g (relative, ≤ 0 feasible) with g ≥ −this in its worst scenario is active."""


@dataclass(frozen=True)
class Effect:
    """What one step of one variable does to one quantity, first order."""

    variable: str
    step: str
    """The step, e.g. "1 mm", "1 deg", "10 %"."""
    change: float
    """The quantity's change for that step (its own units)."""


@dataclass(frozen=True)
class Sensitivity:
    """The sensitivities of a problem at one design."""

    problem: str
    value: float
    unit: str
    active_piece: str
    """Which scenario and mount set the value."""
    value_effects: tuple[Effect, ...]
    """Sorted by the size of the change, largest first."""
    constraints: tuple[tuple[str, float, tuple[Effect, ...]], ...]
    """(name, g, effects sorted by size) of each active constraint."""


def _steps(problem: Problem, design: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The engineer's step of each variable (in the variable's units) and its label."""
    steps, labels = [], []
    for unit, value in zip(problem.space.units, design, strict=True):
        if unit == "m":
            steps.append(1e-3)
            labels.append("1 mm")
        elif unit == "deg":
            steps.append(1.0)
            labels.append("1 deg")
        elif unit == "N/m":
            steps.append(0.1 * float(value))
            labels.append("10 %")
        else:  # another unit a plugin space may use: one unit of it
            steps.append(1.0)
            labels.append(f"1 {unit}")
    return np.asarray(steps), labels


def _effects(names: tuple[str, ...], gradient: np.ndarray, steps: np.ndarray, labels: list[str]):
    changes = gradient * steps
    order = np.argsort(-np.abs(np.nan_to_num(changes, nan=0.0)), kind="stable")
    return tuple(Effect(names[i], labels[i], float(changes[i])) for i in order)


def sensitivity(problem: Problem, design: np.ndarray, tolerance: float = ACTIVE_TOLERANCE):
    """The :class:`Sensitivity` of ``problem`` at the physical ``design`` (dim,)."""
    design = np.asarray(design, dtype=float)
    result = problem.evaluate(design, gradient=True)
    n_mounts = problem.space.n_mounts
    pieces = result.value_pieces[0]
    top = int(np.argmax(pieces))
    scenario, mount = divmod(top, n_mounts)
    labels_s = problem.scenario_labels or tuple(
        f"scenario {s}" for s in range(len(problem.scenarios))
    )
    steps, step_labels = _steps(problem, design)
    names = problem.space.names
    value_effects = _effects(names, result.value_pieces_jacobian[0, top], steps, step_labels)
    active = []
    g = result.per_scenario_constraints[0]  # (S, m)
    for j, name in enumerate(problem.constraint_names):
        worst = int(np.argmax(g[:, j]))
        if g[worst, j] >= -tolerance:
            gradient = result.constraints_jacobian[0, worst, j]
            active.append((name, float(g[worst, j]), _effects(names, gradient, steps, step_labels)))
    return Sensitivity(
        problem=problem.name,
        value=float(result.value[0]),
        unit=problem.unit,
        active_piece=f"{labels_s[scenario]}, mount {mount + 1}",
        value_effects=value_effects,
        constraints=tuple(active),
    )


def table(report: Sensitivity, top: int = 8) -> str:
    """The report as text: the value's and each active constraint's largest effects."""
    lines = [
        f"problem {report.problem}: value {report.value:.6g} {report.unit} "
        f"(set by {report.active_piece})",
        f"largest effects on the value ({report.unit} per step):",
    ]
    for effect in report.value_effects[:top]:
        lines.append(f"  {effect.variable:>12}  per {effect.step:<6} {effect.change:+.4g}")
    if not report.constraints:
        lines.append(f"no active constraint (none within {ACTIVE_TOLERANCE:g} of its limit)")
    for name, g, effects in report.constraints:
        lines.append(f"active constraint {name} (g = {g:+.3g}; g per step):")
        for effect in effects[:top]:
            lines.append(f"  {effect.variable:>12}  per {effect.step:<6} {effect.change:+.4g}")
    return "\n".join(lines) + "\n"


def plot(report: Sensitivity, path: str, top: int = 12) -> None:
    """Bar charts of the largest effects, one panel for the value and one per active constraint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [(f"value ({report.unit} per step)", report.value_effects)]
    panels += [(f"{name} (g per step)", effects) for name, _, effects in report.constraints]
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.5 * len(panels), 4.0), squeeze=False, layout="constrained"
    )
    for ax, (title, effects) in zip(axes[0], panels, strict=True):
        shown = effects[:top][::-1]
        ax.barh([f"{e.variable} ({e.step})" for e in shown], [e.change for e in shown])
        ax.axvline(0.0, color="black", linewidth=0.8)
        ax.set_title(title, fontsize=10)
    fig.suptitle(f"{report.problem}: sensitivities at the design (value {report.value:.4g})")
    fig.savefig(path, dpi=110)
    plt.close(fig)
