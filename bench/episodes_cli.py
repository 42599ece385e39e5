"""The command line shared by the scripts that read a benchmark's ``episodes.csv``
(bench/head_to_head.py, bench/target_misses.py): policies, ``--episodes`` and ``--against``."""

from __future__ import annotations

import argparse
import os
from typing import Any

from train.benchmark import read_episodes


def parse(description: str) -> tuple[argparse.Namespace, list[dict[str, Any]]]:
    """The parsed arguments and the file's rows, `--against` and every policy named checked
    against the file (a one-line exit naming the missing one)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("policies", nargs="*")
    ap.add_argument("--episodes", default="docs/results/episodes.csv")
    ap.add_argument("--against", default="slip")
    args = ap.parse_args()
    if not os.path.isfile(args.episodes):
        raise SystemExit(f"no {args.episodes}: run `minebrake compare --model default --out "
                         f"docs/results` (or `minebrake benchmark --out DIR`) first")
    rows = read_episodes(args.episodes)
    names = sorted({r["policy"] for r in rows})
    if args.against not in names:
        raise SystemExit(f"--against {args.against!r} is not in {args.episodes}: {names}")
    for p in args.policies:
        if p not in names:
            raise SystemExit(f"policy {p!r} is not in {args.episodes}: {names}")
    return args, rows
