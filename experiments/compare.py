"""Evaluate the paper's five Table 4 designs under MODEL.md's model and print them.

This is the placeholder main job until the optimiser benchmark lands.
"""

from __future__ import annotations

from mount_env import PAPER_DESIGNS, evaluate
from mount_env.design import PAPER_TABLE_4_D_UM


def main() -> None:
    import numpy as np

    names = list(PAPER_DESIGNS)
    result = evaluate(np.stack([PAPER_DESIGNS[n] for n in names]))
    print("| design | D_1 (µm) | D_2 (µm) | D_3 (µm) | D (µm) | paper D (µm) | f_1 (Hz) |")
    print("|---|---|---|---|---|---|---|")
    for i, name in enumerate(names):
        peaks = result.mount_peaks_m[i] * 1e6
        print(
            f"| {name} | {peaks[0]:.2f} | {peaks[1]:.2f} | {peaks[2]:.2f} | "
            f"{result.peak_m[i] * 1e6:.2f} | {PAPER_TABLE_4_D_UM[name]:.2f} | "
            f"{result.natural_frequencies_hz[i, 0]:.3f} |"
        )


if __name__ == "__main__":
    main()
