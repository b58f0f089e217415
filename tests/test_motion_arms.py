"""plan_motion with a MoveIt robot state and allowed-collision matrix, and with both arms
at once (one combined chain, arm-arm pairs in the cost and in the MuJoCo check)."""

import numpy as np
import pytest

import chompjax
from chompjax import motion
from chompjax.verify import mujoco_check

ARMS = ("left", "right")
# PR2 tool frame pointing down (tool x -> world -z)
DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
# within-arm pairs MoveIt's PR2 SRDF leaves out (upper arm and forearm touch at a bent elbow)
PR2_ALLOWED = [("l_forearm_link", "l_upper_arm_link"), ("r_forearm_link", "r_upper_arm_link")]


@pytest.fixture(scope="module")
def pr2():
    return chompjax.load_robot("pr2")


def test_combined_chain_is_both_arms(pr2):
    chain, names, bodies = motion.combined_chain(pr2, ARMS)
    assert names == pr2.joint_names("left") + pr2.joint_names("right")
    assert len(bodies) == len(chain.sphere_radii) == sum(len(pr2.chain(a).sphere_radii)
                                                          for a in ARMS)
    rng = np.random.default_rng(0)
    ql, qr = (np.clip(rng.normal(0, 1, 7), *pr2.joint_limits(a)) for a in ARMS)
    got = np.asarray(chompjax.kinematics.sphere_centres(chain, np.r_[ql, qr]))
    want = np.concatenate([np.asarray(pr2.spheres("left", ql)[0]),
                           np.asarray(pr2.spheres("right", qr)[0])])
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_robot_state_moves_the_torso(pr2):
    moved = motion.robot_at(pr2, {"torso_lift_joint": 0.25, "l_shoulder_pan_joint": 1.0})
    dz = np.asarray(moved.chain("left").base_pos) - np.asarray(pr2.chain("left").base_pos)
    np.testing.assert_allclose(dz, [0, 0, 0.10], atol=1e-9)       # 0.15 -> 0.25 m
    assert motion.robot_at(pr2, {"torso_lift_joint": 0.15}) is pr2  # nothing changes
    # a joint the robot does not have is ignored (as MoveIt does) and reported
    assert motion.robot_at(pr2, {"elbow": 0.1}) is pr2
    assert motion.split_robot_state(pr2, {"elbow": 0.1}) == ({}, ("elbow",))
    with pytest.raises(ValueError, match=r"torso_lift_joint = 0.9 is outside its limits"):
        motion.robot_at(pr2, {"torso_lift_joint": 0.9})
    with pytest.raises(ValueError, match=r"joint_positions\['x'\] must be a number"):
        motion.robot_at(pr2, {"x": "up"})


def test_allowed_collision_pairs(pr2):
    chain = pr2.chain("left")
    q = pr2.home("left")
    bodies = np.asarray(pr2.sphere_bodies["left"])
    allowed = frozenset({frozenset(("l_gripper_palm_link", "l_upper_arm_link"))})
    pairs = motion._self_pairs(pr2, "left", chain, (q,), allowed)
    got = {frozenset((bodies[i], bodies[j])) for i, j in pairs}
    assert frozenset(("l_gripper_palm_link", "l_upper_arm_link")) not in got
    assert frozenset(("l_gripper_palm_link", "l_shoulder_pan_link")) in got
    with pytest.raises(ValueError, match="allowed_collision must hold pairs of link names"):
        motion._allowed_set([("a", "b", "c")])


def test_mujoco_check_counts_arm_arm_contact(pr2):
    scene = chompjax.make_scene(spheres=[dict(centre=[5, 5, 5], radius=0.1)])
    # both grippers at the same point in front of the robot: the hands collide
    p = np.array([0.6, 0.0, 0.8])
    q = np.r_[np.asarray(pr2.ik("left", p, DOWN).q), np.asarray(pr2.ik("right", p, DOWN).q)]
    chk = mujoco_check(pr2, ARMS, scene, q[None], factor=1,
                                     allowed_collision=PR2_ALLOWED)
    assert not chk.collision_free and chk.self_samples == 1
    assert any(b.startswith("l_") for b in chk.bodies) and any(b.startswith("r_")
                                                              for b in chk.bodies)
    with pytest.raises(ValueError, match=r"traj must have shape \(T, 14\)"):
        mujoco_check(pr2, ARMS, scene, q[None, :7])


def _both(robot, starts, goals, rot):
    qa, qb = [], []
    for arm in ARMS:
        s = robot.ik(arm, np.asarray(starts[arm]), rot, n_seeds=32)
        g = robot.ik(arm, np.asarray(goals[arm]), rot, q_seed=np.asarray(s.q), n_seeds=32)
        assert bool(s.success) and bool(g.success), arm
        qa.append(np.asarray(s.q))
        qb.append(np.asarray(g.q))
    return np.concatenate(qa), np.concatenate(qb)


def test_plan_both_arms_of_pr2_round_a_box(pr2):
    # both grippers move forward past a thin wall between them
    qa, qb = _both(pr2, {"left": [0.45, 0.25, 0.72], "right": [0.45, -0.25, 0.72]},
                   {"left": [0.70, 0.12, 0.72], "right": [0.70, -0.12, 0.72]}, DOWN)
    scene = chompjax.make_scene(boxes=[dict(centre=[0.63, 0.0, 0.75],
                                            half_extents=[0.11, 0.025, 0.2])])
    plan = chompjax.plan_motion(pr2, ARMS, scene, qa, qb, seeds=4,
                                params=motion.default_params(n=12, max_iters=40))
    assert plan.trajectory.shape == (14, 14) and plan.arms == ARMS
    assert plan.joint_names == pr2.joint_names("left") + pr2.joint_names("right")
    chk = mujoco_check(pr2, ARMS, scene, plan.trajectory, factor=5,
                                     allowed_collision=PR2_ALLOWED)
    assert plan.collision_free and chk.collision_free, (plan.fine_clearance, chk)


def test_state_validity_prunes_only_pairs_that_never_count(pr2):
    """The checker's MuJoCo model leaves out the body pairs no contact of which can count
    (allowed, or not moved relative to each other): at random states of both arms beside
    a box its verdict equals the one from every contact of the full model."""
    from chompjax import verify

    scene = chompjax.make_scene(boxes=[dict(centre=[0.6, 0.0, 0.7], rotation=np.eye(3),
                                            half_extents=[0.1, 0.1, 0.1])])
    ck = verify._checker(pr2, ARMS, scene, None, PR2_ALLOWED)
    full, _ = verify.collision_model(pr2, scene)
    assert ck.model is not full and ck.model.nexclude > 0 and full.nexclude == 0
    valid = verify.state_validity(pr2, ARMS, scene, allowed_collision=PR2_ALLOWED)
    lo = np.concatenate([np.maximum(pr2.joint_limits(a)[0], -np.pi) for a in ARMS])
    hi = np.concatenate([np.minimum(pr2.joint_limits(a)[1], np.pi) for a in ARMS])
    d = chompjax.verify.mujoco.MjData(full)
    got, want = [], []
    for q in np.random.default_rng(0).uniform(lo, hi, size=(200, len(lo))):
        d.qpos[:] = ck.base
        d.qpos[ck.adr] = q
        chompjax.verify.mujoco.mj_kinematics(full, d)
        chompjax.verify.mujoco.mj_collision(full, d)
        g = d.contact.geom[: d.ncon][d.contact.dist[: d.ncon] < 0]
        want.append(not np.any(ck.counts[g[:, 0], g[:, 1]] > 0))
        got.append(valid(q))
    assert got == want
    assert 0 < sum(want) < len(want)          # both verdicts occur


MBM = __import__("pathlib").Path(__file__).parent / "data" / "mbm_baxter"


def test_motionbenchmaker_baxter_both_arms_problem():
    """One MotionBenchMaker problem as shipped (bookshelf_tall_both_arms_easy, problem 3;
    tests/data/mbm_baxter): MBM's URDF, SRDF, scene and start state through the public
    API, the OMPL start moving one arm at a time: the plan is called collision-free on
    the meshes, MuJoCo finds no contact at 10x on the URDF's collision geometry with the
    SRDF's pairs allowed, it stays within the joint limits, it ends at the request's
    goal, and the joints the URDF lacks (head_pan, the fingers) are reported."""
    from chompjax import moveit

    arms = {"left_arm": ("left_arm_mount", "left_gripper"),
            "right_arm": ("right_arm_mount", "right_gripper")}
    rb = chompjax.load_robot(str(MBM / "baxter.urdf"), arms=arms, package_dirs=[str(MBM)])
    acm = moveit.srdf_allowed_collisions(str(MBM / "baxter.srdf"))
    ps = chompjax.planning_scene_from_moveit(str(MBM / "scene0003.yaml"))
    rq = moveit.motion_request_from_moveit(str(MBM / "request0003.yaml"))
    both = ("left_arm", "right_arm")
    names = [j for a in both for j in rb.joint_names(a)]
    qa, qb = rq.joints(names, "start"), rq.joints(names)
    state, allowed = {**ps.joint_positions, **rq.start}, acm | ps.allowed_collision
    # 20 CHOMP iterations, not default_params' 80, for the suite's time: from OMPL's path
    # clear on the meshes plan_motion returns CHOMP's trajectory where that is clear, else
    # the path (bench_motion.py --mbm runs the defaults on 60 such problems)
    plan = chompjax.plan_motion(rb, both, ps.scene, qa, qb, joint_positions=state,
                                allowed_collision=allowed, ompl_time=3.0,
                                params=motion.default_params(arms=2, max_iters=20))
    assert plan.ompl_found and plan.collision_free and plan.mesh_free
    assert {"head_pan", "l_gripper_l_finger_joint"} <= set(plan.ignored_joints)
    np.testing.assert_allclose(plan.trajectory[[0, -1]], [qa, qb], atol=1e-9)
    chain, _, _ = motion.combined_chain(rb, both)
    assert np.all(plan.trajectory >= np.asarray(chain.lower) - 1e-9)
    assert np.all(plan.trajectory <= np.asarray(chain.upper) + 1e-9)
    chk = mujoco_check(rb, both, ps.scene, plan.trajectory, factor=10,
                       joint_positions=state, allowed_collision=allowed)
    assert chk.collision_free, chk
