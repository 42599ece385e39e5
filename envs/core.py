"""The one braking state machine of MineTrainBraking-v2, for N trains.

`BrakingCore` holds N rows: the physics batch (:class:`envs.physics.batch.TrainBatch`),
the episode rows, the observation, reward components and status. The single env is a
core of one row; the batched env adds only autoreset. Data flows one way: scenario ->
parameters -> batch (the actions through the actuator faults,
:func:`envs.physics.actuators.apply_actuator_faults`) -> measurements -> observation and
reward (:func:`post_step`) -> info. The rules (40 m, lock-up, success) come from
:mod:`envs.rules`.
"""

from __future__ import annotations

import math
from dataclasses import replace as dc_replace
from typing import Any, Mapping, Sequence

import numba as nb
import numpy as np
from gymnasium import spaces

from . import observation as O
from . import sensors as SN
from .config import REWARD_KEYS, EnvConfig, draw_sensor_settings, sample_config
from .physics import actuators as AC
from .physics.batch import TrainBatch
from .physics.estimates import estimate_stop_distance
from .physics.measure import MI
from .physics.params import TrainParams
from .rules import BRAKING_PATH_LIMIT_M, is_locked, is_success
from .scenarios import DEFAULT_CONFIG, Scenario, make_scenario, reject_controller_fields

# constants array C of the compiled post-step (C_HONEST: 1 where the observation is `sensors`,
# whose distance, slope and mass come from the sensor model)
(C_MARGIN, C_RUNAWAY, C_TSTEP, C_MAXTQ, C_HONEST) = range(5)
C_W = 5  # reward weights follow, in REWARD_KEYS order
NC = C_W + len(REWARD_KEYS)
# per-episode row array R
(R_V0, R_TIME, R_X, R_V, R_LOCKED_EVER, R_MAXSLIP, R_DEVICE, R_SLOPE, R_MASS,
 R_CMD1, R_CMD2, R_LOCKTIME) = range(12)
NR = 12
# status array
(ST_TERM, ST_REASON, ST_LOCKED, ST_STOPPED, ST_REWARD, ST_SUCCESS) = range(6)
NST = 6
END_REASONS = ("", "stopped", "overshoot", "runaway")

# measurements read by the post-step
_X, _V, _SLIP, _LOAD, _FORCE = MI["x"], MI["v"], MI["slip_11"], MI["load_11"], MI["force_11"]
_WSPEED, _TQ, _LOW, _ONR, _MU0 = (MI["wheel_speed_11"], MI["torque_1"], MI["lowering_11"],
                                  MI["on_rail_11"], MI["mu0"])
_PEAK, _WV, _PATH = MI["peak_slip_11"], MI["wheel_v_11"], MI["wheel_path_11"]
_SCALE, _LOW_B, _HIGH_B = O.SCALE_ARR, O.LOW_ARR, O.HIGH_ARR
_NCH = len(O.CHANNELS)
#: control steps of sensor noise drawn in one generator call per row (a call costs about as much
#: as the sensor model's arithmetic; the draws are the same stream, taken ahead)
NOISE_BLOCK = 32
#: the channel (envs.observation.CHANNELS) of each sensor channel (envs.sensors.SENSOR_CHANNELS)
_SENSOR_CH = np.array([O.CH[c] for c in SN.SENSOR_CHANNELS], dtype=np.int64)


@nb.njit(cache=True)
def post_step(meas, Mcmd, R, C, sel, sensing, SS, ST, SF, noise, noise_pos, t_taken, mask, reset,
              obs, comp, status):
    """Observation, reward components and termination of the rows with `mask` set.

    Reads only the named measurements `meas` of the batch and the commanded torques `Mcmd`
    (the torque-rate penalty). With `reset` it builds the observation of freshly reset rows
    (no reward, no time). With `sensing` the sensor channels read what the sensors read
    (:func:`envs.sensors.sense`, from each row's settings SS, sensor state ST, faults SF and
    standard normal deviates: row b's are noise[b, noise_pos[b]], and noise_pos[b] moves
    on), else the truth; with `sensing` and C[C_HONEST] the distance is the odometer's, the
    slope the route map's and the mass the consist entry's (envs.sensors).
    Observation entry j is channel sel[j], scaled and clipped to its bounds.
    Writes obs, comp, status, R (and ST, SF).
    """
    ch = np.empty(_NCH)
    paths = np.empty(4)
    wspeeds = np.empty(4)
    readings = np.empty(SN.NSC)
    limit = BRAKING_PATH_LIMIT_M
    for b in range(meas.shape[0]):
        if not mask[b]:
            continue
        m = meas[b]
        x = m[_X]
        v = m[_V]
        dt = t_taken[b]
        for j in range(comp.shape[1]):
            comp[b, j] = 0.0
        locked = False
        smax = -1e300
        onrail = 0.0
        for k in range(4):
            sl = m[_SLIP + k]
            if is_locked(sl, m[_PEAK + k], m[_WSPEED + k], m[_WV + k]):
                locked = True
            if sl > smax:
                smax = sl
            onrail += m[_ONR + k]
        stopped = False
        reason = 0
        if reset:
            decel = 0.0
            R[b, R_TIME] = 0.0
            R[b, R_LOCKED_EVER] = 1.0 if locked else 0.0
            R[b, R_MAXSLIP] = smax
            R[b, R_LOCKTIME] = 0.0
        else:
            decel = (R[b, R_V] - v) / dt if dt > 0.0 else 0.0
            R[b, R_TIME] += dt
            stopped = dt < C[C_TSTEP] - 1e-12
            x0 = R[b, R_X]
            if locked:
                R[b, R_LOCKED_EVER] = 1.0
            # reward components (weights C[C_W + j] in REWARD_KEYS order)
            if is_success(stopped, x, R[b, R_LOCKED_EVER] > 0.0):
                comp[b, 0] = C[C_W + 0]
                comp[b, 1] = C[C_W + 1] * (limit - x) / limit
            comp[b, 2] = -C[C_W + 2] * (max(x - limit, 0.0) - max(x0 - limit, 0.0))
            if stopped:
                reason = 1
            elif x > limit + C[C_MARGIN]:
                reason = 2
            elif v > R[b, R_V0] + C[C_RUNAWAY]:
                reason = 3
            if reason >= 2:  # as if it ran on to the end at 40 m + margin
                rest = max(limit + C[C_MARGIN] - max(x, limit), 0.0)
                comp[b, 3] = -C[C_W + 3] - C[C_W + 2] * rest
            if locked:
                comp[b, 4] = -C[C_W + 4] * dt
                R[b, R_LOCKTIME] += dt
            comp[b, 5] = -C[C_W + 5] * onrail * 0.25 * max(x - x0, 0.0)
            dq = 0.5 * (abs(Mcmd[b, 0] - R[b, R_CMD1]) + abs(Mcmd[b, 1] - R[b, R_CMD2]))
            comp[b, 6] = -C[C_W + 6] * dq / C[C_MAXTQ]
            comp[b, 7] = -C[C_W + 7] * dt
            if smax > R[b, R_MAXSLIP]:
                R[b, R_MAXSLIP] = smax
        R[b, R_X] = x
        R[b, R_V] = v
        R[b, R_CMD1] = Mcmd[b, 0]
        R[b, R_CMD2] = Mcmd[b, 1]
        status[b, ST_TERM] = 1.0 if reason > 0 else 0.0
        status[b, ST_REASON] = reason
        status[b, ST_LOCKED] = 1.0 if locked else 0.0
        status[b, ST_STOPPED] = 1.0 if stopped else 0.0
        status[b, ST_SUCCESS] = 1.0 if is_success(stopped, x, R[b, R_LOCKED_EVER] > 0.0) else 0.0
        total = 0.0
        for j in range(comp.shape[1]):
            total += comp[b, j]
        status[b, ST_REWARD] = total
        # every channel in envs.observation.CHANNELS order, physical units
        ch[0] = v
        ch[1] = x
        ch[2] = limit - x
        ch[3] = decel
        ch[4] = R[b, R_SLOPE]
        lam = 0.0
        for k in range(4):
            ch[5 + k] = m[_SLIP + k]
            ch[9 + k] = m[_LOAD + k]
            ch[13 + k] = m[_FORCE + k]
            ch[25 + k] = m[_WSPEED + k]
            lam += m[_LOW + k]
        ch[17] = m[_TQ]
        ch[18] = m[_TQ + 1]
        ch[19] = 0.25 * lam
        ch[20] = 0.25 * onrail
        ch[21] = R[b, R_TIME]
        ch[22] = R[b, R_DEVICE]
        ch[23] = R[b, R_MASS]
        ch[24] = m[_MU0]
        if sensing:
            for k in range(4):
                paths[k] = m[_PATH + k]
                wspeeds[k] = m[_WSPEED + k]
            SN.sense(R[b, R_TIME], dt, v, decel, paths, wspeeds, m[_TQ:_TQ + 2], SS[b], ST[b],
                     SF[b], noise[b, noise_pos[b]], reset, readings)
            noise_pos[b] += 1  # the next observation reads the next set
            for c in range(SN.NSC):
                ch[_SENSOR_CH[c]] = readings[c]
            if C[C_HONEST] > 0.0:
                odo = ST[b, SN.T_ODO]
                ch[1] = odo
                ch[2] = limit - odo
                ch[4] = R[b, R_SLOPE] + SS[b, SN.S_SLOPE]
                ch[23] = R[b, R_MASS] * SS[b, SN.S_MGAIN]
        for j in range(sel.shape[0]):
            c = sel[j]
            o = ch[c] / _SCALE[c]
            obs[b, j] = min(max(o, _LOW_B[c]), _HIGH_B[c])


@nb.njit(cache=True)
def map_actions(A, discrete, levels, per_axle, per_section, max_torque, device, mask, Mcmd, mag,
                R, t_step, AF, M_ach, mag_ach):
    """Actions (rows of A) -> per-axle torque commands and per-section magnet commands
    (`Mcmd`, `mag`), and what the actuators achieve of them under each row's actuator faults
    `AF` at the row's time (`M_ach`, `mag_ach`: the plant's inputs for the next `t_step` s).

    Rows without `mask` are skipped. Returns -1 if all is well, else the index of the
    first bad row (NaN/inf, or a discrete entry that is not an integer in range); then
    nothing was written.
    """
    nt = 2 if per_axle else 1
    for b in range(A.shape[0]):
        if not mask[b]:
            continue
        for j in range(A.shape[1]):
            a = A[b, j]
            if not math.isfinite(a):
                return b
            if discrete:
                hi = (levels - 1) if j < nt else 1
                if a != math.floor(a) or a < 0 or a > hi:
                    return b
    for b in range(A.shape[0]):
        if not mask[b]:
            continue
        for i in range(2):
            a = A[b, i if per_axle else 0]
            if discrete:
                Mcmd[b, i] = a / (levels - 1) * max_torque
            else:
                Mcmd[b, i] = (min(max(a, -1.0), 1.0) + 1.0) * 0.5 * max_torque
        for k in range(4):
            a = A[b, nt + (k if per_section else 0)]
            on = (a > 0.5) if discrete else (a > 0.0)
            mag[b, k] = 1.0 if (on and device[b]) else 0.0
        AC.apply_actuator_faults(R[b, R_TIME], t_step, Mcmd[b], mag[b], AF[b], M_ach[b],
                                 mag_ach[b])
    return -1


#: reset options that set the episode's sensors and faults instead of the env's (per row in a
#: batch: BrakingCore.reset_rows takes one options dict per row)
ENV_RESET_OPTIONS = frozenset({"sensors", "sensor_faults", "actuator_faults"})
_RESET_OPTION_KEYS = frozenset(DEFAULT_CONFIG) | {"scenario"} | ENV_RESET_OPTIONS


class Episodes:
    """Scenario -> parameters: draws each episode's scenario and builds its parameters."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.base = make_scenario(cfg.scenario)
        self.randomized = bool(cfg.randomize)
        self.params_base = TrainParams()
        self._cache: dict[Scenario, tuple[TrainParams, np.ndarray]] = {}

    def draw(self, rng: np.random.Generator, options: Mapping[str, Any] | None
             ) -> tuple[Scenario, TrainParams, np.ndarray]:
        """The scenario of one episode (random fields first, then `options`), its parameters
        and their packed form."""
        options = {} if options is None else options
        if not isinstance(options, Mapping):
            raise TypeError(f"reset options must be a dict, got {options!r}")
        overrides = {k: v for k, v in options.items()
                     if k != "scenario" and k not in ENV_RESET_OPTIONS}
        reject_controller_fields(overrides, "reset option")
        bad = set(options) - _RESET_OPTION_KEYS
        if bad:
            raise ValueError(f"unknown reset option(s) {sorted(bad)}; known: "
                             f"{sorted(_RESET_OPTION_KEYS)}")
        if options.get("scenario") is not None:
            base, cfg, randomized = make_scenario(options["scenario"]), {}, False
        else:
            base, cfg, randomized = self.base, sample_config(rng, self.cfg.randomize), \
                self.randomized
        cfg.update(overrides)
        sc = make_scenario(base, **cfg) if cfg else base
        name = "random" if randomized else ("custom" if overrides else base.name)
        if name != sc.name:
            sc = dc_replace(sc, name=name)
        hit = self._cache.get(sc)
        if hit is None:  # fixed scenarios repeat: build their parameters once
            tp = sc.params(self.params_base)
            hit = (tp, TrainBatch.pack(tp))
            if len(self._cache) < 256:
                self._cache[sc] = hit
        return sc, hit[0], hit[1]

    def feasible_estimate(self, sc: Scenario, packed: np.ndarray) -> bool | None:
        """A point-mass estimate of feasibility (True / False; None when too close to call)."""
        d = estimate_stop_distance(packed, sc.speed_m_s, self.cfg.max_torque_nm,
                                   sc.device_available)
        if d <= 0.95 * BRAKING_PATH_LIMIT_M:
            return True
        if d >= 1.05 * BRAKING_PATH_LIMIT_M:
            return False
        return None


_FLOAT_FIELDS = frozenset({"mass_t", "slope_permille", "speed_m_s", "curve_radius_m",
                           "thrust_angle_deg"})
_BOOL_FIELDS = frozenset({"device_available", "load_transfer"})


def _scenario_info(sc: Scenario) -> dict[str, Any]:
    return {"name": sc.name, **sc.config()}


def _fresh(value: Any) -> Any:
    """A copy of a scenario info value that shares no mutable object (the rail dict, the
    rail-section list and its dicts, with their rail dicts)."""
    if isinstance(value, dict):
        return {k: _fresh(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_fresh(v) for v in value]
    return value


def senses(cfg: EnvConfig) -> bool:
    """Whether the sensor model runs for `cfg`: unless its sensors are ideal and none can fail."""
    return not (SN.is_ideal(cfg.sensor_settings) and not cfg.sensor_faults
                and cfg.sensor_randomization is None and cfg.fault_randomization is None)


class BrakingCore:
    """N trains of MineTrainBraking-v2: buffers, resets, steps and infos, written once."""

    def __init__(self, cfg: EnvConfig, n: int) -> None:
        self.cfg = cfg
        self.n = int(n)
        self.episodes = Episodes(cfg)
        self.batch = TrainBatch(self.n)
        names = cfg.obs_names
        self.sel = O.selection(names)
        self.sensing = senses(cfg)
        self.observation_space = O.observation_space(names)
        nt, nm = (2 if cfg.per_axle else 1), (4 if cfg.per_section else 1)
        if cfg.discrete:
            self.action_space: spaces.Space = spaces.MultiDiscrete(
                [cfg.torque_levels] * nt + [2] * nm)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (cfg.n_act,), np.float32)
        C = np.zeros(NC)
        C[C_MARGIN] = cfg.overshoot_margin_m
        C[C_RUNAWAY] = cfg.runaway_margin_m_s
        C[C_TSTEP] = cfg.n_sub * cfg.h
        C[C_MAXTQ] = cfg.max_torque_nm
        C[C_HONEST] = 1.0 if cfg.observation == "sensors" else 0.0
        for j, key in enumerate(REWARD_KEYS):
            C[C_W + j] = cfg.reward_weights[key]
        self.C = C
        B, n_obs = self.n, len(names)
        self.R = np.zeros((B, NR))
        self.obs = np.zeros((B, n_obs), np.float32)
        self.comp = np.zeros((B, len(REWARD_KEYS)))
        self.status = np.zeros((B, NST))
        #: each row's standard normal deviates of the sensor noise, NOISE_BLOCK control
        #: steps at a time (one generator call a block), and the set its next step reads
        self.noise = np.zeros((B, NOISE_BLOCK, SN.N_RANDOM))
        self.noise_pos = np.zeros(B, dtype=np.int64)
        self._radius = self.episodes.params_base.loco.wheel_radius_m
        self.SS = np.zeros((B, SN.NSET))  # sensor settings and the episode's draws
        for b in range(B):  # the configured settings, no draw, until a row's first reset
            SN.pack_settings(cfg.sensor_settings, None, self._radius, self.SS[b])
        self.ST = np.zeros((B, SN.NSTATE))  # sensor state
        self.SF = np.zeros((B, SN.MAX_FAULT_ROWS, SN.FSTRIDE))  # sensor faults
        self.SF[:, :, SN.F_CH] = -1.0
        self.faults: list[tuple[SN.SensorFault, ...]] = [() for _ in range(B)]
        #: the commanded torque per wheel of each axle and magnet command per section; the
        #: batch's torque_cmd and magnet_cmd hold what the actuators achieve of them
        self.cmd = np.zeros((B, 2))
        self.mag = np.zeros((B, 4))
        self.AF = np.zeros((B, AC.MAX_ACTUATOR_FAULTS, AC.ASTRIDE))  # actuator faults
        self.AF[:, :, AC.A_TARGET] = -1.0
        self.actuator_faults: list[tuple[AC.ActuatorFault, ...]] = [() for _ in range(B)]
        #: each row's sensor settings this episode (its draws of sensor_randomization): the
        #: specification a supervisor is configured with, not the episode's random errors
        self.sensor_rows: list[Any] = [cfg.sensor_settings] * B
        self.device = np.ones(B, dtype=np.bool_)
        self.feasible = np.full(B, None, dtype=object)
        self.scenarios: list[Scenario | None] = [None] * B
        self.params: list[TrainParams | None] = [None] * B
        self._sc_info: list[dict[str, Any]] = [{} for _ in range(B)]
        self._scen = {k: np.full(B, None, dtype=object) for k in ("name",) + tuple(DEFAULT_CONFIG)}
        self._mutable: list[str] = []  # scenario fields where a row holds a dict or a list

    # -- resets and steps ------------------------------------------------------------
    def reset_rows(self, rows: Any, rngs: list[np.random.Generator],
                   options: Mapping[str, Any] | Sequence[Mapping[str, Any] | None] | None
                   ) -> None:
        """Start a new episode in each of `rows`, drawn from the matching generator.

        `options`: None, one dict for every row, or a list of one dict (or None) per row:
        scenario fields or "scenario", and the episode's "sensors" (parameters over the
        env's), "sensor_faults" and "actuator_faults" (lists that replace the env's).
        """
        rows = list(rows)
        per_row = _row_options(options, len(rows))
        own = [self._episode_settings(o) for o in per_row]
        if not self.sensing and any(_needs_sensing(e) for e in own):
            self._start_sensing(rows)
        for b, rng, opts, eo in zip(rows, rngs, per_row, own):
            sc, tp, packed = self.episodes.draw(rng, opts)
            self.batch.reset_row(b, packed, sc.speed_m_s)
            self.scenarios[b], self.params[b] = sc, tp
            self._sc_info[b] = info = _scenario_info(sc)
            for k, arr in self._scen.items():
                arr[b] = info[k]
            self.feasible[b] = self.episodes.feasible_estimate(sc, packed)
            self.device[b] = sc.device_available
            r = self.R[b]
            r[:] = 0.0
            r[R_V0] = r[R_V] = sc.speed_m_s
            r[R_DEVICE] = 1.0 if sc.device_available else 0.0
            r[R_SLOPE] = sc.slope_permille
            r[R_MASS] = sc.mass_t
            self.cmd[b] = 0.0
            self.mag[b] = 0.0
            self._reset_faults(b, rng, eo)
        self._mutable = [k for k, arr in self._scen.items()
                         if any(isinstance(v, (dict, list)) for v in arr)]
        mask = np.zeros(self.n, dtype=np.bool_)
        mask[rows] = True
        self.batch.measure(mask)
        self.refill_noise(rows, rngs)  # an episode's noise comes from its own draws
        self._post(mask, reset=True)

    def step(self, A: np.ndarray, active: np.ndarray) -> int:
        """Map the actions of the `active` rows, advance them, observe and reward them.

        Returns -1, or the first row whose action is invalid (then nothing was advanced).
        """
        cfg, bt = self.cfg, self.batch
        bad = map_actions(A, cfg.discrete, cfg.torque_levels, cfg.per_axle, cfg.per_section,
                          cfg.max_torque_nm, self.device, active, self.cmd, self.mag, self.R,
                          self.C[C_TSTEP], self.AF, bt.torque_cmd, bt.magnet_cmd)
        if bad >= 0:
            return bad
        bt.advance(active, cfg.h, cfg.n_sub)
        self._post(active, reset=False)
        return -1

    def _episode_settings(self, options: Mapping[str, Any] | None) -> dict[str, Any]:
        """The validated sensors and faults that reset `options` set for one episode."""
        if not options:
            return {}
        if not isinstance(options, Mapping):
            raise TypeError(f"reset options must be a dict, got {options!r}")
        cfg = self.cfg
        out: dict[str, Any] = {}
        if "sensors" in options:
            given = options["sensors"]
            if not isinstance(given, Mapping):
                raise TypeError(f"reset option 'sensors' must be a dict of sensor parameters, "
                                f"got {given!r}")
            for k in given:
                if k not in SN.SENSOR_PARAMETERS:
                    raise ValueError(f"unknown sensor parameter {k!r} in reset option "
                                     f"'sensors'; known: {list(SN.SENSOR_PARAMETER_NAMES)}")
            out["sensors"] = SN.sensor_settings({**cfg.sensor_settings, **given},
                                                control_step_s=cfg.dt)
        if "sensor_faults" in options:
            out["sensor_faults"] = SN.make_faults(options["sensor_faults"], cfg.obs_names)
        if "actuator_faults" in options:
            out["actuator_faults"] = AC.make_actuator_faults(options["actuator_faults"])
        return out

    def _start_sensing(self, rows: list[int]) -> None:
        """Turn the sensor model on (a reset option asked for sensors or sensor faults): the
        other rows keep their ideal sensors, their odometers starting from the truth."""
        self.sensing = True
        for b in range(self.n):
            if b not in rows:
                self.ST[b, SN.T_ODO] = self.R[b, R_X]
                self.ST[b, SN.T_ODOV] = self.R[b, R_V]

    def _reset_faults(self, b: int, rng: np.random.Generator, own: Mapping[str, Any]) -> None:
        """Row `b`'s sensors and faults for a new episode: its settings (the episode's own or
        the env's, randomized if asked) with the episode's draws, its sensor and actuator
        faults (the episode's own or the env's, and a random one if asked)."""
        cfg = self.cfg
        faults = own.get("sensor_faults", cfg.sensor_faults)
        afaults = own.get("actuator_faults", cfg.actuator_faults)
        if self.sensing:
            settings = own.get("sensors", cfg.sensor_settings)
            if cfg.sensor_randomization is not None:
                settings = draw_sensor_settings(rng, settings, cfg.sensor_randomization)
            SN.pack_settings(settings, rng, self._radius, self.SS[b])
            if cfg.fault_randomization is not None:
                drawn = SN.draw_fault(rng, cfg.fault_randomization, cfg.obs_names)
                if isinstance(drawn, AC.ActuatorFault):
                    afaults = afaults + (drawn,)
                    if len(afaults) > AC.MAX_ACTUATOR_FAULTS:
                        raise ValueError(f"no room for the random fault {drawn.as_dict()}: at "
                                         f"most {AC.MAX_ACTUATOR_FAULTS} actuator faults")
                elif drawn is not None:
                    faults = faults + (drawn,)
                    if len(faults) > SN.MAX_FAULTS or \
                            sum(len(f.channels) for f in faults) > SN.MAX_FAULT_ROWS:
                        raise ValueError(f"no room for the random fault {drawn.as_dict()}: at "
                                         f"most {SN.MAX_FAULTS} sensor faults on "
                                         f"{SN.MAX_FAULT_ROWS} channels")
            self.faults[b] = faults
            self.sensor_rows[b] = settings
            SN.pack_faults(faults, settings, self.SF[b])
            self.ST[b] = 0.0
        self.actuator_faults[b] = afaults
        AC.pack_actuator_faults(self.actuator_faults[b], self.AF[b])

    def active_faults(self, b: int) -> list[dict[str, Any]]:
        """The sensor faults of row `b` that have begun (ground truth, for scoring): fresh
        dicts."""
        if not self.faults[b]:
            return []
        rows = self.SF[b]
        begun = {int(r[SN.F_SRC]) for r in rows if r[SN.F_ON] > 0.0}
        return [f.as_dict() for j, f in enumerate(self.faults[b]) if j in begun]

    def active_actuator_faults(self, b: int) -> list[dict[str, Any]]:
        """The actuator faults of row `b` that have begun by its time now (ground truth):
        fresh dicts."""
        if not self.actuator_faults[b]:
            return []
        t = self.R[b, R_TIME]
        return [f.as_dict() for f in self.actuator_faults[b] if t >= f.start_s - 1e-9]

    def _post(self, mask: np.ndarray, reset: bool) -> None:
        post_step(self.batch.meas, self.cmd, self.R, self.C, self.sel,
                  self.sensing, self.SS, self.ST, self.SF, self.noise, self.noise_pos,
                  self.batch.t_taken,
                  mask, reset, self.obs, self.comp, self.status)

    def refill_noise(self, rows: Any, rngs: Any) -> None:
        """A new block of sensor-noise deviates for each of `rows`, from the matching
        generator (nothing if noise-free): at an episode's start, and where a block is used
        up (:meth:`used_noise`)."""
        if self.sensing:
            for b, rng in zip(rows, rngs):
                rng.standard_normal(out=self.noise[b])
                self.noise_pos[b] = 0

    def used_noise(self) -> np.ndarray:
        """The rows whose block of deviates is used up: they need :meth:`refill_noise`
        before their next step."""
        return np.flatnonzero(self.noise_pos >= NOISE_BLOCK)

    def action_error(self, action: Any, b: int) -> ValueError:
        """The error for an invalid action of row `b`."""
        what = (f"entries must be integers in the MultiDiscrete ranges "
                f"{self.action_space.nvec.tolist()}" if self.cfg.discrete
                else "entries must be finite")
        where = f" for sub-env {b}" if self.n > 1 else ""
        return ValueError(f"invalid action {action!r}{where}: {what}")

    def as_array(self, action: Any, batched: bool) -> np.ndarray:
        """Action(s) as float64 (n, n_act), or a clear error; a single env takes (n_act,)."""
        if action is None or isinstance(action, (str, bytes)):
            raise TypeError(f"action must be numeric, got {action!r}")
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"action must be numeric, got {action!r}") from None
        n_act = self.cfg.n_act
        shape = (self.n, n_act) if batched else (n_act,)
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {a.shape}: {action!r}")
        return a.reshape(self.n, n_act)

    # -- infos -----------------------------------------------------------------------
    def row_info(self, b: int) -> dict[str, Any]:
        """The info dict of row `b` (the keys of :meth:`infos`): fresh objects every call."""
        R, st = self.R[b].tolist(), self.status[b].tolist()
        x, stopped, locked = R[R_X], st[ST_STOPPED] > 0.0, st[ST_LOCKED] > 0.0
        return {
            "distance_m": x,
            "speed_m_s": R[R_V],
            "time_s": R[R_TIME],
            "stop_distance_m": x if stopped else None,
            "stopped": stopped,
            "success": st[ST_SUCCESS] > 0.0,
            "wheel_lock": R[R_LOCKED_EVER] > 0.0,
            "locked": locked,
            "cost": 1.0 if locked else 0.0,
            "lock_time_s": R[R_LOCKTIME],
            "max_slip": R[R_MAXSLIP],
            "end_reason": END_REASONS[int(st[ST_REASON])],
            "reward_components": dict(zip(REWARD_KEYS, self.comp[b].tolist())),
            "feasible_estimate": self.feasible[b],
            "scenario": {k: _fresh(v) for k, v in self._sc_info[b].items()},
            "sensor_faults": self.active_faults(b),
            "actuator_faults": self.active_actuator_faults(b),
        }

    def infos(self, mask: np.ndarray | None = None) -> dict[str, Any]:
        """Batched infos as Gymnasium builds them: per key an array over the rows and a
        ``_key`` mask; rows outside `mask` (default: all) hold 0 / None, as SyncVectorEnv."""
        R, st = self.R, self.status
        B = self.n
        rows = np.ones(B, dtype=np.bool_) if mask is None else np.asarray(mask, dtype=np.bool_)
        stopped = st[:, ST_STOPPED] > 0
        locked = st[:, ST_LOCKED] > 0
        values: dict[str, Any] = {
            "distance_m": R[:, R_X].copy(),
            "speed_m_s": R[:, R_V].copy(),
            "time_s": R[:, R_TIME].copy(),
            "stop_distance_m": np.where(stopped, R[:, R_X], np.nan),
            "stopped": stopped,
            "success": st[:, ST_SUCCESS] > 0,
            "wheel_lock": R[:, R_LOCKED_EVER] > 0,
            "locked": locked,
            "cost": locked.astype(np.float64),
            "lock_time_s": R[:, R_LOCKTIME].copy(),
            "max_slip": R[:, R_MAXSLIP].copy(),
            "end_reason": np.array([END_REASONS[int(c)] for c in st[:, ST_REASON]], dtype=object),
            "reward_components": {k: self.comp[:, j].copy() for j, k in enumerate(REWARD_KEYS)},
            "feasible_estimate": self.feasible.copy(),
            "scenario": self._scenario_arrays(),
            "sensor_faults": self._fault_arrays(self.active_faults),
            "actuator_faults": self._fault_arrays(self.active_actuator_faults),
        }
        return _masked(values, rows)

    def _fault_arrays(self, active: Any) -> np.ndarray:
        """Each row's active faults of `active` (a fresh list per row), as an object array."""
        out = np.empty(self.n, dtype=object)
        for b in range(self.n):
            out[b] = active(b)
        return out

    def _scenario_arrays(self) -> dict[str, np.ndarray]:
        """The rows' scenarios, one array per field (fresh arrays, fresh rail dicts and
        rail-section lists)."""
        out: dict[str, np.ndarray] = {}
        for k, arr in self._scen.items():
            if k in _FLOAT_FIELDS:
                out[k] = arr.astype(np.float64)
            elif k in _BOOL_FIELDS:
                out[k] = arr.astype(np.bool_)
            else:
                out[k] = arr.copy()
        for k in self._mutable:  # fresh dicts and lists, filled one by one (never broadcast)
            arr = out[k]
            for b in range(self.n):
                arr[b] = _fresh(arr[b])
        return out


def _row_options(options: Any, n: int) -> list[Mapping[str, Any] | None]:
    """Reset options as one entry per row: one dict (or None) for all, or a list of n."""
    if options is None or isinstance(options, Mapping):
        return [options] * n
    if isinstance(options, (list, tuple)):
        if len(options) != n:
            raise ValueError(f"per-row reset options must have one entry per row reset "
                             f"({n}), got {len(options)}")
        return list(options)
    raise TypeError(f"reset options must be a dict, got {options!r}")


def _needs_sensing(own: Mapping[str, Any]) -> bool:
    """Whether an episode's own settings need the sensor model (not ideal, or a fault)."""
    return bool(own.get("sensor_faults")) or ("sensors" in own and
                                              not SN.is_ideal(own["sensors"]))


def _masked(values: Mapping[str, Any], rows: np.ndarray) -> dict[str, Any]:
    """Gymnasium's batched-info layout: `values` with a ``_key`` mask each; rows outside
    the mask reset to the default (0, False or None)."""
    out: dict[str, Any] = {}
    full = bool(rows.all())
    for k, v in values.items():
        if isinstance(v, Mapping):
            v = _masked(v, rows)
        elif not full:
            v = v.copy()
            v[~rows] = None if v.dtype == object else 0
        out[k], out[f"_{k}"] = v, rows.copy()
    return out
