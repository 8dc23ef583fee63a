"""The report's local shading (§2-§4): flat colour, direct light, shadows, ambient.

``local_colour`` is what a diffuse hit returns; ``radiance`` is the whole
integrator for scenes without mirrors or glass (no bounce loop is compiled).
*Which* terms are computed is decided at trace time from static settings, so
a flat-shaded frame compiles no light code and a frame without shadows
compiles no shadow rays.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._types import Array
from ..lights import RandomContext, grid_direct_light
from ..shading import SPAWN_EPS, Surface, direct_light, primitive_table, surface


def local_colour(scene, srf: Surface, settings, intersector, rng: RandomContext | None = None) -> Array:
    """Colour of a diffuse hit, ``(N, 3)``.

    * ``settings.shading == "flat"``: the albedo (fig. 2);
    * ``"direct"``, ``model="report"``: ``rho * (D + N)`` (eq. 4, eq. 5), with
      ``D = 0`` in shadow when ``settings.shadows``;
    * ``model="physical"``: Lambert, ``rho / pi * D + rho * N``: the point
      light's radiant intensity is ``P / 4 pi``, so ``D`` is the irradiance.

    With an area light (§11), ``D`` sums the grid's point lights; ``rng``
    keys the jittered positions.
    """
    rho = scene.materials.albedo[srf.material]
    if settings.shading == "flat":
        return rho
    shadows = intersector if settings.shadows else None
    if scene.area_light is not None:  # static
        D = grid_direct_light(scene, srf, shadows, rng, direct_light)
    else:
        D = direct_light(scene, srf, shadows)
    if settings.model == "physical":
        return rho * (D / jnp.pi + scene.ambient)
    return rho * (D + scene.ambient)


def radiance(scene, o: Array, d: Array, settings, intersector, rng: RandomContext | None = None) -> Array:
    """Colour of rays ``o + t d`` (``o (N, 3)`` or ``(3,)``, unit ``d (N, 3)``) -> ``(N, 3)``."""
    srf = surface(scene, o, d, intersector.closest(scene, o, d))
    colour = local_colour(scene, srf, settings, intersector, rng)
    if scene.materials.has("emitter"):
        emits = scene.materials.is_kind("emitter")[srf.material]
        colour = jnp.where(emits[:, None], scene.light.power, colour)
    return jnp.where(srf.hit[:, None], colour, scene.void)


# --------------------------------------------------------------------------
# The same integrator on three component arrays (the fast kernel)
# --------------------------------------------------------------------------
#
# XLA:CPU compiles each fusion to one loop that computes every output element
# on its own, and fuses cheap producers into every consumer. On ``(N, 3)``
# arrays that is costly twice over: a consumer of one component (a slice)
# recomputes the whole producer, all three components of it when they depend
# on each other (the spawn offset needs ``max |p|``, the facing normal needs
# ``n . d``), and stacking directions to ``(N, 3)`` for the surface record and
# slicing them apart again for the loops is one more pass. Outside its two
# intersection loops the 500 x 500 frame spent about 60 % of its time there.
# Here every vector is three ``(N,)`` arrays from the camera to the shadow
# ray, with the same formulas as :func:`jaxrt.shading.surface`,
# :func:`jaxrt.shading.direct_light` and :func:`radiance`, so the image agrees
# with theirs to float32 rounding (tests hold it to 1e-6); only the colour is
# stacked, once, at the end. docs/performance.md has the measurements.


def components_supported(scene, settings) -> bool:
    """Whether :func:`radiance_components` renders this (static): point light, fast kernel."""
    return settings.kernel == "fast" and scene.area_light is None


def _dot3(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def radiance_components(scene, camera, px: Array, py: Array, settings, intersector, rows=None) -> Array:
    """:func:`radiance` of the camera rays through ``px, py (N,)``, on component arrays -> ``(N, 3)``.

    ``rows = (y_lo, y_hi)``, if given, bounds ``py``: triangles whose image
    lies outside those rows are skipped (:func:`jaxrt.accel.camera_keep`).
    """
    from .. import accel

    o, d = accel.primary_ray_components(camera, px, py)
    keep = accel.camera_keep(scene, camera, *rows) if rows is not None and scene.triangles.count else None
    hit = intersector.closest(scene, o, d, keep=keep)
    found = jnp.isfinite(hit.t)
    t = jnp.where(found, hit.t, 0.0)
    prim = jnp.maximum(hit.prim, 0)
    # What a hit needs from its primitive: the surface record's columns, then
    # the albedo, gathered by primitive (a miss reads material 0's, as
    # surface() makes it). Gathered as one (N, 9) array, each pass that reads
    # a column reads the whole row: the 16-sample frame cost 154 against 132
    # ms of CPU with one (N,) gather per column (interleaved A/B runs, see
    # docs/performance.md).
    table = hit_table(scene)

    def column(k):
        return jnp.take(table[:, k], prim, mode="clip")

    rho = jnp.where(found[:, None], jnp.take(table[:, ALBEDO:ALBEDO + 3], prim, axis=0, mode="clip"),
                    scene.materials.albedo[0])
    if settings.shading == "flat":
        colour = rho
    else:
        point, normal = surface_components(scene, o, d, t, prim, column)
        flip = _dot3(normal, d) > 0
        normal = tuple(jnp.where(flip, -c, c) for c in normal)

        with jax.named_scope("direct_light"):  # the scopes direct_light() traces under
            g = _irradiance_factor(scene, point, normal, t, found, column, settings, intersector, o)
        D = scene.light.power * g[:, None]
        if settings.model == "physical":
            colour = rho * (D / jnp.pi + scene.ambient)
        else:
            colour = rho * (D + scene.ambient)
    if scene.materials.has("emitter"):
        emits = jnp.take(scene.materials.is_kind("emitter")[_primitive_materials(scene)], prim, mode="clip") & found
        colour = jnp.where(emits[:, None], scene.light.power, colour)
    return jnp.where(found[:, None], colour, scene.void)


#: Columns of :func:`hit_table` after ``primitive_table``'s six.
ALBEDO, REFLECTANCE, IOR, ABSORPTION = 6, 9, 10, 11


def _primitive_materials(scene) -> Array:
    """``(P,)`` material row of each primitive (triangles, then spheres)."""
    if scene.has_spheres:
        return jnp.concatenate([scene.triangles.material, scene.spheres.material])
    return scene.triangles.material


def hit_table(scene) -> Array:
    """``(P, 12)`` per primitive: :func:`jaxrt.shading.primitive_table`'s six columns, then its
    material's albedo (3), semi-specular reflectance, index of refraction and absorption.
    Component paths gather the columns they need one at a time."""
    mats = scene.materials
    props = jnp.concatenate([mats.albedo, mats.reflectance[:, None], mats.ior[:, None], mats.absorption[:, None]], 1)
    return jnp.concatenate([primitive_table(scene), props[_primitive_materials(scene)]], axis=1)


def surface_components(scene, o, d, t: Array, prim: Array, column) -> tuple[tuple, tuple]:
    """Hit points and unit normals as stored (outward for spheres) on component arrays:
    :func:`jaxrt.shading.surface`'s formulas. ``o``: three ``(N,)`` arrays or a
    ``(3,)`` origin; ``d`` three ``(N,)`` arrays; ``column(k)`` gathers column
    ``k`` of :func:`jaxrt.shading.primitive_table` by primitive."""
    point = tuple(o[k] + t * d[k] for k in range(3))
    normal = (column(0), column(1), column(2))
    if scene.has_spheres:  # eq. 6, (p - c) / r, normalised
        inv_r = column(4)
        sphere_n = tuple((point[k] - normal[k]) * inv_r for k in range(3))
        if scene.triangles.count:
            is_tri = prim < scene.triangles.count
            normal = tuple(jnp.where(is_tri, normal[k], sphere_n[k]) for k in range(3))
        else:
            normal = sphere_n
        n2 = _dot3(normal, normal)
        scale = jnp.where(n2 > 0, jax.lax.rsqrt(n2), 0.0)
        normal = tuple(c * scale for c in normal)
    return point, normal


def _irradiance_factor(scene, point, normal, t, found, column, settings, intersector, viewer) -> Array:
    """``max(r . n, 0) / (4 pi r^2)``, 0 in shadow: eq. 4 without the light's power, ``(N,)``.

    ``viewer``: where the rays that found these points started (the camera),
    for :func:`jaxrt.accel.shadow_keep`; ``None`` culls nothing."""
    from .. import accel

    light = scene.light.position
    to_light = tuple(light[k] - point[k] for k in range(3))
    r2 = _dot3(to_light, to_light)
    inv_r = jax.lax.rsqrt(r2)
    cos = jnp.maximum(_dot3(tuple(c * inv_r for c in to_light), normal), 0.0)
    g = cos / (4 * jnp.pi * r2)
    if not settings.shadows:
        return g
    with jax.named_scope("shadow_rays"):
        extent = jnp.where(found, column(5), 0.0)
        p_max = jnp.maximum(jnp.maximum(jnp.abs(point[0]), jnp.abs(point[1])), jnp.abs(point[2]))
        offset = jnp.maximum(jnp.maximum(p_max, t), extent) * SPAWN_EPS  # shading.spawn
        # From the light's end, as in shading.direct_light: one shared origin.
        segment = tuple(point[k] + offset * normal[k] - light[k] for k in range(3))
        keep = accel.shadow_keep(scene, light, viewer) if scene.triangles.count and viewer is not None else None
        blocked = intersector.occluded(scene, light, segment, jnp.ones_like(t), keep=keep)
    return jnp.where(blocked, 0.0, g)
