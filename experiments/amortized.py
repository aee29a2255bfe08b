"""Amortised design across engines: PPO and SAC trained once over a family of engines against
per-engine CMA-ES and random search on held-out engines.

    python experiments/amortized.py [--problems i4-car | --problems cars] [--algorithms ppo,sac]
        [--train-steps ppo=200000,sac=50000] [--n-envs 16] [--train-seed 0] [--test-engines 20]
        [--budgets 1,10,30,100,300,1000,3000] [--baseline-seeds 3] [--out out/amortized]
        [--update]
    python experiments/amortized.py --verify [--out out/amortized]

A quick one-seed study with anytime curves per held-out engine. Baseline runs are kept in
OUT/runs.jsonl and trained policies in OUT/policies/ (named by what they were trained on); a
rerun skips and loads them. Writes OUT/results.md, OUT/results.json and OUT/value_vs_budget.png
under the git-ignored OUT. The committed results/amortized and results/amortized-cars are the
family studies of experiments/rl_baselines.py (five seeds per algorithm, strong references, the
physics-gradient baseline, IQMs with intervals). See mount_env/benchmark/amortized.py for the
definitions (median run, break-even, amortisation).
"""

import sys

from mount_env.benchmark.amortized import main

if __name__ == "__main__":
    sys.exit(main())
