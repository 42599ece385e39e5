"""The named layout of the sensor model's per-train records (envs/sensors.py): the settings, the
state, a fault row and the random deviates that the compiled `sense` reads by field."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
import envs.sensors as SN
from envs.physics.params import G0
from envs.registration import ENV_ID

LAYOUTS = {"settings": (SN.SETTINGS_FIELDS, SN.SETTINGS_DTYPE, SN.NSET),
           "state": (SN.STATE_FIELDS, SN.STATE_DTYPE, SN.NSTATE),
           "fault": (SN.FAULT_FIELDS, SN.FAULT_DTYPE, SN.FSTRIDE),
           "deviates": (SN.DEVIATE_FIELDS, SN.DEVIATES_DTYPE, SN.N_RANDOM)}
RADIUS_M = 0.375


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_the_fields_cover_each_row_exactly_once(layout):
    fields, dtype, width = LAYOUTS[layout]
    assert dtype.names == tuple(f.name for f in fields)
    taken = np.zeros(width, dtype=np.int64)
    for f in fields:
        sub, offset = dtype.fields[f.name][:2]
        assert sub.base == np.float64 and sub.shape == f.shape, f.name
        assert offset % 8 == 0, f.name
        first = SN.slot(dtype, f.name)
        assert first + f.size <= width, f"{f.name} runs past the row's {width} slots"
        taken[first:first + f.size] += 1
        assert f.unit and f.meaning, f"{layout} field {f.name} has no unit or meaning"
    assert np.all(taken == 1), (f"{layout}: slots taken twice {np.flatnonzero(taken > 1)}, "
                                f"unnamed {np.flatnonzero(taken == 0)}")
    assert dtype.itemsize == 8 * width


def test_the_env_keeps_rows_as_wide_as_the_records_and_its_slots_are_the_fields():
    env = gym.make(ENV_ID, observation="sensors", sensors={"mass_error": 0.05,
                                                          "slope_error_permille": 3.0})
    env.reset(seed=2)
    for _ in range(10):
        env.step(np.array([0.0, 1.0], np.float32))
    core = env.unwrapped.core
    assert core.SS.shape[1:] == (SN.NSET,) and core.ST.shape[1:] == (SN.NSTATE,)
    assert core.SF.shape[1:] == (SN.MAX_FAULT_ROWS, SN.FSTRIDE)
    assert core.noise.shape[-1] == SN.N_RANDOM
    st = SN.as_records(core.ST, SN.STATE_DTYPE)
    ss = SN.as_records(core.SS, SN.SETTINGS_DTYPE)
    assert st["odo"][0] == core.ST[0, SN.T_ODO] > 0.0
    assert st["odo_speed"][0] == core.ST[0, SN.T_ODOV]
    assert ss["slope_error"][0] == core.SS[0, SN.S_SLOPE] != 0.0
    assert ss["mass_gain"][0] == core.SS[0, SN.S_MGAIN] != 1.0
    # the last readings in the state are the channels' readings of the observation
    obs = env.unwrapped.core.obs[0]
    names = env.unwrapped.config.obs_names
    from envs.observation import OBS_SCALE
    speed = obs[list(names).index("speed")] * OBS_SCALE["speed"]
    assert speed == pytest.approx(st["out"][0][SN.SC["speed"]], rel=1e-6)


def test_the_settings_land_in_the_fields_their_docs_name():
    s = SN.sensor_settings({"wheel_teeth": 60, "wheel_window_s": 0.03, "wheel_timer_s": 2e-5,
                            "wheel_jitter": 0.004, "wheel_noise_m_s": 0.03,
                            "radar_noise_m_s": 0.04, "radar_bias": 0.02, "radar_period_s": 0.1,
                            "radar_min_speed_m_s": 0.2, "radar_dropout": 0.03,
                            "accel_noise_m_s2": 0.006, "torque_noise_nm": 12.0,
                            "latency_s": 0.02})
    row = np.zeros(SN.NSET)
    SN.pack_settings(s, None, RADIUS_M, row)
    r = SN.as_records(row, SN.SETTINGS_DTYPE)
    assert np.all(r["scale"] == 1.0)
    assert r["pitch"] == pytest.approx(2.0 * math.pi * RADIUS_M / 60)
    for field, key in [("window", "wheel_window_s"), ("timer", "wheel_timer_s"),
                       ("jitter", "wheel_jitter"), ("wheel_noise", "wheel_noise_m_s"),
                       ("radar_noise", "radar_noise_m_s"), ("radar_period", "radar_period_s"),
                       ("radar_min", "radar_min_speed_m_s"), ("radar_dropout", "radar_dropout"),
                       ("accel_noise", "accel_noise_m_s2"), ("torque_noise", "torque_noise_nm"),
                       ("latency", "latency_s")]:
        assert r[field] == s[key], field
    assert r["radar_gain"] == 1.02 and r["radar_phase"] == 0.0 and r["on"] == 1.0
    assert r["accel_bias"] == r["slope_error"] == 0.0 and r["mass_gain"] == 1.0
    # the episode's draws, each within its bound; the slope error enters the accelerometer
    drawn = np.zeros(SN.NSET)
    SN.pack_settings(s, np.random.default_rng(4), RADIUS_M, drawn)
    d = SN.as_records(drawn, SN.SETTINGS_DTYPE)
    sc = d["scale"]
    assert sc[0] == sc[1] != sc[2] == sc[3] and np.all(np.abs(sc - 1.0) <= 0.01)
    assert 0.0 < d["radar_phase"] < 0.1 and abs(d["radar_gain"] - 1.02) <= 0.01
    assert 0.0 < abs(d["slope_error"]) <= 1.0 and abs(d["mass_gain"] - 1.0) <= 0.02
    accel_own = d["accel_bias"] + G0 * d["slope_error"] / 1000.0
    assert abs(accel_own) <= 0.02 and accel_own != 0.0
    ideal = np.zeros(SN.NSET)
    SN.pack_settings(SN.sensor_settings(SN.IDEAL), None, RADIUS_M, ideal)
    assert SN.as_records(ideal, SN.SETTINGS_DTYPE)["on"] == 0.0


def _packed(specs, settings=None):
    settings = SN.sensor_settings(settings)
    out = np.full((SN.MAX_FAULT_ROWS, SN.FSTRIDE), 7.0)  # no stale value survives
    SN.pack_faults(SN.make_faults(specs), settings, out)
    return SN.as_records(out, SN.FAULT_DTYPE)


@pytest.mark.parametrize("spec, fields", [
    ({"channel": "decel", "kind": "dead", "start_s": 0.5}, {"level": 0.0, "spike": 0.0}),
    ({"channel": "speed", "kind": "stuck", "start_s": 1.5}, {"level": 0.0, "spike": 0.0}),
    ({"channel": "torque_1", "kind": "drift", "start_s": 0.2, "rate": -150.0},
     {"level": -150.0, "spike": 0.0}),
    ({"channel": "wheel_speed_12", "kind": "intermittent", "mode": "spikes", "rate": 0.3,
      "magnitude": 2.5}, {"level": 0.3, "spike": 2.5}),
    ({"channel": "wheel_speed_12", "kind": "intermittent", "mode": "dropouts", "rate": 0.4},
     {"level": 0.4, "spike": -1.0}),
    ({"channel": "wheel_speed_21", "kind": "scale", "factor": 0.9},
     {"level": 0.9, "spike": 0.0}),
])
def test_each_fault_kinds_parameters_land_in_the_fields_their_docs_name(spec, fields):
    rows = _packed([spec])
    r = rows[0]
    assert r["channel"] == SN.SC[spec["channel"]] and r["kind"] == SN.FK[spec["kind"]]
    assert r["start"] == spec.get("start_s", 0.0) and r["source"] == 0.0
    assert r["held"] == 0.0 and r["on"] == 0.0
    for name, value in fields.items():
        assert r[name] == value, name
    for p, name in SN.FAULT_ROW_PARAMETERS[spec["kind"]].items():  # the table agrees
        assert name in fields and (p == "mode" or fields[name] == spec.get(p, fields[name]))
    assert np.all(rows["channel"][1:] == -1.0) and np.all(rows["level"][1:] == 0.0)
    assert set(SN.FAULT_ROW_PARAMETERS) == set(SN.FAULT_KINDS)
    for kind, params in SN.FAULT_ROW_PARAMETERS.items():
        assert set(params) == set(SN.FAULT_PARAMETERS[kind])
        assert all(name in SN.FAULT_DTYPE.names for name in params.values())


def test_a_noisy_faults_level_is_its_std_and_a_groups_rows_share_its_source():
    rows = _packed([{"channel": "torque_2", "kind": "noisy", "factor": 5.0},
                    {"channel": "speed+decel", "kind": "drift", "start_s": 0.4,
                     "rate": {"speed": 0.2, "decel": -0.05}},
                    {"channel": ["wheel_speed_11", "wheel_speed_22"], "kind": "scale",
                     "factor": 1.1}],
                   settings={"torque_noise_nm": 20.0})
    assert rows["level"][0] == 5.0 * 20.0  # its factor times the channel's noise
    low = _packed([{"channel": "torque_2", "kind": "noisy", "factor": 5.0}],
                  settings={"torque_noise_nm": 1.0})
    assert low["level"][0] == 5.0 * SN.SENSOR_PARAMETERS["torque_noise_nm"].default
    assert list(rows["channel"][:5]) == [SN.SC[c] for c in ("torque_2", "speed", "decel",
                                                             "wheel_speed_11", "wheel_speed_22")]
    assert list(rows["source"][:5]) == [0, 1, 1, 2, 2]
    assert list(rows["level"][1:5]) == [0.2, -0.05, 1.1, 1.1]
    assert np.all(rows["start"][1:3] == 0.4) and np.all(rows["channel"][5:] == -1.0)


def _sense_once(fault, t1=1.0, z_fault=(0.0, 0.0), reset=False):
    """The reading at `t1` (a step of 0.5 s, the train slowing from 5 to 4 m/s) of sensors
    without noise, latency or quantisation but on, with one hand-made fault row, after the
    episode's first reading at 0 s."""
    s = SN.sensor_settings({**SN.IDEAL, "radar_noise_m_s": 0.0, "wheel_jitter": 1e-9})
    ss = np.zeros(SN.NSET)
    SN.pack_settings(s, None, RADIUS_M, ss)
    st, z = np.zeros(SN.NSTATE), np.zeros(SN.N_RANDOM)
    sf = np.zeros((SN.MAX_FAULT_ROWS, SN.FSTRIDE))
    rows = SN.as_records(sf, SN.FAULT_DTYPE)
    rows["channel"] = -1.0
    for name, value in fault.items():
        rows[0][name] = value
    zr = SN.as_records(z, SN.DEVIATES_DTYPE)
    zr["fault"][int(fault.get("source", 0.0))] = z_fault
    out = np.zeros(SN.NSC)
    w, tq = np.full(4, 5.0), np.array([100.0, 200.0])
    SN.sense(0.0, 0.1, 5.0, 0.5, np.zeros(4), w, tq, ss, st, sf, z, True, out)
    if not reset:
        SN.sense(t1, 0.5, 4.0, 0.5, np.full(4, 2.25), np.full(4, 4.0), tq, ss, st, sf, z,
                 False, out)
    return out, rows[0], SN.as_records(st, SN.STATE_DTYPE)


def test_the_compiled_model_reads_a_fault_row_by_its_fields():
    c = SN.SC["speed"]
    base = {"channel": c, "start": 0.5}
    clean, _, st = _sense_once({"channel": -1.0})
    assert clean[c] == 4.0 and st["out"][c] == 4.0 and st["v"] == 4.0
    assert _sense_once({**base, "kind": SN.FK["dead"]})[0][c] == 0.0
    out, row, _ = _sense_once({**base, "kind": SN.FK["stuck"], "start": 0.0})
    assert row["on"] == 1.0 and row["held"] == 5.0 and out[c] == 5.0  # the reading at the start
    assert _sense_once({**base, "kind": SN.FK["drift"], "level": 0.2})[0][c] == \
        pytest.approx(4.0 + 0.2 * 0.5)
    hit = {**base, "kind": SN.FK["intermittent"], "level": 0.5, "spike": 1.5}
    # a hit: the normal CDF of its first deviate under `level`, the second one's sign
    assert _sense_once(hit, z_fault=(-1.0, -1.0))[0][c] == pytest.approx(4.0 - 1.5)
    assert _sense_once(hit, z_fault=(1.0, -1.0))[0][c] == 4.0  # a miss
    assert _sense_once({**base, "kind": SN.FK["noisy"], "level": 0.3, "source": 2.0},
                       z_fault=(0.0, 2.0))[0][c] == pytest.approx(4.0 + 0.6)
    assert _sense_once({**base, "kind": SN.FK["scale"], "level": 1.1})[0][c] == \
        pytest.approx(4.4)
    out, row, _ = _sense_once({**base, "kind": SN.FK["dead"], "start": 2.0})  # not yet begun
    assert out[c] == 4.0 and row["on"] == 0.0


@pytest.mark.parametrize("rows, match", [
    (np.zeros(SN.NSET - 1), f"{SN.NSET} float64 slots wide"),
    (np.zeros((3, SN.NSET + 1)), f"{SN.NSET} float64 slots wide"),
    (np.zeros(SN.NSET, np.float32), "float64"),
    (np.zeros((SN.NSET, 2))[:, 0], "C-contiguous|slots wide"),
    ([0.0] * SN.NSET, "float64 array"),
])
def test_rows_of_the_wrong_size_or_type_are_refused_as_records(rows, match):
    with pytest.raises(ValueError, match=match):
        SN.as_records(rows, SN.SETTINGS_DTYPE, "settings")


def test_packing_into_rows_of_the_wrong_size_is_refused():
    s = SN.sensor_settings()
    with pytest.raises(ValueError, match=f"{SN.NSET} float64 slots wide"):
        SN.pack_settings(s, None, RADIUS_M, np.zeros(SN.NSET - 2))
    with pytest.raises(ValueError, match="settings row must be 1-D"):
        SN.pack_settings(s, None, RADIUS_M, np.zeros((2, SN.NSET)))
    faults = SN.make_faults([{"channel": "speed", "kind": "dead"}])
    for shape in [(SN.MAX_FAULT_ROWS, SN.FSTRIDE - 1), (SN.MAX_FAULT_ROWS - 1, SN.FSTRIDE),
                  (SN.MAX_FAULT_ROWS * SN.FSTRIDE,)]:
        with pytest.raises(ValueError, match="fault rows must be|slots wide"):
            SN.pack_faults(faults, s, np.zeros(shape))
    many = SN.make_faults([{"channel": g, "kind": "stuck"} for g in SN.CHANNEL_GROUPS])
    many = many + SN.make_faults([{"channel": ["torque_1", "torque_2", "wheel_speed_11"],
                                   "kind": "dead"}])
    with pytest.raises(ValueError, match=f"at most {SN.MAX_FAULT_ROWS} channels"):
        SN.pack_faults(many, s, np.zeros((SN.MAX_FAULT_ROWS, SN.FSTRIDE)))
    with pytest.raises(KeyError, match="no field 'odometer'"):
        SN.slot(SN.STATE_DTYPE, "odometer")


@pytest.mark.parametrize("bad, match", [
    ("settings", "settings row"), ("state", "state row"), ("faults", "fault rows"),
    ("deviates", "deviates"), ("out", "readings"),
])
def test_the_compiled_model_refuses_rows_of_the_wrong_size(bad, match):
    arrays = {"settings": np.zeros(SN.NSET), "state": np.zeros(SN.NSTATE),
              "faults": np.full((SN.MAX_FAULT_ROWS, SN.FSTRIDE), -1.0),
              "deviates": np.zeros(SN.N_RANDOM), "out": np.zeros(SN.NSC)}
    a = arrays[bad]
    arrays[bad] = np.zeros((a.shape[0] + 1,) + a.shape[1:])
    w = np.full(4, 3.0)
    with pytest.raises(ValueError, match=match):
        SN.sense(0.0, 0.1, 3.0, 0.0, np.zeros(4), w, np.zeros(2), arrays["settings"],
                 arrays["state"], arrays["faults"], arrays["deviates"], True, arrays["out"])
