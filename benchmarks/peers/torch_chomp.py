"""The CHOMP step objective (without the ring energy term) and one covariant iteration
in PyTorch, with forward kinematics from pytorch-kinematics and gradients by autograd.

Peer for ``benchmarks/bench_functional.py``. Mirrors :mod:`chompjax.functional`:

* ``Q = [q_start; xi; q_goal]``; FK of every chain link by pk's ``SerialChain`` of the
  same URDF (arm base link to grasp frame, ``end_only=False``), then the arm base pose;
* the same collision spheres (``chain.sphere_centres`` in the frame of link
  ``chain.sphere_link``, radii ``chain.sphere_radii``) and the exact cylinder SDF;
* ``F_obs = sum c(d) ||x'|| dt`` with eq. 17 on the interior waypoints, ``F_smooth``
  (velocity prior), ``U = w_c F_obs + w_s F_smooth`` -- NO ring energy term (eqs. 7-14
  are ~700 lines of chompjax code; not ported);
* update ``xi + clip(-(1/eta) A^-1 (dt g))`` with a dense precomputed ``A^-1`` (like the
  NumPy oracle; torch has no banded solver) and the 4-pass A^-1-metric joint-limit
  projection, then clipping.
"""

from __future__ import annotations

import numpy as np
import pytorch_kinematics as pk
import torch
from pytorch_kinematics.urdf_parser_py.xml_reflection import core as _pk_xml

from chompjax import robots as rb

_pk_xml.on_error = lambda m: None


def _safe_norm(v: torch.Tensor) -> torch.Tensor:
    sq = (v * v).sum(-1)
    small = sq <= 0.0
    return torch.where(small, torch.zeros_like(sq), torch.sqrt(torch.where(small, 1.0, sq)))


class TorchChomp:
    """One CHOMP iteration (value + autograd grad + covariant update + projection)."""

    def __init__(self, robot, robot_name: str, arm: str, problem, params, n: int,
                 dtype=torch.float64):
        self.dtype = dtype
        t = lambda x: torch.tensor(np.asarray(x, np.float64), dtype=dtype)
        text = rb.read_urdf(robot.urdf_path).encode()
        links = robot.link_names(arm)
        root = rb.BUILTIN_ROBOTS[robot_name].arms[arm][0]
        self.pk_chain = pk.build_serial_chain_from_urdf(text, links[-1], root).to(dtype=dtype)
        pk_joints = self.pk_chain.get_joint_parameter_names()
        if list(pk_joints) != list(robot.joint_names(arm)):
            raise ValueError(f"pk joint order {pk_joints} != {robot.joint_names(arm)}")
        chain = problem.chain
        self.links = links
        self.sphere_link = np.asarray(chain.sphere_link)
        self.used = sorted(set(self.sphere_link.tolist()))
        self.sphere_local = t(chain.sphere_centres)
        self.radii = t(chain.sphere_radii)
        self.base_rot, self.base_pos = t(chain.base_rot), t(chain.base_pos)
        sc = problem.scene
        if np.asarray(sc.cylinder_radii).shape[0] != 1 or sc.num_primitives != 1:
            raise ValueError("the torch peer supports a single-cylinder scene")
        self.c_centre, a = t(sc.cylinder_centres[0]), t(sc.cylinder_axes[0])
        self.c_axis = a / torch.linalg.norm(a)
        self.c_radius, self.c_height = float(sc.cylinder_radii[0]), float(sc.cylinder_heights[0])
        self.q0, self.q1 = t(problem.q_start), t(problem.q_goal)
        self.lower, self.upper = t(chain.lower), t(chain.upper)
        f = lambda x: float(np.asarray(x))
        self.w_c, self.w_s = f(params.w_c), f(params.w_s)
        self.eps, self.d_clear, self.dt = f(params.eps), f(params.d_clear), f(params.dt)
        self.eta, self.max_step = f(params.eta), f(params.max_step)
        a_mat = 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
        self.a_inv = t(np.linalg.inv(a_mat))
        # sphere index groups per link (gather once)
        self.groups = [(k, torch.tensor(np.flatnonzero(self.sphere_link == k)))
                       for k in self.used]
        self.order = torch.tensor(np.argsort(np.concatenate(
            [np.flatnonzero(self.sphere_link == k) for k in self.used]), kind="stable"))

    # -- pieces ------------------------------------------------------------------------
    def sphere_centres(self, q: torch.Tensor) -> torch.Tensor:
        fk = self.pk_chain.forward_kinematics(q, end_only=False)
        parts = []
        for k, idx in self.groups:
            m = fk[self.links[k]].get_matrix()                      # (T, 4, 4) base frame
            r, p = m[:, :3, :3], m[:, :3, 3]
            loc = self.sphere_local[idx]                            # (s, 3)
            parts.append(torch.einsum("tij,sj->tsi", r, loc) + p[:, None])
        x = torch.cat(parts, 1)[:, self.order]                      # (T, S, 3) base frame
        return x @ self.base_rot.T + self.base_pos

    def cylinder_sdf(self, x: torch.Tensor) -> torch.Tensor:
        rel = x - self.c_centre
        h = rel @ self.c_axis
        r = _safe_norm(rel - h[..., None] * self.c_axis)
        qr = r - self.c_radius
        qh = h.abs() - 0.5 * self.c_height
        out = _safe_norm(torch.stack([qr.clamp(min=0.0), qh.clamp(min=0.0)], -1))
        return out + torch.minimum(torch.maximum(qr, qh), torch.zeros_like(qr))

    def objective(self, xi: torch.Tensor):
        q = torch.cat([self.q0[None], xi, self.q1[None]], 0)
        x = self.sphere_centres(q)
        d = self.cylinder_sdf(x) - self.radii
        dd = d[1:-1]
        active = dd < self.d_clear
        c = torch.where(active, 0.5 * self.eps * (torch.where(active, dd, self.eps)
                                                   - self.eps) ** 2, torch.zeros_like(dd))
        speed = _safe_norm((x[2:] - x[:-2]) / (2.0 * self.dt))
        f_obs = (c * speed).sum() * self.dt
        v = (q[1:] - q[:-1]) / self.dt
        f_smooth = 0.5 * (v * v).sum() * self.dt
        return self.w_c * f_obs + self.w_s * f_smooth, d.min()

    def project(self, xi: torch.Tensor, passes: int = 4) -> torch.Tensor:
        cols = torch.arange(xi.shape[1])
        for _ in range(passes):
            viol = torch.where(xi > self.upper, xi - self.upper,
                               torch.where(xi < self.lower, xi - self.lower,
                                           torch.zeros_like(xi)))
            t = viol.abs().argmax(0)
            v = viol[t, cols]
            col = self.a_inv[:, t]
            xi = xi - col * (v / col[t, cols])
        return torch.maximum(torch.minimum(xi, self.upper), self.lower)

    def iteration(self, xi: torch.Tensor):
        """One CHOMP iteration: (new xi, U, min clearance)."""
        xi_v = xi.detach().requires_grad_(True)
        u, clear = self.objective(xi_v)
        (g,) = torch.autograd.grad(u, xi_v)
        with torch.no_grad():
            g = g * self.dt
            upd = -(self.a_inv @ g) / self.eta
            upd = upd * min(1.0, self.max_step / max(float(upd.abs().max()), 1e-30))
            new = self.project(xi + upd)
        return new, u.detach(), clear.detach()
