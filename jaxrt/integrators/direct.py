"""Integrator ``direct``: the report's local shading of the first hit (§2-§6, §11).

Flat colour (fig. 2), direct light from the point light or an area light's
grid (eq. 4, §11), shadows (§4.2) and the ambient term (eq. 5). *Which* terms
are computed is decided at trace time from static settings, so a flat-shaded
frame compiles no light code and a frame without shadows compiles no shadow
rays. Mirrors and glass show only their local term here (black for a mirror):
``whitted`` follows their rays.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..sampling import RandomContext
from ..shading import surface
from ..vec import V3
from . import Context, Stats
from .local import interaction, lobes, shade_local


class Direct:
    """First hit only: flat colour, or direct light with shadows and the ambient term (§2-§6, §11)."""

    name = "direct"
    description = "first hit: flat colour or direct light, shadows and ambient (report §2-§6, §11)"

    def supports(self, scene, settings) -> str | None:
        """Always ``None``: every scene can be rendered without bounces."""
        return None

    def radiance(self, scene, o: V3, d: V3, ctx: Context, return_stats: bool = False):
        """Colour of rays ``o + t d``, per component ``(N,)``, and :class:`Stats` if asked."""
        settings = ctx.settings
        hit = ctx.intersector.closest(scene, o, d, rows=ctx.rows)
        srf = surface(scene, o, d, hit)
        it = interaction(scene, srf, d, settings.model)
        lob, emits = lobes(scene, it)
        rng = RandomContext(ctx.seed, ctx.pixel, ctx.sample, 0)
        colour = shade_local(scene, it, lob, emits, settings, ctx.intersector, rng, ctx.viewer)
        if return_stats:
            n = srf.t.shape[0]
            return colour, Stats(jnp.zeros(n, jnp.int32), jnp.ones(n, jnp.int32))
        return colour
