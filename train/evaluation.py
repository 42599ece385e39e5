"""Evaluation of braking policies on scenario sets: episodes, metrics, tables and plots.

One episode = one `MineTrainBraking-v2` run of a policy (a baseline or a saved model, see
`agents.loading`) from ``reset(seed=...)`` to the end. A set that declares random rails
(`slopes`, see `envs.scenarios.SCENARIO_SETS`) draws, for slope scenario j and episode i, a
rail condition from ``default_rng([seed, j, i])``, so every policy meets exactly the same
episodes; a named scenario (``paper-stage1``, ``slope-20``) always keeps its own rail.
Metrics per (policy, scenario): success rate (stopped within 40 m, no lock-up), the same on
feasible episodes (the oracle stops them: `agents.baselines.feasible`), mean and worst stop
distance (the distance covered when the train did not stop), share of time with a locked
wheel, peak slip, magnet-on time, mean return.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from envs.physics.measure import MI
from envs.registration import ENV_ID
from envs.rules import BRAKING_PATH_LIMIT_M
from envs.scenarios import RAILS, Scenario, make_scenario, scenario_set, set_randomizes_rail

from .files import atomic_savefig, atomic_write

_ON_RAIL = slice(MI["on_rail_11"], MI["on_rail_11"] + 4)


# ---------------------------------------------------------------------------
# envs and episodes
# ---------------------------------------------------------------------------
def make_env(scenario: Any = None, **kwargs: Any) -> Any:
    """`gym.make("MineTrainBraking-v2", scenario=scenario, **kwargs)`."""
    import gymnasium as gym

    return gym.make(ENV_ID, scenario=scenario, **kwargs)


@dataclass
class Episode:
    """The outcome of one evaluation episode."""

    policy: str
    scenario: str
    slope_permille: float
    rail: str
    seed: int
    success: bool
    stopped: bool
    stop_distance_m: float | None
    distance_m: float
    lock_time_share: float
    peak_slip: float
    magnet_on_s: float
    episode_return: float
    steps: int
    feasible: bool
    end_reason: str
    #: the sensor faults that had begun by the end (ground truth: ``info["sensor_faults"]``)
    sensor_faults: list = field(default_factory=list)
    #: what a safety supervisor found (`agents.supervisor.Supervisor.diagnostics`), if any
    diagnostics: dict | None = None


@dataclass
class EpisodeSpec:
    """What an evaluation episode runs: a scenario config and a reset seed."""

    scenario: str  # the name it is reported under
    config: dict[str, Any]
    seed: int

    def make(self) -> Scenario:
        return make_scenario(self.config)


def episode_specs(scenarios: str | Sequence[str], episodes: int, seed: int = 0,
                  randomize_rail: bool = True) -> list[EpisodeSpec]:
    """The episodes of an evaluation: per scenario of the set(s), `episodes` seeded runs.

    `randomize_rail` draws the rails of the sets that declare random rails (``slopes``);
    False keeps every scenario's own rail. Named scenarios always keep theirs.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    names = [scenarios] if isinstance(scenarios, str) else list(scenarios)
    if not names:
        raise ValueError("no scenarios given")
    scs: list[tuple[Scenario, bool]] = []
    for n in names:
        scs.extend((sc, randomize_rail and set_randomizes_rail(n)) for sc in scenario_set(n))
    out = []
    for j, (sc, random_rail) in enumerate(scs):
        for i in range(episodes):
            cfg = sc.config()
            if random_rail:
                cfg["rail"] = RAILS[int(np.random.default_rng([seed, j, i]).integers(len(RAILS)))]
            out.append(EpisodeSpec(sc.name, cfg, int(seed * 100003 + j * 1009 + i)))
    return out


def run_episode(policy: Any, env: Any, seed: int, scenario_name: str = "",
                policy_name: str = "", record: bool = False
                ) -> tuple[Episode, dict[str, np.ndarray] | None]:
    """One episode of `policy` on `env` (reset with `seed`); with `record` also the
    trajectory of the paper's Fig. 3/4 quantities at every control step."""
    from agents.baselines import feasible as oracle_feasible
    from envs.simulate import measurements

    obs, info = env.reset(seed=seed)
    if hasattr(policy, "bind"):
        policy.bind(env)
    if hasattr(policy, "reset"):
        policy.reset()
    sim = env.unwrapped.sim
    sc = sim.scenario
    dt = float(env.unwrapped.config.dt)
    total, steps, lock_steps, mag_on, peak_slip = 0.0, 0, 0, 0.0, float(info["max_slip"])
    rows: list[dict[str, Any]] = []

    def snap(t: float) -> None:
        rows.append({"t": t, **measurements(sim.measurements)})

    if record:
        snap(0.0)
    start, state = True, None
    while True:  # the state a policy returns (a recurrent one's memory) goes into its next step
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]),
                                       deterministic=True)
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        lock_steps += int(info["cost"] > 0)
        mag_on += dt * float(np.mean(sim.measurements[_ON_RAIL]))
        peak_slip = max(peak_slip, float(info["max_slip"]))
        if record:
            snap(float(info["time_s"]))
        if terminated or truncated:
            break
    ep = Episode(
        policy=policy_name or getattr(policy, "name", "policy"), scenario=scenario_name or sc.name,
        slope_permille=float(sc.slope_permille),
        rail=sc.rail if isinstance(sc.rail, str) else "custom", seed=int(seed),
        success=bool(info["success"]), stopped=bool(info["stopped"]),
        stop_distance_m=info["stop_distance_m"], distance_m=float(info["distance_m"]),
        lock_time_share=lock_steps / max(steps, 1), peak_slip=peak_slip, magnet_on_s=mag_on,
        episode_return=total, steps=steps, feasible=bool(oracle_feasible(sc)),
        end_reason=str(info.get("end_reason", "")),
        sensor_faults=list(info.get("sensor_faults", [])),
        diagnostics=policy.diagnostics() if hasattr(policy, "diagnostics") else None)
    traj = None
    if record:
        traj = {k: np.array([r[k] for r in rows]) for k in ("t", "torque", "N", "slip", "F",
                                                            "v", "x")}
    return ep, traj


# ---------------------------------------------------------------------------
# many policies, many episodes (optionally in worker processes)
# ---------------------------------------------------------------------------
def _policy_env_kwargs(policy: Any, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    kw = dict(getattr(policy, "env_kwargs", {}) or {})
    kw.update(env_kwargs or {})
    kw.pop("scenario", None)
    return kw


#: the most episodes of one policy that a task runs as one batch; fixed, so that a batch, and
#: with it a torch policy's rounding, does not depend on the number of workers
BLOCK_EPISODES = 64


def _run_jobs(spec: str, jobs: list[EpisodeSpec], env_kwargs: Mapping[str, Any] | None,
              batched: bool = True) -> list[Episode]:
    """Run `jobs` for one policy spec in this process: as the rows of batched envs
    (`train.batched.run_episodes`), or with `batched` False one at a time on a single env
    (the reference: the same episodes)."""
    from agents.loading import load_policy, parse_spec

    from .batched import Job, run_episodes

    policy = load_policy(spec)
    label = parse_spec(spec).label
    if batched:
        return run_episodes(policy, [Job(j.config, j.seed, j.scenario) for j in jobs], label,
                            env_kwargs)
    kw = _policy_env_kwargs(policy, env_kwargs)
    out = []
    for job in jobs:
        env = make_env(job.config, **kw)
        try:
            ep, _ = run_episode(policy, env, job.seed, job.scenario, label)
        finally:
            env.close()
        out.append(ep)
    return out


def _run_task(task: tuple[Any, ...]) -> list[Episode]:
    """`_run_jobs` on one (policy, episodes, env_kwargs[, import_roots[, batched]]) task: the
    unit of a parallel sweep; the import roots go on sys.path first (custom controllers'
    modules)."""
    from agents.custom import add_import_roots

    add_import_roots(task[3] if len(task) > 3 else ())
    return _run_jobs(task[0], task[1], task[2], bool(task[4]) if len(task) > 4 else True)


def evaluate(policies: Sequence[str], scenarios: str | Sequence[str] = "slopes",
             episodes: int = 8, seed: int = 0, randomize_rail: bool = True,
             env_kwargs: Mapping[str, Any] | None = None, workers: int = 1,
             progress: Callable[[int, int, str], None] | None = None,
             backend: str = "process", batched: bool = True) -> list[Episode]:
    """Every policy spec on the same episodes; returns one :class:`Episode` per run.

    Each policy's episodes run in blocks of :data:`BLOCK_EPISODES`, a block as the rows of a
    batched env (`train.batched`; `batched` False: one episode at a time on a single env,
    the reference). `workers` > 1 (or ``backend="ray"``) runs the blocks through
    :func:`train.sweep.parallel_map` (results are identical). `progress(done, total, policy)`
    is called after every block in-process, and once at the end of a parallel sweep.
    """
    if not policies:
        raise ValueError("no policies given")
    from agents.loading import import_roots, load_policy

    from .sweep import parallel_map

    for spec in policies:  # fail fast on bad names, before any work
        load_policy(spec)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive int, got {workers!r}")
    specs = episode_specs(scenarios, episodes, seed, randomize_rail)
    total = len(policies) * len(specs)
    # blocks of a fixed size when batched; the one-case path keeps its blocks per scenario
    # in-process and its chunks per worker in a sweep
    step = BLOCK_EPISODES if batched else episodes
    if workers == 1 and backend == "process":
        out: list[Episode] = []
        for p in policies:  # in-process; progress per block
            for i in range(0, len(specs), step):
                out.extend(_run_jobs(p, specs[i:i + step], env_kwargs, batched))
                if progress:
                    progress(len(out), total, p)
        return out
    chunk = BLOCK_EPISODES if batched else max(1, math.ceil(len(specs) / (4 * workers)))
    roots = import_roots(policies)
    tasks = [(p, specs[i:i + chunk], env_kwargs, roots, batched) for p in policies
             for i in range(0, len(specs), chunk)]
    results = parallel_map(_run_task, tasks, workers=workers, backend=backend)
    if progress:
        progress(total, total, policies[-1])
    return [ep for chunk_eps in results for ep in chunk_eps]


# ---------------------------------------------------------------------------
# metrics, tables, plots
# ---------------------------------------------------------------------------
METRICS = ("episodes", "success_rate", "feasible_episodes", "feasible_success_rate",
           "mean_stop_distance_m", "worst_stop_distance_m", "feasible_mean_stop_distance_m",
           "lock_time_share", "peak_slip", "magnet_on_s", "mean_return")


def _metrics(eps: list[Episode]) -> dict[str, Any]:
    dist = np.array([e.stop_distance_m if e.stop_distance_m is not None else e.distance_m
                     for e in eps])
    feas = [e for e in eps if e.feasible]
    fd = np.array([e.stop_distance_m if e.stop_distance_m is not None else e.distance_m
                   for e in feas])
    return {
        "episodes": len(eps),
        "success_rate": float(np.mean([e.success for e in eps])),
        "feasible_episodes": len(feas),
        "feasible_success_rate": float(np.mean([e.success for e in feas])) if feas else None,
        "mean_stop_distance_m": float(dist.mean()),
        "worst_stop_distance_m": float(dist.max()),
        "feasible_mean_stop_distance_m": float(fd.mean()) if feas else None,
        "lock_time_share": float(np.mean([e.lock_time_share for e in eps])),
        "peak_slip": float(max(e.peak_slip for e in eps)),
        "magnet_on_s": float(np.mean([e.magnet_on_s for e in eps])),
        "mean_return": float(np.mean([e.episode_return for e in eps])),
    }


def summarize(episodes: Iterable[Episode]) -> dict[str, dict[str, dict[str, Any]]]:
    """{policy: {scenario: metrics, ..., "all": metrics over every episode}}."""
    by: dict[str, dict[str, list[Episode]]] = {}
    for e in episodes:
        by.setdefault(e.policy, {}).setdefault(e.scenario, []).append(e)
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for pol, scs in by.items():
        out[pol] = {sc: _metrics(eps) for sc, eps in scs.items()}
        out[pol]["all"] = _metrics([e for eps in scs.values() for e in eps])
    return out


def _fmt(v: Any, key: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    if "rate" in key or key == "lock_time_share":
        return f"{100 * v:.1f} %"
    return f"{v:.3f}" if key == "peak_slip" else f"{v:.2f}"


def table_rows(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> list[dict[str, Any]]:
    rows = []
    for pol, scs in summary.items():
        for sc, m in scs.items():
            rows.append({"policy": pol, "scenario": sc, **m})
    return rows


def to_csv(summary: Mapping[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=["policy", "scenario", *METRICS])
    w.writeheader()
    for r in table_rows(summary):
        w.writerow(r)
    return buf.getvalue()


def overall_markdown(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """One line per policy over all episodes (the comparison table)."""
    cols = ("success_rate", "feasible_success_rate", "mean_stop_distance_m",
            "feasible_mean_stop_distance_m", "worst_stop_distance_m", "lock_time_share",
            "peak_slip", "magnet_on_s")
    head = ("| policy | episodes | success | success (feasible) | mean stop m | mean stop m "
            "(feasible) | worst m | lock time | peak slip | magnet on s |")
    lines = [head, "|" + "---|" * (len(cols) + 2)]
    for pol, scs in summary.items():
        m = scs["all"]
        lines.append(f"| {pol} | {m['episodes']} | " + " | ".join(_fmt(m[c], c) for c in cols) + " |")
    return "\n".join(lines) + "\n"


def to_markdown(summary: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    out = ["## All episodes\n", overall_markdown(summary), "\n## Per scenario\n"]
    cols = ("success_rate", "mean_stop_distance_m", "worst_stop_distance_m", "lock_time_share",
            "peak_slip", "magnet_on_s")
    out.append("| scenario | policy | episodes | success | mean stop m | worst m | lock time "
               "| peak slip | magnet on s |\n")
    out.append("|" + "---|" * (len(cols) + 3) + "\n")
    scen = [s for s in next(iter(summary.values())) if s != "all"]
    for sc in scen:
        for pol, scs in summary.items():
            if sc in scs:
                m = scs[sc]
                out.append(f"| {sc} | {pol} | {m['episodes']} | "
                           + " | ".join(_fmt(m[c], c) for c in cols) + " |\n")
    out.append(f"\nStop distance: the braking path when the train stopped, else the distance "
               f"covered when the episode ended. Success: stopped within "
               f"{BRAKING_PATH_LIMIT_M:g} m without lock-up. Feasible: the oracle succeeds.\n")
    return "".join(out)


def write_reports(summary: Mapping[str, Any], episodes: Sequence[Episode], out: str | os.PathLike
                  ) -> dict[str, Path]:
    """results.csv, results.md, results.json and episodes.csv in `out` (atomic writes)."""
    out = Path(out)
    paths = {
        "csv": atomic_write(out / "results.csv", to_csv(summary)),
        "markdown": atomic_write(out / "results.md", to_markdown(summary)),
        "json": atomic_write(out / "results.json", json.dumps(summary, indent=1)),
    }
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(asdict(episodes[0])))
    w.writeheader()
    for e in episodes:  # the fault list and the diagnostics as JSON cells
        w.writerow({**asdict(e), "sensor_faults": json.dumps(e.sensor_faults),
                    "diagnostics": json.dumps(e.diagnostics)})
    paths["episodes"] = atomic_write(out / "episodes.csv", buf.getvalue())
    return paths


def plot_stop_vs_slope(episodes: Sequence[Episode], path: str | os.PathLike) -> Path:
    """Mean stop distance against slope, one line per policy, the 40 m limit marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    pols = list(dict.fromkeys(e.policy for e in episodes))
    for pol in pols:
        eps = [e for e in episodes if e.policy == pol]
        slopes = sorted({e.slope_permille for e in eps})
        d = [np.mean([min(e.stop_distance_m if e.stop_distance_m is not None else e.distance_m, 60.0)
                      for e in eps if e.slope_permille == s]) for s in slopes]
        ax.plot(slopes, d, marker="o", label=pol)
    ax.axhline(BRAKING_PATH_LIMIT_M, color="k", ls="--", lw=1, label="40 m limit")
    ax.set_xlabel("slope, per mille")
    ax.set_ylabel("mean stop distance, m (capped at 60)")
    ax.set_title("Stop distance vs slope (randomized rail conditions)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return p


def record_trajectories(policies: Sequence[str], scenario: Any, seed: int = 0,
                        env_kwargs: Mapping[str, Any] | None = None
                        ) -> dict[str, dict[str, np.ndarray]]:
    """One recorded episode per policy on `scenario` (name or config)."""
    from agents.loading import load_policy, parse_spec

    sc = make_scenario(scenario)
    out = {}
    for spec in policies:
        pol = load_policy(spec)
        label = parse_spec(spec).label
        env = make_env(sc.config(), **_policy_env_kwargs(pol, env_kwargs))
        try:
            _, traj = run_episode(pol, env, seed, sc.name, label, record=True)
        finally:
            env.close()
        out[label] = traj
    return out


def plot_trajectories(trajs: Mapping[str, Mapping[str, np.ndarray]], path: str | os.PathLike,
                      title: str = "") -> Path:
    """The six panels of the paper's Fig. 3/4 (wheel 11): torque, rail reaction, slip,
    braking force, velocity and braking path against time, one line per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(3, 2, figsize=(10, 9), sharex=True)
    panels = [("torque", "a) braking torque M_1, N m", lambda d: d["torque"][:, 0]),
              ("N", "b) rail reaction N_11, N", lambda d: d["N"][:, 0]),
              ("slip", "c) relative slip eps_11", lambda d: d["slip"][:, 0]),
              ("F", "d) braking force F_11, N", lambda d: d["F"][:, 0]),
              ("v", "e) velocity, m/s", lambda d: d["v"]),
              ("x", "f) braking path, m", lambda d: d["x"])]
    for ax, (_, label, get) in zip(axs.flat, panels):
        for pol, d in trajs.items():
            ax.plot(d["t"], get(d), label=pol, lw=1.2)
        ax.set_title(label, fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axs.flat[5].axhline(BRAKING_PATH_LIMIT_M, color="k", ls="--", lw=1)
    for ax in axs[-1]:
        ax.set_xlabel("time, s")
    axs.flat[0].legend(fontsize=7)
    fig.suptitle(title or "Braking trajectories (paper Fig. 3/4 panels)")
    fig.tight_layout()
    p = atomic_savefig(fig, path, dpi=100)
    plt.close(fig)
    return p
