"""Tests for chompjax.collision_sdf: exact SDFs, scenes and the eq. 16 / eq. 17 costs."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_grads

import chompjax  # noqa: F401  (enables float64)
from chompjax import collision_sdf as cs
from chompjax.collision_sdf import (
    Box,
    CollisionCostParams,
    Cylinder,
    HalfSpace,
    Scene,
    Sphere,
    make_scene,
)

# The tests call jitted versions of the public functions: eager op-by-op dispatch
# would dominate the runtime (and jit compatibility is exercised for free).
safe_norm = jax.jit(cs.safe_norm, static_argnames=("axis", "eps"))
sdf_cylinder = jax.jit(cs.sdf_cylinder)
sdf_box = jax.jit(cs.sdf_box)
sdf_sphere = jax.jit(cs.sdf_sphere)
sdf_halfspace = jax.jit(cs.sdf_halfspace)
scene_sdf = jax.jit(cs.scene_sdf)
sphere_distance = jax.jit(cs.sphere_distance)
collision_cost = jax.jit(cs.collision_cost)
collision_cost_original = jax.jit(cs.collision_cost_original)
collision_cost_proposed = jax.jit(cs.collision_cost_proposed)

# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def rotation_from_seed(seed: int) -> np.ndarray:
    """Random proper rotation (QR of a Gaussian matrix)."""
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


POSES = [
    (np.zeros(3), np.eye(3)),
    (np.array([0.4, -0.2, 0.9]), rotation_from_seed(1)),
    (np.array([-1.0, 2.0, 0.3]), rotation_from_seed(7)),
]


def cyl_world(centre, rot, local):
    """Maps cylinder-local points (axis = local z) to the world frame."""
    return centre + np.asarray(local) @ rot.T


def ref_cost_original(d, eps):
    d = np.asarray(d, dtype=np.float64)
    return np.where(d < 0, -d + eps / 2, np.where(d <= eps, (d - eps) ** 2 / (2 * eps), 0.0))


def ref_cost_proposed(d, eps, d_clear):
    d = np.asarray(d, dtype=np.float64)
    return np.where(d < d_clear, eps / 2 * (d - eps) ** 2, 0.0)


_SCENE = make_scene(
    cylinders=[Cylinder([0.0, 0.0, 0.5], [0, 0, 1], 0.05, 0.6)],
    boxes=[Box([0.5, 0.0, 0.3], [0.1, 0.2, 0.3])],
    spheres=[Sphere([-0.4, 0.2, 0.8], 0.1)],
    halfspaces=[HalfSpace([0, 0, 0.0], [0, 0, 1])],
)

_cyl_vg = jax.jit(jax.vmap(jax.value_and_grad(sdf_cylinder), in_axes=(0, None, None, None, None)))
_box_vg = jax.jit(jax.vmap(jax.value_and_grad(sdf_box), in_axes=(0, None, None, None)))
_sph_vg = jax.jit(jax.vmap(jax.value_and_grad(sdf_sphere), in_axes=(0, None, None)))
_hs_vg = jax.jit(jax.vmap(jax.value_and_grad(sdf_halfspace), in_axes=(0, None, None)))


# ---------------------------------------------------------------------------
# safe_norm
# ---------------------------------------------------------------------------


def test_safe_norm_value_and_grad_at_zero():
    v = jnp.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(safe_norm(v), [5.0, 0.0])
    g = jax.grad(lambda v: safe_norm(v).sum())(v)
    np.testing.assert_allclose(g, [[0.6, 0.8, 0.0], [0.0, 0.0, 0.0]])
    h = jax.hessian(lambda v: safe_norm(v))(jnp.zeros(3))
    assert np.all(np.isfinite(h))
    gf = jax.jacfwd(lambda v: safe_norm(v))(jnp.zeros(3))
    assert np.all(np.isfinite(gf))


def test_safe_norm_tiny_float32_finite():
    v = jnp.array([1e-30, 0.0, 0.0], jnp.float32)  # squares underflow in float32
    g = jax.grad(safe_norm)(v)
    assert g.dtype == jnp.float32 and np.all(np.isfinite(g))


# ---------------------------------------------------------------------------
# Exact values
# ---------------------------------------------------------------------------

R, H = 0.1, 1.0
CYL_CASES = [
    # (local point, exact distance)
    ([0.0, 0.0, 0.0], -0.1),  # centre: nearest is the lateral wall
    ([0.0, 0.0, 0.2], -0.1),  # on axis inside
    ([0.0, 0.0, 0.47], -0.03),  # on axis inside, near cap
    ([0.0, 0.0, 0.8], 0.3),  # beyond cap on axis
    ([0.05, 0.0, -0.8], 0.3),  # beyond bottom cap inside radius
    ([0.3, 0.0, 0.0], 0.2),  # radially outside
    ([0.4, 0.0, 0.9], 0.5),  # beyond rim diagonally: distance to the rim circle
    ([0.0, -0.4, -0.9], 0.5),
    ([0.1, 0.0, 0.5], 0.0),  # on the rim
    ([0.0, 0.1, 0.1], 0.0),  # on the lateral surface
    ([0.03, 0.04, 0.5], 0.0),  # on the cap
]


@pytest.mark.parametrize("centre,rot", POSES)
def test_cylinder_exact_values(centre, rot):
    local = np.array([p for p, _ in CYL_CASES])
    expected = np.array([d for _, d in CYL_CASES])
    x = cyl_world(centre, rot, local)
    axis = rot[:, 2]
    d = sdf_cylinder(jnp.asarray(x), centre, axis, R, H)
    np.testing.assert_allclose(d, expected, atol=1e-12)
    # Non-unit axis is normalised; axis sign does not matter.
    d2 = sdf_cylinder(jnp.asarray(x), centre, -3.0 * axis, R, H)
    np.testing.assert_allclose(d2, expected, atol=1e-12)
    # The scene path agrees.
    scene = Scene.from_cylinder(centre, axis, R, H)
    np.testing.assert_allclose(scene_sdf(scene, x), expected, atol=1e-12)


def test_box_exact_values():
    he = np.array([1.0, 2.0, 3.0])
    pts = np.array(
        [[0, 0, 0], [2, 0, 0], [0, -3, 0], [2, 3, 0], [2, 3, 4], [1, 2, 3], [0.5, 0, 0]],
        dtype=float,
    )
    expected = np.array([-1.0, 1.0, 1.0, np.sqrt(2), np.sqrt(3), 0.0, -0.5])
    for centre, rot in POSES:
        x = centre + pts @ rot.T
        np.testing.assert_allclose(sdf_box(x, centre, rot, he), expected, atol=1e-12)


def test_sphere_and_halfspace_exact_values():
    c = np.array([0.1, 0.2, 0.3])
    x = c + np.array([[0, 0, 0], [0.5, 0, 0], [0, 0, -0.2], [0.3, 0.4, 0.0]])
    np.testing.assert_allclose(sdf_sphere(x, c, 0.2), [-0.2, 0.3, 0.0, 0.3], atol=1e-12)
    table = np.array([[0, 0, 0.5], [3, -2, 0.7], [0, 0, 1.0]])
    np.testing.assert_allclose(
        sdf_halfspace(table, [0.0, 0.0, 0.7], [0.0, 0.0, 2.0]), [-0.2, 0.0, 0.3], atol=1e-12
    )
    # Tilted plane.
    n = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    np.testing.assert_allclose(sdf_halfspace([1.0, 1.0, 5.0], [0, 0, 0.0], n), np.sqrt(2))


@jax.jit
def _all_outputs(x):
    """Every public function on one batch (one compilation per input dtype)."""
    scene = _SCENE
    d = cs.scene_sdf(scene, x)
    return (
        cs.sdf_cylinder(x, jnp.zeros(3), jnp.array([0, 0, 1.0]), 0.1, 1.0),
        cs.sdf_box(x, jnp.zeros(3), jnp.eye(3), jnp.ones(3)),
        cs.sdf_sphere(x, jnp.zeros(3), 0.2),
        cs.sdf_halfspace(x, jnp.zeros(3), jnp.array([0, 0, 1.0])),
        d,
        cs.sphere_distance(scene, x, 0.01),
        jax.grad(lambda x: cs.scene_sdf(scene, x).sum())(x),
        cs.collision_cost_original(d, 0.1),
        cs.collision_cost_proposed(d, 0.1, 0.05),
        cs.safe_norm(x),
    )


def test_dtype_preserved():
    for dt in (jnp.float32, jnp.float64):
        outs = _all_outputs(jnp.ones((4, 3), dt) * 0.3)
        assert all(o.dtype == dt for o in outs), [o.dtype for o in outs]
    # Integer points are promoted to float.
    assert jnp.issubdtype(cs.sdf_sphere(jnp.array([1, 0, 0]), jnp.zeros(3), 0.5).dtype, float)


# ---------------------------------------------------------------------------
# Sign, unit gradient, finite differences
# ---------------------------------------------------------------------------


def _random_cyl_points(seed, n=400):
    rng = np.random.default_rng(seed)
    local = rng.uniform([-0.4, -0.4, -1.0], [0.4, 0.4, 1.0], size=(n, 3))
    r = np.linalg.norm(local[:, :2], axis=1)
    qr, qh = r - R, np.abs(local[:, 2]) - H / 2
    # Keep away from the non-smooth set: axis, mid-plane, inner medial cone, surface.
    ok = (r > 1e-3) & (np.abs(local[:, 2]) > 1e-3) & (np.abs(qr - qh) > 1e-3)
    ok &= (np.abs(qr) > 1e-3) | (qh > 1e-3)
    ok &= (np.abs(qh) > 1e-3) | (qr > 1e-3)
    return local[ok], (qr[ok] < 0) & (qh[ok] < 0)


@pytest.mark.parametrize("centre,rot", POSES)
def test_cylinder_sign_unit_gradient_and_fd(centre, rot):
    local, inside = _random_cyl_points(3)
    x = cyl_world(centre, rot, local)
    d, g = _cyl_vg(jnp.asarray(x), centre, rot[:, 2], R, H)
    d, g = np.asarray(d), np.asarray(g)
    np.testing.assert_array_equal(d < 0, inside)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-9)
    h = 1e-6
    fd = np.stack(
        [
            (
                np.asarray(sdf_cylinder(x + h * e, centre, rot[:, 2], R, H))
                - np.asarray(sdf_cylinder(x - h * e, centre, rot[:, 2], R, H))
            )
            / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    np.testing.assert_allclose(g, fd, atol=1e-6)


def test_box_sphere_halfspace_unit_gradient_and_fd():
    rng = np.random.default_rng(11)
    centre, rot = POSES[1]
    he = np.array([0.2, 0.3, 0.5])
    x = centre + rng.uniform(-1, 1, size=(400, 3))
    local = (x - centre) @ rot
    q = np.abs(local) - he
    qs = np.sort(q, axis=1)
    ok = (np.min(np.abs(local), axis=1) > 1e-3) & (np.abs(qs[:, 2] - qs[:, 1]) > 1e-3)
    ok &= np.min(np.abs(q), axis=1) > 1e-3
    x = x[ok]
    cases = [
        (_box_vg, sdf_box, (centre, rot, he)),
        (_sph_vg, sdf_sphere, (centre, 0.3)),
        (_hs_vg, sdf_halfspace, (centre, rot[:, 0])),
    ]
    for vg, f, args in cases:
        d, g = vg(jnp.asarray(x), *args)
        g = np.asarray(g)
        np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-9)
        h = 1e-6
        fd = np.stack(
            [
                (np.asarray(f(x + h * e, *args)) - np.asarray(f(x - h * e, *args))) / (2 * h)
                for e in np.eye(3)
            ],
            axis=1,
        )
        np.testing.assert_allclose(g, fd, atol=1e-6)
    inside = np.all(np.abs(local[ok]) < he, axis=1)
    np.testing.assert_array_equal(np.asarray(sdf_box(x, centre, rot, he)) < 0, inside)


GENERIC_CYL_LOCAL = [
    [0.06, 0.04, 0.1],  # inside, lateral wall nearest
    [0.05, 0.03, 0.47],  # inside, cap nearest
    [0.25, -0.1, 0.2],  # outside radially
    [0.02, 0.03, 0.9],  # outside beyond the cap
    [0.3, 0.2, -0.8],  # outside beyond the rim
]


# check_grads on a whole batch at once (one random tangent over all points and all
# primitives in one function): far fewer traced/compiled second-order transformations.
FWD_REV = ("fwd", "rev")


def test_check_grads_sdfs_order2():
    c1, rot1 = POSES[1]
    c2, rot2 = POSES[2]
    he = jnp.array([0.2, 0.3, 0.5])
    x_cyl = jnp.asarray(cyl_world(c1, rot1, np.array(GENERIC_CYL_LOCAL)))
    local = np.array([[0.05, 0.1, 0.0], [0.4, 0.1, 0.2], [0.5, 0.6, 0.0], [0.5, 0.6, 0.9]])
    x_box = jnp.asarray(c2 + local @ rot2.T)

    def f(x_cyl, x_box):
        return jnp.concatenate(
            [
                cs.sdf_cylinder(x_cyl, c1, rot1[:, 2], R, H),
                cs.sdf_box(x_box, c2, rot2, he),
                # Away from the sphere centre (curvature 1/r spoils the FD reference there).
                cs.sdf_sphere(x_box + rot2[:, 0] * 0.4, c2, 0.3),
                cs.sdf_halfspace(x_box, c2, rot2[:, 1]),
            ]
        )

    check_grads(jax.jit(f), (x_cyl, x_box), 2, FWD_REV)


def test_check_grads_scene_through_cost():
    scene = make_scene(
        cylinders=[Cylinder([0, 0, 0.5], [0, 0, 1], 0.05, 0.6)],
        spheres=[Sphere([0.3, 0, 0.5], 0.1)],
    )
    params = CollisionCostParams(eps=0.2, form="original")
    x = jnp.array([[0.1, 0.05, 0.6], [0.15, -0.2, 0.4], [0.0, 0.02, 0.7]])
    # Small FD step: the radial curvature near the axis is large.
    f = jax.jit(lambda x: cs.collision_cost(cs.scene_sdf(scene, x), params))
    check_grads(f, (x,), 1, FWD_REV, eps=1e-6)


# ---------------------------------------------------------------------------
# Degenerate points: exact gradient values/finiteness
# ---------------------------------------------------------------------------


def test_gradients_finite_at_degenerate_points():
    c, a = jnp.zeros(3), jnp.array([0.0, 0.0, 1.0])
    pts = jnp.array(
        [
            [0, 0, 0],
            [0, 0, 0.2],
            [0, 0, 0.5],
            [0, 0, 0.9],
            [0.1, 0, 0.5],
            [0.1, 0, 0],
            [0, 0.1, -0.5],
        ]
    )

    def f(x):
        return jnp.stack(
            [
                cs.sdf_cylinder(x, c, a, 0.1, 1.0),
                cs.sdf_box(x, c, jnp.eye(3), jnp.array([0.1, 0.1, 0.5])),
                cs.sdf_sphere(x, c, 0.1),
            ]
        )

    for transform in (jax.jacrev, jax.jacfwd, jax.hessian):
        g = jax.jit(jax.vmap(transform(f)))(pts)
        assert np.all(np.isfinite(g)), g
    # On the axis outside the cap, the gradient is exactly the axis.
    g = jax.grad(lambda x: sdf_cylinder(x, c, a, 0.1, 1.0))(jnp.array([0.0, 0.0, 0.9]))
    np.testing.assert_allclose(g, [0, 0, 1.0])
    # Box corner: gradient is finite (a subgradient).
    g = jax.grad(lambda x: sdf_box(x, c, jnp.eye(3), jnp.ones(3)))(jnp.ones(3))
    assert np.all(np.isfinite(g))


# ---------------------------------------------------------------------------
# Hypothesis fuzz: few examples, large batches of random + degenerate points
# ---------------------------------------------------------------------------

CANONICAL_AXES = [np.eye(3)[i] for i in range(3)]


def _cyl_batch(rng, radius, height, n_rand=512, n_deg=512):
    """Local cylinder points: random plus axis, centre, rim, cap, wall and mid-plane."""
    rand = rng.uniform(-2, 2, size=(n_rand, 3)) * [radius, radius, height]
    k = n_deg // 8
    phi = rng.uniform(0, 2 * np.pi, size=k)
    ring = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    hz = rng.uniform(-height, height, size=k)
    sgn = rng.choice([-1.0, 1.0], size=k)
    rr = rng.uniform(0, radius, size=k)
    z = np.zeros(k)
    deg = [
        np.stack([z, z, hz], axis=1),  # on axis (inside and outside)
        np.zeros((k, 3)),  # exactly at the centre
        np.column_stack([radius * ring, sgn * height / 2]),  # on the rim
        np.column_stack([rr[:, None] * ring, sgn * height / 2]),  # on a cap
        np.column_stack([radius * ring, hz / 2]),  # on the wall
        np.column_stack([rr[:, None] * ring, z]),  # on the mid-plane
        np.column_stack([z, z, sgn * height / 2]),  # cap centre
        np.column_stack([2 * radius * ring, sgn * height]),  # outside beyond rim
    ]
    return np.concatenate([rand, *deg])


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    radius=st.floats(0.005, 0.5),
    height=st.floats(0.01, 2.0),
    axis_kind=st.sampled_from(["x", "y", "z", "random"]),
    dtype=st.sampled_from(["float64", "float32"]),
)
def test_fuzz_cylinder_finite(seed, radius, height, axis_kind, dtype):
    rng = np.random.default_rng(seed)
    if axis_kind == "random":
        rot = rotation_from_seed(seed)
    else:
        i = "xyz".index(axis_kind)
        rot = np.roll(np.eye(3), i + 1, axis=1)  # column 2 is the chosen canonical axis
    centre = rng.uniform(-1, 1, size=3)
    local = _cyl_batch(rng, radius, height)
    x = cyl_world(centre, rot, local).astype(dtype)
    d, g = _cyl_vg(
        jnp.asarray(x),
        centre.astype(dtype),
        rot[:, 2].astype(dtype),
        np.asarray(radius, dtype),
        np.asarray(height, dtype),
    )
    assert d.dtype == dtype and g.dtype == dtype
    assert np.all(np.isfinite(np.asarray(d))) and np.all(np.isfinite(np.asarray(g)))
    assert np.all(np.linalg.norm(np.asarray(g, np.float64), axis=1) <= 1.0 + 1e-3)
    # Values versus the analytic formula in float64.
    r = np.linalg.norm(local[:, :2], axis=1)
    q = np.stack([r - radius, np.abs(local[:, 2]) - height / 2], axis=1)
    ref = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    tol = 1e-9 if dtype == "float64" else 1e-5 * (1 + np.abs(centre).max() + height)
    np.testing.assert_allclose(np.asarray(d, np.float64), ref, atol=tol)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rotated=st.booleans())
def test_fuzz_box_sphere_halfspace_finite(seed, rotated):
    rng = np.random.default_rng(seed)
    rot = rotation_from_seed(seed) if rotated else np.eye(3)
    centre = rng.uniform(-1, 1, size=3)
    he = rng.uniform(0.01, 0.5, size=3)
    n = 128
    signs = rng.choice([-1.0, 1.0], size=(n, 3))
    free = rng.uniform(-1, 1, size=(n, 3)) * he
    mask_edge = np.zeros((n, 3), bool)
    mask_edge[np.arange(n), rng.integers(0, 3, n)] = True
    local = np.concatenate(
        [
            rng.uniform(-2, 2, size=(n, 3)) * he,  # random
            np.zeros((n, 3)),  # centre
            signs * he,  # corners
            np.where(mask_edge, free, signs * he),  # edges
            np.where(~mask_edge, free, signs * he),  # faces
            np.where(mask_edge, 0.0, signs * he) * 1.5,  # outside near edges
        ]
    )
    x = jnp.asarray(centre + local @ rot.T)
    for vg, args in (
        (_box_vg, (centre, rot, he)),
        (_sph_vg, (centre, he[0])),
        (_hs_vg, (centre, rot[:, 0])),
    ):
        d, g = vg(x, *args)
        assert np.all(np.isfinite(np.asarray(d))) and np.all(np.isfinite(np.asarray(g)))
    d, _ = _box_vg(x, centre, rot, he)
    q = np.abs(local) - he
    ref = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    np.testing.assert_allclose(np.asarray(d), ref, atol=1e-9)


@jax.jit
def _scene_cost_vg(x, eps):
    def cost(x):
        d = scene_sdf(_SCENE, x)
        return collision_cost_original(d, eps) + collision_cost_proposed(d, eps, 0.5 * eps)

    return jax.vmap(jax.value_and_grad(cost))(x)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), eps=st.floats(0.01, 0.5))
def test_fuzz_scene_cost_finite(seed, eps):
    rng = np.random.default_rng(seed)
    k = 64
    z = rng.uniform(0.2, 0.8, size=k)
    phi = rng.uniform(0, 2 * np.pi, size=k)
    deg = np.concatenate(
        [
            np.column_stack([np.zeros(k), np.zeros(k), z]),  # cylinder axis
            np.column_stack([0.05 * np.cos(phi), 0.05 * np.sin(phi), np.full(k, 0.8)]),  # rim
            np.tile([[-0.4, 0.2, 0.8], [0.5, 0.0, 0.3], [0.6, 0.2, 0.6]], (k // 2, 1)),
            np.column_stack([rng.uniform(-1, 1, size=(k, 2)), np.zeros(k)]),  # on table
        ]
    )
    x = jnp.asarray(np.concatenate([rng.uniform([-1, -1, -0.2], [1, 1, 1.2], (256, 3)), deg]))
    c, g = _scene_cost_vg(x, eps)
    assert np.all(np.isfinite(np.asarray(c))) and np.all(np.isfinite(np.asarray(g)))
    assert np.all(np.asarray(c) >= 0)


# ---------------------------------------------------------------------------
# Batch shapes
# ---------------------------------------------------------------------------


@jax.jit
def _batch_fns(x, radii):
    centre, rot = POSES[1]
    return jnp.stack(
        [
            cs.sdf_cylinder(x, centre, rot[:, 2], 0.2, 0.7),
            cs.sdf_box(x, centre, rot, np.array([0.1, 0.2, 0.3])),
            cs.sdf_sphere(x, centre, 0.3),
            cs.sdf_halfspace(x, centre, rot[:, 0]),
            cs.scene_sdf(_SCENE, x),
            cs.sphere_distance(_SCENE, x, radii),
            cs.collision_cost_original(cs.scene_sdf(_SCENE, x), 0.1),
        ],
        axis=-1,
    )


@pytest.mark.parametrize("shape", [(), (1,), (4, 3)])
def test_batch_shapes_match_loop(shape):
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, size=(*shape, 3))
    radii = rng.uniform(0.01, 0.1, size=shape)
    out = np.asarray(_batch_fns(x, radii))
    assert out.shape == (*shape, 7)
    flat_out = out.reshape(-1, 7)
    for i, (p, r) in enumerate(zip(x.reshape(-1, 3), radii.reshape(-1))):
        np.testing.assert_allclose(flat_out[i], _batch_fns(p, r), atol=1e-12)


# ---------------------------------------------------------------------------
# Scene
# ---------------------------------------------------------------------------


def test_scene_min_over_primitives():
    rng = np.random.default_rng(2)
    x = rng.uniform([-1, -1, -0.2], [1, 1, 1.2], size=(300, 3))
    parts = np.stack(
        [
            sdf_cylinder(x, [0.0, 0.0, 0.5], [0, 0, 1.0], 0.05, 0.6),
            sdf_box(x, [0.5, 0.0, 0.3], np.eye(3), [0.1, 0.2, 0.3]),
            sdf_sphere(x, [-0.4, 0.2, 0.8], 0.1),
            sdf_halfspace(x, [0, 0, 0.0], [0, 0, 1.0]),
        ]
    )
    np.testing.assert_allclose(scene_sdf(_SCENE, x), parts.min(axis=0), atol=1e-12)
    # Points dominated by each primitive.
    probe = np.array([[0.0, 0.0, 0.9], [0.5, 0.0, 0.7], [-0.4, 0.2, 1.0], [2.0, 2.0, 0.1]])
    np.testing.assert_allclose(scene_sdf(_SCENE, probe), [0.1, 0.1, 0.1, 0.1], atol=1e-12)
    assert _SCENE.num_primitives == 4


def test_scene_dicts_equal_dataclasses_and_pytree():
    s2 = make_scene(
        cylinders=[dict(centre=[0.0, 0.0, 0.5], axis=[0, 0, 5], radius=0.05, height=0.6)],
        boxes=[dict(centre=[0.5, 0.0, 0.3], half_extents=[0.1, 0.2, 0.3])],
        spheres=[dict(centre=[-0.4, 0.2, 0.8], radius=0.1)],
        halfspaces=[dict(point=[0, 0, 0.0], normal=[0, 0, 1])],
    )
    for a, b in zip(jax.tree.leaves(_SCENE), jax.tree.leaves(s2)):
        np.testing.assert_allclose(a, b)
    assert len(jax.tree.leaves(s2)) == 11
    np.testing.assert_allclose(s2.cylinder_axes, [[0, 0, 1.0]])  # normalised
    # Works as a jit argument and can be transformed leaf-wise.
    x = jnp.array([[0.0, 0.0, 0.9]])
    np.testing.assert_allclose(jax.jit(scene_sdf)(s2, x), [0.1])
    shifted = jax.tree.map(lambda v: v, s2)
    assert isinstance(shifted, Scene)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s2.cylinder_radii = jnp.zeros(1)


def test_empty_scene_and_single_type():
    empty = make_scene()
    d = scene_sdf(empty, jnp.zeros((2, 3)))
    assert d.shape == (2,) and np.all(np.isinf(d))
    g = jax.grad(lambda x: collision_cost_original(scene_sdf(empty, x), 0.1))(jnp.zeros(3))
    np.testing.assert_array_equal(g, 0.0)
    only = make_scene(spheres=[Sphere([0, 0, 0], 0.5), Sphere([1, 0, 0], 0.1)])
    np.testing.assert_allclose(scene_sdf(only, [[0.0, 0, 0], [1.0, 0, 0]]), [-0.5, -0.1])


def test_sphere_distance():
    centres = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 0.7]])
    radii = np.array([0.05, 0.02])
    expected = np.asarray(scene_sdf(_SCENE, centres)) - radii
    np.testing.assert_allclose(sphere_distance(_SCENE, centres, radii), expected)
    np.testing.assert_allclose(sphere_distance(_SCENE, centres[0], 0.05), 0.2 - 0.05)
    np.testing.assert_allclose(sphere_distance(_SCENE, centres, 0.1), expected + radii - 0.1)


@pytest.mark.parametrize(
    "kwargs,fragment",
    [
        (dict(cylinders=[Cylinder([0, 0, 0], [0, 0, 1], -0.1, 1.0)]), "-0.1"),
        (dict(cylinders=[Cylinder([0, 0, 0], [0, 0, 1], 0.1, 0.0)]), "height"),
        (dict(cylinders=[Cylinder([0, 0, 0], [0, 0, 0], 0.1, 1.0)]), "axis"),
        (dict(cylinders=[Cylinder([0, float("nan"), 0], [0, 0, 1], 0.1, 1.0)]), "nan"),
        (dict(cylinders=[Cylinder([0, 0, 0], [0, 0, 1], float("nan"), 1.0)]), "nan"),
        (dict(cylinders=[Cylinder([0, 0], [0, 0, 1], 0.1, 1.0)]), "3-vector"),
        (dict(cylinders=[dict(centre=[0, 0, 0], axis=[0, 0, 1], radius=0.1, hieght=1)]), "hieght"),
        (dict(cylinders=[dict(centre=[0, 0, 0], axis=[0, 0, 1], radius=0.1)]), "height"),
        (dict(cylinders=["cyl"]), "cyl"),
        (dict(boxes=[Box([0, 0, 0], [0.1, -0.2, 0.3])]), "-0.2"),
        (dict(boxes=[Box([0, 0, 0], [0.1, 0.2, 0.3], 2 * np.eye(3))]), "rotation"),
        (dict(spheres=[Sphere([0, 0, 0], 0)]), "radius"),
        (dict(halfspaces=[HalfSpace([0, 0, 0], [0, 0, 0])]), "normal"),
    ],
)
def test_make_scene_rejects_bad_input(kwargs, fragment):
    with pytest.raises(ValueError, match="(?i)" + fragment.replace("-", r"\-")):
        make_scene(**kwargs)


def test_from_cylinder_rejects_bad_input():
    with pytest.raises(ValueError, match="radius.*-0.3"):
        Scene.from_cylinder([0, 0, 0], [0, 0, 1], -0.3, 1.0)
    with pytest.raises(ValueError, match="axis"):
        Scene.from_cylinder([0, 0, 0], [0, 0, 0], 0.3, 1.0)


# ---------------------------------------------------------------------------
# Collision costs (eq. 16 and eq. 17)
# ---------------------------------------------------------------------------

D_SAMPLES = np.concatenate([np.linspace(-1.0, 1.0, 401), [0.0, 0.05, 0.1, 0.2, -1e-9]])


@pytest.mark.parametrize("eps", [0.05, 0.1, 0.3, 2.0])
def test_costs_match_formulas(eps):
    np.testing.assert_allclose(
        collision_cost_original(D_SAMPLES, eps), ref_cost_original(D_SAMPLES, eps), atol=1e-14
    )
    for d_clear in (eps, 0.5 * eps):
        np.testing.assert_allclose(
            collision_cost_proposed(D_SAMPLES, eps, d_clear),
            ref_cost_proposed(D_SAMPLES, eps, d_clear),
            atol=1e-14,
        )


def test_cost_continuity_and_jump():
    eps = 0.1
    # eq. 16 is C1 at 0 and eps.
    for d0 in (0.0, eps):
        lo, hi = collision_cost_original(d0 - 1e-9, eps), collision_cost_original(d0 + 1e-9, eps)
        assert abs(lo - hi) < 1e-8
        g = jax.grad(collision_cost_original)
        assert abs(g(d0 - 1e-9, eps) - g(d0 + 1e-9, eps)) < 1e-6
    np.testing.assert_allclose(jax.grad(collision_cost_original)(-0.5, eps), -1.0)
    # eq. 17 with d_clear = eps: C1 at eps.
    g = jax.grad(collision_cost_proposed)
    assert abs(collision_cost_proposed(eps - 1e-9, eps, eps)) < 1e-15
    assert abs(g(eps - 1e-9, eps, eps)) < 1e-9 and g(eps + 1e-9, eps, eps) == 0
    # eq. 17 with d_clear < eps: jump at d_clear.
    dc = 0.04
    jump = collision_cost_proposed(dc - 1e-12, eps, dc) - collision_cost_proposed(dc, eps, dc)
    np.testing.assert_allclose(jump, eps / 2 * (dc - eps) ** 2, rtol=1e-6)


@pytest.mark.parametrize("eps", [0.02, 0.1, 0.3, 0.5])
def test_fig4_relation(eps):
    d_neg = np.linspace(-1.0, -1e-6, 200)
    orig = np.asarray(collision_cost_original(d_neg, eps))
    prop = np.asarray(collision_cost_proposed(d_neg, eps, eps))
    # Proposed = eps^2 times the original's quadratic branch (eps/2 vs 1/(2 eps)).
    np.testing.assert_allclose(prop, eps**2 * (d_neg - eps) ** 2 / (2 * eps), rtol=1e-12)
    # Within the quadratic zone the two differ by exactly eps^2.
    d_q = np.linspace(0.0, eps, 50)
    np.testing.assert_allclose(
        collision_cost_proposed(d_q, eps, eps),
        eps**2 * collision_cost_original(d_q, eps),
        atol=1e-15,
    )
    # Original is larger (steeper) for d < 0 over |d| <= 1 m when eps < 1.
    assert np.all(orig > prop)
    # Both zero beyond their thresholds.
    beyond = np.linspace(eps, 2.0, 50)
    np.testing.assert_array_equal(collision_cost_original(beyond + 1e-12, eps), 0.0)
    np.testing.assert_array_equal(collision_cost_proposed(beyond, eps, eps), 0.0)
    np.testing.assert_array_equal(collision_cost_proposed(beyond * 0.5, eps, 0.5 * eps), 0.0)


def test_check_grads_costs():
    eps = 0.1

    def both(d, d_clear):
        return jnp.concatenate(
            [cs.collision_cost_original(d, eps), cs.collision_cost_proposed(d, eps, d_clear)]
        )

    # Order 1 across the kink region (C1 everywhere for eq. 16; eq. 17 with d_clear = eps).
    d = jnp.asarray(np.linspace(-0.15, 0.25, 17) + 3.7e-3)
    check_grads(jax.jit(lambda d: both(d, eps)), (d,), 1, FWD_REV)
    # Order 2 where smooth (eq. 17 with its jump at d_clear = 0.05 < eps).
    d = jnp.array([-0.5, -0.02, 0.03, 0.07, 0.3])
    check_grads(jax.jit(lambda d: both(d, 0.05)), (d,), 2, FWD_REV)


def test_cost_gradients_finite_at_extremes():
    # +inf (e.g. an empty scene) must not poison gradients; eq. 16 is linear at -inf.
    d = jnp.array([-10.0, 0.0, 0.05, 0.1, 1e3, jnp.inf])
    for f in (
        lambda d: collision_cost_original(d, 0.1),
        lambda d: collision_cost_proposed(d, 0.1, 0.05),
    ):
        g = jax.vmap(jax.grad(f))(d)
        assert np.all(np.isfinite(g)), g
        np.testing.assert_array_equal(g[-2:], 0.0)
    np.testing.assert_allclose(jax.grad(collision_cost_original)(-jnp.inf, 0.1), -1.0)


def test_collision_cost_switch_and_vmap():
    d = jnp.asarray(D_SAMPLES)
    p_o = CollisionCostParams(eps=0.1, form="original")
    p_p = CollisionCostParams(eps=0.1, d_clear=0.05, form="proposed")
    np.testing.assert_allclose(collision_cost(d, p_o), collision_cost_original(d, 0.1))
    np.testing.assert_allclose(collision_cost(d, p_p), collision_cost_proposed(d, 0.1, 0.05))
    assert CollisionCostParams(eps=0.1).d_clear == 0.1
    # Form is static: jit specialises on it; eps is a leaf: vmap over it.
    np.testing.assert_allclose(jax.jit(collision_cost)(d, p_o), collision_cost_original(d, 0.1))
    eps = jnp.array([0.05, 0.1, 0.2])
    batched = CollisionCostParams(eps=eps, d_clear=eps, form="proposed")
    out = jax.vmap(collision_cost, in_axes=(None, 0))(d, batched)
    assert out.shape == (3, d.shape[0])
    for i, e in enumerate(eps):
        np.testing.assert_allclose(out[i], collision_cost_proposed(d, e, e))
    assert jax.tree.leaves(p_o) == [0.1, 0.1]


@pytest.mark.parametrize(
    "kwargs,fragment",
    [
        (dict(eps=0.1, form="quadratic"), "quadratic"),
        (dict(eps=-0.1), "-0.1"),
        (dict(eps=0.0, form="original"), "eps"),
        (dict(eps=0.1, d_clear=0.2), "0.2"),
        (dict(eps=0.1, d_clear=float("nan")), "nan"),
    ],
)
def test_cost_params_reject_bad_input(kwargs, fragment):
    with pytest.raises(ValueError, match="(?i)" + fragment.replace("-", r"\-")):
        CollisionCostParams(**kwargs)


# ---------------------------------------------------------------------------
# Sphere-sphere distance (arm-arm and self collision)
# ---------------------------------------------------------------------------
def test_sphere_pair_distance_values_and_broadcast():
    rng = np.random.default_rng(3)
    ca, cb = rng.normal(size=(5, 3)), rng.normal(size=(4, 3))
    ra, rb = rng.uniform(0.01, 0.2, 5), rng.uniform(0.01, 0.2, 4)
    d = cs.sphere_pair_distance(ca[:, None], ra[:, None], cb[None], rb[None])
    assert d.shape == (5, 4)
    # reference: written out with plain loops
    ref = np.array([[np.sqrt(np.sum((ca[i] - cb[j]) ** 2)) - ra[i] - rb[j] for j in range(4)]
                    for i in range(5)])
    np.testing.assert_allclose(d, ref, rtol=1e-12)
    # touching spheres: zero; overlapping: negative by the overlap
    np.testing.assert_allclose(cs.sphere_pair_distance([0, 0, 0], 0.1, [0.3, 0, 0], 0.2), 0.0,
                               atol=1e-15)
    np.testing.assert_allclose(cs.sphere_pair_distance([0, 0, 0], 0.1, [0.25, 0, 0], 0.2), -0.05)
    # batch of configurations (T, S, 3) against fixed spheres (F, 3)
    t = cs.sphere_pair_distance(rng.normal(size=(7, 5, 1, 3)), ra[:, None], cb, rb)
    assert t.shape == (7, 5, 4)


def test_sphere_pair_distance_gradients():
    ca = jnp.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    cb = jnp.array([[0.4, 0.1, -0.1], [0.0, 0.0, 0.0]])     # second pair: coincident
    f = lambda a, b: jnp.sum(cs.sphere_pair_distance(a, 0.05, b, 0.02) ** 2)  # noqa: E731
    g = jax.grad(f)(ca, cb)
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g[1], 0.0)                  # zero (not NaN) at coincidence
    # autodiff against central finite differences at the regular pair
    fa = lambda a: f(a.reshape(2, 3), cb)                   # noqa: E731
    x0 = np.asarray(ca).ravel()
    fd = [(fa(jnp.asarray(x0 + h)) - fa(jnp.asarray(x0 - h))) / 2e-6
          for h in np.eye(6) * 1e-6]
    np.testing.assert_allclose(np.asarray(g).ravel()[:3], np.asarray(fd)[:3], rtol=1e-6)
    check_grads(lambda a: cs.sphere_pair_distance(a, 0.05, cb[0], 0.02), (ca[0],), order=2)


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-12), (np.float32, 2e-5)])
def test_sphere_union_distance_equals_the_pairwise_minimum(dtype, tol):
    """The blocked matrix-product form (|p|^2 - 2 p.c + |c|^2) against the direct
    min_f |p - c_f| - r_f, points on and off the spheres, a block size that leaves a
    partial last block."""
    rng = np.random.default_rng(3)
    co, ro = rng.uniform(0.4, 1.0, (37, 3)), rng.uniform(0.01, 0.08, 37)
    on = co[:5] + np.stack([ro[:5], 0 * ro[:5], 0 * ro[:5]], axis=1)     # on a surface
    p = np.concatenate([rng.uniform(0.3, 1.1, (500, 3)), on]).astype(dtype)
    ref = np.min(np.linalg.norm(p[:, None].astype(float) - co, axis=-1) - ro, axis=-1)
    got = np.asarray(cs.sphere_union_distance(jnp.asarray(p), jnp.asarray(co, dtype),
                                               jnp.asarray(ro, dtype), chunk=128))
    assert got.shape == ref.shape and np.max(np.abs(got - ref)) < tol
    c = jnp.asarray(p[:40].reshape(4, 10, 3))
    r = jnp.full(10, 0.01, dtype)
    set_d = np.asarray(cs.sphere_set_clearance(c, r, jnp.asarray(co, dtype),
                                             jnp.asarray(ro, dtype)))
    assert np.max(np.abs(set_d - (ref[:40].reshape(4, 10) - 0.01))) < tol
