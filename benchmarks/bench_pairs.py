"""Self-collision sphere pairs: an index list against link-pair blocks (chompjax.pair_blocks).

A Panda arm (example-robot-data's URDF, chompjax's spheres) among the boxes of one
generated shelf problem, every sphere pair of links more than one joint apart
(:func:`chompjax.motion.default_self_pairs`); the value and gradient of U (eq. 4, the
obstacle term with the pairs, and smoothness) for a batch of starts, as plan_motion
evaluates it, with the pairs as ``MotionProblem.self_pairs`` (gather / scatter-min) and
as ``MotionProblem.self_blocks`` (dense blocks). Side by side in one run.

    python benchmarks/bench_pairs.py [--n 24] [--batch 4] [--dtype float32]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import markdown_table, publish, time_call  # noqa: E402
from bench_motion import make_problems, panda  # noqa: E402

from chompjax import functional as F  # noqa: E402
from chompjax import motion  # noqa: E402
from chompjax.pair_blocks import pair_blocks  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=24, help="interior waypoints (plan_motion's)")
    ap.add_argument("--batch", type=int, default=4, help="starts evaluated at once")
    ap.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    t_all = time.perf_counter()
    robot = panda()
    _, scene, qa, qb = make_problems(robot, 1, seed=0, n=args.n)[0]
    chain = robot.chain("arm")
    pairs = motion.default_self_pairs(chain, (qa, qb))
    params = motion.default_params(n=args.n)
    base = F.MotionProblem(chain, motion.pad_scene(scene), jnp.asarray(qa), jnp.asarray(qb))
    forms = {"index list (self_pairs)": dataclasses.replace(base, self_pairs=jnp.asarray(pairs)),
             "link-pair blocks (self_blocks)": dataclasses.replace(
                 base, self_blocks=pair_blocks(pairs, chain.sphere_link)),
             "no self pairs": base}
    dtype = jnp.dtype(args.dtype)
    line = F.straight_line(jnp.asarray(qa), jnp.asarray(qb), args.n)
    xi = (line[None] + 0.05 * jax.random.normal(jax.random.PRNGKey(0),
                                                (args.batch, *line.shape))).astype(dtype)
    vg = jax.jit(lambda p, x: jax.vmap(F._setup(p, params, ()).vg)(x))
    rows, values, times = [], {}, {}
    for name, prob in forms.items():
        p = F.cast_floats(prob, dtype)
        out = vg(p, xi)
        values[name] = np.asarray(out[0][0])
        t = time_call(lambda: jax.block_until_ready(vg(p, xi)), min_time=1.0)
        times[name] = t.median
    ref = times["index list (self_pairs)"]
    for name in forms:
        same = np.allclose(values[name], values["index list (self_pairs)"], rtol=1e-5)
        rows.append([name, f"{times[name] * 1e3:.2f}", f"{ref / times[name]:.2f}x",
                     "yes" if same else "no (no pairs)"])
    head = ["self pairs as", "U and grad U [ms]", "speed-up vs list", "same U"]
    table = markdown_table(head, rows)
    notes = (f"Panda (example-robot-data), {len(chain.sphere_radii)} spheres, {len(pairs)} "
             f"pairs in {len(forms['link-pair blocks (self_blocks)'].self_blocks.blocks)} "
             f"blocks; one generated shelf scene; {args.batch} starts of n = {args.n} "
             f"waypoints vmapped, {args.dtype}.")
    blocks_x = ref / times["link-pair blocks (self_blocks)"]
    targets = [["blocks faster than the index list", "> 1x", f"{blocks_x:.2f}x",
                "yes" if blocks_x > 1 else "no"]]
    publish("Self-collision pairs (bench_pairs.py)", [table, notes],
            target_headers=["target", "goal", "measured", "met"], targets=targets,
            total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
