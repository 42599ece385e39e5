"""MineTrainBraking-v2: braking a mine train with torque and a magnetic rail device.

The agent commands, every control step (``dt`` = 0.1 s), the braking torque per wheel
and whether the magnetic rail device is lowered; the 33-equation model of
:mod:`envs.physics` runs underneath in 5 ms steps of the compiled kernel
:func:`envs.physics.integrators.advance`. Goal: stop within 40 m without locking a wheel.

Action layout (``action_type="continuous"``, ``Box(-1, 1, float32)``; see docs/env.md):

=============================  =================================================
option                         layout
=============================  =================================================
default                        ``[torque, magnet]``
``per_axle=True``              ``[torque_1, torque_2, magnet]``
``per_section=True``           ``[torque, magnet_11, magnet_12, magnet_21, magnet_22]``
both                           ``[torque_1, torque_2, magnet_11, ..., magnet_22]``
=============================  =================================================

torque in -1..1 maps linearly to 0..``max_torque_nm`` N m per wheel
(:func:`action_to_torque`); magnet > 0 lowers the section(s), <= 0 raises. Finite values
outside [-1, 1] are clipped (documented behaviour of the Box); NaN, inf or a wrong shape
raise ``ValueError``. ``action_type="discrete"``: ``MultiDiscrete`` with the same layout,
``torque_levels`` levels per torque entry (level k -> k / (levels - 1) of max torque) and
2 per magnet entry (1 = lower). Without the device (``device_available=False``) magnet
commands are ignored.

The env is a batch of one: :class:`envs.core.BrakingCore` holds the state machine (reset,
step, observation, reward, termination, infos) for N trains, and the batched env
(:mod:`envs.vector_env`) uses the same core, so both give identical numbers.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from .config import (DEFAULT_RANDOMIZATION, DEFAULT_REWARD_WEIGHTS, REWARD_KEYS,  # noqa: F401
                     EnvConfig, sample_config, validate_randomization, validate_reward_weights)
from .core import NOISE_BLOCK, R_TIME, ST_REWARD, ST_TERM, BrakingCore
from .observation import (NOISY_CHANNELS, OBS_BOUNDS, OBS_NAMES, OBS_SCALE,  # noqa: F401
                          SENSOR_OBS_NAMES, obs_index)
from .physics.params import TrainParams
from .render import Renderer, snapshot
from .rules import MAX_TORQUE_NM
from .scenarios import Scenario


def torque_to_action(torque_nm: float, max_torque_nm: float = MAX_TORQUE_NM) -> float:
    """The continuous torque action (-1..1) that commands `torque_nm` per wheel."""
    t, m = float(torque_nm), float(max_torque_nm)
    if not (math.isfinite(t) and 0.0 <= t <= m):
        raise ValueError(f"torque_nm must be in [0, {m}], got {torque_nm!r}")
    return 2.0 * t / m - 1.0


def action_to_torque(a: float, max_torque_nm: float = MAX_TORQUE_NM) -> float:
    """The per-wheel torque (N m) a continuous action `a` commands (clipped to -1..1)."""
    x = float(a)
    if not math.isfinite(x):
        raise ValueError(f"action must be finite, got {a!r}")
    return (min(max(x, -1.0), 1.0) + 1.0) * 0.5 * float(max_torque_nm)


class Sim:
    """What `env.unwrapped.sim` exposes: the physics of the current episode (read only).

    Privileged: the true model state and parameters, for the oracle and the validation.
    """

    def __init__(self, core: BrakingCore, row: int = 0) -> None:
        self._core, self._row = core, row

    @property
    def scenario(self) -> Scenario | None:
        return self._core.scenarios[self._row]

    @property
    def params(self) -> TrainParams | None:
        return self._core.params[self._row]

    @property
    def state(self) -> np.ndarray:
        """The raw model state (layout private to envs.physics)."""
        return self._core.batch.state(self._row)

    @property
    def p(self) -> np.ndarray:
        """The packed parameter array the kernel reads (layout private to envs.physics)."""
        return self._core.batch.packed(self._row)

    @property
    def measurements(self) -> np.ndarray:
        """The named measurements (envs.physics.measure.MI) after the last reset or step."""
        return self._core.batch.meas[self._row]


class MineTrainBrakingEnv(gym.Env):
    """Stop a mine train within 40 m on a downhill slope without wheel lock-up.

    ## Description
    A 10.2 t mine locomotive (ARP10RV) with a string of loaded cars brakes on a downhill
    slope. Dynamic braking torque is limited by wheel-rail adhesion (Polach's creep law with
    falling friction): too much torque locks the wheels and the braking force collapses. A
    magnetic rail device, lowered in 0.8 s, adds 4 kN to each wheel load and 4 kN of pole
    friction per section. Underneath runs the 33-equation model of `envs.physics`.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``: [torque command (-1..1 -> 0..max_torque_nm N m per
    wheel), magnet command (> 0 lower, <= 0 raise)]. ``per_axle`` / ``per_section`` give one
    torque per axle / one magnet command per section; ``action_type="discrete"`` gives a
    ``MultiDiscrete`` of the same layout. Finite values outside the box are clipped;
    NaN, inf or a wrong shape raise ``ValueError``.

    ## Observation Space
    ``Box(float32)``, each entry the physical value over ``OBS_SCALE``:

    ====  =====================================  ==========
    idx   observation (``observation="full"``)   scale
    ====  =====================================  ==========
    0     speed                                  5 m/s
    1     braking path so far                    40 m
    2     distance left to the 40 m limit        40 m
    3     deceleration (mean over the step)      1 m/s^2
    4     slope                                  50 per mille
    5-8   relative slip of wheels 11..22         0.1
    9-12  normal load of wheels 11..22           25 kN
    13-16 braking force of wheels 11..22         5 kN
    17-18 actual torque per wheel, axle 1, 2     2000 N m
    19    magnet lowering progress (mean)        1
    20    share of sections on the rail          1
    21    time                                   60 s
    22    device available                       1
    23    trailing mass                          100 t
    24    adhesion mu0 of the rail               0.5
    ====  =====================================  ==========

    ``observation="full"`` is privileged (research and bounds): no locomotive measures
    slip, wheel load, creep force or mu0. ``observation="sensors"`` drops them and adds the
    wheels' circumferential speeds, read through the sensor model (:mod:`envs.sensors`); its
    distance is the odometer's, its slope the route map's and its mass the consist entry's,
    each with its error. ``actuator_faults`` make the brake drives or the magnet device fail
    on the plant (:mod:`envs.physics.actuators`); ``info["sensor_faults"]`` and
    ``info["actuator_faults"]`` give the faults that have begun.

    ## Rewards
    On stopping within 40 m with no wheel ever locked: ``stop_bonus`` (100) plus
    ``stop_margin`` (20) x (40 - x) / 40; -5 per metre beyond 40 m; -100 (plus the
    overshoot for the rest of the way) on a runaway or at 40 m + margin; -20 per second with
    a wheel locked; small penalties for magnet use (0.1 per metre sliding) and torque jumps
    (0.5 per full range). Each component is in ``info["reward_components"]``;
    ``info["cost"]`` is 1.0 while a wheel is locked.

    ## Starting State
    Static equilibrium on the slope at the scenario's speed, wheels rolling, torque 0,
    magnet raised. ``scenario=None`` draws slope U(0, 50) per mille, mass U(20, 250) t, the
    rail condition, speed U(1.5, 4.5) m/s and the device (3 in 4) from ``self.np_random``.

    ## Episode End
    Terminated when the train stops (speed < 0.02 m/s), runs 10 m past the 40 m limit, or
    runs away (2 m/s above its initial speed); truncated by ``max_episode_steps`` (600 =
    60 s). ``info`` carries ``stop_distance_m``, ``success``, ``wheel_lock``,
    ``feasible_estimate``.

    ## Arguments
    scenario (None = randomized, a name such as "paper-stage2" / "slope-20", a config dict
    or a Scenario), dt (control step, s; a multiple of the 5 ms physics step), action_type,
    per_axle, per_section, torque_levels, observation, sensor_noise, reward_weights (partial
    dict over DEFAULT_REWARD_WEIGHTS), max_torque_nm, randomize (field -> (lo, hi) or list),
    overshoot_margin_m, runaway_margin_m_s (all fields of :class:`envs.config.EnvConfig`,
    validated there), render_mode (None | "rgb_array"). ``reset(options=...)`` overrides
    scenario fields per episode; braking-program fields (``torque_nm``, ``magnet``) are
    rejected. See docs/env.md.

    ## Version History
    * v2 (minebrake 0.4.0): the `sensors` observation's distance and distance left from odometry (the
      ground-speed reading integrated, the wheels bridging it), its slope from the route map
      and its mass from the consist entry, each with a per-episode error; actuator faults on
      the plant (`actuator_faults`), the torque feedback reading the torque the wheels get;
      sensor faults of kind `scale` and on groups of channels (a common cause).
    * v1 (minebrake 0.3.0): the sensor model and sensor faults of the `sensors` observation,
      a 5 ms physics step (docs/env.md).
    * v0 (minebrake 0.1.0 and 0.2.0): initial version; 0.2.0 added load transfer between the
      axles, the torque's fast release, the implicit creep solve and lock-up at the adhesion
      peak under the same id.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Any = None, *, render_mode: str | None = None,
                 **kwargs: Any) -> None:
        super().__init__()
        self.config = EnvConfig.from_kwargs(scenario=scenario, **kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, int(round(1.0 / self.config.dt)))}
        self.core = BrakingCore(self.config, 1)
        self.action_space = self.core.action_space
        self.observation_space = self.core.observation_space
        self.sim = Sim(self.core)
        self._all = np.ones(1, dtype=np.bool_)
        self._needs_reset = True
        self._history: list[tuple] = []
        self._renderer: Any = None

    @property
    def setup(self) -> EnvConfig:
        """The validated settings (an alias of ``config``)."""
        return self.config

    # -- Gymnasium API -------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.core.reset_rows([0], [self.np_random], options)
        self._needs_reset = False
        self._history = [self._snapshot()] if self.render_mode else []
        return self.core.obs[0].copy(), self.core.row_info(0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        core = self.core
        if core.step(core.as_array(action, batched=False), self._all) >= 0:
            raise core.action_error(action, 0)
        if core.noise_pos[0] >= NOISE_BLOCK:  # the noise of the next steps
            core.refill_noise((0,), (self.np_random,))
        status = core.status[0]
        terminated = bool(status[ST_TERM])
        self._needs_reset = terminated
        if self.render_mode:
            self._history.append(self._snapshot())
        return core.obs[0].copy(), float(status[ST_REWARD]), terminated, False, core.row_info(0)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = Renderer()
        return self._renderer.draw(self._history, self.core.row_info(0)["scenario"])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _snapshot(self) -> tuple:
        return snapshot(self.core.R[0, R_TIME], self.core.batch.meas[0])

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d["_renderer"] = None
        return d
