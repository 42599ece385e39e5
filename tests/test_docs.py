"""The docs a new user reads: every path they name exists, every quoted command parses."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from train.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md")),
        REPO / "train" / "models" / "README.md"]
#: a repository path in backticks: a top-level folder of the project, then a file or folder
PATH_RE = re.compile(r"`((?:envs|agents|train|tests|bench|docs|\.ci)/[A-Za-z0-9_./{}-]*)`")
COMMAND_RE = re.compile(r"^\s*(?:\$ )?minebrake (.+?)(?:\s+#.*)?$", re.M)


def _paths(text: str) -> list[str]:
    out = []
    for p in PATH_RE.findall(text):
        p = p.rstrip(".")
        if "{" in p:  # learned_seed{0,1,2}.zip: every member
            head, alts, tail = re.match(r"(.*)\{(.*)\}(.*)", p).groups()
            out += [head + a + tail for a in alts.split(",")]
        elif "*" not in p and "<" not in p:
            out.append(p)
    return out


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_every_path_a_doc_names_exists(doc):
    missing = [p for p in _paths(doc.read_text()) if not (REPO / p).exists()]
    assert not missing, f"{doc.name} names paths that do not exist: {missing}"


def _commands() -> list[tuple[str, str]]:
    out = []
    for doc in DOCS:
        in_code = False
        for line in doc.read_text().splitlines():
            if line.strip().startswith("```"):
                in_code = not in_code
                continue
            m = COMMAND_RE.match(line) if in_code else None
            if m:
                out.append((doc.name, m.group(1)))
        # commands quoted inline as `minebrake ...`
        out += [(doc.name, c) for c in re.findall(r"`minebrake ([^`]+)`", doc.read_text())]
    return out


#: the placeholders the docs write in usage lines, and an example value of each
PLACEHOLDERS = {"G": "45", "DEG": "45", "P": "slip", "SPEC": "slip", "SUITE": "random", "S": "0",
                "N": "1", "START:END:RAIL": "5:10:wet", "REV": "HEAD"}


@pytest.mark.parametrize("doc, command", _commands(), ids=lambda v: str(v)[:60])
def test_every_quoted_command_parses(doc, command):
    text = re.sub(r"\[[^\]]*\]", " ", command.replace("\n", " "))  # optional parts of usage lines
    words = [PLACEHOLDERS.get(w, w) for w in shlex.split(text) if w not in ("...", "|")]
    try:
        build_parser().parse_args(words)
    except SystemExit as exc:
        pytest.fail(f"{doc}: `minebrake {command}` does not parse (exit {exc.code})")


@pytest.mark.slow
def test_the_committed_reproduction_is_what_reproduce_prints(tmp_path):
    """docs/reproduction/reproduction.md is generated: it must match the committed code."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "train.cli", "reproduce", "--out", str(tmp_path),
                          "--workers", "1"], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "reproduction.md").read_text() == \
        (REPO / "docs" / "reproduction" / "reproduction.md").read_text()


@pytest.mark.slow
def test_the_readme_mass_table_is_what_mass_prints():
    """The README's allowable-mass table, row by row, against `minebrake mass --json`."""
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "train.cli", "mass", "--slopes", "10", "30", "40",
                          "--policy", "best-fixed", "--policy", "best-fixed+load", "--policy",
                          "best-fixed+magnet", "--policy", "oracle", "--json"],
                         capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    text = (REPO / "README.md").read_text()
    table = text[text.index("| slope | best-fixed | + extra wheel load only"):].split("\n\n")[0]
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        slope = cells[0]
        assert cells[1] == f"{data['best-fixed'][slope]['allowable_mass_t']:.1f}"
        assert cells[2].startswith(f"{data['best-fixed+load'][slope]['allowable_mass_t']:.1f}")
        assert cells[4].startswith(f"{data['best-fixed+magnet'][slope]['allowable_mass_t']:.1f}")
        assert cells[5] == f"{data['oracle'][slope]['allowable_mass_t']:.1f}"


def _table(text: str, header_start: str) -> list[str]:
    """The markdown table whose header row begins with `header_start`."""
    at = text.index(header_start)
    return [ln for ln in text[at:].split("\n\n")[0].splitlines() if ln.startswith("|")]


def test_the_readme_benchmark_table_is_the_committed_compare_output():
    """The README's benchmark headline is docs/results/headline.md, written by
    `minebrake compare --model default --out docs/results` (bench/check_tables.py reruns it)."""
    head = "| controller | observes |"
    committed = _table((REPO / "docs" / "results" / "headline.md").read_text(), head)
    # header, rule, the learned seeds, the learned seed alone, slip and alone, best-fixed, oracle
    assert len(committed) == 2 + 6
    assert _table((REPO / "README.md").read_text(), head) == committed


def test_the_readme_is_a_page_a_new_user_reads():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert not re.search(r"\bissue \d|\bround \d|\bI\b", text)


@pytest.mark.slow
def test_the_deployable_mass_table_is_what_mass_prints():
    """docs/mass.md's allowable masses under deployable sensing against `minebrake mass --json`
    (the shipped learned model and the slip controller under the supervisor, and the bounds,
    device both ways)."""
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "train.cli", "mass", "--slopes", "10", "30", "40",
                          "--policy", "best-fixed", "--policy", "best-fixed+magnet", "--policy",
                          "slip", "--policy", "oracle", "--policy", "default", "--device", "both",
                          "--json"], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    cols = ["best-fixed", "slip[no-device]", "learned-seed0[no-device]", "oracle[no-device]",
            "best-fixed+magnet", "slip", "learned-seed0", "oracle"]
    table = _table((REPO / "docs" / "mass.md").read_text(), "| slope | best-fixed (no device)")
    assert len(table) == 2 + 3
    for line in table[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[1:] == [f"{data[c][cells[0]]['allowable_mass_t']:.1f}" for c in cols]


def _mass_json(*args: str) -> dict:
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "train.cli", "mass", "--slopes", "10", "30", "40",
                          *args, "--json"], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout)


def _masses(cell: str) -> list[str]:
    """'95.2 / 111.3 (+16.8 %) / 217.2 (+128 %)' -> ['95.2', '111.3', '217.2']."""
    return [part.strip().split(" ")[0] for part in cell.split("/")]


@pytest.mark.slow
def test_the_mass_doc_results_table_is_what_mass_prints():
    """docs/mass.md section 3: methodology and simulation, load transfer on and off."""
    pols = ["--policy", "best-fixed", "--policy", "best-fixed+load", "--policy", "best-fixed+magnet"]
    on = _mass_json(*pols, "--methodology")
    off = _mass_json(*pols, "--load-transfer", "off")
    table = _table((REPO / "docs" / "mass.md").read_text(), "| slope | methodology no device")
    assert len(table) == 2 + 3
    meth = ["methodology:no-device", "methodology:device-adhesion", "methodology:device-full"]
    sim = ["best-fixed", "best-fixed+load", "best-fixed+magnet"]
    for line in table[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        s = cells[0]
        assert _masses(cells[1]) == [f"{on[k][s]['allowable_mass_t']:.1f}" for k in meth]
        assert _masses(cells[2]) == [f"{on[k][s]['allowable_mass_t']:.1f}" for k in sim]
        assert _masses(cells[3]) == [f"{off[k][s]['allowable_mass_t']:.1f}" for k in sim]


@pytest.mark.slow
@pytest.mark.parametrize("gamma", ["30", "45", "60", "80"])
def test_the_mass_doc_thrust_angle_table_is_what_mass_prints(gamma):
    data = _mass_json("--policy", "best-fixed+magnet", "--policy", "best-fixed+load",
                      "--thrust-angle", gamma)
    table = _table((REPO / "docs" / "mass.md").read_text(), "| gamma, deg | pole friction")
    rows = {c[0].split(" ")[0]: c for c in
            ([x.strip() for x in ln.strip("|").split("|")] for ln in table[2:])}
    cells = rows[gamma]
    assert [c.split(" ")[0] for c in cells[2:5]] == \
        [f"{data['best-fixed+magnet'][s]['allowable_mass_t']:.1f}" for s in ("10", "30", "40")]
    load = [float(c.split(" ")[0]) for c in rows["extra"][2:5]]  # at the default 45 deg
    got = [data["best-fixed+load"][s]["allowable_mass_t"] for s in ("10", "30", "40")]
    # without pole-shoe braking gamma moves the allowable mass by at most 0.1 t
    assert got == pytest.approx(load, abs=0.06 if gamma == "45" else 0.2)


def test_the_sensor_parameter_table_is_what_the_model_prints():
    from envs.sensors import parameter_table

    assert parameter_table() in (REPO / "docs" / "parameters.md").read_text()


def test_the_supervisor_doc_gives_each_settings_default():
    """docs/supervisor.md names each setting with its default in brackets: `name` (value)."""
    from agents.supervisor import SETTINGS

    text = (REPO / "docs" / "supervisor.md").read_text()
    quoted = dict(re.findall(r"`(\w+)` \(([-0-9.]+)", text))
    assert set(quoted) == set(SETTINGS)
    for name, value in quoted.items():
        assert float(value) == pytest.approx(SETTINGS[name][0]), name


#: the reference docs: what the project is; history goes in docs/research-log.md (and the
#: CHANGELOG), so neither is read here
REFERENCE_DOCS = [REPO / "README.md",
                  *sorted(p for p in (REPO / "docs").rglob("*.md") if p.name != "research-log.md")]
#: the words of history and of the first person, and issue references ("issue 12", "#12")
HISTORY_WORDS = [re.compile(p, flags) for p, flags in (
    (r"\bround \d+", re.I), (r"\bformer(ly)?\b", re.I), (r"\bas before\b", re.I),
    (r"\bv0\.\d\b", re.I), (r"\bours\b", re.I), (r"\bour\b", re.I), (r"\bwe\b", re.I),
    (r"\bI\b", 0), (r"\bissues? \d+", re.I), (r"(?<![\w&])#\d+\b", 0))]


@pytest.mark.parametrize("doc", REFERENCE_DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_the_reference_docs_hold_no_history(doc):
    """No "round N", "former", "as before", "v0.1", first person or issue number outside the
    research log (a reference page says what is, in the present tense)."""
    found = [f"{doc.name}:{n}: {m.group(0)!r} in {line.strip()[:80]!r}"
             for n, line in enumerate(doc.read_text().splitlines(), 1)
             for rx in HISTORY_WORDS for m in rx.finditer(line)]
    assert not found, "\n".join(found)


def test_the_history_check_catches_the_words_of_history():
    lines = ["the former 2 ms step", "bit for bit as before", "(the v0.1 update)", "and so does ours",
             "Our methodology", "we trained", "then I ran", "see issue 12", "fixed in #12",
             "round 7's seeds"]
    for line in lines:
        assert any(rx.search(line) for rx in HISTORY_WORDS), line
    for line in ["axle i = 1", "I_g phi''", "the 2 ms physics step", "seed 0", "a rounded value"]:
        assert not any(rx.search(line) for rx in HISTORY_WORDS), line
