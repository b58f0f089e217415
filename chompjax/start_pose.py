"""The start grasp points derived from the cylinder, the ring and the task (a scenario
whose ``[start]`` gives no points, or says ``auto = true``).

The shipped scenarios state their start in metres, tuned to their cylinder and ring
(``chompjax/scenarios/*.toml``). Taken to another cylinder, those metres break the catch
phase (docs/validation.md, "Why the scenario draws fail"): a start that holds a 40 mm ring
70 mm apart stretches it before the first step, and one whose inside chord lies 0.2 mm
behind the back edge has no key pose that keeps the catch. The derived start puts, in the
cylinder frame (z out of the top face, x the assembly direction):

* both grasp points ``height`` above the top face, the strand along +x;
* the grasp points in the catch rules' window: the inside chord (the grasp pieces'
  back ends, ``x - g_w / 2``) behind the back edge by the ring thickness t (the catch
  rule's margin) plus the IK's tolerance, and the outside chord (``x + g_w / 2``)
  inside it by as much, so that it crosses the top face once the grippers go below it:
  ``x`` in ``[-R + t + tol - g_w / 2, -R - t - tol + g_w / 2]``, whose middle is ``x =
  -R`` (pr2-paper's hand-set start), or ``window_at`` of the way from there to the front
  edge, where s_out crosses more of the top face: the planner's second start where the
  first's plan is not inserted (:data:`RETRY_WINDOW_AT`). A window narrower than that
  (g_w < 2 (t + tol)) gives its front edge, the inside chord's rule first;
* the grippers ``D`` apart across the axis (``y = +-D / 2``) with the ring slack:
  ``2 (D + g_w) <= L0`` (eq. 10's straight loop, L0 = pi d_ring of eq. 1), at most
  ``task.D_max d_ring``.

Where that point is out of reach or the arms touch, the candidates of
:func:`start_candidates` go on in order: D a little smaller or larger, the grasp points
3 mm further behind or ahead, then higher."""

from __future__ import annotations

import numpy as np

from chompjax import ring_energy as re

#: the start's IK tolerance margin behind the back edge [m] (as chompjax.task.Z_TOL)
IK_MARGIN = 1e-3
#: D of the candidates, as fractions of the preferred D (in this order)
D_FRACTIONS = (1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 1.05, 1.1, 1.15, 1.2, 1.3)
#: further behind the back edge (> 0) or ahead within the window [m], and higher above
#: the top face [m] (in this order)
BACK_STEPS = (0.0, 0.003, -0.003)
UP_STEPS = (0.0, 0.01)
#: the second derived start's place in the catch rules' window, from its middle (0, ``x =
#: -R``, the first start) to its front edge (1: the inside chord behind the back edge by
#: the margin alone), tried by :meth:`chompjax.task.Planner.plan` where the plan from the
#: first is not inserted. Ahead of the middle s_out crosses more of the top face at the
#: catch, and the catch key poses behind the other gripper (``task.catch_back``) leave the
#: catch phase room to step back. Measured (bench_scenarios, seed 0, n = 100, the replay
#: ending; each draw alone): from the middle draws 3 and 22 stop at their third catch
#: step, every key pose losing s_out in the probe with twice the vertices (draw 3: share
#: 0.00 against 0.74 at the replay's numerics; the 128- and 192-vertex rings lose it
#: too); at 0.5 (3 mm ahead for their 20 mm grasp pieces) draw 3 inserted in 8 steps
#: (30.2 % peak strain in physics) and draw 22 in 10 (25.8 %); at 1 draw 22 in 9 (25.1 %),
#: draw 3 caught but stopped at step 10 with no key pose in reach. Not the first start:
#: of 19 draws planned from 0.5 alone (ad hoc), 12 were inserted from both starts, 8 of
#: them peaking higher from 0.5 (draw 8 26.3 -> 37.8 %, draw 7 33.5 -> 42.6 %), 4 lower;
#: draw 12 stopped in collision at step 6 (docs/validation.md).
RETRY_WINDOW_AT = 0.5
#: a derived start's IK solution with a joint nearer its limit than this [rad] is replaced
#: by one with more margin from up to :data:`LIMIT_TRIES` more multi-start IK batches
#: (other random starts), until it has the margin (:meth:`chompjax.task.Planner
#: .start_ik`). An arm whose wrist starts at its limits reaches ahead only by turning the
#: wrist over, and CHOMP's straight joint line through that swings the gripper far off:
#: draw 25 of bench_scenarios (seed 0, n = 100; Baxter, the cylinder tilted 25 deg) had
#: the right arm's w1 0.02 rad from its limit at the start and w0 at its own from step 6,
#: every key pose ahead of it in the other wrist branch, x_d 770-949 mm along those
#: paths, and stopped at step 10; with this start it is inserted (from the second start,
#: 22.7 % peak strain in physics), 27 of the 30 draws against 26 (docs/validation.md).
LIMIT_MARGIN = 0.2
LIMIT_TRIES = 4


def preferred_D(ring: re.Ring, D_max: float) -> float:
    """The start's preferred gripper separation [m]: the largest with the ring slack,
    ``2 (D + g_w) = L0`` (eqs. 1, 10), at most ``D_max`` [m]."""
    L0 = float(re.rest_length(ring))
    return float(min(0.5 * L0 - float(ring.g_w), D_max))


def start_candidates(radius: float, ring: re.Ring, D_max: float, height: float = 0.01,
                     offset=(0.0, 0.0, 0.0), window_at: float = 0.0) -> np.ndarray:
    """The left gripper's start grasp points (K, 3) [m], cylinder frame, in preference
    order (the right one's is its mirror image, y -> -y): the preferred D first
    (:func:`preferred_D`), then D by :data:`D_FRACTIONS`, each at the base point and
    :data:`BACK_STEPS` further behind, then :data:`UP_STEPS` higher. ``offset`` [m] moves
    every candidate (the right gripper's mirrored in y: dy > 0 moves both outward).

    ``window_at`` places the base point in the catch rules' window (0: its middle, 1: its
    front edge; :data:`RETRY_WINDOW_AT`).

    Raises ValueError for a radius, height or D_max that is not positive and finite, or a
    ``window_at`` outside [0, 1]."""
    for name, v in (("radius", radius), ("D_max", D_max)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"start_candidates: {name} must be > 0 [m], got {v!r}")
    if not np.isfinite(height):
        raise ValueError(f"start_candidates: height must be finite [m], got {height!r}")
    off = np.asarray(offset, float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise ValueError(f"start_candidates: offset must be 3 finite numbers [m], got {offset!r}")
    if not 0.0 <= window_at <= 1.0:
        raise ValueError(f"start_candidates: window_at must be in [0, 1] (the catch window's "
                         f"middle to its front edge), got {window_at!r}")
    t, g = float(ring.thickness), float(ring.g_w)
    lo, hi = -radius + t + IK_MARGIN - 0.5 * g, -radius - t - IK_MARGIN + 0.5 * g
    # the steps ahead kept within the window (ahead of it the inside chord breaks the
    # catch rule); an empty window's front edge and steps as they were
    x0, top = (hi, np.inf) if lo > hi else (-radius + window_at * (hi + radius), hi)
    D0 = preferred_D(ring, D_max)
    pts = [(min(x0 - back, top), 0.5 * f * D0, height + up)
           for up in UP_STEPS for f in D_FRACTIONS for back in BACK_STEPS]
    return np.asarray(pts) + off


def mirrored(p) -> np.ndarray:
    """The right gripper's start point(s) for left point(s) ``p`` (..., 3): y -> -y."""
    return np.asarray(p, float) * np.array([1.0, -1.0, 1.0])
