"""RL against its baselines on wide engine families: PPO, SAC (the shipped rl-zoo3
hyperparameters) and a network trained through the physics gradient, five training seeds each,
against the box centre, the nominal best-known design, random search and the untrained policy,
on in-distribution and out-of-distribution test engines with strong per-engine references.

    python experiments/rl_baselines.py [--family i4-car | --family cars] [--algorithms ppo,sac]
        [--train-steps ppo=100000,sac=15000] [--physics-evaluations 30000]
        [--train-seeds 0,1,2,3,4] [--n-test 12] [--reference-budget 3000]
        [--reference-seeds 0,1,2] [--out out/rl-baselines-FAMILY] [--update]
    python experiments/rl_baselines.py --verify [--out results/amortized]
    python experiments/rl_baselines.py --table results/amortized,results/amortized-cars
        [--out out/rl-baselines] [--update]

A family study keeps its reference runs and polishes in OUT/runs.jsonl and its trained networks
in OUT/policies/ (named by what they were trained on); a rerun skips and loads them. It writes
OUT/results.md, OUT/results.json, OUT/learning_curves.png and OUT/profiles.png. --table gathers
family studies into one table (OUT/results.md and OUT/results.json). The default OUTs are
git-ignored; the committed family studies (results/amortized: i4-car, results/amortized-cars:
cars) and their table (results/rl-baselines) are rewritten only with --update. See
mount_env/benchmark/rl_baselines.py for the definitions.
"""

import sys

from mount_env.benchmark.rl_baselines import main

if __name__ == "__main__":
    sys.exit(main())
