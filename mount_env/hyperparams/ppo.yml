# PPO hyperparameters for rl-zoo3 (https://github.com/DLR-RM/rl-baselines3-zoo), one entry per
# environment id:
#
#   python -m rl_zoo3.train --algo ppo --env mount_env/EngineMount-v0 --gym-packages mount_env \
#       --conf-file mount_env.hyperparams.ppo
#
# (or --conf-file <path of this file>). The keys besides n_envs, n_timesteps, normalize and
# env_kwargs (rl-zoo3's own) are arguments of stable_baselines3.PPO. The EngineMountRandomized-v0
# entry is tuned (below, and results/rl-tuning/); the others are a small starting point, checked
# (tests/test_training_signal.py: their first rollout's rewards vary and none is clipped), not
# tuned.
#
# Shared choices:
# - n_envs 16 with n_steps 64: rollouts of 1024 transitions, split by batch_size 256 into 4
#   minibatches (n_steps * n_envs must be a multiple of batch_size), as in the amortised-design
#   experiment (mount_env/benchmark/amortized.py).
# - normalize: VecNormalize(norm_reward=True) divides each reward by the running standard
#   deviation of the discounted return *without subtracting a mean*, then clips it to ±10. On the
#   default reward (−D in µm, −penalized in N: about −90 for a good paper design, −700 for a
#   typical random one, more with penalties) mean and spread are of the same size, and the
#   rewards it hands on stay within a few units. On reward="log" (about −8.5 ± 0.5 on the car
#   problems) it clips every reward to exactly −10: no signal. So an entry with reward "log"
#   must not normalise rewards; EngineMountRandomized-v0 trains on reward="normalized" (0 at the
#   random median, 1 at the best known) without VecNormalize. mount_env.training_signal checks
#   a rollout before experiments/rl_baselines.py trains. Observations are already in [−1, 1] by
#   construction (log-ratio contexts, normalised designs and log peaks), so they are left as they
#   are (and a constant context, the paper engine's zeros, has no variance).
# - policy_kwargs: log_std_init −1 starts the Gaussian at σ ≈ 0.37 in the [−1, 1] action box,
#   where SB3's default σ = 1 would put most actions on the box's faces; two 64-unit layers suffice
#   for an 8- or 33-dimensional observation.
# - vec_env_wrapper mount_env.sb3.batched: rl-zoo3 builds a DummyVecEnv of single environments,
#   one evaluation per sub-environment and step; batched replaces it by the adapter of
#   mount_env.sb3, one batched evaluation of all 16 per step, giving the same observations,
#   rewards, dones and infos for the same seeds (and the same monitor.csv record), only faster
#   (benchmarks/bench_zoo.py). Delete the line to train on rl-zoo3's DummyVecEnv.
# - n_timesteps 1e5. experiments/rl_baselines.py trains the EngineMountRandomized-v0 entry as it
#   is (results/rl-baselines); the one-seed experiments/amortized.py and
#   experiments/refinement.py train longer with their own settings.

# One design per episode (a contextual bandit): gamma and gae_lambda play no role, since every
# episode ends after one step. learning_rate 1e-3 (as the README's SB3 example): with seed 0, the
# mean episode reward after 3e4 steps was −257 µm, against −442 µm with SB3's 3e-4. env_kwargs
# names the problem (the paper's, also the default); any name of mount_env.problems.names() works,
# here or on the command line: --env-kwargs problem:"'i4-car'".
mount_env/EngineMount-v0:
  env_kwargs:
    problem: paper
  n_envs: 16
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  vec_env_wrapper: mount_env.sb3.batched
  normalize:
    norm_obs: false
    norm_reward: true
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  learning_rate: !!float 1e-3
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64])"

# One design per episode for a randomly drawn engine; the observation is the engine's context, so
# the policy must map engines to designs. Tuned by rl-zoo3's optuna search on the `cars` family
# (results/rl-tuning/ppo-cars.md: `python experiments/tune_rl.py --algo ppo --trials 40`, TPE
# and the median pruner, 5e4 steps per trial scored on 48 fresh engines, trials past a cost cap
# pruned before training; stopped when its time was up, after 19 trials: 8 trained to the end,
# 5 stopped by the median pruner, 5 past the cost cap, 1 interrupted): this is its best trial
# (mean evaluation reward 0.660 against the untuned entry's 0.613, the study's first trial).
# gamma and gae_lambda play no role (every episode is one step); reward="normalized" without
# VecNormalize (see normalize above). n_timesteps 1e5, twice the trials' budget, as before.
mount_env/EngineMountRandomized-v0:
  env_kwargs:
    reward: normalized
  n_envs: 16
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  vec_env_wrapper: mount_env.sb3.batched
  n_steps: 128
  batch_size: 256
  n_epochs: 10
  gamma: 0.9749367563649604
  gae_lambda: 0.9744682407425777
  learning_rate: 0.0016778004123644513
  ent_coef: 7.457712725754454e-05
  clip_range: 0.2
  max_grad_norm: 0.7452783626638304
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh, log_std_init=-2.014120774820374)"

# Bounded moves over max_steps = 20 steps, each rewarded by the new design: a real sequential task.
# gamma 0.99 (horizon ≈ 100 steps) values the whole 20-step episode; gae_lambda 0.95 trades bias
# for variance as usual; n_steps 64 holds three episodes per sub-environment and rollout;
# learning_rate 3e-4 (SB3's default), as in the refinement experiment.
mount_env/EngineMountRefine-v0:
  n_envs: 16
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  vec_env_wrapper: mount_env.sb3.batched
  normalize:
    norm_obs: false
    norm_reward: true
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64])"

# The same task observing its constraint slacks and the fraction of steps left (the 20-step
# horizon is registered as max_episode_steps): the settings of EngineMountRefine-v0.
mount_env/EngineMountRefine-v1:
  n_envs: 16
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  vec_env_wrapper: mount_env.sb3.batched
  normalize:
    norm_obs: false
    norm_reward: true
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[64, 64])"
