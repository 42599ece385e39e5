"""The benchmark's metrics: per suite and policy, from the episode rows.

Success on the oracle-feasible cases, the stop distance paired against the oracle's on the
cases both stop, mean stop distance, lock-time share and magnet-on time, with 95 % bootstrap
intervals over cases for success and the paired ratio; the longest run; and for a supervised
controller (`agents.supervisor`) the share of the faults it isolated (dead and stuck ones
within 0.5 s) and its false alarms (docs/benchmark.md).
"""

from __future__ import annotations

import csv
import os
from typing import Any, Mapping, Sequence

import numpy as np

from .cases import REFERENCE

#: the dead and stuck faults must be isolated within this, s (docs/benchmark.md)
DETECTION_S = 0.5
#: the learned controller's targets, on every suite (docs/benchmark.md)
TARGET_SUCCESS = 0.99
TARGET_STOP_VS_ORACLE = 0.03
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261215
CI_LEVEL = 0.95


def _pct(v: float | None, signed: bool = False) -> str:
    return "-" if v is None else (f"{100 * v:+.1f} %" if signed else f"{100 * v:.1f} %")


def bootstrap_ci(values: Sequence[float], resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED, level: float = CI_LEVEL) -> list[float] | None:
    """Percentile bootstrap interval of the mean (resampling the values); None if empty."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return None
    idx = np.random.default_rng(seed).integers(0, v.size, size=(resamples, v.size))
    lo, hi = np.quantile(v[idx].mean(axis=1), [(1 - level) / 2, (1 + level) / 2])
    return [float(lo), float(hi)]


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def suite_metrics(rows: Sequence[Mapping[str, Any]], ref: Mapping[str, Mapping[str, Any]]
                  ) -> dict[str, Any]:
    """The metrics of one policy's episodes; `ref` maps a case id to the oracle's episode."""
    feas = [r for r in rows if r["feasible"]]
    success = [float(r["success"]) for r in feas]
    pairs = [(r["stop_distance_m"], ref[r["case"]]["stop_distance_m"]) for r in rows
             if r["success"] and ref[r["case"]]["success"]]
    ratio = [d / d_ref - 1.0 for d, d_ref in pairs]
    return {
        "cases": len(rows), "feasible_cases": len(feas),
        "feasible_success_rate": _mean(success), "feasible_success_ci": bootstrap_ci(success),
        "feasible_lockups": sum(r["lock_time_share"] > 0 for r in feas),
        "paired_cases": len(pairs), "paired_stop_ratio": _mean(ratio),
        "paired_stop_ratio_ci": bootstrap_ci(ratio),
        "paired_mean_stop_m": _mean([d for d, _ in pairs]),
        "reference_mean_stop_m": _mean([d for _, d in pairs]),
        "success_rate": _mean([float(r["success"]) for r in rows]),
        "lock_time_share": _mean([r["lock_time_share"] for r in rows]),
        "magnet_on_s": _mean([r["magnet_on_s"] for r in rows]),
        "longest_run_m": max((d for d in (r["stop_distance_m"] if r["stop_distance_m"] is not None
                                          else r.get("distance_m") for r in rows)
                              if d is not None), default=None),
        **supervision_metrics(rows),
    }


#: the fault kinds that the detection target covers (isolated within DETECTION_S)
CRITICAL_FAULTS = ("dead", "stuck")


def supervision_metrics(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """A supervised policy's detection and false alarms (None for a bare one): of the faults
    that began, the share isolated at all and the dead and stuck ones isolated within
    DETECTION_S, the mean and largest time to isolate; of the fault-free cases, the share
    with an isolation (a false alarm); the cases where the fallback ran."""
    sup = [r for r in rows if r.get("supervised")]
    none = {"detection_rate": None, "critical_faults": 0, "critical_detected": None,
            "critical_detection_rate": None, "detection_mean_s": None, "detection_max_s": None,
            "false_alarm_cases": None, "fault_free_cases": 0, "false_alarm_rate": None,
            "fallback_cases": None}
    if not sup:
        return none
    active = [r for r in sup if r.get("fault_kind") and r.get("fault_active")]
    found = [r for r in active if r["detection_s"] not in ("", None)]
    crit = [r for r in active if r["fault_kind"] in CRITICAL_FAULTS]
    crit_ok = [r for r in crit if r["detection_s"] not in ("", None)
               and float(r["detection_s"]) <= DETECTION_S + 1e-9]
    lat = [float(r["detection_s"]) for r in found]
    free = [r for r in sup if not r.get("fault_kind")]
    alarms = [r for r in free if r["false_alarm"]]
    return {"detection_rate": len(found) / len(active) if active else None,
            "critical_faults": len(crit), "critical_detected": len(crit_ok),
            "critical_detection_rate": len(crit_ok) / len(crit) if crit else None,
            "detection_mean_s": _mean(lat), "detection_max_s": max(lat, default=None),
            "false_alarm_cases": len(alarms), "fault_free_cases": len(free),
            "false_alarm_rate": len(alarms) / len(free) if free else None,
            "fallback_cases": sum(bool(r["fallback"]) for r in sup)}


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """{suite: {policy: metrics}}, plus the suite ``all`` over every case."""
    suites = list(dict.fromkeys(r["suite"] for r in rows)) + ["all"]
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    ref = {r["case"]: r for r in rows if r["policy"] == REFERENCE}
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for s in suites:
        in_s = [r for r in rows if s in ("all", r["suite"])]
        out[s] = {p: suite_metrics([r for r in in_s if r["policy"] == p], ref) for p in policies}
    return out


def paired_stop_against(rows: Sequence[Mapping[str, Any]], policy: str, against: str,
                        suite: str = "all") -> tuple[float | None, int]:
    """The mean of stop / stop of `against` - 1 over the feasible cases of `suite` that both
    stop within the limit, and their number. Two policies on the same cases: the benchmark's
    stop vs oracle pairs each one with the oracle on the cases *it* stops."""
    by_case: dict[str, dict[str, Mapping[str, Any]]] = {}
    for r in rows:
        if suite in ("all", r["suite"]) and r["policy"] in (policy, against):
            by_case.setdefault(r["case"], {})[r["policy"]] = r
    ratios = [v[policy]["stop_distance_m"] / v[against]["stop_distance_m"] - 1.0
              for v in by_case.values() if policy in v and against in v
              and v[policy]["feasible"] and v[policy]["success"] and v[against]["success"]]
    return _mean(ratios), len(ratios)


def target_misses(summary: Mapping[str, Mapping[str, Mapping[str, Any]]],
                  rows: Sequence[Mapping[str, Any]], policy: str, against: str = "slip"
                  ) -> list[str]:
    """Issue 11's targets that `policy` misses, one line each (empty: it meets them all). On
    every suite: success on the feasible cases >= TARGET_SUCCESS and >= `against`'s; a mean
    stop shorter than `against`'s (paired) and within TARGET_STOP_VS_ORACLE of the oracle's;
    no lock-up on a feasible case."""
    misses = []
    for suite in (s for s in summary if s != "all"):
        m, a = summary[suite][policy], summary[suite][against]
        rate, base = m["feasible_success_rate"], a["feasible_success_rate"]
        if rate is not None and rate < TARGET_SUCCESS:
            misses.append(f"{suite}: success {_pct(rate)} < {_pct(TARGET_SUCCESS)}")
        if rate is not None and base is not None and rate < base:
            misses.append(f"{suite}: success {_pct(rate)} < {against}'s {_pct(base)}")
        paired, n = paired_stop_against(rows, policy, against, suite)
        if paired is not None and paired >= 0.0:
            misses.append(f"{suite}: stop {100 * paired:+.2f} % against {against}'s ({n} cases)")
        stop = m["paired_stop_ratio"]
        if stop is not None and stop > TARGET_STOP_VS_ORACLE:
            misses.append(f"{suite}: stop {100 * stop:+.2f} % past the oracle's "
                          f"> {100 * TARGET_STOP_VS_ORACLE:.0f} %")
        if m["feasible_lockups"]:
            misses.append(f"{suite}: {m['feasible_lockups']} lock-ups on feasible cases")
    return misses


def read_episodes(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The rows of an ``episodes.csv`` a benchmark wrote, with their types back (what
    :func:`summarize` and :func:`paired_stop_against` read)."""
    def number(v: str) -> float | None:
        return float(v) if v != "" else None

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in ("feasible", "success", "stopped"):
            if r[k] not in ("True", "False"):
                raise ValueError(f"{path}: {k} must be True or False, got {r[k]!r}")
            r[k] = r[k] == "True"
        for k in ("stop_distance_m", "distance_m", "lock_time_share", "magnet_on_s",
                  "fault_start_s", "detection_s", "timer_s"):
            if k in r:
                r[k] = number(r[k])
        for k in ("fault_active", "supervised", "false_alarm", "fallback"):
            if k in r:
                r[k] = r[k] == "True"
    return rows
