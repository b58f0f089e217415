"""Self-collision sphere pairs as dense blocks of contiguous spheres.

An arm's spheres are stored link by link, so its self-collision pairs (P, 2) fall into a
few link-pair blocks. :func:`pair_blocks` groups them: each block is the full distance
matrix between two runs of spheres, masked to the pairs that count. Its clearances
(:func:`block_clearance`) are static slices, broadcasts and reductions: no gather or
scatter, whose gradients XLA runs element by element on a CPU (MotionBenchMaker's Panda,
142 spheres: its 2714 pairs are 6 blocks; ``benchmarks/bench_functional.py --pairs``
times both forms).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from chompjax import collision_sdf as sdf

__all__ = ["PairBlocks", "block_clearance", "pair_blocks"]


@functools.partial(jax.tree_util.register_dataclass, data_fields=["masks"],
                   meta_fields=["groups", "blocks"])
@dataclasses.dataclass(frozen=True)
class PairBlocks:
    """Sphere pairs (i, j) as blocks.

    Attributes:
      groups: ((start, stop), ...) the runs of consecutive spheres on one link, covering
        every sphere in order.
      blocks: ((a, b), ...) group index pairs with a <= b that hold pairs.
      masks: one (stop_a - start_a, stop_b - start_b) bool array per block: True where
        the pair counts (a == b: the upper triangle at most).
    """

    groups: tuple
    blocks: tuple
    masks: tuple

    @property
    def n_pairs(self) -> int:
        """Number of pairs the masks hold."""
        return int(sum(np.asarray(m).sum() for m in self.masks))


def _runs(sphere_link) -> tuple:
    link = np.asarray(sphere_link)
    cut = [0] + [k for k in range(1, len(link)) if link[k] != link[k - 1]] + [len(link)]
    return tuple((int(a), int(b)) for a, b in zip(cut[:-1], cut[1:]) if b > a)


def _cells(pairs, group_of) -> dict:
    """{(group a, group b): (i (k,), j (k,))} with a <= b (i in a, j in b)."""
    i, j = pairs[:, 0], pairs[:, 1]
    keep = i != j
    i, j = i[keep], j[keep]
    swap = (group_of[i] > group_of[j]) | ((group_of[i] == group_of[j]) & (i > j))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    ga, gb = group_of[i], group_of[j]
    cells = {}
    for a, b in set(zip(ga.tolist(), gb.tolist())):
        sel = (ga == a) & (gb == b)
        cells[(a, b)] = (i[sel], j[sel])
    return cells


def _index_pairs(pairs, n: int, name: str) -> np.ndarray:
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise ValueError(f"{name} indices must lie in [0, {n}), got "
                         f"{pairs.min()}..{pairs.max()}")
    return pairs


def pair_blocks(pairs, sphere_link, layout=None) -> PairBlocks:
    """The :class:`PairBlocks` of sphere index ``pairs`` (P, 2) of spheres whose links are
    ``sphere_link`` (S,) (a pair given twice, or as (j, i), counts once). ``layout``
    (P', 2), a superset of ``pairs``, fixes which blocks there are (default ``pairs``):
    problems whose pairs differ only by a few dropped ones then share one layout, and one
    compiled program."""
    n = len(np.asarray(sphere_link))
    pairs = _index_pairs(pairs, n, "pair")
    layout = pairs if layout is None else _index_pairs(layout, n, "layout")
    groups = _runs(sphere_link)
    group_of = np.zeros(n, dtype=np.int64)
    for g, (a, b) in enumerate(groups):
        group_of[a:b] = g
    cells = _cells(pairs, group_of)
    blocks, masks = [], []
    for ga, gb in sorted(set(_cells(layout, group_of)) | set(cells)):
        (a0, a1), (b0, b1) = groups[ga], groups[gb]
        m = np.zeros((a1 - a0, b1 - b0), dtype=bool)
        if (ga, gb) in cells:
            i, j = cells[(ga, gb)]
            m[i - a0, j - b0] = True
        blocks.append((ga, gb))
        masks.append(jnp.asarray(m))
    return PairBlocks(groups, tuple(blocks), tuple(masks))


def block_clearance(blocks: PairBlocks, x: tuple, radii) -> jax.Array:
    """Smallest signed distance (..., S) [m] of each sphere (centres ``x = (x, y, z)``,
    each (..., S); ``radii`` (S,)) to the spheres it is paired with in ``blocks``
    (``||c_i - c_j|| - r_i - r_j``), +inf for a sphere in no pair."""
    lead = x[0].shape[:-1]
    parts: list = [[] for _ in blocks.groups]
    for (ga, gb), mask in zip(blocks.blocks, blocks.masks):
        (a0, a1), (b0, b1) = blocks.groups[ga], blocks.groups[gb]
        dx = [c[..., a0:a1, None] - c[..., None, b0:b1] for c in x]
        gap = (sdf.safe_sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2])
               - radii[a0:a1, None] - radii[None, b0:b1])
        gap = jnp.where(mask, gap, jnp.inf)
        parts[ga].append(jnp.min(gap, axis=-1))
        parts[gb].append(jnp.min(gap, axis=-2))
    out = []
    for (a, b), ps in zip(blocks.groups, parts):
        if not ps:
            out.append(jnp.full(lead + (b - a,), jnp.inf, x[0].dtype))
        else:
            out.append(functools.reduce(jnp.minimum, ps))
    return jnp.concatenate(out, axis=-1)
