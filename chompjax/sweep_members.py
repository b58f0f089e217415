"""Weight-sweep members one at a time: each member is the assembly loop of ``chompjax
plan`` (:meth:`chompjax.task.Planner.plan` with the member's weights, cost form and
start), run in a pool of worker processes (sec. 6.2, Tables 1-3).

The other way to run a sweep, all members of a chunk advanced together in one vmapped
solve per step, is :func:`chompjax.sweep.run_chunk`. On this project's 2-core CPU the
members run one at a time in two worker processes are the faster
(``benchmarks/bench_sweep.py --assembly``, figures in ``benchmarks/RESULTS.md``), so
they are ``chompjax sweep``'s default. Each member's step solves run in the planner's
``ChompParams.dtype`` (float32 by default), as in ``chompjax plan``; as in the batched
sweep, the MuJoCo re-check of each step is not run (the collision flag is the solver's:
the sphere model at the waypoints).
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing as mp
import os
import time
from typing import Callable, Iterator

import jax.numpy as jnp
import numpy as np

from chompjax.functional import ChompParams
from chompjax.kinematics import grasp_frame
from chompjax.scenario import Scenario
from chompjax.task import ARMS, AssemblyPlan, Planner


def member_params(params: ChompParams, m: dict) -> ChompParams:
    """The scenario's planner parameters with member ``m``'s weights (w_c, w_s, w_e of
    eq. 4, dimensionless) and cost form (eq. 16 "original" or eq. 17 "proposed")."""
    return dataclasses.replace(params, w_c=float(m["w_c"]), w_s=float(m["w_s"]),
                               w_e=float(m["w_e"]), cost_form=str(m["cost_form"]))


def start_offset(run: int, arm: str, perturbation: float) -> np.ndarray:
    """The offset (3,) [m] of run ``run``'s start grasp point of ``arm``: zero for run 0,
    else normal with std ``perturbation`` seeded by the run and the arm (the same for
    every weight combination, so weights are compared on equal starts)."""
    if int(run) == 0:
        return np.zeros(3)
    return np.random.default_rng(1000 * int(run) + (arm == "right")).normal(0, perturbation, 3)


def member_start(planner: Planner, m: dict, perturbation: float) -> dict:
    """Member ``m``'s start configuration, arm -> (7,) [rad]: run 0 is ``chompjax
    plan``'s (:meth:`Planner.start_configuration`); run r > 0 moves each start grasp point
    by :func:`start_offset`, IK seeded from the run-0 start."""
    q0 = planner.start_configuration()
    if int(m["run"]) == 0:
        return q0
    q = {}
    for arm, p0 in planner.start_points().items():
        off = start_offset(m["run"], arm, perturbation)
        sol = planner.robot.ik(arm, planner.cyl.to_world(np.asarray(p0) + off)[None],
                               planner.rot_world[arm], q_seed=q0[arm], n_seeds=32, iters=200)
        if not bool(np.asarray(sol.success)[0]):
            raise ValueError(f"perturbed start of the {arm} arm out of reach for run "
                             f"{m['run']} (offset {np.round(off, 4).tolist()} m)")
        q[arm] = np.asarray(sol.q)[0]
    return q


def member_row(planner: Planner, plan: AssemblyPlan, m: dict, time_s: float) -> tuple:
    """The sweep row of member ``m`` (``chompjax.sweep.CSV_FIELDS``: summed costs of
    eqs. 15, 5 and the smoothness term, grasp-point path lengths [m], the largest x_d
    [m], iterations) and its grasp-point paths per step {i: (arm, (T, 3) cylinder frame
    [m], ok)} for the figures."""
    steps = plan.steps
    tot = lambda k: float(sum(float(s.result[k]) for s in steps))
    length = {a: 0.0 for a in ARMS}
    paths = {}
    for s in steps:
        p = np.asarray(grasp_frame(planner.robot.chain(s.arm), jnp.asarray(s.trajectory))[0])
        length[s.arm] += float(np.linalg.norm(np.diff(p, axis=0), axis=-1).sum())
        paths[s.index] = (s.arm, planner.cyl.to_cyl(p), True)
    stopped = not plan.inserted and len(steps) < planner.sc.task.max_steps
    row = {**m, "collision_cost": tot("obstacle_cost"), "energy_cost": tot("energy_cost"),
           "smoothness_cost": tot("smoothness_cost"), "inserted": bool(plan.inserted),
           "steps": len(steps), "collision_free": not stopped,
           "path_left_m": length["left"], "path_right_m": length["right"],
           "max_deformation_m": max((float(s.result["max_deformation"]) for s in steps),
                                    default=-np.inf),
           "iterations": tot("iterations"),
           "converged_steps": float(np.mean([bool(s.result["converged"]) for s in steps]))
           if steps else 0.0, "time_s": time_s}
    return row, paths


def run_member(planner: Planner, m: dict, perturbation: float) -> tuple:
    """Plan member ``m``'s whole assembly; returns (row, paths) of :func:`member_row`."""
    t0 = time.perf_counter()
    plan = planner.plan(q_start=member_start(planner, m, perturbation),
                        params=member_params(planner.sc.planner, m))
    return member_row(planner, plan, m, time.perf_counter() - t0)


_PLANNER: dict = {}


def _worker_init(sc: Scenario) -> None:
    import chompjax

    chompjax.enable_compilation_cache()
    _PLANNER["p"] = Planner(sc)


def _worker_run(m: dict, perturbation: float) -> tuple:
    return run_member(_PLANNER["p"], m, perturbation)


def run_members(sc: Scenario, members: list, perturbation: float = 0.002,
                workers: int = 2) -> Iterator[tuple]:
    """Yield (member, row, paths) as members finish, ``workers`` processes planning one
    member at a time each (``workers = 1``: in this process, in order)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if workers == 1:
        planner = Planner(sc)
        for m in members:
            yield (m, *run_member(planner, m, perturbation))
        return
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                initargs=(sc,)) as pool:
        futs = {pool.submit(_worker_run, m, perturbation): m for m in members}
        for f in cf.as_completed(futs):
            yield (futs[f], *f.result())


def default_workers() -> int:
    """Worker processes of a sweep by default: one per core the process may use."""
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else (os.cpu_count() or 1))


def eta_line(done: int, total: int, t0: float, clock: Callable[[], float] = time.perf_counter
             ) -> str:
    """``done/total members, elapsed, ETA`` [s] from the mean time per finished member."""
    el = clock() - t0
    eta = el / done * (total - done) if done else float("nan")
    return (f"{done}/{total} members, {el:6.0f} s elapsed, ETA "
            + (f"{eta:5.0f} s" if done else "  ? s"))
