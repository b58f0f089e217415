"""Robot description files: the URDFs and meshes shipped by example-robot-data.

This module only finds and cleans URDF text so that MuJoCo's URDF compiler (the
parser used by :mod:`chompjax.kinematics`) accepts it. It holds the built-in robot
table: arms, grasp frames and defaults of PR2 and Baxter.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import re
from dataclasses import dataclass

PACKAGE_PREFIX = "package://example-robot-data/robots/"  # the built-in robots' meshes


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


#: how a holder carries the ring (:class:`Holder`)
GRASPS = ("firm", "sliding")
#: how a sliding grasp's eyelet sits on the cross-bar (:class:`Holder`)
EYELETS = ("fixed", "swivel")


@dataclass(frozen=True)
class Holder:
    """A rigid ring holder fixed to each gripper's grasp frame (not in the paper's PR2
    simulation; its Baxter experiment held the rings with a holder on the fingers,
    Fig. 14): a rod of ``length`` [m] along the approach axis out of the fingers, ending
    in a cross-bar of ``width`` [m] along the strand axis that carries the ring; both of
    ``radius`` [m]. The grasp point moves to the cross-bar, so the bulky fingers stay
    ``length`` away from the ring and the cylinder wall (issue 11).

    ``grasp`` is how the cross-bar carries the ring: ``"firm"`` (the paper's assumption 1:
    the ring pinched along the bar, its grasp points fixed on the ring) or ``"sliding"``
    (the ring runs through an eyelet on the bar, ``eyelet_at`` of the way out from its
    inside end, and slides, so the tension equalises round the whole ring, as eq. 9's
    springs in series assume; :func:`chompjax.physics.build_model` models the eyelets).
    ``eyelet_at`` (default ``ring_energy.EYELET_AT``, three quarters) sets where: at 0
    (the bar's inside end, the bar reaching ahead of the eyelet) the eyelets can come to
    the cylinder's front wall at the end, where a bar behind them would keep them off it
    (:func:`chompjax.ending_floor.eyelet_ending_floor`).

    ``eyelet`` is how a sliding grasp's eyelet sits: ``"fixed"`` (its hoop across the
    bar, the ring passing along the bar) or ``"swivel"`` (the hoop turns about the
    cylinder axis to the taut loop's direction through it, where a swivel eye settles
    under a taut ring's pull; :func:`chompjax.physics.swivel_eyelets`). The planner's
    ring model takes the eyelets as points either way; only the replay tells them apart.

    The holder is added to the URDF as a link (collision and visual cylinders) on a
    fixed joint, so the collision spheres, MuJoCo's checks and the viewer all see it.
    """

    length: float
    radius: float = 0.004
    width: float = 0.02
    grasp: str = "firm"
    eyelet_at: float = 0.75          # ring_energy.EYELET_AT (tests/test_task.py checks it)
    eyelet: str = "fixed"

    def __post_init__(self):
        if self.grasp not in GRASPS:
            raise ValueError(f"holder grasp must be one of {GRASPS}, got {self.grasp!r}")
        if self.eyelet not in EYELETS:
            raise ValueError(f"holder eyelet must be one of {EYELETS}, got {self.eyelet!r}")
        e = self.eyelet_at
        if not isinstance(e, (int, float)) or isinstance(e, bool) or not 0.0 <= e <= 1.0:
            raise ValueError(f"holder eyelet_at must be a number in [0, 1] (of the way along "
                             f"the cross-bar from its inside end), got {e!r}")
        for name, lo, hi in (("length", 0.0, 0.3), ("radius", 0.0, 0.02),
                             ("width", 0.0, 0.1)):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not (lo < float(v) <= hi):
                raise ValueError(f"holder {name} must be a number in ({lo}, {hi}] m, got {v!r}")


def _rpy_z_to(v) -> str:
    """URDF ``rpy`` of a rotation that takes the local z axis onto unit vector ``v``."""
    import numpy as np

    z = np.asarray(v, float) / np.linalg.norm(v)
    t = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(t, z)
    x /= np.linalg.norm(x)
    r = np.column_stack([x, np.cross(z, x), z])          # R = Rz(yaw) Ry(pitch) Rx(roll)
    pitch = np.arcsin(-np.clip(r[2, 0], -1.0, 1.0))
    roll, yaw = np.arctan2(r[2, 1], r[2, 2]), np.arctan2(r[1, 0], r[0, 0])
    return f"{roll:.12g} {pitch:.12g} {yaw:.12g}"


def add_holder(urdf_text: str, tips, holder: Holder, approach, strand) -> tuple[str, dict]:
    """URDF text with a :class:`Holder` link ``{tip}_holder`` on each tip link in ``tips``
    (its frame at the cross-bar, oriented as the tip's), and tip -> holder link names."""
    import numpy as np

    a, s = np.asarray(approach, float), np.asarray(strand, float)
    L, r, w = float(holder.length), float(holder.radius), float(holder.width)
    rod_at = " ".join(f"{v:.12g}" for v in -0.5 * L * a)
    geoms = (f'<origin xyz="{rod_at}" rpy="{_rpy_z_to(a)}"/><geometry><cylinder '
             f'radius="{r:.12g}" length="{L:.12g}"/></geometry>',
             f'<origin xyz="0 0 0" rpy="{_rpy_z_to(s)}"/><geometry><cylinder '
             f'radius="{r:.12g}" length="{w:.12g}"/></geometry>')
    names, parts = {}, []
    for tip in tips:
        if not re.search(rf'<link\s+name="{re.escape(tip)}"', urdf_text):
            raise ValueError(f"holder: no link {tip!r} in the URDF")
        name = f"{tip}_holder"
        names[tip] = name
        body = "".join(f"<visual>{g}</visual><collision>{g}</collision>" for g in geoms)
        at = " ".join(f"{v:.12g}" for v in L * a)
        parts.append(f'<link name="{name}">{body}</link><joint name="{name}_joint" '
                     f'type="fixed"><parent link="{tip}"/><child link="{name}"/>'
                     f'<origin xyz="{at}" rpy="0 0 0"/></joint>')
    i = urdf_text.rindex("</robot>")
    return urdf_text[:i] + "".join(parts) + urdf_text[i:], names


def robots_root() -> str:
    """Folder holding example-robot-data's robots (``.../example-robot-data/robots``)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as err:  # pragma: no cover
        raise FileNotFoundError(
            "example-robot-data is not installed: pip install example-robot-data"
        ) from err
    return str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))


def _package_xml_name(folder: str) -> str | None:
    """The ``<name>`` of ``folder/package.xml`` (ROS package manifest), if any."""
    path = os.path.join(folder, "package.xml")
    if not os.path.isfile(path):
        return None
    with open(path, encoding="utf-8", errors="replace") as f:
        m = re.search(r"<name>\s*([^<\s]+)\s*</name>", f.read())
    return m.group(1) if m else None


def _is_package(folder: str, name: str) -> bool:
    if not os.path.isdir(folder):
        return False
    tag = _package_xml_name(folder)
    return tag == name if tag is not None else os.path.basename(os.path.normpath(folder)) == name


def _in_root(root: str, name: str) -> str | None:
    """Package ``name`` at ``root`` itself, ``root/name`` or one level deeper
    (``root/*/name``, e.g. a workspace's ``src``)."""
    if _is_package(root, name):
        return root
    if _is_package(os.path.join(root, name), name):
        return os.path.join(root, name)
    if os.path.isdir(root):
        for sub in sorted(os.listdir(root)):
            cand = os.path.join(root, sub, name)
            if _is_package(cand, name):
                return cand
    return None


def package_search_path(urdf_dir: str, package_dirs=None) -> list[tuple[str, str]]:
    """Where ``package://NAME/`` is looked for, in order, as (source, folder) pairs:
    ``package_dirs``, the entries of ``$ROS_PACKAGE_PATH``, the folders above the URDF."""
    if isinstance(package_dirs, (str, os.PathLike)):
        package_dirs = [package_dirs]
    roots = [("package_dirs", os.path.abspath(str(d))) for d in (package_dirs or ())]
    env = os.environ.get("ROS_PACKAGE_PATH", "")
    roots += [("ROS_PACKAGE_PATH", os.path.abspath(d)) for d in env.split(os.pathsep) if d]
    folder = os.path.abspath(urdf_dir)
    while True:
        roots.append(("above the URDF", folder))
        parent = os.path.dirname(folder)
        if parent == folder:
            break
        folder = parent
    return roots


def find_package(name: str, urdf_dir: str, package_dirs=None) -> str | None:
    """Folder of ROS package ``name`` for a URDF in ``urdf_dir``, or None.

    Searched in order: ``package_dirs`` (each a package folder, or a folder holding it,
    directly or one level down), ``$ROS_PACKAGE_PATH`` (the same way), then each folder
    above the URDF (the folder itself when named ``name`` or whose ``package.xml`` names
    it, or its child ``name``). ``example-robot-data`` falls back to the installed copy.
    """
    for source, root in package_search_path(urdf_dir, package_dirs):
        if source == "above the URDF":
            if _is_package(root, name):
                return root
            if _is_package(os.path.join(root, name), name):
                return os.path.join(root, name)
        else:
            hit = _in_root(root, name)
            if hit is not None:
                return hit
    if name == "example-robot-data":
        return os.path.dirname(robots_root())
    return None


def resolve_package_paths(urdf_text: str, urdf_dir: str, package_dirs=None) -> str:
    """Rewrite ``package://NAME/...``, ``file://`` and relative mesh paths to absolute
    file paths (see :func:`find_package`).

    Raises:
      FileNotFoundError: a ``package://`` URI whose package is not found (the message
        names the URI and the folders searched), or a resolved file that does not exist.
    """
    cache: dict = {}

    def _abs(match: re.Match) -> str:
        uri = match.group(2)
        if uri.startswith("package://"):
            name, _, rest = uri[len("package://"):].partition("/")
            if name not in cache:
                cache[name] = find_package(name, urdf_dir, package_dirs)
            if cache[name] is None:
                searched = [f"{s}: {r}" for s, r in package_search_path(urdf_dir, package_dirs)]
                raise FileNotFoundError(
                    f"cannot resolve {uri!r}: no ROS package {name!r} found; pass "
                    f"package_dirs=[folder holding {name}/] or set ROS_PACKAGE_PATH "
                    f"(searched {searched})")
            path = os.path.join(cache[name], rest)
        elif uri.startswith("file://"):
            path = uri[len("file://"):]
        else:
            path = uri if os.path.isabs(uri) else os.path.join(urdf_dir, uri)
        path = os.path.normpath(path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"mesh {uri!r} of the URDF resolves to {path!r}, "
                                    f"which does not exist")
        return f'{match.group(1)}"{path}"'

    return re.sub(r'(filename=)"([^"]+)"', _abs, urdf_text)


def clean_urdf(urdf_text: str, urdf_dir: str, package_dirs=None) -> str:
    """URDF text that MuJoCo's compiler and pytorch-kinematics both accept.

    Removes ``<transmission>`` and ``<gazebo>`` elements and resolves mesh paths
    (:func:`resolve_package_paths`).
    """
    text = re.sub(r"<transmission.*?</transmission>", "", urdf_text, flags=re.S)
    text = re.sub(r"<gazebo.*?</gazebo>", "", text, flags=re.S)
    return resolve_package_paths(text, urdf_dir, package_dirs)


@functools.lru_cache(maxsize=1024)
def _digest(path: str, mtime: float, size: int) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


def _file_digest(path: str) -> str:
    st = os.stat(path)
    return _digest(path, st.st_mtime, st.st_size)


def path_free(urdf_text: str) -> str:
    """``urdf_text`` with each file it names (absolute ``filename="..."``) replaced by the
    digest of the file's bytes: the same robot installed elsewhere gives the same text
    (the sphere cache's key)."""
    def digest(m):
        path = m.group(2)
        return (f'{m.group(1)}"sha256:{_file_digest(path)}"' if os.path.isfile(path)
                else m.group(0))
    return re.sub(r'(filename=)"([^"]+)"', digest, urdf_text)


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


def read_urdf(path: str, package_dirs=None) -> str:
    """Read a URDF file and return cleaned text (see :func:`clean_urdf`)."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"URDF file not found: {path!r}")
    with open(path, encoding="utf-8") as f:
        return clean_urdf(f.read(), os.path.dirname(os.path.abspath(path)), package_dirs)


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


def joint_velocity_limits(urdf_text: str) -> dict:
    """joint name -> URDF velocity limit (``<limit velocity=...>``) [rad/s or m/s]; joints
    without one (fixed, or no ``velocity`` attribute) are absent."""
    out = {}
    for m in re.finditer(r"<joint\b([^>]*)>(.*?)</joint>", urdf_text, flags=re.S):
        name = re.search(r'name="([^"]+)"', m.group(1))
        lim = re.search(r"<limit\b[^>]*\bvelocity=\"([^\"]+)\"", m.group(2))
        if name and lim:
            try:
                v = float(lim.group(1))
            except ValueError:
                continue
            if v > 0:
                out[name.group(1)] = v
    return out
