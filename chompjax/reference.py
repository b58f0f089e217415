"""NumPy oracle for the CHOMP step planner: hand-derived kinematics, SDF and functional
gradients, independent of JAX autodiff, and a plain NumPy CHOMP loop.

Everything here is NumPy (float64) except one black box: the ring potential value
``U(q)`` (:func:`chompjax.ring_step.ring_potential`, eqs. 7-14), which is only ever
*evaluated*; its gradient is taken by central finite differences. So the energy oracle
checks the structure of eq. 6 (projection, curvature term, speed factor), while U's own
autodiff gradient is checked separately (``tests/test_ring_energy.py``, ``check_grads``).

Contents:

* :func:`link_frames` / :func:`joint_axes_anchors` / :func:`sphere_centres`: forward
  kinematics of an :class:`~chompjax.kinematics.ArmChain` from its constant arrays
  (hinge: rotation about the axis through the anchor; slide: translation; fixed).
* :func:`point_jacobian` / :func:`sphere_jacobians`: HAND-BUILT geometric (translational)
  Jacobians of points attached to a link: column ``j`` is ``z_j x (x - p_j)`` for a hinge,
  ``z_j`` for a slide (``z_j`` the world joint axis, ``p_j`` the world joint anchor) and
  zero for fixed joints and joints after the link.
* :func:`cylinder_sdf`: the exact cylinder SDF with its analytic gradient;
  :func:`collision_cost` / :func:`collision_cost_derivative`: c(d) of eq. 16 / eq. 17
  and c'(d).
* Functional gradients (Quinlan 1994; Zucker et al. 2013, eq. 25; paper eq. 6), per unit
  time at every interior waypoint ``t`` (``x'``, ``x''`` by centred differences):

  - obstacle (eq. 15):
    ``grad F_obs(t) = sum_b J_b^T ||x'|| [(I - x'^ x'^T) grad c - c kappa]``,
    ``kappa = ||x'||^-2 (I - x'^ x'^T) x''`` (workspace velocity / acceleration of the
    sphere centre ``x_b``, ``grad c = c'(d) grad sdf``);
  - energy (eq. 5, 6):
    ``grad F_energy(t) = ||xi'|| ((I - xi'^ xi'^T) grad U - U kappa)``,
    ``kappa = ||xi'||^-2 (I - xi'^ xi'^T) xi''`` in joint space;
  - smoothness (velocity prior): ``-xi''``, i.e. ``(A xi + b) / dt^2`` with
    ``A = tridiag(-1, 2, -1)`` and ``b`` the boundary terms ``-q_start``, ``-q_goal``.

  The discrete objective of :mod:`chompjax.functional` is a Riemann sum with weight
  ``dt``, so ``jax.grad`` of the discrete functional approximates
  (functional gradient) * ``dt``; the two agree to O(1/n) relative error (O(1/n^2) where
  the integrand is smooth) at interior waypoints. For the smoothness term the discrete
  gradient is exact: ``(A xi + b) / dt`` = ``dt * (-xi'')`` with the discrete ``xi''``
  (:func:`smoothness_gradient`).
* :func:`chomp_numpy`: the covariant update ``xi <- xi - (1/eta) A^-1 g`` of eq. 2 with
  ``g = dt * (w_c grad F_obs + w_s grad F_smooth + w_e grad F_energy)`` (the oracle's
  approximation of the autodiff gradient), scaled by ``dt`` (``dt^3`` for the
  acceleration prior) before preconditioning, clipped to ``max_step`` and projected onto
  the joint limits, exactly as :func:`chompjax.ring_step.solve_step` does (same stopping
  rule and best-iterate bookkeeping). Baseline for benchmarks and a cross-check.
"""

from __future__ import annotations

import jax
import numpy as np

from chompjax import ring_step as rs
from chompjax.kinematics import FIXED, HINGE, SLIDE, ArmChain

__all__ = [
    "chomp_numpy",
    "collision_cost",
    "collision_cost_derivative",
    "cylinder_region",
    "cylinder_sdf",
    "energy_cost",
    "energy_functional_gradient",
    "joint_axes_anchors",
    "link_frames",
    "metric_dense",
    "min_clearance",
    "objective",
    "obstacle_cost",
    "obstacle_functional_gradient",
    "point_jacobian",
    "project_joint_limits",
    "ring_potential",
    "ring_potential_gradient_fd",
    "smoothness_cost",
    "smoothness_functional_gradient",
    "smoothness_gradient",
    "sphere_centres",
    "sphere_distance",
    "sphere_jacobians",
]


def _f(x) -> float:
    return float(np.asarray(x, dtype=np.float64))


# --------------------------------------------------------------------------------------
# Forward kinematics and geometric Jacobians
# --------------------------------------------------------------------------------------
def _rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) by ``angle`` (...,) about the unit ``axis`` (3,)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _fk(chain: ArmChain, q):
    """Link frames and world joint axes / anchors: rots (..., E, 3, 3), poss (..., E, 3),
    axes (..., E, 3), anchors (..., E, 3)."""
    q = np.asarray(q, dtype=np.float64)
    batch = q.shape[:-1]
    rot0 = np.asarray(chain.rot0, np.float64)
    pos0 = np.asarray(chain.pos0, np.float64)
    axis = np.asarray(chain.axis, np.float64)
    jpos = np.asarray(chain.jpos, np.float64)
    rot = np.broadcast_to(np.asarray(chain.base_rot, np.float64), batch + (3, 3))
    pos = np.broadcast_to(np.asarray(chain.base_pos, np.float64), batch + (3,))
    rots, poss, axes, anchors = [], [], [], []
    for e, (jt, qi) in enumerate(zip(chain.jtype, chain.qidx)):
        pos = pos + np.einsum("...ij,j->...i", rot, pos0[e])
        rot = np.einsum("...ij,jk->...ik", rot, rot0[e])
        # the joint acts in the frame after the fixed transform: world axis and anchor
        axes.append(np.einsum("...ij,j->...i", rot, axis[e]))
        anchors.append(pos + np.einsum("...ij,j->...i", rot, jpos[e]))
        a = q[..., qi] if jt != FIXED else np.zeros(batch)
        if jt == HINGE:
            rj = _rodrigues(axis[e], a)
            offset = jpos[e] - np.einsum("...ij,j->...i", rj, jpos[e])
            pos = pos + np.einsum("...ij,...j->...i", rot, offset)
            rot = np.einsum("...ij,...jk->...ik", rot, rj)
        elif jt == SLIDE:
            pos = pos + np.einsum("...ij,...j->...i", rot, axis[e] * a[..., None])
        rots.append(rot)
        poss.append(pos)
    return (np.stack(rots, -3), np.stack(poss, -2), np.stack(axes, -2), np.stack(anchors, -2))


def link_frames(chain: ArmChain, q) -> tuple[np.ndarray, np.ndarray]:
    """World frames of every chain link: rotations (..., E, 3, 3), positions (..., E, 3)
    [m] (NumPy version of :func:`chompjax.kinematics.link_frames`)."""
    rots, poss, _, _ = _fk(chain, q)
    return rots, poss


def joint_axes_anchors(chain: ArmChain, q) -> tuple[np.ndarray, np.ndarray]:
    """World joint axis ``z_e`` (..., E, 3) and anchor ``p_e`` (..., E, 3) [m] of every
    chain element (defined for fixed elements too, but unused there)."""
    _, _, axes, anchors = _fk(chain, q)
    return axes, anchors


def sphere_centres(chain: ArmChain, q) -> np.ndarray:
    """World centres (..., S, 3) [m] of the collision spheres."""
    rots, poss = link_frames(chain, q)
    idx = np.asarray(chain.sphere_link, dtype=np.int64)
    local = np.asarray(chain.sphere_centres, np.float64)
    return np.einsum("...sij,sj->...si", rots[..., idx, :, :], local) + poss[..., idx, :]


def _jacobian_columns(chain: ArmChain, x, link, axes, anchors) -> np.ndarray:
    """Jacobians (..., 3, m) of world points ``x`` (..., 3) rigidly attached to chain
    element ``link`` (int), given world joint axes / anchors (..., E, 3)."""
    m = chain.n_joints
    jac = np.zeros(x.shape[:-1] + (3, m))
    for e in range(link + 1):  # joints after the link do not move it
        jt, qi = chain.jtype[e], chain.qidx[e]
        if jt == HINGE:
            jac[..., :, qi] += np.cross(axes[..., e, :], x - anchors[..., e, :])
        elif jt == SLIDE:
            jac[..., :, qi] += axes[..., e, :]
    return jac


def point_jacobian(chain: ArmChain, q, link: int, point_local) -> np.ndarray:
    """Geometric Jacobian (..., 3, m) of the point ``point_local`` (3,) [m] of chain
    element ``link`` (its frame) at q (..., m): column j = z_j x (x - p_j) (hinge),
    z_j (slide), 0 (fixed joint or joint after the link)."""
    rots, poss, axes, anchors = _fk(chain, q)
    x = np.einsum("...ij,j->...i", rots[..., link, :, :], np.asarray(point_local, np.float64))
    x = x + poss[..., link, :]
    return _jacobian_columns(chain, x, link, axes, anchors)


def sphere_jacobians(chain: ArmChain, q) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (..., S, 3) [m] and their hand-built Jacobians (..., S, 3, m)."""
    rots, poss, axes, anchors = _fk(chain, q)
    idx = np.asarray(chain.sphere_link, dtype=np.int64)
    local = np.asarray(chain.sphere_centres, np.float64)
    x = np.einsum("...sij,sj->...si", rots[..., idx, :, :], local) + poss[..., idx, :]
    jac = np.zeros(x.shape + (chain.n_joints,))
    for link in np.unique(idx):
        sel = idx == link
        jac[..., sel, :, :] = _jacobian_columns(
            chain, x[..., sel, :], int(link), axes[..., None, :, :], anchors[..., None, :, :]
        )
    return x, jac


# --------------------------------------------------------------------------------------
# Cylinder SDF and collision costs
# --------------------------------------------------------------------------------------
def cylinder_sdf(x, centre, axis, radius, height) -> tuple[np.ndarray, np.ndarray]:
    """Exact signed distance (...,) [m] to a finite solid cylinder and its analytic
    gradient (..., 3).

    With ``h = (x - centre) . a``, radial part ``r`` and ``q = (r - R, |h| - H/2)``:
    ``d = |max(q, 0)| + min(max(q_r, q_h), 0)``; ``grad d`` is ``(q+_r grad r +
    q+_h grad|h|) / |q+|`` outside, ``grad r = radial / r`` or ``grad|h| = sign(h) a``
    (the larger of q_r, q_h) inside.
    """
    x = np.asarray(x, np.float64)
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    rel = x - np.asarray(centre, np.float64)
    h = rel @ a
    radial = rel - h[..., None] * a
    r = np.linalg.norm(radial, axis=-1)
    unit_r = radial / np.where(r > 0, r, 1.0)[..., None]
    sgn = np.where(h >= 0, 1.0, -1.0)
    grad_r = unit_r
    grad_h = sgn[..., None] * a
    qr = r - _f(radius)
    qh = np.abs(h) - 0.5 * _f(height)
    pr, ph = np.maximum(qr, 0.0), np.maximum(qh, 0.0)
    out = np.hypot(pr, ph)
    d = out + np.minimum(np.maximum(qr, qh), 0.0)
    g_out = (pr[..., None] * grad_r + ph[..., None] * grad_h) / np.where(out > 0, out, 1.0)[
        ..., None
    ]
    g_in = np.where((qr > qh)[..., None], grad_r, grad_h)
    grad = np.where((out > 0)[..., None], g_out, g_in)
    return d, grad


def cylinder_region(x, centre, axis, radius, height) -> np.ndarray:
    """Which formula gives the cylinder SDF gradient at x (...,), int: 0 radial
    (``grad r``: inside nearer the side, or outside beside it), 1 axial (``grad |h|``:
    inside nearer a cap, or outside above / below it), 2 rim (outside, both positive).

    The SDF is C1 across 0-2 and 1-2 boundaries and across the surface, but has a kink
    (the medial surface inside, the rim edge) where 0 meets 1 directly.
    """
    x = np.asarray(x, np.float64)
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    rel = x - np.asarray(centre, np.float64)
    h = rel @ a
    r = np.linalg.norm(rel - h[..., None] * a, axis=-1)
    qr, qh = r - _f(radius), np.abs(h) - 0.5 * _f(height)
    rim = (qr > 0) & (qh > 0)
    radial = np.where((qr <= 0) & (qh <= 0), qr > qh, qh <= 0)
    return np.where(rim, 2, np.where(radial, 0, 1))


def _single_cylinder(scene):
    n_cyl = np.asarray(scene.cylinder_radii).shape[0]
    if n_cyl != 1 or scene.num_primitives != 1:
        raise ValueError(
            f"the NumPy oracle supports a scene of exactly one cylinder, got {n_cyl} "
            f"cylinder(s) among {scene.num_primitives} primitive(s)"
        )
    return (np.asarray(scene.cylinder_centres[0], np.float64),
            np.asarray(scene.cylinder_axes[0], np.float64),
            _f(scene.cylinder_radii[0]), _f(scene.cylinder_heights[0]))


def sphere_distance(problem, x) -> tuple[np.ndarray, np.ndarray]:
    """Clearance ``d`` (..., S) [m] of the sphere centres x (..., S, 3) to the
    (single-cylinder) scene, ``sdf(x) - radius``, and to the other arm's fixed spheres,
    ``||x - c_f|| - radius - r_f`` (the nearer of the two), and ``grad d`` (..., S, 3)."""
    if np.asarray(problem.self_pairs).shape[0]:
        raise ValueError("the NumPy oracle has no self-collision pairs; got "
                         f"{np.asarray(problem.self_pairs).shape[0]}")
    d, g = cylinder_sdf(x, *_single_cylinder(problem.scene))
    cf = np.asarray(problem.other_centres, np.float64)
    if cf.shape[0]:
        rel = x[..., :, None, :] - cf                                # (..., S, F, 3)
        dist = np.linalg.norm(rel, axis=-1)
        gap = dist - np.asarray(problem.other_radii, np.float64)
        k = np.argmin(gap, axis=-1)
        gf = np.take_along_axis(gap, k[..., None], -1)[..., 0]
        nf = np.take_along_axis(rel / dist[..., None], k[..., None, None], -2)[..., 0, :]
        g = np.where((gf < d)[..., None], nf, g)
        d = np.minimum(d, gf)
    return d - np.asarray(problem.chain.sphere_radii, np.float64), g


def collision_cost(d, eps, d_clear, form: str) -> np.ndarray:
    """c(d): eq. 16 (``form="original"``) or eq. 17 (``"proposed"``) [m]."""
    d = np.asarray(d, np.float64)
    eps, d_clear = _f(eps), _f(d_clear)
    if form == "original":
        return np.where(d < 0, -d + 0.5 * eps,
                        np.where(d <= eps, (d - eps) ** 2 / (2.0 * eps), 0.0))
    if form == "proposed":
        return np.where(d < d_clear, 0.5 * eps * (d - eps) ** 2, 0.0)
    raise ValueError(f"form must be 'original' or 'proposed', got {form!r}")


def collision_cost_derivative(d, eps, d_clear, form: str) -> np.ndarray:
    """c'(d) of eq. 16 / eq. 17 (dimensionless): original ``-1`` (d < 0),
    ``(d - eps)/eps`` (0 <= d <= eps), 0; proposed ``eps (d - eps)`` (d < d_clear), 0."""
    d = np.asarray(d, np.float64)
    eps, d_clear = _f(eps), _f(d_clear)
    if form == "original":
        return np.where(d < 0, -1.0, np.where(d <= eps, (d - eps) / eps, 0.0))
    if form == "proposed":
        return np.where(d < d_clear, eps * (d - eps), 0.0)
    raise ValueError(f"form must be 'original' or 'proposed', got {form!r}")


# --------------------------------------------------------------------------------------
# Trajectory helpers and the ring potential (black box)
# --------------------------------------------------------------------------------------
def _full(xi, q0, q1) -> np.ndarray:
    xi = np.asarray(xi, np.float64)
    return np.concatenate([np.asarray(q0, np.float64)[None], xi,
                           np.asarray(q1, np.float64)[None]], axis=0)


def _derivatives(x, dt):
    """Centred first and second differences at the interior samples."""
    xp = (x[2:] - x[:-2]) / (2.0 * dt)
    xpp = (x[2:] - 2.0 * x[1:-1] + x[:-2]) / (dt * dt)
    return xp, xpp


def _eq6(vel, acc, grad, val):
    """``||v|| ((I - v^ v^T) grad - val kappa)``, ``kappa = ||v||^-2 (I - v^ v^T) acc``,
    over the last axis; zero where ``v = 0``."""
    speed = np.linalg.norm(vel, axis=-1)
    moving = speed > 0
    vhat = vel / np.where(moving, speed, 1.0)[..., None]

    def proj(w):
        return w - np.sum(vhat * w, axis=-1, keepdims=True) * vhat

    kappa = proj(acc) / np.where(moving, speed * speed, 1.0)[..., None]
    out = speed[..., None] * (proj(grad) - val[..., None] * kappa)
    return np.where(moving[..., None], out, 0.0)


_ring_potential_jit = jax.jit(rs.ring_potential)
_U_CHUNK = 2048


def ring_potential(problem, q) -> np.ndarray:
    """U(q) [J] (..., ) by the black box :func:`chompjax.ring_step.ring_potential`
    (value only)."""
    q = np.asarray(q, np.float64)
    flat = q.reshape(-1, q.shape[-1])
    out = []
    for i in range(0, flat.shape[0], _U_CHUNK):  # fixed chunk size: one compiled shape
        c = flat[i : i + _U_CHUNK]
        c = np.concatenate([c, np.repeat(c[-1:], _U_CHUNK - c.shape[0], axis=0)])
        out.append(np.asarray(_ring_potential_jit(problem, c)))
    u = np.concatenate(out)[: flat.shape[0]] if out else np.zeros(0)
    return u.reshape(q.shape[:-1])


def ring_potential_gradient_fd(problem, q, h: float = 1e-6) -> np.ndarray:
    """grad U (..., m) [J/rad] by central finite differences of the U value (step h)."""
    q = np.asarray(q, np.float64)
    m = q.shape[-1]
    steps = h * np.eye(m)
    qs = np.concatenate([q[..., None, :] + steps, q[..., None, :] - steps], axis=-2)
    u = ring_potential(problem, qs)
    return (u[..., :m] - u[..., m:]) / (2.0 * h)


# --------------------------------------------------------------------------------------
# Functional values (NumPy) and gradients (hand-derived)
# --------------------------------------------------------------------------------------
def _params(params):
    return _f(params.dt), _f(params.eps), _f(params.d_clear), params.cost_form


def obstacle_cost(problem, params, xi) -> float:
    """F_obs (eq. 15), discretised as in :mod:`chompjax.functional` [m^2]."""
    dt, eps, d_clear, form = _params(params)
    x = sphere_centres(problem.chain, _full(xi, problem.q_start, problem.q_goal))
    d, _ = sphere_distance(problem, x[1:-1])
    speed = np.linalg.norm((x[2:] - x[:-2]) / (2.0 * dt), axis=-1)
    return float(np.sum(collision_cost(d, eps, d_clear, form) * speed) * dt)


def min_clearance(problem, xi) -> float:
    """Smallest sphere clearance over the whole trajectory (incl. start, goal) [m]."""
    x = sphere_centres(problem.chain, _full(xi, problem.q_start, problem.q_goal))
    return float(np.min(sphere_distance(problem, x)[0]))


def energy_cost(problem, params, xi) -> float:
    """F_energy (eq. 5) [J rad] with U from the black box."""
    dt = _f(params.dt)
    q = _full(xi, problem.q_start, problem.q_goal)
    speed = np.linalg.norm((q[2:] - q[:-2]) / (2.0 * dt), axis=-1)
    return float(np.sum(ring_potential(problem, q[1:-1]) * speed) * dt)


def smoothness_cost(xi, q_start, q_goal, dt, kind: str = "velocity") -> float:
    """F_smooth: 1/2 sum ||dQ/dt||^2 dt (velocity) or 1/2 sum ||d2Q/dt2||^2 dt
    (acceleration, start and goal repeated)."""
    dt = _f(dt)
    q = _full(xi, q_start, q_goal)
    if kind == "velocity":
        v = np.diff(q, axis=0) / dt
        return float(0.5 * np.sum(v * v) * dt)
    q = np.concatenate([q[:1], q, q[-1:]], axis=0)
    a = (q[2:] - 2.0 * q[1:-1] + q[:-2]) / (dt * dt)
    return float(0.5 * np.sum(a * a) * dt)


def obstacle_functional_gradient(problem, params, xi) -> np.ndarray:
    """grad F_obs (n, m) at the interior waypoints (per unit time; the autodiff gradient
    of the discrete F_obs approximates this times dt):
    ``sum_b J_b^T ||x'|| [(I - x'^ x'^T) c'(d) grad sdf - c kappa]``."""
    dt, eps, d_clear, form = _params(params)
    q = _full(xi, problem.q_start, problem.q_goal)
    x = sphere_centres(problem.chain, q)                       # (n+2, S, 3)
    _, jac = sphere_jacobians(problem.chain, q[1:-1])          # (n, S, 3, m)
    d, gd = sphere_distance(problem, x[1:-1])
    c = collision_cost(d, eps, d_clear, form)
    grad_c = collision_cost_derivative(d, eps, d_clear, form)[..., None] * gd
    xp, xpp = _derivatives(x, dt)
    f = _eq6(xp, xpp, grad_c, c)                               # (n, S, 3)
    return np.einsum("tsim,tsi->tm", jac, f)


def energy_functional_gradient(problem, params, xi, h: float = 1e-6) -> np.ndarray:
    """grad F_energy (n, m), paper eq. 6 (per unit time; the autodiff gradient of the
    discrete F_energy approximates this times dt):
    ``||xi'|| ((I - xi'^ xi'^T) grad U - U kappa)``, grad U by central differences."""
    dt = _f(params.dt)
    q = _full(xi, problem.q_start, problem.q_goal)
    u = ring_potential(problem, q[1:-1])
    grad_u = ring_potential_gradient_fd(problem, q[1:-1], h)
    qp, qpp = _derivatives(q, dt)
    return _eq6(qp, qpp, grad_u, u)


def smoothness_gradient(xi, q_start, q_goal, dt, kind: str = "velocity") -> np.ndarray:
    """Exact gradient (n, m) of the discrete F_smooth: ``(A xi + b) / dt`` (velocity,
    ``A = tridiag(-1, 2, -1)``) or ``(A xi + b) / dt^3`` (acceleration, ``A = K^T K`` with
    K the second-difference matrix of the start/goal-padded trajectory)."""
    dt = _f(dt)
    q = _full(xi, q_start, q_goal)
    if kind == "velocity":
        return (2.0 * q[1:-1] - q[:-2] - q[2:]) / dt
    q = np.concatenate([q[:1], q, q[-1:]], axis=0)
    a = q[2:] - 2.0 * q[1:-1] + q[:-2]                          # (n+2, m): K xi + e
    return (a[:-2] - 2.0 * a[1:-1] + a[2:]) / dt**3


def smoothness_functional_gradient(xi, q_start, q_goal, dt, kind: str = "velocity"):
    """Functional gradient of F_smooth per unit time: ``-xi''`` (velocity) or
    ``xi''''`` (acceleration), discretised; equals :func:`smoothness_gradient` / dt."""
    return smoothness_gradient(xi, q_start, q_goal, dt, kind) / _f(dt)


def objective(problem, params, xi) -> tuple[float, float, float, float, float, float]:
    """(U, F_obs, F_smooth, F_energy, min clearance, max x_d) as in
    :func:`chompjax.functional.objective` (U and x_d values from the black-box ring
    model, everything else in NumPy)."""
    f_obs = obstacle_cost(problem, params, xi)
    f_smooth = smoothness_cost(xi, problem.q_start, problem.q_goal, params.dt,
                               params.smoothness)
    f_energy = energy_cost(problem, params, xi)
    u = _f(params.w_c) * f_obs + _f(params.w_s) * f_smooth + _f(params.w_e) * f_energy
    xd = np.asarray(rs.deformation(problem, np.asarray(xi, np.float64)))
    return u, f_obs, f_smooth, f_energy, min_clearance(problem, xi), float(np.max(xd))


# --------------------------------------------------------------------------------------
# Metric, joint-limit projection and the NumPy CHOMP loop
# --------------------------------------------------------------------------------------
def metric_dense(n: int, kind: str = "velocity") -> np.ndarray:
    """A = K^T K for unit dt (n, n): tridiag(-1, 2, -1) or the pentadiagonal
    acceleration metric (start and goal repeated)."""
    if kind == "velocity":
        return 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    k = np.zeros((n + 2, n))
    for i in range(n):
        k[i : i + 3, i] = [1.0, -2.0, 1.0]
    return k.T @ k


def project_joint_limits(xi, lower, upper, a_inv: np.ndarray, passes: int = 4) -> np.ndarray:
    """NumPy version of :func:`chompjax.functional.project_joint_limits` (A^-1 given)."""
    xi = np.array(xi, np.float64)
    n, m = xi.shape
    lo = np.broadcast_to(np.asarray(lower, np.float64), (m,))
    hi = np.broadcast_to(np.asarray(upper, np.float64), (m,))
    cols = np.arange(m)
    with np.errstate(invalid="ignore"):
        for _ in range(passes):
            viol = np.where(xi > hi, xi - hi, np.where(xi < lo, xi - lo, 0.0))
            t = np.argmax(np.abs(viol), axis=0)
            v = viol[t, cols]
            col = a_inv[:, t]                                       # A^-1 e_t per joint
            xi = xi - col * (v / col[t, cols])
    return np.clip(xi, lo, hi)


def chomp_numpy(problem, params, iters: int | None = None, xi_init=None) -> rs.StepResult:
    """Plain NumPy covariant CHOMP (eq. 2) with the oracle gradients: the same update,
    scaling, clip, joint-limit projection, stopping rule and best-iterate choice as
    :func:`chompjax.ring_step.solve_step` (``optimizer="chomp"`` only).

    Each iteration: ``g = dt (w_c grad F_obs + w_s grad F_smooth + w_e grad F_energy)``
    (the functional gradients times dt ~ the autodiff gradient of the discrete U), then
    ``g *= dt`` (``dt^3`` for the acceleration prior), ``upd = -(1/eta) A^-1 g`` (dense
    solve), ``upd *= min(1, max_step / max|upd|)``, ``xi = project(xi + upd)``.

    Args:
      problem, params: as for ``solve_step`` (scalar params).
      iters: iteration cap (default ``params.max_iters``); ``params.min_iters`` and
        ``rel_tol`` as in the solver.
      xi_init: start trajectory (n, m); default the straight line.

    Returns:
      A :class:`chompjax.functional.StepResult` of NumPy values.
    """
    if params.optimizer != "chomp":
        raise ValueError(f"chomp_numpy supports optimizer='chomp' only, got {params.optimizer!r}")
    iters = params.max_iters if iters is None else int(iters)
    n = params.n
    dt, eta, max_step = _f(params.dt), _f(params.eta), _f(params.max_step)
    w_c, w_s, w_e, rel_tol = _f(params.w_c), _f(params.w_s), _f(params.w_e), _f(params.rel_tol)
    q0 = np.asarray(problem.q_start, np.float64)
    q1 = np.asarray(problem.q_goal, np.float64)
    if xi_init is None:
        s = np.arange(1, n + 1) / (n + 1)
        xi = q0 + s[:, None] * (q1 - q0)
    else:
        xi = np.array(xi_init, np.float64)
    kind = params.smoothness
    a_inv = np.linalg.inv(metric_dense(n, kind))
    grad_scale = dt if kind == "velocity" else dt**3
    lower = np.asarray(problem.chain.lower, np.float64)
    upper = np.asarray(problem.chain.upper, np.float64)

    def value(xi):
        u = (w_c * obstacle_cost(problem, params, xi)
             + w_s * smoothness_cost(xi, q0, q1, dt, kind)
             + w_e * energy_cost(problem, params, xi))
        return u, min_clearance(problem, xi)

    def gradient(xi):
        g = w_c * obstacle_functional_gradient(problem, params, xi)
        g = g + w_s * smoothness_functional_gradient(xi, q0, q1, dt, kind)
        if w_e != 0.0:
            g = g + w_e * energy_functional_gradient(problem, params, xi)
        return g * dt

    best_xi, best_u, prev_u, found, it, n_clip = xi, np.inf, np.inf, False, 0, 0
    while True:
        u, clear = value(xi)
        g = gradient(xi) * grad_scale
        free = clear > 0.0
        if free and u < best_u:
            best_xi, best_u = xi, u
        upd = -(a_inv @ g) / eta
        clipped = np.max(np.abs(upd)) > max_step
        upd = upd * min(1.0, max_step / max(np.max(np.abs(upd)), 1e-30))
        new_xi = project_joint_limits(xi + upd, lower, upper, a_inv)
        converged = abs(u - prev_u) <= rel_tol * abs(u) and free
        it += 1
        found = found or free
        stop = converged and it >= params.min_iters
        if not stop:
            xi = new_xi
            n_clip += int(clipped)
        prev_u = u
        if it >= iters or stop:
            break
    u_last, clear_last = value(xi)
    free_last = clear_last > 0.0
    if (free_last and u_last < best_u) or not (found or free_last):
        best_xi = xi
    u, f_obs, f_smooth, f_energy, clear, xd = objective(problem, params, best_xi)
    return rs.StepResult(
        trajectory=_full(best_xi, q0, q1),
        objective=np.float64(u),
        obstacle_cost=np.float64(f_obs),
        smoothness_cost=np.float64(f_smooth),
        energy_cost=np.float64(f_energy),
        iterations=np.int64(it),
        converged=np.bool_(stop),
        clipped_fraction=np.float64(n_clip / max(it, 1)),
        collision_free=np.bool_(clear > 0.0),
        min_clearance=np.float64(clear),
        max_deformation=np.float64(xd),
    )
