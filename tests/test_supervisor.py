"""The safety supervisor (agents/supervisor.py): its checks on hand-made observation
streams, the safety timer, the fallback, and the specs that name it."""

from __future__ import annotations

import numpy as np
import pytest

from agents import supervisor as SV
from agents.fallback import fallback_torque, lock_threshold
from agents.loading import load_policy, parse_spec
from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.sensors import SENSOR_CHANNELS, SENSOR_PARAMETERS

IDX = {c: SENSOR_OBS_NAMES.index(c) for c in SENSOR_OBS_NAMES}
DT = 0.1
COMMAND_NM = 1000.0


class Constant:
    """A controller of the sensors observation that always asks for one torque per axle."""

    env_kwargs = {"observation": "sensors", "per_axle": True}
    name = "constant"

    def __init__(self, torque_nm: float = COMMAND_NM) -> None:
        self.a = 2.0 * torque_nm / 2000.0 - 1.0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        act = np.array([self.a, self.a, 1.0], np.float32)
        return (act if obs.ndim == 1 else np.tile(act, (obs.shape[0], 1))), state


def _stream(n: int = 60, seed: int = 0, v0: float = 3.0, decel: float = 0.4,
            slip: float = 0.02, command_nm: float = COMMAND_NM, slide_from: float = 0.0
            ) -> tuple[np.ndarray, np.ndarray]:
    """Healthy physical readings (n, 8) of a train braking at `decel` under COMMAND_NM per
    axle, the times; the noise of the sensor model's defaults, the torque feedback the
    drive's response with the defaults' latency (`command_nm` per axle; `slip` from
    `slide_from` s on)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    v = np.maximum(v0 - decel * t, 0.0)
    out = np.zeros((n, len(SENSOR_CHANNELS)))
    s = np.where(t >= slide_from, slip, 0.0)[:, None]
    out[:, :4] = v[:, None] * (1.0 - s) + 0.02 * rng.standard_normal((n, 4))
    out[:, 4] = v + 0.02 * rng.standard_normal(n)
    out[:, 5] = decel + 0.004 * rng.standard_normal(n)
    P = SV.Supervisor(Constant()).core.default
    lam = SENSOR_PARAMETERS["latency_s"].default / DT
    T, prev = 0.0, 0.0
    for j in range(n):
        if j:
            prev, T = T, SV._actuator(T, command_nm, P)
        out[j, 6:] = (1.0 - lam) * T + lam * prev + 8.0 * rng.standard_normal(2)
    return out, t


def _fail(readings: np.ndarray, t: np.ndarray, channel: str, kind: str, start: float = 1.0,
          seed: int = 1) -> np.ndarray:
    """The readings with `channel` failing as `kind` from `start` on (as envs.sensors does)."""
    r = readings.copy()
    c = SENSOR_CHANNELS.index(channel)
    on = t >= start
    first = int(np.argmax(on))
    rng = np.random.default_rng(seed)
    unit = {"decel": 1.0, "torque_1": 400.0, "torque_2": 400.0}.get(channel, 1.0)
    if kind == "dead":
        r[on, c] = 0.0
    elif kind == "stuck":
        r[on, c] = r[first - 1, c]
    elif kind == "drift":
        r[on, c] += {"decel": 0.2, "torque_1": 200.0, "torque_2": 200.0}.get(channel, 0.3) \
            * (t[on] - start)
    elif kind == "intermittent":  # a spike on every third sample
        spikes = on & (np.arange(len(t)) % 3 == 0)
        r[spikes, c] += unit * np.where(rng.random(spikes.sum()) < 0.5, -1.0, 1.0)
    elif kind == "noisy":
        sigma = {"decel": 0.04, "torque_1": 80.0, "torque_2": 80.0}.get(channel, 0.2)
        r[on, c] += sigma * rng.standard_normal(on.sum())
    return r


def _observations(readings: np.ndarray, t: np.ndarray, mass_t: float = 60.0,
                  slope: float = 20.0) -> np.ndarray:
    obs = np.zeros((len(t), len(SENSOR_OBS_NAMES)), np.float32)
    for c, name in enumerate(SENSOR_CHANNELS):
        obs[:, IDX[name]] = readings[:, c] / OBS_SCALE[name]
    obs[:, IDX["time"]] = t / OBS_SCALE["time"]
    obs[:, IDX["mass"]] = mass_t / OBS_SCALE["mass"]
    obs[:, IDX["slope"]] = slope / OBS_SCALE["slope"]
    obs[:, IDX["device_available"]] = 1.0
    # the magnet, commanded down from the start, lowers in 0.8 s (the datasheet's drives)
    lowering = np.clip(t / 0.8, 0.0, 1.0)
    obs[:, IDX["magnet_lowering"]] = lowering
    obs[:, IDX["magnet_on_rail"]] = (lowering >= 1.0).astype(np.float32)
    return obs


def _supervise(obs: np.ndarray, inner=None) -> tuple[SV.Supervisor, np.ndarray]:
    sup = SV.Supervisor(inner or Constant())
    acts = []
    for j, o in enumerate(obs):
        a, _ = sup.predict(o, episode_start=np.array([j == 0]))
        acts.append(a)
    return sup, np.array(acts)


def _supervise_bound(sup: SV.Supervisor, obs: np.ndarray) -> tuple[SV.Supervisor, np.ndarray]:
    """The actions of `sup` (already bound) on the stream `obs`."""
    acts = [sup.predict(o, episode_start=np.array([j == 0]))[0] for j, o in enumerate(obs)]
    return sup, np.array(acts)


def test_a_healthy_stream_isolates_nothing():
    for seed in range(5):
        readings, t = _stream(seed=seed)
        sup, _ = _supervise(_observations(readings, t))
        d = sup.diagnostics()
        assert d["isolated"] == {} and d["fallback_s"] is None and d["timer_s"] == 0.0


#: what the checks must isolate on the hand-made streams (the accelerometer's spikes and
#: noise are left to the controller: they average out within a control step's reading)
DETECTED = [(c, k) for c in SENSOR_CHANNELS for k in ("dead", "stuck", "drift", "intermittent",
                                                      "noisy")
            if not (c == "decel" and k in ("intermittent", "noisy"))]


@pytest.mark.parametrize("channel, kind", DETECTED)
def test_each_fault_kind_is_isolated(channel, kind):
    readings, t = _stream()
    sup, _ = _supervise(_observations(_fail(readings, t, channel, kind), t))
    d = sup.diagnostics()
    iso = d["isolated"]
    if channel.startswith("torque") and channel not in iso:
        # a torque feedback's mismatch that the deceleration cannot decide is the actuator's
        # (never masked): its axle's drive is reported, nothing is isolated
        axle = "axle_" + channel[-1]
        assert iso == {} and list(d["actuators"]) == [axle], d
        iso = {channel: d["actuators"][axle]}
    assert list(iso) == [channel], iso
    if not channel.startswith("torque"):
        assert d["actuators"] == {}, d
    delay = iso[channel]["t_s"] - 1.0
    assert delay >= 0.0
    if kind in ("dead", "stuck"):
        assert delay <= 0.5 + 1e-9, iso


@pytest.mark.parametrize("channel", ["wheel_speed_11", "speed", "decel", "torque_2"])
def test_an_isolated_channel_reads_its_stand_in(channel):
    readings, t = _stream()
    obs = _observations(_fail(readings, t, channel, "dead"), t)
    core = SV.SupervisorCore()
    seen = []
    for j, o in enumerate(obs):
        seen.append(core.repair(o[None], np.array([j == 0]))[0])
        core.protect(Constant().predict(o[None])[0])
    seen = np.array(seen)
    i = IDX[channel]
    late = t > 1.6
    truth = _observations(readings, t)[late, i]
    assert np.all(seen[late, i] != 0.0)
    assert np.abs(seen[late, i] - truth).max() < {"decel": 0.1, "torque_2": 0.05}.get(channel, 0.05)


def test_the_safety_timer_restores_the_fallback_torque():
    readings, t = _stream(n=50, decel=0.05)  # a train still fast after 5 s
    obs = _observations(readings, t)
    sup, acts = _supervise(obs, inner=Constant(0.0))  # a controller that lets go
    restored = fallback_torque(60.0, 20.0, True)
    torque = (acts[:, 0] + 1.0) * 0.5 * 2000.0
    limit = SV.default_settings()["timer_s"]
    held = t < limit - 1e-9
    assert np.all(torque[held] == 0.0)
    assert torque[t > limit + DT + 1e-9] == pytest.approx(restored, rel=1e-5)
    assert sup.diagnostics()["timer_s"] > 0.0
    _, acts_strong = _supervise(obs, inner=Constant(1500.0))  # above the floor: untouched
    assert np.allclose((acts_strong[:, 0] + 1.0) * 1000.0, 1500.0, rtol=1e-5)


def test_too_few_healthy_channels_start_the_fallback():
    """Both wheel sensors of an axle dead: the fallback mode starts, and from then on the
    supervisor brakes with the fallback's slide-release torque (it ran on every step before,
    following the torque applied), the magnet down; before, the controller's torque."""
    readings, t = _stream()
    r = _fail(_fail(readings, t, "wheel_speed_21", "dead"), t, "wheel_speed_22", "dead")
    sup = SV.Supervisor(Constant(0.0))
    acts, fb = [], []
    for j, o in enumerate(_observations(r, t)):
        acts.append(sup.predict(o, episode_start=np.array([j == 0]))[0])
        fb.append(sup.core._fb_cmd[0].copy())
    acts, fb = np.array(acts), np.array(fb)
    d = sup.diagnostics()
    assert d["fallback_s"] is not None and 1.0 <= d["fallback_s"] <= 1.5
    after = t > d["fallback_s"] - 1e-9
    torque = (acts[:, :2] + 1.0) * 1000.0
    np.testing.assert_allclose(torque[after], fb[after], atol=0.1)
    assert np.all(torque[~after] == 0.0)  # the controller's (below the timer's 2 s)
    assert np.all(acts[after, 2] == 1.0)  # the magnet down
    # the axle without wheel sensors brakes no harder than the other one
    assert np.all(torque[after, 1] <= torque[after, 0] + 1e-3)


def test_the_fallback_stops_a_worst_case_train_without_lock_up():
    """A heavy train on the steepest slope of the dirty rail, both wheel sensors of an axle
    dead from the start: the fallback program stops it within 40 m, its wheels rolling."""
    from train.evaluation import make_env, run_episode

    cfg = {"mass_t": 40.0, "slope_permille": 50.0, "rail": "dirty", "speed_m_s": 3.0,
           "device_available": True}
    dead = [{"channel": c, "kind": "dead", "start_s": 0.0} for c in ("wheel_speed_21",
                                                                     "wheel_speed_22")]
    pol = load_policy("slip")
    env = make_env(cfg, **{**pol.env_kwargs, "sensor_faults": dead})
    ep, _ = run_episode(pol, env, 0)
    assert pol.diagnostics()["fallback_s"] is not None
    assert ep.success and ep.lock_time_share == 0.0 and ep.stop_distance_m <= 40.0


def test_the_fallback_torque_is_below_the_lock_threshold_between_the_grid_points():
    for mass, slope, dev in ((37.0, 23.0, True), (130.0, 45.0, False)):
        assert fallback_torque(mass, slope, dev) < lock_threshold(mass, slope, dev)


def test_specs_put_controllers_under_the_supervisor_or_take_them_out():
    assert parse_spec("slip").supervised and not parse_spec("slip-bare").supervised
    assert parse_spec("slip-bare").label == "slip-bare"
    assert parse_spec("default").supervised and not parse_spec("default-bare").supervised
    assert parse_spec("bare:slip").label == "slip-bare"
    assert isinstance(load_policy("slip"), SV.Supervisor)
    assert not isinstance(load_policy("slip-bare"), SV.Supervisor)
    with pytest.raises(ValueError, match="oracle"):
        parse_spec("supervised:oracle")
    with pytest.raises(ValueError, match="sensors"):
        SV.Supervisor(type("Full", (), {"env_kwargs": {"observation": "full"},
                                        "predict": lambda *a, **k: None})())
    with pytest.raises(ValueError, match="16 entries"):
        load_policy("slip").predict(np.zeros(25, np.float32))
    with pytest.raises(ValueError, match="timer_s"):
        SV.Supervisor(Constant(), settings={"timer_s": -1.0})


# ---------------------------------------------------------------------------
# configured from the datasheet, never from a case's draws or the simulator
# ---------------------------------------------------------------------------
#: sensors drawn far from their datasheet values, as the benchmark's stress suite draws them
STRESSED = {"radar_period_s": 0.2, "latency_s": 0.03, "radar_noise_m_s": 0.05,
            "radar_min_speed_m_s": 0.3, "wheel_noise_m_s": 0.0, "wheel_jitter": 0.0,
            "torque_noise_nm": 0.0, "accel_noise_m_s2": 0.0}


def _sensors_env(scenario="paper-stage2", sensors=None, seed=0):
    from train.evaluation import make_env

    kw = {"observation": "sensors", "per_axle": True}
    if sensors is not None:
        kw["sensors"] = sensors
    env = make_env(scenario, **kw)
    obs, _ = env.reset(seed=seed)
    return env, obs


def test_the_supervisor_is_configured_from_the_datasheet_whatever_the_cases_sensors():
    datasheet = SV.SupervisorCore().default
    for sensors in (STRESSED, {"radar_period_s": 0.02, "latency_s": 0.0, "radar_noise_m_s": 0.0}):
        env, obs = _sensors_env(sensors=sensors)
        drawn = env.unwrapped.config.sensor_settings
        assert all(drawn[k] == v for k, v in sensors.items())  # the env has these sensors
        sup = load_policy("slip", env)
        np.testing.assert_array_equal(sup.core.default, datasheet)
        sup.predict(obs, episode_start=np.array([True]))
        np.testing.assert_array_equal(sup.core.P, datasheet[None])
        env.close()
    # the type's range: the slowest radar, the largest latency and noise it allows
    worst = {k: (p.typical[1] if p.harsh == "hi" else p.typical[0])
             for k, p in SENSOR_PARAMETERS.items()}
    assert datasheet[SV.P_RPERIOD] == worst["radar_period_s"] == 0.2
    assert datasheet[SV.P_LAT] == worst["latency_s"]
    assert datasheet[SV.P_RMIN] == worst["radar_min_speed_m_s"]
    assert datasheet[SV.P_RNOISE] == worst["radar_noise_m_s"]
    assert datasheet[SV.P_WNOISE] == worst["wheel_noise_m_s"]
    assert np.all(datasheet[SV.P_FREEZE_ON:] == 1.0)  # every channel of the datasheet is noisy


def _radar_at_period(period_steps: int, stuck_from: float | None = None, n: int = 40
                     ) -> tuple[np.ndarray, np.ndarray]:
    """A healthy stream whose radar updates every `period_steps` control steps (held
    between), frozen from `stuck_from` on."""
    readings, t = _stream(n=n)
    r = readings.copy()
    for j in range(n):
        r[j, 4] = readings[j - j % period_steps, 4]
    if stuck_from is not None:
        on = t >= stuck_from
        r[on, 4] = r[int(np.argmax(on)) - 1, 4]
    return r, t


def test_the_radars_update_period_is_measured_from_its_readings():
    """A radar updating every other step (0.2 s, the type's slowest) repeats each reading
    once: no false alarm; frozen from 1 s, it and a radar updating every step are isolated
    within 0.5 s."""
    slow, t = _radar_at_period(2)
    sup, _ = _supervise(_observations(slow, t))
    assert sup.diagnostics()["isolated"] == {}
    delays = {}
    for steps in (1, 2):
        r, t = _radar_at_period(steps, stuck_from=1.0)
        sup, _ = _supervise(_observations(r, t))
        iso = sup.diagnostics()["isolated"]
        assert list(iso) == ["speed"] and iso["speed"]["reason"] == "frozen", iso
        delays[steps] = iso["speed"]["t_s"] - 1.0
    assert all(0.0 <= d <= 0.5 + 1e-6 for d in delays.values()), delays


def test_a_radar_dropout_of_two_updates_is_bridged_and_a_dead_radar_isolated():
    readings, t = _radar_at_period(2)
    gap = readings.copy()
    gap[(t >= 2.0) & (t < 2.35), 4] = 0.0  # two updates lost
    sup, _ = _supervise(_observations(gap, t))
    assert sup.diagnostics()["isolated"] == {}
    dead = readings.copy()
    dead[t >= 2.0, 4] = 0.0
    sup, _ = _supervise(_observations(dead, t))
    iso = sup.diagnostics()["isolated"]
    assert list(iso) == ["speed"] and iso["speed"]["reason"] == "no-echo", iso


def test_the_training_loops_supervisor_is_configured_from_the_datasheet():
    """The learned controller's training loop, on an env that draws its sensors per episode:
    every train's supervisor row is the datasheet's."""
    from agents.learned import TrainingSignals
    from train.vec_envs import make_vec

    kw = {"observation": "sensors", "per_axle": True,
          "sensor_randomization": {"radar_period_s": (0.1, 0.2), "latency_s": (0.0, 0.03)}}
    venv = make_vec(2, None, 0, kw, "slip-setpoint", None, TrainingSignals(supervised=True))
    try:
        venv.reset()
        for _ in range(3):
            venv.step(np.zeros((2, 2), np.float32))
        wrapper = venv
        while not hasattr(wrapper, "supervisor"):
            wrapper = wrapper.venv
        np.testing.assert_array_equal(wrapper.supervisor.P,
                                      np.tile(SV.SupervisorCore().default, (2, 1)))
    finally:
        venv.close()


@pytest.mark.parametrize("spec", ["slip", "constant"])
def test_the_supervised_actions_depend_on_the_observations_only(spec):
    """Bound to two envs whose truth differs (mass, slope, rail, speed, sensors), the
    supervised controller gives the same actions for the same observations."""
    heavy = {"mass_t": 120.0, "slope_permille": 40.0, "rail": "wet", "speed_m_s": 4.0,
             "device_available": True}
    env_a, first = _sensors_env("paper-stage2", sensors=STRESSED, seed=3)
    env_b, _ = _sensors_env(heavy, seed=4)
    obs = [first]
    for _ in range(39):
        o, *_ = env_a.step(np.array([0.2, 0.2, 1.0], np.float32))
        obs.append(o)
    acts = []
    for env in (env_a, env_b):
        pol = load_policy("slip") if spec == "slip" else SV.Supervisor(Constant(300.0))
        pol.bind(env)
        pol.reset()
        acts.append(np.array([pol.predict(o, episode_start=np.array([j == 0]))[0]
                              for j, o in enumerate(obs)]))
    env_a.close()
    env_b.close()
    np.testing.assert_array_equal(acts[0], acts[1])


def test_the_fallback_program_is_chosen_from_the_observed_mass_and_slope():
    """The fallback torque the timer restores follows the mass and slope the observation
    reads (a locomotive's consist entry and route map), whatever env the supervisor is bound
    to."""
    readings, t = _stream(n=40, decel=0.05)
    env, _ = _sensors_env({"mass_t": 150.0, "slope_permille": 5.0})  # another truth
    for mass, slope in ((40.0, 10.0), (120.0, 35.0)):
        sup = SV.Supervisor(Constant(0.0)).bind(env)
        _, acts = _supervise_bound(sup, _observations(readings, t, mass_t=mass, slope=slope))
        torque = (acts[-1, 0] + 1.0) * 0.5 * 2000.0
        assert torque == pytest.approx(fallback_torque(mass, slope, True), rel=1e-5)
    env.close()



# ---------------------------------------------------------------------------
# low speed and the end of the brake
# ---------------------------------------------------------------------------
def test_the_first_observation_is_checked_a_dead_radar_stands_in_from_the_wheels():
    """A radar dead from t = 0: the first observation the controller reads carries the
    wheels' speed, and the slip controller's ground-speed calibration ends near 1 (not the
    bias a 0 in its sums gives)."""
    from agents.slip import SlipController

    readings, t = _stream(slip=0.0)
    dead = _fail(readings, t, "speed", "dead", start=0.0)
    obs = _observations(dead, t)
    core = SV.SupervisorCore()
    first = core.repair(obs[:1], np.array([True]))[0]
    assert first[IDX["speed"]] * OBS_SCALE["speed"] == pytest.approx(readings[0, :4].mean(),
                                                                      abs=0.1)
    inner = SlipController()
    sup = SV.Supervisor(inner)
    _supervise_bound(sup, obs[:10])
    st = inner._state
    gain = st["ws_sum"][0].mean() / st["v_sum"][0]
    assert gain == pytest.approx(1.0, abs=0.02)
    healthy = _observations(readings, t)
    assert np.array_equal(SV.SupervisorCore().repair(healthy[:1], np.array([True])),
                          healthy[:1])  # a healthy first observation is left alone


def test_the_timer_does_not_restore_torque_on_a_sliding_axle():
    """A controller that holds both axles below the timer's floor while their wheels read
    30 % below the train (a real slide on a rail worse than the worst named one): the timer
    restores nothing; with the wheels rolling it does."""
    low = 0.4 * fallback_torque(60.0, 20.0, True)  # below the floor, above "idle"
    for slip, restored in ((0.3, False), (0.0, True)):
        readings, t = _stream(n=50, decel=0.05, slip=slip, command_nm=low, slide_from=1.0)
        sup, acts = _supervise(_observations(readings, t), inner=Constant(low))
        torque = (acts[:, :2] + 1.0) * 0.5 * 2000.0
        if not restored:  # (restored, the stream's torque feedback does not follow)
            assert sup.diagnostics()["isolated"] == {}
        assert (torque[-1, 0] > low + 1.0) == restored
        assert (sup.diagnostics()["timer_s"] > 0.0) == restored


def test_the_timer_runs_down_to_standstill():
    """A train at 0.3 m/s, rolling, its controller letting go: the timer restores the
    fallback torque below the former 0.5 m/s limit."""
    readings, t = _stream(n=40, v0=0.3, decel=0.0)
    sup, acts = _supervise(_observations(readings, t), inner=Constant(0.0))
    torque = (acts[:, 0] + 1.0) * 0.5 * 2000.0
    assert torque[-1] > 0.0 and sup.diagnostics()["timer_s"] > 0.0


def test_the_creep_guard_raises_the_torque_of_a_train_that_stops_slowing():
    """Slow (0.6 m/s) and not slowing down for longer than creep_s, under a controller that
    keeps a torque above the timer's floor: the guard raises it; a train that slows keeps
    the controller's torque."""
    hold = 0.9 * fallback_torque(60.0, 20.0, True)
    readings, t = _stream(n=60, v0=0.6, decel=0.0)
    sup, acts = _supervise(_observations(readings, t), inner=Constant(hold))
    torque = (acts[:, 0] + 1.0) * 0.5 * 2000.0
    start = SV.default_settings()["creep_s"] + 1.5  # the 1 s slope settles first
    assert np.all(torque[t < 1.0] == pytest.approx(hold, rel=1e-5))
    assert torque[-1] > hold + 100.0 and np.all(np.diff(torque[t > start]) >= 0.0)
    slowing, t = _stream(n=15, v0=0.6, decel=0.4)
    _, acts = _supervise(_observations(slowing, t), inner=Constant(hold))
    assert np.allclose((acts[:, 0] + 1.0) * 1000.0, hold, rtol=1e-5)
