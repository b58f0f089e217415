"""The findings rules (chompjax.findings) on the paper's own tables and on synthetic sweep
rows built to pass and to fail each rule."""

import itertools

import numpy as np
import pytest

from chompjax import findings as fd

W_E, W_S, W_C = (0.0, 0.0005, 0.001, 0.002), (5e-6, 1e-5, 2e-5), (0.5, 1.0, 2.0)


def _rows(energy=None, collision=None, smooth=None, path=None, stretch=None, done=None,
          iters=None):
    """One row per (w_e, w_s, w_c, form, run); each quantity a function of the row."""
    rows = []
    for we, ws, wc, form, run in itertools.product(W_E, W_S, W_C, ("proposed", "original"),
                                                   range(2)):
        r = dict(w_e=we, w_s=ws, w_c=wc, cost_form=form, run=run)
        r.update(energy_cost=energy(r) if energy else 1.0 - 100 * we,
                 collision_cost=collision(r) if collision else 0.015,
                 smoothness_cost=smooth(r) if smooth else 2.0,
                 path_left_m=(path(r) if path else 0.5 - 10 * we + 0.1 * (form == "original")),
                 path_right_m=0.5,
                 max_deformation_m=stretch(r) if stretch else 0.02 + 0.01 * (form == "original"),
                 iterations=iters(r) if iters else 500.0,
                 inserted=done(r) if done else True, collision_free=True)
        rows.append(r)
    return rows


def _by_claim(rows, paper=None):
    return {f.claim: f for f in fd.findings(rows, paper)}


def test_paper_tables_verdicts():
    """The paper's own tables: its argmin claims on w_e, w_s and the cell hold, the w_c
    grouping does not (19.0 / 19.7 / 19.5), and its collision-cost CV is 0.077."""
    paper = fd.read_paper_tables()
    assert len(paper) == 27
    f = _by_claim(_rows(), paper)
    assert f["grouped by w_c, smallest energy costs with w_c = 2.0"].paper.startswith(
        "0.5: 19.00, 1: 19.71, 2: 19.47")
    assert f["grouped by w_c, smallest energy costs with w_c = 2.0"].paper.endswith("does not")
    assert f["smallest energy costs with w_e = 0.002"].paper.endswith("holds")
    assert f["grouped by w_s, smallest energy costs with w_s = 1e-5"].paper.endswith("holds")
    assert "w_e=0.002, w_s=1e-05, w_c=2" in f[
        "smallest energy at w_e = 0.002, w_c = 2.0, w_s = 1e-5"].paper
    cv = f["w_c and w_s change the collision cost little (w_e > 0)"].paper
    assert cv == "CV 0.077"


def test_rules_pass_on_rows_that_satisfy_them():
    best = lambda r: (0.5 if (r["w_e"], r["w_s"], r["w_c"]) == (0.002, 1e-5, 2.0) else 1.0
                      ) - 100 * r["w_e"] - 0.01 * (r["w_s"] == 1e-5) - 0.01 * (r["w_c"] == 2.0)
    f = _by_claim(_rows(energy=best))
    for claim, finding in f.items():
        if "reported" in claim:
            assert finding.holds is None
        else:
            assert finding.holds is True, (claim, finding)


@pytest.mark.parametrize("kw,claim", [
    (dict(energy=lambda r: 1.0 + 100 * r["w_e"]),
     "w_e > 0 lowers the energy cost vs w_e = 0 (Figs. 9, 10)"),
    (dict(energy=lambda r: 1.0 + 100 * r["w_e"]), "smallest energy costs with w_e = 0.002"),
    (dict(path=lambda r: 0.5 + 10 * r["w_e"]),
     "w_e > 0 shortens the gripper paths vs w_e = 0 (Fig. 9)"),
    (dict(path=lambda r: 0.5 - 0.1 * (r["cost_form"] == "original")),
     "eq. 17 gives shorter gripper paths than eq. 16 (Fig. 7)"),
    (dict(stretch=lambda r: 0.02 * (1 + (r["cost_form"] == "proposed"))),
     "eq. 17 stretches the ring less than eq. 16"),
    (dict(done=lambda r: r["cost_form"] == "original" or r["run"] == 0),
     "eq. 17 finds collision-free paths near the cylinder at least as often as eq. 16"),
    (dict(iters=lambda r: 500.0 + 100 * (r["cost_form"] == "proposed")),
     "eq. 17 needs the same or fewer iterations than eq. 16"),
    # the measurement: CV 0.30 must fail (2 x 0.077 = 0.154)
    (dict(collision=lambda r: 0.015 * (1 + 0.6 * (r["w_c"] - 1.0))),
     "w_c and w_s change the collision cost little (w_e > 0)"),
    (dict(smooth=lambda r: 2.0 * (1 + 0.01 * (r["w_s"] > 1e-5))),
     "the smoothness cost differs little across the grid (w_e > 0)"),
    (dict(collision=lambda r: 0.015 * (1 + 0.05 * r["w_c"])),
     "Fig. 8: with w_e = 0 the collision cost is about the same for every w_c"),
    (dict(energy=lambda r: 1.0 - 100 * r["w_e"] + 0.01 * (r["w_s"] == 1e-5)),
     "grouped by w_s, smallest energy costs with w_s = 1e-5"),
    (dict(energy=lambda r: 1.0 - 100 * r["w_e"] + 0.01 * (r["w_c"] == 2.0)),
     "grouped by w_c, smallest energy costs with w_c = 2.0"),
    (dict(energy=lambda r: 1.0 - 100 * r["w_e"] + 0.01 * (r["w_c"] == 2.0)),
     "smallest energy at w_e = 0.002, w_c = 2.0, w_s = 1e-5"),
])
def test_each_rule_fails_on_rows_that_break_it(kw, claim):
    f = _by_claim(_rows(**kw))
    assert f[claim].holds is False, f[claim]


def test_not_measurable_without_completed_members():
    f = _by_claim(_rows(done=lambda r: False))
    assert f["w_e > 0 lowers the energy cost vs w_e = 0 (Figs. 9, 10)"].holds is None
    assert f["smallest energy costs with w_e = 0.002"].holds is None
    md = fd.findings_markdown(list(f.values()))
    assert md.count("\n") == len(f) + 1 and "—" in md
    assert np.isfinite(len(md))
