"""The ending by replay (``task.ending = "replay"``, chompjax.release_probe): the physics
replay driven step by step while the plan is made, and a release test after each step."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

import chompjax  # noqa: F401
from chompjax import physics
from chompjax import release_probe as rp
from chompjax.report import load_plan_scenario
from chompjax.scenario import load_scenario

PTS = ("gl_in", "gl_out", "gr_in", "gr_out")
SPEED = 3.0       # replay speed of the step-by-step probe and the whole replay beside it


@pytest.mark.xdist_group("pr2_plan")
def test_probe_driven_step_by_step_gives_the_replays_verdict(pr2_plan_dir):
    """Driven one step at a time along the CI pr2-paper plan, the probe's release test
    after the last step is the whole replay's verdict (physics.validate at the same pace,
    with the probe's firm grasp), and after step 2 (the ring still above and behind the
    cylinder) not inserted.

    Both played 3x as fast as planned (``SPEED``), for the suite's time: measured on the
    CI plan, inserted both ways at 1x, 3x and 5x (winding -1, final strain 0.35-0.49 %),
    71 s of replay at 1x against 30 s at 3x."""
    arr, _, sc = load_plan_scenario(pr2_plan_dir, PTS + ("step",))
    steps, t = np.asarray(arr["step"]), np.asarray(arr["t"])
    probe = rp.release_probe(sc)
    with pytest.raises(ValueError, match="not been driven"):
        rp.release_verdict(probe)
    verdicts, over = {}, {}
    for s in range(1, int(steps.max()) + 1):
        idx = np.nonzero(steps == s)[0]
        idx = np.concatenate([[idx[0] - 1], idx])       # from the previous step's end
        seg = (t[idx] / SPEED, {k: np.asarray(arr[k])[idx] for k in PTS})
        if s == 3:       # a fork tried on step 3 goes on apart from the probe
            f = rp.fork(probe)
            pos = probe.rm.data.flexvert_xpos.copy()
            rp.drive(f, *seg)
            assert f.t_plan > probe.t_plan
            np.testing.assert_array_equal(probe.rm.data.flexvert_xpos, pos)
        rp.drive(probe, *seg)
        over[s] = rp.s_out_over_top(probe)
        if s in (2, int(steps.max())):
            verdicts[s] = rp.release_verdict(probe)
    assert probe.t_plan == pytest.approx(float(t[-1]) / SPEED)
    assert not verdicts[2]["inserted"] and verdicts[2]["winding_number"] == 0
    # the catch keeps s_out over the top face (the replay ending's catch test); inserted,
    # the ring is below it
    print(over)
    assert min(over[s] for s in range(1, 5)) >= rp.CATCH_OVER_TOP
    assert over[int(steps.max())] == 0.0
    # the probe holds the ring's vertices (the firm grasp, physics.build_model's default):
    # the whole replay beside it with the same grasp, not pr2-paper's eyelets
    whole = physics.validate(pr2_plan_dir, realtime_factor=SPEED, settle_s=1.0, write=False,
                             grasp="firm")
    last = verdicts[int(steps.max())]
    print(last, whole["criteria"])
    assert last["inserted"] == whole["inserted_physics"]
    assert last["winding_number"] == whole["criteria"]["winding_number"]
    assert last["final_strain"] == pytest.approx(whole["criteria"]["final_strain"], abs=5e-3)


def _stub_planner(monkeypatch, n_cands: int, caught: bool, **task):
    """A pr2-paper planner with the replay ending (and ``task`` settings) whose key-pose
    search returns ``n_cands`` key poses (key pose k at (k, k, k)), each step solved at
    once as a clear 4-sample trajectory at home, the catch as ``caught``: (planner, q0,
    scenario, the key poses)."""
    from chompjax import task as task_mod

    sc = load_scenario("pr2-paper")
    sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, ending="replay", **task))
    pl = task_mod.Planner(sc)
    q0 = {a: np.asarray(pl.robot.home(a), float) for a in ("left", "right")}
    cands = [(np.full(3, float(k)), q0["left"], 0.1, 0.0, False) for k in range(n_cands)]
    monkeypatch.setattr(pl, "key_pose_search", lambda arm, q, state=None: cands)
    monkeypatch.setattr(pl, "problem", lambda *a, **k: None)
    monkeypatch.setattr(pl, "catch_path_ok", lambda *a, **k: True)
    monkeypatch.setattr(pl, "caught", lambda q: caught)
    ok = SimpleNamespace(_asdict=lambda: {"trajectory": np.stack([q0["left"]] * 4),
                                          "collision_free": np.asarray(True),
                                          "min_clearance": np.asarray(0.01),
                                          "max_deformation": np.asarray(0.0),
                                          "iterations": np.asarray(5)})
    monkeypatch.setattr(task_mod, "_solve", lambda prob, params: ok)
    return pl, q0, sc, cands


def test_replay_ending_ends_at_the_first_release_that_holds(monkeypatch):
    """With ``task.ending = "replay"`` the assembly ends after the first caught step whose
    release test holds in all three probes (the replay's numerics, half its time step,
    twice its vertices; sec. 4.2's test is not asked); every probe is driven along every
    step, its samples continuing in time; the verdicts go into the step record."""
    pl, q0, sc, _ = _stub_planner(monkeypatch, 1, caught=True)
    monkeypatch.setattr(pl, "inserted", lambda q: pytest.fail("sec. 4.2's test asked"))
    probes = tuple(SimpleNamespace(k=k, steps=0) for k in range(3))
    monkeypatch.setattr(rp, "release_probes", lambda sc: probes)
    times = {k: [] for k in range(3)}

    def drive(probe, t, pts):
        times[probe.k].append(np.asarray(t))
        probe.steps += 1

    # the replay's numerics hold from step 3, the twice-vertices probe from step 4
    holds = {0: 3, 1: 3, 2: 4}
    monkeypatch.setattr(rp, "drive", drive)
    # the catch steps' copies (the ring not caught before the step): s_out stays on top
    monkeypatch.setattr(rp, "fork", lambda p: SimpleNamespace(k=p.k, steps=p.steps))
    monkeypatch.setattr(rp, "s_out_over_top", lambda p: 1.0)
    monkeypatch.setattr(rp, "release_verdict", lambda p: {
        "inserted": p.steps >= holds[p.k], "winding_number": 0, "all_below_top": True,
        "flew_off": False, "final_strain": 0.01})
    plan = pl.plan(q_start=q0)
    assert plan.inserted and len(plan.steps) == 4
    assert [s.release["inserted"] for s in plan.steps] == [False, False, True, True]
    assert "refined" not in plan.steps[1].release
    assert plan.steps[2].release["refined"] == [True, False]
    assert plan.steps[3].release["refined"] == [True, True]
    dt = float(sc.planner.dt)
    for k in range(3):
        assert len(times[k]) == 4 and times[k][0][0] == 0.0
        for a, b in zip(times[k], times[k][1:]):
            assert b[0] == pytest.approx(a[-1]) and len(b) == 4
            np.testing.assert_allclose(np.diff(b), dt)


def test_replay_ending_drops_a_catch_step_that_loses_s_out(monkeypatch):
    """With the replay ending, a step taken before the ring is caught is tried on copies of
    the probes (``release_probe.fork``); where any copy has less than ``CATCH_OVER_TOP``
    of s_out over the top face at the step's end the step is dropped and the next key pose
    tried; the kept step's copies replace the probes (not driven again)."""
    pl, q0, sc, cands = _stub_planner(monkeypatch, 3, caught=False, max_steps=1)
    probes = tuple(SimpleNamespace(k=k, tries=0, fork=None) for k in range(3))
    monkeypatch.setattr(rp, "release_probes", lambda sc: probes)
    forks = []

    def fork(p):
        forks.append(SimpleNamespace(k=p.k, tries=len(forks) // 3, fork=True, driven=0))
        return forks[-1]

    def drive(p, t, pts):
        assert p.fork, "a catch step drives copies, not the probes"
        p.driven += 1

    # the first key pose loses s_out in the twice-vertices probe, the second keeps it
    monkeypatch.setattr(rp, "fork", fork)
    monkeypatch.setattr(rp, "drive", drive)
    monkeypatch.setattr(rp, "s_out_over_top",
                        lambda p: 0.1 if (p.tries == 0 and p.k == 2) else 0.5)
    said = []
    plan = pl.plan(q_start=q0, progress=said.append)
    assert len(plan.steps) == 1 and plan.steps[0].attempts == 2
    np.testing.assert_array_equal(plan.steps[0].key_pose, cands[1][0])
    assert any("loses s_out off the top face in the replay" in m for m in said)
    assert len(forks) == 6 and all(f.driven == 1 for f in forks)


def test_ending_choice_is_checked(tmp_path):
    src = open(load_scenario("pr2-paper").source).read()
    path = tmp_path / "bad.toml"
    path.write_text(src.replace('\nending = "eyelets"\n', '\nending = "physics"\n', 1))
    with pytest.raises(ValueError, match=r"task.ending = 'physics' is not one of "
                                         r"\['paper', 'replay', 'eyelets'\]"):
        load_scenario(str(path))


def test_the_batched_sweep_refuses_the_replay_ending(tmp_path):
    """The batched sweep's loop ends members by sec. 4.2's test: a scenario asking for the
    replay's ending is refused there (before anything is written), not run otherwise."""
    from chompjax.sweep import SweepGrid, run_sweep

    sc = load_scenario("pr2-paper")
    sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, ending="replay"))
    out = tmp_path / "sweep"
    with pytest.raises(ValueError, match="task.ending = 'replay' needs mode 'members'"):
        run_sweep(sc, SweepGrid(), str(out), mode="batched")
    assert not out.exists()


def test_release_probes_are_the_refinement_checks_numerics():
    sc = load_scenario("pr2-paper")
    base, half, fine = rp.release_probes(sc)
    assert half.rm.dt == pytest.approx(0.5 * base.rm.dt) and half.rm.n_vert == base.rm.n_vert
    assert fine.rm.n_vert == 2 * base.rm.n_vert
    assert fine.rm.dt == pytest.approx(0.5 * base.rm.dt)       # the same Courant number
