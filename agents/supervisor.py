"""The safety supervisor: fail-safe braking around any controller that reads the `sensors`
observation (the slip controller, the learned one, a user's own), without knowing its inside.

Every control step it checks the sensor readings before the controller sees them, and the
controller's torque after it answers, as a type-approved wheel-slide protection does
(docs/supervisor.md):

* **Plausibility checks between redundant measurements.** A reading that does not change
  while the train moves (frozen: stuck or dead), a wheel at rest while its axle partner
  turns, the two wheels of an axle apart (they share a stiff axle), a wheel faster than the
  train, a ground speed that reads 0 at speed for too long, jumps away from the speed the
  accelerometer carries, or reads below every wheel, an accelerometer that disagrees with the
  reference speed's slope, a torque feedback that disagrees with the drive's model of the
  torque commanded. A channel that fails is *isolated* for the rest of the episode, and a
  healthy partner stands in for it: the other wheel of its axle, the reference speed built
  from the fastest wheel and the accelerometer, the reference deceleration, the modelled
  torque. A single ground-speed dropout at speed is bridged by the accelerometer.
* **A safety timer per axle.** The torque may be held below a floor (`floor_share` of the
  fallback torque) for at most `timer_s` while the train moves; then the fallback torque is
  restored, for as long as the controller asks for less than the floor: a stuck "slide"
  never takes the brake away.
* **A fallback braking mode.** When too few healthy channels remain (an axle without a
  healthy wheel, or neither the ground speed nor the accelerometer, or three channels
  isolated), it brakes with the fallback program (`agents.fallback`: the largest constant
  torque that does not lock on the worst rail, for the mass, slope and device the first
  observation of the episode reads; magnet down).
* **Diagnostics**: which channel was isolated, when and why (:meth:`Supervisor.diagnostics`).

It reads only the observation, and is configured with the env's control step and torque
range, the drive's nominal dynamics and the sensors' datasheet values (:data:`DATASHEET`),
never with a case's drawn sensor settings or the simulator's state.

The checks run compiled over N trains (:func:`check` and :func:`guard`), one row a train, in
the modules of ``agents.supervision``: ``layout`` (the settings, the parameters and the
per-train state as named records: every field with its unit and meaning, the one place that
knows their layout), ``checks`` (each plausibility check a small compiled function),
``reference`` (the reference speed, the calibration, the inertial track and the rolling
check), ``step`` (one step's checks in their order, and the stand-ins), ``timer`` (the
drive's model, the safety timer, the creep guard and a rolling check's relief),
``handover`` (what the actuator monitor and the fallback are handed) and ``actuator`` (the
actuator monitor). This module keeps the configuration (:data:`SETTINGS`, :data:`NOMINAL`,
:data:`DATASHEET`, :func:`decel_bounds`) and the drivers (:class:`SupervisorCore`,
:class:`Supervisor`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numba as nb
import numpy as np

from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.rules import MAX_TORQUE_NM
from envs.sensors import SENSOR_CHANNELS, SENSOR_PARAMETERS

from .fallback import fallback_torque
from .supervision import handover
from .supervision.layout import (I_DEVICE, I_MASS, I_SLOPE, NP, NS, PARAMS_DTYPE,
                                 PARAMS_FIELDS, REASONS, SETTING_NAMES, SETTINGS, STATE_DTYPE,
                                 STATE_FIELDS, params_of, records, slot)
from .supervision.step import check
from .supervision.timer import drive_model, guard

__all__ = ["DATASHEET", "MONITOR_SETTINGS", "NOMINAL", "NP", "NS", "PARAMS_FIELDS", "REASONS",
           "SETTINGS", "SETTING_NAMES", "STATE_FIELDS", "Supervisor", "SupervisorCore", "check",
           "check_settings", "decel_bounds", "default_settings", "guard", "sensor_parameters"]

# the slots of a parameter row that callers read (the layout's names: PARAMS_FIELDS)
P_DT, P_MAXTQ = slot(PARAMS_DTYPE, "dt"), slot(PARAMS_DTYPE, "max_torque")
P_RMIN, P_LAT = slot(PARAMS_DTYPE, "radar_min"), slot(PARAMS_DTYPE, "latency")
P_RPERIOD, P_RNOISE = slot(PARAMS_DTYPE, "radar_period"), slot(PARAMS_DTYPE, "radar_noise")
P_WNOISE, P_FREEZE_ON = slot(PARAMS_DTYPE, "wheel_noise"), slot(PARAMS_DTYPE, "freeze_on")


@nb.njit(cache=True)
def _actuator(T: float, cmd: float, P: np.ndarray) -> float:
    """The drive's torque after one control step toward `cmd`, from a parameter row `P`
    (NP float64 slots): ``agents.supervision.timer.drive_model``."""
    return drive_model(T, cmd, params_of(P))


def default_settings() -> dict[str, float]:
    """The supervisor's settings at their defaults."""
    return {k: float(v[0]) for k, v in SETTINGS.items()}


def check_settings(settings: Mapping[str, float] | None) -> dict[str, float]:
    """The supervisor's settings: the defaults updated with `settings` (each a number >= 0)."""
    out = default_settings()
    for k, v in (settings or {}).items():
        if k not in SETTINGS:
            raise ValueError(f"unknown supervisor setting {k!r}; known: {list(SETTINGS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ValueError(f"supervisor setting {k!r} must be a number >= 0, got {v!r}")
        out[k] = float(v)
    return out


#: the sensors' datasheet: the value (the `default`) of each `envs.sensors.SENSOR_PARAMETERS`
#: entry.
DATASHEET: dict[str, float] = {k: float(p.default) for k, p in SENSOR_PARAMETERS.items()}
#: the sensors as the supervisor is configured for them: the worse end of each parameter's
#: typical range (the slowest radar update, the largest latency and noise, the highest radar
#: minimum speed the type allows). A type-approved unit is configured once for the whole range
#: of sensors it may be fitted with, never with one case's draws.
NOMINAL: dict[str, float] = {
    k: float(p.typical[1] if p.harsh == "hi" else p.typical[0])
    for k, p in SENSOR_PARAMETERS.items()}


def sensor_parameters() -> np.ndarray:
    """What the checks know of the sensors fitted (:data:`NOMINAL`), in the layout of a
    parameter row from its field `radar_min` on (PARAMS_FIELDS): the radar's minimum speed,
    the latency, the radar's update period and noise, the wheels' noise and jitter, and which
    channels are noisy (only a noisy channel can be caught frozen: the datasheet's noise,
    :data:`DATASHEET`)."""
    d, n = DATASHEET, NOMINAL
    noise = {"wheel": d["wheel_noise_m_s"] + d["wheel_jitter"], "speed": d["radar_noise_m_s"],
             "decel": d["accel_noise_m_s2"], "torque": d["torque_noise_nm"]}
    flags = [1.0 if noise["wheel" if c.startswith("wheel") else c.split("_")[0]] > 0.0 else 0.0
             for c in SENSOR_CHANNELS]
    return np.array([n["radar_min_speed_m_s"], n["latency_s"], n["radar_period_s"],
                     n["radar_noise_m_s"], n["wheel_noise_m_s"], n["wheel_jitter"], *flags])


def decel_bounds(mass_t: float, slope_permille: float, device: bool) -> tuple[float, float]:
    """The largest and the smallest deceleration (m/s^2) a train can have: every wheel at
    the best named rail's peak adhesion (dry, mu0 0.55), the magnet's pole-shoe friction and
    extra wheel load where fitted, the rolling resistance, less the slope's pull; the least,
    the slope's pull with no brake. The consist's mass and the route map's slope are read
    with their typical errors (the bound holds for the lighter, steeper, flatter train)."""
    from envs.physics.params import G0, RAIL_CONDITIONS, TrainParams

    p = TrainParams()
    mu = max(a.mu0 for a in RAIL_CONDITIONS.values())
    m_err = NOMINAL["mass_error"]
    s_err = NOMINAL["slope_error_permille"]
    n_wheel = p.loco.static_wheel_load_n
    mag = p.magnet
    f = 4.0 * mu * (n_wheel + (mag.extra_wheel_load_n if device else 0.0))
    if device:
        f += 4.0 * mag.extra_wheel_load_n / math.tan(math.radians(mag.thrust_angle_deg))
    m_loco = 4.0 * n_wheel / G0
    m = m_loco + max(mass_t, 0.0) * 1000.0 * (1.0 - m_err)
    hi = f / m + G0 * p.loco.rolling_resistance - G0 * (slope_permille - s_err) / 1000.0
    lo = -G0 * (slope_permille + s_err) / 1000.0
    return hi + 0.2, lo - 0.2  # the accelerometer's bias and noise on top


#: the actuator monitor's settings under the supervisor: its defaults, but no raise of the
#: healthy axle's command on the other's torque loss (the controller under the supervisor
#: already brakes each axle to its own slip limit; on the fault-sweep's lost-axle cases the
#: raise shortened the runs by 1-2 m and locked the healthy axle in 1-4 % of the steps)
MONITOR_SETTINGS: dict[str, float] = {"raise_share": 0.0}


class SupervisorCore:
    """The checks, stand-ins, timer and fallback for N trains, without a controller: the
    training loop of the learned controller runs it between the env and the policy
    (`agents.learned.SetpointVecEnv`), :class:`Supervisor` around a controller's predict.

    ``repair(obs, starts)`` before the controller, ``protect(actions)`` after it; every row
    has the same parameters (the settings, the env's control step and torque range, the
    sensors' datasheet, :meth:`configure`). Beside the checks it runs, on every row every
    step, the actuator monitor (`agents.supervision.actuator.ActuatorMonitor`: a torque
    feedback's mismatch is decided by the deceleration, actuator first) and the fallback
    (`agents.fallback.FallbackCore`, on the repaired observation, tracking the torque
    applied until the fallback mode starts, then braking)."""

    def __init__(self, settings: Mapping[str, float] | None = None) -> None:
        from .fallback import FallbackCore
        from .supervision.actuator import ActuatorMonitor

        self.settings = check_settings(settings)
        self.S = np.zeros((0, NS))
        self.monitor = ActuatorMonitor(MONITOR_SETTINGS)
        self.fallback = FallbackCore()
        self.configure(None)

    def configure(self, env: Any) -> None:
        """Take from `env` (None: the env's defaults) the control step and the torque range,
        for every train to come; the sensors are their datasheet's (:data:`DATASHEET`), never
        the env's drawn settings."""
        from envs.physics.params import TrainParams

        from .baselines import env_setting

        act = TrainParams().actuators
        p = np.zeros(NP)  # one parameter row (PARAMS_FIELDS)
        rec = p.view(PARAMS_DTYPE)
        for k in SETTING_NAMES:
            rec[k] = self.settings[k]
        rec["dt"] = float(env_setting(env, "dt", 0.1))
        rec["max_torque"] = float(env_setting(env, "max_torque_nm", MAX_TORQUE_NM))
        rec["tau"] = act.torque_lag_s
        rec["rise"] = act.torque_rate_nm_s
        rec["release"] = act.torque_release_rate_nm_s
        p[P_RMIN:] = sensor_parameters()
        self.default = p
        self.P = np.tile(p, (self.S.shape[0], 1))
        from .supervision.actuator import ActuatorMonitor

        self.monitor = ActuatorMonitor(MONITOR_SETTINGS, dt=p[P_DT], max_torque_nm=p[P_MAXTQ])
        self.fallback.configure(p[P_DT], p[P_MAXTQ])
        self._fresh(self.S.shape[0])

    def _fresh(self, n: int) -> None:
        """The monitor's and the fallback's rows for `n` trains, and the step's hand-overs."""
        from .fallback import STATE as FB_STATE

        self.monitor.reset(n)
        self.fallback.state = np.zeros(n, dtype=FB_STATE)
        self._fb_cmd = np.zeros((n, 2))
        self._fb_mag = np.zeros(n, dtype=np.bool_)
        self._factors = np.ones((n, 2))
        self._lower = np.zeros(n, dtype=np.bool_)
        self._magnet = np.zeros(n)  # the share of the magnet commanded down, last step

    def ensure(self, n: int) -> bool:
        """Rows for `n` trains: True if they were (re)made (every train then starts afresh,
        with the parameters of :meth:`configure` for all)."""
        if self.S.shape[0] == n and self.monitor.S.shape[0] == n:
            return False
        self.S = np.zeros((n, NS))
        self.P = np.tile(self.default, (n, 1))
        self._fresh(n)
        return True

    def _rows(self, n: int, starts: np.ndarray) -> np.ndarray:
        return np.ones(n, dtype=np.bool_) if self.ensure(n) else starts

    @property
    def state(self) -> np.ndarray:
        """The trains' state as records (N,) of STATE_FIELDS: a view of the rows ``S``."""
        return records(self.S, STATE_DTYPE)

    @property
    def params(self) -> np.ndarray:
        """The trains' parameters as records (N,) of PARAMS_FIELDS: a view of the rows ``P``."""
        return records(self.P, PARAMS_DTYPE)

    def repair(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Check a batch of observations (B, n_obs) and return the repaired copy the
        controller reads; rows in `starts` begin an episode."""
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        starts = self._rows(obs.shape[0], np.asarray(starts, dtype=np.bool_))
        st = self.state
        for b in np.flatnonzero(starts):  # the fallback program of this train
            device = bool(obs[b, I_DEVICE] > 0.5)
            st["tfb"][b] = fallback_torque(float(obs[b, I_MASS]) * OBS_SCALE["mass"],
                                           float(obs[b, I_SLOPE]) * OBS_SCALE["slope"],
                                           device)
            st["device"][b] = 1.0 if device else 0.0
            st["ahi"][b], st["alo"][b] = decel_bounds(
                float(obs[b, I_MASS]) * OBS_SCALE["mass"],
                float(obs[b, I_SLOPE]) * OBS_SCALE["slope"], device)
        # the actuator monitor on the raw readings and what was applied in the last step;
        # a torque feedback it finds faulty (the deceleration followed the command) is
        # isolated, its stand-in the drive's model
        commanded = np.column_stack([st["cmd"][:, 0], st["cmd"][:, 1], self._magnet])
        self._factors, self._lower, _ = self.monitor.update(obs, commanded, starts)
        handover.isolate_torque_sensors(st, self.monitor.torque_sensor_faults(), starts, obs)
        was = st["fallback"] > 0.0
        out = np.empty_like(obs)
        check(obs, starts, self.P, self.S, out)
        # the torque feedback the controller reads: the monitor's view (the model while a
        # mismatch is undecided or the sensor failed; the feedback once the actuator did)
        handover.torque_view(st, out, self.monitor.controller_view(out),
                             self.monitor.S["verdict"], self.monitor.applied)
        # the fallback on every row: where its mode begins it takes over from the torque
        # applied (at least its first application), its counts from there
        handover.begin_fallback(st, self.fallback.state, was, starts,
                                self.fallback.settings["start_share"], out)
        self._fb_cmd, self._fb_mag = self.fallback.act(out, starts)
        handover.blind_axles(st, self._fb_cmd)
        return out

    def protect(self, action: np.ndarray) -> np.ndarray:
        """The guarded actions (B, n_act) for the trains of the last :meth:`repair`."""
        act = np.array(action, dtype=np.float64, copy=True).reshape(self.S.shape[0], -1)
        guard(act, self.P, self.S, self._fb_cmd, self._fb_mag, self._factors, self._lower)
        self._magnet = np.where(act[:, -1] > 0.0, 1.0, 0.0)
        handover.shadow_applied(self.state, self.fallback.state)
        return act.astype(np.float32)

    def diagnostics(self, row: int = 0) -> dict[str, Any]:
        """What the supervisor found on train `row` this episode: the isolated channels with
        the time (s since the start) and the reason, when the fallback began (None: never) and
        how long the safety timer held an axle's floor (s), the rolling checks run, and the
        actuators the monitor found failing ({target: {"t_s", "kind"}})."""
        if self.S.shape[0] <= row:
            return {"isolated": {}, "fallback_s": None, "timer_s": 0.0, "rolling_checks": 0,
                    "actuators": {}}
        s = self.state[row]
        iso = {c: {"t_s": float(s["iso_t"][i]), "reason": REASONS[int(s["why"][i])]}
               for i, c in enumerate(SENSOR_CHANNELS) if s["iso"][i] > 0.0}
        return {"isolated": iso,
                "fallback_s": float(s["fallback_t"]) if s["fallback"] > 0.0 else None,
                "timer_s": float(s["over"][0] + s["over"][1]),
                "rolling_checks": int(s["roll_n"]),
                "actuators": self.monitor.diagnostics(row)["actuators"]}


class Supervisor:
    """The safety supervisor around `inner`, a controller of the `sensors` observation with
    SB3's ``predict`` (see the module doc). ``predict`` takes one observation (n_obs,) or a
    batch (n, n_obs) and hands the inner controller the repaired observation in the same
    shape, with ``episode_start`` as given, as it would get them bare; ``reset``, ``bind``
    and ``env_kwargs`` pass through."""

    privileged = False
    batched = property(lambda self: getattr(self.inner, "batched", False) is True)  #: as inner

    def __init__(self, inner: Any, name: str | None = None,
                 settings: Mapping[str, float] | None = None) -> None:
        if not hasattr(inner, "predict"):
            raise TypeError(f"the supervisor wraps a controller with predict(), got {inner!r}")
        if getattr(inner, "privileged", False):
            raise ValueError(f"{getattr(inner, 'name', inner)!r} reads the simulator: the "
                             "supervisor checks sensors, which it does not read")
        kw = dict(getattr(inner, "env_kwargs", {}) or {})
        if kw.get("observation", "sensors") != "sensors":
            raise ValueError("the supervisor needs a controller of the 'sensors' observation")
        self.inner = inner
        self.name = name or getattr(inner, "name", "policy")
        self.core = SupervisorCore(settings)

    @property
    def settings(self) -> dict[str, float]:
        return dict(self.core.settings)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        kw = dict(getattr(self.inner, "env_kwargs", {}) or {})
        kw.setdefault("observation", "sensors")
        return kw

    def bind(self, env: Any) -> "Supervisor":
        """Bind the controller, and take the env's control step and torque range (the
        sensors' settings are the datasheet's, :data:`DATASHEET`)."""
        if hasattr(self.inner, "bind"):
            self.inner.bind(env)
        self.core.configure(env)
        return self

    def reset(self) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset()
        self.core.S = np.zeros((0, NS))

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim not in (1, 2) or obs.shape[-1] != len(SENSOR_OBS_NAMES):
            raise ValueError(f"the supervisor reads the 'sensors' observation "
                             f"({len(SENSOR_OBS_NAMES)} entries), got shape {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        n = batch.shape[0]
        starts = (np.zeros(n, dtype=bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, dtype=bool), (n,)).copy())
        fixed = self.core.repair(batch, starts)
        # the inner controller gets what it would get bare: one observation (n_obs,) for
        # one, a batch for a batch, and episode_start as given
        act, state = self.inner.predict(fixed[0] if single else fixed, state=state,
                                        episode_start=episode_start,
                                        deterministic=deterministic)
        act = np.asarray(act, dtype=np.float64)
        want = "(2,) or (3,)" if single else f"({n}, 2) or ({n}, 3)"
        if act.ndim != obs.ndim or act.shape[-1] not in (2, 3) or (not single
                                                                   and act.shape[0] != n):
            raise ValueError(f"{self.name}: the controller under the supervisor returned an "
                             f"action of shape {act.shape} for an observation of shape "
                             f"{obs.shape}; expected {want}")
        if not np.all(np.isfinite(act)):
            row = act if single else act[np.flatnonzero(~np.isfinite(act).all(axis=1))[0]]
            raise ValueError(f"{self.name}: the controller under the supervisor returned a "
                             f"non-finite action {row.tolist()!r}")
        guarded = self.core.protect(act.reshape(n, -1))
        return (guarded[0] if single else guarded), state

    def diagnostics(self, row: int = 0) -> dict[str, Any]:
        """:meth:`SupervisorCore.diagnostics` of train `row`."""
        return self.core.diagnostics(row)

    def __repr__(self) -> str:
        return f"<Supervisor {self.name} around {self.inner!r}>"
