"""The assembly task planner end to end (sec. 4): real robots, real MuJoCo checks."""

import dataclasses
import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

from chompjax import report
from chompjax import ring_energy as re
from chompjax.scenario import TaskParams, load_scenario, with_planner
from chompjax.task import (
    chord_axis_distance,
    grasp_rotation_cyl,
    initial_D,
    key_pose_candidates,
    ring_caught,
    ring_inserted,
    segment_hits_cylinder,
    strand_behind,
    strand_over_top,
)

# the tests sharing the session's pr2-paper plan run on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("pr2_plan")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_pr2_paper_is_inserted(pr2_plan):
    steps = pr2_plan.steps
    assert pr2_plan.inserted
    # the paper: 6 steps; the catch phase (3-4 descent steps behind the cylinder) and the
    # walk along the wall (advances of dX to dX_max, task.key_pose = "wall") add some: the
    # n = 300 plan takes 12
    assert 4 <= len(steps) <= 14
    assert [s.arm for s in steps] == ["left", "right"] * (len(steps) // 2) + \
        ["left"] * (len(steps) % 2)
    for s in steps:
        assert bool(s.result["collision_free"]) and s.verified_sdf and s.verified_mujoco
        assert float(s.result["min_clearance"]) > 0.0
    xd = [float(s.result["max_deformation"]) for s in steps]
    L0 = float(re.rest_length(pr2_plan.scenario.ring))
    # undeformed in the first step (Fig. 15); the second spreads the grippers beside the
    # cylinder for the catch: at most 2 % stretch
    assert xd[0] <= 0.0 and xd[1] <= 0.02 * L0
    assert xd[-1] > xd[0]                             # and stretched at the end
    assert steps[-1].inserted_after and not any(s.inserted_after for s in steps[:-1])


def test_pr2_plan_catches_the_ring_before_advancing(pr2_plan):
    """The catch phase: until both grippers are catch_depth below the top face, every key
    pose keeps s_in behind the cylinder and, below the top, s_out over it (a sliding
    grasp: the eyelets' chord behind the axis across the top face), and no gripper
    advances past the back of the cylinder; once caught it stays caught."""
    from chompjax.catch import eyelet_point, eyelets_keep_catch

    task, R = pr2_plan.scenario.task, pr2_plan.scenario.cylinder.radius
    sliding = pr2_plan.scenario.grasp == "sliding"
    t = float(pr2_plan.scenario.ring.thickness) - 0.001    # IK reaches a pose to 1 mm
    half = np.array([0.5 * float(pr2_plan.scenario.ring.g_w), 0.0, 0.0])
    pos = {"left": np.asarray(pr2_plan.scenario.start_left, float),
           "right": np.asarray(pr2_plan.scenario.start_right, float)}
    caught = [s.caught_after for s in pr2_plan.steps]
    assert caught[-1] and not caught[0]
    first = caught.index(True)
    assert all(caught[first:])                        # never un-caught
    for s in pr2_plan.steps[:first + 1]:              # the catch phase and its last step
        pos[s.arm] = np.asarray(s.key_pose)
        pL, pR = pos["left"], pos["right"]
        if sliding:    # both strands leave through the eyelets: the rule is on their chord
            at = float(pr2_plan.scenario.ring.eyelet_at)
            assert eyelets_keep_catch(eyelet_point(pL - half, pL + half, at),
                                      eyelet_point(pR - half, pR + half, at), R, t)
        else:
            assert strand_behind(pL - half, pR - half, R, t)
            if min(pL[2], pR[2]) < 0:
                assert strand_over_top(pL + half, pR + half, R, t)
        assert max(pL[0], pR[0]) < 0.0
    assert ring_caught(pos["left"], pos["right"], task)


def test_catch_geometry():
    R, t = 0.05, 0.003
    # chords parallel to y: behind the back edge, across the top face, in front
    assert strand_behind([-0.06, 0.08, 0], [-0.06, -0.08, 0], R, t)
    assert not strand_behind([-0.04, 0.08, 0], [-0.04, -0.08, 0], R, t)   # over the top
    assert not strand_behind([0.06, 0.08, 0], [0.06, -0.08, 0], R, t)     # in front
    assert strand_over_top([-0.04, 0.08, 0], [-0.04, -0.08, 0], R, t)
    assert not strand_over_top([-0.06, 0.08, 0], [-0.06, -0.08, 0], R, t)
    # a chord beside the cylinder that does not reach across it is not over the top
    assert not strand_over_top([0.0, 0.08, 0], [0.0, 0.2, 0], R, t)
    d, x = chord_axis_distance(np.array([[-0.06, 0.08, 0]]), np.array([[-0.06, -0.08, 0]]))
    np.testing.assert_allclose(d, [0.06])
    np.testing.assert_allclose(x, [-0.06])
    task = TaskParams(catch_depth=0.01)
    assert ring_caught([0, 0, -0.011], [0, 0, -0.02], task)
    assert not ring_caught([0, 0, -0.011], [0, 0, -0.005], task)
    assert ring_caught([0, 0, 0.05], [0, 0, 0.05], TaskParams(catch_depth=0.0))   # off
    # a gripper that ends within the IK's tolerance above the catch depth is there
    shallow = TaskParams(catch_depth=0.003, z_min=-0.003)
    assert ring_caught([0, 0, -0.0029], [0, 0, -0.0033], shallow)
    assert not ring_caught([0, 0, -0.0015], [0, 0, -0.0033], shallow)
    # ... and one parked at z_min within that tolerance descends no further
    pts, _, _ = key_pose_candidates(np.zeros(3), np.array([0.0, -0.03, -0.0029]), 0.05,
                                    shallow, 0.05)
    assert np.allclose(pts[:, 2], -0.0029)
    pts, _, _ = key_pose_candidates(np.zeros(3), np.array([0.0, -0.03, -0.0015]), 0.05,
                                    shallow, 0.05)
    assert np.allclose(pts[:, 2], -0.0015 - shallow.dz)


def test_plan_outputs(pr2_plan_dir, pr2_plan):
    arr, rep = report.load_plan(pr2_plan_dir)
    assert rep["inserted"] is True and rep["n_steps"] == len(pr2_plan.steps)
    for k in ("arm", "key_pose", "collision_free", "min_clearance_m", "max_deformation_m",
              "energy_cost", "collision_cost", "smoothness_cost", "iterations", "time_s"):
        assert k in rep["steps"][0]
    assert "jax" in rep["versions"] and rep["total_time_s"] > 0
    n = pr2_plan.scenario.planner.n
    assert arr["q"].shape == (1 + len(pr2_plan.steps) * (n + 1), 14)
    np.testing.assert_allclose(np.diff(arr["t"]), pr2_plan.scenario.planner.dt)
    assert np.all(np.isfinite(arr["q"])) and np.all(np.isfinite(arr["qd"]))
    lines = open(os.path.join(pr2_plan_dir, "trajectory.csv")).read().splitlines()
    assert len(lines) == len(arr["t"]) + 1 and lines[0].startswith("t,step,l_shoulder_pan")
    for f in ("report.md", "paths_top_front.png", "deformation.png", "scenario.toml"):
        assert os.path.getsize(os.path.join(pr2_plan_dir, f)) > 100
    assert not [f for f in os.listdir(pr2_plan_dir) if f.startswith(".tmp-")]
    # the fixed arm does not move during a step
    for s in pr2_plan.steps:
        sl = slice(7, 14) if s.arm == "left" else slice(0, 7)
        seg = arr["q"][arr["step"] == s.index][:, sl]
        assert np.ptp(seg, axis=0).max() < 1e-12


def test_key_pose_candidates_follow_algorithm_1():
    task = TaskParams()
    p_other = np.array([-0.05, -0.04, 0.02])
    pts, D, al = key_pose_candidates(np.array([-0.08, 0.04, 0.02]), p_other, 0.1, task, 0.02)
    # z descends by dz from the other gripper's height, D = |P - P_other| where reachable
    assert np.allclose(pts[:, 2], 0.02 - task.dz)
    dist = np.linalg.norm(pts - p_other, axis=1)
    reach = D**2 >= (D * np.cos(al)) ** 2 + task.dz**2
    np.testing.assert_allclose(dist[reach], D[reach], atol=1e-12)
    # y lies D cos(alpha) across from the other gripper, x is ahead of it
    np.testing.assert_allclose(pts[:, 1], p_other[1] + D * np.cos(al))
    assert np.all(pts[:, 0] >= p_other[0])
    assert D.min() == pytest.approx(0.02) and D.max() <= task.D_max * 0.1 + 1e-12
    # search order: alpha first, then D
    assert al[0] == 0 and al[1] == pytest.approx(task.d_alpha) and D[0] == D[1]


def test_the_catch_phase_searches_behind_the_other_gripper_when_ahead_has_nothing(
        monkeypatch):
    """``task.catch_back``: the mirrored grid (alpha 0 to -pi/2, x behind the other
    gripper, the same D and y) is searched in the catch phase only, after Algorithm 1's,
    where that has fewer than ``task.retries`` candidates keeping the catch rules."""
    import dataclasses

    from chompjax.key_poses import _search_grids
    from chompjax.task import Planner

    task = TaskParams()
    p_move, p_other = np.array([-0.08, 0.04, 0.02]), np.array([-0.05, -0.04, 0.02])
    fwd, Df, af = key_pose_candidates(p_move, p_other, 0.1, task, 0.02)
    back, Db, ab = key_pose_candidates(p_move, p_other, 0.1, task, 0.02, back=True)
    np.testing.assert_allclose(back[:, 1:], fwd[:, 1:])
    np.testing.assert_allclose(back[:, 0] - p_other[0], -(fwd[:, 0] - p_other[0]))
    np.testing.assert_array_equal(Db, Df)
    np.testing.assert_allclose(ab, -af)
    grids = _search_grids(0.1, task, caught=False)
    assert [b for _, b in grids] == [False, True]
    np.testing.assert_array_equal(grids[0][0], grids[1][0])        # one IK shape
    assert [b for _, b in _search_grids(0.1, task, caught=True)] == [False]
    off = dataclasses.replace(task, catch_back=False)
    assert [b for _, b in _search_grids(0.1, off, caught=False)] == [False]

    sc = load_scenario("pr2-paper")
    for on in (True, False):
        pl = Planner(dataclasses.replace(sc, task=dataclasses.replace(sc.task, catch_back=on)))
        q = {a: np.asarray(pl.robot.home(a), float) for a in ("left", "right")}
        at = {"left": p_move, "right": p_other}       # above the top, behind the axis
        monkeypatch.setattr(pl, "grasp_cyl", lambda arm, qa: at[arm])
        x_other = p_other[0]
        monkeypatch.setattr(pl, "solve_ik", lambda arm, pts, seed, local=False: (
            np.zeros((len(pts), 7)), np.ones(len(pts), bool)))
        monkeypatch.setattr(pl, "arm_clearance", lambda arm, qs: np.ones(len(qs)))
        monkeypatch.setattr(pl, "arm_arm_clearance", lambda arm, qs, qo: np.ones(len(qs)))
        # the catch rules hold only behind the other gripper
        monkeypatch.setattr(pl, "catch_ok", lambda pts, other, qo: pts[:, 0] < x_other - 1e-9)
        found = pl.key_pose_search("left", q)
        if not on:
            assert found == [] or all(fb for *_, fb in found)
            continue
        keys = [c for c in found if not c[-1]]
        assert keys and all(c[0][0] < x_other and c[3] < 0.0 for c in keys)
        # fewer than task.retries ahead: those first, then the grid behind
        grid, _, al = key_pose_candidates(p_move, p_other, pl.d_ring, pl.sc.task, 0.0,
                                          _search_grids(pl.d_ring, pl.sc.task, False)[0][0])
        one = grid[np.flatnonzero((grid[:, 1] > 0.01) & (al > 0.0))[0]]
        monkeypatch.setattr(pl, "catch_ok", lambda pts, other, qo: (
            pts[:, 0] < x_other - 1e-9) | np.all(np.isclose(pts, one), axis=1))
        keys = [c for c in pl.key_pose_search("left", q) if not c[-1]]
        assert np.allclose(keys[0][0], one) and keys[0][3] > 0.0
        assert len(keys) > 1 and all(c[0][0] < x_other for c in keys[1:])


def test_ending_condition_and_initial_D():
    R, H = 0.05, 0.2
    assert segment_hits_cylinder([-0.1, 0.06, -0.01], [-0.1, -0.06, -0.01], 0.2, H)
    assert not segment_hits_cylinder([-0.1, 0.06, 0.01], [0.1, 0.06, 0.01], R, H)
    # out line in front of the cylinder, grippers ahead and below the top: inserted
    assert ring_inserted([0.07, 0.06, -0.01], [0.07, -0.06, -0.01],
                         [0.06, 0.06, -0.01], [0.06, -0.06, -0.01], R, H)
    # out line across the cylinder: not inserted
    assert not ring_inserted([0.0, 0.06, -0.01], [0.0, -0.06, -0.01],
                             [0.06, 0.06, -0.01], [0.06, -0.06, -0.01], R, H)
    # above the top: not inserted
    assert not ring_inserted([0.07, 0.06, 0.01], [0.07, -0.06, 0.01],
                             [0.06, 0.06, 0.01], [0.06, -0.06, 0.01], R, H)
    t = TaskParams()
    assert initial_D([-0.1, 0.05, 0.01], [-0.1, -0.05, 0.01], 0.1, t) == pytest.approx(0.02)
    assert initial_D([-0.1, 0.05, -0.01], [-0.1, -0.05, -0.01], 0.1, t) == pytest.approx(0.1)


def test_grasp_orientation_points_down_the_axis(pr2):
    r = grasp_rotation_cyl(pr2)
    np.testing.assert_allclose(r @ pr2.approach_axis, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(r @ pr2.strand_axis, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@pytest.mark.parametrize("deg", [0.0, 30.0, 90.0])
def test_tilted_grasp_is_mirror_symmetric_about_the_strand(pr2, deg):
    # the approach axis written out by hand: down the cylinder axis (-z), turned about x
    # towards the other gripper by the tilt; the strand stays along +x for both grippers
    t = np.radians(deg)
    rl, rr = grasp_rotation_cyl(pr2, "left", t), grasp_rotation_cyl(pr2, "right", t)
    np.testing.assert_allclose(rl @ pr2.approach_axis, [0, -np.sin(t), -np.cos(t)], atol=1e-12)
    np.testing.assert_allclose(rr @ pr2.approach_axis, [0, np.sin(t), -np.cos(t)], atol=1e-12)
    for r in (rl, rr):
        np.testing.assert_allclose(r @ pr2.strand_axis, [1, 0, 0], atol=1e-12)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
    # mirror in the x-z plane: M rl M maps every tool axis like rr up to the mirror's
    # flip of the third (cross-product) axis
    m = np.diag([1.0, -1.0, 1.0])
    for v in (pr2.approach_axis, pr2.strand_axis):
        np.testing.assert_allclose(m @ rl @ v, rr @ v, atol=1e-12)
    with pytest.raises(ValueError, match="arm must be one of"):
        grasp_rotation_cyl(pr2, "middle")


def test_planner_holds_the_tilted_grasp(tmp_path):
    # the IK of the start pose reaches the tilted orientation: the gripper's approach
    # axis read back from forward kinematics, in the cylinder frame
    import dataclasses

    from chompjax.task import Planner

    sc = load_scenario("pr2-paper")
    sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, grasp_tilt_deg=30.0))
    pl = Planner(sc)
    t = np.radians(30.0)
    for arm, sgn in (("left", -1.0), ("right", 1.0)):
        q, ok = pl.solve_ik(arm, np.asarray(sc.start_left if arm == "left" else sc.start_right),
                            pl.robot.home(arm))
        assert ok[0]
        _, r = pl.robot.fk(arm, q[0])
        a = pl.cyl_rot.T @ np.asarray(r) @ pl.robot.approach_axis
        np.testing.assert_allclose(a, [0, sgn * np.sin(t), -np.cos(t)], atol=2e-2)
        s = pl.cyl_rot.T @ np.asarray(r) @ pl.robot.strand_axis
        np.testing.assert_allclose(s, [1, 0, 0], atol=2e-2)


def _bad(tmp_path, capsys, edit, name="bad.toml"):
    """``chompjax plan`` on an edited pr2-paper file: exit code 2, no output folder."""
    from chompjax.cli import main

    src = open(load_scenario("pr2-paper").source).read()
    path = tmp_path / name
    path.write_text(edit(src))
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["plan", str(path), "--out", str(out), "--no-html"]) == 2
    assert not out.exists()
    return capsys.readouterr().err


def test_bad_inputs_give_clear_errors_and_no_files(tmp_path, capsys):
    err = _bad(tmp_path, capsys, lambda s: s.replace('preset = "pr2-paper"',
                                             'preset = "pr2-paper"\nd_ring = 0.2'))
    assert "already larger than the cylinder" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("D_max = 1.3", "D_max = 0.5"))
    assert "D_max" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("catch_depth = 0.004",
                                             "catch_depth = 0.03"))
    assert "catch_depth" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("dX_max = 0.06", "dX_max = 0.01"))
    assert "dX_max" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("top_centre = [0.60, 0.0, 0.75]",
                                             "top_centre = [2.5, 0.0, 0.75]"))
    assert "out of reach" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("radius = 0.05", "radius = \"big\""))
    assert "cylinder.radius" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("w_c = 1.0", "w_c = -1.0"))
    assert "weights.w_c" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace("w_e = 0.001", "w_e = nan"))
    assert "weights.w_e" in err
    err = _bad(tmp_path, capsys, lambda s: s + "\n[task]\n")
    assert "not valid TOML" in err
    err = _bad(tmp_path, capsys, lambda s: s.replace('preset = "pr2-paper"',
                                             'preset = "pr2-paper"\nelongation_at_break = 0.0001'))
    assert "elongation" in err
    for bad in ("120.0", '"steep"'):
        err = _bad(tmp_path, capsys, lambda s: s.replace("grasp_tilt_deg = 90.0",
                                                 f"grasp_tilt_deg = {bad}"))
        assert "task.grasp_tilt_deg" in err
    for old, new, what in (("length = 0.05", "length = -0.05", "holder.length"),
                           ("length = 0.05", "length = 0.5", "holder length"),
                           ("radius = 0.004", "colour = 1", "holder.colour"),
                           ("eyelet_at = 0.0", "eyelet_at = 2.0", "holder eyelet_at")):
        err = _bad(tmp_path, capsys, lambda s: s.replace(old, new))
        assert what in err, err


def test_unknown_scenario_and_missing_file(tmp_path):
    from chompjax.scenario import builtin_scenarios

    assert {"pr2-paper", "baxter-nitrile", "baxter-silicone",
            "baxter-rubber-band"} <= set(builtin_scenarios())
    with pytest.raises(ValueError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    with pytest.raises(FileNotFoundError, match="missing.toml"):
        load_scenario(str(tmp_path / "missing.toml"))


def test_report_json_is_valid(pr2_plan_dir):
    rep = json.load(open(os.path.join(pr2_plan_dir, "report.json")))
    assert rep["scenario"] == "pr2-paper" and isinstance(rep["steps"], list)


def test_baxter_scenarios_share_the_nitrile_plan():
    # section 7: one plan, computed for the stiffest ring (nitrile), executed with all
    # three objects; the three built-ins are the same planning problem, so the
    # baxter-nitrile insertion above covers them (chompjax validate --ring replays it)
    import dataclasses

    scs = [load_scenario(f"baxter-{k}") for k in ("nitrile", "silicone", "rubber-band")]
    strip = [dataclasses.replace(s, name="", source="") for s in scs]
    assert all(s.ring.name == "nitrile" for s in scs)
    for s in strip[1:]:
        assert s.cylinder == strip[0].cylinder and s.task == strip[0].task
        assert s.start_left == strip[0].start_left and s.start_right == strip[0].start_right
        assert float(s.ring.d_ring) == float(strip[0].ring.d_ring)
        assert float(s.ring.youngs_modulus) == float(strip[0].ring.youngs_modulus)


def test_a_search_without_key_poses_says_which_filter_left_none(tmp_path):
    """A 40 mm ring held 70 mm apart (pr2-paper's 15 mm gap beside a 20 mm cylinder):
    after two fall-backs no candidate within D_max = 1.3 d_ring of the other gripper is
    clear of the cylinder, and the planner says which filter left none."""
    from chompjax.task import Planner

    src = open(load_scenario("pr2-paper").source).read()
    src = (src.replace("radius = 0.05\n", "radius = 0.02\n", 1)
           .replace("left = [-0.05, 0.065, 0.01]", "left = [-0.02, 0.035, 0.01]")
           .replace("right = [-0.05, -0.065, 0.01]", "right = [-0.02, -0.035, 0.01]")
           .replace('preset = "pr2-paper"', 'preset = "pr2-paper"\nd_ring = 0.0396'))
    path = tmp_path / "small.toml"
    path.write_text(src)
    pl = Planner(with_planner(load_scenario(str(path)), n=100, max_iters=150))
    said = []
    plan = pl.plan(progress=said.append)
    assert not plan.inserted
    counts = dict(pl.search_counts.left)
    assert list(counts) == ["reachable at D >= the step's initial D", "clear of the cylinder",
                            "clear of the other arm", "on its own side",
                            "keeping the catch rules"]
    left = list(counts.values())
    assert left == sorted(left, reverse=True) and left[-1] == 0 and left[0] > 0
    assert "no feasible key pose (of 84 candidates: " in said[-1], said
    assert "clear of the cylinder" in said[-1]


def test_the_search_beyond_D_max_keeps_the_grid_size_and_stops_at_D_extend(tmp_path):
    import dataclasses

    from chompjax.key_poses import _D_grids

    task = load_scenario("pr2-paper").task
    d = 0.1
    base, *more = _D_grids(d, dataclasses.replace(task, D_extend=0.0))
    assert not more and base[0] == pytest.approx(task.D_init * d)
    assert base[-1] == pytest.approx(task.D_max * d)
    grids = _D_grids(d, dataclasses.replace(task, D_extend=2.0))
    assert len(grids) > 1 and all(len(g) == len(base) for g in grids)   # one IK shape
    ext = np.concatenate(grids[1:])
    assert ext.min() > task.D_max * d and ext.max() == pytest.approx(2.0 * d)
    assert np.all(np.diff(np.concatenate(grids)) >= -1e-12)             # D grows
    src = open(load_scenario("pr2-paper").source).read()
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("D_extend = 2.0", "D_extend = 1.1"))
    with pytest.raises(ValueError, match=r"task.D_extend \(1.1\) must be 0 \(off\) or exceed"):
        load_scenario(str(bad))


def test_drape_holds_is_coulomb_friction_at_the_rim():
    """A drape whose ends hang straight down below its rim points: the strand pulls each
    rim point with T (e - z) (e the chord's direction), so its pull along the rim's
    tangent t is T |e.t| and across the edge T sqrt(2 - (e.t)^2): it holds while mu is at
    least their ratio. Through the centre e.t = 0 (holds without friction); near the edge
    of the disk e.t -> 1 (ratio -> 1)."""
    from chompjax.task import drape_holds

    R = 0.05
    for d in (0.0, 0.02, 0.04, 0.049):               # the chord's distance from the axis
        h = np.sqrt(R * R - d * d)
        c1, c2 = np.array([-d, h, 0.0]), np.array([-d, -h, 0.0])
        a, b = c1 - [0, 0, 0.03], c2 - [0, 0, 0.03]   # straight below the rim points
        et = abs(np.array([0.0, -1.0]) @ (np.array([-c1[1], c1[0]]) / R))
        assert et == pytest.approx(d / R)
        mu_star = et / np.sqrt(2 - et * et)
        assert drape_holds(a, b, R, mu_star * 1.01 + 1e-9)
        if d > 0:
            assert not drape_holds(a, b, R, mu_star * 0.99)
    # batched, and a chord that misses the disk has nothing to slide off
    a = np.array([[-0.06, 0.03, -0.01], [0.0, 0.07, -0.01]])
    b = np.array([[-0.06, -0.03, -0.01], [0.0, -0.07, -0.01]])
    np.testing.assert_array_equal(drape_holds(a, b, R, 0.0), [True, True])
    # ends just below the top, across the middle: a slight bend, little sideways pull
    assert drape_holds(np.array([-0.02, 0.06, -0.005]), np.array([-0.02, -0.06, -0.005]), R,
                       0.3)


@pytest.mark.parametrize("retries", [1, 4])
def test_a_step_in_collision_tries_task_retries_key_poses_then_stops(retries, monkeypatch,
                                                                     tmp_path):
    """Sec. 5: a trajectory in collision is discarded and the next key pose of the search
    planned, ``task.retries`` of them; then the assembly stops. The solve is replaced by
    one that is never collision-free, the search by six stand-in key poses."""
    import dataclasses
    from types import SimpleNamespace

    from chompjax import task as task_mod

    sc = load_scenario("pr2-paper")
    sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, retries=retries))
    pl = task_mod.Planner(sc)
    q0 = {a: np.asarray(pl.robot.home(a), float) for a in ("left", "right")}
    cands = [(np.full(3, 0.01 * k), q0["left"], 0.1, 0.0, False) for k in range(6)]
    monkeypatch.setattr(pl, "key_pose_search", lambda arm, q, state=None: cands)
    monkeypatch.setattr(pl, "problem", lambda *a, **k: None)
    monkeypatch.setattr(pl, "catch_path_ok", lambda *a, **k: True)
    fail = SimpleNamespace(_asdict=lambda: {"trajectory": np.stack([q0["left"]] * 3),
                                            "collision_free": np.asarray(False),
                                            "min_clearance": np.asarray(-0.01),
                                            "max_deformation": np.asarray(0.0)})
    monkeypatch.setattr(task_mod, "_solve", lambda prob, params: fail)
    said = []
    plan = pl.plan(progress=said.append, q_start=q0)
    assert not plan.steps and not plan.inserted
    assert sum("in collision" in m for m in said) == retries
    assert said[-1] == "step 1: left arm: no collision-free trajectory; stopping"
    src = open(sc.source).read()
    for bad in ("0", "2.5"):
        path = tmp_path / f"retries{bad}.toml"
        path.write_text(src.replace("[task]\n", f"[task]\nretries = {bad}\n", 1))
        with pytest.raises(ValueError, match=rf"task.retries must be .*got {bad}$"):
            load_scenario(str(path))


def test_max_strain_refuses_key_poses_and_steps_that_stretch_the_ring_more(monkeypatch):
    """``task.max_strain``: candidates whose model x_d exceeds it of L0 leave the search
    (in order, counted), and a step whose trajectory's x_d exceeds it is discarded."""
    import dataclasses
    from types import SimpleNamespace

    from chompjax import task as task_mod

    sc = load_scenario("pr2-paper")
    sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, max_strain=0.2))
    pl = task_mod.Planner(sc)
    L0 = float(re.rest_length(sc.ring))
    x_d = {3: 0.1 * L0, 0: 0.3 * L0, 5: 0.2 * L0, 2: -0.01}
    pts = np.array([[k, 0.0, 0.0] for k in range(6)], float)
    pl.search_counts = task_mod.SearchCounts(5)
    order = np.array([3, 0, 5, 2])
    kept = pl._within_strain(pts, order, np.array([x_d[k] for k in order]))
    assert kept.tolist() == [3, 5, 2]
    assert str(pl.search_counts).endswith(": 2 stretching the ring at most 0.2 of L0")
    q0 = {a: np.asarray(pl.robot.home(a), float) for a in ("left", "right")}
    cands = [(np.zeros(3), q0["left"], 0.1, 0.0, False)] * 4
    monkeypatch.setattr(pl, "key_pose_search", lambda arm, q, state=None: cands)
    monkeypatch.setattr(pl, "problem", lambda *a, **k: None)
    far = SimpleNamespace(_asdict=lambda: {"trajectory": np.stack([q0["left"]] * 3),
                                           "collision_free": np.asarray(True),
                                           "min_clearance": np.asarray(0.01),
                                           "max_deformation": np.asarray(0.25 * L0)})
    monkeypatch.setattr(task_mod, "_solve", lambda prob, params: far)
    said = []
    plan = pl.plan(progress=said.append, q_start=q0)
    assert not plan.steps
    assert sum("more than task.max_strain = 0.2 of L0" in m for m in said) == sc.task.retries


def test_a_sliding_holder_takes_eq_9_and_refuses_what_assumes_a_firm_grasp(tmp_path):
    firm = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples", "pr2-paper-firm.toml")
    src = open(firm).read()
    assert load_scenario(firm).holder.grasp == "firm"
    assert load_scenario(firm).task.ring_model == "held"
    shipped = load_scenario("pr2-paper")
    assert shipped.holder.grasp == "sliding" and shipped.task.ring_model == "sliding"
    slide = src.replace("radius = 0.004\n", "radius = 0.004\ngrasp = \"sliding\"\n", 1)
    f = tmp_path / "s.toml"
    f.write_text(slide)
    sc = load_scenario(str(f))
    assert sc.holder.grasp == "sliding" and sc.task.ring_model == "sliding"
    for extra, match in (("ring_model = \"held\"\n", "ring_model = 'held' assumes the firm"),
                         ("ending = \"replay\"\n", "ending = 'replay' is not available")):
        f.write_text(slide.replace("[task]\n", "[task]\n" + extra, 1))
        with pytest.raises(ValueError, match=match):
            load_scenario(str(f))
    f.write_text(src.replace("radius = 0.004\n", "radius = 0.004\ngrasp = \"glue\"\n", 1))
    with pytest.raises(ValueError, match="holder grasp must be one of .*got 'glue'"):
        load_scenario(str(f))


def test_the_holders_eyelet_reaches_the_ring_model_and_the_eyelets_ending(tmp_path):
    """[holder] eyelet_at sets the ring's eyelet (Ring.eyelet_at, the sliding model's
    grasp points); a value off the bar, and the eyelets' ending without a sliding grasp,
    are refused by name."""
    firm = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples", "pr2-paper-firm.toml")
    src = open(firm).read()
    f = tmp_path / "s.toml"
    slide = src.replace("radius = 0.004\n", "radius = 0.004\ngrasp = \"sliding\"\n"
                        "eyelet_at = 0.0\n", 1)
    f.write_text(slide.replace("[task]\n", "[task]\nending = \"eyelets\"\n", 1))
    sc = load_scenario(str(f))
    assert float(sc.ring.eyelet_at) == 0.0 and sc.task.ending == "eyelets"
    assert float(load_scenario(firm).ring.eyelet_at) == re.EYELET_AT       # the default
    from chompjax.robots import Holder  # (robots keeps its own copy: no jax import)
    assert Holder(0.05).eyelet_at == re.EYELET_AT
    assert float(load_scenario("pr2-paper").ring.eyelet_at) == 0.0
    g_in, g_out = jnp.array([0.0, 0.05, 0.0]), jnp.array([0.02, 0.05, 0.0])
    a, b = re.eyelet_points(g_in, g_out, sc.ring.eyelet_at)
    np.testing.assert_allclose(0.5 * (np.asarray(a) + np.asarray(b)), g_in, atol=1e-12)
    f.write_text(slide.replace("eyelet_at = 0.0", "eyelet_at = 1.5"))
    with pytest.raises(ValueError, match="holder eyelet_at must be a number in \\[0, 1\\].*1.5"):
        load_scenario(str(f))
    f.write_text(src.replace("[task]\n", "[task]\nending = \"eyelets\"\n", 1))
    with pytest.raises(ValueError, match="ending = 'eyelets' .* needs \\[holder\\] grasp"):
        load_scenario(str(f))
    with pytest.raises(ValueError, match="eyelet_at must be in \\[0, 1\\]"):
        dataclasses.replace(sc.ring, eyelet_at=-0.5)


def test_the_holders_eyelet_kind_reaches_the_replay(tmp_path):
    """[holder] eyelet ("fixed", the default, or "swivel") is the scenario's eyelet and
    the replay's (the validate default); another value is refused by name, in the
    scenario, the Holder and the replay's model."""
    from chompjax import physics
    from chompjax.robots import Holder

    firm = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        "examples", "pr2-paper-firm.toml")
    src = open(firm).read()
    f = tmp_path / "s.toml"
    assert load_scenario(firm).eyelet == "fixed" and Holder(0.05).eyelet == "fixed"
    slide = src.replace("radius = 0.004\n", "radius = 0.004\ngrasp = \"sliding\"\n", 1)
    f.write_text(slide.replace("grasp = \"sliding\"\n", "grasp = \"sliding\"\n"
                               "eyelet = \"swivel\"\n", 1))
    assert load_scenario(str(f)).eyelet == "swivel"
    f.write_text(slide.replace("grasp = \"sliding\"\n", "grasp = \"sliding\"\n"
                               "eyelet = \"hook\"\n", 1))
    with pytest.raises(ValueError, match="holder eyelet must be one of .*got 'hook'"):
        load_scenario(str(f))
    with pytest.raises(ValueError, match="eyelet must be one of .*got 'hook'"):
        physics.build_model(re.RINGS["pr2-paper"], 0.05, 0.2, (0.0, 0.0, -9.81),
                            grasp="sliding", eyelet="hook")
    rm = physics.build_model(re.RINGS["pr2-paper"], 0.05, 0.2, (0.0, 0.0, -9.81),
                             grasp="sliding", eyelet="swivel")
    assert rm.swivel
    assert not physics.build_model(re.RINGS["pr2-paper"], 0.05, 0.2, (0.0, 0.0, -9.81),
                                   eyelet="swivel").swivel          # a firm grasp has none


def test_wall_key_poses_keep_the_bar_off_the_wall_and_advance_dX_to_dX_max():
    """task.key_pose = "wall": each candidate's cross-bar is at least R + bar_clear from
    the axis (the least |y| on it: tangent beside the cylinder, its end on the circle
    ahead of it), on the mover's own side, dX to dX_max ahead, not below z_min."""
    from chompjax.key_poses import WALL_GAPS, wall_candidates, wall_y

    R, bc, g, y0 = 0.05, 0.007, 0.02, 0.0055
    x = np.linspace(-0.08, 0.1, 37)
    y = wall_y(x, R, bc, g, y0)
    near = np.clip(0.0, x - g / 2, x + g / 2)
    free = y > y0 + 1e-12                     # on the circle where y_min does not bind
    np.testing.assert_allclose(np.hypot(near[free], y[free]), R + bc, atol=1e-12)
    assert np.all(np.hypot(near[~free], y0) >= R + bc - 1e-12) and (~free).any()
    assert np.all(y >= y0) and y[np.abs(x) <= g / 2].min() == pytest.approx(R + bc)
    task = TaskParams(dX=0.02, dX_max=0.06, z_min=-0.012, dz=0.007)
    pm, po = np.array([0.0, 0.06, -0.011]), np.array([0.01, -0.06, -0.011])
    pts, D, al = wall_candidates(pm, po, R, bc, g, y0, task)
    assert len(pts) == 5 * len(WALL_GAPS)
    adv = pts[:, 0] - pm[0]
    assert adv.min() == pytest.approx(0.02) and adv.max() == pytest.approx(0.06)
    assert np.all(pts[:, 1] > 0) and np.all(pts[:, 2] == pytest.approx(-0.012))
    gap = np.hypot(np.clip(0.0, pts[:, 0] - g / 2, pts[:, 0] + g / 2), pts[:, 1]) - (R + bc)
    assert gap.min() > 0.0 and gap.max() <= WALL_GAPS.max() + 1e-12
    np.testing.assert_allclose(D, np.linalg.norm(pts - po, axis=1))
    right = wall_candidates(po, pm, R, bc, g, y0, task)[0]
    assert np.all(right[:, 1] < 0)


def test_wall_lift_puts_the_key_poses_behind_it_above_the_top_face():
    """task.wall_lift: the wall key poses behind x = wall_lift_x R are wall_lift above
    the top face, those ahead at z_min; off (0), dz below the other but not below z_min."""
    from chompjax.key_poses import wall_candidates, wall_heights

    R = 0.05
    x = np.array([-0.03, 0.0, 0.0249, 0.0251, 0.06])
    off = TaskParams(z_min=-0.005, dz=0.007)
    np.testing.assert_allclose(wall_heights(x, 0.004, R, off), -0.003)
    np.testing.assert_allclose(wall_heights(x, -0.004, R, off), -0.005)
    lift = dataclasses.replace(off, wall_lift=0.004, wall_lift_x=0.5)
    np.testing.assert_allclose(wall_heights(x, 0.004, R, lift),
                               [0.004, 0.004, 0.004, -0.005, -0.005])
    task = dataclasses.replace(lift, dX=0.02, dX_max=0.06)
    pm, po = np.array([0.0, 0.06, -0.005]), np.array([0.01, -0.06, -0.005])
    pts = wall_candidates(pm, po, R, 0.007, 0.02, 0.0055, task)[0]
    behind = pts[:, 0] < 0.025
    assert behind.any() and (~behind).any()
    assert np.all(pts[behind, 2] == 0.004) and np.all(pts[~behind, 2] == -0.005)


def test_loop_through_two_eyelets_is_the_convex_hull():
    """key_poses.loop_through against the convex hull of a 2000-gon and the two points
    (scipy), and against ending_floor.hull_perimeter_pair for mirror-image points."""
    from scipy.spatial import ConvexHull

    from chompjax.ending_floor import hull_perimeter_pair
    from chompjax.key_poses import loop_through

    r = 0.0515
    th = np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)
    circle = r / np.cos(np.pi / 2000) * np.column_stack([np.cos(th), np.sin(th)])
    for a, b in (([0.043, 0.043], [0.074, -0.006]), ([0.035, 0.06], [0.066, -0.02]),
                 ([0.06, 0.006], [0.06, -0.006])):
        pts = np.vstack([circle, a, b])
        v = pts[ConvexHull(pts).vertices]
        hull = np.linalg.norm(np.roll(v, -1, 0) - v, axis=1).sum()
        assert loop_through(np.array(a), np.array(b), r) == pytest.approx(hull, abs=2e-5)
    assert loop_through(np.array([0.06, 0.01]), np.array([0.06, -0.01]), r) == \
        pytest.approx(float(hull_perimeter_pair(0.06, 0.01, r)), abs=1e-12)


def test_ending_candidates_end_the_assembly_with_the_least_loop():
    """Each found candidate's eyelet chord clears the disk, its bar clears the wall, it
    advances at most adv_max; the first is within 1 mm of loop of a 10x finer search;
    with the other grasp point behind the axis none is found."""
    from chompjax.catch import chord_axis_distance
    from chompjax.key_poses import ending_candidates, loop_through

    R, r_loop, bc, g, at, y0 = 0.053, 0.0545, 0.007, 0.02, 0.0, 0.0055
    off = (at - 0.5) * g
    pm, e_o = np.array([0.054, -0.042, -0.005]), np.array([0.043, 0.043, -0.005])
    pts, found = ending_candidates(pm, e_o, R, r_loop, bc, g, at, y0, -0.005, 0.03)
    assert found.all() and np.all(pts[:, 2] == -0.005)
    e = pts[:, :2] + [off, 0.0]
    assert np.all(chord_axis_distance(e, np.broadcast_to(e_o[:2], e.shape))[0] >= R)
    near = np.clip(0.0, pts[:, 0] - g / 2, pts[:, 0] + g / 2)
    assert np.all(np.hypot(near, pts[:, 1]) >= R + bc - 1e-12)
    assert np.all((pts[:, 0] > pm[0]) & (pts[:, 0] <= pm[0] + 0.03 + 1e-12))
    assert np.all(pts[:, 1] < 0)
    loops = loop_through(np.broadcast_to(e_o[:2], e.shape), e, r_loop)
    assert np.all(np.diff(loops) >= -1e-12)
    fine, _ = ending_candidates(pm, e_o, R, r_loop, bc, g, at, y0, -0.005, 0.03, n=1,
                                grid=401)
    best = loop_through(e_o[:2], fine[0, :2] + [off, 0.0], r_loop)
    assert best <= loops[0] <= best + 1e-3
    # the dX of this step would have put the eyelet 21 mm off the front wall
    far = loop_through(e_o[:2], np.array([0.074, -0.006]), r_loop)
    assert loops[0] < far - 0.005
    _, none = ending_candidates(pm, np.array([-0.02, 0.06, -0.005]), R, r_loop, bc, g, at,
                                y0, -0.005, 0.03)
    assert not none.any()


def test_wall_lift_fields_are_checked(tmp_path):
    """A negative lift or a lift_x outside [-1, 1] R is refused, naming the value."""
    from chompjax.scenario import builtin_scenarios

    src = open(builtin_scenarios()["pr2-paper"], encoding="utf-8").read()
    f = tmp_path / "s.toml"
    f.write_text(src.replace("wall_lift = 0.004", "wall_lift = -0.002"))
    with pytest.raises(ValueError, match="task.wall_lift must be >= 0.0, got -0.002"):
        load_scenario(str(f))
    f.write_text(src.replace("wall_lift_x = 0.5", "wall_lift_x = 1.5"))
    with pytest.raises(ValueError, match="wall_lift_x must lie in \\[-1, 1\\].*got 1.5"):
        load_scenario(str(f))
    assert load_scenario("pr2-paper").task.wall_lift == pytest.approx(0.004)


def _eyelet_rules(grasp: str):
    """CatchRules on pr2-paper's ring and cylinder with a holder of ``grasp``."""
    import types

    from chompjax.catch import CatchRules
    from chompjax.robots import Holder

    rules = CatchRules()
    rules.sc = types.SimpleNamespace(task=TaskParams(), holder=Holder(0.05, grasp=grasp),
                                     grasp=grasp)
    rules.cyl = types.SimpleNamespace(radius=0.05, height=0.25)
    rules.ring = re.RINGS["pr2-paper"]
    return rules


def test_a_sliding_grasp_keeps_the_catch_rules_on_its_eyelets():
    from chompjax.catch import eyelet_point

    rules = _eyelet_rules("sliding")
    h = 0.5 * rules.ring.g_w

    def holds(x, y, z, rules=rules):
        """Both grippers at x, +-y, z, the grasp segments along +x."""
        m = [np.array([[x - h, y, z]]), np.array([[x + h, y, z]])]
        o = [np.array([x - h, -y, z]), np.array([x + h, -y, z])]
        return bool(rules.catch_holds("left", *m, *o, 0.003)[0])

    e = eyelet_point([-0.055, 0.0, 0.0], [-0.035, 0.0, 0.0])
    np.testing.assert_allclose(e, [-0.055 + re.EYELET_AT * 0.02, 0.0, 0.0])
    # the eyelets 10 mm inside the back edge hold the catch above the top and below it
    # (s_out draped or the ring slack); 5 mm further in the firm grasp's inside chord is
    # inside the footprint, which its rules refuse, and the eyelets' rules still hold
    x0 = -0.04 - (re.EYELET_AT - 0.5) * rules.ring.g_w
    assert holds(x0, 0.065, 0.01) and holds(x0, 0.065, -0.02)
    assert not holds(x0 + 0.005, 0.065, 0.01, _eyelet_rules("firm"))
    assert holds(x0 + 0.005, 0.065, 0.01)
    # the eyelets' chord behind the back edge (s_out not over the top) or ahead of the axis
    assert not holds(-0.06, 0.065, 0.01) and not holds(0.01, 0.065, 0.01)
    # the grippers 0.18 m apart deep below the top: the ring taut, s_out's shortest path
    # round the back, not over the top face
    assert not holds(x0, 0.09, -0.1)


def test_the_eyelets_catch_rule_is_behind_the_axis_over_the_top_face():
    from chompjax.catch import EYELET_CATCH_INSIDE, eyelets_keep_catch

    R, t = 0.05, 0.003
    inside = EYELET_CATCH_INSIDE * R + t                # 8 mm
    y = np.array([0.0, 0.07, 0.0])
    xs = np.array([-0.049, -R + inside - 5e-4, -R + inside + 5e-4, -0.01, 0.001, -0.06])
    a = np.stack([[x, 0.0, 0.01] for x in xs]) + y
    b = a - 2 * y
    # inside the back edge by more than t + EYELET_CATCH_INSIDE R and behind the axis:
    # kept; on the edge, within that margin of it, ahead of the axis or behind the disk: not
    np.testing.assert_array_equal(eyelets_keep_catch(a, b, R, t),
                                  [False, False, True, True, False, False])
    # a chord at an angle: its point nearest the axis decides (here 2 cm behind it)
    assert bool(eyelets_keep_catch([-0.04, 0.07, 0.0], [0.0, -0.07, 0.0], R, t))


@pytest.mark.parametrize("ending, inserted", [("paper", True), ("eyelets", False)])
def test_the_eyelets_ending_waits_for_their_chord_to_clear_the_disk(ending, inserted):
    """Grippers beside the cylinder's front, each g_out 2 mm in front of the wall (x = R +
    2 mm) and its eyelet at the bar's inside end 20 mm behind: g_out's chord clears the
    disk (sec. 4.2 as printed says inserted), the eyelets' chord crosses it, s_out still
    draped over the top face between them (task.ending = "eyelets" says not yet)."""
    import dataclasses as dc
    import types

    rules = _eyelet_rules("sliding")
    rules.ring = dc.replace(re.RINGS["pr2-paper"], eyelet_at=0.0)
    rules.sc.task = TaskParams(ending=ending, catch_depth=0.004, z_min=-0.005)
    pts = {"left": (np.array([0.032, 0.03, -0.005]), np.array([0.052, 0.03, -0.005])),
           "right": (np.array([0.032, -0.03, -0.005]), np.array([0.052, -0.03, -0.005]))}
    rules.grasp_points_cyl = lambda arm, q: q
    rules.grasp_cyl = lambda arm, q: 0.5 * (q[0] + q[1])
    assert rules.inserted(types.MappingProxyType(pts)) is inserted
    far = {k: (a + [0.025, 0, 0], b + [0.025, 0, 0]) for k, (a, b) in pts.items()}
    assert rules.inserted(far) is True               # both chords clear: inserted either way
