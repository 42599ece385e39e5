"""Do the committed benchmark tables match what their command prints for this code?

    python bench/check_tables.py

Reruns `minebrake compare --model default` (the shipped models, no training; about 2
minutes on 2 cores) into a temporary folder and compares its tables (`headline.md`,
`results.md`, `seeds.md`) with the committed ones in docs/results/, whose headline the
README copies (tests/test_docs.py checks that copy). Prints each table that differs, and
exits 1 if any does. On another CPU a borderline case can flip, so a difference there is a
figure to look at, not necessarily a bug; on the machine that committed them they agree.
"""

from __future__ import annotations

from machine import header  # noqa: E402  (bench/machine.py, beside this script)
import difflib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TABLES = ("headline.md", "results.md", "seeds.md")


def main() -> int:
    print(header())
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "train.cli", "compare", "--model", "default",
                        "--out", tmp], check=True, cwd=REPO, stdout=subprocess.DEVNULL)
        print(f"compare --model default: {time.perf_counter() - t0:.0f} s")
        bad = 0
        for name in TABLES:
            new = (Path(tmp) / name).read_text().splitlines()
            old = (REPO / "docs" / "results" / name).read_text().splitlines()
            if new == old:
                print(f"  {name}: same")
                continue
            bad += 1
            print(f"  {name}: differs")
            print("\n".join(difflib.unified_diff(old, new, "committed", "now", lineterm="")))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
