"""Plain joint-goal motion planning in a scene: multi-start covariant CHOMP.

:func:`plan_motion` poses a :class:`chompjax.functional.MotionProblem` (one arm, the scene,
the robot's other bodies as fixed spheres, the arm's self-collision pairs) and solves it
from several starts at once (one vmapped, jitted call):

* start 0 is CHOMP's straight joint line;
* odd starts add smooth noise ``N(0, sigma^2 A^-1)``-correlated along the path (the CHOMP
  paper's perturbation: ``A`` is the smoothness metric, so the noise vanishes at the fixed
  ends and is largest mid-path);
* even starts go through a via configuration (the straight line's midpoint plus noise,
  kept only when its collision spheres clear the scene), piecewise linear in joint space.

Of the optimised starts, the one with the lowest objective among those collision-free at
10x the waypoint resolution (spheres against the exact SDF) is returned; failing that, the
collision-free one at the waypoints; failing that, the one with the largest clearance.
Velocities are checked against the URDF's ``<limit velocity>`` at the time step ``dt``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import functional as _functional
from chompjax import robots as _robots
from chompjax.kinematics import ArmChain, sphere_centres

__all__ = ["MotionPlan", "VelocityViolation", "default_params", "initial_trajectories",
           "pad_scene", "plan_motion", "velocity_limits", "velocity_violations"]


def default_params(**changes) -> Any:
    """ChompParams for joint-goal motions (a 7-DOF arm in clutter on a 2-core CPU): 24
    interior waypoints at dt = 0.1 s (a 2.5 s motion), the original CHOMP cost (eq. 16,
    linear inside obstacles) with a 5 cm margin, at most 80 iterations per start;
    ``changes`` override fields."""
    base = dict(n=24, dt=0.1, max_iters=80, min_iters=5, eta=1.0, w_c=1.0, w_s=1e-3,
                eps=0.05, d_clear=0.05, cost_form="original", max_step=0.15, rel_tol=1e-3)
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
      collision_free: the arm's spheres clear the scene (and the fixed bodies and its own
        links, where given) at every waypoint and at 10x resolution between them.
      min_clearance: smallest sphere clearance at the waypoints [m].
      fine_clearance: the same at 10x resolution [m].
      iterations: CHOMP iterations of the returned start.
      dt: time step [s]; joint_names: the arm's joints in the columns' order.
      seed: which start won (0: the straight line); seeds_run: how many starts were
        optimised (rounds stop at the first with a success); seeds_collision_free: how
        many of them ended collision-free (at 10x resolution).
      objective: U of the returned trajectory (eq. 4 with the terms used).
      velocity_ok: every joint within its URDF velocity limit at dt.
      velocity_violations: where not (:class:`VelocityViolation`, one per joint).
      min_duration: the shortest duration of the same path within the limits [s]
        (the trajectory's duration when they hold).
      results: the solver's batched result over all starts (leading axis = start).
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


def velocity_limits(robot, arm: str) -> np.ndarray:
    """The arm's URDF velocity limits (m,) [rad/s or m/s]; inf where the URDF has none."""
    lim = _urdf_velocity_limits(robot.urdf_path)
    return np.array([lim.get(j, np.inf) for j in robot.joint_names(arm)])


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
def _check_q(robot, arm: str, q, name: str) -> np.ndarray:
    lo, hi = robot.joint_limits(arm)
    names = robot.joint_names(arm)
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


def _fixed_spheres(robot, chain: ArmChain, qs) -> tuple[np.ndarray, np.ndarray]:
    """The robot's fixed-body spheres that clear the arm's spheres at the start and goal
    (those touching there are the bodies the arm is mounted on, not obstacles; they are
    moved FAR away rather than removed, so the count stays the same)."""
    fc = np.asarray(robot.fixed_sphere_centres, dtype=np.float64).reshape(-1, 3)
    fr = np.asarray(robot.fixed_sphere_radii, dtype=np.float64).reshape(-1)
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
    r = np.asarray(chain.sphere_radii)
    keep = np.ones(len(i), bool)
    for q in qs:
        c = np.asarray(sphere_centres(chain, jnp.asarray(q)))
        keep &= np.linalg.norm(c[i] - c[j], axis=1) - r[i] - r[j] > 0.0
    if not keep.any():
        return np.zeros((0, 2), dtype=np.int32)
    # dropped pairs repeat a kept one (the minimum is unchanged): the count, and so the
    # compiled solver, is the same for every start and goal of the arm
    first = np.flatnonzero(keep)[0]
    i, j = np.where(keep, i, i[first]), np.where(keep, j, j[first])
    return np.stack([i, j], axis=1).astype(np.int32)


def _self_pairs(robot, arm: str, chain: ArmChain, qs) -> np.ndarray:
    """The robot's own self-collision pairs (``robot.self_pairs(arm)``, where the robot
    provides them), else :func:`default_self_pairs`."""
    fn = getattr(robot, "self_pairs", None)
    if fn is None:
        return default_self_pairs(chain, qs)
    return np.asarray(fn(arm), dtype=np.int32).reshape(-1, 2)


@functools.partial(jax.jit, static_argnames=("factor",))
def fine_clearance(chain: ArmChain, scene: sdf.Scene, traj: jax.Array,
                   factor: int = 10) -> jax.Array:
    """Smallest sphere clearance [m] along ``traj`` (..., T, m) resampled linearly at
    ``factor`` x the resolution (the waypoints included)."""
    s = jnp.arange(factor, dtype=traj.dtype) / factor
    a, b = traj[..., :-1, None, :], traj[..., 1:, None, :]
    q = (a + s[:, None] * (b - a)).reshape(*traj.shape[:-2], -1, traj.shape[-1])
    q = jnp.concatenate([q, traj[..., -1:, :]], axis=-2)
    d = sdf.sphere_distance(scene, sphere_centres(chain, q), chain.sphere_radii)
    return jnp.min(d, axis=(-2, -1))


@jax.jit
def _solve_batch(problem, params, terms, xi0):
    solve = lambda xi: _functional.solve(problem, params, terms, xi)
    return jax.vmap(solve)(xi0)


def _cast(tree, dtype):
    """Floating leaves of a pytree cast to ``dtype`` (integer leaves kept)."""
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x).astype(dtype)
        if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, tree)


def _solve_rounds(problem, params, terms, xi0, chain, scene, batch: int):
    """Solve the starts ``xi0`` (S, n, m) in vmapped rounds of ``batch`` until a round
    has a start collision-free at 10x resolution; returns the batched results of the
    rounds run (stacked), their fine clearances (float64) and the number of rounds."""
    out, fine = [], []
    for r0 in range(0, xi0.shape[0], batch):
        res = _solve_batch(problem, params, terms, xi0[r0 : r0 + batch])
        traj = jnp.asarray(res.trajectory, jnp.float64)
        f = np.asarray(fine_clearance(chain, scene, traj))
        out.append(res)
        fine.append(f)
        if np.any(np.asarray(res.collision_free) & (f > 0.0)):
            break
    res = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *out)
    return res, np.concatenate(fine), len(out)


def _select(free: np.ndarray, fine: np.ndarray, objective: np.ndarray,
            clearance: np.ndarray) -> int:
    for ok in (free & (fine > 0.0), free):
        if ok.any():
            return int(np.flatnonzero(ok)[np.argmin(objective[ok])])
    return int(np.argmax(clearance))


def plan_motion(robot, arm: str, scene: sdf.Scene, q_start, q_goal, *, params=None,
                seeds: int = 16, key=None, terms: tuple = (), sigma: float = 0.6,
                batch: int | None = 4, dtype=jnp.float32) -> MotionPlan:
    """Plan a collision-free joint motion of one arm from ``q_start`` to ``q_goal``.

    Covariant CHOMP (eq. 2) on ``U = w_c F_obs + w_s F_smooth + sum_k w_k F_k`` (eq. 4 with
    F_obs of eq. 15 and the extra ``terms``), from up to ``seeds`` starts (see the module
    docstring), vmapped in rounds of ``batch`` starts: a round runs only when no start of
    the rounds before it ended collision-free at 10x resolution (restarts on failure, as
    MoveIt's CHOMP recovers; ``batch=None`` runs all starts in one call, the better choice
    on a GPU). Of the starts run, the best collision-free one is returned.

    Args:
      robot: a :class:`chompjax.kinematics.Robot` (:func:`chompjax.load_robot`).
      arm: one of ``robot.arms``.
      scene: obstacles in the robot's root frame (:func:`chompjax.make_scene`,
        :func:`chompjax.scene_from_moveit`).
      q_start, q_goal: (m,) joint positions [rad] within the joint limits.
      params: :class:`chompjax.functional.ChompParams` (default :func:`default_params`);
        ``params.n`` waypoints one ``params.dt`` apart [s].
      seeds: number of starts (>= 1; 1 is plain CHOMP from the straight line).
      key: ``jax.random.PRNGKey`` for the perturbed starts (default PRNGKey(0)).
      terms: extra cost terms (pytree dataclasses with a ``weight``, see functional).
      sigma: perturbation scale of the starts [rad].
      batch: starts per vmapped round (None: all at once).
      dtype: floating type of the optimisation (float32: about 2.4x faster on a CPU than
        float64, same trajectories to ~1e-6 rad); clearances of the returned trajectories
        are recomputed in float64.

    Returns:
      :class:`MotionPlan`.

    Raises:
      ValueError: unknown arm, q of the wrong shape, non-finite or outside the limits,
        seeds < 1 or batch < 1, a scene that is not a Scene.
    """
    chain = robot.chain(arm)
    names = robot.joint_names(arm)
    qa = _check_q(robot, arm, q_start, "q_start")
    qb = _check_q(robot, arm, q_goal, "q_goal")
    if not isinstance(scene, sdf.Scene):
        raise ValueError(f"scene must be a chompjax Scene (make_scene, scene_from_moveit), "
                         f"got {type(scene).__name__}")
    if not (isinstance(seeds, (int, np.integer)) and seeds >= 1):
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be finite and > 0 [rad], got {sigma!r}")
    if batch is not None and not (isinstance(batch, (int, np.integer)) and batch >= 1):
        raise ValueError(f"batch must be None or an integer >= 1, got {batch!r}")
    params = default_params() if params is None else params
    key = jax.random.PRNGKey(0) if key is None else key
    padded = pad_scene(scene)
    fc, fr = _fixed_spheres(robot, chain, (qa, qb))
    problem = _cast(_functional.MotionProblem(
        chain, padded, jnp.asarray(qa), jnp.asarray(qb),
        fixed_centres=jnp.asarray(fc), fixed_radii=jnp.asarray(fr),
        self_pairs=jnp.asarray(_self_pairs(robot, arm, chain, (qa, qb)))), dtype)
    xi0 = initial_trajectories(chain, padded, qa, qb, params.n, int(seeds), key, sigma=sigma,
                               margin=float(np.max(params.eps)))
    res, fine, _ = _solve_rounds(problem, params, tuple(terms), xi0.astype(dtype), chain,
                                 padded, int(seeds) if batch is None else int(batch))
    free = np.asarray(res.collision_free)
    objective = np.asarray(res.objective)
    clear = np.asarray(res.min_clearance)
    i = _select(free, fine, objective, clear)
    traj = np.asarray(res.trajectory[i], dtype=np.float64)
    traj[0], traj[-1] = qa, qb  # exactly the given ends (not their float32 rounding)
    dt = float(params.dt)
    viol, min_dur = velocity_violations(traj, dt, velocity_limits(robot, arm), names)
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
    )
