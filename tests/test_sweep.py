"""Weight sweeps: members in worker processes, batched solves, CSV/resume, findings,
several devices."""

import csv
import os
import subprocess
import sys

import numpy as np
import pytest

from chompjax import sweep, sweep_members
from chompjax.scenario import load_scenario, with_planner

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--n", "30", "--max-iters", "30", "--max-steps", "1", "--no-plots"]


def _run(args, env=None, **kw):
    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run([sys.executable, "-m", "chompjax.cli", "sweep", *args],
                          capture_output=True, text=True, cwd=REPO, env=e, timeout=900, **kw)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_grid_members_and_validation():
    g = sweep.SweepGrid()
    assert len(g.members()) == 4 * 3 * 3 * 2 * 3        # w_e (with 0) x w_s x w_c x forms x runs
    with pytest.raises(ValueError, match="w_c"):
        sweep.SweepGrid(w_c=(-1.0,))
    with pytest.raises(ValueError, match="cost form 'fancy'"):
        sweep.SweepGrid(cost_forms=("fancy",))
    sc = load_scenario("pr2-paper")
    with pytest.raises(ValueError, match="sweep mode must be one of"):
        sweep.run_sweep(sc, g, "unused", mode="fancy")
    with pytest.raises(ValueError, match="workers"):
        next(sweep_members.run_members(sc, [], workers=0))


@pytest.fixture(scope="module")
def reduced_sweep(tmp_path_factory):
    """w_e in {0, 0.001}, eq. 17, 1 run, CI-sized, the whole assembly."""
    sc = with_planner(load_scenario("pr2-paper"), n=100, max_iters=150)
    grid = sweep.SweepGrid(w_e=(0.0, 0.001), w_s=(1e-5,), w_c=(1.0,), runs=1,
                           cost_forms=("proposed",))
    out = str(tmp_path_factory.mktemp("sweep"))
    summ = sweep.run_sweep(sc, grid, out, workers=1, show_progress=False)
    return out, summ, sweep.read_rows(summ["csv"]), sc, grid


def test_a_sweep_member_is_the_plan_of_its_weights(reduced_sweep):
    """Run 0 with the scenario's own weights (w_e 0.001, w_s 1e-5, w_c 1, eq. 17) is
    chompjax plan's assembly: the same steps, costs and largest x_d."""
    from chompjax.task import Planner

    _, _, rows, sc, _ = reduced_sweep
    row = {r["w_e"]: r for r in rows}[0.001]
    assert (sc.planner.w_e, sc.planner.w_s, sc.planner.w_c) == (0.001, 1e-5, 1.0)
    plan = Planner(sc).plan()
    assert row["steps"] == len(plan.steps) and row["inserted"] == plan.inserted
    for key, field in (("energy_cost", "energy_cost"), ("collision_cost", "obstacle_cost")):
        assert row[key] == pytest.approx(sum(float(s.result[field]) for s in plan.steps),
                                         rel=1e-6)
    assert row["max_deformation_m"] == pytest.approx(
        max(float(s.result["max_deformation"]) for s in plan.steps), rel=1e-6)


def test_reduced_sweep_rows_and_findings(reduced_sweep):
    out, summ, rows, _, _ = reduced_sweep
    assert len(rows) == 2 and summ["members_run"] == 2
    for r in rows:
        assert np.isfinite(r["energy_cost"]) and np.isfinite(r["collision_cost"])
        assert r["path_left_m"] > 0 and r["path_right_m"] > 0
    prop = {r["w_e"]: r for r in rows if r["cost_form"] == "proposed"}
    assert prop[0.0]["inserted"] and prop[0.001]["inserted"]
    # the paper's finding: the energy term lowers the energy cost and the stretch
    assert prop[0.001]["energy_cost"] < prop[0.0]["energy_cost"]
    assert prop[0.001]["max_deformation_m"] < prop[0.0]["max_deformation_m"]
    md = sweep.tables_markdown(rows, None)
    assert "Table 2: w_e = 0.001" in md and "Findings checked" in md
    verdict = {f.claim: f.holds for f in sweep.findings(rows)}
    assert verdict["w_e > 0 lowers the energy cost vs w_e = 0 (Figs. 9, 10)"] is True
    assert "w_e > 0 lowers the energy cost vs w_e = 0 (Figs. 9, 10) |" in md
    assert summ["peak_rss_mib"] > 0


def test_batched_step_equals_single_solves():
    from chompjax.ring_step import solve_step
    from chompjax.task import Planner

    # more iterations than one piece of the compacted solve (sweep.CHUNK)
    sc = with_planner(load_scenario("pr2-paper"), n=30, max_iters=2 * sweep.CHUNK + 5)
    pl = Planner(sc)
    q = pl.start_configuration()
    P, q_goal, *_ = pl.key_pose_search("left", q)[0]
    prob = pl.problem("left", q["left"], q_goal, q["right"])
    import dataclasses

    import jax

    params = [dataclasses.replace(sc.planner, w_e=w) for w in (0.0, 1e-3, 3e-3)]
    # members differ in their weights and (as in a sweep's runs) in their start
    probs = [dataclasses.replace(prob, q_start=prob.q_start + d) for d in (0.0, 0.01, -0.01)]
    stacked, params_b = sweep.stack_problems(probs), sweep._stack(params)
    # compacted: solved in pieces of CHUNK iterations, the members that are done dropped
    batch = sweep.batched_solve(stacked, params_b, compact=True)
    # mapped (the default on one CPU device): the members one after another in one program
    mapped = sweep.batched_solve(stacked, params_b, mapped=True)
    for b, p in enumerate(params):
        single = solve_step(probs[b], p)
        for res in (batch, mapped):
            np.testing.assert_allclose(np.asarray(res.trajectory[b]),
                                       np.asarray(single.trajectory), atol=1e-9)
            assert int(res.iterations[b]) == int(single.iterations)
    assert len(set(np.asarray(batch.iterations).tolist())) > 1   # some were dropped early
    assert sweep.bucket_sizes(18) == (18, 6) and sweep.bucket_sizes(1) == (1,)
    assert jax.device_count() >= 1
    # only the member fields may differ: another scene in one member is refused
    other = dataclasses.replace(prob, cyl_radius=prob.cyl_radius + 0.01)
    with pytest.raises(ValueError, match="cyl_radius"):
        sweep.stack_problems([prob, other])


def test_resume_in_two_worker_processes_gives_the_rows_of_four_devices(tmp_path):
    """A sweep batched at once on four (host) devices, and the same sweep cut off after
    its first row (the CSV as an interrupted run leaves it: that row, then a torn line)
    and resumed the default way (members one at a time, a worker process per core, each
    row appended as its member finishes): the same rows. The worker processes plan as
    this process and as the batched solve do."""
    grid = ["--w-e", "0,0.002", "--w-s", "1e-5,2e-5", "--w-c", "1", "--runs", "1",
            "--forms", "original", *TINY]
    four = _run([*grid, "--mode", "batched", "--out", str(tmp_path / "four")],
                env={"XLA_FLAGS": os.environ.get("XLA_FLAGS", "")
                     + " --xla_force_host_platform_device_count=4"})
    assert four.returncode == 0, four.stderr
    assert "4 device(s)" in four.stdout
    lines = (tmp_path / "four" / "sweep.csv").read_text().splitlines(keepends=True)
    assert len(lines) == 5
    out = tmp_path / "sw"
    out.mkdir()
    csv_path = out / "sweep.csv"
    csv_path.write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    assert len(sweep.read_done(str(csv_path))) == 1
    res = _run([*grid, "--mode", "members", "--workers", "2", "--out", str(out), "--resume"])
    assert res.returncode == 0, res.stderr
    # the torn line dropped before the first row appended: five whole lines
    assert csv_path.read_text().count("\n") == 5
    rows = _rows(csv_path)
    keys = [(r["w_e"], r["w_s"], r["run"], r["cost_form"]) for r in rows]
    assert len(rows) == 4 and len(set(keys)) == 4
    assert "3 members" in res.stdout and "2 worker process(es)" in res.stdout
    by_key = {(r["w_e"], r["w_s"]): r for r in _rows(tmp_path / "four" / "sweep.csv")}
    assert len(by_key) == 4
    for a in rows:
        b = by_key[(a["w_e"], a["w_s"])]
        for k in ("collision_cost", "energy_cost", "smoothness_cost", "path_left_m"):
            # one device runs the members mapped (sweep.mapped_solver) or one at a time,
            # four vmapped: in the float32 solve the programs round apart (3e-6 of a path
            # length seen; 3.5e-12 of a collision cost of 8.1e-9 on pr2-paper's first step)
            assert float(a[k]) == pytest.approx(float(b[k]), rel=2e-5, abs=1e-11), k
        assert a["inserted"] == b["inserted"] and a["steps"] == b["steps"]
