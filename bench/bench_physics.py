"""Speed of the braking simulator (issue 2): prints figures, asserts nothing.

    python bench/bench_physics.py

1. Simulated seconds per wall second of the full model on the fast kernel (one core).
2. Speed-up of the fast kernel over scipy's solve_ivp (Radau) at equal accuracy on the
   paper-stage2 run, sampled by a controller every 0.1 s as in the env (both restart at each
   control step); the truth is Radau at rtol 1e-10.
3. The same without restarts: one open-loop integration to the stop.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from envs.physics import model as M  # noqa: E402
from envs.physics.integrators import advance, reference_segment  # noqa: E402
from envs.physics.params import pack  # noqa: E402
from envs.scenarios import make_scenario  # noqa: E402
from envs.simulate import measurements  # noqa: E402
import warnings  # noqa: E402

warnings.filterwarnings("ignore", category=RuntimeWarning)  # solve_ivp's numerical Jacobian at loose rtol


def best_of(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    sc = make_scenario("paper-stage2")
    p = pack(sc.params())
    h = sc.params().numerics.dt_s
    tq, mg = np.full(2, sc.torque_nm), np.ones(4)

    # 1. real-time factor: stage 1 (lock-up, no stop) for 20 simulated seconds
    p1 = pack(make_scenario("paper-stage1").params())
    s0 = M.initial_state(p1, 3.0)

    def run_stage1() -> None:
        s = s0.copy()
        advance(s, tq, np.zeros(4), p1, h, int(round(20.0 / h)), np.zeros(1), np.zeros(4))

    run_stage1()  # compile
    wall = best_of(run_stage1)
    n = int(round(20.0 / h))
    print(f"full model, fast kernel (h = {h * 1e3:g} ms): {20.0 / wall:,.0f} simulated s per wall s "
          f"({wall / n * 1e6:.2f} us per step, one core)")

    # 2. speed-up at equal accuracy, the way the env uses the physics: a controller samples
    #    every 0.1 s, so each integrator restarts at every control step. Only the
    #    integration is timed; the states at the control steps are compared afterwards.
    print("paper-stage2 closed loop (control every 0.1 s); at each control step v, x, F_11, N_11, eps_11;")
    print("error = max over the steps of |value - truth| / (3 m/s, 30 m, 4500 N, 29000 N, 0.01)")
    s_init = M.initial_state(p, sc.speed_m_s)
    n_ctrl = int(round(0.1 / h))

    def loop_fast() -> list[np.ndarray]:
        s, out = s_init.copy(), []
        work, peak = np.zeros(1), np.zeros(4)
        for _ in range(200):
            taken = advance(s, tq, mg, p, h, n_ctrl, work, peak)
            out.append(s.copy())
            if taken < 0.1 - 1e-12:
                break
        return out

    def loop_radau(rtol: float) -> list[np.ndarray]:
        s, out = s_init.copy(), []
        for _ in range(200):
            s, _, _, stopped, _ = reference_segment(s, tq, mg, p, 0.1, rtol=rtol, atol=rtol * 1e-2)
            out.append(s)
            if stopped:
                break
        return out

    def features(states: list[np.ndarray]) -> np.ndarray:
        rows = []
        for s in states:
            m = measurements(s, tq, mg, p)
            rows.append((m["v"], m["x"], m["F"][0], m["N"][0], m["slip"][0]))
        return np.array(rows)

    scale = np.array([3.0, 30.0, 4500.0, 29000.0, 0.01])
    truth = features(loop_radau(1e-10))

    def error(states: list[np.ndarray]) -> float:
        f = features(states)
        n = min(len(f), len(truth)) - 1  # the last row is the (interpolated) stop
        return float(np.max(np.abs(f[:n] - truth[:n]) / scale))

    err_fast = error(loop_fast())
    t_fast = best_of(loop_fast)
    print(f"  fast kernel, h = {h * 1e3:g} ms: error {err_fast:.1e}, {t_fast * 1e3:.1f} ms "
          f"({t_fast / len(truth) * 1e6:.0f} us per control step)")
    matched = None
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
        t0 = time.perf_counter()
        states = loop_radau(rtol)
        wall = time.perf_counter() - t0
        err = error(states)
        print(f"  solve_ivp Radau rtol {rtol:.0e}: error {err:.1e}, {wall * 1e3:.0f} ms "
              f"({wall / t_fast:,.0f}x the fast kernel)")
        if matched is None and err <= err_fast:
            matched = (rtol, wall)
    if matched:
        print(f"speed-up at equal accuracy (Radau rtol {matched[0]:.0e}, the loosest tolerance as "
              f"accurate as the fast kernel): {matched[1] / t_fast:,.0f}x")

    # 3. one long open-loop integration (no restarts), for comparison
    x_true = reference_segment(s_init, tq, mg, p, 40.0, rtol=1e-11, atol=1e-12)[0][M.IX]

    def fast_run() -> float:
        s = s_init.copy()
        advance(s, tq, mg, p, h, int(round(40.0 / h)), np.zeros(1), np.zeros(4))
        return s[M.IX]

    t_open = best_of(fast_run)
    err_open = abs(fast_run() - x_true) / x_true
    t0 = time.perf_counter()
    x_r = reference_segment(s_init, tq, mg, p, 40.0, rtol=1e-3, atol=1e-5)[0][M.IX]
    t_r = time.perf_counter() - t0
    print(f"open loop, one integration to the stop: fast {t_open * 1e3:.1f} ms (stop-distance error "
          f"{err_open:.0e}); Radau rtol 1e-3 {t_r * 1e3:.0f} ms (error {abs(x_r - x_true) / x_true:.0e}): "
          f"{t_r / t_open:,.0f}x")


if __name__ == "__main__":
    main()
