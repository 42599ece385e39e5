"""`minebrake leaderboard`: benchmark results files ranked in one table beside the shipped
controllers of the same benchmark (train.leaderboard)."""

from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("leaderboard", help="rank the controllers of benchmark results files "
                                           "(results.json) beside the shipped ones",
                       description="Rank every controller of one or more results.json files "
                                   "that `minebrake benchmark` or `minebrake compare` wrote "
                                   "beside the shipped controllers' results of the same "
                                   "benchmark (the default one, 100 cases per suite, and the "
                                   "quick one, --cases 20; both ship with minebrake), by success "
                                   "on the feasible cases over all suites, then by the stop "
                                   "distance against the oracle's. Privileged controllers (the "
                                   "oracle and other bounds) are listed apart. The files must be "
                                   "of one benchmark (version, suites and cases). The page goes "
                                   "to standard output unless --out names a file.")
    p.add_argument("--results", action="append", required=True, metavar="FILE",
                   help="a results.json (repeatable; a controller in several files is ranked "
                        "from the first)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="the markdown page to write (default: standard output)")
    p.add_argument("--no-references", action="store_true",
                   help="rank the files given alone, without the shipped reference results")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .cli import command_line
    from .files import atomic_write, check_out_file
    from .leaderboard import build, page_for, to_markdown

    out = check_out_file(args.out) if args.out is not None else None
    board = build(args.results, with_references=not args.no_references)
    if out is None:
        sys.stdout.write(to_markdown(board, command_line(args)))
        return 0
    path = atomic_write(out, page_for(board, out, command_line(args)))
    for r, e in board.ranked:
        print(f"{r:3d}  {e.controller}")
    for e in board.bounds:
        print(f"  -  {e.controller} (reference bound)")
    if board.note:
        print(board.note)
    print(f"leaderboard  {path}")
    return 0
