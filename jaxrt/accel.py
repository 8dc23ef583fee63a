"""Fast batched ray queries: the renderer's intersection kernels.

Same interface and same answers as :class:`jaxrt.trace.PlainIntersector`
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

from . import geometry
from ._types import Array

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
# Rays as structure of arrays, with an optional shared origin
# --------------------------------------------------------------------------


class _Rays(NamedTuple):
    """``d`` as three ``(N,)`` arrays; ``o`` as three ``(N,)`` arrays or three scalars (shared).

    ``inv_dd`` is ``1 / |d|^2``, computed once per ray before the sphere loop.
    """

    ox: Array
    oy: Array
    oz: Array
    dx: Array
    dy: Array
    dz: Array
    inv_dd: Array | None = None


def _rays(o: Array, d: Array) -> tuple[_Rays, bool]:
    # A (3,) origin stays three scalars: XLA then folds it into the per-triangle
    # constants instead of streaming three more arrays through every step.
    shared = o.ndim == 1
    return _Rays(o[..., 0], o[..., 1], o[..., 2], d[:, 0], d[:, 1], d[:, 2]), shared


# --------------------------------------------------------------------------
# Camera rays, one elementwise pass
# --------------------------------------------------------------------------


def pixel_centres(pixel: Array, width: int) -> tuple[Array, Array]:
    """Flat row-major pixel ids ``(N,)`` -> pixel-centre coordinates ``px, py (N,)``.

    ``pixel % width`` and ``pixel // width`` compile to scalar integer
    divisions on XLA:CPU (about 4x slower here than the rest of ray generation
    together). A float multiply by ``1 / width`` gets the row to within one
    (float32 error is far below one row for images up to 32768 wide), and one
    exact integer correction step makes it exact.
    """
    row = jnp.floor((pixel.astype(jnp.float32) + 0.5) * (1.0 / width)).astype(jnp.int32)
    col = pixel - row * width
    row = jnp.where(col < 0, row - 1, jnp.where(col >= width, row + 1, row))
    col = pixel - row * width
    return col.astype(jnp.float32) + 0.5, row.astype(jnp.float32) + 0.5


def primary_rays(camera, px: Array, py: Array) -> tuple[Array, Array]:
    """:func:`jaxrt.camera.primary_rays`, written per component.

    The camera's version builds ``(N, 3)`` local directions, multiplies them
    by the rotation (a matrix product XLA:CPU will not fuse) and normalises
    with a reduction (another fusion boundary). Written out as nine scalar
    multiply-adds and one ``rsqrt`` the whole thing is one pass over the
    pixels. Same rays up to float32 rounding (tests check this).
    """
    R, f = camera.rotation, camera.focal
    lx = px - camera.width / 2
    ly = py - camera.height / 2
    # world = R @ (lx, ly, f)
    dx = R[0, 0] * lx + R[0, 1] * ly + R[0, 2] * f
    dy = R[1, 0] * lx + R[1, 1] * ly + R[1, 2] * f
    dz = R[2, 0] * lx + R[2, 1] * ly + R[2, 2] * f
    inv = jax.lax.rsqrt(dx * dx + dy * dy + dz * dz)
    return camera.position, jnp.stack([dx * inv, dy * inv, dz * inv], axis=-1)


# --------------------------------------------------------------------------
# Per-triangle constants (computed once per triangle, outside the ray loop)
# --------------------------------------------------------------------------
#
# Each method turns the triangle table into a (T, K) float32 table of the
# numbers its per-ray test needs; with a shared ray origin the origin is
# folded in here too, so those numbers are constants of the loop step.


def _triangle_frame(v: Array):
    """Rows of ``inv([e1, e2, n])`` and the frame origin ``v0`` (the inverse method).

    Report §1 solves ``[-d, e1, e2] (t, u, v) = o - v0`` once per ray and
    triangle. The same unknowns come out of a change of frame that does not
    involve the ray: write points in the basis ``e1, e2, n`` (``n = e1 x e2``)
    anchored at ``v0``. There the triangle is ``u, v >= 0, u + v <= 1`` on the
    plane ``w = 0``, and the ray ``o' + t d'`` meets that plane at
    ``t = -o'_w / d'_w``, with ``u = o'_u + t d'_u`` and ``v = o'_v + t d'_v``:
    exactly the ``(t, u, v)`` of the report's system, which has one solution.
    The matrix ``[e1, e2, n]`` belongs to the triangle alone, so its inverse
    is computed once per triangle instead of once per ray and triangle, and
    the per-ray test is three dot products, one division and two FMAs
    (Woop, Benthin and Wald 2004's unit-triangle test; Baldwin and Weber,
    JCGT 2016, call it the precomputed transformation).

    Its rows are the adjugate over the determinant ``e1 . (e2 x n) = |n|^2``:
    ``(e2 x n, n x e1, n) / |n|^2``.
    """
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    n = jnp.cross(e1, e2)
    inv_det = 1.0 / jnp.sum(n * n, axis=-1, keepdims=True)
    return jnp.cross(e2, n) * inv_det, jnp.cross(n, e1) * inv_det, n * inv_det, v0


def _inverse_table(v: Array, origin: Array | None) -> Array:
    r0, r1, r2, v0 = _triangle_frame(v)
    if origin is None:
        return jnp.concatenate([r0, r1, r2, v0], axis=-1)
    # A shared origin in each triangle's frame: o'_u, o'_v and -o'_w, the
    # numerator of t. Subtract v0 first: the affine form r . o - r . v0
    # cancels badly when the triangle is small and far from the world origin.
    s = origin - v0
    ou, ov, ow = (jnp.sum(r * s, axis=-1) for r in (r0, r1, r2))
    return jnp.concatenate([r0, r1, r2, jnp.stack([ou, ov, -ow], axis=-1)], axis=-1)


def _mt_table(v: Array, origin: Array | None) -> Array:
    v0, v1, v2 = v[:, 0], v[:, 1], v[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    if origin is None:
        return jnp.concatenate([v0, e1, e2], axis=-1)
    # Möller-Trumbore with a shared origin. With s = o - v0 fixed, each of its
    # scalar triple products is linear in d:
    #   det   = e1 . (d x e2) = d . (e2 x e1)
    #   u det = s  . (d x e2) = d . (e2 x s)
    #   v det = d  . (s x e1) = d . q
    #   t det = e2 . q        (no d at all)
    # so the three vectors and t's numerator are per-triangle constants and
    # the per-ray work is three dot products and one division, like the
    # precomputed inverse.
    s = origin - v0
    q = jnp.cross(s, e1)
    return jnp.concatenate(
        [jnp.cross(e2, e1), jnp.cross(e2, s), q, jnp.sum(e2 * q, axis=-1, keepdims=True)], axis=-1
    )


#: Barycentric slack of the edge test. Neighbouring triangles compute ``u, v``
#: in different frames, so a ray through a shared edge can round to "outside"
#: in both and leave a crack (camera rays of a square image run exactly along
#: the Cornell box's diagonals). 2**-17 of an edge (about 1e-5 world units in
#: the unit box, a pixel is about 1e-2 there) closes those cracks.
EDGE_EPS = 2.0**-17


def _inside(u, v):
    return (u >= -EDGE_EPS) & (v >= -EDGE_EPS) & (u + v <= 1 + EDGE_EPS)


def _dot(a, bx, by, bz):
    """``a . b`` with ``a`` three scalars and ``b`` three ray arrays (one mul, two FMAs)."""
    return a[0] * bx + a[1] * by + a[2] * bz


# Per-ray triangle tests: (table row, rays, shared) -> (t, inside) where
# ``inside`` is the edge test (and t's sign test is left to the caller).


def _inverse_test(row, r: _Rays, shared: bool):
    du, dv, dw = (_dot(row[k : k + 3], r.dx, r.dy, r.dz) for k in (0, 3, 6))
    if shared:
        ou, ov, nw = row[9], row[10], row[11]
    else:
        sx, sy, sz = r.ox - row[9], r.oy - row[10], r.oz - row[11]  # o - v0
        ou, ov, ow = (_dot(row[k : k + 3], sx, sy, sz) for k in (0, 3, 6))
        nw = -ow
    t = nw / dw
    u = ou + t * du
    v = ov + t * dv
    return t, _inside(u, v)


def _mt_test(row, r: _Rays, shared: bool):
    if shared:
        det = _dot(row[0:3], r.dx, r.dy, r.dz)
        inv = 1.0 / det
        u = _dot(row[3:6], r.dx, r.dy, r.dz) * inv
        v = _dot(row[6:9], r.dx, r.dy, r.dz) * inv
        return row[9] * inv, _inside(u, v)
    v0, e1, e2 = row[0:3], row[3:6], row[6:9]
    sx, sy, sz = r.ox - v0[0], r.oy - v0[1], r.oz - v0[2]
    # p = d x e2, det = e1 . p
    px = r.dy * e2[2] - r.dz * e2[1]
    py = r.dz * e2[0] - r.dx * e2[2]
    pz = r.dx * e2[1] - r.dy * e2[0]
    det = e1[0] * px + e1[1] * py + e1[2] * pz
    inv = 1.0 / det
    u = (sx * px + sy * py + sz * pz) * inv
    # q = s x e1
    qx = sy * e1[2] - sz * e1[1]
    qy = sz * e1[0] - sx * e1[2]
    qz = sx * e1[1] - sy * e1[0]
    v = (r.dx * qx + r.dy * qy + r.dz * qz) * inv
    t = (e2[0] * qx + e2[1] * qy + e2[2] * qz) * inv
    return t, _inside(u, v)


_TABLES = {"inverse": _inverse_table, "moller-trumbore": _mt_table}
_TESTS = {"inverse": _inverse_test, "moller-trumbore": _mt_test}


# --------------------------------------------------------------------------
# Spheres
# --------------------------------------------------------------------------


def _sphere_table(spheres, origin: Array | None) -> Array:
    c, rad = spheres.center, spheres.radius[:, None]
    # With a shared origin the table holds o - c instead of c.
    return jnp.concatenate([c if origin is None else origin - c, rad * rad], axis=-1)


def _sphere_test(row, r: _Rays, shared: bool):
    """:func:`jaxrt.geometry.intersect_sphere`'s numbers, arranged to fuse.

    The same stable form: the discriminant from the centre's distance to the
    ray's line (no cancellation for far origins), ``c`` from the same rounded
    ``h``, roots as ``c / q`` and ``q / a``. Two changes of arrangement, both
    because XLA:CPU splits a division or square root with several users into
    a fusion of its own (a stored array and one more pass over the rays, per
    sphere): ``1 / a`` comes precomputed per ray (``r.inv_dd``), so ``b / a``
    and ``q / a`` are products; and the nearest positive root is chosen from
    the signs of ``b`` and ``c`` rather than by comparing both roots, so
    ``c / q`` has one user. With ``q = -(b + sign(b) sqrt(disc))``, ``b < 0``
    (centre ahead) makes ``c / q`` the near root and ``q / a`` the far one,
    ``b >= 0`` the reverse; the near root is positive only when ``c > 0``
    (origin outside). So: ``q / a`` if ``b < 0`` and ``c <= 0``, else ``c / q``
    (negative or zero when the sphere is behind: the caller's ``t > 0``
    drops it). Returns ``(t, disc >= 0)``.
    """
    if shared:
        ocx, ocy, ocz = row[0], row[1], row[2]
    else:
        ocx, ocy, ocz = r.ox - row[0], r.oy - row[1], r.oz - row[2]
    r2 = row[3]
    b = ocx * r.dx + ocy * r.dy + ocz * r.dz
    k = b * r.inv_dd
    px, py, pz = ocx - k * r.dx, ocy - k * r.dy, ocz - k * r.dz
    h = r2 - (px * px + py * py + pz * pz)
    c = b * k - h
    a = r.dx * r.dx + r.dy * r.dy + r.dz * r.dz
    q = -(b + jnp.where(b >= 0, 1.0, -1.0) * jnp.sqrt(jnp.maximum(a * h, 0.0)))  # sqrt(disc)
    far_ahead = (b < 0) & (c <= 0)  # inside, or on, the sphere with its centre ahead
    t = jnp.where(far_ahead, q * r.inv_dd, c / jnp.where(q == 0, 1.0, q))
    return t, h >= 0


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


def _loop(test: Callable, table: Array, first_id: int, group: int, r: _Rays, shared: bool,
          carry, update):
    """Fold ``update(carry, t, hit, prim)`` over every row of ``table``, ``group`` rows per step."""
    count = table.shape[0]
    group, n_groups = _groups(count, group)
    table = _pad(table, group * n_groups)

    def step(g, carry):
        for i in range(group):  # unrolled: a few primitives per pass over the rays
            j = g * group + i
            row = jax.lax.dynamic_index_in_dim(table, j, keepdims=False)
            t, inside = test(row, r, shared)
            hit = inside & (t > 0)
            carry = update(carry, t, hit, first_id + jnp.minimum(j, count - 1))
        return carry

    return jax.lax.fori_loop(0, n_groups, step, carry)


# --------------------------------------------------------------------------
# The intersector
# --------------------------------------------------------------------------


class FastIntersector:
    """Closest hit and shadow queries over a scene, batched for XLA's CPU backend.

    Answers what :class:`jaxrt.trace.PlainIntersector` answers, for triangle
    ``method`` ``"inverse"`` (report §1, as a precomputed per-triangle inverse)
    or ``"moller-trumbore"`` (§6); spheres use the stable form of
    :func:`jaxrt.geometry.intersect_sphere`.

    Differences from the plain kernel, all far below a pixel: ``t`` is up to
    ``2**-(23 - k)`` relative short when packed (``k`` id bits, see
    :func:`_pack`) and ties closer than that go to the lower primitive id; the
    edge test has a slack of ``EDGE_EPS``; a ray parallel to a triangle misses
    it because the division gives a non-finite ``t``, rather than by the plain
    kernel's ``PARALLEL_COS`` threshold.

    Args:
      method: triangle test.
      group: triangles tested per loop step (unrolled in the step).
      sphere_group: the same for spheres.
      pack: carry ``t`` and the id in one int32 (when the scene has at most
        ``2**MAX_ID_BITS`` primitives); ``False`` carries them separately,
        exact ``t`` at the cost of a second carried array.
    """

    name = "fast"

    def __init__(self, method: str = "moller-trumbore", *, group: int = 10, sphere_group: int = 4,
                 pack: bool = True):
        if method not in _TESTS:
            raise ValueError(
                f"method: unknown triangle method {method!r}; use one of {', '.join(_TESTS)}"
            )
        self.method = method
        self.group = group
        self.sphere_group = sphere_group
        self.pack = pack

    def _passes(self, scene, o: Array, d: Array):
        """``(scope, test, table, first id, group)`` per primitive kind, and the rays."""
        r, shared = _rays(o, d)
        origin = o if shared else None
        passes = []
        if scene.triangles.count:
            table = _TABLES[self.method](scene.triangles.vertices, origin)
            passes.append(("triangle_test", _TESTS[self.method], table, 0, self.group))
        if scene.has_spheres:  # static: a scene without spheres traces no sphere code
            table = _sphere_table(scene.spheres, origin)
            first = scene.triangles.count
            passes.append(("sphere_test", _sphere_test, table, first, self.sphere_group))
            r = r._replace(inv_dd=1.0 / (r.dx * r.dx + r.dy * r.dy + r.dz * r.dz))
        return passes, r, shared

    def closest(self, scene, o: Array, d: Array) -> geometry.Hit:
        passes, r, shared = self._passes(scene, o, d)
        k = _id_bits(scene.triangles.count + scene.spheres.count)
        packed = self.pack and k <= MAX_ID_BITS
        if packed:
            mask = (1 << k) - 1

            def update(best, t, hit, prim):
                return jnp.minimum(best, _pack(jnp.where(hit, t, jnp.inf), prim, mask))

            carry = jnp.full(d.shape[:1], _MISS, jnp.int32)
        else:

            def update(best, t, hit, prim):
                closer = hit & (t < best[0])  # strict: a tie keeps the lower id, like argmin
                return jnp.where(closer, t, best[0]), jnp.where(closer, prim, best[1])

            n = d.shape[0]
            carry = (jnp.full(n, jnp.inf, jnp.float32), jnp.full(n, -1, jnp.int32))
        for scope, test, table, first, group in passes:
            with jax.named_scope(scope):
                carry = _loop(test, table, first, group, r, shared, carry, update)
        return _unpack(carry, mask) if packed else geometry.Hit(*carry)

    def occluded(self, scene, o: Array, d: Array, t_max: Array) -> Array:
        passes, r, shared = self._passes(scene, o, d)

        def update(blocked, t, hit, prim):
            return blocked | (hit & (t < t_max))

        blocked = jnp.zeros(d.shape[:1], bool)
        for scope, test, table, first, group in passes:
            with jax.named_scope(scope):
                blocked = _loop(test, table, first, group, r, shared, blocked, update)
        return blocked


def make(method: str, **options) -> FastIntersector:
    """The fast intersector for triangle ``method`` (what ``Settings(kernel="fast")`` uses).

    ``options`` are :class:`FastIntersector`'s tuning knobs (benchmarks sweep them).
    """
    return FastIntersector(method, **options)
