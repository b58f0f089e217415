"""A precomputed distance field of bodies that do not move during a solve (CHOMP's own
design: the environment's distance field is built once and only looked up per iteration).

The other arm of a dual-arm robot is fixed while one arm moves, so its collision spheres
are turned, once per step, into a grid of the signed distance to their union,
``phi(p) = min_f (||p - c_f|| - r_f)`` [m], sampled exactly at the grid nodes and
interpolated trilinearly in between (:func:`grid_distance_xyz`). A moving sphere of
radius r at centre p then has the clearance ``phi(p) - r`` (the sphere-sphere distance of
eq. 15's arm-arm term), at a cost per lookup that does not depend on the number of fixed
spheres. Outside the grid's box the value is continued by ``phi(clamp(p)) + |p -
clamp(p)|``; the box is chosen to contain every point where eq. 16 / 17 can be non-zero
for the moving arm (:func:`covering_box`).

Trilinear interpolation of a sphere's distance over-estimates it by at most about
``|h|^2 / (8 rho)`` (h the cell diagonal, rho the distance to the sphere's centre); where
several spheres meet it under-estimates. ``tests/test_distance_grid.py`` measures the
error against the exact sphere-union distance near the PR2 gripper: p99 0.15 h, max below
0.5 h for clearances of -5 mm to 5 cm (h = 7.8 mm there; on pr2-paper's first step the
planner's box gives h = 11.5 mm: p99 1.4 mm, max 2.4 mm). The spheres themselves reach up
to 7 mm beyond the links (docs/sphere_coverage.md), and every step is checked in MuJoCo.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf

#: nodes of the arm-arm grid (static: one compiled solver per robot); the cells are cubes
#: sized so that the box fits (:func:`grid_layout`)
GRID_NODES = 64000


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=["origin", "spacing", "dims", "corners"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class DistanceGrid:
    """Signed distance [m] sampled on a regular grid of cubic cells (a pytree).

    origin: (3,) world position of node (0, 0, 0) [m]; spacing: () node spacing [m];
    dims: (3,) int nodes per axis (data, so one compiled program serves every box);
    corners: (L, 8) signed distance [m] at the eight corners of the cell whose lowest
    node is k, node (i, j, k) at ``(i dims[1] + j) dims[2] + k``, corner (a, b, e) at
    column ``4 a + 2 b + e``; L >= prod(dims) is static. A lookup reads one row (one
    gather of eight neighbours instead of eight gathers: 3x faster on a CPU,
    docs/speed.md).
    """

    origin: jax.Array
    spacing: jax.Array
    dims: jax.Array
    corners: jax.Array


def covering_box(points_lo, points_hi, fixed_lo, fixed_hi, pad: float, reach: float):
    """The box [lo, hi] (world, [m]) a grid must cover: the fixed bodies' bounding box
    ``[fixed_lo, fixed_hi]`` grown by ``pad`` (beyond it the clearance exceeds ``pad``),
    cut to the moving body's bounding box ``[points_lo, points_hi]`` grown by ``reach``
    (how far the solve may move it). Falls back to the grown fixed box when the two do
    not meet."""
    flo, fhi = np.asarray(fixed_lo) - pad, np.asarray(fixed_hi) + pad
    lo = np.maximum(flo, np.asarray(points_lo) - reach)
    hi = np.minimum(fhi, np.asarray(points_hi) + reach)
    if np.any(hi - lo <= 1e-6):
        return flo, fhi
    return lo, hi


def grid_layout(lo, hi, nodes: int = GRID_NODES) -> tuple:
    """Cubic cells over the box [lo, hi] [m] with at most ``nodes`` nodes: (spacing [m],
    dims (3,) int). The box is covered from ``lo``; the last cell may reach past ``hi``."""
    ext = np.maximum(np.asarray(hi, float) - np.asarray(lo, float), 1e-6)
    h = float(np.cbrt(np.prod(ext) / nodes))
    while True:
        dims = np.maximum(np.ceil(ext / h).astype(int) + 1, 2)
        if np.prod(dims) <= nodes:
            return h, dims
        h *= 1.02


@functools.partial(jax.jit, static_argnums=5)
def _grid_values(centres, radii, origin, spacing, dims, nodes: int):
    k = jnp.arange(nodes)
    ijk = jnp.stack([k // (dims[1] * dims[2]), (k // dims[2]) % dims[1], k % dims[2]], -1)
    p = origin + spacing * ijk.astype(centres.dtype)
    return sdf.sphere_union_distance(p, centres, radii)


def sphere_union_grid(centres, radii, lo, hi, nodes: int = GRID_NODES) -> DistanceGrid:
    """The :class:`DistanceGrid` of the union of spheres (F, 3), (F,) [m] over the box
    [lo, hi] [m] (:func:`grid_layout`; exact distances at the nodes). ``nodes`` must be a
    multiple of 1000."""
    h, dims = grid_layout(lo, hi, nodes)
    centres = jnp.asarray(centres)
    origin = jnp.asarray(lo, centres.dtype)
    spacing = jnp.asarray(h, centres.dtype)
    dims = jnp.asarray(dims, jnp.int32)
    values = _grid_values(centres, jnp.asarray(radii, centres.dtype), origin, spacing, dims,
                          nodes)
    return DistanceGrid(origin, spacing, dims, _corner_rows(values, dims))


@jax.jit
def _corner_rows(values, dims):
    """(L, 8) the values at the eight corners of each node's cell (past the last node:
    the last node's value; such rows are never read)."""
    ny, nz = dims[1], dims[2]
    offs = jnp.stack([(a * ny + b) * nz + e for a in (0, 1) for b in (0, 1) for e in (0, 1)])
    k = jnp.arange(values.shape[0])
    return values[jnp.minimum(k[:, None] + offs, values.shape[0] - 1)]


def _trilinear(grid: DistanceGrid, x: tuple):
    """Trilinear value of the grid at points ``x`` (clamped to the grid) and its gradient
    (3-tuple, zero across a clamped axis), from one gather per cell corner."""
    dt = x[0].dtype
    h = grid.spacing.astype(dt)
    n = grid.dims
    idx, t, inside = [], [], []
    for k in range(3):
        u = (x[k] - grid.origin[k].astype(dt)) / h
        top = (n[k] - 1).astype(dt)
        inside.append((u >= 0.0) & (u <= top))
        s = jnp.clip(u, 0.0, top)
        i = jnp.minimum(s.astype(jnp.int32), n[k] - 2)
        idx.append(i)
        t.append(s - i)
    lin = (idx[0] * n[1] + idx[1]) * n[2] + idx[2]
    # in bounds for finite points; the clip keeps a NaN point's garbage index in the table
    lin = jnp.clip(lin, 0, grid.corners.shape[0] - 1).reshape(-1)
    rows = jnp.asarray(grid.corners, dt).at[lin].get(mode="promise_in_bounds").T
    rows = rows.reshape((8,) + x[0].shape)
    c = {(a, b, e): rows[4 * a + 2 * b + e] for a in (0, 1) for b in (0, 1) for e in (0, 1)}
    # interpolate along z, then y, then x, keeping each stage's slope
    cz = {(a, b): c[a, b, 0] + t[2] * (c[a, b, 1] - c[a, b, 0]) for a in (0, 1) for b in (0, 1)}
    gz = {(a, b): c[a, b, 1] - c[a, b, 0] for a in (0, 1) for b in (0, 1)}
    cy = [cz[a, 0] + t[1] * (cz[a, 1] - cz[a, 0]) for a in (0, 1)]
    gy = [cz[a, 1] - cz[a, 0] for a in (0, 1)]
    gzy = [gz[a, 0] + t[1] * (gz[a, 1] - gz[a, 0]) for a in (0, 1)]
    val = cy[0] + t[0] * (cy[1] - cy[0])
    grad = (cy[1] - cy[0], gy[0] + t[0] * (gy[1] - gy[0]), gzy[0] + t[0] * (gzy[1] - gzy[0]))
    return val, tuple(jnp.where(inside[k], grad[k] / h, 0.0) for k in range(3))


@jax.custom_jvp
def _grid_value(grid, x0, x1, x2):
    return _trilinear(grid, (x0, x1, x2))[0]


@_grid_value.defjvp
def _grid_value_jvp(primals, tangents):
    grid, *x = primals
    val, grad = _trilinear(grid, tuple(x))
    # the grid is data built once per solve: its own tangent is not propagated
    return val, sum(g * d for g, d in zip(grad, tangents[1:]))


def grid_distance_xyz(grid: DistanceGrid, x: tuple) -> jax.Array:
    """phi at points with components ``x = (x, y, z)``, each (...) [m]: trilinear inside
    the grid, ``phi(clamp(p)) + |p - clamp(p)|`` outside. Differentiable in the points
    (an analytic derivative; the grid itself is treated as constant); NaN-free (the
    outside norm uses a safe square root)."""
    dt = x[0].dtype
    val = _grid_value(grid, *x)
    out2 = 0.0
    for k in range(3):
        lo = grid.origin[k].astype(dt)
        hi = lo + (grid.dims[k] - 1).astype(dt) * grid.spacing.astype(dt)
        out2 = out2 + (x[k] - jnp.clip(x[k], lo, hi)) ** 2
    outside = out2 > 0.0
    safe = jnp.where(outside, out2, 1.0)
    return val + jnp.where(outside, jnp.sqrt(safe), 0.0)
