"""Training throughput of the shipped recipe: env steps per second of `minebrake train`'s
learner, and where the time goes. Prints figures.

    python bench/bench_training.py [--timesteps 102400]

Trains the shipped slip-setpoint recipe (train/config/ppo_setpoint.yaml, seed 0) for
`--timesteps` into a temporary folder, once as shipped (each episode's oracle baseline
computed on a second thread while the episode runs) and once with the baselines computed
where the episodes end (one thread), and prints the steps per second of each and the
projected time of the recipe's 1 M steps. The two runs train the same model (a check
below): only the wall time differs. A short run first loads the compiled kernels.
"""

from __future__ import annotations

import argparse
import io
import os
import tempfile
import time
import zipfile

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import torch  # noqa: E402
from machine import header  # noqa: E402  (bench/machine.py, beside this script)

import agents.learned as learned  # noqa: E402
from train.training import train  # noqa: E402


def _policy(path: str) -> dict:
    with zipfile.ZipFile(path) as z:
        return torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu")


def _run(timesteps: int, out: str) -> float:
    t0 = time.perf_counter()
    train("ppo", timesteps=timesteps, out=out, seed=0, controller="slip-setpoint",
          overwrite=True, progress_bar=False, checkpoints=0)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timesteps", type=int, default=102400)
    args = ap.parse_args()
    print(header())
    with tempfile.TemporaryDirectory() as tmp:
        _run(4096, os.path.join(tmp, "warm-up"))
        threaded = _run(args.timesteps, os.path.join(tmp, "threaded"))
        start = learned.SetpointVecEnv._start_baselines
        learned.SetpointVecEnv._start_baselines = lambda self, infos, dones: None
        try:  # no baseline started while an episode runs: each is computed at its end
            inline = _run(args.timesteps, os.path.join(tmp, "inline"))
        finally:
            learned.SetpointVecEnv._start_baselines = start
        a = _policy(os.path.join(tmp, "threaded", "final_model.zip"))
        b = _policy(os.path.join(tmp, "inline", "final_model.zip"))
        same = all(torch.equal(a[k], b[k]) for k in a)
    for name, sec in (("baselines on a second thread (shipped)", threaded),
                      ("baselines at the episodes' ends", inline)):
        rate = args.timesteps / sec
        print(f"{name:40s} {sec:6.1f} s  {rate:7.0f} steps/s  1 M steps in "
              f"{1e6 / rate / 60:4.1f} min")
    print(f"the same model both ways: {same}")


if __name__ == "__main__":
    main()
