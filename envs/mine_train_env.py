"""MineTrainBraking-v0: braking a mine train with torque and a magnetic rail device.

The agent commands, every control step (``dt`` = 0.1 s), the braking torque per wheel
and whether the magnetic rail device is lowered; the 33-equation model of
:mod:`envs.physics` runs underneath in 2 ms steps of the compiled kernel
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

All the per-step work past the kernel call (observation, reward, termination) is done by
one compiled function over rows of arrays, shared with the batched env
(:mod:`envs.vector_env`), so the single and the batched env give identical numbers.
"""

from __future__ import annotations

import math
from dataclasses import replace as dc_replace
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numba as nb
import numpy as np
from gymnasium import spaces

from .physics import model as M
from .physics.integrators import advance
from .physics.model import peak_creep_force
from .physics.params import (
    NP, P_F_m, P_I_g, P_I_w1, P_I_w2, P_M_max, P_N_F, P_cos_a, P_g, P_m_c, P_m_loco, P_m_w, P_m_bz, P_mu0, P_r, P_rate_M, P_sin_a, P_t_low, P_tau_M,
    P_w_R, P_w_v, P_w_x, TrainParams, check_number, pack,
)
from .scenarios import (
    BRAKING_PATH_LIMIT_M, DEFAULT_CONFIG, Scenario, make_scenario, validate_config,
)
from .simulate import LOCK_SLIP

# ---------------------------------------------------------------------------
# Observation channels
# ---------------------------------------------------------------------------
WHEELS = ("11", "12", "21", "22")
#: every quantity the env can observe, in kernel order; units and scale in OBS_SCALE
_CHANNELS: tuple[str, ...] = (
    ("speed", "distance", "distance_left", "decel", "slope")
    + tuple(f"slip_{w}" for w in WHEELS)
    + tuple(f"load_{w}" for w in WHEELS)
    + tuple(f"force_{w}" for w in WHEELS)
    + ("torque_1", "torque_2", "magnet_lowering", "magnet_on_rail", "time", "device_available",
       "mass", "adhesion")
    + tuple(f"wheel_speed_{w}" for w in WHEELS)
)
_CH = {name: i for i, name in enumerate(_CHANNELS)}

#: observation names of ``observation="full"`` (the default), in order
OBS_NAMES: tuple[str, ...] = _CHANNELS[:_CH["adhesion"] + 1]
#: observation names of ``observation="sensors"``: what a locomotive can measure
SENSOR_OBS_NAMES: tuple[str, ...] = (
    ("speed", "distance", "distance_left", "decel", "slope")
    + tuple(f"wheel_speed_{w}" for w in WHEELS)
    + ("torque_1", "torque_2", "magnet_lowering", "magnet_on_rail", "time", "device_available",
       "mass")
)
#: obs = physical value / scale; physical units in docs/env.md
OBS_SCALE: dict[str, float] = {
    "speed": 5.0,  # body speed, m/s
    "distance": 40.0,  # braking path so far, m
    "distance_left": 40.0,  # 40 m - distance, m (negative past the limit)
    "decel": 1.0,  # mean deceleration over the last control step, m/s^2 (> 0 slowing)
    "slope": 50.0,  # downhill gradient, per mille
    **{f"slip_{w}": 0.1 for w in WHEELS},  # relative slip (v - omega r) / v, 1
    **{f"load_{w}": 25000.0 for w in WHEELS},  # normal rail reaction, N
    **{f"force_{w}": 5000.0 for w in WHEELS},  # braking (creep) force, N
    "torque_1": 2000.0, "torque_2": 2000.0,  # actual braking torque per wheel, N m
    "magnet_lowering": 1.0,  # mean lowering progress of the 4 sections (0 raised, 1 down)
    "magnet_on_rail": 1.0,  # share of the 4 sections on the rail and acting
    "time": 60.0,  # time since the start of braking, s
    "device_available": 1.0,  # 1 if the magnetic rail device is fitted
    "mass": 100.0,  # trailing car mass, t
    "adhesion": 0.5,  # mu0, the rail's peak friction coefficient
    **{f"wheel_speed_{w}": 5.0 for w in WHEELS},  # peripheral wheel speed omega r, m/s
}
#: channels that get Gaussian sensor noise (in scaled units, std ``sensor_noise``)
NOISY_CHANNELS: frozenset[str] = frozenset(
    {"speed", "decel", "torque_1", "torque_2"} | {f"wheel_speed_{w}" for w in WHEELS}
    | {f"slip_{w}" for w in WHEELS} | {f"load_{w}" for w in WHEELS} | {f"force_{w}" for w in WHEELS}
)
_SCALE_ARR = np.array([OBS_SCALE[c] for c in _CHANNELS])
#: Box bounds of each observation, in scaled units. Normal operation stays well inside;
#: values beyond (a pathological custom scenario, extreme noise) are clipped to them.
OBS_BOUNDS: dict[str, tuple[float, float]] = {
    "speed": (-1.0, 5.0), "distance": (-1.0, 5.0), "distance_left": (-4.0, 2.0),
    "decel": (-20.0, 20.0), "slope": (0.0, 1.0),
    **{f"slip_{w}": (-20.0, 20.0) for w in WHEELS},
    **{f"load_{w}": (0.0, 10.0) for w in WHEELS},
    **{f"force_{w}": (-10.0, 10.0) for w in WHEELS},
    "torque_1": (0.0, 1.25), "torque_2": (0.0, 1.25),
    "magnet_lowering": (0.0, 1.0), "magnet_on_rail": (0.0, 1.0), "time": (0.0, 100.0),
    "device_available": (0.0, 1.0), "mass": (0.0, 5.0), "adhesion": (0.0, 10.0),
    **{f"wheel_speed_{w}": (-5.0, 5.0) for w in WHEELS},
}
_LOW_ARR = np.array([OBS_BOUNDS[c][0] for c in _CHANNELS])
_HIGH_ARR = np.array([OBS_BOUNDS[c][1] for c in _CHANNELS])


def obs_index(name: str, observation: str = "full") -> int:
    """Index of observation `name` in the vector of mode `observation` ("full" | "sensors")."""
    names = _obs_names(observation)
    try:
        return names.index(name)
    except ValueError:
        raise ValueError(f"unknown observation {name!r} for observation={observation!r}; "
                         f"known: {list(names)}") from None


def _obs_names(observation: str) -> tuple[str, ...]:
    if observation == "full":
        return OBS_NAMES
    if observation == "sensors":
        return SENSOR_OBS_NAMES
    raise ValueError(f"observation must be 'full' or 'sensors', got {observation!r}")


def torque_to_action(torque_nm: float, max_torque_nm: float = 2000.0) -> float:
    """The continuous torque action (-1..1) that commands `torque_nm` per wheel."""
    t, m = float(torque_nm), float(max_torque_nm)
    if not (math.isfinite(t) and 0.0 <= t <= m):
        raise ValueError(f"torque_nm must be in [0, {m}], got {torque_nm!r}")
    return 2.0 * t / m - 1.0


def action_to_torque(a: float, max_torque_nm: float = 2000.0) -> float:
    """The per-wheel torque (N m) a continuous action `a` commands (clipped to -1..1)."""
    x = float(a)
    if not math.isfinite(x):
        raise ValueError(f"action must be finite, got {a!r}")
    return (min(max(x, -1.0), 1.0) + 1.0) * 0.5 * float(max_torque_nm)


# ---------------------------------------------------------------------------
# Reward
# ---------------------------------------------------------------------------
#: reward weights (all >= 0); the components are these times the quantities in docs/env.md
DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    "stop_bonus": 100.0,  # once, on stopping within 40 m with no wheel ever locked (success)
    "stop_margin": 20.0,  # once, times (40 - stop distance) / 40, on success
    "overshoot": 5.0,  # per metre travelled beyond 40 m
    "failure": 100.0,  # once, on a runaway or running past 40 m + margin (plus the
    #                    overshoot weight times the metres left to 40 m + margin)
    "lock": 20.0,  # per second while any wheel is locked (slip > 0.5)
    "magnet": 0.1,  # per metre of pole shoe sliding on the rail (all 4 sections)
    "torque_rate": 0.5,  # per full-range change of the torque command (mean over axles)
    "time": 0.0,  # per second of braking
}
REWARD_KEYS: tuple[str, ...] = tuple(DEFAULT_REWARD_WEIGHTS)

#: randomized training distribution (scenario=None): uniform ranges and uniform choices
DEFAULT_RANDOMIZATION: dict[str, Any] = {
    "slope_permille": (0.0, 50.0),
    "mass_t": (20.0, 250.0),
    "rail": ["dry", "wet", "dirty", "sanded"],
    "speed_m_s": (1.5, 4.5),
    # the device is fitted in 3 of 4 episodes: the policy also learns to brake without it
    "device_available": [True, True, True, False],
}

# layout of the constants array C of the compiled post-step function
(C_LIMIT, C_MARGIN, C_RUNAWAY, C_TSTEP, C_MAXTQ, C_LOCK, C_NOISE) = range(7)
C_W = 7  # weights follow, in REWARD_KEYS order
NC = C_W + len(REWARD_KEYS)
# layout of the per-episode row array R
(R_V0, R_TIME, R_X, R_V, R_LOCKED_EVER, R_MAXSLIP, R_DEVICE, R_SLOPE, R_MASS, R_MU0,
 R_CMD1, R_CMD2, R_LOCKTIME) = range(13)
NR = 13
# layout of the status array
(ST_TERM, ST_REASON, ST_LOCKED, ST_STOPPED, ST_REWARD) = range(5)
NST = 5
END_REASONS = ("", "stopped", "overshoot", "runaway")


@nb.njit(cache=True)
def post_step(S, P, Mcmd, mag, R, C, sel, noise_std, noise, t_taken, mask, reset,
              obs, comp, status):
    """Observation, reward components and termination for the rows with `mask` set.

    Runs after the kernel (`advance` / `advance_batch`); with `reset` it only builds the
    observation of freshly reset rows (no reward, no time). Writes obs, comp, status, R.
    """
    acc = np.empty(M.NQ)
    act = np.empty(6)
    aux = np.empty(M.NA)
    ch = np.empty(len(_SCALE_ARR))
    limit = C[C_LIMIT]
    for b in range(S.shape[0]):
        if not mask[b]:
            continue
        s = S[b]
        p = P[b]
        M.evaluate(s, Mcmd[b], mag[b], p, acc, act, aux)
        x = s[M.IX]
        v = s[M.NQ + M.IX]
        dt = t_taken[b]
        for j in range(comp.shape[1]):
            comp[b, j] = 0.0
        locked = False
        smax = -1e300
        onrail = 0.0
        for k in range(4):
            sl = aux[M.A_SLIP + k]
            if sl > C[C_LOCK]:
                locked = True
            if sl > smax:
                smax = sl
            onrail += aux[M.A_Z + k]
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
            # reward components (weights C[C_W + j] in REWARD_KEYS order)
            if stopped and x <= limit and R[b, R_LOCKED_EVER] == 0.0 and not locked:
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
                R[b, R_LOCKED_EVER] = 1.0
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
        total = 0.0
        for j in range(comp.shape[1]):
            total += comp[b, j]
        status[b, ST_REWARD] = total
        # every channel, physical units
        r = p[P_r]
        ch[0] = v
        ch[1] = x
        ch[2] = limit - x
        ch[3] = decel
        ch[4] = R[b, R_SLOPE]
        lam = 0.0
        for k in range(4):
            ch[5 + k] = aux[M.A_SLIP + k]
            ch[9 + k] = aux[M.A_N + k]
            ch[13 + k] = aux[M.A_F + k]
            ch[25 + k] = s[M.NQ + M.IPW + k] * r
            lam += s[M.ILAM + k]
        ch[17] = s[M.IM]
        ch[18] = s[M.IM + 1]
        ch[19] = 0.25 * lam
        ch[20] = 0.25 * onrail
        ch[21] = R[b, R_TIME]
        ch[22] = R[b, R_DEVICE]
        ch[23] = R[b, R_MASS]
        ch[24] = R[b, R_MU0]
        for j in range(sel.shape[0]):
            c = sel[j]
            o = ch[c] / _SCALE_ARR[c] + noise_std[j] * noise[b, j]
            obs[b, j] = min(max(o, _LOW_ARR[c]), _HIGH_ARR[c])


@nb.njit(cache=True)
def map_actions(A, discrete, levels, per_axle, per_section, max_torque, device, mask, Mcmd, mag):
    """Actions (rows of A) -> per-axle torque commands and per-section magnet commands.

    Rows without `mask` are skipped. Returns -1 if all is well, else the index of the
    first bad row (NaN/inf, or a discrete entry that is not an integer in range).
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
    return -1


@nb.njit(cache=True)
def estimate_stop_distance(p, v0, max_torque, use_magnet):
    """Braking path (m) of a best-case fixed program: the torque at peak adhesion, magnet down.

    A point-mass model on the slope with the actuators' rate limit and lag and the
    magnet's lowering time; the adhesion peak is taken at the initial speed. Returns
    inf if even that cannot stop the train (or not within 400 m).
    """
    g = p[P_g]
    r = p[P_r]
    m = p[P_m_loco] + p[P_m_c]
    m_eff = m + (2.0 * (p[P_I_w1] + p[P_I_w2]) + 2.0 * p[P_I_g]) / (r * r)
    n_wheel = 0.25 * (p[P_m_bz] + 4.0 * p[P_m_w]) * g * p[P_cos_a]
    resist = p[P_m_c] * (p[P_w_v] + p[P_w_R]) + p[P_m_loco] * p[P_w_R] + 4.0 * p[P_w_x] * n_wheel
    drive = m * g * p[P_sin_a]
    cap = min(max_torque, p[P_M_max]) / r
    f0 = min(peak_creep_force(p, n_wheel, v0)[0], cap)
    f1 = min(peak_creep_force(p, n_wheel + p[P_N_F], v0)[0], cap) if use_magnet else f0
    t_mag = p[P_t_low]
    h = 0.01
    t, x, v = 0.0, 0.0, v0
    while v > 0.0:
        on = use_magnet and t >= t_mag
        f_target = f1 if on else f0
        tq = min(max(t - p[P_tau_M], 0.0) * p[P_rate_M], f_target * r)
        fb = 4.0 * tq / r + (4.0 * p[P_F_m] if on else 0.0)
        a = (drive - resist - fb) / m_eff
        if t > 30.0 and a >= 0.0:
            return math.inf
        v += a * h
        x += max(v, 0.0) * h
        t += h
        if x > 400.0:
            return math.inf
    return x


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------
def _positive(name: str, value: Any, hi: float = math.inf, allow_zero: bool = False) -> float:
    return check_number(name, value, 0.0, hi, strict_lo=not allow_zero)


def validate_reward_weights(weights: Mapping[str, Any] | None) -> dict[str, float]:
    """DEFAULT_REWARD_WEIGHTS updated with `weights` (each finite and >= 0)."""
    out = dict(DEFAULT_REWARD_WEIGHTS)
    if weights is None:
        return out
    if not isinstance(weights, Mapping):
        raise TypeError(f"reward_weights must be a dict, got {weights!r}")
    for key, value in weights.items():
        if key not in out:
            raise ValueError(f"unknown reward weight {key!r}; known: {list(REWARD_KEYS)}")
        out[key] = _positive(f"reward_weights[{key!r}]", value, allow_zero=True)
    return out


def validate_randomization(spec: Mapping[str, Any]) -> dict[str, Any]:
    """Check a randomization spec: field -> (lo, hi) uniform range, or a list to choose from."""
    if not isinstance(spec, Mapping):
        raise TypeError(f"randomize must be a dict, got {spec!r}")
    out: dict[str, Any] = {}
    for key, value in spec.items():
        if key not in DEFAULT_CONFIG:
            raise ValueError(f"unknown randomize field {key!r}; known: {sorted(DEFAULT_CONFIG)}")
        if isinstance(value, tuple):
            if len(value) != 2:
                raise ValueError(f"randomize[{key!r}] range must be (lo, hi), got {value!r}")
            lo, hi = (validate_config({key: v})[key] for v in value)
            if not (isinstance(lo, float) and isinstance(hi, float)) or not lo <= hi \
                    or math.isinf(hi):
                raise ValueError(f"randomize[{key!r}] must be a finite (lo, hi) with lo <= hi, "
                                 f"got {value!r}")
            out[key] = (lo, hi)
        elif isinstance(value, list):
            if not value:
                raise ValueError(f"randomize[{key!r}] choice list is empty")
            for v in value:
                validate_config({key: v})
            out[key] = list(value)
        else:
            raise TypeError(f"randomize[{key!r}] must be a (lo, hi) tuple or a list of choices, "
                            f"got {value!r}")
    return out


def sample_config(rng: np.random.Generator, spec: Mapping[str, Any]) -> dict[str, Any]:
    """Draw one scenario config from a validated randomization spec, in the spec's order."""
    out: dict[str, Any] = {}
    for key, value in spec.items():
        if isinstance(value, tuple):
            out[key] = float(rng.uniform(value[0], value[1]))
        else:
            out[key] = value[int(rng.integers(len(value)))]
    return out


_RESET_OPTION_KEYS = frozenset(DEFAULT_CONFIG) | {"scenario"}


class EpisodeSetup:
    """The shared per-episode logic of the single and the batched env.

    Validates the env config, samples each episode's scenario from a generator and
    builds the packed parameters, the initial state and the row data.
    """

    def __init__(self, scenario: str | Mapping[str, Any] | Scenario | None = None,
                 dt: float = 0.1, action_type: str = "continuous", per_axle: bool = False,
                 per_section: bool = False, torque_levels: int = 11,
                 observation: str = "full", sensor_noise: float | None = None,
                 reward_weights: Mapping[str, float] | None = None,
                 max_torque_nm: float = 2000.0, randomize: Mapping[str, Any] | None = None,
                 overshoot_margin_m: float = 10.0, runaway_margin_m_s: float = 2.0) -> None:
        if scenario is None:
            self.base = make_scenario(None)
            spec = DEFAULT_RANDOMIZATION if randomize is None else randomize
            self.scenario_arg: Any = None
        else:
            self.base = make_scenario(scenario)
            spec = {} if randomize is None else randomize
            self.scenario_arg = scenario
        self.randomize = validate_randomization(spec)
        self._cache: dict[Scenario, tuple[TrainParams, np.ndarray]] = {}
        self.params_base = TrainParams()
        h = self.params_base.numerics.dt_s
        dt = _positive("dt", dt, hi=1.0)
        n = int(round(dt / h))
        if n < 1 or abs(n * h - dt) > 1e-9:
            raise ValueError(f"dt must be a multiple of the physics step {h} s, got {dt!r}")
        self.dt, self.h, self.n_sub = n * h, h, n
        if action_type not in ("continuous", "discrete"):
            raise ValueError(f"action_type must be 'continuous' or 'discrete', got {action_type!r}")
        for name, flag in (("per_axle", per_axle), ("per_section", per_section)):
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"{name} must be a bool, got {flag!r}")
        if isinstance(torque_levels, bool) or not isinstance(torque_levels, (int, np.integer)) \
                or not 2 <= torque_levels <= 1001:
            raise ValueError(f"torque_levels must be an int in [2, 1001], got {torque_levels!r}")
        self.action_type, self.discrete = action_type, action_type == "discrete"
        self.per_axle, self.per_section = bool(per_axle), bool(per_section)
        self.torque_levels = int(torque_levels)
        self.observation = observation
        self.obs_names = _obs_names(observation)
        if sensor_noise is None:
            sensor_noise = 0.02 if observation == "sensors" else 0.0
        self.sensor_noise = _positive("sensor_noise", sensor_noise, hi=10.0, allow_zero=True)
        self.reward_weights = validate_reward_weights(reward_weights)
        m_max = self.params_base.actuators.max_torque_nm
        self.max_torque_nm = _positive("max_torque_nm", max_torque_nm, hi=m_max)
        self.overshoot_margin_m = _positive("overshoot_margin_m", overshoot_margin_m, hi=1000.0)
        self.runaway_margin_m_s = _positive("runaway_margin_m_s", runaway_margin_m_s, hi=100.0)

        nt = 2 if self.per_axle else 1
        nm = 4 if self.per_section else 1
        self.n_act = nt + nm
        if self.discrete:
            self.action_space: spaces.Space = spaces.MultiDiscrete(
                [self.torque_levels] * nt + [2] * nm)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (self.n_act,), np.float32)
        n_obs = len(self.obs_names)
        self.sel = np.array([_CH[n] for n in self.obs_names], dtype=np.int64)
        self.observation_space = spaces.Box(_LOW_ARR[self.sel].astype(np.float32),
                                            _HIGH_ARR[self.sel].astype(np.float32),
                                            (n_obs,), np.float32)
        self.noise_std = np.array([self.sensor_noise if n in NOISY_CHANNELS else 0.0
                                   for n in self.obs_names])
        self.draw_noise = bool(np.any(self.noise_std > 0))
        C = np.zeros(NC)
        C[C_LIMIT] = BRAKING_PATH_LIMIT_M
        C[C_MARGIN] = self.overshoot_margin_m
        C[C_RUNAWAY] = self.runaway_margin_m_s
        C[C_TSTEP] = self.n_sub * self.h
        C[C_MAXTQ] = self.max_torque_nm
        C[C_LOCK] = LOCK_SLIP
        C[C_NOISE] = self.sensor_noise
        for j, key in enumerate(REWARD_KEYS):
            C[C_W + j] = self.reward_weights[key]
        self.C = C

    def episode(self, rng: np.random.Generator, options: Mapping[str, Any] | None
                ) -> tuple[Scenario, TrainParams, np.ndarray]:
        """Draw the scenario of one episode (random fields first, then `options`)."""
        if options is None:
            options = {}
        if not isinstance(options, Mapping):
            raise TypeError(f"reset options must be a dict, got {options!r}")
        bad = set(options) - _RESET_OPTION_KEYS
        if bad:
            raise ValueError(f"unknown reset option(s) {sorted(bad)}; known: "
                             f"{sorted(_RESET_OPTION_KEYS)}")
        if "scenario" in options and options["scenario"] is not None:
            base, cfg, randomized = make_scenario(options["scenario"]), {}, False
        else:
            base, cfg = self.base, sample_config(rng, self.randomize)
            randomized = bool(self.randomize)
        overrides = {k: v for k, v in options.items() if k != "scenario"}
        cfg.update(overrides)
        sc = make_scenario(base, **cfg) if cfg else base
        name = "random" if randomized else ("custom" if overrides else base.name)
        if name != sc.name:
            sc = dc_replace(sc, name=name)
        hit = self._cache.get(sc)
        if hit is None:  # fixed scenarios repeat: build their parameters once
            tp = sc.params(self.params_base)
            hit = (tp, pack(tp))
            if len(self._cache) < 256:
                self._cache[sc] = hit
        return sc, hit[0], hit[1]

    def init_row(self, sc: Scenario, p: np.ndarray, s_row: np.ndarray, r_row: np.ndarray) -> Any:
        """Initial state and row data of an episode; returns info["feasible"]."""
        s_row[:] = M.initial_state(p, sc.speed_m_s)
        r_row[:] = 0.0
        r_row[R_V0] = sc.speed_m_s
        r_row[R_X] = 0.0
        r_row[R_V] = sc.speed_m_s
        r_row[R_DEVICE] = 1.0 if sc.device_available else 0.0
        r_row[R_SLOPE] = sc.slope_permille
        r_row[R_MASS] = sc.mass_t
        r_row[R_MU0] = p[P_mu0]
        d = estimate_stop_distance(p, sc.speed_m_s, self.max_torque_nm, sc.device_available)
        if d <= 0.95 * BRAKING_PATH_LIMIT_M:
            return True
        if d >= 1.05 * BRAKING_PATH_LIMIT_M:
            return False
        return None  # too close to call with the estimate

    def as_array(self, action: Any, n_rows: int, batched: bool = False) -> np.ndarray:
        """Action(s) as a float64 array of shape (n_rows, n_act), or a clear error.

        A single env takes shape (n_act,); a batched env (`batched`) (n_rows, n_act).
        """
        if action is None or isinstance(action, (str, bytes)):
            raise TypeError(f"action must be numeric, got {action!r}")
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise TypeError(f"action must be numeric, got {action!r}") from None
        shape = (n_rows, self.n_act) if batched else (self.n_act,)
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {a.shape}: {action!r}")
        return a.reshape(n_rows, self.n_act)


def make_info(setup: EpisodeSetup, sc_dict: dict, feasible: Any, R_row: np.ndarray,
              st_row: np.ndarray, comp_row: np.ndarray) -> dict[str, Any]:
    """The info dict of one step (or reset) from a row's status and components."""
    stopped = bool(st_row[ST_STOPPED])
    x = float(R_row[R_X])
    lock_ever = bool(R_row[R_LOCKED_EVER])
    locked = bool(st_row[ST_LOCKED])
    return {
        "distance_m": x,
        "speed_m_s": float(R_row[R_V]),
        "time_s": float(R_row[R_TIME]),
        "stop_distance_m": x if stopped else None,
        "stopped": stopped,
        "success": bool(stopped and x <= BRAKING_PATH_LIMIT_M and not lock_ever),
        "wheel_lock": lock_ever,
        "locked": locked,
        "cost": 1.0 if locked else 0.0,
        "lock_time_s": float(R_row[R_LOCKTIME]),
        "max_slip": float(R_row[R_MAXSLIP]),
        "end_reason": END_REASONS[int(st_row[ST_REASON])],
        "reward_components": dict(zip(REWARD_KEYS, comp_row.tolist())),
        "feasible": feasible,
        "scenario": dict(sc_dict),
    }


class Sim:
    """What `env.unwrapped.sim` exposes: the physics of the current episode (read only)."""

    def __init__(self, S: np.ndarray, P: np.ndarray) -> None:
        self._S, self._P = S, P
        self.params: TrainParams | None = None
        self.scenario: Scenario | None = None

    @property
    def state(self) -> np.ndarray:
        """The model state (NS floats, see envs.physics.model)."""
        return self._S[0]

    @property
    def p(self) -> np.ndarray:
        """The packed parameter array the kernel reads."""
        return self._P[0]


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

    ``observation="sensors"`` drops slip, load, force and adhesion (a locomotive cannot
    measure them), adds the wheels' circumferential speeds, and adds Gaussian noise.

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
    60 s). ``info`` carries ``stop_distance_m``, ``success``, ``wheel_lock``, ``feasible``.

    ## Arguments
    scenario (None = randomized, a name such as "paper-stage2" / "slope-20", a config dict
    or a Scenario), dt (control step, s; a multiple of the 2 ms physics step), action_type,
    per_axle, per_section, torque_levels, observation, sensor_noise, reward_weights (partial
    dict over DEFAULT_REWARD_WEIGHTS), max_torque_nm, randomize (field -> (lo, hi) or list),
    overshoot_margin_m, runaway_margin_m_s, render_mode (None | "rgb_array"). All validated;
    ``reset(options=...)`` overrides scenario fields per episode. See docs/env.md.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str | Mapping[str, Any] | Scenario | None = None,
                 dt: float = 0.1, action_type: str = "continuous", per_axle: bool = False,
                 per_section: bool = False, torque_levels: int = 11,
                 observation: str = "full", sensor_noise: float | None = None,
                 reward_weights: Mapping[str, float] | None = None,
                 max_torque_nm: float = 2000.0, randomize: Mapping[str, Any] | None = None,
                 overshoot_margin_m: float = 10.0, runaway_margin_m_s: float = 2.0,
                 render_mode: str | None = None) -> None:
        super().__init__()
        self.setup = EpisodeSetup(scenario, dt, action_type, per_axle, per_section,
                                  torque_levels, observation, sensor_noise, reward_weights,
                                  max_torque_nm, randomize, overshoot_margin_m,
                                  runaway_margin_m_s)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": max(1, int(round(1.0 / self.setup.dt)))}
        self.action_space = self.setup.action_space
        self.observation_space = self.setup.observation_space
        n_obs = self.observation_space.shape[0]
        self._S = np.zeros((1, M.NS))
        self._P = np.zeros((1, NP))
        self._Mcmd = np.zeros((1, 2))
        self._mag = np.zeros((1, 4))
        self._work = np.zeros((1, 1))
        self._peak = np.zeros((1, 4))
        self._R = np.zeros((1, NR))
        self._obs = np.zeros((1, n_obs), np.float32)
        self._comp = np.zeros((1, len(REWARD_KEYS)))
        self._status = np.zeros((1, NST))
        self._noise = np.zeros((1, n_obs))
        self._t_taken = np.zeros(1)
        self._mask = np.ones(1, dtype=np.bool_)
        self._device = np.ones(1, dtype=np.bool_)
        self.sim = Sim(self._S, self._P)
        self._sc_dict: dict[str, Any] = {}
        self._feasible: Any = None
        self._needs_reset = True
        self._history: list[tuple] = []
        self._renderer: Any = None

    # -- Gymnasium API -------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        sc, tp, p = self.setup.episode(self.np_random, options)
        self._P[0] = p
        self._feasible = self.setup.init_row(sc, p, self._S[0], self._R[0])
        self._device[0] = sc.device_available
        self._Mcmd[:] = 0.0
        self._mag[:] = 0.0
        self._work[:] = 0.0
        self._peak[:] = 0.0
        self.sim.params, self.sim.scenario = tp, sc
        self._sc_dict = {"name": sc.name, **sc.config()}
        self._observe(reset=True)
        self._needs_reset = False
        self._history = [self._snapshot()] if self.render_mode else []
        return self._obs[0].copy(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("call reset() before step() (and after an episode ended)")
        st = self.setup
        A = st.as_array(action, 1)
        # the same three compiled calls as the batched env (map_actions, the kernel,
        # post_step), so that single and batched trajectories agree bit for bit
        bad = map_actions(A, st.discrete, st.torque_levels, st.per_axle, st.per_section,
                          st.max_torque_nm, self._device, self._mask, self._Mcmd, self._mag)
        if bad < 0:
            self._t_taken[0] = advance(self._S[0], self._Mcmd[0], self._mag[0], self._P[0], st.h,
                                       st.n_sub, self._work[0], self._peak[0])
            post_step(self._S, self._P, self._Mcmd, self._mag, self._R, st.C, st.sel,
                      st.noise_std, self._noise, self._t_taken, self._mask, False, self._obs,
                      self._comp, self._status)
        if bad >= 0:
            raise ValueError(f"invalid action {action!r}: "
                             + ("entries must be integers in the MultiDiscrete ranges "
                                f"{self.action_space.nvec.tolist()}" if st.discrete
                                else "entries must be finite"))
        self._draw_noise()  # for the next step, so a rejected action draws nothing
        status = self._status[0]
        terminated = bool(status[ST_TERM])
        self._needs_reset = terminated
        if self.render_mode:
            self._history.append(self._snapshot())
        return (self._obs[0].copy(), float(status[ST_REWARD]), terminated, False,
                self._info())

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            self._renderer = Renderer()
        return self._renderer.draw(self._history, self._sc_dict)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers -------------------------------------------------------------------
    def _draw_noise(self) -> None:
        """Sensor noise for the next observation, from np_random (nothing if noise-free)."""
        if self.setup.draw_noise:
            self._noise[0] = self.np_random.standard_normal(self._noise.shape[1])

    def _observe(self, reset: bool) -> None:
        """The reset observation; then the noise of the first step is drawn."""
        st = self.setup
        self._draw_noise()
        post_step(self._S, self._P, self._Mcmd, self._mag, self._R, st.C, st.sel, st.noise_std,
                  self._noise, self._t_taken, self._mask, reset, self._obs, self._comp,
                  self._status)
        self._draw_noise()

    def _info(self) -> dict[str, Any]:
        return make_info(self.setup, self._sc_dict, self._feasible, self._R[0], self._status[0],
                         self._comp[0])

    def _snapshot(self) -> tuple:
        s = self._S[0]
        acc, act, aux = np.empty(M.NQ), np.empty(6), np.empty(M.NA)
        M.evaluate(s, self._Mcmd[0], self._mag[0], self._P[0], acc, act, aux)
        return (float(self._R[0, R_TIME]), float(s[M.IX]), float(s[M.NQ + M.IX]),
                aux[M.A_SLIP:M.A_SLIP + 4].copy(), aux[M.A_F:M.A_F + 4].copy(),
                aux[M.A_N:M.A_N + 4].copy(), s[M.IM:M.IM + 2].copy(),
                aux[M.A_Z:M.A_Z + 4].copy())

    def __getstate__(self) -> dict[str, Any]:
        d = self.__dict__.copy()
        d["_renderer"] = None
        return d


class Renderer:
    """Headless (Agg) frame: a side view of the train on the slope with the 40 m mark,
    and the speed and slip over time below it."""

    def __init__(self, width_px: int = 640, height_px: int = 400) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax_side = self.fig.add_axes((0.07, 0.45, 0.9, 0.5))
        self.ax_v = self.fig.add_axes((0.07, 0.08, 0.4, 0.28))
        self.ax_s = self.fig.add_axes((0.57, 0.08, 0.4, 0.28))

    def draw(self, history: Sequence[tuple], sc: Mapping[str, Any]) -> np.ndarray:
        from matplotlib.patches import Circle, Rectangle

        t, x, v, slip, force, load, torque, z = history[-1]
        slope = float(sc.get("slope_permille", 0.0)) * 1e-3
        exag = 1.0 / 0.05 * 0.15  # draw every slope as steep as 15 % at 50 per mille
        ax = self.ax_side
        ax.clear()
        lim = BRAKING_PATH_LIMIT_M
        xs = np.array([-25.0, 60.0])
        ax.plot(xs, -xs * slope * exag, color="0.3", lw=2)
        ax.axvline(lim, color="red", ls="--", lw=1.5)
        ax.text(lim + 0.5, 3.5, "40 m", color="red", fontsize=8)

        def y_of(xx: float) -> float:
            return -xx * slope * exag

        n_cars = int(min(6, max(1, round(float(sc.get("mass_t", 58.0)) / 5.6))))
        for c in range(n_cars):  # cars behind (uphill of) the locomotive
            x0 = x - 4.5 - 3.2 * (c + 1)
            ax.add_patch(Rectangle((x0, y_of(x0 + 1.5) + 0.4), 3.0, 1.6, color="0.55"))
        ax.add_patch(Rectangle((x - 4.5, y_of(x - 2.25) + 0.4), 4.5, 2.2, color="tab:blue"))
        for k, dxw in ((0, -0.8), (2, -3.7)):  # axle 1 at the head end
            s_k = float(max(slip[k], slip[k + 1]))
            col = "red" if s_k > LOCK_SLIP else ("orange" if s_k > 0.05 else "green")
            ax.add_patch(Circle((x + dxw, y_of(x + dxw) + 0.4), 0.4, color=col))
        if float(np.sum(z)) > 0:
            ax.add_patch(Rectangle((x - 3.2, y_of(x - 2.25) + 0.05), 2.0, 0.3, color="k"))
        ax.set_xlim(-25, 60)
        ax.set_ylim(-10, 6)
        ax.set_xlabel("braking path, m", fontsize=8)
        ax.set_yticks([])
        ax.set_title(f"t = {t:5.1f} s   v = {v:4.2f} m/s   x = {x:5.1f} m   "
                     f"max slip = {float(np.max(slip)):.3f}   F = {float(force[0]):.0f} N",
                     fontsize=8)
        hist = np.array([(h[0], h[2], float(np.max(h[3]))) for h in history])
        for axh, col, lab in ((self.ax_v, 1, "speed, m/s"), (self.ax_s, 2, "max slip")):
            axh.clear()
            axh.plot(hist[:, 0], hist[:, col], color="tab:blue")
            axh.set_xlabel("t, s", fontsize=7)
            axh.set_ylabel(lab, fontsize=7)
            axh.tick_params(labelsize=6)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        self.fig.clear()
