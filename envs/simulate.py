"""`simulate(scenario, controller, t_end)`: one braking run over the full model.

The controller is sampled every `dt_ctrl` seconds (zero-order hold); the physics runs
underneath on the fast kernel or on the solve_ivp reference, through a
:class:`envs.physics.batch.TrainBatch` of one train. The trajectory holds time and the
named measurements (:mod:`envs.physics.measure`) of every sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from .physics.batch import TrainBatch
from .physics.measure import MI, NM
from .physics.params import TrainParams
from .rules import BRAKING_PATH_LIMIT_M, lock_flags
from .scenarios import Scenario, make_scenario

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

    def __repr__(self) -> str:
        return f"FixedProgram({self.torque_nm!r}, magnet={self.magnet})"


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


#: the paper's two braking programs, by the name of its run (section 4 of the paper)
PAPER_PROGRAMS: dict[str, FixedProgram] = {
    "paper-stage1": FixedProgram(1147.0, magnet=False),  # motor braking, rising to 1147 N m
    "paper-stage2": FixedProgram(1147.0, magnet=True),  # the same with the device lowered
}


def _four(meas: np.ndarray, name: str) -> np.ndarray:
    i = MI[name]
    return meas[..., i:i + 4].copy()


def measurements(meas: np.ndarray) -> dict[str, Any]:
    """The paper's measured quantities from a measurement vector, as controllers read them."""
    return {
        "v": float(meas[MI["v"]]), "x": float(meas[MI["x"]]), "accel": float(meas[MI["accel"]]),
        "slip": _four(meas, "slip_11"), "N": _four(meas, "load_11"), "F": _four(meas, "force_11"),
        "torque": meas[MI["torque_1"]:MI["torque_1"] + 2].copy(),
        "lam": _four(meas, "lowering_11"), "Z": _four(meas, "on_rail_11"),
    }


@dataclass
class Trajectory:
    """A braking run sampled every `dt_out` s; arrays have one row per sample."""

    scenario: Scenario
    t: np.ndarray
    meas: np.ndarray  # (samples, NM) named measurements, envs.physics.measure.MI
    torque_cmd: np.ndarray  # commanded torque per wheel, axle 1 and 2, N m
    stopped: bool
    stop_time_s: float | None
    work_nc_j: float  # work of all non-conservative and external forces
    energy_j: tuple[float, float]  # mechanical energy at the start and at the end
    peak_force_n: np.ndarray  # largest braking force per wheel over the run (every step)
    states: np.ndarray  # raw model states (layout private to envs.physics), for validation
    extra: dict[str, Any] = field(default_factory=dict)

    def series(self, name: str) -> np.ndarray:
        """One named measurement over the run."""
        return self.meas[:, MI[name]]

    v = property(lambda self: self.series("v"))
    x = property(lambda self: self.series("x"))
    slip = property(lambda self: _four(self.meas, "slip_11"))  # eps_in, relative slip
    N = property(lambda self: _four(self.meas, "load_11"))  # N_in, normal rail reaction, N
    F = property(lambda self: _four(self.meas, "force_11"))  # F_in, braking force, N
    torque = property(lambda self: self.meas[:, MI["torque_1"]:MI["torque_1"] + 2].copy())
    Z = property(lambda self: _four(self.meas, "on_rail_11"))  # section on the rail (1)
    lam = property(lambda self: _four(self.meas, "lowering_11"))  # lowering progress

    @property
    def locked(self) -> np.ndarray:
        """(samples, 4): each wheel locked by the rule of envs.rules.is_locked."""
        m = self.meas
        return lock_flags(_four(m, "slip_11"), _four(m, "peak_slip_11"),
                          _four(m, "wheel_speed_11"), _four(m, "wheel_v_11"))

    def summary(self) -> dict[str, Any]:
        """The figures `minebrake simulate --json` prints."""
        dist = float(self.x[-1])
        max_slip = float(np.max(self.slip))
        return {
            "scenario": self.scenario.name,
            "stopped": bool(self.stopped),
            "stop_distance_m": dist if self.stopped else None,
            "distance_m": dist,
            "stop_time_s": self.stop_time_s,
            "within_limit": bool(self.stopped and dist <= BRAKING_PATH_LIMIT_M),
            "wheel_lock": bool(self.locked.any()),
            "max_slip": max_slip,
            "peak_braking_force_n": float(self.peak_force_n[0]),
            # the four wheel loads (11, 12, 21, 22) when the total braking force peaked
            "wheel_loads_n": [float(n) for n in self.N[int(np.argmax(self.F.sum(axis=1)))]],
            "final_braking_force_n": float(self.F[-1, 0]),
            "wheel_load_n": float(self.N[-1, 0]),
            "max_wheel_load_n": float(np.max(self.N[:, 0])),
            "final_speed_m_s": float(self.v[-1]),
        }


def _check_run(t_end: float, dt_ctrl: float, dt_out: float, max_distance_m: float,
               integrator: str) -> None:
    for name, value in (("t_end", t_end), ("dt_ctrl", dt_ctrl), ("dt_out", dt_out),
                        ("max_distance_m", max_distance_m)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    if integrator not in ("fast", "reference"):
        raise ValueError(f"integrator must be 'fast' or 'reference', got {integrator!r}")


def simulate(scenario: Scenario | str | Mapping[str, Any] | None = None,
             controller: Controller | None = None, t_end: float = 60.0, *,
             integrator: str = "fast", dt_ctrl: float = 0.1, dt_out: float = 0.01,
             params: TrainParams | None = None, max_distance_m: float = 150.0,
             rtol: float = 1e-8, atol: float = 1e-9) -> Trajectory:
    """Run one braking scenario until the train stops, `t_end`, or `max_distance_m`.

    controller: called every `dt_ctrl` s with (t, measurements), e.g. a FixedProgram;
    None takes the paper's program for "paper-stage1" / "paper-stage2" (PAPER_PROGRAMS).
    integrator: ``"fast"`` (compiled kernel) or ``"reference"`` (solve_ivp Radau with
    `rtol`, `atol`).
    """
    sc = scenario if isinstance(scenario, Scenario) else make_scenario(scenario)
    _check_run(t_end, dt_ctrl, dt_out, max_distance_m, integrator)
    if controller is None:
        if sc.name not in PAPER_PROGRAMS:
            raise ValueError(f"simulate() needs a controller for scenario {sc.name!r} "
                             f"(e.g. FixedProgram(torque_nm, magnet)); only "
                             f"{sorted(PAPER_PROGRAMS)} have a default program")
        controller = PAPER_PROGRAMS[sc.name]
    tp = sc.params(params)
    h = tp.numerics.dt_s
    n_out = max(1, int(round(dt_out / h)))
    n_per_ctrl = max(1, int(round(dt_ctrl / (n_out * h))))
    dt_out_eff = n_out * h
    batch = TrainBatch(1)
    batch.reset_row(0, TrainBatch.pack(tp), sc.speed_m_s)
    one = np.ones(1, dtype=np.bool_)
    batch.measure(one)
    e0 = batch.energy(0)
    peak = batch.peak_force[0]
    rows: list[tuple] = []

    def control(t_now: float) -> None:
        tq, mg = commands(*controller(t_now, measurements(batch.meas[0])))
        batch.torque_cmd[0] = tq
        batch.magnet_cmd[0] = mg if sc.device_available else 0.0

    def record(t_now: float, meas: np.ndarray, state: np.ndarray) -> None:
        rows.append((t_now, meas.copy(), batch.torque_cmd[0].copy(), state.copy()))
        np.maximum(peak, meas[MI["force_11"]:MI["force_11"] + 4], out=peak)

    t = 0.0
    control(t)
    batch.measure(one)  # with the first commands in effect
    record(0.0, batch.meas[0], batch.state(0))
    stopped = False
    t_ctrl = n_per_ctrl * dt_out_eff
    while t < t_end - 1e-9 and not stopped and batch.meas[0, MI["x"]] <= max_distance_m:
        if integrator == "fast":
            for _ in range(n_per_ctrl):
                batch.advance(one, h, n_out)
                taken = float(batch.t_taken[0])
                t += taken
                record(t, batch.meas[0], batch.state(0))
                if taken < dt_out_eff - 1e-12:
                    stopped = True
                    break
        else:
            grid = dt_out_eff * np.arange(1, n_per_ctrl + 1)
            taken, stopped, samples = batch.advance_reference(0, t_ctrl, rtol, atol, grid)
            for tj, mj, sj in samples:
                record(t + tj, mj, sj)
            t += taken
            if stopped:
                record(t, batch.meas[0], batch.state(0))
        if not stopped:
            control(t)
    cols = list(zip(*rows))
    return Trajectory(
        scenario=sc, t=np.array(cols[0]), meas=np.array(cols[1]).reshape(-1, NM),
        torque_cmd=np.array(cols[2]), stopped=stopped, stop_time_s=float(t) if stopped else None,
        work_nc_j=float(batch.work[0]), energy_j=(float(e0), batch.energy(0)),
        peak_force_n=peak.copy(), states=np.array(cols[3]),
    )
