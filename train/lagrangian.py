"""A Lagrangian PPO on the env's cost: an SB3 VecEnv wrapper and a callback, not a fork.

The constrained problem: maximise the return of the reward with its lock-up weight set to 0
(``reward_weights=dict(lock=0.0)``, `envs.config.DEFAULT_REWARD_WEIGHTS`), subject to the
mean episode cost staying at or under a stated limit. The cost is the env's
``info["cost"]``: 1 for each control step (0.1 s) in which a wheel is locked
(`envs.rules.is_locked`), so an episode's cost is its number of locked control steps.

:class:`LagrangianVecEnv` hands the learner the reward minus ``multiplier`` times the cost of
every step, counts each episode's cost and holds the multiplier; :class:`DualAscentCallback`
updates the multiplier after every rollout by projected dual ascent,

    multiplier <- max(0, multiplier + multiplier_lr * (mean episode cost - cost_limit)),

over the episodes that ended since the last update (no update without one), and logs the
multiplier, the mean episode cost and the limit (``lagrangian/*`` in TensorBoard).

RL Zoo builds both from the shipped recipe (``train/zoo/hyperparams/ppo_lagrangian.yml``:
``vec_env_wrapper`` and ``callback``); the wrapper sits under ``VecNormalize``, so the
normalised reward is the penalised one, and over the env's monitor, so the logged episode
return is the env's own reward (lock-up weight 0).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

#: the cost limit: mean locked control steps per episode (1: 0.1 s of a wheel locked)
COST_LIMIT = 1.0
#: the multiplier's step: reward per locked control step, per locked step over the limit
MULTIPLIER_LR = 0.02
#: the multiplier at the start (reward per locked control step); the env's own lock-up weight
#: is 20 per second, 2 per control step
MULTIPLIER_INIT = 0.0


def _number(name: str, value: Any, positive: bool = False) -> float:
    """A finite number >= 0 (> 0 when `positive`), else a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (positive and v == 0.0):
        raise ValueError(f"{name} must be a finite number {'> 0' if positive else '>= 0'}, "
                         f"got {value!r}")
    return v


def lock_weight(venv: VecEnv) -> float:
    """The lock-up weight of the reward of the env under `venv` (its EnvConfig)."""
    try:
        config = venv.get_attr("config", [0])[0]
        return float(config.reward_weights["lock"])
    except (AttributeError, KeyError, TypeError) as exc:
        raise ValueError("the Lagrangian wrapper needs a MineTrainBraking env underneath (its "
                         f"config's reward weights), got {venv!r}") from exc


class LagrangianVecEnv(VecEnvWrapper):
    """Reward minus ``multiplier`` x ``info["cost"]`` each step; the episodes' costs for the
    dual update (:meth:`update_multiplier`). The env's lock-up weight must be 0: the
    multiplier takes its place."""

    def __init__(self, venv: VecEnv, cost_limit: float = COST_LIMIT,
                 multiplier_lr: float = MULTIPLIER_LR,
                 multiplier_init: float = MULTIPLIER_INIT) -> None:
        super().__init__(venv)
        self.cost_limit = _number("cost_limit", cost_limit)
        self.multiplier_lr = _number("multiplier_lr", multiplier_lr, positive=True)
        self.multiplier = _number("multiplier_init", multiplier_init)
        weight = lock_weight(venv)
        if weight != 0.0:
            raise ValueError(f"the Lagrangian PPO replaces the reward's lock-up weight by its "
                             f"multiplier: set env_kwargs reward_weights lock to 0, got {weight!r}")
        self._episode_cost = np.zeros(self.num_envs)
        #: the costs of the episodes that ended since the last update
        self.episode_costs: list[float] = []

    def reset(self) -> np.ndarray:
        self._episode_cost[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        try:
            cost = np.array([float(info["cost"]) for info in infos])
        except KeyError:
            raise ValueError("the Lagrangian wrapper reads each step's info['cost']; this "
                             "VecEnv leaves it out of running episodes' infos (build the "
                             "native VecEnv with light_infos=False)") from None
        self._episode_cost += cost
        rewards = (np.asarray(rewards, dtype=np.float64) - self.multiplier * cost)
        for i in np.flatnonzero(dones):
            infos[i]["episode_cost"] = float(self._episode_cost[i])
            self.episode_costs.append(float(self._episode_cost[i]))
            self._episode_cost[i] = 0.0
        return obs, rewards.astype(np.float32), dones, infos

    def update_multiplier(self) -> dict[str, float] | None:
        """One projected dual-ascent step over the episodes ended since the last one; None
        (and no step) when none ended."""
        if not self.episode_costs:
            return None
        mean = float(np.mean(self.episode_costs))
        n = len(self.episode_costs)
        self.multiplier = max(0.0, self.multiplier + self.multiplier_lr * (mean - self.cost_limit))
        self.episode_costs = []
        return {"episode_cost": mean, "episodes": float(n), "multiplier": self.multiplier}


def find_lagrangian(venv: Any) -> LagrangianVecEnv | None:
    """The :class:`LagrangianVecEnv` in the wrapper chain of `venv`, or None."""
    v = venv
    while v is not None:
        if isinstance(v, LagrangianVecEnv):
            return v
        v = getattr(v, "venv", None)
    return None


class DualAscentCallback(BaseCallback):
    """After every rollout: the dual update of the training env's :class:`LagrangianVecEnv`,
    logged as ``lagrangian/multiplier``, ``lagrangian/episode_cost`` and
    ``lagrangian/cost_limit``; ``history`` keeps (steps, mean episode cost, multiplier)."""

    def __init__(self, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.history: list[tuple[int, float, float]] = []
        self.wrapper: LagrangianVecEnv | None = None

    def _on_training_start(self) -> None:
        self.wrapper = find_lagrangian(self.training_env)
        if self.wrapper is None:
            raise ValueError("DualAscentCallback needs a LagrangianVecEnv in the training env "
                             "(the recipe's vec_env_wrapper: train.lagrangian.LagrangianVecEnv)")

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        assert self.wrapper is not None
        update = self.wrapper.update_multiplier()
        self.logger.record("lagrangian/multiplier", self.wrapper.multiplier)
        self.logger.record("lagrangian/cost_limit", self.wrapper.cost_limit)
        if update is not None:
            self.logger.record("lagrangian/episode_cost", update["episode_cost"])
            self.history.append((int(self.num_timesteps), update["episode_cost"],
                                 update["multiplier"]))
