"""The catch (sec. 4.2 and the catch phase, :mod:`chompjax.task`): where the ring's
strands lie relative to the cylinder, judged from the grasp points alone, and the rules a
key pose and a step's path keep while the ring is being caught.

Everything is in the cylinder frame (origin at the centre of the top face, z out of the
top, x the assembly direction). Units: metres. :class:`CatchRules` holds the
:class:`chompjax.task.Planner` methods that apply these to a plan's grasp points and
ring state.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from chompjax import ring_energy as re
from chompjax.ring_energy import eyelet_point
from chompjax.scenario import TaskParams

#: heights within this of ``task.z_min`` count as there [m]: the IK's position tolerance
#: (a trajectory ends within it of its key pose). Measured (Baxter with a holder, z_min =
#: -3 mm): a gripper that ended at -2.9 mm was sent 7 mm further down, and the ring no
#: longer counted as caught.
Z_TOL = 1e-3


def segment_hits_cylinder(a, b, radius: float, height: float, samples: int = 200) -> bool:
    """Whether segment a-b (cylinder frame) passes through the solid cylinder
    (r < radius, -height < z < 0)."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    p = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    r = np.hypot(p[:, 0], p[:, 1])
    return bool(np.any((r < radius) & (p[:, 2] < 0.0) & (p[:, 2] > -height)))


def ring_inserted(gL_out, gR_out, pL, pR, radius: float, height: float) -> bool:
    """Ending condition (sec. 4.2) from the grippers' positions (cylinder frame)."""
    if segment_hits_cylinder(gL_out, gR_out, radius, height):
        return False
    return bool(pL[2] < 0.0 and pR[2] < 0.0 and pL[0] > 0.0 and pR[0] > 0.0)


def chord_axis_distance(a, b) -> tuple[float, float]:
    """Distance in the xy plane from the cylinder axis to the segment a-b (cylinder
    frame), and the x of the segment's point closest to the axis."""
    a = np.asarray(a, float)[..., :2]
    b = np.asarray(b, float)[..., :2]
    e = b - a
    ee = np.sum(e * e, axis=-1)
    u = np.clip(np.where(ee > 1e-18, -np.sum(a * e, axis=-1) / np.where(ee > 1e-18, ee, 1.0),
                         0.0), 0.0, 1.0)
    c = a + u[..., None] * e
    return np.linalg.norm(c, axis=-1), c[..., 0]


def strand_behind(a_in, b_in, radius: float, margin: float):
    """Whether the inside chord a_in-b_in lies behind the cylinder: clear of its footprint
    disk by ``margin`` and on the x < 0 side (broadcasts over leading axes)."""
    d, x = chord_axis_distance(a_in, b_in)
    return (d >= radius + margin) & (x < 0.0)


def strand_over_top(a_out, b_out, radius: float, margin: float):
    """Whether the outside chord a_out-b_out crosses the cylinder's footprint disk by at
    least ``margin`` (the strand s_out then lies over the top face, broadcasts)."""
    d, _ = chord_axis_distance(a_out, b_out)
    return d <= radius - margin


def drape_holds(a_out, b_out, radius: float, mu: float) -> np.ndarray:
    """Whether s_out, draped over the top face from ``a_out`` to ``b_out`` (cylinder frame,
    (..., 3) [m]), is held there by Coulomb friction ``mu`` at the two rim points
    (:func:`chompjax.ring_energy.drape_held`; NumPy bool). Only the two rim points are
    weighed (the straight chord on the face presses nothing); the replay
    (bench_scenarios) is the check of the rule."""
    return np.asarray(re.drape_held(jnp.asarray(a_out, float), jnp.asarray(b_out, float),
                                    radius, mu))


#: how far inside the back edge a sliding grasp's eyelets' chord must cross the top face
#: while the ring is being caught, as a share of R, beyond the rule's ``margin``
#: (:func:`eyelets_keep_catch`): s_out is slack through the catch steps and only the part
#: of it over the face keeps it there. Measured (bench_scenarios --grasp sliding, seed 0,
#: n = 100, with the margin alone): draws 10 and 20 (the rubber band, the draw's start 5
#: and 10 mm behind the derived one) kept the chord 0.3-2.8 mm (0.01-0.11 R) inside the
#: edge; in the replay the slack band's s_out slid off the back in steps 1-3 (draw 20:
#: 46 of 48 vertices over the face at the start, none by step 4), both strands behind,
#: and the stretched ring flew off at the release (69 / 105 %); pr2-paper's plan keeps
#: the chord at least 6.6 mm (0.13 R) inside and is unchanged by the rule
EYELET_CATCH_INSIDE = 0.1


def eyelets_keep_catch(e_a, e_b, radius: float, margin: float) -> np.ndarray:
    """The sliding grasp's catch rule on the eyelets' chord ``e_a``-``e_b`` (cylinder
    frame, (..., 3) [m]): its point nearest the axis behind it (s_in's way round the back
    is the short one) and inside the footprint disk of ``radius`` by ``margin`` +
    :data:`EYELET_CATCH_INSIDE` ``radius`` [m] (s_out leaves the eyelets over the top
    face). Bool, broadcasts."""
    d, x = chord_axis_distance(e_a, e_b)
    return (x < 0.0) & (d <= (1.0 - EYELET_CATCH_INSIDE) * radius - margin)


def ring_caught(pL, pR, task: TaskParams) -> bool:
    """Catch state (see the module docstring): both grasp points at least
    ``task.catch_depth`` below the top face, within ``Z_TOL`` (always True with the catch
    phase off).

    The key-pose rules of the catch phase only let a gripper below the top face while
    s_in is behind the cylinder and s_out over its top, so this state, read off the
    current grasp points, means the strand s_in has been lowered behind the cylinder."""
    if task.catch_depth <= 0.0:
        return True
    return bool(pL[2] <= -task.catch_depth + Z_TOL and pR[2] <= -task.catch_depth + Z_TOL)


class CatchRules:
    """The catch rules and the ending condition of :class:`chompjax.task.Planner` (a
    mixin: it reads the planner's scenario ``sc``, cylinder ``cyl``, ring and robot)."""

    def catch_holds(self, arm: str, m_in, m_out, o_in, o_out, margin: float) -> np.ndarray:
        """The catch-phase rules (module docstring) for the moving gripper's grasp points
        ``m_in``, ``m_out`` (K, 3) with the other's ``o_in``, ``o_out`` (3,): the inside
        chord behind the cylinder, clear of its footprint by ``margin`` [m], and, wherever
        an outside grasp point is below the top face, s_out over it: its chord crosses
        the footprint by ``margin`` and the shortest path the ring model finds for it
        (eq. 14 and its candidates) is the drape over the top (or the straight strand
        above its rim), not a wrap round the side, unless s_out is slack over the top. A
        taut s_out whose drape is longer than its wrap round the back slides off the back
        edge: measured in the baxter-nitrile replay with a holder, where the chord crossed
        5.5 mm inside the edge of the 25 mm cylinder. The rule is conservative (the drape
        is a local minimum of the strand's length): pr2-horizontal, planned without it,
        inserted in physics; ``task.catch_drape = false`` turns it off."""
        o_in, o_out = np.broadcast_to(o_in, m_in.shape), np.broadcast_to(o_out, m_out.shape)
        if self.sc.grasp == "sliding":
            return self.eyelet_catch_holds(arm, m_in, m_out, o_in, o_out, margin)
        R = float(self.cyl.radius)
        behind = strand_behind(m_in, o_in, R, margin)
        below = np.minimum(m_out[:, 2], o_out[:, 2]) < 0.0
        over = strand_over_top(m_out, o_out, R, margin)
        g = (m_in, m_out, o_in, o_out) if arm == "left" else (o_in, o_out, m_in, m_out)
        mode = np.asarray(re.ring_shape(*(jnp.asarray(x) for x in g), self.ring, R,
                                        self.cyl.height).out_mode)
        # over the top: draped on it (mode 1), straight above its rim (mode 0), or slack
        # over it (its drape shorter than its rest length L0/2: no tension pulls it off)
        drape = np.asarray(re.spring_length_draped(jnp.asarray(m_out), jnp.asarray(o_out), R,
                                                   self.ring.g_w))
        slack = drape <= 0.5 * float(re.rest_length(self.ring))
        task = self.sc.task
        held = drape_holds(m_out, o_out, R, task.catch_mu) if task.catch_mu > 0 else False
        draped = (mode <= 1) | slack | held | (not task.catch_drape)
        return behind & (~below | (over & draped))

    def eyelet_catch_holds(self, arm: str, m_in, m_out, o_in, o_out,
                           margin: float) -> np.ndarray:
        """:meth:`catch_holds` for a sliding grasp (``[holder] grasp = "sliding"``): both
        strands leave each gripper through its eyelet (:func:`eyelet_point`), so the rules
        are on the eyelets' chord: behind the axis (s_in's way round the back is the
        short one) and across the footprint disk by ``margin`` [m] (s_out over the top
        face), with s_out's shortest path in the sliding model the drape, or the whole
        ring slack (the material runs through the eyelets), wherever an eyelet is below
        the top. The firm grasp's rules test its two chords instead, and refuse a start
        whose inside chord is inside the footprint: pr2-paper's eyelets start 10 mm inside
        the back edge (the catch then holds in the replay at half the step and twice the
        vertices, docs/validation.md); 5 mm further in the firm rules refuse what these
        keep (tests/test_task.py)."""
        R, task = float(self.cyl.radius), self.sc.task
        at = float(self.ring.eyelet_at)
        e_m, e_o = eyelet_point(m_in, m_out, at), eyelet_point(o_in, o_out, at)
        keep = eyelets_keep_catch(e_m, e_o, R, margin)
        below = np.minimum(e_m[:, 2], e_o[:, 2]) < 0.0
        if not task.catch_drape:
            return keep
        g = (m_in, m_out, o_in, o_out) if arm == "left" else (o_in, o_out, m_in, m_out)
        shape = re.ring_shape(*(jnp.asarray(a) for a in g), self.ring, R, self.cyl.height,
                              model="sliding")
        mode, slack = np.asarray(shape.out_mode), np.asarray(shape.x_d) <= 0.0
        held = drape_holds(e_m, e_o, R, task.catch_mu) if task.catch_mu > 0 else False
        return keep & (~below | (mode <= 1) | slack | held)

    def catch_ok(self, pts, other: str, q_other) -> np.ndarray:
        """:meth:`catch_holds` for candidate key poses ``pts`` (K, 3) of the moving gripper
        (the strand along +x), with the ring thickness as margin."""
        o_in, o_out = self.grasp_points_cyl(other, q_other)
        half = np.array([0.5 * float(self.ring.g_w), 0.0, 0.0])   # strand along +x
        arm = "right" if other == "left" else "left"
        return self.catch_holds(arm, pts - half, pts + half, o_in, o_out,
                                float(self.ring.thickness))

    def catch_path_ok(self, arm: str, traj, q_other, state: re.RingState) -> bool:
        """:meth:`catch_holds` at every sample of a step's trajectory (margin 0) until the
        ring is caught (``state.in_caught``).

        Measured (``chompjax validate`` of baxter-nitrile): CHOMP's paths of the right arm
        in steps 2 and 4 swung gr_out behind the back edge (x = -28 mm, R = 25 mm); s_out
        slid off the top face behind the cylinder, both strands ended behind it (winding
        0) and the stretched ring shot off at the release."""
        if state.in_caught or self.sc.task.catch_depth <= 0.0:
            return True
        other = "right" if arm == "left" else "left"
        m_in, m_out = self.grasp_points_cyl(arm, traj)
        o_in, o_out = self.grasp_points_cyl(other, q_other)
        return bool(np.all(self.catch_holds(arm, m_in, m_out, o_in, o_out, 0.0)))

    def caught(self, q: dict) -> bool:
        """Whether the ring is caught behind the cylinder (:func:`ring_caught`)."""
        return ring_caught(self.grasp_cyl("left", q["left"]),
                           self.grasp_cyl("right", q["right"]), self.sc.task)

    def advance_ring_state(self, state: re.RingState, q: dict) -> re.RingState:
        """The ring state after a step ending at ``q`` (:func:`re.advance_ring_state`):
        caught once :meth:`caught` holds with both grasp points below the top face (with
        the catch phase off, ``catch_depth = 0``: below the top and ahead of the axis, the
        paper's sec. 4.2 guess); s_out in front once it is no longer draped."""
        pL, pR = self.grasp_cyl("left", q["left"]), self.grasp_cyl("right", q["right"])
        gl_in, gl_out = self.grasp_points_cyl("left", q["left"])
        gr_in, gr_out = self.grasp_points_cyl("right", q["right"])
        below = pL[2] < 0.0 and pR[2] < 0.0
        if self.sc.task.catch_depth > 0.0:
            catch = below and self.caught(q)
        else:
            catch = below and pL[0] > 0.0 and pR[0] > 0.0
        shape = re.ring_shape(gl_in, gl_out, gr_in, gr_out, self.ring, self.cyl.radius,
                              self.cyl.height, state=state,
                              # the contact flags of "held" are the paper's (same program)
                              model="sliding" if self.sc.task.ring_model == "sliding"
                              else "paper")
        new = re.advance_ring_state(state, shape, gl_out, gr_out, catch)
        return re.RingState(in_caught=jnp.asarray(bool(new.in_caught)),
                            out_front=jnp.asarray(bool(new.out_front)))

    def inserted(self, q: dict) -> bool:
        """The ending condition (sec. 4.2, :func:`ring_inserted`), with the catch.

        Not "the ring state encloses the cylinder" (s_out's front wrap shorter than its
        drape over the top): measured (pr2-paper, held model), a plan ended that way at
        grippers beside the cylinder (x = +9 mm) was not inserted in physics: a taut
        strand over the top edge is at a local minimum of its length and stays there
        until its chord clears the top face, which is sec. 4.2's test.

        ``task.ending = "paper"``: the chord is g_out's, as printed, with a sliding grasp
        too. With the eyelet 3/4 out (examples/pr2-paper-eyelet-out.toml) its ring leaves
        each holder 5 mm behind g_out; measured with the test on the eyelets' chord
        instead: that plan took a tenth step at the same 13.3 % in physics
        (its ninth clears g_out's chord and misses the eyelets' by 1.1 mm, and the ring
        was inserted there), and two candidates of that step ran CHOMP to max_iters in
        collision: the warm plan 7.17 s against pr2-paper-firm's 2.58 s
        (bench_plan.py); bench_scenarios --grasp sliding: 29 of 29 inserted in physics
        against 28, the median peak 5.7x against 5.5x the taut-loop minimum.

        ``task.ending = "eyelets"`` (pr2-paper): the same test on the eyelets' chord, for a
        holder whose eyelet is far behind g_out (``[holder] eyelet_at`` 0): there g_out's
        chord clears the disk 20 mm before the eyelets' does, s_out still draped over the
        top face between them (bench_scenarios --grasp sliding, the eyelet at 0,
        Algorithm 1's key poses: 16 of 30 inserted in physics on g_out's chord, 28 of 29
        on the eyelets')."""
        gl_in, gl_out = self.grasp_points_cyl("left", q["left"])
        gr_in, gr_out = self.grasp_points_cyl("right", q["right"])
        if self.sc.task.ending == "eyelets":      # the chord s_out leaves the holders on
            at = float(self.ring.eyelet_at)
            gl_out, gr_out = eyelet_point(gl_in, gl_out, at), eyelet_point(gr_in, gr_out, at)
        return self.caught(q) and ring_inserted(
            gl_out, gr_out, self.grasp_cyl("left", q["left"]),
            self.grasp_cyl("right", q["right"]), self.cyl.radius, self.cyl.height)
