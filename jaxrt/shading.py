"""Surface records and the report's direct light (§4).

Intersection returns only ``(t, prim)``; the surface record (point, normal,
material) is built once for the winning primitive here.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._types import Array, Vec3

#: Relative offset of secondary-ray origins along the normal. A hit point
#: computed as ``o + t d`` in float32 is off by a few ulps of
#: ``max(|p|, t)`` (~1e-7 relative); 2**-13 leaves a margin of ~1000 at every
#: scene scale while staying far below a pixel's footprint.
SPAWN_EPS = 2.0**-13


# Three-component helpers written out by hand. ``vec.dot`` and ``vec.max_abs``
# reduce over the last axis, and XLA:CPU makes every reduce the root of its own
# fusion: one more full pass over the rays per use. These run once per ray per
# frame (and per bounce), where written-out sums fuse into their neighbours and
# saved about 1 ms of a 500 x 500 frame. Same formulas, same rounding up to FMA
# contraction.


def _dot(a: Vec3, b: Vec3) -> Array:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _max_abs(a: Vec3) -> Array:
    return jnp.maximum(jnp.maximum(jnp.abs(a[..., 0]), jnp.abs(a[..., 1])), jnp.abs(a[..., 2]))


def _face_forward(n: Vec3, d: Vec3) -> Vec3:
    """``vec.face_forward``: flip ``n`` to face against ``d``."""
    return jnp.where((_dot(n, d) > 0)[..., None], -n, n)


class Surface(NamedTuple):
    """Where a batch of rays landed.

    ``point (N, 3)``; ``normal (N, 3)`` unit, facing the incoming ray;
    ``geometric_normal (N, 3)`` unit, as stored (outward for spheres);
    ``material (N,)`` row of the material table (0 on a miss);
    ``hit (N,)`` bool; ``t (N,)``; ``extent (N,)`` the largest coordinate
    magnitude of the hit primitive (its vertices, or centre plus radius),
    which bounds the float32 error of the intersection (see :func:`spawn`).
    """

    point: Array
    normal: Array
    geometric_normal: Array
    material: Array
    hit: Array
    t: Array
    extent: Array


def primitive_table(scene) -> Array:
    """``(P, 6)`` float32, one row per primitive (triangles, then spheres), all a hit needs:

    triangles ``(nx, ny, nz, material, 0, extent)``, spheres
    ``(cx, cy, cz, material, 1 / r, extent)``; ``extent`` is the largest
    coordinate magnitude of the primitive (see :class:`Surface`).
    """
    rows = []
    n_tri = scene.triangles.count
    if n_tri:
        tri = scene.triangles
        extent = jnp.max(jnp.abs(tri.vertices), axis=(1, 2))[:, None]
        rows.append(jnp.concatenate([tri.normal, tri.material[:, None].astype(jnp.float32),
                                     jnp.zeros((n_tri, 1), jnp.float32), extent], axis=-1))
    if scene.has_spheres:
        sph = scene.spheres
        extent = (jnp.max(jnp.abs(sph.center), axis=1) + sph.radius)[:, None]
        rows.append(jnp.concatenate([sph.center, sph.material[:, None].astype(jnp.float32),
                                     1.0 / sph.radius[:, None], extent], axis=-1))
    return jnp.concatenate(rows)


def surface(scene, o: Vec3, d: Vec3, hit) -> Surface:
    """Build the surface record of the closest hit ``hit`` of rays ``o + t d``.

    Everything a hit needs to know about its primitive (normal or centre,
    material) sits in one small per-primitive table, fetched with one gather:
    each gathered array costs a pass over the rays, and this is done once per
    frame (and per bounce) for every pixel.
    """
    t = hit.t
    found = jnp.isfinite(t)
    t_safe = jnp.where(found, t, 0.0)
    point = o + t_safe[:, None] * d
    n_tri = scene.triangles.count
    prim = jnp.maximum(hit.prim, 0)
    row = jnp.take(primitive_table(scene), prim, axis=0, mode="clip")
    material = row[:, 3].astype(jnp.int32)  # exact: ids are far below 2**24
    if scene.has_spheres:
        sphere_n = (point - row[:, :3]) * row[:, 4:5]  # eq. 6: (p - c) / r
        normal = jnp.where((prim < n_tri)[:, None], row[:, :3], sphere_n) if n_tri else sphere_n
        n2 = _dot(normal, normal)  # = 1 up to rounding on a hit; a miss may sit at a centre
        normal = normal * jnp.where(n2 > 0, jax.lax.rsqrt(n2), 0.0)[:, None]
    else:
        normal = row[:, :3]  # Triangles.normal is already unit
    return Surface(
        point=point,
        normal=_face_forward(normal, d),
        geometric_normal=normal,
        material=jnp.where(found, material, 0),
        hit=found,
        t=t_safe,
        extent=jnp.where(found, row[:, 5], 0.0),
    )


def spawn(point: Vec3, normal: Vec3, t: Array, toward: int = 1, extent=0.0) -> Vec3:
    """Origin for a secondary ray leaving ``point``, off the surface by a relative ``SPAWN_EPS``.

    ``toward=+1`` offsets to the side ``normal`` points to (reflection, shadow
    rays), ``-1`` to the other side (refraction). The offset scales with
    ``max(|point|_inf, t, extent)``: the float32 error of a hit point grows with
    the ray's length, its position and the coordinates of the primitive it was
    computed from (a huge ground triangle hit near the origin has an error of
    the size of its far vertices' ulps). So it holds for scenes from 1e-4 to
    1e4 units and for large primitives next to small ones.
    """
    scale = jnp.maximum(jnp.maximum(_max_abs(point), t), extent) * SPAWN_EPS
    return point + (toward * scale)[:, None] * normal


def direct_light(scene, srf: Surface, intersector=None) -> Array:
    """The report's eq. 4, ``D = P max(r.n, 0) / (4 pi r^2)``, with shadows when an
    ``intersector`` is given (§4.2: ``D = 0`` when anything is closer than the light).

    Returns ``(N, 3)``. Traced under the scopes ``direct_light`` and
    ``shadow_rays``, which tests look for in the jaxpr.
    """
    with jax.named_scope("direct_light"):
        return _direct_light(scene, srf, intersector)


def _direct_light(scene, srf, intersector):
    to_light = scene.light.position - srf.point
    r2 = _dot(to_light, to_light)
    r_hat = to_light * jax.lax.rsqrt(r2)[:, None]
    cos = jnp.maximum(_dot(r_hat, srf.normal), 0.0)
    D = scene.light.power * (cos / (4 * jnp.pi * r2))[:, None]
    if intersector is None:
        return D
    with jax.named_scope("shadow_rays"):
        origin = spawn(srf.point, srf.normal, srf.t, extent=srf.extent)
        # The shadow ray is the segment between the offset origin and the
        # light, traced from the light's end as L + t (origin - L), t in (0, 1):
        # all shadow rays then share one origin (the light), which a kernel can
        # fold into per-triangle constants as it does for camera rays, and the
        # segment needs no normalisation (docs/performance.md). Anything
        # strictly between the two ends blocks the light either way.
        light = scene.light.position
        blocked = intersector.occluded(scene, light, origin - light, jnp.ones_like(srf.t))
        return jnp.where(blocked[:, None], 0.0, D)
