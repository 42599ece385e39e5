"""The actuator-fault checks (agents/supervision/actuator.py): hand-made streams, then the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from agents.slip import SlipController
from agents.supervision import actuator as AM
from agents.supervision.actuator import ActuatorMonitor, coupled_step, drive_step, make_params
from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.registration import ENV_ID
from envs.rules import MAX_TORQUE_NM
from train.benchmark import development_cases

DT = 0.1
IDX = {n: i for i, n in enumerate(SENSOR_OBS_NAMES)}
#: the settings' limits the tests hold the checks to, s
LOST_NOTICE_S = AM.SETTINGS["decide_s"][0] + 0.2  # the decision window and two samples
MAGNET_NOTICE_S = 0.4


def stream(steps: int = 60, *, cars_t: float = 58.0, slope: float = 20.0, torque: float = 1000.0,
           lost_at: float | None = None, dead_sensor_at: float | None = None,
           magnet: str = "down", magnet_fails: bool = False, seed: int = 0,
           torque_noise: float = 8.0, accel_noise: float = 0.004, accel_bias: float = 0.02,
           wheel_noise: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """A hand-made braking run: observations (steps, n_obs, scaled) and the commands that led
    to them (steps, 3). Torque `torque` N m on both axles from the start; axle 1's drive
    trips at `lost_at` s, or its torque feedback reads 0 from `dead_sensor_at` s; the magnet
    commanded down from the start (`magnet` "down") and lowering in 0.8 s unless it fails.
    The plant is the drive model and the two-mass train of the monitor's datasheet, with the
    sensors' noise, the accelerometer's bias and the wheels' noise given."""
    rng = np.random.default_rng(seed)
    P = make_params()[0]
    obs = np.zeros((steps, len(SENSOR_OBS_NAMES)))
    cmds = np.zeros((steps, 3))
    T = np.zeros(2)
    d = dv = 0.0
    v, lam, on_prev, mean_prev = 3.0, 0.0, 0.0, 0.0
    for k in range(steps):
        t = k * DT
        if k > 0:
            T_old = T.copy()
            for i in range(2):
                achieved = 0.0 if (i == 0 and lost_at is not None and t - DT >= lost_at - 1e-9) \
                    else cmds[k - 1, i]
                T[i] = drive_step(T[i], achieved, P)[0]
            d, dv, mean = coupled_step(d, dv, T_old[0], T[0], T_old[1], T[1], cars_t, slope,
                                       on_prev, P)
            decel = 0.9 * mean + 0.1 * mean_prev
            mean_prev = mean
            v = max(v - mean * DT, 0.0)
            down = cmds[k - 1, 2] > 0.0 and not magnet_fails
            lam = min(lam + DT / 0.8, 1.0) if down else max(lam - DT / 0.5, 0.0)
        else:
            decel = 0.0
        on_rail = 1.0 if lam >= 1.0 - 1e-9 else 0.0
        on_prev = on_rail
        fb = T + torque_noise * rng.standard_normal(2)
        if dead_sensor_at is not None and t >= dead_sensor_at - 1e-9:
            fb[0] = 0.0
        phys = {"speed": v + 0.02 * rng.standard_normal(), "distance": 0.0,
                "distance_left": 40.0, "slope": slope,
                "decel": decel + accel_bias + accel_noise * rng.standard_normal(),
                "torque_1": max(fb[0], 0.0), "torque_2": max(fb[1], 0.0),
                "magnet_lowering": lam, "magnet_on_rail": on_rail, "time": t,
                "device_available": 1.0, "mass": cars_t}
        for w in ("11", "12", "21", "22"):
            phys[f"wheel_speed_{w}"] = v + wheel_noise * rng.standard_normal()
        for name, x in phys.items():
            obs[k, IDX[name]] = x / OBS_SCALE[name]
        cmds[k] = (torque, torque, 1.0 if magnet == "down" else 0.0)
    return obs, cmds


def feed(obs: np.ndarray, cmds: np.ndarray, mon: ActuatorMonitor | None = None
         ) -> tuple[ActuatorMonitor, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Feed a stream to a monitor of one row: its outputs per step."""
    mon = mon or ActuatorMonitor(dt=DT)
    mon.reset(1)
    out = []
    for k in range(obs.shape[0]):
        prev = cmds[k - 1:k] if k > 0 else np.zeros((1, 3))
        out.append(mon.update(obs[k:k + 1], prev, np.array([k == 0])))
    return mon, out


def test_a_lost_axle_is_noticed_and_the_healthy_axle_raised_and_the_magnet_lowered():
    obs, cmds = stream(lost_at=1.0)
    mon, out = feed(obs, cmds)
    note = mon.diagnostics(0)["actuators"]
    assert list(note) == ["axle_1"] and note["axle_1"]["kind"] == "lost"
    assert 1.0 < note["axle_1"]["t_s"] <= 1.0 + LOST_NOTICE_S
    assert not mon.torque_sensor_faults().any()
    factors, lower, noticed = out[-1]
    assert noticed[0].tolist() == [True, False, False]
    assert factors[0, 0] == 1.0 and factors[0, 1] > 1.3  # the healthy axle brakes harder
    assert lower[0]
    # before the notice: nothing changed
    k = int(round(note["axle_1"]["t_s"] / DT))
    assert all(o[0][0, 1] == 1.0 and not o[1][0] for o in out[:k])


def test_a_dead_torque_sensor_is_no_actuator_fault():
    obs, cmds = stream(dead_sensor_at=1.0)
    mon, out = feed(obs, cmds)
    assert mon.diagnostics(0)["actuators"] == {}
    assert mon.torque_sensor_faults()[0].tolist() == [True, False]
    t = mon.diagnostics(0)["torque_sensors"]["torque_1"]["t_s"]
    assert 1.0 < t <= 1.0 + LOST_NOTICE_S
    assert np.all(out[-1][0] == 1.0) and not out[-1][1][0]
    # the controller reads the modelled torque for the dead feedback, the other one as it is
    view = mon.controller_view(obs[-1:])
    assert view[0, IDX["torque_1"]] * OBS_SCALE["torque_1"] == pytest.approx(1000.0, abs=5.0)
    assert view[0, IDX["torque_2"]] == pytest.approx(obs[-1, IDX["torque_2"]], abs=1e-6)


def test_a_lost_axle_is_not_masked_in_the_controller_view():
    obs, cmds = stream(lost_at=1.0)
    mon, _ = feed(obs, cmds)
    view = mon.controller_view(obs[-1:])
    assert view[0, IDX["torque_1"]] * OBS_SCALE["torque_1"] < 50.0  # the feedback: no torque


def test_a_magnet_that_fails_to_lower_is_noticed_and_the_torque_kept_within_the_rail():
    obs, cmds = stream(magnet_fails=True, steps=30)
    mon, out = feed(obs, cmds)
    note = mon.diagnostics(0)["actuators"]
    assert list(note) == ["magnet"] and note["magnet"]["kind"] == "fails_to_lower"
    assert note["magnet"]["t_s"] <= MAGNET_NOTICE_S
    factor = AM.SETTINGS["no_magnet_factor"][0]
    assert factor == pytest.approx(25000.0 / 29000.0, abs=1e-4)
    assert out[-1][0][0].tolist() == pytest.approx([factor, factor])


def test_a_magnet_that_lowers_is_no_fault_and_one_never_commanded_is_not_checked():
    for magnet, fails in (("down", False), ("up", True)):
        obs, cmds = stream(magnet=magnet, magnet_fails=fails, steps=30)
        mon, out = feed(obs, cmds)
        assert mon.diagnostics(0)["actuators"] == {}
        assert np.all(out[-1][0] == 1.0)


@pytest.mark.parametrize("seed", range(4))
def test_no_notice_on_a_healthy_stream_at_the_sensors_typical_noise(seed):
    obs, cmds = stream(steps=80, seed=seed, torque_noise=20.0, accel_noise=0.02,
                       accel_bias=0.05 * (-1) ** seed, wheel_noise=0.05,
                       cars_t=(20.0, 58.0, 150.0, 250.0)[seed])
    mon, out = feed(obs, cmds)
    d = mon.diagnostics(0)
    assert d == {"actuators": {}, "torque_sensors": {}}
    assert all(np.all(o[0] == 1.0) and not o[1][0] for o in out)


def test_bad_input_is_refused_with_a_clear_error():
    mon = ActuatorMonitor()
    mon.reset(2)
    obs = np.zeros((2, len(SENSOR_OBS_NAMES)))
    with pytest.raises(ValueError, match="obs must have shape"):
        mon.update(obs[:1], np.zeros((2, 3)), np.ones(2, bool))
    with pytest.raises(ValueError, match="commanded must have shape"):
        mon.update(obs, np.zeros((2, 2)), np.ones(2, bool))
    bad = obs.copy()
    bad[1, 3] = np.nan
    with pytest.raises(ValueError, match=r"obs holds a non-finite value nan at \(1, 3\)"):
        mon.update(bad, np.zeros((2, 3)), np.ones(2, bool))
    with pytest.raises(ValueError, match="unknown actuator-monitor setting 'torqe_nm'"):
        ActuatorMonitor({"torqe_nm": 80.0})
    with pytest.raises(ValueError, match="'decide_s' must be a number >= 0, got -1"):
        ActuatorMonitor({"decide_s": -1})
    with pytest.raises(ValueError, match="actuator_z"):
        ActuatorMonitor({"actuator_z": 0.8})
    with pytest.raises(ValueError, match="rows must be an int >= 0"):
        mon.reset(-1)


def test_the_layouts_are_named_records():
    assert set(AM.SETTINGS) <= set(AM.PARAMS_DTYPE.names)
    assert {"verdict", "notice_t", "kind", "mag_fault", "offset"} <= set(AM.STATE_DTYPE.names)
    p = make_params({"decide_s": 2.0}, dt=0.05)[0]
    assert p["decide_s"] == 2.0 and p["dt"] == 0.05 and p["wheel_radius_m"] == 0.26


# ---------------------------------------------------------------------------
# on the env
# ---------------------------------------------------------------------------
def run_env(config: dict, env_kwargs: dict, seed: int, controller: str
            ) -> tuple[ActuatorMonitor, dict]:
    """One episode on the env: the monitor fed the `sensors` observations and the commands
    the env got. `controller`: "const" (1000 N m per wheel, the magnet down; the monitor
    only watches) or "slip" (the slip controller reading the monitor's controller view, its
    commands corrected by the monitor)."""
    env = gym.make(ENV_ID, scenario=config, observation="sensors", per_axle=True, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    mon = ActuatorMonitor(dt=DT)
    mon.reset(1)
    pol = None
    if controller == "slip":
        pol = SlipController(action_dim=3)
        pol.bind(env.unwrapped)
    cmd, start = np.zeros((1, 3)), True
    for _ in range(600):
        f, lower, _ = mon.update(obs[None].astype(np.float64), cmd, np.array([start]))
        if pol is None:
            tq, mag = np.array([1000.0, 1000.0]), 1.0
        else:
            act, _ = pol.predict(mon.controller_view(obs[None]), episode_start=np.array([start]))
            act = np.asarray(act, dtype=np.float64).reshape(-1)
            tq = np.minimum((np.clip(act[:2], -1, 1) + 1) * 0.5 * MAX_TORQUE_NM * f[0],
                            MAX_TORQUE_NM)
            mag = 1.0 if (act[2] > 0.0 or lower[0]) else 0.0
        start = False
        cmd = np.array([[tq[0], tq[1], mag]])
        a = np.array([2 * tq[0] / MAX_TORQUE_NM - 1, 2 * tq[1] / MAX_TORQUE_NM - 1,
                      1.0 if mag > 0 else -1.0], np.float32)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    mon.update(obs[None].astype(np.float64), cmd, np.array([False]))
    return mon, info


def test_on_the_env_a_lost_axle_is_noticed_under_a_constant_torque():
    config = {"mass_t": 58.0, "slope_permille": 20.0, "rail": "dry", "speed_m_s": 3.0,
              "device_available": True}
    mon, info = run_env(config, {"actuator_faults": [
        {"target": "axle_1", "kind": "lost", "start_s": 1.0}]}, seed=0, controller="const")
    note = mon.first_notice(0)
    assert note is not None and note["target"] == "axle_1" and note["kind"] == "lost"
    assert 1.0 < note["t_s"] <= 1.0 + LOST_NOTICE_S
    assert info["actuator_faults"][0]["target"] == "axle_1"  # the env's ground truth
    mon, _ = run_env(config, {}, seed=0, controller="const")
    assert mon.first_notice(0) is None


def test_on_the_env_no_notice_on_fault_free_development_cases():
    cases = development_cases(4, ["random", "adhesion", "patch", "sensors", "stress"])
    assert len(cases) == 20 and not any(c.faults for c in cases)
    noticed = []
    for case in cases:
        mon, _ = run_env(case.config, case.env_kwargs, case.seed, "slip")
        d = mon.diagnostics(0)
        if d["actuators"] or d["torque_sensors"]:
            noticed.append((case.id, d))
    assert noticed == []
