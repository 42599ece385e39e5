"""The falsifier: a search of the accepted space for cases where a policy fails a stop that the
same case without its fault makes with a margin to spare.

The space: a train (mass, slope, rail, speed, whether the device is fitted: the ranges of
`envs.config.DEFAULT_RANDOMIZATION`), one fault (its type and target, a *cell*, of
`train.benchmark.fault_space`; its start in START_S; its parameters on their ranges). Each
point of a cell is a vector in the unit cube (:func:`decode`). A case counts when its
reference stops within 40 m - `margin`: for a sensor fault the policy's own run of the case
without the fault (its twin), for an actuator fault the fault-aware oracle's run of the case
with it (a bound, privileged). Its score is the metres the fault costs: the distance the
faulty run travels (stopped or not) less the reference's stop, plus LOCK_PENALTY_M if a
wheel locked; a failure is a faulty run that does not succeed. A case that does not count
scores below every one that does (-100 m less its reference's excess), so that the search
moves back to where it counts.

The search (:func:`falsify`), for a budget of cases: every cell is screened with
`screen` points of a scrambled Sobol' design on trains whose fault-free run counts (a pool
of budget / POOL_SHARE trains, run first); then, as long as budget is left, the cell with
the highest priority (its best score, a positive one divided by 1 + the generations it has
had) runs one generation of CMA-ES (the `cma` package: pip install 'minebrake[search]') on its
unit cube, started at its best point. Each case runs the policy with and without its fault
(twins shared between cases of one train), in worker processes.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from envs.rules import BRAKING_PATH_LIMIT_M

from .benchmark.cases import Case, add_fault, with_twins
from .benchmark.fault_space import FaultType, available_types, fault_spec, params_at

#: cases the falsifier runs by default (each with and without its fault)
DEFAULT_BUDGET = 300
#: the margin the fault-free run must stop within 40 m by for a case to count, m
DEFAULT_MARGIN_M = 4.0
#: screening points per cell before the search
DEFAULT_SCREEN = 1
#: the fault's start, s (uniform on its unit coordinate)
START_S = (0.0, 5.0)
#: a locked wheel adds this to a case's score, m
LOCK_PENALTY_M = 10.0
#: CMA-ES: population per generation and the initial step in the unit cube
POPSIZE = 6
SIGMA0 = 0.25
#: the screening's pool of trains: budget / POOL_SHARE fault-free runs, at least POOL_MIN
POOL_SHARE = 10
POOL_MIN = 8
#: the suite name of the cases found
SUITE = "falsified"
#: the fault-aware oracle's key in a case's note, and what scores below every counted case
INVALID_SCORE_M = -100.0
TRAIN_DIMS = 5  # mass, slope, speed, rail, device


def train_ranges() -> dict[str, Any]:
    """The train's ranges: `envs.config.DEFAULT_RANDOMIZATION` (mass, slope, rail, speed,
    device), the device fitted or not with equal chance."""
    from envs.config import DEFAULT_RANDOMIZATION

    r = dict(DEFAULT_RANDOMIZATION)
    return {"mass_t": r["mass_t"], "slope_permille": r["slope_permille"],
            "speed_m_s": r["speed_m_s"], "rail": list(dict.fromkeys(r["rail"])),
            "device_available": [True, False]}


@dataclass
class Cell:
    """One fault type on one target, with its search state."""

    ft: FaultType
    target: Any
    best_score: float = -math.inf
    best_x: np.ndarray | None = None
    evals: int = 0
    generations: int = 0
    es: Any = None
    done: bool = False

    @property
    def name(self) -> str:
        t = "+".join(self.target) if isinstance(self.target, tuple) else str(self.target)
        return f"{self.ft.label} on {t}"

    @property
    def dims(self) -> int:
        return TRAIN_DIMS + 1 + self.ft.dims

    def priority(self) -> float:
        """Its best score, a positive one shared over its generations so far (+1): cells that
        cost metres share the search in proportion to their best scores."""
        return self.best_score / (1 + self.generations) if self.best_score > 0 else self.best_score


def oracle_takes_faults() -> bool:
    """Whether the oracle's kernel run takes actuator faults (the reference of an
    actuator-fault case); without it the actuator fault types are not searched."""
    import inspect

    from agents.baselines import run_oracle_kernel

    return "actuator_faults" in inspect.signature(run_oracle_kernel).parameters


def searchable_types() -> tuple[FaultType, ...]:
    """The fault types the falsifier searches: the available ones, the actuator ones only
    where the fault-aware oracle exists (:func:`oracle_takes_faults`)."""
    ok = oracle_takes_faults()
    return tuple(t for t in available_types() if ok or t.family != "actuator")


def cells(kinds: Sequence[str] | None = None) -> list[Cell]:
    """Every (fault type, target) of the searchable fault types (`kinds`: only the types of
    these labels); ValueError naming an unknown label."""
    types = searchable_types()
    if kinds is not None:
        known = [t.label for t in types]
        bad = [k for k in kinds if k not in known]
        if bad:
            raise ValueError(f"unknown fault type(s) {bad}; known: {known}")
        types = tuple(t for t in types if t.label in kinds)
    return [Cell(t, target) for t in types for target in t.targets]


def _pick(values: Sequence[Any], u: float) -> Any:
    return values[min(int(float(u) * len(values)), len(values) - 1)]


def decode(cell: Cell, x: Sequence[float], index: int, seed: int) -> Case:
    """The case at the point `x` of `cell`'s unit cube: the train (mass, slope, speed, rail,
    device), the fault's start and its parameters (`fault_space.params_at`)."""
    from envs.scenarios import make_scenario

    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    r = train_ranges()
    cfg = {k: float(r[k][0] + x[i] * (r[k][1] - r[k][0]))
           for i, k in enumerate(("mass_t", "slope_permille", "speed_m_s"))}
    cfg["rail"] = _pick(r["rail"], x[3])
    cfg["device_available"] = bool(_pick(r["device_available"], x[4]))
    start = float(START_S[0] + x[5] * (START_S[1] - START_S[0]))
    env_kwargs: dict[str, Any] = {}
    add_fault(env_kwargs, *fault_spec(cell.ft, cell.target, start,
                                      params_at(cell.ft, cell.target, x[TRAIN_DIMS + 1:])))
    return Case(SUITE, index, make_scenario(cfg).config(), env_kwargs, seed)


@dataclass
class Finding:
    """One case the search ran: its cell, score (m), whether it counted (its reference
    stops with the margin) and failed, and the runs' outcomes."""

    case: Case
    cell: str
    kind: str
    score: float
    counted: bool
    failed: bool
    reference_stop_m: float | None
    distance_m: float
    locked: bool
    end_reason: str
    detail: dict[str, Any] = field(default_factory=dict)

    def note(self) -> dict[str, Any]:
        return {"cell": self.cell, "fault_type": self.kind, "score_m": self.score,
                "failed": self.failed, "reference_stop_m": self.reference_stop_m,
                "distance_m": self.distance_m, "locked": self.locked,
                "end_reason": self.end_reason}


def oracle_with_faults(case: Case) -> Any:
    """The fault-aware oracle's kernel run of `case` with its actuator faults (a bound,
    privileged): `agents.baselines.run_oracle_kernel` given them, where it takes them."""
    import inspect

    from agents.baselines import run_oracle_kernel
    from envs.scenarios import make_scenario

    faults = case.env_kwargs.get("actuator_faults") or []
    if "actuator_faults" not in inspect.signature(run_oracle_kernel).parameters:
        raise RuntimeError("agents.baselines.run_oracle_kernel does not take actuator faults "
                           "yet: the falsifier cannot judge an actuator-fault case")
    return run_oracle_kernel(make_scenario(case.config), actuator_faults=faults)


def run_rows(policy: Any, cases: Sequence[Case], workers: int = 1) -> list[dict[str, Any]]:
    """One row per case of `policy` (the benchmark's rows, `running.run_cases`), in
    `workers` processes."""
    from .benchmark.running import pickled, run_cases
    from .sweep import parallel_map

    if workers == 1:
        return run_cases(([policy], list(cases)))
    send = pickled([policy])
    chunk = max(1, math.ceil(len(cases) / workers))
    tasks = [(send, list(cases[i:i + chunk])) for i in range(0, len(cases), chunk)]
    return [r for rows in parallel_map(run_cases, tasks, workers=workers) for r in rows]


def score_cases(policy: Any, cases: Sequence[Case], margin_m: float, workers: int = 1,
                twin_cache: dict[str, dict[str, Any]] | None = None) -> list[Finding]:
    """Run `cases` (one fault each) and their twins, and score them (see the module doc);
    `twin_cache` keeps twins' rows by their key across calls."""
    from .benchmark.fault_space import label_of

    cache = {} if twin_cache is None else twin_cache
    if len({c.id for c in cases}) != len(cases):
        raise ValueError("the cases to score must have distinct ids")
    sensor = with_twins([c for c in cases if "channel" in c.faults[0]])
    twins = {c.id: c for c in sensor if c.twin}
    twin_of = {c.id: c.twin_id for c in sensor if not c.twin}
    faulty = list(cases)
    need = [t for t in twins.values() if t.key() + str(t.seed) not in cache]
    rows = run_rows(policy, faulty + need, workers)
    by_id = {r["case"]: r for r in rows}
    for t in need:
        cache[t.key() + str(t.seed)] = by_id[t.id]
    out = []
    limit = BRAKING_PATH_LIMIT_M - margin_m
    for c in faulty:
        r = by_id[c.id]
        f = c.faults[0]
        if "target" in f:
            ref = oracle_with_faults(c)
            ref_ok, ref_stop = bool(ref.success), float(ref.distance_m)
        else:
            tw = cache[twins[twin_of[c.id]].key() + str(c.seed)]
            ref_ok, ref_stop = bool(tw["success"]), tw["stop_distance_m"]
            ref_stop = float(ref_stop) if ref_stop is not None else float(tw["distance_m"])
        counted = ref_ok and ref_stop <= limit
        travelled = float(r["distance_m"])
        locked = r["lock_time_share"] > 0
        if counted:
            score = travelled - ref_stop + (LOCK_PENALTY_M if locked else 0.0)
        else:
            score = INVALID_SCORE_M - max(ref_stop - limit, 0.0)
        out.append(Finding(c, "", label_of(f), float(score), counted,
                           counted and not r["success"], ref_stop, travelled, locked,
                           str(r["end_reason"]), {"row": r}))
    return out


@dataclass
class Result:
    """What a falsifier run found: every case it ran (its findings), in order, and the
    evaluations per cell."""

    findings: list[Finding]
    cells: list[Cell]
    budget: int
    margin_m: float

    @property
    def failures(self) -> list[Finding]:
        return [f for f in self.findings if f.failed]

    def worst_per_kind(self) -> dict[str, Finding]:
        """Per fault type, its highest-scoring counted case (a failure where there is one)."""
        out: dict[str, Finding] = {}
        for f in self.findings:
            if not f.counted:
                continue
            best = out.get(f.kind)
            if best is None or (f.failed, f.score) > (best.failed, best.score):
                out[f.kind] = f
        return out


def falsify(policy: Any, budget: int = DEFAULT_BUDGET, margin_m: float = DEFAULT_MARGIN_M,
            workers: int = 1, seed: int = 0, screen: int = DEFAULT_SCREEN,
            kinds: Sequence[str] | None = None, random_search: bool = False,
            progress: Callable[[int, int], None] | None = None) -> Result:
    """Search for failures of `policy` (a spec or a controller object) within `budget` cases
    (see the module doc). `seed` seeds the design, CMA-ES and the cases' reset seed (one for
    every case, so that a point's score is a function of the point). `random_search`: the
    same budget on uniform random points of uniformly drawn cells instead (the baseline the
    search is measured against)."""
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ValueError(f"budget must be a positive int, got {budget!r}")
    if not (isinstance(margin_m, (int, float)) and math.isfinite(margin_m)
            and 0.0 <= margin_m < BRAKING_PATH_LIMIT_M):
        raise ValueError(f"margin must be in [0, {BRAKING_PATH_LIMIT_M:g}) m, got {margin_m!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive int, got {workers!r}")
    cs = cells(kinds)
    rng = np.random.default_rng([seed, 20261226])
    case_seed = int(rng.integers(2**31 - 1))
    findings: list[Finding] = []
    cache: dict[str, dict[str, Any]] = {}

    def run(points: list[tuple[Cell, np.ndarray]]) -> list[Finding]:
        points = points[:budget - len(findings)]
        cases = [decode(c, x, len(findings) + i, case_seed) for i, (c, x) in enumerate(points)]
        got = score_cases(policy, cases, margin_m, workers, cache)
        for (c, x), f in zip(points, got):
            f.cell = c.name
            c.evals += 1
            if f.score > c.best_score:
                c.best_score, c.best_x = f.score, np.asarray(x, dtype=float)
        findings.extend(got)
        if progress:
            progress(len(findings), budget)
        return got

    if random_search:
        while len(findings) < budget:
            n = min(budget - len(findings), POPSIZE * max(workers, 1))
            picks = [cs[int(rng.integers(len(cs)))] for _ in range(n)]
            run([(c, rng.random(c.dims)) for c in picks])
        return Result(findings, cs, budget, float(margin_m))
    pool = _train_pool(policy, max(POOL_MIN, budget // POOL_SHARE), margin_m, workers, seed,
                       case_seed, cache)
    design: list[tuple[Cell, np.ndarray]] = []
    for k, c in enumerate(cs):
        pts = _sobol(c.dims - TRAIN_DIMS, max(screen, 1), np.random.default_rng([seed, k]))
        pts = pts[:screen]
        for p in pts:
            train = pool[int(rng.integers(len(pool)))] if pool else rng.random(TRAIN_DIMS)
            design.append((c, np.concatenate([train, p])))
    order = rng.permutation(len(design))
    design = [design[i] for i in order]
    for i in range(0, len(design), POPSIZE * workers):
        if len(findings) >= budget:
            break
        run(design[i:i + POPSIZE * workers])
    while len(findings) < budget:
        live = [c for c in cs if not c.done and c.best_x is not None]
        if not live:
            break
        c = max(live, key=lambda c: (c.priority(), -c.generations))
        if c.es is None:
            c.es = _cma(c, seed)
        xs = c.es.ask()
        got = run([(c, np.clip(x, 0.0, 1.0)) for x in xs])
        if len(got) < len(xs):
            break
        c.es.tell(xs, [-f.score for f in got])  # CMA-ES minimises
        c.generations += 1
        c.done = bool(c.es.stop())
    return Result(findings, cs, budget, float(margin_m))


def _sobol(d: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` points of a scrambled Sobol' design in [0, 1]^d (its balance is best at a power of
    2 points; any `n` is a valid stratified start); d 0: n empty points."""
    import warnings

    from scipy.stats import qmc

    if d == 0:
        return np.zeros((n, 0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return qmc.Sobol(d, scramble=True, seed=rng).random(n)


def _train_pool(policy: Any, n: int, margin_m: float, workers: int, seed: int,
                case_seed: int, cache: dict[str, dict[str, Any]]) -> list[np.ndarray]:
    """The trains (unit-cube points) among `n` of a scrambled Sobol' design whose fault-free
    run by `policy` succeeds with `margin_m` to spare: where the screening puts its faults
    (their runs are the twins, kept in `cache`)."""
    pts = _sobol(TRAIN_DIMS, n, np.random.default_rng([seed, 7]))
    probe = Cell(available_types()[0], available_types()[0].targets[0])
    cases = []
    for i, x in enumerate(pts):
        c = decode(probe, np.concatenate([x, np.zeros(probe.dims - TRAIN_DIMS)]), i, case_seed)
        cases.append(Case(c.suite, i, c.config, {}, case_seed, twin=True))
    rows = run_rows(policy, cases, workers)
    limit = BRAKING_PATH_LIMIT_M - margin_m
    out = []
    for c, r, x in zip(cases, rows, pts):
        cache[c.key() + str(c.seed)] = r
        if r["success"] and r["stop_distance_m"] <= limit:
            out.append(x)
    return out


def _cma(cell: Cell, seed: int) -> Any:
    """A CMA-ES instance on `cell`'s unit cube, started at its best point."""
    try:
        import cma
    except ModuleNotFoundError:
        raise ModuleNotFoundError("the falsifier needs the cma package: pip install "
                                  "'minebrake[search]'", name="cma") from None
    opts = {"bounds": [0.0, 1.0], "popsize": POPSIZE, "seed": int(seed) * 1009 + 1 + cell.evals,
            "verbose": -9, "tolx": 1e-4}
    return cma.CMAEvolutionStrategy(list(cell.best_x), SIGMA0, opts)


def report_markdown(result: Result, policy_label: str) -> str:
    """The short report: the counts, the worst case per fault type and the failures found."""
    counted = [f for f in result.findings if f.counted]
    lines = [f"# Falsifier: {policy_label}", "",
             f"{len(result.findings)} cases run (budget {result.budget}), {len(counted)} "
             f"counted (the reference stops with {result.margin_m:g} m to spare), "
             f"{len(result.failures)} failures.", "",
             "| fault type | worst case | cell | score m | failed | reference stop m | "
             "travelled m | locked | end |", "|" + "---|" * 9]
    worst = result.worst_per_kind()
    for kind, f in sorted(worst.items(), key=lambda kv: -kv[1].score):
        lines.append(f"| {kind} | {f.case.id} | {f.cell} | {f.score:.1f} | {f.failed} | "
                     f"{f.reference_stop_m:.1f} | {f.distance_m:.1f} | {f.locked} | "
                     f"{f.end_reason} |")
    lines += ["", "Score: the metres the fault costs (the faulty run's distance less the "
              "reference's stop; a locked wheel adds "
              f"{LOCK_PENALTY_M:g} m). Reference: the same case without the fault (sensor "
              "faults), the fault-aware oracle (actuator faults)."]
    return "\n".join(lines) + "\n"


def found_cases(result: Result) -> tuple[list[Case], list[dict[str, Any]]]:
    """The failures as cases (renumbered in order of score, worst first) and their notes."""
    fails = sorted(result.failures, key=lambda f: -f.score)
    cases = [Case(SUITE, i, f.case.config, f.case.env_kwargs, f.case.seed)
             for i, f in enumerate(fails)]
    return cases, [f.note() for f in fails]


def write_outputs(result: Result, policy_label: str, out: str | os.PathLike,
                  meta: dict[str, Any]) -> dict[str, Any]:
    """cases.json (the failures, a cases file `minebrake benchmark --cases-file` reruns) and
    report.md in `out` (atomic)."""
    from pathlib import Path

    from .benchmark.cases import save_cases
    from .files import atomic_write

    out = Path(out)
    cases, notes = found_cases(result)
    paths: dict[str, Any] = {"report": atomic_write(out / "report.md",
                                                    report_markdown(result, policy_label))}
    paths["cases"] = save_cases(cases, out / "cases.json", meta, notes)
    return paths
