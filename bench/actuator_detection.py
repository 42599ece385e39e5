"""Detection time per actuator-fault kind, the torque-sensor faults' calls and the false
notices of the actuator monitor (agents/supervision/actuator.py). Prints figures.

    python bench/actuator_detection.py [--cases 20] [--controller slip|const]

On the development set (train.benchmark.development_cases, never the benchmark's cases): each
actuator kind on the first `--cases` trains of the `random` suite, the target alternating
between the axles, the start cycling through 0, 1 and 3 s, the kind's parameter drawn on its
typical range; the torque-sensor faults (dead, stuck, drift, noisy) the same way; and the
fault-free cases of the `random`, `adhesion`, `patch`, `sensors`, `no-device` and `stress`
suites. The controller (`slip`: the slip controller, bare; `const`: 1000 N m per wheel,
magnet down) reads the monitor's controller view, its commands are corrected by the
monitor's factors and magnet override, and the monitor is fed what the env was commanded.
A fault counts where it began before the run ended (a magnet fault where the device is
fitted and a lowering command began at or after its start; for `drops_off`, where the magnet
was commanded down at all).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from agents.slip import SlipController
from agents.supervision.actuator import ActuatorMonitor
from envs.physics.actuators import ACTUATOR_FAULT_KINDS, targets_of
from envs.registration import ENV_ID
from envs.rules import MAX_TORQUE_NM
from train.benchmark import development_cases

FAULT_FREE = ("random", "adhesion", "patch", "sensors", "no-device", "stress")
TORQUE_SENSOR_FAULTS = ({"kind": "dead"}, {"kind": "stuck"}, {"kind": "drift", "rate": -100.0},
                        {"kind": "drift", "rate": 400.0}, {"kind": "noisy", "factor": 10.0})
STARTS = (0.0, 1.0, 3.0)


def episode(case: Any, extra: dict[str, Any], controller: str, respond: bool = True
            ) -> dict[str, Any]:
    """One run of `case` with the faults `extra`: the monitor's diagnostics and the outcome."""
    kw = {**case.env_kwargs, **extra}
    env = gym.make(ENV_ID, scenario=case.config, observation="sensors", per_axle=True, **kw)
    obs, _ = env.reset(seed=case.seed)
    mon = ActuatorMonitor()
    mon.reset(1)
    pol = None
    if controller == "slip":
        pol = SlipController(action_dim=3)
        pol.bind(env.unwrapped)
    cmd, start, mag_down_t = np.zeros((1, 3)), True, []
    info: dict[str, Any] = {}
    for _ in range(600):
        f, lower, _ = mon.update(obs[None].astype(np.float64), cmd, np.array([start]))
        seen = mon.controller_view(obs[None])[0] if respond else obs
        if pol is None:
            act = np.array([0.0, 0.0, 1.0])
        else:
            act, _ = pol.predict(seen[None], episode_start=np.array([start]))
            act = np.asarray(act, dtype=np.float64).reshape(-1)
        start = False
        tq = (np.clip(act[:2], -1.0, 1.0) + 1.0) * 0.5 * MAX_TORQUE_NM
        mag = 1.0 if act[2] > 0.0 else 0.0
        if respond:
            tq = np.minimum(tq * f[0], MAX_TORQUE_NM)
            mag = 1.0 if lower[0] else mag
        if mag > 0.0 and cmd[0, 2] == 0.0:  # a lowering command begins
            mag_down_t.append(float(mon.S["t"][0]))
        cmd = np.array([[tq[0], tq[1], mag]])
        a = np.array([2.0 * tq[0] / MAX_TORQUE_NM - 1.0, 2.0 * tq[1] / MAX_TORQUE_NM - 1.0,
                      1.0 if mag > 0.0 else -1.0], np.float32)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    mon.update(obs[None].astype(np.float64), cmd, np.array([False]))
    return {"diag": mon.diagnostics(0), "t_end": float(info["time_s"]),
            "success": bool(info["success"]), "mag_down_t": mag_down_t,
            "device": bool(case.config["device_available"])}


def draw_params(kind: str, rng: np.random.Generator) -> dict[str, float]:
    return {name: float(rng.uniform(*p.typical))
            for name, p in ACTUATOR_FAULT_KINDS[kind].params.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--controller", choices=("slip", "const"), default="slip")
    args = ap.parse_args()
    t0 = time.time()
    rng = np.random.default_rng(34)
    trains = development_cases(args.cases, ["random"])
    print(f"controller {args.controller}, {len(trains)} development trains of `random`")
    print("| kind | cases | noticed | right target | kind right | notice mean s | max s |"
          " stops (with response) | stops (monitor off) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind in ACTUATOR_FAULT_KINDS:
        tg = targets_of(kind)
        n = noticed = right = kind_ok = ok_on = ok_off = 0
        times: list[float] = []
        for j, case in enumerate(trains):
            start = STARTS[j % len(STARTS)]
            target = tg[j % len(tg)]
            fault = {"target": target, "kind": kind, "start_s": start, **draw_params(kind, rng)}
            ep = episode(case, {"actuator_faults": [fault]}, args.controller)
            # a magnet that drops off acts on a down command in force at its start, one that
            # fails to lower or lowers late on a lowering command given from its start on
            lowering = [t for t in ep["mag_down_t"] if t >= start - 1e-6]
            if ep["t_end"] < start or (target == "magnet" and not (ep["device"] and (
                    lowering or (kind == "drops_off" and ep["mag_down_t"])))):
                continue  # the fault never acted
            n += 1
            off = episode(case, {"actuator_faults": [fault]}, args.controller, respond=False)
            ok_on += ep["success"]
            ok_off += off["success"]
            notes = ep["diag"]["actuators"]
            if notes:
                noticed += 1
                if target in notes:
                    right += 1
                    times.append(max(notes[target]["t_s"] - start, 0.0))
                    kind_ok += notes[target]["kind"] == kind
        mean = f"{np.mean(times):.2f}" if times else "-"
        mx = f"{np.max(times):.2f}" if times else "-"
        print(f"| {kind} | {n} | {noticed} | {right} | {kind_ok} | {mean} | {mx} | {ok_on} |"
              f" {ok_off} |")
    print()
    print("| torque-sensor fault | cases | called sensor | called actuator | neither |")
    print("|---|---|---|---|---|")
    for spec in TORQUE_SENSOR_FAULTS:
        n = sens = actu = 0
        for j, case in enumerate(trains):
            start = STARTS[j % len(STARTS)]
            ch = ("torque_1", "torque_2")[j % 2]
            ep = episode(case, {"sensor_faults": [{"channel": ch, "start_s": start, **spec}]},
                         args.controller)
            if ep["t_end"] < start:
                continue
            n += 1
            actu += bool(ep["diag"]["actuators"])
            sens += ch in ep["diag"]["torque_sensors"]
        label = " ".join(f"{k}={v}" for k, v in spec.items())
        print(f"| {label} | {n} | {sens} | {actu} | {n - sens - actu} |")
    print()
    cases = development_cases(args.cases, list(FAULT_FREE))
    false = [c.id for c in cases
             if (d := episode(c, {}, args.controller)["diag"])["actuators"]
             or d["torque_sensors"]]
    print(f"fault-free development cases: {len(cases)}, with a notice: {len(false)} {false}")
    print(f"({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
