"""Independent re-checks of a planned step (issue: every returned step is verified).

* :func:`check_sdf_fine`: the trajectory resampled at 10x the time resolution (linear
  in joint space between waypoints) against the exact cylinder SDF with the arm's
  collision spheres.
* :func:`check_mujoco`: MuJoCo's own collision detection between the robot's real
  collision geometry (the URDF compiled by MuJoCo, both arms at their configurations)
  and the cylinder, at every waypoint.
* :func:`check_step_robot`: MuJoCo collision of the whole robot (both arms and the body)
  against the cylinder and of each arm against the other, at 10x the time resolution,
  start pose included; the least arm-arm distance. :func:`check_plan_robot` runs it over
  every step of a plan and the start pose (``arm_collision_free`` per step).

MuJoCo collides a mesh geom as its convex hull. DAE collision meshes (which MuJoCo
cannot load: Baxter's torso and pedestal) are not in the MuJoCo model and not checked.
"""

from __future__ import annotations

import copy
import functools

import jax.numpy as jnp
import mujoco
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax.kinematics import sphere_centres

ARMS = ("left", "right")


def resample(traj: np.ndarray, factor: int = 10) -> np.ndarray:
    """Linear interpolation of a (T, m) trajectory at ``factor`` x the resolution."""
    t = np.arange(len(traj))
    tf = np.linspace(0, len(traj) - 1, (len(traj) - 1) * factor + 1)
    return np.stack([np.interp(tf, t, traj[:, j]) for j in range(traj.shape[1])], axis=1)


def check_sdf_fine(robot, arm: str, scene, traj: np.ndarray, factor: int = 10) -> tuple:
    """(collision-free, min clearance [m]) of the arm's spheres at 10x resolution."""
    q = jnp.asarray(resample(np.asarray(traj), factor))
    c = sphere_centres(robot.chain(arm), q)
    d = sdf.sphere_distance(scene, c, robot.chain(arm).sphere_radii)
    m = float(jnp.min(d))
    return m > 0.0, m


@functools.lru_cache(maxsize=8)
def _mj_scene(mjcf_urdf: str, centre: tuple, axis: tuple, radius: float, height: float):
    spec = mujoco.MjSpec.from_string(mjcf_urdf)
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.asarray(axis, float))
    spec.worldbody.add_geom(
        name="chompjax_cylinder", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius, 0.5 * height, 0], pos=list(centre), quat=list(quat),
        contype=1, conaffinity=1,
    )
    model = spec.compile()
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "chompjax_cylinder")
    return model, gid


def check_mujoco(robot, cylinder, arm: str, traj: np.ndarray, q_other: np.ndarray,
                 stride: int = 1) -> tuple:
    """(collision-free, number of colliding waypoints) by MuJoCo's collision detection
    between the robot's collision geometry and the cylinder."""
    other = "right" if arm == "left" else "left"
    model, gid = _mj_scene(robot.mjcf_urdf, tuple(cylinder.centre), tuple(cylinder.axis),
                           float(cylinder.radius), float(cylinder.height))
    data = mujoco.MjData(model)
    adr = {}
    for a in (arm, other):
        adr[a] = [model.jnt_qposadr[model.joint(j).id] for j in robot.joint_names(a)]
    base = np.zeros(model.nq)
    for jn, v in robot.fixed_joints.items():
        base[model.jnt_qposadr[model.joint(jn).id]] = v
    base[adr[other]] = q_other
    bad = 0
    for q in np.asarray(traj)[::stride]:
        data.qpos[:] = base
        data.qpos[adr[arm]] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        for c in data.contact[: data.ncon]:
            if (c.geom1 == gid or c.geom2 == gid) and c.dist < 0.0:
                bad += 1
                break
    return bad == 0, bad


def _arm_bodies(model: mujoco.MjModel, robot, arm: str) -> set:
    """Bodies moving with the arm: the subtree of its first joint's body."""
    first = int(model.jnt_bodyid[model.joint(robot.joint_names(arm)[0]).id])
    out = set()
    for b in range(model.nbody):
        a = b
        while a not in (first, 0):
            a = int(model.body_parentid[a])
        if a == first:
            out.add(b)
    return out


@functools.lru_cache(maxsize=8)
def _mj_robot_scene(mjcf_urdf: str, centre: tuple, axis: tuple, radius: float,
                    height: float, margin: float):
    """The robot and cylinder model (a copy) with every geom's contact margin set."""
    model, gid = _mj_scene(mjcf_urdf, centre, axis, radius, height)
    model = copy.copy(model)
    model.geom_margin[:] = margin
    return model, gid


class RobotCheck:
    """MuJoCo collision queries of a robot with a cylinder (the whole robot's collision
    geometry as MuJoCo compiles the URDF). ``margin`` [m]: arm-arm distances up to this
    are measured (larger ones are reported as ``margin``)."""

    def __init__(self, robot, cylinder, margin: float = 0.05):
        self.robot = robot
        self.margin = float(margin)
        self.model, self.gid = _mj_robot_scene(
            robot.mjcf_urdf, tuple(np.asarray(cylinder.centre, float)),
            tuple(np.asarray(cylinder.axis, float)), float(cylinder.radius),
            float(cylinder.height), self.margin)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.side = np.full(m.nbody, -1)                         # -1 body, 0 left, 1 right
        for k, a in enumerate(ARMS):
            self.side[list(_arm_bodies(m, robot, a))] = k
        self.adr = {a: [m.jnt_qposadr[m.joint(j).id] for j in robot.joint_names(a)]
                    for a in ARMS}
        self.base = np.zeros(m.nq)
        for jn, v in robot.fixed_joints.items():
            self.base[m.jnt_qposadr[m.joint(jn).id]] = v

    def contacts(self, q_left, q_right) -> list:
        """Contacts within the margin at one configuration: list of (kind, body 1,
        body 2, signed distance [m]); kind "arm-arm", "scene" (robot vs cylinder) or
        "arm-body"."""
        m, d = self.model, self.data
        d.qpos[:] = self.base
        d.qpos[self.adr["left"]] = q_left
        d.qpos[self.adr["right"]] = q_right
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out = []
        for c in d.contact[: d.ncon]:
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if self.gid in (c.geom1, c.geom2):
                kind = "scene"
            elif {self.side[b1], self.side[b2]} == {0, 1}:
                kind = "arm-arm"
            elif -1 in (self.side[b1], self.side[b2]) and self.side[b1] != self.side[b2]:
                kind = "arm-body"
            else:
                continue
            out.append((kind, m.body(b1).name, m.body(b2).name, float(c.dist)))
        return out


def check_step_robot(check: RobotCheck, arm: str, traj: np.ndarray, q_other: np.ndarray,
                     factor: int = 10, depth_tol: float = 1e-3) -> dict:
    """MuJoCo check of one step at ``factor`` x the time resolution, its first waypoint
    (the step's start pose) included.

    Returns a dict: ``arm_collision_free`` (no arm-arm contact deeper than ``depth_tol``
    [m]), ``scene_collision_free`` (no robot-cylinder contact deeper than it),
    ``min_arm_arm_distance`` [m] (signed, at most the check's margin), ``worst_arm_arm``
    (the bodies and distance of the deepest arm-arm contact, or None), ``n_arm_contacts``
    and ``n_scene_contacts`` (samples with such contacts), ``samples``.
    """
    qs = resample(np.asarray(traj, float), factor)
    least, worst, n_arm, n_scene = check.margin, None, 0, 0
    for q in qs:
        ql, qr = (q, q_other) if arm == "left" else (q_other, q)
        hit_arm = hit_scene = False
        for kind, b1, b2, dist in check.contacts(ql, qr):
            if kind == "arm-arm":
                if dist < least:
                    least, worst = dist, (b1, b2, dist)
                hit_arm |= dist < -depth_tol
            elif kind == "scene":
                hit_scene |= dist < -depth_tol
        n_arm += hit_arm
        n_scene += hit_scene
    return {"arm_collision_free": n_arm == 0, "scene_collision_free": n_scene == 0,
            "min_arm_arm_distance": float(least), "worst_arm_arm": worst,
            "n_arm_contacts": int(n_arm), "n_scene_contacts": int(n_scene),
            "samples": int(len(qs))}


def check_plan_robot(plan, factor: int = 10, depth_tol: float = 1e-3) -> list:
    """:func:`check_step_robot` for the start pose (step 0) and every step of an
    :class:`chompjax.task.AssemblyPlan`: list of dicts with ``step`` and ``arm``."""
    check = RobotCheck(plan.robot, plan.scenario.cylinder)
    q = {a: np.asarray(plan.q_init[a], float) for a in ARMS}
    out = [{"step": 0, "arm": "both",
            **check_step_robot(check, "left", q["left"][None], q["right"], 1, depth_tol)}]
    for st in plan.steps:
        other = "right" if st.arm == "left" else "left"
        res = check_step_robot(check, st.arm, st.trajectory, q[other], factor, depth_tol)
        out.append({"step": st.index, "arm": st.arm, **res})
        q[st.arm] = np.asarray(st.trajectory[-1], float)
    return out


def verifier(planner, arm: str, traj: np.ndarray, q_other: np.ndarray) -> tuple:
    """Both checks for :meth:`chompjax.task.Planner.plan` (``verify=`` argument): the
    spheres against the exact cylinder SDF at 10x, and MuJoCo's collision of the whole
    robot against the cylinder and of the two arms against each other at 10x: (spheres
    collision-free, MuJoCo collision-free, the MuJoCo check's dict)."""
    ok_sdf, _ = check_sdf_fine(planner.robot, arm, planner.scene, traj)
    check = RobotCheck(planner.robot, planner.cyl)
    res = check_step_robot(check, arm, traj, q_other)
    return ok_sdf, res["scene_collision_free"] and res["arm_collision_free"], res
