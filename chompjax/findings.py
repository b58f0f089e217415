"""The paper's findings (sec. 6.2, Figs. 7-10) as rules fixed before measuring, each with
the paper's own number beside ours.

Every claim is a :class:`Rule`: a statistic computed the same way on the paper's Tables
1-3 (``chompjax/data/paper_tables_1_3.csv``: per weight cell, the summed collision and
energy cost, mean of 3 runs) where the tables allow it, and on our sweep rows (one row per
member: weights, cost form, run, summed costs, path lengths, max x_d, ...). Thresholds
come from the paper's tables or text, stated in each rule:

* collision cost "does not change significantly" (sec. 6.2): coefficient of variation of
  the cell means over the 27 cells with w_e > 0 at most 2x the paper's (0.077);
* smoothness cost: "the largest difference among them is 0.25 % of the overall average":
  (max - min) / mean of the cell means at most 2x 0.25 % = 0.5 %;
* Fig. 8 (w_e = 0): collision costs for the different w_c "within 0.0001", i.e. 0.66 %
  of the paper's mean collision cost (0.0151): relative range at most 2x that;
* the argmin claims (smallest energy at w_e = 0.002; at w_e = 0.002, w_c = 2, w_s = 1e-5;
  grouped by w_s at 1e-5; grouped by w_c at 2.0): the argmin of the cell (group) means;
* Figs. 7, 9, 10 and the text after eq. 16 (comparisons of means over matched members):
  w_e > 0 lowers the energy and shortens the gripper paths vs w_e = 0; eq. 17 gives
  shorter paths, inserts collision-free at least as often as eq. 16, and stretches the
  ring less (max x_d); the eq. 16 vs 17 energy is reported (the paper states no claim).

Costs compare members that completed the assembly (inserted, every step collision-free);
the success rule counts all members.
"""

from __future__ import annotations

import csv
import os
from typing import Callable, NamedTuple

import numpy as np

PAPER_CSV = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data",
                         "paper_tables_1_3.csv")
SMOOTH_SPREAD_PAPER = 0.0025          # sec. 6.2: largest difference 0.25 % of the average
FIG8_RANGE_PAPER = 0.0001             # sec. 6.2, Fig. 8: collision costs within 0.0001
SLACK = 2.0                           # "within 2x of the paper's figure"


class Finding(NamedTuple):
    """One checked claim: text, the rule, the paper's value, ours, and the verdict on
    ours (None: not measurable, e.g. no member completed)."""

    claim: str
    rule: str
    paper: str
    ours: str
    holds: bool | None


def read_paper_tables(path: str = PAPER_CSV) -> list:
    """Rows of Tables 1-3: dicts with w_e, w_s, w_c, collision_cost, energy_cost."""
    with open(path, newline="") as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        return [{k: float(v) for k, v in r.items()} for r in rows]


def _cells(rows: list, key: str, where: Callable = lambda r: True) -> dict:
    """Mean of ``key`` per weight cell (w_e, w_s, w_c) over the rows passing ``where``."""
    cells: dict = {}
    for r in rows:
        if where(r) and np.isfinite(r[key]):
            cells.setdefault((r["w_e"], r["w_s"], r["w_c"]), []).append(r[key])
    return {k: float(np.mean(v)) for k, v in cells.items()}


def _cv(values) -> float:
    v = np.asarray(list(values), float)
    return float(np.std(v) / np.mean(v)) if v.size > 1 and np.mean(v) > 0 else float("nan")


def _rel_range(values) -> float:
    v = np.asarray(list(values), float)
    return float((v.max() - v.min()) / np.mean(v)) if v.size > 1 and np.mean(v) > 0 \
        else float("nan")


def _group_argmin(cells: dict, index: int) -> tuple:
    """Argmin over the values of weight ``index`` (0 w_e, 1 w_s, 2 w_c) of the mean cell
    value grouped by it, and the group means."""
    groups: dict = {}
    for k, v in cells.items():
        groups.setdefault(k[index], []).append(v)
    means = {g: float(np.mean(v)) for g, v in sorted(groups.items())}
    return (min(means, key=means.get) if means else None), means


def _fmt_groups(means: dict) -> str:
    return ", ".join(f"{g:g}: {m:#.4g}" for g, m in means.items())


def _done(r) -> bool:
    return bool(r["inserted"] and r["collision_free"])


def _path(r) -> float:
    return r["path_left_m"] + r["path_right_m"]


def _verdict(ok, measurable=True):
    return bool(ok) if measurable else None


def _argmin_rules(ours_e: dict, paper_e: dict) -> list:
    out = []
    for claim, index, expect in (
            ("smallest energy costs with w_e = 0.002", 0, 0.002),
            ("grouped by w_s, smallest energy costs with w_s = 1e-5", 1, 1e-5),
            ("grouped by w_c, smallest energy costs with w_c = 2.0", 2, 2.0)):
        pa, pm = _group_argmin(paper_e, index)
        oa, om = _group_argmin(ours_e, index)
        out.append(Finding(
            claim, f"argmin of the mean energy cost grouped by {('w_e', 'w_s', 'w_c')[index]}"
            f" is {expect:g}", f"{_fmt_groups(pm)} -> {'holds' if pa == expect else 'does not'}",
            _fmt_groups(om) or "no completed member",
            _verdict(oa is not None and np.isclose(oa, expect), bool(om))))
    best_p = min(paper_e, key=paper_e.get) if paper_e else None
    best_o = min(ours_e, key=ours_e.get) if ours_e else None
    cell = lambda k: "none" if k is None else f"w_e={k[0]:g}, w_s={k[1]:g}, w_c={k[2]:g}"
    out.append(Finding(
        "smallest energy at w_e = 0.002, w_c = 2.0, w_s = 1e-5",
        "argmin cell of the mean energy cost is (0.002, 1e-5, 2.0)",
        f"{cell(best_p)} ({paper_e.get(best_p, float('nan')):.4g})", cell(best_o),
        _verdict(best_o is not None and np.allclose(best_o, (0.002, 1e-5, 2.0)),
                 best_o is not None)))
    return out


def _spread_rules(rows: list, paper_c: dict) -> list:
    prop = lambda r: r["cost_form"] == "proposed" and _done(r)
    cc = _cells(rows, "collision_cost", lambda r: prop(r) and r["w_e"] > 0)
    sm = _cells(rows, "smoothness_cost", lambda r: prop(r) and r["w_e"] > 0)
    c0 = _cells(rows, "collision_cost", lambda r: prop(r) and r["w_e"] == 0)
    cv_p = _cv(paper_c.values())
    fig8 = FIG8_RANGE_PAPER / float(np.mean(list(paper_c.values())))
    by_wc: dict = {}
    for (_, _, wc), v in c0.items():
        by_wc.setdefault(wc, []).append(v)
    r8 = _rel_range([np.mean(v) for v in by_wc.values()])
    cv_o, sm_o = _cv(cc.values()), _rel_range(sm.values())
    return [
        Finding("w_c and w_s change the collision cost little (w_e > 0)",
                f"CV of the cell means <= {SLACK:g} x the paper's", f"CV {cv_p:.3f}",
                f"CV {cv_o:.3f} over {len(cc)} cells", _verdict(cv_o <= SLACK * cv_p, len(cc) > 1)),
        Finding("the smoothness cost differs little across the grid (w_e > 0)",
                f"(max - min) / mean of the cell means <= {SLACK:g} x 0.25 %",
                f"{100 * SMOOTH_SPREAD_PAPER:.2f} % (text)",
                f"{100 * sm_o:.2f} % over {len(sm)} cells",
                _verdict(sm_o <= SLACK * SMOOTH_SPREAD_PAPER, len(sm) > 1)),
        Finding("Fig. 8: with w_e = 0 the collision cost is about the same for every w_c",
                f"(max - min) / mean over w_c <= {SLACK:g} x the paper's",
                f"within 0.0001 = {100 * fig8:.2f} % of its mean", f"{100 * r8:.2f} %",
                _verdict(r8 <= SLACK * fig8, len(by_wc) > 1)),
    ]


def _matched(rows: list, a: Callable, b: Callable) -> list:
    """Pairs (ra, rb) of completed members with the same weights and run."""
    key = lambda r: (r["w_e"], r["w_s"], r["w_c"], r["run"])
    rb = {key(r): r for r in rows if b(r) and _done(r)}
    return [(r, rb[key(r)]) for r in rows if a(r) and _done(r) and key(r) in rb]


def _mean_pair(pairs, f) -> tuple:
    if not pairs:
        return float("nan"), float("nan")
    return (float(np.mean([f(p) for p, _ in pairs])), float(np.mean([f(q) for _, q in pairs])))


def _comparison_rules(rows: list) -> list:
    prop = lambda r: r["cost_form"] == "proposed"
    orig = lambda r: r["cost_form"] == "original"
    out = []
    # w_e > 0 vs w_e = 0 (same w_s, w_c, run, eq. 17): Figs. 9, 10
    key0 = lambda r: (r["w_s"], r["w_c"], r["run"])
    base = {key0(r): r for r in rows if prop(r) and _done(r) and r["w_e"] == 0}
    pe = [(r, base[key0(r)]) for r in rows
          if prop(r) and _done(r) and r["w_e"] > 0 and key0(r) in base]
    for claim, f, unit in (("w_e > 0 lowers the energy cost vs w_e = 0 (Figs. 9, 10)",
                            lambda r: r["energy_cost"], ""),
                           ("w_e > 0 shortens the gripper paths vs w_e = 0 (Fig. 9)", _path,
                            " m")):
        m1, m0 = _mean_pair(pe, f)
        out.append(Finding(claim, "mean over matched members: w_e > 0 < w_e = 0",
                           "shown in Figs. 9, 10", f"{m1:.4g}{unit} vs {m0:.4g}{unit} "
                           f"({len(pe)} pairs)", _verdict(m1 < m0, bool(pe))))
    po = _matched(rows, prop, orig)
    for claim, f, rule, paper, lower in (
            ("eq. 17 gives shorter gripper paths than eq. 16 (Fig. 7)", _path,
             "mean path eq. 17 < eq. 16", "shown in Fig. 7", True),
            ("eq. 17 stretches the ring less than eq. 16", lambda r: r["max_deformation_m"],
             "mean max x_d eq. 17 < eq. 16", "eq. 16 stretches 'more than two times'", True),
            ("eq. 17 vs eq. 16: energy cost (reported; no claim in the paper)",
             lambda r: r["energy_cost"], "none (reported)", "not stated", None)):
        a, b = _mean_pair(po, f)
        out.append(Finding(claim, rule, paper, f"{a:.4g} vs {b:.4g} ({len(po)} pairs)",
                           None if lower is None else _verdict(a < b, bool(po))))
    rate = lambda g: float(np.mean([_done(r) for r in rows if g(r)])) if any(
        g(r) for r in rows) else float("nan")
    sp, so = rate(prop), rate(orig)
    out.append(Finding("eq. 17 finds collision-free paths near the cylinder at least as often"
                       " as eq. 16", "share inserted and collision-free: eq. 17 >= eq. 16",
                       "eq. 16 sometimes found none", f"{sp:.0%} vs {so:.0%}",
                       _verdict(sp >= so, np.isfinite(sp) and np.isfinite(so))))
    it = _mean_pair(po, lambda r: r.get("iterations", float("nan")))
    out.append(Finding("eq. 17 needs the same or fewer iterations than eq. 16",
                       "mean summed iterations eq. 17 <= eq. 16", "text after Fig. 7",
                       f"{it[0]:.0f} vs {it[1]:.0f}",
                       _verdict(it[0] <= it[1], bool(po) and np.isfinite(it[0]))))
    return out


def findings(rows: list, paper_rows: list | None = None) -> list:
    """Every rule of the module docstring on our sweep rows, the paper's number beside;
    ``paper_rows`` default: the packaged Tables 1-3."""
    paper_rows = read_paper_tables() if paper_rows is None else paper_rows
    paper_c = _cells(paper_rows, "collision_cost")
    paper_e = _cells(paper_rows, "energy_cost")
    ours_e = _cells(rows, "energy_cost",
                    lambda r: r["cost_form"] == "proposed" and _done(r) and r["w_e"] > 0)
    return _comparison_rules(rows) + _spread_rules(rows, paper_c) + _argmin_rules(ours_e,
                                                                                  paper_e)


def findings_markdown(found: list) -> str:
    """The findings as a markdown table."""
    lines = ["| claim (paper) | rule (fixed before measuring) | paper | ours | holds here |",
             "|---|---|---|---|---|"]
    for f in found:
        v = "—" if f.holds is None else ("yes" if f.holds else "NO")
        lines.append(f"| {f.claim} | {f.rule} | {f.paper} | {f.ours} | {v} |")
    return "\n".join(lines)
