"""The step optimiser on the real steps of a plan: eta of eq. 2 (and the named
alternatives) against convergence, the max_step safeguard, final U and collision-free rate.

The scenario is planned once with its own settings; every executed step (start, goal and
the other arm's configuration) is then re-solved with each optimiser setting. Per setting:
share of steps converged before max_iters, mean ``clipped_fraction`` (share of iterations
the max_step safeguard bound), mean iterations, summed U (eq. 4) relative to the
scenario's own setting, and collision-free share. Targets (issue "CHOMP as the paper
writes it"): >= 80 % of steps converged, mean clipped fraction <= 0.10.

    python benchmarks/bench_optimizer.py --scenario pr2-paper --etas 0.001,0.01,0.1,1
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
from _common import markdown_table, publish  # noqa: E402

import chompjax  # noqa: E402,F401
from chompjax.ring_step import solve_step  # noqa: E402
from chompjax.scenario import load_scenario, with_planner  # noqa: E402
from chompjax.task import ARMS, Planner  # noqa: E402


def step_problems(planner: Planner):
    """Plan the scenario; the (arm, q_start, q_goal, q_other) of every executed step."""
    plan = planner.plan(progress=lambda s: print("  " + s, flush=True))
    q = {a: np.asarray(plan.q_init[a]) for a in ARMS}
    out = []
    for st in plan.steps:
        other = "right" if st.arm == "left" else "left"
        out.append((st.arm, q[st.arm].copy(), st.trajectory[-1].copy(), q[other].copy()))
        q[st.arm] = st.trajectory[-1]
    return plan, out


def run_setting(planner: Planner, steps, params):
    rows = []
    for arm, q0, q1, qo in steps:
        r = jax.device_get(solve_step(planner.problem(arm, q0, q1, qo), params))
        rows.append(dict(conv=bool(r.converged), clip=float(r.clipped_fraction),
                         it=int(r.iterations), u=float(r.objective),
                         free=bool(r.collision_free)))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="pr2-paper")
    ap.add_argument("--etas", default="0.001,0.01,0.1,1.0")
    ap.add_argument("--optimizers", default="chomp")
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--max-iters", type=int, default=None)
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    sc = load_scenario(args.scenario)
    over = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters)) if v is not None}
    sc = with_planner(sc, **over) if over else sc
    planner = Planner(sc)
    print(f"planning {sc.name} once (eta = {float(sc.planner.eta):g}) ...", flush=True)
    _, steps = step_problems(planner)
    base = sc.planner
    table, targets = [], []
    u_ref = None
    for opt in args.optimizers.split(","):
        for eta in (float(e) for e in args.etas.split(",")):
            params = dataclasses.replace(base, eta=eta, optimizer=opt)
            t0 = time.perf_counter()
            rows = run_setting(planner, steps, params)
            dt = time.perf_counter() - t0
            conv = np.mean([r["conv"] for r in rows])
            clip = np.mean([r["clip"] for r in rows])
            u = sum(r["u"] for r in rows)
            u_ref = u if u_ref is None else u_ref
            free = np.mean([r["free"] for r in rows])
            it = np.mean([r["it"] for r in rows])
            table.append([opt, f"{eta:g}", f"{100 * conv:.0f} %", f"{clip:.3f}", f"{it:.0f}",
                          f"{u:.4g}", f"{100 * free:.0f} %", f"{dt:.1f}"])
            print("  " + " | ".join(table[-1]), flush=True)
            if eta == float(base.eta) and opt == base.optimizer:
                targets.append([f"{sc.name}, scenario eta {eta:g}: converged",
                                ">= 80 %", f"{100 * conv:.0f} %", "yes" if conv >= 0.8 else "NO"])
                targets.append([f"{sc.name}, scenario eta {eta:g}: mean clipped fraction",
                                "<= 0.10", f"{clip:.3f}", "yes" if clip <= 0.1 else "NO"])
    head = ["optimizer", "eta", "converged", "mean clipped fraction", "mean iterations",
            "summed U", "collision-free", "solve s"]
    sec = (f"**{sc.name}**: {len(steps)} steps, n = {base.n}, max_iters = {base.max_iters}, "
           f"rel_tol = {float(base.rel_tol):g}, max_step = {float(base.max_step):g} rad\n\n"
           + markdown_table(head, table))
    publish(f"Step optimiser: eta of eq. 2 on the steps of {sc.name}", [sec],
            target_headers=["target", "goal", "measured", "met"], targets=targets,
            total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
