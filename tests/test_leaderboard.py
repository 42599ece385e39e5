"""The leaderboard (train/leaderboard.py, `minebrake leaderboard`) on hand-made results files:
the ranking, the reference bounds apart, the privileged marks, several files, the shipped
reference that joins a run of its benchmark, and one-line errors for bad input."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from train import leaderboard as L
from train.benchmark import SUITES
from train import references

REPO = Path(__file__).resolve().parents[1]
META = {"entropy": 20261214, "suites": ["random", "patch"], "cases": 10, "machine": {"cpu": "X"},
        "command": "minebrake benchmark --policy a --policy b --cases 10"}


def metrics(success: float | None, stop: float | None, lockups: int = 0) -> dict:
    return {"cases": 20, "feasible_cases": 12, "feasible_success_rate": success,
            "feasible_success_ci": None if success is None else [success - 0.05, success],
            "feasible_lockups": lockups, "paired_cases": 10, "paired_stop_ratio": stop,
            "paired_stop_ratio_ci": None if stop is None else [stop - 0.01, stop + 0.01]}


def results_file(path: Path, controllers: dict, described: dict | None = None,
                 **meta: object) -> Path:
    m = {**META, **meta}
    if described is not None:
        m["controllers"] = described
    body = {"meta": m, "results": {"random": controllers, "patch": controllers,
                                   "all": controllers}}
    path.write_text(json.dumps(body))
    return path


def table(text: str) -> list[list[str]]:
    """The rows of the page's ranked table (rank first)."""
    return _rows(text.split("Reference bounds:")[0], "| rank")


def bounds_table(text: str) -> list[list[str]]:
    """The rows of the page's reference-bounds table (no rank)."""
    return _rows(text.split("Reference bounds:")[1], "| controller") if "Reference bounds:" \
        in text else []


def _rows(text: str, head: str) -> list[list[str]]:
    rows = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith(head)]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in rows if "---" not in ln]


@pytest.fixture()
def shipped(tmp_path, monkeypatch):
    """An empty folder of shipped references in place of the package's; a test puts files in."""
    folder = tmp_path / "references"
    folder.mkdir()
    monkeypatch.setattr(references, "REFERENCES_DIR", folder)
    return folder


def test_ranked_by_success_then_stop_with_ties_sharing_a_rank(tmp_path, shipped):
    f = results_file(tmp_path / "r.json", {
        "slow": metrics(0.9, 0.05), "oracle": metrics(1.0, 0.0), "good": metrics(0.95, 0.02),
        "better-stop": metrics(0.95, 0.01), "twin": metrics(0.95, 0.02),
        "none-feasible": metrics(None, None), "no-pairs": metrics(0.95, None),
        "best-fixed": metrics(0.5, 0.3), "best-fixed+magnet": metrics(0.97, 0.01)})
    board = L.build([f])
    order = [(r, e.controller) for r, e in board.ranked]
    assert order == [(1, "better-stop"), (2, "good"), (2, "twin"), (4, "no-pairs"),
                     (5, "slow"), (6, "none-feasible")]
    # the privileged baselines are bounds, in the ranking's order, not ranked
    assert [e.controller for e in board.bounds] == ["oracle", "best-fixed+magnet", "best-fixed"]


def test_the_page_marks_privileged_and_deployable_controllers(tmp_path, shipped):
    f = results_file(tmp_path / "r.json", {
        "mine": metrics(0.96, 0.02, lockups=1), "slip": metrics(0.98, 0.02),
        "oracle": metrics(1.0, 0.0), "best-fixed+magnet": metrics(0.97, 0.014),
        "ppo-full": metrics(0.99, 0.01), "unknown-model": metrics(0.5, 0.1)},
        described={"mine": {"spec": "m:C", "observation": "sensors", "privileged": False},
                   "ppo-full": {"spec": "x.zip", "observation": "full", "privileged": True}})
    page = L.to_markdown(L.build([f]), "minebrake leaderboard --results r.json")
    rows = {r[1]: r for r in table(page)}
    assert list(rows) == ["slip", "mine", "unknown-model"]
    assert [r[0] for r in rows.values()] == ["1", "2", "3"]
    bounds = {r[0]: r for r in bounds_table(page)}
    assert list(bounds) == ["oracle (reference)", "ppo-full", "best-fixed+magnet"]
    assert page.index("| 1 | slip |") < page.index("Reference bounds:") \
        < page.index("| oracle (reference) |")
    assert "**privileged**" in bounds["oracle (reference)"][1]
    assert "**privileged**" in bounds["ppo-full"][1] and "`full`" in bounds["ppo-full"][1]
    assert rows["slip"][2] == "`sensors`, deployable"  # a baseline known by name
    assert "**privileged**" in bounds["best-fixed+magnet"][1]
    assert rows["mine"][2] == "`sensors`, deployable"
    assert rows["unknown-model"][2] == "unknown"
    assert rows["mine"][3] == "96.0 % [91.0, 96.0]" and rows["mine"][4] == "+2.0 % [+1.0, +3.0]"
    assert rows["mine"][5] == "1 of 12" and rows["mine"][6] == "[1]"
    assert "1. `" + str(f) + "`: `minebrake benchmark --policy a" in page
    assert "Written by `minebrake leaderboard --results r.json`" in page


def test_several_files_rank_together_and_a_repeat_is_taken_from_the_first(tmp_path, shipped):
    a = results_file(tmp_path / "a.json", {"slip": metrics(0.98, 0.02),
                                           "oracle": metrics(1.0, 0.0)})
    b = results_file(tmp_path / "b.json", {"mine": metrics(0.99, 0.03),
                                           "oracle": metrics(1.0, 0.5)}, command=None)
    board = L.build([a, b])
    assert [(e.controller, e.source) for _, e in board.ranked] == [("mine", 1), ("slip", 0)]
    assert [(e.controller, e.source) for e in board.bounds] == [("oracle", 0)]
    assert board.bounds[0].stop_vs_oracle == 0.0  # the first file's oracle
    assert board.skipped == [f"oracle ({b})"]
    page = L.to_markdown(board)
    assert "2. `" + str(b) + "`: command not recorded" in page and "skipped here: oracle" in page


@pytest.mark.parametrize("suites, text", [(["random"], "1 suite (random) x 10"),
                                          (["random", "patch"], "2 suites (random, patch) x 10")])
def test_the_page_counts_its_suites_in_words(tmp_path, shipped, suites, text):
    f = results_file(tmp_path / "r.json", {"slip": metrics(0.98, 0.02)}, suites=suites)
    assert text in L.to_markdown(L.build([f]))


def test_a_run_of_a_shipped_benchmark_is_ranked_beside_the_shipped_controllers(tmp_path,
                                                                               shipped):
    ref = results_file(shipped / "benchmark-10.json", {
        "slip": metrics(0.98, 0.02), "default": metrics(0.99, 0.01),
        "oracle": metrics(1.0, 0.0)}, benchmark_version=1)
    mine = results_file(tmp_path / "mine.json", {"mine": metrics(0.985, 0.03),
                                                 "oracle": metrics(1.0, 0.0)})
    board = L.build([mine])
    assert board.note is None
    assert [(r, e.controller, e.source) for r, e in board.ranked] == [
        (1, "default", 1), (2, "mine", 0), (3, "slip", 1)]
    assert [(e.controller, e.source) for e in board.bounds] == [("oracle", 0)]
    assert board.skipped == ["oracle (train/references/benchmark-10.json)"]
    assert [(s.path, s.shipped) for s in board.sources] == [
        (str(mine), False), ("train/references/benchmark-10.json", True)]
    page = L.to_markdown(board)
    assert ("2. `train/references/benchmark-10.json` (the reference shipped with minebrake): "
            "`minebrake benchmark --policy a") in page
    # the reference itself, by its path or a copy, is not added to itself
    copy = tmp_path / "copy.json"
    copy.write_text(ref.read_text())
    for given in (ref, copy):
        again = L.build([given])
        assert len(again.sources) == 1 and not again.skipped
    # without references: the file alone
    assert [e.controller for _, e in L.build([mine], with_references=False).ranked] == ["mine"]


def test_with_no_matching_reference_the_page_says_which_exist_and_how_to_match(tmp_path,
                                                                               shipped):
    results_file(shipped / "benchmark-100.json", {"slip": metrics(0.98, 0.02)},
                 suites=list(SUITES), cases=100)
    results_file(shipped / "benchmark-20.json", {"slip": metrics(0.98, 0.02)},
                 suites=list(SUITES), cases=20)
    mine = results_file(tmp_path / "mine.json", {"mine": metrics(0.985, 0.03)},
                        specs=["my_ctl:Mine", "supervised:my_ctl:Mine", "oracle"])
    board = L.build([mine])
    assert [e.controller for _, e in board.ranked] == ["mine"] and len(board.sources) == 1
    note = board.note
    assert "No shipped reference is this benchmark (benchmark version 1: 2 suites (random, " \
           "patch) x 10 cases, seed space 20261214)" in note
    assert "benchmark-100 (benchmark version 1: 7 suites x 100 cases); benchmark-20 " \
           "(benchmark version 1: 7 suites x 20 cases)" in note
    commands = note.split("```")[1].strip().splitlines()
    assert commands == [
        "minebrake benchmark --policy my_ctl:Mine --policy supervised:my_ctl:Mine",
        "minebrake benchmark --policy my_ctl:Mine --policy supervised:my_ctl:Mine --cases 20"]
    assert note in L.to_markdown(board)


def test_a_shipped_reference_of_another_version_is_no_match(tmp_path, shipped):
    results_file(shipped / "benchmark-10.json", {"slip": metrics(0.98, 0.02)})  # version 1
    mine = results_file(tmp_path / "mine.json", {"mine": metrics(0.985, 0.03)},
                        benchmark_version=2)
    board = L.build([mine])
    assert [e.controller for _, e in board.ranked] == ["mine"]
    assert "(benchmark version 2: 2 suites" in board.note
    assert board.note.endswith("benchmark-10 (benchmark version 1: 2 suites x 10 cases). None "
                               "is of this run's benchmark version 2, and results of different "
                               "benchmark versions are not ranked together.")
    assert "minebrake benchmark" not in board.note


def test_files_of_different_benchmark_versions_are_refused_naming_both(tmp_path, shipped):
    a = results_file(tmp_path / "a.json", {"slip": metrics(0.98, 0.02)})  # no version: 1
    b = results_file(tmp_path / "b.json", {"mine": metrics(0.99, 0.03)}, benchmark_version=2)
    with pytest.raises(ValueError) as err:
        L.build([a, b])
    assert str(err.value).startswith(f"{b} is another benchmark than {a}: benchmark version 2 "
                                     "against 1; results of different benchmark versions are "
                                     "not comparable")


@pytest.mark.parametrize("change, needle", [
    ({"cases": 100}, "cases 100 against 10"),
    ({"suites": ["random"]}, "suites ['random'] against ['random', 'patch']"),
    ({"entropy": 1}, "entropy 1 against 20261214"),
])
def test_files_of_another_benchmark_are_refused(tmp_path, shipped, change, needle):
    a = results_file(tmp_path / "a.json", {"slip": metrics(0.98, 0.02)})
    b = results_file(tmp_path / "b.json", {"mine": metrics(0.99, 0.03)}, **change)
    with pytest.raises(ValueError, match="another benchmark") as err:
        L.build([a, b])
    assert needle in str(err.value) and str(b) in str(err.value)


@pytest.mark.parametrize("content, needle", [
    ("{not json", "not JSON"),
    ("[1, 2]", "needs 'meta' and 'results'"),
    (json.dumps({"meta": {"suites": [], "cases": 1}, "results": {}}), "lacks entropy"),
    (json.dumps({"meta": META, "results": {"random": {}}}), "no 'all' suite"),
    (json.dumps({"meta": META, "results": {"all": {"x": {"feasible_lockups": 0}}}}),
     "controller 'x' lacks feasible_success_rate, paired_stop_ratio"),
], ids=["json", "shape", "meta", "all", "metrics"])
def test_a_malformed_file_is_an_error_naming_it(tmp_path, content, needle):
    f = tmp_path / "bad.json"
    f.write_text(content)
    with pytest.raises(ValueError) as err:
        L.read_results(f)
    assert str(f) in str(err.value) and needle in str(err.value)


def test_the_command_writes_the_page_atomically_and_prints_the_ranking(tmp_path, capsys,
                                                                       shipped):
    from train.cli import main

    f = results_file(tmp_path / "r.json", {"slip": metrics(0.98, 0.02),
                                           "oracle": metrics(1.0, 0.0)})
    out = tmp_path / "pages" / "leaderboard.md"
    assert main(["leaderboard", "--results", str(f), "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[:2] == ["  1  slip", "  -  oracle (reference bound)"]
    assert printed[2].startswith("No shipped reference results are installed")
    assert printed[-1] == f"leaderboard  {out}"
    text = out.read_text()
    assert [r[1] for r in table(text)] == ["slip"]
    assert [r[0] for r in bounds_table(text)] == ["oracle (reference)"]
    assert f"Written by `minebrake leaderboard --results {f} --out {out}`" in text
    assert [p.name for p in out.parent.iterdir()] == ["leaderboard.md"]  # no temp file left


def test_the_page_goes_to_stdout_and_nothing_is_written_by_default(tmp_path, monkeypatch,
                                                                     capsys, shipped):
    from train.cli import main

    work = tmp_path / "work"
    work.mkdir()
    f = results_file(work / "r.json", {"slip": metrics(0.98, 0.02), "oracle": metrics(1.0, 0.0)})
    monkeypatch.chdir(work)
    assert main(["leaderboard", "--results", "r.json"]) == 0
    page = capsys.readouterr().out
    assert f.name == "r.json"
    assert page == L.to_markdown(L.build(["r.json"]), "minebrake leaderboard --results r.json")
    assert [r[1] for r in table(page)] == ["slip"]
    assert sorted(p.name for p in work.iterdir()) == ["r.json"]  # no docs/ nor any other file
    assert main(["leaderboard", "--results", "r.json", "--no-references"]) == 0
    assert "No shipped reference" not in capsys.readouterr().out


@pytest.mark.parametrize("args, needle", [
    (["--results", "missing.json"], "No such file or directory: missing.json"),
    (["--results", "bad.json"], "bad.json: not JSON"),
    (["--results", "good.json", "--out", "."], "--out .: is a folder, not a file"),
    (["--results", "good.json", "--out", "good.json/x.md"], "good.json is a file, not a folder"),
], ids=["missing", "bad-json", "out-folder", "out-under-a-file"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys, shipped, args,
                                          needle):
    from train.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.json").write_text("{")
    results_file(tmp_path / "good.json", {"slip": metrics(0.98, 0.02)})
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["leaderboard", *args, *([] if "--out" in args else ["--out", "page.md"])]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("minebrake leaderboard: error:"), lines
    assert needle in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_results_are_required(capsys):
    from train.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["leaderboard", "--out", "x.md"])
    assert exc.value.code == 2
    assert "the following arguments are required: --results" in capsys.readouterr().err


def test_the_committed_leaderboard_is_what_the_command_writes():
    """docs/leaderboard.md is generated from the shipped default benchmark's reference (and
    keeps the standard algorithms' table it holds)."""
    results = "train/references/benchmark-100.json"
    command = f"minebrake leaderboard --results {results} --out docs/leaderboard.md"
    old = os.getcwd()
    try:
        os.chdir(REPO)  # the page names the results file as the command was given it
        page = L.page_for(L.build([results]), "docs/leaderboard.md", command)
    finally:
        os.chdir(old)
    assert page == (REPO / "docs" / "leaderboard.md").read_text()


def test_a_page_that_holds_the_standard_algorithms_table_keeps_it_when_rewritten(tmp_path,
                                                                                  shipped):
    from train.cli import main
    from train.zoo import BEGIN, END

    f = results_file(tmp_path / "r.json", {"slip": metrics(0.98, 0.02)})
    out = tmp_path / "leaderboard.md"
    assert main(["leaderboard", "--results", str(f), "--out", str(out)]) == 0
    assert BEGIN not in out.read_text()  # a page without the table does not gain one
    out.write_text(out.read_text() + f"\n{BEGIN}\n(the table)\n{END}\n")
    assert main(["leaderboard", "--results", str(f), "--out", str(out)]) == 0
    text = out.read_text()
    assert text.count(BEGIN) == 1 and f"{BEGIN}\n(the table)\n{END}\n" in text
    assert "## The standard algorithms" in text and [r[1] for r in table(text)] == ["slip"]
