"""Self-collision pairs as link-pair blocks (chompjax.pair_blocks) and the batched solve
that stops at the first success (functional.solve_first).

References: brute-force sphere-pair distances in NumPy, central finite differences of
the obstacle cost, and the plain per-start solve."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chompjax import functional as F
from chompjax import ring_step as RS
from chompjax.kinematics import sphere_centres
from chompjax.pair_blocks import block_clearance, pair_blocks


def _pairs(chain, rng, count=40):
    """Random sphere pairs of different links."""
    link = np.asarray(chain.sphere_link)
    s = len(link)
    out = set()
    while len(out) < count:
        i, j = rng.integers(0, s, size=2)
        if link[i] != link[j]:
            out.add((int(min(i, j)), int(max(i, j))))
    return np.array(sorted(out), np.int32)


def _brute(x, r, pairs):
    """(T, S) smallest pair gap per sphere, +inf where unpaired, by explicit loops."""
    d = np.full(x.shape[:2], np.inf)
    for i, j in pairs:
        g = np.linalg.norm(x[:, i] - x[:, j], axis=-1) - r[i] - r[j]
        d[:, i] = np.minimum(d[:, i], g)
        d[:, j] = np.minimum(d[:, j], g)
    return d


def test_blocks_equal_brute_force_pairs(pr2_step):
    chain = pr2_step.chain
    pairs = _pairs(chain, np.random.default_rng(0))
    q = np.asarray(F.straight_line(pr2_step.q_start, pr2_step.q_goal, 7))
    x = np.asarray(sphere_centres(chain, jnp.asarray(q)))               # (T, S, 3)
    r = np.asarray(chain.sphere_radii)
    want = _brute(x, r, pairs)
    assert np.isfinite(want).sum() > 10 and np.isinf(want).any()
    # a layout with more blocks than the pairs need, pairs given reversed and twice
    layout = np.concatenate([pairs, _pairs(chain, np.random.default_rng(1))])
    for b in (pair_blocks(pairs, chain.sphere_link),
              pair_blocks(np.concatenate([pairs[:, ::-1], pairs]), chain.sphere_link, layout)):
        assert b.n_pairs == len(pairs)
        got = np.asarray(block_clearance(b, (x[..., 0], x[..., 1], x[..., 2]), r))
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        fin = np.isfinite(want)
        np.testing.assert_allclose(got[fin], want[fin], atol=1e-12)
    assert len(pair_blocks(pairs, chain.sphere_link, layout).blocks) >= \
        len(pair_blocks(pairs, chain.sphere_link).blocks)
    # two halves of the arm as coarse labels: the pairs between them as one block
    half = np.asarray(chain.sphere_link) >= np.median(np.asarray(chain.sphere_link))
    two = pair_blocks(pairs, chain.sphere_link, coarse=half.astype(int))
    assert len(two.blocks) < len(pair_blocks(pairs, chain.sphere_link).blocks)
    got = np.asarray(block_clearance(two, (x[..., 0], x[..., 1], x[..., 2]), r))
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], atol=1e-12)


def test_blocks_refuse_bad_indices(pr2_step):
    link = pr2_step.chain.sphere_link
    with pytest.raises(ValueError, match="pair indices must lie in"):
        pair_blocks(np.array([[0, len(link)]]), link)


def test_blocks_gradient_matches_finite_differences_and_pair_list(pr2_step):
    """The obstacle cost with the pairs as blocks: equal to the same pairs as an index
    list, and its autodiff gradient equal to central differences."""
    mp = RS.motion_problem(pr2_step)
    pairs = _pairs(mp.chain, np.random.default_rng(2), count=60)
    # shrink the arm's reach so that some pairs come within eps: inflate the radii
    chain = dataclasses.replace(mp.chain, sphere_radii=mp.chain.sphere_radii * 2.0)
    listed = dataclasses.replace(mp, chain=chain, self_pairs=jnp.asarray(pairs))
    blocked = dataclasses.replace(mp, chain=chain,
                                  self_blocks=pair_blocks(pairs, chain.sphere_link))
    params = F.ChompParams(n=10)
    xi = jnp.asarray(F.straight_line(mp.q_start, mp.q_goal, 10)) + 0.01
    f_list = jax.jit(lambda x: F.obstacle_cost(listed, params, x))
    f_blk = jax.jit(lambda x: F.obstacle_cost(blocked, params, x))
    bare = dataclasses.replace(mp, chain=chain)
    f_none = jax.jit(lambda x: F.obstacle_cost(bare, params, x))
    assert float(f_blk(xi)) > float(f_none(xi)) + 1e-6          # the pairs add cost
    np.testing.assert_allclose(float(f_blk(xi)), float(f_list(xi)), rtol=1e-12)
    g = np.asarray(jax.grad(f_blk)(xi))
    np.testing.assert_allclose(g, np.asarray(jax.grad(f_list)(xi)), rtol=1e-9, atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(3):
        v = rng.normal(size=xi.shape)
        h = 1e-6
        fd = (float(f_blk(xi + h * v)) - float(f_blk(xi - h * v))) / (2 * h)
        np.testing.assert_allclose(np.sum(g * v), fd, rtol=1e-5, atol=1e-12)


def test_solve_first_stops_at_the_first_success_and_resumes(pr2_step):
    """A batch of starts: solve_first stops when one converges collision-free; that
    start's iterate equals its own solve at the same iteration count; called again with
    it skipped, the batch goes on."""
    mp = RS.motion_problem(pr2_step)
    params = F.ChompParams(n=12, max_iters=60, min_iters=2, rel_tol=1e-2)
    line = F.straight_line(mp.q_start, mp.q_goal, 12)
    xi0 = jnp.stack([line + 0.3 * jnp.sin(jnp.linspace(0, np.pi, 12))[:, None],
                     line, line - 0.2])
    init = jax.vmap(lambda x: F.solve_init(mp, params, (), x))(xi0)
    run = jax.jit(lambda st, sk: F.solve_first(mp, params, (), st, sk))
    st = run(init, jnp.zeros(3, bool))
    win = np.asarray(st.converged & st.found)
    assert win.sum() >= 1
    its = np.asarray(st.it)
    k = int(np.flatnonzero(win)[0])
    assert its.max() < params.max_iters           # it stopped before the slowest start
    alone = F.solve_continue(mp, params, (), F.solve_init(mp, params, (), xi0[k]),
                             iters=int(its[k]))
    np.testing.assert_allclose(np.asarray(alone.xi), np.asarray(st.xi[k]), atol=1e-12)
    st2 = run(st, jnp.asarray(win))
    assert np.all(np.asarray(st2.it) >= its)
    assert np.asarray(st2.done).all() or (np.asarray(st2.converged & st2.found) & ~win).any()
