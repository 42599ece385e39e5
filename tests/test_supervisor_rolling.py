"""The supervisor's rolling check (agents/supervisor.py, `_inertial_track` and `guard`) on
hand-made observation streams: a ground-speed sensor that drifts away from the train is
isolated by the wheels of a relieved axle; a healthy one, under an accelerometer with the
largest typical bias, is not; the relief reaches the drive with one torque for both axles,
and the relieved axle's torque feedback isolates nothing."""

from __future__ import annotations

import numpy as np
import pytest

from agents import supervisor as SV
from envs.sensors import SENSOR_PARAMETERS

from test_supervisor import Constant, _observations, _stream, _supervise

BIAS = SENSOR_PARAMETERS["accel_bias_m_s2"].typical[1]  # the largest typical bias, m/s^2


class OneTorque(Constant):
    """Constant, with one torque for both axles ([torque, magnet])."""

    env_kwargs = {"observation": "sensors", "per_axle": False}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        act, state = super().predict(obs, state, episode_start, deterministic)
        return np.delete(act, 1, axis=-1), state


def _braking(rate: float = 0.0, bias: float = 0.0, seed: int = 0):
    """A train braking from 4 m/s at 0.3 m/s^2 for 10 s, its radar drifting at `rate`
    (m/s per s, from 0 s), its accelerometer reading `bias` high."""
    readings, t = _stream(n=100, seed=seed, v0=4.0, decel=0.3)
    readings[:, 4] += rate * t
    readings[:, 5] += bias
    return readings, t


#: (drift rate m/s per s, accelerometer bias m/s^2): the inertial track sees the radar part
#: from it at rate + bias; a radar drifting down is seen by the wheels too (faster than it),
#: whatever the bias; a radar drifting up at minus the bias is the blind spot that only the
#: other checks see (docs/supervisor.md)
DRIFTS = [(0.05, 0.0), (0.05, BIAS), (-0.05, 0.0), (-0.05, BIAS), (-0.05, -BIAS), (0.1, -BIAS)]


@pytest.mark.parametrize("rate, bias", DRIFTS)
def test_a_rolling_check_isolates_a_drifting_radar(rate, bias):
    readings, t = _braking(rate, bias)
    sup, _ = _supervise(_observations(readings, t))
    d = sup.diagnostics()
    iso = d["isolated"]
    assert list(iso) == ["speed"] and iso["speed"]["reason"] == "rolling-check", iso
    # found within about the time the drift takes to exceed the check's tolerance
    # (roll_tol_m_s + roll_tol_share x the speed), plus the checks' interval
    st = SV.default_settings()
    tol = st["roll_tol_m_s"] + st["roll_tol_share"] * 4.0
    trig = st["roll_trigger_m_s"] + st["roll_trigger_share"] * 4.0
    seen = max(tol / abs(rate), trig / abs(rate + bias) if rate > 0.0 else 0.0)
    assert iso["speed"]["t_s"] <= seen + 2.0 * st["roll_interval_s"], iso
    assert d["rolling_checks"] >= 2


@pytest.mark.parametrize("bias", [0.0, BIAS, -BIAS])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_healthy_radar_passes_its_rolling_checks(bias, seed):
    readings, t = _braking(0.0, bias, seed)
    sup, _ = _supervise(_observations(readings, t))
    d = sup.diagnostics()
    assert d["isolated"] == {} and d["fallback_s"] is None
    if bias != 0.0:  # the inertial track drifts away from the radar: checks run, and pass
        assert d["rolling_checks"] >= 1


def test_the_relief_lowers_one_axle_and_with_one_torque_both():
    readings, t = _braking(0.05)
    obs = _observations(readings, t)
    for inner, n_tq in ((Constant(), 2), (OneTorque(), 1)):
        sup, acts = _supervise(obs, inner=inner)
        torque = (acts[:, :n_tq] + 1.0) * 0.5 * 2000.0
        relieved = torque.min(axis=1) < 1000.0 - 1.0
        assert relieved.any()  # a check ran and cut the torque
        share = 1.0 - SV.default_settings()["roll_relief"]
        assert torque.min() == pytest.approx(share * 1000.0, rel=1e-3)
        if n_tq == 2:  # one axle at a time
            assert not np.any((torque < 1000.0 - 1.0).all(axis=1))
        assert list(sup.diagnostics()["isolated"]) == ["speed"]
