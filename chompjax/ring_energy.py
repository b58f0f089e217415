"""Elastic-ring model: stiffness, deformation and spring energy (paper sec. 3 and 5.2).

The ring (o-ring or rubber band) held by the two grippers is modelled, as in the paper
(eq. 1, Fig. 2), as two springs ``s_in`` and ``s_out`` in series closing the loop, plus the
two pieces of length ``g_w`` held inside the grippers. Everything here is a pure JAX function
(``jit`` / ``vmap`` / ``grad``-able, float32 and float64, any leading batch shape on points).

Conventions (decided by the lead):

* All points are in CYLINDER-CENTRED coordinates [m]: the origin lies on the cylinder axis at
  the centre of its TOP face, ``z`` runs along the axis out of the top (the cylinder occupies
  ``r <= R, -h <= z <= 0``) and ``x`` is the assembly direction (the grippers advance in ``+x``;
  once inserted the ring is caught on the cylinder with the grippers ahead, ``x > 0``, and below
  the top).
* Each gripper holds a piece of ring of length ``g_w`` whose two ends are the grasp points
  ``g_in`` / ``g_out`` (computed by the caller from forward kinematics). ``s_in`` joins
  ``gL_in``-``gR_in`` (the ``-x`` strand that wraps around the BACK of the cylinder once the
  ring is caught); ``s_out`` joins ``gL_out``-``gR_out`` (the ``+x`` strand that drapes OVER THE
  TOP while the ring is pulled on and is straight, in front, once inserted).
* ``L0 = pi * d_ring`` with ``d_ring`` the undeformed INNER diameter (eq. 1; the PR2 ring of
  sec. 6.1 has inner radius 49.9 mm on a 50 mm-radius cylinder). ``A0 = pi t^2 / 4`` with ``t``
  the cross-section thickness; a rubber band's (rectangular) section is treated as circular of
  that thickness. ``k = E A0 / L0`` (eq. 8).

Spring lengths (each includes the ``+ g_w`` of one gripper piece):

* straight (eqs. 11, 13): ``||b - a|| + g_w``;
* wrapped (eq. 12): the taut strand around the SIDE of the cylinder. In the xy projection it is
  tangent segment + arc + tangent segment, taken the SHORTER way round, i.e. on the side of the
  circle centre that the straight xy segment passes (the strand is pushed off the disk away from
  the centre; for ``s_in`` behind the axis this is the back, ``-x``, side). At a line through the
  centre both ways have equal length, so the choice is continuous. It is lifted to 3D as
  ``sqrt(l_xy^2 + dz^2)`` (a taut string on a developable surface). If the segment does not
  cross the disk it equals the straight length; endpoints inside the circle in xy are clamped
  radially onto it (a point on the axis is pushed to ``+x``). Crossing test: the polar angle
  between the endpoints exceeds the sum of their tangent half-angles ``acos(R / d)`` (for
  endpoints outside the disk, exactly "the xy segment crosses the open disk").
* draped (eq. 14): the strand over the TOP face. In the vertical plane through ``a`` and ``b``,
  the xy chord of the segment through the disk gives two rim points at ``z = 0``; the length is
  the upper convex hull path ``a -> (rim points on the hull, n = 0, 1, 2) -> b`` (n + 1
  segments). It equals the straight length when the segment clears the top or misses the disk.

Mode choice in :func:`ring_deformation` (the paper's contact tests):

* ``s_in`` is wrapped when its xy segment crosses the disk and at least one endpoint is below
  the top (``z < 0``) -- and, using ``h``, not both below the bottom face (``z < -h``: the
  strand passes under the cylinder); otherwise straight. The switch at ``z = 0`` is the paper's
  and is NOT continuous (it is not a tangency); the tangency switch in xy is continuous.
* ``s_out`` is straight when its xy segment misses the disk. Otherwise it takes the SHORTEST of
  draped over the top (eq. 14), draped under the bottom face (eq. 14 mirrored about
  ``z = -h/2``, rim points at ``z = -h``) and -- when both endpoints are outside the disk in xy
  and the spring spans the cylinder's z range -- wrapped around the side (eq. 12). While the
  ring is being pulled on (strand crossing the disk near its centre, a few mm below the top) the
  draped path is by far the shortest, so this is the paper's eq. 14; the extra candidates are a
  deliberate extension: eq. 14 alone jumps when the xy segment becomes tangent to the circle with
  the strand below the top edge (the strand slips off the edge), and with the side wrap as a
  candidate ``x_d`` is continuous across every tangency switch.

The ring's state (:class:`RingState`, from the plan's history, sec. 4.2 "caught"):

* ``in_caught``: the paper computes x_d "under the assumption that the object gets caught in
  the cylinder". Once caught, ``s_in`` wraps round the BACK (through ``-x``) however far the
  grippers advance (ahead of the centre that is the LONG way round: tangent + arc + tangent,
  lifted the same way); it is straight while its chord clears the disk behind it. The side
  wrap candidate of ``s_out`` then goes round the FRONT (through ``+x``). Setting the state
  while s_in's chord clears the disk behind the cylinder (as the catch phase of
  :mod:`chompjax.task` ensures) does not change l_in; an s_out that was round the back side
  goes over the top instead (a contact change of a few mm, reported as an event).
* ``out_front`` (with ``in_caught``): ``s_out`` has slipped off the top face to the front; it
  is the front wrap, straight once its chord clears the disk, never again draped. Set where
  the front wrap (or the straight strand) was already the shortest candidate, it changes no
  length either. With both set the ring encloses the cylinder: in one plane below the top
  x_d + L0 is the perimeter of the convex hull of the grasp points and the disk.

Eq. 10 (stretch test ``2(||P_L - P_R|| + g_w) > L0``) is :func:`is_stretched`; it is the special
case, with both springs straight and equal, of ``x_d > 0``, which the energy uses instead.

NaN safety follows the jaxlie style double ``where``: risky branches (norms, square roots,
divisions) are evaluated on a substituted safe input and then selected, so values AND gradients
are finite at coincident grasp points, points on the circle or on the axis, exact tangency,
zero-length and vertical segments.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from chompjax.collision_sdf import safe_norm, safe_sqrt
from chompjax.exported import exported_jit

__all__ = [
    "DEFAULT_GRIPPER_WIDTH",
    "MATERIALS",
    "N_ARC",
    "DRAPE_MU",
    "RING_MODELS",
    "drape_held",
    "eyelet_point",
    "eyelet_points",
    "N_POLY",
    "RINGS",
    "Material",
    "Ring",
    "RingShape",
    "RingState",
    "advance_ring_state",
    "check_ring_model",
    "deformation_from_lengths",
    "energy_from_lengths",
    "cross_section_area",
    "is_stretched",
    "ring_deformation",
    "ring_energy",
    "ring_energy_from_grasp",
    "ring_from_material",
    "ring_shape",
    "ring_stiffness",
    "rest_length",
    "spring_length_draped",
    "spring_length_straight",
    "spring_length_wrapped",
    "spring_lengths",
    "strand_extensions",
]

#: Default gripper width g_w [m] for the PR2 and Baxter presets. ASSUMPTION: the paper does not
#: state g_w; 2 cm is the order of a PR2 / Baxter parallel-jaw finger pad.
DEFAULT_GRIPPER_WIDTH = 0.02

#: The deformation models: eq. 9 as printed, the firm grasp (each spring its own rest
#: length; :func:`deformation_from_lengths`), and the sliding grasp (eq. 9 with the ring
#: through one eyelet on each grasp segment: :func:`eyelet_points`)
RING_MODELS = ("paper", "held", "sliding")
#: half the length of the grasp segment left at an eyelet by the sliding model [m]: the
#: loop runs through the eyelet's centre (:func:`eyelet_points`)
EYELET_HALF = 1e-4
#: where a sliding grasp's eyelet sits on the grasp segment g_in -> g_out by default (0:
#: g_in, 1: g_out; a holder sets its own, ``[holder] eyelet_at``, :attr:`Ring.eyelet_at`):
#: three quarters of the way out, 5 mm inside the back edge at pr2-paper-firm's start,
#: whose cross-bars straddle the edge. Measured (that plan replayed with eyelets,
#: docs/validation.md, "A sliding grasp"): at the middle, on the edge itself, the ring
#: lost its catch with twice the vertices and with friction on the eyelets; at 0.75 it
#: is inserted with 48 vertices, at half the step and with friction 0.3, and with 96
#: from one start shape but not from another (the catch marginal); with the start 5 mm
#: further in (the eyelets 10 mm inside the edge, examples/pr2-paper-eyelet-out.toml) it
#: holds in all three numerics. pr2-paper's holder puts it at the bar's inside end (0):
#: the least loop sec. 4.2's ending allows through the eyelets is then lower
#: (:func:`chompjax.ending_floor.eyelet_ending_floor` over the 30 bench_scenarios draws:
#: median 1.4x the taut-loop minimum against 3.4x at 0.75: the bar behind a 0.75 eyelet
#: keeps it 22 mm off the front wall), and with key poses along the wall and the ending
#: on the eyelets' chord pr2-paper is inserted at 5.0 % against 13.3 % (3.7 % with the
#: wall lift and the ending key poses; its scenario file). Measure a change of it by the
#: scenario's ``eyelet_at``, not by patching this constant at runtime: the exported step
#: programs are keyed on the source files (:mod:`chompjax.exported`)
EYELET_AT = 0.75

#: Coulomb friction coefficient of the sliding model's rim rule (:func:`drape_held`): a
#: caught ring's s_out stays draped over the top face while friction at the two rim points
#: holds it there, even where its wrap round the front is shorter. The replay's friction
#: is 0.6 (``physics.FRICTION``); the rule's threshold that matches the replayed drape's
#: release is lower (the two-point rule weighs only the rim, the replay's drape also rests
#: on the face). Fitted on one plan, checked on three others. Fit: pr2-paper with the
#: sliding holder (eyelets 10 mm inside the back edge, z_min -0.02), planned with the rule
#: off, replayed at the paper's pace; taut samples over the tolerance of the replay's
#: stretch (of 1149): 199 without the rule (steps 9-10, the drape held in the replay while
#: the model wraps the front: up to 20 mm short), 199 at 0.2-0.3, 0 at 0.4, 191 at 0.5-0.6
#: (the drape held until the chord clears the disk, up to 26 mm long). Checks, planned
#: with the rule: z_min -0.012 (the shipped pr2-paper, either key-pose order) within
#: tolerance, largest error 8.3 mm (7.6 at half the time step, 6.7 with twice the
#: vertices); z_min -0.015 within, 12.1 mm; z_min -0.02 over it in step 9 for 0.8 s (up
#: to 23.5 mm long: the replayed drape crept off at a required friction of 0.35 after
#: holding at it for 0.6 s). The replayed drapes let go at required frictions of
#: 0.35-0.42 on these plans.
DRAPE_MU = 0.4

#: Number of arc samples in a wrapped spring's polyline, and polyline length (arc + 2 ends).
N_ARC = 16
N_POLY = N_ARC + 2


# --------------------------------------------------------------------------------------------
# Ring parameters
# --------------------------------------------------------------------------------------------


def _check_value(name: str, value, *, allow_zero: bool = False) -> None:
    """Raise ValueError if a Python / NumPy value is NaN, infinite or (non-)positive.

    JAX arrays and tracers are not checked: JAX rebuilds a Ring through its constructor when
    unflattening (grad cotangents, ``tree_map`` results, internal sentinels), and those need
    not be physical parameters.
    """
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not isinstance(value, (int, float, np.integer, np.floating, np.ndarray)):
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if allow_zero:
        if np.any(arr < 0):
            raise ValueError(f"{name} must be >= 0, got {value!r}")
    elif np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _as_leaf(value):
    if isinstance(value, (int, float, np.integer, np.floating, np.ndarray)):
        return jnp.asarray(np.asarray(value, dtype=float))
    return value


@dataclasses.dataclass(frozen=True)
class Ring:
    """Elastic ring parameters (a JAX pytree; ``name`` is static, the rest are array leaves).

    Attributes:
        d_ring: undeformed INNER diameter [m] (eq. 1: ``L0 = pi d_ring``).
        thickness: cross-section diameter t [m]; ``A0 = pi t^2 / 4`` (a rubber band's section
            is treated as circular of that thickness).
        youngs_modulus: Young's modulus E [Pa] (eq. 8).
        density: density [kg/m^3].
        elongation_at_break: strain at break [-] (e.g. 3.5 = 350 %).
        g_w: gripper width [m], length of ring held by each gripper (eqs. 10-14); may be 0.
        eyelet_at: where a sliding grasp's eyelet sits on each grasp segment g_in -> g_out
            [-] (0: g_in, 1: g_out; the holder's, ``[holder] eyelet_at``; default
            :data:`EYELET_AT`); unused by the firm grasp's models.
        name: label (static pytree metadata).

    Python / NumPy values are validated (ValueError naming the field and value: non-finite,
    non-positive, negative ``g_w``) and stored as float arrays. JAX arrays are taken as they
    are, unchecked, so that pytree transforms (``grad`` w.r.t. a Ring, ``tree_map``) work.
    """

    d_ring: jax.Array
    thickness: jax.Array
    youngs_modulus: jax.Array
    density: jax.Array
    elongation_at_break: jax.Array
    g_w: jax.Array
    eyelet_at: jax.Array = EYELET_AT
    name: str = dataclasses.field(default="ring", metadata=dict(static=True))

    def __post_init__(self):
        for field in ("d_ring", "thickness", "youngs_modulus", "density", "elongation_at_break"):
            value = getattr(self, field)
            _check_value(field, value)
            object.__setattr__(self, field, _as_leaf(value))
        _check_value("g_w", self.g_w, allow_zero=True)
        object.__setattr__(self, "g_w", _as_leaf(self.g_w))
        e = self.eyelet_at
        numeric = isinstance(e, (int, float, np.integer, np.floating, np.ndarray))
        if isinstance(e, (bool, np.bool_, str, bytes)) or (numeric and not np.all(
                (np.asarray(e, float) >= 0.0) & (np.asarray(e, float) <= 1.0))):  # NaN too
            raise ValueError(f"eyelet_at must be in [0, 1] (of the way along the grasp "
                             f"segment), got {e!r}")
        object.__setattr__(self, "eyelet_at", _as_leaf(self.eyelet_at))

    @property
    def rest_length(self) -> jax.Array:
        """Undeformed length L0 = pi d_ring [m] (eq. 1)."""
        return rest_length(self)

    @property
    def cross_section_area(self) -> jax.Array:
        """Cross-section area A0 = pi t^2 / 4 [m^2] (eq. 8)."""
        return cross_section_area(self)

    @property
    def stiffness(self) -> jax.Array:
        """Spring stiffness k = E A0 / L0 [N/m] (eq. 8)."""
        return ring_stiffness(self)


_RING_LEAVES = ("d_ring", "thickness", "youngs_modulus", "density", "elongation_at_break", "g_w",
                "eyelet_at")


def _ring_flatten_with_keys(r: Ring):
    return tuple((jax.tree_util.GetAttrKey(k), getattr(r, k)) for k in _RING_LEAVES), r.name


def _ring_unflatten(name, leaves) -> Ring:
    # JAX rebuilds a Ring from arbitrary leaves (tree_map results such as the bool in_axes /
    # sharding specs of a batched solve, grad cotangents, sentinels): no validation here,
    # only the constructor checks physical parameters.
    r = object.__new__(Ring)
    for k, v in zip(_RING_LEAVES, leaves, strict=True):
        object.__setattr__(r, k, v)
    object.__setattr__(r, "name", name)
    return r


jax.tree_util.register_pytree_with_keys(
    Ring, _ring_flatten_with_keys, _ring_unflatten,
    flatten_func=lambda r: (tuple(getattr(r, k) for k in _RING_LEAVES), r.name))


@functools.partial(jax.tree_util.register_dataclass,
                   data_fields=["in_caught", "out_front"], meta_fields=[])
@dataclasses.dataclass(frozen=True)
class RingState:
    """How the ring passes the cylinder, carried through the assembly (sec. 4.2, 5.2).

    Decided by the history of the plan (the catch), not by the current grasp points alone,
    and given to each step's energy term as data (a pytree: vmap / jit over it; the leaves
    are bool arrays of any batch shape broadcastable against the grasp points').

    Attributes:
        in_caught: bool; s_in has been caught behind the cylinder: it wraps round the BACK
            (-x side) of the cylinder however far the grippers advance.
        out_front: bool; (only with ``in_caught``) s_out has slipped off the top face to the
            front: it passes round the FRONT (+x side) of the cylinder, straight once the
            chord clears the disk, and no longer over the top face. With both set the ring
            encloses the cylinder.
    """

    in_caught: jax.Array = False
    out_front: jax.Array = False

    @staticmethod
    def initial() -> "RingState":
        """The state at the start of an assembly: nothing caught."""
        return RingState(in_caught=jnp.asarray(False), out_front=jnp.asarray(False))

    @staticmethod
    def enclosing() -> "RingState":
        """The state of a ring round the cylinder: s_in behind it, s_out in front."""
        return RingState(in_caught=jnp.asarray(True), out_front=jnp.asarray(True))


def rest_length(ring: Ring) -> jax.Array:
    """Undeformed ring length ``L0 = pi d_ring`` [m] (eq. 1; each spring rests at L0 / 2)."""
    return jnp.pi * jnp.asarray(ring.d_ring)


def cross_section_area(ring: Ring) -> jax.Array:
    """Cross-section area ``A0 = pi t^2 / 4`` [m^2] (eq. 8; circular section of thickness t)."""
    t = jnp.asarray(ring.thickness)
    return 0.25 * jnp.pi * t * t


def ring_stiffness(ring: Ring) -> jax.Array:
    """Ideal spring stiffness ``k = E A0 / L0`` [N/m] (eq. 8)."""
    return jnp.asarray(ring.youngs_modulus) * cross_section_area(ring) / rest_length(ring)


@dataclasses.dataclass(frozen=True)
class Material:
    """Elastomer properties: E [Pa], density [kg/m^3], elongation at break [-]."""

    youngs_modulus: float
    density: float
    elongation_at_break: float


MATERIALS: dict[str, Material] = {
    # Nitrile rubber (NBR) o-ring: E = 4.125 MPa from the paper (sec. 6.1 / 7, manufacturer
    # datasheet). Density 1200 kg/m^3 and elongation at break 350 % are typical values of
    # compounded 70 Shore A NBR o-ring datasheets (handbook/datasheet values, not from the paper).
    "nitrile": Material(youngs_modulus=4.125e6, density=1200.0, elongation_at_break=3.5),
    # Silicone rubber (VMQ) o-ring: E = 2.0 MPa, density 1150 kg/m^3, elongation at break 400 %
    # -- typical handbook values for 40-60 Shore A silicone (E ~ 1-5 MPa, 1.1-1.3 g/cm^3,
    # 200-700 %). The paper only says it is less stiff than the nitrile o-ring.
    "silicone": Material(youngs_modulus=2.0e6, density=1150.0, elongation_at_break=4.0),
    # Natural rubber (NR) rubber band: E = 1.5 MPa (small-strain, shear modulus ~0.5 MPa, E=3G),
    # density 930 kg/m^3, elongation at break 700 % -- typical handbook values for NR gum
    # vulcanisate. The paper only says it is the least stiff of the three.
    "natural-rubber": Material(youngs_modulus=1.5e6, density=930.0, elongation_at_break=7.0),
}


def ring_from_material(
    name: str,
    d_ring: float,
    thickness: float,
    g_w: float = DEFAULT_GRIPPER_WIDTH,
    *,
    label: str | None = None,
) -> Ring:
    """Build a :class:`Ring` from a :data:`MATERIALS` entry.

    Args:
        name: material key in :data:`MATERIALS` (``nitrile``, ``silicone``, ``natural-rubber``).
        d_ring: undeformed inner diameter [m] (eq. 1).
        thickness: cross-section thickness [m] (eq. 8).
        g_w: gripper width [m].
        label: ring name (defaults to the material name).

    Raises:
        ValueError: unknown material or invalid size.
    """
    if name not in MATERIALS:
        raise ValueError(f"unknown material {name!r}; known: {sorted(MATERIALS)}")
    m = MATERIALS[name]
    return Ring(
        d_ring=d_ring,
        thickness=thickness,
        youngs_modulus=m.youngs_modulus,
        density=m.density,
        elongation_at_break=m.elongation_at_break,
        g_w=g_w,
        name=name if label is None else label,
    )


#: Preset rings of the paper. ``pr2-paper``: sec. 6.1 simulation (inner radius 49.9 mm,
#: thickness 3 mm, E = 4.125 MPa, on a 50 mm-radius cylinder). The others are Table 4 (Baxter
#: experiments, 50 mm-diameter cylinder): inner diameters 49.4 / 49.7 / 47.0 mm.
RINGS: dict[str, Ring] = {
    "pr2-paper": ring_from_material("nitrile", 2 * 0.0499, 0.003, label="pr2-paper"),
    "nitrile": ring_from_material("nitrile", 0.0494, 0.0030, label="nitrile"),
    "silicone": ring_from_material("silicone", 0.0497, 0.0035, label="silicone"),
    "rubber-band": ring_from_material("natural-rubber", 0.0470, 0.0010, label="rubber-band"),
}


# --------------------------------------------------------------------------------------------
# NaN-safe helpers
# --------------------------------------------------------------------------------------------


# the package's one NaN-safe norm and square root (chompjax.collision_sdf)
_safe_norm = safe_norm
_safe_sqrt = safe_sqrt


def _float_dtype(*xs):
    return jnp.promote_types(jnp.result_type(*xs), jnp.float32)


def _cross2(u: jax.Array, v: jax.Array) -> jax.Array:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _dot(u: jax.Array, v: jax.Array) -> jax.Array:
    return jnp.sum(u * v, axis=-1)


# --------------------------------------------------------------------------------------------
# Spring lengths
# --------------------------------------------------------------------------------------------


def spring_length_straight(a: jax.Array, b: jax.Array, g_w) -> jax.Array:
    """Straight spring length ``||b - a|| + g_w`` [m] (eqs. 11 and 13).

    Args:
        a, b: spring end points ``(..., 3)`` [m].
        g_w: gripper width [m].
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    return _safe_norm(b - a) + jnp.asarray(g_w, _float_dtype(a, b))


def _wrap(a: jax.Array, b: jax.Array, R, via=0.0) -> dict:
    """xy path around the disk of radius R (tangent + arc + tangent), lifted to 3D.

    ``via`` (traceable): 0 the shorter way round; -1 round the back (through the -x
    direction), +1 round the front (+x), however long that way is. The arc runs through the
    ``via`` direction; the polar angle from it, ``atan2(y, via x)``, is cut at the opposite
    direction (a point crossing that cut changes the strand's winding: a contact change).
    """
    dtype = _float_dtype(a, b)
    via = jnp.asarray(via, dtype)
    R = jnp.asarray(R, dtype)
    a2, b2 = a[..., :2], b[..., :2]
    unit_x = jnp.array([1.0, 0.0], dtype)

    def clamp(p2):
        r = _safe_norm(p2)
        pos = r > 0
        u = jnp.where(pos[..., None], p2 / jnp.where(pos, r, 1.0)[..., None], unit_x)
        return jnp.where((r < R)[..., None], R[..., None] * u, p2)

    a2c, b2c = clamp(a2), clamp(b2)
    da = jnp.maximum(_safe_norm(a2c), R)
    db = jnp.maximum(_safe_norm(b2c), R)
    ta = _safe_sqrt((da - R) * (da + R))  # tangent lengths
    tb = _safe_sqrt((db - R) * (db + R))
    alpha_a = jnp.arctan2(ta, R)  # = acos(R / d), tangent half-angle
    alpha_b = jnp.arctan2(tb, R)
    cr = _cross2(a2c, b2c)
    short = jnp.arctan2(jnp.abs(cr), _dot(a2c, b2c))  # polar angle between ends, in [0, pi]
    v = jnp.where(via < 0, -1.0, 1.0).astype(dtype)
    th_a = jnp.arctan2(a2c[..., 1], v * a2c[..., 0])  # angle from the via direction
    th_b = jnp.arctan2(b2c[..., 1], v * b2c[..., 0])
    routed = via != 0
    dphi = jnp.where(routed, jnp.abs(th_b - th_a), short)  # in [0, 2 pi) when routed
    arc = dphi - alpha_a - alpha_b
    wrapped = arc > 0
    chord = _safe_norm(b2c - a2c)
    l_xy = jnp.where(wrapped, ta + tb + R * jnp.maximum(arc, 0.0), chord)
    dz = b[..., 2] - a[..., 2]
    length = _safe_norm(jnp.stack([l_xy, dz], axis=-1))
    side = jnp.where(routed, jnp.where(th_b >= th_a, v, -v), jnp.where(cr >= 0, 1.0, -1.0))
    side = side.astype(dtype)
    return dict(
        length=length,
        wrapped=wrapped,
        l_xy=l_xy,
        ta=ta,
        arc=jnp.maximum(arc, 0.0),
        alpha_a=alpha_a,
        alpha_b=alpha_b,
        side=side,
        a2c=a2c,
        b2c=b2c,
        R=R,
    )


def spring_length_wrapped(a: jax.Array, b: jax.Array, R, g_w) -> jax.Array:
    """Taut spring length around the SIDE of the cylinder [m] (eq. 12).

    xy: tangent segment + arc + tangent segment the shorter way round (the side of the centre
    the straight xy segment passes); lifted to 3D as ``sqrt(l_xy^2 + dz^2)``; plus ``g_w``.
    Equals the straight length when the xy segment does not cross the disk; endpoints inside
    the circle in xy are clamped radially onto it.

    Args:
        a, b: spring end points ``(..., 3)`` [m], cylinder-centred.
        R: cylinder radius [m].
        g_w: gripper width [m].
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    return _wrap(a, b, R)["length"] + jnp.asarray(g_w, _float_dtype(a, b))


def _rim_crossing(a2, b2, R) -> tuple:
    """Where the xy line a2 -> b2 (..., 2) [m] crosses the rim circle of radius R: its
    unit direction e, the length L of a2 -> b2, the distances u1 <= u2 along e from a2 to
    the two crossings, and the squared distance dp2 of the line from the axis (no
    crossing where dp2 >= R^2; NaN-safe, differentiable). Eq. 14's drape and
    :func:`drape_held` share it."""
    unit_x = jnp.array([1.0, 0.0], a2.dtype)
    d2 = b2 - a2
    L = _safe_norm(d2)
    lpos = L > 0
    e = jnp.where(lpos[..., None], d2 / jnp.where(lpos, L, 1.0)[..., None], unit_x)
    u_mid = -_dot(a2, e)
    perp = a2 + u_mid[..., None] * e
    half = _safe_sqrt((R - _safe_norm(perp)) * (R + _safe_norm(perp)))
    return e, L, u_mid - half, u_mid + half, _dot(perp, perp)


def _drape(a: jax.Array, b: jax.Array, R) -> dict:
    """Upper-hull path from a to b over the rim points of the top face z = 0 (eq. 14)."""
    dtype = _float_dtype(a, b)
    R = jnp.asarray(R, dtype)
    a2, b2 = a[..., :2], b[..., :2]
    za, zb = a[..., 2], b[..., 2]
    e, L, u1, u2, dp2 = _rim_crossing(a2, b2, R)
    lpos = L > 0
    crossing = (dp2 < R * R) & (u2 > 0) & (u1 < L)
    c1 = jnp.clip(u1, 0.0, L)
    c2 = jnp.clip(u2, 0.0, L)
    zero = jnp.zeros_like(za)
    A = jnp.stack([zero, za], -1)
    P1 = jnp.stack([c1, zero], -1)
    P2 = jnp.stack([c2, zero], -1)
    B = jnp.stack([L, zb], -1)

    def cross(o, x, y):  # > 0 iff y lies above the line o -> x (o left of x)
        return _cross2(x - o, y - o)

    p1_ab = cross(A, B, P1) > 0
    p2_ab = cross(A, B, P2) > 0
    # P_i is a hull vertex iff it lies above the upper hull of the other three points; ">= 0"
    # for P1 keeps exactly one of two coincident rim points (chord tangent or clipped).
    has1 = crossing & jnp.where(p2_ab, cross(A, P2, P1) >= 0, p1_ab)
    has2 = crossing & jnp.where(p1_ab, cross(P1, B, P2) > 0, p2_ab)
    n_ab = _safe_norm(B - A)
    n_a1, n_12, n_2b = _safe_norm(P1 - A), _safe_norm(P2 - P1), _safe_norm(B - P2)
    n_a2, n_1b = _safe_norm(P2 - A), _safe_norm(B - P1)
    generic = jnp.where(
        has1,
        jnp.where(has2, n_a1 + n_12 + n_2b, n_a1 + n_1b),
        jnp.where(has2, n_a2 + n_2b, n_ab),
    )
    # Vertical segment (L == 0) inside the disk: the limit of the generic path.
    both_below = crossing & (za < 0) & (zb < 0)
    vertical = jnp.abs(zb - za) + jnp.where(
        both_below, 2.0 * jnp.minimum(jnp.maximum(-za, 0.0), jnp.maximum(-zb, 0.0)), 0.0
    )
    length = jnp.where(lpos, generic, vertical)
    has1 = jnp.where(lpos, has1, both_below)
    has2 = jnp.where(lpos, has2, False)
    p1_3d = jnp.concatenate([a2 + c1[..., None] * e, zero[..., None]], -1)
    p2_3d = jnp.concatenate([a2 + c2[..., None] * e, zero[..., None]], -1)
    return dict(length=length, crossing=crossing, has1=has1, has2=has2, p1=p1_3d, p2=p2_3d)


def spring_length_draped(a: jax.Array, b: jax.Array, R, g_w) -> jax.Array:
    """Spring length draped OVER THE TOP face of the cylinder [m] (eq. 14).

    In the vertical plane through ``a`` and ``b`` the xy chord through the disk gives two rim
    points at ``z = 0``; the length is the upper convex hull path ``a -> rim points on the hull
    (n = 0, 1 or 2) -> b`` (n + 1 segments) plus ``g_w``. Equals the straight length when the
    segment clears the top or misses the circle in xy.

    Args:
        a, b: spring end points ``(..., 3)`` [m], cylinder-centred.
        R: cylinder radius [m].
        g_w: gripper width [m].
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    return _drape(a, b, R)["length"] + jnp.asarray(g_w, _float_dtype(a, b))


@jax.jit
def _wrap_fast(a, b, R, via=0.0) -> dict:
    # Jitted, only the outputs x_d needs: keeps eager calls and nested autodiff cheap.
    w = _wrap(a, b, R, via)
    return dict(length=w["length"], wrapped=w["wrapped"])


@jax.jit
def _drape_fast(a, b, R) -> dict:
    d = _drape(a, b, R)
    return {k: d[k] for k in ("length", "crossing", "has1", "has2")}


# --------------------------------------------------------------------------------------------
# Ring deformation and shape
# --------------------------------------------------------------------------------------------


class RingShape(NamedTuple):
    """Approximated ring shape (a pytree of fixed-size arrays; vmappable).

    Attributes:
        l_in, l_out: spring lengths incl. g_w [m] (eqs. 11-14).
        x_d: deformation ``l_in + l_out - L0`` [m] (eq. 9), negative when slack.
        in_wrapped: bool, s_in wrapped around the side (eq. 12).
        out_mode: int32, s_out mode: 0 straight (eq. 13), 1 draped over the top (eq. 14),
            2 draped under the bottom face, 3 wrapped around the side (eq. 12).
        out_contacts: int32, number n of rim contact points of a draped s_out (0, 1, 2).
        in_points, out_points: ``(..., N_POLY, 3)`` polylines from gL to gR [m] (padded by
            repeating points; wrapped paths use the radially clamped end points).
        in_contact_points: ``(..., 2, 3)`` tangent points pc1, pc2 of s_in (valid if wrapped).
        out_contact_points: ``(..., 2, 3)`` contact points pc3, pc4 of s_out (rim points if
            draped, tangent points if wrapped; a point not in contact repeats the nearer end).
    """

    l_in: jax.Array
    l_out: jax.Array
    x_d: jax.Array
    in_wrapped: jax.Array
    out_mode: jax.Array
    out_contacts: jax.Array
    in_points: jax.Array
    out_points: jax.Array
    in_contact_points: jax.Array
    out_contact_points: jax.Array


def _straight_poly(a, b):
    s = jnp.linspace(0.0, 1.0, N_POLY, dtype=a.dtype)
    return a[..., None, :] + s[:, None] * (b - a)[..., None, :]


def _wrap_poly(w, a, b):
    """Polyline (N_POLY, 3) and tangent points (2, 3) of a wrapped path."""
    R = w["R"][..., None]
    a2c, b2c = w["a2c"], w["b2c"]
    phi_a = jnp.arctan2(a2c[..., 1], a2c[..., 0])
    th0 = phi_a + w["side"] * w["alpha_a"]
    s = jnp.linspace(0.0, 1.0, N_ARC, dtype=a.dtype)
    th = th0[..., None] + (w["side"] * w["arc"])[..., None] * s
    xy = jnp.stack([R * jnp.cos(th), R * jnp.sin(th)], -1)
    l_xy = w["l_xy"]
    lpos = l_xy > 0
    frac = (w["ta"][..., None] + (w["R"] * w["arc"])[..., None] * s) / jnp.where(lpos, l_xy, 1.0)[
        ..., None
    ]
    za, zb = a[..., 2], b[..., 2]
    z = za[..., None] + (zb - za)[..., None] * jnp.where(lpos[..., None], frac, 0.0)
    arc_pts = jnp.concatenate([xy, z[..., None]], -1)
    ac = jnp.concatenate([a2c, za[..., None]], -1)
    bc = jnp.concatenate([b2c, zb[..., None]], -1)
    poly = jnp.concatenate([ac[..., None, :], arc_pts, bc[..., None, :]], -2)
    contacts = jnp.stack([arc_pts[..., 0, :], arc_pts[..., -1, :]], -2)
    return poly, contacts


def _drape_poly(d, a, b):
    p1 = jnp.where(d["has1"][..., None], d["p1"], a)
    p2 = jnp.where(d["has2"][..., None], d["p2"], b)
    pad = jnp.broadcast_to(b[..., None, :], b.shape[:-1] + (N_POLY - 3, 3))
    poly = jnp.concatenate([a[..., None, :], p1[..., None, :], p2[..., None, :], pad], -2)
    return poly, jnp.stack([p1, p2], -2)


def _state_flags(state: RingState | None, batch_shape):
    """(in_caught, out_front) bool arrays broadcast with the grasp points' batch shape."""
    if state is None:
        state = RingState.initial()
    caught = jnp.asarray(state.in_caught, bool)
    front = jnp.asarray(state.out_front, bool)
    batch_shape = jnp.broadcast_shapes(batch_shape, caught.shape, front.shape)
    caught = jnp.broadcast_to(caught, batch_shape)
    return caught, jnp.broadcast_to(front, batch_shape) & caught


def eyelet_point(g_in, g_out, at=EYELET_AT) -> np.ndarray:
    """Where a sliding grasp's eyelet is on the grasp segment g_in -> g_out (..., 3) [m],
    NumPy: ``at`` of the way out (:attr:`Ring.eyelet_at`; the centre of
    :func:`eyelet_points`; the catch rules' and the replay's eyelet)."""
    g_in = np.asarray(g_in, float)
    return g_in + float(at) * (np.asarray(g_out, float) - g_in)


def eyelet_points(g_in, g_out, at=EYELET_AT) -> tuple[jax.Array, jax.Array]:
    """The sliding model's grasp points [m]: the ring runs through an eyelet on the grasp
    segment g_in -> g_out (``at`` of the way out, :attr:`Ring.eyelet_at`), so the segment
    shrinks onto the eyelet, keeping 2 :data:`EYELET_HALF` along its direction (eqs. 11-14
    then add that, not g_w)."""
    e = g_out - g_in
    mid = g_in + jnp.asarray(at, e.dtype) * e
    u = e / _safe_norm(e)[..., None]
    return mid - EYELET_HALF * u, mid + EYELET_HALF * u


def drape_held(a, b, R, mu) -> jax.Array:
    """Whether a strand draped over the top face from ``a`` to ``b`` (cylinder frame,
    (..., 3) [m], in the vertical plane through them: eq. 14's path) is held there by
    Coulomb friction of coefficient ``mu`` at its two rim points: at each, the strand's
    pull along the rim's tangent (which slides the drape towards its shorter wrap round
    the side) is at most ``mu`` times its pull across the rim edge. Both pulls are the
    tension times the sum of the unit vectors from the rim point to its neighbours on the
    path, so the test does not depend on the tension. True where the chord misses the
    disk in xy (nothing to slide off). Bool, broadcasts; no gradient (a contact state).

    The sideways pull grows with the chord's angle to the rim's radius (zero through the
    centre, the whole pull at the edge of the disk) and with how steeply the ends hang: a
    chord 1 mm inside the edge of a 50 mm disk with its ends straight below the rim
    slides unless mu >= 0.96 (tests/test_ring_held.py, the closed form)."""
    a, b = jnp.asarray(a), jnp.asarray(b)
    dtype = _float_dtype(a, b)
    a, b = a.astype(dtype), b.astype(dtype)
    e, _, u1, u2, dp2 = _rim_crossing(a[..., :2], b[..., :2], jnp.asarray(R, dtype))
    h2 = R * R - dp2
    rim = [a[..., :2] + u[..., None] * e for u in (u1, u2)]
    rim = [jnp.concatenate([c, jnp.zeros_like(c[..., :1])], axis=-1) for c in rim]
    ok = jnp.ones(jnp.broadcast_shapes(a.shape, b.shape)[:-1], bool)
    for c, prev, nxt in ((rim[0], a, rim[1]), (rim[1], rim[0], b)):
        f = sum((p - c) / jnp.maximum(_safe_norm(p - c), 1e-12)[..., None] for p in (prev, nxt))
        t = jnp.stack([-c[..., 1], c[..., 0], jnp.zeros_like(c[..., 0])], -1) / R
        ft = jnp.sum(f * t, axis=-1)
        fn = _safe_norm(f - ft[..., None] * t)
        ok = ok & (jnp.abs(ft) <= mu * fn + 1e-12)
    return ok | (h2 <= 0.0)


def _shape(gL_in, gL_out, gR_in, gR_out, ring: Ring, R, h, state=None, *,
           polylines: bool, model: str = "paper") -> RingShape:
    dtype = _float_dtype(gL_in, gL_out, gR_in, gR_out)
    gL_in, gL_out, gR_in, gR_out = (jnp.asarray(p, dtype) for p in (gL_in, gL_out, gR_in, gR_out))
    if model == "sliding":
        gL_in, gL_out = eyelet_points(gL_in, gL_out, ring.eyelet_at)
        gR_in, gR_out = eyelet_points(gR_in, gR_out, ring.eyelet_at)
    shape = jnp.broadcast_shapes(gL_in.shape, gL_out.shape, gR_in.shape, gR_out.shape)
    caught, front = _state_flags(state, shape[:-1])
    shape = caught.shape + (3,)
    gL_in, gL_out, gR_in, gR_out = (
        jnp.broadcast_to(p, shape) for p in (gL_in, gL_out, gR_in, gR_out)
    )
    R = jnp.asarray(R, dtype)
    h = jnp.asarray(h, dtype)
    g_w = jnp.asarray(2 * EYELET_HALF if model == "sliding" else ring.g_w, dtype)
    wrap, drape = (_wrap, _drape) if polylines else (_wrap_fast, _drape_fast)
    l_in, in_wrapped, w_in = _s_in(gL_in, gR_in, R, h, g_w, caught, wrap, dtype)
    # the sliding model keeps a caught ring's drape where friction at the rim holds it
    held = (caught & ~front & drape_held(gL_out, gR_out, R, DRAPE_MU) if model == "sliding"
            else jnp.zeros_like(caught))
    o = _s_out(gL_out, gR_out, R, h, g_w, caught, front, wrap, drape, dtype, held)
    x_d = deformation_from_lengths(l_in, o["l_out"], ring, model)
    if not polylines:
        empty = jnp.zeros(shape[:-1] + (0, 3), dtype)
        return RingShape(l_in, o["l_out"], x_d, in_wrapped, o["mode"], o["out_contacts"],
                         empty, empty, empty, empty)
    return RingShape(l_in, o["l_out"], x_d, in_wrapped, o["mode"], o["out_contacts"],
                     *_shape_polylines(gL_in, gR_in, gL_out, gR_out, w_in, in_wrapped, o))


def _spans(a, b, h):
    """At least one end below the top and not both below the bottom (z [m])."""
    zmin = jnp.minimum(a[..., 2], b[..., 2])
    zmax = jnp.maximum(a[..., 2], b[..., 2])
    return (zmin < 0) & (zmax > -h)


def _s_in(gL_in, gR_in, R, h, g_w, caught, wrap, dtype) -> tuple:
    """s_in's length [m] (with its held piece g_w), whether it is wrapped, and its wrap:
    wrapped (eq. 12) or straight (eq. 11); the shorter way round, or once caught round
    the back (via -x) however far the grippers advance."""
    straight_in = _safe_norm(gR_in - gL_in)
    w_in = wrap(gL_in, gR_in, R, jnp.where(caught, -1.0, 0.0).astype(dtype))
    in_wrapped = _spans(gL_in, gR_in, h) & w_in["wrapped"]
    l_in = jnp.where(in_wrapped, w_in["length"], straight_in) + g_w
    return l_in, in_wrapped, w_in


def _s_out(gL_out, gR_out, R, h, g_w, caught, front, wrap, drape, dtype, held) -> dict:
    """s_out: straight (eq. 13) or the shortest of draped over the top (eq. 14), draped
    under the bottom (eq. 14 mirrored) and wrapped around the side (eq. 12; the shorter
    way, or once s_in is caught round the front; not where ``held``: the drape held by
    friction, :func:`drape_held`). Once s_out has slipped off to the front
    (state.out_front) only the front wrap remains (straight when the chord clears the
    disk). Returns its length [m] (with g_w), mode (0 straight, 1 top, 2 bottom, 3 wrap),
    rim contacts, and the paths (with the bottom's mirror and shift) for the polylines."""
    straight_out = _safe_norm(gR_out - gL_out)
    top = drape(gL_out, gR_out, R)
    mirror = jnp.array([1.0, 1.0, -1.0], dtype)
    shift = jnp.stack([jnp.zeros_like(h), jnp.zeros_like(h), -h], -1)
    bot = drape(mirror * gL_out + shift, mirror * gR_out + shift, R)
    w_out = wrap(gL_out, gR_out, R, jnp.where(caught, 1.0, 0.0).astype(dtype))
    outside = (_safe_norm(gL_out[..., :2]) >= R) & (_safe_norm(gR_out[..., :2]) >= R)
    out_spans = _spans(gL_out, gR_out, h)
    wrap_ok = (outside | front) & out_spans & w_out["wrapped"] & ~(held & top["crossing"])
    inf = jnp.asarray(jnp.inf, dtype)
    not_front = ~front
    cand = jnp.stack(
        [
            straight_out,
            jnp.where(top["crossing"] & not_front, top["length"], inf),
            jnp.where(bot["crossing"] & not_front, bot["length"], inf),
            jnp.where(wrap_ok, w_out["length"], inf),
        ],
        -1,
    )
    # the xy segment crosses the disk (same test for bottom); a front strand is wrapped
    # exactly when its front wrap touches the disk
    crossing_out = jnp.where(front, wrap_ok, top["crossing"])
    # Safe min: the straight candidate is always finite, so the min is finite.
    l_out_c = jnp.min(jnp.where(crossing_out[..., None], cand[..., 1:], cand[..., :1]), -1)
    mode = jnp.where(crossing_out, 1 + jnp.argmin(cand[..., 1:], axis=-1), 0).astype(jnp.int32)
    l_out = l_out_c + g_w
    n_top = top["has1"].astype(jnp.int32) + top["has2"].astype(jnp.int32)
    n_bot = bot["has1"].astype(jnp.int32) + bot["has2"].astype(jnp.int32)
    out_contacts = jnp.where(mode == 1, n_top, jnp.where(mode == 2, n_bot, 0)).astype(jnp.int32)
    # a draped path without rim contacts is the straight spring
    mode = jnp.where((mode == 1) | (mode == 2), jnp.where(out_contacts > 0, mode, 0), mode)
    return {"l_out": l_out, "mode": mode, "out_contacts": out_contacts, "top": top,
            "bot": bot, "w_out": w_out, "mirror": mirror, "shift": shift}


def _shape_polylines(gL_in, gR_in, gL_out, gR_out, w_in, in_wrapped, o: dict) -> tuple:
    """The strands' polylines and contact points [m] (:class:`RingShape`'s last four
    fields) from the paths :func:`_s_in` and :func:`_s_out` chose."""
    wp_in, wc_in = _wrap_poly(w_in, gL_in, gR_in)
    in_points = jnp.where(in_wrapped[..., None, None], wp_in, _straight_poly(gL_in, gR_in))
    ends_in = jnp.stack([gL_in, gR_in], -2)
    in_contact_points = jnp.where(in_wrapped[..., None, None], wc_in, ends_in)
    mirror, shift = o["mirror"], o["shift"]
    tp, tc = _drape_poly(o["top"], gL_out, gR_out)
    bp, bc = _drape_poly(o["bot"], mirror * gL_out + shift, mirror * gR_out + shift)
    bp, bc = mirror * bp + shift[..., None, :], mirror * bc + shift[..., None, :]
    wp, wc = _wrap_poly(o["w_out"], gL_out, gR_out)
    sp = _straight_poly(gL_out, gR_out)
    ends_out = jnp.stack([gL_out, gR_out], -2)
    m = o["mode"][..., None, None]
    out_points = jnp.where(m == 1, tp, jnp.where(m == 2, bp, jnp.where(m == 3, wp, sp)))
    out_contact_points = jnp.where(
        m == 1, tc, jnp.where(m == 2, bc, jnp.where(m == 3, wc, ends_out))
    )
    return in_points, out_points, in_contact_points, out_contact_points


@exported_jit(name="ring_shape_full")
def _shape_full(gL_in, gL_out, gR_in, gR_out, ring, R, h, state, model="paper") -> RingShape:
    return _shape(gL_in, gL_out, gR_in, gR_out, ring, R, h, state, polylines=True,
                  model=model)


@exported_jit(name="ring_shape_fast")
def _shape_fast(gL_in, gL_out, gR_in, gR_out, ring, R, h, state, model="paper") -> RingShape:
    # one compiled program per shape: called eagerly, _shape dispatched ~300 small
    # programs, each traced and loaded anew in every process (the CLI's start-up)
    return _shape(gL_in, gL_out, gR_in, gR_out, ring, R, h, state, polylines=False,
                  model=model)


def check_ring_model(model: str) -> str:
    """``model`` if it is one of :data:`RING_MODELS`, else a ValueError naming it."""
    if model not in RING_MODELS:
        raise ValueError(f"ring model {model!r} is not one of {RING_MODELS}")
    return model


def strand_extensions(l_in, l_out, ring: Ring) -> tuple[jax.Array, jax.Array]:
    """Each spring's extension over its own rest length ``L0 / 2`` (eq. 1) [m]:
    ``(l_in - L0/2, l_out - L0/2)``."""
    half = 0.5 * rest_length(ring).astype(_float_dtype(l_in, l_out))
    return l_in - half, l_out - half


def deformation_from_lengths(l_in, l_out, ring: Ring, model: str = "paper") -> jax.Array:
    """The ring's deformation x_d [m] from its spring lengths (eqs. 11-14) [m].

    ``"paper"``: eq. 9, ``x_d = l_in + l_out - L0`` (the springs in series: their tension
    equalises through the grippers). ``"held"``: the grippers hold the ring firmly
    (assumption 1), so each spring keeps its own rest length ``L0 / 2`` (eq. 1) and a
    slack one cannot lend length to a stretched one: with the extensions ``x_in``,
    ``x_out`` (:func:`strand_extensions`), ``x_d = max(x_in, 0) + max(x_out, 0)`` while
    either is taut and the larger (negative) extension while both are slack; continuous,
    and equal to eq. 9 when both are taut. Measured (``chompjax validate``, pr2-paper
    replay): "held" agrees with the simulated stretch within tolerance at every taut sample
    (largest error 13.7 mm), eq. 9 misses it at 989 of 1495 (by up to 79.6 mm), because
    the replayed ring's s_out hangs slack in front while s_in carries the stretch.
    ``"sliding"``: eq. 9 (the ring slides through the eyelets, so the springs share their
    length), its lengths those of :func:`eyelet_points`.
    """
    if check_ring_model(model) in ("paper", "sliding"):
        return l_in + l_out - rest_length(ring).astype(_float_dtype(l_in, l_out))
    x_in, x_out = strand_extensions(l_in, l_out, ring)
    return (jnp.maximum(x_in, 0.0) + jnp.maximum(x_out, 0.0)
            + jnp.minimum(jnp.maximum(x_in, x_out), 0.0))


def energy_from_lengths(l_in, l_out, ring: Ring, model: str = "paper") -> jax.Array:
    """The ring's spring energy U [J] from its spring lengths [m] (eq. 7).

    ``"paper"``: ``1/2 k max(x_d, 0)^2`` with x_d of eq. 9 and k of eq. 8. ``"held"``: the
    two springs side by side between the grippers, each of rest length L0/2 and so of
    stiffness 2k: ``1/2 (2k) (max(x_in, 0)^2 + max(x_out, 0)^2)`` (equal to the paper's
    when x_in = x_out). ``"sliding"``: as ``"paper"`` (its lengths are eyelet_points')."""
    if check_ring_model(model) in ("paper", "sliding"):
        return ring_energy(deformation_from_lengths(l_in, l_out, ring), ring)
    x_in, x_out = strand_extensions(l_in, l_out, ring)
    k2 = 2.0 * ring_stiffness(ring).astype(_float_dtype(l_in, l_out))
    return 0.5 * k2 * (jnp.maximum(x_in, 0.0) ** 2 + jnp.maximum(x_out, 0.0) ** 2)


def spring_lengths(gL_in, gL_out, gR_in, gR_out, ring: Ring, R, h,
                   state: RingState | None = None,
                   model: str = "paper") -> tuple[jax.Array, jax.Array]:
    """The spring lengths ``(l_in, l_out)`` [m] (eqs. 11-14, each with its g_w; with
    ``model="sliding"`` through :func:`eyelet_points`) of :func:`ring_deformation`."""
    if model == "sliding":
        sh = _shape_fast(gL_in, gL_out, gR_in, gR_out, ring, R, h, state, model=model)
    else:                                   # the same program for "paper" and "held"
        sh = _shape_fast(gL_in, gL_out, gR_in, gR_out, ring, R, h, state)
    return sh.l_in, sh.l_out


def ring_deformation(gL_in, gL_out, gR_in, gR_out, ring: Ring, R, h,
                     state: RingState | None = None, model: str = "paper") -> jax.Array:
    """Ring deformation ``x_d = l_in + l_out - L0`` [m] (eq. 9; negative when slack), or
    the firm-grasp deformation with ``model="held"`` (:func:`deformation_from_lengths`).

    ``l_in`` (gL_in-gR_in) is eq. 12 or 11, ``l_out`` (gL_out-gR_out) eq. 14 or 13; see the
    module docstring for the mode choice. ``state`` picks the branch the plan's history
    decided (sec. 4.2): caught, s_in wraps round the back however far the grippers advance.

    Args:
        gL_in, gL_out, gR_in, gR_out: grasp points ``(..., 3)`` [m], cylinder-centred.
        ring: ring parameters.
        R: cylinder radius [m].
        h: cylinder height [m] (finite).
        state: the ring's :class:`RingState` (None: nothing caught).
        model: ``"paper"`` (eq. 9), ``"held"`` or ``"sliding"``
            (:func:`deformation_from_lengths`).
    """
    return _shape_fast(gL_in, gL_out, gR_in, gR_out, ring, R, h, state,
                       model=check_ring_model(model)).x_d


def ring_shape(gL_in, gL_out, gR_in, gR_out, ring: Ring, R, h,
               state: RingState | None = None, model: str = "paper") -> RingShape:
    """Approximated ring shape: lengths, x_d (eq. 9), contact flags and polylines [m].

    Follows the same branch as :func:`ring_deformation` for the same ``state``.

    Args:
        gL_in, gL_out, gR_in, gR_out: grasp points ``(..., 3)`` [m], cylinder-centred.
        ring: ring parameters.
        R: cylinder radius [m].
        h: cylinder height [m] (finite).
        state: the ring's :class:`RingState` (None: nothing caught).

    Returns:
        A :class:`RingShape` with fixed-size arrays (polylines ``(..., N_POLY, 3)``).
    """
    return _shape_full(gL_in, gL_out, gR_in, gR_out, ring, R, h,
                       RingState.initial() if state is None else state,
                       model=check_ring_model(model))


def advance_ring_state(state: RingState, shape: RingShape, gL_out, gR_out,
                       caught=False) -> RingState:
    """The ring's state after a configuration (sec. 4.2; the history of the plan).

    ``in_caught`` is set, and stays set, once ``caught`` holds (the task's catch test: s_in
    lowered below the top behind the cylinder, clear of it, so its length does not change).
    ``out_front`` is set, once already caught, when s_out (in ``shape``, evaluated with
    ``state``) is no longer draped: round the front (``out_mode == 3``) or straight in front
    (``out_mode == 0``, the chord's mid-point ahead of the axis, both ends below the top);
    there the front wrap is already the shortest candidate, so x_d does not change either.
    At the catch itself s_out may change contact (from round the back side, which a caught
    ring no longer allows, to over the top): a strand contact change, a few mm of x_d.

    Args:
        state: the state ``shape`` was evaluated with.
        shape: :func:`ring_shape` (or its flags) at the configuration.
        gL_out, gR_out: the outside grasp points ``(..., 3)`` [m], cylinder-centred.
        caught: bool, the task's catch test at the configuration.
    """
    gL_out, gR_out = jnp.asarray(gL_out), jnp.asarray(gR_out)
    was = jnp.asarray(state.in_caught, bool)
    ahead = 0.5 * (gL_out[..., 0] + gR_out[..., 0]) > 0
    below = jnp.maximum(gL_out[..., 2], gR_out[..., 2]) < 0
    off_top = (shape.out_mode == 3) | ((shape.out_mode == 0) & ahead & below)
    return RingState(in_caught=was | jnp.asarray(caught, bool),
                     out_front=jnp.asarray(state.out_front, bool) | (was & off_top))


def is_stretched(P_L, P_R, ring: Ring) -> jax.Array:
    """Paper's stretch test ``2 (||P_R - P_L|| + g_w) > L0`` (eq. 10), bool.

    Reference only: it assumes two equal straight springs; ``x_d > 0`` (eq. 9) generalises it.

    Args:
        P_L, P_R: gripper (grasp) positions ``(..., 3)`` [m].
        ring: ring parameters.
    """
    P_L, P_R = jnp.asarray(P_L), jnp.asarray(P_R)
    dtype = _float_dtype(P_L, P_R)
    g_w = jnp.asarray(ring.g_w, dtype)
    return 2.0 * (_safe_norm(P_R - P_L) + g_w) > rest_length(ring).astype(dtype)


def ring_energy(x_d, ring: Ring) -> jax.Array:
    """Spring potential energy ``U = 1/2 k max(x_d, 0)^2`` [J] (eq. 7; zero while slack).

    Args:
        x_d: deformation [m] (eq. 9), any shape.
        ring: ring parameters (k from eq. 8).
    """
    x_d = jnp.asarray(x_d)
    dtype = _float_dtype(x_d)
    x = jnp.maximum(x_d.astype(dtype), 0.0)
    return 0.5 * ring_stiffness(ring).astype(dtype) * x * x


def ring_energy_from_grasp(gL_in, gL_out, gR_in, gR_out, ring: Ring, R, h,
                           state: RingState | None = None, model: str = "paper") -> jax.Array:
    """Ring energy from the four grasp points [J] (eqs. 7-14).

    Args:
        gL_in, gL_out, gR_in, gR_out: grasp points ``(..., 3)`` [m], cylinder-centred.
        ring: ring parameters.
        R: cylinder radius [m].
        h: cylinder height [m].
        state: the ring's :class:`RingState` (None: nothing caught).
        model: ``"paper"`` (eq. 9), ``"held"`` or ``"sliding"``
            (:func:`deformation_from_lengths`).
    """
    return energy_from_lengths(*spring_lengths(gL_in, gL_out, gR_in, gR_out, ring, R, h, state,
                                               model), ring, model)
