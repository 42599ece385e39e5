"""Animations of one episode: the env's ``rgb_array`` frames (`envs.render`) as a GIF (Pillow).

`record_frames(policy, scenario, ...)` runs one episode of a policy (any spec of
`agents.loading.parse_spec`, or a controller object) on a scenario (a name, a config dict or a
benchmark case id such as ``random-062``) with ``render_mode="rgb_array"`` and keeps the frame
at the reset, after every `every`-th step and after the last step. `write_gif` writes frames
as a looping GIF, atomically.
"""

from __future__ import annotations

import io
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .files import atomic_write

#: a benchmark case id: ``<suite>-<index>`` (train.benchmark.Case.id)
CASE_RE = re.compile(r"^(?P<suite>[a-z-]+)-(?P<index>\d{3,})$")


@dataclass
class Recording:
    """One episode's frames and outcome."""

    frames: list[np.ndarray]
    policy: str
    scenario: str
    seed: int
    steps: int
    dt: float
    success: bool
    stop_distance_m: float | None
    distance_m: float
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    wheel_lock: bool = False  # a wheel locked at some time (envs.rules.is_locked)
    lock_time_s: float = 0.0  # time with a wheel locked, s
    end_reason: str = ""  # stopped, overshoot, runaway, or "" (the time limit)


def expected_frames(steps: int, every: int) -> int:
    """How many frames an episode of `steps` steps gives: the reset, every `every`-th step,
    and the last step."""
    return 1 + steps // every + (1 if steps % every else 0)


def resolve_scenario(scenario: Any) -> tuple[dict[str, Any], dict[str, Any], int | None, str]:
    """(scenario config, env settings, the case's seed or None, name) of a scenario name, a
    config dict or a benchmark case id (``random-062``: the case's scenario, its sensor
    settings and its reset seed)."""
    from envs.scenarios import make_scenario

    from .benchmark import SUITES, make_cases

    m = CASE_RE.match(scenario) if isinstance(scenario, str) else None
    if m and m.group("suite") in SUITES:
        index = int(m.group("index"))
        case = make_cases(m.group("suite"), index + 1)[index]
        return dict(case.config), dict(case.env_kwargs), case.seed, case.id
    sc = make_scenario(scenario)
    return sc.config(), {}, None, sc.name


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def record_frames(policy: Any, scenario: Any = "paper-stage2", seed: int | None = None,
                  every: int = 1, env_kwargs: Mapping[str, Any] | None = None) -> Recording:
    """One episode of `policy` on `scenario` with a frame at the reset, after every
    `every`-th step and after the last; `seed` defaults to a benchmark case's own seed, else 0.
    The env gets the policy's env_kwargs, the case's settings and `env_kwargs` on top."""
    from agents.loading import load_policy, policy_label

    from .benchmark import load
    from .evaluation import _policy_env_kwargs, make_env

    every = _check_count("every", every)
    config, case_kwargs, case_seed, name = resolve_scenario(scenario)
    seed = case_seed if seed is None and case_seed is not None else (seed or 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if isinstance(policy, (str, os.PathLike)):
        pol, label = load_policy(policy), policy_label(policy)
    else:
        pol, label = load(policy)
    kw = _policy_env_kwargs(pol, {**case_kwargs, **dict(env_kwargs or {})})
    env = make_env(config, render_mode="rgb_array", **kw)
    try:
        obs, info = env.reset(seed=seed)
        if hasattr(pol, "bind"):
            pol.bind(env)
        if hasattr(pol, "reset"):
            pol.reset()
        frames = [env.render()]
        steps, start, done = 0, True, False
        while not done:
            action, _ = pol.predict(obs, episode_start=np.array([start]), deterministic=True)
            start = False
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            done = bool(terminated or truncated)
            if steps % every == 0 or done:
                frames.append(env.render())
        dt = float(env.unwrapped.config.dt)
    finally:
        env.close()
    return Recording(frames, label, name, seed, steps, dt, bool(info["success"]),
                     info["stop_distance_m"], float(info["distance_m"]), kw,
                     wheel_lock=bool(info["wheel_lock"]), lock_time_s=float(info["lock_time_s"]),
                     end_reason=str(info["end_reason"]))


def gif_bytes(frames: Sequence[np.ndarray], fps: float) -> bytes:
    """`frames` (H x W x 3 uint8, one size) as a looping GIF at `fps` frames per second."""
    from PIL import Image

    if not frames:
        raise ValueError("no frames to write")
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 100):
        raise ValueError(f"fps must be in (0, 100], got {fps!r}")
    shape = np.asarray(frames[0]).shape
    images = []
    for f in frames:
        a = np.asarray(f)
        if a.shape != shape or a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"frames must be H x W x 3 of one size, got {a.shape} after {shape}")
        images.append(Image.fromarray(a.astype(np.uint8)).quantize(  # H x W x 3: RGB
            colors=64, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(round(1000.0 / fps)), loop=0, optimize=False, disposal=1)
    return buf.getvalue()


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float) -> Path:
    """Write `frames` to `path` as a looping GIF (atomic)."""
    p = Path(path)
    if p.suffix.lower() != ".gif":
        raise ValueError(f"the animation is a GIF: the file name must end in .gif, got {p.name!r}")
    return atomic_write(p, gif_bytes(frames, fps))


def render_episode(policy: Any, scenario: Any, out: str | os.PathLike, *,
                   fps: float | None = None, every: int = 1, seed: int | None = None,
                   env_kwargs: Mapping[str, Any] | None = None) -> tuple[Recording, Path]:
    """Record one episode (:func:`record_frames`) and write it to `out` as a GIF; `fps`
    defaults to real time (one control step every `dt`, `every` steps a frame)."""
    if Path(out).suffix.lower() != ".gif":  # before the episode runs
        raise ValueError(f"the animation is a GIF: the file name must end in .gif, got "
                         f"{Path(out).name!r}")
    rec = record_frames(policy, scenario, seed, every, env_kwargs)
    rate = fps if fps is not None else 1.0 / (rec.dt * every)
    return rec, write_gif(rec.frames, out, rate)
