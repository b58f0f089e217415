"""Joint-goal motions of a 7-DOF arm (example-robot-data's panda) in randomized clutter.

The benchmark makes its own problems: scenes of primitives drawn from four families
(a shelf of four cubbies, a table with boxes on it, scattered boxes, cages of bars), each
with a start and a goal configuration that MuJoCo finds collision-free on the URDF's
collision meshes (scene and self contacts) and whose chompjax spheres clear the scene, and
whose straight joint line collides (MuJoCo, 10x resolution). Every problem is solved by
:func:`chompjax.plan_motion` with 1 start (plain CHOMP from the straight line) and with 16
starts; success means MuJoCo finds no scene or self contact on the returned trajectory at
10x its waypoint resolution (``chompjax.verify.mujoco_check``, independent of the
planner's spheres). Time per problem is the wall time of ``plan_motion`` once compiled
(compilation is timed separately on the first problem).

    python benchmarks/bench_motion.py [--problems 40] [--seed 0] [--n 40] [--max-iters 120]

With ``--mbm`` it runs MotionBenchMaker's problems as shipped instead (``_mbm.py``):

    python benchmarks/bench_motion.py --mbm [--per-family 20] [--families box,cage]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from _common import markdown_table, publish  # noqa: E402

import chompjax  # noqa: E402,F401
from chompjax import collision_sdf as sdf  # noqa: E402
from chompjax import motion  # noqa: E402
from chompjax.kinematics import load_robot, sphere_centres  # noqa: E402
from chompjax.robots import robots_root  # noqa: E402
from chompjax.verify import mujoco_check  # noqa: E402

ARM = "arm"
PANDA_ARMS = {ARM: ("panda_link0", "panda_hand_tcp")}
FLOOR_Z = -0.02  # [m] the robot stands on a 2 cm plate above the floor
T = 0.02  # [m] panel thickness


def panda():
    return load_robot(os.path.join(robots_root(), "panda_description", "urdf", "panda.urdf"),
                      arms=PANDA_ARMS)


# --------------------------------------------------------------------------------------
# Scene families: (boxes, cylinders, spheres, regions); a region is (centre, half size,
# hand rotation or None) of a box of free space where the hand may start or end
# --------------------------------------------------------------------------------------
def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _box(c, h, yaw=0.0, frame=(np.eye(3), np.zeros(3))):
    r, o = frame
    return dict(centre=r @ np.asarray(c, float) + o, half_extents=np.asarray(h, float),
                rotation=r @ _rot_z(yaw))


def shelf(rng):
    """A bookshelf of 2 x 2 cubbies facing the robot at a random azimuth."""
    frame = (_rot_z(rng.uniform(-0.6, 0.6)), np.zeros(3))
    x0, depth = rng.uniform(0.42, 0.55), 0.32
    w = rng.uniform(0.36, 0.45)  # half width
    zb, h = rng.uniform(0.05, 0.2), rng.uniform(0.28, 0.34)
    xc = x0 + depth / 2
    boxes = [_box([x0 + depth, 0, zb + h], [T / 2, w, h], frame=frame)]          # back
    boxes += [_box([xc, s * w, zb + h], [depth / 2, T / 2, h], frame=frame) for s in (-1, 1)]
    boxes += [_box([xc, 0, zb + k * h], [depth / 2, w, T / 2], frame=frame) for k in range(3)]
    boxes += [_box([xc, 0, zb + h], [depth / 2, T / 2, h], frame=frame)]          # divider
    regions = []
    # the hand points into the cubby, its fingers side by side (hand y along the width)
    fwd, side = frame[0][:, 0], frame[0][:, 1]
    hand = np.stack([np.cross(side, fwd), side, fwd], axis=1)
    for k in range(2):
        for s in (-1, 1):
            c = np.array([x0 + 0.1, s * w / 2, zb + k * h + h / 2])
            regions.append((frame[0] @ c, np.array([0.04, w / 2 - 0.12, h / 2 - 0.1]), hand))
    return boxes, [], [], regions


def table(rng):
    """A table with boxes on it, some tall: the hand moves over or around them, or from
    under the table top to above it."""
    xc, zt = rng.uniform(0.5, 0.6), rng.uniform(0.2, 0.32)
    hx, hy = 0.22, 0.5
    boxes = [_box([xc, 0, zt - T / 2], [hx, hy, T / 2])]
    boxes += [_box([xc + sx * (hx - 0.03), sy * (hy - 0.03), (zt - T) / 2 + FLOOR_Z / 2],
                   [0.02, 0.02, (zt - T - FLOOR_Z) / 2]) for sx in (-1, 1) for sy in (-1, 1)]
    regions = []
    ys = np.sort(rng.uniform(-0.35, 0.35, 3))
    for y in ys:
        hb = np.array([rng.uniform(0.04, 0.1), rng.uniform(0.03, 0.08), rng.uniform(0.1, 0.2)])
        boxes.append(_box([xc + rng.uniform(-0.1, 0.1), y, zt + hb[2]], hb,
                          yaw=rng.uniform(-0.5, 0.5)))
    for a, b in zip(np.r_[-0.45, ys], np.r_[ys, 0.45]):
        if b - a > 0.2:
            regions.append((np.array([xc - 0.05, (a + b) / 2, zt + 0.15]),
                            np.array([0.1, (b - a) / 2 - 0.09, 0.05]), None))
    regions.append((np.array([xc - 0.05, 0.0, zt - 0.12]), np.array([0.06, 0.25, 0.02]), None))
    return boxes, [], [], regions


def scattered(rng):
    """8 boxes and 2 balls at random in the arm's workspace."""
    boxes, spheres = [], []
    for _ in range(8):
        r, a, z = rng.uniform(0.35, 0.75), rng.uniform(-1.6, 1.6), rng.uniform(0.0, 0.75)
        boxes.append(_box([r * np.cos(a), r * np.sin(a), z], rng.uniform(0.03, 0.12, 3),
                          yaw=rng.uniform(-np.pi, np.pi)))
    for _ in range(2):
        r, a, z = rng.uniform(0.35, 0.7), rng.uniform(-1.6, 1.6), rng.uniform(0.1, 0.7)
        spheres.append(dict(centre=[r * np.cos(a), r * np.sin(a), z],
                            radius=rng.uniform(0.04, 0.1)))
    regions = [(np.array([0.55 * np.cos(a), 0.55 * np.sin(a), 0.4]),
                np.array([0.15, 0.15, 0.3]), None) for a in np.linspace(-1.4, 1.4, 5)]
    return boxes, [], spheres, regions


def cages(rng):
    """Two open-topped cages of 6 vertical bars on plates; the hand starts in one, ends
    in the other."""
    boxes, cyls, regions = [], [], []
    for a in (rng.uniform(-1.2, -0.4), rng.uniform(0.4, 1.2)):
        r, z0 = rng.uniform(0.45, 0.6), rng.uniform(0.05, 0.3)
        c = np.array([r * np.cos(a), r * np.sin(a), z0])
        rc, hb, nb = rng.uniform(0.15, 0.18), rng.uniform(0.15, 0.25), 6
        boxes.append(_box(c - [0, 0, T / 2], [rc + 0.03, rc + 0.03, T / 2], yaw=a))
        for k in range(nb):
            phi = a + np.pi + 2 * np.pi * (k + 0.5) / nb
            cyls.append(dict(centre=c + [rc * np.cos(phi), rc * np.sin(phi), hb / 2],
                             axis=[0, 0, 1], radius=0.012, height=hb))
        down = np.diag([1.0, -1.0, -1.0])  # the hand points down into the cage
        regions.append((c + [0, 0, 0.1], np.array([0.04, 0.04, 0.03]), _rot_z(a) @ down))
    return boxes, cyls, [], regions


FAMILIES = {"shelf": shelf, "table": table, "boxes": scattered, "cages": cages}


# --------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------
def _scene(boxes, cyls, spheres):
    floor = dict(point=[0.0, 0.0, FLOOR_Z], normal=[0.0, 0.0, 1.0])
    return sdf.make_scene(boxes=boxes, cylinders=cyls, spheres=spheres, halfspaces=[floor])


def _free_configs(robot, scene, regions, rng, per_region=24, margin=0.01):
    """Collision-free IK solutions (spheres clear by ``margin``, MuJoCo finds no contact)
    for random hand positions in each region: a list of (region index, q)."""
    chain = robot.chain(ARM)
    lo, hi = robot.joint_limits(ARM)
    out = []
    for k, (c, h, rot) in enumerate(regions):
        tp = c + rng.uniform(-1, 1, (per_region, 3)) * h
        seeds = rng.uniform(lo, hi, (per_region, len(lo)))
        sol = robot.ik(ARM, tp, rot, q_seed=seeds,
                       key=jax.random.PRNGKey(int(rng.integers(1 << 30))))
        q = np.asarray(sol.q)[np.asarray(sol.success)]
        if not len(q):
            continue
        d = np.asarray(sdf.sphere_distance(scene, sphere_centres(chain, jnp.asarray(q)),
                                           chain.sphere_radii)).min(-1)
        for qq in q[d > margin]:
            if mujoco_check(robot, ARM, scene, qq[None], factor=1).collision_free:
                out.append((k, qq))
    return out


def make_problems(robot, count: int, seed: int = 0, n: int = 40):
    """``count`` problems (family, scene, q_start, q_goal), families in turn."""
    rng = np.random.default_rng(seed)
    names = list(FAMILIES)
    problems, tries = [], 0
    while len(problems) < count:
        tries += 1
        if tries > 20 * count:
            raise RuntimeError(f"made only {len(problems)} of {count} problems")
        fam = names[len(problems) % len(names)]
        boxes, cyls, spheres, regions = FAMILIES[fam](rng)
        scene = _scene(boxes, cyls, spheres)
        free = _free_configs(robot, scene, regions, rng)
        # start: any free configuration; goal: the nearest free one (joint space) in
        # another region, as IK seeded from the start would give
        pairs = []
        for a in rng.permutation(len(free)):
            other = [b for b in range(len(free)) if free[b][0] != free[a][0]]
            if other:
                dist = [np.linalg.norm(free[b][1] - free[a][1]) for b in other]
                pairs.append((a, other[int(np.argmin(dist))]))
        for a, b in pairs[:30]:
            qa, qb = free[a][1], free[b][1]
            line = np.linspace(qa, qb, n + 2)
            if not mujoco_check(robot, ARM, scene, line, factor=10,
                                self_collision=False).collision_free:
                problems.append((fam, scene, qa, qb))
                break
    return problems


# --------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------
def run(robot, problems, seeds: int, params):
    rows = []
    for k, (fam, scene, qa, qb) in enumerate(problems):
        t0 = time.perf_counter()
        plan = motion.plan_motion(robot, ARM, scene, qa, qb, params=params, seeds=seeds,
                                  key=jax.random.PRNGKey(k))
        wall = time.perf_counter() - t0
        chk = mujoco_check(robot, ARM, scene, plan.trajectory, factor=10)
        rows.append(dict(family=fam, seeds=seeds, wall=wall, planner_free=plan.collision_free,
                         mujoco_free=chk.collision_free, scene_bad=chk.scene_samples,
                         self_bad=chk.self_samples, deepest=chk.deepest,
                         iterations=plan.iterations, seed=plan.seed,
                         velocity_ok=plan.velocity_ok))
        print(f"  {k:3d} {fam:6s} seeds={seeds:2d} {wall:6.2f} s  planner "
              f"{'free' if plan.collision_free else 'HIT '}  mujoco "
              f"{'free' if chk.collision_free else 'HIT '} (scene {chk.scene_samples}, self "
              f"{chk.self_samples}, deepest {1e3 * chk.deepest:.1f} mm) it={plan.iterations} "
              f"won={plan.seed}", flush=True)
    return rows


def summary(rows) -> list:
    ok = [r["mujoco_free"] for r in rows]
    walls = [r["wall"] for r in rows]
    return [rows[0]["seeds"], len(rows), f"{100 * np.mean(ok):.0f} %",
            f"{100 * np.mean([r['planner_free'] for r in rows]):.0f} %",
            f"{statistics.median(walls):.2f}", f"{np.percentile(walls, 90):.2f}",
            f"{max(walls):.2f}", f"{np.mean([r['velocity_ok'] for r in rows]) * 100:.0f} %"]


def _mbm_rows(rows: list) -> list:
    walls = [r["wall"] for r in rows]
    ff = sum(r["planner_free"] and not r["mujoco_free"] for r in rows)
    fc = sum(not r["planner_free"] and r["mujoco_free"] for r in rows)
    clear = [r for r in rows if r.get("ends_clear", True)]
    of_clear = (f"{100 * np.mean([r['solved'] for r in clear]):.0f} %" if clear else "-")
    return [len(rows), f"{100 * np.mean([r['solved'] for r in rows]):.0f} %",
            len(rows) - len(clear), of_clear,
            f"{statistics.median(walls):.2f}", f"{np.percentile(walls, 95):.2f}", ff, fc]


def main_mbm(args) -> int:
    """MotionBenchMaker as shipped (the vamp-planner 0.6.4 sdist): chompjax.plan_motion
    (plain, and with an OMPL start) and OMPL RRT-Connect alone, per family."""
    import _mbm

    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    t_all = time.perf_counter()
    root = _mbm.resources(args.cache)
    fams = [("panda", f) for f in _mbm.PANDA_FAMILIES] + [("baxter", f) for f in
                                                          _mbm.BAXTER_FAMILIES]
    if args.families:
        fams = [(r, f) for r, f in fams if f in args.families.split(",")]
    changes = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters)) if v}
    params = motion.default_params(**changes) if changes else None   # per arm: plan_motion
    methods = {"chompjax": dict(params=params, retreats=args.retreats),
               f"chompjax + OMPL start ({args.ompl_time:g} s)":
                   dict(params=params, ompl_time=args.ompl_time, retreats=args.retreats),
               f"OMPL RRT-Connect ({args.ompl_time:g} s)": None,
               f"chompjax + OMPL start ({args.ompl_time:g} s), smoothed to rel_tol 1e-3":
                   dict(params=params, ompl_time=args.ompl_time, retreats=args.retreats,
                        smooth_rel_tol=1e-3)}
    if args.methods:
        keys = dict(zip(("chompjax", "ompl-start", "ompl", "ompl-start-1e-3"), methods))
        bad = [m for m in args.methods.split(",") if m not in keys]
        if bad:
            raise SystemExit(f"--methods: unknown {bad}; allowed: {', '.join(keys)}")
        methods = {keys[m]: methods[keys[m]] for m in args.methods.split(",")}
    else:      # the comparison's three; ompl-start-1e-3 (the tighter smoothing) on request
        methods = dict(list(methods.items())[:3])
    rows, robots = {}, {}
    for rname, fam in fams:
        if rname not in robots:
            robots[rname] = _mbm.robot(root, rname)
        rb, acm = robots[rname]
        probs = _mbm.problems(root, rname, fam, args.per_family)
        # one warm-up per family and method (compiling, or loading the persistent cache)
        for name, kw in methods.items():
            if kw is not None:
                _mbm.solve(rb, acm, *probs[0], **kw)
        for k, (scene, req) in enumerate(probs):
            for name, kw in methods.items():
                r = (_mbm.solve_ompl(rb, acm, scene, req, args.ompl_time) if kw is None
                     else _mbm.solve(rb, acm, scene, req, **kw))
                rows.setdefault((name, fam), []).append(r)
                print(f"  {fam:32s} {k:3d} {name:28s} {r['wall']:6.2f} s  "
                      f"{'SOLVED' if r['solved'] else 'failed'} (planner "
                      f"{'free' if r['planner_free'] else 'hit'}, MuJoCo "
                      f"{'free' if r['mujoco_free'] else 'hit'})", flush=True)
    head = ["method", "family", "problems", "solved", "ends in contact",
            "solved of ends clear", "median s", "p95 s", "false free", "false collision"]
    table = markdown_table(head, [[m, f, *_mbm_rows(v)] for (m, f), v in rows.items()])
    robot_of = {f: r for r, f in fams}
    tot, targets = [], []
    for rname, goal in (("panda", ">= 95 %, median <= 1 s"), ("baxter", ">= 90 %")):
        per = [[m, f"all {rname}", *_mbm_rows(sel)] for m in methods
               if (sel := [r for (mm, f), v in rows.items() if mm == m
                           and robot_of[f] == rname for r in v])]
        if per:
            best = max(per, key=lambda t: float(t[3].rstrip(" %")))
            tot += per
            targets.append([f"solved, {rname} families", goal,
                            f"{best[3]} ({best[5]} of those with clear ends), median "
                            f"{best[6]} s ({best[0]})", "see table"])
    total = markdown_table(head, tot)
    notes = (f"MotionBenchMaker problems of vamp-planner 0.6.4 (sha256 {_mbm.SHA256[:12]}...),"
             f" the first {args.per_family} of each family; MBM's own URDFs and SRDFs "
             f"(disabled pairs as the allowed-collision matrix), the request's start state "
             f"applied. Solved: the method calls the path collision-free, MuJoCo finds no "
             f"contact on the URDF meshes at 10x its waypoints, within joint limits. Ends in "
             f"contact: the request's start or goal already in contact on the meshes "
             f"(unsolvable as shipped). False "
             f"free: called free, MuJoCo finds contact; false collision: the reverse. "
             f"plan_motion: n = {params.n if params else '24 per arm'}, max_iters = "
             f"{params.max_iters if params else motion.default_params().max_iters}, 16 starts in "
             f"rounds of 4 ({args.retreats} through retreat configurations), a round "
             f"stopped at its first success; with an OMPL path clear on the meshes, CHOMP "
             f"from it alone (until |dU| < smooth_rel_tol = {motion.SMOOTH_REL_TOL:g} of U, "
             f"unless the method says otherwise), else that path. OMPL on the meshes "
             f"(MuJoCo state checks), "
             f"path shortcut; plan_motion's OMPL start for both arms moves one arm at a "
             f"time ({args.ompl_time:g} s each), OMPL alone plans all joints at once. "
             f"Methods run: {', '.join(methods)}.")
    publish("MotionBenchMaker (bench_motion.py --mbm)", [total, table, notes],
            target_headers=["target", "goal", "measured (best method)", "met"],
            targets=targets, total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mbm", action="store_true",
                    help="run MotionBenchMaker's problems (vamp-planner 0.6.4 sdist)")
    ap.add_argument("--per-family", type=int, default=20, help="problems per MBM family")
    ap.add_argument("--families", default="", help="comma-separated MBM families (all)")
    ap.add_argument("--ompl-time", type=float, default=1.0,
                    help="OMPL budget [s] (several arms: each arm's, plan_motion's start)")
    ap.add_argument("--methods", default="",
                    help="comma-separated of chompjax, ompl-start, ompl, ompl-start-1e-3 "
                         "(default: the first three)")
    ap.add_argument("--retreats", type=int, default=4,
                    help="plan_motion starts through retreat configurations (0: none; "
                         "default 4, plan_motion's)")
    ap.add_argument("--cache", default=None, help="where the sdist is kept "
                                                  "(~/.cache/chompjax/mbm)")
    ap.add_argument("--problems", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--max-iters", type=int, default=None)
    ap.add_argument("--seeds", default="1,16")
    ap.add_argument("--no-append", action="store_true")
    args = ap.parse_args(argv)
    if args.mbm:
        return main_mbm(args)
    load0 = "%.2f %.2f %.2f" % os.getloadavg()
    t_all = time.perf_counter()
    robot = panda()
    changes = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters)) if v}
    params = motion.default_params(**changes)
    t0 = time.perf_counter()
    problems = make_problems(robot, args.problems, args.seed, params.n)
    t_gen = time.perf_counter() - t0
    print(f"{len(problems)} problems in {t_gen:.1f} s; n = {params.n}, dt = {params.dt}, "
          f"max_iters = {params.max_iters}, eta = {params.eta}", flush=True)
    results, compile_s = {}, {}
    for s in (int(v) for v in args.seeds.split(",")):
        # compile once per family (each family has fixed primitive counts: one shape)
        t0 = time.perf_counter()
        for fam in FAMILIES:
            _, scene, qa, qb = next(p for p in problems if p[0] == fam)
            motion.plan_motion(robot, ARM, scene, qa, qb, params=params, seeds=s)
        compile_s[s] = time.perf_counter() - t0
        results[s] = run(robot, problems, s, params)
    head = ["starts", "problems", "success (MuJoCo, 10x)", "planner says free",
            "median s / problem", "p90 s", "max s", "within velocity limits"]
    table = markdown_table(head, [summary(r) for r in results.values()])
    fams = []
    for s, rows in results.items():
        for fam in FAMILIES:
            sel = [r for r in rows if r["family"] == fam]
            if sel:
                ok = 100 * np.mean([r["mujoco_free"] for r in sel])
                fams.append([s, fam, len(sel), f"{ok:.0f} %",
                             f"{statistics.median([r['wall'] for r in sel]):.2f}"])
    fam_table = markdown_table(["starts", "family", "problems", "success", "median s"], fams)
    best = max(results)
    succ = 100 * np.mean([r["mujoco_free"] for r in results[best]])
    med = statistics.median([r["wall"] for r in results[best]])
    targets = [[f"success, {best} starts", ">= 90 %", f"{succ:.0f} %",
                "yes" if succ >= 90 else "NO"],
               [f"median time, {best} starts", "<= 1 s", f"{med:.2f} s",
                "yes" if med <= 1 else "NO"]]
    notes = (f"Problems: {len(problems)} generated with seed {args.seed} in {t_gen:.0f} s "
             f"(families in turn: {', '.join(FAMILIES)}). Planner: n = {params.n}, dt = "
             f"{params.dt} s, max_iters = {params.max_iters}, eta = {params.eta}, w_s = "
             f"{params.w_s}, eps = {params.eps} m, cost {params.cost_form}. Warm-up (one "
             f"call per family, compiling unless JAX's persistent cache has it): "
             + ", ".join(f"{s} starts {c:.1f} s" for s, c in compile_s.items())
             + ". CPU shared with other agents' jobs (see the load averages).")
    publish("Joint-goal motions in clutter (panda, bench_motion.py)",
            [table, fam_table, notes], target_headers=["target", "goal", "measured", "met"],
            targets=targets, total_s=time.perf_counter() - t_all, load_at_start=load0,
            append=not args.no_append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
