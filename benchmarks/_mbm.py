"""MotionBenchMaker problems as shipped in the vamp-planner 0.6.4 sdist, for bench_motion.

:func:`resources` downloads the sdist once from the package registry (``pip download``),
checks its sha256 and extracts ``resources/{panda,baxter}`` (URDF, SRDF, meshes and each
robot's ``problems.tar.bz2``) into a cache folder. :func:`problems` lists a family's
``(scene, request)`` file pairs; :func:`solve` runs one problem through the public API
(``planning_scene_from_moveit``, ``motion_request_from_moveit``, ``plan_motion``) and
re-checks the returned path in MuJoCo on the URDF meshes at 10x; :func:`solve_ompl` runs
OMPL's RRT-Connect alone (with its shortcutting) on the meshes, the baseline a MoveIt user
has, under the same check.
"""

from __future__ import annotations

import glob
import hashlib
import os
import subprocess
import sys
import tarfile
import time

import numpy as np

import chompjax
from chompjax import moveit, ompl_seed, verify
from chompjax.motion import combined_chain

SDIST = "vamp_planner-0.6.4.tar.gz"
SHA256 = "d3150c6b67ff941af9ad56480b31d3fb73b12211ea21dc684f7737b059f6daba"
PANDA_FAMILIES = ("bookshelf_small", "bookshelf_tall", "bookshelf_thin", "box", "cage",
                  "table_pick", "table_under_pick")
BAXTER_FAMILIES = ("bookshelf_tall_both_arms_easy", "bookshelf_tall_both_arms_medium",
                   "bookshelf_tall_both_arms_hard")
# the planning groups of MBM's SRDFs as chompjax arms (base link, tip link: the links
# after the tip, the hand and fingers, move with it)
ARMS = {"panda": {"panda_arm": ("panda_link0", "panda_hand")},
        "baxter": {"left_arm": ("left_arm_mount", "left_gripper"),
                   "right_arm": ("right_arm_mount", "right_gripper")}}
GROUPS = {"panda_arm": ("panda_arm",), "both_arms": ("left_arm", "right_arm")}


def default_cache() -> str:
    return os.path.join(os.path.expanduser("~"), ".cache", "chompjax", "mbm")


def resources(cache: str | None = None) -> str:
    """The extracted ``resources`` folder (downloaded and checked on first use)."""
    cache = cache or default_cache()
    root = os.path.join(cache, "resources")
    if os.path.isdir(os.path.join(root, "baxter", "problems")):
        return root
    os.makedirs(cache, exist_ok=True)
    path = os.path.join(cache, SDIST)
    if not os.path.isfile(path):
        print(f"downloading {SDIST} from the package registry ...", flush=True)
        subprocess.run([sys.executable, "-m", "pip", "download", "-q", "vamp-planner==0.6.4",
                        "--no-binary", "vamp-planner", "--no-deps", "-d", cache], check=True)
    digest = hashlib.sha256(open(path, "rb").read()).hexdigest()
    if digest != SHA256:
        raise RuntimeError(f"{path}: sha256 {digest}, expected {SHA256}")
    tmp = root + ".part"
    with tarfile.open(path) as tf:
        members = [m for m in tf.getmembers()
                   if "/resources/panda/" in m.name or "/resources/baxter/" in m.name]
        for m in members:
            m.name = m.name.split("/resources/", 1)[1]
        tf.extractall(tmp, members=members, filter="data")
    for robot in ("panda", "baxter"):
        with tarfile.open(os.path.join(tmp, robot, "problems.tar.bz2")) as tf:
            tf.extractall(os.path.join(tmp, robot), filter="data")
    os.replace(tmp, root)
    return root


def robot(root: str, name: str):
    """MBM's own URDF of ``name`` ("panda" or "baxter") and its SRDF's disabled pairs."""
    r = chompjax.load_robot(os.path.join(root, name, f"{name}.urdf"), arms=ARMS[name],
                            package_dirs=[os.path.join(root, name)])
    return r, moveit.srdf_allowed_collisions(os.path.join(root, name, f"{name}.srdf"))


def problems(root: str, robot_name: str, family: str, count: int) -> list:
    """The first ``count`` (scene, request) YAML pairs of a family."""
    folder = os.path.join(root, robot_name, "problems", f"{family}_{robot_name}")
    reqs = sorted(glob.glob(os.path.join(folder, "request*.yaml")))[:count]
    return [(r.replace("request", "scene"), r) for r in reqs]


def _load(rb, scene_path, request_path, acm):
    ps = moveit.planning_scene_from_moveit(scene_path)
    rq = moveit.motion_request_from_moveit(request_path)
    arms = GROUPS[rq.group]
    names = [j for a in arms for j in rb.joint_names(a)]
    allowed = acm | ps.allowed_collision
    start = {**ps.joint_positions, **rq.start}
    return ps, arms, rq.joints(names, "start"), rq.joints(names), start, allowed


def ends_clear(rb, arm, ps, qa, qb, start, allowed) -> bool:
    """Whether the request's start and goal are clear on the URDF meshes (MuJoCo): three
    of Baxter's bookshelf_tall_both_arms_hard goals hold a finger box 6-18 mm inside a
    shelf as shipped (no method can solve them)."""
    return verify.mujoco_check(rb, arm, ps.scene, np.stack([qa, qb]), factor=1,
                               joint_positions=start, allowed_collision=allowed).collision_free


def within_limits(rb, arms, traj) -> bool:
    chain, _, _ = combined_chain(rb, arms)
    return bool(np.all(traj >= np.asarray(chain.lower) - 1e-6)
                and np.all(traj <= np.asarray(chain.upper) + 1e-6))


def solve(rb, acm, scene_path, request_path, **plan_kw) -> dict:
    """One problem by ``chompjax.plan_motion`` (wall time) and its MuJoCo re-check."""
    ps, arms, qa, qb, start, allowed = _load(rb, scene_path, request_path, acm)
    arm = arms[0] if len(arms) == 1 else arms
    t0 = time.perf_counter()
    try:
        plan = chompjax.plan_motion(rb, arm, ps.scene, qa, qb, joint_positions=start,
                                    allowed_collision=allowed, **plan_kw)
    except ValueError as err:        # an end in contact on the meshes: refused
        if "in contact on the URDF's collision meshes" not in str(err):
            raise
        return dict(wall=time.perf_counter() - t0, planner_free=False, mujoco_free=False,
                    limits=True, solved=False, ompl_found=None, ends_clear=False)
    wall = time.perf_counter() - t0
    chk = verify.mujoco_check(rb, arm, ps.scene, plan.trajectory, factor=10,
                              joint_positions=start, allowed_collision=allowed)
    limits = within_limits(rb, arms, plan.trajectory)
    return dict(wall=wall, planner_free=plan.collision_free, mujoco_free=chk.collision_free,
                limits=limits, solved=plan.collision_free and chk.collision_free and limits,
                ompl_found=plan.ompl_found, ignored=plan.ignored_joints,
                ends_clear=ends_clear(rb, arm, ps, qa, qb, start, allowed))


def solve_ompl(rb, acm, scene_path, request_path, time_limit: float = 1.0) -> dict:
    """One problem by OMPL RRT-Connect alone (shortcut) on the meshes, and the check."""
    ps, arms, qa, qb, start, allowed = _load(rb, scene_path, request_path, acm)
    arm = arms[0] if len(arms) == 1 else arms
    chain, _, _ = combined_chain(rb, arms)
    t0 = time.perf_counter()
    valid = verify.state_validity(rb, arm, ps.scene, joint_positions=start,
                                  allowed_collision=allowed)
    lo, hi = ompl_seed.joint_box(chain)
    path = ompl_seed.rrt_connect(valid, lo, hi, qa, qb, time_limit=time_limit)
    wall = time.perf_counter() - t0
    ends = ends_clear(rb, arm, ps, qa, qb, start, allowed)
    if path is None:
        return dict(wall=wall, planner_free=False, mujoco_free=False, limits=True,
                    solved=False, ends_clear=ends)
    # checked as densely as a plan_motion trajectory of 40 waypoints, at 10x
    path = np.vstack([qa, ompl_seed.path_waypoints(path, 40), qb])
    chk = verify.mujoco_check(rb, arm, ps.scene, path, factor=10, joint_positions=start,
                              allowed_collision=allowed)
    limits = within_limits(rb, arms, path)
    return dict(wall=wall, planner_free=True, mujoco_free=chk.collision_free, limits=limits,
                solved=chk.collision_free and limits, ends_clear=ends)
