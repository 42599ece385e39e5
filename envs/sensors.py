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

Only this module and the compiled post-step (`envs.core`) know the packed layout of the
settings (`pack_settings`), the per-row sensor state and the faults (`pack_faults`).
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
# the packed arrays the compiled post-step reads
# ---------------------------------------------------------------------------
# settings row (per train and episode: the episode's draws included)
(S_SCALE, S_PITCH, S_WINDOW, S_TIMER, S_JITTER, S_WNOISE, S_RGAIN, S_RNOISE, S_RPERIOD,
 S_RPHASE, S_RMIN, S_RDROP, S_ANOISE, S_ABIAS, S_TNOISE, S_LAT, S_ON, S_SLOPE, S_MGAIN) = (
    0, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21)
NSET = 22
# state row: per wheel the last edge (index, time) and the last M/T value, the path and the
# circumferential speed at the last sample; the radar's last update time, reading and the
# body speed at the last sample; the last sample's true deceleration and torques; each
# channel's last reading; the odometer's distance and its last speed
(T_EDGE, T_ETIME, T_MT, T_PATH, T_WS) = (0, 4, 8, 12, 16)
T_RTIME, T_RREAD, T_V, T_DECEL = 20, 21, 22, 23
T_TQ = 24  # 2 values
T_OUT = 26  # NSC values
T_ODO = T_OUT + NSC
T_ODOV = T_ODO + 1
NSTATE = T_ODOV + 1
# fault rows (one per faulted channel): channel, kind, start, p1, p2, value at the start
# (stuck), active (0/1), the fault it belongs to (its random deviates)
(F_CH, F_KIND, F_START, F_P1, F_P2, F_HELD, F_ON, F_SRC) = range(8)
FSTRIDE = 8
#: normal deviates per train and control step: 4 jitter, 4 wheel noise, radar noise and
#: dropout, accelerometer, 2 torques, then 2 per fault (shared by a group's channels)
N_RANDOM = 13 + 2 * MAX_FAULTS


def pack_settings(settings: Mapping[str, float], rng: np.random.Generator | None,
                  wheel_radius_m: float, out: np.ndarray) -> None:
    """Write one episode's settings row (NSET) into `out`: the settings and the episode's
    draws from `rng` (the axles' diameter errors, the radar's bias and update phase, the
    accelerometer's bias, the route map's slope error, the consist's mass error). `rng`
    None: no draw (zero errors, phase 0)."""
    def u(bound: float) -> float:
        return 0.0 if rng is None or bound == 0.0 else float(rng.uniform(-bound, bound))

    e1, e2 = u(settings["wheel_diameter_error"]), u(settings["wheel_diameter_error"])
    out[S_SCALE:S_SCALE + 4] = (1.0 + e1, 1.0 + e1, 1.0 + e2, 1.0 + e2)
    teeth = settings["wheel_teeth"]
    out[S_PITCH] = 2.0 * math.pi * wheel_radius_m / teeth if teeth > 0 else 0.0
    out[S_WINDOW] = settings["wheel_window_s"]
    out[S_TIMER] = settings["wheel_timer_s"]
    out[S_JITTER] = settings["wheel_jitter"]
    out[S_WNOISE] = settings["wheel_noise_m_s"]
    out[S_RGAIN] = 1.0 + settings["radar_bias"] + u(settings["radar_bias_spread"])
    out[S_RNOISE] = settings["radar_noise_m_s"]
    out[S_RPERIOD] = settings["radar_period_s"]
    out[S_RPHASE] = 0.0 if rng is None else float(rng.uniform(0.0, settings["radar_period_s"]))
    out[S_RMIN] = settings["radar_min_speed_m_s"]
    out[S_RDROP] = settings["radar_dropout"]
    out[S_ANOISE] = settings["accel_noise_m_s2"]
    out[S_ABIAS] = u(settings["accel_bias_m_s2"])
    out[S_TNOISE] = settings["torque_noise_nm"]
    out[S_LAT] = settings["latency_s"]
    out[S_ON] = 0.0 if is_ideal(settings) else 1.0
    # the route map's slope error e (per mille) reads in the slope and, through the gravity
    # compensation, as -g e / 1000 in the deceleration
    out[S_SLOPE] = u(settings["slope_error_permille"])
    out[S_ABIAS] -= G0 * out[S_SLOPE] / 1000.0
    out[S_MGAIN] = 1.0 + u(settings["mass_error"])


def _of_channel(value: Any, channel: str) -> float:
    """A fault parameter's value on `channel` (given per channel of a group, or one number)."""
    return value[channel] if isinstance(value, Mapping) else value


def pack_faults(faults: Sequence[SensorFault], settings: Mapping[str, float],
                out: np.ndarray) -> None:
    """Write the faults of one train into its (MAX_FAULT_ROWS, FSTRIDE) rows, one per
    faulted channel; unused rows get channel -1. The noisy fault's std is its factor times
    the channel's normal noise (at least the default's)."""
    out[:] = 0.0
    out[:, F_CH] = -1.0
    r = 0
    for j, f in enumerate(faults):
        p = f.params
        for c in f.channels:
            row = out[r]
            r += 1
            row[F_CH], row[F_KIND], row[F_START], row[F_SRC] = SC[c], FK[f.kind], f.start_s, j
            if f.kind == "drift":
                row[F_P1] = _of_channel(p["rate"], c)
            elif f.kind == "intermittent":
                row[F_P1] = p["rate"]
                row[F_P2] = _of_channel(p["magnitude"], c) if p["mode"] == "spikes" else -1.0
            elif f.kind == "noisy":
                key = CHANNEL_NOISE[c]
                row[F_P1] = p["factor"] * max(settings[key], SENSOR_PARAMETERS[key].default)
            elif f.kind == "scale":
                row[F_P1] = p["factor"]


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
def _mt_speed(k: int, t1: float, h: float, s1: float, w1: float, S: np.ndarray,
              ST: np.ndarray) -> float:
    """Wheel k's M/T speed, its window ending `latency` before `t1`, from its path `s1` and
    speed `w1` now and the last sample's (in ST), the control step just taken being `h` s;
    updates ST's record of the last edge at or before the window's end."""
    p = S[S_PITCH]
    s0, w0 = ST[T_PATH + k], ST[T_WS + k]
    e_b, t_b = ST[T_EDGE + k], ST[T_ETIME + k]
    t0 = t1 - h
    timer = S[S_TIMER]
    tau_e = 1.0 - S[S_LAT] / h  # the window's end (>= 0: the latency is at most a step)
    tau_a = max(tau_e - S[S_WINDOW] / h, -S[S_LAT] / h)  # its start, after the last end
    # the last edge at or before the window's start: found now, or the one on record
    s_a = _path_at(tau_a, s0, s1, w0, w1, h)
    e_a, t_a = e_b, t_b
    if math.floor(s_a / p) > e_b:
        e_a = math.floor(s_a / p)
        t_a = t0 + h * _edge_time(e_a * p, -S[S_LAT] / h, tau_a, s0, s1, w0, w1, h)
        t_a = math.floor(t_a / timer) * timer
    t_end = t0 + h * tau_e
    e1 = math.floor(_path_at(tau_e, s0, s1, w0, w1, h) / p)
    if e1 > e_a:  # edges in the window: teeth counted over the time between the edges
        t_e = t0 + h * _edge_time(e1 * p, tau_a, tau_e, s0, s1, w0, w1, h)
        t_e = math.floor(t_e / timer) * timer
        if t_e <= t_a:
            t_e = t_a + timer
        v = (e1 - e_a) * p / (t_e - t_a)
        ST[T_EDGE + k], ST[T_ETIME + k] = e1, t_e
    else:  # no edge since the window's start: at most one pitch over the time since the last
        v = min(ST[T_MT + k], p / max(t_end - t_a, timer))
        ST[T_EDGE + k], ST[T_ETIME + k] = e_a, t_a
    ST[T_MT + k] = v
    return v


@nb.njit(cache=True)
def sense(t1: float, h: float, v: float, decel: float, paths: np.ndarray,
          wspeeds: np.ndarray, torques: np.ndarray, S: np.ndarray, ST: np.ndarray,
          F: np.ndarray, z: np.ndarray, reset: bool, out: np.ndarray) -> None:
    """The sensor readings (NSC, physical units, SENSOR_CHANNELS order) of one train at time
    `t1`, the control step just taken being `h` s: body speed `v`, mean deceleration `decel`,
    the wheels' paths r phi (m) and circumferential speeds (m/s), the torques on the wheels.
    `S` the settings row, `ST` the sensor state (updated; the odometer's distance in
    ST[T_ODO]), `F` the faults (their stuck values and activity updated), `z` N_RANDOM
    standard normal deviates. `reset`: the first reading of an episode (the sensors start
    settled on the true speeds, the odometer at 0). Every sensor reads what was `latency_s`
    ago: the wheels' M/T window ends then, the radar's update must be that old, the
    accelerometer and the torque feedback read the signal then."""
    on = S[S_ON] > 0.0
    lam = min(S[S_LAT] / h, 1.0) if (h > 0.0 and not reset) else 0.0
    if reset:
        for k in range(4):
            if S[S_PITCH] == 0.0:
                continue
            ST[T_EDGE + k] = math.floor(paths[k] / S[S_PITCH])
            back = (paths[k] - ST[T_EDGE + k] * S[S_PITCH]) / max(wspeeds[k], 1e-6)
            ST[T_ETIME + k] = t1 - min(back, 10.0)
            ST[T_MT + k] = wspeeds[k]
        ST[T_RTIME] = t1
        ST[T_RREAD] = v * S[S_RGAIN] + S[S_RNOISE] * z[8] if (on and v >= S[S_RMIN]) else v
        ST[T_DECEL] = decel
        ST[T_TQ], ST[T_TQ + 1] = torques[0], torques[1]
    # wheel speeds
    for k in range(4):
        if not on:
            out[k] = wspeeds[k]
            continue
        if S[S_PITCH] == 0.0:  # an ideal encoder: the speed `latency` ago
            mt = wspeeds[k] if reset else (1.0 - lam) * wspeeds[k] + lam * ST[T_WS + k]
        elif reset:
            mt = ST[T_MT + k]
        else:
            mt = _mt_speed(k, t1, h, paths[k], wspeeds[k], S, ST)
        out[k] = S[S_SCALE + k] * mt * (1.0 + S[S_JITTER] * z[k]) + S[S_WNOISE] * z[4 + k]
        ST[T_PATH + k], ST[T_WS + k] = paths[k], wspeeds[k]
    # the radar: its latest update at least the latency old, if one came since the last sample
    if on and not reset:
        per, ph = S[S_RPERIOD], S[S_RPHASE]
        t_l = t1 - S[S_LAT]
        t_u = ph + math.floor((t_l - ph) / per) * per if per > 0.0 else t_l
        if t_u > ST[T_RTIME] + 1e-12:
            share = (t_u - (t1 - h)) / h if h > 0.0 else 1.0
            share = min(max(share, 0.0), 1.0)
            vu = ST[T_V] + share * (v - ST[T_V])
            if vu < S[S_RMIN] or _uniform(z[9]) < S[S_RDROP]:
                ST[T_RREAD] = 0.0
            else:
                ST[T_RREAD] = vu * S[S_RGAIN] + S[S_RNOISE] * z[8]
            ST[T_RTIME] = t_u
        out[SC_RADAR] = ST[T_RREAD]
    else:
        out[SC_RADAR] = ST[T_RREAD] if on else v
    ST[T_V] = v
    # the accelerometer and the torque feedback: the signal `latency` ago, plus noise
    out[SC_ACCEL] = (1.0 - lam) * decel + lam * ST[T_DECEL] + S[S_ABIAS] + S[S_ANOISE] * z[10]
    ST[T_DECEL] = decel
    for i in range(2):
        out[SC_TORQUE + i] = ((1.0 - lam) * torques[i] + lam * ST[T_TQ + i]
                              + S[S_TNOISE] * z[11 + i])
        ST[T_TQ + i] = torques[i]
    # faults, on the readings
    for j in range(F.shape[0]):
        c = int(F[j, F_CH])
        if c < 0 or t1 < F[j, F_START] - 1e-9:
            continue
        kind = int(F[j, F_KIND])
        if F[j, F_ON] == 0.0:  # the fault begins: a stuck sensor keeps its last reading
            F[j, F_HELD] = out[c] if reset else ST[T_OUT + c]
            F[j, F_ON] = 1.0
        src = int(F[j, F_SRC])
        za, zb = z[13 + 2 * src], z[14 + 2 * src]
        if kind == 0:  # dead
            out[c] = 0.0
        elif kind == 1:  # stuck
            out[c] = F[j, F_HELD]
        elif kind == 2:  # drift
            out[c] += F[j, F_P1] * (t1 - F[j, F_START])
        elif kind == 3:  # intermittent
            if _uniform(za) < F[j, F_P1]:
                if F[j, F_P2] < 0.0:
                    out[c] = 0.0
                else:
                    out[c] += F[j, F_P2] * (1.0 if zb >= 0.0 else -1.0)
        elif kind == 4:  # noisy
            out[c] += F[j, F_P1] * zb
        else:  # scale
            out[c] *= F[j, F_P1]
    for c in range(NSC):
        ST[T_OUT + c] = out[c]
    # odometry: the ground-speed reading integrated, the fastest wheel where it reads below
    # the radar's minimum speed
    vs = out[SC_RADAR]
    if not (vs >= S[S_RMIN] and vs > 0.0):
        vs = max(max(out[0], out[1]), max(max(out[2], out[3]), 0.0))
    if reset:
        ST[T_ODO] = 0.0
    else:
        ST[T_ODO] += 0.5 * h * (ST[T_ODOV] + vs)
    ST[T_ODOV] = vs
