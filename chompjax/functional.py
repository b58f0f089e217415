"""CHOMP step planner: the objective functional of eq. 4 and its covariant descent (eq. 2).

A trajectory ``xi`` is the ``(n, m)`` array of interior waypoints of one arm between
the fixed ``q_start`` and ``q_goal`` (``Q = [q_start; xi; q_goal]``, time step ``dt``).

Discretisation (written once here, used by every term):

* velocities are centred differences ``qdot_t = (Q_{t+1} - Q_{t-1}) / (2 dt)``;
* ``F_smooth = 1/2 sum_{t=0..n} ||(Q_{t+1} - Q_t) / dt||^2 dt`` (integral of the squared
  joint speed, rad^2/s): ``= 1/2 ||K xi + e||^2`` with ``K = D / sqrt(dt)``,
  ``A = K^T K = tridiag(-1, 2, -1) / dt``;
* ``F_obs = sum_t sum_b c(d_b(q_t)) ||xdot_b(t)|| dt`` (eq. 15; the body integral is the
  sum over the collision spheres, ``d = sdf(centre) - radius``, c from eq. 16 or 17), in m^2;
* ``F_energy = sum_t U(q_t) ||qdot_t|| dt`` (eq. 5, U = 1/2 k x_d^2 from eqs. 7-14 with
  the other arm's grasp points fixed), in J rad.

``F_obs`` and ``F_energy`` are path integrals (invariant to the time parametrisation),
``F_smooth`` depends on dt. ``jax.grad`` of this discrete objective converges to the
functional gradients of eq. 6 (times dt) as n grows; :mod:`chompjax.reference` holds
the hand-derived formulas as a NumPy oracle.

The update ``xi <- xi - (1/eta) A^-1 grad U`` is an optax chain
(:func:`chomp_optimizer`): precondition by the banded metric (an O(n) tridiagonal or
pentadiagonal solve), scale by 1/eta, clip the step; joint limits are then enforced
by the smooth A^-1-metric projection of CHOMP / MoveIt (:func:`project_joint_limits`).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from chompjax import collision_sdf as sdf
from chompjax import ring_energy as re
from chompjax.kinematics import ArmChain, link_transforms, sphere_centres, sphere_centres_xyz

SMOOTHNESS = ("velocity", "acceleration")
OPTIMIZERS = ("chomp", "momentum", "adam")


# --------------------------------------------------------------------------------------
# Configuration and problem data (pytrees)
# --------------------------------------------------------------------------------------
@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["w_c", "w_s", "w_e", "eta", "eps", "d_clear", "dt", "rel_tol", "max_step"],
    meta_fields=["n", "max_iters", "min_iters", "cost_form", "smoothness", "optimizer"],
)
@dataclasses.dataclass(frozen=True)
class ChompParams:
    """Weights and switches of the step planner (a pytree: vmap over any leaf).

    Attributes:
      w_c, w_s, w_e: weights of F_obs, F_smooth, F_energy (eq. 4).
      eta: CHOMP regularisation (eq. 2); the step is (1/eta) A^-1 grad U.
      eps, d_clear: collision threshold and clearance [m] (eqs. 16, 17).
      dt: time step [s]; rel_tol: stop when |dU| < rel_tol |U| and collision-free.
      max_step: largest joint change per iteration [rad] (trust region).
      n: static number of interior waypoints; max_iters, min_iters: static.
      cost_form: "proposed" (eq. 17) or "original" (eq. 16); smoothness: "velocity"
        or "acceleration"; optimizer: "chomp", "momentum" or "adam".
    """

    w_c: Any = 1.0
    w_s: Any = 1e-5
    w_e: Any = 1e-3
    eta: Any = 1e-2
    eps: Any = 0.02
    d_clear: Any = 0.02
    dt: Any = 0.01
    rel_tol: Any = 1e-4
    max_step: Any = 0.05
    n: int = 300
    max_iters: int = 200
    min_iters: int = 10
    cost_form: str = "proposed"
    smoothness: str = "velocity"
    optimizer: str = "chomp"

    def __post_init__(self):
        if self.cost_form not in sdf.COST_FORMS:
            raise ValueError(f"cost_form must be one of {sdf.COST_FORMS}, got {self.cost_form!r}")
        if self.smoothness not in SMOOTHNESS:
            raise ValueError(f"smoothness must be one of {SMOOTHNESS}, got {self.smoothness!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if not (isinstance(self.n, int) and self.n >= 3):
            raise ValueError(f"n (waypoints) must be an integer >= 3, got {self.n!r}")
        if not (isinstance(self.max_iters, int) and self.max_iters >= 1):
            raise ValueError(f"max_iters must be an integer >= 1, got {self.max_iters!r}")
        for name in ("w_c", "w_s", "w_e", "eta", "eps", "d_clear", "dt", "rel_tol", "max_step"):
            v = getattr(self, name)
            if isinstance(v, jax.core.Tracer) or not _is_number_like(v):
                continue
            a = np.asarray(v, dtype=np.float64)
            positive = name not in ("w_c", "w_e", "w_s", "rel_tol")
            if not np.all(np.isfinite(a)) or np.any(a < 0) or (positive and np.any(a <= 0)):
                allowed = "> 0" if positive else ">= 0"
                raise ValueError(f"{name} must be finite and {allowed}, got {v!r}")

    @property
    def cost_params(self) -> sdf.CollisionCostParams:
        return sdf.CollisionCostParams(eps=self.eps, d_clear=self.d_clear, form=self.cost_form)


def _is_number_like(v) -> bool:
    if v is None:  # pytree prefixes (vmap in_axes) rebuild the dataclass with None leaves
        return False
    try:
        np.asarray(v, dtype=np.float64)
        return True
    except (TypeError, ValueError):
        return False


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["chain", "scene", "q_start", "q_goal", "ring", "other_in", "other_out",
                 "cyl_rot", "cyl_origin", "cyl_radius", "cyl_height", "strand_axis",
                 "strand_sign", "ring_state"],
    meta_fields=["moving_is_left"],
)
@dataclasses.dataclass(frozen=True)
class StepProblem:
    """One assembly step: the moving arm's start and goal with everything fixed around it.

    Attributes:
      chain: the moving arm; scene: obstacles (world frame).
      q_start, q_goal: (m,) [rad].
      ring: the ring model; other_in, other_out: the fixed arm's grasp points in the
        cylinder frame (3,) [m].
      cyl_rot, cyl_origin: cylinder frame (columns = its axes in world; origin = centre
        of the top face) so that ``x_cyl = cyl_rot^T (x - cyl_origin)``.
      cyl_radius, cyl_height: [m].
      strand_axis: grasp-frame axis along which the ring is held; strand_sign: +-1, the
        out point is ``p + strand_sign g_w/2 R strand_axis``.
      ring_state: how the ring passes the cylinder (the catch), from the plan's history.
      moving_is_left: static; the moving arm is the left one.
    """

    chain: ArmChain
    scene: sdf.Scene
    q_start: jax.Array
    q_goal: jax.Array
    ring: re.Ring
    other_in: jax.Array
    other_out: jax.Array
    cyl_rot: jax.Array
    cyl_origin: jax.Array
    cyl_radius: jax.Array
    cyl_height: jax.Array
    strand_axis: jax.Array
    strand_sign: jax.Array
    ring_state: re.RingState = re.RingState(in_caught=False)
    moving_is_left: bool = True


class StepResult(NamedTuple):
    """Result of one step solve (a pytree; batched under vmap).

    trajectory: (n + 2, m) including start and goal [rad]; objective: U (eq. 4);
    obstacle_cost, smoothness_cost, energy_cost: unweighted F_obs, F_smooth, F_energy;
    iterations; collision_free (bool); min_clearance [m]; max_deformation: max x_d [m].
    """

    trajectory: jax.Array
    objective: jax.Array
    obstacle_cost: jax.Array
    smoothness_cost: jax.Array
    energy_cost: jax.Array
    iterations: jax.Array
    collision_free: jax.Array
    min_clearance: jax.Array
    max_deformation: jax.Array


# --------------------------------------------------------------------------------------
# Trajectory helpers
# --------------------------------------------------------------------------------------
def straight_line(q_start: jax.Array, q_goal: jax.Array, n: int) -> jax.Array:
    """CHOMP's initial trajectory: n interior waypoints on the straight joint line."""
    s = jnp.arange(1, n + 1, dtype=q_start.dtype) / (n + 1)
    return q_start + s[:, None] * (q_goal - q_start)


def full_trajectory(xi: jax.Array, q_start: jax.Array, q_goal: jax.Array) -> jax.Array:
    """``[q_start; xi; q_goal]``: (n + 2, m)."""
    return jnp.concatenate([q_start[None], xi, q_goal[None]], axis=0)


def centred_velocity(x: jax.Array, dt) -> jax.Array:
    """Centred differences (x_{t+1} - x_{t-1}) / (2 dt) at the interior samples."""
    return (x[2:] - x[:-2]) / (2.0 * dt)


# --------------------------------------------------------------------------------------
# Functionals
# --------------------------------------------------------------------------------------
def smoothness_cost(xi: jax.Array, q_start, q_goal, dt, kind: str = "velocity") -> jax.Array:
    """F_smooth = 1/2 sum ||dQ/dt||^2 dt (velocity) or 1/2 sum ||d2Q/dt2||^2 dt
    (acceleration) [rad^2/s or rad^2/s^3]: CHOMP's prior, 1/2 ||K xi + e||^2."""
    q = full_trajectory(xi, q_start, q_goal)
    if kind == "velocity":
        v = (q[1:] - q[:-1]) / dt
        return 0.5 * jnp.sum(v * v) * dt
    # acceleration: zero velocity at both ends (the start and goal are repeated)
    q = jnp.concatenate([q[:1], q, q[-1:]], axis=0)
    a = (q[2:] - 2.0 * q[1:-1] + q[:-2]) / (dt * dt)
    return 0.5 * jnp.sum(a * a) * dt


def body_clearance(problem: StepProblem, q: jax.Array) -> jax.Array:
    """Signed clearance of each collision sphere to the scene (..., S) [m]."""
    c = sphere_centres(problem.chain, q)
    return sdf.sphere_distance(problem.scene, c, problem.chain.sphere_radii.astype(q.dtype))


def _grasp_points_from_transforms(problem: StepProblem, transforms):
    t = transforms[problem.chain.grasp_link]
    p, r = t[..., 3], t[..., :3]
    half = 0.5 * problem.ring.g_w * problem.strand_sign
    s = r @ problem.strand_axis.astype(p.dtype)
    to_cyl = lambda x: (x - problem.cyl_origin) @ problem.cyl_rot
    return to_cyl(p - half * s), to_cyl(p + half * s)


def grasp_points(problem: StepProblem, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Inside and outside grasp points of the moving gripper in the cylinder frame
    (..., 3) [m] (Fig. 2): the ends of the held piece of width g_w."""
    return _grasp_points_from_transforms(problem, link_transforms(problem.chain, q))


def _deformation_from_points(problem: StepProblem, g_in, g_out):
    o_in = jnp.broadcast_to(problem.other_in, g_in.shape)
    o_out = jnp.broadcast_to(problem.other_out, g_out.shape)
    if problem.moving_is_left:
        args = (g_in, g_out, o_in, o_out)
    else:
        args = (o_in, o_out, g_in, g_out)
    return re.ring_deformation(*args, problem.ring, problem.cyl_radius, problem.cyl_height,
                               state=problem.ring_state)


def deformation(problem: StepProblem, q: jax.Array) -> jax.Array:
    """Ring deformation x_d (eq. 9) [m] at configuration(s) q (..., m)."""
    return _deformation_from_points(problem, *grasp_points(problem, q))


def ring_potential(problem: StepProblem, q: jax.Array) -> jax.Array:
    """U(q) = 1/2 k max(x_d, 0)^2 [J] (eq. 7)."""
    return re.ring_energy(deformation(problem, q), problem.ring)


def _obstacle_from_transforms(problem, params, transforms):
    """F_obs and the clearances (n+2, S) from the link transforms of the full trajectory,
    on sphere-centre components (see :func:`sphere_centres_xyz`)."""
    x = sphere_centres_xyz(problem.chain, transforms)                  # 3 x (n+2, S)
    return obstacle_integral(x, problem.chain.sphere_radii.astype(x[0].dtype), problem.scene,
                             params.cost_params, params.dt)


def obstacle_integral(x, radii, scene, cost_params, dt):
    """F_obs (eq. 15) of sphere centres ``x = (x, y, z)``, each (n+2, S) [m], over the
    trajectory (start and goal included): ``sum_t sum_s c(d_ts) |xdot_ts| dt`` [m^2]
    with ``d = sdf(x) - r`` (eq. 16 or 17 for c) and centred-difference velocities;
    also returns the clearances d (n+2, S) [m]."""
    d = sdf.sphere_distance_xyz(scene, x, radii)
    v = [centred_velocity(c, dt) for c in x]
    speed = sdf.safe_sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return jnp.sum(sdf.collision_cost(d[1:-1], cost_params) * speed) * dt, d


def _energy_from_transforms(problem, params, q, transforms):
    g_in, g_out = _grasp_points_from_transforms(problem, [t[1:-1] for t in transforms])
    xd = _deformation_from_points(problem, g_in, g_out)
    u = re.ring_energy(xd, problem.ring)
    speed = sdf.safe_norm(centred_velocity(q, params.dt), axis=-1)
    return jnp.sum(u * speed) * params.dt, xd


def obstacle_cost(problem: StepProblem, params: ChompParams, xi: jax.Array) -> jax.Array:
    """F_obs (eq. 15): sum over waypoints and spheres of c(d) ||dx/dt|| dt [m^2]."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    return _obstacle_from_transforms(problem, params, link_transforms(problem.chain, q))[0]


def energy_cost(problem: StepProblem, params: ChompParams, xi: jax.Array) -> jax.Array:
    """F_energy (eq. 5): sum over waypoints of U(q_t) ||dq/dt|| dt [J rad]."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    return _energy_from_transforms(problem, params, q, link_transforms(problem.chain, q))[0]


class Costs(NamedTuple):
    """U (eq. 4), its unweighted terms, and by-products of the same evaluation: the
    smallest sphere clearance [m] and the largest deformation x_d [m] over the path."""

    objective: jax.Array
    obstacle: jax.Array
    smoothness: jax.Array
    energy: jax.Array
    min_clearance: jax.Array
    max_deformation: jax.Array


def objective(problem: StepProblem, params: ChompParams, xi: jax.Array) -> Costs:
    """U = w_c F_obs + w_s F_smooth + w_e F_energy (eq. 4) and its unweighted terms;
    forward kinematics runs once for all terms."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    transforms = link_transforms(problem.chain, q)
    f_obs, d = _obstacle_from_transforms(problem, params, transforms)
    f_energy, xd = _energy_from_transforms(problem, params, q, transforms)
    f_smooth = smoothness_cost(xi, problem.q_start, problem.q_goal, params.dt, params.smoothness)
    u = params.w_c * f_obs + params.w_s * f_smooth + params.w_e * f_energy
    return Costs(u, f_obs, f_smooth, f_energy, jnp.min(d), jnp.max(xd))


# --------------------------------------------------------------------------------------
# The metric A = K^T K and its banded solve
# --------------------------------------------------------------------------------------
def metric_bands(n: int, kind: str = "velocity", dtype=jnp.float64) -> jax.Array:
    """Bands of A = K^T K (unit dt): (3, n) tridiagonal for velocity, (5, n)
    pentadiagonal for acceleration, rows from the lowest sub-diagonal up (zero-padded)."""
    if kind == "velocity":
        d = np.full(n, 2.0)
        off = np.full(n, -1.0)
        lo, up = off.copy(), off.copy()
        lo[0] = 0.0
        up[-1] = 0.0
        return jnp.asarray(np.stack([lo, d, up]), dtype)
    k = np.zeros((n + 2, n))
    for i in range(n):
        k[i : i + 3, i] = [1.0, -2.0, 1.0]
    a = k.T @ k
    bands = np.zeros((5, n))
    for off in range(-2, 3):
        diag = np.diagonal(a, off)
        if off < 0:
            bands[off + 2, -off:] = diag
        else:
            bands[off + 2, : n - off] = diag
    return jnp.asarray(bands, dtype)


def metric_dense(n: int, kind: str = "velocity") -> np.ndarray:
    """Dense A (for tests): the banded matrix of :func:`metric_bands`."""
    bands = np.asarray(metric_bands(n, kind))
    h = bands.shape[0] // 2
    a = np.zeros((n, n))
    # bands are stored aligned with the row index: bands[r, i] = A[i, i + r - h]
    for r, off in enumerate(range(-h, h + 1)):
        for i in range(max(0, -off), min(n, n - off)):
            a[i, i + off] = bands[r, i]
    return a


def _penta_solve(bands: jax.Array, b: jax.Array) -> jax.Array:
    """Solve a symmetric positive-definite pentadiagonal system in O(n) (banded
    Cholesky with a scan)."""
    e, c, d = bands[0], bands[1], bands[2]  # A[i, i-2], A[i, i-1], A[i, i]
    n = d.shape[0]

    def factor(carry, i):
        # A = L D L^T, L unit lower triangular with bandwidth 2; carry
        # (L[i-1, i-2], D[i-1], D[i-2])
        l1p, dp, dpp = carry
        li2 = e[i] / dpp
        li1 = (c[i] - li2 * dpp * l1p) / dp
        di = d[i] - li1 * li1 * dp - li2 * li2 * dpp
        return (li1, di, dp), (li1, li2, di)

    one = jnp.ones((), b.dtype)
    init = (jnp.zeros((), b.dtype), one, one)
    _, (l1, l2, dd) = jax.lax.scan(factor, init, jnp.arange(n))

    def fwd(carry, i):
        y1, y2 = carry
        yi = b[i] - l1[i] * y1 - l2[i] * y2
        return (yi, y1), yi

    z = jnp.zeros(b.shape[1:], b.dtype)
    _, y = jax.lax.scan(fwd, (z, z), jnp.arange(n))
    y = y / dd.reshape((n,) + (1,) * (b.ndim - 1))
    l1n = jnp.concatenate([l1[1:], jnp.zeros((1,), b.dtype)])
    l2n = jnp.concatenate([l2[2:], jnp.zeros((2,), b.dtype)])

    def bwd(carry, i):
        x1, x2 = carry
        xi = y[i] - l1n[i] * x1 - l2n[i] * x2
        return (xi, x1), xi

    _, x = jax.lax.scan(bwd, (z, z), jnp.arange(n - 1, -1, -1))
    return x[::-1]


def metric_solve(bands: jax.Array, b: jax.Array) -> jax.Array:
    """A^-1 b for the banded metric A (bands from :func:`metric_bands`), b (n, m): O(n)."""
    if bands.shape[0] == 3:
        return jax.lax.linalg.tridiagonal_solve(bands[0], bands[1], bands[2], b)
    return _penta_solve(bands, b)


# --------------------------------------------------------------------------------------
# The covariant update as optax transformations
# --------------------------------------------------------------------------------------
def precondition_by_metric(bands: jax.Array) -> optax.GradientTransformation:
    """Covariant preconditioning: g -> A^-1 g (the CHOMP metric, eq. 2)."""

    def init(params):
        del params
        return optax.EmptyState()

    def update(updates, state, params=None):
        del params
        return metric_solve(bands.astype(updates.dtype), updates), state

    return optax.GradientTransformation(init, update)


def clip_max_abs(max_step) -> optax.GradientTransformation:
    """Scale the whole update so no joint changes by more than ``max_step`` [rad]."""

    def init(params):
        del params
        return optax.EmptyState()

    def update(updates, state, params=None):
        del params
        m = jnp.max(jnp.abs(updates))
        return updates * jnp.minimum(1.0, max_step / jnp.maximum(m, 1e-30)), state

    return optax.GradientTransformation(init, update)


def chomp_optimizer(params: ChompParams, bands: jax.Array) -> optax.GradientTransformation:
    """``-(1/eta) A^-1 g`` (eq. 2), then clipped; ``momentum``/``adam`` variants chain
    the same preconditioner with another scaling."""
    pre = precondition_by_metric(bands)
    if params.optimizer == "chomp":
        core = optax.scale(-1.0 / params.eta)
    elif params.optimizer == "momentum":
        core = optax.chain(optax.trace(decay=0.5), optax.scale(-1.0 / params.eta))
    else:
        core = optax.chain(optax.scale_by_adam(), optax.scale(-params.max_step))
    return optax.chain(pre, core, clip_max_abs(params.max_step))


def project_joint_limits(xi: jax.Array, lower, upper, bands: jax.Array,
                         passes: int = 4) -> jax.Array:
    """Smooth projection onto joint limits in the A^-1 metric (CHOMP / MoveIt): for each
    joint, the worst violation at waypoint t is removed by adding
    ``-v A^-1 e_t / (A^-1)_tt`` (a smooth bump), repeated; finally clipped."""
    n, m = xi.shape
    lo = jnp.broadcast_to(lower, (m,)).astype(xi.dtype)
    hi = jnp.broadcast_to(upper, (m,)).astype(xi.dtype)

    def one(xi, _):
        viol = jnp.where(xi > hi, xi - hi, jnp.where(xi < lo, xi - lo, 0.0))
        t = jnp.argmax(jnp.abs(viol), axis=0)                      # (m,)
        v = jnp.take_along_axis(viol, t[None], axis=0)[0]           # (m,)
        e = jax.nn.one_hot(t, n, dtype=xi.dtype).T                  # (n, m)
        col = metric_solve(bands.astype(xi.dtype), e)               # A^-1 e_t
        diag = jnp.take_along_axis(col, t[None], axis=0)[0]
        return xi - col * (v / diag), None

    # most iterations violate no limit: then the passes (each an O(n) solve) are skipped
    violated = jnp.any((xi > hi) | (xi < lo))
    xi = jax.lax.cond(violated, lambda x: jax.lax.scan(one, x, None, length=passes)[0],
                      lambda x: x, xi)
    return jnp.clip(xi, lo, hi)


# --------------------------------------------------------------------------------------
# The solve
# --------------------------------------------------------------------------------------
class _State(NamedTuple):
    xi: jax.Array
    opt_state: Any
    it: jax.Array
    prev_u: jax.Array
    best_xi: jax.Array
    best_u: jax.Array
    found: jax.Array
    done: jax.Array


def min_clearance(problem: StepProblem, xi: jax.Array) -> jax.Array:
    """Smallest sphere-to-scene clearance over the waypoints (incl. start/goal) [m]."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    return jnp.min(body_clearance(problem, q))


@jax.jit
def solve_step(problem: StepProblem, params: ChompParams,
               xi_init: jax.Array | None = None) -> StepResult:
    """Plan one assembly step with covariant CHOMP (eq. 2) on the objective of eq. 4.

    Starts from the straight line (or ``xi_init``), iterates under ``lax.while_loop``
    until ``max_iters`` or (after ``min_iters``) a relative change of U below
    ``rel_tol`` while collision-free. Keeps the best collision-free iterate and
    discards trajectories in collision (paper, sec. 6.1); if none was collision-free,
    the last iterate is returned with ``collision_free = False``.
    """
    n = params.n
    dt = params.dt
    q0, q1 = problem.q_start, problem.q_goal
    xi0 = straight_line(q0, q1, n) if xi_init is None else xi_init
    bands = metric_bands(n, params.smoothness, xi0.dtype)
    opt = chomp_optimizer(params, bands)
    grad_scale = dt if params.smoothness == "velocity" else dt**3
    lower = problem.chain.lower
    upper = problem.chain.upper

    def value(xi):
        c = objective(problem, params, xi)
        return c.objective, c.min_clearance

    vg = jax.value_and_grad(value, has_aux=True)

    def cond(s: _State):
        return ~s.done

    def body(s: _State):
        (u, clear), g = vg(s.xi)
        # the metric A carries 1/dt (1/dt^3 for acceleration): fold it in so eta is
        # independent of the time step
        g = g * grad_scale
        free = clear > 0.0
        better = free & (u < s.best_u)
        best_xi = jnp.where(better, s.xi, s.best_xi)
        best_u = jnp.where(better, u, s.best_u)
        upd, opt_state = opt.update(g, s.opt_state, s.xi)
        xi = project_joint_limits(s.xi + upd, lower, upper, bands)
        converged = (jnp.abs(u - s.prev_u) <= params.rel_tol * jnp.abs(u)) & free
        it = s.it + 1
        done = (it >= params.max_iters) | (converged & (it >= params.min_iters))
        # on convergence keep the converged iterate, not the step after it
        xi = jnp.where(converged & (it >= params.min_iters), s.xi, xi)
        return _State(xi, opt_state, it, u, best_xi, best_u, s.found | free, done)

    inf = jnp.asarray(jnp.inf, xi0.dtype)
    s0 = _State(xi0, opt.init(xi0), jnp.asarray(0), inf, xi0, inf, jnp.asarray(False),
                jnp.asarray(False))
    s = jax.lax.while_loop(cond, body, s0)
    # the final iterate may be better than the best seen
    u_last, clear_last = value(s.xi)
    free_last = clear_last > 0.0
    take_last = free_last & (u_last < s.best_u)
    found = s.found | free_last
    xi = jnp.where(take_last | ~found, s.xi, s.best_xi)
    costs = objective(problem, params, xi)
    clear = costs.min_clearance
    xd = costs.max_deformation
    return StepResult(
        trajectory=full_trajectory(xi, q0, q1),
        objective=costs.objective,
        obstacle_cost=costs.obstacle,
        smoothness_cost=costs.smoothness,
        energy_cost=costs.energy,
        iterations=s.it,
        collision_free=clear > 0.0,
        min_clearance=clear,
        max_deformation=xd,
    )


def solve_step_batch(problem: StepProblem, params: ChompParams) -> StepResult:
    """Solve one step for a batch of parameters: every array leaf of ``params`` (and
    optionally of ``problem``) with a leading batch axis; one vmapped, jitted call."""
    p_axes = jax.tree_util.tree_map(lambda x: 0 if jnp.ndim(x) > 0 else None, params)
    return jax.vmap(solve_step, in_axes=(None, p_axes))(problem, params)
