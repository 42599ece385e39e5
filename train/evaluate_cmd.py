"""`minebrake evaluate`: policies (saved models or baselines) on scenario sets."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .sweep import BACKENDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate policies on scenario sets (table, CSV, plots)")
    p.add_argument("--policy", action="append", required=True,
                   help="a saved model path or a baseline: fixed:<Nm>[+magnet], "
                        "best-fixed[+magnet], slip, oracle (repeatable); 'default' = the "
                        "shipped learned controller; package.module:attr = a controller of "
                        "your own (docs/controllers.md)")
    p.add_argument("--scenarios", action="append", default=None,
                   help="scenario set or name (repeatable): slopes, paper, paper-stage1, slope-20 ...")
    p.add_argument("--episodes", type=int, default=8, help="episodes per scenario")
    p.add_argument("--seed", type=int, default=0,
                   help="the evaluation's seed: each episode's reset seed and rail derive from it")
    p.add_argument("--fixed-rail", action="store_true",
                   help="keep each scenario's rail condition in sets that draw a random rail per "
                        "episode (slopes); named scenarios always keep theirs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", default="results/evaluate", help="folder for CSV, markdown, plots")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="parallel backend: a process pool, or Ray (pip install 'minebrake[ray]')")
    p.add_argument("--plot-scenario", default="paper-stage2",
                   help="scenario of the six trajectory panels (paper Fig. 3/4)")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(func=run)


def resolve(specs: list[str]) -> list[str]:
    """Specs as given: `load_policy` resolves ``default`` itself (agents.loading)."""
    return list(specs)


def run(args: argparse.Namespace) -> int:
    from .evaluation import (evaluate, plot_stop_vs_slope, plot_trajectories, record_trajectories,
                             summarize, to_markdown, write_reports)
    from .files import check_out_dir

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    check_out_dir(args.out, "--out")  # before any evaluation; reports are written at the end
    if not args.no_plots:
        from envs.scenarios import make_scenario

        make_scenario(args.plot_scenario)  # a bad --plot-scenario fails now, not after the work
    policies = resolve(args.policy)
    scenarios = args.scenarios or ["slopes"]

    def progress(done: int, total: int, pol: str) -> None:
        if not args.json:
            print(f"\r  evaluated {done}/{total} episodes ({pol})", end="", file=sys.stderr, flush=True)

    try:
        eps = evaluate(policies, scenarios, args.episodes, args.seed, not args.fixed_rail,
                       workers=args.workers, progress=progress, backend=args.backend)
    finally:  # end the progress line, also on Ctrl-C or an error
        if not args.json:
            print(file=sys.stderr)
    summary = summarize(eps)
    paths = write_reports(summary, eps, args.out)
    if not args.no_plots:
        out = Path(args.out)
        paths["stop_vs_slope"] = plot_stop_vs_slope(eps, out / "stop_vs_slope.png")
        trajs = record_trajectories(policies, args.plot_scenario, args.seed)
        paths["trajectories"] = plot_trajectories(trajs, out / "trajectories.png",
                                                  title=f"scenario {args.plot_scenario}")
    if args.json:
        print(json.dumps({pol: {sc: m for sc, m in scs.items()} for pol, scs in summary.items()}))
    else:
        print(to_markdown(summary))
        for k, v in paths.items():
            print(f"{k:14s} {v}")
    return 0
