"""Triangles: the report's two ray/triangle tests (§1 matrix inverse, §6 Möller-Trumbore),
arranged for batches.

Each method turns the triangle table into a ``(T, K)`` float32 table of the
numbers its per-ray test needs; with a shared ray origin the origin is
folded in here too, so those numbers are constants of the loop step. The
one-ray versions are :func:`jaxrt.geometry.intersect_triangle_inverse` and
:func:`jaxrt.geometry.intersect_triangle_moller_trumbore`.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array
from ..geometry import EDGE_EPS, edge_function
from ..vec import V3, dot
from . import Rays, row3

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


def inverse_table(v: Array, origin: Array | None) -> Array:
    """``(T, 12)`` per-triangle numbers for §1's inverse test: the rows of the inverse matrix
    and ``v0``, or with a shared ``origin`` the origin's coordinates folded in."""
    r0, r1, r2, v0 = _triangle_frame(v)
    if origin is None:
        return jnp.concatenate([r0, r1, r2, v0], axis=-1)
    # A shared origin in each triangle's frame: o'_u, o'_v and -o'_w, the
    # numerator of t. Subtract v0 first: the affine form r . o - r . v0
    # cancels badly when the triangle is small and far from the world origin.
    s = origin - v0
    ou, ov, ow = (jnp.sum(r * s, axis=-1) for r in (r0, r1, r2))
    return jnp.concatenate([r0, r1, r2, jnp.stack([ou, ov, -ow], axis=-1)], axis=-1)


def mt_table(v: Array, origin: Array | None) -> Array:
    """``(T, K)`` per-triangle numbers for §6's Möller–Trumbore test: ``v0, e1, e2``, or with a
    shared ``origin`` the per-triangle constants of the origin folded in."""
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


# ``EDGE_EPS`` (:mod:`jaxrt.geometry`, the one definition): barycentric slack of
# the edge test. Neighbouring triangles compute ``u, v`` in different frames, so
# a ray through a shared edge can round to "outside" in both and leave a crack
# (camera rays of a square image run exactly along the Cornell box's
# diagonals). 2**-17 of an edge (about 1e-5 world units in the unit box, a
# pixel is about 1e-2 there) closes those cracks.


def inside(u, v):
    """The edge test with its slack."""
    return (u >= -EDGE_EPS) & (v >= -EDGE_EPS) & (u + v <= 1 + EDGE_EPS)


# Per-ray triangle tests: (table row, rays, shared) -> (t, inside) where
# ``inside`` is the edge test (and t's sign test is left to the caller).


def inverse_test(row, r: Rays, shared: bool):
    """§1's inverse test of one table ``row`` against rays ``r``: ``(t, inside)``, each ``(N,)``."""
    du, dv, dw = (dot(row3(row, k), r.d) for k in (0, 3, 6))
    if shared:
        ou, ov, nw = row[9], row[10], row[11]
    else:
        sx, sy, sz = r.ox - row[9], r.oy - row[10], r.oz - row[11]  # o - v0
        s = V3(sx, sy, sz)
        ou, ov, ow = (dot(row3(row, k), s) for k in (0, 3, 6))
        nw = -ow
    t = nw / dw
    u = ou + t * du
    v = ov + t * dv
    return t, inside(u, v)


def mt_test(row, r: Rays, shared: bool):
    """§6's Möller–Trumbore test of one table ``row`` against rays ``r``: ``(t, inside)``, each ``(N,)``."""
    if shared:
        det = dot(row3(row, 0), r.d)
        inv = 1.0 / det
        u = dot(row3(row, 3), r.d) * inv
        v = dot(row3(row, 6), r.d) * inv
        return row[9] * inv, inside(u, v)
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
    return t, inside(u, v)


def wt_table(v: Array, origin: Array | None) -> Array:
    """The watertight test (:func:`jaxrt.geometry.intersect_triangle_watertight`): the corners,
    relative to the rays' shared origin when there is one."""
    if origin is not None:
        v = v - origin
    return v.reshape(-1, 9)


def _pick(c: V3, k):
    """Component ``k (N,)`` (0, 1 or 2) of each ray's ``c``."""
    return jnp.where(k == 0, c.x, jnp.where(k == 1, c.y, c.z))


def wt_test(row, r: Rays, shared: bool):
    """The watertight test of all rays against one row of :func:`wt_table` (per ray: the
    permutation and shear of :func:`jaxrt.geometry.intersect_triangle_watertight`)."""
    d = r.d
    ad = V3(jnp.abs(d.x), jnp.abs(d.y), jnp.abs(d.z))
    kz = jnp.where((ad.x >= ad.y) & (ad.x >= ad.z), 0, jnp.where(ad.y >= ad.z, 1, 2))
    kx = jnp.where(kz == 2, 0, kz + 1)
    ky = jnp.where(kx == 2, 0, kx + 1)
    dz = _pick(d, kz)
    sx, sy, sz = _pick(d, kx) / dz, _pick(d, ky) / dz, 1.0 / dz
    corners = []
    for k in (0, 3, 6):
        p = row3(row, k)
        if not shared:
            p = p - V3(r.ox, r.oy, r.oz)
        pz = _pick(p, kz)
        corners.append((_pick(p, kx) - sx * pz, _pick(p, ky) - sy * pz, sz * pz))
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = corners
    u = edge_function(bx, by, cx, cy)
    v = edge_function(cx, cy, ax, ay)
    w = edge_function(ax, ay, bx, by)
    same = ((u >= 0) & (v >= 0) & (w >= 0)) | ((u <= 0) & (v <= 0) & (w <= 0))
    det = u + v + w
    t = (u * az + v * bz + w * cz) / det
    return t, same & (det != 0)


#: Per-triangle tables and per-ray tests by method name.
TABLES = {"inverse": inverse_table, "moller-trumbore": mt_table, "watertight": wt_table}
TESTS = {"inverse": inverse_test, "moller-trumbore": mt_test, "watertight": wt_test}