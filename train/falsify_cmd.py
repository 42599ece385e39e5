"""`minebrake falsify`: search for cases where a policy fails a stop that the same case without
its fault makes with a margin to spare (train/falsify.py, docs/benchmark.md)."""

from __future__ import annotations

import argparse
import json
import sys

from .falsify import DEFAULT_BUDGET, DEFAULT_MARGIN_M, DEFAULT_SCREEN


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("falsify", help="search the faults and trains for cases a policy fails "
                                       "(CMA-ES); writes them as a cases file")
    p.add_argument("--policy", required=True,
                   help="a saved model path, a baseline, or package.module:attr, as for benchmark")
    p.add_argument("--budget", default=str(DEFAULT_BUDGET),
                   help=f"cases to run, each with and without its fault (default {DEFAULT_BUDGET})")
    p.add_argument("--margin", default=str(DEFAULT_MARGIN_M),
                   help="m: a case counts when its fault-free run (for an actuator fault, the "
                        f"fault-aware oracle) stops this far inside 40 m (default {DEFAULT_MARGIN_M:g})")
    p.add_argument("--screen", default=str(DEFAULT_SCREEN),
                   help=f"screening cases per fault type and target (default {DEFAULT_SCREEN})")
    p.add_argument("--kinds", nargs="+", default=None, metavar="TYPE",
                   help="only these fault types (labels of train.benchmark.fault_space)")
    p.add_argument("--seed", default="0", help="the search's seed")
    p.add_argument("--workers", default="2", help="worker processes")
    p.add_argument("--out", default="results/falsify", help="folder for cases.json and report.md")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _int(flag: str, text: str, lo: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"argument {flag}: expected an integer >= {lo}, got {text!r}") from None
    if value < lo:
        raise ValueError(f"argument {flag}: must be >= {lo}, got {value}")
    return value


def _margin(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"argument --margin: expected metres, got {text!r}") from None
    if not 0.0 <= value < 40.0:
        raise ValueError(f"argument --margin: must be in [0, 40) m, got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from .benchmark import BENCHMARK_VERSION, load
    from .cli import command_line
    from .falsify import cells, falsify, found_cases, report_markdown, write_outputs
    from .files import check_out_dir

    budget = _int("--budget", args.budget, 1)
    screen = _int("--screen", args.screen, 0)
    workers = _int("--workers", args.workers, 1)
    seed = _int("--seed", args.seed, 0)
    margin = _margin(args.margin)
    _, label = load(args.policy)  # a bad --policy fails now
    n_cells = len(cells(args.kinds))
    check_out_dir(args.out, "--out")
    bar = None
    if not args.json:
        print(f"falsify {label}: {budget} cases over {n_cells} fault types x targets, "
              f"margin {margin:g} m, on {workers} worker(s)", file=sys.stderr)
        try:
            from tqdm import tqdm

            bar = tqdm(total=budget, unit="case", file=sys.stderr)
        except ModuleNotFoundError:
            bar = None

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        result = falsify(args.policy, budget, margin, workers, seed, screen, args.kinds,
                         progress=progress)
    finally:
        if bar is not None:
            bar.close()
    meta = {"policy": args.policy, "label": label, "budget": budget, "margin_m": margin,
            "screen": screen, "seed": seed, "kinds": args.kinds,
            "benchmark_version": BENCHMARK_VERSION, "command": command_line(args),
            "cases_run": len(result.findings),
            "counted": sum(f.counted for f in result.findings),
            "failures": len(result.failures)}
    paths = write_outputs(result, label, args.out, meta)
    if args.json:
        _, notes = found_cases(result)
        print(json.dumps({"meta": meta, "found": notes,
                          "paths": {k: str(v) for k, v in paths.items()}}))
    else:
        print(report_markdown(result, label))
        for k, v in paths.items():
            print(f"{k:8s} {v}")
    return 0
