"""Analytic self-checks of the physics replay (:mod:`chompjax.physics`).

The replay decides whether a plan inserts the ring and how far it stretches it. These
checks put the replay's own ring, contact and grip model (the same MuJoCo options, contact
parameters and flex ring as :func:`chompjax.physics.build_model`) into cases whose answer
is known without it:

* :func:`taut_loop_check`: a ring held taut round the cylinder by fixed grippers settles to
  the perimeter of the convex hull of the grasp points and the disk of radius R + t/2 (the
  taut loop), started from a wider shape that is not the answer;
* :func:`capstan_check`: a strand wrapped an angle theta round the cylinder, one end under a
  constant tension T_A and the other pulled with a slowly growing T_B, slips when
  T_B / T_A = exp(mu theta) (the capstan equation, Euler-Eytelwein);
* :func:`release_check`: a ring slightly stretched round the cylinder and let go stays on
  it (winds once, between top and bottom, comes to rest);
* :func:`ending_floor_check`: a ring held at the end pose of least stretch that sec. 4.2's
  ending allows (:func:`chompjax.ending_strain_floor`) settles to that floor's strains;
* :func:`sliding_loop_check`: a ring running through two fixed eyelets ahead of the
  cylinder (the sliding grasp) settles to the taut loop through the eyelets' centres.

Units: metres, newtons, seconds. Frame: the cylinder's (origin at the centre of its top
face, z out of the top).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from chompjax import physics
from chompjax import ring_energy as re
from chompjax.ending_floor import ending_strain_floor

__all__ = ["capstan_check", "convex_hull_perimeter", "ending_floor_check", "release_check",
           "sliding_loop_check", "taut_loop_check"]


def convex_hull_perimeter(points: np.ndarray, R: float, n_circle: int = 4096) -> float:
    """Perimeter [m] of the convex hull of the xy ``points`` (K, 2) and the disk of radius
    ``R`` about the origin (the disk sampled at ``n_circle`` angles; error < R (pi /
    n_circle)^2 / 2). Andrew's monotone chain."""
    a = np.linspace(0.0, 2 * np.pi, n_circle, endpoint=False)
    p = np.concatenate([np.asarray(points, float)[:, :2],
                        R / np.cos(np.pi / n_circle) * np.stack([np.cos(a), np.sin(a)], 1)])
    p = p[np.lexsort((p[:, 1], p[:, 0]))]

    def half(pts):
        h = []
        for q in pts:
            while len(h) >= 2 and physics._cross2(h[-1] - h[-2], q - h[-2]) <= 0:
                h.pop()
            h.append(q)
        return h[:-1]

    hull = np.array(half(p) + half(p[::-1]))
    return float(np.sum(np.linalg.norm(np.roll(hull, -1, axis=0) - hull, axis=1)))


def _run(rm: physics.RingModel, seconds: float) -> float:
    """Step ``seconds`` (swivel eyelets turned to the ring every 10 ms, as the replay
    turns them at each plan sample); returns the largest vertex speed at the end [m/s]."""
    import mujoco

    every = max(1, int(round(0.01 / rm.dt)))
    for i in range(int(round(seconds / rm.dt))):
        if rm.swivel and i % every == 0:
            physics.swivel_eyelets(rm)
        mujoco.mj_step(rm.model, rm.data)
    v = rm.data.qvel[rm.vert_dadr].reshape(-1, 3)
    return float(np.linalg.norm(v, axis=1).max())


def _arc(a: np.ndarray, b: np.ndarray, r: float, k: int, z: float, through: float):
    """k points on the circle of radius r at height z, strictly between the polar angles of
    a and b, on the way that passes the angle ``through`` [rad]."""
    a0, a1 = math.atan2(a[1], a[0]), math.atan2(b[1], b[0])
    d = (a1 - a0) % (2 * np.pi)                         # counter-clockwise sweep
    if (through - a0) % (2 * np.pi) > d:                # ``through`` lies the other way
        d -= 2 * np.pi
    ang = a0 + d * np.arange(1, k + 1) / (k + 1)
    return np.stack([r * np.cos(ang), r * np.sin(ang), np.full(k, z)], 1)


def _hold_and_settle(rm: physics.RingModel, g: tuple, rw: float, z: float,
                     settle_s: float) -> tuple[np.ndarray, float]:
    """Hold the ring at the grasp points ``g`` (gl_in, gl_out, gr_in, gr_out) [m], its free
    strands started on the circle of radius ``rw`` [m] at height ``z`` [m] (s_out round the
    front, s_in round the back), and settle ``settle_s`` [s]. Returns the vertex
    positions (N, 3) [m] and the final largest vertex speed [m/s]."""
    s = physics.start_segments(rm, *g)
    held = physics._hold_targets(rm, *s)
    n = len(rm.hold_left)
    k = (rm.n_vert - 2 * n) // 2
    s_out = _arc(s[1], s[3], rw, k, z, 0.0)             # gl_out -> front -> gr_out
    s_in = _arc(s[2], s[0], rw, k, z, np.pi)            # gr_in -> back -> gl_in
    physics.set_ring_shape(rm, np.concatenate([held[:n], s_out, held[n:], s_in]))
    physics._set_grip(rm, physics._grip_poses_at(rm, *g), hoops=True)
    speed = _run(rm, settle_s)
    return rm.data.flexvert_xpos.copy(), speed


def taut_loop_check(ring: re.Ring | str = "pr2-paper", R: float = 0.05, h: float = 0.2, *,
                    side_gap: float = 0.015, settle_s: float = 1.0, **model_kw) -> dict:
    """Hold a ring round the cylinder with two fixed grippers beside it (grasp pieces along
    x, centred at x = 0, y = +-(R + t/2 + ``side_gap``), z = -h/3) and let it settle.

    Each strand holds half the ring (eq. 1), so both are taut round the cylinder: s_out
    round the front, s_in round the back. They start on circles 15 mm wider than the
    cylinder (stretched beyond the answer) and contract onto it. Returns the simulated
    centre-line perimeter, the taut-loop perimeter (:func:`convex_hull_perimeter` of the
    grasp points and the disk of radius R + t/2), their difference [m], the final speed
    and the model's numerics."""
    ring = physics.resolve_ring(ring)
    t, g_w = float(ring.thickness), float(ring.g_w)
    rm = physics.build_model(ring, R, h, (0.0, 0.0, -9.81), **model_kw)
    y, z = R + t / 2 + side_gap, -h / 3
    gl_in, gl_out = np.array([-g_w / 2, y, z]), np.array([g_w / 2, y, z])
    g = (gl_in, gl_out, gl_in * [1, -1, 1], gl_out * [1, -1, 1])
    p, speed = _hold_and_settle(rm, g, R + t / 2 + 0.015, z, settle_s)
    sim = physics._perimeter(p)
    ref = convex_hull_perimeter(np.stack(g), R + t / 2)
    return {"perimeter_m": sim, "taut_loop_m": ref, "error_m": sim - ref,
            "strain": sim / rm.rest_perimeter - 1, "final_speed_m_s": speed,
            "winding_number": physics.winding_number(p), "dt_s": rm.dt,
            "n_elements": rm.n_vert}


def sliding_loop_check(ring: re.Ring | str = "pr2-paper", R: float = 0.05, h: float = 0.2, *,
                       x: float = 0.07, y: float = 0.03, z: float = -0.025,
                       settle_s: float = 1.0, **model_kw) -> dict:
    """The ring through two fixed eyelets (``build_model(grasp="sliding")``) at (x, +-y,
    z) [m], ahead of the cylinder, settles: it slides through them until the tension is
    the same round the whole loop, which is then the taut loop through the eyelets'
    centres (:func:`convex_hull_perimeter` of the two points and the disk of radius R +
    t/2; its length is the planner's eq. 9 with the grasp points at the eyelets and no
    grasp width). Started 15 mm wide round the back, the chord between the eyelets on an
    arc. Returns the simulated and the taut-loop perimeter [m], their difference, the
    strain, the largest ring-to-eyelet distance [m], the final speed and the numerics."""
    ring = physics.resolve_ring(ring)
    t, g_w = float(ring.thickness), float(ring.g_w)
    rm = physics.build_model(ring, R, h, (0.0, 0.0, -9.81), grasp="sliding", **model_kw)
    gl_in = np.array([x - float(ring.eyelet_at) * g_w, y, z])   # the eyelet at (x, y, z)
    gl_out = gl_in + [g_w, 0.0, 0.0]
    g = (gl_in, gl_out, gl_in * [1, -1, 1], gl_out * [1, -1, 1])
    p, speed = _hold_and_settle(rm, g, R + t / 2 + 0.015, z, settle_s)
    sim = physics._perimeter(p)
    ref = convex_hull_perimeter(np.array([[x, y, z], [x, -y, z]]), R + t / 2)
    return {"perimeter_m": sim, "taut_loop_m": ref, "error_m": sim - ref,
            "hoop_alignment": hoop_alignment(rm),
            "strain": sim / rm.rest_perimeter - 1, "final_speed_m_s": speed,
            "off_eyelet_m": physics._grip_error(rm, physics._grip_poses_at(rm, *g)),
            "eyelet_radius_m": rm.eyelet_radius,
            "winding_number": physics.winding_number(p), "dt_s": rm.dt,
            "n_elements": rm.n_vert}


def ring_axis_through(p: np.ndarray, c: np.ndarray, reach: float) -> np.ndarray:
    """The simulated ring's straight way through the eyelet at ``c`` (3,) [m], horizontal,
    unit (3,): the bisector of the directions from ``c`` to the first vertices of the
    closed polyline ``p`` (N, 3) [m] farther than ``reach`` [m] from it on either side of
    the vertex nearest ``c`` (where a frictionless swivel settles: no moment about its
    pin)."""
    n = len(p)
    i = int(np.argmin(np.sum((p - c) ** 2, axis=1)))

    def out(sign):
        j = i
        while np.linalg.norm(p[j % n] - c) <= reach and abs(j - i) < n // 2:
            j += sign
        v = (p[j % n] - c)[:2]
        return v / np.linalg.norm(v)

    v = out(1) - out(-1)
    return np.append(v / np.linalg.norm(v), 0.0)


def hoop_alignment(rm: physics.RingModel, reach: float = 0.012) -> np.ndarray:
    """|cos| of the angle between each eyelet's hoop axis and the simulated ring's straight
    way through it (:func:`ring_axis_through`, ``reach`` [m] out), (2,): 1 when the hoop
    lies along the ring."""
    p = rm.data.flexvert_xpos
    pos, axes = rm.data.mocap_pos, physics._x_axis(rm.data.mocap_quat)
    return np.array([abs(float(axes[k] @ ring_axis_through(p, pos[k], reach)))
                     for k in range(2)])


def _strand_xml(N: int, s_e: float, r_c: float, mass: float, k_e: float, dt: float,
                R: float, h: float, friction: float) -> str:
    """An open 1D flex strand (N vertices) beside the replay's cylinder, zero gravity."""
    contact = physics.contact_attrs(dt, friction)
    return f"""<mujoco model="chompjax-capstan">
  {physics.option_xml(dt, (0.0, 0.0, 0.0))}
  <worldbody>
    <geom name="cylinder" type="cylinder" pos="0 0 {-h / 2:.9g}" size="{R:.9g} {h / 2:.9g}"
          {contact}/>
    <flexcomp name="strand" type="grid" dim="1" count="{N} 1 1" spacing="{s_e:.9g} 1 1"
              radius="{r_c - 2 * physics.MARGIN:.9g}" mass="{mass:.9g}" pos="0 0 {2 * h + 1:.6g}">
      <edge stiffness="{k_e:.9g}" damping="{0.02 * k_e * dt:.6g}"/>
      <contact condim="3" {contact} selfcollide="none"/>
    </flexcomp>
  </worldbody>
</mujoco>"""


def _wrap_path(R: float, theta: float, tail: float, n: int) -> tuple[np.ndarray, np.ndarray,
                                                                      np.ndarray]:
    """n points along a strand wrapped ``theta`` clockwise round the circle of radius R,
    starting at the top (angle pi/2), with straight tangent tails of length ``tail``; and
    the unit pull directions at the two ends (away from the cylinder along the tails)."""
    L = 2 * tail + R * theta
    s = np.linspace(0.0, L, n)
    tA = np.array([1.0, 0.0])                          # travel direction at the start
    b = np.pi / 2 - theta
    tB = np.array([math.sin(b), -math.cos(b)])         # travel direction at the end
    pA = np.array([0.0, R])
    pB = R * np.array([math.cos(b), math.sin(b)])
    pts = []
    for si in s:
        if si < tail:
            pts.append(pA - (tail - si) * tA)
        elif si <= tail + R * theta:
            a = np.pi / 2 - (si - tail) / R
            pts.append(R * np.array([math.cos(a), math.sin(a)]))
        else:
            pts.append(pB + (si - tail - R * theta) * tB)
    return np.array(pts), -tA, tB


def capstan_check(mu: float = 0.6, theta: float = math.pi, *, ring: re.Ring | str = "pr2-paper",
                  R: float = 0.05, T_A: float = 0.5, ramp_s: float = 6.0,
                  slip_m: float = 0.005, n_vert: int = 40, dt: float | None = None) -> dict:
    """The capstan equation in the replay's contact model.

    A strand of the ring's section and modulus wraps ``theta`` [rad] round the cylinder at
    mid height. End A is pulled with a constant T_A [N], end B with T_B(t) growing linearly
    from T_A to 1.5 exp(mu theta) T_A over ``ramp_s``. The strand slips when end A has been
    dragged ``slip_m`` towards the cylinder; the ratio T_B / T_A there is compared with
    exp(mu theta). Returns the measured and the analytic ratio and their relative error
    (None if it never slipped)."""
    import mujoco

    ring = physics.resolve_ring(ring)
    t = float(ring.thickness)
    h = 0.2
    tail = 0.05
    path, uA, uB = _wrap_path(R + t / 2, theta, tail, n_vert)
    L = 2 * tail + (R + t / 2) * theta
    s_e = L / (n_vert - 1)
    r_c = min(t / 2, 0.5 * (s_e - 4e-4) / 1.2)
    EA = float(ring.youngs_modulus) * 0.25 * math.pi * t * t
    k_e = EA / s_e
    mass = physics.MASS_SCALE * float(ring.density) * 0.25 * math.pi * t * t * L
    if dt is None:
        dt = physics.default_timestep(mass / physics.MASS_SCALE / n_vert, k_e)
    grow = t / 2 - r_c
    m = mujoco.MjModel.from_xml_string(
        _strand_xml(n_vert, s_e, r_c, mass, k_e, dt, R + grow, h, mu))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    qadr, dadr = physics._vertex_addresses(m, n_vert, "strand")
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"strand_{i}") for i in (0, n_vert - 1)]
    pos0 = np.array([d.xpos[b] for b in range(m.nbody)])
    body = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"strand_{i}") for i in range(n_vert)]
    # each vertex's slide joints measure displacement from its model position
    target = np.concatenate([path, np.full((n_vert, 1), -h / 2)], 1)
    d.qpos[qadr.ravel()] = (target - pos0[body]).ravel()
    mujoco.mj_forward(m, d)
    ratio_max = 1.5 * math.exp(mu * theta)
    FA = np.r_[uA * T_A, 0.0]
    every = max(1, int(round(0.002 / dt)))
    # pre-load: both ends at T_A until the strand is at rest on the cylinder
    d.xfrc_applied[ids[0], :3] = FA
    d.xfrc_applied[ids[1], :3] = np.r_[uB * T_A, 0.0]
    _settle_free(m, d, 0.3)
    a0 = d.flexvert_xpos[0].copy()
    n_steps = int(round(ramp_s / dt))
    for i in range(n_steps):
        ratio = 1.0 + (ratio_max - 1.0) * i / n_steps
        d.xfrc_applied[ids[1], :3] = np.r_[uB * T_A * ratio, 0.0]
        mujoco.mj_step(m, d)
        if i % every == 0 and np.dot(d.flexvert_xpos[0][:2] - a0[:2], -uA) > slip_m:
            ref = math.exp(mu * theta)
            return {"ratio": ratio, "capstan": ref, "rel_error": ratio / ref - 1,
                    "mu": mu, "theta": theta, "dt_s": dt, "n_vert": n_vert}
    return {"ratio": None, "capstan": math.exp(mu * theta), "rel_error": None,
            "mu": mu, "theta": theta, "dt_s": dt, "n_vert": n_vert}


def _settle_free(m, d, seconds: float) -> None:
    import mujoco

    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)


def release_check(ring: re.Ring | str = "pr2-paper", R: float = 0.05, h: float = 0.2, *,
                  strain: float = 0.03, z: float = -0.03, settle_s: float = 1.0,
                  **model_kw) -> dict:
    """A ring stretched by ``strain`` round the cylinder at height ``z`` [m], let go (no
    grip): it should stay on. The ring's rest perimeter is set so that the circle of radius
    R + t/2 stretches it by ``strain``. Returns the winding number, the z range, whether
    it flew off, the final strain and speed."""
    ring = physics.resolve_ring(ring)
    t = float(ring.thickness)
    L0c = 2 * math.pi * (R + t / 2) / (1 + strain)
    small = dataclasses.replace(ring, d_ring=L0c / math.pi - t, name=f"{ring.name}-small")
    rm = physics.build_model(small, R, h, (0.0, 0.0, -9.81), **model_kw)
    rm.data.eq_active[:] = 0
    a = 2 * np.pi * np.arange(rm.n_vert) / rm.n_vert
    rw = R + t / 2 + 0.002
    physics.set_ring_shape(rm, np.stack([rw * np.cos(a), rw * np.sin(a),
                                         np.full(rm.n_vert, z)], 1))
    record = physics._Recorder(rm)
    flew = physics._settle(rm, settle_s, record)
    p = rm.data.flexvert_xpos.copy()
    v = rm.data.qvel[rm.vert_dadr].reshape(-1, 3)
    return {"winding_number": physics.winding_number(p), "flew_off": bool(flew),
            "z_range_m": [float(p[:, 2].min()), float(p[:, 2].max())],
            "final_strain": physics._perimeter(p) / rm.rest_perimeter - 1,
            "final_speed_m_s": float(np.linalg.norm(v, axis=1).max()),
            "stays_on": bool(not flew and abs(physics.winding_number(p)) == 1
                             and p[:, 2].max() < 0 and p[:, 2].min() > -h)}


def ending_floor_check(ring: re.Ring | str = "pr2-paper", R: float = 0.05, h: float = 0.2, *,
                       y_min: float = 0.057, z: float = -0.025, settle_s: float = 1.0,
                       **model_kw) -> dict:
    """Hold a ring at the end pose of :func:`chompjax.ending_strain_floor` (the outside
    chord on the cylinder's front tangent, the grasp points at |y| = ``y_min`` [m] or
    where the floor puts them, the held pieces along x, at height ``z`` [m]) and let it
    settle: s_in starts on a circle 15 mm wider than the cylinder round the back and
    contracts onto it, s_out starts round the front and hangs slack (its rest length is
    longer than the chord). Returns the simulated s_in strain and perimeter strain beside
    the floor's ``strand`` and ``perimeter_held`` [-], the final speed and the model's
    numerics."""
    ring = physics.resolve_ring(ring)
    t, g_w = float(ring.thickness), float(ring.g_w)
    floor = ending_strain_floor(R, float(ring.d_ring), t, g_w, y_min)
    rm = physics.build_model(ring, R, h, (0.0, 0.0, -9.81), **model_kw)
    y, (xl, xr) = floor["y"], floor["x_out"]
    g = (np.array([xl - g_w, y, z]), np.array([xl, y, z]),
         np.array([xr - g_w, -y, z]), np.array([xr, -y, z]))
    p, speed = _hold_and_settle(rm, g, R + t / 2 + 0.015, z, settle_s)
    s_out_strain, s_in_strain = physics.strand_strains(rm, p[None])[0]
    return {"s_in_strain": float(s_in_strain), "s_out_strain": float(s_out_strain),
            "strain": physics._perimeter(p) / rm.rest_perimeter - 1,
            "floor_strand": floor["strand"], "floor_perimeter_held": floor["perimeter_held"],
            "floor_perimeter_taut": floor["perimeter"], "final_speed_m_s": speed,
            "winding_number": physics.winding_number(p), "dt_s": rm.dt,
            "n_elements": rm.n_vert}
