"""Ablation of the catch phase (issue "CHOMP as the paper writes it", item 4): which of the
two changes that came together (the catch phase, ``task.catch_depth``, and the start poses
beside the back edge) the insertion needs. Each variant of pr2-paper is planned with the
scenario's planner settings and replayed in MuJoCo (``chompjax validate``, real time):

* A: Algorithm 1 as printed (``catch_depth = 0``), today's start poses;
* B: the catch phase, the earlier start poses ([-0.08, +-0.04, 0.02], cylinder frame);
* C: both (the scenario as shipped).

Run from the repository root (writes the table to stdout and the plan folders under
OUT, default /tmp/ablate-catch):

    python examples/validation/ablate_catch.py [OUT]
"""

from __future__ import annotations

import dataclasses
import os
import sys

import chompjax  # noqa: F401
from chompjax import physics, report, verify
from chompjax.scenario import load_scenario
from chompjax.task import Planner

EARLIER_START = ((-0.08, 0.04, 0.02), (-0.08, -0.04, 0.02))


def variants(sc):
    no_catch = dataclasses.replace(sc, task=dataclasses.replace(sc.task, catch_depth=0.0))
    earlier = dataclasses.replace(sc, start_left=EARLIER_START[0],
                                  start_right=EARLIER_START[1])
    return [("A: Algorithm 1 as printed (catch_depth = 0), today's start", no_catch),
            ("B: catch phase, earlier start [-0.08, +-0.04, 0.02]", earlier),
            ("C: catch phase and today's start (shipped)", sc)]


def run(label, sc, out):
    try:
        plan = Planner(sc).plan(verify=verify.verifier)
    except ValueError as err:
        return [label, "start rejected", "-", "-", "-", str(err).split(":")[-1].strip()[:80]]
    report.write_plan(plan, out)
    if not plan.steps:
        return [label, "no step", "-", "-", "-", ""]
    v = physics.validate(out)
    within = all(s.get("within_tolerance", True) for s in v.get("per_step", []))
    return [label, f"{plan.inserted} ({len(plan.steps)} steps)", str(v["inserted_physics"]),
            f"{100 * v['max_strain']:.1f} %", str(within),
            "flew off" if v["criteria"].get("flew_off") else ""]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    root = argv[0] if argv else "/tmp/ablate-catch"
    sc = load_scenario("pr2-paper")
    rows = []
    for k, (label, v) in enumerate(variants(sc)):
        print(f"{label} ...", flush=True)
        rows.append(run(label, v, os.path.join(root, "ABC"[k])))
        print("  " + " | ".join(rows[-1]), flush=True)
    head = ["variant", "planner inserted", "inserted in physics", "max strain",
            "x_d within tolerance", "note"]
    print_table(head, rows)
    return 0


def print_table(head: list, rows: list) -> None:
    """Print a markdown table of string cells."""
    print("\n| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    raise SystemExit(main())
