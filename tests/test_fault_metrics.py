"""The fault metrics on hand-made rows and episodes: detections, false alarms before a fault's
start, wrong isolations, actuator notices, the fallback's time, the stops kept against the
fault-free twin, runs to the cap, the worst case and the per fault type rows."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from train import benchmark as B
from train.benchmark import reports as R
from train.benchmark.running import case_columns, supervision_columns


@dataclass
class Ep:
    """The fields of an evaluation Episode that supervision_columns reads."""

    steps: int = 100
    sensor_faults: list = field(default_factory=list)
    diagnostics: dict | None = None


CFG = {"mass_t": 58.0, "slope_permille": 35.0, "speed_m_s": 3.0, "rail": "dirty",
       "device_available": True}


def _case(*faults, suite="faults"):
    sensor = [f for f in faults if "channel" in f]
    act = [f for f in faults if "target" in f]
    kw = {**({"sensor_faults": sensor} if sensor else {}),
          **({"actuator_faults": act} if act else {})}
    return B.Case(suite, 0, CFG, kw, 1)


def _diag(iso=None, fallback=None, actuators=None):
    d = {"isolated": {c: {"t_s": t, "reason": "x"} for c, t in (iso or {}).items()},
         "fallback_s": fallback, "timer_s": 0.0}
    if actuators is not None:
        d["actuators"] = {k: {"t_s": t} for k, t in actuators.items()}
    return d


RADAR = {"channel": "speed", "kind": "drift", "start_s": 2.0, "rate": 0.05}
AXLE2 = {"channel": ["wheel_speed_21", "wheel_speed_22"], "kind": "drift", "start_s": 1.0,
         "rate": 0.05}
LOST = {"target": "axle_1", "kind": "lost", "start_s": 1.5}


def test_an_isolation_after_the_start_is_a_detection():
    out = supervision_columns(_case(RADAR), Ep(sensor_faults=[RADAR],
                                              diagnostics=_diag({"speed": 2.7})))
    assert out["detection_s"] == pytest.approx(0.7)
    assert not out["false_alarm"] and not out["wrong_isolation"]


def test_an_isolation_before_the_start_is_a_false_alarm_not_a_detection():
    out = supervision_columns(_case(RADAR), Ep(sensor_faults=[RADAR],
                                              diagnostics=_diag({"speed": 1.2})))
    assert out["false_alarm"] and out["detection_s"] == "" and not out["wrong_isolation"]


def test_a_healthy_channel_isolated_in_a_fault_case_is_a_wrong_isolation():
    out = supervision_columns(_case(RADAR), Ep(sensor_faults=[RADAR], diagnostics=_diag(
        {"wheel_speed_21": 6.9, "wheel_speed_22": 6.9})))
    assert out["wrong_isolation"] and not out["false_alarm"] and out["detection_s"] == ""


def test_a_group_fault_is_detected_on_any_of_its_channels():
    out = supervision_columns(_case(AXLE2), Ep(sensor_faults=[AXLE2], diagnostics=_diag(
        {"wheel_speed_22": 1.4, "speed": 3.0})))
    assert out["detection_s"] == pytest.approx(0.4) and out["wrong_isolation"]


def test_fault_free_isolations_are_false_alarms_and_the_fallback_is_timed():
    out = supervision_columns(_case(suite="random"), Ep(steps=120, diagnostics=_diag(
        {"speed": 0.2}, fallback=4.0)))
    assert out["false_alarm"] and not out["wrong_isolation"]
    assert out["fallback"] and out["fallback_time_s"] == pytest.approx(12.0 - 4.0)
    bare = supervision_columns(_case(suite="random"), Ep())
    assert not bare["supervised"] and not bare["false_alarm"] and bare["fallback_time_s"] == ""


def test_an_actuator_fault_is_not_noticed_without_a_notice_and_its_torque_sensor_is_wrong():
    """A supervisor without an actuator monitor notices nothing; isolating the healthy torque
    feedback of the failed axle is a wrong isolation. A notice (the diagnostics' hook)
    after the start is noticed with its time."""
    out = supervision_columns(_case(LOST), Ep(diagnostics=_diag({"torque_1": 2.0})))
    assert out["fault_active"] and out["actuator_noticed"] is False and out["notice_s"] == ""
    assert out["wrong_isolation"]
    out = supervision_columns(_case(LOST), Ep(diagnostics=_diag(actuators={"axle_1": 1.8})))
    assert out["actuator_noticed"] is True and out["notice_s"] == pytest.approx(0.3)
    out = supervision_columns(_case(LOST), Ep(diagnostics=_diag(actuators={"axle_2": 1.8})))
    assert out["actuator_noticed"] is False and out["wrong_isolation"]
    assert supervision_columns(_case(RADAR), Ep())["actuator_noticed"] == ""


def test_case_columns_name_the_fault_type_and_the_twin():
    cols = case_columns(B.with_twins([_case(AXLE2)])[0])
    assert cols["fault_kind"] == "drift, common cause"
    assert cols["fault_channel"] == "wheel_speed_21+wheel_speed_22"
    assert cols["fault_class"] == "sensor" and cols["twin_case"] == "faults-twin-000"
    cols = case_columns(_case(RADAR, LOST))
    assert cols["fault_kind"] == "drift + axle torque lost" and cols["fault_class"] == "double"
    assert cols["fault_start_s"] == 1.5


def _row(case, policy, suite="faults", kind="drift", twin_case="", **kw):
    r = {"suite": suite, "case": case, "policy": policy, "feasible": True, "success": True,
         "stopped": True, "stop_distance_m": 20.0, "distance_m": 20.0, "lock_time_share": 0.0,
         "magnet_on_s": 1.0, "end_reason": "stopped", "fault_kind": kind,
         "fault_class": "sensor" if kind else "", "twin": False, "twin_case": twin_case,
         "fault_active": bool(kind), "supervised": True, "detection_s": "",
         "false_alarm": False, "wrong_isolation": False, "actuator_noticed": "",
         "notice_s": "", "fallback": False, "fallback_time_s": ""}
    r.update(kw)
    return r


def _fail(d=50.0, reason="overshoot", **kw):
    return {"success": False, "stopped": reason == "stopped",
            "stop_distance_m": d if reason == "stopped" else None,
            "distance_m": d, "end_reason": reason, **kw}


def _rows():
    """Four fault cases of slip (and the oracle) and their twins on the faults suite: a
    kept stop, a lost one (to the cap), one whose twin stops with less than 4 m to spare
    (not counted) and a lock-up on a stuck sensor with a wrong isolation."""
    rows = []
    twin_stops = {"t0": 20.0, "t1": 30.0, "t2": 37.0, "t3": 25.0}
    for t, d in twin_stops.items():
        for p in ("oracle", "slip"):
            rows.append(_row(f"faults-twin-{t}", p, kind="", twin=True, stop_distance_m=d,
                             distance_m=d))
    faulty = [("a", "drift", "t0", {"stop_distance_m": 22.0, "distance_m": 22.0,
                                    "detection_s": 0.4}),
              ("b", "drift", "t1", _fail(detection_s=2.0)),
              ("c", "drift", "t2", _fail(41.0, "stopped")),
              ("d", "stuck", "t3", {**_fail(45.0, "stopped"), "lock_time_share": 0.3,
                                    "wrong_isolation": True, "fallback": True,
                                    "fallback_time_s": 6.0})]
    for case, kind, t, kw in faulty:
        rows.append(_row(f"faults-{case}", "oracle", kind=kind, twin_case=f"faults-twin-{t}"))
        rows.append(_row(f"faults-{case}", "slip", kind=kind, twin_case=f"faults-twin-{t}",
                         **kw))
    return rows


def test_stops_kept_runs_to_the_cap_and_the_worst_case():
    m = B.summarize(_rows())["faults"]["slip"]
    assert m["cases"] == 4  # the twins are no cases of their own
    assert (m["stops_kept"], m["stops_kept_cases"]) == (1, 3)  # c's twin: 3 m to spare
    assert m["cap_runs"] == 1 and m["unstopped_runs"] == 1 and m["lockup_cases"] == 1
    assert m["distance_max_m"] == 50.0 and m["mean_stop_m"] == pytest.approx((22 + 41 + 45) / 3)
    assert m["distance_p95_m"] == pytest.approx(45.0 + 0.85 * (50.0 - 45.0))
    assert m["wrong_isolation_cases"] == 1 and m["fault_cases"] == 4
    assert m["detection_rate"] == pytest.approx(0.5) and m["detection_max_s"] == 2.0
    assert m["fallback_cases"] == 1 and m["fallback_time_mean_s"] == 6.0
    assert m["false_alarm_cases"] == 0


def test_per_fault_type_rows_and_their_report():
    kinds = B.kind_summary(_rows())
    assert list(kinds) == ["faults"] and list(kinds["faults"]) == ["stuck", "drift"]  # FAULT_TYPES order
    drift, stuck = kinds["faults"]["drift"]["slip"], kinds["faults"]["stuck"]["slip"]
    assert (drift["stops_kept"], drift["stops_kept_cases"]) == (1, 2)
    assert (stuck["stops_kept"], stuck["stops_kept_cases"]) == (0, 1)
    assert stuck["lockup_cases"] == 1 and drift["cap_runs"] == 1
    md = R.kind_markdown(kinds)
    assert "| drift | slip | 3 | 1/2 | 0 | 1 | 0/3 |" in md
    assert "| stuck | slip | 1 | 0/1 | 1 | 0 | 1/1 |" in md
    lines = R.kind_csv(kinds).splitlines()
    assert lines[0].startswith("suite,fault_type,policy,cases,") and len(lines) == 5


def test_opt_in_suites_are_not_pooled_in_all():
    rows = _rows() + [_row("fault-sweep-000", p, suite="fault-sweep") for p in ("oracle", "slip")]
    s = B.summarize(rows)
    assert s["all"]["slip"]["cases"] == 4 and s["fault-sweep"]["slip"]["cases"] == 1
    assert "all" not in B.summarize([_row("fault-sweep-000", p, suite="fault-sweep")
                                     for p in ("oracle", "slip")])


def test_read_episodes_gives_back_the_fault_columns(tmp_path):
    rows = _rows()
    for r in rows:
        r["actuator_noticed"] = r["actuator_noticed"] if r["twin"] else False
    path = tmp_path / "episodes.csv"
    path.write_text(B.episodes_csv(rows))
    back = B.read_episodes(path)
    assert B.summarize(back) == B.summarize(rows)
    assert back[-1]["wrong_isolation"] is True and back[-1]["fallback_time_s"] == 6.0
    assert back[0]["twin"] is True and back[-1]["actuator_noticed"] is False
