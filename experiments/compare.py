"""Benchmark every registered optimiser on every problem of the suite: tables and plots.

    python experiments/compare.py [--problems paper,i4-car,...] [--optimizers "aca,cmaes,..."]
        [--budget-per-dim 20 | --budget N] [--seeds 5] [--out out/suite] [--update] [--workers N]
        [--scheduler tcp://HOST:PORT] [--connect-timeout 10] [--worker-timeout 60] [--fresh]
    python experiments/compare.py --env mount_env/EngineMount-v0 [--budget 2000] ...
    python experiments/compare.py --problem NAME ...
    python experiments/compare.py --verify results/suite [--verify-out DIR] [--workers N] ...

Without --env or --problem it runs the suite (every registered problem, or --problems) into
out/suite; with one of them, one target into out/compare (both git-ignored; the committed
results/suite and results/compare are rewritten only with --out results/... --update).
Finished runs are kept in OUT/runs.jsonl; a rerun skips them. The tables (results.md/.csv, the
plots) depend only on the runs; wall times go to timings.md/.csv. See --help for every flag.
"""

import sys

from mount_env.benchmark.comparison import main

if __name__ == "__main__":
    sys.exit(main())
