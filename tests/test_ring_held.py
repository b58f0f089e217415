"""The firm-grasp ring model (``ring_model = "held"``, chompjax.ring_energy): each spring
keeps its own rest length L0/2 (eq. 1), so a slack spring lends no length to a stretched
one. Analytic cases, continuity, gradients (autodiff vs finite differences) and the
energy of two parallel springs."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import chompjax  # noqa: F401  (enables float64)
from chompjax import ring_energy as re

RING = re.RINGS["pr2-paper"]
L0 = float(re.rest_length(RING))
K = float(re.ring_stiffness(RING))


def _x(l_in, l_out, model):
    return float(re.deformation_from_lengths(jnp.asarray(l_in), jnp.asarray(l_out), RING,
                                             model))


def test_both_taut_is_eq9():
    l_in, l_out = L0 / 2 + 0.01, L0 / 2 + 0.03
    assert _x(l_in, l_out, "held") == pytest.approx(_x(l_in, l_out, "paper"), abs=1e-15)
    assert _x(l_in, l_out, "held") == pytest.approx(0.04)


def test_slack_spring_lends_no_length():
    """s_out slack by 70 mm, s_in stretched by 130 mm (pr2-paper's last step): eq. 9 says
    60 mm, the firm grasp 130 mm (the replay measured 139 mm)."""
    l_in, l_out = L0 / 2 + 0.13, L0 / 2 - 0.07
    assert _x(l_in, l_out, "paper") == pytest.approx(0.06)
    assert _x(l_in, l_out, "held") == pytest.approx(0.13)


def test_both_slack_is_the_less_slack():
    assert _x(L0 / 2 - 0.02, L0 / 2 - 0.05, "held") == pytest.approx(-0.02)


@pytest.mark.parametrize("other", [-0.05, 0.0, 0.03])
def test_continuous_where_a_spring_goes_taut(other):
    e = 1e-9
    a = _x(L0 / 2 - e, L0 / 2 + other, "held")
    b = _x(L0 / 2 + e, L0 / 2 + other, "held")
    assert abs(a - b) < 1e-8


def test_energy_of_parallel_springs():
    """Two springs of rest L0/2 (stiffness 2k each) side by side: 1/2 (2k) (x_in^2 +
    x_out^2), the paper's 1/2 k (x_in + x_out)^2 when the two are equal, none when slack."""
    x_in, x_out = 0.02, 0.05
    u = float(re.energy_from_lengths(jnp.asarray(L0 / 2 + x_in), jnp.asarray(L0 / 2 + x_out),
                                     RING, "held"))
    assert u == pytest.approx(K * (x_in ** 2 + x_out ** 2))
    same = [float(re.energy_from_lengths(jnp.asarray(L0 / 2 + 0.03), jnp.asarray(L0 / 2 + 0.03),
                                         RING, m)) for m in ("held", "paper")]
    assert same[0] == pytest.approx(same[1])
    assert float(re.energy_from_lengths(jnp.asarray(L0 / 2 - 0.01), jnp.asarray(L0 / 2 + 0.02),
                                        RING, "held")) == pytest.approx(K * 0.02 ** 2)


def test_bad_model():
    with pytest.raises(ValueError, match="ring model 'tube'"):
        re.deformation_from_lengths(jnp.asarray(0.2), jnp.asarray(0.2), RING, "tube")


def _points(fx):
    """Grippers beside the cylinder, both strands wrapped: in the caught state."""
    R = 0.05
    gL_in = jnp.array([fx - 0.01, R + 0.015, -0.02])
    return (gL_in, gL_in + jnp.array([0.02, 0.0, 0.0]), gL_in * jnp.array([1.0, -1.0, 1.0]),
            (gL_in + jnp.array([0.02, 0.0, 0.0])) * jnp.array([1.0, -1.0, 1.0]))


@pytest.mark.parametrize("fx", [-0.03, 0.0, 0.04])
def test_gradients_vs_finite_differences(fx):
    pts = _points(fx)
    state = re.RingState.enclosing()

    def u(gl_in):
        return re.ring_energy_from_grasp(gl_in, *pts[1:], RING, 0.05, 0.25, state, "held")

    check_grads(u, (pts[0],), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-4)
    g = jax.grad(u)(pts[0])
    assert np.all(np.isfinite(np.asarray(g)))


def test_shape_and_deformation_agree():
    pts = _points(0.0)
    state = re.RingState.enclosing()
    sh = re.ring_shape(*pts, RING, 0.05, 0.25, state=state, model="held")
    x = re.ring_deformation(*pts, RING, 0.05, 0.25, state=state, model="held")
    assert float(sh.x_d) == pytest.approx(float(x))
    l_in, l_out = re.spring_lengths(*pts, RING, 0.05, 0.25, state)
    assert float(x) == pytest.approx(_x(float(l_in), float(l_out), "held"))
    # symmetric grippers at x = 0: both springs wrap half the cylinder, nearly equal
    assert abs(float(l_in) - float(l_out)) < 0.01 * math.pi * 0.05


def test_sliding_model_is_the_taut_loop_through_the_eyelets():
    """ring_model "sliding": eq. 9 with each grasp segment shrunk onto its eyelet. Eyelets
    ahead of the cylinder, the loop round its back: x_d is the perimeter of the hull of
    the disk (radius R) and the two eyelets (computed without the ring model) less L0,
    within the 2 EYELET_HALF pieces left at them; its gradient matches finite
    differences."""
    from chompjax.replay_checks import convex_hull_perimeter

    R, y, z = 0.05, 0.03, -0.02
    gL_in, gL_out = jnp.array([0.06, y, z]), jnp.array([0.08, y, z])
    pts = (gL_in, gL_out, gL_in * jnp.array([1.0, -1.0, 1.0]),
           gL_out * jnp.array([1.0, -1.0, 1.0]))
    state = re.RingState.enclosing()
    a, b = (np.asarray(p) for p in re.eyelet_points(gL_in, gL_out))
    eye = 0.5 * (a + b)
    assert eye[0] == pytest.approx(0.06 + re.EYELET_AT * 0.02)
    assert np.linalg.norm(b - a) == pytest.approx(2 * re.EYELET_HALF)
    hull = convex_hull_perimeter(np.array([eye, eye * [1, -1, 1]]), R)
    x = float(re.ring_deformation(*pts, RING, R, 0.25, state=state, model="sliding"))
    assert x == pytest.approx(hull - float(re.rest_length(RING)), abs=8 * re.EYELET_HALF)
    assert x > 0.0
    # the firm grasp's pieces make the loop longer than the eyelets' loop
    assert float(re.ring_deformation(*pts, RING, R, 0.25, state=state, model="paper")) > x

    def u(g):
        return re.ring_energy_from_grasp(g, *pts[1:], RING, R, 0.25, state, "sliding")

    check_grads(u, (pts[0],), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-4)


def _drape_closed_form(d_over_r: float) -> float:
    """The least friction that holds a drape whose chord is ``d_over_r`` R from the axis
    with both ends hanging straight down from the rim: at each rim point the pull is the
    chord's unit vector (d/R along the rim's tangent) plus the vertical one, so the pull
    along the rim over the rest is (d/R) / sqrt(2 - (d/R)^2)."""
    return d_over_r / math.sqrt(2.0 - d_over_r ** 2)


@pytest.mark.parametrize("d_over_r", [0.0, 0.5, 0.9, 0.98])
def test_drape_held_is_coulomb_at_the_two_rim_points(d_over_r):
    R = 0.05
    d = d_over_r * R
    s = math.sqrt(R * R - d * d)
    a, b = jnp.array([d, -s, -0.03]), jnp.array([d, s, -0.03])
    mu = _drape_closed_form(d_over_r)
    assert bool(re.drape_held(a, b, R, mu + 1e-6))
    assert d_over_r == 0.0 or not bool(re.drape_held(a, b, R, mu - 1e-3))
    # a chord that misses the disk has nothing to slide off
    assert bool(re.drape_held(a + jnp.array([2 * R, 0, 0]), b + jnp.array([2 * R, 0, 0]),
                              R, 0.0))


def test_sliding_model_keeps_a_drape_friction_holds():
    """ring_model "sliding" with the ring caught: s_out stays over the top face (out_mode
    1) where drape_held (DRAPE_MU) holds it, though the wrap round the front is shorter
    (the paper's model there: 3); with the grippers 5 cm below the top and closer
    together the pull down the side slides it off and the front wrap takes over. x_d
    stays continuous in the held state and its gradient matches finite differences."""
    g_w = float(RING.g_w)
    state = re.RingState(in_caught=jnp.asarray(True), out_front=jnp.asarray(False))

    def pts(x, z, y=0.065):
        return tuple(jnp.array([x + dx, s * y, z]) for s in (1.0, -1.0)
                     for dx in (-0.5 * g_w, 0.5 * g_w))

    def shape(g, model="sliding"):
        gl_in, gl_out, gr_in, gr_out = g
        return re.ring_shape(gl_in, gl_out, gr_in, gr_out, RING, 0.05, 0.25, state=state,
                             model=model)

    held = pts(0.03, -0.011)
    assert int(shape(held).out_mode) == 1 and int(shape(held, "paper").out_mode) == 3
    assert int(shape(pts(0.03, -0.05, 0.053)).out_mode) == 3
    x = [float(shape(pts(0.03 + e, -0.011)).x_d) for e in (-1e-4, 0.0, 1e-4)]
    assert abs(x[2] - 2 * x[1] + x[0]) < 1e-6

    def u(gl_out):
        return re.ring_energy_from_grasp(held[0], gl_out, held[2], held[3], RING, 0.05, 0.25,
                                         state, "sliding")

    check_grads(u, (held[1],), order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-4)
