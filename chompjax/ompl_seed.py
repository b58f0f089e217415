"""OMPL RRT-Connect paths as starts for CHOMP (as MoveIt's CHOMP adapter seeds CHOMP with
an OMPL plan), and as a sampling-based baseline.

:func:`rrt_connect` plans with OMPL's RRT-Connect (``ompl`` 2.x, the ``motion`` extra)
in a box of joint space, with any state validity function, then shortcuts the path
(OMPL's ``simplifySolution``). :func:`ompl_start` turns such a path, planned on the
URDF's meshes (:func:`chompjax.verify.state_validity`, MuJoCo) or on the planner's sphere
model (:func:`sphere_validity`), into a CHOMP start: ``n`` interior waypoints equally
spaced along the path's joint-space length. :func:`arm_by_arm` plans several arms one at a
time (prioritized planning), and :func:`dense_path` mends the edges of a path that graze
an obstacle between OMPL's checks.

The meshes are the default validity for plan_motion's OMPL start: measured on a
MotionBenchMaker cage problem (panda, 142 spheres), one MuJoCo state check takes 7 us,
the sphere model in JAX 170 us a call (closure-compiled) or 560 us (problem as an
argument), Python dispatch included; RRT-Connect calls it thousands of times.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import functional as _functional

__all__ = ["ONE_ARM_RANGE", "STEP_RANGE", "arm_by_arm", "dense_path", "fewer_vertices",
           "joint_box", "ompl_start", "path_waypoints", "rrt_connect", "sphere_validity"]


def _ompl():
    try:
        import ompl.base as ob
        import ompl.geometric as og
        import ompl.util as ou
    except ImportError as e:  # pragma: no cover - depends on the install
        raise ImportError("OMPL starts need the ompl package: pip install 'chompjax[motion]' "
                          "(ompl==2.0.1)") from e
    return ob, og, ou


def rrt_connect(valid: Callable[[np.ndarray], bool], lower, upper, q_start, q_goal, *,
                time_limit: float = 1.0, resolution: float = 0.005, seed: int = 0,
                simplify: bool = True, step_range: float = 0.0) -> np.ndarray | None:
    """A collision-free joint path (K, m) [rad] from ``q_start`` to ``q_goal`` by OMPL's
    RRT-Connect, shortcut by ``simplifySolution`` when ``simplify``; None when none is
    found within ``time_limit`` [s].

    Args:
      valid: state validity, (m,) joint positions [rad] -> bool.
      lower, upper: (m,) joint bounds [rad] (finite).
      q_start, q_goal: (m,) [rad].
      time_limit: planning budget [s] (the shortcutting takes at most as long again).
      resolution: edge checking step as a fraction of the space's extent (OMPL's
        ``setStateValidityCheckingResolution``; its default is 0.01).
      seed: OMPL's random seed (one process-wide generator: set before each plan).
      step_range: the longest edge a tree grows at once [rad] (OMPL's ``setRange``; 0:
        OMPL's default, 0.2 of the space's largest extent).

    Raises:
      ValueError: non-finite or inconsistent bounds or ends, a non-positive budget.
    """
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    qa, qb = np.asarray(q_start, float), np.asarray(q_goal, float)
    m = len(lo)
    if not (lo.shape == hi.shape == qa.shape == qb.shape == (m,)) or not np.all(
            np.isfinite(np.concatenate([lo, hi, qa, qb]))) or np.any(lo >= hi):
        raise ValueError(f"bounds and ends must be finite (m,) arrays with lower < upper, got "
                         f"lower {lo.tolist()}, upper {hi.tolist()}")
    if not (np.isfinite(time_limit) and time_limit > 0):
        raise ValueError(f"time_limit must be > 0 [s], got {time_limit!r}")
    if not (np.isfinite(step_range) and step_range >= 0):
        raise ValueError(f"step_range must be >= 0 [rad] (0: OMPL's default), got "
                         f"{step_range!r}")
    ob, og, ou = _ompl()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(int(seed) + 1)      # OMPL's seed must be > 0
    space = ob.RealVectorStateSpace(m)
    bounds = ob.RealVectorBounds(m)
    for j in range(m):
        bounds.setLow(j, float(lo[j]))
        bounds.setHigh(j, float(hi[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    buf = np.zeros(m)

    def check(s) -> bool:
        for j in range(m):
            buf[j] = s[j]
        return bool(valid(buf))

    ss.setStateValidityChecker(check)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(float(resolution))
    start, goal = space.allocState(), space.allocState()
    for j in range(m):
        start[j], goal[j] = float(qa[j]), float(qb[j])
    ss.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    if step_range > 0:
        planner.setRange(float(step_range))
    ss.setPlanner(planner)
    if not ss.solve(float(time_limit)) or not ss.haveExactSolutionPath():
        return None
    if simplify:
        ss.simplifySolution(float(time_limit))
    path = ss.getSolutionPath()
    return np.array([[path.getState(i)[j] for j in range(m)]
                     for i in range(path.getStateCount())])


#: RRT-Connect's longest edge [rad] for plan_motion's OMPL starts. OMPL's default (0.2 of
#: the space's largest extent: about 1.3 rad for a Baxter arm) grows long edges that the
#: shelves cut; measured on 7 MotionBenchMaker Baxter both-arm problems where one arm found
#: no path (its 7 joints, the other arm at its start, 3 s, 3 seeds each): paths found in
#: 5 / 21 attempts with the default range, 15 / 21 at 1.0 rad, 17 / 21 at 0.5, 18 / 21 at
#: 0.25, the found ones in 0.3-2.4 s on average.
STEP_RANGE = 0.25
#: the same for one arm's OMPL start (:func:`ompl_start`; measured there)
ONE_ARM_RANGE = 0.5


def joint_box(chain) -> tuple[np.ndarray, np.ndarray]:
    """``chain``'s joint bounds (lower, upper) [rad] for OMPL's box: continuous joints
    (infinite limits) bounded to [-pi, pi]."""
    return (np.where(np.isfinite(chain.lower), chain.lower, -np.pi),
            np.where(np.isfinite(chain.upper), chain.upper, np.pi))


def _edge_valid(valid, a: np.ndarray, b: np.ndarray, step: float) -> bool:
    k = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
    return all(valid(a + (b - a) * t) for t in np.arange(1, k + 1) / k)


def _mend(valid, a: np.ndarray, b: np.ndarray, step: float, lo, hi, rng,
          depth: int = 3, tries: int = 24) -> list | None:
    """Vertices after ``a`` up to ``b`` of a path valid at ``step`` [rad]: the edge itself
    if it is, else a valid via point near its middle (normal, spread 0.1 of its length
    + 0.02 rad) with both halves mended, ``depth`` levels at most."""
    if _edge_valid(valid, a, b, step):
        return [b]
    if depth == 0:
        return None
    mid, spread = 0.5 * (a + b), 0.1 * float(np.linalg.norm(b - a)) + 0.02
    for _ in range(tries):
        c = np.clip(mid + rng.normal(0.0, spread, mid.shape), lo, hi)
        if not valid(c):
            continue
        left = _mend(valid, a, c, step, lo, hi, rng, depth - 1, tries)
        right = None if left is None else _mend(valid, c, b, step, lo, hi, rng,
                                                 depth - 1, tries)
        if right is not None:
            return left + right
    return None


def dense_path(valid: Callable[[np.ndarray], bool], path: np.ndarray, lower, upper, *,
               step: float = 0.002, time_limit: float = 1.0,
               seed: int = 0) -> np.ndarray | None:
    """``path`` (K, m) [rad] with every edge valid at joint steps of at most ``step`` [rad]
    (joint-space norm): an edge with an invalid sample is mended through via points near
    its middle (:func:`_mend`), else replaced by an RRT-Connect path between its ends
    (:func:`rrt_connect`, edges checked at ``step``, within ``time_limit`` [s]), itself
    checked so; None when an edge cannot be mended.

    OMPL checks an edge at a fraction of the whole space's extent (0.005 of it: 0.05 rad
    for one Baxter arm, about 5 cm at the fingertips), so a path it calls valid can graze
    an obstacle between its checks: on MotionBenchMaker's Baxter shelves 7 of 10 such
    paths touched the shelf (0.3-0.8 mm) at 10x MuJoCo samples.
    """
    path = np.asarray(path, float)
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    fine = float(step) / float(np.linalg.norm(hi - lo))
    rng = np.random.default_rng(seed)
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        mended = _mend(valid, a, b, step, lo, hi, rng)
        if mended is None:
            sub = rrt_connect(valid, lo, hi, a, b, time_limit=time_limit, seed=seed,
                              resolution=fine)
            if sub is None or not all(_edge_valid(valid, c, d, step)
                                      for c, d in zip(sub[:-1], sub[1:])):
                return None
            mended = list(sub[1:])
        out.extend(mended)
    return np.array(out)


def fewer_vertices(valid: Callable[[np.ndarray], bool], path: np.ndarray,
                   step: float) -> np.ndarray:
    """``path`` (K, m) [rad] without the vertices it can skip: in one pass, vertex k is
    dropped when the edge from the last kept vertex to vertex k + 1 is valid at joint
    steps of ``step`` [rad] (so a path valid at ``step`` stays so). The mending adds via
    points; a CHOMP start keeps at most ``n`` of them (:func:`path_waypoints` spaces its
    points by length where there are more, and cuts corners: on a MotionBenchMaker Baxter
    problem a path of 35 vertices at 24 waypoints went 69 mm into the shelf)."""
    path = np.asarray(path, float)
    out = [path[0]]
    for k in range(1, len(path) - 1):
        if not _edge_valid(valid, out[-1], path[k + 1], step):
            out.append(path[k])
    out.append(path[-1])
    return np.array(out)


def _mended(valid, path, lo, hi, step, time_limit, seed) -> np.ndarray:
    """``path`` made valid at ``step`` (:func:`dense_path`) with the vertices it can skip
    dropped (:func:`fewer_vertices`) where it can be, else as OMPL gave it: still a CHOMP
    start (the meshes judge the result at 10x)."""
    if not step:
        return path
    mended = dense_path(valid, path, lo, hi, step=step, time_limit=time_limit, seed=seed)
    return path if mended is None else fewer_vertices(valid, mended, step)


def arm_by_arm(valid_for: Callable[[int, np.ndarray], Callable[[np.ndarray], bool]],
               blocks: list, lower, upper, q_start, q_goal, *, time_limit: float = 1.0,
               seed: int = 0, resolution: float = 0.005,
               step: float | None = 0.002, attempts: int = 3,
               step_range: float = STEP_RANGE) -> np.ndarray | None:
    """A joint path (K, m) [rad] of several arms moved one at a time (prioritized
    planning): each arm's RRT-Connect path (:func:`rrt_connect`, shortcut) with the arms
    moved before it at their goals and the others at their starts, first in the given
    order, then in the reverse one, ``attempts`` times (OMPL's seed ``seed``, ``seed``
    + 1, ...); None when none finds every arm's path.

    Args:
      valid_for: ``(i, q)`` -> the state validity of arm ``i``'s joints alone, (m_i,)
        [rad] -> bool, with the other joints at ``q`` (m,) [rad].
      blocks: each arm's joint columns (index arrays into the m joints).
      lower, upper, q_start, q_goal: (m,) joint bounds and ends [rad].
      time_limit: each arm's RRT-Connect budget [s].
      seed: OMPL's random seed.
      resolution: edge checking step, a fraction of each arm's joint-space extent
        (:func:`rrt_connect`).
      step: each arm's path is then made valid at joint steps of this size [rad]
        where :func:`dense_path` can (else kept as OMPL gave it); None: OMPL's own
        check only.
      attempts: how many times both orders are tried.
      step_range: RRT-Connect's longest edge [rad] (:data:`STEP_RANGE`).

    On MotionBenchMaker's Baxter both-arm shelves (14 joints, MuJoCo on the meshes) one
    RRT-Connect over all 14 joints found 1 path in 9 problems at 5 s; arm by arm (one
    attempt, no mending), 10 of 12 at 2 s an arm (one of the other two has its goal in
    contact on the meshes).
    """
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    qa, qb = np.asarray(q_start, float), np.asarray(q_goal, float)
    orders = (list(range(len(blocks))), list(range(len(blocks)))[::-1])
    for attempt in range(int(attempts)):
        for order in orders:
            path = _in_order(valid_for, blocks, order, lo, hi, qa, qb, time_limit,
                             seed + attempt, resolution, step, step_range)
            if path is not None:
                return path
    return None


def _in_order(valid_for, blocks, order, lo, hi, qa, qb, time_limit, seed, resolution,
              step, step_range) -> np.ndarray | None:
    """:func:`arm_by_arm`'s path with the arms moved in ``order`` (None: one not found)."""
    q, pieces = qa.copy(), [qa[None]]
    for i in order:
        cols = np.asarray(blocks[i])
        valid = valid_for(i, q.copy())
        if not (valid(qa[cols]) and valid(qb[cols])):
            return None
        p = rrt_connect(valid, lo[cols], hi[cols], qa[cols], qb[cols],
                        time_limit=time_limit, seed=seed, resolution=resolution,
                        step_range=step_range)
        if p is None:
            return None
        p = _mended(valid, p, lo[cols], hi[cols], step, time_limit, seed)
        seg = np.repeat(q[None], len(p), axis=0)
        seg[:, cols] = p
        pieces.append(seg[1:])
        q = seg[-1].copy()
    return np.vstack(pieces)


def path_waypoints(path: np.ndarray, n: int) -> np.ndarray:
    """``n`` interior waypoints (n, m) on a piecewise-linear joint path (K, m) [rad], the
    ends excluded (CHOMP keeps them fixed): its K - 2 interior vertices and, on each of
    its segments, points spaced evenly, as many as its share of the path's joint-space
    length gives (largest remainders). Keeping the vertices keeps the polyline OMPL
    checked: points equally spaced by length alone cut its corners, and on
    MotionBenchMaker's cage problems such cut paths touched the bars at 10x. With more
    interior vertices than ``n``: equally spaced by length."""
    path = np.asarray(path, float)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    inner = len(path) - 2
    if inner > n or s[-1] <= 0.0:
        t = np.linspace(0.0, s[-1], n + 2)[1:-1]
    else:
        share = (n - inner) * seg / s[-1]
        extra = np.floor(share).astype(int)
        left = (n - inner) - int(extra.sum())
        extra[np.argsort(-(share - extra), kind="stable")[:left]] += 1
        t = np.concatenate([s[k] + seg[k] * np.arange(1, c + 1) / (c + 1)
                            if c else np.zeros(0) for k, c in enumerate(extra)]
                           + [s[1:-1]])
        t = np.sort(t)
    return np.stack([np.interp(t, s, path[:, j]) for j in range(path.shape[1])], axis=1)


@jax.jit
def _state_clearance(problem, q):
    return jnp.min(_functional.body_clearance(problem, q[None]))


def sphere_validity(problem, margin: float = 0.0) -> Callable[[np.ndarray], bool]:
    """State validity on the planner's sphere model: every sphere of ``problem`` (a
    :class:`chompjax.functional.MotionProblem`) clears the scene, the fixed bodies and
    its self pairs (``self_pairs``, ``self_blocks``: several arms' self and arm-arm
    pairs too) by more than ``margin`` [m]."""
    clear = functools.partial(_state_clearance, problem)
    return lambda q: bool(clear(jnp.asarray(q)) > margin)


def ompl_start(valid: Callable[[np.ndarray], bool], chain, q_start, q_goal, n: int, *,
               time_limit: float = 1.0, seed: int = 0, step: float | None = 0.002,
               step_range: float = ONE_ARM_RANGE) -> np.ndarray | None:
    """A CHOMP start (n, m) [rad]: an RRT-Connect path from ``q_start`` to ``q_goal`` within
    ``chain``'s joint limits (continuous joints bounded to [-pi, pi]) under the state
    validity ``valid`` (:func:`chompjax.verify.state_validity` on the meshes, or
    :func:`sphere_validity`), edges at most ``step_range`` [rad] long, made valid at joint
    steps of ``step`` [rad] where :func:`dense_path` can (None: OMPL's check only), at
    ``n`` interior waypoints (:func:`path_waypoints`); None when OMPL finds no path in
    ``time_limit`` [s].

    The defaults, measured on the 6 MotionBenchMaker Panda cage problems plan_motion
    failed with OMPL's default range and no mending (3 seeds each, 1 s, paths found /
    clear on the meshes at 10x at 24 waypoints): OMPL's range 9 / 7 (mended 8 / 8); 0.25
    rad 16 / 9 (mended 16 / 16); 0.5 rad 17 / 11 (mended 18 / 18)."""
    lo, hi = joint_box(chain)
    path = rrt_connect(valid, lo, hi, q_start, q_goal, time_limit=time_limit, seed=seed,
                       step_range=step_range)
    if path is None:
        return None
    return path_waypoints(_mended(valid, path, lo, hi, step, time_limit, seed), n)
