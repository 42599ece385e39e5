# TD3 (Stable-Baselines3) learning the torque and the magnet end to end from `sensors`. RL Zoo
# format; trains unmodified with
#   python -m rl_zoo3.train --algo td3 --env MineTrainBraking-v2 --gym-packages envs \
#     --conf-file train/zoo/hyperparams/td3.yml --eval-freq -1
# (RL Zoo builds its evaluation env without a recipe's env_kwargs, from --eval-env-kwargs
# only: that env would have the `full` observation and the first evaluation fail. --eval-freq
# -1 leaves it out, as minebrake zoo does (it evaluates on the benchmark); to keep it, pass
# --eval-env-kwargs observation:"'sensors'" reward_weights:"dict(stop_margin=100.0)".)
# Sources: train/config/td3.yaml (the project's TD3) for every learner value: RL Zoo's TD3 of the
# continuous-control envs (learning rate 1e-3, Gaussian action noise of std 0.1: RL Zoo's
# noise_type / noise_std, the project file's action_noise_std) with the project's horizon
# (gamma 0.995), a 3e5 buffer, batch 256, 5000 random steps first and one gradient step per
# 8 env steps (train_freq 8 / gradient_steps 4 over 4 envs); a smaller net than RL Zoo's
# [400, 300] (the observation has 17 entries). env_kwargs: the `sensors` observation and the
# shared reward (ppo.yml). n_timesteps: the table's budget (the file's 2e5 raised to 1e6).
MineTrainBraking-v2:
  n_envs: 4
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=False)"
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  gamma: 0.995
  tau: 0.005
  train_freq: 8
  gradient_steps: 4
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[128, 128])"
  env_kwargs:
    observation: sensors
    reward_weights:
      stop_margin: 100.0
