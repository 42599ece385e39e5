"""The space of single faults that the fault suites draw from and the falsifier searches.

A *fault type* is one row of the per-kind report: a kind of the env (`envs.sensors` for the
sensor kinds, the env setting ``actuator_faults`` for the actuator kinds), the targets it
applies to (sensor channels, common-cause groups of channels, or an actuator) and the ranges
of its parameters. A fault is a type, a target, a start time and parameter values; every
parameter maps from [0, 1] (:func:`params_at`), so that a search works on a unit cube and
the suites draw uniformly on it. A type whose kind the env does not accept yet is left out
(:func:`available_types`), so that the suites run on every version of the env; PENDING names
those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache, lru_cache
from typing import Any, Mapping, Sequence

import numpy as np

WHEEL_CHANNELS = ("wheel_speed_11", "wheel_speed_12", "wheel_speed_21", "wheel_speed_22")
SPEED_CHANNELS = WHEEL_CHANNELS + ("speed",)
ALL_CHANNELS = SPEED_CHANNELS + ("decel", "torque_1", "torque_2")
#: common-cause groups: both wheel sensors of one axle (one cable, one connector), and the
#: ground-speed sensor with the accelerometer (one housing and supply)
AXLE_GROUPS = (("wheel_speed_11", "wheel_speed_12"), ("wheel_speed_21", "wheel_speed_22"))
GROUPS = AXLE_GROUPS + (("speed", "decel"),)
AXLES = ("axle_1", "axle_2")
MAGNET = ("magnet",)
#: the unit of each channel's reading (a drift rate is this unit per second)
UNITS = {**{c: "m/s" for c in SPEED_CHANNELS}, "decel": "m/s^2", "torque_1": "N m",
         "torque_2": "N m"}
#: the fault start times of the fault-sweep, s
SWEEP_STARTS_S = (0.0, 1.0, 3.0)


@dataclass(frozen=True)
class Param:
    """A continuous fault parameter: its magnitude in [lo, hi] of the target's unit (`ranges`
    maps a unit, or "" for every unit, to the range), log-uniform if `log`; `signed`: either
    sign (the lower half of [0, 1] negative, magnitudes growing away from 0.5); the value is
    `offset` plus the signed magnitude (a scale factor: 1 + e)."""

    name: str
    ranges: Mapping[str, tuple[float, float]]
    log: bool = False
    signed: bool = False
    offset: float = 0.0

    def at(self, u: float, unit: str) -> float:
        lo, hi = self.ranges.get(unit, self.ranges.get("", (math.nan, math.nan)))
        sign = 1.0
        if self.signed:
            sign, u = (1.0, 2.0 * u - 1.0) if u >= 0.5 else (-1.0, 1.0 - 2.0 * u)
        u = min(max(float(u), 0.0), 1.0)
        mag = lo * (hi / lo) ** u if self.log else lo + u * (hi - lo)
        return float(self.offset + sign * mag)


@dataclass(frozen=True)
class FaultType:
    """One fault type: `label` (its report row), `family` ("sensor", "common-cause" or
    "actuator"), the env's `kind`, its `targets` (a channel, a group of channels as a tuple,
    or an actuator), its continuous `params`, its categorical `choices` (name -> values) and
    the fault-sweep's `levels` per unit ("" for every unit): parameter dicts."""

    label: str
    family: str
    kind: str
    targets: tuple[Any, ...]
    params: tuple[Param, ...] = ()
    choices: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)
    levels: Mapping[str, tuple[Mapping[str, Any], ...]] = field(
        default_factory=lambda: {"": ({},)})

    @property
    def dims(self) -> int:
        """Unit-cube coordinates of its parameters (a choice takes one)."""
        return len(self.params) + len(self.choices)

    def unit(self, target: Any) -> str:
        first = target[0] if isinstance(target, tuple) else target
        return UNITS.get(first, "")

    def sweep_levels(self, target: Any) -> tuple[Mapping[str, Any], ...]:
        unit = self.unit(target)
        return self.levels.get(unit, self.levels.get("", ({},)))


#: the parameters' ranges are the env's typical ranges (envs.sensors.FAULT_PARAMETERS,
#: envs.physics.actuators.ACTUATOR_FAULT_KINDS), a test checks it; the sweep's levels lie in
#: them: a slow, a middle (the other sign) and a fast level
DRIFT_RATE = Param("rate", {"m/s": (0.01, 0.5), "m/s^2": (0.005, 0.2), "N m": (20.0, 500.0)},
                   log=True, signed=True)
DRIFT_LEVELS = {"m/s": ({"rate": 0.01}, {"rate": -0.05}, {"rate": 0.3}),
                "m/s^2": ({"rate": 0.005}, {"rate": -0.02}, {"rate": 0.2}),
                "N m": ({"rate": 20.0}, {"rate": -100.0}, {"rate": 400.0})}
#: a scale factor k = 1 + e, |e| from 3 % (past the typical wheel-diameter and radar errors)
#: to 15 % (a misaligned radar, a wrong wheel diameter entered)
SCALE_FACTOR = Param("factor", {"": (0.03, 0.15)}, log=True, signed=True, offset=1.0)
SCALE_LEVELS = {"": ({"factor": 0.88}, {"factor": 1.05}, {"factor": 1.12})}

#: every fault type, in the report's order
FAULT_TYPES: tuple[FaultType, ...] = (
    FaultType("dead", "sensor", "dead", ALL_CHANNELS),
    FaultType("stuck", "sensor", "stuck", ALL_CHANNELS),
    FaultType("drift", "sensor", "drift", ALL_CHANNELS, (DRIFT_RATE,), levels=DRIFT_LEVELS),
    FaultType("scale", "sensor", "scale", SPEED_CHANNELS, (SCALE_FACTOR,), levels=SCALE_LEVELS),
    FaultType("intermittent", "sensor", "intermittent", ALL_CHANNELS,
              (Param("rate", {"": (0.05, 0.5)}),
               Param("magnitude", {"m/s": (0.3, 3.0), "m/s^2": (0.3, 3.0),
                                   "N m": (100.0, 1000.0)}, log=True)),
              {"mode": ("spikes", "dropouts")},
              {"": ({"mode": "spikes", "rate": 0.2}, {"mode": "dropouts", "rate": 0.2})}),
    FaultType("noisy", "sensor", "noisy", ALL_CHANNELS,
              (Param("factor", {"": (3.0, 30.0)}, log=True),),
              levels={"": ({"factor": 5.0}, {"factor": 30.0})}),
    FaultType("dead, common cause", "common-cause", "dead", GROUPS),
    FaultType("stuck, common cause", "common-cause", "stuck", GROUPS),
    FaultType("drift, common cause", "common-cause", "drift", AXLE_GROUPS, (DRIFT_RATE,),
              levels=DRIFT_LEVELS),
    FaultType("scale, common cause", "common-cause", "scale", AXLE_GROUPS, (SCALE_FACTOR,),
              levels=SCALE_LEVELS),
    FaultType("axle torque lost", "actuator", "lost", AXLES),
    FaultType("axle torque reduced", "actuator", "reduced", AXLES,
              (Param("share", {"": (0.2, 0.8)}),),
              levels={"": ({"share": 0.3}, {"share": 0.6})}),
    FaultType("axle torque held", "actuator", "held", AXLES),
    FaultType("axle torque slowed", "actuator", "slowed", AXLES,
              (Param("rate_nm_s", {"": (30.0, 300.0)}, log=True),),
              levels={"": ({"rate_nm_s": 50.0}, {"rate_nm_s": 200.0})}),
    FaultType("magnet fails to lower", "actuator", "fails_to_lower", MAGNET),
    FaultType("magnet lowers late", "actuator", "lowers_late", MAGNET,
              (Param("delay_s", {"": (0.3, 3.0)}),),
              levels={"": ({"delay_s": 1.0}, {"delay_s": 3.0})}),
    FaultType("magnet drops off", "actuator", "drops_off", MAGNET),
)
TYPES_BY_LABEL = {t.label: t for t in FAULT_TYPES}


def fault_spec(ft: FaultType, target: Any, start_s: float, params: Mapping[str, Any]
               ) -> tuple[str, dict[str, Any]]:
    """The env setting and the fault dict of a fault: ``("sensor_faults", {"channel", "kind",
    "start_s", ...})`` (a group's channel a list) or ``("actuator_faults", {"target", ...})``."""
    if ft.family == "actuator":
        return "actuator_faults", {"target": target, "kind": ft.kind,
                                   "start_s": float(start_s), **params}
    channel = list(target) if isinstance(target, tuple) else target
    return "sensor_faults", {"channel": channel, "kind": ft.kind, "start_s": float(start_s),
                             **params}


def params_at(ft: FaultType, target: Any, u: Sequence[float]) -> dict[str, Any]:
    """The parameters of `ft` on `target` at the point `u` of [0, 1]^dims: the continuous
    ones first, then the choices (a choice: the value at floor(u * n))."""
    if len(u) != ft.dims:
        raise ValueError(f"{ft.label}: {ft.dims} coordinates expected, got {len(u)}")
    unit = ft.unit(target)
    out: dict[str, Any] = {p.name: p.at(x, unit) for p, x in zip(ft.params, u)}
    for (name, values), x in zip(ft.choices.items(), u[len(ft.params):]):
        out[name] = values[min(int(float(x) * len(values)), len(values) - 1)]
    return out


def _accepted(ft: FaultType) -> bool:
    """Whether the env accepts a fault of `ft` (its kind, a list of channels, the actuator
    setting): an env config is built with one."""
    from dataclasses import fields

    from envs.config import EnvConfig

    key, spec = fault_spec(ft, ft.targets[0], 0.0, params_at(ft, ft.targets[0],
                                                             [0.5] * ft.dims))
    if key not in {f.name for f in fields(EnvConfig)}:
        return False
    try:
        EnvConfig(scenario="paper-stage2", observation="sensors", **{key: [spec]})
    except (ValueError, TypeError):
        return False
    return True


@cache
def available_types() -> tuple[FaultType, ...]:
    """The fault types this version of the env accepts, in FAULT_TYPES's order."""
    return tuple(t for t in FAULT_TYPES if _accepted(t))


def pending_types() -> tuple[str, ...]:
    """The labels of the fault types the env does not accept yet (left out of the suites)."""
    have = available_types()
    return tuple(t.label for t in FAULT_TYPES if t not in have)


def _channels(f: Mapping[str, Any]) -> set[str]:
    if "target" in f:
        return {str(f["target"])}
    ch = f["channel"]
    return set(ch) if isinstance(ch, (list, tuple)) else {ch}


def random_fault(rng: np.random.Generator, start_s: tuple[float, float],
                 types: Sequence[FaultType] | None = None) -> tuple[str, dict[str, Any]]:
    """One fault drawn uniformly: a type of `types` (default: every available one), a target
    of it, a start in `start_s`, each parameter uniformly on its unit interval (log-uniform
    magnitudes, either sign)."""
    types = list(available_types() if types is None else types)
    ft = types[int(rng.integers(len(types)))]
    target = ft.targets[int(rng.integers(len(ft.targets)))]
    start = float(rng.uniform(*start_s))
    u = rng.random(ft.dims)
    return fault_spec(ft, target, start, params_at(ft, target, u))


def fault_targets(f: Mapping[str, Any]) -> set[str]:
    """The channels or the actuator a fault dict acts on."""
    return _channels(f)


def label_of(f: Mapping[str, Any]) -> str:
    """The fault type's label (its report row) of a fault dict."""
    if "target" in f:
        for t in FAULT_TYPES:
            if t.family == "actuator" and t.kind == f["kind"]:
                return t.label
        return f"actuator {f['kind']}"
    group = isinstance(f["channel"], (list, tuple)) and len(f["channel"]) > 1
    return f"{f['kind']}, common cause" if group else str(f["kind"])
