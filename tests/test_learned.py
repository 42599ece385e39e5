"""The learned slip-target controller (issue 11): one core for training and deployment, the
observation contract of saved models, and multi-seed training."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.learned import (ENV_KWARGS, STACK, TARGET_RANGE, SetpointCore, SetpointVecEnv,
                            targets_from_action)
from agents.loading import load_policy
from envs.sb3_vec import MineTrainBrakingSB3VecEnv
from train.evaluation import make_env, run_episode
from train.training import train

REPO = Path(__file__).resolve().parents[1]


def test_targets_span_the_range_log_uniformly():
    t = targets_from_action(np.array([-1.0, 0.0, 1.0, 5.0]))
    assert t[0] == pytest.approx(TARGET_RANGE[0]) and t[2] == pytest.approx(TARGET_RANGE[1])
    assert t[1] == pytest.approx(np.sqrt(TARGET_RANGE[0] * TARGET_RANGE[1]))
    assert t[3] == pytest.approx(TARGET_RANGE[1])  # clipped


def test_the_core_stacks_history_and_restarts_it_at_a_new_episode():
    core = SetpointCore(2)
    rng = np.random.default_rng(0)
    o1, o2 = rng.uniform(0, 1, (2, 2, 16)).astype(np.float32)
    s1 = core.observe(o1, np.array([True, True]))
    assert s1.shape == (2, STACK * core.n_feat)
    assert np.allclose(s1[0, :core.n_feat], s1[0, -core.n_feat:])  # filled with the first step
    s2 = core.observe(o2, np.array([False, True]))
    assert np.allclose(s2[0, -2 * core.n_feat:-core.n_feat], s1[0, -core.n_feat:])  # shifted
    assert np.allclose(s2[1, :core.n_feat], s2[1, -core.n_feat:])  # row 1 restarted
    with pytest.raises(ValueError, match="sensors"):
        SetpointCore(1, obs_names=("speed",))


def test_the_wrapper_drives_the_slip_law_and_keeps_the_terminal_features():
    venv = SetpointVecEnv(MineTrainBrakingSB3VecEnv(num_envs=2, scenario="slope-10",
                                                    **ENV_KWARGS))
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (2, venv.observation_space.shape[0])
    ended = 0
    for _ in range(400):
        obs, rew, done, infos = venv.step(np.zeros((2, 2), np.float32))
        for b in np.flatnonzero(done):
            assert infos[b]["terminal_observation"].shape == obs[b].shape
            ended += 1
        if ended >= 2:
            break
    assert ended >= 2  # a fixed mid-range target stops the train on 10 per mille


def test_deployment_features_equal_the_training_features():
    """The shipped policy sees what the learner saw: same core, same history."""
    venv = SetpointVecEnv(MineTrainBrakingSB3VecEnv(num_envs=1, scenario="slope-20",
                                                    **ENV_KWARGS))
    venv.seed(3)
    env = make_env("slope-20", **ENV_KWARGS)
    raw, _ = env.reset(seed=3)
    feats = venv.reset()
    mirror = SetpointCore(1)
    start = True
    rng = np.random.default_rng(1)
    for _ in range(30):
        assert np.allclose(mirror.observe(raw[None], np.array([start])), feats)
        a = rng.uniform(-1, 1, (1, 2)).astype(np.float32)
        env_action = mirror.act(a)
        start = False
        raw, *_ = env.step(env_action[0])
        feats, _, done, _ = venv.step(a)
        if done[0]:
            break


SENSORS_RANDOMIZED = {"noise": (0.0, 0.009), "speed_bias": (-0.03, 0.03)}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("setpoint")
    path = train("ppo", 16_384, "slope-25", seed=0, n_envs=8, out=out, eval_freq=0,
                 progress_bar=False, controller="slip-setpoint",
                 hyperparams={"n_steps": 256, "batch_size": 256,
                              "sensor_randomization": SENSORS_RANDOMIZED})
    return path


@pytest.mark.slow
def test_saved_meta_names_the_observation_and_a_wrong_env_is_refused(short_run):
    meta = json.loads(short_run.with_name(short_run.stem + "_meta.json").read_text())
    assert meta["observation"] == "sensors" and meta["controller"] == "slip-setpoint"
    # the training sensors were randomized (a yaml option), and the meta says how
    assert meta["sensor_randomization"] == json.loads(json.dumps(SENSORS_RANDOMIZED))
    pol = load_policy(str(short_run))
    assert pol.env_kwargs["observation"] == "sensors"
    with pytest.raises(ValueError, match="sensors"):
        run_episode(pol, make_env("slope-25"), seed=0)  # the privileged `full` layout


@pytest.mark.slow
def test_a_model_of_another_target_range_is_refused(short_run, tmp_path):
    import shutil

    from agents.learned import TARGET_RANGE

    meta_path = short_run.with_name(short_run.stem + "_meta.json")
    meta = json.loads(meta_path.read_text())
    assert meta["target_range"] == list(TARGET_RANGE)  # recorded by the training
    for f in short_run.parent.glob(short_run.stem + "*"):
        shutil.copy(f, tmp_path / f.name)
    meta["target_range"] = [0.001, 0.9]
    (tmp_path / meta_path.name).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="target_range"):
        load_policy(str(tmp_path / short_run.name))


class _Random:
    name = "random"

    def __init__(self, space, seed: int) -> None:
        self.space = space
        space.seed(seed)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.space.sample(), state


@pytest.mark.slow
def test_a_short_run_on_sensors_beats_random(short_run):
    def mean_return(policy, kw) -> float:
        out = []
        for k in range(3):
            ep, _ = run_episode(policy, make_env("slope-25", **kw), seed=100 + k)
            out.append(ep.episode_return)
        return float(np.mean(out))

    learned = mean_return(load_policy(str(short_run)), ENV_KWARGS)
    rnd = mean_return(_Random(make_env("slope-25", **ENV_KWARGS).action_space, 0), ENV_KWARGS)
    assert learned > rnd + 50.0, (learned, rnd)


@pytest.mark.slow
@pytest.mark.xdist_group("ray")
@pytest.mark.parametrize("backend", ["process", "ray"])
def test_train_seeds_in_parallel(tmp_path, backend):
    if backend == "ray":
        pytest.importorskip("ray")
    out = tmp_path / "seeds"
    res = subprocess.run([sys.executable, "-m", "train.cli", "train", "--seeds", "1", "2",
                          "--timesteps", "256", "--n-envs", "2", "--eval-freq", "0",
                          "--backend", backend, "--out", str(out)],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600,
                         env={**__import__("os").environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr
    for s in (1, 2):
        meta = json.loads((out / f"seed{s}" / "final_model_meta.json").read_text())
        assert meta["seed"] == s and meta["timesteps_done"] >= 256
        assert f"seed {s}: saved model: " in res.stdout


def _features(sensor_randomization=None, seed=0):
    from agents.learned import SetpointVecEnv
    from envs.sb3_vec import MineTrainBrakingSB3VecEnv

    venv = MineTrainBrakingSB3VecEnv(num_envs=3, scenario="slope-20", sensor_noise=0.0,
                                     **ENV_KWARGS)
    venv.seed(seed)
    w = SetpointVecEnv(venv, sensor_randomization=sensor_randomization, seed=seed)
    return w, w.reset()


def test_sensor_randomization_biases_and_noises_the_training_sensors():
    from envs.observation import NOISY_CHANNELS, SENSOR_OBS_NAMES

    w, plain = _features()
    k = len(SENSOR_OBS_NAMES)
    obs = slice(-w.core.n_feat, -w.core.n_feat + k)  # the newest step's observation
    _, biased = _features({"speed_bias": (0.03, 0.03)})
    i = SENSOR_OBS_NAMES.index("speed")
    assert np.allclose(biased[:, obs][:, i], 1.03 * plain[:, obs][:, i])  # the ground-speed sensor
    assert np.array_equal(np.delete(biased[:, obs], i, axis=1),
                          np.delete(plain[:, obs], i, axis=1))  # nothing else
    w, noisy = _features({"noise": (0.01, 0.01)})
    diff = (noisy - plain)[:, obs]
    on = [SENSOR_OBS_NAMES.index(c) for c in SENSOR_OBS_NAMES if c in NOISY_CHANNELS]
    off = [j for j in range(len(SENSOR_OBS_NAMES)) if j not in on]
    assert np.all(diff[:, off] == 0.0) and 0.003 < np.std(diff[:, on]) < 0.03
    obs, *_ = w.step(np.zeros((3, 2), np.float32))  # steps on, with the draws of the episode
    assert obs.shape == plain.shape and np.all(np.isfinite(obs))


@pytest.mark.parametrize("bad", [{"noise": (0.01, 0.0)}, {"noise": (-0.01, 0.01)},
                                 {"speed_bias": (float("nan"), 0.0)}])
def test_bad_sensor_randomization_is_refused(bad):
    with pytest.raises(ValueError, match="sensor_randomization"):
        _features(bad)


@pytest.mark.slow
def test_a_model_keeps_the_inner_loop_it_was_trained_with(short_run, tmp_path):
    import shutil

    from agents.learned import inner_loop_settings

    meta_path = short_run.with_name(short_run.stem + "_meta.json")
    meta = json.loads(meta_path.read_text())
    assert meta["inner_loop"] == inner_loop_settings()  # recorded by the training
    for f in short_run.parent.glob(short_run.stem + "*"):
        shutil.copy(f, tmp_path / f.name)
    model = tmp_path / short_run.name
    saved = tmp_path / meta_path.name
    saved.write_text(json.dumps({**meta, "inner_loop": {**meta["inner_loop"],
                                                        "hold_speed_m_s": 0.3}}))
    pol = load_policy(str(model))
    env = make_env("slope-25", **ENV_KWARGS)
    obs, _ = env.reset(seed=0)
    pol.predict(obs, episode_start=np.array([True]))
    inner = getattr(pol, "inner", pol)  # under the supervisor when the meta says so
    assert inner._core.slip.hold_speed == 0.3  # the meta's, not today's default
    saved.write_text(json.dumps({**meta, "inner_loop": {"hold_speed": 0.3}}))
    with pytest.raises(ValueError, match="hold_speed"):
        load_policy(str(model))


def test_the_running_means_start_at_the_first_step_and_follow_at_their_time_constants():
    from agents.learned import MEAN_TIMES_S, N_MEANS

    core = SetpointCore(1)
    m = {"slip": np.full((1, 4), 0.05), "torque": np.array([[1000.0, 800.0]]),
         "decel": np.array([0.5])}
    first = core.means(m, np.zeros((1, N_MEANS)), np.array([True]), np.array([[1.0, 0.0]]))
    # slip in 0.1, torque in 2000 N m, deceleration, slides; slip, torque, slides over 4 s
    assert np.allclose(first, [[0.5, 0.5, 0.5, 0.4, 0.5, 1.0, 0.0, 0.5, 0.5, 0.5, 0.4,
                                1.0, 0.0]])
    m2 = dict(m, slip=np.full((1, 4), 0.15))
    after = core.means(m2, first, np.array([False]), np.array([[1.0, 0.0]]))
    w1, w4 = (core.slip.dt / t for t in (MEAN_TIMES_S[0], MEAN_TIMES_S[-1]))
    assert after[0, 0] == pytest.approx(0.5 + w1 * 1.0)
    assert after[0, 7] == pytest.approx(0.5 + w4 * 1.0) and w4 < w1
    assert np.allclose(after[0, 2:7], first[0, 2:7])
    assert np.allclose(after[0, 11:], first[0, 11:])


def test_the_features_carry_the_last_action_and_forget_it_at_a_new_episode():
    from envs.observation import SENSOR_OBS_NAMES

    core = SetpointCore(2)
    obs = np.zeros((2, len(SENSOR_OBS_NAMES)))
    obs[:, SENSOR_OBS_NAMES.index("speed")] = 0.6
    core.observe(obs, np.ones(2, bool))
    core.act(np.array([[0.5, -0.5], [1.0, 1.0]]))
    f = core.observe(obs, np.array([False, True])).reshape(2, core.stack, -1)
    assert np.allclose(f[0, -1, -2:], [0.5, -0.5]) and np.allclose(f[1, -1, -2:], 0.0)


def test_the_slide_share_follows_the_inner_loops_slides_and_restarts_with_the_episode():
    from agents.learned import MEAN_TIMES_S
    from envs.observation import SENSOR_OBS_NAMES

    core = SetpointCore(2)
    obs = np.zeros((2, len(SENSOR_OBS_NAMES)))
    obs[:, SENSOR_OBS_NAMES.index("speed")] = 0.6
    core.observe(obs, np.ones(2, bool))
    assert np.all(core.ema[:, 5:7] == 0.0)
    core.slip._state["sliding"][:] = [[True, False], [True, True]]  # as a command leaves it
    core.observe(obs, np.zeros(2, bool))
    w = core.slip.dt / MEAN_TIMES_S[5]
    assert np.allclose(core.ema[:, 5:7], [[w, 0.0], [w, w]])
    w4 = core.slip.dt / MEAN_TIMES_S[11]
    assert np.allclose(core.ema[:, 11:13], [[w4, 0.0], [w4, w4]]) and w4 < w
    core.slip._state["sliding"][:] = True
    f = core.observe(obs, np.array([False, True])).reshape(2, core.stack, -1)
    n_obs = len(SENSOR_OBS_NAMES)
    slide = f[:, -1, n_obs + 5 + 5:n_obs + 5 + 7]  # after the observation, slips and speed
    assert slide[0, 0] > w and slide[0, 1] > 0.0
    assert np.all(slide[1] == 0.0)  # a new episode: its inner loop starts out of a slide


# ---------------------------------------------------------------------------
# the privileged training signals: peak shaping and the oracle baseline
# ---------------------------------------------------------------------------
def _wrapped(scenario, n=2, **signals):
    from agents.learned import SetpointVecEnv, TrainingSignals
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(MineTrainBrakingSB3VecEnv(num_envs=n, scenario=scenario, **ENV_KWARGS))
    venv.seed(0)
    w = SetpointVecEnv(venv, signals=TrainingSignals(**signals))
    w.reset()
    return w


def test_axle_peak_slips_are_the_creep_laws_peaks_at_the_wheels_loads():
    """The training signal's peak (the compiled per-axle search on the raw state) against
    the model's peak search at the measured load and wheel speed of each wheel."""
    from envs.physics.measure import MI
    from envs.physics.model import peak_creep_force
    from envs.physics.params import P_v_eps, pack
    from envs.scenarios import make_scenario

    for rail, lo, hi in (("dirty", 0.015, 0.04), ("wet", 0.1, 0.35)):
        w = _wrapped({"rail": rail, "speed_m_s": 3.5, "slope_permille": 20.0}, n=1,
                     peak_shaping=1.0)
        for _ in range(15):
            w.step(np.zeros((1, 2), np.float32))
        batch = w._core_env.batch
        got = batch.axle_peak_slips()[0]
        p = pack(make_scenario({"rail": rail, "speed_m_s": 3.5, "slope_permille": 20.0}).params())
        m = batch.meas[0]
        want = []
        for axle in (("11", "12"), ("21", "22")):
            s = []
            for wh in axle:
                vw = m[MI[f"wheel_v_{wh}"]]
                u = peak_creep_force(p, m[MI[f"load_{wh}"]], vw, 0.4)[1]
                s.append(u / np.hypot(vw, p[P_v_eps]))
            want.append(np.mean(s))
        assert np.allclose(got, want, rtol=1e-3), (rail, got, want)
        assert lo < got.mean() < hi, (rail, got)  # a dirty rail peaks at a small slip


def test_peak_shaping_is_zero_at_the_peak_and_grows_with_the_log_distance():
    w = _wrapped({"rail": "dirty", "speed_m_s": 3.5}, n=1, peak_shaping=0.5)
    w.step(np.zeros((1, 2), np.float32))
    pk = np.clip(w._core_env.batch.axle_peak_slips(), *TARGET_RANGE)
    w._targets = pk.copy()
    assert w.shaping()[0] == pytest.approx(0.0, abs=1e-12)
    w._targets = 2.0 * pk
    assert w.shaping()[0] == pytest.approx(-0.5 * np.log(2.0) ** 2)
    # the reward the learner gets carries it: a far target earns less than the peak's
    far = w.step(np.ones((1, 2), np.float32))[1][0]
    plain = _wrapped({"rail": "dirty", "speed_m_s": 3.5}, n=1)
    plain.step(np.zeros((1, 2), np.float32))
    assert far < plain.step(np.ones((1, 2), np.float32))[1][0]


def test_peak_shaping_above_weighs_only_the_targets_past_the_peak():
    """`peak_shaping_above` 3: a target twice the peak costs 3 times one half of it; the
    symmetric default gives both the same."""
    costs = {}
    for above in (1.0, 3.0):
        w = _wrapped({"rail": "wet", "speed_m_s": 3.0}, n=1, peak_shaping=0.5,
                     peak_shaping_above=above)
        w.step(np.zeros((1, 2), np.float32))
        pk = np.clip(w._core_env.batch.axle_peak_slips(), *TARGET_RANGE)
        w._targets = 2.0 * pk
        high = w.shaping()[0]
        w._targets = 0.5 * pk
        costs[above] = (high, w.shaping()[0])
    assert costs[1.0][0] == pytest.approx(-0.5 * np.log(2.0) ** 2)
    assert costs[1.0][1] == pytest.approx(-0.5 * np.log(2.0) ** 2)
    assert costs[3.0][1] == pytest.approx(costs[1.0][1])
    assert costs[3.0][0] == pytest.approx(3.0 * costs[1.0][0])


def test_the_oracle_baseline_is_subtracted_once_per_episode():
    from agents.baselines import run_oracle_kernel
    from envs.config import DEFAULT_REWARD_WEIGHTS as W
    from envs.scenarios import make_scenario

    sc = {"rail": "dry", "speed_m_s": 3.0, "slope_permille": 10.0, "mass_t": 40.0}
    ref = run_oracle_kernel(make_scenario(sc))
    assert ref.success
    totals = []
    for baseline in (False, True):
        w = _wrapped(sc, n=1, oracle_baseline=baseline)
        total = 0.0
        for _ in range(600):
            _, r, done, infos = w.step(np.zeros((1, 2), np.float32))
            total += float(r[0])
            if done[0]:
                break
        assert done[0]
        totals.append(total)
        if baseline:
            assert w.baseline(infos[0]["scenario"]) == pytest.approx(
                W["stop_bonus"] + W["stop_margin"] * (40.0 - ref.distance_m) / 40.0)
    assert totals[0] - totals[1] == pytest.approx(
        W["stop_bonus"] + W["stop_margin"] * (40.0 - ref.distance_m) / 40.0, rel=1e-5)
    # a train no controller stops within 40 m + margin: the baseline is the failure's return
    heavy = {"rail": "dirty", "speed_m_s": 4.5, "slope_permille": 50.0, "mass_t": 250.0,
             "device_available": False}
    assert w.baseline(heavy) == pytest.approx(-W["failure"] - W["overshoot"] * 10.0)


def test_the_baseline_computed_while_an_episode_runs_is_its_own():
    """The baselines run on a second thread during the episodes: each episode's last reward
    carries exactly the synchronous baseline of the scenario it ran, over many episodes of
    randomized trains ending at different steps."""
    import threading

    rand = {"randomize": {"mass_t": (0.0, 120.0), "speed_m_s": (1.0, 2.5),
                          "rail": ["dry", "wet", "dirty"]}}

    def make(baseline):
        from agents.learned import SetpointVecEnv, TrainingSignals
        from stable_baselines3.common.vec_env import VecMonitor

        venv = VecMonitor(MineTrainBrakingSB3VecEnv(num_envs=3, scenario=None, **ENV_KWARGS,
                                                    **rand))
        venv.seed(3)
        w = SetpointVecEnv(venv, signals=TrainingSignals(oracle_baseline=baseline))
        w.reset()
        return w

    on, off, ref = make(True), make(False), make(True)
    threads = []
    own = on._oracle_return  # every baseline's run: from the env's core, or from the infos

    def counted(scenario, params=None):
        threads.append(threading.current_thread().name)
        return own(scenario, params)

    on._oracle_return = counted
    ended = 0
    rng = np.random.default_rng(0)
    for _ in range(400):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        _, r1, d1, i1 = on.step(a)
        _, r0, d0, _ = off.step(a)
        assert np.array_equal(d1, d0)
        for b in range(3):  # the synchronous baseline of the info's scenario
            want = ref.baseline(i1[b]["scenario"]) if d1[b] else 0.0
            assert r0[b] - r1[b] == pytest.approx(want, rel=1e-5, abs=1e-4)
        ended += int(d1.sum())
    assert ended >= 6
    # the baselines came from the second thread, not from the step that ended the episode
    assert threads.count(threading.main_thread().name) == 0 and len(threads) >= ended
    on.close()
    ref.close()
    assert on._pool._shutdown


def test_the_training_signals_refuse_bad_settings():
    from agents.learned import SetpointVecEnv, TrainingSignals
    from stable_baselines3.common.vec_env import DummyVecEnv

    with pytest.raises(ValueError, match="peak_shaping"):
        _wrapped("slope-10", peak_shaping=-1.0)
    dummy = DummyVecEnv([lambda: make_env("slope-10", **ENV_KWARGS)])
    with pytest.raises(ValueError, match="batched env"):
        SetpointVecEnv(dummy, signals=TrainingSignals(peak_shaping=0.5))
    with pytest.raises(ValueError, match="oracle_baseline needs the native batched env"):
        SetpointVecEnv(dummy, signals=TrainingSignals(oracle_baseline=True))
    with pytest.raises(TypeError, match="signals must be TrainingSignals"):
        SetpointVecEnv(dummy, signals={"peak_shaping": 0.5})
    from train.vec_envs import _wrap_controller

    with pytest.raises(ValueError, match="slip-setpoint"):
        _wrap_controller(dummy, "direct", signals=TrainingSignals(oracle_baseline=True))
    with pytest.raises(ValueError, match="peak_shaping_above and supervised need the slip-setpoint"):
        _wrap_controller(dummy, "direct", signals=TrainingSignals(peak_shaping_above=3.0))
    with pytest.raises(ValueError, match="slip-setpoint"):
        _wrap_controller(dummy, "direct", signals=TrainingSignals(supervised=True))
    with pytest.raises(ValueError, match="supervised must be true or false"):
        TrainingSignals(supervised="yes")


def test_a_resumed_run_trains_on_with_its_own_training_signals(tmp_path, monkeypatch):
    """The yaml may change while a run waits to be resumed: the resumed run trains with the
    signals its meta records (and records them), and an override that differs is refused."""
    import train.training as T

    assert T.training_signals(T.load_hyperparams(
        "ppo", T.CONFIG_DIR / "ppo_setpoint.yaml")).peak_shaping_above != 2.5
    out = tmp_path / "run"
    tiny = {"n_steps": 256, "batch_size": 256}
    kw = dict(out=out, controller="slip-setpoint", n_envs=1, eval_freq=0, progress_bar=False)
    train("ppo", 256, "slope-10", hyperparams={**tiny, "peak_shaping_above": 2.5}, **kw)
    used = []
    make_vec = T.make_vec

    def spy(*args, **kwargs):
        used.append(args[6])  # the training signals
        return make_vec(*args, **kwargs)

    monkeypatch.setattr(T, "make_vec", spy)
    path = train("ppo", 512, "slope-10", hyperparams=tiny, resume=True, **kw)
    assert used[-1].peak_shaping_above == 2.5 and used[-1].peak_shaping == 0.5
    meta = json.loads(path.with_name(path.stem + "_meta.json").read_text())
    assert meta["timesteps_done"] == 512 and meta["peak_shaping_above"] == 2.5
    with pytest.raises(ValueError, match="peak_shaping_above: the run was trained with 2.5"):
        train("ppo", 768, "slope-10", hyperparams={**tiny, "peak_shaping_above": 3.0},
              resume=True, **kw)


@pytest.mark.parametrize("bad", [{"oracle_baseline": "yes"}, {"peak_shaping": -0.5},
                                 {"peak_shaping": float("nan")}, {"peak_shaping": "0.5"},
                                 {"peak_shaping_above": 0.0}, {"peak_shaping_above": "3"}])
def test_bad_training_signals_are_refused_before_the_run_folder_is_touched(tmp_path, bad):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(ValueError, match=next(iter(bad))):
        train("ppo", 256, "slope-10", out=out, controller="slip-setpoint", hyperparams=bad,
              overwrite=True, progress_bar=False, eval_freq=0)
    assert (out / "keep.txt").exists()
