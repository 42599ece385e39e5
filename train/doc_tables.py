"""Tables of the docs that a deterministic run of the env gives, rendered as the docs print them.

    python -m train.doc_tables rewards    # the reward table of docs/env.md
    python -m train.doc_tables energy     # the energy balance the docs quote

tests/test_doc_figures.py checks that the docs hold exactly these figures.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: the fixed programs of the reward table: scenario, torque per wheel (N m), magnet lowered
REWARD_PROGRAMS: tuple[tuple[str, float, bool], ...] = tuple(
    (scenario, torque, magnet)
    for scenario in ("paper-stage2", "slope-10")
    for magnet, torques in ((False, (0.0, 1100.0, 2000.0)), (True, (1147.0, 1300.0, 2000.0)))
    for torque in torques)
REWARD_SEED = 0
REWARD_HEADER = ("| scenario | torque, N m | magnet | outcome | lock | Σ cost | return | components |\n"
                 "|---|---|---|---|---|---|---|---|")


def run_fixed_program(scenario: str, torque_nm: float, magnet: bool,
                      seed: int = REWARD_SEED) -> dict[str, Any]:
    """One episode of the default env (the `full` observation, ideal sensors) under a constant
    torque and magnet command: its end, lock-up, summed cost, return and reward components."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the env)
    from envs.mine_train_env import torque_to_action
    from envs.registration import ENV_ID

    env = gym.make(ENV_ID, scenario=scenario)
    try:
        env.reset(seed=seed)
        action = np.array([torque_to_action(torque_nm), 1.0 if magnet else -1.0], np.float32)
        total, cost, parts = 0.0, 0.0, {}
        terminated = truncated = False
        info: dict[str, Any] = {}
        while not (terminated or truncated):
            _, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            cost += float(info["cost"])
            for key, value in info["reward_components"].items():
                parts[key] = parts.get(key, 0.0) + float(value)
    finally:
        env.close()
    return {"end_reason": info["end_reason"], "distance_m": float(info["distance_m"]),
            "wheel_lock": bool(info["wheel_lock"]), "success": bool(info["success"]),
            "cost": cost, "return": total, "components": parts, "truncated": bool(truncated)}


def _outcome(r: dict[str, Any]) -> str:
    reason = "time limit" if r["truncated"] and not r["end_reason"] else r["end_reason"]
    text = f"{reason} at {r['distance_m']:.1f} m"
    if reason == "stopped" and r["wheel_lock"]:
        text += ", locked"
    return text


def _components(r: dict[str, Any]) -> str:
    from envs.config import REWARD_KEYS

    text = ", ".join(f"{k} {r['components'][k]:.1f}" for k in REWARD_KEYS
                     if round(r["components"].get(k, 0.0), 1) != 0.0)
    if r["end_reason"] == "stopped" and not r["success"]:
        text += " (no stop bonus: not a success)"
    return text


def reward_table() -> str:
    """The reward table of docs/env.md: each fixed program's episode on `seed=0`, the best
    return of each scenario in bold."""
    runs = [(s, t, m, run_fixed_program(s, t, m)) for s, t, m in REWARD_PROGRAMS]
    best = {s: max(r["return"] for s2, _, _, r in runs if s2 == s) for s, _, _, _ in runs}
    lines = [REWARD_HEADER]
    for scenario, torque, magnet, r in runs:
        ret = f"{r['return']:.1f}"
        if r["return"] == best[scenario]:
            ret = f"**{ret}**"
        lines.append(f"| {scenario} | {torque:.0f} | {'down' if magnet else 'raised'} | "
                     f"{_outcome(r)} | {'yes' if r['wheel_lock'] else 'no'} | {r['cost']:.0f} | "
                     f"{ret} | {_components(r)} |")
    return "\n".join(lines)


#: the runs whose energy balance the physics tests check (tests/test_physics.py,
#: tests/test_load_transfer.py, tests/test_rail_sections.py): name -> (scenario, fields,
#: fixed program (torque N m, magnet) or None for the scenario's own, simulated seconds)
ENERGY_RUNS: dict[str, tuple[str, dict[str, Any], tuple[float, bool] | None, float]] = {
    "paper-stage1": ("paper-stage1", {}, None, 25.0),
    "paper-stage2": ("paper-stage2", {}, None, 25.0),
    "stage 2, curve R 80 m, 20 per mille": (
        "paper-stage2", {"curve_radius_m": 80.0, "slope_permille": 20.0}, None, 25.0),
    "stage 2, 20 per mille, 1400 N m + magnet, no load transfer": (
        "paper-stage2", {"load_transfer": False, "slope_permille": 20.0}, (1400.0, True), 25.0),
    "stage 2, 20 per mille, 1400 N m + magnet, load transfer": (
        "paper-stage2", {"load_transfer": True, "slope_permille": 20.0}, (1400.0, True), 25.0),
    "stage 2, wet patch 8-16 m, 1500 N m + magnet": (
        "paper-stage2", {"rail_sections": [{"start_m": 8.0, "end_m": 16.0, "rail": "wet"}]},
        (1500.0, True), 30.0),
}


def energy_balance(integrator: str = "fast",
                   names: tuple[str, ...] | None = None) -> dict[str, float]:
    """|dE - W| / |W| of each run of ENERGY_RUNS: the change of the mechanical energy against
    the work of the non-conservative forces (braking, creep, resistance), on `integrator`
    ("fast": the compiled kernel at `Numerics.dt_s`; "reference": Radau at rtol 1e-7)."""
    from envs.scenarios import make_scenario
    from envs.simulate import FixedProgram, simulate

    out = {}
    for name in names or tuple(ENERGY_RUNS):
        scenario, fields, program, t_end = ENERGY_RUNS[name]
        kwargs: dict[str, Any] = {"t_end": t_end}
        if integrator == "reference":
            kwargs.update(integrator="reference", rtol=1e-7, atol=1e-8)
        prog = FixedProgram(program[0], magnet=program[1]) if program else None
        tr = simulate(make_scenario(scenario, **fields), prog, **kwargs)
        e0, e1 = tr.energy_j
        out[name] = abs((e1 - e0) - tr.work_nc_j) / abs(tr.work_nc_j)
    return out


def sci(x: float) -> str:
    """One significant digit as the docs write it: 0.00088 -> '9e-4'."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def energy_range(integrator: str = "fast", names: tuple[str, ...] | None = None) -> str:
    """The docs' figure: 'LO to HI' of energy_balance (one significant digit)."""
    values = energy_balance(integrator, names).values()
    return f"{sci(min(values))} to {sci(max(values))}"


def main(argv: list[str] | None = None) -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table", choices=("rewards", "energy"))
    args = ap.parse_args(argv)
    if args.table == "rewards":
        print(reward_table())
        return
    for name, value in energy_balance().items():
        print(f"{name:60s} |dE - W| / |W| {sci(value)}")
    print(f"fast kernel, every run: {energy_range()}")


if __name__ == "__main__":
    main()
