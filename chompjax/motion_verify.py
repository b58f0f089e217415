"""Independent check of a joint-space motion in a scene: MuJoCo on the URDF's own collision
geometry (the meshes and primitives as MuJoCo compiles them), not chompjax's spheres.

:func:`mujoco_check` resamples the trajectory at ``factor`` x its time resolution (linear in
joint space between waypoints) and runs MuJoCo's collision detection at every sample
between the robot's geoms and the scene's primitives (boxes, cylinders, spheres; half-spaces
as MuJoCo planes), and between robot links that are not parent and child.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from chompjax import collision_sdf as sdf

SCENE_PREFIX = "chompjax_scene_"


class MujocoCheck(NamedTuple):
    """Result of :func:`mujoco_check`.

    collision_free: no scene contact and (if checked) no self contact at any sample;
    scene_samples, self_samples: how many samples have a scene / self contact;
    deepest: the deepest penetration found [m] (0 when none); samples: number checked;
    first_bad: index of the first colliding sample in the resampled trajectory (-1);
    bodies: names of the robot bodies in contact (sorted, at most 8).
    """

    collision_free: bool
    scene_samples: int
    self_samples: int
    deepest: float
    samples: int
    first_bad: int
    bodies: tuple


def resample(traj: np.ndarray, factor: int = 10) -> np.ndarray:
    """Linear interpolation of a (T, m) trajectory at ``factor`` x the resolution."""
    traj = np.asarray(traj, dtype=np.float64)
    t = np.arange(len(traj))
    tf = np.linspace(0, len(traj) - 1, (len(traj) - 1) * factor + 1)
    return np.stack([np.interp(tf, t, traj[:, j]) for j in range(traj.shape[1])], axis=1)


def _quat_z_to(axis: np.ndarray) -> list:
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.asarray(axis, float))
    return list(quat)


def _mat_quat(rot: np.ndarray) -> list:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(rot, float).reshape(9))
    return list(quat)


def _scene_key(scene: sdf.Scene) -> tuple:
    return tuple(np.asarray(getattr(scene, f)).round(12).tobytes() for f in sdf._SCENE_FIELDS)


def scene_geoms(scene: sdf.Scene) -> list[dict]:
    """The scene's primitives as MuJoCo geom attributes (type, size, pos, quat)."""
    g = []
    a = {f: np.asarray(getattr(scene, f)) for f in sdf._SCENE_FIELDS}
    for c, r, h in zip(a["box_centres"], a["box_rotations"], a["box_half_extents"]):
        g.append(dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(h), pos=list(c),
                      quat=_mat_quat(r)))
    for c, ax, r, h in zip(a["cylinder_centres"], a["cylinder_axes"], a["cylinder_radii"],
                           a["cylinder_heights"]):
        g.append(dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, 0.5 * h, 0], pos=list(c),
                      quat=_quat_z_to(ax)))
    for c, r in zip(a["sphere_centres"], a["sphere_radii"]):
        g.append(dict(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], pos=list(c)))
    for p, n in zip(a["halfspace_points"], a["halfspace_normals"]):
        g.append(dict(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], pos=list(p),
                      quat=_quat_z_to(n)))
    return g


def mujoco_check(robot, arm: str, scene: sdf.Scene, traj, *, factor: int = 10,
                 self_collision: bool = True, tol: float = 0.0) -> MujocoCheck:
    """MuJoCo collision check of arm trajectory ``traj`` (T, m) [rad] in ``scene``.

    Args:
      robot, arm: the :class:`chompjax.kinematics.Robot` and the moving arm (its other
        joints stay at ``robot.fixed_joints`` or 0).
      scene: the obstacles (world = the robot's root frame).
      factor: time-resolution multiple of the check (10: nine samples between waypoints).
      self_collision: also count contacts between robot bodies that are not parent and
        child (MuJoCo's default filter), e.g. the hand against the shoulder, except
        between bodies that the arm's joints do not move relative to each other (the two
        fingers of a hand: their contact does not depend on the plan).
      tol: a contact counts when it penetrates deeper than ``tol`` [m].
    """
    key = (robot.mjcf_urdf, _scene_key(scene))
    model, is_scene = _cached_model(key, scene)
    rigid = _rigid_pairs(model, robot.joint_names(arm))
    data = mujoco.MjData(model)
    base = np.zeros(model.nq)
    for jn, v in robot.fixed_joints.items():
        base[model.jnt_qposadr[model.joint(jn).id]] = v
    adr = [model.jnt_qposadr[model.joint(j).id] for j in robot.joint_names(arm)]
    qs = resample(np.asarray(traj), factor) if factor > 1 else np.asarray(traj, float)
    n_scene = n_self = 0
    deepest, first, bodies = 0.0, -1, set()
    for k, q in enumerate(qs):
        data.qpos[:] = base
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        hit_scene = hit_self = False
        for c in data.contact[: data.ncon]:
            if c.dist >= -tol:
                continue
            s1, s2 = is_scene[c.geom1], is_scene[c.geom2]
            if s1 and s2:
                continue
            if s1 or s2:
                hit_scene = True
            elif self_collision and (model.geom_bodyid[c.geom1],
                                     model.geom_bodyid[c.geom2]) not in rigid:
                hit_self = True
            else:
                continue
            deepest = max(deepest, -float(c.dist))
            for g in (c.geom1, c.geom2):
                if not is_scene[g]:
                    bodies.add(model.body(model.geom_bodyid[g]).name)
        n_scene += hit_scene
        n_self += hit_self
        if (hit_scene or hit_self) and first < 0:
            first = k
    return MujocoCheck(n_scene == 0 and n_self == 0, n_scene, n_self, deepest, len(qs), first,
                       tuple(sorted(bodies))[:8])


def _rigid_pairs(model: mujoco.MjModel, arm_joints) -> set:
    """Body pairs (both orders) whose relative pose no joint of the arm changes."""
    arm = {model.joint(j).id for j in arm_joints}

    def moved_by(b: int) -> frozenset:
        out = set()
        while b > 0:
            out |= {model.body_jntadr[b] + k for k in range(model.body_jntnum[b])} & arm
            b = int(model.body_parentid[b])
        return frozenset(out)

    sets = [moved_by(b) for b in range(model.nbody)]
    return {(a, b) for a in range(model.nbody) for b in range(model.nbody)
            if sets[a] == sets[b]}


_MODELS: dict = {}


def _cached_model(key: tuple, scene: sdf.Scene):
    if key not in _MODELS:
        if len(_MODELS) > 32:
            _MODELS.clear()
        spec = mujoco.MjSpec.from_string(key[0])
        for i, geom in enumerate(scene_geoms(scene)):
            spec.worldbody.add_geom(name=f"{SCENE_PREFIX}{i}", contype=1, conaffinity=1,
                                    **geom)
        model = spec.compile()
        is_scene = np.array([model.geom(i).name.startswith(SCENE_PREFIX)
                             for i in range(model.ngeom)])
        _MODELS[key] = (model, is_scene)
    return _MODELS[key]
