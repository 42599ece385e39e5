"""Sensitivity of the benchmark to the torque actuator's release rate: prints figures.

    python bench/bench_release.py [--cases 100] [--policy slip --policy default]

The paper gives only the rate at which the braking torque is applied (600 N m/s, Fig. 3a);
`Actuators.torque_release_rate_nm_s` (6000 N m/s) is an assumption (docs/parameters.md).
This runs the benchmark's cases (`train.benchmark.make_cases`) for the given policies and the
oracle once per release rate, feasibility recomputed under each, in this process, and prints
per suite the success on feasible cases, lock-ups and the paired stop against the oracle.
"""

from __future__ import annotations

from machine import header  # noqa: E402  (bench/machine.py, beside this script)
import argparse
import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from agents import baselines  # noqa: E402
from envs.scenarios import Scenario  # noqa: E402
from train import benchmark  # noqa: E402

RATES_NM_S = (600.0, 6000.0)


def run(rate: float, policies: list[str], cases: int) -> dict:
    """The benchmark summary with every scenario's release rate set to `rate`."""
    original = Scenario.params

    def params(self: Scenario, base=None):  # where the env and the oracle build parameters
        return original(self, base).replace(actuators={"torque_release_rate_nm_s": rate})

    Scenario.params = params  # type: ignore[method-assign]
    baselines._ORACLE_CACHE.clear()
    try:
        specs = benchmark.with_reference(policies)
        rows = []
        for suite in benchmark.SUITES:
            rows += benchmark.run_cases((specs, benchmark.make_cases(suite, cases)))
        return benchmark.summarize(rows)
    finally:
        Scenario.params = original  # type: ignore[method-assign]
        baselines._ORACLE_CACHE.clear()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=100)
    ap.add_argument("--policy", action="append", default=None)
    args = ap.parse_args()
    policies = args.policy or ["slip"]
    print(header())
    print("| release N m/s | suite | policy | feasible | success | lock-ups | stop vs oracle |")
    print("|---|---|---|---|---|---|---|")
    for rate in RATES_NM_S:
        t0 = time.perf_counter()
        summary = run(rate, policies, args.cases)
        for suite, by_policy in summary.items():
            for pol, m in by_policy.items():
                if pol == benchmark.REFERENCE:
                    continue
                paired = m["paired_stop_ratio"]
                print(f"| {rate:g} | {suite} | {pol} | {m['feasible_cases']} | "
                      f"{100 * m['feasible_success_rate']:.1f} % | {m['feasible_lockups']} | "
                      f"{'-' if paired is None else f'{100 * paired:+.1f} %'} |")
        print(f"(release {rate:g} N m/s: {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
