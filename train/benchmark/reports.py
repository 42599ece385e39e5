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
from .metrics import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, _pct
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


def supervision_markdown(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """One table of the supervised policies: a line per (suite, policy) with its detection,
    false alarms, fallbacks and longest run; the bare policies' longest runs beside."""
    lines = ["| suite | policy | dead/stuck isolated within 0.5 s | faults isolated | time to "
             "isolate, mean / max s | false alarms (fault-free cases) | fallback cases | "
             "longest run m |", "|" + "---|" * 8]
    for s, pols in summary.items():
        for p, m in pols.items():
            crit = (f"{m['critical_detected']}/{m['critical_faults']}"
                    if m["critical_faults"] else "-")
            fa = (f"{m['false_alarm_cases']}/{m['fault_free_cases']}"
                  if m["false_alarm_cases"] is not None and m["fault_free_cases"] else "-")
            lines.append(f"| {s} | {p} | {crit} | {_pct(m['detection_rate'])} | "
                         f"{_num(m['detection_mean_s'])} / {_num(m['detection_max_s'])} | {fa} | "
                         f"{'-' if m['fallback_cases'] is None else m['fallback_cases']} | "
                         f"{_num(m['longest_run_m'], 1)} |")
    return "\n".join(lines) + "\n"


def report_markdown(summary: Mapping[str, Any], meta: Mapping[str, Any]) -> str:
    return (f"# Benchmark\n\n{meta['cases']} distinct cases per suite, seed space "
            f"SeedSequence(entropy={meta['entropy']}, spawn_key=(suite index,)).\n\n"
            + to_markdown(summary)
            + "\nFeasible: the oracle's kernel run stops the case within 40 m without lock-up. "
              "Stop vs oracle: mean of (stop distance / the oracle's - 1) over the cases both "
              "stop successfully (paired; the oracle's env episode checks lock-up at each 0.1 s "
              "step, its kernel run every 10 ms, so a case can pair that is not feasible). "
              f"Intervals: {meta['resamples']} bootstrap resamples "
              "of the cases. Lock time and magnet on: means over all cases.\n"
            + "\n## Sensor faults and the safety supervisor\n\n" + supervision_markdown(summary)
            + "\nIsolated: the supervisor isolated the faulty channel (a fault counts once it "
              "began). A false alarm: a case without a fault where it isolated a channel. "
              "Longest run: the largest stop distance, or the distance covered where the train "
              "did not stop.\n")


CSV_COLUMNS = ("cases", "feasible_cases", "feasible_success_rate", "feasible_success_ci",
               "feasible_lockups", "paired_cases", "paired_stop_ratio", "paired_stop_ratio_ci",
               "paired_mean_stop_m", "reference_mean_stop_m", "success_rate", "lock_time_share",
               "magnet_on_s", "longest_run_m", "detection_rate", "critical_faults",
               "critical_detected", "critical_detection_rate", "detection_mean_s",
               "detection_max_s", "false_alarm_cases", "fault_free_cases", "false_alarm_rate",
               "fallback_cases")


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
    """results.md, results.csv, results.json, episodes.csv and paired_stop.png (atomic)."""
    out = Path(out)
    return {
        "markdown": atomic_write(out / "results.md", report_markdown(summary, meta)),
        "csv": atomic_write(out / "results.csv", to_csv(summary)),
        "json": atomic_write(out / "results.json", json.dumps(
            {"meta": dict(meta), "results": summary}, indent=1)),
        "episodes": atomic_write(out / "episodes.csv", episodes_csv(rows)),
        "plot": plot_paired(summary, out / "paired_stop.png"),
    }
