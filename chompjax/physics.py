"""Physics validation of a plan: replay it with an elastic ring in MuJoCo (issue 7).

The planner's success test (sec. 4.2) and its deformation ``x_d`` (eqs. 9-14) are estimates
from the grippers' positions. :func:`validate` replays a plan folder written by
``chompjax plan`` in a MuJoCo simulation of an elastic ring and measures whether the ring
really ends up around the cylinder and how far it was stretched.

Model (all in the cylinder frame of the plan: origin at the centre of the top face, z out of
the top, x the assembly direction; gravity is the world's -z expressed in that frame):

* the cylinder: a rigid ``cylinder`` geom (radius R, height h, friction 0.6) standing on a
  rigid base plane at z = -h (the table it stands on);
* the ring: ``flexcomp type="circle" dim="1"`` with N vertices (<= 48), centre-line rest
  perimeter ``L0c = pi (d_ring + t)``, tube radius t/2, edge stiffness ``N k`` so that the
  whole loop has ``k = E A0 / L0`` of eq. 8 (N springs in series), mass ``rho A0 L0c``;
* the grippers: each holds ``n_hold`` consecutive vertices (spanning the gripper width g_w)
  that are tied by ``connect`` equalities to mocap bodies, one per held vertex, driven along
  the planned grasp segment ``g_in -> g_out`` (linear interpolation in time between the plan
  samples), released at the end (``eq_active = 0``), then the ring settles. With a
  sliding grasp (``[holder] grasp = "sliding"``) each gripper is instead one mocap eyelet
  on its grasp segment (the holder's ``eyelet_at`` of the way out), across it, that the
  ring runs through (frictionless; its contacts switched off at the release).

The ring starts with its held pieces on the start grasp segments and the two free strands
as circular arcs bulging away from the ring's centre across gravity (a ring held flat at
two points: s_out ahead of the grippers, s_in behind them; gravity then lets them sag) if
the ring is slack there, or straight (stretched) if the grippers start farther apart than
the rest length; free vertices that would start inside the cylinder are moved onto its
top face (or radially out of its side).

Quasi-static scaling: vertex masses are multiplied by ``MASS_SCALE`` = 10 and gravity divided
by 10 (same weight, 10x inertia), which lets the stiff loop run at dt ~ 1e-4 s (see
shared/notes/environment.md). Dynamics are therefore slowed ~3x (sqrt 10) but forces and
the static equilibria are unchanged. Solver: ``implicitfast``, Newton, contact ``solref``
time constant 2 dt, ``solimp`` 0.95-0.99, margin 0.2 mm, grip ``solimp`` 0.99-0.9999.

MJX's JAX backend does not implement flex ("Flex not implemented"), so MuJoCo's C engine
runs this simulation.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import tomllib

import numpy as np

from chompjax import ring_energy as re
from chompjax.robots import EYELETS

MASS_SCALE = 10.0
MAX_ELEMENTS = 48
FRICTION = 0.6
#: bending springs are matched to the ring's EI at a bend of this angle per vertex [rad]
BEND_MATCH_RAD = 1.0
#: The stated tolerance of the planner's deformation model while the ring is taut:
#: |simulated stretch - x_d| <= STRETCH_TOL_ABS + STRETCH_TOL_REL * |x_d| [m].
STRETCH_TOL_ABS = 0.010
STRETCH_TOL_REL = 0.15
#: taut = the simulated perimeter exceeds its rest length by this strain
TAUT_STRAIN = 0.01
#: contact margin of each geom [m]. A flex ring rests on a geom at the sum of the two
#: margins (MuJoCo's flex contacts ignore ``gap``; measured: 0.4 mm with 0.2 mm each, 0 with
#: none), so the flex's collision radius is the tube radius less 2 MARGIN (``build_model``)
MARGIN = 2e-4
#: contact (and grip) solref time constant [s]: a physical stiffness, not tied to the time
#: step, so that the refinement check at half dt changes the numerics only (measured: with
#: 2 dt, the capstan check at mu 0.6 slipped 7 % early at dt = 1e-4 s and 25 % early at
#: 5e-5 s); >= 2 dt at every default time step (<= 1e-4 s)
CONTACT_TIMECONST = 2e-4
#: the grip fades over this time at the release [s] (``simulate``); 0 = let go at once
RELEASE_S = 0.0
#: a sliding grasp's eyelet (:func:`_eyelet_xml`): EYELET_SEGMENTS capsules of radius
#: EYELET_CAPSULE [m] round a circle that leaves EYELET_GAP [m] between the ring's tube
#: and the capsules, with Coulomb friction EYELET_FRICTION (0: condim 1). Measured
#: (``replay_checks.sliding_loop_check``, 96 vertices at half the step): with 1 mm
#: capsules the ring hitched on the rim and settled 35 mm longer than the taut loop, with
#: 0.5 mm 0.4 mm. Frictionless: the ideal eyelet; pr2-paper's plan replayed with 0.3
#: loses its catch (docs/validation.md, "A sliding grasp")
EYELET_SEGMENTS = 8
EYELET_CAPSULE = 5e-4
EYELET_GAP = 1.5e-3
EYELET_FRICTION = 0.0
GRASPS = ("firm", "sliding")


# --------------------------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------------------------


def _check_ring(ring: re.Ring) -> re.Ring:
    for f in ("d_ring", "thickness", "youngs_modulus", "density"):
        v = float(np.asarray(getattr(ring, f)))
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"ring {ring.name!r}: {f} must be positive and finite, got {v!r}")
    g = float(np.asarray(ring.g_w))
    if not np.isfinite(g) or g < 0:
        raise ValueError(f"ring {ring.name!r}: g_w must be >= 0, got {g!r}")
    return ring


def resolve_ring(ring, default: re.Ring | None = None) -> re.Ring:
    """A ring from a preset name, a :class:`~chompjax.ring_energy.Ring`, a TOML file with a
    ``[ring]`` table (same fields as a scenario's ``[ring]``), or ``None`` (``default``).

    Raises:
        ValueError: unknown preset, bad TOML or non-positive size / modulus / density.
        FileNotFoundError: a path that does not exist.
    """
    from chompjax.scenario import _ring

    if ring is None:
        if default is None:
            raise ValueError("no ring given and no default ring")
        return _check_ring(default)
    if isinstance(ring, re.Ring):
        return _check_ring(ring)
    if isinstance(ring, (str, os.PathLike)):
        s = os.fspath(ring)
        if s in re.RINGS:
            return _check_ring(re.RINGS[s])
        if os.path.isfile(s):
            try:
                with open(s, "rb") as f:
                    d = tomllib.load(f)
            except tomllib.TOMLDecodeError as err:
                raise ValueError(f"ring file {s!r} is not valid TOML: {err}") from err
            if not isinstance(d.get("ring"), dict):
                raise ValueError(f"ring file {s!r} has no [ring] table")
            return _check_ring(_ring(d["ring"]))
        if s.endswith(".toml") or os.sep in s:
            raise FileNotFoundError(f"ring file not found: {s!r}")
        raise ValueError(f"unknown ring {s!r}: use a preset {sorted(re.RINGS)} or a TOML file "
                         "with a [ring] table")
    raise ValueError(f"ring must be a preset name, a Ring or a TOML file, got {type(ring)}")


# --------------------------------------------------------------------------------------------
# model
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class RingModel:
    model: object
    data: object
    n_vert: int
    hold_left: np.ndarray  # vertex indices held by the left gripper (gl_in -> gl_out)
    hold_right: np.ndarray  # vertex indices held by the right gripper (gr_out -> gr_in)
    rest_perimeter: float  # centre-line rest perimeter L0c [m]
    edge_stiffness: float
    vertex_mass: float  # real (unscaled) vertex mass [kg]
    dt: float
    bend_stiffness: float
    cyl_geom: int
    vert_qadr: np.ndarray  # (n_vert, 3) qpos addresses
    vert_dadr: np.ndarray
    vert_pos0: np.ndarray  # (n_vert, 3) model positions
    contact_radius: float  # the tube radius MuJoCo collides [m] (t/2 unless refined)
    friction: float
    grasp: str = "firm"  # "firm" (held vertices) or "sliding" (the ring through eyelets)
    eyelet_geoms: tuple = ()  # the eyelets' capsule geoms (sliding grasp)
    eyelet_radius: float = 0.0  # an eyelet's centre-line radius [m] (sliding grasp)
    eyelet_at: float = re.EYELET_AT  # where on each grasp segment (sliding grasp) [-]
    swivel: bool = False  # the eyelets turn to the ring (``build_model(eyelet="swivel")``)


def _f(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.atleast_1d(x))


def _strand(a, b, length, bulge, k):
    """k interior points equally spaced along a path from a to b of the given length: a
    circular arc bulging along ``bulge`` (unit, perpendicular to b - a) when the length exceeds
    the chord, else the straight segment."""
    c = float(np.linalg.norm(b - a))
    u = np.arange(1, k + 1) / (k + 1)
    if c < 1e-9 or length <= c * (1 + 1e-6):
        return a + u[:, None] * (b - a)
    # s / c = theta / (2 sin(theta / 2)), theta in (0, 2 pi): bisection
    ratio = length / c
    lo, hi = 1e-9, 2 * np.pi - 1e-9
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if mid / (2 * np.sin(mid / 2)) < ratio:
            lo = mid
        else:
            hi = mid
    th = 0.5 * (lo + hi)
    r = c / (2 * np.sin(th / 2))
    e = (b - a) / c
    mid = 0.5 * (a + b)
    centre = mid - bulge * r * np.cos(th / 2)  # the arc's far point lies at +bulge
    # a is at angle pi/2 + th/2 in the (e, bulge) basis, b at pi/2 - th/2
    angs = 0.5 * np.pi + 0.5 * th - u * th
    return centre + r * (np.cos(angs)[:, None] * e + np.sin(angs)[:, None] * bulge)


def contact_attrs(dt: float, friction: float = FRICTION) -> str:
    """The MuJoCo contact attributes shared by the cylinder, the base and the ring: Coulomb
    ``friction`` (sliding, torsional, rolling), a ``solref`` time constant of
    ``max(CONTACT_TIMECONST, 2 dt)`` [s], ``solimp`` 0.95-0.99 and a ``MARGIN`` (0.2 mm)
    margin per geom."""
    if not (np.isfinite(friction) and friction >= 0):
        raise ValueError(f"friction must be >= 0 and finite, got {friction!r}")
    return (f'friction="{friction:.6g} 0.005 0.0001" solref="{contact_timeconst(dt):.6g} 1" '
            f'solimp="0.95 0.99 0.001" margin="{MARGIN:.6g}"')


def contact_timeconst(dt: float) -> float:
    """The contact and grip solref time constant [s] at time step ``dt``."""
    return max(CONTACT_TIMECONST, 2.0 * dt)


def option_xml(dt: float, gravity) -> str:
    """The replay's ``<option>``: dt, implicitfast, Newton, gravity [m/s^2], an elliptic
    friction cone (the capstan check, ``replay_checks.capstan_check``, measured: at mu 0.6
    over theta = pi the slip ratio is 9.5 % below e^(mu theta) with it, 17 % with MuJoCo's
    default pyramidal cone; at mu 0.3 both within 5 %)."""
    return (f'<option timestep="{dt:.6g}" integrator="implicitfast" solver="Newton" '
            f'cone="elliptic" gravity="{_f(gravity)}" iterations="50" ls_iterations="20"/>')


def element_count(ring: re.Ring, n_elements: int | None = None) -> tuple[int, float]:
    """The ring's number of flex elements N and its contact (tube) radius [m].

    By default N = min(48, the most MuJoCo accepts at the tube radius t/2: spacing >=
    1.2 t + 0.4 mm). A larger ``n_elements`` (the refinement check) shrinks the contact
    radius to what that spacing allows; :func:`build_model` then grows the cylinder by the
    difference, so the centre line still touches it at t/2 from its surface."""
    t = float(ring.thickness)
    L0c = math.pi * (float(ring.d_ring) + t)
    n_max = int(L0c / (1.2 * t + 4e-4))
    N = min(MAX_ELEMENTS, n_max) if n_elements is None else int(n_elements)
    if N < 8:
        raise ValueError(f"ring {ring.name!r}: {N} elements (thickness {t} m, perimeter "
                         f"{L0c} m); at least 8 are needed")
    r_c = min(0.5 * t, 0.5 * (L0c / N - 4e-4) / 1.2)
    if r_c < 0.1 * t:
        raise ValueError(f"ring {ring.name!r}: {N} elements leave a contact radius of "
                         f"{r_c * 1e3:.2f} mm, below a tenth of the thickness; use fewer")
    return N, r_c


def default_timestep(vertex_mass: float, edge_stiffness: float) -> float:
    """dt = min(1e-4, 0.4 sqrt(MASS_SCALE m_v / k_e)) [s], rounded to two digits (the
    stability rule of the environment notes)."""
    dt = min(1e-4, 0.4 * math.sqrt(MASS_SCALE * vertex_mass / edge_stiffness))
    return float(f"{dt:.2g}")


def _scene_xml(dt, gravity, R, h, grow, contact, body: str, equality: str) -> str:
    """Cylinder (radius R + grow, top at z = grow) on a base plane, plus ``body``."""
    L = 4 * max(R, h, 0.2)
    return f"""<mujoco model="chompjax-ring">
  {option_xml(dt, gravity)}
  <worldbody>
    <geom name="base" type="plane" pos="0 0 {-h - grow:.9g}" size="{L:.6g} {L:.6g} 0.01"
          {contact}/>
    <geom name="cylinder" type="cylinder" pos="0 0 {-h / 2:.9g}"
          size="{R + grow:.9g} {h / 2 + grow:.9g}" {contact}/>
{body}  </worldbody>
  <equality>
{equality}  </equality>
</mujoco>"""


def _grip_xml(pos0, hold_l, hold_r, tc) -> tuple[str, str]:
    """Mocap bodies at the held vertices and the ``connect`` equalities tying them."""
    mocaps, eqs = [], []
    for side, idx in (("l", hold_l), ("r", hold_r)):
        for j, v in enumerate(idx):
            mocaps.append(f'    <body name="hold_{side}{j}" mocap="true" pos="{_f(pos0[v])}">'
                          '<geom type="sphere" size="0.001" contype="0" conaffinity="0" '
                          'group="1"/></body>\n')
            eqs.append(f'    <connect name="grip_{side}{j}" body1="ring_{v}" body2="hold_{side}{j}"'
                       f' anchor="0 0 0" solref="{tc:.6g} 1" solimp="0.99 0.9999 0.001"/>\n')
    return "".join(mocaps), "".join(eqs)


def eyelet_radius(thickness: float) -> float:
    """Centre-line radius [m] of a sliding grasp's eyelet for a ring of ``thickness`` [m]:
    the tube radius, :data:`EYELET_GAP` and the capsule radius."""
    return 0.5 * float(thickness) + EYELET_GAP + EYELET_CAPSULE


def _eyelet_xml(rho: float, dt: float) -> str:
    """Two mocap eyelets ``eye_l``, ``eye_r``: :data:`EYELET_SEGMENTS` capsules round a
    circle of radius ``rho`` [m] in the body's yz plane (the ring runs along its x), with
    :data:`EYELET_FRICTION` (0: frictionless, condim 1; priority over the flex's friction),
    the contacts' solref and solimp as the cylinder's. Mocap bodies do not collide with
    the cylinder or the base."""
    ang = 2 * np.pi * np.arange(EYELET_SEGMENTS + 1) / EYELET_SEGMENTS
    yz = rho * np.stack([np.cos(ang), np.sin(ang)], 1)
    fr = (f'condim="3" friction="{EYELET_FRICTION:.6g} 0.005 0.0001"' if EYELET_FRICTION > 0
          else 'condim="1"')
    attrs = (f'priority="1" {fr} solref="{contact_timeconst(dt):.6g} 1" '
             f'solimp="0.95 0.99 0.001" margin="{MARGIN:.6g}"')
    caps = "".join(f'<geom type="capsule" size="{EYELET_CAPSULE:.6g}" fromto="0 '
                   f'{_f(yz[j])} 0 {_f(yz[j + 1])}" {attrs}/>' for j in range(EYELET_SEGMENTS))
    return "".join(f'    <body name="eye_{side}" mocap="true" pos="0 {0.3 * k:.3g} 1">{caps}'
                   '</body>\n' for k, side in ((1, "l"), (-1, "r")))


def _add_bending(spec, ring: re.Ring, pos0, s_e: float, dt: float) -> float:
    """Second-neighbour tendons acting only in compression (below their rest chord): a 1D
    flex has no bending stiffness and the slack strands would fold like a string. k_b
    matches the beam energy EI theta^2 / (2 s) of a bend theta* = 1 rad at one vertex
    (chord shortening s theta^2 / 4). Returns k_b [N/m]."""
    t = float(ring.thickness)
    EI = float(ring.youngs_modulus) * math.pi * t**4 / 64
    k_b = 16 * EI / s_e**3 / BEND_MATCH_RAD**2
    N = len(pos0)
    for i in range(N):
        spec.body(f"ring_{i}").add_site(name=f"v{i}", size=[t / 4, 0, 0], group=3)
    for i in range(N):
        j = (i + 2) % N
        chord = float(np.linalg.norm(pos0[j] - pos0[i]))
        td = spec.add_tendon(name=f"bend{i}", stiffness=k_b, springlength=[chord, 10.0],
                             damping=0.02 * k_b * dt)
        td.wrap_site(f"v{i}")
        td.wrap_site(f"v{j}")
    return k_b


def build_model(ring: re.Ring, R: float, h: float, gravity, *, n_elements: int | None = None,
                dt: float | None = None, bending: bool = True, friction: float = FRICTION,
                grasp: str = "firm", eyelet: str = "fixed"):
    """The MuJoCo model of the cylinder, the ring and the gripper mocap bodies.

    Args:
        ring: the ring (sizes [m], E [Pa], density [kg/m^3]).
        R, h: cylinder radius and height [m]; gravity: (3,) [m/s^2] in the cylinder frame.
        n_elements: flex elements (default :func:`element_count`).
        dt: time step [s] (default :func:`default_timestep`).
        bending: add the bending tendons (:func:`_add_bending`).
        friction: Coulomb friction of the ring on the cylinder and the base.
        grasp: ``"firm"`` (each gripper holds n_hold vertices) or ``"sliding"`` (each
            gripper is an eyelet the ring runs through, :func:`_eyelet_xml`).
        eyelet: a sliding grasp's eyelets ``"fixed"`` (the hoop across the grasp
            segment) or ``"swivel"`` (turned about the cylinder axis to the taut loop's
            direction at each plan sample, :func:`swivel_eyelets`).

    Returns a :class:`RingModel` (mocap bodies at the vertices' model positions; move the
    vertices with :func:`set_ring_shape`)."""
    import mujoco

    ring = _check_ring(ring)
    if grasp not in GRASPS:
        raise ValueError(f"grasp must be one of {GRASPS}, got {grasp!r}")
    if eyelet not in EYELETS:
        raise ValueError(f"eyelet must be one of {EYELETS}, got {eyelet!r}")
    d_ring, t, g_w = float(ring.d_ring), float(ring.thickness), float(ring.g_w)
    L0c = math.pi * (d_ring + t)
    N, r_c = element_count(ring, n_elements)
    n_hold = max(2, int(round(g_w / (L0c / N))) + 1)
    if (N - 2 * n_hold) % 2:
        N -= 1
    s_e = L0c / N
    if N - 2 * n_hold < 4:
        raise ValueError(f"gripper width {g_w} m too large for ring {ring.name!r}")
    mass = float(ring.density) * 0.25 * math.pi * t * t * L0c
    m_v, k_e = mass / N, N * float(re.ring_stiffness(ring))
    dt = default_timestep(m_v, k_e) if dt is None else float(dt)
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    g = np.asarray(gravity, float) / MASS_SCALE
    tc = contact_timeconst(dt)
    contact = contact_attrs(dt, friction)
    grow = 0.5 * t - r_c           # the cylinder is grown by what the tube radius lost
    flex = f"""    <flexcomp name="ring" type="circle" dim="1" count="{N + 1} 1 1"
              spacing="{s_e:.9g} 1 1" radius="{r_c - 2 * MARGIN:.9g}" mass="{MASS_SCALE * mass:.9g}"
              pos="0 0 {2 * h + 1:.6g}">
      <edge stiffness="{k_e:.9g}" damping="{0.02 * k_e * dt:.6g}"/>
      <contact condim="3" {contact} selfcollide="none"/>
    </flexcomp>
"""
    m0 = mujoco.MjModel.from_xml_string(_scene_xml(dt, g, R, h, grow, contact, flex, ""))
    d0 = mujoco.MjData(m0)
    mujoco.mj_kinematics(m0, d0)
    ids = [mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_BODY, f"ring_{i}") for i in range(N)]
    pos0 = d0.xpos[ids].copy()
    hold_l = np.arange(n_hold)
    start_r = n_hold + (N - 2 * n_hold) // 2
    hold_r = np.arange(start_r, start_r + n_hold)
    mocaps, eqs = (_grip_xml(pos0, hold_l, hold_r, tc) if grasp == "firm"
                   else (_eyelet_xml(eyelet_radius(t), dt), ""))
    spec = mujoco.MjSpec.from_string(_scene_xml(dt, g, R, h, grow, contact, flex + mocaps, eqs))
    k_b = _add_bending(spec, ring, pos0, s_e, dt) if bending else 0.0
    m = spec.compile()
    qadr, dadr = _vertex_addresses(m, N)
    eyes = (tuple(int(i) for i in np.flatnonzero(m.body_mocapid[m.geom_bodyid] >= 0))
            if grasp == "sliding" else ())                 # every mocap geom is an eyelet
    return RingModel(m, mujoco.MjData(m), N, hold_l, hold_r, L0c, k_e, m_v, dt, k_b,
                     mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "cylinder"), qadr, dadr,
                     pos0, r_c, friction, grasp, eyes,
                     eyelet_radius(t) if grasp == "sliding" else 0.0,
                     float(ring.eyelet_at), grasp == "sliding" and eyelet == "swivel")


def _vertex_addresses(m, N: int, name: str = "ring"):
    """qpos and dof addresses (N, 3) of the flex vertices' slide joints (axes x, y, z)."""
    import mujoco

    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{name}_{i}") for i in range(N)]
    qadr = np.array([[m.jnt_qposadr[m.body_jntadr[b] + a] for a in range(3)] for b in ids])
    dadr = np.array([[m.jnt_dofadr[m.body_jntadr[b] + a] for a in range(3)] for b in ids])
    axes = np.array([m.jnt_axis[m.body_jntadr[ids[0]] + a] for a in range(3)])
    if not np.allclose(axes, np.eye(3)):
        raise RuntimeError("unexpected flex vertex joint axes")
    return qadr, dadr


def _hold_targets(rm: RingModel, gl_in, gl_out, gr_in, gr_out) -> np.ndarray:
    """Target positions (..., 2 n_hold, 3) of the held vertices at grasp points (..., 3)
    (one pose or a plan's tracks): left gl_in -> gl_out, right gr_out -> gr_in (the
    ring's vertex order)."""
    gl_in, gl_out, gr_in, gr_out = (np.asarray(p, float)[..., None, :]
                                    for p in (gl_in, gl_out, gr_in, gr_out))
    u = np.linspace(0.0, 1.0, len(rm.hold_left))[:, None]
    return np.concatenate([gl_in + u * (gl_out - gl_in), gr_out + u * (gr_in - gr_out)], -2)


def _quat_x_to(u: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), (..., 4), turning the x axis onto the directions
    ``u`` (..., 3) by the shortest rotation (half a turn about z for u = -x)."""
    u = u / np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-12)
    q = np.concatenate([1.0 + u[..., :1], np.zeros_like(u[..., :1]), -u[..., 2:3],
                        u[..., 1:2]], -1)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(n > 1e-9, q / np.maximum(n, 1e-12), np.array([0.0, 0.0, 0.0, 1.0]))


def _grip_poses_at(rm: RingModel, gl_in, gl_out, gr_in, gr_out) -> np.ndarray:
    """The grippers' mocap poses at grasp points (..., 3): for a firm grasp the held
    vertices' target positions (..., 2 n_hold, 3) (:func:`_hold_targets`; points, no
    orientation), for a sliding one the eyelets' position and quaternion (..., 2, 7), on
    each grasp segment (``rm.eyelet_at`` of the way out), across it."""
    if rm.grasp == "firm":
        return _hold_targets(rm, gl_in, gl_out, gr_in, gr_out)
    pos = np.stack([re.eyelet_point(gl_in, gl_out, rm.eyelet_at),
                    re.eyelet_point(gr_in, gr_out, rm.eyelet_at)], -2)
    quat = _quat_x_to(np.stack([gl_out - gl_in, gr_out - gr_in], -2))
    return np.concatenate([pos, quat], -1)


def _set_grip(rm: RingModel, pose: np.ndarray, hoops: bool | None = None) -> None:
    """Put the grippers' mocap bodies at ``pose`` (:func:`_grip_poses_at`, one sample):
    (M, 3) positions, or (M, 7) with the quaternions (renormalised after interpolation);
    ``hoops``: set the quaternions too (default: unless the eyelets swivel, which
    :func:`swivel_eyelets` turns)."""
    rm.data.mocap_pos[:] = pose[:, :3]
    if pose.shape[1] == 7 and (not rm.swivel if hoops is None else hoops):
        q = pose[:, 3:]
        rm.data.mocap_quat[:] = q / np.linalg.norm(q, axis=1, keepdims=True)


def _x_axis(q: np.ndarray) -> np.ndarray:
    """The x axes (..., 3) of unit quaternions (w, x, y, z) (..., 4)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)


#: a swivel eyelet turns at most this far [rad] each time :func:`swivel_eyelets` turns it
#: (each plan sample: 10-30 ms): a real swivel turns with the ring's pull, not at once
SWIVEL_STEP = np.radians(5.0)


def _unit2(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def taut_loop_direction(e, o, r: float) -> np.ndarray | None:
    """The unit direction (3,), horizontal, in which the taut loop through the eyelet
    ``e`` and the other eyelet ``o`` (3,) [m] round the circle of radius ``r`` [m] about the z
    axis passes ``e`` (plan view, the loop being the convex hull of the circle and the two
    points, as eq. 9's taut loop): the bisector of the hull's edges into and out of ``e``
    (each a tangent to the circle, or the chord to ``o``). A frictionless swivel settles
    there, where the ring's pull on either side has no moment about its pin. None where
    ``e`` is no corner of the hull (over the circle, or inside the hull of the circle and
    ``o``): no taut loop bends there."""
    e2, o2 = np.asarray(e, float)[:2], np.asarray(o, float)[:2]
    d = float(np.linalg.norm(e2))
    if d <= r:
        return None
    a, b = math.atan2(e2[1], e2[0]), math.acos(r / d)
    nxt = r * np.array([math.cos(a + b), math.sin(a + b)])    # counter-clockwise round the
    prv = r * np.array([math.cos(a - b), math.sin(a - b)])    # hull: e -> nxt ... prv -> e
    if np.linalg.norm(o2) > r:
        o_next = _cross2(nxt - e2, o2 - e2) < 0         # o right of e -> nxt: the chord is
        o_prev = _cross2(e2 - prv, o2 - prv) < 0        # the hull's edge out of e (into e)
        if o_next and o_prev:
            return None
        nxt, prv = (o2 if o_next else nxt), (o2 if o_prev else prv)
    v = _unit2(e2 - prv) + _unit2(nxt - e2)
    return np.append(_unit2(v), 0.0)


def _cross2(u, v) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def eyelet_kind(rm: RingModel) -> str | None:
    """``"fixed"`` or ``"swivel"`` for a sliding grasp's eyelets, None for a firm grasp."""
    return ("swivel" if rm.swivel else "fixed") if rm.grasp == "sliding" else None


def swivel_eyelets(rm: RingModel, step: float = SWIVEL_STEP) -> None:
    """Turn each eyelet's hoop about the cylinder axis (z of the replay's frame) towards
    :func:`taut_loop_direction` there (round the circle of radius R plus the ring's
    collision radius), by at most ``step`` [rad], the nearer way (a hoop is the same turned
    half a turn); kept where no taut loop bends at the eyelet. A hoop on a pin along the
    cylinder's axis at the cross-bar's end (a swivel) settles there under a taut ring's
    pull; the fixed hoop holds the ring along the grasp segment, and where the loop leaves
    the eyelet at an angle to it (beside the cylinder's front) the ring bends round the
    hoop. The direction is the taut loop's, not the simulated ring's: turned to the ring's
    own direction (its vertices next to the eyelet, or three eyelet radii out), the ring
    of twice the vertices jammed in the turning hoop (docs/validation.md, "A swivel
    eyelet")."""
    r = float(rm.model.geom_size[rm.cyl_geom, 0]) + rm.contact_radius
    pos, now = rm.data.mocap_pos, _x_axis(rm.data.mocap_quat)
    for k in range(len(pos)):
        v, a = taut_loop_direction(pos[k], pos[1 - k], r), now[k]
        if v is None or np.hypot(a[0], a[1]) < 1e-9:
            continue
        turn = np.arctan2(a[0] * v[1] - a[1] * v[0], a[0] * v[0] + a[1] * v[1])
        turn = (turn + 0.5 * np.pi) % np.pi - 0.5 * np.pi     # the nearer way: |turn| <= pi/2
        ang = np.arctan2(a[1], a[0]) + np.clip(turn, -step, step)
        rm.data.mocap_quat[k] = _quat_x_to(np.array([np.cos(ang), np.sin(ang), 0.0]))


def _grip_error(rm: RingModel, pose: np.ndarray) -> float:
    """How far the ring is from its grip now [m]: a firm grasp's largest held-vertex
    distance from its target (slip), a sliding one's largest distance from an eyelet's
    centre to the ring's polyline (the ring off an eyelet when above its radius)."""
    p = rm.data.flexvert_xpos
    if rm.grasp == "firm":
        held = np.concatenate([rm.hold_left, rm.hold_right])
        return float(np.linalg.norm(p[held] - pose[:, :3], axis=1).max())
    a, e = p[None], np.roll(p, -1, axis=0)[None] - p[None]
    c = pose[:, None, :3]
    u = np.clip(np.sum((c - a) * e, -1) / np.maximum(np.sum(e * e, -1), 1e-18), 0.0, 1.0)
    return float(np.linalg.norm(a + u[..., None] * e - c, axis=-1).min(axis=1).max())


def grip_limit(rm: RingModel, g_w: float) -> float:
    """The grip error [m] above which the ring has left its grip (:func:`_grip_error`):
    max(g_w, 1 cm) of slip for a firm grasp, the eyelet's radius for a sliding one."""
    return max(float(g_w), 0.01) if rm.grasp == "firm" else rm.eyelet_radius


def start_segments(rm: RingModel, gl_in, gl_out, gr_in, gr_out) -> tuple:
    """The grasp segments the ring's start shape lays its held pieces on [m]: the grasp
    segments for a firm grasp; for a sliding one the same segments moved along themselves
    to centre on the eyelets (at ``rm.eyelet_at`` of the way out), so that the
    ring starts threaded through each eyelet's middle. Measured
    (``replay_checks.sliding_loop_check``): with the pieces on the grasp segments and the
    eyelets at 0.75 of them, the ring's edge ran through an eyelet 1.7 mm from a vertex
    and the ring left the eyelet within 20 ms (24 mm off it)."""
    if rm.grasp == "firm":
        return gl_in, gl_out, gr_in, gr_out
    out = []
    for a, b in ((gl_in, gl_out), (gr_in, gr_out)):
        shift = (rm.eyelet_at - 0.5) * (b - a)
        out += [a + shift, b + shift]
    return tuple(out)


def initial_shape(rm: RingModel, gl_in, gl_out, gr_in, gr_out, gravity,
                  cylinder: tuple | None = None) -> np.ndarray:
    """Vertex positions (N, 3): held pieces on the grasp segments, the free strands as arcs
    if the ring is slack (else straight) bulging away from the ring's centre in the plane
    across gravity (the shape of a ring held flat at two points: s_out ahead, s_in behind);
    gravity then lets them sag. With ``cylinder`` = (R, h, tube radius), free vertices
    that would start inside the cylinder are moved out of it."""
    gl_in, gl_out, gr_in, gr_out = start_segments(rm, gl_in, gl_out, gr_in, gr_out)
    held = _hold_targets(rm, gl_in, gl_out, gr_in, gr_out)
    n = len(rm.hold_left)
    left, right = held[:n], held[n:]
    k = (rm.n_vert - 2 * n) // 2
    piece = (np.linalg.norm(gl_out - gl_in) + np.linalg.norm(gr_in - gr_out))
    chord_a = np.linalg.norm(gr_out - gl_out)
    chord_b = np.linalg.norm(gl_in - gr_in)
    excess = rm.rest_perimeter - piece - chord_a - chord_b
    gdir = np.asarray(gravity, float)
    gdir = gdir / (np.linalg.norm(gdir) or 1.0)
    centre = held.mean(axis=0)

    def bulge(a, b):
        e = b - a
        e = e / (np.linalg.norm(e) or 1.0)
        v = np.cross(gdir, e)                      # across the chord, across gravity
        if np.linalg.norm(v) < 1e-6:               # chord along gravity: hang sideways
            v = np.cross(e, [1.0, 0.0, 0.0])
            if np.linalg.norm(v) < 1e-6:
                v = np.cross(e, [0.0, 1.0, 0.0])
        v = v / np.linalg.norm(v)
        return v if v @ (0.5 * (a + b) - centre) >= 0 else -v

    extra = max(excess, 0.0) / 2
    sa = _strand(left[-1], right[0], chord_a + extra, bulge(left[-1], right[0]), k)
    sb = _strand(right[-1], left[0], chord_b + extra, bulge(right[-1], left[0]), k)
    out = np.concatenate([left, sa, right, sb])
    if cylinder is not None:
        out = _outside_cylinder(out, *cylinder)
    return out


def _outside_cylinder(p: np.ndarray, R: float, h: float, r_tube: float) -> np.ndarray:
    """Free vertices inside the cylinder (grown by the tube radius) moved out of it: those
    over its footprint onto its top face (a slack strand held over the top lies on it),
    those only overlapping its side radially out. Without this a strand hanging over the
    top face starts inside the cylinder and the contact solver throws it out (a spurious
    stretch at t = 0)."""
    p = p.copy()
    r = np.hypot(p[:, 0], p[:, 1])
    Rg = R + r_tube
    inside = (r < Rg) & (p[:, 2] < r_tube) & (p[:, 2] > -h - r_tube)
    lift = inside & (r < R)
    push = inside & ~lift
    p[lift, 2] = r_tube
    s = np.where(r > 1e-12, Rg / np.maximum(r, 1e-12), 1.0)
    p[push, :2] *= s[push, None]
    return p


def set_ring_shape(rm: RingModel, pos: np.ndarray) -> None:
    import mujoco

    d = rm.data
    d.qpos[rm.vert_qadr.ravel()] = (pos - rm.vert_pos0).ravel()
    d.qvel[:] = 0
    mujoco.mj_forward(rm.model, d)


def _perimeter(p: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)))


def winding_number(p: np.ndarray) -> int:
    """Winding number of the closed polygon ``p`` (N, >=2) about the z axis (xy plane)."""
    a = np.arctan2(p[:, 1], p[:, 0])
    da = np.diff(np.concatenate([a, a[:1]]))
    da = (da + np.pi) % (2 * np.pi) - np.pi
    return int(round(float(np.sum(da)) / (2 * np.pi)))


# --------------------------------------------------------------------------------------------
# simulation: start, drive, release, settle
# --------------------------------------------------------------------------------------------


def ring_cylinder_contacts(rm: RingModel) -> tuple[int, float]:
    """Number of ring-cylinder contacts and the deepest penetration of the ring's tube into
    the cylinder [m] (0 if none), read from MuJoCo's contact list."""
    d = rm.data
    n = d.ncon
    if n == 0:
        return 0, 0.0
    g = np.stack([d.contact.geom1[:n], d.contact.geom2[:n]])
    on = np.any(g == rm.cyl_geom, axis=0)
    if not on.any():
        return 0, 0.0
    return int(on.sum()), float(max(0.0, -np.min(d.contact.dist[:n][on])))


class _Recorder:
    """Per-sample records of a replay (positions, perimeter, slip, contacts, speeds)."""

    KEYS = ("t_sim", "perimeter", "slip", "contacts", "penetration", "speed", "phase", "pos")

    def __init__(self, rm: RingModel):
        self.rm = rm
        self.rec = {k: [] for k in self.KEYS}

    def __call__(self, phase: str, slip) -> bool:
        """Record the current state; True if the ring has left the scene (non-finite or
        more than 2 m from the cylinder: it flew off)."""
        rm, d = self.rm, self.rm.data
        p = d.flexvert_xpos.copy()
        vel = d.qvel[rm.vert_dadr].reshape(-1, 3)
        n, pen = ring_cylinder_contacts(rm)
        for k, v in zip(self.KEYS, (float(d.time), _perimeter(p), slip, n, pen,
                                    float(np.linalg.norm(vel, axis=1).max()), phase, p)):
            self.rec[k].append(v)
        return not np.all(np.isfinite(p)) or np.abs(p).max() > 2.0


def _start(rm: RingModel, pts, gravity, cylinder) -> None:
    """The ring in its start shape (:func:`initial_shape`), the grippers on it."""
    import mujoco

    first = [p[0] for p in pts]
    set_ring_shape(rm, initial_shape(rm, *first, gravity, cylinder))
    _set_grip(rm, _grip_poses_at(rm, *first), hoops=True)   # across the segments at first
    mujoco.mj_forward(rm.model, rm.data)
    if rm.swivel:
        swivel_eyelets(rm)


def _drive(rm: RingModel, t, pts, speed: float, record: _Recorder) -> bool:
    """Move the grippers along the plan (linear between samples, ``speed`` x faster),
    recording at every plan sample. Returns True if the ring flew off."""
    import mujoco

    m, d = rm.model, rm.data
    # the grippers' poses at every plan sample (linear in the grasp points), interpolated
    # between two samples (the quaternions renormalised)
    targets = _grip_poses_at(rm, *pts)
    i, last = 0, len(t) - 1

    def at(tq):
        nonlocal i
        while i < last and t[i + 1] <= tq:
            i += 1
        if i >= last:
            return targets[-1]
        w = (tq - t[i]) / (t[i + 1] - t[i])
        return (1 - w) * targets[i] + w * targets[i + 1]

    for ts in t / speed:
        while d.time + 1e-12 < ts:
            _set_grip(rm, at(max(d.time * speed, t[0])))
            mujoco.mj_step(m, d)
        targ = at(max(d.time * speed, t[0]))
        _set_grip(rm, targ)
        if rm.swivel:
            swivel_eyelets(rm)
        if record("hold", _grip_error(rm, targ)):
            return True
    return False


def _release(rm: RingModel, release_s: float, record: _Recorder) -> bool:
    """Let go of the ring. With ``release_s`` > 0 the grip fades over that time, as a real
    gripper opens (the grip constraints' solref time constant grows geometrically 1000x),
    then the constraints are switched off (``eq_active = 0``). A sliding grasp's eyelets
    let go at once (their contacts switched off in the model). Returns True if it flew."""
    import mujoco

    m, d = rm.model, rm.data
    if rm.grasp == "sliding":
        m.geom_contype[list(rm.eyelet_geoms)] = 0
        m.geom_conaffinity[list(rm.eyelet_geoms)] = 0
        return False
    n = int(round(release_s / rm.dt))
    tc0 = m.eq_solref[:, 0].copy()
    every = max(1, int(round(0.01 / rm.dt)))
    flew = False
    for i in range(n):
        m.eq_solref[:, 0] = tc0 * 1000.0 ** ((i + 1) / n)
        mujoco.mj_step(m, d)
        if (i + 1) % every == 0 and record("release", None):
            flew = True
            break
    d.eq_active[:] = 0
    m.eq_solref[:, 0] = tc0
    return flew


def _settle(rm: RingModel, settle_s: float, record: _Recorder) -> bool:
    """Simulate ``settle_s`` without the grippers, recording every 10 ms. True if it flew."""
    import mujoco

    every = max(1, int(round(0.01 / rm.dt)))
    for i in range(int(round(settle_s / rm.dt))):
        mujoco.mj_step(rm.model, rm.data)
        if (i + 1) % every == 0 and record("settle", None):
            return True
    return False


def max_vertex_speed(rm: RingModel) -> float:
    """The fastest ring vertex's speed now [m/s] (inf when the state is not finite)."""
    vel = rm.data.qvel[rm.vert_dadr].reshape(-1, 3)
    return float(np.linalg.norm(vel, axis=1).max()) if np.all(np.isfinite(vel)) else math.inf


def simulate(rm: RingModel, arr: dict, *, speed: float = 1.0, settle_s: float = 1.0,
             gravity=(0.0, 0.0, -9.81), cylinder: tuple | None = None,
             release_s: float = RELEASE_S) -> dict:
    """Drive the grippers along the plan (played ``speed`` x faster), release over
    ``release_s`` [s], settle for ``settle_s`` [s].

    Returns the records (per plan sample while held, every 10 ms after), the final state,
    and whether the ring flew off."""
    d = rm.data
    t = np.asarray(arr["t"], float) - float(arr["t"][0])
    pts = [np.asarray(arr[k], float) for k in ("gl_in", "gl_out", "gr_in", "gr_out")]
    _start(rm, pts, gravity, cylinder)
    record = _Recorder(rm)
    wall0 = time.perf_counter()
    flew = _drive(rm, t, pts, speed, record)
    t_release = float(d.time)
    flew = flew or _release(rm, release_s, record) or _settle(rm, settle_s, record)
    wall = time.perf_counter() - wall0
    rec = record.rec
    after = np.asarray(rec["phase"]) != "hold"
    return {
        "strand_strain": strand_strains(rm, rec["pos"]),
        **{k: (np.asarray(v) if k != "slip" else v) for k, v in rec.items()},
        "final": d.flexvert_xpos.copy(),
        "final_speed": max_vertex_speed(rm),
        "release_max_speed": float(np.max(np.asarray(rec["speed"])[after])) if after.any()
        else None,
        "max_penetration": float(np.max(rec["penetration"])),
        "t_release": t_release,
        "T_drive": float(t[-1]) / speed,
        "flew": bool(flew),
        "wall_s": wall,
        "sim_s": float(d.time),
        "n_hold": len(rm.hold_left),
        "final_contacts": ring_cylinder_contacts(rm)[0],
    }


# --------------------------------------------------------------------------------------------
# validation: inputs, simulation, measures, report
# --------------------------------------------------------------------------------------------


def _runs(mask: np.ndarray, t: np.ndarray) -> list:
    out, i = [], 0
    while i < len(mask):
        if mask[i]:
            j = i
            while j + 1 < len(mask) and mask[j + 1]:
                j += 1
            out.append([float(t[i]), float(t[j])])
            i = j + 1
        else:
            i += 1
    return out


def plan_ring_state(arr: dict) -> re.RingState:
    """The per-sample ring state (T,) a plan's x_d was computed with (trajectory.npz's
    ``ring_in_caught`` / ``ring_out_front``; nothing caught where a plan lacks them)."""
    import jax.numpy as jnp

    n = len(np.asarray(arr["t"]))
    caught = np.asarray(arr.get("ring_in_caught", np.zeros(n, bool)), bool)
    front = np.asarray(arr.get("ring_out_front", np.zeros(n, bool)), bool)
    return re.RingState(in_caught=jnp.asarray(caught), out_front=jnp.asarray(front))


@dataclasses.dataclass(frozen=True)
class ReplayInputs:
    """What a replay needs from a plan folder: the trajectory arrays, report, scenario, the
    replayed ring, the cylinder (R, h [m]), gravity in its frame, the speed and settling."""

    folder: str
    arr: dict
    rep: dict
    sc: object
    ring: re.Ring
    R: float
    h: float
    gravity: np.ndarray
    speed: float
    settle_s: float

    @property
    def other_ring(self) -> bool:
        """True when the replayed ring is not the one the plan was made for."""
        return self.ring.name != self.sc.ring.name


def replay_inputs(folder, ring=None, realtime_factor=None, max_sim_seconds=None,
                  settle_s: float = 1.0) -> ReplayInputs:
    """Load and check a plan folder for :func:`validate` (see there for the arguments)."""
    from chompjax.report import load_plan_scenario

    folder = os.fspath(folder)
    arr, rep, sc = load_plan_scenario(folder, (
        "gl_in", "gl_out", "gr_in", "gr_out", "cylinder_frame", "cylinder_radius",
        "cylinder_height", "step", "x_d"))
    rg = resolve_ring(ring, sc.ring)
    if sc.holder is not None:           # the eyelets are the plan's holder's, any ring
        rg = dataclasses.replace(rg, eyelet_at=sc.holder.eyelet_at)
    R, h = float(arr["cylinder_radius"]), float(arr["cylinder_height"])
    if not (R > 0 and h > 0):
        raise ValueError(f"{folder!r}: cylinder radius/height must be positive ({R}, {h})")
    gravity = np.asarray(arr["cylinder_frame"], float).T @ np.array([0.0, 0.0, -9.81])
    t = np.asarray(arr["t"], float)
    T_plan = float(t[-1] - t[0])
    speed = 1.0 if realtime_factor is None else float(realtime_factor)
    if not speed > 0:
        raise ValueError(f"realtime_factor must be positive, got {realtime_factor!r}")
    if max_sim_seconds is not None:
        if not max_sim_seconds > 0:
            raise ValueError(f"max_sim_seconds must be positive, got {max_sim_seconds!r}")
        settle_s = min(settle_s, 0.4 * float(max_sim_seconds))
        budget = float(max_sim_seconds) - settle_s
        if T_plan / speed > budget:
            speed = T_plan / budget
    return ReplayInputs(folder, arr, rep, sc, rg, R, h, gravity, speed, settle_s)


def strand_strains(rm: RingModel, pos: np.ndarray) -> np.ndarray:
    """Strain of each free strand between the grippers, (T, 2) [-]: s_out (from the left
    gripper's last held vertex to the right's first) and s_in (from the right's last to
    the left's first), each over its rest length. The grippers hold the ring, so the two
    strands do not share length: the more stretched one is what the ring suffers. With a
    sliding grasp the ring runs through the eyelets and the tension equalises round it:
    both columns are the perimeter's strain."""
    pos = np.asarray(pos)
    if rm.grasp == "sliding":
        per = np.linalg.norm(np.roll(pos, -1, axis=1) - pos, axis=-1).sum(-1)
        return np.repeat((per / rm.rest_perimeter - 1.0)[:, None], 2, axis=1)
    N, a, b = rm.n_vert, int(rm.hold_left[-1]), int(rm.hold_right[0])
    c, d = int(rm.hold_right[-1]), int(rm.hold_left[0]) + N
    p = np.concatenate([pos, pos], axis=1)
    seg = np.linalg.norm(np.diff(p, axis=1), axis=-1)
    s_e = rm.rest_perimeter / N
    return np.stack([seg[:, a:b].sum(1) / ((b - a) * s_e),
                     seg[:, c:d].sum(1) / ((d - c) * s_e)], 1) - 1.0


def stretch_measures(inp: ReplayInputs, rest_perimeter: float, sim: dict) -> dict:
    """Per held sample: simulated stretch and strain, the planner's x_d for this ring (eq. 9
    with the plan's ring state), the error, tautness and tolerance; and per plan step.

    The first sample is the start shape as built (:func:`initial_shape`, before any
    step), no simulated state: it stays in the series but is not ``measured`` (not in the
    maxima, the tolerance test or the steps; bench_scenarios draw 4, seed 0: 6.9 % as
    built along the grasp segments, 3.0 % 10 ms later, 4.8 % at most after that)."""
    import jax.numpy as jnp

    pts = [jnp.asarray(inp.arr[k]) for k in ("gl_in", "gl_out", "gr_in", "gr_out")]
    x_pred = np.asarray(re.ring_deformation(*pts, inp.ring, inp.R, inp.h,
                                            state=plan_ring_state(inp.arr),
                                            model=inp.sc.task.ring_model), float)
    n = int((sim["phase"] == "hold").sum())
    per = np.asarray(sim["perimeter"])
    stretch, strain = per - rest_perimeter, per / rest_perimeter - 1
    xs = x_pred[:n]
    # a slack ring (x_d < 0) is not compressed: the physical prediction is max(x_d, 0)
    err = stretch[:n] - np.maximum(xs, 0.0)
    measured = np.asarray(sim["t_sim"], float) > 0.0
    if not measured[:n].any():                              # nothing else to measure
        measured[:] = True
    taut = ((strain[:n] > TAUT_STRAIN) | (xs > TAUT_STRAIN * rest_perimeter)) & measured[:n]
    tol = STRETCH_TOL_ABS + STRETCH_TOL_REL * np.abs(xs)
    m = dict(n=n, stretch=stretch, strain=strain, xs=xs, err=err, taut=taut, tol=tol,
             measured=measured,
             bad=taut & (np.abs(err) > tol), steps=np.asarray(inp.arr["step"])[:n],
             t_plan=np.asarray(inp.arr["t"], float)[:n],
             strand=sim["strand_strain"][:n].max(axis=1))
    m["per_step"] = [_step_measures(m, sim, s) for s in np.unique(inp.arr["step"])
                     if ((m["steps"] == s) & measured[:n]).any()]
    return m


def _step_measures(m: dict, sim: dict, s) -> dict:
    n = m["n"]
    mk = (m["steps"] == s) & m["measured"][:n]
    tk, err, tol = m["taut"][mk], m["err"][mk], m["tol"][mk]
    return {
        "step": int(s),
        "max_strain": float(m["strain"][:n][mk].max()),
        "max_strand_strain": float(m["strand"][mk].max()),
        "max_stretch_m": float(m["stretch"][:n][mk].max()),
        "max_x_d_pred_m": float(m["xs"][mk].max()),
        "taut_samples": int(tk.sum()),
        "max_abs_error_taut_m": float(np.abs(err[tk]).max()) if tk.any() else None,
        "mean_error_taut_m": float(err[tk].mean()) if tk.any() else None,
        "samples_over_tolerance": int(m["bad"][mk].sum()),
        "within_tolerance": bool(not m["bad"][mk].any()),
        "max_excess_over_tolerance_m": (float((np.abs(err) - tol)[tk].max())
                                        if tk.any() else None),
        "max_slip_m": float(max(np.asarray(sim["slip"][:n], float)[mk])),
        "max_contacts": int(np.asarray(sim["contacts"][:n])[mk].max()),
    }


def insertion_criteria(sim: dict, h: float, rest_perimeter: float) -> dict:
    """The ring is inserted when, after settling, it winds once round the axis, lies below
    the top face and above the bottom (z in (-h, 0) [m]) and did not fly off."""
    final = sim["final"]
    finite = bool(np.all(np.isfinite(final)))
    wind = winding_number(final) if finite else 0
    z = final[:, 2] if finite else np.array([np.inf])
    below_top, above_bottom = bool(np.all(z < 0)), bool(np.all(z > -h))
    per = float(np.asarray(sim["perimeter"])[-1])
    return {
        "inserted": bool(finite and not sim["flew"] and abs(wind) == 1 and below_top
                         and above_bottom),
        "winding_number": wind,
        "all_below_top": below_top,
        "all_above_bottom": above_bottom,
        "flew_off": bool(sim["flew"]),
        "final_z_range_m": [float(np.min(z)), float(np.max(z))],
        "final_max_vertex_speed_m_s": sim["final_speed"],
        "release_max_vertex_speed_m_s": sim["release_max_speed"],
        "max_penetration_m": sim["max_penetration"],
        "final_perimeter_m": per,
        "final_strain": per / rest_perimeter - 1,
    }


def validate(folder, ring=None, *, realtime_factor=None, max_sim_seconds=None, write=True,
             settle_s: float = 1.0, n_elements: int | None = None, timestep: float | None = None,
             friction: float = FRICTION, release_s: float = RELEASE_S, plot: bool = True,
             grasp: str | None = None, eyelet: str | None = None,
             _debug: dict | None = None) -> dict:
    """Replay the plan in ``folder`` with an elastic ring in MuJoCo and measure it.

    Args:
        folder: a plan folder written by ``chompjax plan`` (trajectory.npz, report.json,
            scenario.toml).
        ring: ``None`` (the plan's ring), a preset name of ``chompjax.ring_energy.RINGS``, a
            :class:`~chompjax.ring_energy.Ring`, or a TOML file with a ``[ring]`` table.
        realtime_factor: the plan is played this many times faster than planned (default 1,
            or whatever fits ``max_sim_seconds``).
        max_sim_seconds: cap on the simulated drive + settle time; the plan is sped up to fit.
        write: write ``validation.json`` and ``validation.png`` into the folder (with a ring
            other than the plan's: ``validation-<ring>.json`` / ``.png``).
        settle_s: simulated seconds after the release.
        n_elements, timestep: the ring's flex elements and the time step [s] (defaults:
            :func:`element_count`, :func:`default_timestep`); the refinement check
            (:func:`refinement_check`) doubles one or halves the other.
        friction: ring-cylinder Coulomb friction; release_s: how long the grip fades [s].
        grasp: ``"firm"`` or ``"sliding"`` (:func:`build_model`); default: the plan's
            scenario's (``[holder] grasp``, firm without a holder).
        eyelet: a sliding grasp's eyelets, ``"fixed"`` or ``"swivel"``
            (:func:`build_model`); default: the plan's scenario's (``[holder] eyelet``).

    Returns:
        the ``validation.json`` dictionary.

    Raises:
        FileNotFoundError: no plan in ``folder`` / ring file missing.
        ValueError: not a plan, or a ring with non-positive size, modulus or density.
    """
    inp = replay_inputs(folder, ring, realtime_factor, max_sim_seconds, settle_s)
    if not (np.isfinite(release_s) and release_s >= 0):
        raise ValueError(f"release_s must be >= 0, got {release_s!r}")
    rm = build_model(inp.ring, inp.R, inp.h, inp.gravity, n_elements=n_elements, dt=timestep,
                     friction=friction, grasp=inp.sc.grasp if grasp is None else grasp,
                     eyelet=inp.sc.eyelet if eyelet is None else eyelet)
    sim = simulate(rm, inp.arr, speed=inp.speed, settle_s=inp.settle_s, gravity=inp.gravity,
                   cylinder=(inp.R, inp.h, 0.5 * float(inp.ring.thickness)),
                   release_s=release_s)
    if _debug is not None:
        _debug.update(sim=sim, rm=rm)
    out = _report(inp, rm, sim, stretch_measures(inp, rm.rest_perimeter, sim), release_s)
    if write:
        _write(inp, out, plot)
    return out


def _write(inp: ReplayInputs, out: dict, plot: bool) -> None:
    from chompjax.report import atomic_write

    suffix = "" if not inp.other_ring else "-" + "".join(
        c if c.isalnum() or c in "-_" else "_" for c in inp.ring.name)
    if out["grip"]["grasp"] != inp.sc.grasp:      # replayed with another grasp
        suffix += "-" + out["grip"]["grasp"]
    atomic_write(os.path.join(inp.folder, f"validation{suffix}.json"),
                 json.dumps(out, indent=1).encode())
    if plot:
        atomic_write(os.path.join(inp.folder, f"validation{suffix}.png"), _plot(out))


def _report(inp: ReplayInputs, rm: RingModel, sim: dict, m: dict, release_s: float) -> dict:
    """The ``validation.json`` dictionary from the stages' results."""
    n = m["n"]
    crit = insertion_criteria(sim, inp.h, rm.rest_perimeter)
    slip = np.asarray(sim["slip"][:n], float)
    g_w = float(inp.ring.g_w)
    return {
        "plan": os.path.abspath(inp.folder),
        "scenario": inp.sc.name,
        "planner_inserted": bool(inp.rep.get("inserted", False)),
        "inserted_physics": crit.pop("inserted"),
        "criteria": crit,
        "ring": _ring_block(inp, rm),
        "max_strain": float(m["strain"][m["measured"]].max()),
        "max_strain_while_held": float(m["strain"][:n][m["measured"][:n]].max()),
        "max_strand_strain_while_held": float(m["strand"][m["measured"][:n]].max()),
        "per_step": m["per_step"],
        "stretch_model": _stretch_block(inp, m),
        "contact": {
            "max_contacts_while_held": int(np.asarray(sim["contacts"][:n]).max()),
            "contacts_final": int(sim["final_contacts"]),
            "in_contact_final": bool(sim["final_contacts"] > 0),
        },
        "grip": {
            "grasp": rm.grasp,
            "eyelet": eyelet_kind(rm),
            "held_vertices_per_gripper": sim["n_hold"] if rm.grasp == "firm" else 0,
            "max_slip_m": float(slip.max()) if len(slip) else None,
            "slip_limit_m": grip_limit(rm, g_w),
            "slipped": bool(len(slip) and slip.max() > grip_limit(rm, g_w)),
        },
        "simulation": _numerics(inp, rm, sim, release_s),
        "series": _series_block(inp, sim, m, slip),
    }


def _ring_block(inp: ReplayInputs, rm: RingModel) -> dict:
    """``validation.json``'s ``ring``: the replayed ring's sizes [m], E [Pa], density
    [kg/m^3], eq. 8's stiffness [N/m] and both rest lengths [m]."""
    rg = inp.ring
    return {
        "name": rg.name, "replay_of_plan_ring": inp.sc.ring.name if inp.other_ring else None,
        "d_ring_m": float(rg.d_ring), "thickness_m": float(rg.thickness),
        "youngs_modulus_pa": float(rg.youngs_modulus), "density_kg_m3": float(rg.density),
        "g_w_m": float(rg.g_w), "stiffness_n_per_m": float(re.ring_stiffness(rg)),
        "rest_length_planner_m": float(re.rest_length(rg)),
        "rest_perimeter_centre_line_m": rm.rest_perimeter,
    }


def _stretch_block(inp: ReplayInputs, m: dict) -> dict:
    """``validation.json``'s ``stretch_model``: the simulated stretch against the plan's
    x_d while taut, the tolerance and where it is exceeded [m, s]."""
    taut, err, bad = m["taut"], m["err"], m["bad"]
    return {
        "simulated_stretch": "centre-line perimeter - pi (d_ring + t)",
        "predicted": f"x_d ({inp.sc.task.ring_model!r} ring model, ring_deformation) "
                     "for this ring with the plan's ring state per sample, rest pi d_ring",
        "tolerance": f"|sim - max(x_d, 0)| <= {STRETCH_TOL_ABS} m + {STRETCH_TOL_REL} "
                     f"|x_d| while taut (simulated or predicted strain > {TAUT_STRAIN})",
        "taut_samples": int(taut.sum()),
        "max_abs_error_taut_m": float(np.abs(err[taut]).max()) if taut.any() else None,
        "mean_error_taut_m": float(err[taut].mean()) if taut.any() else None,
        "within_tolerance": bool(not bad.any()),
        "exceeded_at_plan_s": _runs(bad, m["t_plan"]),
        "exceeded_max_m": float(np.abs(err[bad]).max()) if bad.any() else None,
    }


def _series_block(inp: ReplayInputs, sim: dict, m: dict, slip: np.ndarray) -> dict:
    """``validation.json``'s ``series``: per held sample (plan time [s], step, perimeter
    [m], strains, stretch and x_d [m], tautness, tolerance and slip [m]) and the settle."""
    n, hold = m["n"], sim["phase"] == "hold"
    per = np.asarray(sim["perimeter"])
    return {
        "t_plan_s": [float(v) for v in m["t_plan"]],
        "step": [int(v) for v in m["steps"]],
        "perimeter_m": [float(v) for v in per[:n]],
        "strand_strain": [float(v) for v in m["strand"]],
        "stretch_sim_m": [float(v) for v in m["stretch"][:n]],
        "x_d_pred_m": [float(v) for v in m["xs"]],
        "x_d_plan_m": [float(v) for v in np.asarray(inp.arr["x_d"], float)[:n]],
        "taut": [bool(v) for v in m["taut"]],
        "tolerance_m": [float(v) for v in m["tol"]],
        "slip_m": [float(v) for v in slip],
        "settle_t_sim_s": [float(v) for v in np.asarray(sim["t_sim"])[~hold]],
        "settle_perimeter_m": [float(v) for v in per[~hold]],
    }


def _numerics(inp: ReplayInputs, rm: RingModel, sim: dict, release_s: float) -> dict:
    t = np.asarray(inp.arr["t"], float)
    return {
        "engine": "MuJoCo C engine " + _mj_version(),
        "timestep_s": rm.dt, "integrator": "implicitfast", "solver": "Newton",
        "n_elements": rm.n_vert, "contact_radius_m": rm.contact_radius,
        "edge_stiffness_n_per_m": rm.edge_stiffness, "vertex_mass_kg": rm.vertex_mass,
        "bending": "second-neighbour compression-only tendons, k_b = 16 EI / (s^3 "
                   f"theta*^2), theta* = {BEND_MATCH_RAD} rad" if rm.bend_stiffness else None,
        "bend_stiffness_n_per_m": rm.bend_stiffness, "mass_scale": MASS_SCALE,
        "gravity_scale": 1 / MASS_SCALE, "friction": rm.friction,
        "contact_solref_timeconst_s": contact_timeconst(rm.dt),
        "contact_solimp": [0.95, 0.99, 0.001],
        "grip_solimp": [0.99, 0.9999, 0.001], "margin_m": MARGIN, "release_s": release_s,
        "grasp": rm.grasp, "eyelet_radius_m": rm.eyelet_radius or None,
        "eyelet": eyelet_kind(rm),
        "base_plane_at_z_m": -inp.h,
        "realtime_factor": inp.speed, "plan_duration_s": float(t[-1] - t[0]),
        "drive_sim_s": sim["t_release"], "settle_sim_s": sim["sim_s"] - sim["t_release"],
        "sim_s": sim["sim_s"], "wall_s": sim["wall_s"],
        "sim_s_per_wall_s": sim["sim_s"] / max(sim["wall_s"], 1e-9),
    }


def refined_numerics(dt: float, n_elements: int) -> tuple:
    """The refined numerics of a replay at time step ``dt`` [s] with ``n_elements``:
    (("half_dt", half the time step), ("twice_vertices", twice the vertices at half the
    time step)), each as keyword arguments of :func:`validate` / :func:`build_model`
    (``timestep``, ``n_elements``).

    Twice the vertices keep the default's Courant number (the vertex spacing and the time
    step halved together), as :func:`default_timestep` scales dt with the spacing below
    its 1e-4 s cap: at the cap (the soft rings at 48 vertices) the 96-vertex ring ran at
    the 48's step, twice as close to its stability bound. Measured (ad hoc, the catch
    step 4 of bench_scenarios draw 27, rubber band, R 53 mm: share of s_out over the top
    face at the step's end): 48 / 64 / 128 / 144 / 192 vertices at their default steps
    0.65 / 0.63 / 0.58 / 0.58 / 0.54, 96 at 5e-5 s 0.61; 96 at 1e-4 s (its default) and
    8e-5 s 0.00. The 30-draw run with each is in docs/validation.md."""
    return (("half_dt", {"timestep": 0.5 * dt}),
            ("twice_vertices", {"n_elements": 2 * int(n_elements), "timestep": 0.5 * dt}))


def refinement_check(folder, ring=None, *, strain_tol: float = 0.02, **kw) -> dict:
    """Replay a plan at its default numerics, at half the time step and with twice the
    ring's vertices at half the time step (:func:`refined_numerics`: the standard a
    simulated verdict must meet) and compare.

    Returns ``{"runs": {name: {inserted, max_strain_while_held, max_strain, dt, N, wall_s}},
    "verdict_holds": bool, "strain_holds": bool}``: the verdict is the same in all three and
    the max strain while held within ``strain_tol`` (2 points) of the default's."""
    base = validate(folder, ring, write=False, **kw)
    runs = {"default": base}
    for name, num in refined_numerics(base["simulation"]["timestep_s"],
                                      base["simulation"]["n_elements"]):
        runs[name] = validate(folder, ring, write=False, **num, **kw)
    s0 = base["max_strain_while_held"]
    return {
        "runs": {k: {"inserted": v["inserted_physics"],
                     "max_strain_while_held": v["max_strain_while_held"],
                     "max_strand_strain_while_held": v["max_strand_strain_while_held"],
                     "max_strain": v["max_strain"],
                     "dt_s": v["simulation"]["timestep_s"],
                     "n_elements": v["simulation"]["n_elements"],
                     "wall_s": v["simulation"]["wall_s"]} for k, v in runs.items()},
        "verdict_holds": len({v["inserted_physics"] for v in runs.values()}) == 1,
        "strain_holds": all(abs(v["max_strain_while_held"] - s0) <= strain_tol
                            for v in runs.values()),
    }


def _mj_version() -> str:
    import mujoco

    return mujoco.__version__


def _plot(v: dict) -> bytes:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = v["series"]
    tp = np.asarray(s["t_plan_s"])
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.plot(tp, 1e3 * np.asarray(s["x_d_pred_m"]), label="predicted x_d (eq. 9)")
    ax.plot(tp, 1e3 * np.asarray(s["stretch_sim_m"]), label="simulated stretch (MuJoCo)")
    ax.axhline(0, color="k", lw=0.5)
    steps = np.asarray(s["step"])
    for i in np.nonzero(np.diff(steps))[0]:
        ax.axvline(tp[i + 1], color="0.8", lw=0.5)
    ax.set_xlabel("plan time [s]")
    ax.set_ylabel("deformation [mm]")
    ax.set_title(f"{v['scenario']}, ring {v['ring']['name']}: inserted in physics = "
                 f"{v['inserted_physics']}, max strain {100 * v['max_strain']:.1f} %")
    ax.legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def summary(v: dict) -> str:
    sm, st = v["stretch_model"], v["simulation"]
    c = v["criteria"]
    lines = [
        f"physics validation of {v['plan']} ({v['scenario']}), ring {v['ring']['name']} "
        f"(k = {v['ring']['stiffness_n_per_m']:.1f} N/m)",
        f"  inserted in physics: {v['inserted_physics']} (planner: {v['planner_inserted']}); "
        f"winding {c['winding_number']}, below top {c['all_below_top']}, above bottom "
        f"{c['all_above_bottom']}, flew off {c['flew_off']}",
        f"  max strain {100 * v['max_strain']:.1f} % (perimeter), "
        f"{100 * v['max_strand_strain_while_held']:.1f} % (the more stretched strand); per "
        "step (perimeter / strand): " + ", ".join(
            f"{p['step']}: {100 * p['max_strain']:.1f} / {100 * p['max_strand_strain']:.1f} %"
            for p in v["per_step"]),
        f"  stretch vs x_d while taut ({sm['taut_samples']} samples): max |error| "
        + (f"{1e3 * sm['max_abs_error_taut_m']:.1f} mm" if sm["max_abs_error_taut_m"]
           is not None else "n/a")
        + f"; within tolerance ({sm['tolerance']}): {sm['within_tolerance']}"
        + ("" if sm["within_tolerance"] else
           f", exceeded at plan t = {sm['exceeded_at_plan_s']} s by up to "
           f"{1e3 * sm['exceeded_max_m']:.1f} mm"),
        f"  ring-cylinder contacts at the end: {v['contact']['contacts_final']}; "
        f"{v['grip']['grasp']} grasp, max "
        f"{'grip slip' if v['grip']['grasp'] == 'firm' else 'ring-to-eyelet distance'} "
        f"{1e3 * (v['grip']['max_slip_m'] or 0):.2f} mm (slipped: {v['grip']['slipped']})",
        f"  dt {st['timestep_s']} s, {st['integrator']}, {st['solver']}, {st['n_elements']} "
        f"elements, plan x{st['realtime_factor']:.2f} speed; {st['sim_s']:.2f} sim s in "
        f"{st['wall_s']:.1f} wall s ({st['sim_s_per_wall_s']:.2f} sim s / wall s)",
    ]
    return "\n".join(lines)


def main_validate(folder, ring=None, grasp: str | None = None,
                  eyelet: str | None = None) -> int:
    """CLI entry: validate and print a summary; 0 if inserted in physics, 1 if not, 2 on bad
    input."""
    import sys

    try:
        v = validate(folder, ring, grasp=grasp, eyelet=eyelet)
    except (FileNotFoundError, ValueError) as err:
        print(f"chompjax validate: error: {err}", file=sys.stderr)
        return 2
    print(summary(v))
    return 0 if v["inserted_physics"] else 1
