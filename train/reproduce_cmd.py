"""`minebrake reproduce`: the paper's Figs. 3-6 as PNG and reproduction.md beside its numbers."""

from __future__ import annotations

import argparse
import json

from .reproduce import FIG5_TORQUES, FIG6_SLOPES, reproduce
from .sweep import BACKENDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="regenerate the paper's Figs. 3-6 and reproduction.md")
    p.add_argument("--out", default="reproduction", help="output folder (default: ./reproduction)")
    p.add_argument("--slopes", type=float, nargs="+", default=list(FIG6_SLOPES),
                   help="Fig. 6 slopes, per mille (default: 5 10 ... 50)")
    p.add_argument("--torques", type=float, nargs="+", default=list(FIG5_TORQUES),
                   help="Fig. 5 constant torques, N m (default: 200 300 ... 2000)")
    p.add_argument("--workers", type=int, default=None, help="parallel workers for Fig. 6")
    p.add_argument("--backend", choices=BACKENDS, default="process")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .files import check_out_dir

    check_out_dir(args.out, "--out")  # before any work; reproduction.md is written last
    res = reproduce(args.out, slopes=args.slopes, torques=args.torques, workers=args.workers,
                    backend=args.backend)
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    s1, s2 = res["stage1"], res["stage2"]
    print(f"Fig. 3 (paper-stage1): peak {s1['peak_force_n']:.0f} N (paper 4450), "
          f"locked {s1['locked_force_n'] or 0:.0f} N (paper 1640), path {s1['distance_m']:.1f} m")
    print(f"Fig. 4 (paper-stage2): N {s2['wheel_load_braking_n']:.0f} N (paper 29000), "
          f"slip {s2['steady_slip']:.4f} (paper 0.008), stop {s2['distance_m']:.1f} m (paper 30)")
    f5 = res["fig5"]
    print(f"Fig. 5: largest safe torque {f5[0]['safe_torque_nm']:.0f} -> {f5[1]['safe_torque_nm']:.0f} N m, "
          f"+{res['safe_torque_rise_pct']:.1f} % (paper +15 %)")
    print("Fig. 6 (t):", json.dumps(res["fig6"]))
    print("written:", ", ".join(res["files"]))
    return 0
