"""The ring models side by side: F_energy's ring energy (eq. 7) and its gradient over a
step's waypoints for each ``ring_model`` ("paper": eq. 9; "held": the firm grasp;
"sliding": eq. 9 through the eyelets with the drape held by rim friction,
``ring_energy.drape_held``), jitted, float32 as the step solver runs it, with the ring
caught and its s_out over the top face (the last steps' state). Prints each one's time
and its ratio to "held" (pr2-paper-firm's model). Target: the sliding model no slower
than 1.1x "held" (what it adds to a CHOMP iteration).

    python benchmarks/bench_ring_model.py            # appends to RESULTS.md
    python benchmarks/bench_ring_model.py --n 300 --no-append
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import markdown_table, publish, time_call  # noqa: E402

import chompjax  # noqa: E402,F401
from chompjax import ring_energy as re  # noqa: E402

MODELS = ("held", "paper", "sliding")


def grasp_batch(n: int, seed: int = 0) -> jax.Array:
    """``n`` configurations (n, 4, 3) [m] of pr2-paper's last steps: both grippers 11 mm
    below the top, 2-4 cm ahead of the axis, 65 mm out, jittered by 1 cm."""
    base = np.array([[0.02, 0.065, -0.011], [0.04, 0.065, -0.011],
                     [0.02, -0.065, -0.011], [0.04, -0.065, -0.011]])
    rng = np.random.default_rng(seed)
    return jnp.asarray(base[None] + 0.01 * rng.standard_normal((n, 4, 3)), jnp.float32)


def energy_and_grad(model: str):
    """jit(value_and_grad) of the summed ring energy [J] of a batch for ``model``."""
    ring = re.RINGS["pr2-paper"]
    state = re.RingState(in_caught=jnp.asarray(True), out_front=jnp.asarray(False))

    def one(q):
        return re.ring_energy_from_grasp(q[0], q[1], q[2], q[3], ring, 0.05, 0.25, state,
                                         model)

    def u(g):
        return jnp.sum(jax.vmap(one)(g))
    return jax.jit(jax.value_and_grad(u))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="waypoints (default 300)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds (default 5)")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    t_all, load0 = time.perf_counter(), "%.2f %.2f %.2f" % os.getloadavg()
    g = grasp_batch(args.n)
    fns = {m: energy_and_grad(m) for m in MODELS}
    # the models interleaved in rounds (the machine's speed drifts over seconds): each
    # one's time is the least of its rounds' medians
    rounds = {m: [] for m in MODELS}
    for _ in range(args.rounds):
        for m, f in fns.items():
            rounds[m].append(time_call(lambda f=f: jax.block_until_ready(f(g)),
                                       min_time=0.3).median)
    times = {m: min(v) for m, v in rounds.items()}
    for m, t in times.items():
        print(f"{m}: {1e3 * t:.3f} ms (rounds: "
              + ", ".join(f"{1e3 * v:.3f}" for v in rounds[m]) + ")", flush=True)
    ref = times["held"]
    rows = [[m, f"{1e3 * t:.3f}", f"{1e3 * max(rounds[m]):.3f}", f"{t / ref:.2f}"]
            for m, t in times.items()]
    table = markdown_table(["ring_model", "ms (least round median)", "slowest round ms",
                            "over held"], rows)
    ratio = times["sliding"] / ref
    targets = [["sliding model's energy + gradient over held's", "<= 1.1x", f"{ratio:.2f}x",
                "yes" if ratio <= 1.1 else "NO"]]
    publish("Ring models side by side (bench_ring_model)",
            [f"n = {args.n} waypoints, float32, jit(value_and_grad), ring caught, "
             f"{args.rounds} interleaved rounds\n\n" + table],
            target_headers=["target", "goal", "measured", "met"], targets=targets,
            total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
