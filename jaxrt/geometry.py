"""Ray/primitive intersection, written for one ray (report §1, §5, §6).

These are the plain, readable versions: each function takes one ray and one
primitive and returns the distance ``t`` along the ray (``+inf`` on a miss),
so ``vmap`` lifts them to many primitives and many rays. The renderer's fast
kernels in :mod:`jaxrt.accel` and :mod:`jaxrt.shapes` compute the same quantities with a different
memory layout and are tested against these.

Rays are ``o + t d``. Directions need not be unit length; ``t`` is in units of
``|d|``. A miss is always ``t = +inf``, never NaN.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._types import Array, Scalar, Vec3


def dot(a: Vec3, b: Vec3) -> Scalar:
    """``a . b`` over the last axis (this module's own: the oracle shares no code with the renderer)."""
    return jnp.sum(a * b, axis=-1)


cross = jnp.cross

INF = float("inf")  # a Python float: importing jaxrt must not start the JAX backend

#: A ray closer than this to parallel (``|cos| <`` value) misses a triangle:
#: relative, so it means the same at every scene scale.
PARALLEL_COS = 1e-7

#: Slack of the barycentric edge test. With exact ``u >= 0, v >= 0, u + v <= 1``
#: in float32, a ray through the shared edge of two triangles can be rejected
#: by both (black pixels on the Cornell box's wall diagonals, seen at 256^2 and
#: 500^2). 2**-17 of an edge closes the crack; a ray then may hit both
#: triangles at the same ``t``, which argmin resolves.
EDGE_EPS = 2.0**-17


class TriangleHit(NamedTuple):
    """``t`` along the ray (``inf`` on a miss) and barycentrics ``u`` (towards v1), ``v`` (towards v2)."""

    t: Scalar
    u: Scalar
    v: Scalar


def _finish(t, u, v, det, area2, t_min) -> TriangleHit:
    # Misses: parallel, outside the edges, or behind the origin. The where()
    # keeps every output finite so no NaN leaks into argmin or gradients.
    hit = (
        (jnp.abs(det) > PARALLEL_COS * area2)
        & (u >= -EDGE_EPS)
        & (v >= -EDGE_EPS)
        & (u + v <= 1 + EDGE_EPS)
        & (t > t_min)
    )
    return TriangleHit(jnp.where(hit, t, INF), jnp.where(hit, u, 0.0), jnp.where(hit, v, 0.0))


def intersect_triangle_inverse(o: Vec3, d: Vec3, v0: Vec3, v1: Vec3, v2: Vec3, t_min=0.0) -> TriangleHit:
    """Report §1: solve ``[-d, e1, e2] (t, u, v)^T = o - v0`` with the explicit inverse.

    The inverse is the adjugate over the determinant: for a matrix with columns
    ``a0, a1, a2`` its rows are ``a1 x a2``, ``a2 x a0``, ``a0 x a1`` divided by
    ``det = a0 . (a1 x a2)``, which is what ``glm::inverse`` computes.
    """
    e1, e2 = v1 - v0, v2 - v0
    a0, a1, a2 = -d, e1, e2
    r0, r1, r2 = cross(a1, a2), cross(a2, a0), cross(a0, a1)
    det = dot(a0, r0)
    area2 = jnp.sqrt(dot(r0, r0)) * jnp.sqrt(dot(d, d))
    safe = jnp.where(det == 0, 1.0, det)
    b = o - v0
    return _finish(dot(r0, b) / safe, dot(r1, b) / safe, dot(r2, b) / safe, det, area2, t_min)


def intersect_triangle_moller_trumbore(o: Vec3, d: Vec3, v0: Vec3, v1: Vec3, v2: Vec3, t_min=0.0) -> TriangleHit:
    """Report §6: Möller and Trumbore (1997), the same ``(t, u, v)`` with two cross products."""
    e1, e2 = v1 - v0, v2 - v0
    p = cross(d, e2)
    det = dot(e1, p)
    n = cross(e1, e2)
    area2 = jnp.sqrt(dot(n, n)) * jnp.sqrt(dot(d, d))
    inv = 1.0 / jnp.where(det == 0, 1.0, det)
    s = o - v0
    u = dot(s, p) * inv
    q = cross(s, e1)
    v = dot(d, q) * inv
    t = dot(e2, q) * inv
    return _finish(t, u, v, det, area2, t_min)


def edge_function(px, py, qx, qy):
    """``p_x q_y - p_y q_x``, computed so that swapping ``p`` and ``q`` negates it exactly.

    XLA:CPU contracts ``a * b - c * d`` into a fused multiply-add, which
    rounds one product and not the other, so the written-out expression and
    its mirror image differ in the last bit (measured: a third of random
    inputs) and the sign test leaks on shared edges. Computing from the
    corners in one canonical order (lexicographic) and negating when they came
    the other way round gives both neighbours bitwise the same number.
    """
    swap = (px > qx) | ((px == qx) & (py > qy))
    lx, ly = jnp.where(swap, qx, px), jnp.where(swap, qy, py)
    hx, hy = jnp.where(swap, px, qx), jnp.where(swap, py, qy)
    e = lx * hy - ly * hx
    return jnp.where(swap, -e, e)


def intersect_triangle_watertight(o: Vec3, d: Vec3, v0: Vec3, v1: Vec3, v2: Vec3, t_min=0.0) -> TriangleHit:
    """Woop, Benthin and Wald (JCGT 2013): watertight on shared edges and vertices, no slack.

    In a frame where the ray is the ``z`` axis (a permutation that makes
    ``d``'s largest component ``z``, then a shear), the ray is the point
    ``(0, 0)`` and each corner a 2-D point computed from that corner and the
    ray alone. The ray passes edge ``p q`` on the side given by the sign of
    the 2-D cross product ``p_x q_y - p_y q_x``; a neighbour that shares the
    edge gets the exact negation (:func:`edge_function`), so a ray through
    the edge is inside one of the two triangles, never outside both. (The same sign test on 3-D
    triple products ``d . (p x q)`` is antisymmetric too, but around a vertex
    on the ray it is dominated by rounding: measured, it leaks.) Two-sided,
    like the other tests here; ``t`` is the sheared depth over the sum.
    """
    kz = jnp.argmax(jnp.abs(d))
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    sx, sy, sz = d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]
    a, b, c = v0 - o, v1 - o, v2 - o
    ax, ay = a[kx] - sx * a[kz], a[ky] - sy * a[kz]
    bx, by = b[kx] - sx * b[kz], b[ky] - sy * b[kz]
    cx, cy = c[kx] - sx * c[kz], c[ky] - sy * c[kz]
    u = edge_function(bx, by, cx, cy)  # weight of v0
    v = edge_function(cx, cy, ax, ay)  # weight of v1
    w = edge_function(ax, ay, bx, by)  # weight of v2
    inside = ((u >= 0) & (v >= 0) & (w >= 0)) | ((u <= 0) & (v <= 0) & (w <= 0))
    det = u + v + w
    safe = jnp.where(det == 0, 1.0, det)
    t = (u * sz * a[kz] + v * sz * b[kz] + w * sz * c[kz]) / safe
    hit = inside & (det != 0) & (t > t_min)
    return TriangleHit(jnp.where(hit, t, INF), jnp.where(hit, v / safe, 0.0), jnp.where(hit, w / safe, 0.0))


TRIANGLE_METHODS = {
    "inverse": intersect_triangle_inverse,
    "moller-trumbore": intersect_triangle_moller_trumbore,
    "watertight": intersect_triangle_watertight,
}


def intersect_sphere(o: Vec3, d: Vec3, center: Vec3, radius: Scalar, t_min=0.0) -> Scalar:
    """Report §5, in a numerically stable form; returns the nearest ``t > t_min``.

    The report's quadratic ``a t^2 + b t + c`` loses all precision when the ray
    starts far away (``b^2`` and ``4ac`` are huge and nearly equal) and when it
    grazes the sphere. Two standard repairs (Haines et al., "Precision
    Improvements for Ray/Sphere Intersection", Ray Tracing Gems, 2019):

    * the discriminant from the distance of the centre to the ray's line,
      ``r^2 - |oc - (oc.d / d.d) d|^2``, which has no large cancelling terms;
    * the two roots as ``c / q`` and ``q / a`` with ``q = -(b + sign(b) sqrt(disc))``,
      which never subtracts nearly equal numbers.
    """
    with jax.named_scope("sphere_test"):  # tests look for this scope in the jaxpr
        return _intersect_sphere(o, d, center, radius, t_min)


def _intersect_sphere(o, d, center, radius, t_min):
    oc = o - center
    a = dot(d, d)
    b = dot(oc, d)  # half of the report's b
    perp = oc - (b / a) * d  # centre to the ray's line
    h = radius * radius - dot(perp, perp)  # r^2 - distance^2, without cancellation
    disc = a * h  # = b^2 - a c
    # c = |oc|^2 - r^2 written through h, so that c and disc are computed from
    # the same rounded h: for a ray starting on the sphere both are rounding
    # noise, and only consistent noise keeps c / q, the near root, small.
    c = b * b / a - h
    hit = disc >= 0
    q = -(b + jnp.where(b >= 0, 1.0, -1.0) * jnp.sqrt(jnp.maximum(disc, 0.0)))
    t0 = c / jnp.where(q == 0, 1.0, q)
    t1 = q / a
    lo, hi = jnp.minimum(t0, t1), jnp.maximum(t0, t1)
    lo = jnp.where(q == 0, 0.0, lo)  # origin on the sphere, ray tangent: only t = 0
    t = jnp.where(lo > t_min, lo, jnp.where(hi > t_min, hi, INF))
    return jnp.where(hit, t, INF)


# --------------------------------------------------------------------------
# Closest hit and any hit over a whole scene (plain reference versions)
# --------------------------------------------------------------------------


class Hit(NamedTuple):
    """Closest hit: ``t`` (``inf`` on a miss) and ``prim``: triangle ``i`` is ``i``,
    sphere ``j`` is ``T + j``, a miss is ``-1``."""

    t: Scalar
    prim: Array


def primitive_distances(scene, o: Vec3, d: Vec3, method: str = "moller-trumbore", t_min=0.0) -> Array:
    """``(T + S,)`` distances from one ray to every primitive of ``scene``."""
    tri = scene.triangles
    parts = []
    if tri.count:
        v = tri.vertices
        f = TRIANGLE_METHODS[method]
        parts.append(jax.vmap(lambda a, b, c: f(o, d, a, b, c, t_min).t)(v[:, 0], v[:, 1], v[:, 2]))
    if scene.has_spheres:  # static: a scene without spheres traces no sphere test
        sph = scene.spheres
        parts.append(jax.vmap(lambda c, r: intersect_sphere(o, d, c, r, t_min))(sph.center, sph.radius))
    return jnp.concatenate(parts)


def closest_hit(scene, o: Vec3, d: Vec3, method: str = "moller-trumbore", t_min=0.0) -> Hit:
    """The nearest primitive along one ray (find the hit first, shade it later)."""
    t_all = primitive_distances(scene, o, d, method, t_min)
    i = jnp.argmin(t_all)
    t = t_all[i]
    return Hit(t, jnp.where(jnp.isfinite(t), i, -1).astype(jnp.int32))


def any_hit(scene, o: Vec3, d: Vec3, t_max: Scalar, method: str = "moller-trumbore") -> Array:
    """Whether anything lies on the ray strictly between ``0`` and ``t_max`` (shadow rays)."""
    return jnp.any(primitive_distances(scene, o, d, method) < t_max)
