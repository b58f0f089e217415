"""Collision spheres against an independent reference: the robot's collision geometry as
MuJoCo compiles it (world poses from MuJoCo's own kinematics), sampled on its surface with
trimesh, against the spheres placed by chompjax's forward kinematics."""

import dataclasses
import os

import mujoco
import numpy as np
import pytest
import trimesh

from chompjax import robots as rb
from chompjax import spheres as sp
from chompjax.kinematics import load_robot
from chompjax.scenario import load_scenario
from chompjax.task import Planner

PANDA = ("panda_description/urdf/panda.urdf", {"arm": ("panda_link0", "panda_hand_tcp")})
TOL = 2e-3


def _robot(name):
    if name == "panda":
        return load_robot(os.path.join(rb.robots_root(), PANDA[0]), arms=PANDA[1])
    return load_robot(name)


@pytest.fixture(scope="module")
def robots():
    return {n: _robot(n) for n in ("pr2", "baxter", "panda")}


def _geom_mesh(model, g):
    """trimesh of geom g in its body frame: the convex hull for meshes (what MuJoCo
    collides), trimesh's own primitives otherwise."""
    t, size = int(model.geom_type[g]), model.geom_size[g]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        mesh = trimesh.Trimesh(model.mesh_vert[a:a + n]).convex_hull
    elif t == mujoco.mjtGeom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=96)
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=size[0])
    elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(radius=size[0], height=2 * size[1], count=[16, 16])
    else:
        return None
    return mesh


def _world_samples(robot, arm, q, n=3000, seed=7):
    """body name -> world surface samples (the union's surface) of the arm's bodies, with
    MuJoCo placing the geoms at the configuration q."""
    model = robot.mj_model()
    data = mujoco.MjData(model)
    for jn, v in robot.fixed_joints.items():
        data.qpos[model.jnt_qposadr[model.joint(jn).id]] = v
    for jn, v in zip(robot.joint_names(arm), q):
        data.qpos[model.jnt_qposadr[model.joint(jn).id]] = v
    mujoco.mj_kinematics(model, data)
    meshes = {}
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH and model.geom_rbound[g] < 3e-3:
            continue
        m = _geom_mesh(model, g)
        if m is None:
            continue
        t = np.eye(4)
        t[:3, :3] = data.geom_xmat[g].reshape(3, 3)
        t[:3, 3] = data.geom_xpos[g]
        meshes.setdefault(model.body(int(model.geom_bodyid[g])).name, []).append(
            m.apply_transform(t))
    everything = [m for ms in meshes.values() for m in ms]
    out = {}
    for b in set(robot.sphere_bodies[arm]):
        pts = np.concatenate([trimesh.sample.sample_surface(m, n, seed=seed)[0]
                              for m in meshes[b]])
        # points inside another geom (of any body) are not on the robot's surface
        inside = np.zeros(len(pts), bool)
        for m in everything:
            inside |= _inside_convex(m, pts)
        out[b] = pts[~inside]
    return out


def _inside_convex(mesh, pts, depth=1e-4):
    """Points more than ``depth`` inside a convex mesh (behind all its face planes)."""
    lo, hi = mesh.bounds
    near = np.flatnonzero(np.all((pts > lo) & (pts < hi), axis=1))
    out = np.zeros(len(pts), bool)
    if len(near):
        d = np.einsum("fk,nfk->nf", mesh.face_normals,
                      pts[near, None, :] - mesh.triangles[None, :, 0])
        out[near] = np.all(d < -depth, axis=1)
    return out


def _gaps(points, centres, radii):
    d = np.linalg.norm(points[:, None, :] - centres[None], axis=-1) - radii[None]
    return d.min(axis=1)


@pytest.mark.parametrize("name,arm", [("pr2", "left"), ("pr2", "right"), ("baxter", "left"),
                                      ("baxter", "right"), ("panda", "arm")])
def test_every_arm_link_surface_covered(robots, name, arm):
    """<= 1 % of every arm body's surface (gripper and fingers included) more than 2 mm
    outside the spheres, at a random configuration."""
    robot = robots[name]
    lo, hi = robot.joint_limits(arm)
    lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
    q = np.random.default_rng(1).uniform(lo, hi)
    c, r = robot.spheres(arm, q)
    c, r = np.asarray(c), np.asarray(r)
    samples = _world_samples(robot, arm, q)
    assert any("finger" in b for b in samples), sorted(samples)
    bad = {}
    # a body may lie wholly inside others at this configuration (no surface to cover)
    assert sum(len(p) == 0 for p in samples.values()) <= 2, sorted(samples)
    for b, pts in samples.items():
        if not len(pts):
            continue
        frac = float(np.mean(_gaps(pts, c, r) > TOL))
        if frac > 0.01:
            bad[b] = frac
    assert not bad, bad


def test_pr2_mirror_arms_get_identical_local_spheres(robots):
    robot = robots["pr2"]
    left, right = robot.chain("left"), robot.chain("right")
    np.testing.assert_array_equal(left.sphere_radii, right.sphere_radii)
    np.testing.assert_allclose(left.sphere_centres, right.sphere_centres, atol=1e-12)


def _box(half, pos=(0.0, 0.0, 0.0)):
    return sp.Geom(sp.BOX, np.eye(3), np.asarray(pos, float), np.asarray(half, float))


def _box_sdf(x, half, pos):
    q = np.abs(x - pos) - half
    return np.minimum(q.max(-1), 0.0) + np.linalg.norm(np.maximum(q, 0.0), axis=-1)


def test_fit_bounds_the_excess_and_covers_a_box():
    half, pos = np.array([0.05, 0.02, 0.01]), np.array([0.1, 0.0, 0.0])
    params = sp.SphereFitParams()
    c, r = sp.fit_solid([_box(half, pos)], "gripper", params)
    # every sphere reaches at most the class's excess beyond the box (analytic SDF here)
    e = params.excess_for("gripper", 0.01)
    dirs = np.random.default_rng(0).normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    surf = c[:, None] + r[:, None, None] * dirs[None]
    assert _box_sdf(surf, half, pos).max() <= e + 1e-9
    # fresh uniform samples on the faces: all within 2 mm of a sphere
    rng = np.random.default_rng(5)
    p = (2 * rng.random((20000, 3)) - 1) * half
    ax = rng.integers(0, 3, len(p))
    p[np.arange(len(p)), ax] = half[ax] * np.sign(rng.random(len(p)) - 0.5)
    assert np.mean(_gaps(p + pos, c, r) > TOL) <= 0.001


def test_thin_geometry_gets_smaller_spheres():
    thick = sp.fit_solid([_box([0.03, 0.03, 0.03])], "gripper")[1]
    thin = sp.fit_solid([_box([0.03, 0.03, 0.003])], "gripper")[1]
    assert thin.max() < 0.6 * thick.max()
    assert len(thin) > len(thick)


def test_mirror_image_gets_mirrored_spheres_and_cache(tmp_path):
    # an L of two boxes and its mirror image in the xz plane (y -> -y)
    a = [_box([0.03, 0.01, 0.01], [0.0, 0.02, 0.0]), _box([0.01, 0.03, 0.01], [0.03, 0.04, 0])]
    b = [sp.reflect_geom(g, np.diag([1.0, -1.0, 1.0])) for g in a]
    parts = {n: {n: ([0, 1], "gripper")} for n in ("a", "b")}
    fits = sp.fit_links({"a": a, "b": b}, parts, cache_dir=str(tmp_path), content="L")
    np.testing.assert_allclose(fits["b"][0], fits["a"][0] * [1.0, -1.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(fits["b"][1], fits["a"][1])
    assert fits["a"][2]["a"]["frac_out"] <= 0.01
    again = sp.fit_links({"a": a, "b": b}, parts, cache_dir=str(tmp_path), content="L")
    assert len(list(tmp_path.iterdir())) == 1
    np.testing.assert_array_equal(again["a"][0], fits["a"][0])
    assert again["a"][3] == fits["a"][3]


def test_unknown_link_class_is_an_error():
    with pytest.raises(ValueError, match="'fingers'.*gripper"):
        sp.fit_solid([_box([0.01, 0.01, 0.01])], "fingers")


def test_self_pairs_exclude_adjacent_and_same_group(robots):
    robot = robots["pr2"]
    c = robot.chain("left")
    pairs = robot.self_pairs("left")
    assert pairs.ndim == 2 and pairs.shape[1] == 2 and len(pairs) > 0
    assert np.all(pairs[:, 0] < pairs[:, 1])
    group = np.cumsum([t != 2 for t in c.jtype])[np.asarray(c.sphere_link)]
    assert np.all(np.abs(group[pairs[:, 0]] - group[pairs[:, 1]]) > 1)
    bodies = np.asarray(robot.sphere_bodies["left"])
    names = {frozenset(p) for p in zip(bodies[pairs[:, 0]], bodies[pairs[:, 1]])}
    # the gripper can reach the shoulder / upper arm: those pairs are checked
    assert frozenset(("l_gripper_palm_link", "l_upper_arm_link")) in names


def test_self_pairs_from_srdf(robots, tmp_path):
    robot = robots["pr2"]
    srdf = tmp_path / "pr2.srdf"
    srdf.write_text('<robot name="pr2"><disable_collisions link1="l_gripper_palm_link" '
                    'link2="l_upper_arm_link" reason="test"/></robot>')
    pairs = robot.self_pairs("left", srdf=str(srdf))
    bodies = np.asarray(robot.sphere_bodies["left"])
    names = {frozenset(p) for p in zip(bodies[pairs[:, 0]], bodies[pairs[:, 1]])}
    assert frozenset(("l_gripper_palm_link", "l_upper_arm_link")) not in names
    assert frozenset(("l_gripper_palm_link", "l_shoulder_lift_link")) in names


def _pointing_down():
    """pr2-paper as planned before the holder: the PR2's own fingers, pointing down the
    axis (the grippers then touch at y = +-0.05, issue 11)."""
    sc = load_scenario("pr2-paper")
    return dataclasses.replace(sc, holder=None,
                               task=dataclasses.replace(sc.task, grasp_tilt_deg=0.0))


def test_start_pose_with_touching_grippers_is_rejected():
    sc = _pointing_down()
    sc = dataclasses.replace(sc, start_left=(-0.05, 0.05, 0.01), start_right=(-0.05, -0.05, 0.01))
    with pytest.raises(ValueError, match=r"l_gripper_\w+ \(left\) and r_gripper_\w+ \(right\)"):
        Planner(sc).start_configuration()


# ---------------------------------------------------------------------------
# Arm-arm verification in MuJoCo (chompjax.verify)
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pr2_planner():
    return Planner(_pointing_down())


def _pr2_pair(pl, y):
    qa, _ = pl.solve_ik("left", [-0.05, y, 0.01], pl.robot.home("left"))
    qb, _ = pl.solve_ik("right", [-0.05, -y, 0.01], pl.robot.home("right"))
    return qa[0], qb[0]


def test_arm_arm_penetration_detected(pr2_planner):
    from chompjax import verify

    pl = pr2_planner
    check = verify.RobotCheck(pl.robot, pl.cyl)
    touching, apart = _pr2_pair(pl, 0.05), _pr2_pair(pl, 0.065)
    arm = [c for c in check.contacts(*touching) if c[0] == "arm-arm"]
    deepest = min(arm, key=lambda c: c[3])
    assert deepest[3] < -5e-3
    assert {deepest[1][:2], deepest[2][:2]} == {"l_", "r_"}
    # a step whose first waypoint (its start pose) touches: detected, named
    traj = np.stack([touching[0], apart[0]])
    res = verify.check_step_robot(check, "left", traj, touching[1], scene=pl.scene)
    assert not res["arm_collision_free"] and res["n_arm_contacts"] >= 1
    assert res["min_arm_arm_distance"] < -5e-3 and "finger" in res["worst_arm_arm"][0]
    assert res["samples"] == 11
    ok = verify.check_step_robot(check, "left", np.stack([apart[0], apart[0]]), apart[1],
                                 scene=pl.scene)
    assert ok["arm_collision_free"] and ok["min_arm_arm_distance"] > 5e-3


def test_spheres_are_conservative_against_mujoco(pr2_planner):
    """Sphere clearance between the arms is at most MuJoCo's distance + the 2 mm tolerance
    (the spheres cover the surfaces), at random configurations near each other."""
    from chompjax import verify

    pl = pr2_planner
    check = verify.RobotCheck(pl.robot, pl.cyl, margin=0.2)
    base_l, base_r = _pr2_pair(pl, 0.065)
    rng = np.random.default_rng(2)
    measured = 0
    for _ in range(8):
        ql = base_l + rng.normal(scale=0.15, size=base_l.shape)
        qr = base_r + rng.normal(scale=0.15, size=base_r.shape)
        mj = min((c[3] for c in check.contacts(ql, qr) if c[0] == "arm-arm"), default=None)
        if mj is not None:
            measured += 1
            assert float(pl.arm_arm_clearance("left", ql, qr)) <= mj + TOL
    assert measured >= 4


def test_shipped_store_serves_the_built_in_robots_and_scenarios(tmp_path, monkeypatch):
    """With an empty user cache, the built-in robots, the Panda and the built-in scenarios' robots
    (holders) load without fitting: their fits are in the package's store under the key
    the loader computes now (a stale store, after a change of the fitting or the key, fails
    here: ``python -m chompjax.sphere_store`` writes it again)."""
    from chompjax import kinematics, scenario

    monkeypatch.setenv("CHOMPJAX_SPHERE_CACHE", str(tmp_path))

    def no_fit(*a, **k):
        raise AssertionError("fitted instead of read from the shipped store")

    monkeypatch.setattr(sp, "fit_solid", no_fit)
    kinematics._load_cached.cache_clear()
    try:
        for name in ("pr2", "baxter"):
            assert len(load_robot(name).chain("left").sphere_radii) > 0
        load_robot(os.path.join(rb.robots_root(), PANDA[0]), arms=PANDA[1])
        for name in scenario.builtin_scenarios():
            sc = load_scenario(name)
            load_robot(sc.robot, torso_height=sc.torso_height, holder=sc.holder)
    finally:
        kinematics._load_cached.cache_clear()
    assert os.listdir(tmp_path) == []            # nothing written to the user cache


def test_path_free_text_is_the_same_wherever_the_meshes_lie(tmp_path):
    """The sphere cache's key names each mesh by its bytes, not its path: a copy of the
    same file elsewhere gives the same text, a changed file another."""
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        (d / "m.stl").write_bytes(b"solid x\nendsolid x\n")
    text = '<mesh filename="{}"/><mesh filename="package://gone/m.stl"/>'
    ta, tb = (rb.path_free(text.format(d / "m.stl")) for d in (a, b))
    assert ta == tb and str(a) not in ta and "package://gone/m.stl" in ta
    (b / "m.stl").write_bytes(b"solid y\nendsolid y\n")
    assert rb.path_free(text.format(b / "m.stl")) != ta
