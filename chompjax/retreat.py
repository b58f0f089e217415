"""Retreat configurations: the arm's grasp frame backed out of where it is, for starts.

A goal inside a shelf, a cage or under a table is reached the way a gripper reaches it:
along its approach axis. :func:`retreat_configs` finds, by IK seeded at the end
configuration (same orientation), the configurations with the grasp frame moved back
along the approach axis and straight up by a few distances; :func:`polyline` builds a
start of :func:`chompjax.plan_motion` through them (start, retreat of the start, retreat
of the goal, goal), piecewise linear in joint space.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf
from chompjax import kinematics as _kinematics
from chompjax.kinematics import ArmChain, grasp_frame, sphere_centres

__all__ = ["polyline", "retreat_configs", "retreat_starts"]

DISTANCES = (0.12, 0.24)  # [m] how far the grasp frame backs out


@jax.jit
def _retreat_program(chain: ArmChain, scene: sdf.Scene, q, approach_axis, key, distances):
    """:func:`retreat_configs` of the configurations ``q`` (E, m), one compiled call:
    configurations (E, K, m), IK success (E, K) and sphere clearance (E, K) [m]."""
    pos, rot = grasp_frame(chain, q)                                    # (E, 3), (E, 3, 3)
    axis = approach_axis / jnp.linalg.norm(approach_axis)
    back = -jnp.einsum("eij,j->ei", rot, axis)
    up = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 1.0], q.dtype), back.shape)
    dirs = jnp.stack([back, up], axis=1)                                # (E, 2, 3)
    targets = (pos[:, None, None] + distances[None, None, :, None] * dirs[:, :, None])
    targets = targets.reshape(q.shape[0], -1, 3)                        # (E, K, 3)
    e, k = targets.shape[:2]
    res = _kinematics.solve_ik(chain, targets, jnp.broadcast_to(rot[:, None], (e, k, 3, 3)),
                               jnp.broadcast_to(q[:, None], (e, k, q.shape[1])), key,
                               full_pose=True, iters=40, n_seeds=2, pos_tol=2e-3,
                               rot_tol=np.deg2rad(3.0))
    d = sdf.sphere_distance(scene, sphere_centres(chain, res.q), chain.sphere_radii)
    return res.q, res.success, jnp.min(d, axis=-1)


def retreat_configs(chain: ArmChain, scene: sdf.Scene, q, approach_axis, key,
                    distances=DISTANCES) -> tuple[np.ndarray, np.ndarray]:
    """Configurations (..., K, m) [rad] with the grasp frame of each ``q`` (..., m) moved
    back by each of ``distances`` [m] along ``-approach_axis`` (in the grasp frame) and
    then straight up (+z of the root frame), its rotation kept (IK from ``q``), ordered
    by their spheres' clearance to ``scene`` (clearest first); and that clearance
    (..., K) [m], -inf where the IK failed."""
    q = np.asarray(q, np.float64)
    flat = q.reshape(-1, q.shape[-1])
    qs, ok, d = (np.asarray(a) for a in _retreat_program(
        chain, scene, jnp.asarray(flat), jnp.asarray(approach_axis, jnp.float64), key,
        jnp.asarray(distances, jnp.float64)))
    clear = np.where(ok, d, -np.inf)
    order = np.argsort(-clear, axis=-1, kind="stable")
    qs = np.take_along_axis(qs, order[..., None], axis=1)
    clear = np.take_along_axis(clear, order, axis=1)
    return qs.reshape(q.shape[:-1] + qs.shape[1:]), clear.reshape(q.shape[:-1] + clear.shape[1:])


def polyline(points, n: int, times=None) -> np.ndarray:
    """n interior waypoints (n, m) of the path through ``points`` (k, m) (the start
    first, the goal last), piecewise linear in joint space, the k points at ``times``
    (k,) fractions of the motion (default: spaced by joint-space length)."""
    p = np.asarray(points, np.float64)
    if times is None:
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
        times = np.concatenate([[0.0], np.cumsum(seg)]) / max(seg.sum(), 1e-12)
    s = np.arange(1, n + 1) / (n + 1)
    return np.stack([np.interp(s, times, p[:, j]) for j in range(p.shape[1])], axis=1)


def retreat_starts(chain: ArmChain, scene: sdf.Scene, q_start, q_goal, approach_axis, n: int,
                   count: int, key) -> np.ndarray:
    """Up to ``count`` starts (count, n, m) through retreat configurations: start ->
    the goal's k-th clearest retreat -> goal, then start -> the start's clearest
    retreat -> the goal's k-th -> goal; fewer when fewer retreats were found."""
    (rs, rg), (cs, cg) = retreat_configs(chain, scene, np.stack([q_start, q_goal]),
                                         approach_axis, key)
    goal_r = [r for r, c in zip(rg, cg) if np.isfinite(c)]
    start_r = [r for r, c in zip(rs, cs) if np.isfinite(c)][:1]
    out = []
    for r in goal_r:
        out.append(polyline([q_start, r, q_goal], n))
        for s in start_r:
            out.append(polyline([q_start, s, r, q_goal], n))
    return np.asarray(out[:count]).reshape(-1, n, len(np.asarray(q_start)))
