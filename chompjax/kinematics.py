"""Forward kinematics, collision spheres and inverse kinematics of dual-arm robots, in JAX.

The URDF is parsed by MuJoCo's URDF compiler (an established parser, the same one
that MuJoCo simulations of the robot use); the kinematic chain of each arm is read
from the compiled ``MjModel`` into constant arrays (:class:`ArmChain`), and forward
kinematics is a pure JAX function of those arrays and the joint vector.

Units: metres, radians. All positions are in one world frame: the robot's root link.

Example::

    robot = chompjax.load_robot("pr2")
    p, R = robot.fk("left", robot.home("left"))      # (3,), (3, 3)
    centres, radii = robot.spheres("left", q)        # (..., S, 3), (S,)
    sol = robot.ik("left", p, R)                     # IKResult
"""

from __future__ import annotations

import dataclasses
import functools
import os
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from chompjax import robots as _robots
from chompjax import spheres as _spheres
from chompjax.exported import exported_jit

HINGE, SLIDE, FIXED = 0, 1, 2


# --------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------
@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["base_rot", "base_pos", "rot0", "pos0", "axis", "jpos", "lower", "upper",
                 "sphere_centres", "sphere_radii"],
    meta_fields=["jtype", "qidx", "sphere_link", "grasp_link", "parent"],
)
@dataclass(frozen=True)
class ArmChain:
    """Kinematic chain of one arm, from its base link to its grasp frame.

    Element ``e`` of the chain is one link (body) on the path; its frame is
    ``T_e = T_{e-1} @ [rot0_e | pos0_e] @ joint_e(q)``. Arrays are constants.

    Attributes:
      base_rot, base_pos: world pose of the base link (3, 3), (3,).
      rot0, pos0: fixed transform of each link from its parent (E, 3, 3), (E, 3).
      axis, jpos: joint axis and anchor in the link frame (E, 3).
      lower, upper: joint limits of the arm's movable joints (n,), +-inf if continuous.
      sphere_centres, sphere_radii: collision spheres in their link's frame (S, 3), (S,).
      jtype: HINGE/SLIDE/FIXED per element (static, like the fields below; names live
      in :class:`Robot`, so mirrored arms share one compiled function);
      qidx: index in q of each element's joint (-1 for fixed); sphere_link: element
      index of each sphere; grasp_link: element index of the grasp frame; parent: the
      element each element hangs from (-1: the base), empty for a serial chain (element
      e - 1): several arms planned as one chain (:func:`chompjax.motion.combined_chain`)
      branch from the base. IK and :func:`grasp_jacobian` assume a serial chain.
    """

    base_rot: jax.Array
    base_pos: jax.Array
    rot0: jax.Array
    pos0: jax.Array
    axis: jax.Array
    jpos: jax.Array
    lower: jax.Array
    upper: jax.Array
    sphere_centres: jax.Array
    sphere_radii: jax.Array
    jtype: tuple = field(default=())
    qidx: tuple = field(default=())
    sphere_link: tuple = field(default=())
    grasp_link: int = -1
    parent: tuple = field(default=())

    @property
    def n_joints(self) -> int:
        return sum(1 for t in self.jtype if t != FIXED)


class IKResult(NamedTuple):
    """Inverse kinematics result for a batch of targets.

    Attributes:
      q: joint solutions (..., n) [rad].
      success: bool (...,): within the position and orientation tolerances.
      pos_error: position residual (...,) [m].
      rot_error: orientation residual (...,) [rad] (0 in position-only mode).
      iterations: iterations the batch ran (scalar; all targets iterate together).
    """

    q: jax.Array
    success: jax.Array
    pos_error: jax.Array
    rot_error: jax.Array
    iterations: jax.Array = None


# --------------------------------------------------------------------------------------
# Pure kinematics functions
# --------------------------------------------------------------------------------------
def _link_constants(chain: ArmChain, dt) -> list[tuple[int, jax.Array]]:
    """Per chain element, the 4 x 4k blocks ``C`` of its local transform
    ``L(a) = C_0 + sin(a) C_1 + (1 - cos(a)) C_2`` (hinge, Rodrigues about the axis through
    the anchor), ``C_0 + a C_1`` (slide) or ``C_0`` (fixed), as one (4, 4k) matrix so that
    ``T @ C`` is a single plain GEMM for the whole batch. Traced (chain leaves may be)."""
    bottom = jnp.asarray([[0.0, 0.0, 0.0, 1.0]], dt)
    zero_row = jnp.zeros((1, 4), dt)

    def homog(r, p, last):
        return jnp.concatenate([jnp.concatenate([r, p[:, None]], axis=1), last], axis=0)

    out = []
    for e, t in enumerate(chain.jtype):
        rot0, pos0 = chain.rot0[e].astype(dt), chain.pos0[e].astype(dt)
        a, anchor = chain.axis[e].astype(dt), chain.jpos[e].astype(dt)
        c0 = homog(rot0, pos0, bottom)
        if t == HINGE:
            z = jnp.zeros((), dt)
            k = jnp.stack([jnp.stack([z, -a[2], a[1]]), jnp.stack([a[2], z, -a[0]]),
                           jnp.stack([-a[1], a[0], z])])
            rk = rot0 @ k
            rkk = rk @ k
            # rotation about the axis through the anchor: p -> anchor + R_j (p - anchor)
            c = jnp.concatenate([c0, homog(rk, -rk @ anchor, zero_row),
                                 homog(rkk, -rkk @ anchor, zero_row)], axis=1)
        elif t == SLIDE:
            c = jnp.concatenate([c0, homog(jnp.zeros((3, 3), dt), rot0 @ a, zero_row)], axis=1)
        else:
            c = c0
        out.append((t, c))
    return out


def link_transforms(chain: ArmChain, q: jax.Array) -> list[jax.Array]:
    """World transforms ``[R | p]`` (..., 3, 4) of every chain link, as a list of E arrays.

    The chain is unrolled (its length is static): each link is one GEMM of the batch of
    parent transforms with the link's constant blocks (:func:`_link_constants`) followed
    by one fused elementwise combination with sin/cos of its joint angle, so the work is
    a handful of large kernels whatever the batch shape (no scan, no 3 x 3 batched
    products).
    """
    dt = q.dtype
    batch = q.shape[:-1]
    qf = q.reshape((-1, q.shape[-1]))
    base = jnp.concatenate([chain.base_rot.astype(dt), chain.base_pos.astype(dt)[:, None]], 1)
    t = jnp.broadcast_to(base, (qf.shape[0], 3, 4))
    base_t, out = t, []
    for e, (jt, c) in enumerate(_link_constants(chain, dt)):
        if chain.parent:  # a branched chain: from the base or from the parent element
            t = base_t if chain.parent[e] < 0 else out[chain.parent[e]]
        g = t @ c                                                   # (N, 3, 4k)
        if jt == HINGE:
            a = qf[:, chain.qidx[e], None, None]
            t = g[..., :4] + jnp.sin(a) * g[..., 4:8] + (1.0 - jnp.cos(a)) * g[..., 8:]
        elif jt == SLIDE:
            t = g[..., :4] + qf[:, chain.qidx[e], None, None] * g[..., 4:]
        else:
            t = g
        out.append(t)
    return [x.reshape(batch + (3, 4)) for x in out]


def link_frames(chain: ArmChain, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World frames of every link of the arm chain (forward kinematics).

    Each link applies its fixed transform from the parent and then its joint motion
    (hinge: rotation about the axis through the anchor; slide: translation); see
    :func:`link_transforms`.

    Args:
      chain: the arm.
      q: joint angles (..., n) [rad] (prismatic joints in m).

    Returns:
      rotations (..., E, 3, 3) and positions (..., E, 3) [m] of the E chain links.
    """
    f = jnp.stack(link_transforms(chain, q), axis=-3)                # (..., E, 3, 4)
    return f[..., :3], f[..., 3]


def kinematic_chain(chain: ArmChain) -> ArmChain:
    """``chain`` without its collision spheres (no sphere arrays, no ``sphere_link``):
    all that forward and inverse kinematics read. Arms of one kinematic structure whose
    sphere fits differ (Baxter's left and right) then share one compiled program
    (:meth:`Robot.ik` and :meth:`Robot.fk` use it, kept per robot)."""
    if not chain.sphere_link and chain.sphere_centres.shape[0] == 0:
        return chain
    return dataclasses.replace(chain, sphere_centres=chain.sphere_centres[:0],
                               sphere_radii=chain.sphere_radii[:0], sphere_link=())


@exported_jit(name="grasp_frame")
def grasp_frame(chain: ArmChain, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Position (..., 3) [m] and rotation (..., 3, 3) of the grasp frame (jitted: task-level
    callers get one compiled call, not a dispatch per op of the unrolled chain)."""
    t = link_transforms(chain, q)[chain.grasp_link]
    return t[..., 3], t[..., :3]


@jax.jit
def sphere_centres(chain: ArmChain, q: jax.Array) -> jax.Array:
    """World centres (..., S, 3) [m] of the arm's collision spheres (jitted)."""
    return jnp.stack(sphere_centres_xyz(chain, link_transforms(chain, q)), axis=-1)


def sphere_centres_xyz(chain: ArmChain, transforms: list[jax.Array]) -> tuple:
    """Sphere centres ``x_s = R_link(s) c_s + p_link(s)`` as three component arrays
    (x, y, z), each (..., S) [m], from the link transforms of :func:`link_transforms`.

    Component arrays ("structure of arrays") keep the sphere axis innermost, so the
    signed distances and costs downstream vectorise over spheres instead of working on
    length-3 vectors. Each group of spheres (:func:`_sphere_groups`: a link with many
    spheres, or a run of links with few) is one GEMM of its links' stacked transforms
    ``(..., 3, 4 L) @ W (4 L, S_g)``: no gather, hence no scatter in the reverse pass,
    and no multiplications by the zeros of a single sphere-by-link matrix.
    """
    dt = transforms[0].dtype
    parts = []
    for links, lo, hi in _sphere_groups(chain):
        f = jnp.concatenate([transforms[e] for e in links], axis=-1)     # (..., 3, 4 L)
        parts.append(f @ _sphere_matrix(chain, links, lo, hi, dt))       # (..., 3, S_g)
    x = parts[0] if len(parts) == 1 else jnp.concatenate(parts, axis=-1)
    return x[..., 0, :], x[..., 1, :], x[..., 2, :]


def _sphere_groups(chain: ArmChain, big: int = 16) -> list[tuple[list[int], int, int]]:
    """Contiguous sphere ranges ``[lo, hi)`` with the links they sit on: a link with at
    least ``big`` spheres forms its own group, consecutive links with fewer share one.
    Spheres are stored sorted by link (checked), so the groups keep the sphere order."""
    sl = [int(e) for e in chain.sphere_link]
    if any(b < a for a, b in zip(sl, sl[1:])):
        raise ValueError("collision spheres must be sorted by link")
    runs = []                                               # (link, lo, hi)
    for i, e in enumerate(sl):
        if runs and runs[-1][0] == e:
            runs[-1][2] = i + 1
        else:
            runs.append([e, i, i + 1])
    groups = []
    for e, lo, hi in runs:
        small = hi - lo < big
        if groups and small and groups[-1][3]:
            groups[-1][0].append(e)
            groups[-1][2] = hi
        else:
            groups.append([[e], lo, hi, small])
    return [(g[0], g[1], g[2]) for g in groups]


def _sphere_matrix(chain: ArmChain, links: list[int], lo: int, hi: int, dtype) -> jax.Array:
    """W (4 L, S_g) for spheres lo..hi-1: ``W[4 j + k, s] = [link(s) = links[j]] (c_s, 1)_k``."""
    pos = {e: j for j, e in enumerate(links)}
    onehot = np.eye(len(links))[[pos[int(e)] for e in chain.sphere_link[lo:hi]]]  # (S_g, L)
    c = chain.sphere_centres[lo:hi].astype(dtype)
    c1 = jnp.concatenate([c, jnp.ones(c.shape[:-1] + (1,), dtype)], axis=-1)       # (S_g, 4)
    w = jnp.asarray(onehot, dtype)[:, :, None] * c1[:, None, :]                    # (S_g, L, 4)
    return w.reshape(c.shape[0], -1).T


def rotation_angle(r_target: jax.Array, r: jax.Array) -> jax.Array:
    """Angle (...,) [rad] of the rotation between two rotation matrices."""
    e = jnp.einsum("...ij,...kj->...ik", r_target, r)
    c = jnp.clip((jnp.trace(e, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    return jnp.arccos(c)


def rotation_log(r: jax.Array) -> jax.Array:
    """Rotation vector (..., 3) [rad] of rotation matrices (..., 3, 3): ``theta * axis``.

    NaN-free: ``theta / sin(theta)`` is taken as 1 at the identity; at exactly a half
    turn (where ``R - R^T`` vanishes and the axis is not determined by it) the result is
    0 with finite derivatives.
    """
    return _rotation_log_angle(r)[0]


def _rotation_log_angle(r):
    w = 0.5 * jnp.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                         r[..., 1, 0] - r[..., 0, 1]], axis=-1)
    s = jnp.sqrt(jnp.maximum(jnp.sum(w * w, axis=-1), 1e-300))
    c = 0.5 * (jnp.trace(r, axis1=-2, axis2=-1) - 1.0)
    theta = jnp.arctan2(s, c)
    return w * jnp.where(s > 1e-12, theta / s, 1.0)[..., None], theta


def _cholesky_solve(m: list, b: list) -> list:
    """Solve ``M x = b`` for a batch of small SPD systems held as lists of arrays
    (``m[i][j]`` and ``b[i]`` of shape (N,)): an unrolled Cholesky, elementwise over the
    batch (LAPACK on thousands of 6 x 6 matrices is ~5x slower on a CPU)."""
    k = len(b)
    low = [[None] * k for _ in range(k)]
    for j in range(k):
        d = jnp.sqrt(m[j][j] - sum(low[j][i] * low[j][i] for i in range(j)))
        inv = 1.0 / d
        low[j][j] = d
        for i in range(j + 1, k):
            low[i][j] = (m[i][j] - sum(low[i][t] * low[j][t] for t in range(j))) * inv
        # one column at a time: keeps XLA from fusing (and re-evaluating) the whole
        # recursion into every later element
        col = jax.lax.optimization_barrier([low[i][j] for i in range(j, k)])
        for i in range(j, k):
            low[i][j] = col[i - j]
    y = [None] * k
    for i in range(k):
        y[i] = (b[i] - sum(low[i][t] * y[t] for t in range(i))) / low[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum(low[t][i] * x[t] for t in range(i + 1, k))) / low[i][i]
    return x


def grasp_jacobian(chain: ArmChain, transforms: list[jax.Array]) -> jax.Array:
    """Geometric Jacobian (..., 6, n) of the grasp frame from the link transforms of
    :func:`link_transforms`: rows 0-2 linear velocity [m/rad], rows 3-5 angular velocity
    (world frame). Hinge e: ``(a_e x (p - o_e), a_e)`` with the world axis a_e through
    the world anchor o_e; slide: ``(a_e, 0)``."""
    p = transforms[chain.grasp_link][..., 3]
    cols = [None] * chain.n_joints
    for e, jt in enumerate(chain.jtype):
        if jt == FIXED:
            continue
        t = transforms[e]
        a = t[..., :3] @ chain.axis[e].astype(t.dtype)
        if jt == HINGE:
            o = t[..., :3] @ chain.jpos[e].astype(t.dtype) + t[..., 3]
            cols[chain.qidx[e]] = jnp.concatenate([jnp.cross(a, p - o), a], axis=-1)
        else:
            cols[chain.qidx[e]] = jnp.concatenate([a, jnp.zeros_like(a)], axis=-1)
    return jnp.stack(cols, axis=-1)


class _IK(NamedTuple):
    """The settings of one :func:`solve_ik` call (see there), with the chain's limits
    ``lo``, ``hi`` in the targets' dtype and ``k`` residual rows (3 or 6)."""

    chain: ArmChain
    full_pose: bool
    n_seeds: int
    damping: float
    rot_weight: float
    pos_tol: float
    rot_tol: float
    max_step: float
    patience: int
    lo: jax.Array
    hi: jax.Array

    @property
    def k(self) -> int:
        return 6 if self.full_pose else 3


def _ik_seeds(s: _IK, q_seed, key, batch):
    """``q_seed`` and ``n_seeds - 1`` uniform random in-limit starts per target, (..., S, n)
    [rad] (continuous joints drawn in [-pi, pi])."""
    lo_s = jnp.where(jnp.isfinite(s.lo), s.lo, -jnp.pi)
    hi_s = jnp.where(jnp.isfinite(s.hi), s.hi, jnp.pi)
    u = jax.random.uniform(key, batch + (s.n_seeds - 1, s.chain.n_joints), dtype=s.lo.dtype)
    return jnp.concatenate([q_seed[..., None, :], lo_s + u * (hi_s - lo_s)], axis=-2)


def _ik_evaluate(s: _IK, q, tp, tr):
    """Link transforms, residual e (N, k) (position [m], ``rot_weight`` x rotation vector
    [rad]), position error [m] and rotation angle [rad] at q (N, n)."""
    ts = link_transforms(s.chain, q)
    g = ts[s.chain.grasp_link]
    e_p = tp - g[..., 3]
    if s.full_pose:
        # the angle from atan2 (not |rotation vector|, which is 0 at a half turn)
        rv, ang = _rotation_log_angle(jnp.einsum("...ij,...kj->...ik", tr, g[..., :3]))
        e = jnp.concatenate([e_p, s.rot_weight * rv], axis=-1)
    else:
        e, ang = e_p, jnp.zeros(q.shape[:-1], q.dtype)
    return ts, e, jnp.sqrt(jnp.sum(e_p * e_p, axis=-1)), ang


def _ik_dls(s: _IK, rows: list, e):
    """Damped least squares ``dq = J^T (J J^T + lambda^2 I)^-1 e`` for the Jacobian's k
    ``rows`` (each (N, n)), ``lambda^2 = damping (1 + |e|^2)``, an unrolled Cholesky over
    the batch, scaled to at most ``max_step`` [rad] per joint (a trust region)."""
    k = s.k
    lam2 = s.damping * (1.0 + jnp.sum(e * e, axis=-1))
    m = [[jnp.sum(rows[i] * rows[j], axis=-1) + (lam2 if i == j else 0.0)
          for j in range(k)] for i in range(k)]
    y = _cholesky_solve(m, [e[:, i] for i in range(k)])
    dq = sum(yi[:, None] * ri for yi, ri in zip(y, rows))
    return dq * jnp.minimum(1.0, s.max_step / (jnp.max(jnp.abs(dq), axis=-1) + 1e-12))[:, None]


def _ik_step(s: _IK, q, ts, e):
    """One Gauss-Newton step within the limits: joints the step would push through a limit
    are held there and the step is re-solved with the others (an active set; plain
    clipping stalls at the limits), then clipped."""
    jac = grasp_jacobian(s.chain, ts)[:, :s.k]                          # (N, k, n)
    if s.full_pose:
        jac = jac * jnp.asarray([1.0] * 3 + [s.rot_weight] * 3, q.dtype)[:, None]
    rows = [jac[:, i] for i in range(s.k)]
    dq = _ik_dls(s, rows, e)
    free = ((q + dq >= s.lo) & (q + dq <= s.hi)).astype(q.dtype)
    dq = _ik_dls(s, [r * free for r in rows], e)
    return jnp.clip(q + dq, s.lo, s.hi)


def _ik_iterate(s: _IK, q, tp, tr, it0, it_max):
    """Iterate the starts q (M * S, n) from iteration ``it0`` until ``it_max``, or until
    every target has a start within tolerance or only stalled starts (no 1 % residual
    decrease in ``patience`` iterations: a local minimum or a limit). A start within
    tolerance stays put. Returns the iteration count, q and the within-tolerance mask."""
    m = q.shape[0] // s.n_seeds

    def cond(state):
        it, _, ok, _, stall = state
        done = ok | (stall >= s.patience)
        return (it < it_max) & ~jnp.all(jnp.any(ok.reshape((m, s.n_seeds)), axis=1)
                                        | jnp.all(done.reshape((m, s.n_seeds)), axis=1))

    def body(state):
        it, q, _, best, stall = state
        ts, e, pe, ang = _ik_evaluate(s, q, tp, tr)
        ok = (pe <= s.pos_tol) & (ang <= s.rot_tol) & jnp.all((q >= s.lo) & (q <= s.hi), -1)
        score = (pe / s.pos_tol + ang / s.rot_tol).astype(q.dtype)
        stall = jnp.where(score < 0.99 * best, 0, stall + 1)
        q = jnp.where(ok[:, None], q, _ik_step(s, q, ts, e))
        return it + 1, q, ok, jnp.minimum(best, score), stall

    n0 = q.shape[:1]
    state0 = (it0, q, jnp.zeros(n0, bool), jnp.full(n0, jnp.inf, q.dtype),
              jnp.zeros(n0, jnp.int32))
    it, q, ok, _, _ = jax.lax.while_loop(cond, body, state0)
    return it, q, ok


def _ik_two_phase(s: _IK, q0, tp, tr, n_t: int, iters: int):
    """Phase 1: every target, 6 iterations; phase 2: only the targets still unsolved,
    gathered into a batch of an eighth of the size (most targets converge in a few
    iterations, and the last few would keep the whole batch iterating), or all of them
    if more are left. Returns the iteration count and the starts (n_t * S, n)."""
    S, n = s.n_seeds, s.chain.n_joints
    phase1 = min(iters, 6)
    n_iter, qs, ok = _ik_iterate(s, q0, tp, tr, jnp.asarray(0), phase1)
    if iters <= phase1:
        return n_iter, qs
    if n_t < 16:
        return _ik_iterate(s, qs, tp, tr, n_iter, iters)[:2]
    cap = -(-n_t // 8)
    solved = jnp.any(ok.reshape((n_t, S)), axis=1)
    idx = jnp.argsort(solved, stable=True)[:cap]                      # unsolved first

    def compact(args):
        n0, qs = args
        q3 = qs.reshape((n_t, S, n))
        sub = lambda a: jnp.repeat(a.reshape((n_t, S) + a.shape[1:])[:, 0][idx], S, axis=0)
        it, qc, _ = _ik_iterate(s, q3[idx].reshape((-1, n)), sub(tp), sub(tr), n0, iters)
        return it, q3.at[idx].set(qc.reshape((cap, S, n))).reshape((-1, n))

    def full(args):
        return _ik_iterate(s, args[1], tp, tr, args[0], iters)[:2]

    return jax.lax.cond(jnp.sum(~solved) > cap, full, compact, (n_iter, qs))


def _ik_pick(s: _IK, qs, tp, tr, q_seed, n_t: int):
    """Per target, of the starts within tolerance the one nearest to ``q_seed`` (a caller
    who passes a seed wants the same IK branch), else the smallest residual. Continuous
    joints are wrapped to [-pi, pi] first, and a start that converged outside the limits
    is clipped into them (its then larger residual decides). Returns q (n_t, n), success,
    position error [m] and rotation error [rad]."""
    S, n = s.n_seeds, s.chain.n_joints
    lo, hi = s.lo, s.hi
    qs = jnp.where(jnp.isfinite(lo) | jnp.isfinite(hi), jnp.clip(qs, lo, hi),
                   jnp.arctan2(jnp.sin(qs), jnp.cos(qs)))
    _, _, pe, ang = _ik_evaluate(s, qs, tp, tr)
    qs, pe, ang = qs.reshape((n_t, S, n)), pe.reshape((n_t, S)), ang.reshape((n_t, S))
    ok_s = (pe <= s.pos_tol) & (ang <= s.rot_tol)
    near = jnp.sqrt(jnp.sum((qs - q_seed.reshape((n_t, 1, n))) ** 2, axis=-1))
    best = jnp.argmin(jnp.where(ok_s, near, 1e6 + pe / s.pos_tol + ang / s.rot_tol), axis=-1)
    take = lambda a: jnp.take_along_axis(a, best[:, None], axis=1)[:, 0]
    q = jnp.take_along_axis(qs, best[:, None, None], axis=1)[:, 0]
    pe, ang = take(pe), take(ang)
    return q, (pe <= s.pos_tol) & (ang <= s.rot_tol), pe, ang


@functools.partial(jax.jit, static_argnames=("full_pose", "iters", "n_seeds", "patience"))
def solve_ik(
    chain: ArmChain,
    target_pos: jax.Array,
    target_rot: jax.Array,
    q_seed: jax.Array,
    key: jax.Array,
    *,
    full_pose: bool,
    iters: int = 80,
    n_seeds: int = 8,
    damping: float = 1e-4,
    rot_weight: float = 0.5,
    pos_tol: float = 1e-3,
    rot_tol: float = np.deg2rad(1.0),
    max_step: float = 0.5,
    patience: int = 8,
) -> IKResult:
    """Batched damped-least-squares (Levenberg-Marquardt) IK within joint limits.

    For each target, ``n_seeds`` starts (``q_seed`` and ``n_seeds - 1`` uniform random
    in-limit configurations, :func:`_ik_seeds`) are iterated together, at most ``iters``
    times, stopping once every target has a start within tolerance (a start within
    tolerance stays put) or only stalled starts left (no 1 % residual decrease in
    ``patience`` iterations; :func:`_ik_iterate`). After 6 iterations the targets still
    unsolved (at most an eighth of them; all of them otherwise) are gathered into a
    smaller batch that iterates on alone (:func:`_ik_two_phase`).
    Each iteration: one forward kinematics pass gives the residual ``e`` (position error
    [m] and ``rot_weight`` x the rotation vector of ``R_t R^T`` [rad]) and the analytic
    geometric Jacobian J (:func:`grasp_jacobian`); the step is
    ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``lambda^2 = damping (1 + |e|^2)``
    (:func:`_ik_dls`), scaled to at most ``max_step`` rad per joint.
    Joint limits by an active set (:func:`_ik_step`): joints the step would push through
    a limit are held at it and the step is re-solved with the others, then clipped (plain
    clipping stalls Gauss-Newton at the limits: 94 % instead of 98 % of random Baxter
    targets solved in 8 iterations). Continuous joints are wrapped to [-pi, pi] at the
    end. Returned (:func:`_ik_pick`): of the starts within tolerance the one nearest to
    ``q_seed`` (joint-space distance), else the one with the smallest residual.

    Args:
      chain: the arm.
      target_pos: (..., 3) [m]; target_rot: (..., 3, 3) (ignored if not full_pose).
      q_seed: (..., n) [rad] start configuration(s), broadcast against the targets.
      key: PRNG key for the random seeds.
      full_pose: position and orientation (True) or position only (False).

    Returns:
      IKResult with leading shape of the targets.
    """
    dt = target_pos.dtype
    batch = target_pos.shape[:-1]
    n = chain.n_joints
    s = _IK(chain, full_pose, n_seeds, damping, rot_weight, pos_tol, rot_tol, max_step,
            patience, chain.lower.astype(dt), chain.upper.astype(dt))
    target_rot = jnp.broadcast_to(target_rot, batch + (3, 3)).astype(dt)
    q_seed = jnp.broadcast_to(q_seed, batch + (n,)).astype(dt)
    # targets x seeds flattened into one batch axis of N problems
    n_t = int(np.prod(batch, dtype=int))
    tp = jnp.repeat(target_pos.reshape((-1, 3)), n_seeds, axis=0)
    tr = jnp.repeat(target_rot.reshape((-1, 3, 3)), n_seeds, axis=0)
    q0 = _ik_seeds(s, q_seed, key, batch).reshape((-1, n))
    n_iter, qs = _ik_two_phase(s, q0, tp, tr, n_t, iters)
    q, ok, pe, ang = _ik_pick(s, qs, tp, tr, q_seed, n_t)
    return IKResult(q=q.reshape(batch + (n,)), success=ok.reshape(batch),
                    pos_error=pe.reshape(batch), rot_error=ang.reshape(batch),
                    iterations=n_iter)


# --------------------------------------------------------------------------------------
# Collision sphere fitting
# --------------------------------------------------------------------------------------
@exported_jit(name="solve_ik")
def _ik_program(chain, target_pos, target_rot, q_seed, key, pos_tol, rot_tol, *,
                full_pose: bool, iters: int, n_seeds: int) -> IKResult:
    """:func:`solve_ik` with the tolerances traced and the loop sizes static: the
    program :meth:`Robot.ik` runs, kept exported between runs (chompjax.exported)."""
    return solve_ik(chain, target_pos, target_rot, q_seed, key, full_pose=full_pose,
                    iters=iters, n_seeds=n_seeds, pos_tol=pos_tol, rot_tol=rot_tol)


def _quat_to_mat(quat) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, dtype=np.float64))
    return m.reshape(3, 3)


def _rpy_to_mat(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


# --------------------------------------------------------------------------------------
# Robot
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Robot:
    """A robot loaded from a URDF with named arms.

    Use :func:`load_robot` to build one. ``chains`` maps arm name to :class:`ArmChain`;
    ``fixed_sphere_centres``/``fixed_sphere_radii`` are the collision spheres of the
    bodies that do not move with an arm (torso, head, base) in the world frame.
    """

    name: str
    urdf_path: str
    chains: dict
    names: dict
    fixed_sphere_centres: np.ndarray
    fixed_sphere_radii: np.ndarray
    fixed_joints: dict
    strand_axis: np.ndarray
    approach_axis: np.ndarray
    mjcf_urdf: str = dataclasses.field(repr=False)
    coverage: dict = dataclasses.field(repr=False, default_factory=dict)
    sphere_bodies: dict = dataclasses.field(repr=False, default_factory=dict)
    package_dirs: tuple = ()
    holder: object = None          # chompjax.robots.Holder on each gripper, or None
    urdf_text: str = dataclasses.field(repr=False, default="")  # cleaned, holder added
    sphere_fit: object = None      # chompjax.spheres.SphereFitParams of the spheres, or None

    @property
    def arms(self) -> tuple:
        return tuple(self.chains)

    @functools.cached_property
    def _kinematic_chains(self) -> dict:
        """arm -> :func:`kinematic_chain` of its chain (made once per robot)."""
        return {arm: kinematic_chain(c) for arm, c in self.chains.items()}

    def chain(self, arm: str) -> ArmChain:
        if arm not in self.chains:
            raise ValueError(f"unknown arm {arm!r} of robot {self.name!r}: use one of "
                             f"{sorted(self.chains)}")
        return self.chains[arm]

    def joint_names(self, arm: str) -> tuple:
        """Names of the arm's movable joints, in the order of ``q``."""
        self.chain(arm)
        return self.names[arm][0]

    def joint_limits(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits (n,) [rad]; +-inf for continuous joints."""
        c = self.chain(arm)
        return np.asarray(c.lower), np.asarray(c.upper)

    def home(self, arm: str) -> np.ndarray:
        """A neutral in-limit configuration: mid-range, 0 for continuous joints."""
        lo, hi = self.joint_limits(arm)
        finite = np.isfinite(lo) & np.isfinite(hi)
        return np.where(finite, 0.5 * (np.where(finite, lo, 0.0) + np.where(finite, hi, 0.0)), 0.0)

    def _check_q(self, arm: str, q) -> jax.Array:
        c = self.chain(arm)
        if isinstance(q, jax.core.Tracer):
            if q.shape[-1:] != (c.n_joints,):
                raise ValueError(f"q must have shape (..., {c.n_joints}) for arm {arm!r}, "
                                 f"got {q.shape}")
            return q
        arr = np.asarray(q)
        if arr.ndim == 0 or arr.shape[-1] != c.n_joints:
            raise ValueError(f"q must have shape (..., {c.n_joints}) for arm {arm!r}, "
                             f"got {arr.shape}")
        if not np.issubdtype(arr.dtype, np.floating):
            arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"q contains NaN or inf: {arr[~np.isfinite(arr)][:4]} "
                             f"(at flat index {np.flatnonzero(~np.isfinite(arr))[:4]})")
        return jnp.asarray(arr)

    def fk(self, arm: str, q) -> tuple[jax.Array, jax.Array]:
        """Grasp-frame position (..., 3) [m] and rotation (..., 3, 3) for q (..., n)."""
        self.chain(arm)
        return grasp_frame(self._kinematic_chains[arm], self._check_q(arm, q))

    def link_frames(self, arm: str, q) -> tuple[jax.Array, jax.Array]:
        """Rotations (..., E, 3, 3) and positions (..., E, 3) of every link of the arm."""
        return link_frames(self.chain(arm), self._check_q(arm, q))

    def link_names(self, arm: str) -> tuple:
        """Names of the arm's chain links, base to grasp frame (the frames of
        :meth:`link_frames`)."""
        self.chain(arm)
        return self.names[arm][1]

    def spheres(self, arm: str, q) -> tuple[jax.Array, jax.Array]:
        """World centres (..., S, 3) [m] and radii (S,) [m] of the arm's spheres."""
        c = self.chain(arm)
        return sphere_centres(c, self._check_q(arm, q)), c.sphere_radii

    def ik(self, arm: str, target_pos, target_rot=None, q_seed=None, *, key=None,
           iters: int = 80, n_seeds: int = 8, pos_tol: float = 1e-3,
           rot_tol: float = np.deg2rad(1.0)) -> IKResult:
        """Inverse kinematics of the grasp frame, batched over targets (see
        :func:`solve_ik`). Position-only when ``target_rot`` is None."""
        self.chain(arm)
        c = self._kinematic_chains[arm]
        tp = np.asarray(target_pos, dtype=np.float64)
        if tp.shape[-1:] != (3,) or not np.all(np.isfinite(tp)):
            raise ValueError(f"target_pos must be finite with shape (..., 3), got {tp.shape}")
        full = target_rot is not None
        tr = np.eye(3) if target_rot is None else np.asarray(target_rot, dtype=np.float64)
        if tr.shape[-2:] != (3, 3) or not np.all(np.isfinite(tr)):
            raise ValueError(f"target_rot must be finite with shape (..., 3, 3), got {tr.shape}")
        seed = self.home(arm) if q_seed is None else np.asarray(self._check_q(arm, q_seed))
        key = jax.random.PRNGKey(0) if key is None else key
        return _ik_program(c, jnp.asarray(tp), jnp.asarray(tr), jnp.asarray(seed), key,
                           pos_tol, rot_tol, full_pose=full, iters=iters, n_seeds=n_seeds)

    def self_pairs(self, arm: str, srdf: str | None = None, n_samples: int = 1000,
                   always: float = 0.95, seed: int = 0) -> np.ndarray:
        """Sphere index pairs (P, 2) int (i < j) of the arm that may collide with each
        other (self collision, the obstacle term eq. 15 on sphere-sphere distances).

        Excluded, as MoveIt's setup assistant does: spheres of one rigid group (links
        joined by fixed joints) or of adjacent groups (joined by one joint), and the body
        pairs of the allowed-collision list: read from ``srdf`` (a file path; its
        ``<disable_collisions link1= link2=>``) when given, otherwise computed: pairs in
        contact (some sphere pair overlapping) at the home pose ("default") or at least
        ``always`` of ``n_samples`` uniform random in-limit configurations ("always").
        """
        return _self_pairs(self, arm, srdf, int(n_samples), float(always), int(seed))

    def mj_model(self) -> mujoco.MjModel:
        """The robot compiled by MuJoCo (collision geometry only)."""
        return mujoco.MjModel.from_xml_string(self.mjcf_urdf)


@functools.lru_cache(maxsize=16)
def _self_pairs(robot: Robot, arm: str, srdf, n_samples: int, always: float,
                seed: int) -> np.ndarray:
    c = robot.chain(arm)
    bodies = np.asarray(robot.sphere_bodies[arm])
    group = np.cumsum([t != FIXED for t in c.jtype])[np.asarray(c.sphere_link, int)]
    i, j = np.triu_indices(len(bodies), k=1)
    keep = np.abs(group[i] - group[j]) > 1                    # not one group, not adjacent
    i, j = i[keep], j[keep]
    pair = [frozenset((a, b)) for a, b in zip(bodies[i], bodies[j])]
    if srdf is not None:
        from chompjax.moveit import srdf_allowed_collisions

        off = srdf_allowed_collisions(srdf)
    else:
        lo, hi = robot.joint_limits(arm)
        lo, hi = np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)
        q = np.random.default_rng(seed).uniform(lo, hi, size=(n_samples, len(lo)))
        q = np.vstack([robot.home(arm), q])
        x = np.asarray(sphere_centres(c, jnp.asarray(q)))             # (N + 1, S, 3)
        r = np.asarray(c.sphere_radii)
        hit = np.linalg.norm(x[:, i] - x[:, j], axis=-1) < r[i] + r[j]   # (N + 1, P)
        names = sorted(set(pair), key=sorted)
        col = {p: k for k, p in enumerate(names)}
        idx = np.array([col[p] for p in pair], int)
        per = np.zeros((len(q), len(names)), bool)
        np.logical_or.at(per.T, idx, hit.T)                            # any sphere pair
        off = {p for k, p in enumerate(names) if per[0, k] or per[1:, k].mean() >= always}
    sel = np.array([p not in off for p in pair], bool)
    return np.column_stack([i[sel], j[sel]]).astype(int) if len(pair) else np.zeros((0, 2), int)


def _body_path(model: mujoco.MjModel, base: int, tip: int) -> list[int]:
    path = [tip]
    while path[-1] != base:
        parent = int(model.body_parentid[path[-1]])
        if path[-1] == 0:
            raise ValueError(
                f"link {model.body(tip).name!r} is not below link {model.body(base).name!r}"
            )
        path.append(parent)
    return path[::-1][1:]


def _body_id(model: mujoco.MjModel, name: str, what: str) -> int:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid < 0:
        names = sorted(model.body(i).name for i in range(1, model.nbody))
        raise ValueError(f"unknown {what} link {name!r}; the URDF has links: {names}")
    return bid


def _pose(data: mujoco.MjData, b: int) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = data.xmat[b].reshape(3, 3)
    t[:3, 3] = data.xpos[b]
    return t


def _path_joints(model, path: list) -> dict:
    """Per element of the body ``path``: its fixed transform from the parent (rot0, pos0
    [m]), its joint (type, axis, anchor [m], index in q, limits [rad or m], +-inf where
    unlimited), and the movable joints' names."""
    out = {k: [] for k in ("rot0", "pos0", "axis", "jpos", "jtype", "qidx", "jnames",
                           "lower", "upper")}
    for b in path:
        out["rot0"].append(_quat_to_mat(model.body_quat[b]))
        out["pos0"].append(model.body_pos[b].copy())
        nj = model.body_jntnum[b]
        if nj > 1:
            raise ValueError(f"link {model.body(b).name!r} has {nj} joints; one is supported")
        if nj == 0:
            out["jtype"].append(FIXED)
            out["qidx"].append(-1)
            out["axis"].append(np.zeros(3))
            out["jpos"].append(np.zeros(3))
            continue
        j = model.body_jntadr[b]
        jt = int(model.jnt_type[j])
        if jt not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"joint {model.joint(j).name!r} is not revolute/prismatic")
        out["jtype"].append(HINGE if jt == int(mujoco.mjtJoint.mjJNT_HINGE) else SLIDE)
        out["qidx"].append(len(out["jnames"]))
        out["jnames"].append(model.joint(j).name)
        out["axis"].append(model.jnt_axis[j].copy())
        out["jpos"].append(model.jnt_pos[j].copy())
        limited = bool(model.jnt_limited[j])
        out["lower"].append(model.jnt_range[j, 0] if limited else -np.inf)
        out["upper"].append(model.jnt_range[j, 1] if limited else np.inf)
    return out


def _moving_groups(model, data, path: list, jtype: list, body_geoms) -> tuple[set, dict]:
    """The bodies that move with the arm (the subtree below its first movable joint) and
    its rigid groups: root element -> (geoms in the root element's frame, {body name:
    (geom indices, link class "arm" or "gripper")})."""
    first = next(b for b, t in zip(path, jtype) if t != FIXED)
    last_joint = max(e for e, t in enumerate(jtype) if t != FIXED)
    on_path = {b: e for e, b in enumerate(path)}
    moving, groups = set(), {}
    for b in range(1, model.nbody):
        a = b
        while a != first and a != 0:
            a = int(model.body_parentid[a])
        if a != first:
            continue
        moving.add(b)
        anc = b
        while anc not in on_path:
            anc = int(model.body_parentid[anc])
        root = on_path[anc]                       # the rigid group: back to its joint
        while jtype[root] == FIXED:
            root -= 1
        geoms = body_geoms.get(b, [])
        if not geoms:
            continue
        rel = np.linalg.inv(_pose(data, path[root])) @ _pose(data, b)
        gs, parts = groups.setdefault(root, ([], {}))
        # the end effector: the bodies fixed to the arm's last link (not the link itself)
        kind = "gripper" if root >= last_joint and b != path[root] else "arm"
        parts[model.body(b).name] = (list(range(len(gs), len(gs) + len(geoms))), kind)
        gs += [_spheres.transform_geom(g, rel[:3, :3], rel[:3, 3]) for g in geoms]
    return moving, groups


def _build_chain(model, data, base_name, tip_name, body_geoms) -> tuple:
    """The arm's chain (without spheres), its names, the bodies moving with it and its
    rigid groups: root element -> (geoms in the root element's frame, {body name: (geom
    indices, link class)})."""
    base = _body_id(model, base_name, "base")
    path = _body_path(model, base, _body_id(model, tip_name, "tip"))
    js = _path_joints(model, path)
    if not js["jnames"]:
        raise ValueError(f"no movable joint between {base_name!r} and {tip_name!r}")
    moving, groups = _moving_groups(model, data, path, js["jtype"], body_geoms)
    base_t = _pose(data, base)
    arr = {k: jnp.asarray(np.array(js[k])) for k in ("rot0", "pos0", "axis", "jpos",
                                                       "lower", "upper")}
    chain = ArmChain(base_rot=jnp.asarray(base_t[:3, :3]), base_pos=jnp.asarray(base_t[:3, 3]),
                     **arr, sphere_centres=jnp.zeros((0, 3)), sphere_radii=jnp.zeros((0,)),
                     jtype=tuple(js["jtype"]), qidx=tuple(js["qidx"]), sphere_link=(),
                     grasp_link=len(path) - 1)
    names = (tuple(js["jnames"]), tuple(model.body(b).name for b in path))
    return chain, names, moving, groups


def _with_spheres(chain: ArmChain, names: tuple, fits: dict) -> tuple[ArmChain, tuple]:
    """The chain with the fitted spheres of its rigid groups (sorted by link), and the
    name of the body each sphere was fitted to."""
    cs, rs, links, bodies = [], [], [], []
    for e, link in enumerate(names[1]):
        if link in fits:
            c, r, _, b = fits[link]
            cs.append(c)
            rs.append(r)
            links += [e] * len(r)
            bodies += list(b)
    c = np.concatenate(cs) if cs else np.zeros((0, 3))
    r = np.concatenate(rs) if rs else np.zeros((0,))
    chain = dataclasses.replace(chain, sphere_centres=jnp.asarray(c),
                                sphere_radii=jnp.asarray(r), sphere_link=tuple(links))
    return chain, tuple(bodies)


def _dae_geoms(urdf_text: str, model) -> dict:
    """body id -> convex hulls (body frame) of its DAE collision meshes (loaded with
    trimesh; MuJoCo has no DAE decoder)."""
    out: dict = {}
    meshes = _robots.dae_collision_meshes(urdf_text)
    if not meshes:
        return out
    import trimesh

    for link, items in meshes.items():
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link)
        if bid < 0:
            continue
        for path, xyz, rpy in items:
            try:
                mesh = trimesh.load(path, force="mesh")
            except Exception:  # noqa: BLE001 - a mesh trimesh cannot read is skipped
                continue
            v = np.asarray(mesh.vertices, dtype=np.float64) @ _rpy_to_mat(rpy).T + np.asarray(xyz)
            out.setdefault(bid, []).append(_spheres.convex_geom(v, np.asarray(mesh.faces)))
    return out


# the user's sphere cache (CHOMPJAX_SPHERE_CACHE: another folder, empty: none); read-only
# stores after it: the package's fits (chompjax.sphere_store), then CHOMPJAX_SPHERE_STORE's
# folders (os.pathsep-separated)
SPHERE_CACHE = os.path.join("~", ".cache", "chompjax", "spheres")


def _fit_robot_spheres(text: str, mj_text: str, model, data, groups: dict, moving: set,
                       params=None):
    """Fit the spheres of every arm group and fixed body (cached per URDF content and
    ``params``, a :class:`chompjax.spheres.SphereFitParams`; None: the default)."""
    links, parts, fixed = {}, {}, []
    for name, (gs, prt) in groups.items():
        links[name], parts[name] = gs, prt
    for b, gs in _body_geoms(text, model).items():
        if b in moving or b == 0:
            continue
        name = model.body(b).name
        links[name], parts[name] = gs, {name: (list(range(len(gs))), "body")}
        fixed.append((b, name))
    cache = os.environ.get("CHOMPJAX_SPHERE_CACHE", SPHERE_CACHE)
    stores = [d for d in os.environ.get("CHOMPJAX_SPHERE_STORE", "").split(os.pathsep) if d]
    fits = _spheres.fit_links(links, parts, params or _spheres.SphereFitParams(),
                              cache_dir=cache or None,
                              content=_robots.path_free(text + mj_text),
                              store_dirs=(_spheres.SHIPPED_STORE, *stores))
    fc, fr = [], []
    for b, name in fixed:
        t = _pose(data, b)
        fc.append(fits[name][0] @ t[:3, :3].T + t[:3, 3])
        fr.append(fits[name][1])
    coverage = {body: rep for fit in fits.values() for body, rep in fit[2].items()}
    return fits, fc, fr, coverage


@functools.lru_cache(maxsize=4)
def _body_geoms_cached(text: str, mj_text: str) -> dict:
    model = mujoco.MjModel.from_xml_string(mj_text)
    out = _spheres.model_body_geoms(model)
    for b, gs in _dae_geoms(text, model).items():
        out[b] = out.get(b, []) + gs
    return out


def _body_geoms(text: str, model) -> dict:
    return _body_geoms_cached(text, _robots.mujoco_urdf(text))


def _posed_model(mj_text: str, urdf_path: str, fixed: dict) -> tuple:
    """MuJoCo's model of the URDF text and its data at the ``fixed`` joint values [rad or
    m] (each checked against the joint's limits), kinematics computed."""
    try:
        model = mujoco.MjModel.from_xml_string(mj_text)
    except ValueError as err:
        raise ValueError(f"MuJoCo could not compile URDF {urdf_path!r}: {err}") from err
    data = mujoco.MjData(model)
    for jn, val in fixed.items():
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jn)
        if j < 0:
            raise ValueError(f"unknown fixed joint {jn!r} in {urdf_path!r}")
        if model.jnt_limited[j] and not (model.jnt_range[j, 0] <= val <= model.jnt_range[j, 1]):
            raise ValueError(f"{jn} = {val} is outside its limits {tuple(model.jnt_range[j])}")
        data.qpos[model.jnt_qposadr[j]] = val
    mujoco.mj_kinematics(model, data)
    return model, data


@functools.lru_cache(maxsize=16)
def _load_cached(urdf_path: str, arms_key: tuple, fixed_key: tuple, strand: tuple,
                 approach: tuple, name: str, package_dirs: tuple = (),
                 ros_package_path: str = "", holder: tuple = (), sphere_fit=None) -> Robot:
    del ros_package_path  # a cache key only: read_urdf reads the environment
    text = _robots.read_urdf(urdf_path, package_dirs)
    holder = _robots.Holder(*holder) if holder else None
    if holder is not None:
        text, tips = _robots.add_holder(text, [t for _, (_, t) in arms_key], holder,
                                        approach, strand)
        arms_key = tuple((a, (b, tips[t])) for a, (b, t) in arms_key)
    mj_text = _robots.mujoco_urdf(text)
    fixed = dict(fixed_key)
    model, data = _posed_model(mj_text, urdf_path, fixed)
    body_geoms = _body_geoms(text, model)
    chains, names, moving, groups = {}, {}, set(), {}
    for arm, (base, tip) in arms_key:
        chains[arm], names[arm], mv, grp = _build_chain(model, data, base, tip, body_geoms)
        moving |= mv
        groups.update({names[arm][1][e]: g for e, g in grp.items()})
    # the arms' rigid groups change shape with the joints below an arm that no arm moves
    # (fingers): their values are part of the sphere cache's key
    inner = sorted((jn, v) for jn, v in fixed.items()
                   if model.jnt_bodyid[model.joint(jn).id] in moving
                   and not any(jn in names[a][0] for a in names))
    fits, fc, fr, coverage = _fit_robot_spheres(text, mj_text + (repr(inner) if inner else ""),
                                                model, data, groups, moving, sphere_fit)
    sphere_bodies = {}
    for arm in chains:
        chains[arm], sphere_bodies[arm] = _with_spheres(chains[arm], names[arm], fits)
    return Robot(
        name=name,
        urdf_path=urdf_path,
        chains=chains,
        names=names,
        fixed_sphere_centres=np.concatenate(fc) if fc else np.zeros((0, 3)),
        fixed_sphere_radii=np.concatenate(fr) if fr else np.zeros((0,)),
        fixed_joints=fixed,
        strand_axis=np.asarray(strand, dtype=np.float64),
        approach_axis=np.asarray(approach, dtype=np.float64),
        mjcf_urdf=mj_text,
        coverage=coverage,
        sphere_bodies=sphere_bodies,
        package_dirs=package_dirs,
        holder=holder,
        urdf_text=text,
        sphere_fit=sphere_fit,
    )


def load_robot(name_or_urdf_path: str, arms: dict | None = None, package_dirs=None, *,
               fixed_joints: dict | None = None, torso_height: float | None = None,
               strand_axis=(1.0, 0.0, 0.0), approach_axis=(0.0, 0.0, 1.0),
               holder=None, sphere_fit=None) -> Robot:
    """Load a robot for planning.

    Args:
      name_or_urdf_path: ``"pr2"``, ``"baxter"`` (example-robot-data URDFs) or a URDF path.
      arms: arm name -> (base_link, tip_link); required for a URDF path, optional
        override for a built-in robot.
      package_dirs: folders where ``package://NAME/...`` mesh URIs are looked for
        (a package folder or a folder holding it), before ``$ROS_PACKAGE_PATH`` and the
        folders above the URDF (see :func:`chompjax.robots.find_package`).
      fixed_joints: values of joints outside the arms (held fixed), e.g.
        ``{"torso_lift_joint": 0.2}``.
      torso_height: PR2 only, shorthand for ``torso_lift_joint`` [m] (0 to 0.33).
      strand_axis: for URDF paths, the grasp-frame axis along which the ring is held.
      approach_axis: for URDF paths, the grasp-frame axis pointing out of the gripper.
      holder: a :class:`chompjax.robots.Holder` fixed to every arm's tip link (the tip,
        i.e. the grasp frame, moves to the holder's cross-bar), or None.
      sphere_fit: a :class:`chompjax.spheres.SphereFitParams` for the collision spheres
        (e.g. a smaller ``excess`` for the arm links: tighter spheres, more of them, for
        narrow passages), or None (the default fit).

    Raises:
      ValueError: unknown robot name, unknown links, bad parameters.
      FileNotFoundError: the URDF file, a ``package://`` package or a mesh does not exist.
    """
    if not isinstance(name_or_urdf_path, str):
        raise ValueError(f"robot must be a name or a URDF path, got {name_or_urdf_path!r}")
    key = name_or_urdf_path.lower()
    if key in _robots.BUILTIN_ROBOTS:
        spec = _robots.BUILTIN_ROBOTS[key]
        path = _robots.builtin_urdf_path(key)
        arms = dict(spec.arms if arms is None else arms)
        fixed = dict(spec.fixed_joints)
        strand, approach = spec.strand_axis, spec.approach_axis
        name = key
    elif name_or_urdf_path.endswith(".urdf") or os.path.sep in name_or_urdf_path:
        path = os.path.abspath(name_or_urdf_path)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"URDF file not found: {name_or_urdf_path!r}")
        if not arms:
            raise ValueError("arms={name: (base_link, tip_link)} is required for a URDF path")
        fixed, strand, approach = {}, tuple(strand_axis), tuple(approach_axis)
        name = os.path.splitext(os.path.basename(path))[0]
    else:
        raise ValueError(f"unknown robot {name_or_urdf_path!r}: use one of "
                         f"{sorted(_robots.BUILTIN_ROBOTS)} or a path to a .urdf file")
    fixed.update(fixed_joints or {})
    if torso_height is not None:
        if key != "pr2":
            raise ValueError(f"torso_height applies to the PR2 only, not {name_or_urdf_path!r}")
        if not np.isfinite(torso_height):
            raise ValueError(f"torso_height must be finite, got {torso_height!r}")
        fixed["torso_lift_joint"] = float(torso_height)
    for arm, link_pair in arms.items():
        if not (isinstance(link_pair, (tuple, list)) and len(link_pair) == 2):
            raise ValueError(f"arms[{arm!r}] must be (base_link, tip_link), got {link_pair!r}")
    return _load_cached(
        path,
        tuple((a, tuple(v)) for a, v in arms.items()),
        tuple(sorted(fixed.items())),
        tuple(float(v) for v in strand),
        tuple(float(v) for v in approach),
        name,
        _package_dirs_key(package_dirs),
        os.environ.get("ROS_PACKAGE_PATH", ""),
        _holder_key(holder),
        _sphere_fit(sphere_fit),
    )


def _sphere_fit(params):
    if params is not None and not isinstance(params, _spheres.SphereFitParams):
        raise ValueError(f"sphere_fit must be a chompjax.spheres.SphereFitParams or None, got "
                         f"{type(params).__name__}")
    return params


def with_fixed_joints(robot: Robot, values: dict) -> Robot:
    """The robot loaded again with the joints outside its arms at ``values`` (joint name
    -> position [rad or m]; the others keep ``robot.fixed_joints`` or 0): the arms' bases,
    their spheres (fingers) and the fixed bodies' spheres move with them. Returns
    ``robot`` itself when no value changes.

    Raises:
      ValueError: a joint that is not in the URDF or belongs to an arm, a value outside
        the joint's limits, or a robot with a holder (load it with ``fixed_joints``).
    """
    arm_joints = {j for a in robot.arms for j in robot.joint_names(a)}
    model = robot.mj_model()
    known = {model.joint(i).name for i in range(model.njnt)}
    bad = sorted(set(values) - known)
    if bad:
        raise ValueError(f"unknown joints {bad} of robot {robot.name!r}; its joints outside "
                         f"the arms are {sorted(known - arm_joints)}")
    if set(values) & arm_joints:
        raise ValueError(f"joints {sorted(set(values) & arm_joints)} belong to an arm; "
                         f"only joints outside the arms can be fixed")
    fixed = dict(robot.fixed_joints)
    changed = {j: float(v) for j, v in values.items() if float(v) != fixed.get(j, 0.0)}
    if not changed:
        return robot
    if robot.holder is not None:
        raise ValueError(f"cannot move joints {sorted(changed)} of a robot with a holder; "
                         f"load it with fixed_joints={changed!r}")
    fixed.update(changed)
    arms_key = []
    for arm in robot.arms:
        first = model.body(robot.link_names(arm)[0]).id
        arms_key.append((arm, (model.body(int(model.body_parentid[first])).name,
                               robot.link_names(arm)[-1])))
    return _load_cached(robot.urdf_path, tuple(arms_key), tuple(sorted(fixed.items())),
                        tuple(float(v) for v in robot.strand_axis),
                        tuple(float(v) for v in robot.approach_axis), robot.name,
                        robot.package_dirs, os.environ.get("ROS_PACKAGE_PATH", ""), (),
                        robot.sphere_fit)


def _holder_key(holder) -> tuple:
    if holder is None:
        return ()
    if not isinstance(holder, _robots.Holder):
        raise ValueError(f"holder must be a chompjax.robots.Holder or None, got {holder!r}")
    return (float(holder.length), float(holder.radius), float(holder.width))


def _package_dirs_key(package_dirs) -> tuple:
    if package_dirs is None:
        return ()
    if isinstance(package_dirs, (str, os.PathLike)):
        package_dirs = [package_dirs]
    out = []
    for d in package_dirs:
        if not isinstance(d, (str, os.PathLike)) or not os.path.isdir(d):
            raise ValueError(f"package_dirs entries must be existing folders, got {d!r}")
        out.append(os.path.abspath(d))
    return tuple(out)
