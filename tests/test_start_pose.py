"""The start derived from the cylinder, the ring and D_max (``[start] auto = true``)."""

import tomllib

import numpy as np
import pytest

from chompjax import ring_energy as re
from chompjax import start_pose as sp
from chompjax.scenario import load_scenario, scenario_from_dict
from chompjax.task import strand_behind, strand_over_top


@pytest.mark.parametrize("preset,R", [("nitrile", 0.025), ("pr2-paper", 0.05),
                                      ("rubber-band", 0.02), ("silicone", 0.06)])
def test_the_first_candidate_keeps_the_catch_rules_with_the_ring_slack(preset, R):
    ring = re.RINGS[preset]
    d, t, g = float(ring.d_ring), float(ring.thickness), float(ring.g_w)
    L0 = float(re.rest_length(ring))
    pts = sp.start_candidates(R, ring, 1.6 * d)
    half = np.array([0.5 * g, 0.0, 0.0])
    left, right = pts, sp.mirrored(pts)
    # every candidate: the inside chord behind the back edge by the ring thickness (the
    # catch rule's margin), both grasp points above the top face, left on its side
    assert np.all(strand_behind(left - half, right - half, R, t))
    assert np.all(pts[:, 2] > 0.0) and np.all(pts[:, 1] > 0.0)
    # the first: s_out over the top face, the ring slack (eq. 10's straight loop <= L0)
    # at the largest such D
    p = pts[0]
    assert strand_over_top(p + half, sp.mirrored(p) + half, R, t)
    D = 2 * p[1]
    assert 2 * (D + g) == pytest.approx(min(L0, 2 * (1.6 * d + g)))
    assert p[2] == pytest.approx(0.01)
    # in the middle of the catch rules' window (the inside chord behind the back edge and
    # the outside chord inside it, each by the margin and the IK tolerance), or at its
    # front edge if the window is empty; the second start RETRY_WINDOW_AT of the way from
    # the middle to the front edge, every candidate of either at or behind that edge
    lo, hi = -R + t + sp.IK_MARGIN - 0.5 * g, -R - t - sp.IK_MARGIN + 0.5 * g
    mid = 0.5 * (lo + hi)
    assert p[0] == pytest.approx(mid if lo <= hi else hi)
    ahead = sp.start_candidates(R, ring, 1.6 * d, window_at=sp.RETRY_WINDOW_AT)
    assert ahead[0, 0] == pytest.approx(mid + sp.RETRY_WINDOW_AT * (hi - mid)
                                        if lo <= hi else hi)
    assert ahead[0, 0] > p[0] or lo > hi
    np.testing.assert_allclose(ahead[:, 1:], pts[:, 1:])
    for c in (pts, ahead):
        assert np.all(c[:, 0] <= hi + 1e-12) or lo > hi
        assert np.all(strand_behind(c - half, sp.mirrored(c) - half, R, t))
    # D_max caps the separation
    assert 2 * sp.start_candidates(R, ring, 0.5 * d)[0, 1] == pytest.approx(0.5 * d)


def test_the_offset_moves_every_candidate_and_bad_values_are_refused():
    ring = re.RINGS["nitrile"]
    a = sp.start_candidates(0.025, ring, 0.08)
    b = sp.start_candidates(0.025, ring, 0.08, offset=(0.004, 0.003, -0.002))
    np.testing.assert_allclose(b - a, np.broadcast_to([0.004, 0.003, -0.002], a.shape))
    # the right gripper's mirror image: dy > 0 moves it outward too
    assert np.all(sp.mirrored(b)[:, 1] < sp.mirrored(a)[:, 1])
    for kw, what in (({"radius": 0.0}, "radius"), ({"radius": float("nan")}, "radius"),
                     ({"D_max": -1.0}, "D_max"), ({"offset": (0.0, 1.0)}, "offset"),
                     ({"height": float("inf")}, "height"),
                     ({"window_at": 1.5}, "window_at"), ({"window_at": float("nan")},
                                                         "window_at"),
                     ({"grasp": "glue"}, "grasp must be 'firm' or 'sliding', got 'glue'")):
        args = {"radius": 0.025, "ring": ring, "D_max": 0.08, **kw}
        with pytest.raises(ValueError, match=what):
            sp.start_candidates(**args)


def _pr2_dict() -> dict:
    with open(load_scenario("pr2-paper").source, "rb") as f:
        return tomllib.load(f)


def test_the_scenario_reads_auto_and_refuses_points_beside_it():
    d = _pr2_dict()
    d["start"] = {"auto": True, "offset": [0.001, 0.002, 0.0]}
    sc = scenario_from_dict(d)
    assert sc.start_left is None and sc.start_offset == (0.001, 0.002, 0.0)
    del d["start"]
    assert scenario_from_dict(d).start_left is None          # no [start]: derived
    for start, what in (({"auto": True, "left": [0.0, 0.1, 0.0]}, "conflict"),
                        ({"left": [0, 0.1, 0], "right": [0, -0.1, 0], "offset": [0, 0, 0]},
                         "needs start.auto"),
                        ({"auto": "yes"}, "start.auto"),
                        ({"auto": True, "offset": [0, 0]}, "start.offset"),
                        ({"left": [0, 0.1, 0]}, "start.right")):
        d["start"] = start
        with pytest.raises(ValueError, match=what):
            scenario_from_dict(d)


def test_a_derived_start_is_clear_in_mujoco_on_a_small_cylinder():
    """pr2-paper's start in metres holds a 40 mm ring 70 mm apart beside a 20 mm cylinder
    (tests/test_task.py: no key pose after two fall-backs); the derived one (pr2-paper's
    sliding grasp: the eyelets inside the back edge) holds it slack, and MuJoCo, on the
    URDF meshes,
    finds neither arm touching the cylinder, the body or the other arm."""
    from chompjax import verify
    from chompjax.task import Planner

    d = _pr2_dict()
    d["cylinder"]["radius"] = 0.02
    d["ring"]["d_ring"] = 0.0396
    d["start"] = {"auto": True}
    # the eyelet 3/4 out: at pr2-paper's inside end the bar behind the eyelets spans the
    # 20 mm cylinder's side, and no y clear of it leaves this ring slack (the derived start
    # 93 mm apart, 2 (D + g_w) = 226 mm against L0 = 124 mm)
    d["holder"]["eyelet_at"] = 0.75
    pl = Planner(scenario_from_dict(d))
    start = pl.start_points()
    cands = sp.start_candidates(0.02, pl.ring, pl.sc.task.D_max * pl.d_ring,
                                grasp=pl.sc.grasp)
    assert pl.sc.grasp == "sliding"                  # pr2-paper's
    assert any(np.allclose(start["left"], c) for c in cands)
    np.testing.assert_allclose(start["right"], sp.mirrored(start["left"]))
    D = 2 * start["left"][1]
    assert 2 * (D + float(pl.ring.g_w)) <= float(re.rest_length(pl.ring)) + 1e-12
    q = pl.start_configuration()
    for arm in ("left", "right"):                      # the IK reaches the point
        np.testing.assert_allclose(pl.grasp_cyl(arm, q[arm]), start[arm], atol=1.5e-3)
    ok_sdf, ok_mj, detail = verify.verifier(pl, "left", q["left"][None], q["right"])
    assert ok_sdf and ok_mj, detail


def _small_cylinder_planner(**start):
    from chompjax.task import Planner

    d = _pr2_dict()
    d["cylinder"]["radius"] = 0.02
    d["ring"]["d_ring"] = 0.0396
    d["start"] = start or {"auto": True}
    return Planner(scenario_from_dict(d))


def _stub_plans(pl, inserted: list, monkeypatch) -> list:
    """Replace ``pl.plan_from`` by plans (inserted in turn as ``inserted`` says) that
    record the derived start each was asked from; returns those starts."""
    from chompjax.task import AssemblyPlan

    starts = []

    def plan_from(progress=None, verify=None, q_start=None, params=None):
        starts.append(pl.start_points()["left"] if q_start is None else None)
        out = AssemblyPlan(pl.sc, pl.robot, {}, inserted=inserted[len(starts) - 1],
                           total_time_s=1.5)
        out.start_window_at = pl._window_at
        return out

    monkeypatch.setattr(pl, "plan_from", plan_from)
    return starts


def test_a_derived_start_not_inserted_is_planned_again_from_the_start_ahead(monkeypatch):
    """Planner.plan: a plan from the derived start that is not inserted is planned once
    more from the second start (start_pose.RETRY_WINDOW_AT ahead in the catch window);
    the inserted second plan is returned, with both plans' time, and the planner keeps
    its start; where neither is inserted the first plan and its start are kept."""
    from chompjax.task import RETRY_SAID

    pl = _small_cylinder_planner()
    first = pl.start_points()["left"]
    said = []
    starts = _stub_plans(pl, [False, True], monkeypatch)
    plan = pl.plan(progress=said.append)
    assert plan.inserted and plan.total_time_s == pytest.approx(3.0)
    assert plan.start_window_at == sp.RETRY_WINDOW_AT and len(starts) == 2
    np.testing.assert_allclose(starts[0], first)
    assert starts[1][0] > first[0]                         # ahead in the window
    np.testing.assert_allclose(pl.start_points()["left"], starts[1])
    assert any(m.startswith(RETRY_SAID) for m in said)

    pl = _small_cylinder_planner()
    starts = _stub_plans(pl, [False, False], monkeypatch)
    plan = pl.plan()
    assert not plan.inserted and plan.start_window_at == 0.0 and len(starts) == 2
    assert plan.total_time_s == pytest.approx(3.0)
    np.testing.assert_allclose(pl.start_points()["left"], first)


def test_an_inserted_plan_or_a_stated_start_is_planned_once(monkeypatch):
    pl = _small_cylinder_planner()
    starts = _stub_plans(pl, [True], monkeypatch)
    assert pl.plan().inserted and len(starts) == 1
    left = [-0.02, 0.03, 0.01]
    pl = _small_cylinder_planner(left=left, right=[-0.02, -0.03, 0.01])
    starts = _stub_plans(pl, [False], monkeypatch)
    plan = pl.plan()
    assert not plan.inserted and len(starts) == 1


def test_a_derived_start_near_a_joint_limit_takes_the_solution_with_more_margin(monkeypatch):
    """start_ik keeps the IK from the arm's home where every joint is at least
    start_pose.LIMIT_MARGIN from its limit; elsewhere further multi-start batches (other
    keys) replace a solution by one with more margin (a successful one) until it has the
    margin or the batches run out; a candidate the first batch does not reach is not
    tried again."""
    pl = _small_cylinder_planner()
    lo, hi = pl.robot.joint_limits("right")
    finite = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(finite, 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)), 0.0)
    j = int(np.flatnonzero(np.isfinite(lo))[0])
    at = lambda margin: np.where(np.arange(len(mid)) == j, lo[j] + margin, mid)
    # per key: the solution of each of three candidates (its margin at joint j), ok
    batches = {0: ([0.01, 0.5, 0.02, 0.0], [True, True, True, False]),
               1: ([0.30, 0.9, 0.01, 0.9], [True, True, False, True]),
               2: ([0.60, 0.9, 0.005, 0.9], [True, True, True, True])}
    keys = []

    def solve_ik(arm, p_cyl, seed, local=False, key=0):
        keys.append(key)
        margins, ok = batches.get(key, ([0.0] * 4, [False] * 4))
        return np.stack([at(m) for m in margins]), np.array(ok)

    monkeypatch.setattr(pl, "solve_ik", solve_ik)
    q, ok = pl.start_ik("right", np.zeros((4, 3)))
    # the fourth, out of reach in the first batch, is not tried again
    np.testing.assert_allclose(pl.limit_margin("right", q)[:3], [0.30, 0.5, 0.02], atol=1e-12)
    assert ok.tolist() == [True, True, True, False]
    assert keys == [0] + list(range(1, sp.LIMIT_TRIES + 1))
    # none near a limit: the home's solutions, one batch
    batches[0] = ([0.3, 0.5, 0.4, 0.0], [True, True, True, False])
    keys.clear()
    q, ok = pl.start_ik("right", np.zeros((4, 3)))
    np.testing.assert_allclose(pl.limit_margin("right", q)[:3], [0.3, 0.5, 0.4], atol=1e-12)
    assert keys == [0]
    # continuous joints do not count
    cont = ~(np.isfinite(lo) & np.isfinite(hi))
    assert cont.any() and pl.limit_margin("right", np.where(cont, 1e3, mid)) == pytest.approx(
        np.min((0.5 * (hi - lo))[~cont]))


@pytest.mark.parametrize("preset,R", [("nitrile", 0.025), ("pr2-paper", 0.05),
                                      ("silicone", 0.06)])
def test_a_sliding_grasp_starts_with_its_eyelets_inside_the_back_edge(preset, R):
    """grasp = "sliding": the first candidate's eyelets EYELET_INSIDE R inside the back
    edge, or the catch rule's margin where that is more (pr2-paper: x = -30 mm, its own
    [start], the eyelets at the bar's inside end), the eyelets' catch rule kept there;
    steps behind and ahead (an offset may leave the eyelets on the
    edge); the second start further ahead."""
    import dataclasses

    from chompjax.catch import eyelet_point, eyelets_keep_catch

    at = float(load_scenario("pr2-paper").ring.eyelet_at)
    ring = dataclasses.replace(re.RINGS[preset], eyelet_at=at)
    d, t, g = float(ring.d_ring), float(ring.thickness), float(ring.g_w)
    half = np.array([0.5 * g, 0.0, 0.0])
    pts = sp.start_candidates(R, ring, 1.6 * d, grasp="sliding")
    eye = eyelet_point(pts - half, pts + half, at)
    from chompjax.catch import EYELET_CATCH_INSIDE

    inside = max(sp.EYELET_INSIDE * R, EYELET_CATCH_INSIDE * R + t + sp.IK_MARGIN)
    assert eye[0, 0] == pytest.approx(-R + inside)
    # the nitrile ring on the 25 mm cylinder: the catch rule's margin, not 0.2 R
    assert (inside > sp.EYELET_INSIDE * R) == (preset == "nitrile")
    if preset == "pr2-paper":
        assert pts[0, 0] == pytest.approx(load_scenario("pr2-paper").start_left[0])
    k = len(sp.SLIDING_STEPS)
    np.testing.assert_allclose(pts[:k, 0], pts[0, 0] - np.array(sp.SLIDING_STEPS))
    assert pts[:k, 0].max() > pts[0, 0] + 0.005
    assert eyelets_keep_catch(eye, sp.mirrored(eye), R, t)[0]
    ahead = sp.start_candidates(R, ring, 1.6 * d, grasp="sliding", window_at=0.5)
    assert ahead[0, 0] == pytest.approx(pts[0, 0] + 0.5 * inside)
