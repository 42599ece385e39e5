"""The benchmark's reports: markdown, CSV, JSON with its meta, the episodes and the plot,
each written atomically."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..files import atomic_savefig, atomic_write
from .cases import BENCHMARK_ENTROPY, BENCHMARK_VERSION
from .metrics import (
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    KEEP_MARGIN_M,
    _pct,
    kind_summary,
)
from .running import with_reference


def _ci(ci: list[float] | None, signed: bool = False) -> str:
    if ci is None:
        return ""
    f = "{:+.1f}" if signed else "{:.1f}"
    return f" [{f.format(100 * ci[0])}, {f.format(100 * ci[1])}]"


def _num(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def to_markdown(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """One table: a line per (suite, policy)."""
    lines = ["| suite | policy | cases | feasible | success (feasible) [95 % CI] | lock-ups "
             "(feasible) | paired | stop vs oracle [95 % CI] | mean stop m, policy / oracle "
             "(paired) | "
             "lock time | magnet on s |", "|" + "---|" * 11]
    for s, pols in summary.items():
        for p, m in pols.items():
            lines.append(
                f"| {s} | {p} | {m['cases']} | {m['feasible_cases']} | "
                f"{_pct(m['feasible_success_rate'])}{_ci(m['feasible_success_ci'])} | "
                f"{m['feasible_lockups']} | {m['paired_cases']} | "
                f"{_pct(m['paired_stop_ratio'], True)}{_ci(m['paired_stop_ratio_ci'], True)} | "
                f"{_num(m['paired_mean_stop_m'])} / {_num(m['reference_mean_stop_m'])} | "
                f"{_pct(m['lock_time_share'])} | "
                f"{_num(m['magnet_on_s'])} |")
    return "\n".join(lines) + "\n"


def _frac(k: int | None, n: int | None) -> str:
    return "-" if not n or k is None else f"{k}/{n}"


def worst_markdown(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """One table: a line per (suite, policy) with the worst case beside the mean: the mean
    stop, the 95th percentile and the largest distance travelled, the runs to the cap, the
    runs that never stopped, the lock-ups and, on fault suites, the stops kept."""
    lines = ["| suite | policy | mean stop m | distance p95 / max m | runs to the cap | "
             "never stopped | lock-ups | stops kept |", "|" + "---|" * 8]
    for s, pols in summary.items():
        for p, m in pols.items():
            lines.append(f"| {s} | {p} | {_num(m['mean_stop_m'])} | "
                         f"{_num(m['distance_p95_m'], 1)} / {_num(m['distance_max_m'], 1)} | "
                         f"{m['cap_runs']} | {m['unstopped_runs']} | {m['lockup_cases']} | "
                         f"{_frac(m['stops_kept'], m['stops_kept_cases'])} |")
    return "\n".join(lines) + "\n"


def supervision_markdown(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """One table: a line per (suite, policy) with its detection, false alarms, wrong
    isolations, actuator notices, fallbacks and longest run (a bare policy: its longest run)."""
    lines = ["| suite | policy | dead/stuck isolated within 0.5 s | faults isolated | time to "
             "isolate, mean / max s | false alarms (cases) | wrong isolations (fault cases) | "
             "actuator faults noticed | fallback cases, mean s in it | longest run m |",
             "|" + "---|" * 10]
    for s, pols in summary.items():
        for p, m in pols.items():
            crit = (f"{m['critical_detected']}/{m['critical_faults']}"
                    if m["critical_faults"] else "-")
            fa = (f"{m['false_alarm_cases']}/{m['cases']}"
                  if m["false_alarm_cases"] is not None and m["cases"] else "-")
            fb = ("-" if m["fallback_cases"] is None else
                  f"{m['fallback_cases']}" + (f", {m['fallback_time_mean_s']:.1f}"
                                              if m["fallback_time_mean_s"] is not None else ""))
            lines.append(f"| {s} | {p} | {crit} | {_pct(m['detection_rate'])} | "
                         f"{_num(m['detection_mean_s'])} / {_num(m['detection_max_s'])} | {fa} | "
                         f"{_frac(m['wrong_isolation_cases'], m['fault_cases'])} | "
                         f"{_frac(m['actuator_noticed'], m['actuator_fault_cases'])} | {fb} | "
                         f"{_num(m['longest_run_m'], 1)} |")
    return "\n".join(lines) + "\n"


def kind_markdown(kinds: Mapping[str, Mapping[str, Mapping[str, Mapping[str, Any]]]]) -> str:
    """Per suite with faults, a table: a line per (fault type, policy)."""
    out = []
    for s, per in kinds.items():
        out += [f"\n### {s}\n", "| fault type | policy | cases | stops kept | lock-ups | runs to "
                "the cap | wrong isolations | isolated, mean / max s | noticed (actuator) | "
                "distance p95 / max m |", "|" + "---|" * 10]
        for k, pols in per.items():
            for p, m in pols.items():
                iso = "-" if m["detection_rate"] is None else (
                    f"{_pct(m['detection_rate'])}, {_num(m['detection_mean_s'])} / "
                    f"{_num(m['detection_max_s'])}")
                out.append(f"| {k} | {p} | {m['cases']} | "
                           f"{_frac(m['stops_kept'], m['stops_kept_cases'])} | "
                           f"{m['lockup_cases']} | {m['cap_runs']} | "
                           f"{_frac(m['wrong_isolation_cases'], m['fault_cases'])} | {iso} | "
                           f"{_frac(m['actuator_noticed'], m['actuator_fault_cases'])} | "
                           f"{_num(m['distance_p95_m'], 1)} / {_num(m['distance_max_m'], 1)} |")
    return "\n".join(out) + "\n"


def report_markdown(summary: Mapping[str, Any], meta: Mapping[str, Any],
                    kinds: Mapping[str, Any] | None = None) -> str:
    return (f"# Benchmark\n\n{meta['cases']} distinct cases per suite, seed space "
            f"SeedSequence(entropy={meta['entropy']}, spawn_key=(suite index,)).\n\n"
            + to_markdown(summary)
            + "\nFeasible: the oracle's kernel run stops the case within 40 m without lock-up. "
              "Stop vs oracle: mean of (stop distance / the oracle's - 1) over the cases both "
              "stop successfully (paired; the oracle's env episode checks lock-up at each 0.1 s "
              "step, its kernel run every 10 ms, so a case can pair that is not feasible). "
              f"Intervals: {meta['resamples']} bootstrap resamples "
              "of the cases. Lock time and magnet on: means over all cases. \"all\" pools "
              "every suite but the opt-in ones (fault-sweep, double-faults).\n"
            + "\n## The worst case\n\n" + worst_markdown(summary)
            + "\nDistance: travelled, stopped or not. Runs to the cap: the train ran to 40 m + "
              "the env's 10 m overshoot margin. Stops kept: of the fault cases whose fault-free "
              f"twin (the same case without its faults) succeeds with {KEEP_MARGIN_M:g} m to "
              "spare, those the faulty run succeeds on too.\n"
            + "\n## Faults and the safety supervisor\n\n" + supervision_markdown(summary)
            + "\nIsolated: the supervisor isolated a channel that a fault acts on, after that "
              "fault began. A false alarm: an isolation before any fault began (in a "
              "fault-free case, any). A wrong isolation: after a fault began, a channel that no "
              "fault acts on isolated. Actuator faults noticed: reported by the supervisor's "
              "diagnostics ('actuators'); a supervisor without an actuator monitor notices "
              "none. Longest run: the largest distance travelled.\n"
            + ("\n## Per fault type\n" + kind_markdown(kinds) if kinds else ""))


CSV_COLUMNS = ("cases", "feasible_cases", "feasible_success_rate", "feasible_success_ci",
               "feasible_lockups", "paired_cases", "paired_stop_ratio", "paired_stop_ratio_ci",
               "paired_mean_stop_m", "reference_mean_stop_m", "success_rate", "lock_time_share",
               "magnet_on_s", "longest_run_m", "detection_rate", "critical_faults",
               "critical_detected", "critical_detection_rate", "detection_mean_s",
               "detection_max_s", "false_alarm_cases", "fault_free_cases", "false_alarm_rate",
               "fallback_cases", "lockup_cases", "mean_stop_m", "distance_p95_m",
               "distance_max_m", "cap_runs", "unstopped_runs", "stops_kept", "stops_kept_cases",
               "stops_kept_rate", "fault_cases", "wrong_isolation_cases", "wrong_isolation_rate",
               "actuator_fault_cases", "actuator_noticed", "notice_mean_s",
               "fallback_time_mean_s")


def kind_csv(kinds: Mapping[str, Mapping[str, Mapping[str, Mapping[str, Any]]]]) -> str:
    """A row per (suite, fault type, policy), the columns of :func:`to_csv`."""
    lines = []
    for s, per in kinds.items():
        for k, pols in per.items():
            body = list(csv.reader(io.StringIO(to_csv({s: pols}))))
            if not lines:
                lines.append(["suite", "fault_type"] + body[0][1:])
            lines += [[s, k] + row[1:] for row in body[1:]]
    buf = io.StringIO()
    csv.writer(buf).writerows(lines)
    return buf.getvalue()


def to_csv(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """A row per (suite, policy); an interval is two columns, ``_lo`` and ``_hi``."""
    head = ["suite", "policy"]
    for c in CSV_COLUMNS:
        head += [f"{c}_lo", f"{c}_hi"] if c.endswith("_ci") else [c]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(head)
    for s, pols in summary.items():
        for p, m in pols.items():
            row: list[Any] = [s, p]
            for c in CSV_COLUMNS:
                row += (m[c] or ["", ""]) if c.endswith("_ci") else ["" if m[c] is None else m[c]]
            w.writerow(row)
    return buf.getvalue()


def episodes_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def plot_paired(summary: Mapping[str, Mapping[str, Mapping[str, Any]]], path: str | os.PathLike
                ) -> Path:
    """Per suite, each policy's paired stop-distance ratio to the oracle with its 95 % CI."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    suites = list(summary)
    ncol = min(3, len(suites))
    nrow = math.ceil(len(suites) / ncol)
    fig, axs = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 2.8 * nrow), squeeze=False,
                            layout="constrained")  # tight_layout warns on small panels
    for ax in axs.flat[len(suites):]:
        ax.set_visible(False)
    for ax, s in zip(axs.flat, suites):
        pols = list(summary[s])
        for y, p in enumerate(pols):
            m = summary[s][p]
            if m["paired_stop_ratio"] is None:
                continue
            x, (lo, hi) = 100 * m["paired_stop_ratio"], [100 * v for v in m["paired_stop_ratio_ci"]]
            ax.errorbar([x], [y], xerr=[[x - lo], [hi - x]], fmt="o", capsize=3)
        ax.set_yticks(range(len(pols)), pols)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_title(s, fontsize=10)
        ax.set_xlabel("stop distance vs oracle, %")
        ax.grid(alpha=0.3)
    fig.suptitle("Paired stop distance against the oracle (95 % bootstrap CI)", fontsize=10)
    p = atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return p


def report_meta(suites: Sequence[str], cases: int, rows: Sequence[Mapping[str, Any]],
                specs: Sequence[Any], command: str | None = None) -> dict[str, Any]:
    """What a benchmark's results.json records of how it was run: the seed space, suites,
    cases, policies (in the rows' order), specs (a controller object: its label), per policy
    label what it observes and whether that is privileged (`agents.loading.describe`; what
    the leaderboard labels), bootstrap settings, the machine and the command line if given."""
    from agents.loading import describe, policy_label

    from ..provenance import machine

    meta = {"benchmark_version": BENCHMARK_VERSION, "entropy": BENCHMARK_ENTROPY, "suites": list(suites), "cases": cases,
            "policies": list(dict.fromkeys(r["policy"] for r in rows)),
            "specs": [os.fspath(s) if isinstance(s, (str, os.PathLike)) else policy_label(s)
                      for s in specs],
            "controllers": {policy_label(s): describe(s) for s in with_reference(specs)},
            "resamples": BOOTSTRAP_RESAMPLES, "bootstrap_seed": BOOTSTRAP_SEED,
            "machine": machine()}
    if command is not None:
        meta["command"] = command
    return meta


def write_reports(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                  meta: Mapping[str, Any], out: str | os.PathLike) -> dict[str, Path]:
    """results.md, results.csv, results.json, episodes.csv and paired_stop.png (atomic); with
    fault cases, per_kind.csv and the per fault type metrics in results.json's "per_kind"."""
    out = Path(out)
    kinds = kind_summary(rows)
    data: dict[str, Any] = {"meta": dict(meta), "results": summary}
    if kinds:
        data["per_kind"] = kinds
    paths = {
        "markdown": atomic_write(out / "results.md", report_markdown(summary, meta, kinds)),
        "csv": atomic_write(out / "results.csv", to_csv(summary)),
        "json": atomic_write(out / "results.json", json.dumps(data, indent=1)),
        "episodes": atomic_write(out / "episodes.csv", episodes_csv(rows)),
        "plot": plot_paired(summary, out / "paired_stop.png"),
    }
    if kinds:
        paths["per_kind"] = atomic_write(out / "per_kind.csv", kind_csv(kinds))
    return paths
