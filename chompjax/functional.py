"""The optimiser core: covariant CHOMP (eq. 2) on a motion problem and a tuple of cost terms.

A :class:`MotionProblem` is one arm (its chain and collision spheres), a scene, the start
and goal configurations, and fixed bodies as spheres (e.g. the other arm); a trajectory
``xi`` is the ``(n, m)`` array of interior waypoints between the fixed ``q_start`` and
``q_goal`` (``Q = [q_start; xi; q_goal]``, time step ``dt``). The core knows nothing of
rings or cylinders: a task adds its own cost terms (the ring task's F_energy, eq. 5, is
:class:`chompjax.ring_step.RingEnergyTerm`).

Discretisation (written once here, used by every term):

* velocities are centred differences ``qdot_t = (Q_{t+1} - Q_{t-1}) / (2 dt)``;
* ``F_smooth = 1/2 sum_{t=0..n} ||(Q_{t+1} - Q_t) / dt||^2 dt`` (integral of the squared
  joint speed, rad^2/s): ``= 1/2 ||K xi + e||^2`` with ``K = D / sqrt(dt)``,
  ``A = K^T K = tridiag(-1, 2, -1) / dt``;
* ``F_obs = sum_t sum_b c(d_b(q_t)) ||xdot_b(t)|| dt`` (eq. 15; the body integral is the
  sum over the collision spheres, ``d`` the signed clearance of a sphere to the scene
  (``sdf(centre) - radius``), to the fixed spheres and to the arm's own paired spheres
  (sphere-sphere distance), c from eq. 16 or 17), in m^2;
* an extra term is a pytree with a ``weight`` and ``__call__(kin) -> value`` of the
  trajectory's :class:`Kinematics`; U adds ``weight * value`` (eq. 4).

``F_obs`` is a path integral (invariant to the time parametrisation), ``F_smooth``
depends on dt. ``jax.grad`` of this discrete objective converges to the functional
gradients of eq. 6 (times dt) as n grows; :mod:`chompjax.reference` holds the
hand-derived formulas as a NumPy oracle.

The update ``xi <- xi - (1/eta) A^-1 grad U`` is an optax chain
(:func:`chomp_optimizer`): precondition by the banded metric (an O(n) tridiagonal or
pentadiagonal solve), scale by 1/eta, and a ``max_step`` safeguard (the solve reports
how often it bound); joint limits are then enforced by the smooth A^-1-metric
projection of CHOMP / MoveIt (:func:`project_joint_limits`).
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
from chompjax.distance_grid import DistanceGrid, grid_distance_xyz
from chompjax.kinematics import ArmChain, link_transforms, sphere_centres, sphere_centres_xyz
from chompjax.pair_blocks import PairBlocks, block_clearance

SMOOTHNESS = ("velocity", "acceleration")
OPTIMIZERS = ("chomp", "backtrack", "momentum", "adam")
#: range of the step multiplier of the "backtrack" optimiser around eq. 2's 1/eta
STEP_RANGE = 1024.0


# --------------------------------------------------------------------------------------
# Configuration and problem data (pytrees)
# --------------------------------------------------------------------------------------
DTYPES = ("float64", "float32")


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["w_c", "w_s", "w_e", "eta", "eps", "d_clear", "dt", "rel_tol", "max_step"],
    meta_fields=["n", "max_iters", "min_iters", "cost_form", "smoothness", "optimizer",
                 "dtype"],
)
@dataclasses.dataclass(frozen=True)
class ChompParams:
    """Weights and switches of the step planner (a pytree: vmap over any leaf).

    Attributes:
      w_c, w_s: weights of F_obs, F_smooth (eq. 4); w_e: weight of the ring task's
        F_energy (eq. 4; the core ignores it, :mod:`chompjax.ring_step` uses it).
      eta: CHOMP regularisation (eq. 2); the step is (1/eta) A^-1 grad U.
      eps, d_clear: collision threshold and clearance [m] (eqs. 16, 17).
      dt: time step [s]; rel_tol: stop when |dU| < rel_tol |U| and collision-free.
      max_step: safeguard, largest joint change per iteration [rad]; eta should be set
        so that it rarely binds (the solve reports ``clipped_fraction``).
      n: static number of interior waypoints; max_iters, min_iters: static.
      cost_form: "proposed" (eq. 17) or "original" (eq. 16); smoothness: "velocity"
        or "acceleration"; optimizer: "chomp" (eq. 2), "backtrack" (eq. 2 with the discard
        rule per step, see :func:`solve`), "momentum" or "adam".
      dtype: floating type of the assembly planner's step solve, "float32" (default) or
        "float64" (:meth:`chompjax.task.Planner.plan` casts the step problem; key poses,
        checks, reports and sweeps stay in float64). Measured
        (``benchmarks/bench_float32.py``): pr2-paper and baxter-nitrile take the same
        steps to the same key poses in both, x_d within 0.0023 mm; the warm pr2-paper
        plan 5.19 s in float64, 4.10 s in float32.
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
    dtype: str = "float32"

    def __post_init__(self):
        if self.cost_form not in sdf.COST_FORMS:
            raise ValueError(f"cost_form must be one of {sdf.COST_FORMS}, got {self.cost_form!r}")
        if self.smoothness not in SMOOTHNESS:
            raise ValueError(f"smoothness must be one of {SMOOTHNESS}, got {self.smoothness!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype must be one of {DTYPES}, got {self.dtype!r}")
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


def cast_floats(tree, dtype):
    """A pytree with its floating leaves cast to ``dtype`` (integer and bool leaves kept):
    a problem or its parameters in float32 for the solve."""
    return jax.tree_util.tree_map(lambda x: _cast_leaf(x, dtype), tree)


def _cast_leaf(x, dtype):
    """One leaf of :func:`cast_floats`: traced leaves by ``astype``, concrete ones on the
    host (NumPy; an eager ``astype`` per leaf is one dispatched program each, 0.6 s of a
    warm pr2-paper plan)."""
    if isinstance(x, jax.core.Tracer):
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
    a = np.asarray(x)
    return a.astype(dtype) if np.issubdtype(a.dtype, np.floating) else x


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
    data_fields=["chain", "scene", "q_start", "q_goal", "fixed_centres", "fixed_radii",
                 "self_pairs", "fixed_grid", "self_blocks"],
    meta_fields=[],
)
@dataclasses.dataclass(frozen=True)
class MotionProblem:
    """A joint-goal motion problem of one arm: what the optimiser core solves.

    Attributes:
      chain: the moving arm (its collision spheres are the body points of eq. 15).
      scene: obstacles (world frame).
      q_start, q_goal: (m,) [rad].
      fixed_centres, fixed_radii: bodies that do not move during the solve, as spheres
        (F, 3), (F,) [m] (e.g. the other arm of a dual-arm robot); F may be 0.
      self_pairs: (P, 2) int sphere index pairs of the moving arm that may collide
        (non-adjacent links, not in the allowed-collision list); P may be 0.
      fixed_grid: fixed bodies as a precomputed distance field
        (:class:`chompjax.distance_grid.DistanceGrid`, e.g. the other arm's spheres), or
        None; looked up once per sphere and waypoint, whatever the bodies' count.
      self_blocks: more self-collision pairs as
        :class:`chompjax.pair_blocks.PairBlocks` (dense link-pair blocks: faster than a
        long ``self_pairs`` list on a CPU), or None.
    """

    chain: ArmChain
    scene: sdf.Scene
    q_start: jax.Array
    q_goal: jax.Array
    fixed_centres: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros((0, 3)))
    fixed_radii: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros((0,)))
    self_pairs: jax.Array = dataclasses.field(
        default_factory=lambda: jnp.zeros((0, 2), jnp.int32))
    fixed_grid: DistanceGrid | None = None
    self_blocks: PairBlocks | None = None


class Kinematics(NamedTuple):
    """The kinematic quantities of a full trajectory that every cost term sees (computed
    once per evaluation).

    q: (n + 2, m) [rad], start and goal included; transforms: link transforms, a list of
    (n + 2, 3, 4) (:func:`chompjax.kinematics.link_transforms`); centres: sphere centres
    (x, y, z), each (n + 2, S) [m]; radii: (S,) [m]; dt: time step [s].
    """

    q: jax.Array
    transforms: list
    centres: tuple
    radii: jax.Array
    dt: Any


class MotionResult(NamedTuple):
    """Result of a solve (a pytree; batched under vmap).

    trajectory: (n + 2, m), start and goal included [rad]; objective: U (eq. 4);
    obstacle_cost, smoothness_cost: unweighted F_obs [m^2], F_smooth [rad^2/s];
    term_costs: tuple, the unweighted value of each extra cost term; iterations;
    converged: the stopping rule ended the solve (not max_iters); clipped_fraction: share
    of iterations whose step the ``max_step`` safeguard shortened; collision_free (bool);
    min_clearance [m] (scene, fixed bodies and self pairs).
    """

    trajectory: jax.Array
    objective: jax.Array
    obstacle_cost: jax.Array
    smoothness_cost: jax.Array
    term_costs: tuple
    iterations: jax.Array
    converged: jax.Array
    clipped_fraction: jax.Array
    collision_free: jax.Array
    min_clearance: jax.Array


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


def kinematics(problem: MotionProblem, q: jax.Array, dt) -> Kinematics:
    """Forward kinematics of a full trajectory q (n + 2, m): link transforms and sphere
    centres, once for all cost terms."""
    transforms = link_transforms(problem.chain, q)
    x = sphere_centres_xyz(problem.chain, transforms)
    return Kinematics(q, transforms, x, problem.chain.sphere_radii.astype(q.dtype), dt)


def _fixed_distance(x: tuple, radii, centres, fixed_radii) -> jax.Array:
    """Smallest signed distance (..., S) [m] from each moving sphere to the fixed spheres
    (sphere-sphere: ``||c_s - c_f|| - r_s - r_f``)."""
    dx = [x[k][..., None] - centres[:, k] for k in range(3)]         # 3 x (..., S, F)
    gap = sdf.safe_sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]) - fixed_radii
    return jnp.min(gap, axis=-1) - radii


def _self_distance(x: tuple, radii, pairs) -> jax.Array:
    """Smallest signed distance (..., S) [m] of each sphere to the spheres it is paired
    with in ``pairs`` (P, 2); +inf for a sphere in no pair."""
    i, j = pairs[:, 0], pairs[:, 1]
    dx = [x[k][..., i] - x[k][..., j] for k in range(3)]               # 3 x (..., P)
    gap = sdf.safe_sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]) - radii[i] - radii[j]
    inf = jnp.full(gap.shape[:-1] + radii.shape, jnp.inf, gap.dtype)
    return inf.at[..., i].min(gap).at[..., j].min(gap)


def clearances(problem: MotionProblem, x: tuple, radii) -> jax.Array:
    """Signed clearance d (..., S) [m] of each collision sphere (centres ``x = (x, y, z)``)
    to everything it may hit: the scene (``sdf - r``), the fixed spheres and the arm's own
    paired spheres (``||c_a - c_b|| - r_a - r_b``), the fixed distance grid (``phi - r``);
    negative when penetrating. Shapes are static, so an absent kind (F = 0, P = 0, no
    grid) costs nothing."""
    d = sdf.sphere_distance_xyz(problem.scene, x, radii)
    if problem.fixed_radii.shape[0]:
        d = jnp.minimum(d, _fixed_distance(x, radii, problem.fixed_centres.astype(d.dtype),
                                           problem.fixed_radii.astype(d.dtype)))
    if problem.self_pairs.shape[0]:
        d = jnp.minimum(d, _self_distance(x, radii, problem.self_pairs))
    if problem.self_blocks is not None:
        d = jnp.minimum(d, block_clearance(problem.self_blocks, x, radii))
    if problem.fixed_grid is not None:
        d = jnp.minimum(d, grid_distance_xyz(problem.fixed_grid, x) - radii)
    return d


def body_clearance(problem: MotionProblem, q: jax.Array) -> jax.Array:
    """Signed clearance of each collision sphere (..., S) [m] at configuration(s) q."""
    c = sphere_centres(problem.chain, q)
    x = (c[..., 0], c[..., 1], c[..., 2])
    return clearances(problem, x, problem.chain.sphere_radii.astype(q.dtype))


def obstacle_integral(x, d, cost_params, dt):
    """F_obs (eq. 15) of sphere centres ``x = (x, y, z)``, each (n+2, S) [m], with
    clearances ``d`` (n+2, S) [m]: ``sum_t sum_s c(d_ts) |xdot_ts| dt`` [m^2] over the
    interior samples (c from eq. 16 or 17, centred-difference velocities)."""
    v = [centred_velocity(c, dt) for c in x]
    speed = sdf.safe_sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return jnp.sum(sdf.collision_cost(d[1:-1], cost_params) * speed) * dt


def obstacle_cost(problem: MotionProblem, params: ChompParams, xi: jax.Array) -> jax.Array:
    """F_obs (eq. 15): sum over waypoints and spheres of c(d) ||dx/dt|| dt [m^2]."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    kin = kinematics(problem, q, params.dt)
    d = clearances(problem, kin.centres, kin.radii)
    return obstacle_integral(kin.centres, d, params.cost_params, params.dt)


class Costs(NamedTuple):
    """U (eq. 4), its unweighted built-in terms, the unweighted extra terms (tuple) and
    the smallest sphere clearance [m] over the path (a by-product of the same
    evaluation)."""

    objective: jax.Array
    obstacle: jax.Array
    smoothness: jax.Array
    terms: tuple
    min_clearance: jax.Array


def objective(problem: MotionProblem, params: ChompParams, xi: jax.Array,
              terms: tuple = ()) -> Costs:
    """U = w_c F_obs + w_s F_smooth + sum_k weight_k F_k (eq. 4, the extra terms F_k
    plugged in, e.g. w_e F_energy of eq. 5); forward kinematics runs once for all.

    A cost term is any pytree with a ``weight`` and ``__call__(kin: Kinematics) ->
    scalar`` (its unweighted value), in the manner of optax's chained transforms."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    return objective_of(problem, params, xi, kinematics(problem, q, params.dt), terms)


def objective_of(problem: MotionProblem, params: ChompParams, xi: jax.Array,
                 kin: Kinematics, terms: tuple = ()) -> Costs:
    """:func:`objective` with the trajectory's kinematics ``kin`` already computed (a task
    that needs them for its own by-products runs forward kinematics once)."""
    d = clearances(problem, kin.centres, kin.radii)
    f_obs = obstacle_integral(kin.centres, d, params.cost_params, params.dt)
    f_smooth = smoothness_cost(xi, problem.q_start, problem.q_goal, params.dt, params.smoothness)
    values = tuple(t(kin) for t in terms)
    u = params.w_c * f_obs + params.w_s * f_smooth
    for t, v in zip(terms, values, strict=True):
        u = u + t.weight * v
    return Costs(u, f_obs, f_smooth, values, jnp.min(d))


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


class ClipState(NamedTuple):
    """State of :func:`clip_max_abs`: whether the last update was shortened."""

    bound: jax.Array


def clip_max_abs(max_step) -> optax.GradientTransformation:
    """Scale the whole update so no joint changes by more than ``max_step`` [rad]; the
    state records whether it bound (the update exceeded max_step by more than 1e-6 of it,
    a margin that keeps the record the same under vmap's rounding)."""

    def init(params):
        del params
        return ClipState(jnp.asarray(False))

    def update(updates, state, params=None):
        del params, state
        m = jnp.max(jnp.abs(updates))
        out = updates * jnp.minimum(1.0, max_step / jnp.maximum(m, 1e-30))
        return out, ClipState(m > max_step * (1.0 + 1e-6))

    return optax.GradientTransformation(init, update)


def chomp_optimizer(params: ChompParams, bands: jax.Array) -> optax.GradientTransformation:
    """``-(1/eta) A^-1 g`` (eq. 2), then clipped; ``momentum``/``adam`` variants chain
    the same preconditioner with another scaling."""
    pre = precondition_by_metric(bands)
    if params.optimizer in ("chomp", "backtrack"):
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
    xi: jax.Array            # current iterate (n, m)
    u: jax.Array             # U, its costs and gradient at xi
    costs: Costs
    g: jax.Array
    step: jax.Array          # step multiplier of the backtracking variant (1 for chomp)
    opt_state: Any
    it: jax.Array
    best_xi: jax.Array
    best_u: jax.Array
    best_costs: Costs
    found: jax.Array
    done: jax.Array
    converged: jax.Array
    clipped: jax.Array
    fresh: jax.Array         # xi not yet evaluated (the loop's first pass evaluates it)


def min_clearance(problem: MotionProblem, xi: jax.Array) -> jax.Array:
    """Smallest sphere clearance over the waypoints (incl. start/goal) [m]."""
    q = full_trajectory(xi, problem.q_start, problem.q_goal)
    return jnp.min(body_clearance(problem, q))


class _Setup(NamedTuple):
    bands: jax.Array
    opt: Any
    grad_scale: Any
    vg: Any


def _setup(problem: MotionProblem, params: ChompParams, terms: tuple) -> _Setup:
    """The metric's bands, the eq. 2 update chain and U's value-and-gradient of a solve
    (the value's aux: its :class:`Costs`)."""
    bands = metric_bands(params.n, params.smoothness, problem.q_start.dtype)

    def value(xi):
        c = objective(problem, params, xi, terms)
        return c.objective, c

    # the metric A carries 1/dt (1/dt^3 for acceleration): fold it in so that eta is
    # independent of the time step
    grad_scale = params.dt if params.smoothness == "velocity" else params.dt**3
    return _Setup(bands, chomp_optimizer(params, bands), grad_scale,
                  jax.value_and_grad(value, has_aux=True))


def _iteration(problem: MotionProblem, params: ChompParams, su: _Setup, s: _State) -> _State:
    """One iteration of eq. 2 (with the backtracking variant's accept / reject); on the
    first pass (``s.fresh``) only the evaluation of the start (:func:`_first`). U and its
    gradient appear once in the compiled solve, in the loop body (compile time)."""
    backtrack = params.optimizer == "backtrack"
    # the step multiplier scales the gradient (eq. 2 is linear in it), so the max_step
    # safeguard sees the step actually taken
    upd, opt_state = su.opt.update(s.step * s.g * su.grad_scale, s.opt_state, s.xi)
    clipped = opt_state[-1].bound
    moved = project_joint_limits(s.xi + upd, problem.chain.lower, problem.chain.upper,
                                 su.bands)
    xi = jnp.where(s.fresh, s.xi, moved)
    (u, costs), g = su.vg(xi)
    clear = costs.min_clearance
    free_was, free = s.costs.min_clearance > 0.0, clear > 0.0
    reject = backtrack & free_was & (~free | (u > s.u))
    it = s.it + 1
    converged = ((~reject & (jnp.abs(u - s.u) <= params.rel_tol * jnp.abs(s.u)) & free)
                 | (reject & (s.step <= 1.0 / STEP_RANGE))) & (it >= params.min_iters)
    keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(reject, b, a),
                                                   new, old)
    better = ~reject & free & (u < s.best_u)
    pick = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b),
                                                   new, old)
    # halve after a rejected step; double after an accepted, unclipped one taken from a
    # collision-free iterate, up to STEP_RANGE (a step-length search along eq. 2)
    grow = ~reject & free_was & ~clipped
    step = jnp.clip(jnp.where(reject, 0.5 * s.step, jnp.where(grow, 2.0 * s.step, s.step)),
                    1.0 / STEP_RANGE, STEP_RANGE)
    nxt = _State(keep(xi, s.xi), keep(u, s.u), keep(costs, s.costs), keep(g, s.g),
                 step.astype(s.step.dtype), opt_state, it,
                 pick(xi, s.best_xi), pick(u, s.best_u), pick(costs, s.best_costs),
                 s.found | free, converged | (it >= params.max_iters), converged,
                 s.clipped + clipped.astype(jnp.int32), jnp.asarray(False))
    first = _first(s, u, costs, g)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(s.fresh, a, b), first, nxt)


def _first(s: _State, u, costs: Costs, g) -> _State:
    """The state after evaluating the start ``s.xi``: U, its costs and gradient there, no
    iteration counted, the start the best iterate if it is collision-free."""
    free = costs.min_clearance > 0.0
    return s._replace(u=u, costs=costs, g=g, best_u=jnp.where(free, u, s.best_u),
                      best_costs=costs, found=free, fresh=jnp.asarray(False))


def solve_init(problem: MotionProblem, params: ChompParams, terms: tuple = (),
               xi_init: jax.Array | None = None) -> _State:
    """The state of a :func:`solve` before its first iteration (from the straight line or
    ``xi_init``; the loop's first pass evaluates it); with :func:`solve_continue` and
    :func:`solve_result` a solve can run in pieces (a batched sweep drops the members that
    are done between pieces)."""
    q0, q1 = problem.q_start, problem.q_goal
    xi0 = straight_line(q0, q1, params.n) if xi_init is None else xi_init.astype(q0.dtype)
    su = _setup(problem, params, terms)
    shape = jax.eval_shape(su.vg, xi0)[0][1]
    zero = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shape)
    inf = jnp.asarray(jnp.inf, xi0.dtype)
    false = jnp.asarray(False)
    return _State(xi0, inf, zero, jnp.zeros_like(xi0), jnp.asarray(1.0, xi0.dtype),
                  su.opt.init(xi0), jnp.asarray(0, jnp.int32), xi0, inf, zero, false, false,
                  false, jnp.asarray(0, jnp.int32), jnp.asarray(True))


def solve_continue(problem: MotionProblem, params: ChompParams, terms: tuple, state: _State,
                   iters: int | None = None) -> _State:
    """Iterate eq. 2 from ``state`` until the solve is done, or for at most ``iters`` more
    iterations (static; None: until done)."""
    su = _setup(problem, params, terms)
    stop = None if iters is None else state.it + iters
    cond = (lambda s: ~s.done) if stop is None else (lambda s: ~s.done & (s.it < stop))
    return jax.lax.while_loop(cond, lambda s: _iteration(problem, params, su, s), state)


def solve_first(problem: MotionProblem, params: ChompParams, terms: tuple, states: _State,
                skip: jax.Array) -> _State:
    """Iterate a batch of solves (``states`` with a leading start axis, from
    ``jax.vmap(solve_init)``) in lockstep until one of them not in ``skip`` (bool, one per
    start) has converged collision-free, or all are done: restarts that stop at the
    first success, as MoveIt's CHOMP does, instead of waiting for the slowest start.
    Called again with the winners in ``skip`` it goes on from where it stopped."""
    su = _setup(problem, params, terms)
    step = jax.vmap(lambda s: _iteration(problem, params, su, s))

    def body(s: _State) -> _State:
        new = step(s)
        hold = lambda a, b: jnp.where(s.done.reshape(s.done.shape + (1,) * (a.ndim - 1)),
                                      b, a)
        return jax.tree_util.tree_map(hold, new, s)

    cond = lambda s: ~jnp.all(s.done) & ~jnp.any(s.converged & s.found & ~skip)
    return jax.lax.while_loop(cond, body, states)


def solve_result(problem: MotionProblem, params: ChompParams, terms: tuple,
                 state: _State) -> MotionResult:
    """The :class:`MotionResult` of a solve's state: the best collision-free iterate (the
    last one if none was collision-free) and its costs (kept from its evaluation)."""
    q0, q1 = problem.q_start, problem.q_goal
    xi = jnp.where(state.found, state.best_xi, state.xi)
    costs = jax.tree_util.tree_map(lambda a, b: jnp.where(state.found, a, b),
                                   state.best_costs, state.costs)
    return MotionResult(
        trajectory=full_trajectory(xi, q0, q1),
        objective=costs.objective,
        obstacle_cost=costs.obstacle,
        smoothness_cost=costs.smoothness,
        term_costs=costs.terms,
        iterations=state.it,
        converged=state.converged,
        clipped_fraction=state.clipped / jnp.maximum(state.it, 1),
        collision_free=costs.min_clearance > 0.0,
        min_clearance=costs.min_clearance,
    )


@jax.jit
def solve(problem: MotionProblem, params: ChompParams, terms: tuple = (),
          xi_init: jax.Array | None = None) -> MotionResult:
    """Covariant CHOMP (eq. 2) on U = w_c F_obs + w_s F_smooth + the extra ``terms``.

    ``xi <- xi - (1/eta) A^-1 grad U`` from the straight line (or ``xi_init``, (n, m)),
    under ``lax.while_loop`` until ``max_iters`` or, after ``min_iters``, a relative
    change of U below ``rel_tol`` while collision-free (``converged``). ``max_step`` is a
    safeguard: an update that would move a joint further is shortened, and the share of
    such iterations is returned (``clipped_fraction``). Keeps the best collision-free
    iterate and discards trajectories in collision (paper, sec. 6.1); if none was
    collision-free, the last iterate is returned with ``collision_free = False``.

    ``optimizer="backtrack"`` applies that discard rule to every step instead of only to
    the result, with a step-length search along the eq. 2 direction: from a
    collision-free iterate, a step into collision or one that raises U is rejected and
    the step multiplier halved; after an accepted step that the safeguard did not clip it
    doubles (the multiplier stays within [1/STEP_RANGE, STEP_RANGE] of eq. 2's
    ``1/eta``). It has also converged when no step of 1/STEP_RANGE of the eq. 2 step is
    admissible (a minimum of U on the boundary of the collision-free set).
    """
    state = solve_init(problem, params, terms, xi_init)
    return solve_result(problem, params, terms,
                        solve_continue(problem, params, terms, state))
