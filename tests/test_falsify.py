"""The falsifier: its space and outputs, its command's errors, and a planted narrow weakness
that it finds more often than random sampling of the same budget."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.baselines import Oracle, encode, env_sim
from envs.rules import BRAKING_PATH_LIMIT_M
from train import falsify as F
from train.benchmark import cases as C
from train.benchmark.fault_space import DRIFT_RATE

REPO = Path(__file__).resolve().parents[1]
SENSOR_KINDS = ["dead", "stuck", "drift", "scale", "intermittent", "noisy"]
#: the planted weakness: a radar drift rate in this band (m/s per s), starting at or after
#: PLANT_AFTER_S
BAND = (0.03, 0.05)
PLANT_AFTER_S = 2.0


class PlantedWeakness(Oracle):
    """The oracle, but with a weakness to a radar (`speed`) drift, which it reads from the
    env's settings: from 2 s to 3 s it brakes with (1 - 0.15 c) of its torque, c = exp(-((rate
    - 0.04) / 0.15)^2) (a graded loss of well under a metre, no failure: the slope a search can
    climb), and from 2 s on with 5 % of it when the drift rate is in BAND and the drift starts
    at or after PLANT_AFTER_S (it fails there only)."""

    def __init__(self) -> None:
        super().__init__()
        self.name = "planted"
        self.rate: float | None = None
        self.start = math.inf
        self.t = 0.0

    def bind(self, env):
        super().bind(env)
        self.rate, self.start = None, math.inf
        for f in env.unwrapped.config.sensor_faults:
            if f.kind == "drift" and f.channels == ("speed",):
                self.rate, self.start = float(f.params["rate"]), float(f.start_s)
        return self

    def act_batch(self, obs, episode_start):
        if episode_start[0]:
            self.t = 0.0
        sim = env_sim(self.env)
        torque = self.command_state(np.asarray(sim.state), np.asarray(sim.p))
        if self.rate is not None and self.t >= PLANT_AFTER_S - 1e-9:
            share = 1.0
            if self.t < PLANT_AFTER_S + 1.0:
                share -= 0.15 * math.exp(-((self.rate - 0.04) / 0.15) ** 2)
            if BAND[0] <= self.rate <= BAND[1] and self.start >= PLANT_AFTER_S:
                share = 0.05
            torque = torque * share
        self.t += 0.1
        return encode(torque[None], np.array([bool(sim.scenario.device_available)]),
                      self.action_dim, self.max_torque_nm)


def _in_band(f: F.Finding) -> bool:
    """The case's fault is the planted weakness: a radar drift in BAND from PLANT_AFTER_S on."""
    (fault,) = f.case.faults
    return (fault["kind"] == "drift" and fault["channel"] == "speed"
            and BAND[0] <= fault["rate"] <= BAND[1] and fault["start_s"] >= PLANT_AFTER_S)


def _planted(f: F.Finding) -> bool:
    return f.failed and _in_band(f)


def random_hit_bound(budget: int, n_cells: int) -> float:
    """An upper bound of the chance that `budget` uniform random points (a cell uniformly,
    then the unit cube) hit the planted weakness: each must be the radar-drift cell, start at
    or after 2 s of the START_S range and draw a rate in BAND (every train counted)."""
    lo, hi = DRIFT_RATE.ranges["m/s"]
    rate_share = 0.5 * math.log(BAND[1] / BAND[0]) / math.log(hi / lo)  # the + half of [0, 1]
    start_share = (F.START_S[1] - PLANT_AFTER_S) / (F.START_S[1] - F.START_S[0])
    p = rate_share * start_share / n_cells
    return 1.0 - (1.0 - p) ** budget


def test_the_planted_controller_fails_only_in_its_band():
    """The planted weakness is what it says: the same train fails in the band after 2 s and
    stops (with at most a few metres lost) outside it."""
    cell = next(c for c in F.cells(["drift"]) if c.target == "speed")

    def case(i: int, rate: float, start: float) -> C.Case:
        c = F.decode(cell, [0.3, 0.4, 0.9, 0.25, 0.0, 0.0, 0.5], 0, 1)
        f = {"channel": "speed", "kind": "drift", "start_s": start, "rate": rate}
        return C.Case("t", i, c.config, {"sensor_faults": [f]}, 1)

    got = F.score_cases(PlantedWeakness(), [case(0, 0.04, 2.5), case(1, 0.04, 1.0),
                                            case(2, 0.1, 2.5), case(3, -0.04, 3.0)],
                        F.DEFAULT_MARGIN_M)
    assert [f.counted for f in got] == [True] * 4
    assert [f.failed for f in got] == [True, False, False, False]
    assert all(0.0 < f.score < 1.0 for f in got[1:])  # the graded loss, no failure


@pytest.mark.slow
def test_the_falsifier_finds_a_planted_narrow_weakness_more_often_than_random():
    """With 150 cases (half the default budget) on the sensor fault types, the search finds
    the planted weakness with each of three seeds, where random sampling of the same budget
    lands in it with a chance of at most about 12 % a seed. Found: a case in the band that
    costs more than the margin (a drift that starts late, when the train is slow, may cost
    metres and still stop within 40 m); the search fails a stop there with at least one seed,
    and nowhere else with any."""
    budget = 150
    n_cells = len(F.cells(SENSOR_KINDS))
    bound = random_hit_bound(budget, n_cells)
    assert bound < 0.15
    failed_in_band = 0
    for seed in (0, 1, 2):
        res = F.falsify(PlantedWeakness(), budget, kinds=SENSOR_KINDS, seed=seed)
        assert len(res.findings) == budget
        hits = [f for f in res.findings if _in_band(f) and f.score > F.DEFAULT_MARGIN_M]
        assert hits, f"seed {seed}: not found; worst {max(f.score for f in res.findings)}"
        assert all(_planted(f) for f in res.failures)  # it fails nowhere else
        failed_in_band += len(res.failures)
    assert failed_in_band > 0


def test_decode_stays_in_the_accepted_space():
    rng = np.random.default_rng(0)
    r = F.train_ranges()
    for cell in F.cells():
        for x in (np.zeros(cell.dims), np.ones(cell.dims), rng.random(cell.dims)):
            c = F.decode(cell, x, 0, 5)
            for k in ("mass_t", "slope_permille", "speed_m_s"):
                assert r[k][0] <= c.config[k] <= r[k][1]
            (f,) = c.faults
            assert F.START_S[0] <= f["start_s"] <= F.START_S[1]
            C.EnvConfig(scenario=c.config, observation="sensors", **c.env_kwargs)


def test_bad_arguments_name_the_value():
    with pytest.raises(ValueError, match="budget must be a positive int, got 0"):
        F.falsify("slip", budget=0)
    with pytest.raises(ValueError, match=r"margin must be in \[0, 40\) m, got 45"):
        F.falsify("slip", budget=5, margin_m=45)
    with pytest.raises(ValueError, match=r"unknown fault type\(s\) \['bogus'\]"):
        F.cells(["bogus"])


@pytest.mark.parametrize("args, needle", [
    (["--budget", "0"], "--budget: must be >= 1, got 0"),
    (["--margin", "x"], "--margin: expected metres, got 'x'"),
    (["--margin", "40"], "--margin: must be in [0, 40) m"),
    (["--policy", "nope"], "unknown policy 'nope'"),
    (["--kinds", "bogus"], "unknown fault type(s) ['bogus']"),
], ids=["budget", "margin-text", "margin-range", "policy", "kinds"])
def test_the_command_refuses_bad_options_in_one_line(args, needle, tmp_path):
    argv = ["--policy", "slip", *args] if "--policy" not in args else args
    res = subprocess.run([sys.executable, "-m", "train.cli", "falsify", *argv,
                          "--out", str(tmp_path / "f")], check=False, cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1, res.stderr
    assert lines[0].startswith("minebrake falsify: error:") and needle in lines[0], lines[0]
    assert not (tmp_path / "f").exists()


def test_found_cases_rerun_as_written(tmp_path):
    """The failures go to a cases file that the benchmark loads back exactly."""
    cell = next(c for c in F.cells(["drift"]) if c.target == "speed")
    cases = [F.decode(cell, [0.3, 0.4, 0.9, 0.25, 0.0, 0.7, 0.677], 0, 1)]
    got = F.score_cases(PlantedWeakness(), cases, F.DEFAULT_MARGIN_M)
    res = F.Result(got, [cell], 1, F.DEFAULT_MARGIN_M)
    assert res.failures  # rate 0.04, start 3.5 s
    paths = F.write_outputs(res, "planted", tmp_path, {"policy": "planted"})
    back = C.load_cases(paths["cases"])
    assert [(c.config, c.env_kwargs, c.seed) for c in back] == \
        [(c.config, c.env_kwargs, c.seed) for c in cases]
    assert "| drift |" in paths["report"].read_text()
    assert BRAKING_PATH_LIMIT_M - F.DEFAULT_MARGIN_M >= got[0].reference_stop_m
