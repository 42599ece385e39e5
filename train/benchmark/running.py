"""Running the benchmark: every policy one episode per case, in worker processes.

One process runs a chunk of cases for every policy; a row per episode holds the case's
fields, the episode's outcome and what the episode says of a sensor fault and the supervisor.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from envs.scenarios import make_scenario

from .cases import DEFAULT_CASES, REFERENCE, SUITES, Case, check_suites, make_cases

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


def case_columns(case: Case) -> dict[str, Any]:
    """The case's fields for the per-case table."""
    c = case.config
    sections = c.get("rail_sections") or []
    fault = (case.env_kwargs.get("sensor_faults") or [{}])[0]
    return {"suite": case.suite, "case": case.id, "mass_t": c["mass_t"],
            "slope_permille": c["slope_permille"], "speed_m_s": c["speed_m_s"],
            "rail": _rail_text(c["rail"]), "device_available": c["device_available"],
            "rail_sections": "; ".join(f"{_rail_text(s['rail'])} {s['start_m']:.2f}-"
                                       f"{s['end_m']:.2f} m" for s in sections),
            "sensor_noise": case.env_kwargs.get("sensor_noise", ""),
            "speed_sensor_bias": case.env_kwargs.get("speed_sensor_bias", ""),
            "sensors": json.dumps(case.env_kwargs["sensors"]) if "sensors" in case.env_kwargs
            else "",
            "fault_channel": fault.get("channel", ""), "fault_kind": fault.get("kind", ""),
            "fault_start_s": fault.get("start_s", ""),
            "seed": case.seed}


def _case_env_kwargs(policy: Any, case: Case) -> dict[str, Any]:
    """The case's env settings for `policy`: a fault on a channel that the policy's
    observation lacks (a privileged policy's) does not apply."""
    from envs.observation import obs_names

    kw = dict(case.env_kwargs)
    if "sensor_faults" in kw:
        names = obs_names(dict(getattr(policy, "env_kwargs", {}) or {}).get("observation", "full"))
        kw["sensor_faults"] = [f for f in kw["sensor_faults"] if f["channel"] in names] or None
    return kw


def supervision_columns(case: Case, ep: Any) -> dict[str, Any]:
    """What the episode says of the case's sensor fault and of the supervisor, if any: the
    fault began (``fault_active``), the channels isolated (JSON), the faulty channel's
    isolation after the fault's start (``detection_s``, blank if never), an isolation of a
    healthy channel (``false_alarm``), the fallback and the safety timer's time."""
    fault = (case.env_kwargs.get("sensor_faults") or [None])[0]
    diag = ep.diagnostics
    out: dict[str, Any] = {"fault_active": bool(ep.sensor_faults), "supervised": diag is not None,
                           "isolated": "", "detection_s": "", "false_alarm": False,
                           "fallback": False, "timer_s": ""}
    if diag is None:
        return out
    iso = diag["isolated"]
    out["isolated"] = json.dumps(iso) if iso else ""
    if fault is not None and fault["channel"] in iso:
        out["detection_s"] = max(iso[fault["channel"]]["t_s"] - fault["start_s"], 0.0)
    out["false_alarm"] = any(fault is None or c != fault["channel"] for c in iso)
    out["fallback"] = diag["fallback_s"] is not None
    out["timer_s"] = diag["timer_s"]
    return out


def run_cases(task: tuple[Any, ...]) -> list[dict[str, Any]]:
    """Every policy on every case of the task ``(policies, cases[, import_roots])``: one row
    per episode. The import roots (`agents.loading.import_roots`) go on sys.path first, so
    that a worker process finds the custom controllers' modules."""
    from agents.baselines import feasible
    from agents.custom import add_import_roots

    from ..evaluation import _policy_env_kwargs, make_env, run_episode

    add_import_roots(task[2] if len(task) > 2 else ())
    specs = [p.restore() if isinstance(p, PickledPolicy) else p for p in task[0]]
    cases = task[1]
    rows = []
    for case in cases:
        feas = bool(feasible(make_scenario(case.config)))  # once per case (then cached)
        for spec in specs:
            policy, label = load(spec)
            env = make_env(case.config, **_policy_env_kwargs(policy, _case_env_kwargs(policy,
                                                                                      case)))
            try:
                ep, _ = run_episode(policy, env, case.seed, case.id, label)
            finally:
                env.close()
            rows.append({**case_columns(case), "policy": label, "feasible": feas,
                         "success": ep.success, "stopped": ep.stopped,
                         "stop_distance_m": ep.stop_distance_m, "distance_m": ep.distance_m,
                         "lock_time_share": ep.lock_time_share, "magnet_on_s": ep.magnet_on_s,
                         "peak_slip": ep.peak_slip, "steps": ep.steps,
                         "end_reason": ep.end_reason, **supervision_columns(case, ep)})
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
                  progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Every policy (and the oracle) on every case of `suites`: one row per episode,
    ordered by suite, case and policy. Results do not depend on `workers` or `backend`.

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
    all_cases = [c for s in suites for c in make_cases(s, cases)]
    chunk = max(1, math.ceil(len(all_cases) / (4 * workers)))
    tasks = [(send, all_cases[i:i + chunk], roots) for i in range(0, len(all_cases), chunk)]
    if workers == 1 and backend == "process":
        results = []
        for task in tasks:
            results.append(run_cases(task))
            if progress:
                progress(sum(map(len, results)), len(all_cases) * len(specs))
    else:
        results = parallel_map(run_cases, tasks, workers=workers, backend=backend)
    return [row for rows in results for row in rows]
