"""Shadow segments to an area light, bundled per shaded point (report §11).

What the brute-force intersector answers for the ``bundles`` capability
(:meth:`jaxrt.accel.brute.BruteForce.occluded_to_rect`): is anything on the
open segments from each shaded point to points of a parallelogram light?
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from .._types import Array
from ..geometry import EDGE_EPS
from ..shapes import row3
from ..vec import V3, cross, dot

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


def _triangle_functions(row, o, rect):
    """The four linear functions of one triangle (a ``(21,)`` row of :func:`_rect_tables`)
    for points ``o (P, 3)``: twelve ``(P,)`` arrays ``c0, c_u, c_v`` per function."""
    corner, eu, ev = (V3.of(x) for x in rect)
    p = V3.of(o)
    a, b, c = (row3(row, k) - p for k in (0, 3, 6))
    n = row3(row, 9)
    s = jnp.sign(dot(a, n))
    q0 = corner - p
    out = []
    for y in (cross(b, c), cross(c, a), cross(a, b)):
        y = y + EDGE_EPS * n
        out += [s * dot(y, q0), s * dot(y, eu), s * dot(y, ev)]
    out += [s * row[12], s * row[13], s * row[14]]  # s n . (q - v0): from v0, no cancellation against D
    return out


def _sphere_functions(row, o, rect):
    """``oc . d`` as ``c0, c_u, c_v`` and ``|oc|^2 - r^2`` for one sphere row: four ``(P,)``."""
    corner, eu, ev = (V3.of(x) for x in rect)
    p = V3.of(o)
    oc = p - row3(row, 0)
    q0 = corner - p
    return [dot(oc, q0), dot(oc, eu), dot(oc, ev), dot(oc, oc) - row[3]]


def rect_candidates(scene, o, rect):
    """Candidate words ``(W, P)`` uint32: bit ``k`` set where primitive ``k`` may block a segment
    from point ``o[p]`` to the light parallelogram ``rect = (corner, edge_u, edge_v)``.

    A conservative test of each primitive's box against each point's cone over
    the light, done once per shaded point; :func:`rect_occlusion` then tests only
    the candidates."""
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


def rect_occlusion(scene, o, rect, u, v, candidates):
    """``(P, L)`` bool: whether the segment from ``o[p]`` to light point ``corner + u[p, l] edge_u
    + v[p, l] edge_v`` is blocked, testing only the primitives set in ``candidates``
    (:func:`rect_candidates`)."""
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
        q0 = V3.of(corner - o)
        eu3, ev3 = V3.of(eu), V3.of(ev)
        # |d|^2 = |q0 + u eu + v ev|^2 per ray, d = end - o.
        dd = (dot(q0, q0)[:, None] + u * (2 * dot(q0, eu3))[:, None] + v * (2 * dot(q0, ev3))[:, None]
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
