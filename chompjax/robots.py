"""Robot description files: the URDFs and meshes shipped by example-robot-data.

This module only finds and cleans URDF text so that MuJoCo's URDF compiler (the
parser used by :mod:`chompjax.kinematics`) accepts it. It holds the built-in robot
table: arms, grasp frames and defaults of PR2 and Baxter.
"""

from __future__ import annotations

import importlib.metadata
import os
import re
from dataclasses import dataclass

PACKAGE_PREFIX = "package://example-robot-data/robots/"


@dataclass(frozen=True)
class BuiltinRobot:
    """A robot shipped by example-robot-data with the arms chompjax plans for.

    Attributes:
      urdf: path of the URDF relative to the example-robot-data robots folder.
      arms: arm name -> (base link, grasp-frame link); the arm's joints are the
        movable joints on the path between them.
      strand_axis: unit vector in the grasp frame along which the gripper holds the
        ring (the piece of width g_w runs along it).
      approach_axis: unit vector in the grasp frame pointing out of the gripper.
      fixed_joints: joint name -> value for joints outside the arms (e.g. PR2 torso).
    """

    urdf: str
    arms: dict
    strand_axis: tuple
    approach_axis: tuple
    fixed_joints: dict


BUILTIN_ROBOTS = {
    "pr2": BuiltinRobot(
        urdf="pr2_description/urdf/pr2.urdf",
        arms={
            "left": ("torso_lift_link", "l_gripper_tool_frame"),
            "right": ("torso_lift_link", "r_gripper_tool_frame"),
        },
        # PR2 tool frame: x is the approach axis, the fingers close along y, so the
        # held piece of ring (the finger pads' width) runs along z.
        strand_axis=(0.0, 0.0, 1.0),
        approach_axis=(1.0, 0.0, 0.0),
        fixed_joints={"torso_lift_joint": 0.15},
    ),
    "baxter": BuiltinRobot(
        urdf="baxter_description/urdf/baxter.urdf",
        arms={
            "left": ("torso", "left_gripper"),
            "right": ("torso", "right_gripper"),
        },
        # Baxter's gripper frame: z is the approach axis, the fingers close along y,
        # so the held piece of ring runs along x.
        strand_axis=(1.0, 0.0, 0.0),
        approach_axis=(0.0, 0.0, 1.0),
        fixed_joints={},
    ),
}


def robots_root() -> str:
    """Folder holding example-robot-data's robots (``.../example-robot-data/robots``)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as err:  # pragma: no cover
        raise FileNotFoundError(
            "example-robot-data is not installed: pip install example-robot-data"
        ) from err
    return str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))


def resolve_package_paths(urdf_text: str, urdf_dir: str) -> str:
    """Rewrite ``package://example-robot-data/robots/`` and relative mesh paths to
    absolute file paths."""
    text = urdf_text.replace(PACKAGE_PREFIX, robots_root() + "/")

    def _abs(match: re.Match) -> str:
        path = match.group(2)
        if path.startswith("package://") or os.path.isabs(path):
            return match.group(0)
        return f'{match.group(1)}"{os.path.normpath(os.path.join(urdf_dir, path))}"'

    return re.sub(r'(filename=)"([^"]+)"', _abs, text)


def clean_urdf(urdf_text: str, urdf_dir: str) -> str:
    """URDF text that MuJoCo's compiler and pytorch-kinematics both accept.

    Removes ``<transmission>`` and ``<gazebo>`` elements and resolves mesh paths.
    """
    text = re.sub(r"<transmission.*?</transmission>", "", urdf_text, flags=re.S)
    text = re.sub(r"<gazebo.*?</gazebo>", "", text, flags=re.S)
    return resolve_package_paths(text, urdf_dir)


def mujoco_urdf(urdf_text: str) -> str:
    """Cleaned URDF prepared for MuJoCo: visuals and DAE collision meshes dropped
    (MuJoCo has no DAE decoder), static links kept as bodies, inertias balanced."""
    text = re.sub(r"<visual\b.*?</visual>", "", urdf_text, flags=re.S)
    text = re.sub(
        r"<collision\b(?:(?!</collision>).)*?\.dae\"(?:(?!</collision>).)*?</collision>",
        "",
        text,
        flags=re.S | re.I,
    )
    compiler = (
        '<mujoco><compiler strippath="false" balanceinertia="true" '
        'discardvisual="true" fusestatic="false" angle="radian"/></mujoco>'
    )
    return re.sub(r"(<robot\b[^>]*>)", r"\1" + compiler, text, count=1)


def read_urdf(path: str) -> str:
    """Read a URDF file and return cleaned text (see :func:`clean_urdf`)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"URDF file not found: {path!r}")
    with open(path, encoding="utf-8") as f:
        return clean_urdf(f.read(), os.path.dirname(os.path.abspath(path)))


def builtin_urdf_path(name: str) -> str:
    """Absolute path of a built-in robot's URDF."""
    return os.path.join(robots_root(), BUILTIN_ROBOTS[name].urdf)


def dae_collision_meshes(urdf_text: str) -> dict:
    """link name -> list of (mesh path, xyz, rpy) for DAE collision meshes, which
    MuJoCo cannot load (they are fitted with spheres through trimesh instead)."""
    out: dict = {}
    for link in re.finditer(r'<link\s+name="([^"]+)"(.*?)</link>', urdf_text, flags=re.S):
        for col in re.finditer(r"<collision\b(.*?)</collision>", link.group(2), flags=re.S):
            body = col.group(1)
            mesh = re.search(r'<mesh\s+filename="([^"]+\.dae)"', body, flags=re.I)
            if not mesh:
                continue
            origin = re.search(r"<origin\b([^>]*)/?>", body)
            xyz = rpy = "0 0 0"
            if origin:
                m1 = re.search(r'xyz="([^"]+)"', origin.group(1))
                m2 = re.search(r'rpy="([^"]+)"', origin.group(1))
                xyz = m1.group(1) if m1 else xyz
                rpy = m2.group(1) if m2 else rpy
            out.setdefault(link.group(1), []).append(
                (mesh.group(1), [float(v) for v in xyz.split()], [float(v) for v in rpy.split()])
            )
    return out
