"""Two policies' stops against each other on the benchmark cases both stop. Prints figures.

    python bench/head_to_head.py [--episodes docs/results/episodes.csv] [--against slip] [POLICY ...]

The benchmark's "stop vs oracle" pairs each policy with the oracle on the cases *that policy*
stops, so two policies' means are over different cases where one of them loses a case. This
reads the per-case rows a benchmark wrote (`minebrake compare --model default --out
docs/results` or `minebrake benchmark --out DIR`: ``episodes.csv``) and prints, per suite and
policy, the mean of stop / stop of `--against` - 1 on the feasible cases both stop, with the
number of such cases (negative: the policy stops shorter). Default policies: every one in the
file but `--against` and the oracle.
"""

from __future__ import annotations

from episodes_cli import parse  # bench/episodes_cli.py, beside this script

from train.benchmark import REFERENCE, paired_stop_against


def main() -> None:
    args, rows = parse(__doc__.splitlines()[0])
    names = sorted({r["policy"] for r in rows})
    policies = args.policies or [p for p in names if p not in (args.against, REFERENCE)]
    suites = list(dict.fromkeys(r["suite"] for r in rows))  # in the file's order
    print(f"stop / stop of {args.against} - 1 on the feasible cases both stop ({args.episodes})")
    for suite in (*suites, "all"):
        cells = []
        for p in policies:
            mean, n = paired_stop_against(rows, p, args.against, suite)
            cells.append(f"{p} {100 * mean:+.2f} % ({n})" if n else f"{p} -")
        print(f"  {suite:10s} " + " | ".join(cells))


if __name__ == "__main__":
    main()
