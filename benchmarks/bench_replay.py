"""The physics replay proves itself: analytic checks at the default and the refined
numerics, and every plan's verdict at half the time step and twice the ring's vertices.

1. ``chompjax.replay_checks`` at the default numerics, at half dt and at twice the
   vertices: the taut loop (simulated perimeter vs the convex hull of the grasp points and
   the disk, target within 2 mm), the capstan (slip ratio vs e^(mu theta) at mu 0.3 and
   0.6 over theta = pi, target within 10 %), a ring released 3 % stretched round the
   cylinder (target: stays on), a ring held at the end pose of least stretch that sec.
   4.2's ending allows (``chompjax.ending_strain_floor``, pr2-paper's holder clearance;
   target: s_in within 1.5 points of the floor's strand strain, the perimeter within 1
   point of its firm-grasp perimeter), a ring through two fixed eyelets ahead of the
   cylinder (the sliding grasp: the taut loop through the eyelets' centres, target within
   3 mm, the ring threaded), with fixed hoops and with swivels (their hoops in line with
   the simulated ring's own way through them, target |cos| > 0.95).
2. ``chompjax.physics.refinement_check`` on each plan folder given (the example plans;
   with each of the rings, grasps and eyelets named): the verdict (inserted in physics)
   the same in all three runs and the largest strain while held within 2 points, and the
   default replay's wall time (the eyelets side by side: the swivel's cost).

    python benchmarks/bench_replay.py --plans /tmp/ex-pr2 --eyelets fixed swivel

    python benchmarks/bench_replay.py --plans /tmp/ex-pr2 /tmp/ex-baxter \\
        --rings plan silicone rubber-band
    python benchmarks/bench_replay.py --plans /tmp/ex-pr2 --grasps plan sliding
    python benchmarks/bench_replay.py --no-append            # analytic checks only
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import markdown_table, publish  # noqa: E402

from chompjax import physics  # noqa: E402
from chompjax import replay_checks as rc  # noqa: E402
from chompjax import ring_energy as re  # noqa: E402


def analytic_rows() -> tuple[list, list]:
    """Rows (check, numerics, measured, reference, error, ok) and the targets."""
    rows, ok_all = [], {"taut": True, "capstan": True, "release": True, "floor": True,
                        "sliding": True}
    ring = re.RINGS["pr2-paper"]
    N, _ = physics.element_count(ring)
    for name, kw in (("default", {}), ("half dt", {"dt": 5e-5}),
                     ("twice the vertices", {"n_elements": 2 * N, "dt": 5e-5})):
        t = rc.taut_loop_check(ring, 0.05, **kw)
        ok = abs(t["error_m"]) < 0.002
        ok_all["taut"] &= ok
        rows.append(["taut loop", name, f"{t['perimeter_m'] * 1e3:.1f} mm",
                     f"{t['taut_loop_m'] * 1e3:.1f} mm", f"{t['error_m'] * 1e3:+.2f} mm", ok])
        r = rc.release_check(ring, 0.05, strain=0.03, **kw)
        ok_all["release"] &= r["stays_on"]
        rows.append(["release at 3 % strain", name,
                     f"winding {r['winding_number']}, strain {100 * r['final_strain']:.2f} %",
                     "stays on", "-", r["stays_on"]])
        f = rc.ending_floor_check(ring, 0.05, y_min=0.057, settle_s=2.0, **kw)
        ok = (abs(f["s_in_strain"] - f["floor_strand"]) < 0.015
              and abs(f["strain"] - f["floor_perimeter_held"]) < 0.01)
        ok_all["floor"] &= ok
        rows.append(["held at the ending floor (s_in / perimeter)", name,
                     f"{100 * f['s_in_strain']:.1f} / {100 * f['strain']:.1f} %",
                     f"{100 * f['floor_strand']:.1f} / {100 * f['floor_perimeter_held']:.1f} %",
                     f"{100 * (f['s_in_strain'] - f['floor_strand']):+.1f} / "
                     f"{100 * (f['strain'] - f['floor_perimeter_held']):+.1f} pt", ok])
        for eyelet in physics.EYELETS:
            e = rc.sliding_loop_check(ring, 0.05, eyelet=eyelet, **kw)
            ok = abs(e["error_m"]) < 0.003 and e["off_eyelet_m"] < e["eyelet_radius_m"]
            if eyelet == "swivel":
                ok = ok and bool(min(e["hoop_alignment"]) > 0.95)
            ok_all["sliding"] &= ok
            rows.append([f"through two {eyelet} eyelets (sliding grasp; hoop in line "
                         f"{min(e['hoop_alignment']):.2f})", name,
                         f"{e['perimeter_m'] * 1e3:.1f} mm", f"{e['taut_loop_m'] * 1e3:.1f} mm",
                         f"{e['error_m'] * 1e3:+.2f} mm", ok])
        for mu in (0.3, 0.6):
            ck = ({"n_vert": 80, "dt": kw["dt"]} if "n_elements" in kw else
                  {"dt": kw["dt"]} if "dt" in kw else {})
            c = rc.capstan_check(mu, math.pi, **ck)
            ok = c["ratio"] is not None and abs(c["rel_error"]) < 0.10
            ok_all["capstan"] &= ok
            rows.append([f"capstan mu {mu}, theta pi", name,
                         f"{c['ratio']:.3f}" if c["ratio"] else "no slip",
                         f"{c['capstan']:.3f}",
                         f"{100 * c['rel_error']:+.1f} %" if c["ratio"] else "-", ok])
    return rows, ok_all


def plan_rows(plans, rings, grasps=("plan",), eyelets=("plan",)) -> tuple[list, bool, bool]:
    rows, verdicts, strains = [], True, True
    for folder, ring, grasp, eyelet in itertools.product(plans, rings, grasps, eyelets):
        t0 = time.perf_counter()
        r = physics.refinement_check(folder, None if ring == "plan" else ring,
                                     grasp=None if grasp == "plan" else grasp,
                                     eyelet=None if eyelet == "plan" else eyelet)
        verdicts &= r["verdict_holds"]
        strains &= r["strain_holds"]
        runs = r["runs"]
        cells = [f"{'in' if v['inserted'] else 'NOT in'}, "
                 f"{100 * v['max_strain_while_held']:.1f} % / "
                 f"{100 * v['max_strand_strain_while_held']:.1f} %"
                 for v in runs.values()]
        rows.append([os.path.basename(os.path.normpath(folder)), ring, grasp, eyelet, *cells,
                     r["verdict_holds"], r["strain_holds"], f"{runs['default']['wall_s']:.1f}",
                     f"{time.perf_counter() - t0:.0f}"])
        print(rows[-1], flush=True)
    return rows, verdicts, strains


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", nargs="*", default=[], help="plan folders to refine (default: "
                    "none, only the analytic checks)")
    ap.add_argument("--rings", nargs="*", default=["plan"], help="rings to replay each plan "
                    "with: 'plan' (its own) or presets (default: plan)")
    ap.add_argument("--grasps", nargs="*", default=["plan"], help="grasps to replay each plan "
                    "with: 'plan' (its scenario's), 'firm' or 'sliding' (default: plan)")
    ap.add_argument("--eyelets", nargs="*", default=["plan"], choices=("plan", *physics.EYELETS),
                    help="a sliding grasp's eyelets to replay each plan with: 'plan' (its "
                    "scenario's), 'fixed' or 'swivel' (default: plan)")
    ap.add_argument("--no-append", action="store_true", help="do not append to RESULTS.md")
    a = ap.parse_args(argv)
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    t0 = time.perf_counter()
    rows, ok = analytic_rows()
    sections = ["Analytic checks of the replay (`chompjax.replay_checks`; pr2-paper ring, "
                "R = 50 mm; half dt = 5e-5 s; twice the vertices = 96, capstan strand 80 "
                "vertices, at 5e-5 s)",
                markdown_table(["check", "numerics", "simulated", "reference", "error", "ok"],
                               rows)]
    targets = [["taut loop within 2 mm (all numerics)", "", ok["taut"]],
               ["capstan within 10 % at mu 0.3, 0.6 (all numerics)", "", ok["capstan"]],
               ["ring released at 3 % strain stays on (all numerics)", "", ok["release"]],
               ["held at the ending floor: s_in within 1.5, perimeter within 1 point "
                "(all numerics)", "", ok["floor"]],
               ["through two eyelets: the taut loop within 3 mm, threaded, a swivel's hoop "
                "in line with the ring (all numerics)", "", ok["sliding"]]]
    if a.plans:
        prow, v_ok, s_ok = plan_rows(a.plans, a.rings, a.grasps, a.eyelets)
        sections += ["Refinement of the plan replays (inserted?, max strain while held: "
                     "perimeter / the more stretched strand)",
                     markdown_table(["plan", "ring", "grasp", "eyelets", "default", "half dt",
                                     "twice the vertices", "verdict holds",
                                     "strain within 2 points", "default replay wall [s]",
                                     "wall [s]"],
                                    prow)]
        targets += [["every verdict unchanged at half dt and twice the vertices", "", v_ok],
                     ["max strain while held within 2 points", "", s_ok]]
    publish("Physics replay self-checks and refinement (bench_replay)", sections,
            target_headers=["target", "", "met"], targets=targets,
            total_s=time.perf_counter() - t0, load_at_start=load0, append=not a.no_append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
