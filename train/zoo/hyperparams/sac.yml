# SAC (Stable-Baselines3) learning the torque and the magnet end to end from `sensors`. RL Zoo
# format; trains unmodified with
#   python -m rl_zoo3.train --algo sac --env MineTrainBraking-v2 --gym-packages envs \
#     --conf-file train/zoo/hyperparams/sac.yml --eval-freq -1
# (RL Zoo builds its evaluation env without a recipe's env_kwargs, from --eval-env-kwargs
# only: that env would have the `full` observation and the first evaluation fail. --eval-freq
# -1 leaves it out, as minebrake zoo does (it evaluates on the benchmark); to keep it, pass
# --eval-env-kwargs observation:"'sensors'" reward_weights:"dict(stop_margin=100.0)".)
# Sources: train/config/sac.yaml (the project's SAC) for every learner value, which follow RL
# Zoo's SAC of BipedalWalker-v3 (learning rate 7.3e-4, buffer 3e5, batch 256, tau 0.02, automatic
# entropy, 10000 -> 5000 random steps first) with a longer horizon (gamma 0.995: the reward comes
# at the end of 50-400 steps) and a small initial action std (log_std_init -2) so that early
# actions do not lock the wheels; train_freq 8 / gradient_steps 4 count steps of the 4-env
# VecEnv (one gradient step per 8 env steps). env_kwargs: the `sensors` observation and the
# reward every recipe shares (ppo.yml). n_timesteps: the table's budget (the file's 2e5 raised to
# the same 1e6 as every algorithm). Threads: ../settings.yml.
MineTrainBraking-v2:
  n_envs: 4
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: !!float 7.3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  gamma: 0.995
  tau: 0.02
  train_freq: 8
  gradient_steps: 4
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[128, 128], log_std_init=-2.0)"
  env_kwargs:
    observation: sensors
    reward_weights:
      stop_margin: 100.0
