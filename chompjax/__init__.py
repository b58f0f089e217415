"""chompjax: JAX CHOMP planner for inserting elastic rings onto cylinders, and for plain
joint-goal motions of any URDF arm among primitives.

Public API (imported on first use, so ``import chompjax`` stays light)::

    robot = chompjax.load_robot("arm.urdf", arms={"arm": ("base_link", "tool0")})
    scene = chompjax.make_scene(boxes=[chompjax.Box([0.5, 0, 0.3], [0.1, 0.3, 0.02])])
    plan = chompjax.plan_motion(robot, "arm", scene, q_start, q_goal)

Importing chompjax switches on float64 (``jax_enable_x64``). It does not touch JAX's
persistent compilation cache: :func:`enable_compilation_cache` turns it on (the ``chompjax``
command does, in ``$CHOMPJAX_CACHE_DIR``, default ``~/.cache/chompjax/xla``), so a second
``chompjax plan`` or ``chompjax sweep`` starts without recompiling the step planner, and
keeps the largest programs exported beside it (:mod:`chompjax.exported`) so that it does not
trace them again either.
"""

import os

import jax

jax.config.update("jax_enable_x64", True)


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default
    ``$CHOMPJAX_CACHE_DIR``, else ``~/.cache/chompjax/xla``); returns the folder, or None
    when it is off (``CHOMPJAX_CACHE_DIR=""``, a cache the user chose already, or a
    read-only home).

    Not turned on by ``import chompjax``: a library should not change global JAX state.
    The exported programs of :mod:`chompjax.exported` are kept in ``path/exported``. The
    test suite turns it on in a fresh folder of its own. (With jax/jaxlib 0.10.2 a
    full pytest run crashed, SIGSEGV at the same test, both with a fresh cache, in
    ``deserialize_executable``, and without one, in ``backend_compile_and_load``: the
    cache was not the cause; dropping the compiled programs after each test module,
    ``tests/conftest.py``, avoids it.)
    """
    env = os.environ.get("CHOMPJAX_CACHE_DIR")
    if env == "" or jax.config.jax_compilation_cache_dir:
        return None
    path = path or env or os.path.join(os.path.expanduser("~"), ".cache", "chompjax", "xla")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:  # a read-only home: run without the cache
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    from chompjax import exported

    exported.set_store(os.path.join(path, "exported"))
    return path


__version__ = "0.1.0"

# public name -> defining module (explicit re-exports, resolved lazily by __getattr__)
_EXPORTS = {
    "load_robot": "chompjax.kinematics",
    "Robot": "chompjax.kinematics",
    "Holder": "chompjax.robots",
    "make_scene": "chompjax.collision_sdf",
    "Scene": "chompjax.collision_sdf",
    "Box": "chompjax.collision_sdf",
    "Cylinder": "chompjax.collision_sdf",
    "Sphere": "chompjax.collision_sdf",
    "HalfSpace": "chompjax.collision_sdf",
    "plan_motion": "chompjax.motion",
    "MotionPlan": "chompjax.motion",
    "MotionProblem": "chompjax.functional",
    "PairBlocks": "chompjax.pair_blocks",
    "retreat_configs": "chompjax.retreat",
    "SphereFitParams": "chompjax.spheres",
    "scene_from_moveit": "chompjax.moveit",
    "planning_scene_from_moveit": "chompjax.moveit",
    "srdf_allowed_collisions": "chompjax.moveit",
    "motion_request_from_moveit": "chompjax.moveit",
    "mujoco_check": "chompjax.verify",
    "ChompParams": "chompjax.functional",
    "Ring": "chompjax.ring_energy",
    "ring_deformation": "chompjax.ring_energy",
    "validate": "chompjax.physics",
    "refinement_check": "chompjax.physics",
    "ending_strain_floor": "chompjax.ending_floor",
    "eyelet_ending_floor": "chompjax.ending_floor",
    "start_candidates": "chompjax.start_pose",
    "load_scenario": "chompjax.scenario",
    "Planner": "chompjax.task",
    "exported_jit": "chompjax.exported",
}
__all__ = sorted(_EXPORTS) + ["__version__", "enable_compilation_cache"]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'chompjax' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
