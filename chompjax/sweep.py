"""Weight sweeps as one batched solve (sec. 6.2, Tables 1-3, Figs. 7-10).

A sweep member is one (w_e, w_s, w_c, cost form, run); runs differ by a seeded
perturbation of the start grasp points (``SweepGrid.perturbation`` [m], normal, per
coordinate). The assembly loop advances every member by its own key poses; at each
step the key poses of all members are searched in ONE batched IK call and their
trajectories are planned in ONE ``jax.vmap``-ed :func:`~chompjax.functional.solve_step`
call (problems and weights batched together), sharded over all JAX devices when there
are several. A member stops when it is inserted or when its step has no feasible key
pose or no collision-free trajectory (it is then reported not inserted); finished
members stay in the batch (fixed shapes, no recompile) with their results ignored.
As in ``chompjax plan``, a trajectory in collision is discarded and the member's next
feasible key pose is tried (up to ``task.retries``; each round is one batched solve);
the MuJoCo re-check of ``chompjax plan`` is not run: the collision flag is the
solver's (sphere model at the waypoints).

Cost forms are a static switch, so each chunk holds members of one form.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import itertools
import os
import resource
import sys
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import findings as fd
from chompjax import functional as fn
from chompjax import ring_energy as re
from chompjax import sweep_members as sm
from chompjax.functional import ChompParams
from chompjax.kinematics import grasp_frame
from chompjax.ring_step import StepProblem, motion_problem, solve_step, step_result, step_terms
from chompjax.scenario import Scenario
from chompjax.task import ARMS, Planner

PAPER_W_E = (0.0005, 0.001, 0.002)
PAPER_W_S = (5e-6, 1e-5, 2e-5)
PAPER_W_C = (0.5, 1.0, 2.0)
CSV_FIELDS = ("w_e", "w_s", "w_c", "cost_form", "run", "collision_cost", "energy_cost",
              "smoothness_cost", "inserted", "steps", "collision_free", "path_left_m",
              "path_right_m", "max_deformation_m", "iterations", "converged_steps", "time_s")


@dataclass(frozen=True)
class SweepGrid:
    """The sweep: every combination of the lists, ``runs`` times each."""

    w_e: tuple = (0.0,) + PAPER_W_E
    w_s: tuple = PAPER_W_S
    w_c: tuple = PAPER_W_C
    cost_forms: tuple = ("proposed", "original")
    runs: int = 3
    seed: int = 0
    perturbation: float = 0.002

    def __post_init__(self):
        for name in ("w_e", "w_s", "w_c"):
            vals = getattr(self, name)
            if not vals or any((not np.isfinite(v)) or v < 0 for v in vals):
                raise ValueError(f"sweep {name} must be a non-empty list of finite values >= 0, "
                                 f"got {vals!r}")
        for f in self.cost_forms:
            if f not in sdf.COST_FORMS:
                raise ValueError(f"cost form {f!r} is not one of {sdf.COST_FORMS}")
        if self.runs < 1:
            raise ValueError(f"runs must be >= 1, got {self.runs}")

    def members(self) -> list:
        out = []
        for form, we, ws, wc, run in itertools.product(self.cost_forms, self.w_e, self.w_s,
                                                       self.w_c, range(self.runs)):
            out.append({"w_e": we, "w_s": ws, "w_c": wc, "cost_form": form, "run": run})
        return out


def member_key(m: dict) -> tuple:
    return (float(m["w_e"]), float(m["w_s"]), float(m["w_c"]), str(m["cost_form"]),
            int(m["run"]))


def _stack(trees: list):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


#: StepProblem fields that differ between the members of a sweep step (batched); the
#: arm chain, scene, ring and cylinder are the same for every member and stay unbatched,
#: so the vmapped solve keeps them as shared constants (one GEMM per link for the whole
#: batch instead of a batched matmul of B copies)
MEMBER_FIELDS = ("q_start", "q_goal", "other_in", "other_out", "other_centres", "other_radii",
                 "ring_state", "other_grid")
_DATA_FIELDS = tuple(f.name for f in dataclasses.fields(StepProblem) if f.name != "ring_model")


def _member_axes(ring_model: str) -> StepProblem:
    """vmap's in_axes for a stacked StepProblem: 0 on the member fields (static fields as
    the problems have them)."""
    return StepProblem(**{n: (0 if n in MEMBER_FIELDS else None) for n in _DATA_FIELDS},
                       ring_model=ring_model)


def stack_problems(problems: list) -> StepProblem:
    """One StepProblem for a batch of members: the member fields stacked on a leading
    axis, the shared fields taken from the first (checked equal in all)."""
    first = problems[0]
    for name in (n for n in _DATA_FIELDS if n not in MEMBER_FIELDS):
        ref = jax.tree_util.tree_leaves(getattr(first, name))
        for k, p in enumerate(problems[1:], 1):
            other = jax.tree_util.tree_leaves(getattr(p, name))
            if (getattr(p, name) is not getattr(first, name)
                    and not all(np.array_equal(np.asarray(a), np.asarray(b))
                                for a, b in zip(ref, other, strict=True))):
                raise ValueError(f"problem {k} differs from problem 0 in the shared field "
                                 f"{name!r}; only {MEMBER_FIELDS} may differ in a batch")
    stacked = {n: jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]),
                                         *[getattr(p, n) for p in problems])
               for n in MEMBER_FIELDS}
    return dataclasses.replace(first, **stacked)


@functools.lru_cache(maxsize=2)
def batched_solver(ring_model: str = "held"):
    """The jitted ``vmap(solve_step)`` with the member fields batched (see
    :func:`batched_solve`; one program for both arms) for problems of ``ring_model``; has
    ``.lower`` for ahead-of-time compilation."""
    return jax.jit(jax.vmap(solve_step, in_axes=(_member_axes(ring_model), 0)))


#: iterations of one piece of a compacted batched solve (:func:`batched_solve`), and the
#: least batch that is compacted by default
CHUNK, COMPACT_MIN = 16, 8


@functools.lru_cache(maxsize=2)
def _batched_parts(ring_model: str = "held"):
    """Jitted, vmapped (init, continue CHUNK iterations, result) of the step solve."""
    axes = _member_axes(ring_model)

    def init(p, prm):
        return fn.solve_init(motion_problem(p), prm, step_terms(p, prm))

    def cont(p, prm, s):
        return fn.solve_continue(motion_problem(p), prm, step_terms(p, prm), s, CHUNK)

    def fin(p, prm, s):
        return step_result(p, prm, fn.solve_result(motion_problem(p), prm,
                                                   step_terms(p, prm), s))

    vm = lambda f, extra: jax.jit(jax.vmap(f, in_axes=(axes, 0) + (0,) * extra))
    return vm(init, 0), vm(cont, 1), vm(fin, 1)


def _take_members(problem: StepProblem, idx) -> StepProblem:
    return dataclasses.replace(problem, **{
        n: jax.tree_util.tree_map(lambda x: x[idx], getattr(problem, n))
        for n in MEMBER_FIELDS})


def bucket_sizes(batch: int) -> tuple:
    """The batch sizes a compacted solve of ``batch`` members runs at (B and B/3 rounded
    up): one compiled program each (each compile of the vmapped loop takes ~10 s here)."""
    return tuple(sorted({batch, -(-batch // 3)}, reverse=True))


@functools.lru_cache(maxsize=2)
def mapped_solver(ring_model: str = "held"):
    """The jitted ``lax.map(solve_step)`` over the members of a stacked problem: one
    program, the members one after another, each in its own while loop (so each stops
    when it is done). On a CPU it is as fast per member as a loop of ``solve_step`` calls,
    where the vmapped solver is not: pr2-paper's first step, n = 300, B = 18, 20
    iterations each, 110.0 / 121.8 ms a member against the loop's 109.8 / 123.2 ms and
    vmap's 185.6 / 189.9 ms (two rounds, the same objectives to the last bit)."""
    del ring_model          # (the problems carry it; one cached program per model)

    def run(problem, params):
        xs = ({n: getattr(problem, n) for n in MEMBER_FIELDS}, params)
        return jax.lax.map(
            lambda m: solve_step(dataclasses.replace(problem, **m[0]), m[1]), xs)

    return jax.jit(run)


def batched_solve(problem: StepProblem, params: ChompParams, compact: bool | None = None,
                  mapped: bool | None = None):
    """Solve one step for a batch of members in jitted calls: ``problem`` from
    :func:`stack_problems`, every leaf of ``params`` with the batch axis first.

    ``mapped`` (default: on a single CPU device unless ``compact`` is asked for): one
    :func:`mapped_solver` call, the members one after another in one program, the fastest
    batched form on a CPU. Otherwise vmapped:

    ``compact`` (default: on a single device and for COMPACT_MIN members or more; fewer
    do not repay the extra compiled programs): the solve runs in pieces of CHUNK
    iterations, and each piece only for the members not yet done, gathered into the
    smallest of :func:`bucket_sizes` that holds them (a converged member stops costing;
    the results are those of one uninterrupted solve). Off: one
    ``jit(vmap(solve_step))`` call (:func:`batched_solver`), in which every member
    iterates until the last is done."""
    if mapped is None:
        mapped = (not compact and jax.default_backend() == "cpu"
                  and jax.device_count() == 1)
    if mapped:
        return mapped_solver(problem.ring_model)(problem, params)
    if compact is None:
        batch = int(jax.tree_util.tree_leaves(problem.q_start)[0].shape[0])
        compact = jax.device_count() == 1 and batch >= COMPACT_MIN
    if not compact:
        return batched_solver(problem.ring_model)(problem, params)
    init, cont, fin = _batched_parts(problem.ring_model)
    state = init(problem, params)
    sizes = bucket_sizes(int(state.it.shape[0]))
    while True:
        act = np.flatnonzero(~np.asarray(state.done))
        if act.size == 0:
            break
        size = min(z for z in sizes if z >= act.size)
        if size == sizes[0] and act.size == size:
            state = cont(problem, params, state)
            continue
        idx = np.concatenate([act, np.full(size - act.size, act[-1])])
        take = lambda t: jax.tree_util.tree_map(lambda x: x[idx], t)
        part = cont(_take_members(problem, idx), take(params), take(state))
        state = jax.tree_util.tree_map(lambda full, new: full.at[act].set(new[:act.size]),
                                       state, part)
    return fin(problem, params, state)


def _shard(tree, batched=None):
    """Shard the leading (batch) axis over all devices when there are several; leaves
    whose ``batched`` flag (a matching pytree of bools) is False are replicated."""
    devs = jax.devices()
    if len(devs) == 1:
        return tree
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.array(devs), ("batch",))
    split = NamedSharding(mesh, PartitionSpec("batch"))
    rep = NamedSharding(mesh, PartitionSpec())
    if batched is None:
        return jax.tree_util.tree_map(lambda x: jax.device_put(x, split), tree)
    return jax.tree_util.tree_map(lambda x, b: jax.device_put(x, split if b else rep),
                                  tree, batched)


def _shard_problem(problem: StepProblem) -> StepProblem:
    flags = dataclasses.replace(problem, **{
        n: jax.tree_util.tree_map(lambda _, b=n in MEMBER_FIELDS: b, getattr(problem, n))
        for n in _DATA_FIELDS})
    return _shard(problem, flags)


def _progress(i: int, total: int, label: str, t0: float):
    width = 30
    done = int(width * i / max(total, 1))
    sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {i}/{total} {label} "
                     f"{time.perf_counter() - t0:6.1f}s")
    sys.stderr.flush()
    if i == total:
        sys.stderr.write("\n")


def run_chunk(planner: Planner, members: list, perturbation: float = 0.002,
              show_progress: bool = True, keep_paths: bool = False) -> tuple[list, dict]:
    """Run the assembly for a chunk of members (one cost form) in batched solves.

    Returns one result row per member and, if ``keep_paths``, each member's grasp-point
    paths per step (cylinder frame) for plots.
    """
    sc, task = planner.sc, planner.sc.task
    form = members[0]["cost_form"]
    assert all(m["cost_form"] == form for m in members)
    members_p = members + [members[-1]] * ((-len(members)) % jax.device_count())
    Bp = len(members_p)
    q = _member_starts(planner, members_p, perturbation)
    params_b = _shard(_stack([dataclasses.replace(sc.planner, w_c=m["w_c"], w_s=m["w_s"],
                                                  w_e=m["w_e"], cost_form=form)
                              for m in members_p]))
    acc = _totals(Bp)
    active = np.ones(Bp, bool)
    # the ring's state (the catch) per member, advanced after each step as chompjax plan
    # does (Planner.advance_ring_state)
    state = [re.RingState.initial() for _ in range(Bp)]
    paths: dict = {}
    t0 = time.perf_counter()
    for i in range(1, task.max_steps + 1):
        if not active.any():
            break
        arm, other = ARMS[(i - 1) % 2], ARMS[i % 2]
        res, ok = _step_with_retries(planner, arm, other, q, state, active, params_b)
        traj = np.asarray(res.trajectory)
        for b in np.flatnonzero(ok):
            q[arm][b] = traj[b, -1]
            state[b] = planner.advance_ring_state(state[b], {a: q[a][b] for a in ARMS})
        # grasp-point paths of the moving arm (world, for path lengths)
        p = np.asarray(grasp_frame(planner.robot.chain(arm), jnp.asarray(traj))[0])
        if keep_paths:
            paths[i] = (arm, planner.cyl.to_cyl(p), ok.copy())
        _accumulate(acc, arm, res, ok, active, p)
        now_in = np.array([ok[b] and planner.inserted({"left": q["left"][b],
                                                       "right": q["right"][b]})
                           for b in range(Bp)])
        acc["inserted"] |= now_in
        active &= ok & ~now_in
        if show_progress:
            _progress(i, task.max_steps, f"step {i} ({arm}), {int(active.sum())} active", t0)
    if show_progress and active.any():
        _progress(task.max_steps, task.max_steps, "done", t0)
    return _rows(members, acc, (time.perf_counter() - t0) / len(members)), paths


def _member_starts(planner: Planner, members: list, perturbation: float) -> dict:
    """Each member's start configuration per arm, arm -> (B, 7) [rad]: run 0 at the
    scenario's start, run r > 0 with the grasp point moved by a normal offset (std
    ``perturbation`` [m]) seeded by r (the same for every weight combination, so weights
    are compared on equal starts), IK seeded from the unperturbed start (one IK branch)."""
    q = {}
    for arm, p0 in planner.start_points().items():
        offs = np.array([sm.start_offset(m["run"], arm, perturbation) for m in members])
        q0, ok0 = planner.solve_ik(arm, np.asarray(p0), planner.robot.home(arm))
        sol = planner.robot.ik(arm, planner.cyl.to_world(np.asarray(p0) + offs),
                               planner.rot_world[arm], q_seed=q0[0], n_seeds=32, iters=200)
        qs, ok = np.asarray(sol.q), np.asarray(sol.success)
        if not (ok0.all() and ok.all()):
            bad = [member_key(m) for m, o in zip(members, ok) if not o]
            raise ValueError(f"perturbed start of the {arm} arm out of reach for {bad[:3]}")
        q[arm] = np.array(qs)
    return q


def _step_with_retries(planner: Planner, arm: str, other: str, q: dict, state: list,
                       active: np.ndarray, params_b) -> tuple:
    """One step of every active member: Algorithm 1's key poses per member, exactly as
    chompjax plan finds them (run 0 of a weight combination reproduces its key poses); a
    trajectory in collision is discarded and the member's next key pose tried, each retry
    round one batched solve. Returns (the batched StepResult, ok (B,) bool)."""
    Bp = len(active)
    tries = planner.sc.task.retries
    order = [[c[1] for c in planner.key_pose_search(
                 arm, {"left": q["left"][b], "right": q["right"][b]}, state[b])[:tries]]
             if active[b] else [] for b in range(Bp)]
    ok = np.zeros(Bp, bool)
    res = None
    for attempt in range(tries):
        need = np.array([active[b] and not ok[b] and attempt < len(order[b])
                         for b in range(Bp)])
        if not need.any():
            break
        goals = [order[b][attempt] if need[b] else q[arm][b] for b in range(Bp)]
        problems = [planner.problem(arm, q[arm][b], goals[b], q[other][b], state[b])
                    for b in range(Bp)]
        # in the planner's floating type, as chompjax plan solves (task._solve)
        dt = jnp.dtype(params_b.dtype)
        r = jax.device_get(batched_solve(
            _shard_problem(fn.cast_floats(stack_problems(problems), dt)),
            fn.cast_floats(params_b, dt)))
        r = jax.tree_util.tree_map(
            lambda x: np.asarray(x, np.float64) if np.asarray(x).dtype.kind == "f" else x, r)
        take = need & np.asarray(r.collision_free)
        res = r if res is None else jax.tree_util.tree_map(
            lambda new, old: np.where(take.reshape((-1,) + (1,) * (np.ndim(new) - 1)),
                                      new, old), r, res)
        ok |= take
    return res, ok


def _totals(B: int) -> dict:
    """A chunk's per-member sums, all zero: costs, steps, path lengths, x_d, flags."""
    acc = {k: np.zeros(B) for k in ("collision_cost", "energy_cost", "smoothness_cost",
                                    "path_left_m", "path_right_m", "iterations", "converged")}
    acc.update(steps=np.zeros(B, int), max_deformation_m=np.full(B, -np.inf),
               inserted=np.zeros(B, bool), collision_free=np.ones(B, bool))
    return acc


def _accumulate(acc: dict, arm: str, res, ok: np.ndarray, active: np.ndarray,
                p: np.ndarray) -> None:
    """Add one step's results of the members that took it (``ok``) to ``acc``; ``p``
    (B, T, 3): the moving gripper's path [m]."""
    seg = np.linalg.norm(np.diff(p, axis=1), axis=-1).sum(axis=1)
    acc[f"path_{arm}_m"] += np.where(ok, seg, 0.0)
    for k, f in (("collision_cost", "obstacle_cost"), ("energy_cost", "energy_cost"),
                 ("smoothness_cost", "smoothness_cost")):
        acc[k] += np.where(ok, np.asarray(getattr(res, f)), 0.0)
    acc["max_deformation_m"] = np.where(
        ok, np.maximum(acc["max_deformation_m"], np.asarray(res.max_deformation)),
        acc["max_deformation_m"])
    acc["iterations"] += np.where(ok, np.asarray(res.iterations), 0)
    acc["converged"] += ok & np.asarray(res.converged)
    acc["steps"] += ok
    acc["collision_free"] &= ~(active & ~ok)


def _rows(members: list, acc: dict, time_s: float) -> list:
    """One result row per member (the padding members dropped)."""
    keys = ("collision_cost", "energy_cost", "smoothness_cost", "path_left_m",
            "path_right_m", "max_deformation_m")
    return [{**m, **{k: acc[k][b] for k in keys[:3]},
             "inserted": bool(acc["inserted"][b]), "steps": int(acc["steps"][b]),
             "collision_free": bool(acc["collision_free"][b]),
             **{k: acc[k][b] for k in keys[3:]},
             "iterations": float(acc["iterations"][b]),
             "converged_steps": float(acc["converged"][b] / max(acc["steps"][b], 1)),
             "time_s": time_s}
            for b, m in enumerate(members)]


def read_done(csv_path: str) -> set:
    """Keys of the members already in a sweep CSV (for ``--resume``)."""
    if not os.path.isfile(csv_path):
        return set()
    done = set()
    with open(csv_path, newline="") as f:
        for row in csv.DictReader(f):
            if None in row.values():
                continue                      # a torn line (fields missing)
            try:
                done.add(member_key(row))
            except (KeyError, ValueError, TypeError):
                continue                      # a torn last line from an interruption
    return done


def drop_torn_tail(csv_path: str) -> None:
    """Cut a sweep CSV back to its last whole line: an interrupted write leaves a line
    without its newline, which the next appended row would run into."""
    if not os.path.isfile(csv_path) or os.path.getsize(csv_path) == 0:
        return
    with open(csv_path, "rb+") as f:
        data = f.read()
        if not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


def append_rows(csv_path: str, rows: list) -> None:
    """Append finished rows at once (one write, flushed and synced)."""
    new = not os.path.isfile(csv_path) or os.path.getsize(csv_path) == 0
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    if new:
        w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    lines = buf.getvalue()
    with open(csv_path, "a", newline="") as f:
        f.write(lines)
        f.flush()
        os.fsync(f.fileno())


def run_sweep(sc: Scenario, grid: SweepGrid, out_dir: str, *, mode: str = "members",
              workers: int = 0, chunk_size: int = 0, resume: bool = False,
              show_progress: bool = True, plot_paths: bool = True) -> dict:
    """Run a sweep, appending finished members to ``out_dir/sweep.csv``.

    Args:
      mode: "members" (default): each member is ``chompjax plan``'s assembly loop, one
        member at a time in ``workers`` processes (:mod:`chompjax.sweep_members`; the
        faster on a CPU, ``benchmarks/bench_sweep.py --assembly``); "batched": the
        members of a chunk advance together, one vmapped solve per step (:func:`run_chunk`).
      workers: processes of the "members" mode (0: one per core).
      chunk_size: members per batched solve (0: all members of one cost form).
      resume: skip members already in sweep.csv.

    Returns:
      a summary with the number of members run, seconds, peak RSS [MiB].
    """
    if mode not in SWEEP_MODES:
        raise ValueError(f"sweep mode must be one of {SWEEP_MODES}, got {mode!r}")
    if workers < 0 or chunk_size < 0:
        raise ValueError(f"workers and chunk_size must be >= 0, got {workers}, {chunk_size}")
    if mode == "batched" and sc.task.ending == "replay":
        raise ValueError(f"the batched sweep ends members by sec. 4.2's test only ('paper' "
                         f"or 'eyelets'); scenario task.ending = {sc.task.ending!r} needs "
                         "mode 'members'")
    os.makedirs(out_dir, exist_ok=True)
    csv_path = os.path.join(out_dir, "sweep.csv")
    if not resume and os.path.exists(csv_path):
        os.remove(csv_path)
    if resume:
        drop_torn_tail(csv_path)
    done = read_done(csv_path) if resume else set()
    todo = [m for m in grid.members() if member_key(m) not in done]
    t0 = time.perf_counter()
    workers = (workers or sm.default_workers()) if mode == "members" else 1
    if mode == "members":
        all_paths = _run_members(sc, grid, todo, csv_path, workers, show_progress, plot_paths)
    else:
        all_paths = _run_batched(sc, grid, todo, csv_path, chunk_size, show_progress,
                                 plot_paths)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rss += resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {"members_run": len(todo), "seconds": time.perf_counter() - t0,
            "peak_rss_mib": rss, "csv": csv_path, "paths": all_paths,
            "devices": jax.device_count(), "mode": mode, "workers": workers}


#: how a sweep runs its members (:func:`run_sweep`)
SWEEP_MODES = ("members", "batched")


def _run_members(sc, grid, todo, csv_path, workers, show_progress, plot_paths) -> dict:
    """The "members" mode: rows appended as members finish (resume per member)."""
    all_paths, t0 = {}, time.perf_counter()
    for k, (m, row, paths) in enumerate(sm.run_members(sc, todo, grid.perturbation,
                                                       workers), 1):
        append_rows(csv_path, [row])
        if plot_paths:
            all_paths[member_key(m)] = paths
        if show_progress:
            sys.stderr.write(f"{sm.eta_line(k, len(todo), t0)}: {member_key(m)} "
                             f"{'inserted' if row['inserted'] else 'NOT inserted'} in "
                             f"{row['steps']} steps ({row['time_s']:.1f} s)\n")
    return all_paths


def _run_batched(sc, grid, todo, csv_path, chunk_size, show_progress, plot_paths) -> dict:
    """The "batched" mode: chunks of one cost form, rows appended per chunk."""
    planner = Planner(sc)
    all_paths = {}
    for form in grid.cost_forms:
        ms = [m for m in todo if m["cost_form"] == form]
        size = chunk_size or len(ms) or 1
        for k in range(0, len(ms), size):
            chunk = ms[k:k + size]
            if show_progress:
                sys.stderr.write(f"chunk {form} {k // size + 1}: {len(chunk)} members\n")
            rows, paths = run_chunk(planner, chunk, grid.perturbation, show_progress,
                                    keep_paths=plot_paths)
            append_rows(csv_path, rows)
            if plot_paths:
                for b, m in enumerate(chunk):
                    all_paths[member_key(m)] = {i: (a, p[b], o[b]) for i, (a, p, o)
                                                in paths.items()}
    return all_paths


def read_rows(csv_path: str) -> list:
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        try:
            out.append({k: (r[k] if k == "cost_form" else
                            (r[k] == "True") if k in ("inserted", "collision_free")
                            else float(r[k])) for k in CSV_FIELDS})
        except (KeyError, ValueError, TypeError):     # a torn line
            continue
    return out


def _mean(rows, key, **match):
    vals = [r[key] for r in rows if all(np.isclose(r[k], v) if isinstance(v, float)
                                        else r[k] == v for k, v in match.items())]
    return float(np.mean(vals)) if vals else float("nan"), len(vals)


def findings(rows: list) -> list:
    """The paper's claims (sec. 6.2, Figs. 7-10) checked on our sweep rows: a list of
    :class:`chompjax.findings.Finding` (see that module for the rules)."""
    return fd.findings(rows)


def tables_markdown(rows: list, paper_csv: str | None = fd.PAPER_CSV) -> str:
    """Tables 1-3 in the paper's layout, ours (eq. 17, mean over runs) beside the paper's."""
    paper = {}
    if paper_csv and os.path.isfile(paper_csv):
        with open(paper_csv) as f:
            for r in csv.DictReader(line for line in f if not line.startswith("#")):
                paper[(float(r["w_e"]), float(r["w_s"]), float(r["w_c"]))] = (
                    float(r["collision_cost"]), float(r["energy_cost"]))
    prop = [r for r in rows if r["cost_form"] == "proposed"]
    lines = ["# Weight sweep: Tables 1-3", "",
             "Ours: summed collision cost (eq. 15, F_obs) and energy cost (eq. 5, F_energy) "
             "over all assembly steps, mean over runs, proposed cost (eq. 17). Our units "
             "are SI (see chompjax/functional.py); the paper's are not stated, so compare "
             "trends, not values.", ""]
    for we in sorted({r["w_e"] for r in prop if r["w_e"] > 0}):
        t = {0.0005: "Table 1", 0.001: "Table 2", 0.002: "Table 3"}.get(we, "Table")
        lines += [f"## {t}: w_e = {we:g}", "",
                  "| w_s | w_c | collision cost (ours) | energy cost (ours) | inserted | "
                  "collision cost (paper) | energy cost (paper) |", "|---|---|---|---|---|---|---|"]
        for ws in sorted({r["w_s"] for r in prop}):
            for wc in sorted({r["w_c"] for r in prop}):
                c, n = _mean(prop, "collision_cost", w_e=we, w_s=ws, w_c=wc)
                e, _ = _mean(prop, "energy_cost", w_e=we, w_s=ws, w_c=wc)
                ins, _ = _mean(prop, "inserted", w_e=we, w_s=ws, w_c=wc)
                pc, pe = paper.get((we, ws, wc), (float("nan"), float("nan")))
                lines.append(f"| {ws:g} | {wc:g} | {c:.4g} | {e:.4g} | {ins:.0%} of {n} | "
                             f"{pc:.4g} | {pe:.4g} |")
        lines.append("")
    lines += ["## Findings checked", "",
              "Each claim of sec. 6.2 and Figs. 7-10 as a rule fixed before measuring "
              "(chompjax/findings.py), the paper's own number (from its Tables 1-3 or text) "
              "beside ours. Cost comparisons use the members that completed the assembly "
              "(inserted, every step collision-free).", "",
              fd.findings_markdown(findings(rows)), ""]
    return "\n".join(lines)


def plot_paths(summary_paths: dict, out_dir: str, radius: float) -> list:
    """Figs. 7-10 style plots: the moving gripper's path at steps 3 and 4."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chompjax.report import _png, atomic_write

    written = []
    for step, fig_name, pick in (
        (3, "fig7_step3_eq16_vs_eq17.png", lambda k: k[0] == 0.0 and k[4] == 0),
        (3, "fig8_step3_collision_weights.png",
         lambda k: k[0] == 0.0 and k[3] == "proposed" and k[4] == 0),
        (3, "fig9_step3_energy_weight.png", lambda k: k[3] == "proposed" and k[4] == 0),
        (4, "fig10_step4_energy_weight.png", lambda k: k[3] == "proposed" and k[4] == 0),
    ):
        fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
        n = 0
        for key, steps in sorted(summary_paths.items()):
            if step not in steps or not pick(key):
                continue
            arm, p, ok = steps[step]
            if not ok:
                continue
            lab = f"w_e={key[0]:g} w_s={key[1]:g} w_c={key[2]:g} {key[3]}"
            ls = "--" if key[3] == "original" else "-"
            ax[0].plot(p[:, 0], p[:, 1], ls, label=lab, lw=1)
            ax[1].plot(p[:, 1], p[:, 2], ls, lw=1)
            n += 1
            if n >= 12:
                break
        if n == 0:
            plt.close(fig)
            continue
        ax[0].add_patch(plt.Circle((0, 0), radius, color="0.85"))
        ax[0].set(aspect="equal", xlabel="x [m]", ylabel="y [m]", title=f"step {step}: top")
        ax[1].set(xlabel="y [m]", ylabel="z [m]", title=f"step {step}: front")
        ax[0].legend(fontsize=6)
        atomic_write(os.path.join(out_dir, fig_name), _png(fig))
        plt.close(fig)
        written.append(fig_name)
    return written
