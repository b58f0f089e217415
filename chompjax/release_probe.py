"""The ending condition by replay (``task.ending = "replay"``): physics in the planning loop.

Sec. 4.2 ends the assembly from the grippers' positions alone ("with a certain degree of
confidence"): the outside chord clear of the cylinder, both grippers below its top face
and ahead of its axis. The physics replay (:mod:`chompjax.physics`) shows both ways in
which that guess misses (benchmarks/bench_scenarios.py, docs/validation.md): rings the
test calls inserted fly off at the release, and plans that stop with no key pose left had
the ring caught already. A :class:`ReleaseProbe` replays the plan while it is made: the
elastic ring of :func:`chompjax.physics.build_model` is driven along each planned step
(the replay's own drive, at the plan's pace), and after a step a copy of the simulation
lets go of the ring and settles (the replay's release and settling); the ring is inserted
when the copy's ring is (:func:`chompjax.physics.insertion_criteria`: once round the axis,
between the top face and the bottom, not flown off). The driven simulation goes on from
where it was, so a plan's probes together cost one replay and a release per step. The
planner drives three (:func:`release_probes`: the replay's numerics, half its time step,
twice its vertices) and ends only where all three releases hold, the standard a simulated
verdict must meet: the first step whose release held at the replay's numerics alone was,
on two of five scenario draws, a verdict that flipped with the numerics
(docs/validation.md).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np

from chompjax import physics


@dataclasses.dataclass
class ReleaseProbe:
    """A replay of a plan in the making: the ring model driven so far and its clock.

    Attributes:
      rm: the ring, cylinder and grippers (:class:`chompjax.physics.RingModel`).
      h: cylinder height [m]; tube: (R, h, t/2) for the start shape [m].
      gravity: (3,) in the cylinder frame [m/s^2].
      t_start: plan time at simulation time 0 [s]; t_plan: plan time the simulation has
        reached [s] (both None: not started).
      flew: the ring left the scene while held.
    """

    rm: physics.RingModel
    h: float
    tube: tuple
    gravity: np.ndarray
    t_start: float | None = None
    t_plan: float | None = None
    flew: bool = False


def release_probe(sc, *, n_elements: int | None = None,
                  timestep: float | None = None) -> ReleaseProbe:
    """A :class:`ReleaseProbe` for scenario ``sc``: its ring on its cylinder, gravity in
    the cylinder frame, the replay's friction, ``n_elements`` flex elements and time step
    ``timestep`` [s] (defaults: the replay's, :func:`chompjax.physics.element_count`,
    :func:`chompjax.physics.default_timestep`)."""
    R, h = float(sc.cylinder.radius), float(sc.cylinder.height)
    gravity = np.asarray(sc.cylinder.frame(), float).T @ np.array([0.0, 0.0, -9.81])
    rm = physics.build_model(sc.ring, R, h, gravity, n_elements=n_elements, dt=timestep)
    return ReleaseProbe(rm, h, (R, h, 0.5 * float(sc.ring.thickness)), gravity)


def release_probes(sc) -> tuple:
    """Three probes of scenario ``sc``, as a simulated verdict must hold (the replay's
    refinement check, :func:`chompjax.physics.refinement_check`): the replay's numerics,
    half its time step, twice its ring's vertices at half its time step
    (:func:`chompjax.physics.refined_numerics`)."""
    base = release_probe(sc)
    (_, half), (_, fine) = physics.refined_numerics(base.rm.dt, base.rm.n_vert)
    return (base, release_probe(sc, **half), release_probe(sc, **fine))


def drive(probe: ReleaseProbe, t: np.ndarray, pts: dict) -> None:
    """Drive the held ring along plan samples at times ``t`` (T,) [s] with the grasp
    points ``pts`` (``gl_in``, ``gl_out``, ``gr_in``, ``gr_out``: (T, 3) cylinder frame
    [m]); the first call starts the ring in the replay's start shape at ``t[0]``, later
    calls go on from the last sample driven (``t`` includes it or starts after it)."""
    seq = [np.asarray(pts[k], float) for k in ("gl_in", "gl_out", "gr_in", "gr_out")]
    t = np.asarray(t, float)
    if probe.t_plan is None:
        physics._start(probe.rm, seq, probe.gravity, probe.tube)
        probe.t_start = probe.t_plan = float(t[0])
    keep = t >= probe.t_plan - 1e-12
    if keep.sum() < 2 or probe.flew:
        return
    t, seq = t[keep], [p[keep] for p in seq]
    # the replay's drive, on the simulation clock (zero at the plan's first sample)
    probe.flew = physics._drive(probe.rm, t - probe.t_start, seq, 1.0,
                                physics._Recorder(probe.rm))
    probe.t_plan = float(t[-1])


#: the least share of s_out's free vertices over the top face that keeps a catch step
#: (:func:`s_out_over_top`); see :meth:`chompjax.task.Planner.plan` with the replay ending
CATCH_OVER_TOP = 0.25


def fork(probe: ReleaseProbe) -> ReleaseProbe:
    """A copy of ``probe`` whose simulation goes on apart from it (the model shared, the
    data copied): a step can be tried on it and kept or dropped."""
    return dataclasses.replace(probe, rm=dataclasses.replace(probe.rm,
                                                             data=copy.copy(probe.rm.data)))


def s_out_over_top(probe: ReleaseProbe) -> float:
    """The share of s_out's free vertices (from the left gripper's last held vertex to the
    right gripper's first) within the cylinder's footprint, so over its top face [0, 1]:
    the strand the catch keeps on the top while s_in is lowered behind (sec. 4.1). A
    vertex within the footprint cannot be below the top face (the cylinder is solid), so
    the test is the radius alone, ``sqrt(x^2 + y^2) < R`` in the cylinder frame."""
    rm = probe.rm
    a, b = int(rm.hold_left[-1]) + 1, int(rm.hold_right[0])
    p = rm.data.flexvert_xpos[a:b]
    return float(np.mean(np.hypot(p[:, 0], p[:, 1]) < probe.tube[0]))


def release_verdict(probe: ReleaseProbe, settle_s: float = 1.0,
                    release_s: float = physics.RELEASE_S) -> dict:
    """Let go of the ring in a copy of the driven simulation, settle it ``settle_s`` [s]
    and judge it (:func:`chompjax.physics.insertion_criteria`); the probe itself stays
    held. Returns the criteria (``inserted``, ``winding_number``, ...)."""
    if probe.t_plan is None:
        raise ValueError("release_verdict: the probe has not been driven (call drive first)")
    rm = fork(probe).rm
    rec = physics._Recorder(rm)
    flew = probe.flew or physics._release(rm, release_s, rec) or physics._settle(
        rm, settle_s, rec)
    pos = rm.data.flexvert_xpos.copy()
    speeds = rec.rec["speed"]
    sim = {"final": pos, "flew": bool(flew), "perimeter": [physics._perimeter(pos)],
           "final_speed": physics.max_vertex_speed(rm),
           "release_max_speed": float(max(speeds)) if speeds else None,
           "max_penetration": float(max(rec.rec["penetration"], default=0.0))}
    return physics.insertion_criteria(sim, probe.h, rm.rest_perimeter)
