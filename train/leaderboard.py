"""The leaderboard: every controller of one or more benchmark results files in one ranked table.

A results file is the ``results.json`` that `minebrake benchmark` or `minebrake compare` writes
(`train.benchmark.write_reports`: ``{"meta": ..., "results": {suite: {policy: metrics}}}``).
The files must come from the same benchmark (benchmark version, seed space, suites and cases
per suite), since a ranking compares controllers on the same cases. The shipped reference of
that benchmark (`train.references`), when one exists, joins them, so a user's run is ranked
beside every shipped controller with no path into the repository; when none exists the page
says which do and the benchmark command that matches one.

Each controller's row is its ``all`` suite: success on the oracle-feasible cases, the stop
distance paired against the oracle's, and the lock-ups on feasible cases. Deployable
controllers are ranked by success, then by stop vs oracle (shorter first); exact ties share
a rank. Privileged controllers (the oracle, the best fixed torques, a model on the ``full``
observation) are reference bounds: listed in a table of their own, in the same order, and not
ranked. A controller in several files is listed once, from the first file that has it.

What a controller observes comes from the file's meta (``controllers``, written by
`train.benchmark.report_meta`); for files without it the baselines are known by name and
other controllers are marked unknown.
"""

from __future__ import annotations

import json
import math
import os
import shlex
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from agents.loading import baseline_observation

from . import references
from .benchmark import DEFAULT_CASES, REFERENCE, SUITES, _ci, _pct
from .files import atomic_write

#: the meta fields that make two results files of one benchmark version one benchmark
SAME_BENCHMARK = ("entropy", "suites", "cases")
#: what each observation reads, for the table
OBSERVES = {"none": "nothing (open loop)", "scenario": "the scenario", "simulator": "the simulator",
            "sensors": "`sensors`", "full": "`full` (true slip, loads, forces, mu0)"}


@dataclass(frozen=True)
class Entry:
    """One controller's row: its figures over all suites and where they came from."""

    controller: str
    observation: str  # none, scenario, simulator, sensors, full, or "unknown"
    privileged: bool | None  # None: the file does not say
    success: float | None  # on the feasible cases
    success_ci: list[float] | None
    stop_vs_oracle: float | None  # mean of stop / the oracle's - 1 on the cases both stop
    stop_ci: list[float] | None
    lockups: int  # feasible cases with a wheel locked
    feasible_cases: int
    source: int  # index into the leaderboard's sources


@dataclass(frozen=True)
class Source:
    """A results file and how it was made; `shipped`: a reference of the package."""

    path: str
    command: str | None
    cpu: str | None
    shipped: bool = False


@dataclass(frozen=True)
class Leaderboard:
    """Ranked deployable entries (rank, entry), the reference bounds (privileged entries, in
    rank order), the sources they came from, the benchmark they share, the controllers skipped
    because an earlier file had them, and a note when no shipped reference matched."""

    ranked: list[tuple[int, Entry]]
    bounds: list[Entry]
    sources: list[Source]
    benchmark: dict[str, Any]
    skipped: list[str]
    note: str | None = None


def read_results(path: str | os.PathLike) -> dict[str, Any]:
    """A benchmark results.json, checked: a meta with the benchmark's seed space, suites and
    cases, and results with an ``all`` suite; ValueError naming the file otherwise."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("meta"), dict) \
            or not isinstance(data.get("results"), dict):
        raise ValueError(f"{p}: not a benchmark results.json (it needs 'meta' and 'results', "
                         "as minebrake benchmark writes them)")
    missing = [k for k in SAME_BENCHMARK if k not in data["meta"]]
    if missing:
        raise ValueError(f"{p}: its meta lacks {', '.join(missing)}: not a benchmark results.json")
    overall = data["results"].get("all")
    if not isinstance(overall, dict) or not overall:
        raise ValueError(f"{p}: its results have no 'all' suite with controllers in it")
    for label, m in overall.items():
        need = [k for k in ("feasible_success_rate", "paired_stop_ratio", "feasible_lockups")
                if not isinstance(m, dict) or k not in m]
        if need:
            raise ValueError(f"{p}: controller {label!r} lacks {', '.join(need)} in 'all'")
    return data


def _benchmark(meta: Mapping[str, Any]) -> dict[str, Any]:
    return {"benchmark_version": references.benchmark_version(meta),
            **{k: meta[k] for k in SAME_BENCHMARK}}


def _check_same(this: Mapping[str, Any], path: Any, first: Mapping[str, Any],
                first_path: Any) -> None:
    """A ValueError naming both files unless `this` is the benchmark `first` is."""
    v, v0 = this["benchmark_version"], first["benchmark_version"]
    if v != v0:
        raise ValueError(f"{path} is another benchmark than {first_path}: benchmark version "
                         f"{v} against {v0}; results of different benchmark versions are not "
                         "comparable (their cases, metrics or rules differ): rerun both on one")
    if this != first:
        diff = ", ".join(f"{k} {this[k]!r} against {first[k]!r}" for k in SAME_BENCHMARK
                         if this[k] != first[k])
        raise ValueError(f"{path} is another benchmark than {first_path}: {diff}; a leaderboard "
                         "ranks controllers on the same cases")


def matching_command(meta: Mapping[str, Any], ref: references.Reference) -> str:
    """The `minebrake benchmark` command that runs the controllers of `meta` on the benchmark
    of the shipped reference `ref`."""
    specs = [s for s in meta.get("specs") or [] if s != REFERENCE] or ["YOUR_SPEC"]
    words = ["minebrake benchmark"] + [f"--policy {shlex.quote(s)}" for s in specs]
    if list(ref.suites) != list(SUITES):
        words.append("--suites " + " ".join(ref.suites))
    if ref.cases != DEFAULT_CASES:
        words.append(f"--cases {ref.cases}")
    return " ".join(words)


def no_reference_note(meta: Mapping[str, Any]) -> str:
    """What the page says when no shipped reference is the benchmark of `meta`: which exist,
    and per reference the benchmark command that would match it."""
    b = _benchmark(meta)
    n = len(b["suites"])
    refs = references.shipped()
    this = (f"benchmark version {b['benchmark_version']}: {n} suite{'s' * (n != 1)} "
            f"({', '.join(b['suites'])}) x {b['cases']} cases, seed space {b['entropy']}")
    if not refs:
        return f"No shipped reference results are installed; this run is {this}."
    head = (f"No shipped reference is this benchmark ({this}), so its controllers are ranked "
            "alone. The shipped references, every shipped controller on each: "
            + "; ".join(r.describe() for r in refs) + ".")
    same = [r for r in refs if r.version == b["benchmark_version"]]
    if not same:
        return (head + f" None is of this run's benchmark version {b['benchmark_version']}, and "
                "results of different benchmark versions are not ranked together.")
    return "\n".join([head + " To rank beside one, run:", "", "```"]
                     + [matching_command(meta, r) for r in same] + ["```"])


def _describe(meta: Mapping[str, Any], label: str) -> tuple[str, bool | None]:
    """(observation, privileged) of `label` from the meta, else from a baseline's name."""
    info = (meta.get("controllers") or {}).get(label)
    if isinstance(info, dict) and "observation" in info:
        return str(info["observation"]), bool(info.get("privileged"))
    known = baseline_observation(label)
    return known if known is not None else ("unknown", None)


def _number(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def rank(entries: Sequence[Entry]) -> list[tuple[int, Entry]]:
    """Entries by success on the feasible cases (higher first), then stop vs oracle (lower
    first; none last), then name; exact ties in both share a rank (1, 2, 2, 4)."""
    def key(e: Entry) -> tuple:
        return (e.success is None, -(e.success or 0.0), e.stop_vs_oracle is None,
                e.stop_vs_oracle or 0.0)

    ordered = sorted(entries, key=lambda e: (*key(e), e.controller))
    out: list[tuple[int, Entry]] = []
    for i, e in enumerate(ordered):
        out.append((out[-1][0] if out and key(out[-1][1]) == key(e) else i + 1, e))
    return out


def _entries(data: Mapping[str, Any], source: int, seen: set[str], skipped: list[str],
             path: Any) -> list[Entry]:
    """The rows of one results file, less the controllers of `seen` (added to `skipped`)."""
    out = []
    meta = data["meta"]
    for label, m in data["results"]["all"].items():
        if label in seen:
            skipped.append(f"{label} ({path})")
            continue
        seen.add(label)
        obs, priv = _describe(meta, label)
        out.append(Entry(
            controller=label, observation=obs, privileged=priv,
            success=_number(m["feasible_success_rate"]), success_ci=m.get("feasible_success_ci"),
            stop_vs_oracle=_number(m["paired_stop_ratio"]), stop_ci=m.get("paired_stop_ratio_ci"),
            lockups=int(m["feasible_lockups"]), feasible_cases=int(m.get("feasible_cases", 0)),
            source=source))
    return out


def _source(data: Mapping[str, Any], path: str, shipped: bool = False) -> Source:
    meta = data["meta"]
    machine = meta.get("machine") if isinstance(meta.get("machine"), dict) else {}
    return Source(path, meta.get("command"), machine.get("cpu"), shipped)


def build(paths: Sequence[str | os.PathLike], with_references: bool = True) -> Leaderboard:
    """The leaderboard of the results files `paths` (in order: a controller in several is
    taken from the first) and, with `with_references`, of the shipped reference of their
    benchmark (after them; not when one of `paths` is that file); ValueError if they are not
    one benchmark."""
    if isinstance(paths, (str, os.PathLike)) or not paths:
        raise ValueError("no results files given")
    files = [(str(p), read_results(p)) for p in paths]
    first_path, first = files[0]
    bench = _benchmark(first["meta"])
    for path, data in files[1:]:
        _check_same(_benchmark(data["meta"]), path, bench, first_path)
    sources = [_source(data, path) for path, data in files]
    note = None
    if with_references:
        ref = references.matching(first["meta"])
        if ref is None:
            note = no_reference_note(first["meta"])
        else:
            ref_data = read_results(ref.path)
            if all(data != ref_data for _, data in files):
                files.append((f"train/references/{ref.path.name}", ref_data))
                sources.append(_source(ref_data, files[-1][0], shipped=True))
    entries: list[Entry] = []
    skipped: list[str] = []
    seen: set[str] = set()
    for i, (path, data) in enumerate(files):
        entries += _entries(data, i, seen, skipped, path)
    bounds = [e for _, e in rank([e for e in entries if e.privileged])]
    return Leaderboard(rank([e for e in entries if not e.privileged]), bounds, sources, bench,
                       skipped, note)


def _observes(e: Entry) -> str:
    what = OBSERVES.get(e.observation, f"`{e.observation}`")
    if e.privileged is None:
        return f"{what} (unknown)" if e.observation != "unknown" else "unknown"
    return f"{what}, " + ("**privileged**" if e.privileged else "deployable")


def _row(e: Entry) -> list[str]:
    """The cells of `e` after its rank: controller, observes, success, stop, lock-ups, source."""
    name = f"{e.controller} (reference)" if e.controller == REFERENCE else e.controller
    stop = _pct(e.stop_vs_oracle, True) + (_ci(e.stop_ci, True)
                                           if e.stop_vs_oracle is not None else "")
    success = _pct(e.success) + (_ci(e.success_ci) if e.success is not None else "")
    return [name, _observes(e), success, stop, f"{e.lockups} of {e.feasible_cases}",
            f"[{e.source + 1}]"]


COLUMNS = ("controller", "observes", "success (feasible) [95 % CI]", "stop vs oracle [95 % CI]",
           "lock-ups (feasible)", "source")


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return (["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            + ["| " + " | ".join(r) + " |" for r in rows])


def to_markdown(board: Leaderboard, command: str | None = None) -> str:
    """The leaderboard page: the ranked deployable controllers, the reference bounds apart,
    what the columns mean and the sources."""
    b = board.benchmark
    suites = list(b["suites"])
    plural = "s" * (len(suites) != 1)
    lines = ["# Leaderboard", ""]
    if command:
        lines += [f"Written by `{command}` from the benchmark's results files.", ""]
    lines += [f"Every controller on the held-out benchmark (docs/benchmark.md), version "
              f"{b['benchmark_version']}: {len(suites)} suite{plural} ({', '.join(suites)}) x "
              f"{b['cases']} distinct cases, seed space {b['entropy']}. Deployable controllers "
              "are ranked by success on the feasible cases over all suites, then by the stop "
              "distance against the oracle's (shorter first); the privileged ones are reference "
              "bounds, listed apart below. docs/controllers.md shows how to add a controller of "
              "your own.", ""]
    if board.note:
        lines += [board.note, ""]
    lines += _table(("rank",) + COLUMNS, [[str(r), *_row(e)] for r, e in board.ranked])
    if board.bounds:
        lines += ["", "Reference bounds: controllers that read what no locomotive measures, not "
                  "ranked.", ""]
        lines += _table(COLUMNS, [_row(e) for e in board.bounds])
    lines += ["",
              "*Observes*: `sensors` is what a locomotive measures (wheel speeds, a noisy "
              "ground-speed sensor, an accelerometer, torques, magnet state, odometry, slope, "
              "time, mass, device): a controller on it is deployable. A **privileged** "
              "controller reads what no locomotive measures (the `full` observation, the "
              "simulator or the scenario): it is a bound, not a controller to deploy. "
              "*Feasible*: the oracle stops the case within 40 m without lock-up. *Stop vs "
              "oracle*: the mean of stop distance / the oracle's - 1 over the cases both stop "
              "(the oracle is the reference, 0 by definition). Intervals: 95 % bootstrap over "
              "the cases. *Lock-ups*: feasible cases with a wheel locked.", "", "Sources:", ""]
    for i, s in enumerate(board.sources):
        how = f"`{s.command}`" if s.command else "command not recorded"
        cpu = f", on {s.cpu}" if s.cpu else ""
        shipped = " (the reference shipped with minebrake)" if s.shipped else ""
        lines.append(f"{i + 1}. `{s.path}`{shipped}: {how}{cpu}")
    if board.skipped:
        lines += ["", "Listed from an earlier file and skipped here: "
                  + ", ".join(board.skipped) + "."]
    return "\n".join(lines) + "\n"


#: the section of a page that holds the standard algorithms' reference table (`train.zoo`
#: renders the table between its markers; a rewritten page keeps the table it had)
ZOO_SECTION = """
## The standard algorithms

Plain PPO, SAC, TD3, RecurrentPPO and a Lagrangian PPO on the env's cost signal learning the
torque and the magnet end to end from `sensors`, trained bare (the same step budget for every
algorithm, the seeds each row's command names; the recipes are RL Zoo files in
`train/zoo/hyperparams`) and run on the held-out benchmark bare and under the safety
supervisor, beside the structured learned controller and the baselines on the same cases.
`minebrake zoo` recreates the table (its last line gives the time it takes on one core;
`--workers` spreads the runs over cores); `minebrake zoo --render train/zoo/results.json
--page docs/leaderboard.md` puts the stored one here. docs/benchmark.md says what it shows.

"""


def kept_zoo_table(out: str | os.PathLike) -> str | None:
    """The standard algorithms' table of the page at `out` (what lies between the zoo
    markers), None where the page or its markers do not exist."""
    from .zoo import BEGIN, END, between_markers

    path = Path(out)
    if not path.is_file():
        return None
    old = path.read_text(encoding="utf-8")
    return between_markers(old) if BEGIN in old and END in old else None


def write(paths: Sequence[str | os.PathLike], out: str | os.PathLike,
          command: str | None = None, with_references: bool = True) -> tuple[Leaderboard, Path]:
    """Build the leaderboard of `paths` and write its page to `out` (atomic); a page that
    held the standard algorithms' table (:data:`ZOO_SECTION`) keeps it."""
    board = build(paths, with_references)
    return board, atomic_write(out, page_for(board, out, command))


def page_for(board: Leaderboard, out: str | os.PathLike, command: str | None = None) -> str:
    """The page of `board` to write to `out`: :func:`to_markdown`, and the standard
    algorithms' table (:data:`ZOO_SECTION`) where the page at `out` holds one."""
    from .zoo import BEGIN, END

    page = to_markdown(board, command)
    table = kept_zoo_table(out)
    if table is not None:
        page += ZOO_SECTION + f"{BEGIN}\n{table}{END}\n"
    return page
