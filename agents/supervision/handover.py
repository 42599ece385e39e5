"""The glue between the supervisor's checks and its two partners, the actuator monitor
(``agents.supervision.actuator``) and the fallback (``agents.fallback.FallbackCore``): what
``agents.supervisor.SupervisorCore`` hands each of them every step, on the state records
(``layout.STATE_DTYPE``, N trains) and the fallback's state (``agents.fallback.STATE``).
"""

from __future__ import annotations

import numpy as np

from .layout import I_TIME, OBS_INDEX, OBS_SCALES, R_RESIDUAL, TQ


def isolate_torque_sensors(st: np.ndarray, bad: np.ndarray, starts: np.ndarray,
                           obs: np.ndarray) -> None:
    """Isolate each torque feedback the actuator monitor found faulty (`bad` (N, 2): the
    deceleration followed the command), its stand-in the drive's model; rows in `starts`
    begin an episode and are left alone."""
    for b, i in zip(*np.nonzero(bad & ~starts[:, None])):
        c = TQ + i
        if st["iso"][b, c] == 0.0:
            st["iso"][b, c] = 1.0
            st["iso_t"][b, c] = float(obs[b, I_TIME]) * 60.0
            st["why"][b, c] = R_RESIDUAL


def torque_view(st: np.ndarray, out: np.ndarray, view: np.ndarray, verdict: np.ndarray,
                applied: np.ndarray) -> None:
    """The torque feedback the controller reads (in `out`): the monitor's `view` (the model
    while a mismatch is undecided or the sensor failed; the feedback once the actuator did)
    where the feedback is not isolated and the monitor has a verdict or the actuator's
    applied share is not 1."""
    for i in range(2):
        col = OBS_INDEX[TQ + i]
        keep = (st["iso"][:, TQ + i] == 0.0) & ((verdict[:, i] != 0) | (applied[:, i] != 1.0))
        out[keep, col] = view[keep, col]


def begin_fallback(st: np.ndarray, fb: np.ndarray, was: np.ndarray, starts: np.ndarray,
                   start_share: float, out: np.ndarray) -> None:
    """Where the fallback mode began this step (not at an episode's start, not before:
    `was`), the fallback takes over from the torque applied, at least `start_share` of the
    fallback torque; its counts start there. Its wheel memory (the reference, each axle's
    last speed and pair difference) restarts on the repaired observation `out`: it tracked
    the raw readings until now, and a faulty wheel that ended the checks would read as a
    slide of every axle (a wheel pair drifting up had lifted the reference)."""
    new = np.flatnonzero((st["fallback"] > 0.0) & ~was & ~starts)
    if new.size:
        start = start_share * st["tfb"][new]
        applied = st["cmd"][new]
        fb["cmd"][new] = np.maximum(applied, start[:, None])
        fb["memory"][new] = fb["cmd"][new]
        fb["releasing"][new] = 0
        fb["release_s"][new] = 0.0
        fb["slides"][new] = 0
        fb["released_steps"][new] = 0
        w = out[new][:, OBS_INDEX[:4]] * OBS_SCALES[:4]
        fb["u_prev"][new] = 0.5 * (w[:, 0::2] + w[:, 1::2])
        fb["pair_prev"][new] = w[:, 0::2] - w[:, 1::2]
        fb["v_ref"][new] = fb["u_prev"][new].max(axis=1)


def blind_axles(st: np.ndarray, fb_cmd: np.ndarray) -> None:
    """An axle with neither wheel sensor sees no slide of its own (its stand-ins are the
    other axle's): it brakes no harder than the other axle and the constant program."""
    for i in range(2):
        blind = (st["iso"][:, 2 * i] > 0.0) & (st["iso"][:, 2 * i + 1] > 0.0)
        if blind.any():
            fb_cmd[blind, i] = np.minimum(fb_cmd[blind, 1 - i], st["tfb"][blind])


def shadow_applied(st: np.ndarray, fb: np.ndarray) -> None:
    """Until its mode begins, the fallback follows the torque applied (no release of its own
    is under way): its memory and its next probe start from what the axle got."""
    shadow = st["fallback"] == 0.0
    if fb.shape[0] == shadow.shape[0]:
        fb["cmd"][shadow] = st["cmd"][shadow]
        fb["releasing"][shadow] = 0
        fb["release_s"][shadow] = 0.0
