"""Outputs of ``chompjax plan``: trajectory files, report.json / report.md and plots.

Every file is written to a temporary name in the output folder and renamed into
place (``os.replace``), and only after the whole plan exists, so a failed run leaves
no half-written file.

``trajectory.npz`` holds (T = number of samples, dt apart):

* ``t`` (T,) [s]; ``q``, ``qd`` (T, 14) [rad, rad/s], left arm joints then right;
  ``joint_names`` (14,); ``step`` (T,) the step each sample belongs to (0 = start);
* ``grasp_left``, ``grasp_right`` (T, 3) world grasp-frame positions [m] and
  ``rot_left``, ``rot_right`` (T, 3, 3) their rotations;
* ``gl_in``, ``gl_out``, ``gr_in``, ``gr_out`` (T, 3): the grasp points in the
  cylinder frame [m]; ``x_d`` (T,): the ring deformation of eq. 9 [m];
* ``cylinder_frame`` (3, 3), ``cylinder_top_centre`` (3,), ``cylinder_radius``,
  ``cylinder_height``, ``dt``.

``scenario.toml`` is a copy of the scenario, so a plan folder is self-contained.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile

import numpy as np

from chompjax import ring_energy as re
from chompjax.scenario import scenario_text

PLAN_FILES = ("trajectory.npz", "trajectory.csv", "report.json", "report.md", "scenario.toml")


def atomic_write(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    folder = os.path.dirname(os.path.abspath(path)) or "."
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)       # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def trajectory_arrays(plan) -> dict:
    """The arrays of ``trajectory.npz`` for an :class:`~chompjax.task.AssemblyPlan`."""
    import jax.numpy as jnp

    t, q, names, step = plan.joint_trajectory()
    dt = float(plan.scenario.planner.dt)
    qd = np.gradient(q, dt, axis=0) if len(q) > 1 else np.zeros_like(q)
    robot = plan.robot
    cyl = plan.scenario.cylinder
    out = {"t": t, "q": q, "qd": qd, "joint_names": np.array(names), "step": step, "dt": dt}
    half = 0.5 * float(plan.scenario.ring.g_w)
    pts = {}
    for arm, sl in (("left", slice(0, 7)), ("right", slice(7, 14))):
        p, r = robot.fk(arm, q[:, sl])
        p, r = np.asarray(p), np.asarray(r)
        out[f"grasp_{arm}"] = p
        out[f"rot_{arm}"] = r
        s = r @ robot.strand_axis
        pts[f"g{arm[0]}_in"] = cyl.to_cyl(p - half * s)
        pts[f"g{arm[0]}_out"] = cyl.to_cyl(p + half * s)
    out.update(pts)
    out["x_d"] = np.asarray(re.ring_deformation(
        jnp.asarray(pts["gl_in"]), jnp.asarray(pts["gl_out"]), jnp.asarray(pts["gr_in"]),
        jnp.asarray(pts["gr_out"]), plan.scenario.ring, cyl.radius, cyl.height))
    out["cylinder_frame"] = cyl.frame()
    out["cylinder_top_centre"] = np.asarray(cyl.top_centre)
    out["cylinder_radius"] = float(cyl.radius)
    out["cylinder_height"] = float(cyl.height)
    return out


def report_dict(plan, versions: dict | None = None) -> dict:
    """``report.json`` contents."""
    steps = []
    for st in plan.steps:
        r = st.result
        steps.append({
            "index": st.index,
            "arm": st.arm,
            "key_pose": [float(v) for v in st.key_pose],
            "D": None if np.isnan(st.D) else float(st.D),
            "alpha_deg": None if np.isnan(st.alpha) else float(np.degrees(st.alpha)),
            "fallback": bool(st.fallback),
            "collision_free": bool(r["collision_free"]) and st.verified_sdf
            and st.verified_mujoco,
            "verified_sdf_10x": bool(st.verified_sdf),
            "verified_mujoco": bool(st.verified_mujoco),
            "min_clearance_m": float(r["min_clearance"]),
            "max_deformation_m": float(r["max_deformation"]),
            "energy_cost": float(r["energy_cost"]),
            "collision_cost": float(r["obstacle_cost"]),
            "smoothness_cost": float(r["smoothness_cost"]),
            "objective": float(r["objective"]),
            "iterations": int(r["iterations"]),
            "converged": bool(r["converged"]),
            "clipped_fraction": float(r["clipped_fraction"]),
            "attempts": int(st.attempts),
            "time_s": float(st.time_s),
            "inserted_after": bool(st.inserted_after),
            "caught_after": bool(getattr(st, "caught_after", False)),
        })
    sc = plan.scenario
    return {
        "scenario": sc.name,
        "robot": sc.robot,
        "inserted": bool(plan.inserted),
        "n_steps": len(plan.steps),
        "steps": steps,
        "total_time_s": float(plan.total_time_s),
        "execution_time_s": float(len(plan.steps) * (sc.planner.n + 1) * float(sc.planner.dt)),
        "weights": {"w_c": float(sc.planner.w_c), "w_s": float(sc.planner.w_s),
                    "w_e": float(sc.planner.w_e)},
        "cost_form": sc.planner.cost_form,
        "ring": {"name": sc.ring.name, "d_ring_m": float(sc.ring.d_ring),
                 "thickness_m": float(sc.ring.thickness),
                 "youngs_modulus_pa": float(sc.ring.youngs_modulus),
                 "stiffness_n_per_m": float(re.ring_stiffness(sc.ring))},
        "versions": versions or library_versions(),
    }


def library_versions() -> dict:
    import importlib.metadata as md

    out = {}
    for pkg in ("chompjax", "jax", "jaxlib", "optax", "numpy", "mujoco", "mujoco-mjx",
                "meshcat", "example-robot-data"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def report_markdown(rep: dict) -> str:
    lines = [f"# chompjax plan: {rep['scenario']}", "",
             f"- robot: {rep['robot']}; ring: {rep['ring']['name']} "
             f"(d = {rep['ring']['d_ring_m'] * 1e3:.1f} mm, k = "
             f"{rep['ring']['stiffness_n_per_m']:.1f} N/m)",
             f"- inserted (sec. 4.2 ending condition): **{rep['inserted']}** after "
             f"{rep['n_steps']} steps",
             f"- weights: w_c = {rep['weights']['w_c']}, w_s = {rep['weights']['w_s']}, "
             f"w_e = {rep['weights']['w_e']}; collision cost: {rep['cost_form']}",
             f"- planning time: {rep['total_time_s']:.1f} s; execution time of the plan: "
             f"{rep['execution_time_s']:.1f} s", "",
             "| step | arm | key pose (cyl. frame) [m] | D [m] | alpha [deg] | iters | "
             "collision cost | energy cost | max x_d [mm] | min clearance [mm] | "
             "collision-free (SDF 10x / MuJoCo) | caught | time [s] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in rep["steps"]:
        kp = ", ".join(f"{v:+.3f}" for v in s["key_pose"])
        D = "fallback" if s["D"] is None else f"{s['D']:.3f}"
        al = "-" if s["alpha_deg"] is None else f"{s['alpha_deg']:.0f}"
        lines.append(
            f"| {s['index']} | {s['arm']} | ({kp}) | {D} | {al} | {s['iterations']} | "
            f"{s['collision_cost']:.3g} | {s['energy_cost']:.3g} | "
            f"{s['max_deformation_m'] * 1e3:.1f} | {s['min_clearance_m'] * 1e3:.1f} | "
            f"{s['collision_free']} ({s['verified_sdf_10x']} / {s['verified_mujoco']}) | "
            f"{s.get('caught_after', '-')} | {s['time_s']:.1f} |")
    lines += ["", "caught: the ring counts as caught behind the cylinder after this step "
              "(both grasp points task.catch_depth below the top face, reached with s_in "
              "kept behind the cylinder; chompjax.task).", "",
              "Files: trajectory.npz / trajectory.csv (both arms, positions and "
              "velocities at dt), report.json, paths_top_front.png, deformation.png."]
    return "\n".join(lines) + "\n"


def step_table(rep: dict) -> str:
    """The per-step table printed by ``chompjax plan``."""
    hdr = (f"{'step':>4} {'arm':5} {'key pose (cyl) [m]':>26} {'D':>6} {'alpha':>5} "
           f"{'iters':>5} {'coll.cost':>9} {'energy':>9} {'x_d mm':>7} {'clear mm':>8} "
           f"{'s':>5}")
    rows = [hdr]
    for s in rep["steps"]:
        kp = " ".join(f"{v:+.3f}" for v in s["key_pose"])
        D = " fb" if s["D"] is None else f"{s['D']:.3f}"
        al = "-" if s["alpha_deg"] is None else f"{s['alpha_deg']:.0f}"
        rows.append(f"{s['index']:>4} {s['arm']:5} {kp:>26} {D:>6} {al:>5} "
                    f"{s['iterations']:>5} {s['collision_cost']:>9.3g} "
                    f"{s['energy_cost']:>9.3g} {s['max_deformation_m'] * 1e3:>7.1f} "
                    f"{s['min_clearance_m'] * 1e3:>8.1f} {s['time_s']:>5.1f}")
    return "\n".join(rows)


def trajectory_csv(arr: dict) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf)
    names = [str(n) for n in arr["joint_names"]]
    w.writerow(["t", "step"] + [f"{n}.pos" for n in names] + [f"{n}.vel" for n in names])
    for i in range(len(arr["t"])):
        w.writerow([f"{arr['t'][i]:.4f}", int(arr["step"][i])]
                   + [f"{v:.9f}" for v in arr["q"][i]] + [f"{v:.9f}" for v in arr["qd"][i]])
    return buf.getvalue().encode()


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return buf.getvalue()


def plots(arr: dict, rep: dict) -> dict:
    """PNG bytes: grasp-point paths top and front view (Figs. 7-10, 13) and the
    deformation over the assembly (Fig. 15)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    R, H = arr["cylinder_radius"], arr["cylinder_height"]
    mid = {a: 0.5 * (arr[f"g{a[0]}_in"] + arr[f"g{a[0]}_out"]) for a in ("left", "right")}
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    ax[0].add_patch(plt.Circle((0, 0), R, color="0.8"))
    ax[1].add_patch(plt.Rectangle((-R, -H), 2 * R, H, color="0.8"))
    for arm, col in (("left", "tab:blue"), ("right", "tab:red")):
        p = mid[arm]
        ax[0].plot(p[:, 0], p[:, 1], color=col, label=f"{arm} gripper")
        ax[1].plot(p[:, 1], p[:, 2], color=col)
        for s in rep["steps"]:
            if s["arm"] == arm:
                kp = s["key_pose"]
                ax[0].plot(kp[0], kp[1], "o", color=col, ms=4)
                ax[0].annotate(str(s["index"]), (kp[0], kp[1]), fontsize=8)
    ax[0].set(xlabel="x [m] (assembly direction)", ylabel="y [m]", title="top view (X-Y)",
              aspect="equal")
    ax[1].set(xlabel="y [m]", ylabel="z [m] (0 = top face)", title="front view (Y-Z)")
    ax[1].set_ylim(-0.06, 0.05)
    ax[0].legend(fontsize=8)
    top = _png(fig)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(arr["t"], np.asarray(arr["x_d"]) * 1e3, label="x_d (eq. 9)")
    ax.axhline(0, color="0.5", lw=0.8)
    for s in np.unique(arr["step"])[1:]:
        t0 = arr["t"][np.argmax(arr["step"] == s)]
        ax.axvline(t0, color="0.85", lw=0.8)
    ax.set(xlabel="time [s]", ylabel="deformation [mm]",
           title="ring deformation over the assembly (negative: slack)")
    fig_d = _png(fig)
    plt.close(fig)
    return {"paths_top_front.png": top, "deformation.png": fig_d}


def write_plan(plan, out_dir: str, extra_files: dict | None = None) -> dict:
    """Write every output of a plan into ``out_dir`` (created if needed); returns
    the report dict. All content is built before the first file is written."""
    arr = trajectory_arrays(plan)
    rep = report_dict(plan)
    files = {}
    buf = io.BytesIO()
    np.savez(buf, **arr)
    files["trajectory.npz"] = buf.getvalue()
    files["trajectory.csv"] = trajectory_csv(arr)
    files["report.json"] = (json.dumps(rep, indent=2) + "\n").encode()
    files["report.md"] = report_markdown(rep).encode()
    files["scenario.toml"] = scenario_text(plan.scenario).encode()
    files.update(plots(arr, rep))
    files.update(extra_files or {})
    os.makedirs(out_dir, exist_ok=True)
    for name, data in files.items():
        atomic_write(os.path.join(out_dir, name), data)
    return rep


def load_plan(folder: str) -> tuple[dict, dict]:
    """Read a plan folder written by :func:`write_plan`: (trajectory arrays, report).

    Raises:
      FileNotFoundError: the folder or one of its plan files is missing.
      ValueError: the folder holds something that is not a chompjax plan.
    """
    if not os.path.isdir(folder):
        raise FileNotFoundError(f"plan folder not found: {folder!r}")
    for name in ("trajectory.npz", "report.json"):
        if not os.path.isfile(os.path.join(folder, name)):
            raise FileNotFoundError(
                f"{folder!r} is not a chompjax plan: {name} is missing (write one with "
                f"`chompjax plan --out {folder}`)")
    try:
        with np.load(os.path.join(folder, "trajectory.npz")) as z:
            arr = {k: z[k] for k in z.files}
        with open(os.path.join(folder, "report.json"), encoding="utf-8") as f:
            rep = json.load(f)
    except (OSError, ValueError) as err:
        raise ValueError(f"{folder!r} does not hold a readable chompjax plan: {err}") from err
    need = ("t", "q", "joint_names", "grasp_left", "grasp_right", "gl_in", "gr_out")
    missing = [k for k in need if k not in arr]
    if missing or "steps" not in rep:
        raise ValueError(f"{folder!r} is not a chompjax plan: trajectory.npz lacks {missing}"
                         if missing else f"{folder!r}: report.json has no 'steps'")
    return arr, rep


def load_plan_scenario(folder: str, need: tuple = ()) -> tuple[dict, dict, object]:
    """A plan folder with its scenario: (trajectory arrays, report, Scenario).

    Raises:
      FileNotFoundError: the folder, a plan file or ``scenario.toml`` is missing.
      ValueError: not a chompjax plan, or trajectory.npz lacks one of ``need``.
    """
    from chompjax.scenario import load_scenario

    arr, rep = load_plan(folder)
    missing = [k for k in need if k not in arr]
    if missing:
        raise ValueError(f"{folder!r} is not a chompjax plan: trajectory.npz lacks {missing}")
    sc_path = os.path.join(folder, "scenario.toml")
    if not os.path.isfile(sc_path):
        raise FileNotFoundError(f"{folder!r} is not a complete chompjax plan: scenario.toml "
                                "is missing")
    return arr, rep, load_scenario(sc_path)
