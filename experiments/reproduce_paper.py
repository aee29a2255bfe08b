"""Reproduce the paper's experiment (docs/model.md §8, GitHub issue 5): Figs 6–10 and Table 4.

    python experiments/reproduce_paper.py [--budget 2000] [--seeds 3] [--runs 5]
        [--out out/paper] [--update] [--workers N] [--scheduler tcp://HOST:PORT]
        [--connect-timeout 10] [--worker-timeout 60] [--fresh] [--no-progress]
    python experiments/reproduce_paper.py --verify results/paper [--verify-out DIR] [--workers N]

The P_c × P_m sweep and the repeated runs of ``aca`` and ``aca-sym``, resumable through
OUT/runs.jsonl; writes OUT/paper.md and the plots. The logic is mount_env.benchmark.paper; see
--help for every flag.
"""

import sys

from mount_env.benchmark.paper import main

if __name__ == "__main__":
    sys.exit(main())
