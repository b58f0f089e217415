"""One step of the ring assembly (sec. 5) on the optimiser core: the moving arm, the other
arm fixed, the ring's energy as a plugged-in cost term (eqs. 4, 5, 7-14).

:class:`StepProblem` holds what the step needs beyond a :class:`~chompjax.functional.
MotionProblem`: the ring, the fixed arm's grasp points and collision spheres, the cylinder
frame and the ring's state (the catch). :func:`solve_step` turns it into a motion problem
(the other arm's spheres as fixed bodies: sphere-sphere distance in the same cost eq. 16 /
17 as the scene) plus a :class:`RingEnergyTerm` with weight ``w_e`` and calls
:func:`chompjax.functional.solve`. With ``w_e = 0`` (a concrete number) the term is left
out, so plain CHOMP does not evaluate the ring model.

``F_energy = sum_t U(q_t) ||qdot_t|| dt`` (eq. 5, U = 1/2 k x_d^2 from eqs. 7-14 with the
other arm's grasp points fixed), in J rad, over the interior samples.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import functional as fn
from chompjax import ring_energy as re
from chompjax.distance_grid import DistanceGrid
from chompjax.functional import ChompParams
from chompjax.kinematics import ArmChain, link_transforms


def _empty(*shape, dtype=jnp.float64):
    return dataclasses.field(default_factory=lambda: jnp.zeros(shape, dtype))


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["chain", "scene", "q_start", "q_goal", "ring", "other_in", "other_out",
                 "cyl_rot", "cyl_origin", "cyl_radius", "cyl_height", "strand_axis",
                 "strand_sign", "ring_state", "other_centres", "other_radii", "self_pairs",
                 "other_grid", "moving_is_left"],
    meta_fields=["ring_model"],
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
      other_centres, other_radii: the fixed arm's collision spheres, world (F, 3), (F,)
        [m] (F = 0: the arm-arm term is off).
      self_pairs: (P, 2) sphere index pairs of the moving arm checked for self-collision.
      other_grid: the fixed arm's spheres as a distance field
        (:class:`chompjax.distance_grid.DistanceGrid`) or None; the planner's arm-arm
        term (other_centres then empty).
      moving_is_left: the moving arm is the left one (bool; data, so that one
        compiled solver serves both arms).
      ring_model: the deformation model, ``"paper"`` (eq. 9), ``"held"`` (each spring
        its own rest length) or ``"sliding"`` (eq. 9 through an eyelet on each grasp
        segment; :func:`chompjax.ring_energy.deformation_from_lengths`).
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
    ring_state: re.RingState = dataclasses.field(default_factory=re.RingState.initial)
    other_centres: jax.Array = _empty(0, 3)
    other_radii: jax.Array = _empty(0)
    self_pairs: jax.Array = _empty(0, 2, dtype=jnp.int32)
    other_grid: DistanceGrid | None = None
    moving_is_left: bool = True
    ring_model: str = "paper"


class StepResult(NamedTuple):
    """Result of one step solve (a pytree; batched under vmap).

    trajectory: (n + 2, m) including start and goal [rad]; objective: U (eq. 4);
    obstacle_cost, smoothness_cost, energy_cost: unweighted F_obs, F_smooth, F_energy;
    iterations; converged (the stopping rule ended it, not max_iters); clipped_fraction
    (share of iterations the max_step safeguard bound); collision_free (bool);
    min_clearance [m]; max_deformation: max x_d [m].
    """

    trajectory: jax.Array
    objective: jax.Array
    obstacle_cost: jax.Array
    smoothness_cost: jax.Array
    energy_cost: jax.Array
    iterations: jax.Array
    converged: jax.Array
    clipped_fraction: jax.Array
    collision_free: jax.Array
    min_clearance: jax.Array
    max_deformation: jax.Array


# --------------------------------------------------------------------------------------
# Grasp points and the ring's deformation along a trajectory
# --------------------------------------------------------------------------------------
def _grasp_points(problem, grasp_transform):
    """Inside and outside grasp points (..., 3) [m], cylinder frame, of the moving gripper
    from its grasp-frame transform (..., 3, 4)."""
    p, r = grasp_transform[..., 3], grasp_transform[..., :3]
    half = 0.5 * problem.ring.g_w * problem.strand_sign
    s = r @ problem.strand_axis.astype(p.dtype)
    to_cyl = lambda x: (x - problem.cyl_origin) @ problem.cyl_rot
    return to_cyl(p - half * s), to_cyl(p + half * s)


def grasp_points(problem: StepProblem, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Inside and outside grasp points of the moving gripper in the cylinder frame
    (..., 3) [m] (Fig. 2): the ends of the held piece of width g_w."""
    return _grasp_points(problem, link_transforms(problem.chain, q)[problem.chain.grasp_link])


def _lengths(problem, g_in, g_out):
    """The spring lengths (l_in, l_out) [m] (eqs. 11-14) with the other arm's grasp points."""
    o_in = jnp.broadcast_to(problem.other_in, g_in.shape)
    o_out = jnp.broadcast_to(problem.other_out, g_out.shape)
    # the moving arm's side is data (one compiled solver serves both arms): select
    left = jnp.asarray(problem.moving_is_left)
    args = (jnp.where(left, g_in, o_in), jnp.where(left, g_out, o_out),
            jnp.where(left, o_in, g_in), jnp.where(left, o_out, g_out))
    return re.spring_lengths(*args, problem.ring, problem.cyl_radius, problem.cyl_height,
                             state=problem.ring_state, model=problem.ring_model)


def deformation(problem: StepProblem, q: jax.Array) -> jax.Array:
    """Ring deformation x_d (eq. 9, or the firm grasp's) [m] at configuration(s) q (..., m)."""
    return re.deformation_from_lengths(*_lengths(problem, *grasp_points(problem, q)),
                                       problem.ring, problem.ring_model)


def ring_potential(problem: StepProblem, q: jax.Array) -> jax.Array:
    """U(q) [J] (eq. 7: 1/2 k max(x_d, 0)^2; per spring with ``ring_model="held"``)."""
    return re.energy_from_lengths(*_lengths(problem, *grasp_points(problem, q)),
                                  problem.ring, problem.ring_model)


# --------------------------------------------------------------------------------------
# The ring energy as a cost term of the core
# --------------------------------------------------------------------------------------
@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["weight", "problem"],
    meta_fields=["grasp_link"],
)
@dataclasses.dataclass(frozen=True)
class RingEnergyTerm:
    """F_energy (eq. 5) as a cost term: ``sum_t U(q_t) ||qdot_t|| dt`` [J rad] over the
    interior samples, U from eqs. 7-14 with the other arm's grasp points fixed.

    Attributes:
      weight: w_e (eq. 4); problem: the :class:`StepProblem` (ring, cylinder, other arm,
      ring state); grasp_link: static element index of the grasp frame in the chain.
    """

    weight: Any
    problem: StepProblem
    grasp_link: int = -1

    def lengths(self, kin: fn.Kinematics) -> tuple[jax.Array, jax.Array]:
        """Spring lengths (l_in, l_out), each (n,) [m], at the interior samples."""
        g_in, g_out = _grasp_points(self.problem, kin.transforms[self.grasp_link][1:-1])
        return _lengths(self.problem, g_in, g_out)

    def deformation(self, lengths) -> jax.Array:
        """x_d (n,) [m] from the interior samples' :meth:`lengths`."""
        return re.deformation_from_lengths(*lengths, self.problem.ring, self.problem.ring_model)

    def energy(self, kin: fn.Kinematics, lengths) -> jax.Array:
        """F_energy (eq. 5) [J rad] from the interior samples' :meth:`lengths`."""
        u = re.energy_from_lengths(*lengths, self.problem.ring, self.problem.ring_model)
        speed = sdf.safe_norm(fn.centred_velocity(kin.q, kin.dt), axis=-1)
        return jnp.sum(u * speed) * kin.dt

    def __call__(self, kin: fn.Kinematics) -> jax.Array:
        return self.energy(kin, self.lengths(kin))


def energy_term(problem: StepProblem, weight) -> RingEnergyTerm:
    """The step's :class:`RingEnergyTerm` with weight ``weight`` (w_e)."""
    return RingEnergyTerm(weight, problem, problem.chain.grasp_link)


def motion_problem(problem: StepProblem) -> fn.MotionProblem:
    """The core's view of a step: the moving arm, the scene, the other arm's spheres as
    fixed bodies (spheres, or their distance grid) and the self-collision pairs (no ring
    fields)."""
    return fn.MotionProblem(problem.chain, problem.scene, problem.q_start, problem.q_goal,
                            problem.other_centres, problem.other_radii, problem.self_pairs,
                            problem.other_grid)


def _is_zero(w) -> bool:
    """Whether a weight is a concrete zero (then its term is left out)."""
    if isinstance(w, jax.core.Tracer):
        return False
    try:
        return bool(np.all(np.asarray(w) == 0.0))
    except (TypeError, ValueError):
        return False


def step_terms(problem: StepProblem, params: ChompParams) -> tuple:
    """The extra cost terms of a step: the ring energy, unless ``w_e`` is a concrete 0."""
    return () if _is_zero(params.w_e) else (energy_term(problem, params.w_e),)


# --------------------------------------------------------------------------------------
# Values of the step objective (also used by the oracle tests and benchmarks)
# --------------------------------------------------------------------------------------
def _kin(problem, params, xi):
    q = fn.full_trajectory(xi, problem.q_start, problem.q_goal)
    return fn.kinematics(motion_problem(problem), q, params.dt)


def obstacle_cost(problem: StepProblem, params: ChompParams, xi: jax.Array) -> jax.Array:
    """F_obs (eq. 15) [m^2] of the step (scene and the other arm's spheres)."""
    return fn.obstacle_cost(motion_problem(problem), params, xi)


def energy_cost(problem: StepProblem, params: ChompParams, xi: jax.Array) -> jax.Array:
    """F_energy (eq. 5): sum over waypoints of U(q_t) ||dq/dt|| dt [J rad]."""
    return energy_term(problem, 1.0)(_kin(problem, params, xi))


def min_clearance(problem: StepProblem, xi: jax.Array) -> jax.Array:
    """Smallest sphere clearance over the waypoints (incl. start/goal) [m]."""
    return fn.min_clearance(motion_problem(problem), xi)


class Costs(NamedTuple):
    """U (eq. 4), its unweighted terms, the smallest sphere clearance [m] and the largest
    deformation x_d [m] over the path."""

    objective: jax.Array
    obstacle: jax.Array
    smoothness: jax.Array
    energy: jax.Array
    min_clearance: jax.Array
    max_deformation: jax.Array


def objective(problem: StepProblem, params: ChompParams, xi: jax.Array) -> Costs:
    """U = w_c F_obs + w_s F_smooth + w_e F_energy (eq. 4) and its unweighted terms."""
    kin = _kin(problem, params, xi)                 # forward kinematics once for all
    term = energy_term(problem, params.w_e)
    ls = term.lengths(kin)
    xd = term.deformation(ls)
    f_energy = term.energy(kin, ls)
    c = fn.objective_of(motion_problem(problem), params, xi, kin)
    return Costs(c.objective + params.w_e * f_energy, c.obstacle, c.smoothness, f_energy,
                 c.min_clearance, jnp.max(xd))


@jax.jit
def _energy_and_max_deformation(problem, params, traj):
    kin = fn.kinematics(motion_problem(problem), traj, params.dt)
    term = energy_term(problem, 1.0)
    ls = term.lengths(kin)
    return term.energy(kin, ls), jnp.max(term.deformation(ls))


# --------------------------------------------------------------------------------------
# The solve
# --------------------------------------------------------------------------------------
def solve_step(problem: StepProblem, params: ChompParams,
               xi_init: jax.Array | None = None) -> StepResult:
    """Plan one assembly step with covariant CHOMP (eq. 2) on the objective of eq. 4.

    :func:`chompjax.functional.solve` on :func:`motion_problem` with the ring energy term
    (:func:`step_terms`); F_energy and the largest x_d of the returned trajectory are
    evaluated once afterwards (also when ``w_e = 0``, for the report).
    """
    r = fn.solve(motion_problem(problem), params, step_terms(problem, params), xi_init)
    return step_result(problem, params, r)


def step_result(problem: StepProblem, params: ChompParams, r: fn.MotionResult) -> StepResult:
    """The :class:`StepResult` of the core's result ``r``: F_energy and the largest x_d of
    its trajectory evaluated once (also when ``w_e = 0``, for the report)."""
    f_energy, xd = _energy_and_max_deformation(problem, params, r.trajectory)
    return StepResult(
        trajectory=r.trajectory,
        objective=r.objective,
        obstacle_cost=r.obstacle_cost,
        smoothness_cost=r.smoothness_cost,
        energy_cost=f_energy,
        iterations=r.iterations,
        converged=r.converged,
        clipped_fraction=r.clipped_fraction,
        collision_free=r.collision_free,
        min_clearance=r.min_clearance,
        max_deformation=xd,
    )


def solve_step_batch(problem: StepProblem, params: ChompParams) -> StepResult:
    """Solve one step for a batch of parameters: every array leaf of ``params`` with a
    leading batch axis; one vmapped, jitted call."""
    p_axes = jax.tree_util.tree_map(lambda x: 0 if jnp.ndim(x) > 0 else None, params)
    return jax.jit(jax.vmap(solve_step, in_axes=(None, p_axes)))(problem, params)
