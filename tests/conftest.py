"""Shared fixtures: real robots and a canonical PR2 step around a cylinder."""

import os
import tempfile

# a persistent compilation cache of this run only, shared with the CLI runs it starts
# (they inherit the variable): a program dropped by _fresh_jax_caches below, or compiled
# in a subprocess, is loaded instead of compiled again
# (made once by the first process that loads this file; pytest-xdist's workers inherit it)
if not os.environ.get("CHOMPJAX_TEST_CACHE_DIR"):
    os.environ["CHOMPJAX_TEST_CACHE_DIR"] = tempfile.mkdtemp(prefix="chompjax-test-xla-")
os.environ["CHOMPJAX_CACHE_DIR"] = os.environ["CHOMPJAX_TEST_CACHE_DIR"]
# the sphere fits of the test data's robots (python -m chompjax.sphere_store --out ...,
# tests/data/README.md), read after the user cache and the package's store
os.environ.setdefault("CHOMPJAX_SPHERE_STORE", os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "data", "spheres"))

# XLA's CPU backend without its LLVM optimisation passes, with its classic (not the MLIR
# fusion) emitters and each module compiled in one piece: the suite spends most of its
# time compiling; the programs and their HLO are the same. Measured on the CI-sized
# pr2-paper plan from an empty cache (n = 100, verification on, the same 11 steps):
# XLA compile time 47.6 s at optimisation level 0 alone, 19.2 s with the classic emitters,
# 13.3 s with both and one codegen piece (the plan 68.3 -> 25.8 s); before that, level 0
# took tests/test_core.py's two float32/fixed-sphere solves from 48.7 s to 35.2 s
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0 "
                      "--xla_cpu_use_fusion_emitters=false "
                      "--xla_cpu_parallel_codegen_split_count=1")

import jax.numpy as jnp
import numpy as np
import pytest

import chompjax  # (enables float64)
from chompjax import collision_sdf as sdf
from chompjax import ring_energy as re
from chompjax.kinematics import load_robot
from chompjax.ring_step import StepProblem

chompjax.enable_compilation_cache()
# ... with the exported-program store (chompjax.exported) in it, as the CLI has it: after
# each module's jax.clear_caches() below, and in the other pytest-xdist worker and the
# CLI runs the tests start (they inherit CHOMPJAX_CACHE_DIR), the planner's largest
# programs are loaded instead of traced and lowered again. Measured (python -m pytest,
# two workers, an empty sphere cache, the same machine an hour apart): 15:42 wall (user
# CPU 1735 s) with the store off, 13:02 (1427 s) with it on and the sweep and
# MotionBenchMaker tests cut; the modules whose code did not change took 20-40 % less
# (test_viz 115 -> 72 s, test_reference 73 -> 52 s, test_task 34 -> 18 s); 15:04 in a
# later run on a slower hour (docs/speed.md)

# gripper pointing down: tool x -> world -z, tool z (the held strand) -> world x
DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
CYL_X, CYL_TOP, CYL_R, CYL_H = 0.60, 0.75, 0.05, 0.25


@pytest.fixture(scope="session")
def pr2():
    return load_robot("pr2")


def make_pr2_step(robot, start=(0.48, 0.03), goal=(0.70, 0.03), z=-0.03, right=(0.58, -0.09)):
    """Left gripper from behind the cylinder to in front of it at a height below the top
    (the straight joint line passes through the cylinder); right gripper fixed."""

    def ik(arm, xy, seed=None):
        p = np.array([xy[0], xy[1], CYL_TOP + z])
        sol = robot.ik(arm, p, DOWN, q_seed=seed, n_seeds=32)
        assert bool(sol.success), (arm, p)
        return np.asarray(sol.q)

    qa = ik("left", start)
    qb = ik("left", goal, qa)
    qr = ik("right", right)
    ring = re.RINGS["pr2-paper"]
    origin = jnp.array([CYL_X, 0.0, CYL_TOP])
    p_r, r_r = robot.fk("right", qr)
    s = r_r @ jnp.asarray(robot.strand_axis)
    return StepProblem(
        chain=robot.chain("left"),
        scene=sdf.Scene.from_cylinder([CYL_X, 0.0, CYL_TOP - CYL_H / 2], [0, 0, 1], CYL_R, CYL_H),
        q_start=jnp.asarray(qa),
        q_goal=jnp.asarray(qb),
        ring=ring,
        other_in=p_r - 0.5 * ring.g_w * s - origin,
        other_out=p_r + 0.5 * ring.g_w * s - origin,
        cyl_rot=jnp.eye(3),
        cyl_origin=origin,
        cyl_radius=jnp.asarray(CYL_R),
        cyl_height=jnp.asarray(CYL_H),
        strand_axis=jnp.asarray(robot.strand_axis),
        strand_sign=jnp.asarray(1.0),
        moving_is_left=True,
    )


@pytest.fixture(scope="session")
def pr2_step(pr2):
    return make_pr2_step(pr2)


# CI-sized planner settings: fewer waypoints and iterations than the paper's n = 300
CI_PLANNER = dict(n=100, max_iters=150)


def plan_scenario(name_or_path: str, **planner):
    from chompjax import verify
    from chompjax.scenario import load_scenario, with_planner
    from chompjax.task import Planner

    sc = with_planner(load_scenario(name_or_path), **{**CI_PLANNER, **planner})
    return Planner(sc).plan(verify=verify.verifier)


@pytest.fixture(scope="session")
def pr2_plan():
    """The pr2-paper assembly planned with CI-sized settings (shared by several tests)."""
    return plan_scenario("pr2-paper")


@pytest.fixture(scope="session")
def pr2_plan_dir(pr2_plan, tmp_path_factory):
    """A plan folder written by chompjax.report.write_plan for pr2_plan."""
    from chompjax import report

    out = tmp_path_factory.mktemp("pr2-plan")
    report.write_plan(pr2_plan, str(out))
    return str(out)


@pytest.fixture(autouse=True, scope="module")
def _fresh_jax_caches():
    """Drop JAX's compiled programs after each test module. Without this, one pytest
    process holding every module's programs crashed (SIGSEGV in XLA's compile-and-load
    of the step solver, tests/test_sweep.py, at the same test in three full runs: CI and
    here, with and without the persistent cache); that test passes in a fresh process.
    Measured without it (2026-12-23, a whole run but for its last test, with the
    exported-program store): no faster, 431 s of XLA compiles and 296 s of tracing and
    lowering over the same 460 tests against 412 s and 276 s with it (the persistent
    cache spares the compiles either way); up to 25 k memory maps and 4.4 GiB resident
    in a worker."""
    yield
    import jax

    jax.clear_caches()


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Each test module is a pytest-xdist group of its own unless it names one (the
    modules sharing the pr2-paper plan name "pr2_plan"): module fixtures are computed once."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
    # the longest groups first (with --no-loadscope-reorder, pyproject.toml, pytest-xdist
    # hands the groups out in this order, each to the next free worker; by default it
    # orders them by their number of tests): a long group started last kept one worker
    # busy alone, the Baxter plan with its replay (114-126 s) starting 643 s into a 775 s
    # run, 784 s into a 909 s one
    items.sort(key=lambda item: -LONG_GROUPS.get(_group(item), 0.0))


def _group(item) -> str:
    """The pytest-xdist group an item is in (its xdist_group marker, either form)."""
    mark = item.get_closest_marker("xdist_group")
    return mark.args[0] if mark.args else mark.kwargs.get("name", "default")


#: seconds per pytest-xdist group (a module unless it names one), measured in a full
#: run (python -m pytest with a per-test timeline, two workers, 2026-12-23); groups not
#: named here are shorter and keep the collection order
LONG_GROUPS = {"pr2_plan": 250.0, "test_scenarios": 163.0, "test_motion_arms": 154.0,
               "test_kinematics": 110.0, "test_motion": 109.0, "test_viz": 95.0,
               "test_functional": 94.0, "test_sweep": 73.0, "test_core": 71.0,
               "test_ring_energy": 65.0, "test_reference": 60.0}
