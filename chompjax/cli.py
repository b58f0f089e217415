"""Command line: ``chompjax robots|scenarios|plan|sweep|view|validate``."""

from __future__ import annotations

import argparse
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="chompjax", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("robots", help="list the built-in robots, their arms, joints, limits")
    s.set_defaults(func=_cmd_robots)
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
