"""Reproduce the paper's Figs. 3-6 from the simulator, and a report beside the paper's numbers.

* Fig. 3 / Fig. 4: the six panels (torque, rail reaction, relative slip, braking force,
  velocity, braking path) of ``paper-stage1`` (motor braking) / ``paper-stage2`` (device).
* Fig. 5: braking force on a wheel against a constant braking torque, each point one
  simulation of the paper's train (58 t, 35 per mille, dirty rail, 3 m/s), for mode 1
  (motor braking) and mode 2 (with the device); adhesion limits psi N, the lock-up points
  and the largest safe torque of each mode (paper: +15 %).
* Fig. 6: train mass allowable for braking against slope: the methodology's variants
  (`train.methodology`) and the simulated ones (`train.mass`, bisection over the model).

Every file is written atomically (a temporary file in the same folder, then os.replace).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from agents.baselines import best_fixed_torque, fixed_run
from envs.rules import BRAKING_PATH_LIMIT_M
from envs.scenarios import make_scenario
from envs.simulate import PAPER_PROGRAMS, FixedProgram, Trajectory, simulate

from .files import atomic_savefig, atomic_write
from .mass import allowable_mass
from .methodology import methodology_variants, peak_adhesion
from .sweep import mass_sweep

#: The paper's numbers (Sect. 3, Figs. 3-6, conclusions).
PAPER = {
    "stage1": {"wheel_load_n": 25000.0, "torque_nm": 1147.0, "peak_force_n": 4450.0,
               "rise_time_s": 2.0, "locked_force_n": 1640.0, "slip_locked": 1.0},
    "stage2": {"wheel_load_n": 29000.0, "extra_load_n": 4000.0, "slip": 0.008,
               "force_n": 4200.0, "stop_distance_m": 30.0},
    "safe_torque_rise_pct": 15.0,
    # slope (per mille): (mass increment t, relative increment %) with the device
    "mass_increment": {10.0: (22.0, 16.0), 30.0: (10.0, 24.0), 40.0: (7.0, 29.0)},
}
FIG6_SLOPES = tuple(float(s) for s in range(5, 55, 5))
FIG5_TORQUES = tuple(float(t) for t in np.arange(200.0, 2001.0, 100.0))
SIM_VARIANTS = ("best-fixed", "best-fixed+load", "best-fixed+magnet")
SIM_LABELS = {
    "best-fixed": "simulation: best fixed torque, no device",
    "best-fixed+load": "simulation: device, extra wheel load only (pole friction off)",
    "best-fixed+magnet": "simulation: device (extra load + pole friction)",
}
METH_LABELS = {
    "no-device": "methodology: no device",
    "device-adhesion": "methodology: device, adhesion gain only (paper)",
    "device-full": "methodology: device + pole friction",
}


# ---------------------------------------------------------------------------
# atomic output
# ---------------------------------------------------------------------------
def write_text(path: Path, text: str) -> None:
    atomic_write(path, text)


def save_figure(fig: Any, path: Path) -> None:
    atomic_savefig(fig, path, dpi=110)


def _figure(*args: Any, **kwargs: Any) -> Any:
    from matplotlib.figure import Figure  # Agg canvas: headless, no pyplot state

    return Figure(*args, **kwargs)


# ---------------------------------------------------------------------------
# Figs. 3 and 4: the six panels
# ---------------------------------------------------------------------------
def six_panels(tr: Trajectory, title: str) -> Any:
    """The paper's six panels of one braking run, wheel 11 highlighted."""
    fig = _figure(figsize=(11, 8.5))
    axs = fig.subplots(3, 2).ravel()
    t = tr.t
    panels = [
        ("a - braking torque on a wheel, N m", [tr.torque[:, 0], tr.torque_cmd[:, 0]], ["M_s11 actual", "command"]),
        ("b - rail reaction under a wheel, N", [tr.N[:, 0], tr.N[:, 2]], ["N_11", "N_21"]),
        ("c - relative wheel slip", [tr.slip[:, 0], tr.slip[:, 2]], ["eps_11", "eps_21"]),
        ("d - braking force on a wheel, N", [tr.F[:, 0], tr.F[:, 2]], ["F_11", "F_21"]),
        ("e - locomotive velocity, m/s", [tr.v], ["v"]),
        ("f - braking path, m", [tr.x], ["x"]),
    ]
    for ax, (name, ys, labels) in zip(axs, panels):
        for j, (y, lab) in enumerate(zip(ys, labels)):
            ax.plot(t, y, lw=1.6 if j == 0 else 1.0, ls="-" if j == 0 else "--", label=lab)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("t, s")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axs[5].axhline(BRAKING_PATH_LIMIT_M, color="r", lw=1, ls=":", label="40 m limit")
    axs[5].legend(fontsize=8, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


#: where a stage run ends if the train has not stopped: s, m
STAGE_END_S, STAGE_MAX_DISTANCE_M = 30.0, 100.0


def stage_run(name: str, load_transfer: bool = False) -> Trajectory:
    """The paper's stage run (``paper-stage1`` / ``paper-stage2``): its fixed program
    (`envs.simulate.PAPER_PROGRAMS`), until the stop or 30 s / 100 m; the paper's model
    (no load transfer between the axles) unless `load_transfer`."""
    return simulate(make_scenario(name, load_transfer=load_transfer), PAPER_PROGRAMS[name],
                    t_end=STAGE_END_S, max_distance_m=STAGE_MAX_DISTANCE_M)


def both_ways_table(runs: Mapping[tuple[str, bool], Trajectory]) -> list[str]:
    """Markdown rows: each stage without and with load transfer between the axles."""
    rows = ["| stage | load transfer | peak F_11 / F_21, N | wheel loads 11 / 21 at the peak, N "
            "| lock-up (first wheel, s) | braking path |", "|---|---|---|---|---|---|"]
    for (name, transfer), tr in runs.items():
        j = int(np.argmax(tr.F.sum(axis=1)))
        lk = tr.locked
        first = int(np.argmax(lk.any(axis=1))) if lk.any() else None
        lock = "-" if first is None else (f"wheel {('11', '12', '21', '22')[int(np.argmax(lk[first]))]}"
                                          f" at {tr.t[first]:.2f} s")
        path = (f"{tr.x[-1]:.1f} m, stopped" if tr.stopped else f"no stop ({tr.x[-1]:.0f} m in "
                f"{tr.t[-1]:.0f} s)")
        rows.append(f"| {name} | {'on' if transfer else 'off (the paper)'} | "
                    f"{np.max(tr.F[:, 0]):.0f} / {np.max(tr.F[:, 2]):.0f} | "
                    f"{tr.N[j, 0]:.0f} / {tr.N[j, 2]:.0f} | {lock} | {path} |")
    return rows


def stage_figures(tr: Trajectory) -> dict[str, float | None]:
    """The figures of a stage run that the paper quotes."""
    F, slip, t = tr.F[:, 0], tr.slip[:, 0], tr.t
    locked = tr.locked[:, 0]
    i_lock = int(np.argmax(locked)) if locked.any() else None
    i_peak = int(np.argmax(F[: i_lock + 1] if i_lock is not None else F))
    moving = tr.v > 0.1
    after = (t > t[i_lock] + 1.0) & moving if i_lock is not None else np.zeros_like(moving)
    steady = (tr.torque[:, 0] > 0.95 * tr.torque_cmd[:, 0]) & moving
    return {
        "wheel_load_start_n": float(tr.N[0, 0]),
        "wheel_load_braking_n": float(np.mean(tr.N[steady, 0])) if steady.any() else None,
        "peak_force_n": float(F[i_peak]),
        "peak_time_s": float(t[i_peak]),
        "lock_time_s": float(t[i_lock]) if i_lock is not None else None,
        "locked_force_n": float(np.mean(F[after])) if after.any() else None,
        "max_slip": float(np.max(slip)),
        "steady_slip": float(np.mean(slip[steady])) if steady.any() else None,
        "steady_force_n": float(np.mean(F[steady])) if steady.any() else None,
        "stopped": bool(tr.stopped),
        "distance_m": float(tr.x[-1]),
        "end_time_s": float(tr.t[-1]),
        "stop_time_s": tr.stop_time_s,
        "final_speed_m_s": float(tr.v[-1]),
    }


# ---------------------------------------------------------------------------
# Fig. 5: braking force against a constant braking torque
# ---------------------------------------------------------------------------
@dataclass
class Fig5Mode:
    magnet: bool
    torques: np.ndarray
    force: np.ndarray  # braking force on wheel 11 after the ramp (the sliding force if locked)
    locked: np.ndarray
    safe_torque_nm: float  # the largest torque without lock-up over the ramp + FIG5_HOLD_S
    lock_force_n: float  # the force at the lock-up point (peak of the run just above it)
    adhesion_limit_n: float  # psi N at the static wheel load (+ N_F in mode 2)


#: Fig. 5 judges lock-up over the torque ramp and this long after it, s
FIG5_HOLD_S = 3.0


def force_at_torque(torque: float, magnet: bool, base: str = "paper-stage1") -> tuple[float, bool, float]:
    """(force on wheel 11 after the torque ramp, locked?, peak force) at a constant torque.

    Lock-up from the one constant-torque run (`agents.baselines.fixed_run`) over the ramp
    + :data:`FIG5_HOLD_S`; the forces from a trajectory over the same time."""
    sc = make_scenario(base)
    ramp = torque / sc.params().actuators.torque_rate_nm_s
    tr = simulate(sc, FixedProgram(torque, magnet), t_end=ramp + FIG5_HOLD_S, max_distance_m=150.0)
    locked = fixed_run(sc, torque, magnet, hold_s=FIG5_HOLD_S).locked
    window = (tr.t >= tr.t[-1] - 0.5) & (tr.v > 0.1)
    if not window.any():
        window = tr.v > 0.1
    f = float(np.mean(tr.F[window, 0])) if window.any() else float(tr.F[-1, 0])
    return f, locked, float(tr.peak_force_n[0])


def fig5_mode(magnet: bool, torques: Sequence[float], base: str = "paper-stage1") -> Fig5Mode:
    """One mode of Fig. 5; the largest safe torque is the lock threshold
    (`agents.baselines.best_fixed_torque`, up to the actuator's limit) of the same runs
    (lock-up within the torque ramp + 3 s) that mark the plotted points."""
    sc = make_scenario(base)
    tp = sc.params()
    res = [force_at_torque(float(t), magnet, base) for t in torques]
    th = best_fixed_torque(sc, magnet, tp.actuators.max_torque_nm, hold_s=FIG5_HOLD_S)
    lock_at = th.lock_torque_nm if th.lock_torque_nm is not None else th.torque_nm
    lock_peak = force_at_torque(lock_at, magnet, base)[2]
    n = tp.loco.static_wheel_load_n + (tp.magnet.extra_wheel_load_n if magnet else 0.0)
    psi = peak_adhesion(sc.rail, n, sc.speed_m_s)
    return Fig5Mode(magnet, np.asarray(torques, float), np.array([r[0] for r in res]),
                    np.array([r[1] for r in res]), float(th.torque_nm), float(lock_peak), psi * n)


def critical_safe_torques(slope_permille: float = 35.0, rail: str = "dirty",
                          speed: float = 3.0) -> tuple[float, float, float, float]:
    """The best fixed torque (just below lock-up) of each mode at its allowable mass, i.e.
    for a train that just stops in 40 m: both modes then brake through the same kinematics
    (3 m/s to rest in 40 m). Returns (torque mode 1, mode 2, mass mode 1, mass mode 2)."""
    r1 = allowable_mass(slope_permille, rail, speed, "best-fixed")
    r2 = allowable_mass(slope_permille, rail, speed, "best-fixed+magnet")
    return float(r1.torque_nm), float(r2.torque_nm), r1.allowable_mass_t, r2.allowable_mass_t


def fig5_figure(modes: Sequence[Fig5Mode], critical: tuple[float, float, float, float] | None = None) -> Any:
    fig = _figure(figsize=(8, 5.5))
    ax = fig.subplots()
    for m, color in zip(modes, ("tab:blue", "tab:orange")):
        k = 2 if m.magnet else 1
        ax.plot(m.torques, m.force, "o-", color=color, ms=4,
                label=f"mode {k}: motor braking" + (" + device" if m.magnet else ""))
        ax.axhline(m.adhesion_limit_n, color=color, ls="--", lw=1,
                   label=f"line {k}: adhesion limit psi N = {m.adhesion_limit_n:.0f} N")
        ax.plot([m.safe_torque_nm], [m.lock_force_n], "D", color="k", ms=8)
        ax.annotate(f"adhesion loss M_s,max.{k} = {m.safe_torque_nm:.0f} N m", (m.safe_torque_nm, m.lock_force_n),
                    textcoords="offset points", xytext=(8, 6), fontsize=8)
    if len(modes) == 2:
        rise = 100.0 * (modes[1].safe_torque_nm / modes[0].safe_torque_nm - 1.0)
        extra = ""
        if critical is not None:
            extra = (f"\nat equal kinematics (each mode at its allowable mass): {critical[0]:.0f} -> "
                     f"{critical[1]:.0f} N m, +{100 * (critical[1] / critical[0] - 1):.1f} %")
        ax.set_title(f"braking force on a wheel vs braking torque (58 t, 35 per mille, dirty rail)\n"
                     f"largest safe torque on this train +{rise:.1f} % with the device (paper: +15 %){extra}",
                     fontsize=9)
    ax.set_xlabel("braking torque on a wheel M_s11, N m")
    ax.set_ylabel("braking force on a wheel F_11, N")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------
# Fig. 6: allowable mass against slope
# ---------------------------------------------------------------------------
def fig6_data(slopes: Sequence[float], rail: str = "dirty", speed: float = 3.0,
              workers: int | None = None, backend: str = "process") -> dict[str, dict[float, float]]:
    """{variant label: {slope: allowable mass t}} for the methodology and the simulation."""
    out: dict[str, dict[float, float]] = {}
    for s in slopes:
        for name, r in methodology_variants(s, rail, speed).items():
            out.setdefault(f"methodology:{name}", {})[float(s)] = r.allowable_mass_t
    rows = mass_sweep(list(SIM_VARIANTS), slopes, rail, speed, workers=workers, backend=backend)
    for r in rows:
        out.setdefault(r["policy"], {})[float(r["slope_permille"])] = r["allowable_mass_t"]
    return out


def paper_masses() -> dict[float, tuple[float, float]]:
    """The paper's masses implied by its increments: base = dm / (pct/100), device = base + dm."""
    return {s: (dm / (pct / 100.0), dm / (pct / 100.0) + dm) for s, (dm, pct) in PAPER["mass_increment"].items()}


def fig6_figure(data: dict[str, dict[float, float]]) -> Any:
    fig = _figure(figsize=(8.5, 5.5))
    ax = fig.subplots()
    styles = {
        "methodology:no-device": ("tab:blue", "--"), "methodology:device-adhesion": ("tab:green", "--"),
        "methodology:device-full": ("tab:red", "--"), "best-fixed": ("tab:blue", "-"),
        "best-fixed+load": ("tab:green", "-"), "best-fixed+magnet": ("tab:red", "-"),
    }
    for key, per in data.items():
        s = sorted(per)
        color, ls = styles.get(key, ("k", "-"))
        name = SIM_LABELS.get(key) or METH_LABELS.get(key.split(":", 1)[-1], key)
        ax.plot(s, [per[x] for x in s], ls=ls, color=color, marker="o" if ls == "-" else None, ms=4, label=name)
    pm = paper_masses()
    ss = sorted(pm)
    ax.plot(ss, [pm[s][0] for s in ss], "s", color="k", mfc="none", label="paper (implied), no device")
    ax.plot(ss, [pm[s][1] for s in ss], "s", color="k", label="paper (implied), with the device")
    ax.set_xlabel("track slope, per mille")
    ax.set_ylabel("train mass allowable for braking (trailing cars), t")
    ax.set_yscale("log")
    ax.set_title("train mass allowable for braking (40 m, 3 m/s, dirty rail)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------
# the whole reproduction
# ---------------------------------------------------------------------------
def _f(x: Any, fmt: str = ".0f") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return format(x, fmt)


def _gap(fig6: dict[str, dict[float, float]]) -> str:
    """The range of best-fixed / methodology:no-device - 1, in per cent, and the slopes."""
    a, b = fig6.get("best-fixed", {}), fig6.get("methodology:no-device", {})
    slopes = [s for s in a if s in b and b[s] > 0]
    g = [100 * (1 - a[s] / b[s]) for s in slopes]
    if not g:
        return "a few per cent"
    return f"{min(g):.0f}-{max(g):.0f} % (at {min(slopes):g}-{max(slopes):g} per mille)"


def report(s1: dict[str, Any], s2: dict[str, Any], modes: Sequence[Fig5Mode],
           critical: tuple[float, float, float, float], fig6: dict[str, dict[float, float]],
           files: Sequence[str], both_ways: Sequence[str] = ()) -> str:
    p1, p2 = PAPER["stage1"], PAPER["stage2"]
    rise = 100.0 * (modes[1].safe_torque_nm / modes[0].safe_torque_nm - 1.0)
    crise = 100.0 * (critical[1] / critical[0] - 1.0)
    L = ["# Reproduction of the paper's Figs. 3-6", "",
         "Generated by `minebrake reproduce` from the simulator (`envs.simulate`, fast kernel).",
         "Files: " + ", ".join(f"`{f}`" for f in files) + ".", "",
         "## Fig. 3 - stage 1, motor braking (58 t, 35 per mille, 3 m/s, dirty rail, 1147 N m)", "",
         "| quantity | paper | this model | cause of the difference |", "|---|---|---|---|",
         f"| rail reaction N_11 at the start, N | {p1['wheel_load_n']:.0f} | {_f(s1['wheel_load_start_n'])} | static load = quarter of the locomotive weight (parameter) |",
         f"| peak braking force F_11, N | {p1['peak_force_n']:.0f} | {_f(s1['peak_force_n'])} | creep-law peak fitted to the paper (4450 N at 25 kN); the dynamic load at the peak differs slightly |",
         f"| time to the peak, s | about {p1['rise_time_s']:.0f} | {_f(s1['peak_time_s'], '.2f')} | torque ramp 600 N m/s (set from Fig. 3a) |",
         f"| wheel locks | yes | {_f(s1['lock_time_s'] is not None)} (at {_f(s1['lock_time_s'], '.2f')} s) | - |",
         f"| braking force after the lock-up (mean from 1 s after it), N | {p1['locked_force_n']:.0f} | {_f(s1['locked_force_n'])} | Polach falling friction; the sliding force falls as the sliding speed grows (docs/validation.md) |",
         f"| braking path | well beyond 40 m | {_f(s1['distance_m'], '.1f')} m in {_f(s1['end_time_s'], '.0f')} s (the run ends at {STAGE_END_S:g} s or {STAGE_MAX_DISTANCE_M:g} m), stopped: {_f(s1['stopped'])} | - |",
         "", "## Fig. 4 - stage 2, with the magnetic rail device", "",
         "| quantity | paper | this model | cause of the difference |", "|---|---|---|---|",
         f"| rail reaction N_11 while braking, N | {p2['wheel_load_n']:.0f} | {_f(s2['wheel_load_braking_n'])} | 25 kN + N_F = 4 kN; the modelled rail reaction barely varies while braking |",
         f"| relative slip eps_11 | {p2['slip']} | {_f(s2['steady_slip'], '.4f')} (max {_f(s2['max_slip'], '.4f')}) | creep stiffness of the Polach law (Kalker c11, Hertz contact) |",
         f"| braking force F_11, N | about {p2['force_n']:.0f} | {_f(s2['steady_force_n'])} | the same torque (1147 N m / r = 4412 N) less the wheel-inertia share |",
         f"| braking path, m | {p2['stop_distance_m']:.0f} | {_f(s2['distance_m'], '.1f')} (stopped: {_f(s2['stopped'])}, {_f(s2['stop_time_s'], '.1f')} s) | the model also counts the pole-shoe friction 4 x 4 kN of system (1), which shortens the stop |",
         "", "## Stages 1 and 2 with and without load transfer between the axles", "",
         "The paper's model keeps the four wheel loads equal (Figs. 3-4 above). With the body's "
         "pitch under the braking forces, the cars' push and the motor reactions "
         "(`Locomotive.load_transfer`, docs/model.md), the head axle gains load and the rear axle "
         "loses it:", "", *both_ways,
         "", "## Fig. 5 - braking force against braking torque", "",
         "| quantity | paper | this model |", "|---|---|---|",
         f"| largest safe torque, mode 1, N m (paper's 58 t train, lock-up within ramp + 3 s) | about 1147 (locks at 1147) | {modes[0].safe_torque_nm:.0f} |",
         f"| largest safe torque, mode 2, N m (same) | - | {modes[1].safe_torque_nm:.0f} |",
         f"| rise of the largest safe torque, paper's train | {PAPER['safe_torque_rise_pct']:.0f} % | {rise:.1f} % |",
         f"| largest safe torque at equal kinematics (each mode at its allowable mass on 35 per mille: {critical[2]:.1f} t / {critical[3]:.1f} t), N m | - | {critical[0]:.0f} -> {critical[1]:.0f} |",
         f"| rise of the largest safe torque at equal kinematics | {PAPER['safe_torque_rise_pct']:.0f} % | {crise:.1f} % |",
         f"| adhesion limit line 1 / line 2 (psi N at 25 / 29 kN), N | - | {modes[0].adhesion_limit_n:.0f} / {modes[1].adhesion_limit_n:.0f} |",
         "",
         "At equal kinematics the rise follows the wheel load, (25 + 4) / 25 = +16 % in psi N, a little "
         "less in torque (the creep peak coefficient falls slightly with load, Polach C ~ Q^-1/3). On the "
         "paper's 58 t train the rise is larger: without the device that train cannot be held on 35 per "
         "mille (its allowable mass is far below 58 t), it speeds up while braking, and the falling-friction "
         "law lowers the adhesion peak at higher slip velocity, so mode 1 locks at a lower torque; with the "
         "device the train slows down and the peak rises. The paper does not say over what run its lock-up "
         "points were judged.", "",
         "## Fig. 6 - train mass allowable for braking (trailing cars, t)", "",
         "Increments with the device over the variant without it, at the paper's three slopes:", "",
         "| slope | paper | methodology, adhesion only | simulation, extra load only | simulation, full device | methodology, full device |",
         "|---|---|---|---|---|---|"]
    pm = paper_masses()
    for s, (dm, pct) in PAPER["mass_increment"].items():
        cells = [f"+{dm:.0f} t ({pct:.0f} %)"]
        for dev, base in (("methodology:device-adhesion", "methodology:no-device"),
                          ("best-fixed+load", "best-fixed"), ("best-fixed+magnet", "best-fixed"),
                          ("methodology:device-full", "methodology:no-device")):
            if s in fig6.get(dev, {}) and s in fig6.get(base, {}) and fig6[base][s] > 0:
                d, b = fig6[dev][s], fig6[base][s]
                cells.append(f"+{d - b:.1f} t ({100 * (d / b - 1):.1f} %)")
            else:
                cells.append("-")
        L.append(f"| {s:g} per mille | " + " | ".join(cells) + " |")
    L += ["", "Absolute masses (the paper's are implied by its increments: base = dm / pct):", "",
          "| slope | paper no device / device | methodology no device / adhesion only / full | simulation best-fixed / +load / +magnet |",
          "|---|---|---|---|"]
    for s in sorted(set().union(*[set(v) for v in fig6.values()])):
        pa = f"{pm[s][0]:.0f} / {pm[s][1]:.0f}" if s in pm else "-"
        me = " / ".join(_f(fig6.get(f"methodology:{k}", {}).get(s), ".1f") for k in ("no-device", "device-adhesion", "device-full"))
        si = " / ".join(_f(fig6.get(k, {}).get(s), ".1f") for k in SIM_VARIANTS)
        L.append(f"| {s:g} | {pa} | {me} | {si} |")
    L += ["", "## Causes of the differences", "",
          "* **Pole friction.** The paper's methodology [8] counts only the adhesion gain of the device "
          "(extra wheel load N_F = 4 kN per wheel, +16 % braking force); its model, system (1), also has the "
          "pole-shoe friction Z F_m of every lowered section, and so does minebrake's model: 4 sections x f_m F_pr = 4 x 4 kN "
          "= 16 kN, about as much as the four wheels' adhesion (4 x 4.45 kN). The full simulated device "
          "therefore more than doubles the allowable mass; switching the pole friction off (`best-fixed+load`) "
          "gives the paper's size of gain.",
          "* **Growth with slope.** Q = (B - m_l D_l) / D_c: the locomotive's own mass is subtracted, so the "
          "same relative gain in B is a larger relative gain in Q where Q is small (steep slopes). The "
          "methodology of `train/methodology.py` reproduces the trend; the paper's steeper growth (16 -> 29 %) needs inputs it does not "
          "state for Fig. 6 (v0, psi, w, preparation time): its implied base masses (138, 42, 24 t) fall faster "
          "with slope than the methodology's.",
          f"* **Methodology vs simulation.** The simulated masses (best-fixed) are {_gap(fig6)} below the methodology's: "
          "the torque ramps up at 600 N m/s (about 2 s at 3 m/s = 6 m of the 40 m run at low braking force), "
          "the best constant torque stays just below the dynamic lock-up threshold (load transfer, creep), and "
          "the methodology's inertia factor 1.075 is absent from the model (its car string has no rotating "
          "masses).",
          "* **Stage 2 braking path.** The paper stops in 30 m at about 4200 N per wheel; the model stops sooner "
          "because of the pole friction (see above).", ""]
    return "\n".join(L)


def reproduce(out: str | os.PathLike = "reproduction", *, slopes: Sequence[float] = FIG6_SLOPES,
              torques: Sequence[float] = FIG5_TORQUES, workers: int | None = None,
              backend: str = "process") -> dict[str, Any]:
    """Write fig3.png .. fig6.png and reproduction.md under `out`; returns the figures."""
    out = Path(out)
    if not slopes or not torques:
        raise ValueError("need at least one slope and one torque")
    for name, seq in (("slopes", slopes), ("torques", torques)):
        for v in seq:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be finite numbers >= 0, got {v!r}")
    tr1, tr2 = stage_run("paper-stage1"), stage_run("paper-stage2")
    s1, s2 = stage_figures(tr1), stage_figures(tr2)
    both = both_ways_table({(n, t): (tr if not t else stage_run(n, True))
                            for n, tr in (("paper-stage1", tr1), ("paper-stage2", tr2))
                            for t in (False, True)})
    save_figure(six_panels(tr1, "Fig. 3 - motor braking (paper-stage1: 58 t, 35 per mille, dirty, 1147 N m)"),
                out / "fig3.png")
    save_figure(six_panels(tr2, "Fig. 4 - motor braking + magnetic rail device (paper-stage2)"), out / "fig4.png")
    modes = [fig5_mode(False, torques), fig5_mode(True, torques)]
    critical = critical_safe_torques()
    save_figure(fig5_figure(modes, critical), out / "fig5.png")
    fig6 = fig6_data(slopes, workers=workers, backend=backend)
    save_figure(fig6_figure(fig6), out / "fig6.png")
    files = ["fig3.png", "fig4.png", "fig5.png", "fig6.png", "reproduction.md"]
    write_text(out / "reproduction.md", report(s1, s2, modes, critical, fig6, files, both))
    return {"stage1": s1, "stage2": s2,
            "fig5": [{"magnet": m.magnet, "safe_torque_nm": m.safe_torque_nm, "lock_force_n": m.lock_force_n,
                      "adhesion_limit_n": m.adhesion_limit_n} for m in modes],
            "safe_torque_rise_pct": 100.0 * (modes[1].safe_torque_nm / modes[0].safe_torque_nm - 1.0),
            "critical_safe_torque_nm": list(critical[:2]),
            "critical_safe_torque_rise_pct": 100.0 * (critical[1] / critical[0] - 1.0),
            "fig6": {k: {f"{s:g}": v for s, v in per.items()} for k, per in fig6.items()},
            "files": [str(out / f) for f in files]}
