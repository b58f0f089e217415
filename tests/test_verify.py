"""The fast MuJoCo check (broad phase by the spheres, moving arm against the rest) against
crafted collisions that happen only between waypoints, and against the full 10x check."""

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import CYL_H, CYL_R, CYL_TOP, CYL_X, DOWN

from chompjax import collision_sdf as sdf
from chompjax import verify

# the tests sharing the session's pr2-paper plan run on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("pr2_plan")

CENTRE = (CYL_X, 0.0, CYL_TOP - CYL_H / 2)


@pytest.fixture(scope="module")
def check(pr2):
    cyl = SimpleNamespace(centre=CENTRE, axis=(0.0, 0.0, 1.0), radius=CYL_R, height=CYL_H)
    return verify.RobotCheck(pr2, cyl)


@pytest.fixture(scope="module")
def scene():
    return sdf.Scene.from_cylinder(CENTRE, [0, 0, 1], CYL_R, CYL_H)


def _ik(robot, arm, p, seed=None):
    sol = robot.ik(arm, np.asarray(p, float), DOWN, q_seed=seed, n_seeds=32)
    assert bool(sol.success), (arm, p)
    return np.asarray(sol.q)


def _only_between_waypoints(check, arm, traj, q_other, kind):
    """The waypoints are free, a sample between them is in contact of ``kind``."""
    for q in traj:
        pose = (q, q_other) if arm == "left" else (q_other, q)
        assert not [c for c in check.contacts(*pose, moving=arm) if c[3] < -1e-3]
    mid = verify.resample(traj, 10)
    hits = [any(c[0] == kind and c[3] < -1e-3 for c in check.contacts(
        *((q, q_other) if arm == "left" else (q_other, q)), moving=arm)) for q in mid]
    assert any(hits)


def test_fast_check_rejects_a_path_through_the_cylinder(pr2, check, scene):
    qa = _ik(pr2, "left", [0.48, 0.03, CYL_TOP - 0.03])
    qb = _ik(pr2, "left", [0.70, 0.03, CYL_TOP - 0.03], qa)
    qr = _ik(pr2, "right", [0.58, -0.12, CYL_TOP + 0.05])
    traj = np.stack([qa, qb])
    _only_between_waypoints(check, "left", traj, qr, "scene")
    res = verify.check_step_robot(check, "left", traj, qr, scene=scene)
    assert not res["scene_collision_free"] and res["n_scene_contacts"] >= 1
    assert res["checked"] < res["samples"] or res["samples"] == 11


def test_fast_check_rejects_a_path_through_the_other_arm(pr2, check, scene):
    z = CYL_TOP + 0.10                # above the cylinder, through the right hand
    qa = _ik(pr2, "left", [0.45, 0.05, z])
    qb = _ik(pr2, "left", [0.72, 0.05, z], qa)
    qr = _ik(pr2, "right", [0.58, 0.0, z - 0.03])
    traj = np.stack([qa, qb])
    _only_between_waypoints(check, "left", traj, qr, "arm-arm")
    res = verify.check_step_robot(check, "left", traj, qr, scene=scene)
    assert not res["arm_collision_free"] and res["min_arm_arm_distance"] < -1e-3


def test_broad_phase_requires_the_scene(check):
    q = np.zeros((2, 7))
    with pytest.raises(ValueError, match="sphere scene"):
        verify.check_step_robot(check, "left", q, np.zeros(7))


def test_fast_check_agrees_with_the_full_check_on_the_plan(pr2_plan):
    fast = verify.check_plan_robot(pr2_plan)
    full = verify.check_plan_robot(pr2_plan, broad_phase=False)
    assert sum(f["checked"] for f in fast) < sum(f["checked"] for f in full)
    for a, b in zip(fast, full, strict=True):
        for key in ("arm_collision_free", "scene_collision_free", "n_arm_contacts",
                    "n_scene_contacts", "samples"):
            assert a[key] == b[key], (a["step"], key)
        # the fast check measures the closest pairs at the 3 waypoints nearest the other
        # arm, the full one at every waypoint
        assert b["min_arm_arm_distance"] <= a["min_arm_arm_distance"] + 1e-9
        assert a["min_arm_arm_distance"] - b["min_arm_arm_distance"] < 5e-3
    assert all(f["arm_collision_free"] and f["scene_collision_free"] for f in fast)


def test_verifier_sphere_verdict_is_the_full_10x_check(pr2, pr2_plan, scene):
    """The verifier evaluates the spheres at 10x only in the intervals the broad phase
    flags; its verdict must be check_sdf_fine's (every sample), on a crafted path whose
    spheres cross the cylinder only between waypoints and on each step of the plan."""
    from chompjax.task import Planner

    planner = Planner(pr2_plan.scenario)
    qa = _ik(pr2, "left", [0.48, 0.03, CYL_TOP - 0.03])
    qb = _ik(pr2, "left", [0.70, 0.03, CYL_TOP - 0.03], qa)
    qr = _ik(pr2, "right", [0.58, -0.12, CYL_TOP + 0.05])
    through = np.stack([qa, qb])
    assert all(verify.check_sdf_fine(pr2, "left", scene, through[k:k + 1])[0] for k in (0, 1))
    assert not verify.check_sdf_fine(pr2, "left", scene, through)[0]
    assert not verify.verifier(planner, "left", through, qr)[0]
    q = {a: np.asarray(pr2_plan.q_init[a]) for a in verify.ARMS}
    for st in pr2_plan.steps:
        other = "right" if st.arm == "left" else "left"
        full = verify.check_sdf_fine(pr2, st.arm, planner.scene, st.trajectory)[0]
        assert verify.verifier(planner, st.arm, st.trajectory, q[other])[0] == full
        q[st.arm] = np.asarray(st.trajectory[-1])


def _sphere_gap(p, co, ro):
    """min_f |p - co_f| - ro_f (N,) in float64 NumPy, about the fixed spheres' mean."""
    p, co = p - co.mean(0), co - co.mean(0)
    d2 = (p * p).sum(1)[:, None] - 2.0 * p @ co.T + (co * co).sum(1)
    return (np.sqrt(np.maximum(d2, 0.0)) - ro).min(1)


def test_broad_phase_keeps_every_sample_where_a_sphere_is_within_its_gap(pr2, pr2_plan,
                                                                         check, scene):
    """Every 10x sample of the plan's steps where a sphere of the moving arm comes within
    its gap bound of the cylinder or of the other arm's spheres (float64, at the sample
    itself) is among the samples near_samples hands to MuJoCo; and the samples it skips
    are at least a third of the plan's."""
    import jax.numpy as jnp

    from chompjax.kinematics import sphere_centres

    q = {a: np.asarray(pr2_plan.q_init[a]) for a in verify.ARMS}
    skipped = total = 0
    for st in pr2_plan.steps:
        other = "right" if st.arm == "left" else "left"
        traj = np.asarray(st.trajectory, float)
        keep = set(verify.near_samples(check, st.arm, traj, q[other], scene)[0].tolist())
        chain, chain_o = pr2.chain(st.arm), pr2.chain(other)
        qs = verify.resample(traj)
        c = np.asarray(sphere_centres(chain, jnp.asarray(qs)))
        co = np.asarray(sphere_centres(chain_o, jnp.asarray(q[other], float)))
        r, ro = np.asarray(chain.sphere_radii), np.asarray(chain_o.sphere_radii)
        d_arm = np.concatenate([_sphere_gap(part, co, ro) for part in
                                np.array_split(c.reshape(-1, 3), 16)]).reshape(c.shape[:2]) - r
        d_scene = np.asarray(sdf.sphere_distance(scene, jnp.asarray(c), chain.sphere_radii))
        near = np.flatnonzero(np.any(np.minimum(d_arm, d_scene)
                                     < verify.sphere_gaps(pr2, st.arm), axis=1))
        assert set(near.tolist()) <= keep, st.index
        skipped += len(qs) - len(keep)
        total += len(qs)
        q[st.arm] = traj[-1]
    assert skipped >= total / 3
