"""`simulate(scenario, controller, t_end)`: one braking run over the full model.

The controller is sampled every `dt_ctrl` seconds (zero-order hold); the physics runs
underneath on the fast kernel or on the solve_ivp reference. The trajectory holds time,
all states and the paper's measured quantities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from .physics import model as M
from .physics.integrators import advance, reference_segment
from .physics.params import TrainParams, pack
from .scenarios import BRAKING_PATH_LIMIT_M, Scenario, make_scenario

LOCK_SLIP = 0.5  # a wheel counts as locked while its relative slip exceeds this

#: A controller maps (time s, measurements) to (torque per wheel N m: scalar or per axle,
#: magnet command: bool or per section).
Controller = Callable[[float, Mapping[str, Any]], tuple[Any, Any]]


class FixedProgram:
    """Constant torque command per wheel and a constant magnet command (the paper's runs)."""

    def __init__(self, torque_nm: float, magnet: bool = False) -> None:
        self.torque_nm = check_torque(torque_nm)
        self.magnet = bool(magnet)

    def __call__(self, t: float, meas: Mapping[str, Any]) -> tuple[float, bool]:
        return self.torque_nm, self.magnet


def check_torque(value: Any) -> float | np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"braking torque must be finite, got {value!r}")
    if np.any(arr < 0):
        raise ValueError(f"braking torque must be >= 0 N m, got {value!r}")
    return float(arr) if arr.ndim == 0 else arr


def commands(torque: Any, magnet: Any) -> tuple[np.ndarray, np.ndarray]:
    """Normalise a controller's output to (per-axle torque[2], per-section magnet[4])."""
    tq = np.broadcast_to(np.asarray(check_torque(torque), dtype=float), (2,)).astype(float)
    mg = np.asarray(magnet)
    if mg.dtype == object or not np.all(np.isfinite(mg.astype(float))):
        raise ValueError(f"magnet command must be finite, got {magnet!r}")
    mg = np.broadcast_to(mg.astype(float), (4,)).astype(float)
    return tq, np.where(mg > 0.0, 1.0, 0.0)


def measurements(s: np.ndarray, tq: np.ndarray, mg: np.ndarray, p: np.ndarray,
                 aux: np.ndarray | None = None) -> dict[str, Any]:
    """The paper's measured quantities at state `s` (relative slip, rail reaction, braking force...)."""
    acc = np.empty(M.NQ)
    act = np.empty(6)
    aux = np.empty(M.NA) if aux is None else aux
    M.evaluate(s, tq, mg, p, acc, act, aux)
    return {
        "v": float(s[M.NQ + M.IX]),
        "x": float(s[M.IX]),
        "accel": float(acc[M.IX]),
        "slip": aux[M.A_SLIP:M.A_SLIP + 4].copy(),
        "N": aux[M.A_N:M.A_N + 4].copy(),
        "F": aux[M.A_F:M.A_F + 4].copy(),
        "torque": s[M.IM:M.IM + 2].copy(),
        "lam": s[M.ILAM:M.ILAM + 4].copy(),
        "Z": aux[M.A_Z:M.A_Z + 4].copy(),
    }


@dataclass
class Trajectory:
    """A braking run sampled every `dt_out` s; arrays have one row per sample."""

    scenario: Scenario
    t: np.ndarray
    states: np.ndarray
    slip: np.ndarray  # eps_in, relative slip per wheel
    N: np.ndarray  # N_in, normal rail reaction per wheel, N
    F: np.ndarray  # F_in, braking force per wheel, N
    torque: np.ndarray  # actual braking torque per wheel, axle 1 and 2, N m
    torque_cmd: np.ndarray  # commanded torque per wheel, axle 1 and 2, N m
    Z: np.ndarray  # magnet section on the rail (1) or not (0)
    lam: np.ndarray  # magnet lowering progress
    stopped: bool
    stop_time_s: float | None
    work_nc_j: float  # work of all non-conservative and external forces
    energy_j: tuple[float, float]  # mechanical energy at the start and at the end
    peak_force_n: np.ndarray  # largest braking force per wheel over the run (every step)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def v(self) -> np.ndarray:
        return self.states[:, M.NQ + M.IX]

    @property
    def x(self) -> np.ndarray:
        return self.states[:, M.IX]

    def summary(self) -> dict[str, Any]:
        """The figures `minebrake simulate --json` prints."""
        dist = float(self.x[-1])
        return {
            "scenario": self.scenario.name,
            "stopped": bool(self.stopped),
            "stop_distance_m": dist if self.stopped else None,
            "distance_m": dist,
            "stop_time_s": self.stop_time_s,
            "within_limit": bool(self.stopped and dist <= BRAKING_PATH_LIMIT_M),
            "wheel_lock": bool(np.max(self.slip) > LOCK_SLIP),
            "max_slip": float(np.max(self.slip)),
            "peak_braking_force_n": float(self.peak_force_n[0]),
            "final_braking_force_n": float(self.F[-1, 0]),
            "wheel_load_n": float(self.N[-1, 0]),
            "max_wheel_load_n": float(np.max(self.N[:, 0])),
            "final_speed_m_s": float(self.v[-1]),
        }


def simulate(scenario: Scenario | str | Mapping[str, Any] | None = None,
             controller: Controller | None = None, t_end: float = 60.0, *,
             integrator: str = "fast", dt_ctrl: float = 0.1, dt_out: float = 0.01,
             params: TrainParams | None = None, max_distance_m: float = 150.0,
             rtol: float = 1e-8, atol: float = 1e-9) -> Trajectory:
    """Run one braking scenario until the train stops, `t_end`, or `max_distance_m`.

    controller: called every `dt_ctrl` s with (t, measurements); default: the scenario's
    fixed program (``torque_nm``, ``magnet``). integrator: ``"fast"`` (compiled kernel) or
    ``"reference"`` (solve_ivp Radau with `rtol`, `atol`).
    """
    sc = scenario if isinstance(scenario, Scenario) else make_scenario(scenario)
    for name, value in (("t_end", t_end), ("dt_ctrl", dt_ctrl), ("dt_out", dt_out),
                        ("max_distance_m", max_distance_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    if integrator not in ("fast", "reference"):
        raise ValueError(f"integrator must be 'fast' or 'reference', got {integrator!r}")
    tp = sc.params(params)
    p = pack(tp)
    h = tp.numerics.dt_s
    n_out = max(1, int(round(dt_out / h)))
    n_per_ctrl = max(1, int(round(dt_ctrl / (n_out * h))))
    dt_out_eff = n_out * h
    if controller is None:
        controller = FixedProgram(sc.torque_nm, sc.magnet)
    s = M.initial_state(p, sc.speed_m_s)
    e0 = M.mechanical_energy(s, p)
    work = np.zeros(1)
    peak = np.zeros(4)
    aux = np.empty(M.NA)
    rows: list[tuple] = []

    def control(t_now: float, tq_prev: np.ndarray, mg_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tq, mg = commands(*controller(t_now, measurements(s, tq_prev, mg_prev, p, aux)))
        return tq, (mg if sc.device_available else np.zeros(4))

    def record(t_now: float, state: np.ndarray) -> None:
        meas = measurements(state, tq, mg, p, aux)
        rows.append((t_now, state.copy(), meas["slip"], meas["N"], meas["F"], meas["torque"],
                     tq.copy(), meas["Z"], meas["lam"]))
        np.maximum(peak, meas["F"], out=peak)

    t = 0.0
    tq, mg = control(t, np.zeros(2), np.zeros(4))
    record(0.0, s)
    stopped = False
    t_ctrl = n_per_ctrl * dt_out_eff
    while t < t_end - 1e-9 and not stopped and s[M.IX] <= max_distance_m:
        if integrator == "fast":
            for _ in range(n_per_ctrl):
                taken = advance(s, tq, mg, p, h, n_out, work, peak)
                t += taken
                record(t, s)
                if taken < dt_out_eff - 1e-12:
                    stopped = True
                    break
        else:
            grid = dt_out_eff * np.arange(1, n_per_ctrl + 1)
            s, w, taken, stopped, samples = reference_segment(
                s, tq, mg, p, t_ctrl, rtol, atol, t_eval=grid)
            work[0] += w
            for tj, sj in samples:
                record(t + tj, sj)
            t += taken
            if stopped:
                record(t, s)
        if not stopped:
            tq, mg = control(t, tq, mg)
    stop_time = float(t) if stopped else None
    cols = list(zip(*rows))
    return Trajectory(
        scenario=sc, t=np.array(cols[0]), states=np.array(cols[1]), slip=np.array(cols[2]),
        N=np.array(cols[3]), F=np.array(cols[4]), torque=np.array(cols[5]),
        torque_cmd=np.array(cols[6]), Z=np.array(cols[7]), lam=np.array(cols[8]),
        stopped=stopped, stop_time_s=stop_time, work_nc_j=float(work[0]),
        energy_j=(float(e0), float(M.mechanical_energy(s, p))), peak_force_n=peak,
    )
