"""Packaging: every file the packages read at run time is package data, the package metadata
is complete, and the shipped reference results (train/references) are whole and current."""

from __future__ import annotations

import fnmatch
import json
import shlex
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from train import references
from train.benchmark import BENCHMARK_ENTROPY, BENCHMARK_VERSION, REFERENCE, SUITES
from train.leaderboard import read_results

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
PACKAGES = ("envs", "agents", "train")


def data_files() -> list[str]:
    """The files under the packages that are not Python source (git's view: tracked and
    untracked, less what .gitignore leaves out)."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard",
                          *PACKAGES], cwd=REPO, capture_output=True, text=True, check=True)
    return sorted(f for f in out.stdout.split() if not f.endswith(".py")
                  and (REPO / f).is_file())


def declared(path: str) -> bool:
    """Whether pyproject's package-data declares `path` (package key + relative glob)."""
    for package, globs in PYPROJECT["tool"]["setuptools"]["package-data"].items():
        folder = package.replace(".", "/") + "/"
        if path.startswith(folder) and any(fnmatch.fnmatch(path[len(folder):], g)
                                           for g in globs):
            return True
    return False


def test_every_data_file_of_the_packages_is_package_data():
    files = data_files()
    assert "agents/fallback_table.json" in files and "train/references/benchmark-20.json" in files
    missing = [f for f in files if not declared(f)]
    assert not missing, f"not in [tool.setuptools.package-data] of pyproject.toml: {missing}"


def test_the_metadata_names_authors_classifiers_keywords_and_the_readme():
    project = PYPROJECT["project"]
    assert project["authors"] and all(a.get("name") for a in project["authors"])
    assert project["readme"] == "README.md" and (REPO / "README.md").is_file()
    assert "License :: OSI Approved :: MIT License" in project["classifiers"]
    assert {"reinforcement learning", "gymnasium"} <= set(project["keywords"])
    assert project["scripts"]["minebrake"] == "train.cli:main"


@pytest.mark.slow
def test_the_wheel_holds_every_data_file(tmp_path):
    """The wheel built from a copy of the checkout's files (setuptools builds in the source
    folder; no build isolation: the venv's setuptools)."""
    source = tmp_path / "source"
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                            cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for f in listed:
        if (REPO / f).is_file():
            (source / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / f, source / f)
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(tmp_path)], check=True,
                   cwd=tmp_path, timeout=300)
    (wheel,) = tmp_path.glob("minebrake-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert not [f for f in data_files() if f not in names]
    assert not [n for n in names if n.startswith(("tests/", "docs/", "bench/"))]


def shipped_controllers() -> list[str]:
    """The specs of every controller the package ships: the baselines of the references and
    each model in train/models (``default`` is learned_seed0)."""
    models = sorted(p.name for p in (REPO / "train" / "models").glob("*.zip"))
    return [f"train/models/{m}" if m != "learned_seed0.zip" else "default" for m in models]


@pytest.mark.parametrize("cases", references.CASES)
def test_each_shipped_reference_is_whole_and_of_the_current_benchmark(cases):
    path = references.REFERENCES_DIR / references.file_name(cases)
    data = read_results(path)  # parses, with the metrics the leaderboard ranks
    meta = data["meta"]
    assert references.benchmark_version(meta) == BENCHMARK_VERSION, (
        f"{path.name} is of benchmark version {references.benchmark_version(meta)}, the "
        f"benchmark is version {BENCHMARK_VERSION}: python -m train.references")
    assert (meta["entropy"], meta["suites"], meta["cases"]) == (BENCHMARK_ENTROPY,
                                                                list(SUITES), cases)
    assert meta["specs"] == [*references.SPECS, REFERENCE]
    assert set(shipped_controllers()) <= set(meta["specs"])
    assert set(data["results"]["all"]) == set(meta["controllers"]) == set(meta["policies"])
    words = shlex.split(meta["command"])
    assert words[:2] == ["minebrake", "benchmark"]
    assert [words[i + 1] for i, w in enumerate(words) if w == "--policy"] == list(references.SPECS)
    assert ("--cases" in words) == (cases != 100)


def test_the_regeneration_reruns_the_recorded_benchmarks():
    from train.references.__main__ import benchmark_args

    for cases in references.CASES:
        meta = json.loads((references.REFERENCES_DIR / references.file_name(cases))
                          .read_text())["meta"]
        recorded = shlex.split(meta["command"])[1:]
        cut = recorded.index("--workers")
        assert benchmark_args(cases, 2)[:len(recorded[:cut])] == recorded[:cut]


def test_the_docs_copy_of_the_default_reference_is_the_same_file():
    copy = REPO / "docs" / "results" / "leaderboard.json"
    if copy.exists():  # docs/controllers.md names it; python -m train.references keeps it equal
        assert copy.read_bytes() == (references.REFERENCES_DIR / "benchmark-100.json").read_bytes()


def test_a_run_of_the_quick_benchmark_finds_its_reference():
    meta = json.loads((references.REFERENCES_DIR / "benchmark-20.json").read_text())["meta"]
    mine = {**meta, "specs": ["my_ctl:Mine", "oracle"]}
    assert references.matching(mine).name == "benchmark-20"
    assert references.matching({**mine, "cases": 19}) is None
    assert references.matching({**mine, "benchmark_version": BENCHMARK_VERSION + 1}) is None
