"""Env throughput: MineTrainBraking-v0 vs Pendulum-v1, and the native batched env (N = 64).

Run: ``.venv/bin/python bench/bench_env.py [--seconds 3] [--num-envs 64]``. Prints env
steps per second (each step = 0.1 s of braking = 100 kernel steps of 1 ms), the ratio to
Pendulum-v1 (target >= 0.2) and the batched aggregate and its ratio to the single env
(target >= 1.8). Episodes are reset as they end; the policy is a fixed medium torque with
the magnet down on the randomized training distribution.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numba
import numpy as np

import envs  # noqa: F401


def single_rate(env: gym.Env, action: np.ndarray, seconds: float) -> float:
    """Steps per second of one env over about `seconds` (resets included)."""
    env.reset(seed=0)
    for _ in range(50):  # warm up (JIT cache load)
        _, _, te, tr, _ = env.step(action)
        if te or tr:
            env.reset()
    n, t0 = 0, time.perf_counter()
    while True:
        for _ in range(200):
            _, _, te, tr, _ = env.step(action)
            if te or tr:
                env.reset()
        n += 200
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def batched_rate(venv: gym.vector.VectorEnv, action: np.ndarray, seconds: float) -> float:
    """Aggregate env steps per second of a vector env (autoreset on)."""
    venv.reset(seed=0)
    for _ in range(5):
        venv.step(action)
    n, t0 = 0, time.perf_counter()
    while True:
        for _ in range(10):
            venv.step(action)
        n += 10 * venv.num_envs
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def kernel_rate(seconds: float) -> float:
    """Calls per second of the bare kernel `advance` for one control step, no env around it."""
    from envs.physics import model as M
    from envs.physics.integrators import advance
    from envs.physics.params import pack
    from envs.scenarios import make_scenario

    p = pack(make_scenario("slope-50", speed_m_s=5.0).params())
    s0 = M.initial_state(p, 5.0)
    tq, mag, work, peak = np.array([300.0, 300.0]), np.zeros(4), np.zeros(1), np.zeros(4)
    s = s0.copy()
    advance(s, tq, mag, p, 1e-3, 100, work, peak)
    n, t0 = 0, time.perf_counter()
    while True:
        s[:] = s0  # a fresh moving train each time: every call takes all 100 steps
        advance(s, tq, mag, p, 1e-3, 100, work, peak)
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--num-envs", type=int, default=64)
    args = ap.parse_args()
    a = np.array([0.0, 1.0], np.float32)  # 1000 N m per wheel, magnet lowered
    ours = single_rate(gym.make("MineTrainBraking-v0"), a, args.seconds)
    pend_env = gym.make("Pendulum-v1")
    pend = single_rate(pend_env, np.array([0.5], np.float32), args.seconds)
    venv = gym.make_vec("MineTrainBraking-v0", num_envs=args.num_envs)
    batched = batched_rate(venv, np.tile(a, (args.num_envs, 1)), args.seconds)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    batched_1 = batched_rate(venv, np.tile(a, (args.num_envs, 1)), args.seconds)
    numba.set_num_threads(threads)
    kernel = kernel_rate(args.seconds)
    print(f"cpus={os.cpu_count()} numba_threads={numba.get_num_threads()} "
          f"layer={numba.threading_layer()}")
    print(f"MineTrainBraking-v0 (gym.make)         {ours:10.0f} steps/s")
    print(f"Pendulum-v1 (gym.make)                 {pend:10.0f} steps/s")
    print(f"ratio ours / Pendulum                  {ours / pend:10.3f}   (target >= 0.2)")
    print(f"native batched N={args.num_envs:<3d} aggregate        {batched:10.0f} steps/s")
    print(f"ratio batched / single                 {batched / ours:10.2f}   (target >= 1.8)")
    print(f"native batched N={args.num_envs:<3d} on 1 numba thread  {batched_1:10.0f} steps/s")
    print(f"kernel alone: advance(100 x 1 ms)      {kernel:10.0f} calls/s = the ceiling of "
          f"the single env ({kernel / pend:.3f} x Pendulum)")
    print(f"load average (1, 5, 15 min)            {os.getloadavg()}")


if __name__ == "__main__":
    main()
