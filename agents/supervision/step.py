"""One control step of the supervisor's checks over N trains (:func:`check`): the order in
which the plausibility checks (``agents.supervision.checks``), the reference speed
(``agents.supervision.reference``) and the stand-ins run, one row a train.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from envs.sensors import NSC

from . import checks as C
from . import reference as R
from .layout import ACCEL, I_TIME, OBS_INDEX, OBS_SCALES, RADAR, TQ, params_of, state_of
from .timer import drive_model


@nb.njit(cache=True)
def stand_ins(s, r: np.ndarray, reject: np.ndarray, radar_ok: bool, moving: bool,
              rho: float, out: np.ndarray) -> None:
    """The repaired observation row `out`: each isolated channel and each implausible sample
    reads its stand-in (a wheel: its axle partner, else the other axle's healthy wheel, else
    the reference; the radar: the reference, also for a dropout or a held reading at speed;
    the accelerometer: the reference deceleration; a torque: the drive's model)."""
    iso = s.iso
    for k in range(4):
        if iso[k] > 0.0 or reject[k]:
            p = k ^ 1
            if iso[p] == 0.0:
                val = r[p]
            else:
                val = s.vref / rho
                for kk in (2 * (1 - k // 2), 2 * (1 - k // 2) + 1):
                    if iso[kk] == 0.0:
                        val = r[kk]
            out[OBS_INDEX[k]] = val / OBS_SCALES[k]
    if iso[RADAR] > 0.0 or (not radar_ok and moving):
        out[OBS_INDEX[RADAR]] = s.vref / OBS_SCALES[RADAR]
    if iso[ACCEL] > 0.0 or reject[ACCEL]:
        out[OBS_INDEX[ACCEL]] = s.aref / OBS_SCALES[ACCEL]
    for i in range(2):
        if iso[TQ + i] > 0.0 or reject[TQ + i]:
            out[OBS_INDEX[TQ + i]] = s.that[i] / OBS_SCALES[TQ + i]


@nb.njit(cache=True)
def check_row(s, P, r: np.ndarray, obs: np.ndarray, out: np.ndarray) -> None:
    """One train's step after the first: the checks in their order, the reference speed and
    the stand-ins (`obs` the observation row, `out` its repaired copy)."""
    dt = P.dt
    for i in range(2):  # the modelled torque: the drive's answer to the last command
        s.that_prev[i] = s.that[i]
        s.that[i] = drive_model(s.that[i], s.cmd[i], P)
    iso = s.iso
    reject = np.zeros(NSC, dtype=np.bool_)  # this sample is implausible: its stand-in reads
    for c in range(NSC):
        s.glitch[c] *= P.glitch_decay
    # the accelerometer less its bias (learnt while the radar reads), else the reference's
    a_use = r[ACCEL] - s.abias if iso[ACCEL] == 0.0 else s.aref
    v_pred = s.vref - a_use * dt
    moving = v_pred > P.move_speed_m_s
    rho = s.rho
    # 1. frozen readings
    for c in range(NSC):
        C.frozen(s, P, c, obs[OBS_INDEX[c]], moving, v_pred, dt)
    # 2. wheels: at rest beside a turning partner; apart from the partner; above the train
    C.wheel_zero(s, P, r)
    for i in range(2):
        C.wheel_pair(s, P, r, i, v_pred, rho, dt, reject)
    C.wheels_above(s, P, r, v_pred, rho)
    for i in range(2):
        C.released_slow(s, P, r, i, v_pred, dt)
    w_max, w_mean = R.wheel_stats(s, r, rho)
    # 3. the ground speed
    held = P.radar_period > dt + 1e-9 and r[RADAR] == s.prevphys[RADAR]
    radar_ok = C.radar_checks(s, P, r, v_pred, a_use, w_max, moving, held, dt)
    if max(s.that[0], s.that[1]) < P.idle_share * s.tfb:
        s.idle_t += dt
    else:
        s.idle_t = 0.0
    s.wmax = w_max
    R.calibrate(s, P, r, radar_ok)
    # 4. the reference speed, the inertial track and the rolling check, the axles' speeds
    # and the slopes
    v_old = R.reference_speed(s, P, r, v_pred, moving, radar_ok, w_max, dt)
    R.inertial_track(s, P, r, radar_ok, held, dt, w_max)
    R.axle_speeds(s, r, w_max)
    R.slopes(s, P, r, v_old, w_mean, radar_ok, dt)
    # 5. the accelerometer against the reference deceleration
    C.accel_residual(s, P, moving)
    # 6. the torque feedback against the drive's model
    C.torque_feedback(s, P, r, dt, reject)
    # 7. too few healthy channels: the fallback program, for good
    C.fallback_due(s)
    # 8. stand-ins for the isolated channels and the implausible samples
    for c in range(NSC):
        s.prevphys[c] = r[c]
    stand_ins(s, r, reject, radar_ok, moving, rho, out)


@nb.njit(cache=True)
def check(obs: np.ndarray, starts: np.ndarray, PR: np.ndarray, S: np.ndarray,
          out: np.ndarray) -> None:
    """Check each train's readings (`obs`, the `sensors` observation, scaled) with its
    parameters (a row of `PR`, (B, NP)), update its state (a row of `S`, (B, NS)) and write
    the repaired observation into `out` (a copy of `obs` where every isolated channel reads
    its stand-in). A row in `starts` begins an episode: its state is cleared but for what
    ``SupervisorCore.repair`` set from the first observation (the fallback torque, the
    device, the deceleration bounds), and the first observation is checked."""
    r = np.empty(NSC)
    for b in range(obs.shape[0]):
        row = S[b]
        s = state_of(row)
        P = params_of(PR[b])
        for c in range(NSC):
            r[c] = obs[b, OBS_INDEX[c]] * OBS_SCALES[c]
        for j in range(obs.shape[1]):
            out[b, j] = obs[b, j]
        if starts[b]:
            tfb, dev, ahi, alo = s.tfb, s.device, s.ahi, s.alo
            row[:] = 0.0
            s.tfb = tfb
            s.device = dev
            s.ahi = ahi
            s.alo = alo
            s.time = obs[b, I_TIME] * 60.0
            R.first_observation(s, P, r, obs[b], out[b])
            continue
        s.time = obs[b, I_TIME] * 60.0
        check_row(s, P, r, obs[b], out[b])
