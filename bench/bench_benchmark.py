"""Wall time of `minebrake benchmark`: the batched runner against the one-case path or
against another revision. Prints figures; asserts nothing.

    python bench/bench_benchmark.py [--runs 2]
    python bench/bench_benchmark.py --against REV [--runs 2]
    python bench/bench_benchmark.py --default [--runs 1]

The command timed is ``benchmark --policy slip --policy default --suites random adhesion
faults --cases 40 --workers 2`` (``--default``: the default benchmark, ``benchmark
--workers 2``), each run in a fresh process (``python -m train.cli``, the tree on
PYTHONPATH, its own output folder), its wall clock from start to exit: imports, worker
start-up and the reports included. A short run of each tree first fills its numba cache.

Without `--against`: this tree's command (batched) beside the same benchmark through
``run_benchmark(..., batched=False)``, the one-case path, alternating, and whether the two
wrote the same per-case table (episodes.csv). With `--against REV`: this tree beside
revision REV (checked out into a temporary git worktree), alternating runs of each.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import header  # bench/machine.py, beside this script

REPO = Path(__file__).resolve().parents[1]
TARGET = ["--policy", "slip", "--policy", "default", "--suites", "random", "adhesion", "faults",
          "--cases", "40", "--workers", "2"]
DEFAULT = ["--workers", "2"]
WARM_UP = ["--policy", "slip", "--policy", "default", "--policy", "best-fixed+magnet",
           "--suites", "random", "faults", "--cases", "2", "--workers", "1"]
#: the same benchmark on the one-case path (argv[1] the output folder, argv[2:] the CLI's
#: arguments, parsed by the CLI's own parser)
ONE_CASE = r"""
import sys
from train import benchmark_cmd
from train.benchmark import running
run = running.run_benchmark
running.run_benchmark = lambda *a, **k: run(*a, **k, batched=False)
benchmark_cmd.run_benchmark = running.run_benchmark
import train.benchmark as b
b.run_benchmark = running.run_benchmark
from train.cli import main
sys.exit(main(["benchmark", *sys.argv[2:], "--out", sys.argv[1]]))
"""


def run_tree(tree: Path, out: Path, args: list[str], one_case: bool = False) -> float:
    """One benchmark by `tree`'s code in a fresh process; its wall time, s."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = ([sys.executable, "-c", ONE_CASE, str(out), *args] if one_case
           else [sys.executable, "-m", "train.cli", "benchmark", *args, "--out", str(out)])
    t0 = time.perf_counter()
    res = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"the benchmark in {tree} failed:\n{res.stderr[-3000:]}")
    return wall


def _report(times: dict[str, list[float]], labels: dict[str, str], args: list[str]) -> None:
    print(f"benchmark {' '.join(args)}: medians of {len(next(iter(times.values())))} "
          f"alternating runs, load {tuple(round(x, 2) for x in os.getloadavg())}")
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, label in labels.items():
        print(f"{label:>24s}: {med[k]:7.1f} s  (runs: {', '.join(f'{t:.1f}' for t in times[k])})")
    old, new = list(labels)
    print(f"ratio ({labels[old]} / {labels[new]}): {med[old] / med[new]:.2f}x faster")


def against(rev: str, args: list[str], runs: int) -> None:
    """This tree beside `rev`, alternating, in fresh processes."""
    times: dict[str, list[float]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "worktree", "add", "--detach", str(old), rev], cwd=REPO,
                       check=True, capture_output=True)
        try:
            for name, tree in (("old", old), ("new", REPO)):
                run_tree(tree, Path(tmp) / f"warm-{name}", WARM_UP)
            for i in range(runs):
                for name, tree in (("old", old), ("new", REPO)):
                    times[name].append(run_tree(tree, Path(tmp) / f"{name}{i}", args))
                    print(f"run {i + 1} {name}: {times[name][-1]:6.1f} s", flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=REPO,
                           capture_output=True)
    _report(times, {"old": rev, "new": "this tree"}, args)


def one_case_vs_batched(args: list[str], runs: int) -> None:
    """This tree's one-case path beside its batched runner, alternating."""
    times: dict[str, list[float]] = {"one": [], "batched": []}
    with tempfile.TemporaryDirectory() as tmp:
        run_tree(REPO, Path(tmp) / "warm", WARM_UP)
        for i in range(runs):
            for name in times:
                times[name].append(run_tree(REPO, Path(tmp) / f"{name}{i}", args,
                                            one_case=name == "one"))
                print(f"run {i + 1} {name}: {times[name][-1]:6.1f} s", flush=True)
        same = filecmp.cmp(Path(tmp) / "one0" / "episodes.csv",
                           Path(tmp) / "batched0" / "episodes.csv", shallow=False)
    _report(times, {"one": "one-case path", "batched": "batched"}, args)
    print(f"the same per-case table (episodes.csv) both ways: {same}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REV", default=None,
                    help="time this tree beside revision REV, side by side")
    ap.add_argument("--runs", type=int, default=2, help="alternating runs per side")
    ap.add_argument("--default", action="store_true",
                    help="time the default benchmark (benchmark --workers 2)")
    a = ap.parse_args()
    print(header())
    args = DEFAULT if a.default else TARGET
    if a.against is None:
        one_case_vs_batched(args, a.runs)
    else:
        against(a.against, args, a.runs)


if __name__ == "__main__":
    main()
