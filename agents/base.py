"""The one interface every controller shares with a loaded Stable-Baselines3 model.

``policy.predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)``
takes one observation (shape ``(n_obs,)``) or a batch (``(n_envs, n_obs)``) and returns an
action of the matching shape, exactly like ``BaseAlgorithm.predict``; the evaluation code
therefore treats baselines and trained models alike.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Anything with SB3's ``predict`` signature."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        ...


class BasePolicy:
    """Helper base for the baselines: subclasses implement :meth:`act_batch`.

    `act_batch(obs[B, n_obs]) -> actions[B, n_act]` (float32, inside the action box);
    :meth:`predict` handles the single-obs and batch cases and checks the input.
    Policies that need per-episode memory (the slip controller's integrator) keep it per
    batch row and clear it where `episode_start` is true, or when :meth:`reset` is called.
    """

    name: str = "policy"
    #: needs the true simulator state (env.unwrapped.sim): works on one env at a time
    privileged: bool = False

    def __init__(self, action_dim: int = 2) -> None:
        if action_dim not in (2, 3):
            raise ValueError(f"action_dim must be 2 (torque, magnet) or 3 (per axle), got {action_dim!r}")
        self.action_dim = int(action_dim)

    def reset(self) -> None:
        """Forget any per-episode memory (called by the evaluation at each env reset)."""

    def bind(self, env: Any) -> "BasePolicy":
        """Point a privileged policy at the env whose simulator it reads; returns self."""
        if self.privileged:
            self.env = env
        shape = getattr(getattr(env, "action_space", None), "shape", None)
        if shape in ((2,), (3,)):
            self.action_dim = int(shape[0])
        setup = getattr(getattr(env, "unwrapped", env), "setup", None)
        if hasattr(self, "max_torque_nm") and hasattr(setup, "max_torque_nm"):
            if getattr(self, "torque_nm", 0.0) > setup.max_torque_nm:
                raise ValueError(f"{self.name}: torque above the env's max_torque_nm "
                                 f"{setup.max_torque_nm}")
            self.max_torque_nm = float(setup.max_torque_nm)
        return self

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim not in (1, 2) or obs.size == 0:
            raise ValueError(f"observation must have shape (n_obs,) or (n_envs, n_obs), got {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        single = obs.ndim == 1
        batch = obs[None, :] if single else obs
        if episode_start is None:
            starts = np.zeros(batch.shape[0], dtype=bool)
        else:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (batch.shape[0],))
        act = np.asarray(self.act_batch(batch, starts), dtype=np.float32)
        act = np.clip(act, -1.0, 1.0)
        return (act[0] if single else act), state

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}>"
