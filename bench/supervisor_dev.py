"""The supervisor on the development set (never the benchmark's cases): per suite and policy the
successes, the false alarms (fault-free cases with an isolation, and isolations before a
fault's start), the wrong isolations (a healthy channel isolated after a fault began), the
fault cases with their faulty channel isolated, the fallback cases and the rolling checks.
What its settings are tuned on.

    python bench/supervisor_dev.py [--policy slip --policy slip-bare] [--suites stress sensors]
                                   [--cases 40] [--list]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict


def main(argv: list[str] | None = None) -> int:
    from agents.loading import load_policy, parse_spec
    from train.batched import Job, run_episodes
    from train.benchmark.cases import development_cases
    from train.benchmark.running import fault_channels

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", action="append")
    ap.add_argument("--suites", nargs="*", default=["stress", "sensors", "faults"])
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--list", action="store_true", help="print every isolation")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    cases = development_cases(args.cases, args.suites)
    print("| suite | policy | cases | success | false alarms | wrong isolations | faulty "
          "isolated | fallback | rolling checks |\n|---|---|---|---|---|---|---|---|---|")
    for spec in args.policy or ["slip"]:
        pol = load_policy(spec)
        eps = run_episodes(pol, [Job(c.config, c.seed, c.id, c.env_kwargs) for c in cases],
                           parse_spec(spec).label)
        agg: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
        for c, ep in zip(cases, eps):
            a = agg[c.suite]
            a["n"] += 1
            a["ok"] += ep.success
            d = ep.diagnostics or {}
            iso = d.get("isolated") or {}
            faults = list(c.env_kwargs.get("sensor_faults") or [])
            faults += [{**f, "channel": ()} for f in c.env_kwargs.get("actuator_faults") or []]
            a["rolls"] += int(d.get("rolling_checks", 0))
            a["fb"] += d.get("fallback_s") is not None
            if not faults:
                a["fa"] += bool(iso)
                if iso and args.list:
                    print(f"  false alarm {c.id}: {iso}", file=sys.stderr)
                continue
            a["nf"] += 1
            start = min(float(f.get("start_s", 0.0)) for f in faults)
            bad = {ch for f in faults if f["channel"] for ch in fault_channels(f)}
            early = any(v["t_s"] < start - 1e-9 for v in iso.values())
            wrong = any(ch not in bad for ch in iso) and not early
            a["fa"] += early
            a["wrong"] += wrong
            a["hit"] += any(ch in bad for ch in iso)
            if args.list and (wrong or early):
                print(f"  {'early' if early else 'wrong'} {c.id} {faults}: {iso}",
                      file=sys.stderr)
        for suite, a in agg.items():
            print(f"| {suite} | {spec} | {a['n']} | {a['ok']} | {a['fa']} | {a['wrong']}/"
                  f"{a['nf']} | {a['hit']}/{a['nf']} | {a['fb']} | {a['rolls']} |", flush=True)
    print(f"[{time.perf_counter() - t0:.0f} s]", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
