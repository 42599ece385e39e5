# Lagrangian PPO on the env's cost (train/lagrangian.py): PPO on the reward with its lock-up
# weight set to 0, minus a multiplier times info["cost"] (1 per control step with a wheel
# locked), the multiplier raised or lowered after every rollout by dual ascent toward the cost
# limit (mean locked control steps per episode). RL Zoo format; trains unmodified with
#   python -m rl_zoo3.train --algo ppo --env MineTrainBraking-v2 --gym-packages envs \
#     --conf-file train/zoo/hyperparams/ppo_lagrangian.yml --eval-freq -1
# (RL Zoo builds its evaluation env without a recipe's env_kwargs, from --eval-env-kwargs
# only: that env would have the `full` observation and the first evaluation fail. --eval-freq
# -1 leaves it out, as minebrake zoo does (it evaluates on the benchmark); to keep it, pass
# --eval-env-kwargs observation:"'sensors'" reward_weights:"dict(stop_margin=100.0, lock=0.0)".)
# Sources: every learner value is ppo.yml's; the cost limit 1.0 (0.1 s of lock-up per episode)
# and the multiplier's step 0.02 (reward per locked step, per locked step over the limit;
# the env's own lock-up weight is 2 per locked step) are train/lagrangian.py's defaults,
# stated here; the multiplier starts at 0. RL Zoo applies vec_env_wrapper to its evaluation
# env too, whose multiplier stays at its start.
MineTrainBraking-v2:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.998
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
  vec_env_wrapper:
    - train.lagrangian.LagrangianVecEnv:
        cost_limit: 1.0
        multiplier_lr: 0.02
        multiplier_init: 0.0
  callback:
    - train.lagrangian.DualAscentCallback
  env_kwargs:
    observation: sensors
    reward_weights:
      stop_margin: 100.0
      lock: 0.0
