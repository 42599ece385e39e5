"""The domain rules of minebrake, in one place: the 40 m limit, lock-up and success.

Every caller (the env's reward and termination, the evaluation, the baselines, the
allowable-mass search, the reproduction, the simulator's summary) uses these; none writes
them again. The rule functions are compiled, so the env's compiled post-step calls the
same code as Python callers, and so do the compiled runs of ``envs.physics.runs`` (this
module imports nothing from the rest of ``envs``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

#: mine safety standard (SOU 10.1.001.85790.007): a freight train stops within 40 m, m
BRAKING_PATH_LIMIT_M = 40.0
#: a wheel counts as locked while its relative slip (v - omega r) / V exceeds this, past
#: its adhesion peak (see is_locked)
LOCK_SLIP = 0.5
#: past the peak means a relative slip above this multiple of the slip at the adhesion peak
PEAK_MARGIN = 1.5
#: a wheel whose circumference turns slower than this has stopped turning, m/s (a locked
#: wheel still creeps at 0.02-0.03 m/s through the regularised brake torques, docs/model.md)
STOPPED_WHEEL_M_S = 0.045
#: the stopped-wheel rule needs the wheel to move along the rail faster than this, m/s:
#: below it a wheel held at its peak on a wet rail turns as slowly as a locked one
MOVING_M_S = 0.2
#: the torque range of every controller (env action +1, baselines, searches, methodology),
#: N m per wheel; the drive itself could give 2500 (Actuators.max_torque_nm)
MAX_TORQUE_NM = 2000.0


@nb.njit(cache=True)
def is_locked(slip: float, peak_slip: float, wheel_speed_m_s: float, wheel_v_m_s: float) -> bool:
    """Whether a wheel is locked, at any speed.

    A wheel that has stopped turning (circumferential speed under STOPPED_WHEEL_M_S) while
    it moves along the rail faster than MOVING_M_S is always locked. Otherwise it is locked
    when its relative slip exceeds LOCK_SLIP and lies past its adhesion peak, by PEAK_MARGIN
    times the peak's slip (the measurement ``peak_slip_<w>``). A wheel held at its peak is
    never locked, even at low speed, where the peak moves to large relative slips.
    """
    if wheel_v_m_s > MOVING_M_S and wheel_speed_m_s < STOPPED_WHEEL_M_S:
        return True
    return slip > LOCK_SLIP and slip > PEAK_MARGIN * peak_slip


@nb.njit(cache=True)
def lock_flags(slip: np.ndarray, peak_slip: np.ndarray, wheel_speed: np.ndarray,
               wheel_v: np.ndarray) -> np.ndarray:
    """:func:`is_locked` over arrays of shape (samples, 4)."""
    out = np.zeros(slip.shape, dtype=np.bool_)
    for i in range(slip.shape[0]):
        for k in range(slip.shape[1]):
            out[i, k] = is_locked(slip[i, k], peak_slip[i, k], wheel_speed[i, k], wheel_v[i, k])
    return out


@nb.njit(cache=True)
def is_success(stopped: bool, distance_m: float, locked_ever: bool) -> bool:
    """A braking run succeeds when the train stopped within 40 m and no wheel ever locked."""
    return stopped and distance_m <= BRAKING_PATH_LIMIT_M and not locked_ever
