"""Baseline braking controllers with the SB3 ``predict`` interface (see `agents.base`).

* :class:`FixedTorque` - the paper's programs: a constant torque, magnet off or on.
* :class:`BestFixed` - the constant torque that stops a scenario shortest without lock-up:
  the lock threshold of :func:`best_fixed_torque` (cached per scenario).
* :class:`SlipController` - classic wheel-slide protection from the observation only:
  regulates the largest measured slip toward a set point near the adhesion peak and lowers
  the magnet when the slope or the slip calls for it (its own module, `agents.slip`;
  imported here too).
* :class:`Oracle` - knows the true adhesion law under each wheel and ahead of it and the
  true wheel loads, and commands on each axle the torque that holds it at the peak of its
  creep curve (with slip capped below the lock threshold), releasing a wheel past the peak
  back to it and meeting a change of adhesion ahead in time; the magnet is lowered whenever
  it is fitted (the law: `envs.physics.oracle`).

The one constant-torque run and the one lock-threshold search of the project are
:func:`fixed_run` and :func:`best_fixed_torque` (the compiled code is `envs.physics.runs`,
the definition - horizon, lock check, tolerance - is :data:`RUN_T_END_S`,
:data:`RUN_CHECK_S`, :data:`SEARCH_TOL_NM` and the rules of `envs.rules`). `best-fixed` in
`evaluate`, in `mass` and in `reproduce` all go through them.

Each controller has a *physical core* (``command(...) -> (torque per axle N m, magnet)``)
that `envs.simulate.simulate` can drive directly, and an env-facing ``predict`` that decodes
the observation (`OBS_NAMES`, `OBS_SCALE` of `envs.mine_train_env`) and encodes the action.
The env-contract helpers (:func:`encode`, :func:`env_setting`, :class:`ObsDecoder`, ...)
live in `agents.base` and are imported here as before.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from envs.physics import oracle as physics_oracle
from envs.physics import runs
from envs.physics.params import TrainParams
from envs.rules import BRAKING_PATH_LIMIT_M, LOCK_SLIP, MAX_TORQUE_NM, is_success
from envs.scenarios import Scenario, make_scenario

from .base import (BasePolicy, ObsDecoder, encode, env_action_dim,  # noqa: F401  (re-exported)
                   env_obs_names, env_setting, torque_action)
from .slip import (CONTROL_STEP_S, CREEP_DECEL_M_S2, HOLD_AVERAGE_S,  # noqa: F401  (re-exported)
                   HOLD_RELEASE_SHARE, HOLD_RELEASE_SLIP, HOLD_RELEASE_SPEED, MAX_SLIP_TARGET,
                   MEMORY_FIELDS, SLIDE_RATIO, SLIP_V_EPS_M_S, STOP_RAMP_NM_S, SlipController,
                   axle_slip, measured_slip)

#: The one constant-torque run: its horizon (s), how far it runs (m: twice the 40 m path, so
#: that a lock-up soon after a failed stop still counts) and how often it checks the slip
#: for lock-up (s; a lock-up persists for seconds). It also ends at the stop and at a lock-up.
RUN_T_END_S = 120.0
RUN_X_MAX_M = 2 * BRAKING_PATH_LIMIT_M
RUN_CHECK_S = 0.05
#: The one lock-threshold search: the best fixed torque is found to this, N m.
SEARCH_TOL_NM = 1.0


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
        raise ValueError(f"{env!r} has no .unwrapped.sim; privileged baselines need the single "
                         "env (envs.registration.ENV_ID)")
    return sim


def env_actuator_faults(env: Any) -> tuple[tuple[Any, ...], float]:
    """The actuator faults of a single env's episode and its time now (s): privileged, read
    from the env's core (``env.unwrapped.core``); none where the env has no such faults."""
    from envs.core import R_TIME

    core = getattr(getattr(env, "unwrapped", env), "core", None)
    faults = tuple(getattr(core, "actuator_faults", [()])[0]) if core is not None else ()
    return (faults, float(core.R[0, R_TIME])) if faults else ((), 0.0)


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
# oracle: the true adhesion peak at every wheel (the law: envs.physics.oracle)
# ---------------------------------------------------------------------------
class Oracle(BasePolicy):
    """The physical bound: the true adhesion peak held at every axle, magnet down if fitted
    (`envs.physics.oracle.oracle_torque`, re-commanded at the env's control step).

    Privileged: reads ``env.unwrapped.sim.state`` and ``.p`` (true loads, speeds, adhesion).
    It brakes each axle on its own (``per_axle``), so it bounds the per-axle controllers
    too; on a single-torque action (shape (2,)) the weaker axle sets the common torque.
    """

    privileged = True
    #: the env settings it needs: one torque per axle
    env_kwargs = {"per_axle": True}

    def __init__(self, env: Any = None, *, margin: float = 1.0, slip_cap: float = 0.4,
                 max_torque_nm: float | None = None) -> None:
        super().__init__(env_action_dim(env))
        if not 0.5 <= margin <= 1.0:
            raise ValueError(f"margin must be in [0.5, 1], got {margin!r}")
        if not 0.0 < slip_cap < LOCK_SLIP:
            raise ValueError(f"slip_cap must be in (0, {LOCK_SLIP}), got {slip_cap!r}")
        self.env, self.margin, self.slip_cap = env, float(margin), float(slip_cap)
        self.max_torque_nm = float(max_torque_nm or env_setting(env, "max_torque_nm", MAX_TORQUE_NM))
        self.name = "oracle"

    def command_state(self, s: np.ndarray, p: np.ndarray, dt: float = CONTROL_STEP_S,
                      actuator_faults: Sequence[Any] = (), t: float = 0.0) -> np.ndarray:
        """Torque per axle (2,) from the simulator's state and packed parameters, for a
        command held `dt` s (the env's control step), knowing the episode's actuator faults
        at its time `t` s."""
        return physics_oracle.oracle_command(s, p, self.slip_cap, self.margin, self.max_torque_nm,
                                             dt, actuator_faults, t)

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        if obs.shape[0] != 1:
            raise ValueError("the oracle reads one env's simulator: predict one observation at a time")
        sim = env_sim(self.env)
        faults, t = env_actuator_faults(self.env)
        torque = self.command_state(np.asarray(sim.state), np.asarray(sim.p),
                                    float(env_setting(self.env, "dt", CONTROL_STEP_S)), faults, t)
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
                      margin: float = 1.0, slip_cap: float = 0.4,
                      max_torque_nm: float = MAX_TORQUE_NM,
                      params: TrainParams | None = None,
                      actuator_faults: Sequence[Any] | None = None) -> KernelOutcome:
    """The oracle (one torque per axle, magnet down if fitted) on the kernel at the env's control
    step, slip checked every 10 ms, up to twice the 40 m path: whether the scenario can be
    stopped within 40 m without lock-up at all. `params`: the scenario's model parameters
    when the caller has them (default: ``scenario.params()``). `actuator_faults`: the case's
    actuator faults (the env setting's fault dicts), applied as the env applies them and
    known to the oracle (privileged: a bound for the faulty case)."""
    tp = scenario.params() if params is None else params
    r = physics_oracle.oracle_run(tp, scenario.speed_m_s,
                                  bool(scenario.device_available), dt_s=dt, t_end_s=t_end,
                                  x_max_m=2 * BRAKING_PATH_LIMIT_M, check_s=0.01,
                                  slip_cap=slip_cap, margin=margin, max_torque_nm=max_torque_nm,
                                  actuator_faults=list(actuator_faults or ()))
    return KernelOutcome(r.stopped, r.distance_m, r.max_slip, r.time_s, r.locked)


_ORACLE_CACHE: dict[tuple, KernelOutcome] = {}


def feasible(scenario: Scenario, actuator_faults: Sequence[Any] | None = None) -> bool:
    """A scenario is feasible when the oracle stops it within 40 m without lock-up (cached);
    with `actuator_faults`, the oracle that knows them (:func:`run_oracle_kernel`)."""
    faults = tuple(json.dumps(f.as_dict() if hasattr(f, "as_dict") else dict(f), sort_keys=True)
                   for f in (actuator_faults or ()))
    key = (scenario_key(scenario), faults)
    if key not in _ORACLE_CACHE:
        _ORACLE_CACHE[key] = run_oracle_kernel(scenario, actuator_faults=actuator_faults)
    return _ORACLE_CACHE[key].success
