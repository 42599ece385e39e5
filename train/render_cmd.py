"""`minebrake render`: an animation (GIF) of one episode of a policy on a scenario."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="write a GIF of one episode of a policy on a scenario",
                       description="Run one episode of a policy with the env's rgb_array "
                                   "renderer and write its frames as a looping GIF: the train on "
                                   "the slope with the 40 m mark, wheels coloured by slip, and "
                                   "the speed and slip so far.")
    p.add_argument("--policy", default="slip",
                   help="a baseline, a saved model path, 'default' or package.module:attr (a "
                        "controller of your own, docs/controllers.md); default: slip")
    p.add_argument("--scenario", default="paper-stage2",
                   help="a scenario name (paper-stage1, paper-stage2, slope-20 ...) or a "
                        "benchmark case id such as random-062 (its scenario, sensors and seed); "
                        "default: paper-stage2")
    p.add_argument("--seed", type=int, default=None,
                   help="reset seed (default: a benchmark case's own, else 0)")
    p.add_argument("--every", type=int, default=1,
                   help="keep one frame every N control steps (default: 1)")
    p.add_argument("--fps", type=float, default=None,
                   help="frames per second of the GIF (default: real time)")
    p.add_argument("--out", default="results/render/episode.gif", help="the GIF to write")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def failure_reasons(rec: Any) -> list[str]:
    """Why an episode is no success (envs.rules.is_success: stopped, within 40 m, no wheel
    ever locked), one phrase per broken rule; empty for a success."""
    from envs.rules import BRAKING_PATH_LIMIT_M

    if rec.success:
        return []
    reasons = []
    if rec.wheel_lock:
        share = rec.lock_time_s / max(rec.steps * rec.dt, 1e-12)
        reasons.append(f"a wheel locked ({100 * share:.0f} % of the episode, "
                       f"{rec.lock_time_s:.1f} s)")
    if rec.stop_distance_m is not None:
        if rec.stop_distance_m > BRAKING_PATH_LIMIT_M:
            reasons.append(f"it stopped {rec.stop_distance_m - BRAKING_PATH_LIMIT_M:.1f} m past "
                           f"the {BRAKING_PATH_LIMIT_M:g} m limit")
    elif rec.end_reason == "overshoot":
        reasons.append(f"it ran on to {rec.distance_m:.1f} m, past the {BRAKING_PATH_LIMIT_M:g} m "
                       "limit and its margin, without stopping")
    elif rec.end_reason == "runaway":
        reasons.append("it ran away (its speed rose past the runaway margin above its initial "
                       "speed)")
    else:
        reasons.append(f"it had not stopped at the {rec.steps * rec.dt:.0f} s time limit "
                       f"({rec.distance_m:.1f} m)")
    return reasons


def run(args: argparse.Namespace) -> int:
    from .animation import render_episode
    from .files import check_out_file

    if args.every < 1:
        raise ValueError(f"--every must be >= 1, got {args.every}")
    if args.fps is not None and not (math.isfinite(args.fps) and 0 < args.fps <= 100):
        raise ValueError(f"--fps must be in (0, 100], got {args.fps:g}")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    check_out_file(args.out)
    rec, path = render_episode(args.policy, args.scenario, args.out, fps=args.fps,
                               every=args.every, seed=args.seed)
    summary = {"policy": rec.policy, "scenario": rec.scenario, "seed": rec.seed,
               "steps": rec.steps, "frames": len(rec.frames), "success": rec.success,
               "stop_distance_m": rec.stop_distance_m, "distance_m": rec.distance_m,
               "wheel_lock": rec.wheel_lock, "lock_time_s": rec.lock_time_s,
               "failure_reasons": failure_reasons(rec), "out": str(path)}
    if args.json:
        print(json.dumps(summary))
    else:
        stop = (f"stopped at {rec.stop_distance_m:.1f} m" if rec.stop_distance_m is not None
                else f"did not stop ({rec.distance_m:.1f} m)")
        outcome = "success" if rec.success else "no success: " + "; ".join(summary[
            "failure_reasons"])
        print(f"{rec.policy} on {rec.scenario} (seed {rec.seed}): {stop}, {outcome}; "
              f"{len(rec.frames)} frames of {rec.steps} steps")
        print(f"animation  {path}")
    return 0
