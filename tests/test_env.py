"""MineTrainBraking-v2, the single env: Gymnasium/SB3 conventions, physics, reward, errors."""

from __future__ import annotations

import functools
import json
import math
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the env)
from envs.mine_train_env import (
    DEFAULT_RANDOMIZATION, DEFAULT_REWARD_WEIGHTS, OBS_NAMES, OBS_SCALE, REWARD_KEYS,
    SENSOR_OBS_NAMES, MineTrainBrakingEnv, action_to_torque, obs_index, torque_to_action,
)
from envs.physics.estimates import estimate_stop_distance
from envs.physics.measure import MI
from envs.registration import ENV_ID
from envs.scenarios import scenario_names
from envs.simulate import simulate


def run_fixed(env: gym.Env, torque_nm: float, magnet: bool, seed: int = 0, **reset_kw):
    """One episode of a fixed program; returns (return, total cost, last info, steps, term)."""
    env.reset(seed=seed, **reset_kw)
    a = np.array([torque_to_action(torque_nm), 1.0 if magnet else -1.0], np.float32)
    ret, cost, n = 0.0, 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(a)
        ret += r
        cost += info["cost"]
        n += 1
        if term or trunc:
            return ret, cost, info, n, term


def episode_trace(env: gym.Env, seed: int, n_steps: int = 80) -> list:
    """Observations, rewards and key infos of random-action steps (with resets)."""
    rng = np.random.default_rng(seed)
    out = []
    obs, info = env.reset(seed=seed)
    out.append((obs.tolist(), info["scenario"]))
    for _ in range(n_steps):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append((obs.tolist(), r, term, trunc, info["distance_m"], info["cost"]))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs.tolist(), info["scenario"]))
    return out


# -- registration, spaces, contract -------------------------------------------------------
def test_registered_with_time_limit_and_vector_entry_point():
    spec = gym.spec(ENV_ID)
    assert spec.max_episode_steps == 600
    assert spec.entry_point == "envs.mine_train_env:MineTrainBrakingEnv"
    assert spec.vector_entry_point == "envs.vector_env:MineTrainBrakingVectorEnv"
    env = gym.make(ENV_ID)
    assert isinstance(env.unwrapped, MineTrainBrakingEnv)
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert env.observation_space.dtype == np.float32
    assert env.observation_space.shape == (len(OBS_NAMES),)


def test_the_earlier_version_is_refused_with_gymnasiums_deprecation():
    assert ENV_ID == "MineTrainBraking-v2"
    with pytest.raises(gym.error.DeprecatedEnv, match="v1.*deprecated.*MineTrainBraking-v2"):
        gym.make("MineTrainBraking-v1")
    with pytest.raises(gym.error.DeprecatedEnv, match="MineTrainBraking-v2"):
        gym.make("envs:MineTrainBraking-v1")


def test_contract_observation_names_scales_and_action_helpers():
    for name in ["speed", "distance", "distance_left", "decel", "slope", "slip_11", "slip_12",
                 "slip_21", "slip_22", "load_11", "load_12", "load_21", "load_22", "torque_1",
                 "torque_2", "magnet_lowering", "magnet_on_rail", "time", "device_available"]:
        assert name in OBS_NAMES
        assert OBS_NAMES[obs_index(name)] == name
        assert OBS_SCALE[name] > 0
    assert not any(n.startswith(("slip_", "load_", "force_")) or n == "adhesion"
                   for n in SENSOR_OBS_NAMES)
    assert obs_index("wheel_speed_21", "sensors") == SENSOR_OBS_NAMES.index("wheel_speed_21")
    with pytest.raises(ValueError, match="wheel_speed_11"):
        obs_index("wheel_speed_11")
    for tq in (0.0, 500.0, 1147.0, 2000.0):
        assert action_to_torque(torque_to_action(tq)) == pytest.approx(tq)
    assert action_to_torque(-1.0) == 0.0 and action_to_torque(1.0) == 2000.0
    assert action_to_torque(3.0) == 2000.0  # clipped like the Box
    assert torque_to_action(1000.0, max_torque_nm=1000.0) == 1.0
    with pytest.raises(ValueError):
        torque_to_action(2500.0)
    with pytest.raises(ValueError):
        action_to_torque(float("nan"))


@pytest.mark.parametrize("scenario", [None, *scenario_names()])
def test_env_checkers_pass_without_warnings(scenario):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(gym.make(ENV_ID, scenario=scenario).unwrapped)
        sb3_check(MineTrainBrakingEnv(scenario=scenario))


@pytest.mark.parametrize("kwargs", [
    {"observation": "sensors"},
    {"action_type": "discrete"},
    {"action_type": "discrete", "per_axle": True, "per_section": True, "torque_levels": 5},
    {"per_axle": True, "per_section": True, "dt": 0.05},
    {"render_mode": "rgb_array"},
])
def test_env_checkers_pass_for_variants(kwargs):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(gym.make(ENV_ID, **kwargs).unwrapped)
        sb3_check(MineTrainBrakingEnv(**kwargs))


def test_action_layouts():
    assert MineTrainBrakingEnv(per_axle=True).action_space.shape == (3,)
    assert MineTrainBrakingEnv(per_section=True).action_space.shape == (5,)
    assert MineTrainBrakingEnv(per_axle=True, per_section=True).action_space.shape == (6,)
    d = MineTrainBrakingEnv(action_type="discrete", per_axle=True, torque_levels=7)
    assert d.action_space == gym.spaces.MultiDiscrete([7, 7, 2])


# -- physics through the env ----------------------------------------------------------------
def test_fixed_program_matches_simulate_paper_stage2():
    env = gym.make(ENV_ID, scenario="paper-stage2")
    ret, cost, info, n, term = run_fixed(env, 1147.0, True)
    ref = simulate("paper-stage2").summary()
    assert term and info["stopped"] and info["success"] and cost == 0.0
    assert info["stop_distance_m"] == pytest.approx(ref["stop_distance_m"], abs=1e-6)
    assert info["time_s"] == pytest.approx(ref["stop_time_s"], abs=1e-6)
    assert info["feasible_estimate"] is True


def test_never_braking_overshoots_and_fixed_torque_stops_with_higher_return():
    env = gym.make(ENV_ID, scenario="slope-10")
    r0, c0, i0, _, t0 = run_fixed(env, 0.0, False)
    assert t0 and i0["end_reason"] in ("overshoot", "runaway") and not i0["success"]
    assert i0["distance_m"] > 40.0 and r0 < 0
    r1, c1, i1, _, t1 = run_fixed(env, 1000.0, False)
    assert t1 and i1["stopped"] and i1["stop_distance_m"] < 40.0 and i1["success"]
    assert c1 == 0.0 and not i1["wheel_lock"]
    assert r1 > r0 + 100
    # a locking torque: cost every locked step, the lock penalty, and a lower return
    r2, c2, i2, _, _ = run_fixed(env, 2000.0, False)
    assert i2["wheel_lock"] and c2 > 5 and i2["max_slip"] > 0.5 and i2["lock_time_s"] > 0.5
    assert r2 < r1 - 50
    # the magnet shortens the stop on the paper's slope where torque alone fails
    env35 = gym.make(ENV_ID, scenario="slope-35")
    r3, _, i3, _, _ = run_fixed(env35, 1100.0, False)
    r4, _, i4, _, _ = run_fixed(env35, 1147.0, True)
    assert not i3["success"] and i4["success"] and r4 > r3


def test_reward_components_sum_and_weights():
    env = gym.make(ENV_ID, scenario="paper-stage2")
    env.reset(seed=0)
    a = np.array([torque_to_action(1147.0), 1.0], np.float32)
    total = {k: 0.0 for k in REWARD_KEYS}
    while True:
        _, r, term, trunc, info = env.step(a)
        comps = info["reward_components"]
        assert set(comps) == set(REWARD_KEYS)
        assert r == pytest.approx(sum(comps.values()), abs=1e-12)
        for k in REWARD_KEYS:
            total[k] += comps[k]
        if term or trunc:
            break
    d = info["stop_distance_m"]
    assert total["stop_bonus"] == DEFAULT_REWARD_WEIGHTS["stop_bonus"]
    assert total["stop_margin"] == pytest.approx(20.0 * (40.0 - d) / 40.0)
    assert total["magnet"] < 0 and total["torque_rate"] < 0 and total["lock"] == 0.0
    w = {k: 0.0 for k in REWARD_KEYS} | {"stop_bonus": 7.0}
    env2 = gym.make(ENV_ID, scenario="paper-stage2", reward_weights=w)
    ret, _, _, _, _ = run_fixed(env2, 1147.0, True)
    assert ret == 7.0


def test_truncation_by_time_limit():
    env = gym.make(ENV_ID, scenario="slope-10", max_episode_steps=15)
    _, _, info, n, term = run_fixed(env, 1000.0, False)
    assert n == 15 and not term and not info["stopped"]


def test_dt_option_sub_steps_the_physics():
    env = gym.make(ENV_ID, scenario="slope-10", dt=0.25)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["time_s"] == pytest.approx(0.25)
    _, _, i_fast, n_fast, _ = run_fixed(gym.make(ENV_ID, scenario="slope-10"), 1000.0, False)
    _, _, i_slow, n_slow, _ = run_fixed(env, 1000.0, False)
    assert i_slow["stop_distance_m"] == pytest.approx(i_fast["stop_distance_m"], rel=1e-3)
    assert n_slow < n_fast / 2


def test_observation_is_scaled_physics_and_sim_exposes_truth():
    env = gym.make(ENV_ID, scenario="paper-stage2")
    env.reset(seed=0)
    for _ in range(30):
        obs, _, _, _, info = env.step(np.array([0.2, 1.0], np.float32))
    sim = env.unwrapped.sim
    m = sim.measurements
    assert obs[obs_index("speed")] == pytest.approx(m[MI["v"]] / OBS_SCALE["speed"], rel=1e-6)
    assert obs[obs_index("distance")] * 40.0 == pytest.approx(info["distance_m"], rel=1e-6)
    assert obs[obs_index("distance_left")] == pytest.approx(1.0 - obs[obs_index("distance")],
                                                            abs=1e-6)
    assert obs[obs_index("time")] * 60.0 == pytest.approx(3.0, abs=1e-9)
    assert obs[obs_index("magnet_on_rail")] == 1.0 and obs[obs_index("magnet_lowering")] == 1.0
    assert obs[obs_index("load_11")] * 25000 > 28000  # 25 kN + the magnet's extra load
    assert obs[obs_index("torque_1")] * 2000 == pytest.approx(m[MI["torque_1"]], rel=1e-6)
    assert obs[obs_index("decel")] > 0
    assert sim.scenario.name == "paper-stage2" and sim.params.track.slope_permille == 35.0
    assert sim.p.shape[0] > 50


def test_sensors_mode_noise_and_wheel_speeds():
    from envs.sensors import IDEAL

    clean = gym.make(ENV_ID, scenario="slope-10", observation="sensors", sensors=IDEAL)
    clean.reset(seed=0)
    obs, *_ = clean.step(np.array([0.0, -1.0], np.float32))
    omega_r = clean.unwrapped.sim.measurements[MI["wheel_speed_11"]]
    assert obs[obs_index("wheel_speed_11", "sensors")] * 5.0 == pytest.approx(omega_r, rel=1e-6)
    noisy = gym.make(ENV_ID, scenario="slope-10", observation="sensors")
    o1, _ = noisy.reset(seed=1)
    o2, _ = noisy.reset(seed=2)
    o3, _ = noisy.reset(seed=1)
    i_speed = obs_index("speed", "sensors")
    assert o1[i_speed] != o2[i_speed] and np.array_equal(o1, o3)
    assert abs(o1[i_speed] - 0.6) < 0.2  # 3 m/s / 5 plus noise of std 0.02
    i_slope = obs_index("slope", "sensors")
    # the route map's slope: 10 per mille with one error of at most 1 per mille per episode
    assert o1[i_slope] != o2[i_slope] and o1[i_slope] == o3[i_slope]
    assert abs(o1[i_slope] * 50.0 - 10.0) <= 1.0 + 1e-4 and abs(o2[i_slope] * 50.0 - 10.0) <= 1.0001


def test_finite_out_of_box_actions_are_clipped():
    env = gym.make(ENV_ID, scenario="slope-10")
    env.reset(seed=0)
    a, *_ = env.step(np.array([1.0, 1.0], np.float32))
    env.reset(seed=0)
    b, *_ = env.step(np.array([7.5, 3.0], np.float32))
    assert np.array_equal(a, b)


# -- scenarios, randomization, options ----------------------------------------------------
def test_randomized_default_uses_np_random_only():
    env = gym.make(ENV_ID)
    np.random.seed(0)
    _, i1 = env.reset(seed=11)
    np.random.seed(1)
    _, i2 = env.reset(seed=11)
    assert i1["scenario"] == i2["scenario"] and i1["scenario"]["name"] == "random"
    seen = [env.reset(seed=s)[1]["scenario"] for s in range(30)]
    for key, rng in DEFAULT_RANDOMIZATION.items():
        vals = [sc[key] for sc in seen]
        if isinstance(rng, tuple):
            assert all(rng[0] <= v <= rng[1] for v in vals) and len(set(vals)) == 30
        else:
            assert set(vals) <= set(rng) and len(set(vals)) > 1
    feas = [env.reset(seed=s)[1]["feasible_estimate"] for s in range(60)]
    assert True in feas and False in feas


def test_reset_options_override_the_episode():
    env = gym.make(ENV_ID)
    _, info = env.reset(seed=0, options={"slope_permille": 20.0, "rail": "wet"})
    assert info["scenario"]["slope_permille"] == 20.0 and info["scenario"]["rail"] == "wet"
    _, info = env.reset(seed=0, options={"scenario": "paper-stage2"})
    assert info["scenario"]["name"] == "paper-stage2" and info["scenario"]["mass_t"] == 58.0
    fixed = gym.make(ENV_ID, scenario="slope-5")
    _, info = fixed.reset(seed=0, options={"device_available": False})
    assert info["scenario"]["device_available"] is False
    obs, *_ = fixed.step(np.array([0.0, 1.0], np.float32))
    for _ in range(15):
        obs, *_ = fixed.step(np.array([0.0, 1.0], np.float32))
    assert obs[obs_index("magnet_lowering")] == 0.0  # no device: magnet commands ignored


def test_feasibility_estimate_brackets_fixed_programs():
    # infeasible: 120 t on 50 per mille at 4.5 m/s on wet rails, no device
    hard = {"mass_t": 120.0, "slope_permille": 50.0, "rail": "wet", "speed_m_s": 4.5,
            "device_available": False}
    env = gym.make(ENV_ID, scenario=hard)
    _, info = env.reset(seed=0)
    assert info["feasible_estimate"] is False
    for tq in (600.0, 1200.0, 2000.0):
        assert not run_fixed(env, tq, True)[2]["success"]
    u = env.unwrapped
    d = estimate_stop_distance(u.sim.p, 3.0, 2000.0, True)
    assert d > 0 and (math.isinf(d) or d > 40)


# -- determinism, pickling, processes ---------------------------------------------------------
def test_same_seed_same_episode_in_process():
    a = episode_trace(gym.make(ENV_ID, observation="sensors"), seed=5)
    b = episode_trace(gym.make(ENV_ID, observation="sensors"), seed=5)
    c = episode_trace(gym.make(ENV_ID, observation="sensors"), seed=6)
    assert a == b and a != c


def test_same_seed_same_episode_across_processes():
    code = ("import json, gymnasium as gym, numpy as np\n"
            f"env = gym.make('envs:{ENV_ID}', observation='sensors')\n"
            "from tests.test_env import episode_trace\n"
            "print(json.dumps(episode_trace(env, seed=5)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    other = json.loads(out.stdout.strip().splitlines()[-1])
    here = json.loads(json.dumps(episode_trace(gym.make(ENV_ID, observation="sensors"), 5)))
    assert other == here


def test_env_pickles_mid_episode():
    env = gym.make(ENV_ID, observation="sensors", render_mode="rgb_array")
    env.reset(seed=3)
    for _ in range(10):
        env.step(np.array([0.1, 1.0], np.float32))
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        a = np.array([0.3, 1.0], np.float32)
        r1, r2 = env.step(a), clone.step(a)
        assert np.array_equal(r1[0], r2[0]) and r1[1:4] == r2[1:4]


@pytest.mark.slow
def test_subproc_vec_env_forkserver_and_async_vector_env():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [functools.partial(gym.make, f"envs:{ENV_ID}") for _ in range(2)]
    sub = SubprocVecEnv(fns, start_method="forkserver")
    dummy = DummyVecEnv(fns)
    try:
        sub.seed(4)
        dummy.seed(4)
        assert np.array_equal(sub.reset(), dummy.reset())
        acts = np.random.default_rng(0).uniform(-1, 1, (40, 2, 2)).astype(np.float32)
        for a in acts:
            o1, r1, d1, _ = sub.step(a)
            o2, r2, d2, _ = dummy.step(a)
            assert np.array_equal(o1, o2) and np.array_equal(d1, d2)
            assert np.array_equal(r1.astype(np.float32), r2)  # Subproc keeps float64
    finally:
        sub.close()
    av = gym.vector.AsyncVectorEnv(fns)
    sv = gym.vector.SyncVectorEnv(fns)
    try:
        assert np.array_equal(av.reset(seed=2)[0], sv.reset(seed=2)[0])
        for a in acts[:20]:
            ra, rs = av.step(a), sv.step(a)
            for x, y in zip(ra[:4], rs[:4]):
                assert np.array_equal(x, y)
    finally:
        av.close()


def test_render_rgb_array_headless():
    env = gym.make(ENV_ID, scenario="paper-stage1", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([1.0, -1.0], np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # something is drawn
    assert env.metadata["render_fps"] == 10
    env.close()


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("action, err", [
    (np.array([np.nan, 0.0], np.float32), ValueError),
    (np.array([0.0, np.inf], np.float32), ValueError),
    (np.array([0.0, 0.0, 0.0], np.float32), ValueError),
    (np.zeros((1, 2), np.float32), ValueError),
    (0.5, ValueError),
    (["a", "b"], TypeError),
    (None, TypeError),
])
def test_bad_actions_raise(action, err):
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(err, match="action"):
        env.step(action)


@pytest.mark.parametrize("action", [[11, 1], [3, 2], [-1, 0], [2.5, 1]])
def test_bad_discrete_actions_raise(action):
    env = MineTrainBrakingEnv(action_type="discrete")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="MultiDiscrete"):
        env.step(np.array(action))


def test_step_before_reset_and_after_termination_raise():
    env = MineTrainBrakingEnv(scenario="paper-stage2")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))
    run_fixed(env, 1147.0, True)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))


@pytest.mark.parametrize("kwargs, match", [
    ({"scenario": "nope"}, "nope"),
    ({"scenario": {"slope_permille": 60}}, "slope_permille"),
    ({"scenario": {"colour": "red"}}, "colour"),
    ({"scenario": 5}, "scenario"),
    ({"dt": 0}, "dt"),
    ({"dt": 0.0105}, "dt"),
    ({"dt": float("nan")}, "dt"),
    ({"action_type": "box"}, "action_type"),
    ({"observation": "pixels"}, "observation"),
    ({"sensor_noise": -0.1}, "sensor_noise"),
    ({"reward_weights": {"speed": 1.0}}, "speed"),
    ({"reward_weights": {"lock": -1.0}}, "lock"),
    ({"reward_weights": {"lock": float("inf")}}, "lock"),
    ({"max_torque_nm": 0.0}, "max_torque_nm"),
    ({"max_torque_nm": 3000.0}, "max_torque_nm"),
    ({"per_axle": "yes"}, "per_axle"),
    ({"torque_levels": 1}, "torque_levels"),
    ({"randomize": {"mass_t": (10.0,)}}, "mass_t"),
    ({"randomize": {"mass_t": (50.0, 10.0)}}, "mass_t"),
    ({"randomize": {"rail": ["ice"]}}, "ice"),
    ({"randomize": {"wind": (0, 1)}}, "wind"),
    ({"overshoot_margin_m": -1.0}, "overshoot_margin_m"),
    ({"render_mode": "human"}, "render_mode"),
])
def test_bad_config_raises(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        MineTrainBrakingEnv(**kwargs)


@pytest.mark.parametrize("options, match", [
    ({"colour": 1}, "colour"),
    ({"slope_permille": float("nan")}, "slope_permille"),
    ({"speed_m_s": -1.0}, "speed_m_s"),
    ({"scenario": "nope"}, "nope"),
    ({"rail": "ice"}, "ice"),
    ("paper-stage2", "options"),
])
def test_bad_reset_options_raise(options, match):
    env = MineTrainBrakingEnv()
    with pytest.raises((ValueError, TypeError), match=match):
        env.reset(seed=0, options=options)


def test_rejected_action_leaves_the_episode_unchanged():
    a = gym.make(ENV_ID, observation="sensors").unwrapped
    b = gym.make(ENV_ID, observation="sensors").unwrapped
    a.reset(seed=9)
    b.reset(seed=9)
    with pytest.raises(ValueError):
        a.step(np.array([np.nan, 1.0], np.float32))
    for _ in range(5):
        act = np.array([0.1, 1.0], np.float32)
        assert np.array_equal(a.step(act)[0], b.step(act)[0])


def test_infos_share_no_object_and_passive_checker_is_silent():
    rail = {"mu0": 0.2, "A": 0.3, "B": 0.5, "kA": 0.5, "kS": 0.2}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the passive checker warns on shared info objects
        env = gym.make(ENV_ID, scenario={"rail": rail})
        _, i0 = env.reset(seed=0)
        _, _, _, _, i1 = env.step(np.array([0.0, -1.0], np.float32))
        _, _, _, _, i2 = env.step(np.array([0.0, -1.0], np.float32))
    assert i0["scenario"]["rail"] == i1["scenario"]["rail"] == rail
    assert i0["scenario"]["rail"] is not i1["scenario"]["rail"]
    assert i1["scenario"] is not i2["scenario"]
    assert i1["reward_components"] is not i2["reward_components"]


@pytest.mark.parametrize("where", ["scenario", "options", "randomize"])
@pytest.mark.parametrize("field", ["torque_nm", "magnet"])
def test_controller_fields_are_rejected_by_name(where, field):
    value = 500.0 if field == "torque_nm" else True
    with pytest.raises(ValueError, match=field):
        if where == "scenario":
            gym.make(ENV_ID, scenario={field: value})
        elif where == "randomize":
            gym.make(ENV_ID, randomize={field: [value]})
        else:
            gym.make(ENV_ID).reset(seed=0, options={field: value})
