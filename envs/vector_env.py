"""Native batched MineTrainBraking-v2: N trains stepped in one compiled call.

`MineTrainBrakingVectorEnv` is a `gymnasium.vector.VectorEnv` (the registered
``vector_entry_point``, so ``gymnasium.make_vec("MineTrainBraking-v2", num_envs=64)``
builds it). It runs the same state machine as the single env (:class:`envs.core.BrakingCore`
with N rows) and adds only autoreset and per-train generators, seeded as `SyncVectorEnv`
seeds its copies (``seed + i``): the batched env and N single envs give identical
trajectories for the same seeds.

Autoreset follows Gymnasium's modes (``autoreset_mode``): ``NEXT_STEP`` (default, like
`SyncVectorEnv`), ``SAME_STEP`` (final observation and info in ``infos["final_obs"]``,
``infos["final_info"]``, masked to the finished trains) or ``DISABLED`` (reset rows with
``options={"reset_mask": m}``; with ``mask_finished=True`` a train that ended is not stepped
again and keeps its final observation and info until it is reset). Infos are batched as
Gymnasium does (arrays with ``_key`` masks); ``stop_distance_m`` is NaN until a train
stopped, ``feasible_estimate`` an object array of True / False / None.

Each row may run its own episode settings: ``reset(options={"rows": [opts, ...]})`` gives
every row reset (in order) its own reset options over the shared ones (its scenario, its
sensors, sensor faults and actuator faults: `envs.core.BrakingCore.reset_rows`); an
autoreset, like Gymnasium's, resets without options. :meth:`row_env` shows one row as a
single env (settings, spaces and ``unwrapped.sim``) to a controller's ``bind``.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numba as nb
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import EnvConfig
from .core import R_TIME, ST_REWARD, ST_TERM, BrakingCore
from .mine_train_env import Sim
from .render import Renderer, snapshot


@nb.njit(cache=True)
def _tally(status, active, steps, max_steps):
    """After a step of the `active` rows: their step counts (`steps`, in place) and
    (terminated, truncated at `max_steps` (< 0: never), reward, done) of every row (False /
    0 for the rows that were not stepped)."""
    n = status.shape[0]
    terminated = np.zeros(n, dtype=np.bool_)
    truncated = np.zeros(n, dtype=np.bool_)
    rewards = np.zeros(n)
    done = np.zeros(n, dtype=np.bool_)
    for b in range(n):
        if active[b]:
            steps[b] += 1
            terminated[b] = status[b, ST_TERM] > 0
            truncated[b] = max_steps >= 0 and steps[b] >= max_steps
            rewards[b] = status[b, ST_REWARD]
            done[b] = terminated[b] or truncated[b]
    return terminated, truncated, rewards, done


_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False

class RowEnv:
    """Row `b` of a batched env as a single env shows itself to a controller's ``bind``:
    its settings (``config``, ``setup``: the env's, or `config`, those of a single env that
    runs the row's episode), ``unwrapped.sim`` (the row's simulator, read only) and the single
    env's spaces. It does not step; the batched env does."""

    def __init__(self, venv: "MineTrainBrakingVectorEnv", b: int,
                 config: EnvConfig | None = None) -> None:
        self.config = venv.config if config is None else config
        self.sim = Sim(venv.core, b)
        self.action_space = venv.single_action_space
        self.observation_space = venv.single_observation_space
        self.row = b

    @property
    def setup(self) -> EnvConfig:
        return self.config

    @property
    def unwrapped(self) -> "RowEnv":
        return self

    def __repr__(self) -> str:
        return f"<RowEnv {self.row} of MineTrainBrakingVectorEnv>"


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


class MineTrainBrakingVectorEnv(VectorEnv):
    """`num_envs` MineTrainBraking-v2 trains in one batch; kwargs as the single env's."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None = 600,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 render_mode: str | None = None, mask_finished: bool = False,
                 **env_kwargs: Any) -> None:
        B = _positive_int("num_envs", num_envs)
        if max_episode_steps is not None:
            max_episode_steps = _positive_int("max_episode_steps", max_episode_steps)
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        if render_mode is not None and render_mode != "rgb_array":
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if not isinstance(mask_finished, bool):
            raise TypeError(f"mask_finished must be a bool, got {mask_finished!r}")
        if mask_finished and self.autoreset_mode != AutoresetMode.DISABLED:
            raise ValueError("mask_finished needs autoreset_mode='Disabled' (the other modes "
                             "reset a train that ended)")
        #: a train that ended is not stepped again (DISABLED autoreset only)
        self.mask_finished = mask_finished
        self.config = EnvConfig.from_kwargs(**env_kwargs)
        self.env_kwargs = dict(env_kwargs)
        self.core = core = BrakingCore(self.config, B)
        self.num_envs = B
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode,
                         "render_fps": max(1, int(round(1.0 / self.config.dt)))}
        self.single_action_space = core.action_space
        self.single_observation_space = core.observation_space
        self.action_space = batch_space(core.action_space, B)
        self.observation_space = batch_space(core.observation_space, B)
        self._active = np.zeros(B, dtype=np.bool_)
        self._steps = np.zeros(B, dtype=np.int64)
        self._autoreset = np.zeros(B, dtype=np.bool_)
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._started = False
        self._viewer: Renderer | None = None
        #: False: reset and step (without autoreset) return {} for the infos, for a caller
        #: that reads each row's from ``core.row_info`` (the SB3 adapter)
        self.batched_infos = True

    @property
    def setup(self) -> EnvConfig:
        """The validated settings (an alias of ``config``)."""
        return self.config

    # -- resets --------------------------------------------------------------------
    def _reset_rows(self, rows: np.ndarray, seeds: list[int | None], options: Any) -> None:
        """Start a new episode in each of `rows` (seed None: continue that row's generator);
        `options`: None, one dict for all rows or a list of one per row (the core's)."""
        for b, seed in zip(rows, seeds):
            if seed is not None or self._rngs[b] is None:
                self._rngs[b], _ = seeding.np_random(seed)
        self.core.reset_rows(rows, [self._rngs[b] for b in rows], options)
        self._steps[rows] = 0

    @staticmethod
    def _row_reset_options(shared: Mapping[str, Any], rows: Any, n: int
                           ) -> list[Mapping[str, Any] | None]:
        """Each of the `n` rows' reset options: the `shared` ones with the row's own
        (``options["rows"]``, one dict per row reset) on top."""
        if isinstance(rows, (Mapping, str, bytes)) or not isinstance(rows, Sequence) \
                or len(rows) != n:
            raise ValueError(f"options['rows'] must be a list of {n} dicts of reset options "
                             f"(one per row reset), got {rows!r}")
        out: list[Mapping[str, Any] | None] = []
        for i, own in enumerate(rows):
            if own is not None and not isinstance(own, Mapping):
                raise ValueError(f"options['rows'][{i}] must be a dict of reset options, "
                                 f"got {own!r}")
            out.append({**shared, **own} if own else (dict(shared) or None))
        return out

    def row_env(self, b: int, config: EnvConfig | None = None) -> RowEnv:
        """Row `b` as a single env shows itself to a controller's ``bind`` (:class:`RowEnv`;
        `config`: the settings it shows, default the env's)."""
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) \
                or not 0 <= b < self.num_envs:
            raise ValueError(f"row must be an int in [0, {self.num_envs}), got {b!r}")
        return RowEnv(self, int(b), config)

    @property
    def finished(self) -> np.ndarray:
        """The rows whose episode ended and that were not reset since (a copy)."""
        return ~self._active if self.autoreset_mode == AutoresetMode.DISABLED \
            else np.zeros(self.num_envs, dtype=np.bool_)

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
        row_kwargs = options.pop("rows", None)
        if mask is None:
            rows = np.arange(B)
        else:
            mask = np.asarray(mask)
            if mask.shape != (B,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask must be a bool array of shape ({B},), got {mask!r}")
            if not self._started and not mask.all():
                raise ValueError("the first reset must reset every sub-environment")
            rows = np.flatnonzero(mask)
        per_row = (options or None if row_kwargs is None
                   else self._row_reset_options(options, row_kwargs, len(rows)))
        self._reset_rows(rows, [seeds[b] for b in rows], per_row)
        self._active[rows] = True
        self._autoreset[rows] = False
        self._started = True
        return self.core.obs.copy(), self.core.infos() if self.batched_infos else {}

    # -- steps ---------------------------------------------------------------------
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                          dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        core, B, mode = self.core, self.num_envs, self.autoreset_mode
        if mode == AutoresetMode.NEXT_STEP:
            resetting = np.flatnonzero(self._autoreset)
            self._active[:] = ~self._autoreset
        else:
            resetting = _NO_ROWS
            if not self.mask_finished and not self._active.all():
                raise RuntimeError("some sub-environments ended; reset them with "
                                   "reset(options={'reset_mask': mask})")
        A = core.as_array(actions, batched=True)
        bad = core.step(A, self._active)
        if bad >= 0:
            raise core.action_error(A[bad], bad)
        used = core.used_noise()  # the noise of the next steps
        core.refill_noise(used, [self._rngs[b] for b in used])
        terminated, truncated, rewards, done = _tally(
            core.status, self._active, self._steps,
            -1 if self.max_episode_steps is None else self.max_episode_steps)
        if len(resetting):
            self._reset_rows(resetting, [None] * len(resetting), None)
        self._autoreset[:] = False
        if mode == AutoresetMode.NEXT_STEP:
            self._autoreset[:] = done
            self._active[:] = True
            obs, infos = core.obs.copy(), core.infos()
        elif mode == AutoresetMode.SAME_STEP:
            rows = np.flatnonzero(done)
            final_obs, final_infos = core.obs.copy(), core.infos(done)
            if len(rows):
                self._reset_rows(rows, [None] * len(rows), None)
            obs, infos = core.obs.copy(), core.infos()
            if len(rows):
                fo = np.full(B, None, dtype=object)
                for b in rows:
                    fo[b] = final_obs[b]
                infos["final_obs"], infos["_final_obs"] = fo, done.copy()
                infos["final_info"], infos["_final_info"] = final_infos, done.copy()
        else:
            self._active &= ~done  # a masked row that ended earlier stays out
            obs, infos = core.obs.copy(), core.infos() if self.batched_infos else {}
        return obs, rewards, terminated, truncated, infos

    # -- rendering -----------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """A frame of train 0 (side view), like the single env's rgb_array."""
        if self.render_mode is None:
            return None
        if self._viewer is None:
            self._viewer = Renderer()
        snap = snapshot(self.core.R[0, R_TIME], self.core.batch.meas[0])
        return self._viewer.draw([snap], self.core.row_info(0)["scenario"])

    def close_extras(self, **kwargs: Any) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
