"""The slip controller: a classic wheel-slide protection on what a locomotive measures.

:class:`SlipController` reads the `sensors` observation, keeps per train what a wheel-slide
protection unit keeps between control steps (speed calibration, body-speed observer, filtered
slips, torque memory, low-speed hold, magnet latch) and commands one torque per axle. It is a
baseline of its own (``slip``) and the inner loop of the learned controller
(`agents.learned`), whose policy sets its slip targets.

The law runs for N trains in two compiled calls per control step (numba, as the env's
kernel): :func:`estimate_rows` (decoding, calibration, observer, slip filter) and
:func:`command_rows` (the torque law and the magnet; :func:`command_encode_rows` encodes the
actions in the same call). They write the per-train memory in place and follow numpy's
order of operations and NaN rules, so they give the numbers of the vectorized numpy law they
replaced bit for bit (tests/test_compiled_glue.py keeps that law as the reference).

`agents.baselines` imports it too (``from agents.baselines import SlipController``).
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numba as nb
import numpy as np

from envs.observation import SENSOR_OBS_NAMES
from envs.rules import LOCK_SLIP, MAX_TORQUE_NM

from .base import BasePolicy, ObsDecoder, env_obs_names, env_setting

#: creep reference-speed floor of the slip estimate, m/s (the model's own v_eps)
SLIP_V_EPS_M_S = 0.05
#: the slip controller never aims above this relative slip (below the lock-up rule's 0.5)
MAX_SLIP_TARGET = 0.4
#: the low-speed hold freezes a running mean of the torque over about this long, s
HOLD_AVERAGE_S = 1.0
#: below the hold speed a train that slows less than this, m/s^2, is creeping: its held
#: torque rises at STOP_RAMP_NM_S until it stops (0.05 raised the torque of a heavy train still
#: slowing at 0.04 and locked its lighter rear axle at 0.15 m/s; docs/benchmark.md, round 5)
CREEP_DECEL_M_S2 = 0.03
STOP_RAMP_NM_S = 200.0
#: below the hold speed an axle whose slip passes HOLD_RELEASE_SLIP has its held torque cut
#: to HOLD_RELEASE_SHARE of itself every control step (half the lock-up rule's slip)
HOLD_RELEASE_SLIP = 0.25
HOLD_RELEASE_SHARE = 0.7
#: ... while the train is faster than this, m/s (slower, the speed noise swamps the slip)
HOLD_RELEASE_SPEED = 0.2
#: a slide begins when an axle's slip passes this many set points (the torque memory)
SLIDE_RATIO = 2.0
#: the control step, s, until :meth:`SlipController.bind` reads the env's `dt` (its default)
CONTROL_STEP_S = 0.1
#: the per-train memory of the slip controller: field -> (shape per train, value at a start)
MEMORY_FIELDS: dict[str, tuple[tuple[int, ...], Any]] = {
    "latched": ((), False),  # the magnet is kept down
    # the calibration: each wheel's and the ground speed's sums while the wheels roll
    "calibrating": ((), True), "ws_sum": ((4,), 0.0), "v_sum": ((), 0.0),
    "v_hat": ((), np.nan),  # the body-speed observer (NaN: no step yet)
    "slip": ((4,), np.nan),  # the filtered slip (NaN: no step yet)
    "s_axle": ((2,), np.nan),  # each axle's slip at the last command (the law's P term)
    "sliding": ((2,), False), "memory": ((2,), np.inf),  # the torque memory per axle
    "tq_avg": ((2,), 0.0), "cap": ((2,), np.inf),  # the low-speed hold per axle
}


def axle_slip(slip: np.ndarray) -> np.ndarray:
    """Per-axle slip (B, 2) from the slips of the four wheels (B, 4): the mean of each axle's
    two wheels (they turn together on a stiff axle; the mean halves the noise variance)."""
    return np.column_stack([slip[:, 0:2].mean(axis=1), slip[:, 2:4].mean(axis=1)])


def measured_slip(v: np.ndarray, wheel_speed: np.ndarray) -> np.ndarray:
    """Relative slip per wheel from the ground-speed sensor `v` (B,) and the wheel
    circumferential speeds (B, 4): (v - omega r) / sqrt(v^2 + v_eps^2), as the model's."""
    return (v[:, None] - wheel_speed) / np.sqrt(v[:, None] ** 2 + SLIP_V_EPS_M_S ** 2)


#: the quantities the compiled law decodes from an observation, in this order
SENSED = ("speed", "wheel_speed_11", "wheel_speed_12", "wheel_speed_21", "wheel_speed_22",
          "torque_1", "torque_2", "decel", "slope", "distance_left", "device_available")
_V_EPS2 = SLIP_V_EPS_M_S ** 2  # as measured_slip computes it


# ---------------------------------------------------------------------------
# the compiled law: N trains per call, numpy's arithmetic in numpy's order
# ---------------------------------------------------------------------------
# numpy's float rules, so that the compiled law gives the numpy law's numbers bit for bit:
# maximum / minimum let a NaN through, clip is min(max(x, lo), hi) with a NaN x kept.
@nb.njit(cache=True, inline="always")
def _maximum(a: float, b: float) -> float:
    return a if (a >= b or a != a) else b


@nb.njit(cache=True, inline="always")
def _minimum(a: float, b: float) -> float:
    return a if (a <= b or a != a) else b


@nb.njit(cache=True, inline="always")
def _clip(x: float, lo: float, hi: float) -> float:
    if x != x:
        return x
    y = x if x > lo else lo
    return y if y < hi else hi


@nb.njit(cache=True, error_model="numpy")
def estimate_rows(obs, cols, scales, calibrate_below, dt, speed_gain, a, a_rest,
                  calibrating, ws_sum, v_sum, v_hat, slip,
                  wheel_speed, torque, v, decel, slope, dist_left, device, slip_out):
    """Decode each row of `obs` (columns `cols` of :data:`SENSED` times `scales`) and run
    one step of the ground-speed calibration, the body-speed observer and the slip filter
    on the memory (`calibrating` ... `slip`, updated in place); writes the measurements
    (`wheel_speed` ... `device`, ``v`` the observed speed, `slip_out` the filtered slip)."""
    for b in range(obs.shape[0]):
        vs = obs[b, cols[0]] * scales[0]
        for k in range(4):
            wheel_speed[b, k] = obs[b, cols[1 + k]] * scales[1 + k]
        t0 = obs[b, cols[5]] * scales[5]
        t1 = obs[b, cols[6]] * scales[6]
        torque[b, 0] = t0
        torque[b, 1] = t1
        decel[b] = obs[b, cols[7]] * scales[7]
        slope[b] = obs[b, cols[8]] * scales[8]
        dist_left[b] = obs[b, cols[9]] * scales[9]
        device[b] = obs[b, cols[10]] * scales[10] > 0.5 if cols[10] >= 0 else True
        # calibration: while both axles brake lightly every wheel rolls at the train's speed,
        # on the scale of its diameter: the ground speed is mapped onto the wheels' mean scale,
        # and each wheel's scale onto the mean (worn wheels of different diameters)
        cal = calibrating[b] and _maximum(t0, t1) < calibrate_below
        calibrating[b] = cal
        if cal:
            for k in range(4):
                ws_sum[b, k] += wheel_speed[b, k]
            v_sum[b] += vs
        ws_mean = (((ws_sum[b, 0] + ws_sum[b, 1]) + ws_sum[b, 2]) + ws_sum[b, 3]) / 4.0
        calibrated = v_sum[b] > 0.5 and ws_mean > 0.0
        gain = ws_mean / _maximum(v_sum[b], 1e-9) if calibrated else 1.0
        v_meas = vs * gain
        # body-speed observer
        pred = v_hat[b] - decel[b] * dt
        vh = v_meas if pred != pred else pred + speed_gain * (v_meas - pred)
        v_hat[b] = vh
        v[b] = vh
        # slip per wheel against the observed speed (measured_slip), low-pass filtered
        den = math.sqrt(vh * vh + _V_EPS2)
        for k in range(4):
            scale = ws_sum[b, k] / ws_mean if calibrated else 1.0
            raw = (vh * scale - wheel_speed[b, k]) / den
            prev = slip[b, k]
            s = raw if prev != prev else a * raw + a_rest * prev
            slip[b, k] = s
            slip_out[b, k] = s


@nb.njit(cache=True, error_model="numpy")
def command_rows(slip, torque, v, decel, slope, dist_left, device, tgt,
                 min_slip_speed, gain_nm, damping_nm, max_torque, memory_share, probe_step,
                 hold_speed, hold_share, avg_weight, ramp_step, magnet_slope,
                 s_axle, sliding, memory, tq_avg, cap, latched, cmd, mag):
    """The torque law and the magnet rule (:meth:`SlipController.command_batch`) for each
    row: torque per axle into `cmd` (B, 2), magnet into `mag` (B,); the memory (`s_axle`
    ... `latched`) updated in place. `probe_step`, `ramp_step`: the rates times the
    control step; `avg_weight`: the newest step's weight in the hold's running mean."""
    inf = np.inf
    for b in range(slip.shape[0]):
        vb = v[b]
        floor = min_slip_speed / math.sqrt(vb * vb + _V_EPS2)
        slow = vb < hold_speed
        at_target = False
        for i in range(2):
            s = (slip[b, 2 * i] + slip[b, 2 * i + 1]) / 2.0  # axle_slip
            t = tgt[b, i]
            te = _minimum(_maximum(t, floor), MAX_SLIP_TARGET)
            err = _clip((te - s) / te, -3.0, 1.0)
            rise = _clip((s - s_axle[b, i]) / te, -3.0, 3.0)
            if rise != rise:  # nan_to_num: no last slip at an episode's start
                rise = 0.0
            s_axle[b, i] = s
            tq = torque[b, i]
            c = _clip(tq + gain_nm * err - damping_nm * rise, 0.0, max_torque)
            # torque memory
            was = sliding[b, i]
            onset = s > SLIDE_RATIO * te and not was
            now = (s > te) if was else onset
            sliding[b, i] = now
            if memory_share < 1.0:
                memory[b, i] = memory_share * tq if onset else memory[b, i] + probe_step
                c = _minimum(c, memory[b, i])
            # low-speed hold
            held = _minimum(hold_share * tq_avg[b, i], memory[b, i])
            if now:
                held = _minimum(held, tq)
            cp = cap[b, i]
            if slow:
                if math.isinf(cp):
                    cp = held
            else:
                cp = inf
            if not slow:
                tq_avg[b, i] = tq_avg[b, i] + avg_weight * (tq - tq_avg[b, i])
            if slow and decel[b] < CREEP_DECEL_M_S2 and not math.isinf(cp):
                cp = _minimum(cp + ramp_step, max_torque)
            if slow and s > HOLD_RELEASE_SLIP and vb > HOLD_RELEASE_SPEED:
                cp = HOLD_RELEASE_SHARE * cp
            cap[b, i] = cp
            cmd[b, i] = cp if slow else c
            if s >= t:
                at_target = True
        projected = vb * vb / (2.0 * _maximum(decel[b], 1e-3))
        want = slope[b] >= magnet_slope or at_target or projected > 0.8 * dist_left[b]
        on = (latched[b] or want) and device[b]
        latched[b] = on
        mag[b] = on


@nb.njit(cache=True, error_model="numpy")
def encode_rows(cmd, mag, max_torque, out):
    """`agents.base.encode` for each row: torques (B, 2) and magnet flags (B,) -> actions
    `out` (B, 2: the weaker axle's torque, or B, 3: per axle; then the magnet), float32."""
    for b in range(cmd.shape[0]):
        t0 = _clip(2.0 * cmd[b, 0] / max_torque - 1.0, -1.0, 1.0)
        t1 = _clip(2.0 * cmd[b, 1] / max_torque - 1.0, -1.0, 1.0)
        mg = 1.0 if mag[b] else -1.0
        if out.shape[1] == 2:
            out[b, 0] = _minimum(t0, t1)
            out[b, 1] = mg
        else:
            out[b, 0] = t0
            out[b, 1] = t1
            out[b, 2] = mg


@nb.njit(cache=True, error_model="numpy")
def command_encode_rows(slip, torque, v, decel, slope, dist_left, device, tgt,
                        min_slip_speed, gain_nm, damping_nm, max_torque, memory_share,
                        probe_step, hold_speed, hold_share, avg_weight, ramp_step, magnet_slope,
                        s_axle, sliding, memory, tq_avg, cap, latched, out):
    """:func:`command_rows` then :func:`encode_rows`: the env actions `out` in one call."""
    n = slip.shape[0]
    cmd = np.empty((n, 2))
    mag = np.empty(n, dtype=np.bool_)
    command_rows(slip, torque, v, decel, slope, dist_left, device, tgt, min_slip_speed,
                 gain_nm, damping_nm, max_torque, memory_share, probe_step, hold_speed,
                 hold_share, avg_weight, ramp_step, magnet_slope, s_axle, sliding, memory,
                 tq_avg, cap, latched, cmd, mag)
    encode_rows(cmd, mag, max_torque, out)


def measurements(b: int) -> dict[str, np.ndarray]:
    """Empty arrays of the measurements :meth:`SlipController.update` gives, for `b` trains."""
    return {"wheel_speed": np.empty((b, 4)), "torque": np.empty((b, 2)), "v": np.empty(b),
            "decel": np.empty(b), "slope": np.empty(b), "dist_left": np.empty(b),
            "device": np.empty(b, dtype=np.bool_), "slip": np.empty((b, 4))}


class SlipController(BasePolicy):
    """Wheel-slide protection on what a locomotive measures, one torque per axle.

    Reads the `sensors` observation and keeps, per train, what a wheel-slide protection unit
    keeps between control steps:

    * **Speed calibration.** While both axles brake with less than `calibrate_below_nm` the
      wheels roll (slip under 0.1 %), so each wheel reads the true speed on the scale of its
      own diameter: the gain that maps the ground-speed sensor onto the wheels' mean is
      averaged over those steps and corrects the sensor from then on (a Doppler sensor's
      bias, up to a few %), and each wheel's slip is measured against the observed speed on
      that wheel's scale (worn wheels differ in diameter by up to a few %).
    * **Body-speed observer.** The speed the slips are measured against is the last estimate
      advanced by the measured deceleration and corrected toward the calibrated ground-speed
      reading with weight `speed_gain` (1: the raw sensor): a quarter of the sensor's noise.
    * **Slip estimate.** Per wheel (:func:`measured_slip` on the observed speed), low-pass
      filtered with weight `slip_filter` on the newest step; per axle the mean of its wheels.
    * **Torque law.** Each axle follows the incremental PI law
      ``cmd = T_meas + gain clip((s* - s) / s*, -3, 1) - damping clip((s - s_prev) / s*, -3, 3)``:
      with little slip the torque ramps at the actuator's rate, past the set point it backs
      off in proportion, and a rising slip sheds torque at once (`damping_nm`: without it the
      law cannot hold a set point past a falling-friction peak, where the slip is open-loop
      unstable). At low speed the set point is a slip velocity of at least
      `min_slip_speed_m_s` (s* >= u_min / V).
    * **Torque memory.** When an axle's slip passes twice its set point (a slide), the
      torque it began at, times `memory_share`, caps that axle's torque from then on; the
      cap creeps up at `probe_rate_nm_s` to find a better rail. Past a falling-friction
      peak (a dirty rail) the set point is unstable, and without the memory the axle cycles
      between slide and release.
    * **Low-speed hold.** Below `hold_speed_m_s` each axle's torque is frozen at
      `hold_share` of its mean over the last second: the last metre needs little braking,
      and there the speed noise swamps the slip, so pushing toward the peak only risks a
      lock-up; an axle that slides all the same (slip above HOLD_RELEASE_SLIP: a worse rail
      under it) has its held torque cut.
    * **Magnet.** Lowered (and kept down) when the device is fitted and the slope is at
      least `magnet_slope_permille`, or an axle reaches the set point, or the stop projected
      from the measured deceleration would not fit in the distance left.

    The defaults are tuned on the development set (`minebrake tune-slip`, docs/benchmark.md).
    """

    #: the env settings it needs: the deployable observation, one torque per axle
    env_kwargs = {"observation": "sensors", "per_axle": True}
    batched = True  #: predict takes a batch and keeps its memory per row (train.batched)

    def __init__(self, slip_target: float = 0.06, gain_nm: float = 150.0,
                 magnet_slope_permille: float = 5.0, *, min_slip_speed_m_s: float = 0.02,
                 slip_filter: float = 1.0, hold_speed_m_s: float = 1.0,
                 calibrate_below_nm: float = 300.0, hold_share: float = 1.0,
                 memory_share: float = 1.0, probe_rate_nm_s: float = 300.0,
                 speed_gain: float = 0.1, damping_nm: float = 60.0, action_dim: int = 3,
                 max_torque_nm: float = MAX_TORQUE_NM) -> None:
        super().__init__(action_dim)
        #: the law's settings as given (constructor argument -> value; :meth:`settings`)
        self._settings = {
            "slip_target": slip_target, "gain_nm": gain_nm,
            "magnet_slope_permille": magnet_slope_permille,
            "min_slip_speed_m_s": min_slip_speed_m_s, "slip_filter": slip_filter,
            "hold_speed_m_s": hold_speed_m_s, "calibrate_below_nm": calibrate_below_nm,
            "hold_share": hold_share, "memory_share": memory_share,
            "probe_rate_nm_s": probe_rate_nm_s, "speed_gain": speed_gain,
            "damping_nm": damping_nm, "max_torque_nm": max_torque_nm}
        for name, v in (("slip_target", slip_target), ("gain_nm", gain_nm),
                        ("min_slip_speed_m_s", min_slip_speed_m_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive, got {v!r}")
        if not 0 < slip_target < LOCK_SLIP:
            raise ValueError(f"slip_target must be in (0, {LOCK_SLIP}), got {slip_target!r}")
        if not (math.isfinite(slip_filter) and 0 < slip_filter <= 1):
            raise ValueError(f"slip_filter must be in (0, 1], got {slip_filter!r}")
        for name, v in (("hold_speed_m_s", hold_speed_m_s),
                        ("calibrate_below_nm", calibrate_below_nm),
                        ("probe_rate_nm_s", probe_rate_nm_s), ("damping_nm", damping_nm)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        for name, v in (("hold_share", hold_share), ("memory_share", memory_share),
                        ("speed_gain", speed_gain)):
            if not (math.isfinite(v) and 0 < v <= 1):
                raise ValueError(f"{name} must be in (0, 1], got {v!r}")
        self.slip_target, self.gain_nm = float(slip_target), float(gain_nm)
        self.min_slip_speed = float(min_slip_speed_m_s)
        self.slip_filter, self.hold_speed = float(slip_filter), float(hold_speed_m_s)
        self.calibrate_below = float(calibrate_below_nm)
        self.hold_share = float(hold_share)
        self.memory_share, self.probe_rate = float(memory_share), float(probe_rate_nm_s)
        self.speed_gain, self.damping_nm = float(speed_gain), float(damping_nm)
        self.magnet_slope = float(magnet_slope_permille)
        self.max_torque_nm = float(max_torque_nm)
        self.dt = CONTROL_STEP_S
        self.name = "slip"
        self._dec = ObsDecoder(SENSOR_OBS_NAMES)
        self.reset()

    def settings(self) -> dict[str, float]:
        """The constructor settings of this controller (`SlipController(**settings())` is
        the same law)."""
        return {k: float(v) for k, v in self._settings.items()}

    def bind(self, env: Any) -> "SlipController":
        super().bind(env)
        names = env_obs_names(env)
        if names is not None:
            self._dec = ObsDecoder(names)
        self.dt = float(env_setting(env, "dt", CONTROL_STEP_S))  # the rates are per second
        return self

    def reset(self) -> None:
        self._state: dict[str, np.ndarray] = {}

    def sliding(self, rows: slice | np.ndarray = slice(None)) -> np.ndarray:
        """Whether each axle of the trains `rows` is in a slide, as of the last command
        (out of one at an episode's start after :meth:`update`), (B, 2) bool (a copy)."""
        return self._state["sliding"][rows].copy()

    def _rows(self, b: int, starts: np.ndarray) -> dict[str, np.ndarray]:
        """The per-train memory, (re)made for `b` trains; rows in `starts` begin afresh."""
        st = self._state
        if st.get("latched", np.zeros(0)).shape != (b,):
            st.update({k: np.full((b, *shape), value)
                       for k, (shape, value) in MEMORY_FIELDS.items()})
        if starts.any():
            for k, (_, value) in MEMORY_FIELDS.items():
                st[k][starts] = value
        return st

    def _columns(self) -> tuple[np.ndarray, np.ndarray, int]:
        """The observation columns of :data:`SENSED` (-1: absent), their scales, and the
        number of entries an observation must have at least."""
        if getattr(self, "_cols_of", None) is not self._dec:
            d = self._dec
            cols = [d.index(k) for k in SENSED[:-1]]
            cols.append(d.names.index(SENSED[-1]) if d.has(SENSED[-1]) else -1)
            self._cols = (np.array(cols, dtype=np.int64),
                          np.array([float(d.scale.get(k, 1.0)) for k in SENSED]), max(cols) + 1)
            self._cols_of = d
        return self._cols

    def _sense(self, obs: np.ndarray, st: Mapping[str, np.ndarray],
               m: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """The measurements of `obs` (into `m`, default fresh arrays: :func:`measurements`)
        from one compiled call (:func:`estimate_rows`) that advances the memory `st` in
        place."""
        cols, scales, need = self._columns()
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < need or not obs.flags.c_contiguous:
            if obs.ndim != 2 or obs.shape[1] < need:
                raise ValueError(f"observations must have shape (B, {len(self._dec.names)}) "
                                 f"({list(self._dec.names)}), got {obs.shape}")
            obs = np.ascontiguousarray(obs)
        m = measurements(obs.shape[0]) if m is None else m
        a = self.slip_filter
        estimate_rows(obs, cols, scales, self.calibrate_below, float(self.dt), self.speed_gain,
                      a, 1.0 - a, st["calibrating"], st["ws_sum"], st["v_sum"], st["v_hat"],
                      st["slip"], m["wheel_speed"], m["torque"], m["v"], m["decel"],
                      m["slope"], m["dist_left"], m["device"], m["slip"])
        return m

    def update(self, obs: np.ndarray, starts: np.ndarray,
               out: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        """Advance the per-train memory by this step's observations (B, n_obs): the
        decoded measurements, with ``slip`` the calibrated, filtered slip (B, 4) and ``v``
        the observed body speed; fresh arrays, or written into `out` (:func:`measurements`
        of B trains)."""
        b = np.shape(obs)[0] if np.ndim(obs) == 2 else -1
        st = self._rows(b, np.asarray(starts, dtype=bool)) if b >= 0 else self._state
        return self._sense(obs, st, out)

    def preview(self, obs: np.ndarray, b: int) -> dict[str, np.ndarray]:
        """Train `b`'s measurements (a batch of one) that :meth:`update` would give for one
        more observation, leaving the memory unchanged (the terminal observation of an
        episode that ended)."""
        obs = np.asarray(obs, dtype=float).reshape(1, -1)
        return self._sense(obs, {k: v[b:b + 1].copy() for k, v in self._state.items()})

    def _law_inputs(self, m: Mapping[str, np.ndarray], target: np.ndarray | float | None
                    ) -> tuple[Any, ...]:
        """The measurements, targets and memory as the compiled law takes them, checked."""
        st = self._state
        slip = np.ascontiguousarray(m["slip"], dtype=np.float64)
        b = slip.shape[0] if slip.ndim == 2 else -1
        if st.get("latched", np.zeros(0)).shape != (b,):
            raise ValueError(f"command_batch needs the memory of these {b} trains: call "
                             f"update() on their observations first")
        checked = {"slip": slip, "device": np.ascontiguousarray(m["device"], dtype=np.bool_),
                   **{k: np.ascontiguousarray(m[k], dtype=np.float64)
                      for k in ("torque", "v", "decel", "slope", "dist_left")}}
        for k, shape in (("slip", (b, 4)), ("torque", (b, 2)), ("v", (b,)), ("decel", (b,)),
                         ("slope", (b,)), ("dist_left", (b,)), ("device", (b,))):
            if checked[k].shape != shape:
                raise ValueError(f"measurement {k!r} must have shape {shape}, "
                                 f"got {checked[k].shape}")
        tgt = np.asarray(self.slip_target if target is None else target, dtype=np.float64)
        if tgt.shape != (b, 2) or not tgt.flags.c_contiguous:  # a scalar or one per axle
            tgt = np.ascontiguousarray(np.broadcast_to(tgt, (b, 2)))
        return self._law_args(checked, tgt)

    def _law_args(self, m: Mapping[str, np.ndarray], tgt: np.ndarray) -> tuple[Any, ...]:
        """The arguments of :func:`command_rows` (less its outputs), unchecked: `m` as
        :meth:`update` gives it, `tgt` (B, 2) float64."""
        st = self._state
        return (m["slip"], m["torque"], m["v"], m["decel"], m["slope"], m["dist_left"],
                m["device"], tgt, self.min_slip_speed, self.gain_nm, self.damping_nm,
                self.max_torque_nm, self.memory_share, self.probe_rate * self.dt,
                self.hold_speed, self.hold_share, min(self.dt / HOLD_AVERAGE_S, 1.0),
                STOP_RAMP_NM_S * self.dt, self.magnet_slope, st["s_axle"], st["sliding"],
                st["memory"], st["tq_avg"], st["cap"], st["latched"])

    def command_batch(self, m: Mapping[str, np.ndarray],
                      target: np.ndarray | float | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The law on the measurements of :meth:`update` -> (torque (B,2), magnet (B,)),
        one compiled call (:func:`command_rows`) that advances the memory in place.

        `target`: the slip set point, a scalar or per axle (B, 2); default `slip_target`."""
        args = self._law_inputs(m, target)
        b = args[0].shape[0]
        cmd, mag = np.empty((b, 2)), np.empty(b, dtype=np.bool_)
        command_rows(*args, cmd, mag)
        return cmd, mag

    def actions(self, m: Mapping[str, np.ndarray], target: np.ndarray | float | None = None,
                action_dim: int | None = None) -> np.ndarray:
        """:meth:`command_batch` encoded as env actions (B, action_dim) float32
        (`agents.base.encode`), in the same compiled call."""
        args = self._law_inputs(m, target)
        b = args[0].shape[0]
        out = np.empty((b, self.action_dim if action_dim is None else int(action_dim)),
                       dtype=np.float32)
        if out.shape[1] not in (2, 3):
            raise ValueError(f"action_dim must be 2 or 3, got {out.shape[1]}")
        command_encode_rows(*args, out)
        return out

    def sensed(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The quantities the law reads, decoded from a batch of `sensors` observations (the
        slip and the observed body speed come from :meth:`update`)."""
        d = self._dec
        v = d.get(obs, "speed")
        ws = np.column_stack([d.get(obs, f"wheel_speed_{w}") for w in ("11", "12", "21", "22")])
        b = obs.shape[0]
        return {"wheel_speed": ws,
                "torque": np.column_stack([d.get(obs, "torque_1"), d.get(obs, "torque_2")]),
                "v": v, "decel": d.get(obs, "decel"), "slope": d.get(obs, "slope"),
                "dist_left": d.get(obs, "distance_left"),
                "device": (d.get(obs, "device_available") > 0.5 if d.has("device_available")
                           else np.ones(b, bool))}

    def act_batch(self, obs: np.ndarray, episode_start: np.ndarray,
                  target: np.ndarray | None = None) -> np.ndarray:
        return self.actions(self.update(obs, episode_start), target)
