"""`EnvConfig`: every setting of MineTrainBraking-v2 in one frozen, validated dataclass.

The single env, the batched env and the SB3 adapter take the same keyword arguments and
build one `EnvConfig` from them; each field is checked once, here, with an error naming it.
Also here: the reward weights and the randomized training distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from .observation import obs_names
from .physics.actuators import make_actuator_faults
from .physics.params import TrainParams, check_number
from .sensors import SENSOR_PARAMETERS, fault_randomization, make_faults, sensor_settings
from .rules import MAX_TORQUE_NM
from .scenarios import DEFAULT_CONFIG, Scenario, reject_controller_fields, validate_config

#: reward weights (all >= 0); the components are these times the quantities in docs/env.md
DEFAULT_REWARD_WEIGHTS: dict[str, float] = {
    "stop_bonus": 100.0,  # once, on stopping within 40 m with no wheel ever locked (success)
    "stop_margin": 20.0,  # once, times (40 - stop distance) / 40, on success
    "overshoot": 5.0,  # per metre travelled beyond 40 m
    "failure": 100.0,  # once, on a runaway or running past 40 m + margin (plus the
    #                    overshoot weight times the metres left to 40 m + margin)
    "lock": 20.0,  # per second while any wheel is locked (envs.rules.is_locked)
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
            reject_controller_fields({key: value}, "randomize field")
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


def validate_sensor_randomization(spec: Mapping[str, Any] | None,
                                  settings: Mapping[str, float], control_step_s: float
                                  ) -> dict[str, tuple[float, float]] | None:
    """Check a sensor randomization: sensor parameter -> (lo, hi), both ends valid sensor
    settings (envs.sensors.sensor_settings) with lo <= hi. None or {}: off."""
    if not spec:
        return None
    if not isinstance(spec, Mapping):
        raise TypeError(f"sensor_randomization must be a dict, got {spec!r}")
    out: dict[str, tuple[float, float]] = {}
    for key, value in spec.items():
        if key not in SENSOR_PARAMETERS:
            raise ValueError(f"unknown sensor_randomization parameter {key!r}; known: "
                             f"{list(SENSOR_PARAMETERS)}")
        if not isinstance(value, (tuple, list)) or len(value) != 2:
            raise ValueError(f"sensor_randomization[{key!r}] must be a (lo, hi) range, "
                             f"got {value!r}")
        lo, hi = (sensor_settings({**settings, key: v}, control_step_s=control_step_s)[key]
                  for v in value)
        if lo > hi:
            raise ValueError(f"sensor_randomization[{key!r}] must have lo <= hi, got {value!r}")
        out[key] = (lo, hi)
    return out


def draw_sensor_settings(rng: np.random.Generator, settings: Mapping[str, float],
                         spec: Mapping[str, tuple[float, float]]) -> dict[str, float]:
    """One episode's sensor settings: `settings` with each parameter of a validated
    `sensor_randomization` drawn uniformly (the teeth rounded to a whole number)."""
    out = dict(settings)
    for key, (lo, hi) in spec.items():
        out[key] = float(rng.uniform(lo, hi))
    out["wheel_teeth"] = float(round(out["wheel_teeth"]))
    return out


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {value!r}")
    return bool(value)


@dataclass(frozen=True)
class EnvConfig:
    """The settings of one MineTrainBraking-v2 env (all validated in ``__post_init__``).

    scenario: None (randomized over `randomize`, default DEFAULT_RANDOMIZATION), a name
    such as "paper-stage2" / "slope-20", a config dict or a Scenario. dt: control step, s,
    a multiple of the 5 ms physics step. action_type: "continuous" | "discrete". per_axle /
    per_section: one torque per axle / one magnet command per section. torque_levels:
    levels per discrete torque entry. observation: "full" (privileged) | "sensors".
    sensors: the sensor model's parameters (envs.sensors.SENSOR_PARAMETERS) over its
    defaults; the `full` observation's sensors are ideal unless set. sensor_noise: the white
    noise of every sensor channel in scaled units (0.004: 0.02 m/s on the speeds, 8 N m on
    the torques; it sets the model's four white-noise parameters). speed_sensor_bias: the
    radar's fixed relative bias (+0.03 reads 3 % high). sensor_faults: a list of fault dicts
    (envs.sensors.make_fault). actuator_faults: a list of fault dicts ``{"target": "axle_1" |
    "axle_2" | "magnet", "kind", "start_s", ...}`` acting on the plant
    (envs.physics.actuators.make_actuator_fault). sensor_randomization: parameter -> (lo, hi),
    drawn uniformly per episode. fault_randomization: one random fault per episode, a sensor
    or an actuator one (envs.sensors.FAULT_RANDOMIZATION_DEFAULTS), off by default.
    reward_weights: partial dict over DEFAULT_REWARD_WEIGHTS. max_torque_nm: torque of
    action +1, N m per wheel. randomize: field -> (lo, hi) or list. overshoot_margin_m /
    runaway_margin_m_s: episode-end margins past 40 m and above the initial speed.
    """

    scenario: Any = None
    dt: float = 0.1
    action_type: str = "continuous"
    per_axle: bool = False
    per_section: bool = False
    torque_levels: int = 11
    observation: str = "full"
    sensor_noise: float | None = None
    speed_sensor_bias: float = 0.0
    sensors: Mapping[str, Any] | None = None
    sensor_faults: Any = None
    actuator_faults: Any = None
    sensor_randomization: Mapping[str, Any] | None = None
    fault_randomization: Mapping[str, Any] | None = None
    reward_weights: Mapping[str, float] | None = None
    max_torque_nm: float = MAX_TORQUE_NM
    randomize: Mapping[str, Any] | None = None
    overshoot_margin_m: float = 10.0
    runaway_margin_m_s: float = 2.0
    #: derived: the physics step, s, and physics steps per control step
    h: float = field(init=False, repr=False)
    n_sub: int = field(init=False, repr=False)
    #: derived: the validated sensor parameters (envs.sensors.sensor_settings)
    sensor_settings: Mapping[str, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if self.scenario is not None and not isinstance(self.scenario, (str, Mapping, Scenario)):
            raise TypeError(f"scenario must be None, a name, a dict or a Scenario, "
                            f"got {self.scenario!r}")
        default_spec = DEFAULT_RANDOMIZATION if self.scenario is None else {}
        spec = default_spec if self.randomize is None else self.randomize
        put("randomize", validate_randomization(spec))
        h = TrainParams().numerics.dt_s
        dt = _positive("dt", self.dt, hi=1.0)
        n = int(round(dt / h))
        if n < 1 or abs(n * h - dt) > 1e-9:
            raise ValueError(f"dt must be a multiple of the physics step {h} s, got {self.dt!r}")
        put("dt", n * h)
        put("h", h)
        put("n_sub", n)
        if self.action_type not in ("continuous", "discrete"):
            raise ValueError(f"action_type must be 'continuous' or 'discrete', "
                             f"got {self.action_type!r}")
        put("per_axle", _flag("per_axle", self.per_axle))
        put("per_section", _flag("per_section", self.per_section))
        lv = self.torque_levels
        if isinstance(lv, bool) or not isinstance(lv, (int, np.integer)) or not 2 <= lv <= 1001:
            raise ValueError(f"torque_levels must be an int in [2, 1001], got {lv!r}")
        put("torque_levels", int(lv))
        obs_names(self.observation)
        noise = self.sensor_noise
        if noise is not None:
            noise = _positive("sensor_noise", noise, hi=10.0, allow_zero=True)
        put("speed_sensor_bias", check_number("speed_sensor_bias", self.speed_sensor_bias,
                                              -0.5, 0.5))
        put("sensor_settings", sensor_settings(
            self.sensors, ideal=self.observation != "sensors", sensor_noise=noise,
            speed_sensor_bias=self.speed_sensor_bias, control_step_s=dt))
        if noise is None:
            noise = self.sensor_settings["radar_noise_m_s"] / 5.0
        put("sensor_noise", noise)
        channels = self.obs_names
        put("sensor_faults", make_faults(self.sensor_faults, channels))
        put("actuator_faults", make_actuator_faults(self.actuator_faults))
        put("sensor_randomization", validate_sensor_randomization(
            self.sensor_randomization, self.sensor_settings, dt))
        put("fault_randomization", fault_randomization(self.fault_randomization, channels))
        put("reward_weights", validate_reward_weights(self.reward_weights))
        m_max = TrainParams().actuators.max_torque_nm
        put("max_torque_nm", _positive("max_torque_nm", self.max_torque_nm, hi=m_max))
        put("overshoot_margin_m", _positive("overshoot_margin_m", self.overshoot_margin_m,
                                            hi=1000.0))
        put("runaway_margin_m_s", _positive("runaway_margin_m_s", self.runaway_margin_m_s,
                                            hi=100.0))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> "EnvConfig":
        """An EnvConfig from env keyword arguments, with a clear error for an unknown one."""
        known = [f.name for f in fields(cls) if f.init]
        bad = sorted(set(kwargs) - set(known))
        if bad:
            raise TypeError(f"unknown env argument(s) {bad}; known: {known}")
        return cls(**kwargs)

    @property
    def discrete(self) -> bool:
        return self.action_type == "discrete"

    @property
    def obs_names(self) -> tuple[str, ...]:
        return obs_names(self.observation)

    @property
    def n_act(self) -> int:
        """Action entries: 1 or 2 torques, then 1 or 4 magnet commands."""
        return (2 if self.per_axle else 1) + (4 if self.per_section else 1)
