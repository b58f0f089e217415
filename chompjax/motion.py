"""Plain joint-goal motion planning in a scene: multi-start covariant CHOMP.

:func:`plan_motion` poses a :class:`chompjax.functional.MotionProblem` (one arm, the scene,
the robot's other bodies as fixed spheres, the arm's self-collision pairs) and solves it
from several starts at once (one vmapped, jitted call):

* start 0 is CHOMP's straight joint line;
* odd starts add smooth noise ``N(0, sigma^2 A^-1)``-correlated along the path (the CHOMP
  paper's perturbation: ``A`` is the smoothness metric, so the noise vanishes at the fixed
  ends and is largest mid-path);
* even starts go through a via configuration (the straight line's midpoint plus noise,
  kept only when its collision spheres clear the scene), piecewise linear in joint space;
* starts 1, 4, 7, ... go through retreat configurations instead (the grasp frame backed
  out of the goal and the start along the approach axis or up, :mod:`chompjax.retreat`),
  the way a gripper leaves and enters a shelf.

The starts run in vmapped rounds; a round stops as soon as one start is collision-free
at 10x the waypoint resolution (:func:`chompjax.functional.solve_first`), and no later
round runs. Of the optimised starts, the one with the lowest objective among those
collision-free at 10x (spheres against the exact SDF) is returned; failing that, the
collision-free one at the waypoints; failing that, the one with the largest clearance.
Spheres that already touch the scene at the start or goal (valid on the meshes: the
spheres over-cover the links) are shrunk to clear there (``plan.shrunk_spheres``).
Velocities are checked against the URDF's ``<limit velocity>`` at the time step ``dt``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import functional as _functional
from chompjax import kinematics as _kinematics
from chompjax import robots as _robots
from chompjax import verify as _verify
from chompjax.kinematics import FIXED, ArmChain, sphere_centres
from chompjax.pair_blocks import pair_blocks
from chompjax.retreat import retreat_starts
from chompjax.verify import mujoco_check

__all__ = ["MotionPlan", "VelocityViolation", "combined_chain", "default_params",
           "initial_trajectories", "pad_scene", "plan_motion", "split_robot_state",
           "velocity_limits", "velocity_violations"]


#: interior waypoints of a motion per planned arm (:func:`default_params`)
N_PER_ARM = 24


#: plan_motion's stop for CHOMP smoothing OMPL's path clear on the meshes: |dU| < 1 % of U
#: per iteration (default_params' 1e-3 elsewhere). On the first 10 box and 10 table_pick
#: MotionBenchMaker Panda problems (1 s OMPL, ad hoc) at 1e-3 CHOMP ran to its 80
#: iterations on 7 (U still falling by 0.1 % an iteration, the path long clear); at 1e-2
#: on 2, a median 0.56 s against 0.86 s, every path clear on the meshes at 10x.
#: `bench_motion.py --mbm --methods ompl-start,ompl-start-1e-3`, all 7 families side by
#: side: 98 % at 0.76 s against 98 % at 0.91 s (docs/speed.md)
SMOOTH_REL_TOL = 1.0e-2


def default_params(arms: int = 1, **changes) -> Any:
    """ChompParams for joint-goal motions (a 7-DOF arm in clutter on a 2-core CPU): 24
    interior waypoints per arm (``arms`` of them) at dt = 0.1 s (a 2.5 s motion of one
    arm), the original CHOMP cost (eq. 16, linear inside obstacles) with a 5 cm margin, at
    most 80 iterations per start; ``changes`` override fields.

    Several arms get 24 waypoints each: their OMPL start moves one arm at a time
    (:func:`chompjax.ompl_seed.arm_by_arm`), with about as many vertices per arm as one
    arm's path; on MotionBenchMaker's Baxter shelves paths of 27-35 vertices at 24
    waypoints (spaced by length, corners cut) went 60-69 mm into a shelf, while 14 of 14
    were clear at 48."""
    if not (isinstance(arms, (int, np.integer)) and arms >= 1):
        raise ValueError(f"arms must be an integer >= 1, got {arms!r}")
    base = dict(n=N_PER_ARM * int(arms), dt=0.1, max_iters=80, min_iters=5, eta=1.0, w_c=1.0,
                w_s=1e-3, eps=0.05, d_clear=0.05, cost_form="original", max_step=0.15, rel_tol=1e-3)
    fields = {f.name for f in dataclasses.fields(_functional.ChompParams)}
    base.update(changes)
    unknown = sorted(set(base) - fields)
    if unknown:
        raise ValueError(f"unknown ChompParams fields {unknown}; allowed: {sorted(fields)}")
    return _functional.ChompParams(**base)


class VelocityViolation(NamedTuple):
    """A joint faster than its URDF limit: the first and the fastest offending segment
    (index t: from waypoint t to t + 1), its speed and the limit [rad/s or m/s]."""

    joint: str
    first_segment: int
    worst_segment: int
    speed: float
    limit: float


@dataclasses.dataclass(frozen=True)
class MotionPlan:
    """Result of :func:`plan_motion`.

    Attributes:
      trajectory: (n + 2, m) joint positions [rad], start and goal included, one every dt.
      collision_free: the trajectory is clear of the scene (and the fixed bodies and the
        robot itself) at every waypoint and at 10x resolution between them: on the URDF's
        meshes in MuJoCo with ``mesh_check`` (``mesh_free``), else by the spheres.
      min_clearance: smallest sphere clearance at the waypoints [m].
      fine_clearance: the same at 10x resolution [m].
      iterations: CHOMP iterations of the returned start.
      dt: time step [s]; joint_names: the arms' joints in the columns' order (the
        first arm's, then the next one's); arms: the planned arms.
      seed: which start won (0: the straight line; -1: OMPL's own path, returned by the
        mesh check when no optimised start is clear); seeds_run: how many starts were
        optimised (rounds stop at the first with a success); seeds_collision_free: how
        many of them ended collision-free (at 10x resolution).
      objective: U of the returned trajectory (eq. 4 with the terms used).
      velocity_ok: every joint within its URDF velocity limit at dt.
      velocity_violations: where not (:class:`VelocityViolation`, one per joint).
      min_duration: the shortest duration of the same path within the limits [s]
        (the trajectory's duration when they hold).
      results: the solver's batched result over all starts (leading axis = start).
      ignored_joints: the joints of ``joint_positions`` the robot does not have (sorted),
        as MoveIt ignores them.
      ompl_found: whether OMPL found the start it was asked for (None: not asked).
      shrunk_spheres: how many collision spheres touch the scene or the fixed bodies at
        the start or goal (valid there on the meshes: the spheres over-cover the links
        by a few mm) and were shrunk to clear them there by 1 mm for this plan.
      mesh_free: with ``mesh_check``, whether MuJoCo finds the trajectory
        clear of the scene and of the robot itself on the URDF's collision meshes at
        10x its waypoints (:func:`chompjax.verify.mujoco_check`); ``collision_free`` is
        then this verdict (None: not checked, ``collision_free`` is the spheres').
    """

    trajectory: np.ndarray
    collision_free: bool
    min_clearance: float
    fine_clearance: float
    iterations: int
    dt: float
    joint_names: tuple
    seed: int
    seeds_run: int
    seeds_collision_free: int
    objective: float
    velocity_ok: bool
    velocity_violations: tuple
    min_duration: float
    results: Any = dataclasses.field(repr=False, default=None)
    arms: tuple = ()
    ignored_joints: tuple = ()
    ompl_found: bool | None = None
    shrunk_spheres: int = 0
    mesh_free: bool | None = None

    @property
    def duration(self) -> float:
        """Duration of the trajectory [s]."""
        return (len(self.trajectory) - 1) * self.dt


# --------------------------------------------------------------------------------------
# Starts
# --------------------------------------------------------------------------------------
def correlated_noise(key: jax.Array, n: int, m: int, sigma: Any, count: int) -> jax.Array:
    """``count`` samples (count, n, m) of ``N(0, A^-1)`` noise scaled so that the largest
    per-waypoint standard deviation is ``sigma`` [rad]; A = tridiag(-1, 2, -1) is CHOMP's
    velocity metric (unit dt), so the noise is smooth and vanishes at the fixed ends."""
    a = np.asarray(_functional.metric_dense(n, "velocity"))
    chol = np.linalg.cholesky(a)                       # A = L L^T -> L^-T z ~ N(0, A^-1)
    cov_diag = np.diag(np.linalg.inv(a))
    scale = 1.0 / np.sqrt(cov_diag.max())
    z = jax.random.normal(key, (count, n, m))
    lt_inv = jnp.asarray(np.linalg.inv(chol.T) * scale)
    return jnp.einsum("ij,kjm->kim", lt_inv, z) * jnp.asarray(sigma)[..., None, None]


def via_trajectory(q_start, q_goal, q_via, n: int, t_via: float = 0.5) -> jax.Array:
    """n interior waypoints, piecewise linear in joint space through ``q_via`` at the
    fraction ``t_via`` of the motion (waypoint times equally spaced)."""
    s = jnp.arange(1, n + 1, dtype=q_start.dtype) / (n + 1)
    first = q_start + (s / t_via)[:, None] * (q_via - q_start)
    second = q_via + ((s - t_via) / (1.0 - t_via))[:, None] * (q_goal - q_via)
    return jnp.where((s < t_via)[:, None], first, second)


@functools.partial(jax.jit, static_argnames=("count",))
def _free_vias(chain: ArmChain, scene: sdf.Scene, q_mid, key, sigmas, margin, count: int):
    """``count`` via configurations: q_mid plus N(0, sigma^2) (sigma cycling through
    ``sigmas``), clipped to the joint limits, preferring those whose spheres clear the
    scene by ``margin`` (the clearest of 8 candidates per via)."""
    cand = 8
    k = len(sigmas)
    sig = jnp.asarray(sigmas)[jnp.arange(count) % k]
    z = jax.random.normal(key, (count, cand, q_mid.shape[0]))
    q = jnp.clip(q_mid + sig[:, None, None] * z, chain.lower, chain.upper)
    d = sdf.sphere_distance(scene, sphere_centres(chain, q), chain.sphere_radii)
    clear = jnp.min(d, axis=-1)                                       # (count, cand)
    ok = clear > margin
    # the first candidate that clears the margin (an unbiased draw), else the clearest one
    idx = jnp.where(ok.any(axis=1), jnp.argmax(ok, axis=1), jnp.argmax(clear, axis=1))
    return jnp.take_along_axis(q, idx[:, None, None], axis=1)[:, 0]


def initial_trajectories(chain: ArmChain, scene: sdf.Scene, q_start, q_goal, n: int,
                         seeds: int, key, sigma: float = 0.6, margin: float = 0.02):
    """The starts of :func:`plan_motion` (seeds, n, m): the straight line, then alternately
    A^-1-correlated perturbations of it (std up to ``sigma``, 2 sigma, ... cycling) [rad]
    and piecewise-linear paths through collision-free via configurations; all within the
    joint limits."""
    q_start = jnp.asarray(q_start)
    q_goal = jnp.asarray(q_goal)
    line = _functional.straight_line(q_start, q_goal, n)
    if seeds == 1:
        return line[None]
    k_noise, k_via = jax.random.split(key)
    n_noise = seeds // 2
    n_via = seeds - 1 - n_noise
    sig = sigma * (1.0 + (np.arange(n_noise) % 3)) / 2.0
    noisy = line[None] + correlated_noise(k_noise, n, line.shape[1], sig, n_noise)
    out = [line[None], noisy]
    if n_via:
        mid = 0.5 * (q_start + q_goal)
        vias = _free_vias(chain, scene, mid, k_via, (0.5 * sigma, sigma, 2.0 * sigma),
                          margin, n_via)
        out.append(jax.vmap(lambda v: via_trajectory(q_start, q_goal, v, n))(vias))
    xi = jnp.concatenate(out)
    # interleaved (line, noise, via, noise, via, ...): any prefix mixes both kinds
    noise_i, via_i = iter(range(1, 1 + n_noise)), iter(range(1 + n_noise, seeds))
    order = [0] + [next(noise_i) if i % 2 else next(via_i) for i in range(1, seeds)]
    return jnp.clip(xi[np.asarray(order)], chain.lower, chain.upper)


def _with_retreats(xi0: jax.Array, retreats: np.ndarray) -> jax.Array:
    """The starts ``xi0`` (S, n, m) with ``retreats`` (R, n, m) at the places 1, 4, 7, ...
    (the others keep their order; the last ones drop out, S stays)."""
    places = [1 + 3 * r for r in range(len(retreats)) if 1 + 3 * r < xi0.shape[0]]
    others = iter(xi0[1:])
    out = [xi0[0]] + [jnp.asarray(retreats[(k - 1) // 3], xi0.dtype) if k in places
                      else next(others) for k in range(1, xi0.shape[0])]
    return jnp.stack(out)


# --------------------------------------------------------------------------------------
# Scene padding (one compiled solver for scenes of similar size)
# --------------------------------------------------------------------------------------
FAR = 1.0e3  # [m] where padding primitives sit


def _bucket(count: int, multiple: int) -> int:
    return max(multiple, -(-count // multiple) * multiple) if count else 0


def pad_scene(scene: sdf.Scene, multiple: int = 4, counts: tuple | None = None) -> sdf.Scene:
    """The scene with each primitive count rounded up to a multiple of ``multiple`` (or
    raised to ``counts = (boxes, cylinders, spheres)``) by tiny primitives FAR away (they
    change no distance below FAR [m]), so that scenes of similar size share one compiled
    solver. Half-spaces are not padded."""

    def pad(arr, target, fill):
        extra = target - arr.shape[0]
        if extra <= 0:
            return arr
        return jnp.concatenate([arr, jnp.broadcast_to(jnp.asarray(fill, arr.dtype),
                                                      (extra, *arr.shape[1:]))])

    nb = _bucket(scene.box_centres.shape[0], multiple)
    nc = _bucket(scene.cylinder_radii.shape[0], multiple)
    ns = _bucket(scene.sphere_radii.shape[0], multiple)
    if counts is not None:
        nb, nc, ns = (max(a, int(b)) for a, b in zip((nb, nc, ns), counts))
    far = [FAR, FAR, FAR]
    return dataclasses.replace(
        scene,
        box_centres=pad(scene.box_centres, nb, far),
        box_rotations=pad(scene.box_rotations, nb, np.eye(3)),
        box_half_extents=pad(scene.box_half_extents, nb, [1e-3] * 3),
        cylinder_centres=pad(scene.cylinder_centres, nc, far),
        cylinder_axes=pad(scene.cylinder_axes, nc, [0.0, 0.0, 1.0]),
        cylinder_radii=pad(scene.cylinder_radii, nc, 1e-3),
        cylinder_heights=pad(scene.cylinder_heights, nc, 1e-3),
        sphere_centres=pad(scene.sphere_centres, ns, far),
        sphere_radii=pad(scene.sphere_radii, ns, 1e-3),
    )


# --------------------------------------------------------------------------------------
# Velocity limits
# --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def _urdf_velocity_limits(urdf_path: str) -> dict:
    with open(urdf_path, encoding="utf-8") as f:
        return _robots.joint_velocity_limits(f.read())


def velocity_limits(robot, arm) -> np.ndarray:
    """The URDF velocity limits (m,) [rad/s or m/s] of an arm's joints (or of several
    arms', concatenated); inf where the URDF has none."""
    lim = _urdf_velocity_limits(robot.urdf_path)
    names = [j for a in _arm_names(robot, arm) for j in robot.joint_names(a)]
    return np.array([lim.get(j, np.inf) for j in names])


def velocity_violations(traj: np.ndarray, dt: float, limits: np.ndarray,
                        names: tuple) -> tuple[tuple, float]:
    """Joints whose speed ``|q_{t+1} - q_t| / dt`` exceeds ``limits`` somewhere, and the
    shortest duration of the same path within all limits [s]."""
    speed = np.abs(np.diff(np.asarray(traj), axis=0)) / dt               # (T - 1, m)
    ratio = np.max(speed / limits[None], axis=0)                          # (m,)
    out = []
    for j in np.flatnonzero(ratio > 1.0):
        bad = np.flatnonzero(speed[:, j] > limits[j])
        w = int(np.argmax(speed[:, j]))
        out.append(VelocityViolation(names[j], int(bad[0]), w, float(speed[w, j]),
                                     float(limits[j])))
    duration = (len(traj) - 1) * dt
    return tuple(out), duration * max(1.0, float(np.max(ratio, initial=0.0)))


# --------------------------------------------------------------------------------------
# The plan
# --------------------------------------------------------------------------------------
def _arm_names(robot, arm) -> tuple:
    """``arm`` as a tuple of distinct arm names of ``robot`` (a name or a sequence)."""
    arms = (arm,) if isinstance(arm, str) else tuple(arm) if isinstance(arm, (tuple, list)) \
        else None
    if not arms or not all(isinstance(a, str) for a in arms):
        raise ValueError(f"arm must be an arm name or a tuple of them (robot {robot.name!r} "
                         f"has {sorted(robot.arms)}), got {arm!r}")
    if len(set(arms)) != len(arms):
        raise ValueError(f"arm names must be distinct, got {arms!r}")
    for a in arms:
        robot.chain(a)  # unknown arm -> ValueError
    return arms


def _check_q(names: tuple, lo, hi, q, name: str, arm) -> np.ndarray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (len(names),):
        raise ValueError(f"{name} must have shape ({len(names)},) for arm {arm!r} (joints "
                         f"{list(names)}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    for j, (v, a, b) in enumerate(zip(arr, lo, hi)):
        if not (a - 1e-9 <= v <= b + 1e-9):
            raise ValueError(f"{name}[{j}] ({names[j]}) = {v:.6g} is outside its limits "
                             f"[{a:.6g}, {b:.6g}]")
    return arr


def combined_chain(robot, arms: tuple) -> tuple[ArmChain, tuple, tuple]:
    """Several arms of ``robot`` as one branched :class:`ArmChain` (each arm's elements
    hang from the first arm's base, its joints and spheres follow the previous arm's),
    with its joint names and the body of each sphere. One arm: its own chain."""
    chains = [robot.chain(a) for a in arms]
    names = tuple(j for a in arms for j in robot.joint_names(a))
    bodies = tuple(b for a in arms for b in robot.sphere_bodies.get(a, ()))
    if len(chains) == 1:
        return chains[0], names, bodies
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = np.asarray(chains[0].base_rot), np.asarray(chains[0].base_pos)
    rot0, pos0, parent, jtype, qidx, link = [], [], [], [], [], []
    e0 = m0 = 0
    for c in chains:
        own = np.eye(4)
        own[:3, :3], own[:3, 3] = np.asarray(c.base_rot), np.asarray(c.base_pos)
        rel = np.linalg.inv(base) @ own          # this arm's base in the first arm's
        r0, p0 = np.array(c.rot0), np.array(c.pos0)
        r0[0], p0[0] = rel[:3, :3] @ r0[0], rel[:3, :3] @ p0[0] + rel[:3, 3]
        rot0.append(r0)
        pos0.append(p0)
        parent += [-1] + [e0 + e for e in range(len(c.jtype) - 1)]
        jtype += list(c.jtype)
        qidx += [q if q < 0 else q + m0 for q in c.qidx]
        link += [e + e0 for e in c.sphere_link]
        e0 += len(c.jtype)
        m0 += c.n_joints
    cat = lambda f: jnp.concatenate([jnp.asarray(getattr(c, f)) for c in chains])
    chain = ArmChain(
        base_rot=chains[0].base_rot, base_pos=chains[0].base_pos,
        rot0=jnp.asarray(np.concatenate(rot0)), pos0=jnp.asarray(np.concatenate(pos0)),
        axis=cat("axis"), jpos=cat("jpos"), lower=cat("lower"), upper=cat("upper"),
        sphere_centres=cat("sphere_centres"), sphere_radii=cat("sphere_radii"),
        jtype=tuple(jtype), qidx=tuple(qidx), sphere_link=tuple(link),
        grasp_link=chains[0].grasp_link, parent=tuple(parent))
    return chain, names, bodies


def _arm_q(robot, arms: tuple, q) -> list:
    """A combined configuration split into the arms' parts."""
    out, k = [], 0
    for a in arms:
        m = len(robot.joint_names(a))
        out.append(q[..., k : k + m])
        k += m
    return out


def _other_arm_spheres(robot, arms: tuple, joint_positions: dict) -> tuple:
    """World spheres (centres (F, 3), radii (F,)) of the arms not planned, at
    ``joint_positions`` (joints not given at 0, within their limits)."""
    cs, rs = [np.zeros((0, 3))], [np.zeros((0,))]
    for a in robot.arms:
        if a in arms:
            continue
        lo, hi = robot.joint_limits(a)
        q = np.clip([joint_positions.get(j, 0.0) for j in robot.joint_names(a)], lo, hi)
        c = robot.chain(a)
        cs.append(np.asarray(sphere_centres(c, jnp.asarray(q))))
        rs.append(np.asarray(c.sphere_radii))
    return np.concatenate(cs), np.concatenate(rs)


def _fixed_spheres(robot, chain: ArmChain, qs, extra=None) -> tuple[np.ndarray, np.ndarray]:
    """The robot's fixed-body spheres (and ``extra`` ones: (centres, radii)) that clear the
    arm's spheres at the start and goal (those touching there are the bodies the arm is
    mounted on, not obstacles; they are moved FAR away rather than removed, so the count
    stays the same)."""
    fc = np.asarray(robot.fixed_sphere_centres, dtype=np.float64).reshape(-1, 3)
    fr = np.asarray(robot.fixed_sphere_radii, dtype=np.float64).reshape(-1)
    if extra is not None:
        fc, fr = np.concatenate([fc, extra[0]]), np.concatenate([fr, extra[1]])
    if len(fr) == 0:
        return fc, fr
    keep = np.ones(len(fr), bool)
    for q in qs:
        c = np.asarray(sphere_centres(chain, jnp.asarray(q)))
        r = np.asarray(chain.sphere_radii)
        gap = np.linalg.norm(c[:, None] - fc[None], axis=-1) - r[:, None] - fr[None]
        keep &= gap.min(axis=0) > 0.0
    # dropped spheres move FAR away (a fixed count: one compiled solver per robot)
    return np.where(keep[:, None], fc, FAR), np.where(keep, fr, 1e-3)


def _drop_touching(pairs: np.ndarray, chain: ArmChain, qs) -> np.ndarray:
    """``pairs`` (P, 2) without those whose spheres touch at any configuration of ``qs``
    (the start and goal: close by design); they repeat a kept pair, so P stays fixed."""
    if len(pairs) == 0:
        return pairs.astype(np.int32).reshape(0, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    r = np.asarray(chain.sphere_radii)
    keep = np.ones(len(i), bool)
    for q in qs:
        c = np.asarray(sphere_centres(chain, jnp.asarray(q)))
        keep &= np.linalg.norm(c[i] - c[j], axis=1) - r[i] - r[j] > 0.0
    if not keep.any():
        return np.zeros((0, 2), dtype=np.int32)
    first = np.flatnonzero(keep)[0]
    i, j = np.where(keep, i, i[first]), np.where(keep, j, j[first])
    return np.stack([i, j], axis=1).astype(np.int32)


def default_self_pairs(chain: ArmChain, qs, min_joints: int = 2) -> np.ndarray:
    """Self-collision sphere pairs (P, 2) of an arm when the robot defines none: spheres on
    links with at least ``min_joints`` movable joints between them, except pairs that
    already touch at any configuration of ``qs`` (the start and goal: such links are
    close by design, like MoveIt's "Default" allowed collisions). Those are replaced by
    repeats of a kept pair, so P depends only on the chain (one compiled solver)."""
    link = np.asarray(chain.sphere_link, dtype=int)
    moving = np.cumsum([t != 2 for t in chain.jtype])              # joints up to element e
    i, j = np.triu_indices(len(link), 1)
    sep = np.abs(moving[link[i]] - moving[link[j]])
    i, j = i[sep >= min_joints], j[sep >= min_joints]
    return _drop_touching(np.stack([i, j], axis=1), chain, qs)


def _acm_pairs(robot, arm: str, allowed: frozenset) -> np.ndarray:
    """Sphere pairs (P, 2) of one arm that may collide under an allowed-collision matrix:
    not of one rigid group or of adjacent ones (joined by one joint), and not of a link
    pair the matrix allows."""
    c = robot.chain(arm)
    bodies = np.asarray(robot.sphere_bodies[arm])
    group = np.cumsum([t != FIXED for t in c.jtype])[np.asarray(c.sphere_link, int)]
    i, j = np.triu_indices(len(bodies), k=1)
    keep = np.abs(group[i] - group[j]) > 1
    i, j = i[keep], j[keep]
    sel = np.array([frozenset((a, b)) not in allowed for a, b in zip(bodies[i], bodies[j])],
                   bool)
    return np.stack([i[sel], j[sel]], axis=1) if len(i) else np.zeros((0, 2), int)


def _cross_pairs(robot, arms: tuple, allowed: frozenset) -> np.ndarray:
    """Sphere pairs (P, 2) between different arms (indices in the combined chain), except
    link pairs the matrix ``allowed`` allows."""
    sizes = [len(robot.chain(a).sphere_radii) for a in arms]
    start = np.concatenate([[0], np.cumsum(sizes)])
    bodies = [np.asarray(robot.sphere_bodies[a]) for a in arms]
    out = [np.zeros((0, 2), int)]
    for k in range(len(arms)):
        for m in range(k + 1, len(arms)):
            i, j = np.meshgrid(np.arange(sizes[k]), np.arange(sizes[m]), indexing="ij")
            i, j = i.ravel(), j.ravel()
            if allowed:
                sel = np.array([frozenset((a, b)) not in allowed
                                for a, b in zip(bodies[k][i], bodies[m][j])], bool)
                i, j = i[sel], j[sel]
            out.append(np.stack([i + start[k], j + start[m]], axis=1))
    return np.concatenate(out)


def _allowed_set(allowed) -> frozenset:
    if allowed is None:
        return frozenset()
    if isinstance(allowed, (str, bytes)):
        raise ValueError(f"allowed_collision must be link-name pairs, got {allowed!r}")
    out = set()
    for p in allowed:
        pair = tuple(p) if isinstance(p, (tuple, list, set, frozenset)) else None
        if pair is None or len(pair) not in (1, 2) or not all(isinstance(x, str) for x in pair):
            raise ValueError(f"allowed_collision must hold pairs of link names, got {p!r}")
        out.add(frozenset(pair))
    return frozenset(out)


def _self_pairs(robot, arm, chain: ArmChain, qs, allowed=None) -> np.ndarray:
    """Self-collision pairs of the arm (or arms, in the combined chain): the robot's own
    (``robot.self_pairs(arm)``, where it provides them; else :func:`default_self_pairs`),
    or, with an allowed-collision matrix ``allowed`` (link pairs), those it does not
    allow; between two planned arms every sphere pair the matrix does not allow. Pairs
    from a matrix, or of several arms, that touch at the start or goal are dropped."""
    arms = (arm,) if isinstance(arm, str) else tuple(arm)
    fn = getattr(robot, "self_pairs", None)
    if len(arms) == 1 and allowed is None:
        if fn is None:
            return default_self_pairs(chain, qs)
        return np.asarray(fn(arm if isinstance(arm, str) else arms[0]),
                          dtype=np.int32).reshape(-1, 2)
    own, from_matrix, k0 = [], [], 0
    for a in arms:
        if allowed is not None:
            from_matrix.append(_acm_pairs(robot, a, allowed) + k0)
        elif fn is not None:
            own.append(np.asarray(fn(a), dtype=int).reshape(-1, 2) + k0)
        else:  # no pairs of its own: those of links not in one or adjacent rigid groups
            from_matrix.append(_acm_pairs(robot, a, frozenset()) + k0)
        k0 += len(robot.chain(a).sphere_radii)
    from_matrix.append(_cross_pairs(robot, arms, allowed or frozenset()))
    # several arms: an arm's own pairs touching at the start or goal go too (the other
    # arm's start is not the configuration its own pairs were chosen for)
    return _drop_touching(np.concatenate(own + from_matrix), chain, qs)


# --------------------------------------------------------------------------------------
# Checks at 10x resolution
# --------------------------------------------------------------------------------------
@functools.partial(jax.jit, static_argnames=("factor",))
def fine_clearance(chain: ArmChain, scene: sdf.Scene, traj: jax.Array,
                   factor: int = 10) -> jax.Array:
    """Smallest sphere clearance [m] to the scene along ``traj`` (..., T, m) resampled
    linearly at ``factor`` x the resolution (the waypoints included)."""
    s = jnp.arange(factor, dtype=traj.dtype) / factor
    a, b = traj[..., :-1, None, :], traj[..., 1:, None, :]
    q = (a + s[:, None] * (b - a)).reshape(*traj.shape[:-2], -1, traj.shape[-1])
    q = jnp.concatenate([q, traj[..., -1:, :]], axis=-2)
    d = sdf.sphere_distance(scene, sphere_centres(chain, q), chain.sphere_radii)
    return jnp.min(d, axis=(-2, -1))


@functools.partial(jax.jit, static_argnames=("factor",))
def fine_problem_clearance(problem, traj: jax.Array, factor: int = 10) -> jax.Array:
    """Smallest sphere clearance [m] along ``traj`` (S, T, m) at ``factor`` x the
    resolution to everything the problem's spheres may hit (scene, fixed bodies, self
    pairs: :func:`chompjax.functional.body_clearance`); one offset at a time, so memory
    stays that of one pass over the waypoints."""
    last = jnp.min(_functional.body_clearance(problem, traj[:, -1]), axis=-1)

    def one(s):
        q = traj[:, :-1] + s * (traj[:, 1:] - traj[:, :-1])
        return jnp.min(_functional.body_clearance(problem, q), axis=(-2, -1))

    per = jax.lax.map(one, jnp.arange(factor, dtype=traj.dtype) / factor)   # (factor, S)
    return jnp.minimum(jnp.min(per, axis=0), last)


@jax.jit
def _batch_init(problem, params, terms, xi0):
    return jax.vmap(lambda xi: _functional.solve_init(problem, params, terms, xi))(xi0)


@jax.jit
def _batch_first(problem, params, terms, states, skip):
    """:func:`chompjax.functional.solve_first` and the batch's results."""
    states = _functional.solve_first(problem, params, terms, states, skip)
    result = jax.vmap(lambda st: _functional.solve_result(problem, params, terms, st))(states)
    return states, result


def _solve_round(problem, params, terms, xi0, fine_problem):
    """One vmapped round from the starts ``xi0`` (B, n, m): iterated until a start's best
    iterate is collision-free at 10x resolution (against everything in ``fine_problem``,
    the problem in float64), or all are done; its results and fine clearances."""
    states = _batch_init(problem, params, terms, xi0)
    skip = np.zeros(xi0.shape[0], bool)
    while True:
        states, res = _batch_first(problem, params, terms, states, jnp.asarray(skip))
        fine = np.asarray(fine_problem_clearance(
            fine_problem, jnp.asarray(res.trajectory, jnp.float64)))
        done = np.asarray(states.done)
        if np.any(np.asarray(res.collision_free) & (fine > 0.0)) or done.all():
            return res, fine
        skip |= np.asarray(states.converged) & np.asarray(states.found)


def _solve_rounds(problem, params, terms, xi0, batch: int, fine_problem, check=None):
    """Solve the starts ``xi0`` (S, n, m) in rounds of ``batch`` (:func:`_solve_round`)
    until a round has a start collision-free at 10x resolution (with ``check``, the mesh
    check of a trajectory: one it finds clear, :func:`_first_clear`); returns the batched
    results of the rounds run (stacked), their fine clearances (float64) and the index
    of the first start the check found clear (None: none, or no check)."""
    out, fine, clear = [], [], None
    for r0 in range(0, xi0.shape[0], batch):
        res, f = _solve_round(problem, params, terms, xi0[r0 : r0 + batch], fine_problem)
        out.append(res)
        fine.append(f)
        if check is not None:
            k = _first_clear(res, f, check)
            if k is not None:
                clear = r0 + k
                break
        elif np.any(np.asarray(res.collision_free) & (f > 0.0)):
            break
    res = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *out)
    return res, np.concatenate(fine), clear


def _first_clear(res, fine, check) -> int | None:
    """The first start of a round, in :func:`_mesh_order`, whose trajectory ``check``
    finds clear on the meshes (None: none)."""
    trajs = np.asarray(res.trajectory, dtype=np.float64)
    for i in _mesh_order(np.asarray(res.collision_free), fine, np.asarray(res.objective)):
        if check(trajs[i]).collision_free:
            return i
    return None


def _mesh_order(free: np.ndarray, fine: np.ndarray, objective: np.ndarray) -> list:
    """The starts in the order their trajectories go to the mesh check: those the spheres
    call free at 10x by objective, then the rest by fine clearance (the least deep
    first)."""
    ok = free & (fine > 0.0)
    first = np.flatnonzero(ok)[np.argsort(objective[ok], kind="stable")]
    rest = np.flatnonzero(~ok)[np.argsort(-fine[~ok], kind="stable")]
    return [int(i) for i in np.concatenate([first, rest])]


def _select(free: np.ndarray, fine: np.ndarray, objective: np.ndarray,
            clearance: np.ndarray) -> int:
    for ok in (free & (fine > 0.0), free):
        if ok.any():
            return int(np.flatnonzero(ok)[np.argmin(objective[ok])])
    return int(np.argmax(clearance))


def _joint_positions(joint_positions) -> dict:
    if joint_positions is None:
        return {}
    if not isinstance(joint_positions, Mapping):
        raise ValueError(f"joint_positions must be a mapping joint name -> position, got "
                         f"{type(joint_positions).__name__}")
    out = {}
    for k, v in joint_positions.items():
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"joint_positions[{k!r}] must be a number, got {v!r}") from None
        if not np.isfinite(x):
            raise ValueError(f"joint_positions[{k!r}] must be finite, got {v!r}")
        out[str(k)] = x
    return out


def split_robot_state(robot, joint_positions) -> tuple[dict, tuple]:
    """A robot state (joint name -> position [rad or m], e.g. a MoveIt ``start_state``)
    split as MoveIt applies it: ``(known, ignored)``, the joints the robot's URDF has
    (name -> position) and the names it does not have (sorted; a request's ``head_pan``
    or finger joints on a URDF without them)."""
    jp = _joint_positions(joint_positions)
    model = robot.mj_model()
    known = {model.joint(i).name for i in range(model.njnt)}
    return ({j: v for j, v in jp.items() if j in known},
            tuple(sorted(j for j in jp if j not in known)))


def robot_at(robot, joint_positions) -> Any:
    """The robot with its joints outside every arm at ``joint_positions`` (name ->
    position [rad or m]; arm joints in it, and joints the robot does not have, are
    ignored): reloaded when a value differs from ``robot.fixed_joints`` (or 0) (see
    :func:`chompjax.kinematics.with_fixed_joints`)."""
    jp, _ = split_robot_state(robot, joint_positions)
    arm_joints = {j for a in robot.arms for j in robot.joint_names(a)}
    return _kinematics.with_fixed_joints(robot, {j: v for j, v in jp.items()
                                                 if j not in arm_joints})


def plan_motion(robot, arm, scene: sdf.Scene, q_start, q_goal, *, params=None,
                seeds: int = 16, key=None, terms: tuple = (), sigma: float = 0.6,
                batch: int | None = 4, dtype=jnp.float32, allowed_collision=None,
                joint_positions=None, ompl_time: float = 0.0,
                retreats: int = 4, mesh_check: bool | None = None,
                smooth_rel_tol: float = SMOOTH_REL_TOL) -> MotionPlan:
    """Plan a collision-free joint motion of one arm, or of several arms at once, from
    ``q_start`` to ``q_goal``.

    Covariant CHOMP (eq. 2) on ``U = w_c F_obs + w_s F_smooth + sum_k w_k F_k`` (eq. 4 with
    F_obs of eq. 15 and the extra ``terms``), from up to ``seeds`` starts (see the module
    docstring), vmapped in rounds of ``batch`` starts: a round runs only when no start of
    the rounds before it ended collision-free at 10x resolution (restarts on failure, as
    MoveIt's CHOMP recovers; ``batch=None`` runs all starts in one call, the better choice
    on a GPU). Of the starts run, the best collision-free one is returned.

    Several arms (``arm=("left", "right")``, MoveIt's ``both_arms`` group) are planned as
    one chain (:func:`combined_chain`) over their concatenated joints, with every sphere
    pair between two arms in the obstacle term (arm-arm collision) and in the check.

    Args:
      robot: a :class:`chompjax.kinematics.Robot` (:func:`chompjax.load_robot`).
      arm: one of ``robot.arms``, or a tuple of them.
      scene: obstacles in the robot's root frame (:func:`chompjax.make_scene`,
        :func:`chompjax.scene_from_moveit`).
      q_start, q_goal: (m,) joint positions [rad] within the joint limits (several arms:
        the first arm's joints, then the next one's, as ``plan.joint_names``).
      params: :class:`chompjax.functional.ChompParams` (default :func:`default_params`
        for the number of arms); ``params.n`` waypoints one ``params.dt`` apart [s].
      seeds: number of starts (>= 1; 1 is plain CHOMP from the straight line).
      key: ``jax.random.PRNGKey`` for the perturbed starts (default PRNGKey(0)).
      terms: extra cost terms (pytree dataclasses with a ``weight``, see functional).
      sigma: perturbation scale of the starts [rad].
      batch: starts per vmapped round (None: all at once).
      dtype: floating type of the optimisation (float32: about 2.4x faster on a CPU than
        float64, same trajectories to ~1e-6 rad); clearances of the returned trajectories
        are recomputed in float64.
      allowed_collision: link pairs allowed to touch (MoveIt's allowed-collision matrix,
        :attr:`chompjax.moveit.MoveItScene.allowed_collision`): the self-collision pairs
        are then every sphere pair of links neither in one rigid group, nor adjacent, nor
        allowed (instead of ``robot.self_pairs``), less those touching at the start or goal.
      joint_positions: joint name -> position [rad or m] (a MoveIt robot state,
        :attr:`chompjax.moveit.MoveItScene.joint_positions`): the joints outside the
        planned arms are set there (instead of ``robot.fixed_joints`` or 0; the robot is
        reloaded when they change), and the arms not planned become obstacles at their
        positions in it. The planned arms' joints in it are ignored, and so are joints
        the robot does not have (a MoveIt request's ``head_pan`` or finger joints):
        those are listed in ``plan.ignored_joints``.
      ompl_time: when > 0, a budget [s] for OMPL's RRT-Connect on the URDF's collision
        meshes (:func:`chompjax.ompl_seed.ompl_start` with
        :func:`chompjax.verify.state_validity`, shortcut): its path, when found, is start
        0 (in place of the straight line), as MoveIt's CHOMP adapter seeds CHOMP with an
        OMPL plan. Several arms: OMPL moves one arm at a time, ``ompl_time`` each
        (:func:`chompjax.ompl_seed.arm_by_arm`). Needs the ``motion`` extra (``ompl``).
      retreats: how many of the starts go through retreat configurations (the grasp
        frame backed out of the goal, and of the start, along the approach axis or up:
        :func:`chompjax.retreat.retreat_starts`; one arm only; 0: none). They take the
        places 1, 4, 7, ... of the starts.
      mesh_check: (default: when ``allowed_collision`` is given, which says which of
        the meshes' self contacts count) the verdict is MuJoCo's on the URDF's collision
        meshes at 10x
        (:func:`chompjax.verify.mujoco_check`, the scene, the robot's own links with
        ``allowed_collision``), not the spheres' (which over-cover the links by a few
        mm): a round of starts ends the search when the meshes find one of its
        trajectories clear (those the spheres call free first, by objective, then the
        rest by sphere clearance). When OMPL's own path (with ``ompl_time``) is clear
        on the meshes, CHOMP optimises that start alone and the path is returned where
        CHOMP's trajectory is not clear (MoveIt's CHOMP adapter keeps OMPL's plan; on
        MotionBenchMaker's Baxter both-arm shelves a round of 4 starts of 14 joints took
        20 s, and 4 rounds found none clear where OMPL's path was). False: the spheres'
        verdict alone (no MuJoCo).
      smooth_rel_tol: when CHOMP optimises OMPL's path alone (above), it stops once that
        path is collision-free and U changes by less than this fraction per iteration
        (at least ``params.rel_tol``): the path is feasible already and CHOMP smooths it.

    Returns:
      :class:`MotionPlan`.

    Raises:
      ValueError: unknown arm, q of the wrong shape, non-finite or outside the limits,
        seeds < 1 or batch < 1, a scene that is not a Scene, malformed allowed pairs, a
        value outside its joint's limits in ``joint_positions``; with the mesh check, a
        start or goal already in contact on the meshes.
    """
    arms = _arm_names(robot, arm)
    ignored: tuple = ()
    if joint_positions is not None:
        joint_positions, ignored = split_robot_state(robot, joint_positions)
        robot = robot_at(robot, joint_positions)
    allowed = None if allowed_collision is None else _allowed_set(allowed_collision)
    chain, names, _ = combined_chain(robot, arms)
    label = arms[0] if len(arms) == 1 else arms
    lo, hi = np.asarray(chain.lower), np.asarray(chain.upper)
    qa = _check_q(names, lo, hi, q_start, "q_start", label)
    qb = _check_q(names, lo, hi, q_goal, "q_goal", label)
    _check_motion_args(scene, seeds, ompl_time, sigma, batch, retreats, smooth_rel_tol)
    meshes = bool(mesh_check or (mesh_check is None and allowed is not None))
    if meshes:      # before anything is built or compiled
        _check_ends_clear(robot, arms, scene, qa, qb, joint_positions, allowed)
    params = default_params(len(arms)) if params is None else params
    key = jax.random.PRNGKey(0) if key is None else key
    padded = pad_scene(scene)
    problem64, terms, shrunk = _motion_problem(robot, arms, chain, padded, qa, qb, params,
                                               tuple(terms), dtype, allowed, joint_positions)
    chain = problem64.chain
    ompl_found, path = None, None
    if ompl_time > 0:
        path = _ompl_path(robot, arms, scene, chain, qa, qb, params.n, ompl_time, key,
                          joint_positions, allowed)
        ompl_found = path is not None
    problem = _functional.cast_floats(problem64, dtype)
    check = None
    if meshes:
        def check(traj):   # the path as returned: exactly the given ends
            traj = np.vstack([qa, np.asarray(traj, np.float64)[1:-1], qb])
            return mujoco_check(robot, arms if len(arms) > 1 else arms[0], scene, traj,
                                factor=10, joint_positions=joint_positions,
                                allowed_collision=allowed)
    path_clear = (check is not None and path is not None
                  and check(_with_ends(path, qa, qb)).collision_free)
    solve_params = params
    if path_clear:     # MoveIt's CHOMP adapter: optimise OMPL's path, else keep it
        xi0, size = jnp.asarray(path)[None], 1
        solve_params = dataclasses.replace(
            params, rel_tol=max(float(params.rel_tol), float(smooth_rel_tol)))
    else:
        xi0 = _starts(robot, arms, chain, padded, qa, qb, params, seeds, key, sigma,
                      retreats, path)
        size = int(seeds) if batch is None else int(batch)
    res, fine, clear = _solve_rounds(problem, solve_params, terms, xi0.astype(dtype), size,
                                     problem64, check)
    plan = _motion_plan(robot, arms, names, res, fine, qa, qb, float(params.dt), ignored,
                        ompl_found, pick=clear)
    if check is not None:
        plan = _mesh_verdict(robot, plan, clear, path if path_clear else None, problem64,
                             params, terms)
    return dataclasses.replace(plan, shrunk_spheres=shrunk)


def _check_ends_clear(robot, arms, scene, qa, qb, joint_positions, allowed) -> None:
    """A ValueError naming the end (start or goal) in contact on the URDF's meshes and the
    bodies in contact: no path from or to it is collision-free there (MoveIt refuses such
    a request: START_STATE_IN_COLLISION, GOAL_IN_COLLISION). Three goals of MotionBenchMaker's
    Baxter bookshelf_tall_both_arms_hard hold a finger box 6-18 mm inside a shelf."""
    for name, q in (("q_start", qa), ("q_goal", qb)):
        chk = _verify.mujoco_check(robot, arms if len(arms) > 1 else arms[0], scene,
                                   np.stack([q, q]), factor=1,
                                   joint_positions=joint_positions, allowed_collision=allowed)
        if not chk.collision_free:
            raise ValueError(f"{name} is in contact on the URDF's collision meshes (bodies "
                             f"{', '.join(chk.bodies)}; {chk.deepest * 1e3:.1f} mm deep): no "
                             f"path from or to it can be collision-free")


def _starts(robot, arms, chain, padded, qa, qb, params, seeds, key, sigma, retreats,
            path) -> jax.Array:
    """plan_motion's starts (S, n, m) [rad]: :func:`initial_trajectories`, the retreat
    starts in places 1, 4, 7, ... (one arm) and OMPL's ``path`` (or None) as start 0."""
    xi0 = initial_trajectories(chain, padded, qa, qb, params.n, int(seeds), key, sigma=sigma,
                               margin=float(np.max(params.eps)))
    if len(arms) == 1 and retreats:
        xi0 = _with_retreats(xi0, retreat_starts(chain, padded, qa, qb, robot.approach_axis,
                                                 params.n, int(retreats), key))
    return xi0 if path is None else xi0.at[0].set(jnp.asarray(path, xi0.dtype))


def _with_ends(path, qa, qb) -> np.ndarray:
    """Interior waypoints (n, m) with the ends ``qa``, ``qb`` (n + 2, m) [rad]."""
    return np.vstack([qa, np.asarray(path, np.float64), qb])


def _mesh_verdict(robot, plan: MotionPlan, clear, path, problem64, params,
                  terms) -> MotionPlan:
    """The plan's verdict from the URDF's meshes (MuJoCo at 10x): true when a start's
    trajectory was found clear (``clear``, its index: ``plan`` is that start's); else
    OMPL's own shortcut path (``path``, interior waypoints the meshes found clear, or
    None) as the plan (seed -1, no iterations: MoveIt keeps OMPL's path when CHOMP fails
    to improve it); else ``plan`` with the verdict false."""
    if clear is not None:
        return dataclasses.replace(plan, collision_free=True, mesh_free=True)
    if path is not None:
        traj = _with_ends(path, plan.trajectory[0], plan.trajectory[-1])
        return _ompl_plan(robot, plan, traj, problem64, params, terms)
    return dataclasses.replace(plan, collision_free=False, mesh_free=False)


# one program (op by op, the 14-joint objective took 11.6 s: hundreds of small compiles)
_objective = jax.jit(_functional.objective)


def _ompl_plan(robot, plan: MotionPlan, traj, problem64, params, terms) -> MotionPlan:
    """``plan`` with OMPL's path ``traj`` (n + 2, m) [rad] in place of the optimised one:
    its objective and sphere clearances (float64), its velocity check."""
    xi = jnp.asarray(traj[1:-1])
    costs = _objective(problem64, params, xi, terms)
    fine = float(np.asarray(fine_problem_clearance(problem64, jnp.asarray(traj)[None]))[0])
    viol, min_dur = velocity_violations(traj, plan.dt, velocity_limits(robot, plan.arms),
                                        plan.joint_names)
    return dataclasses.replace(
        plan, trajectory=traj, collision_free=True, mesh_free=True, seed=-1, iterations=0,
        objective=float(costs.objective), min_clearance=float(costs.min_clearance),
        fine_clearance=fine, velocity_ok=not viol, velocity_violations=viol,
        min_duration=min_dur)


def _check_motion_args(scene, seeds, ompl_time, sigma, batch, retreats=0,
                       smooth_rel_tol=0.0) -> None:
    """:func:`plan_motion`'s argument checks (a ValueError naming the bad value)."""
    if not isinstance(scene, sdf.Scene):
        raise ValueError(f"scene must be a chompjax Scene (make_scene, scene_from_moveit), "
                         f"got {type(scene).__name__}")
    if not (isinstance(seeds, (int, np.integer)) and seeds >= 1):
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    if not (np.isfinite(ompl_time) and ompl_time >= 0):
        raise ValueError(f"ompl_time must be >= 0 [s], got {ompl_time!r}")
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be finite and > 0 [rad], got {sigma!r}")
    if batch is not None and not (isinstance(batch, (int, np.integer)) and batch >= 1):
        raise ValueError(f"batch must be None or an integer >= 1, got {batch!r}")
    if not (isinstance(retreats, (int, np.integer)) and retreats >= 0):
        raise ValueError(f"retreats must be an integer >= 0, got {retreats!r}")
    if not (np.isfinite(smooth_rel_tol) and smooth_rel_tol >= 0):
        raise ValueError(f"smooth_rel_tol must be a finite fraction >= 0, got "
                         f"{smooth_rel_tol!r}")


END_GAP = 1.0e-3  # [m] clearance at the start and goal of a sphere shrunk there


@jax.jit
def _ends_clearance(problem, qs):
    """Each sphere's smallest clearance (S,) [m] over the configurations ``qs`` (E, m)."""
    return jnp.min(_functional.body_clearance(problem, qs), axis=0)


def _end_radii(problem, qs, gap: float = END_GAP) -> tuple[np.ndarray, int]:
    """Sphere radii (S,) [m] with each sphere that comes closer than ``gap`` to the scene
    or the fixed bodies at a configuration of ``qs`` (the start and goal, valid on the
    meshes: the spheres over-cover the links by a few mm) shrunk until it clears there
    by ``gap`` (at least 1 mm of radius left), and how many were shrunk."""
    bare = dataclasses.replace(problem, self_pairs=jnp.zeros((0, 2), jnp.int32),
                               self_blocks=None)
    d = np.asarray(_ends_clearance(bare, jnp.asarray(np.stack(qs))))
    r = np.asarray(problem.chain.sphere_radii, dtype=np.float64)
    cut = np.clip(gap - d, 0.0, None)
    shrunk = np.maximum(r - cut, 1.0e-3)
    return np.where(d < 0.0, shrunk, r), int(np.sum(d < 0.0))


def _motion_problem(robot, arms, chain, padded, qa, qb, params, terms: tuple, dtype, allowed,
                    joint_positions) -> tuple:
    """(the float64 :class:`MotionProblem`, the cost terms, the number of spheres shrunk
    at the ends (:func:`_end_radii`)): the scene, the fixed spheres (the arms not planned,
    at ``joint_positions``) and the self pairs (several arms: their self and arm-arm
    pairs), as link-pair blocks (:mod:`chompjax.pair_blocks`: tens of thousands of pairs
    as an index list would be several times slower on a CPU)."""
    label = arms[0] if len(arms) == 1 else arms
    others = (None if joint_positions is None
              else _other_arm_spheres(robot, arms, _joint_positions(joint_positions)))
    fc, fr = _fixed_spheres(robot, chain, (qa, qb), others)
    problem64 = _functional.MotionProblem(chain, padded, jnp.asarray(qa), jnp.asarray(qb),
                                          fixed_centres=jnp.asarray(fc),
                                          fixed_radii=jnp.asarray(fr))
    radii, shrunk = _end_radii(problem64, (qa, qb))
    chain = dataclasses.replace(chain, sphere_radii=jnp.asarray(radii))
    pairs = _self_pairs(robot, label, chain, (qa, qb), allowed)
    layout = _self_pairs(robot, label, chain, (), allowed)  # none dropped: one layout
    arm_of = np.repeat(np.arange(len(arms)), [len(robot.chain(a).sphere_radii) for a in arms])
    problem64 = dataclasses.replace(problem64, chain=chain, self_blocks=pair_blocks(
        pairs, chain.sphere_link, layout, coarse=arm_of))
    return problem64, terms, shrunk


def _ompl_path(robot, arms, scene, chain, qa, qb, n: int, ompl_time: float, key,
               joint_positions, allowed):
    """OMPL RRT-Connect's shortcut path (n, m) on the URDF's collision meshes within
    ``ompl_time`` [s], or None (:func:`chompjax.ompl_seed.ompl_start`); several arms are
    planned one at a time, ``ompl_time`` each (:func:`chompjax.ompl_seed.arm_by_arm`)."""
    from chompjax.ompl_seed import arm_by_arm, joint_box, ompl_start, path_waypoints
    from chompjax.verify import state_validity

    seed = int(jax.random.randint(key, (), 0, 2**30))
    if len(arms) == 1:
        valid = state_validity(robot, arms, scene, joint_positions=joint_positions,
                               allowed_collision=allowed)
        return ompl_start(valid, chain, qa, qb, n, time_limit=float(ompl_time), seed=seed)
    names = [j for a in arms for j in robot.joint_names(a)]
    sizes = np.cumsum([0] + [len(robot.joint_names(a)) for a in arms])
    blocks = [np.arange(sizes[i], sizes[i + 1]) for i in range(len(arms))]

    def valid_for(i, q):   # arm i alone, the others where q has them
        state = {**(joint_positions or {}), **dict(zip(names, map(float, q)))}
        return state_validity(robot, arms[i], scene, joint_positions=state,
                              allowed_collision=allowed)

    lo, hi = joint_box(chain)
    path = arm_by_arm(valid_for, blocks, lo, hi, qa, qb, time_limit=float(ompl_time),
                      seed=seed)
    return None if path is None else path_waypoints(path, n)


def _motion_plan(robot, arms, names, res, fine, qa, qb, dt: float, ignored,
                 ompl_found, pick: int | None = None) -> MotionPlan:
    """The :class:`MotionPlan` of start ``pick`` of ``res`` (None: the best,
    :func:`_select`): its exact ends, clearances and velocity check."""
    free = np.asarray(res.collision_free)
    objective = np.asarray(res.objective)
    clear = np.asarray(res.min_clearance)
    i = _select(free, fine, objective, clear) if pick is None else int(pick)
    traj = np.asarray(res.trajectory[i], dtype=np.float64)
    traj[0], traj[-1] = qa, qb  # exactly the given ends (not their float32 rounding)
    viol, min_dur = velocity_violations(traj, dt, velocity_limits(robot, arms), names)
    return MotionPlan(
        trajectory=traj,
        collision_free=bool(free[i] and fine[i] > 0.0),
        min_clearance=float(clear[i]),
        fine_clearance=float(fine[i]),
        iterations=int(np.asarray(res.iterations)[i]),
        dt=dt,
        joint_names=tuple(names),
        seed=i,
        seeds_run=int(len(free)),
        seeds_collision_free=int(np.sum(free & (fine > 0.0))),
        objective=float(objective[i]),
        velocity_ok=not viol,
        velocity_violations=viol,
        min_duration=min_dur,
        results=res,
        arms=arms,
        ignored_joints=ignored,
        ompl_found=ompl_found,
    )
