"""`minebrake train`: train a braking controller with Stable-Baselines3 (PPO, SAC or TD3)."""

from __future__ import annotations

import argparse

from envs.scenarios import scenario_names


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train PPO / SAC / TD3 on MineTrainBraking-v0")
    p.add_argument("--algo", choices=["ppo", "sac", "td3"], default="ppo")
    p.add_argument("--timesteps", type=int, help="environment steps (default: the yaml's n_timesteps)")
    p.add_argument("--scenario", default=None,
                   help=f"train on one scenario ({', '.join(scenario_names()[:3])}, ...); "
                        "default: the randomized training distribution")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-envs", type=int, help="parallel trains (default: the yaml's n_envs)")
    p.add_argument("--out", default=None, help="output folder (default runs/<algo>)")
    p.add_argument("--eval-freq", type=int, help="env steps between evaluations (0: none)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .training import train

    if args.timesteps is not None and args.timesteps < 1:
        raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
    if args.n_envs is not None and args.n_envs < 1:
        raise ValueError(f"--n-envs must be >= 1, got {args.n_envs}")
    if args.scenario is not None:
        from envs.scenarios import make_scenario

        make_scenario(args.scenario)  # validate early
    out = args.out or f"runs/{args.algo}"
    path = train(args.algo, args.timesteps, args.scenario, args.seed, args.n_envs, out,
                 eval_freq=args.eval_freq, progress_bar=not args.no_progress, verbose=0)
    print(f"saved model: {path}")
    print(f"evaluate it: minebrake evaluate --policy {path} --policy best-fixed+magnet --policy oracle")
    return 0
