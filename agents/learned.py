"""The learned braking controller: a policy that sets the slip targets of the slip controller.

A fixed-target wheel-slide protection brakes well where its target lies near the rail's
adhesion peak and poorly elsewhere (a wet rail peaks at 5-10 times the slip of a dry one).
The learned controller keeps the classical inner loop, :class:`agents.slip.SlipController`
on the measured slips, and learns the outer loop: every control step it chooses the slip
target of each axle from a short history of what the locomotive measures (the `sensors`
observation, the slips and body speed the inner loop estimates from it, running means of
each axle's slip, torque and share of steps in a slide over 1 s and 4 s, of the deceleration,
and its own last targets), so it can read the adhesion from how the
train answers the targets it set. The magnet follows the slip controller's rule.

:class:`SetpointCore` is that fixed part for N trains (history, targets, inner loop), in
compiled calls over all trains that follow numpy's arithmetic (`agents.learned_kernels`: bit
for bit the numpy code they replaced, tests/test_compiled_glue.py). The training wraps the
env with it (:class:`SetpointVecEnv`, an SB3 ``VecEnvWrapper``); the shipped model runs
through the same core (:class:`LearnedSlipPolicy`), so training and deployment compute the
same features and actions. Only the training may add two privileged
signals (docs/benchmark.md, :class:`TrainingSignals`): a dense reward for targets near the
true adhesion peak (`peak_shaping`, a target past it counting `peak_shaping_above` times) and
the oracle's return as each episode's baseline (`oracle_baseline`).
"""

from __future__ import annotations

import math
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces

from envs.observation import SENSOR_OBS_NAMES
from envs.physics.measure import MI
from envs.rules import BRAKING_PATH_LIMIT_M
from envs.physics.params import TrainParams
from envs.scenarios import Scenario, make_scenario

from .base import env_obs_names, env_setting
from .baselines import run_oracle_kernel
from .learned_kernels import (exponent_rows, feature_rows, means_rows, observe_rows,
                              shaped_rewards, shaping_rows, step_means_rows)
from .slip import CONTROL_STEP_S, SlipController, command_encode_rows, measurements

#: the kind recorded in a model's meta (``controller``)
CONTROLLER = "slip-setpoint"
#: the learned slip targets lie in this range, log-uniformly over the action -1..1; its
#: geometric centre (action 0, where PPO starts) is the slip controller's tuned set point
#: 0.06; it spans a dirty rail's peak (0.02-0.03 at speed) to most of a wet one's (0.14-0.24)
TARGET_RANGE = (0.02, 0.18)
#: control steps of history the policy sees (the current one included)
STACK = 4
#: the running means among the features (SetpointCore.means) and the time constant of
#: each, s: each axle's slip and torque and the deceleration over 1 s, each axle's share of
#: steps in a slide (the torque memory's onset: a set point past the peak) over 1 s, and
#: each axle's slip, torque and share of steps in a slide again over 4 s
MEAN_TIMES_S = (1.0,) * 7 + (4.0,) * 6
N_MEANS = len(MEAN_TIMES_S)
#: the version of the features (recorded in a model's meta, checked on load)
FEATURES = 4
#: the env settings the controller needs: what a locomotive measures, a torque per axle
ENV_KWARGS = {"observation": "sensors", "per_axle": True}


#: the inner loop's settings (SlipController arguments) that a model's meta records: all but
#: the set point, which the policy sets, and the torque cap, which the env sets
INNER_LOOP_SETTINGS = tuple(k for k in SlipController().settings()
                            if k not in ("slip_target", "max_torque_nm"))


def inner_loop_settings(slip: SlipController | None = None) -> dict[str, float]:
    """The settings of the slip controller under the learned targets (default: its defaults)."""
    settings = (slip or SlipController()).settings()
    return {k: settings[k] for k in INNER_LOOP_SETTINGS}


def controller_meta() -> dict[str, Any]:
    """What a trained model's meta records of this controller: the action's meaning (the
    target range) and the history length, which loading checks, and the inner loop's
    settings, which loading uses (:class:`LearnedSlipPolicy`): a model keeps the slip
    controller it was trained on when the anchor's defaults move."""
    return {"target_range": list(TARGET_RANGE), "stack": STACK, "features": FEATURES,
            "inner_loop": inner_loop_settings()}


def targets_from_action(a: np.ndarray) -> np.ndarray:
    """Per-axle slip targets from actions in [-1, 1] (clipped), log-uniform in TARGET_RANGE."""
    lo, hi = (math.log(v) for v in TARGET_RANGE)
    u = (np.clip(np.asarray(a, dtype=float), -1.0, 1.0) + 1.0) * 0.5
    return np.exp(lo + u * (hi - lo))


#: ln of TARGET_RANGE's low end and the span to its high end, as targets_from_action has them
_LOG_RANGE = (math.log(TARGET_RANGE[0]), math.log(TARGET_RANGE[1]) - math.log(TARGET_RANGE[0]))


def _f64(x: Any) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


class SetpointCore:
    """History, features and inner loop of the learned controller, for `n` trains.

    A control step is a few compiled calls over the `n` trains that write the core's arrays
    in place (`agents.slip`, `agents.learned_kernels`): :meth:`observe` two (the inner
    loop's estimate; the running means, the features and the history), :meth:`act` two and
    numpy's exp (the clipped actions and ln(target); the inner loop's law and the actions)."""

    def __init__(self, n: int, obs_names: tuple[str, ...] = SENSOR_OBS_NAMES,
                 stack: int = STACK, slip_kwargs: Mapping[str, Any] | None = None,
                 dt: float = CONTROL_STEP_S) -> None:
        if tuple(obs_names) != tuple(SENSOR_OBS_NAMES):
            raise ValueError(f"the learned controller reads the 'sensors' observation "
                             f"{list(SENSOR_OBS_NAMES)}, got {list(obs_names)}")
        self.n, self.stack = int(n), int(stack)
        self.n_obs = len(obs_names)
        self.slip = SlipController(**dict(slip_kwargs or {}), action_dim=3)
        self.slip.dt = float(dt)  # the env's control step: the inner loop's rates are per second
        self.n_feat = self.n_obs + 4 + 1 + N_MEANS + 2
        self.hist = np.zeros((self.n, self.stack, self.n_feat), dtype=np.float32)
        self.ema = np.zeros((self.n, N_MEANS))
        self.last_action = np.zeros((self.n, 2))
        #: the slip targets of the last :meth:`act` (n, 2), written in place
        self.targets = np.zeros((self.n, 2))
        self._exponent = np.zeros((self.n, 2))  # ln(target) of the last act
        self._meas = measurements(self.n)  # the inner loop's, written in place each step
        self._observed = False
        self.slip._rows(self.n, np.ones(self.n, dtype=bool))
        self._w: tuple[float, np.ndarray] | None = None

    @property
    def observation_space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self.stack * self.n_feat,), np.float32)

    @property
    def action_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _weights(self) -> np.ndarray:
        """The newest step's weight in each running mean (MEAN_TIMES_S at the slip's dt)."""
        if self._w is None or self._w[0] != self.slip.dt:
            self._w = (self.slip.dt, np.minimum(self.slip.dt / np.asarray(MEAN_TIMES_S), 1.0))
        return self._w[1]

    def feature(self, obs: np.ndarray, m: Mapping[str, np.ndarray], ema: np.ndarray,
                last_action: np.ndarray) -> np.ndarray:
        """One step's features: the observation, the estimated slip of each wheel, the
        observer's body speed, the running means `ema` (:meth:`means`) and the policy's
        last action (the targets the train is answering)."""
        obs = _f64(obs)
        if obs.ndim != 2 or obs.shape[1] != self.n_obs:
            raise ValueError(f"observations must have shape (n, {self.n_obs}), got {obs.shape}")
        out = np.empty((obs.shape[0], self.n_feat), dtype=np.float32)
        feature_rows(obs, _f64(m["slip"]), _f64(m["v"]), _f64(ema), _f64(last_action), out)
        return out

    @staticmethod
    def step_means(m: Mapping[str, np.ndarray], sliding: np.ndarray) -> np.ndarray:
        """What the running means follow (n, N_MEANS): each axle's mean slip (in units of
        0.1), each axle's torque (in units of 2000 N m), the deceleration (m/s^2), whether
        each axle's inner loop is in a slide, and the slips, torques and slides again."""
        slip = _f64(m["slip"])
        out = np.empty((slip.shape[0], N_MEANS))
        step_means_rows(slip, _f64(m["torque"]), _f64(m["decel"]), _f64(sliding), out)
        return out

    def means(self, m: Mapping[str, np.ndarray], prev: np.ndarray, starts: np.ndarray,
              sliding: np.ndarray) -> np.ndarray:
        """The running means (MEAN_TIMES_S) after this step, `sliding` (n, 2) the axles in a
        slide: the noise-free trend of the operating point, from which the policy can read
        the rail."""
        ema = np.array(prev, dtype=np.float64, copy=True, order="C")
        means_rows(_f64(m["slip"]), _f64(m["torque"]), _f64(m["decel"]), _f64(sliding),
                   np.ascontiguousarray(starts, dtype=np.bool_), self._weights(), ema)
        return ema

    def _check(self, obs: np.ndarray, n: int) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if obs.shape != (n, self.n_obs):
            raise ValueError(f"observations must have shape ({n}, {self.n_obs}), "
                             f"got {obs.shape}")
        return obs if obs.flags.c_contiguous else np.ascontiguousarray(obs)

    def observe(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Advance the inner loop's memory and push this step's features; rows that start an
        episode fill their history with them. Returns the stacked features
        (n, stack * n_feat), oldest first (a fresh array; the core's own are written in
        place, the measurements too)."""
        st = starts
        if not (isinstance(st, np.ndarray) and st.dtype == np.bool_ and st.shape == (self.n,)):
            st = np.ascontiguousarray(np.broadcast_to(np.asarray(starts, dtype=bool), (self.n,)))
        obs = self._check(obs, self.n)
        slip = self.slip  # its update (rows that start begin afresh), into the core's arrays
        m = slip._sense(obs, slip._rows(self.n, st), self._meas)
        self._observed = True
        out = np.empty((self.n, self.stack * self.n_feat), dtype=np.float32)
        observe_rows(obs, m["slip"], m["v"], m["torque"], m["decel"],
                     self.slip._state["sliding"], st, self._weights(), self.ema,
                     self.last_action, self.hist, out)
        return out

    def peek(self, b: int, obs: np.ndarray) -> np.ndarray:
        """Row `b`'s stacked features with `obs` pushed, leaving the history, the means and
        the inner loop unchanged (the terminal observation of an episode that ended)."""
        obs = self._check(np.asarray(obs).reshape(1, -1), 1)
        m = self.slip.preview(obs, b)
        out = np.empty((1, self.stack * self.n_feat), dtype=np.float32)
        observe_rows(obs, m["slip"], m["v"], m["torque"], m["decel"],
                     self.slip.sliding(slice(b, b + 1)), np.zeros(1, dtype=np.bool_),
                     self._weights(), self.ema[b:b + 1].copy(), self.last_action[b:b + 1].copy(),
                     self.hist[b:b + 1].copy(), out)
        return out[0]

    def act(self, action: np.ndarray) -> np.ndarray:
        """Env actions (n, 3): the slip controller driving each axle to its learned target
        (:attr:`targets`, :func:`targets_from_action`), on the measurements of the last
        :meth:`observe`; three compiled or numpy calls in all."""
        if not self._observed:
            raise RuntimeError("call observe() before act(): the inner loop acts on its "
                               "measurements")
        a = np.asarray(action, dtype=np.float64).reshape(self.n, 2)
        lo, span = _LOG_RANGE
        exponent_rows(a, lo, span, self.last_action, self._exponent)
        np.exp(self._exponent, out=self.targets)  # numpy's exp, as targets_from_action's
        out = np.empty((self.n, 3), dtype=np.float32)
        command_encode_rows(*self.slip._law_args(self._meas, self.targets), out)
        return out


@dataclass(frozen=True)
class TrainingSignals:
    """The privileged training signals of :class:`SetpointVecEnv`, checked (training only:
    the policy never reads them; the yaml's keys of the same names, a model's meta).

    `oracle_baseline`: the oracle's return of each episode's scenario is subtracted at its
    end. `peak_shaping` (>= 0): the weight of the dense reward for targets near the true
    adhesion peak. `peak_shaping_above` (> 0): how many times a target above the peak counts
    against one as far below it (1: symmetric). And, not a signal but how the controller runs:
    `supervised`, the safety supervisor in the loop as it is deployed (`agents.supervisor`;
    a model's meta records it and loading wraps the model in it)."""

    oracle_baseline: bool = False
    peak_shaping: float = 0.0
    peak_shaping_above: float = 1.0
    supervised: bool = False

    def __post_init__(self) -> None:
        for name in ("oracle_baseline", "supervised"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        for name, strict in (("peak_shaping", False), ("peak_shaping_above", True)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) \
                    or not math.isfinite(v) or v < 0 or (strict and v == 0):
                raise ValueError(f"{name} must be a number {'>' if strict else '>='} 0, got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> TrainingSignals:
        """The signals named in `m` (a yaml's hyperparameters, a model's meta); the
        others off (the defaults)."""
        return cls(**{f.name: m[f.name] for f in fields(cls) if f.name in m})

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def any(self) -> bool:
        """Whether a signal is on (or the shaping's asymmetry is set): the direct controller
        has none."""
        return self != TrainingSignals()


class SensorRandomization:
    """Training-time domain randomization of the sensors, per train and episode: an extra
    noise std (scaled units, on the noisy channels, on top of the env's own) and a relative
    ground-speed bias, each drawn uniformly from its range at every episode start. The
    shipped controller is then evaluated on the env's sensors as they are."""

    def __init__(self, n: int, noise: tuple[float, float] = (0.0, 0.0),
                 speed_bias: tuple[float, float] = (0.0, 0.0), seed: int = 0) -> None:
        from envs.observation import noise_std

        for name, (lo, hi) in (("noise", noise), ("speed_bias", speed_bias)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"sensor_randomization {name} must be a (lo, hi) range, "
                                 f"got {(lo, hi)!r}")
        if noise[0] < 0:
            raise ValueError(f"sensor_randomization noise must be >= 0, got {noise!r}")
        self.noise, self.speed_bias = tuple(map(float, noise)), tuple(map(float, speed_bias))
        self.rng = np.random.default_rng(seed)
        self.noisy = noise_std(SENSOR_OBS_NAMES, 1.0) > 0
        self.speed = SENSOR_OBS_NAMES.index("speed")
        self.std = np.zeros(n)
        self.gain = np.ones(n)

    def redraw(self, rows: np.ndarray) -> None:
        rows = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows)
        self.std[rows] = self.rng.uniform(*self.noise, len(rows))
        self.gain[rows] = 1.0 + self.rng.uniform(*self.speed_bias, len(rows))

    def apply(self, obs: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """`obs` (B, n_obs) of trains `rows` (default all) as the randomized sensors read it."""
        rows = np.arange(len(self.std)) if rows is None else np.asarray(rows)
        out = np.array(obs, dtype=np.float32, copy=True)
        out[:, self.speed] *= self.gain[rows]
        extra = self.rng.standard_normal((len(rows), int(self.noisy.sum())))
        out[:, self.noisy] += (self.std[rows][:, None] * extra).astype(np.float32)
        return out


try:
    from stable_baselines3.common.vec_env import VecEnvWrapper
except ImportError:  # the rl extra is not installed: the controller cannot be trained here
    VecEnvWrapper = object  # type: ignore[misc,assignment]


class SetpointVecEnv(VecEnvWrapper):  # type: ignore[misc,valid-type]
    """An SB3 VecEnv whose actions are per-axle slip targets (see the module doc).

    Wraps a VecEnv of MineTrainBraking-v2 with ``observation="sensors"`` and
    ``per_axle=True`` (:data:`ENV_KWARGS`); observations are the stacked features."""

    def __init__(self, venv: Any, stack: int = STACK,
                 sensor_randomization: Mapping[str, Any] | None = None, seed: int = 0,
                 signals: TrainingSignals = TrainingSignals()) -> None:
        self.core = SetpointCore(venv.num_envs, stack=stack,
                                 dt=env_setting(venv, "dt", CONTROL_STEP_S))
        super().__init__(venv, observation_space=self.core.observation_space,
                         action_space=self.core.action_space)
        self.sensors = (SensorRandomization(venv.num_envs, **dict(sensor_randomization), seed=seed)
                        if sensor_randomization else None)
        if not isinstance(signals, TrainingSignals):
            raise TypeError(f"signals must be TrainingSignals, got {signals!r}")
        self.signals = signals
        # the safety supervisor between the env and the controller, as deployed: it checks the
        # readings before the features see them and guards the torques the inner loop sends
        self.supervisor = None
        if signals.supervised:
            from .supervisor import SupervisorCore

            # configured as deployed: the env's control step and torque range, the sensors'
            # datasheet, never an episode's drawn sensors
            self.supervisor = SupervisorCore()
            self.supervisor.configure(venv)
        # the batched env's core: the true peaks (peak_shaping), each running episode's
        # scenario and parameters (oracle_baseline)
        self._core_env = env_setting(venv, "core", None) if signals.any else None
        for name, on in (("peak_shaping", signals.peak_shaping > 0),
                         ("oracle_baseline", signals.oracle_baseline)):
            if on and not hasattr(self._core_env, "batch"):
                raise ValueError(f"{name} needs the native batched env (envs.sb3_vec)")
        if self.signals.oracle_baseline:
            self.weights = dict(env_setting(venv, "reward_weights", None) or {})
            self.margin_m = float(env_setting(venv, "overshoot_margin_m", 10.0))
            self.max_torque_nm = float(env_setting(venv, "max_torque_nm", 2000.0))
            if not self.weights:
                raise ValueError("oracle_baseline needs the env's reward_weights")
            # each episode's baseline is computed while it runs, on a second thread (the
            # kernel releases the GIL): the value is the same, only the training is faster
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="oracle-baseline")
            self._pending: list[tuple[dict[str, Any], Future] | None] = [None] * self.num_envs
            self._unstarted = set(range(self.num_envs))  # the rows whose pending is None

    def baseline(self, scenario: Mapping[str, Any]) -> float:
        """The return of the oracle's run of `scenario` under the env's reward weights: an
        action-independent baseline of the episode (`oracle_baseline`). Subtracted from an
        episode's last reward, it leaves the return the policy gains or loses against the
        bound; the optimal policy is the same, but most of the return's spread between
        scenarios (feasible or not, short or long stops) is gone, and with it most of the
        value function's error near the feasibility boundary, where the targets matter."""
        cfg = {k: v for k, v in scenario.items() if k != "name"}
        return self._oracle_return(make_scenario(cfg))

    def _oracle_return(self, scenario: Scenario, params: TrainParams | None = None) -> float:
        """:meth:`baseline` of `scenario`, whose model parameters are `params` (None: built
        from it; the env's own, which are the same, save building them again)."""
        lim = BRAKING_PATH_LIMIT_M
        run = run_oracle_kernel(scenario, dt=self.core.slip.dt, max_torque_nm=self.max_torque_nm,
                                params=params)
        w = self.weights
        if run.success:
            return w["stop_bonus"] + w["stop_margin"] * (lim - run.distance_m) / lim
        if run.stopped and run.distance_m <= lim + self.margin_m:
            return -w["overshoot"] * max(run.distance_m - lim, 0.0)
        return -w["failure"] - w["overshoot"] * self.margin_m

    def _episode_baseline(self, b: int, scenario: Mapping[str, Any]) -> float:
        """The baseline of train `b`'s episode that ended on `scenario`: the one computed
        while it ran (:meth:`_start_baselines`), or now if none was (or for another one)."""
        pending, self._pending[b] = self._pending[b], None
        self._unstarted.add(b)
        if pending is not None and pending[0] == scenario:
            return float(pending[1].result())
        return self.baseline(scenario)

    def _start_baselines(self, infos: Any, dones: np.ndarray) -> None:
        """Start the baseline of every running episode that has none yet: its scenario and
        parameters from the batched env's core (the step infos of a running episode may be
        light, `envs.sb3_vec`); the key is the scenario as its info at the end gives it."""
        eps = self._core_env
        for b in [b for b in self._unstarted if not dones[b]]:
            sc = eps.scenarios[b]
            job = self._pool.submit(self._oracle_return, sc, eps.params[b])
            self._pending[b] = ({"name": sc.name, **sc.config()}, job)
            self._unstarted.discard(b)

    def close(self) -> None:
        if self.signals.oracle_baseline:
            self._pool.shutdown(wait=True, cancel_futures=True)
        super().close()

    def _read(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """The observations as the (randomized) sensors read them (new draws at starts), then
        as the supervisor repairs them."""
        if self.sensors is not None:
            self.sensors.redraw(starts)
            obs = self.sensors.apply(obs)
        if self.supervisor is None:
            return obs
        return self.supervisor.repair(obs, starts)

    def reset(self) -> np.ndarray:
        if self.signals.oracle_baseline:  # every episode begins afresh
            self._pending = [None] * self.num_envs
            self._unstarted = set(range(self.num_envs))
        starts = np.ones(self.num_envs, dtype=bool)
        return self.core.observe(self._read(self.venv.reset(), starts), starts)

    def step_async(self, actions: np.ndarray) -> None:
        env_actions = self.core.act(actions)
        self._targets = self.core.targets
        if self.supervisor is not None:
            env_actions = self.supervisor.protect(env_actions)
        self.venv.step_async(env_actions)

    def shaping(self) -> np.ndarray:
        """The privileged training reward of `peak_shaping` (n,): minus the weight times the
        mean over the axles of ln(target / peak)^2, the peak being the true slip of the
        adhesion peak (the mean of the axle's wheels, within TARGET_RANGE), while the train
        is faster than the slip controller's hold speed (slower, the targets do nothing).
        A target above the peak counts `peak_shaping_above` times (1: symmetric): past the
        peak a target costs a slide, below it a little force. A dense, immediate signal for
        a target near the peak; the shipped policy never sees the peak."""
        out = np.empty(self.num_envs)
        shaping_rows(*self._shaping_args(), out)
        return out

    def _shaping_args(self) -> tuple[Any, ...]:
        """ln(target / peak) (numpy's log) and the settings of the shaping kernels."""
        batch = self._core_env.batch
        d = np.log(self._targets / np.clip(batch.axle_peak_slips(), *TARGET_RANGE))
        return (d, batch.meas, MI["v"], self.core.slip.hold_speed, -self.signals.peak_shaping,
                self.signals.peak_shaping_above)

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self.signals.peak_shaping > 0:  # the rows that ended were reset: their peaks are new
            shaped = np.empty_like(rewards)
            shaped_rewards(rewards, dones, *self._shaping_args(), shaped)
            rewards = shaped
        for b in np.flatnonzero(dones):
            term = infos[b].get("terminal_observation")
            if term is not None:
                term = np.asarray(term)
                if self.sensors is not None:  # the ended episode's sensors
                    term = self.sensors.apply(term[None], np.array([b]))[0]
                infos[b]["terminal_observation"] = self.core.peek(int(b), term)
            if self.signals.oracle_baseline:
                rewards[b] -= self._episode_baseline(int(b), infos[b]["scenario"])
        if self.signals.oracle_baseline:
            self._start_baselines(infos, dones)
        starts = np.asarray(dones, dtype=bool)
        return self.core.observe(self._read(obs, starts), starts), rewards, dones, infos


class LearnedSlipPolicy:
    """The shipped learned controller behind `predict` (on the `sensors`, per-axle env).

    Holds per-row history; call with ``episode_start`` (or :meth:`reset`) at new episodes.
    """

    privileged = False
    batched = True  #: predict takes a batch and keeps its history per row (train.batched)
    env_kwargs = dict(ENV_KWARGS)

    def __init__(self, sb3: Any, stack: int = STACK) -> None:
        self.sb3, self.stack = sb3, int(stack)
        self.name = sb3.name
        self.meta = sb3.meta
        self.dt = CONTROL_STEP_S  # until bind reads the env's
        self.inner_loop = dict((self.meta or {}).get("inner_loop") or {})
        unknown = set(self.inner_loop) - set(INNER_LOOP_SETTINGS)
        if unknown:
            raise ValueError(f"{self.name}: unknown inner-loop settings {sorted(unknown)} "
                             f"in its meta")
        for key in ("target_range", "stack", "features"):
            have = controller_meta()[key]
            saved = (self.meta or {}).get(key, 1 if key == "features" else None)
            if saved is not None and saved != have:
                raise ValueError(f"{self.name} was trained with {key} {saved}, this "
                                 f"agents.learned has {have}: retrain it, or use the version "
                                 f"of agents/learned.py it was trained with")
        self._core: SetpointCore | None = None

    def reset(self) -> None:
        self._core = None

    def bind(self, env: Any) -> "LearnedSlipPolicy":
        """Check that `env` shows the observation the model was trained on; take its `dt`."""
        names = env_obs_names(env)
        if names is not None and names != tuple(SENSOR_OBS_NAMES):
            raise ValueError(f"{self.name} was trained on the 'sensors' observation; this env "
                             f"shows {list(names)} (make it with observation='sensors')")
        self.dt = float(env_setting(env, "dt", CONTROL_STEP_S))
        if self._core is not None:
            self._core.slip.dt = self.dt
        return self

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        n = batch.shape[0]
        fresh = self._core is None or self._core.n != n
        if fresh:
            self._core = SetpointCore(n, stack=self.stack, slip_kwargs=self.inner_loop,
                                      dt=self.dt)
        if fresh:
            starts = np.ones(n, dtype=bool)
        elif episode_start is None:
            starts = np.zeros(n, dtype=bool)
        else:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool), (n,)).copy()
        feats = self._core.observe(batch, starts)
        a, _ = self.sb3.model.predict(self.sb3.normalize(feats), deterministic=deterministic)
        act = self._core.act(np.asarray(a).reshape(n, -1))
        return (act[0] if single else act), state

    def __repr__(self) -> str:
        return f"<LearnedSlipPolicy {self.name}>"
