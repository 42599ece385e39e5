"""Actuator faults: a brake drive or the magnetic rail device that does not do what it is told.

A fault acts on the plant: :func:`apply_actuator_faults` turns the commanded torque per axle
and the magnet command per section into what the actuators achieve, given the packed faults
(:func:`pack_actuator_faults`) and the time. The plant then follows the achieved commands
through its own actuator dynamics (the torque's lag and rate limits, the magnet's lowering
time), so the drives' torque feedback reads the torque that is really there. The env
(`envs.core`) and a fault-aware oracle call the same compiled function, once per control
step, in time order (it keeps each fault's state in its packed row).

Targets and kinds (:data:`ACTUATOR_FAULT_KINDS`; docs/parameters.md shows
:func:`actuator_fault_table`): an axle's torque `lost` (the drive trips: 0), `reduced` to a
`share`, `held` at the command in effect just before the start, or `slowed` (the achieved
command moves towards the commanded one at `rate_nm_s`); the magnet device `fails_to_lower`
(no section that was not already commanded down reaches the rail), `lowers_late` (a lowering
command acts `delay_s` later), or `drops_off` (every section raised). Every fault acts from
its `start_s` on, at the resolution of the control step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numba as nb
import numpy as np

ACTUATOR_TARGETS: tuple[str, ...] = ("axle_1", "axle_2", "magnet")
#: faults per train at most (the packed array's rows)
MAX_ACTUATOR_FAULTS = 4


@dataclass(frozen=True)
class FaultParameter:
    """One parameter of a fault kind: unit, default, the range a type test sweeps (typical)
    and the accepted range."""

    unit: str
    default: float
    typical: tuple[float, float]
    valid: tuple[float, float]
    meaning: str


@dataclass(frozen=True)
class ActuatorFaultKind:
    """A kind of actuator fault: what it acts on ("axle" or "magnet"), its effect and its
    parameters."""

    acts_on: str
    effect: str
    params: Mapping[str, FaultParameter] = field(default_factory=dict)


#: every actuator fault kind, in the order of the packed kind codes
ACTUATOR_FAULT_KINDS: dict[str, ActuatorFaultKind] = {
    "lost": ActuatorFaultKind(
        "axle", "the axle's torque command is 0 (the drive trips or its contactor opens); "
        "the torque falls at the drive's release rate"),
    "reduced": ActuatorFaultKind(
        "axle", "the axle achieves `share` of its commanded torque (a drive in current "
        "limit, a motor running on part of its windings)",
        {"share": FaultParameter("1", 0.5, (0.2, 0.8), (0.0, 1.0),
                                 "achieved share of the commanded torque")}),
    "held": ActuatorFaultKind(
        "axle", "the axle's torque command stays at the value in effect just before the "
        "start (a frozen set point; from the start of braking: 0)"),
    "slowed": ActuatorFaultKind(
        "axle", "the achieved command moves towards the commanded one at most `rate_nm_s` "
        "(rise and release; the healthy drive rises at 600 and releases at 6000 N m/s)",
        {"rate_nm_s": FaultParameter("N m/s", 100.0, (30.0, 300.0), (1.0, 6000.0),
                                     "rate limit of the achieved torque command per wheel")}),
    "fails_to_lower": ActuatorFaultKind(
        "magnet", "no section that was not already commanded down before the start lowers "
        "(a hydraulic valve that does not open); a section raised later stays raised"),
    "lowers_late": ActuatorFaultKind(
        "magnet", "a lowering command given from the start on acts `delay_s` later (a slow "
        "valve, low hydraulic pressure); raising is immediate",
        {"delay_s": FaultParameter("s", 1.0, (0.3, 3.0), (0.0, 60.0),
                                   "delay of a lowering command")}),
    "drops_off": ActuatorFaultKind(
        "magnet", "every section is raised from the start on and cannot be lowered (the "
        "device's supply lost)"),
}
ACTUATOR_KIND_NAMES: tuple[str, ...] = tuple(ACTUATOR_FAULT_KINDS)
AK: dict[str, int] = {k: i for i, k in enumerate(ACTUATOR_KIND_NAMES)}
(K_LOST, K_REDUCED, K_HELD, K_SLOWED, K_FAILS, K_LATE, K_DROPS) = range(7)


def targets_of(kind: str) -> tuple[str, ...]:
    """The targets a fault of `kind` can act on."""
    return ("axle_1", "axle_2") if ACTUATOR_FAULT_KINDS[kind].acts_on == "axle" else ("magnet",)


def actuator_fault_table() -> str:
    """The markdown table of ACTUATOR_FAULT_KINDS that docs/parameters.md shows."""
    rows = ["| kind | target | effect | parameters |", "|---|---|---|---|"]
    for name, k in ACTUATOR_FAULT_KINDS.items():
        target = "`axle_1`, `axle_2`" if k.acts_on == "axle" else "`magnet`"
        params = "; ".join(
            f"`{p}`, {q.meaning} ({q.unit}): default {q.default:g}, typical {q.typical[0]:g} "
            f"to {q.typical[1]:g}, accepted {q.valid[0]:g} to {q.valid[1]:g}"
            for p, q in k.params.items()) or "-"
        rows.append(f"| `{name}` | {target} | {k.effect} | {params} |")
    return "\n".join(rows) + "\n"


@dataclass(frozen=True)
class ActuatorFault:
    """One actuator fault: `target` fails in the way of `kind` from `start_s` seconds into
    the episode on, with the kind's `params`."""

    target: str
    kind: str
    start_s: float = 0.0
    params: Mapping[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The ground truth that ``info["actuator_faults"]`` reports."""
        return {"target": self.target, "kind": self.kind, "start_s": self.start_s,
                **dict(self.params)}


def _number(name: str, value: Any, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {value!r}")
    return v


def make_actuator_fault(spec: Mapping[str, Any] | ActuatorFault) -> ActuatorFault:
    """A validated fault from ``{"target", "kind", "start_s", <kind's params>}``; ValueError
    naming an unknown target or kind, a target the kind cannot act on, a negative start or a
    bad parameter."""
    if isinstance(spec, ActuatorFault):
        spec = spec.as_dict()
    if not isinstance(spec, Mapping):
        raise TypeError(f"an actuator fault must be a dict, got {spec!r}")
    spec = dict(spec)
    target, kind = spec.pop("target", None), spec.pop("kind", None)
    if target not in ACTUATOR_TARGETS:
        raise ValueError(f"unknown actuator fault target {target!r}; known: "
                         f"{list(ACTUATOR_TARGETS)}")
    if kind not in ACTUATOR_FAULT_KINDS:
        raise ValueError(f"unknown actuator fault kind {kind!r}; known: "
                         f"{list(ACTUATOR_KIND_NAMES)}")
    if target not in targets_of(kind):
        raise ValueError(f"a {kind!r} fault acts on {list(targets_of(kind))}, not on "
                         f"target {target!r}")
    start = _number("actuator fault start_s", spec.pop("start_s", 0.0), 0.0, math.inf)
    known = ACTUATOR_FAULT_KINDS[kind].params
    for name in spec:
        if name not in known:
            raise ValueError(f"unknown parameter {name!r} of a {kind!r} actuator fault; "
                             f"known: {sorted(known) or 'none'}")
    params = {}
    for name, p in known.items():
        value = spec.get(name)
        params[name] = p.default if value is None else _number(
            f"{kind} actuator fault {name}", value, *p.valid)
    return ActuatorFault(target, kind, start, params)


def make_actuator_faults(specs: Sequence[Any] | None) -> tuple[ActuatorFault, ...]:
    """Validated faults from a list of dicts (None or []: none); at most MAX_ACTUATOR_FAULTS."""
    if specs is None:
        return ()
    if isinstance(specs, (Mapping, str)) or not isinstance(specs, Sequence):
        raise TypeError(f"actuator_faults must be a list of fault dicts, got {specs!r}")
    if len(specs) > MAX_ACTUATOR_FAULTS:
        raise ValueError(f"at most {MAX_ACTUATOR_FAULTS} actuator faults, got {len(specs)}")
    return tuple(make_actuator_fault(s) for s in specs)


# ---------------------------------------------------------------------------
# the packed rows the compiled function reads
# ---------------------------------------------------------------------------
# per fault: target (0, 1 axle; 2 magnet; -1 unused), kind, start, parameter, whether it has
# begun, the row's last output (an axle's achieved command), per section the time its
# lowering command began (-1: commanded up)
(A_TARGET, A_KIND, A_START, A_P1, A_ON, A_LAST) = range(6)
A_SEC = 6  # 4 values
ASTRIDE = A_SEC + 4


def pack_actuator_faults(faults: Sequence[ActuatorFault], out: np.ndarray) -> None:
    """Write the faults of one train into its (MAX_ACTUATOR_FAULTS, ASTRIDE) rows, their
    state cleared (an episode's start: torque 0, magnet up); unused rows get target -1."""
    out[:] = 0.0
    out[:, A_TARGET] = -1.0
    for j, f in enumerate(faults):
        row = out[j]
        row[A_TARGET] = ACTUATOR_TARGETS.index(f.target)
        row[A_KIND] = AK[f.kind]
        row[A_START] = f.start_s
        row[A_P1] = next(iter(f.params.values()), 0.0)
        row[A_SEC:A_SEC + 4] = -1.0


@nb.njit(cache=True)
def apply_actuator_faults(t: float, dt: float, Mcmd: np.ndarray, mag: np.ndarray,
                          AF: np.ndarray, M_out: np.ndarray, mag_out: np.ndarray) -> None:
    """The achieved commands of one train at time `t` (s since the episode's start), held
    for the control step of `dt` s that follows: `Mcmd` the commanded torque per wheel of
    axle 1 and 2 (N m), `mag` the magnet command per section (> 0 lower); writes `M_out`
    (2) and `mag_out` (4, 0 or 1). `AF` the packed faults (:func:`pack_actuator_faults`),
    their state updated: call once per control step, in time order (copy AF to branch a
    look-ahead). The faults act in their rows' order."""
    M_out[0], M_out[1] = Mcmd[0], Mcmd[1]
    for k in range(4):
        mag_out[k] = 1.0 if mag[k] > 0.0 else 0.0
    for j in range(AF.shape[0]):
        tg = int(AF[j, A_TARGET])
        if tg < 0:
            continue
        kind = int(AF[j, A_KIND])
        start = AF[j, A_START]
        on = t >= start - 1e-9
        if on:
            AF[j, A_ON] = 1.0
        if tg < 2:  # an axle's torque
            x = M_out[tg]
            y = x
            if on:
                last = AF[j, A_LAST]
                if kind == K_LOST:
                    y = 0.0
                elif kind == K_REDUCED:
                    y = AF[j, A_P1] * x
                elif kind == K_HELD:
                    y = last
                elif kind == K_SLOWED:
                    d = AF[j, A_P1] * dt
                    y = last + min(max(x - last, -d), d)
            AF[j, A_LAST] = y
            M_out[tg] = y
        else:  # the magnet's sections
            for k in range(4):
                down = mag_out[k] > 0.0
                if not down:
                    AF[j, A_SEC + k] = -1.0
                elif AF[j, A_SEC + k] < 0.0:
                    AF[j, A_SEC + k] = t
                if on and down:
                    since = AF[j, A_SEC + k]
                    before = since < start - 1e-9
                    if kind == K_FAILS:
                        down = before
                    elif kind == K_LATE:
                        down = before or t >= since + AF[j, A_P1] - 1e-9
                    else:  # drops off
                        down = False
                mag_out[k] = 1.0 if down else 0.0
