# RecurrentPPO (sb3-contrib, RL Zoo's `ppo_lstm`) learning the torque and the magnet end to end
# from `sensors`, with an LSTM that can carry what one observation does not show (the rail's
# adhesion felt over the last steps). RL Zoo format; trains unmodified with
#   python -m rl_zoo3.train --algo ppo_lstm --env MineTrainBraking-v2 --gym-packages envs \
#     --conf-file train/zoo/hyperparams/ppo_lstm.yml --eval-freq -1
# (RL Zoo builds its evaluation env without a recipe's env_kwargs, from --eval-env-kwargs
# only: that env would have the `full` observation and the first evaluation fail. --eval-freq
# -1 leaves it out, as minebrake zoo does (it evaluates on the benchmark); to keep it, pass
# --eval-env-kwargs observation:"'sensors'" reward_weights:"dict(stop_margin=100.0)".)
# Sources: the rollout, horizon and optimiser of ppo.yml (the project's PPO); the recurrent
# network of RL Zoo's ppo_lstm recipes for continuous control (BipedalWalker-v3,
# PendulumNoVel-v1: ortho_init False, ReLU, an LSTM of 64 units for the actor and one for the
# critic, one hidden layer of 64 after it) with the project's log_std_init -1. env_kwargs: the
# `sensors` observation and the shared reward (ppo.yml).
MineTrainBraking-v2:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpLstmPolicy'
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
  policy_kwargs: "dict(ortho_init=False, activation_fn=nn.ReLU, lstm_hidden_size=64, enable_critic_lstm=True, net_arch=dict(pi=[64], vf=[64]), log_std_init=-1.0)"
  env_kwargs:
    observation: sensors
    reward_weights:
      stop_margin: 100.0
