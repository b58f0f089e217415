"""MoveIt planning scenes (chompjax.moveit): both YAML forms (mappings, robowflex's lists),
the allowed-collision matrix, the robot state, frames, meshes and bad input."""

import numpy as np
import pytest
import yaml

from chompjax import collision_sdf as sdf
from chompjax.moveit import planning_scene_from_moveit, scene_from_moveit

# as robowflex writes a MotionBenchMaker scene (vamp's resources/panda/problems/*/scene*.yaml):
# list vectors, ACM rows of booleans, a robot state with a virtual joint
ROBOWFLEX = """
robot_state:
  joint_state:
    position: [0, 0, 0, 0, 0, 0, 0, 0.02, 0.02]
    name: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6,
           panda_joint7, panda_finger_joint1, panda_finger_joint2]
  multi_dof_joint_state:
    transforms: [{translation: [0, 0, 0], rotation: [0, 0, 0, 1]}]
    wrench: []
    joint_names: [virtual_joint]
    twist: []
robot_model_name: panda
allowed_collision_matrix:
  entry_names: [panda_hand, panda_leftfinger, panda_link7, panda_rightfinger]
  entry_values:
    - [false, true, true, true]
    - [true, false, true, false]
    - [true, true, false, true]
    - [true, false, true, false]
fixed_frame_transforms:
  - transform:
      rotation: [0, 0, 0, 1]
      translation: [0, 0, 0]
    child_frame_id: world
name: "(noname)+"
world:
  collision_objects:
    - id: Can1
      primitive_poses:
        - position: [0.51, -0.29, -0.39]
          orientation: [0, 0, 0.07406844364750122, 0.9972531602635496]
      primitives:
        - type: cylinder
          dimensions: [0.14, 0.03]
    - primitive_poses:
        - position: [0.57, 0.16, -0.49]
          orientation: [0, 0, 0.3826834, 0.9238795]
      id: base
      primitives:
        - type: box
          dimensions: [0.7, 0.6, 0.04]
    - id: ball
      header: {frame_id: world}
      primitives:
        - {type: sphere, dimensions: [0.05]}
      primitive_poses:
        - {position: [0.3, 0.2, 0.5], orientation: [0, 0, 0, 1]}
"""


def _as_mappings(d):
    """The same scene in the ``rostopic echo`` form: vectors as {x, y, z(, w)} mappings."""
    for obj in d["world"]["collision_objects"]:
        for p in obj["primitive_poses"]:
            p["position"] = dict(zip("xyz", p["position"]))
            p["orientation"] = dict(zip("xyzw", p["orientation"]))
    return d


def _ref_sdf(points):
    """The scene above by hand (scipy rotations, closed-form SDFs)."""
    from scipy.spatial.transform import Rotation

    def box(p, h):
        q = np.abs(p) - h
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)

    def cyl(p, r, hh):
        q = np.stack([np.linalg.norm(p[:, :2], axis=-1) - r, np.abs(p[:, 2]) - hh], -1)
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)

    r_can = Rotation.from_quat([0, 0, 0.07406844364750122, 0.9972531602635496])
    d_can = cyl(r_can.inv().apply(points - [0.51, -0.29, -0.39]), 0.03, 0.07)  # [height, r]
    r_box = Rotation.from_quat([0, 0, 0.3826834, 0.9238795])
    d_box = box(r_box.inv().apply(points - [0.57, 0.16, -0.49]), np.array([0.35, 0.3, 0.02]))
    d_ball = np.linalg.norm(points - [0.3, 0.2, 0.5], axis=-1) - 0.05
    return np.minimum.reduce([d_can, d_box, d_ball])


def _points():
    rng = np.random.default_rng(0)
    return np.concatenate([rng.uniform([-0.2, -0.8, -0.8], [1.2, 0.8, 0.8], (3000, 3)),
                           rng.normal([0.51, -0.29, -0.39], 0.05, (500, 3)),
                           rng.normal([0.57, 0.16, -0.49], 0.1, (500, 3))])


def test_robowflex_list_form(tmp_path):
    path = tmp_path / "scene0001.yaml"
    path.write_text(ROBOWFLEX)
    ps = planning_scene_from_moveit(str(path))
    s = ps.scene
    assert (s.box_centres.shape[0], s.cylinder_radii.shape[0], s.sphere_radii.shape[0]) == (1, 1, 1)
    np.testing.assert_allclose(s.cylinder_heights, [0.14])   # dimensions [height, radius]
    np.testing.assert_allclose(s.cylinder_radii, [0.03])
    pts = _points()
    np.testing.assert_allclose(np.asarray(sdf.scene_sdf(s, pts)), _ref_sdf(pts), atol=1e-6)
    assert ps.object_ids == ("Can1", "base", "ball")
    assert ps.name == "(noname)+" and ps.robot_model_name == "panda"
    assert ps.joint_positions["panda_finger_joint1"] == 0.02 and len(ps.joint_positions) == 9
    np.testing.assert_array_equal(ps.root_pose, np.eye(4))
    # the matrix: symmetric pairs, no self pairs
    assert ps.allows("panda_hand", "panda_leftfinger") and ps.allows("panda_leftfinger",
                                                                     "panda_hand")
    assert not ps.allows("panda_leftfinger", "panda_rightfinger")
    assert len(ps.allowed_collision) == 5
    # scene_from_moveit: the same scene
    np.testing.assert_allclose(np.asarray(sdf.scene_sdf(scene_from_moveit(str(path)), pts)),
                               np.asarray(sdf.scene_sdf(s, pts)))


def test_mapping_form_is_the_same_scene():
    lists = planning_scene_from_moveit(yaml.safe_load(ROBOWFLEX))
    maps = planning_scene_from_moveit(_as_mappings(yaml.safe_load(ROBOWFLEX)))
    pts = _points()
    np.testing.assert_allclose(np.asarray(sdf.scene_sdf(maps.scene, pts)),
                               np.asarray(sdf.scene_sdf(lists.scene, pts)), atol=1e-12)
    assert maps.allowed_collision == lists.allowed_collision


def test_message_form_acm_and_defaults():
    d = yaml.safe_load(ROBOWFLEX)
    acm = d["allowed_collision_matrix"]
    acm["entry_values"] = [{"enabled": row} for row in acm["entry_values"]]
    acm["default_entry_names"] = ["panda_link0"]
    acm["default_entry_values"] = [True]
    ps = planning_scene_from_moveit(d)
    assert ps.allows("panda_hand", "panda_link7")
    # a default entry allows the link against every named link
    assert all(ps.allows("panda_link0", b) for b in acm["entry_names"])


def test_frames_and_virtual_joint_move_the_scene():
    d = yaml.safe_load(ROBOWFLEX)
    base = planning_scene_from_moveit(d).scene
    # the ball in a frame 1 m up in x (a fixed frame transform)
    d["fixed_frame_transforms"].append({"child_frame_id": "shelf", "transform": {
        "translation": [1.0, 0.0, 0.0], "rotation": [0, 0, 0, 1]}})
    d["world"]["collision_objects"][2]["header"]["frame_id"] = "shelf"
    moved = planning_scene_from_moveit(d).scene
    np.testing.assert_allclose(moved.sphere_centres, np.asarray(base.sphere_centres) + [1, 0, 0])
    # the robot's root 0.5 m up and turned 90 deg about z in the planning frame: the scene
    # in the root frame is moved by the inverse
    d = yaml.safe_load(ROBOWFLEX)
    d["robot_state"]["multi_dof_joint_state"]["transforms"] = [
        {"translation": [0, 0, 0.5], "rotation": [0, 0, 0.7071068, 0.7071068]}]
    ps = planning_scene_from_moveit(d)
    c = np.array([0.3, 0.2, 0.5])
    np.testing.assert_allclose(ps.scene.sphere_centres[0], [c[1], -c[0], c[2] - 0.5],
                               atol=1e-6)
    np.testing.assert_allclose(ps.root_pose[:3, 3], [0, 0, 0.5])


def test_mesh_object_error_or_box():
    d = yaml.safe_load(ROBOWFLEX)
    verts = [[x, y, z] for x in (0, 0.2) for y in (0, 0.1) for z in (0, 0.05)]
    d["world"]["collision_objects"].append({
        "id": "mug", "meshes": [{"vertices": verts, "triangles": []}],
        "mesh_poses": [{"position": [0.5, 0.0, 0.1], "orientation": [0, 0, 0, 1]}]})
    with pytest.raises(ValueError, match=r"collision_objects\[3\] \('mug'\) has meshes; only "
                                         r"box, sphere and cylinder"):
        planning_scene_from_moveit(d)
    s = planning_scene_from_moveit(d, meshes="box").scene
    assert s.box_centres.shape[0] == 2
    np.testing.assert_allclose(s.box_centres[1], [0.6, 0.05, 0.125], atol=1e-9)
    np.testing.assert_allclose(np.sort(np.asarray(s.box_half_extents[1])), [0.025, 0.05, 0.1],
                               atol=1e-9)
    with pytest.raises(ValueError, match=r"meshes must be one of \('error', 'box'\)"):
        planning_scene_from_moveit(d, meshes="hull")


def _objs(d):
    return d["world"]["collision_objects"]


@pytest.mark.parametrize("change, match", [
    (lambda d: _objs(d)[0]["primitive_poses"][0].update(position=[0.5, 0.1]),
     r"'Can1'\).primitive_poses\[0\].position must be a list of 3 numbers"),
    (lambda d: _objs(d)[0]["primitive_poses"][0].update(orientation=[0, 0, 0, 0]),
     r"'Can1'\).primitive_poses\[0\].orientation must be a non-zero quaternion"),
    (lambda d: _objs(d)[0]["primitive_poses"][0].update(position=[0.5, "a", 0]),
     r"position\[1\] \(y\) must be a number, got 'a'"),
    (lambda d: _objs(d)[1]["primitives"][0].update(type="cone"), r"'base'.*type 'cone' is not"),
    (lambda d: _objs(d)[0]["primitives"][0].update(dimensions=[0.14]),
     r"'Can1'.*cylinder needs 2 numbers \(\[height, radius\]\)"),
    (lambda d: d["allowed_collision_matrix"]["entry_values"].pop(),
     r"entry_values must have one row per entry name \(4\), got 3"),
    (lambda d: d["allowed_collision_matrix"]["entry_values"][1].__setitem__(2, "yes"),
     r"entry_values\[1\]\[2\] must be true or false, got 'yes'"),
    (lambda d: d["robot_state"]["joint_state"]["position"].pop(),
     r"joint_state.position must list one number per name \(9\)"),
    (lambda d: d["robot_state"]["joint_state"]["position"].__setitem__(0, float("nan")),
     r"position\[0\] \(panda_joint1\) must be finite"),
    (lambda d: d["robot_state"].update(attached_collision_objects=[{"object": {"id": "cup"}}]),
     r"attached_collision_objects \['cup'\] are not supported"),
    (lambda d: d["robot_state"]["multi_dof_joint_state"].update(
        joint_names=["a", "b"], transforms=[{"translation": [1, 0, 0]}] * 2),
     r"moves \['a', 'b'\]; one multi-DOF joint"),
    (lambda d: d["fixed_frame_transforms"][0].pop("child_frame_id"),
     r"fixed_frame_transforms\[0\].child_frame_id must be a frame name"),
])
def test_bad_input_names_the_field(change, match):
    d = yaml.safe_load(ROBOWFLEX)
    change(d)
    with pytest.raises(ValueError, match=match):
        planning_scene_from_moveit(d)


# as MotionBenchMaker writes a request (vamp's resources/*/problems/*/request*.yaml)
REQUEST = """
group_name: panda_arm
planner_id: BKPIECEGood
allowed_planning_time: 60
goal_constraints:
  - joint_constraints:
      - {joint_name: panda_joint1, position: 0.45}
      - {position: 1.76, joint_name: panda_joint2}
start_state:
  joint_state:
    position: [0, -0.785, 0.065]
    name: [panda_joint1, panda_joint2, panda_finger_joint1]
  multi_dof_joint_state:
    transforms: [{rotation: [0, 0, 0, 1], translation: [0, 0, 0]}]
    joint_names: [virtual_joint]
"""


def test_motion_request_start_goal_and_bad_input():
    from chompjax import motion_request_from_moveit

    rq = motion_request_from_moveit(yaml.safe_load(REQUEST))
    assert rq.group == "panda_arm" and rq.planner_id == "BKPIECEGood"
    assert rq.allowed_planning_time == 60.0
    assert rq.start == {"panda_joint1": 0.0, "panda_joint2": -0.785, "panda_finger_joint1": 0.065}
    np.testing.assert_array_equal(rq.joints(["panda_joint2", "panda_joint1"]), [1.76, 0.45])
    np.testing.assert_array_equal(rq.joints(["panda_joint1"], "start"), [0.0])
    with pytest.raises(ValueError, match=r"does not give joints \['panda_joint3'\]"):
        rq.joints(["panda_joint3"])
    bad = yaml.safe_load(REQUEST)
    bad["goal_constraints"][0]["position_constraints"] = [{"link_name": "panda_hand"}]
    with pytest.raises(ValueError, match="only joint_constraints"):
        motion_request_from_moveit(bad)
    bad = yaml.safe_load(REQUEST)
    bad["goal_constraints"][0]["joint_constraints"][1]["position"] = "x"
    with pytest.raises(ValueError, match=r"joint_constraints\[1\].position must be a number"):
        motion_request_from_moveit(bad)
    with pytest.raises(ValueError, match="goal_constraints must be a non-empty list"):
        motion_request_from_moveit({"group_name": "g"})


def test_srdf_disabled_pairs_as_allowed_collisions(tmp_path):
    from chompjax import srdf_allowed_collisions

    p = tmp_path / "r.srdf"
    p.write_text('<robot name="r"><disable_collisions link1="a" link2="b" reason="Adjacent"/>'
                 '<disable_collisions link1="c" link2="a" reason="Never"/>'
                 '<disable_collisions link1="d" link2="d" reason="Never"/></robot>')
    assert srdf_allowed_collisions(str(p)) == {frozenset("ab"), frozenset("ac")}
    with pytest.raises(FileNotFoundError, match="nope.srdf"):
        srdf_allowed_collisions(str(tmp_path / "nope.srdf"))
    p.write_text('<robot><disable_collisions link1="a"/></robot>')
    with pytest.raises(ValueError, match="needs link1 and link2"):
        srdf_allowed_collisions(str(p))
    p.write_text("<robot>")
    with pytest.raises(ValueError, match="not valid XML"):
        srdf_allowed_collisions(str(p))


def test_public_names():
    import chompjax

    for name in ("planning_scene_from_moveit", "srdf_allowed_collisions",
                 "motion_request_from_moveit", "mujoco_check"):
        assert callable(getattr(chompjax, name)) and name in chompjax.__all__
