"""The ring model (eqs. 9-14 with the catch of sec. 4.2) against independent references.

The references are written here, not with the model's helpers:

* a ring enclosing the cylinder with all four grasp points in one plane below the top face is
  the convex hull of the grasp points and the disk (``scipy.spatial.ConvexHull`` on the points
  and a fine polygon of the circle): ``x_d = perimeter - L0``;
* with the grippers at different heights, the shortest closed loop through the two held pieces
  that stays outside the cylinder, minimised numerically (L-BFGS-B over polyline vertices in
  cylindrical coordinates with the bound ``r >= R``; s_in starts round the back, s_out round
  the front, and the optimiser keeps each on its side).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_grads
from scipy.spatial import ConvexHull

import chompjax  # noqa: F401  (enables float64)
from chompjax.ring_energy import (
    RINGS,
    RingState,
    advance_ring_state,
    ring_deformation,
    ring_shape,
)

# (ring, cylinder radius [m], cylinder height [m]) of the scenarios
SIZES = {
    "pr2-paper": (RINGS["pr2-paper"], 0.05, 0.25),
    "nitrile": (RINGS["nitrile"], 0.025, 0.15),
    "silicone": (RINGS["silicone"], 0.025, 0.15),
    "rubber-band": (RINGS["rubber-band"], 0.025, 0.15),
}
ENCLOSING = RingState(in_caught=jnp.asarray(True), out_front=jnp.asarray(True))


def grasp_points(ring, pL, pR):
    """gL_in, gL_out, gR_in, gR_out: each gripper holds g_w of ring along +x (in at -x)."""
    half = np.array([0.5 * float(ring.g_w), 0.0, 0.0])
    pL, pR = np.asarray(pL, float), np.asarray(pR, float)
    return pL - half, pL + half, pR - half, pR + half


def hull_reference(pts, R, n=4000):
    """Perimeter of the convex hull of the points' xy and an n-gon of the circle [m]; also
    whether the four grasp points are hull vertices with the held pieces as hull edges."""
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    circle = np.column_stack([R * np.cos(th), R * np.sin(th)])
    P = np.vstack([np.asarray(pts)[:, :2], circle])
    hull = ConvexHull(P)
    edges = {frozenset(s) for s in hull.simplices}
    pieces_on_hull = frozenset((0, 1)) in edges and frozenset((2, 3)) in edges
    return hull.area, pieces_on_hull  # in 2D, ConvexHull.area is the perimeter


def strand_min(a, b, R, via, m=32):
    """Shortest polyline a -> b with m vertices outside the infinite cylinder r >= R, passing
    the axis on the ``via`` side (-1 behind: through -x, +1 in front: through +x) [m]."""
    phi_a = np.arctan2(a[1], a[0])
    phi_b = np.arctan2(b[1], b[0])
    centre = np.pi if via < 0 else 0.0
    # unwrap both angles to within pi of the via direction, so that the initial arc runs
    # through it
    ua = centre + np.angle(np.exp(1j * (phi_a - centre)))
    ub = centre + np.angle(np.exp(1j * (phi_b - centre)))
    s = np.linspace(0.0, 1.0, m + 2)[1:-1]
    r0 = np.full(m, 1.3 * max(R, np.hypot(*a[:2]), np.hypot(*b[:2])))
    x0 = np.concatenate([r0, ua + s * (ub - ua), a[2] + s * (b[2] - a[2])])

    def length_and_grad(x):
        r, th, z = x[:m], x[m:2 * m], x[2 * m:]
        v = np.column_stack([r * np.cos(th), r * np.sin(th), z])
        path = np.vstack([a, v, b])
        d = np.diff(path, axis=0)
        seg = np.linalg.norm(d, axis=1)
        u = d / np.maximum(seg, 1e-15)[:, None]
        g = u[:-1] - u[1:]  # d length / d vertex
        gr = g[:, 0] * np.cos(th) + g[:, 1] * np.sin(th)
        gth = -g[:, 0] * r * np.sin(th) + g[:, 1] * r * np.cos(th)
        return seg.sum(), np.concatenate([gr, gth, g[:, 2]])

    bounds = [(R, None)] * m + [(None, None)] * (2 * m)
    res = scipy.optimize.minimize(length_and_grad, x0, jac=True, method="L-BFGS-B",
                                  bounds=bounds, options=dict(maxiter=5000, ftol=1e-10,
                                                              gtol=1e-10))
    return float(res.fun)


def loop_reference(pts, ring, R):
    """Shortest closed loop through the held pieces (each g_w) outside the cylinder [m]."""
    gL_in, gL_out, gR_in, gR_out = pts
    return (strand_min(gL_in, gR_in, R, -1) + strand_min(gL_out, gR_out, R, +1)
            + 2 * float(ring.g_w))


def xd_model(pts, ring, R, h, state=ENCLOSING):
    return float(ring_deformation(*(jnp.asarray(p) for p in pts), ring, R, h, state=state))


# ------------------------------------------------------------------------------------------
# One plane below the top: the convex hull
# ------------------------------------------------------------------------------------------

# gripper x as a multiple of R (behind, beside, ahead of the centre), and y offsets beyond R
PLANAR = [(-0.8, 0.012, 0.012), (-0.3, 0.02, 0.01), (0.0, 0.015, 0.015), (0.4, 0.01, 0.02),
          (1.0, 0.015, 0.015), (1.6, 0.02, 0.02)]


@pytest.mark.parametrize("name", list(SIZES))
@pytest.mark.parametrize("fx, dyL, dyR", PLANAR)
def test_enclosing_plane_is_convex_hull(name, fx, dyL, dyR):
    ring, R, h = SIZES[name]
    z = -0.02
    pts = grasp_points(ring, (fx * R, R + dyL, z), (fx * R + 0.004, -(R + dyR), z))
    perimeter, premise = hull_reference(pts, R)
    assert premise, "the held pieces must be edges of the hull (test premise)"
    L0 = np.pi * float(ring.d_ring)
    assert abs(xd_model(pts, ring, R, h) - (perimeter - L0)) < 2e-3


def test_issue_case_caught_ahead():
    """The issue's case: grippers 2 cm below the top at x = +0.052, y = +-0.065 (pr2-paper):
    caught, the ring is stretched by the hull's +102 mm, not slack."""
    ring, R, h = SIZES["pr2-paper"]
    pts = grasp_points(ring, (0.052, 0.065, -0.02), (0.052, -0.065, -0.02))
    perimeter, _ = hull_reference(pts, R)
    ref = perimeter - np.pi * float(ring.d_ring)
    assert ref > 0.1
    caught = RingState(in_caught=jnp.asarray(True))
    assert abs(xd_model(pts, ring, R, h, caught) - ref) < 2e-3
    assert abs(xd_model(pts, ring, R, h, RingState.initial()) - ref) > 0.1  # uncaught: slack


@pytest.mark.parametrize("name", ["pr2-paper", "nitrile"])
def test_ring_shape_follows_the_state(name):
    """ring_shape's polylines take the same branch: their lengths + 2 g_w give x_d + L0,
    and the caught s_in passes behind the axis."""
    ring, R, h = SIZES[name]
    pts = grasp_points(ring, (1.2 * R, R + 0.015, -0.02), (1.2 * R, -(R + 0.015), -0.02))
    s = ring_shape(*(jnp.asarray(p) for p in pts), ring, R, h, state=ENCLOSING)
    poly_len = sum(float(np.linalg.norm(np.diff(np.asarray(p), axis=0), axis=1).sum())
                   for p in (s.in_points, s.out_points))
    L0 = np.pi * float(ring.d_ring)
    assert bool(s.in_wrapped)
    assert abs(poly_len + 2 * float(ring.g_w) - L0 - float(s.x_d)) < 1e-3
    assert float(np.min(np.asarray(s.in_points)[:, 0])) < -0.9 * R
    assert abs(float(s.x_d) - xd_model(pts, ring, R, h)) < 1e-9


# ------------------------------------------------------------------------------------------
# Different heights: the numerically minimised loop
# ------------------------------------------------------------------------------------------

HEIGHTS = [(-0.6, -0.01, -0.04), (0.0, -0.005, -0.05), (0.8, -0.03, -0.012),
           (1.4, -0.02, -0.06)]


@pytest.mark.parametrize("name, fx, zL, zR", [("pr2-paper", *HEIGHTS[0]),
                                              ("pr2-paper", *HEIGHTS[2]),
                                              ("nitrile", *HEIGHTS[1]), ("nitrile", *HEIGHTS[3]),
                                              ("rubber-band", *HEIGHTS[2]),
                                              ("silicone", *HEIGHTS[0])])
def test_enclosing_heights_is_shortest_loop(name, fx, zL, zR):
    ring, R, h = SIZES[name]
    pts = grasp_points(ring, (fx * R, R + 0.015, zL), (fx * R - 0.003, -(R + 0.02), zR))
    ref = loop_reference(pts, ring, R) - np.pi * float(ring.d_ring)
    assert abs(xd_model(pts, ring, R, h) - ref) < 5e-3


def test_loop_reference_sanity():
    """The minimiser itself: a strand round half a circle of radius R from tangent-free
    points on it is pi R; a strand in front that clears the disk is the straight line."""
    R = 0.03
    a, b = np.array([0.0, R, 0.0]), np.array([0.0, -R, 0.0])
    assert abs(strand_min(a, b, R, -1) - np.pi * R) < 1e-4
    a, b = np.array([0.05, 0.04, -0.01]), np.array([0.05, -0.04, -0.03])
    assert abs(strand_min(a, b, R, +1) - np.linalg.norm(b - a)) < 1e-6


# ------------------------------------------------------------------------------------------
# Continuity along a motion, and the state switches
# ------------------------------------------------------------------------------------------


def test_continuity_through_catch_and_advance():
    """Descend behind the cylinder with s_in clear behind and s_out over the top, catch,
    advance past the centre until s_out slips off the front: with the state advanced as
    the planner advances it (advance_ring_state), x_d never jumps by more than 5 mm between
    1 mm samples, and the end is the hull (the ring round the cylinder)."""
    ring, R, h = SIZES["pr2-paper"]
    y, x0 = R + 0.012, -0.045
    path = [(x0, y, z) for z in np.arange(0.02, -0.0201, -0.001)]
    path += [(x, y, -0.02) for x in np.arange(x0, 0.08, 0.001)]
    state = RingState.initial()
    xs, modes = [], []
    for p in path:
        pts = [jnp.asarray(v) for v in grasp_points(ring, p, (p[0], -p[1], p[2]))]
        s = ring_shape(*pts, ring, R, h, state=state)
        xs.append(float(s.x_d))
        modes.append((bool(s.in_wrapped), int(s.out_mode)))
        if not bool(state.in_caught) and p[2] < 0:
            assert not bool(s.in_wrapped)          # s_in clear behind: the catch is free
        state = advance_ring_state(state, s, *pts)
    assert bool(state.in_caught) and bool(state.out_front)
    assert modes[-1] == (True, 0)                  # s_in round the back, s_out straight
    assert (False, 1) in modes                     # s_out was draped over the top
    jumps = np.abs(np.diff(xs))
    assert jumps.max() < 5e-3, (jumps.max(), int(jumps.argmax()))
    pts = grasp_points(ring, path[-1], (path[-1][0], -y, -0.02))
    assert abs(xs[-1] - (hull_reference(pts, R)[0] - np.pi * float(ring.d_ring))) < 2e-3


def test_state_is_continuous_where_it_switches():
    """Setting in_caught with s_in's chord clear behind, and out_front where s_out's front
    wrap is the shortest, change no length."""
    ring, R, h = SIZES["nitrile"]
    behind = grasp_points(ring, (-0.04, 0.035, -0.015), (-0.04, -0.035, -0.015))
    a = xd_model(behind, ring, R, h, RingState.initial())
    b = xd_model(behind, ring, R, h, RingState(in_caught=jnp.asarray(True)))
    assert abs(a - b) < 1e-12
    ahead = grasp_points(ring, (0.03, 0.035, -0.015), (0.03, -0.035, -0.015))
    caught = RingState(in_caught=jnp.asarray(True))
    s = ring_shape(*(jnp.asarray(p) for p in ahead), ring, R, h, state=caught)
    assert int(s.out_mode) in (0, 3)
    assert abs(float(s.x_d) - xd_model(ahead, ring, R, h, ENCLOSING)) < 1e-12


# ------------------------------------------------------------------------------------------
# Gradients and fuzz across branch switches
# ------------------------------------------------------------------------------------------

STATES = [(False, False), (True, False), (True, True)]


@jax.jit
def _xd_pr2(p, caught, front):
    ring, R, h = SIZES["pr2-paper"]
    return ring_deformation(p[0], p[1], p[2], p[3], ring, R, h,
                            state=RingState(in_caught=caught, out_front=front))


@pytest.mark.parametrize("k, fx", [(0, -0.5), (0, 0.6), (1, 0.6), (1, 1.3), (2, -0.5),
                                   (2, 1.3)])
def test_check_grads_each_state(k, fx):
    """Autodiff against finite differences (jax.test_util.check_grads) at generic points."""
    ring, R, h = SIZES["pr2-paper"]
    pts = grasp_points(ring, (fx * R, R + 0.013, -0.011), (fx * R + 0.007, -(R + 0.017), -0.029))
    x = jnp.asarray(np.stack(pts))

    caught, front = (jnp.asarray(v) for v in STATES[k])

    def f(p):
        return _xd_pr2(p, caught, front)

    check_grads(f, (x,), order=1, modes=["rev", "fwd"], atol=1e-6, rtol=1e-5, eps=1e-6)


@jax.jit
def _value_and_grad(p, caught, front, R):
    ring = RINGS["nitrile"]
    st = RingState(in_caught=caught, out_front=front)

    def f(p):
        return ring_deformation(p[0], p[1], p[2], p[3], ring, R, 0.15, state=st)

    return jax.value_and_grad(f)(p)


coord = st.floats(-0.08, 0.08, allow_nan=False)
special = st.sampled_from([0.0, 0.025, -0.025, 0.05, -0.05, 0.0125])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(coord, special), min_size=12, max_size=12), st.booleans(),
       st.booleans(), st.sampled_from(["free", "tangent", "on_circle", "coincide", "cut"]))
def test_fuzz_value_and_grad_finite(xs, caught, front, kind):
    """Random points plus the branch switches (tangent chords, points on the circle,
    coincident points, points on the +x cut of the back route): finite value and gradient."""
    R = 0.025
    p = np.asarray(xs, float).reshape(4, 3)
    if kind == "tangent":      # s_in's chord tangent to the circle behind, s_out's in front
        p[0, :2], p[2, :2] = (-R, 0.04), (-R, -0.03)
        p[1, :2], p[3, :2] = (R, 0.04), (R, -0.03)
    elif kind == "on_circle":
        p[0, :2] = (R * np.cos(1.0), R * np.sin(1.0))
        p[3, :2] = (R, 0.0)
    elif kind == "coincide":
        p[2] = p[0]
        p[3] = p[1]
    elif kind == "cut":        # on the +x axis: the back route's cut, and on the axis
        p[0, :2] = (0.04, 0.0)
        p[2, :2] = (0.0, 0.0)
    v, g = _value_and_grad(jnp.asarray(p), jnp.asarray(caught), jnp.asarray(front), R)
    assert np.isfinite(float(v))
    assert np.all(np.isfinite(np.asarray(g)))


def test_batched_state_matches_loop():
    """A batch of states (vmap over RingState leaves) gives each state's own x_d."""
    ring, R, h = SIZES["nitrile"]
    pts = [jnp.asarray(p) for p in grasp_points(ring, (0.03, 0.035, -0.02),
                                                 (0.03, -0.035, -0.02))]
    caught = jnp.array([False, True, True])
    front = jnp.array([False, False, True])
    xd = jax.jit(lambda c, f: ring_deformation(*pts, ring, R, h,
                                               state=RingState(in_caught=c, out_front=f)))
    xb = xd(caught, front)
    for i in range(3):
        assert abs(float(xb[i]) - float(xd(caught[i], front[i]))) < 1e-12
    assert float(xb[1]) > float(xb[0]) + 0.01     # the catch changes the branch here
