"""The slide-release fallback (agents/fallback.py): hand-made wheel-speed streams on
FallbackCore, the settings table, the policy spec, and the safety case it must stop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.fallback import (
    REASONS,
    SETTINGS,
    STATE,
    FallbackCore,
    FallbackPolicy,
    check_settings,
    fallback_torque,
)
from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES

WHEELS = [f"wheel_speed_{w}" for w in ("11", "12", "21", "22")]
DT = 0.1


def obs_row(wheels, torque, mass_t=60.0, slope=10.0, device=True, speed=0.0, decel=0.0):
    """One `sensors` observation in scaled units from physical values."""
    phys = {"speed": speed, "distance": 0.0, "distance_left": 40.0, "decel": decel,
            "slope": slope, "torque_1": torque[0], "torque_2": torque[1],
            "magnet_lowering": 1.0 if device else 0.0, "magnet_on_rail": 1.0 if device else 0.0,
            "time": 0.0, "device_available": 1.0 if device else 0.0, "mass": mass_t,
            **dict(zip(WHEELS, wheels))}
    return np.array([phys[k] / OBS_SCALE[k] for k in SENSOR_OBS_NAMES], dtype=np.float32)


def run_stream(axle_speeds, core=None, **obs_kw):
    """Feed `axle_speeds` (steps, 2: each axle's two wheels read the same) to a core, the torque
    feedback the command of the step before (an ideal drive); returns the commands (steps, 2)
    and the core."""
    core = core or FallbackCore(dt=DT)
    cmds, fb = [], (0.0, 0.0)
    for k, (u1, u2) in enumerate(axle_speeds):
        cmd, magnet = core.act(obs_row((u1, u1, u2, u2), fb, **obs_kw)[None], starts=[k == 0])
        assert magnet[0] == obs_kw.get("device", True)
        cmds.append(cmd[0].copy())
        fb = tuple(cmd[0])
    return np.array(cmds), core


def rolling(steps, v0=3.0, decel=0.3):
    return v0 - decel * DT * np.arange(steps)


def test_rolling_axles_get_their_torque_raised():
    u = rolling(40)
    cmds, core = run_stream(np.column_stack([u, u]))
    rise = np.diff(cmds, axis=0)
    assert np.all(rise[cmds[1:] < 2000.0] > 0.0)  # both axles probe upward to the torque range
    assert cmds[-1, 0] == 2000.0
    assert cmds[0, 0] == pytest.approx(fallback_torque(60.0, 10.0, True))
    assert core.releases(0)["slides"]["axle_1"] == {r: 0 for r in REASONS[1:]}


def test_a_sliding_axle_is_released_within_two_steps_and_its_partner_keeps_braking():
    u = rolling(30)
    slide = u.copy()
    slide[10:] = u[10] - 0.5 * np.arange(1, 21) * 0.8  # axle 2 decelerates 4 m/s^2 faster
    slide = np.maximum(slide, 0.0)
    cmds, core = run_stream(np.column_stack([u, slide]))
    onset = cmds[9, 1]
    released = np.flatnonzero(cmds[10:, 1] < 0.5 * onset)
    assert released.size and released[0] <= 1
    assert np.all(np.diff(cmds[8:20, 0]) > 0.0)  # the rolling axle still probes upward
    assert core.releases(0)["slides"]["axle_2"]["decel"] >= 1


def test_both_axles_sliding_together_are_released():
    u = rolling(25)
    slide = u.copy()
    slide[10:] = u[10] - 0.4 * np.arange(1, 16)
    cmds, _ = run_stream(np.column_stack([slide, slide]))
    assert np.all(cmds[11] < 0.5 * cmds[9])


def test_a_slow_slide_is_found_by_the_axle_pair():
    """Axle 2 falls behind by 0.06 m/s a step: a deceleration below the own-deceleration
    threshold, so only the axle pair catches it."""
    u = rolling(30)
    slow = u - 0.06 * np.clip(np.arange(30) - 9, 0, None)
    cmds, core = run_stream(np.column_stack([u, slow]))
    slides = core.releases(0)["slides"]["axle_2"]
    assert slides["decel"] == 0 and slides["pair"] >= 1
    first = 10 + np.flatnonzero(np.diff(cmds[9:, 1]) < 0)[0]
    assert first <= 16  # released within 6 steps of the slide's start
    assert core.releases(0)["slides"]["axle_1"]["pair"] == 0


def test_a_recovered_axle_is_reapplied_at_its_memory_and_a_stuck_slide_within_the_timer():
    u = rolling(40)
    back = u.copy()
    back[10:12] = u[10:12] - np.array([0.5, 1.0])  # a slide, then the wheels spin up again
    cmds, _ = run_stream(np.column_stack([u, back]))
    memory = SETTINGS["memory_share"][0] * cmds[9, 1]
    assert cmds[12, 1] == pytest.approx(memory, rel=1e-6)  # re-applied once back
    stuck = u.copy()
    stuck[10:] = u[10:] - 1.0  # a slide signal that never goes away
    cmds, _ = run_stream(np.column_stack([u, stuck]))
    limit = int(round(SETTINGS["release_max_s"][0] / DT))
    low = cmds[10:, 1] < 0.5 * cmds[9, 1]
    assert low[:limit].all() and not low[limit]  # released, then the brake comes back


def test_it_does_not_read_the_ground_speed_or_the_accelerometer():
    u = rolling(30)
    slide = u.copy()
    slide[12:] -= 0.3 * np.arange(1, 19)
    a, _ = run_stream(np.column_stack([u, slide]), speed=0.0, decel=0.0)
    b, _ = run_stream(np.column_stack([u, slide]), speed=4.0, decel=-2.0)
    np.testing.assert_array_equal(a, b)


def test_rows_are_independent_and_reset_restarts_a_row():
    u = rolling(15)
    slide = u.copy()
    slide[5:] -= 0.5 * np.arange(1, 11)
    core = FallbackCore(dt=DT)
    fb = np.zeros((2, 2))
    for k in range(15):
        obs = np.stack([obs_row((u[k],) * 4, fb[0]),
                        obs_row((u[k], u[k], slide[k], slide[k]), fb[1])])
        cmd, _ = core.act(obs, starts=[k == 0, k == 0])
        fb = cmd.copy()
    assert core.releases(0)["slides"]["axle_2"]["decel"] == 0
    assert core.releases(1)["slides"]["axle_2"]["decel"] >= 1
    assert core.state.dtype == STATE and "memory" in STATE.names
    core.reset([1])
    cmd, _ = core.act(np.stack([obs_row((u[0],) * 4, fb[0])] * 2))
    assert cmd[1, 0] == pytest.approx(fallback_torque(60.0, 10.0, True))
    assert core.releases(1)["slides"]["axle_2"]["decel"] == 0


def test_bad_input_is_refused_by_name():
    core = FallbackCore()
    obs = obs_row((3.0,) * 4, (0.0, 0.0))[None].copy()
    obs[0, SENSOR_OBS_NAMES.index("wheel_speed_21")] = np.nan
    with pytest.raises(ValueError, match="row 0"):
        core.act(obs)
    with pytest.raises(ValueError, match="shape"):
        core.act(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="probe_rate_nm_s"):
        check_settings({"probe_rate_nm_s": -1.0})
    with pytest.raises(ValueError, match="memory_share"):
        check_settings({"memory_share": 1.5})
    with pytest.raises(ValueError, match="unknown fallback setting 'nope'"):
        check_settings({"nope": 1.0})
    with pytest.raises(ValueError, match="dt"):
        FallbackCore(dt=0.0)


def test_every_setting_has_a_unit_a_default_and_a_source():
    for name, (default, unit, meaning, source) in SETTINGS.items():
        assert isinstance(default, float) and math.isfinite(default) and default >= 0, name
        assert unit and meaning and source.startswith("["), name


def test_the_spec_is_a_bare_sensors_policy():
    from agents.loading import baseline_observation, load_policy, parse_spec

    ps = parse_spec("fallback")
    assert (ps.kind, ps.observation, ps.privileged, ps.supervised) == ("fallback", "sensors",
                                                                      False, False)
    assert baseline_observation("fallback") == ("sensors", False)
    pol = load_policy("fallback")
    assert isinstance(pol, FallbackPolicy) and pol.batched and pol.name == "fallback"
    assert pol.env_kwargs == {"observation": "sensors", "per_axle": True}


def test_it_stops_safety_case_9_with_the_ground_speed_and_the_accelerometer_dead():
    """60 t, 35 per mille, a falling-friction rail of mu0 0.12, 3 m/s, the device; the radar and
    the accelerometer dead from 0 s (docs: safety case 9). The constant program locked the
    wheels in 84 % of its steps and overran."""
    import gymnasium as gym

    from train.evaluation import run_episode

    cfg = {"mass_t": 60.0, "slope_permille": 35.0, "speed_m_s": 3.0, "device_available": True,
           "rail": {"mu0": 0.12, "A": 0.3, "B": 1.0, "kA": 1.0, "kS": 0.4}}
    faults = [{"channel": "speed", "kind": "dead", "start_s": 0.0},
              {"channel": "decel", "kind": "dead", "start_s": 0.0}]
    env = gym.make("envs:MineTrainBraking-v2", scenario=cfg, observation="sensors",
                   per_axle=True, sensor_faults=faults)
    pol = FallbackPolicy()
    ep, _ = run_episode(pol, env, seed=1)
    assert ep.stopped and ep.end_reason == "stopped"
    assert ep.lock_time_share < 0.05
    slides = pol.releases(0)["slides"]
    assert sum(slides["axle_1"].values()) + sum(slides["axle_2"].values()) >= 2


def test_the_fallback_taking_over_from_a_wheel_pair_drifting_up_stops_the_train():
    """The paper's 58 t train on 35 per mille, dirty rail, 3 m/s: both wheel sensors of axle 1
    drift up at 0.3 m/s per s from 0 s (one cable, a common cause). Both are isolated and the
    fallback mode takes over; its wheel memory restarts on the repaired readings, so the
    drifted readings it tracked until then read as no slide, and it stops the train within
    40 m (tracking on from them it released both axles again and again and ran to 50 m)."""
    import gymnasium as gym

    from agents.loading import load_policy
    from train.evaluation import run_episode

    cfg = {"mass_t": 58.0, "slope_permille": 35.0, "rail": "dirty", "speed_m_s": 3.0,
           "device_available": True}
    faults = [{"channel": ["wheel_speed_11", "wheel_speed_12"], "kind": "drift",
               "start_s": 0.0, "rate": 0.3}]
    pol = load_policy("slip")
    env = gym.make("envs:MineTrainBraking-v2", scenario=cfg, sensor_faults=faults,
                   **pol.env_kwargs)
    ep, _ = run_episode(pol, env, seed=20261225)
    assert ep.diagnostics["fallback_s"] is not None
    assert set(ep.diagnostics["isolated"]) >= {"wheel_speed_11", "wheel_speed_12"}
    assert ep.stopped and ep.distance_m < 40.0
