"""The benchmark (issue 11, item 1): distinct held-out cases, a seed space apart from
training, a report consistent with its episodes, one-line errors for bad options."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils import seeding

from envs.config import DEFAULT_RANDOMIZATION, EnvConfig, sample_config
from envs.physics.params import RAIL_CONDITIONS
from envs.scenarios import RAILS
from train import benchmark as B
from train.provenance import cpu_model

REPO = Path(__file__).resolve().parents[1]
AVAILABLE = [s for s in B.SUITES if B.missing_feature(s) is None]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env


def cli(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "train.cli", "benchmark", *map(str, args)],
                          cwd=cwd, env=_env(), capture_output=True, text=True, timeout=300)


def _triple(cfg: dict) -> tuple[float, float, float]:
    return (cfg["mass_t"], cfg["slope_permille"], cfg["speed_m_s"])


def _needs(suite: str):
    return pytest.mark.skipif(B.missing_feature(suite) is not None,
                              reason=f"suite {suite!r} needs {B.missing_feature(suite)}")


# ---------------------------------------------------------------------------
# cases
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("suite", AVAILABLE)
def test_cases_of_a_suite_are_distinct(suite):
    cases = B.make_cases(suite, 100)
    assert len(cases) == 100 and [c.index for c in cases] == list(range(100))
    assert len({c.key() for c in cases}) == 100
    assert len({c.id for c in cases}) == 100
    assert len({c.seed for c in cases}) == 100


def test_suites_differ():
    draws = {s: B.make_cases(s, 100) for s in AVAILABLE}
    keys = {s: {c.key() for c in cs} for s, cs in draws.items()}
    triples = {s: {_triple(c.config) for c in cs} for s, cs in draws.items()}
    for i, a in enumerate(AVAILABLE):
        for b in AVAILABLE[i + 1:]:
            assert not keys[a] & keys[b], (a, b)
            assert not triples[a] & triples[b], (a, b)  # separate streams, not one shared draw


def test_cases_are_the_same_in_another_process():
    code = ("import json; from train import benchmark as B; "
            "print(json.dumps({s: [[c.key(), c.seed] for c in B.make_cases(s, 30)] "
            f"for s in {AVAILABLE!r}}}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=_env(),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    here = {s: [[c.key(), c.seed] for c in B.make_cases(s, 30)] for s in AVAILABLE}
    assert json.loads(out.stdout) == here
    assert B.make_cases("random", 30)[7].key() == B.make_cases("random", 5 + 30)[7].key()


def test_the_benchmark_seed_space_is_apart_from_trainings():
    assert B.BENCHMARK_ENTROPY >= 2**20  # not a small training-like seed
    bench = {_triple(c.config) for s in AVAILABLE for c in B.make_cases(s, 100)}
    train = set()
    for seed in range(100):  # the first episodes that training seeds 0-99 draw
        rng, _ = seeding.np_random(seed)
        for _ in range(20):
            train.add(_triple(sample_config(rng, DEFAULT_RANDOMIZATION)))
    from train.vec_envs import eval_configs  # the model-selection set

    train |= {_triple(c) for cs in eval_configs() for c in cs}
    assert len(train) > 2000 and not bench & train
    for s in B.SUITES:
        state = B.suite_seed_sequence(s).generate_state(4)
        for seed in range(100):
            assert not np.array_equal(state, np.random.SeedSequence(seed).generate_state(4))


def test_the_suites_draw_what_they_say():
    for c in B.make_cases("random", 100):
        assert c.config["rail"] in RAILS and c.env_kwargs == {}
        for key in ("mass_t", "slope_permille", "speed_m_s"):
            lo, hi = DEFAULT_RANDOMIZATION[key]
            assert lo <= c.config[key] <= hi
    assert {c.config["device_available"] for c in B.make_cases("random", 100)} == {True, False}
    assert not any(c.config["device_available"] for c in B.make_cases("no-device", 100))
    named = [{k: getattr(a, k) for k in B.ADHESION_RANGES} for a in RAIL_CONDITIONS.values()]
    for c in B.make_cases("adhesion", 100):
        rail = c.config["rail"]
        assert isinstance(rail, dict) and set(rail) == set(B.ADHESION_RANGES)
        assert rail not in named
        for k, (lo, hi) in B.ADHESION_RANGES.items():
            assert lo <= rail[k] <= hi, (k, rail[k])


@_needs("patch")
def test_the_patch_suite_draws_one_patch_of_another_rail():
    for c in B.make_cases("patch", 100):
        (sec,) = c.config["rail_sections"]
        assert 5.0 <= sec["start_m"] <= 25.0 and 5.0 <= sec["end_m"] - sec["start_m"] <= 20.0
        assert sec["rail"] in RAILS and sec["rail"] != c.config["rail"]


@_needs("sensors")
def test_the_sensors_suite_draws_noise_and_a_bias_per_case():
    cases = B.make_cases("sensors", 100)
    for c in cases:
        assert 0.002 <= c.env_kwargs["sensor_noise"] <= 0.01
        assert -0.03 <= c.env_kwargs["speed_sensor_bias"] <= 0.03
    assert len({c.env_kwargs["speed_sensor_bias"] for c in cases}) == 100


def test_the_faults_suite_draws_every_fault_type_slow_and_fast():
    from train.benchmark.fault_space import available_types, label_of

    cases = B.make_cases("faults", 100)
    assert all(len(c.faults) == 1 for c in cases)
    assert {label_of(c.faults[0]) for c in cases} == {t.label for t in available_types()}
    speed_drifts = [abs(f["rate"]) for c in cases for f in c.faults
                    if f["kind"] == "drift" and f.get("channel") in ("speed",) + tuple(
                        f"wheel_speed_{w}" for w in ("11", "12", "21", "22"))]
    assert speed_drifts and min(speed_drifts) < 0.05 and max(speed_drifts) > 0.1
    for c in cases:
        (f,) = c.faults
        assert B.FAULT_START_S[0] <= f["start_s"] <= B.FAULT_START_S[1]
        EnvConfig(scenario=c.config, observation="sensors", **c.env_kwargs)  # accepted


def test_the_fault_sweep_is_every_type_target_start_and_level_on_fixed_trains():
    from collections import Counter

    from envs.scenarios import make_scenario
    from train.benchmark.fault_space import (
        SWEEP_STARTS_S,
        available_types,
        fault_spec,
        label_of,
    )

    cases = B.make_cases("fault-sweep", 1)  # a fixed grid: the count does not apply
    trains = [make_scenario(t).config() for t in B.SWEEP_TRAINS]
    assert all(c.config in trains for c in cases)
    got = Counter(json.dumps(c.faults[0], sort_keys=True) for c in cases)
    for ft in available_types():
        mine = [c for c in cases if label_of(c.faults[0]) == ft.label]
        assert len(mine) >= 36, ft.label  # the trains are feasible: 30 feasible cases and more
        n_trains = len({trains.index(c.config) for c in mine})
        assert n_trains >= 3
        want = [json.dumps(fault_spec(ft, t, s, dict(lv))[1], sort_keys=True)
                for t in ft.targets for s in SWEEP_STARTS_S for lv in ft.sweep_levels(t)]
        assert len(mine) == len(want) * n_trains
        assert all(got[w] == n_trains for w in want), ft.label
    twins = [c for c in B.suite_cases(["fault-sweep"]) if c.twin]
    assert len(twins) == len(B.SWEEP_TRAINS)  # one per train, shared by its cases


def test_the_sweep_trains_are_feasible():
    from agents.baselines import feasible
    from envs.scenarios import make_scenario

    assert all(feasible(make_scenario(t)) for t in B.SWEEP_TRAINS)


def test_double_faults_are_two_independent_faults_on_different_targets():
    from train.benchmark.fault_space import fault_targets

    cases = B.make_cases("double-faults", 50)
    for c in cases:
        a, b = c.faults
        assert not fault_targets(a) & fault_targets(b)
    assert len({c.faults[0]["start_s"] for c in cases}) == 50


def test_each_fault_case_has_a_fault_free_twin():
    cases = B.suite_cases(["random", "faults"], 5)
    faulty = [c for c in cases if c.faults]
    twins = {c.id: c for c in cases if c.twin}
    assert len(faulty) == 5 and len(twins) == 5 and len(cases) == 15
    for c in faulty:
        t = twins[c.twin_id]
        assert (t.config, t.seed, t.faults) == (c.config, c.seed, [])
    assert all(c.twin_id == "" for c in cases if c.suite == "random")


def test_the_checked_in_regression_cases_load_and_the_env_takes_them():
    cases = B.load_cases(REPO / "train" / "benchmark" / "regression_cases.json")
    assert cases and all(c.suite == "regression" and len(c.faults) == 1 for c in cases)
    for c in cases:
        EnvConfig(scenario=c.config, observation="sensors", **c.env_kwargs)


def test_a_cases_file_reruns_its_cases_exactly(tmp_path):
    cases = B.make_cases("faults", 3) + B.make_cases("random", 2)
    path = B.save_cases(cases, tmp_path / "c.json", {"by": "test"})
    back = B.make_cases(f"file:{path}", 1)
    assert [(c.id, c.config, c.env_kwargs, c.seed) for c in back] == \
        [(c.id, c.config, c.env_kwargs, c.seed) for c in cases]
    (tmp_path / "bad.json").write_text('{"format": "minebrake-cases", "cases": [{"suite": "x"}]}')
    with pytest.raises(ValueError, match="bad.json: case 0 lacks index, config, env_kwargs, seed"):
        B.check_suites([f"file:{tmp_path / 'bad.json'}"])
    (tmp_path / "other.json").write_text("{}")
    with pytest.raises(ValueError, match="other.json: not a cases file"):
        B.load_cases(tmp_path / "other.json")
    with pytest.raises(FileNotFoundError):
        B.load_cases(tmp_path / "none.json")


def test_a_suite_the_env_cannot_run_yet_is_a_clear_error(monkeypatch):
    """As before the env had `rail_sections` and `speed_sensor_bias`."""
    from train.benchmark import cases as C

    monkeypatch.setattr(C, "DEFAULT_CONFIG", {k: v for k, v in C.DEFAULT_CONFIG.items()
                                              if k != "rail_sections"})

    @dataclass
    class OldEnvConfig:
        sensor_noise: float = 0.0

    monkeypatch.setattr(C, "EnvConfig", OldEnvConfig)
    for suite, field in (("patch", "rail_sections"), ("sensors", "speed_sensor_bias")):
        with pytest.raises(ValueError, match=f"suite '{suite}' needs .*'{field}'.*--suites "
                                             "random adhesion no-device$"):
            B.make_cases(suite, 3)
    with pytest.raises(ValueError, match="suite 'patch' needs"):
        B.run_benchmark(["slip"], ["random", "patch"], cases=1, workers=1)
    assert len(B.make_cases("random", 3)) == 3


# ---------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------
def _row(case, policy, feasible, success, d):
    return {"suite": "random", "case": case, "policy": policy, "feasible": feasible,
            "success": success, "stop_distance_m": d, "lock_time_share": 0.0,
            "magnet_on_s": 1.0}


def test_metrics_by_hand():
    rows = [_row("a", "oracle", True, True, 20.0), _row("a", "p", True, True, 25.0),
            _row("b", "oracle", True, True, 10.0), _row("b", "p", True, False, None),
            _row("c", "oracle", False, False, None), _row("c", "p", False, True, 30.0),
            _row("d", "oracle", True, True, 30.0), _row("d", "p", True, True, 27.0)]
    m = B.summarize(rows)["random"]["p"]
    assert m["feasible_cases"] == 3 and m["feasible_success_rate"] == pytest.approx(2 / 3)
    assert m["paired_cases"] == 2  # c: the oracle failed; b: p failed
    assert m["paired_stop_ratio"] == pytest.approx((25 / 20 - 1 + 27 / 30 - 1) / 2)
    assert m["paired_mean_stop_m"] == 26.0 and m["reference_mean_stop_m"] == 25.0
    lo, hi = m["paired_stop_ratio_ci"]
    assert -0.1 <= lo < m["paired_stop_ratio"] < hi <= 0.25
    assert B.summarize(rows)["random"]["oracle"]["paired_stop_ratio"] == 0.0


def _suite_rows(suite, stops, lock=None):
    """One suite's rows: {policy: [stop distance or None (a failure) per case]}, the oracle
    stopping every case (all feasible); `lock` a (policy, case index) that locks a wheel."""
    rows = []
    for policy, ds in stops.items():
        for i, d in enumerate(ds):
            r = _row(f"{suite}-{i:03d}", policy, True, d is not None and d <= 40.0, d or 45.0)
            r["suite"] = suite
            r["lock_time_share"] = 0.1 if lock == (policy, i) else 0.0
            rows.append(r)
    return rows


def test_the_issue_targets_name_each_miss():
    """Issue 11's targets, checked per suite: success >= 99 % and >= the anchor's, a paired
    stop shorter than the anchor's and within 3 % of the oracle's, no lock-up."""
    oracle = [20.0] * 100
    good = {"oracle": oracle, "slip": [21.0] * 100, "p": [20.4] * 100}
    rows = _suite_rows("a", good)
    # suite b: p loses two cases (98 %, below 99 % and below slip's 99 %), stops 4 % past
    # the oracle, longer than slip, and locks a wheel on a case it still stops
    rows += _suite_rows("b", {"oracle": oracle, "slip": [20.6] * 99 + [None],
                              "p": [20.8] * 98 + [None, None]}, lock=("p", 5))
    summary = B.summarize(rows)
    assert B.paired_stop_against(rows, "p", "slip", "a") == (pytest.approx(20.4 / 21.0 - 1), 100)
    assert B.paired_stop_against(rows, "p", "slip", "b")[1] == 98  # the cases both stop
    misses = B.target_misses(summary, rows, "p", "slip")
    assert [m.split(":")[0] for m in misses] == ["b"] * 5
    assert misses[0] == "b: success 98.0 % < 99.0 %"
    assert misses[1] == "b: success 98.0 % < slip's 99.0 %"
    assert misses[2].startswith("b: stop +0.97 % against slip's (98 cases)")
    assert misses[3] == "b: stop +4.00 % past the oracle's > 3 %"
    assert misses[4] == "b: 1 lock-ups on feasible cases"
    assert B.target_misses(B.summarize(_suite_rows("a", good)), _suite_rows("a", good),
                           "p", "slip") == []


def test_read_episodes_gives_back_what_the_benchmark_wrote(tmp_path):
    rows = [{**_row("a", "oracle", True, True, 20.0), "stopped": True, "distance_m": 20.0},
            {**_row("a", "p", True, False, None), "stopped": False, "distance_m": 50.0}]
    path = tmp_path / "episodes.csv"
    path.write_text(B.episodes_csv(rows))
    back = B.read_episodes(path)
    assert back == rows
    path.write_text(B.episodes_csv([{**rows[0], "success": "yes"}]))
    with pytest.raises(ValueError, match="success must be True or False, got 'yes'"):
        B.read_episodes(path)


def test_bootstrap_ci():
    assert B.bootstrap_ci([]) is None and B.bootstrap_ci([0.0, 0.0]) == [0.0, 0.0]
    v = np.random.default_rng(0).normal(1.0, 1.0, 400)
    lo, hi = B.bootstrap_ci(v)
    assert lo < v.mean() < hi and hi - lo == pytest.approx(2 * 1.96 / 20, rel=0.2)
    assert B.bootstrap_ci(v) == [lo, hi]  # fixed seed


@pytest.mark.slow
def test_workers_do_not_change_the_results():
    serial = B.run_benchmark(["slip"], AVAILABLE[:2], cases=1, workers=1)
    parallel = B.run_benchmark(["slip"], AVAILABLE[:2], cases=1, workers=2)
    assert serial == parallel and len(serial) == 4  # slip and the oracle on 2 cases


# ---------------------------------------------------------------------------
# the command
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_a_tiny_run_reports_what_its_episodes_say(tmp_path):
    suites = AVAILABLE
    res = cli("--cases", "2", "--policy", "slip", "--policy", "oracle", "--suites", *suites,
              "--workers", "1", "--json", "--out", tmp_path / "b", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    out = tmp_path / "b"
    assert {p.name for p in out.iterdir()} == {"results.md", "results.csv", "results.json",
                                                "episodes.csv", "paired_stop.png",
                                                "per_kind.csv"}  # faults has fault types
    assert json.loads((out / "results.json").read_text())["results"] == report["results"]
    assert report["meta"]["machine"]["cpu"] == cpu_model()  # where the figures were measured
    with open(out / "episodes.csv") as fh:
        eps = list(csv.DictReader(fh))
    eps = [e for e in eps if e["twin"] == "False"]  # the faults suite's twins beside
    assert len(eps) == len(suites) * 2 * 2 and len({e["case"] for e in eps}) == len(suites) * 2
    for case in {e["case"] for e in eps}:  # feasibility is one value per case
        assert len({e["feasible"] for e in eps if e["case"] == case}) == 1
    ref = {e["case"]: e for e in eps if e["policy"] == "oracle"}
    for s in suites:
        for pol in ("slip", "oracle"):
            m = report["results"][s][pol]
            mine = [e for e in eps if e["suite"] == s and e["policy"] == pol]
            feas = [e["success"] == "True" for e in mine if e["feasible"] == "True"]
            assert m["cases"] == 2 and m["feasible_cases"] == len(feas)
            assert m["feasible_success_rate"] == (sum(feas) / len(feas) if feas else None)
            both = [(float(e["stop_distance_m"]), float(ref[e["case"]]["stop_distance_m"]))
                    for e in mine if e["success"] == "True" and ref[e["case"]]["success"] == "True"]
            assert m["paired_cases"] == len(both)
            if both:
                assert m["paired_stop_ratio"] == pytest.approx(
                    np.mean([d / r - 1 for d, r in both]), rel=1e-12)
            assert m["magnet_on_s"] == pytest.approx(np.mean([float(e["magnet_on_s"])
                                                              for e in mine]))
        oracle = report["results"][s]["oracle"]
        if oracle["paired_cases"]:
            assert oracle["paired_stop_ratio"] == 0.0
            assert oracle["paired_stop_ratio_ci"] == [0.0, 0.0]
    assert "| random | slip | 2 |" in (out / "results.md").read_text()


@pytest.mark.parametrize("args, needle", [
    (["--suites", "bogus"], "unknown suite 'bogus'"),
    (["--suites", "random,nope"], "unknown suite 'nope'"),
    (["--cases", "0"], "--cases: must be >= 1, got 0"),
    (["--cases", "-3"], "--cases: must be >= 1, got -3"),
    (["--cases", "many"], "--cases: expected an integer"),
    (["--policy", "nope"], "unknown policy 'nope'"),
    (["--policy", "fixed:99999"], "bad policy spec 'fixed:99999'"),
    (["--policy", "slip", "--policy", "slip"], "'slip' is given twice"),
], ids=["suite", "suite-comma", "cases-0", "cases-neg", "cases-text", "policy", "policy-fixed",
        "policy-twice"])
def test_bad_options_are_one_line_errors(args, needle, tmp_path):
    res = cli(*args, "--out", tmp_path / "b", cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert lines[0].startswith("minebrake benchmark: error:") and needle in lines[0], lines[0]
    assert not (tmp_path / "b").exists()


def test_an_unusable_out_fails_before_any_work(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    res = cli("--cases", "1", "--suites", "random", "--policy", "slip", "--out", a_file / "sub",
              cwd=tmp_path)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "--out" in lines[0], res.stderr
    assert "suite(s) x" not in res.stderr  # it failed before the run began
