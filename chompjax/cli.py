"""Command line: ``chompjax robots|scenarios|plan|sweep|view|validate``."""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def _cmd_robots(args) -> int:
    from chompjax.kinematics import load_robot
    from chompjax.robots import BUILTIN_ROBOTS

    for name in BUILTIN_ROBOTS:
        robot = load_robot(name)
        print(f"{name}: {robot.urdf_path}")
        if robot.fixed_joints:
            print(f"  fixed joints: {robot.fixed_joints}")
        print(f"  fixed collision spheres: {len(robot.fixed_sphere_radii)}")
        for arm in robot.arms:
            lo, hi = robot.joint_limits(arm)
            c = robot.chain(arm)
            print(f"  arm {arm}: {c.link_names[0]} -> {c.link_names[-1]} (grasp frame), "
                  f"{len(c.sphere_radii)} collision spheres")
            for jn, a, b in zip(robot.joint_names(arm), lo, hi):
                rng = "continuous" if not (np.isfinite(a) and np.isfinite(b)) else \
                    f"[{a:+.3f}, {b:+.3f}] rad"
                print(f"    {jn:28s} {rng}")
    return 0


def _cmd_scenarios(args) -> int:
    import tomllib

    from chompjax.scenario import builtin_scenarios

    for name, path in builtin_scenarios().items():
        with open(path, "rb") as f:
            desc = tomllib.load(f).get("description", "")
        print(f"{name:20s} {desc}")
    return 0


def _cmd_plan(args) -> int:
    import time

    from chompjax import report, verify
    from chompjax.scenario import load_scenario, with_planner
    from chompjax.task import Planner

    sc = load_scenario(args.scenario)
    changes = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters)) if v is not None}
    if changes:
        sc = with_planner(sc, **changes)
    out = args.out or os.path.join("out", sc.name)
    print(f"chompjax plan: scenario {sc.name} ({sc.robot}), n = {sc.planner.n}, "
          f"max_iters = {sc.planner.max_iters}, output -> {out}", flush=True)
    t0 = time.perf_counter()
    planner = Planner(sc)
    plan = planner.plan(progress=lambda s: print("  " + s, flush=True),
                        verify=None if args.no_verify else verify.verifier)
    extra = {}
    rep = report.write_plan(plan, out, extra)
    print(report.step_table(rep))
    print(f"inserted: {rep['inserted']} in {rep['n_steps']} steps; "
          f"{time.perf_counter() - t0:.1f} s; wrote {out}/")
    if not args.no_html:
        try:
            from chompjax import viz

            path = viz.export_html(out, os.path.join(out, "playback.html"))
            print(f"playback: {path}")
        except ImportError:
            pass
    if args.validate:
        from chompjax import physics

        res = physics.validate(out)
        print(f"physics: inserted_physics = {res['inserted_physics']}")
    return 0 if rep["inserted"] else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="chompjax", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("robots", help="list the built-in robots, their arms, joints, limits")
    s.set_defaults(func=_cmd_robots)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=_cmd_scenarios)
    s = sub.add_parser("plan", help="plan a whole ring insertion")
    s.add_argument("scenario", nargs="?", default="pr2-paper",
                   help="built-in scenario name or TOML file (default: pr2-paper)")
    s.add_argument("--out", help="output folder (default: out/SCENARIO)")
    s.add_argument("--n", type=int, help="waypoints per step (default: the scenario's)")
    s.add_argument("--max-iters", type=int, help="CHOMP iterations per step")
    s.add_argument("--no-verify", action="store_true",
                   help="skip the 10x SDF and MuJoCo re-checks of each step")
    s.add_argument("--no-html", action="store_true", help="do not write playback.html")
    s.add_argument("--validate", action="store_true",
                   help="replay the plan in a MuJoCo physics simulation afterwards")
    s.set_defaults(func=_cmd_plan)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"chompjax: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
