"""Semi-specular (report §10, eq. 13 as printed): ``r`` of the local colour plus a
mirror reflection of weight ``1 - r``."""

from __future__ import annotations

import jax.numpy as jnp

from .. import optics
from ..vec import V3, where
from . import BSDFSample, Interaction, Lobes, Material, Param
from .diffuse import ALBEDO, Diffuse

REFLECTANCE = Param("reflectance", 1, 0.8, 0.0, 1.0, "share r of the local colour (eq. 13)")


class SemiSpecular(Material):
    """§10's semi-specular surface (eq. 13 as printed): ``r`` of the local colour plus ``1 - r``
    of the mirror reflection."""

    name = "semi_specular"
    params = (ALBEDO, REFLECTANCE)
    continues = True

    def lobes(self, it: Interaction) -> Lobes:
        r = it.param("reflectance")
        return Lobes(local=r, reflect=1.0 - r)

    # As a BSDF: the blend r * diffuse + (1 - r) * mirror, sampled by choosing a
    # lobe with those probabilities (so each lobe's weight is its own).
    def eval(self, it: Interaction, wi: V3) -> V3:
        return Diffuse().eval(it, wi) * it.param("reflectance")

    def pdf(self, it: Interaction, wi: V3):
        return Diffuse().pdf(it, wi) * it.param("reflectance")

    def smooth_share(self, it: Interaction):
        return jnp.broadcast_to(it.param("reflectance"), it.d.x.shape)

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        r = it.param("reflectance")
        diffuse = u1 < r
        u1 = jnp.where(diffuse, u1 / jnp.where(r > 0, r, 1.0), (u1 - r) / jnp.where(r < 1, 1.0 - r, 1.0))
        d = Diffuse().sample(it, jnp.clip(u1, 0.0, 1.0 - 2.0**-24), u2)
        one = jnp.ones_like(r)
        mirror = optics.reflect(it.d, it.srf.normal)
        return BSDFSample(where(diffuse, d.direction, mirror), where(diffuse, d.weight, V3(one, one, one)),
                          jnp.where(diffuse, d.pdf * r, 0.0), ~diffuse)
