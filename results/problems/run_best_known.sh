#!/bin/sh
# The best-known search of every constrained problem (issue 12): 8 IPOP-CMA-ES starts per problem,
# constrained through pycma's augmented Lagrangian. Resumable: finished starts are kept in
# results/best_known_runs.jsonl and are not rerun. One worker, so that the machine's other core stays free.
cd "$(dirname "$0")/../.." || exit 1
run() { .venv/bin/python experiments/best_known.py --no-progress --workers 1 --starts 8 "$@"; }
run --problem paper-admissible --budget 50000
run --problem i3-car --budget 150000
run --problem v6-60 --budget 150000
run --problem i4-car --budget 100000
run --problem i4-car-robust --budget 50000
