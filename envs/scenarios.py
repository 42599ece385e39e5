"""Braking scenarios: validated configs merged over defaults (highway-env style).

A scenario fixes the train, the track and the rail: trailing mass, slope, rail condition
(and up to 3 sections of other rail along the braking path), initial speed, curve radius,
and whether the magnetic device is fitted. How the train is braked is not part of it: the
env's actions, or a controller given to `envs.simulate.simulate` (the paper's fixed programs
are `envs.simulate.PAPER_PROGRAMS`).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, fields
from dataclasses import replace as dc_replace
from typing import Any, Mapping

import numpy as np

from .physics.params import (MAX_RAIL_SECTIONS, RAIL_CONDITIONS, SLOPE_RANGE_PERMILLE, Adhesion,
                             RailSection, TrainParams, check_number, check_rail_sections,
                             validate)

from .rules import BRAKING_PATH_LIMIT_M  # noqa: F401  (kept importable from here)

DEFAULT_CONFIG: dict[str, Any] = {
    "mass_t": 58.0,  # trailing car-string mass, t (the locomotive's 10.2 t come on top)
    "slope_permille": 35.0,  # downhill gradient, per mille, 0..50
    "rail": "dirty",  # rail condition name, or a dict of Adhesion fields
    "speed_m_s": 3.0,  # initial speed, m/s
    "curve_radius_m": math.inf,  # m; inf = straight track
    "device_available": True,  # the magnetic rail device is fitted
    "load_transfer": True,  # the locomotive body pitches and moves load between the axles
    "thrust_angle_deg": 45.0,  # the device's thrust angle gamma, deg, (0, 90) (an assumption)
    # up to 3 stretches of other rail along the braking path, sorted and apart: a list of
    # {"start_m": m, "end_m": m, "rail": name or dict}, metres from the head axle's place at
    # t = 0; outside them `rail` applies. Empty: none
    "rail_sections": (),
}
#: the keys of one rail section
RAIL_SECTION_KEYS = ("start_m", "end_m", "rail")
#: fields of a braking program, not of a scenario: a clear error names them
CONTROLLER_FIELDS = ("torque_nm", "magnet")

SPEED_RANGE_M_S = (0.1, 10.0)
MASS_RANGE_T = (0.0, 500.0)


@dataclass(frozen=True)
class Scenario:
    """One validated braking scenario; build with :func:`make_scenario`."""

    name: str
    mass_t: float
    slope_permille: float
    rail: str | tuple[tuple[str, float], ...]
    speed_m_s: float
    curve_radius_m: float
    device_available: bool
    load_transfer: bool
    thrust_angle_deg: float
    #: (start_m, end_m, rail) per section, the rail normalised as `rail` is
    rail_sections: tuple[tuple[float, float, str | tuple[tuple[str, float], ...]], ...] = ()

    def adhesion(self) -> Adhesion:
        return _adhesion(self.rail)

    def sections(self) -> tuple[RailSection, ...]:
        """The rail sections as model parameters."""
        return tuple(RailSection(a, b, _adhesion(r)) for a, b, r in self.rail_sections)

    def params(self, base: TrainParams | None = None) -> TrainParams:
        """The full model parameters of this scenario."""
        base = base or TrainParams()
        p = base.replace(
            track={"slope_permille": self.slope_permille, "curve_radius_m": self.curve_radius_m},
            cars={"mass_kg": self.mass_t * 1000.0},
            loco={"load_transfer": self.load_transfer},
            magnet={"thrust_angle_deg": self.thrust_angle_deg},
        )
        p = dc_replace(p, adhesion=self.adhesion(), rail_sections=self.sections())
        validate(p)
        return p

    def config(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("name")
        d["rail"] = _rail_config(self.rail)
        d["rail_sections"] = [{"start_m": a, "end_m": b, "rail": _rail_config(r)}
                              for a, b, r in self.rail_sections]
        return d


def _adhesion(rail: str | tuple[tuple[str, float], ...]) -> Adhesion:
    """The Polach law of a normalised rail (a condition name or sorted (field, value) pairs)."""
    if isinstance(rail, str):
        return RAIL_CONDITIONS[rail]
    return Adhesion(**dict(rail))


def _rail_config(rail: str | tuple[tuple[str, float], ...]) -> str | dict[str, float]:
    """A normalised rail as the config gives it: the name, or a fresh dict."""
    return rail if isinstance(rail, str) else dict(rail)


def _number(key: str, value: Any, lo: float, hi: float, allow_inf: bool = False) -> float:
    return check_number(f"scenario field {key!r}", value, lo, hi, allow_inf=allow_inf)


def _rail(value: Any) -> str | tuple[tuple[str, float], ...]:
    if isinstance(value, str):
        if value not in RAIL_CONDITIONS:
            raise ValueError(f"unknown rail condition {value!r}; known: {sorted(RAIL_CONDITIONS)}")
        return value
    if isinstance(value, Adhesion):
        value = asdict(value)
    if isinstance(value, Mapping):
        known = {f.name for f in fields(Adhesion)}
        bad = set(value) - known
        if bad:
            raise ValueError(f"unknown adhesion field(s) {sorted(bad)}; known: {sorted(known)}")
        ad = Adhesion(**{k: float(v) for k, v in value.items()})
        validate(TrainParams(adhesion=ad))
        return tuple(sorted((k, float(v)) for k, v in value.items()))
    raise TypeError(f"rail must be a condition name or a dict of adhesion parameters, got {value!r}")


_RS = "scenario field 'rail_sections'"


def _rail_sections(value: Any) -> tuple[tuple[float, float, Any], ...]:
    """Normalise and check a list of rail sections ({"start_m", "end_m", "rail"} dicts)."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
        raise TypeError(f"{_RS} must be a list of {{'start_m': m, 'end_m': m, 'rail': name or "
                        f"dict}} sections, got {value!r}")
    if len(value) > MAX_RAIL_SECTIONS:
        raise ValueError(f"{_RS} has {len(value)} sections; at most {MAX_RAIL_SECTIONS} are "
                         f"allowed")
    out = []
    for i, sec in enumerate(value):
        if not isinstance(sec, Mapping):
            raise TypeError(f"{_RS}[{i}] must be a dict with keys {list(RAIL_SECTION_KEYS)}, "
                            f"got {sec!r}")
        bad = sorted(set(sec) - set(RAIL_SECTION_KEYS), key=str)
        if bad:
            raise ValueError(f"{_RS}[{i}] has unknown key(s) {bad}; known: "
                             f"{list(RAIL_SECTION_KEYS)}")
        missing = [k for k in RAIL_SECTION_KEYS if k not in sec]
        if missing:
            raise ValueError(f"{_RS}[{i}] lacks key(s) {missing}; each section is "
                             f"{{'start_m': m, 'end_m': m, 'rail': name or dict}}")
        start = check_number(f"{_RS}[{i}].start_m", sec["start_m"], 0.0)
        end = check_number(f"{_RS}[{i}].end_m", sec["end_m"], 0.0)
        try:
            rail = _rail(sec["rail"])
        except (TypeError, ValueError) as e:
            raise type(e)(f"{_RS}[{i}].rail: {e}") from None
        out.append((start, end, rail))
    # order, overlap and the laws: the model's own check, with the field's name
    check_rail_sections(tuple(RailSection(a, b, _adhesion(r)) for a, b, r in out), _RS)
    return tuple(out)


def reject_controller_fields(config: Mapping[str, Any], what: str = "scenario field") -> None:
    """ValueError naming any braking-program field (torque, magnet) given as a scenario field."""
    for key in config:
        if key in CONTROLLER_FIELDS:
            raise ValueError(
                f"{what} {key!r} is a braking-program field, not part of a scenario: the env's "
                f"actions command the torque and the magnet (envs.simulate takes a controller, "
                f"e.g. FixedProgram)")


def validate_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """Check every field of a (partial) scenario config; returns the normalised values."""
    reject_controller_fields(config)
    out: dict[str, Any] = {}
    for key, value in config.items():
        if key not in DEFAULT_CONFIG:
            raise ValueError(f"unknown scenario field {key!r}; known: {sorted(DEFAULT_CONFIG)}")
        if key == "mass_t":
            out[key] = _number(key, value, *MASS_RANGE_T)
        elif key == "slope_permille":
            out[key] = _number(key, value, *SLOPE_RANGE_PERMILLE)
        elif key == "speed_m_s":
            out[key] = _number(key, value, *SPEED_RANGE_M_S)
        elif key == "curve_radius_m":
            out[key] = _number(key, value, 40.0, 1e6, allow_inf=True)
        elif key == "rail":
            out[key] = _rail(value)
        elif key == "rail_sections":
            out[key] = _rail_sections(value)
        elif key == "thrust_angle_deg":  # an inclined thrust: 0 < gamma < 90 degrees
            out[key] = check_number(f"scenario field {key!r}", value, 0.0, 90.0, strict_lo=True,
                                    strict_hi=True)
        elif key in ("device_available", "load_transfer"):
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"scenario field {key!r} must be a bool, got {value!r}")
            out[key] = bool(value)
    return out


#: the paper's train, in the paper's own model: no load transfer between the axles
_PAPER_TRAIN = {"mass_t": 58.0, "slope_permille": 35.0, "rail": "dirty", "speed_m_s": 3.0,
                "load_transfer": False}
NAMED_SCENARIOS: dict[str, dict[str, Any]] = {
    # The paper's train for both of its stages: 58 t of cars (+ the 10.2 t locomotive),
    # 35 per mille, 3 m/s, dirty rails. The stages differ in the braking program only
    # (envs.simulate.PAPER_PROGRAMS): 1147 N m without (stage 1) and with the device (2).
    "paper-stage1": dict(_PAPER_TRAIN),
    "paper-stage2": dict(_PAPER_TRAIN),
}
SLOPE_SET = tuple(range(0, 55, 5))  # the named set "slopes": 0, 5, ..., 50 per mille
_SLOPE_RE = re.compile(r"^slope-(\d+(?:\.\d+)?)$")


def scenario_names() -> list[str]:
    return sorted(NAMED_SCENARIOS) + [f"slope-{s}" for s in SLOPE_SET]


def make_scenario(name_or_config: str | Mapping[str, Any] | Scenario | None = None,
                  **overrides: Any) -> Scenario:
    """A named scenario (``paper-stage1``, ``paper-stage2``, ``slope-<permille>``) or a
    config dict, merged over :data:`DEFAULT_CONFIG`, then `overrides`; every field validated."""
    if isinstance(name_or_config, Scenario):
        base, name = name_or_config.config(), name_or_config.name
    elif name_or_config is None:
        base, name = {}, "custom"
    elif isinstance(name_or_config, str):
        name = name_or_config
        if name in NAMED_SCENARIOS:
            base = dict(NAMED_SCENARIOS[name])
        elif (m := _SLOPE_RE.match(name)) is not None:
            base = {"slope_permille": float(m.group(1))}
        else:
            raise ValueError(f"unknown scenario {name!r}; known: {scenario_names()}")
    elif isinstance(name_or_config, Mapping):
        base, name = dict(name_or_config), "custom"
    else:
        raise TypeError(f"scenario must be a name, a dict or a Scenario, got {name_or_config!r}")
    cfg = dict(DEFAULT_CONFIG)
    cfg.update(validate_config(DEFAULT_CONFIG))
    cfg.update(validate_config(base))
    cfg.update(validate_config(overrides))
    return Scenario(name=name, **cfg)


#: rail conditions a randomized-rail set draws from, one per episode
RAILS = ("dry", "wet", "dirty", "sanded")
#: named sets: their scenario names, and whether each episode draws its rail from RAILS
#: (True) or keeps the scenario's own rail (False)
SCENARIO_SETS: dict[str, tuple[tuple[str, ...], bool]] = {
    "slopes": (tuple(f"slope-{s}" for s in SLOPE_SET), True),
    "paper": (("paper-stage1", "paper-stage2"), False),
}


def scenario_set(name: str) -> list[Scenario]:
    """A named set of scenarios (SCENARIO_SETS: ``slopes``, ``paper``), or one scenario name."""
    names = SCENARIO_SETS[name][0] if name in SCENARIO_SETS else (name,)
    return [make_scenario(n) for n in names]


def set_randomizes_rail(name: str) -> bool:
    """Whether the set `name` declares a random rail per episode (a named scenario never does)."""
    return name in SCENARIO_SETS and SCENARIO_SETS[name][1]
