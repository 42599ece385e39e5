"""Which set points a learned slip-target model chooses on each rail. Prints figures.

    python bench/learned_targets.py SPEC [SPEC ...] [--mass 60 --slope 25 --speed 3.5]
    python bench/learned_targets.py SPEC [SPEC ...] --case adhesion-035 [--dev]

SPEC is a saved model of ``--controller slip-setpoint`` (``default`` or a path). On one
scenario (the mass, slope and speed given) for each named rail, with and without the
device, it prints the mean slip target of each axle the model sets after the first 2 s
(while the torque ramps up the targets do not matter) and the stop distance. A model that
reads the rail from what it measures sets about 0.02-0.03 on a dirty rail and 0.1-0.2 on a
wet one (bench/target_bound.py: the best fixed set points); one that sets the same targets
on every rail has learned little beyond the slip controller's own set point. With ``--case``
it runs one benchmark case instead (its train, rail and sensors, as `minebrake benchmark`
draws it; with ``--dev`` the development set's case of that name, as `bench/dev_set.py`
draws it), to see the targets behind a lost case.
"""

from __future__ import annotations

import argparse

import numpy as np
from machine import header  # bench/machine.py, beside this script

import agents.learned as learned
from agents.loading import load_policy
from envs.scenarios import RAILS
from train.benchmark import Case, development_cases, make_cases
from train.evaluation import _policy_env_kwargs, make_env

SKIP_S = 2.0


def targets_on(pol, config: dict, env_kwargs: dict | None = None, seed: int = 0
               ) -> tuple[np.ndarray, float, bool]:
    """Mean per-axle target after SKIP_S, the distance and success of one episode."""
    seen: list[np.ndarray] = []
    core_act = learned.SetpointCore.act

    def act(core, action):  # record the targets the policy sets, then act as usual
        seen.append(learned.targets_from_action(action)[0])
        return core_act(core, action)

    env = make_env(config, **_policy_env_kwargs(pol, env_kwargs or {}))
    learned.SetpointCore.act = act
    try:
        obs, _ = env.reset(seed=seed)
        pol.bind(env)
        pol.reset()
        start = True
        while True:
            a, _ = pol.predict(obs, episode_start=np.array([start]))
            start = False
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
    finally:
        learned.SetpointCore.act = core_act
        env.close()
    skip = int(round(SKIP_S / float(env.unwrapped.config.dt)))
    t = np.array(seen[skip:] or seen)
    return t.mean(axis=0), float(info["distance_m"]), bool(info["success"])


def benchmark_case(case_id: str, dev: bool = False) -> Case:
    """The benchmark case named `case_id` (suite-index, as in episodes.csv), or with `dev`
    the development set's (index as `bench/dev_set.py` prints it)."""
    suite, _, index = case_id.rpartition("-")
    if not suite or not index.isdigit():
        raise SystemExit(f"--case {case_id!r}: expected SUITE-INDEX, e.g. adhesion-035")
    try:
        cases = (development_cases(int(index) + 1, [suite]) if dev
                 else make_cases(suite, int(index) + 1))
    except ValueError as e:  # an unknown suite
        raise SystemExit(f"--case {case_id!r}: {e}") from None
    for case in cases:
        if case.id == case_id:
            return case
    raise SystemExit(f"--case {case_id!r}: no such benchmark case")


def load_setpoint_model(spec: str) -> learned.LearnedSlipPolicy:
    """The saved slip-setpoint model `spec` (a one-line exit for any other policy)."""
    pol = load_policy(spec)
    if not isinstance(pol, learned.LearnedSlipPolicy):
        raise SystemExit(f"{spec} is not a slip-setpoint model")
    return pol


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("specs", nargs="+")
    ap.add_argument("--mass", type=float, default=60.0, help="trailing mass, t")
    ap.add_argument("--slope", type=float, default=25.0, help="per mille")
    ap.add_argument("--speed", type=float, default=3.5, help="m/s")
    ap.add_argument("--case", help="one benchmark case instead, e.g. adhesion-035")
    ap.add_argument("--dev", action="store_true",
                    help="--case names a development-set case (bench/dev_set.py)")
    args = ap.parse_args()
    print(header())
    if args.case:
        case = benchmark_case(args.case, args.dev)
        print(f"{case.id}: {case.config} {case.env_kwargs}; mean target of axle 1 / axle 2 "
              f"after {SKIP_S:g} s, stop distance (x: failed)")
        for spec in args.specs:
            pol = load_setpoint_model(spec)
            t, dist, ok = targets_on(pol, case.config, case.env_kwargs, case.seed)
            print(f"  {spec}: {t[0]:.3f} / {t[1]:.3f}  {dist:5.1f} m{'' if ok else ' x'}")
        return
    print(f"{args.mass:g} t, {args.slope:g} per mille, {args.speed:g} m/s; "
          f"mean target of axle 1 / axle 2 after {SKIP_S:g} s, stop distance (x: failed)")
    for spec in args.specs:
        pol = load_setpoint_model(spec)
        print(f"{spec}:")
        for rail in RAILS:
            cells = []
            for device in (True, False):
                cfg = {"mass_t": args.mass, "slope_permille": args.slope, "rail": rail,
                       "speed_m_s": args.speed, "device_available": device}
                t, dist, ok = targets_on(pol, cfg)
                cells.append(f"{'with' if device else 'without'} device {t[0]:.3f} / "
                             f"{t[1]:.3f}  {dist:5.1f} m{'' if ok else ' x'}")
            print(f"  {rail:7s} " + "   ".join(cells))


if __name__ == "__main__":
    main()
