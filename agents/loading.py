"""Policy specs: one grammar (:func:`parse_spec`) and `load_policy(spec, env=None)`.

Specs, for ``evaluate``, ``benchmark``, ``compare``, ``mass`` and ``render`` alike:

* ``fixed:<Nm>`` / ``fixed:<Nm>+magnet`` - constant torque per wheel, magnet off / on,
  0 <= Nm <= ``envs.rules.MAX_TORQUE_NM``;
* ``best-fixed`` / ``best-fixed+magnet`` - the searched best constant torque per scenario;
* ``+load`` instead of ``+magnet`` (``mass`` only) - the device lowered with its pole-shoe
  braking off: only its extra wheel load acts (what the paper's methodology counts);
* ``slip`` - the wheel-slide-protection controller, under the safety supervisor
  (`agents.supervisor`); ``slip-bare`` - the same controller alone;
* ``oracle`` - the true-adhesion bound;
* ``fallback`` - the supervisor's fallback braking alone, from the first step
  (`agents.fallback`: a slide release on the wheel speeds, without the ground speed);
* ``default`` - the shipped learned controller (``train/models/learned_seed0.zip``, on the
  `sensors` observation; `agents.learned`), under the supervisor; ``default-bare`` alone;
* a path to a saved model (``.zip``, or a training output folder holding
  ``best_model.zip`` / ``final_model.zip``), with its VecNormalize statistics and the
  env settings it was trained with (sidecar files written by `train.training`); a model of
  the `sensors` observation runs under the supervisor;
* ``package.module:attr`` - a controller of the user's own: a class or factory that returns
  an object with the baselines' protocol (`agents.custom`, docs/controllers.md);
* ``bare:<spec>`` / ``supervised:<spec>`` - any of these without / with the supervisor
  (it wraps controllers of the `sensors` observation only; a user's own controller runs
  bare unless asked).

Each parsed spec says what its controller observes (``observation``: ``none``, ``scenario``,
``simulator``, ``sensors`` or ``full``) and whether that is privileged (``privileged``:
information no locomotive measures), for the reports and the leaderboard.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from envs.rules import MAX_TORQUE_NM

from . import custom
from .base import Policy, env_action_dim, env_setting
from .baselines import BestFixed, FixedTorque, Oracle
from .slip import SlipController

BASELINE_SPECS = ("fixed:<Nm>[+magnet|+load]", "best-fixed[+magnet|+load]", "slip", "slip-bare",
                  "oracle", "fallback", "default", "default-bare", "bare:<spec>",
                  "supervised:<spec>")
#: the prefixes that take a controller out of / put it under the safety supervisor
BARE, SUPERVISED = "bare:", "supervised:"
#: what each baseline observes, and whether that is privileged (models: their meta)
BASELINE_OBSERVATION = {"fixed": ("none", False), "best-fixed": ("scenario", True),
                        "slip": ("sensors", False), "oracle": ("simulator", True),
                        "fallback": ("sensors", False)}
#: the grammar of the fixed-torque specs (the torque is checked by parse_spec)
FIXED_RE = re.compile(r"^fixed:(?P<nm>[^+]*)(?P<suffix>\+magnet|\+load)?$")
BEST_RE = re.compile(r"^best-fixed(?P<suffix>\+magnet|\+load)?$")
ALGOS = ("ppo", "sac", "td3")
#: loadable besides ALGOS: sb3-contrib's RecurrentPPO (RL Zoo's name; its LSTM state is
#: carried by the episode runners)
RECURRENT_ALGOS = ("ppo_lstm",)
#: the model that ships with the package (``--policy default``)
SHIPPED_MODELS = Path(__file__).resolve().parent.parent / "train" / "models"
DEFAULT_MODEL = SHIPPED_MODELS / "learned_seed0.zip"


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec. kind: ``fixed``, ``best-fixed``, ``slip``, ``oracle``, ``model``
    or ``custom`` (``package.module:attr``)."""

    kind: str
    torque_nm: float | None = None  # fixed
    magnet: bool = False  # fixed, best-fixed: the device is lowered
    pole_friction: bool = True  # False: the ``+load`` variant
    path: str | None = None  # model: the model file
    label: str = ""  # the name results are reported under
    #: under the safety supervisor (None: the kind's default, see :func:`supervised_by_default`)
    supervised: bool | None = None
    spec: str = ""  # the spec as given (stripped)
    target: str | None = None  # custom: ``package.module:attr``
    observation: str = ""  # what it reads: none, scenario, simulator, sensors or full
    privileged: bool = False  # it reads what no locomotive measures
    root: str | None = None  # custom: the folder its module was imported from

    @property
    def fixed_program(self) -> bool:
        """A fixed-torque variant (its device follows ``+magnet`` / ``+load``)."""
        return self.kind in ("fixed", "best-fixed")


def _suffix(magnet: bool, pole_friction: bool) -> str:
    return ("+magnet" if pole_friction else "+load") if magnet else ""


def _fixed_torque(spec: str, text: str, max_torque_nm: float) -> float:
    try:
        t = float(text)
    except ValueError:
        raise ValueError(f"bad policy spec {spec!r}: use fixed:<Nm>[+magnet|+load] with a torque "
                         f"in N m") from None
    if not (math.isfinite(t) and 0.0 <= t <= max_torque_nm):
        raise ValueError(f"bad policy spec {spec!r}: the fixed torque must be in "
                         f"[0, {max_torque_nm:g}] N m, got {text}")
    return t


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """A saved model's sidecar meta, or {} where it is missing or unreadable (the specs that
    only label or classify a model; :func:`load_model` reads it strictly)."""
    try:
        return json.loads(meta_path(path).read_text()) if meta_path(path).is_file() else {}
    except (OSError, ValueError):
        return {}


def model_label(path: str | os.PathLike, spec: str) -> str:
    """A model's report name: its meta ``name``, else ``ppo`` (its algorithm) for a shipped
    model, else the spec as given."""
    meta = read_meta(path)
    if meta.get("name"):
        return str(meta["name"])
    if Path(path).resolve().parent == SHIPPED_MODELS and meta.get("algo"):
        return str(meta["algo"])
    return spec


def model_observation(path: str | os.PathLike) -> str:
    """The observation mode a saved model was trained on (its meta; none recorded: full)."""
    meta = read_meta(path)
    return str(meta.get("observation", meta.get("env_kwargs", {}).get("observation", "full")))


def parse_spec(spec: str | os.PathLike, max_torque_nm: float = MAX_TORQUE_NM) -> PolicySpec:
    """Parse a policy spec (see the module doc); ValueError naming the spec if it is neither
    a baseline, a saved model nor a custom controller that builds. Model files are only
    located, not loaded; a custom spec's module is imported and its controller built once
    per process (`agents.custom.inspect`)."""
    if not isinstance(spec, (str, os.PathLike)):
        raise TypeError(f"policy spec must be a string or a path, got {spec!r}")
    s = os.fspath(spec).strip()
    for prefix, on in ((BARE, False), (SUPERVISED, True)):
        if s.startswith(prefix):
            inner = _parse_plain(s[len(prefix):].strip(), max_torque_nm)
            if inner.kind in ("fixed", "best-fixed", "oracle"):
                raise ValueError(f"bad policy spec {s!r}: the supervisor wraps controllers of the "
                                 f"'sensors' observation, not {inner.kind}")
            return replace(inner, supervised=on, spec=s,
                           label=_supervised_label(inner.label, on, inner.supervised))
    return replace(_parse_plain(s, max_torque_nm), spec=s)


def _supervised_label(label: str, on: bool, default: bool | None) -> str:
    """The label of a controller taken out of (`on` False) or put under the supervisor, when
    that is not its default."""
    if on == bool(default):
        return label
    return f"{label}-bare" if not on else f"{label}+supervisor"


def _parse_plain(s: str, max_torque_nm: float) -> PolicySpec:
    """A spec without the bare:/supervised: prefix."""
    if s in ("slip-bare", "default-bare"):
        inner = _parse_plain(s.removesuffix("-bare"), max_torque_nm)
        return replace(inner, supervised=False, label=_supervised_label(inner.label, False, True))
    m, b = FIXED_RE.match(s), BEST_RE.match(s)
    if m or b:
        suffix = (m or b).group("suffix")
        magnet, friction = bool(suffix), suffix != "+load"
        torque = _fixed_torque(s, m.group("nm"), max_torque_nm) if m else None
        label = (f"fixed:{torque:g}" if m else "best-fixed") + _suffix(magnet, friction)
        kind = "fixed" if m else "best-fixed"
        obs, priv = BASELINE_OBSERVATION[kind]
        return PolicySpec(kind, torque, magnet, friction, label=label, observation=obs,
                          privileged=priv)
    if s.startswith("fixed") or s.startswith("best-fixed"):
        raise ValueError(f"bad policy spec {s!r}: use fixed:<Nm>[+magnet|+load] "
                         "or best-fixed[+magnet|+load]")
    if s in ("slip", "oracle", "fallback"):
        obs, priv = BASELINE_OBSERVATION[s]
        return PolicySpec(s, label=s, observation=obs, privileged=priv,
                          supervised={"slip": True, "fallback": False}.get(s))
    path = resolve_model_path(DEFAULT_MODEL if s == "default" else s)
    if path is None and custom.is_custom_spec(s):
        info = custom.inspect(s)
        return PolicySpec("custom", label=info.label, target=s, observation=info.observation,
                          privileged=info.privileged, root=info.root)
    if path is None:
        raise ValueError(f"unknown policy {s!r}: not a saved model path, not a baseline "
                         f"({', '.join(BASELINE_SPECS)}) and not package.module:attr")
    obs = model_observation(path)
    return PolicySpec("model", path=str(path), label=model_label(path, s), observation=obs,
                      privileged=obs != "sensors", supervised=supervised_by_default(path))


def supervised_by_default(path: str | os.PathLike) -> bool:
    """A saved model runs under the supervisor unless its meta says it reads the privileged
    `full` observation (or says ``supervised: false``)."""
    meta = read_meta(path)
    return bool(meta.get("supervised", model_observation(path) == "sensors"))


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
    batched = True  #: predict takes a batch (MLP policies: no memory; train.batched)

    def __init__(self, model: Any, vecnorm: Any | None, meta: dict[str, Any], name: str) -> None:
        self.model, self.vecnorm, self.meta, self.name = model, vecnorm, meta, name
        if vecnorm is not None:
            vecnorm.training = False

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.meta.get("env_kwargs", {}))

    def reset(self) -> None:
        """Stateless (MLP policies)."""

    @property
    def observation(self) -> str:
        """The observation mode the model was trained on (its meta; old models: full)."""
        return str(self.meta.get("observation", self.env_kwargs.get("observation", "full")))

    def bind(self, env: Any) -> "SB3Policy":
        """Check that `env` shows the observation the model was trained on."""
        cfg = getattr(getattr(env, "unwrapped", env), "config", None)
        mode = getattr(cfg, "observation", None)
        if mode is not None and mode != self.observation:
            raise ValueError(f"{self.name} was trained on observation={self.observation!r}; "
                             f"this env has observation={mode!r}")
        return self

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
    if name in RECURRENT_ALGOS:
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    if name not in ALGOS:
        raise ValueError(f"unknown algorithm {name!r}; known: {list(ALGOS + RECURRENT_ALGOS)}")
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


def load_model(path: str | os.PathLike, device: str = "cpu", name: str | None = None) -> Any:
    """A saved model with its VecNormalize stats and sidecar settings; `name` labels it
    (default: :func:`model_label`)."""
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
    policy = SB3Policy(model, vecnorm, meta, name=name or model_label(mp, str(path)))
    if meta.get("controller", "direct") != "direct":
        from .learned import CONTROLLER, LearnedSlipPolicy

        if meta["controller"] != CONTROLLER:
            raise ValueError(f"{str(mp)!r}: unknown controller {meta['controller']!r} in its meta")
        return LearnedSlipPolicy(policy)
    return policy


def baseline_observation(label: str) -> tuple[str, bool] | None:
    """(observation, privileged) of a baseline's label (``fixed:1147+magnet``, ``slip``,
    ...), None for any other label; reads no file and imports nothing."""
    if label in ("slip", "oracle", "fallback"):
        return BASELINE_OBSERVATION[label]
    if FIXED_RE.match(label):
        return BASELINE_OBSERVATION["fixed"]
    if BEST_RE.match(label):
        return BASELINE_OBSERVATION["best-fixed"]
    return None


def policy_label(policy: Any) -> str:
    """The name a policy spec or a controller object reports under."""
    if isinstance(policy, (str, os.PathLike)):
        return parse_spec(policy).label
    return custom.object_label(policy)


def describe(policy: Any) -> dict[str, Any]:
    """What the reports record of a policy spec or a controller object: its spec (None for an
    object: its class as ``module:qualname`` instead), what it observes, whether that is
    privileged and whether it runs under the safety supervisor."""
    if isinstance(policy, (str, os.PathLike)):
        ps = parse_spec(policy)
        return {"spec": os.fspath(policy), "observation": ps.observation,
                "privileged": ps.privileged, "supervised": bool(ps.supervised)}
    cls = type(policy)
    return {"spec": None, "object": f"{cls.__module__}:{cls.__qualname__}",
            "observation": custom.observation_of(policy),
            "privileged": custom.is_privileged(policy),
            "supervised": callable(getattr(policy, "diagnostics", None))}


def import_roots(policies: Any) -> list[str]:
    """The folders that worker processes need on sys.path to load `policies` (specs or
    objects): where each custom controller's module was imported from."""
    roots: list[str] = []
    for p in policies:
        if isinstance(p, (str, os.PathLike)):
            root = parse_spec(p).root
        else:
            root = custom.object_root(p)
        if root and root not in roots:
            roots.append(root)
    return roots


def is_baseline(spec: str) -> bool:
    """A baseline name (anything but a saved model); False for a model or a bad spec."""
    try:
        return parse_spec(spec).kind not in ("model", "custom")
    except ValueError:
        return False


def load_policy(spec: str | os.PathLike, env: Any = None) -> Policy:
    """A Policy for `spec` (:func:`parse_spec`); `env` binds privileged baselines
    (best-fixed, oracle) to the env they read and sets the action layout, and is passed to
    a custom controller's ``bind``. A custom spec builds a new controller on every call."""
    max_t = float(env_setting(env, "max_torque_nm", MAX_TORQUE_NM))
    ps = parse_spec(spec, max_t)
    if ps.kind in ("fixed", "best-fixed") and not ps.pole_friction:
        raise ValueError(f"policy {ps.label!r}: the load-only device (+load) exists only in "
                         "`mass`; the env's device always brakes with its pole shoes")
    if ps.kind == "fixed":
        return FixedTorque(float(ps.torque_nm), ps.magnet, action_dim=env_action_dim(env),
                           max_torque_nm=max_t)
    if ps.kind == "best-fixed":
        return BestFixed(ps.magnet, env)
    if ps.kind == "slip":
        policy: Any = SlipController(action_dim=env_action_dim(env) if env is not None else 3,
                                     max_torque_nm=max_t)
    elif ps.kind == "fallback":
        from .fallback import FallbackPolicy

        policy = FallbackPolicy(action_dim=env_action_dim(env) if env is not None else 3,
                                max_torque_nm=max_t)
    elif ps.kind == "oracle":
        return Oracle(env)
    elif ps.kind == "custom":
        policy = custom.build(str(ps.target))
        if env is not None and hasattr(policy, "bind"):
            policy.bind(env)
    else:
        policy = load_model(ps.path, name=ps.label)
    if not ps.supervised:
        if ps.kind == "slip":
            policy.name = ps.label
        return policy
    from .supervisor import Supervisor

    wrapped = Supervisor(policy, name=ps.label)
    return wrapped.bind(env) if env is not None else wrapped
