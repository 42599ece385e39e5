"""Running the benchmark: every policy one episode per case, in worker processes.

A task runs a block of one suite's cases for every policy, each policy's episodes as the rows
of one batched env (`train.batched`; the one-case path, one single env per episode, stays as
the reference); a row per episode holds the case's fields, the episode's outcome and what
the episode says of a sensor fault and the supervisor.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from envs.scenarios import make_scenario

from .cases import (
    DEFAULT_CASES,
    REFERENCE,
    SUITES,
    Case,
    check_suites,
    make_cases,
    suite_cases,
)

DEFAULT_POLICIES = ("slip", "slip-bare", "oracle", "default", "default-bare", "best-fixed+magnet")


_POLICIES: dict[str, tuple[Any, str]] = {}  # spec -> (policy, label), per process


def load(spec: Any) -> tuple[Any, str]:
    """The policy of `spec` and its report label, loaded once per process; a controller
    object (anything with ``predict``, docs/controllers.md) is checked and used as it is."""
    if not isinstance(spec, (str, os.PathLike)):
        from agents.custom import check_controller, object_label

        return check_controller(spec, f"policy {spec!r}"), object_label(spec)
    if spec not in _POLICIES:
        from agents.loading import load_policy, parse_spec

        _POLICIES[spec] = (load_policy(spec), parse_spec(spec).label)
    return _POLICIES[spec]


def _rail_text(rail: Any) -> str:
    if isinstance(rail, str):
        return rail
    return " ".join(f"{k}={float(v):.3f}" for k, v in sorted(rail.items()))


def _targets_text(f: dict[str, Any]) -> str:
    if "target" in f:
        return str(f["target"])
    ch = f.get("channels") or f["channel"]
    return "+".join(ch) if isinstance(ch, (list, tuple)) else str(ch)


def case_columns(case: Case) -> dict[str, Any]:
    """The case's fields for the per-case table. Its faults: ``fault_kind`` (the fault type's
    report row, `fault_space.label_of`; two faults joined by " + "), ``fault_channel`` (the
    channels or the actuator), ``fault_start_s`` (the earliest start), ``fault_class``
    (sensor, actuator or double; blank without a fault), ``faults`` (JSON); ``twin`` (a
    fault-free twin, run to compare against) and ``twin_case`` (a fault case's twin)."""
    from .fault_space import label_of

    c = case.config
    sections = c.get("rail_sections") or []
    faults = case.faults
    cls = "" if not faults else "double" if len(faults) > 1 else (
        "actuator" if "target" in faults[0] else "sensor")
    return {"suite": case.suite, "case": case.id, "mass_t": c["mass_t"],
            "slope_permille": c["slope_permille"], "speed_m_s": c["speed_m_s"],
            "rail": _rail_text(c["rail"]), "device_available": c["device_available"],
            "rail_sections": "; ".join(f"{_rail_text(s['rail'])} {s['start_m']:.2f}-"
                                       f"{s['end_m']:.2f} m" for s in sections),
            "sensor_noise": case.env_kwargs.get("sensor_noise", ""),
            "speed_sensor_bias": case.env_kwargs.get("speed_sensor_bias", ""),
            "sensors": json.dumps(case.env_kwargs["sensors"]) if "sensors" in case.env_kwargs
            else "",
            "fault_channel": "; ".join(_targets_text(f) for f in faults),
            "fault_kind": " + ".join(label_of(f) for f in faults),
            "fault_start_s": min((float(f.get("start_s", 0.0)) for f in faults), default=""),
            "fault_class": cls, "faults": json.dumps(faults) if faults else "",
            "twin": case.twin, "twin_case": case.twin_id,
            "seed": case.seed}


def _case_env_kwargs(policy: Any, case: Case) -> dict[str, Any]:
    """The case's env settings for `policy`: a sensor fault acts on the channels of it that
    the policy's observation has (a privileged policy's lacks the wheel speeds); one on none
    of them does not apply. Actuator faults act on the plant, for every policy."""
    from envs.observation import obs_names

    kw = dict(case.env_kwargs)
    if "sensor_faults" in kw:
        names = obs_names(dict(getattr(policy, "env_kwargs", {}) or {}).get("observation", "full"))
        kept = []
        for f in kw["sensor_faults"]:
            chans = fault_channels(f)
            present = [c for c in chans if c in names]
            if len(present) == len(chans):
                kept.append(f)
            elif present:
                kept.append({**{k: v for k, v in f.items() if k != "channels"},
                             "channel": present[0] if len(present) == 1 else present})
        kw["sensor_faults"] = kept or None
    return kw


def fault_channels(f: dict[str, Any]) -> list[str]:
    """The sensor channels a sensor-fault dict acts on (a channel, a group or a list)."""
    from envs.sensors import group_channels

    return list(group_channels(f["channel"]))


#: an isolation this long before a fault's start still counts as after it, s (the times are
#: float32 control-step times)
TIME_TOL_S = 1e-4


def actuator_notices(diag: dict[str, Any]) -> dict[str, float]:
    """The actuators the supervisor reported failing, with the time (s since the start): the
    diagnostics' ``actuators`` entry, ``{target: {"t_s": ...}}``, where the supervisor has
    one. The hook for an actuator monitor: without that entry nothing is noticed."""
    return {str(k): float(v["t_s"]) for k, v in (diag.get("actuators") or {}).items()}


def supervision_columns(case: Case, ep: Any) -> dict[str, Any]:
    """What the episode says of the case's faults and of the supervisor, if any.

    ``fault_active``: a fault had begun by the end. Each isolation of a channel at time t is
    a detection (the channel is one a sensor fault acts on, and that fault began by t), a
    false alarm (no fault had begun by t; in a fault-free case, every isolation) or a wrong
    isolation (a fault had begun, but not on that channel: a healthy channel isolated).
    ``isolated`` (JSON), ``detection_s`` (the earliest detection after its fault's start,
    blank if none), ``false_alarm``, ``wrong_isolation``; for actuator faults
    ``actuator_noticed`` (blank without one) and ``notice_s`` (:func:`actuator_notices`; a
    notice of a healthy actuator is a wrong isolation, one before every start a false
    alarm); ``fallback``, ``fallback_time_s`` (in the fallback until the end) and
    ``timer_s`` (the safety timer's time)."""
    from agents.slip import CONTROL_STEP_S

    faults = case.faults
    sensor = [f for f in faults if "channel" in f]
    actuator = [f for f in faults if "target" in f]
    t_end = ep.steps * CONTROL_STEP_S
    first = min((float(f.get("start_s", 0.0)) for f in faults), default=math.inf)
    diag = ep.diagnostics
    out: dict[str, Any] = {
        "fault_active": bool(ep.sensor_faults) or any(
            float(f.get("start_s", 0.0)) <= t_end + TIME_TOL_S for f in actuator),
        "supervised": diag is not None, "isolated": "", "detection_s": "",
        "false_alarm": False, "wrong_isolation": False,
        "actuator_noticed": False if actuator else "", "notice_s": "",
        "fallback": False, "fallback_time_s": "", "timer_s": ""}
    if diag is None:
        return out
    iso = diag["isolated"]
    out["isolated"] = json.dumps(iso) if iso else ""
    detections = []
    for c, v in iso.items():
        t = float(v["t_s"])
        if t < first - TIME_TOL_S:
            out["false_alarm"] = True
            continue
        starts = [float(f.get("start_s", 0.0)) for f in sensor if c in fault_channels(f)]
        began = [s for s in starts if s <= t + TIME_TOL_S]
        if began:
            detections.append(max(t - max(began), 0.0))
        else:
            out["wrong_isolation"] = True
    if detections:
        out["detection_s"] = min(detections)
    notices = []
    for target, t in actuator_notices(diag).items():
        starts = [float(f.get("start_s", 0.0)) for f in actuator if f["target"] == target]
        began = [s for s in starts if s <= t + TIME_TOL_S]
        if t < first - TIME_TOL_S:
            out["false_alarm"] = True
        elif began:
            notices.append(max(t - max(began), 0.0))
        else:
            out["wrong_isolation"] = True
    if actuator and notices:
        out["actuator_noticed"], out["notice_s"] = True, min(notices)
    out["fallback"] = diag["fallback_s"] is not None
    if out["fallback"]:
        out["fallback_time_s"] = max(t_end - float(diag["fallback_s"]), 0.0)
    out["timer_s"] = diag["timer_s"]
    return out


#: the most cases of a suite that one task runs as one batch per policy (a suite of more
#: runs in blocks of even size); fixed, so that a batch, and with it a torch policy's rounding,
#: does not depend on the number of workers
BLOCK_CASES = 25


def _row(case: Case, label: str, feas: bool, ep: Any) -> dict[str, Any]:
    """The per-case table's row of one episode."""
    return {**case_columns(case), "policy": label, "feasible": feas,
            "success": ep.success, "stopped": ep.stopped,
            "stop_distance_m": ep.stop_distance_m, "distance_m": ep.distance_m,
            "lock_time_share": ep.lock_time_share, "magnet_on_s": ep.magnet_on_s,
            "peak_slip": ep.peak_slip, "steps": ep.steps,
            "end_reason": ep.end_reason, **supervision_columns(case, ep)}


def case_blocks(cases: Sequence[Case]) -> list[list[Case]]:
    """`cases` in order, in blocks of one suite each of at most :data:`BLOCK_CASES` cases
    (a suite's run of cases split into blocks of even size)."""
    runs: list[list[Case]] = []
    for case in cases:
        if runs and runs[-1][0].suite == case.suite:
            runs[-1].append(case)
        else:
            runs.append([case])
    out = []
    for run in runs:
        k = math.ceil(len(run) / BLOCK_CASES)
        bounds = [round(i * len(run) / k) for i in range(k + 1)]
        out.extend(run[a:b] for a, b in zip(bounds, bounds[1:]))
    return out


def case_feasible(case: Case) -> bool:
    """Whether the oracle stops `case` within 40 m without lock-up: for a case with actuator
    faults the oracle that knows them (a bound for the faulty train), else the fault-free
    oracle (a sensor fault does not change what the train can do). Cached per case."""
    from agents.baselines import feasible

    return bool(feasible(make_scenario(case.config), case.env_kwargs.get("actuator_faults")))


def run_cases(task: tuple[Any, ...]) -> list[dict[str, Any]]:
    """Every policy on every case of the task ``(policies, cases[, import_roots[, batched]])``:
    one row per episode, ordered by case and policy. The import roots
    (`agents.loading.import_roots`) go on sys.path first, so that a worker process finds the
    custom controllers' modules. `batched` (default True): each policy's episodes of the
    task as the rows of batched envs (`train.batched.run_episodes`); False: one case at a
    time on a single env (the reference; the same episodes)."""
    from agents.custom import add_import_roots

    from ..batched import Job, run_episodes, takes_batches
    from ..evaluation import _policy_env_kwargs, make_env, run_episode

    add_import_roots(task[2] if len(task) > 2 else ())
    batched = bool(task[3]) if len(task) > 3 else True
    specs = [p.restore() if isinstance(p, PickledPolicy) else p for p in task[0]]
    cases = task[1]
    rows = []
    if batched:
        runs = []
        for spec in specs:
            policy, label = load(spec)
            if not isinstance(spec, (str, os.PathLike)) and not takes_batches(policy):
                # a controller object of the user's for one observation: this very object,
                # bound and reset per episode as docs/controllers.md promises (a batch would
                # run copies of it)
                eps = []
                for c in cases:
                    env = make_env(c.config, **_policy_env_kwargs(
                        policy, _case_env_kwargs(policy, c)))
                    try:
                        eps.append(run_episode(policy, env, c.seed, c.id, label)[0])
                    finally:
                        env.close()
                runs.append((label, eps))
                continue
            jobs = [Job(c.config, c.seed, c.id, _case_env_kwargs(policy, c)) for c in cases]
            runs.append((label, run_episodes(policy, jobs, label)))
        for i, case in enumerate(cases):
            feas = case_feasible(case)
            rows.extend(_row(case, label, feas, eps[i]) for label, eps in runs)
        return rows
    for case in cases:
        feas = case_feasible(case)  # once per case (then cached)
        for spec in specs:
            policy, label = load(spec)
            env = make_env(case.config, **_policy_env_kwargs(policy, _case_env_kwargs(policy,
                                                                                      case)))
            try:
                ep, _ = run_episode(policy, env, case.seed, case.id, label)
            finally:
                env.close()
            rows.append(_row(case, label, feas, ep))
    return rows


def with_reference(policies: Sequence[Any]) -> list[Any]:
    """The policies to run (specs or controller objects): `policies`, and the oracle (the
    reference) if missing. ValueError for a label given twice, or for a controller of the
    user's that reports under the reference's name."""
    from agents.loading import parse_spec, policy_label

    specs = list(policies)
    if isinstance(policies, (str, os.PathLike)) or not specs:
        raise ValueError("no policies given: pass a list of policy specs or controllers")
    labels = [policy_label(s) for s in specs]
    for spec, lb in zip(specs, labels):
        if labels.count(lb) > 1:
            raise ValueError(f"policy {lb!r} is given twice")
        if lb == REFERENCE and not (isinstance(spec, (str, os.PathLike))
                                    and parse_spec(spec).kind == REFERENCE):
            raise ValueError(f"policy {spec!r} reports as {REFERENCE!r}, the reference's name: "
                             "give it another name")
    return specs if REFERENCE in labels else specs + [REFERENCE]


@dataclass(frozen=True)
class PickledPolicy:
    """A controller object on its way to a worker process: pickled here and unpickled by
    :func:`run_cases` once the import roots are on the worker's sys.path."""

    label: str
    data: bytes

    def restore(self) -> Any:
        import pickle

        return pickle.loads(self.data)


def pickled(policies: Sequence[Any]) -> list[Any]:
    """`policies` with each controller object pickled (:class:`PickledPolicy`), specs as they
    are; a ValueError naming the first object that cannot be pickled, with what to do."""
    import pickle

    from agents.custom import object_label

    out: list[Any] = []
    for p in policies:
        if isinstance(p, (str, os.PathLike)):
            out.append(p)
            continue
        try:
            out.append(PickledPolicy(object_label(p), pickle.dumps(p)))
        except Exception as exc:
            raise ValueError(f"policy {object_label(p)!r} cannot go to worker processes: "
                             f"pickling it failed ({type(exc).__name__}: {exc}); define its "
                             "class at the top level of an importable module, pass its spec "
                             "package.module:attr instead, or run with workers=1") from exc
    return out


def run_benchmark(policies: Sequence[Any], suites: Sequence[str] = SUITES,
                  cases: int = DEFAULT_CASES, workers: int = 2, backend: str = "process",
                  progress: Callable[[int, int], None] | None = None,
                  batched: bool = True) -> list[dict[str, Any]]:
    """Every policy (and the oracle) on every case of `suites`: one row per episode,
    ordered by suite, case and policy. Results do not depend on `workers` or `backend`.

    `batched` (default): a task runs a block of a suite's cases (:func:`case_blocks`), each
    policy's episodes of it as the rows of one batched env (`train.batched`); False: the
    one-case path, each episode on a single env (the reference: the same episodes, bit for
    bit for the compiled controllers, to float rounding for a torch policy).

    A policy is a spec (`agents.loading.parse_spec`, ``package.module:attr`` included) or a
    controller object (docs/controllers.md). With more than one worker process an object is
    pickled to each (:func:`pickled`: its class must be importable, at the top level of a
    module); with one it runs in this process as it is."""
    from agents.loading import import_roots

    from ..sweep import parallel_map

    suites = check_suites(suites)
    specs = with_reference(policies)
    for spec in specs:  # fail fast on a bad spec, before any work
        load(spec)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive int, got {workers!r}")
    roots = import_roots(specs)
    send = specs if workers == 1 and backend == "process" else pickled(specs)
    all_cases = suite_cases(suites, cases)  # with the fault cases' twins
    if batched:
        tasks = [(send, block, roots, True) for block in case_blocks(all_cases)]
    else:
        chunk = max(1, math.ceil(len(all_cases) / (4 * workers)))
        tasks = [(send, all_cases[i:i + chunk], roots, False)
                 for i in range(0, len(all_cases), chunk)]
    if workers == 1 and backend == "process":
        results = []
        for task in tasks:
            results.append(run_cases(task))
            if progress:
                progress(sum(map(len, results)), len(all_cases) * len(specs))
    else:
        results = parallel_map(run_cases, tasks, workers=workers, backend=backend)
    return [row for rows in results for row in rows]
