"""Key poses of Algorithm 1 (sec. 4.1): the candidate grid of a step (alpha, D and the
catch phase's descent), its order, the fall-back, and the search that filters the
candidates (reach, clearance, sides, the catch rules, the strain limit) and orders the
feasible ones (``task.key_pose``).

Cylinder frame, metres. :class:`KeyPoseSearch` holds the :class:`chompjax.task.Planner`
methods of the search; the choices where the paper is ambiguous are listed in
:mod:`chompjax.task`'s docstring.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from chompjax import ring_energy as re
from chompjax.catch import Z_TOL, chord_axis_distance, ring_caught
from chompjax.scenario import TaskParams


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


#: ``task.key_pose = "wall"``: the advances [fraction of dX to dX_max] and the gaps [m]
#: beyond the least distance off the wall of its key poses (:func:`wall_candidates`)
WALL_ADVANCES = np.linspace(0.0, 1.0, 5)
WALL_GAPS = np.array([0.001, 0.003, 0.006, 0.010, 0.015])


#: ``task.key_pose = "wall"``: the least advance of a wall key pose is dX, or this
#: fraction of the cylinder radius where that is less (:func:`wall_least_advance`)
WALL_LEAST_ADVANCE_R = 0.4


def wall_least_advance(R: float, task: TaskParams) -> float:
    """The least advance [m] of a wall key pose: dX, at most :data:`WALL_LEAST_ADVANCE_R`
    R (not in the paper). Baxter's dX of 30 mm is a third of the way round a 29 mm
    cylinder's side a step, and the eyelets then stand apart on the wall once s_out is
    off the top face. Measured (bench_scenarios --grasp sliding, 30 draws, with
    ``task.wall_lift_x`` 0.25): median peak 2.2x the taut-loop minimum either way, 29
    of 30 inserted in physics against 28 (draw 23, Baxter, R 29 mm: 11.7 % against 14.7
    %; with wall_lift_x 0.5, 26 of 30: the lifted walk, finer, pulled the back of the
    ring over the rim; docs/validation.md)."""
    return min(task.dX, WALL_LEAST_ADVANCE_R * R)


def wall_y(x, R: float, bar_clear: float, g_w: float, y_min: float):
    """The least |y| [m] of a grasp point at ``x`` [m] whose cross-bar (``g_w`` [m] along
    x, centred on it) stays ``R + bar_clear`` [m] from the cylinder axis, and at least
    ``y_min`` [m] (the two bars side by side): the bar tangent to that circle beside the
    cylinder, its nearer end on it ahead of (or behind) it."""
    x = np.asarray(x, float)
    near = np.clip(0.0, x - 0.5 * g_w, x + 0.5 * g_w)
    rho = R + bar_clear
    return np.maximum(np.sqrt(np.maximum(rho * rho - near * near, 0.0)), y_min)


def wall_candidates(p_move, p_other, R: float, bar_clear: float, g_w: float,
                    y_min: float, task: TaskParams):
    """Key poses along the cylinder wall once the ring is caught (``task.key_pose =
    "wall"``, not in the paper): the moving grasp point advanced by
    :func:`wall_least_advance` to dX_max (:data:`WALL_ADVANCES`; to 3 dX where dX_max is
    unlimited) and put :data:`WALL_GAPS` beyond :func:`wall_y` on its own side, at
    :func:`wall_heights` (dz below the other grasp point but not below z_min: Algorithm 1
    steps past z_min by up to dz, and the eyelets' depth adds to s_out's drape over the
    top face before it slips off the front). (K, 3) points [m] and their D [m] (the
    distance to the other grasp point) and alpha [rad] (its direction off the y axis), as
    :func:`key_pose_candidates`.

    Algorithm 1 keeps the grippers D >= d_ring apart beside the cylinder, so a sliding
    grasp's eyelets pass the sides well off the wall, and the taut loop through them
    (the ring's stretch) grows with that distance.

    With ``task.wall_lift`` > 0 the key poses behind x = ``task.wall_lift_x`` R are that
    far above the top face and those ahead of it at z_min (:func:`wall_heights`)."""
    sgn = np.sign(p_move[1]) or 1.0
    hi = task.dX_max if np.isfinite(task.dX_max) else 3.0 * task.dX
    lo = wall_least_advance(R, task)
    x = p_move[0] + lo + WALL_ADVANCES * (hi - lo)
    X, G = np.meshgrid(x, WALL_GAPS, indexing="ij")
    X, G = X.ravel(), G.ravel()
    y = sgn * (wall_y(X, R, bar_clear, g_w, y_min) + G)
    pts = np.column_stack([X, y, wall_heights(X, p_other[2], R, task)])
    d = pts - np.asarray(p_other, float)
    return pts, np.linalg.norm(d, axis=1), np.arctan2(d[:, 0], np.abs(d[:, 1]))


#: ``task.key_pose = "wall"``: how many key poses that end the assembly
#: (:func:`ending_candidates`) join each wall grid
N_ENDING = 8


def loop_through(a, b, r: float) -> np.ndarray:
    """Perimeter [m] of the convex hull of the circle of radius ``r`` about the origin and
    the points ``a`` (y > 0 side) and ``b`` (..., 2) [m] whose segment clears the circle
    in front of it: the segment, the tangent from each point and the arc behind (the taut
    loop through two eyelets at the ending of sec. 4.2)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ra, rb = np.hypot(a[..., 0], a[..., 1]), np.hypot(b[..., 0], b[..., 1])
    fa = np.arctan2(a[..., 1], a[..., 0]) + np.arccos(np.minimum(r / ra, 1.0))
    fb = np.arctan2(b[..., 1], b[..., 0]) - np.arccos(np.minimum(r / rb, 1.0))
    arc = r * np.mod(fb - fa, 2 * np.pi)
    tan = np.sqrt(np.maximum(ra * ra - r * r, 0.0)) + np.sqrt(np.maximum(rb * rb - r * r, 0.0))
    return tan + arc + np.linalg.norm(a - b, axis=-1)


def ending_candidates(p_move, e_other, R: float, r_loop: float, bar_clear: float,
                      g_w: float, at: float, y_min: float, z: float, adv_max: float,
                      n: int = N_ENDING, grid: int = 41):
    """Key poses of the moving grasp point that end the assembly (sec. 4.2 on the eyelets'
    chord, ``task.ending = "eyelets"``) with the least loop: its eyelet (``at`` of the way
    along its cross-bar, ``g_w`` [m] along x centred on the grasp point) where the chord
    to the other eyelet ``e_other`` (3,) clears the cylinder's disk (radius ``R``, by 0.5
    mm) and its bar stays ``R + bar_clear`` off the axis, at most ``adv_max`` [m] ahead
    of ``p_move``, the ``n`` of the least taut loop round the ring's circle ``r_loop``
    (:func:`loop_through`) on a ``grid`` x ``grid`` search, at height ``z`` [m]. Returns
    ((n, 3) points [m], (n,) bool: found; the rest repeat the first). Not in the paper:
    Algorithm 1's least advance dX carries the last gripper past the front (bench_scenarios
    draw 27, Baxter, R 53 mm, dX 30 mm: its eyelet 21 mm off the front wall, the loop
    through it 13.8 % against the ring's 6.5 % on the cylinder alone)."""
    sgn = np.sign(p_move[1]) or 1.0
    off = (at - 0.5) * g_w                     # the eyelet's x from the grasp point's
    X, Y = np.meshgrid(np.linspace(p_move[0] + 1e-3, p_move[0] + adv_max, grid),
                       np.linspace(y_min, R + bar_clear + 0.03, grid), indexing="ij")
    X, Y = X.ravel(), sgn * Y.ravel()
    near = np.clip(0.0, X - 0.5 * g_w, X + 0.5 * g_w)
    e = np.column_stack([X + off, Y])
    eo = np.broadcast_to(np.asarray(e_other, float)[:2], e.shape)
    ok = (np.hypot(near, Y) >= R + bar_clear) & (X > 0.0) & (
        chord_axis_distance(e, eo)[0] >= R + 5e-4) & (e_other[0] > -off)
    a, b = (eo, e) if sgn < 0 else (e, eo)
    per = np.where(ok, loop_through(a, b, r_loop), np.inf)
    k = np.argsort(per, kind="stable")[:n]
    found = np.isfinite(per[k])
    k = np.where(found, k, k[0])
    return np.column_stack([X[k], Y[k], np.full(n, z)]), found


def wall_heights(x, z_other: float, R: float, task: TaskParams) -> np.ndarray:
    """Heights [m] (above the top face) of wall key poses at ``x`` [m]: dz below the
    other grasp point's ``z_other`` but not below z_min; with ``task.wall_lift`` > 0,
    ``wall_lift`` above the top face behind x = ``task.wall_lift_x`` R and z_min ahead.

    The lift (not in the paper) takes up s_in's slack with the eyelets above the top
    face: caught, the slack ring hangs behind the cylinder (pr2-paper: 73 mm below the
    top), and where it first meets the back wall friction keeps it, so the loop ends
    tilted, its back 29 mm below the eyelets' 5 mm (the replay's friction 0.6 / 0.3 /
    0.1: peak 5.0 / 4.2 / 3.4 %). Lifted 4 mm behind x = R / 2 its back meets the wall
    19 mm down and the peak is 3.95 % (8 mm: 4.13 %; behind 0.7 R: 3.91 %; the eyelets
    at -3 mm instead of -5 throughout: 4.94 %; at -25 mm ahead of 0.8 R: 7.5 %;
    docs/validation.md, "Taking up the slack above the top face")."""
    x = np.asarray(x, float)
    z = np.full_like(x, max(z_other - task.dz, task.z_min))
    if task.wall_lift > 0.0:
        z = np.where(x < task.wall_lift_x * R, task.wall_lift, task.z_min)
    return z


def _grid_size(d_ring: float, task: TaskParams) -> int:
    """How many candidates one of Algorithm 1's grids has (:func:`key_pose_candidates`
    with :func:`_D_grids`' D values)."""
    n_alpha = len(np.arange(0.0, np.pi / 2 + 1e-9, task.d_alpha))
    return len(_D_grids(d_ring, task)[0]) * n_alpha


def _padded(grid: tuple, k: int) -> tuple:
    """A wall grid (points, D, alpha, valid, least advance) padded to ``k`` candidates
    with invalid copies of its first: the IK and clearance programs compiled for
    Algorithm 1's grids serve it (pr2-paper from an empty cache: 22 exported programs
    against 26; the first plan's planning 110.2 s against 137.1 s, bench_plan.py)."""
    pts, Ds, als, valid, adv = grid
    extra = max(k - len(pts), 0)
    rep = lambda a: np.concatenate([a, np.repeat(a[:1], extra, 0)])
    return (rep(pts), rep(Ds), rep(als), np.concatenate([valid, np.zeros(extra, bool)]),
            rep(adv))


def _bucket(k: int, least: int = 8) -> int:
    """The power of two >= ``k`` (and >= ``least``): batches padded to it share programs."""
    return max(least, 1 << max(int(k) - 1, 0).bit_length())


def key_pose_fallback(p_move, task: TaskParams) -> np.ndarray:
    """Algorithm 1 lines 20-21: a small move ahead (dx) and outward (dy)."""
    sgn = np.sign(p_move[1]) or 1.0
    return np.array([p_move[0] + task.dx, p_move[1] + sgn * task.dy, p_move[2]])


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


class KeyPoseSearch:
    """The key-pose search of :class:`chompjax.task.Planner` (a mixin: it reads the
    planner's scenario ``sc``, cylinder ``cyl``, ring and robot, and calls its IK and
    clearance methods)."""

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
        # "wall": Algorithm 1's order until caught, then the wall grid's least stretched
        by_stretch = task.key_pose == "least_stretch" or (task.key_pose == "wall" and caught)
        if by_stretch and len(order) > 1:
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
        if caught and task.key_pose == "wall":
            pts, Ds, als, valid, adv_min = _padded(self.wall_grid(arm, q, p_move, p_other),
                                                   _grid_size(self.d_ring, task))
            ok, qs = self._filter(arm, q, np.vstack([pts, fb]), valid, p_move, caught,
                                  adv_min)
            return [(pts, Ds, als, ok[:-1], qs[:-1])], bool(ok[-1]), qs[-1]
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

    def wall_grid(self, arm: str, q: dict, p_move, p_other):
        """:func:`wall_candidates` for this scenario (each cross-bar the holder's radius +
        ``task.clearance`` off the wall, the two bars that far apart), and with
        ``task.ending = "eyelets"`` the :data:`N_ENDING` key poses that end the assembly
        (:func:`ending_candidates`, any advance up to dX_max). Returns points (K, 3), D
        (K,), alpha (K,), valid (K,) and each one's least advance (K,) [m]."""
        task, h = self.sc.task, self.sc.holder
        r, w = (float(h.radius), float(h.width)) if h is not None else (0.0, float(self.ring.g_w))
        R, bar = float(self.cyl.radius), r + task.clearance
        pts, Ds, als = wall_candidates(p_move, p_other, R, bar, w, r + 0.5 * task.clearance,
                                       task)
        valid = np.ones(len(pts), bool)
        adv_min = np.full(len(pts), wall_least_advance(R, task))
        if task.ending == "eyelets":
            other = "right" if arm == "left" else "left"
            at = float(self.ring.eyelet_at)
            e_o = re.eyelet_point(*self.grasp_points_cyl(other, q[other]), at)
            hi = task.dX_max if np.isfinite(task.dX_max) else 3.0 * task.dX
            end, found = ending_candidates(
                p_move, e_o, R, R + 0.5 * float(self.ring.thickness), bar, w, at,
                r + 0.5 * task.clearance, float(wall_heights(R, p_other[2], R, task)), hi)
            d = end - np.asarray(p_other, float)
            pts = np.vstack([pts, end])
            Ds = np.concatenate([Ds, np.linalg.norm(d, axis=1)])
            als = np.concatenate([als, np.arctan2(d[:, 0], np.abs(d[:, 1]))])
            valid = np.concatenate([valid, found])
            adv_min = np.concatenate([adv_min, np.zeros(len(end))])
        return pts, Ds, als, valid, adv_min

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

    def _filter(self, arm: str, q: dict, pts, D_ok, p_move, caught: bool, adv_min=None):
        """The feasible candidates of a key-pose search (``pts`` (K, 3) with the fall-back
        last; ``D_ok`` (K - 1,): D at least the step's initial D; ``p_move`` the moving
        grasp point; ``caught``: the advance rule instead of the catch rules, each
        candidate at least ``adv_min`` (K - 1,) [m] ahead, default dX): (ok (K,) bool,
        IK solutions (K, 7)); the counts per filter in ``self.search_counts``."""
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
            lo = np.append(np.full(len(pts) - 1, task.dX) if adv_min is None else adv_min,
                           0.0)
            ahead = (adv >= lo - 1e-12) & (adv > 0.0) & (adv <= task.dX_max)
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
        # padded to one of Algorithm 1's grids (or a power of two beyond it): one compiled
        # shape however many candidates remain (pr2-paper: one program, not 32's and 64's)
        n = _grid_size(self.d_ring, self.sc.task)
        g = [np.concatenate([a, np.repeat(a[-1:], (n if k <= n else _bucket(k)) - k, 0)])
             for a in g]
        return np.asarray(re.ring_deformation(*(jnp.asarray(a) for a in g), self.ring,
                                              self.cyl.radius, self.cyl.height, state=st,
                                              model=self.sc.task.ring_model))[:k]
