"""Grasp orientation study (issue 11, item 3): the smallest symmetric grasp separation D
with both grippers tilted about the held strand's axis (the cylinder frame's x axis) by
``tilt`` from pointing down the cylinder axis (tilt 90 deg: reaching in from the sides,
horizontally), such that both arms reach the held orientation (IK to 1 mm / 1 deg), the
two arms' collision spheres are >= 3 mm apart, and each arm's spheres are >= 3 mm from
the cylinder. Two places: the scenario's start height and x, and beside the cylinder
(x = 0, 1 cm below the top face). Grid: half-separation y = 0.030 ... 0.155 m by 5 mm.

Run: PYTHONPATH=. python docs/grasp_tilt_study.py pr2-paper baxter-nitrile
"""

import sys

import numpy as np

from chompjax.scenario import load_scenario
from chompjax.task import Planner, grasp_rotation_cyl

TILTS_DEG = (0, 15, 30, 45, 60, 75, 90)


def smallest_D(pl: Planner, x: float, z: float, tilt: float, ys: np.ndarray):
    """Smallest feasible D [m] on the grid ``2 ys`` (None if none)."""
    q, ok = {}, {}
    for arm, sgn in (("left", 1.0), ("right", -1.0)):
        # the planner's held orientation at this tilt (task.grasp_tilt_deg)
        rot = pl.cyl_rot @ grasp_rotation_cyl(pl.robot, arm, tilt)
        p = pl.cyl.to_world(np.column_stack([np.full_like(ys, x), sgn * ys,
                                             np.full_like(ys, z)]))
        sol = pl.robot.ik(arm, p, rot, q_seed=pl.robot.home(arm), n_seeds=16)
        q[arm], ok[arm] = np.asarray(sol.q), np.asarray(sol.success)
    arm_arm = np.array([float(pl.arm_arm_clearance("left", ql, qr))
                        for ql, qr in zip(q["left"], q["right"])])
    cyl = np.minimum(pl.arm_clearance("left", q["left"]), pl.arm_clearance("right", q["right"]))
    k = np.flatnonzero(ok["left"] & ok["right"] & (arm_arm >= 0.003) & (cyl >= 0.003))
    return 2 * ys[k[0]] if len(k) else None


def main(names):
    ys = np.arange(0.03, 0.1551, 0.005)
    for name in names:
        pl = Planner(load_scenario(name))
        for where, x, z in (("start", pl.sc.start_left[0], pl.sc.start_left[2]),
                            ("beside", 0.0, -0.01)):
            for deg in TILTS_DEG:
                d = smallest_D(pl, x, z, np.radians(deg), ys)
                txt = "none" if d is None else f"{d:.3f} m = {d / pl.d_ring:.2f} d_ring"
                print(f"{name} {where:6s} tilt {deg:2d} deg: D_min {txt}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["pr2-paper", "baxter-nitrile"])
