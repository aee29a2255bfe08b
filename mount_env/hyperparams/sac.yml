# SAC hyperparameters for rl-zoo3 (https://github.com/DLR-RM/rl-baselines3-zoo), one entry per
# environment id:
#
#   python -m rl_zoo3.train --algo sac --env mount_env/EngineMount-v0 --gym-packages mount_env \
#       --conf-file mount_env.hyperparams.sac
#
# (or --conf-file <path of this file>). The keys besides n_envs, n_timesteps, normalize and
# env_kwargs (rl-zoo3's own) are arguments of stable_baselines3.SAC. The EngineMountRandomized-v0
# entry is tuned (below, and results/rl-tuning/); the others are a small starting point, checked
# (tests/test_training_signal.py), not tuned.
#
# Shared choices:
# - n_envs 4 with train_freq 1 and gradient_steps -1: one gradient step per transition collected
#   (4 per vector step), as in the amortised-design experiment (mount_env/benchmark/amortized.py);
#   fewer sub-environments than PPO because SAC learns from its replay buffer, not from rollouts.
# - n_timesteps 3e4 and buffer_size 3e4: SAC reuses every transition, so it needs fewer than PPO's
#   1e5; the buffer keeps the whole run.
# - learning_starts 1000: a thousand random designs fill the buffer before the first update.
# - normalize: VecNormalize(norm_reward=True) scales rewards by the running standard deviation of
#   the return without centring them and clips them to ±10: fine on the default reward (−D in µm,
#   −penalized in N), fatal on reward="log" (every reward clipped to −10; see ppo.yml).
#   EngineMountRandomized-v0 trains on reward="normalized" without it. Observations are already
#   in [−1, 1] and are left as they are.
# - net_arch [64, 64] for actor and critics: the observation has 8 or 33 entries.
# - no vec_env_wrapper but on EngineMountRandomized-v0: on a fixed problem SAC's gradient step per
#   transition sets its speed, and the batched adapter (vec_env_wrapper: mount_env.sb3.batched,
#   as in ppo.yml) gains nothing measurable with 4 sub-environments (benchmarks/bench_zoo.py);
#   on the family every step is a reset that draws a new engine, which the adapter batches
#   (benchmarks/bench_zoo.py --algo sac --env-id mount_env/EngineMountRandomized-v0), and the
#   RL table (experiments/rl_baselines.py) trains on the adapter in any case.
# With seed 0 on EngineMount-v0 the mean episode reward went from −740 µm (the random designs of
# learning_starts) to −495 µm after 6e3 steps. Add --log-interval 1000 to the command: SB3's SAC
# logs every 4 episodes, and these episodes are one step long.

# One design per episode (a contextual bandit): every transition is terminal, so the critic's
# target is the reward itself and gamma plays no role. env_kwargs names the problem (the paper's,
# also the default); any name of mount_env.problems.names() works, here or with
# --env-kwargs problem:"'i4-car'".
mount_env/EngineMount-v0:
  env_kwargs:
    problem: paper
  n_envs: 4
  n_timesteps: !!float 3e4
  policy: MlpPolicy
  normalize:
    norm_obs: false
    norm_reward: true
  buffer_size: 30000
  learning_starts: 1000
  batch_size: 256
  train_freq: 1
  gradient_steps: -1
  learning_rate: !!float 3e-4
  tau: 0.005
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64])"

# One design per episode for a randomly drawn engine. Tuned by rl-zoo3's optuna search on the
# `cars` family (results/rl-tuning/sac-cars.md: `python experiments/tune_rl.py --algo sac
# --trials 30 --startup 4`, TPE and the median pruner, 1.5e4 steps per trial scored on 48 fresh
# engines, one gradient step per transition, trials past a cost cap pruned before training;
# stopped when its time was up, after 8 trials: 4 trained to the end, 3 past the cost cap, 1
# interrupted): this is its best trial (mean evaluation reward 0.478 against 0.244 for the
# untuned entry at the same data ratio, the study's first trial; the box centre scores about
# 0.28). n_timesteps 1.5e4, the budget it was tuned at (each step is a reset that draws a new
# engine, and 3e4 steps of this network took over 15 minutes here). gamma plays no role (every
# transition is terminal); reward="normalized" without VecNormalize (see normalize above).
mount_env/EngineMountRandomized-v0:
  env_kwargs:
    reward: normalized
  n_envs: 4
  n_timesteps: !!float 1.5e4
  policy: MlpPolicy
  vec_env_wrapper: mount_env.sb3.batched
  buffer_size: 30000
  learning_starts: 1000
  batch_size: 256
  train_freq: 7
  gradient_steps: 28
  gamma: 0.9996202311287044
  learning_rate: 1.756668390776085e-05
  tau: 0.040370252839492984
  ent_coef: auto_0.00899
  policy_kwargs: "dict(net_arch=[400, 300], log_std_init=-2.261012337447609)"

# Bounded moves over max_steps = 20 steps: gamma 0.99 (horizon ≈ 100 steps) values the whole
# episode; the rest as above.
mount_env/EngineMountRefine-v0:
  n_envs: 4
  n_timesteps: !!float 3e4
  policy: MlpPolicy
  normalize:
    norm_obs: false
    norm_reward: true
  buffer_size: 30000
  learning_starts: 1000
  batch_size: 256
  train_freq: 1
  gradient_steps: -1
  gamma: 0.99
  learning_rate: !!float 3e-4
  tau: 0.005
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64])"

# EngineMountRefine-v0 observing its constraint slacks and the fraction of steps left: the same
# settings.
mount_env/EngineMountRefine-v1:
  n_envs: 4
  n_timesteps: !!float 3e4
  policy: MlpPolicy
  normalize:
    norm_obs: false
    norm_reward: true
  buffer_size: 30000
  learning_starts: 1000
  batch_size: 256
  train_freq: 1
  gradient_steps: -1
  gamma: 0.99
  learning_rate: !!float 3e-4
  tau: 0.005
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64])"
