"""`minebrake simulate`: one braking run of a scenario with a fixed torque program."""

from __future__ import annotations

import argparse
import json

from envs.physics.params import RAIL_CONDITIONS
from envs.scenarios import make_scenario, scenario_names
from envs.simulate import PAPER_PROGRAMS, FixedProgram, simulate


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate one braking run (fixed torque, magnet on/off)")
    p.add_argument("--scenario", default="paper-stage1", help=f"one of {scenario_names()}")
    p.add_argument("--mass", type=float, help="trailing car-string mass, t")
    p.add_argument("--slope", type=float, help="downhill slope, per mille (0..50)")
    p.add_argument("--rail", help="rail condition: dry, wet, dirty, sanded")
    p.add_argument("--speed", type=float, help="initial speed, m/s")
    p.add_argument("--rail-section", type=rail_section, action="append", metavar="START:END:RAIL",
                   help="a stretch of other rail from START to END m along the braking path (0 = "
                        "the head axle at the start), e.g. 8:16:wet; repeatable, up to 3, sorted "
                        "and apart")
    p.add_argument("--torque", type=float,
                   help="braking torque command per wheel, N m (default: the paper's 1147)")
    p.add_argument("--magnet", choices=["on", "off"],
                   help="lower the magnetic rail device (default: on for paper-stage2 only)")
    p.add_argument("--load-transfer", choices=["on", "off"],
                   help="load transfer between the axles (default: on, off for the paper's "
                        "scenarios, which keep the paper's model)")
    p.add_argument("--t-end", type=float, default=60.0, help="simulated time limit, s")
    p.add_argument("--integrator", choices=["fast", "reference"], default="fast")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def rail_section(text: str) -> dict[str, object]:
    """One ``--rail-section START:END:RAIL`` as a scenario's rail-section dict (the scenario
    checks the numbers, the order and the overlaps)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(
            f"expected START:END:RAIL (metres, metres, one of {sorted(RAIL_CONDITIONS)}), "
            f"e.g. 8:16:wet; got {text!r}")
    try:
        start, end = float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"START and END must be numbers of metres in START:END:RAIL, got {text!r}") from None
    if parts[2] not in RAIL_CONDITIONS:
        raise argparse.ArgumentTypeError(
            f"unknown rail condition {parts[2]!r} in {text!r}; known: {sorted(RAIL_CONDITIONS)}")
    return {"start_m": start, "end_m": end, "rail": parts[2]}


def run(args: argparse.Namespace) -> int:
    overrides = {k: v for k, v in {
        "mass_t": args.mass, "slope_permille": args.slope, "rail": args.rail,
        "speed_m_s": args.speed, "rail_sections": args.rail_section,
        "load_transfer": None if args.load_transfer is None else args.load_transfer == "on",
    }.items() if v is not None}
    sc = make_scenario(args.scenario, **overrides)
    # the braking program: the paper's for its scenarios (stage 1 for the others),
    # with --torque / --magnet overriding its parts
    base = PAPER_PROGRAMS.get(args.scenario, PAPER_PROGRAMS["paper-stage1"])
    program = FixedProgram(base.torque_nm if args.torque is None else args.torque,
                           base.magnet if args.magnet is None else args.magnet == "on")
    summary = simulate(sc, program, t_end=args.t_end, integrator=args.integrator).summary()
    if args.json:
        print(json.dumps(summary))
    else:
        for key, value in summary.items():
            print(f"{key:24s} {value}")
    return 0
