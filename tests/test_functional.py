"""The step planner: metric solve, joint-limit projection, gradients of the functionals,
the covariant solve on the canonical PR2 step, batching and parameter validation.

Compiled solves are shared through module-scoped fixtures (one compile per static
configuration: n = 100, max_iters = 100; ``proposed`` and ``original``; one vmapped).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from chompjax import functional as F
from chompjax import reference as R
from chompjax import ring_step as RS

N = 100
MAX_ITERS = 100
W_E = (0.0, 1e-3, 2e-3)
W_E_2 = (0.5e-3, 1.5e-3, 2.5e-3)
_objective = jax.jit(RS.objective)


def _params(**kw):
    return F.ChompParams(n=N, max_iters=MAX_ITERS, **kw)


def _assert_no_nan(res):
    for name, v in res._asdict().items():
        a = np.asarray(v)
        if np.issubdtype(a.dtype, np.floating):
            assert not np.any(np.isnan(a)), name


# --------------------------------------------------------------------------------------
# Metric and joint limits
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", F.SMOOTHNESS)
@pytest.mark.parametrize("n", [3, 4, 7, 50])
def test_metric_solve_matches_dense(kind, n):
    a = F.metric_dense(n, kind)
    np.testing.assert_array_equal(a, R.metric_dense(n, kind))   # independent construction
    np.testing.assert_array_equal(a, a.T)
    b = np.random.default_rng(n).normal(size=(n, 4))
    x = np.asarray(F.metric_solve(F.metric_bands(n, kind), jnp.asarray(b)))
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a @ x, b, rtol=0, atol=1e-9)


def _limits_case(n=60):
    s = np.linspace(0.0, 1.0, n)[:, None]
    xi = np.concatenate([1.5 * np.sin(np.pi * s), -1.3 * np.sin(2 * np.pi * s),
                         0.2 + 0.0 * s, 3.0 * s], axis=1)
    lower = np.array([-1.0, -1.0, -1.0, -np.inf])
    upper = np.array([1.0, 1.0, 1.0, np.inf])
    return xi, lower, upper


@pytest.mark.parametrize("kind", F.SMOOTHNESS)
def test_project_joint_limits(kind):
    xi, lower, upper = _limits_case()
    n = xi.shape[0]
    bands = F.metric_bands(n, kind)
    out = np.asarray(F.project_joint_limits(jnp.asarray(xi), lower, upper, bands))
    assert np.all(out >= lower) and np.all(out <= upper)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[:, 2:], xi[:, 2:])         # in-limit joints untouched
    # the projection is smooth (A^-1 bumps), not a clip: the violating joint moved at
    # waypoints that were already inside the limits
    inside = np.abs(xi[:, 0]) < 0.9
    assert np.any(np.abs(out[inside, 0] - xi[inside, 0]) > 1e-3)
    ref = R.project_joint_limits(xi, lower, upper, np.linalg.inv(F.metric_dense(n, kind)))
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-9)
    # an in-limit trajectory is returned unchanged
    ok = np.clip(xi, lower + 0.01, upper - 0.01)
    same = np.asarray(F.project_joint_limits(jnp.asarray(ok), lower, upper, bands))
    np.testing.assert_array_equal(same, ok)


def test_project_joint_limits_real_chain(pr2_step):
    chain = pr2_step.chain
    xi = np.asarray(F.straight_line(pr2_step.q_start, pr2_step.q_goal, 30))
    bands = F.metric_bands(30)
    same = np.asarray(F.project_joint_limits(jnp.asarray(xi), chain.lower, chain.upper, bands))
    np.testing.assert_array_equal(same, xi)
    bad = xi.copy()
    bad[10:20, 3] = np.asarray(chain.upper)[3] + 0.2                # elbow past its limit
    out = np.asarray(F.project_joint_limits(jnp.asarray(bad), chain.lower, chain.upper, bands))
    assert np.all(out >= np.asarray(chain.lower)) and np.all(out <= np.asarray(chain.upper))


# --------------------------------------------------------------------------------------
# Gradients of the functionals
# --------------------------------------------------------------------------------------
def _grad_case(problem, n=20):
    s = np.arange(1, n + 1)[:, None] / (n + 1)
    xi = np.asarray(F.straight_line(problem.q_start, problem.q_goal, n))
    return jnp.asarray(xi + 0.05 * np.sin(np.pi * s) * np.linspace(-1.0, 1.0, xi.shape[1]))


@pytest.mark.parametrize("form", ["proposed", "original"])
def test_check_grads_obstacle(pr2_step, form):
    params = F.ChompParams(n=20, cost_form=form)
    xi = _grad_case(pr2_step)
    assert float(RS.obstacle_cost(pr2_step, params, xi)) > 0.0      # active: in collision
    f = jax.jit(lambda x: RS.obstacle_cost(pr2_step, params, x))
    check_grads(f, (xi,), order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-6, rtol=1e-5)


def test_check_grads_energy(pr2_step):
    params = F.ChompParams(n=20)
    xi = _grad_case(pr2_step)
    assert float(RS.energy_cost(pr2_step, params, xi)) > 0.0        # the ring is stretched
    f = jax.jit(lambda x: RS.energy_cost(pr2_step, params, x))
    check_grads(f, (xi,), order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("kind", F.SMOOTHNESS)
def test_check_grads_smoothness(pr2_step, kind):
    xi = _grad_case(pr2_step)
    f = jax.jit(lambda x: F.smoothness_cost(x, pr2_step.q_start, pr2_step.q_goal, 0.01, kind))
    check_grads(f, (xi,), order=1, modes=("fwd", "rev"), eps=1e-6, atol=1e-6, rtol=1e-6)


# --------------------------------------------------------------------------------------
# The covariant solve on the canonical PR2 step
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def solves(pr2_step):
    return {form: RS.solve_step(pr2_step, _params(cost_form=form))
            for form in ("proposed", "original")}


@pytest.mark.parametrize("form", ["proposed", "original"])
def test_solve_step_lowers_objective_and_is_collision_free(pr2_step, solves, form):
    params = _params(cost_form=form)
    res = solves[form]
    line = _objective(pr2_step, params, F.straight_line(pr2_step.q_start, pr2_step.q_goal, N))
    assert float(line.min_clearance) < 0.0                           # the line collides
    assert float(res.objective) < float(line.objective)
    assert bool(res.collision_free)
    assert float(res.min_clearance) > 0.0
    for name in ("objective", "obstacle_cost", "smoothness_cost", "energy_cost",
                 "min_clearance", "max_deformation"):
        assert np.isfinite(float(getattr(res, name))), name
    assert 1 <= int(res.iterations) <= MAX_ITERS
    traj = np.asarray(res.trajectory)
    assert traj.shape == (N + 2, pr2_step.chain.n_joints)
    np.testing.assert_array_equal(traj[0], np.asarray(pr2_step.q_start))
    np.testing.assert_array_equal(traj[-1], np.asarray(pr2_step.q_goal))
    chain = pr2_step.chain
    assert np.all(traj >= np.asarray(chain.lower)) and np.all(traj <= np.asarray(chain.upper))
    _assert_no_nan(res)
    # the reported costs are those of the returned trajectory
    c = _objective(pr2_step, params, jnp.asarray(traj[1:-1]))
    np.testing.assert_allclose(float(c.objective), float(res.objective), rtol=1e-12)
    np.testing.assert_allclose(float(c.min_clearance), float(res.min_clearance), rtol=1e-12)


def test_solve_step_lowers_energy(pr2_step, solves):
    """With w_e > 0 the ring is stretched less than along the straight line."""
    params = _params()
    line = _objective(pr2_step, params, F.straight_line(pr2_step.q_start, pr2_step.q_goal, N))
    assert float(solves["proposed"].energy_cost) < float(line.energy)


# --------------------------------------------------------------------------------------
# Batching
# --------------------------------------------------------------------------------------
def _vmapped_solve(problem, params):
    """The batched solve of :func:`RS.solve_step_batch` (vmap over the array leaves of
    params), built with ``dataclasses.replace`` on the batched leaves only."""
    batched = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)
               if not isinstance(getattr(params, f.name), (str, int))
               and jnp.ndim(getattr(params, f.name)) > 0}
    return jax.vmap(lambda b: RS.solve_step(problem, dataclasses.replace(params, **b)))(batched)


@pytest.fixture(scope="module")
def batch_runs(pr2_step):
    """Two batched solves with different w_e values, counting traces of solve_step's body
    (a Python side effect in the core ``objective``, which runs only while tracing)."""
    calls = []
    real = F.objective

    def counting(*args, **kw):
        calls.append(1)
        return real(*args, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(F, "objective", counting)
        first = jax.block_until_ready(_vmapped_solve(pr2_step, _params(w_e=jnp.array(W_E))))
        n_first, size_first = len(calls), F.solve._cache_size()
        second = jax.block_until_ready(_vmapped_solve(pr2_step, _params(w_e=jnp.array(W_E_2))))
        n_second, size_second = len(calls), F.solve._cache_size()
    return dict(first=first, second=second, traces=(n_first, n_second),
                cache=(size_first, size_second))


def test_batch_matches_single_solves(pr2_step, batch_runs):
    for key, weights in (("first", W_E), ("second", W_E_2)):
        batch = batch_runs[key]
        for i, w in enumerate(weights):
            single = RS.solve_step(pr2_step, _params(w_e=w))
            for name in single._fields:
                a = np.asarray(getattr(batch, name))[i]
                b = np.asarray(getattr(single, name))
                np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-8, err_msg=name)
        _assert_no_nan(batch)
    # the weights matter: the energy term changes the result
    e = np.asarray(batch_runs["first"].energy_cost)
    assert not np.allclose(e[0], e[2])


def test_batch_does_not_retrace(batch_runs):
    n_first, n_second = batch_runs["traces"]
    assert n_first >= 1                      # the counter sees the first trace
    assert n_second == n_first               # new weight values: no retrace
    assert batch_runs["cache"][0] == batch_runs["cache"][1]


def test_solve_step_batch(pr2_step, batch_runs):
    res = RS.solve_step_batch(pr2_step, _params(w_e=jnp.array(W_E)))
    for name in res._fields:
        np.testing.assert_allclose(np.asarray(getattr(res, name)),
                                   np.asarray(getattr(batch_runs["first"], name)),
                                   rtol=1e-8, atol=1e-8, err_msg=name)


# --------------------------------------------------------------------------------------
# Parameter validation
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kw,match", [
    (dict(w_c=-1.0), r"w_c.*-1\.0"),
    (dict(w_e=np.array([0.0, -2.0])), r"w_e.*-2"),
    (dict(eta=float("nan")), r"eta.*nan"),
    (dict(eta=0.0), r"eta.*0\.0"),
    (dict(dt=float("inf")), r"dt.*inf"),
    (dict(cost_form="bogus"), r"cost_form.*'bogus'"),
    (dict(smoothness="jerk"), r"smoothness.*'jerk'"),
    (dict(optimizer="sgd"), r"optimizer.*'sgd'"),
    (dict(n=2), r"n \(waypoints\).*2"),
    (dict(n=10.0), r"n \(waypoints\).*10\.0"),
    (dict(max_iters=0), r"max_iters.*0"),
])
def test_chomp_params_bad_input(kw, match):
    with pytest.raises(ValueError, match=match):
        F.ChompParams(**kw)


def test_chomp_params_good_input_is_a_pytree():
    p = F.ChompParams(w_e=jnp.array(W_E), n=7)
    leaves, tree = jax.tree_util.tree_flatten(p)
    assert len(leaves) == 9
    q = jax.tree_util.tree_unflatten(tree, leaves)
    assert q.n == 7 and q.cost_form == "proposed"
