"""Assembly task planning (sec. 4): key poses (Algorithm 1), the ending condition
(sec. 4.2) and the dual-arm assembly loop that calls the step planner (sec. 5).

:class:`Planner` is built from one module per idea: the start
(:class:`chompjax.start_pose.StartPoses`), Algorithm 1's grid and key-pose search
(:mod:`chompjax.key_poses`), where the strands lie and the catch rules and ending
condition (:mod:`chompjax.catch`); this module has the steps and the assembly loop, and
re-exports the moved names. The choices below hold across them.

Everything geometric is done in the CYLINDER FRAME (origin at the centre of the top
face, z out of the top along the axis, x the assembly direction; see
:class:`chompjax.scenario.CylinderSpec`), so any cylinder pose works by its transform.

Choices where the paper is ambiguous (all in cylinder coordinates):

* ``P_i`` in Algorithm 1 is the OTHER (fixed) gripper's grasp point; ``x_{i-1}``,
  ``y_{i-1}`` are the moving gripper's own current coordinates.
* ``z_{i+1} = z_i - dz`` uses the other gripper's height ``z_i``; the descent stops at
  ``z_min`` (within ``Z_TOL``, the IK's tolerance).
* Line 11, ``x_{i+1} | D = ||P_{i+1} - P_i||``: the root ahead of the other gripper,
  ``x_{i+1} = x_i + sqrt(max(D^2 - (y_{i+1} - y_i)^2 - (z_{i+1} - z_i)^2, 0))``.
* Collision at a key pose: the moving arm's spheres (at the IK solution) closer than
  ``task.clearance`` to the cylinder or to the other arm's spheres (at its current
  configuration). Reachable: IK succeeds to
  1 mm / 1 degree with the gripper orientation held.
* The initial D of a step (sec. 4.1: "small at the beginning, d_ring while the ring is
  being deformed, small again at the end"): ``D_init d_ring`` while both grippers are
  above the top face or both are ahead of the axis (x > 0), ``d_ring`` otherwise.
* The search order is Algorithm 1's: alpha from 0 to pi/2 in steps of d_alpha, then D
  grows by dD d_ring up to D_max d_ring; all candidates of a step are checked in one
  batched IK call and the first feasible one in that order is taken.
* Catching the strand (not in the paper; measured necessary by the physics check,
  ``chompjax validate``): the ring model (eqs. 11-14) takes s_in as wrapped round the
  back of the cylinder once the grippers are beside it, but that only happens if s_in
  is lowered below the top BEHIND the cylinder while s_out lies over the top face;
  a strand dragged forward across the top face is pulled off the front. So until the
  ring is *caught* (both grasp points at least ``task.catch_depth`` below the top
  face), a key pose must keep the inside chord ``gL_in``-``gR_in`` behind the
  cylinder (clear of its footprint disk by the ring thickness, on the x < 0 side), may
  only go below the top face if the outside chord ``gL_out``-``gR_out`` crosses the
  footprint disk (s_out draped over the top face), and needs no advance dX (the
  catch phase descends by dz per step; line 12's dX applies once caught, and at most
  ``task.dX_max`` of advance, so that the grippers walk along the cylinder's sides).
  ``catch_depth = 0`` turns this off (Algorithm 1 as printed).
* Catch key poses may lie behind the other gripper (``task.catch_back``, not in the
  paper): where Algorithm 1's grid, all at or ahead of it, has fewer than
  ``task.retries`` candidates keeping the catch rules, the same grid mirrored behind it
  is searched too (:func:`_search_grids`).
* The catch rules hold along every sample of a step's trajectory, not only at its key
  pose, and a taut s_out below the top must have the drape over the top face as its
  shortest model path (:meth:`Planner.catch_holds`, ``task.catch_drape``); a trajectory
  that breaks them is discarded like one in collision.
* Key-pose choice (``task.key_pose``): Algorithm 1's first feasible candidate
  (``"paper"``), or, of its feasible candidates, the one with the least deformation
  under ``task.ring_model`` (``"least_stretch"``, the default); the fall-back stays last.
* The ring state (:class:`chompjax.ring_energy.RingState`) is carried from step to step
  and given to each step's energy term: caught (s_in round the back however far the
  grippers advance) once the catch above holds with both grasp points below the top,
  and s_out in front once it has slipped off the top face (:meth:`Planner.advance_ring_state`).
  Each step records the state it was planned with (``StepRecord.ring_state``).
* Ending condition (sec. 4.2): the line between the two outside grasp points
  ``gL_out``-``gR_out`` does not cross the cylinder, and both grasp points are below
  the top face and ahead of the axis (x > 0); with the catch phase on, the ring must
  also be caught.
* Obstacle for planning: the cylinder extended above its top face by
  ``task.guard_height``, so no gripper passes over the top (that would lift the ring
  off the cylinder); the re-checks of each step use the real cylinder.
* The held orientation (not in the paper, issue 11): the strand along +x, the approach
  axis down the cylinder axis tilted about the strand by ``task.grasp_tilt_deg`` towards
  the other gripper, the two grippers mirror images in the x-z plane
  (:func:`grasp_rotation_cyl`); tilted grippers let the grasp points come closer together.
* Each gripper keeps to its own side (left y > 0, right y < 0): a candidate across
  is treated as a collision.
* A step whose CHOMP trajectory is in collision is discarded and the next feasible
  key pose of the search is planned instead (at most ``task.retries`` key poses a step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import distance_grid as dg
from chompjax import release_probe as rp
from chompjax import ring_energy as re
from chompjax import start_pose as sp
from chompjax.catch import (  # noqa: F401  (the catch's geometry, re-exported)
    Z_TOL,
    CatchRules,
    chord_axis_distance,
    drape_holds,
    ring_caught,
    ring_inserted,
    segment_hits_cylinder,
    strand_behind,
    strand_over_top,
)
from chompjax.exported import exported_jit
from chompjax.functional import cast_floats
from chompjax.key_poses import (  # noqa: F401  (Algorithm 1's grid, re-exported)
    KeyPoseSearch,
    SearchCounts,
    initial_D,
    key_pose_candidates,
    key_pose_fallback,
)
from chompjax.kinematics import Robot, load_robot, sphere_centres
from chompjax.report import grasp_points
from chompjax.ring_step import StepProblem, solve_step
from chompjax.scenario import Scenario

ARMS = sp.ARMS                   # ("left", "right")
#: how :meth:`Planner.plan` begins what it says after a plan from the derived start that
#: is not inserted (before it plans again from the second start, or finds none)
RETRY_SAID = "not inserted from the derived start"


# --------------------------------------------------------------------------------------
# Geometry in the cylinder frame
# --------------------------------------------------------------------------------------
def grasp_rotation_cyl(robot: Robot, arm: str = "left", tilt: float = 0.0) -> np.ndarray:
    """Held gripper orientation of ``arm`` in the cylinder frame (a rotation, tool to
    cylinder frame): the held strand along +x (the assembly direction) and the approach
    axis pointing down the cylinder axis (-z), tilted about the strand (x) by ``tilt``
    [rad] towards the other gripper (not in the paper; issue 11): the left gripper's
    approach is (0, -sin tilt, -cos tilt), the right one's its mirror image in the x-z
    plane (0, +sin tilt, -cos tilt); tilt pi/2 reaches in horizontally from the sides."""
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    a = np.asarray(robot.approach_axis, float)
    s = np.asarray(robot.strand_axis, float)
    tool = np.column_stack([a, s, np.cross(a, s)])           # tool-frame vectors
    sgn = -1.0 if arm == "left" else 1.0
    a_cyl = np.array([0.0, sgn * np.sin(tilt), -np.cos(tilt)])
    s_cyl = np.array([1.0, 0.0, 0.0])
    cyl = np.column_stack([a_cyl, s_cyl, np.cross(a_cyl, s_cyl)])
    return cyl @ tool.T                            # R such that R a = a_cyl, R s = +x


#: the arm-arm grid's box: the other arm's spheres grown by the cost's reach (max(eps,
#: d_clear)) plus ARM_ARM_RADIUS, cut to the part of the moving arm's straight-line sweep
#: that comes that close plus ARM_ARM_REACH, grown by ARM_ARM_REACH [m]. Moving spheres
#: larger than ARM_ARM_RADIUS (the PR2's shoulder and upper arm) see the grid's
#: continuation outside the box; MuJoCo's check of every step (chompjax.verify) covers
#: them.
ARM_ARM_RADIUS = 0.05
ARM_ARM_REACH = 0.10


@exported_jit(name="near_boxes")
def _near_boxes(chain, chain_o, q_start, q_goal, q_other, near):
    """Where the arms can meet: the bounding box [m] of ``chain``'s sphere centres, at 9
    configurations on the straight line q_start -> q_goal, that come within ``near`` [m]
    of ``chain_o``'s spheres at q_other (the whole sweep's box if none does); the bounding
    box of ``chain_o``'s sphere surfaces; ``chain_o``'s sphere centres (F, 3)."""
    s = jnp.linspace(0.0, 1.0, 9)[:, None]
    c = sphere_centres(chain, q_start + s * (q_goal - q_start)).reshape(-1, 3)
    r = jnp.tile(chain.sphere_radii, 9)
    co, ro = sphere_centres(chain_o, q_other), chain_o.sphere_radii
    gap = jnp.min(jnp.linalg.norm(c[:, None] - co[None], axis=-1) - ro, axis=1) - r
    close = (gap < near)[:, None] | ~jnp.any(gap < near)
    lo = jnp.min(jnp.where(close, c, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(close, c, -jnp.inf), axis=0)
    return lo, hi, (co - ro[:, None]).min(0), (co + ro[:, None]).max(0), co


@exported_jit(name="arm_arm_clearance")
def _arm_arm_clearance(chain, chain_o, q, q_other):
    """Least sphere-sphere clearance (...,) [m] of ``chain`` at q (..., m) to ``chain_o``
    at q_other (m,)."""
    return sdf.sphere_set_clearance(sphere_centres(chain, q), chain.sphere_radii,
                                    sphere_centres(chain_o, q_other),
                                    chain_o.sphere_radii).min(axis=-1)


@exported_jit(name="arm_clearance")
def _arm_clearance(chain, scene, q):
    """Smallest sphere clearance (...,) [m] of an arm at q (..., m) to a scene."""
    return sdf.sphere_distance(scene, sphere_centres(chain, q), chain.sphere_radii).min(axis=-1)


# --------------------------------------------------------------------------------------
# The planner's records
# --------------------------------------------------------------------------------------
class _Chosen(NamedTuple):
    """A step's chosen key pose and trajectory (:meth:`Planner._first_clear_step`)."""

    P: np.ndarray            # key pose, cylinder frame [m]
    q_goal: np.ndarray       # its IK solution [rad]
    D: float                 # D [m] (nan: the fall-back)
    alpha: float             # alpha [rad] (nan: the fall-back)
    fallback: bool
    res: dict                # the step solver's result (numpy)
    attempt: int             # 1-based index among the key poses tried
    ok_sdf: bool
    ok_mj: bool
    detail: dict             # the verifier's detail
    driven: list | None      # the replay ending's probes driven along it (catch steps)


@dataclass
class StepRecord:
    """One executed assembly step."""

    index: int
    arm: str
    key_pose: np.ndarray          # cylinder frame [m]
    D: float
    alpha: float
    fallback: bool
    result: dict                  # StepResult fields as numpy
    trajectory: np.ndarray        # (n + 2, 7) of the moving arm
    time_s: float
    attempts: int
    verified_sdf: bool = True
    verified_mujoco: bool = True
    inserted_after: bool = False
    caught_after: bool = False
    # the ring state the step's energy term used (re.RingState leaves as bools)
    ring_state: dict = field(default_factory=lambda: {"in_caught": False, "out_front": False})
    # the verifier's detail (MuJoCo arm-arm and robot-scene check), if it gives one
    check: dict = field(default_factory=dict)
    # task.ending = "replay": the released ring's criteria after this step (or {})
    release: dict = field(default_factory=dict)


@dataclass
class AssemblyPlan:
    """A whole assembly: both arms' joint trajectories and the per-step records."""

    scenario: Scenario
    robot: Robot
    q_init: dict                  # arm -> (7,)
    steps: list = field(default_factory=list)
    inserted: bool = False
    total_time_s: float = 0.0
    start_check: dict = field(default_factory=dict)   # the verifier's check of the start pose
    # a derived start's place in the catch window (chompjax.start_pose; None: stated)
    start_window_at: float | None = None

    def joint_trajectory(self) -> tuple[np.ndarray, np.ndarray, list, np.ndarray]:
        """Time stamps (T,) [s], positions (T, 14) [rad], joint names, step index (T,)."""
        q = {arm: np.asarray(self.q_init[arm]) for arm in ARMS}
        rows, step_idx = [np.concatenate([q["left"], q["right"]])], [0]
        for st in self.steps:
            for qa in st.trajectory[1:]:
                q[st.arm] = qa
                rows.append(np.concatenate([q["left"], q["right"]]))
                step_idx.append(st.index)
        pos = np.array(rows)
        t = np.arange(len(pos)) * float(self.scenario.planner.dt)
        names = list(self.robot.joint_names("left")) + list(self.robot.joint_names("right"))
        return t, pos, names, np.array(step_idx)


# --------------------------------------------------------------------------------------
# The assembly loop
# --------------------------------------------------------------------------------------
class Planner(sp.StartPoses, KeyPoseSearch, CatchRules):
    """Holds the robot, the cylinder and the ring of a scenario, and plans with them: its
    start (:class:`chompjax.start_pose.StartPoses`), the key-pose search of Algorithm 1
    (:class:`chompjax.key_poses.KeyPoseSearch`), the catch rules and the ending condition
    (:class:`chompjax.catch.CatchRules`), and here the steps and the assembly loop."""

    def __init__(self, sc: Scenario):
        self.sc = sc
        self.robot = load_robot(sc.robot, torso_height=sc.torso_height, holder=sc.holder)
        cyl = sc.cylinder
        self.cyl = cyl
        self.cyl_rot = cyl.frame()
        # the held orientation of each gripper (world frame), tilted by task.grasp_tilt_deg
        tilt = np.radians(sc.task.grasp_tilt_deg)
        self.rot_world = {arm: self.cyl_rot @ grasp_rotation_cyl(self.robot, arm, tilt)
                          for arm in ARMS}
        # the real cylinder (for the re-checks) and the planning obstacle: the cylinder
        # extended above its top by task.guard_height, so the grippers go round the
        # sides and never over the top (which would lift the ring off)
        self.scene = sdf.Scene.from_cylinder(cyl.centre, cyl.axis, cyl.radius, cyl.height)
        g = sc.task.guard_height
        self.plan_scene = sdf.Scene.from_cylinder(
            cyl.centre + 0.5 * g * self.cyl_rot[:, 2], cyl.axis, cyl.radius, cyl.height + g)
        self.ring = sc.ring
        self.d_ring = float(sc.ring.d_ring)
        # the held strand's direction (world), the same for both grippers (+x of the cylinder)
        self.strand_world = self.rot_world["left"] @ self.robot.strand_axis
        self.search_counts = SearchCounts(0)     # the last key-pose search's filters
        self._derived = None                     # a derived start: (points, IK), once found
        self._window_at = 0.0                    # ... its place in the catch window
        self._check_inputs()

    # -- checks ------------------------------------------------------------------------
    def _check_inputs(self):
        sc, ring = self.sc, self.ring
        circumference = 2 * np.pi * sc.cylinder.radius
        L0 = float(re.rest_length(ring))
        if L0 >= circumference:
            raise ValueError(
                f"the ring (inner diameter {self.d_ring * 1e3:.1f} mm, length "
                f"{L0 * 1e3:.1f} mm) is already larger than the cylinder (diameter "
                f"{2e3 * sc.cylinder.radius:.1f} mm, circumference {circumference * 1e3:.1f} "
                f"mm): there is nothing to stretch, no insertion to plan")
        strain = circumference / L0 - 1.0
        if strain > float(ring.elongation_at_break):
            raise ValueError(
                f"the cylinder needs a strain of {strain:.2f} of the ring, more than its "
                f"elongation at break {float(ring.elongation_at_break):.2f}")
        # the ring must at least go round the cylinder within D_max: the straight
        # stretch 2 (D_max + g_w) bounds the reachable perimeter (eq. 10)
        if 2 * (sc.task.D_max * self.d_ring + float(ring.g_w)) < 2 * 2 * sc.cylinder.radius:
            raise ValueError(
                f"D_max = {sc.task.D_max} d_ring = {sc.task.D_max * self.d_ring:.3f} m cannot "
                f"span the cylinder (diameter {2 * sc.cylinder.radius:.3f} m): the ring would "
                f"need more than D_max stretch")

    # -- kinematics helpers --------------------------------------------------------------
    def grasp_cyl(self, arm: str, q) -> np.ndarray:
        p, _ = self.robot.fk(arm, q)
        return self.cyl.to_cyl(np.asarray(p))

    def grasp_points_cyl(self, arm: str, q) -> tuple[np.ndarray, np.ndarray]:
        p, r = self.robot.fk(arm, q)
        s = np.asarray(r) @ self.robot.strand_axis
        half = 0.5 * float(self.ring.g_w)
        p = np.asarray(p)
        return self.cyl.to_cyl(p - half * s), self.cyl.to_cyl(p + half * s)

    def arm_clearance(self, arm: str, q) -> np.ndarray:
        """Smallest sphere clearance of the arm to the planning obstacle [m]."""
        return np.asarray(_arm_clearance(self.robot.chain(arm), self.plan_scene,
                                         jnp.asarray(q)))

    def arm_arm_distances(self, arm: str, q, q_other) -> np.ndarray:
        """Signed distances (..., S, S_o) [m] between the spheres of ``arm`` at ``q``
        (..., n) and those of the other arm at ``q_other`` (n,) (negative: overlap)."""
        other = "right" if arm == "left" else "left"
        ca, ra = self.robot.spheres(arm, jnp.asarray(q))
        cb, rb = self.robot.spheres(other, jnp.asarray(q_other))
        return np.asarray(sdf.sphere_pair_distance(ca[..., :, None, :], ra[:, None],
                                                   cb[None, :, :], rb[None, :]))

    def arm_arm_clearance(self, arm: str, q, q_other) -> np.ndarray:
        """Least sphere clearance (...,) [m] between the two arms, batched over q."""
        other = "right" if arm == "left" else "left"
        return np.asarray(_arm_arm_clearance(self.robot.chain(arm), self.robot.chain(other),
                                             jnp.asarray(q), jnp.asarray(q_other)))

    def solve_ik(self, arm: str, p_cyl, seed, local: bool = False, key: int = 0
                 ) -> tuple[np.ndarray, np.ndarray]:
        """IK of the held orientation (``rot_world[arm]``) at grasp points ``p_cyl`` (K, 3),
        cylinder frame; ``key`` seeds the random starts (:meth:`Robot.ik`).

        ``local``: first iterate from ``seed`` alone (the arm's current branch), and take
        the multi-start solution only where that fails; continuous joints are unwrapped to
        within pi of the seed. A random-start solution in another branch (a wrist or
        forearm turned by up to 2 pi) makes the straight joint-space initial trajectory of
        CHOMP swing the gripper far over the cylinder, lifting the ring off it."""
        p_world = self.cyl.to_world(np.atleast_2d(p_cyl))
        sol = self.robot.ik(arm, p_world, self.rot_world[arm], q_seed=seed, n_seeds=8,
                            key=jax.random.PRNGKey(key))
        q, ok = np.array(sol.q), np.array(sol.success)
        if not local:
            return q, ok
        sol1 = self.robot.ik(arm, p_world, self.rot_world[arm], q_seed=seed, n_seeds=1)
        q1, ok1 = np.asarray(sol1.q), np.asarray(sol1.success)
        q[ok1] = q1[ok1]
        ok |= ok1
        lo, hi = self.robot.joint_limits(arm)
        cont = ~(np.isfinite(lo) & np.isfinite(hi))
        s = np.broadcast_to(np.asarray(seed, float), q.shape)
        q[:, cont] -= 2 * np.pi * np.round((q[:, cont] - s[:, cont]) / (2 * np.pi))
        return q, ok


    def problem(self, arm: str, q_start, q_goal, q_other,
                ring_state: re.RingState | None = None) -> StepProblem:
        """The step's problem: the moving arm from q_start to q_goal, the other arm fixed at
        q_other (its grasp points for the ring and, with ``task.arm_arm``, its collision
        spheres as fixed bodies), the ring in ``ring_state`` (default: nothing caught)."""
        other = "right" if arm == "left" else "left"
        o_in, o_out = self.grasp_points_cyl(other, q_other)
        return StepProblem(
            chain=self.robot.chain(arm),
            scene=self.plan_scene,
            q_start=jnp.asarray(q_start),
            q_goal=jnp.asarray(q_goal),
            ring=self.ring,
            other_in=jnp.asarray(o_in),
            other_out=jnp.asarray(o_out),
            cyl_rot=jnp.asarray(self.cyl_rot),
            cyl_origin=jnp.asarray(self.cyl.top_centre),
            cyl_radius=jnp.asarray(self.cyl.radius),
            cyl_height=jnp.asarray(self.cyl.height),
            strand_axis=jnp.asarray(self.robot.strand_axis),
            strand_sign=jnp.asarray(1.0),
            ring_state=re.RingState.initial() if ring_state is None else ring_state,
            ring_model=self.sc.task.ring_model,
            **(self._other_arm_spheres(arm, q_start, q_goal, q_other)
               if self.sc.task.arm_arm else {}),
            moving_is_left=arm == "left",
        )

    def _other_arm_spheres(self, arm: str, q_start, q_goal, q_other) -> dict:
        """The arm-arm term's fixed bodies: every sphere of the other arm at q_other as a
        :class:`chompjax.distance_grid.DistanceGrid` over the box the moving arm can reach
        (built once per step)."""
        other = "right" if arm == "left" else "left"
        chain_o = self.robot.chain(other)
        p = self.sc.planner
        pad = float(np.max(np.maximum(p.eps, p.d_clear))) + ARM_ARM_RADIUS
        lo, hi, flo, fhi, co = _near_boxes(
            self.robot.chain(arm), chain_o, jnp.asarray(q_start), jnp.asarray(q_goal),
            jnp.asarray(q_other), pad + ARM_ARM_REACH)
        blo, bhi = dg.covering_box(lo, hi, flo, fhi, pad, ARM_ARM_REACH)
        return dict(other_grid=dg.sphere_union_grid(co, chain_o.sphere_radii, blo, bhi))


    def _drive_probes(self, probes, plan: AssemblyPlan, arm: str, traj, q: dict) -> None:
        """Drive each of ``probes`` (:class:`chompjax.release_probe.ReleaseProbe`) along a
        step of ``arm`` on ``traj`` (n, 7) [rad], the other arm at ``q``, at the plan's
        pace after the steps of ``plan`` (:func:`chompjax.release_probe.drive`)."""
        k0 = sum(len(s.trajectory) - 1 for s in plan.steps)
        rows = np.repeat(np.concatenate([q["left"], q["right"]])[None], len(traj), 0)
        rows[:, slice(0, 7) if arm == "left" else slice(7, 14)] = traj
        _, pts = grasp_points(self.robot, self.sc, rows)
        t = (k0 + np.arange(len(rows))) * float(self.sc.planner.dt)
        for p in probes:
            rp.drive(p, t, pts)

    def _catch_in_replay(self, probe, plan: AssemblyPlan, arm: str, traj, q: dict,
                         ring_state, where: str, say) -> tuple:
        """With the replay ending (``probe``), a catch step (the ring not caught in
        ``ring_state`` before it) is kept only where the replay keeps s_out over the top
        face: copies of the probes driven along ``traj`` (:func:`chompjax.release_probe.
        fork`), each with at least ``CATCH_OVER_TOP`` of s_out's free vertices over it at
        the step's end. Returns (kept, the driven copies or None); a dropped step is
        said with each copy's share, the probes untouched."""
        if probe is None or bool(ring_state.in_caught):
            return True, None
        forks = [rp.fork(p) for p in probe]
        self._drive_probes(forks, plan, arm, traj, q)
        over = [rp.s_out_over_top(f) for f in forks]
        if min(over) >= rp.CATCH_OVER_TOP:
            return True, forks
        say(f"{where} loses s_out off the top face in the replay (share over the face "
            f"{' / '.join(f'{v:.2f}' for v in over)} in the three probes, less than "
            f"{rp.CATCH_OVER_TOP:g} in one); trying the next key pose")
        return False, None

    def _ending(self, probe, plan: AssemblyPlan, rec: StepRecord, q: dict,
                driven: bool = False) -> bool:
        """Whether the assembly ends after step ``rec`` (both arms now at ``q``): sec.
        4.2's test (:meth:`inserted`), or with ``task.ending = "replay"`` the release
        tests of the physics replays driven along the plan (``probe``: the probes of
        :func:`chompjax.release_probe.release_probes`, driven along ``rec`` here unless
        ``driven``; all must hold) once the ring is caught."""
        if probe is None:
            return self.inserted(q)
        if not driven:
            self._drive_probes(probe, plan, rec.arm, rec.trajectory, q)
        if not rec.caught_after:
            return False
        v = rp.release_verdict(probe[0])
        rec.release = {k: v[k] for k in ("inserted", "winding_number", "all_below_top",
                                         "flew_off", "final_strain")}
        if v["inserted"]:     # the refined probes only where the replay's numerics hold
            rec.release["refined"] = [bool(rp.release_verdict(p)["inserted"])
                                      for p in probe[1:]]
        return bool(v["inserted"]) and all(rec.release.get("refined", ()))

    def plan(self, progress: Callable[[str], None] | None = None,
             verify: Callable | None = None, q_start: dict | None = None,
             params=None) -> AssemblyPlan:
        """Run the assembly loop (:meth:`plan_from`) from the start; with a derived start
        (``[start] auto = true``) whose plan is not inserted, once more from the second
        derived start, ahead in the catch window (:data:`chompjax.start_pose.
        RETRY_WINDOW_AT`). Returns the second plan if it is inserted (the planner then
        keeps its start), else the first; ``total_time_s`` counts both.

        ``q_start`` (arm -> (7,) [rad]; default :meth:`start_configuration`, no second
        start) and ``params`` (:class:`~chompjax.functional.ChompParams`; default the
        scenario's) are for sweeps (:mod:`chompjax.sweep_members`)."""
        first = self.plan_from(progress, verify, q_start, params)
        if first.inserted or q_start is not None or self.sc.start_left is not None:
            return first
        say = progress or (lambda s: None)
        kept, second = (self._window_at, self._derived), None
        self._window_at, self._derived = sp.RETRY_WINDOW_AT, None
        try:
            left = self.start_points()["left"]
        except ValueError as err:
            say(f"{RETRY_SAID}; no second start ahead in the catch window ({err})")
        else:
            say(f"{RETRY_SAID}; planning again from the start ahead ({sp.RETRY_WINDOW_AT:g} "
                f"of the way to the catch window's front edge: left "
                f"{np.round(left, 4).tolist()} m, cylinder frame)")
            second = self.plan_from(progress, verify, None, params)
            if second.inserted:
                second.total_time_s += first.total_time_s
                return second
            first.total_time_s += second.total_time_s
        self._window_at, self._derived = kept
        say("keeping the plan from the first start")
        return first

    def plan_from(self, progress: Callable[[str], None] | None = None,
                  verify: Callable | None = None, q_start: dict | None = None,
                  params=None) -> AssemblyPlan:
        """The assembly loop from one start (``q_start``, default
        :meth:`start_configuration`): left arm first, alternating, until inserted."""
        say = progress or (lambda s: None)
        t_all = time.perf_counter()
        q = {k: np.array(v, np.float64) for k, v in
             (self.start_configuration() if q_start is None else q_start).items()}
        plan = AssemblyPlan(self.sc, self.robot, {k: v.copy() for k, v in q.items()})
        if q_start is None and self.sc.start_left is None:
            plan.start_window_at = float(self._window_at)
        params = self.sc.planner if params is None else params
        ring_state = re.RingState.initial()
        probe = (list(rp.release_probes(self.sc)) if self.sc.task.ending == "replay"
                 else None)
        if verify is not None:
            plan.start_check = _detail(verify(self, "left", q["left"][None], q["right"]))
        for i in range(1, self.sc.task.max_steps + 1):
            arm = ARMS[(i - 1) % 2]
            t0 = time.perf_counter()
            cands = self.key_pose_search(arm, q, ring_state)
            if not cands:
                say(f"step {i}: {arm} arm: no feasible key pose ({self.search_counts}); "
                    "stopping")
                break
            chosen = self._first_clear_step(i, arm, q, cands, ring_state, params, verify, say,
                                            probe, plan)
            if chosen is None:
                say(f"step {i}: {arm} arm: no collision-free trajectory; stopping")
                break
            rec = self._record_step(i, arm, chosen, q, ring_state, probe, plan,
                                    time.perf_counter() - t0, say)
            ring_state = self.advance_ring_state(ring_state, q)
            plan.steps.append(rec)
            if rec.inserted_after:
                plan.inserted = True
                break
        plan.total_time_s = time.perf_counter() - t_all
        return plan

    def _first_clear_step(self, i, arm, q, cands, ring_state, params, verify, say,
                          probe=None, plan=None) -> _Chosen | None:
        """Step planning (sec. 5) to the first of ``task.retries`` key poses whose
        trajectory is collision-free (spheres, then ``verify``: the exact SDF and MuJoCo),
        keeps the catch (in the ring model and, with the replay ending's ``probe``
        before the ring is caught, in the replay: :meth:`_catch_in_replay`) and stretches
        the ring at most ``task.max_strain``; trajectories in collision are discarded.
        Returns the chosen step (:class:`_Chosen`), or None."""
        other = ARMS[i % 2]
        for attempt, (P, q_goal, D, al, fb) in enumerate(cands[:self.sc.task.retries],
                                                         start=1):
            prob = self.problem(arm, q[arm], q_goal, q[other], ring_state)
            res = {k: np.asarray(v, np.float64) if np.asarray(v).dtype.kind == "f"
                   else np.asarray(v) for k, v in _solve(prob, params)._asdict().items()}
            where = f"step {i}: {arm} arm: trajectory to {np.round(P, 3).tolist()}"
            if res["max_deformation"] > self.strain_limit():
                say(f"{where} stretches the ring by x_d = "
                    f"{res['max_deformation'] * 1e3:.1f} mm, more than task.max_strain = "
                    f"{self.sc.task.max_strain:g} of L0; trying the next key pose")
                continue
            if not self.catch_path_ok(arm, res["trajectory"], q[other], ring_state):
                say(f"{where} leaves the catch (a strand off the top face or onto it); "
                    "trying the next key pose")
                continue
            ok_sdf, ok_mj, detail = True, True, {}
            if verify is not None and bool(res["collision_free"]):
                out = verify(self, arm, res["trajectory"], q[other])
                ok_sdf, ok_mj, detail = out[0], out[1], _detail(out)
            if not (bool(res["collision_free"]) and ok_sdf and ok_mj):
                say(f"{where} in collision (clearance "
                    f"{float(res['min_clearance']) * 1e3:.1f} mm, sdf {ok_sdf}, mujoco "
                    f"{ok_mj}); trying the next key pose")
                continue
            kept, driven = self._catch_in_replay(probe, plan, arm, res["trajectory"], q,
                                                 ring_state, where, say)
            if kept:
                return _Chosen(P, q_goal, D, al, fb, res, attempt, ok_sdf, ok_mj, detail,
                               driven)
        return None

    def _record_step(self, i, arm, chosen: _Chosen, q, ring_state, probe, plan, time_s, say):
        """Move ``arm`` to the chosen trajectory's end (``q`` updated in place) and return
        the step's :class:`StepRecord`: the catch, the ending condition (sec. 4.2 or the
        replay's, :meth:`_ending`; the probes replaced by the chosen step's driven copies
        where it has them) and the ring state the step started from."""
        P, q_goal, D, al, fb, res, attempt, ok_sdf, ok_mj, detail, driven = chosen
        traj = res.pop("trajectory")
        q[arm] = traj[-1].copy()
        rec = StepRecord(i, arm, P, D, al, fb, res, traj, time_s, attempt, ok_sdf, ok_mj)
        rec.check = detail
        # once caught the ring stays caught (the ring state), also where the wall key
        # poses lift the grippers above the catch depth (task.wall_lift)
        rec.caught_after = self.caught(q) or bool(ring_state.in_caught)
        if driven is not None:
            probe[:] = driven
        rec.inserted_after = self._ending(probe, plan, rec, q, driven=driven is not None)
        rec.ring_state = {"in_caught": bool(ring_state.in_caught),
                          "out_front": bool(ring_state.out_front)}
        pose = ("fall-back (Alg. 1 lines 20-21)" if fb
                else f"D={D:.3f} alpha={np.degrees(al):.0f}deg")
        say(f"step {i}: {arm:5s} -> key pose {np.round(P, 3).tolist()} "
            f"{pose} iters={int(res['iterations'])} "
            f"x_d={float(res['max_deformation']) * 1e3:.1f}mm "
            f"clearance={float(res['min_clearance']) * 1e3:.1f}mm "
            f"({rec.time_s:.1f}s){'  caught' if rec.caught_after else ''}"
            f"{'  inserted' if rec.inserted_after else ''}")
        return rec


#: the step solver as one program, kept exported between runs (chompjax.exported)
_solve_program = exported_jit(solve_step, name="solve_step")


def _solve(prob: StepProblem, params):
    """:func:`solve_step` in ``params.dtype`` (the problem and weights cast to it)."""
    if params.dtype == "float64":
        return jax.device_get(_solve_program(prob, params))
    dt = jnp.dtype(params.dtype)
    return jax.device_get(_solve_program(cast_floats(prob, dt), cast_floats(params, dt)))


def _detail(verify_result) -> dict:
    """The verifier's detail dict (its third value), or {} if it gives two values."""
    return dict(verify_result[2]) if len(verify_result) > 2 else {}


def plan_assembly(sc: Scenario, progress=None, verify=None) -> AssemblyPlan:
    """Plan a whole assembly for a scenario (see :class:`Planner`)."""
    return Planner(sc).plan(progress=progress, verify=verify)
