"""Benchmark the batched weight sweep: one ``sweep.batched_solve`` call vs a loop of solves.

The step: the pr2-paper scenario's first step (left arm, start configuration to the
first feasible key pose of Algorithm 1), a real :class:`~chompjax.functional.StepProblem`
from :class:`~chompjax.task.Planner`. Members: the paper's weight grid w_e x w_s x w_c
(3 x 3 x 3 = 27, ``chompjax.sweep.PAPER_*``); members beyond 27 repeat the grid with
w_e scaled by 1.25, 1.5, ... (so every member is distinct). ``rel_tol = 0`` and
``min_iters = max_iters``: every member runs exactly ``max_iters`` iterations, so batched
and loop do the same work.

* batched: ``chompjax.sweep.batched_solve`` (``jax.jit(jax.vmap(solve_step))``, the member
  fields of the problem batched, the arm, scene and ring shared) on the stacked problems
  (``sweep.stack_problems``) and parameters, one call per batch;
* loop: a Python loop of ``solve_step(problem_i, params_i)`` (jitted once; weights and
  starts are traced leaves, so no recompile between members) with the same inputs.

Members differ in their weights and, like a sweep's runs, in their start: member i starts
from the step's start configuration plus a fixed seeded normal offset (0.002 rad, the
sweep's default perturbation; member 0 unperturbed).

Each n runs in its own subprocess; the peak RSS of each configuration is the process's
``VmHWM`` after resetting it (``/proc/self/clear_refs`` = 5) before the configuration
(includes the interpreter, JAX and the compiled code, ~the baseline row). The persistent
compilation cache is checked with two fresh subprocesses sharing a new cache folder
(cold, then warm).

Usage::

    python benchmarks/bench_sweep.py                     # appends to RESULTS.md
    python benchmarks/bench_sweep.py --no-append --ns 100 --batches 1,27
    python benchmarks/bench_sweep.py --assembly          # whole assemblies, three ways
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from _common import markdown_table, publish, time_call  # noqa: E402

TARGET_RATIO = 3.0


# --------------------------------------------------------------------------------------
# Worker side (runs in a subprocess)
# --------------------------------------------------------------------------------------
def _rss_reset():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _rss_peak_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _setup(n, iters):
    import chompjax  # noqa: F401
    from chompjax.scenario import load_scenario, with_planner
    from chompjax.task import Planner

    sc = with_planner(load_scenario("pr2-paper"), n=n, max_iters=iters, min_iters=iters,
                      rel_tol=0.0)
    planner = Planner(sc)
    q = planner.start_configuration()
    cands = planner.key_pose_search("left", q)
    if not cands:
        raise RuntimeError("no feasible first key pose")
    q_goal = cands[0][1]
    problem = planner.problem("left", q["left"], q_goal, q["right"])
    return sc.planner, problem


def member_problems(problem, count, perturbation=0.002):
    """The step's problem for each member: start + a seeded normal offset (member 0 none)."""
    import numpy as np

    rng = np.random.default_rng(0)
    offs = rng.normal(0.0, perturbation, (count, problem.q_start.shape[0]))
    offs[0] = 0.0
    return [dataclasses.replace(problem, q_start=problem.q_start + o) for o in offs]


def members(base, count):
    from chompjax.sweep import PAPER_W_C, PAPER_W_E, PAPER_W_S

    grid = [(we, ws, wc) for we in PAPER_W_E for ws in PAPER_W_S for wc in PAPER_W_C]
    out = []
    for i in range(count):
        we, ws, wc = grid[i % len(grid)]
        rep = i // len(grid)
        out.append(dataclasses.replace(base, w_e=we * (1.0 + 0.25 * rep), w_s=ws, w_c=wc))
    return out


def worker(n, iters, batches):
    import jax
    import numpy as np

    from chompjax.ring_step import solve_step
    from chompjax.sweep import _stack, batched_solver, mapped_solver, stack_problems

    _rss_reset()
    base, problem = _setup(n, iters)
    out = {"n": n, "iters": iters, "setup_rss_mb": _rss_peak_mb(), "rows": []}
    plist = members(base, max(batches))
    problems = member_problems(problem, max(batches))

    # loop: compile once
    _rss_reset()
    t0 = time.perf_counter()
    jax.block_until_ready(solve_step(problems[0], plist[0]))
    out["loop_first_s"] = time.perf_counter() - t0
    t1 = time_call(lambda: jax.block_until_ready(solve_step(problems[0], plist[0])), warmup=1,
                   min_time=1.0, max_repeats=10)
    out["loop_compile_s"] = out["loop_first_s"] - t1.median
    out["loop_rss_mb"] = _rss_peak_mb()
    for b in batches:
        row = {"B": b}
        ps = plist[:b]
        prs = problems[:b]

        def loop(ps=ps, prs=prs):
            return [jax.block_until_ready(solve_step(pr, p)) for pr, p in zip(prs, ps)]

        _rss_reset()
        reps = 5 if b == 1 else (2 if b <= 30 else 1)
        t = time_call(loop, warmup=0, repeats=reps)
        res_loop = loop()
        row["loop_s"] = t.median
        row["loop_rss_mb"] = _rss_peak_mb()

        probs = stack_problems(prs)
        params_b = _stack(ps)
        _rss_reset()
        t0 = time.perf_counter()
        comp = batched_solver(probs.ring_model).lower(probs, params_b).compile()
        row["compile_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res_b = jax.block_until_ready(comp(probs, params_b))
        row["batched_first_s"] = time.perf_counter() - t0
        t = time_call(lambda: jax.block_until_ready(comp(probs, params_b)), warmup=0,
                      repeats=2 if b <= 30 else 1)
        row["batched_s"] = t.median
        row["batched_rss_mb"] = _rss_peak_mb()
        # the mapped form (sweep.mapped_solver, batched_solve's default on one CPU device)
        mapped = mapped_solver(probs.ring_model)
        jax.block_until_ready(mapped(probs, params_b))
        row["mapped_s"] = time_call(lambda: jax.block_until_ready(mapped(probs, params_b)),
                                    warmup=0, repeats=2 if b <= 30 else 1).median
        its = np.asarray(res_b.iterations)
        row["iters_batched"] = [int(its.min()), int(its.max())]
        row["iters_loop"] = [int(min(int(r.iterations) for r in res_loop)),
                             int(max(int(r.iterations) for r in res_loop))]
        obj_b = np.asarray(res_b.objective)
        obj_l = np.array([float(r.objective) for r in res_loop])
        row["max_rel_obj_diff"] = float(np.max(np.abs(obj_b - obj_l) / np.abs(obj_l)))
        out["rows"].append(row)
        print(f"  n={n} B={b}: loop {row['loop_s']:.2f} s, batched {row['batched_s']:.2f} s, "
              f"compile {row['compile_s']:.1f} s", file=sys.stderr, flush=True)
    print(json.dumps(out))


def cache_worker(cache_dir, n, iters, b):
    import jax

    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from chompjax.sweep import _stack, batched_solver, stack_problems

    base, problem = _setup(n, iters)
    probs = stack_problems(member_problems(problem, b))
    params_b = _stack(members(base, b))
    t0 = time.perf_counter()
    comp = batched_solver(probs.ring_model).lower(probs, params_b).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(comp(probs, params_b))
    t_run = time.perf_counter() - t0
    print(json.dumps({"compile_s": t_compile, "first_run_s": t_run}))


# --------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------
def _run(args, timeout):
    p = subprocess.run([sys.executable, os.path.abspath(__file__)] + args, capture_output=True,
                       text=True, timeout=timeout)
    sys.stderr.write(p.stderr[-3000:] if p.returncode else "")
    if p.returncode:
        raise RuntimeError(f"worker {args} failed with {p.returncode}")
    return json.loads(p.stdout.strip().splitlines()[-1])


#: the members of ``--assembly``: the paper's w_e (and 0) x w_s x w_c, eq. 17, 1 run (36;
#: with 12 members the two workers' start-up, ~20 s each, outweighed their gain)
ASSEMBLY_GRID = ["--runs", "1", "--forms", "proposed"]
#: the untimed pass before the timed ones: one member with w_e = 0 and one with w_e > 0
#: (two programs), so every way finds the single-member programs in the persistent cache
WARM_GRID = ["--w-e", "0,0.001", "--w-s", "1e-5", "--w-c", "1", "--runs", "1",
             "--forms", "proposed"]
#: (label, chompjax sweep arguments) of the ways ``--assembly`` compares
ASSEMBLY_MODES = (("loop (members, 1 process)", ["--mode", "members", "--workers", "1"]),
                  ("2 worker processes", ["--mode", "members", "--workers", "2"]),
                  ("batched (one vmapped solve per step)", ["--mode", "batched"]))


def _sweep_cli(extra: list, out: str, grid: list) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "chompjax.cli", "sweep", "--out", out, "--no-plots",
                    *grid, *extra], check=True, capture_output=True, text=True, timeout=3600)
    return time.perf_counter() - t0


def assembly_main(args) -> None:
    """Whole assemblies of the same members run the three ways of ``chompjax sweep``,
    each as the CLI in a fresh process, after an untimed pass of each on two members
    (WARM_GRID: the loop's and the workers' programs are then in the persistent cache;
    the batched solve's depend on the batch size, so its timed run compiles them)."""
    from chompjax import sweep

    t_start, load0 = time.perf_counter(), "%.2f %.2f %.2f" % os.getloadavg()
    rows, res = [], {}
    with tempfile.TemporaryDirectory(prefix="chompjax-sweep-modes-") as tmp:
        for label, extra in ASSEMBLY_MODES:
            print(f"[{time.perf_counter() - t_start:6.0f} s] warm-up: {label}", flush=True)
            _sweep_cli(extra, os.path.join(tmp, "warm"), WARM_GRID)
        for k, (label, extra) in enumerate(ASSEMBLY_MODES):
            out = os.path.join(tmp, f"mode{k}")
            wall = _sweep_cli(extra, out, ASSEMBLY_GRID)
            res[label] = (wall, {sweep.member_key(r): r for r in
                                 sweep.read_rows(os.path.join(out, "sweep.csv"))})
            print(f"[{time.perf_counter() - t_start:6.0f} s] {label}: {wall:.1f} s", flush=True)
    loop_wall, ref = res[ASSEMBLY_MODES[0][0]]
    for label, (wall, got) in res.items():
        de = max(abs(got[k]["energy_cost"] - r["energy_cost"]) / max(abs(r["energy_cost"]),
                                                                     1e-12)
                 for k, r in ref.items())
        same = sum(got[k]["steps"] == r["steps"] for k, r in ref.items())
        rows.append([label, f"{wall:.1f}", f"{wall / len(ref):.2f}", f"{loop_wall / wall:.2f}x",
                     sum(r["inserted"] for r in got.values()), f"{same}/{len(ref)}",
                     f"{de:.1e}"])
    fastest = min(res, key=lambda k: res[k][0])
    targets = [["the fastest way is chompjax sweep's default (--mode members, one worker "
                "per core)", fastest, fastest == ASSEMBLY_MODES[1][0]],
               ["batched no slower per member than the loop",
                f"{loop_wall / res[ASSEMBLY_MODES[2][0]][0]:.2f}x",
                res[ASSEMBLY_MODES[2][0]][0] <= loop_wall]]
    publish("Weight sweep: whole assemblies, loop vs two workers vs batched (CPU)", [
        f"pr2-paper, the scenario's n and max_iters; {len(ref)} members "
        f"(`chompjax sweep {' '.join(ASSEMBLY_GRID)}`), each way as the CLI in a fresh "
        "process (wall time with its start-up) after an untimed pass of each on two "
        "members (the loop's and the workers' programs in the persistent compilation "
        "cache; the batched solve's programs depend on the batch size and are compiled "
        "in its timed run). Loop and workers: each member is chompjax plan's assembly loop in the "
        "planner's float32; batched: the members advance together, one jit(vmap) solve "
        "per step. 'Agreement' against the loop: members with the same number of steps, "
        "largest relative difference of the summed energy cost.",
        markdown_table(["way", "wall [s]", "per member [s]", "speed vs loop",
                        "inserted", "same steps", "energy cost rel. diff"], rows)],
        target_headers=["Target", "Measured", "Met"], targets=targets,
        total_s=time.perf_counter() - t_start, load_at_start=load0,
        append=not args.no_append)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--assembly", action="store_true",
                    help="whole assemblies: the loop, two worker processes and the batched "
                         "sweep side by side (instead of the one-step solver comparison)")
    ap.add_argument("--ns", default="100,300")
    ap.add_argument("--batches", default="1,27,81")
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--cache-n", type=int, default=100)
    ap.add_argument("--cache-batch", type=int, default=27)
    ap.add_argument("--skipped", default="batch sizes 270 and 810, n = 1000",
                    help="what was left out for time (printed with the results)")
    ap.add_argument("--no-append", action="store_true")
    ap.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--cache-worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    batches = [int(s) for s in args.batches.split(",") if s]
    if args.worker is not None:
        return worker(args.worker, args.iters, batches)
    if args.cache_worker is not None:
        return cache_worker(args.cache_worker, args.cache_n, args.iters, args.cache_batch)
    if args.assembly:
        return assembly_main(args)

    t_start = time.perf_counter()
    load0 = "%.2f %.2f %.2f" % os.getloadavg()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    results = []
    for n in [int(s) for s in args.ns.split(",") if s]:
        log(f"n={n}: worker")
        results.append(_run(["--worker", str(n), "--iters", str(args.iters),
                             "--batches", args.batches], timeout=900))
    with tempfile.TemporaryDirectory(prefix="chompjax-jaxcache-") as cdir:
        cargs = ["--cache-worker", cdir, "--cache-n", str(args.cache_n), "--iters",
                 str(args.iters), "--cache-batch", str(args.cache_batch)]
        log("cache: cold")
        cold = _run(cargs, timeout=600)
        n_files = sum(len(f) for _, _, f in os.walk(cdir))
        log("cache: warm")
        warm = _run(cargs, timeout=600)

    table, targets = [], []
    for r in results:
        n = r["n"]
        for row in r["rows"]:
            b = row["B"]
            lp, bp, mp = row["loop_s"] / b, row["batched_s"] / b, row["mapped_s"] / b
            table.append([n, b, f"{lp * 1e3:.3g}", f"{bp * 1e3:.3g}", f"{lp / bp:.2f}x",
                          f"{mp * 1e3:.3g}", f"{lp / mp:.2f}x",
                          f"{row['compile_s']:.1f}", f"{row['loop_rss_mb']:.0f}",
                          f"{row['batched_rss_mb']:.0f}",
                          "%d-%d / %d-%d" % (*row["iters_loop"], *row["iters_batched"]),
                          f"{row['max_rel_obj_diff']:.1e}"])
        rows = r["rows"]
        last = rows[-1]
        ratio = (last["loop_s"] / last["batched_s"])
        if last["B"] >= 81:
            targets.append([f"n={n}: batched >= {TARGET_RATIO:g}x the loop's throughput at "
                            f"B={last['B']}", f"{ratio:.2f}x",
                            "met" if ratio >= TARGET_RATIO else "NOT met"])
        m_ratio = last["loop_s"] / last["mapped_s"]
        targets.append([f"n={n}: the batched solve (mapped, the default on a CPU) no slower "
                        f"per member than the loop at B={last['B']} (within 5 %)",
                        f"{m_ratio:.2f}x",
                        "met" if m_ratio >= 0.95 else "NOT met"])
        per = [x["batched_s"] / x["B"] for x in rows]
        flat = all(per[i + 1] <= per[i] * 1.1 for i in range(len(per) - 1))
        targets.append([f"n={n}: batched time per member flat or falling with B (within 10%)",
                        " -> ".join(f"{p * 1e3:.3g}" for p in per) + " ms",
                        "met" if flat else "NOT met"])
    one_time = [[r["n"], f"{r['loop_compile_s']:.1f}", f"{r['setup_rss_mb']:.0f}"]
                for r in results]
    speed = cold["compile_s"] / max(warm["compile_s"], 1e-9)
    cache_rows = [["cold (empty cache folder)", f"{cold['compile_s']:.2f}",
                   f"{cold['first_run_s']:.2f}"],
                  ["warm (same folder, new process)", f"{warm['compile_s']:.2f}",
                   f"{warm['first_run_s']:.2f}"]]
    targets.append(["persistent compilation cache: warm compile faster than cold",
                    f"{speed:.1f}x ({n_files} cache files)",
                    "met" if speed > 2.0 else "NOT met"])
    total = time.perf_counter() - t_start
    publish("Weight sweep: batched solve vs loop (CPU)", [
        f"pr2-paper first step (left arm, start configuration -> first key pose), "
        f"max_iters = min_iters = {args.iters}, rel_tol = 0 (every member runs exactly "
        f"{args.iters} iterations), members = the paper's w_e x w_s x w_c grid (27; "
        "beyond 27 repeated with w_e x 1.25, 1.5). 'Loop' = Python loop of jitted "
        "`solve_step` calls, 'batched' = one `sweep.batched_solver` call "
        "(jit(vmap(solve_step))), 'mapped' = one `sweep.mapped_solver` call (jit(lax.map("
        "solve_step)), `sweep.batched_solve`'s default on one CPU device). Per-member "
        "times are medians of whole loops / batched "
        "calls divided by B (loop: 5 repeats at B=1, 2 at B<=30, 1 above; batched: 2 / 1 "
        "repeat(s) after a first run). Peak RSS = VmHWM of the worker process (one per n) "
        "reset before each configuration; it includes the interpreter, JAX and compiled code. "
        "**The machine was shared and loaded** (2 cores, other jobs running): times are "
        f"noisy. Skipped for time: {args.skipped}.",
        markdown_table(["n", "B", "Loop per member [ms]", "Batched per member [ms]",
                        "Throughput batched/loop", "Mapped per member [ms]",
                        "Throughput mapped/loop", "Batched jit compile [s]",
                        "Peak RSS loop [MB]", "Peak RSS batched [MB]",
                        "Iterations loop / batched", "max rel. objective diff"], table),
        "**One-time costs**: `solve_step` (single) jit compile = first call minus a warm "
        "call; RSS after set-up (imports, Planner, IK, key poses).",
        markdown_table(["n", "solve_step compile [s]", "RSS after set-up [MB]"], one_time),
        f"**Persistent compilation cache** (`jax_compilation_cache_dir`, "
        f"`jax_persistent_cache_min_compile_time_secs=0`): `batched_solver(...).lower(...)"
        f".compile()` of n={args.cache_n}, B={args.cache_batch} in two fresh subprocesses "
        "sharing one new cache folder.",
        markdown_table(["Process", "lower + compile [s]", "first run [s]"], cache_rows),
    ], target_headers=["Target", "Measured", "Status"], targets=targets, total_s=total,
        load_at_start=load0, append=not args.no_append)


if __name__ == "__main__":
    main()
