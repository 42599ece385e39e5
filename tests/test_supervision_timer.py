"""The supervisor's guard on the torque (agents/supervision/timer.py) on hand-made states:
the drive's model, the safety timer that never takes the brake away, the creep guard, the
fallback's torque and a rolling check's relief."""

from __future__ import annotations

import numpy as np
import pytest

from agents.supervision import timer as TM
from agents.supervision.layout import NP, NS, PARAMS_DTYPE, STATE_DTYPE, records
from agents.supervisor import SupervisorCore, _actuator

DT = 0.1


def _rows(n: int = 1, **fields: float):
    P = np.tile(SupervisorCore().default, (n, 1))
    S = np.zeros((n, NS))
    st = records(S, STATE_DTYPE)
    for k, v in fields.items():
        st[k] = v
    return P, S, st


def _guard(P, S, act, fb=(0.0, 0.0), fbmag=False, factors=(1.0, 1.0), lower=False):
    n = S.shape[0]
    act = np.array(act, dtype=np.float64).reshape(n, -1)
    TM.guard(act, P, S, np.tile(fb, (n, 1)).astype(float), np.full(n, fbmag),
             np.tile(factors, (n, 1)).astype(float), np.full(n, lower))
    return act


def _torque(a: float, m: float = 2000.0) -> float:
    return (a + 1.0) * 0.5 * m


def test_the_drive_model_follows_the_command_with_its_lag_and_rate_limits():
    P = records(SupervisorCore().default.copy()[None], PARAMS_DTYPE)[0]
    T = TM.drive_model(0.0, 1000.0, P)
    assert 0.0 < T <= P["rise"] * DT + 1e-9  # the rise rate limits the first step
    for _ in range(100):
        T = TM.drive_model(T, 1000.0, P)
    assert T == pytest.approx(1000.0, abs=1.0)
    down = TM.drive_model(1000.0, 0.0, P)
    assert 1000.0 - down <= P["release"] * DT + 1e-9
    assert _actuator(500.0, 1000.0, SupervisorCore().default) == TM.drive_model(500.0, 1000.0, P)


def test_the_safety_timer_restores_the_fallback_torque_after_timer_s_below_the_floor():
    P, S, st = _rows(tfb=1200.0, vref=5.0)
    st["wax"] = 5.0  # the wheels roll: no slide
    got = []
    for _ in range(30):
        act = _guard(P, S, [-1.0, -1.0, -1.0])  # the controller asks for no torque
        got.append(_torque(act[0, 0]))
    timer = int(round(SupervisorCore().settings["timer_s"] / DT))
    assert got[:timer] == [0.0] * timer and got[timer] == pytest.approx(1200.0)
    assert all(g == pytest.approx(1200.0) for g in got[timer:])
    assert st["over"][0, 0] == pytest.approx((30 - timer) * DT)


def test_the_timer_leaves_a_sliding_axle_and_a_train_at_rest_alone_the_creep_guard_holds_it():
    P, S, st = _rows(tfb=1200.0, vref=5.0)
    st["wax"] = 3.0  # well below the reference: the axles slide, a release is right
    for _ in range(40):
        act = _guard(P, S, [-1.0, -1.0, -1.0])
    assert _torque(act[0, 0]) == 0.0 and st["low"][0, 0] == 0.0
    # standstill (or a creep the reference reads as one): the timer leaves it alone, the
    # creep guard holds it from creep_s on, with a floor that rises from the torque asked
    P, S, st = _rows(tfb=1200.0, vref=0.01, aref=0.0)
    got = []
    for _ in range(40):
        act = _guard(P, S, [-1.0, -1.0, -1.0])
        got.append(_torque(act[0, 0]))
    creep = int(round(SupervisorCore().settings["creep_s"] / DT))
    assert got[:creep - 1] == [0.0] * (creep - 1) and st["low"][0, 0] == 0.0
    assert got[-1] > got[creep] > 0.0


def test_the_creep_guard_raises_a_floor_on_a_train_that_barely_slows():
    P, S, st = _rows(tfb=1200.0, vref=0.5, aref=0.0)
    st["wax"] = 0.5
    st["cmd"] = 200.0
    a = 2.0 * 700.0 / 2000.0 - 1.0  # 700 N m: above the timer's floor (600)
    got = []
    for _ in range(40):
        act = _guard(P, S, [a, a, 1.0])
        got.append(_torque(act[0, 0]))
    settings = SupervisorCore().settings
    creep = int(round(settings["creep_s"] / DT))  # the step at which creep_s is reached
    assert got[:creep - 1] == pytest.approx([700.0] * (creep - 1))
    # the floor starts at the torque commanded and ramps at creep_ramp_nm_s
    assert got[creep - 1] == pytest.approx(700.0 + settings["creep_ramp_nm_s"] * DT)
    assert np.all(np.diff(got[creep - 1:]) > 0.0)


def test_the_fallback_mode_brakes_with_the_fallbacks_torque_and_magnet():
    P, S, st = _rows(tfb=1200.0, vref=5.0, fallback=1.0)
    act = _guard(P, S, [1.0, 1.0, -1.0], fb=(900.0, 3000.0), fbmag=True)
    assert _torque(act[0, 0]) == pytest.approx(900.0)
    assert _torque(act[0, 1]) == pytest.approx(2000.0)  # within the torque range
    assert act[0, 2] == 1.0 and st["cmd"][0, 0] == pytest.approx(900.0)


def test_a_rolling_check_relieves_one_axle_or_both_with_one_torque():
    P, S, st = _rows(tfb=1200.0, vref=5.0, roll_ax=2.0, roll_tq=1000.0)
    st["wax"] = 5.0
    relief = SupervisorCore().settings["roll_relief"]
    act = _guard(P, S, [0.0, 0.0, 1.0])  # 1000 N m each
    assert _torque(act[0, 0]) == pytest.approx(1000.0)
    assert _torque(act[0, 1]) == pytest.approx((1.0 - relief) * 1000.0)
    P, S, st = _rows(tfb=1200.0, vref=5.0, roll_ax=2.0, roll_tq=1000.0)
    st["wax"] = 5.0
    act = _guard(P, S, [0.0, 1.0])  # one torque for both axles
    assert _torque(act[0, 0]) == pytest.approx((1.0 - relief) * 1000.0)


def test_the_actuator_monitors_factors_and_magnet_apply():
    P, S, st = _rows(tfb=1200.0, vref=5.0)
    st["wax"] = 5.0
    act = _guard(P, S, [0.0, 0.0, -1.0], factors=(0.5, 1.0), lower=True)
    assert _torque(act[0, 0]) == pytest.approx(500.0)
    assert _torque(act[0, 1]) == pytest.approx(1000.0) and act[0, 2] == 1.0
    assert NP == P.shape[1]
