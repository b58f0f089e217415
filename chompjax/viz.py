"""Meshcat playback of a plan folder: a live viewer and a self-contained HTML page.

``chompjax view DIR`` (:func:`main_view`) plays a plan written by ``chompjax plan``: the robot
with its example-robot-data visual meshes (posed by MuJoCo at every sample), the cylinder, the
ring drawn from the model's own shape (:func:`chompjax.ring_energy.ring_shape`: both springs
with their tangent/arc/contact segments, coloured by strain ``x_d / L0``: green slack, yellow,
red stretched), the grasp-point traces and the step number (a seven-segment display in the
scene, plus a text overlay in the HTML page). Playback runs at real time (the trajectory's dt)
with meshcat's animation controls (play / pause / reset / time scrubber).

:func:`export_html` writes the scene and its animation as one page (meshcat's ``static_html``)
that opens in a browser without a server. The live viewer runs meshcat's ZMQ/web bridge in
this process, bound to 127.0.0.1 only (the stock server listens on all interfaces for its web
port), and closes its sockets on exit, Ctrl-C or SIGTERM.

Run ``python -m chompjax.viz DIR [--html FILE] [--port N]`` (same as ``chompjax view``).

The same robot drawing serves :func:`chompjax.plan_motion`: :func:`export_motion_html` writes
the playback page of a joint motion of one arm among a scene's boxes, cylinders, spheres and
half-spaces (``chompjax motion`` writes it as ``playback.html``).
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import math
import os
import signal
import sys
import threading
import xml.etree.ElementTree as ET

import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import robots as rb
from chompjax.report import atomic_write, load_plan_scenario

RING_RADIUS_DRAW = 0.003  # [m] drawn tube radius of the ring
CYLINDER_COLOR = 0x00A0A0  # teal: no robot part or background has it
TRACE_COLORS = {"left": 0xD81B90, "right": 0xFF8C00}
DISPLAY_COLOR = 0xFFB000
STRAIN_RED = 0.10  # strain x_d / L0 drawn fully red
MAX_MESH_FACES = 8000  # meshes above this are decimated (vertex clustering)
MAX_FRAMES = 600  # the sampling stride grows so that an animation has at most this many frames
MOTION_MAX_FRAMES = 400  # the same for a joint motion's page
SCENE_COLOR = 0x8899AA  # boxes, cylinders and spheres of a motion's scene
OFF_SCALE = 1e-3  # scale of a display segment that is off

# seven-segment display: segment -> (centre x, centre y, horizontal) in a 1 x 2 digit cell
_SEGMENTS = {"a": (0.5, 2.0, True), "b": (1.0, 1.5, False), "c": (1.0, 0.5, False),
             "d": (0.5, 0.0, True), "e": (0.0, 0.5, False), "f": (0.0, 1.5, False),
             "g": (0.5, 1.0, True)}
_DIGITS = ["abcdef", "bc", "abdeg", "abcdg", "bcfg", "acdfg", "acdefg", "abc", "abcdefg",
           "abcdfg"]


# --------------------------------------------------------------------------------------------
# Scene data
# --------------------------------------------------------------------------------------------


def _rgb_hex(rgb) -> int:
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgb[:3])
    return (r << 16) | (g << 8) | b


def strain_rgb(strain: float) -> tuple:
    """Colour of a ring strain ``x_d / L0``: green when slack, yellow, red at STRAIN_RED."""
    s = float(np.clip(strain / STRAIN_RED, 0.0, 1.0)) if strain > 0 else 0.0
    green, yellow, red = np.array([0.1, 0.8, 0.2]), np.array([1.0, 0.85, 0.0]), np.array(
        [0.9, 0.05, 0.05])
    c = green + (yellow - green) * (2 * s) if s < 0.5 else yellow + (red - yellow) * (2 * s - 1)
    return tuple(float(v) for v in c)


def _rpy(rpy) -> np.ndarray:
    r, p, y = rpy
    cx, sx, cy, sy, cz, sz = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _tf(rot=None, pos=None, scale=None) -> np.ndarray:
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    if scale is not None:
        t[:3, :3] = t[:3, :3] * np.asarray(scale)[None, :]
    if pos is not None:
        t[:3, 3] = pos
    return t


_RX90 = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # maps meshcat's +y onto +z


def _floats(text: str | None, n: int, default: float) -> np.ndarray:
    if not text:
        return np.full(n, default)
    vals = [float(v) for v in text.split()]
    return np.array(vals if len(vals) == n else vals[:1] * n)


def urdf_visuals(urdf_text: str) -> list[dict]:
    """Visual elements of a cleaned URDF (mesh paths absolute, see
    :func:`chompjax.robots.clean_urdf`): dicts with ``link``, ``origin`` (4x4), ``rgba`` and
    ``kind`` ('mesh' with ``filename`` and ``scale``, 'box' ``size``, 'cylinder' ``radius``,
    ``length``, 'sphere' ``radius``)."""
    root = ET.fromstring(urdf_text)
    named = {}
    for m in root.findall("material"):
        c = m.find("color")
        if c is not None and m.get("name"):
            named[m.get("name")] = _floats(c.get("rgba"), 4, 1.0)
    out = []
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            geo = vis.find("geometry")
            if geo is None or len(geo) == 0:
                continue
            o = vis.find("origin")
            origin = _tf(_rpy(_floats(o.get("rpy") if o is not None else None, 3, 0.0)),
                         _floats(o.get("xyz") if o is not None else None, 3, 0.0))
            rgba = np.array([0.75, 0.75, 0.78, 1.0])
            mat = vis.find("material")
            if mat is not None:
                c = mat.find("color")
                if c is not None:
                    rgba = _floats(c.get("rgba"), 4, 1.0)
                elif mat.get("name") in named:
                    rgba = named[mat.get("name")]
            g = geo[0]
            item = {"link": link.get("name"), "origin": origin, "rgba": rgba, "kind": g.tag}
            if g.tag == "mesh":
                item["filename"] = g.get("filename")
                item["scale"] = _floats(g.get("scale"), 3, 1.0)
            elif g.tag == "box":
                item["size"] = _floats(g.get("size"), 3, 0.0)
            elif g.tag in ("cylinder", "sphere"):
                item["radius"] = float(g.get("radius", 0.0))
                item["length"] = float(g.get("length", 0.0))
            else:
                continue
            out.append(item)
    return out


def _cluster(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple:
    _, inv = np.unique(np.floor(vertices / cell).astype(np.int64), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    f = inv[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
    return inv, f[np.sort(first)]


def decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple:
    """Vertex-clustering decimation to at most about ``max_faces`` faces (no extra
    dependency): vertices in one grid cell merge into their mean."""
    if len(faces) <= max_faces:
        return vertices, faces
    cell = (float(np.max(np.ptp(vertices, axis=0))) or 1.0) / 400.0
    inv, f = _cluster(vertices, faces, cell)
    while len(f) > max_faces:
        cell *= 1.25
        inv, f = _cluster(vertices, faces, cell)
    n = int(inv.max()) + 1
    sums = np.zeros((n, 3))
    np.add.at(sums, inv, vertices)
    counts = np.bincount(inv, minlength=n)[:, None]
    return sums / np.maximum(counts, 1), f


@functools.lru_cache(maxsize=256)
def _mesh_arrays(path: str, scale: tuple, max_faces: int) -> tuple:
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=True)
    v = np.asarray(mesh.vertices, dtype=np.float64) * np.asarray(scale)
    f = np.asarray(mesh.faces, dtype=np.int64)
    v, f = decimate(v, f, max_faces)
    return v.astype(np.float32), f.astype(np.uint32)


def _link_poses(robot, joint_names, q: np.ndarray, links) -> dict:
    """link -> (F, 4, 4) world poses at the joint values ``q`` (F, m) [rad] of
    ``joint_names``, by MuJoCo's kinematics; the robot's fixed joints at their values, links
    MuJoCo does not know left out."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(robot.mjcf_urdf)
    data = mujoco.MjData(model)
    jid = {jn: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jn)
           for jn in (*joint_names, *robot.fixed_joints)}
    missing = [jn for jn in joint_names if jid[jn] < 0]
    if missing:
        raise ValueError(f"joints {missing} are not in robot {robot.name!r}")
    for jn, val in robot.fixed_joints.items():
        if jid[jn] >= 0:
            data.qpos[model.jnt_qposadr[jid[jn]]] = val
    adr = [int(model.jnt_qposadr[jid[jn]]) for jn in joint_names]
    bids = {ln: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ln) for ln in links}
    bids = {ln: b for ln, b in bids.items() if b >= 0}
    out = {ln: np.zeros((len(q), 4, 4)) for ln in bids}
    for k, qk in enumerate(np.asarray(q, dtype=np.float64)):
        data.qpos[adr] = qk
        mujoco.mj_kinematics(model, data)
        for ln, b in bids.items():
            out[ln][k] = _tf(data.xmat[b].reshape(3, 3), data.xpos[b])
    return out


def link_poses(robot, arm: str, traj: np.ndarray, links) -> dict:
    """link -> (F, 4, 4) world poses [m] along ``traj`` (F, m) [rad] of ``robot``'s ``arm``,
    by MuJoCo's kinematics."""
    return _link_poses(robot, robot.joint_names(arm), traj, links)


def _visual_geometry(v: dict):
    """The meshcat geometry and its origin in the link (4x4) of URDF visual ``v``; None
    for a missing mesh file and for frame markers (boxes up to 11 mm, spheres up to 5 mm)."""
    import meshcat.geometry as g

    origin = v["origin"]
    if v["kind"] == "mesh":
        if not os.path.isfile(v["filename"]):
            return None
        verts, faces = _mesh_arrays(v["filename"], tuple(float(s) for s in v["scale"]),
                                    MAX_MESH_FACES)
        return g.TriangularMeshGeometry(verts, faces), origin
    if v["kind"] == "box":
        small = np.max(v["size"]) <= 0.011  # markers (1 cm boxes of PR2's frames)
        return None if small else (g.Box([float(s) for s in v["size"]]), origin)
    if v["kind"] == "cylinder":
        return g.Cylinder(v["length"], v["radius"]), origin @ _tf(_RX90)
    return None if v["radius"] <= 0.005 else (g.Sphere(v["radius"]), origin)


def draw_robot(vis, visuals, poses: dict, tracks, frame: int = 0) -> None:
    """Draw the robot's ``visuals`` under ``robot/LINK``, each link at its pose ``frame`` of
    ``poses`` (link -> (F, 4, 4) world poses), with an animation track per moving link."""
    import meshcat.geometry as g

    for n, v in enumerate(visuals):
        item = _visual_geometry(v)
        if item is None:
            continue
        path = f"robot/{v['link']}/v{n}"
        vis[path].set_object(item[0], g.MeshPhongMaterial(
            color=_rgb_hex(v["rgba"]), opacity=float(v["rgba"][3]),
            transparent=bool(v["rgba"][3] < 1.0)))
        vis[path].set_transform(item[1])
    for ln, mats in poses.items():
        vis[f"robot/{ln}"].set_transform(mats[frame])
        if np.max(np.abs(mats - mats[:1])) > 1e-9:
            tracks.pose(f"robot/{ln}", mats)


def _background(vis) -> None:
    """No grid; a white-to-grey background."""
    vis["/Grid"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])


class PlaybackData:
    """Everything :func:`build_scene` draws, computed from a plan folder.

    Attributes: ``arrays``/``report`` (from :func:`chompjax.report.load_plan`), ``idx`` (the
    sample index of each animation frame), ``fps`` (frames per second for real time),
    ``visuals`` (URDF visual elements), ``link_poses`` (link -> (F, 4, 4) world poses),
    ``ring_in``/``ring_out`` (F, N, 3) world polylines, ``contacts`` (F, 4, 3) world contact
    points and ``contact_on`` (F, 4), ``strain`` (F,).
    """

    def __init__(self, folder: str, every: int = 5):
        from chompjax import ring_energy as re
        from chompjax.kinematics import load_robot

        arr, rep, sc = load_plan_scenario(folder, (
            "x_d", "gl_out", "gr_in", "cylinder_frame", "cylinder_top_centre",
            "cylinder_radius", "cylinder_height", "step"))
        self.folder, self.arrays, self.report, self.scenario = folder, arr, rep, sc
        robot_name = rep.get("robot", sc.robot)
        kw = {}
        if str(robot_name).lower() == "pr2" and getattr(sc, "torso_height", None) is not None:
            kw["torso_height"] = sc.torso_height
        robot = load_robot(robot_name, holder=getattr(sc, "holder", None), **kw)
        self.robot = robot
        T = len(arr["t"])
        dt = float(arr["dt"]) if "dt" in arr else float(np.median(np.diff(arr["t"])))
        every = max(int(every), int(math.ceil(T / MAX_FRAMES)), 1)
        idx = np.arange(0, T, every)
        if idx[-1] != T - 1:
            idx = np.append(idx, T - 1)
        self.idx, self.every, self.dt = idx, every, dt
        self.fps = 1.0 / (dt * every)
        self.frame_times = (arr["t"][idx] - arr["t"][0]) * self.fps  # animation frame numbers

        # robot visuals and link poses (MuJoCo forward kinematics)
        visuals = urdf_visuals(robot.urdf_text)   # cleaned, holder links included
        names = [str(n) for n in arr["joint_names"]]
        self.link_poses = _link_poses(robot, names, np.asarray(arr["q"])[idx],
                                      sorted({v["link"] for v in visuals}))
        self.visuals = [v for v in visuals if v["link"] in self.link_poses]

        # ring shape from the model, in world coordinates
        ring = sc.ring
        R, h = float(arr["cylinder_radius"]), float(arr["cylinder_height"])
        n = len(arr["t"])
        state = re.RingState(  # the state each sample was planned with (report.py)
            in_caught=np.asarray(arr.get("ring_in_caught", np.zeros(n, bool)), bool)[idx],
            out_front=np.asarray(arr.get("ring_out_front", np.zeros(n, bool)), bool)[idx])
        shape = re.ring_shape(*(np.asarray(arr[k])[idx] for k in ("gl_in", "gl_out", "gr_in",
                                                                   "gr_out")), ring, R, h,
                              state=state)
        frame, top = np.asarray(arr["cylinder_frame"]), np.asarray(arr["cylinder_top_centre"])

        def world(p):
            return np.asarray(p) @ frame.T + top

        self.ring_in = world(shape.in_points)
        self.ring_out = world(shape.out_points)
        ends = np.stack([np.asarray(arr["gl_in"])[idx], np.asarray(arr["gr_in"])[idx],
                         np.asarray(arr["gl_out"])[idx], np.asarray(arr["gr_out"])[idx]], 1)
        cont = np.concatenate([np.asarray(shape.in_contact_points),
                               np.asarray(shape.out_contact_points)], 1)
        near_end = np.min(np.linalg.norm(cont[:, :, None] - ends[:, None], axis=-1), -1) < 1e-6
        flags = np.stack([np.asarray(shape.in_wrapped)] * 2
                         + [np.asarray(shape.out_mode) != 0] * 2, 1)
        self.contacts = world(cont)
        self.contact_on = flags & ~near_end
        L0 = float(re.rest_length(ring))
        self.strain = np.asarray(arr["x_d"])[idx] / L0
        self.steps = np.asarray(arr["step"])[idx].astype(int)


# --------------------------------------------------------------------------------------------
# Scene building
# --------------------------------------------------------------------------------------------


def _quat_xyzw(rot: np.ndarray) -> list:
    from meshcat import transformations as tf

    m = np.eye(4)
    m[:3, :3] = rot
    w, x, y, z = tf.quaternion_from_matrix(m)
    return [float(x), float(y), float(z), float(w)]


def _segment_pose(a: np.ndarray, b: np.ndarray) -> tuple:
    """Position, rotation and y-scale of a unit meshcat cylinder (along +y) from a to b."""
    d = b - a
    L = float(np.linalg.norm(d))
    y = d / L if L > 1e-9 else np.array([0.0, 0.0, 1.0])
    ref = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, ref)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return 0.5 * (a + b), np.stack([x, y, z], 1), max(L, 1e-6)


class _Tracks:
    """Collects animation tracks: path -> {property: (jstype, frames, values)}."""

    def __init__(self, frames):
        self.frames = [float(f) for f in frames]
        self.tracks: dict = {}

    def add(self, path: str, prop: str, jstype: str, values: list, sparse: bool = False):
        frames = self.frames
        if sparse:  # keep only changes (for booleans / slowly varying values)
            keep = [0] + [k for k in range(1, len(values)) if values[k] != values[k - 1]]
            if keep[-1] != len(values) - 1:
                keep.append(len(values) - 1)
            frames, values = [frames[k] for k in keep], [values[k] for k in keep]
        self.tracks.setdefault(path, {})[prop] = (jstype, frames, values)

    def steps(self, path: str, prop: str, jstype: str, values: list):
        """A piecewise-constant track: at each change a key just before the change frame
        (the old value) and one at it (the new value), so that linear interpolation holds
        each value exactly over its frames (three.js boolean tracks, tried in Chromium, do
        not follow their keys reliably)."""
        eps = 1e-3  # [frames]
        frames, vals = [self.frames[0]], [values[0]]
        for k in range(1, len(values)):
            if values[k] != values[k - 1]:
                frames += [self.frames[k] - eps, self.frames[k]]
                vals += [values[k - 1], values[k]]
        if frames[-1] != self.frames[-1]:
            frames.append(self.frames[-1])
            vals.append(values[-1])
        self.tracks.setdefault(path, {})[prop] = (jstype, frames, vals)

    def pose(self, path: str, mats: np.ndarray, scale: np.ndarray | None = None):
        self.add(path, "position", "vector3", [[float(v) for v in m[:3, 3]] for m in mats])
        self.add(path, "quaternion", "quaternion", [_quat_xyzw(m[:3, :3]) for m in mats])
        if scale is not None:
            self.add(path, "scale", "vector3", [[float(v) for v in s] for s in scale])

    def animation(self, vis, fps: float):
        from meshcat.animation import Animation, AnimationClip, AnimationTrack

        anim = Animation(default_framerate=fps)
        for path, props in self.tracks.items():
            clip = AnimationClip(fps=fps)
            for prop, (jstype, frames, values) in props.items():
                clip.tracks[prop] = AnimationTrack(prop, jstype, list(frames), list(values))
            anim.clips[vis[path].path] = clip
        return anim


def _send_animation(vis, anim, play: bool) -> None:
    """``vis.set_animation`` with single-precision floats (halves the page size)."""
    import umsgpack
    from meshcat.commands import SetAnimation

    data = SetAnimation(anim, play=play, repetitions=1).lower()
    win = vis.window
    win.zmq_socket.send_multipart([b"set_animation", b"", umsgpack.packb(
        data, force_float_precision="single")])
    win.zmq_socket.recv()


#: meshcat's default camera: vertical field of view [deg]
CAMERA_FOV_DEG = 75.0
#: direction (world) from the framed region to the camera: in front (+x, the side the
#: robot is not on), a little to the left, above
CAMERA_DIRECTION = np.array([0.85, 0.25, 0.45])


def framed_region(pd: PlaybackData) -> tuple:
    """Centre (3,) and radius [m] of the sphere round the cylinder's top (down to the
    lowest ring point) and the ring at every frame (world): what the camera frames."""
    arr = pd.arrays
    cf = np.asarray(arr["cylinder_frame"], dtype=float)
    top = np.asarray(arr["cylinder_top_centre"], dtype=float)
    R = float(arr["cylinder_radius"])
    ring = np.concatenate([pd.ring_in.reshape(-1, 3), pd.ring_out.reshape(-1, 3)])
    depth = max(float(np.max(-(ring - top) @ cf[:, 2])), 0.02)
    th = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
    rim = top + R * (np.cos(th)[:, None] * cf[:, 0] + np.sin(th)[:, None] * cf[:, 1])
    pts = np.concatenate([ring, rim, rim - depth * cf[:, 2]])
    lo, hi = pts.min(0), pts.max(0)
    centre = 0.5 * (lo + hi)
    return centre, float(np.max(np.linalg.norm(pts - centre, axis=1)))


def _camera(pd: PlaybackData) -> tuple:
    """Pivot and camera offset (world): looking from the front-left, above, at the cylinder
    and the ring, close enough that their bounding sphere just fills the view's height."""
    pivot, radius = framed_region(pd)
    dist = 1.15 * radius / math.sin(math.radians(0.5 * CAMERA_FOV_DEG))
    return pivot, dist * CAMERA_DIRECTION / np.linalg.norm(CAMERA_DIRECTION)


def step_display_layout(pd: PlaybackData) -> tuple:
    """Where the seven-segment step display stands (world): origin (3,), rotation (3, 3)
    (columns: right, away from the camera, up) and segment length ``unit`` [m]; in the
    lower left of the framed view, below the grippers and beside the cylinder."""
    pivot, off = _camera(pd)
    _, radius = framed_region(pd)
    fwd = -off / np.linalg.norm(off)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    normal = np.cross([0.0, 0.0, 1.0], right)  # right-handed: [right, normal, up] is a rotation
    rot = np.stack([right, normal, [0.0, 0.0, 1.0]], 1)
    unit = 0.16 * radius
    origin = pivot - right * (1.05 * radius) - np.array([0.0, 0.0, 0.75 * radius])
    return origin, rot, unit


def segment_centre(origin, rot, unit, digit: int, seg: str) -> np.ndarray:
    """World centre of segment ``seg`` of display digit ``digit`` (0 tens, 1 units)."""
    sx, sy, _ = _SEGMENTS[seg]
    return origin + rot[:, 0] * (digit * 1.6 * unit + sx * unit) + rot[:, 2] * (sy * unit)


def build_scene(vis, pd: PlaybackData, frame: int = 0, play: bool = True) -> None:
    """Draw a plan into a meshcat visualizer: static poses at animation ``frame``, then the
    animation over all frames (started when ``play``)."""
    F = len(pd.idx)
    frame = int(np.clip(frame if frame >= 0 else F + frame, 0, F - 1))
    tracks = _Tracks(pd.frame_times)
    vis.delete()
    _background(vis)
    vis["/Axes"].set_property("visible", False)
    draw_robot(vis, pd.visuals, pd.link_poses, tracks, frame)
    _draw_cylinder(vis, pd.arrays)
    _draw_ring(vis, pd, tracks, frame)
    _draw_traces(vis, pd.arrays)
    _draw_step_display(vis, pd, tracks, frame)
    # meshcat's orbit controls look at the world origin: move the scene, not the camera
    pivot, off = _camera(pd)
    vis.set_transform(_tf(None, -pivot))
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(off[0]), float(off[2]), float(-off[1])])
    _send_animation(vis, tracks.animation(vis, pd.fps), play)


def _draw_cylinder(vis, arr) -> None:
    """The cylinder [m], from the plan's cylinder frame, top centre, radius and height."""
    import meshcat.geometry as g

    cf, top = np.asarray(arr["cylinder_frame"]), np.asarray(arr["cylinder_top_centre"])
    R, H = float(arr["cylinder_radius"]), float(arr["cylinder_height"])
    vis["cylinder"].set_object(g.Cylinder(H, R), g.MeshPhongMaterial(color=CYLINDER_COLOR))
    vis["cylinder"].set_transform(_tf(cf @ _RX90, top - 0.5 * H * cf[:, 2]))


def _draw_ring(vis, pd: PlaybackData, tracks, frame: int) -> None:
    """The ring: a unit tube per polyline segment of s_in and s_out, coloured by the
    strain, and its (up to four) contact points, each animated over the frames."""
    import meshcat.geometry as g

    F = len(pd.idx)
    for name, poly in (("in", pd.ring_in), ("out", pd.ring_out)):
        for s in range(poly.shape[1] - 1):
            path = f"ring/{name}/s{s:02d}"
            cyl = g.Cylinder(1.0, RING_RADIUS_DRAW)
            cyl.radialSegments = 8
            vis[path].set_object(cyl, g.MeshBasicMaterial(color=_rgb_hex(strain_rgb(
                pd.strain[frame]))))  # unlit: the strain colour shows as it is
            poses = [_segment_pose(poly[k, s], poly[k, s + 1]) for k in range(F)]
            mats = np.array([_tf(r, p) for p, r, _ in poses])
            scale = np.array([[1.0, L, 1.0] for _, _, L in poses])
            vis[path].set_transform(_tf(mats[frame][:3, :3], mats[frame][:3, 3], scale[frame]))
            tracks.pose(path, mats, scale)
            tracks.add(path + "/<object>", "material.color", "color",
                       [list(strain_rgb(x)) for x in pd.strain])
    for c in range(4):
        path = f"ring/contact{c}"
        vis[path].set_object(g.Sphere(1.6 * RING_RADIUS_DRAW),
                             g.MeshLambertMaterial(color=0x202020))
        pos = pd.contacts[:, c]
        on = pd.contact_on[:, c]
        mats = np.array([_tf(None, p) for p in pos])
        scale = np.where(on[:, None], 1.0, 1e-3) * np.ones((F, 3))
        vis[path].set_transform(_tf(None, pos[frame], scale[frame]))
        tracks.pose(path, mats, scale)


def _draw_traces(vis, arr) -> None:
    """The grasp points' traces over the whole plan, one line per arm."""
    import meshcat.geometry as g

    for arm, col in TRACE_COLORS.items():
        key = f"grasp_{arm}"
        if key in arr:
            pts = np.asarray(arr[key], dtype=np.float32).T
            vis[f"traces/{arm}"].set_object(g.Line(g.PointsGeometry(pts),
                                                   g.LineBasicMaterial(color=col)))


def _draw_step_display(vis, pd: PlaybackData, tracks, frame: int) -> None:
    """The step number: a two-digit seven-segment display above the cylinder
    (:func:`step_display_layout`), its segments switched per frame."""
    import meshcat.geometry as g

    origin, rot, unit = step_display_layout(pd)
    thick = 0.25 * unit
    # unlit: the same colour from any side; drawn in the transparent pass without a depth
    # test, so an arm passing in front of it never hides a segment (it did in pr2-paper)
    mat = g.MeshBasicMaterial(color=DISPLAY_COLOR, transparent=True, opacity=1.0,
                              depthTest=False)
    digits = [f"{min(int(s), 99):02d}" for s in pd.steps]
    for d in range(2):
        for seg, (sx, sy, horiz) in _SEGMENTS.items():
            path = f"step_display/d{d}/{seg}"
            size = [unit, thick, thick] if horiz else [thick, thick, unit]
            vis[path].set_object(g.Box(size), mat)
            on = [seg in _DIGITS[int(ds[d])] and not (d == 0 and ds[0] == "0") for ds in digits]
            # a segment that is off is shrunk to a point (scale OFF_SCALE)
            scale = [[1.0] * 3 if v else [OFF_SCALE] * 3 for v in on]
            vis[path].set_transform(_tf(rot, segment_centre(origin, rot, unit, d, seg),
                                        scale[frame]))
            tracks.steps(path, "scale", "vector3", scale)


# --------------------------------------------------------------------------------------------
# Server (127.0.0.1 only), HTML export, live viewer
# --------------------------------------------------------------------------------------------


class LocalServer:
    """meshcat's ZMQ/web bridge running in a thread of this process, bound to 127.0.0.1 only.

    ``web_url``/``zmq_url`` are set once started; :meth:`close` stops the loop and closes the
    listening sockets (also used as a context manager)."""

    def __init__(self, port: int | None = None, host: str = "127.0.0.1"):
        self.host, self.port = host, port
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._bridge = None
        self._servers: list = []
        self._thread = threading.Thread(target=self._run, name="meshcat-bridge", daemon=True)
        self._thread.start()
        self._ready.wait(30)
        if self._error is not None:
            self._thread.join(5)
            raise self._error
        if self._bridge is None:
            raise RuntimeError("the meshcat server did not start within 30 s")

    def _run(self):
        import asyncio

        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            from meshcat.servers.zmqserver import ZMQWebSocketBridge

            servers, host = self._servers, self.host

            class Bridge(ZMQWebSocketBridge):
                def make_app(self):
                    app = super().make_app()
                    listen = app.listen

                    def local_listen(port, **kw):  # the stock listen binds every interface
                        srv = listen(port, address=host, **kw)
                        servers.append(srv)
                        return srv

                    app.listen = local_listen
                    return app

            with contextlib.redirect_stderr(io.StringIO()):  # "Port: N in use" messages
                self._bridge = Bridge(host=host, port=self.port)
        except BaseException as err:  # reported to the caller's thread
            self._error = err if not isinstance(err, OSError) else OSError(
                f"cannot start the meshcat server on {host}:{self.port}: {err}")
            self._ready.set()
            loop.close()
            return
        self.web_url, self.zmq_url = self._bridge.web_url, self._bridge.zmq_url
        self._ready.set()
        try:
            self._bridge.ioloop.start()
        finally:
            for srv in servers:
                srv.stop()
            for ws in list(self._bridge.websocket_pool):
                ws.close()
            self._bridge.zmq_stream.close(linger=0)
            with contextlib.suppress(Exception):
                loop.run_until_complete(asyncio.sleep(0.05))
            loop.close()

    def visualizer(self):
        import meshcat

        with contextlib.redirect_stdout(io.StringIO()):
            return meshcat.Visualizer(zmq_url=self.zmq_url)

    def close(self):
        if self._bridge is not None and self._thread.is_alive():
            self._bridge.ioloop.add_callback(self._bridge.ioloop.stop)
        self._thread.join(10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _close_vis(vis) -> None:
    with contextlib.suppress(Exception):
        vis.window.zmq_socket.close(linger=0)


_OVERLAY = """
<div id="chompjax-overlay" style="position:fixed;left:10px;top:10px;z-index:10;
 font:15px sans-serif;color:#fff;background:rgba(0,0,0,.55);padding:6px 10px;
 border-radius:4px;pointer-events:none"></div>
<script>
(function () {
  var d = __DATA__;
  var el = document.getElementById("chompjax-overlay");
  var SEGS = "abcdefg", DIGITS = __DIGITS__;
  function segment(i, j) {
    return viewer.scene_tree.find(["meshcat", "step_display", "d" + i, SEGS[j]]).object;
  }
  function setDisplay(step) {
    // the step display in the scene shows the header's step: set here, from the same frame
    // index, after the animator has moved the scene (three.js left some segments of the
    // animated display at their first value while playing, tried in Chromium)
    var s = ("0" + Math.min(step, 99)).slice(-2);
    for (var i = 0; i < 2; i++) {
      var on = (i === 0 && s[0] === "0") ? "" : DIGITS[+s[i]];
      for (var j = 0; j < 7; j++) {
        segment(i, j).scale.setScalar(on.indexOf(SEGS[j]) >= 0 ? 1.0 : __OFF__);
      }
    }
  }
  function shownNumber() {  // the number the step display in the scene shows now
    var n = 0, segs = [];
    for (var i = 0; i < 2; i++) {
      var on = "";
      for (var j = 0; j < 7; j++) {
        var obj = segment(i, j);
        if (obj.visible && obj.scale.x > 0.5) on += SEGS[j];
      }
      segs.push(on);
      el.dataset.segments = segs.join(",");
      var v = on === "" ? 0 : DIGITS.indexOf(on);
      if (v < 0) return "?";
      n = 10 * n + v;
    }
    return n;
  }
  function show() {
    var a = viewer.animator, k = d.frame;
    if (a.playing || a.time > 0) {
      var f = a.time * d.fps; k = 0;
      while (k + 1 < d.frames.length && d.frames[k + 1] <= f + 1e-9) k++;
    }
    setDisplay(d.steps[k]);
    el.dataset.frame = k; el.dataset.step = d.steps[k]; el.dataset.digit = shownNumber();
    el.textContent = d.title + " | step " + d.steps[k] + " / " + d.n + " | t = " +
      d.t[k].toFixed(2) + " s | ring strain " + (100 * d.strain[k]).toFixed(1) + " %";
  }
  // updated right after the animator moves the scene, before the same frame is drawn, so
  // the header and the step display in the scene always show the same frame
  var update = viewer.animator.update.bind(viewer.animator);
  viewer.animator.update = function () { update(); show(); };
  show();
})();
</script>
"""


def scene_html(folder: str, *, frame: int = 0, play: bool = True, every: int = 5) -> str:
    """The self-contained playback page of a plan folder (see :func:`export_html`)."""
    pd = PlaybackData(folder, every=every)
    with LocalServer() as srv:
        vis = srv.visualizer()
        try:
            build_scene(vis, pd, frame=frame, play=play)
            html = vis.static_html()
        finally:
            _close_vis(vis)
    F = len(pd.idx)
    info = {"fps": pd.fps, "frames": [float(f) for f in pd.frame_times],
            "steps": [int(s) for s in pd.steps], "n": int(pd.report.get("n_steps", 0)),
            "t": [float(v) for v in np.asarray(pd.arrays["t"])[pd.idx]],
            "strain": [round(float(s), 5) for s in pd.strain],
            "frame": int(np.clip(frame if frame >= 0 else F + frame, 0, F - 1)),
            "title": f"chompjax {pd.report.get('scenario', '')} ({pd.report.get('robot', '')})"}
    overlay = _OVERLAY.replace("__DATA__", json.dumps(info).replace("</", "<\\/")).replace(
        "__DIGITS__", json.dumps(_DIGITS)).replace("__OFF__", repr(OFF_SCALE))
    html = html.replace("<title>MeshCat</title>", "<title>chompjax playback</title>", 1)
    i = html.rfind("</body>")
    return html[:i] + overlay + html[i:]


def export_html(folder: str, html_path: str, *, frame: int = 0, play: bool = True,
                every: int = 5) -> str:
    """Write the plan in ``folder`` as a self-contained meshcat page ``html_path`` (written
    atomically); returns its path.

    Args:
      frame: animation frame shown before playing (negative counts from the end).
      play: start the animation when the page opens (real time, once; replay with the
        Animations / play control).
      every: sample stride of the animation frames (grown for long plans, see MAX_FRAMES).

    Raises:
      FileNotFoundError, ValueError: ``folder`` is missing or not a chompjax plan.
    """
    html = scene_html(folder, frame=frame, play=play, every=every)
    atomic_write(html_path, html.encode("utf-8"))
    return html_path


def main_view(folder: str, html: str | None = None, port: int | None = None, *,
              open_browser: bool = False, every: int = 5) -> str | None:
    """``chompjax view DIR [--html FILE] [--port N]``.

    With ``html``: write the self-contained page and return its path. Otherwise serve the
    playback on http://127.0.0.1:PORT/static/ (``port`` None: the first free one from 7000),
    print the URL and block until Ctrl-C or SIGTERM, then close the server (no process or
    listening port stays behind).
    """
    if html is not None:
        path = export_html(folder, html, every=every)
        print(f"wrote {path}", flush=True)
        return path
    pd = PlaybackData(folder, every=every)
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        # Ctrl-C and SIGTERM stop the server (also where a shell left SIGINT ignored)
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    srv = LocalServer(port=port)
    vis = None
    try:
        vis = srv.visualizer()
        build_scene(vis, pd)
        print(f"chompjax view: playing {folder} at {srv.web_url} (Ctrl-C to stop)", flush=True)
        if open_browser:
            import webbrowser

            webbrowser.open(srv.web_url, new=2)
        while not stop.wait(0.25):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        if vis is not None:
            _close_vis(vis)
        srv.close()
        for sig, handler in old.items():
            signal.signal(sig, handler)
        print("chompjax view: server closed", flush=True)
    return None


# --------------------------------------------------------------------------------------------
# Joint motion in a scene (chompjax.plan_motion, ``chompjax motion``)
# --------------------------------------------------------------------------------------------


def _y_frame(d: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose y column is ``d`` normalised (meshcat cylinders run along y)."""
    y = np.asarray(d, dtype=float) / np.linalg.norm(d)
    ref = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, ref)
    x /= np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], 1)


def draw_scene(vis, scene: sdf.Scene) -> None:
    """Draw ``scene``'s primitives under ``scene/``: boxes, cylinders and spheres as they are
    [m], each half-space as a 2 m x 2 m slab 2 mm thick below its surface."""
    import meshcat.geometry as g

    mat = g.MeshLambertMaterial(color=SCENE_COLOR, opacity=0.85, transparent=True)
    a = {f: np.asarray(getattr(scene, f)) for f in sdf._SCENE_FIELDS}
    for i, (c, r, h) in enumerate(zip(a["box_centres"], a["box_rotations"],
                                      a["box_half_extents"])):
        vis[f"scene/box{i}"].set_object(g.Box([float(v) for v in 2 * h]), mat)
        vis[f"scene/box{i}"].set_transform(_tf(r, c))
    for i, (c, ax, r, h) in enumerate(zip(a["cylinder_centres"], a["cylinder_axes"],
                                          a["cylinder_radii"], a["cylinder_heights"])):
        vis[f"scene/cyl{i}"].set_object(g.Cylinder(float(h), float(r)), mat)
        vis[f"scene/cyl{i}"].set_transform(_tf(_y_frame(ax), c))
    for i, (c, r) in enumerate(zip(a["sphere_centres"], a["sphere_radii"])):
        vis[f"scene/sphere{i}"].set_object(g.Sphere(float(r)), mat)
        vis[f"scene/sphere{i}"].set_transform(_tf(None, c))
    plane = g.MeshLambertMaterial(color=0xDDDDDD)
    for i, (p, n) in enumerate(zip(a["halfspace_points"], a["halfspace_normals"])):
        y = n / np.linalg.norm(n)
        vis[f"scene/plane{i}"].set_object(g.Box([2.0, 0.002, 2.0]), plane)
        vis[f"scene/plane{i}"].set_transform(_tf(_y_frame(y), p - 0.001 * y))


def _motion_frames(T: int) -> tuple:
    """Sample indices of the animation frames of a T-row trajectory (at most about
    MOTION_MAX_FRAMES, the last row always included) and the stride between them [rows]."""
    every = max(1, int(np.ceil(T / MOTION_MAX_FRAMES)))
    idx = np.arange(0, T, every)
    return (idx if idx[-1] == T - 1 else np.append(idx, T - 1)), every


def _robot_visuals(robot) -> list[dict]:
    """URDF visual elements of ``robot`` (its cleaned URDF text, else its URDF file)."""
    text = robot.urdf_text
    if not text:
        with open(robot.urdf_path, encoding="utf-8") as f:
            text = rb.clean_urdf(f.read(), os.path.dirname(os.path.abspath(robot.urdf_path)),
                                 robot.package_dirs or None)
    return urdf_visuals(text)


def motion_html(robot, arm: str, scene: sdf.Scene, traj: np.ndarray, dt: float,
                title: str = "chompjax motion") -> str:
    """The playback page (HTML text) of trajectory ``traj`` (T, m) [rad], one row every
    ``dt`` [s], of ``robot``'s arm in ``scene``, playing at real time."""
    traj = np.asarray(traj, dtype=np.float64)
    idx, every = _motion_frames(len(traj))
    visuals = _robot_visuals(robot)
    poses = link_poses(robot, arm, traj[idx], sorted({v["link"] for v in visuals}))
    visuals = [v for v in visuals if v["link"] in poses]
    fps = 1.0 / (dt * every)  # [frames / s]: real time
    tracks = _Tracks(np.arange(len(idx)))
    with LocalServer() as srv:
        vis = srv.visualizer()
        try:
            vis.delete()
            _background(vis)
            draw_robot(vis, visuals, poses, tracks)
            draw_scene(vis, scene)
            _send_animation(vis, tracks.animation(vis, fps), True)
            html = vis.static_html()
        finally:
            _close_vis(vis)
    return html.replace("<title>MeshCat</title>", f"<title>{title}</title>", 1)


def export_motion_html(robot, arm: str, scene: sdf.Scene, traj, dt: float, path: str,
                       title: str = "chompjax motion") -> str:
    """Write :func:`motion_html` of ``traj`` (T, m) [rad], ``dt`` [s] per row, to ``path``
    atomically; returns the path."""
    atomic_write(path, motion_html(robot, arm, scene, traj, dt, title).encode("utf-8"))
    return path


def _main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m chompjax.viz", description=__doc__.split(
        "\n")[0])
    ap.add_argument("folder")
    ap.add_argument("--html", default=None, help="write a self-contained page instead")
    ap.add_argument("--port", type=int, default=None)
    ap.add_argument("--open", action="store_true", help="open a browser")
    a = ap.parse_args(argv)
    try:
        main_view(a.folder, html=a.html, port=a.port, open_browser=a.open)
    except (FileNotFoundError, ValueError, OSError) as err:
        print(f"chompjax view: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(_main())


__all__ = ["PlaybackData", "LocalServer", "build_scene", "export_html", "main_view",
           "scene_html", "strain_rgb", "urdf_visuals", "decimate", "link_poses", "draw_robot",
           "draw_scene", "motion_html", "export_motion_html"]
