"""Quick physical estimates over the packed parameters (no time stepping of the full model).

:func:`estimate_stop_distance` is the env's ``info["feasible_estimate"]``: a point-mass
braking path with the adhesion peak at the initial speed. It is an estimate, not the
oracle run that decides feasibility in the evaluation. It reads the base rail only
(``TrainParams.adhesion``, via ``peak_creep_force``): rail sections along the path
(``TrainParams.rail_sections``) are ignored, so a patch's effect is left to the oracle run.
"""

from __future__ import annotations

import math

import numba as nb

from .model import peak_creep_force
from .params import (P_F_m, P_I_g, P_I_w1, P_I_w2, P_M_max, P_N_F, P_cos_a, P_g, P_m_bz, P_m_c,
                     P_m_loco, P_m_w, P_r, P_rate_M, P_sin_a, P_t_low, P_tau_M, P_w_R, P_w_v,
                     P_w_x)


@nb.njit(cache=True)
def estimate_stop_distance(p, v0, max_torque, use_magnet):
    """Braking path (m) of a best-case fixed program: the torque at peak adhesion, magnet down.

    A point-mass model on the slope with the actuators' rate limit and lag and the
    magnet's lowering time; the adhesion peak is taken at the initial speed. Returns
    inf if even that cannot stop the train (or not within 400 m).
    """
    g = p[P_g]
    r = p[P_r]
    m = p[P_m_loco] + p[P_m_c]
    m_eff = m + (2.0 * (p[P_I_w1] + p[P_I_w2]) + 2.0 * p[P_I_g]) / (r * r)
    n_wheel = 0.25 * (p[P_m_bz] + 4.0 * p[P_m_w]) * g * p[P_cos_a]
    resist = p[P_m_c] * (p[P_w_v] + p[P_w_R]) + p[P_m_loco] * p[P_w_R] + 4.0 * p[P_w_x] * n_wheel
    drive = m * g * p[P_sin_a]
    cap = min(max_torque, p[P_M_max]) / r
    f0 = min(peak_creep_force(p, n_wheel, v0)[0], cap)
    f1 = min(peak_creep_force(p, n_wheel + p[P_N_F], v0)[0], cap) if use_magnet else f0
    t_mag = p[P_t_low]
    h = 0.01
    t, x, v = 0.0, 0.0, v0
    while v > 0.0:
        on = use_magnet and t >= t_mag
        f_target = f1 if on else f0
        tq = min(max(t - p[P_tau_M], 0.0) * p[P_rate_M], f_target * r)
        fb = 4.0 * tq / r + (4.0 * p[P_F_m] if on else 0.0)
        a = (drive - resist - fb) / m_eff
        if t > 30.0 and a >= 0.0:
            return math.inf
        v += a * h
        x += max(v, 0.0) * h
        t += h
        if x > 400.0:
            return math.inf
    return x
