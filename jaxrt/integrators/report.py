"""The report's local shading (§2-§4): flat colour, direct light, shadows, ambient.

``local_colour`` is what a diffuse hit returns; ``radiance`` is the whole
integrator for scenes without mirrors or glass (no bounce loop is compiled).
*Which* terms are computed is decided at trace time from static settings, so
a flat-shaded frame compiles no light code and a frame without shadows
compiles no shadow rays.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array
from ..lights import RandomContext, grid_direct_light
from ..shading import Surface, direct_light, surface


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
