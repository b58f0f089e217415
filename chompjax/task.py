"""Assembly task planning (sec. 4): key poses (Algorithm 1), the ending condition
(sec. 4.2) and the dual-arm assembly loop that calls the step planner (sec. 5).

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
from chompjax.exported import exported_jit
from chompjax.functional import cast_floats
from chompjax.kinematics import Robot, load_robot, sphere_centres
from chompjax.report import grasp_points
from chompjax.ring_step import StepProblem, solve_step
from chompjax.scenario import Scenario, TaskParams

ARMS = ("left", "right")
#: how :meth:`Planner.plan` begins what it says after a plan from the derived start that
#: is not inserted (before it plans again from the second start, or finds none)
RETRY_SAID = "not inserted from the derived start"
#: heights within this of ``task.z_min`` count as there [m]: the IK's position tolerance
#: (a trajectory ends within it of its key pose). Measured (Baxter with a holder, z_min =
#: -3 mm): a gripper that ended at -2.9 mm was sent 7 mm further down, and the ring no
#: longer counted as caught.
Z_TOL = 1e-3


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


def drape_holds(a_out, b_out, radius: float, mu: float):
    """Whether s_out, draped over the top face from ``a_out`` to ``b_out`` (cylinder frame,
    (..., 3) [m], in the vertical plane through them: eq. 14's path), is held there by
    Coulomb friction of coefficient ``mu`` at the two rim points: at each, the pull of the
    strand along the rim's tangent (which slides the drape towards its shorter wrap round
    the side) is at most ``mu`` times its pull across the rim edge. Both pulls are the
    tension times a function of the geometry, so the test does not depend on the tension.

    The sideways pull grows with the chord's angle to the rim's radius (zero through the
    centre, the whole pull at the edge of the disk) and with how steeply the ends hang: a
    chord 1 mm inside the edge of a 50 mm disk with its ends straight below the rim
    slides unless mu >= 0.96 (``tests/test_task.py``, the closed form); one through the
    centre holds without friction. Broadcasts over leading axes; True where the chord
    misses the disk in xy (nothing to slide off). Only the two rim points are weighed
    (the straight chord on the face presses nothing); the replay (bench_scenarios) is the
    check of the rule."""
    a, b = np.asarray(a_out, float), np.asarray(b_out, float)
    e = b[..., :2] - a[..., :2]
    ee = np.maximum(np.sum(e * e, axis=-1), 1e-18)
    s0 = -np.sum(a[..., :2] * e, axis=-1) / ee
    foot = a[..., :2] + s0[..., None] * e
    h2 = radius * radius - np.sum(foot * foot, axis=-1)
    half = np.sqrt(np.maximum(h2, 0.0) / ee)
    ok = np.ones(np.broadcast(a[..., 0], b[..., 0]).shape, bool)
    rim = [a[..., :2] + (s0 + sgn * half)[..., None] * e for sgn in (-1.0, 1.0)]
    rim = [np.concatenate([c, np.zeros(c.shape[:-1] + (1,))], axis=-1) for c in rim]
    for c, prev, nxt in ((rim[0], a, rim[1]), (rim[1], rim[0], b)):
        u = [(p - c) / np.maximum(np.linalg.norm(p - c, axis=-1, keepdims=True), 1e-12)
             for p in (prev, nxt)]
        f = u[0] + u[1]                                        # the strand's pull / T
        t = np.stack([-c[..., 1], c[..., 0], np.zeros_like(c[..., 0])], -1) / radius
        ft = np.sum(f * t, axis=-1)
        fn = np.linalg.norm(f - ft[..., None] * t, axis=-1)
        ok &= np.abs(ft) <= mu * fn + 1e-12
    return ok | (h2 <= 0.0)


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


def initial_D(pL, pR, d_ring: float, task: TaskParams) -> float:
    """First D of a step's search [m] (sec. 4.1; see the module docstring)."""
    above = pL[2] > 0.0 and pR[2] > 0.0
    ahead = pL[0] > 0.0 and pR[0] > 0.0
    return (task.D_init if (above or ahead) else 1.0) * d_ring


def key_pose_candidates(p_move, p_other, d_ring: float, task: TaskParams, D0: float,
                        Ds=None, back: bool = False):
    """Algorithm 1's candidates in search order: (K, 3) points [m] and their (D [m],
    alpha [rad]); ``Ds`` [m]: the D values (default D0 to D_max d_ring by dD d_ring).
    ``back``: the same grid mirrored behind the other gripper (x_{i+1} = x_i - ...,
    alpha negative; the catch phase's second search, :meth:`Planner.key_pose_search`)."""
    z_o = p_other[2]
    # a gripper parked at z_min ends within the IK tolerance of it, not exactly on it
    z = z_o - task.dz if z_o > task.z_min + Z_TOL else z_o
    sgn = np.sign(p_other[1]) or 1.0
    alphas = np.arange(0.0, np.pi / 2 + 1e-9, task.d_alpha)
    if Ds is None:
        Ds = np.arange(D0, task.D_max * d_ring + 1e-9, task.dD * d_ring)
    D, al = np.meshgrid(Ds, alphas, indexing="ij")
    D, al = D.ravel(), al.ravel()
    y = p_other[1] - D * np.cos(al) * sgn
    dx = np.sqrt(np.maximum(D**2 - (y - p_other[1]) ** 2 - (z - z_o) ** 2, 0.0))
    x = p_other[0] - dx if back else p_other[0] + dx
    pts = np.column_stack([x, y, np.full_like(x, z)])
    return pts, D, -al if back else al


def _D_grids(d_ring: float, task: TaskParams) -> list:
    """The D values [m] of a key-pose search, grid by grid: Algorithm 1's, D_init to D_max
    (times d_ring, by dD), then, with ``task.D_extend``, grids of the same size beyond
    D_max up to D_extend (each is searched only if the ones before it had nothing
    feasible; the same size keeps one compiled IK)."""
    step = task.dD * d_ring
    base = np.arange(task.D_init * d_ring, task.D_max * d_ring + 1e-9, step)
    grids = [base]
    top = base[-1]
    while task.D_extend > 0.0 and top + step <= task.D_extend * d_ring + 1e-9:
        grids.append(np.minimum(top + step * np.arange(1, len(base) + 1),
                                task.D_extend * d_ring))
        top = grids[-1][-1]
        if top >= task.D_extend * d_ring - 1e-9:
            break
    return grids


def _search_grids(d_ring: float, task: TaskParams, caught: bool) -> list:
    """The grids of a key-pose search in order, as (D values [m], behind): Algorithm 1's
    (:func:`_D_grids`' first), then, before the ring is caught and with
    ``task.catch_back``, the same mirrored behind the other gripper (searched while
    fewer than ``task.retries`` candidates ahead are feasible,
    :meth:`Planner._searched_grids`), then the D_extend grids.

    Behind (not in the paper): the catch phase needs no advance, but Algorithm 1's
    alpha in [0, pi/2] puts each key pose at or ahead of the other gripper, so catch
    steps creep forward until no inside chord can stay behind the cylinder.
    Measured (bench_scenarios, seed 0, n = 100): draw 19 (Baxter, R 42 mm) stopped at
    step 3 with the left gripper's every candidate failing the catch rules (the right
    gripper 33 mm behind the axis, its inside grasp point 43 mm, inside R + t); with
    the grid behind it is inserted in 8 steps, in physics at 27.7 %. pr2-paper and
    baxter-nitrile plan the same key poses either way (docs/validation.md)."""
    grids = [(g, False) for g in _D_grids(d_ring, task)]
    if task.catch_back and not caught:       # (catch_depth = 0: always caught)
        grids.insert(1, (grids[0][0], True))
    return grids


def _bucket(k: int, least: int = 8) -> int:
    """The power of two >= ``k`` (and >= ``least``): batches padded to it share programs."""
    return max(least, 1 << max(int(k) - 1, 0).bit_length())


def key_pose_fallback(p_move, task: TaskParams) -> np.ndarray:
    """Algorithm 1 lines 20-21: a small move ahead (dx) and outward (dy)."""
    sgn = np.sign(p_move[1]) or 1.0
    return np.array([p_move[0] + task.dx, p_move[1] + sgn * task.dy, p_move[2]])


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


class SearchCounts:
    """How many of a key-pose search's ``total`` candidates (the fall-back not counted)
    are left after each of its filters, in order: what a search that finds none says."""

    def __init__(self, total: int):
        self.total, self.left = total, []

    def keep(self, name: str, ok: np.ndarray) -> np.ndarray:
        """Record the candidates ``ok`` (the fall-back last) left after filter ``name``."""
        self.left.append((name, int(np.count_nonzero(ok[:-1]))))
        return ok

    def __str__(self) -> str:
        return f"of {self.total} candidates: " + ", ".join(f"{k} {n}" for n, k in self.left)


# --------------------------------------------------------------------------------------
# The assembly loop
# --------------------------------------------------------------------------------------
class Planner:
    """Holds the robot, the cylinder and the ring of a scenario, and plans with them."""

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
        for key in range(1, sp.LIMIT_TRIES + 1):
            low = ok & (m < sp.LIMIT_MARGIN)       # a candidate out of reach stays so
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

    def _derived_start(self) -> tuple:
        """:meth:`start_points` for a scenario with ``[start] auto = true``, and the IK
        solutions there (arm -> (7,) [rad])."""
        task = self.sc.task
        pts = {"left": sp.start_candidates(float(self.cyl.radius), self.ring,
                                           task.D_max * self.d_ring,
                                           offset=self.sc.start_offset,
                                           window_at=self._window_at)}
        pts["right"] = sp.mirrored(pts["left"])
        # the catch rule of the key poses: an offset that brings the inside chord onto the
        # back edge drops those candidates
        half = np.array([0.5 * float(self.ring.g_w), 0.0, 0.0])
        ok = strand_behind(pts["left"] - half, pts["right"] - half, float(self.cyl.radius),
                           float(self.ring.thickness))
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
            f"the inside chord behind the cylinder and are reachable by both arms clear of "
            f"it, and none keeps the arms "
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

    # -- Algorithm 1 ---------------------------------------------------------------------
    def key_pose_search(self, arm: str, q: dict, state: re.RingState | None = None) -> list:
        """Feasible key poses of Algorithm 1 in search order (with ``task.key_pose =
        "least_stretch"``: by the deformation at the key pose, :meth:`candidate_deformation`,
        in ring state ``state``): list of (P (3,), q_goal (7,), D, alpha, fallback)."""
        other = "right" if arm == "left" else "left"
        task = self.sc.task
        p_move = self.grasp_cyl(arm, q[arm])
        p_other = self.grasp_cyl(other, q[other])
        pL = p_move if arm == "left" else p_other
        pR = p_other if arm == "left" else p_move
        D0 = initial_D(pL, pR, self.d_ring, task)
        # always the full grid from the smallest D (fixed shapes: one compiled IK), with
        # the D below this step's initial D masked out
        # once caught, the ring stays caught (the ring state), even if a gripper ends a
        # fraction of a millimetre above the catch depth
        caught = ring_caught(pL, pR, task) or (state is not None and bool(state.in_caught))
        fb = key_pose_fallback(p_move, task)
        grids, fb_ok, fb_q = self._searched_grids(arm, q, p_move, p_other, D0, caught, fb)
        pts = np.vstack([g[0] for g in grids] + [fb[None]])
        Ds, als, ok = (np.concatenate([g[j] for g in grids] + [tail])
                       for j, tail in ((1, [np.nan]), (2, [np.nan]), (3, [fb_ok])))
        qs = np.vstack([g[4] for g in grids] + [fb_q[None]])
        group = np.concatenate([np.full(len(g[0]), j) for j, g in enumerate(grids)])
        order = np.flatnonzero(ok[:-1])               # the fall-back stays last
        x_d = np.zeros(0)
        if task.key_pose == "least_stretch" and len(order) > 1:
            # by deformation within each grid, the grids in search order (behind last)
            x_d = self.candidate_deformation(arm, pts[order], q, state)
            rank = np.lexsort((x_d, group[order]))
            order, x_d = order[rank], x_d[rank]
        if ok[-1]:
            order = np.append(order, len(pts) - 1)
        if np.isfinite(task.max_strain) and len(order):
            # the deformations the ordering did not compute (each candidate's once)
            if len(x_d) < len(order):
                x_d = np.concatenate([x_d, self.candidate_deformation(
                    arm, pts[order[len(x_d):]], q, state)])
            order = self._within_strain(pts, order, x_d)
        out = []
        for k in order:
            fb = k == len(pts) - 1
            out.append((pts[k], qs[k], float(Ds[k]) if not fb else float("nan"),
                        float(als[k]) if not fb else float("nan"), bool(fb)))
        return out

    def _searched_grids(self, arm: str, q: dict, p_move, p_other, D0: float, caught: bool,
                        fb):
        """The grids of :func:`_search_grids` filtered in order (:meth:`_filter`, each with
        the fall-back ``fb`` (3,) last) until one has a feasible candidate; the grid behind
        the other gripper (the catch phase's) is searched as well while fewer than
        ``task.retries`` are feasible ahead. Returns
        ([(pts (K, 3), D (K,), alpha (K,), ok (K,), IK (K, 7)) per grid searched], the
        fall-back's ok, its IK solution)."""
        task = self.sc.task
        grids, found = _search_grids(self.d_ring, task, caught), []
        for k, (Dg, back) in enumerate(grids):
            pts, Ds, als = key_pose_candidates(p_move, p_other, self.d_ring, task, D0, Dg,
                                               back)
            ok, qs = self._filter(arm, q, np.vstack([pts, fb]), Ds >= D0 - 1e-12, p_move,
                                  caught)
            found.append((pts, Ds, als, ok[:-1], qs[:-1]))
            n = sum(int(f[3].sum()) for f in found)
            behind_next = k + 1 < len(grids) and grids[k + 1][1]
            if n >= (task.retries if behind_next else 1):
                break
        return found, bool(ok[-1]), qs[-1]

    def strain_limit(self) -> float:
        """The most x_d may be [m]: ``task.max_strain`` x L0 (eq. 1; inf: no limit)."""
        return self.sc.task.max_strain * float(re.rest_length(self.ring))

    def _within_strain(self, pts, order, x_d) -> np.ndarray:
        """The candidates ``order`` (indices into ``pts``, the fall-back last of ``pts``)
        whose ring-model deformation ``x_d`` [m] at the key pose is within
        :meth:`strain_limit`, in the same order; the count joins ``self.search_counts``."""
        within = order[x_d <= self.strain_limit()]
        keep = np.zeros(len(pts), bool)
        keep[within] = True
        self.search_counts.keep(f"stretching the ring at most {self.sc.task.max_strain:g} "
                                "of L0", keep)
        return within

    def _filter(self, arm: str, q: dict, pts, D_ok, p_move, caught: bool):
        """The feasible candidates of a key-pose search (``pts`` (K, 3) with the fall-back
        last; ``D_ok`` (K - 1,): D at least the step's initial D; ``p_move`` the moving
        grasp point; ``caught``: the advance rule instead of the catch rules): (ok (K,)
        bool, IK solutions (K, 7)); the counts per filter in ``self.search_counts``."""
        other = "right" if arm == "left" else "left"
        task = self.sc.task
        qs, ik = self.solve_ik(arm, pts, q[arm], local=True)
        count = SearchCounts(len(pts) - 1)
        ok = count.keep("reachable at D >= the step's initial D",
                        ik & np.append(D_ok, True))
        ok = count.keep("clear of the cylinder",
                        ok & (self.arm_clearance(arm, qs) >= task.clearance))
        # the two arms apart: sphere clearance at the candidate IK solutions (batched)
        ok = count.keep("clear of the other arm",
                        ok & (self.arm_arm_clearance(arm, qs, q[other]) >= task.clearance))
        # each gripper keeps to its own side of the cylinder (crossing over would pass
        # the arm, or the ring, through the cylinder)
        side = 1.0 if arm == "left" else -1.0
        ok = count.keep("on its own side", ok & (side * pts[:, 1] > 0.0))
        if caught:
            adv = pts[:, 0] - p_move[0]
            ahead = (adv >= task.dX) & (adv <= task.dX_max)
            ahead[-1] = True                # the fall-back has no dX condition
            ok = count.keep("advancing dX to dX_max", ok & ahead)
        else:
            ok = count.keep("keeping the catch rules", ok & self.catch_ok(pts, other, q[other]))
        self.search_counts = count
        return ok, qs

    def candidate_deformation(self, arm: str, pts, q: dict, state) -> np.ndarray:
        """x_d [m] (``task.ring_model``) with the moving gripper's grasp points at each
        candidate ``pts`` (K, 3) (the strand along +x, as :meth:`catch_ok`) and the other
        gripper where it is, in ring state ``state``."""
        other = "right" if arm == "left" else "left"
        o_in, o_out = self.grasp_points_cyl(other, q[other])
        half = np.array([0.5 * float(self.ring.g_w), 0.0, 0.0])
        m_in, m_out = pts - half, pts + half
        o_in, o_out = np.broadcast_to(o_in, m_in.shape), np.broadcast_to(o_out, m_in.shape)
        g = (m_in, m_out, o_in, o_out) if arm == "left" else (o_in, o_out, m_in, m_out)
        st = re.RingState.initial() if state is None else state
        k = len(pts)
        # padded to a power of two: a few compiled shapes however many candidates remain
        g = [np.concatenate([a, np.repeat(a[-1:], _bucket(k) - k, 0)]) for a in g]
        return np.asarray(re.ring_deformation(*(jnp.asarray(a) for a in g), self.ring,
                                              self.cyl.radius, self.cyl.height, state=st,
                                              model=self.sc.task.ring_model))[:k]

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
                              self.cyl.height, state=state)
        new = re.advance_ring_state(state, shape, gl_out, gr_out, catch)
        return re.RingState(in_caught=jnp.asarray(bool(new.in_caught)),
                            out_front=jnp.asarray(bool(new.out_front)))

    def inserted(self, q: dict) -> bool:
        """The ending condition (sec. 4.2, :func:`ring_inserted`), with the catch.

        Not "the ring state encloses the cylinder" (s_out's front wrap shorter than its
        drape over the top): measured (pr2-paper, held model), a plan ended that way at
        grippers beside the cylinder (x = +9 mm) was not inserted in physics: a taut
        strand over the top edge is at a local minimum of its length and stays there
        until its chord clears the top face, which is sec. 4.2's test."""
        _, gl_out = self.grasp_points_cyl("left", q["left"])
        _, gr_out = self.grasp_points_cyl("right", q["right"])
        return self.caught(q) and ring_inserted(
            gl_out, gr_out, self.grasp_cyl("left", q["left"]),
            self.grasp_cyl("right", q["right"]), self.cyl.radius, self.cyl.height)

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
        rec.caught_after = self.caught(q)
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
