"""MoveIt planning scenes as chompjax obstacle scenes.

:func:`planning_scene_from_moveit` reads a ``moveit_msgs/PlanningScene`` (the YAML that
``ros2 topic echo --once /monitored_planning_scene`` or a scene dump writes, the files
robowflex writes for MotionBenchMaker, or the same structure as a dict) into what a
planner needs (:class:`MoveItScene`): the collision objects as a
:class:`chompjax.collision_sdf.Scene`, the allowed-collision matrix as link-name pairs and
the robot state's joint positions. :func:`scene_from_moveit` returns the scene alone.

Read:

* ``world.collision_objects`` (or a bare ``collision_objects``): solid primitives ``BOX``
  (1), ``SPHERE`` (2) and ``CYLINDER`` (3) of ``shape_msgs/SolidPrimitive`` (type as the
  number or its name), several per object, each posed by ``primitive_poses`` relative to
  the object's ``pose`` (MoveIt >= Noetic; identity when absent); ``planes``
  (``coef: [a, b, c, d]``) become half-spaces ``a x + b y + c z + d <= 0``. Meshes are
  refused (the scene has no convex polytopes), or, with ``meshes="box"``, replaced by
  their vertices' oriented bounding box (a conservative stand-in). Cones and operations
  other than ADD/APPEND are refused.
* Vectors in either form: mappings (``position: {x, y, z}``, ``orientation: {x, y, z, w}``,
  as ``rostopic echo`` writes) or lists (``position: [x, y, z]``, ``orientation:
  [x, y, z, w]``, as robowflex writes). Lengths in metres, quaternions (x, y, z, w).
* Frames: an object whose ``header.frame_id`` is the child of one of the scene's
  ``fixed_frame_transforms`` is moved by that transform; any other frame is taken as the
  planning frame (no TF lookups). A non-identity ``robot_state.multi_dof_joint_state``
  transform (the virtual joint: the robot's root in the planning frame) moves the scene
  into the robot's root frame, the frame chompjax plans in.
* ``allowed_collision_matrix``: ``entry_names`` and ``entry_values`` (rows of booleans, or
  ``{enabled: [...]}`` as in the message); ``default_entry_names`` /
  ``default_entry_values`` (a link allowed to touch every named link).
* ``robot_state.joint_state``: ``name`` and ``position`` lists [rad or m].

Example::

    ps = chompjax.moveit.planning_scene_from_moveit("scene0001.yaml")
    plan = chompjax.plan_motion(robot, "arm", ps.scene, q_start, q_goal,
                                allowed_collision=ps.allowed_collision,
                                joint_positions=ps.joint_positions)
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from chompjax import collision_sdf as sdf

__all__ = ["MoveItScene", "collision_objects", "planning_scene_from_moveit",
           "scene_from_moveit"]

PRIMITIVE_TYPES = {1: "box", 2: "sphere", 3: "cylinder", 4: "cone"}
SUPPORTED = ("box", "sphere", "cylinder")
OPERATIONS = {0: "add", 1: "remove", 2: "append", 3: "move"}
DIMENSIONS = {"box": "[x, y, z]", "sphere": "[radius]", "cylinder": "[height, radius]"}
MESH_MODES = ("error", "box")


@dataclasses.dataclass(frozen=True)
class MoveItScene:
    """What a planner needs from a MoveIt PlanningScene (:func:`planning_scene_from_moveit`).

    Attributes:
      scene: the collision objects in the robot's root frame [m].
      allowed_collision: link pairs allowed to touch (the allowed-collision matrix, MoveIt's
        "never/adjacent/default" pairs of the SRDF plus the scene's own), each a
        ``frozenset({link_a, link_b})``; empty when the file has no matrix.
      joint_positions: joint name -> position [rad or m] of ``robot_state.joint_state``
        (the joints outside the planned arms stay there); empty when absent.
      root_pose: (4, 4) pose of the robot's root in the planning frame (the virtual joint
        of ``multi_dof_joint_state``; identity when absent). The scene is already moved
        into the root frame by its inverse.
      name: the scene's ``name``; robot_model_name: its ``robot_model_name``.
      object_ids: the ids of the collision objects read, in file order.
    """

    scene: sdf.Scene
    allowed_collision: frozenset = frozenset()
    joint_positions: Mapping = dataclasses.field(default_factory=dict)
    root_pose: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4), repr=False)
    name: str = ""
    robot_model_name: str = ""
    object_ids: tuple = ()

    def allows(self, link_a: str, link_b: str) -> bool:
        """Whether the matrix allows ``link_a`` and ``link_b`` to touch."""
        return frozenset((link_a, link_b)) in self.allowed_collision


# --------------------------------------------------------------------------------------
# Reading values
# --------------------------------------------------------------------------------------
def _load(path_or_dict: Any) -> Mapping:
    if isinstance(path_or_dict, Mapping):
        return path_or_dict
    if isinstance(path_or_dict, (str, os.PathLike)):
        import yaml

        path = os.fspath(path_or_dict)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"MoveIt scene file not found: {path!r}")
        with open(path, encoding="utf-8") as f:
            try:
                # the C loader where PyYAML has it (10x faster on a robowflex scene)
                data = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
            except yaml.YAMLError as err:
                raise ValueError(f"{path!r} is not valid YAML: {err}") from None
        if not isinstance(data, Mapping):
            raise ValueError(f"{path!r} must hold a PlanningScene mapping, got "
                             f"{type(data).__name__}")
        return data
    raise ValueError(f"scene must be a YAML file path or a dict, got "
                     f"{type(path_or_dict).__name__}: {path_or_dict!r}")


def _is_list(v: Any) -> bool:
    return isinstance(v, Sequence) and not isinstance(v, (str, bytes))


def collision_objects(scene: Mapping) -> list:
    """The ``collision_objects`` list of a PlanningScene dict (``world.collision_objects``)
    or of a bare ``{collision_objects: [...]}``."""
    world = scene.get("world", scene)
    if not isinstance(world, Mapping):
        raise ValueError(f"PlanningScene 'world' must be a mapping, got {world!r}")
    objs = world.get("collision_objects")
    if objs is None:
        raise ValueError(f"no 'world.collision_objects' in the PlanningScene (top-level keys: "
                         f"{sorted(scene)})")
    if not _is_list(objs):
        raise ValueError(f"collision_objects must be a list, got {type(objs).__name__}")
    return list(objs)


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{where} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return v


def _xyz(m: Any, keys: str, where: str, default: float) -> np.ndarray:
    """A vector given as a mapping over ``keys`` (missing keys: ``default``, w: 1) or as a
    list of ``len(keys)`` numbers (robowflex's form)."""
    if m is None:
        m = {}
    if _is_list(m):
        if len(m) != len(keys):
            raise ValueError(f"{where} must be a list of {len(keys)} numbers [{', '.join(keys)}]"
                             f" or a mapping with keys {list(keys)}, got {list(m)!r}")
        return np.array([_number(v, f"{where}[{i}] ({k})") for i, (k, v)
                         in enumerate(zip(keys, m))])
    if not isinstance(m, Mapping):
        raise ValueError(f"{where} must be a mapping with keys {list(keys)} or a list of "
                         f"{len(keys)} numbers, got {m!r}")
    extra = sorted(set(m) - set(keys))
    if extra:
        raise ValueError(f"{where}: unknown keys {extra}; allowed keys are {list(keys)}")
    return np.array([_number(m.get(k, default if k != "w" else 1.0), f"{where}.{k}")
                     for k in keys])


def quat_xyzw_to_matrix(q: np.ndarray, where: str = "orientation") -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w) (normalised; zero norm is an error)."""
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        raise ValueError(f"{where} must be a non-zero quaternion (x, y, z, w), got {q.tolist()}")
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _transform(m: Any, where: str, pos: str = "position", rot: str = "orientation") -> np.ndarray:
    """4x4 transform of a geometry_msgs/Pose (``position``, ``orientation``) or Transform
    (``translation``, ``rotation``) mapping; identity when None."""
    if m is None:
        return np.eye(4)
    if not isinstance(m, Mapping):
        raise ValueError(f"{where} must be a mapping ({pos}, {rot}), got {m!r}")
    extra = sorted(set(m) - {pos, rot})
    if extra:
        raise ValueError(f"{where}: unknown keys {extra}; allowed are {pos}, {rot}")
    t = np.eye(4)
    t[:3, 3] = _xyz(m.get(pos), "xyz", f"{where}.{pos}", 0.0)
    quat = _xyz(m.get(rot), "xyzw", f"{where}.{rot}", 0.0)
    t[:3, :3] = quat_xyzw_to_matrix(quat, f"{where}.{rot}")
    return t


def _pose(m: Any, where: str) -> np.ndarray:
    """4x4 transform of a geometry_msgs/Pose (position xyz, orientation xyzw)."""
    return _transform(m, where)


# --------------------------------------------------------------------------------------
# Collision objects
# --------------------------------------------------------------------------------------
def _primitive_type(value: Any, where: str) -> str:
    if isinstance(value, str):
        name = value.strip().lower()
    elif isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        name = PRIMITIVE_TYPES.get(int(value), "")
    else:
        name = ""
    if name not in SUPPORTED:
        allowed = ", ".join(f"{k} ({v.upper()})" for k, v in PRIMITIVE_TYPES.items()
                            if v in SUPPORTED)
        raise ValueError(f"{where}.type {value!r} is not supported; allowed: {allowed}")
    return name


def _dims(prim: Mapping, kind: str, where: str) -> np.ndarray:
    need = {"box": 3, "sphere": 1, "cylinder": 2}[kind]
    d = prim.get("dimensions")
    if not _is_list(d) or len(d) < need:
        raise ValueError(f"{where}.dimensions of a {kind} needs {need} numbers "
                         f"({DIMENSIONS[kind]}), got {d!r}")
    out = np.array([_number(v, f"{where}.dimensions[{i}]") for i, v in enumerate(d[:need])])
    if np.any(out <= 0):
        raise ValueError(f"{where}.dimensions must be > 0, got {list(d)}")
    return out


def _mesh_box(mesh: Any, t: np.ndarray, where: str) -> sdf.Box:
    """The oriented bounding box of a shape_msgs/Mesh's vertices, posed by ``t``."""
    from trimesh.bounds import oriented_bounds

    verts = mesh.get("vertices") if isinstance(mesh, Mapping) else None
    if not _is_list(verts) or len(verts) < 4:
        raise ValueError(f"{where}.vertices must list at least 4 points (x, y, z), got "
                         f"{verts!r}")
    v = np.array([_xyz(p, "xyz", f"{where}.vertices[{k}]", 0.0) for k, p in enumerate(verts)])
    to_origin, extents = oriented_bounds(v)
    box_t = t @ np.linalg.inv(to_origin)
    return sdf.Box(centre=box_t[:3, 3], half_extents=np.maximum(0.5 * extents, 1e-6),
                   rotation=box_t[:3, :3])


def _object_primitives(obj: Mapping, i: int, frames: Mapping, meshes: str
                       ) -> tuple[list, list, list, list]:
    """One collision object of a PlanningScene as our shapes: (boxes, cylinders, spheres,
    half-spaces) in the world [m], its pose in its header's frame (``frames``)."""
    name = obj.get("id", f"#{i}")
    where = f"collision_objects[{i}] ({name!r})"
    op = obj.get("operation", 0)
    op_name = OPERATIONS.get(op, op) if not isinstance(op, str) else op.lower()
    if op_name not in ("add", "append"):
        raise ValueError(f"{where}.operation {op!r} is not supported; a scene lists objects "
                         f"to ADD (0) or APPEND (2)")
    header = obj.get("header")
    frame = header.get("frame_id", "") if isinstance(header, Mapping) else ""
    t_obj = frames.get(frame, np.eye(4)) @ _pose(obj.get("pose"), f"{where}.pose")
    boxes = _mesh_boxes(obj, t_obj, where, meshes)
    b, cyls, sphs = _solid_primitives(obj, t_obj, where)
    hsp = _planes(obj, t_obj, where)
    if not (boxes or b or cyls or sphs or hsp):
        raise ValueError(f"{where} has no primitives, meshes or planes")
    return boxes + b, cyls, sphs, hsp


def _mesh_boxes(obj: Mapping, t_obj: np.ndarray, where: str, meshes: str) -> list:
    """An object's meshes as their oriented bounding boxes (``meshes = "box"``)."""
    mesh_list = obj.get("meshes") or []
    if not mesh_list:
        return []
    if meshes != "box":
        raise ValueError(
            f"{where} has meshes; only box, sphere and cylinder primitives and planes are "
            f"supported (or pass meshes='box' to use each mesh's oriented bounding box)")
    mesh_poses = obj.get("mesh_poses") or []
    if len(mesh_poses) not in (0, len(mesh_list)):
        raise ValueError(f"{where}: {len(mesh_list)} meshes but {len(mesh_poses)} "
                         f"mesh_poses")
    return [_mesh_box(mesh, t_obj @ _pose(mesh_poses[k] if mesh_poses else None,
                                          f"{where}.mesh_poses[{k}]"), f"{where}.meshes[{k}]")
            for k, mesh in enumerate(mesh_list)]


def _solid_primitives(obj: Mapping, t_obj: np.ndarray, where: str) -> tuple[list, list, list]:
    """An object's box, cylinder and sphere primitives [m], each at its primitive pose."""
    boxes, cyls, sphs = [], [], []
    prims = obj.get("primitives") or []
    poses = obj.get("primitive_poses") or []
    if not _is_list(prims) or not _is_list(poses):
        raise ValueError(f"{where}.primitives and .primitive_poses must be lists, got "
                         f"{type(prims).__name__} and {type(poses).__name__}")
    if len(poses) not in (0, len(prims)):
        raise ValueError(f"{where}: {len(prims)} primitives but {len(poses)} primitive_poses")
    for k, prim in enumerate(prims):
        pw = f"{where}.primitives[{k}]"
        if not isinstance(prim, Mapping):
            raise ValueError(f"{pw} must be a mapping (type, dimensions), got {prim!r}")
        kind = _primitive_type(prim.get("type"), pw)
        d = _dims(prim, kind, pw)
        t = t_obj @ _pose(poses[k] if poses else None, f"{where}.primitive_poses[{k}]")
        c, r = t[:3, 3], t[:3, :3]
        if kind == "box":
            boxes.append(sdf.Box(centre=c, half_extents=0.5 * d, rotation=r))
        elif kind == "sphere":
            sphs.append(sdf.Sphere(centre=c, radius=float(d[0])))
        else:
            cyls.append(sdf.Cylinder(centre=c, axis=r[:, 2], radius=float(d[1]),
                                     height=float(d[0])))
    return boxes, cyls, sphs


def _planes(obj: Mapping, t_obj: np.ndarray, where: str) -> list:
    """An object's planes ``a x + b y + c z + d = 0`` (object frame) as half-spaces."""
    hsp = []
    for k, plane in enumerate(obj.get("planes") or []):
        pw = f"{where}.planes[{k}]"
        coef = plane.get("coef") if isinstance(plane, Mapping) else None
        if not _is_list(coef) or len(coef) != 4:
            raise ValueError(f"{pw}.coef must be [a, b, c, d], got {coef!r}")
        a = np.array([_number(v, f"{pw}.coef[{j}]") for j, v in enumerate(coef)])
        n_norm = float(np.linalg.norm(a[:3]))
        if n_norm < 1e-12:
            raise ValueError(f"{pw}.coef must have a non-zero normal (a, b, c), got {coef!r}")
        n_obj, p_obj = a[:3] / n_norm, -a[3] / n_norm * a[:3] / n_norm
        hsp.append(sdf.HalfSpace(point=t_obj[:3, :3] @ p_obj + t_obj[:3, 3],
                                 normal=t_obj[:3, :3] @ n_obj))
    return hsp


def _moved(shapes: list, t: np.ndarray) -> list:
    """Primitives moved by the rigid transform ``t`` (4, 4)."""
    r, p = t[:3, :3], t[:3, 3]
    out = []
    for s in shapes:
        if isinstance(s, sdf.Box):
            out.append(sdf.Box(centre=r @ np.asarray(s.centre) + p, half_extents=s.half_extents,
                               rotation=r @ (np.eye(3) if s.rotation is None
                                                        else np.asarray(s.rotation))))
        elif isinstance(s, sdf.Cylinder):
            out.append(sdf.Cylinder(centre=r @ np.asarray(s.centre) + p,
                                    axis=r @ np.asarray(s.axis), radius=s.radius,
                                    height=s.height))
        elif isinstance(s, sdf.Sphere):
            out.append(sdf.Sphere(centre=r @ np.asarray(s.centre) + p, radius=s.radius))
        else:
            out.append(sdf.HalfSpace(point=r @ np.asarray(s.point) + p,
                                     normal=r @ np.asarray(s.normal)))
    return out


# --------------------------------------------------------------------------------------
# Frames, the allowed-collision matrix, the robot state
# --------------------------------------------------------------------------------------
def fixed_frames(data: Mapping) -> dict:
    """frame name -> (4, 4) pose in the planning frame, from ``fixed_frame_transforms``
    (``geometry_msgs/TransformStamped``: ``child_frame_id``, ``transform: {translation,
    rotation}``)."""
    items = data.get("fixed_frame_transforms") or []
    if not _is_list(items):
        raise ValueError(f"fixed_frame_transforms must be a list, got {type(items).__name__}")
    out = {}
    for k, item in enumerate(items):
        where = f"fixed_frame_transforms[{k}]"
        if not isinstance(item, Mapping):
            raise ValueError(f"{where} must be a mapping (child_frame_id, transform), got "
                             f"{item!r}")
        child = item.get("child_frame_id")
        if not isinstance(child, str) or not child:
            raise ValueError(f"{where}.child_frame_id must be a frame name, got {child!r}")
        out[child] = _transform(item.get("transform"), f"{where}.transform", "translation",
                                "rotation")
    return out


def _bool_row(row: Any, n: int, where: str) -> list:
    if isinstance(row, Mapping):
        row = row.get("enabled")
        where = f"{where}.enabled"
    if not _is_list(row) or len(row) != n:
        raise ValueError(f"{where} must list {n} booleans (one per entry name), got {row!r}")
    out = []
    for j, v in enumerate(row):
        if isinstance(v, bool) or (isinstance(v, (int, np.integer)) and v in (0, 1)):
            out.append(bool(v))
        else:
            raise ValueError(f"{where}[{j}] must be true or false, got {v!r}")
    return out


def _names(v: Any, where: str) -> list:
    if v is None:
        return []
    if not _is_list(v) or not all(isinstance(s, str) and s for s in v):
        raise ValueError(f"{where} must be a list of link names, got {v!r}")
    return list(v)


def allowed_collisions(data: Mapping) -> frozenset:
    """The link pairs (``frozenset({a, b})``) the ``allowed_collision_matrix`` allows to
    touch. Rows ``entry_values[i]`` (booleans, or ``{enabled: [...]}``) over
    ``entry_names``; where the matrix is not symmetric, entry (j, i) with j > i wins, as
    when MoveIt reads the message. A link with ``default_entry_values`` true is allowed to
    touch every link the matrix names."""
    acm = data.get("allowed_collision_matrix")
    if acm is None:
        return frozenset()
    if not isinstance(acm, Mapping):
        raise ValueError(f"allowed_collision_matrix must be a mapping (entry_names, "
                         f"entry_values), got {acm!r}")
    names = _names(acm.get("entry_names"), "allowed_collision_matrix.entry_names")
    rows = acm.get("entry_values") or []
    if not _is_list(rows) or len(rows) != len(names):
        raise ValueError(f"allowed_collision_matrix.entry_values must have one row per entry "
                         f"name ({len(names)}), got {len(rows) if _is_list(rows) else rows!r}")
    mat = [_bool_row(r, len(names), f"allowed_collision_matrix.entry_values[{i}]")
           for i, r in enumerate(rows)]
    pairs = {frozenset((names[i], names[j])) for i in range(len(names))
             for j in range(i) if mat[i][j] and names[i] != names[j]}
    d_names = _names(acm.get("default_entry_names"),
                     "allowed_collision_matrix.default_entry_names")
    d_vals = _bool_row(acm.get("default_entry_values") or [], len(d_names),
                       "allowed_collision_matrix.default_entry_values")
    everyone = set(names) | set(d_names)
    for a, on in zip(d_names, d_vals):
        if on:
            pairs |= {frozenset((a, b)) for b in everyone if b != a}
    return frozenset(pairs)


def srdf_allowed_collisions(path: str) -> frozenset:
    """The link pairs an SRDF file disables (``<disable_collisions link1= link2=>``, as
    MoveIt's setup assistant writes them: adjacent, never or always in collision) as an
    allowed-collision set of ``frozenset({link1, link2})``, for ``plan_motion`` and
    ``verify.mujoco_check``'s ``allowed_collision``.

    Raises:
      FileNotFoundError: the file does not exist.
      ValueError: the file is not XML, or an entry lacks a link name.
    """
    import xml.etree.ElementTree as ET

    if not os.path.isfile(path):
        raise FileNotFoundError(f"SRDF file not found: {path!r}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"SRDF file {path!r} is not valid XML: {e}") from None
    pairs = set()
    for k, e in enumerate(root.iter("disable_collisions")):
        a, b = e.get("link1"), e.get("link2")
        if not a or not b:
            raise ValueError(f"SRDF {path!r}: disable_collisions entry {k} needs link1 and "
                             f"link2, got {dict(e.attrib)!r}")
        if a != b:
            pairs.add(frozenset((a, b)))
    return frozenset(pairs)


def robot_state(data: Mapping, where: str = "robot_state") -> tuple[dict, np.ndarray]:
    """Joint positions (name -> value [rad or m]) of a ``moveit_msgs/RobotState`` in
    ``data[where]`` and the pose (4, 4) of the robot's root in the planning frame (its
    ``multi_dof_joint_state``: the virtual joint; identity when absent or identity)."""
    state = data.get(where)
    if state is None:
        return {}, np.eye(4)
    if not isinstance(state, Mapping):
        raise ValueError(f"{where} must be a mapping (joint_state, ...), got {state!r}")
    attached = state.get("attached_collision_objects") or []
    if attached:
        ids = [a.get("object", {}).get("id", "?") if isinstance(a, Mapping) else a
               for a in attached]
        raise ValueError(f"{where}.attached_collision_objects {ids} are not supported "
                         f"(objects held by the robot); detach them into world.collision_objects")
    js = state.get("joint_state") or {}
    if not isinstance(js, Mapping):
        raise ValueError(f"{where}.joint_state must be a mapping (name, position), got {js!r}")
    names = _names(js.get("name"), f"{where}.joint_state.name")
    pos = js.get("position") or []
    if not _is_list(pos) or len(pos) != len(names):
        raise ValueError(f"{where}.joint_state.position must list one number per name "
                         f"({len(names)}), got {pos!r}")
    joints = {n: _number(v, f"{where}.joint_state.position[{k}] ({n})")
              for k, (n, v) in enumerate(zip(names, pos))}
    if len(joints) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"{where}.joint_state.name repeats {dup}")
    mdof = state.get("multi_dof_joint_state") or {}
    if not isinstance(mdof, Mapping):
        raise ValueError(f"{where}.multi_dof_joint_state must be a mapping, got {mdof!r}")
    m_names = _names(mdof.get("joint_names"), f"{where}.multi_dof_joint_state.joint_names")
    tfs = mdof.get("transforms") or []
    if not _is_list(tfs) or len(tfs) != len(m_names):
        raise ValueError(f"{where}.multi_dof_joint_state.transforms must list one transform "
                         f"per joint name ({len(m_names)}), got {tfs!r}")
    moved = {}
    for k, (n, tf) in enumerate(zip(m_names, tfs)):
        t = _transform(tf, f"{where}.multi_dof_joint_state.transforms[{k}] ({n})",
                       "translation", "rotation")
        if not np.allclose(t, np.eye(4), atol=1e-12):
            moved[n] = t
    if len(moved) > 1:
        raise ValueError(f"{where}.multi_dof_joint_state moves {sorted(moved)}; one multi-DOF "
                         f"joint (the virtual joint of the robot's root) is supported")
    return joints, next(iter(moved.values()), np.eye(4))


# --------------------------------------------------------------------------------------
# The scene
# --------------------------------------------------------------------------------------
def planning_scene_from_moveit(path_or_dict: Any, *, meshes: str = "error") -> MoveItScene:
    """A MoveIt PlanningScene (file or dict) as a :class:`MoveItScene`: the collision
    objects in the robot's root frame, the allowed-collision matrix and the robot state.

    Args:
      path_or_dict: a YAML file (a ``moveit_msgs/PlanningScene``, or just
        ``{collision_objects: [...]}``) or the same structure as a dict; mapping or list
        vectors (see the module docstring). Lengths in metres; a primitive's pose is
        ``frame @ object.pose @ primitive_poses[k]``.
      meshes: "error" (a mesh object is refused) or "box" (each mesh becomes its
        vertices' oriented bounding box).

    Raises:
      FileNotFoundError: the file does not exist.
      ValueError: bad YAML or structure, an unsupported shape, operation or attached object,
        non-positive sizes, zero quaternions, a malformed matrix or joint state; the
        message names the object or field.
    """
    if meshes not in MESH_MODES:
        raise ValueError(f"meshes must be one of {MESH_MODES}, got {meshes!r}")
    data = _load(path_or_dict)
    objs = collision_objects(data)
    frames = fixed_frames(data)
    joints, root = robot_state(data)
    acm = allowed_collisions(data)
    shapes: list = [[], [], [], []]
    ids = []
    for i, obj in enumerate(objs):
        if not isinstance(obj, Mapping):
            raise ValueError(f"collision_objects[{i}] must be a mapping, got {obj!r}")
        for acc, got in zip(shapes, _object_primitives(obj, i, frames, meshes)):
            acc += got
        ids.append(str(obj.get("id", f"#{i}")))
    if not np.allclose(root, np.eye(4), atol=1e-12):
        shapes = [_moved(s, np.linalg.inv(root)) for s in shapes]
    boxes, cyls, sphs, hsp = shapes
    scene = sdf.make_scene(cylinders=cyls, boxes=boxes, spheres=sphs, halfspaces=hsp)
    name, model = data.get("name", ""), data.get("robot_model_name", "")
    return MoveItScene(scene=scene, allowed_collision=acm, joint_positions=joints,
                       root_pose=root, name=str(name or ""), robot_model_name=str(model or ""),
                       object_ids=tuple(ids))


def scene_from_moveit(path_or_dict: Any, *, meshes: str = "error") -> sdf.Scene:
    """The collision objects of a MoveIt PlanningScene as a :class:`~chompjax.collision_sdf.Scene`.

    Args:
      path_or_dict: a YAML file (a ``moveit_msgs/PlanningScene``, or just
        ``{collision_objects: [...]}``) or the same structure as a dict, vectors as
        mappings or lists. Lengths in metres; a primitive's world pose is
        ``object.pose @ primitive_poses[k]``.
      meshes: "error" or "box" (see :func:`planning_scene_from_moveit`).

    Returns:
      The scene (boxes with half extents ``dimensions / 2``; cylinders along the
      primitive's z axis, ``dimensions = [height, radius]``; spheres ``[radius]``), in the
      robot's root frame. :func:`planning_scene_from_moveit` also returns the
      allowed-collision matrix and the robot state.

    Raises:
      FileNotFoundError: the file does not exist.
      ValueError: bad YAML or structure, an unsupported shape or operation, non-positive
        sizes, zero quaternions; the message names the object and field.
    """
    return planning_scene_from_moveit(path_or_dict, meshes=meshes).scene


# --------------------------------------------------------------------------------------
# The motion request
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class MoveItRequest:
    """A joint-goal ``moveit_msgs/MotionPlanRequest`` (:func:`motion_request_from_moveit`).

    Attributes:
      group: the planning group (``group_name``).
      start: joint name -> position [rad or m] of ``start_state.joint_state`` (every joint
        it names, in or outside the group).
      goal: joint name -> position [rad or m] of the first goal's ``joint_constraints``.
      start_pose: (4, 4) the robot root's pose in the planning frame (the virtual joint).
      planner_id, allowed_planning_time: as requested [s].
    """

    group: str
    start: Mapping
    goal: Mapping
    start_pose: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4), repr=False)
    planner_id: str = ""
    allowed_planning_time: float = 0.0

    def joints(self, names, which: str = "goal") -> np.ndarray:
        """The positions [rad] of ``names`` in ``which`` ("start" or "goal").

        Raises:
          ValueError: ``which`` is neither, or a name it does not give."""
        if which not in ("start", "goal"):
            raise ValueError(f"which must be 'start' or 'goal', got {which!r}")
        src = self.start if which == "start" else self.goal
        missing = [n for n in names if n not in src]
        if missing:
            raise ValueError(f"the request's {which} does not give joints {missing} "
                             f"(it gives {sorted(src)})")
        return np.array([src[n] for n in names], dtype=np.float64)


def motion_request_from_moveit(path_or_dict: Any) -> MoveItRequest:
    """A MoveIt MotionPlanRequest (YAML file or dict; MotionBenchMaker's
    ``requestNNNN.yaml``) with a joint goal, as a :class:`MoveItRequest`.

    Raises:
      FileNotFoundError: the file does not exist.
      ValueError: bad YAML or structure, no ``goal_constraints`` or a goal with other than
        joint constraints, a malformed start state; the message names the field.
    """
    data = _load(path_or_dict)
    start, pose = robot_state(data, "start_state")
    goals = data.get("goal_constraints")
    if not _is_list(goals) or not goals or not isinstance(goals[0], Mapping):
        raise ValueError(f"goal_constraints must be a non-empty list of constraints, got "
                         f"{goals!r}")
    g0 = goals[0]
    other = [k for k in ("position_constraints", "orientation_constraints",
                         "visibility_constraints") if g0.get(k)]
    if other:
        raise ValueError(f"goal_constraints[0] has {other}; only joint_constraints (a joint "
                         f"goal) are supported")
    jc = g0.get("joint_constraints")
    if not _is_list(jc) or not jc:
        raise ValueError(f"goal_constraints[0].joint_constraints must be a non-empty list, "
                         f"got {jc!r}")
    goal = {}
    for k, c in enumerate(jc):
        where = f"goal_constraints[0].joint_constraints[{k}]"
        if not isinstance(c, Mapping) or not isinstance(c.get("joint_name"), str):
            raise ValueError(f"{where} must name a joint_name, got {c!r}")
        goal[c["joint_name"]] = _number(c.get("position"), f"{where}.position")
    group = data.get("group_name", "")
    return MoveItRequest(group=str(group or ""), start=start, goal=goal, start_pose=pose,
                         planner_id=str(data.get("planner_id", "") or ""),
                         allowed_planning_time=float(data.get("allowed_planning_time", 0) or 0))
