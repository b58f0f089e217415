"""Benchmark one CHOMP iteration: chompjax (jitted) vs the NumPy oracle vs PyTorch.

One iteration = objective value + gradient + covariant update (A^-1, 1/eta, clip) +
joint-limit projection, on the canonical PR2 left-arm step (``tests/conftest.py``
``make_pr2_step``), all cost terms (w_c F_obs + w_s F_smooth + w_e F_energy, eq. 17).

* chompjax: :func:`iteration` below, the loop body of ``solve_step`` under ``jax.jit``
  (``jax.value_and_grad`` of :func:`chompjax.functional.objective`, ``chomp_optimizer``,
  ``project_joint_limits``), warmed up. A variant without the energy term (the term is
  removed from the graph, not weighted by 0) gives the fair ratio to the torch peer.
* NumPy oracle: the loop body of :func:`chompjax.reference.chomp_numpy` (hand-derived
  functional gradients; the ring potential U is evaluated by chompjax's jitted JAX
  function and its gradient by central differences, 14 extra U evaluations per waypoint).
* PyTorch peer (``benchmarks/peers/torch_chomp.py``): pytorch-kinematics FK + autograd,
  peer WITHOUT the energy term.

Also: XLA's FLOP count of the compiled iteration against a measured dense matmul rate
(float64 and float32, 1024x1024 ``jnp.dot``), and the iteration time at several n.

Usage::

    python benchmarks/bench_functional.py                  # appends to RESULTS.md
    python benchmarks/bench_functional.py --no-append --ns 100,300
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
# tests/conftest.py (imported below for the canonical step) sets the test suite's XLA flags
# (optimisation level 0, classic emitters) unless XLA_FLAGS is set: the benchmark times
# the production build, XLA's defaults (or the caller's own flags)
os.environ.setdefault("XLA_FLAGS", "")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import torch  # noqa: E402
from _common import markdown_table, publish, time_call  # noqa: E402
from conftest import make_pr2_step  # noqa: E402
from peers.torch_chomp import TorchChomp  # noqa: E402

import chompjax  # noqa: E402,F401 - enables float64
from chompjax import functional as fn  # noqa: E402
from chompjax import reference as ref  # noqa: E402
from chompjax import ring_step as rs  # noqa: E402
from chompjax.kinematics import link_transforms, load_robot  # noqa: E402

TARGET_NUMPY, TARGET_TORCH, TARGET_FRAC = 30.0, 5.0, 0.05


# --------------------------------------------------------------------------------------
# chompjax: one iteration (the body of solve_step's while loop)
# --------------------------------------------------------------------------------------
def _objective_no_energy(problem, params, xi):
    c = fn.objective(rs.motion_problem(problem), params, xi)
    return c.objective, c.min_clearance


def _objective_full(problem, params, xi):
    c = rs.objective(problem, params, xi)
    return c.objective, c.min_clearance


def _make_iteration(value_fn):
    def iteration(problem, params, xi):
        n = xi.shape[0]
        bands = fn.metric_bands(n, params.smoothness, xi.dtype)
        opt = fn.chomp_optimizer(params, bands)
        grad_scale = params.dt if params.smoothness == "velocity" else params.dt ** 3
        (u, clear), g = jax.value_and_grad(
            lambda x: value_fn(problem, params, x), has_aux=True)(xi)
        upd, _ = opt.update(g * grad_scale, opt.init(xi), xi)
        xi_new = fn.project_joint_limits(xi + upd, problem.chain.lower, problem.chain.upper,
                                         bands)
        return xi_new, u, clear
    return iteration


iteration = jax.jit(_make_iteration(_objective_full))
iteration_no_energy = jax.jit(_make_iteration(_objective_no_energy))


# --------------------------------------------------------------------------------------
# NumPy oracle: the body of reference.chomp_numpy's loop
# --------------------------------------------------------------------------------------
def make_numpy_iteration(problem, params, n, with_energy=True):
    f = lambda x: float(np.asarray(x))
    dt, eta, max_step = f(params.dt), f(params.eta), f(params.max_step)
    w_c, w_s, w_e = f(params.w_c), f(params.w_s), f(params.w_e)
    q0, q1 = np.asarray(problem.q_start), np.asarray(problem.q_goal)
    a_inv = np.linalg.inv(ref.metric_dense(n, params.smoothness))
    lower, upper = np.asarray(problem.chain.lower), np.asarray(problem.chain.upper)

    def step(xi):
        u = (w_c * ref.obstacle_cost(problem, params, xi)
             + w_s * ref.smoothness_cost(xi, q0, q1, dt, params.smoothness))
        if with_energy:
            u += w_e * ref.energy_cost(problem, params, xi)
        clear = ref.min_clearance(problem, xi)
        g = w_c * ref.obstacle_functional_gradient(problem, params, xi)
        g = g + w_s * ref.smoothness_functional_gradient(xi, q0, q1, dt, params.smoothness)
        if with_energy and w_e != 0.0:
            g = g + w_e * ref.energy_functional_gradient(problem, params, xi)
        g = g * dt * dt
        upd = -(a_inv @ g) / eta
        upd = upd * min(1.0, max_step / max(np.max(np.abs(upd)), 1e-30))
        return ref.project_joint_limits(xi + upd, lower, upper, a_inv), u, clear

    return step


# --------------------------------------------------------------------------------------
def flops_of(jitted, *args):
    ca = jitted.lower(*args).compile().cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0]
    return float(ca.get("flops", float("nan"))) if ca else float("nan")


def matmul_rate(dtype, size=1024):
    a = jax.random.normal(jax.random.PRNGKey(0), (size, size), dtype)
    b = jax.random.normal(jax.random.PRNGKey(1), (size, size), dtype)
    mm = jax.jit(jnp.dot)
    t = time_call(lambda: jax.block_until_ready(mm(a, b)), warmup=2, min_time=1.0,
                  max_repeats=50)
    return 2.0 * size ** 3 / t.median, t


def breakdown(problem, params, xi):
    """Median times of the pieces of the chompjax iteration, each jitted alone."""
    n = xi.shape[0]
    bands = fn.metric_bands(n, params.smoothness, xi.dtype)
    fk = jax.jit(lambda x: link_transforms(
        problem.chain, fn.full_trajectory(x, problem.q_start, problem.q_goal)))
    val = jax.jit(lambda x: _objective_full(problem, params, x))
    vg = jax.jit(jax.value_and_grad(lambda x: _objective_full(problem, params, x),
                                    has_aux=True))
    vg0 = jax.jit(jax.value_and_grad(lambda x: _objective_no_energy(problem, params, x),
                                     has_aux=True))

    def _upd(x, g):
        opt = fn.chomp_optimizer(params, bands)
        upd, _ = opt.update(g * params.dt, opt.init(x), x)
        return fn.project_joint_limits(x + upd, problem.chain.lower, problem.chain.upper,
                                       bands)

    upd = jax.jit(_upd)
    g = vg(xi)[1]
    out = []
    for key, f in (("FK of all links (forward)", lambda: fk(xi)),
                   ("objective value (forward, all terms)", lambda: val(xi)),
                   ("value + grad, all terms", lambda: vg(xi)),
                   ("value + grad, no energy", lambda: vg0(xi)),
                   ("update (A^-1 solve, scale, clip) + projection", lambda: upd(xi, g))):
        out.append((key, time_call(lambda f=f: jax.block_until_ready(f()), warmup=2,
                                   min_time=0.7, max_repeats=100)))
    return out


def arm_arm_problems(robot, problem):
    """The canonical step with the right arm (at the step's right grasp) as fixed bodies:
    as the planner's distance grid (``task.Planner._other_arm_spheres``), and as all its
    spheres for exact sphere-sphere pairs."""
    from conftest import CYL_TOP, DOWN

    from chompjax import distance_grid as dg
    from chompjax import task
    from chompjax.kinematics import sphere_centres

    qr = np.asarray(robot.ik("right", np.array([0.58, -0.09, CYL_TOP - 0.03]), DOWN,
                             n_seeds=32).q)
    chain_o = robot.chain("right")
    lo, hi, flo, fhi, co = task._near_boxes(problem.chain, chain_o, problem.q_start,
                                           problem.q_goal, jnp.asarray(qr), 0.17)
    blo, bhi = dg.covering_box(lo, hi, flo, fhi, 0.07, task.ARM_ARM_REACH)
    grid = dg.sphere_union_grid(co, chain_o.sphere_radii, blo, bhi)
    exact = dataclasses.replace(problem, other_centres=sphere_centres(chain_o, jnp.asarray(qr)),
                                other_radii=chain_o.sphere_radii)
    return dataclasses.replace(problem, other_grid=grid), exact


def fmt_ms(s):
    return f"{s * 1e3:.3g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=300, help="waypoints of the comparison")
    ap.add_argument("--ns", default="100,300,1000,3000", help="n for the scaling table")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    load0 = "%.2f %.2f %.2f" % os.getloadavg()

    def log(msg):
        print(f"[{time.perf_counter() - t_start:6.1f} s] {msg}", flush=True)

    robot = load_robot("pr2")
    problem = make_pr2_step(robot)
    n = args.n
    params = fn.ChompParams(n=n)
    xi = fn.straight_line(problem.q_start, problem.q_goal, n)
    xi_np = np.asarray(xi)
    log(f"PR2 left arm, n={n}, w_c={params.w_c} w_s={params.w_s} w_e={params.w_e}, "
        f"cost {params.cost_form}")

    checks = []
    res = {}
    # chompjax
    for key, f in (("chompjax (all terms)", iteration),
                   ("chompjax, no energy term", iteration_no_energy)):
        t = time_call(lambda f=f: jax.block_until_ready(f(problem, params, xi)), warmup=3,
                      measure_first=True, min_time=1.0, max_repeats=200)
        res[key] = t
        log(f"  {key}: {fmt_ms(t.median)} ms (compile+first {t.first:.2f} s)")
    # the arm-arm term: the right arm's spheres as the planner's distance grid, and (for
    # the ratio) as exact sphere-sphere pairs with all of them
    grid_p, exact_p = arm_arm_problems(robot, problem)
    arm = {}
    for key, pr in (("chompjax (all terms + arm-arm grid)", grid_p),
                    ("chompjax (all terms + arm-arm exact pairs, all spheres)", exact_p)):
        arm[key] = time_call(lambda pr=pr: jax.block_until_ready(iteration(pr, params, xi)),
                             warmup=2, measure_first=True, min_time=1.0, max_repeats=100)
        log(f"  {key}: {fmt_ms(arm[key].median)} ms")
    # the planner's step solve is float32 (ChompParams.dtype): the same problem cast
    g32, p32, x32 = (fn.cast_floats(a, jnp.float32) for a in (grid_p, params, xi))
    key32 = "chompjax float32 (all terms + arm-arm grid)"
    # the target's figure: three seconds of repeats (the shared machine's load moves a
    # one-second median by up to 1.5x)
    arm[key32] = time_call(lambda: jax.block_until_ready(iteration(g32, p32, x32)), warmup=3,
                           measure_first=True, min_time=3.0, max_repeats=1000)
    log(f"  {key32}: {fmt_ms(arm[key32].median)} ms")
    xj, uj, cj = iteration(problem, params, xi)
    xj0, uj0, _ = iteration_no_energy(problem, params, xi)

    # NumPy oracle
    for key, we in (("NumPy oracle (all terms)", True), ("NumPy oracle, no energy term", False)):
        step = make_numpy_iteration(problem, params, n, with_energy=we)
        t = time_call(lambda step=step: step(xi_np), warmup=1, min_time=2.0, max_repeats=20,
                      max_time=20.0)
        res[key] = t
        xn, un, _ = step(xi_np)
        ref_x = xj if we else xj0
        ref_u = uj if we else uj0
        checks.append([key, f"|dU|/U = {abs(un - float(ref_u)) / abs(float(ref_u)):.1e}",
                       f"max |dxi| after step = {np.abs(xn - np.asarray(ref_x)).max():.1e} rad"])
        log(f"  {key}: {fmt_ms(t.median)} ms")

    # torch peer
    threads_all = torch.get_num_threads()
    peer = TorchChomp(robot, "pr2", "left", problem, params, n)
    xt = torch.tensor(xi_np)
    peer_t = {}
    for threads in sorted({1, threads_all}):
        torch.set_num_threads(threads)
        peer_t[threads] = time_call(lambda: peer.iteration(xt), warmup=2, min_time=2.0,
                                    max_repeats=50, max_time=15.0)
        log(f"  torch peer threads={threads}: {fmt_ms(peer_t[threads].median)} ms")
    best_th = min(peer_t, key=lambda k: peer_t[k].median)
    torch.set_num_threads(best_th)
    res["PyTorch + pk autograd, no energy term"] = peer_t[best_th]
    xt1, ut, _ = peer.iteration(xt)
    checks.append(["PyTorch peer vs chompjax no-energy",
                   f"|dU|/U = {abs(float(ut) - float(uj0)) / abs(float(uj0)):.1e}",
                   f"max |dxi| after step = {np.abs(xt1.numpy() - np.asarray(xj0)).max():.1e} rad"])

    # where the chompjax time goes (each part jitted on its own)
    parts = breakdown(problem, params, xi)
    for k, t in parts:
        log(f"  part {k}: {fmt_ms(t.median)} ms")

    # FLOPs and matmul rate
    fl = flops_of(iteration, problem, params, xi)
    fl0 = flops_of(iteration_no_energy, problem, params, xi)
    r64, t64 = matmul_rate(jnp.float64)
    r32, t32 = matmul_rate(jnp.float32)
    log(f"  flops {fl:.3g} (no energy {fl0:.3g}); matmul f64 {r64 / 1e9:.2f} GFLOP/s, "
        f"f32 {r32 / 1e9:.2f} GFLOP/s")

    # scaling in n
    scale_rows = []
    base = None
    for nn in [int(s) for s in args.ns.split(",") if s]:
        p_n = dataclasses.replace(params, n=nn)
        xi_n = fn.straight_line(problem.q_start, problem.q_goal, nn)
        t = time_call(lambda p_n=p_n, xi_n=xi_n: jax.block_until_ready(
            iteration(problem, p_n, xi_n)), warmup=2, measure_first=True, min_time=1.0,
            max_repeats=100)
        fln = flops_of(iteration, problem, p_n, xi_n)
        if base is None:
            base = (nn, t.median)
        lin = (t.median / base[1]) / (nn / base[0])
        scale_rows.append([nn, fmt_ms(t.median), f"{t.median / nn * 1e6:.3g}",
                           f"{lin:.2f}", f"{fln:.3g}", f"{fln / t.median / r64:.1%}",
                           f"{t.first:.1f}"])
        log(f"  n={nn}: {fmt_ms(t.median)} ms (first call {t.first:.1f} s)")

    # tables
    t_cj, t_cj0 = res["chompjax (all terms)"].median, res["chompjax, no energy term"].median
    table = []
    for key, t in res.items():
        cmp = t_cj0 if "no energy" in key else t_cj
        sp = "-" if key.startswith("chompjax") else f"{t.median / cmp:.1f}x"
        note = {"chompjax (all terms)": "jax.jit, float64",
                "chompjax, no energy term": "jax.jit, float64; energy removed from the graph",
                "NumPy oracle (all terms)": "U via jitted JAX + central-difference grad U",
                "NumPy oracle, no energy term": "pure NumPy",
                "PyTorch + pk autograd, no energy term":
                    f"float64, torch threads={best_th} (of {sorted(peer_t)}: "
                    + ", ".join(f"{k}: {fmt_ms(v.median)} ms" for k, v in peer_t.items())
                    + ")"}[key]
        table.append([key, fmt_ms(t.median), fmt_ms(t.min), t.repeats, sp, note])
    r_np = res["NumPy oracle (all terms)"].median / t_cj
    r_np0 = res["NumPy oracle, no energy term"].median / t_cj0
    r_pt = res["PyTorch + pk autograd, no energy term"].median / t_cj0
    frac64, frac32 = fl / t_cj / r64, fl / t_cj / r32
    t_lin = [float(r[3]) for r in scale_rows]
    linear = all(v <= 1.5 for v in t_lin)
    t_grid64 = arm["chompjax (all terms + arm-arm grid)"].median
    t_grid = min(t_grid64, arm[key32].median)
    t_exact = arm["chompjax (all terms + arm-arm exact pairs, all spheres)"].median
    targets = [
        ["one iteration, all terms including arm-arm (grid; the faster of float64 and "
         "float32, the planner's type) <= 4 ms", f"{fmt_ms(t_grid)} ms",
         "met" if t_grid <= 4e-3 else "NOT met"],
        ["arm-arm grid vs exact pairs with all spheres (float64)",
         f"{t_exact / t_grid64:.1f}x faster",
         "-"],
        [f">= {TARGET_NUMPY:g}x the NumPy oracle (all terms)", f"{r_np:.1f}x",
         "met" if r_np >= TARGET_NUMPY else "NOT met"],
        [f">= {TARGET_NUMPY:g}x the NumPy oracle (no energy, both)", f"{r_np0:.1f}x",
         "met" if r_np0 >= TARGET_NUMPY else "NOT met"],
        [f">= {TARGET_TORCH:g}x the PyTorch peer (peer without energy term; vs chompjax "
         "without energy)", f"{r_pt:.1f}x", "met" if r_pt >= TARGET_TORCH else "NOT met"],
        [f">= {TARGET_FRAC:.0%} of the dense float64 matmul rate", f"{frac64:.2%}",
         "met" if frac64 >= TARGET_FRAC else "NOT met"],
        [f">= {TARGET_FRAC:.0%} of the dense float32 matmul rate", f"{frac32:.2%}",
         "met" if frac32 >= TARGET_FRAC else "NOT met"],
        ["linear in n (time/n within 1.5x of the smallest n)",
         ", ".join(f"{r[0]}: {r[3]}" for r in scale_rows), "met" if linear else "NOT met"],
    ]
    total = time.perf_counter() - t_start
    publish("CHOMP iteration: chompjax vs NumPy oracle vs PyTorch (CPU)", [
        f"One CHOMP iteration (value + gradient + covariant update + joint-limit "
        f"projection), PR2 left arm, canonical test step, n = {n}, {params.cost_form} cost "
        f"(eq. 17), float64, w_c={params.w_c}, w_s={params.w_s}, w_e={params.w_e}. Median "
        "wall time per iteration; 'chompjax speed-up' = this time / the chompjax time with "
        "the same terms. **The machine was shared and loaded** (2 cores, other benchmarks "
        "and tests running): absolute times are noisy, ratios less so. The PyTorch peer "
        "is a peer WITHOUT the energy term; it is compared with chompjax without the "
        "energy term.",
        markdown_table(["Implementation", "Time/iter [ms]", "Min [ms]", "Repeats",
                        "chompjax speed-up", "Notes"], table),
        "**The arm-arm term** (the right arm fixed beside the step; same iteration)",
        markdown_table(["Implementation", "Time/iter [ms]", "Min [ms]", "Repeats"],
                       [[k, fmt_ms(t.median), fmt_ms(t.min), t.repeats]
                        for k, t in arm.items()]),
        "**Agreement after one iteration from the straight line**",
        markdown_table(["Against chompjax", "Objective", "Trajectory"], checks),
        "**Where the chompjax time goes** (each piece jitted separately, same n)",
        markdown_table(["Piece", "Time [ms]", "Min [ms]"],
                       [[k, fmt_ms(t.median), fmt_ms(t.min)] for k, t in parts]),
        "**FLOPs** (XLA `cost_analysis()['flops']` of the compiled iteration)",
        markdown_table(
            ["What", "Value"],
            [["iteration FLOPs, all terms", f"{fl:.4g}"],
             ["iteration FLOPs, no energy", f"{fl0:.4g}"],
             ["achieved rate, all terms", f"{fl / t_cj / 1e9:.3g} GFLOP/s"],
             ["dense matmul 1024^2 float64", f"{r64 / 1e9:.3g} GFLOP/s "
              f"({fmt_ms(t64.median)} ms)"],
             ["dense matmul 1024^2 float32", f"{r32 / 1e9:.3g} GFLOP/s "
              f"({fmt_ms(t32.median)} ms)"],
             ["fraction of f64 / f32 matmul rate", f"{frac64:.2%} / {frac32:.2%}"]]),
        "**Scaling in n** (chompjax, all terms; 'time/n ratio' = (t/n) / (t/n at the "
        "smallest n), 1.00 = linear)",
        markdown_table(["n", "Time/iter [ms]", "Per waypoint [us]", "time/n ratio", "FLOPs",
                        "of f64 matmul rate", "compile + first call [s]"], scale_rows),
    ], target_headers=["Target", "Measured", "Status"], targets=targets, total_s=total,
        load_at_start=load0, append=not args.no_append,
        extra_info={"torch_threads_used": torch.get_num_threads()})


if __name__ == "__main__":
    main()
