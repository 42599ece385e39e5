"""The safety supervisor's named records: its settings, the parameters of a train (the
settings with what the env and the datasheet give) and the per-train state, each a NumPy
structured dtype built from one field table, every field with its unit and meaning.

This module is the one place that knows their layout. The supervisor keeps each train's
parameters and state as float64 rows (``SupervisorCore.P`` (N, NP) and ``SupervisorCore.S``
(N, NS)); the compiled code views a row as its record (:func:`params_of`, :func:`state_of`)
and reads every field by name. Every field is float64: a flag, a count, an axle number or a
reason code is a float, the rows being plain float arrays.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
# the named-record helpers are the sensor model's (one definition of a record's layout)
from envs.sensors import NSC, SENSOR_CHANNELS, LayoutField, record_dtype, slot  # noqa: F401

#: why a channel was isolated (the code in a state's `why`, and the diagnostics' name)
REASONS = ("", "frozen", "zero", "pair", "above-train", "no-echo", "jump", "below-wheels",
           "residual", "above-idle-wheels", "intermittent", "noisy", "rolling-check",
           "released-slow")
(R_NONE, R_FROZEN, R_ZERO, R_PAIR, R_ABOVE, R_NOECHO, R_JUMP, R_BELOW, R_RESIDUAL,
 R_IDLE, R_INTERMITTENT, R_NOISY, R_ROLLING, R_RELEASED) = range(14)
#: the channels the checks name (indices of SENSOR_CHANNELS: wheels 0-3, then these)
W0, RADAR, ACCEL, TQ = 0, 4, 5, 6

_OBS = {n: i for i, n in enumerate(SENSOR_OBS_NAMES)}
#: the observation index and scale of each sensor channel
OBS_INDEX = np.array([_OBS[c] for c in SENSOR_CHANNELS], dtype=np.int64)
OBS_SCALES = np.array([OBS_SCALE[c] for c in SENSOR_CHANNELS])
I_TIME, I_MASS, I_SLOPE, I_DEVICE = (_OBS["time"], _OBS["mass"], _OBS["slope"],
                                      _OBS["device_available"])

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
    "pair_slip_share": (0.2, "1", "... the one farther from the other sensors' speed is "
                        "faulty, a reading below it counted only past this share of it (the "
                        "slip a braked axle may run at without a fault)"),
    "released_slow_s": (1.5, "s", "an axle whose two wheels read below the reference by a "
                        "slide's margin (timer_slide_m_s, timer_slide_share) while its torque, "
                        "modelled and fed back, stays below idle_share of the fallback torque, "
                        "for this long: both its wheel sensors are faulty (a released axle "
                        "spins up within a fraction of a second)"),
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


#: one train's parameters: every setting (SETTINGS, by its name), then what
#: ``SupervisorCore.configure`` reads off the env (the control step, the torque range), the
#: drive's nominal dynamics and the sensors as configured (``agents.supervisor.NOMINAL``)
PARAMS_FIELDS: tuple[LayoutField, ...] = (
    *(LayoutField(k, (), unit, meaning) for k, (_, unit, meaning) in SETTINGS.items()),
    LayoutField("dt", (), "s", "the env's control step"),
    LayoutField("max_torque", (), "N m", "the env's largest torque command per wheel"),
    LayoutField("tau", (), "s", "the drive's torque lag (TrainParams().actuators)"),
    LayoutField("rise", (), "N m/s", "the drive's largest torque rise rate"),
    LayoutField("release", (), "N m/s", "the drive's largest torque release rate"),
    LayoutField("radar_min", (), "m/s", "the radar's minimum speed (below it it reads 0)"),
    LayoutField("latency", (), "s", "every reading's largest delay"),
    LayoutField("radar_period", (), "s", "the radar's slowest update period"),
    LayoutField("radar_noise", (), "m/s", "the radar's white noise"),
    LayoutField("wheel_noise", (), "m/s", "a wheel reading's white noise"),
    LayoutField("wheel_jitter", (), "1", "a wheel reading's relative noise"),
    LayoutField("freeze_on", (NSC,), "0/1", "per channel (SENSOR_CHANNELS order): 1 if it has "
                "noise on the datasheet, so that a frozen reading is news"),
)

#: one train's state, from one control step to the next (SENSOR_CHANNELS order where a field
#: has NSC entries; axle 1, axle 2 where it has 2; the wheels' order where it has 4)
STATE_FIELDS: tuple[LayoutField, ...] = (
    LayoutField("iso", (NSC,), "0/1", "1: the channel is isolated for the rest of the episode"),
    LayoutField("iso_t", (NSC,), "s", "when it was isolated (since the start)"),
    LayoutField("why", (NSC,), "code", "why: an index of REASONS"),
    LayoutField("prev", (NSC,), "obs", "the last sample's reading, as observed (scaled)"),
    LayoutField("rep", (NSC,), "1", "how many times in a row the reading repeated while the "
                "train moves"),
    LayoutField("pair_n", (2,), "1", "samples in a row the axle's two wheels read apart"),
    LayoutField("above_n", (4,), "1", "samples in a row the wheel read above the train"),
    LayoutField("echo_n", (), "1", "samples in a row the ground speed read 0 at speed"),
    LayoutField("jump_n", (), "1", "samples in a row the ground speed jumped away"),
    LayoutField("below_n", (), "1", "samples in a row the ground speed read below a wheel"),
    LayoutField("accel_n", (), "1", "samples in a row the accelerometer disagreed with the "
                "reference's slope"),
    LayoutField("idle_n", (), "1", "samples in a row the ground speed read above every idle "
                "wheel"),
    LayoutField("tq_n", (2,), "0/1", "1: the last sample's torque feedback was far from the "
                "model"),
    LayoutField("vref", (), "m/s", "the reference speed"),
    LayoutField("aref", (), "m/s^2", "the reference deceleration (its 1 s mean slope)"),
    LayoutField("ameas", (), "m/s^2", "the accelerometer's 1 s mean"),
    LayoutField("rho_r", (), "m/s", "the calibration's sum of ground-speed readings"),
    LayoutField("rho_w", (), "m/s", "the calibration's sum of the wheels' mean readings"),
    LayoutField("rho", (), "1", "the wheels' scale onto the radar's (1: uncalibrated)"),
    LayoutField("fallback", (), "0/1", "1: the fallback mode is on, for good"),
    LayoutField("fallback_t", (), "s", "when it began"),
    LayoutField("tfb", (), "N m", "the fallback torque of the train (agents.fallback), per "
                "wheel"),
    LayoutField("device", (), "0/1", "1: the first observation read a magnet fitted"),
    LayoutField("time", (), "s", "the time of the sample"),
    LayoutField("that", (2,), "N m", "each axle's modelled torque (the drive's answer to the "
                "last command)"),
    LayoutField("cmd", (2,), "N m", "each axle's torque commanded last"),
    LayoutField("low", (2,), "s", "how long the axle has been asked for less than the timer's "
                "floor"),
    LayoutField("over", (2,), "s", "how long the timer or the creep guard held its floor"),
    LayoutField("that_prev", (2,), "N m", "the modelled torque a step before (the feedback's "
                "latency)"),
    LayoutField("wprev", (), "m/s", "the healthy wheels' mean speed, last sample"),
    LayoutField("aw", (), "m/s^2", "its 1 s mean slope"),
    LayoutField("glitch", (NSC,), "1", "each channel's decaying count of implausible samples"),
    LayoutField("prevphys", (NSC,), "channel unit", "the last sample's readings"),
    LayoutField("dvar", (2,), "(m/s)^2", "mean square change of each axle's reading difference"),
    LayoutField("wvar", (4,), "(m/s)^2", "mean square change of each wheel's reading"),
    LayoutField("rel_t", (2,), "s", "how long each axle has read as sliding with little "
                "torque"),
    LayoutField("wsig2", (), "(m/s)^2", "a wheel reading's noise variance, measured on the "
                "healthy axles' reading differences (a 2 s mean; the datasheet's until "
                "then, never above it)"),
    LayoutField("idle_t", (), "s", "how long both modelled torques have been low"),
    LayoutField("wmax", (), "m/s", "the fastest healthy wheel, last sample (radar's scale)"),
    LayoutField("abias", (), "m/s^2", "the accelerometer's bias estimate"),
    LayoutField("rrun", (), "1", "the current run of one repeated radar reading (samples)"),
    LayoutField("rholds", (), "1", "the longest run seen, at most the slowest update's: the "
                "radar's update period as measured"),
    LayoutField("rvar", (), "(m/s)^2", "mean square of the radar's updates less the carried "
                "speed"),
    LayoutField("wax", (2,), "m/s", "each axle's healthy wheels' mean, on the radar's scale"),
    LayoutField("creep_t", (), "s", "how long the train has been slow and barely slowing"),
    LayoutField("cfloor", (2,), "N m", "the creep guard's torque floor per axle (0: none)"),
    LayoutField("vin", (), "m/s", "the inertial track: the speed the accelerometer carries "
                "from the last rolling check, less the bias those checks measured"),
    LayoutField("vin_t0", (), "s", "when the track was last anchored"),
    LayoutField("ein", (), "m/s", "the ground speed's filtered difference from the track"),
    LayoutField("bin", (), "m/s^2", "the accelerometer bias the rolling checks measured"),
    LayoutField("roll_ax", (), "axle", "the axle a rolling check relieves (1, 2; 0: none)"),
    LayoutField("roll_t", (), "s", "time into the rolling check"),
    LayoutField("roll_tq", (), "N m", "the relieved axle's torque before the check"),
    LayoutField("roll_last", (), "s", "when the last rolling check ended"),
    LayoutField("roll_n", (), "1", "how many rolling checks ran"),
    LayoutField("ahi", (), "m/s^2", "the largest deceleration the train can have "
                "(agents.supervisor.decel_bounds)"),
    LayoutField("alo", (), "m/s^2", "the smallest (the slope's pull with no brake)"),
    LayoutField("rho_ax", (2,), "m/s", "the calibration's sum of each axle's mean readings"),
    LayoutField("roll_bad", (), "1", "rolling checks in a row that found the radar away"),
    LayoutField("manyup", (), "1", "samples in a row with three or more wheels above the "
                "reference"),
)
PARAMS_DTYPE = record_dtype(PARAMS_FIELDS)
STATE_DTYPE = record_dtype(STATE_FIELDS)
#: the float64 slots of a parameter row and of a state row
NP = PARAMS_DTYPE.itemsize // 8
NS = STATE_DTYPE.itemsize // 8


def records(rows: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Float rows (N, width) viewed as N records of `dtype` (writing a field writes `rows`)."""
    return rows.view(dtype)[..., 0]


@nb.njit(cache=True, inline="always")
def params_of(row: np.ndarray):
    """A parameter row (NP float64 slots) as its record (PARAMS_FIELDS)."""
    return row.view(PARAMS_DTYPE)[0]


@nb.njit(cache=True, inline="always")
def state_of(row: np.ndarray):
    """A state row (NS float64 slots) as its record (STATE_FIELDS)."""
    return row.view(STATE_DTYPE)[0]
