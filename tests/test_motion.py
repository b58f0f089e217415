"""plan_motion: joint-goal motions of a third-party 7-DOF arm (example-robot-data's panda),
checked by MuJoCo on the URDF's collision meshes; its starts, velocity check, padding and
the ``chompjax motion`` command."""

import json
import os

import jax
import numpy as np
import pytest

import chompjax
from chompjax import collision_sdf as sdf
from chompjax import motion
from chompjax.robots import robots_root
from chompjax.verify import MujocoCheck, mujoco_check

ARMS = {"arm": ("panda_link0", "panda_hand_tcp")}
URDF = os.path.join(robots_root(), "panda_description", "urdf", "panda.urdf")
# the hand swings from one side of a 40 cm high box wall to the other (joint 1)
Q_A = np.array([-0.8, 0.4, 0.0, -1.9, 0.0, 2.3, 0.8])
Q_B = np.array([0.8, 0.4, 0.0, -1.9, 0.0, 2.3, 0.8])
WALL = dict(centre=[0.5, 0.0, 0.2], half_extents=[0.1, 0.04, 0.2])
# CI-sized planner (shared by the tests, the CLI test and the README example: one compile)
SMALL = dict(n=12, max_iters=40)


@pytest.fixture(scope="module")
def panda():
    return chompjax.load_robot(URDF, arms=ARMS)


@pytest.fixture(scope="module")
def wall_plan(panda):
    scene = chompjax.make_scene(boxes=[WALL])
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B,
                                params=motion.default_params(**SMALL), seeds=4)
    return scene, plan


def test_plan_motion_clears_a_wall_in_mujoco(panda, wall_plan):
    scene, plan = wall_plan
    # the straight line hits the wall on the real geometry ...
    line = np.linspace(Q_A, Q_B, SMALL["n"] + 2)
    assert not mujoco_check(panda, "arm", scene, line).collision_free
    # ... the plan does not, at 10x its resolution (scene and self contacts)
    chk = mujoco_check(panda, "arm", scene, plan.trajectory, factor=10)
    assert plan.collision_free and chk.collision_free, (plan, chk)
    assert plan.trajectory.shape == (SMALL["n"] + 2, 7)
    np.testing.assert_array_equal(plan.trajectory[0], Q_A)
    np.testing.assert_array_equal(plan.trajectory[-1], Q_B)
    lo, hi = panda.joint_limits("arm")
    assert np.all(plan.trajectory >= lo - 1e-6) and np.all(plan.trajectory <= hi + 1e-6)
    assert plan.min_clearance > 0 and plan.fine_clearance > 0
    assert 1 <= plan.iterations <= SMALL["max_iters"]
    assert plan.joint_names == panda.joint_names("arm")
    assert 1 <= plan.seeds_run <= 4 and 0 <= plan.seed < plan.seeds_run
    assert np.all(np.isfinite(plan.trajectory))


def test_correlated_noise_has_covariance_a_inverse():
    n, count = 10, 20000
    z = np.asarray(motion.correlated_noise(jax.random.PRNGKey(1), n, 1, np.ones(count), count))
    a = 2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)   # tridiag(-1, 2, -1), written here
    ref = np.linalg.inv(a)
    ref /= ref.diagonal().max()                             # largest std = sigma = 1
    cov = np.cov(z[:, :, 0].T)
    np.testing.assert_allclose(cov, ref, atol=0.04)
    # vanishing at the fixed ends, largest mid-path
    assert cov[0, 0] < 0.4 * cov[n // 2, n // 2]


def test_initial_trajectories(panda):
    chain = panda.chain("arm")
    scene = chompjax.make_scene(boxes=[WALL])
    xi = np.asarray(motion.initial_trajectories(chain, scene, Q_A, Q_B, 12, 5,
                                                jax.random.PRNGKey(0)))
    assert xi.shape == (5, 12, 7)
    np.testing.assert_allclose(xi[0], np.linspace(Q_A, Q_B, 14)[1:-1], atol=1e-12)
    assert np.all(np.ptp(xi, axis=0) > 0)  # the starts differ
    lo, hi = panda.joint_limits("arm")
    assert np.all(xi >= lo) and np.all(xi <= hi)


def test_velocity_violations_name_joint_and_segment():
    traj = np.zeros((5, 2))
    traj[:, 1] = [0.0, 0.1, 0.5, 0.6, 0.7]        # 4 rad/s from waypoint 1 to 2 at dt 0.1
    viol, dur = motion.velocity_violations(traj, 0.1, np.array([1.0, 2.0]), ("a", "b"))
    assert len(viol) == 1 and viol[0].joint == "b"
    assert viol[0].first_segment == 1 and viol[0].worst_segment == 1
    assert viol[0].speed == pytest.approx(4.0) and viol[0].limit == 2.0
    assert dur == pytest.approx(0.4 * 2.0)
    none, dur = motion.velocity_violations(traj, 1.0, np.array([1.0, 2.0]), ("a", "b"))
    assert none == () and dur == pytest.approx(4.0)


def test_plan_reports_velocity_limits(panda, wall_plan):
    _, plan = wall_plan
    lim = motion.velocity_limits(panda, "arm")
    np.testing.assert_allclose(lim, [2.175] * 4 + [2.61] * 3)   # panda.urdf <limit velocity>
    speed = np.abs(np.diff(plan.trajectory, axis=0)).max(0) / plan.dt
    assert plan.velocity_ok == bool(np.all(speed <= lim))
    assert plan.min_duration >= plan.duration - 1e-12
    assert plan.min_duration == pytest.approx(plan.duration * max(1.0, np.max(speed / lim)))


def test_pad_scene_changes_no_distance():
    scene = chompjax.make_scene(boxes=[WALL], cylinders=[dict(
        centre=[0.3, 0.2, 0.3], axis=[0, 1, 1], radius=0.05, height=0.3)],
        spheres=[dict(centre=[0.1, 0.4, 0.5], radius=0.1)])
    padded = motion.pad_scene(scene, counts=(8, 4, 4))
    assert (padded.box_centres.shape[0], padded.cylinder_radii.shape[0],
            padded.sphere_radii.shape[0]) == (8, 4, 4)
    x = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    np.testing.assert_allclose(np.asarray(sdf.scene_sdf(padded, x)),
                               np.asarray(sdf.scene_sdf(scene, x)), atol=1e-12)


def test_default_self_pairs(panda):
    chain = panda.chain("arm")
    pairs = motion.default_self_pairs(chain, (Q_A,))
    assert len(pairs) == len(motion.default_self_pairs(chain, (Q_B, Q_A)))  # a fixed count
    link = np.asarray(chain.sphere_link)
    joints = np.cumsum([t != 2 for t in chain.jtype])
    assert len(pairs) > 0
    assert np.all(np.abs(joints[link[pairs[:, 0]]] - joints[link[pairs[:, 1]]]) >= 2)
    # the hand can reach the upper arm (link 5 / element 4): such pairs are checked
    assert np.any((link[pairs[:, 1]] == max(link)) & (link[pairs[:, 0]] <= 4))
    c = np.asarray(panda.spheres("arm", Q_A)[0])
    r = np.asarray(chain.sphere_radii)
    gap = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1) - r[pairs[:, 0]] - r[pairs[:, 1]]
    assert np.all(gap > 0)


@pytest.mark.parametrize("kw, match", [
    (dict(q_start=Q_A[:6]), r"q_start must have shape \(7,\)"),
    (dict(q_goal=np.r_[Q_B[:3], -0.01, Q_B[4:]]), r"q_goal\[3\] \(panda_joint4\) = -0.01 "
                                                  r"is outside its limits"),
    (dict(q_start=np.r_[np.nan, Q_A[1:]]), r"q_start must be finite"),
    (dict(seeds=0), r"seeds must be an integer >= 1"),
    (dict(batch=0), r"batch must be None or an integer >= 1"),
    (dict(scene={"boxes": []}), r"scene must be a chompjax Scene"),
    (dict(arm="left"), r"unknown arm 'left'"),
    (dict(smooth_rel_tol=-0.01), r"smooth_rel_tol must be a finite fraction >= 0, got -0.01"),
    (dict(smooth_rel_tol=np.nan), r"smooth_rel_tol must be a finite fraction >= 0, got nan"),
])
def test_plan_motion_bad_input(panda, kw, match):
    args = dict(arm="arm", scene=chompjax.make_scene(boxes=[WALL]), q_start=Q_A, q_goal=Q_B)
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        chompjax.plan_motion(panda, args.pop("arm"), args.pop("scene"), args.pop("q_start"),
                             args.pop("q_goal"), **args)


def test_cli_motion_writes_outputs(tmp_path, panda, wall_plan):
    from chompjax.cli import main

    scene_yaml = tmp_path / "wall.yaml"
    scene_yaml.write_text(
        "world:\n  collision_objects:\n    - id: wall\n      primitives:\n"
        "        - {type: 1, dimensions: [0.2, 0.08, 0.4]}\n"
        "      primitive_poses:\n        - position: {x: 0.5, y: 0.0, z: 0.2}\n")
    out = tmp_path / "out"
    rc = main(["motion", "--urdf", URDF, "--arm", "panda_link0:panda_hand_tcp",
               "--scene", str(scene_yaml), "--start=" + ",".join(map(str, Q_A)),
               "--goal=" + ",".join(f"panda_joint{j + 1}={v}" for j, v in enumerate(Q_B)),
               "--out", str(out), "--seeds", "4", "--n", str(SMALL["n"]),
               "--max-iters", str(SMALL["max_iters"]), "--verify"])
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["collision_free"] and rep["mujoco_check"]["collision_free"]
    arr = np.load(out / "trajectory.npz")
    # the same problem as the wall_plan fixture (same starts and key): the same plan
    np.testing.assert_allclose(arr["q"], wall_plan[1].trajectory, atol=1e-9)
    csv = (out / "trajectory.csv").read_text().splitlines()
    assert csv[0] == "t," + ",".join(panda.joint_names("arm")) and len(csv) == SMALL["n"] + 3
    html = (out / "playback.html").read_text()
    assert "<title>chompjax motion</title>" in html and len(html) > 10000


def test_cli_motion_bad_arguments(tmp_path, capsys):
    from chompjax.cli import main

    rc = main(["motion", "--urdf", URDF, "--arm", "panda_link0", "--scene", "x.yaml",
               "--start", "0", "--goal", "0", "--out", str(tmp_path)])
    assert rc == 2 and "--arm must be BASE_LINK:TIP_LINK" in capsys.readouterr().err
    rc = main(["motion", "--urdf", URDF, "--arm", "panda_link0:panda_hand_tcp",
               "--scene", "x.yaml", "--start", "0,1", "--goal", "0", "--out", str(tmp_path)])
    assert rc == 2 and "--start has 2 values; the arm has 7 joints" in capsys.readouterr().err


def test_robot_state_joints_the_robot_lacks_are_ignored_and_reported(panda, wall_plan):
    scene, plan = wall_plan
    state = {"panda_finger_joint1": 0.03, "head_pan": 0.2, "virtual_thing": 1.0}
    known, ignored = motion.split_robot_state(panda, state)
    assert known == {"panda_finger_joint1": 0.03}
    assert ignored == ("head_pan", "virtual_thing")
    chk = mujoco_check(panda, "arm", scene, plan.trajectory, joint_positions=state)
    assert chk.ignored_joints == ("head_pan", "virtual_thing")
    with pytest.raises(ValueError, match=r"joint_positions\['head_pan'\] must be a number"):
        motion.split_robot_state(panda, {"head_pan": "up"})


def test_state_validity_agrees_with_the_trajectory_check(panda):
    from chompjax.verify import state_validity

    scene = chompjax.make_scene(boxes=[WALL])
    valid = state_validity(panda, "arm", scene)
    line = np.linspace(Q_A, Q_B, 25)
    per_state = [valid(q) for q in line]
    assert per_state[0] and per_state[-1] and not all(per_state)
    for q, ok in zip(line, per_state):
        assert ok == mujoco_check(panda, "arm", scene, q[None], factor=1).collision_free
    # the sphere model's validity: the spheres cover the links, so a state the spheres
    # call free is free on the meshes too
    from chompjax.functional import MotionProblem
    from chompjax.ompl_seed import sphere_validity

    chain = panda.chain("arm")
    spheres = sphere_validity(MotionProblem(chain, motion.pad_scene(scene), Q_A, Q_B))
    by_spheres = [spheres(q) for q in line]
    assert by_spheres[0] and by_spheres[-1] and not all(by_spheres)
    assert all(m for s, m in zip(by_spheres, per_state) if s)


def test_rrt_connect_finds_a_valid_path_in_a_plane():
    from chompjax.ompl_seed import path_waypoints, rrt_connect

    def valid(q):   # a wall x in [-0.2, 0.2], |y| < 0.8, in the square [-1, 1]^2
        return not (abs(q[0]) < 0.2 and abs(q[1]) < 0.8)

    path = rrt_connect(valid, [-1, -1], [1, 1], [-0.9, 0.0], [0.9, 0.0], time_limit=2.0)
    assert path is not None
    np.testing.assert_allclose(path[0], [-0.9, 0.0])
    np.testing.assert_allclose(path[-1], [0.9, 0.0])
    dense = path_waypoints(path, 400)
    assert all(valid(q) for q in dense) and dense.shape == (400, 2)
    # few waypoints keep the path's corners (equal spacing by length alone cuts them)
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [3.0, 1.0]])
    few = path_waypoints(corner, 6)
    assert any(np.allclose(q, [1.0, 0.0]) for q in few)
    assert any(np.allclose(q, [1.0, 1.0]) for q in few)
    assert np.all(np.diff(np.r_[0.0, np.cumsum(np.abs(np.diff(
        np.vstack([corner[:1], few, corner[-1:]]), axis=0)).sum(1))]) > 0)
    assert not any(0.0 < q[0] < 1.0 and q[1] > 0.0 for q in few)   # no corner cut
    with pytest.raises(ValueError, match="lower < upper"):
        rrt_connect(valid, [1, -1], [-1, 1], [0, 0], [0, 0])
    with pytest.raises(ValueError, match="time_limit"):
        rrt_connect(valid, [-1, -1], [1, 1], [0.9, 0], [-0.9, 0], time_limit=0.0)
    with pytest.raises(ValueError, match="step_range"):
        rrt_connect(valid, [-1, -1], [1, 1], [0.9, 0], [-0.9, 0], step_range=-1.0)
    # the trees grow edges of at most step_range (OMPL's default here: 0.2 x 2.83 = 0.57)
    raw = rrt_connect(lambda q: True, [-1, -1], [1, 1], [-0.9, 0.0], [0.9, 0.0],
                      simplify=False, step_range=0.05)
    assert np.linalg.norm(np.diff(raw, axis=0), axis=1).max() <= 0.05 + 1e-9
    assert len(raw) >= 37


def test_arm_by_arm_moves_one_arm_at_a_time_in_the_order_that_works():
    """Two one-joint "arms" x and y in [0, 1]^2: x cannot pass 0.4-0.6 while y < 0.5, so
    x first fails and y first (the reversed order) succeeds; the path moves one joint
    at a time, every vertex valid. With x blocked whatever y is, None."""
    from chompjax.ompl_seed import arm_by_arm

    def full(q):
        return not (0.4 < q[0] < 0.6 and q[1] < 0.5)

    def valid_for(i, q):
        def valid(qi):
            s = np.array(q, float)
            s[[i]] = qi
            return full(s)
        return valid

    blocks = [np.array([0]), np.array([1])]
    path = arm_by_arm(valid_for, blocks, [0, 0], [1, 1], [0.1, 0.1], [0.9, 0.9],
                      time_limit=0.5)
    assert path is not None
    np.testing.assert_allclose(path[[0, -1]], [[0.1, 0.1], [0.9, 0.9]])
    moved = np.abs(np.diff(path, axis=0)) > 0
    assert np.all(moved.sum(1) <= 1)                   # one joint per segment
    first = np.flatnonzero(moved.any(1))[0]
    assert moved[first, 1] and not moved[first, 0]    # y first
    dense = np.concatenate([np.linspace(a, b, 50) for a, b in zip(path[:-1], path[1:])])
    assert all(full(q) for q in dense)
    wall = lambda i, q: (lambda qi: not (i == 0 and 0.4 < qi[0] < 0.6))
    assert arm_by_arm(wall, blocks, [0, 0], [1, 1], [0.1, 0.1], [0.9, 0.9],
                      time_limit=0.2) is None


def test_dense_path_mends_an_edge_that_crosses_a_thin_wall():
    """A 2 cm wall at x = 0.5 (y < 0.8) that an edge from (0, 0.5) to (1, 0.5) crosses
    between checks 5 cm apart: the mended path keeps the ends, goes round the wall and is
    valid at 2 mm steps;
    with the wall across the whole square it cannot be mended (None)."""
    from chompjax.ompl_seed import dense_path

    thin = lambda q: not (abs(q[0] - 0.5) < 0.01 and q[1] < 0.8)
    path = np.array([[0.0, 0.5], [0.45, 0.5], [1.0, 0.5]])
    assert all(thin(q) for q in path)
    out = dense_path(thin, path, [0, 0], [1, 1], step=0.002, time_limit=1.0)
    assert out is not None
    np.testing.assert_allclose(out[[0, -1]], path[[0, -1]])
    def samples(p):   # every edge at steps of at most 2 mm
        return np.concatenate([np.linspace(a, b, int(np.ceil(np.linalg.norm(b - a) / 0.002))
                                           + 1) for a, b in zip(p[:-1], p[1:])])

    assert not all(thin(q) for q in samples(path))
    assert all(thin(q) for q in samples(out)) and out[:, 1].max() > 0.8
    full = lambda q: not abs(q[0] - 0.5) < 0.01
    assert dense_path(full, path, [0, 0], [1, 1], step=0.002, time_limit=0.2) is None


def test_fewer_vertices_skips_what_it_can_and_keeps_the_corner_round_a_wall():
    """Collinear vertices in free space go; round the thin wall the corner above it stays,
    and the result is still valid at 2 mm steps."""
    from chompjax.ompl_seed import _edge_valid, fewer_vertices

    line = np.linspace([0.0, 0.0], [1.0, 1.0], 9)
    np.testing.assert_allclose(fewer_vertices(lambda q: True, line, 0.002), line[[0, -1]])
    thin = lambda q: not (abs(q[0] - 0.5) < 0.01 and q[1] < 0.8)
    path = np.array([[0.0, 0.5], [0.2, 0.7], [0.5, 0.85], [0.8, 0.7], [1.0, 0.5]])
    out = fewer_vertices(thin, path, 0.002)
    np.testing.assert_allclose(out[[0, -1]], path[[0, -1]])
    assert 3 <= len(out) < len(path) and any(np.allclose(q, [0.5, 0.85]) for q in out)
    assert all(_edge_valid(thin, a, b, 0.002) for a, b in zip(out[:-1], out[1:]))


def test_default_params_give_each_arm_its_waypoints():
    assert motion.default_params().n == motion.N_PER_ARM
    assert motion.default_params(2).n == 2 * motion.N_PER_ARM
    assert motion.default_params(2, n=10).n == 10
    with pytest.raises(ValueError, match="arms must be an integer >= 1, got 0"):
        motion.default_params(0)


def test_plan_motion_with_an_ompl_start(panda):
    scene = chompjax.make_scene(boxes=[WALL])
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B,
                                params=motion.default_params(**SMALL), seeds=4,
                                ompl_time=1.0)
    assert plan.ompl_found is True
    chk = mujoco_check(panda, "arm", scene, plan.trajectory, factor=10)
    assert plan.collision_free and chk.collision_free, (plan, chk)
    with pytest.raises(ValueError, match="ompl_time"):
        chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, ompl_time=-1.0)


def test_retreat_configs_back_the_grasp_frame_out(panda):
    """The retreat configurations put the grasp frame where they say (IK checked by
    forward kinematics), keep its rotation, and the polyline start passes through them."""
    from chompjax.kinematics import grasp_frame
    from chompjax.retreat import DISTANCES, polyline, retreat_configs

    chain = panda.chain("arm")
    scene = chompjax.make_scene(boxes=[WALL])
    qs, clear = retreat_configs(chain, scene, Q_B, panda.approach_axis, jax.random.PRNGKey(0))
    assert qs.shape == (2 * len(DISTANCES), 7) and np.all(np.diff(clear) <= 0)
    pos, rot = (np.asarray(a) for a in grasp_frame(chain, Q_B))
    back = -rot @ np.asarray(panda.approach_axis)
    want = [pos + d * u for u in (back, np.array([0.0, 0.0, 1.0])) for d in DISTANCES]
    got_pos, got_rot = (np.asarray(a) for a in grasp_frame(chain, qs))
    ok = np.isfinite(clear)
    assert ok.sum() >= 3
    # each solved retreat is one of the targets, within the IK tolerance, same rotation
    err = np.linalg.norm(got_pos[ok][:, None] - np.asarray(want)[None], axis=-1).min(axis=1)
    assert np.all(err < 3e-3), err
    assert np.all(np.abs(got_rot[ok] - rot).max(axis=(1, 2)) < 0.06)
    lo, hi = panda.joint_limits("arm")
    assert np.all(qs >= lo - 1e-9) and np.all(qs <= hi + 1e-9)
    path = polyline([Q_A, qs[0], Q_B], 23, times=[0.0, 0.5, 1.0])
    np.testing.assert_allclose(path[11], qs[0], atol=1e-12)      # s = 12/24 = 0.5
    assert path.shape == (23, 7)


def test_sphere_fit_option_tightens_the_spheres():
    """load_robot(sphere_fit=...): a smaller excess bound for the arm links gives more,
    tighter spheres (the coverage report says how far they reach beyond the links)."""
    from chompjax.spheres import SphereFitParams

    default = chompjax.load_robot(URDF, arms=ARMS)
    tight = chompjax.load_robot(URDF, arms=ARMS, sphere_fit=SphereFitParams(
        excess=(("gripper", 5e-3, 0.3, 8e-3), ("arm", 10e-3, 0.3, 15e-3),
                ("body", 40e-3, 0.5, 80e-3))))
    assert len(tight.chain("arm").sphere_radii) > len(default.chain("arm").sphere_radii)
    link = "panda_link4"
    assert tight.coverage[link]["excess"] < default.coverage[link]["excess"]
    assert tight.coverage[link]["excess"] <= 0.0155
    with pytest.raises(ValueError, match="sphere_fit must be"):
        chompjax.load_robot(URDF, arms=ARMS, sphere_fit={"excess": 0.01})


def test_mesh_verdict_with_an_allowed_collision_matrix(panda, monkeypatch):
    """With an allowed-collision matrix the verdict is MuJoCo's on the meshes at 10x
    (``mesh_free``): on the wall problem the returned path is clear there, also at 20x.
    With a stand-in check that rejects every trajectory of the first round and the
    first of the second, the search runs a second round and returns that round's
    second start in the check's order. With an OMPL start whose path the check clears,
    CHOMP runs from it alone and the path is returned (seed -1) where the check rejects
    CHOMP's trajectory; rejecting all, the rounds run as before and the verdict is
    false."""
    scene = chompjax.make_scene(boxes=[WALL])
    small = motion.default_params(**SMALL)
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, params=small, seeds=4,
                                allowed_collision=[])
    assert plan.mesh_free is True and plan.collision_free
    assert mujoco_check(panda, "arm", scene, plan.trajectory, factor=20).collision_free
    off = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, params=small, seeds=4,
                               allowed_collision=[], mesh_check=False)
    assert off.mesh_free is None
    # a goal in contact on the meshes is refused, naming it (MoveIt: GOAL_IN_COLLISION)
    hand = np.asarray(panda.fk("arm", Q_B)[0])
    inside = chompjax.make_scene(boxes=[dict(centre=hand, half_extents=[0.05, 0.05, 0.05])])
    with pytest.raises(ValueError, match="q_goal is in contact on the URDF's collision "
                                         "meshes .*panda_"):
        chompjax.plan_motion(panda, "arm", inside, Q_A, Q_B, params=small, seeds=4,
                             allowed_collision=[])

    calls = []

    def fake(verdicts):
        def check(robot, arm, scene, traj, **kw):
            calls.append(np.asarray(traj))
            ok = verdicts(len(calls), np.asarray(traj))
            return MujocoCheck(ok, 0, 0, 0.0, 1, -1, ())
        return check

    monkeypatch.setattr(motion, "mujoco_check", fake(lambda k, t: k == 6))
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, params=small, seeds=8,
                                batch=4, allowed_collision=[])
    assert len(calls) == 6 and plan.seeds_run == 8 and plan.seed >= 4
    assert plan.collision_free and plan.mesh_free
    np.testing.assert_array_equal(plan.trajectory, calls[-1])

    # OMPL's path is checked first; clear, CHOMP runs from it alone, and where CHOMP's
    # trajectory is not clear the path is returned as it is (seed -1)
    calls.clear()
    monkeypatch.setattr(motion, "mujoco_check", fake(lambda k, t: k == 1))
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, params=small, seeds=4,
                                allowed_collision=[], ompl_time=1.0)
    assert len(calls) == 2 and plan.ompl_found and plan.seeds_run == 1
    assert plan.seed == -1 and plan.iterations == 0
    assert plan.collision_free and plan.mesh_free and np.isfinite(plan.objective)
    np.testing.assert_array_equal(plan.trajectory, calls[0])
    np.testing.assert_array_equal(plan.trajectory[[0, -1]], [Q_A, Q_B])
    calls.clear()
    monkeypatch.setattr(motion, "mujoco_check", fake(lambda k, t: k <= 2))
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, params=small, seeds=4,
                                allowed_collision=[], ompl_time=1.0)
    assert len(calls) == 2 and plan.seed == 0 and plan.iterations > 0
    np.testing.assert_array_equal(plan.trajectory, calls[1])
    # OMPL's path not clear: the rounds of starts as without it, none clear
    calls.clear()
    monkeypatch.setattr(motion, "mujoco_check", fake(lambda k, t: False))
    plan = chompjax.plan_motion(panda, "arm", scene, Q_A, Q_B, params=small, seeds=4,
                                allowed_collision=[], ompl_time=1.0)
    assert len(calls) == 5 and plan.seeds_run == 4
    assert not plan.collision_free and plan.mesh_free is False and plan.seed >= 0
