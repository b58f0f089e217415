"""The assembly planner's step solve in float32 against float64, side by side.

Each scenario is planned in float64 and in float32 (``planner.dtype``; checks and reports
stay in float64), once to compile and once timed. Compared: the number of steps, each
step's key pose (the moving gripper's goal) and the largest x_d of each step's trajectory
(target: the same steps and key poses, x_d within 0.1 mm), and the warm wall time.

    python benchmarks/bench_float32.py [--scenarios pr2-paper,baxter-nitrile] [--n 300]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _common import markdown_table, publish  # noqa: E402

import chompjax  # noqa: E402,F401
from chompjax import verify  # noqa: E402
from chompjax.scenario import load_scenario, with_planner  # noqa: E402
from chompjax.task import Planner  # noqa: E402


def plan(name: str, dtype: str, changes: dict):
    sc = with_planner(load_scenario(name), dtype=dtype, **changes)
    Planner(sc).plan(verify=verify.verifier)              # compile
    t0 = time.perf_counter()
    p = Planner(sc).plan(verify=verify.verifier)
    return p, time.perf_counter() - t0


def compare(a, b) -> dict:
    n = min(len(a.steps), len(b.steps))
    dp = max((float(np.max(np.abs(np.asarray(sa.key_pose) - np.asarray(sb.key_pose))))
              for sa, sb in zip(a.steps[:n], b.steps[:n])), default=0.0)
    dx = max((abs(float(sa.result["max_deformation"]) - float(sb.result["max_deformation"]))
              for sa, sb in zip(a.steps[:n], b.steps[:n])), default=0.0)
    return dict(same_steps=len(a.steps) == len(b.steps), key_pose_m=dp, x_d_m=dx,
                inserted=(a.inserted, b.inserted))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="pr2-paper,baxter-nitrile")
    ap.add_argument("--n", type=int, default=None, help="waypoints (default: the scenario's)")
    ap.add_argument("--max-iters", type=int, default=None)
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    t_all = time.perf_counter()
    changes = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters)) if v}
    rows, targets = [], []
    for name in args.scenarios.split(","):
        p64, t64 = plan(name, "float64", changes)
        p32, t32 = plan(name, "float32", changes)
        c = compare(p64, p32)
        print(f"{name}: float64 {t64:.2f} s, float32 {t32:.2f} s; {c}", flush=True)
        rows.append([name, f"{len(p64.steps)} / {len(p32.steps)}",
                     f"{c['inserted'][0]} / {c['inserted'][1]}", f"{1e3 * c['key_pose_m']:.3f}",
                     f"{1e3 * c['x_d_m']:.4f}", f"{t64:.2f}", f"{t32:.2f}", f"{t64 / t32:.2f}"])
        ok = c["same_steps"] and c["key_pose_m"] < 1e-6 and c["x_d_m"] <= 1e-4
        targets.append([f"{name}: same steps and key poses, x_d within 0.1 mm", "yes",
                        "yes" if ok else "no", "yes" if ok else "NO"])
    head = ["scenario", "steps f64 / f32", "inserted f64 / f32", "largest key-pose "
            "difference [mm]", "largest x_d difference [mm]", "warm plan f64 [s]",
            "warm plan f32 [s]", "speed-up"]
    notes = ("Warm in-process plans, verification included (float64 in both); "
             f"planner changes: {changes or 'none'}.")
    publish("Step solve in float32 (bench_float32.py)", [markdown_table(head, rows), notes],
            target_headers=["target", "goal", "measured", "met"], targets=targets,
            total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
