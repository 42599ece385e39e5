"""`minebrake compare`: the main job - train PPO, then evaluate it beside the baselines.

With no arguments: trains PPO on the randomized training distribution with the embedded
defaults below (sized to finish, evaluation included, in about 15 minutes on 2 cores),
then evaluates it beside fixed torque 1147 N m (magnet off and on), best fixed torque
(magnet off and on), slip control and the oracle on the `slopes` set (0..50 per mille)
with randomized rail conditions, prints the table and where the CSV and plots are.

The PPO run goes to ``OUT/ppo``. The main job owns OUT: a second `compare` into the same OUT
says so and replaces the previous comparison (its run folder and its reports) before it trains,
so no file of the old run is ever reported as the new one's. Files in OUT/ppo that a training
run does not write are never deleted: the command refuses instead.
"""

from __future__ import annotations

import argparse
import sys
import time

COMPARE_TIMESTEPS = 1_000_000  # PPO env steps of the default run (~8 min on 2 cores)
COMPARE_EPISODES = 8  # per slope scenario
BASELINES = ("fixed:1147", "fixed:1147+magnet", "best-fixed", "best-fixed+magnet", "slip", "oracle")
#: what a comparison writes in OUT besides the run folder OUT/ppo
REPORTS = ("results.csv", "results.md", "results.json", "episodes.csv", "stop_vs_slope.png",
           "trajectories_paper-stage2.png")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="train PPO and compare it with the baselines on slopes")
    p.add_argument("--timesteps", type=int, default=COMPARE_TIMESTEPS, help="PPO training steps")
    p.add_argument("--model", default=None,
                   help="skip training and compare this saved model ('default' = shipped model)")
    p.add_argument("--episodes", type=int, default=COMPARE_EPISODES, help="episodes per slope")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, default=None)
    p.add_argument("--workers", type=int, default=2, help="evaluation worker processes")
    p.add_argument("--out", default="results/compare", help="output folder")
    p.set_defaults(func=run)


def _say(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run(args: argparse.Namespace) -> int:
    from .evaluate_cmd import resolve
    from .evaluation import (evaluate, overall_markdown, plot_stop_vs_slope, plot_trajectories,
                             record_trajectories, summarize, write_reports)
    from .files import check_out_dir
    from .training import prepare_run_folder, train

    if args.timesteps < 1 or args.episodes < 1 or args.workers < 1:
        raise ValueError("--timesteps, --episodes and --workers must be >= 1")
    if args.n_envs is not None and args.n_envs < 1:
        raise ValueError(f"--n-envs must be >= 1, got {args.n_envs}")
    out = check_out_dir(args.out, "--out")  # before any training or evaluation
    ppo = out / "ppo"
    if args.model is None:
        if ppo.is_dir() and any(ppo.iterdir()):
            _say(f"replacing the previous comparison in {out} (its PPO run and reports)")
        prepare_run_folder(ppo, overwrite=True)  # nothing of an old comparison stays
        for name in REPORTS:
            (out / name).unlink(missing_ok=True)
    t0 = time.time()
    if args.model is None:
        _say(f"1/3 training PPO for {args.timesteps} steps on the randomized scenarios "
             f"(out: {ppo}) ...")
        model = str(train("ppo", args.timesteps, None, args.seed, args.n_envs, ppo,
                          progress_bar=True))
        _say(f"    trained in {time.time() - t0:.0f} s: {model}")
    else:
        model = resolve([args.model])[0]
        _say(f"1/3 using the saved model {model}")
    policies = [model, *BASELINES]
    names = {model: "ppo"}
    _say(f"2/3 evaluating {len(policies)} policies on slopes 0..50 per mille, {args.episodes} "
         "episodes each, randomized rail conditions ...")

    def progress(done: int, total: int, pol: str) -> None:
        print(f"\r    {done}/{total} episodes", end="", file=sys.stderr, flush=True)

    t1 = time.time()
    try:
        eps = evaluate(policies, "slopes", args.episodes, args.seed, True, workers=args.workers,
                       progress=progress)
    finally:  # end the progress line, also on Ctrl-C or an error
        print(file=sys.stderr)
    for e in eps:
        e.policy = names.get(e.policy, e.policy)
    _say(f"    evaluated in {time.time() - t1:.0f} s")
    _say("3/3 writing tables and plots ...")
    summary = summarize(eps)
    paths = write_reports(summary, eps, out)
    paths["stop_vs_slope"] = plot_stop_vs_slope(eps, out / "stop_vs_slope.png")
    trajs = record_trajectories([model, "best-fixed+magnet", "fixed:1147", "oracle"],
                                "paper-stage2", args.seed)
    trajs = {names.get(k, k): v for k, v in trajs.items()}
    paths["trajectories"] = plot_trajectories(trajs, out / "trajectories_paper-stage2.png",
                                              title="paper-stage2 (58 t, 35 per mille, dirty rail)")
    print()
    print(overall_markdown(summary))
    ppo, bf, orc = summary["ppo"]["all"], summary["best-fixed"]["all"], summary["oracle"]["all"]
    gap = ppo["feasible_mean_stop_distance_m"] / orc["feasible_mean_stop_distance_m"] - 1.0
    print(f"PPO on feasible episodes: success {100 * ppo['feasible_success_rate']:.1f} % "
          f"(target >= 95 %), best fixed torque {100 * bf['feasible_success_rate']:.1f} %, "
          f"best fixed + magnet {100 * summary['best-fixed+magnet']['all']['feasible_success_rate']:.1f} %; "
          f"mean stop distance {100 * gap:+.1f} % vs the oracle (target within 10 %)")
    for k, v in paths.items():
        print(f"  {k:14s} {v}")
    _say(f"done in {time.time() - t0:.0f} s")
    return 0
