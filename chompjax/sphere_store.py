"""The collision-sphere fits shipped with the package (:data:`chompjax.spheres.SHIPPED_STORE`).

Fitting a robot's spheres (:func:`chompjax.spheres.fit_links`) takes 10-15 s a robot on a
2-core CPU (PR2 10.5 s, Baxter 15.4 s, measured); the fit is keyed by the robot's
path-free text (:func:`chompjax.robots.path_free`), so the same robot gives the same key
wherever it is installed. The loader reads the user cache first, then this store, then
fits. ``python -m chompjax.sphere_store`` (re)writes the store for the built-in robots,
example-robot-data's Panda (:data:`PANDA`) and the built-in scenarios' robots (their
holders); ``--out DIR --urdf PATH`` writes the
fit of another URDF (both arms as ``--arm name:base:tip``) to ``DIR``.
"""

from __future__ import annotations

import argparse
import os

__all__ = ["PANDA", "write_store"]

# example-robot-data's Panda as the examples and tests load it (URDF, arms)
PANDA = ("panda_description/urdf/panda.urdf", {"arm": ("panda_link0", "panda_hand_tcp")})


def write_store(out: str, urdf: str | None = None, arms: dict | None = None) -> list:
    """Fit and write to ``out`` the spheres of the built-in robots, the Panda and the
    built-in scenarios' robots (``urdf`` None), or of ``urdf`` with ``arms`` (name ->
    (base link, tip link)); returns the files written (24 hex digits + .npz)."""
    from chompjax import kinematics, robots, scenario

    os.makedirs(out, exist_ok=True)
    before = set(os.listdir(out))
    old = os.environ.get("CHOMPJAX_SPHERE_CACHE")
    os.environ["CHOMPJAX_SPHERE_CACHE"] = out
    try:
        if urdf is not None:
            kinematics.load_robot(urdf, arms=arms, package_dirs=[os.path.dirname(urdf)])
        else:
            for name in ("pr2", "baxter"):
                kinematics.load_robot(name)
            kinematics.load_robot(os.path.join(robots.robots_root(), PANDA[0]), arms=PANDA[1])
            for name in scenario.builtin_scenarios():
                sc = scenario.load_scenario(name)
                kinematics.load_robot(sc.robot, torso_height=sc.torso_height,
                                      holder=sc.holder)
    finally:
        if old is None:
            os.environ.pop("CHOMPJAX_SPHERE_CACHE")
        else:
            os.environ["CHOMPJAX_SPHERE_CACHE"] = old
    return sorted(set(os.listdir(out)) - before)


def main(argv=None) -> int:
    from chompjax.spheres import SHIPPED_STORE

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=SHIPPED_STORE)
    ap.add_argument("--urdf", default=None)
    ap.add_argument("--arm", action="append", default=[], help="name:base_link:tip_link")
    args = ap.parse_args(argv)
    arms = None
    if args.arm:
        parts = [a.split(":") for a in args.arm]
        bad = [a for a, p in zip(args.arm, parts) if len(p) != 3]
        if bad:
            raise SystemExit(f"--arm must be name:base_link:tip_link, got {bad}")
        arms = {n: (b, t) for n, b, t in parts}
    for f in write_store(args.out, args.urdf, arms):
        print(os.path.join(args.out, f))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
