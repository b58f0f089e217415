"""Benchmark chompjax kinematics against pytorch-kinematics and MuJoCo MJX.

1. FK of N random in-limit configurations of an arm's grasp frame: chompjax
   (``jax.jit(grasp_frame)``, float64 and float32) vs pytorch-kinematics
   ``SerialChain.forward_kinematics`` (float32 and float64, ``torch.no_grad``) vs MJX
   ``mjx.kinematics`` under ``jax.jit(jax.vmap(...))`` on the whole robot.
2. Full-pose IK of 100 and 1000 reachable targets (FK of random in-limit
   configurations) at 1 mm / 1 deg: chompjax ``solve_ik`` vs pytorch-kinematics
   ``PseudoInverseIK``, from the same 8 starts per target (the perturbed true
   configuration plus 7 uniform in-limit ones). Success of both is checked here with
   chompjax float64 FK (position and angle error, and joint limits).

Usage::

    python benchmarks/bench_kinematics.py                 # PR2 + Baxter, appends RESULTS.md
    python benchmarks/bench_kinematics.py --robots pr2 --no-append

Notes on fairness (also printed with the results):
  * pytorch-kinematics runs the same 7-joint chain as chompjax (arm base link to grasp
    link; targets expressed in the base frame). The root-link chain the tests use
    (PR2: with the torso joint held fixed) is timed too, for FK only.
  * torch runs with the thread count that gave the faster pk FK here (1 or all CPUs; on
    a shared, loaded 2-core machine the OpenMP pool can be far slower than 1 thread).
  * pk parses continuous joints with limits [0, 0]; they are set to [-pi, pi] (the
    range chompjax samples its random starts from), otherwise pk's joint-limit
    enforcement clamps them to 0 and fails most PR2 targets.
  * MJX computes every body of the whole robot (not only the arm chain), in float64.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytorch_kinematics as pk  # noqa: E402
import torch  # noqa: E402
from _common import markdown_table, publish, time_call  # noqa: E402
from mujoco import mjx  # noqa: E402
from pytorch_kinematics.urdf_parser_py.xml_reflection import core as _pk_xml  # noqa: E402

import chompjax  # noqa: E402,F401 - enables float64 in JAX
from chompjax import robots as rb  # noqa: E402
from chompjax.kinematics import grasp_frame, load_robot, rotation_angle, solve_ik  # noqa: E402

_pk_xml.on_error = lambda m: None

ARM = "left"
POS_TOL = 1e-3
ROT_TOL = float(np.deg2rad(1.0))
IK_ITERS, IK_SEEDS = 80, 8  # chompjax solve_ik defaults
FK_TARGET, IK_TARGET = 3.0, 5.0


# --------------------------------------------------------------------------------------
# Set-up
# --------------------------------------------------------------------------------------
def sample_limits(robot):
    """Joint limits, and the finite range random configurations are drawn from."""
    lo, hi = robot.joint_limits(ARM)
    lo_s = np.where(np.isfinite(lo), lo, -np.pi)
    hi_s = np.where(np.isfinite(hi), hi, np.pi)
    return lo, hi, lo_s, hi_s


def pk_chain(robot, name, from_root=False):
    text = rb.read_urdf(robot.urdf_path).encode()
    tip = robot.link_names(ARM)[-1]
    root = robot.mj_model().body(1).name if from_root else rb.BUILTIN_ROBOTS[name].arms[ARM][0]
    return pk.build_serial_chain_from_urdf(text, tip, root)


def pk_full_q(chain, robot, q):
    """Joint vector of a pk chain from the arm's q (other joints: fixed values or 0)."""
    names = chain.get_joint_parameter_names()
    arm = list(robot.joint_names(ARM))
    full = np.zeros((q.shape[0], len(names)))
    for j, jn in enumerate(names):
        full[:, j] = q[:, arm.index(jn)] if jn in arm else robot.fixed_joints.get(jn, 0.0)
    return full


def base_pose(robot):
    ch = robot.chain(ARM)
    return np.asarray(ch.base_rot), np.asarray(ch.base_pos)


def fmt_ms(s):
    return f"{s * 1e3:.3g}"


def fmt_us(s):
    return f"{s * 1e6:.3g}"


def fmt_x(x):
    return f"{x:.2f}x"


# --------------------------------------------------------------------------------------
# FK
# --------------------------------------------------------------------------------------
def bench_fk(name, robot, n, rng, log):
    chain = robot.chain(ARM)
    lo, hi, lo_s, hi_s = sample_limits(robot)
    q = rng.uniform(lo_s, hi_s, (n, len(lo)))
    rows, compile_rows = [], []
    f = jax.jit(lambda q: grasp_frame(chain, q))
    res = {}
    for dt in (jnp.float64, jnp.float32):
        qj = jnp.asarray(q, dt)
        t = time_call(lambda: jax.block_until_ready(f(qj)), measure_first=True, warmup=3)
        p, r = f(qj)
        if dt == jnp.float64:
            ref_p, ref_r = np.asarray(p), np.asarray(r)
        err = max(np.abs(np.asarray(p, np.float64) - ref_p).max(),
                  np.abs(np.asarray(r, np.float64) - ref_r).max())
        key = f"chompjax {jnp.dtype(dt).name}"
        res[key] = t
        rows.append([key, t, f"jax.jit, max err vs f64 {err:.1e}"])
        compile_rows.append([name, f"FK jit compile, {jnp.dtype(dt).name}, N={n}",
                             f"{t.compile:.2f} s", f"first call {t.first:.2f} s"])
        log(f"  {key}: {fmt_ms(t.median)} ms (compile {t.compile:.2f} s)")

    # pytorch-kinematics: pick the faster torch thread count on this machine
    rot0, pos0 = base_pose(robot)
    chains = {"arm": pk_chain(robot, name)}
    if name == "pr2":
        chains["root"] = pk_chain(robot, name, from_root=True)
    threads_all = torch.get_num_threads()
    pk_times = {}
    for threads in sorted({1, threads_all}):
        torch.set_num_threads(threads)
        for which, c0 in chains.items():
            if threads != 1 and which != "arm":
                continue  # only the arm chain at the other thread count (it is slow here)
            for tdt in (torch.float32, torch.float64):
                c = c0.to(dtype=tdt)
                qt = torch.tensor(pk_full_q(c, robot, q), dtype=tdt)
                with torch.no_grad():
                    t = time_call(lambda: c.forward_kinematics(qt).get_matrix(), warmup=2,
                                  min_time=0.3, max_repeats=50, max_time=3.0)
                    m = c.forward_kinematics(qt).get_matrix().numpy().astype(np.float64)
                if which == "arm":  # base frame -> world
                    p = m[:, :3, 3] @ rot0.T + pos0
                    r = np.einsum("ij,njk->nik", rot0, m[:, :3, :3])
                else:
                    p, r = m[:, :3, 3], m[:, :3, :3]
                err = max(np.abs(p - ref_p).max(), np.abs(r - ref_r).max())
                pk_times[(threads, which, str(tdt))] = (t, err)
                log(f"  pk {which} {tdt} threads={threads}: {fmt_ms(t.median)} ms, err {err:.1e}")
    best_threads = min((1, threads_all), key=lambda th: min(
        v[0].median for k, v in pk_times.items() if k[0] == th))
    torch.set_num_threads(best_threads)
    for (threads, which, tdt), (t, err) in pk_times.items():
        dn = tdt.replace("torch.", "")
        desc = "arm chain (7 joints)" if which == "arm" else "root chain, torso fixed"
        key = f"pytorch-kinematics {dn}" + ("" if which == "arm" else " (root chain)")
        note = f"{desc}, torch threads={threads}, max err vs chompjax {err:.1e}"
        if threads == best_threads:
            res[key] = t
            rows.append([key, t, note])
        else:
            rows.append([key + f" [threads={threads}]", t, note + " (not used for ratios)"])

    # MJX: the whole robot, vmapped over configurations
    model = robot.mj_model()
    model.geom_contype[:] = 0  # put_model fails on Baxter's collision pairs otherwise;
    model.geom_conaffinity[:] = 0  # kinematics does not use them
    mm = mjx.put_model(model)
    d0 = mjx.make_data(mm)
    adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in robot.joint_names(ARM)])
    qpos0 = np.array(model.qpos0, dtype=np.float64)
    for jn, v in robot.fixed_joints.items():
        qpos0[model.jnt_qposadr[model.joint(jn).id]] = v
    tip = model.body(robot.link_names(ARM)[-1]).id

    def mjx_fk(qa):
        d = d0.replace(qpos=jnp.asarray(qpos0).at[adr].set(qa))
        d = mjx.kinematics(mm, d)
        return d.xpos[tip], d.xmat[tip]

    g = jax.jit(jax.vmap(mjx_fk))
    qj = jnp.asarray(q)
    t = time_call(lambda: jax.block_until_ready(g(qj)), measure_first=True, warmup=2,
                  min_time=0.5, max_repeats=30)
    p, r = g(qj)
    err = max(np.abs(np.asarray(p) - ref_p).max(),
              np.abs(np.asarray(r).reshape(-1, 3, 3) - ref_r).max())
    res["MJX float64"] = t
    rows.append(["MJX float64", t, f"jit(vmap(mjx.kinematics)), all {model.nbody} bodies, "
                                   f"max err vs chompjax {err:.1e}"])
    compile_rows.append([name, f"MJX kinematics jit compile, N={n}", f"{t.compile:.2f} s", ""])
    log(f"  MJX: {fmt_ms(t.median)} ms (compile {t.compile:.2f} s)")

    best_cj = min(res["chompjax float64"].median, res["chompjax float32"].median)
    table = []
    for key, t, note in rows:
        ratio = t.median / best_cj
        table.append([name, f"FK N={n}", key, fmt_ms(t.median), fmt_us(t.median / n),
                      "-" if key.startswith("chompjax") else fmt_x(ratio), "-", note])
    peers = {k: v for k, v in res.items() if not k.startswith("chompjax")}
    pk_best = min(v.median for k, v in peers.items() if k.startswith("pytorch"))
    targets = [
        [name, f"FK >= {FK_TARGET:g}x faster than pytorch-kinematics (its fastest setting)",
         fmt_x(pk_best / best_cj), "met" if pk_best / best_cj >= FK_TARGET else "NOT met"],
        [name, f"FK >= {FK_TARGET:g}x faster than MJX",
         fmt_x(res["MJX float64"].median / best_cj),
         "met" if res["MJX float64"].median / best_cj >= FK_TARGET else "NOT met"],
    ]
    return table, compile_rows, targets


# --------------------------------------------------------------------------------------
# IK
# --------------------------------------------------------------------------------------
def check_solutions(robot, qs, p_t, r_t):
    """Success (N,) of candidate solutions qs (N, R, n): any candidate within 1 mm,
    1 deg and the joint limits (checked with chompjax float64 FK)."""
    chain = robot.chain(ARM)
    lo, hi = robot.joint_limits(ARM)
    qs = jnp.asarray(np.asarray(qs, np.float64))
    p, r = grasp_frame(chain, qs)
    pe = np.linalg.norm(np.asarray(p) - np.asarray(p_t)[:, None], axis=-1)
    re = np.asarray(rotation_angle(jnp.asarray(r_t)[:, None], r))
    qn = np.asarray(qs)
    inlim = np.all((qn >= lo - 1e-6) & (qn <= hi + 1e-6), axis=-1)  # f32 pi > np.pi
    return ((pe <= POS_TOL) & (re <= ROT_TOL) & inlim).any(axis=1)


def pk_ik_solver(c, starts, lo_s, hi_s, dt, *, clamp, iters):
    ik = pk.PseudoInverseIK(
        c, max_iterations=iters, retry_configs=torch.tensor(starts[0], dtype=dt),
        joint_limits=torch.tensor(np.stack([lo_s, hi_s], 1), dtype=dt),
        early_stopping_any_converged=True, lr=1.0, pos_tolerance=POS_TOL,
        rot_tolerance=ROT_TOL, clamp_to_limits=clamp,
    )
    # per-target starts (N, R, n): the constructor only takes (R, n), solve() takes both
    ik.initial_config = torch.tensor(starts, dtype=dt)
    return ik


def bench_ik(name, robot, sizes, rng, log, diag, repeats):
    chain = robot.chain(ARM)
    lo, hi, lo_s, hi_s = sample_limits(robot)
    rot0, pos0 = base_pose(robot)
    c64 = pk_chain(robot, name)
    table, compile_rows, targets = [], [], []
    key = jax.random.PRNGKey(0)
    pk_configs = [
        # (label, dtype, clamp_to_limits, max_iterations)
        ("pk f32, limits enforced after solve (pk default)", torch.float32, False, 50),
        ("pk f64, clamp_to_limits every step", torch.float64, True, 50),
    ]
    for n in sizes:
        q_true = rng.uniform(lo_s, hi_s, (n, len(lo)))
        p_t, r_t = grasp_frame(chain, jnp.asarray(q_true))
        seed = np.clip(q_true + rng.normal(0.0, 0.3, q_true.shape), lo, hi)
        # the same starts solve_ik uses: the seed, then n_seeds-1 uniform in-limit ones
        u = jax.random.uniform(key, (n, IK_SEEDS - 1, len(lo)), dtype=jnp.float64)
        starts = np.concatenate([seed[:, None], np.asarray(lo_s + u * (hi_s - lo_s))], axis=1)
        seed_j = jnp.asarray(seed)
        rows = []

        reps = repeats if n < 1000 else max(1, repeats - 1)
        cj_runs = [(IK_ITERS, jnp.float64, "chompjax solve_ik f64 (iters=80, 8 seeds)"),
                   (IK_ITERS, jnp.float32, "chompjax solve_ik f32 (iters=80, 8 seeds)")]
        if diag and n == max(sizes):
            cj_runs.append((20, jnp.float64,
                            "chompjax solve_ik f64 (iters=20, 8 seeds) [diagnostic]"))
        cj = {}
        for iters, cdt, label in cj_runs:
            out = {}
            args = [jnp.asarray(a, cdt) for a in (p_t, r_t, seed_j)]

            def run(iters=iters, out=out, args=args):
                out["sol"] = jax.block_until_ready(solve_ik(
                    chain, *args, key, full_pose=True, iters=iters, n_seeds=IK_SEEDS))

            t = time_call(run, measure_first=True, warmup=1, repeats=reps)
            sol = out["sol"]
            ok_own = float(np.mean(np.asarray(sol.success)))
            ok = float(np.mean(check_solutions(robot, np.asarray(sol.q)[:, None], p_t, r_t)))
            if "diagnostic" not in label:
                cj[label] = (t, ok)
            rows.append([label, t, ok, f"own success flag {ok_own:.1%}, ran "
                                       f"{int(sol.iterations)} iterations, median of {reps}"])
            compile_rows.append([name, f"solve_ik jit compile, {label[18:21]}, "
                                       f"iters={iters}, N={n}", f"{t.compile:.2f} s",
                                 f"first call {t.first:.2f} s"])
            log(f"  {label} N={n}: {t.median:.3f} s, success {ok:.1%}, "
                f"{int(sol.iterations)} it, compile {t.compile:.1f} s")
        # the faster chompjax dtype (as for FK); its success is the one matched below
        cj_label = min(cj, key=lambda k: cj[k][0].median)
        cj_best = cj[cj_label]

        pb = (np.asarray(p_t) - pos0) @ rot0  # targets in the arm base frame
        rb_ = np.einsum("ji,njk->nik", rot0, np.asarray(r_t))
        for label, dt, clamp, iters in pk_configs:
            c = c64.to(dtype=dt)
            c.low = torch.tensor(lo_s, dtype=dt)  # continuous joints: [0, 0] -> [-pi, pi]
            c.high = torch.tensor(hi_s, dtype=dt)
            tgt = pk.Transform3d(pos=torch.tensor(pb, dtype=dt), rot=torch.tensor(rb_, dtype=dt),
                                 dtype=dt)
            out = {}

            def run(c=c, tgt=tgt, dt=dt, clamp=clamp, iters=iters, out=out):
                ik = pk_ik_solver(c, starts, lo_s, hi_s, dt, clamp=clamp, iters=iters)
                out["sol"] = ik.solve(tgt)

            t = time_call(run, warmup=1 if n == min(sizes) else 0, repeats=reps)
            sol = out["sol"]
            ok = float(np.mean(check_solutions(robot, sol.solutions.numpy(), p_t, r_t)))
            own = float(sol.converged_any.float().mean())
            note = (f"max_iterations={iters}, 8 starts, early_stopping_any_converged, "
                    f"ran {sol.iterations} iterations, own success flag {own:.1%}, "
                    f"torch threads={torch.get_num_threads()}, median of {reps}")
            rows.append([label, t, ok, note])
            log(f"  {label} N={n}: {t.median:.3f} s, success {ok:.1%} ({sol.iterations} it)")

        t_cj = cj_best[0].median
        for label, t, ok, note in rows:
            is_cj = label.startswith("chompjax")
            table.append([name, f"IK N={n}", label, fmt_ms(t.median), fmt_us(t.median / n),
                          "-" if is_cj else fmt_x(t.median / t_cj), f"{ok:.1%}", note])
        pk_rows = [(t, ok, label) for label, t, ok, note in rows if label.startswith("pk")]
        fastest = min(pk_rows, key=lambda x: x[0].median)
        matched = [x for x in pk_rows if x[1] >= cj_best[1] - 0.005]
        r_fast = fastest[0].median / t_cj
        targets.append([name, f"IK N={n} >= {IK_TARGET:g}x faster than pk (fastest pk: "
                              f"{fastest[2]}, {fastest[1]:.1%}; chompjax {cj_label[18:21]}, "
                              f"{cj_best[1]:.1%})",
                        fmt_x(r_fast), "met" if r_fast >= IK_TARGET else "NOT met"])
        if matched:
            mt = min(matched, key=lambda x: x[0].median)
            r_m = mt[0].median / t_cj
            targets.append([name, f"IK N={n} >= {IK_TARGET:g}x faster than pk at matched "
                                  f"success (pk: {mt[2]}, {mt[1]:.1%})",
                            fmt_x(r_m), "met" if r_m >= IK_TARGET else "NOT met"])
    return table, compile_rows, targets


# --------------------------------------------------------------------------------------
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="pr2,baxter", help="comma-separated: pr2,baxter")
    ap.add_argument("--n-fk", type=int, default=1000)
    ap.add_argument("--n-ik", default="100,1000", help="comma-separated IK batch sizes")
    ap.add_argument("--ik-repeats", type=int, default=3,
                    help="timed IK calls per row (one fewer for N >= 1000)")
    ap.add_argument("--diag-robots", default="pr2",
                    help="robots with an extra chompjax iters=20 IK row at the largest N")
    ap.add_argument("--no-append", action="store_true", help="do not write RESULTS.md")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.n_ik.split(",") if s]
    t_start = time.perf_counter()
    load0 = "%.2f %.2f %.2f" % os.getloadavg()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    table, compile_rows, targets = [], [], []
    for name in [s.strip() for s in args.robots.split(",") if s.strip()]:
        robot = load_robot(name)
        rng = np.random.default_rng(0)
        log(f"{name} {ARM}: FK")
        t, c, g = bench_fk(name, robot, args.n_fk, rng, log)
        table += t
        compile_rows += c
        targets += g
        log(f"{name} {ARM}: IK")
        diag = name in args.diag_robots.split(",")
        t, c, g = bench_ik(name, robot, sizes, rng, log, diag, args.ik_repeats)
        table += t
        compile_rows += c
        targets += g
    total = time.perf_counter() - t_start

    publish("Kinematics: chompjax vs pytorch-kinematics vs MJX (CPU)", [
        "Median wall-clock time per call; 'per item' = per configuration (FK) or per "
        f"target (IK); 'chompjax speed-up' = peer time / chompjax time (FK: the faster "
        f"chompjax dtype; IK: solve_ik iters=80, the faster chompjax dtype). IK success = "
        f"target reached within "
        f"1 mm and 1 deg inside the joint limits, checked with chompjax f64 FK, from the "
        f"same 8 starts per target for both libraries. Arm: {ARM}.",
        markdown_table(
            ["Robot", "Test", "Implementation", "Time/call [ms]", "Per item [us]",
             "chompjax speed-up", "IK success", "Notes"],
            [[r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7]] for r in table]),
    ], target_headers=["Robot", "Target", "Measured", "Status"], targets=targets,
        after_targets=["**One-time costs**",
                       markdown_table(["Robot", "What", "Time", "Notes"], compile_rows)],
        total_s=total, load_at_start=load0,
        load_note=" (a shared machine: other processes were running)",
        append=not args.no_append, extra_info={"torch_threads_used": torch.get_num_threads()})


if __name__ == "__main__":
    main()
