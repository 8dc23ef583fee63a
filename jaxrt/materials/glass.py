"""Glass (report §8, §10): refraction only, or refraction and reflection weighted by Fresnel.

``glass`` (§8) refracts all light (less ``absorption`` on entering: the
report's 5 % smoked glass) and reflects all of it under total internal
reflection. ``glass_fresnel`` (§10, eq. 12) splits it: refraction ``T`` and
reflection ``1 - T``, with ``T`` the report's eq. 8 number used as a
transmittance (``model="report"``) or one minus the exact Fresnel
reflectance (``model="physical"``).
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import optics
from ..vec import V3, where
from . import BSDFSample, Interaction, Lobes, Material, Param

IOR = Param("ior", 1, 1.52, 1.0, float("inf"), "index of refraction (the outside is 1)")
ABSORPTION = Param("absorption", 1, 0.0, 0.0, 1.0, "share of refracted light lost on entering")


def _loss(it: Interaction):
    return jnp.where(it.refraction.entering, it.param("absorption"), 0.0)


def transmittance(it: Interaction):
    """``T`` of eq. 12 (report) or ``1 - R`` exact Fresnel (physical); 0 under total internal reflection."""
    r = it.refraction
    if it.model == "physical":
        T = 1.0 - optics.fresnel_dielectric(r.cos_i, r.eta).r
    else:  # the report's eq. 8 number used as a transmittance (eq. 12)
        T = jnp.clip(optics.cos2_transmitted(r.cos_i, r.eta), 0.0, 1.0)
    return jnp.where(r.tir, 0.0, T)


class _Dielectric(Material):
    params = (IOR, ABSORPTION)
    continues = True
    refracts = True

    def eval(self, it: Interaction, wi: V3) -> V3:
        z = jnp.zeros_like(it.srf.t)
        return V3(z, z, z)  # delta lobes only

    def pdf(self, it: Interaction, wi: V3):
        return jnp.zeros_like(it.srf.t)

    def _split(self, it: Interaction):
        """``(reflect, refract)`` weights."""
        raise NotImplementedError

    def lobes(self, it: Interaction) -> Lobes:
        reflect, refract = self._split(it)
        return Lobes(reflect=reflect, refract=refract)

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        """One of the two delta lobes, chosen in proportion to its weight; the weight is their sum.

        In the physical model a refraction carries radiance, which is
        ``(n_to / n_from)^2`` times denser on the far side: its weight is
        divided by that (``r.eta = n_from / n_to``, so multiplied by
        ``eta^2``), and the sample's ``eta`` is ``n_to / n_from``
        (pbrt-v4 ``DielectricBxDF``, Mitsuba 3 ``dielectric``).
        """
        reflect, refract = self._split(it)
        total = reflect + refract
        pick_reflect = u1 * total < reflect
        r = it.refraction
        d = where(pick_reflect, optics.reflect(it.d, it.srf.normal), r.direction)
        refracted = ~pick_reflect & ~r.tir
        if it.model == "physical":
            w = jnp.where(refracted, total * r.eta * r.eta, total)
            eta = jnp.where(refracted, 1.0 / r.eta, 1.0)
        else:
            w, eta = total, jnp.ones_like(total)
        return BSDFSample(d, V3(w, w, w), jnp.zeros_like(total), jnp.ones_like(total, bool), eta)


class Glass(_Dielectric):
    """§8 glass: refracts all light (less ``absorption`` on entering), reflects it all under TIR."""

    name = "glass"

    def _split(self, it: Interaction):
        tir = it.refraction.tir
        return jnp.where(tir, 1.0, 0.0), jnp.where(tir, 0.0, 1.0 - _loss(it))


class GlassFresnel(_Dielectric):
    """§10 glass: refraction ``T`` and reflection ``1 - T`` (eq. 12, or exact Fresnel with ``model="physical"``)."""

    name = "glass_fresnel"

    def _split(self, it: Interaction):
        T = transmittance(it)
        return 1.0 - T, T * (1.0 - _loss(it))
