"""Rail sections along the braking path (issue 11, suite c): a wet or dirty patch from some metre.

The scenario field `rail_sections`, its validation, the physics (each wheel on the law of the
rail under it, blended over RAIL_EDGE_M at the edges), the env and `minebrake simulate`.
"""

from __future__ import annotations

import warnings
from dataclasses import FrozenInstanceError
from dataclasses import replace as dc_replace

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the env)
from envs.physics import model as M
from envs.physics.measure import MI, NM, measure
from envs.physics.oracle import oracle_command
from envs.physics.params import (
    NP, P, P_m_cl, P_n_rs, RAIL_CONDITIONS, RAIL_EDGE_M, RailSection, TrainParams,
    creep_coefficient, pack, validate,
)
from envs.scenarios import make_scenario
from envs.simulate import FixedProgram, simulate
from envs.vector_env import MineTrainBrakingVectorEnv
from train.cli import main as cli_main

ENV_ID = envs.registration.ENV_ID
WET = {"start_m": 8.0, "end_m": 16.0, "rail": "wet"}
A_P = TrainParams().loco.half_wheelbase_m


def _sec(start: float, end: float, rail="wet") -> dict:
    return {"start_m": start, "end_m": end, "rail": rail}


# -- the scenario field -------------------------------------------------------------------

@pytest.mark.parametrize("sections, err, match", [
    ([_sec(5, 15), _sec(10, 20, "dry")], ValueError,
     r"rail_sections': sections 0 \(5\.0-15\.0 m\) and 1 \(10\.0-20\.0 m\) overlap"),
    ([_sec(15, 25), _sec(5, 10, "dry")], ValueError, r"rail_sections.*sorted by start_m"),
    ([_sec(5, 5)], ValueError, r"rail_sections'\[0\] must have start_m < end_m.*5\.0"),
    ([_sec(9, 4)], ValueError, r"rail_sections'\[0\] must have start_m < end_m"),
    ([_sec(-1, 5)], ValueError, r"rail_sections'\[0\]\.start_m must be >= 0.*-1"),
    ([_sec(1, float("inf"))], ValueError, r"rail_sections'\[0\]\.end_m must be finite"),
    ([_sec(float("nan"), 3)], ValueError, r"rail_sections'\[0\]\.start_m must be finite"),
    ([_sec(i, i + 1) for i in range(4)], ValueError, r"rail_sections' has 4 sections; at most 3"),
    ([{**_sec(1, 2), "mu0": 0.3}], ValueError, r"rail_sections'\[0\] has unknown key.*'mu0'"),
    ([{"start_m": 1, "end_m": 2}], ValueError, r"rail_sections'\[0\] lacks key.*'rail'"),
    ([_sec(1, 2, "ice")], ValueError, r"rail_sections'\[0\]\.rail: unknown rail condition 'ice'"),
    ([_sec(1, 2, {"mu0": -0.1})], ValueError, r"rail_sections'\[0\]\.rail: adhesion\.mu0"),
    ([_sec(1, 2, {"mux": 0.1})], ValueError, r"rail_sections'\[0\]\.rail: unknown adhesion"),
    ([_sec(1, 2), _sec(3, 4, 7)], TypeError, r"rail_sections'\[1\]\.rail"),
    ("wet", TypeError, r"rail_sections' must be a list"),
    (_sec(1, 2), TypeError, r"rail_sections' must be a list"),
    ([5.0], TypeError, r"rail_sections'\[0\] must be a dict"),
    ([_sec(True, 2)], TypeError, r"rail_sections'\[0\]\.start_m must be a number"),
])
def test_bad_sections_raise_naming_the_field(sections, err, match):
    with pytest.raises(err, match=match):
        make_scenario(rail_sections=sections)


def test_sections_may_touch_and_normalise_like_rail():
    rail = {"mu0": 0.15, "A": 0.3}
    sc = make_scenario("paper-stage2", rail_sections=[_sec(2, 5, "dry"), _sec(5, 9.5, rail)])
    assert sc.rail_sections == ((2.0, 5.0, "dry"), (5.0, 9.5, (("A", 0.3), ("mu0", 0.15))))
    assert sc.config()["rail_sections"] == [_sec(2.0, 5.0, "dry"), _sec(5.0, 9.5, rail)]
    assert hash(sc) == hash(make_scenario(sc)) and make_scenario(sc) == sc
    assert make_scenario(sc.config()).rail_sections == sc.rail_sections  # round trip
    with pytest.raises(FrozenInstanceError):
        sc.rail_sections = ()  # type: ignore[misc]
    # everything else of the scenario stays as it was
    assert dc_replace(sc, rail_sections=()) == make_scenario("paper-stage2")
    assert make_scenario().rail_sections == () and make_scenario().config()["rail_sections"] == []
    tp = sc.params()
    assert [s.adhesion for s in tp.rail_sections] == [
        RAIL_CONDITIONS["dry"], dc_replace(RAIL_CONDITIONS["dirty"], mu0=0.15, A=0.3)]


def test_train_params_validate_their_sections():
    base = TrainParams()
    with pytest.raises(ValueError, match=r"rail_sections: sections 0 .* overlap"):
        validate(dc_replace(base, rail_sections=(RailSection(0.0, 5.0), RailSection(4.0, 6.0))))
    with pytest.raises(ValueError, match=r"rail_sections\[0\]\.adhesion\.A"):
        bad = dc_replace(RAIL_CONDITIONS["wet"], A=2.0)
        validate(dc_replace(base, rail_sections=(RailSection(0.0, 5.0, bad),)))
    with pytest.raises(ValueError, match="rail_sections is a tuple of RailSection"):
        base.replace(rail_sections={"start_m": 1.0})


def test_packed_slots_are_appended_at_the_end():
    assert P_m_cl == 69 and P_n_rs == 70 and NP == len(P)  # no existing slot moved
    plain = pack(TrainParams())
    wet = RAIL_CONDITIONS["wet"]
    p = pack(dc_replace(TrainParams(), rail_sections=(RailSection(8.0, 16.0, wet),)))
    assert np.array_equal(p[:P_n_rs], plain[:P_n_rs]) and plain[P_n_rs] == 0.0
    assert p[P_n_rs] == 1.0 and p[P["rs_edge"]] == RAIL_EDGE_M
    # the track frame: the head axle starts a_p ahead of the body's centre
    assert p[P["rs1_start"]] == 8.0 + A_P and p[P["rs1_end"]] == 16.0 + A_P
    assert p[P["rs1_mu0"]] == wet.mu0 and p[P["rs1_kS"]] == wet.kS
    assert p[P["rs1_C_N13"]] == creep_coefficient(wet, TrainParams().loco.wheel_radius_m)
    assert np.all(p[P["rs2_start"]:P["release_M"]] == 0.0)  # the unused section groups


# -- the law under a wheel -----------------------------------------------------------------

def _packed(*sections: RailSection, rail: str = "dirty") -> np.ndarray:
    return pack(dc_replace(TrainParams(), adhesion=RAIL_CONDITIONS[rail],
                           rail_sections=tuple(sections)))


def test_rail_law_blends_linearly_over_the_edge():
    wet, dirty = RAIL_CONDITIONS["wet"], RAIL_CONDITIONS["dirty"]
    p = _packed(RailSection(8.0, 16.0, wet))
    h = 0.5 * RAIL_EDGE_M
    at = lambda s: M.rail_law(p, s + A_P)  # noqa: E731  (path metres -> track frame)
    assert at(8.0 - h - 1e-9) == tuple(p[P[k]] for k in ("mu0", "A", "B", "kA", "kS", "C_N13"))
    assert at(8.0 + h)[:5] == (wet.mu0, wet.A, wet.B, wet.kA, wet.kS)  # exactly the patch's law
    assert at(12.0)[0] == wet.mu0 and at(16.0 + h + 1e-9)[0] == dirty.mu0
    assert at(8.0)[0] == pytest.approx(0.5 * (wet.mu0 + dirty.mu0), rel=1e-12)
    assert at(16.0 - 0.5 * h)[1] == pytest.approx(0.75 * wet.A + 0.25 * dirty.A, rel=1e-12)
    xs = np.linspace(8.0 - 2 * h, 8.0 + 2 * h, 41)
    mu = np.array([at(x)[0] for x in xs])
    assert np.all(np.diff(mu) >= 0.0) and np.max(np.diff(mu)) < 0.06 * (wet.mu0 - dirty.mu0)
    # two touching sections hand over from one law to the other, the base rail takes nothing
    q = _packed(RailSection(2.0, 5.0, RAIL_CONDITIONS["dry"]), RailSection(5.0, 9.0, wet))
    assert M.rail_law(q, 5.0 + A_P)[0] == pytest.approx(0.5 * (0.55 + wet.mu0), rel=1e-12)


def test_peak_search_oracle_and_mu0_use_the_wheels_own_rail():
    wet = RAIL_CONDITIONS["wet"]
    plain = _packed()
    patch = _packed(RailSection(0.0, 1.0, wet))
    wet_only = _packed(rail="wet")
    s = M.initial_state(plain, 3.0)
    for j in (M.IX, M.IXC):
        s[j] += 0.5
    s[M.IXW:M.IXW + 4] += 0.5  # head wheels at 0.5 m, on the patch; rear wheels at -0.9 m
    s[M.IXM:M.IXM + 4] += 0.5
    Q = 25000.0
    assert M.peak_creep_force_at(patch, M.wheel_x(s, patch, 0), Q, 3.0) \
        == M.peak_creep_force(wet_only, Q, 3.0)
    assert M.peak_creep_force_at(patch, M.wheel_x(s, patch, 2), Q, 3.0) \
        == M.peak_creep_force(plain, Q, 3.0)
    t_plain = oracle_command(s, plain, 1.0, 0.97, 2500.0)
    t_patch = oracle_command(s, patch, 1.0, 0.97, 2500.0)
    assert t_patch[0] > t_plain[0] * 1.3  # the wet peak (6.7 kN) under the head axle
    # the rear axle, on the dirty rail 0.9 m behind the patch, reaches the better rail within
    # the oracle's look-ahead: its torque rises early
    assert t_plain[1] < t_patch[1] <= t_patch[0]
    m = np.empty(NM)
    measure(s, np.zeros(2), np.zeros(4), patch, m)
    assert m[MI["mu0"]] == wet.mu0
    measure(s, np.zeros(2), np.zeros(4), plain, m)
    assert m[MI["mu0"]] == RAIL_CONDITIONS["dirty"].mu0
    # the peak-slip measurement (the lock-up rule's) of sliding wheels, each on its own rail
    s[M.NQ + M.IPW:M.NQ + M.IPW + 4] *= 0.5  # relative slip 0.5 on every wheel
    peaks = {}
    for name, packed in (("patch", patch), ("plain", plain), ("wet", wet_only)):
        measure(s, np.zeros(2), np.zeros(4), packed, m)
        peaks[name] = m[MI["peak_slip_11"]:MI["peak_slip_11"] + 4].copy()
    assert np.all(peaks["patch"] > 0.0) and peaks["wet"][0] != peaks["plain"][0]
    assert np.array_equal(peaks["patch"][:2], peaks["wet"][:2])
    assert np.array_equal(peaks["patch"][2:], peaks["plain"][2:])


# -- runs through a patch --------------------------------------------------------------------

@pytest.fixture(scope="module")
def wet_patch_runs():
    """1500 N m, magnet down, dirty rail: it locks at ~9.7 m; a wet patch 8-16 m holds it."""
    prog = FixedProgram(1500.0, magnet=True)
    with_patch = simulate(make_scenario("paper-stage2", rail_sections=[WET]), prog, t_end=30.0)
    without = simulate(make_scenario("paper-stage2"), prog, t_end=30.0)
    return with_patch, without


def test_wet_patch_changes_the_creep_force_on_it_and_not_before(wet_patch_runs):
    a, b = wet_patch_runs
    h = 0.5 * RAIL_EDGE_M
    xa = a.states[:, M.IXW]  # head wheel 11's path position (its own coordinate, 0 at t = 0)
    mu = a.series("mu0")
    before, on, after = xa < 8.0 - h, (xa > 8.0 + h) & (xa < 16.0 - h), xa > 16.0 + h
    assert before.sum() > 100 and on.sum() > 100 and after.sum() > 100
    assert np.all(mu[before] == RAIL_CONDITIONS["dirty"].mu0)
    assert np.all(mu[on] == RAIL_CONDITIONS["wet"].mu0)
    assert np.all(mu[after] == RAIL_CONDITIONS["dirty"].mu0)
    n = min(len(a.t), len(b.t))
    pre = before[:n]
    # before the patch the runs are the same, bit for bit
    assert np.array_equal(a.F[:n][pre], b.F[:n][pre]) and np.array_equal(a.states[:n][pre],
                                                                          b.states[:n][pre])
    # on it the dirty run has locked (~2 kN) while the wet patch holds the wheel (> 5 kN)
    late_on = on[:n] & (xa[:n] > 11.0)
    assert late_on.sum() > 50
    assert np.all(a.F[:n][late_on, 0] > b.F[:n][late_on, 0] + 2000.0)
    assert b.locked[:n][late_on, 0].all() and not a.locked[on, 0].any()
    assert a.summary()["stop_distance_m"] < 0.6 * b.summary()["stop_distance_m"]


def test_energy_balance_through_a_patch(wet_patch_runs):
    a, _ = wet_patch_runs
    e0, e1 = a.energy_j
    assert a.stopped and abs(a.work_nc_j) > 1e5
    assert abs((e1 - e0) - a.work_nc_j) < 0.01 * abs(a.work_nc_j)


def test_far_sections_change_nothing_bit_for_bit(wet_patch_runs):
    _, b = wet_patch_runs
    far = make_scenario("paper-stage2", rail_sections=[_sec(200.0, 210.0)])
    c = simulate(far, FixedProgram(1500.0, magnet=True), t_end=30.0)
    assert np.array_equal(c.states, b.states) and np.array_equal(c.meas, b.meas)


def test_no_sections_evaluate_the_packed_base_law_bit_for_bit():
    p = pack(make_scenario("paper-stage2").params())
    tr = simulate("paper-stage2", t_end=6.0)
    s = tr.states[-1]
    acc, act, aux = np.empty(M.NQ), np.empty(6), np.empty(M.NA)
    M.evaluate(s, np.full(2, 1147.0), np.ones(4), p, acc, act, aux)
    for k in range(4):
        vw, om = s[M.NQ + M.IXW + k], s[M.NQ + M.IPW + k]
        V = np.sqrt(vw * vw + p[P["v_eps"]] ** 2)
        F, kF = M.polach(aux[M.A_N + k], vw - p[P["r"]] * om, V, p[P["mu0"]], p[P["A"]],
                         p[P["B"]], p[P["kA"]], p[P["kS"]], p[P["C_N13"]])
        assert aux[M.A_F + k] == F and aux[M.A_KF + k] == kF


def test_fast_kernel_matches_reference_across_a_patch():
    # wet rail, a dirty patch 6-12 m: at 1400 N m the head wheels lock on the patch and
    # recover on the wet rail after it
    sc = make_scenario("paper-stage2", rail="wet", rail_sections=[_sec(6.0, 12.0, "dirty")])
    prog = FixedProgram(1400.0, magnet=True)
    fast = simulate(sc, prog, t_end=30.0)
    ref = simulate(sc, prog, t_end=30.0, integrator="reference", rtol=1e-7, atol=1e-8)
    assert fast.stopped and ref.stopped
    for tr in (fast, ref):
        locked_x = tr.states[tr.locked[:, 0], M.IXW]
        assert locked_x.size and locked_x.min() > 6.0 and locked_x.max() < 16.0
    f, r = fast.summary()["stop_distance_m"], ref.summary()["stop_distance_m"]
    assert f == pytest.approx(r, rel=0.005)
    n = min(len(fast.t), len(ref.t)) - 1
    assert np.allclose(fast.t[:n], ref.t[:n])
    assert np.max(np.abs(fast.x[:n] - ref.x[:n])) < 0.005 * r
    plain = simulate(make_scenario("paper-stage2", rail="wet"), prog, t_end=30.0)
    assert abs(plain.summary()["stop_distance_m"] - f) > 0.02 * f  # the patch matters


# -- the env and the command -----------------------------------------------------------------

def _run(env, steps: int = 200):
    infos = [env.reset(seed=0)[1]]
    for _ in range(steps):
        *_, term, trunc, info = env.step(np.array([0.5, 1.0], np.float32))
        infos.append(info)
        if term or trunc:
            break
    return infos


def test_env_takes_sections_through_scenario_options_and_randomize():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the passive checker warns on shared info objects
        env = gym.make(ENV_ID, scenario={"rail": "dirty", "rail_sections": [WET]})
        infos = _run(env)
    assert all(i["scenario"]["rail_sections"] == [WET] for i in infos)
    for i0, i1 in zip(infos, infos[1:]):
        assert i0["scenario"]["rail_sections"] is not i1["scenario"]["rail_sections"]
        assert i0["scenario"]["rail_sections"][0] is not i1["scenario"]["rail_sections"][0]
    assert env.unwrapped.sim.params.rail_sections[0].adhesion == RAIL_CONDITIONS["wet"]

    env = gym.make(ENV_ID, scenario="paper-stage2")
    _, info = env.reset(seed=0, options={"rail_sections": [WET]})
    assert info["scenario"]["rail_sections"] == [WET] and info["scenario"]["name"] == "custom"
    _, info = env.reset(seed=0)
    assert info["scenario"]["rail_sections"] == []
    with pytest.raises(ValueError, match="rail_sections.*overlap"):
        env.reset(seed=0, options={"rail_sections": [_sec(1, 5), _sec(4, 6)]})

    choices = [[], [WET], [_sec(0.0, 3.0, "dry"), _sec(20.0, 30.0, {"mu0": 0.12})]]
    env = gym.make(ENV_ID, scenario="paper-stage2", randomize={"rail_sections": choices})
    seen = [env.reset(seed=s)[1]["scenario"]["rail_sections"] for s in range(12)]
    assert all(x in choices for x in seen) and len({repr(x) for x in seen}) == 3
    with pytest.raises(ValueError, match=r"rail_sections'\[0\]\.rail: unknown rail condition"):
        gym.make(ENV_ID, randomize={"rail_sections": [[], [_sec(1, 2, "ice")]]})


def test_env_mu0_observation_crosses_the_patch():
    env = gym.make(ENV_ID, scenario={"rail_sections": [WET]}, observation="full")
    env.reset(seed=0)
    sim = env.unwrapped.sim
    seen = []
    for _ in range(200):
        *_, term, trunc, info = env.step(np.array([0.3, 1.0], np.float32))
        seen.append((sim.state[M.IXW], sim.measurements[MI["mu0"]]))
        if term or trunc:
            break
    x, mu = np.array(seen).T
    h = 0.5 * RAIL_EDGE_M
    assert np.all(mu[x < 8.0 - h] == RAIL_CONDITIONS["dirty"].mu0) and np.any(x < 8.0 - h)
    assert np.all(mu[(x > 8.0 + h) & (x < 16.0 - h)] == RAIL_CONDITIONS["wet"].mu0)
    assert np.any((x > 8.0 + h) & (x < 16.0 - h))


def test_vector_env_infos_are_fresh_section_lists():
    rail = {"mu0": 0.2, "A": 0.3}
    sections = [_sec(5.0, 9.0, rail)]
    venv = MineTrainBrakingVectorEnv(num_envs=2, scenario={"rail_sections": sections})
    _, i0 = venv.reset(seed=0)
    *_, i1 = venv.step(np.zeros((2, 2), np.float32))
    *_, i2 = venv.step(np.zeros((2, 2), np.float32))
    for i in (i0, i1, i2):
        assert list(i["scenario"]["rail_sections"]) == [sections, sections]
    a, b = i1["scenario"]["rail_sections"], i2["scenario"]["rail_sections"]
    assert a[0] is not b[0] and a[0] is not a[1]
    assert a[0][0] is not b[0][0] and a[0][0]["rail"] is not b[0][0]["rail"]
    a[0][0]["rail"]["mu0"] = 9.0  # a user's edit reaches no later info
    *_, i3 = venv.step(np.zeros((2, 2), np.float32))
    assert i3["scenario"]["rail_sections"][0] == sections


def test_simulate_command_takes_rail_sections(capsys):
    assert cli_main(["simulate", "--scenario", "paper-stage2", "--torque", "1500",
                     "--rail-section", "8:16:wet", "--json"]) == 0
    assert '"wheel_lock": true' in capsys.readouterr().out  # it locks after the patch
    assert cli_main(["simulate", "--rail-section", "8:16:wet",
                     "--rail-section", "10:20:dry"]) == 2
    assert "scenario field 'rail_sections'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli_main(["simulate", "--rail-section", "8:16"])
    assert exc.value.code == 2 and "START:END:RAIL" in capsys.readouterr().err
