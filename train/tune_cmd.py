"""`minebrake tune-slip`: tune the wheel-slide-protection baseline on the training distribution.

The slip controller is the anchor a learned controller must beat, so it is tuned in good
faith: a grid over its set point, gain, slip filter, low-speed hold and torque memory, each
setting run on
the same oracle-feasible cases drawn from the training distribution (``DEFAULT_RANDOMIZATION``,
generator seed 0: the training side of the seed space, apart from the benchmark's), on the
`sensors` observation with its default noise. The best setting has the highest success
rate, then the shortest mean stop distance; `agents.baselines.SlipController`'s defaults are
that setting (docs/benchmark.md gives the table). A setting that does not save the paper's own
stage-1 case (`paper-stage1`, which a wheel-slide protection exists for) ranks below every one
that does.
"""

from __future__ import annotations

import argparse
import itertools
import json
from typing import Any

import numpy as np

TARGETS = (0.04, 0.05, 0.06, 0.08)
GAINS = (150.0, 250.0)
FILTERS = (1.0, 0.6)
HOLDS = (0.5, 1.0)
MEMORIES = (1.0, 0.9)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune-slip", help="tune the slip controller on the training distribution")
    p.add_argument("--cases", type=int, default=200,
                   help="training-distribution draws (the feasible ones are used; default 200)")
    p.add_argument("--seed", type=int, default=0, help="generator seed of the draws (default 0)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def tuning_cases(n: int, seed: int) -> list[dict[str, Any]]:
    """The oracle-feasible scenario configs among `n` training-distribution draws."""
    from agents.baselines import feasible
    from envs.config import DEFAULT_RANDOMIZATION, sample_config
    from envs.scenarios import make_scenario

    rng = np.random.default_rng(seed)
    draws = [sample_config(rng, DEFAULT_RANDOMIZATION) for _ in range(n)]
    return [c for c in draws if feasible(make_scenario(c))]


#: the paper's own case, which any setting must stop within 40 m without lock-up
REFERENCE_CASE = "paper-stage1"


def _episode(params: dict[str, float], scenario: Any, seed: int) -> Any:
    """One episode of the slip controller with `params` on `scenario` (its env settings)."""
    from agents.baselines import SlipController
    from envs.mine_train_env import MineTrainBrakingEnv

    from .evaluation import run_episode

    pol = SlipController(**params)
    env = MineTrainBrakingEnv(scenario=scenario, **pol.env_kwargs)
    try:
        return run_episode(pol, env, seed=seed)[0]
    finally:
        env.close()


def saves_reference(params: dict[str, float]) -> bool:
    """Whether the setting stops the paper's stage-1 train (58 t on 35 per mille, dirty rail)."""
    return bool(_episode(params, REFERENCE_CASE, seed=0).success)


def score(params: dict[str, float], cases: list[dict[str, Any]]) -> dict[str, float]:
    """Success rate and mean stop distance (distance run where it did not stop) of one setting
    (the ground-speed calibration stays at the controller's default)."""
    ok, dist = 0, []
    for j, cfg in enumerate(cases):
        ep = _episode(params, cfg, seed=j)
        ok += int(ep.success)
        dist.append(ep.stop_distance_m if ep.stop_distance_m is not None else ep.distance_m)
    return {"success_rate": ok / max(len(cases), 1), "mean_stop_distance_m": float(np.mean(dist))}


def _score_task(task: tuple[dict[str, float], list[dict[str, Any]]]) -> dict[str, Any]:
    return {**score(*task), "saves_paper_case": saves_reference(task[0])}


def run(args: argparse.Namespace) -> int:
    if args.cases < 1:
        raise ValueError(f"--cases must be >= 1, got {args.cases}")
    cases = tuning_cases(args.cases, args.seed)
    from .sweep import parallel_map

    grid = [{"slip_target": t, "gain_nm": g, "slip_filter": f, "hold_speed_m_s": h,
             "memory_share": m}
            for t, g, f, h, m in itertools.product(TARGETS, GAINS, FILTERS, HOLDS, MEMORIES)]
    scores = parallel_map(_score_task, [(params, cases) for params in grid], workers=args.workers)
    rows = [{**params, **sc} for params, sc in zip(grid, scores)]
    rows.sort(key=lambda r: (not r["saves_paper_case"], -r["success_rate"],
                             r["mean_stop_distance_m"]))
    if args.json:
        print(json.dumps({"cases": len(cases), "best": rows[0], "rows": rows}, indent=1))
        return 0
    print(f"slip controller on {len(cases)} feasible training-distribution cases "
          f"(of {args.cases} draws, seed {args.seed}), sensors observation, per axle")
    print("| slip target | gain N m | slip filter | hold below m/s | torque memory | success | "
          "mean stop m | saves paper-stage1 |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['slip_target']:g} | {r['gain_nm']:g} | {r['slip_filter']:g} | "
              f"{r['hold_speed_m_s']:g} | {r['memory_share']:g} | {100 * r['success_rate']:.1f} % | "
              f"{r['mean_stop_distance_m']:.2f} | {'yes' if r['saves_paper_case'] else 'no'} |")
    print(f"best: {rows[0]}")
    return 0
