"""The native batched env and its SB3 adapter equal N single envs step for step."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import envs  # noqa: F401
from envs.sb3_vec import MineTrainBrakingSB3VecEnv
from envs.vector_env import MineTrainBrakingVectorEnv

ENV_ID = envs.registration.ENV_ID
INFO_KEYS = ("distance_m", "speed_m_s", "time_s", "cost", "success", "wheel_lock", "max_slip",
             "stopped", "locked", "end_reason")


def random_actions(space: gym.Space, n: int, seed: int) -> list:
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def braking_actions(n_envs: int, n: int, seed: int) -> np.ndarray:
    """Random torques, half of the steps a fixed medium torque, so episodes end often."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n, n_envs, 2))
    hold = rng.random((n, n_envs)) < 0.7
    a[..., 0] = np.where(hold, 0.4, a[..., 0])
    a[..., 1] = np.where(hold, 1.0, a[..., 1])
    return a.astype(np.float32)


def test_make_vec_builds_the_native_env():
    venv = gym.make_vec(ENV_ID, num_envs=3)
    assert isinstance(venv.unwrapped, MineTrainBrakingVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.action_space.shape == (3, 2) and venv.observation_space.shape[0] == 3
    assert venv.unwrapped.max_episode_steps == 600
    obs, infos = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    assert infos["scenario"]["name"].tolist() == ["random"] * 3


@pytest.mark.parametrize("kwargs", [
    {},
    {"observation": "sensors"},
    {"scenario": "paper-stage2", "per_axle": True, "per_section": True},
])
def test_native_equals_sync_vector_env_with_autoreset(kwargs):
    n = 4
    native = gym.make_vec(ENV_ID, num_envs=n, max_episode_steps=120, **kwargs)
    sync = gym.vector.SyncVectorEnv(
        [lambda: gym.make(ENV_ID, max_episode_steps=120, **kwargs) for _ in range(n)])
    o1, i1 = native.reset(seed=7)
    o2, i2 = sync.reset(seed=7)
    assert np.array_equal(o1, o2)
    ended = 0
    for a in random_actions(sync.action_space, 300, seed=1):
        a[:, 0] = np.clip(a[:, 0], -0.2, 0.4)  # stop sometimes, overshoot sometimes
        r1, r2 = native.step(a), sync.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            assert np.array_equal(x, y)
        for k in INFO_KEYS:
            assert np.array_equal(r1[4][k], r2[4][k]), k
        for k in r2[4]["reward_components"]:
            if not k.startswith("_"):
                assert np.array_equal(r1[4]["reward_components"][k],
                                      r2[4]["reward_components"][k])
        ended += int(np.sum(r1[2] | r1[3]))
    assert ended >= 4  # autoresets were exercised


def test_discrete_native_equals_sync():
    n = 3
    kw = {"action_type": "discrete", "scenario": "slope-20"}
    native = MineTrainBrakingVectorEnv(num_envs=n, **kw)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, **kw) for _ in range(n)])
    assert np.array_equal(native.reset(seed=1)[0], sync.reset(seed=1)[0])
    for a in random_actions(sync.action_space, 60, seed=2):
        r1, r2 = native.step(a), sync.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            assert np.array_equal(x, y)


def test_same_step_autoreset_reports_final_obs():
    n = 2
    native = MineTrainBrakingVectorEnv(num_envs=n, scenario="slope-10",
                                       autoreset_mode="SameStep")
    singles = [gym.make(ENV_ID, scenario="slope-10") for _ in range(n)]
    native.reset(seed=3)
    for i, e in enumerate(singles):
        e.reset(seed=3 + i)
    a = np.array([[0.1, -1.0], [0.0, -1.0]], np.float32)  # 1100 and 1000 N m: both stop
    seen_final = 0
    for _ in range(300):
        obs, rew, term, trunc, infos = native.step(a)
        for i, e in enumerate(singles):
            o, r, te, tr, _ = e.step(a[i])
            assert r == rew[i] and te == term[i]
            if te or tr:
                assert np.array_equal(infos["final_obs"][i], o) and infos["_final_obs"][i]
                assert infos["final_info"]["stopped"][i]
                o, _ = e.reset()
                seen_final += 1
            assert np.array_equal(obs[i], o)
        if seen_final >= 2:
            break
    assert seen_final >= 2


def test_disabled_autoreset_with_reset_mask():
    venv = MineTrainBrakingVectorEnv(num_envs=2, scenario="paper-stage2",
                                     autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=5)
    venv.reset(seed=0)
    for _ in range(5):
        *_, trunc, _ = venv.step(np.zeros((2, 2), np.float32))
    assert trunc.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(np.zeros((2, 2), np.float32))
    obs, infos = venv.reset(options={"reset_mask": np.array([True, True])})
    assert np.all(infos["time_s"] == 0.0)
    venv.step(np.zeros((2, 2), np.float32))


def test_sb3_adapter_equals_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    n = 3
    kw = {"observation": "sensors", "max_episode_steps": 60,
          "randomize": {"speed_m_s": (1.0, 2.5), "slope_permille": (0.0, 20.0),
                        "rail": ["dry", "sanded", "dirty"]}}
    ours = MineTrainBrakingSB3VecEnv(num_envs=n, **kw)
    ref = DummyVecEnv([lambda: gym.make(ENV_ID, **kw) for _ in range(n)])
    ours.seed(5)
    ref.seed(5)
    assert np.array_equal(ours.reset(), ref.reset())
    n_term = n_trunc = 0
    for a in braking_actions(n, 250, seed=0):
        o1, r1, d1, inf1 = ours.step(a)
        o2, r2, d2, inf2 = ref.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert r1.dtype == r2.dtype
        for x, y in zip(inf1, inf2):
            assert set(x) == set(y)  # the single env's keys, no more, no fewer
            assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in y:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
                n_trunc += y["TimeLimit.truncated"]
                n_term += not y["TimeLimit.truncated"]
            for k in INFO_KEYS + ("stop_distance_m", "feasible_estimate", "scenario",
                                  "reward_components"):
                assert x[k] == y[k], k
        assert ours.reset_infos == ref.reset_infos  # the new episodes' reset infos
    assert n_term >= 1 and n_trunc >= 1
    assert ours.get_attr("render_mode") == [None] * n
    assert ours.env_is_wrapped(gym.Wrapper) == [False] * n


def test_light_infos_build_only_the_ended_rows_infos():
    """``light_infos`` (the training's VecEnv): the same steps as the default; a row that
    ends an episode gets the full info (and its terminal observation), every other row only
    ``TimeLimit.truncated`` False (all SB3's learners and wrappers read there)."""
    n = 3
    kw = {"observation": "sensors", "max_episode_steps": 60,
          "randomize": {"speed_m_s": (1.0, 2.5), "slope_permille": (0.0, 20.0),
                        "rail": ["dry", "sanded", "dirty"]}}
    full = MineTrainBrakingSB3VecEnv(num_envs=n, **kw)
    light = MineTrainBrakingSB3VecEnv(num_envs=n, light_infos=True, **kw)
    full.seed(5)
    light.seed(5)
    assert np.array_equal(full.reset(), light.reset())
    ended = 0
    for a in braking_actions(n, 250, seed=0):
        o1, r1, d1, inf1 = full.step(a)
        o2, r2, d2, inf2 = light.step(a)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for b, (x, y) in enumerate(zip(inf1, inf2)):
            if not d1[b]:
                assert y == {"TimeLimit.truncated": False}
                continue
            ended += 1
            assert set(x) == set(y) and np.array_equal(x["terminal_observation"],
                                                       y["terminal_observation"])
            assert all(x[k] == y[k] for k in x if k != "terminal_observation")
        assert light.reset_infos == full.reset_infos
        # the running episodes' scenarios stay readable from the batched env's core
        assert light.venv.core.scenarios == full.venv.core.scenarios
    assert ended >= 3
    with pytest.raises(TypeError, match="light_infos"):
        MineTrainBrakingSB3VecEnv(num_envs=1, light_infos="yes")


def test_sb3_ppo_runs_on_the_adapter():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(MineTrainBrakingSB3VecEnv(num_envs=4, scenario="paper-stage2"))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256


def test_vector_env_bad_input():
    with pytest.raises(ValueError, match="num_envs"):
        MineTrainBrakingVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        MineTrainBrakingVectorEnv(num_envs=2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="max_episode_steps"):
        MineTrainBrakingVectorEnv(num_envs=2, max_episode_steps=0)
    with pytest.raises(ValueError, match="slope_permille"):
        MineTrainBrakingVectorEnv(num_envs=2, scenario={"slope_permille": -5})
    venv = MineTrainBrakingVectorEnv(num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(2, np.float32))
    bad = np.zeros((2, 2), np.float32)
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="sub-env 1"):
        venv.step(bad)
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": [1, 0]})
    with pytest.raises(ValueError, match="colour"):
        venv.reset(options={"colour": 1})


def test_vector_render_rgb_array():
    venv = MineTrainBrakingVectorEnv(num_envs=2, scenario="slope-10", render_mode="rgb_array")
    venv.reset(seed=0)
    venv.step(np.zeros((2, 2), np.float32))
    frame = venv.render()
    assert frame.dtype == np.uint8 and frame.shape[2] == 3 and frame.std() > 5
    venv.close()


def _mask_layout(infos: dict) -> dict:
    """Each `_key` mask of a batched info dict (nested dicts too), as lists."""
    out = {}
    for k, v in infos.items():
        if k.startswith("_"):
            out[k] = np.asarray(v).tolist()
        elif isinstance(v, dict):
            out[k] = _mask_layout(v)
    return out


def test_same_step_final_info_masks_match_sync_vector_env():
    n, kw = 3, {"scenario": "slope-10"}
    native = MineTrainBrakingVectorEnv(num_envs=n, autoreset_mode="SameStep", **kw)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID, **kw) for _ in range(n)],
                                    autoreset_mode=AutoresetMode.SAME_STEP)
    native.reset(seed=4)
    sync.reset(seed=4)
    # the trains stop at different steps: 1600, 1100 and 800 N m
    a = np.array([[0.6, -1.0], [0.1, -1.0], [-0.2, -1.0]], np.float32)
    finals = 0
    for _ in range(400):
        *_, i1 = native.step(a)
        *_, i2 = sync.step(a)
        assert ("final_info" in i1) == ("final_info" in i2)
        if "final_info" in i2:
            f1, f2 = i1["final_info"], i2["final_info"]
            assert i1["_final_info"].tolist() == i2["_final_info"].tolist()
            assert _mask_layout(f1)["_stopped"] == _mask_layout(f2)["_stopped"]
            assert sum(_mask_layout(f1)["_stopped"]) == 1  # only the finished train is marked
            for k in ("stopped", "success", "distance_m", "end_reason"):
                assert np.array_equal(f1[k], f2[k]), k
            finals += 1
    assert finals >= n  # every train stopped at least once, each on its own step


def test_infos_are_fresh_objects_on_every_step():
    rail = {"mu0": 0.2, "A": 0.3, "B": 0.5, "kA": 0.5, "kS": 0.2}
    venv = MineTrainBrakingVectorEnv(num_envs=2, scenario={"rail": rail})
    _, i0 = venv.reset(seed=0)
    *_, i1 = venv.step(np.zeros((2, 2), np.float32))
    assert i0["scenario"]["rail"][0] is not i1["scenario"]["rail"][0]
    assert i0["scenario"]["rail"][0] == i1["scenario"]["rail"][0]
    assert i0["reward_components"] is not i1["reward_components"]


def test_per_row_reset_options_give_each_row_its_single_envs_episode():
    """Each row its own scenario, sensors, sensor faults and seed: row b runs the episode of
    a single env made with those settings and reset with its seed."""
    rows = [{"scenario": {"slope_permille": 30.0, "mass_t": 120.0, "rail": "wet"}},
            {"scenario": "paper-stage2", "sensors": {"radar_noise_m_s": 0.05}},
            {"scenario": "slope-20", "sensor_faults": [{"channel": "speed", "kind": "stuck",
                                                        "start_s": 0.5}]}]
    singles = [gym.make(ENV_ID, scenario=rows[0]["scenario"], observation="sensors"),
               gym.make(ENV_ID, scenario="paper-stage2", observation="sensors",
                        sensors={"radar_noise_m_s": 0.05}),
               gym.make(ENV_ID, scenario="slope-20", observation="sensors",
                        sensor_faults=rows[2]["sensor_faults"])]
    seeds = [11, 5, 7]
    venv = MineTrainBrakingVectorEnv(num_envs=3, observation="sensors", max_episode_steps=None,
                                     autoreset_mode=AutoresetMode.DISABLED, mask_finished=True)
    obs, _ = venv.reset(seed=seeds, options={"rows": rows})
    for b, (env, s) in enumerate(zip(singles, seeds)):
        o, _ = env.reset(seed=s)
        assert np.array_equal(obs[b], o), b
    a = np.array([[0.2, 1.0]] * 3, np.float32)
    for _ in range(80):
        obs, rew, term, trunc, _ = venv.step(a)
        for b, env in enumerate(singles):
            if venv.finished[b] and not term[b]:
                continue  # ended earlier: masked
            o, r, te, _, info = env.step(a[b])
            assert np.array_equal(obs[b], o) and r == rew[b] and te == term[b], b
            assert venv.core.row_info(b)["sensor_faults"] == info["sensor_faults"]
    assert venv.row_env(2).sim.scenario.name == singles[2].unwrapped.sim.scenario.name
    with pytest.raises(ValueError, match=r"options\['rows'\]"):
        venv.reset(seed=0, options={"rows": rows[:2]})


def test_mask_finished_keeps_an_ended_row_as_it_ended():
    venv = MineTrainBrakingVectorEnv(num_envs=2, scenario="paper-stage2", max_episode_steps=5,
                                     autoreset_mode=AutoresetMode.DISABLED, mask_finished=True)
    venv.reset(seed=0, options={"rows": [{"scenario": "slope-20"}, {}]})
    a = np.zeros((2, 2), np.float32)
    for _ in range(5):
        obs, _, _, trunc, _ = venv.step(a)
    assert trunc.all() and venv.finished.all()
    info0, status = venv.core.row_info(0), venv.core.status.copy()
    obs2, rew, term, trunc2, _ = venv.step(np.full((2, 2), np.nan, np.float32))  # not read
    assert np.array_equal(obs, obs2) and not rew.any() and not (term | trunc2).any()
    assert venv.core.row_info(0) == info0 and np.array_equal(venv.core.status, status)
    with pytest.raises(ValueError, match="Disabled"):
        MineTrainBrakingVectorEnv(num_envs=2, mask_finished=True)
