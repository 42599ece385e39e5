"""The benchmark's cases: the seven suites' draw rules, their seed space and the development set.

A *case* is a scenario config, the env settings of that case and a reset seed. Suite k
draws its cases from ``default_rng(SeedSequence(entropy=BENCHMARK_ENTROPY, spawn_key=(k,)))``,
a seed space apart from training's small integer seeds; within a suite no two cases are
the same (docs/benchmark.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, fields
from typing import Any, Sequence

import numpy as np

from envs.config import DEFAULT_RANDOMIZATION, EnvConfig, sample_config
from envs.scenarios import DEFAULT_CONFIG, RAILS, make_scenario

#: the entropy of the benchmark's seed space (training uses small seeds 0, 1, 2, ...)
BENCHMARK_ENTROPY = 20261214
#: the benchmark's version: what its cases, metrics and rules are. Results of different
#: versions are not comparable, and the leaderboard refuses to rank them together (results without one are version 1).
BENCHMARK_VERSION = 1
SUITES = ("random", "adhesion", "patch", "sensors", "no-device", "faults", "stress")
#: the suites where no sensor fails (a supervisor's isolations there are false alarms)
FAULT_FREE_SUITES = tuple(s for s in SUITES if s != "faults")
REFERENCE = "oracle"  # the paired stop distances are against this policy's
DEFAULT_CASES = 100
#: suite draws: Polach parameters (adhesion), the patch (patch), the sensors (sensors)
ADHESION_RANGES = {"mu0": (0.12, 0.6), "A": (0.2, 0.6), "B": (0.1, 1.2), "kA": (0.2, 1.0),
                   "kS": (0.05, 0.5)}
PATCH_START_M = (5.0, 25.0)
PATCH_LENGTH_M = (5.0, 20.0)
SENSOR_NOISE = (0.002, 0.01)
SPEED_SENSOR_BIAS = (-0.03, 0.03)
#: the faults suite: the uniform start time of the fault, s
FAULT_START_S = (0.0, 4.0)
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

    @property
    def id(self) -> str:
        return f"{self.suite}-{self.index:03d}"

    def key(self) -> str:
        """What makes two cases the same (the scenario and the env settings)."""
        return json.dumps([self.config, self.env_kwargs], sort_keys=True, default=str)


def suite_seed_sequence(suite: str) -> np.random.SeedSequence:
    """The seed sequence of a suite's draws."""
    return np.random.SeedSequence(entropy=BENCHMARK_ENTROPY, spawn_key=(SUITES.index(suite),))


def missing_feature(suite: str) -> str | None:
    """What the env still lacks for `suite` (None when it can run)."""
    if suite == "patch" and "rail_sections" not in DEFAULT_CONFIG:
        return "the scenario field 'rail_sections' (envs.scenarios.DEFAULT_CONFIG)"
    settings = {f.name for f in fields(EnvConfig)}
    for name, field_ in (("sensors", "speed_sensor_bias"), ("faults", "sensor_faults"),
                         ("stress", "sensors")):
        if suite == name and field_ not in settings:
            return f"the env setting {field_!r} (envs.config.EnvConfig)"
    return None


def check_suites(suites: Sequence[str]) -> list[str]:
    """The suite names, deduplicated in order; ValueError for an unknown or unavailable one."""
    if isinstance(suites, str) or not suites:
        raise ValueError(f"suites must be a non-empty list of names from {list(SUITES)}")
    out = list(dict.fromkeys(suites))
    for s in out:
        if s not in SUITES:
            raise ValueError(f"unknown suite {s!r}; known: {', '.join(SUITES)}")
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


def random_fault(rng: np.random.Generator) -> dict[str, Any]:
    """One faults-suite fault: a kind and a sensor channel uniformly, a start in
    FAULT_START_S, the kind's default parameters with a random sign (drift, spikes) or mode
    (intermittent): `envs.sensors.draw_fault`."""
    from envs.sensors import SENSOR_CHANNELS, draw_fault, fault_randomization

    spec = fault_randomization({"start_s": FAULT_START_S}, SENSOR_CHANNELS)
    return draw_fault(rng, spec, SENSOR_CHANNELS).as_dict()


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
        env_kwargs = {"sensor_faults": [random_fault(rng)]}
    elif suite == "stress":
        env_kwargs = {"sensors": stress_sensors(rng)}
    return cfg, env_kwargs


def make_cases(suite: str, n: int = DEFAULT_CASES) -> list[Case]:
    """The first `n` distinct cases of `suite` (the same on every call and in every process)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"cases must be a positive int, got {n!r}")
    check_suites([suite])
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
        rng = np.random.default_rng([DEVELOPMENT_ENTROPY, SUITES.index(suite)])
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
