"""Baseline braking controllers with the SB3 ``predict`` interface (see `agents.base`).

* :class:`FixedTorque` - the paper's programs: a constant torque, magnet off or on.
* :class:`BestFixed` - the constant torque that stops a scenario shortest without lock-up,
  found by a batched search over the compiled simulator (cached per scenario).
* :class:`SlipController` - classic wheel-slide protection from the observation only:
  regulates the largest measured slip toward a set point near the adhesion peak and lowers
  the magnet when the slope or the slip calls for it.
* :class:`Oracle` - knows the true adhesion law and the true wheel loads, and commands on
  each axle the torque that holds its weaker wheel at the peak of the creep curve (with
  slip capped below the lock threshold); the magnet is lowered whenever it is fitted.

Each controller has a *physical core* (``command(...) -> (torque per axle N m, magnet)``)
that `envs.simulate.simulate` can drive directly, and an env-facing ``predict`` that decodes
the observation (`OBS_NAMES`, `OBS_SCALE` of `envs.mine_train_env`) and encodes the action.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numba as nb
import numpy as np

from envs.physics import model as M
from envs.physics.integrators import advance
from envs.physics.params import (P_I_g, P_I_w1, P_I_w2, P_M_max, P_r, P_w_x, pack)
from envs.scenarios import BRAKING_PATH_LIMIT_M, Scenario, make_scenario
from envs.simulate import LOCK_SLIP

from .base import BasePolicy

DEFAULT_MAX_TORQUE_NM = 2000.0  # the env's default max_torque_nm (action +1)


# ---------------------------------------------------------------------------
# action and observation helpers (the env contract)
# ---------------------------------------------------------------------------
def torque_action(torque_nm: np.ndarray | float, max_torque_nm: float) -> np.ndarray:
    """Torque per wheel (N m) -> action value in [-1, 1] (linear 0..max_torque_nm)."""
    return np.clip(2.0 * np.asarray(torque_nm, dtype=float) / max_torque_nm - 1.0, -1.0, 1.0)


def env_setting(env: Any, name: str, default: Any) -> Any:
    """A constructor setting of a (possibly wrapped) MineTrainBraking env, else `default`."""
    if env is None:
        return default
    u = getattr(env, "unwrapped", env)
    for holder in (getattr(u, "setup", None), u, getattr(u, "config", None)):
        if holder is None:
            continue
        if isinstance(holder, Mapping) and name in holder:
            return holder[name]
        if hasattr(holder, name):
            return getattr(holder, name)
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
    """Physical quantities from a batch of observations, via the env's OBS_NAMES / OBS_SCALE."""

    def __init__(self) -> None:
        from envs import mine_train_env as E  # the env module defines the layout

        self.names = tuple(E.OBS_NAMES)
        self.scale = dict(E.OBS_SCALE)

    def has(self, name: str) -> bool:
        return name in self.names

    def get(self, obs: np.ndarray, name: str) -> np.ndarray:
        if name not in self.names:
            raise ValueError(f"the observation has no {name!r} (it has {self.names})")
        return obs[:, self.names.index(name)].astype(float) * float(self.scale.get(name, 1.0))


# ---------------------------------------------------------------------------
# fixed torque
# ---------------------------------------------------------------------------
class FixedTorque(BasePolicy):
    """Constant torque per wheel (N m) and a constant magnet command: the paper's programs."""

    def __init__(self, torque_nm: float, magnet: bool = False, *, action_dim: int = 2,
                 max_torque_nm: float = DEFAULT_MAX_TORQUE_NM) -> None:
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
# best fixed torque: batched search over the compiled kernel
# ---------------------------------------------------------------------------
@nb.njit(cache=True)
def fixed_torque_run(p: np.ndarray, s0: np.ndarray, torque: float, magnet: bool, t_end: float,
               x_max: float, h: float, n: int) -> tuple[bool, float, bool, float]:
    """One constant-torque run: (stopped, distance m, locked, max slip), slip checked every
    `n` physics steps of `h` s.

    Stops early at a lock-up (the run can no longer count) or beyond `x_max`.
    """
    s = s0.copy()
    Mcmd = np.array([torque, torque])
    mag = np.full(4, 1.0 if magnet else 0.0)
    work = np.zeros(1)
    peak = np.zeros(4)
    acc = np.empty(M.NQ)
    act = np.empty(6)
    aux = np.empty(M.NA)
    t = 0.0
    max_slip = 0.0
    while t < t_end:
        taken = advance(s, Mcmd, mag, p, h, n, work, peak)
        t += taken
        M.evaluate(s, Mcmd, mag, p, acc, act, aux)
        for k in range(4):
            if aux[M.A_SLIP + k] > max_slip:
                max_slip = aux[M.A_SLIP + k]
        if max_slip > LOCK_SLIP:
            return False, s[M.IX], True, max_slip
        if taken < n * h - 1e-12:
            return True, s[M.IX], False, max_slip
        if s[M.IX] > x_max:
            break
    return False, s[M.IX], False, max_slip


@nb.njit(cache=True, parallel=True)
def _fixed_runs(p: np.ndarray, s0: np.ndarray, torques: np.ndarray, magnet: bool, t_end: float,
                x_max: float, h: float, n: int, stopped: np.ndarray, dist: np.ndarray,
                locked: np.ndarray) -> None:
    for j in nb.prange(torques.shape[0]):
        st, d, lk, _ = fixed_torque_run(p, s0, torques[j], magnet, t_end, x_max, h, n)
        stopped[j], dist[j], locked[j] = st, d, lk


LOCK_CHECK_S = 0.01  # slip is checked for lock-up this often in the kernel runs, s


def _check_steps(h: float) -> tuple[float, int]:
    """(physics step, steps per lock check) for the model's fixed step `h`."""
    return float(h), max(1, int(round(LOCK_CHECK_S / h)))


@dataclass(frozen=True)
class FixedSearchResult:
    """The outcome of :func:`best_fixed_torque` for one scenario and magnet setting."""

    torque_nm: float
    stopped: bool
    stop_distance_m: float | None
    lock_free_max_nm: float  # largest torque found without lock-up
    runs: int


def _score(stopped: np.ndarray, dist: np.ndarray, locked: np.ndarray) -> np.ndarray:
    """Lower is better: locked runs worst, then runs that never stopped, then by distance."""
    return np.where(locked, 1e9, np.where(stopped, dist, 1e6 + 0.0 * dist))


def best_fixed_torque(scenario: Scenario | str | Mapping[str, Any], magnet: bool,
                      max_torque_nm: float = DEFAULT_MAX_TORQUE_NM, t_end: float = 60.0,
                      x_max: float = 80.0, tol_nm: float = 2.0) -> FixedSearchResult:
    """The constant torque in [0, max_torque_nm] that stops `scenario` shortest without lock-up.

    A grid over the whole range, then finer grids between the largest lock-free torque
    and the smallest locking one (stop distance falls with torque until the wheels lock),
    until the bracket is below `tol_nm`. Runs that never stop rank after every stopped run;
    among them the largest lock-free torque (the strongest braking) wins.
    """
    sc = scenario if isinstance(scenario, Scenario) else make_scenario(scenario)
    if not (math.isfinite(max_torque_nm) and max_torque_nm > 0):
        raise ValueError(f"max_torque_nm must be positive, got {max_torque_nm!r}")
    tp = sc.params()
    p = pack(tp)
    h, n = _check_steps(tp.numerics.dt_s)
    use_mag = bool(magnet and sc.device_available)
    s0 = M.initial_state(p, sc.speed_m_s)
    all_t: list[np.ndarray] = []
    all_res: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def run(torques: np.ndarray) -> None:
        stopped = np.zeros(len(torques), dtype=np.bool_)
        dist = np.zeros(len(torques))
        locked = np.zeros(len(torques), dtype=np.bool_)
        _fixed_runs(p, s0, torques, use_mag, t_end, x_max, h, n, stopped, dist, locked)
        all_t.append(torques)
        all_res.append((stopped, dist, locked))

    run(np.linspace(0.0, max_torque_nm, 17))
    for _ in range(6):
        t = np.concatenate(all_t)
        lk = np.concatenate([r[2] for r in all_res])
        if not lk.any():
            break
        lo = t[~lk].max() if (~lk).any() else 0.0
        hi = t[lk][t[lk] > lo].min()
        if hi - lo <= tol_nm:
            break
        run(np.linspace(lo, hi, 10)[1:-1])
    t = np.concatenate(all_t)
    st = np.concatenate([r[0] for r in all_res])
    d = np.concatenate([r[1] for r in all_res])
    lk = np.concatenate([r[2] for r in all_res])
    score = _score(st, d, lk)
    # among equal scores (never stopped) prefer the strongest lock-free torque
    order = np.lexsort((-t, score))
    j = order[0]
    free = t[~lk]
    return FixedSearchResult(
        torque_nm=float(t[j]), stopped=bool(st[j]),
        stop_distance_m=float(d[j]) if st[j] else None,
        lock_free_max_nm=float(free.max()) if free.size else 0.0, runs=int(t.size))


_SEARCH_CACHE: dict[tuple, FixedSearchResult] = {}


def cached_best_fixed(scenario: Scenario, magnet: bool,
                      max_torque_nm: float = DEFAULT_MAX_TORQUE_NM) -> FixedSearchResult:
    """:func:`best_fixed_torque`, cached per (scenario config, magnet, max torque)."""
    cfg = scenario.config()
    key = (tuple(sorted((k, repr(v)) for k, v in cfg.items())), bool(magnet), float(max_torque_nm))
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
        self.max_torque_nm = float(max_torque_nm or env_setting(env, "max_torque_nm",
                                                                DEFAULT_MAX_TORQUE_NM))
        self.name = "best-fixed" + ("+magnet" if magnet else "")

    def for_scenario(self, scenario: Scenario) -> FixedSearchResult:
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
class SlipController(BasePolicy):
    """Wheel-slide protection: drive the largest measured slip to `slip_target`.

    Incremental law on the measured torque: ``cmd = T_meas + gain (s* - s_max) / s*``
    per axle, so with little slip the torque ramps up at the actuator's rate and past the
    set point it backs off in proportion. The magnet is lowered (and kept down) when the
    device is fitted and the slope is at least `magnet_slope_permille`, or the slip reaches
    the set point (adhesion-limited braking), or the stop projected from the measured
    deceleration would not fit in the distance left.
    """

    def __init__(self, slip_target: float = 0.03, gain_nm: float = 150.0,
                 magnet_slope_permille: float = 5.0, *, action_dim: int = 2,
                 max_torque_nm: float = DEFAULT_MAX_TORQUE_NM) -> None:
        super().__init__(action_dim)
        for name, v in (("slip_target", slip_target), ("gain_nm", gain_nm)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        if not 0 < slip_target < LOCK_SLIP:
            raise ValueError(f"slip_target must be in (0, {LOCK_SLIP}), got {slip_target!r}")
        self.slip_target, self.gain_nm = float(slip_target), float(gain_nm)
        self.magnet_slope = float(magnet_slope_permille)
        self.max_torque_nm = float(max_torque_nm)
        self.name = "slip"
        self._latched: np.ndarray = np.zeros(0, dtype=bool)
        self._dec: ObsDecoder | None = None

    def reset(self) -> None:
        self._latched = np.zeros(0, dtype=bool)

    def command_batch(self, slip: np.ndarray, torque: np.ndarray, v: np.ndarray,
                      decel: np.ndarray, slope: np.ndarray, dist_left: np.ndarray,
                      device: np.ndarray, latched: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Physical core on a batch: slip (B,4), measured torque (B,2) -> (torque (B,2), magnet (B,))."""
        s_axle = np.column_stack([slip[:, 0:2].max(axis=1), slip[:, 2:4].max(axis=1)])
        err = (self.slip_target - s_axle) / self.slip_target
        cmd = np.clip(torque + self.gain_nm * np.clip(err, -3.0, 1.0), 0.0, self.max_torque_nm)
        projected = v * v / (2.0 * np.maximum(decel, 1e-3))
        want = (slope >= self.magnet_slope) | (s_axle.max(axis=1) >= self.slip_target) \
            | (projected > 0.8 * dist_left)
        mag = (latched | want) & device
        return cmd, mag

    def command(self, t: float, meas: Mapping[str, Any], scenario: Scenario | None = None
                ) -> tuple[np.ndarray, bool]:
        """The same law on `envs.simulate` measurements (for runs without the env)."""
        sc = scenario or make_scenario(None)
        if t == 0.0:
            self.reset()
        latched = self._latched if self._latched.size == 1 else np.zeros(1, dtype=bool)
        cmd, mag = self.command_batch(
            np.asarray(meas["slip"])[None], np.asarray(meas["torque"])[None],
            np.array([meas["v"]]), np.array([-meas["accel"]]), np.array([sc.slope_permille]),
            np.array([BRAKING_PATH_LIMIT_M - meas["x"]]), np.array([sc.device_available]), latched)
        self._latched = mag.copy()
        return cmd[0], bool(mag[0])

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        d = self._dec = self._dec or ObsDecoder()
        b = obs.shape[0]
        if self._latched.shape != (b,):
            self._latched = np.zeros(b, dtype=bool)
        self._latched[episode_start] = False
        slip = np.column_stack([d.get(obs, f"slip_{w}") for w in ("11", "12", "21", "22")])
        torque = np.column_stack([d.get(obs, "torque_1"), d.get(obs, "torque_2")])
        device = d.get(obs, "device_available") > 0.5 if d.has("device_available") else np.ones(b, bool)
        cmd, mag = self.command_batch(slip, torque, d.get(obs, "speed"), d.get(obs, "decel"),
                                      d.get(obs, "slope"), d.get(obs, "distance_left"), device,
                                      self._latched)
        self._latched = mag.copy()
        return encode(cmd, mag, self.action_dim, self.max_torque_nm)


# ---------------------------------------------------------------------------
# oracle: the true adhesion peak at every wheel
# ---------------------------------------------------------------------------


@nb.njit(cache=True)
def oracle_torque(s: np.ndarray, p: np.ndarray, slip_cap: float, margin: float,
                  out: np.ndarray) -> None:
    """Per-axle torque (N m per wheel) that holds the weaker wheel of each axle at its peak.

    Each wheel's peak creep force at its true load and speed, minus the rolling-resistance
    moment that already brakes it, plus the torque that decelerates the axle's rotating
    inertia with the body; `margin` (< 1) keeps the wheel on the stable side of the peak.
    """
    acc = np.empty(M.NQ)
    act = np.empty(6)
    aux = np.empty(M.NA)
    mag = np.empty(4)
    for k in range(4):
        mag[k] = 1.0 if s[M.ILAM + k] > 0.0 else 0.0
    Mc = np.array([s[M.IM], s[M.IM + 1]])
    M.evaluate(s, Mc, mag, p, acc, act, aux)
    r = p[P_r]
    a_body = -acc[M.IX]  # deceleration, m/s^2
    I_axle = p[P_I_w1] + p[P_I_w2] + p[P_I_g]
    for i in range(2):
        best = 1e18
        for n in range(2):
            k = 2 * i + n
            vw = s[M.NQ + M.IXW + k]
            N = aux[M.A_N + k]
            Fp = M.peak_creep_force(p, N, vw, slip_cap)[0]
            Tk = margin * r * Fp - r * p[P_w_x] * max(N, 0.0)
            if Tk < best:
                best = Tk
        inertia = 0.5 * I_axle * max(a_body, 0.0) / r
        out[i] = min(max(best + inertia, 0.0), p[P_M_max])


class Oracle(BasePolicy):
    """The physical bound: the true adhesion peak held at every axle, magnet down if fitted.

    Privileged: reads ``env.unwrapped.sim.state`` and ``.p`` (true loads, speeds, adhesion).
    On the single-torque action (shape (2,)) the weaker axle sets the common torque.
    """

    privileged = True

    def __init__(self, env: Any = None, *, margin: float = 1.0, slip_cap: float = 0.4,
                 max_torque_nm: float | None = None) -> None:
        super().__init__(env_action_dim(env))
        if not 0.5 <= margin <= 1.0:
            raise ValueError(f"margin must be in [0.5, 1], got {margin!r}")
        if not 0.0 < slip_cap < LOCK_SLIP:
            raise ValueError(f"slip_cap must be in (0, {LOCK_SLIP}), got {slip_cap!r}")
        self.env, self.margin, self.slip_cap = env, float(margin), float(slip_cap)
        self.max_torque_nm = float(max_torque_nm or env_setting(env, "max_torque_nm",
                                                                DEFAULT_MAX_TORQUE_NM))
        self.name = "oracle"

    def command_state(self, s: np.ndarray, p: np.ndarray) -> np.ndarray:
        out = np.zeros(2)
        oracle_torque(np.ascontiguousarray(s, dtype=float), p, self.slip_cap, self.margin, out)
        return np.minimum(out, self.max_torque_nm)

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

    @property
    def success(self) -> bool:
        return self.stopped and self.distance_m <= BRAKING_PATH_LIMIT_M and self.max_slip <= LOCK_SLIP


def run_oracle_kernel(scenario: Scenario, dt: float = 0.1, t_end: float = 60.0,
                      margin: float = 1.0, slip_cap: float = 0.4,
                      max_torque_nm: float = DEFAULT_MAX_TORQUE_NM) -> KernelOutcome:
    """The oracle (single torque, magnet down if fitted) on the kernel at the env's control
    step: whether the scenario can be stopped within 40 m without lock-up at all."""
    tp = scenario.params()
    p = pack(tp)
    h, n = _check_steps(tp.numerics.dt_s)
    s = M.initial_state(p, scenario.speed_m_s)
    oracle = Oracle(margin=margin, slip_cap=slip_cap, max_torque_nm=max_torque_nm)
    mag = np.full(4, 1.0 if scenario.device_available else 0.0)
    work, peak = np.zeros(1), np.zeros(4)
    acc, act, aux = np.empty(M.NQ), np.empty(6), np.empty(M.NA)
    n_sub = max(1, int(round(dt / (n * h))))
    t, max_slip = 0.0, 0.0
    while t < t_end - 1e-9:
        tq = np.full(2, oracle.command_state(s, p).min())
        for _ in range(n_sub):
            taken = advance(s, tq, mag, p, h, n, work, peak)
            t += taken
            M.evaluate(s, tq, mag, p, acc, act, aux)
            max_slip = max(max_slip, float(aux[M.A_SLIP:M.A_SLIP + 4].max()))
            if taken < n * h - 1e-12:
                return KernelOutcome(True, float(s[M.IX]), max_slip, t)
        if s[M.IX] > 2 * BRAKING_PATH_LIMIT_M:
            break
    return KernelOutcome(False, float(s[M.IX]), max_slip, t)


_ORACLE_CACHE: dict[tuple, KernelOutcome] = {}


def feasible(scenario: Scenario) -> bool:
    """A scenario is feasible when the oracle stops it within 40 m without lock-up (cached)."""
    key = tuple(sorted((k, repr(v)) for k, v in scenario.config().items()))
    if key not in _ORACLE_CACHE:
        _ORACLE_CACHE[key] = run_oracle_kernel(scenario)
    return _ORACLE_CACHE[key].success
