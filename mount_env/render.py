"""Pictures of the engine block on its mounts, with each mount's magnified displacement orbit.

The environments' ``render_mode="rgb_array"`` draws here. It uses a matplotlib ``Figure`` on its own
``FigureCanvasAgg``, never pyplot, so rendering neither needs a display nor changes anybody's
global backend. ``"human"`` mode shows the same frames through pyplot, only if a display exists.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any

import numpy as np

from .design import PAPER_SPACE, DesignSpace
from .engine import PAPER_ENGINE, EngineSpec
from .response import steady_state

__all__ = ["HumanViewer", "display_available", "orbit_magnification", "render_design"]

_MOUNT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def _nice_below(value: float) -> float:
    """The largest 1, 2 or 5 × 10^k not above ``value`` (> 0)."""
    exponent = math.floor(math.log10(value))
    for mantissa in (5.0, 2.0, 1.0):
        candidate = mantissa * 10.0**exponent
        if candidate <= value * (1.0 + 1e-12):
            return candidate
    return 10.0 ** (exponent - 1) * 5.0


def orbit_magnification(peak_m: float, target_m: float = 0.05) -> float:
    """A round magnification that draws the largest orbit about ``target_m`` across."""
    if not (math.isfinite(peak_m) and peak_m > 0.0):
        return 1.0
    return _nice_below(target_m / peak_m)


def _block_outline(engine: EngineSpec) -> dict[str, tuple[float, float]]:
    """A nominal block around the crank train (the model has no block geometry of its own)."""
    z = engine.throw_z_m
    margin = 0.5 * max(engine.bore_m, float(np.min(np.diff(z))) if z.size > 1 else 0.0) + 0.03
    x_c, y_c = engine.crank_axis_m
    reach = engine.crank_radius_m + engine.rod_length_m + 0.5 * engine.bore_m + 0.04
    lean = float(np.max(np.abs(np.sin(np.deg2rad(engine.banks_deg))))) * reach
    return {
        "x": (x_c - (engine.crank_radius_m + 0.07), x_c + reach),
        "y": (y_c - (0.5 * engine.bore_m + 0.06 + lean), y_c + 0.5 * engine.bore_m + 0.06 + lean),
        "z": (float(z.min()) - margin, float(z.max()) + margin),
    }


def render_design(
    design: np.ndarray | None,
    engine: EngineSpec = PAPER_ENGINE,
    design_space: DesignSpace = PAPER_SPACE,
    *,
    title: str = "",
    width: int = 800,
    height: int = 420,
    n_samples: int = 181,
) -> np.ndarray:
    """Draw a side view (Z–X) and a top view (Z–Y) of the block, mounts and orbits.

    ``design`` is a physical design (d,), or None for the block alone. Orbits are d_i(t) over one
    period of the steady state, magnified by :func:`orbit_magnification` (the factor is written on
    the picture). Returns an (height, width, 3) uint8 array.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    side, top = fig.subplots(1, 2)
    block = _block_outline(engine)
    lower = design_space.split(design_space.lower_array).positions_m
    upper = design_space.split(design_space.upper_array).positions_m
    views = ((side, "x", 0, "side view (along −Y)"), (top, "y", 1, "top view (along −X)"))

    for ax, axis, col, label in views:
        lo_b, hi_b = block[axis]
        ax.add_patch(
            Rectangle(
                (block["z"][0], lo_b),
                block["z"][1] - block["z"][0],
                hi_b - lo_b,
                facecolor="0.85",
                edgecolor="0.35",
                linewidth=1.2,
                zorder=0,
            )
        )
        for z in engine.throw_z_m:
            if axis == "x":
                ax.add_patch(
                    Rectangle(
                        (
                            z - engine.bore_m / 2,
                            engine.crank_axis_m[0] + engine.rod_length_m - engine.crank_radius_m,
                        ),
                        engine.bore_m,
                        2 * engine.crank_radius_m + 0.5 * engine.bore_m,
                        facecolor="0.7",
                        edgecolor="0.4",
                        zorder=1,
                    )
                )
            else:
                ax.add_patch(
                    Circle(
                        (z, engine.crank_axis_m[1]),
                        engine.bore_m / 2,
                        facecolor="0.7",
                        edgecolor="0.4",
                    )
                )
        ax.axhline(0.0, color="0.45", linestyle="-.", linewidth=0.8, zorder=1)
        ax.plot([0.0], [0.0], marker="+", color="k", markersize=10, zorder=2)
        for i in range(design_space.n_mounts):
            col_index = 0 if axis == "x" else 1
            ax.add_patch(
                Rectangle(
                    (lower[i, 2], lower[i, col_index]),
                    upper[i, 2] - lower[i, 2],
                    upper[i, col_index] - lower[i, col_index],
                    fill=False,
                    edgecolor="0.6",
                    linestyle=":",
                    linewidth=0.8,
                    zorder=1,
                )
            )
        z_lo = min(block["z"][0], float(lower[:, 2].min())) - 0.04
        z_hi = max(block["z"][1], float(upper[:, 2].max())) + 0.04
        v_lo = min(lo_b, float(lower[:, col].min())) - 0.04
        v_hi = max(hi_b, float(upper[:, col].max())) + 0.04
        ax.set_xlim(z_lo, z_hi)
        ax.set_ylim(v_lo, v_hi)
        ax.set_aspect("equal")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("z (m)", fontsize=8)
        ax.set_ylabel(f"{axis} (m)", fontsize=8)
        ax.tick_params(labelsize=7)

    if design is None:
        footer = "no design yet (the first step chooses one)"
    else:
        design = np.asarray(design, dtype=float)
        positions = design_space.split(design).positions_m
        response = steady_state(design, engine, space=design_space)
        t = np.linspace(0.0, response.period_s, n_samples)
        orbits = response.mount_displacements(t)  # (T, n_mounts, 3)
        peaks_um = response.mount_peaks_m * 1e6
        magnification = orbit_magnification(float(response.mount_peaks_m.max()))
        for ax, _, col, _ in views:
            for i, position in enumerate(positions):
                colour = _MOUNT_COLOURS[i % len(_MOUNT_COLOURS)]
                ax.plot(
                    position[2] + magnification * orbits[:, i, 2],
                    position[col] + magnification * orbits[:, i, col],
                    color=colour,
                    linewidth=1.5,
                    zorder=4,
                )
                ax.plot(
                    [position[2]],
                    [position[col]],
                    marker="s",
                    color=colour,
                    markersize=5,
                    markeredgecolor="k",
                    zorder=5,
                )
                ax.annotate(
                    f"M{i + 1}",
                    (position[2], position[col]),
                    xytext=(5, 5),
                    textcoords="offset points",
                    fontsize=8,
                    color=colour,
                    zorder=6,
                )
        bar_m = _nice_below(0.05 / magnification)
        z0, _ = side.get_xlim()
        v0, _ = side.get_ylim()
        side.plot(
            [z0 + 0.02, z0 + 0.02 + magnification * bar_m],
            [v0 + 0.02, v0 + 0.02],
            color="k",
            linewidth=2,
        )
        side.text(z0 + 0.02, v0 + 0.035, f"{bar_m * 1e6:g} µm", fontsize=7)
        mounts = ", ".join(f"M{i + 1} {p:.1f}" for i, p in enumerate(peaks_um))
        footer = (
            f"orbits ×{magnification:g}   D = {peaks_um.max():.1f} µm   (D_i: {mounts} µm)   "
            f"ω = {engine.speed_rad_s:.0f} rad/s"
        )
    fig.suptitle(title, fontsize=10)
    fig.text(0.5, 0.02, footer, ha="center", fontsize=9)
    fig.subplots_adjust(left=0.07, right=0.98, top=0.86, bottom=0.16, wspace=0.25)
    canvas.draw()
    frame = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return frame


def display_available() -> bool:
    """Whether a window can be shown: X11/Wayland on Linux and BSD, always elsewhere."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class HumanViewer:
    """Shows frames in a pyplot window; without a display or an interactive backend, does nothing.

    Doing nothing (rather than warning) keeps ``render_mode="human"`` usable in headless runs such
    as Gymnasium's ``check_env``, which renders every declared mode.
    """

    def __init__(self, fps: float) -> None:
        self._pause = 1.0 / fps
        self._plt: Any = None
        self._image: Any = None
        if display_available():
            import matplotlib.pyplot as plt

            if plt.get_backend().lower() not in _NON_INTERACTIVE:
                self._plt = plt

    def show(self, frame: np.ndarray) -> None:
        if self._plt is None:
            return
        if self._image is None:
            fig = self._plt.figure("mount_env")
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            ax.set_axis_off()
            self._image = ax.imshow(frame)
            self._plt.show(block=False)
        else:
            self._image.set_data(frame)
        self._plt.pause(self._pause)

    def close(self) -> None:
        if self._plt is not None and self._image is not None:
            self._plt.close(self._image.figure)
        self._image = None
