"""The benchmark's cases: the suites' draw rules, their seed space and the development set.

A *case* is a scenario config, the env settings of that case and a reset seed. Suite k
draws its cases from ``default_rng(SeedSequence(entropy=BENCHMARK_ENTROPY, spawn_key=(k,)))``,
a seed space apart from training's small integer seeds; within a suite no two cases are
the same (docs/benchmark.md). The seven default suites are SUITES; the opt-in ones,
``fault-sweep`` (a type test: every fault type x target x start x level on a fixed set of
trains) and ``double-faults`` (two independent faults a case), are OPT_IN_SUITES. A suite
``file:PATH`` is the cases of a cases file (:func:`load_cases`, what `minebrake falsify`
writes). Each case with a fault has a fault-free *twin* (the same train, settings and seed
without its faults, :func:`suite_cases`), so that a fault's effect is measured against the
same run without it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from envs.config import DEFAULT_RANDOMIZATION, EnvConfig, sample_config
from envs.scenarios import DEFAULT_CONFIG, RAILS, make_scenario

#: the entropy of the benchmark's seed space (training uses small seeds 0, 1, 2, ...)
BENCHMARK_ENTROPY = 20261214
#: the benchmark's version: what its cases, metrics and rules are. Results of different
#: versions are not comparable, and the leaderboard refuses to rank them together (results without one are version 1).
BENCHMARK_VERSION = 2
SUITES = ("random", "adhesion", "patch", "sensors", "no-device", "faults", "stress")
#: suites run only when named (``--suites``): they are reported apart and not pooled in "all"
OPT_IN_SUITES = ("fault-sweep", "double-faults")
#: every named suite, in the order of their seed spawn keys
ALL_SUITES = SUITES + OPT_IN_SUITES
#: the suites where no sensor fails (a supervisor's isolations there are false alarms)
FAULT_FREE_SUITES = tuple(s for s in SUITES if s != "faults")
#: the suites whose cases carry faults (each case then has a fault-free twin)
FAULT_SUITES = ("faults",) + OPT_IN_SUITES
#: the prefix of a suite that is a cases file
FILE_SUITE = "file:"
#: the format tag of a cases file
CASES_FORMAT = "minebrake-cases"
REFERENCE = "oracle"  # the paired stop distances are against this policy's
DEFAULT_CASES = 100
#: suite draws: Polach parameters (adhesion), the patch (patch), the sensors (sensors)
ADHESION_RANGES = {"mu0": (0.12, 0.6), "A": (0.2, 0.6), "B": (0.1, 1.2), "kA": (0.2, 1.0),
                   "kS": (0.05, 0.5)}
PATCH_START_M = (5.0, 25.0)
PATCH_LENGTH_M = (5.0, 20.0)
SENSOR_NOISE = (0.002, 0.01)
SPEED_SENSOR_BIAS = (-0.03, 0.03)
#: the faults and double-faults suites: the uniform start time of a fault, s
FAULT_START_S = (0.0, 4.0)
#: the fault-sweep's trains: fixed, each with the magnetic device, spanning mass, slope,
#: rail and speed; the oracle stops every one within 40 m, the hardest (100 t at 4.5 m/s on
#: a dirty rail) at 33 m. Each runs with its own reset seed (SWEEP_SEED + its index).
SWEEP_TRAINS: tuple[dict[str, Any], ...] = tuple(
    {"mass_t": m, "slope_permille": s, "rail": r, "speed_m_s": v, "device_available": True}
    for m, s, r, v in ((58.0, 35.0, "dirty", 3.0), (40.0, 10.0, "dry", 3.0),
                       (80.0, 20.0, "wet", 3.5), (120.0, 15.0, "sanded", 2.5),
                       (30.0, 45.0, "wet", 4.0), (100.0, 5.0, "dirty", 4.5),
                       (200.0, 10.0, "sanded", 2.0), (60.0, 25.0, "wet", 2.5),
                       (45.0, 0.0, "dirty", 3.5), (25.0, 20.0, "dirty", 2.0),
                       (150.0, 20.0, "dry", 2.5), (70.0, 30.0, "sanded", 3.5)))
SWEEP_SEED = 20261225
#: the fault-sweep runs each fault type on at least this many of its trains, and on more
#: until the type has at least SWEEP_MIN_CASES cases (at most every train)
SWEEP_MIN_TRAINS = 3
SWEEP_MIN_CASES = 36
#: the stress suite draws each sensor parameter from this share of its typical range at the
#: harsh end (envs.sensors.SENSOR_PARAMETERS)
STRESS_SHARE = 0.25


@dataclass
class Case:
    """One benchmark case: a scenario config, its env settings and a reset seed."""

    suite: str
    index: int
    config: dict[str, Any]
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    #: a fault-free twin of the suite's fault cases (run only to compare against)
    twin: bool = False
    #: a fault case's twin: its id (set by :func:`suite_cases`)
    twin_id: str = ""

    @property
    def id(self) -> str:
        return f"{self.suite}-{'twin-' if self.twin else ''}{self.index:03d}"

    @property
    def faults(self) -> list[dict[str, Any]]:
        """The case's sensor and actuator faults (dicts as the env takes them)."""
        return [*(self.env_kwargs.get("sensor_faults") or []),
                *(self.env_kwargs.get("actuator_faults") or [])]

    def key(self) -> str:
        """What makes two cases the same (the scenario and the env settings)."""
        return json.dumps([self.config, self.env_kwargs], sort_keys=True, default=str)


def suite_seed_sequence(suite: str) -> np.random.SeedSequence:
    """The seed sequence of a suite's draws."""
    return np.random.SeedSequence(entropy=BENCHMARK_ENTROPY,
                                  spawn_key=(ALL_SUITES.index(suite),))


def missing_feature(suite: str) -> str | None:
    """What the env still lacks for `suite` (None when it can run)."""
    if suite == "patch" and "rail_sections" not in DEFAULT_CONFIG:
        return "the scenario field 'rail_sections' (envs.scenarios.DEFAULT_CONFIG)"
    settings = {f.name for f in fields(EnvConfig)}
    for name, field_ in (("sensors", "speed_sensor_bias"), ("faults", "sensor_faults"),
                         ("stress", "sensors"), ("fault-sweep", "sensor_faults"),
                         ("double-faults", "sensor_faults")):
        if suite == name and field_ not in settings:
            return f"the env setting {field_!r} (envs.config.EnvConfig)"
    return None


def check_suites(suites: Sequence[str]) -> list[str]:
    """The suite names, deduplicated in order; ValueError for an unknown or unavailable one.
    ``file:PATH`` names a cases file (:func:`load_cases`, read here to fail early)."""
    if isinstance(suites, str) or not suites:
        raise ValueError(f"suites must be a non-empty list of names from {list(ALL_SUITES)}")
    out = list(dict.fromkeys(suites))
    for s in out:
        if s.startswith(FILE_SUITE):
            load_cases(s[len(FILE_SUITE):])
            continue
        if s not in ALL_SUITES:
            raise ValueError(f"unknown suite {s!r}; known: {', '.join(ALL_SUITES)} (or "
                             f"{FILE_SUITE}PATH, a cases file)")
        need = missing_feature(s)
        if need:
            ready = [x for x in SUITES if missing_feature(x) is None]
            raise ValueError(f"suite {s!r} needs {need}, which this version of envs does not "
                             f"have yet; run the others with --suites {' '.join(ready)}")
    return out


def stress_sensors(rng: np.random.Generator) -> dict[str, float]:
    """The sensor parameters of one stress case: each drawn uniformly from the STRESS_SHARE of
    its typical range at the harsh end (a signed bias at either end)."""
    from envs.sensors import SENSOR_PARAMETERS

    out: dict[str, float] = {}
    for name, p in SENSOR_PARAMETERS.items():
        lo, hi = p.typical
        span = STRESS_SHARE * (hi - lo)
        if lo < 0.0 < hi:  # a signed bias: harsh at both ends
            v = float(rng.uniform(hi - span, hi)) * (1.0 if rng.random() < 0.5 else -1.0)
        elif p.harsh == "hi":
            v = float(rng.uniform(hi - span, hi))
        else:
            v = float(rng.uniform(lo, lo + span))
        out[name] = float(round(v)) if name == "wheel_teeth" else v
    return out


def random_fault(rng: np.random.Generator) -> tuple[str, dict[str, Any]]:
    """One faults-suite fault: its env setting and dict. A fault type uniformly of every one
    the env accepts (`fault_space.available_types`: the sensor kinds, the common-cause
    groups, the actuator faults), a target of it uniformly, a start in FAULT_START_S and each
    parameter uniformly on its range (log-uniform magnitudes, slow and fast, either sign)."""
    from .fault_space import random_fault as draw

    return draw(rng, FAULT_START_S)


def add_fault(env_kwargs: dict[str, Any], key: str, spec: Mapping[str, Any]) -> None:
    """Append one fault to the env settings' list `key` (sensor_faults, actuator_faults)."""
    env_kwargs[key] = [*(env_kwargs.get(key) or []), dict(spec)]


def double_fault(rng: np.random.Generator) -> dict[str, Any]:
    """The env settings of a double-faults case: two faults drawn as the faults suite's,
    independently, on different targets (a second draw on a target of the first is drawn
    again), each with its own start."""
    from .fault_space import fault_targets

    env_kwargs: dict[str, Any] = {}
    key, first = random_fault(rng)
    add_fault(env_kwargs, key, first)
    while True:
        key2, second = random_fault(rng)
        if not fault_targets(first) & fault_targets(second):
            add_fault(env_kwargs, key2, second)
            return env_kwargs


def _draw(suite: str, rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, Any]]:
    """One case's scenario config (not yet validated) and env settings."""
    cfg = sample_config(rng, DEFAULT_RANDOMIZATION)  # mass, slope, rail, speed, device
    env_kwargs: dict[str, Any] = {}
    if suite == "adhesion":
        cfg["rail"] = {k: float(rng.uniform(*r)) for k, r in ADHESION_RANGES.items()}
    elif suite == "patch":
        start = float(rng.uniform(*PATCH_START_M))
        end = start + float(rng.uniform(*PATCH_LENGTH_M))
        others = [r for r in RAILS if r != cfg["rail"]]
        cfg["rail_sections"] = [{"start_m": start, "end_m": end,
                                 "rail": others[int(rng.integers(len(others)))]}]
    elif suite == "sensors":
        env_kwargs = {"sensor_noise": float(rng.uniform(*SENSOR_NOISE)),
                      "speed_sensor_bias": float(rng.uniform(*SPEED_SENSOR_BIAS))}
    elif suite == "no-device":
        cfg["device_available"] = False
    elif suite == "faults":
        add_fault(env_kwargs, *random_fault(rng))
    elif suite == "double-faults":
        env_kwargs = double_fault(rng)
    elif suite == "stress":
        env_kwargs = {"sensors": stress_sensors(rng)}
    return cfg, env_kwargs


def make_cases(suite: str, n: int = DEFAULT_CASES) -> list[Case]:
    """The first `n` distinct cases of `suite` (the same on every call and in every process).
    The fault-sweep is a fixed grid and a cases file holds its cases: both ignore `n`."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"cases must be a positive int, got {n!r}")
    check_suites([suite])
    if suite.startswith(FILE_SUITE):
        return load_cases(suite[len(FILE_SUITE):])
    if suite == "fault-sweep":
        return sweep_cases()
    rng = np.random.default_rng(suite_seed_sequence(suite))
    cases: list[Case] = []
    seen: set[str] = set()
    for _ in range(100 * n):  # continuous draws: a repeat is (almost) impossible
        cfg, env_kwargs = _draw(suite, rng)
        seed = int(rng.integers(2**31 - 1))
        case = Case(suite, len(cases), make_scenario(cfg).config(), env_kwargs, seed)
        if case.key() in seen:
            continue
        seen.add(case.key())
        cases.append(case)
        if len(cases) == n:
            return cases
    raise RuntimeError(f"suite {suite!r}: could not draw {n} distinct cases")


def sweep_trains(ft: Any) -> int:
    """How many of SWEEP_TRAINS the fault-sweep runs fault type `ft` on: at least
    SWEEP_MIN_TRAINS, and enough for SWEEP_MIN_CASES cases (at most all of them)."""
    from .fault_space import SWEEP_STARTS_S

    combos = sum(len(ft.sweep_levels(t)) for t in ft.targets) * len(SWEEP_STARTS_S)
    return min(len(SWEEP_TRAINS), max(SWEEP_MIN_TRAINS, -(-SWEEP_MIN_CASES // combos)))


def sweep_cases() -> list[Case]:
    """The fault-sweep, a type test: every available fault type x target x start
    (SWEEP_STARTS_S) x level (its sweep levels) on the first `sweep_trains` of SWEEP_TRAINS,
    ordered by train, then type, target, start and level. A train's cases share its seed."""
    from .fault_space import SWEEP_STARTS_S as starts
    from .fault_space import available_types, fault_spec

    cases: list[Case] = []
    types = available_types()
    for j, train in enumerate(SWEEP_TRAINS):
        cfg = make_scenario(train).config()
        for ft in types:
            if j >= sweep_trains(ft):
                continue
            for target in ft.targets:
                for start in starts:
                    for level in ft.sweep_levels(target):
                        env_kwargs: dict[str, Any] = {}
                        add_fault(env_kwargs, *fault_spec(ft, target, start, dict(level)))
                        cases.append(Case("fault-sweep", len(cases), cfg, env_kwargs,
                                          SWEEP_SEED + j))
    return cases


def twin_of(case: Case, index: int) -> Case:
    """The fault-free twin of `case`: the same train, env settings and seed, no faults."""
    kw = {k: v for k, v in case.env_kwargs.items() if k not in ("sensor_faults",
                                                                  "actuator_faults")}
    return Case(case.suite, index, case.config, kw, case.seed, twin=True)


def with_twins(cases: Sequence[Case]) -> list[Case]:
    """`cases`, each fault case with its twin's id, and after them the twins: one per
    distinct (suite, train, settings, seed) among the fault cases, so that the fault-sweep's
    cases on one train share one twin."""
    out: list[Case] = []
    twins: dict[tuple[str, str, int], Case] = {}
    for c in cases:
        if not c.faults or c.twin:
            out.append(c)
            continue
        t = twin_of(c, 0)
        key = (c.suite, t.key(), c.seed)
        if key not in twins:
            twins[key] = replace(t, index=sum(tw.suite == c.suite for tw in twins.values()))
        out.append(replace(c, twin_id=twins[key].id))
    return out + list(twins.values())


def suite_cases(suites: Sequence[str], n: int = DEFAULT_CASES) -> list[Case]:
    """Every case the benchmark runs on `suites`: each suite's `n` cases (:func:`make_cases`)
    with the fault cases' twins (:func:`with_twins`)."""
    return with_twins([c for s in check_suites(suites) for c in make_cases(s, n)])


def case_dict(case: Case) -> dict[str, Any]:
    """One case as a cases file holds it."""
    return {"suite": case.suite, "index": case.index, "config": case.config,
            "env_kwargs": case.env_kwargs, "seed": case.seed}


def save_cases(cases: Sequence[Case], path: str | os.PathLike,
               meta: Mapping[str, Any] | None = None,
               notes: Sequence[Mapping[str, Any]] | None = None) -> Path:
    """Write `cases` as a cases file (atomically): ``{"format", "benchmark_version", "meta",
    "cases": [{suite, index, config, env_kwargs, seed[, note]}]}``; `notes`: per case, what
    to keep beside it (the falsifier's findings)."""
    from ..files import atomic_write

    rows = [case_dict(c) for c in cases]
    for r, note in zip(rows, notes or []):
        r["note"] = dict(note)
    data = {"format": CASES_FORMAT, "benchmark_version": BENCHMARK_VERSION,
            "meta": dict(meta or {}), "cases": rows}
    return atomic_write(path, json.dumps(data, indent=1, default=float) + "\n")


def load_cases(path: str | os.PathLike) -> list[Case]:
    """The cases of a cases file (:func:`save_cases`), exactly as written: the benchmark
    reruns them with their configs, env settings and seeds. ValueError naming the file and
    what is wrong with it."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(2, "No such cases file", str(p)) from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != CASES_FORMAT \
            or not isinstance(data.get("cases"), list):
        raise ValueError(f"{p}: not a cases file (it needs 'format': {CASES_FORMAT!r} and a "
                         "list 'cases', as minebrake falsify writes them)")
    if not data["cases"]:
        raise ValueError(f"{p}: holds no cases")
    settings = {f.name for f in fields(EnvConfig) if f.init}
    out: list[Case] = []
    for i, c in enumerate(data["cases"]):
        need = [k for k in ("suite", "index", "config", "env_kwargs", "seed")
                if not isinstance(c, dict) or k not in c]
        if need:
            raise ValueError(f"{p}: case {i} lacks {', '.join(need)}")
        bad = sorted(set(c["env_kwargs"]) - settings)
        if bad:
            raise ValueError(f"{p}: case {i} has unknown env setting(s) {bad}")
        if isinstance(c["seed"], bool) or not isinstance(c["seed"], int) or c["seed"] < 0:
            raise ValueError(f"{p}: case {i} seed must be an int >= 0, got {c['seed']!r}")
        try:
            make_scenario(c["config"])
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{p}: case {i}: {exc}") from None
        out.append(Case(str(c["suite"]), int(c["index"]), dict(c["config"]),
                        dict(c["env_kwargs"]), int(c["seed"])))
    ids = [c.id for c in out]
    dup = sorted({x for x in ids if ids.count(x) > 1})
    if dup:
        raise ValueError(f"{p}: case id(s) {dup} given twice")
    return out


#: the development set's generator entropy: the same suites, drawn apart from the
#: benchmark (its own seeds), on which the controllers are tuned and chosen
DEVELOPMENT_ENTROPY = 777


def development_cases(n: int = DEFAULT_CASES, suites: Sequence[str] = SUITES) -> list[Case]:
    """`n` draws per suite of the development set: each suite's draw rule, from
    ``np.random.default_rng([DEVELOPMENT_ENTROPY, k])`` (k: the suite's index) instead of the
    benchmark's seed sequence, so that tuning and choosing never touch the held-out cases."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"cases must be a positive int, got {n!r}")
    out: list[Case] = []
    for suite in check_suites(list(suites)):
        rng = np.random.default_rng([DEVELOPMENT_ENTROPY, ALL_SUITES.index(suite)])
        for i in range(n):
            cfg, env_kwargs = _draw(suite, rng)
            out.append(Case(suite, i, make_scenario(cfg).config(), env_kwargs,
                            int(rng.integers(2**31 - 1))))
    return out


def feasible_development_cases(n: int = DEFAULT_CASES, suites: Sequence[str] = SUITES
                                ) -> list[tuple[Case, float]]:
    """The oracle-feasible cases among the development set's `n` draws per suite of
    `suites`, each with the oracle's stop distance (m): what `tune-slip` (the fault-free
    suites) and bench/dev_set.py score against."""
    from agents.baselines import run_oracle_kernel

    out = []
    for case in development_cases(n, suites):
        ref = run_oracle_kernel(make_scenario(case.config))
        if ref.success:
            out.append((case, float(ref.distance_m)))
    return out
