"""The public library API: third-party URDF loading, MoveIt scenes, the package exports."""

import os
import shutil

import mujoco
import numpy as np
import pytest

import chompjax  # noqa: F401  (enables float64)
from chompjax import robots as rb
from chompjax.kinematics import load_robot

PANDA_ARM = {"arm": ("panda_link0", "panda_hand_tcp")}


def panda_urdf() -> str:
    return os.path.join(rb.robots_root(), "panda_description", "urdf", "panda.urdf")


def make_package(root, name="acme_arm_description", folder=None, manifest=True) -> str:
    """example-robot-data's panda copied into ``root/folder`` laid out as a ROS package
    ``name`` (its meshes as ``package://name/meshes/...``); returns the URDF path."""
    src = os.path.join(rb.robots_root(), "panda_description")
    pkg = os.path.join(str(root), folder or name)
    shutil.copytree(os.path.join(src, "meshes"), os.path.join(pkg, "meshes"))
    os.makedirs(os.path.join(pkg, "urdf"))
    with open(panda_urdf(), encoding="utf-8") as f:
        text = f.read()
    text = text.replace("package://example-robot-data/robots/panda_description/",
                        f"package://{name}/")
    assert "example-robot-data" not in text
    if manifest:
        with open(os.path.join(pkg, "package.xml"), "w", encoding="utf-8") as f:
            f.write(f'<?xml version="1.0"?>\n<package format="2"><name>{name}</name>'
                    "<version>0.0.1</version></package>\n")
    path = os.path.join(pkg, "urdf", "acme.urdf")
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    return path


def mj_link_poses(model_xml: str, names, q) -> np.ndarray:
    """World poses of the named bodies at joint values q, by MuJoCo (the reference)."""
    model = mujoco.MjModel.from_xml_string(model_xml)
    data = mujoco.MjData(model)
    for jn, v in zip(names, q):
        data.qpos[model.jnt_qposadr[model.joint(jn).id]] = v
    mujoco.mj_kinematics(model, data)
    return np.array([data.xpos[model.body(b).id] for b in ("panda_link4", "panda_hand_tcp")])


@pytest.fixture(scope="module")
def panda():
    return load_robot(panda_urdf(), arms=PANDA_ARM)


def test_load_robot_third_party_package_above_urdf(tmp_path, panda, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    path = make_package(tmp_path)
    robot = load_robot(path, arms=PANDA_ARM)
    assert robot.joint_names("arm") == panda.joint_names("arm")
    # the meshes are the copies in the tmp package, not example-robot-data's
    assert str(tmp_path) in robot.mjcf_urdf and "example-robot-data" not in robot.mjcf_urdf
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.4])
    p, _ = robot.fk("arm", q)
    ref = mj_link_poses(panda.mjcf_urdf, panda.joint_names("arm"), q)[1]
    np.testing.assert_allclose(np.asarray(p), ref, atol=1e-9)
    # the same collision geometry: the same fitted spheres
    np.testing.assert_allclose(np.asarray(robot.chain("arm").sphere_radii),
                               np.asarray(panda.chain("arm").sphere_radii), atol=1e-12)


def test_load_robot_package_dirs_and_ros_package_path(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    # the package folder's name differs from the package name (package.xml names it),
    # and nothing above the URDF is called acme_arm
    ws = tmp_path / "ws" / "src"
    path = make_package(ws, name="acme_arm", folder="arm-checkout")
    robot = load_robot(path, arms=PANDA_ARM, package_dirs=[str(tmp_path / "ws")])
    assert str(ws / "arm-checkout" / "meshes") in robot.mjcf_urdf
    assert robot.package_dirs == (str(tmp_path / "ws"),)
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(ws))
    robot2 = load_robot(path, arms=PANDA_ARM)
    assert str(ws / "arm-checkout" / "meshes") in robot2.mjcf_urdf


def test_load_robot_unresolved_package_names_the_uri(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    path = make_package(tmp_path, name="acme_arm", folder="checkout", manifest=False)
    with pytest.raises(FileNotFoundError, match=r"package://acme_arm/meshes/.*acme_arm"):
        load_robot(path, arms=PANDA_ARM)
    with pytest.raises(ValueError, match="package_dirs"):
        load_robot(path, arms=PANDA_ARM, package_dirs=[str(tmp_path / "missing")])
    # a package that is found but lacks the mesh
    path = make_package(tmp_path / "b", name="acme_arm")
    os.remove(str(tmp_path / "b" / "acme_arm" / "meshes" / "collision" / "link3.stl"))
    with pytest.raises(FileNotFoundError, match="link3.stl"):
        load_robot(path, arms=PANDA_ARM)


# --------------------------------------------------------------------------------------
# MoveIt planning scenes
# --------------------------------------------------------------------------------------
MOVEIT_YAML = """
name: clutter
robot_state: {is_diff: true}
world:
  collision_objects:
    - header: {frame_id: panda_link0}
      id: shelf
      pose:
        position: {x: 0.6, y: -0.1, z: 0.3}
        orientation: {x: 0.0, y: 0.0, z: 0.3826834, w: 0.9238795}
      primitives:
        - type: 1
          dimensions: [0.4, 0.3, 0.02]
        - type: cylinder
          dimensions: [0.5, 0.03]
      primitive_poses:
        - position: {x: 0.0, y: 0.0, z: 0.2}
          orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}
        - position: {x: 0.1, y: 0.05, z: 0.0}
          orientation: {x: 0.7071068, y: 0.0, z: 0.0, w: 0.7071068}
      operation: 0
    - id: ball
      primitives: [{type: 2, dimensions: [0.07]}]
      primitive_poses: [{position: {x: 0.2, y: 0.4, z: 0.5}}]
    - id: floor
      planes: [{coef: [0, 0, 1, 0.05]}]
"""


def _ref_sdf(points) -> np.ndarray:
    """The scene above, by hand: scipy rotations and closed-form primitive SDFs."""
    from scipy.spatial.transform import Rotation

    def box(p, h):
        q = np.abs(p) - h
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)

    def cyl(p, r, hh):
        q = np.stack([np.linalg.norm(p[:, :2], axis=-1) - r, np.abs(p[:, 2]) - hh], -1)
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)

    r_obj = Rotation.from_quat([0.0, 0.0, 0.3826834, 0.9238795])  # 45 deg about z
    t_obj = np.array([0.6, -0.1, 0.3])
    local = r_obj.inv().apply(points - t_obj)
    d_box = box(local - [0.0, 0.0, 0.2], np.array([0.2, 0.15, 0.01]))
    r_cyl = Rotation.from_quat([0.7071068, 0.0, 0.0, 0.7071068])  # 90 deg about x
    d_cyl = cyl(r_cyl.inv().apply(local - [0.1, 0.05, 0.0]), 0.03, 0.25)
    d_ball = np.linalg.norm(points - [0.2, 0.4, 0.5], axis=-1) - 0.07
    d_floor = points[:, 2] + 0.05
    return np.minimum.reduce([d_box, d_cyl, d_ball, d_floor])


def test_scene_from_moveit_matches_hand_sdf(tmp_path):
    import yaml

    from chompjax import collision_sdf as sdf
    from chompjax.moveit import scene_from_moveit

    path = tmp_path / "scene.yaml"
    path.write_text(MOVEIT_YAML)
    scene = scene_from_moveit(str(path))
    assert (scene.box_centres.shape[0], scene.cylinder_radii.shape[0],
            scene.sphere_radii.shape[0], scene.halfspace_points.shape[0]) == (1, 1, 1, 1)
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.uniform([0.2, -0.5, -0.1], [1.0, 0.5, 0.7], (3000, 3)),
                          # points near the surfaces, where sign errors would show
                          rng.normal([0.6, -0.1, 0.5], 0.05, (1000, 3)),
                          rng.normal([0.6, -0.1, 0.3], 0.05, (1000, 3))])
    got = np.asarray(sdf.scene_sdf(scene, pts))
    np.testing.assert_allclose(got, _ref_sdf(pts), atol=1e-6)
    # the same scene as a dict
    again = scene_from_moveit(yaml.safe_load(MOVEIT_YAML))
    np.testing.assert_allclose(np.asarray(sdf.scene_sdf(again, pts)), got)


@pytest.mark.parametrize("change, match", [
    (lambda o: o[0]["primitives"][0].update(type=4), r"shelf.*type 4 is not supported"),
    (lambda o: o[0]["primitives"][0].update(dimensions=[0.4, 0.3]), r"needs 3 numbers"),
    (lambda o: o[0]["primitives"][1].update(dimensions=[0.5, -0.03]), r"must be > 0"),
    (lambda o: o[0]["pose"].update(orientation={"x": 0, "y": 0, "z": 0, "w": 0}),
     r"shelf.*pose.orientation must be a non-zero quaternion"),
    (lambda o: o[0]["pose"]["position"].update(q=1.0), r"unknown keys \['q'\]"),
    (lambda o: o[0]["pose"]["position"].update(x="far"), r"position.x must be a number"),
    (lambda o: o[1].update(meshes=[{"triangles": []}]), r"ball.*has meshes"),
    (lambda o: o[1].update(operation=1), r"operation 1 is not supported"),
    (lambda o: o[0]["primitive_poses"].pop(), r"2 primitives but 1 primitive_poses"),
    (lambda o: o[2].update(planes=[{"coef": [0, 0, 0, 1]}]), r"non-zero normal"),
])
def test_scene_from_moveit_bad_input(change, match):
    import yaml

    from chompjax.moveit import scene_from_moveit

    d = yaml.safe_load(MOVEIT_YAML)
    change(d["world"]["collision_objects"])
    with pytest.raises(ValueError, match=match):
        scene_from_moveit(d)


def test_scene_from_moveit_bad_files(tmp_path):
    from chompjax.moveit import scene_from_moveit

    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        scene_from_moveit(str(tmp_path / "nope.yaml"))
    (tmp_path / "bad.yaml").write_text("world: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        scene_from_moveit(str(tmp_path / "bad.yaml"))
    with pytest.raises(ValueError, match="no 'world.collision_objects'"):
        scene_from_moveit({"world": {}})
    with pytest.raises(ValueError, match="YAML file path or a dict"):
        scene_from_moveit(3)


# --------------------------------------------------------------------------------------
# Package exports and the README example
# --------------------------------------------------------------------------------------
def test_public_api_exports():
    import subprocess
    import sys

    names = ["load_robot", "make_scene", "Box", "Cylinder", "Sphere", "HalfSpace", "Scene",
             "plan_motion", "scene_from_moveit", "ChompParams", "Ring", "load_scenario",
             "Planner", "ring_deformation", "validate", "refinement_check"]
    for name in names:
        assert name in chompjax.__all__ and callable(getattr(chompjax, name)), name
    assert chompjax.make_scene is __import__("chompjax.collision_sdf").collision_sdf.make_scene
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        chompjax.nope  # noqa: B018
    # `import chompjax` loads none of the planner modules (lazy re-exports)
    code = ("import sys, chompjax; print(sorted(m for m in sys.modules if m.startswith("
            "'chompjax.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "PYTHONPATH": os.path.dirname(
                             os.path.dirname(os.path.abspath(chompjax.__file__)))})
    assert out.stdout.strip() == "[]"


def test_compilation_cache_is_opt_in(tmp_path):
    """`import chompjax` leaves JAX's persistent cache off; enable_compilation_cache turns
    it on in the folder asked for, and CHOMPJAX_CACHE_DIR="" keeps it off."""
    import subprocess
    import sys

    code = ("import jax, chompjax; a = jax.config.jax_compilation_cache_dir; "
            "b = chompjax.enable_compilation_cache(); "
            "print(repr(a), repr(b), repr(jax.config.jax_compilation_cache_dir))")
    root = os.path.dirname(os.path.dirname(os.path.abspath(chompjax.__file__)))
    run = lambda env: subprocess.run([sys.executable, "-c", code], capture_output=True,
                                     text=True, check=True,
                                     env={**os.environ, "PYTHONPATH": root, **env}).stdout
    folder = str(tmp_path / "xla")
    assert run({"CHOMPJAX_CACHE_DIR": folder}).split() == ["None", repr(folder), repr(folder)]
    assert os.path.isdir(folder)
    assert run({"CHOMPJAX_CACHE_DIR": ""}).split() == ["None", "None", "None"]


def test_readme_library_example_runs(capsys):
    import re

    readme = os.path.join(os.path.dirname(__file__), "..", "README.md")
    with open(readme, encoding="utf-8") as f:
        text = f.read()
    section = text[text.index("## Library use"):]
    section = section[: section.index("\n## ", 5)]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README.md (Library use)", "exec"), scope)
    plan = scope["plan"]
    assert plan.collision_free and plan.trajectory.shape == (14, 7)
    assert str(plan.collision_free) in capsys.readouterr().out


def test_sweep_help_describes_every_option():
    from chompjax.cli import build_parser

    sweep = build_parser()._subparsers._group_actions[0].choices["sweep"]
    for action in sweep._actions:
        if action.dest != "help":
            assert action.help, f"--{action.dest} has no help text"
    text = sweep.format_help()
    assert "(default: 3)" in text and "(default: 0.002)" in text
    # every option that takes a value names its default, a default of 0 included
    fmt = sweep._get_formatter()
    for action in sweep._actions:
        if action.option_strings and action.nargs != 0 and action.dest != "help":
            assert "default" in fmt._get_help_string(action), action.dest
    assert "(default: 0)" in fmt._get_help_string(
        next(a for a in sweep._actions if a.dest == "workers"))


def test_continuity_of_a_plan_without_steps_is_complete():
    """A plan that stops before its first step has one sample: its report still has every
    continuity field (report.md reads them)."""
    from chompjax import report

    arr = {"t": np.zeros(1), "x_d": np.zeros(1)}
    for k in ("gl_in", "gl_out", "gr_in", "gr_out"):
        arr[k] = np.zeros((1, 3))
    c = report.x_d_continuity(arr, [])
    assert c["max_jump_beyond_grasp_motion_without_event_m"] == 0.0
    assert set(c) == set(report.x_d_continuity(
        {k: np.concatenate([v, v]) for k, v in arr.items()}, []))
