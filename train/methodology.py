"""Train mass allowable for braking by the mine-haulage force balance (paper's ref. [8]).

The paper computes its Fig. 6 "according to methodology [8]" (SOU 10.1.001.85790.007,
Ukrainian mine locomotive haulage on 5..50 per mille); the standard's text was not
available, so the formula here is derived from the force balance of a train braking at
constant deceleration over the braking path (see ``docs/mass.md``):

    (1 + gamma) (m_l + Q) a = B + g (m_l w_l + Q w_c) / 1000 - g (m_l + Q) i / 1000,
    a = v0^2 / (2 (l_T - v0 t_p)),   B = min(psi sum_i (N_i + N_F), sum_i M_max / r) + n_s F_m

solved for the trailing mass  Q = (B - m_l D_l) / D_c,  D_x = (1 + gamma) a + g (i - w_x) / 1000.
With gamma = 0.075 it is the textbook form Q = 1000 P psi / (110 a + i - w) - P (P = m_l, t).
The paper's variants count only the adhesion gain of the device (extra wheel load N_F);
its pole-shoe friction F_m is a separate term (``pole_friction_n``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from dataclasses import replace as dc_replace
from typing import Any

import numpy as np

from envs.physics.model import peak_creep_force
from envs.physics.params import G0, RAIL_CONDITIONS, Adhesion, TrainParams, check_number, pack
from envs.rules import BRAKING_PATH_LIMIT_M, MAX_TORQUE_NM

#: (1 + gamma): rotating-mass factor of mine trains; 1000 (1 + gamma) / g = 110 in the
#: textbook form of the braking condition.
INERTIA_COEFF = 0.075

#: The methodology variants of Fig. 6 and what each counts.
VARIANTS = {
    "no-device": "motor braking, adhesion-limited at the static wheel loads",
    "device-adhesion": "with the device, adhesion gain only (extra wheel load N_F): the paper's variant",
    "device-full": "with the device, adhesion gain plus the pole-shoe friction n_s F_m",
}


@dataclass(frozen=True)
class MethodologyResult:
    """One evaluation of the braking condition; forces in N, masses in t."""

    slope_permille: float
    allowable_mass_t: float  # Q, trailing mass (0 when the locomotive alone cannot stop in l_T)
    raw_mass_t: float  # Q before the clip at 0 (negative: the locomotive alone is too heavy)
    total_mass_t: float  # m_l + Q
    decel_m_s2: float  # a, the deceleration needed to stop from v0 within the path
    adhesion_force_n: float  # psi sum (N_i + N_F)
    torque_force_n: float  # sum M_max / r
    pole_friction_n: float  # n_s F_m (0 unless counted)
    braking_force_n: float  # B
    limited_by: str  # "adhesion" or "torque"
    psi: float
    inputs: dict[str, float]

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _num(name: str, value: Any, lo: float | None = None, strict: bool = False) -> float:
    return check_number(name, value, lo, strict_lo=strict)


def methodology_mass(slope_permille: float, *, psi: float, speed_m_s: float = 3.0,
                     path_m: float = BRAKING_PATH_LIMIT_M, loco_mass_t: float = 4 * 25000.0 / G0 / 1000,
                     n_wheels: int = 4, extra_wheel_load_n: float = 0.0, pole_friction_n: float = 0.0,
                     car_resistance_n_kn: float = 0.07 / G0 * 1000.0, loco_resistance_n_kn: float = 7.0,
                     inertia_coeff: float = INERTIA_COEFF, prep_time_s: float = 0.0,
                     max_torque_nm: float = MAX_TORQUE_NM, wheel_radius_m: float = 0.26,
                     g: float = G0) -> MethodologyResult:
    """The largest trailing mass Q (t) that the braking force stops from `speed_m_s` within
    `path_m` on a downhill `slope_permille`, by the constant-deceleration force balance.

    psi: wheel-rail adhesion coefficient; extra_wheel_load_n: N_F per wheel from the device;
    pole_friction_n: total pole-shoe friction of the device counted as braking force (N);
    resistances in N/kN (= per mille); prep_time_s: brake preparation time run at v0.
    """
    i = _num("slope_permille", slope_permille, 0.0)
    psi = _num("psi", psi, 0.0, strict=True)
    v0 = _num("speed_m_s", speed_m_s, 0.0, strict=True)
    path = _num("path_m", path_m, 0.0, strict=True)
    m_l = _num("loco_mass_t", loco_mass_t, 0.0, strict=True) * 1000.0
    if isinstance(n_wheels, bool) or not isinstance(n_wheels, (int, np.integer)) or n_wheels < 1:
        raise ValueError(f"n_wheels must be a positive integer, got {n_wheels!r}")
    n_f = _num("extra_wheel_load_n", extra_wheel_load_n, 0.0)
    f_pole = _num("pole_friction_n", pole_friction_n, 0.0)
    w_c = _num("car_resistance_n_kn", car_resistance_n_kn, 0.0)
    w_l = _num("loco_resistance_n_kn", loco_resistance_n_kn, 0.0)
    gamma = _num("inertia_coeff", inertia_coeff, 0.0)
    t_p = _num("prep_time_s", prep_time_s, 0.0)
    m_max = _num("max_torque_nm", max_torque_nm, 0.0, strict=True)
    r = _num("wheel_radius_m", wheel_radius_m, 0.0, strict=True)
    g = _num("g", g, 0.0, strict=True)
    l_eff = path - v0 * t_p
    if l_eff <= 0.0:
        raise ValueError(f"the preparation path v0 t_p = {v0 * t_p:.3g} m uses up the braking path {path} m")
    a = v0 * v0 / (2.0 * l_eff)
    cos_a = 1.0 / math.sqrt(1.0 + (i * 1e-3) ** 2)
    wheel_load = m_l * g * cos_a / n_wheels
    f_adh = psi * n_wheels * (wheel_load + n_f)
    f_tq = n_wheels * m_max / r
    limited_by = "adhesion" if f_adh <= f_tq else "torque"
    b = min(f_adh, f_tq) + f_pole
    d_c = (1.0 + gamma) * a + g * (i - w_c) * 1e-3
    d_l = (1.0 + gamma) * a + g * (i - w_l) * 1e-3
    if d_c <= 0.0:
        raise ValueError(f"running resistance {w_c} N/kN alone stops the cars on {i} per mille "
                         "at this deceleration: the braking condition sets no mass limit")
    q = (b - m_l * d_l) / d_c / 1000.0
    inputs = dict(speed_m_s=v0, path_m=path, loco_mass_t=m_l / 1000.0, n_wheels=float(n_wheels),
                  wheel_load_n=wheel_load, extra_wheel_load_n=n_f, car_resistance_n_kn=w_c,
                  loco_resistance_n_kn=w_l, inertia_coeff=gamma, prep_time_s=t_p,
                  max_torque_nm=m_max, wheel_radius_m=r, g=g)
    return MethodologyResult(
        slope_permille=i, allowable_mass_t=max(q, 0.0), raw_mass_t=q,
        total_mass_t=max(q, 0.0) + m_l / 1000.0, decel_m_s2=a, adhesion_force_n=f_adh,
        torque_force_n=f_tq, pole_friction_n=f_pole, braking_force_n=b, limited_by=limited_by,
        psi=psi, inputs=inputs)


def rail_adhesion(rail: str | Adhesion) -> Adhesion:
    if isinstance(rail, Adhesion):
        return rail
    if not isinstance(rail, str) or rail not in RAIL_CONDITIONS:
        raise ValueError(f"unknown rail condition {rail!r}; known: {sorted(RAIL_CONDITIONS)}")
    return RAIL_CONDITIONS[rail]


def peak_adhesion(rail: str | Adhesion = "dirty", wheel_load_n: float = 25000.0,
                  speed_m_s: float = 3.0, params: TrainParams | None = None) -> float:
    """psi: the peak of the simulator's Polach creep curve F(u)/N at this load and speed
    (dirty rail, 25 kN, 3 m/s: 4450 N, psi = 0.178, the paper's Fig. 3d)."""
    q = _num("wheel_load_n", wheel_load_n, 0.0, strict=True)
    v = _num("speed_m_s", speed_m_s, 0.0, strict=True)
    p = pack(dc_replace(params or TrainParams(), adhesion=rail_adhesion(rail)))
    return float(peak_creep_force(p, q, v)[0] / q)


def model_constants(params: TrainParams | None = None) -> dict[str, float]:
    """The methodology's constants taken from the simulator's parameters (one source of truth)."""
    tp = params or TrainParams()
    return dict(
        loco_mass_t=tp.loco.mass_kg / 1000.0,
        n_wheels=4,
        car_resistance_n_kn=tp.cars.running_resistance / G0 * 1000.0,
        loco_resistance_n_kn=tp.loco.rolling_resistance * 1000.0,
        max_torque_nm=MAX_TORQUE_NM,  # the controllers' torque range, as best-fixed and the env
        wheel_radius_m=tp.loco.wheel_radius_m,
        extra_wheel_load_n=tp.magnet.extra_wheel_load_n,
        pole_friction_n=4 * tp.magnet.friction_force_n,
    )


def methodology_variants(slope_permille: float, rail: str | Adhesion = "dirty", speed_m_s: float = 3.0,
                         params: TrainParams | None = None, psi: float | None = None,
                         **overrides: Any) -> dict[str, MethodologyResult]:
    """The three variants of :data:`VARIANTS` with the simulator's constants; psi defaults to
    the peak adhesion of `rail` at the static wheel load and `speed_m_s`."""
    tp = params or TrainParams()
    c = model_constants(tp)
    if psi is None:
        psi = peak_adhesion(rail, tp.loco.static_wheel_load_n, speed_m_s, tp)
    n_f, f_pole = c.pop("extra_wheel_load_n"), c.pop("pole_friction_n")
    c.update(overrides)
    kw = dict(c, psi=psi, speed_m_s=speed_m_s)
    return {
        "no-device": methodology_mass(slope_permille, **kw),
        "device-adhesion": methodology_mass(slope_permille, extra_wheel_load_n=n_f, **kw),
        "device-full": methodology_mass(slope_permille, extra_wheel_load_n=n_f, pole_friction_n=f_pole, **kw),
    }
