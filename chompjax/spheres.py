"""Collision spheres that cover a link's surface: every surface sample lies inside a
sphere up to a tolerance, and no sphere reaches far beyond the solid.

The collision geometry of a link (one body of the compiled MuJoCo model, plus any DAE
meshes MuJoCo cannot load) is a :class:`Solid`: a union of primitives (sphere, capsule,
cylinder, box) and convex polytopes. Mesh geoms become the convex hull of their
vertices, which is what MuJoCo's collision detection uses for a mesh geom; the mesh's own
triangles are sampled too, so the spheres also cover the mesh surface itself.

Fitting (:func:`fit_solid`) is a greedy set cover:

* surface samples, area-weighted (triangles by area, primitives exactly), with samples
  inside another geom of the same link dropped (they are not on the union's surface);
* candidate centres inside the solid: every sample moved inwards along the SDF normal by
  1, 3, 8, 20 and 50 mm (kept where still inside) and uniform interior points; a
  candidate at ``c`` has the inscribed radius ``rho(c) = -sdf(c)`` plus an overshoot
  ``e in {0, e_max / 2, e_max}``. A sphere of radius ``rho + e`` reaches at most ``e``
  beyond the solid (the ball of radius ``rho`` lies inside it), so ``e_max`` bounds the
  excess, and thin geometry (small ``rho``: fingers, finger tips) gets small spheres;
* greedy: the candidate covering most uncovered samples (within ``fit_tol``), until all
  are covered; a fresh, denser sample set is then checked and its uncovered samples added
  (up to ``rounds`` times); each sphere is finally shrunk to the samples only it covers
  and dropped if there are none, and the check repeats.

:func:`coverage_report` measures a fit on a second, independent sample set: the fraction
of the surface more than ``tol`` outside every sphere, the largest gap, and the excess
(how far the sphere surfaces reach beyond the solid; and the volume of the spheres outside
the solid relative to the solid's volume). Units: metres.

:func:`fit_links` fits a whole robot and caches it per content hash (the robot loader uses
``~/.cache/chompjax/spheres/<hash>.npz``; the environment variable
``CHOMPJAX_SPHERE_CACHE`` names another folder, or, empty, turns the cache off), and
reads the fits shipped with the package for its built-in robots (:data:`SHIPPED_STORE`,
written by ``python -m chompjax.sphere_store``). Bump :data:`CACHE_VERSION` whenever the
fitting changes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

SPHERE, CAPSULE, CYLINDER, BOX, CONVEX = "sphere", "capsule", "cylinder", "box", "convex"
CACHE_VERSION = "spheres-v1"
# fits of the built-in robots and scenarios, read when the user cache has none
SHIPPED_STORE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "spheres")


@dataclass(frozen=True)
class SphereFitParams:
    """Settings of :func:`fit_solid` [m].

    Attributes:
      tol: a surface point counts as covered when at most this far outside a sphere.
      fit_tol: the tolerance used while fitting (tighter than ``tol``, so that the
        surface between the samples is covered too).
      excess: most a sphere may reach beyond the solid, per link class (``"gripper"``:
        the links after the last arm joint, which work next to the obstacles; ``"arm"``;
        ``"body"``: links that do not move with an arm) as (class, lo, frac, hi): the
        fraction ``frac`` of the link's largest inscribed radius, clipped to [lo, hi]
        (:meth:`excess_for`).
      spacing: target distance between the first fitting samples (at most ``max_samples``
        of them; each check round draws 3 x as many).
      rounds: check-and-refit rounds.
      seed: random seed (fits are deterministic).
    """

    tol: float = 2e-3
    fit_tol: float = 1.5e-3
    excess: tuple = (("gripper", 5e-3, 0.3, 8e-3), ("arm", 20e-3, 0.5, 60e-3),
                     ("body", 40e-3, 0.5, 80e-3))
    spacing: float = 4e-3
    max_samples: int = 1500
    min_samples: int = 400
    rounds: int = 3
    seed: int = 0

    def excess_for(self, kind: str, inscribed: float) -> float:
        """Excess bound [m] of a link of class ``kind`` whose largest inscribed sphere has
        radius ``inscribed`` [m]: ``clip(frac inscribed, lo, hi)``."""
        table = {k: v for k, *v in self.excess}
        if kind not in table:
            raise ValueError(f"unknown link class {kind!r}: use one of {sorted(table)}")
        lo, frac, hi = table[kind]
        return float(np.clip(frac * inscribed, lo, max(lo, hi)))


# --------------------------------------------------------------------------------------
# Solids
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geom:
    """One convex piece of a link's collision geometry in the link frame.

    Attributes:
      kind: SPHERE (size: r), CAPSULE (r, half-length), CYLINDER (r, half-height), BOX
        (half-extents) or CONVEX (size unused).
      rot, pos: pose of the geom frame in the link frame (3, 3), (3,).
      size: (3,) as above [m].
      planes: CONVEX only, (F, 4) outward plane equations ``n . x + d`` in the link frame.
      tris: CONVEX only, (F, 3, 3) hull triangles in the link frame.
      extra_tris: triangles of the mesh the hull came from (sampled as surface too).
    """

    kind: str
    rot: np.ndarray
    pos: np.ndarray
    size: np.ndarray
    planes: np.ndarray | None = None
    tris: np.ndarray | None = None
    extra_tris: np.ndarray | None = None


def convex_geom(vertices: np.ndarray, faces: np.ndarray | None = None) -> Geom:
    """A CONVEX geom: the convex hull of mesh ``vertices`` (V, 3) in the link frame;
    ``faces`` (F, 3) of the mesh itself, if given, are sampled as surface too."""
    v = np.asarray(vertices, dtype=np.float64)
    try:
        hull = ConvexHull(v)
    except QhullError as err:
        raise ValueError(f"mesh of {len(v)} vertices has no 3-D convex hull: {err}") from err
    extra = None if faces is None else v[np.asarray(faces, int)]
    return Geom(CONVEX, np.eye(3), np.zeros(3), np.zeros(3), planes=hull.equations,
                tris=v[hull.simplices], extra_tris=extra)


def geom_key(g: Geom, decimals: int = 6) -> tuple:
    """Hashable description of a geom (for reusing a fit between identical links)."""
    if g.kind == CONVEX:
        pts = np.unique(np.round(g.tris.reshape(-1, 3), decimals), axis=0)
        return (g.kind, pts.tobytes())
    return (g.kind, np.round(g.rot, decimals).tobytes(), np.round(g.pos, decimals).tobytes(),
            np.round(g.size, decimals).tobytes())


def reflect_geom(g: Geom, m: np.ndarray) -> Geom:
    """The geom reflected by the diagonal matrix ``m`` (a mirror image)."""
    if g.kind == CONVEX:
        pts = g.tris.reshape(-1, 3) @ m
        extra = None if g.extra_tris is None else g.extra_tris @ m
        return dataclasses.replace(convex_geom(pts), extra_tris=extra)
    # the primitives are symmetric in their own coordinate planes: R -> M R M
    return dataclasses.replace(g, rot=m @ g.rot @ m, pos=m @ g.pos)


def transform_geom(g: Geom, rot: np.ndarray, pos: np.ndarray) -> Geom:
    """The geom moved by ``x -> rot x + pos`` (into another frame)."""
    if g.kind == CONVEX:
        planes = g.planes.copy()
        planes[:, :3] = g.planes[:, :3] @ rot.T
        planes[:, 3] = g.planes[:, 3] - planes[:, :3] @ pos
        extra = None if g.extra_tris is None else g.extra_tris @ rot.T + pos
        return dataclasses.replace(g, planes=planes, tris=g.tris @ rot.T + pos, extra_tris=extra)
    return dataclasses.replace(g, rot=rot @ g.rot, pos=rot @ g.pos + pos)


def _local(g: Geom, x: np.ndarray) -> np.ndarray:
    return (x - g.pos) @ g.rot


def geom_sdf(g: Geom, x: np.ndarray, exact: bool = True) -> np.ndarray:
    """Signed distance (N,) [m] of link-frame points (N, 3) to one geom (exact; with
    ``exact=False`` a CONVEX geom's distance outside is its largest plane distance, a
    lower bound with the right sign)."""
    if g.kind == CONVEX:
        inside = np.max(x @ g.planes[:, :3].T + g.planes[:, 3], axis=1)
        out = np.flatnonzero(inside > 0) if exact else []
        if len(out):
            inside = inside.copy()
            inside[out] = triangles_distance(x[out], g.tris)
        return inside
    p = _local(g, x)
    r = g.size[0]
    if g.kind == SPHERE:
        return np.linalg.norm(p, axis=1) - r
    if g.kind == CAPSULE:
        z = np.clip(p[:, 2], -g.size[1], g.size[1])
        return np.linalg.norm(p - np.column_stack([0 * z, 0 * z, z]), axis=1) - r
    if g.kind == CYLINDER:
        q = np.column_stack([np.hypot(p[:, 0], p[:, 1]) - r, np.abs(p[:, 2]) - g.size[1]])
        return np.minimum(q.max(1), 0.0) + np.linalg.norm(np.maximum(q, 0.0), axis=1)
    q = np.abs(p) - g.size
    return np.minimum(q.max(1), 0.0) + np.linalg.norm(np.maximum(q, 0.0), axis=1)


def triangles_distance(x: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Unsigned distance (N,) from points (N, 3) to the nearest of triangles (F, 3, 3):
    the closest point on each triangle by its barycentric region (Ericson, Real-Time
    Collision Detection, sec. 5.1.5)."""
    best = np.full(len(x), np.inf)
    for lo in range(0, len(x), 2048):
        p = x[lo:lo + 2048, None, :]
        a, b, c = tris[None, :, 0], tris[None, :, 1], tris[None, :, 2]
        ab, ac, ap = b - a, c - a, p - a
        d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
        bp = p - b
        d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
        cp = p - c
        d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
        va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
        den = np.where(np.abs(va + vb + vc) > 1e-30, va + vb + vc, 1.0)
        v, w = vb / den, vc / den
        q = a + v[..., None] * ab + w[..., None] * ac               # interior
        sel = lambda m, val: np.where(m[..., None], val, q)         # noqa: E731
        # edges, then vertices (later assignments win where regions are exclusive)
        t_ab = d1 / np.where(np.abs(d1 - d3) > 1e-30, d1 - d3, 1.0)
        q = sel((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[..., None] * ab)
        t_ac = d2 / np.where(np.abs(d2 - d6) > 1e-30, d2 - d6, 1.0)
        q = sel((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ac[..., None] * ac)
        den_bc = (d4 - d3) + (d5 - d6)
        t_bc = (d4 - d3) / np.where(np.abs(den_bc) > 1e-30, den_bc, 1.0)
        q = sel((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + t_bc[..., None] * (c - b))
        q = sel((d1 <= 0) & (d2 <= 0), np.broadcast_to(a, q.shape))
        q = sel((d3 >= 0) & (d4 <= d3), np.broadcast_to(b, q.shape))
        q = sel((d6 >= 0) & (d5 <= d6), np.broadcast_to(c, q.shape))
        best[lo:lo + 2048] = np.min(np.linalg.norm(p - q, axis=-1), axis=1)
    return best


def solid_sdf(geoms: list, x: np.ndarray, exact: bool = True) -> np.ndarray:
    """Signed distance (N,) [m] to the union of a link's geoms (``exact``: see
    :func:`geom_sdf`)."""
    return np.min(np.stack([geom_sdf(g, x, exact) for g in geoms]), axis=0)


def geom_area(g: Geom) -> float:
    """Surface area [m^2] of one geom (CONVEX: its hull)."""
    r = g.size[0]
    if g.kind == SPHERE:
        return 4 * np.pi * r**2
    if g.kind == CAPSULE:
        return 4 * np.pi * r**2 + 4 * np.pi * r * g.size[1]
    if g.kind == CYLINDER:
        return 2 * np.pi * r**2 + 4 * np.pi * r * g.size[1]
    if g.kind == BOX:
        a, b, c = 2 * g.size
        return 2 * (a * b + b * c + c * a)
    return float(_tri_areas(g.tris).sum())


def _tri_areas(tris: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]),
                                axis=1)


def sample_triangles(tris: np.ndarray, n: int, rng) -> np.ndarray:
    """``n`` points uniform on the union of triangles (F, 3, 3) (area-weighted)."""
    w = _tri_areas(tris)
    k = rng.choice(len(tris), n, p=w / w.sum())
    u, v = rng.random(n), rng.random(n)
    su = np.sqrt(u)
    t = tris[k]
    return ((1 - su)[:, None] * t[:, 0] + (su * (1 - v))[:, None] * t[:, 1]
            + (su * v)[:, None] * t[:, 2])


def _unit(rng, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def sample_geom(g: Geom, n: int, rng) -> np.ndarray:
    """``n`` points uniform on one geom's surface, link frame (primitives exactly)."""
    if g.kind == CONVEX:
        return sample_triangles(g.tris, n, rng)
    r, h = g.size[0], g.size[1]
    if g.kind == SPHERE:
        p = r * _unit(rng, n)
    elif g.kind == CAPSULE:
        side = rng.random(n) < (h / (h + r))                      # side 4 pi r h of 4 pi r (r+h)
        p = r * _unit(rng, n)
        p[:, 2] += np.sign(p[:, 2]) * h
        th = 2 * np.pi * rng.random(n)
        p[side] = np.column_stack([r * np.cos(th), r * np.sin(th),
                                   h * (2 * rng.random(n) - 1)])[side]
    elif g.kind == CYLINDER:
        side = rng.random(n) < (2 * h / (2 * h + r))               # 4 pi r h of 2 pi r (r+2h)
        th = 2 * np.pi * rng.random(n)
        rad = np.where(side, r, r * np.sqrt(rng.random(n)))
        z = np.where(side, h * (2 * rng.random(n) - 1), h * np.sign(rng.random(n) - 0.5))
        p = np.column_stack([rad * np.cos(th), rad * np.sin(th), z])
    else:
        s = g.size
        areas = np.array([s[1] * s[2], s[2] * s[0], s[0] * s[1]])
        ax = rng.choice(3, n, p=areas / areas.sum())
        p = (2 * rng.random((n, 3)) - 1) * s
        p[np.arange(n), ax] = s[ax] * np.sign(rng.random(n) - 0.5)
    return p @ g.rot.T + g.pos


def sample_solid(geoms: list, n: int, rng, drop_inside: float = 1e-4,
                 surface: list | None = None) -> np.ndarray:
    """About ``n`` area-weighted points on the surface of the union of ``geoms`` (and on
    the triangles of the meshes behind CONVEX geoms); points more than ``drop_inside``
    inside another geom of the union are dropped. ``surface``: indices of the geoms whose
    surfaces are sampled (default all)."""
    own = [geoms[i] for i in (range(len(geoms)) if surface is None else surface)]
    parts = [(g, None) for g in own] + [(g, g.extra_tris) for g in own
                                       if g.extra_tris is not None]
    areas = np.array([geom_area(g) if t is None else _tri_areas(t).sum() for g, t in parts])
    counts = np.maximum(np.round(n * areas / areas.sum()).astype(int), 8)
    out = []
    for (g, tris), k in zip(parts, counts):
        p = sample_geom(g, k, rng) if tris is None else sample_triangles(tris, k, rng)
        others = [h for h in geoms if h is not g]
        if others:
            p = p[solid_sdf(others, p, exact=False) > -drop_inside]
        out.append(p)
    return np.concatenate(out)


def solid_area(geoms: list) -> float:
    """Summed surface area [m^2] of the geoms (overlaps counted twice)."""
    return float(sum(geom_area(g) for g in geoms))


def _normals(geoms: list, x: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Outward unit normals (N, 3) at points near the surface (central differences)."""
    e = np.eye(3) * h
    g = np.stack([solid_sdf(geoms, x + e[k], False) - solid_sdf(geoms, x - e[k], False)
                  for k in range(3)], 1)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


# --------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------
def sphere_gaps(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """How far (N,) [m] each point lies outside the nearest sphere surface (negative:
    inside): ``min_s |p - c_s| - r_s``."""
    if len(radii) == 0:
        return np.full(len(points), np.inf)
    out = np.empty(len(points))
    for lo in range(0, len(points), 4096):
        d = np.linalg.norm(points[lo:lo + 4096, None] - centres[None], axis=-1) - radii
        out[lo:lo + 4096] = d.min(1)
    return out


def _candidates(geoms: list, src: np.ndarray, rng, n_src: int = 400, n_interior: int = 300):
    """Candidate centres (M, 3) and their inscribed radii (M,) inside the solid: at most
    ``n_src`` of the points ``src`` moved inwards by 1-50 mm, and uniform interior points."""
    if len(src) > n_src:
        src = src[rng.choice(len(src), n_src, replace=False)]
    n = _normals(geoms, src)
    depth = np.array([1e-3, 3e-3, 8e-3, 20e-3, 50e-3])
    c = (src[:, None, :] - depth[None, :, None] * n[:, None, :]).reshape(-1, 3)
    if n_interior:
        lo, hi = np.min(src, 0), np.max(src, 0)
        c = np.concatenate([c, lo + (hi - lo) * rng.random((n_interior, 3))])
    rho = -solid_sdf(geoms, c, exact=False)         # exact inside
    return c[rho > 0], rho[rho > 0]


def _with_radii(c, rho, e):
    """Each candidate centre with radii ``rho + {0, 1/2, 1} e``."""
    ks = np.array([0.0, 0.5, 1.0]) * e
    return np.repeat(c, len(ks), axis=0), (rho[:, None] + ks[None]).ravel()


def _covers(points, centres, reach, chunk: int = 2048) -> np.ndarray:
    """Boolean (N, M): point n within ``reach[m]`` of centre m (squared distances by one
    matrix product per chunk of centres)."""
    p2 = np.sum(points**2, axis=1)[:, None]
    out = np.empty((len(points), len(centres)), bool)
    for lo in range(0, len(centres), chunk):
        c = centres[lo:lo + chunk]
        d2 = p2 + np.sum(c**2, axis=1)[None] - 2.0 * points @ c.T
        out[:, lo:lo + chunk] = d2 <= reach[lo:lo + chunk][None] ** 2
    return out


def _greedy(points, cand_c, cand_r, fit_tol, chosen: list) -> list:
    """Greedy set cover of ``points`` by candidate spheres, extending ``chosen``
    (indices into the candidates): each pick covers the most uncovered points."""
    cov = _covers(points, cand_c, cand_r + fit_tol)                       # (N, M)
    unc = ~cov[:, chosen].any(1) if chosen else np.ones(len(points), bool)
    gain = cov[unc].sum(0).astype(np.int64)
    # among equal gains the smaller sphere
    tie = cand_r / (cand_r.max() + 1e-12) * 0.5
    while unc.any():
        j = int(np.argmax(gain - tie))
        if gain[j] <= 0:
            break
        new = cov[:, j] & unc
        gain -= cov[new].sum(0)
        unc &= ~new
        chosen.append(j)
    return chosen


def _shrink(points, centres, radii, fit_tol):
    """Each sphere shrunk to the points that only it covers (largest excess first);
    spheres covering nothing alone are dropped."""
    d = np.linalg.norm(points[:, None, :] - centres[None], axis=-1)
    cov = d <= radii[None] + fit_tol
    count = cov.sum(1)
    r = radii.copy()
    alive = np.ones(len(r), bool)
    for s in np.argsort(-radii):
        mine = cov[:, s] & (count == 1)
        if not mine.any():
            alive[s] = False
            count -= cov[:, s]
            cov[:, s] = False
            continue
        r[s] = max(d[mine, s].max() - fit_tol, 5e-4)
        now = d[:, s] <= r[s] + fit_tol
        count -= cov[:, s] & ~now
        cov[:, s] = now
    return centres[alive], r[alive]


def fit_solid(geoms: list, kind: str = "arm", params: SphereFitParams = SphereFitParams(),
              surface: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Spheres covering the surface of the union of ``geoms`` (see the module docstring).

    Args:
      geoms: the link's collision geometry (:class:`Geom`, link frame).
      kind: link class, selects the excess bound (:meth:`SphereFitParams.excess_for`).
      params: fitting settings.
      surface: indices of the geoms whose surface is to be covered (one body of a rigid
        group; default all); the spheres may reach into the other geoms at no excess.

    Returns:
      centres (S, 3) [m] in the link frame and radii (S,) [m].
    """
    if not geoms:
        return np.zeros((0, 3)), np.zeros(0)
    rng = np.random.default_rng(params.seed)
    area = solid_area([geoms[i] for i in (surface or range(len(geoms)))])
    n0 = int(np.clip(area / params.spacing**2, params.min_samples, params.max_samples))
    pts = sample_solid(geoms, n0, rng, surface=surface)
    if len(pts) == 0:                      # wholly inside the other geoms: nothing to cover
        return np.zeros((0, 3)), np.zeros(0)
    c0, rho0 = _candidates(geoms, pts, rng)
    e = params.excess_for(kind, float(rho0.max()))
    cand_c, cand_r = _with_radii(c0, rho0, e)
    chosen: list = []
    centres, radii = np.zeros((0, 3)), np.zeros(0)
    for rnd in range(params.rounds + 1):
        chosen = _greedy(pts, cand_c, cand_r, params.fit_tol, chosen)
        centres, radii = cand_c[chosen], cand_r[chosen]
        if rnd == params.rounds - 1:
            centres, radii = _shrink(pts, centres, radii, params.fit_tol)
            cand_c, cand_r = np.concatenate([centres, cand_c]), np.concatenate([radii, cand_r])
            chosen = list(range(len(radii)))
        check = sample_solid(geoms, 3 * n0, rng, surface=surface)
        bad = check[sphere_gaps(check, centres, radii) > params.fit_tol]
        if len(bad) == 0:
            break
        new_c, new_r = _with_radii(*_candidates(geoms, bad, rng, n_src=200, n_interior=0), e)
        cand_c, cand_r = np.concatenate([cand_c, new_c]), np.concatenate([cand_r, new_r])
        pts = np.concatenate([pts, bad])
    return centres, radii


# --------------------------------------------------------------------------------------
# Coverage report
# --------------------------------------------------------------------------------------
def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], -1)


def coverage_report(geoms: list, centres: np.ndarray, radii: np.ndarray, tol: float = 2e-3,
                    n: int = 8000, seed: int = 12345, surface: list | None = None,
                    own: np.ndarray | None = None) -> dict:
    """Coverage of a link's surface by its spheres, on ``n`` fresh surface samples.

    Returns a dict [m]: ``frac_out`` (fraction of the surface more than ``tol`` outside
    every sphere), ``max_gap`` (largest distance of a sample outside every sphere),
    ``excess`` (largest distance of a point of the spheres' union surface outside the
    solid), ``excess_p95`` (its 95th percentile), ``excess_volume`` (volume of the spheres
    outside the solid over the solid's volume, Monte Carlo), ``n_spheres``, ``area``.
    """
    rng = np.random.default_rng(seed)
    pts = sample_solid(geoms, n, rng, surface=surface)
    gap = sphere_gaps(pts, centres, radii) if len(pts) else np.zeros(1)
    mine = np.ones(len(radii), bool) if own is None else np.asarray(own, bool)
    surf = (centres[mine, None] + radii[mine, None, None] * _fibonacci(32)[None]).reshape(-1, 3)
    on_union = sphere_gaps(surf, centres, radii) >= -1e-9
    out = np.maximum(solid_sdf(geoms, surf[on_union]), 0.0) if on_union.any() else np.zeros(1)
    ext = np.concatenate([pts, centres - radii[:, None], centres + radii[:, None]])
    lo, hi = ext.min(0), ext.max(0)
    mc = lo + (hi - lo) * rng.random((8000, 3))
    in_solid = solid_sdf(geoms, mc, exact=False) <= 0
    in_sph = sphere_gaps(mc, centres[mine], radii[mine]) <= 0
    return {
        "frac_out": float(np.mean(gap > tol)),
        "max_gap": float(max(gap.max(), 0.0)),
        "excess": float(out.max()),
        "excess_p95": float(np.percentile(out, 95)),
        "excess_volume": float(np.sum(in_sph & ~in_solid) / max(np.sum(in_solid), 1)),
        "n_spheres": int(mine.sum()),
        "area": solid_area(geoms),
    }


# --------------------------------------------------------------------------------------
# A whole robot: fit per link, share between identical and mirror-image links, cache
# --------------------------------------------------------------------------------------
MIRRORS = (np.diag([1.0, -1.0, 1.0]), np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0]))


def links_key(geoms: list) -> tuple:
    """Hashable description of a link's geometry (order-free)."""
    return tuple(sorted(geom_key(g) for g in geoms))


def fit_links(links: dict, parts: dict, params: SphereFitParams = SphereFitParams(),
              cache_dir: str | None = None, content: str = "",
              store_dirs: tuple = (SHIPPED_STORE,)) -> dict:
    """Fit every link: name -> (centres (S, 3), radii (S,), reports, bodies (S,)).

    ``links``: name -> list of :class:`Geom` in the link's frame (a link may be a rigid
    group of bodies); ``parts``: name -> {body name: (geom indices, link class)}. Each
    body's surface is covered by its own spheres (:func:`fit_solid` with ``surface``);
    ``reports`` maps each body to :func:`coverage_report` of its surface by all the link's
    spheres, ``bodies`` names the body each sphere was fitted to.

    Bodies with identical geometry share one fit; one whose geometry is the mirror image
    of a fitted one (reflection in a coordinate plane of the link frame) gets the mirrored
    spheres. With ``cache_dir``, the result is stored in ``<cache_dir>/<hash>.npz`` keyed
    by ``content`` (e.g. the URDF text), ``parts`` and ``params``, and read back on the
    next call; ``store_dirs`` are read-only folders of such files, read after it (the
    fits shipped with the package).
    """
    path = None
    if cache_dir is not None:
        name = f"{fit_key(content, parts, params)}.npz"
        path = os.path.join(os.path.expanduser(cache_dir), name)
        for p in (path, *(os.path.join(d, name) for d in store_dirs)):
            got = _read_cache(p, links)
            if got is not None:
                return got
    done: dict = {}                       # geometry key -> (centres, radii)
    out = {}
    for name, geoms in links.items():
        cs, rs, bodies = [], [], []
        for body, (idx, kind) in parts[name].items():
            key = _part_key(geoms, idx, kind)
            if key not in done:
                for m in MIRRORS:
                    mk = _part_key([reflect_geom(g, m) for g in geoms], idx, kind)
                    if mk in done:
                        done[key] = (done[mk][0] @ m, done[mk][1])
                        break
                else:
                    done[key] = fit_solid(geoms, kind, params, surface=idx)
            cs.append(done[key][0])
            rs.append(done[key][1])
            bodies += [body] * len(done[key][1])
        c, r = np.concatenate(cs), np.concatenate(rs)
        reps = {b: coverage_report(geoms, c, r, params.tol, surface=idx,
                                   own=np.asarray(bodies) == b)
                for b, (idx, _) in parts[name].items()}
        out[name] = (c, r, reps, tuple(bodies))
    if path is not None:
        _write_cache(path, out)
    return out


def fit_key(content: str, parts: dict, params: SphereFitParams) -> str:
    """The cache file's name (24 hex digits) of a fit of ``content`` (the robot's text,
    path-free), ``parts`` and ``params``."""
    return hashlib.sha256(repr((CACHE_VERSION, content, sorted(
        (k, sorted(v.items())) for k, v in parts.items()), params)).encode()).hexdigest()[:24]


def _part_key(geoms: list, idx: list, kind: str) -> tuple:
    return (links_key(geoms), links_key([geoms[i] for i in idx]), kind)


def _write_cache(path: str, fits: dict) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    names = sorted(fits)
    arrays = {"names": np.array(names)}
    for i, n in enumerate(names):
        c, r, reps, bodies_s = fits[n]
        arrays[f"c{i}"], arrays[f"r{i}"], arrays[f"s{i}"] = c, r, np.array(bodies_s, dtype=str)
        bodies = sorted(reps)
        keys = sorted(reps[bodies[0]]) if bodies else []
        arrays[f"b{i}"], arrays[f"k{i}"] = np.array(bodies), np.array(keys)
        arrays[f"v{i}"] = np.array([[reps[b][k] for k in keys] for b in bodies], float)
    tmp = f"{path}.{os.getpid()}.tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _read_cache(path: str, links: dict):
    if not os.path.isfile(path):
        return None
    try:
        with np.load(path) as z:
            names = [str(n) for n in z["names"]]
            if sorted(names) != sorted(links):
                return None
            out = {}
            for i, n in enumerate(names):
                keys = [str(k) for k in z[f"k{i}"]]
                reps = {str(b): dict(zip(keys, row.tolist()))
                        for b, row in zip(z[f"b{i}"], z[f"v{i}"].reshape(len(z[f"b{i}"]), -1))}
                out[n] = (z[f"c{i}"], z[f"r{i}"], reps, tuple(str(b) for b in z[f"s{i}"]))
            return out
    except (OSError, ValueError, KeyError):
        return None


# --------------------------------------------------------------------------------------
# From a compiled MuJoCo model
# --------------------------------------------------------------------------------------
def _quat_mat(quat) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, dtype=np.float64))
    return m.reshape(3, 3)


def model_geom(model: mujoco.MjModel, g: int) -> Geom | None:
    """Geom ``g`` of a compiled model as a :class:`Geom` in its body's frame (None for
    markers: non-mesh geoms under 3 mm, and for planes and height fields)."""
    gt = int(model.geom_type[g])
    rot, pos, size = _quat_mat(model.geom_quat[g]), model.geom_pos[g].copy(), model.geom_size[g]
    if gt == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        a, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
        v = model.mesh_vert[a:a + n].astype(np.float64) @ rot.T + pos
        return convex_geom(v, model.mesh_face[fa:fa + fn])
    if model.geom_rbound[g] < 3e-3:
        return None
    kinds = {mujoco.mjtGeom.mjGEOM_SPHERE: SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE: CAPSULE,
             mujoco.mjtGeom.mjGEOM_CYLINDER: CYLINDER, mujoco.mjtGeom.mjGEOM_BOX: BOX}
    if gt in kinds:
        return Geom(kinds[gt], rot, pos, np.asarray(size, np.float64).copy())
    if gt == mujoco.mjtGeom.mjGEOM_ELLIPSOID:     # its hull from 256 surface points
        return convex_geom(size * _fibonacci(256) @ rot.T + pos)
    return None


def model_body_geoms(model: mujoco.MjModel) -> dict:
    """body id -> list of :class:`Geom` (body frame) of a compiled model."""
    out: dict = {}
    for g in range(model.ngeom):
        geom = model_geom(model, g)
        if geom is not None:
            out.setdefault(int(model.geom_bodyid[g]), []).append(geom)
    return out
