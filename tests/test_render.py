"""Animations of one episode (train/animation.py, `minebrake render`): the GIF holds the
frames the episode gave, at the env's frame size, and bad input fails before the episode."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from train import animation as A
from train.benchmark import make_cases

REPO = Path(__file__).resolve().parents[1]
#: a light train on the level at walking pace: an episode of a few seconds
SHORT = {"speed_m_s": 1.5, "mass_t": 20.0, "slope_permille": 0.0, "rail": "dry"}


def cli(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-m", "train.cli", "render", *map(str, args)],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("steps, every, frames", [(23, 4, 7), (24, 4, 7), (1, 1, 2), (5, 10, 2)])
def test_expected_frames(steps, every, frames):
    assert A.expected_frames(steps, every) == frames


def test_a_short_episode_writes_a_gif_of_its_frames(tmp_path):
    rec, path = A.render_episode("fixed:1500+magnet", SHORT, tmp_path / "ep.gif", every=8,
                                 fps=5)
    assert rec.steps > 8 and rec.success  # the light train stops
    assert len(rec.frames) == A.expected_frames(rec.steps, 8)
    h, w, c = rec.frames[0].shape
    assert c == 3 and all(f.shape == (h, w, 3) for f in rec.frames)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (w, h)
        assert im.n_frames == len(rec.frames)
        assert im.info["duration"] == 200 and im.info["loop"] == 0
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert np.abs(last.astype(int) - rec.frames[-1].astype(int)).mean() < 8  # the last frame
    assert [p.name for p in tmp_path.iterdir()] == ["ep.gif"]  # no temp file left


def test_a_benchmark_case_brings_its_scenario_sensors_and_seed():
    case = make_cases("sensors", 3)[2]
    config, env_kwargs, seed, name = A.resolve_scenario("sensors-002")
    assert (config, env_kwargs, seed, name) == (case.config, case.env_kwargs, case.seed, case.id)
    assert A.resolve_scenario("paper-stage2")[1:] == ({}, None, "paper-stage2")


def test_bad_arguments_fail_before_the_episode(tmp_path):
    with pytest.raises(ValueError, match="must end in .gif, got 'ep.png'"):
        A.render_episode("slip", SHORT, tmp_path / "ep.png")
    with pytest.raises(ValueError, match="every must be a positive integer, got 0"):
        A.record_frames("slip", SHORT, every=0)
    with pytest.raises(ValueError, match="fps must be in"):
        A.gif_bytes([np.zeros((4, 4, 3), np.uint8)], 0)
    with pytest.raises(ValueError, match="one size"):
        A.gif_bytes([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)], 10)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("args, needle", [
    (["--every", "0"], "--every must be >= 1, got 0"),
    (["--fps", "0"], "--fps must be in (0, 100], got 0"),
    (["--seed", "-1"], "--seed must be >= 0, got -1"),
    (["--scenario", "nowhere"], "nowhere"),
    (["--scenario", "patch-000", "--out", "x.png"], "must end in .gif, got 'x.png'"),
    (["--policy", "nope"], "unknown policy 'nope'"),
], ids=["every", "fps", "seed", "scenario", "suffix", "policy"])
def test_the_command_refuses_bad_input_in_one_line(tmp_path, monkeypatch, capsys, args, needle):
    from train.cli import main

    monkeypatch.chdir(tmp_path)
    out = [] if "--out" in args else ["--out", "x.gif"]
    assert main(["render", *args, *out]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("minebrake render: error:"), lines
    assert needle in lines[0], lines[0]
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_the_command_renders_a_benchmark_case(tmp_path):
    out = tmp_path / "pictures" / "case.gif"
    res = cli("--policy", "slip", "--scenario", "patch-000", "--every", "10", "--json",
              "--out", out, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["scenario"] == "patch-000" and summary["seed"] == make_cases("patch", 1)[0].seed
    with Image.open(out) as im:
        assert im.n_frames == summary["frames"] == A.expected_frames(summary["steps"], 10)


def test_the_command_says_why_an_episode_is_no_success(tmp_path, monkeypatch, capsys):
    """fixed:2000 locks the wheels of paper-stage1's train, which then runs away."""
    from train.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["render", "--policy", "fixed:2000", "--scenario", "paper-stage1", "--every",
                 "200", "--out", "x.gif", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert not s["success"] and s["wheel_lock"] and s["stop_distance_m"] is None
    share = s["lock_time_s"] / (s["steps"] * 0.1)
    assert 0 < share <= 1
    assert s["failure_reasons"] == [
        f"a wheel locked ({100 * share:.0f} % of the episode, {s['lock_time_s']:.1f} s)",
        "it ran away (its speed rose past the runaway margin above its initial speed)"]
    assert main(["render", "--policy", "fixed:2000", "--scenario", "paper-stage1", "--every",
                 "200", "--out", "x.gif"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert f"did not stop ({s['distance_m']:.1f} m), no success: a wheel locked (" in line
    assert "; it ran away (" in line


@pytest.mark.slow
@pytest.mark.parametrize("policy, scenario, reason", [
    ("fixed:300", {"speed_m_s": 3.0, "mass_t": 100.0, "slope_permille": 0.0, "rail": "dry"},
     r"it stopped \d\.\d m past the 40 m limit"),
    ("fixed:0", {"speed_m_s": 3.0, "mass_t": 20.0, "slope_permille": 6.0, "rail": "dry"},
     r"it ran on to 5\d\.\d m, past the 40 m limit and its margin, without stopping"),
    ("fixed:0", {"speed_m_s": 0.5, "mass_t": 20.0, "slope_permille": 6.0, "rail": "dry"},
     r"it had not stopped at the 60 s time limit \(\d+\.\d m\)"),
    ("fixed:2000", {"speed_m_s": 3.0, "mass_t": 50.0, "slope_permille": 10.0, "rail": "wet"},
     r"a wheel locked \(\d+ % of the episode, \d+\.\d s\)"),
    ("fixed:1500+magnet", SHORT, None),
], ids=["past-40-m", "overshoot", "time-limit", "lock-up", "success"])
def test_each_broken_rule_is_named(policy, scenario, reason):
    import re

    from train.render_cmd import failure_reasons

    rec = A.record_frames(policy, scenario, every=1000)
    reasons = failure_reasons(rec)
    if reason is None:
        assert rec.success and reasons == []
    else:
        assert not rec.success and len(reasons) == 1 and re.fullmatch(reason, reasons[0]), reasons
