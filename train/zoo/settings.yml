# The project's own settings of `minebrake zoo` (train/zoo.py), kept apart from the RL Zoo
# recipes in hyperparams/ because RL Zoo passes every key it does not know to the algorithm.
#
# recipes: the table's rows: the recipe file in hyperparams/, the RL Zoo algorithm it trains
#   (--algo of rl_zoo3.train) and the label of its row.
# budget_steps: env steps per training run, the same for every algorithm (a recipe's
#   n_timesteps is the same; --timesteps overrides both), steps.
# torch_threads / numba_threads: threads of one run's torch and of the batched env's kernel;
#   1 is fastest on a shared 2-core machine (train/config/*.yaml), threads.
# cases: the held-out benchmark's cases per suite that each model is evaluated on: the quick
#   benchmark and the full one (train.benchmark.DEFAULT_CASES), cases.
# references: controllers evaluated once beside the table's rows on the same cases: the
#   structured learned controller (`default`: PPO setting the slip target of the wheel-slide
#   protection, agents/learned.py), the slip controller and the best fixed torque with the
#   device, bare and under the supervisor where they have one (agents/loading.py specs).
recipes:
  ppo: {algo: ppo, file: ppo.yml, label: PPO}
  sac: {algo: sac, file: sac.yml, label: SAC}
  td3: {algo: td3, file: td3.yml, label: TD3}
  ppo_lstm: {algo: ppo_lstm, file: ppo_lstm.yml, label: RecurrentPPO}
  ppo_lagrangian: {algo: ppo, file: ppo_lagrangian.yml, label: Lagrangian PPO}
budget_steps: 1000000
torch_threads: 1
numba_threads: 1
cases: [20, 100]
references: [default, default-bare, slip, slip-bare, best-fixed+magnet]
