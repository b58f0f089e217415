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


def test_baxter_nitrile_is_inserted():
    plan = plan_scenario("baxter-nitrile")
    assert plan.inserted
    assert all(s.verified_mujoco and bool(s.result["collision_free"]) for s in plan.steps)
