"""The safety supervisor's fallback braking: a sensor-light wheel-slide protection that stops
the train when the reference speed is in doubt, and the constant program it starts from.

:class:`FallbackCore` brakes N trains, one row a train, on what is left when the ground speed
and the accelerometer cannot be trusted: each axle's own wheel speeds and torque feedback, the
consist's mass and the route map's slope (the `sensors` observation's ``mass`` and ``slope``,
with their errors), and whether the magnetic device is fitted and on the rail. It never reads
``speed`` or ``decel``. Per axle it probes the torque upward as a wheel-slide protection does,
and releases it when the axle slides:

* **own deceleration**: the axle's wheels decelerate faster than the train can, by more than
  `decel_margin_m_s2`. What the train can is estimated from the same sensors: the rail's force
  on each axle from its torque and its wheels' angular deceleration (``(2 T - I a / r) / r``),
  the magnet's pole friction, the running resistance and the slope, over the consist's mass;
* **axle pair**: one axle's wheels turn slower than the other axle's by more than `slip_m_s`
  plus `slip_share` of the faster one: the slower one slides;
* **wheel reference**: the axle turns slower than the wheel reference by as much; the reference
  is the fastest axle, falling between samples no faster than the estimated deceleration plus
  `reference_margin_m_s2`, so it catches both axles sliding together.

Each threshold adds `noise_factor` standard deviations of the wheel readings' noise, estimated
online per axle from the change of its two wheels' difference (one nominal configuration for the
whole typical sensor range). A released axle gets `release_share` of its memory torque until its
wheels are back within `recover_m_s` of the reference (or `release_max_s` has passed: a stuck
slide never takes the brake away); then it is re-applied at the memory, `memory_share` of the
torque it slid at, and probes upward again at `probe_rate_nm_s` (`first_rate_nm_s` until its
first slide). The first application aims at `start_share` of :func:`fallback_torque`, the
constant program. Below `hold_speed_m_s` the torque is held unless the train creeps. The magnet
is down wherever the device is fitted. :data:`SETTINGS` lists every setting with its unit and
source; the [T] defaults are tuned on the development set (``python bench/tune_fallback.py``).

:class:`FallbackPolicy` is the same braking as a controller of its own (``--policy fallback``,
`agents.loading`), so that it can be benchmarked forced on from the start.

The constant program (:func:`fallback_torque`): the lock threshold of a constant-torque run
(`agents.baselines.best_fixed_torque`) on the worst named rail (``WORST_RAIL``), the smallest
over the starting speeds ``SPEEDS_M_S``, times ``MARGIN``, tabulated over ``MASSES_T`` x
``SLOPES_PERMILLE`` x (device or not) in ``fallback_table.json`` (``python -m agents.fallback``
writes it) and interpolated bilinearly; masses and slopes beyond the grid take its edge.
"""

from __future__ import annotations

import json
import math
import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numba as nb
import numpy as np

from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.rules import MAX_TORQUE_NM

from .base import BasePolicy, encode, env_obs_names, env_setting

#: the rail the constant program must not lock on: the named rail of least adhesion
WORST_RAIL = "dirty"
MASSES_T = (0.0, 10.0, 25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 250.0, 300.0)
SLOPES_PERMILLE = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)
#: the starting speeds whose lowest lock threshold is tabulated (the benchmark's range)
SPEEDS_M_S = (1.5, 3.0, 4.5)
#: share of the lock threshold the constant program commands
MARGIN = 0.95
TABLE = Path(__file__).with_name("fallback_table.json")


def lock_threshold(mass_t: float, slope_permille: float, device: bool) -> float:
    """The smallest lock threshold (N m per wheel) over SPEEDS_M_S on WORST_RAIL."""
    from envs.scenarios import make_scenario

    from .baselines import best_fixed_torque

    out = math.inf
    for v in SPEEDS_M_S:
        sc = make_scenario({"mass_t": mass_t, "slope_permille": slope_permille,
                            "rail": WORST_RAIL, "speed_m_s": v, "device_available": device})
        out = min(out, best_fixed_torque(sc, device).torque_nm)
    return float(out)


def build_table() -> dict:
    """The table of lock thresholds (N m per wheel), [device][mass][slope]."""
    grid = {str(dev).lower(): [[lock_threshold(m, s, dev) for s in SLOPES_PERMILLE]
                               for m in MASSES_T] for dev in (False, True)}
    return {"rail": WORST_RAIL, "masses_t": list(MASSES_T), "slopes_permille": list(SLOPES_PERMILLE),
            "speeds_m_s": list(SPEEDS_M_S), "lock_threshold_nm": grid}


@lru_cache(maxsize=1)
def _table() -> tuple[np.ndarray, np.ndarray, dict[bool, np.ndarray]]:
    data = json.loads(TABLE.read_text())
    grid = data["lock_threshold_nm"]
    return (np.array(data["masses_t"]), np.array(data["slopes_permille"]),
            {False: np.array(grid["false"]), True: np.array(grid["true"])})


def _interp(xs: np.ndarray, x: float) -> tuple[int, float]:
    x = min(max(float(x), xs[0]), xs[-1])
    i = int(min(np.searchsorted(xs, x, side="right") - 1, len(xs) - 2))
    return i, (x - xs[i]) / (xs[i + 1] - xs[i])


def fallback_torque(mass_t: float, slope_permille: float, device: bool) -> float:
    """The constant program's torque per wheel (N m): MARGIN times the tabulated lock
    threshold at this mass and slope (bilinear; clamped to the grid)."""
    if not (math.isfinite(mass_t) and math.isfinite(slope_permille)):
        raise ValueError(f"mass and slope must be finite, got {mass_t!r}, {slope_permille!r}")
    masses, slopes, grid = _table()
    i, a = _interp(masses, mass_t)
    j, b = _interp(slopes, slope_permille)
    g = grid[bool(device)]
    t = ((1 - a) * (1 - b) * g[i, j] + a * (1 - b) * g[i + 1, j] + (1 - a) * b * g[i, j + 1]
         + a * b * g[i + 1, j + 1])
    return MARGIN * float(t)


# ---------------------------------------------------------------------------
# the slide-release fallback: settings, per-train state, the compiled law
# ---------------------------------------------------------------------------
#: the fallback's settings: name -> (default, unit, meaning, source). [T]: tuned on the
#: development set's feasible `random` and `adhesion` cases (`python bench/tune_fallback.py`);
#: [A]: an engineering assumption; [D]: a datasheet value
SETTINGS: dict[str, tuple[float, str, str, str]] = {
    "start_share": (1.0, "1", "the first application aims at this share of the constant "
                    "program's torque (fallback_torque)", "[T]"),
    "first_rate_nm_s": (300.0, "N m/s", "until an axle first slides its torque rises at this "
                        "rate ...", "[T]"),
    "probe_rate_nm_s": (50.0, "N m/s", "... and after, while it does not slide, at this rate",
                        "[T]"),
    "memory_share": (0.9, "1", "after a slide the axle is re-applied at this share of the "
                     "torque it slid at", "[T]"),
    "release_share": (0.4, "1", "a released axle gets this share of its memory torque",
                      "[A] a wheel-slide protection's release cuts most of the brake"),
    "release_max_s": (1.0, "s", "a release lasts at most this long (the safety timer: a "
                      "stuck slide never takes the brake away)", "[A] EN 15595 practice: "
                      "seconds, not more"),
    "decel_margin_m_s2": (1.0, "m/s^2", "an axle decelerating faster than the train's "
                          "estimated deceleration by this slides", "[T] about 5 times the "
                          "noise of one step's wheel deceleration at the datasheet's wheel noise"),
    "noise_factor": (2.0, "1", "the deceleration and slip thresholds add this many standard "
                     "deviations of the wheel readings' noise, estimated online per axle from "
                     "the change of its two wheels' difference", "[T]"),
    "noise_window_s": (2.0, "s", "the time constant of the noise estimate", "[A] long against "
                       "the control step, short against a stop"),
    "noise_floor_m_s": (0.02, "m/s", "the noise estimate starts at this", "[D] the datasheet's "
                        "wheel noise (envs.sensors.SENSOR_PARAMETERS wheel_noise_m_s)"),
    "slip_m_s": (0.06, "m/s", "an axle slower than the other axle or the wheel reference by "
                 "this ...", "[T]"),
    "slip_share": (0.02, "1", "... plus this share of the faster speed slides", "[T]"),
    "reference_margin_m_s2": (0.15, "m/s^2", "between samples the wheel reference falls at the "
                              "estimated deceleration plus this (it bounds the estimate's "
                              "errors: mass, slope, curve resistance)", "[A]"),
    "recover_m_s": (0.2, "m/s", "a released axle is re-applied once it is within this plus "
                    "slip_share of the reference", "[T]"),
    "hold_speed_m_s": (1.0, "m/s", "below this reference speed the torque is held, no longer "
                       "probed upward, while the train slows by at least creep_m_s2", "[T]"),
    "creep_m_s2": (0.03, "m/s^2", "below the hold speed a train whose wheel reference falls by "
                   "less than this (its mean over about creep_window_s) is creeping: its torque "
                   "probes upward again", "[A] as the slip controller's creep rule "
                   "(agents.slip.CREEP_DECEL_M_S2)"),
    "creep_window_s": (1.0, "s", "the time constant of the wheel reference's mean fall", "[A] "
                       "long against the wheel noise, short against a stop's last metre"),
    "min_speed_m_s": (0.2, "m/s", "below this reference speed no slide is judged (the wheel "
                      "readings' quantisation)", "[A] below the lock-up rule's moving speed"),
}
SETTING_NAMES = tuple(SETTINGS)
#: why an axle was released (index 0 counts every release; the codes of slide_reason)
REASONS = ("all", "decel", "pair", "reference")

_F8 = np.float64
#: the compiled law's parameters: the settings and what the fallback knows of the locomotive
#: (its datasheet: `envs.physics.params.TrainParams` defaults) and the env
PARAMS = np.dtype([(k, _F8) for k in SETTINGS] + [
    ("dt", _F8), ("max_torque_nm", _F8), ("loco_mass_kg", _F8), ("wheel_radius_m", _F8),
    ("axle_inertia_kgm2", _F8), ("magnet_force_n", _F8), ("rolling_n", _F8),
    ("running_n_kg", _F8), ("g", _F8)])
#: the per-train state, one record a row
STATE = np.dtype([
    ("steps", np.int64),  # control steps since the start
    ("mass_kg", _F8), ("mass_eff_kg", _F8),  # the train's mass (and with its wheels' inertia)
    ("slope_permille", _F8), ("device", np.bool_),
    ("v_ref", _F8),  # the wheel reference speed, m/s
    ("u_prev", _F8, (2,)),  # each axle's wheel speed at the last step, m/s
    ("cmd", _F8, (2,)),  # the torque commanded, N m per wheel
    ("memory", _F8, (2,)),  # the re-apply torque after a slide, N m per wheel
    ("releasing", np.int8, (2,)), ("release_s", _F8, (2,)),  # a release (1) and how long so far
    ("slides", np.int64, (2, len(REASONS))),  # releases per axle: all, then per reason
    ("released_steps", np.int64, (2,)),  # steps each axle spent released
    ("a_est", _F8),  # the estimated train deceleration, m/s^2
    ("ref_decel", _F8),  # the wheel reference's mean fall, m/s^2
    ("pair_prev", _F8, (2,)),  # each axle's two wheels' difference at the last step, m/s
    ("noise_var", _F8, (2,)),  # the mean square change of that difference, (m/s)^2
])
#: the observation entries the law reads (the fallback never reads speed or decel)
READS = ("wheel_speed_11", "wheel_speed_12", "wheel_speed_21", "wheel_speed_22", "torque_1",
         "torque_2", "magnet_on_rail", "device_available", "mass", "slope")
_COLS = np.array([SENSOR_OBS_NAMES.index(k) for k in READS], dtype=np.int64)
_SCALES = np.array([OBS_SCALE[k] for k in READS])


@nb.njit(cache=True)
def _axle_force(torque: float, decel: float, p: Any) -> float:
    """The rail's braking force on one axle, N: its two wheels' torque less what decelerates
    their inertia (positive decel: the wheels slow down)."""
    r = p.wheel_radius_m
    return (2.0 * torque - p.axle_inertia_kgm2 * decel / r) / r


@nb.njit(cache=True)
def train_decel(s: Any, p: Any, torque: np.ndarray, decel: np.ndarray, on_rail: float) -> float:
    """The train's deceleration, m/s^2, from the axles' forces, the magnet's pole friction
    (the share of the sections on the rail), the running resistance and the slope."""
    f = _axle_force(torque[0], decel[0], p) + _axle_force(torque[1], decel[1], p)
    if s.device:
        f += on_rail * p.magnet_force_n
    f += p.rolling_n + p.running_n_kg * (s.mass_kg - p.loco_mass_kg)
    return (f - s.mass_kg * p.g * s.slope_permille * 1e-3) / s.mass_eff_kg


@nb.njit(cache=True)
def slide_reason(i: int, u: np.ndarray, d: np.ndarray, v_ref: float, a_est: float,
                 wheel_sd: np.ndarray, p: Any) -> int:
    """Why axle `i` slides (an index of REASONS; 0: it does not): its own deceleration above
    what the train can, its speed below the other axle's, or below the wheel reference.
    `wheel_sd`: each axle's estimated noise of one wheel reading, m/s."""
    if v_ref < p.min_speed_m_s:
        return 0
    # one step's deceleration of an axle's mean reading has the noise sd / dt; an axle's mean
    # reading has sd / sqrt(2), a difference of two axles' means sd
    k = p.noise_factor
    if d[i] > a_est + p.decel_margin_m_s2 + k * wheel_sd[i] / p.dt:
        return 1
    sd = math.sqrt(0.5 * (wheel_sd[0] ** 2 + wheel_sd[1] ** 2))
    other = u[1 - i]
    if other - u[i] > p.slip_m_s + p.slip_share * other + k * sd:
        return 2
    if v_ref - u[i] > p.slip_m_s + p.slip_share * v_ref + k * sd:
        return 3
    return 0


@nb.njit(cache=True)
def act_rows(obs: np.ndarray, cols: np.ndarray, scales: np.ndarray, p: Any, S: np.ndarray,
             cmd: np.ndarray, magnet: np.ndarray) -> None:
    """One control step of every row: the torque per axle (N m per wheel) into `cmd` (B, 2),
    the magnet into `magnet` (B,); the state `S` (B,) of :data:`STATE` advanced in place."""
    dt = p.dt
    u = np.empty(2)
    d = np.empty(2)
    tq = np.empty(2)
    wheel_sd = np.empty(2)
    wn = min(dt / max(p.noise_window_s, 1e-9), 1.0)
    for b in range(obs.shape[0]):
        s = S[b]
        u[0] = 0.5 * (obs[b, cols[0]] * scales[0] + obs[b, cols[1]] * scales[1])
        u[1] = 0.5 * (obs[b, cols[2]] * scales[2] + obs[b, cols[3]] * scales[3])
        tq[0] = obs[b, cols[4]] * scales[4]
        tq[1] = obs[b, cols[5]] * scales[5]
        on_rail = obs[b, cols[6]] * scales[6]
        if s.steps == 0:
            s.u_prev[0] = u[0]
            s.u_prev[1] = u[1]
            s.v_ref = max(u[0], u[1])
        for i in range(2):
            d[i] = (s.u_prev[i] - u[i]) / dt
            # the noise: the change of the two wheels' difference (a diameter error's constant
            # offset drops out) has 4 times the variance of one wheel's reading
            diff = obs[b, cols[2 * i]] * scales[2 * i] - obs[b, cols[2 * i + 1]] * scales[2 * i + 1]
            if s.steps == 0:
                s.noise_var[i] = 4.0 * p.noise_floor_m_s ** 2
            else:
                s.noise_var[i] += wn * ((diff - s.pair_prev[i]) ** 2 - s.noise_var[i])
            s.pair_prev[i] = diff
            wheel_sd[i] = 0.5 * math.sqrt(s.noise_var[i])
        a_est = train_decel(s, p, tq, d, on_rail)
        s.a_est = a_est
        v_ref = max(s.v_ref - (a_est + p.reference_margin_m_s2) * dt, max(u[0], u[1]))
        if s.steps == 0:
            s.ref_decel = a_est
        w = min(dt / max(p.creep_window_s, 1e-9), 1.0)
        s.ref_decel += w * ((s.v_ref - v_ref) / dt - s.ref_decel)
        s.v_ref = v_ref
        for i in range(2):
            if s.releasing[i] != 0:
                s.release_s[i] += dt
                s.released_steps[i] += 1
                back = u[i] >= v_ref - p.recover_m_s - p.slip_share * v_ref
                if back or s.release_s[i] >= p.release_max_s - 1e-9:
                    s.releasing[i] = 0
                    s.cmd[i] = s.memory[i]
                else:
                    s.cmd[i] = p.release_share * s.memory[i]
            else:
                why = slide_reason(i, u, d, v_ref, a_est, wheel_sd, p)
                if why > 0:
                    s.slides[i, why] += 1
                    s.slides[i, 0] += 1  # every slide
                    s.memory[i] = p.memory_share * min(tq[i], s.cmd[i])
                    s.releasing[i] = 1
                    s.release_s[i] = 0.0
                    s.cmd[i] = p.release_share * s.memory[i]
                elif v_ref >= p.hold_speed_m_s or s.ref_decel < p.creep_m_s2:
                    rate = p.first_rate_nm_s if s.slides[i, 0] == 0 else p.probe_rate_nm_s
                    s.cmd[i] = min(s.cmd[i] + rate * dt, p.max_torque_nm)
            cmd[b, i] = s.cmd[i]
            s.u_prev[i] = u[i]
        magnet[b] = s.device
        s.steps += 1


def default_settings() -> dict[str, float]:
    """The fallback's settings at their defaults."""
    return {k: float(v[0]) for k, v in SETTINGS.items()}


def check_settings(settings: Mapping[str, float] | None) -> dict[str, float]:
    """The defaults updated with `settings`; ValueError naming a setting that is unknown or
    out of range (every one a finite number >= 0, the shares at most 1)."""
    out = default_settings()
    for k, v in (settings or {}).items():
        if k not in SETTINGS:
            raise ValueError(f"unknown fallback setting {k!r}; known: {list(SETTINGS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ValueError(f"fallback setting {k!r} must be a finite number >= 0, got {v!r}")
        if k in ("memory_share", "release_share") and v > 1:
            raise ValueError(f"fallback setting {k!r} must be at most 1, got {v!r}")
        out[k] = float(v)
    return out


class FallbackCore:
    """The slide-release fallback for N trains, one row a train (see the module doc).

    ``reset(rows)``: the rows (a boolean mask or indices) begin an episode at their next
    :meth:`act`. ``act(obs, starts) -> (torque (B, 2), magnet (B,))``: one control step on a
    batch of `sensors` observations (B, n_obs, in the observation's scaled units); rows where
    `starts` is true begin an episode here (their mass, slope and device are read from this
    observation); the torque per axle is in N m per wheel, the magnet True where it is down.
    A batch of another size than the last makes every row start afresh. ``configure(dt,
    max_torque_nm)`` sets the control step and the torque range (the env's; defaults 0.1 s
    and MAX_TORQUE_NM). The state is a structured array of :data:`STATE` (``self.state``)."""

    def __init__(self, settings: Mapping[str, float] | None = None, dt: float = 0.1,
                 max_torque_nm: float = MAX_TORQUE_NM) -> None:
        self.settings = check_settings(settings)
        self.state = np.zeros(0, dtype=STATE)
        self.configure(dt, max_torque_nm)

    def configure(self, dt: float, max_torque_nm: float) -> None:
        """The control step (s) and the torque range (N m per wheel) for every row."""
        from envs.physics.params import G0, TrainParams

        for name, v in (("dt", dt), ("max_torque_nm", max_torque_nm)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        tp = TrainParams()
        lo = tp.loco
        p = np.zeros((), dtype=PARAMS)
        for k, v in self.settings.items():
            p[k] = v
        p["dt"], p["max_torque_nm"] = float(dt), float(max_torque_nm)
        p["loco_mass_kg"], p["wheel_radius_m"] = lo.mass_kg, lo.wheel_radius_m
        p["axle_inertia_kgm2"] = sum(lo.wheel_inertia_kgm2) + lo.gear_inertia_kgm2
        p["magnet_force_n"] = 4.0 * tp.magnet.friction_force_n
        p["rolling_n"] = 4.0 * lo.rolling_resistance * lo.static_wheel_load_n
        p["running_n_kg"], p["g"] = tp.cars.running_resistance, G0
        self.params = np.array([p], dtype=PARAMS)  # a record the compiled law reads

    def ensure(self, n: int) -> bool:
        """State for `n` rows: True if it was (re)made (every row then starts afresh)."""
        if self.state.shape[0] == n:
            return False
        self.state = np.zeros(n, dtype=STATE)
        return True

    def reset(self, rows: Any = slice(None)) -> None:
        """The rows `rows` begin an episode at their next :meth:`act`."""
        self.state["steps"][rows] = 0

    def _begin(self, obs: np.ndarray, rows: np.ndarray) -> None:
        """The rows `rows` start: their memory cleared, their mass, slope and device read off
        `obs` and their first torque set (start_share of the constant program)."""
        fresh = np.zeros(len(rows), dtype=STATE)
        mass_t = obs[rows, SENSOR_OBS_NAMES.index("mass")] * OBS_SCALE["mass"]
        slope = obs[rows, SENSOR_OBS_NAMES.index("slope")] * OBS_SCALE["slope"]
        device = obs[rows, SENSOR_OBS_NAMES.index("device_available")] > 0.5
        p = self.params[0]
        m = p["loco_mass_kg"] + 1000.0 * np.maximum(mass_t, 0.0)
        fresh["mass_kg"] = m
        fresh["mass_eff_kg"] = m + 2.0 * p["axle_inertia_kgm2"] / p["wheel_radius_m"] ** 2
        fresh["slope_permille"], fresh["device"] = slope, device
        start = self.settings["start_share"] * np.array(
            [fallback_torque(float(a), float(s), bool(dv))
             for a, s, dv in zip(mass_t, slope, device)])
        # the first step adds one probe step to the command
        fresh["cmd"] = np.minimum(start - p["first_rate_nm_s"] * p["dt"],
                                  p["max_torque_nm"])[:, None]
        self.state[rows] = fresh

    def act(self, obs: np.ndarray, starts: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """One control step (see the class doc): (torque (B, 2) N m per wheel, magnet (B,))."""
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != len(SENSOR_OBS_NAMES):
            raise ValueError(f"the fallback reads a batch of 'sensors' observations (B, "
                             f"{len(SENSOR_OBS_NAMES)}), got shape {obs.shape}")
        if not np.all(np.isfinite(obs)):
            bad = np.flatnonzero(~np.isfinite(obs).all(axis=1))[0]
            raise ValueError(f"observation row {bad} contains NaN or inf: {obs[bad].tolist()}")
        n = obs.shape[0]
        fresh = self.ensure(n)
        starts = np.zeros(n, bool) if starts is None else np.broadcast_to(
            np.asarray(starts, dtype=bool), (n,))
        begin = np.flatnonzero(starts | fresh | (self.state["steps"] == 0))
        if begin.size:
            self._begin(obs, begin)
        cmd, magnet = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        act_rows(obs, _COLS, _SCALES, self.params[0], self.state, cmd, magnet)
        return cmd, magnet

    def releases(self, row: int = 0) -> dict[str, Any]:
        """What the fallback did on train `row` this episode: its releases per axle and
        reason, and the share of steps each axle was released."""
        if self.state.shape[0] <= row:
            return {"slides": {}, "released_share": [0.0, 0.0]}
        s = self.state[row]
        steps = max(int(s["steps"]), 1)
        return {"slides": {f"axle_{i + 1}": {REASONS[k]: int(s["slides"][i, k])
                                             for k in range(1, len(REASONS))} for i in range(2)},
                "released_share": [int(s["released_steps"][i]) / steps for i in range(2)]}


class FallbackPolicy(BasePolicy):
    """The fallback as a controller of its own (``--policy fallback``): :class:`FallbackCore`
    on the `sensors` observation, one torque per axle, from the first step on."""

    env_kwargs = {"observation": "sensors", "per_axle": True}
    batched = True  #: predict takes a batch and keeps its memory per row (train.batched)

    def __init__(self, settings: Mapping[str, float] | None = None, action_dim: int = 3,
                 max_torque_nm: float = MAX_TORQUE_NM) -> None:
        super().__init__(action_dim)
        self.name = "fallback"
        self.max_torque_nm = float(max_torque_nm)
        self.core = FallbackCore(settings, max_torque_nm=self.max_torque_nm)

    def bind(self, env: Any) -> "FallbackPolicy":
        super().bind(env)
        names = env_obs_names(env)
        if names is not None and tuple(names) != SENSOR_OBS_NAMES:
            raise ValueError(f"the fallback reads the 'sensors' observation "
                             f"{list(SENSOR_OBS_NAMES)}, this env shows {list(names)}")
        self.core.configure(float(env_setting(env, "dt", 0.1)), self.max_torque_nm)
        return self

    def reset(self) -> None:
        self.core.state = np.zeros(0, dtype=STATE)

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        cmd, magnet = self.core.act(obs, episode_start)
        return encode(cmd, magnet, self.action_dim, self.max_torque_nm)

    def releases(self, row: int = 0) -> dict[str, Any]:
        """:meth:`FallbackCore.releases` of train `row` (not ``diagnostics``: that is the
        supervisor's record, which the reports read)."""
        return self.core.releases(row)


def main() -> int:
    """Write fallback_table.json (atomically; a few minutes on one core)."""
    tmp = TABLE.with_name(TABLE.name + ".tmp")
    tmp.write_text(json.dumps(build_table(), indent=1) + "\n")
    os.replace(tmp, TABLE)
    print(f"wrote {TABLE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
