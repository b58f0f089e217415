"""The least stretch of sec. 4.2's ending (chompjax.ending_floor) against references
computed another way: the convex hull's perimeter and eq. 12's wrapped spring."""

import numpy as np
import pytest

from chompjax.ending_floor import belt_length, ending_strain_floor
from chompjax.replay_checks import convex_hull_perimeter


@pytest.mark.parametrize("p1,p2", [((30e-3, 57e-3), (30e-3, -57e-3)),
                                   ((-10e-3, 60e-3), (45e-3, -70e-3)),
                                   ((5e-3, 60e-3), (20e-3, -55e-3))])
def test_belt_is_the_hull_perimeter_less_the_front(p1, p2):
    # with a point far in front, the hull is the belt round the back plus two long sides
    r, far = 0.0515, np.array([5.0, 0.0])
    hull = convex_hull_perimeter(np.array([p1, p2, far]), r, n_circle=20000)
    front = np.linalg.norm(far - p1) + np.linalg.norm(far - p2)
    assert belt_length(np.array(p1), np.array(p2), r) == pytest.approx(hull - front, abs=2e-5)


def test_belt_of_a_point_inside_the_circle_is_nan():
    assert np.isnan(belt_length(np.array([0.0, 0.01]), np.array([0.0, -0.06]), 0.05))


@pytest.mark.parametrize("p1,p2", [((30e-3, 57e-3), (30e-3, -57e-3)),
                                   ((-20e-3, 60e-3), (10e-3, -66e-3))])
def test_belt_is_eq_12s_wrapped_spring(p1, p2):
    # the ring model's own tangent-arc-tangent path (eq. 12, JAX), routed round the back
    import jax.numpy as jnp

    from chompjax import ring_energy as re

    r = 0.0515
    a, b = jnp.asarray([*p1, -0.01]), jnp.asarray([*p2, -0.01])
    model = float(re._wrap(a, b, r, via=-1.0)["length"])
    assert belt_length(np.array(p1), np.array(p2), r) == pytest.approx(model, abs=1e-6)


def test_floor_grows_with_the_holder_clearance_and_is_symmetric():
    a = ending_strain_floor(0.05, 0.0998, 0.003, 0.02, y_min=0.057)
    b = ending_strain_floor(0.05, 0.0998, 0.003, 0.02, y_min=0.065)
    assert b["strand"] > a["strand"] > 0.5
    assert a["theta_deg"] == pytest.approx(0.0, abs=0.6)
    assert a["x_out"][0] == pytest.approx(0.05, abs=1e-6)


def test_held_perimeter_is_s_in_over_the_whole_ring():
    # with s_out slack (its chord shorter than its rest length), the firm grasp's
    # perimeter strain is s_in's stretch over the whole ring's rest length
    R, d, t, g_w = 0.05, 0.0998, 0.003, 0.02
    f = ending_strain_floor(R, d, t, g_w, y_min=0.057)
    L = np.pi * (d + t)
    rest = 0.5 * (L - 2 * g_w)
    assert 2 * f["y"] < rest
    assert f["perimeter_held"] == pytest.approx(f["strand"] * rest / L, rel=1e-9)
    assert f["perimeter_held"] > f["perimeter"]


@pytest.mark.parametrize("kw,match", [(dict(R=0.0), "R must"), (dict(g_w=-1.0), "g_w must"),
                                      (dict(y_min=float("nan")), "y_min must")])
def test_floor_rejects_bad_input(kw, match):
    args = dict(R=0.05, d_ring=0.0998, thickness=0.003, g_w=0.02, y_min=0.057) | kw
    with pytest.raises(ValueError, match=match):
        ending_strain_floor(**args)


@pytest.mark.parametrize("x,y", [(0.07, 0.005), (0.0515, 0.02), (0.06, 0.03), (0.03, 0.06),
                                 (-0.02, 0.07), (0.0, 0.052)])
def test_the_taut_loop_through_two_eyelets_is_the_convex_hull(x, y):
    from chompjax.ending_floor import hull_perimeter_pair

    r = 0.0515
    hull = convex_hull_perimeter(np.array([[x, y], [x, -y]]), r, n_circle=20000)
    assert hull_perimeter_pair(x, y, r) == pytest.approx(hull, abs=2e-5)


def test_the_eyelet_floor_keeps_its_rules_and_no_pose_on_a_grid_is_below_it():
    """pr2-paper's holder (bar 20 mm, radius 4 mm, clearance 3 mm, eyelet 3/4 out): the
    floor's pose keeps the rules, and no pair of poses of a coarse search that keeps them,
    mirror images or not, loops the ring through its eyelets less."""
    from chompjax.catch import chord_axis_distance
    from chompjax.ending_floor import eyelet_ending_floor

    R, d, t, g, bc, at, y0 = 0.05, 0.0998, 0.003, 0.02, 0.007, 0.75, 0.0055
    f = eyelet_ending_floor(R, d, t, g, bc, at, y0)
    L = np.pi * (d + t)
    xp = f["x"] - (at - 0.5) * g                        # the bar's centre
    assert xp + 0.5 * g >= R - 1e-9                     # g_out in front: sec. 4.2
    assert np.hypot(max(xp - 0.5 * g, 0.0), f["y"]) >= R + bc - 1e-9
    assert 0.0 < f["perimeter"] < 0.2
    xs, ys = np.linspace(0.0, 0.1, 14), np.linspace(y0, 0.09, 10)
    P = np.array([(x, y) for x in xs for y in ys
                  if np.hypot(np.clip(0.0, x - g / 2, x + g / 2), y) >= R + bc])
    best = np.inf
    for xl, yl in P[::2]:
        for xr, yr in P[1::2]:
            dd, _ = chord_axis_distance(np.array([xl + g / 2, yl]), np.array([xr + g / 2, -yr]))
            if dd < R:
                continue
            e = np.array([[xl + (at - 0.5) * g, yl], [xr + (at - 0.5) * g, -yr]])
            best = min(best, convex_hull_perimeter(e, R + t / 2, n_circle=512) / L - 1)
    assert np.isfinite(best) and best >= f["perimeter"] - 1e-4


def test_an_eyelet_at_the_bars_inside_end_reaches_the_front_wall():
    """The eyelet at the cross-bar's inside end (eyelet_at 0): the bar ahead of it, the
    eyelets come to the front wall and the floor falls (pr2-paper: 7.7 % -> 1.6 %); on the
    eyelets' chord (task.ending = "eyelets") the eyelets themselves are in front, the
    bar clear of the wall, and the floor is no lower than on g_out's."""
    from chompjax.ending_floor import eyelet_ending_floor

    R, d, t, g, bc, y0 = 0.05, 0.0998, 0.003, 0.02, 0.007, 0.0055
    out = eyelet_ending_floor(R, d, t, g, bc, 0.75, y0)["perimeter"]
    f = eyelet_ending_floor(R, d, t, g, bc, 0.0, y0)
    e = eyelet_ending_floor(R, d, t, g, bc, 0.0, y0, chord="eyelets")
    assert f["perimeter"] < 0.5 * out
    assert e["x"] >= R - 1e-9 and np.hypot(e["x"], e["y"]) >= R + bc - 1e-9
    assert e["perimeter"] >= f["perimeter"] - 1e-12 and e["perimeter"] < 0.5 * out
    with pytest.raises(ValueError, match="chord must be 'g_out' or 'eyelets'"):
        eyelet_ending_floor(R, d, t, g, bc, 0.0, y0, chord="g_in")


def test_the_eyelet_floor_refuses_bad_input():
    from chompjax.ending_floor import eyelet_ending_floor

    with pytest.raises(ValueError, match="eyelet_at must be in"):
        eyelet_ending_floor(0.05, 0.1, 0.003, 0.02, 0.007, 1.5, 0.005)
    with pytest.raises(ValueError, match="R must be a positive"):
        eyelet_ending_floor(-0.05, 0.1, 0.003, 0.02, 0.007, 0.75, 0.005)
