"""The locomotive's sensors: what the `sensors` observation reads, with the errors real sensors
have and the faults they suffer. A sensor fault acts on the reading only; the plant is
untouched (actuator faults, which act on the plant, are in :mod:`envs.physics.actuators`).

The sensor channels (each an entry of the `sensors` observation, in physical units):

==================  ==========================================================================
channel             sensor and model
==================  ==========================================================================
wheel_speed_11..22  a phonic wheel per wheel (``wheel_teeth`` teeth), its speed computed by the
                    M/T method: the teeth counted from the last tooth edge at or before
                    ``wheel_window_s`` ago to the last edge now, over the time between those two
                    edges (time-stamped to ``wheel_timer_s``). With no edge in the window (a slow
                    wheel) the reading is bounded by one tooth pitch over the time since the last
                    edge, so the error grows as the speed falls. Times (1 + e) of the axle's
                    wheel-diameter error e (worn wheels, drawn per episode), a relative jitter
                    (tooth-pitch irregularity) and white noise.
speed               a Doppler ground-speed radar: updated every ``radar_period_s`` (phase drawn
                    per episode) with the body speed at the update times (1 + bias) plus noise;
                    it reads 0 below ``radar_min_speed_m_s`` and on a random dropout.
decel               an accelerometer, its gravity compensated with the route map's slope: the
                    mean deceleration over the last control step plus a bias (drawn per
                    episode), minus g e / 1000 of the map's slope error e (per mille), plus
                    noise.
torque_1, torque_2  the drives' torque feedback: the torque the wheels get plus noise (an
                    actuator fault shows in it).
==================  ==========================================================================

Three more entries of the `sensors` observation are derived, not read from the simulator:

* ``distance`` (and ``distance_left``, 40 m less it): odometry, the trapezoid integral over the
  control steps of the ground-speed reading as it reaches the observation (its bias, noise,
  dropouts and faults); where the reading is below ``radar_min_speed_m_s`` (a dropout, a dead
  radar, near standstill) the fastest wheel-speed reading bridges it (under braking the wheels
  turn slower than the train, so the fastest is the closest).
* ``slope``: the route map's gradient, the true one plus one error e drawn U(-s, s) per episode
  (``slope_error_permille``). The same e enters the accelerometer's gravity compensation, so
  decel + g slope / 1000 (the specific force the accelerometer measures) carries no slope error.
* ``mass``: the consist entry, the true trailing mass times (1 + e), e drawn U(-m, m) per episode
  (``mass_error``).

Every sensor reads what was ``latency_s`` ago (at most one control step): the wheels' M/T
window ends then, the radar's update is at least that old, the accelerometer and the torque
feedback read the signal then (linear between the samples). Then the faults act
(``sensor_faults``, :data:`FAULT_KINDS`): dead (reads 0), stuck (frozen at its last value),
drift (a growing offset), intermittent (spikes or dropouts), noisy (many times the channel's
normal noise) and scale (the reading times k). A fault may act on a group of channels at once
(a common cause: :data:`CHANNEL_GROUPS`, or a list of channels); the group's channels share its
random draws.

The compiled model keeps each train's settings, state, faults and random deviates as records
whose fields are named here alone (:data:`SETTINGS_FIELDS`, :data:`STATE_FIELDS`,
:data:`FAULT_FIELDS`, :data:`DEVIATE_FIELDS`, each field with its unit and meaning); the env
core holds them as float rows, and :func:`sense` reads them by field.
Parameters, units, defaults, typical ranges and sources: :data:`SENSOR_PARAMETERS`,
:data:`FAULT_PARAMETERS`, docs/parameters.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numba as nb
import numpy as np

from .physics.actuators import (ACTUATOR_FAULT_KINDS, ACTUATOR_KIND_NAMES, ACTUATOR_TARGETS,
                                ActuatorFault, make_actuator_fault, targets_of)
from .physics.measure import WHEELS
from .physics.params import G0

#: the sensor channels, in the order of the packed arrays (a subset of envs.observation.CHANNELS)
SENSOR_CHANNELS: tuple[str, ...] = (tuple(f"wheel_speed_{w}" for w in WHEELS)
                                    + ("speed", "decel", "torque_1", "torque_2"))
SC: dict[str, int] = {c: i for i, c in enumerate(SENSOR_CHANNELS)}
NSC = len(SENSOR_CHANNELS)
SC_WHEEL, SC_RADAR, SC_ACCEL, SC_TORQUE = 0, 4, 5, 6
#: the physical unit of each channel (a fault's drift rate is in this unit per second)
CHANNEL_UNITS = {**{c: "m/s" for c in SENSOR_CHANNELS[:5]}, "decel": "m/s^2",
                 "torque_1": "N m", "torque_2": "N m"}
#: the speed channels (the `scale` fault acts on these only)
SPEED_CHANNELS: tuple[str, ...] = SENSOR_CHANNELS[:5]
#: named groups of channels that fail together (a common cause): one place defines them
CHANNEL_GROUPS: dict[str, tuple[str, ...]] = {
    "axle_1_wheels": ("wheel_speed_11", "wheel_speed_12"),  # one cable, one connector
    "axle_2_wheels": ("wheel_speed_21", "wheel_speed_22"),
    "speed+decel": ("speed", "decel"),  # the ground-speed sensor and the accelerometer of one unit
}
FAULT_KINDS: tuple[str, ...] = ("dead", "stuck", "drift", "intermittent", "noisy", "scale")
FK: dict[str, int] = {k: i for i, k in enumerate(FAULT_KINDS)}
INTERMITTENT_MODES = ("spikes", "dropouts")
#: faults per env at most, each on one channel or a group
MAX_FAULTS = 4
#: faulted channels per env at most (the packed fault array's rows: a group takes one each)
MAX_FAULT_ROWS = 8


@dataclass(frozen=True)
class SensorParameter:
    """One sensor-model parameter: its unit, default, the typical range of real sensors (the
    `stress` benchmark suite draws near its `harsh` end), the accepted range and the source."""

    unit: str
    default: float
    typical: tuple[float, float]
    harsh: str  # "hi" or "lo": the end of `typical` where the sensor is worse
    valid: tuple[float, float]
    source: str
    meaning: str


#: every parameter of the sensor model (docs/parameters.md reproduces this table)
SENSOR_PARAMETERS: dict[str, SensorParameter] = {
    "wheel_teeth": SensorParameter(
        "1", 80, (40, 120), "lo", (0, 1000),
        "[A] phonic wheels of axle-end speed sensors carry tens of teeth (60-120 on rail "
        "vehicles)", "teeth per wheel revolution (0: an ideal encoder, the instantaneous "
        "speed)"),
    "wheel_window_s": SensorParameter(
        "s", 0.02, (0.01, 0.04), "hi", (0.001, 1.0),
        "[A] a wheel-slide protection computes wheel speeds every 10-20 ms (the M/T window); "
        "at most the control step", "sampling period of the speed computation"),
    "wheel_timer_s": SensorParameter(
        "s", 1e-5, (1e-6, 1e-4), "hi", (1e-8, 1e-2),
        "[A] the edge time stamps of a 100 kHz counter", "time-stamp resolution of a tooth edge"),
    "wheel_jitter": SensorParameter(
        "1", 0.002, (0.0, 0.01), "hi", (0.0, 0.1),
        "[A] tooth-pitch irregularity and sensor-gap variation over a window",
        "relative std of a wheel-speed reading"),
    "wheel_noise_m_s": SensorParameter(
        "m/s", 0.02, (0.0, 0.05), "hi", (0.0, 1.0),
        "[A] electrical noise; sensor_noise x 5 m/s (its 0.004 default: 0.02 m/s)",
        "white noise of a wheel-speed reading"),
    "wheel_diameter_error": SensorParameter(
        "1", 0.01, (0.0, 0.03), "hi", (0.0, 0.1),
        "[A] worn wheels: each axle's diameter differs from the nominal one the protection "
        "assumes by U(-e, e), drawn per episode (a few per cent between re-profilings)",
        "per-axle wheel-diameter error bound"),
    "radar_noise_m_s": SensorParameter(
        "m/s", 0.02, (0.0, 0.05), "hi", (0.0, 1.0),
        "[A] a Doppler ground-speed radar's class (0.5-1 % at 3 m/s); sensor_noise x 5 m/s",
        "white noise of the ground-speed reading"),
    "radar_bias": SensorParameter(
        "1", 0.0, (-0.03, 0.03), "hi", (-0.5, 0.5),
        "[A] a fixed relative bias (the track surface); speed_sensor_bias sets it",
        "fixed relative bias of the radar"),
    "radar_bias_spread": SensorParameter(
        "1", 0.01, (0.0, 0.03), "hi", (0.0, 0.2),
        "[A] the surface-dependent bias of a Doppler radar, drawn U(-s, s) per episode",
        "per-episode relative bias bound of the radar"),
    "radar_period_s": SensorParameter(
        "s", 0.05, (0.02, 0.2), "hi", (0.0, 1.0),
        "[A] Doppler radars update at 5-50 Hz", "update period of the radar (0: the "
        "instantaneous speed)"),
    "radar_min_speed_m_s": SensorParameter(
        "m/s", 0.15, (0.1, 0.3), "hi", (0.0, 2.0),
        "[A] a Doppler radar loses the echo's frequency near standstill",
        "below this speed the radar reads 0"),
    "radar_dropout": SensorParameter(
        "1", 0.01, (0.0, 0.05), "hi", (0.0, 0.5),
        "[A] lost echoes (dust, water on the track)", "probability that an update reads 0"),
    "accel_noise_m_s2": SensorParameter(
        "m/s^2", 0.004, (0.0, 0.02), "hi", (0.0, 1.0),
        "[A] a MEMS accelerometer averaged over a control step; sensor_noise x 1 m/s^2",
        "white noise of the deceleration reading"),
    "accel_bias_m_s2": SensorParameter(
        "m/s^2", 0.02, (0.0, 0.05), "hi", (0.0, 0.5),
        "[A] the accelerometer's own offset and its mounting tilt (1 mrad is 0.01 m/s^2), "
        "drawn U(-b, b) per episode; the route map's slope error adds to it through the "
        "gravity compensation (slope_error_permille: 1 per mille is 0.0098 m/s^2)",
        "per-episode bias bound of the deceleration reading"),
    "torque_noise_nm": SensorParameter(
        "N m", 8.0, (0.0, 20.0), "hi", (0.0, 500.0),
        "[A] the drive's current-based torque estimate; sensor_noise x 2000 N m",
        "white noise of the torque feedback"),
    "latency_s": SensorParameter(
        "s", 0.01, (0.0, 0.03), "hi", (0.0, 1.0),
        "[A] sampling, filtering and bus delay of the sensor readings; at most the control "
        "step", "delay of every sensor reading"),
    "slope_error_permille": SensorParameter(
        "per mille", 1.0, (0.0, 3.0), "hi", (0.0, 20.0),
        "[A] engineering assumption: a route map gives each surveyed section's mean "
        "gradient; under the train the gradient differs by a few tenths to a few per mille. "
        "Drawn U(-e, e) per episode, it feeds the slope reading and the accelerometer's "
        "gravity compensation", "per-episode error bound of the route map's slope"),
    "mass_error": SensorParameter(
        "1", 0.02, (0.0, 0.05), "hi", (0.0, 0.5),
        "[A] engineering assumption: the consist entry gives the trailing mass from the cars "
        "and their nominal load (or a weighbridge); loads vary by a few per cent. Drawn "
        "U(-e, e) per episode", "per-episode relative error bound of the consist's mass"),
}
SENSOR_PARAMETER_NAMES = tuple(SENSOR_PARAMETERS)
#: the settings of ideal sensors (the privileged `full` observation's): no error at all
IDEAL: dict[str, float] = {
    "wheel_teeth": 0.0, "radar_period_s": 0.0, "wheel_jitter": 0.0, "wheel_noise_m_s": 0.0, "wheel_diameter_error": 0.0,
    "radar_noise_m_s": 0.0, "radar_bias": 0.0, "radar_bias_spread": 0.0,
    "radar_min_speed_m_s": 0.0, "radar_dropout": 0.0, "accel_noise_m_s2": 0.0,
    "accel_bias_m_s2": 0.0, "torque_noise_nm": 0.0, "latency_s": 0.0,
    "slope_error_permille": 0.0, "mass_error": 0.0}

#: the white-noise settings that the legacy `sensor_noise` (scaled units) sets: name -> the
#: channel scale it multiplies (envs.observation.OBS_SCALE)
NOISE_FROM_SENSOR_NOISE = {"wheel_noise_m_s": 5.0, "radar_noise_m_s": 5.0,
                           "accel_noise_m_s2": 1.0, "torque_noise_nm": 2000.0}
#: each channel's normal white noise (the `noisy` fault multiplies it)
CHANNEL_NOISE = {**{c: "wheel_noise_m_s" for c in SENSOR_CHANNELS[:4]}, "speed": "radar_noise_m_s",
                 "decel": "accel_noise_m_s2", "torque_1": "torque_noise_nm",
                 "torque_2": "torque_noise_nm"}


def parameter_table() -> str:
    """The markdown table of SENSOR_PARAMETERS that docs/parameters.md shows."""
    def num(v: float) -> str:
        return f"{v:g}"

    rows = ["| parameter | unit | default | typical range (stress: the harsh quarter) | accepted | "
            "meaning | source |", "|---|---|---|---|---|---|---|"]
    for name, p in SENSOR_PARAMETERS.items():
        lo, hi = p.typical
        harsh = "either end" if lo < 0.0 < hi else ("high end" if p.harsh == "hi" else "low end")
        rows.append(f"| `{name}` | {p.unit} | {num(p.default)} | {num(lo)} to {num(hi)} "
                    f"({harsh}) | {num(p.valid[0])} to {num(p.valid[1])} | {p.meaning} | "
                    f"{p.source} |")
    return "\n".join(rows) + "\n"


def _number(name: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value!r}")
    return v


def sensor_settings(overrides: Mapping[str, Any] | None = None, *, ideal: bool = False,
                    sensor_noise: float | None = None, speed_sensor_bias: float | None = None,
                    control_step_s: float = 0.1) -> dict[str, float]:
    """The validated sensor settings: the defaults (or, with `ideal`, error-free sensors), the
    legacy `sensor_noise` (scaled units) and `speed_sensor_bias` mapped onto them, then
    `overrides`. ValueError naming an unknown or out-of-range parameter."""
    out = {k: float(p.default) for k, p in SENSOR_PARAMETERS.items()}
    if ideal:
        out.update(IDEAL)
    if sensor_noise is not None:
        for k, scale in NOISE_FROM_SENSOR_NOISE.items():
            out[k] = float(sensor_noise) * scale
    if speed_sensor_bias is not None:
        out["radar_bias"] = float(speed_sensor_bias)
    if overrides is not None:
        if not isinstance(overrides, Mapping):
            raise TypeError(f"sensors must be a dict of sensor parameters, got {overrides!r}")
        for k, v in overrides.items():
            if k not in SENSOR_PARAMETERS:
                raise ValueError(f"unknown sensor parameter {k!r}; known: "
                                 f"{list(SENSOR_PARAMETER_NAMES)}")
            out[k] = v
    for k, p in SENSOR_PARAMETERS.items():
        out[k] = _number(f"sensors[{k!r}]", out[k], *p.valid)
    teeth = out["wheel_teeth"]
    if teeth != round(teeth) or 0 < teeth < 4:
        raise ValueError(f"sensors['wheel_teeth'] must be 0 (ideal) or a whole number >= 4, "
                         f"got {teeth!r}")
    for k in ("latency_s", "wheel_window_s"):
        if out[k] > control_step_s + 1e-12:
            raise ValueError(f"sensors[{k!r}] must be at most the control step "
                             f"{control_step_s:g} s, got {out[k]!r}")
    return out


def is_ideal(settings: Mapping[str, float]) -> bool:
    """Whether `settings` describe error-free sensors (the post-step then reads the truth)."""
    return all(settings[k] == v for k, v in IDEAL.items())




# ---------------------------------------------------------------------------
# faults
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultParameter:
    """One parameter of a sensor fault kind: `default` and `typical` (the range a type test
    sweeps) are numbers, or, for a parameter in the channel's unit, dicts unit -> value or
    range; `valid` is the accepted range (a mode parameter lists its choices)."""

    default: Any
    typical: Any
    valid: Any
    meaning: str


_ALL_UNITS = ("m/s", "m/s^2", "N m")


def _per_unit(*values: Any) -> dict[str, Any]:
    return dict(zip(_ALL_UNITS, values))


#: each sensor fault kind's parameters (docs/parameters.md shows :func:`fault_table`)
FAULT_PARAMETERS: dict[str, dict[str, FaultParameter]] = {
    "dead": {}, "stuck": {},
    "drift": {"rate": FaultParameter(
        _per_unit(0.3, 0.2, 200.0), _per_unit((0.01, 0.5), (0.005, 0.2), (20.0, 500.0)),
        (-1e4, 1e4),
        "growing offset per second, in the channel's unit (+ reads high; the typical range "
        "is its size, either sign)")},
    "intermittent": {
        "mode": FaultParameter("spikes", None, INTERMITTENT_MODES,
                               "what a hit sample reads"),
        "rate": FaultParameter(0.2, (0.05, 0.5), (0.0, 1.0),
                               "probability that a sample is hit"),
        "magnitude": FaultParameter(_per_unit(1.0, 1.0, 400.0),
                                    _per_unit((0.3, 3.0), (0.3, 3.0), (100.0, 1000.0)),
                                    (0.0, 1e5),
                                    "size of a spike, in the channel's unit")},
    "noisy": {"factor": FaultParameter(10.0, (3.0, 30.0), (1.0, 1e4),
                                       "the added noise over the channel's normal white "
                                       "noise (at least its default's)")},
    "scale": {"factor": FaultParameter(1.1, (0.85, 1.15), (0.5, 2.0),
                                       "the reading's gain (a wrong wheel diameter "
                                       "entered, a misaligned radar)")},
}
#: what each kind does to the reading
FAULT_EFFECTS: dict[str, str] = {
    "dead": "0", "stuck": "frozen at the last reading before the start",
    "drift": "+ `rate` x (t - start)",
    "intermittent": "each sample with probability `rate`: + or - `magnitude` "
                    "(`mode=\"spikes\"`) or 0 (`mode=\"dropouts\"`)",
    "noisy": "+ white noise of `factor` x the channel's white noise",
    "scale": "x `factor`",
}


def kind_channels(kind: str) -> tuple[str, ...]:
    """The channels a sensor fault of `kind` can act on."""
    return SPEED_CHANNELS if kind == "scale" else SENSOR_CHANNELS


def _fmt(v: Any) -> str:
    if isinstance(v, dict):
        return ", ".join(f"{_fmt(x)} {u}" for u, x in v.items())
    if isinstance(v, tuple) and len(v) == 2 and not isinstance(v[0], str):
        return f"{v[0]:g} to {v[1]:g}"
    if isinstance(v, tuple):
        return " or ".join(v)
    return f"{v:g}" if isinstance(v, float) else str(v)


def fault_table() -> str:
    """The markdown tables of the sensor fault kinds (FAULT_PARAMETERS) and the channel
    groups (CHANNEL_GROUPS) that docs/parameters.md shows."""
    rows = ["| kind | reading | channels | parameters |", "|---|---|---|---|"]
    for kind, params in FAULT_PARAMETERS.items():
        chans = "the speeds" if kind_channels(kind) == SPEED_CHANNELS else "all"
        ps = "; ".join(f"`{n}`, {p.meaning}: default {_fmt(p.default)}"
                       + (f", typical {_fmt(p.typical)}" if p.typical is not None else "")
                       + f", accepted {_fmt(p.valid)}" for n, p in params.items()) or "-"
        rows.append(f"| `{kind}` | {FAULT_EFFECTS[kind]} | {chans} | {ps} |")
    rows += ["", "| group | channels |", "|---|---|"]
    rows += [f"| `{g}` | {', '.join(f'`{c}`' for c in cs)} |" for g, cs in CHANNEL_GROUPS.items()]
    return "\n".join(rows) + "\n"


@dataclass(frozen=True)
class SensorFault:
    """One sensor fault: `channel` (a channel of SENSOR_CHANNELS, a group name of
    CHANNEL_GROUPS or a tuple of channels) fails in the way of `kind` from `start_s` seconds
    into the episode on, with the kind's `params` (FAULT_PARAMETERS)."""

    channel: str | tuple[str, ...]
    kind: str
    start_s: float = 0.0
    params: Mapping[str, Any] = field(default_factory=dict)

    @property
    def channels(self) -> tuple[str, ...]:
        """The channels the fault acts on."""
        return group_channels(self.channel)

    def as_dict(self) -> dict[str, Any]:
        """The ground truth that ``info["sensor_faults"]`` reports; a fault on a group also
        lists its `channels`."""
        out: dict[str, Any] = {"channel": self.channel if isinstance(self.channel, str)
                               else list(self.channel), "kind": self.kind,
                               "start_s": self.start_s, **dict(self.params)}
        if not isinstance(self.channel, str) or self.channel in CHANNEL_GROUPS:
            out["channels"] = list(self.channels)
        return out


def group_channels(channel: str | Sequence[str]) -> tuple[str, ...]:
    """The channels of a channel, a group name or a list of channels."""
    if isinstance(channel, str):
        return CHANNEL_GROUPS.get(channel, (channel,))
    return tuple(channel)


def _fault_default(kind: str, name: str, channel: str) -> Any:
    value = FAULT_PARAMETERS[kind][name].default
    return value[CHANNEL_UNITS[channel]] if isinstance(value, dict) else value


def _fault_channel(channel: Any, kind: str, channels: Sequence[str]) -> str | tuple[str, ...]:
    """A validated channel spec: a channel, a group name or a list of distinct channels."""
    if isinstance(channel, (list, tuple)):
        if not channel or len(set(channel)) != len(channel) or \
                not all(isinstance(c, str) for c in channel):
            raise ValueError(f"a sensor fault channel list must name distinct channels, "
                             f"got {channel!r}")
        spec: str | tuple[str, ...] = tuple(channel)
    elif isinstance(channel, str) and (channel in SENSOR_CHANNELS or channel in CHANNEL_GROUPS):
        spec = channel
    else:
        raise ValueError(f"unknown sensor fault channel {channel!r}; known: "
                         f"{list(SENSOR_CHANNELS)} and the groups {list(CHANNEL_GROUPS)}")
    for c in group_channels(spec):
        if c not in SENSOR_CHANNELS:
            raise ValueError(f"unknown sensor fault channel {c!r} in {channel!r}; known: "
                             f"{list(SENSOR_CHANNELS)}")
        if c not in channels:
            raise ValueError(f"sensor fault channel {c!r} is not in this observation "
                             f"(it has {[x for x in SENSOR_CHANNELS if x in channels]})")
        if c not in kind_channels(kind):
            raise ValueError(f"a {kind!r} fault acts on {list(kind_channels(kind))} only, "
                             f"not on channel {c!r}")
    return spec


def make_fault(spec: Mapping[str, Any] | SensorFault,
               channels: Sequence[str] = SENSOR_CHANNELS) -> SensorFault:
    """A validated fault from a dict ``{"channel", "kind", "start_s", <kind's params>}``
    (``channel``: a channel, a group name of CHANNEL_GROUPS or a list of channels; a
    ``channels`` entry, as ``as_dict`` writes for a group, must match it); ValueError naming
    an unknown channel or kind, a negative start or a bad parameter. `channels`: the
    channels the observation has. A parameter in the channel's unit given as one number
    applies to each channel of a group in that channel's unit; a dict channel -> value
    gives each its own (a group of mixed units takes each unit's default so)."""
    if isinstance(spec, SensorFault):
        spec = spec.as_dict()
    if not isinstance(spec, Mapping):
        raise TypeError(f"a sensor fault must be a dict, got {spec!r}")
    spec = dict(spec)
    channel = spec.pop("channel", None)
    kind = spec.pop("kind", None)
    listed = spec.pop("channels", None)
    if kind not in FAULT_KINDS:
        raise ValueError(f"unknown sensor fault kind {kind!r}; known: {list(FAULT_KINDS)}")
    channel = _fault_channel(channel, kind, channels)
    if listed is not None and tuple(listed) != group_channels(channel):
        raise ValueError(f"sensor fault channels {listed!r} do not match channel {channel!r}")
    start = _number("sensor fault start_s", spec.pop("start_s", 0.0), 0.0, math.inf)
    params: dict[str, Any] = {}
    known = FAULT_PARAMETERS[kind]
    for name in spec:
        if name not in known:
            raise ValueError(f"unknown parameter {name!r} of a {kind!r} fault; known: "
                             f"{sorted(known) or 'none'}")
    chans = group_channels(channel)
    mixed = len({CHANNEL_UNITS[c] for c in chans}) > 1
    for name, p in known.items():
        value = spec.get(name)
        if name == "mode":
            value = p.default if value is None else value
            if value not in INTERMITTENT_MODES:
                raise ValueError(f"intermittent fault mode must be one of "
                                 f"{list(INTERMITTENT_MODES)}, got {value!r}")
        elif isinstance(value, Mapping):  # per channel of a group
            if set(value) != set(chans):
                raise ValueError(f"{kind} fault {name} given per channel must name the "
                                 f"channels {list(chans)}, got {value!r}")
            value = {c: _number(f"{kind} fault {name}[{c!r}]", value[c], *p.valid)
                     for c in chans}
        elif value is not None:
            value = _number(f"{kind} fault {name}", value, *p.valid)
        elif isinstance(p.default, dict) and mixed:  # each channel its unit's default
            value = {c: _fault_default(kind, name, c) for c in chans}
        else:
            value = _fault_default(kind, name, chans[0])
        params[name] = value
    return SensorFault(channel, kind, start, params)


def make_faults(specs: Sequence[Any] | None, channels: Sequence[str] = SENSOR_CHANNELS
                ) -> tuple[SensorFault, ...]:
    """Validated faults from a list of dicts (None or [] : no fault); at most MAX_FAULTS,
    on at most MAX_FAULT_ROWS channels in all."""
    if specs is None:
        return ()
    if isinstance(specs, (Mapping, str)) or not isinstance(specs, Sequence):
        raise TypeError(f"sensor_faults must be a list of fault dicts, got {specs!r}")
    if len(specs) > MAX_FAULTS:
        raise ValueError(f"at most {MAX_FAULTS} sensor faults, got {len(specs)}")
    out = tuple(make_fault(s, channels) for s in specs)
    rows = sum(len(f.channels) for f in out)
    if rows > MAX_FAULT_ROWS:
        raise ValueError(f"sensor faults on at most {MAX_FAULT_ROWS} channels in all, got "
                         f"{rows}: {specs!r}")
    return out


#: the kinds of the default random draw: the sensor faults of a reading that fails outright
#: or wanders; `scale`, the actuator kinds (envs.physics.actuators) and the channel groups are
#: drawn where asked for (``kinds``: a list, or "all"; ``channels``)
DEFAULT_RANDOM_KINDS: tuple[str, ...] = ("dead", "stuck", "drift", "intermittent", "noisy")
ALL_KINDS: tuple[str, ...] = FAULT_KINDS + ACTUATOR_KIND_NAMES
#: a random fault draw (the training randomization): keys and their defaults
FAULT_RANDOMIZATION_DEFAULTS: dict[str, Any] = {
    "probability": 1.0,  # share of episodes with one fault
    "kinds": list(DEFAULT_RANDOM_KINDS),  # a list of sensor and actuator kinds, or "all"
    "channels": None,  # None: every sensor channel of the observation; may name groups
    "targets": None,  # None: every actuator target (envs.physics.actuators.ACTUATOR_TARGETS)
    "start_s": (0.0, 5.0),  # uniform start time, s
    "levels": "default",  # "default": each kind's default size; "typical": over its range
}


def fault_randomization(spec: Mapping[str, Any] | None, channels: Sequence[str]
                        ) -> dict[str, Any] | None:
    """A validated random-fault spec over FAULT_RANDOMIZATION_DEFAULTS (None: off)."""
    if spec is None:
        return None
    if not isinstance(spec, Mapping):
        raise TypeError(f"fault_randomization must be a dict, got {spec!r}")
    bad = set(spec) - set(FAULT_RANDOMIZATION_DEFAULTS)
    if bad:
        raise ValueError(f"unknown fault_randomization key(s) {sorted(bad)}; known: "
                         f"{sorted(FAULT_RANDOMIZATION_DEFAULTS)}")
    out = {**FAULT_RANDOMIZATION_DEFAULTS, **spec}
    out["probability"] = _number("fault_randomization probability", out["probability"], 0.0, 1.0)
    kinds = list(ALL_KINDS) if out["kinds"] == "all" else list(out["kinds"])
    for k in kinds:
        if k not in ALL_KINDS:
            raise ValueError(f"unknown fault kind {k!r} in fault_randomization kinds; known: "
                             f"{list(ALL_KINDS)} or 'all'")
    if not kinds:
        raise ValueError("fault_randomization kinds is empty")
    chans = [c for c in SENSOR_CHANNELS if c in channels] if out["channels"] is None \
        else list(out["channels"])
    for c in chans:  # names it if unknown or absent
        _fault_channel(list(c) if isinstance(c, (list, tuple)) else c, "dead", channels)
    targets = list(ACTUATOR_TARGETS) if out["targets"] is None else list(out["targets"])
    for tg in targets:
        if tg not in ACTUATOR_TARGETS:
            raise ValueError(f"unknown fault_randomization target {tg!r}; known: "
                             f"{list(ACTUATOR_TARGETS)}")
    for k in kinds:
        if k in FAULT_KINDS and not _applicable(k, chans):
            raise ValueError(f"fault_randomization has no channel a {k!r} fault acts on "
                             f"(channels {chans})")
        if k in ACTUATOR_FAULT_KINDS and not [t for t in targets if t in targets_of(k)]:
            raise ValueError(f"fault_randomization has no target a {k!r} fault acts on "
                             f"(targets {targets})")
    if out["levels"] not in ("default", "typical"):
        raise ValueError(f"fault_randomization levels must be 'default' or 'typical', "
                         f"got {out['levels']!r}")
    lo, hi = out["start_s"]
    lo = _number("fault_randomization start_s", lo, 0.0, math.inf)
    hi = _number("fault_randomization start_s", hi, lo, math.inf)
    return {"probability": out["probability"], "kinds": kinds, "channels": chans,
            "targets": targets, "start_s": (lo, hi), "levels": out["levels"]}


def _applicable(kind: str, chans: Sequence[Any]) -> list[Any]:
    """The entries of `chans` (channels, groups or lists) that a `kind` fault can act on."""
    ok = kind_channels(kind)
    return [c for c in chans if all(x in ok for x in group_channels(c))]


def _draw_level(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A size in the typical range [lo, hi]: log-uniform where it spans ten times or more."""
    if lo > 0.0 and hi >= 10.0 * lo:
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


def draw_fault(rng: np.random.Generator, spec: Mapping[str, Any], channels: Sequence[str]
               ) -> SensorFault | ActuatorFault | None:
    """One random fault of a validated `fault_randomization` spec (None: this episode has
    none): a kind uniformly, a channel (or group) it acts on or a target uniformly, a uniform
    start, then its parameters. Levels "default": the kind's default size with a random sign
    (drift, scale: 1 +- (default - 1)) or mode (intermittent); "typical": each numeric
    parameter drawn over its typical range (log-uniform where it spans ten times or more), a
    drift with a random sign. With the default kinds and levels the draws are those of the
    five kinds alone (the same generator calls)."""
    if rng.random() >= spec["probability"]:
        return None
    kind = spec["kinds"][int(rng.integers(len(spec["kinds"])))]
    typical = spec.get("levels", "default") == "typical"
    if kind in ACTUATOR_FAULT_KINDS:
        targets = [t for t in spec["targets"] if t in targets_of(kind)]
        target = targets[int(rng.integers(len(targets)))]
        start = float(rng.uniform(*spec["start_s"]))
        params = {n: (_draw_level(rng, *p.typical) if typical else p.default)
                  for n, p in ACTUATOR_FAULT_KINDS[kind].params.items()}
        return make_actuator_fault({"target": target, "kind": kind, "start_s": start, **params})
    chans = _applicable(kind, spec["channels"])
    channel = chans[int(rng.integers(len(chans)))]
    first = group_channels(channel)[0]
    unit = CHANNEL_UNITS[first]
    start = float(rng.uniform(*spec["start_s"]))
    params: dict[str, Any] = {}
    if kind == "drift":
        sign = 1.0 if rng.random() < 0.5 else -1.0
        p = FAULT_PARAMETERS["drift"]["rate"]
        params["rate"] = sign * (_draw_level(rng, *p.typical[unit]) if typical
                                 else p.default[unit])
    elif kind == "intermittent":
        params["mode"] = INTERMITTENT_MODES[int(rng.integers(2))]
        if typical:
            ps = FAULT_PARAMETERS["intermittent"]
            params["rate"] = _draw_level(rng, *ps["rate"].typical)
            params["magnitude"] = _draw_level(rng, *ps["magnitude"].typical[unit])
    elif kind == "noisy" and typical:
        params["factor"] = _draw_level(rng, *FAULT_PARAMETERS["noisy"]["factor"].typical)
    elif kind == "scale":
        p = FAULT_PARAMETERS["scale"]["factor"]
        if typical:
            params["factor"] = _draw_level(rng, *p.typical)
        else:
            params["factor"] = 1.0 + (p.default - 1.0) * (1.0 if rng.random() < 0.5 else -1.0)
    ch = list(channel) if isinstance(channel, (list, tuple)) else channel
    return make_fault({"channel": ch, "kind": kind, "start_s": start, **params}, channels)


# ---------------------------------------------------------------------------
# the per-train records the compiled post-step reads
# ---------------------------------------------------------------------------
# The layout of the settings, the state, a fault row and the random deviates is named here
# and nowhere else: each is a record (a structured dtype of float64 fields), and the compiled
# code reads its fields by name. envs.core keeps them as float64 rows (one block per train,
# NSET, NSTATE, (MAX_FAULT_ROWS, FSTRIDE) and N_RANDOM wide), and :func:`sense` views each row
# as its record. Every field is float64 (so a flag, an index or a kind code is a float), the
# rows being plain float arrays.


@dataclass(frozen=True)
class LayoutField:
    """One field of a per-train record: its name, shape (() for a number), unit and meaning."""

    name: str
    shape: tuple[int, ...]
    unit: str
    meaning: str

    @property
    def size(self) -> int:
        """The float64 slots it takes."""
        return int(np.prod(self.shape, dtype=np.int64))


def record_dtype(fields: Sequence[LayoutField]) -> np.dtype:
    """The packed structured dtype of `fields`, in order, each float64 (of its shape)."""
    return np.dtype([(f.name, np.float64, f.shape) for f in fields])


#: one train's sensor settings with the episode's draws (written by :func:`pack_settings`)
SETTINGS_FIELDS: tuple[LayoutField, ...] = (
    LayoutField("scale", (4,), "1", "each wheel's reading gain: 1 + its axle's diameter error "
                "(wheel_diameter_error, drawn per episode)"),
    LayoutField("pitch", (), "m", "the tooth pitch on the tread, 2 pi r / wheel_teeth (0: an "
                "ideal encoder)"),
    LayoutField("window", (), "s", "the M/T window (wheel_window_s)"),
    LayoutField("timer", (), "s", "the time-stamp resolution of a tooth edge (wheel_timer_s)"),
    LayoutField("jitter", (), "1", "relative std of a wheel-speed reading (wheel_jitter)"),
    LayoutField("wheel_noise", (), "m/s", "white noise of a wheel-speed reading "
                "(wheel_noise_m_s)"),
    LayoutField("radar_gain", (), "1", "the radar's gain: 1 + radar_bias + the episode's "
                "draw of radar_bias_spread"),
    LayoutField("radar_noise", (), "m/s", "white noise of the ground-speed reading "
                "(radar_noise_m_s)"),
    LayoutField("radar_period", (), "s", "the radar's update period (radar_period_s; 0: the "
                "instantaneous speed)"),
    LayoutField("radar_phase", (), "s", "the time of a radar update, in [0, radar_period) "
                "(drawn per episode)"),
    LayoutField("radar_min", (), "m/s", "below this speed the radar reads 0 "
                "(radar_min_speed_m_s)"),
    LayoutField("radar_dropout", (), "1", "probability that a radar update reads 0 "
                "(radar_dropout)"),
    LayoutField("accel_noise", (), "m/s^2", "white noise of the deceleration reading "
                "(accel_noise_m_s2)"),
    LayoutField("accel_bias", (), "m/s^2", "the accelerometer's bias (drawn per episode "
                "within accel_bias_m_s2) less g slope_error / 1000 (the gravity compensation "
                "with the route map's slope)"),
    LayoutField("torque_noise", (), "N m", "white noise of the torque feedback "
                "(torque_noise_nm)"),
    LayoutField("latency", (), "s", "the delay of every reading (latency_s)"),
    LayoutField("on", (), "0/1", "1: the sensor model acts; 0: ideal sensors read the truth"),
    LayoutField("slope_error", (), "per mille", "the route map's slope error (drawn per "
                "episode within slope_error_permille)"),
    LayoutField("mass_gain", (), "1", "the consist entry's gain: 1 + the mass error (drawn "
                "per episode within mass_error)"),
)
#: one train's sensor state, carried from one reading to the next (updated by :func:`sense`)
STATE_FIELDS: tuple[LayoutField, ...] = (
    LayoutField("edge", (4,), "1", "each wheel's last tooth edge at or before the M/T "
                "window's end: its index (the path over the pitch, floored)"),
    LayoutField("edge_time", (4,), "s", "the time stamp of that edge"),
    LayoutField("mt", (4,), "m/s", "each wheel's last M/T speed"),
    LayoutField("path", (4,), "m", "each wheel's path r phi at the last sample"),
    LayoutField("wheel_speed", (4,), "m/s", "each wheel's circumferential speed at the last "
                "sample"),
    LayoutField("radar_time", (), "s", "the time of the radar's last update"),
    LayoutField("radar_read", (), "m/s", "the radar's reading since its last update"),
    LayoutField("v", (), "m/s", "the body speed at the last sample"),
    LayoutField("decel", (), "m/s^2", "the true mean deceleration at the last sample"),
    LayoutField("torque", (2,), "N m", "the true torques on the wheels at the last sample"),
    LayoutField("out", (NSC,), "channel unit", "each channel's last reading, faults included "
                "(SENSOR_CHANNELS order)"),
    LayoutField("odo", (), "m", "the odometer's distance"),
    LayoutField("odo_speed", (), "m/s", "the speed the odometer integrated last"),
)
#: one faulted channel of a train (written by :func:`pack_faults`, MAX_FAULT_ROWS rows per
#: train); what `level` and `spike` hold for each kind: :data:`FAULT_ROW_PARAMETERS`
FAULT_FIELDS: tuple[LayoutField, ...] = (
    LayoutField("channel", (), "index", "the channel (an index of SENSOR_CHANNELS; -1: an "
                "unused row)"),
    LayoutField("kind", (), "index", "the fault kind (an index of FAULT_KINDS)"),
    LayoutField("start", (), "s", "the fault's start time"),
    LayoutField("level", (), "kind's", "drift: the rate (channel unit per s); intermittent: "
                "the probability that a sample is hit; noisy: the added noise's std (channel "
                "unit); scale: the gain; dead, stuck: 0"),
    LayoutField("spike", (), "channel unit", "intermittent: the spikes' size, -1 for "
                "dropouts; else 0"),
    LayoutField("held", (), "channel unit", "the last reading before the start (what a "
                "stuck channel reads)"),
    LayoutField("on", (), "0/1", "1: the fault has begun"),
    LayoutField("source", (), "index", "the fault (an index of the train's fault list) the "
                "row belongs to: a group's rows share its random deviates"),
)
#: the standard normal deviates of one train and control step (drawn by envs.core)
DEVIATE_FIELDS: tuple[LayoutField, ...] = (
    LayoutField("jitter", (4,), "1", "each wheel's jitter"),
    LayoutField("wheel_noise", (4,), "1", "each wheel's white noise"),
    LayoutField("radar_noise", (), "1", "the radar's white noise"),
    LayoutField("radar_dropout", (), "1", "the radar's dropout (its normal CDF against "
                "radar_dropout)"),
    LayoutField("accel_noise", (), "1", "the accelerometer's white noise"),
    LayoutField("torque_noise", (2,), "1", "each torque feedback's white noise"),
    LayoutField("fault", (MAX_FAULTS, 2), "1", "per fault (`source`): its hit draw (the "
                "normal CDF against an intermittent `level`) and its sign or noise deviate"),
)
SETTINGS_DTYPE = record_dtype(SETTINGS_FIELDS)
STATE_DTYPE = record_dtype(STATE_FIELDS)
FAULT_DTYPE = record_dtype(FAULT_FIELDS)
DEVIATES_DTYPE = record_dtype(DEVIATE_FIELDS)
#: each fault kind's parameters (FAULT_PARAMETERS) and the fault-row field that holds them
FAULT_ROW_PARAMETERS: dict[str, dict[str, str]] = {
    "dead": {}, "stuck": {}, "drift": {"rate": "level"},
    "intermittent": {"rate": "level", "magnitude": "spike", "mode": "spike"},
    "noisy": {"factor": "level"}, "scale": {"factor": "level"},
}

#: the float64 slots of a row of each record (the widths of envs.core's arrays)
NSET = SETTINGS_DTYPE.itemsize // 8
NSTATE = STATE_DTYPE.itemsize // 8
FSTRIDE = FAULT_DTYPE.itemsize // 8
#: normal deviates per train and control step
N_RANDOM = DEVIATES_DTYPE.itemsize // 8


def slot(dtype: np.dtype, name: str) -> int:
    """The float64 slot where field `name` of a record `dtype` begins in its float row."""
    if name not in (dtype.names or ()):
        raise KeyError(f"no field {name!r} in this layout; fields: {list(dtype.names or ())}")
    return dtype.fields[name][1] // 8


# the slots that envs.core reads from the float rows directly
S_SLOPE, S_MGAIN = slot(SETTINGS_DTYPE, "slope_error"), slot(SETTINGS_DTYPE, "mass_gain")
T_ODO, T_ODOV = slot(STATE_DTYPE, "odo"), slot(STATE_DTYPE, "odo_speed")
F_CH, F_ON, F_SRC = (slot(FAULT_DTYPE, "channel"), slot(FAULT_DTYPE, "on"),
                     slot(FAULT_DTYPE, "source"))
# the fault kinds' codes (FAULT_KINDS) and the channels the compiled code reads by name
K_DEAD, K_STUCK, K_DRIFT, K_INTERMITTENT, K_NOISY, K_SCALE = (
    FK["dead"], FK["stuck"], FK["drift"], FK["intermittent"], FK["noisy"], FK["scale"])
SC_RADAR, SC_ACCEL, SC_TORQUE = SC["speed"], SC["decel"], SC["torque_1"]


def as_records(rows: np.ndarray, dtype: np.dtype, what: str = "rows") -> np.ndarray:
    """`rows` (float64, C-contiguous, the last axis one record's slots wide) viewed as records
    of `dtype` (the last axis dropped): writing a field writes `rows`. ValueError naming the
    width or dtype that does not fit."""
    width = dtype.itemsize // 8
    if not isinstance(rows, np.ndarray) or rows.dtype != np.float64:
        raise ValueError(f"{what} must be a float64 array, got "
                         f"{getattr(rows, 'dtype', type(rows).__name__)}")
    if rows.ndim == 0 or rows.shape[-1] != width:
        raise ValueError(f"{what} must be {width} float64 slots wide (the last axis), got "
                         f"shape {rows.shape}")
    if not rows.flags.c_contiguous:
        raise ValueError(f"{what} must be C-contiguous")
    return rows.view(dtype)[..., 0]


def _fault_rows(out: np.ndarray) -> np.ndarray:
    if out.ndim != 2 or out.shape[0] != MAX_FAULT_ROWS:
        raise ValueError(f"a train's sensor fault rows must be ({MAX_FAULT_ROWS}, {FSTRIDE}), "
                         f"got shape {out.shape}")
    return as_records(out, FAULT_DTYPE, "a train's sensor fault rows")


def pack_settings(settings: Mapping[str, float], rng: np.random.Generator | None,
                  wheel_radius_m: float, out: np.ndarray) -> None:
    """Write one episode's settings record (SETTINGS_FIELDS) into the float row `out` (NSET):
    the settings and the episode's draws from `rng` (the axles' diameter errors, the radar's
    bias and update phase, the accelerometer's bias, the route map's slope error, the
    consist's mass error). `rng` None: no draw (zero errors, phase 0)."""
    if out.ndim != 1:
        raise ValueError(f"a train's sensor settings row must be 1-D ({NSET}), got shape "
                         f"{out.shape}")
    rec = as_records(out, SETTINGS_DTYPE, "a train's sensor settings row")

    def u(bound: float) -> float:
        return 0.0 if rng is None or bound == 0.0 else float(rng.uniform(-bound, bound))

    e1, e2 = u(settings["wheel_diameter_error"]), u(settings["wheel_diameter_error"])
    rec["scale"] = (1.0 + e1, 1.0 + e1, 1.0 + e2, 1.0 + e2)
    teeth = settings["wheel_teeth"]
    rec["pitch"] = 2.0 * math.pi * wheel_radius_m / teeth if teeth > 0 else 0.0
    rec["window"] = settings["wheel_window_s"]
    rec["timer"] = settings["wheel_timer_s"]
    rec["jitter"] = settings["wheel_jitter"]
    rec["wheel_noise"] = settings["wheel_noise_m_s"]
    rec["radar_gain"] = 1.0 + settings["radar_bias"] + u(settings["radar_bias_spread"])
    rec["radar_noise"] = settings["radar_noise_m_s"]
    rec["radar_period"] = settings["radar_period_s"]
    rec["radar_phase"] = (0.0 if rng is None
                          else float(rng.uniform(0.0, settings["radar_period_s"])))
    rec["radar_min"] = settings["radar_min_speed_m_s"]
    rec["radar_dropout"] = settings["radar_dropout"]
    rec["accel_noise"] = settings["accel_noise_m_s2"]
    accel_bias = u(settings["accel_bias_m_s2"])
    rec["torque_noise"] = settings["torque_noise_nm"]
    rec["latency"] = settings["latency_s"]
    rec["on"] = 0.0 if is_ideal(settings) else 1.0
    # the route map's slope error e (per mille) reads in the slope and, through the gravity
    # compensation, as -g e / 1000 in the deceleration
    slope_error = u(settings["slope_error_permille"])
    rec["slope_error"] = slope_error
    rec["accel_bias"] = accel_bias - G0 * slope_error / 1000.0
    rec["mass_gain"] = 1.0 + u(settings["mass_error"])


def _of_channel(value: Any, channel: str) -> float:
    """A fault parameter's value on `channel` (given per channel of a group, or one number)."""
    return value[channel] if isinstance(value, Mapping) else value


def pack_faults(faults: Sequence[SensorFault], settings: Mapping[str, float],
                out: np.ndarray) -> None:
    """Write the faults of one train into its (MAX_FAULT_ROWS, FSTRIDE) float rows, one
    fault record (FAULT_FIELDS) per faulted channel; unused rows get channel -1. The noisy
    fault's std is its factor times the channel's normal noise (at least the default's).
    ValueError if the rows do not fit them."""
    rows = _fault_rows(out)
    need = sum(len(f.channels) for f in faults)
    if need > MAX_FAULT_ROWS:
        raise ValueError(f"sensor faults on at most {MAX_FAULT_ROWS} channels in all, got "
                         f"{need}")
    out[:] = 0.0
    rows["channel"] = -1.0
    r = 0
    for j, f in enumerate(faults):
        p = f.params
        for c in f.channels:
            row = rows[r]
            r += 1
            row["channel"], row["kind"], row["start"], row["source"] = (
                SC[c], FK[f.kind], f.start_s, j)
            if f.kind == "drift":
                row["level"] = _of_channel(p["rate"], c)
            elif f.kind == "intermittent":
                row["level"] = p["rate"]
                row["spike"] = (_of_channel(p["magnitude"], c) if p["mode"] == "spikes"
                                else -1.0)
            elif f.kind == "noisy":
                key = CHANNEL_NOISE[c]
                row["level"] = p["factor"] * max(settings[key], SENSOR_PARAMETERS[key].default)
            elif f.kind == "scale":
                row["level"] = p["factor"]


@nb.njit(cache=True, inline="always")
def _uniform(z: float) -> float:
    """A U(0, 1) deviate from a standard normal one (its normal CDF)."""
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


@nb.njit(cache=True)
def _path_at(tau: float, s0: float, s1: float, w0: float, w1: float, h: float) -> float:
    """The wheel's path at the share `tau` of a control step of `h` s: a cubic Hermite through
    both samples' paths and speeds on [0, 1], before the step (tau < 0) the line of the last
    sample's speed."""
    if tau < 0.0:
        return s0 + w0 * tau * h
    t2 = tau * tau
    t3 = t2 * tau
    return ((2 * t3 - 3 * t2 + 1) * s0 + (t3 - 2 * t2 + tau) * h * w0
            + (-2 * t3 + 3 * t2) * s1 + (t3 - t2) * h * w1)


@nb.njit(cache=True)
def _rate_at(tau: float, s0: float, s1: float, w0: float, w1: float, h: float) -> float:
    """d path / d tau of :func:`_path_at` (m per step share)."""
    if tau < 0.0:
        return w0 * h
    t2 = tau * tau
    return ((6 * t2 - 6 * tau) * (s0 - s1) + (3 * t2 - 4 * tau + 1) * h * w0
            + (3 * t2 - 2 * tau) * h * w1)


@nb.njit(cache=True)
def _edge_time(target: float, lo: float, hi: float, s0: float, s1: float, w0: float,
               w1: float, h: float) -> float:
    """The share of the step in [lo, hi] where the path reaches `target`: Newton's method kept
    inside the bracket (a step that leaves it bisects), to 1e-10 of the step (1e-11 s of a
    0.1 s step, far below the edge timer's resolution)."""
    x = 0.5 * (lo + hi)
    for _ in range(60):
        f = _path_at(x, s0, s1, w0, w1, h) - target
        if f < 0.0:
            lo = x
        else:
            hi = x
        d = _rate_at(x, s0, s1, w0, w1, h)
        xn = x - f / d if d > 0.0 else 0.5 * (lo + hi)
        if not lo < xn < hi:
            xn = 0.5 * (lo + hi)
        if abs(xn - x) < 1e-10 or hi - lo < 1e-10:
            return xn
        x = xn
    return x


@nb.njit(cache=True)
def _mt_speed(k: int, t1: float, h: float, s1: float, w1: float, S: Any, ST: Any) -> float:
    """Wheel k's M/T speed, its window ending `latency` before `t1`, from its path `s1` and
    speed `w1` now and the last sample's (in the state record ST), the control step just
    taken being `h` s, the settings record `S`; updates ST's record of the last edge at or
    before the window's end."""
    p = S.pitch
    s0, w0 = ST.path[k], ST.wheel_speed[k]
    e_b, t_b = ST.edge[k], ST.edge_time[k]
    t0 = t1 - h
    timer = S.timer
    tau_e = 1.0 - S.latency / h  # the window's end (>= 0: the latency is at most a step)
    tau_a = max(tau_e - S.window / h, -S.latency / h)  # its start, after the last end
    # the last edge at or before the window's start: found now, or the one on record
    s_a = _path_at(tau_a, s0, s1, w0, w1, h)
    e_a, t_a = e_b, t_b
    if math.floor(s_a / p) > e_b:
        e_a = math.floor(s_a / p)
        t_a = t0 + h * _edge_time(e_a * p, -S.latency / h, tau_a, s0, s1, w0, w1, h)
        t_a = math.floor(t_a / timer) * timer
    t_end = t0 + h * tau_e
    e1 = math.floor(_path_at(tau_e, s0, s1, w0, w1, h) / p)
    if e1 > e_a:  # edges in the window: teeth counted over the time between the edges
        t_e = t0 + h * _edge_time(e1 * p, tau_a, tau_e, s0, s1, w0, w1, h)
        t_e = math.floor(t_e / timer) * timer
        if t_e <= t_a:
            t_e = t_a + timer
        v = (e1 - e_a) * p / (t_e - t_a)
        ST.edge[k], ST.edge_time[k] = e1, t_e
    else:  # no edge since the window's start: at most one pitch over the time since the last
        v = min(ST.mt[k], p / max(t_end - t_a, timer))
        ST.edge[k], ST.edge_time[k] = e_a, t_a
    ST.mt[k] = v
    return v


@nb.njit(cache=True)
def sense(t1: float, h: float, v: float, decel: float, paths: np.ndarray,
          wspeeds: np.ndarray, torques: np.ndarray, settings: np.ndarray, state: np.ndarray,
          fault_rows: np.ndarray, deviates: np.ndarray, reset: bool, out: np.ndarray) -> None:
    """The sensor readings (NSC, physical units, SENSOR_CHANNELS order) of one train at time
    `t1`, the control step just taken being `h` s: body speed `v`, mean deceleration `decel`,
    the wheels' paths r phi (m) and circumferential speeds (m/s), the torques on the wheels.
    The float rows of the train's records: `settings` (NSET, SETTINGS_FIELDS), `state`
    (NSTATE, STATE_FIELDS: updated, the odometer's distance in `odo`), `fault_rows`
    (MAX_FAULT_ROWS x FSTRIDE, FAULT_FIELDS: their stuck values and activity updated) and
    `deviates` (N_RANDOM standard normal deviates, DEVIATE_FIELDS); ValueError if one is not
    as wide. `reset`: the first reading of an episode (the sensors start settled on the true
    speeds, the odometer at 0). Every sensor reads what was `latency_s` ago: the wheels' M/T
    window ends then, the radar's update must be that old, the accelerometer and the torque
    feedback read the signal then."""
    if settings.shape[0] != NSET:
        raise ValueError("sense: the settings row must be NSET float64 slots wide")
    if state.shape[0] != NSTATE:
        raise ValueError("sense: the state row must be NSTATE float64 slots wide")
    if fault_rows.shape[0] != MAX_FAULT_ROWS or fault_rows.shape[1] != FSTRIDE:
        raise ValueError("sense: the fault rows must be (MAX_FAULT_ROWS, FSTRIDE)")
    if deviates.shape[0] != N_RANDOM:
        raise ValueError("sense: the deviates must be N_RANDOM wide")
    if out.shape[0] != NSC:
        raise ValueError("sense: the readings must be NSC wide")
    S = settings.view(SETTINGS_DTYPE)[0]
    ST = state.view(STATE_DTYPE)[0]
    F = fault_rows.view(FAULT_DTYPE)
    z = deviates.view(DEVIATES_DTYPE)[0]
    on = S.on > 0.0
    lam = min(S.latency / h, 1.0) if (h > 0.0 and not reset) else 0.0
    if reset:
        for k in range(4):
            if S.pitch == 0.0:
                continue
            ST.edge[k] = math.floor(paths[k] / S.pitch)
            back = (paths[k] - ST.edge[k] * S.pitch) / max(wspeeds[k], 1e-6)
            ST.edge_time[k] = t1 - min(back, 10.0)
            ST.mt[k] = wspeeds[k]
        ST.radar_time = t1
        ST.radar_read = (v * S.radar_gain + S.radar_noise * z.radar_noise
                         if (on and v >= S.radar_min) else v)
        ST.decel = decel
        ST.torque[0], ST.torque[1] = torques[0], torques[1]
    # wheel speeds
    for k in range(4):
        if not on:
            out[k] = wspeeds[k]
            continue
        if S.pitch == 0.0:  # an ideal encoder: the speed `latency` ago
            mt = wspeeds[k] if reset else (1.0 - lam) * wspeeds[k] + lam * ST.wheel_speed[k]
        elif reset:
            mt = ST.mt[k]
        else:
            mt = _mt_speed(k, t1, h, paths[k], wspeeds[k], S, ST)
        out[k] = S.scale[k] * mt * (1.0 + S.jitter * z.jitter[k]) + S.wheel_noise * z.wheel_noise[k]
        ST.path[k], ST.wheel_speed[k] = paths[k], wspeeds[k]
    # the radar: its latest update at least the latency old, if one came since the last sample
    if on and not reset:
        per, ph = S.radar_period, S.radar_phase
        t_l = t1 - S.latency
        t_u = ph + math.floor((t_l - ph) / per) * per if per > 0.0 else t_l
        if t_u > ST.radar_time + 1e-12:
            share = (t_u - (t1 - h)) / h if h > 0.0 else 1.0
            share = min(max(share, 0.0), 1.0)
            vu = ST.v + share * (v - ST.v)
            if vu < S.radar_min or _uniform(z.radar_dropout) < S.radar_dropout:
                ST.radar_read = 0.0
            else:
                ST.radar_read = vu * S.radar_gain + S.radar_noise * z.radar_noise
            ST.radar_time = t_u
        out[SC_RADAR] = ST.radar_read
    else:
        out[SC_RADAR] = ST.radar_read if on else v
    ST.v = v
    # the accelerometer and the torque feedback: the signal `latency` ago, plus noise
    out[SC_ACCEL] = ((1.0 - lam) * decel + lam * ST.decel + S.accel_bias
                     + S.accel_noise * z.accel_noise)
    ST.decel = decel
    for i in range(2):
        out[SC_TORQUE + i] = ((1.0 - lam) * torques[i] + lam * ST.torque[i]
                              + S.torque_noise * z.torque_noise[i])
        ST.torque[i] = torques[i]
    # faults, on the readings
    for j in range(F.shape[0]):
        f = F[j, 0]
        c = int(f.channel)
        if c < 0 or t1 < f.start - 1e-9:
            continue
        kind = int(f.kind)
        if f.on == 0.0:  # the fault begins: a stuck sensor keeps its last reading
            f.held = out[c] if reset else ST.out[c]
            f.on = 1.0
        src = int(f.source)
        za, zb = z.fault[src, 0], z.fault[src, 1]
        if kind == K_DEAD:
            out[c] = 0.0
        elif kind == K_STUCK:
            out[c] = f.held
        elif kind == K_DRIFT:
            out[c] += f.level * (t1 - f.start)
        elif kind == K_INTERMITTENT:
            if _uniform(za) < f.level:
                if f.spike < 0.0:
                    out[c] = 0.0
                else:
                    out[c] += f.spike * (1.0 if zb >= 0.0 else -1.0)
        elif kind == K_NOISY:
            out[c] += f.level * zb
        else:  # scale
            out[c] *= f.level
    for c in range(NSC):
        ST.out[c] = out[c]
    # odometry: the ground-speed reading integrated, the fastest wheel where it reads below
    # the radar's minimum speed
    vs = out[SC_RADAR]
    if not (vs >= S.radar_min and vs > 0.0):
        vs = max(max(out[0], out[1]), max(max(out[2], out[3]), 0.0))
    if reset:
        ST.odo = 0.0
    else:
        ST.odo += 0.5 * h * (ST.odo_speed + vs)
    ST.odo_speed = vs
