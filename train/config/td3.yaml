# TD3 for MineTrainBraking-v2 (RL Baselines3 Zoo layout).
MineTrainBraking-v2:
  n_envs: 4
  n_timesteps: !!float 2e5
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
  action_noise_std: 0.1
  policy_kwargs: "dict(net_arch=[128, 128])"
  eval_freq: 20000
  torch_threads: 1
  numba_threads: 1  # threads of the batched kernel; 1 is fastest on a shared 2-core box
