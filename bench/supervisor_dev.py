"""The supervisor on the development set (never the benchmark's cases): per suite and policy the
successes, the false alarms (fault-free cases with an isolation, and isolations before a
fault's start), the wrong isolations (a healthy channel isolated after a fault began), the
fault cases with their faulty channel isolated, the fallback cases and the rolling checks.
What its settings are tuned on.

    python bench/supervisor_dev.py [--policy slip --policy slip-bare] [--suites stress sensors]
                                   [--cases 40] [--list]
    python bench/supervisor_dev.py --radar [--cases 30]   # the lying radar (below)
    python bench/supervisor_dev.py --drift-grid            # the rolling check's reach (below)

``--radar``: the development set's first `--cases` trains of `random`, each with one lying
ground-speed sensor from 0 s (reading 12 % high, drifting +0.05 and -0.05 m/s per s, dead)
beside its fault-free twin: per fault and policy the fault-free stops kept, lock-ups, runs to
the cap, the radar isolated (and when), wrong isolations, the rolling checks.

``--drift-grid``: hand-made streams (a train braking from 5 m/s at 0.3 m/s^2 for 12 s, wheels
at 2 % slip, the sensors' nominal noise: radar 0.05 m/s updated every 0.2 s, wheels 0.05 m/s,
accelerometer 0.02 m/s^2; 5 seeds), the radar drifting from 0 s at each rate against an
accelerometer reading each bias high: when the radar is isolated (the median of the seeds;
"-": not within 12 s) and by which check.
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
    ap.add_argument("--drift-grid", action="store_true",
                    help="the rolling check's reach on hand-made streams instead")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a supervisor setting for the supervised policies (repeatable)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.drift_grid:
        drift_grid()
        print(f"[{time.perf_counter() - t0:.0f} s]", file=sys.stderr)
        return 0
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


RATES = (0.01, 0.02, 0.03, 0.05, 0.1)
BIASES = (-0.05, -0.02, 0.0, 0.02, 0.05)


def _drift_stream(rate: float, bias: float, seed: int):
    """Observations (n, n_obs) of the --drift-grid stream."""
    import numpy as np

    from agents.supervisor import _actuator, SupervisorCore
    from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
    from envs.sensors import SENSOR_CHANNELS

    rng = np.random.default_rng(seed)
    n, dt = 120, 0.1
    t = np.arange(n) * dt
    v = 5.0 - 0.3 * t
    r = np.zeros((n, len(SENSOR_CHANNELS)))
    r[:, :4] = v[:, None] * 0.98 + 0.05 * rng.standard_normal((n, 4))
    radar = v + rate * t + 0.05 * rng.standard_normal(n)
    r[:, 4] = radar[(np.arange(n) // 2) * 2]  # held between updates every 0.2 s
    r[:, 5] = 0.3 + bias + 0.02 * rng.standard_normal(n)
    P = SupervisorCore().default
    T = 0.0
    for j in range(n):
        if j:
            T = _actuator(T, 1000.0, P)
        r[j, 6:] = T + 8.0 * rng.standard_normal(2)
    idx = {c: i for i, c in enumerate(SENSOR_OBS_NAMES)}
    obs = np.zeros((n, len(SENSOR_OBS_NAMES)), np.float32)
    for c, name in enumerate(SENSOR_CHANNELS):
        obs[:, idx[name]] = r[:, c] / OBS_SCALE[name]
    obs[:, idx["time"]] = t / OBS_SCALE["time"]
    obs[:, idx["mass"]] = 60.0 / OBS_SCALE["mass"]
    obs[:, idx["slope"]] = 20.0 / OBS_SCALE["slope"]
    obs[:, idx["device_available"]] = 1.0
    low = np.clip(t / 0.8, 0.0, 1.0)
    obs[:, idx["magnet_lowering"]] = low
    obs[:, idx["magnet_on_rail"]] = (low >= 1.0)
    return obs


def drift_grid() -> None:
    import numpy as np

    from agents.supervisor import Supervisor

    class Constant:
        env_kwargs = {"observation": "sensors", "per_axle": True}

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.array([0.0, 0.0, 1.0], np.float32), state

    print("| radar drift, m/s per s | " + " | ".join(f"bias {b:+.2f} m/s^2" for b in BIASES)
          + " |\n|---|" + "---|" * len(BIASES))
    for rate in RATES:
        for sign in (1.0, -1.0):
            cells = []
            for bias in BIASES:
                times, why = [], set()
                for seed in range(5):
                    sup = Supervisor(Constant())
                    for j, o in enumerate(_drift_stream(sign * rate, bias, seed)):
                        sup.predict(o, episode_start=np.array([j == 0]))
                    iso = sup.diagnostics()["isolated"].get("speed")
                    times.append(iso["t_s"] if iso else np.inf)
                    if iso:
                        why.add(iso["reason"])
                med = float(np.median(times))
                cells.append("-" if not np.isfinite(med) else
                             f"{med:.1f} s ({', '.join(sorted(why))})")
            print(f"| {sign * rate:+.2f} | " + " | ".join(cells) + " |", flush=True)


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
