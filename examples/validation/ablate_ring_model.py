"""Ablation of the ring model and the key-pose rule: pr2-paper planned with each of
``task.ring_model`` ("paper": eq. 9 as printed; "held": the firm grasp; "sliding": eq. 9
through the eyelets with the drape held by friction) and ``task.key_pose`` ("paper":
Algorithm 1's first feasible candidate; "least_stretch": the feasible candidate with the
least deformation), everything else as shipped, and each plan replayed in MuJoCo
(``chompjax validate``, real time). "paper" and "held" are planned on
``examples/pr2-paper-firm.toml`` (the firm grasp they assume), "sliding" on pr2-paper
(its eyelets).

Run from the repository root (the table to stdout, the plan folders under OUT, default
/tmp/ablate-ring-model; MODEL ...: only those ring models' rows):

    python examples/validation/ablate_ring_model.py [OUT] [MODEL ...]
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import chompjax  # noqa: F401
from chompjax import physics, report, verify
from chompjax.scenario import load_scenario
from chompjax.task import Planner

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ablate_catch import print_table  # noqa: E402

VARIANTS = [("paper", "paper"), ("held", "paper"), ("paper", "least_stretch"),
            ("held", "least_stretch"), ("sliding", "paper"), ("sliding", "least_stretch")]
FIRM = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "pr2-paper-firm.toml")


def run(sc, out) -> list:
    t0 = time.perf_counter()
    plan = Planner(sc).plan(verify=verify.verifier)
    dt = time.perf_counter() - t0
    report.write_plan(plan, out)
    # the replay reads the plan's scenario.toml (the shipped file): give it the variant's
    # ring model, so that the stretch is compared with the x_d the plan was made with
    path = os.path.join(out, "scenario.toml")
    with open(path, encoding="utf-8") as f:
        text = f.read().replace("[task]\n", f'[task]\nring_model = "{sc.task.ring_model}"\n'
                                f'key_pose = "{sc.task.key_pose}"\n', 1)
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    v = physics.validate(out)
    sm = v["stretch_model"]
    return [sc.task.ring_model, sc.task.key_pose, f"{plan.inserted} ({len(plan.steps)} steps)",
            f"{dt:.1f} s", str(v["inserted_physics"]),
            f"{100 * v['max_strain_while_held']:.1f} %",
            f"{100 * v['max_strand_strain_while_held']:.1f} %",
            f"{sm['within_tolerance']} (max {1e3 * (sm['max_abs_error_taut_m'] or 0):.1f} mm)"]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    root = argv[0] if argv else "/tmp/ablate-ring-model"
    only = set(argv[1:]) or {m for m, _ in VARIANTS}
    rows = []
    for model, rule in (v for v in VARIANTS if v[0] in only):
        sc0 = load_scenario("pr2-paper" if model == "sliding" else FIRM)
        sc = dataclasses.replace(sc0, task=dataclasses.replace(sc0.task, ring_model=model,
                                                               key_pose=rule))
        print(f"ring_model {model}, key_pose {rule} ...", flush=True)
        rows.append(run(sc, os.path.join(root, f"{model}-{rule}")))
        print("  " + " | ".join(rows[-1]), flush=True)
    head = ["ring_model", "key_pose", "planner inserted", "plan time", "inserted in physics",
            "max strain while held", "more stretched strand", "x_d within tolerance"]
    print_table(head, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
