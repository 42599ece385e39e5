"""The safety supervisor's fallback braking program: a constant torque that does not lock a
wheel on the worst rail, chosen from the train's mass, the slope and the device. The
supervisor passes the mass, slope and device that the `sensors` observation reads at the
episode's start (what the locomotive knows), never the scenario's true values.

The program is the lock threshold of a constant-torque run (`agents.baselines.best_fixed_torque`)
on the worst named rail (``WORST_RAIL``, the paper's dirty mine rail), the smallest over the
starting speeds ``SPEEDS_M_S``, times ``MARGIN``, with the magnet lowered where the device is
fitted. It is tabulated over ``MASSES_T`` x ``SLOPES_PERMILLE`` x (device or not) in
``fallback_table.json`` (``python -m agents.fallback`` writes it) and interpolated bilinearly;
masses and slopes beyond the grid take its edge. On a rail at least as good as the worst one
it stops without lock-up wherever a constant torque can; a train too heavy for the rail
overruns with its wheels rolling.
"""

from __future__ import annotations

import json
import math
import os
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

#: the rail the fallback must not lock on: the named rail of least adhesion
WORST_RAIL = "dirty"
MASSES_T = (0.0, 10.0, 25.0, 50.0, 75.0, 100.0, 150.0, 200.0, 250.0, 300.0)
SLOPES_PERMILLE = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)
#: the starting speeds whose lowest lock threshold is tabulated (the benchmark's range)
SPEEDS_M_S = (1.5, 3.0, 4.5)
#: share of the lock threshold the fallback commands
MARGIN = 0.95
TABLE = Path(__file__).with_name("fallback_table.json")


def lock_threshold(mass_t: float, slope_permille: float, device: bool) -> float:
    """The smallest lock threshold (N m per wheel) over SPEEDS_M_S on WORST_RAIL."""
    from envs.scenarios import make_scenario

    from .baselines import best_fixed_torque

    out = math.inf
    for v in SPEEDS_M_S:
        sc = make_scenario({"mass_t": mass_t, "slope_permille": slope_permille,
                            "rail": WORST_RAIL, "speed_m_s": v, "device_available": device})
        out = min(out, best_fixed_torque(sc, device).torque_nm)
    return float(out)


def build_table() -> dict:
    """The table of lock thresholds (N m per wheel), [device][mass][slope]."""
    grid = {str(dev).lower(): [[lock_threshold(m, s, dev) for s in SLOPES_PERMILLE]
                               for m in MASSES_T] for dev in (False, True)}
    return {"rail": WORST_RAIL, "masses_t": list(MASSES_T), "slopes_permille": list(SLOPES_PERMILLE),
            "speeds_m_s": list(SPEEDS_M_S), "lock_threshold_nm": grid}


@lru_cache(maxsize=1)
def _table() -> tuple[np.ndarray, np.ndarray, dict[bool, np.ndarray]]:
    data = json.loads(TABLE.read_text())
    grid = data["lock_threshold_nm"]
    return (np.array(data["masses_t"]), np.array(data["slopes_permille"]),
            {False: np.array(grid["false"]), True: np.array(grid["true"])})


def _interp(xs: np.ndarray, x: float) -> tuple[int, float]:
    x = min(max(float(x), xs[0]), xs[-1])
    i = int(min(np.searchsorted(xs, x, side="right") - 1, len(xs) - 2))
    return i, (x - xs[i]) / (xs[i + 1] - xs[i])


def fallback_torque(mass_t: float, slope_permille: float, device: bool) -> float:
    """The fallback program's torque per wheel (N m): MARGIN times the tabulated lock
    threshold at this mass and slope (bilinear; clamped to the grid)."""
    if not (math.isfinite(mass_t) and math.isfinite(slope_permille)):
        raise ValueError(f"mass and slope must be finite, got {mass_t!r}, {slope_permille!r}")
    masses, slopes, grid = _table()
    i, a = _interp(masses, mass_t)
    j, b = _interp(slopes, slope_permille)
    g = grid[bool(device)]
    t = ((1 - a) * (1 - b) * g[i, j] + a * (1 - b) * g[i + 1, j] + (1 - a) * b * g[i, j + 1]
         + a * b * g[i + 1, j + 1])
    return MARGIN * float(t)


def main() -> int:
    """Write fallback_table.json (atomically; a few minutes on one core)."""
    tmp = TABLE.with_name(TABLE.name + ".tmp")
    tmp.write_text(json.dumps(build_table(), indent=1) + "\n")
    os.replace(tmp, TABLE)
    print(f"wrote {TABLE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
