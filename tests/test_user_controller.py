"""A controller of the user's own, the README's SlipThreshold, runs under the safety supervisor
exactly as it runs bare: the supervisor hands it the observation in the shape it was given
(one vector for one, a batch for a batch), and the commands the README shows run it by spec,
bare and ``supervised:``, from a folder outside the repository (benchmark, render, evaluate,
compare)."""

from __future__ import annotations

import csv
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import custom
from agents.loading import load_policy
from agents.supervisor import Supervisor
from envs.observation import SENSOR_OBS_NAMES
from train import benchmark as B
from train.evaluation import make_env

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
SPEC = "my_controller:SlipThreshold"
SUPERVISED = f"supervised:{SPEC}"
BARE_LABEL, SUPERVISED_LABEL = "slip-threshold", "slip-threshold+supervisor"
N_OBS = len(SENSOR_OBS_NAMES)
#: runs train.cli as the `minebrake` console script does (the current folder not on sys.path),
#: where the console script itself is not installed beside this interpreter
LAUNCHER = ("import os, sys; sys.path[:] = [p for p in sys.path if p not in ('', os.getcwd())]; "
            "from train.cli import main; sys.exit(main(sys.argv[1:]))")


def readme_section() -> str:
    """The README's "Your own controller" section."""
    text = README.read_text()
    start = text.index("## Your own controller")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def readme_controller() -> str:
    """The section's python block: the file my_controller.py, as the user writes it."""
    code = re.search(r"```python\n(.*?)```", readme_section(), re.S)
    assert code is not None and "class SlipThreshold" in code.group(1)
    return code.group(1)


def readme_benchmark() -> list[str]:
    """The section's `minebrake benchmark` command, as arguments after `minebrake`."""
    line = next(ln for ln in readme_section().splitlines()
                if ln.startswith("minebrake benchmark "))
    return shlex.split(line)[1:]


@pytest.fixture
def user_folder(tmp_path, monkeypatch):
    """A folder outside the repository holding the README's controller as my_controller.py,
    as the current folder; sys.path, sys.modules and the caches restored afterwards."""
    folder = tmp_path / "mine"
    folder.mkdir()
    assert REPO not in folder.resolve().parents
    (folder / "my_controller.py").write_text(readme_controller())
    monkeypatch.chdir(folder)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(folder))])
    monkeypatch.setattr(custom, "_INFO", {})
    monkeypatch.setattr(B.running, "_POLICIES", {})
    yield folder
    sys.modules.pop("my_controller", None)


def minebrake(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    """The console command `minebrake ARGS` run in `cwd`."""
    script = Path(sys.executable).with_name("minebrake")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-c", LAUNCHER]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return subprocess.run([*cmd, *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)


def episodes(path: Path) -> list[dict[str, str]]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


# ---------------------------------------------------------------------------
# the shapes the supervisor hands on
# ---------------------------------------------------------------------------
class ShapeSpy:
    """Records the shape of every observation and episode_start it is given; answers in the
    observation's shape (one action for one, a batch for a batch)."""

    name = "spy"
    env_kwargs = {"observation": "sensors", "per_axle": True}

    def __init__(self) -> None:
        self.shapes: list[tuple[int, ...]] = []
        self.starts: list[object] = []

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        self.shapes.append(obs.shape)
        self.starts.append(episode_start)
        act = np.array([0.0, 0.0, 1.0], np.float32)
        return (act if obs.ndim == 1 else np.tile(act, (obs.shape[0], 1))), state


def _observations(n: int, seed: int = 0) -> np.ndarray:
    """`n` sensors observations of the env's first steps (a fault-free train)."""
    env = make_env("paper-stage2", observation="sensors", per_axle=True)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(n - 1):
        obs, *_ = env.step(np.array([0.0, 0.0, 1.0], np.float32))
        out.append(obs)
    env.close()
    return np.array(out, dtype=np.float32)


def test_the_supervisor_hands_the_controller_the_shape_it_was_given():
    obs = _observations(3)
    spy = ShapeSpy()
    sup = Supervisor(spy)
    a, _ = sup.predict(obs[0], episode_start=np.array([True]))
    assert a.shape == (3,) and spy.shapes[-1] == (N_OBS,)
    assert spy.starts[-1].shape == (1,) and bool(spy.starts[-1][0])  # as given
    a, _ = sup.predict(obs[1])
    assert a.shape == (3,) and spy.shapes[-1] == (N_OBS,) and spy.starts[-1] is None
    sup.reset()
    batch = np.stack([obs[0], obs[0], obs[0], obs[0]])
    a, _ = sup.predict(batch, episode_start=np.ones(4, bool))
    assert a.shape == (4, 3) and spy.shapes[-1] == (4, N_OBS)


def test_the_readme_controller_predicts_one_action_under_the_supervisor(user_folder):
    obs = _observations(5)
    sup = load_policy(SUPERVISED)
    bare = load_policy(SPEC)
    assert isinstance(sup, Supervisor) and type(sup.inner).__name__ == "SlipThreshold"
    sup.reset()
    bare.reset()
    for t, o in enumerate(obs):
        a_sup, _ = sup.predict(o, episode_start=np.array([t == 0]))
        a_bare, _ = bare.predict(o, episode_start=np.array([t == 0]))
        assert a_sup.shape == a_bare.shape == (3,)
        assert a_sup.dtype == np.float32
    assert sup.diagnostics()["isolated"] == {}


@pytest.mark.parametrize("spec", ["slip", pytest.param("default", marks=pytest.mark.slow)])
def test_a_shipped_controller_gives_the_same_actions_for_one_observation_and_a_batch_of_one(spec):
    obs = _observations(30)
    one, batch = load_policy(spec), load_policy(spec)
    assert isinstance(one, Supervisor)
    one.reset()
    batch.reset()
    for t, o in enumerate(obs):
        start = np.array([t == 0])
        a1, _ = one.predict(o, episode_start=start)
        ab, _ = batch.predict(o[None], episode_start=start)
        assert a1.shape == (3,) and ab.shape == (1, 3)
        np.testing.assert_array_equal(a1, ab[0])


def test_an_action_of_the_wrong_shape_or_not_finite_is_a_clear_error():
    class Wrong(ShapeSpy):
        name = "wrong"

        def __init__(self, action):
            super().__init__()
            self.action = action

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return self.action, state

    obs = _observations(1)[0]
    with pytest.raises(ValueError, match=rf"wrong: the controller under the supervisor "
                       rf"returned an action of shape \(1, 3\) for an observation of shape "
                       rf"\({N_OBS},\); expected \(2,\) or \(3,\)"):
        Supervisor(Wrong(np.zeros((1, 3), np.float32))).predict(obs)
    with pytest.raises(ValueError, match=r"non-finite action \[nan, 0.0, 1.0\]"):
        Supervisor(Wrong(np.array([np.nan, 0.0, 1.0], np.float32))).predict(obs)


class Recorder:
    """Passes through to `inner`, recording what it was given and what it answered."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.env_kwargs = inner, inner.name, inner.env_kwargs
        self.seen: list[np.ndarray] = []
        self.answered: list[np.ndarray] = []

    def reset(self) -> None:
        self.inner.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.seen.append(np.array(observation))
        act, state = self.inner.predict(observation, state, episode_start, deterministic)
        self.answered.append(np.array(act, dtype=np.float32))
        return act, state


def _episode(policy, env, seed: int) -> tuple[list[np.ndarray], list[np.ndarray], dict]:
    """Every observation and action of one episode, as train.evaluation.run_episode runs it."""
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "bind"):
        policy.bind(env)
    policy.reset()
    seen, acts, start = [], [], True
    while True:
        act, _ = policy.predict(obs, episode_start=np.array([start]), deterministic=True)
        start = False
        seen.append(obs.copy())
        acts.append(np.array(act))
        obs, _, terminated, truncated, info = env.step(act)
        if terminated or truncated:
            return seen, acts, info


def test_bare_and_supervised_episodes_are_equal_until_the_supervisor_intervenes(user_folder):
    """On fault-free benchmark cases the supervised controller sends the env what the bare
    one sends, step for step, until the supervisor first changes what the controller reads
    (a stand-in) or what it commands (the timer, the fallback)."""
    SlipThreshold = type(load_policy(SPEC))
    for case in B.make_cases("random", 2):
        env = make_env(case.config, **{**SlipThreshold.env_kwargs, **case.env_kwargs})
        bare_obs, bare_act, bare_info = _episode(SlipThreshold(), env, case.seed)
        rec = Recorder(SlipThreshold())
        sup = Supervisor(rec)
        sup_obs, sup_act, sup_info = _episode(sup, env, case.seed)
        env.close()
        assert all(o.shape == (N_OBS,) for o in rec.seen)
        changed = [t for t in range(len(sup_obs))
                   if not np.array_equal(rec.seen[t], sup_obs[t])
                   or not np.array_equal(rec.answered[t], sup_act[t])]
        k = changed[0] if changed else len(sup_obs)
        assert k >= 1, case.id  # the first observation of a fault-free case is never changed
        for t in range(min(k + 1, len(sup_obs))):
            np.testing.assert_array_equal(sup_obs[t], bare_obs[t])
        for t in range(k):
            np.testing.assert_array_equal(sup_act[t], bare_act[t])
        if not changed:
            assert len(sup_obs) == len(bare_obs)
            assert sup_info["stop_distance_m"] == bare_info["stop_distance_m"]


def test_a_two_case_benchmark_runs_the_readme_controller_bare_and_supervised(user_folder):
    rows = B.run_benchmark([SPEC, SUPERVISED], ["random"], cases=2, workers=1)
    by = {(r["policy"], r["case"]): r for r in rows}
    for label in (BARE_LABEL, SUPERVISED_LABEL):
        assert {c for p, c in by if p == label} == {"random-000", "random-001"}
    for case in ("random-000", "random-001"):
        bare, sup = by[(BARE_LABEL, case)], by[(SUPERVISED_LABEL, case)]
        assert bare["supervised"] is False and sup["supervised"] is True
        assert sup["steps"] >= 1 and bare["steps"] >= 1
        assert sup["false_alarm"] is False  # a fault-free case
    meta = B.report_meta(["random"], 2, rows, B.with_reference([SPEC, SUPERVISED]))
    assert meta["controllers"][SUPERVISED_LABEL]["supervised"] is True
    assert meta["controllers"][BARE_LABEL]["supervised"] is False


# ---------------------------------------------------------------------------
# the console commands, from the user's folder
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_the_readme_benchmark_command_runs_bare_and_supervised(user_folder):
    args = readme_benchmark()  # the tiny flags after it win over the README's sizes
    policies = [args[i + 1] for i, a in enumerate(args) if a == "--policy"]
    assert args[0] == "benchmark" and policies == [SPEC, SUPERVISED]
    res = minebrake(*args, "--suites", "random", "faults", "--cases", "2", "--workers", "1",
                    cwd=user_folder)
    assert res.returncode == 0, res.stderr
    out = user_folder / args[args.index("--out") + 1]
    for name in ("results.md", "results.json", "episodes.csv", "results.csv"):
        assert (out / name).is_file(), name
    eps = episodes(out / "episodes.csv")
    cases = sorted(e["case"] for e in eps if e["policy"] == "oracle")
    assert {"random-000", "random-001", "faults-000", "faults-001"} <= set(cases)
    for label, supervised in ((BARE_LABEL, "False"), (SUPERVISED_LABEL, "True")):
        mine = [e for e in eps if e["policy"] == label]
        assert sorted(e["case"] for e in mine) == cases  # every case the reference ran
        assert {e["supervised"] for e in mine} == {supervised}
    for e in eps:  # the supervision columns: filled for the supervised run only
        if e["policy"] == SUPERVISED_LABEL:
            assert float(e["timer_s"]) >= 0.0 and e["false_alarm"] in ("True", "False")
        elif e["policy"] == BARE_LABEL:
            assert e["timer_s"] == "" and e["isolated"] == "" and e["false_alarm"] == "False"
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["controllers"][SUPERVISED_LABEL]["supervised"] is True
    assert meta["controllers"][BARE_LABEL]["supervised"] is False
    md = (out / "results.md").read_text()
    assert f"| random | {BARE_LABEL} |" in md and f"| random | {SUPERVISED_LABEL} |" in md
    supervision = next(sec for sec in md.split("\n## ") if "supervisor" in sec.splitlines()[0])
    assert f"| faults | {SUPERVISED_LABEL} |" in supervision
    page = user_folder / "board.md"
    res = minebrake("leaderboard", "--results", out / "results.json", "--out", page,
                    cwd=user_folder)
    assert res.returncode == 0, res.stderr
    board = page.read_text()
    assert BARE_LABEL in board and SUPERVISED_LABEL in board


@pytest.mark.slow
def test_render_runs_the_readme_controller_bare_and_supervised(user_folder):
    runs = {}
    for spec, name in ((SPEC, "bare.gif"), (SUPERVISED, "supervised.gif")):
        res = minebrake("render", "--policy", spec, "--scenario", "random-000", "--every", "5",
                        "--out", f"render/{name}", "--json", cwd=user_folder)
        assert res.returncode == 0, res.stderr
        runs[spec] = json.loads(res.stdout)
        gif = user_folder / "render" / name
        assert gif.read_bytes()[:4] == b"GIF8"
        assert runs[spec]["frames"] >= 2 and runs[spec]["steps"] >= runs[spec]["frames"]
    assert runs[SPEC]["policy"] == BARE_LABEL
    assert runs[SUPERVISED]["policy"] == SUPERVISED_LABEL
    assert runs[SPEC]["seed"] == runs[SUPERVISED]["seed"]  # the case's own seed


@pytest.mark.slow
def test_evaluate_runs_the_readme_controller_bare_and_supervised(user_folder):
    res = minebrake("evaluate", "--policy", SPEC, "--policy", SUPERVISED, "--scenarios",
                    "paper-stage2", "--episodes", "1", "--no-plots", "--json", "--workers", "1",
                    "--out", "ev", cwd=user_folder)
    assert res.returncode == 0, res.stderr
    ev = json.loads(res.stdout)
    for label in (BARE_LABEL, SUPERVISED_LABEL):
        assert ev[label]["paper-stage2"]["episodes"] == 1
    assert any(p.is_file() for p in (user_folder / "ev").iterdir())


@pytest.mark.slow
def test_compare_benchmarks_the_readme_controller_bare_and_supervised(user_folder):
    """`compare --model default` (no training) with one case per suite."""
    res = minebrake("compare", "--model", "default", "--cases", "1", "--workers", "1",
                    "--policy", SPEC, "--policy", SUPERVISED, "--out", "cmp", cwd=user_folder)
    assert res.returncode == 0, res.stderr
    out = user_folder / "cmp"
    for name in ("results.md", "results.json", "episodes.csv", "headline.md"):
        assert (out / name).is_file(), name
    eps = episodes(out / "episodes.csv")
    suites = {e["suite"] for e in eps}
    assert len(suites) == len(B.SUITES)
    cases = sorted(e["case"] for e in eps if e["policy"] == "oracle")
    for label, supervised in ((BARE_LABEL, "False"), (SUPERVISED_LABEL, "True")):
        mine = [e for e in eps if e["policy"] == label]
        assert sorted(e["case"] for e in mine) == cases  # every case of every suite
        assert {e["supervised"] for e in mine} == {supervised}
    headline = (out / "headline.md").read_text()
    assert f"| {BARE_LABEL} |" in headline and f"| {SUPERVISED_LABEL} |" in headline
    assert "under the safety supervisor" in headline.split(f"| {SUPERVISED_LABEL} |")[1] \
        .splitlines()[0]


@pytest.mark.slow
def test_a_direct_sb3_model_of_the_sensors_observation_gets_one_observation_too():
    """An SB3 model (untrained, the `sensors` observation) under the supervisor: one
    observation in, one action out, as SB3's own predict gives it."""
    from stable_baselines3 import PPO

    from agents.loading import SB3Policy

    env = make_env("paper-stage2", observation="sensors", per_axle=True)
    model = PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=0, device="cpu")
    policy = SB3Policy(model, None, {"env_kwargs": {"observation": "sensors"}}, "tiny")
    sup = Supervisor(policy).bind(env)
    obs = _observations(2)
    a, _ = sup.predict(obs[0], episode_start=np.array([True]))
    assert a.shape == (3,)
    bare, _ = model.predict(obs[0], deterministic=True)
    assert bare.shape == (3,)
    a, _ = sup.predict(obs, episode_start=np.ones(2, bool))
    assert a.shape == (2, 3)
    env.close()
