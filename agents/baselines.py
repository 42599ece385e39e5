"""Baseline braking controllers with the SB3 ``predict`` interface (see `agents.base`).

* :class:`FixedTorque` - the paper's programs: a constant torque, magnet off or on.
* :class:`BestFixed` - the constant torque that stops a scenario shortest without lock-up:
  the lock threshold of :func:`best_fixed_torque` (cached per scenario).
* :class:`SlipController` - classic wheel-slide protection from the observation only:
  regulates the largest measured slip toward a set point near the adhesion peak and lowers
  the magnet when the slope or the slip calls for it.
* :class:`Oracle` - knows the true adhesion law and the true wheel loads, and commands on
  each axle the torque that holds its weaker wheel at the peak of the creep curve (with
  slip capped below the lock threshold); the magnet is lowered whenever it is fitted.

The one constant-torque run and the one lock-threshold search of the project are
:func:`fixed_run` and :func:`best_fixed_torque` (the compiled code is `envs.physics.runs`,
the definition - horizon, lock check, tolerance - is :data:`RUN_T_END_S`,
:data:`RUN_CHECK_S`, :data:`SEARCH_TOL_NM` and the rules of `envs.rules`). `best-fixed` in
`evaluate`, in `mass` and in `reproduce` all go through them.

Each controller has a *physical core* (``command(...) -> (torque per axle N m, magnet)``)
that `envs.simulate.simulate` can drive directly, and an env-facing ``predict`` that decodes
the observation (`OBS_NAMES`, `OBS_SCALE` of `envs.mine_train_env`) and encodes the action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from envs.observation import SENSOR_OBS_NAMES
from envs.physics import oracle as physics_oracle
from envs.physics import runs
from envs.physics.params import TrainParams
from envs.rules import BRAKING_PATH_LIMIT_M, LOCK_SLIP, MAX_TORQUE_NM, is_success
from envs.scenarios import Scenario, make_scenario

from .base import BasePolicy

#: The one constant-torque run: its horizon (s), how far it runs (m: twice the 40 m path, so
#: that a lock-up soon after a failed stop still counts) and how often it checks the slip
#: for lock-up (s; a lock-up persists for seconds). It also ends at the stop and at a lock-up.
RUN_T_END_S = 120.0
RUN_X_MAX_M = 2 * BRAKING_PATH_LIMIT_M
RUN_CHECK_S = 0.05
#: The one lock-threshold search: the best fixed torque is found to this, N m.
SEARCH_TOL_NM = 1.0


# ---------------------------------------------------------------------------
# action and observation helpers (the env contract)
# ---------------------------------------------------------------------------
def torque_action(torque_nm: np.ndarray | float, max_torque_nm: float) -> np.ndarray:
    """Torque per wheel (N m) -> action value in [-1, 1] (linear 0..max_torque_nm)."""
    return np.clip(2.0 * np.asarray(torque_nm, dtype=float) / max_torque_nm - 1.0, -1.0, 1.0)


def env_setting(env: Any, name: str, default: Any) -> Any:
    """A constructor setting of a (possibly wrapped) MineTrainBraking env, or of the env
    inside an SB3 VecEnv (wrappers and the adapter: through ``.venv``), else `default`."""
    u = None if env is None else getattr(env, "unwrapped", env)
    while u is not None:
        for holder in (getattr(u, "setup", None), u, getattr(u, "config", None)):
            if holder is None:
                continue
            if isinstance(holder, Mapping) and name in holder:
                return holder[name]
            if hasattr(holder, name):
                return getattr(holder, name)
        u = getattr(u, "venv", None)
    return default


def env_action_dim(env: Any) -> int:
    if env is None:
        return 2
    shape = getattr(getattr(env, "single_action_space", None) or env.action_space, "shape", None)
    if not shape or len(shape) != 1 or shape[0] not in (2, 3):
        raise ValueError(f"baselines need the continuous action space (2,) or (3,), got {shape!r}")
    return int(shape[0])


def encode(torque_axle: np.ndarray, magnet: np.ndarray, action_dim: int,
           max_torque_nm: float) -> np.ndarray:
    """(B, 2) torque per axle and (B,) magnet flag -> (B, action_dim) actions."""
    tq = torque_action(torque_axle, max_torque_nm)
    mg = np.where(np.asarray(magnet, dtype=bool), 1.0, -1.0)
    if action_dim == 2:
        return np.column_stack([np.min(tq, axis=1), mg]).astype(np.float32)
    return np.column_stack([tq[:, 0], tq[:, 1], mg]).astype(np.float32)


class ObsDecoder:
    """Physical quantities from a batch of observations of the named layout (OBS_SCALE)."""

    def __init__(self, names: tuple[str, ...] | None = None) -> None:
        from envs.observation import OBS_NAMES, OBS_SCALE

        self.names = tuple(OBS_NAMES if names is None else names)
        self.scale = dict(OBS_SCALE)

    def has(self, name: str) -> bool:
        return name in self.names

    def get(self, obs: np.ndarray, name: str) -> np.ndarray:
        if name not in self.names:
            raise ValueError(f"the observation has no {name!r} (it has {self.names})")
        return obs[:, self.names.index(name)].astype(float) * float(self.scale.get(name, 1.0))


def env_obs_names(env: Any) -> tuple[str, ...] | None:
    """The observation names of a (possibly wrapped) MineTrainBraking env, if it has them."""
    cfg = getattr(getattr(env, "unwrapped", env), "config", None)
    return tuple(cfg.obs_names) if cfg is not None and hasattr(cfg, "obs_names") else None


# ---------------------------------------------------------------------------
# fixed torque
# ---------------------------------------------------------------------------
class FixedTorque(BasePolicy):
    """Constant torque per wheel (N m) and a constant magnet command: the paper's programs."""

    def __init__(self, torque_nm: float, magnet: bool = False, *, action_dim: int = 2,
                 max_torque_nm: float = MAX_TORQUE_NM) -> None:
        super().__init__(action_dim)
        t = float(torque_nm)
        if not math.isfinite(t) or t < 0 or t > max_torque_nm:
            raise ValueError(f"fixed torque must be in [0, {max_torque_nm}] N m, got {torque_nm!r}")
        self.torque_nm, self.magnet, self.max_torque_nm = t, bool(magnet), float(max_torque_nm)
        self.name = f"fixed:{t:g}" + ("+magnet" if magnet else "")

    def command(self, t: float = 0.0, meas: Mapping[str, Any] | None = None) -> tuple[float, bool]:
        return self.torque_nm, self.magnet

    __call__ = command

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        b = obs.shape[0]
        return encode(np.full((b, 2), self.torque_nm), np.full(b, self.magnet), self.action_dim,
                      self.max_torque_nm)


# ---------------------------------------------------------------------------
# the one constant-torque run and the one lock-threshold search
# ---------------------------------------------------------------------------
def run_params(scenario: Scenario, pole_friction: bool = True) -> TrainParams:
    """The model parameters of `scenario`; ``pole_friction=False`` is the load-only device
    (the ``+load`` variants): the lowered sections add the wheel load N_F, their pole shoes
    do not brake (``MagnetDevice.pole_shoe_braking = 0``)."""
    tp = scenario.params()
    return tp if pole_friction else tp.replace(magnet={"pole_shoe_braking": 0.0})


def fixed_run(scenario: Scenario, torque_nm: float, magnet: bool, *, pole_friction: bool = True,
              t_end_s: float = RUN_T_END_S, check_s: float = RUN_CHECK_S,
              hold_s: float = math.inf) -> runs.FixedRun:
    """A constant-torque run of `scenario` (`envs.physics.runs.fixed_run`) that ends at the
    first lock-up, at the stop, past :data:`RUN_X_MAX_M` or at the horizon; magnet only if the
    device is fitted. `hold_s`: end that long after the torque ramp (Fig. 5's runs)."""
    return runs.fixed_run(run_params(scenario, pole_friction), scenario.speed_m_s, torque_nm,
                          bool(magnet and scenario.device_available),
                          x_max_m=RUN_X_MAX_M, t_end_s=t_end_s, check_s=check_s,
                          hold_s=hold_s)


def run_success(run: runs.FixedRun) -> bool:
    """The success rule (`envs.rules.is_success`) on a constant-torque run."""
    return bool(is_success(run.stopped, run.distance_m, run.locked))


def best_fixed_torque(scenario: Scenario | str | Mapping[str, Any], magnet: bool,
                      max_torque_nm: float = MAX_TORQUE_NM, *, pole_friction: bool = True,
                      tol_nm: float = SEARCH_TOL_NM, t_end_s: float = RUN_T_END_S,
                      check_s: float = RUN_CHECK_S, hold_s: float = math.inf,
                      hint_nm: float | None = None) -> runs.Threshold:
    """The constant torque in [0, max_torque_nm] that stops `scenario` shortest without
    lock-up: the lock threshold (`envs.physics.runs.lock_threshold`) of :func:`fixed_run`.

    Without lock-up the stop shortens as the torque rises, so the shortest lock-free stop is
    at the largest lock-free torque; a train that stops nowhere within 40 m gets the
    strongest lock-free braking. `hint_nm` (a nearby threshold) only saves runs.
    """
    sc = scenario if isinstance(scenario, Scenario) else make_scenario(scenario)
    return runs.lock_threshold(run_params(sc, pole_friction), sc.speed_m_s,
                               bool(magnet and sc.device_available),
                               x_max_m=RUN_X_MAX_M, t_end_s=t_end_s, check_s=check_s,
                               tol_nm=tol_nm, max_torque_nm=max_torque_nm, hold_s=hold_s,
                               hint_nm=hint_nm)


_SEARCH_CACHE: dict[tuple, runs.Threshold] = {}


def scenario_key(scenario: Scenario) -> tuple:
    """A hashable key of a scenario's train, track and rail (its config)."""
    return tuple(sorted((k, repr(v)) for k, v in scenario.config().items()))


def cached_best_fixed(scenario: Scenario, magnet: bool,
                      max_torque_nm: float = MAX_TORQUE_NM) -> runs.Threshold:
    """:func:`best_fixed_torque`, cached per (scenario config, magnet, max torque)."""
    key = (scenario_key(scenario), bool(magnet), float(max_torque_nm))
    if key not in _SEARCH_CACHE:
        _SEARCH_CACHE[key] = best_fixed_torque(scenario, magnet, max_torque_nm)
    return _SEARCH_CACHE[key]


def env_sim(env: Any) -> Any:
    """The simulator handle `env.unwrapped.sim` (scenario, params, state) of a single env."""
    if env is None:
        raise ValueError("this baseline needs the env (it reads env.unwrapped.sim); "
                         "pass env= to load_policy or the constructor")
    sim = getattr(getattr(env, "unwrapped", env), "sim", None)
    if sim is None:
        raise ValueError(f"{env!r} has no .unwrapped.sim; privileged baselines need MineTrainBraking-v0")
    return sim


class BestFixed(BasePolicy):
    """Per scenario the best constant torque (:func:`best_fixed_torque`), magnet off or on.

    Privileged: reads the current scenario from ``env.unwrapped.sim.scenario`` (the search
    knows the rail condition), so it is the best any fixed program can do on that scenario.
    """

    privileged = True

    def __init__(self, magnet: bool = False, env: Any = None, *,
                 max_torque_nm: float | None = None) -> None:
        super().__init__(env_action_dim(env))
        self.magnet = bool(magnet)
        self.env = env
        self.max_torque_nm = float(max_torque_nm or env_setting(env, "max_torque_nm", MAX_TORQUE_NM))
        self.name = "best-fixed" + ("+magnet" if magnet else "")

    def for_scenario(self, scenario: Scenario) -> runs.Threshold:
        return cached_best_fixed(scenario, self.magnet, self.max_torque_nm)

    def command(self, scenario: Scenario) -> tuple[float, bool]:
        return self.for_scenario(scenario).torque_nm, self.magnet

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        if obs.shape[0] != 1:
            raise ValueError("best-fixed reads one env's scenario: predict one observation at a time")
        torque, mag = self.command(env_sim(self.env).scenario)
        return encode(np.full((1, 2), torque), np.array([mag]), self.action_dim, self.max_torque_nm)


# ---------------------------------------------------------------------------
# slip controller (wheel-slide protection) from measurements only
# ---------------------------------------------------------------------------
#: creep reference-speed floor of the slip estimate, m/s (the model's own v_eps)
SLIP_V_EPS_M_S = 0.05
#: the slip controller never aims above this relative slip (below the lock-up rule's 0.5)
MAX_SLIP_TARGET = 0.4
#: the low-speed hold freezes a running mean of the torque over about this long, s
HOLD_AVERAGE_S = 1.0
#: below the hold speed a train that slows less than this, m/s^2, is creeping: its held
#: torque rises at STOP_RAMP_NM_S until it stops (0.05 raised the torque of a heavy train still
#: slowing at 0.04 and locked its lighter rear axle at 0.15 m/s; docs/benchmark.md, round 5)
CREEP_DECEL_M_S2 = 0.03
STOP_RAMP_NM_S = 200.0
#: below the hold speed an axle whose slip passes HOLD_RELEASE_SLIP has its held torque cut
#: to HOLD_RELEASE_SHARE of itself every control step (half the lock-up rule's slip)
HOLD_RELEASE_SLIP = 0.25
HOLD_RELEASE_SHARE = 0.7
#: ... while the train is faster than this, m/s (slower, the speed noise swamps the slip)
HOLD_RELEASE_SPEED = 0.2
#: a slide begins when an axle's slip passes this many set points (the torque memory)
SLIDE_RATIO = 2.0
#: the control step, s, until :meth:`SlipController.bind` reads the env's `dt` (its default)
CONTROL_STEP_S = 0.1
#: the per-train memory of the slip controller: field -> (shape per train, value at a start)
MEMORY_FIELDS: dict[str, tuple[tuple[int, ...], Any]] = {
    "latched": ((), False),  # the magnet is kept down
    "calibrating": ((), True), "ws_sum": ((), 0.0), "v_sum": ((), 0.0),  # speed calibration
    "v_hat": ((), np.nan),  # the body-speed observer (NaN: no step yet)
    "slip": ((4,), np.nan),  # the filtered slip (NaN: no step yet)
    "s_axle": ((2,), np.nan),  # each axle's slip at the last command (the law's P term)
    "sliding": ((2,), False), "memory": ((2,), np.inf),  # the torque memory per axle
    "tq_avg": ((2,), 0.0), "cap": ((2,), np.inf),  # the low-speed hold per axle
}


def axle_slip(slip: np.ndarray) -> np.ndarray:
    """Per-axle slip (B, 2) from the slips of the four wheels (B, 4): the mean of each axle's
    two wheels (they turn together on a stiff axle; the mean halves the noise variance)."""
    return np.column_stack([slip[:, 0:2].mean(axis=1), slip[:, 2:4].mean(axis=1)])


def measured_slip(v: np.ndarray, wheel_speed: np.ndarray) -> np.ndarray:
    """Relative slip per wheel from the ground-speed sensor `v` (B,) and the wheel
    circumferential speeds (B, 4): (v - omega r) / sqrt(v^2 + v_eps^2), as the model's."""
    return (v[:, None] - wheel_speed) / np.sqrt(v[:, None] ** 2 + SLIP_V_EPS_M_S ** 2)


class SlipController(BasePolicy):
    """Wheel-slide protection on what a locomotive measures, one torque per axle.

    Reads the `sensors` observation and keeps, per train, what a wheel-slide protection unit
    keeps between control steps:

    * **Ground-speed calibration.** While both axles brake with less than
      `calibrate_below_nm` the wheels roll (slip under 0.1 %), so the mean wheel speed is the
      true speed; the gain that maps the ground-speed sensor onto it is averaged over those
      steps and corrects the sensor from then on (a Doppler sensor's bias, up to a few %).
    * **Body-speed observer.** The speed the slips are measured against is the last estimate
      advanced by the measured deceleration and corrected toward the calibrated ground-speed
      reading with weight `speed_gain` (1: the raw sensor): a quarter of the sensor's noise.
    * **Slip estimate.** Per wheel (:func:`measured_slip` on the observed speed), low-pass
      filtered with weight `slip_filter` on the newest step; per axle the mean of its wheels.
    * **Torque law.** Each axle follows the incremental PI law
      ``cmd = T_meas + gain clip((s* - s) / s*, -3, 1) - damping clip((s - s_prev) / s*, -3, 3)``:
      with little slip the torque ramps at the actuator's rate, past the set point it backs
      off in proportion, and a rising slip sheds torque at once (`damping_nm`: without it the
      law cannot hold a set point past a falling-friction peak, where the slip is open-loop
      unstable). At low speed the set point is a slip velocity of at least
      `min_slip_speed_m_s` (s* >= u_min / V).
    * **Torque memory.** When an axle's slip passes twice its set point (a slide), the
      torque it began at, times `memory_share`, caps that axle's torque from then on; the
      cap creeps up at `probe_rate_nm_s` to find a better rail. Past a falling-friction
      peak (a dirty rail) the set point is unstable, and without the memory the axle cycles
      between slide and release.
    * **Low-speed hold.** Below `hold_speed_m_s` each axle's torque is frozen at
      `hold_share` of its mean over the last second: the last metre needs little braking,
      and there the speed noise swamps the slip, so pushing toward the peak only risks a
      lock-up; an axle that slides all the same (slip above HOLD_RELEASE_SLIP: a worse rail
      under it) has its held torque cut.
    * **Magnet.** Lowered (and kept down) when the device is fitted and the slope is at
      least `magnet_slope_permille`, or an axle reaches the set point, or the stop projected
      from the measured deceleration would not fit in the distance left.

    The defaults are tuned on the development set (`minebrake tune-slip`, docs/benchmark.md).
    """

    #: the env settings it needs: the deployable observation, one torque per axle
    env_kwargs = {"observation": "sensors", "per_axle": True}

    def __init__(self, slip_target: float = 0.06, gain_nm: float = 150.0,
                 magnet_slope_permille: float = 5.0, *, min_slip_speed_m_s: float = 0.02,
                 slip_filter: float = 1.0, hold_speed_m_s: float = 0.5,
                 calibrate_below_nm: float = 300.0, hold_share: float = 1.0,
                 memory_share: float = 0.9, probe_rate_nm_s: float = 300.0,
                 speed_gain: float = 0.1, damping_nm: float = 60.0, action_dim: int = 3,
                 max_torque_nm: float = MAX_TORQUE_NM) -> None:
        super().__init__(action_dim)
        #: the law's settings as given (constructor argument -> value; :meth:`settings`)
        self._settings = {
            "slip_target": slip_target, "gain_nm": gain_nm,
            "magnet_slope_permille": magnet_slope_permille,
            "min_slip_speed_m_s": min_slip_speed_m_s, "slip_filter": slip_filter,
            "hold_speed_m_s": hold_speed_m_s, "calibrate_below_nm": calibrate_below_nm,
            "hold_share": hold_share, "memory_share": memory_share,
            "probe_rate_nm_s": probe_rate_nm_s, "speed_gain": speed_gain,
            "damping_nm": damping_nm, "max_torque_nm": max_torque_nm}
        for name, v in (("slip_target", slip_target), ("gain_nm", gain_nm),
                        ("min_slip_speed_m_s", min_slip_speed_m_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        if not 0 < slip_target < LOCK_SLIP:
            raise ValueError(f"slip_target must be in (0, {LOCK_SLIP}), got {slip_target!r}")
        if not (math.isfinite(slip_filter) and 0 < slip_filter <= 1):
            raise ValueError(f"slip_filter must be in (0, 1], got {slip_filter!r}")
        for name, v in (("hold_speed_m_s", hold_speed_m_s),
                        ("calibrate_below_nm", calibrate_below_nm),
                        ("probe_rate_nm_s", probe_rate_nm_s), ("damping_nm", damping_nm)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        for name, v in (("hold_share", hold_share), ("memory_share", memory_share),
                        ("speed_gain", speed_gain)):
            if not (math.isfinite(v) and 0 < v <= 1):
                raise ValueError(f"{name} must be in (0, 1], got {v!r}")
        self.slip_target, self.gain_nm = float(slip_target), float(gain_nm)
        self.min_slip_speed = float(min_slip_speed_m_s)
        self.slip_filter, self.hold_speed = float(slip_filter), float(hold_speed_m_s)
        self.calibrate_below = float(calibrate_below_nm)
        self.hold_share = float(hold_share)
        self.memory_share, self.probe_rate = float(memory_share), float(probe_rate_nm_s)
        self.speed_gain, self.damping_nm = float(speed_gain), float(damping_nm)
        self.magnet_slope = float(magnet_slope_permille)
        self.max_torque_nm = float(max_torque_nm)
        self.dt = CONTROL_STEP_S
        self.name = "slip"
        self._dec = ObsDecoder(SENSOR_OBS_NAMES)
        self.reset()

    def settings(self) -> dict[str, float]:
        """The constructor settings of this controller (`SlipController(**settings())` is
        the same law)."""
        return {k: float(v) for k, v in self._settings.items()}

    def bind(self, env: Any) -> "SlipController":
        super().bind(env)
        names = env_obs_names(env)
        if names is not None:
            self._dec = ObsDecoder(names)
        self.dt = float(env_setting(env, "dt", CONTROL_STEP_S))  # the rates are per second
        return self

    def reset(self) -> None:
        self._state: dict[str, np.ndarray] = {}

    def sliding(self, rows: slice | np.ndarray = slice(None)) -> np.ndarray:
        """Whether each axle of the trains `rows` is in a slide, as of the last command
        (out of one at an episode's start after :meth:`update`), (B, 2) bool."""
        return self._state["sliding"][rows]

    def _rows(self, b: int, starts: np.ndarray) -> dict[str, np.ndarray]:
        """The per-train memory, (re)made for `b` trains; rows in `starts` begin afresh."""
        st = self._state
        if st.get("latched", np.zeros(0)).shape != (b,):
            st.update({k: np.full((b, *shape), value)
                       for k, (shape, value) in MEMORY_FIELDS.items()})
        for k, (_, value) in MEMORY_FIELDS.items():
            st[k][starts] = value
        return st

    def update(self, obs: np.ndarray, starts: np.ndarray) -> dict[str, np.ndarray]:
        """Advance the per-train memory by this step's observations (B, n_obs): the
        decoded measurements, with ``slip`` the calibrated, filtered slip (B, 4)."""
        m = self.sensed(obs)
        st = self._rows(obs.shape[0], np.asarray(starts, dtype=bool))
        self._estimate(m, st)
        return m

    def _estimate(self, m: dict[str, np.ndarray], st: dict[str, np.ndarray]) -> None:
        """One step of the calibration, the body-speed observer and the slip filter on the
        memory `st` (updated in place); sets ``m["v"]`` to the observed speed and
        ``m["slip"]``."""
        cal = st["calibrating"] & (m["torque"].max(axis=1) < self.calibrate_below)
        st["calibrating"] = cal
        st["ws_sum"][cal] += m["wheel_speed"][cal].mean(axis=1)
        st["v_sum"][cal] += m["v"][cal]
        gain = np.where(st["v_sum"] > 0.5, st["ws_sum"] / np.maximum(st["v_sum"], 1e-9), 1.0)
        v_meas = m["v"] * gain
        # body-speed observer: the last estimate advanced by the measured deceleration,
        # corrected toward the (calibrated) ground-speed sensor with weight speed_gain
        pred = st["v_hat"] - m["decel"] * self.dt
        st["v_hat"] = np.where(np.isnan(pred), v_meas, pred + self.speed_gain * (v_meas - pred))
        m["v"] = st["v_hat"].copy()
        raw = measured_slip(m["v"], m["wheel_speed"])
        prev, a = st["slip"], self.slip_filter
        st["slip"] = np.where(np.isnan(prev), raw, a * raw + (1.0 - a) * prev)
        m["slip"] = st["slip"].copy()

    def preview(self, obs: np.ndarray, b: int) -> dict[str, np.ndarray]:
        """Train `b`'s measurements (a batch of one) that :meth:`update` would give for one
        more observation, leaving the memory unchanged (the terminal observation of an
        episode that ended)."""
        m = self.sensed(np.asarray(obs, dtype=float).reshape(1, -1))
        self._estimate(m, {k: v[b:b + 1].copy() for k, v in self._state.items()})
        return m

    def command_batch(self, m: Mapping[str, np.ndarray],
                      target: np.ndarray | float | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The law on the measurements of :meth:`update` -> (torque (B,2), magnet (B,)).

        `target`: the slip set point, a scalar or per axle (B, 2); default `slip_target`."""
        st = self._state
        slip, torque, v = m["slip"], m["torque"], m["v"]
        s_axle = axle_slip(slip)
        tgt = np.broadcast_to(self.slip_target if target is None else target, s_axle.shape)
        # at low speed the target is a slip velocity of at least min_slip_speed: the relative
        # slip of a slow train is noisy, and its adhesion peak moves to large slips
        V = np.sqrt(v * v + SLIP_V_EPS_M_S ** 2)[:, None]
        tgt_eff = np.minimum(np.maximum(tgt, self.min_slip_speed / V), MAX_SLIP_TARGET)
        err = np.clip((tgt_eff - s_axle) / tgt_eff, -3.0, 1.0)
        # the proportional term of the PI law in its incremental form: a rising slip sheds
        # torque at once. The integral term alone cannot hold a set point past the peak of a
        # falling-friction rail, where the wheel's slip is open-loop unstable
        rise = np.nan_to_num(np.clip((s_axle - st["s_axle"]) / tgt_eff, -3.0, 3.0))
        st["s_axle"] = s_axle.copy()
        cmd = np.clip(torque + self.gain_nm * err - self.damping_nm * rise, 0.0,
                      self.max_torque_nm)
        # torque memory: a slide (slip past SLIDE_RATIO set points) remembers memory_share of
        # the torque it began at; the torque then stays under that memory, which creeps up
        # at probe_rate to find a better rail again (past a falling-friction peak the set
        # point is unstable: without it the axle cycles between slide and release)
        onset = (s_axle > SLIDE_RATIO * tgt_eff) & ~st["sliding"]
        st["sliding"] = np.where(st["sliding"], s_axle > tgt_eff, onset)
        if self.memory_share < 1.0:
            st["memory"] = np.where(onset, self.memory_share * torque,
                                    st["memory"] + self.probe_rate * self.dt)
            cmd = np.minimum(cmd, st["memory"])
        # below the hold speed the torque is frozen at its recent mean: the slip loop rests
        slow = (v < self.hold_speed)[:, None]
        # the hold never holds above the torque memory, nor above the torque of a sliding axle
        held = np.minimum(self.hold_share * st["tq_avg"], st["memory"])
        held = np.where(st["sliding"], np.minimum(held, torque), held)
        st["cap"] = np.where(slow, np.where(np.isinf(st["cap"]), held, st["cap"]), np.inf)
        weight = min(self.dt / HOLD_AVERAGE_S, 1.0)  # of the newest step in the running mean
        st["tq_avg"] = np.where(slow, st["tq_avg"], st["tq_avg"] + weight * (torque - st["tq_avg"]))
        # ... unless the train no longer slows: then the held torque rises (the model's brake
        # torque fades below omega_eps, so a low hold could leave the train creeping)
        creeping = slow & (m["decel"] < CREEP_DECEL_M_S2)[:, None] & ~np.isinf(st["cap"])
        st["cap"] = np.where(creeping, np.minimum(st["cap"] + STOP_RAMP_NM_S * self.dt,
                                                  self.max_torque_nm), st["cap"])
        # ... and it lets go of an axle that slides all the same (a worse rail under it)
        let_go = slow & (s_axle > HOLD_RELEASE_SLIP) & (v > HOLD_RELEASE_SPEED)[:, None]
        st["cap"] = np.where(let_go, HOLD_RELEASE_SHARE * st["cap"], st["cap"])
        cmd = np.where(slow, st["cap"], cmd)
        projected = v * v / (2.0 * np.maximum(m["decel"], 1e-3))
        want = (m["slope"] >= self.magnet_slope) | (s_axle >= tgt).any(axis=1) \
            | (projected > 0.8 * m["dist_left"])
        mag = (st["latched"] | want) & m["device"]
        st["latched"] = mag.copy()
        return cmd, mag

    def sensed(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The quantities the law reads, decoded from a batch of `sensors` observations (the
        slip and the observed body speed come from :meth:`update`)."""
        d = self._dec
        v = d.get(obs, "speed")
        ws = np.column_stack([d.get(obs, f"wheel_speed_{w}") for w in ("11", "12", "21", "22")])
        b = obs.shape[0]
        return {"wheel_speed": ws,
                "torque": np.column_stack([d.get(obs, "torque_1"), d.get(obs, "torque_2")]),
                "v": v, "decel": d.get(obs, "decel"), "slope": d.get(obs, "slope"),
                "dist_left": d.get(obs, "distance_left"),
                "device": (d.get(obs, "device_available") > 0.5 if d.has("device_available")
                           else np.ones(b, bool))}

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray,
                  target: np.ndarray | None = None) -> np.ndarray:
        cmd, mag = self.command_batch(self.update(obs, episode_start), target)
        return encode(cmd, mag, self.action_dim, self.max_torque_nm)


# ---------------------------------------------------------------------------
# oracle: the true adhesion peak at every wheel (the law: envs.physics.oracle)
# ---------------------------------------------------------------------------
class Oracle(BasePolicy):
    """The physical bound: the true adhesion peak held at every axle, magnet down if fitted.

    Privileged: reads ``env.unwrapped.sim.state`` and ``.p`` (true loads, speeds, adhesion).
    It brakes each axle on its own (``per_axle``), so it bounds the per-axle controllers
    too; on a single-torque action (shape (2,)) the weaker axle sets the common torque.
    """

    privileged = True
    #: the env settings it needs: one torque per axle
    env_kwargs = {"per_axle": True}

    def __init__(self, env: Any = None, *, margin: float = 0.995, slip_cap: float = 0.4,
                 max_torque_nm: float | None = None) -> None:
        super().__init__(env_action_dim(env))
        if not 0.5 <= margin <= 1.0:
            raise ValueError(f"margin must be in [0.5, 1], got {margin!r}")
        if not 0.0 < slip_cap < LOCK_SLIP:
            raise ValueError(f"slip_cap must be in (0, {LOCK_SLIP}), got {slip_cap!r}")
        self.env, self.margin, self.slip_cap = env, float(margin), float(slip_cap)
        self.max_torque_nm = float(max_torque_nm or env_setting(env, "max_torque_nm", MAX_TORQUE_NM))
        self.name = "oracle"

    def command_state(self, s: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Torque per axle (2,) from the simulator's state and packed parameters."""
        return physics_oracle.oracle_command(s, p, self.slip_cap, self.margin, self.max_torque_nm)

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        if obs.shape[0] != 1:
            raise ValueError("the oracle reads one env's simulator: predict one observation at a time")
        sim = env_sim(self.env)
        torque = self.command_state(np.asarray(sim.state), np.asarray(sim.p))
        return encode(torque[None], np.array([bool(sim.scenario.device_available)]),
                      self.action_dim, self.max_torque_nm)


# ---------------------------------------------------------------------------
# the oracle on the bare kernel: feasibility of a scenario without the env
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class KernelOutcome:
    stopped: bool
    distance_m: float
    max_slip: float
    time_s: float
    locked: bool

    @property
    def success(self) -> bool:
        return bool(is_success(self.stopped, self.distance_m, self.locked))


def run_oracle_kernel(scenario: Scenario, dt: float = 0.1, t_end: float = 60.0,
                      margin: float = 0.995, slip_cap: float = 0.4,
                      max_torque_nm: float = MAX_TORQUE_NM) -> KernelOutcome:
    """The oracle (single torque, magnet down if fitted) on the kernel at the env's control
    step, slip checked every 10 ms, up to twice the 40 m path: whether the scenario can be
    stopped within 40 m without lock-up at all."""
    r = physics_oracle.oracle_run(scenario.params(), scenario.speed_m_s,
                                  bool(scenario.device_available), dt_s=dt, t_end_s=t_end,
                                  x_max_m=2 * BRAKING_PATH_LIMIT_M, check_s=0.01,
                                  slip_cap=slip_cap, margin=margin, max_torque_nm=max_torque_nm)
    return KernelOutcome(r.stopped, r.distance_m, r.max_slip, r.time_s, r.locked)


_ORACLE_CACHE: dict[tuple, KernelOutcome] = {}


def feasible(scenario: Scenario) -> bool:
    """A scenario is feasible when the oracle stops it within 40 m without lock-up (cached)."""
    key = scenario_key(scenario)
    if key not in _ORACLE_CACHE:
        _ORACLE_CACHE[key] = run_oracle_kernel(scenario)
    return _ORACLE_CACHE[key].success
