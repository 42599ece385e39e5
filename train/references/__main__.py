"""Regenerate the shipped reference results from a checkout: ``python -m train.references``.

Runs ``minebrake benchmark`` of every shipped controller (:data:`SPECS`) at each size of
:data:`CASES` (or those given with ``--cases``), writes each run's results.json to
train/references/benchmark-<cases>.json, keeps docs/results/leaderboard.json (the copy the
docs name) equal to the 100-case one, and rewrites docs/leaderboard.md from it. The runs' own
folders are results/references/benchmark-<cases>/. The default benchmark takes several minutes
on 2 cores, the quick one about a fifth of that.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from . import CASES, REFERENCES_DIR, SPECS, file_name

REPO = REFERENCES_DIR.parents[1]
#: the docs' copy of the default benchmark's reference, and the page generated from it
DOCS_COPY = Path("docs/results/leaderboard.json")
PAGE = Path("docs/leaderboard.md")


def benchmark_args(cases: int, workers: int) -> list[str]:
    """The `minebrake benchmark` arguments of the reference of `cases` cases per suite."""
    args = ["benchmark"] + [a for spec in SPECS for a in ("--policy", spec)]
    if cases != 100:
        args += ["--cases", str(cases)]
    return args + ["--workers", str(workers), "--out", f"results/references/benchmark-{cases}"]


def regenerate(cases: list[int], workers: int) -> list[Path]:
    """Run each reference's benchmark from the checkout's root and install its results."""
    from ..cli import main
    from ..files import atomic_write

    if not (REPO / "pyproject.toml").is_file() or not (REPO / "train" / "models").is_dir():
        raise SystemExit(f"python -m train.references runs from a checkout; {REPO} is none")
    os.chdir(REPO)  # the specs name the shipped models by their paths in the checkout
    written = []
    for n in cases:
        args = benchmark_args(n, workers)
        if main(args) != 0:
            raise SystemExit(f"minebrake {' '.join(args)} failed")
        data = (Path(args[-1]) / "results.json").read_bytes()
        written.append(atomic_write(REFERENCES_DIR / file_name(n), data))
        if n == 100:
            written.append(atomic_write(DOCS_COPY, data))
            board = ["leaderboard", "--results", str(Path("train/references") / file_name(n)),
                     "--out", str(PAGE)]
            if main(board) != 0:
                raise SystemExit(f"minebrake {' '.join(board)} failed")
            written.append(PAGE)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.references", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", type=int, nargs="+", default=list(CASES), choices=CASES,
                   help="which references to rerun (default: %(default)s)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    args = p.parse_args(argv)
    for path in regenerate(args.cases, args.workers):
        print(f"wrote  {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
