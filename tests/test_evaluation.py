"""The evaluation runs the scenarios it is asked for (issue 8: named scenarios keep their rail)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from envs.scenarios import RAILS, make_scenario
from train.evaluation import episode_specs


def test_named_scenarios_keep_their_rail_and_sets_declare_random_rails():
    for name in ("paper-stage1", "slope-20"):
        specs = episode_specs(name, episodes=6, seed=0)
        assert {s.config["rail"] for s in specs} == {make_scenario(name).rail}
    specs = episode_specs("slopes", episodes=8, seed=0)
    assert {s.config["rail"] for s in specs} == set(RAILS)  # drawn per episode
    fixed = episode_specs("slopes", episodes=8, seed=0, randomize_rail=False)
    assert {s.config["rail"] for s in fixed} == {"dirty"}
    paper = episode_specs("paper", episodes=3, seed=0)
    assert {s.config["rail"] for s in paper} == {"dirty"}


def test_the_papers_torque_locks_on_the_papers_rail_in_evaluate():
    out = subprocess.run([sys.executable, "-m", "train.cli", "evaluate", "--policy", "fixed:1147",
                          "--scenarios", "paper-stage1", "--episodes", "2", "--no-plots",
                          "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout[out.stdout.index("{"):])
    row = summary["fixed:1147"]["paper-stage1"]
    assert row["lock_time_share"] > 0 and row["success_rate"] == 0.0


@pytest.mark.slow
def test_evaluate_writes_its_plots(tmp_path):
    out = subprocess.run([sys.executable, "-m", "train.cli", "evaluate", "--policy", "fixed:900+magnet",
                          "--scenarios", "slope-10", "--episodes", "1", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for name in ("stop_vs_slope.png", "trajectories.png", "results.md"):
        assert (tmp_path / name).stat().st_size > 0


def test_evaluate_in_batches_runs_the_one_case_episodes():
    from dataclasses import asdict

    from train.evaluation import evaluate

    kw = dict(policies=["slip", "fixed:900+magnet", "oracle"], scenarios="slopes", episodes=2)
    batched = evaluate(**kw)
    one = evaluate(**kw, batched=False)
    assert len(batched) == len(one) == 3 * len(episode_specs("slopes", 2))
    assert [asdict(e) for e in batched] == [asdict(e) for e in one]
