"""The supervisor's plausibility checks, one small compiled function each (docs/supervisor.md,
"The checks"). Each reads one train's readings (`r`, NSC, physical units, SENSOR_CHANNELS
order), its parameters `P` and state `s` (records of ``layout.PARAMS_DTYPE`` and
``layout.STATE_DTYPE``), updates the check's counts in `s` and isolates a channel that fails
(:func:`isolate`: for the rest of the episode, the first reason kept). A single implausible
sample is marked in `reject` (its stand-in reads this sample) and counted toward intermittent
(:func:`glitch`). ``agents.supervision.step.check`` runs them in their order.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from envs.sensors import NSC

from .layout import (ACCEL, R_ABOVE, R_BELOW, R_FROZEN, R_IDLE, R_INTERMITTENT, R_JUMP,
                     R_NOECHO, R_NOISY, R_PAIR, R_RELEASED, R_RESIDUAL, R_ZERO, RADAR, TQ)


@nb.njit(cache=True)
def isolate(s, c: int, why: int) -> None:
    """Isolate channel c for good, with the time and the reason (the first one kept). What
    was learnt on an isolated radar carries its error: the wheels' calibration onto its scale
    is dropped (the nominal diameter again), and so is the accelerometer's bias learnt on it
    (0 again, the datasheet's mean: a lying radar also corrupts what the rolling checks
    measured, so `bin` cannot stand in)."""
    if s.iso[c] == 0.0:
        s.iso[c] = 1.0
        s.iso_t[c] = s.time
        s.why[c] = why
        if c == RADAR:
            s.abias = 0.0
            s.rho = 1.0
            s.rho_ax[0] = s.rho_ax[1] = 0.0


@nb.njit(cache=True)
def glitch(s, c: int, P) -> None:
    """One more implausible sample of channel c: isolated as intermittent at the limit."""
    s.glitch[c] += 1.0
    if s.glitch[c] >= P.glitch_limit:
        isolate(s, c, R_INTERMITTENT)


@nb.njit(cache=True)
def frozen(s, P, c: int, raw: float, moving: bool, v_pred: float, dt: float) -> None:
    """Channel c's reading (`raw`, as observed) exactly the last value again while the train
    moves, `freeze_repeats` times (the radar: more, by the repeats its update period makes,
    as measured in `rrun` and `rholds`): frozen. Only a channel with noise can be caught; the
    radar above its minimum speed, a torque reading inside its range (a clipped one may
    repeat)."""
    ok = moving and P.freeze_on[c] > 0.0
    if c == RADAR:
        ok = ok and raw != 0.0 and v_pred > P.radar_min + 0.15
    elif c >= TQ:
        ok = ok and 0.0 < raw < 1.25  # a clipped torque reading may repeat
    if ok and raw == s.prev[c]:
        s.rep[c] += 1.0
    else:
        s.rep[c] = 0.0
    # the radar holds its reading between updates: that many repeats are no news
    holds = 0.0
    if c == RADAR:
        s.rrun = s.rrun + 1.0 if raw != 0.0 and raw == s.prev[c] else 0.0
        cap = max(math.ceil(P.radar_period / dt - 1e-9) - 1.0, 0.0)
        s.rholds = min(max(s.rholds, s.rrun), cap)
        holds = s.rholds
    s.prev[c] = raw
    if s.rep[c] >= P.freeze_repeats + holds:
        isolate(s, c, R_FROZEN)


@nb.njit(cache=True)
def wheel_zero(s, P, r: np.ndarray) -> None:
    """A wheel at rest (at most `zero_m_s`) while its axle partner turns (`partner_m_s`):
    dead."""
    iso = s.iso
    for k in range(4):
        p = k ^ 1
        if iso[k] == 0.0 and iso[p] == 0.0 and r[k] <= P.zero_m_s and r[p] >= P.partner_m_s:
            isolate(s, k, R_ZERO)


@nb.njit(cache=True)
def pair_apart(s, P, r: np.ndarray, i: int, v_pred: float, rho: float,
               reject: np.ndarray) -> None:
    """Axle i's two wheels apart beyond their readings' noise and the motion their M/T
    windows miss: counted in `pair_n`; a wheel that jumped alone is a single implausible
    sample."""
    k, p = 2 * i, 2 * i + 1
    sigma = 1.414 * (P.wheel_noise + P.wheel_jitter * max(r[k], r[p]))
    motion = 0.25 * (abs(r[k] - s.prevphys[k]) + abs(r[p] - s.prevphys[p]))
    if abs(r[k] - r[p]) > max(P.pair_m_s, 4.0 * sigma) + P.pair_share * v_pred / rho \
            + motion:
        s.pair_n[i] += 1.0
        # a single implausible sample: a wheel that jumped while its partner did not
        jump_k = abs(r[k] - s.prevphys[k])
        jump_p = abs(r[p] - s.prevphys[p])
        g = k if jump_k > jump_p else p
        if max(jump_k, jump_p) > max(P.pair_m_s, 2.0 * min(jump_k, jump_p)):
            reject[g] = True
            glitch(s, g, P)
    else:
        s.pair_n[i] = 0.0


@nb.njit(cache=True)
def noisy_wheel(s, P, r: np.ndarray, i: int, dt: float) -> bool:
    """Axle i's reading difference changing by more than `pair_noise_m_s` RMS (1 s means):
    the wheel whose own reading changes more is noisy. True if one was isolated. The same
    changes measure the wheels' noise (`wsig2`)."""
    k, p = 2 * i, 2 * i + 1
    w_v = min(dt / 1.0, 1.0)
    dd = (r[k] - r[p]) - (s.prevphys[k] - s.prevphys[p])
    s.dvar[i] += w_v * (dd * dd - s.dvar[i])
    # the wheels' own noise: an axle's two wheels turn alike, so the change of their
    # difference is four times a reading's noise variance (white noise); a 2 s mean
    s.wsig2 += min(dt / 2.0, 1.0) * (0.25 * dd * dd - s.wsig2)
    for kk in (k, p):
        dk = r[kk] - s.prevphys[kk]
        s.wvar[kk] += w_v * (dk * dk - s.wvar[kk])
    if s.time > 1.0 and s.dvar[i] > P.pair_noise_m_s ** 2:
        isolate(s, k if s.wvar[k] > s.wvar[p] else p, R_NOISY)
        return True
    return False


@nb.njit(cache=True)
def pair_verdict(s, P, r: np.ndarray, i: int, v_pred: float, rho: float) -> None:
    """Axle i's wheels apart for `pair_samples`: the one farther from what the other sensors
    say (the mean of the reference and the other axle's healthy wheels), a reading below it
    counted only past the slip a braked axle may run at, is faulty."""
    if s.pair_n[i] < P.pair_samples:
        return
    iso = s.iso
    k, p = 2 * i, 2 * i + 1
    q = 1 - i
    e = v_pred / rho
    n_o = 0
    tot = 0.0
    for kk in (2 * q, 2 * q + 1):
        if iso[kk] == 0.0:
            tot += r[kk]
            n_o += 1
    if n_o > 0:
        e = 0.5 * (e + tot / n_o)
    # a braked axle turns no faster than the train, but may run up to `pair_slip_share`
    # slower without a fault: a reading above `e` counts in full, one below it only past
    # that slip (else a drift up on a slipping axle isolates its healthy partner)
    allow = P.pair_slip_share * e
    dk = max(r[k] - e, 0.0) + max(e - r[k] - allow, 0.0)
    dp = max(r[p] - e, 0.0) + max(e - r[p] - allow, 0.0)
    if dk == dp:  # both within the band: the one farther from e
        dk, dp = abs(r[k] - e), abs(r[p] - e)
    bad = k if dk > dp else p
    isolate(s, bad, R_PAIR)


@nb.njit(cache=True)
def wheel_pair(s, P, r: np.ndarray, i: int, v_pred: float, rho: float, dt: float,
               reject: np.ndarray) -> None:
    """Axle i's pair checks (both wheels healthy): apart, noisy, then the verdict."""
    iso = s.iso
    if iso[2 * i] > 0.0 or iso[2 * i + 1] > 0.0:
        s.pair_n[i] = 0.0
        return
    pair_apart(s, P, r, i, v_pred, rho, reject)
    if noisy_wheel(s, P, r, i, dt):
        return
    pair_verdict(s, P, r, i, v_pred, rho)


@nb.njit(cache=True)
def released_slow(s, P, r: np.ndarray, i: int, v_pred: float, dt: float) -> None:
    """Axle i's two wheels read below the reference by a slide's margin while the axle has
    little torque (modelled, and fed back where the feedback is healthy), with the radar
    healthy and the other axle at the reference, for `released_slow_s`: a released axle rolls
    (it spins up within a fraction of a second), so its wheel sensors are faulty: the slower
    one where the two read apart by that margin, else both (a common cause drifting down)."""
    iso = s.iso
    k, p = 2 * i, 2 * i + 1
    tq = s.that[i] if iso[TQ + i] > 0.0 else max(s.that[i], r[TQ + i])
    margin = P.timer_slide_m_s + P.timer_slide_share * v_pred
    w = s.rho * 0.5 * (r[k] + r[p])
    # the other axle's fastest healthy wheel at the reference: the reference is not the one
    # that lies (a radar reading high makes every axle look slow)
    w_o = -1.0
    for kk in (2 * (1 - i), 2 * (1 - i) + 1):
        if iso[kk] == 0.0:
            w_o = max(w_o, s.rho * r[kk])
    if iso[k] == 0.0 and iso[p] == 0.0 and iso[RADAR] == 0.0 and v_pred > P.move_speed_m_s \
            and tq < P.idle_share * s.tfb and v_pred - w > margin \
            and w_o >= 0.0 and v_pred - w_o <= margin:
        s.rel_t[i] += dt
        if s.rel_t[i] >= P.released_slow_s - 1e-9:
            if s.rho * abs(r[k] - r[p]) > margin:  # one wheel well below the other: that one
                isolate(s, k if r[k] < r[p] else p, R_RELEASED)
            else:  # the two alike: a common cause
                isolate(s, k, R_RELEASED)
                isolate(s, p, R_RELEASED)
    else:
        s.rel_t[i] = 0.0


@nb.njit(cache=True)
def wheels_above(s, P, r: np.ndarray, v_pred: float, rho: float) -> None:
    """With the radar healthy: a wheel faster than the train (`above_m_s`, `above_share`)
    for `above_samples` is faulty; but three or more wheels above the reference say the
    reference (the ground speed) is low, no single fault lifting three wheels: for as many
    samples, the radar reads below the wheels."""
    iso = s.iso
    if iso[RADAR] != 0.0:
        return
    n_up = 0
    for k in range(4):
        if iso[k] == 0.0 and r[k] * rho > v_pred * (1.0 + P.above_share) + P.above_m_s:
            n_up += 1
    many = n_up >= 3
    for k in range(4):
        if not many and iso[k] == 0.0 \
                and r[k] * rho > v_pred * (1.0 + P.above_share) + P.above_m_s:
            s.above_n[k] += 1.0
        else:
            s.above_n[k] = 0.0
        if s.above_n[k] >= P.above_samples:
            isolate(s, k, R_ABOVE)
    if many:
        s.manyup += 1.0
        if s.manyup >= P.above_samples:
            isolate(s, RADAR, R_BELOW)
    else:
        s.manyup = 0.0


@nb.njit(cache=True)
def radar_no_echo(s, P, r: np.ndarray, v_pred: float, w_max: float) -> bool:
    """A ground speed of 0 while the reference and the fastest wheel are well above its
    minimum speed, `echo_samples` updates in a row (at the period measured): dead. True if
    the reading is 0 at speed (this sample is no update)."""
    if not (r[RADAR] == 0.0 and min(v_pred, w_max) > P.radar_min + 0.25):
        return False
    s.echo_n += 1.0
    # that many updates in a row (a dropout is one), at the period measured
    if s.echo_n >= P.echo_samples * (s.rholds + 1.0):
        isolate(s, RADAR, R_NOECHO)
    return True


@nb.njit(cache=True)
def radar_noisy(s, P, r: np.ndarray, v_pred: float, moving: bool) -> None:
    """The RMS of the ground speed's updates less the speed the reference carries (a 1 s
    mean) above `radar_noisy_m_s`: noisy."""
    if r[RADAR] > 0.0 and moving:
        d = r[RADAR] - v_pred
        s.rvar += 0.2 * (d * d - s.rvar)
        if s.time > 1.0 and s.rvar > P.radar_noisy_m_s ** 2:
            isolate(s, RADAR, R_NOISY)


@nb.njit(cache=True)
def jump_tolerance(P, v_pred: float, a_use: float) -> float:
    """How far a ground-speed update may be from the carried speed: it is up to a period
    (and the latency) old, and noisy."""
    return max(P.jump_m_s, P.jump_share * v_pred) + 3.0 * P.radar_noise \
        + (P.radar_period + P.latency) * max(abs(a_use), 0.3)


@nb.njit(cache=True)
def radar_jump(s, P, r: np.ndarray, v_pred: float, tol: float, w_max: float,
               moving: bool) -> bool:
    """A ground speed farther than `tol` from the carried speed, the fastest wheel
    disagreeing too: an implausible sample, `jump_samples` in a row faulty. True if the
    update is plausible (and not 0)."""
    wheels_agree = w_max >= 0.0 and abs(r[RADAR] - w_max) <= tol
    if abs(r[RADAR] - v_pred) > tol and not wheels_agree and moving:
        s.jump_n += 1.0
        glitch(s, RADAR, P)
        if s.jump_n >= P.jump_samples:
            isolate(s, RADAR, R_JUMP)
        return False
    s.jump_n = 0.0
    return r[RADAR] > 0.0


@nb.njit(cache=True)
def radar_below(s, P, r: np.ndarray, w_max: float) -> bool:
    """A ground speed below the fastest healthy wheel (`above_m_s`, `above_share`) for
    `above_samples`: faulty (a braked wheel is never faster than the train). True if it was
    isolated."""
    if w_max >= 0.0 and r[RADAR] > 0.0 and w_max > r[RADAR] * (1.0 + P.above_share) \
            + P.above_m_s:
        s.below_n += 1.0
        if s.below_n >= P.above_samples:
            isolate(s, RADAR, R_BELOW)
            return True
    else:
        s.below_n = 0.0
    return False


@nb.njit(cache=True)
def radar_above_idle(s, P, r: np.ndarray, w_max: float, moving: bool, dt: float) -> bool:
    """At little torque for 0.5 s (`idle_t`) the wheels roll, once they have spun up again
    after a slide: a ground speed above them all (`idle_m_s`, `idle_slip`) for
    `jump_samples` is wrong. True if it was isolated."""
    recovering = w_max - s.wmax > 0.5 * dt  # the fastest wheel spins up
    if s.idle_t >= 0.5 and not recovering and moving and w_max >= 0.0 \
            and r[RADAR] > w_max * (1.0 + P.idle_slip) + P.idle_m_s:
        s.idle_n += 1.0
        if s.idle_n >= P.jump_samples:
            isolate(s, RADAR, R_IDLE)
            return True
    else:
        s.idle_n = 0.0
    return False


@nb.njit(cache=True)
def radar_checks(s, P, r: np.ndarray, v_pred: float, a_use: float, w_max: float,
                 moving: bool, held: bool, dt: float) -> bool:
    """The ground speed's checks (a healthy radar): no echo, or held (no update since the
    last sample: neither news nor evidence), else noisy, jump, below the wheels, above the
    idle wheels. True if this sample is a plausible update the reference may take."""
    if s.iso[RADAR] != 0.0:
        return False
    if radar_no_echo(s, P, r, v_pred, w_max):
        return False
    s.echo_n = 0.0
    if held:
        return False
    tol = jump_tolerance(P, v_pred, a_use)
    radar_noisy(s, P, r, v_pred, moving)
    radar_ok = radar_jump(s, P, r, v_pred, tol, w_max, moving)
    if radar_below(s, P, r, w_max):
        radar_ok = False
    if radar_above_idle(s, P, r, w_max, moving, dt):
        radar_ok = False
    return radar_ok


@nb.njit(cache=True)
def accel_residual(s, P, moving: bool) -> None:
    """The accelerometer's 1 s mean farther than `accel_m_s2` from the reference's slope,
    `accel_samples` in a row: the one of the two that the wheels' slope agrees with less is
    faulty (the radar or the accelerometer)."""
    iso = s.iso
    if iso[ACCEL] == 0.0 and iso[RADAR] == 0.0 and moving and s.time > 1.0 \
            and abs(s.ameas - s.aref) > P.accel_m_s2:
        s.accel_n += 1.0
        if s.accel_n >= P.accel_samples:
            radar_worse = abs(s.aref - s.aw) > abs(s.ameas - s.aw)
            isolate(s, RADAR if radar_worse else ACCEL, R_RESIDUAL)
    else:
        s.accel_n = 0.0


@nb.njit(cache=True)
def torque_feedback(s, P, r: np.ndarray, dt: float, reject: np.ndarray) -> None:
    """Each torque feedback against the drive's model, read with the sensor's latency (any
    from 0 to the nominal largest: the expected torque is an interval). A sample farther than
    `torque_nm` or `torque_share` reads the model; a single one between two that agree is a
    spike, counted toward intermittent. A lasting mismatch is the actuator monitor's to
    decide against the deceleration, actuator first (``agents.supervision.actuator``)."""
    lam = min(P.latency / dt, 1.0)
    for i in range(2):
        c = TQ + i
        if s.iso[c] > 0.0:
            continue
        e0 = s.that[i]
        e1 = (1.0 - lam) * s.that[i] + lam * s.that_prev[i]
        expect = min(max(r[c], min(e0, e1)), max(e0, e1))
        far = abs(r[c] - expect) > max(P.torque_nm, P.torque_share * expect)
        if far:  # the model stands in (until the monitor finds the actuator failing)
            reject[c] = True
            if s.tq_n[i] == 0.0:
                glitch(s, c, P)
        s.tq_n[i] = 1.0 if far else 0.0


@nb.njit(cache=True)
def fallback_due(s) -> None:
    """Too few healthy channels (an axle without a healthy wheel, neither the ground speed
    nor the accelerometer, or three channels isolated): the fallback mode, for good."""
    iso = s.iso
    n_iso = 0.0
    for c in range(NSC):
        n_iso += iso[c]
    if s.fallback == 0.0 and ((iso[0] > 0.0 and iso[1] > 0.0)
                              or (iso[2] > 0.0 and iso[3] > 0.0)
                              or (iso[RADAR] > 0.0 and iso[ACCEL] > 0.0) or n_iso >= 3.0):
        s.fallback = 1.0
        s.fallback_t = s.time
