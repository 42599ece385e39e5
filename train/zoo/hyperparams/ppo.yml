# PPO (Stable-Baselines3) learning the torque and the magnet end to end from `sensors`, what a
# locomotive measures. RL Zoo format; trains unmodified with
#   python -m rl_zoo3.train --algo ppo --env MineTrainBraking-v2 --gym-packages envs \
#     --conf-file train/zoo/hyperparams/ppo.yml --eval-freq -1
# (RL Zoo builds its evaluation env without a recipe's env_kwargs, from --eval-env-kwargs
# only: that env would have the `full` observation and the first evaluation fail. --eval-freq
# -1 leaves it out, as minebrake zoo does (it evaluates on the benchmark); to keep it, pass
# --eval-env-kwargs observation:"'sensors'" reward_weights:"dict(stop_margin=100.0)".)
# Sources: every value is train/config/ppo.yaml's (the project's PPO for this env: episodes of
# 50-400 control steps with the reward mostly at their end, hence gamma 0.998 and rollouts of
# 16 envs x 256 steps; a small initial action std, log_std_init -1, keeps early exploration from
# locking the wheels on every step); env_kwargs choose the `sensors` observation, and the
# stop-margin weight 100 of that file (envs.config.DEFAULT_REWARD_WEIGHTS: 20) is shared by every
# recipe, so the algorithms differ only in the learner. n_timesteps: the table's budget, the
# same for every algorithm. The project's own settings (threads) are in ../settings.yml.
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
  env_kwargs:
    observation: sensors
    reward_weights:
      stop_margin: 100.0
