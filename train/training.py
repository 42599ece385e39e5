"""Training braking controllers with Stable-Baselines3 on MineTrainBraking-v2.

`train(algo, timesteps, scenario, seed, n_envs, out)`: the batched env (through the SB3
adapter of `envs.sb3_vec`, else a DummyVecEnv of single envs), VecNormalize (saved beside
the model), an EvalCallback on a fixed model-selection set (40 scenarios drawn once from
the randomized training distribution) keeping the best model, checkpoints, TensorBoard
logs and a progress bar.

A run folder holds one run: `train` refuses a folder that is not empty unless asked to
`overwrite` it (cleared first, and only if everything in it is a run's) or to `resume`
(the latest saved state: checkpoint, interrupted or final model, with its VecNormalize
statistics and step count). Ctrl-C saves ``interrupted_model.zip`` (with statistics and
meta) and raises `TrainingInterrupted`. Checkpoints are a whole number of rollouts apart,
at most `DEFAULT_CHECKPOINTS` per run unless asked for more.
Hyperparameters come from ``train/config/<algo>.yaml`` (RL Zoo layout). Every model, its
normalization statistics and its sidecar JSON are written atomically (`train.saving`); the
VecEnvs come from `train.vec_envs`.

Output folder layout::

    out/best_model.zip  best_model_vecnormalize.pkl  best_model_meta.json
    out/final_model.zip final_model_vecnormalize.pkl final_model_meta.json
    out/interrupted_model.zip ... (after Ctrl-C)
    out/checkpoints/    out/tb/    out/evaluations.npz

Each ``*_meta.json`` records the run's id, algorithm, env settings, scenario, seed, target
and done steps, the command that started it and, after a resume, ``resumed`` (where from,
at which step, by which command).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import shlex
import signal
import sys
import threading
import time
import uuid
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from agents.loading import ALGOS, stats_path
from envs.registration import ENV_ID

from .evaluation import make_env
from .provenance import machine
from .run_folder import latest_state, prepare_run_folder, resume_plan  # noqa: F401  (re-exported)
from .saving import callbacks, save_atomic
from .vec_envs import (ScenarioCycle, eval_configs, make_eval_vec,  # noqa: F401  (re-exported)
                       make_vec)

CONFIG_DIR = Path(__file__).with_name("config")
#: keys of the yaml that are not algorithm constructor arguments
_NON_ALGO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs", "eval_freq",
                  "n_eval_envs", "checkpoint_freq", "torch_threads", "numba_threads",
                  "sensor_randomization", "oracle_baseline", "peak_shaping",
                  "peak_shaping_above", "supervised")
#: checkpoints per run unless asked for another number
DEFAULT_CHECKPOINTS = 10


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training, raised once the model of the steps done is saved at `path`."""

    def __init__(self, path: Path, timesteps_done: int) -> None:
        super().__init__(f"saved the model of the {timesteps_done} steps done: {path} "
                         f"(continue with: minebrake train --resume --out {path.parent})")
        self.path, self.timesteps_done = path, timesteps_done


def load_hyperparams(algo: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The hyperparameters of `algo` for MineTrainBraking-v2 from an RL Zoo style yaml."""
    algo = algo.lower()
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {list(ALGOS)}")
    p = Path(path) if path is not None else CONFIG_DIR / f"{algo}.yaml"
    data = yaml.safe_load(p.read_text())
    if not isinstance(data, dict) or ENV_ID not in data:
        raise ValueError(f"{p}: expected a mapping with the key {ENV_ID!r}")
    hp = dict(data[ENV_ID])
    for key in ("policy_kwargs", "normalize", "env_kwargs", "sensor_randomization"):
        if isinstance(hp.get(key), str):  # RL Zoo writes these as "dict(...)" strings
            hp[key] = eval(hp[key], {"__builtins__": {}}, {"dict": dict, "True": True,  # noqa: S307
                                                            "False": False})
    for key in ("learning_rate", "clip_range"):
        if isinstance(hp.get(key), str) and hp[key].startswith("lin_"):  # RL Zoo: linear decay
            hp[key] = linear_schedule(float(hp[key][4:]))
    return hp


def linear_schedule(initial: float):
    """RL Zoo's ``lin_<value>``: decays linearly from `initial` to 0 over training."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


def rollout_steps(model: Any) -> int:
    """Env steps of one rollout of an SB3 `model`: n_steps x n_envs (PPO), train_freq steps
    x n_envs (SAC / TD3; 1 x n_envs when train_freq counts episodes)."""
    if hasattr(model, "n_steps"):
        per = int(model.n_steps)
    else:
        tf = model.train_freq
        per = int(tf.frequency) if str(tf.unit.value).startswith("step") else 1
    return max(1, per) * int(model.n_envs)


def checkpoint_period(timesteps: int, rollout: int, checkpoints: int = DEFAULT_CHECKPOINTS) -> int:
    """Env steps between checkpoints: a whole number of rollouts (at least one), so that
    a run of `timesteps` writes at most `checkpoints` of them."""
    share = -(-int(timesteps) // max(1, int(checkpoints)))  # ceil
    return rollout * max(1, -(-share // rollout))


def _command() -> str:
    return " ".join(shlex.quote(a) for a in sys.argv)


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


# ---------------------------------------------------------------------------
# the training run
# ---------------------------------------------------------------------------
@contextlib.contextmanager
def _sigint_handled_by(handler: Any):
    """SIGINT goes to `handler` inside the block, then to the handler before it. Only the
    main thread can set one; elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


def _compile_kernels(scenario: Any, env_kwargs: Mapping[str, Any], controller: str,
                     signals: Any = None) -> None:
    """Compile the env's numba kernels (or load them from numba's cache) before learning
    starts, with Ctrl-C deferred to the end. A SIGINT that lands inside LLVM's compile
    callbacks kills the process (a segfault, rc -11) instead of raising KeyboardInterrupt;
    on a fresh checkout the first steps compile for a minute. Throwaway envs (the batched
    kernel of the training env, the single train of the evaluation env) take one step;
    they draw nothing the run uses; the training signals' kernels (the peak search, the
    oracle's run) compile with them."""
    pending: list[int] = []
    with _sigint_handled_by(lambda signum, frame: pending.append(signum)):
        shaping = None if signals is None else replace(signals, oracle_baseline=False)
        venv = make_vec(2, scenario, 0, env_kwargs, controller, None, shaping)
        venv.reset()
        venv.step(np.zeros((2, *venv.action_space.shape), dtype=np.float32))
        venv.close()
        if signals is not None and signals.oracle_baseline:
            from agents.baselines import run_oracle_kernel
            from envs.scenarios import make_scenario

            run_oracle_kernel(make_scenario(scenario if scenario is not None else "slope-10"))
        env = make_env(scenario, **dict(env_kwargs))
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
        env.close()
    if pending:
        raise KeyboardInterrupt


def _save_interrupted(model: Any, vecnorm: Any, out: Path,
                      meta: Mapping[str, Any]) -> TrainingInterrupted:
    """Save the model of the steps done as interrupted_model.zip (a second Ctrl-C is
    ignored meanwhile) and return the exception to raise."""
    with _sigint_handled_by(signal.SIG_IGN):
        done = int(model.num_timesteps)
        path = save_atomic(model, vecnorm, out / "interrupted_model.zip",
                           {**meta, "timesteps_done": done, "interrupted": True})
    return TrainingInterrupted(path, done)


def training_signals(hp: Mapping[str, Any]) -> Any:
    """The yaml's privileged training signals of the slip-setpoint controller, checked: an
    `agents.learned.TrainingSignals` (`oracle_baseline`, `peak_shaping`,
    `peak_shaping_above`; those the yaml does not name are off)."""
    from agents.learned import TrainingSignals

    return TrainingSignals.from_mapping(hp)


def _new_meta(algo: str, hp: Mapping[str, Any], controller: str, scenario: Any, seed: int,
              n_envs: int | None, timesteps: int | None) -> dict[str, Any]:
    """The meta of a new run: its id, settings (the learned controller's env settings on top
    of the yaml's), seed, target steps and the command that started it."""
    env_kwargs = dict(hp.get("env_kwargs") or {})
    extra: dict[str, Any] = {}
    if controller != "direct":
        from agents.learned import ENV_KWARGS, controller_meta

        env_kwargs = {**env_kwargs, **ENV_KWARGS}
        extra = {**controller_meta(), **_recorded_settings(hp)}
    total = int(timesteps if timesteps is not None else float(hp.get("n_timesteps", 200_000)))
    return {"run_id": uuid.uuid4().hex, "algo": algo, "env_id": ENV_ID, "env_kwargs": env_kwargs,
            "observation": env_kwargs.get("observation", "full"), "controller": controller,
            **extra, "scenario": scenario, "seed": seed,
            "n_envs": int(n_envs or hp.get("n_envs", 8)),
            "timesteps": total, "command": _command(), "created": _now(), "machine": machine()}


#: what a run's meta records of how it was trained that a resumed run keeps (the yaml may
#: have changed since): the training signals and the sensor randomization
RUN_SETTINGS = ("oracle_baseline", "peak_shaping", "peak_shaping_above", "supervised",
                "sensor_randomization")


def _recorded_settings(hp: Mapping[str, Any]) -> dict[str, Any]:
    """The RUN_SETTINGS a slip-setpoint run's meta records, from its hyperparameters."""
    return {"sensor_randomization": hp.get("sensor_randomization"),
            **training_signals(hp).as_dict()}


def _with_run_settings(hp: Mapping[str, Any], run_meta: Mapping[str, Any],
                       hyperparams: Mapping[str, Any] | None) -> dict[str, Any]:
    """`hp` with the run's own RUN_SETTINGS, so that a resumed run trains on as its meta
    says it was trained (the yaml's, where an older meta lacks one); an override of
    `hyperparams` that differs from the run's is refused."""
    run = {k: run_meta[k] for k in RUN_SETTINGS if k in run_meta}
    for k, v in (hyperparams or {}).items():
        if k in run and json.loads(json.dumps(v, default=str)) != run[k]:
            raise ValueError(f"{k}: the run was trained with {run[k]!r} and a resumed run "
                             f"keeps it, got {v!r}")
    return {**hp, **run}


def _resumed_meta(plan: Mapping[str, Any], out: Path) -> dict[str, Any]:
    """The meta of a resumed run: the run's, its new target, and where it resumed from."""
    meta = {k: v for k, v in plan["meta"].items()
            if k not in ("timesteps_done", "best_mean_reward", "interrupted")}
    meta.setdefault("env_kwargs", {})
    meta["n_envs"], meta["timesteps"] = int(plan["n_envs"]), int(plan["total"])
    meta["resumed"] = [*plan["meta"].get("resumed", []), {
        "from": str(plan["path"].relative_to(out)), "timesteps_done": plan["done"],
        "command": _command(), "at": _now(), "machine": machine()}]
    return meta


def train(algo: str | None = "ppo", timesteps: int | None = None, scenario: Any = None,
          seed: int | None = 0, n_envs: int | None = None, out: str | os.PathLike = "runs/ppo", *,
          hyperparams: Mapping[str, Any] | None = None, eval_freq: int | None = None,
          progress_bar: bool = True, verbose: int = 0, device: str = "cpu",
          overwrite: bool = False, resume: bool = False,
          checkpoints: int | None = None, controller: str | None = None) -> Path:
    """Train `algo` into the run folder `out` and return the path of the best model (or the
    final one if no evaluation ran). `hyperparams` override the yaml's entries.

    `timesteps` is the run's total; on `resume` it defaults to the run's target, and
    `algo`, `scenario`, `seed` and `n_envs` must match the run's (None: the run's).
    `checkpoints`: how many at most (0: none; default `DEFAULT_CHECKPOINTS`, or the yaml's
    checkpoint_freq). `controller`: ``direct`` (the policy commands torque and magnet)
    or ``slip-setpoint`` (it sets the slip controller's targets, `agents.learned`; its
    hyperparameters come from ``train/config/<algo>_setpoint.yaml``); default: the run's
    on resume, else direct. Raises `TrainingInterrupted` on Ctrl-C, after saving."""
    if timesteps is not None and (isinstance(timesteps, bool)
                                  or not isinstance(timesteps, (int, np.integer)) or timesteps < 1):
        raise ValueError(f"timesteps must be a positive int, got {timesteps!r}")
    if n_envs is not None and (isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer))
                               or n_envs < 1):
        raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
        raise TypeError(f"seed must be an int, got {seed!r}")
    if checkpoints is not None and (isinstance(checkpoints, bool) or checkpoints < 0):
        raise ValueError(f"checkpoints must be >= 0, got {checkpoints!r}")
    if overwrite and resume:
        raise ValueError("--overwrite and --resume exclude each other")
    out = Path(out)
    plan = None
    if resume:  # the run's settings; given ones must match
        plan = resume_plan(out, algo=algo and algo.lower(), scenario=scenario, seed=seed,
                           n_envs=n_envs, timesteps=timesteps)
        algo, scenario, seed, n_envs = plan["algo"], plan["scenario"], plan["seed"], plan["n_envs"]
    algo = (algo or "ppo").lower()
    seed = int(seed or 0)
    if plan is not None:
        controller = plan["meta"].get("controller", "direct")
    controller = controller or "direct"
    setpoint_yaml = CONFIG_DIR / f"{algo}_setpoint.yaml"
    hp = load_hyperparams(algo, setpoint_yaml if controller != "direct" else None)
    hp.update(dict(hyperparams or {}))
    if plan is not None:
        hp = _with_run_settings(hp, plan["meta"], hyperparams)
    signals = training_signals(hp)  # checked before the run folder is touched
    if plan is None:
        prepare_run_folder(out, overwrite=overwrite)  # refuses a used folder, or clears it
        state, done = None, 0
        meta = _new_meta(algo, hp, controller, scenario, seed, n_envs, timesteps)
    else:
        state, done = (plan["path"], plan["meta"]), plan["done"]
        meta = _resumed_meta(plan, out)
        if controller != "direct":  # an older meta may lack one: it records what is used
            meta.update(_recorded_settings(hp))
    n_envs, total, env_kwargs = int(meta["n_envs"]), int(meta["timesteps"]), meta["env_kwargs"]

    import torch
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.loading import _algo_class

    torch.set_num_threads(int(hp.get("torch_threads", 1)))
    if hp.get("numba_threads"):  # the batched kernel's threads (1: no barrier waits on a busy machine)
        import numba

        numba.set_num_threads(min(int(hp["numba_threads"]), numba.config.NUMBA_NUM_THREADS))
    _compile_kernels(scenario, env_kwargs, controller, signals)
    set_random_seed(seed + done)  # a resumed run does not replay its first episodes

    venv = make_vec(n_envs, scenario, seed + done, env_kwargs, controller,
                    hp.get("sensor_randomization"), signals)
    norm = hp.get("normalize", True)
    norm_kw = dict(norm) if isinstance(norm, Mapping) else {"norm_obs": bool(norm),
                                                              "norm_reward": bool(norm)}
    gamma = float(hp.get("gamma", 0.99))
    if state is None:
        venv = VecNormalize(venv, gamma=gamma, **norm_kw)
    else:
        with open(stats_path(state[0]), "rb") as fh:
            stats = pickle.load(fh)
        stats.set_venv(venv)
        stats.training = True
        venv = stats

    eval_env, n_eval = None, 0
    ef = int(eval_freq if eval_freq is not None else hp.get("eval_freq", 50_000))
    if ef > 0:
        ev, n_eval = make_eval_vec(env_kwargs, scenario, controller)
        eval_env = VecNormalize(ev, training=False, norm_reward=False, gamma=gamma,
                                norm_obs=norm_kw.get("norm_obs", True))
    if state is None:
        kwargs = {k: v for k, v in hp.items() if k not in _NON_ALGO_KEYS}
        if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
            kwargs["train_freq"] = tuple(kwargs["train_freq"])
        if algo in ("td3", "sac") and "action_noise_std" in kwargs:
            from stable_baselines3.common.noise import NormalActionNoise

            std = float(kwargs.pop("action_noise_std"))
            dim = venv.action_space.shape[0]
            kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), std * np.ones(dim))
        model = _algo_class(algo)(hp.get("policy", "MlpPolicy"), venv, seed=int(seed),
                                  tensorboard_log=str(out / "tb"), verbose=verbose,
                                  device=device, **kwargs)
    else:  # the saved model carries its hyperparameters and step count
        model = _algo_class(algo).load(str(state[0]), env=venv, device=device,
                                       tensorboard_log=str(out / "tb"), verbose=verbose)
    rollout = rollout_steps(model)
    if checkpoints is None and hp.get("checkpoint_freq"):
        period = checkpoint_period(int(hp["checkpoint_freq"]), rollout, 1)
    else:
        n_ckpt = DEFAULT_CHECKPOINTS if checkpoints is None else int(checkpoints)
        period = checkpoint_period(total, rollout, n_ckpt) if n_ckpt > 0 else 0
    cbs = callbacks(out, venv, meta, eval_env, n_eval, ef, period, n_envs, verbose,
                     resumed_at=None if state is None else done)
    try:
        model.learn(total_timesteps=total - done, callback=cbs, progress_bar=progress_bar,
                    tb_log_name=algo, reset_num_timesteps=state is None)
        final = save_atomic(model, venv, out / "final_model.zip",
                            {**meta, "timesteps_done": int(model.num_timesteps)})
    except KeyboardInterrupt:
        raise _save_interrupted(model, venv, out, meta) from None
    finally:
        venv.close()
        if eval_env is not None:
            eval_env.close()
    best = out / "best_model.zip"
    return best if best.is_file() else final
