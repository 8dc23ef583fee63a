"""A light's surface: the report's §11 ceiling opening, and the physical model's area lights.

In the report's model (the Whitted integrators) it shows the light's power and
reflects nothing. In the physical model (:mod:`jaxrt.integrators.path`) any
triangle, mesh or sphere of this kind is an area light: a Lambertian emitter
of radiance ``radiance`` (linear RGB, W sr^-1 m^-2 in scene units) on the side
its geometric normal points to (triangles: ``cross(v2 - v0, v1 - v0)``,
spheres: outwards), on both sides with ``two_sided=1``, as Mitsuba 3's
``area`` emitter; its BSDF is black. :mod:`jaxrt.emitters` samples it.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..vec import V3
from . import BSDFSample, Interaction, Lobes, Material, Param

RADIANCE = Param("radiance", 3, (1.0, 1.0, 1.0), 0.0, float("inf"),
                 "emitted linear RGB radiance of an area light (physical model)")
TWO_SIDED = Param("two_sided", 1, 0.0, 0.0, 1.0, "1: the area light emits on both sides (physical model)")


class Emitter(Material):
    """A light's surface (§11's ceiling opening): shows the light's colour, reflects nothing."""

    name = "emitter"
    params = (RADIANCE, TWO_SIDED)

    def lobes(self, it: Interaction) -> Lobes:
        p = it.scene.light.power
        one = jnp.ones_like(it.srf.t)
        return Lobes(emitted=V3(p[0] * one, p[1] * one, p[2] * one))

    def eval(self, it: Interaction, wi: V3) -> V3:
        z = jnp.zeros_like(it.srf.t)
        return V3(z, z, z)

    def pdf(self, it: Interaction, wi: V3):
        return jnp.zeros_like(it.srf.t)

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        """A black BSDF: weight 0 (the path ends here)."""
        z = jnp.zeros_like(it.srf.t)
        return BSDFSample(it.srf.normal, V3(z, z, z), z, jnp.zeros_like(z, bool))
