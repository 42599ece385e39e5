# PPO for MineTrainBraking-v2 (RL Baselines3 Zoo layout: env id -> hyperparameters).
# Tuned on this env: episodes last 50-400 control steps of 0.1 s and the reward comes
# mostly at the end (stop bonus), hence the long horizon (gamma 0.998: a 26 s stop still
# sees 0.6 of its bonus) and rollouts of 16 envs x 256 steps; a small initial action std
# keeps early exploration from locking the wheels on every step; the learning rate decays
# linearly (lin_) to settle the policy. 1e6 steps take about 5 minutes on 2 cores.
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
  # a larger reward for the margin left to the 40 m mark pulls the policy toward the adhesion peak
  env_kwargs: "dict(reward_weights=dict(stop_margin=100.0))"
  eval_freq: 50000
  torch_threads: 1
  numba_threads: 1  # threads of the batched kernel; 1 is fastest on a shared 2-core box
