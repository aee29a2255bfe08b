"""A long multi-start search for the best known value of every problem, of some, or of an env.

    python experiments/best_known.py [--problem NAME ...] [--env mount_env/EngineMount-v0]
        [--budget N] [--starts 8] [--report] [--out mount_env/problems/data/best_known.json]
        [--force] [--workers N] [--scheduler tcp://HOST:PORT]
    python experiments/best_known.py --verify [--out mount_env/problems/data/best_known.json]

Without --env or --problem: every registered problem but `paper` (whose best known is the
entry of its environment, --env mount_env/EngineMount-v0), each with its own budget. A stored
entry is replaced only by a better one (or with --force). Resumable through
best_known_runs.jsonl (in results/ for the default --out; new runs go to out/best_known/ while
--out is committed). The logic is mount_env.benchmark.best_known; see --help for every flag.
"""

import sys

from mount_env.benchmark.best_known import main

if __name__ == "__main__":
    sys.exit(main())
