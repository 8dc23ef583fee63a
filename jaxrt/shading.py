"""Surface records, spawn offsets and the report's direct light (§4), on component arrays.

Intersection returns only ``(t, prim)``; the surface record (point, normals,
material) is built once for the winning primitive here, from one small
per-primitive table (:func:`hit_table`) gathered a column at a time. Every
integrator shades through these functions; every vector is a
:class:`jaxrt.vec.V3`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import materials
from ._types import Array
from .vec import V3, as_v3, dot, face_forward, max_abs

#: Relative offset of secondary-ray origins along the normal. A hit point
#: computed as ``o + t d`` in float32 is off by a few ulps of
#: ``max(|p|, t)`` (~1e-7 relative); 2**-13 leaves a margin of ~1000 at every
#: scene scale while staying far below a pixel's footprint.
SPAWN_EPS = 2.0**-13

#: The geometric columns of :func:`hit_table`: normal (triangles) or centre
#: (spheres), material row, ``1 / r`` (spheres; 0 for triangles), extent.
NORMAL, MATERIAL, INV_RADIUS, EXTENT = 0, 3, 4, 5
#: Material parameters follow, in :func:`jaxrt.materials.columns` order.
FIRST_PARAM = 6


def primitive_materials(scene) -> Array:
    """``(P,)`` material row of each primitive (triangles, then spheres)."""
    if scene.has_spheres:
        return jnp.concatenate([scene.triangles.material, scene.spheres.material])
    return scene.triangles.material


def hit_table(scene) -> Array:
    """``(P, K)`` float32, one row per primitive (triangles, then spheres): all a hit needs.

    Columns: triangles ``(nx, ny, nz, material, 0, extent)``, spheres
    ``(cx, cy, cz, material, 1 / r, extent)``, then the primitive's material
    parameters (:func:`jaxrt.materials.columns`). ``extent`` is the largest
    coordinate magnitude of the primitive, which bounds the float32 error of
    a hit on it (see :func:`spawn`). Material ids are exact in float32 (far
    below ``2**24``).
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
    params = scene.materials.param_table()
    return jnp.concatenate([jnp.concatenate(rows), params[primitive_materials(scene)]], axis=1)


class Surface(NamedTuple):
    """Where a batch of rays landed; every leaf ``(N,)``, vectors as :class:`V3`.

    ``point``; ``normal`` unit, facing the incoming ray: the shading normal
    (interpolated vertex normals on smooth meshes, normal-mapped where the scene
    has normal maps, else the facet's) that materials and lights use;
    ``geometric_normal`` unit, as stored (outward for spheres); ``material`` row
    of the material table (0 on a miss); ``hit`` bool; ``t`` (0 on a miss);
    ``extent`` the largest coordinate magnitude of the hit primitive, which
    bounds the float32 error of the intersection (see :func:`spawn`); ``prim``
    the primitive (0 on a miss) and ``table`` the :func:`hit_table` its
    parameters are read from (:meth:`column`, :meth:`param`); ``facing`` the
    facet's normal facing the ray where ``normal`` differs from it (secondary
    rays leave along :attr:`spawn_normal`); ``uv`` the hit's texture
    coordinates and ``textures`` the scene's :class:`jaxrt.textures.Textures`
    (both ``None`` in a scene without textures).
    """

    point: V3
    normal: V3
    geometric_normal: V3
    material: Array
    hit: Array
    t: Array
    extent: Array
    prim: Array
    table: Array
    #: ``None``, or the unit geometric normal facing the incoming ray where ``normal`` is
    #: a shading normal that differs from it (smooth meshes with vertex normals, normal
    #: maps): secondary rays leave along it, and light from behind it is cut off, since
    #: an interpolated or mapped ``normal`` may graze the surface where the facet does not.
    facing: "V3 | None" = None
    #: The hit's texture coordinates ``(u, v)`` and the scene's :class:`jaxrt.textures.Textures`
    #: (both ``None`` in a scene without textures).
    uv: tuple | None = None
    textures: object | None = None

    @property
    def spawn_normal(self) -> V3:
        """The unit normal along which secondary rays leave (:func:`spawn`): the facet's, facing the ray."""
        return self.normal if self.facing is None else self.facing

    def column(self, k: int) -> Array:
        """Column ``k`` of the hit table for each ray's primitive, ``(N,)``.

        One gather per column: gathered as whole rows, each pass that reads a
        column would read the whole row (measured slower, docs/performance.md).
        """
        return jnp.take(self.table[:, k], self.prim, mode="clip")

    def param(self, name: str):
        """Material parameter ``name`` of each ray's primitive: ``(N,)``, or a :class:`V3` for colours."""
        k, size = materials.column(name)
        if size == 1:
            value = self.column(FIRST_PARAM + k)
        else:
            value = V3(*(self.column(FIRST_PARAM + k + i) for i in range(3)))
        if self.textures is not None:  # static: an untextured scene traces none of this
            from .textures import textured

            value = textured(self.textures, name, self.material, self.uv, value)
        return value


def surface(scene, o, d: V3, hit, table: Array | None = None) -> Surface:
    """Build the surface record of the closest hit ``hit`` of rays ``o + t d``.

    ``o`` is a :class:`V3` of ``(N,)`` arrays, or of three scalars for rays
    sharing one origin (camera rays, which lets XLA fold it into constants).
    """
    o, d = as_v3(o), as_v3(d)
    table = hit_table(scene) if table is None else table
    found = jnp.isfinite(hit.t)
    t = jnp.where(found, hit.t, 0.0)
    prim = jnp.maximum(hit.prim, 0)
    srf = Surface(None, None, None, None, found, t, None, prim, table)
    point = o + t * d
    normal = V3(srf.column(0), srf.column(1), srf.column(2))
    if scene.has_spheres:  # eq. 6: (p - c) / r, normalised
        sphere_n = (point - normal) * srf.column(INV_RADIUS)
        if scene.triangles.count:
            is_tri = prim < scene.triangles.count
            normal = V3(*(jnp.where(is_tri, n, s) for n, s in zip(normal, sphere_n)))
        else:
            normal = sphere_n
        n2 = dot(normal, normal)  # = 1 up to rounding on a hit; a miss may sit at a centre
        normal = normal * jnp.where(n2 > 0, jax.lax.rsqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)  # no NaN slope at 0
    # (Triangles.normal is unit already.)
    facing = face_forward(normal, d)
    shading, spawn_along = facing, None
    if scene.triangles.normals is not None:  # static: only meshes with vertex normals pay for this
        shading, spawn_along = smooth_normal(scene, prim, point, facing), facing
    if scene.textures is not None:  # static: an untextured scene traces none of this
        from .textures import has_normal_maps, shading_normal, surface_uv

        uv = surface_uv(scene, point, normal, prim)
        srf = srf._replace(uv=uv, textures=scene.textures)
        if has_normal_maps(scene):
            material = jnp.where(found, srf.column(MATERIAL).astype(jnp.int32), 0)
            shading = shading_normal(scene.textures, scene, point, normal, facing, d, prim, material, uv)
            spawn_along = facing
    return srf._replace(
        point=point,
        normal=shading,
        geometric_normal=normal,
        material=jnp.where(found, srf.column(MATERIAL).astype(jnp.int32), 0),
        extent=jnp.where(found, srf.column(EXTENT), 0.0),
        facing=spawn_along,
    )


def barycentrics(scene, prim: Array, point: V3) -> tuple[Array, Array, Array]:
    """``(b0, b1, b2)``, each ``(N,)``: ``point = b0 v0 + b1 v1 + b2 v2`` on triangle ``prim``
    (least squares in the triangle's plane, so a point a few ulps off the plane still gets weights
    summing to 1). Rays that hit a sphere get the weights of triangle 0 (unused)."""
    tri = scene.triangles
    f = tri.faces[jnp.clip(prim, 0, tri.count - 1)]
    v0, v1, v2 = (V3(*tri.points[f[:, k]].T) for k in range(3))
    e1, e2, q = v1 - v0, v2 - v0, point - v0
    d11, d12, d22 = dot(e1, e1), dot(e1, e2), dot(e2, e2)
    q1, q2 = dot(q, e1), dot(q, e2)
    den = d11 * d22 - d12 * d12
    den = jnp.where(den > 0, den, 1.0)
    b1 = (d22 * q1 - d12 * q2) / den
    b2 = (d11 * q2 - d12 * q1) / den
    return 1.0 - b1 - b2, b1, b2


def smooth_normal(scene, prim: Array, point: V3, facing: V3) -> V3:
    """The shading normal of smooth meshes: the vertex normals interpolated with the hit's
    barycentrics, unit, on the side of ``facing`` (the geometric normal facing the ray).

    Flipped to ``facing``'s side, so a surface is never shaded as seen from its other
    side; faces without vertex normals (zero rows: the course box beside a loaded mesh) and
    spheres keep ``facing``.
    """
    tri = scene.triangles
    b = barycentrics(scene, prim, point)
    f = tri.faces[jnp.clip(prim, 0, tri.count - 1)]
    n = V3(*sum(b[k][:, None] * tri.normals[f[:, k]] for k in range(3)).T)
    n2 = dot(n, n)
    smooth = (n2 > 1e-12) & (prim < tri.count)
    n = n * jnp.where(smooth, jax.lax.rsqrt(jnp.where(smooth, n2, 1.0)), 0.0)
    n = V3(*(jnp.where(dot(n, facing) < 0, -c, c) for c in n))
    return V3(*(jnp.where(smooth, a, g) for a, g in zip(n, facing)))


def spawn(point: V3, normal: V3, t: Array, toward=1, extent=0.0) -> V3:
    """Origin for a secondary ray leaving ``point``, off the surface by a relative ``SPAWN_EPS``.

    ``toward=+1`` offsets to the side ``normal`` points to (reflection, shadow
    rays), ``-1`` to the other side (refraction). The offset scales with
    ``max(|point|_inf, t, extent)``: the float32 error of a hit point grows with
    the ray's length, its position and the coordinates of the primitive it was
    computed from (a huge ground triangle hit near the origin has an error of
    the size of its far vertices' ulps). So it holds for scenes from 1e-4 to
    1e4 units and for large primitives next to small ones.
    """
    offset = toward * (jnp.maximum(jnp.maximum(max_abs(point), t), extent) * SPAWN_EPS)
    return point + offset * normal


def irradiance_factor(to_light: V3, normal: V3) -> Array:
    """Eq. 4 without the light's power: ``max(r_hat . n, 0) / (4 pi r^2)`` for ``r = to_light``
    (from the surface point to an isotropic point light) and unit ``normal``."""
    r2 = dot(to_light, to_light)
    cos = jnp.maximum(dot(to_light * jax.lax.rsqrt(r2), normal), 0.0)
    return cos / (4 * jnp.pi * r2)


def point_light_factor(scene, srf: Surface, intersector=None, viewer=None) -> Array:
    """Eq. 4 without the light's power: ``max(r . n, 0) / (4 pi r^2)`` per point, ``(N,)``,
    and 0 in shadow (§4.2) when an ``intersector`` is given.

    The shadow ray is the segment between the offset origin (:func:`spawn`)
    and the light, traced from the light's end as ``L + t (origin - L)``,
    ``t`` in ``(0, 1)``: all shadow rays then share one origin (the light),
    which a kernel can fold into per-primitive constants as it does for camera
    rays, and the segment needs no normalisation. Anything strictly between
    the two ends blocks the light either way. ``viewer``: where the rays that
    found these points started, if they share one origin (the camera); the
    intersector may then skip primitives no segment can cross
    (:func:`jaxrt.accel.culling.shadow_keep`).
    """
    light = V3.of(scene.light.position)
    g = irradiance_factor(light - srf.point, srf.normal)
    if srf.facing is not None:  # a shading normal: no light from behind the facet itself
        g = jnp.where(dot(light - srf.point, srf.facing) > 0, g, 0.0)
    if intersector is None:
        return g
    with jax.named_scope("shadow_rays"):
        origin = spawn(srf.point, srf.spawn_normal, srf.t, extent=srf.extent)
        blocked = intersector.occluded(scene, light, origin - light, jnp.ones_like(srf.t), viewer=viewer)
    return jnp.where(blocked, 0.0, g)


def direct_light(scene, srf: Surface, intersector=None, rng=None, viewer=None) -> V3:
    """The report's eq. 4, ``D = P max(r.n, 0) / (4 pi r^2)``, summed over the scene's lights,
    with shadows when an ``intersector`` is given (§4.2). ``(N,)`` per component.

    With an area light (§11) ``D`` sums its grid of point lights
    (:func:`jaxrt.lights.grid_direct_light`), ``rng`` keying the jittered
    positions. Traced under the scopes ``direct_light`` and ``shadow_rays``,
    which tests look for in the jaxpr.
    """
    from .lights import grid_direct_light  # lights builds on this module

    with jax.named_scope("direct_light"):
        if scene.area_light is not None:  # static
            return grid_direct_light(scene, srf, intersector, rng)
        g = point_light_factor(scene, srf, intersector, viewer)
        power = scene.light.power
        return V3(power[0] * g, power[1] * g, power[2] * g)
