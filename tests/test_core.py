"""The optimiser core (chompjax.functional): motion problems with fixed bodies and
self-collision pairs, pluggable cost terms, eq. 2 bookkeeping (converged, clip share).

References are independent: clearances by brute force in NumPy (the oracle's cylinder SDF
and explicit sphere-sphere distances), gradients by central finite differences and by the
hand-derived functional gradient of the oracle (chompjax.reference)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chompjax import functional as F
from chompjax import reference as R
from chompjax import ring_energy as re
from chompjax import ring_step as RS
from chompjax.kinematics import sphere_centres


def _with_fixed(step, k=3, offset=(0.0, 0.06, 0.0), radius=0.03):
    """The canonical step with k fixed spheres beside the moving gripper's path."""
    n = 9
    xi = np.asarray(F.straight_line(step.q_start, step.q_goal, n))
    c = np.asarray(sphere_centres(step.chain, jnp.asarray(xi)))       # (n, S, 3)
    g = c[[2, 4, 6], -1] + np.asarray(offset)                          # near the last sphere
    return dataclasses.replace(step, other_centres=jnp.asarray(g[:k]),
                               other_radii=jnp.full((k,), radius))


def _brute_clearance(problem, q, pairs=()):
    x = R.sphere_centres(problem.chain, q)                             # (T, S, 3)
    r = np.asarray(problem.chain.sphere_radii)
    d, _ = R.cylinder_sdf(x, *R._single_cylinder(problem.scene))
    d = d - r
    for cf, rf in zip(np.asarray(problem.fixed_centres), np.asarray(problem.fixed_radii)):
        d = np.minimum(d, np.linalg.norm(x - cf, axis=-1) - r - rf)
    for i, j in pairs:
        dij = np.linalg.norm(x[:, i] - x[:, j], axis=-1) - r[i] - r[j]
        d[:, i] = np.minimum(d[:, i], dij)
        d[:, j] = np.minimum(d[:, j], dij)
    return d


def test_clearances_match_brute_force(pr2_step):
    step = _with_fixed(pr2_step)
    mp = RS.motion_problem(step)
    S = mp.chain.sphere_radii.shape[0]
    pairs = np.array([[0, S - 1], [1, S - 2], [0, S // 2]], np.int32)
    mp = dataclasses.replace(mp, self_pairs=jnp.asarray(pairs))
    q = np.asarray(F.straight_line(mp.q_start, mp.q_goal, 20))
    got = np.asarray(F.body_clearance(mp, jnp.asarray(q)))
    np.testing.assert_allclose(got, _brute_clearance(mp, q, pairs), atol=1e-10)
    # the fixed spheres are in reach: they decide some clearances, and some negative
    plain = np.asarray(F.body_clearance(RS.motion_problem(pr2_step), jnp.asarray(q)))
    assert np.sum(got < plain - 1e-9) > 5


def test_fixed_and_self_terms_gradient_matches_finite_differences(pr2_step):
    step = _with_fixed(pr2_step, radius=0.05)
    mp = RS.motion_problem(step)
    S = mp.chain.sphere_radii.shape[0]
    mp = dataclasses.replace(mp, self_pairs=jnp.asarray([[0, S - 1], [2, S - 3]], jnp.int32))
    params = F.ChompParams(n=12)
    xi = jnp.asarray(F.straight_line(mp.q_start, mp.q_goal, 12)) + 0.01
    f = jax.jit(lambda x: F.obstacle_cost(mp, params, x))
    g = np.asarray(jax.grad(f)(xi))
    assert np.abs(g).max() > 0
    rng = np.random.default_rng(0)
    for _ in range(4):
        v = rng.normal(size=xi.shape)
        h = 1e-6
        fd = (float(f(xi + h * v)) - float(f(xi - h * v))) / (2 * h)
        np.testing.assert_allclose(np.sum(g * v), fd, rtol=1e-5, atol=1e-12)


def test_fixed_sphere_gradient_matches_oracle(pr2_step):
    """The arm-arm part of F_obs: autodiff (times 1/dt) against the oracle's functional
    gradient, which handles the fixed spheres in closed form."""
    step = _with_fixed(pr2_step, k=1, offset=(0.0, 0.04, 0.0), radius=0.03)
    errs = []
    for n in (50, 200):
        params = F.ChompParams(n=n)
        xi = np.asarray(F.straight_line(step.q_start, step.q_goal, n))
        ad = np.asarray(jax.grad(RS.obstacle_cost, argnums=2)(step, params, jnp.asarray(xi)))
        ref = params.dt * R.obstacle_functional_gradient(step, params, xi)
        s = np.arange(1, n + 1) / (n + 1)
        w = (s > 0.1) & (s < 0.9)
        errs.append(np.linalg.norm((ad - ref)[w]) / np.linalg.norm(ref[w]))
    assert errs[-1] < 0.02 and errs[-1] < errs[0], errs


class _GraspHeight:
    """A user's cost term: the squared height of the grasp frame above z0, summed over
    the trajectory [m^2] (a pytree with a weight and __call__(kin))."""

    def __init__(self, weight, z0, link):
        self.weight, self.z0, self.link = weight, z0, link

    def __call__(self, kin):
        z = kin.transforms[self.link][1:-1, 2, 3]
        return jnp.sum((z - self.z0) ** 2) * kin.dt


jax.tree_util.register_pytree_node(
    _GraspHeight, lambda t: ((t.weight, t.z0), t.link),
    lambda link, ch: _GraspHeight(ch[0], ch[1], link))


def test_a_plugged_in_term_shapes_the_solution(pr2_step):
    mp = RS.motion_problem(pr2_step)
    params = F.ChompParams(n=40, max_iters=60, eta=1.0)
    link = mp.chain.grasp_link
    base = F.solve(mp, params)
    z0 = 1.2                                          # [m], well above the path
    term = _GraspHeight(jnp.asarray(50.0), jnp.asarray(z0), link)
    with_term = F.solve(mp, params, (term,))
    off = F.solve(mp, params, (_GraspHeight(jnp.asarray(0.0), jnp.asarray(z0), link),))
    kin = lambda tr: F.kinematics(mp, tr, params.dt)
    h_base = float(term(kin(base.trajectory)))
    h_term = float(term(kin(with_term.trajectory)))
    assert h_term < 0.9 * h_base                      # the term pulls the gripper up
    assert np.isclose(float(with_term.term_costs[0]), h_term)
    # weight 0 gives the plain solve
    np.testing.assert_allclose(np.asarray(off.trajectory), np.asarray(base.trajectory),
                               atol=1e-9)


def test_plain_chomp_does_not_evaluate_the_ring(pr2_step, monkeypatch):
    calls = []
    real = re.ring_deformation
    monkeypatch.setattr(re, "ring_deformation", lambda *a, **k: calls.append(1) or real(*a, **k))
    params = F.ChompParams(n=17, max_iters=5, w_e=0.0)
    jax.block_until_ready(F.solve(RS.motion_problem(pr2_step), params,
                                  RS.step_terms(pr2_step, params)))
    assert RS.step_terms(pr2_step, params) == ()
    assert calls == []
    assert len(RS.step_terms(pr2_step, dataclasses.replace(params, w_e=1e-3))) == 1


def test_converged_and_clipped_fraction(pr2_step):
    # free space, smoothness only: eq. 2 converges to the straight line and stops early
    mp = RS.motion_problem(pr2_step)
    far = dataclasses.replace(mp, q_goal=mp.q_start + 0.05)
    params = F.ChompParams(n=20, w_c=0.0, w_s=1.0, eta=2.0, max_iters=200, rel_tol=1e-6)
    xi0 = F.straight_line(far.q_start, far.q_goal, 20) + 0.02 * jnp.sin(
        jnp.linspace(0, jnp.pi, 20))[:, None]
    r = F.solve(far, params, (), xi0)
    assert bool(r.converged) and int(r.iterations) < 200
    assert float(r.clipped_fraction) == 0.0
    # a huge step size: the safeguard binds on every iteration, the budget ends the solve
    r2 = F.solve(far, dataclasses.replace(params, eta=1e-6, max_iters=7), (), xi0)
    assert not bool(r2.converged) and int(r2.iterations) == 7
    assert float(r2.clipped_fraction) == 1.0


def test_results_are_finite_with_fixed_spheres(pr2_step):
    step = _with_fixed(pr2_step)
    res = RS.solve_step(step, F.ChompParams(n=30, max_iters=20))
    for name, v in res._asdict().items():
        assert np.all(np.isfinite(np.asarray(v, float))), name


def test_step_solve_in_float32_follows_float64(pr2_step):
    from chompjax import task

    # the step and settings of test_results_are_finite_with_fixed_spheres (one compile)
    step, params = _with_fixed(pr2_step), F.ChompParams(n=30, max_iters=20, dtype="float64")
    r64 = task._solve(step, params)
    r32 = task._solve(step, dataclasses.replace(params, dtype="float32"))
    assert np.asarray(r32.trajectory).dtype == np.float32
    for name, v in r32._asdict().items():
        assert np.all(np.isfinite(np.asarray(v, float))), name
    assert bool(r32.collision_free) == bool(r64.collision_free)
    assert int(r32.iterations) == int(r64.iterations)
    np.testing.assert_allclose(np.asarray(r32.trajectory, float), np.asarray(r64.trajectory),
                               atol=1e-3)
    assert abs(float(r32.max_deformation) - float(r64.max_deformation)) < 1e-4   # [m]
    with pytest.raises(ValueError, match="dtype must be one of.*'float16'"):
        F.ChompParams(dtype="float16")


@pytest.mark.parametrize("bad", ["fixed", "pairs"])
def test_oracle_refuses_what_it_cannot_check(pr2_step, bad):
    step = dataclasses.replace(pr2_step, self_pairs=jnp.asarray([[0, 1]], jnp.int32))
    if bad == "pairs":
        with pytest.raises(ValueError, match="self-collision"):
            R.obstacle_cost(step, F.ChompParams(n=5),
                            np.asarray(F.straight_line(step.q_start, step.q_goal, 5)))
    else:
        step = _with_fixed(pr2_step)
        assert R.obstacle_cost(step, F.ChompParams(n=5),
                               np.asarray(F.straight_line(step.q_start, step.q_goal, 5))) >= 0
