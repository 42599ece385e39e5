"""Every command and Python snippet of README.md and docs/controllers.md, run as a user runs it.

The commands are the shell code blocks' lines and the inline `minebrake ...`, `python ...` and
`pip ...` spans; the snippets are the ```python blocks. COMMANDS and SNIPPETS below list each
one with its test form: the command as written, the same command with small flags (fewer
cases, one suite, one worker), or the reason it cannot run in a test. A doc command missing
from the table fails test_every_doc_command_is_listed, so a command that changes in a doc
changes here too. The commands run through the console script (`minebrake`) in a folder
outside the repository, the snippets as scripts (`python file.py`) in that folder.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/controllers.md")
SHELL_FENCES = ("", "bash", "sh", "shell", "console")
INLINE_RE = re.compile(r"`((?:(?:time )?minebrake|python3?|pip) [^`]+|\.ci/run)`")


@dataclass(frozen=True)
class Run:
    """Run `command` (bash, in the user's folder; None: as written); `slow` for the quick tier;
    `expect`: text the output must contain; `files`: paths it must write."""

    command: str | None = None
    slow: bool = True
    expect: tuple[str, ...] = ()
    files: tuple[str, ...] = ()


@dataclass(frozen=True)
class Skip:
    """A doc command that no test runs, and why."""

    reason: str


SMALL = "--cases 2 --suites random --workers 1"
MINE = "--policy my_controller:SlipThreshold --policy supervised:my_controller:SlipThreshold"
SETUP = "the venv and the install are the environment this test runs in (.ci/run installs the wheel in a fresh one)"

#: every doc command -> its test form
COMMANDS: dict[str, Run | Skip] = {
    # README.md, the two commands
    'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[rl]" && minebrake compare':
        Run("minebrake compare --timesteps 4096 --n-envs 2 --cases 1 --workers 1",
            files=("results/compare/headline.md",)),
    'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[dev,ray]" && python -m pytest -q':
        Skip("the test command itself: it runs this test"),
    # README.md, the quick path
    "minebrake compare --model default": Run("minebrake compare --model default --cases 1 --workers 1",
                                             files=("results/compare/headline.md",)),
    "minebrake benchmark --cases 20": Run(f"minebrake benchmark {SMALL}",
                                          files=("results/benchmark/results.json",)),
    "minebrake render --policy default --scenario paper-stage2 --out episode.gif":
        Run(files=("episode.gif",)),
    # README.md, your own controller (my_controller.py: its snippet, written by the fixture)
    f"minebrake benchmark --cases 20 {MINE} --out results/mine":
        Run(f"minebrake benchmark {SMALL} {MINE} --out results/mine",
            expect=("slip-threshold",), files=("results/mine/results.json",)),
    f"minebrake benchmark {MINE} --out results/mine":
        Run(f"minebrake benchmark --cases 2 --suites faults --workers 1 {MINE} --out results/mine",
            expect=("slip-threshold",), files=("results/mine/results.json",)),
    "minebrake leaderboard --results results/mine/results.json":
        Run(f"minebrake benchmark {SMALL} {MINE} --out results/mine && "
            "minebrake leaderboard --results results/mine/results.json",
            expect=("slip-threshold", "oracle")),
    # README.md, inline
    "pip install": Skip("names the tool in a sentence, not a command"),
    "pip wheel --no-deps -w dist .": Skip("builds the wheel of the clone; .ci/run builds and installs it"),
    "pip install -e .": Skip(SETUP),
    'pip install -e . "stable-baselines3>=2.3" tensorboard tqdm rich': Skip(SETUP),
    "minebrake compare": Skip("the main job, run above with small flags "
                              "(the first command's test form)"),
    'python -m pytest -q -m "not slow"': Skip("the test command itself: it runs this test"),
    "minebrake compare --model default --out docs/results":
        Run("minebrake compare --model default --cases 1 --workers 1 --out docs/results",
            files=("docs/results/headline.md",)),
    "minebrake reproduce --out docs/reproduction":
        Run("minebrake reproduce --out docs/reproduction --slopes 10 --torques 1100 1300 "
            "--workers 1", files=("docs/reproduction/reproduction.md",)),
    "minebrake mass --slopes 10 30 40 --policy best-fixed --policy best-fixed+load "
    "--policy best-fixed+magnet --policy oracle":
        Run("minebrake mass --slopes 10 --policy best-fixed --policy best-fixed+magnet"),
    # docs/controllers.md
    "minebrake benchmark --cases 20 --policy my_controller:SlipThreshold --out results/mine":
        Run(f"minebrake benchmark {SMALL} --policy my_controller:SlipThreshold --out results/mine",
            expect=("slip-threshold",), files=("results/mine/results.json",)),
    "minebrake benchmark --policy my_controller:SlipThreshold --out results/mine":
        Run("minebrake benchmark --cases 2 --suites patch --workers 1 "
            "--policy my_controller:SlipThreshold --out results/mine",
            expect=("slip-threshold",), files=("results/mine/results.json",)),
    "minebrake render --policy my_controller:SlipThreshold --scenario paper-stage2 "
    "--out results/mine/episode.gif": Run(files=("results/mine/episode.gif",)),
}


@dataclass(frozen=True)
class Script:
    """A Python snippet's test form: written to `file` in the user's folder and run with
    `python file` (`run=False`: a module the commands import); `replace` gives small
    arguments; `controller`: the doc whose my_controller.py it imports."""

    file: str
    run: bool = True
    slow: bool = False
    replace: tuple[tuple[str, str], ...] = ()
    controller: str | None = None
    expect: str | None = None


#: every Python snippet, by its doc and first line -> its test form
SNIPPETS: dict[tuple[str, str], Script] = {
    ("README.md", "import gymnasium as gym"):
        Script("env_loop.py", expect=r"^stopped \d+\.\d+ True$"),
    ("README.md", "# my_controller.py, in the folder you run minebrake from"):
        Script("my_controller.py"),
    ("docs/controllers.md",
     '"""my_controller.py: a slip-threshold brake controller on the sensors observation."""'):
        Script("my_controller.py"),
    ("docs/controllers.md", "from train.benchmark import run_benchmark, summarize"):
        Script("from_python.py", slow=True, controller="docs/controllers.md",
               replace=(("cases=10", "cases=2"),
                        # the doc's pool of 2 workers; DOC_TEST_WORKERS=1 on a shared machine
                        ("workers=2", f"workers={os.environ.get('DOC_TEST_WORKERS', '2')}")),
               expect=r"^[01](\.\d+)?$"),
}


def _blocks(text: str) -> list[tuple[str, str]]:
    """The fenced code blocks of a markdown text: (language, body)."""
    out, lang, buf = [], None, []
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("```"):
            if lang is None:
                lang, buf = s[3:].strip(), []
            else:
                out.append((lang, "\n".join(buf) + "\n"))
                lang = None
        elif lang is not None:
            buf.append(line)
    return out


def doc_commands(doc: str) -> list[str]:
    """The shell lines of `doc`'s code blocks (a trailing `  # comment` dropped) and its inline
    commands, in order."""
    text = (REPO / doc).read_text()
    out = []
    for lang, body in _blocks(text):
        if lang in SHELL_FENCES:
            for line in body.splitlines():
                line = re.sub(r"\s{2,}#.*$", "", line).strip()
                if line and not line.startswith("#"):
                    out.append(line)
    prose = re.sub(r"\s+", " ", "".join(text.split("```")[::2]))
    out += [m.group(1).strip() for m in INLINE_RE.finditer(prose)]
    return list(dict.fromkeys(out))


def doc_snippets(doc: str) -> dict[str, str]:
    """The ```python blocks of `doc`, by their first line."""
    return {body.splitlines()[0]: body for lang, body in _blocks((REPO / doc).read_text())
            if lang == "python"}


def _all_commands() -> list[tuple[str, str]]:
    return [(doc, c) for doc in DOCS for c in doc_commands(doc)]


def test_every_doc_command_is_listed():
    """Each command of the docs has its test form (or its reason) in COMMANDS, and COMMANDS
    holds no command that no doc shows any more."""
    shown = {c for _, c in _all_commands()}
    assert not shown - set(COMMANDS), f"doc commands without a test form: {sorted(shown - set(COMMANDS))}"
    assert not set(COMMANDS) - shown, f"test forms of no doc command: {sorted(set(COMMANDS) - shown)}"
    snippets = {(doc, first) for doc in DOCS for first in doc_snippets(doc)}
    assert snippets == set(SNIPPETS)


def test_the_two_commands_are_the_readmes():
    """The README's two commands, exactly: the main job and the tests."""
    commands = doc_commands("README.md")
    assert commands[:2] == [
        'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[rl]" && minebrake compare',
        'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[dev,ray]" && python -m pytest -q']


def test_the_readme_makes_the_registered_env():
    from envs.registration import ENV_ID

    loop = doc_snippets("README.md")["import gymnasium as gym"]
    assert f'gym.make("envs:{ENV_ID}"' in loop


def _env() -> dict[str, str]:
    """The user's environment: the venv's console scripts on PATH, no PYTHONPATH into the
    repository, one numba thread per process on the shared cores."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _write_controller(folder: Path, doc: str) -> None:
    first = next(f for (d, f), s in SNIPPETS.items() if d == doc and s.file == "my_controller.py")
    (folder / "my_controller.py").write_text(doc_snippets(doc)[first])


@pytest.fixture
def user_dir(tmp_path_factory) -> Path:
    """A folder of the user's own, outside the repository."""
    folder = tmp_path_factory.mktemp("user")
    assert REPO not in folder.resolve().parents
    return folder


def _cases() -> list:
    out = []
    for doc, command in _all_commands():
        form = COMMANDS.get(command)
        marks = [pytest.mark.slow] if isinstance(form, Run) and form.slow else []
        out.append(pytest.param(doc, command, marks=marks, id=f"{doc}: {command[:70]}"))
    return out


@pytest.mark.parametrize("doc, command", _cases())
def test_the_doc_command_runs(doc, command, user_dir):
    form = COMMANDS.get(command)
    if form is None:
        pytest.fail(f"{doc}: `{command}` is not in COMMANDS")
    if isinstance(form, Skip):
        pytest.skip(form.reason)
    _write_controller(user_dir, doc)
    line = form.command or command
    res = subprocess.run(["bash", "-c", line], cwd=user_dir, env=_env(), capture_output=True,
                         text=True, timeout=900)
    out = res.stdout + res.stderr
    assert res.returncode == 0, f"`{line}` exited {res.returncode}:\n{out[-3000:]}"
    assert "Traceback" not in out, out[-3000:]
    for text in form.expect:
        assert text in out, f"`{line}` does not print {text!r}"
    for path in form.files:
        assert (user_dir / path).is_file() and (user_dir / path).stat().st_size > 0, path


def _snippet_cases() -> list:
    return [pytest.param(doc, first, marks=[pytest.mark.slow] if s.slow else [],
                         id=f"{doc}: {first[:50]}") for (doc, first), s in SNIPPETS.items()]


@pytest.mark.parametrize("doc, first", _snippet_cases())
def test_the_doc_snippet_runs_as_a_script(doc, first, user_dir):
    form = SNIPPETS[(doc, first)]
    code = doc_snippets(doc)[first]
    for old, new in form.replace:
        assert old in code, f"{doc}: the snippet no longer holds {old!r}"
        code = code.replace(old, new)
    if form.controller:
        _write_controller(user_dir, form.controller)
    (user_dir / form.file).write_text(code)
    res = subprocess.run([sys.executable, form.file], cwd=user_dir, env=_env(),
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, f"{doc}: `python {form.file}` exited {res.returncode}:\n{res.stderr[-3000:]}"
    if form.expect:
        last = res.stdout.strip().splitlines()[-1]
        assert re.match(form.expect, last), f"{doc}: `python {form.file}` printed {last!r}"


def test_the_readme_controller_predicts_a_valid_action(user_dir):
    """The README's SlipThreshold, imported from the user's folder, on one `sensors` step."""
    _write_controller(user_dir, "README.md")
    code = ("import gymnasium as gym, numpy as np\n"
            "from envs.registration import ENV_ID\n"
            "from my_controller import SlipThreshold\n"
            "c = SlipThreshold()\n"
            "env = gym.make('envs:' + ENV_ID, scenario='paper-stage2', **c.env_kwargs)\n"
            "obs, info = env.reset(seed=0)\n"
            "c.reset()\n"
            "for _ in range(20):\n"
            "    a, _ = c.predict(obs)\n"
            "    assert env.action_space.contains(a), a\n"
            "    obs, *_ = env.step(a)\n"
            "print(a.tolist())\n")
    (user_dir / "check.py").write_text(code)
    res = subprocess.run([sys.executable, "check.py"], cwd=user_dir, env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    torques = json.loads(res.stdout.strip().splitlines()[-1])
    assert len(torques) == 3 and torques[2] == 1.0 and torques[0] > -1.0  # braking, magnet down
