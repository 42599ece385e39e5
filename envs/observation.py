"""Observation channels of MineTrainBraking-v2: names, scales, bounds, noise, modes.

Every observable quantity is a *channel*; an observation mode selects channels. Each
channel is a named measurement of :mod:`envs.physics.measure` or a quantity derived from
it and the episode (distance left, deceleration, slope, time, ...). ``full`` is the
privileged research mode (it reads the true slip, creep force, wheel load and the rail's
mu0, which no locomotive measures); ``sensors`` keeps what a locomotive measures, read
through the sensor model of :mod:`envs.sensors` (the distance from odometry, the slope from
the route map, the mass from the consist entry, each with its error).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .physics.measure import WHEELS

#: every quantity the env can observe, in the order the compiled post-step writes them
CHANNELS: tuple[str, ...] = (
    ("speed", "distance", "distance_left", "decel", "slope")
    + tuple(f"slip_{w}" for w in WHEELS)
    + tuple(f"load_{w}" for w in WHEELS)
    + tuple(f"force_{w}" for w in WHEELS)
    + ("torque_1", "torque_2", "magnet_lowering", "magnet_on_rail", "time", "device_available",
       "mass", "adhesion")
    + tuple(f"wheel_speed_{w}" for w in WHEELS)
)
CH: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}

#: observation names of ``observation="full"`` (the default; privileged), in order
OBS_NAMES: tuple[str, ...] = CHANNELS[:CH["adhesion"] + 1]
#: observation names of ``observation="sensors"``: what a locomotive can measure
SENSOR_OBS_NAMES: tuple[str, ...] = (
    ("speed", "distance", "distance_left", "decel", "slope")
    + tuple(f"wheel_speed_{w}" for w in WHEELS)
    + ("torque_1", "torque_2", "magnet_lowering", "magnet_on_rail", "time", "device_available",
       "mass")
)
OBSERVATION_MODES: dict[str, tuple[str, ...]] = {"full": OBS_NAMES, "sensors": SENSOR_OBS_NAMES}

#: obs = physical value / scale; physical units in docs/env.md
OBS_SCALE: dict[str, float] = {
    "speed": 5.0,  # body speed, m/s
    "distance": 40.0,  # braking path so far, m (sensors: the odometer's)
    "distance_left": 40.0,  # 40 m - distance, m (negative past the limit)
    "decel": 1.0,  # mean deceleration over the last control step, m/s^2 (> 0 slowing)
    "slope": 50.0,  # downhill gradient, per mille (sensors: the route map's)
    **{f"slip_{w}": 0.1 for w in WHEELS},  # relative slip (v - omega r) / v, 1
    **{f"load_{w}": 25000.0 for w in WHEELS},  # normal rail reaction, N
    **{f"force_{w}": 5000.0 for w in WHEELS},  # braking (creep) force, N
    "torque_1": 2000.0, "torque_2": 2000.0,  # actual braking torque per wheel, N m
    "magnet_lowering": 1.0,  # mean lowering progress of the 4 sections (0 raised, 1 down)
    "magnet_on_rail": 1.0,  # share of the 4 sections on the rail and acting
    "time": 60.0,  # time since the start of braking, s
    "device_available": 1.0,  # 1 if the magnetic rail device is fitted
    "mass": 100.0,  # trailing car mass, t (sensors: the consist entry's)
    "adhesion": 0.5,  # mu0, the rail's peak friction coefficient
    **{f"wheel_speed_{w}": 5.0 for w in WHEELS},  # peripheral wheel speed omega r, m/s
}
#: channels that get Gaussian sensor noise (in scaled units, std ``sensor_noise``: the
#: default 0.004 of the sensors mode is 0.02 m/s on the speeds, 8 N m on the torques)
NOISY_CHANNELS: frozenset[str] = frozenset(
    {"speed", "decel", "torque_1", "torque_2"} | {f"wheel_speed_{w}" for w in WHEELS}
    | {f"slip_{w}" for w in WHEELS} | {f"load_{w}" for w in WHEELS} | {f"force_{w}" for w in WHEELS}
)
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
SCALE_ARR = np.array([OBS_SCALE[c] for c in CHANNELS])
LOW_ARR = np.array([OBS_BOUNDS[c][0] for c in CHANNELS])
HIGH_ARR = np.array([OBS_BOUNDS[c][1] for c in CHANNELS])


def obs_names(observation: str) -> tuple[str, ...]:
    """The observation names of mode `observation` ("full" | "sensors")."""
    try:
        return OBSERVATION_MODES[observation]
    except (KeyError, TypeError):
        raise ValueError(f"observation must be one of {sorted(OBSERVATION_MODES)}, "
                         f"got {observation!r}") from None


def obs_index(name: str, observation: str = "full") -> int:
    """Index of observation `name` in the vector of mode `observation` ("full" | "sensors")."""
    names = obs_names(observation)
    try:
        return names.index(name)
    except ValueError:
        raise ValueError(f"unknown observation {name!r} for observation={observation!r}; "
                         f"known: {list(names)}") from None


def observation_space(names: tuple[str, ...]) -> spaces.Box:
    """The scaled Box of the channels `names`."""
    sel = selection(names)
    return spaces.Box(LOW_ARR[sel].astype(np.float32), HIGH_ARR[sel].astype(np.float32),
                      (len(names),), np.float32)


def selection(names: tuple[str, ...]) -> np.ndarray:
    """Channel indices of the observation names, for the compiled post-step."""
    return np.array([CH[n] for n in names], dtype=np.int64)


def noise_std(names: tuple[str, ...], sensor_noise: float) -> np.ndarray:
    """Per-entry noise std (scaled units): `sensor_noise` on the noisy channels, else 0."""
    return np.array([sensor_noise if n in NOISY_CHANNELS else 0.0 for n in names])


def sensor_gain(names: tuple[str, ...], speed_sensor_bias: float) -> np.ndarray:
    """Per-entry gain of the sensor reading: 1 + `speed_sensor_bias` on the ground speed."""
    return np.array([1.0 + speed_sensor_bias if n == "speed" else 1.0 for n in names])
