#!/bin/sh
# The best-known searches behind mount_env/problems/data/best_known.json (issue 12): 8 IPOP-CMA-ES starts per
# problem, constrained through pycma's augmented Lagrangian, at the budgets of
# mount_env.benchmark.best_known.BUDGETS where the search was rerun longer. Resumable: finished
# starts are kept in results/best_known_runs.jsonl and are not rerun. One worker leaves a core free.
cd "$(dirname "$0")/../.." || exit 1
run() { .venv/bin/python experiments/best_known.py --no-progress --workers 1 --starts 8 "$@"; }
run --problem paper-admissible --budget 60000
run --problem i4-car --budget 50000
run --problem i3-car --budget 150000
run --problem v6-60 --budget 150000
run --problem i4-car-robust --budget 25000
run --env mount_env/EngineMount-v0 --budget 40000
.venv/bin/python experiments/calibrate_problems.py --best-known \
    --problems paper-admissible,i4-car,i3-car,v6-60,i4-car-robust
