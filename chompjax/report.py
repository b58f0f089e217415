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
* ``ring_in_caught``, ``ring_out_front`` (T,) bool: the ring state each sample's step was
  planned with (:class:`~chompjax.ring_energy.RingState`); ``in_wrapped`` (T,) bool and
  ``out_mode`` (T,) int (0 straight, 1 over the top, 2 under the bottom, 3 round the side
  or, once caught, round the front): how each strand passes the cylinder;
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
    cyl = plan.scenario.cylinder
    out = {"t": t, "q": q, "qd": qd, "joint_names": np.array(names), "step": step, "dt": dt}
    frames, pts = grasp_points(plan.robot, plan.scenario, q)
    out.update(frames)
    out.update(pts)
    caught, front = sample_ring_states(plan, step)
    out["ring_in_caught"], out["ring_out_front"] = caught, front
    shape = re.ring_shape(
        jnp.asarray(pts["gl_in"]), jnp.asarray(pts["gl_out"]), jnp.asarray(pts["gr_in"]),
        jnp.asarray(pts["gr_out"]), plan.scenario.ring, cyl.radius, cyl.height,
        state=re.RingState(in_caught=jnp.asarray(caught), out_front=jnp.asarray(front)),
        model=plan.scenario.task.ring_model)
    out["x_d"] = np.asarray(shape.x_d)
    out["in_wrapped"] = np.asarray(shape.in_wrapped)
    out["out_mode"] = np.asarray(shape.out_mode)
    out["cylinder_frame"] = cyl.frame()
    out["cylinder_top_centre"] = np.asarray(cyl.top_centre)
    out["cylinder_radius"] = float(cyl.radius)
    out["cylinder_height"] = float(cyl.height)
    return out


def grasp_points(robot, sc, q: np.ndarray) -> tuple[dict, dict]:
    """Both grippers' frames and the four grasp points of the ring along a two-arm path
    ``q`` (T, 14) [rad]: ``({"grasp_left", "rot_left", ...}`` world [m],
    ``{"gl_in", "gl_out", "gr_in", "gr_out"})`` in the cylinder frame [m], each piece's
    ends half the grasp width ``g_w`` along the held strand either side of the gripper."""
    half = 0.5 * float(sc.ring.g_w)
    frames, pts = {}, {}
    for arm, sl in (("left", slice(0, 7)), ("right", slice(7, 14))):
        p, r = robot.fk(arm, q[:, sl])
        p, r = np.asarray(p), np.asarray(r)
        frames[f"grasp_{arm}"] = p
        frames[f"rot_{arm}"] = r
        s = r @ robot.strand_axis
        pts[f"g{arm[0]}_in"] = sc.cylinder.to_cyl(p - half * s)
        pts[f"g{arm[0]}_out"] = sc.cylinder.to_cyl(p + half * s)
    return frames, pts


def sample_ring_states(plan, step: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample (T,) the ring state its step was planned with: (in_caught, out_front)
    bool arrays (sample 0, the start, and plans without a recorded state: nothing caught)."""
    caught = np.zeros(len(step), bool)
    front = np.zeros(len(step), bool)
    for st in plan.steps:
        rs = getattr(st, "ring_state", None) or {}
        sel = np.asarray(step) == st.index
        caught[sel] = bool(rs.get("in_caught", False))
        front[sel] = bool(rs.get("out_front", False))
    return caught, front


IN_LABELS = ("straight", "round the side", "round the back")
OUT_LABELS = ("straight", "over the top", "under the bottom", "round the side",
              "round the front")


def strand_labels(arr: dict) -> tuple[list, list]:
    """Per sample, how s_in and s_out pass the cylinder (words; see :data:`IN_LABELS`,
    :data:`OUT_LABELS`), from ``in_wrapped``/``out_mode`` and the ring state."""
    caught = np.asarray(arr["ring_in_caught"], bool)
    wrapped = np.asarray(arr["in_wrapped"], bool)
    mode = np.asarray(arr["out_mode"], int)
    s_in = [IN_LABELS[0 if not w else (2 if c else 1)] for w, c in zip(wrapped, caught)]
    s_out = [OUT_LABELS[4 if (m == 3 and c) else m] for m, c in zip(mode, caught)]
    return s_in, s_out


def ring_events(arr: dict) -> list:
    """Strand contact changes along the plan: a list of dicts ``time_s``, ``step``,
    ``strand`` (s_in / s_out), ``from``, ``to`` and the ``x_d`` jump [m] there; the ring
    state's changes are events too (s_in ``free`` -> ``caught``, s_out ``-`` ->
    ``in front``)."""
    if "in_wrapped" not in arr:
        return []
    t, step, x_d = np.asarray(arr["t"]), np.asarray(arr["step"]), np.asarray(arr["x_d"])
    s_in, s_out = strand_labels(arr)
    caught = np.asarray(arr["ring_in_caught"], bool)
    front = np.asarray(arr["ring_out_front"], bool)
    events = []
    for k in range(1, len(t)):
        changes = [("s_in", s_in[k - 1], s_in[k]), ("s_out", s_out[k - 1], s_out[k])]
        if caught[k] != caught[k - 1]:
            changes.append(("s_in", "free" if caught[k] else "caught",
                            "caught" if caught[k] else "free"))
        if front[k] != front[k - 1]:
            changes.append(("s_out", "-" if front[k] else "in front",
                            "in front" if front[k] else "-"))
        for strand, a, b in changes:
            if a != b:
                events.append({"time_s": float(t[k]), "step": int(step[k]), "strand": strand,
                               "from": a, "to": b,
                               "x_d_jump_m": float(x_d[k] - x_d[k - 1])})
    return events


def x_d_continuity(arr: dict, events: list) -> dict:
    """Largest |x_d| change between consecutive samples [m], overall and away from the
    samples where a strand changes contact (the issue's 5 mm continuity check)."""
    t, x_d = np.asarray(arr["t"]), np.asarray(arr["x_d"])
    if len(x_d) < 2:
        return {"max_jump_m": 0.0, "max_jump_time_s": None, "max_jump_without_event_m": 0.0,
                "max_jump_without_event_time_s": None, "grasp_motion_there_m": None,
                "max_jump_beyond_grasp_motion_without_event_m": 0.0}
    jump = np.abs(np.diff(x_d))
    # |d x_d| <= the summed motion of the four grasp points wherever the model is
    # continuous (each strand length is 1-Lipschitz in each end point)
    motion = sum(np.linalg.norm(np.diff(np.asarray(arr[k]), axis=0), axis=1)
                 for k in ("gl_in", "gl_out", "gr_in", "gr_out"))
    at_event = np.isin(t[1:], [e["time_s"] for e in events])
    quiet = ~at_event
    k = int(np.argmax(jump))
    beyond = np.maximum(jump - motion, 0.0)
    kq = int(np.argmax(np.where(quiet, jump, -1.0)))
    return {"max_jump_m": float(jump.max()), "max_jump_time_s": float(t[k + 1]),
            "max_jump_without_event_m": float(jump[kq]) if quiet.any() else 0.0,
            "max_jump_without_event_time_s": float(t[kq + 1]) if quiet.any() else None,
            "grasp_motion_there_m": float(motion[kq]) if quiet.any() else None,
            "max_jump_beyond_grasp_motion_without_event_m":
                float(beyond[quiet].max()) if quiet.any() else 0.0}


def report_dict(plan, versions: dict | None = None, arr: dict | None = None) -> dict:
    """``report.json`` contents (``arr``: :func:`trajectory_arrays` of the plan, computed
    if not given)."""
    if arr is None:
        arr = trajectory_arrays(plan)
    events = ring_events(arr)
    sc = plan.scenario
    return {
        "scenario": sc.name,
        "robot": sc.robot,
        "inserted": bool(plan.inserted),
        "n_steps": len(plan.steps),
        "steps": [_step_dict(st) for st in plan.steps],
        "start_pose": _arm_check(getattr(plan, "start_check", {})),
        # a derived start's place in the catch window (chompjax.start_pose; None: stated)
        "start_window_at": getattr(plan, "start_window_at", None),
        "total_time_s": float(plan.total_time_s),
        "execution_time_s": float(len(plan.steps) * (sc.planner.n + 1) * float(sc.planner.dt)),
        "weights": {"w_c": float(sc.planner.w_c), "w_s": float(sc.planner.w_s),
                    "w_e": float(sc.planner.w_e)},
        "cost_form": sc.planner.cost_form,
        "ring": {"name": sc.ring.name, "d_ring_m": float(sc.ring.d_ring),
                 "thickness_m": float(sc.ring.thickness),
                 "youngs_modulus_pa": float(sc.ring.youngs_modulus),
                 "stiffness_n_per_m": float(re.ring_stiffness(sc.ring))},
        "ring_events": events,
        "x_d_continuity": x_d_continuity(arr, events),
        "versions": versions or library_versions(),
    }


def _step_dict(st) -> dict:
    """One step of ``report.json``: its key pose [m] and search (D [m], alpha [deg]), its
    checks, clearance and largest x_d [m], the costs of eq. 4, the solve's counts, its
    time [s] and the ring after it."""
    r = st.result
    return {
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
        **_arm_check(getattr(st, "check", {})),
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
        **({"release": dict(st.release)} if getattr(st, "release", None) else {}),
        "ring_state": dict(getattr(st, "ring_state", None)
                           or {"in_caught": False, "out_front": False}),
    }


def _arm_check(check: dict) -> dict:
    """report.json fields of a MuJoCo arm check (chompjax.verify.check_step_robot): whether
    the arms stayed apart, the least arm-arm distance [m] and the closest bodies."""
    if not check:
        return {"arm_collision_free": None, "min_arm_arm_distance_m": None}
    worst = check.get("worst_arm_arm")
    return {"arm_collision_free": bool(check["arm_collision_free"]),
            "scene_collision_free_mujoco": bool(check["scene_collision_free"]),
            "min_arm_arm_distance_m": float(check["min_arm_arm_distance"]),
            "closest_arm_bodies": None if worst is None else [str(worst[0]), str(worst[1])]}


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
    ev = rep.get("ring_events", [])
    if ev:
        lines += ["", "Ring contact events (how each strand passes the cylinder; the ring "
                  "state's changes included):", "",
                  "| t [s] | step | strand | from | to | x_d change [mm] |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {e['time_s']:.2f} | {e['step']} | {e['strand']} | {e['from']} | "
                  f"{e['to']} | {e['x_d_jump_m'] * 1e3:+.2f} |" for e in ev]
    c = rep.get("x_d_continuity")
    if c:
        lines += ["", f"x_d continuity: largest change between samples "
                  f"{c['max_jump_m'] * 1e3:.1f} mm; away from events "
                  f"{c['max_jump_without_event_m'] * 1e3:.1f} mm, of which "
                  f"{c['max_jump_beyond_grasp_motion_without_event_m'] * 1e3:.2f} mm beyond "
                  "the grasp points' own motion."]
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
    for e in rep.get("ring_events", []):
        ax.axvline(e["time_s"], color="tab:orange", lw=0.6, ls=":")
    ax.set(xlabel="time [s]", ylabel="deformation [mm]",
           title="ring deformation over the assembly (negative: slack; dotted: contact "
                 "events)")
    fig_d = _png(fig)
    plt.close(fig)
    return {"paths_top_front.png": top, "deformation.png": fig_d}


def write_plan(plan, out_dir: str, extra_files: dict | None = None) -> dict:
    """Write every output of a plan into ``out_dir`` (created if needed); returns
    the report dict. All content is built before the first file is written."""
    arr = trajectory_arrays(plan)
    rep = report_dict(plan, arr=arr)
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
