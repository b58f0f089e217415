"""Autodiff of the discrete functionals against the hand-derived NumPy oracle.

``jax.grad`` of the discrete F_obs / F_energy (Riemann sums with weight dt) approximates
(functional gradient) * dt; the oracle (:mod:`chompjax.reference`) evaluates the
functional gradients of Quinlan / Zucker (obstacle) and paper eq. 6 (energy) in closed
form. The relative error over the interior waypoints (0.1 < s < 0.9) must be below
``C / n`` for n = 50, 100, 200, 400 (C stated per functional below), fall at least 4x
from n = 50 to n = 400 (the discretisation error is O(1/n), O(1/n^2) where the integrand
is smooth), and be below a fixed threshold at n = 400.

Waypoints where the integrand is not differentiable along the path are excluded, since
there the functional gradient is not defined and the discrete one differs by O(1):

* obstacle: a sphere whose cylinder-SDF gradient switches between the radial and the
  axial formula within samples t-1..t+1 (the SDF's medial-surface / rim-edge kink,
  :func:`chompjax.reference.cylinder_region`);
* energy: U(q) has documented jumps (the s_in wrap switch at z = 0) and kinks (mode
  changes); a waypoint is kept if ``U_{t+1} - U_{t-1} = grad U_t . (q_{t+1} - q_{t-1})``
  holds to ``0.1 |grad U| |dq|^2`` (a smooth U gives O(|dq|^3), a kink O(|dq|)),
  computed from the oracle's own U values and finite-difference grad U only.

The kept fraction is asserted so that the comparison cannot become vacuous.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chompjax import collision_sdf as sdf
from chompjax import functional as F
from chompjax import reference as R
from chompjax import ring_step as RS
from chompjax.kinematics import link_frames, sphere_centres

NS = (50, 100, 200, 400)
WINDOW = (0.1, 0.9)
# relative-error tolerance C / n (tightens with n) and the threshold at n = 400
OBS_C, OBS_MAX = 2.5, 1e-3
ENERGY_C, ENERGY_MAX = 0.25, 2e-4

_grad_obs = jax.jit(jax.grad(RS.obstacle_cost, argnums=2))
_grad_energy = jax.jit(jax.grad(RS.energy_cost, argnums=2))
_grad_smooth = jax.jit(jax.grad(F.smoothness_cost), static_argnums=4)


def _straight(problem, n):
    return np.asarray(F.straight_line(problem.q_start, problem.q_goal, n))


def _perturbed(problem, n):
    """A smooth trajectory off the straight line (fixed shape in s, so it converges)."""
    s = np.arange(1, n + 1) / (n + 1)
    a1 = np.array([0.1, -0.05, 0.08, 0.1, -0.1, 0.05, 0.1])
    a2 = np.array([-0.03, 0.04, 0.02, -0.05, 0.03, -0.04, 0.02])
    return (_straight(problem, n) + np.sin(np.pi * s)[:, None] * a1
            + np.sin(2 * np.pi * s)[:, None] * a2)


TRAJ = {"straight": _straight, "perturbed": _perturbed}


def _window(n):
    s = np.arange(1, n + 1) / (n + 1)
    return (s > WINDOW[0]) & (s < WINDOW[1])


def _obstacle_regular(problem, params, xi):
    """Waypoints with no active sphere crossing a cylinder-SDF kink in t-1..t+1."""
    q = R._full(xi, problem.q_start, problem.q_goal)
    x = R.sphere_centres(problem.chain, q)
    reg = R.cylinder_region(x, *R._single_cylinder(problem.scene))
    d, _ = R.sphere_distance(problem, x)
    active = R.collision_cost(d, params.eps, params.d_clear, params.cost_form) > 0
    w = np.stack([reg[:-2], reg[1:-1], reg[2:]])
    kink = np.any(w == 0, axis=0) & np.any(w == 1, axis=0)
    act = active[:-2] | active[1:-1] | active[2:]
    return ~np.any(kink & act, axis=1)


def _energy_regular(problem, xi):
    """Waypoints where U is smooth along the path (see the module docstring)."""
    q = R._full(xi, problem.q_start, problem.q_goal)
    u = R.ring_potential(problem, q)
    gu = R.ring_potential_gradient_fd(problem, q[1:-1])
    dq = q[2:] - q[:-2]
    defect = np.abs(u[2:] - u[:-2] - np.sum(gu * dq, axis=-1))
    return defect <= 0.1 * np.linalg.norm(gu, axis=-1) * np.sum(dq * dq, axis=-1) + 1e-14


def _rel_err(a, b, mask):
    return float(np.linalg.norm((a - b)[mask]) / np.linalg.norm(b[mask]))


# --------------------------------------------------------------------------------------
# Kinematics, SDF and costs
# --------------------------------------------------------------------------------------
def _configs(problem, k=16, seed=0):
    lo = np.where(np.isfinite(problem.chain.lower), problem.chain.lower, -np.pi)
    hi = np.where(np.isfinite(problem.chain.upper), problem.chain.upper, np.pi)
    q = np.random.default_rng(seed).uniform(lo, hi, size=(k, len(lo)))
    return np.concatenate([q, _perturbed(problem, 8)])


def test_numpy_fk_matches_link_frames(pr2_step):
    q = _configs(pr2_step)
    r_np, p_np = R.link_frames(pr2_step.chain, q)
    r_jx, p_jx = link_frames(pr2_step.chain, jnp.asarray(q))
    np.testing.assert_allclose(r_np, np.asarray(r_jx), rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_np, np.asarray(p_jx), rtol=0, atol=1e-12)
    x = R.sphere_centres(pr2_step.chain, q)
    np.testing.assert_allclose(x, np.asarray(sphere_centres(pr2_step.chain, jnp.asarray(q))),
                               rtol=0, atol=1e-12)


def test_hand_jacobian_matches_jacfwd(pr2_step):
    chain = pr2_step.chain
    jac_fwd = jax.jit(jax.vmap(jax.jacfwd(lambda q: sphere_centres(chain, q))))
    q = _configs(pr2_step, seed=1)
    x, jac = R.sphere_jacobians(chain, q)
    np.testing.assert_allclose(jac, np.asarray(jac_fwd(jnp.asarray(q))), rtol=0, atol=1e-12)
    # a point of the grasp link (the last link: every joint moves it)
    g = chain.grasp_link
    pt = np.array([0.01, -0.02, 0.03])

    def f(q):
        rots, poss = link_frames(chain, q)
        return rots[g] @ pt + poss[g]

    jg = R.point_jacobian(chain, q[0], g, pt)
    np.testing.assert_allclose(jg, np.asarray(jax.jacfwd(f)(jnp.asarray(q[0]))), atol=1e-12)
    # a point of the first link only moves with joint 0
    j0 = R.point_jacobian(chain, q[0], 0, pt)
    assert np.all(j0[:, 1:] == 0.0) and np.any(j0[:, 0] != 0.0)


def test_cylinder_sdf_and_gradient(pr2_step):
    scene = pr2_step.scene
    cyl = R._single_cylinder(scene)
    rng = np.random.default_rng(2)
    x = cyl[0] + rng.uniform(-0.2, 0.2, size=(500, 3))
    d, g = R.cylinder_sdf(x, *cyl)
    assert np.any(d < 0) and np.any(d > 0)
    np.testing.assert_allclose(d, np.asarray(sdf.scene_sdf(scene, jnp.asarray(x))), atol=1e-12)
    g_jx = jax.jit(jax.vmap(jax.grad(sdf.scene_sdf, argnums=1), in_axes=(None, 0)))(
        scene, jnp.asarray(x))
    np.testing.assert_allclose(g, np.asarray(g_jx), atol=1e-10)
    with pytest.raises(ValueError, match="exactly one cylinder"):
        R._single_cylinder(sdf.make_scene())


@pytest.mark.parametrize("form", sdf.COST_FORMS)
def test_collision_cost_and_derivative(form):
    eps, d_clear = 0.02, 0.015 if form == "proposed" else 0.02
    d = np.linspace(-0.1, 0.06, 641) + 1.3e-5   # avoid the branch points exactly
    p = sdf.CollisionCostParams(eps=eps, d_clear=d_clear, form=form)
    c_jx = sdf.collision_cost(jnp.asarray(d), p)
    dc_jx = jax.vmap(jax.grad(lambda v: sdf.collision_cost(v, p)))(jnp.asarray(d))
    np.testing.assert_allclose(R.collision_cost(d, eps, d_clear, form), np.asarray(c_jx),
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(R.collision_cost_derivative(d, eps, d_clear, form),
                               np.asarray(dc_jx), rtol=1e-12, atol=1e-15)


def test_ring_potential_fd_gradient_matches_autodiff(pr2_step):
    """The oracle's finite-difference grad U against jax.grad of U (smooth waypoints)."""
    xi = _perturbed(pr2_step, 50)
    keep = _energy_regular(pr2_step, xi)
    gu = R.ring_potential_gradient_fd(pr2_step, xi)
    g_jx = jax.jit(jax.vmap(jax.grad(RS.ring_potential, argnums=1), in_axes=(None, 0)))(
        pr2_step, jnp.asarray(xi))
    assert keep.sum() >= 40 and np.linalg.norm(gu[keep]) > 1.0
    np.testing.assert_allclose(gu[keep], np.asarray(g_jx)[keep], rtol=1e-6, atol=1e-6)


# --------------------------------------------------------------------------------------
# Functional gradients
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", F.SMOOTHNESS)
@pytest.mark.parametrize("traj", sorted(TRAJ))
def test_smoothness_gradient_exact(pr2_step, traj, kind):
    """The smoothness gradient (A xi + b) / dt is exact (equal up to rounding)."""
    for n in (5, 50):
        xi = TRAJ[traj](pr2_step, n)
        ad = np.asarray(_grad_smooth(jnp.asarray(xi), pr2_step.q_start, pr2_step.q_goal,
                                     0.01, kind))
        ref = R.smoothness_gradient(xi, pr2_step.q_start, pr2_step.q_goal, 0.01, kind)
        scale = 0.01 ** (-1 if kind == "velocity" else -3)   # size of one unit difference
        np.testing.assert_allclose(ad, ref, rtol=1e-12, atol=1e-12 * scale)
        # and it is dt times the functional gradient -xi'' (xi'''' for acceleration)
        np.testing.assert_allclose(
            0.01 * R.smoothness_functional_gradient(xi, pr2_step.q_start, pr2_step.q_goal,
                                                    0.01, kind), ref, rtol=1e-14)
    # dense form with metric_dense: (A xi + b) / dt for the velocity prior
    if kind == "velocity":
        b = np.zeros_like(xi)
        b[0], b[-1] = -np.asarray(pr2_step.q_start), -np.asarray(pr2_step.q_goal)
        np.testing.assert_allclose((R.metric_dense(n) @ xi + b) / 0.01, ref,
                                   rtol=1e-10, atol=1e-9)


def _convergence(problem, traj, functional, form="proposed"):
    errs, kept = [], []
    for n in NS:
        params = F.ChompParams(n=n, cost_form=form)
        xi = TRAJ[traj](problem, n)
        if functional == "obstacle":
            ad = np.asarray(_grad_obs(problem, params, jnp.asarray(xi)))
            ref = params.dt * R.obstacle_functional_gradient(problem, params, xi)
            mask = _window(n) & _obstacle_regular(problem, params, xi)
        else:
            ad = np.asarray(_grad_energy(problem, params, jnp.asarray(xi)))
            ref = params.dt * R.energy_functional_gradient(problem, params, xi)
            mask = _window(n) & _energy_regular(problem, xi)
        errs.append(_rel_err(ad, ref, mask))
        kept.append(mask.sum() / _window(n).sum())
    return np.array(errs), np.array(kept)


def _check_convergence(errs, kept, c, final_max):
    ns = np.array(NS)
    report = ", ".join(f"n={n}: {e:.2e} (kept {k:.0%})" for n, e, k in zip(ns, errs, kept))
    print(report)
    assert np.all(errs <= c / ns), report
    assert errs[-1] <= final_max, report
    assert errs[-1] <= errs[0] / 4.0, report          # at least ~1/n^(2/3); 1/n gives 8x
    assert np.all(kept >= 0.3) and kept[-1] >= 0.8, report


@pytest.mark.parametrize("form", sdf.COST_FORMS)
@pytest.mark.parametrize("traj", sorted(TRAJ))
def test_obstacle_gradient_converges_to_functional_gradient(pr2_step, traj, form):
    # the obstacle cost is active: spheres penetrate the cylinder along the path
    xi = TRAJ[traj](pr2_step, 50)
    d, _ = R.sphere_distance(pr2_step, R.sphere_centres(pr2_step.chain, xi))
    assert np.sum(d < 0) > 20 and np.sum(d < 0.02) > 50
    errs, kept = _convergence(pr2_step, traj, "obstacle", form)
    _check_convergence(errs, kept, OBS_C, OBS_MAX)


@pytest.mark.parametrize("traj", sorted(TRAJ))
def test_energy_gradient_converges_to_eq6(pr2_step, traj):
    """Eq. 6 structure (projection, curvature, speed), U a black box (value only)."""
    xi = TRAJ[traj](pr2_step, 50)
    assert np.sum(R.ring_potential(pr2_step, xi) > 1e-3) > 15   # the ring is stretched
    errs, kept = _convergence(pr2_step, traj, "energy")
    _check_convergence(errs, kept, ENERGY_C, ENERGY_MAX)


# --------------------------------------------------------------------------------------
# The NumPy CHOMP loop against the JAX solver
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("w_e,tol", [(0.0, 2e-3), (1e-3, 0.1)])
def test_chomp_numpy_matches_solver_first_iterations(pr2_step, w_e, tol):
    """Two iterations: the displacement from the straight line agrees to ``tol``
    (relative). With the energy term on, the discrete gradient also sees U's jumps (the
    s_in wrap switch at z = 0) as point forces (U_{t+1} - U_{t-1}) / 2 that eq. 6 has
    not, so the agreement is looser (measured ~4 %)."""
    n = 100
    params = F.ChompParams(n=n, max_iters=2, min_iters=2, w_e=w_e)
    res = RS.solve_step(pr2_step, params)
    ref = R.chomp_numpy(pr2_step, params)
    x0 = _straight(pr2_step, n)
    dj = np.asarray(res.trajectory)[1:-1] - x0
    dn = ref.trajectory[1:-1] - x0
    assert np.max(np.abs(dj)) > 0.01
    assert np.linalg.norm(dj - dn) <= tol * np.linalg.norm(dj)
    assert int(res.iterations) == int(ref.iterations) == 2
    assert bool(res.collision_free) == bool(ref.collision_free)
    np.testing.assert_allclose(ref.objective, float(res.objective), rtol=tol)
    np.testing.assert_array_equal(ref.trajectory[[0, -1]], np.asarray(res.trajectory)[[0, -1]])


def test_chomp_numpy_validates_optimizer(pr2_step):
    with pytest.raises(ValueError, match="adam"):
        R.chomp_numpy(pr2_step, F.ChompParams(n=10, optimizer="adam"))
