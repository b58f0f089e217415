"""Independent re-checks of a planned step (issue: every returned step is verified).

* :func:`check_sdf_fine`: the trajectory resampled at 10x the time resolution (linear
  in joint space between waypoints) against the exact cylinder SDF with the arm's
  collision spheres.
* :func:`check_mujoco`: MuJoCo's own collision detection between the robot's real
  collision geometry (the URDF compiled by MuJoCo, both arms at their configurations)
  and the cylinder, at every waypoint.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import mujoco
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax.kinematics import sphere_centres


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


def verifier(planner, arm: str, traj: np.ndarray, q_other: np.ndarray) -> tuple:
    """Both checks for :meth:`chompjax.task.Planner.plan` (``verify=`` argument)."""
    ok_sdf, _ = check_sdf_fine(planner.robot, arm, planner.scene, traj)
    ok_mj, _ = check_mujoco(planner.robot, planner.cyl, arm, traj, q_other)
    return ok_sdf, ok_mj
