"""The arm-arm distance grid against the exact sphere-union distance it samples."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chompjax import distance_grid as dg
from chompjax.kinematics import sphere_centres


@pytest.fixture(scope="module")
def arm_grid(pr2):
    """The right arm's spheres at home as a grid over the box round its gripper (the part
    the left arm meets in the ring task)."""
    chain = pr2.chain("right")
    c = np.asarray(sphere_centres(chain, jnp.asarray(pr2.home("right"))))
    r = np.asarray(chain.sphere_radii)
    tip = c[np.argmax(c[:, 0])]
    lo, hi = tip - 0.15, tip + 0.15
    return dg.sphere_union_grid(jnp.asarray(c), jnp.asarray(r), lo, hi), c, r, lo, hi


def _exact(p, c, r):
    return (np.linalg.norm(p[:, None] - c[None], axis=-1) - r).min(axis=1)


def _lookup(grid, p):
    return np.asarray(dg.grid_distance_xyz(grid, tuple(jnp.asarray(p[:, k]) for k in range(3))))


def test_layout_has_cubic_cells_within_the_node_budget():
    h, dims = dg.grid_layout([0, 0, 0], [0.8, 0.1, 0.6], 64000)
    assert np.prod(dims) <= 64000 and np.all((dims - 1) * h >= [0.8, 0.1, 0.6])
    assert h < 0.012


def test_nodes_are_exact(arm_grid):
    grid, c, r, lo, _ = arm_grid
    dims = np.asarray(grid.dims)
    ijk = np.stack(np.meshgrid(*[np.arange(0, n, 7) for n in dims], indexing="ij"), -1)
    nodes = lo + float(grid.spacing) * ijk.reshape(-1, 3)
    np.testing.assert_allclose(_lookup(grid, nodes), _exact(nodes, c, r), atol=1e-12)


def test_interpolation_error_near_the_surface(arm_grid):
    """Where the cost acts (clearance -5 mm to 5 cm): the grid's error against the exact
    distance, measured on 100000 points (h = 7.8 mm here: p99 1.2 mm; the planner's boxes
    give h ~ 11.5 mm for pr2-paper's first step, where the same measurement gave p99
    1.4 mm, max 2.4 mm)."""
    grid, c, r, lo, hi = arm_grid
    p = np.random.default_rng(0).uniform(lo, hi, (100000, 3))
    ex = _exact(p, c, r)
    band = (ex > -0.005) & (ex < 0.05)
    assert band.sum() > 1000
    err = _lookup(grid, p[band]) - ex[band]
    h = float(grid.spacing)
    assert np.percentile(np.abs(err), 99) < 0.2 * h
    assert np.abs(err).max() < 0.5 * h


def test_outside_the_box_continues_by_the_distance_to_it(arm_grid):
    grid, c, r, lo, hi = arm_grid
    inside = np.array([0.5 * (lo + hi)])
    out = inside + np.array([[0.0, 0.0, 0.5 * (hi - lo)[2] + 0.2]])
    edge = out.copy()
    edge[0, 2] = lo[2] + (np.asarray(grid.dims)[2] - 1) * float(grid.spacing)
    assert _lookup(grid, out)[0] == pytest.approx(_lookup(grid, edge)[0] + out[0, 2] - edge[0, 2])


def test_gradient_matches_finite_differences_and_is_finite(arm_grid):
    grid, c, r, lo, hi = arm_grid
    rng = np.random.default_rng(1)
    p = rng.uniform(lo - 0.05, hi + 0.05, (64, 3))
    f = lambda x: jnp.sum(dg.grid_distance_xyz(grid, (x[:, 0], x[:, 1], x[:, 2])))
    g = np.asarray(jax.grad(f)(jnp.asarray(p)))
    assert np.all(np.isfinite(g))
    e = 1e-7
    for k in range(3):
        d = np.zeros(3)
        d[k] = e
        fd = (_lookup(grid, p + d) - _lookup(grid, p - d)) / (2 * e)
        np.testing.assert_allclose(g[:, k], fd, atol=1e-5)
