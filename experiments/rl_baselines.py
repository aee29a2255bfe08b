"""RL against its baselines on a wide i4-car family: PPO, SAC (the shipped rl-zoo3
hyperparameters) and a network trained through the physics gradient, five training seeds each,
against the box centre, the nominal best-known design, random search and the untrained policy,
on in-distribution and out-of-distribution test engines with strong per-engine references.

    python experiments/rl_baselines.py [--algorithms ppo,sac] [--train-steps ppo=100000,sac=30000]
        [--physics-evaluations 30000] [--train-seeds 0,1,2,3,4] [--n-test 12]
        [--reference-budget 3000] [--reference-seeds 0,1,2] [--out out/rl-baselines] [--update]

Reference runs and polishes are kept in OUT/runs.jsonl and trained networks in OUT/policies/
(named by what they were trained on); a rerun skips and loads them. Writes OUT/results.md,
OUT/results.json, OUT/learning_curves.png and OUT/profiles.png. The default OUT is git-ignored;
the committed results/rl-baselines is rewritten only with --out results/rl-baselines --update.
See mount_env/benchmark/rl_baselines.py for the definitions.
"""

import sys

from mount_env.benchmark.rl_baselines import main

if __name__ == "__main__":
    sys.exit(main())
