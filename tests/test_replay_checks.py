"""The physics replay against analytic references (chompjax.replay_checks): the taut loop,
the capstan equation, a ring released round the cylinder; and the refined numerics (twice
the vertices: smaller contact radius on a grown cylinder) giving the same answers."""

import math

import numpy as np
import pytest

from chompjax import physics
from chompjax import replay_checks as rc
from chompjax import ring_energy as re


def test_convex_hull_perimeter_analytic():
    # a disk alone: 2 pi R; a disk and a far point: two tangents and the arc between
    assert rc.convex_hull_perimeter(np.zeros((1, 2)), 0.05) == pytest.approx(
        2 * math.pi * 0.05, rel=1e-6)
    d, R = 0.2, 0.05
    ref = 2 * math.sqrt(d * d - R * R) + R * (2 * math.pi - 2 * math.acos(R / d))
    assert rc.convex_hull_perimeter(np.array([[d, 0.0]]), R) == pytest.approx(ref, rel=1e-6)


@pytest.mark.parametrize("ring, R", [("pr2-paper", 0.05), ("nitrile", 0.025)])
def test_taut_loop(ring, R):
    """A ring held taut round the cylinder settles to the taut-loop perimeter (2 mm)."""
    r = rc.taut_loop_check(ring, R)
    print(r)
    assert r["strain"] > 0.03                      # taut, not slack
    assert abs(r["winding_number"]) == 1
    assert abs(r["error_m"]) < 0.002


def test_ending_floor_is_what_the_replay_settles_to():
    """Held at the end pose of least stretch that sec. 4.2's ending allows
    (chompjax.ending_strain_floor: pr2-paper's ring and holder clearance), the simulated
    ring settles to the floor's strains: s_in round the back at the floor's strand strain,
    s_out slack, the perimeter at the firm grasp's floor, above the taut loop's."""
    r = rc.ending_floor_check("pr2-paper", 0.05, y_min=0.057, settle_s=2.0)
    print(r)
    assert abs(r["winding_number"]) == 1
    assert abs(r["s_in_strain"] - r["floor_strand"]) < 0.015
    assert abs(r["s_out_strain"]) < 0.01                           # slack, not stretched
    assert abs(r["strain"] - r["floor_perimeter_held"]) < 0.01
    assert r["floor_perimeter_held"] > r["floor_perimeter_taut"] + 0.05


def test_taut_loop_twice_the_vertices():
    ring = re.RINGS["pr2-paper"]
    N, _ = physics.element_count(ring)
    r = rc.taut_loop_check(ring, 0.05, n_elements=2 * N)
    print(r)
    assert r["n_elements"] >= 2 * N - 1
    assert abs(r["error_m"]) < 0.002


@pytest.mark.parametrize("mu", [0.3, 0.6])
def test_capstan(mu):
    """A strand wrapped pi round the cylinder slips at T_B / T_A = e^(mu theta) (10 %)."""
    r = rc.capstan_check(mu, math.pi)
    print(r)
    assert r["ratio"] is not None, "never slipped"
    assert abs(r["rel_error"]) < 0.10


def test_capstan_frictionless_slips_at_once():
    r = rc.capstan_check(0.0, math.pi)
    assert r["ratio"] is not None and r["ratio"] < 1.1


def test_release_stays_on():
    """A ring 3 % stretched round the cylinder, let go, stays on it, at the analytic strain
    (the centre line rests at R + t/2: the contact margin is compensated)."""
    r = rc.release_check("pr2-paper", 0.05, strain=0.03)
    print(r)
    assert r["stays_on"] and not r["flew_off"]
    assert r["final_speed_m_s"] < 0.05
    assert r["final_strain"] == pytest.approx(0.03, abs=0.004)


def test_release_above_the_top_is_not_on():
    r = rc.release_check("pr2-paper", 0.05, strain=0.03, z=0.005)
    assert not r["stays_on"]


def test_refined_model_keeps_the_centre_line_contact():
    """Twice the vertices: MuJoCo needs a thinner tube, and the cylinder grows by what the
    tube lost, so the centre line still meets it at R + t/2."""
    ring = re.RINGS["nitrile"]
    N, r0 = physics.element_count(ring)
    assert r0 == pytest.approx(0.5 * float(ring.thickness))
    rm = physics.build_model(ring, 0.025, 0.15, (0, 0, -9.81), n_elements=2 * N)
    t = float(ring.thickness)
    assert rm.contact_radius < 0.5 * t
    grown = rm.model.geom_size[rm.cyl_geom][0]
    assert grown == pytest.approx(0.025 + 0.5 * t - rm.contact_radius)
    assert rm.model.flex_radius[0] == pytest.approx(rm.contact_radius - 2 * physics.MARGIN)
    with pytest.raises(ValueError, match="contact radius"):
        physics.element_count(ring, 40 * N)
    with pytest.raises(ValueError, match="friction"):
        physics.contact_attrs(1e-4, -0.1)


def test_strand_strains_split_the_loop():
    """Each free strand's strain over its own rest length: zero on the rest circle, the
    scale on a scaled one, and only s_in's when s_in alone is stretched."""
    rm = physics.build_model(re.RINGS["pr2-paper"], 0.05, 0.2, (0, 0, -9.81))
    p0 = rm.vert_pos0 - rm.vert_pos0.mean(axis=0)
    np.testing.assert_allclose(physics.strand_strains(rm, p0[None]), 0.0, atol=1e-6)
    np.testing.assert_allclose(physics.strand_strains(rm, 1.1 * p0[None]), 0.1, atol=1e-6)
    p = p0.copy()
    b = int(rm.hold_right[-1]) + 1
    p[b:] *= 1.3                         # s_in's free vertices pushed out: s_in longer
    s_out, s_in = physics.strand_strains(rm, p[None])[0]
    assert abs(s_out) < 1e-6 and s_in > 0.05


@pytest.mark.parametrize("n_elements,dt,eyelet", [(None, None, "fixed"), (96, 5e-5, "fixed"),
                                                  (None, None, "swivel"),
                                                  (96, 5e-5, "swivel")])
def test_sliding_loop_is_the_taut_loop_through_the_eyelets(n_elements, dt, eyelet):
    """The sliding grasp: the ring runs through two eyelets ahead of the cylinder and
    settles to the taut loop through their centres (the hull of the two points and the
    disk of radius R + t/2, computed without MuJoCo), at the replay's numerics and at
    twice the vertices and half the step; it stays threaded (within an eyelet's radius).
    A swivel hoop ends in line with the simulated ring's own straight way through it
    (the bisector of its directions 12 mm out either side: where a frictionless swivel
    has no moment); a fixed one, across the grasp segment, stays at an angle to it
    (0.62-0.69 of the way in line)."""
    r = rc.sliding_loop_check(n_elements=n_elements, dt=dt, eyelet=eyelet)
    assert r["strain"] > 0.10                       # taut: 14.8 % in the taut loop
    assert abs(r["error_m"]) < 3e-3, r
    assert r["off_eyelet_m"] < r["eyelet_radius_m"] and abs(r["winding_number"]) == 1
    line = r["hoop_alignment"]
    assert np.all(line > 0.95) if eyelet == "swivel" else np.all(line < 0.8), r


def _hull_bisector(e, o, r):
    """The bisector at e of the convex hull (scipy's Qhull) of e, o and the circle of
    radius r sampled at 4000 angles; None where e is no hull vertex."""
    from scipy.spatial import ConvexHull

    a = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    pts = np.concatenate([[e[:2]], [o[:2]], r * np.stack([np.cos(a), np.sin(a)], 1)])
    h = list(ConvexHull(pts).vertices)
    if 0 not in h:
        return None
    i = h.index(0)
    prv, nxt = pts[h[i - 1]], pts[h[(i + 1) % len(h)]]
    u_in, u_out = pts[0] - prv, nxt - pts[0]
    v = u_in / np.linalg.norm(u_in) + u_out / np.linalg.norm(u_out)
    return v / np.linalg.norm(v)


def test_the_swivels_taut_loop_direction_is_the_hulls_bisector():
    """physics.taut_loop_direction (tangent points in closed form) against the convex
    hull of the two eyelets and a finely sampled circle (scipy's Qhull): the same
    direction up to sign, and None exactly where the eyelet is no hull vertex (over the
    circle, or in the shadow of the other eyelet)."""
    rng = np.random.default_rng(3)
    r, agree, none = 0.05, 0, 0
    for _ in range(300):
        e, o = (np.append(rng.uniform(-0.12, 0.12, 2), -0.02) for _ in range(2))
        got, ref = physics.taut_loop_direction(e, o, r), _hull_bisector(e, o, r)
        assert (got is None) == (ref is None), (e, o, got, ref)
        if got is None:
            none += 1
            continue
        assert got[2] == 0.0 and abs(np.linalg.norm(got) - 1) < 1e-12
        assert abs(float(got[:2] @ ref)) > 1 - 1e-5, (e, o, got, ref)
        agree += 1
    assert agree > 150 and none > 20                    # both cases met
    assert physics.taut_loop_direction([0.01, 0.0, 0.0], [0.1, 0.0, 0.0], r) is None
    assert physics.taut_loop_direction([0.06, 0.0, 0.0], [0.1, 0.0, 0.0], r) is None
