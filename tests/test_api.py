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
