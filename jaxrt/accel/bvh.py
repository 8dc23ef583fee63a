"""A bounding volume hierarchy over the scene's triangles: built once on the host, traversed in JAX.

**Build** (:func:`build`, NumPy, no Python loop per node): a binary BVH with
binned surface-area-heuristic splits (Wald 2007), built top-down one *level*
at a time. Each level treats all of its nodes together: the triangles of a
node are a contiguous range of one permutation, so centroid bounds are
``reduceat``s, the bins of every node are filled by one ``ufunc.at`` per
coordinate, and the partition is a stable, cumsum-ranked scatter. Splits are
along each node's longest centroid axis with :data:`BINS` bins; a node whose
centroids cannot be separated (all in one bin) is split at its median; a
range of at most :data:`LEAF` triangles becomes a leaf.

**Layout** (:class:`BVH`, flat arrays in the scene pytree): node ``i`` stores
the boxes of its *two children* (``box (Nn, 12)``: lo and hi of child 0, then
of child 1) and their references (``child (Nn, 2)``): ``>= 0`` an inner node,
``< 0`` a leaf ``~(first << 3 | count)`` of ``count`` triangles starting at
``first`` in BVH order. ``order (T,)`` maps BVH order to the scene's triangle
ids. Children's boxes in the parent mean one gather per visited node tests
both children.

**Traversal** (:class:`BVHIntersector`): all rays of a batch walk the tree in
lock step, one node per iteration of a ``while_loop`` that runs until every
ray is done (XLA:CPU has no per-lane control flow; each iteration is a few
gathers and elementwise passes over the batch). A ray at an inner node
tests both child boxes, goes to the nearer one it hits and pushes the other
on its own short stack (``(N, depth)``, depth the tree's, static); at a leaf
it tests the leaf's triangles (:data:`LEAF` slots, masked past ``count``)
and pops. Closest-hit queries clip boxes by the best ``t`` so far; shadow
queries stop a ray at its first hit before ``t_max``. Spheres (few, in every
scene jaxrt draws) are left to the brute-force loop and merged.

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
      depth: static, the tree's depth (the traversal stack's size).
      levels: static, ``(first node, end)`` per level, top down (for :func:`refit`).
    """

    box: Array
    child: Array
    order: Array
    root: Array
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


def build(vertices: np.ndarray) -> BVH:
    """Build the hierarchy for ``(T, 3, 3)`` triangle corners (NumPy, on the host).

    Works on the triangles of the level's inner ranges only, kept in the
    current order beside their boxes: each level is a handful of passes
    over them (no gathers by triangle id), and a range that becomes a leaf
    leaves those arrays.
    """
    tris = np.asarray(vertices, np.float32)
    n = len(tris)
    if n == 0:
        raise SceneError("bvh: the scene has no triangles to build a hierarchy over")
    prim = np.arange(n, dtype=np.int64)
    lo = np.minimum(np.minimum(tris[:, 0], tris[:, 1]), tris[:, 2])
    hi = np.maximum(np.maximum(tris[:, 0], tris[:, 1]), tris[:, 2])
    cen = 0.5 * (lo + hi)
    order = np.empty(n, np.int64)

    boxes, children, levels = [], [], []
    n_nodes = 0
    start = np.array([0], np.int64)  # each range's first place in ``order``
    count = np.array([n], np.int64)  # its size; its triangles are consecutive in prim/lo/hi/cen
    parent = slot = None
    root_ref = None
    depth = 0
    while len(start):
        depth += 1
        is_leaf = count <= LEAF
        refs = np.empty(len(start), np.int64)
        refs[is_leaf] = _leaf_ref(start[is_leaf], count[is_leaf])
        n_inner = int((~is_leaf).sum())
        first_node = n_nodes
        refs[~is_leaf] = first_node + np.arange(n_inner)
        n_nodes += n_inner
        if root_ref is None:
            root_ref = int(refs[0])
        else:  # hand each range's reference to its parent, a node of the level before
            children[-1][parent - levels[-1][0], slot] = refs
        seg = np.repeat(np.arange(len(start)), count)
        offs = np.cumsum(count) - count
        rank = np.arange(len(seg)) - offs[seg]
        if is_leaf.any():  # leaves take their places in ``order`` and leave the working arrays
            in_leaf = is_leaf[seg]
            order[start[seg[in_leaf]] + rank[in_leaf]] = prim[in_leaf]
            keep = ~in_leaf
            prim, lo, hi, cen, rank = prim[keep], lo[keep], hi[keep], cen[keep], rank[keep]
            inner = ~is_leaf
            start, count = start[inner], count[inner]
            seg = np.repeat(np.arange(len(start)), count)
            offs = np.cumsum(count) - count
        if not len(start):
            break
        k = len(start)
        cmin = np.minimum.reduceat(cen, offs, axis=0)
        cmax = np.maximum.reduceat(cen, offs, axis=0)
        ext = cmax - cmin
        axis = np.argmax(ext, axis=1)
        rows = np.arange(k)
        lo_a, ext_a = cmin[rows, axis], ext[rows, axis]
        scale = np.where(ext_a > 0, BINS / np.where(ext_a > 0, ext_a, 1), 0.0).astype(np.float32)
        ax = axis[seg]
        ca = np.where(ax == 0, cen[:, 0], np.where(ax == 1, cen[:, 1], cen[:, 2]))
        b = np.clip(((ca - lo_a[seg]) * scale[seg]).astype(np.int64), 0, BINS - 1)
        key = seg * BINS + b
        bin_n = np.bincount(key, minlength=k * BINS).reshape(k, BINS)
        bin_lo = np.full((3, k * BINS), np.inf, np.float32)
        bin_hi = np.full((3, k * BINS), -np.inf, np.float32)
        for d in range(3):
            np.minimum.at(bin_lo[d], key, np.ascontiguousarray(lo[:, d]))
            np.maximum.at(bin_hi[d], key, np.ascontiguousarray(hi[:, d]))
        bin_lo = bin_lo.reshape(3, k, BINS).transpose(1, 2, 0)
        bin_hi = bin_hi.reshape(3, k, BINS).transpose(1, 2, 0)
        # Sweep: split i (1 .. BINS-1) puts bins < i on the left.
        l_lo = np.minimum.accumulate(bin_lo, axis=1)[:, :-1]
        l_hi = np.maximum.accumulate(bin_hi, axis=1)[:, :-1]
        r_lo = np.minimum.accumulate(bin_lo[:, ::-1], axis=1)[:, ::-1][:, 1:]
        r_hi = np.maximum.accumulate(bin_hi[:, ::-1], axis=1)[:, ::-1][:, 1:]
        l_n = np.cumsum(bin_n, axis=1)[:, :-1]
        r_n = count[:, None] - l_n
        cost = _area(l_lo, l_hi) * l_n + _area(r_lo, r_hi) * r_n
        cost = np.where((l_n > 0) & (r_n > 0), cost, np.inf)
        split = np.argmin(cost, axis=1) + 1
        median = ~np.isfinite(cost[rows, split - 1]) | (depth > MAX_SAH_DEPTH)
        # Centroids that share one bin cannot be separated by it: split such a range at its middle.
        left = np.where(median[seg], rank < (count // 2)[seg], b < split[seg])
        n_left = np.bincount(seg, weights=left, minlength=k).astype(np.int64)
        # Stable partition inside each range: its left triangles first, in their order.
        lrank = np.cumsum(left) - 1 - (np.cumsum(n_left) - n_left)[seg]
        new = offs[seg] + np.where(left, lrank, n_left[seg] + rank - lrank - 1)
        for a in (prim, lo, hi, cen):
            a[new] = a.copy()
        # The children's boxes (each range's left part, then its right part).
        c_count = np.stack([n_left, count - n_left], axis=1).reshape(-1)
        c_offs = np.cumsum(c_count) - c_count
        box_lo = np.minimum.reduceat(lo, c_offs, axis=0).reshape(k, 2, 3)
        box_hi = np.maximum.reduceat(hi, c_offs, axis=0).reshape(k, 2, 3)
        boxes.append(np.concatenate([box_lo, box_hi], axis=2).reshape(k, 12))
        children.append(np.zeros((k, 2), np.int64))
        levels.append((first_node, n_nodes))
        start = np.stack([start, start + n_left], axis=1).reshape(-1)
        count = c_count
        parent = np.repeat(first_node + rows, 2)
        slot = np.tile([0, 1], k)
    if boxes:
        box = np.concatenate(boxes).astype(np.float32)
        child = np.concatenate(children)
    else:  # the whole scene is one leaf
        box = np.zeros((1, 12), np.float32)
        child = np.full((1, 2), root_ref, np.int64)
    if n >= 2**28:
        raise SceneError(f"bvh: {n} triangles are more than a leaf reference can address (2**28)")
    return BVH(
        box=jnp.asarray(box), child=jnp.asarray(child.astype(np.int32)),
        order=jnp.asarray(order.astype(np.int32)), root=jnp.asarray(np.int32(root_ref)),
        depth=int(depth), levels=tuple(levels),
    )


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
    return BVH(box, bvh.child, bvh.order, bvh.root, bvh.depth, bvh.levels)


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


def traverse(bvh: BVH, table: Array, test, o: V3, d: V3, t_max: Array, any_hit: bool):
    """:func:`traverse_batch` over batches of :data:`BATCH` rays, one after another."""
    n = d.x.shape[0]
    if n <= BATCH:
        return traverse_batch(bvh, table, test, o, d, t_max, any_hit)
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
        return traverse_batch(bvh, table, test, oo, V3(*xs["d"]), xs["t"], any_hit)

    t, prim = jax.lax.map(one, per_ray)
    return t.reshape(-1)[:n], prim.reshape(-1)[:n]


def traverse_batch(bvh: BVH, table: Array, test, o: V3, d: V3, t_max: Array, any_hit: bool):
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

    def quantised(t):
        return jax.lax.bitcast_convert_type(t, jnp.int32) & ~TIE_BITS

    def body(state):
        cur, sp, stack, best, prim = state[:5]
        leaf = cur < 0
        node = jnp.where(leaf, 0, cur)
        box = bvh.box[node]  # (n, 12)
        ch = bvh.child[node]  # (n, 2)
        reach = best if any_hit else best * (1 + 2**-18)  # keep boxes that may hold a tie
        ta = _slab(box, 0, o, inv, reach)
        tb = _slab(box, 1, o, inv, reach)
        hit_a = ~leaf & (ta < jnp.inf)
        hit_b = ~leaf & (tb < jnp.inf)
        # The leaf's triangles (every lane runs this pass; inner lanes are masked).
        enc = ~cur
        first = jnp.where(leaf, enc >> 3, 0)
        count = jnp.where(leaf, enc & 7, 0)
        for k in range(LEAF):
            idx = jnp.minimum(first + k, n_tri - 1)
            rows = table[idx]
            t, inside = test([rows[:, c] for c in range(table.shape[1])], r, False)
            pid = bvh.order[idx]
            ok = inside & (t > 0) & (t < jnp.inf) & (k < count)
            if any_hit:
                ok = ok & (t < best)
            else:
                q, qb = quantised(t), quantised(best)
                ok = ok & ((q < qb) | ((q == qb) & (pid < prim)))
                best = jnp.where(ok, t, best)
            prim = jnp.where(ok, pid, prim)
        # Where next: the nearer child hit, the other pushed; else pop.
        a_first = ta <= tb
        near = jnp.where(hit_a & (a_first | ~hit_b), ch[:, 0], ch[:, 1])
        far = jnp.where(a_first, ch[:, 1], ch[:, 0])
        both = hit_a & hit_b
        descend = hit_a | hit_b
        top = jnp.minimum(sp, depth - 1)
        stack = stack.at[lanes, top].set(jnp.where(both, far, stack[lanes, top]))
        sp = sp + both.astype(jnp.int32)
        popped = stack[lanes, jnp.maximum(sp - 1, 0)]
        empty = sp == 0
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
        return cur, sp, new[2], best, prim, was_done | new[5]

    init = (
        jnp.full((n,), bvh.root, jnp.int32),
        jnp.zeros((n,), jnp.int32),
        jnp.zeros((n, depth), jnp.int32),
        t_limit,
        jnp.full((n,), no_hit, jnp.int32),
        jnp.zeros((n,), bool),
    )
    _, _, _, best, prim, _ = jax.lax.while_loop(lambda s: ~jnp.all(s[5]), step, init)
    hit = prim >= 0 if any_hit else prim != no_hit
    return jnp.where(hit, best, jnp.inf), jnp.where(hit, prim, -1)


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
        return TABLES[self.method](scene.triangles.vertices[scene.bvh.order], None)

    def closest(self, scene, o: V3, d: V3, rows=None) -> geometry.Hit:
        """The nearest hit of rays ``o + t d`` (``rows`` is ignored)."""
        if getattr(scene, "bvh", None) is None or not scene.triangles.count:
            return self._brute.closest(scene, o, d)
        o, d = as_v3(o), as_v3(d)
        t, prim = traverse(scene.bvh, self._table(scene), TESTS[self.method], o, d, jnp.inf, any_hit=False)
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
        _, prim = traverse(scene.bvh, self._table(scene), TESTS[self.method], o, d, t_max, any_hit=True)
        blocked = prim >= 0
        if scene.has_spheres:
            blocked = blocked | self._brute.occluded(self._spheres_only(scene), o, d, t_max)
        return blocked


__all__ = ["BATCH", "BINS", "BVH", "BVHIntersector", "LEAF", "build", "refit", "traverse", "traverse_batch"]
