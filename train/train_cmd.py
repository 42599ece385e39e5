"""`minebrake train`: train a braking controller with Stable-Baselines3 (PPO, SAC or TD3).

A run folder (``--out``) holds one run: a folder that is not empty is refused unless
``--overwrite`` (clear it first) or ``--resume`` (continue its latest saved state). Ctrl-C
saves ``interrupted_model.zip`` and exits 130.
"""

from __future__ import annotations

import argparse

from envs.scenarios import scenario_names


def nonneg_int(text: str) -> int:
    """argparse type: an int >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train PPO / SAC / TD3 on MineTrainBraking-v2")
    p.add_argument("--algo", choices=["ppo", "sac", "td3"], default=None,
                   help="algorithm (default ppo; with --resume: the run's)")
    p.add_argument("--timesteps", type=int,
                   help="environment steps of the whole run (default: the yaml's n_timesteps; "
                        "with --resume: the run's)")
    p.add_argument("--scenario", default=None,
                   help=f"train on one scenario ({', '.join(scenario_names()[:3])}, ...); "
                        "default: the randomized training distribution")
    p.add_argument("--controller", choices=["direct", "slip-setpoint"], default=None,
                   help="direct: the policy commands torque and magnet; slip-setpoint: it sets "
                        "the slip targets of the wheel-slide protection from the sensors "
                        "(agents/learned.py; default direct, with --resume: the run's)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="train one run per seed in parallel, into OUT/seed<S> (a process "
                        "pool, or Ray with --backend ray)")
    p.add_argument("--backend", choices=["process", "ray"], default="process",
                   help="how --seeds runs in parallel (default: a process pool)")
    p.add_argument("--ray-address", default=None,
                   help="Ray cluster address for --backend ray (default: a local Ray)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel runs for --seeds (default: one per CPU core)")
    p.add_argument("--n-envs", type=int, help="parallel trains (default: the yaml's n_envs)")
    p.add_argument("--out", default=None, help="run folder (default runs/<algo>)")
    p.add_argument("--eval-freq", type=nonneg_int,
                   help="env steps between evaluations (0: none; default: the yaml's)")
    p.add_argument("--checkpoints", type=nonneg_int, default=None,
                   help="at most this many checkpoints, a whole number of rollouts apart "
                        "(0: none; default 10)")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--overwrite", action="store_true",
                       help="clear a previous run in --out first")
    again.add_argument("--resume", action="store_true",
                       help="continue the run in --out from its latest checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _train_seed(task: dict) -> str:
    """One run of a --seeds sweep (a top-level function: picklable for pools and Ray)."""
    from .training import train

    return str(train(**task))


def run_seeds(args: argparse.Namespace, out: str) -> int:
    """`--seeds`: one run per seed into OUT/seed<S>, in parallel."""
    from pathlib import Path

    from .files import check_out_dir
    from .sweep import parallel_map
    from .training import prepare_run_folder

    if args.resume or args.seed is not None:
        raise ValueError("--seeds trains fresh runs: it takes neither --resume nor --seed")
    check_out_dir(out, "--out")
    tasks = []
    for s in dict.fromkeys(args.seeds):
        run_dir = Path(out) / f"seed{s}"
        prepare_run_folder(run_dir, overwrite=args.overwrite)  # refuse before any training
        tasks.append(dict(algo=args.algo, timesteps=args.timesteps, scenario=args.scenario,
                          seed=int(s), n_envs=args.n_envs, out=str(run_dir),
                          eval_freq=args.eval_freq, progress_bar=False, verbose=0,
                          overwrite=args.overwrite, checkpoints=args.checkpoints,
                          controller=args.controller))
    paths = parallel_map(_train_seed, tasks, workers=args.workers or min(len(tasks), 2),
                         backend=args.backend, ray_address=args.ray_address)
    for task, path in zip(tasks, paths):
        print(f"seed {task['seed']}: saved model: {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    from .training import resume_plan, train

    if args.timesteps is not None and args.timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.n_envs is not None and args.n_envs < 1:
        raise ValueError(f"--n-envs must be >= 1, got {args.n_envs}")
    if args.scenario is not None:
        from envs.scenarios import make_scenario

        make_scenario(args.scenario)  # validate early
    out = args.out or f"runs/{args.algo or 'ppo'}"
    if args.seeds is not None:
        return run_seeds(args, out)
    if args.resume:  # checked here too, to say what goes on before training
        plan = resume_plan(out, algo=args.algo, scenario=args.scenario, seed=args.seed,
                           n_envs=args.n_envs, timesteps=args.timesteps)
        print(f"resuming the run in {out} from {plan['path']} "
              f"({plan['done']} of {plan['total']} steps done)", flush=True)
    path = train(args.algo, args.timesteps, args.scenario, args.seed, args.n_envs, out,
                 eval_freq=args.eval_freq, progress_bar=not args.no_progress, verbose=0,
                 overwrite=args.overwrite, resume=args.resume, checkpoints=args.checkpoints,
                 controller=args.controller)
    print(f"saved model: {path}")
    print(f"evaluate it: minebrake evaluate --policy {path} --policy best-fixed+magnet --policy oracle")
    return 0
