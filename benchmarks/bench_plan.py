"""End-to-end plan of a scenario (default pr2-paper): warm in-process plan with a breakdown,
the second ``chompjax plan`` run (persistent compile cache warm) and the first run on an
empty cache (a fresh machine).

Breakdown of the warm plan (verification included): key-pose IK (``Planner.solve_ik``),
CHOMP (``solve_step``, run as ``task._solve_program``), verification
(``verify.verifier``), and the rest (task-level Python, kinematics and dispatch). Its
output has a line ``NAME: warm plan X s`` per scenario. Targets (issue "Speed"): warm
plan <= 3 s with verification <= 20 % of it, second ``chompjax plan`` <= 12 s wall, first
run (empty cache) <= 60 s of planning.

    python benchmarks/bench_plan.py                    # appends to RESULTS.md
    python benchmarks/bench_plan.py --no-append --no-cli
    python benchmarks/bench_plan.py --no-cli --scenario pr2-paper examples/pr2-paper-firm.toml

With several scenarios each warm plan runs in a process of its own, the scenarios in
turn for ``--rounds`` rounds (each one's fastest round counts), and a table gives each
one's time over the first's (the targets are the first's). The shared machine's speed
drifts over minutes (every phase of one run 1.5-2x slower than the same plan's minutes
before), and in one process the second scenario's warm plan was 1.5x slower in three of
four orders tried (pr2-paper and pr2-paper-firm, 2026-12-24).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
from _common import markdown_table, publish  # noqa: E402

import chompjax  # noqa: E402,F401
from chompjax import task, verify  # noqa: E402
from chompjax.scenario import load_scenario  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _Timer:
    """Wraps a function and adds its wall time to a bucket (nested calls count once)."""

    def __init__(self):
        self.t = {}
        self.depth = 0

    def wrap(self, name, fn, block=False):
        def timed(*a, **k):
            if self.depth:
                return fn(*a, **k)
            self.depth += 1
            t0 = time.perf_counter()
            try:
                out = fn(*a, **k)
                return jax.block_until_ready(out) if block else out
            finally:
                self.t[name] = self.t.get(name, 0.0) + time.perf_counter() - t0
                self.depth -= 1
        return timed


def warm_plan(name: str, repeats: int):
    """Plan once (compile), then ``repeats`` times; per-phase times of the last."""
    sc = load_scenario(name)
    planner = task.Planner(sc)
    t0 = time.perf_counter()
    plan = planner.plan(verify=verify.verifier)
    first = time.perf_counter() - t0
    timer = _Timer()
    real_ik, real_solve = task.Planner.solve_ik, task._solve_program
    task.Planner.solve_ik = timer.wrap("key-pose IK", real_ik)
    task._solve_program = timer.wrap("CHOMP", real_solve, block=True)
    check = timer.wrap("verification", verify.verifier)
    try:
        walls = []
        for _ in range(repeats):
            timer.t.clear()
            t0 = time.perf_counter()
            plan = planner.plan(verify=check)
            walls.append(time.perf_counter() - t0)
    finally:
        task.Planner.solve_ik, task._solve_program = real_ik, real_solve
    wall = min(walls)
    parts = dict(timer.t)
    parts["task Python, kinematics, dispatch"] = walls[-1] - sum(parts.values())
    motion = len(plan.steps) * (sc.planner.n + 1) * float(sc.planner.dt)
    return dict(first=first, wall=wall, walls=walls, parts=parts, motion=motion,
                steps=len(plan.steps), inserted=bool(plan.inserted))


def warm_plan_apart(name: str, repeats: int) -> dict:
    """:func:`warm_plan` in a fresh Python process (its result as JSON on stdout)."""
    code = ("import json, sys; sys.path.insert(0, %r); import bench_plan; "
            "print('RESULT ' + json.dumps(bench_plan.warm_plan(%r, %d)))"
            % (os.path.dirname(os.path.abspath(__file__)), name, repeats))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode != 0 or not line:
        raise RuntimeError(f"warm plan of {name} failed: {p.stderr[-2000:]}")
    return json.loads(line[-1][len("RESULT "):])


def cli_plan(name: str, cache_dir: str) -> tuple[float, float]:
    """Wall time of ``chompjax plan NAME`` in a subprocess, and its own planning time."""
    env = dict(os.environ, CHOMPJAX_CACHE_DIR=cache_dir)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "chompjax.cli", "plan", name, "--out", out,
                            "--no-html"], capture_output=True, text=True, env=env, cwd=REPO)
        wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        raise RuntimeError(p.stderr[-2000:])
    m = re.search(r"in \d+ steps; ([0-9.]+) s", p.stdout)
    return wall, float(m.group(1)) if m else float("nan")


def _section(name: str, w: dict) -> str:
    """RESULTS.md's section of one scenario's warm plan: its runs and the phases' times."""
    print(f"{name}: warm plan {w['wall']:.2f} s ({w['steps']} steps, inserted "
          f"{w['inserted']}; the motion lasts {w['motion']:.1f} s)", flush=True)
    rows = [[k, f"{v:.3f}", f"{100 * v / sum(w['parts'].values()):.0f} %"]
            for k, v in w["parts"].items()]
    return (f"**{name}**, {w['steps']} steps, inserted {w['inserted']}; warm plan "
            f"{w['wall']:.2f} s (runs: " + ", ".join(f"{x:.2f}" for x in w["walls"])
            + f" s; first in process {w['first']:.1f} s); the motion lasts "
            f"{w['motion']:.1f} s\n\n" + markdown_table(["phase", "s", "share"], rows))


def _comparison(runs: dict) -> str:
    """The scenarios' warm plans side by side, each over the first's (ratios)."""
    ref = next(iter(runs.values()))
    rows = [[name, str(w["steps"]), str(w["inserted"]), f"{w['wall']:.2f}",
             ", ".join(f"{x:.2f}" for x in w.get("rounds", [w["wall"]])),
             f"{w['wall'] / ref['wall']:.2f}",
             f"{w['parts'].get('CHOMP', 0.0) / max(ref['parts'].get('CHOMP', 0.0), 1e-9):.2f}"]
            for name, w in runs.items()]
    table = markdown_table(["scenario", "steps", "inserted", "warm plan s", "rounds s",
                            "over the first", "CHOMP over the first's"], rows)
    print(table, flush=True)
    return "**Side by side** (a process each, one after the other)\n\n" + table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", nargs="+", default=["pr2-paper"],
                    help="built-in names or TOML files; the first is the one timed "
                         "against the targets, the others are compared with it")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2, help="with several scenarios: "
                    "rounds of a process per scenario (default 2)")
    ap.add_argument("--no-cli", action="store_true", help="skip the subprocess runs")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    t_all = time.perf_counter()
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    if len(args.scenario) == 1:
        runs = {args.scenario[0]: warm_plan(args.scenario[0], args.repeats)}
    else:
        rounds = [{name: warm_plan_apart(name, args.repeats) for name in args.scenario}
                  for _ in range(args.rounds)]
        runs = {name: min((r[name] for r in rounds), key=lambda w: w["wall"])
                for name in args.scenario}
        for name in args.scenario:
            runs[name]["rounds"] = [r[name]["wall"] for r in rounds]
    sections = [_section(name, w) for name, w in runs.items()]
    if len(runs) > 1:
        sections.append(_comparison(runs))
    name, w = args.scenario[0], runs[args.scenario[0]]
    share = w["parts"].get("verification", 0.0) / sum(w["parts"].values())
    targets = [["warm in-process plan (verification included)", "<= 3 s",
                f"{w['wall']:.2f} s", "yes" if w["wall"] <= 3 else "NO"],
               ["verification share of the warm plan", "<= 20 %", f"{100 * share:.0f} %",
                "yes" if share <= 0.2 else "NO"],
               ["motion time / warm plan time", "-", f"{w['motion'] / w['wall']:.1f}x", "-"]]
    if not args.no_cli:
        with tempfile.TemporaryDirectory() as cache:
            cold, cold_plan = cli_plan(name, cache)
            second, second_plan = cli_plan(name, cache)
        print(f"chompjax plan: first {cold:.1f} s wall ({cold_plan:.1f} s planning), "
              f"second {second:.1f} s wall", flush=True)
        targets += [["second `chompjax plan` (cache warm), wall", "<= 12 s",
                     f"{second:.1f} s", "yes" if second <= 12 else "NO"],
                    ["first `chompjax plan` (empty cache), planning", "<= 60 s",
                     f"{cold_plan:.1f} s ({cold:.1f} s wall)",
                     "yes" if cold_plan <= 60 else "NO"]]
    publish(f"End-to-end plan: {', '.join(args.scenario)}", sections,
            target_headers=["target", "goal", "measured", "met"], targets=targets,
            total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
