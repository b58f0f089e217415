"""Whole assemblies of the other built-in scenarios (their own pytest-xdist group: they
share no plan with the pr2-paper tests)."""

import os
import re

from conftest import plan_scenario

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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


def _with_pr2_paper_holder(text: str) -> str:
    """A scenario text with pr2-paper's holder and the task settings that go with it (its
    D_max, D_extend and grasp tilt; the drape rule on)."""
    text = text.replace("[task]\n", "[holder]\nlength = 0.05\nradius = 0.004\n\n[task]\n", 1)
    text = text.replace("catch_drape = false\n", "")
    return re.sub(r"^D_max = .*$", "D_max = 1.3\nD_extend = 2.0\ngrasp_tilt_deg = 90.0", text,
                  count=1, flags=re.M)


def test_horizontal_cylinder_is_planned_as_well(tmp_path):
    """The cylinder turned horizontal (examples/pr2-horizontal.toml: the assembly direction
    world up, the top face towards the robot), planned with pr2-paper's holder so that the
    robot, the shapes and so the compiled programs are pr2-paper's (after the plan of
    tests/conftest.py's pr2_plan they are loaded, not compiled: 6.8 s against 42.5 s for
    the holderless example, measured one after the other in one process). The example
    ships without the holder: with it the physics verdict does not hold at twice the
    ring's vertices (the example says so); the planner's part, tested here, is the
    cylinder's frame."""
    from chompjax.scenario import load_scenario

    src = os.path.join(REPO, "examples", "pr2-horizontal.toml")
    assert load_scenario(src).holder is None
    path = tmp_path / "pr2-horizontal-holder.toml"
    with open(src, encoding="utf-8") as f:
        path.write_text(_with_pr2_paper_holder(f.read()))
    sc = load_scenario(str(path))
    assert sc.holder is not None and sc.cylinder.axis[0] == -1.0
    plan = plan_scenario(str(path))
    assert plan.inserted and len(plan.steps) <= 10
    assert all(s.verified_mujoco and bool(s.result["collision_free"]) for s in plan.steps)
