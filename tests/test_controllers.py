"""Controllers of the user's own (docs/controllers.md): the spec package.module:attr in the
commands and in run_benchmark, the doc's worked example run from a folder outside the
repository, controller objects in this process and in workers, and one-line errors."""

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
from agents.loading import describe, load_policy, parse_spec
from envs.observation import OBS_SCALE, SENSOR_OBS_NAMES
from train import benchmark as B

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "controllers.md"
SPEC = "my_controller:SlipThreshold"
#: runs train.cli as the `minebrake` console script does: the current folder not on sys.path
LAUNCHER = ("import os, sys; sys.path[:] = [p for p in sys.path if p not in ('', os.getcwd())]; "
            "from train.cli import main; sys.exit(main(sys.argv[1:]))")

BAD = '''
import numpy as np


class NoPredict:
    name = "no-predict"


class Raises:
    def __init__(self):
        raise RuntimeError("boom")


NOT_CALLABLE = 3


class BadEnvKwargs:
    env_kwargs = ["observation", "sensors"]

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(2, np.float32), state


class NotABool:
    privileged = "yes"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(2, np.float32), state


class NamedOracle:
    name = "oracle"

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(2, np.float32), state


def no_predict():
    return NoPredict()
'''


def example_code() -> str:
    """The worked example of docs/controllers.md (the python block with the class)."""
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), re.S)
    return next(b for b in blocks if "class SlipThreshold" in b)


def doc_commands() -> list[list[str]]:
    """The two commands of the worked example, as argument lists after `minebrake`."""
    text = DOC.read_text()
    block = re.search(r"```\n(minebrake benchmark .*?)```", text, re.S).group(1)
    return [shlex.split(line)[1:] for line in block.splitlines() if line.strip()]


@pytest.fixture
def user_folder(tmp_path, monkeypatch):
    """A folder outside the repository holding the example as my_controller.py (and broken
    controllers), as the current folder; sys.path, sys.modules and the caches restored."""
    folder = tmp_path / "mine"
    folder.mkdir()
    assert REPO not in folder.resolve().parents
    (folder / "my_controller.py").write_text(example_code())
    (folder / "bad_controllers.py").write_text(BAD)
    (folder / "broken_import.py").write_text("X = 1 / 0\n")
    monkeypatch.chdir(folder)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(folder))])
    monkeypatch.setattr(custom, "_INFO", {})
    monkeypatch.setattr(B.running, "_POLICIES", {})
    yield folder
    for name in ("my_controller", "bad_controllers", "broken_import"):
        sys.modules.pop(name, None)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env


def minebrake(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", LAUNCHER, *map(str, args)], cwd=cwd,
                          env=_env(), capture_output=True, text=True, timeout=600)


# ---------------------------------------------------------------------------
# the spec and the protocol
# ---------------------------------------------------------------------------
def test_a_spec_is_imported_from_the_current_folder_and_reports_under_its_name(user_folder):
    ps = parse_spec(SPEC)
    assert ps.kind == "custom" and ps.target == SPEC and ps.label == "slip-threshold"
    assert ps.observation == "sensors" and ps.privileged is False
    assert ps.root == str(user_folder)
    assert Path(sys.modules["my_controller"].__file__).parent == user_folder
    a, b = load_policy(SPEC), load_policy(SPEC)
    assert a is not b and type(a).__name__ == "SlipThreshold"  # a new controller per load


def test_a_controller_without_a_name_reports_under_its_spec(user_folder):
    (user_folder / "plain.py").write_text(
        "import numpy as np\n\n\ndef make():\n    return Plain()\n\n\nclass Plain:\n"
        "    def predict(self, observation, state=None, episode_start=None, deterministic=True):"
        "\n        return np.zeros(2, np.float32), state\n")
    try:
        ps = parse_spec("plain:make")
        assert ps.label == "plain:make"
        assert ps.observation == "full" and ps.privileged  # no env_kwargs: the full observation
    finally:
        sys.modules.pop("plain", None)


@pytest.mark.parametrize("spec, needle", [
    ("no_such_module_xyz:Ctl", "no module named 'no_such_module_xyz'"),
    ("my_controller.sub:Ctl", "no module named 'my_controller.sub'"),
    ("my_controller:Nope", "module 'my_controller' ("),
    ("bad_controllers:NoPredict", "NoPredict object has no predict("),
    ("bad_controllers:no_predict", "NoPredict object has no predict("),
    ("bad_controllers:Raises", "raised RuntimeError: boom"),
    ("bad_controllers:NOT_CALLABLE", "NOT_CALLABLE is a int, not a class or a factory"),
    ("bad_controllers:BadEnvKwargs", "env_kwargs must be a dict"),
    ("bad_controllers:NotABool", "privileged must be True or False"),
    ("broken_import:X", "importing 'broken_import' raised ZeroDivisionError"),
], ids=lambda v: str(v)[:30])
def test_a_bad_spec_is_a_clear_error_naming_it(user_folder, spec, needle):
    with pytest.raises(ValueError) as err:
        parse_spec(spec)
    msg = str(err.value)
    assert msg.startswith(f"policy {spec!r}") and needle in msg, msg
    assert "\n" not in msg


def test_a_controller_may_not_take_the_references_name(user_folder):
    with pytest.raises(ValueError, match="reports as 'oracle', the reference's name"):
        B.run_benchmark(["bad_controllers:NamedOracle"], ["patch"], cases=1, workers=1)


def test_the_docs_table_is_the_sensors_observation():
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \| [^|]+ \| [^|]+ \| ([\d.]+) \|$", DOC.read_text(),
                      re.M)
    assert [(int(i), n) for i, n, _ in rows] == list(enumerate(SENSOR_OBS_NAMES))
    assert all(float(scale) == OBS_SCALE[n] for _, n, scale in rows)


# ---------------------------------------------------------------------------
# the benchmark
# ---------------------------------------------------------------------------
def test_the_worked_example_runs_on_a_tiny_benchmark(user_folder):
    rows = B.run_benchmark([SPEC], ["patch"], cases=2, workers=1)
    mine = [r for r in rows if r["policy"] == "slip-threshold"]
    assert [r["case"] for r in mine] == ["patch-000", "patch-001"]
    assert {r["case"] for r in rows if r["policy"] == "oracle"} == {"patch-000", "patch-001"}
    for r in mine:
        assert isinstance(r["success"], bool) and isinstance(r["feasible"], bool)
        assert r["steps"] >= 1
        if r["success"]:
            assert 0.0 < r["stop_distance_m"] <= 40.0
    summary = B.summarize(rows)
    assert summary["all"]["slip-threshold"]["cases"] == 2
    meta = B.report_meta(["patch"], 2, rows, B.with_reference([SPEC]))
    assert meta["specs"] == [SPEC, "oracle"]
    assert meta["controllers"]["slip-threshold"] == {"spec": SPEC, "observation": "sensors",
                                                     "privileged": False, "supervised": False}
    assert meta["controllers"]["oracle"]["privileged"] is True
    json.dumps(meta)  # the results.json meta stays JSON


class Spy:
    """Full braking with the magnet down; counts its resets and keeps the envs it is bound to."""

    name = "spy"
    env_kwargs = {"observation": "sensors"}

    def __init__(self) -> None:
        self.resets, self.bound, self.calls = 0, [], 0

    def reset(self) -> None:
        self.resets += 1

    def bind(self, env) -> None:
        self.bound.append(env.unwrapped.config.observation)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        assert np.asarray(observation).shape == (len(SENSOR_OBS_NAMES),)
        return np.array([0.2, 1.0], np.float32), state


def test_an_object_runs_in_this_process_with_reset_and_bind_per_episode():
    spy = Spy()
    rows = B.run_benchmark([spy], ["patch"], cases=2, workers=1)
    mine = [r for r in rows if r["policy"] == "spy"]
    assert len(mine) == 2 and spy.resets == 2 and spy.bound == ["sensors", "sensors"]
    assert spy.calls == sum(r["steps"] for r in mine)
    assert B.report_meta(["patch"], 2, rows, [spy, "oracle"])["controllers"]["spy"] == {
        "spec": None, "object": f"{__name__}:Spy", "observation": "sensors", "privileged": False,
        "supervised": False}


def test_an_object_that_cannot_be_pickled_is_refused_for_workers():
    class Local(Spy):
        name = "local"

    with pytest.raises(ValueError, match="'local' cannot go to worker processes"):
        B.run_benchmark([Local()], ["patch"], cases=1, workers=2)


def test_an_object_without_predict_is_refused():
    with pytest.raises(ValueError, match="has no predict"):
        B.run_benchmark([object()], ["patch"], cases=1, workers=1)


@pytest.mark.parametrize("command", [
    ["benchmark", "--cases", "1", "--out", "out"],
    ["evaluate", "--scenarios", "paper-stage2", "--no-plots", "--out", "out"],
    ["mass", "--slopes", "30"],
    ["compare", "--model", "default", "--cases", "1", "--out", "out"],
    ["render", "--out", "out/x.gif"],
], ids=lambda c: c[0])
@pytest.mark.parametrize("spec", ["bad_controllers:NoPredict", "my_controller:Nope"])
def test_every_command_refuses_a_bad_spec_in_one_line(user_folder, capsys, command, spec):
    from train.cli import main

    before = sorted(p.name for p in user_folder.iterdir())
    assert main([*command, "--policy", spec]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"minebrake {command[0]}: error: policy {spec!r}"), lines[0]
    after = sorted(p.name for p in user_folder.iterdir() if p.name != "__pycache__")
    assert after == before  # it failed before any work


@pytest.mark.slow
def test_specs_and_objects_give_the_same_rows_in_workers_and_in_this_process(user_folder):
    """The spec travels to worker processes, which import the module themselves, and an
    object is pickled to them: both give this process's rows."""
    SlipThreshold = type(load_policy(SPEC))
    serial = B.run_benchmark([SlipThreshold()], ["patch"], cases=2, workers=1)
    by_object = B.run_benchmark([SlipThreshold()], ["patch"], cases=2, workers=2)
    by_spec = B.run_benchmark([SPEC], ["patch"], cases=2, workers=2)
    assert serial == by_object == by_spec and len(serial) == 4


@pytest.mark.slow
def test_the_docs_commands_benchmark_the_example_and_rank_it(user_folder):
    """The worked example's commands (the quick benchmark, the full one, the leaderboard), the
    quick one on a tiny benchmark (one suite, 2 cases), run as the console script runs them
    (the current folder not on sys.path); the leaderboard as written."""
    quick_args, full_args, board_args = doc_commands()
    assert quick_args[:3] == ["benchmark", "--cases", "20"] and SPEC in quick_args
    assert full_args[0] == "benchmark" and "--cases" not in full_args and SPEC in full_args
    assert board_args[:2] == ["leaderboard", "--results"]
    bench_args = [a for i, a in enumerate(quick_args) if i not in (1, 2)]
    res = minebrake(*bench_args, "--suites", "patch", "--cases", "2", "--workers", "2",
                    cwd=user_folder)
    assert res.returncode == 0, res.stderr
    out = user_folder / bench_args[bench_args.index("--out") + 1]
    assert board_args[2] == str(Path(bench_args[bench_args.index("--out") + 1]) / "results.json")
    with open(out / "episodes.csv") as fh:
        eps = [e for e in csv.DictReader(fh) if e["policy"] == "slip-threshold"]
    assert [e["case"] for e in eps] == ["patch-000", "patch-001"]
    assert all(e["success"] in ("True", "False") for e in eps)
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["command"].startswith(f"minebrake benchmark --policy {SPEC}")
    # as written: a 2-case run of one suite matches no shipped reference, so it is ranked
    # alone and the page names the references that exist
    res = minebrake(*board_args, cwd=user_folder)
    assert res.returncode == 0, res.stderr
    assert "slip-threshold" in res.stdout and "cases" in res.stdout
    assert not (user_folder / "docs").exists()
    page = user_folder / "board.md"
    res = minebrake(*board_args, "--out", page, cwd=user_folder)
    assert res.returncode == 0, res.stderr
    rows = [ln for ln in page.read_text().splitlines() if ln.startswith("| ") and "---" not in ln]
    assert any("slip-threshold" in r and "deployable" in r for r in rows)
    assert any("oracle (reference)" in r and "**privileged**" in r for r in rows)


@pytest.mark.slow
def test_evaluate_and_mass_run_a_spec(user_folder):
    res = minebrake("evaluate", "--policy", SPEC, "--scenarios", "paper-stage2", "--episodes",
                    "1", "--no-plots", "--json", "--workers", "2", "--out", "ev",
                    cwd=user_folder)
    assert res.returncode == 0, res.stderr
    ev = json.loads(res.stdout)
    assert ev["slip-threshold"]["paper-stage2"]["episodes"] == 1
    res = minebrake("mass", "--slopes", "30", "--policy", SPEC, "--device", "on", "--json",
                    "--workers", "2", cwd=user_folder)
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)["slip-threshold"]["30"]
    assert m["device"] is True and m["allowable_mass_t"] > 0.0


def test_describe_marks_privileged_controllers():
    class Reads:
        privileged = True
        env_kwargs = {"observation": "sensors"}

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return observation, state

    assert describe(Reads())["privileged"] is True
    assert describe("slip") == {"spec": "slip", "observation": "sensors", "privileged": False,
                                "supervised": True}
    assert describe("slip-bare")["supervised"] is False
    assert describe("best-fixed+magnet")["privileged"] is True
    assert describe("fixed:1147")["observation"] == "none"
    assert describe("default")["observation"] == "sensors"
    assert describe(str(REPO / "train" / "models" / "ppo_full.zip"))["privileged"] is True


def test_compare_drops_a_policy_it_runs_anyway_and_checks_the_others(user_folder, capsys):
    from train.compare_cmd import BASELINES, extra_policies

    assert extra_policies(["slip", SPEC, "oracle"], list(BASELINES)) == [SPEC]
    assert "--policy slip: benchmarked anyway" in capsys.readouterr().out
    with pytest.raises(ValueError, match="'slip-threshold' is given twice"):
        extra_policies([SPEC, SPEC], list(BASELINES))
    with pytest.raises(ValueError, match="has no attribute 'Nope'"):
        extra_policies(["my_controller:Nope"], list(BASELINES))
