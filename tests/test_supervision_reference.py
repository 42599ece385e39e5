"""The supervisor's reference speed (agents/supervision/reference.py) on hand-made readings:
the first observation's check, the reference within the deceleration bounds, the wheels'
calibration onto the radar, and the rolling check that tells a drifting radar from a slide."""

from __future__ import annotations

import numpy as np
import pytest

from agents.supervision import reference as R
from agents.supervision.layout import (ACCEL, OBS_INDEX, OBS_SCALES, PARAMS_DTYPE, RADAR,
                                       REASONS, STATE_DTYPE, TQ, records)
from agents.supervisor import SupervisorCore
from envs.observation import SENSOR_OBS_NAMES
from envs.sensors import NSC

DT = 0.1


def _params(**settings: float):
    return records(SupervisorCore(settings or None).default.copy()[None], PARAMS_DTYPE)[0]


def _state(**fields: float):
    s = np.zeros(1, STATE_DTYPE)[0]
    s["rho"] = 1.0
    for k, v in fields.items():
        s[k] = v
    return s


def _readings(wheels=(5.0, 5.0, 5.0, 5.0), radar=5.0, accel=0.5, torque=(0.0, 0.0)):
    r = np.zeros(NSC)
    r[:4], r[RADAR], r[ACCEL], r[TQ:] = wheels, radar, accel, torque
    return r


def _obs(r: np.ndarray) -> np.ndarray:
    obs = np.zeros(len(SENSOR_OBS_NAMES), np.float32)
    obs[OBS_INDEX] = r / OBS_SCALES
    return obs


@pytest.mark.parametrize("v", [(1.0, 2.0, 3.0, 4.0), (4.0, 1.0, 3.0, 2.0), (5.0, 5.0, 0.0, 5.0)])
def test_median4_is_the_mean_of_the_middle_two(v):
    assert R.median4(*v) == pytest.approx(float(np.median(v)))


def test_the_first_observation_is_checked_a_lying_radar_and_a_dead_wheel_read_the_median():
    P = _params()
    r = _readings(wheels=(5.0, 5.1, 0.0, 4.9), radar=9.0)
    obs = _obs(r)
    out = obs.copy()
    s = _state()
    R.first_observation(s, P, r, obs, out)
    w_med = float(np.median(r[:5]))
    assert s["vref"] == pytest.approx(w_med) and s["vin"] == s["vref"]
    assert out[OBS_INDEX[RADAR]] * OBS_SCALES[RADAR] == pytest.approx(w_med)
    assert out[OBS_INDEX[2]] * OBS_SCALES[2] == pytest.approx(w_med)  # the wheel at rest
    assert out[OBS_INDEX[0]] == obs[OBS_INDEX[0]]  # a healthy wheel reads itself
    s = _state()  # a healthy start: the radar is the reference
    r = _readings(radar=5.02)
    out = _obs(r)
    R.first_observation(s, P, r, _obs(r), out)
    assert s["vref"] == 5.02 and np.array_equal(out, _obs(r))


def test_the_reference_never_changes_faster_than_the_deceleration_bounds():
    P = _params()
    s = _state(vref=5.0, ahi=2.0, alo=-0.5)
    R.reference_speed(s, P, _readings(radar=1.0), 5.0, True, True, 5.0, DT)  # radar says 1
    assert s["vref"] == pytest.approx(5.0 - 2.0 * DT)
    s = _state(vref=5.0, ahi=2.0, alo=-0.5)
    R.reference_speed(s, P, _readings(radar=9.0), 5.0, True, True, 5.0, DT)
    assert s["vref"] == pytest.approx(5.0 + 0.5 * DT)
    s = _state(vref=5.0, ahi=2.0, alo=-0.5)  # a plausible update: reference_gain of the way
    v_old = R.reference_speed(s, P, _readings(radar=5.1), 5.0, True, True, 5.0, DT)
    assert v_old == 5.0 and s["vref"] == pytest.approx(5.0 + P["reference_gain"] * 0.1)


def test_without_the_radar_sliding_wheels_pull_the_reference_down_slowly():
    P = _params()
    s = _state(vref=5.0, ahi=9.0, alo=-9.0, wsig2=P["wheel_noise"] ** 2)
    s["iso"][RADAR] = 1.0
    R.reference_speed(s, P, _readings(wheels=(3.0,) * 4, radar=0.0), 5.0, True, False, 3.0, DT)
    w, band = R.fastest_wheel_estimate(s, P, 3.0)  # less its noise's excess
    assert 2.9 < w < 3.0 and 0.0 < band < 0.2
    assert s["vref"] == pytest.approx(5.0 + P["pull_down"] * (w - 5.0))
    s = _state(vref=5.0, ahi=9.0, alo=-9.0)
    s["iso"][RADAR] = 1.0  # a faster wheel: followed, but a train barely speeds up
    R.reference_speed(s, P, _readings(wheels=(6.0,) * 4, radar=0.0), 5.0, True, False, 6.0, DT)
    assert s["vref"] == pytest.approx(5.0 + 0.5 * DT)


def test_without_the_radar_the_reference_at_walking_pace_is_the_wheels_not_their_noise_top():
    """Four wheels rolling at 0.3 m/s with the noise measured (the datasheet's, and none),
    the radar isolated, the accelerometer reading no deceleration: over 400 samples the
    reference's mean stays within 0.015 m/s of the train's speed, where the fastest of the
    four noisy wheels reads 0.05 m/s high on average (and a reference that followed it up at
    once would ride 0.1 m/s high, a slip of a third)."""
    P = _params()
    sigma = float(np.hypot(P["wheel_noise"], P["wheel_jitter"] * 0.3))
    for noise in (sigma, 0.0):
        rng = np.random.default_rng(0)
        s = _state(vref=0.3, ahi=9.0, alo=-9.0, wsig2=noise ** 2)
        s["iso"][RADAR] = 1.0
        refs, tops = [], []
        for _ in range(400):
            wheels = 0.3 + noise * rng.standard_normal(4)
            w_max = float(wheels.max())
            R.reference_speed(s, P, _readings(wheels=tuple(wheels), radar=0.0, accel=0.0),
                              float(s["vref"]), True, False, w_max, DT)
            refs.append(float(s["vref"]))
            tops.append(w_max)
        assert abs(np.mean(refs[50:]) - 0.3) < 0.015
        assert np.mean(tops) - 0.3 > (0.04 if noise else -1e-12)


def test_without_the_radar_idle_wheels_pull_the_reference_by_the_reference_gain():
    """With little torque on both axles for 0.5 s the wheels roll at the train's speed: a
    reference 0.3 m/s above them (a carried speed running high) moves `reference_gain` of the
    way to them in one sample, where braked wheels move it by `pull_down` only."""
    P = _params()
    for idle, gain in ((0.6, P["reference_gain"]), (0.0, P["pull_down"])):
        s = _state(vref=2.0, ahi=9.0, alo=-9.0, idle_t=idle, wsig2=0.0)
        s["iso"][RADAR] = 1.0
        R.reference_speed(s, P, _readings(wheels=(1.7,) * 4, radar=0.0), 2.0, True, False,
                          1.7, DT)
        assert s["vref"] == pytest.approx(2.0 + gain * (1.7 - 2.0))


def test_the_calibration_takes_the_wheels_scale_onto_the_radar_while_they_roll():
    P = _params()
    s = _state(time=1.0)
    r = _readings(wheels=(4.9, 4.9, 5.1, 5.1), radar=5.0)
    for _ in range(3):
        R.calibrate(s, P, r, True)
    assert s["rho"] == pytest.approx(1.0)
    assert R.axle_scale(s, 0) == pytest.approx(5.0 / 4.9)
    assert R.axle_scale(s, 1) == pytest.approx(5.0 / 5.1)
    braked = _state(time=1.0)  # braking (a torque above calibrate_below_nm): no scale
    R.calibrate(braked, P, _readings(torque=(900.0, 900.0)), True)
    assert braked["rho_r"] == 0.0 and R.axle_scale(braked, 0) == 1.0


def test_wheel_stats_and_axle_speeds_skip_isolated_wheels():
    s = _state(vref=4.0)
    s["iso"][1] = 1.0
    r = _readings(wheels=(4.0, 9.0, 3.0, 5.0))
    w_max, w_mean = R.wheel_stats(s, r, 1.0)
    assert w_max == 5.0 and w_mean == pytest.approx(4.0)
    R.axle_speeds(s, r, w_max)
    assert s["wax"][0] == 4.0 and s["wax"][1] == pytest.approx(4.0)
    s["iso"][0] = 1.0  # no healthy wheel on axle 1: the fastest healthy one
    R.axle_speeds(s, r, w_max)
    assert s["wax"][0] == 5.0


def _rolling(radar_offset: float, checks: int = 2):
    """A train at 5 m/s whose radar reads `radar_offset` above the rolling wheels: rolling
    checks run (the trigger, then the relieved axle rolls for roll_s)."""
    P = _params()
    s = _state(vref=5.0, vin=5.0, ahi=3.0, alo=-0.5, time=5.0, roll_last=-1e9)
    s["wax"][:] = 5.0
    r = _readings(radar=5.0 + radar_offset, accel=0.0)
    started = []
    for j in range(int(checks * (P["roll_interval_s"] + 2 * P["roll_s"]) / DT) + 5):
        s["time"] += DT
        R.inertial_track(s, P, r, True, False, DT, 5.0)
        started.append(int(s["roll_ax"]))
        if s["iso"][RADAR] > 0.0:
            break
    return s, started


def test_a_radar_away_from_the_rolling_axle_in_two_checks_is_isolated():
    s, started = _rolling(0.6)
    assert {1, 2} <= set(started)  # one check on each axle
    assert REASONS[int(s["why"][RADAR])] == "rolling-check" and s["roll_n"] == 2
    assert s["rho"] == 1.0 and s["vref"] == pytest.approx(5.0)


def test_a_radar_that_agrees_with_the_rolling_axle_is_kept():
    s, _ = _rolling(0.0)
    assert s["iso"][RADAR] == 0.0 and s["roll_n"] == 0  # no trigger: the track agrees
    s = _state(vref=5.0, vin=5.0, ein=0.5, ahi=3.0, alo=-0.5, time=5.0, roll_last=-1e9)
    s["wax"][:] = 5.0  # a check starts (the track was off), the radar agrees with the axle
    P = _params()
    r = _readings(radar=5.0, accel=0.0)
    for _ in range(10):
        s["time"] += DT
        R.inertial_track(s, P, r, True, False, DT, 5.0)
    assert s["roll_n"] == 1 and s["iso"][RADAR] == 0.0 and s["roll_ax"] == 0.0
