"""The brute-force intersector: every ray against every primitive, fast on XLA:CPU.

Same interface and same answers as :class:`jaxrt.accel.reference.Reference`
(which lifts the one-ray functions of :mod:`jaxrt.geometry` with ``vmap``),
arranged for how XLA compiles array programs on a CPU. The layout, not the
maths, is what is fast here; ``docs/performance.md`` has the measurements
behind every choice. In short:

* **Primitives outer, rays inner.** A ``fori_loop`` walks the primitive table;
  each step tests *all* rays of the batch against a few primitives and keeps
  one best value per ray as the loop carry. No ``(rays, primitives)`` array
  ever exists.
* **A few primitives unrolled per step, never all of them.** XLA fuses each
  step into one pass over the rays. All primitives in one fusion (a Python
  loop over every triangle, or a one-trip loop, which XLA inlines) makes XLA
  re-evaluate shared sub-expressions for every use: 75-90x slower for the
  Cornell box. Steps of at most ``group`` primitives, at least two steps.
* **One carried value per ray.** The closest hit keeps ``t`` and the
  primitive id in one int32 (see :func:`_pack`); carrying them as two arrays
  made the closest-hit loop 2.4x slower.
* **Per-triangle work once per triangle, per-ray work once per ray.**
  Everything that does not depend on the ray (the inverse matrix of the
  inverse method, the rays' shared origin when there is one) is folded into a
  handful of scalars per triangle before the loop. Camera rays share the
  camera's origin and shading traces shadow rays from the light, so both
  loops of a frame run the shared-origin test: three dot products and one
  division per ray and triangle, for either method.
* **Structure of arrays, and no expensive op with several users.**
  Directions travel as separate ``x, y, z`` arrays; a division or square
  root used more than once makes XLA:CPU store it as an array of its own
  (one more pass), so the tests are arranged to avoid that.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .. import geometry
from .._compact import compact
from .._types import Array
from ..shapes import Rays
from ..shapes.sphere import sphere_table, sphere_test
from ..shapes.triangle import TABLES, TESTS
from ..vec import V3, as_v3
from . import bundles
from .culling import camera_keep, shadow_keep

# --------------------------------------------------------------------------
# Packing t and the primitive id into one int32
# --------------------------------------------------------------------------
#
# For positive IEEE floats the bit pattern read as an integer is ordered like
# the float, so ``min`` over ``bits(t)`` finds the nearest hit. Overwriting the
# low ``k`` mantissa bits with the primitive id keeps that order (up to ties
# within 2**-(23 - k) relative) and carries the id for free. The price is that
# ``t`` comes back truncated, i.e. up to 2**-(23 - k) relative *short* of the
# true value: the hit point moves towards the ray's origin, to the side the
# shading normal faces, by far less than ``shading.SPAWN_EPS`` (2**-13) as
# long as k <= MAX_ID_BITS. Bigger scenes carry ``(t, id)`` separately.

#: Most id bits packed into ``t``: 256 primitives, ``t`` short by < 2**-15
#: relative, a quarter of the spawn offset.
MAX_ID_BITS = 8
_INF_BITS = 0x7F800000  # bits of +inf; every packed miss is >= this
_MISS = 0x7FFFFFFF  # carry value before any hit (> every packed hit)


def _id_bits(n_prims: int) -> int:
    return max(1, (n_prims - 1).bit_length())


def _pack(t: Array, prim, mask: int) -> Array:
    """``t >= 0`` (``inf`` on a miss) and ``prim`` in one order-preserving int32."""
    return (jax.lax.bitcast_convert_type(t, jnp.int32) & ~mask) | prim


def _unpack(best: Array, mask: int) -> geometry.Hit:
    miss = best >= _INF_BITS
    t = jax.lax.bitcast_convert_type(best & ~mask, jnp.float32)
    prim = jnp.where(miss, -1, best & mask).astype(jnp.int32)
    return geometry.Hit(jnp.where(miss, jnp.inf, t), prim)


# --------------------------------------------------------------------------
# The loop over groups of primitives
# --------------------------------------------------------------------------


def _groups(count: int, group: int) -> tuple[int, int]:
    """``(group size, number of groups)``: at most ``group`` per step, balanced, two trips or more.

    XLA inlines a one-trip loop, which puts every primitive into one fusion:
    the slow case this layout exists to avoid. Groups are balanced: 31
    triangles at most 10 a step are 4 steps of 8 (one padded), not 4 steps of
    10 (nine padded).
    """
    n_groups = max(2, math.ceil(count / max(1, group))) if count > 1 else 1
    return math.ceil(count / n_groups), n_groups


def _pad(table: Array, n: int) -> Array:
    # Padding repeats the last primitive (whose id the test also repeats):
    # a duplicate gives the same t and the same id, so it changes nothing.
    extra = n - table.shape[0]
    return table if extra == 0 else jnp.concatenate([table, jnp.repeat(table[-1:], extra, axis=0)])


def _loop(test: Callable, table: Array, first_id: int, group: int, r: Rays, shared: bool,
          carry, update, keep: Array | None = None, per_step=None):
    """Fold ``update(carry, t, hit, prim)`` over every row of ``table``, ``group`` rows per step.

    ``keep (count,)`` bool, if given, names the rows that may matter: only
    those are visited (in increasing order, so ties resolve as without it),
    in a loop whose trip count is their number.

    ``per_step = (start, merge)``, if given, folds each step's rows into a
    fresh ``start()`` with ``update(acc, t, hit, i)``, ``i`` the row's place in
    the step, then ``carry = merge(carry, acc, prim_of)``, where
    ``prim_of(i)`` maps places (arrays) to primitive ids: the closest hit of
    a scene with more primitives than fit in a packed key (see ``closest``).
    """
    count = table.shape[0]
    if keep is None:
        group, n_groups = _groups(count, group)
        table = _pad(table, group * n_groups)

        def row_and_id(j):  # padding repeats the last row, whose id the test repeats too
            return j, jnp.minimum(j, count - 1)
    else:
        group = min(group, count)
        order = compact(keep, count)  # the kept rows' indices first, in order
        kept = jnp.sum(keep.astype(jnp.int32))
        n_groups = (kept + group - 1) // group

        def row_and_id(j):  # past the last kept row, repeat it: the same t and id change nothing
            k = order[jnp.maximum(jnp.minimum(j, kept - 1), 0)]
            return k, k

    def step(g, carry):
        acc = carry if per_step is None else per_step[0]()
        for i in range(group):  # unrolled: a few primitives per pass over the rays
            row_index, prim = row_and_id(g * group + i)
            row = jax.lax.dynamic_index_in_dim(table, row_index, keepdims=False)
            t, inside = test(row, r, shared)
            hit = inside & (t > 0)
            acc = update(acc, t, hit, first_id + prim if per_step is None else i)
        if per_step is None:
            return acc
        return per_step[1](carry, acc, lambda i: first_id + row_and_id(g * group + i)[1])

    return jax.lax.fori_loop(0, n_groups, step, carry)


# --------------------------------------------------------------------------
# The intersector
# --------------------------------------------------------------------------


class BruteForce:
    """Closest hit and shadow queries over a scene, batched for XLA's CPU backend.

    Answers what :class:`jaxrt.accel.reference.Reference` answers, for
    triangle ``method`` ``"inverse"`` (report §1, as a precomputed
    per-triangle inverse) or ``"moller-trumbore"`` (§6); spheres use the
    stable form of :func:`jaxrt.geometry.intersect_sphere`.

    Differences from the reference, all far below a pixel: ``t`` is up to
    ``2**-(23 - k)`` relative short when packed (``k`` id bits, see
    :func:`_pack`) and ties closer than that go to the lower primitive id; the
    edge test has a slack of ``EDGE_EPS``; a ray parallel to a triangle misses
    it because the division gives a non-finite ``t``, rather than by the
    reference's ``PARALLEL_COS`` threshold.

    Capabilities: ``closest``, ``occluded``, ``bundles``
    (:meth:`occluded_to_rect`), ``camera_culling`` (``closest(..., rows=)``)
    and ``shadow_culling`` (``occluded(..., viewer=)``).

    Args:
      method: triangle test.
      group: triangles tested per loop step (unrolled in the step).
      sphere_group: the same for spheres.
      pack: carry ``t`` and the id in one int32 (when the scene has at most
        ``2**MAX_ID_BITS`` primitives; with more, each loop step packs its
        rows' places and the step's winner moves into a carried id: no cliff
        at any count); ``False`` carries ``t`` and the id separately, exact
        ``t`` at the cost of a second array updated per primitive.
    """

    name = "fast"
    capabilities = frozenset({"closest", "occluded", "bundles", "camera_culling", "shadow_culling"})

    def __init__(self, method: str = "moller-trumbore", *, group: int = 10, sphere_group: int = 4,
                 pack: bool = True):
        if method not in TESTS:
            raise ValueError(
                f"method: unknown triangle method {method!r}; use one of {', '.join(TESTS)}"
            )
        self.method = method
        self.group = group
        self.sphere_group = sphere_group
        self.pack = pack

    def _passes(self, scene, o: V3, d: V3):
        """``(scope, test, table, first id, group)`` per primitive kind, and the rays."""
        o, d = as_v3(o), as_v3(d)
        r, shared = Rays.of(o, d)
        origin = jnp.stack([o.x, o.y, o.z]) if shared else None
        passes = []
        if scene.triangles.count:
            table = TABLES[self.method](scene.triangles.vertices, origin)
            passes.append(("triangle_test", TESTS[self.method], table, 0, self.group))
        if scene.has_spheres:  # static: a scene without spheres traces no sphere code
            table = sphere_table(scene.spheres, origin)
            first = scene.triangles.count
            passes.append(("sphere_test", sphere_test, table, first, self.sphere_group))
            r = r._replace(inv_dd=1.0 / (r.dx * r.dx + r.dy * r.dy + r.dz * r.dz))
        return passes, r, shared

    def closest(self, scene, o: V3, d: V3, rows=None) -> geometry.Hit:
        """The nearest hit of rays ``o + t d``; ``rows = (camera, y_lo, y_hi)``, if given, says
        the rays are camera rays through image rows ``[y_lo, y_hi]``: triangles whose image
        lies outside them are skipped (:func:`jaxrt.accel.culling.camera_keep`)."""
        keep = camera_keep(scene, *rows) if rows is not None and scene.triangles.count else None
        passes, r, shared = self._passes(scene, o, d)
        k = _id_bits(scene.triangles.count + scene.spheres.count)
        packed = self.pack and k <= MAX_ID_BITS

        def pack_min(best, t, hit, prim, mask):
            return jnp.minimum(best, _pack(jnp.where(hit, t, jnp.inf), prim, mask))

        if packed:
            mask = (1 << k) - 1
            carry = jnp.full(r.dx.shape, _MISS, jnp.int32)
            update = lambda best, t, hit, prim: pack_min(best, t, hit, prim, mask)  # noqa: E731
        elif self.pack:
            # More primitives than id bits: each step packs its rows' places
            # (a few bits), and one compare per step, not per primitive, moves
            # the step's winner and its id into the carry. The same hits; t
            # short by at most 2**-(23 - place bits) relative, as when packed.
            return self._closest_by_steps(scene, passes, r, shared, keep)
        else:

            def update(best, t, hit, prim):
                closer = hit & (t < best[0])  # strict: a tie keeps the lower id, like argmin
                return jnp.where(closer, t, best[0]), jnp.where(closer, prim, best[1])

            n = r.dx.shape[0]
            carry = (jnp.full(n, jnp.inf, jnp.float32), jnp.full(n, -1, jnp.int32))
        for scope, test, table, first, group in passes:
            with jax.named_scope(scope):
                kept = keep if scope == "triangle_test" else None
                carry = _loop(test, table, first, group, r, shared, carry, update, kept)
        return _unpack(carry, mask) if packed else geometry.Hit(*carry)

    def _closest_by_steps(self, scene, passes, r, shared, keep) -> geometry.Hit:
        n = r.dx.shape[0]
        place_bits = _id_bits(max(self.group, self.sphere_group))
        mask = (1 << place_bits) - 1
        start = lambda: jnp.full((n,), _MISS, jnp.int32)  # noqa: E731

        def update(acc, t, hit, place):
            return jnp.minimum(acc, _pack(jnp.where(hit, t, jnp.inf), place, mask))

        def merge(carry, acc, prim_of):
            best, prim = carry
            closer = (acc & ~mask) < (best & ~mask)  # strict, on t alone: a tie keeps the earlier step
            return jnp.where(closer, acc, best), jnp.where(closer, prim_of(acc & mask), prim)

        carry = (start(), jnp.full((n,), -1, jnp.int32))
        for scope, test, table, first, group in passes:
            with jax.named_scope(scope):
                kept = keep if scope == "triangle_test" else None
                carry = _loop(test, table, first, min(group, mask + 1), r, shared, carry, update, kept,
                              per_step=(start, merge))
        best, prim = carry
        miss = best >= _INF_BITS
        t = jax.lax.bitcast_convert_type(best & ~mask, jnp.float32)
        return geometry.Hit(jnp.where(miss, jnp.inf, t), jnp.where(miss, -1, prim).astype(jnp.int32))

    def occluded(self, scene, o: V3, d: V3, t_max: Array, viewer=None) -> Array:
        """Any hit before ``t_max`` on rays ``o + t d``. ``viewer`` (a ``(3,)`` point), if given,
        says every segment ends at a surface point seen from there: triangles no such
        segment can cross are skipped (:func:`jaxrt.accel.culling.shadow_keep`)."""
        o = as_v3(o)
        shared = o.x.ndim == 0
        keep = None
        if viewer is not None and shared and scene.triangles.count:
            keep = shadow_keep(scene, jnp.stack([o.x, o.y, o.z]), viewer)
        passes, r, shared = self._passes(scene, o, d)

        def update(blocked, t, hit, prim):
            return blocked | (hit & (t < t_max))

        blocked = jnp.zeros(r.dx.shape, bool)
        for scope, test, table, first, group in passes:
            with jax.named_scope(scope):
                kept = keep if scope == "triangle_test" else None
                blocked = _loop(test, table, first, group, r, shared, blocked, update, kept)
        return blocked

    def occluded_to_rect(self, scene, o: Array, rect, u: Array, v: Array, candidates=None) -> Array:
        """Is anything on the open segments from ``o[p]`` to ``corner + u[p, l] edge_u + v[p, l] edge_v``?

        ``o (P, 3)``: one origin per bundle (a shaded point); ``rect = (corner,
        edge_u, edge_v)``, each ``(3,)``, a parallelogram (an area light);
        ``u, v (P, L)`` in ``[0, 1]``: where the point's ``L`` segments end on
        it. ``candidates (W, P)``: :meth:`rect_candidates` of these points
        (computed here if not given). Returns ``(P, L)`` bool: what
        :meth:`occluded` answers for ``o``, ``d = end - o``, ``t_max = 1``, up to
        rounding. See :mod:`jaxrt.accel.bundles` for how.
        """
        if candidates is None:
            candidates = self.rect_candidates(scene, o, rect)
        return bundles.rect_occlusion(scene, o, rect, u, v, candidates)

    def rect_candidates(self, scene, o: Array, rect) -> Array:
        """``(W, N)`` uint32 words, bit ``k % 32`` of word ``k // 32`` for primitive ``k``
        (triangles, then spheres): may it block a segment from ``o[i]`` to the
        parallelogram ``rect``? One that may not blocks none of them; points
        with no candidates (all words 0) need no shadow rays."""
        return bundles.rect_candidates(scene, o, rect)
