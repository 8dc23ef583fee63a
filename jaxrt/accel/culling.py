"""Culling: which triangles can a batch of rays meet at all.

Conservative and exact: a triangle taken out of a loop is one no ray of the
batch can hit, so the hits that remain, and the image, are the same.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array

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
