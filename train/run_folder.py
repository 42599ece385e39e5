"""The run folder of `minebrake train`: one run per folder, cleared or resumed on request.

`prepare_run_folder` checks a folder before any training: empty or missing is fine; a used
one is refused unless asked to `overwrite` it (cleared first, and only if everything in it is
a run's) or to `resume` it (its latest saved state: a checkpoint, the interrupted or the final
model, each with its VecNormalize statistics and meta).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

from agents.loading import meta_path, stats_path

from .files import check_out_dir

#: what a training run writes in its folder (``--overwrite`` clears nothing else)
_RUN_ENTRY = re.compile(r"(best|final|interrupted)_model(\.zip|_vecnormalize\.pkl|_meta\.json)"
                        r"|checkpoints|tb|evaluations\.npz|\.evaluations-partial\.npz"
                        r"|\.tmp-.*|\.minebrake-probe-.*")
_EVAL_PARTIAL = ".evaluations-partial"  # EvalCallback's np.savez target, moved into place



def _read_meta(model: Path) -> dict[str, Any] | None:
    try:
        meta = json.loads(meta_path(model).read_text())
        int(meta["timesteps_done"])
        return meta
    except (OSError, ValueError, KeyError, TypeError):
        return None


def latest_state(out: str | os.PathLike) -> tuple[Path, dict[str, Any]] | None:
    """The saved state of the run in `out` with the most steps done (a checkpoint, the
    interrupted or the final model, each with its statistics and meta), or None."""
    out = Path(out)
    cands = [*sorted((out / "checkpoints").glob("model_*_steps.zip")),
             out / "interrupted_model.zip", out / "final_model.zip"]
    best: tuple[int, int, Path, dict[str, Any]] | None = None
    for order, p in enumerate(cands):
        meta = _read_meta(p) if p.is_file() and stats_path(p).is_file() else None
        if meta is not None:
            key = (int(meta["timesteps_done"]), order)  # ties: the later kind of file
            if best is None or key > best[:2]:
                best = (*key, p, meta)
    return None if best is None else (best[2], best[3])


def prepare_run_folder(out: str | os.PathLike, *, overwrite: bool = False,
                       resume: bool = False) -> tuple[Path, dict[str, Any]] | None:
    """Check `out` before any training: a usable folder that is empty or missing; with
    `overwrite`, cleared (only if all in it is a run's); with `resume`, the state to
    continue from (see `latest_state`), returned. ValueError, naming the flag, otherwise."""
    if overwrite and resume:
        raise ValueError("--overwrite and --resume exclude each other")
    out = check_out_dir(out)
    entries = sorted(e.name for e in out.iterdir()) if out.is_dir() else []
    if resume:
        state = latest_state(out)
        if state is None:
            raise ValueError(f"--resume: no saved model of a run in {out} to continue from")
        return state
    if not entries:
        return None
    if not overwrite:
        raise ValueError(f"--out {out} is not empty (a previous run?): add --resume to "
                         "continue that run or --overwrite to replace it")
    foreign = [e for e in entries if not _RUN_ENTRY.fullmatch(e)]
    if foreign:
        raise ValueError(f"--overwrite: {out} holds files that are not a training run's "
                         f"({', '.join(foreign[:3])}); not clearing it")
    for name in entries:
        p = out / name
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()
    return None


def resume_plan(out: str | os.PathLike, *, algo: str | None = None, scenario: Any = None,
                seed: int | None = None, n_envs: int | None = None,
                timesteps: int | None = None) -> dict[str, Any]:
    """How the run in `out` continues: its latest state (``path``, ``meta``), ``done`` and
    ``total`` steps and its settings (``algo``, ``scenario``, ``seed``, ``n_envs``). Given
    settings (not None) must match the run's; ValueError naming the flag otherwise."""
    path, run = prepare_run_folder(out, resume=True)
    for name, value in (("algo", algo), ("scenario", scenario), ("seed", seed), ("n_envs", n_envs)):
        if value is not None and value != run.get(name):
            raise ValueError(f"--resume: --{name.replace('_', '-')} {value!r} differs from the "
                             f"run in {out} ({run.get(name)!r})")
    done = int(run["timesteps_done"])
    total = int(timesteps if timesteps is not None else run.get("timesteps", done))
    if total <= done:
        raise ValueError(f"--resume: the run in {out} has done {done} of its {total} steps; "
                         "give a larger --timesteps to train it further")
    return {"path": path, "meta": run, "done": done, "total": total, "algo": run.get("algo"),
            "scenario": run.get("scenario"), "seed": run.get("seed"), "n_envs": run.get("n_envs")}
