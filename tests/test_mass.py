"""Train mass allowable for braking: the methodology formula and the simulated bisection."""

from __future__ import annotations

import json
import math

import pytest

from envs.scenarios import make_scenario
from train.mass import BestFixedRunner, allowable_mass, check_spec, label, run_fixed
from train.methodology import methodology_mass, methodology_variants, peak_adhesion
from train.sweep import mass_sweep, parallel_map


# ---------------------------------------------------------------------------
# methodology
# ---------------------------------------------------------------------------
def test_methodology_hand_worked_case():
    # psi 0.2, a 10 t locomotive on 4 wheels, 20 per mille, v0 3 m/s, 40 m, w = 7 N/kN, gamma 0.075:
    #   a = 3^2 / (2 * 40) = 0.1125 m/s^2
    #   D = 1.075 * 0.1125 + 9.81 * (20 - 7) / 1000 = 0.1209375 + 0.12753 = 0.2484675 m/s^2
    #   B = 0.2 * 10000 kg * 9.81 * cos(atan 0.02) = 0.2 * 98080.4 = 19616.08 N
    #   Q = (B - 10000 * D) / D = (19616.08 - 2484.675) / 0.2484675 = 68948 kg
    r = methodology_mass(20, psi=0.2, speed_m_s=3.0, path_m=40.0, loco_mass_t=10.0,
                         car_resistance_n_kn=7.0, loco_resistance_n_kn=7.0, inertia_coeff=0.075, g=9.81)
    assert r.decel_m_s2 == pytest.approx(0.1125)
    assert r.braking_force_n == pytest.approx(19616.08, abs=0.05)
    assert r.allowable_mass_t == pytest.approx(68.948, abs=1e-3)
    assert r.limited_by == "adhesion"
    # the device's wheel load: B grows by psi * 4 * N_F = 0.2 * 16000 = 3200 N -> Q by 3200 / D
    d = methodology_mass(20, psi=0.2, loco_mass_t=10.0, car_resistance_n_kn=7.0, loco_resistance_n_kn=7.0,
                         inertia_coeff=0.075, g=9.81, extra_wheel_load_n=4000.0)
    assert d.allowable_mass_t - r.allowable_mass_t == pytest.approx(3200.0 / 0.2484675 / 1000, rel=1e-9)
    # pole friction adds to B one for one
    f = methodology_mass(20, psi=0.2, loco_mass_t=10.0, car_resistance_n_kn=7.0, loco_resistance_n_kn=7.0,
                         inertia_coeff=0.075, g=9.81, pole_friction_n=16000.0)
    assert f.braking_force_n == pytest.approx(r.braking_force_n + 16000.0)


def test_methodology_is_the_textbook_form_with_110():
    # Q = 1000 P psi / (110 a + i - w) - P when 1000 (1 + gamma) / g = 110 and w_l = w_c
    gamma = 110 * 9.81 / 1000 - 1
    for slope in (5, 20, 45):
        r = methodology_mass(slope, psi=0.15, speed_m_s=2.5, loco_mass_t=8.0, car_resistance_n_kn=6.0,
                             loco_resistance_n_kn=6.0, inertia_coeff=gamma, g=9.81)
        a = 2.5**2 / 80
        q = 1000 * 8.0 * 0.15 / (110 * a + slope - 6.0) - 8.0
        assert r.allowable_mass_t == pytest.approx(q, rel=2e-3)  # cos(alpha) ~ 1


def test_methodology_torque_limit_and_bad_inputs():
    r = methodology_mass(30, psi=0.5, max_torque_nm=500.0, wheel_radius_m=0.26)
    assert r.limited_by == "torque"
    assert r.braking_force_n == pytest.approx(4 * 500.0 / 0.26)
    with pytest.raises(ValueError, match="psi"):
        methodology_mass(10, psi=-0.1)
    with pytest.raises(ValueError, match="slope_permille"):
        methodology_mass(float("nan"), psi=0.2)
    with pytest.raises(TypeError, match="speed_m_s"):
        methodology_mass(10, psi=0.2, speed_m_s="3")
    with pytest.raises(ValueError, match="preparation"):
        methodology_mass(10, psi=0.2, prep_time_s=20.0)


def test_peak_adhesion_of_the_dirty_rail_is_the_papers():
    # Fig. 3d: 4450 N at 25 kN
    assert peak_adhesion("dirty", 25000.0, 3.0) == pytest.approx(4450.0 / 25000.0, rel=0.01)
    with pytest.raises(ValueError, match="mud"):
        peak_adhesion("mud")


def test_methodology_gain_grows_with_slope():
    gains = []
    for slope in (10, 30, 40):
        v = methodology_variants(slope)
        base = v["no-device"].allowable_mass_t
        gains.append(v["device-adhesion"].allowable_mass_t / base - 1)
        assert v["device-full"].allowable_mass_t > v["device-adhesion"].allowable_mass_t > base
    assert gains[0] < gains[1] < gains[2]
    assert 0.15 < gains[0] < 0.20  # the wheel load alone: +16 % braking force


# ---------------------------------------------------------------------------
# simulation: bisection over the full model
# ---------------------------------------------------------------------------
def test_simulated_mass_falls_as_slope_rises():
    masses = [allowable_mass(s, policy="fixed:1000").allowable_mass_t for s in (5, 20, 35, 50)]
    assert all(m > 0 for m in masses)
    assert masses[0] > masses[1] > masses[2] > masses[3]


@pytest.mark.parametrize("policy", ["fixed:1000", "best-fixed"])
def test_one_percent_heavier_fails_one_percent_lighter_stops(policy):
    res = allowable_mass(30, policy=policy)
    assert res.limit is None and res.failing_mass_t > res.allowable_mass_t
    base = make_scenario(None, slope_permille=30, rail="dirty", speed_m_s=3.0, device_available=False)
    if policy == "best-fixed":  # the best torque is searched again at each mass
        runner = BestFixedRunner(magnet=False)
        heavy = runner(make_scenario(base, mass_t=1.01 * res.allowable_mass_t))
        light = runner(make_scenario(base, mass_t=0.99 * res.allowable_mass_t))
    else:
        heavy = run_fixed(make_scenario(base, mass_t=1.01 * res.allowable_mass_t), 1000.0, False)
        light = run_fixed(make_scenario(base, mass_t=0.99 * res.allowable_mass_t), 1000.0, False)
    assert not heavy.success and not heavy.wheel_lock and heavy.distance_m >= 40.0
    assert light.success and light.stopped and light.distance_m <= 40.0
    assert res.stop_distance_m == pytest.approx(40.0, abs=0.5)  # the critical train uses the whole path


@pytest.mark.slow
def test_device_raises_the_allowable_mass_on_every_slope():
    for s in (0, 10, 20, 30, 40, 50):
        without = allowable_mass(s, policy="fixed:1000").allowable_mass_t
        with_dev = allowable_mass(s, policy="fixed:1000+magnet").allowable_mass_t
        assert with_dev > without > 0, s
    # the paper's variants, and the load-only device between them (pole friction off)
    b = allowable_mass(40, policy="best-fixed")
    load = allowable_mass(40, policy="best-fixed+load")
    mag = allowable_mass(40, policy="best-fixed+magnet")
    assert mag.allowable_mass_t > load.allowable_mass_t > b.allowable_mass_t
    assert 0.10 < load.allowable_mass_t / b.allowable_mass_t - 1 < 0.30  # the wheel-load gain only
    assert mag.torque_nm > b.torque_nm  # a larger safe torque with the extra wheel load


@pytest.mark.slow
def test_env_policy_through_the_environment():
    with_dev = allowable_mass(40, policy="slip", device=True)
    no_dev = allowable_mass(40, policy="slip", device=False)
    assert with_dev.policy == "slip" and no_dev.policy == "slip[no-device]"
    assert with_dev.allowable_mass_t > no_dev.allowable_mass_t > 0
    assert with_dev.evaluations > 3


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="mud"):
        allowable_mass(10, rail="mud", policy="fixed:1000")
    with pytest.raises(ValueError, match="fixed:abc"):
        allowable_mass(10, policy="fixed:abc")
    with pytest.raises(TypeError, match="policy"):
        allowable_mass(10, policy=3)
    with pytest.raises(ValueError, match="device"):
        allowable_mass(10, policy="best-fixed+magnet", device=False)
    with pytest.raises(ValueError, match="rel_tol"):
        allowable_mass(10, policy="fixed:1000", rel_tol=0.0)
    with pytest.raises(ValueError, match="slope_permille"):
        allowable_mass(80, policy="fixed:1000")
    with pytest.raises(ValueError, match="workers"):
        parallel_map(abs, [1], workers=0)
    with pytest.raises(ValueError, match="backend"):
        parallel_map(abs, [1], backend="slurm")
    assert label("best-fixed+magnet") == "best-fixed+magnet"
    assert label("oracle", device=False) == "oracle[no-device]"


def test_mass_takes_the_one_spec_grammar(capsys):
    from train.cli import main

    assert label("fixed:1147.0+load") == "fixed:1147+load"
    assert label("best-fixed+load") == "best-fixed+load"
    assert label("default") == "learned-seed0"
    assert label("default", device=False) == "learned-seed0[no-device]"
    check_spec("default")  # the shipped model, as in evaluate
    for bad in ("fixed:-5", "fixed:1e9"):
        with pytest.raises(ValueError, match=r"\[0, 2000\] N m"):
            check_spec(bad)
    capsys.readouterr()
    assert main(["mass", "--slopes", "40", "--policy", "fixed:-5", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "[0, 2000] N m" in err and "unknown policy" not in err
    with pytest.raises(SystemExit):
        main(["mass", "--help"])
    helptext = " ".join(capsys.readouterr().out.split())
    assert "+load" in helptext and "default" in helptext


def _sweep_rows(backend: str) -> list[dict]:
    return mass_sweep(["fixed:1000"], [10, 40], workers=2, backend=backend)


@pytest.mark.slow
@pytest.mark.xdist_group("ray")
def test_ray_sweep_equals_process_pool():
    ray = pytest.importorskip("ray")
    pool = _sweep_rows("process")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = _sweep_rows("ray")
    finally:
        ray.shutdown()
    assert [r["slope_permille"] for r in pool] == [10.0, 40.0]
    assert on_ray == pool  # deterministic: the same numbers, bit for bit
    assert pool[0]["allowable_mass_t"] > pool[1]["allowable_mass_t"]
    serial = mass_sweep(["fixed:1000"], [10, 40], workers=1)
    assert serial == pool


def test_mass_command_json(capsys):
    from train.cli import main

    rc = main(["mass", "--slopes", "40", "--policy", "fixed:1000", "--policy", "fixed:1000+magnet",
               "--workers", "1", "--json", "--methodology"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"best-fixed", "fixed:1000", "fixed:1000+magnet", "methodology:no-device",
                        "methodology:device-adhesion", "methodology:device-full"}
    ref = out["best-fixed"]["40"]["allowable_mass_t"]
    row = out["fixed:1000+magnet"]["40"]
    assert row["increment_t"] == pytest.approx(row["allowable_mass_t"] - ref)
    assert row["increment_pct"] == pytest.approx(100 * (row["allowable_mass_t"] / ref - 1))
    assert out["best-fixed"]["40"]["increment_t"] == 0.0
    assert math.isfinite(out["methodology:device-adhesion"]["40"]["increment_pct"])
    assert main(["mass", "--slopes", "40", "--policy", "nonsense-policy", "--workers", "1"]) == 2
