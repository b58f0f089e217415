"""Self-contained playback page of a joint motion in a scene (meshcat ``static_html``).

Reuses the robot drawing of :mod:`chompjax.viz` (URDF visuals, decimated meshes, animation
tracks, the 127.0.0.1-only meshcat server): the robot's links are posed by MuJoCo at every
frame, the scene's boxes, cylinders and spheres are drawn as they are (half-spaces as a
large thin slab), playing at real time (the trajectory's dt).
"""

from __future__ import annotations

import os

import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import robots as rb
from chompjax import viz
from chompjax.report import atomic_write

SCENE_COLOR = 0x8899AA
MAX_FRAMES = 400


def link_poses(robot, arm: str, traj: np.ndarray, links) -> dict:
    """link -> (F, 4, 4) world poses along ``traj`` (F, m), by MuJoCo's kinematics."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(robot.mjcf_urdf)
    data = mujoco.MjData(model)
    for jn, v in robot.fixed_joints.items():
        data.qpos[model.jnt_qposadr[model.joint(jn).id]] = v
    adr = [model.jnt_qposadr[model.joint(j).id] for j in robot.joint_names(arm)]
    bids = {ln: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ln) for ln in links}
    bids = {ln: b for ln, b in bids.items() if b >= 0}
    out = {ln: np.zeros((len(traj), 4, 4)) for ln in bids}
    for k, q in enumerate(traj):
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        for ln, b in bids.items():
            out[ln][k] = viz._tf(data.xmat[b].reshape(3, 3), data.xpos[b])
    return out


def _draw_robot(vis, visuals) -> None:
    import meshcat.geometry as g

    for n, v in enumerate(visuals):
        mat = g.MeshPhongMaterial(color=viz._rgb_hex(v["rgba"]), opacity=float(v["rgba"][3]),
                                  transparent=bool(v["rgba"][3] < 1.0))
        origin = v["origin"]
        if v["kind"] == "mesh":
            if not os.path.isfile(v["filename"]):
                continue
            verts, faces = viz._mesh_arrays(v["filename"], tuple(float(s) for s in v["scale"]),
                                            viz.MAX_MESH_FACES)
            geom = g.TriangularMeshGeometry(verts, faces)
        elif v["kind"] == "box":
            geom = g.Box([float(s) for s in v["size"]])
        elif v["kind"] == "cylinder":
            geom = g.Cylinder(v["length"], v["radius"])
            origin = origin @ viz._tf(viz._RX90)
        else:
            geom = g.Sphere(v["radius"])
        vis[f"robot/{v['link']}/v{n}"].set_object(geom, mat)
        vis[f"robot/{v['link']}/v{n}"].set_transform(origin)


def _draw_scene(vis, scene: sdf.Scene) -> None:
    import meshcat.geometry as g

    mat = g.MeshLambertMaterial(color=SCENE_COLOR, opacity=0.85, transparent=True)
    a = {f: np.asarray(getattr(scene, f)) for f in sdf._SCENE_FIELDS}
    for i, (c, r, h) in enumerate(zip(a["box_centres"], a["box_rotations"],
                                      a["box_half_extents"])):
        vis[f"scene/box{i}"].set_object(g.Box([float(v) for v in 2 * h]), mat)
        vis[f"scene/box{i}"].set_transform(viz._tf(r, c))
    for i, (c, ax, r, h) in enumerate(zip(a["cylinder_centres"], a["cylinder_axes"],
                                          a["cylinder_radii"], a["cylinder_heights"])):
        y = ax / np.linalg.norm(ax)  # meshcat cylinders run along y
        ref = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(y, ref)
        x /= np.linalg.norm(x)
        vis[f"scene/cyl{i}"].set_object(g.Cylinder(float(h), float(r)), mat)
        vis[f"scene/cyl{i}"].set_transform(viz._tf(np.stack([x, y, np.cross(x, y)], 1), c))
    for i, (c, r) in enumerate(zip(a["sphere_centres"], a["sphere_radii"])):
        vis[f"scene/sphere{i}"].set_object(g.Sphere(float(r)), mat)
        vis[f"scene/sphere{i}"].set_transform(viz._tf(None, c))
    for i, (p, n) in enumerate(zip(a["halfspace_points"], a["halfspace_normals"])):
        z = n / np.linalg.norm(n)
        ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(ref, z)
        x /= np.linalg.norm(x)
        rot = np.stack([x, np.cross(z, x), z], 1)
        vis[f"scene/plane{i}"].set_object(g.Box([2.0, 2.0, 0.002]), g.MeshLambertMaterial(
            color=0xDDDDDD))
        vis[f"scene/plane{i}"].set_transform(viz._tf(rot, p - 0.001 * z))


def motion_html(robot, arm: str, scene: sdf.Scene, traj: np.ndarray, dt: float,
                title: str = "chompjax motion") -> str:
    """The playback page (HTML text) of trajectory ``traj`` (T, m) [rad], one row every
    ``dt`` [s], of ``robot``'s arm in ``scene``."""
    traj = np.asarray(traj, dtype=np.float64)
    every = max(1, int(np.ceil(len(traj) / MAX_FRAMES)))
    idx = np.arange(0, len(traj), every)
    if idx[-1] != len(traj) - 1:
        idx = np.append(idx, len(traj) - 1)
    with open(robot.urdf_path, encoding="utf-8") as f:
        text = rb.clean_urdf(f.read(), os.path.dirname(os.path.abspath(robot.urdf_path)),
                             robot.package_dirs or None)
    visuals = viz.urdf_visuals(text)
    poses = link_poses(robot, arm, traj[idx], sorted({v["link"] for v in visuals}))
    visuals = [v for v in visuals if v["link"] in poses]
    fps = 1.0 / (dt * every)
    tracks = viz._Tracks(np.arange(len(idx)))
    with viz.LocalServer() as srv:
        vis = srv.visualizer()
        try:
            vis.delete()
            vis["/Grid"].set_property("visible", False)
            vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
            vis["/Background"].set_property("bottom_color", [0.78, 0.80, 0.84])
            _draw_robot(vis, visuals)
            _draw_scene(vis, scene)
            for ln, mats in poses.items():
                vis[f"robot/{ln}"].set_transform(mats[0])
                if np.max(np.abs(mats - mats[:1])) > 1e-9:
                    tracks.pose(f"robot/{ln}", mats)
            viz._send_animation(vis, tracks.animation(vis, fps), True)
            html = vis.static_html()
        finally:
            viz._close_vis(vis)
    return html.replace("<title>MeshCat</title>", f"<title>{title}</title>", 1)


def export_motion_html(robot, arm: str, scene: sdf.Scene, traj, dt: float, path: str,
                       title: str = "chompjax motion") -> str:
    """Write :func:`motion_html` to ``path`` atomically; returns the path."""
    atomic_write(path, motion_html(robot, arm, scene, traj, dt, title).encode("utf-8"))
    return path
