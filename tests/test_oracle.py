"""The oracle is a bound: it stops the cases where a sudden fall of adhesion or a flat creep
curve made its former law lock its wheels, no later than any shipped controller."""

from __future__ import annotations

import numpy as np
import pytest

from agents.baselines import Oracle, best_fixed_torque, fixed_run, run_oracle_kernel, run_success
from envs.rules import LOCK_SLIP
from envs.scenarios import make_scenario
from train.benchmark import make_cases
from train.benchmark.cases import Case
from train.benchmark.running import run_cases

#: 40 t on 10 per mille, dry rail, a patch of mu0 0.06 from 3 to 23 m (the other Polach
#: parameters the dirty rail's): the law that held the peak torque without a slip feedback
#: locked its wheels 60 % of the time here and stopped at 13.8 m
HAND_PATCH = {"mass_t": 40.0, "slope_permille": 10.0, "rail": "dry",
              "rail_sections": [{"start_m": 3.0, "end_m": 23.0, "rail": {"mu0": 0.06}}]}
#: the benchmark cases where that law locked while another controller stopped cleanly
FORMER_FAILURES = (("adhesion", 62), ("patch", 57), ("patch", 63), ("patch", 71), ("patch", 72),
                   ("patch", 10))
#: 168 t on 25.8 per mille, 1.65 m/s, dry with a wet patch from 21.6 m (the benchmark's
#: patch-010): holding each axle at its creep peak to the end balanced the slope's pull at
#: 0.021 m/s, just above the 0.02 m/s of a stop, and crept to the time limit
STEEP_SLOW = {"mass_t": 168.08, "slope_permille": 25.81, "rail": "dry", "speed_m_s": 1.65,
              "rail_sections": [{"start_m": 21.61, "end_m": 37.46, "rail": "wet"}]}
#: the shipped controllers (`minebrake benchmark`'s defaults and the learned seeds)
SHIPPED = ("slip", "slip-bare", "default", "default-bare", "best-fixed+magnet",
           "train/models/learned_seed1.zip", "train/models/learned_seed2.zip")


def test_oracle_passes_a_sudden_fall_of_adhesion_without_locking():
    sc = make_scenario(HAND_PATCH)
    run = run_oracle_kernel(sc)
    assert run.success and not run.locked
    assert run.max_slip < LOCK_SLIP
    # no constant torque with the magnet stops it shorter without lock-up
    best = best_fixed_torque(sc, magnet=True)
    fixed = fixed_run(sc, best.torque_nm, True)
    assert run_success(fixed) and run.distance_m <= fixed.distance_m
    # the env episode brakes alike and agrees
    rows = run_cases((["oracle"], [Case("hand", 0, sc.config(), {}, 0)]))
    assert rows[0]["success"] and rows[0]["lock_time_share"] == 0.0
    assert rows[0]["stop_distance_m"] == pytest.approx(run.distance_m, abs=0.02)


def test_oracle_finishes_the_stop_where_the_creep_peak_balances_the_slope():
    from envs.physics import oracle as O

    run = run_oracle_kernel(make_scenario(STEEP_SLOW))
    assert run.success and not run.locked and run.time_s < 40.0
    # the hold starts below the speed at which a stopped wheel's slip is still no lock-up
    v_eps = make_scenario(STEEP_SLOW).params().numerics.v_eps_m_s
    v_hold = O.STOP_HOLD_SHARE * v_eps * LOCK_SLIP / np.sqrt(1 - LOCK_SLIP ** 2)
    assert v_hold / np.hypot(v_hold, v_eps) < LOCK_SLIP


def test_oracle_reads_the_rail_ahead():
    """0.4 m (0.13 s) before a patch of low adhesion the command falls while the head axle
    is still on the good rail; without the patch it does not."""
    from envs.physics import model as M
    from envs.physics.oracle import oracle_command
    from envs.physics.params import pack

    p_plain = pack(make_scenario({**HAND_PATCH, "rail_sections": []}).params())
    p_patch = pack(make_scenario(HAND_PATCH).params())
    s = M.initial_state(p_plain, 3.0)
    s[M.IM:M.IM + 2] = 1500.0  # the torque already applied
    shift = 2.6  # the head axle 2.6 m from where braking started, the patch at 3 m
    for j in (M.IX, M.IXC):
        s[j] += shift
    s[M.IXW:M.IXW + 4] += shift
    s[M.IXM:M.IXM + 4] += shift
    assert M.rail_law(p_patch, M.wheel_x(s, p_patch, 0))[0] == 0.55  # still on the dry rail
    t_plain = oracle_command(s, p_plain, 0.4, 1.0, 2000.0)
    t_patch = oracle_command(s, p_patch, 0.4, 1.0, 2000.0)
    assert t_patch[0] < 0.5 * t_plain[0]  # released for the patch ahead
    assert t_patch[1] == t_plain[1]  # the rear axle is 2.8 m further back, out of sight


@pytest.mark.slow
def test_oracle_stops_its_former_failures_no_later_than_any_shipped_controller():
    cases = [make_cases(suite, 100)[i] for suite, i in FORMER_FAILURES]
    cases.append(Case("hand", 0, make_scenario(HAND_PATCH).config(), {}, 0))
    rows = run_cases((["oracle", *SHIPPED], cases))
    for case in cases:
        mine = [r for r in rows if r["case"] == case.id]
        oracle = next(r for r in mine if r["policy"] == "oracle")
        others = [r["stop_distance_m"] for r in mine if r["policy"] != "oracle" and r["success"]]
        assert oracle["success"], case.id
        assert oracle["feasible"], case.id  # the kernel run agrees
        assert run_oracle_kernel(make_scenario(case.config)).success, case.id
        assert all(oracle["stop_distance_m"] <= d for d in others), (case.id, oracle, others)


def test_fault_aware_oracle_knows_a_reduced_drive_and_runs_as_the_env():
    """A drive reduced to half its torque: the oracle that knows it commands twice the torque
    and stops, a little later than on healthy drives (the drive ramps at its share of the
    rate); a lost drive costs distance; the env episode applies the same faults and agrees."""
    sc = make_scenario({"mass_t": 60.0, "slope_permille": 10.0, "rail": "wet", "speed_m_s": 3.0})
    healthy = run_oracle_kernel(sc)
    reduced = [{"target": "axle_2", "kind": "reduced", "start_s": 0.0, "share": 0.5}]
    lost = [{"target": "axle_1", "kind": "lost", "start_s": 1.0}]
    r_reduced = run_oracle_kernel(sc, actuator_faults=reduced)
    r_lost = run_oracle_kernel(sc, actuator_faults=lost)
    # a reduced drive also ramps at its share of the rate: the stop grows with the loss
    r_mild = run_oracle_kernel(sc, actuator_faults=[{**reduced[0], "share": 0.8}])
    assert healthy.success and r_reduced.success and r_mild.success
    assert healthy.distance_m <= r_mild.distance_m < r_reduced.distance_m < healthy.distance_m + 2
    assert r_lost.distance_m > healthy.distance_m + 1.0
    from agents.baselines import feasible

    assert feasible(sc) and feasible(sc, reduced) == r_reduced.success
    rows = run_cases((["oracle"], [Case("faults", 0, sc.config(), {"actuator_faults": lost}, 0)]))
    assert rows[0]["success"] == r_lost.success
    assert rows[0]["stop_distance_m"] == pytest.approx(r_lost.distance_m, abs=0.02)
    with pytest.raises(ValueError, match="share"):
        run_oracle_kernel(sc, actuator_faults=[{**reduced[0], "share": 1.5}])


@pytest.mark.parametrize("cases", (100, 20))
def test_no_shipped_controller_succeeds_where_the_oracle_fails(cases):
    """The shipped reference results (every shipped controller on the default and the quick
    benchmark): no success on a case the oracle does not stop, in any suite."""
    import json

    from train import references

    data = json.loads((references.REFERENCES_DIR / references.file_name(cases)).read_text())
    found = {(suite, policy): m["infeasible_successes"]
             for suite, by_policy in data["results"].items()
             for policy, m in by_policy.items()}
    assert found and set(found.values()) == {0}, {k: v for k, v in found.items() if v}
