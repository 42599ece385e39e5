"""The sensor model and sensor faults of the `sensors` observation (envs/sensors.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from envs.physics.measure import MI
from envs.registration import ENV_ID
from envs.sensors import (CHANNEL_NOISE, FAULT_KINDS, IDEAL, SENSOR_CHANNELS, SENSOR_PARAMETERS,
                          kind_channels, make_fault, sensor_settings)

IDX = {c: SENSOR_OBS_NAMES.index(c) for c in SENSOR_CHANNELS}
ACTION = np.array([-0.2, -0.2, 1.0], np.float32)  # 800 N m per wheel, magnet down


def _run(seed: int = 0, steps: int = 40, scenario: str = "slope-20", **kw) -> tuple:
    """Physical readings of every sensor channel (steps + 1, 8), the true measurements and
    the infos of one open-loop episode (a fixed action, so the plant does not depend on the
    readings)."""
    env = gym.make(ENV_ID, scenario=scenario, observation="sensors", per_axle=True, **kw)
    obs, info = env.reset(seed=seed)
    reads, meas, infos = [obs], [env.unwrapped.sim.measurements.copy()], [info]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(ACTION)
        reads.append(obs)
        meas.append(env.unwrapped.sim.measurements.copy())
        infos.append(info)
        if term or trunc:
            break
    r = np.array(reads)
    phys = np.column_stack([r[:, IDX[c]] * OBS_SCALE[c] for c in SENSOR_CHANNELS])
    return phys, np.array(meas), infos


def test_the_same_seed_gives_the_same_readings_and_another_seed_other_ones():
    a, _, _ = _run(seed=3)
    b, _, _ = _run(seed=3)
    c, _, _ = _run(seed=4)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_the_readings_follow_the_truth_within_the_sensor_errors():
    phys, meas, _ = _run(seed=1, steps=30)
    v = meas[:, MI["v"]]
    ws = meas[:, MI["wheel_speed_11"]:MI["wheel_speed_11"] + 4]
    # wheels: diameter error within 1 %, the M/T mean over 20 ms, noise 0.02 m/s
    assert np.abs(phys[5:, :4] - ws[5:]).max() < 0.1
    assert np.abs(phys[5:, :4] - ws[5:]).mean() < 0.05
    radar = phys[:, 4]
    assert np.abs(radar[5:] / v[5:] - 1.0).mean() < 0.03
    torque = meas[:, MI["torque_1"]:MI["torque_1"] + 2]
    assert np.abs(phys[:, 6:] - torque).max() < 60.0  # noise 8 N m, latency 10 ms of a ramp


def test_ideal_sensors_read_the_truth():
    phys, meas, _ = _run(seed=1, steps=10, sensors=IDEAL)
    assert np.allclose(phys[:, :4], meas[:, MI["wheel_speed_11"]:MI["wheel_speed_11"] + 4],
                       rtol=1e-5)
    assert np.allclose(phys[:, 4], meas[:, MI["v"]], rtol=1e-5)


def test_the_legacy_settings_map_onto_the_model():
    s = sensor_settings(sensor_noise=0.01, speed_sensor_bias=0.02)
    assert s["wheel_noise_m_s"] == s["radar_noise_m_s"] == pytest.approx(0.05)
    assert s["accel_noise_m_s2"] == pytest.approx(0.01)
    assert s["torque_noise_nm"] == pytest.approx(20.0)
    assert s["radar_bias"] == 0.02
    exact = {**{k: 0.0 for k in IDEAL}, "radar_bias": 0.05}
    phys, meas, _ = _run(seed=0, steps=10, sensors={**exact, "radar_period_s": 0.001})
    assert phys[3:, 4] == pytest.approx(1.05 * meas[3:, MI["v"]], rel=2e-3)


def test_worn_wheels_scale_each_axle_and_the_two_wheels_of_an_axle_alike():
    only = {**IDEAL, "wheel_diameter_error": 0.03}
    phys, meas, _ = _run(seed=5, steps=10, sensors=only)
    ws = meas[:, MI["wheel_speed_11"]:MI["wheel_speed_11"] + 4]
    ratio = phys[3:, :4] / ws[3:]
    axle1, axle2 = ratio[:, 0], ratio[:, 2]
    assert np.allclose(ratio[:, 0], ratio[:, 1], rtol=2e-3)
    assert np.allclose(ratio[:, 2], ratio[:, 3], rtol=2e-3)
    assert np.all(np.abs(ratio - 1.0) < 0.031)
    assert abs(np.mean(axle1) - np.mean(axle2)) > 1e-4  # two draws


def test_phonic_wheel_quantisation_grows_as_the_speed_falls():
    """M/T with few teeth and a short window: at speed the reading is the mean speed over
    the edges in the window; slower than a tooth per window it can only bound the speed."""
    coarse = {**IDEAL, "wheel_teeth": 20, "wheel_window_s": 0.01}
    phys, meas, _ = _run(seed=0, steps=400, scenario="paper-stage2", sensors=coarse)
    ws = meas[:, MI["wheel_speed_11"]]
    err = np.abs(phys[:, 0] - ws)
    fast, slow = (ws > 2.0), (ws > 0.05) & (ws < 0.4)
    assert fast.sum() > 10 and slow.sum() > 3
    assert err[fast].mean() < 0.03 < err[slow].mean()


def test_the_radar_reads_zero_near_standstill_and_holds_between_updates():
    slow_radar = {**IDEAL, "radar_period_s": 0.3, "radar_min_speed_m_s": 0.5}
    phys, meas, _ = _run(seed=0, steps=400, scenario="paper-stage2", sensors=slow_radar)
    radar, v = phys[:, 4], meas[:, MI["v"]]
    # a 0.3 s update period: the reading changes at most every third sample
    changes = np.flatnonzero(np.diff(radar[:int(np.argmax(v < 0.6))]) != 0.0)
    assert len(changes) > 5 and np.diff(changes).min() >= 2
    assert np.all(radar[v < 0.45] == 0.0) and np.all(radar[v > 0.8] > 0.0)


def test_latency_delays_the_torque_feedback():
    late = {**IDEAL, "latency_s": 0.05}
    phys, meas, _ = _run(seed=0, steps=5, sensors=late)
    torque = meas[:, MI["torque_1"]]
    # half a step late on a ramp: the mean of this sample and the last
    assert phys[2:, 6] == pytest.approx(0.5 * (torque[2:] + torque[1:-1]), rel=1e-6)


@pytest.mark.parametrize("channel", ["wheel_speed_12", "speed", "decel", "torque_2"])
@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_each_fault_kind_acts_on_its_channel_only_from_its_start(kind, channel):
    start = 1.0
    fault = {"channel": channel, "kind": kind, "start_s": start}
    if channel not in kind_channels(kind):  # scale: the speeds only
        with pytest.raises(ValueError, match=f"{kind}.*{channel}"):
            make_fault(fault)
        return
    healthy, meas, _ = _run(seed=2, steps=30)
    faulty, meas_f, infos = _run(seed=2, steps=30, sensor_faults=[fault])
    assert np.array_equal(meas, meas_f)  # the plant is untouched
    c = SENSOR_CHANNELS.index(channel)
    others = [j for j in range(len(SENSOR_CHANNELS)) if j != c]
    assert np.array_equal(faulty[:, others], healthy[:, others])
    t = np.array([i["time_s"] for i in infos])
    before, after = t < start - 1e-9, t >= start - 1e-9
    assert np.array_equal(faulty[before, c], healthy[before, c])
    f, h = faulty[after, c], healthy[after, c]
    if kind == "dead":
        assert np.all(f == 0.0)
    elif kind == "stuck":
        assert np.all(f == faulty[before, c][-1]) and np.std(h) > 0
    elif kind == "drift":
        rate = make_fault(fault).params["rate"]
        assert f - h == pytest.approx(rate * (t[after] - start), abs=1e-4 * max(1, abs(rate)))
    elif kind == "intermittent":  # spikes of +-magnitude on about a fifth of the samples
        mag = make_fault(fault).params["magnitude"]
        d = f - h
        spiked = np.abs(d) > 1e-4 * mag
        assert 0 < spiked.sum() < len(d)
        assert np.abs(np.abs(d[spiked]) - mag) == pytest.approx(0.0, abs=1e-3 * mag)
    elif kind == "noisy":  # white noise of ten times the channel's normal noise on top
        sigma = 10.0 * SENSOR_PARAMETERS[CHANNEL_NOISE[channel]].default
        assert 0.5 * sigma < np.std(f - h) < 2.0 * sigma
    else:  # scale: the default factor 1.1
        assert np.any(h > 0.5)
        assert f == pytest.approx(1.1 * h, rel=1e-5, abs=1e-6)
    active = [i["sensor_faults"] for i in infos]
    assert all(a == [] for a, b in zip(active, before) if b)
    assert all(a and a[0]["channel"] == channel and a[0]["kind"] == kind
               for a, b in zip(active, after) if b)


def test_intermittent_dropouts_read_zero():
    fault = {"channel": "wheel_speed_21", "kind": "intermittent", "mode": "dropouts",
             "rate": 0.5, "start_s": 0.5}
    faulty, _, _ = _run(seed=7, steps=30, sensor_faults=[fault])
    healthy, _, _ = _run(seed=7, steps=30)
    c = SENSOR_CHANNELS.index("wheel_speed_21")
    late = faulty[6:, c]
    assert np.all((late == 0.0) | (late == healthy[6:, c])) and np.any(late == 0.0)


@pytest.mark.parametrize("fault, match", [
    ({"channel": "wheel_speed_99", "kind": "dead"}, "wheel_speed_99"),
    ({"channel": "speed", "kind": "melted"}, "melted"),
    ({"channel": "speed", "kind": "dead", "start_s": -1.0}, "start_s"),
    ({"channel": "speed", "kind": "noisy", "factor": 0.5}, "factor"),
    ({"channel": "speed", "kind": "intermittent", "rate": 1.5}, "rate"),
    ({"channel": "speed", "kind": "intermittent", "mode": "sometimes"}, "sometimes"),
    ({"channel": "speed", "kind": "dead", "rate": 1.0}, "rate"),
    ({"channel": "speed", "kind": "drift", "rate": float("nan")}, "rate"),
])
def test_bad_faults_are_refused_by_name(fault, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, observation="sensors", sensor_faults=[fault])


def test_a_fault_on_a_channel_the_observation_lacks_is_refused():
    with pytest.raises(ValueError, match="wheel_speed_11.*not in this observation"):
        gym.make(ENV_ID, observation="full", sensor_faults=[{"channel": "wheel_speed_11",
                                                              "kind": "dead"}])


@pytest.mark.parametrize("sensors, match", [
    ({"wheel_teeth": 2}, "wheel_teeth"), ({"wheel_teeth": 80.5}, "wheel_teeth"),
    ({"latency_s": 0.5}, "latency_s"), ({"radar_dropout": -0.1}, "radar_dropout"),
    ({"laser": 1.0}, "laser"), ({"radar_noise_m_s": "loud"}, "radar_noise_m_s")])
def test_bad_sensor_settings_are_refused_by_name(sensors, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, observation="sensors", sensors=sensors)


def test_every_parameter_has_a_default_inside_its_ranges():
    for name, p in SENSOR_PARAMETERS.items():
        assert p.valid[0] <= p.typical[0] <= p.default <= p.typical[1] <= p.valid[1] or \
            name == "radar_bias", name
        assert p.unit and p.source and p.meaning and p.harsh in ("hi", "lo")


def test_random_faults_and_sensor_draws_are_seeded_and_off_by_default():
    env = gym.make(ENV_ID, observation="sensors", per_axle=True,
                   fault_randomization={"start_s": (0.0, 0.0)},
                   sensor_randomization={"latency_s": (0.0, 0.03), "wheel_teeth": (40, 120)})
    seen = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        assert len(info["sensor_faults"]) == 1
        f = info["sensor_faults"][0]
        seen.add((f["channel"], f["kind"]))
        core = env.unwrapped.core
        assert core.faults[0][0].as_dict() == f
    assert len(seen) > 5
    _, a = env.reset(seed=3)
    _, b = env.reset(seed=3)
    assert a["sensor_faults"] == b["sensor_faults"]
    plain = gym.make(ENV_ID, observation="sensors")
    for seed in range(5):
        assert plain.reset(seed=seed)[1]["sensor_faults"] == []
    with pytest.raises(ValueError, match="probability"):
        gym.make(ENV_ID, observation="sensors", fault_randomization={"probability": 2.0})
    with pytest.raises(ValueError, match="latency_s"):
        gym.make(ENV_ID, observation="sensors", sensor_randomization={"latency_s": (0.0, 0.5)})


def test_the_batched_env_reports_each_trains_faults():
    venv = gym.make_vec(ENV_ID, num_envs=3, observation="sensors",
                        fault_randomization={"probability": 1.0, "start_s": (0.0, 0.0)})
    _, infos = venv.reset(seed=0)
    assert len(infos["sensor_faults"]) == 3
    assert all(len(f) == 1 for f in infos["sensor_faults"])


# -- slow drifts, scale, common cause ----------------------------------------------------------
@pytest.mark.parametrize("rate", [0.01, -0.01, 0.05, -0.05])
def test_slow_drifts_of_either_sign(rate):
    healthy, _, _ = _run(seed=2, steps=30)
    faulty, _, infos = _run(seed=2, steps=30, sensor_faults=[
        {"channel": "speed", "kind": "drift", "rate": rate, "start_s": 0.5}])
    t = np.array([i["time_s"] for i in infos])
    after = t >= 0.5 - 1e-9
    d = faulty[after, 4] - healthy[after, 4]
    assert d == pytest.approx(rate * (t[after] - 0.5), abs=1e-5)
    assert infos[-1]["sensor_faults"][0]["rate"] == rate


def test_a_scaled_radar_reads_its_factor_times_the_healthy_one():
    healthy, _, _ = _run(seed=1, steps=30)
    faulty, _, infos = _run(seed=1, steps=30, sensor_faults=[
        {"channel": "speed", "kind": "scale", "factor": 0.88, "start_s": 1.0}])
    t = np.array([i["time_s"] for i in infos])
    after = t >= 1.0 - 1e-9
    assert faulty[after, 4] == pytest.approx(0.88 * healthy[after, 4], rel=1e-5)
    assert np.array_equal(faulty[~after], healthy[~after])


@pytest.mark.parametrize("channel", ["axle_2_wheels", ["wheel_speed_21", "wheel_speed_22"]])
def test_a_common_cause_fault_acts_on_every_channel_of_its_group(channel):
    healthy, _, _ = _run(seed=2, steps=30)
    faulty, _, infos = _run(seed=2, steps=30, sensor_faults=[
        {"channel": channel, "kind": "drift", "rate": -0.05, "start_s": 1.0}])
    t = np.array([i["time_s"] for i in infos])
    after = t >= 1.0 - 1e-9
    for c in ("wheel_speed_21", "wheel_speed_22"):
        j = SENSOR_CHANNELS.index(c)
        assert faulty[after, j] - healthy[after, j] == pytest.approx(
            -0.05 * (t[after] - 1.0), abs=1e-5)
    others = [SENSOR_CHANNELS.index(c) for c in SENSOR_CHANNELS if not c.startswith("wheel_speed_2")]
    assert np.array_equal(faulty[:, others], healthy[:, others])
    f = infos[-1]["sensor_faults"]
    assert len(f) == 1 and f[0]["channels"] == ["wheel_speed_21", "wheel_speed_22"]
    assert make_fault(f[0]).as_dict() == f[0]  # the info round-trips


def test_a_group_of_mixed_units_takes_each_units_default_and_shares_its_draws():
    f = make_fault({"channel": "speed+decel", "kind": "drift"})
    assert f.params["rate"] == {"speed": 0.3, "decel": 0.2}
    faulty, _, infos = _run(seed=3, steps=30, sensor_faults=[
        {"channel": "speed+decel", "kind": "intermittent", "mode": "dropouts", "rate": 0.5}])
    lost = faulty[1:, [4, 5]] == 0.0
    assert lost.any() and np.array_equal(lost[:, 0], lost[:, 1])  # one cause, both at once
    assert infos[-1]["sensor_faults"][0]["channels"] == ["speed", "decel"]


def test_two_sensor_faults_at_once():
    healthy, _, _ = _run(seed=2, steps=30)
    faulty, _, infos = _run(seed=2, steps=30, sensor_faults=[
        {"channel": "wheel_speed_11", "kind": "dead", "start_s": 0.5},
        {"channel": "speed", "kind": "scale", "factor": 1.15, "start_s": 1.0}])
    assert np.all(faulty[6:, 0] == 0.0)
    assert faulty[11:, 4] == pytest.approx(1.15 * healthy[11:, 4], rel=1e-5)
    assert [f["channel"] for f in infos[-1]["sensor_faults"]] == ["wheel_speed_11", "speed"]


@pytest.mark.parametrize("fault, match", [
    ({"channel": "decel", "kind": "scale"}, "scale.*decel"),
    ({"channel": "speed", "kind": "scale", "factor": 3.0}, "factor.*3.0"),
    ({"channel": "axle_3_wheels", "kind": "dead"}, "axle_3_wheels"),
    ({"channel": ["speed", "speed"], "kind": "dead"}, "distinct"),
    ({"channel": ["speed", "radar_2"], "kind": "dead"}, "radar_2"),
    ({"channel": [], "kind": "dead"}, "distinct"),
    ({"channel": "axle_1_wheels", "kind": "dead", "channels": ["speed"]}, "do not match"),
    ({"channel": "speed+decel", "kind": "drift", "rate": {"speed": 0.1}}, "per channel"),
    ({"channel": "speed+decel", "kind": "drift", "rate": {"speed": 0.1, "decel": "x"}},
     "decel"),
])
def test_bad_group_and_scale_faults_are_refused_by_name(fault, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, observation="sensors", sensor_faults=[fault])


def test_at_most_eight_faulted_channels():
    four = [{"channel": SENSOR_CHANNELS[:3], "kind": "dead"}] * 3
    with pytest.raises(ValueError, match="at most 8 channels.*9"):
        gym.make(ENV_ID, observation="sensors", sensor_faults=four)


def test_the_fault_tables_are_documented():
    from pathlib import Path

    from envs.sensors import fault_table
    text = (Path(__file__).resolve().parents[1] / "docs" / "parameters.md").read_text()
    assert fault_table() in text


# -- honest sensing: odometry, the route map's slope, the consist's mass -----------------------
def _episode(seed: int, sensors=None, observation="sensors", steps=600, **kw) -> tuple:
    env = gym.make(ENV_ID, scenario="slope-20", observation=observation, per_axle=True,
                   sensors=sensors, **kw)
    obs, info = env.reset(seed=seed)
    names = env.unwrapped.config.obs_names
    out, infos = [obs], [info]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(ACTION)
        out.append(obs)
        infos.append(info)
        if term or trunc:
            break
    obs = np.array(out)
    phys = {n: obs[:, names.index(n)] * OBS_SCALE[n] for n in ("distance", "distance_left",
                                                               "slope", "mass", "decel")}
    return phys, infos


def test_odometry_follows_the_radar_within_a_bounded_error():
    for seed in range(3):
        phys, infos = _episode(seed)
        x = np.array([i["distance_m"] for i in infos])
        assert infos[-1]["stopped"]
        # default sensors: a radar bias within 1 %, and the readings' age (10 ms of latency,
        # half the 50 ms update period) reads up to v0 x that age high while the train slows
        assert np.abs(phys["distance"] - x).max() < 0.01 * x.max() + 3.0 * (0.01 + 0.05) + 0.1
        assert phys["distance_left"] == pytest.approx(40.0 - phys["distance"], abs=1e-4)
        assert np.abs(phys["distance"][1:] - x[1:]).max() > 1e-3  # not the truth


@pytest.mark.parametrize("bias", [0.05, -0.05])
def test_odometry_carries_the_radars_bias(bias):
    sensors = {"radar_bias": bias, "radar_bias_spread": 0.0}
    phys, infos = _episode(0, sensors)
    x = np.array([i["distance_m"] for i in infos])
    assert phys["distance"][-1] / x[-1] == pytest.approx(1.0 + bias, abs=0.01)


def test_a_dead_radar_is_bridged_by_the_fastest_wheel():
    phys, infos = _episode(0, sensor_faults=[{"channel": "speed", "kind": "dead"}])
    x = np.array([i["distance_m"] for i in infos])
    # the wheels brake slightly slower than the train (slip) and carry their diameter errors
    assert abs(phys["distance"][-1] - x[-1]) < 0.05 * x[-1]


def test_the_slope_error_feeds_the_slope_and_the_gravity_compensation():
    only = {**IDEAL, "slope_error_permille": 3.0, "latency_s": 0.0}
    slopes = []
    for seed in range(4):
        phys, _ = _episode(seed, only, steps=20)
        truth, _ = _episode(seed, IDEAL, steps=20)
        e = phys["slope"][0] - 20.0
        assert abs(e) <= 3.0 and np.allclose(phys["slope"], 20.0 + e, atol=1e-4)
        # decel + g slope / 1000 carries no slope error
        assert phys["decel"][1:] + 9.81e-3 * phys["slope"][1:] == pytest.approx(
            truth["decel"][1:] + 9.81e-3 * 20.0, abs=1e-4)
        slopes.append(e)
    assert np.ptp(slopes) > 0.5  # drawn per episode


def test_the_mass_is_the_consist_entry_with_its_error():
    masses = [_episode(seed, steps=1)[0]["mass"][0] for seed in range(6)]
    assert all(abs(m / 58.0 - 1.0) <= 0.02 + 1e-6 for m in masses)  # slope-20: 58 t
    assert np.ptp(masses) > 0.2
    exact = _episode(0, {"mass_error": 0.0}, steps=1)[0]["mass"][0]
    assert exact == pytest.approx(58.0, rel=1e-6)


def test_the_full_observation_keeps_the_truth():
    phys, infos = _episode(0, observation="full", sensors={"mass_error": 0.05,
                                                          "slope_error_permille": 3.0},
                           sensor_faults=[{"channel": "speed", "kind": "dead"}])
    x = np.array([i["distance_m"] for i in infos])
    assert phys["distance"] == pytest.approx(x, abs=1e-4)
    assert np.all(np.abs(phys["slope"] - 20.0) < 1e-4) and np.all(np.abs(phys["mass"] - 58.0) < 1e-4)


# -- random draws ------------------------------------------------------------------------------
def _old_draw(rng: np.random.Generator, spec: dict) -> dict | None:
    """The five-kind draw, written out: what a spec without the new kinds must give."""
    if rng.random() >= spec["probability"]:
        return None
    kind = spec["kinds"][int(rng.integers(len(spec["kinds"])))]
    channel = spec["channels"][int(rng.integers(len(spec["channels"])))]
    start = float(rng.uniform(*spec["start_s"]))
    out = {"channel": channel, "kind": kind, "start_s": start}
    if kind == "drift":
        unit = {"decel": 0.2, "torque_1": 200.0, "torque_2": 200.0}.get(channel, 0.3)
        out["rate"] = unit * (1.0 if rng.random() < 0.5 else -1.0)
    elif kind == "intermittent":
        out["mode"] = ("spikes", "dropouts")[int(rng.integers(2))]
    return out


def test_the_default_random_draws_are_the_five_kinds_draws():
    from envs.sensors import DEFAULT_RANDOM_KINDS, draw_fault, fault_randomization
    spec = fault_randomization({"probability": 0.8, "start_s": (0.0, 4.0)}, SENSOR_CHANNELS)
    assert tuple(spec["kinds"]) == DEFAULT_RANDOM_KINDS
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    for _ in range(200):
        got, want = draw_fault(a, spec, SENSOR_CHANNELS), _old_draw(b, spec)
        assert (got is None and want is None) or got == make_fault(want)


def test_random_draws_of_every_kind_and_group_at_typical_levels():
    from envs.sensors import FAULT_PARAMETERS, draw_fault, fault_randomization
    spec = fault_randomization({"kinds": "all", "levels": "typical",
                                "channels": list(SENSOR_CHANNELS) + ["axle_1_wheels",
                                                                    "speed+decel"]},
                               SENSOR_CHANNELS)
    rng = np.random.default_rng(0)
    kinds, groups, rates = set(), set(), []
    for _ in range(600):
        f = draw_fault(rng, spec, SENSOR_CHANNELS)
        kinds.add(f.kind)
        if not hasattr(f, "channel"):
            continue
        groups.add(f.channel if isinstance(f.channel, str) else tuple(f.channel))
        if f.kind == "scale":
            lo, hi = FAULT_PARAMETERS["scale"]["factor"].typical
            assert lo <= f.params["factor"] <= hi and f.channels[0] in SENSOR_CHANNELS[:5]
        if f.kind == "drift" and f.channel == "speed":
            rates.append(f.params["rate"])
    assert len(kinds) == 13 and {"axle_1_wheels", "speed+decel"} <= groups
    rates = np.array(rates)
    assert rates.min() < 0 < rates.max() and np.abs(rates).min() < 0.03  # slow drifts too
    assert np.all((np.abs(rates) >= 0.01) & (np.abs(rates) <= 0.5))
    with pytest.raises(ValueError, match="scale"):
        fault_randomization({"kinds": ["scale"], "channels": ["decel"]}, SENSOR_CHANNELS)
    with pytest.raises(ValueError, match="levels"):
        fault_randomization({"levels": "huge"}, SENSOR_CHANNELS)


def test_per_row_reset_options_give_each_row_its_sensors_and_faults():
    from envs.config import EnvConfig
    from envs.core import BrakingCore
    core = BrakingCore(EnvConfig(scenario="slope-20", observation="full"), 3)
    assert not core.sensing  # ideal sensors, no fault
    rngs = [np.random.default_rng(k) for k in range(3)]
    core.reset_rows([0, 1, 2], rngs, [
        {"sensor_faults": [{"channel": "speed", "kind": "dead"}]},
        {"actuator_faults": [{"target": "axle_1", "kind": "lost"}], "speed_m_s": 2.0},
        None])
    assert core.sensing
    infos = core.infos()
    assert infos["sensor_faults"][0] == [{"channel": "speed", "kind": "dead", "start_s": 0.0}]
    assert list(infos["sensor_faults"][1:]) == [[], []]
    assert infos["actuator_faults"][1] == [{"target": "axle_1", "kind": "lost", "start_s": 0.0}]
    assert infos["scenario"]["speed_m_s"].tolist() == [3.0, 2.0, 3.0]
    assert core.obs[0, 0] == 0.0 and core.obs[2, 0] == pytest.approx(3.0 / 5.0)
    with pytest.raises(ValueError, match="one entry per row"):
        core.reset_rows([0, 1], rngs[:2], [None])
