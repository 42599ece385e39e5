"""Training throughput of each `minebrake zoo` recipe on one core, and the projected wall time
of the whole table. Prints figures; asserts nothing.

    python bench/zoo_throughput.py [--recipes ppo sac ...] [--seconds 20] [--eval-cases 2]

Each recipe (train/zoo/hyperparams, the settings' one torch and one numba thread) is built as
`minebrake zoo` builds it (`train.zoo.build_model`, seed 0) and warmed up first (the compiled
kernels loaded; PPO-like: one rollout and its update; SAC and TD3: past their
``learning_starts`` random steps, so that the timed part includes the gradient steps), then
trained on in chunks (one rollout, or 1000 steps) until ``--seconds`` have passed. Printed
per recipe: env steps per second by the wall clock and by the process's CPU time (the two
differ when other work shares the core), the projected training time of the settings'
budget (``budget_steps``, 1M) per seed, and the time to evaluate one model bare and under
the supervisor (`train.zoo.evaluate_run` on ``--eval-cases`` cases per suite, scaled to the
settings' cases, 20 + 100 per suite). The references (`train.zoo.evaluate_references`) are
timed the same way. The table: 3 seeds x every recipe (train and evaluate) plus the
references, one run after another on one core and spread over 2 workers (longest run first
onto the less loaded worker: the makespan of ``minebrake zoo --workers 2`` on 2 free cores).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from train import zoo as Z  # noqa: E402

SEEDS = 3


def _learn(model, venv, callbacks, steps: int) -> tuple[int, float, float]:
    """Train `steps` more env steps; (steps done, wall s, CPU s)."""
    n0, w0, c0 = model.num_timesteps, time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps, callback=callbacks or None, reset_num_timesteps=False,
                progress_bar=False)
    return model.num_timesteps - n0, time.perf_counter() - w0, time.process_time() - c0


def measure(name: str, seconds: float, eval_cases: int, cases: list[int],
            budget: int) -> dict[str, float]:
    recipe, model, venv, norm, callbacks = Z.build_model(name, 0)
    on_policy = "n_steps" in recipe.kwargs
    chunk = (int(recipe.kwargs["n_steps"]) * recipe.n_envs if on_policy else 1000)
    warm = chunk if on_policy else int(recipe.kwargs.get("learning_starts", 100)) + chunk
    try:
        _learn(model, venv, callbacks, warm)
        steps = wall = cpu = 0.0
        while wall < seconds:
            s, w, c = _learn(model, venv, callbacks, chunk)
            steps, wall, cpu = steps + s, wall + w, cpu + c
        with tempfile.TemporaryDirectory() as tmp:
            from train.saving import save_atomic

            save_atomic(model, norm, Path(tmp) / "model.zip",
                        {"name": Z.model_label(name, 0), "algo": recipe.algo,
                         "env_kwargs": recipe.env_kwargs,
                         "observation": recipe.env_kwargs.get("observation", "full"),
                         "controller": "direct", "supervised": False})
            t0 = time.perf_counter()
            Z.evaluate_run(Path(tmp), eval_cases)
            ev = (time.perf_counter() - t0) * sum(cases) / eval_cases
    finally:
        venv.close()
    rate, rate_cpu = steps / wall, steps / max(cpu, 1e-9)
    return {"steps": steps, "wall_s": wall, "rate": rate, "rate_cpu": rate_cpu,
            "train_s": budget / rate, "train_cpu_s": budget / rate_cpu, "eval_s": ev}


def makespan(tasks: list[float], workers: int) -> float:
    """Longest first onto the less loaded worker."""
    load = [0.0] * workers
    for t in sorted(tasks, reverse=True):
        load[load.index(min(load))] += t
    return max(load)


def _h(s: float) -> str:
    return f"{s / 3600:.2f} h" if s >= 3600 else f"{s / 60:.1f} min"


def main() -> None:
    settings = Z.load_settings()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--recipes", nargs="+", default=list(settings["recipes"]))
    ap.add_argument("--seconds", type=float, default=20.0, help="timed training per recipe")
    ap.add_argument("--eval-cases", type=int, default=2,
                    help="cases per suite the evaluation is timed on (scaled to the settings')")
    args = ap.parse_args()
    budget, cases = int(settings["budget_steps"]), [int(c) for c in settings["cases"]]
    print(f"budget {budget} steps per seed, {SEEDS} seeds, evaluation on {cases} cases per "
          f"suite; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'recipe':16s} {'steps/s':>8s} {'(CPU)':>8s} {'train/seed':>11s} {'(CPU)':>9s} "
          f"{'eval/seed':>10s}  timed")
    runs, runs_cpu = [], []
    for name in args.recipes:
        m = measure(name, args.seconds, args.eval_cases, cases, budget)
        print(f"{name:16s} {m['rate']:8.0f} {m['rate_cpu']:8.0f} {_h(m['train_s']):>11s} "
              f"{_h(m['train_cpu_s']):>9s} {_h(m['eval_s']):>10s}  {m['steps']:.0f} steps in "
              f"{m['wall_s']:.1f} s", flush=True)
        runs += [m["train_s"] + m["eval_s"]] * SEEDS
        runs_cpu += [m["train_cpu_s"] + m["eval_s"]] * SEEDS
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        Z.evaluate_references(Path(tmp), args.eval_cases, list(settings["references"]))
        refs = (time.perf_counter() - t0) / args.eval_cases
    ref_tasks = [refs * n for n in cases]
    print(f"{'references':16s} {'':8s} {'':8s} {'':11s} {'':9s} {_h(sum(ref_tasks)):>10s}")
    for label, r in (("wall-clock rates", runs), ("CPU-time rates", runs_cpu)):
        tasks = r + ref_tasks
        print(f"the table ({label}): {_h(sum(tasks))} on one core, {_h(makespan(tasks, 2))} "
              f"on 2 workers (longest run {_h(max(tasks))})")


if __name__ == "__main__":
    main()
