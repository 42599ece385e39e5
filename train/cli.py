"""The `minebrake` console command: one subcommand per module in `COMMANDS`.

Each module defines ``add_parser(subparsers)`` that registers its subcommand and sets
``func`` (a callable taking the parsed args and returning an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: packages of the optional `rl` extra; a command that needs one says how to install it
RL_MODULES = ("torch", "stable_baselines3", "tensorboard", "tqdm", "rich")

COMMANDS = [
    "train.simulate_cmd",
    "train.train_cmd",
    "train.evaluate_cmd",
    "train.compare_cmd",
    "train.mass_cmd",
    "train.reproduce_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="minebrake", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError) as exc:  # bad input: a clear message, no traceback
        print(f"minebrake {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name not in RL_MODULES:
            raise
        print(f"minebrake {args.command}: error: needs the RL stack ({exc.name} is missing): "
              "pip install -e '.[rl]'", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
