"""Kinematics against two independent oracles: pytorch-kinematics and MuJoCo."""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from jax.test_util import check_grads

import chompjax
from chompjax import robots as rb
from chompjax.kinematics import link_frames, load_robot

N_CONFIGS = 50
# targets per batched IK test (one shape: each IK batch shape is a compile, 3.5-5.7 s)
IK_BATCH = 100
PANDA = ("panda", "panda_description/urdf/panda.urdf", {"arm": ("panda_link0", "panda_hand_tcp")})


def _random_q(robot, arm, n, seed=0):
    lo, hi = robot.joint_limits(arm)
    lo = np.where(np.isfinite(lo), lo, -np.pi)
    hi = np.where(np.isfinite(hi), hi, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, len(lo)))


def _robot(name):
    if name == "panda":
        return load_robot(os.path.join(rb.robots_root(), PANDA[1]), arms=PANDA[2])
    return load_robot(name)


ROBOT_ARMS = [("pr2", "left"), ("pr2", "right"), ("baxter", "left"), ("baxter", "right"),
              ("panda", "arm")]


@pytest.fixture(scope="module")
def robots():
    return {name: _robot(name) for name in ("pr2", "baxter", "panda")}


def _pk_chain(robot, arm):
    import pytorch_kinematics as pk
    import torch
    from pytorch_kinematics.urdf_parser_py.xml_reflection import core

    core.on_error = lambda m: None
    text = rb.read_urdf(robot.urdf_path)
    root = mujoco.MjModel.from_xml_string(robot.mjcf_urdf).body(1).name
    tip = robot.link_names(arm)[-1]
    chain = pk.build_serial_chain_from_urdf(text.encode(), tip, root)
    return chain.to(dtype=torch.float64), torch


@pytest.mark.parametrize("name,arm", ROBOT_ARMS)
def test_fk_matches_pytorch_kinematics(robots, name, arm):
    robot = robots[name]
    chain, torch = _pk_chain(robot, arm)
    q = _random_q(robot, arm, N_CONFIGS, seed=1)
    pk_names = chain.get_joint_parameter_names()
    full = np.zeros((N_CONFIGS, len(pk_names)))
    for j, jn in enumerate(pk_names):
        if jn in robot.joint_names(arm):
            full[:, j] = q[:, robot.joint_names(arm).index(jn)]
        else:
            full[:, j] = robot.fixed_joints.get(jn, 0.0)
    m = chain.forward_kinematics(torch.tensor(full)).get_matrix().numpy()
    p, r = robot.fk(arm, q)
    # pytorch-kinematics parses URDF angles in float32: agreement ~1e-7 at best
    np.testing.assert_allclose(np.asarray(p), m[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(np.asarray(r), m[:, :3, :3], atol=1e-6)


@pytest.mark.parametrize("name,arm", ROBOT_ARMS)
def test_fk_every_link_matches_mujoco(robots, name, arm):
    robot = robots[name]
    model = robot.mj_model()
    data = mujoco.MjData(model)
    q = _random_q(robot, arm, N_CONFIGS, seed=2)
    rots, poss = robot.link_frames(arm, q)
    ids = [model.body(n).id for n in robot.link_names(arm)]
    for i in range(N_CONFIGS):
        data.qpos[:] = 0.0
        for jn, v in robot.fixed_joints.items():
            data.qpos[model.jnt_qposadr[model.joint(jn).id]] = v
        for jn, v in zip(robot.joint_names(arm), q[i]):
            data.qpos[model.jnt_qposadr[model.joint(jn).id]] = v
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(np.asarray(poss[i]), data.xpos[ids], atol=1e-9)
        np.testing.assert_allclose(
            np.asarray(rots[i]), data.xmat[ids].reshape(-1, 3, 3), atol=1e-9
        )


def test_fk_jacobian_matches_finite_differences(robots):
    robot = robots["pr2"]
    chain = robot.chain("left")
    q = jnp.asarray(_random_q(robot, "left", 1, seed=3)[0])
    # jitted: check_grads then evaluates compiled derivative programs (7.8 s against
    # 11.9 s for the order-2 check, 2.3 s against 5.5 s for the spheres', measured)
    f = jax.jit(lambda q: chompjax.kinematics.grasp_frame(chain, q)[0])
    jac = jax.jacfwd(f)(q)
    h = 1e-6
    num = np.stack([(f(q + h * e) - f(q - h * e)) / (2 * h) for e in jnp.eye(7)], axis=1)
    np.testing.assert_allclose(np.asarray(jac), num, atol=1e-7)
    np.testing.assert_allclose(np.asarray(jax.jacrev(f)(q)), np.asarray(jac), atol=1e-12)
    check_grads(f, (q,), order=2, modes=("fwd", "rev"))
    check_grads(jax.jit(lambda q: chompjax.kinematics.sphere_centres(chain, q)), (q,), order=1)


@pytest.mark.parametrize("shape", [(), (1,), (4, 3)])
def test_batch_shapes_equal_loop(robots, shape):
    robot = robots["baxter"]
    n = int(np.prod(shape)) if shape else 1
    q = _random_q(robot, "left", n, seed=4).reshape(shape + (7,))
    p, r = robot.fk("left", q)
    c, rad = robot.spheres("left", q)
    assert p.shape == shape + (3,) and r.shape == shape + (3, 3)
    assert c.shape == shape + (len(rad), 3)
    flat = q.reshape(-1, 7)
    for i, qi in enumerate(flat):
        pi, ri = robot.fk("left", qi)
        np.testing.assert_allclose(np.asarray(p).reshape(-1, 3)[i], pi, atol=1e-12)
        np.testing.assert_allclose(np.asarray(r).reshape(-1, 3, 3)[i], ri, atol=1e-12)
        ci, _ = robot.spheres("left", qi)
        np.testing.assert_allclose(np.asarray(c).reshape(-1, len(rad), 3)[i], ci, atol=1e-12)


def test_float32_and_jit_vmap(robots):
    robot = robots["pr2"]
    chain = robot.chain("right")
    q = _random_q(robot, "right", 16, seed=5)
    f = jax.jit(jax.vmap(lambda q: chompjax.kinematics.grasp_frame(chain, q)))
    p32, _ = f(jnp.asarray(q, jnp.float32))
    p64, _ = f(jnp.asarray(q))
    assert p32.dtype == jnp.float32 and p64.dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(p32), np.asarray(p64), atol=1e-5)


def test_continuous_joints_unlimited_and_limits_from_urdf(robots):
    pr2 = robots["pr2"]
    lo, hi = pr2.joint_limits("left")
    names = pr2.joint_names("left")
    for jn in ("l_forearm_roll_joint", "l_wrist_roll_joint"):
        assert np.isneginf(lo[names.index(jn)]) and np.isposinf(hi[names.index(jn)])
    i = names.index("l_elbow_flex_joint")
    assert lo[i] == pytest.approx(-2.3213, abs=1e-3) and hi[i] == pytest.approx(0.0)
    assert robots["baxter"].joint_names("right")[0] == "right_s0"
    assert robots["baxter"].link_names("left")[-1] == "left_gripper"


def test_pr2_torso_height_moves_arms():
    low = load_robot("pr2", torso_height=0.05)
    high = load_robot("pr2", torso_height=0.25)
    q = low.home("left")
    dz = np.asarray(high.fk("left", q)[0] - low.fk("left", q)[0])
    np.testing.assert_allclose(dz, [0, 0, 0.2], atol=1e-12)


@pytest.mark.parametrize("name,arm", [("pr2", "left"), ("baxter", "right")])
def test_spheres_cover_collision_geometry(robots, name, arm):
    """The fit's own report (the independent check is tests/test_spheres.py)."""
    robot = robots[name]
    assert len(robot.chain(arm).sphere_radii) > 10
    bodies = set(robot.sphere_bodies[arm])
    assert len(robot.sphere_bodies[arm]) == len(robot.chain(arm).sphere_radii)
    assert max(robot.coverage[b]["frac_out"] for b in bodies) <= 0.01
    assert len(robot.fixed_sphere_radii) > 3


@pytest.mark.parametrize("name,arm", [("pr2", "left"), ("pr2", "right"), ("baxter", "left"),
                                      ("baxter", "right")])
def test_ik_solves_random_reachable_targets(robots, name, arm):
    robot = robots[name]
    # IK_BATCH targets, as test_ik_targets_near_joint_limits: one compiled IK for both
    q_true = _random_q(robot, arm, IK_BATCH, seed=7)
    p, r = robot.fk(arm, q_true)
    # seed from a perturbed configuration (as the planner does from the current one)
    seed = q_true + np.random.default_rng(8).normal(0, 0.3, q_true.shape)
    lo, hi = robot.joint_limits(arm)
    seed = np.clip(seed, lo, hi)
    sol = robot.ik(arm, p, r, q_seed=seed)
    assert np.mean(np.asarray(sol.success)) >= 0.99
    ok = np.asarray(sol.success)
    assert np.all(np.asarray(sol.pos_error)[ok] <= 1e-3)
    assert np.all(np.asarray(sol.rot_error)[ok] <= np.deg2rad(1.0))
    qs = np.asarray(sol.q)
    assert np.all((qs >= lo - 1e-12) & (qs <= hi + 1e-12))
    p2, r2 = robot.fk(arm, qs)
    assert np.all(np.linalg.norm(np.asarray(p2) - np.asarray(p), axis=-1)[ok] <= 1e-3)


def test_ik_position_only_from_home(robots):
    robot = robots["pr2"]
    q_true = _random_q(robot, "left", 50, seed=9)
    p, _ = robot.fk("left", q_true)
    sol = robot.ik("left", p, n_seeds=16)
    assert np.mean(np.asarray(sol.success)) >= 0.96
    assert np.all(np.asarray(sol.rot_error) == 0.0)


def test_bad_input_errors(robots, tmp_path):
    with pytest.raises(ValueError, match="unknown robot 'hal9000'"):
        load_robot("hal9000")
    with pytest.raises(FileNotFoundError, match="nope.urdf"):
        load_robot(str(tmp_path / "nope.urdf"), arms={"a": ("x", "y")})
    panda = os.path.join(rb.robots_root(), PANDA[1])
    with pytest.raises(ValueError, match="unknown tip link 'panda_link99'"):
        load_robot(panda, arms={"arm": ("panda_link0", "panda_link99")})
    with pytest.raises(ValueError, match="arms="):
        load_robot(panda)
    robot = robots["pr2"]
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 7\).*\(5,\)"):
        robot.fk("left", np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        robot.fk("left", np.array([0, 0, np.nan, 0, 0, 0, 0.0]))
    with pytest.raises(ValueError, match="unknown arm 'middle'"):
        robot.fk("middle", np.zeros(7))
    with pytest.raises(ValueError, match="outside its limits"):
        load_robot("pr2", torso_height=1.0)


def test_link_frames_jit(robots):
    chain = robots["baxter"].chain("left")
    rots, poss = jax.jit(link_frames)(chain, jnp.zeros(7))
    assert rots.shape == (len(robots["baxter"].link_names("left")), 3, 3)
    np.testing.assert_allclose(np.asarray(rots @ jnp.swapaxes(rots, -1, -2)),
                               np.broadcast_to(np.eye(3), rots.shape), atol=1e-12)


def test_mirrored_arms_share_one_compiled_function(robots):
    # PR2's arms differ only in constants: the same treedef, one compile for both
    pr2 = robots["pr2"]
    left = jax.tree_util.tree_structure(pr2.chain("left"))
    assert left == jax.tree_util.tree_structure(pr2.chain("right"))


def test_kinematic_chain_drops_the_spheres_and_nothing_else(robots):
    # Baxter's arms have different sphere fits (and so chains of different shapes); their
    # kinematic chains have one signature, so IK and FK compile once for both arms
    from chompjax.kinematics import grasp_frame, kinematic_chain, solve_ik

    bx = robots["baxter"]
    kl, kr = (kinematic_chain(bx.chain(a)) for a in ("left", "right"))
    assert bx.chain("left").sphere_centres.shape != bx.chain("right").sphere_centres.shape
    assert jax.tree_util.tree_structure(kl) == jax.tree_util.tree_structure(kr)
    assert [a.shape for a in jax.tree_util.tree_leaves(kl)] == \
        [a.shape for a in jax.tree_util.tree_leaves(kr)]
    assert kl.sphere_centres.shape == (0, 3) and kinematic_chain(kl) is kl
    # the robot keeps each arm's kinematic chain: the same leaves, made once
    kept = bx._kinematic_chains["left"]
    assert kept is bx._kinematic_chains["left"]
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree_util.tree_leaves(kept),
                                                    jax.tree_util.tree_leaves(kl)))
    # the same IK answer from the chain with and without its spheres
    c = bx.chain("right")
    p, r = bx.fk("right", bx.home("right") + 0.1)
    key = jax.random.PRNGKey(3)
    full = solve_ik(c, p[None], r[None], jnp.asarray(bx.home("right")), key, full_pose=True)
    kin = solve_ik(kinematic_chain(c), p[None], r[None], jnp.asarray(bx.home("right")), key,
                   full_pose=True)
    np.testing.assert_array_equal(np.asarray(full.q), np.asarray(kin.q))
    assert bool(kin.success[0])
    np.testing.assert_array_equal(np.asarray(bx.fk("right", full.q[0])[0]),
                                  np.asarray(grasp_frame(c, full.q[0])[0]))


@pytest.mark.parametrize("name,arm", [("pr2", "left"), ("baxter", "right"), ("panda", "arm")])
def test_grasp_jacobian_matches_autodiff(robots, name, arm):
    """The analytic geometric Jacobian used by IK equals jacfwd of FK: linear rows are
    d p / d q, angular rows are vee(dR/dq R^T)."""
    from chompjax.kinematics import grasp_frame, grasp_jacobian, link_transforms

    robot = robots[name]
    chain = robot.chain(arm)
    q = jnp.asarray(_random_q(robot, arm, 5, seed=3))
    jac = np.asarray(grasp_jacobian(chain, link_transforms(chain, q)))
    for i in range(q.shape[0]):
        dp = np.asarray(jax.jacfwd(lambda x: grasp_frame(chain, x)[0])(q[i]))      # (3, n)
        dr = np.asarray(jax.jacfwd(lambda x: grasp_frame(chain, x)[1])(q[i]))      # (3, 3, n)
        r = np.asarray(grasp_frame(chain, q[i])[1])
        w = np.einsum("ijk,lj->ilk", dr, r)                                         # dR R^T
        omega = np.stack([w[2, 1], w[0, 2], w[1, 0]])
        np.testing.assert_allclose(jac[i, :3], dp, atol=1e-12)
        np.testing.assert_allclose(jac[i, 3:], omega, atol=1e-12)


def test_rotation_log_roundtrip_and_nan_free():
    from chompjax.kinematics import rotation_log

    rng = np.random.default_rng(0)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, np.pi * 0.999, 200)
    k = np.zeros((200, 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
    k = k - np.swapaxes(k, 1, 2)
    r = (np.eye(3) + np.sin(angles)[:, None, None] * k
         + (1 - np.cos(angles))[:, None, None] * k @ k)
    np.testing.assert_allclose(np.asarray(rotation_log(jnp.asarray(r))),
                               axes * angles[:, None], atol=1e-9)
    # identity and an exact half turn: finite values and derivatives
    half = np.diag([1.0, -1.0, -1.0])
    for m in (np.eye(3), half):
        v = rotation_log(jnp.asarray(m))
        g = jax.jacfwd(rotation_log)(jnp.asarray(m))
        assert np.all(np.isfinite(np.asarray(v))) and np.all(np.isfinite(np.asarray(g)))


def test_batched_cholesky_solve_matches_numpy():
    from chompjax.kinematics import _cholesky_solve

    rng = np.random.default_rng(1)
    a = rng.normal(size=(50, 6, 9))
    m = a @ np.swapaxes(a, 1, 2) + 1e-3 * np.eye(6)
    b = rng.normal(size=(50, 6))
    x = _cholesky_solve([[jnp.asarray(m[:, i, j]) for j in range(6)] for i in range(6)],
                        [jnp.asarray(b[:, i]) for i in range(6)])
    np.testing.assert_allclose(np.stack([np.asarray(v) for v in x], 1),
                               np.linalg.solve(m, b[..., None])[..., 0], rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("name,arm", [("pr2", "left"), ("baxter", "left")])
def test_ik_targets_near_joint_limits(robots, name, arm):
    """Targets from configurations at (or just inside) the joint limits are solved within
    the limits: the active-set step holds joints at a limit instead of stalling."""
    robot = robots[name]
    chain = robot.chain(arm)
    lo, hi = robot.joint_limits(arm)
    q = _random_q(robot, arm, IK_BATCH, seed=5)
    rng = np.random.default_rng(5)
    pick = rng.integers(0, 2, q.shape).astype(bool) & (rng.uniform(size=q.shape) < 0.3)
    at = np.where(rng.uniform(size=q.shape) < 0.5, lo, hi)
    q = np.where(pick & np.isfinite(at), at, q)
    from chompjax.kinematics import grasp_frame

    p, r = grasp_frame(chain, jnp.asarray(q))
    # the home seed per target: the batch shapes of the random-target test, one program
    sol = robot.ik(arm, np.asarray(p), np.asarray(r), q_seed=np.tile(robot.home(arm), (len(q), 1)))
    qs = np.asarray(sol.q)
    assert np.mean(np.asarray(sol.success)) >= 0.95  # measured: PR2 100 %, Baxter 96 %
    assert np.all((qs >= lo - 1e-12) & (qs <= hi + 1e-12))


def test_ik_float32(robots):
    """IK runs in the dtype of the targets: float32 solves to the same tolerances."""
    from chompjax.kinematics import grasp_frame, solve_ik

    robot = robots["pr2"]
    chain = robot.chain("left")
    q = _random_q(robot, "left", 50, seed=9)
    p, r = grasp_frame(chain, jnp.asarray(q))
    sol = solve_ik(chain, p.astype(jnp.float32), r.astype(jnp.float32),
                   jnp.asarray(robot.home("left"), jnp.float32), jax.random.PRNGKey(0),
                   full_pose=True)
    assert sol.q.dtype == jnp.float32
    assert np.mean(np.asarray(sol.success)) >= 0.98
    p64, _ = grasp_frame(chain, jnp.asarray(np.asarray(sol.q), jnp.float64))
    ok = np.asarray(sol.success)
    assert np.max(np.linalg.norm(np.asarray(p64) - np.asarray(p), axis=-1)[ok]) <= 1.001e-3


def test_ik_prefers_the_solution_nearest_the_seed(robots):
    """With many random starts converging to other IK branches, the returned solution is
    the converged one nearest to q_seed (here: the configuration the target came from)."""
    robot = robots["pr2"]
    chain = robot.chain("left")
    from chompjax.kinematics import grasp_frame

    q = _random_q(robot, "left", 40, seed=11)
    p, r = grasp_frame(chain, jnp.asarray(q))
    seed = q + np.random.default_rng(11).normal(0.0, 0.02, q.shape)
    seed = np.clip(seed, *robot.joint_limits("left"))
    sol = robot.ik("left", np.asarray(p), np.asarray(r), q_seed=seed, n_seeds=32)
    ok = np.asarray(sol.success)
    assert ok.mean() >= 0.95
    d = np.linalg.norm(np.asarray(sol.q) - q, axis=-1)[ok]
    assert np.mean(d < 0.1) >= 0.95


def test_holder_moves_the_grasp_point_and_is_collision_geometry(robots):
    """A Holder (issue 11) is a URDF link: the grasp frame moves by its length along the
    approach axis, MuJoCo compiles its rod and cross-bar, and the collision spheres cover
    its surface (<= 1 % more than 2 mm outside, on independent samples)."""
    from chompjax.robots import Holder

    plain = robots["pr2"]
    held = load_robot("pr2", holder=Holder(0.05, 0.004, 0.02))
    assert held.holder == Holder(0.05, 0.004, 0.02) and plain.holder is None
    q = _random_q(plain, "left", 5, seed=3)
    p0, r0 = plain.fk("left", q)
    p1, r1 = held.fk("left", q)
    np.testing.assert_allclose(np.asarray(r1), np.asarray(r0), atol=1e-12)
    np.testing.assert_allclose(np.asarray(p1), np.asarray(p0) + 0.05 * np.asarray(r0)
                               @ plain.approach_axis, atol=1e-12)
    model = mujoco.MjModel.from_xml_string(held.mjcf_urdf)
    for tip in ("l_gripper_tool_frame_holder", "r_gripper_tool_frame_holder"):
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, tip)
        sizes = sorted(tuple(np.round(model.geom_size[g, :2], 6))
                       for g in range(model.ngeom) if model.geom_bodyid[g] == b)
        assert sizes == [(0.004, 0.01), (0.004, 0.025)]       # radius, half-length
        cov = held.coverage[tip]
        assert cov["frac_out"] <= 0.01 and cov["n_spheres"] > 0, cov
    assert "l_gripper_tool_frame_holder" in held.sphere_bodies["left"]
    assert len(held.chain("left").sphere_radii) > len(plain.chain("left").sphere_radii)
    assert "l_gripper_tool_frame_holder" in held.urdf_text       # the viewer draws it


@pytest.mark.parametrize("kw,match", [(dict(length=0.0), "length"),
                                      (dict(length=0.05, radius=-1.0), "radius"),
                                      (dict(length=float("nan")), "length"),
                                      (dict(length=0.05, width=0.5), "width")])
def test_holder_bad_values(kw, match):
    from chompjax.robots import Holder

    with pytest.raises(ValueError, match=match):
        Holder(**kw)
    with pytest.raises(ValueError, match="Holder"):
        load_robot("pr2", holder=(0.05, 0.004))
