"""The supervisor on the development set (never the benchmark's cases): per suite and policy the
successes, the false alarms (fault-free cases with an isolation, and isolations before a
fault's start), the wrong isolations (a healthy channel isolated after a fault began), the
fault cases with their faulty channel isolated, the fallback cases and the rolling checks.
What its settings are tuned on.

    python bench/supervisor_dev.py [--policy slip --policy slip-bare] [--suites stress sensors]
                                   [--cases 40] [--list]
    python bench/supervisor_dev.py --radar [--cases 30]   # the lying radar (below)

``--radar``: the development set's first `--cases` trains of `random`, each with one lying
ground-speed sensor from 0 s (reading 12 % high, drifting +0.05 and -0.05 m/s per s, dead)
beside its fault-free twin: per fault and policy the fault-free stops kept, lock-ups, runs to
the cap, the radar isolated (and when), wrong isolations, the rolling checks.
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
    ap.add_argument("--radar", action="store_true", help="the lying-radar table instead")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a supervisor setting for the supervised policies (repeatable)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.radar:
        radar_table(args.policy or ["slip"], args.cases, args.list, _settings(args.set))
        print(f"[{time.perf_counter() - t0:.0f} s]", file=sys.stderr)
        return 0
    cases = development_cases(args.cases, args.suites)
    print("| suite | policy | cases | success | false alarms | wrong isolations | faulty "
          "isolated | fallback | rolling checks |\n|---|---|---|---|---|---|---|---|---|")
    for spec in args.policy or ["slip"]:
        pol = _load(spec, _settings(args.set))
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


#: the lying radars of ``--radar`` (label, the env's sensor fault)
RADAR_FAULTS = (
    ("scale 1.12", {"channel": "speed", "kind": "scale", "start_s": 0.0, "factor": 1.12}),
    ("drift +0.05", {"channel": "speed", "kind": "drift", "start_s": 0.0, "rate": 0.05}),
    ("drift -0.05", {"channel": "speed", "kind": "drift", "start_s": 0.0, "rate": -0.05}),
    ("dead", {"channel": "speed", "kind": "dead", "start_s": 0.0}),
)


def _settings(pairs: list[str]) -> dict[str, float]:
    out = {}
    for kv in pairs:
        k, _, v = kv.partition("=")
        out[k.strip()] = float(v)
    return out


def _load(spec: str, settings: dict[str, float]):
    """The policy of `spec`, its supervisor (if any) with `settings`."""
    from agents.loading import load_policy
    from agents.supervisor import Supervisor, SupervisorCore

    pol = load_policy(spec)
    if settings and isinstance(pol, Supervisor):
        pol.core = SupervisorCore(settings)
    return pol


def radar_table(specs: list[str], n: int, show: bool,
                settings: dict[str, float] | None = None) -> None:
    from agents.loading import load_policy, parse_spec
    from train.batched import Job, run_episodes
    from train.benchmark.cases import development_cases

    trains = development_cases(n, ["random"])
    print("| fault | policy | fault-free stops | kept | lock-ups | to the cap | radar isolated "
          "(median s) | wrong isolations | rolling checks |\n|---|---|---|---|---|---|---|---|---|")
    for spec in specs:
        pol = _load(spec, settings or {})
        label = parse_spec(spec).label
        jobs = [Job(c.config, c.seed, c.id, c.env_kwargs) for c in trains]
        for name, fault in RADAR_FAULTS:
            jobs += [Job(c.config, c.seed, f"{c.id}/{name}",
                         {**c.env_kwargs, "sensor_faults": [fault]}) for c in trains]
        eps = run_episodes(pol, jobs, label)
        base = eps[:n]
        for j, (name, _) in enumerate(RADAR_FAULTS):
            fe = eps[n * (j + 1):n * (j + 2)]
            ok0 = [b.success for b in base]
            kept = sum(f.success for b, f in zip(base, fe) if b.success)
            locks = sum(f.lock_time_share > 0.0 for f in fe)
            cap = sum(f.distance_m >= 49.9 for f in fe)
            t_iso, wrong, rolls = [], 0, 0
            for c, b, f in zip(trains, base, fe):
                iso = (f.diagnostics or {}).get("isolated") or {}
                rolls += int((f.diagnostics or {}).get("rolling_checks", 0))
                if "speed" in iso:
                    t_iso.append(iso["speed"]["t_s"])
                wrong += any(ch != "speed" for ch in iso)
                if show and ((b.success and not f.success) or any(ch != "speed" for ch in iso)):
                    print(f"  {c.id} {name}: success {f.success} {f.distance_m:.1f} m (fault-free "
                          f"{b.distance_m:.1f} m) "
                          f"lock {f.lock_time_share:.2f} {iso}", file=sys.stderr)
            med = sorted(t_iso)[len(t_iso) // 2] if t_iso else float("nan")
            print(f"| {name} | {spec} | {sum(ok0)} | {kept} ({100 * kept / max(sum(ok0), 1):.0f} "
                  f"%) | {locks} | {cap} | {len(t_iso)}/{n} ({med:.1f}) | {wrong} | {rolls} |",
                  flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
