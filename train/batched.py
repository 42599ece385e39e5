"""Episodes in batches: many episodes of one controller as the rows of one batched env.

:func:`run_episodes` runs a list of :class:`Job` (a scenario config, the episode's own env
settings, a reset seed) as the rows of `envs.vector_env.MineTrainBrakingVectorEnv`: each
row its own scenario, sensor settings, sensor faults and seed (``reset(options={"rows":
...})``), a row that ended masked (it keeps its final info). Every row runs the episode that
`train.evaluation.run_episode` runs on a single env made with the same settings and seed,
and returns the same :class:`train.evaluation.Episode`.

A controller that declares it takes batches (``batched = True``: the slip controller, the
supervisor around one that does, the loaded SB3 models) predicts for all rows in one call,
with ``episode_start`` true for every row at the first step, after one ``bind`` (to the
first row: what bind reads, the control step, the torque range and the observation, is the
same for all rows) and one ``reset``; its per-row memory starts afresh there. Every other
controller (a user's, written for one observation vector, docs/controllers.md; the oracle;
best-fixed) runs row by row inside the same batched run: each row gets its own copy, bound
to the row (``bind(env)`` with the row as a single env, then ``reset()``) and called with
one observation at a time, as on a single env.

Rows run in one batch when they share the settings that are not a row's own
(:data:`ROW_SETTINGS`) and whether the sensor model runs; a job whose other settings
differ runs in a batch of its own kind. The compiled controllers
give the single env's episodes bit for bit; a torch policy's batched matrix products may round
differently from one row's (tests/test_batched_runner.py checks both against the one-case
path).
"""

from __future__ import annotations

import copy
import json
import sys
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from envs.core import ENV_RESET_OPTIONS, R_MAXSLIP, ST_LOCKED, senses
from envs.physics.measure import MI
from envs.registration import MAX_EPISODE_STEPS

#: the most rows of one batch (a longer job list runs in several batches)
MAX_ROWS = 256
_ON_RAIL = slice(MI["on_rail_11"], MI["on_rail_11"] + 4)


@dataclass(frozen=True)
class Job:
    """One episode: the scenario config, the reset seed, the name it is reported under and
    the episode's own env settings (over the controller's and the run's)."""

    config: Mapping[str, Any]
    seed: int
    scenario: str = ""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)


def takes_batches(policy: Any) -> bool:
    """Whether `policy` declares that its ``predict`` takes a batch of observations and keeps
    its per-episode memory per row (``batched = True``)."""
    return getattr(policy, "batched", False) is True


def _episode_kwargs(policy: Any, run_kwargs: Mapping[str, Any] | None,
                    job: Job) -> dict[str, Any]:
    """The env settings of `job`'s episode: the controller's, the run's, the job's (as
    `train.evaluation._policy_env_kwargs` merges them for a single env)."""
    kw = dict(getattr(policy, "env_kwargs", {}) or {})
    kw.update(run_kwargs or {})
    kw.update(job.env_kwargs or {})
    kw.pop("scenario", None)
    return kw


#: a job's env settings that a row of a batched env runs as its own (its reset options,
#: `envs.core.BrakingCore.reset_rows`; the legacy sensor_noise and speed_sensor_bias as the
#: sensors they set); any other setting is shared by the rows of one batch
ROW_SETTINGS = ENV_RESET_OPTIONS | {"sensor_noise", "speed_sensor_bias"}
_SENSOR_SETTINGS = ("sensors", "sensor_noise", "speed_sensor_bias")


@dataclass
class _Row:
    """A job as a row: the settings its batch shares, its reset options and the settings of
    a single env that runs its episode (what its controller's ``bind`` sees)."""

    shared: dict[str, Any]
    options: dict[str, Any]
    config: Any
    key: str


def _row(kw: Mapping[str, Any], job: Job) -> _Row:
    """`job`'s episode settings `kw` split into those its batch shares and its reset options.

    A batch shares what a batched env keeps for all rows, and whether the sensor model runs
    (the single env's choice for this episode); with a scenario randomization (an env that
    draws its scenario fields over the scenario's), the scenario too."""
    from envs.config import EnvConfig

    shared = {k: v for k, v in kw.items() if k not in ROW_SETTINGS}
    own = {k: v for k, v in kw.items() if k in ROW_SETTINGS}
    env_kw = {k: v for k, v in shared.items() if k != "max_episode_steps"}
    cfg = EnvConfig.from_kwargs(scenario=dict(job.config), **env_kw, **own)
    options: dict[str, Any] = {}
    if cfg.randomize:
        shared["scenario"] = dict(job.config)
    else:
        options["scenario"] = dict(job.config)
    if any(k in own for k in _SENSOR_SETTINGS):
        options["sensors"] = dict(cfg.sensor_settings)
    for k in ENV_RESET_OPTIONS - {"sensors"}:
        if k in own:
            options[k] = own[k]
    key = json.dumps([shared, senses(cfg)], sort_keys=True, default=repr)
    return _Row(shared, options, cfg, key)


def run_episodes(policy: Any, jobs: Sequence[Job], label: str = "",
                 env_kwargs: Mapping[str, Any] | None = None, max_rows: int = MAX_ROWS,
                 on_batch: Callable[[int], None] | None = None) -> list[Any]:
    """One :class:`train.evaluation.Episode` per job, in the order of `jobs`: the jobs of
    one kind (:func:`_row`) as the rows of batched envs of at most `max_rows` rows.

    `env_kwargs`: settings of every episode, over the controller's ``env_kwargs`` (a job's
    own go on top). `label`: the name the episodes are reported under (default the
    controller's ``name``). `on_batch(n)` is called after each batch of n episodes."""
    if isinstance(max_rows, bool) or not isinstance(max_rows, int) or max_rows < 1:
        raise ValueError(f"max_rows must be a positive int, got {max_rows!r}")
    groups: dict[str, list[int]] = {}
    rows = [_row(_episode_kwargs(policy, env_kwargs, job), job) for job in jobs]
    for i, row in enumerate(rows):
        groups.setdefault(row.key, []).append(i)
    out: list[Any] = [None] * len(jobs)
    for idx in groups.values():
        for start in range(0, len(idx), max_rows):
            block = idx[start:start + max_rows]
            with one_thread():
                eps = run_batch(policy, [jobs[i] for i in block], [rows[i] for i in block],
                                label)
            for i, ep in zip(block, eps):
                out[i] = ep
            if on_batch:
                on_batch(len(block))
    return out


def _row_copy(policy: Any) -> Any:
    """An own copy of a controller for one row (deep; the env it was bound to last is shared,
    not copied: the row binds its own)."""
    env = getattr(policy, "env", None)
    memo = {} if env is None else {id(env): env}
    try:
        return copy.deepcopy(policy, memo)
    except Exception as exc:
        raise ValueError(f"controller {getattr(policy, 'name', policy)!r} runs one observation "
                         f"at a time, and each row of a batch needs its own copy of it, but "
                         f"copying it failed ({type(exc).__name__}: {exc}); make it copyable "
                         "(copy.deepcopy) or run the one-case path (batched=False)") from exc


@contextmanager
def one_thread() -> Iterator[None]:
    """numba's parallel loops and torch (if loaded) on one thread while a batch runs, then as
    before: the batch's arithmetic is too small to share, and threads that wait for work take
    the cores that the other workers' processes use (one process per core)."""
    import numba

    torch = sys.modules.get("torch")
    old_nb = numba.get_num_threads()
    old_torch = torch.get_num_threads() if torch is not None else None
    numba.set_num_threads(1)
    if torch is not None:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(old_nb)
        if torch is not None:
            torch.set_num_threads(old_torch)


class RowExactModel:
    """A Stable-Baselines3 actor-critic model whose deterministic ``predict`` takes a batch and
    gives each row the actions that ``predict`` gives that row alone, bit for bit: each layer
    of the actor's MLP as torch's matrix-vector product per row (a one-row ``predict`` runs
    it so), the activations over the batch. For a model of another kind, or a stochastic
    prediction, it is the model's own ``predict`` (batched matrix products: the same to
    float rounding)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.layers = _mlp_actor_layers(model)
        #: the rows to predict (None: all); the others get zeros: rows whose episode ended,
        #: whose actions nobody reads
        self.rows: np.ndarray | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.model, name)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation)
        if self.layers is None or not deterministic or obs.ndim != 2:
            return self.model.predict(observation, state=state, episode_start=episode_start,
                                      deterministic=deterministic)
        import torch

        space = self.model.policy.action_space
        rows = np.arange(obs.shape[0]) if self.rows is None else self.rows
        with torch.no_grad():
            h = torch.as_tensor(obs[rows], dtype=torch.float32, device=self.model.policy.device)
            for layer in self.layers:
                if isinstance(layer, torch.nn.Linear):
                    out = torch.empty((h.shape[0], layer.out_features), dtype=h.dtype,
                                      device=h.device)
                    for i, row in enumerate(h.unbind(0)):
                        torch.addmv(layer.bias, layer.weight, row, out=out[i])
                    h = out
                else:
                    h = layer(h)
        actions = np.zeros((obs.shape[0], *space.shape), dtype=np.float32)
        actions[rows] = h.cpu().numpy().reshape((-1, *space.shape))
        return np.clip(actions, space.low, space.high), state


def _mlp_actor_layers(model: Any) -> list[Any] | None:
    """The actor's layers (linear ones with a bias, elementwise activations) of an SB3
    actor-critic model with a flat observation, an MLP actor and a Gaussian action mean,
    in order; None for any other model."""
    try:
        import torch
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from stable_baselines3.common.policies import ActorCriticPolicy
        from stable_baselines3.common.torch_layers import FlattenExtractor
    except ImportError:
        return None
    pol = getattr(model, "policy", None)
    if hasattr(pol, "lstm_actor"):  # a recurrent policy (sb3-contrib): its LSTM comes first
        return None
    if not isinstance(pol, ActorCriticPolicy) or pol.squash_output \
            or not isinstance(pol.action_dist, DiagGaussianDistribution) \
            or not isinstance(pol.pi_features_extractor, FlattenExtractor) \
            or len(pol.observation_space.shape) != 1:
        return None
    net = getattr(pol.mlp_extractor, "policy_net", None)
    if not isinstance(net, torch.nn.Sequential):
        return None
    layers = [*net, pol.action_net]
    elementwise = (torch.nn.Tanh, torch.nn.ReLU, torch.nn.ELU, torch.nn.LeakyReLU,
                   torch.nn.Sigmoid, torch.nn.Identity)
    for m in layers:
        if isinstance(m, torch.nn.Linear) and m.bias is not None:
            continue
        if not isinstance(m, elementwise):
            return None
    return layers


@contextmanager
def row_exact_models(policy: Any) -> Iterator[list[RowExactModel]]:
    """The SB3 models inside `policy` (a loaded model, the learned controller, either under
    the supervisor) as :class:`RowExactModel` while a batch runs, then as before; yields
    them."""
    from agents.loading import SB3Policy

    found, seen, todo = [], set(), [policy]
    while todo:
        p = todo.pop()
        if p is None or id(p) in seen:
            continue
        seen.add(id(p))
        if isinstance(p, SB3Policy):
            found.append((p, p.model))
        todo.extend(getattr(p, k, None) for k in ("inner", "sb3"))
    exact = [RowExactModel(model) for _, model in found]
    for (p, _), e in zip(found, exact):
        p.model = e
    try:
        yield exact
    finally:
        for p, model in found:
            p.model = model


def _one_action(action: Any, n_act: int, b: int) -> np.ndarray:
    """A row controller's action as the single env takes it (float64, shape (n_act,)), or the
    single env's error for a wrong shape."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (n_act,):
        raise ValueError(f"action must have shape ({n_act},), got shape {a.shape}: "
                         f"{action!r} (row {b})")
    return a


def run_batch(policy: Any, jobs: Sequence[Job], rows: Sequence[_Row],
              label: str = "") -> list[Any]:
    """The episodes of `jobs` as the rows of one batched env made with the settings the rows
    share, row b reset with its own options and its job's seed."""
    from agents.baselines import feasible as oracle_feasible
    from envs.vector_env import MineTrainBrakingVectorEnv

    from .evaluation import Episode

    B = len(jobs)
    kw = dict(rows[0].shared)
    max_steps = kw.pop("max_episode_steps", MAX_EPISODE_STEPS)
    venv = MineTrainBrakingVectorEnv(num_envs=B, max_episode_steps=max_steps,
                                     autoreset_mode="Disabled", mask_finished=True, **kw)
    venv.batched_infos = False
    with ExitStack() as stack:
        stack.callback(venv.close)
        obs, _ = venv.reset(seed=[int(j.seed) for j in jobs],
                            options={"rows": [r.options for r in rows]})
        core = venv.core
        views = [venv.row_env(b, r.config) for b, r in enumerate(rows)]
        batched = takes_batches(policy)
        if batched:
            if hasattr(policy, "bind"):
                policy.bind(views[0])
            if hasattr(policy, "reset"):
                policy.reset()
            exact = stack.enter_context(row_exact_models(policy))
            own = None
        else:
            own = [_row_copy(policy) for _ in range(B)]
            for ctl, view in zip(own, views):
                if hasattr(ctl, "bind"):
                    ctl.bind(view)
                if hasattr(ctl, "reset"):
                    ctl.reset()
        dt = float(venv.config.dt)
        n_act = venv.single_action_space.shape[0]
        total, mag_on = np.zeros(B), np.zeros(B)
        steps, lock_steps = np.zeros(B, dtype=np.int64), np.zeros(B, dtype=np.int64)
        peak = core.R[:, R_MAXSLIP].copy()
        active = np.ones(B, dtype=np.bool_)
        starts = np.ones(B, dtype=np.bool_)
        infos: list[dict[str, Any] | None] = [None] * B
        diags: list[dict[str, Any] | None] = [None] * B
        # the state a controller returns (a recurrent policy's memory) goes into its next step
        state: Any = None
        states: list[Any] = [None] * B
        while active.any():
            if batched:
                for model in exact:
                    model.rows = np.flatnonzero(active)
                actions, state = policy.predict(obs, state=state, episode_start=starts,
                                                deterministic=True)
            else:
                actions = np.zeros((B, n_act))
                for b in np.flatnonzero(active):
                    a, states[b] = own[b].predict(obs[b], state=states[b],
                                                  episode_start=starts[b:b + 1].copy(),
                                                  deterministic=True)
                    actions[b] = _one_action(a, n_act, b)
            starts[:] = False
            obs, rewards, terminated, truncated, _ = venv.step(actions)
            total[active] += rewards[active]
            steps[active] += 1
            lock_steps[active] += core.status[active, ST_LOCKED] > 0.0
            mag_on[active] += dt * np.mean(core.batch.meas[active][:, _ON_RAIL], axis=1)
            peak[active] = np.maximum(peak[active], core.R[active, R_MAXSLIP])
            for b in np.flatnonzero(active & (terminated | truncated)):
                infos[b] = core.row_info(b)
                ctl = policy if batched else own[b]
                if hasattr(ctl, "diagnostics"):
                    diags[b] = ctl.diagnostics(b) if batched else ctl.diagnostics()
                active[b] = False
        out = []
        for b, job in enumerate(jobs):
            info, sc = infos[b], core.scenarios[b]
            out.append(Episode(
                policy=label or getattr(policy, "name", "policy"),
                scenario=job.scenario or sc.name, slope_permille=float(sc.slope_permille),
                rail=sc.rail if isinstance(sc.rail, str) else "custom", seed=int(job.seed),
                success=bool(info["success"]), stopped=bool(info["stopped"]),
                stop_distance_m=info["stop_distance_m"], distance_m=float(info["distance_m"]),
                lock_time_share=int(lock_steps[b]) / max(int(steps[b]), 1),
                peak_slip=float(peak[b]), magnet_on_s=float(mag_on[b]),
                episode_return=float(total[b]), steps=int(steps[b]),
                feasible=bool(oracle_feasible(sc)), end_reason=str(info.get("end_reason", "")),
                sensor_faults=list(info.get("sensor_faults", [])), diagnostics=diags[b]))
        return out
