"""A bounding volume hierarchy over the scene's triangles: built once on the host, traversed in JAX.

**Build** (:func:`build`, NumPy, no Python loop per node): the triangles
sorted by the Morton codes of their box centres and cut at the codes' bits
into clusters of at most :data:`CLUSTER` triangles (subtrees of a linear BVH,
Karras 2012); a binary tree over the clusters with binned surface-area-heuristic
splits (Wald 2007), built top-down one *level* at a time (all of a level's
ranges together: centroid bounds are ``reduceat``s, the bins of every range are
filled by one ``ufunc.at`` per coordinate, the partition is a stable,
cumsum-ranked scatter); below each cluster, splits at its Morton bits down to
leaves of at most :data:`LEAF` triangles. Boxes are computed bottom up. At 1e6
triangles this takes about a second where SAH over every triangle took about
ten, for a tree whose SAH cost is a few per cent higher (``docs/performance.md``).

**Layout** (:class:`BVH`, flat arrays in the scene pytree): node ``i`` stores
the boxes of its *two children* (``box (Nn, 12)``: lo and hi of child 0, then
of child 1) and their references (``child (Nn, 2)``): ``>= 0`` an inner node,
``< 0`` a leaf ``~(first << 3 | count)`` of ``count`` triangles starting at
``first`` in BVH order. ``order (T,)`` maps BVH order to the scene's triangle
ids and ``tri (T, 9)`` holds the corners in BVH order. Children's boxes in the
parent mean one gather per visited node tests both children.

**Traversal** (:func:`traverse`, :class:`BVHIntersector`): XLA:CPU has no
per-lane control flow, so rays walk the tree in lanes, one step per trip of a
``while_loop``, each trip a few gathers and elementwise passes over the lanes.
A lane at an inner node tests both child boxes, goes to the nearer one it hits
and pushes the other on its own stack (``(lanes, depth)``, depth static); at a
leaf it tests one triangle a trip, then pops. Closest-hit queries clip boxes by
the best ``t`` so far; shadow queries stop at their first hit before ``t_max``.
:func:`traverse_pool` (what :func:`traverse` runs) keeps :data:`LANES` lanes
busy from a queue of all the call's rays: a lane whose ray is done writes its
answer and takes the next ray, so a trip is not paid for finished rays.
:func:`traverse_batches`, the simpler walk beside it, runs fixed batches of
:data:`BATCH` rays in lock step, each until its slowest ray is done (3-4 times
slower at 1e6 triangles: most lanes idle). Spheres (few, in every scene jaxrt
draws) are left to the brute-force loop and merged.

The BVH is a function of the vertices it was built from. Moving vertices
(gradients, :func:`jaxrt.lights.move_area_light`) without rebuilding would
leave boxes that no longer bound them: :func:`refit` recomputes the boxes,
in JAX, for the same tree.
"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp

from .. import geometry
from .._types import Array
from ..scene import SceneError, pytree_dataclass
from ..shapes import Rays
from ..shapes.triangle import TABLES, TESTS
from ..vec import V3, as_v3

#: Most triangles in a leaf (a leaf reference packs its count in 3 bits).
LEAF = 4
#: Largest group of Morton-consecutive triangles the SAH top treats as one item (see :func:`build`).
CLUSTER = 32
#: SAH bins per split.
BINS = 12
#: Levels past which splits are medians (bounds the tree's depth, hence the stack).
MAX_SAH_DEPTH = 40


@pytree_dataclass(static=("depth", "levels"))
class BVH:
    """A built hierarchy (see the module docstring for the layout).

    Attributes:
      box: ``(Nn, 12)`` float32 child boxes per node.
      child: ``(Nn, 2)`` int32 child references per node.
      order: ``(T,)`` int32 scene triangle id of each BVH slot.
      root: ``()`` int32 reference of the root (a leaf reference for tiny scenes).
      tri: ``(T, 9)`` float32 corners of each BVH slot's triangle (``vertices[order]``, kept so
        that a query gathers the corners its lanes test instead of remaking a table of every
        triangle: at 1.3e6 triangles that table took longer than the walk).
      depth: static, the height bound of the tree (the traversal stack's size).
      levels: static, ``(first node, end)`` per build pass, parents' before their children's
        (the SAH top's levels, then the bottoms' levels counted from each cluster's root; for
        :func:`refit`).
    """

    box: Array
    child: Array
    order: Array
    root: Array
    tri: Array
    depth: int = 1
    levels: tuple = ()

    @property
    def nodes(self) -> int:
        """Number of inner nodes (static)."""
        return self.box.shape[0]


def _leaf_ref(first, count):
    return ~((first << 3) | count)


def _area(lo, hi):
    d = np.maximum(hi - lo, 0)
    return d[..., 0] * d[..., 1] + d[..., 1] * d[..., 2] + d[..., 2] * d[..., 0]


def _spread(bits):
    """Table of ``bits``-bit integers with bit ``b`` moved to bit ``3 b`` (Morton interleaving)."""
    x = np.arange(2**bits, dtype=np.uint64)
    out = np.zeros_like(x)
    for b in range(bits):
        out |= ((x >> np.uint64(b)) & np.uint64(1)) << np.uint64(3 * b)
    return out


_SPREAD = _spread(11)


def _morton(cen):
    """63-bit Morton codes of points ``cen (3, n)`` float32, 21 bits per axis over the cube
    around them (one scale for all axes: cells of a thin scene's box stay cubes, not slabs)."""
    lo = cen.min(axis=1, keepdims=True)
    ext = float((cen.max(axis=1, keepdims=True) - lo).max())
    scale = np.float32((2**21 - 1) / ext if ext > 0 else 0.0)
    q = np.clip((cen - lo) * scale, 0, 2**21 - 1).astype(np.int32)  # float32 holds 21-bit integers exactly
    code = np.zeros(cen.shape[1], np.uint64)
    for axis in range(3):  # x in the highest of each three bits
        code |= (_SPREAD[q[axis] & 2047] | (_SPREAD[q[axis] >> 11] << np.uint64(33))) << np.uint64(2 - axis)
    return code


def _morton_split(codes, start, count):
    """Left sizes of ranges ``[start, start + count)`` (``count >= 2``) of sorted ``codes`` split
    at their highest differing bit (Karras 2012); a range of equal codes splits at its middle."""
    a = codes[start]
    x = a ^ codes[start + count - 1]
    h = np.maximum(np.frexp(x.astype(np.float64))[1] - 1, 0).astype(np.uint64)
    h = np.where((x >> h) == 0, np.maximum(h, np.uint64(1)) - np.uint64(1), h)  # x rounded up to 2**(h+1)
    n_left = np.searchsorted(codes, ((a >> h) | np.uint64(1)) << h) - start
    return np.where(x == 0, count // 2, n_left)


def _halves(first, left, size):
    """Two children per range, left then right: firsts and sizes, interleaved."""
    return np.stack([first, first + left], 1).reshape(-1), np.stack([left, size - left], 1).reshape(-1)


def _sah_split(lo, hi, cen, w, seg, rank, ni, nt, deep):
    """Binned SAH (Wald 2007) for every range of a level at once: which items go left.

    Items (``lo``, ``hi``, centroid ``cen``, ``w`` triangles) are listed range by range
    (``seg`` the range, ``rank`` the place in it); ``ni``/``nt`` items/triangles per range.
    Ranges whose centroids share one bin, or ``deep`` ones, split at their middle item.
    """
    k = len(ni)
    offs = np.cumsum(ni) - ni
    cmin = np.minimum.reduceat(cen, offs, axis=0)
    ext = np.maximum.reduceat(cen, offs, axis=0) - cmin
    axis = np.argmax(ext, axis=1)
    rows = np.arange(k)
    lo_a, ext_a = cmin[rows, axis], ext[rows, axis]
    scale = np.where(ext_a > 0, BINS / np.where(ext_a > 0, ext_a, 1), 0.0).astype(np.float32)
    ca = cen[np.arange(len(seg)), axis[seg]]
    b = np.clip(((ca - lo_a[seg]) * scale[seg]).astype(np.int64), 0, BINS - 1)
    key = seg * BINS + b
    bin_n = np.bincount(key, weights=w, minlength=k * BINS).reshape(k, BINS)
    bin_lo = np.full((3, k * BINS), np.inf, np.float32)
    bin_hi = np.full((3, k * BINS), -np.inf, np.float32)
    for d in range(3):
        np.minimum.at(bin_lo[d], key, lo[:, d])
        np.maximum.at(bin_hi[d], key, hi[:, d])
    bin_lo = bin_lo.reshape(3, k, BINS).transpose(1, 2, 0)
    bin_hi = bin_hi.reshape(3, k, BINS).transpose(1, 2, 0)
    # Sweep: split i (1 .. BINS-1) puts bins < i on the left.
    l_lo = np.minimum.accumulate(bin_lo, axis=1)[:, :-1]
    l_hi = np.maximum.accumulate(bin_hi, axis=1)[:, :-1]
    r_lo = np.minimum.accumulate(bin_lo[:, ::-1], axis=1)[:, ::-1][:, 1:]
    r_hi = np.maximum.accumulate(bin_hi[:, ::-1], axis=1)[:, ::-1][:, 1:]
    l_n = np.cumsum(bin_n, axis=1)[:, :-1]
    cost = _area(l_lo, l_hi) * l_n + _area(r_lo, r_hi) * (nt[:, None] - l_n)
    cost = np.where((l_n > 0) & (l_n < nt[:, None]), cost, np.inf)
    split = np.argmin(cost, axis=1) + 1
    median = ~np.isfinite(cost[rows, split - 1]) | deep
    return np.where(median[seg], rank < (ni // 2)[seg], b < split[seg])


def build(vertices: np.ndarray, cluster: int = CLUSTER) -> BVH:
    """Build the hierarchy for ``(T, 3, 3)`` triangle corners (NumPy, on the host).

    Three steps, each a few passes per level over all of the level's ranges at once:
    the triangles sorted by the Morton code of their box centres and cut at the
    codes' bits into *clusters* of at most ``cluster`` triangles (the subtrees of a
    linear BVH, Karras 2012); a binned-SAH tree over the clusters (their boxes as
    items, weighted by their triangles); below each cluster, splits at its Morton
    bits down to leaves of at most :data:`LEAF`. Boxes are then computed bottom up.
    ``cluster=1`` makes the SAH tree reach single triangles (a full binned-SAH build,
    about ten times slower at a million triangles).
    """
    tris = np.asarray(vertices, np.float32)
    n = len(tris)
    if n == 0:
        raise SceneError("bvh: the scene has no triangles to build a hierarchy over")
    if n >= 2**28:
        raise SceneError(f"bvh: {n} triangles are more than a leaf reference can address (2**28)")
    t_lo = np.minimum(np.minimum(tris[:, 0], tris[:, 1]), tris[:, 2])
    t_hi = np.maximum(np.maximum(tris[:, 0], tris[:, 1]), tris[:, 2])
    codes = _morton(np.ascontiguousarray((0.5 * (t_lo + t_hi)).T))
    perm = np.argsort(codes, kind="stable")
    codes = codes[perm]

    # 1. Clusters: ranges of the Morton order split at their codes' bits until small.
    found = []
    first, size = np.array([0], np.int64), np.array([n], np.int64)
    while len(first):
        small = size <= cluster
        found.append(first[small])
        first, size = _halves(first[~small], _morton_split(codes, first[~small], size[~small]), size[~small])
    c_first = np.sort(np.concatenate(found))
    c_size = np.diff(np.append(c_first, n))
    c_lo = np.minimum.reduceat(t_lo[perm], c_first, axis=0)
    c_hi = np.maximum.reduceat(t_hi[perm], c_first, axis=0)
    items = np.arange(len(c_first))  # cluster ids, permuted by the SAH's partitions

    child = np.zeros((max(n - 1, 1), 2), np.int64)  # a binary tree over n >= 1 triangles has < n inner nodes
    levels, leaves = [], []
    n_nodes, depth, root = 0, 0, None

    def level(parent, slot, is_leaf, leaf_first, leaf_size):
        """References of one level's ranges (leaves, or new inner nodes), handed to their parents."""
        nonlocal n_nodes, root
        refs = np.empty(len(is_leaf), np.int64)
        refs[is_leaf] = _leaf_ref(leaf_first, leaf_size)
        leaves.append((leaf_first, leaf_size))
        k = int((~is_leaf).sum())
        refs[~is_leaf] = n_nodes + np.arange(k)
        if k:
            levels.append((n_nodes, n_nodes + k))
        n_nodes += k
        top = parent < 0
        if top.any():
            root = int(refs[top][0])
        child[parent[~top], slot[~top]] = refs[~top]
        return refs[~is_leaf]

    # 2. The top: binned SAH over clusters. A range is ``ni`` items from ``i0`` in ``items``
    # and ``nt`` triangles from BVH slot ``t0``.
    i0, ni = np.array([0], np.int64), np.array([len(items)], np.int64)
    t0, nt = np.array([0], np.int64), np.array([n], np.int64)
    parent, slot = np.array([-1]), np.array([0])
    bottom = []  # single clusters left to step 3: (parent, slot, cluster, first BVH slot)
    while len(i0):
        depth += 1
        single = (ni == 1) & (nt > LEAF)
        bottom.append((parent[single], slot[single], items[i0[single]], t0[single]))
        keep = ~single
        parent, slot, i0, ni, t0, nt = parent[keep], slot[keep], i0[keep], ni[keep], t0[keep], nt[keep]
        is_leaf = nt <= LEAF
        ids = level(parent, slot, is_leaf, t0[is_leaf], nt[is_leaf])
        i0, ni, t0, nt = i0[~is_leaf], ni[~is_leaf], t0[~is_leaf], nt[~is_leaf]
        if not len(ids):
            break
        seg = np.repeat(np.arange(len(ids)), ni)
        rank = np.arange(len(seg)) - (np.cumsum(ni) - ni)[seg]
        it = items[i0[seg] + rank]
        lo, hi, w = c_lo[it], c_hi[it], c_size[it]
        left = _sah_split(lo, hi, 0.5 * (lo + hi), w, seg, rank, ni, nt, depth > MAX_SAH_DEPTH)
        n_left = np.bincount(seg, weights=left, minlength=len(ids)).astype(np.int64)
        t_left = np.bincount(seg, weights=w * left, minlength=len(ids)).astype(np.int64)
        # Stable partition inside each range: its left items first, in their order.
        lrank = np.cumsum(left) - 1 - (np.cumsum(n_left) - n_left)[seg]
        items[i0[seg] + np.where(left, lrank, n_left[seg] + rank - lrank - 1)] = it
        (i0, ni), (t0, nt) = _halves(i0, n_left, ni), _halves(t0, t_left, nt)
        parent, slot = np.repeat(ids, 2), np.tile([0, 1], len(ids))

    # 3. The bottom: each cluster split at its Morton bits (a range of the Morton order
    # from m0, BVH slot = Morton place + shift).
    parent, slot, cl, t0 = (np.concatenate(x) for x in zip(*bottom))
    m0, nm = c_first[cl], c_size[cl]
    shift = t0 - m0
    while len(m0):
        depth += 1
        is_leaf = nm <= LEAF
        ids = level(parent, slot, is_leaf, m0[is_leaf] + shift[is_leaf], nm[is_leaf])
        m0, nm, shift = m0[~is_leaf], nm[~is_leaf], np.repeat(shift[~is_leaf], 2)
        m0, nm = _halves(m0, _morton_split(codes, m0, nm), nm)
        parent, slot = np.repeat(ids, 2), np.tile([0, 1], len(ids))

    # BVH slots: the clusters in the top's order, each in Morton order.
    sizes = c_size[items]
    order = perm[np.repeat(c_first[items] - (np.cumsum(sizes) - sizes), sizes) + np.arange(n)]
    box = _boxes(child[:max(n_nodes, 1)], levels, leaves, t_lo[order], t_hi[order])
    if n_nodes == 0:  # the whole scene is one leaf
        child = np.full((1, 2), root, np.int64)
    return BVH(
        box=jnp.asarray(box), child=jnp.asarray(child[:max(n_nodes, 1)].astype(np.int32)),
        order=jnp.asarray(order.astype(np.int32)), root=jnp.asarray(np.int32(root)),
        tri=jnp.asarray(tris[order].reshape(n, 9)), depth=int(depth), levels=tuple(levels),
    )


def _boxes(child, levels, leaves, lo, hi):
    """``(Nn, 12)`` child boxes, bottom up, from triangle boxes ``lo``/``hi`` in BVH order."""
    first = np.sort(np.concatenate([f for f, _ in leaves]))  # leaves tile the BVH slots
    box = np.zeros((child.size, 6), np.float32)
    leaf = (child < 0).reshape(-1)
    at = np.searchsorted(first, (~child.reshape(-1)[leaf]) >> 3)
    box[leaf, :3] = np.minimum.reduceat(lo, first, axis=0)[at]
    box[leaf, 3:] = np.maximum.reduceat(hi, first, axis=0)[at]
    box = box.reshape(-1, 2, 6)
    for a, b in reversed(levels):  # deepest level first: children are final before parents
        inner = child[a:b] >= 0
        node = box[child[a:b][inner]]  # (m, 2, 6): each inner child's own two children
        box[a:b][inner] = np.concatenate([np.minimum(node[:, 0, :3], node[:, 1, :3]),
                                          np.maximum(node[:, 0, 3:], node[:, 1, 3:])], axis=1)
    return box.reshape(-1, 12)


def sah_cost(bvh: BVH, traversal: float = 1.0, intersection: float = 1.0) -> float:
    """The tree's surface-area cost relative to its root box (host side, for benchmarks):
    ``sum_inner traversal * A(node) + sum_leaves intersection * A(leaf) * count``, over ``A(root)``."""
    box = np.asarray(bvh.box, np.float64)
    child = np.asarray(bvh.child)
    lo = np.minimum(box[:, 0:3], box[:, 6:9])
    hi = np.maximum(box[:, 3:6], box[:, 9:12])
    cost = traversal * _area(lo, hi).sum()
    for j in range(2):
        ref = child[:, j]
        leaf = ref < 0
        cost += intersection * (_area(box[leaf, 6 * j:6 * j + 3], box[leaf, 6 * j + 3:6 * j + 6]) * ((~ref[leaf]) & 7)).sum()
    root = int(bvh.root)
    return float(cost / _area(lo[root], hi[root])) if root >= 0 else float(intersection * (~root & 7))


# --------------------------------------------------------------------------
# Refit (JAX): new boxes for moved vertices, same tree
# --------------------------------------------------------------------------


@jax.jit
def refit(bvh: BVH, vertices: Array) -> BVH:
    """The same tree with boxes recomputed from ``(T, 3, 3)`` vertices (jittable, differentiable
    nowhere that matters: boxes only decide which triangles are tested)."""
    tri = jnp.asarray(vertices)[bvh.order]
    lo_t, hi_t = tri.min(axis=1), tri.max(axis=1)  # (T, 3) in BVH order
    slots = jnp.arange(LEAF)
    box = bvh.box

    def ref_box(ref, box):
        enc = ~ref
        first, count = enc >> 3, enc & 7
        idx = jnp.clip(first[..., None] + slots, 0, tri.shape[0] - 1)
        valid = slots < count[..., None]
        llo = jnp.min(jnp.where(valid[..., None], lo_t[idx], jnp.inf), axis=-2)
        lhi = jnp.max(jnp.where(valid[..., None], hi_t[idx], -jnp.inf), axis=-2)
        node = jnp.maximum(ref, 0)
        nb = box[node]  # (..., 12): the node's children's boxes
        nlo = jnp.minimum(nb[..., 0:3], nb[..., 6:9])
        nhi = jnp.maximum(nb[..., 3:6], nb[..., 9:12])
        leaf = (ref < 0)[..., None]
        return jnp.where(leaf, llo, nlo), jnp.where(leaf, lhi, nhi)

    for first, end in reversed(bvh.levels):  # deepest level first: children are final before parents
        refs = bvh.child[first:end]  # (k, 2)
        lo, hi = ref_box(refs, box)  # (k, 2, 3)
        level = jnp.concatenate([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]], axis=-1)
        box = box.at[first:end].set(level)
    return BVH(box, bvh.child, bvh.order, bvh.root, tri.reshape(-1, 9), bvh.depth, bvh.levels)


# --------------------------------------------------------------------------
# Traversal
# --------------------------------------------------------------------------


def _slab(box, k: int, o: V3, inv: V3, t_max):
    """Entry distance of rays into child ``k``'s box, ``inf`` where they miss it before ``t_max``."""
    base = 6 * k
    tx0 = (box[:, base + 0] - o.x) * inv.x
    tx1 = (box[:, base + 3] - o.x) * inv.x
    ty0 = (box[:, base + 1] - o.y) * inv.y
    ty1 = (box[:, base + 4] - o.y) * inv.y
    tz0 = (box[:, base + 2] - o.z) * inv.z
    tz1 = (box[:, base + 5] - o.z) * inv.z
    near = jnp.maximum(jnp.maximum(jnp.minimum(tx0, tx1), jnp.minimum(ty0, ty1)), jnp.maximum(jnp.minimum(tz0, tz1), 0.0))
    far = jnp.minimum(jnp.minimum(jnp.maximum(tx0, tx1), jnp.maximum(ty0, ty1)), jnp.minimum(jnp.maximum(tz0, tz1), t_max))
    # Robust slab test (Ize 2013): widen far by 2 ulp-ish so rays through a box's face or edge are kept.
    return jnp.where(near <= far * (1 + 2**-20), near, jnp.inf)


#: Low bits of ``t`` ignored when two hits are compared: hits closer than
#: ``2**-19`` relative are a tie, won by the lower primitive id, as in the
#: brute-force loop (whose packed keys drop low bits the same way). Rays
#: along a shared edge (the box's corners, exactly on an image diagonal) then
#: see the same surface whichever intersector traces them.
TIE_BITS = 0xF


#: Rays that walk the tree together. A lock-step walk lasts as long as its
#: slowest ray, and its per-ray state should stay in cache: measured in one
#: run on the 1 310-triangle box at 256 x 256 (benchmarks/bvh.py's scene,
#: machine loaded, two rounds), batches of 512 took 1.5-2.8 s a frame, 1 024
#: 1.1-1.4 s, 2 048 1.2-1.5 s, 4 096 1.8-3.3 s; one batch of 65 536 9.7 s and
#: brute force 2.3-2.6 s.
BATCH = 1024


def corner_test(method: str):
    """``TESTS[method]`` on rows of corners (``BVH.tri``): each lane's table row made from the
    corners it gathered (Möller-Trumbore's edges are two subtractions; watertight reads corners)."""
    make, test = TABLES[method], TESTS[method]

    def run(cols, r, shared):
        rows = make(jnp.stack(cols, axis=-1).reshape(-1, 3, 3), None)
        return test([rows[:, c] for c in range(rows.shape[1])], r, shared)

    return run


def traverse(bvh: BVH, table: Array, test, o: V3, d: V3, t_max: Array, any_hit: bool):
    """The intersector's walk: :func:`traverse_pool` with :data:`LANES` lanes, one triangle a trip.

    Arguments and answers as :func:`traverse_batch`.
    """
    return traverse_pool(bvh, table, test, o, d, t_max, any_hit, lanes=LANES, per_trip=1)


def traverse_batches(bvh: BVH, table: Array, test, o: V3, d: V3, t_max: Array, any_hit: bool, stats: bool = False):
    """:func:`traverse_batch` over batches of :data:`BATCH` rays, one after another (the simple
    lock-step walk, kept beside :func:`traverse_pool` for comparison: 3-4 times slower at 1e6
    triangles, ``benchmarks/bvh_traversal.py``)."""
    n = d.x.shape[0]
    if n <= BATCH:
        return traverse_batch(bvh, table, test, o, d, t_max, any_hit, stats)
    k = -(-n // BATCH)
    pad = k * BATCH - n

    def split(x):
        x = jnp.asarray(x)
        if x.ndim == 0:
            return None
        x = jnp.concatenate([x, jnp.repeat(x[-1:], pad)]) if pad else x
        return x.reshape(k, BATCH)

    t_max = jnp.broadcast_to(jnp.asarray(t_max, jnp.float32), (n,))
    per_ray = {"d": [split(c) for c in d], "t": split(t_max)}
    shared = o.x.ndim == 0
    if not shared:
        per_ray["o"] = [split(c) for c in o]

    def one(xs):
        oo = o if shared else V3(*xs["o"])
        return traverse_batch(bvh, table, test, oo, V3(*xs["d"]), xs["t"], any_hit, stats)

    out = jax.lax.map(one, per_ray)
    result = out[0].reshape(-1)[:n], out[1].reshape(-1)[:n]
    return result + (tuple(jnp.sum(c) for c in out[2]),) if stats else result


def _quantised(t):
    """``t``'s bits with the low :data:`TIE_BITS` cleared: hits this close count as a tie."""
    return jax.lax.bitcast_convert_type(t, jnp.int32) & ~TIE_BITS


def _keep(ok, t, pid, best, prim, any_hit: bool):
    """Fold one candidate hit into ``(best, prim)``: any hit before ``best`` for a shadow query;
    else the nearest, a tie (within :data:`TIE_BITS`) going to the lower primitive id."""
    if any_hit:
        ok = ok & (t < best)
    else:
        q, qb = _quantised(t), _quantised(best)
        ok = ok & ((q < qb) | ((q == qb) & (pid < prim)))
        best = jnp.where(ok, t, best)
    return best, jnp.where(ok, pid, prim)


def _visit(bvh: BVH, cur, o: V3, inv: V3, best, any_hit: bool):
    """One step at node ``cur`` per lane: ``(leaf, children, t_a, t_b, hit_a, hit_b, first, count)``.

    An inner node's two child boxes are slab-tested against the rays (boxes
    beyond ``best`` are missed; a closest query keeps those that may hold a
    tie); a leaf (``cur < 0``, ``~cur = first << 3 | count``) decodes its
    triangle range instead.
    """
    leaf = cur < 0
    node = jnp.where(leaf, 0, cur)
    box = bvh.box[node]  # (n, 12)
    ch = bvh.child[node]  # (n, 2)
    reach = best if any_hit else best * (1 + 2**-18)  # keep boxes that may hold a tie
    ta = _slab(box, 0, o, inv, reach)
    tb = _slab(box, 1, o, inv, reach)
    enc = ~cur
    return (leaf, ch, ta, tb, ~leaf & (ta < jnp.inf), ~leaf & (tb < jnp.inf),
            jnp.where(leaf, enc >> 3, 0), jnp.where(leaf, enc & 7, 0))


def _children(ch, ta, tb, hit_a, hit_b, stack, sp, lanes, depth: int):
    """Where each lane goes next: ``(near, descend, stack, sp, popped, empty)``.

    The nearer child hit is next (``descend``: one was hit); when both are, the
    farther is pushed onto the lane's stack. ``popped`` is the top of the stack
    after that (``empty``: nothing on it), for lanes that pop.
    """
    a_first = ta <= tb
    near = jnp.where(hit_a & (a_first | ~hit_b), ch[:, 0], ch[:, 1])
    far = jnp.where(a_first, ch[:, 1], ch[:, 0])
    both = hit_a & hit_b
    top = jnp.minimum(sp, depth - 1)
    stack = stack.at[lanes, top].set(jnp.where(both, far, stack[lanes, top]))
    sp = sp + both.astype(jnp.int32)
    popped = stack[lanes, jnp.maximum(sp - 1, 0)]
    return near, hit_a | hit_b, stack, sp, popped, sp == 0


def traverse_batch(bvh: BVH, table: Array, test, o: V3, d: V3, t_max: Array, any_hit: bool, stats: bool = False):
    """Walk the tree for rays ``o + t d`` (``(N,)`` components, origins may be scalars).

    ``table (T, K)`` holds the triangle test's rows in BVH order; ``test`` is a
    :data:`jaxrt.shapes.triangle.TESTS` entry. Returns ``(t, prim)``: the
    nearest hit before ``t_max`` and its scene triangle id (``-1`` on a miss);
    for ``any_hit``, ``prim >= 0`` says something was hit before ``t_max``.
    """
    n = d.x.shape[0]
    ox = jnp.broadcast_to(o.x, (n,))
    oy = jnp.broadcast_to(o.y, (n,))
    oz = jnp.broadcast_to(o.z, (n,))
    o = V3(ox, oy, oz)
    r = Rays(ox, oy, oz, d.x, d.y, d.z)
    # 1/d, with zero components as 1e-30 of their sign: an infinite inverse
    # times a box face through the origin (0 * inf) would be NaN and drop the
    # box; 1e30 keeps the slab arithmetic finite for coordinates up to 1e8.
    inv = V3(*(1.0 / jnp.where(jnp.abs(c) < 1e-30, jnp.where(c < 0, -1e-30, 1e-30), c) for c in d))
    depth = bvh.depth + 1
    lanes = jnp.arange(n)
    t_limit = jnp.broadcast_to(jnp.asarray(t_max, jnp.float32), (n,))
    n_tri = table.shape[0]
    no_hit = jnp.int32(-1 if any_hit else 2**31 - 1)  # the closest query's tie-break wants "above all ids"

    def body(state):
        cur, sp, stack, best, prim = state[:5]
        leaf, ch, ta, tb, hit_a, hit_b, first, count = _visit(bvh, cur, o, inv, best, any_hit)
        # The leaf's triangles (every lane runs this pass; inner lanes are masked).
        for k in range(LEAF):
            idx = jnp.minimum(first + k, n_tri - 1)
            rows = table[idx]
            t, inside = test([rows[:, c] for c in range(table.shape[1])], r, False)
            pid = bvh.order[idx]
            best, prim = _keep(inside & (t > 0) & (t < jnp.inf) & (k < count), t, pid, best, prim, any_hit)
        # Where next: the nearer child hit, the other pushed; else pop.
        near, descend, stack, sp, popped, empty = _children(ch, ta, tb, hit_a, hit_b, stack, sp, lanes, depth)
        done = ~descend & empty
        if any_hit:
            done = done | (prim >= 0)
        cur = jnp.where(descend, near, popped)
        sp = jnp.where(descend | empty, sp, sp - 1)
        return cur, sp, stack, best, prim, done

    def step(state):
        new = body(state)
        was_done = state[5]
        # Finished lanes keep their place and answer (their stack is never read again).
        cur, sp, best, prim = (jnp.where(was_done, old, nw) for old, nw in
                               zip((state[0], state[1], state[3], state[4]), (new[0], new[1], new[3], new[4])))
        out = (cur, sp, new[2], best, prim, was_done | new[5])
        if stats:
            tr, on, lf = state[6]
            out = out + ((tr + 1, on + jnp.sum(~was_done), lf + jnp.sum(~was_done & (state[0] < 0))),)
        return out

    init = (
        jnp.full((n,), bvh.root, jnp.int32),
        jnp.zeros((n,), jnp.int32),
        jnp.zeros((n, depth), jnp.int32),
        t_limit,
        jnp.full((n,), no_hit, jnp.int32),
        jnp.zeros((n,), bool),
    )
    if stats:
        init = init + ((jnp.int32(0), jnp.int32(0), jnp.int32(0)),)
    end = jax.lax.while_loop(lambda s: ~jnp.all(s[5]), step, init)
    best, prim = end[3], end[4]
    hit = prim >= 0 if any_hit else prim != no_hit
    result = jnp.where(hit, best, jnp.inf), jnp.where(hit, prim, -1)
    return result + (end[6],) if stats else result


#: Lanes of the ray pool (:func:`traverse`). 512, 1 024 and 2 048 lanes took the same time
#: within noise on 65 536 camera and shadow rays at 1.3e6 triangles (benchmarks/bvh_traversal.py);
#: fewer lanes idle less on small calls, more make fewer loop trips.
LANES = 1024


def _inverse(d: V3) -> V3:
    # 1/d, with zero components as 1e-30 of their sign: an infinite inverse
    # times a box face through the origin (0 * inf) would be NaN and drop the
    # box; 1e30 keeps the slab arithmetic finite for coordinates up to 1e8.
    return V3(*(1.0 / jnp.where(jnp.abs(c) < 1e-30, jnp.where(c < 0, -1e-30, 1e-30), c) for c in d))


def traverse_pool(bvh: BVH, table: Array, test, o: V3, d: V3, t_max: Array, any_hit: bool,
                  lanes: int = LANES, per_trip: int = 1, stats: bool = False):
    """Walk the tree for rays ``o + t d`` with a pool of ``lanes`` lanes that take rays from a queue.

    One ``while_loop`` for all ``N`` rays: per trip every lane makes one step of its
    ray (an inner node: both child boxes; a leaf: ``per_trip`` of its triangles) and
    a lane whose ray finished writes its answer and takes the next ray of the queue
    (a prefix sum over the finished lanes), so no lane idles while rays are left
    (persistent threads with ray refill, Aila and Laine 2009). Same arguments and
    answers as :func:`traverse_batch`; ``stats`` adds ``(trips, lane-trips on a ray,
    lane-trips in a leaf)``.
    """
    n = d.x.shape[0]
    w = min(lanes, n)
    shared = o.x.ndim == 0
    inv_all = _inverse(d)
    t_all = jnp.broadcast_to(jnp.asarray(t_max, jnp.float32), (n,))
    depth = bvh.depth + 1
    lane = jnp.arange(w)
    n_tri = table.shape[0]
    no_hit = jnp.int32(-1 if any_hit else 2**31 - 1)

    def fresh(ray):
        rid = jnp.minimum(ray, n - 1)
        return (jnp.full((w,), bvh.root, jnp.int32), jnp.zeros((w,), jnp.int32),
                t_all[rid], jnp.full((w,), no_hit, jnp.int32), jnp.zeros((w,), jnp.int32))

    def trip(s):
        ray, cur, sp, stack, best, prim, slot, nxt, out_t, out_p = s["state"]
        live = ray < n
        rid = jnp.minimum(ray, n - 1)
        dd = V3(d.x[rid], d.y[rid], d.z[rid])
        oo = V3(*(jnp.broadcast_to(c, (w,)) for c in o)) if shared else V3(o.x[rid], o.y[rid], o.z[rid])
        inv = V3(inv_all.x[rid], inv_all.y[rid], inv_all.z[rid])
        r = Rays(oo.x, oo.y, oo.z, dd.x, dd.y, dd.z)
        leaf, ch, ta, tb, hit_a, hit_b, first, count = _visit(bvh, cur, oo, inv, best, any_hit)
        for k in range(per_trip):
            idx = jnp.minimum(first + slot + k, n_tri - 1)
            rows = table[idx]
            t, inside = test([rows[:, c] for c in range(table.shape[1])], r, False)
            pid = bvh.order[idx]
            ok = leaf & inside & (t > 0) & (t < jnp.inf) & (slot + k < count)
            best, prim = _keep(ok, t, pid, best, prim, any_hit)
        more = leaf & (slot + per_trip < count)  # the leaf has triangles left for the next trip
        slot = jnp.where(more, slot + per_trip, 0)
        near, descend, stack, sp, popped, empty = _children(ch, ta, tb, hit_a, hit_b, stack, sp, lane, depth)
        pop = ~descend & ~more
        cur = jnp.where(descend, near, jnp.where(more, cur, popped))
        done = pop & empty
        if any_hit:
            done = done | (prim >= 0)
        sp = jnp.where(pop & ~empty, sp - 1, sp)
        done = done | ~live
        # Finished rays write their answers; their lanes take the next rays of the queue.
        dest = jnp.where(done & live, ray, n)
        out_t = out_t.at[dest].set(best, mode="drop")
        out_p = out_p.at[dest].set(prim, mode="drop")
        taken = jnp.cumsum(done.astype(jnp.int32)) - 1
        new_ray = jnp.where(nxt + taken < n, nxt + taken, n)
        ray = jnp.where(done, new_ray, ray)
        nxt = jnp.minimum(nxt + jnp.sum(done.astype(jnp.int32)), n)
        c0, sp0, b0, p0, s0 = fresh(ray)
        cur, sp, best, prim, slot = (jnp.where(done, a, b) for a, b in
                                     zip((c0, sp0, b0, p0, s0), (cur, sp, best, prim, slot)))
        out = {"state": (ray, cur, sp, stack, best, prim, slot, nxt, out_t, out_p)}
        if stats:
            tr, on, lf = s["stats"]
            out["stats"] = (tr + 1, on + jnp.sum(live), lf + jnp.sum(live & leaf))
        return out

    ray0 = jnp.arange(w, dtype=jnp.int32)
    c0, sp0, b0, p0, s0 = fresh(ray0)
    state = (ray0, c0, sp0, jnp.zeros((w, depth), jnp.int32), b0, p0, s0, jnp.int32(w),
             jnp.full((n,), jnp.inf, jnp.float32), jnp.full((n,), no_hit, jnp.int32))
    init = {"state": state}
    if stats:
        init["stats"] = (jnp.int32(0), jnp.int32(0), jnp.int32(0))
    end = jax.lax.while_loop(lambda s: jnp.any(s["state"][0] < n), trip, init)
    best, prim = end["state"][8], end["state"][9]
    hit = prim >= 0 if any_hit else prim != no_hit
    result = jnp.where(hit, best, jnp.inf), jnp.where(hit, prim, -1)
    return result + (end["stats"],) if stats else result


class BVHIntersector:
    """Closest hit and shadow queries through the scene's :class:`BVH` (``scene.bvh``).

    Same answers as :class:`jaxrt.accel.brute.BruteForce` up to ties (equal
    ``t`` may name a different one of the primitives that share it) and
    ``t`` to float32 rounding (no packing here: ``t`` is exact). Scenes
    without a BVH are answered by brute force. Capabilities: ``closest``,
    ``occluded``; the culling hints are accepted and ignored, and area
    lights trace their segments through :meth:`occluded`.
    """

    name = "bvh"
    capabilities = frozenset({"closest", "occluded"})

    def __init__(self, method: str = "moller-trumbore"):
        from .brute import BruteForce

        if method not in TESTS:
            raise ValueError(f"method: unknown triangle method {method!r}; use one of {', '.join(TESTS)}")
        self.method = method
        self._brute = BruteForce(method)

    def _spheres_only(self, scene):
        from ..scene import Triangles

        empty = Triangles(points=jnp.zeros((0, 3), jnp.float32), faces=jnp.zeros((0, 3), jnp.int32),
                          material=jnp.zeros((0,), jnp.int32))
        return scene.replace(triangles=empty, bvh=None)

    def _table(self, scene):
        return scene.bvh.tri

    def closest(self, scene, o: V3, d: V3, rows=None) -> geometry.Hit:
        """The nearest hit of rays ``o + t d`` (``rows`` is ignored)."""
        if getattr(scene, "bvh", None) is None or not scene.triangles.count:
            return self._brute.closest(scene, o, d)
        o, d = as_v3(o), as_v3(d)
        t, prim = traverse(scene.bvh, self._table(scene), corner_test(self.method), o, d, jnp.inf, any_hit=False)
        if scene.has_spheres:
            sph = self._brute.closest(self._spheres_only(scene), o, d)
            closer = sph.t < t  # spheres' ids follow the triangles', so a tie keeps the triangle
            t = jnp.where(closer, sph.t, t)
            prim = jnp.where(closer, sph.prim + scene.triangles.count, prim)
        return geometry.Hit(t, prim.astype(jnp.int32))

    def occluded(self, scene, o: V3, d: V3, t_max: Array, viewer=None) -> Array:
        """Any hit with ``0 < t < t_max`` on rays ``o + t d`` (``viewer`` is ignored)."""
        if getattr(scene, "bvh", None) is None or not scene.triangles.count:
            return self._brute.occluded(scene, o, d, t_max)
        o, d = as_v3(o), as_v3(d)
        _, prim = traverse(scene.bvh, self._table(scene), corner_test(self.method), o, d, t_max, any_hit=True)
        blocked = prim >= 0
        if scene.has_spheres:
            blocked = blocked | self._brute.occluded(self._spheres_only(scene), o, d, t_max)
        return blocked


__all__ = ["BATCH", "BINS", "BVH", "BVHIntersector", "CLUSTER", "corner_test", "LANES", "LEAF", "build", "refit", "sah_cost", "traverse",
           "traverse_batch", "traverse_batches", "traverse_pool"]
