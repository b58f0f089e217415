"""Tests for chompjax.ring_energy (paper eqs. 1, 7-14)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.test_util import check_grads

import chompjax  # noqa: F401  (enables float64)
from chompjax.ring_energy import (
    MATERIALS,
    N_POLY,
    RINGS,
    Ring,
    cross_section_area,
    is_stretched,
    rest_length,
    ring_deformation,
    ring_energy,
    ring_energy_from_grasp,
    ring_from_material,
    ring_shape,
    ring_stiffness,
    spring_length_draped,
    spring_length_straight,
    spring_length_wrapped,
)

R = 0.025
H = 0.1
RING = RINGS["nitrile"]
GW = float(RING.g_w)
L0 = float(rest_length(RING))


def a3(*xs):
    return jnp.array(xs, dtype=jnp.float64)


def xd_of(p, ring=RING, R=R, h=H):
    return ring_deformation(p[..., 0, :], p[..., 1, :], p[..., 2, :], p[..., 3, :], ring, R, h)


def shape_of(p, ring=RING, R=R, h=H):
    return ring_shape(p[..., 0, :], p[..., 1, :], p[..., 2, :], p[..., 3, :], ring, R, h)


# ------------------------------------------------------------------------------------------
# Ring parameters
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, d, t, E",
    [
        ("pr2-paper", 0.0998, 0.003, 4.125e6),
        ("nitrile", 0.0494, 0.003, 4.125e6),
        ("silicone", 0.0497, 0.0035, MATERIALS["silicone"].youngs_modulus),
        ("rubber-band", 0.047, 0.001, MATERIALS["natural-rubber"].youngs_modulus),
    ],
)
def test_preset_values(name, d, t, E):
    ring = RINGS[name]
    L0 = math.pi * d
    A0 = math.pi * t * t / 4
    assert float(rest_length(ring)) == pytest.approx(L0, rel=1e-12)
    assert float(cross_section_area(ring)) == pytest.approx(A0, rel=1e-12)
    assert float(ring_stiffness(ring)) == pytest.approx(E * A0 / L0, rel=1e-12)
    assert float(ring.stiffness) == pytest.approx(E * A0 / L0, rel=1e-12)
    assert float(ring.g_w) == 0.02


def test_preset_numbers_and_ordering():
    # PR2: k = 4.125e6 * pi (3 mm)^2 / 4 / (pi * 99.8 mm) = 92.998 N/m.
    assert float(ring_stiffness(RINGS["pr2-paper"])) == pytest.approx(92.9985, rel=1e-5)
    assert float(ring_stiffness(RINGS["nitrile"])) == pytest.approx(187.8796, rel=1e-5)
    E = {k: MATERIALS[k].youngs_modulus for k in MATERIALS}
    assert E["nitrile"] > E["silicone"] > E["natural-rubber"]  # paper sec. 7


@pytest.mark.parametrize(
    "field, value",
    [
        ("d_ring", -0.05),
        ("d_ring", 0.0),
        ("thickness", float("nan")),
        ("youngs_modulus", 0.0),
        ("density", -1.0),
        ("elongation_at_break", float("inf")),
        ("g_w", -0.01),
    ],
)
def test_bad_ring_raises(field, value):
    kw = dict(
        d_ring=0.05, thickness=0.003, youngs_modulus=4e6, density=1000.0,
        elongation_at_break=3.0, g_w=0.02,
    )
    kw[field] = value
    with pytest.raises(ValueError, match=field):
        Ring(**kw)


def test_ring_from_material_bad():
    with pytest.raises(ValueError, match="unobtainium"):
        ring_from_material("unobtainium", 0.05, 0.003)
    with pytest.raises(ValueError, match="thickness"):
        ring_from_material("nitrile", 0.05, -0.003)


def test_ring_is_pytree():
    leaves, treedef = jax.tree_util.tree_flatten(RING)
    assert len(leaves) == 7          # with the sliding grasp's eyelet_at
    assert jax.tree_util.tree_unflatten(treedef, leaves).name == "nitrile"
    k = jax.jit(ring_stiffness)(RING)
    assert float(k) == pytest.approx(float(ring_stiffness(RING)))
    # vmap over a batch of rings
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, 2 * x]), RING)
    ks = jax.vmap(ring_stiffness)(batch)
    assert ks.shape == (2,)
    # differentiable w.r.t. ring parameters
    g = jax.grad(lambda r: ring_energy(0.01, r))(RING)
    assert np.isfinite(float(g.youngs_modulus))


# ------------------------------------------------------------------------------------------
# Spring lengths, known geometry
# ------------------------------------------------------------------------------------------


def test_straight_ring_exact():
    # All points above the top: both springs straight.
    gL_in, gL_out = a3(-0.01, 0.04, 0.05), a3(0.01, 0.04, 0.05)
    gR_in, gR_out = a3(-0.01, -0.05, 0.06), a3(0.01, -0.045, 0.05)
    expect = (
        float(jnp.linalg.norm(gR_in - gL_in)) + float(jnp.linalg.norm(gR_out - gL_out))
        + 2 * GW - L0
    )
    s = ring_shape(gL_in, gL_out, gR_in, gR_out, RING, R, H)
    assert float(s.x_d) == pytest.approx(expect, abs=1e-15)
    assert not bool(s.in_wrapped) and int(s.out_mode) == 0
    # Far away in xy (misses the disk), below the top: also straight.
    sh = a3(-0.2, 0.0, -0.1)
    s = ring_shape(gL_in + sh, gL_out + sh, gR_in + sh, gR_out + sh, RING, R, H)
    assert float(s.x_d) == pytest.approx(expect, abs=1e-15)
    assert float(spring_length_straight(gL_in, gR_in, GW)) == pytest.approx(
        float(jnp.linalg.norm(gR_in - gL_in)) + GW
    )


def test_is_stretched_matches_xd_for_straight_springs():
    for sep in [0.03, 0.05, 0.0576, 0.0577, 0.06, 0.08]:
        PL, PR = a3(-0.1, sep / 2, 0.05), a3(-0.1, -sep / 2, 0.05)
        off = a3(0.0, 0.0, 0.0)
        xd = ring_deformation(PL, PL + off, PR, PR + off, RING, R, H)
        assert bool(is_stretched(PL, PR, RING)) == bool(xd > 0)


@pytest.mark.parametrize("p, y0, dz", [(0.01, 0.04, 0.0), (0.001, 0.06, 0.0), (0.02, 0.03, 0.02)])
def test_wrapped_symmetric_analytic(p, y0, dz):
    # a = (-p, y0), b = (-p, -y0): wrap round the back (-x) side.
    a, b = a3(-p, y0, -0.01), a3(-p, -y0, -0.01 - dz)
    d = math.hypot(p, y0)
    t = math.sqrt(d * d - R * R)
    phi = 2 * math.atan2(y0, p)  # polar angle between a and b around the back
    arc = R * (phi - 2 * math.acos(R / d))
    assert arc > 0
    l_xy = 2 * t + arc
    expect = math.hypot(l_xy, dz) + GW
    assert float(spring_length_wrapped(a, b, R, GW)) == pytest.approx(expect, rel=1e-12)
    # mirror to the front: same length, wrap on the +x side
    am, bm = a * a3(-1, 1, 1), b * a3(-1, 1, 1)
    assert float(spring_length_wrapped(am, bm, R, GW)) == pytest.approx(expect, rel=1e-12)
    s = ring_shape(a, am, b, bm, RING, R, H)
    assert bool(s.in_wrapped)
    # contact (tangent) points lie on the back of the circle
    pc = np.asarray(s.in_contact_points)
    np.testing.assert_allclose(np.hypot(pc[:, 0], pc[:, 1]), R, rtol=1e-12)
    assert np.all(pc[:, 0] < 0)


def test_wrapped_no_crossing_is_straight_and_clamps():
    a, b = a3(0.05, 0.05, -0.01), a3(0.05, -0.05, -0.02)
    assert float(spring_length_wrapped(a, b, R, GW)) == pytest.approx(
        float(jnp.linalg.norm(b - a)) + GW, rel=1e-14
    )
    # endpoint on the axis is pushed to +x on the rim: from (R, 0) to (R, -0.05) is tangent
    a, b = a3(0.0, 0.0, 0.0), a3(R, -0.05, 0.0)
    assert float(spring_length_wrapped(a, b, R, 0.0)) == pytest.approx(0.05, rel=1e-12)


def test_draped_hand_computed():
    y = 0.05
    # two contacts: both ends 1 cm below the top, line through the centre
    a, b = a3(0.0, y, -0.01), a3(0.0, -y, -0.01)
    expect = 2 * math.hypot(y - R, 0.01) + 2 * R + GW
    assert float(spring_length_draped(a, b, R, GW)) == pytest.approx(expect, rel=1e-12)
    # one contact: a below, b high above so the hull uses only the near rim point
    a, b = a3(0.0, y, -0.01), a3(0.0, -y, 0.005)
    expect = math.hypot(y - R, 0.01) + math.hypot(y + R, 0.005) + GW
    assert float(spring_length_draped(a, b, R, GW)) == pytest.approx(expect, rel=1e-12)
    # chord off-centre at x = 0.015: half chord sqrt(R^2 - x^2) = 0.02
    a, b = a3(0.015, y, -0.01), a3(0.015, -y, -0.02)
    c = 0.02
    expect = math.hypot(y - c, 0.01) + 2 * c + math.hypot(y - c, 0.02) + GW
    assert float(spring_length_draped(a, b, R, GW)) == pytest.approx(expect, rel=1e-12)
    # clears the top / misses the circle: straight
    for a, b in [(a3(0.0, y, 0.01), a3(0.0, -y, 0.0)), (a3(0.03, y, -0.01), a3(0.03, -y, -0.01))]:
        assert float(spring_length_draped(a, b, R, GW)) == pytest.approx(
            float(jnp.linalg.norm(b - a)) + GW, rel=1e-14
        )


def test_ring_shape_out_draped_modes_and_polylines():
    gL_in, gR_in = a3(-0.03, 0.05, -0.01), a3(-0.03, -0.05, -0.01)
    gL_out, gR_out = a3(0.0, 0.05, -0.01), a3(0.0, -0.05, -0.01)
    s = ring_shape(gL_in, gL_out, gR_in, gR_out, RING, R, H)
    assert int(s.out_mode) == 1 and int(s.out_contacts) == 2
    expect = 2 * math.hypot(0.05 - R, 0.01) + 2 * R + GW
    assert float(s.l_out) == pytest.approx(expect, rel=1e-12)
    assert float(s.x_d) == pytest.approx(float(s.l_in + s.l_out) - L0, abs=1e-15)
    assert s.in_points.shape == s.out_points.shape == (N_POLY, 3)
    # polylines start and end at the grasp points and have (close to) the spring length
    for pts, l, a, b in [(s.in_points, s.l_in, gL_in, gR_in), (s.out_points, s.l_out, gL_out,
                                                                   gR_out)]:
        pts = np.asarray(pts)
        np.testing.assert_allclose(pts[0], a, atol=1e-15)
        np.testing.assert_allclose(pts[-1], b, atol=1e-15)
        poly_len = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))
        assert poly_len == pytest.approx(float(l) - GW, rel=2e-3)
    np.testing.assert_allclose(np.asarray(s.out_contact_points)[:, 2], 0.0, atol=1e-15)
    # under the bottom face: both ends 1 cm above z = -h
    down = a3(0, 0, H - 0.02)
    sb = ring_shape(gL_in, gL_out - down, gR_in, gR_out - down, RING, R, H)
    assert int(sb.out_mode) == 2 and int(sb.out_contacts) == 2
    assert float(sb.l_out) == pytest.approx(expect, rel=1e-12)
    np.testing.assert_allclose(np.asarray(sb.out_contact_points)[:, 2], -H, atol=1e-15)


def test_ring_shape_in_wrapped_out_straight_when_inserted():
    # grippers ahead (x > 0), below the top: s_in wraps the back, s_out straight in front
    gL_in, gR_in = a3(-0.02, 0.04, -0.02), a3(-0.02, -0.04, -0.02)
    gL_out, gR_out = a3(0.03, 0.04, -0.02), a3(0.03, -0.04, -0.02)
    s = ring_shape(gL_in, gL_out, gR_in, gR_out, RING, R, H)
    assert bool(s.in_wrapped) and int(s.out_mode) == 0
    assert float(s.l_out) == pytest.approx(0.08 + GW, rel=1e-14)
    pts = np.asarray(s.in_points)
    assert pts[:, 0].min() == pytest.approx(-R, rel=1e-3)  # reaches the back of the cylinder


# ------------------------------------------------------------------------------------------
# Energy
# ------------------------------------------------------------------------------------------


def test_energy_slack_zero_and_monotone():
    assert float(ring_energy(-0.01, RING)) == 0.0
    assert float(ring_energy(0.0, RING)) == 0.0
    k = float(ring_stiffness(RING))
    assert float(ring_energy(0.01, RING)) == pytest.approx(0.5 * k * 1e-4, rel=1e-14)
    # symmetric configurations, increasing gripper separation 2y: above the top (straight,
    # slack at first) and 1 cm below it (s_in wrapped, s_out draped / wrapped)
    for z, ys in [(0.02, np.linspace(0.005, 0.08, 60)), (-0.01, np.linspace(0.03, 0.08, 60))]:
        y = jnp.asarray(ys)
        one = jnp.ones_like(y)
        gL_in = jnp.stack([-0.01 * one, y, z * one], -1)
        gL_out = jnp.stack([0.01 * one, y, z * one], -1)
        gR_in, gR_out = gL_in * a3(1, -1, 1), gL_out * a3(1, -1, 1)
        xs = np.asarray(ring_deformation(gL_in, gL_out, gR_in, gR_out, RING, R, H))
        us = np.asarray(ring_energy_from_grasp(gL_in, gL_out, gR_in, gR_out, RING, R, H))
        assert np.all(np.diff(xs) > 0)
        assert np.all(np.diff(us) >= 0) and us[-1] > 0
        if z > 0:
            assert xs[0] < 0 and us[0] == 0.0


# ------------------------------------------------------------------------------------------
# Continuity across tangency switches
# ------------------------------------------------------------------------------------------


def _across(fn, eps=1e-7):
    vals = [fn(-eps), fn(0.0), fn(eps)]
    return [float(v.x_d) for v in vals], vals


def test_continuity_in_tangency_back_and_front():
    for x0 in (-R, R):
        def fn(e, x0=x0):
            x = x0 * (1 + 0.0) + e
            return ring_shape(a3(x, 0.05, -0.01), a3(0.06, 0.05, 0.02), a3(x, -0.04, -0.015),
                              a3(0.06, -0.05, 0.02), RING, R, H)

        xd, sh = _across(fn)
        assert max(xd) - min(xd) < 1e-6
        flags = {bool(s.in_wrapped) for s in sh}
        assert flags == {True, False}


def test_continuity_in_endpoint_on_circle():
    # gR_in slides radially onto the circle; the segment leaves the rim outward
    def fn(e):
        return ring_shape(a3(-0.06, 0.03, -0.01), a3(0.06, 0.05, 0.02),
                          a3(-(R + e) * 0.6, -(R + e) * 0.8, -0.01), a3(0.06, -0.05, 0.02),
                          RING, R, H)

    xd, _ = _across(fn)
    assert max(xd) - min(xd) < 1e-6


def test_continuity_out_tangency_below_top():
    def fn(e):
        x = R + e
        return ring_shape(a3(-0.06, 0.05, 0.03), a3(x, 0.05, -0.01), a3(-0.06, -0.05, 0.03),
                          a3(x, -0.04, -0.012), RING, R, H)

    xd, sh = _across(fn)
    assert max(xd) - min(xd) < 1e-6
    assert len({int(s.out_mode) for s in sh}) == 2


def test_continuity_out_tangency_above_top_line():
    # strand above the rim at the tangent point: draped == straight on both sides
    def fn(e):
        x = R + e
        return ring_shape(a3(-0.06, 0.05, 0.03), a3(x, 0.05, 0.01), a3(-0.06, -0.05, 0.03),
                          a3(x, -0.05, -0.005), RING, R, H)

    xd, _ = _across(fn)
    assert max(xd) - min(xd) < 1e-6


def test_continuity_drape_meets_straight():
    # line from (u=0, z=-0.005) with slope 0.2 passes exactly through the near rim point
    y = 0.05

    def fn(e):
        return ring_shape(a3(-0.06, y, 0.03), a3(0.0, y, -0.005), a3(-0.06, -y, 0.03),
                          a3(0.0, -y, 0.015 + e), RING, R, H)

    xd, sh = _across(fn)
    assert max(xd) - min(xd) < 1e-6
    assert {int(s.out_contacts) for s in sh} == {0, 1}


# ------------------------------------------------------------------------------------------
# Gradients
# ------------------------------------------------------------------------------------------

GENERIC = {
    # in wrapped (back), out draped with 2 contacts
    "wrap_drape2": [[-0.012, 0.04, -0.01], [0.006, 0.043, -0.012], [-0.013, -0.045, -0.008],
                    [0.004, -0.04, -0.011]],
    # in wrapped, out draped with 1 contact
    "wrap_drape1": [[-0.012, 0.04, -0.01], [0.003, 0.043, -0.012], [-0.013, -0.045, -0.008],
                    [0.004, -0.044, 0.04]],
    # in wrapped, out wrapped in front
    "wrap_wrap": [[-0.01, 0.04, -0.01], [0.021, 0.043, -0.012], [-0.013, -0.045, -0.008],
                  [0.022, -0.04, -0.011]],
    # inserted: in wrapped, out straight in front
    "inserted": [[-0.005, 0.035, -0.02], [0.031, 0.033, -0.021], [-0.004, -0.036, -0.019],
                 [0.032, -0.034, -0.02]],
    # above: all straight
    "straight": [[-0.01, 0.05, 0.02], [0.01, 0.052, 0.021], [-0.011, -0.05, 0.019],
                 [0.012, -0.048, 0.02]],
}


_energy_of = lambda q: ring_energy(xd_of(q), RING)


@pytest.mark.parametrize("case", sorted(GENERIC))
@pytest.mark.parametrize("fn", [xd_of, _energy_of], ids=["x_d", "U"])
def test_check_grads(case, fn):
    p = jnp.array(GENERIC[case], dtype=jnp.float64)
    assert float(xd_of(p)) > 0  # stretched: the energy is smooth there
    check_grads(fn, (p,), order=2, modes=["fwd", "rev"], eps=1e-6, atol=1e-6, rtol=1e-5)


def test_check_grads_energy_scalar():
    check_grads(lambda x: ring_energy(x, RING), (jnp.array(0.013),), order=2,
                modes=["fwd", "rev"], eps=1e-6)


def test_case_modes():
    modes = {c: shape_of(jnp.array(GENERIC[c])) for c in GENERIC}
    assert int(modes["wrap_drape2"].out_mode) == 1 and int(modes["wrap_drape2"].out_contacts) == 2
    assert int(modes["wrap_drape1"].out_mode) == 1 and int(modes["wrap_drape1"].out_contacts) == 1
    assert int(modes["wrap_wrap"].out_mode) == 3
    assert int(modes["inserted"].out_mode) == 0 and bool(modes["inserted"].in_wrapped)
    assert int(modes["straight"].out_mode) == 0 and not bool(modes["straight"].in_wrapped)


# ------------------------------------------------------------------------------------------
# Fuzz: value and gradient finite on random and degenerate configurations
# ------------------------------------------------------------------------------------------

BATCH = 200


def _value_and_grads(p):
    # One scalar whose gradient is finite iff every summand's gradient is (a NaN or inf in any
    # of them propagates), to keep compilation cheap; the values come back as aux.
    def total(q):
        x = xd_of(q)
        u = ring_energy(x, RING)
        lw = spring_length_wrapped(q[0], q[2], R, GW)
        ld = spring_length_draped(q[1], q[3], R, GW)
        return x + u + lw + ld, (x, u, lw, ld)

    (_, vals), g = jax.value_and_grad(total, has_aux=True)(p)
    return vals, g, shape_of(p)


_fuzz = jax.jit(jax.vmap(_value_and_grads))


def _degenerate_point(rng, dtype):
    kind = rng.integers(8)
    z = rng.choice([0.0, -H, rng.uniform(-0.05, 0.05), -1e-300])
    th = rng.uniform(-np.pi, np.pi)
    if kind == 0:  # on the circle
        return np.array([R * np.cos(th), R * np.sin(th), z])
    if kind == 1:  # on the axis
        return np.array([0.0, 0.0, z])
    if kind == 2:  # tangency line x = +-R
        return np.array([rng.choice([-R, R]), rng.uniform(-0.06, 0.06), z])
    if kind == 3:  # inside the disk
        r = rng.uniform(0, R)
        return np.array([r * np.cos(th), r * np.sin(th), z])
    if kind == 4:  # just off the circle
        r = R * (1 + rng.choice([-1, 1]) * 10.0 ** rng.uniform(-15, -6))
        return np.array([r * np.cos(th), r * np.sin(th), z])
    return rng.uniform(-0.08, 0.08, 3)


def _make_batch(rng, dtype):
    p = rng.uniform(-0.08, 0.08, (BATCH, 4, 3))
    p[:, :, 2] = rng.uniform(-0.05, 0.03, (BATCH, 4))
    for i in range(BATCH):
        style = rng.integers(8)
        if style == 0:  # coincident points
            p[i, :] = _degenerate_point(rng, dtype)
        elif style == 1:  # zero-length springs
            p[i, 2] = p[i, 0]
            p[i, 3] = p[i, 1]
        elif style == 2:  # vertical springs
            p[i, 2, :2] = p[i, 0, :2]
            p[i, 3, :2] = p[i, 1, :2]
        elif style == 3:  # exact tangency of both springs
            y1, y2 = rng.uniform(-0.06, 0.06, 2)
            x = rng.choice([-R, R])
            p[i, 0, :2], p[i, 2, :2] = (x, y1), (x, y2)
            p[i, 1, :2], p[i, 3, :2] = (-x, y2), (-x, y1)
        elif style == 4:  # all degenerate points
            for j in range(4):
                p[i, j] = _degenerate_point(rng, dtype)
        elif style == 5:  # line through the centre
            th = rng.uniform(-np.pi, np.pi)
            r1, r2 = rng.uniform(0, 0.06, 2)
            d = np.array([np.cos(th), np.sin(th)])
            p[i, 0, :2], p[i, 2, :2] = r1 * d, -r2 * d
            p[i, 1, :2], p[i, 3, :2] = r2 * d, -r1 * d
        elif style == 6:  # mixed
            j = rng.integers(4)
            p[i, j] = _degenerate_point(rng, dtype)
        # style 7: generic random
    return jnp.asarray(p, dtype=dtype)


@settings(max_examples=50, deadline=None, derandomize=True)  # 50 x 200 = 10^4 cases
@given(seed=st.integers(0, 2**32 - 1), f32=st.booleans())
def test_fuzz_finite(seed, f32):
    dtype = jnp.float32 if f32 else jnp.float64
    rng = np.random.default_rng(seed)
    p = _make_batch(rng, dtype)
    (x, u, lw, ld), g, s = _fuzz(p)
    for arr in (x, u, lw, ld, g, s.l_in, s.l_out, s.in_points, s.out_points,
                s.in_contact_points, s.out_contact_points):
        assert arr.dtype == dtype
        assert np.all(np.isfinite(np.asarray(arr)))
    assert np.all(np.asarray(u) >= 0)
    # l >= straight length (taut paths never beat the chord)
    l_in_straight = np.linalg.norm(np.asarray(p[:, 2] - p[:, 0], np.float64), axis=-1) + GW
    l_out_straight = np.linalg.norm(np.asarray(p[:, 3] - p[:, 1], np.float64), axis=-1) + GW
    tol = 1e-5 if f32 else 1e-12
    outside = np.all(np.linalg.norm(np.asarray(p[..., :2], np.float64), axis=-1) >= R, axis=-1)
    assert np.all((np.asarray(s.l_in) >= l_in_straight - tol)[outside])
    assert np.all(np.asarray(s.l_out) >= l_out_straight - tol)


# ------------------------------------------------------------------------------------------
# Batch shapes and dtypes
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("batch", [(), (1,), (4, 3)])
def test_batch_shapes_equal_loop(batch):
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.06, 0.06, batch + (4, 3))
    p[..., 2] = rng.uniform(-0.03, 0.02, batch + (4,))
    p = jnp.asarray(p)
    x = xd_of(p)
    s = shape_of(p)
    assert x.shape == batch
    assert s.in_points.shape == batch + (N_POLY, 3)
    assert s.out_contact_points.shape == batch + (2, 3)
    flat = p.reshape((-1, 4, 3))
    loop = np.array([float(xd_of(q)) for q in flat]).reshape(batch)
    np.testing.assert_allclose(np.asarray(x), loop, rtol=1e-14, atol=1e-16)
    for i, q in list(enumerate(flat))[:3]:
        si = shape_of(q)
        for a, b in zip(jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(si)):
            np.testing.assert_allclose(np.asarray(a).reshape((-1,) + b.shape)[i], b,
                                       rtol=1e-14, atol=1e-16)
    u = ring_energy_from_grasp(p[..., 0, :], p[..., 1, :], p[..., 2, :], p[..., 3, :],
                               RING, R, H)
    assert u.shape == batch
    np.testing.assert_allclose(np.asarray(u), np.asarray(ring_energy(x, RING)), rtol=1e-14)


def test_float32_and_broadcasting():
    cases = jnp.array([GENERIC[c] for c in sorted(GENERIC)])
    p64 = jnp.tile(cases, (BATCH // len(cases), 1, 1))
    (x64, u64, _, _), _, _ = _fuzz(p64)
    (x32, u32, _, _), g32, s32 = _fuzz(p64.astype(jnp.float32))  # compiled by the fuzz test
    assert x32.dtype == u32.dtype == g32.dtype == s32.out_points.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(x32), np.asarray(x64), atol=2e-6)
    np.testing.assert_allclose(np.asarray(u32), np.asarray(u64), rtol=1e-4, atol=1e-8)
    # a batch of left grippers broadcast against single right-gripper points
    p = cases[0]
    gL = jnp.stack([p[0] + a3(0.001 * i, 0, 0) for i in range(5)])
    x = ring_deformation(gL, p[1], p[2], p[3], RING, R, H)
    assert x.shape == (5,)
    assert float(x[0]) == pytest.approx(float(xd_of(p)), rel=1e-14)
