"""The light's own surface (report §11): it shows the light's power and reflects nothing."""

from __future__ import annotations

import jax.numpy as jnp

from ..vec import V3
from . import Interaction, Lobes, Material


class Emitter(Material):
    """A light's surface (§11's ceiling opening): shows the light's colour, reflects nothing."""

    name = "emitter"

    def lobes(self, it: Interaction) -> Lobes:
        p = it.scene.light.power
        one = jnp.ones_like(it.srf.t)
        return Lobes(emitted=V3(p[0] * one, p[1] * one, p[2] * one))

    def eval(self, it: Interaction, wi: V3) -> V3:
        z = jnp.zeros_like(it.srf.t)
        return V3(z, z, z)

    def pdf(self, it: Interaction, wi: V3):
        return jnp.zeros_like(it.srf.t)
