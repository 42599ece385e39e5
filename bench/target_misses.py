"""Which of the learned controller's targets each learned policy meets on a benchmark. Prints figures.

    python bench/target_misses.py [--episodes docs/results/episodes.csv] [--against slip] [POLICY ...]

Reads the per-case rows a benchmark wrote (`minebrake compare --model default --out
docs/results`, or `minebrake benchmark --out DIR`: ``episodes.csv``) and checks, for each
policy on every suite (`train.benchmark.target_misses`): success on the oracle-feasible cases
>= 99 % and >= the `--against` controller's; a mean stop shorter than its on the cases both
stop, and within 3 % of the oracle's; no lock-up on a feasible case. Prints the misses of each
policy, one per line, and their count. Default policies: every one in the file but
`--against`, the oracle and the best fixed torques.
"""

from __future__ import annotations

from episodes_cli import parse  # bench/episodes_cli.py, beside this script

from train.benchmark import REFERENCE, summarize, target_misses


def main() -> None:
    args, rows = parse(__doc__.splitlines()[0])
    names = list(dict.fromkeys(r["policy"] for r in rows))  # in the file's order
    policies = args.policies or [p for p in names if p not in (args.against, REFERENCE)
                                 and not p.startswith("best-fixed")]
    summary = summarize(rows)
    print(f"the learned controller's targets against {args.against} ({args.episodes})")
    for p in policies:
        misses = target_misses(summary, rows, p, args.against)
        print(f"  {p}: " + (f"misses {len(misses)}" if misses else "meets every target"))
        for m in misses:
            print(f"    {m}")


if __name__ == "__main__":
    main()
