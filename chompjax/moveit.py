"""MoveIt planning scenes as chompjax obstacle scenes.

:func:`scene_from_moveit` reads the collision objects of a ``moveit_msgs/PlanningScene``
(the YAML that ``ros2 topic echo --once /monitored_planning_scene`` or a scene dump writes,
or the same structure as a dict) into a :class:`chompjax.collision_sdf.Scene`.

Supported: solid primitives ``BOX`` (1), ``SPHERE`` (2) and ``CYLINDER`` (3) of
``shape_msgs/SolidPrimitive`` (type as the number or its name), several primitives per
object, each posed by ``primitive_poses`` relative to the object's ``pose`` (MoveIt >= Noetic;
identity when absent), positions ``{x, y, z}`` [m] and orientations as quaternions
``{x, y, z, w}``; ``planes`` (``coef: [a, b, c, d]``) become half-spaces
``a x + b y + c z + d <= 0``. Poses are taken in the planning frame (the robot's root link):
no TF lookups. Meshes, cones and operations other than ADD/APPEND are refused with an error.

Example::

    scene = chompjax.scene_from_moveit({"world": {"collision_objects": [
        {"id": "table", "primitives": [{"type": "box", "dimensions": [1.0, 0.6, 0.05]}],
         "primitive_poses": [{"position": {"x": 0.5, "y": 0.0, "z": 0.4}}]}]}})
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from chompjax import collision_sdf as sdf

__all__ = ["scene_from_moveit", "collision_objects"]

PRIMITIVE_TYPES = {1: "box", 2: "sphere", 3: "cylinder", 4: "cone"}
SUPPORTED = ("box", "sphere", "cylinder")
OPERATIONS = {0: "add", 1: "remove", 2: "append", 3: "move"}
DIMENSIONS = {"box": "[x, y, z]", "sphere": "[radius]", "cylinder": "[height, radius]"}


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
                data = yaml.safe_load(f)
            except yaml.YAMLError as err:
                raise ValueError(f"{path!r} is not valid YAML: {err}") from None
        if not isinstance(data, Mapping):
            raise ValueError(f"{path!r} must hold a PlanningScene mapping, got "
                             f"{type(data).__name__}")
        return data
    raise ValueError(f"scene must be a YAML file path or a dict, got "
                     f"{type(path_or_dict).__name__}: {path_or_dict!r}")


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
    if not isinstance(objs, Sequence) or isinstance(objs, str):
        raise ValueError(f"collision_objects must be a list, got {type(objs).__name__}")
    return list(objs)


def _number(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return v


def _xyz(m: Any, keys: str, where: str, default: float) -> np.ndarray:
    if m is None:
        m = {}
    if not isinstance(m, Mapping):
        raise ValueError(f"{where} must be a mapping with keys {list(keys)}, got {m!r}")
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


def _pose(m: Any, where: str) -> np.ndarray:
    """4x4 transform of a geometry_msgs/Pose mapping (position xyz, orientation xyzw)."""
    if m is None:
        return np.eye(4)
    if not isinstance(m, Mapping):
        raise ValueError(f"{where} must be a Pose mapping (position, orientation), got {m!r}")
    extra = sorted(set(m) - {"position", "orientation"})
    if extra:
        raise ValueError(f"{where}: unknown keys {extra}; allowed are position, orientation")
    t = np.eye(4)
    t[:3, 3] = _xyz(m.get("position"), "xyz", f"{where}.position", 0.0)
    quat = _xyz(m.get("orientation"), "xyzw", f"{where}.orientation", 0.0)
    t[:3, :3] = quat_xyzw_to_matrix(quat, f"{where}.orientation")
    return t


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
    if not isinstance(d, Sequence) or isinstance(d, str) or len(d) < need:
        raise ValueError(f"{where}.dimensions of a {kind} needs {need} numbers "
                         f"({DIMENSIONS[kind]}), got {d!r}")
    out = np.array([_number(v, f"{where}.dimensions[{i}]") for i, v in enumerate(d[:need])])
    if np.any(out <= 0):
        raise ValueError(f"{where}.dimensions must be > 0, got {list(d)}")
    return out


def _object_primitives(obj: Mapping, i: int) -> tuple[list, list, list, list]:
    name = obj.get("id", f"#{i}")
    where = f"collision_objects[{i}] ({name!r})"
    op = obj.get("operation", 0)
    op_name = OPERATIONS.get(op, op) if not isinstance(op, str) else op.lower()
    if op_name not in ("add", "append"):
        raise ValueError(f"{where}.operation {op!r} is not supported; a scene lists objects "
                         f"to ADD (0) or APPEND (2)")
    if obj.get("meshes"):
        raise ValueError(f"{where} has meshes; only box, sphere and cylinder primitives and "
                         f"planes are supported")
    prims = obj.get("primitives") or []
    poses = obj.get("primitive_poses") or []
    if len(poses) not in (0, len(prims)):
        raise ValueError(f"{where}: {len(prims)} primitives but {len(poses)} primitive_poses")
    t_obj = _pose(obj.get("pose"), f"{where}.pose")
    boxes, cyls, sphs, hsp = [], [], [], []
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
    for k, plane in enumerate(obj.get("planes") or []):
        pw = f"{where}.planes[{k}]"
        coef = plane.get("coef") if isinstance(plane, Mapping) else None
        if not isinstance(coef, Sequence) or len(coef) != 4:
            raise ValueError(f"{pw}.coef must be [a, b, c, d], got {coef!r}")
        a = np.array([_number(v, f"{pw}.coef[{j}]") for j, v in enumerate(coef)])
        n_norm = float(np.linalg.norm(a[:3]))
        if n_norm < 1e-12:
            raise ValueError(f"{pw}.coef must have a non-zero normal (a, b, c), got {coef!r}")
        n_obj, p_obj = a[:3] / n_norm, -a[3] / n_norm * a[:3] / n_norm
        hsp.append(sdf.HalfSpace(point=t_obj[:3, :3] @ p_obj + t_obj[:3, 3],
                                 normal=t_obj[:3, :3] @ n_obj))
    if not (boxes or cyls or sphs or hsp):
        raise ValueError(f"{where} has no primitives or planes")
    return boxes, cyls, sphs, hsp


def scene_from_moveit(path_or_dict: Any) -> sdf.Scene:
    """The collision objects of a MoveIt PlanningScene as a :class:`~chompjax.collision_sdf.Scene`.

    Args:
      path_or_dict: a YAML file (a ``moveit_msgs/PlanningScene``, or just
        ``{collision_objects: [...]}``) or the same structure as a dict. Lengths in metres;
        a primitive's world pose is ``object.pose @ primitive_poses[k]``.

    Returns:
      The scene (boxes with half extents ``dimensions / 2``; cylinders along the
      primitive's z axis, ``dimensions = [height, radius]``; spheres ``[radius]``).

    Raises:
      FileNotFoundError: the file does not exist.
      ValueError: bad YAML or structure, an unsupported shape or operation, non-positive
        sizes, zero quaternions; the message names the object and field.
    """
    objs = collision_objects(_load(path_or_dict))
    boxes, cyls, sphs, hsp = [], [], [], []
    for i, obj in enumerate(objs):
        if not isinstance(obj, Mapping):
            raise ValueError(f"collision_objects[{i}] must be a mapping, got {obj!r}")
        b, c, s, h = _object_primitives(obj, i)
        boxes += b
        cyls += c
        sphs += s
        hsp += h
    return sdf.make_scene(cylinders=cyls, boxes=boxes, spheres=sphs, halfspaces=hsp)
