"""Surface records and the report's direct light (§4).

Intersection returns only ``(t, prim)``; the surface record (point, normal,
material) is built once for the winning primitive here.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._types import Array, Vec3
from .vec import dot, face_forward, max_abs, normalize

#: Relative offset of secondary-ray origins along the normal. A hit point
#: computed as ``o + t d`` in float32 is off by a few ulps of
#: ``max(|p|, t)`` (~1e-7 relative); 2**-13 leaves a margin of ~1000 at every
#: scene scale while staying far below a pixel's footprint.
SPAWN_EPS = 2.0**-13


class Surface(NamedTuple):
    """Where a batch of rays landed.

    ``point (N, 3)``; ``normal (N, 3)`` unit, facing the incoming ray;
    ``geometric_normal (N, 3)`` unit, as stored (outward for spheres);
    ``material (N,)`` row of the material table (0 on a miss);
    ``hit (N,)`` bool; ``t (N,)``.
    """

    point: Array
    normal: Array
    geometric_normal: Array
    material: Array
    hit: Array
    t: Array


def surface(scene, o: Vec3, d: Vec3, hit) -> Surface:
    """Build the surface record of the closest hit ``hit`` of rays ``o + t d``."""
    t = hit.t
    found = jnp.isfinite(t)
    t_safe = jnp.where(found, t, 0.0)
    point = o + t_safe[:, None] * d
    n_tri = scene.triangles.count
    prim = jnp.maximum(hit.prim, 0)
    parts_n, parts_m = [], []
    if n_tri:
        parts_n.append(scene.triangles.normal)
        parts_m.append(scene.triangles.material)
    if scene.has_spheres:
        parts_m.append(scene.spheres.material)
    materials = jnp.concatenate(parts_m)
    if scene.has_spheres:
        s = jnp.clip(prim - n_tri, 0, scene.spheres.count - 1)
        sphere_n = (point - scene.spheres.center[s]) / scene.spheres.radius[s][:, None]  # eq. 6
        if n_tri:
            tri_n = scene.triangles.normal[jnp.minimum(prim, n_tri - 1)]
            normal = jnp.where((prim < n_tri)[:, None], tri_n, sphere_n)
        else:
            normal = sphere_n
    else:
        normal = scene.triangles.normal[prim]
    normal = normalize(normal)
    return Surface(
        point=point,
        normal=face_forward(normal, d),
        geometric_normal=normal,
        material=jnp.where(found, materials[prim], 0),
        hit=found,
        t=t_safe,
    )


def spawn(point: Vec3, normal: Vec3, t: Array, toward: int = 1) -> Vec3:
    """Origin for a secondary ray leaving ``point``, off the surface by a relative ``SPAWN_EPS``.

    ``toward=+1`` offsets to the side ``normal`` points to (reflection, shadow
    rays), ``-1`` to the other side (refraction). The offset scales with
    ``max(|point|_inf, t)``, the size of the float32 error in the hit point, so
    it holds for scenes from 1e-4 to 1e4 units.
    """
    scale = jnp.maximum(max_abs(point), t) * SPAWN_EPS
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
    r2 = dot(to_light, to_light)
    r_hat = to_light * (1.0 / jnp.sqrt(r2))[:, None]
    cos = jnp.maximum(dot(r_hat, srf.normal), 0.0)
    D = scene.light.power * (cos / (4 * jnp.pi * r2))[:, None]
    if intersector is None:
        return D
    with jax.named_scope("shadow_rays"):
        origin = spawn(srf.point, srf.normal, srf.t)
        to_light = scene.light.position - origin
        dist = jnp.sqrt(dot(to_light, to_light))
        blocked = intersector.occluded(scene, origin, to_light / dist[:, None], dist)
        return jnp.where(blocked[:, None], 0.0, D)
