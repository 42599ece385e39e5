"""The oracle's braking law on the raw state, and the oracle's run on the bare kernel.

The oracle knows the true adhesion law (of the rail under each wheel) and the true wheel
loads: on each axle it commands the torque that holds the weaker wheel at the peak of its
creep curve (slip capped at `slip_cap`). `agents.baselines.Oracle` drives the env with
:func:`oracle_command`; :func:`oracle_run` runs it without the env (feasibility of a
scenario). The domain thresholds: :func:`oracle_run` reports the distance, the largest slip
and whether a wheel locked by the rule of ``envs.rules``; the caller judges the 40 m path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numba as nb
import numpy as np

from ..rules import LOCK_SLIP, is_locked
from . import actuators as AC
from . import model as M
from .integrators import advance
from .measure import MI, NM, measure
from .params import (P_I_g, P_I_w1, P_I_w2, P_M_max, P_r, P_rate_M, P_release_M, P_v_eps, P_w_x,
                     TrainParams,
                     pack)

_SLIP, _PEAK = MI["slip_11"], MI["peak_slip_11"]
_WSPEED, _WV = MI["wheel_speed_11"], MI["wheel_v_11"]
_X = MI["x"]


#: how fast the law closes a slip error (s): the feedback gain on an axle's slip velocity is
#: I_axle / (2 r CLOSE_S) N m per m/s; 0.3 s is three control steps, slow against the
#: torque's 0.1 s lag and fast against the 2 s torque ramp
CLOSE_S = 0.3
#: below this speed (m/s) the closing time shrinks in proportion to it, down to CLOSE_MIN_S
#: (s, the torque's lag)
CLOSE_SPEED_M_S = 0.5
CLOSE_MIN_S = 0.1
#: the rail ahead is read at this interval of the axle's travel time, s (0.02 s is under
#: 0.1 m at 4.5 m/s, finer than the 0.2 m blend of a rail section's edge)
PREVIEW_STEP_S = 0.02
#: and this far ahead, s: a control step and the torque's release from its range's top
PREVIEW_S = 0.8
#: below CLOSE_SPEED_M_S a lower adhesion ahead is heeded this long before the release it
#: needs would have to begin, s (the first-order tail of the torque's 0.1 s lag): there a
#: slip overshoot is a small speed, and the torque must be down when the wheel arrives
RELEASE_TAIL_S = 0.15
#: a higher adhesion ahead is met with the torque raised early, while the slip that the rise
#: adds on the rail before it stays within this share of the room to `slip_cap`: the slower
#: turning wheels then take the better rail's creep force at once, not at the drive's rate
RAISE_SHARE = 0.7
#: the hold that finishes the stop: below this share of the speed at which a stopped wheel's
#: relative slip v / sqrt(v^2 + v_eps^2) reaches the lock-up rule's LOCK_SLIP (0.029 m/s at
#: the default v_eps 0.05 m/s) every axle gets the full torque. No wheel can lock there, and
#: holding the creep peak instead can balance a steep slope's pull just above the 0.02 m/s
#: at which the train counts as stopped, and creep for a minute
STOP_HOLD_SHARE = 0.8
#: golden-section steps of the axle's peak search (0.618^40 of the bracket: ~1e-8)
PEAK_ITERS = 40


# numba's cache (cache=True) keeps these functions' machine code with the kernel
# (integrators.advance / step) compiled in, but checks only this file's time stamp: after a
# change to integrators.py or model.py, delete the *.nbi / *.nbc files under __pycache__ (or
# touch this file), or the old kernel keeps running here.
@nb.njit(cache=True)
def _axle_force(p: np.ndarray, i: int, law: np.ndarray, N: np.ndarray, vw: np.ndarray,
                y: float) -> float:
    """The creep force (N) of axle `i`'s two wheels, at loads `N` and speeds `vw` (4,), on
    the rail law `law` (mu0, A, B, kA, kS, C_N13), when the axle's circumference turns at
    `y` m/s (omega r): wheel k slips at u = vw_k - y."""
    F = 0.0
    for n in range(2):
        k = 2 * i + n
        V = np.sqrt(vw[k] * vw[k] + p[P_v_eps] ** 2)
        F += M.polach(N[k], vw[k] - y, V, law[0], law[1], law[2], law[3], law[4], law[5])[0]
    return F


@nb.njit(cache=True)
def axle_target(p: np.ndarray, i: int, law: np.ndarray, N: np.ndarray, vw: np.ndarray,
                slip_cap: float, margin: float) -> tuple[float, float]:
    """The circumferential speed (m/s) at which axle `i` brakes hardest on rail `law`, and
    its creep force there (N), both wheels together.

    Both wheels of an axle turn together: a golden-section search over the axle's speed y
    between no slip and the first wheel at `slip_cap` finds the largest summed force F*;
    the target is the speed on the rising side (less slip) where the force is `margin` F*,
    found by bisection: there the force still grows with the slip, so the wheel is stable.
    """
    y_hi = max(vw[2 * i], vw[2 * i + 1])
    y_lo = 0.0
    for n in range(2):
        k = 2 * i + n
        V = np.sqrt(vw[k] * vw[k] + p[P_v_eps] ** 2)
        y_lo = max(y_lo, vw[k] - slip_cap * V)
    if y_hi <= y_lo:
        return y_hi, 0.0
    gr = 0.6180339887498949
    lo, hi = y_lo, y_hi
    a = hi - gr * (hi - lo)
    b = lo + gr * (hi - lo)
    fa = _axle_force(p, i, law, N, vw, a)
    fb = _axle_force(p, i, law, N, vw, b)
    for _ in range(PEAK_ITERS):
        if fa > fb:
            hi, b, fb = b, a, fa
            a = hi - gr * (hi - lo)
            fa = _axle_force(p, i, law, N, vw, a)
        else:
            lo, a, fa = a, b, fb
            b = lo + gr * (hi - lo)
            fb = _axle_force(p, i, law, N, vw, b)
    y_pk = 0.5 * (lo + hi)
    F_pk = _axle_force(p, i, law, N, vw, y_pk)
    if margin >= 1.0 or F_pk <= 0.0:
        return y_pk, F_pk
    want = margin * F_pk
    lo, hi = y_pk, y_hi  # the force falls from F_pk at lo as y rises
    if _axle_force(p, i, law, N, vw, hi) >= want:
        return hi, _axle_force(p, i, law, N, vw, hi)
    for _ in range(PEAK_ITERS):
        mid = 0.5 * (lo + hi)
        if _axle_force(p, i, law, N, vw, mid) >= want:
            lo = mid
        else:
            hi = mid
    return lo, _axle_force(p, i, law, N, vw, lo)


@nb.njit(cache=True)
def oracle_torque(s: np.ndarray, p: np.ndarray, slip_cap: float, margin: float,
                  max_torque_nm: float, out: np.ndarray, dt_s: float = 0.1) -> None:
    """Per-axle torque (N m per wheel) that holds each axle at the peak of its true creep
    curve, re-commanded every `dt_s`, capped at `max_torque_nm` (and the drive's limit), on
    healthy drives (:func:`oracle_torque_drives`)."""
    share = np.ones(2)
    rise = np.full(2, p[P_rate_M])
    release = np.full(2, p[P_release_M])
    oracle_torque_drives(s, p, slip_cap, margin, max_torque_nm, out, dt_s, share, rise, release)


@nb.njit(cache=True)
def oracle_torque_drives(s: np.ndarray, p: np.ndarray, slip_cap: float, margin: float,
                         max_torque_nm: float, out: np.ndarray, dt_s: float, share: np.ndarray,
                         rise: np.ndarray, release: np.ndarray) -> None:
    """:func:`oracle_torque` on drives that achieve `share` (2) of the command per axle and
    move their torque at most at `rise` and `release` (2, N m/s): the torque each axle
    should get, divided by its share (an axle of share 0 is left at the torque it should
    get, which it does not). What a known actuator fault does (:func:`drive_effects`).

    The target of axle i is the speed y* of :func:`axle_target` at the wheels' true loads
    and speeds on the rail under them (`envs.physics.model.rail_law`). While the axle turns
    faster than y* (less slip), the command is the torque that the target's creep force
    balances (the force, less the rolling-resistance moment, plus the torque that
    decelerates the axle's rotating inertia with the body). Once it turns slower, the
    command is the torque that holds its present slip (its present creep force, balanced
    the same way) less a feedback I_axle (y* - y) / (2 r CLOSE_S): a wheel past the peak
    is released back to it, not held there. The law reads the rail ahead: where an axle
    will reach a lower adhesion (a patch) within a control step and the release to its
    torque (at the release rate, plus RELEASE_TAIL_S), it commands that torque now.
    """
    acc = np.empty(M.NQ)
    act = np.empty(6)
    aux = np.empty(M.NA)
    mag = np.empty(4)
    for k in range(4):
        mag[k] = 1.0 if s[M.ILAM + k] > 0.0 else 0.0
    Mc = np.array([s[M.IM], s[M.IM + 1]])
    M.evaluate(s, Mc, mag, p, acc, act, aux)
    r = p[P_r]
    a_body = max(-acc[M.IX], 0.0)  # deceleration, m/s^2
    I_axle = p[P_I_w1] + p[P_I_w2] + p[P_I_g]
    gain = I_axle / (2.0 * r * CLOSE_S)
    top = min(p[P_M_max], max_torque_nm)
    v = s[M.NQ + M.IX]
    stop_hold = STOP_HOLD_SHARE * p[P_v_eps] * LOCK_SLIP / np.sqrt(1.0 - LOCK_SLIP * LOCK_SLIP)
    N = np.empty(4)
    vw = np.empty(4)
    for k in range(4):
        N[k] = max(aux[M.A_N + k], 0.0)
        vw[k] = s[M.NQ + M.IXW + k]
    law = np.empty(6)
    ahead = np.empty(6)
    n_ahead = int(PREVIEW_S / PREVIEW_STEP_S + 0.5)
    for i in range(2):
        k0 = 2 * i
        rolling = r * p[P_w_x] * (N[k0] + N[k0 + 1])
        x0 = M.wheel_x(s, p, k0)  # the axle's wheels share one position
        law[0], law[1], law[2], law[3], law[4], law[5] = M.rail_law(p, x0)
        y_t, F_t = axle_target(p, i, law, N, vw, slip_cap, margin)
        # the torque that decelerates the axle's rotating inertia with the train
        inertia = I_axle * a_body / r
        y = 0.5 * r * (s[M.NQ + M.IPW + k0] + s[M.NQ + M.IPW + k0 + 1])
        hold = 0.5 * (r * F_t - rolling + inertia)
        if y < y_t:  # past the target: follow it back from the present slip
            # at a constant relative slip the target's speed falls in proportion to the
            # train's; the feedback's gain grows at low speed, where a relative slip error
            # is a small speed error (closing time CLOSE_S down to CLOSE_MIN_S)
            F_now = aux[M.A_F + k0] + aux[M.A_F + k0 + 1]
            follow = I_axle * a_body * min(y_t / max(v, 1e-6), 1.0) / r
            V = np.sqrt(v * v + p[P_v_eps] ** 2)
            k_fb = gain * min(max(CLOSE_SPEED_M_S / V, 1.0), CLOSE_S / CLOSE_MIN_S)
            cmd = 0.5 * (r * F_now - rolling + follow) - k_fb * (y_t - y)
        else:  # short of it: the torque that the target's force balances
            cmd = hold
        # the rail ahead: a lower adhesion heeded in time, a higher one met with the torque
        ref = max(s[M.IM + i], min(cmd, top))
        base = cmd
        lowered = False
        raise_to = -1.0
        u_now = max(vw[k0], vw[k0 + 1]) - y
        tail = RELEASE_TAIL_S if np.sqrt(v * v + p[P_v_eps] ** 2) < CLOSE_SPEED_M_S else 0.0
        F_now = aux[M.A_F + k0] + aux[M.A_F + k0 + 1]
        excess = max(s[M.IM + i] - 0.5 * (r * F_now - rolling + inertia), 0.0)
        for j in range(1, n_ahead + 1):
            t = j * PREVIEW_STEP_S
            mu0, A, B, kA, kS, C = M.rail_law(p, x0 + v * t)
            if (mu0 == law[0] and A == law[1] and B == law[2] and kA == law[3]
                    and kS == law[4] and C == law[5]):
                continue
            ahead[0], ahead[1], ahead[2], ahead[3], ahead[4], ahead[5] = mu0, A, B, kA, kS, C
            F_a = axle_target(p, i, ahead, N, vw, slip_cap, margin)[1]
            T_a = 0.5 * (r * F_a - rolling + inertia)
            if T_a < base:
                if t <= dt_s + max(ref - T_a, 0.0) / release[i] + tail:
                    cmd = min(cmd, T_a)
                    lowered = True
            elif T_a > base:
                # the slip that a torque rising from now at the drive's rate adds by then
                du = 2.0 * r / I_axle * (excess * t + 0.5 * rise[i] * t * t)
                v_t = max(v - a_body * t, 0.0)
                room = slip_cap * np.sqrt(v_t * v_t + p[P_v_eps] ** 2) - u_now
                if du <= RAISE_SHARE * room:
                    raise_to = max(raise_to, T_a)
        if not lowered and raise_to > cmd:
            cmd = raise_to
        if v < stop_hold:  # the last centimetres: a stopping wheel is no lock-up here
            cmd = top
        cmd = min(max(cmd, 0.0), top)
        out[i] = min(cmd / share[i], top) if share[i] > 0.0 else cmd


@nb.njit(cache=True)
def drive_effects(t: float, AF: np.ndarray, p: np.ndarray, share: np.ndarray, rise: np.ndarray,
                  release: np.ndarray) -> None:
    """What the actuator faults `AF` (`envs.physics.actuators.pack_actuator_faults`) that
    have begun by time `t` do to each axle's drive, for the law (privileged: the fault is
    known): the share of the command it achieves (0 for a `lost` or `held` torque, `share`
    for a `reduced` one) and the rates its torque moves at (a `slowed` one's rate)."""
    share[:] = 1.0
    rise[:] = p[P_rate_M]
    release[:] = p[P_release_M]
    for j in range(AF.shape[0]):
        tg = int(AF[j, AC.A_TARGET])
        if tg < 0 or tg > 1 or t < AF[j, AC.A_START] - 1e-9:
            continue
        kind = int(AF[j, AC.A_KIND])
        if kind == AC.K_LOST or kind == AC.K_HELD:
            share[tg] = 0.0
        elif kind == AC.K_REDUCED:
            share[tg] *= AF[j, AC.A_P1]
        elif kind == AC.K_SLOWED:
            rise[tg] = min(rise[tg], AF[j, AC.A_P1])
            release[tg] = min(release[tg], AF[j, AC.A_P1])


@nb.njit(cache=True)
def axle_peak_slips(S: np.ndarray, P: np.ndarray, slip_cap: float, out: np.ndarray) -> None:
    """The relative slip at the adhesion peak of each axle of trains S (B, NS) with packed
    parameters P (B, NP) -> out (B, 2): per axle the mean over its two wheels of the slip
    where the creep force peaks, at the wheel's true load and speed on the rail under it
    (capped at `slip_cap`). Privileged: a training signal, never an observation."""
    acc = np.empty(M.NQ)
    act = np.empty(6)
    aux = np.empty(M.NA)
    mag = np.empty(4)
    Mc = np.empty(2)
    for b in range(S.shape[0]):
        s, p = S[b], P[b]
        for k in range(4):
            mag[k] = 1.0 if s[M.ILAM + k] > 0.0 else 0.0
        Mc[0], Mc[1] = s[M.IM], s[M.IM + 1]
        M.evaluate(s, Mc, mag, p, acc, act, aux)
        for i in range(2):
            tot = 0.0
            for n in range(2):
                k = 2 * i + n
                vw = s[M.NQ + M.IXW + k]
                u = M.peak_creep_force_at(p, M.wheel_x(s, p, k), aux[M.A_N + k], vw,
                                          slip_cap, 40)[1]
                tot += u / np.sqrt(vw * vw + p[P_v_eps] ** 2)
            out[b, i] = 0.5 * tot


def oracle_command(state: np.ndarray, p: np.ndarray, slip_cap: float, margin: float,
                   max_torque_nm: float, dt_s: float = 0.1, actuator_faults: Sequence[Any] = (),
                   t_s: float = 0.0) -> np.ndarray:
    """The oracle's torque per axle (2,) at a train's state and packed parameters
    (the env's privileged ``sim.state`` and ``sim.p``), capped at `max_torque_nm`, for a
    command held `dt_s` (the env's control step), knowing the `actuator_faults` (fault dicts
    or ActuatorFault) at time `t_s` (s since the episode's start)."""
    s = np.ascontiguousarray(state, dtype=float)
    pp = np.ascontiguousarray(p, dtype=float)
    AF = np.zeros((AC.MAX_ACTUATOR_FAULTS, AC.ASTRIDE))
    AC.pack_actuator_faults(AC.make_actuator_faults(list(actuator_faults)), AF)
    share, rise, release = np.ones(2), np.zeros(2), np.zeros(2)
    drive_effects(float(t_s), AF, pp, share, rise, release)
    out = np.zeros(2)
    oracle_torque_drives(s, pp, float(slip_cap), float(margin), float(max_torque_nm), out,
                         float(dt_s), share, rise, release)
    return out


@dataclass(frozen=True)
class OracleRun:
    """The oracle's run on the bare kernel."""

    stopped: bool
    distance_m: float
    max_slip: float  # largest relative slip at the checks
    time_s: float
    locked: bool  # a wheel was locked at a check (envs.rules.is_locked)


def oracle_run(params: TrainParams, speed_m_s: float, device: bool, *, dt_s: float,
               t_end_s: float, x_max_m: float, check_s: float, slip_cap: float, margin: float,
               max_torque_nm: float, actuator_faults: Sequence[Any] = ()) -> OracleRun:
    """The oracle, one torque per axle, magnet down if the device is fitted, re-commanded
    every `dt_s` (the env's control step); slip checked every `check_s`. Ends at the stop,
    at `t_end_s`, or past `x_max_m` at a control step (the loop: :func:`_oracle_loop`).

    `actuator_faults` (`envs.physics.actuators.make_actuator_faults`: fault dicts or
    ActuatorFault): the commands pass through them each control step as in the env
    (`apply_actuator_faults`), and the law knows them (:func:`drive_effects`)."""
    faults = AC.make_actuator_faults(list(actuator_faults))
    AF = np.zeros((AC.MAX_ACTUATOR_FAULTS, AC.ASTRIDE))
    AC.pack_actuator_faults(faults, AF)
    p = pack(params)
    h = float(params.numerics.dt_s)
    n = max(1, int(round(check_s / h)))
    n_sub = max(1, int(round(dt_s / (n * h))))
    s = M.initial_state(p, speed_m_s)
    mag = np.full(4, 1.0 if device else 0.0)
    stopped, x, max_slip, t, locked = _oracle_loop(s, p, mag, h, n, n_sub, float(t_end_s),
                                                   float(x_max_m), float(slip_cap),
                                                   float(margin), float(max_torque_nm), AF)
    return OracleRun(bool(stopped), float(x), float(max_slip), float(t), bool(locked))


@nb.njit(cache=True, nogil=True)  # nogil: the training runs it beside the env's own steps
def _oracle_loop(s: np.ndarray, p: np.ndarray, mag: np.ndarray, h: float, n: int, n_sub: int,
                 t_end_s: float, x_max_m: float, slip_cap: float, margin: float,
                 max_torque_nm: float, AF: np.ndarray) -> tuple[bool, float, float, float, bool]:
    """The oracle's run from state `s` (advanced in place): the torque of
    :func:`oracle_torque_drives` (capped at `max_torque_nm`) every `n_sub` checks of `n`
    steps `h`, through the packed actuator faults `AF` (updated in place) -> (stopped,
    distance m, largest slip at the checks, time s, locked at a check)."""
    work, peak = np.zeros(1), np.zeros(4)
    m = np.empty(NM)
    tq = np.zeros(2)
    M_ach, mag_ach = np.zeros(2), np.zeros(4)
    share, rise, release = np.ones(2), np.zeros(2), np.zeros(2)
    t, max_slip, locked = 0.0, 0.0, False
    dt = n_sub * n * h
    while t < t_end_s - 1e-9:
        drive_effects(t, AF, p, share, rise, release)
        oracle_torque_drives(s, p, slip_cap, margin, max_torque_nm, tq, dt, share, rise, release)
        AC.apply_actuator_faults(t, dt, tq, mag, AF, M_ach, mag_ach)
        for _ in range(n_sub):
            taken = advance(s, M_ach, mag_ach, p, h, n, work, peak)
            t += taken
            measure(s, M_ach, mag_ach, p, m)
            max_slip = max(max_slip, m[_SLIP:_SLIP + 4].max())
            locked = locked or any_locked(m)
            if taken < n * h - 1e-12:
                return True, m[_X], max_slip, t, locked
        if m[_X] > x_max_m:
            break
    return False, m[_X], max_slip, t, locked


@nb.njit(cache=True)
def any_locked(m: np.ndarray) -> bool:
    """Whether any wheel of a measurement vector is locked (envs.rules.is_locked)."""
    for k in range(4):
        if is_locked(m[_SLIP + k], m[_PEAK + k], m[_WSPEED + k], m[_WV + k]):
            return True
    return False
