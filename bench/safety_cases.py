"""The cases a safety review broke (the supervisor's regression material), run for supervised
controllers: per case the stop distance, the share of steps with a locked wheel, the episode's
length (a creep shows as a run to the time limit), what the supervisor isolated and when the
fallback began. Each case runs with its fault and, beside it, without (the stop it must keep).

    python bench/safety_cases.py [--policy slip --policy default] [--cases 1 4 8]

The cases (60 t, 35 per mille, dirty rail, unless stated; reset seed 1; case 11 seeds 1-5):
 1 a radar drifting up (+0.03, +0.05, +0.1 m/s per s from 0 s), 3.5 m/s, device
 2 the radar drifting down (-0.03, -0.05)        3 down at -0.1 m/s per s
 4 the radar dead from 0.15 s or 2 s, 3 m/s      5 the radar dead from 0 s, 3 m/s
 6 both wheels of axle 2 drifting +0.05 m/s per s (one cable)   7 the same at -0.05
 8 40 t, 10 per mille, dry, a patch of mu0 0.06 from 3 to 23 m, no fault
 9 mu0 0.12 rail, speed and decel dead from 0 s (fallback at once)
10 250 t, 50 per mille, 4.5 m/s, no device, speed and decel dead from 0 s (infeasible)
11 harsh sensors (the stress suite's end of every typical range), no fault, 5 seeds
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

#: the falling-friction rail of cases 8 and 9 (mu0 set per case)
def _rail(mu0: float) -> dict[str, float]:
    return {"mu0": mu0, "A": 0.3, "B": 1.0, "kA": 1.0, "kS": 0.4}


BASE = {"mass_t": 60.0, "slope_permille": 35.0, "rail": "dirty", "speed_m_s": 3.5,
        "device_available": True}
HARSH = {"wheel_teeth": 40, "wheel_window_s": 0.04, "wheel_jitter": 0.01,
         "wheel_noise_m_s": 0.05, "wheel_diameter_error": 0.03, "radar_noise_m_s": 0.05,
         "radar_bias": 0.03, "radar_bias_spread": 0.03, "radar_period_s": 0.2,
         "radar_min_speed_m_s": 0.3, "radar_dropout": 0.05, "accel_noise_m_s2": 0.02,
         "accel_bias_m_s2": 0.05, "torque_noise_nm": 20.0, "latency_s": 0.03}


def _drift(channel: Any, rate: float, start: float = 0.0) -> dict[str, Any]:
    return {"channel": channel, "kind": "drift", "start_s": start, "rate": rate}


def _dead(channel: Any, start: float = 0.0) -> dict[str, Any]:
    return {"channel": channel, "kind": "dead", "start_s": start}


def cases() -> list[tuple[str, dict[str, Any], dict[str, Any], int]]:
    """(label, scenario, env settings, seed) of every case, faulted and fault-free."""
    out: list[tuple[str, dict[str, Any], dict[str, Any], int]] = []

    def add(num: int, label: str, cfg: dict[str, Any], faults: list, seed: int = 1,
            sensors: dict | None = None) -> None:
        kw: dict[str, Any] = {"sensor_faults": faults} if faults else {}
        if sensors:
            kw["sensors"] = sensors
        out.append((f"{num:2d} {label}", cfg, kw, seed))

    slow = {**BASE, "speed_m_s": 3.0}
    for num, cfg in ((1, BASE), (4, slow), (8, None), (9, None), (10, None)):
        if cfg is not None:
            add(num, "fault-free", cfg, [])
    for rate in (0.03, 0.05, 0.1):
        add(1, f"speed drift +{rate}", BASE, [_drift("speed", rate)])
    for rate in (-0.03, -0.05):
        add(2, f"speed drift {rate}", BASE, [_drift("speed", rate)])
    add(3, "speed drift -0.1", BASE, [_drift("speed", -0.1)])
    for start in (0.15, 2.0):
        add(4, f"speed dead from {start} s", slow, [_dead("speed", start)])
    add(5, "speed dead from 0 s", slow, [_dead("speed")])
    add(6, "axle_2_wheels drift +0.05", BASE, [_drift("axle_2_wheels", 0.05)])
    add(7, "axle_2_wheels drift -0.05", BASE, [_drift("axle_2_wheels", -0.05)])
    patch = {"mass_t": 40.0, "slope_permille": 10.0, "rail": "dry", "speed_m_s": 3.0,
             "device_available": True,
             "rail_sections": [{"start_m": 3.0, "end_m": 23.0, "rail": _rail(0.06)}]}
    add(8, "patch mu0 0.06, no fault", patch, [])
    low = {**BASE, "rail": _rail(0.12), "speed_m_s": 3.0}
    add(9, "fault-free", low, [])
    add(9, "speed+decel dead from 0 s", low, [_dead("speed+decel")])
    heavy = {"mass_t": 250.0, "slope_permille": 50.0, "rail": "dirty", "speed_m_s": 4.5,
             "device_available": False}
    add(10, "fault-free", heavy, [])
    add(10, "speed+decel dead from 0 s", heavy, [_dead("speed+decel")])
    for seed in range(1, 6):
        add(11, f"harsh sensors, seed {seed}", slow, [], seed=seed, sensors=HARSH)
    return out


def run(policy: str, numbers: set[int] | None) -> list[str]:
    """One line per case for `policy` (a spec of agents.loading)."""
    from agents.baselines import feasible
    from agents.loading import load_policy, parse_spec
    from envs.scenarios import make_scenario
    from train.batched import Job, run_episodes

    todo = [c for c in cases() if numbers is None or int(c[0].split()[0]) in numbers]
    pol = load_policy(policy)
    eps = run_episodes(pol, [Job(cfg, seed, label, kw) for label, cfg, kw, seed in todo],
                       parse_spec(policy).label)
    lines = []
    for (label, cfg, _, _), ep in zip(todo, eps):
        d = ep.diagnostics or {}
        iso = ", ".join(f"{c} {v['reason']} {v['t_s']:.1f}s"
                        for c, v in (d.get("isolated") or {}).items()) or "-"
        fb = d.get("fallback_s")
        stop = f"{ep.stop_distance_m:6.2f}" if ep.stopped else f"  none"
        extra = "" if feasible(make_scenario(cfg)) else " (oracle: infeasible)"
        lines.append(f"{policy:8s} {label:30s} {'ok ' if ep.success else 'NO '} stop {stop} m "
                     f"dist {ep.distance_m:5.1f} lock {100 * ep.lock_time_share:4.1f}% "
                     f"peak {ep.peak_slip:4.2f} t {ep.steps * 0.1:5.1f}s timer "
                     f"{d.get('timer_s', 0.0):4.1f}s rolls {d.get('rolling_checks', 0)} "
                     f"fallback {'-' if fb is None else f'{fb:.1f}s'} iso [{iso}]{extra}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", action="append", help="spec (default: slip and default)")
    ap.add_argument("--cases", type=int, nargs="*", help="case numbers (default: all)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    for policy in args.policy or ["slip", "default"]:
        for line in run(policy, set(args.cases) if args.cases else None):
            print(line, flush=True)
    print(f"[{time.perf_counter() - t0:.0f} s]", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
