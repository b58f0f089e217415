"""Signed distance fields and workspace collision costs for CHOMP ring insertion.

All distances are in metres and signed: negative inside an obstacle, zero on its
surface, positive outside. Every SDF is pure, ``jit``/``vmap``/``grad``-able, accepts
points of any leading batch shape ``(..., 3)`` and keeps the floating dtype of the
points. Primitive parameters broadcast against the leading batch dimensions of the
points (this is how :func:`scene_sdf` evaluates all primitives at once).

Gradients are NaN-free everywhere, including on a cylinder axis, on rims, edges and
corners and at the centre of a sphere or box: every norm goes through
:func:`safe_norm` and every ``jnp.where`` branch that could produce ``inf``/``nan`` is
fed a substituted safe input (the "double where" trick).

The workspace collision costs c(d) are paper eq. 16 (original CHOMP, Zucker et al.
2013) and eq. 17 (the paper's proposal).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping, Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Box",
    "CollisionCostParams",
    "Cylinder",
    "HalfSpace",
    "Scene",
    "Sphere",
    "collision_cost",
    "collision_cost_original",
    "collision_cost_proposed",
    "make_scene",
    "safe_norm",
    "safe_sqrt",
    "scene_sdf",
    "scene_sdf_xyz",
    "sdf_box",
    "sdf_cylinder",
    "sdf_halfspace",
    "sdf_sphere",
    "sphere_distance",
    "sphere_distance_xyz",
    "sphere_pair_distance",
]

COST_FORMS = ("original", "proposed")

# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def _as_points(x: Any) -> jax.Array:
    """Returns ``x`` as a floating JAX array (integers become the default float)."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _like(value: Any, ref: jax.Array) -> jax.Array:
    """Casts a parameter to the dtype of the reference array."""
    return jnp.asarray(value, dtype=ref.dtype)


def safe_norm(v: jax.Array, axis: int = -1, eps: float = 0.0) -> jax.Array:
    """Euclidean norm whose derivatives are finite at (and near) zero.

    The norm is computed on a substituted safe input where ``|v|^2 <= eps^2`` (by
    default only where it is exactly zero, including underflow), and the result is
    selected afterwards, so no ``0 * inf`` appears in the forward or reverse pass.
    The value is exact everywhere; the gradient is zero where ``|v| <= eps``.

    Args:
      v: Array of vectors.
      axis: Axis holding the vector components.
      eps: Threshold below which the gradient is set to zero.

    Returns:
      The norm, with ``axis`` removed.
    """
    v = jnp.asarray(v)
    sq = jnp.sum(v * v, axis=axis)
    small = sq <= jnp.asarray(eps, sq.dtype) ** 2
    safe_sq = jnp.where(small, jnp.ones_like(sq), sq)
    norm = jnp.sqrt(safe_sq)
    return jnp.where(small, jnp.sqrt(jax.lax.stop_gradient(sq)), norm)


def _safe_normalize(v: jax.Array) -> jax.Array:
    """Unit vector along ``v`` (zero vector stays zero, gradients stay finite)."""
    n = safe_norm(v)
    return v / jnp.where(n > 0, n, jnp.ones_like(n))[..., None]


def _xyz(x: jax.Array) -> tuple:
    """The components (x, y, z) of points ``(..., 3)``, each ``(...)``."""
    return x[..., 0], x[..., 1], x[..., 2]


def _dot(a: tuple, b: tuple) -> jax.Array:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def safe_sqrt(sq: jax.Array) -> jax.Array:
    """sqrt(max(sq, 0)) with a finite derivative at 0 (zero below a floor ``f``):
    ``sqrt(max(sq, f)) - sqrt(f)``, ``f = tiny^(2/3)`` of the dtype (1e-205 in float64,
    5e-26 in float32), so the value is exact to ``sqrt(f)`` (3e-103 / 2e-13 m) and the
    first two derivatives stay finite.

    No select: the double-where form (``where(sq > 0, sqrt(where(sq > 0, sq, 1)), 0)``)
    computes its test twice, and XLA may fuse the copies apart; on a box's surface they
    disagreed (``|local| - he`` rounded to 1e-17 in one and to 0 in the other) and the
    distance came out 1.0 instead of 0 (``tests/test_collision_sdf.py``'s fuzz case, XLA
    CPU at optimisation level 0 with the classic emitters, the test suite's settings)."""
    floor = jnp.asarray(np.finfo(jnp.result_type(sq)).tiny ** (2.0 / 3.0), jnp.result_type(sq))
    return jnp.sqrt(jnp.maximum(sq, floor)) - jnp.sqrt(floor)


def _sdf_from_q(q: tuple) -> jax.Array:
    """Exact SDF from the folded offset components ``q``:
    ``length(max(q, 0)) + min(max_i q_i, 0)``."""
    pos = [jnp.maximum(c, 0.0) for c in q]
    outside = safe_sqrt(sum(c * c for c in pos))
    inside = q[0]
    for c in q[1:]:
        inside = jnp.maximum(inside, c)
    return outside + jnp.minimum(inside, 0.0)


# ---------------------------------------------------------------------------
# Primitive signed distance functions
#
# Each is written once on component tuples ``x = (x, y, z)`` (the ``*_xyz`` functions:
# "structure of arrays", so thousands of points vectorise along their own axes instead
# of along a length-3 axis) and exposed on ``(..., 3)`` points by a thin wrapper.
# ---------------------------------------------------------------------------


def cylinder_xyz(x: tuple, centre: tuple, axis: tuple, radius: Any, height: Any) -> jax.Array:
    """:func:`sdf_cylinder` on components; ``axis`` must be a unit vector."""
    rel = tuple(xi - ci for xi, ci in zip(x, centre))
    h = _dot(rel, axis)
    radial = tuple(ri - h * ai for ri, ai in zip(rel, axis))
    r = safe_sqrt(_dot(radial, radial))
    qr = r - radius
    qh = jnp.abs(h) - 0.5 * height
    # _sdf_from_q written out for the two components
    a, b = jnp.maximum(qr, 0.0), jnp.maximum(qh, 0.0)
    return safe_sqrt(a * a + b * b) + jnp.minimum(jnp.maximum(qr, qh), 0.0)


def box_xyz(x: tuple, centre: tuple, rotation: jax.Array, half_extents: tuple) -> jax.Array:
    """:func:`sdf_box` on components (``rotation[..., i, j]``: axis j's component i)."""
    rel = tuple(xi - ci for xi, ci in zip(x, centre))
    local = tuple(_dot(rel, (rotation[..., 0, j], rotation[..., 1, j], rotation[..., 2, j]))
                  for j in range(3))
    return _sdf_from_q(tuple(jnp.abs(li) - hj for li, hj in zip(local, half_extents)))


def sphere_xyz(x: tuple, centre: tuple, radius: Any) -> jax.Array:
    """:func:`sdf_sphere` on components."""
    rel = tuple(xi - ci for xi, ci in zip(x, centre))
    return safe_sqrt(_dot(rel, rel)) - radius


def halfspace_xyz(x: tuple, point: tuple, normal: tuple) -> jax.Array:
    """:func:`sdf_halfspace` on components; ``normal`` must be a unit vector."""
    return _dot(tuple(xi - pi for xi, pi in zip(x, point)), normal)


def sdf_cylinder(
    x: jax.Array, centre: jax.Array, axis: jax.Array, radius: Any, height: Any
) -> jax.Array:
    """Exact signed distance to a finite solid cylinder (metres).

    In the (radial, axial) frame ``q = (r - radius, |h| - height/2)`` and
    ``d = |max(q, 0)| + min(max(q_r, q_h), 0)``, which is exact at the rim and caps.

    Args:
      x: Points, shape ``(..., 3)`` [m].
      centre: Centre of the cylinder (mid-height on its axis), shape ``(..., 3)`` [m].
      axis: Axis direction, shape ``(..., 3)`` (normalised internally).
      radius: Radius [m], shape broadcastable to ``x.shape[:-1]``.
      height: Full length along the axis [m].

    Returns:
      Signed distance, shape ``x.shape[:-1]`` (broadcast with the parameters).
    """
    x = _as_points(x)
    a = _safe_normalize(_like(axis, x))
    return cylinder_xyz(_xyz(x), _xyz(_like(centre, x)), _xyz(a), _like(radius, x),
                        _like(height, x))


def sdf_box(
    x: jax.Array, centre: jax.Array, rotation: jax.Array, half_extents: jax.Array
) -> jax.Array:
    """Exact signed distance to an oriented solid box (metres).

    Args:
      x: Points, shape ``(..., 3)`` [m].
      centre: Box centre, shape ``(..., 3)`` [m].
      rotation: Rotation matrix ``(..., 3, 3)`` whose columns are the box axes in the
        world frame (local point ``p = R^T (x - centre)``).
      half_extents: Half side lengths along the box axes, shape ``(..., 3)`` [m].

    Returns:
      Signed distance, shape ``x.shape[:-1]`` (broadcast with the parameters).
    """
    x = _as_points(x)
    return box_xyz(_xyz(x), _xyz(_like(centre, x)), _like(rotation, x),
                   _xyz(_like(half_extents, x)))


def sdf_sphere(x: jax.Array, centre: jax.Array, radius: Any) -> jax.Array:
    """Exact signed distance to a solid sphere (metres).

    Args:
      x: Points, shape ``(..., 3)`` [m].
      centre: Sphere centre, shape ``(..., 3)`` [m].
      radius: Radius [m].

    Returns:
      Signed distance, shape ``x.shape[:-1]`` (broadcast with the parameters).
    """
    x = _as_points(x)
    return sphere_xyz(_xyz(x), _xyz(_like(centre, x)), _like(radius, x))


def sdf_halfspace(x: jax.Array, point: jax.Array, normal: jax.Array) -> jax.Array:
    """Signed distance to the half-space ``{y : (y - point) . n <= 0}`` (metres).

    E.g. a table top with ``normal = (0, 0, 1)``: negative below the surface.

    Args:
      x: Points, shape ``(..., 3)`` [m].
      point: Any point on the boundary plane, shape ``(..., 3)`` [m].
      normal: Outward normal (normalised internally), shape ``(..., 3)``.

    Returns:
      Signed distance, shape ``x.shape[:-1]`` (broadcast with the parameters).
    """
    x = _as_points(x)
    n = _safe_normalize(_like(normal, x))
    return halfspace_xyz(_xyz(x), _xyz(_like(point, x)), _xyz(n))


# ---------------------------------------------------------------------------
# Primitive specifications and validation
# ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Cylinder:
    """Finite solid cylinder: centre (mid-height) [m], axis, radius [m], full height [m]."""

    centre: Any
    axis: Any
    radius: float
    height: float


@dataclasses.dataclass(frozen=True)
class Box:
    """Oriented solid box: centre [m], half extents [m], rotation (columns = box axes)."""

    centre: Any
    half_extents: Any
    rotation: Any = None


@dataclasses.dataclass(frozen=True)
class Sphere:
    """Solid sphere: centre [m], radius [m]."""

    centre: Any
    radius: float


@dataclasses.dataclass(frozen=True)
class HalfSpace:
    """Half-space below the plane through ``point`` with outward ``normal``."""

    point: Any
    normal: Any


def _vec3(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must be a 3-vector, got shape {arr.shape}: {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf), got {value!r}")
    return arr


def _unit3(value: Any, name: str) -> np.ndarray:
    arr = _vec3(value, name)
    n = float(np.linalg.norm(arr))
    if n < 1e-12:
        raise ValueError(f"{name} must be a non-zero vector, got {value!r}")
    return arr / n


def _positive(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number (> 0), got {value!r}")
    return v


def _rotation(value: Any, name: str) -> np.ndarray:
    if value is None:
        return np.eye(3)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 rotation matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf), got {value!r}")
    if not np.allclose(arr.T @ arr, np.eye(3), atol=1e-6) or np.linalg.det(arr) <= 0.0:
        raise ValueError(
            f"{name} must be a proper rotation (R^T R = I, det R = +1), got {arr.tolist()}"
        )
    return arr


def _coerce(spec: Any, cls: type, name: str) -> Any:
    if isinstance(spec, cls):
        return spec
    if isinstance(spec, Mapping):
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(spec) - set(allowed))
        if unknown:
            raise ValueError(f"{name}: unknown keys {unknown}; allowed keys are {allowed}")
        try:
            return cls(**spec)
        except TypeError as err:
            raise ValueError(f"{name}: {err}; allowed keys are {allowed}") from None
    raise ValueError(
        f"{name} must be a {cls.__name__} or a dict, got {type(spec).__name__}: {spec!r}"
    )


# ---------------------------------------------------------------------------
# ---------------------------------------------------------------------------
# Scene
# ---------------------------------------------------------------------------

_SCENE_FIELDS = (
    "cylinder_centres",
    "cylinder_axes",
    "cylinder_radii",
    "cylinder_heights",
    "box_centres",
    "box_rotations",
    "box_half_extents",
    "sphere_centres",
    "sphere_radii",
    "halfspace_points",
    "halfspace_normals",
)


@dataclasses.dataclass(frozen=True)
class Scene:
    """Static obstacles, stacked per primitive type (a JAX pytree; all fields are leaves).

    Shapes: cylinders ``(C,3), (C,3), (C,), (C,)``; boxes ``(B,3), (B,3,3), (B,3)``;
    spheres ``(S,3), (S,)``; half-spaces ``(H,3), (H,3)``. Any count may be 0.
    Build with :func:`make_scene` or :meth:`Scene.from_cylinder` (which validate).
    """

    cylinder_centres: jax.Array
    cylinder_axes: jax.Array
    cylinder_radii: jax.Array
    cylinder_heights: jax.Array
    box_centres: jax.Array
    box_rotations: jax.Array
    box_half_extents: jax.Array
    sphere_centres: jax.Array
    sphere_radii: jax.Array
    halfspace_points: jax.Array
    halfspace_normals: jax.Array

    @classmethod
    def from_cylinder(cls, centre: Any, axis: Any, radius: float, height: float) -> Scene:
        """Scene with a single cylinder (centre at mid-height [m], axis, radius, height [m])."""
        return make_scene(cylinders=[Cylinder(centre, axis, radius, height)])

    @property
    def num_primitives(self) -> int:
        """Total number of primitives (static)."""
        return (
            self.cylinder_radii.shape[0]
            + self.box_centres.shape[0]
            + self.sphere_radii.shape[0]
            + self.halfspace_points.shape[0]
        )


jax.tree_util.register_dataclass(Scene, data_fields=list(_SCENE_FIELDS), meta_fields=[])


def _stack(rows: list[np.ndarray], shape: tuple[int, ...]) -> jax.Array:
    if not rows:
        return jnp.zeros((0, *shape))
    return jnp.asarray(np.stack(rows).reshape((len(rows), *shape)))


def make_scene(
    cylinders: Sequence[Cylinder | Mapping] = (),
    boxes: Sequence[Box | Mapping] = (),
    spheres: Sequence[Sphere | Mapping] = (),
    halfspaces: Sequence[HalfSpace | Mapping] = (),
) -> Scene:
    """Builds a validated :class:`Scene` from primitive specs (dataclasses or dicts).

    Axes and normals are normalised. Raises ``ValueError`` naming the offending value
    for non-positive or non-finite sizes, zero axes/normals, non-rotations, bad keys.
    """
    cyl = [_coerce(c, Cylinder, f"cylinders[{i}]") for i, c in enumerate(cylinders)]
    box = [_coerce(b, Box, f"boxes[{i}]") for i, b in enumerate(boxes)]
    sph = [_coerce(s, Sphere, f"spheres[{i}]") for i, s in enumerate(spheres)]
    hsp = [_coerce(h, HalfSpace, f"halfspaces[{i}]") for i, h in enumerate(halfspaces)]

    cyl_c = [_vec3(c.centre, f"cylinders[{i}].centre") for i, c in enumerate(cyl)]
    cyl_a = [_unit3(c.axis, f"cylinders[{i}].axis") for i, c in enumerate(cyl)]
    cyl_r = [_positive(c.radius, f"cylinders[{i}].radius") for i, c in enumerate(cyl)]
    cyl_h = [_positive(c.height, f"cylinders[{i}].height") for i, c in enumerate(cyl)]
    box_c = [_vec3(b.centre, f"boxes[{i}].centre") for i, b in enumerate(box)]
    box_r = [_rotation(b.rotation, f"boxes[{i}].rotation") for i, b in enumerate(box)]
    box_h = []
    for i, b in enumerate(box):
        he = _vec3(b.half_extents, f"boxes[{i}].half_extents")
        if np.any(he <= 0.0):
            raise ValueError(f"boxes[{i}].half_extents must all be > 0, got {b.half_extents!r}")
        box_h.append(he)
    sph_c = [_vec3(s.centre, f"spheres[{i}].centre") for i, s in enumerate(sph)]
    sph_r = [_positive(s.radius, f"spheres[{i}].radius") for i, s in enumerate(sph)]
    hs_p = [_vec3(h.point, f"halfspaces[{i}].point") for i, h in enumerate(hsp)]
    hs_n = [_unit3(h.normal, f"halfspaces[{i}].normal") for i, h in enumerate(hsp)]

    return Scene(
        cylinder_centres=_stack(cyl_c, (3,)),
        cylinder_axes=_stack(cyl_a, (3,)),
        cylinder_radii=_stack([np.float64(r) for r in cyl_r], ()),
        cylinder_heights=_stack([np.float64(h) for h in cyl_h], ()),
        box_centres=_stack(box_c, (3,)),
        box_rotations=_stack(box_r, (3, 3)),
        box_half_extents=_stack(box_h, (3,)),
        sphere_centres=_stack(sph_c, (3,)),
        sphere_radii=_stack([np.float64(r) for r in sph_r], ()),
        halfspace_points=_stack(hs_p, (3,)),
        halfspace_normals=_stack(hs_n, (3,)),
    )


def scene_sdf(scene: Scene, x: jax.Array) -> jax.Array:
    """Signed distance to the union of all scene primitives (min over primitives) [m].

    Args:
      scene: The obstacles.
      x: Points, shape ``(..., 3)`` [m].

    Returns:
      Signed distance, shape ``x.shape[:-1]``; ``+inf`` for an empty scene.
    """
    x = _as_points(x)
    return scene_sdf_xyz(scene, _xyz(x))


def scene_sdf_xyz(scene: Scene, x: tuple) -> jax.Array:
    """:func:`scene_sdf` on point components ``(x, y, z)``, each of shape ``(...)``."""
    dt = x[0].dtype
    c = lambda v: _xyz(v.astype(dt))
    # one primitive at a time (counts are static and small) combined with a running
    # minimum: no primitive axis to broadcast and reduce, which keeps the reverse pass of
    # thousands of points cheap
    d = None
    for i in range(scene.cylinder_radii.shape[0]):
        d = _min(d, cylinder_xyz(x, c(scene.cylinder_centres[i]), c(scene.cylinder_axes[i]),
                                 scene.cylinder_radii[i].astype(dt),
                                 scene.cylinder_heights[i].astype(dt)))
    for i in range(scene.box_centres.shape[0]):
        d = _min(d, box_xyz(x, c(scene.box_centres[i]), scene.box_rotations[i].astype(dt),
                            c(scene.box_half_extents[i])))
    for i in range(scene.sphere_radii.shape[0]):
        d = _min(d, sphere_xyz(x, c(scene.sphere_centres[i]), scene.sphere_radii[i].astype(dt)))
    for i in range(scene.halfspace_points.shape[0]):
        d = _min(d, halfspace_xyz(x, c(scene.halfspace_points[i]),
                                  c(scene.halfspace_normals[i])))
    if d is None:
        return jnp.full(jnp.shape(x[0]), jnp.inf, dtype=dt)
    return d


def _min(a, b):
    return b if a is None else jnp.minimum(a, b)


def sphere_distance(scene: Scene, centres: jax.Array, radii: Any) -> jax.Array:
    """Signed distance of body spheres to the scene: ``scene_sdf(centres) - radii`` [m].

    Args:
      scene: The obstacles.
      centres: Sphere centres, shape ``(..., 3)`` [m].
      radii: Sphere radii [m], broadcastable to ``centres.shape[:-1]``.

    Returns:
      Signed clearance, shape ``centres.shape[:-1]`` (negative when penetrating).
    """
    d = scene_sdf(scene, centres)
    return d - _like(radii, d)


def sphere_distance_xyz(scene: Scene, centres: tuple, radii: Any) -> jax.Array:
    """:func:`sphere_distance` on centre components ``(x, y, z)``."""
    d = scene_sdf_xyz(scene, centres)
    return d - _like(radii, d)


def sphere_pair_distance(ca: Any, ra: Any, cb: Any, rb: Any) -> jax.Array:
    """Signed distance between spheres: ``|c_a - c_b| - r_a - r_b`` [m], broadcasting.

    The obstacle distance of eq. 15 for arm-arm and self collision: a sphere of the moving
    arm against a sphere of the other arm (fixed during a step) or of a non-adjacent link
    of its own arm; it enters the same cost c(d) (eq. 16/17) as the scene's SDF. For all
    pairs of two sets, pass ``ca[..., :, None, :]`` and ``cb[..., None, :, :]`` (and radii
    ``ra[:, None]``, ``rb[None, :]``).

    Args:
      ca, cb: sphere centres, shapes broadcastable to each other, ``(..., 3)`` [m].
      ra, rb: radii [m], broadcastable to ``ca.shape[:-1]`` / ``cb.shape[:-1]``.

    Returns:
      Signed distance, the broadcast shape of the centres without the last axis (negative
      when the spheres overlap). NaN-free gradients where the centres coincide
      (:func:`safe_norm`: zero there).
    """
    ca, cb = _as_points(ca), _as_points(cb)
    dt = jnp.result_type(ca.dtype, cb.dtype)
    d = safe_norm(ca.astype(dt) - cb.astype(dt))
    return d - jnp.asarray(ra, dt) - jnp.asarray(rb, dt)


# ---------------------------------------------------------------------------
# Workspace collision costs (paper eq. 16 and eq. 17)
# ---------------------------------------------------------------------------


UNION_CHUNK = 8192  # points per GEMM block of sphere_union_distance (memory chunk x F)


def sphere_union_distance(p: jax.Array, co: jax.Array, ro: jax.Array,
                          chunk: int = UNION_CHUNK) -> jax.Array:
    """Signed distance (N,) [m] of points ``p`` (N, 3) to the union of the spheres ``co``
    (F, 3), ``ro`` (F,): ``min_f |p - c_f| - r_f``. The squared distances are one matrix
    product per block of ``chunk`` points (|p|^2 - 2 p.c + |c|^2, about the spheres' mean
    so that the cancellation error stays ~1e-15 m^2 in float64): 4.8x faster than the
    pairwise differences on a 64000-node grid against PR2's 191 spheres."""
    p, co = jnp.asarray(p), jnp.asarray(co)
    dt = jnp.result_type(p.dtype, co.dtype)
    mid = jnp.mean(co, axis=0)
    c = (co - mid).astype(dt)
    n = p.shape[0]
    size = min(chunk, max(n, 1))
    pad = (-n) % size
    q = jnp.concatenate([(p - mid).astype(dt), jnp.full((pad, 3), 1e3, dt)])
    cc, ro = jnp.sum(c * c, axis=-1), jnp.asarray(ro, dt)

    def block(x):
        d2 = jnp.sum(x * x, axis=-1)[:, None] - 2.0 * x @ c.T + cc
        return jnp.min(safe_sqrt(jnp.maximum(d2, 0.0)) - ro, axis=-1)

    return jax.lax.map(block, q.reshape(-1, size, 3)).reshape(-1)[:n]


def sphere_set_clearance(c: jax.Array, r: jax.Array, co: jax.Array, ro: jax.Array) -> jax.Array:
    """Least sphere-sphere clearance (..., S) [m] of spheres ``c`` (..., S, 3), ``r``
    (S,) to the fixed spheres ``co`` (F, 3), ``ro`` (F,): ``min_f |c - c_f| - r_f - r``
    (:func:`sphere_union_distance` of the centres, less their radii)."""
    c = jnp.asarray(c)
    d = sphere_union_distance(c.reshape(-1, 3), co, ro).reshape(c.shape[:-1])
    return d - jnp.asarray(r, d.dtype)


def collision_cost_original(d: jax.Array, eps: Any) -> jax.Array:
    """Original CHOMP workspace cost c(d), paper eq. 16 (Zucker et al. 2013).

    ``c = -d + eps/2`` for ``d < 0``; ``(d - eps)^2 / (2 eps)`` for ``0 <= d <= eps``;
    ``0`` for ``d > eps``. C1 continuous. Distances ``d`` and margin ``eps`` in metres.
    Elementwise; NaN-free gradients even for ``d = +-inf``.
    """
    d = _as_points(d)
    eps = _like(eps, d)
    neg = d < 0.0
    near = d <= eps
    d_lin = jnp.where(neg, d, jnp.zeros_like(d))
    d_quad = jnp.where(neg | ~near, jnp.broadcast_to(eps, d.shape), d)
    c_lin = -d_lin + 0.5 * eps
    c_quad = (d_quad - eps) ** 2 / (2.0 * eps)
    return jnp.where(neg, c_lin, jnp.where(near, c_quad, jnp.zeros_like(c_quad)))


def collision_cost_proposed(d: jax.Array, eps: Any, d_clear: Any) -> jax.Array:
    """Proposed workspace cost c(d), paper eq. 17 (implemented exactly as written).

    ``c = (eps/2) (d - eps)^2`` for ``d < d_clear``; ``0`` otherwise. Distances ``d``,
    margin ``eps`` and clearance ``d_clear`` in metres.

    * With ``d_clear = eps`` the cost is C1 at ``d = eps`` (value and slope vanish).
    * With ``d_clear < eps`` it jumps from ``(eps/2)(d_clear - eps)^2`` to 0 at
      ``d_clear`` ("c becomes zero faster").
    * Fig. 4 relation: for ``d < 0`` it is quadratic, ``eps^2`` times the original
      quadratic branch ``(d - eps)^2 / (2 eps)`` (coefficient ``eps/2`` vs
      ``1/(2 eps)``), hence much flatter than eq. 16 for ``eps < 1`` (for very deep
      penetration, roughly ``|d| > 2/eps``, the quadratic eventually exceeds eq. 16's
      linear branch).

    Elementwise; NaN-free gradients even for ``d = +-inf``.
    """
    d = _as_points(d)
    eps = _like(eps, d)
    d_clear = _like(d_clear, d)
    active = d < d_clear
    d_safe = jnp.where(active, d, jnp.broadcast_to(eps, d.shape))
    c = 0.5 * eps * (d_safe - eps) ** 2
    return jnp.where(active, c, jnp.zeros_like(c))


def _is_concrete_number(v: Any) -> bool:
    if isinstance(v, jax.Array):
        return not isinstance(v, jax.core.Tracer)
    return isinstance(v, (numbers.Real, np.ndarray, np.generic)) and not isinstance(v, bool)


@dataclasses.dataclass(frozen=True)
class CollisionCostParams:
    """Parameters of the workspace collision cost (a JAX pytree).

    Attributes:
      eps: Margin epsilon [m] (array leaf, so ``jax.vmap`` over it works).
      d_clear: Clearance of eq. 17 [m], ``0 < d_clear <= eps``; defaults to ``eps``.
        Ignored by the original form.
      form: Static switch, ``"original"`` (eq. 16) or ``"proposed"`` (eq. 17).
    """

    eps: Any
    d_clear: Any = None
    form: Literal["original", "proposed"] = dataclasses.field(
        default="proposed", metadata=dict(static=True)
    )

    def __post_init__(self):
        if self.form not in COST_FORMS:
            raise ValueError(f"form must be one of {COST_FORMS}, got {self.form!r}")
        if self.d_clear is None:
            object.__setattr__(self, "d_clear", self.eps)
        # Values are only checked when concrete (not while being traced / unflattened).
        if _is_concrete_number(self.eps):
            eps = np.asarray(self.eps, dtype=np.float64)
            if not np.all(np.isfinite(eps)) or np.any(eps <= 0.0):
                raise ValueError(f"eps must be positive and finite (> 0), got {self.eps!r}")
            if _is_concrete_number(self.d_clear):
                dc = np.asarray(self.d_clear, dtype=np.float64)
                if not np.all(np.isfinite(dc)) or np.any(dc <= 0.0) or np.any(dc > eps):
                    raise ValueError(
                        f"d_clear must satisfy 0 < d_clear <= eps (eps={self.eps!r}), "
                        f"got {self.d_clear!r}"
                    )


jax.tree_util.register_dataclass(
    CollisionCostParams, data_fields=["eps", "d_clear"], meta_fields=["form"]
)


def collision_cost(d: jax.Array, params: CollisionCostParams) -> jax.Array:
    """Workspace collision cost c(d) (eq. 16 or eq. 17, chosen by static ``params.form``).

    Args:
      d: Signed distances [m], any shape.
      params: Cost parameters.

    Returns:
      Cost, same shape as ``d``.
    """
    if params.form == "original":
        return collision_cost_original(d, params.eps)
    if params.form == "proposed":
        return collision_cost_proposed(d, params.eps, params.d_clear)
    raise ValueError(f"form must be one of {COST_FORMS}, got {params.form!r}")
