"""The smallest grasp separation D beside the cylinder with a holder on each gripper, in
MuJoCo on the URDF meshes and by the planner's spheres (docs/validation.md, "Baxter with
the holder").

Both grippers in the scenario's held orientation (``task.grasp_tilt_deg``), symmetric at
(x, +-y, z) in the cylinder frame, y on a 1 mm grid. For each y: both arms' IK (1 mm / 1
deg); MuJoCo's contacts deeper than 1 mm on the collision meshes (arm-arm, and the robot
against the real cylinder and the body: :func:`chompjax.verify.check_start`, the plan's
own start check); and the sphere clearances the key-pose
search asks for (``task.clearance`` to the cylinder and between the arms). Printed: the
smallest D (= 2 y) of each criterion, in metres and in d_ring.

Run: PYTHONPATH=. python docs/holder_D_study.py [scenario] [z]
"""

import sys

import numpy as np

from chompjax import verify
from chompjax.scenario import load_scenario
from chompjax.task import Planner

XS = (-0.019, 0.0, 0.015)


def feasible(pl: Planner, check, x: float, y: float, z: float) -> tuple:
    """(IK ok, MuJoCo contact-free, spheres clear by task.clearance) at (x, +-y, z);
    ``check`` is the plan's MuJoCo robot check (:func:`chompjax.verify._robot_check`)."""
    q = {}
    for arm, sgn in (("left", 1.0), ("right", -1.0)):
        qa, ok = pl.solve_ik(arm, np.array([[x, sgn * y, z]]), pl.robot.home(arm))
        if not ok[0]:
            return False, False, False
        q[arm] = qa[0]
    mj = verify.check_start(check, q["left"], q["right"])
    c = pl.sc.task.clearance
    spheres = (min(float(pl.arm_clearance(a, q[a])) for a in q) >= c
               and float(pl.arm_arm_clearance("left", q["left"], q["right"])) >= c)
    return True, mj["arm_collision_free"] and mj["scene_collision_free"], spheres


def main(name: str = "baxter-nitrile", z: float = -0.003) -> None:
    pl = Planner(load_scenario(name))
    check = verify._robot_check(pl.robot, pl.cyl)
    d = pl.d_ring
    ys = np.arange(float(pl.cyl.radius) + 0.001, float(pl.cyl.radius) + 0.030, 0.001)
    print(f"{name}: d_ring {d * 1e3:.1f} mm, R {pl.cyl.radius * 1e3:.1f} mm, z {z * 1e3:.1f} mm")
    print("| x [mm] | smallest D, MuJoCo meshes | smallest D, spheres >= clearance |")
    print("|---|---|---|")
    for x in XS:
        rows = [(y, *feasible(pl, check, x, y, z)) for y in ys]
        mj = next((2 * y for y, ik, m, _ in rows if ik and m), None)
        sp = next((2 * y for y, ik, _, s in rows if ik and s), None)
        f = lambda D: "-" if D is None else f"{D * 1e3:.0f} mm = {D / d:.2f} d_ring"
        print(f"| {x * 1e3:+.0f} | {f(mj)} | {f(sp)} |", flush=True)


if __name__ == "__main__":
    main(*(sys.argv[1:2] or ["baxter-nitrile"]), *[float(v) for v in sys.argv[2:3]])
