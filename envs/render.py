"""Headless rendering of MineTrainBraking-v2 (matplotlib Agg): a side view and two traces."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .physics.measure import MI
from .rules import BRAKING_PATH_LIMIT_M, LOCK_SLIP


def snapshot(time_s: float, meas: np.ndarray) -> tuple:
    """What a frame shows of one train: (t, x, v, slip, force, load, torque, on_rail)."""
    def four(name: str) -> np.ndarray:
        return meas[MI[name + "_11"]:MI[name + "_11"] + 4].copy()

    return (float(time_s), float(meas[MI["x"]]), float(meas[MI["v"]]), four("slip"),
            four("force"), four("load"), meas[MI["torque_1"]:MI["torque_1"] + 2].copy(),
            four("on_rail"))


class Renderer:
    """Headless (Agg) frame: a side view of the train on the slope with the 40 m mark,
    and the speed and slip over time below it."""

    def __init__(self, width_px: int = 640, height_px: int = 400) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax_side = self.fig.add_axes((0.07, 0.45, 0.9, 0.5))
        self.ax_v = self.fig.add_axes((0.07, 0.08, 0.4, 0.28))
        self.ax_s = self.fig.add_axes((0.57, 0.08, 0.4, 0.28))

    def draw(self, history: Sequence[tuple], sc: Mapping[str, Any]) -> np.ndarray:
        from matplotlib.patches import Circle, Rectangle

        t, x, v, slip, force, load, torque, z = history[-1]
        slope = float(sc.get("slope_permille", 0.0)) * 1e-3
        exag = 1.0 / 0.05 * 0.15  # draw every slope as steep as 15 % at 50 per mille
        ax = self.ax_side
        ax.clear()
        lim = BRAKING_PATH_LIMIT_M
        xs = np.array([-25.0, 60.0])
        ax.plot(xs, -xs * slope * exag, color="0.3", lw=2)
        ax.axvline(lim, color="red", ls="--", lw=1.5)
        ax.text(lim + 0.5, 3.5, "40 m", color="red", fontsize=8)

        def y_of(xx: float) -> float:
            return -xx * slope * exag

        n_cars = int(min(6, max(1, round(float(sc.get("mass_t", 58.0)) / 5.6))))
        for c in range(n_cars):  # cars behind (uphill of) the locomotive
            x0 = x - 4.5 - 3.2 * (c + 1)
            ax.add_patch(Rectangle((x0, y_of(x0 + 1.5) + 0.4), 3.0, 1.6, color="0.55"))
        ax.add_patch(Rectangle((x - 4.5, y_of(x - 2.25) + 0.4), 4.5, 2.2, color="tab:blue"))
        for k, dxw in ((0, -0.8), (2, -3.7)):  # axle 1 at the head end
            s_k = float(max(slip[k], slip[k + 1]))
            col = "red" if s_k > LOCK_SLIP else ("orange" if s_k > 0.05 else "green")
            ax.add_patch(Circle((x + dxw, y_of(x + dxw) + 0.4), 0.4, color=col))
        if float(np.sum(z)) > 0:
            ax.add_patch(Rectangle((x - 3.2, y_of(x - 2.25) + 0.05), 2.0, 0.3, color="k"))
        ax.set_xlim(-25, 60)
        ax.set_ylim(-10, 6)
        ax.set_xlabel("braking path, m", fontsize=8)
        ax.set_yticks([])
        ax.set_title(f"t = {t:5.1f} s   v = {v:4.2f} m/s   x = {x:5.1f} m   "
                     f"max slip = {float(np.max(slip)):.3f}   F = {float(force[0]):.0f} N",
                     fontsize=8)
        hist = np.array([(h[0], h[2], float(np.max(h[3]))) for h in history])
        for axh, col, lab in ((self.ax_v, 1, "speed, m/s"), (self.ax_s, 2, "max slip")):
            axh.clear()
            axh.plot(hist[:, 0], hist[:, col], color="tab:blue")
            axh.set_xlabel("t, s", fontsize=7)
            axh.set_ylabel(lab, fontsize=7)
            axh.tick_params(labelsize=6)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def close(self) -> None:
        self.fig.clear()
