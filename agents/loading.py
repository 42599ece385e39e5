"""`load_policy(spec, env=None)`: a saved SB3 model or a baseline by name, as a Policy.

Specs:

* ``fixed:<Nm>`` / ``fixed:<Nm>+magnet`` - constant torque per wheel, magnet off / on;
* ``best-fixed`` / ``best-fixed+magnet`` - the searched best constant torque per scenario;
* ``slip`` - the wheel-slide-protection controller;
* ``oracle`` - the true-adhesion bound;
* a path to a saved model (``.zip``, or a training output folder holding
  ``best_model.zip`` / ``final_model.zip``), with its VecNormalize statistics and the
  env settings it was trained with (sidecar files written by `train.training`).
"""

from __future__ import annotations

import json
import os
import pickle
import re
from pathlib import Path
from typing import Any

import numpy as np

from .base import Policy
from .baselines import (DEFAULT_MAX_TORQUE_NM, BestFixed, FixedTorque, Oracle, SlipController,
                        env_action_dim, env_setting)

BASELINE_SPECS = ("fixed:<Nm>[+magnet]", "best-fixed[+magnet]", "slip", "oracle")
_FIXED_RE = re.compile(r"^fixed:([0-9]+(?:\.[0-9]*)?)(\+magnet)?$")
ALGOS = ("ppo", "sac", "td3")


def stats_path(model_path: str | os.PathLike) -> Path:
    """Where the VecNormalize statistics of a saved model lie: ``<stem>_vecnormalize.pkl``."""
    p = Path(model_path)
    return p.with_name(p.name.removesuffix(".zip") + "_vecnormalize.pkl")


def meta_path(model_path: str | os.PathLike) -> Path:
    """The sidecar JSON (algorithm, env settings, command) of a saved model."""
    p = Path(model_path)
    return p.with_name(p.name.removesuffix(".zip") + "_meta.json")


class SB3Policy:
    """A loaded SB3 model behind its frozen VecNormalize statistics (observations only)."""

    privileged = False

    def __init__(self, model: Any, vecnorm: Any | None, meta: dict[str, Any], name: str) -> None:
        self.model, self.vecnorm, self.meta, self.name = model, vecnorm, meta, name
        if vecnorm is not None:
            vecnorm.training = False

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.meta.get("env_kwargs", {}))

    def reset(self) -> None:
        """Stateless (MLP policies)."""

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.vecnorm is None:
            return obs
        return np.asarray(self.vecnorm.normalize_obs(obs), dtype=np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if not np.all(np.isfinite(obs)):
            raise ValueError("observation contains NaN or inf")
        return self.model.predict(self.normalize(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)

    def __repr__(self) -> str:
        return f"<SB3Policy {self.name}>"


def _algo_class(name: str) -> Any:
    import stable_baselines3 as sb3

    name = name.lower()
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; known: {list(ALGOS)}")
    return {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}[name]


def resolve_model_path(spec: str | os.PathLike) -> Path | None:
    """The model file a path spec names, or None when it names none."""
    p = Path(spec)
    if p.is_dir():
        for cand in ("best_model.zip", "final_model.zip", "model.zip"):
            if (p / cand).is_file():
                return p / cand
        return None
    if p.is_file():
        return p
    if p.with_name(p.name + ".zip").is_file():
        return p.with_name(p.name + ".zip")
    return None


def load_model(path: str | os.PathLike, device: str = "cpu") -> SB3Policy:
    """A saved model with its VecNormalize stats and sidecar settings."""
    mp = resolve_model_path(path)
    if mp is None:
        raise ValueError(f"no saved model at {str(path)!r}")
    meta: dict[str, Any] = {}
    if meta_path(mp).is_file():
        meta = json.loads(meta_path(mp).read_text())
    algos = [meta["algo"]] if "algo" in meta else list(ALGOS)
    model, errors = None, []
    for algo in algos:
        try:
            model = _algo_class(algo).load(str(mp), device=device)
            meta.setdefault("algo", algo)
            break
        except Exception as exc:  # wrong class for this zip: try the next algorithm
            errors.append(f"{algo}: {exc}")
    if model is None:
        raise ValueError(f"cannot load {str(mp)!r} as {algos}: {'; '.join(errors)}")
    vecnorm = None
    sp = stats_path(mp)
    if not sp.is_file() and (mp.parent / "vecnormalize.pkl").is_file():
        sp = mp.parent / "vecnormalize.pkl"
    if sp.is_file():
        with open(sp, "rb") as fh:
            vecnorm = pickle.load(fh)
    return SB3Policy(model, vecnorm, meta, name=str(path))


def is_baseline(spec: str) -> bool:
    return spec in ("best-fixed", "best-fixed+magnet", "slip", "oracle") or bool(_FIXED_RE.match(spec))


def load_policy(spec: str | os.PathLike, env: Any = None) -> Policy:
    """A Policy for `spec` (a baseline name or a saved model path); `env` binds privileged
    baselines (best-fixed, oracle) to the env they read and sets the action layout."""
    if not isinstance(spec, (str, os.PathLike)):
        raise TypeError(f"policy spec must be a string or a path, got {spec!r}")
    s = os.fspath(spec).strip()
    max_t = float(env_setting(env, "max_torque_nm", DEFAULT_MAX_TORQUE_NM))
    m = _FIXED_RE.match(s)
    if m:
        return FixedTorque(float(m.group(1)), bool(m.group(2)), action_dim=env_action_dim(env),
                           max_torque_nm=max_t)
    if s in ("best-fixed", "best-fixed+magnet"):
        return BestFixed(s.endswith("+magnet"), env)
    if s == "slip":
        return SlipController(action_dim=env_action_dim(env), max_torque_nm=max_t)
    if s == "oracle":
        return Oracle(env)
    if resolve_model_path(s) is not None:
        return load_model(s)
    raise ValueError(f"unknown policy {s!r}: not a saved model path and not a baseline "
                     f"({', '.join(BASELINE_SPECS)})")
