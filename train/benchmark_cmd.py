"""`minebrake benchmark`: policies on seven suites of distinct held-out cases (docs/benchmark.md)."""

from __future__ import annotations

import argparse
import json
import sys

from .benchmark import DEFAULT_CASES, DEFAULT_POLICIES, SUITES
from .references import CASES as REFERENCE_CASES
from .sweep import BACKENDS


#: cases per suite of the quick benchmark, whose shipped reference results rank a quick run
QUICK_CASES = min(REFERENCE_CASES)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("benchmark", help="policies on the held-out benchmark suites "
                                         "(success, stop distance vs the oracle, CIs)",
                       description="Run each policy once on every case of the held-out "
                                   "benchmark suites (docs/benchmark.md), beside the oracle, "
                                   "and write results.md, results.csv, results.json, "
                                   "episodes.csv and paired_stop.png to --out. `minebrake "
                                   "leaderboard --results OUT/results.json` ranks the run "
                                   "beside the shipped controllers: they ship with results of "
                                   f"the default benchmark ({DEFAULT_CASES} cases per suite) "
                                   f"and of the quick one (--cases {QUICK_CASES}).")
    p.add_argument("--policy", action="append", default=None,
                   help="a saved model path, a baseline, or package.module:attr (a controller of "
                        "your own, docs/controllers.md), as for evaluate (repeatable; default: "
                        f"{' '.join(DEFAULT_POLICIES)}); the oracle always runs as the reference")
    p.add_argument("--suites", nargs="+", default=None, metavar="SUITE",
                   help=f"suites to run (default: all of {' '.join(SUITES)}; opt-in: "
                        "fault-sweep double-faults)")
    p.add_argument("--cases-file", action="append", default=None, metavar="FILE",
                   help="also run the cases of a cases file exactly (as minebrake falsify "
                        "writes them; repeatable); with no --suites, only those")
    p.add_argument("--cases", default=str(DEFAULT_CASES), help="distinct cases per suite")
    p.add_argument("--workers", default="2", help="worker processes")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="parallel backend: a process pool, or Ray (pip install 'minebrake[ray]')")
    p.add_argument("--out", default="results/benchmark", help="folder for tables and the plot")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _count(flag: str, text: str) -> int:
    """A positive integer option, else a ValueError naming the flag."""
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"argument {flag}: expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise ValueError(f"argument {flag}: must be >= 1, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    from .benchmark import (check_suites, load, report_meta, run_benchmark, summarize,
                            to_markdown, with_reference, write_reports)
    from .cli import command_line
    from .files import check_out_dir

    cases = _count("--cases", args.cases)
    workers = _count("--workers", args.workers)
    files = [f"file:{f}" for f in args.cases_file or []]
    named = args.suites or ([] if files else SUITES)
    suites = check_suites([s for arg in named for s in arg.split(",") if s] + files)
    specs = with_reference(args.policy or list(DEFAULT_POLICIES))
    for spec in specs:  # a bad --policy fails now, before any work
        load(spec)
    check_out_dir(args.out, "--out")  # the reports are written at the end

    def progress(done: int, total: int) -> None:
        if not args.json:
            print(f"\r  ran {done}/{total} episodes", end="", file=sys.stderr, flush=True)

    if not args.json:
        print(f"benchmark: {len(suites)} suite(s) x {cases} cases x {len(specs)} policies on "
              f"{workers} worker(s)", file=sys.stderr)
    try:
        rows = run_benchmark(specs, suites, cases, workers, args.backend, progress)
    finally:  # end the progress line, also on Ctrl-C or an error
        if not args.json and workers == 1:
            print(file=sys.stderr)
    summary = summarize(rows)
    meta = report_meta(suites, cases, rows, specs, command_line(args))
    paths = write_reports(summary, rows, meta, args.out)
    if args.json:
        print(json.dumps({"meta": meta, "results": summary}))
    else:
        print(to_markdown(summary))
        for k, v in paths.items():
            print(f"{k:10s} {v}")
    return 0
