"""An engine preset's cylinder-pressure cycle and its excitation spectrum in half orders, as PNGs.

    python experiments/plot_engines.py [--engine i4-car] [--out out/engines] [--update]

Writes ``<out>/<engine>-pressure.png``: cylinder pressure (bar) over crank angle from firing
TDC, the preset's samples and the model's pressure, their trigonometric interpolant truncated at
half order 24 (docs/model.md §10); and ``<out>/<engine>-spectrum.png``: the amplitude |F_h| of
each force and moment component at half order h (frequency h ω / 2) at the preset's reference
speed and lead angles 0, from ``mount_env.excitation.force_spectrum``. The plots depend on
nothing but the preset, so a rerun rewrites the same pictures.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from mount_env import ENGINES
from mount_env._help import HelpFormatter
from mount_env.benchmark.jobs import out_path
from mount_env.benchmark.outputs import add_update_flag, default_out, resolve_out
from mount_env.benchmark.store import atomic_output
from mount_env.excitation import force_spectrum

DEFAULT_ENGINE = "i4-car"
DEFAULT_OUT = default_out("engines")
"""Git-ignored; the committed pictures in results/engines are rewritten with ``--update``."""
_COMPONENTS = (("x", "F_x"), ("y", "F_y"), ("z", "F_z"))


def _figure(width: float, height: float, rows: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(figure)
    axes = [figure.add_subplot(rows, 1, i + 1) for i in range(rows)]
    return figure, axes


def _save(figure, path: Path) -> None:
    # No software tag in the PNG, so that the bytes depend on the picture alone.
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format="png", metadata={"Software": None})


def plot_pressure(name: str, path: Path) -> None:
    """Samples and interpolant of the preset's cycle, θ from −360° to 360° (firing TDC at 0)."""
    cycle = ENGINES[name].pressure_cycle
    samples = np.asarray(cycle.samples_pa) / 1e5
    theta = np.arange(samples.size) * 720.0 / samples.size
    theta = np.where(theta >= 360.0, theta - 720.0, theta)
    order = np.argsort(theta)
    dense = np.linspace(-360.0, 360.0, 2881)
    model = cycle.pressure_pa(np.radians(dense)) / 1e5
    peak = int(np.argmax(samples))

    figure, (axis,) = _figure(7.0, 4.2)
    axis.plot(theta[order], samples[order], ".", markersize=2.5, color="0.45", label="samples")
    axis.plot(dense, model, "-", linewidth=1.2, color="C0", label="interpolant, half orders ≤ 24")
    axis.annotate(
        f"peak {samples[peak]:.1f} bar at {theta[peak]:.0f}°",
        xy=(theta[peak], samples[peak]),
        xytext=(60.0, samples[peak] * 0.9),
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    axis.set_xlim(-360.0, 360.0)
    axis.set_xticks(np.arange(-360, 361, 90))
    axis.set_xlabel("crank angle after firing TDC (deg)")
    axis.set_ylabel("cylinder pressure (bar)")
    axis.set_title(f"{name}: four-stroke cylinder pressure (docs/model.md §10)")
    axis.grid(True, linewidth=0.4, alpha=0.5)
    axis.legend(loc="upper left")
    figure.tight_layout()
    _save(figure, path)


def plot_spectrum(name: str, path: Path) -> None:
    """Bar chart of |F_h| per half order: forces (N) above, moments about the mass centre below."""
    from matplotlib.patches import Patch

    engine = ENGINES[name]
    half_orders, spectrum, _ = force_spectrum(engine, np.zeros(engine.n_cylinders))
    half_orders = np.asarray(half_orders)
    amplitude = np.abs(np.asarray(spectrum))
    floor = 1e-9 * amplitude.max()  # below this a component is rounding noise, not drawn
    rpm = engine.speed_rad_s * 60.0 / (2.0 * math.pi)

    figure, axes = _figure(8.0, 6.0, rows=2)
    width = 0.27
    for row, (axis, unit, offset) in enumerate(
        zip(axes, ("force (N)", "moment (N m)"), (0, 3), strict=True)
    ):
        handles = []
        for k, (axis_name, _) in enumerate(_COMPONENTS):
            values = amplitude[:, offset + k]
            keep = values > floor
            label = f"{'F' if row == 0 else 'M'}_{axis_name}" + ("" if keep.any() else " (none)")
            axis.bar(half_orders[keep] + (k - 1) * width, values[keep], width, color=f"C{k}")
            handles.append(Patch(color=f"C{k}", label=label))
        axis.set_yscale("log")
        axis.set_ylabel(f"|F_h|, {unit}")
        axis.set_xticks(half_orders)
        axis.tick_params(axis="x", labelsize=7)
        axis.grid(True, axis="y", linewidth=0.4, alpha=0.5)
        axis.legend(handles=handles, loc="upper right", ncol=3, fontsize=8)
    axes[-1].set_xlabel("half order h (frequency h·ω/2; engine order h/2)")
    axes[0].set_title(f"{name}: excitation spectrum at {rpm:.0f} rpm, lead angles 0")
    figure.tight_layout()
    _save(figure, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        formatter_class=HelpFormatter, prog="experiments/plot_engines.py", description=__doc__
    )
    parser.add_argument(
        "--engine",
        default=DEFAULT_ENGINE,
        help=f"a preset with a pressure cycle (default "
        f"{DEFAULT_ENGINE}); one of {', '.join(ENGINES)}",
    )
    parser.add_argument(
        "--out",
        type=out_path,
        default=DEFAULT_OUT,
        help=f"output folder (default {DEFAULT_OUT}; the committed results/engines needs --update)",
    )
    add_update_flag(parser)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        args.out = resolve_out(args.out, DEFAULT_OUT, args.update)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.engine not in ENGINES:
        print(
            f"error: --engine {args.engine!r} is not a preset; known: {', '.join(ENGINES)}",
            file=sys.stderr,
        )
        return 2
    if ENGINES[args.engine].pressure_cycle is None:
        with_cycle = [name for name, e in ENGINES.items() if e.pressure_cycle is not None]
        print(
            f"error: --engine {args.engine!r} has no pressure cycle to plot; presets with one: "
            f"{', '.join(with_cycle)}",
            file=sys.stderr,
        )
        return 2
    if args.out.exists() and not args.out.is_dir():
        print(f"error: --out {args.out}: is a file; give a folder", file=sys.stderr)
        return 2
    pressure = args.out / f"{args.engine}-pressure.png"
    spectrum = args.out / f"{args.engine}-spectrum.png"
    plot_pressure(args.engine, pressure)
    plot_spectrum(args.engine, spectrum)
    print(f"wrote {pressure} and {spectrum}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
