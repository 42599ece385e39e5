"""The supervisor's guard on the controller's torque (docs/supervisor.md, "The safety timer"
and "Low speed"): the drive's model of the torque commanded, the safety timer per axle, the
creep guard, the actuator monitor's response, a rolling check's relief, and the fallback's
torque while the fallback mode is on. Compiled over N trains (:func:`guard`), one row a
train, reading the parameters and the state as records of ``agents.supervision.layout``.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from .layout import params_of, state_of


@nb.njit(cache=True)
def drive_model(T: float, cmd: float, P) -> float:
    """The drive's torque after one control step toward `cmd` (first-order lag `tau`, rate
    limits `rise` and `release`; the model's `Actuators`), in 20 substeps."""
    n = 20
    h = P.dt / n
    for _ in range(n):
        rate = (cmd - T) / P.tau
        rate = min(max(rate, -P.release), P.rise)
        T = min(max(T + h * rate, 0.0), 2500.0)
    return T


@nb.njit(cache=True)
def safety_timer(s, P, tq: np.ndarray, i: int, floor: float, v: float, slide: bool,
                 m: float, dt: float) -> None:
    """Axle i asked for less than `floor` while the train moves and the axle does not
    slide: after `timer_s` it gets the fallback torque again, for as long as the controller
    asks for less (the time held in `over`). A stuck "slide" never takes the brake away."""
    # low: how long the axle has been asked for less than the floor
    if tq[i] < floor and v > P.timer_speed_m_s and not slide:
        if s.low[i] >= P.timer_s - 1e-9:  # the fallback torque again
            tq[i] = min(s.tfb, m)
            s.over[i] += dt
        s.low[i] += dt
    else:
        s.low[i] = 0.0


@nb.njit(cache=True)
def creep_floor(s, P, tq: np.ndarray, i: int, slide: bool, m: float, dt: float) -> None:
    """The creep guard on axle i, once the train has crept for `creep_s` (`creep_t`): a
    torque floor from the torque commanded, raised at `creep_ramp_nm_s` (cut by 30 % a
    sample while the axle slides)."""
    if s.creep_t >= P.creep_s - 1e-9:
        if s.cfloor[i] == 0.0:
            s.cfloor[i] = s.cmd[i]
        if slide:
            s.cfloor[i] *= 0.7
        else:
            s.cfloor[i] = min(s.cfloor[i] + P.creep_ramp_nm_s * dt, m)
        if tq[i] < s.cfloor[i]:
            tq[i] = s.cfloor[i]
            s.over[i] += dt
    else:
        s.cfloor[i] = 0.0


@nb.njit(cache=True)
def guard(act: np.ndarray, PR: np.ndarray, S: np.ndarray, FB: np.ndarray, FBMAG: np.ndarray,
          F: np.ndarray, LOWER: np.ndarray) -> None:
    """Each train's action (in place; layout [torque, magnet] or [torque_1, torque_2,
    magnet]): where the fallback mode is on, the fallback's slide-release torque per axle
    (`FB` (B, 2), N m per wheel) and its magnet (`FBMAG` (B,)); else the controller's, the
    safety timer's floor on an axle held below it too long and the creep guard, times the
    actuator monitor's factors (`F` (B, 2)), the magnet lowered where the monitor says so
    (`LOWER` (B,)), and a rolling check's relief. Records the torques commanded for the
    drive's model. `PR` (B, NP) and `S` (B, NS) are the parameter and state rows."""
    per_axle = act.shape[1] == 3
    for b in range(act.shape[0]):
        s = state_of(S[b])
        P = params_of(PR[b])
        dt, m = P.dt, P.max_torque
        tq = np.empty(2)
        for i in range(2):
            a = act[b, i if per_axle else 0]
            tq[i] = (min(max(a, -1.0), 1.0) + 1.0) * 0.5 * m
        if s.fallback > 0.0:
            tq[0] = min(max(FB[b, 0], 0.0), m)
            tq[1] = min(max(FB[b, 1], 0.0), m)
            act[b, act.shape[1] - 1] = 1.0 if FBMAG[b] else -1.0
        else:
            floor = P.floor_share * s.tfb
            v = s.vref
            # the creep guard: slow, and barely slowing down, for creep_s (down to
            # standstill: a reference at walking pace may read a creep as a stop, and a
            # floor on a train at rest holds it)
            if v < P.creep_speed_m_s and s.aref < P.creep_decel_m_s2:
                s.creep_t += dt
            else:
                s.creep_t = 0.0
            for i in range(2):
                # a sliding axle: its wheels well below the reference (a release is right)
                slide = v - s.wax[i] > P.timer_slide_m_s + P.timer_slide_share * v
                safety_timer(s, P, tq, i, floor, v, slide, m, dt)
                creep_floor(s, P, tq, i, slide, m, dt)
            for i in range(2):  # the actuator monitor's response (a lost axle, the magnet)
                tq[i] = min(max(tq[i] * F[b, i], 0.0), m)
            if LOWER[b]:
                act[b, act.shape[1] - 1] = 1.0
        if not per_axle:  # one torque for both axles
            tq[1] = tq[0] = max(tq[0], tq[1])
        ax = int(s.roll_ax)
        if ax > 0 and s.fallback == 0.0:  # a rolling check relieves this axle (with one
            # torque for both, both axles)
            relieved = min(tq[ax - 1], (1.0 - P.roll_relief) * s.roll_tq)
            tq[ax - 1] = relieved
            if not per_axle:
                tq[2 - ax] = relieved
        act[b, 0] = 2.0 * tq[0] / m - 1.0
        if per_axle:
            act[b, 1] = 2.0 * tq[1] / m - 1.0
        s.cmd[0] = tq[0]
        s.cmd[1] = tq[1]
