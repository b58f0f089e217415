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
from chompjax.catch import EYELET_CATCH_INSIDE, eyelet_point, eyelets_keep_catch, strand_behind

#: the two arms of a ring assembly (chompjax.task.ARMS)
ARMS = ("left", "right")
#: the start's IK tolerance margin behind the back edge [m] (as chompjax.task.Z_TOL)
IK_MARGIN = 1e-3
#: D of the candidates, as fractions of the preferred D (in this order)
D_FRACTIONS = (1.0, 0.95, 0.9, 0.85, 0.8, 0.75, 0.7, 1.05, 1.1, 1.15, 1.2, 1.3)
#: further behind the back edge (> 0) or ahead within the window [m], and higher above
#: the top face [m] (in this order)
BACK_STEPS = (0.0, 0.003, -0.003)
UP_STEPS = (0.0, 0.01)
#: a sliding grasp's base point: the eyelets (:data:`chompjax.ring_energy.EYELET_AT`)
#: this share of R inside the back edge (10 mm at R = 50 mm, pr2-paper's start: at 5 mm
#: the 96-vertex replay lost the catch, docs/validation.md), then steps behind (> 0) and
#: ahead [m]: an offset may leave the eyelets on the edge, which the eyelets' catch rule
#: refuses (bench_scenarios --grasp sliding, seed 0: draws 0, 12 and 26 found no start
#: with the firm grasp's steps)
EYELET_INSIDE = 0.2
SLIDING_STEPS = (0.0, 0.003, -0.003, -0.006, -0.01)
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
                     offset=(0.0, 0.0, 0.0), window_at: float = 0.0,
                     grasp: str = "firm") -> np.ndarray:
    """The left gripper's start grasp points (K, 3) [m], cylinder frame, in preference
    order (the right one's is its mirror image, y -> -y): the preferred D first
    (:func:`preferred_D`), then D by :data:`D_FRACTIONS`, each at the base point and
    :data:`BACK_STEPS` further behind, then :data:`UP_STEPS` higher. ``offset`` [m] moves
    every candidate (the right gripper's mirrored in y: dy > 0 moves both outward).

    ``window_at`` places the base point in the catch rules' window (0: its middle, 1: its
    front edge; :data:`RETRY_WINDOW_AT`). With ``grasp = "sliding"`` the base point puts
    the eyelets :data:`EYELET_INSIDE` R inside the back edge, and at least the eyelets'
    catch rule's margin (:data:`chompjax.catch.EYELET_CATCH_INSIDE` R + t) and
    :data:`IK_MARGIN` (``window_at`` moves it ahead by as much again at 1), with
    :data:`SLIDING_STEPS` behind and ahead.

    Raises ValueError for a radius, height or D_max that is not positive and finite, a
    ``window_at`` outside [0, 1], or a ``grasp`` other than "firm" and "sliding"."""
    for name, v in (("radius", radius), ("D_max", D_max)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"start_candidates: {name} must be > 0 [m], got {v!r}")
    if not np.isfinite(height):
        raise ValueError(f"start_candidates: height must be finite [m], got {height!r}")
    off = np.asarray(offset, float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise ValueError(f"start_candidates: offset must be 3 finite numbers [m], got {offset!r}")
    if grasp not in ("firm", "sliding"):
        raise ValueError(f"start_candidates: grasp must be 'firm' or 'sliding', got {grasp!r}")
    if not 0.0 <= window_at <= 1.0:
        raise ValueError(f"start_candidates: window_at must be in [0, 1] (the catch window's "
                         f"middle to its front edge), got {window_at!r}")
    t, g = float(ring.thickness), float(ring.g_w)
    lo, hi = -radius + t + IK_MARGIN - 0.5 * g, -radius - t - IK_MARGIN + 0.5 * g
    # the steps ahead kept within the window (ahead of it the inside chord breaks the
    # catch rule); an empty window's front edge and steps as they were
    x0, top = (hi, np.inf) if lo > hi else (-radius + window_at * (hi + radius), hi)
    backs = BACK_STEPS
    if grasp == "sliding":
        # inside by the eyelets' catch rule's margin too (a small cylinder, a thick ring)
        inside = max(EYELET_INSIDE * radius, EYELET_CATCH_INSIDE * radius + t + IK_MARGIN)
        x0 = -radius + (1.0 + window_at) * inside - (float(ring.eyelet_at) - 0.5) * g
        top, backs = np.inf, SLIDING_STEPS
    D0 = preferred_D(ring, D_max)
    pts = [(min(x0 - back, top), 0.5 * f * D0, height + up)
           for up in UP_STEPS for f in D_FRACTIONS for back in backs]
    return np.asarray(pts) + off


def mirrored(p) -> np.ndarray:
    """The right gripper's start point(s) for left point(s) ``p`` (..., 3): y -> -y."""
    return np.asarray(p, float) * np.array([1.0, -1.0, 1.0])


class StartPoses:
    """The start of :class:`chompjax.task.Planner`: the scenario's stated grasp points or
    the derived ones (``[start] auto``, :func:`start_candidates`) and their IK off the
    joint limits (a mixin: it reads the planner's scenario ``sc``, cylinder, ring and
    robot, and calls its IK and clearance methods)."""

    def limit_margin(self, arm: str, q) -> np.ndarray:
        """The least distance [rad] of configurations ``q`` (..., 7) from the arm's joint
        limits (continuous joints not counted; inf where all are)."""
        lo, hi = self.robot.joint_limits(arm)
        fin = np.isfinite(lo) & np.isfinite(hi)
        q = np.asarray(q, float)
        return np.min(np.where(fin, np.minimum(q - lo, hi - q), np.inf), axis=-1)

    def start_ik(self, arm: str, pts) -> tuple[np.ndarray, np.ndarray]:
        """IK of start candidates ``pts`` (K, 3) from the arm's home (:meth:`solve_ik`):
        a solution with a joint within ``start_pose.LIMIT_MARGIN`` [rad] of its limit is
        replaced by one with more margin from up to ``start_pose.LIMIT_TRIES`` more
        batches (other random starts), until it has the margin; a candidate the first
        batch does not reach stays unreached. Returns (q (K, 7), ok (K,))."""
        q, ok = self.solve_ik(arm, pts, self.robot.home(arm))
        m = self.limit_margin(arm, q)
        for key in range(1, LIMIT_TRIES + 1):
            low = ok & (m < LIMIT_MARGIN)       # a candidate out of reach stays so
            if not low.any():
                break
            qk, okk = self.solve_ik(arm, pts, self.robot.home(arm), key=key)
            mk = self.limit_margin(arm, qk)
            better = low & okk & (mk > m)
            q[better], m[better] = qk[better], mk[better]
        return q, ok

    def start_points(self) -> dict:
        """The start grasp points, arm -> (3,) [m], cylinder frame: the scenario's
        ``[start]``, or, with ``auto``, the first of :func:`chompjax.start_pose.start_candidates`
        that both arms reach clear of the planning obstacle and of each other by
        ``task.clearance`` (computed once)."""
        if self.sc.start_left is not None:
            return {"left": np.asarray(self.sc.start_left, float),
                    "right": np.asarray(self.sc.start_right, float)}
        if self._derived is None:
            self._derived = self._derived_start()
        return {k: v.copy() for k, v in self._derived[0].items()}

    def _start_keeps_catch(self, left, right) -> np.ndarray:
        """The key poses' catch rule at start candidates (K, 3) [m] (the grasp segments
        along +x): the inside chord behind the cylinder (firm grasp), or the eyelets'
        chord behind the axis over the top face (sliding grasp,
        :func:`chompjax.catch.eyelets_keep_catch`), by the ring's thickness. An offset
        that brings the chord onto the back edge drops those candidates."""
        half = np.array([0.5 * float(self.ring.g_w), 0.0, 0.0])
        R, t = float(self.cyl.radius), float(self.ring.thickness)
        if self.sc.grasp == "sliding":
            at = float(self.ring.eyelet_at)
            return eyelets_keep_catch(eyelet_point(left - half, left + half, at),
                                      eyelet_point(right - half, right + half, at), R, t)
        return strand_behind(left - half, right - half, R, t)

    def _derived_start(self) -> tuple:
        """:meth:`start_points` for a scenario with ``[start] auto = true``, and the IK
        solutions there (arm -> (7,) [rad])."""
        task = self.sc.task
        pts = {"left": start_candidates(float(self.cyl.radius), self.ring,
                                           task.D_max * self.d_ring,
                                           offset=self.sc.start_offset,
                                           window_at=self._window_at, grasp=self.sc.grasp)}
        pts["right"] = mirrored(pts["left"])
        ok = self._start_keeps_catch(pts["left"], pts["right"])
        qs = {}
        for arm in ARMS:
            qs[arm], ik = self.start_ik(arm, pts[arm])
            ok &= ik & (self.arm_clearance(arm, qs[arm]) >= task.clearance)
        for k in np.flatnonzero(ok):
            if self.arm_arm_clearance("left", qs["left"][k], qs["right"][k]) >= task.clearance:
                return ({arm: pts[arm][k] for arm in ARMS},
                        {arm: qs[arm][k] for arm in ARMS})
        raise ValueError(
            f"no start found for [start] auto = true: of {len(ok)} candidates "
            f"(chompjax.start_pose.start_candidates, first left = "
            f"{np.round(pts['left'][0], 4).tolist()} m, cylinder frame), {int(ok.sum())} keep "
            f"the catch rule (the inside chord, or a sliding grasp's eyelets, behind the "
            f"cylinder) and are reachable by both arms clear of it, and none keeps the arms "
            f"{task.clearance * 1e3:.0f} mm apart; give [start] left and right")

    def start_configuration(self) -> dict:
        """The start configuration, arm -> (7,) [rad]: the IK of :meth:`start_points` from
        the robot's home (a derived start's from its search), checked against the
        cylinder and the other arm."""
        q = {}
        start = self.start_points()
        for arm, p in start.items():
            if self._derived is not None:
                qa, ok = self._derived[1][arm][None], np.ones(1, bool)
            else:
                qa, ok = self.solve_ik(arm, np.asarray(p), self.robot.home(arm))
            if not ok[0]:
                raise ValueError(
                    f"start.{arm} = {np.round(p, 4).tolist()} (cylinder frame) is out of "
                    f"reach of the {arm} arm with the gripper pointing down the cylinder axis "
                    f"tilted by {self.sc.task.grasp_tilt_deg} deg (task.grasp_tilt_deg): the "
                    f"cylinder at {list(self.cyl.top_centre)} may be out of reach")
            if self.arm_clearance(arm, qa[0]) < 0:
                raise ValueError(f"start.{arm} = {np.round(p, 4).tolist()} puts the {arm} "
                                 "arm in collision with the cylinder")
            q[arm] = qa[0]
        d = self.arm_arm_distances("left", q["left"], q["right"])
        if d.min() < 0.0:
            i, j = np.unravel_index(np.argmin(d), d.shape)
            bl, br = self.robot.sphere_bodies["left"][i], self.robot.sphere_bodies["right"][j]
            raise ValueError(
                f"start.left = {np.round(start['left'], 4).tolist()} and start.right = "
                f"{np.round(start['right'], 4).tolist()} (cylinder frame) put the arms in "
                f"contact: {bl} (left) and {br} (right) overlap by {-d.min() * 1e3:.1f} mm "
                "(collision spheres); move the start grasp points apart")
        return q
