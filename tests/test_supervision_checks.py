"""The supervisor's plausibility checks (agents/supervision/checks.py), each compiled function
on its own hand-made stream of readings: it isolates the faulty channel, with its reason, at
the sample its settings say, and leaves a healthy stream alone."""

from __future__ import annotations

import numpy as np
import pytest

from agents.supervision import checks as C
from agents.supervision.layout import (ACCEL, PARAMS_DTYPE, RADAR, REASONS, STATE_DTYPE, TQ,
                                       records)
from agents.supervisor import SupervisorCore
from envs.sensors import NSC

DT = 0.1


def _params(**settings: float):
    """The supervisor's parameter record as configured (the defaults unless given)."""
    return records(SupervisorCore(settings or None).default.copy()[None], PARAMS_DTYPE)[0]


def _state(**fields: float):
    """A fresh state record with `fields` set (the rest 0)."""
    s = np.zeros(1, STATE_DTYPE)[0]
    s["rho"] = 1.0
    for k, v in fields.items():
        s[k] = v
    return s


def _readings(wheels=(5.0, 5.0, 5.0, 5.0), radar=5.0, accel=0.5, torque=(800.0, 800.0)):
    r = np.zeros(NSC)
    r[:4], r[RADAR], r[ACCEL], r[TQ:] = wheels, radar, accel, torque
    return r


def _why(s, c: int) -> str | None:
    return REASONS[int(s["why"][c])] if s["iso"][c] > 0.0 else None


def test_isolate_keeps_the_first_reason_and_time():
    s = _state(time=2.0)
    C.isolate(s, 3, REASONS.index("pair"))
    s["time"] = 3.0
    C.isolate(s, 3, REASONS.index("zero"))
    assert _why(s, 3) == "pair" and s["iso_t"][3] == 2.0
    assert s["iso"].sum() == 1.0


def test_isolating_the_radar_drops_what_was_learnt_on_it():
    """The wheels' calibration onto the radar's scale and the accelerometer's bias learnt on
    the radar go with it (a lying radar corrupts both); isolating a wheel keeps them."""
    s = _state(time=2.0, rho=1.08, abias=0.09, bin=0.07)
    s["rho_ax"][:] = (3.0, 3.1)
    C.isolate(s, 2, REASONS.index("pair"))
    assert s["rho"] == 1.08 and s["abias"] == 0.09 and s["rho_ax"][0] == 3.0
    C.isolate(s, RADAR, REASONS.index("noisy"))
    assert s["rho"] == 1.0 and s["abias"] == 0.0 and list(s["rho_ax"]) == [0.0, 0.0]


def test_glitches_decay_into_intermittent_only_at_the_limit():
    P, s = _params(), _state()
    C.glitch(s, RADAR, P)
    C.glitch(s, RADAR, P)
    assert _why(s, RADAR) is None  # 2 < glitch_limit 2.5
    C.glitch(s, RADAR, P)
    assert _why(s, RADAR) == "intermittent"


def test_a_frozen_wheel_is_isolated_after_freeze_repeats_while_the_train_moves():
    P = _params()
    for moving, expect in ((True, "frozen"), (False, None)):
        s = _state()
        found = []
        for j in range(6):
            C.frozen(s, P, 0, 0.25, moving, 5.0, DT)  # the very same reading again
            found.append(_why(s, 0))
        assert found[:2] == [None, None] if moving else found == [None] * 6
        if moving:
            assert found[2] == expect  # the first sample, then freeze_repeats (2) repeats


def test_a_clipped_torque_reading_and_a_noisy_one_are_not_frozen():
    P, s = _params(), _state()
    for _ in range(6):
        C.frozen(s, P, TQ, 1.25, True, 5.0, DT)  # the reading's top: a clip repeats
    assert _why(s, TQ) is None
    for j in range(6):
        C.frozen(s, P, TQ, 0.4 + 0.01 * j, True, 5.0, DT)
    assert _why(s, TQ) is None


def test_a_radar_held_between_updates_is_not_frozen_but_stuck_for_longer_is():
    P = _params()
    s = _state()
    # an update every 2 samples (0.2 s, the slowest radar's) for 3 s: never frozen
    for j in range(30):
        C.frozen(s, P, RADAR, 0.5 - 0.01 * (j // 2), True, 5.0, DT)
    assert _why(s, RADAR) is None and s["rholds"] == 1.0
    for j in range(3):  # held at one value: freeze_repeats + the held repeat, then frozen
        C.frozen(s, P, RADAR, 0.2, True, 5.0, DT)
    assert _why(s, RADAR) is None
    C.frozen(s, P, RADAR, 0.2, True, 5.0, DT)
    assert _why(s, RADAR) == "frozen"


def test_a_wheel_at_rest_beside_its_turning_partner_is_dead():
    P = _params()
    s = _state()
    C.wheel_zero(s, P, _readings(wheels=(5.0, 5.0, 0.0, 5.0)))
    assert _why(s, 2) == "zero" and s["iso"].sum() == 1.0
    s = _state()  # both slow: a train near rest, nothing to say
    C.wheel_zero(s, P, _readings(wheels=(0.3, 0.0, 0.3, 0.3)))
    assert s["iso"].sum() == 0.0


def _pair_stream(P, s, readings, v=5.0):
    reject = np.zeros(NSC, dtype=np.bool_)
    s["prevphys"][:] = readings[0]
    out = []
    for r in readings:
        reject[:] = False
        C.wheel_pair(s, P, r, 0, v, 1.0, DT, reject)
        s["prevphys"][:] = r
        out.append((_why(s, 0), _why(s, 1), bool(reject[0]), bool(reject[1])))
    return out


def test_two_wheels_apart_for_pair_samples_isolate_the_one_away_from_the_others():
    P, s = _params(), _state(time=0.5)  # in the first second the noise check waits
    healthy = _readings()
    low = _readings(wheels=(5.0, 3.5, 5.0, 5.0))
    res = _pair_stream(P, s, [healthy, low, low, low])
    assert [x[1] for x in res] == [None, None, None, "pair"]  # pair_samples 3
    assert res[-1][0] is None  # wheel 11 agrees with the other axle


def test_a_wheel_drifting_up_on_a_slipping_axle_is_isolated_not_its_healthy_partner():
    """The train at 5 m/s, the other axle at 4.9, axle 1 braked at 12 % slip (4.4 m/s): its
    wheel 11 drifts up to 5.3, 0.35 above the others' speed (4.95), and its healthy partner is
    0.55 below it (the datasheet's noise puts the pair's limit near 0.8 m/s apart); the one
    farther from the others would be the partner. A braked
    axle runs slower than the train, never faster: wheel 11 is the one isolated. A wheel far
    below the slip a braked axle runs at is still the faulty one."""
    P, s = _params(), _state(time=0.5)
    up = [_readings(wheels=(4.4 + 0.1 * j, 4.4, 4.9, 4.9)) for j in range(10)]
    up += [_readings(wheels=(5.3, 4.4, 4.9, 4.9))] * 4  # 0.9 apart: past the pair's noise
    res = _pair_stream(P, s, up)
    assert res[-1][:2] == ("pair", None)
    P, s = _params(), _state(time=0.5)  # wheel 12 drifting down far past the slip: it
    down = [_readings(wheels=(4.9, 4.9 - 0.1 * j, 4.9, 4.9)) for j in range(20)]
    down += [_readings(wheels=(4.9, 2.9, 4.9, 4.9))] * 4
    res = _pair_stream(P, s, down)
    assert res[-1][:2] == (None, "pair")


@pytest.mark.parametrize("noise", [0.01, 0.03])
def test_the_pair_checks_measure_the_wheels_noise(noise):
    """An axle's two wheels with white noise `noise` (below the datasheet's 0.05 m/s) for
    20 s: the noise measured on their difference's changes (a 2 s mean, from the datasheet's)
    is within a fifth of it."""
    P, s = _params(), _state(time=2.0, wsig2=0.05 ** 2)  # the datasheet's, until measured
    rng = np.random.default_rng(1)
    stream = [_readings(wheels=tuple(3.0 + noise * rng.standard_normal(4))) for _ in range(200)]
    _pair_stream(P, s, stream, v=3.0)
    assert np.sqrt(s["wsig2"]) == pytest.approx(noise, rel=0.2)


def _released_stream(P, s, wheels, torque, n, v=5.0):
    out = []
    for _ in range(n):
        C.released_slow(s, P, _readings(wheels=wheels, torque=torque), 0, v, DT)
        out.append((_why(s, 0), _why(s, 1)))
    return out


def test_a_released_axle_that_keeps_reading_slow_has_its_wheel_sensors_isolated():
    """The train at 5 m/s, the other axle there too, axle 1 reading 0.5 m/s slow (past the
    slide margin, 0.35 m/s) with no torque on it: after `released_slow_s` both its sensors
    are faulty (a released axle spins up at once); one of them far below the other alone is
    the faulty one. A braked axle reading slow slides: left alone; so is an axle beside
    another that reads slow too (the reference is what lies)."""
    P = _params()
    n = int(round(P["released_slow_s"] / DT))
    s = _state(tfb=1200.0)
    res = _released_stream(P, s, (4.5, 4.5, 5.0, 5.0), (0.0, 0.0), n)
    assert res[n - 2] == (None, None) and res[n - 1] == ("released-slow", "released-slow")
    s = _state(tfb=1200.0)
    res = _released_stream(P, s, (4.9, 4.0, 5.0, 5.0), (0.0, 0.0), n)
    assert res[-1] == (None, "released-slow")
    for wheels, torque in (((4.5, 4.5, 5.0, 5.0), (900.0, 0.0)), ((4.5, 4.5, 4.5, 4.5), (0.0, 0.0))):
        s = _state(tfb=1200.0)
        s["that"][0] = torque[0]
        assert _released_stream(P, s, wheels, torque, 2 * n)[-1] == (None, None)


def test_a_single_jump_of_one_wheel_is_rejected_and_counted_not_isolated():
    P, s = _params(), _state(time=0.5)
    healthy = _readings()
    spike = _readings(wheels=(5.0, 7.0, 5.0, 5.0))
    res = _pair_stream(P, s, [healthy, spike, healthy, healthy])
    assert res[1][3] and not res[1][2]  # wheel 12 jumped alone: its stand-in reads
    assert s["iso"].sum() == 0.0 and s["glitch"][1] == pytest.approx(1.0)


def test_a_noisy_wheel_is_the_one_whose_reading_changes_more():
    P, s = _params(), _state(time=2.0)
    rng = np.random.default_rng(1)
    res = []
    for j in range(30):
        r = _readings(wheels=(5.0 + 0.01 * rng.standard_normal(), 5.0 + 0.6 * (-1) ** j,
                              5.0, 5.0))
        res.append(C.noisy_wheel(s, P, r, 0, DT))
        s["prevphys"][:] = r
    assert any(res) and _why(s, 1) == "noisy" and _why(s, 0) is None
    s2 = _state(time=2.0)  # the same readings' noise on both (the train's): not noisy
    for j in range(30):
        r = _readings(wheels=(5.0 + 0.3 * (-1) ** j,) * 2 + (5.0, 5.0))
        assert not C.noisy_wheel(s2, P, r, 0, DT)
        s2["prevphys"][:] = r


def test_a_wheel_above_the_train_is_faulty_but_three_above_say_the_radar_is_low():
    P = _params()
    s = _state()
    for _ in range(3):
        C.wheels_above(s, P, _readings(wheels=(5.0, 5.0, 6.5, 5.0)), 5.0, 1.0)
    assert _why(s, 2) == "above-train" and _why(s, RADAR) is None
    s = _state()
    for j in range(3):
        C.wheels_above(s, P, _readings(wheels=(6.5, 6.5, 6.5, 5.0)), 5.0, 1.0)
        assert s["iso"][:4].sum() == 0.0
    assert _why(s, RADAR) == "below-wheels"


def test_a_radar_without_echo_at_speed_is_dead_after_echo_samples_updates():
    P, s = _params(), _state()
    n = int(P["echo_samples"])
    for j in range(n):
        assert C.radar_no_echo(s, P, _readings(radar=0.0), 5.0, 5.0)
        assert (_why(s, RADAR) == "no-echo") == (j == n - 1)
    s = _state()  # below its minimum speed a 0 is what it reads
    assert not C.radar_no_echo(s, P, _readings(wheels=(0.4,) * 4, radar=0.0), 0.4, 0.4)


def test_a_radar_jump_the_wheels_disagree_with_is_implausible_and_lasting_is_faulty():
    P, s = _params(), _state()
    tol = C.jump_tolerance(P, 5.0, 0.5)
    assert tol > P["jump_m_s"]
    jumped = _readings(radar=7.0)
    assert not C.radar_jump(s, P, jumped, 5.0, tol, 5.0, True)
    assert s["jump_n"] == 1.0 and _why(s, RADAR) is None
    assert C.radar_jump(s, P, _readings(), 5.0, tol, 5.0, True)  # back: plausible again
    assert s["jump_n"] == 0.0 and s["glitch"][RADAR] == 1.0
    # jump_samples in a row: isolated at the third; each was a glitch too, and with the
    # default glitch_limit the count of glitches gets there first
    for limit, why in ((None, "intermittent"), (10.0, "jump")):
        P = _params(glitch_limit=limit) if limit else _params()
        s = _state()
        found = []
        for _ in range(3):
            C.radar_jump(s, P, jumped, 5.0, tol, 5.0, True)
            found.append(_why(s, RADAR))
        assert found == [None, None, why]
    s = _state()  # the wheels agree with the new reading: the carried speed was off
    for _ in range(5):
        assert C.radar_jump(s, P, _readings(wheels=(7.0,) * 4, radar=7.0), 5.0, tol, 7.0, True)
    assert _why(s, RADAR) is None


def test_a_radar_below_the_fastest_wheel_is_faulty():
    P, s = _params(), _state()
    r = _readings(radar=4.0)
    assert [C.radar_below(s, P, r, 5.0) for _ in range(3)] == [False, False, True]
    assert _why(s, RADAR) == "below-wheels"


def test_a_radar_above_every_idle_wheel_is_wrong_unless_they_spin_up():
    P = _params()
    s = _state(idle_t=1.0, wmax=4.0)
    r = _readings(wheels=(4.0,) * 4, radar=5.0)
    assert [C.radar_above_idle(s, P, r, 4.0, True, DT) for _ in range(3)] == [False, False,
                                                                             True]
    assert _why(s, RADAR) == "above-idle-wheels"
    s = _state(idle_t=1.0, wmax=3.0)  # the fastest wheel spins up after a slide
    assert not C.radar_above_idle(s, P, r, 4.0, True, DT) and s["idle_n"] == 0.0
    s = _state(idle_t=0.2, wmax=4.0)  # braked: the wheels may slide below the train
    assert not C.radar_above_idle(s, P, r, 4.0, True, DT) and s["idle_n"] == 0.0


def test_a_noisy_radar_is_isolated_only_after_the_first_second():
    P = _params()
    s = _state(time=0.5)
    for j in range(20):
        C.radar_noisy(s, P, _readings(radar=5.0 + 0.5 * (-1) ** j), 5.0, True)
    assert _why(s, RADAR) is None and s["rvar"] > P["radar_noisy_m_s"] ** 2
    s["time"] = 1.1
    C.radar_noisy(s, P, _readings(radar=5.5), 5.0, True)
    assert _why(s, RADAR) == "noisy"


def test_radar_checks_a_held_reading_is_no_update():
    P, s = _params(), _state()
    assert not C.radar_checks(s, P, _readings(), 5.0, 0.5, 5.0, True, True, DT)
    assert C.radar_checks(s, P, _readings(), 5.0, 0.5, 5.0, True, False, DT)
    C.isolate(s, RADAR, 1)
    assert not C.radar_checks(s, P, _readings(), 5.0, 0.5, 5.0, True, False, DT)


@pytest.mark.parametrize("wheels_slope, bad", [(0.5, ACCEL), (1.5, RADAR)])
def test_accelerometer_and_reference_apart_the_wheels_decide_which_is_faulty(wheels_slope,
                                                                              bad):
    P = _params()
    s = _state(time=2.0, ameas=1.5, aref=0.5, aw=wheels_slope)
    n = int(P["accel_samples"])
    for j in range(n):
        assert s["iso"].sum() == 0.0
        C.accel_residual(s, P, True)
    assert _why(s, bad) == "residual" and s["iso"].sum() == 1.0


def test_a_torque_spike_reads_the_model_and_counts_once():
    P = _params()
    s = _state()
    s["that"][:] = s["that_prev"][:] = 800.0
    reject = np.zeros(NSC, dtype=np.bool_)
    C.torque_feedback(s, P, _readings(torque=(805.0, 800.0)), DT, reject)
    assert not reject.any()
    C.torque_feedback(s, P, _readings(torque=(1200.0, 800.0)), DT, reject)
    assert reject[TQ] and not reject[TQ + 1] and s["glitch"][TQ] == 1.0
    C.torque_feedback(s, P, _readings(torque=(1200.0, 800.0)), DT, reject)
    assert s["glitch"][TQ] == 1.0  # a lasting mismatch is the actuator monitor's
    assert s["iso"].sum() == 0.0


@pytest.mark.parametrize("channels, on", [((0, 1), True), ((2, 3), True), ((RADAR, ACCEL), True),
                                          ((0, 2, TQ), True), ((0, 2), False), ((RADAR,), False)])
def test_the_fallback_mode_begins_when_too_few_healthy_channels_remain(channels, on):
    s = _state(time=4.0)
    for c in channels:
        C.isolate(s, c, 1)
    C.fallback_due(s)
    assert (s["fallback"] > 0.0) == on
    assert s["fallback_t"] == (4.0 if on else 0.0)
