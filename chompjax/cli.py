"""Command line: ``chompjax robots|scenarios|plan|sweep|view|validate|motion``."""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np


def _cmd_robots(args) -> int:
    from chompjax.kinematics import load_robot
    from chompjax.robots import BUILTIN_ROBOTS

    for name in BUILTIN_ROBOTS:
        robot = load_robot(name)
        print(f"{name}: {robot.urdf_path}")
        if robot.fixed_joints:
            print(f"  fixed joints: {robot.fixed_joints}")
        print(f"  fixed collision spheres: {len(robot.fixed_sphere_radii)}")
        for arm in robot.arms:
            lo, hi = robot.joint_limits(arm)
            c = robot.chain(arm)
            links = robot.link_names(arm)
            print(f"  arm {arm}: {links[0]} -> {links[-1]} (grasp frame), "
                  f"{len(c.sphere_radii)} collision spheres")
            for jn, a, b in zip(robot.joint_names(arm), lo, hi):
                rng = "continuous" if not (np.isfinite(a) and np.isfinite(b)) else \
                    f"[{a:+.3f}, {b:+.3f}] rad"
                print(f"    {jn:28s} {rng}")
    return 0


def _apply_overrides(sc, args):
    import dataclasses

    from chompjax.scenario import with_planner

    changes = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters)) if v is not None}
    if changes:
        sc = with_planner(sc, **changes)
    if args.max_steps is not None:
        if args.max_steps < 1:
            raise ValueError(f"--max-steps must be >= 1, got {args.max_steps}")
        sc = dataclasses.replace(sc, task=dataclasses.replace(sc.task, max_steps=args.max_steps))
    return sc


def _cmd_scenarios(args) -> int:
    import tomllib

    from chompjax.scenario import builtin_scenarios

    for name, path in builtin_scenarios().items():
        with open(path, "rb") as f:
            desc = tomllib.load(f).get("description", "")
        print(f"{name:20s} {desc}")
    return 0


def _cmd_plan(args) -> int:
    import time

    from chompjax import report, verify
    from chompjax.scenario import load_scenario
    from chompjax.task import Planner

    sc = _apply_overrides(load_scenario(args.scenario), args)
    out = args.out or os.path.join("out", sc.name)
    print(f"chompjax plan: scenario {sc.name} ({sc.robot}), n = {sc.planner.n}, "
          f"max_iters = {sc.planner.max_iters}, output -> {out}", flush=True)
    t0 = time.perf_counter()
    planner = Planner(sc)
    plan = planner.plan(progress=lambda s: print("  " + s, flush=True),
                        verify=None if args.no_verify else verify.verifier)
    extra = {}
    rep = report.write_plan(plan, out, extra)
    print(report.step_table(rep))
    print(f"inserted: {rep['inserted']} in {rep['n_steps']} steps; "
          f"{time.perf_counter() - t0:.1f} s; wrote {out}/")
    if not args.no_html:
        try:
            from chompjax import viz

            path = viz.export_html(out, os.path.join(out, "playback.html"))
            print(f"playback: {path}")
        except ImportError:
            pass
    if args.validate:
        from chompjax import physics

        physics.main_validate(out)
    return 0 if rep["inserted"] else 1


def _floats(text: str) -> tuple:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") \
            from err


def _cmd_sweep(args) -> int:
    import json

    from chompjax import report, sweep
    from chompjax.scenario import load_scenario

    sc = _apply_overrides(load_scenario(args.scenario), args)
    grid = sweep.SweepGrid(
        w_e=args.w_e, w_s=args.w_s, w_c=args.w_c,
        cost_forms=tuple(args.forms.split(",")), runs=args.runs, seed=0,
        perturbation=args.perturbation)
    out = args.out or os.path.join("out", f"sweep-{sc.name}")
    n = len(grid.members())
    print(f"chompjax sweep: scenario {sc.name}, {n} members "
          f"({len(grid.w_e)} w_e x {len(grid.w_s)} w_s x {len(grid.w_c)} w_c x "
          f"{len(grid.cost_forms)} cost forms x {grid.runs} runs; runs > 0 start from the "
          f"start grasp points perturbed by N(0, {grid.perturbation} m)), n = {sc.planner.n}, "
          f"output -> {out}", flush=True)
    summ = sweep.run_sweep(sc, grid, out, mode=args.mode, workers=args.workers,
                           chunk_size=args.chunk_size, resume=args.resume,
                           plot_paths=not args.no_plots)
    rows = sweep.read_rows(summ["csv"])
    paper = args.paper_csv or sweep.fd.PAPER_CSV
    report.atomic_write(os.path.join(out, "tables.md"),
                        sweep.tables_markdown(rows, paper).encode())
    figs = [] if args.no_plots else sweep.plot_paths(summ["paths"], out, sc.cylinder.radius)
    info = {k: v for k, v in summ.items() if k != "paths"}
    # the folder's own file names (summary.json travels with the folder)
    info["csv"], info["figures"] = os.path.basename(summ["csv"]), figs
    report.atomic_write(os.path.join(out, "summary.json"),
                        (json.dumps(info, indent=2) + "\n").encode())
    where = (f"{summ['workers']} worker process(es)" if summ["mode"] == "members"
             else f"{summ['devices']} device(s)")
    print(f"{summ['members_run']} members in {summ['seconds']:.1f} s on {where}, peak RSS "
          f"{summ['peak_rss_mib']:.0f} MiB; wrote {out}/sweep.csv, "
          f"tables.md {' '.join(figs)}")
    for f in sweep.findings(rows):
        mark = "n/a" if f.holds is None else ("yes" if f.holds else "NO ")
        print(f"  [{mark}] {f.claim}: ours {f.ours}; paper {f.paper}")
    return 0


def _cmd_validate(args) -> int:
    from chompjax import physics

    return physics.main_validate(args.folder, args.ring, args.grasp, args.eyelet)


def _cmd_view(args) -> int:
    from chompjax import viz

    return viz.main_view(args.folder, html=args.html, port=args.port) or 0


def _joint_values(text: str, names: tuple, what: str) -> np.ndarray:
    """``--start``/``--goal``: comma-separated values in the arm's joint order, or
    ``name=value`` pairs naming every joint."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    try:
        if parts and all("=" in p for p in parts):
            given = {k.strip(): float(v) for k, v in (p.split("=", 1) for p in parts)}
            unknown = sorted(set(given) - set(names))
            missing = [n for n in names if n not in given]
            if unknown or missing:
                raise ValueError(f"--{what}: unknown joints {unknown}, missing {missing}; "
                                 f"the arm's joints are {list(names)}")
            return np.array([given[n] for n in names])
        vals = np.array([float(p) for p in parts])
    except ValueError as err:
        if str(err).startswith(f"--{what}"):
            raise
        raise ValueError(f"--{what} must be {len(names)} comma-separated numbers [rad] or "
                         f"name=value pairs, got {text!r}") from None
    if len(vals) != len(names):
        raise ValueError(f"--{what} has {len(vals)} values; the arm has {len(names)} joints "
                         f"{list(names)}")
    return vals


def _cmd_motion(args) -> int:
    import time

    import jax

    from chompjax import motion

    robot, names, qa, qb, scene, params = _motion_problem(args)
    t0 = time.perf_counter()
    plan = motion.plan_motion(robot, "arm", scene, qa, qb, params=params, seeds=args.seeds,
                              key=jax.random.PRNGKey(args.seed))
    wall = time.perf_counter() - t0
    rep = _write_motion(args, robot, scene, plan, names, wall)
    _say_motion(args, plan, rep, wall)
    return 0 if plan.collision_free else 1


def _motion_problem(args) -> tuple:
    """``chompjax motion``'s robot (one arm, BASE:TIP), its joint names, start and goal
    [rad], the MoveIt scene and the planner settings; says what it plans."""
    from chompjax import motion
    from chompjax.kinematics import load_robot
    from chompjax.moveit import scene_from_moveit

    base, sep, tip = args.arm.partition(":")
    if not sep or not base or not tip:
        raise ValueError(f"--arm must be BASE_LINK:TIP_LINK, got {args.arm!r}")
    robot = load_robot(args.urdf, arms={"arm": (base, tip)}, package_dirs=args.package_dir)
    names = robot.joint_names("arm")
    qa = _joint_values(args.start, names, "start")
    qb = _joint_values(args.goal, names, "goal")
    scene = scene_from_moveit(args.scene)
    changes = {k: v for k, v in (("n", args.n), ("max_iters", args.max_iters),
                                 ("dt", args.dt)) if v is not None}
    params = motion.default_params(**changes)
    print(f"chompjax motion: {len(names)} joints {base} -> {tip}, {scene.num_primitives} "
          f"primitives, {args.seeds} starts, n = {params.n}, dt = {params.dt} s", flush=True)
    return robot, names, qa, qb, scene, params


def _write_motion(args, robot, scene, plan, names, wall: float) -> dict:
    """Write ``trajectory.npz`` / ``.csv`` (t [s], q [rad]), ``report.json`` (with the
    MuJoCo check when ``--verify``) and ``playback.html``; returns the report."""
    import io
    import json

    from chompjax import report

    t = np.arange(len(plan.trajectory)) * plan.dt
    os.makedirs(args.out, exist_ok=True)
    buf = io.BytesIO()
    np.savez(buf, t=t, q=plan.trajectory, dt=plan.dt, joint_names=np.array(names))
    report.atomic_write(os.path.join(args.out, "trajectory.npz"), buf.getvalue())
    rows = ["t," + ",".join(names)] + [
        f"{ti:.6f}," + ",".join(f"{v:.9f}" for v in q) for ti, q in zip(t, plan.trajectory)]
    report.atomic_write(os.path.join(args.out, "trajectory.csv"),
                        ("\n".join(rows) + "\n").encode())
    rep = motion_report(plan, args, wall, report.library_versions())
    if args.verify:
        from chompjax.verify import mujoco_check

        chk = mujoco_check(robot, "arm", scene, plan.trajectory, factor=10)
        rep["mujoco_check"] = {k: (list(v) if isinstance(v, tuple) else v)
                               for k, v in chk._asdict().items()}
    report.atomic_write(os.path.join(args.out, "report.json"),
                        (json.dumps(rep, indent=2) + "\n").encode())
    if not args.no_html:
        from chompjax.viz import export_motion_html

        export_motion_html(robot, "arm", scene, plan.trajectory, plan.dt,
                           os.path.join(args.out, "playback.html"))
    return rep


def _say_motion(args, plan, rep: dict, wall: float) -> None:
    """``chompjax motion``'s last lines: the verdict, clearances [mm], velocity limits."""
    free = "collision-free" if plan.collision_free else "IN COLLISION"
    print(f"{free}: min clearance {1e3 * plan.min_clearance:.1f} mm (10x: "
          f"{1e3 * plan.fine_clearance:.1f} mm), {plan.iterations} iterations, start "
          f"{plan.seed} of {plan.seeds_run} run, {wall:.2f} s; wrote {args.out}/")
    for v in plan.velocity_violations:
        print(f"  velocity limit: {v.joint} reaches {v.speed:.3f} > {v.limit:.3f} at segment "
              f"{v.worst_segment} (from segment {v.first_segment}); the path within limits "
              f"takes {plan.min_duration:.2f} s")
    if "mujoco_check" in rep:
        print(f"  MuJoCo (URDF geometry, 10x): "
              f"{'free' if rep['mujoco_check']['collision_free'] else 'CONTACT'}")


def motion_report(plan, args, wall: float, versions: dict) -> dict:
    """report.json of ``chompjax motion``: inputs, the result and its checks."""
    return {
        "urdf": os.path.abspath(args.urdf), "arm": args.arm, "scene": args.scene,
        "joint_names": list(plan.joint_names),
        "q_start": plan.trajectory[0].tolist(), "q_goal": plan.trajectory[-1].tolist(),
        "collision_free": plan.collision_free, "min_clearance_m": plan.min_clearance,
        "fine_clearance_m": plan.fine_clearance, "iterations": plan.iterations,
        "dt_s": plan.dt, "duration_s": plan.duration, "waypoints": len(plan.trajectory),
        "seed_won": plan.seed, "seeds_run": plan.seeds_run,
        "seeds_collision_free": plan.seeds_collision_free, "objective": plan.objective,
        "velocity_ok": plan.velocity_ok, "min_duration_s": plan.min_duration,
        "velocity_violations": [v._asdict() for v in plan.velocity_violations],
        "planning_time_s": wall, "versions": versions,
    }


class _Defaults(argparse.HelpFormatter):
    """Help text with each option's default, unless it is None or the text names it."""

    def _get_help_string(self, action):
        h = action.help or ""
        # identity, not equality: a default of 0 (0 == False) is still shown
        if "default" in h or any(action.default is v for v in (None, False,
                                                                argparse.SUPPRESS)):
            return h
        d = action.default
        d = ",".join(f"{v:g}" for v in d) if isinstance(d, tuple) else d
        return f"{h} (default: {d})"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="chompjax", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("robots", help="list the built-in robots, their arms, joints, limits")
    s.set_defaults(func=_cmd_robots)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=_cmd_scenarios)
    s = sub.add_parser("plan", help="plan a whole ring insertion")
    s.add_argument("scenario", nargs="?", default="pr2-paper",
                   help="built-in scenario name or TOML file (default: pr2-paper)")
    s.add_argument("--out", help="output folder (default: out/SCENARIO)")
    s.add_argument("--n", type=int, help="waypoints per step (default: the scenario's)")
    s.add_argument("--max-iters", type=int, help="CHOMP iterations per step")
    s.add_argument("--max-steps", type=int, help="give up after this many steps")
    s.add_argument("--no-verify", action="store_true",
                   help="skip the 10x SDF and MuJoCo re-checks of each step")
    s.add_argument("--no-html", action="store_true", help="do not write playback.html")
    s.add_argument("--validate", action="store_true",
                   help="replay the plan in a MuJoCo physics simulation afterwards")
    s.set_defaults(func=_cmd_plan)
    from chompjax.sweep import PAPER_W_C, PAPER_W_E, PAPER_W_S

    s = sub.add_parser("sweep", help="weight sweep of Tables 1-3 (w_e x w_s x w_c x forms x runs)",
                       formatter_class=_Defaults)
    s.add_argument("scenario", nargs="?", default="pr2-paper",
                   help="built-in scenario name or TOML file")
    s.add_argument("--out", help="output folder (default: out/sweep-SCENARIO)")
    s.add_argument("--w-e", type=_floats, default=(0.0,) + PAPER_W_E,
                   help="comma-separated energy weights w_e (0 and the paper's)")
    s.add_argument("--w-s", type=_floats, default=PAPER_W_S,
                   help="comma-separated smoothness weights w_s (the paper's)")
    s.add_argument("--w-c", type=_floats, default=PAPER_W_C,
                   help="comma-separated collision weights w_c (the paper's)")
    s.add_argument("--forms", default="proposed,original",
                   help="cost forms: proposed (eq. 17), original (eq. 16)")
    s.add_argument("--runs", type=int, default=3,
                   help="runs per weight combination (run 0 from the scenario's start, the "
                        "others from perturbed starts; the paper averages 3)")
    s.add_argument("--perturbation", type=float, default=0.002,
                   help="std of the start perturbation of runs > 0 [m]")
    s.add_argument("--n", type=int, help="waypoints per step (default: the scenario's)")
    s.add_argument("--max-iters", type=int,
                   help="CHOMP iterations per step (default: the scenario's)")
    s.add_argument("--max-steps", type=int,
                   help="give up an assembly after this many steps (default: the scenario's)")
    s.add_argument("--mode", choices=("members", "batched"), default="members",
                   help="members: each member is chompjax plan's assembly loop, one at a "
                        "time per worker process (the faster on a CPU); batched: the "
                        "members of a chunk advance together, one vmapped solve per step")
    s.add_argument("--workers", type=int, default=0,
                   help="worker processes of --mode members (0: one per core)")
    s.add_argument("--chunk-size", type=int, default=0,
                   help="members per batched solve of --mode batched (0: one chunk per "
                        "cost form)")
    s.add_argument("--resume", action="store_true", help="skip rows already in sweep.csv")
    s.add_argument("--no-plots", action="store_true",
                   help="write sweep.csv, tables.md and summary.json but no figures")
    s.add_argument("--paper-csv", help="the paper's tables_1_3.csv (default: found next to "
                   "a checkout)")
    s.set_defaults(func=_cmd_sweep)
    s = sub.add_parser("validate", help="replay a plan with an elastic ring in MuJoCo")
    s.add_argument("folder", help="a plan folder written by chompjax plan")
    s.add_argument("--ring", help="replay with another ring: a preset name or a TOML file "
                   "with a [ring] table (default: the plan's ring)")
    s.add_argument("--grasp", choices=("firm", "sliding"),
                   help="replay with this grasp: the ring held firmly, or running through "
                   "an eyelet on each gripper (default: the plan's [holder] grasp)")
    s.add_argument("--eyelet", choices=("fixed", "swivel"),
                   help="a sliding grasp's eyelets: the hoop fixed across the cross-bar, or "
                   "turning to the taut loop's direction (default: the plan's [holder] eyelet)")
    s.set_defaults(func=_cmd_validate)
    s = sub.add_parser("view", help="play a plan back in meshcat (live, or --html FILE)")
    s.add_argument("folder", help="a plan folder written by chompjax plan")
    s.add_argument("--html", help="write a self-contained HTML page instead of serving")
    s.add_argument("--port", type=int, help="web port of the live viewer (127.0.0.1 only)")
    s.set_defaults(func=_cmd_view)
    s = sub.add_parser("motion", help="plan a joint-goal motion of any URDF arm in a MoveIt "
                       "scene")
    s.add_argument("--urdf", required=True, help="the robot's URDF file")
    s.add_argument("--arm", required=True, help="BASE_LINK:TIP_LINK of the moving arm")
    s.add_argument("--scene", required=True, help="MoveIt PlanningScene YAML (collision "
                   "objects: box, cylinder, sphere primitives)")
    s.add_argument("--start", required=True, help="start joint values [rad]: comma-separated "
                   "in joint order, or name=value pairs")
    s.add_argument("--goal", required=True, help="goal joint values (as --start)")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--package-dir", action="append", help="folder holding the ROS packages "
                   "of package:// mesh URIs (repeatable; also $ROS_PACKAGE_PATH)")
    s.add_argument("--seeds", type=int, default=16, help="most CHOMP starts (default 16)")
    s.add_argument("--seed", type=int, default=0, help="random seed of the perturbed starts")
    s.add_argument("--n", type=int, help="interior waypoints")
    s.add_argument("--dt", type=float, help="time step between waypoints [s]")
    s.add_argument("--max-iters", type=int, help="CHOMP iterations per start")
    s.add_argument("--verify", action="store_true",
                   help="re-check the result in MuJoCo on the URDF geometry at 10x resolution")
    s.add_argument("--no-html", action="store_true", help="do not write playback.html")
    s.set_defaults(func=_cmd_motion)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from chompjax import enable_compilation_cache

    enable_compilation_cache()
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"chompjax: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
