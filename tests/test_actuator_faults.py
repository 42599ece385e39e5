"""Actuator faults on the plant (envs/physics/actuators.py and the env's `actuator_faults`)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.physics.actuators import (
    A_TARGET,
    ACTUATOR_FAULT_KINDS,
    ASTRIDE,
    MAX_ACTUATOR_FAULTS,
    actuator_fault_table,
    apply_actuator_faults,
    make_actuator_fault,
    pack_actuator_faults,
)
from envs.physics.measure import MI
from envs.registration import ENV_ID

REPO = Path(__file__).resolve().parents[1]
ACTION = np.array([-0.2, -0.2, 1.0], np.float32)  # 800 N m per wheel, magnet down
TQ = MI["torque_1"]


def _run(faults=None, seed: int = 0, steps: int = 600, action=None, **kw) -> tuple:
    """The true measurements, observations and infos of one open-loop episode on slope-20."""
    env = gym.make(ENV_ID, scenario="slope-20", per_axle=True, actuator_faults=faults, **kw)
    obs, info = env.reset(seed=seed)
    meas, obss, infos = [env.unwrapped.sim.measurements.copy()], [obs], [info]
    for i in range(steps):
        obs, _, term, trunc, info = env.step(ACTION if action is None else action(i))
        meas.append(env.unwrapped.sim.measurements.copy())
        obss.append(obs)
        infos.append(info)
        if term or trunc:
            break
    return np.array(meas), np.array(obss), infos


@pytest.fixture(scope="module")
def healthy() -> tuple:
    return _run()


def test_a_lost_axle_gives_no_torque_on_it_and_a_longer_stop(healthy):
    meas, _, infos = _run([{"target": "axle_1", "kind": "lost", "start_s": 0.0}])
    assert np.all(meas[:, TQ] == 0.0)
    assert meas[10:, TQ + 1].min() > 500.0  # axle 2 brakes as commanded
    h_stop, f_stop = healthy[2][-1]["stop_distance_m"], infos[-1]["stop_distance_m"]
    assert h_stop is not None and f_stop is not None and f_stop > h_stop + 3.0


def test_the_torque_feedback_reads_the_torque_the_wheels_get():
    _, obs, _ = _run([{"target": "axle_2", "kind": "lost", "start_s": 1.0}], steps=30,
                     observation="sensors")
    i1, i2 = SENSOR_OBS_NAMES.index("torque_1"), SENSOR_OBS_NAMES.index("torque_2")
    fb1, fb2 = obs[:, i1] * OBS_SCALE["torque_1"], obs[:, i2] * OBS_SCALE["torque_2"]
    assert fb2[8] > 400.0 and np.all(np.abs(fb2[15:]) < 50.0)  # noise 8 N m
    assert np.all(fb1[15:] > 600.0)


def test_a_reduced_axle_gets_its_share(healthy):
    meas, _, infos = _run([{"target": "axle_1", "kind": "reduced", "share": 0.5}])
    assert meas[30, TQ] == pytest.approx(0.5 * meas[30, TQ + 1], rel=1e-3)
    assert infos[-1]["stop_distance_m"] > healthy[2][-1]["stop_distance_m"]


def test_a_held_axle_keeps_the_command_in_effect_before_the_start():
    def action(i: int) -> np.ndarray:  # 800 N m, 1600 N m from 1 s on
        return ACTION if i < 10 else np.array([0.6, 0.6, 1.0], np.float32)

    meas, _, _ = _run([{"target": "axle_1", "kind": "held", "start_s": 1.0}], steps=40,
                      action=action)
    assert meas[40, TQ] == pytest.approx(800.0, abs=1.0)
    assert meas[40, TQ + 1] == pytest.approx(1600.0, abs=1.0)


def test_a_slowed_axle_rises_at_its_rate(healthy):
    meas, _, _ = _run([{"target": "axle_2", "kind": "slowed", "rate_nm_s": 100.0}], steps=40)
    t = np.arange(len(meas)) * 0.1
    assert np.all(meas[1:30, TQ + 1] <= 100.0 * t[1:30] + 1e-6)
    assert meas[20, TQ + 1] > 150.0  # it does rise
    assert np.array_equal(meas[:41, TQ], healthy[0][:41, TQ])  # the other axle is untouched


def test_a_magnet_that_fails_to_lower_stays_up(healthy):
    meas, _, infos = _run([{"target": "magnet", "kind": "fails_to_lower"}])
    low = meas[:, MI["lowering_11"]:MI["lowering_11"] + 4]
    assert np.all(low == 0.0) and np.all(meas[:, MI["on_rail_11"]:MI["on_rail_11"] + 4] == 0.0)
    assert healthy[0][10, MI["lowering_11"]] == 1.0
    assert infos[-1]["distance_m"] > healthy[2][-1]["stop_distance_m"]


def test_a_magnet_lowers_late_by_its_delay(healthy):
    meas, _, _ = _run([{"target": "magnet", "kind": "lowers_late", "delay_s": 1.0}], steps=40)
    low, ref = meas[:, MI["lowering_11"]], healthy[0][:, MI["lowering_11"]]
    assert np.all(low[:11] == 0.0) and low[11] > 0.0  # commanded at 0 s, acts at 1 s
    assert low[11:30] == pytest.approx(ref[1:20])


def test_a_magnet_drops_off_at_its_start(healthy):
    meas, _, _ = _run([{"target": "magnet", "kind": "drops_off", "start_s": 2.0}], steps=40)
    low = meas[:, MI["lowering_11"]]
    assert np.all(low[10:21] == 1.0) and low[22] < 1.0 and low[35] == 0.0


def test_the_info_reports_the_faults_that_have_begun():
    faults = [{"target": "axle_1", "kind": "reduced", "share": 0.3, "start_s": 1.0},
              {"target": "magnet", "kind": "lowers_late", "start_s": 2.0}]
    _, _, infos = _run(faults, steps=30)
    t = np.array([i["time_s"] for i in infos])
    for i, ti in zip(infos, t):
        want = [make_actuator_fault(f).as_dict() for f in faults if ti >= f["start_s"] - 1e-9]
        assert i["actuator_faults"] == want
    assert infos[-1]["actuator_faults"][1] == {"target": "magnet", "kind": "lowers_late",
                                               "start_s": 2.0, "delay_s": 1.0}


def test_a_sensor_and_an_actuator_fault_at_once():
    both, obs, infos = _run([{"target": "axle_1", "kind": "lost", "start_s": 1.0}], steps=30,
                            observation="sensors",
                            sensor_faults=[{"channel": "speed", "kind": "dead", "start_s": 2.0}])
    assert np.all(both[20:, TQ] < 1.0)  # released at 1 s, the lag of 0.1 s
    assert np.all(obs[21:, SENSOR_OBS_NAMES.index("speed")] == 0.0)
    assert len(infos[-1]["sensor_faults"]) == 1 and len(infos[-1]["actuator_faults"]) == 1


def test_the_same_seed_gives_the_same_trajectory():
    spec = {"probability": 1.0, "kinds": ["lost", "reduced", "lowers_late", "drift"],
            "levels": "typical"}
    a = _run(seed=4, steps=50, observation="sensors", fault_randomization=spec)
    b = _run(seed=4, steps=50, observation="sensors", fault_randomization=spec)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert a[2][-1]["actuator_faults"] == b[2][-1]["actuator_faults"]


def test_random_draws_give_actuator_faults_on_the_plant():
    env = gym.make(ENV_ID, observation="sensors", per_axle=True,
                   fault_randomization={"kinds": list(ACTUATOR_FAULT_KINDS),
                                        "start_s": (0.0, 0.0), "levels": "typical"})
    seen = set()
    for seed in range(30):
        _, info = env.reset(seed=seed)
        assert info["sensor_faults"] == [] and len(info["actuator_faults"]) == 1
        f = info["actuator_faults"][0]
        seen.add((f["target"], f["kind"]))
        for name, p in ACTUATOR_FAULT_KINDS[f["kind"]].params.items():
            assert p.typical[0] <= f[name] <= p.typical[1]
    assert len({k for _, k in seen}) >= 6 and {t for t, _ in seen} == {"axle_1", "axle_2",
                                                                        "magnet"}


def test_a_reset_option_sets_the_episodes_faults():
    env = gym.make(ENV_ID, scenario="slope-20", per_axle=True)
    fault = {"target": "axle_2", "kind": "lost"}
    env.reset(seed=0, options={"actuator_faults": [fault]})
    for _ in range(5):
        *_, info = env.step(ACTION)
    assert env.unwrapped.sim.measurements[TQ + 1] == 0.0
    assert info["actuator_faults"] == [{**fault, "start_s": 0.0}]
    env.reset(seed=0)  # the env's own (none) again
    for _ in range(5):
        env.step(ACTION)
    assert env.unwrapped.sim.measurements[TQ + 1] > 100.0


def test_the_compiled_function_on_hand_made_commands():
    """The entry point a fault-aware oracle calls: one call per control step, in order."""
    AF = np.zeros((MAX_ACTUATOR_FAULTS, ASTRIDE))
    pack_actuator_faults([make_actuator_fault({"target": "axle_1", "kind": "slowed",
                                               "rate_nm_s": 200.0, "start_s": 0.2}),
                          make_actuator_fault({"target": "magnet", "kind": "fails_to_lower",
                                               "start_s": 0.15})], AF)
    assert AF[2:, A_TARGET].tolist() == [-1.0, -1.0]
    M, mg = np.zeros(2), np.zeros(4)
    out = []
    for i in range(6):
        t = 0.1 * i
        mag = np.array([1.0, 0.0, 0.0, 0.0]) if i < 1 else (
            np.array([1.0, 1.0, 0.0, 0.0]) if i < 2 else np.array([1.0, 1.0, 1.0, 0.0]))
        cmd = np.array([1000.0, 1000.0]) if i < 2 else np.array([0.0, 0.0])
        apply_actuator_faults(t, 0.1, cmd, mag, AF, M, mg)
        out.append((M.copy(), mg.copy()))
    # before 0.2 s the command passes; then it falls 20 N m per step from the last 1000
    assert [o[0][0] for o in out] == pytest.approx([1000.0, 1000.0, 980.0, 960.0, 940.0, 920.0])
    assert [o[0][1] for o in out] == [1000.0, 1000.0, 0.0, 0.0, 0.0, 0.0]
    # sections 11 (at 0 s) and 12 (at 0.1 s) were commanded down before the start and stay;
    # section 21, commanded at 0.2 s, does not lower
    assert out[5][1].tolist() == [1.0, 1.0, 0.0, 0.0]
    AF2 = np.zeros((MAX_ACTUATOR_FAULTS, ASTRIDE))
    pack_actuator_faults([make_actuator_fault({"target": "axle_1", "kind": "slowed",
                                               "rate_nm_s": 200.0, "start_s": 0.0}),
                          make_actuator_fault({"target": "magnet", "kind": "fails_to_lower",
                                               "start_s": 0.15})], AF2)
    seq = []
    for i in range(4):
        apply_actuator_faults(0.1 * i, 0.1, np.array([1000.0, 1000.0]), np.ones(4), AF2, M, mg)
        seq.append(M[0])
        assert M[1] == 1000.0
    assert seq == pytest.approx([20.0, 40.0, 60.0, 80.0])
    assert mg.tolist() == [1.0, 1.0, 1.0, 1.0]  # down since 0 s, before the start


@pytest.mark.parametrize("fault, match", [
    ({"target": "axle_3", "kind": "lost"}, "axle_3"),
    ({"target": "axle_1", "kind": "melted"}, "melted"),
    ({"target": "magnet", "kind": "lost"}, "magnet"),
    ({"target": "axle_1", "kind": "fails_to_lower"}, "axle_1"),
    ({"target": "axle_1", "kind": "reduced", "share": 1.5}, "share.*1.5"),
    ({"target": "axle_1", "kind": "slowed", "rate_nm_s": 0.0}, "rate_nm_s.*0.0"),
    ({"target": "magnet", "kind": "lowers_late", "delay_s": -1.0}, "delay_s.*-1.0"),
    ({"target": "magnet", "kind": "lowers_late", "delay_s": float("nan")}, "delay_s.*nan"),
    ({"target": "axle_1", "kind": "lost", "start_s": -0.5}, "start_s.*-0.5"),
    ({"target": "axle_1", "kind": "lost", "share": 0.5}, "share"),
])
def test_bad_actuator_faults_are_refused_by_name(fault, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, actuator_faults=[fault])


def test_bad_actuator_fault_lists_are_refused():
    with pytest.raises(TypeError, match="actuator_faults"):
        gym.make(ENV_ID, actuator_faults={"target": "axle_1", "kind": "lost"})
    with pytest.raises(ValueError, match="at most 4"):
        gym.make(ENV_ID, actuator_faults=[{"target": "axle_1", "kind": "lost"}] * 5)
    with pytest.raises(ValueError, match="axle_9"):
        gym.make(ENV_ID).reset(seed=0, options={"actuator_faults": [{"target": "axle_9",
                                                                       "kind": "lost"}]})


def test_every_kind_is_documented_with_in_range_defaults():
    assert actuator_fault_table() in (REPO / "docs" / "parameters.md").read_text()
    for name, k in ACTUATOR_FAULT_KINDS.items():
        assert k.acts_on in ("axle", "magnet") and k.effect, name
        for p in k.params.values():
            assert p.valid[0] <= p.typical[0] <= p.default <= p.typical[1] <= p.valid[1]
            assert p.unit and p.meaning
