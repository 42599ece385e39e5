"""Training braking controllers with Stable-Baselines3 on MineTrainBraking-v0.

`train(algo, timesteps, scenario, seed, n_envs, out)`: the batched env (through the SB3
adapter of `envs.sb3_vec`, else a DummyVecEnv of single envs), VecNormalize (saved beside
the model), an EvalCallback on a fixed model-selection set (40 scenarios drawn once from
the randomized training distribution) keeping the best model, checkpoints, TensorBoard
logs and a progress bar.
Hyperparameters come from ``train/config/<algo>.yaml`` (RL Zoo layout). Every model, its
normalization statistics and its sidecar JSON are written atomically.

Output folder layout::

    out/best_model.zip  best_model_vecnormalize.pkl  best_model_meta.json
    out/final_model.zip final_model_vecnormalize.pkl final_model_meta.json
    out/checkpoints/    out/tb/    out/evaluations.npz
"""

from __future__ import annotations

import json
import os
import pickle
import shlex
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from agents.loading import ALGOS, meta_path, stats_path
from envs.registration import ENV_ID

from .evaluation import make_env
from .files import default_mode

CONFIG_DIR = Path(__file__).with_name("config")
#: keys of the yaml that are not algorithm constructor arguments
_NON_ALGO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs", "eval_freq",
                  "n_eval_envs", "checkpoint_freq", "torch_threads", "numba_threads")


def load_hyperparams(algo: str, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """The hyperparameters of `algo` for MineTrainBraking-v0 from an RL Zoo style yaml."""
    algo = algo.lower()
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; known: {list(ALGOS)}")
    p = Path(path) if path is not None else CONFIG_DIR / f"{algo}.yaml"
    data = yaml.safe_load(p.read_text())
    if not isinstance(data, dict) or ENV_ID not in data:
        raise ValueError(f"{p}: expected a mapping with the key {ENV_ID!r}")
    hp = dict(data[ENV_ID])
    for key in ("policy_kwargs", "normalize", "env_kwargs"):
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


# ---------------------------------------------------------------------------
# vector envs
# ---------------------------------------------------------------------------
def make_vec(n_envs: int, scenario: Any, seed: int, env_kwargs: Mapping[str, Any]) -> Any:
    """An SB3 VecEnv of `n_envs` trains: the native batched env through its SB3 adapter
    when `envs.sb3_vec` provides one, else a DummyVecEnv of single envs."""
    try:
        from envs.sb3_vec import MineTrainBrakingSB3VecEnv
    except ImportError:  # the adapter is optional: fall back to single envs
        MineTrainBrakingSB3VecEnv = None
    if MineTrainBrakingSB3VecEnv is not None:
        venv = MineTrainBrakingSB3VecEnv(num_envs=n_envs, scenario=scenario, **dict(env_kwargs))
    else:
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import DummyVecEnv

        def thunk(i: int):
            return lambda: Monitor(make_env(scenario, **dict(env_kwargs)))

        venv = DummyVecEnv([thunk(i) for i in range(n_envs)])
    venv.seed(seed)
    from stable_baselines3.common.vec_env import VecMonitor

    if not _has_monitor(venv):
        venv = VecMonitor(venv)
    return venv


def _has_monitor(venv: Any) -> bool:
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    v = venv
    while v is not None:
        if isinstance(v, VecMonitor):
            return True
        if isinstance(v, DummyVecEnv):
            return isinstance(v.envs[0], Monitor)
        v = getattr(v, "venv", None)
    return False


def eval_configs(scenario: Any = None, n_sets: int = 4, per_set: int = 10,
                 seed: int = 2024) -> list[list[dict[str, Any]]]:
    """The fixed model-selection set: `n_sets` x `per_set` scenarios drawn once (seeded)
    from the env's randomized training distribution, so the best model is chosen on
    scenarios other than the `slopes` comparison set; or, when training on one scenario,
    that scenario."""
    from envs.mine_train_env import DEFAULT_RANDOMIZATION, sample_config
    from envs.scenarios import make_scenario

    if scenario is not None:
        return [[make_scenario(scenario).config()]]
    rng = np.random.default_rng(seed)
    return [[make_scenario(sample_config(rng, DEFAULT_RANDOMIZATION)).config()
             for _ in range(per_set)] for _ in range(n_sets)]


class ScenarioCycle:
    """Gymnasium wrapper factory: each reset takes the next scenario of a fixed list, so an
    evaluation of len(list) episodes covers every scenario once whatever the start offset."""

    @staticmethod
    def wrap(env: Any, configs: list[dict[str, Any]]) -> Any:
        import gymnasium as gym

        class _Cycle(gym.Wrapper):
            def __init__(self, e: Any) -> None:
                super().__init__(e)
                self._k = 0

            def reset(self, *, seed: int | None = None, options: dict | None = None):
                cfg = configs[self._k % len(configs)]
                self._k += 1
                return self.env.reset(seed=seed, options={**(options or {}), "scenario": cfg})

        return _Cycle(env)


def make_eval_vec(env_kwargs: Mapping[str, Any], scenario: Any = None) -> tuple[Any, int]:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    sets = eval_configs(scenario)

    def thunk(cfgs: list[dict[str, Any]]):
        return lambda: ScenarioCycle.wrap(make_env(None, **dict(env_kwargs)), cfgs)

    venv = VecMonitor(DummyVecEnv([thunk(c) for c in sets]))  # wrapped like the training env
    venv.seed(12345)
    return venv, sum(len(c) for c in sets)


# ---------------------------------------------------------------------------
# atomic saving
# ---------------------------------------------------------------------------
def _tmp_in(dirpath: Path, suffix: str) -> str:
    fd, tmp = tempfile.mkstemp(dir=dirpath, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    os.chmod(tmp, default_mode())  # mkstemp makes 0600 files
    return tmp


def save_atomic(model: Any, vecnorm: Any | None, path: str | os.PathLike,
                meta: Mapping[str, Any]) -> Path:
    """model (.zip), its VecNormalize stats and its meta JSON, each via temp file + os.replace."""
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_name(path.name + ".zip")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_in(path.parent, ".zip")
    try:
        model.save(tmp)
        if vecnorm is not None:
            tmp_s = _tmp_in(path.parent, ".pkl")
            with open(tmp_s, "wb") as fh:
                pickle.dump(vecnorm, fh)
            os.replace(tmp_s, stats_path(path))
        tmp_m = _tmp_in(path.parent, ".json")
        Path(tmp_m).write_text(json.dumps(dict(meta), indent=1, default=str))
        os.replace(tmp_m, meta_path(path))
        os.replace(tmp, path)
    finally:
        for t in Path(path.parent).glob(".tmp-*"):
            t.unlink(missing_ok=True)
    return path


def _callbacks(out: Path, vecnorm: Any, meta: dict[str, Any], eval_env: Any, n_eval: int,
               eval_freq: int, checkpoint_freq: int, n_envs: int, verbose: int) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    class SaveBest(BaseCallback):
        """On a new best mean reward: save the model + VecNormalize stats atomically."""

        def _on_step(self) -> bool:
            save_atomic(self.model, vecnorm, out / "best_model.zip",
                        {**meta, "timesteps_done": int(self.model.num_timesteps),
                         "best_mean_reward": float(self.parent.best_mean_reward)})
            return True

    class AtomicCheckpoint(CheckpointCallback):
        """CheckpointCallback that writes model + stats atomically."""

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                save_atomic(self.model, vecnorm,
                            Path(self.save_path) / f"{self.name_prefix}_{self.num_timesteps}_steps.zip",
                            {**meta, "timesteps_done": int(self.num_timesteps)})
            return True

    cbs = [AtomicCheckpoint(save_freq=max(1, checkpoint_freq // n_envs),
                            save_path=str(out / "checkpoints"), name_prefix="model")]
    if eval_freq > 0:
        cbs.append(EvalCallback(eval_env, callback_on_new_best=SaveBest(), n_eval_episodes=n_eval,
                                eval_freq=max(1, eval_freq // n_envs), log_path=str(out),
                                best_model_save_path=None, deterministic=True,
                                verbose=verbose))
    return cbs


# ---------------------------------------------------------------------------
# the training run
# ---------------------------------------------------------------------------
def train(algo: str = "ppo", timesteps: int | None = None, scenario: Any = None, seed: int = 0,
          n_envs: int | None = None, out: str | os.PathLike = "runs/ppo", *,
          hyperparams: Mapping[str, Any] | None = None, eval_freq: int | None = None,
          progress_bar: bool = True, verbose: int = 0, device: str = "cpu") -> Path:
    """Train `algo` and return the path of the best model (or the final one if no
    evaluation ran). `hyperparams` override the yaml's entries."""
    import torch
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.loading import _algo_class

    algo = algo.lower()
    hp = load_hyperparams(algo)
    hp.update(dict(hyperparams or {}))
    if timesteps is None:
        timesteps = int(float(hp.get("n_timesteps", 200_000)))
    if isinstance(timesteps, bool) or not isinstance(timesteps, (int, np.integer)) or timesteps < 1:
        raise ValueError(f"timesteps must be a positive int, got {timesteps!r}")
    n_envs = int(n_envs or hp.get("n_envs", 8))
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {seed!r}")
    env_kwargs = dict(hp.get("env_kwargs") or {})
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(int(hp.get("torch_threads", 1)))
    if hp.get("numba_threads"):  # the batched kernel's threads (1: no barrier waits on a busy machine)
        import numba

        numba.set_num_threads(min(int(hp["numba_threads"]), numba.config.NUMBA_NUM_THREADS))
    set_random_seed(int(seed))

    venv = make_vec(n_envs, scenario, int(seed), env_kwargs)
    norm = hp.get("normalize", True)
    norm_kw = dict(norm) if isinstance(norm, Mapping) else {"norm_obs": bool(norm),
                                                              "norm_reward": bool(norm)}
    gamma = float(hp.get("gamma", 0.99))
    venv = VecNormalize(venv, gamma=gamma, **norm_kw)

    eval_env, n_eval = None, 0
    ef = int(eval_freq if eval_freq is not None else hp.get("eval_freq", 50_000))
    if ef > 0:
        ev, n_eval = make_eval_vec(env_kwargs, scenario)
        eval_env = VecNormalize(ev, training=False, norm_reward=False, gamma=gamma,
                                norm_obs=norm_kw.get("norm_obs", True))
    kwargs = {k: v for k, v in hp.items() if k not in _NON_ALGO_KEYS}
    if "train_freq" in kwargs and isinstance(kwargs["train_freq"], list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if algo in ("td3", "sac") and "action_noise_std" in kwargs:
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(kwargs.pop("action_noise_std"))
        dim = venv.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), std * np.ones(dim))
    model = _algo_class(algo)(hp.get("policy", "MlpPolicy"), venv, seed=int(seed),
                              tensorboard_log=str(out / "tb"), verbose=verbose, device=device,
                              **kwargs)
    meta = {"algo": algo, "env_id": ENV_ID, "env_kwargs": env_kwargs, "scenario": scenario,
            "seed": int(seed), "n_envs": n_envs, "timesteps": int(timesteps),
            "command": " ".join(shlex.quote(a) for a in sys.argv),
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    cbs = _callbacks(out, venv, meta, eval_env, n_eval, ef,
                     int(hp.get("checkpoint_freq", max(timesteps // 4, 1))), n_envs, verbose)
    model.learn(total_timesteps=int(timesteps), callback=cbs, progress_bar=progress_bar,
                tb_log_name=algo)
    final = save_atomic(model, venv, out / "final_model.zip",
                        {**meta, "timesteps_done": int(model.num_timesteps)})
    venv.close()
    if eval_env is not None:
        eval_env.close()
    best = out / "best_model.zip"
    return best if best.is_file() else final
