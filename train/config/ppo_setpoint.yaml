# PPO for the learned slip-target controller (agents/learned.py, `--controller slip-setpoint`):
# the policy sees 4 control steps of the `sensors` observation and the estimated slips, and
# sets the slip target of each axle's wheel-slide protection every 0.1 s. The env settings
# (observation="sensors", per_axle=True) come from agents.learned.ENV_KWARGS.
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
  # a larger reward for the margin left to the 40 m mark pulls the targets toward the peak,
  # a larger lock-up penalty (300 per second) keeps them off the far side of it;
  # the default randomization, with masses from 0 t (a locomotive alone) instead of 20 t
  # the sensors randomized per episode over the typical ranges of the sensor model
  # (envs.sensors.SENSOR_PARAMETERS), and in half the episodes one sensor fault of a random
  # kind, channel and start (envs.sensors.draw_fault): the controller learns on the readings
  # the supervisor repairs
  env_kwargs: "dict(reward_weights=dict(stop_margin=100.0, lock=300.0), randomize=dict(slope_permille=(0.0, 50.0), mass_t=(0.0, 250.0), rail=['dry', 'wet', 'dirty', 'sanded'], speed_m_s=(1.5, 4.5), device_available=[True, True, True, False]), sensor_randomization=dict(wheel_teeth=(40, 120), wheel_window_s=(0.01, 0.04), wheel_timer_s=(1e-06, 0.0001), wheel_jitter=(0.0, 0.01), wheel_noise_m_s=(0.0, 0.05), wheel_diameter_error=(0.0, 0.03), radar_noise_m_s=(0.0, 0.05), radar_bias=(-0.03, 0.03), radar_bias_spread=(0.0, 0.03), radar_period_s=(0.02, 0.2), radar_min_speed_m_s=(0.1, 0.3), radar_dropout=(0.0, 0.05), accel_noise_m_s2=(0.0, 0.02), accel_bias_m_s2=(0.0, 0.05), torque_noise_nm=(0.0, 20.0), latency_s=(0.0, 0.03)), fault_randomization=dict(probability=0.5, start_s=(0.0, 5.0)))"
  # the safety supervisor in the loop, as the controller is deployed (agents.supervisor)
  supervised: true
  # privileged training signals (agents.learned.SetpointVecEnv; the shipped policy reads
  # only the sensors): a dense reward for targets near the true adhesion peak, minus
  # `peak_shaping` ln(target / peak)^2 per step, and the oracle's return of each episode's
  # scenario subtracted at its end (a baseline: most of the spread between scenarios goes)
  peak_shaping: 0.5
  # a target above the peak counts this many times one as far below it (1: symmetric, round
  # 7's seeds; 3, the shipped seeds since round 10, gained 0.2 points over six seeds on the
  # development set, with more runs to the 50 m cap on noisy sensors: docs/benchmark.md,
  # rounds 9 and 10)
  peak_shaping_above: 3.0
  oracle_baseline: true
  # no model selection: the evaluation reward on the 40 selection scenarios stays within
  # noise while the policy learns the rail (the peak matters on a few of them), and picked
  # early, anchor-like checkpoints; the final model is shipped
  eval_freq: 0
  torch_threads: 1
  numba_threads: 1
