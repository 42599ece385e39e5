"""The safety supervisor: fail-safe braking around any controller that reads the `sensors`
observation (the slip controller, the learned one, a user's own), without knowing its inside.

Every control step it checks the sensor readings before the controller sees them, and the
controller's torque after it answers, as a type-approved wheel-slide protection does
(docs/supervisor.md):

* **Plausibility checks between redundant measurements.** A reading that does not change
  while the train moves (frozen: stuck or dead), a wheel at rest while its axle partner
  turns, the two wheels of an axle apart (they share a stiff axle), a wheel faster than the
  train, a ground speed that reads 0 at speed for too long, jumps away from the speed the
  accelerometer carries, or reads below every wheel, an accelerometer that disagrees with the
  reference speed's slope, a torque feedback that disagrees with the drive's model of the
  torque commanded. A channel that fails is *isolated* for the rest of the episode, and a
  healthy partner stands in for it: the other wheel of its axle, the reference speed built
  from the fastest wheel and the accelerometer, the reference deceleration, the modelled
  torque. A single ground-speed dropout at speed is bridged by the accelerometer.
* **A safety timer per axle.** The torque may be held below a floor (`floor_share` of the
  fallback torque) for at most `timer_s` while the train moves; then the fallback torque is
  restored, for as long as the controller asks for less than the floor: a stuck "slide"
  never takes the brake away.
* **A fallback braking mode.** When too few healthy channels remain (an axle without a
  healthy wheel, or neither the ground speed nor the accelerometer, or three channels
  isolated), it brakes with the fallback program (`agents.fallback`: the largest constant
  torque that does not lock on the worst rail, for the mass, slope and device the first
  observation of the episode reads; magnet down).
* **Diagnostics**: which channel was isolated, when and why (:meth:`Supervisor.diagnostics`).

It reads only the observation, and is configured with the env's control step and torque
range, the drive's nominal dynamics and the sensors' datasheet values (:data:`DATASHEET`),
never with a case's drawn sensor settings or the simulator's state.

The checks run compiled over N trains (:func:`check` and :func:`guard`), one row a train.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numba as nb
import numpy as np

from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.rules import MAX_TORQUE_NM
from envs.sensors import NSC, SENSOR_CHANNELS, SENSOR_PARAMETERS

from .fallback import fallback_torque

#: why a channel was isolated (the code in the diagnostics)
REASONS = ("", "frozen", "zero", "pair", "above-train", "no-echo", "jump", "below-wheels",
           "residual", "above-idle-wheels", "intermittent", "noisy", "rolling-check")
(R_NONE, R_FROZEN, R_ZERO, R_PAIR, R_ABOVE, R_NOECHO, R_JUMP, R_BELOW, R_RESIDUAL,
 R_IDLE, R_INTERMITTENT, R_NOISY, R_ROLLING) = range(13)
W0, RADAR, ACCEL, TQ = 0, 4, 5, 6

#: the supervisor's settings (name: default, unit, meaning); docs/supervisor.md
SETTINGS: dict[str, tuple[float, str, str]] = {
    "move_speed_m_s": (0.3, "m/s", "below this reference speed no reading needs to change"),
    "freeze_repeats": (2, "1", "a reading repeated this many times in a row while the train "
                       "moves is frozen (stuck or dead)"),
    "zero_m_s": (0.05, "m/s", "a wheel reading at most this ..."),
    "partner_m_s": (0.5, "m/s", "... while its axle partner reads at least this is dead"),
    "pair_m_s": (0.15, "m/s", "the two wheels of an axle read apart by more than this (or 4 "
                 "times their difference's noise) ..."),
    "pair_share": (0.04, "1", "... plus this share of the reference speed and half their mean "
                   "change since the last sample ..."),
    "pair_samples": (3, "1", "... for this many samples in a row: one of them is faulty"),
    "pair_noise_m_s": (0.25, "m/s", "the RMS change of an axle's two readings' difference "
                       "(1 s mean) above this: the wheel whose own reading changes more is noisy"),
    "above_m_s": (0.3, "m/s", "a wheel faster than the reference speed by this ..."),
    "above_share": (0.12, "1", "... plus this share of it ..."),
    "above_samples": (3, "1", "... for this many samples is faulty"),
    "echo_samples": (5, "1", "a ground speed of 0 for this many updates in a row (at the "
                     "update period measured from its readings) while the reference and the "
                     "fastest wheel exceed its minimum speed by 0.25 m/s is dead"),
    "radar_noisy_m_s": (0.15, "m/s", "the RMS of the ground speed's updates less the speed "
                        "the reference carries (a 1 s mean) above this: the radar is noisy"),
    "jump_m_s": (0.3, "m/s", "a ground speed this far ..."),
    "jump_share": (0.1, "1", "... or this share from the speed the accelerometer carries ..."),
    "jump_samples": (3, "1", "... this many samples in a row (the wheels disagreeing) is faulty"),
    "idle_share": (0.3, "1", "0.5 s below this share of the fallback torque on both axles the "
                   "wheels roll (unless one still spins up): a ground speed above every wheel ..."),
    "idle_m_s": (0.2, "m/s", "... by more than this ..."),
    "idle_slip": (0.06, "1", "... and this share of it, for jump_samples samples, is faulty"),
    "reference_gain": (0.5, "1", "weight of a ground-speed reading in the reference speed"),
    "pull_down": (0.05, "1", "without the radar, the weight of the fastest wheel on a reference "
                  "speed above every wheel, a sample"),
    "bias_rate": (0.3, "1/s", "the rate at which the accelerometer's bias estimate follows the "
                  "difference of its 1 s mean and the reference's while the radar reads"),
    "glitch_decay": (0.95, "1", "a channel's count of implausible single samples (each replaced "
                     "by its stand-in) decays by this factor a sample ..."),
    "glitch_limit": (2.5, "1", "... and at this count the channel is intermittent"),
    "accel_m_s2": (0.2, "m/s^2", "an accelerometer this far from the reference deceleration ..."),
    "accel_samples": (5, "1", "... (1 s means) for this many samples is faulty"),
    "torque_nm": (80.0, "N m", "a torque feedback this far ..."),
    "torque_share": (0.1, "1", "... or this share from the modelled torque, in one sample "
                     "between two that agree, is a spike (its stand-in the model; counted "
                     "toward intermittent); a lasting mismatch is the actuator monitor's"),
    "floor_share": (0.5, "1", "the safety timer's floor: this share of the fallback torque; "
                    "held below it too long, an axle gets the fallback torque"),
    "timer_s": (2.0, "s", "the longest time an axle's torque may stay below the floor"),
    "timer_speed_m_s": (0.05, "m/s", "the timer runs while the reference speed exceeds this "
                        "(standstill)"),
    "timer_slide_m_s": (0.1, "m/s", "an axle whose wheels read this much ..."),
    "timer_slide_share": (0.05, "1", "... plus this share of the reference below it slides: "
                          "the timer neither counts nor restores torque on it"),
    "creep_speed_m_s": (1.0, "m/s", "below this reference speed a train that slows by less "
                        "than ..."),
    "creep_decel_m_s2": (0.05, "m/s^2", "... this (the reference's 1 s slope) ..."),
    "creep_s": (2.0, "s", "... for this long creeps: the creep guard raises a torque floor on "
                "each rolling axle ..."),
    "creep_ramp_nm_s": (300.0, "N m/s", "... at this rate, from the torque commanded, until "
                        "the train slows again"),
    "low_pull": (0.2, "1", "below the radar's range, the weight a sample of the faster "
                 "axle's speed on the carried reference"),
    "roll_trigger_m_s": (0.05, "m/s", "the ground speed this far ..."),
    "roll_trigger_share": (0.02, "1", "... plus this share of it from the inertial track (the "
                           "accelerometer's speed since the last rolling check) starts a "
                           "rolling check"),
    "roll_relief": (0.3, "1", "a rolling check cuts one axle's torque by this share ..."),
    "roll_s": (0.3, "s", "... for this long (longer while its wheels still spin up, at most "
               "twice), then compares the axle's speed with the ground speed"),
    "roll_interval_s": (2.0, "s", "the shortest time between two rolling checks"),
    "roll_min_speed_m_s": (1.2, "m/s", "rolling checks run above this reference speed"),
    "roll_tol_m_s": (0.05, "m/s", "a ground speed (its recent updates, filtered) this far ..."),
    "roll_tol_share": (0.03, "1", "... plus this share of it (and the change over the slowest "
                       "radar's update) from the rolling axle in two checks in a row, one on "
                       "each axle, is faulty"),
    "roll_bias_gain": (0.7, "1", "weight of a rolling check's measured accelerometer bias"),
    "calibrate_below_nm": (300.0, "N m", "the ground speed is calibrated on the wheels while "
                           "both torques are below this"),
}
SETTING_NAMES = tuple(SETTINGS)
_IX = {name: i for i, name in enumerate(SETTINGS)}  # a setting's slot in a parameter row
(P_MOVE, P_FREEZE, P_ZERO, P_PARTNER, P_PAIR, P_PAIRSH, P_PAIRN, P_PNOISE, P_ABOVE, P_ABOVESH,
 P_ABOVEN, P_ECHON, P_JUMP, P_JUMPSH, P_JUMPN, P_IDLE, P_IDLEV, P_IDLESL, P_KREF, P_KDOWN,
 P_BIASW, P_GDECAY, P_GLIMIT, P_ACC, P_ACCN, P_TQ, P_TQSH, P_FLOOR, P_TIMER, P_TIMERV,
 P_CAL, P_RNOISY, P_TSLIDE, P_TSLIDESH, P_CREEPV, P_CREEPA, P_CREEPT, P_CREEPR, P_RTRIG,
 P_RTRIGSH, P_RRELIEF, P_RS, P_RINT, P_RMINV, P_RTOL, P_RTOLSH, P_RBIAS, P_LOWPULL) = (
    _IX[k] for k in (
    "move_speed_m_s", "freeze_repeats", "zero_m_s", "partner_m_s", "pair_m_s", "pair_share",
    "pair_samples", "pair_noise_m_s", "above_m_s", "above_share", "above_samples",
    "echo_samples", "jump_m_s", "jump_share", "jump_samples", "idle_share", "idle_m_s",
    "idle_slip", "reference_gain", "pull_down", "bias_rate", "glitch_decay", "glitch_limit",
    "accel_m_s2", "accel_samples", "torque_nm", "torque_share", "floor_share",
    "timer_s", "timer_speed_m_s", "calibrate_below_nm", "radar_noisy_m_s",
    "timer_slide_m_s", "timer_slide_share", "creep_speed_m_s", "creep_decel_m_s2", "creep_s",
    "creep_ramp_nm_s", "roll_trigger_m_s", "roll_trigger_share", "roll_relief", "roll_s",
    "roll_interval_s", "roll_min_speed_m_s", "roll_tol_m_s", "roll_tol_share",
    "roll_bias_gain", "low_pull"))

# then what bind() reads off the env (the control step, the torque range), the drive's nominal
# dynamics and the sensors' datasheet (DATASHEET)
(P_DT, P_MAXTQ, P_TAU, P_RISE, P_RELEASE, P_RMIN, P_LAT, P_RPERIOD, P_RNOISE, P_WNOISE,
 P_WJITTER) = range(len(SETTINGS), len(SETTINGS) + 11)
P_FREEZE_ON = len(SETTINGS) + 11  # NSC flags: the channel has noise, so a frozen reading is news
NP = P_FREEZE_ON + NSC

# per-train state
S_ISO, S_ISOT, S_WHY, S_PREV, S_REP = 0, NSC, 2 * NSC, 3 * NSC, 4 * NSC
S_PAIRN = 5 * NSC  # 2
S_ABOVEN = S_PAIRN + 2  # 4
(S_ECHON, S_JUMPN, S_BELOWN, S_ACCN, S_IDLEN) = range(S_ABOVEN + 4, S_ABOVEN + 9)
S_TQN = S_ABOVEN + 9  # 2
(S_VREF, S_AREF, S_AMEAS, S_RHO_R, S_RHO_W, S_RHO, S_FALLBACK, S_FALLBACK_T, S_TFB,
 S_DEVICE, S_TIME) = range(S_TQN + 2, S_TQN + 13)
S_THAT = S_TQN + 13  # 2: modelled torque per axle
S_CMD = S_THAT + 2  # 2: the torque commanded last per axle
S_LOW = S_CMD + 2  # 2: time below the floor
S_OVER = S_LOW + 2  # 2: time the timer held the floor
S_THAT_PREV = S_OVER + 2  # 2: the modelled torque a step before (the feedback's latency)
S_WPREV, S_AW = S_THAT_PREV + 2, S_THAT_PREV + 3  # the healthy wheels' mean speed, its slope
S_GLITCH = S_THAT_PREV + 4  # NSC: each channel's decaying count of implausible samples
S_PREVPHYS = S_GLITCH + NSC  # NSC: the last sample's readings, physical units
S_DVAR = S_PREVPHYS + NSC  # 2: mean square change of each axle's reading difference
S_WVAR = S_DVAR + 2  # 4: mean square change of each wheel's reading
S_IDLE_T, S_WMAX = S_WVAR + 4, S_WVAR + 5  # time both torques have been low; the fastest wheel
S_ABIAS = S_WVAR + 6  # the accelerometer's bias estimate
# the radar's update period as measured: the current run of one repeated reading, and the
# longest run seen (samples), at most the nominal slowest update's
S_RRUN, S_RHOLDS = S_WVAR + 7, S_WVAR + 8
S_RVAR = S_WVAR + 9  # mean square of the radar's updates less the carried speed
S_WAX = S_WVAR + 10  # 2: each axle's healthy wheels' mean, on the radar's scale
S_CREEP_T = S_WVAR + 12  # how long the train has been slow and barely slowing down, s
S_CFLOOR = S_WVAR + 13  # 2: the creep guard's torque floor per axle, N m
# the inertial track: the speed the accelerometer carries from the last rolling check (less
# the bias those checks measured), the radar's filtered difference from it, the bias
(S_VIN, S_VIN_T0, S_EIN, S_BIN) = range(S_WVAR + 15, S_WVAR + 19)
# the rolling check: the axle relieved (1, 2; 0 none), time into it, the torque before it,
# when the last ended, how many ran; the physical bounds of the deceleration (m/s^2)
(S_ROLL_AX, S_ROLL_T, S_ROLL_TQ, S_ROLL_LAST, S_ROLL_N, S_AHI, S_ALO) = range(S_WVAR + 19,
                                                                          S_WVAR + 26)
S_RHO_AX = S_WVAR + 26  # 2: each axle's wheel sums in the calibration
S_ROLL_BAD = S_WVAR + 28  # rolling checks in a row that found the radar away
S_MANYUP = S_WVAR + 29  # samples in a row with three or more wheels above the reference
NS = S_WVAR + 30

_OBS = {n: i for i, n in enumerate(SENSOR_OBS_NAMES)}
#: the observation index and scale of each sensor channel
OBS_INDEX = np.array([_OBS[c] for c in SENSOR_CHANNELS], dtype=np.int64)
OBS_SCALES = np.array([OBS_SCALE[c] for c in SENSOR_CHANNELS])
I_TIME, I_MASS, I_SLOPE, I_DEVICE = (_OBS["time"], _OBS["mass"], _OBS["slope"],
                                      _OBS["device_available"])


@nb.njit(cache=True)
def _isolate(s: np.ndarray, c: int, why: int) -> None:
    if s[S_ISO + c] == 0.0:
        s[S_ISO + c] = 1.0
        s[S_ISOT + c] = s[S_TIME]
        s[S_WHY + c] = why


@nb.njit(cache=True)
def _glitch(s: np.ndarray, c: int, P: np.ndarray) -> None:
    """One more implausible sample of channel c: isolated as intermittent at the limit."""
    s[S_GLITCH + c] += 1.0
    if s[S_GLITCH + c] >= P[P_GLIMIT]:
        _isolate(s, c, R_INTERMITTENT)


@nb.njit(cache=True)
def _actuator(T: float, cmd: float, P: np.ndarray) -> float:
    """The drive's torque after one control step toward `cmd` (first-order lag, rate limits;
    the model's `Actuators`), in 20 substeps."""
    n = 20
    h = P[P_DT] / n
    for _ in range(n):
        rate = (cmd - T) / P[P_TAU]
        rate = min(max(rate, -P[P_RELEASE]), P[P_RISE])
        T = min(max(T + h * rate, 0.0), 2500.0)
    return T


@nb.njit(cache=True)
def _median4(a: float, b: float, c: float, d: float) -> float:
    """The median of four numbers (the mean of the middle two)."""
    lo = min(max(a, b), max(c, d))
    hi = max(min(a, b), min(c, d))
    return 0.5 * (lo + hi)


@nb.njit(cache=True)
def _axle_scale(s: np.ndarray, i: int) -> float:
    """Axle i's scale onto the radar's (its own worn diameter), from the calibration."""
    if s[S_RHO_AX + i] > 0.25 and s[S_RHO_R] > 0.0:
        return s[S_RHO_R] / s[S_RHO_AX + i]
    return s[S_RHO]


@nb.njit(cache=True)
def _inertial_track(s: np.ndarray, P: np.ndarray, r: np.ndarray, iso: np.ndarray,
                    radar_ok: bool, held: bool, dt: float, w_max: float) -> None:
    """The inertial track and the rolling check. The track is the speed the accelerometer
    carries (less the bias the rolling checks measured, within the physical deceleration
    bounds) from the last rolling check; where the ground speed parts from it by more than
    the trigger, one axle's torque is relieved (:func:`guard`) so that its wheels roll at
    the train's speed: a ground speed away from the rolling axle is isolated, else the
    track is re-anchored on the axle and the bias corrected."""
    a = r[ACCEL] if iso[ACCEL] == 0.0 else s[S_AREF] + s[S_BIN]
    a = min(max(a - s[S_BIN], s[S_ALO]), s[S_AHI])
    s[S_VIN] = max(s[S_VIN] - a * dt, 0.0)
    if radar_ok and not held:  # a fresh update is on average half a control step older
        # than the wheels' readings (it came in some time since the last sample)
        s[S_EIN] += 0.5 * ((r[RADAR] - 0.5 * dt * a - s[S_VIN]) - s[S_EIN])
    v = s[S_VREF]
    ax = int(s[S_ROLL_AX])
    if ax > 0:  # a check runs: the verdict once the relieved axle rolls
        i = ax - 1
        k, p = 2 * i, 2 * i + 1
        s[S_ROLL_T] += dt
        w = _axle_scale(s, i) * 0.5 * (r[k] + r[p])
        spinning = w - s[S_WAX + i] > 0.02 + 0.02 * v  # still speeding up (S_WAX: last)
        if s[S_ROLL_T] >= P[P_RS] - 1e-9 and (not spinning or s[S_ROLL_T] >= 2.0 * P[P_RS]):
            # the radar's recent updates (filtered) against the rolling axle, allowing for
            # their noise, the calibration and the age of the slowest radar's update; two
            # checks in a row, on both axles, must find it away (a relieved axle that still
            # slides, or a noisy update, is not enough)
            tol = P[P_RTOL] + P[P_RTOLSH] * w + 0.5 * dt * abs(a)
            rv = s[S_VIN] + s[S_EIN] if iso[RADAR] == 0.0 and s[S_EIN] != 0.0 else -1.0
            again = False
            if rv > 0.0 and abs(rv - w) > tol:
                s[S_ROLL_BAD] += 1.0
                if s[S_ROLL_BAD] >= 2.0:
                    _isolate(s, RADAR, R_ROLLING)
                    # the wheels' calibration onto the radar's scale took the lying radar's
                    # readings: dropped (the nominal diameter again); the rolling axle is the
                    # train's speed, the reference starts there
                    s[S_RHO] = 1.0
                    s[S_RHO_AX] = s[S_RHO_AX + 1] = 0.0
                    s[S_VREF] = min(s[S_VREF], 0.5 * (r[k] + r[p]))
                else:
                    again = True
            else:
                s[S_ROLL_BAD] = 0.0
            tau = s[S_TIME] - s[S_VIN_T0]
            if tau > 0.5:
                s[S_BIN] += P[P_RBIAS] * (w - s[S_VIN]) / tau
            s[S_VIN] = w
            s[S_VIN_T0] = s[S_TIME]
            s[S_EIN] = (rv - w) if rv > 0.0 else 0.0
            s[S_ROLL_AX] = 0.0
            s[S_ROLL_LAST] = s[S_TIME] - (P[P_RINT] if again else 0.0)
        return
    if s[S_FALLBACK] > 0.0 or v < P[P_RMINV] or s[S_TIME] - s[S_ROLL_LAST] < P[P_RINT]:
        return
    if iso[RADAR] > 0.0:  # without the radar there is nothing to check (the reference is
        return  # the fastest wheel's, pulled down by the accelerometer)
    # the trigger: the ground speed away from the inertial track, or below the fastest wheel
    # by more than the calibration's error may put it there (a braked wheel is never faster
    # than the train; this sees a radar drifting down at the rate the accelerometer's bias
    # hides from the track)
    trig = P[P_RTRIG] + P[P_RTRIGSH] * v
    if abs(s[S_EIN]) <= trig and not (
            radar_ok and w_max - r[RADAR] > trig + 2.0 * P[P_RTOLSH] * v):
        return
    # relieve the axle whose wheels are both healthy, alternating
    first = int(s[S_ROLL_N]) % 2
    for j in range(2):
        i = (first + j) % 2
        if iso[2 * i] == 0.0 and iso[2 * i + 1] == 0.0:
            s[S_ROLL_AX] = i + 1.0
            s[S_ROLL_T] = 0.0
            s[S_ROLL_TQ] = s[S_CMD + i]
            s[S_ROLL_N] += 1.0
            return


@nb.njit(cache=True)
def check(obs: np.ndarray, starts: np.ndarray, PR: np.ndarray, S: np.ndarray,
          out: np.ndarray) -> None:
    """Check each train's readings (`obs`, the `sensors` observation, scaled) with its
    parameters (a row of `PR`), update its state `S` and write the repaired observation into
    `out` (a copy of `obs` where every isolated channel reads its stand-in)."""
    r = np.empty(NSC)
    for b in range(obs.shape[0]):
        s = S[b]
        P = PR[b]
        for c in range(NSC):
            r[c] = obs[b, OBS_INDEX[c]] * OBS_SCALES[c]
        for j in range(obs.shape[1]):
            out[b, j] = obs[b, j]
        dt = P[P_DT]
        if starts[b]:
            tfb, dev, ahi, alo = s[S_TFB], s[S_DEVICE], s[S_AHI], s[S_ALO]
            s[:] = 0.0
            s[S_TFB], s[S_DEVICE], s[S_AHI], s[S_ALO] = tfb, dev, ahi, alo
            # the first observation is checked too: at the start no brake acts yet, so the
            # wheels roll at the train's speed; the wheels' median (one bad wheel cannot move
            # it) stands in for a radar that disagrees with it, and for a wheel at rest
            # (with a radar that reads a fifth vote: one axle's two wheels dead cannot move
            # it either)
            w_med = np.median(r[:5]) if r[RADAR] > 0.0 else _median4(r[0], r[1], r[2], r[3])
            tol = max(P[P_JUMP], P[P_JUMPSH] * w_med) + 3.0 * P[P_RNOISE]
            s[S_VREF] = r[RADAR]
            if abs(r[RADAR] - w_med) > tol and w_med > P[P_RMIN] + 0.25:
                s[S_VREF] = w_med
                out[b, OBS_INDEX[RADAR]] = w_med / OBS_SCALES[RADAR]
            for k in range(4):
                if r[k] <= P[P_ZERO] and w_med >= P[P_PARTNER]:
                    out[b, OBS_INDEX[k]] = w_med / OBS_SCALES[k]
            s[S_WAX] = 0.5 * (r[0] + r[1])
            s[S_WAX + 1] = 0.5 * (r[2] + r[3])
            s[S_RHO] = 1.0
            s[S_AMEAS] = r[ACCEL]
            s[S_WPREV] = 0.25 * (r[0] + r[1] + r[2] + r[3])
            for i in range(2):
                s[S_THAT + i] = s[S_THAT_PREV + i] = r[TQ + i]
            for c in range(NSC):
                s[S_PREV + c] = obs[b, OBS_INDEX[c]]
                s[S_PREVPHYS + c] = r[c]
            s[S_TIME] = obs[b, I_TIME] * 60.0
            s[S_RVAR] = P[P_RNOISE] ** 2
            s[S_VIN] = s[S_VREF]
            s[S_ROLL_LAST] = -1e9
            continue
        s[S_TIME] = obs[b, I_TIME] * 60.0
        for i in range(2):  # the modelled torque: the drive's answer to the last command
            s[S_THAT_PREV + i] = s[S_THAT + i]
            s[S_THAT + i] = _actuator(s[S_THAT + i], s[S_CMD + i], P)
        iso = s[S_ISO:S_ISO + NSC]
        reject = np.zeros(NSC, dtype=np.bool_)  # this sample is implausible: its stand-in reads
        for c in range(NSC):
            s[S_GLITCH + c] *= P[P_GDECAY]
        # the accelerometer less its bias (learnt while the radar reads), else the reference's
        a_use = r[ACCEL] - s[S_ABIAS] if iso[ACCEL] == 0.0 else s[S_AREF]
        v_pred = s[S_VREF] - a_use * dt
        moving = v_pred > P[P_MOVE]
        rho = s[S_RHO]
        # 1. frozen readings: exactly the last value again while the train moves
        for c in range(NSC):
            raw = obs[b, OBS_INDEX[c]]
            ok = moving and P[P_FREEZE_ON + c] > 0.0
            if c == RADAR:
                ok = ok and raw != 0.0 and v_pred > P[P_RMIN] + 0.15
            elif c >= TQ:
                ok = ok and 0.0 < raw < 1.25  # a clipped torque reading may repeat
            if ok and raw == s[S_PREV + c]:
                s[S_REP + c] += 1.0
            else:
                s[S_REP + c] = 0.0
            # the radar holds its reading between updates: that many repeats are no news
            holds = 0.0
            if c == RADAR:
                s[S_RRUN] = s[S_RRUN] + 1.0 if raw != 0.0 and raw == s[S_PREV + c] else 0.0
                cap = max(math.ceil(P[P_RPERIOD] / dt - 1e-9) - 1.0, 0.0)
                s[S_RHOLDS] = min(max(s[S_RHOLDS], s[S_RRUN]), cap)
                holds = s[S_RHOLDS]
            s[S_PREV + c] = raw
            if s[S_REP + c] >= P[P_FREEZE] + holds:
                _isolate(s, c, R_FROZEN)
        # 2. wheels: at rest beside a turning partner; apart from the partner; above the train
        for k in range(4):
            p = k ^ 1
            if iso[k] == 0.0 and iso[p] == 0.0 and r[k] <= P[P_ZERO] and r[p] >= P[P_PARTNER]:
                _isolate(s, k, R_ZERO)
        for i in range(2):
            k, p = 2 * i, 2 * i + 1
            if iso[k] > 0.0 or iso[p] > 0.0:
                s[S_PAIRN + i] = 0.0
                continue
            # apart beyond the two readings' noise and the motion their M/T windows miss
            sigma = 1.414 * (P[P_WNOISE] + P[P_WJITTER] * max(r[k], r[p]))
            motion = 0.25 * (abs(r[k] - s[S_PREVPHYS + k]) + abs(r[p] - s[S_PREVPHYS + p]))
            if abs(r[k] - r[p]) > max(P[P_PAIR], 4.0 * sigma) + P[P_PAIRSH] * v_pred / rho \
                    + motion:
                s[S_PAIRN + i] += 1.0
                # a single implausible sample: a wheel that jumped while its partner did not
                jump_k = abs(r[k] - s[S_PREVPHYS + k])
                jump_p = abs(r[p] - s[S_PREVPHYS + p])
                g = k if jump_k > jump_p else p
                if max(jump_k, jump_p) > max(P[P_PAIR], 2.0 * min(jump_k, jump_p)):
                    reject[g] = True
                    _glitch(s, g, P)
            else:
                s[S_PAIRN + i] = 0.0
            # a noisy wheel: the difference of the two jumps about more than their noise
            w_v = min(dt / 1.0, 1.0)
            dd = (r[k] - r[p]) - (s[S_PREVPHYS + k] - s[S_PREVPHYS + p])
            s[S_DVAR + i] += w_v * (dd * dd - s[S_DVAR + i])
            for kk in (k, p):
                dk = r[kk] - s[S_PREVPHYS + kk]
                s[S_WVAR + kk] += w_v * (dk * dk - s[S_WVAR + kk])
            if s[S_TIME] > 1.0 and s[S_DVAR + i] > P[P_PNOISE] ** 2:
                _isolate(s, k if s[S_WVAR + k] > s[S_WVAR + p] else p, R_NOISY)
                continue
            if s[S_PAIRN + i] >= P[P_PAIRN]:
                # the one farther from what the other sensors say: the other axle's healthy
                # wheels and the reference, their median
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
                bad = k if abs(r[k] - e) > abs(r[p] - e) else p
                _isolate(s, bad, R_PAIR)
        if iso[RADAR] == 0.0:
            # a wheel above the train; but three or more wheels above the reference say the
            # reference (the ground speed) is low: no single fault lifts three wheels
            n_up, n_ok = 0, 0
            for k in range(4):
                if iso[k] == 0.0:
                    n_ok += 1
                    if r[k] * rho > v_pred * (1.0 + P[P_ABOVESH]) + P[P_ABOVE]:
                        n_up += 1
            many = n_up >= 3
            for k in range(4):
                if not many and iso[k] == 0.0 \
                        and r[k] * rho > v_pred * (1.0 + P[P_ABOVESH]) + P[P_ABOVE]:
                    s[S_ABOVEN + k] += 1.0
                else:
                    s[S_ABOVEN + k] = 0.0
                if s[S_ABOVEN + k] >= P[P_ABOVEN]:
                    _isolate(s, k, R_ABOVE)
            if many:
                s[S_MANYUP] += 1.0
                if s[S_MANYUP] >= P[P_ABOVEN]:
                    _isolate(s, RADAR, R_BELOW)
            else:
                s[S_MANYUP] = 0.0
        # the fastest healthy wheel and their mean, on the radar's scale
        w_max, w_sum, n_w = -1.0, 0.0, 0
        for k in range(4):
            if iso[k] == 0.0:
                w_sum += r[k]
                n_w += 1
                if r[k] > w_max:
                    w_max = r[k]
        w_max *= rho
        w_mean = rho * w_sum / n_w if n_w > 0 else s[S_WPREV]
        # 3. the ground speed
        radar_ok = False
        held = P[P_RPERIOD] > dt + 1e-9 and r[RADAR] == s[S_PREVPHYS + RADAR]
        if iso[RADAR] == 0.0:
            if r[RADAR] == 0.0 and min(v_pred, w_max) > P[P_RMIN] + 0.25:  # no echo at speed
                s[S_ECHON] += 1.0
                # that many updates in a row (a dropout is one), at the period measured
                if s[S_ECHON] >= P[P_ECHON] * (s[S_RHOLDS] + 1.0):
                    _isolate(s, RADAR, R_NOECHO)
            elif held:  # no update since the last sample: neither news nor evidence
                s[S_ECHON] = 0.0
            else:
                s[S_ECHON] = 0.0
                # an update is up to a period (and the latency) old, and noisy
                tol = max(P[P_JUMP], P[P_JUMPSH] * v_pred) + 3.0 * P[P_RNOISE] \
                    + (P[P_RPERIOD] + P[P_LAT]) * max(abs(a_use), 0.3)
                wheels_agree = w_max >= 0.0 and abs(r[RADAR] - w_max) <= tol
                if r[RADAR] > 0.0 and moving:  # a noisy radar: the RMS of its innovations
                    d = r[RADAR] - v_pred
                    s[S_RVAR] += 0.2 * (d * d - s[S_RVAR])
                    if s[S_TIME] > 1.0 and s[S_RVAR] > P[P_RNOISY] ** 2:
                        _isolate(s, RADAR, R_NOISY)
                if abs(r[RADAR] - v_pred) > tol and not wheels_agree and moving:
                    s[S_JUMPN] += 1.0
                    _glitch(s, RADAR, P)
                    if s[S_JUMPN] >= P[P_JUMPN]:
                        _isolate(s, RADAR, R_JUMP)
                else:
                    s[S_JUMPN] = 0.0
                    radar_ok = r[RADAR] > 0.0
                if w_max >= 0.0 and r[RADAR] > 0.0 and w_max > r[RADAR] * (1.0 + P[P_ABOVESH]) \
                        + P[P_ABOVE]:
                    s[S_BELOWN] += 1.0
                    if s[S_BELOWN] >= P[P_ABOVEN]:
                        _isolate(s, RADAR, R_BELOW)
                        radar_ok = False
                else:
                    s[S_BELOWN] = 0.0
                # at little torque the wheels roll (once they have spun up again after a
                # slide): a ground speed above them all is wrong
                recovering = w_max - s[S_WMAX] > 0.5 * dt  # the fastest wheel spins up
                if s[S_IDLE_T] >= 0.5 and not recovering and moving and w_max >= 0.0 \
                        and r[RADAR] > w_max * (1.0 + P[P_IDLESL]) + P[P_IDLEV]:
                    s[S_IDLEN] += 1.0
                    if s[S_IDLEN] >= P[P_JUMPN]:
                        _isolate(s, RADAR, R_IDLE)
                        radar_ok = False
                else:
                    s[S_IDLEN] = 0.0
        if max(s[S_THAT], s[S_THAT + 1]) < P[P_IDLE] * s[S_TFB]:
            s[S_IDLE_T] += dt
        else:
            s[S_IDLE_T] = 0.0
        s[S_WMAX] = w_max
        # the ground speed's calibration on the rolling wheels (their scale onto the radar's)
        # (every wheel healthy and all four agreeing: a wheel not yet found dead is no scale)
        healthy_w = iso[0] + iso[1] + iso[2] + iso[3] == 0.0 and \
            min(min(r[0], r[1]), min(r[2], r[3])) > 0.8 * max(max(r[0], r[1]), max(r[2], r[3]))
        if radar_ok and healthy_w and s[S_TIME] <= 3.0 and max(r[TQ], r[TQ + 1]) \
                < P[P_CAL] and iso[TQ] + iso[TQ + 1] == 0.0:
            s[S_RHO_R] += r[RADAR]
            s[S_RHO_W] += 0.25 * (r[0] + r[1] + r[2] + r[3])
            s[S_RHO_AX] += 0.5 * (r[0] + r[1])
            s[S_RHO_AX + 1] += 0.5 * (r[2] + r[3])
            if s[S_RHO_W] > 0.5:
                s[S_RHO] = s[S_RHO_R] / s[S_RHO_W]
        # 4. the reference speed: the radar where it reads, else the fastest wheel, carried
        # by the accelerometer between readings
        v_old = s[S_VREF]
        if radar_ok:
            v_new = v_pred + P[P_KREF] * (r[RADAR] - v_pred)
        elif iso[RADAR] == 0.0 and r[RADAR] == 0.0 and moving \
                and max(s[S_WAX], s[S_WAX + 1]) < P[P_RMIN] + 0.25:
            # below the radar's range: the faster axle pulls the carried speed
            v_new = v_pred + P[P_LOWPULL] * (max(s[S_WAX], s[S_WAX + 1]) - v_pred)
        elif iso[RADAR] > 0.0 or not moving:
            if w_max >= v_pred:  # the fastest wheel, but a train barely speeds up
                v_new = min(w_max, v_old + 0.5 * dt)
            else:  # every wheel slower: slides, or the carried speed runs high
                v_new = v_pred + P[P_KDOWN] * (w_max - v_pred) if w_max >= 0.0 else v_pred
        else:
            v_new = v_pred
        # the reference never changes faster than the train can: the deceleration bounds
        v_new = min(max(v_new, v_old - s[S_AHI] * dt), v_old - s[S_ALO] * dt)
        s[S_VREF] = max(v_new, 0.0)
        _inertial_track(s, P, r, iso, radar_ok, held, dt, w_max)
        for i in range(2):  # each axle's speed (the timer's slide evidence)
            k, p = 2 * i, 2 * i + 1
            sc = _axle_scale(s, i)
            if iso[k] == 0.0 and iso[p] == 0.0:
                s[S_WAX + i] = sc * 0.5 * (r[k] + r[p])
            elif iso[k] == 0.0 or iso[p] == 0.0:
                s[S_WAX + i] = sc * (r[k] if iso[k] == 0.0 else r[p])
            else:
                s[S_WAX + i] = w_max if w_max >= 0.0 else s[S_VREF]
        w_a = min(dt / 1.0, 1.0)
        s[S_AREF] += w_a * ((v_old - s[S_VREF]) / dt - s[S_AREF])
        s[S_AMEAS] += w_a * (r[ACCEL] - s[S_AMEAS])
        s[S_AW] += w_a * ((s[S_WPREV] - w_mean) / dt - s[S_AW])
        s[S_WPREV] = w_mean
        if radar_ok and iso[ACCEL] == 0.0 and s[S_TIME] > 1.0:  # the accelerometer's bias
            s[S_ABIAS] += P[P_BIASW] * dt * ((s[S_AMEAS] - s[S_AREF]) - s[S_ABIAS])
        # 5. the accelerometer against the reference deceleration (1 s means): the one of
        # the two that the wheels' slope agrees with less is faulty
        if iso[ACCEL] == 0.0 and iso[RADAR] == 0.0 and moving and s[S_TIME] > 1.0 \
                and abs(s[S_AMEAS] - s[S_AREF]) > P[P_ACC]:
            s[S_ACCN] += 1.0
            if s[S_ACCN] >= P[P_ACCN]:
                radar_worse = abs(s[S_AREF] - s[S_AW]) > abs(s[S_AMEAS] - s[S_AW])
                _isolate(s, RADAR if radar_worse else ACCEL, R_RESIDUAL)
        else:
            s[S_ACCN] = 0.0
        # 6. the torque feedback against the drive's model, read with the sensor's latency
        # (any latency from 0 to the nominal largest: the expected torque is an interval).
        # A sample away reads the model; a single one between two that agree is a spike
        # (counted toward intermittent); a lasting mismatch is the actuator monitor's to
        # decide against the deceleration, actuator first (agents.supervision.actuator;
        # SupervisorCore.repair isolates a sensor it finds, or hands the controller the
        # feedback of a failing actuator)
        lam = min(P[P_LAT] / dt, 1.0)
        for i in range(2):
            c = TQ + i
            if iso[c] > 0.0:
                continue
            e0 = s[S_THAT + i]
            e1 = (1.0 - lam) * s[S_THAT + i] + lam * s[S_THAT_PREV + i]
            expect = min(max(r[c], min(e0, e1)), max(e0, e1))
            far = abs(r[c] - expect) > max(P[P_TQ], P[P_TQSH] * expect)
            if far:  # the model stands in (until the monitor finds the actuator failing)
                reject[c] = True
                if s[S_TQN + i] == 0.0:
                    _glitch(s, c, P)
            s[S_TQN + i] = 1.0 if far else 0.0
        # 7. too few healthy channels: the fallback program, for good
        n_iso = 0.0
        for c in range(NSC):
            n_iso += iso[c]
        if s[S_FALLBACK] == 0.0 and ((iso[0] > 0.0 and iso[1] > 0.0)
                                     or (iso[2] > 0.0 and iso[3] > 0.0)
                                     or (iso[RADAR] > 0.0 and iso[ACCEL] > 0.0) or n_iso >= 3.0):
            s[S_FALLBACK] = 1.0
            s[S_FALLBACK_T] = s[S_TIME]
        # 8. stand-ins for the isolated channels and the implausible samples, and for a
        # ground-speed dropout
        for c in range(NSC):
            s[S_PREVPHYS + c] = r[c]
        for k in range(4):
            if iso[k] > 0.0 or reject[k]:
                p = k ^ 1
                if iso[p] == 0.0:
                    val = r[p]
                else:
                    val = s[S_VREF] / rho
                    for kk in (2 * (1 - k // 2), 2 * (1 - k // 2) + 1):
                        if iso[kk] == 0.0:
                            val = r[kk]
                out[b, OBS_INDEX[k]] = val / OBS_SCALES[k]
        if iso[RADAR] > 0.0 or (not radar_ok and moving):
            out[b, OBS_INDEX[RADAR]] = s[S_VREF] / OBS_SCALES[RADAR]
        if iso[ACCEL] > 0.0 or reject[ACCEL]:
            out[b, OBS_INDEX[ACCEL]] = s[S_AREF] / OBS_SCALES[ACCEL]
        for i in range(2):
            if iso[TQ + i] > 0.0 or reject[TQ + i]:
                out[b, OBS_INDEX[TQ + i]] = s[S_THAT + i] / OBS_SCALES[TQ + i]


@nb.njit(cache=True)
def guard(act: np.ndarray, PR: np.ndarray, S: np.ndarray, FB: np.ndarray, FBMAG: np.ndarray,
          F: np.ndarray, LOWER: np.ndarray) -> None:
    """Each train's action (in place; layout [torque, magnet] or [torque_1, torque_2,
    magnet]): where the fallback mode is on, the fallback's slide-release torque per axle
    (`FB` (B, 2), N m per wheel) and its magnet (`FBMAG` (B,)); else the controller's, the
    safety timer's floor on an axle held below it too long and the creep guard, times the
    actuator monitor's factors (`F` (B, 2)), the magnet lowered where the monitor says so
    (`LOWER` (B,)), and a rolling check's relief. Records the torques commanded for the
    drive's model."""
    per_axle = act.shape[1] == 3
    for b in range(act.shape[0]):
        s = S[b]
        P = PR[b]
        dt, m = P[P_DT], P[P_MAXTQ]
        tq = np.empty(2)
        for i in range(2):
            a = act[b, i if per_axle else 0]
            tq[i] = (min(max(a, -1.0), 1.0) + 1.0) * 0.5 * m
        if s[S_FALLBACK] > 0.0:
            tq[0] = min(max(FB[b, 0], 0.0), m)
            tq[1] = min(max(FB[b, 1], 0.0), m)
            act[b, act.shape[1] - 1] = 1.0 if FBMAG[b] else -1.0
        else:
            floor = P[P_FLOOR] * s[S_TFB]
            v = s[S_VREF]
            # the creep guard: slow, and barely slowing down, for creep_s
            if P[P_TIMERV] < v < P[P_CREEPV] and s[S_AREF] < P[P_CREEPA]:
                s[S_CREEP_T] += dt
            else:
                s[S_CREEP_T] = 0.0
            for i in range(2):
                # a sliding axle: its wheels well below the reference (a release is right)
                slide = v - s[S_WAX + i] > P[P_TSLIDE] + P[P_TSLIDESH] * v
                # S_LOW: how long the axle has been asked for less than the floor
                if tq[i] < floor and v > P[P_TIMERV] and not slide:
                    if s[S_LOW + i] >= P[P_TIMER] - 1e-9:  # the fallback torque again
                        tq[i] = min(s[S_TFB], m)
                        s[S_OVER + i] += dt
                    s[S_LOW + i] += dt
                else:
                    s[S_LOW + i] = 0.0
                if s[S_CREEP_T] >= P[P_CREEPT] - 1e-9:
                    if s[S_CFLOOR + i] == 0.0:
                        s[S_CFLOOR + i] = s[S_CMD + i]
                    if slide:
                        s[S_CFLOOR + i] *= 0.7
                    else:
                        s[S_CFLOOR + i] = min(s[S_CFLOOR + i] + P[P_CREEPR] * dt, m)
                    if tq[i] < s[S_CFLOOR + i]:
                        tq[i] = s[S_CFLOOR + i]
                        s[S_OVER + i] += dt
                else:
                    s[S_CFLOOR + i] = 0.0
            for i in range(2):  # the actuator monitor's response (a lost axle, the magnet)
                tq[i] = min(max(tq[i] * F[b, i], 0.0), m)
            if LOWER[b]:
                act[b, act.shape[1] - 1] = 1.0
        if not per_axle:  # one torque for both axles
            tq[1] = tq[0] = max(tq[0], tq[1])
        ax = int(s[S_ROLL_AX])
        if ax > 0 and s[S_FALLBACK] == 0.0:  # a rolling check relieves this axle (with one
            # torque for both, both axles)
            relieved = min(tq[ax - 1], (1.0 - P[P_RRELIEF]) * s[S_ROLL_TQ])
            tq[ax - 1] = relieved
            if not per_axle:
                tq[2 - ax] = relieved
        act[b, 0] = 2.0 * tq[0] / m - 1.0
        if per_axle:
            act[b, 1] = 2.0 * tq[1] / m - 1.0
        s[S_CMD] = tq[0]
        s[S_CMD + 1] = tq[1]


def default_settings() -> dict[str, float]:
    """The supervisor's settings at their defaults."""
    return {k: float(v[0]) for k, v in SETTINGS.items()}


def check_settings(settings: Mapping[str, float] | None) -> dict[str, float]:
    """The supervisor's settings: the defaults updated with `settings` (each a number >= 0)."""
    out = default_settings()
    for k, v in (settings or {}).items():
        if k not in SETTINGS:
            raise ValueError(f"unknown supervisor setting {k!r}; known: {list(SETTINGS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ValueError(f"supervisor setting {k!r} must be a number >= 0, got {v!r}")
        out[k] = float(v)
    return out


#: the sensors' datasheet: the value (the `default`) of each `envs.sensors.SENSOR_PARAMETERS`
#: entry.
DATASHEET: dict[str, float] = {k: float(p.default) for k, p in SENSOR_PARAMETERS.items()}
#: the sensors as the supervisor is configured for them: the worse end of each parameter's
#: typical range (the slowest radar update, the largest latency and noise, the highest radar
#: minimum speed the type allows). A type-approved unit is configured once for the whole range
#: of sensors it may be fitted with, never with one case's draws.
NOMINAL: dict[str, float] = {
    k: float(p.typical[1] if p.harsh == "hi" else p.typical[0])
    for k, p in SENSOR_PARAMETERS.items()}


def sensor_parameters() -> np.ndarray:
    """What the checks know of the sensors fitted (:data:`NOMINAL`), in the layout of a
    parameter row from P_RMIN on: the radar's minimum speed, the latency, the radar's update
    period and noise, the wheels' noise and jitter, and which channels are noisy (only a
    noisy channel can be caught frozen: the datasheet's noise, :data:`DATASHEET`)."""
    d, n = DATASHEET, NOMINAL
    noise = {"wheel": d["wheel_noise_m_s"] + d["wheel_jitter"], "speed": d["radar_noise_m_s"],
             "decel": d["accel_noise_m_s2"], "torque": d["torque_noise_nm"]}
    flags = [1.0 if noise["wheel" if c.startswith("wheel") else c.split("_")[0]] > 0.0 else 0.0
             for c in SENSOR_CHANNELS]
    return np.array([n["radar_min_speed_m_s"], n["latency_s"], n["radar_period_s"],
                     n["radar_noise_m_s"], n["wheel_noise_m_s"], n["wheel_jitter"], *flags])


def decel_bounds(mass_t: float, slope_permille: float, device: bool) -> tuple[float, float]:
    """The largest and the smallest deceleration (m/s^2) a train can have: every wheel at
    the best named rail's peak adhesion (dry, mu0 0.55), the magnet's pole-shoe friction and
    extra wheel load where fitted, the rolling resistance, less the slope's pull; the least,
    the slope's pull with no brake. The consist's mass and the route map's slope are read
    with their typical errors (the bound holds for the lighter, steeper, flatter train)."""
    from envs.physics.params import G0, RAIL_CONDITIONS, TrainParams

    p = TrainParams()
    mu = max(a.mu0 for a in RAIL_CONDITIONS.values())
    m_err = NOMINAL["mass_error"]
    s_err = NOMINAL["slope_error_permille"]
    n_wheel = p.loco.static_wheel_load_n
    mag = p.magnet
    f = 4.0 * mu * (n_wheel + (mag.extra_wheel_load_n if device else 0.0))
    if device:
        f += 4.0 * mag.extra_wheel_load_n / math.tan(math.radians(mag.thrust_angle_deg))
    m_loco = 4.0 * n_wheel / G0
    m = m_loco + max(mass_t, 0.0) * 1000.0 * (1.0 - m_err)
    hi = f / m + G0 * p.loco.rolling_resistance - G0 * (slope_permille - s_err) / 1000.0
    lo = -G0 * (slope_permille + s_err) / 1000.0
    return hi + 0.2, lo - 0.2  # the accelerometer's bias and noise on top


#: the actuator monitor's settings under the supervisor: its defaults, but no raise of the
#: healthy axle's command on the other's torque loss (the controller under the supervisor
#: already brakes each axle to its own slip limit; on the fault-sweep's lost-axle cases the
#: raise shortened the runs by 1-2 m and locked the healthy axle in 1-4 % of the steps)
MONITOR_SETTINGS: dict[str, float] = {"raise_share": 0.0}


class SupervisorCore:
    """The checks, stand-ins, timer and fallback for N trains, without a controller: the
    training loop of the learned controller runs it between the env and the policy
    (`agents.learned.SetpointVecEnv`), :class:`Supervisor` around a controller's predict.

    ``repair(obs, starts)`` before the controller, ``protect(actions)`` after it; every row
    has the same parameters (the settings, the env's control step and torque range, the
    sensors' datasheet, :meth:`configure`). Beside the checks it runs, on every row every
    step, the actuator monitor (`agents.supervision.actuator.ActuatorMonitor`: a torque
    feedback's mismatch is decided by the deceleration, actuator first) and the fallback
    (`agents.fallback.FallbackCore`, on the repaired observation, tracking the torque
    applied until the fallback mode starts, then braking)."""

    def __init__(self, settings: Mapping[str, float] | None = None) -> None:
        from .fallback import FallbackCore
        from .supervision.actuator import ActuatorMonitor

        self.settings = check_settings(settings)
        self.S = np.zeros((0, NS))
        self.monitor = ActuatorMonitor(MONITOR_SETTINGS)
        self.fallback = FallbackCore()
        self.configure(None)

    def configure(self, env: Any) -> None:
        """Take from `env` (None: the env's defaults) the control step and the torque range,
        for every train to come; the sensors are their datasheet's (:data:`DATASHEET`), never
        the env's drawn settings."""
        from envs.physics.params import TrainParams

        from .baselines import env_setting

        act = TrainParams().actuators
        p = np.zeros(NP)
        p[:len(SETTINGS)] = [self.settings[k] for k in SETTINGS]
        p[P_DT] = float(env_setting(env, "dt", 0.1))
        p[P_MAXTQ] = float(env_setting(env, "max_torque_nm", MAX_TORQUE_NM))
        p[P_TAU] = act.torque_lag_s
        p[P_RISE] = act.torque_rate_nm_s
        p[P_RELEASE] = act.torque_release_rate_nm_s
        p[P_RMIN:] = sensor_parameters()
        self.default = p
        self.P = np.tile(p, (self.S.shape[0], 1))
        from .supervision.actuator import ActuatorMonitor

        self.monitor = ActuatorMonitor(MONITOR_SETTINGS, dt=p[P_DT], max_torque_nm=p[P_MAXTQ])
        self.fallback.configure(p[P_DT], p[P_MAXTQ])
        self._fresh(self.S.shape[0])

    def _fresh(self, n: int) -> None:
        """The monitor's and the fallback's rows for `n` trains, and the step's hand-overs."""
        from .fallback import STATE as FB_STATE

        self.monitor.reset(n)
        self.fallback.state = np.zeros(n, dtype=FB_STATE)
        self._fb_cmd = np.zeros((n, 2))
        self._fb_mag = np.zeros(n, dtype=np.bool_)
        self._factors = np.ones((n, 2))
        self._lower = np.zeros(n, dtype=np.bool_)
        self._magnet = np.zeros(n)  # the share of the magnet commanded down, last step

    def ensure(self, n: int) -> bool:
        """Rows for `n` trains: True if they were (re)made (every train then starts afresh,
        with the parameters of :meth:`configure` for all)."""
        if self.S.shape[0] == n and self.monitor.S.shape[0] == n:
            return False
        self.S = np.zeros((n, NS))
        self.P = np.tile(self.default, (n, 1))
        self._fresh(n)
        return True

    def _rows(self, n: int, starts: np.ndarray) -> np.ndarray:
        return np.ones(n, dtype=np.bool_) if self.ensure(n) else starts

    def repair(self, obs: np.ndarray, starts: np.ndarray) -> np.ndarray:
        """Check a batch of observations (B, n_obs) and return the repaired copy the
        controller reads; rows in `starts` begin an episode."""
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        starts = self._rows(obs.shape[0], np.asarray(starts, dtype=np.bool_))
        for b in np.flatnonzero(starts):  # the fallback program of this train
            device = bool(obs[b, I_DEVICE] > 0.5)
            self.S[b, S_TFB] = fallback_torque(float(obs[b, I_MASS]) * OBS_SCALE["mass"],
                                               float(obs[b, I_SLOPE]) * OBS_SCALE["slope"],
                                               device)
            self.S[b, S_DEVICE] = 1.0 if device else 0.0
            self.S[b, S_AHI], self.S[b, S_ALO] = decel_bounds(
                float(obs[b, I_MASS]) * OBS_SCALE["mass"],
                float(obs[b, I_SLOPE]) * OBS_SCALE["slope"], device)
        # the actuator monitor on the raw readings and what was applied in the last step;
        # a torque feedback it finds faulty (the deceleration followed the command) is
        # isolated, its stand-in the drive's model
        commanded = np.column_stack([self.S[:, S_CMD], self.S[:, S_CMD + 1], self._magnet])
        self._factors, self._lower, _ = self.monitor.update(obs, commanded, starts)
        bad = self.monitor.torque_sensor_faults()
        for b, i in zip(*np.nonzero(bad & ~starts[:, None])):
            c = TQ + i
            if self.S[b, S_ISO + c] == 0.0:
                self.S[b, S_ISO + c] = 1.0
                self.S[b, S_ISOT + c] = float(obs[b, I_TIME]) * 60.0
                self.S[b, S_WHY + c] = R_RESIDUAL
        was = self.S[:, S_FALLBACK] > 0.0
        out = np.empty_like(obs)
        check(obs, starts, self.P, self.S, out)
        # the torque feedback the controller reads: the monitor's view (the model while a
        # mismatch is undecided or the sensor failed; the feedback once the actuator did)
        view = self.monitor.controller_view(out)
        verdict = self.monitor.S["verdict"]
        for i in range(2):
            col = OBS_INDEX[TQ + i]
            keep = (self.S[:, S_ISO + TQ + i] == 0.0) & (
                (verdict[:, i] != 0) | (self.monitor.applied[:, i] != 1.0))
            out[keep, col] = view[keep, col]
        # the fallback on every row: where its mode begins it takes over from the torque
        # applied (at least its first application), its counts from there
        fb = self.fallback.state
        new = np.flatnonzero((self.S[:, S_FALLBACK] > 0.0) & ~was & ~starts)
        if new.size:
            start = self.fallback.settings["start_share"] * self.S[new, S_TFB]
            applied = self.S[new][:, [S_CMD, S_CMD + 1]]
            fb["cmd"][new] = np.maximum(applied, start[:, None])
            fb["memory"][new] = fb["cmd"][new]
            fb["releasing"][new] = 0
            fb["release_s"][new] = 0.0
            fb["slides"][new] = 0
            fb["released_steps"][new] = 0
        self._fb_cmd, self._fb_mag = self.fallback.act(out, starts)
        # an axle with neither wheel sensor sees no slide of its own (its stand-ins are the
        # other axle's): it brakes no harder than the other axle and the constant program
        for i in range(2):
            blind = (self.S[:, S_ISO + 2 * i] > 0.0) & (self.S[:, S_ISO + 2 * i + 1] > 0.0)
            if blind.any():
                self._fb_cmd[blind, i] = np.minimum(self._fb_cmd[blind, 1 - i],
                                                    self.S[blind, S_TFB])
        return out

    def protect(self, action: np.ndarray) -> np.ndarray:
        """The guarded actions (B, n_act) for the trains of the last :meth:`repair`."""
        act = np.array(action, dtype=np.float64, copy=True).reshape(self.S.shape[0], -1)
        guard(act, self.P, self.S, self._fb_cmd, self._fb_mag, self._factors, self._lower)
        self._magnet = np.where(act[:, -1] > 0.0, 1.0, 0.0)
        # until its mode begins, the fallback follows the torque applied (no release of its
        # own is under way): its memory and its next probe start from what the axle got
        shadow = self.S[:, S_FALLBACK] == 0.0
        fb = self.fallback.state
        if fb.shape[0] == shadow.shape[0]:
            fb["cmd"][shadow] = self.S[shadow][:, [S_CMD, S_CMD + 1]]
            fb["releasing"][shadow] = 0
            fb["release_s"][shadow] = 0.0
        return act.astype(np.float32)

    def diagnostics(self, row: int = 0) -> dict[str, Any]:
        """What the supervisor found on train `row` this episode: the isolated channels with
        the time (s since the start) and the reason, when the fallback began (None: never) and
        how long the safety timer held an axle's floor (s), the rolling checks run, and the
        actuators the monitor found failing ({target: {"t_s", "kind"}})."""
        if self.S.shape[0] <= row:
            return {"isolated": {}, "fallback_s": None, "timer_s": 0.0, "rolling_checks": 0,
                    "actuators": {}}
        s = self.S[row]
        iso = {c: {"t_s": float(s[S_ISOT + i]), "reason": REASONS[int(s[S_WHY + i])]}
               for i, c in enumerate(SENSOR_CHANNELS) if s[S_ISO + i] > 0.0}
        return {"isolated": iso,
                "fallback_s": float(s[S_FALLBACK_T]) if s[S_FALLBACK] > 0.0 else None,
                "timer_s": float(s[S_OVER] + s[S_OVER + 1]),
                "rolling_checks": int(s[S_ROLL_N]),
                "actuators": self.monitor.diagnostics(row)["actuators"]}


class Supervisor:
    """The safety supervisor around `inner`, a controller of the `sensors` observation with
    SB3's ``predict`` (see the module doc). ``predict`` takes one observation (n_obs,) or a
    batch (n, n_obs) and hands the inner controller the repaired observation in the same
    shape, with ``episode_start`` as given, as it would get them bare; ``reset``, ``bind``
    and ``env_kwargs`` pass through."""

    privileged = False
    batched = property(lambda self: getattr(self.inner, "batched", False) is True)  #: as inner

    def __init__(self, inner: Any, name: str | None = None,
                 settings: Mapping[str, float] | None = None) -> None:
        if not hasattr(inner, "predict"):
            raise TypeError(f"the supervisor wraps a controller with predict(), got {inner!r}")
        if getattr(inner, "privileged", False):
            raise ValueError(f"{getattr(inner, 'name', inner)!r} reads the simulator: the "
                             "supervisor checks sensors, which it does not read")
        kw = dict(getattr(inner, "env_kwargs", {}) or {})
        if kw.get("observation", "sensors") != "sensors":
            raise ValueError("the supervisor needs a controller of the 'sensors' observation")
        self.inner = inner
        self.name = name or getattr(inner, "name", "policy")
        self.core = SupervisorCore(settings)

    @property
    def settings(self) -> dict[str, float]:
        return dict(self.core.settings)

    @property
    def env_kwargs(self) -> dict[str, Any]:
        kw = dict(getattr(self.inner, "env_kwargs", {}) or {})
        kw.setdefault("observation", "sensors")
        return kw

    def bind(self, env: Any) -> "Supervisor":
        """Bind the controller, and take the env's control step and torque range (the
        sensors' settings are the datasheet's, :data:`DATASHEET`)."""
        if hasattr(self.inner, "bind"):
            self.inner.bind(env)
        self.core.configure(env)
        return self

    def reset(self) -> None:
        if hasattr(self.inner, "reset"):
            self.inner.reset()
        self.core.S = np.zeros((0, NS))

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim not in (1, 2) or obs.shape[-1] != len(SENSOR_OBS_NAMES):
            raise ValueError(f"the supervisor reads the 'sensors' observation "
                             f"({len(SENSOR_OBS_NAMES)} entries), got shape {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        n = batch.shape[0]
        starts = (np.zeros(n, dtype=bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, dtype=bool), (n,)).copy())
        fixed = self.core.repair(batch, starts)
        # the inner controller gets what it would get bare: one observation (n_obs,) for
        # one, a batch for a batch, and episode_start as given
        act, state = self.inner.predict(fixed[0] if single else fixed, state=state,
                                        episode_start=episode_start,
                                        deterministic=deterministic)
        act = np.asarray(act, dtype=np.float64)
        want = "(2,) or (3,)" if single else f"({n}, 2) or ({n}, 3)"
        if act.ndim != obs.ndim or act.shape[-1] not in (2, 3) or (not single
                                                                   and act.shape[0] != n):
            raise ValueError(f"{self.name}: the controller under the supervisor returned an "
                             f"action of shape {act.shape} for an observation of shape "
                             f"{obs.shape}; expected {want}")
        if not np.all(np.isfinite(act)):
            row = act if single else act[np.flatnonzero(~np.isfinite(act).all(axis=1))[0]]
            raise ValueError(f"{self.name}: the controller under the supervisor returned a "
                             f"non-finite action {row.tolist()!r}")
        guarded = self.core.protect(act.reshape(n, -1))
        return (guarded[0] if single else guarded), state

    def diagnostics(self, row: int = 0) -> dict[str, Any]:
        """:meth:`SupervisorCore.diagnostics` of train `row`."""
        return self.core.diagnostics(row)

    def __repr__(self) -> str:
        return f"<Supervisor {self.name} around {self.inner!r}>"
