"""Env throughput: MineTrainBraking-v2 vs Pendulum-v1, and the native batched env (N = 64).

Run: ``.venv/bin/python bench/bench_env.py [--seconds 3] [--num-envs 64]``. Prints env
steps per second (each step = 0.1 s of braking = 20 kernel steps of 5 ms, `Numerics.dt_s`), the ratio to
Pendulum-v1 (target >= 0.4) and the batched aggregate and its ratio to the single env
(target >= 2), and the sensor model's cost: the single env on the `sensors` observation with
its default sensor model against the same env with ideal sensors (target: at most 10 % of the
steps per second). Episodes are reset as they end; the policy is a fixed medium torque with
the magnet down on the randomized training distribution.
"""

from __future__ import annotations

from machine import header  # noqa: E402  (bench/machine.py, beside this script)
import argparse
import os
import time

import gymnasium as gym
import numba
import numpy as np

import envs  # noqa: F401
from envs.registration import ENV_ID



from envs.physics.params import TrainParams as _TP  # noqa: E402

H = _TP().numerics.dt_s  # physics step, s
N_SUB = int(round(0.1 / H))  # kernel steps per 0.1 s control step

def single_rate(env: gym.Env, action: np.ndarray, seconds: float) -> float:
    """Steps per second of one env over about `seconds` (resets included). Episode k starts
    from seed k, so two envs that differ only in their sensors run the same trains."""
    env.reset(seed=0)
    for _ in range(50):  # warm up (JIT cache load)
        _, _, te, tr, _ = env.step(action)
        if te or tr:
            env.reset(seed=0)
    env.reset(seed=0)
    episode, n, t0 = 0, 0, time.perf_counter()
    while True:
        for _ in range(200):
            _, _, te, tr, _ = env.step(action)
            if te or tr:
                episode += 1
                env.reset(seed=episode)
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
    """Calls per second of the bare kernel for one control step (a batch of one train,
    advance and measure), no env around it."""
    from envs.physics.batch import TrainBatch
    from envs.scenarios import make_scenario

    sc = make_scenario("slope-50", speed_m_s=5.0)
    packed = TrainBatch.pack(sc.params())
    batch, one = TrainBatch(1), np.ones(1, dtype=np.bool_)
    n, t0 = 0, time.perf_counter()
    while True:
        batch.reset_row(0, packed, 5.0)  # a fresh moving train: every call takes all N_SUB steps
        batch.torque_cmd[0] = 300.0
        batch.advance(one, H, N_SUB)
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n / dt


def main() -> None:
    print(header())
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.5, help="per measurement")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (median)")
    ap.add_argument("--num-envs", type=int, default=64)
    args = ap.parse_args()
    a = np.array([0.0, 1.0], np.float32)  # 1000 N m per wheel, magnet lowered
    ours_env = gym.make(ENV_ID)
    pend_env = gym.make("Pendulum-v1")
    venv = gym.make_vec(ENV_ID, num_envs=args.num_envs)
    from envs.sensors import IDEAL

    sens_env = gym.make(ENV_ID, observation="sensors")  # the sensor model
    ideal_env = gym.make(ENV_ID, observation="sensors", sensors=dict(IDEAL))
    va = np.tile(a, (args.num_envs, 1))
    threads = numba.get_num_threads()
    rows = []
    for _ in range(args.rounds):  # interleaved, so a busy machine slows all alike
        ours = single_rate(ours_env, a, args.seconds)
        pend = single_rate(pend_env, np.array([0.5], np.float32), args.seconds)
        batched = batched_rate(venv, va, args.seconds)
        numba.set_num_threads(1)
        batched_1 = batched_rate(venv, va, args.seconds)
        numba.set_num_threads(threads)
        kernel = kernel_rate(args.seconds)
        sens = single_rate(sens_env, a, args.seconds)
        ideal = single_rate(ideal_env, a, args.seconds)
        rows.append((ours, pend, batched, batched_1, kernel, ours / pend, batched / ours,
                     batched_1 / ours, sens, ideal, 1.0 - sens / ideal))
    med = np.median(np.array(rows), axis=0)
    ours, pend, batched, batched_1, kernel, r_pend, r_batch, r_batch1, sens, ideal, cost = med
    n = args.num_envs
    print(f"cpus={os.cpu_count()} numba_threads={threads} layer={numba.threading_layer()} "
          f"rounds={args.rounds} x {args.seconds} s, medians")
    print(f"{ENV_ID} (gym.make)          {ours:10.0f} steps/s")
    print(f"Pendulum-v1 (gym.make)                  {pend:10.0f} steps/s")
    print(f"ratio ours / Pendulum                   {r_pend:10.3f}   (target >= 0.4)")
    print(f"native batched N={n:<3d} aggregate         {batched:10.0f} steps/s")
    print(f"ratio batched / single                  {r_batch:10.2f}   (target >= 2)")
    print(f"native batched N={n:<3d} on 1 numba thread {batched_1:10.0f} steps/s "
          f"(ratio {r_batch1:.2f})")
    print(f"kernel alone: advance({N_SUB} x {H * 1e3:g} ms)        {kernel:10.0f} calls/s "
          f"(= {kernel / pend:.3f} x Pendulum: the single env's ceiling)")
    print(f"sensors observation, the sensor model   {sens:10.0f} steps/s")
    print(f"sensors observation, ideal sensors      {ideal:10.0f} steps/s")
    print(f"the sensor model's cost                 {100 * cost:9.1f} %   (target <= 10 %)")
    print(f"load average (1, 5, 15 min)             {os.getloadavg()}")


if __name__ == "__main__":
    main()
