"""The least stretch that sec. 4.2's ending condition forces on a held ring: firmly held
(:func:`ending_strain_floor`) or through a sliding grasp's eyelets
(:func:`eyelet_ending_floor`).

The assembly ends (sec. 4.2, :func:`chompjax.task.ring_inserted`) when the chord between
the outside grasp points gL_out-gR_out no longer crosses the cylinder. Each gripper holds
a piece of ring of length g_w along the assembly direction x (assumption 1, the firm
grasp), so the inside grasp points are g_w behind the outside ones, and s_in, half of the
free ring, must reach from them round the back of the cylinder. With the grasp points at
(x_L, +y) and (x_R, -y), the outside chord clear of the cylinder of radius R and |y| >=
y_min (the holders clear of it), s_in is the belt over the back of the circle of the
ring's centre line, radius r = R + t/2: two tangents and the arc between their contact
points (:func:`belt_length`) from the inside points (x - g_w, +-y), and s_out is the
straight chord. Its strain over the strand's rest length
(pi (d_ring + t) - 2 g_w) / 2 is the least any held plan that ends by sec. 4.2 can reach
(:func:`ending_strain_floor`), whatever the task planner does before. Two perimeters go
with it: with s_out the straight chord (the taut loop through the grasp points, what a
ring whose pieces could slide through the grippers would reach), and with s_out no
shorter than its own rest length (the firm grasp: the chord is shorter, so s_out hangs
slack with all its material, and the perimeter the replay measures is s_in's stretch
over the whole ring). Units: metres.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["belt_length", "ending_strain_floor", "eyelet_ending_floor", "hull_perimeter_pair"]


def belt_length(p1: np.ndarray, p2: np.ndarray, r: float) -> np.ndarray:
    """Length [m] of the belt from p1 (y > 0) round the back (x < 0 side) of the circle of
    radius ``r`` about the origin to p2 (y < 0), (..., 2) points: two tangents and the arc
    between their contact points (eq. 12's shape in the xy plane; NaN for a point inside
    the circle)."""
    p1, p2 = np.asarray(p1, float), np.asarray(p2, float)
    d1, d2 = np.hypot(p1[..., 0], p1[..., 1]), np.hypot(p2[..., 0], p2[..., 1])
    with np.errstate(invalid="ignore"):
        c1 = np.arctan2(p1[..., 1], p1[..., 0]) + np.arccos(r / d1)
        c2 = np.arctan2(p2[..., 1], p2[..., 0]) - np.arccos(r / d2)
        arc = r * np.maximum(2 * np.pi - (c1 - c2), 0.0)
        out = np.sqrt(d1 * d1 - r * r) + np.sqrt(d2 * d2 - r * r) + arc
    return np.where((d1 >= r) & (d2 >= r), out, np.nan)


def ending_strain_floor(R: float, d_ring: float, thickness: float, g_w: float,
                        y_min: float, y_span: float = 0.06, n: int = 601) -> dict:
    """The least strains [-] of a firmly held ring at the ending condition of sec. 4.2.

    Args:
        R: cylinder radius [m]; d_ring, thickness: the ring's inner diameter and cross
            section [m]; g_w: length of ring each gripper holds [m].
        y_min: the least |y| [m] of the grasp points at the end (holder or finger clear of
            the cylinder); |y| is searched over [y_min, y_min + y_span] at ``n`` points.

    Returns:
        ``strand``: s_in's strain at the best end pose (the outside chord on a tangent to
        the cylinder, turned by ``theta_deg`` about its axis, the grasp points at
        ``x_out`` (left, right) [m] and |y| = ``y``); ``perimeter``: the whole ring's
        strain there with s_out the straight chord (the taut loop);
        ``perimeter_held``: the least whole-ring strain with s_out no shorter than its
        rest length (a firm grasp: s_out slack, :func:`chompjax.physics.validate`'s
        perimeter).
    """
    for name, v in (("R", R), ("d_ring", d_ring), ("thickness", thickness), ("y_min", y_min)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number [m], got {v!r}")
    if not (math.isfinite(g_w) and 0 <= g_w < 0.5 * math.pi * d_ring):
        raise ValueError(f"g_w must be in [0, pi d_ring / 2) m, got {g_w!r}")
    r = R + 0.5 * thickness
    L = math.pi * (d_ring + thickness)
    rest_strand = 0.5 * (L - 2 * g_w)
    # the outside chord on a line tangent to the cylinder (the least advance that ends
    # the assembly), turned by theta about the axis; the grasp points at |y| on it
    y = np.linspace(y_min, y_min + y_span, n)[:, None]
    th = np.radians(np.linspace(-60.0, 60.0, 241))[None, :]
    x1 = (R - y * np.sin(th)) / np.cos(th)                  # the left's outside point
    x2 = (R + y * np.sin(th)) / np.cos(th)                  # the right's
    l_in = belt_length(np.stack([x1 - g_w, y + 0 * th], -1),
                       np.stack([x2 - g_w, -y + 0 * th], -1), r)
    chord = np.hypot(x1 - x2, 2 * y)
    per = l_in + 2 * g_w + chord
    held = l_in + 2 * g_w + np.maximum(chord, rest_strand)
    i, j = np.unravel_index(int(np.nanargmin(l_in)), l_in.shape)
    return {"strand": float(l_in[i, j] / rest_strand - 1),
            "perimeter": float(per[i, j] / L - 1),
            "perimeter_held": float(np.nanmin(held) / L - 1), "y": float(y[i, 0]),
            "theta_deg": float(np.degrees(th[0, j])),
            "x_out": (float(x1[i, j]), float(x2[i, j]))}


def hull_perimeter_pair(x, y, r: float) -> np.ndarray:
    """Perimeter [m] of the convex hull of the circle of radius ``r`` about the origin and
    the two points (x, +y), (x, -y) [m] outside it (broadcasts): the taut loop of a
    sliding ring through two eyelets. Each point adds two tangents in place of the arc
    between their contact points; where the points' segment clears the circle (x >= r)
    it replaces the front arc between them."""
    x, y = np.asarray(x, float), np.abs(np.asarray(y, float))
    rho = np.hypot(x, y)
    with np.errstate(invalid="ignore"):
        beta = np.arccos(np.minimum(r / rho, 1.0))
        tan = np.sqrt(np.maximum(rho * rho - r * r, 0.0))
        phi = np.arctan2(y, x)
        joined = 2 * tan + 2 * y + r * np.maximum(2 * np.pi - 2 * (phi + beta), 0.0)
        apart = 2 * np.pi * r + 2 * (2 * tan - 2 * r * beta)
    return np.where(x >= r, joined, apart)


def eyelet_ending_floor(R: float, d_ring: float, thickness: float, g_w: float,
                        bar_clear: float, eyelet_at: float, y_min: float,
                        n: int = 401, chord: str = "g_out") -> dict:
    """The least perimeter strain [-] of a ring through a sliding grasp's eyelets at the
    ending of sec. 4.2, the end poses mirror images in y.

    Each gripper's cross-bar (the grasp segment g_in -> g_out, ``g_w`` [m] along x, at
    |y| >= ``y_min`` [m]: the two bars side by side) stays ``bar_clear`` [m] (holder
    radius + clearance) off the cylinder wall, both grasp points below the top face and
    ahead of the axis, and the outside chord gL_out-gR_out clear of the cylinder (sec.
    4.2, :meth:`chompjax.task.Planner.inserted`: in front of it, g_out's x >= R; with
    ``chord = "eyelets"``, ``task.ending = "eyelets"``, the eyelets' x >= R). The
    ring runs through the eyelets, ``eyelet_at`` of the way out along the bars, so it is
    the taut loop through them round the circle of its centre line (R + t/2,
    :func:`hull_perimeter_pair`), over its rest length pi
    (d_ring + t). Searched on an ``n`` x ``n`` grid of grasp points (x from 0 to R + g_w
    + bar_clear + 2 cm, |y| from ``y_min`` to R + bar_clear + 3 cm).

    Returns ``perimeter`` (the floor) and the best eyelet ``x``, ``y`` [m]."""
    for name, v in (("R", R), ("d_ring", d_ring), ("thickness", thickness), ("g_w", g_w),
                    ("bar_clear", bar_clear), ("y_min", y_min)):
        positive = name in ("R", "d_ring")
        if not (math.isfinite(v) and v >= 0) or (positive and v == 0):
            raise ValueError(f"{name} must be a {'positive' if positive else 'non-negative'} "
                             f"number [m], got {v!r}")
    if chord not in ("g_out", "eyelets"):
        raise ValueError(f"chord must be 'g_out' or 'eyelets', got {chord!r}")
    if not 0.0 <= eyelet_at <= 1.0:
        raise ValueError(f"eyelet_at must be in [0, 1] (of the way along the bar), "
                         f"got {eyelet_at!r}")
    xp, y = np.meshgrid(np.linspace(0.0, R + g_w + bar_clear + 0.02, n),
                        np.linspace(y_min, R + bar_clear + 0.03, n), indexing="ij")
    lo, hi = xp - 0.5 * g_w, xp + 0.5 * g_w
    # the bar's nearest point to the axis off the wall, g_out's chord in front
    xe = lo + eyelet_at * g_w
    ok = (np.hypot(np.clip(0.0, lo, hi), y) >= R + bar_clear) & (
        (hi if chord == "g_out" else xe) >= R)
    per = np.where(ok, hull_perimeter_pair(xe, y, R + 0.5 * thickness), np.inf)
    k = np.unravel_index(int(np.argmin(per)), per.shape)
    return {"perimeter": float(per[k] / (math.pi * (d_ring + thickness)) - 1),
            "x": float(xe[k]), "y": float(y[k])}
