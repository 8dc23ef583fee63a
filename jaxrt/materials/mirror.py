"""A perfect mirror (report §7): all light reflects about the facing normal (eq. 7)."""

from __future__ import annotations

import jax.numpy as jnp

from .. import optics
from ..vec import V3
from . import BSDFSample, Interaction, Lobes, Material


class Mirror(Material):
    """A perfect mirror (§7): all light reflected about the facing normal (eq. 7)."""

    name = "mirror"
    continues = True

    def lobes(self, it: Interaction) -> Lobes:
        return Lobes(reflect=1.0)

    def eval(self, it: Interaction, wi: V3) -> V3:
        z = jnp.zeros_like(it.srf.t)
        return V3(z, z, z)  # a delta lobe: zero for any given direction

    def pdf(self, it: Interaction, wi: V3):
        return jnp.zeros_like(it.srf.t)

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        one = jnp.ones_like(it.srf.t)
        return BSDFSample(optics.reflect(it.d, it.srf.normal), V3(one, one, one), jnp.zeros_like(one),
                          jnp.ones_like(one, bool))
