"""The shipped reference results: every shipped controller on the default benchmark (100 cases
per suite, ``benchmark-100.json``) and on a quick one (20 cases, ``benchmark-20.json``).

They are package data, so `minebrake leaderboard --results mine/results.json` ranks a run
beside the shipped controllers of the same benchmark from any folder (`train.leaderboard`).
Each file is the ``results.json`` of the `minebrake benchmark` command its meta records;
`python -m train.references` reruns both from a checkout (:mod:`.__main__`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

REFERENCES_DIR = Path(__file__).resolve().parent
#: the shipped controllers every reference holds (the oracle runs as the reference besides)
SPECS = ("slip", "slip-bare", "default", "default-bare", "train/models/learned_seed1.zip",
         "train/models/learned_seed2.zip", "train/models/ppo_full.zip", "best-fixed+magnet",
         "best-fixed", "fixed:1147+magnet", "fixed:1147")
#: cases per suite of each shipped reference: the default benchmark and the quick one
CASES = (100, 20)
#: the version of results whose meta has no ``benchmark_version`` (train.benchmark.cases)
UNVERSIONED = 1


def file_name(cases: int) -> str:
    """The reference file of `cases` cases per suite."""
    return f"benchmark-{cases}.json"


def benchmark_version(meta: Mapping[str, Any]) -> int:
    """The benchmark version a results meta records (version 1 where it records none)."""
    return int(meta.get("benchmark_version", UNVERSIONED))


def benchmark_key(meta: Mapping[str, Any]) -> tuple:
    """What makes two results one benchmark: version, seed space, suites, cases per suite."""
    return (benchmark_version(meta), meta["entropy"], tuple(meta["suites"]), meta["cases"])


@dataclass(frozen=True)
class Reference:
    """One shipped reference file and the benchmark it is."""

    path: Path
    version: int
    suites: tuple[str, ...]
    cases: int
    entropy: int

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def key(self) -> tuple:
        return (self.version, self.entropy, self.suites, self.cases)

    def describe(self) -> str:
        """``benchmark-20 (benchmark version 1: 7 suites x 20 cases)``."""
        n = len(self.suites)
        return (f"{self.name} (benchmark version {self.version}: {n} suite{'s' * (n != 1)} x "
                f"{self.cases} cases)")


def shipped() -> list[Reference]:
    """The reference files in the package, largest first."""
    out = []
    for path in REFERENCES_DIR.glob("benchmark-*.json"):
        meta = json.loads(path.read_text())["meta"]
        out.append(Reference(path, benchmark_version(meta), tuple(meta["suites"]),
                             int(meta["cases"]), int(meta["entropy"])))
    return sorted(out, key=lambda r: -r.cases)


def matching(meta: Mapping[str, Any]) -> Reference | None:
    """The shipped reference of the same benchmark as a results file's `meta`, else None."""
    key = benchmark_key(meta)
    return next((r for r in shipped() if r.key == key), None)
