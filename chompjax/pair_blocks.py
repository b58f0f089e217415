"""Self-collision sphere pairs as dense blocks of contiguous spheres.

An arm's spheres are stored link by link, so its self-collision pairs (P, 2) fall into a
few link-pair blocks. :func:`pair_blocks` groups them: each block is the full distance
matrix between two runs of spheres, masked to the pairs that count. Its clearances
(:func:`block_clearance`) are static slices, broadcasts and reductions: no gather or
scatter, whose gradients XLA runs element by element on a CPU. ``python
benchmarks/bench_pairs.py`` times both forms: a Panda's 3800 pairs in 15 blocks, U and
its gradient 4.96x faster than with the index list (benchmarks/RESULTS.md). With
``coarse`` labels (the arm of each sphere) the pairs between two arms are one block.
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
      blocks: (((a0, a1), (b0, b1)), ...) the sphere ranges of each block (a0 <= b0;
        each range is one group, or several consecutive ones: a block between two arms).
      masks: one (a1 - a0, b1 - b0) bool array per block: True where the pair counts
        (one range twice: the upper triangle at most).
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


def _cells(pairs, ki, kj) -> dict:
    """{(key a, key b): (i (k,), j (k,))} of the pairs (P, 2) whose spheres have the block
    keys ``ki``, ``kj`` (P,), with key a <= key b (i under a, j under b)."""
    i, j = pairs[:, 0], pairs[:, 1]
    keep = i != j
    i, j, ki, kj = i[keep], j[keep], ki[keep], kj[keep]
    swap = (ki > kj) | ((ki == kj) & (i > j))
    i, j = np.where(swap, j, i), np.where(swap, i, j)
    ka, kb = np.where(swap, kj, ki), np.where(swap, ki, kj)
    cells = {}
    for a, b in set(zip(ka.tolist(), kb.tolist())):
        sel = (ka == a) & (kb == b)
        cells[(a, b)] = (i[sel], j[sel])
    return cells


def _index_pairs(pairs, n: int, name: str) -> np.ndarray:
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise ValueError(f"{name} indices must lie in [0, {n}), got "
                         f"{pairs.min()}..{pairs.max()}")
    return pairs


def _block_keys(groups, group_of, coarse) -> tuple:
    """Each block key's sphere range (link groups 0..G-1, then one key per coarse label)
    and a function of a pair list giving its two spheres' keys."""
    span = list(groups)
    if coarse is None:
        return span, lambda ps: (group_of[ps[:, 0]], group_of[ps[:, 1]])
    lab = np.asarray(coarse)
    for a, b in groups:
        if np.any(lab[a:b] != lab[a]):
            raise ValueError(f"coarse labels must be constant on each link's spheres, not on "
                             f"spheres {a}..{b - 1}")
    labels = np.unique(lab)
    for c in labels:
        idx = np.flatnonzero(lab == c)
        span.append((int(idx[0]), int(idx[-1]) + 1))
    wide = len(groups) + np.searchsorted(labels, lab)

    def keys(ps):
        i, j = ps[:, 0], ps[:, 1]
        cross = lab[i] != lab[j]
        return (np.where(cross, wide[i], group_of[i]), np.where(cross, wide[j], group_of[j]))

    return span, keys


def pair_blocks(pairs, sphere_link, layout=None, coarse=None) -> PairBlocks:
    """The :class:`PairBlocks` of sphere index ``pairs`` (P, 2) of spheres whose links are
    ``sphere_link`` (S,) (a pair given twice, or as (j, i), counts once). ``layout``
    (P', 2), a superset of ``pairs``, fixes which blocks there are (default ``pairs``):
    problems whose pairs differ only by a few dropped ones then share one layout, and one
    compiled program. ``coarse`` (S,): labels constant on each link's spheres, each label's
    spheres consecutive (e.g. the arm of each sphere); pairs of two labels form one block
    per label pair (two arms: one block, not one per link pair, a smaller program), pairs
    within a label one block per link pair."""
    n = len(np.asarray(sphere_link))
    pairs = _index_pairs(pairs, n, "pair")
    layout = pairs if layout is None else _index_pairs(layout, n, "layout")
    groups = _runs(sphere_link)
    group_of = np.zeros(n, dtype=np.int64)
    for g, (a, b) in enumerate(groups):
        group_of[a:b] = g
    span, keys = _block_keys(groups, group_of, coarse)
    cells = _cells(pairs, *keys(pairs))
    blocks, masks = [], []
    for ka, kb in sorted(set(_cells(layout, *keys(layout))) | set(cells)):
        (a0, a1), (b0, b1) = span[ka], span[kb]
        m = np.zeros((a1 - a0, b1 - b0), dtype=bool)
        if (ka, kb) in cells:
            i, j = cells[(ka, kb)]
            m[i - a0, j - b0] = True
        blocks.append(((a0, a1), (b0, b1)))
        masks.append(jnp.asarray(m))
    return PairBlocks(groups, tuple(blocks), tuple(masks))


def block_clearance(blocks: PairBlocks, x: tuple, radii) -> jax.Array:
    """Smallest signed distance (..., S) [m] of each sphere (centres ``x = (x, y, z)``,
    each (..., S); ``radii`` (S,)) to the spheres it is paired with in ``blocks``
    (``||c_i - c_j|| - r_i - r_j``), +inf for a sphere in no pair."""
    lead = x[0].shape[:-1]
    parts: list = [[] for _ in blocks.groups]

    def add(lo: int, v):
        """Split a block's row or column minima over the groups its range covers."""
        for g, (a, b) in enumerate(blocks.groups):
            if a >= lo and b <= lo + v.shape[-1]:
                parts[g].append(v[..., a - lo : b - lo])

    for ((a0, a1), (b0, b1)), mask in zip(blocks.blocks, blocks.masks):
        dx = [c[..., a0:a1, None] - c[..., None, b0:b1] for c in x]
        gap = (sdf.safe_sqrt(dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2])
               - radii[a0:a1, None] - radii[None, b0:b1])
        gap = jnp.where(mask, gap, jnp.inf)
        add(a0, jnp.min(gap, axis=-1))
        add(b0, jnp.min(gap, axis=-2))
    out = []
    for (a, b), ps in zip(blocks.groups, parts):
        if not ps:
            out.append(jnp.full(lead + (b - a,), jnp.inf, x[0].dtype))
        else:
            out.append(functools.reduce(jnp.minimum, ps))
    return jnp.concatenate(out, axis=-1)
