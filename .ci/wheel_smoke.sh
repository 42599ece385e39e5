#!/usr/bin/env bash
# The installed wheel, as a user gets it: build the wheel from the checkout's files, install it
# with the `rl` extra into a fresh venv outside the checkout, and from a folder outside the
# checkout make the env, benchmark `slip` and `default` on 3 cases and rank the run.
# Run by hand: bash .ci/wheel_smoke.sh (KEEP=1 keeps its temporary folder). No .pyc is
# compiled at the install (pip --no-compile); the first import compiles the numba kernels.
set -euo pipefail
cd "$(dirname "$0")/.."
REPO=$(pwd)
WORK=$(mktemp -d)
cleanup() { if [ "${KEEP:-0}" = 1 ]; then echo "wheel smoke: kept $WORK"; else rm -rf "$WORK"; fi; }
trap cleanup EXIT
start=$(date +%s)
step() { echo "wheel smoke: $1 ($(( $(date +%s) - start )) s)"; }

# the wheel, from a copy of the checkout's files (setuptools builds in the source folder)
mkdir "$WORK/src"
git ls-files -z --cached --others --exclude-standard \
    | (cd "$REPO" && xargs -0 -I{} sh -c 'test -f "{}" && echo "{}"') \
    | tar -C "$REPO" -cf - -T - | tar -C "$WORK/src" -xf -
python3 -m pip wheel "$WORK/src" --no-deps -q -w "$WORK/dist"
WHEEL=$(ls "$WORK"/dist/minebrake-*.whl)
step "built $(basename "$WHEEL")"

# a fresh venv outside the checkout, nothing of the checkout on its path
unset PYTHONPATH VIRTUAL_ENV
python3 -m venv "$WORK/venv"
PY="$WORK/venv/bin/python"
"$PY" -m pip install -q --no-compile "$WHEEL[rl]" > "$WORK/install.log" 2>&1 || { cat "$WORK/install.log"; exit 1; }
step "installed it with the rl extra in $WORK/venv"
mkdir "$WORK/user"
cd "$WORK/user"

"$WORK/venv/bin/minebrake" --version
"$PY" - "$REPO" <<'PY'
import sys

import gymnasium as gym
import numpy as np

import envs
from envs.registration import ENV_ID

repo = sys.argv[1]
assert not envs.__file__.startswith(repo), f"envs imported from the checkout: {envs.__file__}"
env = gym.make(f"envs:{ENV_ID}", scenario="paper-stage2", observation="sensors")
obs, info = env.reset(seed=0)
terminated = truncated = False
while not (terminated or truncated):
    obs, reward, terminated, truncated, info = env.step(np.array([0.2, 1.0], np.float32))
print(f"wheel smoke: gym.make('envs:{ENV_ID}') ran to {info['distance_m']:.1f} m, "
      f"success {info['success']}")
PY
step "made the env"
"$WORK/venv/bin/minebrake" benchmark --policy slip --policy default --suites random faults \
    --cases 3 --workers 1 --out "$WORK/user/bench" > "$WORK/bench.log"
step "benchmarked slip and default on 2 suites x 3 cases"
"$WORK/venv/bin/minebrake" leaderboard --results "$WORK/user/bench/results.json" > "$WORK/board.md"
grep -q "^| 1 | " "$WORK/board.md"
grep -q "^| oracle (reference) |" "$WORK/board.md"
cat "$WORK/board.md"
test -z "$(ls -A "$WORK/user" | grep -v '^bench$')"  # the leaderboard wrote no file
step "passed"
