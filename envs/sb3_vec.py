"""Serve the native batched env to Stable-Baselines3 as a `VecEnv`.

`MineTrainBrakingSB3VecEnv(num_envs, **env_kwargs)` behaves like SB3's `DummyVecEnv` over
N ``gym.make("MineTrainBraking-v2", **env_kwargs)`` copies (same seeds -> same numbers),
but steps all trains in one compiled call: on ``done`` it resets that train at once and
puts the last observation in ``info["terminal_observation"]`` and
``info["TimeLimit.truncated"] = truncated and not terminated``, as SB3 expects.

Infos: by default every row's info is the single env's (as `DummyVecEnv` gives it). With
``light_infos=True`` (the training's VecEnv, `train.vec_envs.make_vec`) only the rows that
end an episode get it (with ``terminal_observation``); every other row's info is just
``{"TimeLimit.truncated": False}``, which is all SB3's learners, `VecMonitor` and
`VecNormalize` read there. The running episodes' scenarios stay readable from the batched
env's core (``venv.core.scenarios``), as `agents.learned.SetpointVecEnv` reads them.

Usage::

    from stable_baselines3 import PPO
    from envs.sb3_vec import MineTrainBrakingSB3VecEnv
    venv = MineTrainBrakingSB3VecEnv(num_envs=8, scenario=None)
    PPO("MlpPolicy", venv, seed=0).learn(20_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from .vector_env import MineTrainBrakingVectorEnv


class MineTrainBrakingSB3VecEnv(VecEnv):
    """SB3 `VecEnv` over :class:`MineTrainBrakingVectorEnv` (autoreset on done)."""

    def __init__(self, num_envs: int = 8, max_episode_steps: int | None = 600,
                 render_mode: str | None = None, *, light_infos: bool = False,
                 **env_kwargs: Any) -> None:
        if not isinstance(light_infos, (bool, np.bool_)):
            raise TypeError(f"light_infos must be True or False, got {light_infos!r}")
        self.venv = MineTrainBrakingVectorEnv(num_envs=num_envs,
                                              max_episode_steps=max_episode_steps,
                                              autoreset_mode=AutoresetMode.DISABLED,
                                              render_mode=render_mode, **env_kwargs)
        self.venv.batched_infos = False  # each row's info comes from core.row_info
        self.render_mode = render_mode
        #: True: only the rows that end an episode get the env's info (see the module doc)
        self.light_infos = bool(light_infos)
        super().__init__(num_envs, self.venv.single_observation_space,
                         self.venv.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = list(self._seeds)
        opts = self._options
        if any(opts) and any(o != opts[0] for o in opts):
            raise ValueError("per-env reset options differ; this VecEnv takes one options dict")
        obs, _ = self.venv.reset(seed=seeds if any(s is not None for s in seeds) else None,
                                 options=opts[0] or None)
        self.reset_infos = [self.venv.core.row_info(b) for b in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        v = self.venv
        obs, rewards, terminated, truncated, _ = v.step(self._actions)  # obs: a fresh copy
        dones = terminated | truncated
        rows = np.flatnonzero(dones)
        # each row's info as the single env gives it (`BrakingCore.row_info`, built from the
        # row itself: faster than splitting the batched dict); light: the ended rows' only
        if self.light_infos:
            list_infos: list[dict[str, Any]] = [{"TimeLimit.truncated": False}
                                                for _ in range(self.num_envs)]
            for b in rows:
                list_infos[b] = v.core.row_info(b)
        else:
            list_infos = [v.core.row_info(b) for b in range(self.num_envs)]
        for b in (rows if self.light_infos else range(self.num_envs)):
            list_infos[b]["TimeLimit.truncated"] = bool(truncated[b] and not terminated[b])
        if len(rows):
            for b in rows:
                list_infos[b]["terminal_observation"] = obs[b].copy()
            v.reset(options={"reset_mask": dones})
            obs[rows] = v.core.obs[rows]  # the new episodes' first observations
            for b in rows:
                self.reset_infos[b] = v.core.row_info(b)
        return obs, rewards.astype(np.float32), dones, list_infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.venv.render()] + [None] * (self.num_envs - 1)

    # -- attribute access: one shared configuration for all trains ----------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        target = self if attr_name == "render_mode" else self.venv
        return [getattr(target, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"cannot set {attr_name!r}: the batched trains share one "
                             "configuration; build a new VecEnv instead")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        fn = getattr(self.venv, method_name)
        return [fn(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper],
                       indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
