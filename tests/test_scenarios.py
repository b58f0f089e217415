"""Whole assemblies of the other built-in scenarios (their own pytest-xdist group: they
share no plan with the pr2-paper tests)."""

import os

from conftest import plan_scenario

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_horizontal_cylinder_is_planned_as_well():
    # same robot and shapes as pr2-paper: the compiled step planner is reused
    plan = plan_scenario(os.path.join(REPO, "examples", "pr2-horizontal.toml"))
    assert plan.inserted and len(plan.steps) <= 10
    assert all(s.verified_mujoco and bool(s.result["collision_free"]) for s in plan.steps)


def test_baxter_with_holders_inserts_in_physics(tmp_path):
    """The paper's Baxter experiment with a holder on each gripper (Fig. 14): every planned
    step is collision-free in MuJoCo and keeps the catch along its path, the planner calls
    the ring inserted, and the physics replay (MuJoCo's elastic ring) finds it round the
    cylinder, stretched at most 40 % while held (a plan that knocked s_out off the back
    of the top face used to be called inserted while its ring flew off)."""
    from chompjax import physics, report

    # the scenario's own planner settings: at n = 100 the holders' paths 0-3 mm from the
    # cylinder fail the 10x sphere re-check between waypoints
    plan = plan_scenario("baxter-nitrile", n=300, max_iters=200)
    assert all(s.verified_mujoco and bool(s.result["collision_free"]) for s in plan.steps)
    assert plan.inserted
    report.write_plan(plan, str(tmp_path))
    # played five times as fast as planned, for the suite's time (measured on this plan:
    # inserted at 27.95 % at real time, examples/validation, 28.07 % at 2x, 28.09 % at 3x;
    # on a later plan of the same scenario 28.08 % at both 3x and 5x, 19.5 s and 12.1 s)
    v = physics.validate(str(tmp_path), write=False, realtime_factor=5.0)
    assert v["inserted_physics"] and v["max_strain_while_held"] <= 0.40
