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
from ._compact import compact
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


def _rays(o: Array, d) -> tuple[_Rays, bool]:
    # A (3,) origin stays three scalars: XLA then folds it into the per-triangle
    # constants instead of streaming three more arrays through every step.
    # ``d`` is ``(N, 3)`` or already three ``(N,)`` components (see
    # :func:`primary_ray_components`).
    # ``o`` may also be three ``(N,)`` components (the bounce loop's rays).
    dx, dy, dz = d if isinstance(d, (tuple, list)) else (d[:, 0], d[:, 1], d[:, 2])
    if isinstance(o, (tuple, list)):
        return _Rays(o[0], o[1], o[2], dx, dy, dz), False
    shared = o.ndim == 1
    return _Rays(o[..., 0], o[..., 1], o[..., 2], dx, dy, dz), shared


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


def primary_ray_components(camera, px: Array, py: Array) -> tuple[Array, tuple[Array, Array, Array]]:
    """:func:`jaxrt.camera.primary_rays`, written per component: ``o (3,)``, ``(dx, dy, dz)``.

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
    return camera.position, (dx * inv, dy * inv, dz * inv)


def primary_rays(camera, px: Array, py: Array) -> tuple[Array, Array]:
    """:func:`primary_ray_components` with the directions stacked to ``(N, 3)``."""
    o, d = primary_ray_components(camera, px, py)
    return o, jnp.stack(d, axis=-1)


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
          carry, update, keep: Array | None = None):
    """Fold ``update(carry, t, hit, prim)`` over every row of ``table``, ``group`` rows per step.

    ``keep (count,)`` bool, if given, names the rows that may matter: only
    those are visited (in increasing order, so ties resolve as without it),
    in a loop whose trip count is their number.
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
        for i in range(group):  # unrolled: a few primitives per pass over the rays
            row_index, prim = row_and_id(g * group + i)
            row = jax.lax.dynamic_index_in_dim(table, row_index, keepdims=False)
            t, inside = test(row, r, shared)
            hit = inside & (t > 0)
            carry = update(carry, t, hit, first_id + prim)
        return carry

    return jax.lax.fori_loop(0, n_groups, step, carry)


# --------------------------------------------------------------------------
# Culling: which triangles can a batch of rays meet at all
# --------------------------------------------------------------------------
#
# The loops above test every ray against every triangle. Two cheap,
# conservative tests take triangles out of a loop when no ray of it can hit
# them; the hits that remain are the same, so the image is too.
#
# * Camera rays of a chunk: the chunk's pixel rows span [y_lo, y_hi]; a
#   triangle wholly in front of the camera projects to the screen as the
#   triangle of its projected vertices, so one whose projected rows miss the
#   span (grown by a pixel and by the edge slack) meets none of the chunk's
#   rays. A triangle reaching behind the camera's plane is always kept.
# * Shadow segments from the light L to camera-ray hits: a segment between
#   two points strictly on one side of a triangle's plane cannot cross it.
#   When L and the camera are strictly on one side and every vertex of the
#   scene (and every sphere's box) is on that side or on the plane, every
#   surface point is too, and a hit is pushed off its surface toward the
#   camera's side (shading.spawn), so every segment end is on the light's
#   side: the triangle blocks nothing. Those are the walls of a room lit and
#   seen from inside. (The camera matters: seen from outside, a closed box
#   lit from inside has its outer faces in shadow, and a hit on one is pushed
#   outward, across the plane.) The one approximation: a hit within the
#   spawn offset (2**-13 relative) of such a plane, on a surface meeting it
#   at an angle, is pushed by up to that offset along its own normal, so
#   along the contact line its segment might have crossed the plane inside
#   the triangle; at that distance the answer is one of rounding either way.
#   The bounce loop does not cull: for a room lit and seen from inside its
#   shadow rays could be, but on fig. 29 that was no faster
#   (docs/performance.md).

#: Relative tolerance of the plane test (of the largest coordinate): far above
#: float32 rounding of a signed distance, far below ``shading.SPAWN_EPS``.
PLANE_TOL = 2.0**-18


def camera_keep(scene, camera, y_lo: Array, y_hi: Array) -> Array:
    """``(T,)`` bool: triangles a camera ray through image rows ``[y_lo, y_hi]`` may hit."""
    v = scene.triangles.vertices
    # Camera rays are R (x - W/2, y - H/2, f): a point's image row follows from R^-1 (v - C)
    # (R^T for the cameras jaxrt builds; the inverse keeps any invertible R right).
    local = jnp.einsum("ij,tkj->tki", jnp.linalg.inv(camera.rotation), v - camera.position)
    a, b, c = local[..., 0], local[..., 1], local[..., 2]
    size = jnp.max(jnp.abs(local), axis=(1, 2))
    front = jnp.all(c > 2.0**-10 * size[:, None], axis=1)
    sy = camera.height / 2 + camera.focal * b / jnp.where(front[:, None], c, 1.0)
    lo, hi = jnp.min(sy, axis=1), jnp.max(sy, axis=1)
    margin = 1.0 + 2.0**-10 * (hi - lo)
    return ~front | ((lo - margin <= y_hi) & (hi + margin >= y_lo))


def shadow_keep(scene, light: Array, viewer: Array) -> Array:
    """``(T,)`` bool: triangles that may block a shadow segment from ``light`` to the hit of a
    ray from ``viewer`` (the camera's position)."""
    v = scene.triangles.vertices
    n = jnp.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    points = v.reshape(-1, 3)
    if scene.has_spheres:
        sph = scene.spheres
        corners = jnp.asarray([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], jnp.float32)
        points = jnp.concatenate([points, (sph.center[:, None] + sph.radius[:, None, None] * corners).reshape(-1, 3)])
    scale = jnp.maximum(jnp.max(jnp.abs(points)), jnp.maximum(jnp.max(jnp.abs(light)), jnp.max(jnp.abs(viewer))))
    tol = PLANE_TOL * scale * jnp.sqrt(jnp.sum(n * n, axis=1))  # distances below are |n| times too big
    side_l = jnp.sum(n * (light - v[:, 0]), axis=1)
    side_c = jnp.sum(n * (viewer - v[:, 0]), axis=1)
    side_p = (points[None] - v[:, None, 0]) @ n[:, :, None]  # (T, V, 1)
    s = jnp.sign(side_l)
    same = (jnp.abs(side_l) > tol) & (s * side_c > tol) & jnp.all(s[:, None] * side_p[..., 0] >= -tol[:, None], axis=1)
    return ~same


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

    def closest(self, scene, o: Array, d: Array, keep: Array | None = None) -> geometry.Hit:
        passes, r, shared = self._passes(scene, o, d)
        k = _id_bits(scene.triangles.count + scene.spheres.count)
        packed = self.pack and k <= MAX_ID_BITS
        if packed:
            mask = (1 << k) - 1

            def update(best, t, hit, prim):
                return jnp.minimum(best, _pack(jnp.where(hit, t, jnp.inf), prim, mask))

            carry = jnp.full(r.dx.shape, _MISS, jnp.int32)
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

    def occluded(self, scene, o: Array, d: Array, t_max: Array, keep: Array | None = None) -> Array:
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
        rounding. See the notes above :data:`CULL_MARGIN` for how.
        """
        if candidates is None:
            candidates = self.rect_candidates(scene, o, rect)
        return _rect_occlusion(scene, o, rect, u, v, candidates)

    def rect_candidates(self, scene, o: Array, rect) -> Array:
        """``(W, N)`` uint32 words, bit ``k % 32`` of word ``k // 32`` for primitive ``k``
        (triangles, then spheres): may it block a segment from ``o[i]`` to the
        parallelogram ``rect``? One that may not blocks none of them (see the
        notes above :data:`CULL_MARGIN`); points with no candidates (all words
        0) need no shadow rays."""
        return _rect_candidates(scene, o, rect)


# --------------------------------------------------------------------------
# Shadow segments to an area light, bundled per shaded point
# --------------------------------------------------------------------------
#
# The L segments of a shaded point share its origin, and their ends lie on one
# plane, at q(u, v) = corner + u edge_u + v edge_v. Written as signs of volumes,
# the segment/triangle test is four linear functions of the end point (the end
# is inside the cone from o over the triangle, and beyond the triangle's
# plane), so for one point and one triangle it is four c0 + c_u u + c_v v with
# twelve numbers computed once per (point, triangle). The loop then costs
# eight multiply-adds and four compares per ray and triangle (no cross
# product, no division) and reads two arrays, u and v.
#
# In detail, with a, b, c = v0 - o, v1 - o, v2 - o, n = (v1 - v0) x (v2 - v0),
# D = a . n and s = sign(D), the end's offset q = end - o is
# alpha a + beta b + gamma c with alpha |D| = s q . (b x c) (and cyclically):
# the ray from o through the end meets the triangle's plane at
# t = 1 / (alpha + beta + gamma), in the point with barycentrics
# (alpha, beta, gamma) / (alpha + beta + gamma). So the segment is blocked
# when s n . (end - v0) > 0 (the end is past the plane, t < 1, which also
# gives t > 0) and each of alpha, beta, gamma is at least -EDGE_EPS times their
# sum: s q . (b x c + EDGE_EPS n) >= 0 and cyclically, the edge slack of the
# kernels above. A point on a triangle's plane (D = 0) is not blocked by it.
#
# Culling, per point and exact: a primitive is a *candidate* for a point when
# it may block one of its segments: its box (a triangle's grown by the edge
# slack, plus CULL_MARGIN) meets the box of the point and the light, and (for
# a triangle) each of the four functions is non-negative somewhere on the
# light (its largest value over the rectangle's corners, plus a rounding
# allowance). A primitive that is not a candidate is made to miss the point's
# rays (its plane function is set to -1), so a point's answer depends on the
# point alone, never on which points share its batch. A batch loops only over
# the union of its points' candidates: in a room lit through its ceiling the
# walls, floor and ceiling are never candidates (every shaded point sits
# SPAWN_EPS inside the room), and most points have none at all (lights.py
# puts those together, so most batches trace nothing).
#
# Everything runs on one-dimensional per-point arrays with scalar
# per-primitive constants, or (P, L) arrays with the rays of a point minor:
# a per-point number is then a constant of the inner loop. (Broadcast along
# the minor axis instead, XLA:CPU's loops were 3-20x slower.) The per-point
# numbers of a batch's next primitives are computed one loop step ahead and
# carried, so XLA stores them instead of recomputing them for every ray.

#: Relative margin (of the largest coordinate involved) by which a primitive's
#: box is grown before it stops being a candidate: far above float32 rounding
#: (2**-23), far below ``shading.SPAWN_EPS`` (2**-13), so a surface is no
#: candidate for the points offset from it.
CULL_MARGIN = 2.0**-17

#: Rounding allowance of the candidate test's linear functions, relative to
#: the sum of their coefficients' magnitudes (their float32 evaluation errs by
#: a few 2**-24 of that).
_CANDIDATE_TOL = 2.0**-20

#: Primitives per loop step: in the candidate pass (4: 8 compiled 0.6 s
#: longer and ran 1.3x slower, 2 ran 1.4x slower), and in a batch's loop
#: (where few primitives are left).
_CANDIDATE_GROUP = 4
_RECT_GROUP = 2


def _triangle_box(v: Array) -> tuple[Array, Array]:
    """``(lo, hi) (T, 3)``: the box of each triangle grown by twice the edge slack."""
    v0, e1, e2 = v[:, 0], v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    s = 2 * EDGE_EPS
    corners = jnp.stack([v0 - s * (e1 + e2), v0 + (1 + 2 * s) * e1 - s * e2, v0 - s * e1 + (1 + 2 * s) * e2], 1)
    return jnp.min(corners, 1), jnp.max(corners, 1)


def _rect_tables(scene, rect):
    """Per-primitive constants ``(T, 21)`` and ``(S, 10)``: vertices, normal, the
    plane function's coefficients and the grown box; centre, radius^2, box."""
    corner, eu, ev = rect
    out = []
    if scene.triangles.count:
        vt = scene.triangles.vertices
        n = jnp.cross(vt[:, 1] - vt[:, 0], vt[:, 2] - vt[:, 0])
        h = jnp.stack([jnp.sum(n * (corner - vt[:, 0]), -1), n @ eu, n @ ev], -1)
        lo, hi = _triangle_box(vt)
        out.append(jnp.concatenate([vt.reshape(-1, 9), n, h, lo, hi], -1))
    else:
        out.append(None)
    if scene.has_spheres:
        sph = scene.spheres
        r = sph.radius[:, None]
        out.append(jnp.concatenate([sph.center, r * r, sph.center - r, sph.center + r], -1))
    else:
        out.append(None)
    return out


def _point_box(o, rect):
    """The box of each point and the parallelogram: ``lo, hi``, three ``(P,)`` each."""
    corner, eu, ev = rect
    pts = jnp.stack([corner, corner + eu, corner + ev, corner + eu + ev])
    lo, hi = jnp.min(pts, 0), jnp.max(pts, 0)
    return [jnp.minimum(o[:, k], lo[k]) for k in range(3)], [jnp.maximum(o[:, k], hi[k]) for k in range(3)]


def _meets(row_lo, row_hi, row_scale, point_scale, lo, hi):
    """Does the primitive box (three scalars each) meet the point boxes, grown by CULL_MARGIN?

    ``row_scale``: the largest ``|coordinate|`` of the primitive's box;
    ``point_scale (P,)``: the same of each point's box (:func:`_point_box`).
    """
    m = CULL_MARGIN * jnp.maximum(row_scale, point_scale)
    ok = True
    for k in range(3):
        ok = ok & (row_lo[k] - m <= hi[k]) & (row_hi[k] + m >= lo[k])
    return ok


def _cross(p, q):
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])


def _dot_c(p, q):
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _triangle_functions(row, o, rect):
    """The four linear functions of one triangle (a ``(21,)`` row of :func:`_rect_tables`)
    for points ``o (P, 3)``: twelve ``(P,)`` arrays ``c0, c_u, c_v`` per function."""
    corner, eu, ev = rect
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    a = (row[0] - ox, row[1] - oy, row[2] - oz)
    b = (row[3] - ox, row[4] - oy, row[5] - oz)
    c = (row[6] - ox, row[7] - oy, row[8] - oz)
    n = (row[9], row[10], row[11])
    s = jnp.sign(_dot_c(a, n))
    q0 = (corner[0] - ox, corner[1] - oy, corner[2] - oz)
    out = []
    for y in (_cross(b, c), _cross(c, a), _cross(a, b)):
        y = tuple(y[k] + EDGE_EPS * n[k] for k in range(3))
        out += [s * _dot_c(y, q0), s * _dot_c(y, eu), s * _dot_c(y, ev)]
    out += [s * row[12], s * row[13], s * row[14]]  # s n . (q - v0): from v0, no cancellation against D
    return out


def _sphere_functions(row, o, rect):
    """``oc . d`` as ``c0, c_u, c_v`` and ``|oc|^2 - r^2`` for one sphere row: four ``(P,)``."""
    corner, eu, ev = rect
    oc = (o[:, 0] - row[0], o[:, 1] - row[1], o[:, 2] - row[2])
    q0 = (corner[0] - o[:, 0], corner[1] - o[:, 1], corner[2] - o[:, 2])
    return [_dot_c(oc, q0), _dot_c(oc, eu), _dot_c(oc, ev), _dot_c(oc, oc) - row[3]]


def _rect_candidates(scene, o, rect):
    tri, sph = _rect_tables(scene, rect)
    lo, hi = _point_box(o, rect)
    # The largest |coordinate| of each point's box (and below, of each
    # primitive's), once instead of in every loop step.
    point_scale = jnp.maximum(jnp.maximum(jnp.maximum(jnp.abs(lo[0]), jnp.abs(lo[1])), jnp.abs(lo[2])),
                              jnp.maximum(jnp.maximum(jnp.abs(hi[0]), jnp.abs(hi[1])), jnp.abs(hi[2])))
    tests = []
    if tri is not None:
        def may(row, scale):
            f = _triangle_functions(row, o, rect)
            ok = _meets(row[15:18], row[18:21], scale, point_scale, lo, hi)
            for k in range(4):
                c0, cu, cv = f[3 * k : 3 * k + 3]
                top = c0 + jnp.maximum(cu, 0.0) + jnp.maximum(cv, 0.0)  # largest value on the rectangle
                top = top + _CANDIDATE_TOL * (jnp.abs(c0) + jnp.abs(cu) + jnp.abs(cv))
                ok = ok & ((top >= 0) if k < 3 else (top > 0))
            return ok

        tests.append((may, tri, jnp.max(jnp.abs(tri[:, 15:21]), -1)))  # with each box's scale
    if sph is not None:
        tests.append((lambda row, scale: _meets(row[4:7], row[7:10], scale, point_scale, lo, hi), sph,
                      jnp.max(jnp.abs(sph[:, 4:10]), -1)))
    # Bit k % 32 of word k // 32 for primitive k, triangles first. Each loop
    # step tests _CANDIDATE_GROUP primitives whose bits lie in one word (the
    # groups are aligned to global indices, so a group of spheres may start
    # among the last triangles, which it masks out), packs their answers into
    # one uint32 and ORs it into that word: the group's tests feed one
    # update, so XLA compiles (and runs) them once, not once per word.
    n_prims = scene.triangles.count + scene.spheres.count
    G = _CANDIDATE_GROUP
    assert 32 % G == 0, "a group's bits must lie in one word"
    words = jnp.zeros((-(-n_prims // 32),) + o.shape[:1], jnp.uint32)
    first = 0
    for fn, table, scales in tests:
        count = table.shape[0]
        base = first // G * G  # global index of the first group's first primitive
        n_groups = -(-(first + count - base) // G)
        # Rows of global indices base .. base + n_groups * G - 1 (repeats outside
        # this kind's range, masked below), read a group at a time.
        front, back = first - base, n_groups * G - (first - base) - count
        table, scales = (jnp.concatenate([jnp.repeat(a[:1], front, 0), a, jnp.repeat(a[-1:], back, 0)])
                         for a in (table, scales))

        def step(g, words, fn=fn, table=table, scales=scales, count=count, first=first, base=base):
            k0 = base + g * G
            rows = jax.lax.dynamic_slice_in_dim(table, g * G, G)
            row_scales = jax.lax.dynamic_slice_in_dim(scales, g * G, G)
            packed = jnp.zeros(o.shape[:1], jnp.uint32)
            for i in range(G):
                j = k0 + i - first  # index into this kind's table
                ok = fn(rows[i], row_scales[i]) & (j >= 0) & (j < count)
                packed = packed | (ok.astype(jnp.uint32) << i)
            w = k0 // 32
            word = jax.lax.dynamic_index_in_dim(words, w, keepdims=False)
            word = word | (packed << (k0 % 32).astype(jnp.uint32))
            return jax.lax.dynamic_update_index_in_dim(words, word, w, 0)

        words = jax.lax.fori_loop(0, n_groups, step, words)
        first += count
    return words


def _bit(words, j):
    """Bit ``j`` (traced) of candidate words ``(W, ...)``: bool ``(...)``."""
    word = jax.lax.dynamic_index_in_dim(words, j // 32, keepdims=False)
    return ((word >> (j % 32).astype(jnp.uint32)) & 1) == 1


def _rect_occlusion(scene, o, rect, u, v, candidates):
    corner, eu, ev = rect
    P, L = u.shape
    tri, sph = _rect_tables(scene, rect)
    union = jax.lax.reduce(candidates, jnp.uint32(0), jax.lax.bitwise_or, (1,))  # (W,): the batch's
    K = scene.triangles.count + scene.spheres.count
    # Bit k of the union for every primitive k at once (one gather: a Python
    # loop over the primitives compiled one small kernel each).
    k = jnp.arange(K, dtype=jnp.int32)
    keep = ((union[k // 32] >> (k % 32).astype(jnp.uint32)) & 1) == 1  # (K,)
    blocked = jnp.zeros((P, L), bool)
    T = scene.triangles.count
    if tri is not None:
        def rows(j):  # the gated functions of triangle j: (12, P, 1)
            f = _triangle_functions(jax.lax.dynamic_index_in_dim(tri, j, keepdims=False), o, rect)
            own = _bit(candidates, j)
            f[9] = jnp.where(own, f[9], -1.0)  # not a candidate: never past its plane
            return jnp.stack(f)[..., None]

        with jax.named_scope("triangle_test"):
            blocked = _culled_loop(_rect_triangle_test, rows, T, keep[:T], (u, v), blocked)
    if sph is not None:
        q0 = corner - o
        # |d|^2 = |q0 + u eu + v ev|^2 per ray, d = end - o.
        dd = (_dot3(q0, q0)[:, None] + u * (2 * _dot3(q0, eu))[:, None] + v * (2 * _dot3(q0, ev))[:, None]
              + jnp.dot(eu, eu) * u * u + 2 * jnp.dot(eu, ev) * u * v + jnp.dot(ev, ev) * v * v)

        def sphere_rows(j):
            f = _sphere_functions(jax.lax.dynamic_index_in_dim(sph, j, keepdims=False), o, rect)
            own = _bit(candidates, T + j)
            # Not a candidate: b = 0, c = 1, no real root.
            f = [jnp.where(own, x, miss) for x, miss in zip(f, (0.0, 0.0, 0.0, 1.0))]
            return jnp.stack(f)[..., None]

        with jax.named_scope("sphere_test"):
            blocked = _culled_loop(_rect_sphere_test, sphere_rows, sph.shape[0], keep[T:], (u, v, dd), blocked)
    return blocked


def _dot3(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _rect_triangle_test(row, rays):
    u, v = rays
    f = [row[k] + u * row[k + 1] + v * row[k + 2] for k in (0, 3, 6, 9)]
    return (f[0] >= 0) & (f[1] >= 0) & (f[2] >= 0) & (f[3] > 0)


def _rect_sphere_test(row, rays):
    """A root of ``|d|^2 t^2 + 2 b t + c`` in ``(0, 1)``, ``b = oc . d``, ``c = |oc|^2 - r^2``."""
    u, v, dd = rays
    b = row[0] + u * row[1] + v * row[2]
    c = row[3]
    disc = b * b - dd * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    near, far = -b - sq, -b + sq  # the roots times |d|^2 > 0
    return (disc >= 0) & (((near > 0) & (near < dd)) | ((far > 0) & (far < dd)))


def _culled_loop(test: Callable, rows: Callable, count: int, keep: Array, rays, blocked):
    """``blocked | test(rows(j), rays)`` over the primitives ``j`` where ``keep``,
    ``_RECT_GROUP`` per step, as many steps as needed (none when nothing is kept).

    ``rows(j)`` (per-point numbers of primitive ``j``) is computed for the
    step's group at once (``vmap``) and stored before the test reads it (an
    ``optimization_barrier``): fused into the test, the same computation would
    be repeated for every ray. (Carrying the next group's rows from step to
    step stores them too, but compiles the rows twice: once before the loop.)
    """
    group = _RECT_GROUP
    n_groups = -(-count // group)
    order = jnp.nonzero(keep, size=count, fill_value=0)[0]
    n_keep = jnp.sum(keep)
    # Kept primitives first, padded with the first kept one (a repeat gives
    # the same answer again).
    order = jnp.where(jnp.arange(count) < n_keep, order, order[0])
    order = jnp.concatenate([order, jnp.full((group * n_groups - count,), order[0])])

    def step(g, blocked):
        current = jax.vmap(rows)(jax.lax.dynamic_slice_in_dim(order, g * group, group))
        current = jax.lax.optimization_barrier(current)
        for i in range(group):
            blocked = blocked | test(current[i], rays)
        return blocked

    steps = (n_keep + group - 1) // group
    return jax.lax.fori_loop(0, steps, step, blocked)


def make(method: str, **options) -> FastIntersector:
    """The fast intersector for triangle ``method`` (what ``Settings(kernel="fast")`` uses).

    ``options`` are :class:`FastIntersector`'s tuning knobs (benchmarks sweep them).
    """
    return FastIntersector(method, **options)
