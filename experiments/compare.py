"""Benchmark every registered optimiser on the same environment: tables and plots.

    python experiments/compare.py [--optimizers aca,cmaes,...] [--budget 2000] [--seeds 5]
        [--env mount_env/EngineMount-v0] [--out results/compare] [--workers N]
        [--scheduler tcp://HOST:PORT] [--fresh]

Finished runs are kept in OUT/runs.jsonl; a rerun skips them. See --help for every flag.
"""

import sys

from optimizers.benchmark.comparison import main

if __name__ == "__main__":
    sys.exit(main())
