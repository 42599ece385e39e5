"""The benchmark's metrics: per suite and policy, from the episode rows.

Success on the oracle-feasible cases, the stop distance paired against the oracle's on the
cases both stop, mean stop distance, lock-time share and magnet-on time, with 95 % bootstrap
intervals over cases for success and the paired ratio; the worst case beside the means (the
95th percentile and the largest distance travelled, stopped or not; the runs to the cap);
on fault cases the stops kept (the fault-free twin stops with KEEP_MARGIN_M to spare, and
the faulty run stops too); and for a supervised controller (`agents.supervisor`) the share
of the faults it isolated (dead and stuck ones within 0.5 s), the time to isolate, its false
alarms and wrong isolations, the actuator faults it noticed and its time in the fallback
(docs/benchmark.md). Per fault type, :func:`kind_summary`.
"""

from __future__ import annotations

import csv
import os
from typing import Any, Mapping, Sequence

import numpy as np

from .cases import OPT_IN_SUITES, REFERENCE

#: the dead and stuck faults must be isolated within this, s (docs/benchmark.md)
DETECTION_S = 0.5
#: the learned controller's targets, on every suite (docs/benchmark.md)
TARGET_SUCCESS = 0.99
TARGET_STOP_VS_ORACLE = 0.03
#: a stop is kept when the fault-free twin stops this far inside the 40 m and the faulty
#: run stops too, m (the falsifier's default margin)
KEEP_MARGIN_M = 4.0
#: the episode ends where a train runs this far: the 40 m and the env's overshoot margin
#: (envs.rules.BRAKING_PATH_LIMIT_M + envs.config.EnvConfig.overshoot_margin_m), m; such a
#: run ends with the end reason "overshoot"
CAP_END_REASON = "overshoot"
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


def _is_set(v: Any) -> bool:
    return v not in ("", None)


def _twin_kept(rows: Sequence[Mapping[str, Any]], twins: Mapping[str, Mapping[str, Any]]
               ) -> tuple[int, int]:
    """(stops kept, cases): of the fault cases whose twin (in `twins`, by case id) succeeds
    with KEEP_MARGIN_M to spare, those whose faulty run succeeds too."""
    from envs.rules import BRAKING_PATH_LIMIT_M

    base = [r for r in rows if _is_set(r.get("twin_case")) and r["twin_case"] in twins
            and twins[r["twin_case"]]["success"]
            and twins[r["twin_case"]]["stop_distance_m"] <= BRAKING_PATH_LIMIT_M - KEEP_MARGIN_M]
    return sum(bool(r["success"]) for r in base), len(base)


def _travelled(r: Mapping[str, Any]) -> float | None:
    d = r.get("distance_m")
    return r.get("stop_distance_m") if d is None else d


def suite_metrics(rows: Sequence[Mapping[str, Any]], ref: Mapping[str, Mapping[str, Any]],
                  twins: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """The metrics of one policy's episodes; `ref` maps a case id to the oracle's episode,
    `twins` a twin's case id to this policy's episode on it (for the stops kept)."""
    feas = [r for r in rows if r["feasible"]]
    success = [float(r["success"]) for r in feas]
    pairs = [(r["stop_distance_m"], ref[r["case"]]["stop_distance_m"]) for r in rows
             if r["success"] and ref[r["case"]]["success"]]
    ratio = [d / d_ref - 1.0 for d, d_ref in pairs]
    travelled = [d for d in map(_travelled, rows) if d is not None]
    stops = [r["stop_distance_m"] for r in rows if r.get("stopped", r["success"])
             and r["stop_distance_m"] is not None]
    kept, kept_of = _twin_kept(rows, twins or {})
    return {
        "cases": len(rows), "feasible_cases": len(feas),
        "feasible_success_rate": _mean(success), "feasible_success_ci": bootstrap_ci(success),
        "feasible_lockups": sum(r["lock_time_share"] > 0 for r in feas),
        # successes where the oracle (the bound) fails: 0 while the oracle is a true bound
        "infeasible_successes": sum(bool(r["success"]) and not r["feasible"] for r in rows),
        "paired_cases": len(pairs), "paired_stop_ratio": _mean(ratio),
        "paired_stop_ratio_ci": bootstrap_ci(ratio),
        "paired_mean_stop_m": _mean([d for d, _ in pairs]),
        "reference_mean_stop_m": _mean([d for _, d in pairs]),
        "success_rate": _mean([float(r["success"]) for r in rows]),
        "lock_time_share": _mean([r["lock_time_share"] for r in rows]),
        "magnet_on_s": _mean([r["magnet_on_s"] for r in rows]),
        "lockup_cases": sum(r["lock_time_share"] > 0 for r in rows),
        "mean_stop_m": _mean(stops),
        "distance_p95_m": float(np.percentile(travelled, 95)) if travelled else None,
        "distance_max_m": max(travelled, default=None),
        "longest_run_m": max(travelled, default=None),
        "cap_runs": sum(r.get("end_reason") == CAP_END_REASON for r in rows),
        "unstopped_runs": sum(not r.get("stopped", r["success"]) for r in rows),
        "stops_kept": kept if kept_of else None, "stops_kept_cases": kept_of,
        "stops_kept_rate": kept / kept_of if kept_of else None,
        **supervision_metrics(rows),
    }


#: the fault kinds that the detection target covers (isolated within DETECTION_S)
CRITICAL_FAULTS = ("dead", "stuck")


def _has_sensor_fault(r: Mapping[str, Any]) -> bool:
    cls = r.get("fault_class")
    return cls in ("sensor", "double") if _is_set(cls) else bool(r.get("fault_kind"))


def supervision_metrics(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """A supervised policy's detection, false alarms and wrong isolations (None for a bare
    one): of the sensor faults that began, the share isolated at all and the dead and stuck
    ones isolated within DETECTION_S, the mean and largest time to isolate; the cases with a
    false alarm (an isolation before any fault began: in a fault-free case, any) among all
    cases, and the fault-free cases; the fault cases with a wrong isolation (a healthy
    channel isolated after a fault began); the actuator faults that began and those noticed,
    the mean time to notice; the cases where the fallback ran and their mean time in it."""
    sup = [r for r in rows if r.get("supervised")]
    none = {"detection_rate": None, "critical_faults": 0, "critical_detected": None,
            "critical_detection_rate": None, "detection_mean_s": None, "detection_max_s": None,
            "false_alarm_cases": None, "fault_free_cases": 0, "false_alarm_rate": None,
            "fault_cases": 0, "wrong_isolation_cases": None, "wrong_isolation_rate": None,
            "actuator_fault_cases": 0, "actuator_noticed": None, "notice_mean_s": None,
            "fallback_cases": None, "fallback_time_mean_s": None}
    if not sup:
        return none
    active = [r for r in sup if _has_sensor_fault(r) and r.get("fault_active")]
    found = [r for r in active if _is_set(r["detection_s"])]
    crit = [r for r in active if r["fault_kind"] in CRITICAL_FAULTS]
    crit_ok = [r for r in crit if _is_set(r["detection_s"])
               and float(r["detection_s"]) <= DETECTION_S + 1e-9]
    lat = [float(r["detection_s"]) for r in found]
    free = [r for r in sup if not r.get("fault_kind")]
    alarms = [r for r in sup if r["false_alarm"]]
    faulty = [r for r in sup if r.get("fault_kind") and r.get("fault_active")]
    wrong = [r for r in faulty if r.get("wrong_isolation")]
    act = [r for r in sup if r.get("actuator_noticed") not in ("", None)
           and r.get("fault_active")]
    noticed = [r for r in act if r["actuator_noticed"] is True]
    fb = [r for r in sup if r["fallback"]]
    return {"detection_rate": len(found) / len(active) if active else None,
            "critical_faults": len(crit), "critical_detected": len(crit_ok),
            "critical_detection_rate": len(crit_ok) / len(crit) if crit else None,
            "detection_mean_s": _mean(lat), "detection_max_s": max(lat, default=None),
            "false_alarm_cases": len(alarms), "fault_free_cases": len(free),
            "false_alarm_rate": len(alarms) / len(sup),
            "fault_cases": len(faulty), "wrong_isolation_cases": len(wrong),
            "wrong_isolation_rate": len(wrong) / len(faulty) if faulty else None,
            "actuator_fault_cases": len(act), "actuator_noticed": len(noticed),
            "notice_mean_s": _mean([float(r["notice_s"]) for r in noticed]),
            "fallback_cases": len(fb),
            "fallback_time_mean_s": _mean([float(r["fallback_time_s"]) for r in fb
                                           if _is_set(r.get("fallback_time_s"))])}


def _split(rows: Sequence[Mapping[str, Any]]
           ) -> tuple[list[Mapping[str, Any]], dict[tuple[str, str], Mapping[str, Any]]]:
    """The rows without the twins, and the twins' rows by (policy, case id)."""
    twins = {(r["policy"], r["case"]): r for r in rows if r.get("twin") is True}
    return [r for r in rows if r.get("twin") is not True], twins


def _twins_of(twins: Mapping[tuple[str, str], Mapping[str, Any]], policy: str
              ) -> dict[str, Mapping[str, Any]]:
    return {c: r for (p, c), r in twins.items() if p == policy}


def summarize(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """{suite: {policy: metrics}}, plus the suite ``all`` over every case of the suites not
    opt-in (OPT_IN_SUITES are reported apart). The fault cases' twins are no cases of their
    own: they enter only the stops kept."""
    rows, twins = _split(rows)
    suites = list(dict.fromkeys(r["suite"] for r in rows))
    pooled = [s for s in suites if s not in OPT_IN_SUITES]
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    ref = {r["case"]: r for r in rows if r["policy"] == REFERENCE}
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for s in suites + (["all"] if pooled else []):
        in_s = [r for r in rows if (r["suite"] in pooled if s == "all" else r["suite"] == s)]
        out[s] = {p: suite_metrics([r for r in in_s if r["policy"] == p], ref,
                                   _twins_of(twins, p)) for p in policies}
    return out


def kind_summary(rows: Sequence[Mapping[str, Any]]
                 ) -> dict[str, dict[str, dict[str, dict[str, Any]]]]:
    """{suite: {fault type: {policy: metrics}}} over the fault cases of each suite that has
    them (the fault type: the rows' ``fault_kind``, a fault type's label)."""
    rows, twins = _split(rows)
    ref = {r["case"]: r for r in rows if r["policy"] == REFERENCE}
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    out: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for s in dict.fromkeys(r["suite"] for r in rows):
        faulty = [r for r in rows if r["suite"] == s and r.get("fault_kind")]
        if not faulty:
            continue
        kinds = _kind_order(r["fault_kind"] for r in faulty)
        out[s] = {k: {p: suite_metrics([r for r in faulty if r["fault_kind"] == k
                                        and r["policy"] == p], ref, _twins_of(twins, p))
                      for p in policies} for k in kinds}
    return out


def _kind_order(kinds: Any) -> list[str]:
    """The fault types in the order of `fault_space.FAULT_TYPES`, others after them."""
    from .fault_space import FAULT_TYPES

    seen = list(dict.fromkeys(kinds))
    order = [t.label for t in FAULT_TYPES]
    return sorted(seen, key=lambda k: (order.index(k) if k in order else len(order), k))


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
                  "fault_start_s", "detection_s", "timer_s", "fallback_time_s", "notice_s"):
            if k in r:
                r[k] = number(r[k])
        for k in ("fault_active", "supervised", "false_alarm", "fallback", "wrong_isolation",
                  "twin"):
            if k in r:
                r[k] = r[k] == "True"
        if "actuator_noticed" in r and r["actuator_noticed"] != "":
            r["actuator_noticed"] = r["actuator_noticed"] == "True"
    return rows
