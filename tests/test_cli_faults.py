"""The CLI under faults (issue 10): one run per run folder, output paths checked before any
work, Ctrl-C, sane checkpoints, range errors, and fork safety of the batched env.

Every CLI case runs `python -m train.cli` in a subprocess, as a user would."""

from __future__ import annotations

import hashlib
import json
import math
import os
import pickle
import platform
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from train.benchmark import SUITES
from train.provenance import cpu_model
from train.training import checkpoint_period

REPO = Path(__file__).resolve().parents[1]
LIMIT_S = 300  # a bound so that a hang fails the test instead of blocking the suite


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_THREADING_LAYER")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env


def _sigint_default() -> None:  # a child of a background job may inherit SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def cli(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    """Run the CLI; stdout and stderr decoded as they are (`\\r` kept)."""
    res = subprocess.run([sys.executable, "-m", "train.cli", *map(str, args)], cwd=cwd,
                         env=_env(), capture_output=True, timeout=LIMIT_S,
                         preexec_fn=_sigint_default)
    return subprocess.CompletedProcess(res.args, res.returncode, res.stdout.decode(),
                                       res.stderr.decode())


def message_lines(stderr: str) -> list[str]:
    """stderr without blank lines and `\\r` progress lines."""
    return [ln for ln in stderr.split("\n") if ln.strip() and "\r" not in ln]


def assert_one_line_error(res: subprocess.CompletedProcess, *needles: str, rc: int = 2) -> str:
    assert res.returncode == rc, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr
    lines = message_lines(res.stderr)
    assert len(lines) == 1, res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def meta(path: Path) -> dict:
    return json.loads(path.with_name(path.name.removesuffix(".zip") + "_meta.json").read_text())


def saved_model(stdout: str) -> Path:
    line = next(ln for ln in stdout.splitlines() if ln.startswith("saved model: "))
    return Path(line.removeprefix("saved model: "))


TINY = ("--eval-freq", "0", "--no-progress")


@pytest.fixture(scope="module")
def first_run(tmp_path_factory) -> Path:
    """The issue's checkpoint-flood case: 64 steps, default PPO settings (16 envs x 256)."""
    out = tmp_path_factory.mktemp("run") / "D"
    res = cli("train", "--timesteps", "64", "--out", out, *TINY, cwd=out.parent)
    assert res.returncode == 0, res.stderr
    return out


# ---------------------------------------------------------------------------
# 1. a run folder is one run
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_meta_records_seed_steps_and_command(first_run):
    m = meta(first_run / "final_model.zip")
    assert m["seed"] == 0 and m["timesteps"] == 64
    assert m["timesteps_done"] == 4096  # one PPO rollout: 16 envs x 256 steps
    assert "train" in m["command"] and "--timesteps 64" in m["command"]
    assert m["run_id"]
    # where it ran: a fixed seed on another CPU or library version trains another model
    import numpy
    import torch
    assert m["machine"]["cpu"] == cpu_model() and m["machine"]["cores"] == os.cpu_count()
    assert m["machine"]["python"] == platform.python_version()
    assert m["machine"]["versions"]["numpy"] == numpy.__version__
    assert m["machine"]["versions"]["torch"] == torch.__version__


@pytest.mark.slow
def test_train_refuses_a_used_folder(first_run, tmp_path):
    before = md5(first_run / "final_model.zip")
    res = cli("train", "--timesteps", "64", "--seed", "1", "--out", first_run, *TINY, cwd=tmp_path)
    assert_one_line_error(res, "--out", str(first_run), "--resume", "--overwrite")
    assert md5(first_run / "final_model.zip") == before


@pytest.mark.slow
def test_overwrite_replaces_the_old_run(tmp_path):
    out = tmp_path / "D"
    common = ("--scenario", "slope-25", "--n-envs", "2", "--timesteps", "512", "--no-progress")
    first = cli("train", *common, "--eval-freq", "512", "--out", out, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert saved_model(first.stdout) == out / "best_model.zip"
    old_id = meta(out / "best_model.zip")["run_id"]

    second = cli("train", *common, "--eval-freq", "0", "--seed", "1", "--overwrite", "--out", out,
                 cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    path = saved_model(second.stdout)
    assert path == out / "final_model.zip"  # not the old run's best model
    assert not (out / "best_model.zip").exists() and not (out / "evaluations.npz").exists()
    m = meta(path)
    assert m["seed"] == 1 and m["run_id"] != old_id
    for ckpt in (out / "checkpoints").glob("model_*_steps.zip"):
        assert meta(ckpt)["run_id"] == m["run_id"]


@pytest.mark.slow
def test_overwrite_keeps_a_folder_that_is_not_a_run(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    res = cli("train", "--timesteps", "64", "--overwrite", "--out", out, *TINY, cwd=tmp_path)
    assert_one_line_error(res, "--overwrite", "notes.txt")
    assert (out / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_resume_continues_the_run(first_run, tmp_path):
    out = tmp_path / "D"
    shutil.copytree(first_run, out)
    with open(out / "final_model_vecnormalize.pkl", "rb") as fh:
        count_before = pickle.load(fh).obs_rms.count
    first_id = meta(out / "final_model.zip")["run_id"]

    res = cli("train", "--resume", "--timesteps", "8192", "--out", out, *TINY, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"from {out / 'final_model.zip'} (4096 of 8192 steps done)" in res.stdout
    m = meta(saved_model(res.stdout))
    assert m["timesteps_done"] == 8192 and m["timesteps"] == 8192
    assert m["seed"] == 0 and m["run_id"] == first_id
    assert m["resumed"][-1]["timesteps_done"] == 4096 and "--resume" in m["resumed"][-1]["command"]
    assert m["resumed"][-1]["machine"]["python"] == platform.python_version()
    with open(out / "final_model_vecnormalize.pkl", "rb") as fh:
        count_after = pickle.load(fh).obs_rms.count
    assert count_after > 1.5 * count_before  # the statistics went on, not from scratch
    assert [p.name for p in sorted((out / "checkpoints").glob("*_steps.zip"))] == [
        "model_4096_steps.zip", "model_8192_steps.zip"]


@pytest.mark.slow
def test_resume_errors(first_run, tmp_path):
    res = cli("train", "--resume", "--seed", "5", "--timesteps", "8192", "--out", first_run,
              *TINY, cwd=tmp_path)
    assert_one_line_error(res, "--seed", "5")
    res = cli("train", "--resume", "--out", tmp_path / "empty", *TINY, cwd=tmp_path)
    assert_one_line_error(res, "--resume")
    res = cli("train", "--resume", "--overwrite", "--out", first_run, *TINY, cwd=tmp_path)
    assert res.returncode == 2 and "not allowed with argument" in res.stderr
    assert "Traceback" not in res.stderr


# ---------------------------------------------------------------------------
# 2. output paths are checked before any work; other OSErrors are one line
# ---------------------------------------------------------------------------
@pytest.fixture()
def a_file(tmp_path) -> Path:
    f = tmp_path / "a_file"
    f.write_text("x")
    return f


TRAIN = ["train", "--timesteps", "64", *TINY]
EVALUATE = ["evaluate", "--policy", "slip", "--scenarios", "paper-stage1", "--episodes", "1",
            "--no-plots"]


@pytest.mark.parametrize("command, bad", [
    (TRAIN, "file"), (TRAIN, "under_file"), (TRAIN, "proc"), (EVALUATE, "proc"),
    (["compare", "--model", "default", "--cases", "1", "--workers", "1"], "under_file"),
    (["reproduce", "--workers", "1"], "file"),
], ids=["train-file", "train-under-file", "train-proc", "evaluate", "compare", "reproduce"])
@pytest.mark.slow
def test_unusable_out_fails_first(command, bad, a_file, tmp_path):
    out = {"file": a_file, "under_file": a_file / "sub", "proc": Path("/proc/minebrake-x")}[bad]
    res = cli(*command, "--out", out, cwd=tmp_path)
    assert_one_line_error(res, "--out", str(out))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing was written


def test_os_error_while_writing_is_one_line(tmp_path):
    out = tmp_path / "E"
    (out / "results.csv").mkdir(parents=True)  # the report cannot replace a folder
    res = cli(*EVALUATE, "--out", out, cwd=tmp_path)
    assert_one_line_error(res, "results.csv")


# ---------------------------------------------------------------------------
# 3. Ctrl-C
# ---------------------------------------------------------------------------
class Running:
    """A CLI command in the background, its output collected as it comes."""

    def __init__(self, *args: object, cwd: Path) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "train.cli", *map(str, args)],
                                     cwd=cwd, env=_env(), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, preexec_fn=_sigint_default)
        self.out, self.err = bytearray(), bytearray()
        self._readers = [threading.Thread(target=self._read, args=(s, b), daemon=True)
                         for s, b in ((self.proc.stdout, self.out), (self.proc.stderr, self.err))]
        for t in self._readers:
            t.start()

    @staticmethod
    def _read(stream, buf: bytearray) -> None:
        while chunk := stream.read1(4096):
            buf.extend(chunk)

    def wait_for(self, ready) -> None:
        """Poll until ready() holds; fail if the command ends first."""
        deadline = time.monotonic() + LIMIT_S
        while not ready():
            if self.proc.poll() is not None:
                pytest.fail(f"ended before the interrupt: rc {self.proc.returncode}\n"
                            f"{self.out.decode()}\n{self.err.decode()}")
            assert time.monotonic() < deadline, "never got ready"
            time.sleep(0.1)

    def interrupt(self) -> tuple[int, str, str]:
        self.proc.send_signal(signal.SIGINT)
        rc = self.proc.wait(timeout=LIMIT_S)
        for t in self._readers:
            t.join(timeout=10)
        return rc, self.out.decode(), self.err.decode()

    def has_loaded(self, name: str) -> bool:
        """The process has mapped a library whose path holds `name` (imports under way)."""
        try:
            return name in Path(f"/proc/{self.proc.pid}/maps").read_text()
        except OSError:
            return False


@pytest.mark.slow
def test_sigint_during_train_saves_a_loadable_model(tmp_path):
    out = tmp_path / "D"
    run = Running("train", "--timesteps", "10000000", "--n-envs", "2", "--checkpoints", "0",
                  "--out", out, *TINY, cwd=tmp_path)
    run.wait_for(lambda: (out / "tb").is_dir())  # learning has started
    rc, stdout, stderr = run.interrupt()
    assert rc == 130, stderr
    assert "Traceback" not in stderr
    lines = message_lines(stderr)
    assert len(lines) == 1 and str(out / "interrupted_model.zip") in lines[0], stderr
    model = out / "interrupted_model.zip"
    m = meta(model)
    assert m["interrupted"] is True and m["seed"] == 0
    assert f"the {m['timesteps_done']} steps done" in lines[0]
    assert (out / "interrupted_model_vecnormalize.pkl").is_file()
    assert not list(out.glob(".tmp-*"))
    ev = cli("evaluate", "--policy", model, "--scenarios", "paper-stage1", "--episodes", "1",
             "--no-plots", "--json", "--out", tmp_path / "E", cwd=tmp_path)
    assert ev.returncode == 0, ev.stderr
    assert str(model) in json.loads(ev.stdout)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc")
def test_sigint_during_imports_leaves_no_empty_folder(tmp_path):
    out = tmp_path / "D"
    run = Running("train", "--timesteps", "10000000", "--out", out, *TINY, cwd=tmp_path)
    run.wait_for(lambda: run.has_loaded("numba"))  # inside main, importing the commands
    rc, _, stderr = run.interrupt()
    assert rc == 130 and "Traceback" not in stderr, stderr
    assert len(message_lines(stderr)) == 1 and "interrupted" in stderr
    assert not out.exists() or (out / "interrupted_model.zip").is_file()


def _evaluate_started(run: Running, _out: Path) -> bool:
    return b"evaluated" in run.err


def _compare_started(run: Running, _out: Path) -> bool:
    return b"2/3 benchmarking" in run.out


def _fig3_written(_run: Running, out: Path) -> bool:
    return (out / "fig3.png").is_file()


def _imports_done(run: Running, _out: Path) -> bool:
    return run.has_loaded("numba")


@pytest.mark.parametrize("command, ready, complete", [
    (["evaluate", "--policy", "slip", "--scenarios", "slopes", "--workers", "1", "--no-plots"],
     _evaluate_started, "results.json"),
    (["compare", "--model", "default", "--cases", "40", "--workers", "1"],
     _compare_started, "results.json"),
    (["reproduce", "--workers", "1"], _fig3_written, "reproduction.md"),
    (["mass", "--workers", "1", "--slopes", "5", "15", "25", "35", "45", "--policy", "oracle"],
     _imports_done, None),
], ids=["evaluate", "compare", "reproduce", "mass"])
@pytest.mark.slow
def test_sigint_other_commands(command, ready, complete, tmp_path):
    if ready is _imports_done and not Path("/proc/self/maps").exists():
        pytest.skip("needs /proc")
    out = tmp_path / "O"
    args = command if command[0] == "mass" else [*command, "--out", out]
    run = Running(*args, cwd=tmp_path)
    run.wait_for(lambda: ready(run, out))
    rc, _, stderr = run.interrupt()
    assert rc == 130, stderr
    assert "Traceback" not in stderr, stderr
    lines = message_lines(stderr)
    assert lines == [f"minebrake {command[0]}: interrupted"], stderr
    if complete is not None:
        assert not (out / complete).exists()  # no report claims a complete result


# ---------------------------------------------------------------------------
# 4. checkpoints
# ---------------------------------------------------------------------------
@pytest.mark.slow
def test_checkpoint_flood_is_gone(first_run):
    ckpts = sorted((first_run / "checkpoints").glob("model_*_steps.zip"))
    assert 1 <= len(ckpts) <= 10  # the issue saw 256
    steps = sorted(int(p.name.split("_")[1]) for p in ckpts)
    assert all(s % 4096 == 0 for s in steps)  # whole rollouts (16 envs x 256 steps)


@pytest.mark.parametrize("timesteps", [1, 64, 1000, 4096, 123_457, 1_000_000, 10**8])
@pytest.mark.parametrize("rollout", [32, 512, 4096])
@pytest.mark.parametrize("wanted", [1, 3, 10])
def test_checkpoint_period(timesteps, rollout, wanted):
    period = checkpoint_period(timesteps, rollout, wanted)
    assert period >= rollout and period % rollout == 0
    collected = math.ceil(timesteps / rollout) * rollout  # PPO runs whole rollouts
    assert collected // period <= wanted


# ---------------------------------------------------------------------------
# 5. range errors
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("flag", ["--eval-freq", "--checkpoints"])
def test_negative_counts_are_range_errors(flag, tmp_path):
    res = cli("train", "--timesteps", "64", flag, "-5", "--out", tmp_path / "D", cwd=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"argument {flag}: must be >= 0, got -5" in res.stderr.splitlines()[-1]
    assert not (tmp_path / "D").exists()


# ---------------------------------------------------------------------------
# 8. fork safety
# ---------------------------------------------------------------------------
FORK_SCRIPT = """
import math, multiprocessing as mp
import gymnasium as gym, numba
import envs

venv = gym.make_vec("MineTrainBraking-v2", num_envs=4)
venv.reset(seed=0)
venv.action_space.seed(0)
for _ in range(3):
    venv.step(venv.action_space.sample())
print("layer", numba.threading_layer())

def child(q):
    w = gym.make_vec("MineTrainBraking-v2", num_envs=3)
    w.reset(seed=1)
    _, r, *_ = w.step(w.action_space.sample())
    q.put(float(r.sum()))

ctx = mp.get_context("fork")
q = ctx.Queue()
p = ctx.Process(target=child, args=(q,))
p.start()
p.join(timeout=120)
assert p.exitcode == 0, p.exitcode
assert math.isfinite(q.get(timeout=10))
a = gym.vector.AsyncVectorEnv([lambda: gym.make("MineTrainBraking-v2")] * 2, context="fork")
a.reset(seed=0)
_, r, *_ = a.step(a.action_space.sample())
assert r.shape == (2,)
a.close()
print("ok")
"""


@pytest.mark.slow
def test_fork_after_the_batched_env_ran(tmp_path):
    script = tmp_path / "fork_check.py"
    script.write_text(FORK_SCRIPT)
    res = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=_env(),
                         capture_output=True, text=True, timeout=LIMIT_S)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.splitlines()[-1] == "ok"
    layer = res.stdout.splitlines()[0].split()[1]
    assert layer in ("tbb", "workqueue"), layer  # not GNU OpenMP


@pytest.mark.slow
def test_the_main_job_runs_twice_in_a_row(tmp_path):
    out = tmp_path / "cmp"
    args = ("compare", "--timesteps", "512", "--cases", "1", "--workers", "1", "--out", out)
    first = cli(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    run1 = meta(out / "seed0" / "final_model.zip")["run_id"]
    (out / "seed0" / "best_model.zip").write_bytes(b"stale")  # must not survive the rerun
    second = cli(*args, cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    assert "replacing the previous comparison" in second.stdout
    assert meta(out / "seed0" / "final_model.zip")["run_id"] != run1
    best = out / "seed0" / "best_model.zip"
    assert not best.exists() or best.read_bytes() != b"stale"
    res = json.loads((out / "results.json").read_text())["results"]
    assert res["all"]["learned (this run)"]["cases"] == len(SUITES)  # one case per suite


def test_a_ctrl_c_where_it_would_be_lost_comes_again_after_it():
    """A SIGINT handled in importlib's or llvmlite's frames (a module lock's weakref callback,
    numba's compile callbacks: CPython would swallow the KeyboardInterrupt there) does not
    raise there; it is sent again and raises in the command's own code. Elsewhere it raises
    at once."""
    import types

    from train.cli import main, on_sigint

    # Python's handler, whatever the test runner inherited (a background job ignores SIGINT)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert main(["benchmark", "--cases", "0"]) == 2  # main puts Python's handler back
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        assert main(["benchmark", "--cases", "0"]) == 2  # an ignored Ctrl-C stays ignored
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, inherited)
    with pytest.raises(KeyboardInterrupt):
        on_sigint(signal.SIGINT, sys._getframe())
    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        for where in ("<frozen importlib._bootstrap>",  # a module lock's weakref callback
                      os.path.join(os.sep, "venv", "llvmlite", "binding", "executionengine.py")):
            frame = types.SimpleNamespace(f_code=types.SimpleNamespace(co_filename=where))
            on_sigint(signal.SIGINT, frame)  # returns: the import or the compile goes on
            t0 = time.monotonic()
            with pytest.raises(KeyboardInterrupt):
                while time.monotonic() - t0 < 5.0:
                    time.sleep(0.01)
            assert time.monotonic() - t0 < 1.0
    finally:
        signal.signal(signal.SIGINT, old)


def test_version_is_the_installed_package_version(capsys):
    from importlib.metadata import version

    from train.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"minebrake {version('minebrake')}"


def test_the_help_is_a_users_description_and_lists_every_command(capsys):
    from train.cli import COMMANDS, DESCRIPTION, main

    with pytest.raises(SystemExit):
        main(["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert " ".join(DESCRIPTION.split()) in out
    assert "add_parser" not in out and "subcommand" not in out  # no developer docstring
    assert len(COMMANDS) >= 10 and "leaderboard" in out and "benchmark" in out


@pytest.mark.parametrize("command, shown", [
    ("benchmark", ["--cases CASES distinct cases per suite (default: 100)",
                   "--workers WORKERS worker processes (default: 2)",
                   "(default: results/benchmark)", "(default: process)"]),
    ("evaluate", ["(default: 8)", "(default: 0)", "(default: results/evaluate)"]),
    ("compare", ["(default: results/compare)"]),
    ("leaderboard", ["(default: standard output)"]),
], ids=["benchmark", "evaluate", "compare", "leaderboard"])
def test_subcommand_help_shows_the_defaults_once(capsys, command, shown):
    from train.cli import main

    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for text in shown:
        assert text in out, text
    assert "(default: None)" not in out and "(default: False)" not in out
    assert "default: 100) (default" not in out and out.count("(default: results/") <= 1


@pytest.mark.parametrize("spec, exists", [("const60.py:Const60", True),
                                          ("nowhere.py:Const60", False)])
def test_a_spec_with_py_says_to_write_the_module_name_without_it(tmp_path, monkeypatch, capsys,
                                                                  spec, exists):
    from train.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))  # the spec's import appends the folder
    if exists:
        (tmp_path / "const60.py").write_text("class Const60:\n    def predict(self, obs, "
                                             "state=None, episode_start=None, "
                                             "deterministic=True):\n        return [0.0], state\n")
    assert main(["benchmark", "--policy", spec, "--cases", "1", "--out", "b"]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    module = spec.split(".py")[0]
    assert len(lines) == 1 and lines[0].startswith("minebrake benchmark: error:"), lines
    assert lines[0].endswith(f"; write the module name without .py: {module}:Const60"), lines[0]
    sys.modules.pop("const60", None)
    assert not (tmp_path / "b").exists()
