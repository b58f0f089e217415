"""Ablation of the ending (docs/validation.md, "How much stretch the ending itself
forces"): instead of advancing until the outside chord clears the top face (sec. 4.2),
end a plan early and move both grippers' grasp points together (lower them, or advance
them), or let go, and replay in MuJoCo (``chompjax.physics``, real time).

Variants (after step K of the plan; offsets in the cylinder frame, both grippers at once,
the right mirrored in y):

* after step 6, lower 40 mm, then advance 30 mm; after step 6, lower 40 mm;
* after step 8, lower 40 mm; after step 8, lower 70 mm;
* release at the end of step 7; at the end of step 8.

Run from the repository root with a plan folder of pr2-paper with the firm grasp
(``chompjax plan examples/pr2-paper-firm.toml --out DIR --no-html``; the table in
examples/validation/README.md); prints one row per variant:

    python examples/validation/ablate_ending.py DIR
"""

from __future__ import annotations

import sys

import numpy as np

from chompjax import physics

KEYS = ("gl_in", "gl_out", "gr_in", "gr_out")
VARIANTS = [("after 6: lower 40 mm, advance 30 mm", 6, [(0, 0, -0.04, 2.0), (0.03, 0, 0, 2.0)]),
            ("after 6: lower 40 mm", 6, [(0, 0, -0.04, 2.0), (0, 0, 0, 1.0)]),
            ("after 8: lower 40 mm", 8, [(0, 0, -0.04, 2.0), (0, 0, 0, 1.0)]),
            ("after 8: lower 70 mm", 8, [(0, 0, -0.07, 3.0), (0, 0, 0, 1.0)]),
            ("release after 7", 7, [(0, 0, 0, 0.5)]),
            ("release after 8", 8, [(0, 0, 0, 0.5)])]


def moved(arr: dict, K: int, moves) -> dict:
    """The plan's grasp points up to the end of step K, then each (dx, dy, dz [m], seconds)
    of ``moves`` applied to both grippers linearly (the right's dy mirrored)."""
    keep = np.asarray(arr["step"]) <= K
    t = [np.asarray(arr["t"], float)[keep]]
    pts = {k: [np.asarray(arr[k], float)[keep]] for k in KEYS}
    cur = {k: v[0][-1].copy() for k, v in pts.items()}
    for dx, dy, dz, sec in moves:
        s = np.linspace(0.0, 1.0, max(2, int(sec / 0.01)) + 1)[1:, None]
        for k in KEYS:
            d = np.array([dx, dy if k.startswith("gl") else -dy, dz])
            pts[k].append(cur[k] + s * d)
            cur[k] = cur[k] + d
        t.append(t[-1][-1] + s[:, 0] * sec)
    return {"t": np.concatenate(t), **{k: np.concatenate(v) for k, v in pts.items()}}


def replay(inp: physics.ReplayInputs, arr: dict) -> dict:
    """Replay ``arr`` with the plan's ring; peak strains while held and the verdict."""
    rm = physics.build_model(inp.ring, inp.R, inp.h, inp.gravity)
    sim = physics.simulate(rm, arr, gravity=inp.gravity,
                           cylinder=(inp.R, inp.h, 0.5 * float(inp.ring.thickness)))
    crit = physics.insertion_criteria(sim, inp.h, rm.rest_perimeter)
    n = int((sim["phase"] == "hold").sum())
    strain = np.asarray(sim["perimeter"])[:n] / rm.rest_perimeter - 1
    return {"inserted": crit["inserted"], "peak": float(strain.max()),
            "strand": float(sim["strand_strain"][:n].max()),
            "final_z": crit["final_z_range_m"], "flew": crit["flew_off"]}


def main(folder: str) -> None:
    inp = physics.replay_inputs(folder)
    print("| variant | inserted | peak strain (perimeter / strand) [%] | final z [mm] |")
    print("|---|---|---|---|")
    for label, K, moves in VARIANTS:
        r = replay(inp, moved(inp.arr, K, moves))
        z = " .. ".join(f"{v * 1e3:.0f}" for v in r["final_z"])
        print(f"| {label} | {r['inserted']} | {r['peak'] * 100:.1f} / {r['strand'] * 100:.1f} "
              f"| {z}{' (flew off)' if r['flew'] else ''} |", flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
