"""Native batched MineTrainBraking-v0: N trains stepped in one compiled call.

`MineTrainBrakingVectorEnv` is a `gymnasium.vector.VectorEnv` (the registered
``vector_entry_point``, so ``gymnasium.make_vec("MineTrainBraking-v0", num_envs=64)``
builds it). Every step calls :func:`envs.physics.integrators.advance_batch` once for all
trains and the same compiled post-step function as the single env, with per-train
generators seeded as `SyncVectorEnv` seeds its copies (``seed + i``): the batched env and
N single envs give identical trajectories for the same seeds.

Autoreset follows Gymnasium's modes (``autoreset_mode``): ``NEXT_STEP`` (default, like
`SyncVectorEnv`), ``SAME_STEP`` (final observation and info in ``infos["final_obs"]``,
``infos["final_info"]``) or ``DISABLED`` (reset rows with ``options={"reset_mask": m}``).
Infos are batched as Gymnasium does (arrays with ``_key`` masks); ``stop_distance_m`` is
NaN until a train stopped, ``feasible`` an object array of True / False / None.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .mine_train_env import (
    END_REASONS, NR, NST, R_LOCKED_EVER, R_LOCKTIME, R_MAXSLIP, R_TIME, R_V, R_X, REWARD_KEYS,
    ST_LOCKED, ST_REASON, ST_REWARD, ST_STOPPED, ST_TERM, EpisodeSetup, Renderer, map_actions,
    post_step,
)
from .physics import model as M
from .physics.integrators import advance_batch
from .physics.params import NP
from .scenarios import BRAKING_PATH_LIMIT_M, DEFAULT_CONFIG

_SCENARIO_KEYS = ("name",) + tuple(DEFAULT_CONFIG)


class MineTrainBrakingVectorEnv(VectorEnv):
    """`num_envs` MineTrainBraking-v0 trains in one batch; kwargs as the single env's."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = 600,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, **env_kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if max_episode_steps is not None and (
                isinstance(max_episode_steps, bool)
                or not isinstance(max_episode_steps, (int, np.integer)) or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be a positive int or None, "
                             f"got {max_episode_steps!r}")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.setup = st = EpisodeSetup(**env_kwargs)
        self.env_kwargs = dict(env_kwargs)
        self.num_envs = B = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": max(1, int(round(1.0 / st.dt)))}
        self.single_action_space = st.action_space
        self.single_observation_space = st.observation_space
        self.action_space = batch_space(st.action_space, B)
        self.observation_space = batch_space(st.observation_space, B)
        n_obs = st.observation_space.shape[0]
        self._S = np.zeros((B, M.NS))
        self._P = np.zeros((B, NP))
        self._Mcmd = np.zeros((B, 2))
        self._mag = np.zeros((B, 4))
        self._work = np.zeros((B, 1))
        self._peak = np.zeros((B, 4))
        self._R = np.zeros((B, NR))
        self._obs = np.zeros((B, n_obs), np.float32)
        self._comp = np.zeros((B, len(REWARD_KEYS)))
        self._status = np.zeros((B, NST))
        self._noise = np.zeros((B, n_obs))
        self._t_taken = np.zeros(B)
        self._active = np.zeros(B, dtype=np.bool_)
        self._device = np.ones(B, dtype=np.bool_)
        self._steps = np.zeros(B, dtype=np.int64)
        self._autoreset = np.zeros(B, dtype=np.bool_)
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._feasible = np.full(B, None, dtype=object)
        self._scen = {k: np.full(B, None, dtype=object) for k in _SCENARIO_KEYS}
        self._started = False
        self._viewer: Renderer | None = None

    # -- resets --------------------------------------------------------------------
    def _reset_rows(self, rows: np.ndarray, seeds: list[int | None],
                    options: Mapping[str, Any] | None) -> None:
        """Start a new episode in each of `rows` (seed None: continue that row's generator)."""
        st = self.setup
        for b, seed in zip(rows, seeds):
            if seed is not None or self._rngs[b] is None:
                self._rngs[b], _ = seeding.np_random(seed)
            sc, _tp, p = st.episode(self._rngs[b], options)
            self._P[b] = p
            self._feasible[b] = st.init_row(sc, p, self._S[b], self._R[b])
            self._device[b] = sc.device_available
            for k, v in {"name": sc.name, **sc.config()}.items():
                self._scen[k][b] = v
        self._Mcmd[rows] = 0.0
        self._mag[rows] = 0.0
        self._work[rows] = 0.0
        self._peak[rows] = 0.0
        self._steps[rows] = 0
        self._t_taken[rows] = 0.0
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[rows] = True
        self._draw_noise(rows)
        post_step(self._S, self._P, self._Mcmd, self._mag, self._R, st.C, st.sel, st.noise_std,
                  self._noise, self._t_taken, mask, True, self._obs, self._comp, self._status)
        self._draw_noise(rows)  # the noise of each row's next step, as the single env does

    def _draw_noise(self, rows: np.ndarray) -> None:
        if self.setup.draw_noise:
            n = self._noise.shape[1]
            for b in rows:
                self._noise[b] = self._rngs[b].standard_normal(n)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all trains (or those in ``options["reset_mask"]``); seed int -> seed + i."""
        B = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(B)]
        elif isinstance(seed, (list, tuple)) and len(seed) == B:
            seeds = list(seed)
        else:
            raise ValueError(f"seed must be None, an int or a list of {B} seeds, got {seed!r}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            rows = np.arange(B)
        else:
            mask = np.asarray(mask)
            if mask.shape != (B,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a bool array of shape ({B},), got {mask!r}")
            if not self._started and not mask.all():
                raise ValueError("the first reset must reset every sub-environment")
            rows = np.flatnonzero(mask)
        self._reset_rows(rows, [seeds[b] for b in rows], options or None)
        self._active[rows] = True
        self._autoreset[rows] = False
        self._started = True
        return self._obs.copy(), self._infos()

    # -- steps ---------------------------------------------------------------------
    def _step_physics(self, actions: Any) -> None:
        """Map actions, run the kernel for the active rows, build their obs and rewards."""
        st = self.setup
        A = st.as_array(actions, self.num_envs, batched=True)
        bad = map_actions(A, st.discrete, st.torque_levels, st.per_axle, st.per_section,
                          st.max_torque_nm, self._device, self._active, self._Mcmd, self._mag)
        if bad >= 0:
            raise ValueError(f"invalid action {A[bad]!r} for sub-env {bad}: entries must be "
                             + ("integers in the MultiDiscrete ranges" if st.discrete
                                else "finite"))
        advance_batch(self._S, self._Mcmd, self._mag, self._P, st.h, st.n_sub, self._work,
                      self._peak, self._active, self._t_taken)
        post_step(self._S, self._P, self._Mcmd, self._mag, self._R, st.C, st.sel, st.noise_std,
                  self._noise, self._t_taken, self._active, False, self._obs, self._comp,
                  self._status)
        self._draw_noise(np.flatnonzero(self._active))
        self._steps[self._active] += 1

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        B = self.num_envs
        mode = self.autoreset_mode
        if mode == AutoresetMode.NEXT_STEP:
            resetting = np.flatnonzero(self._autoreset)
            self._active[:] = ~self._autoreset
        else:
            resetting = np.zeros(0, dtype=np.int64)
            if not self._active.all():
                raise RuntimeError("some sub-environments ended; reset them with "
                                   "reset(options={'reset_mask': mask})")
        self._step_physics(actions)
        act = self._active.copy()
        terminated = (self._status[:, ST_TERM] > 0) & act
        if self.max_episode_steps is not None:
            truncated = (self._steps >= self.max_episode_steps) & act
        else:
            truncated = np.zeros(B, dtype=np.bool_)
        rewards = np.where(act, self._status[:, ST_REWARD], 0.0)
        done = terminated | truncated
        if len(resetting):
            self._reset_rows(resetting, [None] * len(resetting), None)
        self._autoreset[:] = False
        if mode == AutoresetMode.NEXT_STEP:
            self._autoreset[:] = done
            self._active[:] = True
            obs, infos = self._obs.copy(), self._infos()
        elif mode == AutoresetMode.SAME_STEP:
            final_obs, final_infos = self._obs.copy(), self._infos()
            rows = np.flatnonzero(done)
            if len(rows):
                self._reset_rows(rows, [None] * len(rows), None)
            obs, infos = self._obs.copy(), self._infos()
            if len(rows):
                fo = np.full(B, None, dtype=object)
                for b in rows:
                    fo[b] = final_obs[b]
                infos["final_obs"], infos["_final_obs"] = fo, done.copy()
                infos["final_info"], infos["_final_info"] = final_infos, done.copy()
        else:
            self._active[:] = ~done
            obs, infos = self._obs.copy(), self._infos()
        return obs, rewards, terminated, truncated, infos

    # -- infos ---------------------------------------------------------------------
    def _infos(self) -> dict[str, Any]:
        """Batched infos: per key an array over the trains and an all-True `_key` mask."""
        R, stt = self._R, self._status
        B = self.num_envs
        stopped = stt[:, ST_STOPPED] > 0
        x = R[:, R_X].copy()
        lock_ever = R[:, R_LOCKED_EVER] > 0
        locked = stt[:, ST_LOCKED] > 0
        ones = np.ones(B, dtype=np.bool_)
        comps: dict[str, Any] = {}
        for j, k in enumerate(REWARD_KEYS):
            comps[k], comps[f"_{k}"] = self._comp[:, j].copy(), ones.copy()
        scen: dict[str, Any] = {}
        for k, arr in self._scen.items():
            if k in ("mass_t", "slope_permille", "speed_m_s", "curve_radius_m", "torque_nm"):
                scen[k] = arr.astype(np.float64)
            elif k in ("device_available", "magnet"):
                scen[k] = arr.astype(np.bool_)
            else:
                scen[k] = arr.copy()
            scen[f"_{k}"] = ones.copy()
        values: dict[str, Any] = {
            "distance_m": x,
            "speed_m_s": R[:, R_V].copy(),
            "time_s": R[:, R_TIME].copy(),
            "stop_distance_m": np.where(stopped, x, np.nan),
            "stopped": stopped,
            "success": stopped & (x <= BRAKING_PATH_LIMIT_M) & ~lock_ever,
            "wheel_lock": lock_ever,
            "locked": locked,
            "cost": locked.astype(np.float64),
            "lock_time_s": R[:, R_LOCKTIME].copy(),
            "max_slip": R[:, R_MAXSLIP].copy(),
            "end_reason": np.array([END_REASONS[int(c)] for c in stt[:, ST_REASON]], dtype=object),
            "reward_components": comps,
            "feasible": self._feasible.copy(),
            "scenario": scen,
        }
        infos: dict[str, Any] = {}
        for k, v in values.items():
            infos[k], infos[f"_{k}"] = v, ones.copy()
        return infos

    def row_info(self, infos: Mapping[str, Any], b: int) -> dict[str, Any]:
        """The single-env style info dict of train `b` from batched `infos`."""
        out: dict[str, Any] = {}
        for k, v in infos.items():
            if k.startswith("_") or k in ("final_obs", "final_info"):
                continue
            if isinstance(v, dict):
                out[k] = self.row_info(v, b)
            else:
                item = v[b]
                out[k] = item.item() if isinstance(item, np.generic) else item
        if "stop_distance_m" in out and out["stop_distance_m"] != out["stop_distance_m"]:
            out["stop_distance_m"] = None
        return out

    # -- rendering -----------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """A frame of train 0 (side view), like the single env's rgb_array."""
        if self.render_mode is None:
            return None
        if self._viewer is None:
            self._viewer = Renderer()
        s, b = self._S[0], 0
        acc, act, aux = np.empty(M.NQ), np.empty(6), np.empty(M.NA)
        M.evaluate(s, self._Mcmd[b], self._mag[b], self._P[b], acc, act, aux)
        snap = (float(self._R[b, R_TIME]), float(s[M.IX]), float(s[M.NQ + M.IX]),
                aux[M.A_SLIP:M.A_SLIP + 4].copy(), aux[M.A_F:M.A_F + 4].copy(),
                aux[M.A_N:M.A_N + 4].copy(), s[M.IM:M.IM + 2].copy(), aux[M.A_Z:M.A_Z + 4].copy())
        sc = {k: v[b] for k, v in self._scen.items()}
        return self._viewer.draw([snap], sc)

    def close_extras(self, **kwargs: Any) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
