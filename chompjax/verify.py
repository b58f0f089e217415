"""Independent checks of planned trajectories: MuJoCo's collision detection on the URDF's
own collision geometry (the meshes, as MuJoCo collides them: convex hulls, and the
primitives exactly), not chompjax's spheres. One module serves the ring planner and
:func:`chompjax.plan_motion`.

* :func:`mujoco_check`: one arm's joint trajectory in a scene of primitives, at ``factor``
  x its time resolution, against the scene and (optionally) the robot's own links.
* :class:`RobotCheck` / :func:`check_step_robot`: one step of the ring planner (one arm
  moving, the other fixed): the moving arm's geoms against the cylinder, the robot's body
  and the other arm, at 10x the time resolution; the least arm-arm distance.
  :func:`check_plan_robot` runs it over every step of a plan and the start pose.
* :func:`check_sdf_fine`: the arm's collision spheres against the exact cylinder SDF at
  10x (the planner's own model, for comparison).

Where the time goes, and why the fast check is still independent: MuJoCo runs only where
the sphere model comes near anything (:func:`near_samples`: within the spheres' measured
coverage gap with a safety factor, plus, between waypoints, the largest motion of the
sphere's surface over the interval). Only the geom pairs that can change during a step
collide (moving arm against the rest, MuJoCo's
contype/conaffinity), with no contact margin; the least arm-arm distance is measured by
``mj_geomDistance`` on the few closest geom pairs. ``broad_phase=False`` checks every
sample (the full 10x check; ``tests/test_verify.py`` shows both agree on the plans).

MuJoCo collides a mesh geom as its convex hull, so links whose hulls overlap in every
configuration (the PR2's shoulder in its torso's hull) would always be in contact: such
moving-arm / body pairs, in contact at each of :data:`ALWAYS_SAMPLES` random arm
configurations, are allowed (MoveIt's "always in collision" rule). DAE collision meshes
(which MuJoCo cannot load: Baxter's torso and pedestal) are not in the model.
"""

from __future__ import annotations

import copy
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax.exported import exported_jit
from chompjax.kinematics import sphere_centres

ARMS = ("left", "right")
#: the sphere model's coverage gap [m] where a body has no coverage report: the largest
#: measured distance of a link surface point outside its spheres is 4.3 mm (PR2), 2.6 mm
#: (Baxter), 2.3 mm (Panda) (docs/sphere_coverage.md)
COVERAGE_GAP = 0.005
#: a sphere's gap bound is GAP_FACTOR x its body's measured largest gap (8000 samples, a
#: sample estimate of the maximum) + GAP_MARGIN [m]; MuJoCo checks where a sphere comes this
#: near (plus its surface's motion between waypoints)
GAP_FACTOR, GAP_MARGIN = 1.5, 5e-4
#: the broad phase's arm-arm sphere clearances are computed in float32 (half the time of
#: float64: 5.0 against 10.8 ms for 302 x 191 moving against 96 fixed spheres) and lowered
#: by this much [m]. float32's error on a squared centre distance is ~3e-7 m^2 within 1 m
#: of the fixed spheres' mean, so <= 5e-5 m on a clearance where centres are 3 mm apart or
#: more, which any clearance near a gap bound (>= 3.5 mm) has: the lowered values stay
#: lower bounds where the decision is made. MuJoCo's verdict stays the float64 one
BROAD_F32_MARGIN = 1e-4
#: random arm configurations of the "always in collision" rule
ALWAYS_SAMPLES = 16


def resample(traj: np.ndarray, factor: int = 10) -> np.ndarray:
    """Linear interpolation of a (T, m) trajectory at ``factor`` x the resolution."""
    traj = np.asarray(traj, dtype=np.float64)
    t = np.arange(len(traj))
    tf = np.linspace(0, len(traj) - 1, (len(traj) - 1) * factor + 1)
    return np.stack([np.interp(tf, t, traj[:, j]) for j in range(traj.shape[1])], axis=1)


SCENE_PREFIX = "chompjax_scene_"


class MujocoCheck(NamedTuple):
    """Result of :func:`mujoco_check`.

    collision_free: no scene contact and (if checked) no self contact at any sample;
    scene_samples, self_samples: how many samples have a scene / self contact;
    deepest: the deepest penetration found [m] (0 when none); samples: number checked;
    first_bad: index of the first colliding sample in the resampled trajectory (-1);
    bodies: names of the robot bodies in contact (sorted, at most 8);
    ignored_joints: joints of ``joint_positions`` the robot does not have (sorted).
    """

    collision_free: bool
    scene_samples: int
    self_samples: int
    deepest: float
    samples: int
    first_bad: int
    bodies: tuple
    ignored_joints: tuple = ()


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


def _moved_by(model: mujoco.MjModel, joint_ids: set) -> list:
    """Per body, the set of ``joint_ids`` on its path to the world."""
    out = []
    for b in range(model.nbody):
        s, a = set(), b
        while a > 0:
            s |= {int(model.body_jntadr[a]) + k for k in range(model.body_jntnum[a])}
            a = int(model.body_parentid[a])
        out.append(frozenset(s & joint_ids))
    return out


def _contact_bodies(model: mujoco.MjModel, data: mujoco.MjData) -> set:
    """Body-name pairs in penetrating contact at the current pose."""
    return {frozenset((model.body(int(model.geom_bodyid[c.geom1])).name,
                       model.body(int(model.geom_bodyid[c.geom2])).name))
            for c in data.contact[: data.ncon] if c.dist < 0}


def _always_touching(robot, model, arms: tuple, base: np.ndarray, adr: list) -> frozenset:
    """Body-name pairs in contact at every one of ALWAYS_SAMPLES random configurations of
    the arms (the rest at ``base``): MoveIt's "always in collision" rule (e.g. the PR2's
    shoulder inside its torso's convex hull, as MuJoCo collides meshes)."""
    lo = np.concatenate([robot.joint_limits(a)[0] for a in arms])
    hi = np.concatenate([robot.joint_limits(a)[1] for a in arms])
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    data = mujoco.MjData(model)
    common = None
    for q in np.random.default_rng(0).uniform(lo, hi, (ALWAYS_SAMPLES, len(lo))):
        data.qpos[:] = base
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        got = _contact_bodies(model, data)
        common = got if common is None else common & got
    return frozenset(common or ())


def _base_pose(robot, model, joint_positions) -> tuple[np.ndarray, tuple]:
    """qpos with ``robot.fixed_joints`` and then the known joints of ``joint_positions``
    applied, and the names of the joints it does not have (sorted)."""
    from chompjax.motion import _joint_positions

    base = model.qpos0.copy()
    ignored = []
    for jn, v in {**robot.fixed_joints, **_joint_positions(joint_positions)}.items():
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jn)
        if j < 0:
            ignored.append(jn)
            continue
        base[model.jnt_qposadr[j]] = v
    return base, tuple(sorted(ignored))


def _sample_hits(model, data, is_scene, moved, allowed, self_collision: bool, tol: float,
                 bodies: set) -> tuple[bool, bool, float]:
    """(scene hit, self hit, deepest [m]) of the contacts at the current pose; the robot
    bodies in counted contacts are added to ``bodies``."""
    hit_scene = hit_self = False
    deepest = 0.0
    if data.ncon == 0 or not np.any(data.contact.dist[: data.ncon] < -tol):
        return hit_scene, hit_self, deepest      # (no Python loop over touching contacts)
    for c in data.contact[: data.ncon]:
        if c.dist >= -tol:
            continue
        s1, s2 = is_scene[c.geom1], is_scene[c.geom2]
        if s1 and s2:
            continue
        b1, b2 = int(model.geom_bodyid[c.geom1]), int(model.geom_bodyid[c.geom2])
        if s1 or s2:
            hit_scene = True
        elif (self_collision and moved[b1] != moved[b2]
              and frozenset((model.body(b1).name, model.body(b2).name)) not in allowed):
            hit_self = True
        else:
            continue
        deepest = max(deepest, -float(c.dist))
        bodies |= {model.body(model.geom_bodyid[g]).name for g in (c.geom1, c.geom2)
                   if not is_scene[g]}
    return hit_scene, hit_self, deepest


class _Checker(NamedTuple):
    model: mujoco.MjModel
    data: mujoco.MjData
    is_scene: np.ndarray
    base: np.ndarray
    adr: list
    moved: list
    allowed: frozenset
    ignored: tuple
    counts: np.ndarray      # (ngeom, ngeom) int8: 0 never, 1 scene, 2 self contact


def _count_matrix(model, is_scene, moved, allowed) -> np.ndarray:
    """Per geom pair, whether a contact counts: 1 robot-scene, 2 robot-robot between bodies
    the planned joints move relative to each other and not allowed, else 0."""
    b = np.asarray(model.geom_bodyid)
    names = [model.body(int(i)).name for i in range(model.nbody)]
    out = np.zeros((model.ngeom, model.ngeom), np.int8)
    for g1 in range(model.ngeom):
        for g2 in range(model.ngeom):
            s1, s2 = is_scene[g1], is_scene[g2]
            if s1 != s2:
                out[g1, g2] = 1
            elif not s1 and moved[b[g1]] != moved[b[g2]] and frozenset(
                    (names[b[g1]], names[b[g2]])) not in allowed:
                out[g1, g2] = 2
    return out


def _checker(robot, arms: tuple, scene: sdf.Scene, joint_positions, allowed_collision):
    from chompjax.motion import _allowed_set

    model, is_scene = collision_model(robot, scene)
    base, ignored = _base_pose(robot, model, joint_positions)
    names = [j for a in arms for j in robot.joint_names(a)]
    adr = [model.jnt_qposadr[model.joint(j).id] for j in names]
    moved = _moved_by(model, {model.joint(j).id for j in names})
    allowed = _allowed_set(allowed_collision) | _always_touching(robot, model, arms, base, adr)
    counts = _count_matrix(model, is_scene, moved, allowed)
    model = _pruned_model(robot, scene, model, counts)
    return _Checker(model, mujoco.MjData(model), is_scene, base, adr, moved, allowed, ignored,
                    counts)


def _pruned_model(robot, scene: sdf.Scene, model: mujoco.MjModel, counts: np.ndarray):
    """:func:`collision_model`'s model with every body pair none of whose geom pairs can
    count (``counts`` of :func:`_count_matrix`) excluded from MuJoCo's collision (the
    same geoms and bodies, so the same verdicts). Measured on MotionBenchMaker's Baxter
    both-arm shelves: of 22.5 contacts a random state, 18 were such pairs; a state check
    took 159-168 us, 81-85 us with them excluded, the same verdict at 300 random states."""
    b = np.asarray(model.geom_bodyid)
    one = np.eye(model.nbody, dtype=np.int64)[b]                    # (ngeom, nbody)
    counted = (one.T @ (counts > 0).astype(np.int64) @ one) > 0
    counted |= counted.T
    pairs = tuple((int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(~counted, 1))))
    key = (robot.mjcf_urdf, _scene_key(scene), pairs)
    if key not in _PRUNED:
        if len(_PRUNED) > 32:
            _PRUNED.clear()
        spec = _spec(robot.mjcf_urdf, scene)
        for i, j in pairs:
            spec.add_exclude(bodyname1=model.body(i).name, bodyname2=model.body(j).name)
        pruned = spec.compile()
        if pruned.ngeom != model.ngeom or pruned.nbody != model.nbody:
            raise RuntimeError("verify: the pruned collision model lost geoms or bodies")
        _PRUNED[key] = pruned
    return _PRUNED[key]


_PRUNED: dict = {}


def _hits_at(ck: _Checker, q, self_collision: bool, tol: float, bodies: set) -> tuple:
    ck.data.qpos[:] = ck.base
    ck.data.qpos[ck.adr] = q
    mujoco.mj_kinematics(ck.model, ck.data)
    mujoco.mj_collision(ck.model, ck.data)
    return _sample_hits(ck.model, ck.data, ck.is_scene, ck.moved, ck.allowed,
                        self_collision, tol, bodies)


def state_validity(robot, arm, scene: sdf.Scene, *, joint_positions=None,
                   allowed_collision=None, self_collision: bool = True, tol: float = 0.0):
    """A state validity function ``q (m,) [rad] -> bool`` on the URDF's collision meshes:
    no contact that :func:`mujoco_check` counts (same arguments), at one configuration
    (about 10 us on a CPU for the panda; the sphere model in JAX takes about 170 us a
    call, Python dispatch included): the check OMPL's planners call."""
    from chompjax.motion import _arm_names

    ck = _checker(robot, _arm_names(robot, arm), scene, joint_positions, allowed_collision)

    top = 2 if self_collision else 1

    def valid(q) -> bool:
        d = ck.data
        d.qpos[:] = ck.base
        d.qpos[ck.adr] = q
        mujoco.mj_kinematics(ck.model, d)
        mujoco.mj_collision(ck.model, d)
        if d.ncon == 0:
            return True
        pen = d.contact.dist[: d.ncon] < -tol
        if not pen.any():
            return True
        g = d.contact.geom[: d.ncon][pen]
        code = ck.counts[g[:, 0], g[:, 1]]
        return not np.any((code > 0) & (code <= top))

    return valid


def mujoco_check(robot, arm, scene: sdf.Scene, traj, *, factor: int = 10,
                 self_collision: bool = True, tol: float = 0.0, joint_positions=None,
                 allowed_collision=None) -> MujocoCheck:
    """MuJoCo collision check of a trajectory ``traj`` (T, m) [rad] of one arm or several
    (a tuple of arm names; columns in ``plan.joint_names`` order) in ``scene``, on the
    URDF's own collision geometry, independent of the planner's spheres.

    Args:
      robot, arm: the :class:`chompjax.kinematics.Robot` and the moving arm name or tuple
        of names; the other joints stay at ``joint_positions``, then
        ``robot.fixed_joints``, then 0.
      scene: the obstacles (world = the robot's root frame).
      factor: time-resolution multiple of the check (10: nine samples between waypoints).
      self_collision: also count contacts between robot bodies (arm-arm contacts
        included), except between bodies that the planned joints do not move relative to
        each other (the two fingers of a hand: their contact does not depend on the plan),
        the pairs in ``allowed_collision`` and those touching at every one of
        ALWAYS_SAMPLES random configurations of the arms (MoveIt's "always in collision").
      tol: a contact counts when it penetrates deeper than ``tol`` [m].
      joint_positions: joint name -> position [rad or m] of the joints outside the arms
        (a MoveIt robot state); joints the robot does not have are ignored and listed in
        ``ignored_joints``.
      allowed_collision: link-name pairs whose contacts do not count (MoveIt's
        allowed-collision matrix, :func:`chompjax.moveit.srdf_allowed_collisions`).

    Raises:
      ValueError: unknown arm, ``traj`` of the wrong shape, malformed ``joint_positions``
        or ``allowed_collision``.
    """
    from chompjax.motion import _arm_names

    arms = _arm_names(robot, arm)
    names = [j for a in arms for j in robot.joint_names(a)]
    qs = np.asarray(traj, dtype=np.float64)
    if qs.ndim != 2 or qs.shape[1] != len(names):
        raise ValueError(f"traj must have shape (T, {len(names)}) for arms {arms!r}, got "
                         f"{qs.shape}")
    ck = _checker(robot, arms, scene, joint_positions, allowed_collision)
    qs = resample(qs, factor) if factor > 1 else qs
    n_scene = n_self = 0
    deepest, first, bodies = 0.0, -1, set()
    for k, q in enumerate(qs):
        hs, hf, d = _hits_at(ck, q, self_collision, tol, bodies)
        n_scene, n_self, deepest = n_scene + hs, n_self + hf, max(deepest, d)
        if (hs or hf) and first < 0:
            first = k
    return MujocoCheck(n_scene == 0 and n_self == 0, n_scene, n_self, deepest, len(qs), first,
                       tuple(sorted(bodies))[:8], ck.ignored)


_MODELS: dict = {}


def collision_model(robot, scene: sdf.Scene) -> tuple:
    """The robot's URDF compiled by MuJoCo with the scene's primitives added (cached per
    robot and scene): (model, per-geom bool "is a scene geom")."""
    return _cached_model((robot.mjcf_urdf, _scene_key(scene)), scene)


def _spec(mjcf_urdf: str, scene: sdf.Scene) -> mujoco.MjSpec:
    """The robot's MJCF with the scene's primitives added to the world body."""
    spec = mujoco.MjSpec.from_string(mjcf_urdf)
    for i, geom in enumerate(scene_geoms(scene)):
        spec.worldbody.add_geom(name=f"{SCENE_PREFIX}{i}", contype=1, conaffinity=1, **geom)
    return spec


def _cached_model(key: tuple, scene: sdf.Scene):
    if key not in _MODELS:
        if len(_MODELS) > 32:
            _MODELS.clear()
        model = _spec(key[0], scene).compile()
        is_scene = np.array([model.geom(i).name.startswith(SCENE_PREFIX)
                             for i in range(model.ngeom)])
        _MODELS[key] = (model, is_scene)
    return _MODELS[key]


# --------------------------------------------------------------------------------------
# The ring planner's steps: one arm moving, the other fixed
# --------------------------------------------------------------------------------------
def check_sdf_fine(robot, arm: str, scene, traj: np.ndarray, factor: int = 10) -> tuple:
    """(collision-free, min clearance [m]) of the arm's spheres at 10x resolution."""
    m = float(_fine_clearance(robot.chain(arm), scene,
                              jnp.asarray(resample(np.asarray(traj), factor))))
    return m > 0.0, m


@exported_jit(name="fine_clearance")
def _fine_clearance(chain, scene, q):
    """Least clearance [m] of ``chain``'s spheres to ``scene`` over the configurations q."""
    return jnp.min(sdf.sphere_distance(scene, sphere_centres(chain, q), chain.sphere_radii))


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


def _moving_model(model: mujoco.MjModel, geom_side: np.ndarray, moving: int):
    """A copy of ``model`` in which only the moving arm's geoms collide with the rest
    (contype/conaffinity bits), with no contact margin."""
    m = copy.copy(model)
    mov = geom_side == moving
    m.geom_contype[:] = np.where(mov, 2, 1)
    m.geom_conaffinity[:] = np.where(mov, 1, 2)
    m.geom_margin[:] = 0.0
    return m


class RobotCheck:
    """MuJoCo collision queries of a robot with a cylinder (the whole robot's collision
    geometry as MuJoCo compiles the URDF). ``margin`` [m]: :meth:`contacts` measures
    distances up to this (larger ones are not reported)."""

    def __init__(self, robot, cylinder, margin: float = 0.05):
        self.robot = robot
        self.margin = float(margin)
        base, self.gid = _mj_scene(
            robot.mjcf_urdf, tuple(np.asarray(cylinder.centre, float)),
            tuple(np.asarray(cylinder.axis, float)), float(cylinder.radius),
            float(cylinder.height))
        self.model = copy.copy(base)
        self.model.geom_margin[:] = self.margin
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.side = np.full(m.nbody, -1)                         # -1 body, 0 left, 1 right
        for k, a in enumerate(ARMS):
            self.side[list(_arm_bodies(m, robot, a))] = k
        gside = self.side[m.geom_bodyid]
        gside[self.gid] = -2                                     # the cylinder
        self.moving = {a: _moving_model(base, gside, k) for k, a in enumerate(ARMS)}
        self.moving_data = {a: mujoco.MjData(self.moving[a]) for a in ARMS}
        self.adr = {a: [m.jnt_qposadr[m.joint(j).id] for j in robot.joint_names(a)]
                    for a in ARMS}
        self.base = np.zeros(m.nq)
        for jn, v in robot.fixed_joints.items():
            self.base[m.jnt_qposadr[m.joint(jn).id]] = v
        self.geoms = {k: np.flatnonzero(gside == k) for k in (0, 1)}
        self.allowed = {a: self._always_touching(a) for a in ARMS}
        self.codes = {a: self._codes(a) for a in ARMS}

    def _pose(self, model, data, q_left, q_right) -> None:
        data.qpos[:] = self.base
        data.qpos[self.adr["left"]] = q_left
        data.qpos[self.adr["right"]] = q_right
        mujoco.mj_kinematics(model, data)

    def _kind(self, g1: int, g2: int):
        m = self.model
        b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
        if self.gid in (g1, g2):
            return "scene", b1, b2
        if {self.side[b1], self.side[b2]} == {0, 1}:
            return "arm-arm", b1, b2
        if -1 in (self.side[b1], self.side[b2]) and self.side[b1] != self.side[b2]:
            return "arm-body", b1, b2
        return None, b1, b2

    def contacts(self, q_left, q_right, moving: str | None = None) -> list:
        """Contacts at one configuration: list of (kind, body 1, body 2, signed distance
        [m]); kind "arm-arm", "scene" (robot vs cylinder) or "arm-body". ``moving=None``:
        every pair within the margin; an arm name: only that arm's geoms against the rest,
        penetrating contacts only, allowed pairs left out."""
        m = self.model if moving is None else self.moving[moving]
        d = self.data if moving is None else self.moving_data[moving]
        self._pose(m, d, q_left, q_right)
        mujoco.mj_collision(m, d)
        allowed = self.allowed.get(moving, set()) if moving else set()
        out = []
        for c in d.contact[: d.ncon]:
            kind, b1, b2 = self._kind(c.geom1, c.geom2)
            if kind is None or (kind == "arm-body" and frozenset((b1, b2)) in allowed):
                continue
            out.append((kind, self.model.body(b1).name, self.model.body(b2).name,
                        float(c.dist)))
        return out

    def _codes(self, arm: str) -> np.ndarray:
        """(ngeom, ngeom) int8 kind of a contact of ``arm`` moving: 0 not counted (allowed
        or not a checked pair), 1 scene or arm-body, 2 arm-arm."""
        m = self.model
        out = np.zeros((m.ngeom, m.ngeom), np.int8)
        for g1 in range(m.ngeom):
            for g2 in range(m.ngeom):
                kind, b1, b2 = self._kind(g1, g2)
                if kind == "arm-arm":
                    out[g1, g2] = 2
                elif kind == "scene" or (kind == "arm-body"
                                         and frozenset((b1, b2)) not in self.allowed[arm]):
                    out[g1, g2] = 1
        return out

    def penetrations(self, q_left, q_right, moving: str) -> tuple:
        """The moving arm's counted contacts at one configuration, as arrays: kind codes
        (1 scene or body, 2 arm-arm), signed distances [m], geom pairs (k, 2)."""
        q, q_other = (q_left, q_right) if moving == "left" else (q_right, q_left)
        for hit in self.penetrations_along(np.asarray(q)[None], q_other, moving):
            return hit
        return np.zeros(0, np.int8), np.zeros(0), np.zeros((0, 2), int)

    def penetrations_along(self, qs: np.ndarray, q_other, moving: str):
        """:meth:`penetrations` at each configuration of the moving arm in ``qs`` (K, n),
        the other arm fixed at ``q_other``: yields (code, dist, geom) for the samples with
        counted contacts only. The fixed joints are set once (31.8 against 44 us a
        sample)."""
        m, d = self.moving[moving], self.moving_data[moving]
        other = "right" if moving == "left" else "left"
        d.qpos[:] = self.base
        d.qpos[self.adr[other]] = q_other
        adr, codes = np.asarray(self.adr[moving]), self.codes[moving]
        if np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr))):
            adr = slice(int(adr[0]), int(adr[0]) + len(adr))    # a view: 2x faster to set
        for q in qs:
            d.qpos[adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            if d.ncon == 0:
                continue
            con = d.contact
            g = con.geom
            code = codes[g[:, 0], g[:, 1]]
            if np.count_nonzero(code):
                keep = code > 0
                yield code[keep], con.dist[keep], g[keep]

    def _always_touching(self, arm: str) -> set:
        """Moving-arm / body pairs in contact at each of ALWAYS_SAMPLES random
        configurations of ``arm`` within its limits (the other arm at its home pose)."""
        chain = self.robot.chain(arm)
        lo, hi = np.asarray(chain.lower, float), np.asarray(chain.upper, float)
        lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
        rng = np.random.default_rng(0)
        other = "right" if arm == "left" else "left"
        q_o = np.asarray(self.robot.home(other), float)
        m, d = self.moving[arm], self.moving_data[arm]
        pairs = None
        for _ in range(ALWAYS_SAMPLES):
            q = rng.uniform(lo, hi)
            ql, qr = (q, q_o) if arm == "left" else (q_o, q)
            self._pose(m, d, ql, qr)
            mujoco.mj_collision(m, d)
            now = set()
            for c in d.contact[: d.ncon]:
                kind, b1, b2 = self._kind(c.geom1, c.geom2)
                if kind == "arm-body":
                    now.add(frozenset((b1, b2)))
            pairs = now if pairs is None else pairs & now
        return pairs or set()

    def arm_arm_distance(self, q_left, q_right, moving: str, pairs: int = 6) -> tuple:
        """(distance [m], body 1, body 2) of the closest of the ``pairs`` arm-arm geom
        pairs whose MuJoCo bounding spheres are nearest (``mj_geomDistance``, up to the
        margin; the margin itself when all are farther)."""
        m, d = self.moving[moving], self.moving_data[moving]
        self._pose(m, d, q_left, q_right)
        ga, gb = self.geoms[0], self.geoms[1]
        gap = (np.linalg.norm(d.geom_xpos[ga][:, None] - d.geom_xpos[gb][None], axis=-1)
               - m.geom_rbound[ga][:, None] - m.geom_rbound[gb][None])
        best = (self.margin, None, None)
        for i, j in zip(*np.unravel_index(np.argsort(gap, axis=None)[:pairs], gap.shape)):
            dist = mujoco.mj_geomDistance(m, d, int(ga[i]), int(gb[j]), self.margin, None)
            if dist < best[0]:
                best = (float(dist), m.body(m.geom_bodyid[ga[i]]).name,
                        m.body(m.geom_bodyid[gb[j]]).name)
        return best


@exported_jit(name="moving_spheres")
def _moving_spheres(chain, scene, traj):
    """Sphere centres (T, S, 3) [m] of ``chain`` along ``traj``, their clearance to the
    scene (T, S) [m], per interval (T - 1, S) the largest motion [m] of a point of each
    sphere's surface (centre displacement + radius x summed joint change), and the
    centres' bounding box (lo, hi) (3,) [m]."""
    c, r = sphere_centres(chain, traj), chain.sphere_radii
    dq = jnp.sum(jnp.abs(traj[1:] - traj[:-1]), axis=-1)
    return (c, sdf.sphere_distance(scene, c, r),
            jnp.linalg.norm(c[1:] - c[:-1], axis=-1) + r * dq[:, None],
            jnp.min(c, axis=(0, 1)), jnp.max(c, axis=(0, 1)))


_set_clearance = jax.jit(sdf.sphere_set_clearance)


def _near_fixed(box: tuple, reach: float, co: np.ndarray, ro: np.ndarray) -> tuple:
    """The fixed spheres within ``reach`` [m] of the box ``(lo, hi)`` of the moving
    centres (farther ones cannot be within reach of any), padded to a multiple of 16 (few
    compiled shapes) by repeats of the first (which change no minimum and keep the
    spheres' mean, about which the distances are computed, where the spheres are), or,
    when none is near, by spheres of radius 0 at 1 km."""
    lo, hi = np.asarray(box[0]) - reach, np.asarray(box[1]) + reach
    out = np.linalg.norm(np.maximum(lo - co, 0) + np.maximum(co - hi, 0), axis=-1) - ro
    keep = np.flatnonzero(out < 0.0)
    if not len(keep):
        return np.full((16, 3), 1e3), np.zeros(16)
    keep = np.concatenate([keep, np.full((-len(keep)) % 16, keep[0])])
    return co[keep], ro[keep]


def sphere_gaps(robot, arm: str) -> np.ndarray:
    """Per sphere of the arm (S,) [m]: how far its body's surface may lie outside the
    spheres, GAP_FACTOR x the body's measured largest gap + GAP_MARGIN (COVERAGE_GAP for
    a body without a coverage report)."""
    bodies = robot.sphere_bodies.get(arm, ())
    n = len(robot.chain(arm).sphere_radii)
    if len(bodies) != n:
        return np.full(n, COVERAGE_GAP)
    rep = lambda b: robot.coverage.get(b, {}).get("max_gap")
    return np.array([COVERAGE_GAP if rep(b) is None else GAP_FACTOR * rep(b) + GAP_MARGIN
                     for b in bodies])


def near_samples(check: RobotCheck, arm: str, traj: np.ndarray, q_other: np.ndarray,
                 scene: sdf.Scene, factor: int = 10) -> tuple:
    """Which samples of ``traj`` (T, m) resampled at ``factor`` x MuJoCo must check:
    (indices, the per-waypoint sphere clearance to the other arm [m], and to ``scene``
    [m]). A waypoint where
    a sphere comes within its gap bound (:func:`sphere_gaps`) of the scene or the other
    arm, and the samples of an interval where a sphere comes within its gap bound plus
    twice its surface's motion over the interval at either end. Elsewhere every link
    surface point is farther than the coverage gap from everything, so no contact is
    possible."""
    other = "right" if arm == "left" else "left"
    robot = check.robot
    chain, chain_o = robot.chain(arm), robot.chain(other)
    # the centres stay on the device (only the float32 copy of the arm term reads them)
    c, *rest = _moving_spheres(chain, scene, jnp.asarray(traj, float))
    d_scene, move, lo, hi = (np.asarray(v) for v in rest)
    r = np.asarray(chain.sphere_radii)
    co = np.asarray(sphere_centres(chain_o, jnp.asarray(q_other, float)))
    reach = float(r.max() + COVERAGE_GAP * GAP_FACTOR + 2.0 * move.max() + 0.05)
    cf, rf = _near_fixed((lo, hi), reach, co, np.asarray(chain_o.sphere_radii))
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    d_arm = np.asarray(_set_clearance(f32(c), f32(chain.sphere_radii), f32(cf), f32(rf)),
                       float) - BROAD_F32_MARGIN
    d = np.minimum(d_scene, d_arm)
    gap = sphere_gaps(robot, arm)
    keep = np.zeros((len(traj) - 1) * factor + 1, bool)
    keep[::factor] = np.any(d < gap, axis=1)
    flagged = np.flatnonzero(np.any(np.minimum(d[:-1], d[1:]) < gap + 2.0 * move, axis=1))
    inner = _near_inside(d[flagged], d[flagged + 1], move[flagged], gap, factor)
    for k, row in zip(flagged, inner):
        keep[k * factor + 1:(k + 1) * factor] |= row
    return np.flatnonzero(keep), d_arm.min(axis=1), d_scene.min(axis=1)


def _near_inside(d0: np.ndarray, d1: np.ndarray, move: np.ndarray, gap: np.ndarray,
                 factor: int) -> np.ndarray:
    """Which of the ``factor - 1`` inner samples of each interval (K, factor - 1) may come
    within ``gap`` (S,) [m]: at the fraction s of an interval a sphere's surface has moved
    at most s x its interval bound ``move`` (K, S) [m] from its first waypoint and
    (1 - s) x it from its last (the 2x margin of the interval rule kept), so a sample is
    far when, for every sphere, either end's clearance ``d0`` / ``d1`` (K, S) [m] minus
    that motion is at least the gap. On pr2-paper's plan MuJoCo collides 6987 of its 30110
    samples with this, 7264 with whole intervals."""
    s = (np.arange(1, factor) / factor)[None, :, None]
    far = np.maximum(d0[:, None] - 2.0 * s * move[:, None],
                     d1[:, None] - 2.0 * (1.0 - s) * move[:, None]) >= gap
    return ~np.all(far, axis=2)


def check_step_robot(check: RobotCheck, arm: str, traj: np.ndarray, q_other: np.ndarray,
                     factor: int = 10, depth_tol: float = 1e-3, broad_phase: bool = True,
                     scene: sdf.Scene | None = None, near: tuple | None = None) -> dict:
    """MuJoCo check of one step at ``factor`` x the time resolution, its first waypoint
    (the step's start pose) included: the moving arm against the cylinder, the body and
    the other arm.

    ``broad_phase``: only the samples of :func:`near_samples` (then ``scene``, the
    planner's sphere scene, is required, or ``near``, that function's result for these
    arguments); False: every sample.

    Returns a dict: ``arm_collision_free`` (no arm-arm contact deeper than ``depth_tol``
    [m]), ``scene_collision_free`` (no moving-arm contact with the cylinder or the body
    deeper than it), ``min_arm_arm_distance`` [m] (signed, at most the check's margin),
    ``worst_arm_arm`` (the bodies and distance of the closest arm-arm pair, or None),
    ``n_arm_contacts`` and ``n_scene_contacts`` (samples with such contacts), ``samples``
    (of the resampled trajectory), ``checked`` (how many of them MuJoCo collided).
    """
    traj = np.asarray(traj, float)
    qs = resample(traj, factor) if len(traj) > 1 else traj
    idx, d_arm = np.arange(len(qs)), None
    if broad_phase and len(traj) > 1:
        if scene is None and near is None:
            raise ValueError("check_step_robot: broad_phase=True needs the sphere scene")
        idx, d_arm = (near or near_samples(check, arm, traj, q_other, scene, factor))[:2]
    pose = (lambda q: (q, q_other)) if arm == "left" else (lambda q: (q_other, q))
    worst, n_arm, n_scene = None, 0, 0
    body = lambda g: check.model.body(check.model.geom_bodyid[g]).name
    for code, dist, geom in check.penetrations_along(qs[idx], q_other, arm):
        arm_arm = code == 2
        if arm_arm.any():
            k = np.flatnonzero(arm_arm)[np.argmin(dist[arm_arm])]
            if worst is None or dist[k] < worst[2]:
                worst = (body(geom[k, 0]), body(geom[k, 1]), float(dist[k]))
        n_arm += bool(np.any(dist[arm_arm] < -depth_tol))
        n_scene += bool(np.any(dist[~arm_arm] < -depth_tol))
    if worst is None:
        # no contact: the distance of the closest pairs at the waypoints nearest the other arm
        ks = np.arange(len(traj)) if d_arm is None else np.argsort(d_arm)[:3]
        found = [check.arm_arm_distance(*pose(traj[k]), moving=arm) for k in ks]
        dist, b1, b2 = min(found, key=lambda f: f[0])
        worst = None if b1 is None else (b1, b2, dist)
    least = check.margin if worst is None else min(worst[2], check.margin)
    return {"arm_collision_free": n_arm == 0, "scene_collision_free": n_scene == 0,
            "min_arm_arm_distance": float(least), "worst_arm_arm": worst,
            "n_arm_contacts": int(n_arm), "n_scene_contacts": int(n_scene),
            "samples": int(len(qs)), "checked": int(len(idx))}


def check_start(check: RobotCheck, q_left, q_right, depth_tol: float = 1e-3) -> dict:
    """The start pose: every geom pair of the robot and the cylinder (arm-arm, robot
    against the cylinder, arms against the body outside the allowed pairs), in the
    :func:`check_step_robot` dict."""
    cs = check.contacts(q_left, q_right)
    allowed = check.allowed["left"] | check.allowed["right"]
    arm = [c for c in cs if c[0] == "arm-arm"]
    scene = [c for c in cs if c[0] == "scene" or (
        c[0] == "arm-body" and frozenset((check.model.body(c[1]).id, check.model.body(c[2]).id))
        not in allowed)]
    worst = min(arm, key=lambda c: c[3])[1:] if arm else None
    free_arm = not any(c[3] < -depth_tol for c in arm)
    free_scene = not any(c[3] < -depth_tol for c in scene)
    return {"arm_collision_free": free_arm, "scene_collision_free": free_scene,
            "min_arm_arm_distance": float(worst[2]) if worst else check.margin,
            "worst_arm_arm": worst, "n_arm_contacts": int(not free_arm),
            "n_scene_contacts": int(not free_scene), "samples": 1, "checked": 1}


def _sphere_scene(cylinder) -> sdf.Scene:
    return sdf.Scene.from_cylinder(cylinder.centre, cylinder.axis, cylinder.radius,
                                   cylinder.height)


def check_plan_robot(plan, factor: int = 10, depth_tol: float = 1e-3,
                     broad_phase: bool = True) -> list:
    """:func:`check_start` for the start pose (step 0) and :func:`check_step_robot` for
    every step of an :class:`chompjax.task.AssemblyPlan`: list of dicts with ``step`` and
    ``arm``."""
    cyl = plan.scenario.cylinder
    check, scene = RobotCheck(plan.robot, cyl), _sphere_scene(cyl)
    q = {a: np.asarray(plan.q_init[a], float) for a in ARMS}
    out = [{"step": 0, "arm": "both", **check_start(check, q["left"], q["right"], depth_tol)}]
    for st in plan.steps:
        other = "right" if st.arm == "left" else "left"
        res = check_step_robot(check, st.arm, st.trajectory, q[other], factor, depth_tol,
                               broad_phase, scene)
        out.append({"step": st.index, "arm": st.arm, **res})
        q[st.arm] = np.asarray(st.trajectory[-1], float)
    return out


@functools.lru_cache(maxsize=4)
def _robot_check(robot, cylinder) -> RobotCheck:
    return RobotCheck(robot, cylinder)


def verifier(planner, arm: str, traj: np.ndarray, q_other: np.ndarray) -> tuple:
    """Both checks for :meth:`chompjax.task.Planner.plan` (``verify=`` argument): the
    spheres against the exact cylinder SDF at 10x, and MuJoCo's check of the moving arm
    against the cylinder, the body and the other arm at 10x (:func:`check_step_robot`;
    a single configuration, the start pose, gets :func:`check_start`): (spheres
    collision-free, MuJoCo collision-free, the MuJoCo check's dict).

    The sphere verdict is :func:`check_sdf_fine`'s, evaluated where it can fail: at the
    waypoints, and at the 10x samples of the intervals :func:`near_samples` flags (an
    unflagged interval's spheres are farther than twice their motion over it from the
    cylinder at both ends). ``tests/test_verify.py`` compares it with the full check."""
    check = _robot_check(planner.robot, planner.cyl)
    if len(traj) == 1:
        ok_sdf, _ = check_sdf_fine(planner.robot, arm, planner.scene, traj)
        ql, qr = (traj[0], q_other) if arm == "left" else (q_other, traj[0])
        return ok_sdf, *_mujoco_verdict(check_start(check, ql, qr))
    traj = np.asarray(traj, float)
    near = near_samples(check, arm, traj, q_other, planner.scene)
    ok_sdf = bool(np.all(near[2] > 0.0)) and _near_clearance(
        planner.robot.chain(arm), planner.scene, resample(traj)[near[0]]) > 0.0
    res = check_step_robot(check, arm, traj, q_other, near=near)
    return ok_sdf, *_mujoco_verdict(res)


def _mujoco_verdict(res: dict) -> tuple:
    return res["scene_collision_free"] and res["arm_collision_free"], res


def _near_clearance(chain, scene, qs: np.ndarray) -> float:
    """Least sphere clearance [m] to ``scene`` over the configurations ``qs`` (K, n)
    (+inf for none), padded to a power of two (>= 256) by repeats of the first: few
    compiled shapes."""
    if not len(qs):
        return float("inf")
    size = max(256, 1 << (len(qs) - 1).bit_length())
    pad = np.concatenate([qs, np.repeat(qs[:1], size - len(qs), axis=0)])
    return float(_fine_clearance(chain, scene, jnp.asarray(pad)))
