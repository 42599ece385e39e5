"""The slide-release fallback (`agents.fallback`) forced on, on the development set's feasible
cases (never the benchmark's): one row per setting tried, each setting swept alone around the
defaults (the other settings at their defaults). What its [T] settings are tuned on; the
defaults are the row with the most successes, then the shortest paired stop.

    python bench/tune_fallback.py [--cases 150] [--suites random adhesion]
                                  [--sweep probe_rate_nm_s=25,50,100 ...]
"""

from __future__ import annotations

import argparse
import sys
import time

#: the settings swept by default and the values tried (each with the others at their defaults)
SWEEP = {"first_rate_nm_s": (200.0, 300.0, 600.0), "probe_rate_nm_s": (25.0, 50.0, 100.0),
         "memory_share": (0.85, 0.9, 0.95), "release_share": (0.2, 0.4, 0.6),
         "slip_m_s": (0.06, 0.09, 0.12), "slip_share": (0.02, 0.04, 0.08),
         "decel_margin_m_s2": (0.5, 1.0, 1.5), "noise_factor": (0.0, 2.0, 3.0),
         "recover_m_s": (0.1, 0.2, 0.3), "hold_speed_m_s": (0.5, 1.0, 1.5),
         "start_share": (0.5, 1.0)}


def score(settings: dict[str, float], cases: list) -> dict[str, float]:
    """Success share, lock-up cases, runs that never stopped and the mean paired stop against
    the oracle (stopped runs) of the fallback with `settings` on `cases` ((Case, oracle m))."""
    import numpy as np

    from agents.fallback import FallbackPolicy
    from train.batched import Job, run_episodes

    jobs = [Job(c.config, c.seed, c.id, c.env_kwargs) for c, _ in cases]
    eps = run_episodes(FallbackPolicy(settings), jobs)
    ratio = [e.stop_distance_m / d - 1.0 for e, (_, d) in zip(eps, cases) if e.stopped]
    return {"success": float(np.mean([e.success for e in eps])),
            "locked": sum(e.lock_time_share > 0 for e in eps),
            "not_stopped": sum(not e.stopped for e in eps),
            "paired": float(np.mean(ratio)) if ratio else float("nan")}


def main(argv: list[str] | None = None) -> int:
    from agents.fallback import default_settings
    from train.benchmark.cases import feasible_development_cases

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=150, help="draws per suite")
    ap.add_argument("--suites", nargs="*", default=["random", "adhesion"])
    ap.add_argument("--sweep", nargs="*", default=None, metavar="NAME=V1,V2",
                    help="the settings to sweep (default: SWEEP)")
    args = ap.parse_args(argv)
    sweep = SWEEP if args.sweep is None else {
        k: tuple(float(v) for v in vals.split(",")) for k, vals in
        (item.split("=", 1) for item in args.sweep)}
    cases = feasible_development_cases(args.cases, args.suites)
    base = default_settings()
    print(f"{len(cases)} feasible development cases of {args.suites} ({args.cases} draws each)")
    print("| setting | value | success | lock-up cases | not stopped | paired stop |")
    print("|---|---|---|---|---|---|")
    t0 = time.time()
    for name, values in sweep.items():
        if name not in base:
            raise SystemExit(f"unknown fallback setting {name!r}; known: {list(base)}")
        for v in values:
            r = score({**base, name: v}, cases)
            mark = " (default)" if v == base[name] else ""
            print(f"| {name} | {v:g}{mark} | {100 * r['success']:.1f} % | {r['locked']} | "
                  f"{r['not_stopped']} | {100 * r['paired']:+.1f} % |", flush=True)
    print(f"{time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
