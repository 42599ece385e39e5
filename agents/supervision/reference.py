"""The supervisor's reference speed (docs/supervisor.md, "The reference speed"): the ground
speed where it reads plausibly, else the fastest healthy wheel, carried by the
accelerometer between readings and never changing faster than the train can (the
deceleration bounds); the wheels' calibration onto the radar's scale; the slopes the checks
compare; the inertial track and the rolling check that tell a sliding axle from a drifting
radar; the first observation's check. Compiled functions of one train's readings `r`,
parameters `P` and state `s` (records of ``agents.supervision.layout``).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from envs.sensors import NSC

from .checks import isolate
from .layout import ACCEL, OBS_INDEX, OBS_SCALES, R_ROLLING, RADAR, TQ


@nb.njit(cache=True)
def median4(a: float, b: float, c: float, d: float) -> float:
    """The median of four numbers (the mean of the middle two)."""
    lo = min(max(a, b), max(c, d))
    hi = max(min(a, b), min(c, d))
    return 0.5 * (lo + hi)


@nb.njit(cache=True)
def axle_scale(s, i: int) -> float:
    """Axle i's scale onto the radar's (its own worn diameter), from the calibration."""
    if s.rho_ax[i] > 0.25 and s.rho_r > 0.0:
        return s.rho_r / s.rho_ax[i]
    return s.rho


@nb.njit(cache=True)
def first_observation(s, P, r: np.ndarray, obs: np.ndarray, out: np.ndarray) -> None:
    """The start of an episode (`s` zeroed but for what the first observation's mass, slope
    and device gave): at the start no brake acts yet, so the wheels roll at the train's
    speed; the wheels' median (one bad wheel cannot move it) stands in for a radar that
    disagrees with it, and for a wheel at rest (with a radar that reads a fifth vote: one
    axle's two wheels dead cannot move it either). `obs` is the observation row, `out` its
    repaired copy."""
    w_med = np.median(r[:5]) if r[RADAR] > 0.0 else median4(r[0], r[1], r[2], r[3])
    tol = max(P.jump_m_s, P.jump_share * w_med) + 3.0 * P.radar_noise
    s.vref = r[RADAR]
    if abs(r[RADAR] - w_med) > tol and w_med > P.radar_min + 0.25:
        s.vref = w_med
        out[OBS_INDEX[RADAR]] = w_med / OBS_SCALES[RADAR]
    for k in range(4):
        if r[k] <= P.zero_m_s and w_med >= P.partner_m_s:
            out[OBS_INDEX[k]] = w_med / OBS_SCALES[k]
    s.wax[0] = 0.5 * (r[0] + r[1])
    s.wax[1] = 0.5 * (r[2] + r[3])
    s.rho = 1.0
    s.ameas = r[ACCEL]
    s.wprev = 0.25 * (r[0] + r[1] + r[2] + r[3])
    for i in range(2):
        s.that[i] = s.that_prev[i] = r[TQ + i]
    for c in range(NSC):
        s.prev[c] = obs[OBS_INDEX[c]]
        s.prevphys[c] = r[c]
    s.rvar = P.radar_noise ** 2
    s.wsig2 = P.wheel_noise ** 2 + (P.wheel_jitter * w_med) ** 2  # until measured
    s.vin = s.vref
    s.roll_last = -1e9


@nb.njit(cache=True)
def wheel_stats(s, r: np.ndarray, rho: float) -> tuple[float, float]:
    """The fastest healthy wheel and the healthy wheels' mean, on the radar's scale (-1 and
    the last mean where none is healthy)."""
    w_max, w_sum, n_w = -1.0, 0.0, 0
    for k in range(4):
        if s.iso[k] == 0.0:
            w_sum += r[k]
            n_w += 1
            if r[k] > w_max:
                w_max = r[k]
    w_max *= rho
    w_mean = rho * w_sum / n_w if n_w > 0 else s.wprev
    return w_max, w_mean


@nb.njit(cache=True)
def calibrate(s, P, r: np.ndarray, radar_ok: bool) -> None:
    """The ground speed's calibration on the rolling wheels (their scale onto the radar's)
    in the first 3 s, both torques below `calibrate_below_nm`: every wheel healthy and all
    four agreeing (a wheel not yet found dead is no scale)."""
    iso = s.iso
    healthy_w = iso[0] + iso[1] + iso[2] + iso[3] == 0.0 and \
        min(min(r[0], r[1]), min(r[2], r[3])) > 0.8 * max(max(r[0], r[1]), max(r[2], r[3]))
    if radar_ok and healthy_w and s.time <= 3.0 and max(r[TQ], r[TQ + 1]) \
            < P.calibrate_below_nm and iso[TQ] + iso[TQ + 1] == 0.0:
        s.rho_r += r[RADAR]
        s.rho_w += 0.25 * (r[0] + r[1] + r[2] + r[3])
        s.rho_ax[0] += 0.5 * (r[0] + r[1])
        s.rho_ax[1] += 0.5 * (r[2] + r[3])
        if s.rho_w > 0.5:
            s.rho = s.rho_r / s.rho_w


#: the expected maximum of n standard normal samples (n healthy wheels: 0 to 4), and its
#: standard deviation
MAX_OF_NORMALS = np.array([0.0, 0.0, 0.5642, 0.8463, 1.0294])
MAX_OF_NORMALS_STD = np.array([0.0, 1.0, 0.8256, 0.7480, 0.7012])


@nb.njit(cache=True)
def fastest_wheel_estimate(s, P, w_max: float) -> tuple[float, float]:
    """The fastest healthy wheel's speed less the expected excess of a maximum of the healthy
    wheels' noise (as measured, `wsig2`, at most the datasheet's white noise and jitter; the
    wheels' speeds alike), and two standard deviations of that maximum: the margin past which
    it lifts the reference."""
    n = 0
    for k in range(4):
        if s.iso[k] == 0.0:
            n += 1
    sigma = math.sqrt(min(s.wsig2, P.wheel_noise ** 2 + (P.wheel_jitter * w_max) ** 2))
    return max(w_max - MAX_OF_NORMALS[n] * sigma, 0.0), 2.0 * MAX_OF_NORMALS_STD[n] * sigma


@nb.njit(cache=True)
def reference_speed(s, P, r: np.ndarray, v_pred: float, moving: bool, radar_ok: bool,
                    w_max: float, dt: float) -> float:
    """The new reference speed (written to `vref`; the last one returned): the radar where
    it reads plausibly; below its range the faster axle pulls the carried speed; without it
    (or at rest) the fastest wheel (:func:`fastest_wheel_estimate`): with little torque on both
    axles for 0.5 s it pulls the reference by `reference_gain` (the wheels roll), else where
    it is surely faster it lifts it, but a train barely speeds up, and else it pulls it by
    `pull_down`; never faster than the deceleration bounds allow."""
    iso = s.iso
    v_old = s.vref
    if radar_ok:
        v_new = v_pred + P.reference_gain * (r[RADAR] - v_pred)
    elif iso[RADAR] == 0.0 and r[RADAR] == 0.0 and moving \
            and max(s.wax[0], s.wax[1]) < P.radar_min + 0.25:
        # below the radar's range: the faster axle pulls the carried speed
        v_new = v_pred + P.low_pull * (max(s.wax[0], s.wax[1]) - v_pred)
    elif iso[RADAR] > 0.0 or not moving:
        # the fastest wheel, less its noise's expected excess; it lifts the reference only
        # past two of its standard deviations, and to that margin below it (else the
        # reference rides the noise's top: +0.1 m/s, a slip of a third at walking pace)
        if w_max < 0.0:
            v_new = v_pred
        else:
            w, band = fastest_wheel_estimate(s, P, w_max)
            if s.idle_t >= 0.5:  # little torque on both axles: the wheels roll (checks'
                # radar_above_idle), at the train's speed either way
                v_new = v_pred + P.reference_gain * (w - v_pred)
            elif w - band > v_pred:  # a faster wheel, but a train barely speeds up
                v_new = min(w - band, v_old + 0.5 * dt)
            else:  # no wheel surely faster: slides, or the carried speed runs high
                v_new = v_pred + P.pull_down * (w - v_pred)
    else:
        v_new = v_pred
    # the reference never changes faster than the train can: the deceleration bounds
    v_new = min(max(v_new, v_old - s.ahi * dt), v_old - s.alo * dt)
    s.vref = max(v_new, 0.0)
    return v_old


@nb.njit(cache=True)
def axle_speeds(s, r: np.ndarray, w_max: float) -> None:
    """Each axle's speed on the radar's scale (the timer's slide evidence): its healthy
    wheels' mean, else the fastest healthy wheel, else the reference."""
    iso = s.iso
    for i in range(2):
        k, p = 2 * i, 2 * i + 1
        sc = axle_scale(s, i)
        if iso[k] == 0.0 and iso[p] == 0.0:
            s.wax[i] = sc * 0.5 * (r[k] + r[p])
        elif iso[k] == 0.0 or iso[p] == 0.0:
            s.wax[i] = sc * (r[k] if iso[k] == 0.0 else r[p])
        else:
            s.wax[i] = w_max if w_max >= 0.0 else s.vref


@nb.njit(cache=True)
def slopes(s, P, r: np.ndarray, v_old: float, w_mean: float, radar_ok: bool,
           dt: float) -> None:
    """The 1 s means of the reference's deceleration, the accelerometer's and the healthy
    wheels' mean's; the accelerometer's bias, learnt while the radar reads."""
    w_a = min(dt / 1.0, 1.0)
    s.aref += w_a * ((v_old - s.vref) / dt - s.aref)
    s.ameas += w_a * (r[ACCEL] - s.ameas)
    s.aw += w_a * ((s.wprev - w_mean) / dt - s.aw)
    s.wprev = w_mean
    if radar_ok and s.iso[ACCEL] == 0.0 and s.time > 1.0:  # the accelerometer's bias
        s.abias += P.bias_rate * dt * ((s.ameas - s.aref) - s.abias)


@nb.njit(cache=True)
def rolling_verdict(s, P, r: np.ndarray, a: float, dt: float) -> None:
    """A rolling check under way on axle `roll_ax`: once the relieved axle rolls (after
    `roll_s`, longer while its wheels still spin up, at most twice), the radar's recent
    updates (filtered) against it, allowing for their noise, the calibration and the age of
    the slowest radar's update; two checks in a row, on both axles, must find it away (a
    relieved axle that still slides, or a noisy update, is not enough). The track is then
    re-anchored on the axle and the bias corrected."""
    v = s.vref
    i = int(s.roll_ax) - 1
    k, p = 2 * i, 2 * i + 1
    s.roll_t += dt
    w = axle_scale(s, i) * 0.5 * (r[k] + r[p])
    spinning = w - s.wax[i] > 0.02 + 0.02 * v  # still speeding up (wax: the last sample's)
    if not (s.roll_t >= P.roll_s - 1e-9 and (not spinning or s.roll_t >= 2.0 * P.roll_s)):
        return
    tol = P.roll_tol_m_s + P.roll_tol_share * w + 0.5 * dt * abs(a)
    rv = s.vin + s.ein if s.iso[RADAR] == 0.0 and s.ein != 0.0 else -1.0
    again = False
    if rv > 0.0 and abs(rv - w) > tol:
        s.roll_bad += 1.0
        if s.roll_bad >= 2.0:
            isolate(s, RADAR, R_ROLLING)  # (its calibration dropped with it)
            # the rolling axle is the train's speed, the reference starts there
            s.vref = min(s.vref, 0.5 * (r[k] + r[p]))
        else:
            again = True
    else:
        s.roll_bad = 0.0
    tau = s.time - s.vin_t0
    if tau > 0.5:
        s.bin += P.roll_bias_gain * (w - s.vin) / tau
    s.vin = w
    s.vin_t0 = s.time
    s.ein = (rv - w) if rv > 0.0 else 0.0
    s.roll_ax = 0.0
    s.roll_last = s.time - (P.roll_interval_s if again else 0.0)


@nb.njit(cache=True)
def rolling_trigger(s, P, r: np.ndarray, radar_ok: bool, w_max: float) -> None:
    """Start a rolling check (above `roll_min_speed_m_s`, `roll_interval_s` after the last,
    the radar healthy, no fallback): where the ground speed is away from the inertial track,
    or below the fastest wheel by more than the calibration's error may put it there (a
    braked wheel is never faster than the train; this sees a radar drifting down at the
    rate the accelerometer's bias hides from the track). The axle relieved is one whose
    wheels are both healthy, alternating."""
    v = s.vref
    if s.fallback > 0.0 or v < P.roll_min_speed_m_s or s.time - s.roll_last < P.roll_interval_s:
        return
    iso = s.iso
    if iso[RADAR] > 0.0:  # without the radar there is nothing to check (the reference is
        return  # the fastest wheel's, pulled down by the accelerometer)
    trig = P.roll_trigger_m_s + P.roll_trigger_share * v
    if abs(s.ein) <= trig and not (
            radar_ok and w_max - r[RADAR] > trig + 2.0 * P.roll_tol_share * v):
        return
    first = int(s.roll_n) % 2
    for j in range(2):
        i = (first + j) % 2
        if iso[2 * i] == 0.0 and iso[2 * i + 1] == 0.0:
            s.roll_ax = i + 1.0
            s.roll_t = 0.0
            s.roll_tq = s.cmd[i]
            s.roll_n += 1.0
            return


@nb.njit(cache=True)
def inertial_track(s, P, r: np.ndarray, radar_ok: bool, held: bool, dt: float,
                   w_max: float) -> None:
    """The inertial track and the rolling check. The track is the speed the accelerometer
    carries (less the bias the rolling checks measured, within the physical deceleration
    bounds) from the last rolling check; where the ground speed parts from it by more than
    the trigger, one axle's torque is relieved (``agents.supervision.timer.guard``) so that
    its wheels roll at the train's speed: a ground speed away from the rolling axle is
    isolated, else the track is re-anchored on the axle and the bias corrected."""
    a = r[ACCEL] if s.iso[ACCEL] == 0.0 else s.aref + s.bin
    a = min(max(a - s.bin, s.alo), s.ahi)
    s.vin = max(s.vin - a * dt, 0.0)
    if radar_ok and not held:  # a fresh update is on average half a control step older
        # than the wheels' readings (it came in some time since the last sample)
        s.ein += 0.5 * ((r[RADAR] - 0.5 * dt * a - s.vin) - s.ein)
    if int(s.roll_ax) > 0:  # a check runs: the verdict once the relieved axle rolls
        rolling_verdict(s, P, r, a, dt)
        return
    rolling_trigger(s, P, r, radar_ok, w_max)
