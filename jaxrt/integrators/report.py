"""The report's shading model (§2-§4): flat colour, direct light, shadows, ambient.

``radiance`` maps a batch of rays to linear RGB. Everything about *which*
terms are computed is decided at trace time from static settings and static
scene facts, so a flat-shaded frame compiles no light code and a frame without
shadows compiles no shadow rays.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array
from ..shading import direct_light, surface


def radiance(scene, o: Array, d: Array, settings, intersector) -> Array:
    """Colour of rays ``o + t d`` (``o (N, 3)``, unit ``d (N, 3)``) -> ``(N, 3)``.

    * ``settings.shading == "flat"``: the albedo of the closest hit (fig. 2);
    * ``"direct"``: ``rho * (D + N)`` (eq. 4, eq. 5) with ``D = 0`` in shadow
      when ``settings.shadows``; ``N`` is ``scene.ambient`` (zero for figs. 7-13).
    """
    srf = surface(scene, o, d, intersector.closest(scene, o, d))
    rho = scene.materials.albedo[srf.material]
    if settings.shading == "flat":
        colour = rho
    else:
        D = direct_light(scene, srf, intersector if settings.shadows else None)
        colour = rho * (D + scene.ambient)
    return jnp.where(srf.hit[:, None], colour, scene.void)
