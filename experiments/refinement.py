"""Sequential refinement: a PPO policy that improves a random start design in K steps against
CMA-ES and Powell started from the same designs.

    python experiments/refinement.py [--problem i4-car] [--steps 10] [--max-step 0.2]
        [--train-steps ppo=800000] [--n-envs 16] [--test-starts 20]
        [--budget-multiples 1,2,5,10,30] [--baseline-seeds 3] [--out out/refinement] [--update]
    python experiments/refinement.py --verify [--out results/refinement]

Baseline runs are kept in OUT/runs.jsonl and the trained policy in OUT/policies/ (named by what
it was trained on); a rerun skips and loads them. Writes OUT/results.md, OUT/results.json and
OUT/value_vs_budget.png. The default OUT is git-ignored; the committed results/refinement is
rewritten only with --out results/refinement --update. See mount_env/benchmark/refinement.py for
the definitions.
"""

import sys

from mount_env.benchmark.refinement import main

if __name__ == "__main__":
    sys.exit(main())
