"""Actuator-fault detection for the safety supervisor: a brake drive or the magnetic rail
device that does not do what it is told (docs/supervisor.md, "Actuator faults").

The torque feedback (`torque_1`, `torque_2` of the `sensors` observation) reads the torque
the wheels get. When it disagrees with the drive's model of the torque commanded, either the
drive failed (its torque is lost, reduced, held or slowed) or the feedback sensor did. The
check decides by the train's deceleration, which only the real torque moves:

* **Torque path, per axle** (:func:`torque_check`). The commanded torque through the drive's
  datasheet dynamics (first-order lag, 600 N m/s rise, 6000 N m/s release) is the modelled
  torque; a feedback farther from it than `torque_nm` or `torque_share` for `torque_samples`
  samples is a *mismatch*. From the mismatch's onset the accelerometer's mean (less the offset
  learnt while feedback and model agree) is set against the deceleration expected from the
  modelled torques (hypothesis "sensor") and from the feedback (hypothesis "actuator"),
  with the point-mass model of :func:`expected_decel`. The measured deceleration at
  `sensor_z` of the way from the feedback's prediction to the command's (or beyond) calls
  the torque **sensor** faulty; at `actuator_z` or below, the **actuator**; where the two
  predictions lie closer than `gap_m_s2` (a heavy train, a small torque) the deceleration
  cannot tell, and after `decide_s` the actuator is called: a brake that fails to apply is
  never masked by substituting the command.
* **Magnet** (:func:`magnet_check`). The observation reads the sections' lowering progress
  (`magnet_lowering`, the position of the hydraulic drives) and contact (`magnet_on_rail`).
  The progress lagging the model of the command (lowering in 0.8 s, raising in 0.5 s) by
  `magnet_lag` for `magnet_samples` samples is a magnet fault.
* **Response** (:func:`respond`): on an axle's torque loss the healthy axle's command is
  raised by up to `raise_share` of the missing share (ramped at `raise_rate_1_s`, taken back
  while its wheels slip by more than `raise_slip` against the free-rolling axle) and the
  magnet is lowered; on a magnet fault, while the magnet is commanded down but not on the
  rail, both torques are multiplied by `no_magnet_factor`, the wheel load without the magnet
  over that with it (what the rail holds without it).

Everything runs compiled over N trains (:func:`monitor_rows`, one row a train); the per-train
state is a record of :data:`STATE_DTYPE` and the settings with the datasheet values a record
of :data:`PARAMS_DTYPE`, the one place that knows their layout. :class:`ActuatorMonitor` is
the driver over N rows. It reads only the observation and the commands it is given, and is
configured from datasheet values (``TrainParams()`` defaults, ``SENSOR_PARAMETERS``
defaults), never from a case's draws.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numba as nb
import numpy as np

from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.physics.actuators import ACTUATOR_TARGETS
from envs.physics.params import CAR_MERGE_KG, G0, TrainParams
from envs.rules import MAX_TORQUE_NM
from envs.sensors import SENSOR_PARAMETERS

#: what the monitor found (the codes of a state's `kind` fields, and the diagnostics' names)
KINDS = ("", "lost", "reduced", "held", "slowed", "fails_to_lower", "lowers_late", "drops_off")
(K_NONE, K_LOST, K_REDUCED, K_HELD, K_SLOWED, K_FAILS, K_LATE, K_DROPS) = range(8)
#: an axle's verdict
(V_NONE, V_DECIDING, V_ACTUATOR, V_SENSOR) = range(4)

_TP = TrainParams()
#: the magnet's share of the wheel load: without it the rail holds N0 / (N0 + N_F) of the torque
_NO_MAGNET = _TP.loco.static_wheel_load_n / (_TP.loco.static_wheel_load_n
                                             + _TP.magnet.extra_wheel_load_n)

#: the monitor's settings (name: default, unit, meaning); docs/supervisor.md
SETTINGS: dict[str, tuple[float, str, str]] = {
    "torque_nm": (80.0, "N m", "a torque feedback this far ..."),
    "torque_share": (0.1, "1", "... or this share from the modelled torque ..."),
    "torque_samples": (2, "1", "... for this many samples in a row is a mismatch"),
    "clear_samples": (2, "1", "a mismatch undecided that is gone for this many samples was a "
                      "transient"),
    "decide_s": (1.5, "s", "the longest a mismatch waits for the deceleration's verdict; then "
                 "the actuator is called, unless the feedback's mean since the onset lies within "
                 "torque_nm of the model's (a noisy sensor)"),
    "evidence_samples": (5, "1", "the deceleration's verdict needs this many samples since "
                         "the mismatch's onset ..."),
    "gap_m_s2": (0.04, "m/s^2", "... and the two hypotheses' mean predicted decelerations this "
                 "far apart (the model's tolerance)"),
    "sensor_z": (0.7, "1", "the measured deceleration this share of the way from the "
                 "feedback's prediction to the command's (or beyond): the torque sensor failed"),
    "actuator_z": (0.35, "1", "at most this share of the way: the actuator failed"),
    "offset_s": (2.0, "s", "time constant of the learnt offset of the measured deceleration "
                 "against the model (the accelerometer's bias, the model's error)"),
    "slide_share": (0.08, "1", "a wheel slower than the fastest speed reading by this share: a "
                    "slide, when the deceleration is no evidence and no offset is learnt"),
    "move_m_s": (0.5, "m/s", "below this ground speed the deceleration is no evidence"),
    "lost_nm": (50.0, "N m", "a failed axle whose feedback's mean is below this has lost its "
                "torque"),
    "held_nm": (25.0, "N m", "a feedback within this RMS of a constant (while the model moves "
                "by more than torque_nm) is held; of a ramp, slowed"),
    "raise_share": (0.5, "1", "on an axle's torque loss, the healthy axle's command rises by up "
                    "to this times the missing share ..."),
    "raise_rate_1_s": (1.0, "1/s", "... at this rate (a share of its command a second) ..."),
    "raise_slip": (0.05, "1", "... and falls at 5 times it while its wheels turn slower than "
                   "the fastest wheel by this share"),
    "magnet_lag": (0.2, "1", "the sections' lowering progress this far behind the model of the "
                   "command ..."),
    "magnet_samples": (2, "1", "... for this many samples is a magnet fault"),
    "no_magnet_factor": (round(_NO_MAGNET, 4), "1", "on a magnet fault, the torque commands "
                         "times this while the magnet is commanded down but not on the rail: "
                         "the wheel load without it over that with it (datasheet: 25 000 N, "
                         "29 000 N)"),
}
SETTING_NAMES = tuple(SETTINGS)
#: the drive, the train and the sensors as the monitor knows them (datasheet values)
DATASHEET_FIELDS = ("dt", "max_torque_nm", "tau_s", "rise_nm_s", "release_nm_s", "latency_s",
                    "wheel_radius_m", "loco_mass_kg", "rotating_mass_kg", "magnet_force_n",
                    "lowering_s", "raising_s", "car_resistance_n_kg", "rolling_resistance",
                    "coupler_n_m", "coupler_ns_m", "merge_kg")
#: the settings and the datasheet values, one record per train
PARAMS_DTYPE = np.dtype([(k, np.float64) for k in SETTING_NAMES + DATASHEET_FIELDS], align=True)

#: the per-train state (each field's meaning in its comment)
STATE_DTYPE = np.dtype([
    ("t", np.float64),  # time since the episode's start, s
    ("device", np.float64),  # 1: the magnetic device is fitted (the first observation)
    ("that", np.float64, (2,)),  # modelled torque per axle now, N m per wheel
    ("that_prev", np.float64, (2,)),  # ... a control step before
    ("that_mean", np.float64, (2,)),  # ... its mean over the last control step
    ("fb_prev", np.float64, (2,)),  # the last feedback, N m
    ("over_n", np.float64, (2,)),  # samples in a row with the feedback off the model
    ("under_n", np.float64, (2,)),  # samples in a row with it back on the model
    ("verdict", np.int64, (2,)),  # V_NONE, V_DECIDING, V_ACTUATOR or V_SENSOR
    ("onset", np.float64, (2,)),  # the mismatch's onset (its first sample off the model), s
    ("confirmed", np.float64, (2,)),  # 1: torque_samples in a row off the model since
    ("notice_t", np.float64, (2,)),  # the time of the verdict, s
    ("kind", np.int64, (2,)),  # the actuator fault's kind (K_*)
    ("share", np.float64, (2,)),  # the achieved share of the modelled torque, 1 s mean
    ("ev_n", np.float64, (2,)),  # deceleration evidence since the onset: samples ...
    ("ev_meas", np.float64, (2,)),  # ... sums of the measured deceleration less the offset,
    ("ev_cmd", np.float64, (2,)),  # ... of the prediction from the modelled torques,
    ("ev_fb", np.float64, (2,)),  # ... and from the axle's feedback, m/s^2
    ("k_n", np.float64, (2,)),  # sums since the onset for the kind: samples, ...
    ("k_f", np.float64, (2,)),  # ... feedback,
    ("k_ff", np.float64, (2,)),  # ... its square,
    ("k_m", np.float64, (2,)),  # ... model,
    ("k_mm", np.float64, (2,)),  # ... its square,
    ("k_fm", np.float64, (2,)),  # ... their product,
    ("k_t", np.float64, (2,)),  # ... time since the onset,
    ("k_tt", np.float64, (2,)),  # ... its square,
    ("k_tf", np.float64, (2,)),  # ... time times feedback
    ("last_meas", np.float64),  # the last sample's measured deceleration less the offset,
    ("last_cmd", np.float64),  # ... the prediction from the modelled torques,
    ("last_fb", np.float64, (2,)),  # ... and from each axle's feedback, m/s^2
    ("last_valid", np.float64),  # ... 1 if it was evidence
    ("cpl_d", np.float64, (3,)),  # coupler compression under each hypothesis (the
    #                               modelled torques; axle 1's, axle 2's feedback), m
    ("cpl_v", np.float64, (3,)),  # ... its rate, m/s
    ("pred_prev", np.float64, (3,)),  # ... the last step's mean predicted deceleration, m/s^2
    ("onr_prev", np.float64),  # the magnet's share on the rail at the last sample
    ("offset", np.float64),  # learnt offset of the measured deceleration on the model, m/s^2
    ("offset_t", np.float64),  # time it has been learnt, s
    ("boost", np.float64, (2,)),  # the raise of each axle's command, share of it
    ("lower", np.float64),  # 1: the magnet is lowered for good (an axle lost torque)
    ("mag_hat", np.float64),  # modelled lowering progress of the commanded sections
    ("mag_n", np.float64),  # samples in a row with the progress behind the model
    ("mag_fault", np.float64),  # 1: the magnet failed
    ("mag_t", np.float64),  # the time it was noticed, s
    ("mag_kind", np.int64),  # K_FAILS, K_LATE or K_DROPS
    ("mag_was_on", np.float64),  # 1: the magnet was on the rail under this down command
], align=True)

_OBS = {n: i for i, n in enumerate(SENSOR_OBS_NAMES)}
(I_SPEED, I_DECEL, I_SLOPE, I_TQ1, I_TQ2, I_LOW, I_ONR, I_TIME, I_DEVICE, I_MASS) = (
    _OBS[n] for n in ("speed", "decel", "slope", "torque_1", "torque_2", "magnet_lowering",
                      "magnet_on_rail", "time", "device_available", "mass"))
I_WHEELS = np.array([_OBS[f"wheel_speed_{w}"] for w in ("11", "12", "21", "22")], np.int64)
#: the scale of each observation entry (physical = scaled * this)
SCALES = np.array([OBS_SCALE[n] for n in SENSOR_OBS_NAMES])


def datasheet(dt: float = 0.1, max_torque_nm: float = MAX_TORQUE_NM) -> dict[str, float]:
    """What the monitor knows of the train: the env's control step `dt` (s) and torque range
    (N m per wheel), the drive's nominal dynamics, the locomotive's datasheet (wheel radius,
    mass, rotating inertia reduced to the rail, magnet friction and lowering times, running
    resistances, the coupler: ``TrainParams()`` defaults) and the sensors' latency (its
    ``SENSOR_PARAMETERS`` default)."""
    lo, mg, ac, ca = _TP.loco, _TP.magnet, _TP.actuators, _TP.cars
    r = lo.wheel_radius_m
    rot = (2.0 * sum(lo.wheel_inertia_kgm2) + 2.0 * lo.gear_inertia_kgm2) / (r * r)
    return {"dt": float(dt), "max_torque_nm": float(max_torque_nm), "tau_s": ac.torque_lag_s,
            "rise_nm_s": ac.torque_rate_nm_s, "release_nm_s": ac.torque_release_rate_nm_s,
            "latency_s": float(SENSOR_PARAMETERS["latency_s"].default), "wheel_radius_m": r,
            "loco_mass_kg": lo.mass_kg, "rotating_mass_kg": rot,
            "magnet_force_n": 4.0 * mg.friction_force_n, "lowering_s": mg.lowering_time_s,
            "raising_s": mg.raising_time_s, "car_resistance_n_kg": ca.running_resistance,
            "rolling_resistance": lo.rolling_resistance,
            "coupler_n_m": ca.coupler_stiffness_n_m, "coupler_ns_m": ca.coupler_damping_ns_m,
            "merge_kg": CAR_MERGE_KG}


def check_settings(settings: Mapping[str, float] | None) -> dict[str, float]:
    """The monitor's settings: the defaults updated with `settings` (each a finite number
    >= 0; the shares and z levels at most 1). ValueError naming a bad one."""
    out = {k: float(v[0]) for k, v in SETTINGS.items()}
    for k, v in (settings or {}).items():
        if k not in SETTINGS:
            raise ValueError(f"unknown actuator-monitor setting {k!r}; known: {list(SETTINGS)}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ValueError(f"actuator-monitor setting {k!r} must be a number >= 0, got {v!r}")
        out[k] = float(v)
    for k in ("sensor_z", "actuator_z", "no_magnet_factor", "slide_share", "raise_slip"):
        if out[k] > 1.0:
            raise ValueError(f"actuator-monitor setting {k!r} must be at most 1, got {out[k]!r}")
    if out["actuator_z"] >= out["sensor_z"]:
        raise ValueError(f"actuator_z ({out['actuator_z']!r}) must be below sensor_z "
                         f"({out['sensor_z']!r})")
    return out


def make_params(settings: Mapping[str, float] | None = None, dt: float = 0.1,
                max_torque_nm: float = MAX_TORQUE_NM) -> np.ndarray:
    """The parameters (a 1-element array of :data:`PARAMS_DTYPE`): the settings and the
    datasheet for control step `dt` and torque range `max_torque_nm`."""
    for name, v in (("dt", dt), ("max_torque_nm", max_torque_nm)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= 0:
            raise ValueError(f"{name} must be a number > 0, got {v!r}")
    p = np.zeros(1, PARAMS_DTYPE)
    for k, v in {**check_settings(settings), **datasheet(dt, max_torque_nm)}.items():
        p[k] = v
    return p


# ---------------------------------------------------------------------------
# the compiled checks
# ---------------------------------------------------------------------------
@nb.njit(cache=True)
def drive_step(T: float, cmd: float, P: Any) -> tuple[float, float]:
    """The drive's torque after one control step toward `cmd` (N m per wheel: first-order
    lag, rise and release rate limits, in 5 ms substeps as the plant integrates it) and its
    mean over the step."""
    n = max(int(round(P.dt / 0.005)), 1)
    h = P.dt / n
    tot = 0.0
    for _ in range(n):
        rate = min(max((cmd - T) / P.tau_s, -P.release_nm_s), P.rise_nm_s)
        T = min(max(T + h * rate, 0.0), 2500.0)
        tot += T
    return T, tot / n


@nb.njit(cache=True)
def expected_decel(m1: float, m2: float, cars_t: float, slope_permille: float,
                   on_rail: float, P: Any) -> float:
    """The deceleration (m/s^2, > 0 slowing) of a train rolling without slide, with torques
    `m1`, `m2` (N m per wheel of axle 1, 2), `cars_t` t of cars, on a downhill slope, the
    magnet's share `on_rail` on the rail: a point mass, the braking force 2 (m1 + m2) / r,
    the pole shoes' friction, the running and rolling resistances against the downhill pull,
    over the mass with the wheels' and gears' inertia reduced to the rail."""
    m_c = 1000.0 * cars_t
    m = P.loco_mass_kg + m_c
    ip = slope_permille * 1e-3
    force = (2.0 * (m1 + m2) / P.wheel_radius_m + on_rail * P.magnet_force_n
             + P.car_resistance_n_kg * m_c + P.rolling_resistance * P.loco_mass_kg * G0
             - m * G0 * ip / math.sqrt(1.0 + ip * ip))
    return force / (m + P.rotating_mass_kg)


@nb.njit(cache=True)
def coupled_step(d: float, dv: float, m1a: float, m1b: float, m2a: float, m2b: float,
                 cars_t: float, slope_permille: float, on_rail: float, P: Any
                 ) -> tuple[float, float, float]:
    """One control step of the locomotive and its cars as two masses on the coupler spring
    and damper (compression `d`, m, and its rate `dv`, m/s), the torques going linearly from
    (`m1a`, `m2a`) to (`m1b`, `m2b`) N m per wheel over the step, the other forces as in
    :func:`expected_decel`. Returns the new (d, dv) and the locomotive's mean deceleration
    over the step (m/s^2): what its accelerometer reads. A torque step sets the coupler
    swinging (about 2-3 Hz, damping ratio about 0.15), which the locomotive's deceleration
    shows for a second; the point-mass model misses it. Cars lighter than `merge_kg` ride on
    the locomotive (one mass)."""
    m_c = 1000.0 * cars_t
    ip = slope_permille * 1e-3
    sin_a = ip / math.sqrt(1.0 + ip * ip)
    n = max(int(round(P.dt / 0.005)), 1)
    h = P.dt / n
    merged = m_c < P.merge_kg
    m_l = P.loco_mass_kg + P.rotating_mass_kg + (m_c if merged else 0.0)
    fixed_l = (on_rail * P.magnet_force_n + P.rolling_resistance * P.loco_mass_kg * G0
               - (P.loco_mass_kg + (m_c if merged else 0.0)) * G0 * sin_a
               + (P.car_resistance_n_kg * m_c if merged else 0.0))
    fixed_c = P.car_resistance_n_kg * m_c - m_c * G0 * sin_a
    tot = 0.0
    for k in range(n):
        x = (k + 0.5) / n
        brake = 2.0 * ((1.0 - x) * (m1a + m2a) + x * (m1b + m2b)) / P.wheel_radius_m
        if merged:
            tot += (brake + fixed_l) / m_l
            continue
        f = P.coupler_n_m * d + P.coupler_ns_m * dv  # the cars push the locomotive
        dec_l = (brake + fixed_l - f) / m_l
        dec_c = (fixed_c + f) / m_c
        dv += h * (dec_l - dec_c)  # compression grows while the locomotive slows faster
        d += h * dv
        tot += dec_l
    return d, dv, tot / n


@nb.njit(cache=True)
def _kind(s: Any, i: int, P: Any) -> int:
    """The kind of axle i's failure from the sums since the mismatch's onset: lost (no
    torque), held (a constant while the model moves), slowed (a ramp slower than the drive's
    rise), else reduced."""
    n = s.k_n[i]
    if n < 1.0:
        return K_REDUCED
    mf = s.k_f[i] / n
    if mf < P.lost_nm:
        return K_LOST
    var_f = max(s.k_ff[i] / n - mf * mf, 0.0)
    mm = s.k_m[i] / n
    var_m = max(s.k_mm[i] / n - mm * mm, 0.0)
    if var_f < P.held_nm ** 2 and var_m > P.torque_nm ** 2:
        return K_HELD
    # proportional fit f = q m against a ramp f = a + b t
    rss_q = s.k_ff[i] - s.k_fm[i] ** 2 / max(s.k_mm[i], 1e-9)
    stt = s.k_tt[i] - s.k_t[i] ** 2 / n
    if stt > 1e-9 and n >= 3.0:
        b = (s.k_tf[i] - s.k_t[i] * s.k_f[i] / n) / stt
        rss_lin = max(n * var_f - b * b * stt, 0.0)
        if rss_lin / n < P.held_nm ** 2 and rss_lin < rss_q and abs(b) > P.torque_nm \
                and abs(b) < 0.8 * P.rise_nm_s:
            return K_SLOWED
    return K_REDUCED


@nb.njit(cache=True)
def _clear_sums(s: Any, i: int) -> None:
    s.ev_n[i] = s.ev_meas[i] = s.ev_cmd[i] = s.ev_fb[i] = 0.0
    s.k_n[i] = s.k_f[i] = s.k_ff[i] = s.k_m[i] = s.k_mm[i] = s.k_fm[i] = 0.0
    s.k_t[i] = s.k_tt[i] = s.k_tf[i] = 0.0


@nb.njit(cache=True)
def torque_check(s: Any, i: int, fb: float, meas: float, valid: bool, a_cmd: float,
                 a_fb: float, P: Any) -> None:
    """One sample of axle i's torque path: its feedback `fb` (N m) against the modelled
    torque, and, from a mismatch's onset, the measured deceleration `meas` (the
    accelerometer less the learnt offset; evidence where `valid`) against the predictions
    from the modelled torques `a_cmd` and from the feedback `a_fb`.

    The evidence is summed from the sample before the first one off the model: the mean
    deceleration over the window is then the speed lost in it over its length, so the
    coupler's oscillation after a torque step, which averages out of the speed, barely
    biases it. Updates s.verdict (and the time, kind and evidence)."""
    lam = min(P.latency_s / P.dt, 1.0)
    expect = (1.0 - lam) * s.that[i] + lam * s.that_prev[i]
    off = abs(fb - expect) > max(P.torque_nm, P.torque_share * expect)
    v = s.verdict[i]
    if off:
        s.over_n[i] += 1.0
        s.under_n[i] = 0.0
        if v == V_NONE:  # the window opens with the sample before
            v = V_DECIDING
            s.onset[i] = s.t
            s.confirmed[i] = 0.0
            _clear_sums(s, i)
            if s.last_valid > 0.0:
                s.ev_n[i] = 1.0
                s.ev_meas[i] = s.last_meas
                s.ev_cmd[i] = s.last_cmd
                s.ev_fb[i] = s.last_fb[i]
    else:
        s.over_n[i] = 0.0
        s.under_n[i] += 1.0
    if s.over_n[i] >= P.torque_samples:
        s.confirmed[i] = 1.0
    if v == V_DECIDING and s.under_n[i] >= (P.clear_samples if s.confirmed[i] > 0.0 else 1.0):
        v = V_NONE  # a transient (a release that the feedback's latency blurs)
    if v == V_DECIDING or v == V_ACTUATOR:
        tt = s.t - s.onset[i]
        s.k_n[i] += 1.0
        s.k_f[i] += fb
        s.k_ff[i] += fb * fb
        s.k_m[i] += expect
        s.k_mm[i] += expect * expect
        s.k_fm[i] += fb * expect
        s.k_t[i] += tt
        s.k_tt[i] += tt * tt
        s.k_tf[i] += tt * fb
    if v == V_DECIDING:
        if valid:
            s.ev_n[i] += 1.0
            s.ev_meas[i] += meas
            s.ev_cmd[i] += a_cmd
            s.ev_fb[i] += a_fb
        n = s.ev_n[i]
        call = V_DECIDING
        if s.confirmed[i] > 0.0:
            if n >= P.evidence_samples:
                gap = (s.ev_cmd[i] - s.ev_fb[i]) / n
                if abs(gap) >= P.gap_m_s2:
                    z = (s.ev_meas[i] / n - s.ev_fb[i] / n) / gap
                    if z >= P.sensor_z:
                        call = V_SENSOR
                    elif z <= P.actuator_z:
                        call = V_ACTUATOR
            if call == V_DECIDING and s.t - s.onset[i] >= P.decide_s - 1e-9:
                # the deceleration cannot tell: the actuator first, unless the feedback
                # scatters about the model (a noisy sensor: the torque is there on average)
                bias = (s.k_f[i] - s.k_m[i]) / max(s.k_n[i], 1.0)
                call = V_ACTUATOR if abs(bias) >= P.torque_nm else V_SENSOR
        if call != V_DECIDING:
            v = call
            s.notice_t[i] = s.t
    s.verdict[i] = v
    if v == V_ACTUATOR:
        s.kind[i] = _kind(s, i, P)
    w = min(P.dt / 1.0, 1.0)  # the achieved share, 1 s mean
    share = min(max(fb / expect, 0.0), 1.0) if expect > P.torque_nm else 1.0
    s.share[i] += w * (share - s.share[i])


@nb.njit(cache=True)
def magnet_check(s: Any, cmd_down: float, lowering: float, on_rail: float, P: Any) -> None:
    """One sample of the magnet: the sections' lowering progress `lowering` (0 raised, 1
    down) against the model of the command `cmd_down` (the share of sections commanded down
    in the last step); `on_rail` the share on the rail. Updates s.mag_* ."""
    if s.device == 0.0:
        return
    if cmd_down > 0.0:
        s.mag_hat = min(s.mag_hat + P.dt / P.lowering_s, cmd_down)
        if on_rail >= cmd_down - 1e-6:
            s.mag_was_on = 1.0
    else:
        s.mag_hat = max(s.mag_hat - P.dt / P.raising_s, 0.0)
        s.mag_was_on = 0.0
    if s.mag_fault == 0.0:
        if cmd_down > 0.0 and s.mag_hat - lowering > P.magnet_lag:
            s.mag_n += 1.0
        else:
            s.mag_n = 0.0
        if s.mag_n >= P.magnet_samples:
            s.mag_fault = 1.0
            s.mag_t = s.t
            s.mag_kind = K_DROPS if s.mag_was_on > 0.0 else K_FAILS
    elif s.mag_kind == K_FAILS and cmd_down > 0.0 and lowering > P.magnet_lag:
        s.mag_kind = K_LATE  # it lowers after all, late


@nb.njit(cache=True)
def respond(s: Any, wheels: np.ndarray, cmd_down: float, on_rail: float, factors: np.ndarray,
            P: Any) -> bool:
    """The response to what was found: each axle's torque factor (`factors`, 2) and whether
    the magnet is to be lowered (returned). An axle whose actuator lost torque (its achieved
    1 s share below 1) has the other axle's command raised by `raise_share` times the
    missing share, ramped, and taken back while that axle's wheels slip; the magnet is
    lowered. A magnet commanded down but not on the rail after its fault: both torques times
    `no_magnet_factor`."""
    vmax = max(max(wheels[0], wheels[1]), max(wheels[2], wheels[3]))
    for j in range(2):
        i = 1 - j  # axle j is raised when axle i failed
        target = 0.0
        if s.verdict[i] == V_ACTUATOR and s.verdict[j] != V_ACTUATOR:
            target = P.raise_share * (1.0 - s.share[i])
            if s.kind[i] == K_LOST or s.share[i] < 0.8:
                s.lower = 1.0
        mean_j = 0.5 * (wheels[2 * j] + wheels[2 * j + 1])
        slips = vmax > P.move_m_s and mean_j < (1.0 - P.raise_slip) * vmax
        if slips:
            s.boost[j] = max(s.boost[j] - 5.0 * P.raise_rate_1_s * P.dt, 0.0)
        elif s.boost[j] < target:
            s.boost[j] = min(s.boost[j] + P.raise_rate_1_s * P.dt, target)
        else:
            s.boost[j] = target
        factors[j] = 1.0 + s.boost[j]
    if s.mag_fault > 0.0 and cmd_down > 0.0 and on_rail < cmd_down - 1e-6:
        factors[0] *= P.no_magnet_factor
        factors[1] *= P.no_magnet_factor
    return s.lower > 0.0 and s.device > 0.0


@nb.njit(cache=True)
def monitor_rows(obs: np.ndarray, commanded: np.ndarray, starts: np.ndarray, PR: np.ndarray,
                 S: np.ndarray, factors: np.ndarray, lower: np.ndarray) -> None:
    """One control step of N trains: `obs` (N, n_obs) the `sensors` observations, scaled;
    `commanded` (N, 3) what each train was commanded in the step that led to them (torque
    of axle 1, 2 in N m per wheel, the share of magnet sections commanded down); rows in
    `starts` begin an episode (their commands are not read). Updates the states `S` and
    writes each row's torque factors (N, 2) and whether to lower the magnet (N,). `PR`: the
    parameters (:func:`make_params`)."""
    P = PR[0]
    wheels = np.empty(4)
    f2 = np.empty(2)
    pred = np.empty(3)
    for b in range(obs.shape[0]):
        s = S[b]
        o = obs[b]
        t = o[I_TIME] * SCALES[I_TIME]
        fb0 = o[I_TQ1] * SCALES[I_TQ1]
        fb1 = o[I_TQ2] * SCALES[I_TQ2]
        if starts[b]:
            S[b:b + 1] = np.zeros(1, S.dtype)
            s.device = 1.0 if o[I_DEVICE] > 0.5 else 0.0
            s.t = t
            for i in range(2):
                s.share[i] = 1.0
            s.that[0] = s.that_prev[0] = s.that_mean[0] = fb0
            s.that[1] = s.that_prev[1] = s.that_mean[1] = fb1
            s.fb_prev[0], s.fb_prev[1] = fb0, fb1
            s.onr_prev = o[I_ONR] * SCALES[I_ONR]
            factors[b, 0] = factors[b, 1] = 1.0
            lower[b] = False
            continue
        s.t = t
        c_down = min(max(commanded[b, 2], 0.0), 1.0)
        for i in range(2):
            cmd = min(max(commanded[b, i], 0.0), P.max_torque_nm)
            s.that_prev[i] = s.that[i]
            s.that[i], s.that_mean[i] = drive_step(s.that[i], cmd, P)
        for k in range(4):
            wheels[k] = o[I_WHEELS[k]] * SCALES[I_WHEELS[k]]
        radar = o[I_SPEED] * SCALES[I_SPEED]
        cars = o[I_MASS] * SCALES[I_MASS]
        slope = o[I_SLOPE] * SCALES[I_SLOPE]
        on_rail = o[I_ONR] * SCALES[I_ONR]
        accel = o[I_DECEL] * SCALES[I_DECEL]
        vmax = max(max(max(wheels[0], wheels[1]), max(wheels[2], wheels[3])), radar)
        vmin = min(min(wheels[0], wheels[1]), min(wheels[2], wheels[3]))
        valid = vmax > P.move_m_s and vmin >= (1.0 - P.slide_share) * vmax
        # what the accelerometer should read under each hypothesis: the modelled torques,
        # axle 1's or axle 2's feedback (the torques linear between the samples; the magnet
        # as it was at the step's start), read with the sensors' latency
        lam = min(P.latency_s / P.dt, 1.0)
        for hyp in range(3):
            m1a, m1b = s.that_prev[0], s.that[0]
            m2a, m2b = s.that_prev[1], s.that[1]
            if hyp == 1:
                m1a, m1b = s.fb_prev[0], fb0
            elif hyp == 2:
                m2a, m2b = s.fb_prev[1], fb1
            d, dv, mean = coupled_step(s.cpl_d[hyp], s.cpl_v[hyp], m1a, m1b, m2a, m2b, cars,
                                       slope, s.onr_prev, P)
            s.cpl_d[hyp], s.cpl_v[hyp] = d, dv
            pred[hyp] = (1.0 - lam) * mean + lam * s.pred_prev[hyp]
            s.pred_prev[hyp] = mean
        s.onr_prev = on_rail
        a_cmd, a_fb0, a_fb1 = pred[0], pred[1], pred[2]
        meas = accel - s.offset
        torque_check(s, 0, fb0, meas, valid, a_cmd, a_fb0, P)
        torque_check(s, 1, fb1, meas, valid, a_cmd, a_fb1, P)
        quiet = s.over_n[0] == 0.0 and s.over_n[1] == 0.0 and s.verdict[0] == V_NONE \
            and s.verdict[1] == V_NONE
        if quiet and valid:  # the offset of the measured deceleration on the model
            w = min(P.dt / P.offset_s, 1.0)
            s.offset += w * ((accel - a_cmd) - s.offset)
            s.offset_t += P.dt
        s.fb_prev[0], s.fb_prev[1] = fb0, fb1
        s.last_meas, s.last_cmd, s.last_valid = meas, a_cmd, 1.0 if valid else 0.0
        s.last_fb[0], s.last_fb[1] = a_fb0, a_fb1
        magnet_check(s, c_down, o[I_LOW] * SCALES[I_LOW], on_rail, P)
        lower[b] = respond(s, wheels, c_down, on_rail, f2, P)
        factors[b, 0], factors[b, 1] = f2[0], f2[1]


# ---------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------
class ActuatorMonitor:
    """Actuator-fault detection for N trains, called once per control step:

    >>> mon = ActuatorMonitor(dt=0.1)              # the env's control step and torque range
    >>> mon.reset(n)                               # n trains
    >>> factors, lower, noticed = mon.update(obs, commanded, starts)

    `obs` (n, n_obs): the `sensors` observations as the env gives them (scaled); `commanded`
    (n, 3): what each train was commanded in the step that led to `obs` (torque of axle 1
    and 2 in N m per wheel after every correction, the share of magnet sections commanded
    down, 0..1); `starts` (n,): rows that begin an episode with this observation (their
    commands are not read). Returns the factors (n, 2) to multiply the next torque
    commands with (the caller clips to the torque range), whether to lower the magnet (n,;
    where the device is fitted) and the targets noticed so far (n, 3: axle_1, axle_2,
    magnet). :meth:`diagnostics` gives a row's notices with their kind and time."""

    def __init__(self, settings: Mapping[str, float] | None = None, dt: float = 0.1,
                 max_torque_nm: float = MAX_TORQUE_NM) -> None:
        self.settings = check_settings(settings)
        self.P = make_params(self.settings, dt, max_torque_nm)
        self.S = np.zeros(0, STATE_DTYPE)
        #: the factors applied to the commands that led to the last observation, and the
        #: factors returned for the next commands
        self.applied = np.ones((0, 2))
        self._factors = np.ones((0, 2))

    def reset(self, rows: int) -> None:
        """Fresh state for `rows` trains (each starts with its next observation's `starts`)."""
        if isinstance(rows, bool) or not isinstance(rows, (int, np.integer)) or rows < 0:
            raise ValueError(f"rows must be an int >= 0, got {rows!r}")
        self.S = np.zeros(int(rows), STATE_DTYPE)
        self.applied = np.ones((int(rows), 2))
        self._factors = np.ones((int(rows), 2))

    def update(self, obs: np.ndarray, commanded: np.ndarray, starts: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step (see the class doc): (factors, lower, noticed)."""
        n = self.S.shape[0]
        obs = np.asarray(obs, dtype=np.float64)
        cmd = np.asarray(commanded, dtype=np.float64)
        st = np.asarray(starts, dtype=np.bool_)
        if obs.shape != (n, len(SENSOR_OBS_NAMES)):
            raise ValueError(f"obs must have shape ({n}, {len(SENSOR_OBS_NAMES)}) (the "
                             f"'sensors' observation of the {n} rows of reset), got {obs.shape}")
        if cmd.shape != (n, 3):
            raise ValueError(f"commanded must have shape ({n}, 3) (torque_1, torque_2 in N m, "
                             f"the magnet's share down), got {cmd.shape}")
        if st.shape != (n,):
            raise ValueError(f"starts must have shape ({n},), got {st.shape}")
        for name, a in (("obs", obs), ("commanded", cmd)):
            if not np.all(np.isfinite(a)):
                bad = np.argwhere(~np.isfinite(a))[0]
                raise ValueError(f"{name} holds a non-finite value {float(a[tuple(bad)])!r} at "
                                 f"{tuple(int(x) for x in bad)}")
        factors = np.ones((n, 2))
        lower = np.zeros(n, dtype=np.bool_)
        self.applied = np.where(st[:, None], 1.0, self._factors)
        monitor_rows(obs, cmd, st, self.P, self.S, factors, lower)
        self._factors = factors.copy()
        return factors, lower, self.noticed()

    def controller_view(self, obs: np.ndarray) -> np.ndarray:
        """The torque feedback the controller is to read in `obs` (the observation of the last
        :meth:`update`; a scaled copy is returned): while an axle's mismatch is undecided or
        its torque sensor failed, the modelled torque stands in; once its actuator failed,
        the feedback itself (a brake that fails to apply is never masked). Each is divided by
        the factor applied to that axle's command, so that a controller that builds its next
        command on the feedback (an incremental law) does not compound the factor."""
        out = np.array(obs, dtype=np.float32, copy=True)
        if out.shape != (self.S.shape[0], len(SENSOR_OBS_NAMES)):
            raise ValueError(f"obs must have shape ({self.S.shape[0]}, "
                             f"{len(SENSOR_OBS_NAMES)}), got {out.shape}")
        lam = min(float(self.P["latency_s"][0]) / float(self.P["dt"][0]), 1.0)
        model = (1.0 - lam) * self.S["that"] + lam * self.S["that_prev"]
        v = self.S["verdict"]
        for i, col in enumerate((I_TQ1, I_TQ2)):
            fb = out[:, col] * SCALES[col]
            stand = (v[:, i] == V_DECIDING) | (v[:, i] == V_SENSOR)
            val = np.where(stand, model[:, i], fb) / self.applied[:, i]
            out[:, col] = np.clip(val / SCALES[col], 0.0, 1.25)
        return out

    def noticed(self) -> np.ndarray:
        """(n, 3) bool: each row's actuators noticed failing (axle_1, axle_2, magnet)."""
        S = self.S
        return np.column_stack([S["verdict"][:, 0] == V_ACTUATOR,
                                S["verdict"][:, 1] == V_ACTUATOR, S["mag_fault"] > 0.0])

    def torque_sensor_faults(self) -> np.ndarray:
        """(n, 2) bool: the rows' torque feedbacks found faulty (the deceleration followed the
        command): the supervisor isolates these and stands in the modelled torque."""
        return self.S["verdict"] == V_SENSOR

    def diagnostics(self, row: int = 0) -> dict[str, Any]:
        """What the monitor found on train `row` this episode: ``{"actuators": {target:
        {"kind", "t_s"}}, "torque_sensors": {channel: {"t_s"}}}`` (the benchmark reads the
        ``actuators`` entry, ``train.benchmark.running.actuator_notices``)."""
        out: dict[str, Any] = {"actuators": {}, "torque_sensors": {}}
        if not 0 <= row < self.S.shape[0]:
            return out
        s = self.S[row]
        for i in range(2):
            if s["verdict"][i] == V_ACTUATOR:
                out["actuators"][ACTUATOR_TARGETS[i]] = {
                    "kind": KINDS[int(s["kind"][i])], "t_s": float(s["notice_t"][i])}
            elif s["verdict"][i] == V_SENSOR:
                out["torque_sensors"][f"torque_{i + 1}"] = {"t_s": float(s["notice_t"][i])}
        if s["mag_fault"] > 0.0:
            out["actuators"]["magnet"] = {"kind": KINDS[int(s["mag_kind"])],
                                          "t_s": float(s["mag_t"])}
        return out

    def first_notice(self, row: int = 0) -> dict[str, Any] | None:
        """The earliest actuator notice of train `row`, ``{"target", "kind", "t_s"}``, or
        None."""
        notes = self.diagnostics(row)["actuators"]
        if not notes:
            return None
        target = min(notes, key=lambda k: notes[k]["t_s"])
        return {"target": target, **notes[target]}
