"""The standard algorithms' reference scores: RL Zoo recipes, trained and benchmarked.

Each row of the table is a recipe of ``train/zoo/hyperparams`` (RL Zoo's format: the env id,
``n_timesteps``, ``policy``, ``normalize``, ``env_kwargs`` choosing the `sensors` observation,
``vec_env_wrapper`` and ``callback`` where a recipe needs them; the rest goes to the
algorithm) trained bare for each seed on the same step budget, then run on the held-out
benchmark (`train.benchmark`; the quick and the full number of cases per suite) bare and
under the safety supervisor (``bare:`` / ``supervised:`` specs, `agents.loading`). The
project's own settings (threads, the recipes' labels, the cases, the reference controllers)
are in ``train/zoo/settings.yml``.

A run folder ``OUT/runs/<recipe>/seed<k>/`` holds ``model.zip`` (with its VecNormalize
statistics and meta, `train.saving.save_atomic`) and ``eval-<cases>.json`` (the benchmark's
rows of the model bare and supervised, and the wall times); ``OUT/references/cases-<n>.json``
holds the oracle's and the reference controllers' rows, run once per number of cases. Every
file is written atomically, so an interrupted table resumes where it stopped
(:func:`run_zoo` with ``resume``: a run whose model and evaluations exist is skipped).
:func:`collect` turns the folder into the results (per recipe, benchmark and supervision:
the mean and spread over the seeds of success on the feasible cases, the stop paired against
the oracle's, lock-ups on feasible cases and the cost per episode, the wall times, the budget
and the command that recreates the row); :func:`render_markdown` renders them, and
:func:`replace_between_markers` puts the table into a page between :data:`BEGIN` and
:data:`END`.

Tuning on the development set (never on the benchmark): :func:`tune`, an optuna study over
RL Zoo's samplers (`rl_zoo3.hyperparams_opt`), each trial trained by the same trainer and
scored on the development cases (`train.benchmark.development_cases`).
"""

from __future__ import annotations

import json
import math
import os
import shlex
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import yaml

from envs.registration import ENV_ID

from .files import atomic_write

ZOO_DIR = Path(__file__).resolve().with_name("zoo")
HYPERPARAMS_DIR = ZOO_DIR / "hyperparams"
SETTINGS_PATH = ZOO_DIR / "settings.yml"
#: the markers of the table in a page (docs/leaderboard.md)
BEGIN, END = "<!-- zoo:begin -->", "<!-- zoo:end -->"
#: the stored results of the reference table that docs/leaderboard.md shows (minebrake zoo's
#: zoo.json of the full budget, copied here)
STORED_RESULTS = ZOO_DIR / "results.json"
#: the results file's format tag
FORMAT = "minebrake-zoo"
#: RL Zoo's keys that are no argument of the algorithm
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs", "env_wrapper",
            "vec_env_wrapper", "callback", "frame_stack", "noise_type", "noise_std",
            "monitor_kwargs")
#: RL Zoo's schedule keys ("lin_<value>": linear decay to 0)
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf", "delta_std")
EVALUATIONS = ("bare", "supervised")


# ---------------------------------------------------------------------------
# settings and recipes
# ---------------------------------------------------------------------------
def load_settings(path: str | os.PathLike = SETTINGS_PATH) -> dict[str, Any]:
    """The project's settings of the table (``train/zoo/settings.yml``), checked."""
    data = yaml.safe_load(Path(path).read_text())
    need = ("recipes", "budget_steps", "torch_threads", "numba_threads", "cases", "references")
    missing = [k for k in need if not isinstance(data, dict) or k not in data]
    if missing:
        raise ValueError(f"{path}: missing {missing}")
    for name, r in data["recipes"].items():
        if set(r) != {"algo", "file", "label"}:
            raise ValueError(f"{path}: recipe {name!r} needs exactly algo, file and label, "
                             f"got {sorted(r)}")
    return data


def recipe_names() -> list[str]:
    return list(load_settings()["recipes"])


def recipe_path(name: str) -> Path:
    recipes = load_settings()["recipes"]
    if name not in recipes:
        raise ValueError(f"unknown recipe {name!r}; known: {list(recipes)}")
    return HYPERPARAMS_DIR / recipes[name]["file"]


def read_recipe(name: str) -> dict[str, Any]:
    """The raw hyperparameters of recipe `name` for ENV_ID, as RL Zoo reads them."""
    p = recipe_path(name)
    data = yaml.safe_load(p.read_text())
    if not isinstance(data, dict) or ENV_ID not in data:
        raise ValueError(f"{p}: expected a mapping with the key {ENV_ID!r}")
    return dict(data[ENV_ID])


def _eval_kwargs(text: str, key: str) -> Any:
    """A ``dict(...)`` string of a recipe, as RL Zoo evaluates it (``nn`` is torch.nn)."""
    import torch.nn as nn

    try:
        return eval(text, {"__builtins__": {}}, {"dict": dict, "nn": nn,  # noqa: S307
                                                  "True": True, "False": False})
    except Exception as exc:
        raise ValueError(f"{key}: cannot read {text!r} ({type(exc).__name__}: {exc})") from None


def _import(name: str) -> Any:
    import importlib

    module, _, attr = name.rpartition(".")
    if not module:
        raise ValueError(f"{name!r}: expected package.module.Class")
    return getattr(importlib.import_module(module), attr)


def _named_list(value: Any, key: str) -> list[tuple[Any, dict[str, Any]]]:
    """RL Zoo's wrapper / callback entries: a name, a one-key dict {name: kwargs}, or a list
    of them, as (class, kwargs)."""
    out = []
    for entry in value if isinstance(value, list) else [value]:
        if isinstance(entry, dict):
            if len(entry) != 1:
                raise ValueError(f"{key}: each entry is one name with its kwargs, got {entry!r}")
            (name, kwargs), = entry.items()
            out.append((_import(name), dict(kwargs or {})))
        else:
            out.append((_import(str(entry)), {}))
    return out


@dataclass
class Recipe:
    """A recipe read as RL Zoo reads it: the algorithm's keyword arguments and the rest."""

    name: str
    algo: str  # RL Zoo's algorithm name (ppo, sac, td3, ppo_lstm)
    label: str
    n_envs: int
    n_timesteps: int
    policy: str
    normalize: dict[str, Any] | None  # VecNormalize's kwargs, None: no normalization
    env_kwargs: dict[str, Any]
    vec_env_wrappers: list[tuple[Any, dict[str, Any]]]
    callbacks: list[tuple[Any, dict[str, Any]]]
    noise: tuple[str, float] | None
    kwargs: dict[str, Any]  # everything else: the algorithm's

    @property
    def needs_cost(self) -> bool:
        """A wrapper reads every step's info (the Lagrangian's cost)."""
        from .lagrangian import LagrangianVecEnv

        return any(issubclass(cls, LagrangianVecEnv) for cls, _ in self.vec_env_wrappers)


def load_recipe(name: str, overrides: Mapping[str, Any] | None = None) -> Recipe:
    """Recipe `name` (``train/zoo/settings.yml``'s recipes) interpreted as RL Zoo's
    ExperimentManager does: ``lin_`` schedules, ``dict(...)`` strings, normalize (with the
    recipe's gamma), the action noise, wrappers and callbacks by name; `overrides` go over
    the file's keys (as RL Zoo's ``-params``)."""
    from .training import linear_schedule

    meta = load_settings()["recipes"].get(name)
    hp = read_recipe(name)
    hp.update(dict(overrides or {}))
    for key in ("env_wrapper", "frame_stack"):
        if hp.get(key) is not None:
            raise ValueError(f"recipe {name!r}: {key} is not supported by minebrake zoo "
                             "(the native batched env has no per-env wrappers)")
    kwargs = {k: v for k, v in hp.items() if k not in ZOO_KEYS}
    for key in SCHEDULE_KEYS:
        v = kwargs.get(key)
        if isinstance(v, str):
            kind, _, value = v.partition("_")
            if kind != "lin":
                raise ValueError(f"recipe {name!r}: {key} {v!r}: only lin_<value> schedules")
            kwargs[key] = linear_schedule(float(value))
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = _eval_kwargs(kwargs["policy_kwargs"], "policy_kwargs")
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    norm = hp.get("normalize", False)
    if isinstance(norm, str):
        norm = _eval_kwargs(norm, "normalize")
    normalize = (dict(norm) if isinstance(norm, dict) else {}) if norm else None
    if normalize is not None and "gamma" in hp:
        normalize["gamma"] = float(hp["gamma"])
    env_kwargs = hp.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"recipe {name!r}: env_kwargs must be a mapping, got {env_kwargs!r}")
    noise = None
    if hp.get("noise_type") is not None:
        noise = (str(hp["noise_type"]).strip(), float(hp["noise_std"]))
    return Recipe(name=name, algo=meta["algo"], label=meta["label"],
                  n_envs=int(hp.get("n_envs", 1)), n_timesteps=int(float(hp["n_timesteps"])),
                  policy=str(hp["policy"]), normalize=normalize, env_kwargs=dict(env_kwargs),
                  vec_env_wrappers=_named_list(hp["vec_env_wrapper"], "vec_env_wrapper")
                  if hp.get("vec_env_wrapper") else [],
                  callbacks=_named_list(hp["callback"], "callback") if hp.get("callback") else [],
                  noise=noise, kwargs=kwargs)


def algo_class(algo: str) -> Any:
    """The SB3 / sb3-contrib class of RL Zoo's algorithm name."""
    from agents.loading import _algo_class

    return _algo_class(algo)


def _action_noise(noise: tuple[str, float], n_actions: int) -> Any:
    from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

    kind, std = noise
    if "normal" in kind:
        return NormalActionNoise(np.zeros(n_actions), std * np.ones(n_actions))
    if "ornstein-uhlenbeck" in kind:
        return OrnsteinUhlenbeckActionNoise(np.zeros(n_actions), std * np.ones(n_actions))
    raise ValueError(f"unknown noise_type {kind!r}")


# ---------------------------------------------------------------------------
# training one run
# ---------------------------------------------------------------------------
def make_training_env(recipe: Recipe, seed: int) -> tuple[Any, Any]:
    """The recipe's training VecEnv: the native batched env (every row's info where a
    wrapper reads it), a VecMonitor, the recipe's VecEnv wrappers and VecNormalize, as RL
    Zoo stacks them; returns (the VecEnv, its VecNormalize or None)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from envs.sb3_vec import MineTrainBrakingSB3VecEnv

    venv: Any = MineTrainBrakingSB3VecEnv(num_envs=recipe.n_envs, scenario=None,
                                          light_infos=not recipe.needs_cost, **recipe.env_kwargs)
    venv.seed(seed)
    venv = VecMonitor(venv)
    for cls, kw in recipe.vec_env_wrappers:
        venv = cls(venv, **kw)
    norm = None
    if recipe.normalize is not None:
        venv = norm = VecNormalize(venv, **recipe.normalize)
    return venv, norm


def model_label(name: str, seed: int) -> str:
    """The report name of a run's model (bare; ``+supervisor`` under the supervisor)."""
    return f"zoo-{name}-seed{seed}"


def rl_zoo_command(name: str, seed: int, timesteps: int) -> str:
    """The RL Zoo command that trains the same recipe (its own env stack and layout; no
    evaluation env during training, which RL Zoo would build without the recipe's env_kwargs)."""
    recipe = load_settings()["recipes"][name]
    return (f"python -m rl_zoo3.train --algo {recipe['algo']} --env {ENV_ID} --gym-packages envs "
            f"--conf-file train/zoo/hyperparams/{recipe['file']} -n {timesteps} --seed {seed} "
            "--eval-freq -1")


def build_model(name: str, seed: int, overrides: Mapping[str, Any] | None = None
                ) -> tuple[Recipe, Any, Any, Any, list[Any]]:
    """Recipe `name`'s untrained model on its training env, with the settings' thread counts
    and `seed`: (the recipe, the model, the VecEnv, its VecNormalize or None, the callbacks
    for ``learn``)."""
    import numba
    import torch
    from stable_baselines3.common.utils import set_random_seed

    settings = load_settings()
    recipe = load_recipe(name, overrides)
    torch.set_num_threads(int(settings["torch_threads"]))
    numba.set_num_threads(min(int(settings["numba_threads"]), numba.config.NUMBA_NUM_THREADS))
    set_random_seed(seed)
    venv, norm = make_training_env(recipe, seed)
    kwargs = dict(recipe.kwargs)
    if recipe.noise is not None and "action_noise" not in kwargs:  # a tuner's sampled noise wins
        kwargs["action_noise"] = _action_noise(recipe.noise, venv.action_space.shape[0])
    callbacks = [cls(**kw) for cls, kw in recipe.callbacks]
    model = algo_class(recipe.algo)(recipe.policy, venv, seed=int(seed), verbose=0,
                                    device="cpu", **kwargs)
    return recipe, model, venv, norm, callbacks


def train_run(name: str, seed: int, timesteps: int, out: str | os.PathLike,
              overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Train recipe `name` with `seed` for `timesteps` env steps into ``out/model.zip``
    (model, VecNormalize statistics and meta, atomically); returns the meta."""
    from .provenance import machine
    from .saving import save_atomic

    t0 = time.perf_counter()
    recipe, model, venv, norm, callbacks = build_model(name, seed, overrides)
    try:
        model.learn(total_timesteps=int(timesteps), callback=callbacks or None,
                    progress_bar=False)
    finally:
        venv.close()
    wall = time.perf_counter() - t0
    meta: dict[str, Any] = {
        "name": model_label(name, seed), "algo": recipe.algo, "recipe": name,
        "recipe_file": f"train/zoo/hyperparams/{recipe_path(name).name}",
        "hyperparams": read_recipe(name),
        "overrides": {k: repr(v) for k, v in (overrides or {}).items()},
        "env_id": ENV_ID, "env_kwargs": recipe.env_kwargs,
        "observation": recipe.env_kwargs.get("observation", "full"), "controller": "direct",
        "supervised": False, "seed": int(seed), "n_envs": recipe.n_envs,
        "timesteps": int(timesteps), "timesteps_done": int(model.num_timesteps),
        "train_wall_s": wall, "steps_per_s": int(model.num_timesteps) / wall,
        "rl_zoo_command": rl_zoo_command(name, seed, timesteps), "machine": machine()}
    for cb in callbacks:
        if hasattr(cb, "history"):
            meta["lagrangian"] = {"history": cb.history, "multiplier": cb.wrapper.multiplier,
                                  "cost_limit": cb.wrapper.cost_limit,
                                  "multiplier_lr": cb.wrapper.multiplier_lr}
    save_atomic(model, norm, Path(out) / "model.zip", meta)
    return meta


# ---------------------------------------------------------------------------
# benchmark rows
# ---------------------------------------------------------------------------
def benchmark_rows(specs: Sequence[str], cases: int, development: bool = False
                   ) -> list[dict[str, Any]]:
    """The benchmark's rows (`train.benchmark.run_cases`, batched) of `specs` on `cases`
    cases per suite, without the oracle; `development`: the development set's draws."""
    from .benchmark import SUITES, development_cases, suite_cases, with_twins
    from .benchmark.running import case_blocks, run_cases

    all_cases = (with_twins(development_cases(cases)) if development
                 else suite_cases(SUITES, cases))
    rows: list[dict[str, Any]] = []
    for block in case_blocks(all_cases):
        rows.extend(run_cases((list(specs), block, [], True)))
    return rows


def _clean(value: Any) -> Any:
    """JSON-ready: numpy scalars as Python numbers, NaN as None."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _write_json(path: Path, data: Any) -> Path:
    return atomic_write(path, json.dumps(_clean(data), indent=None, separators=(",", ":")))


def run_folder(out: Path, name: str, seed: int) -> Path:
    return out / "runs" / name / f"seed{seed}"


def eval_path(folder: Path, cases: int) -> Path:
    return folder / f"eval-{cases}.json"


def references_path(out: Path, cases: int) -> Path:
    return out / "references" / f"cases-{cases}.json"


def evaluate_run(folder: Path, cases: int) -> dict[str, Any]:
    """The model of `folder` bare and supervised on `cases` cases per suite, into
    ``eval-<cases>.json``."""
    model = folder / "model.zip"
    t0 = time.perf_counter()
    rows = benchmark_rows([f"bare:{model}", f"supervised:{model}"], cases)
    data = {"cases": cases, "eval_wall_s": time.perf_counter() - t0, "rows": rows}
    _write_json(eval_path(folder, cases), data)
    return data


def evaluate_references(out: Path, cases: int, references: Sequence[str]) -> dict[str, Any]:
    """The oracle and the reference controllers on `cases` cases per suite, once."""
    from .benchmark import REFERENCE

    t0 = time.perf_counter()
    rows = benchmark_rows([*references, REFERENCE], cases)
    data = {"cases": cases, "specs": list(references), "eval_wall_s": time.perf_counter() - t0,
            "rows": rows}
    _write_json(references_path(out, cases), data)
    return data


# ---------------------------------------------------------------------------
# the table: tasks, resume, parallel runs
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """One unit of the table: a recipe x seed (train if its model is missing, then each
    missing evaluation), or the references of one number of cases (name None)."""

    name: str | None
    seed: int
    timesteps: int
    cases: tuple[int, ...]
    out: str
    references: tuple[str, ...] = ()


def run_task(task: Task) -> dict[str, Any]:
    """Do what of `task` is not on disk yet; returns what it did (top level: picklable for
    worker processes and Ray)."""
    out = Path(task.out)
    if task.name is None:
        (n,) = task.cases
        evaluate_references(out, n, task.references)
        return {"task": "references", "cases": n}
    folder = run_folder(out, task.name, task.seed)
    done: dict[str, Any] = {"task": task.name, "seed": task.seed, "trained": False,
                            "evaluated": []}
    if not (folder / "model.zip").is_file():
        train_run(task.name, task.seed, task.timesteps, folder)
        done["trained"] = True
    for n in task.cases:
        if not eval_path(folder, n).is_file():
            evaluate_run(folder, n)
            done["evaluated"].append(n)
    return done


def task_done(task: Task) -> bool:
    out = Path(task.out)
    if task.name is None:
        return references_path(out, task.cases[0]).is_file()
    folder = run_folder(out, task.name, task.seed)
    return (folder / "model.zip").is_file() and all(eval_path(folder, n).is_file()
                                                    for n in task.cases)


def _check_resumable(out: Path, tasks: Sequence[Task]) -> None:
    """What is on disk must be what the table asks for, else a ValueError: a run's budget
    and recipe (its meta), the references' controllers."""
    from agents.loading import read_meta

    for t in tasks:
        if t.name is None:
            path = references_path(out, t.cases[0])
            if path.is_file():
                specs = json.loads(path.read_text()).get("specs")
                if specs != list(t.references):
                    raise ValueError(f"{path}: holds the references {specs}, the table asks for "
                                     f"{list(t.references)}: use another --out or the same "
                                     "--references")
            continue
        model = run_folder(out, t.name, t.seed) / "model.zip"
        if model.is_file():
            meta = read_meta(model)
            steps = meta.get("timesteps")
            if steps != t.timesteps:
                raise ValueError(f"{model}: trained for {steps} steps, the table asks for "
                                 f"{t.timesteps}: use another --out or the same --timesteps")
            if "hyperparams" in meta and meta["hyperparams"] != read_recipe(t.name):
                raise ValueError(f"{model}: trained on another version of "
                                 f"{recipe_path(t.name).name} than the one in train/zoo/"
                                 "hyperparams now: use another --out, or delete the run to "
                                 "retrain it")


def map_tasks(tasks: Sequence[Task], workers: int, backend: str,
              on_done: Callable[[Task, dict[str, Any]], None]) -> None:
    """Run `tasks`: in this process for one worker, else over a process pool or Ray (one
    CPU a task); `on_done` after each, in the order they finish."""
    if workers == 1 and backend == "process":
        for t in tasks:
            on_done(t, run_task(t))
        return
    if backend == "ray":
        import ray

        started = not ray.is_initialized()
        if started:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        try:
            remote = ray.remote(num_cpus=1)(run_task)
            pending = {remote.remote(t): t for t in tasks}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    on_done(pending.pop(ref), ray.get(ref))
        finally:
            if started:
                ray.shutdown()
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver")) as pool:
        futures = {pool.submit(run_task, t): t for t in tasks}
        for f in as_completed(futures):
            on_done(futures[f], f.result())


def default_backend(workers: int) -> str:
    """Ray where it is installed and more than one worker runs, else the process pool."""
    if workers == 1:
        return "process"
    try:
        import ray  # noqa: F401
    except ImportError:
        return "process"
    return "ray"


def zoo_command(names: Sequence[str], seeds: Sequence[int], timesteps: int,
                cases: Sequence[int], references: Sequence[str] | None = None) -> str:
    """The command that recreates the rows of `names` (with `references` where they are not
    the settings' own)."""
    args = ["minebrake", "zoo", "--algos", *names, "--seeds", *map(str, seeds),
            "--timesteps", str(timesteps), "--cases", *map(str, cases)]
    if references is not None and list(references) != list(load_settings()["references"]):
        args += ["--references", *references]
    return shlex.join(args)


def run_zoo(names: Sequence[str], seeds: Sequence[int], timesteps: int,
            out: str | os.PathLike, cases: Sequence[int], references: Sequence[str],
            resume: bool = False, workers: int = 1, backend: str | None = None,
            progress: bool = True, command: str | None = None) -> dict[str, Any]:
    """Train and evaluate every recipe x seed into `out` (skipping what is on disk with
    `resume`), then write ``zoo.json`` and ``zoo.md``; returns the results. The results'
    ``command`` recreates the table; `command` is stored as its ``invocation`` (the command
    line that ran); ``wall_s`` is this invocation's wall time, ``compute_s`` the sum of every
    run's and reference's training and evaluation (the whole table on one core)."""
    known = recipe_names()
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise ValueError(f"unknown recipe(s) {bad or names!r}; known: {known}")
    for label, values in (("--seeds", seeds), ("--cases", cases)):
        if not values or any(isinstance(v, bool) or not isinstance(v, int) or v < (0 if label
                             == "--seeds" else 1) for v in values) or len(set(values)) < len(values):
            raise ValueError(f"{label} must be distinct integers (>= 0 for seeds, >= 1 for "
                             f"cases), got {list(values)}")
    if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"--timesteps must be a positive integer, got {timesteps!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers must be a positive integer, got {workers!r}")
    backend = backend or default_backend(workers)
    out = Path(out)
    from agents.loading import parse_spec

    for spec in references:
        parse_spec(spec)
    if not resume and ((out / "runs").exists() or (out / "references").exists()):
        raise ValueError(f"--out {out}: holds a table's runs already; pass --resume to go on "
                         "with them, or choose another folder")
    tasks = [Task(None, 0, timesteps, (n,), str(out), tuple(references)) for n in cases]
    tasks += [Task(n, s, timesteps, tuple(cases), str(out)) for n in names for s in seeds]
    _check_resumable(out, tasks)
    todo = [t for t in tasks if not task_done(t)]
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="zoo", unit="run")

    def on_done(task: Task, info: dict[str, Any]) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{task.name or 'references'} seed {task.seed}")
            bar.update(1)

    try:
        map_tasks(todo, workers, backend, on_done)
    finally:
        if bar is not None:
            bar.close()
    results = collect(out, names, seeds, timesteps, cases, references,
                      zoo_command(names, seeds, timesteps, cases, references))
    results["meta"]["invocation"] = command
    results["meta"]["wall_s"] = time.perf_counter() - t0
    results["meta"]["workers"], results["meta"]["backend"] = workers, backend
    write_results(results, out)
    return results


# ---------------------------------------------------------------------------
# the results
# ---------------------------------------------------------------------------
def spread(values: Sequence[float | None]) -> dict[str, Any]:
    """Mean, min, max and sample standard deviation over the seeds (None where a value
    is missing: then over the others)."""
    v = [float(x) for x in values if x is not None]
    return {"values": list(values), "mean": float(np.mean(v)) if v else None,
            "min": min(v) if v else None, "max": max(v) if v else None,
            "std": float(np.std(v, ddof=1)) if len(v) > 1 else None}


def episode_cost(rows: Sequence[Mapping[str, Any]], label: str) -> float | None:
    """The mean cost per episode of `label` (info["cost"] summed: its locked control steps),
    over the benchmark's cases (the fault cases' twins left out)."""
    costs = [r["lock_time_share"] * r["steps"] for r in rows
             if r["policy"] == label and r.get("twin") is not True]
    return float(np.mean(costs)) if costs else None


def _row_metrics(summary: Mapping[str, Any], rows: Sequence[Mapping[str, Any]],
                 label: str) -> dict[str, Any]:
    m = summary["all"][label]
    return {"success": m["feasible_success_rate"], "paired_stop": m["paired_stop_ratio"],
            "lockups": m["feasible_lockups"], "cost": episode_cost(rows, label),
            "feasible_episodes": m["feasible_cases"], "episodes": m["cases"]}


def collect(out: str | os.PathLike, names: Sequence[str], seeds: Sequence[int],
            timesteps: int, cases: Sequence[int], references: Sequence[str],
            command: str) -> dict[str, Any]:
    """The results of the table in `out` (every run and reference on disk)."""
    from agents.loading import parse_spec, read_meta

    from .benchmark import BENCHMARK_VERSION, REFERENCE, SUITES, summarize
    from .provenance import machine

    out = Path(out)
    settings = load_settings()
    rows_out: list[dict[str, Any]] = []
    refs_out: list[dict[str, Any]] = []
    compute = 0.0  # every training once, every evaluation and reference run, seconds
    for n in cases:
        ref = json.loads(references_path(out, n).read_text())
        compute += float(ref["eval_wall_s"])
        oracle = [r for r in ref["rows"] if r["policy"] == REFERENCE]
        ref_summary = summarize(ref["rows"])
        for spec in [*references, REFERENCE]:
            label = parse_spec(spec).label
            refs_out.append({"controller": label, "spec": spec, "cases": n,
                             **_row_metrics(ref_summary, ref["rows"], label)})
        for name in names:
            per_seed: dict[str, list[dict[str, Any]]] = {e: [] for e in EVALUATIONS}
            walls, evals = [], []
            for s in seeds:
                folder = run_folder(out, name, s)
                meta = read_meta(folder / "model.zip")
                ev = json.loads(eval_path(folder, n).read_text())
                summary = summarize(ev["rows"] + oracle)
                bare = model_label(name, s)
                for e, label in zip(EVALUATIONS, (bare, f"{bare}+supervisor")):
                    per_seed[e].append(_row_metrics(summary, ev["rows"], label))
                walls.append(meta.get("train_wall_s"))
                evals.append(ev["eval_wall_s"])
                compute += float(ev["eval_wall_s"]) + (float(meta.get("train_wall_s") or 0.0)
                                                       if n == cases[0] else 0.0)
            for e in EVALUATIONS:
                ms = per_seed[e]
                rows_out.append({
                    "recipe": name, "label": settings["recipes"][name]["label"],
                    "algo": settings["recipes"][name]["algo"], "evaluation": e, "cases": n,
                    "seeds": list(seeds), "timesteps": timesteps,
                    **{k: spread([m[k] for m in ms]) for k in ("success", "paired_stop",
                                                               "lockups", "cost")},
                    "train_wall_s": spread(walls), "eval_wall_s": spread(evals),
                    "command": zoo_command([name], seeds, timesteps, cases)})
    meta = {"format": FORMAT, "env_id": ENV_ID, "benchmark_version": BENCHMARK_VERSION,
            "suites": list(SUITES), "cases": list(cases), "recipes": list(names),
            "seeds": list(seeds), "timesteps": timesteps, "references": list(references),
            "command": command, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "compute_s": compute, "machine": machine()}
    return {"meta": meta, "rows": rows_out, "references": refs_out}


#: the per-seed quantities of a row (each a :func:`spread` over its seeds)
SPREAD_KEYS = ("success", "paired_stop", "lockups", "cost", "train_wall_s", "eval_wall_s")


def merge_seeds(stored: Mapping[str, Any], more: Mapping[str, Any]) -> dict[str, Any]:
    """`stored` with the seeds of `more` (both :func:`collect` results of the same recipes'
    settings, benchmark and step budget) added to the rows of the same recipe, evaluation and
    cases: each quantity's values joined in seed order and its spread taken again, the
    commands and the compute summed. A seed in both, or a row or setting that differs, is an
    error: no run is counted twice or reported as another's."""
    sm, mm = stored["meta"], more["meta"]
    for key in ("env_id", "benchmark_version", "suites", "cases", "timesteps"):
        if sm[key] != mm[key]:
            raise ValueError(f"cannot merge zoo results: {key} {sm[key]!r} != {mm[key]!r}")
    rows = [dict(r) for r in stored["rows"]]
    index = {(r["recipe"], r["evaluation"], r["cases"]): r for r in rows}
    for add in more["rows"]:
        key = (add["recipe"], add["evaluation"], add["cases"])
        if key not in index:
            rows.append(dict(add))
            index[key] = rows[-1]
            continue
        row = index[key]
        if set(row["seeds"]) & set(add["seeds"]):
            raise ValueError(f"cannot merge zoo results: {key} has seeds "
                             f"{sorted(set(row['seeds']) & set(add['seeds']))} twice")
        n_seeds = len(row["seeds"]) + len(add["seeds"])
        pairs = sorted(zip(row["seeds"] + add["seeds"], range(n_seeds)))
        order = [i for _, i in pairs]
        row["seeds"] = [s for s, _ in pairs]
        for k in SPREAD_KEYS:
            values = row[k]["values"] + add[k]["values"]
            row[k] = spread([values[i] for i in order])
        row["command"] = zoo_command([row["recipe"]], row["seeds"], sm["timesteps"],
                                     sm["cases"])
    recipes = list(dict.fromkeys([*sm["recipes"], *mm["recipes"]]))
    per_recipe = {name: next(r["seeds"] for r in rows if r["recipe"] == name)
                  for name in recipes}
    seeds = sorted({s for v in per_recipe.values() for s in v})
    meta = {**sm, "recipes": recipes, "seeds": seeds, "seeds_per_recipe": per_recipe,
            "command": zoo_command(recipes, seeds, sm["timesteps"], sm["cases"]),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "compute_s": float(sm.get("compute_s") or 0.0) + float(mm.get("compute_s") or 0.0)}
    return {"meta": meta, "rows": rows, "references": list(stored["references"])}


def write_results(results: Mapping[str, Any], out: str | os.PathLike) -> dict[str, Path]:
    """``zoo.json`` (the results) and ``zoo.md`` (:func:`render_markdown`) in `out`."""
    out = Path(out)
    return {"json": atomic_write(out / "zoo.json", json.dumps(_clean(results), indent=1)),
            "markdown": atomic_write(out / "zoo.md", render_markdown(results))}


def read_results(path: str | os.PathLike) -> dict[str, Any]:
    data = json.loads(Path(path).read_text())
    if not isinstance(data, dict) or data.get("meta", {}).get("format") != FORMAT:
        raise ValueError(f"{path}: not a results file of minebrake zoo (format {FORMAT!r})")
    return data


def _pct(s: Mapping[str, Any], signed: bool = False) -> str:
    if s.get("mean") is None:
        return "-"
    f = (lambda v: f"{100 * v:+.1f}") if signed else (lambda v: f"{100 * v:.1f}")
    if s.get("std") is None:
        return f"{f(s['mean'])} %"
    return f"{f(s['mean'])} % [{f(s['min'])}, {f(s['max'])}]"


def _num(s: Mapping[str, Any], digits: int = 2) -> str:
    if s.get("mean") is None:
        return "-"
    if s.get("std") is None:
        return f"{s['mean']:.{digits}f}"
    return f"{s['mean']:.{digits}f} [{s['min']:.{digits}f}, {s['max']:.{digits}f}]"


def _steps(n: int) -> str:
    return f"{n / 1e6:g}M" if n >= 1e6 else f"{n / 1e3:g}k" if n >= 1e3 else str(n)


def _wall(seconds: float) -> str:
    """A wall time in s, min or h."""
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def _one(v: Any, signed: bool = False, pct: bool = True) -> str:
    if v is None:
        return "-"
    if not pct:
        return f"{v:.2f}"
    return f"{100 * v:+.1f} %" if signed else f"{100 * v:.1f} %"


def render_markdown(results: Mapping[str, Any]) -> str:
    """The table of `results` (:func:`collect`), one per number of cases per suite: each
    recipe bare and under the supervisor (mean [min, max] over the seeds), the reference
    controllers beside them, and the command of each recipe's rows."""
    meta = results["meta"]
    seed_sets = {tuple(r["seeds"]) for r in results["rows"]}
    seeds = (f"seeds {', '.join(map(str, meta['seeds']))}" if len(seed_sets) <= 1
             else "the seeds each row's command names")
    lines = [f"Reference scores of the standard algorithms on {meta['env_id']} (benchmark "
             f"version {meta['benchmark_version']}, suites {', '.join(meta['suites'])}): each "
             f"trained bare from `sensors` for {_steps(meta['timesteps'])} steps per seed "
             f"({seeds}), then run bare and under the safety "
             "supervisor. Success on the feasible cases and the stop paired against the "
             "oracle's: mean [min, max] over the seeds; lock-ups on feasible cases: per seed; "
             "cost: locked control steps per episode (the env's `info[\"cost\"]` summed); "
             "training: wall time per seed.", ""]
    for n in meta["cases"]:
        lines += [f"**{n} cases per suite**", "",
                  "| controller | evaluated | success on feasible cases | stop vs oracle | "
                  "lock-ups on feasible cases | cost per episode | training | steps |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in (r for r in results["rows"] if r["cases"] == n):
            lockups = ", ".join("-" if v is None else str(v) for v in r["lockups"]["values"])
            wall = r["train_wall_s"]
            train = "-" if wall["mean"] is None else _wall(wall["mean"])
            lines.append(f"| {r['label']} | {r['evaluation']} | {_pct(r['success'])} | "
                         f"{_pct(r['paired_stop'], signed=True)} | {lockups} | "
                         f"{_num(r['cost'])} | {train} | {_steps(r['timesteps'])} |")
        for r in (r for r in results["references"] if r["cases"] == n):
            lines.append(f"| {r['controller']} | reference | {_one(r['success'])} | "
                         f"{_one(r['paired_stop'], signed=True)} | {r['lockups']} | "
                         f"{_one(r['cost'], pct=False)} | - | - |")
        lines.append("")
    short = [f"{next(r['label'] for r in results['rows'] if r['recipe'] == n)} "
             f"({len(next(r['seeds'] for r in results['rows'] if r['recipe'] == n))} of 3)"
             for n in meta["recipes"]
             if len(next(r["seeds"] for r in results["rows"] if r["recipe"] == n)) < 3]
    if short:
        lines += ["Fewer than 3 seeds: " + ", ".join(short) + ".", ""]
    missing = [v["label"] for k, v in load_settings()["recipes"].items()
               if k not in meta["recipes"]]
    if missing:
        lines += ["Not in the table yet: " + ", ".join(missing) + " (`minebrake zoo --algos "
                  + " ".join(k for k in load_settings()["recipes"] if k not in meta["recipes"])
                  + "` trains them).", ""]
    lines += ["Commands that recreate the rows:", ""]
    for name in meta["recipes"]:
        cmd = next(r["command"] for r in results["rows"] if r["recipe"] == name)
        label = next(r["label"] for r in results["rows"] if r["recipe"] == name)
        lines.append(f"- {label}: `{cmd}`")
    whole = f"- the whole table: `{meta['command']}`"
    if meta.get("compute_s") is not None:
        cpu = (meta.get("machine") or {}).get("cpu", "the machine of the results")
        whole += (f" ({_wall(meta['compute_s'])} of training and evaluation one run after "
                  f"another on one core of {cpu}; --workers spreads the runs over cores)")
    lines.append(whole)
    return "\n".join(lines) + "\n"


def replace_between_markers(page: str, block: str, begin: str = BEGIN, end: str = END) -> str:
    """`page` with the text between the lines `begin` and `end` replaced by `block`; a
    ValueError unless each marker is there once, `begin` first."""
    for m in (begin, end):
        if page.count(m) != 1:
            raise ValueError(f"the page must hold the marker {m!r} once, found it "
                             f"{page.count(m)} times")
    head, rest = page.split(begin)
    if end not in rest:
        raise ValueError(f"the marker {end!r} comes before {begin!r}")
    _, tail = rest.split(end)
    return f"{head}{begin}\n{block.rstrip()}\n{end}{tail}"


def between_markers(page: str, begin: str = BEGIN, end: str = END) -> str:
    """The text between the markers of `page` (what :func:`replace_between_markers` put)."""
    replace_between_markers(page, "", begin, end)  # checks the markers
    return page.split(begin)[1].split(end)[0].strip("\n") + "\n"


def write_page(page: str | os.PathLike, results: Mapping[str, Any]) -> Path:
    """The table of `results` into the page file between its markers (atomic)."""
    p = Path(page)
    return atomic_write(p, replace_between_markers(p.read_text(), render_markdown(results)))


# ---------------------------------------------------------------------------
# tuning on the development set
# ---------------------------------------------------------------------------
def dev_score(model: Path, cases: int) -> float:
    """Success on the feasible cases of the development set, the model bare."""
    from .benchmark import REFERENCE, summarize

    rows = benchmark_rows([f"bare:{model}", REFERENCE], cases, development=True)
    from agents.loading import parse_spec

    rate = summarize(rows)["all"][parse_spec(f"bare:{model}").label]["feasible_success_rate"]
    return float(rate or 0.0)


def sample_overrides(recipe: Recipe, trial: Any, n_actions: int = 2) -> dict[str, Any]:
    """One trial's values of RL Zoo's sampler for the recipe's algorithm
    (`rl_zoo3.hyperparams_opt`, with the arguments RL Zoo's ExperimentManager.objective
    hands it, no HER), as overrides of the recipe: its own policy kwargs with the sampled on
    top; a sampled action noise replaces the recipe's."""
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER

    sampled = HYPERPARAMS_SAMPLER[recipe.algo](
        trial, n_actions, recipe.n_envs, {"using_her_replay_buffer": False, "her_kwargs": {}})
    if "policy_kwargs" in sampled:
        sampled["policy_kwargs"] = {**recipe.kwargs.get("policy_kwargs", {}),
                                    **sampled["policy_kwargs"]}
    return sampled


def tune(name: str, trials: int, timesteps: int, dev_cases: int, out: str | os.PathLike,
         seed: int = 0) -> dict[str, Any]:
    """An optuna study (TPE, resumable: its journal ``out/tune-<name>.log``) over RL Zoo's
    sampler of the recipe's algorithm; each trial trains the recipe with the sampled values
    over its own for `timesteps` steps and scores success on the feasible cases of the
    development set (`dev_cases` per suite). Writes ``out/tune-<name>.json``."""
    import optuna

    recipe = load_recipe(name)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(out / f"tune-{name}.log")))
    study = optuna.create_study(study_name=f"zoo-{name}", storage=storage, direction="maximize",
                                sampler=optuna.samplers.TPESampler(seed=seed),
                                load_if_exists=True)

    def objective(trial: optuna.Trial) -> float:
        sampled = sample_overrides(recipe, trial)
        folder = out / f"tune-{name}" / f"trial{trial.number}"
        train_run(name, seed, timesteps, folder, overrides=sampled)
        return dev_score(folder / "model.zip", dev_cases)

    study.optimize(objective, n_trials=trials)
    best = {"recipe": name, "best_value": study.best_value,
            "best_params": study.best_trial.params,
            "trials": [{"number": t.number, "value": t.value, "params": t.params}
                       for t in study.trials],
            "timesteps": timesteps, "dev_cases": dev_cases, "seed": seed}
    _write_json(out / f"tune-{name}.json", best)
    return best
