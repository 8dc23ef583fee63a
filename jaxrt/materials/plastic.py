"""Plastic: a smooth dielectric coating of index ``ior`` over a diffuse base of albedo ``rho`` (Mitsuba 3's ``plastic``).

Light either reflects off the coating (a delta lobe of weight
``F_o = F(cos_o, 1 / ior)``) or enters it, scatters diffusely in the base,
bounces between base and coating (the internal diffuse Fresnel reflectance
``F_int`` of the coating, :func:`jaxrt.optics.fresnel_diffuse_reflectance`),
and leaves through the coating:

``f cos_i = (1 - F_o) (1 - F_i) / ior^2  rho / (pi (1 - F_int rho))  cos_i``

(Weidlich & Wilkie, "Arbitrarily Layered Micro-Facet Surfaces", 2007, as
Mitsuba 3's ``plastic`` with ``nonlinear=false``; the ``1 / ior^2`` is the
radiance compression into the coating, the same ``n^2`` law as
:mod:`jaxrt.materials.dielectric`). Its directional albedo
``F_o + (1 - F_o)(1 - F_int) rho / (1 - F_int rho)`` is exactly 1 for ``rho = 1``
(with ``ior^2 (1 - F_int) = 1 - F_ext``), so it conserves energy.

Sampling: the coating's reflection with probability
``P = F_o w_s / (F_o w_s + (1 - F_o)(1 - w_s))``, ``w_s = 1 / (1 + mean(rho))``
(Mitsuba's specular sampling weight), else a cosine-weighted direction.
Both sides of a surface are plastic (the normal faces the ray), as jaxrt's
``diffuse`` is; Mitsuba's is black from behind. :meth:`lobes` (Whitted):
the mirror ray ``F_o`` and the local colour ``(1 - F_o)(1 - F_int) / (1 - F_int mean(rho))``.
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import optics
from ..sampling import cosine_hemisphere
from ..vec import V3, dot, where
from . import BSDFSample, Interaction, Lobes, Material
from .diffuse import ALBEDO
from .glass import IOR


class Plastic(Material):
    """A smooth dielectric coating (``ior``) over a Lambertian base (``albedo``)."""

    name = "plastic"
    params = (ALBEDO, IOR)
    continues = True

    def _terms(self, it: Interaction):
        ior = it.param("ior")
        cos_o = jnp.clip(-dot(it.d, it.srf.normal), 0.0, 1.0)
        F_o = optics.fresnel_dielectric(cos_o, 1.0 / ior).r
        F_int = optics.fresnel_diffuse_reflectance(ior)
        rho = it.param("albedo")
        w_s = 1.0 / (1.0 + (rho.x + rho.y + rho.z) / 3.0)
        P = F_o * w_s / jnp.maximum(F_o * w_s + (1.0 - F_o) * (1.0 - w_s), 1e-30)
        return ior, cos_o, F_o, F_int, rho, P

    def lobes(self, it: Interaction) -> Lobes:
        _, _, F_o, F_int, rho, _ = self._terms(it)
        mean = (rho.x + rho.y + rho.z) / 3.0
        return Lobes(local=(1.0 - F_o) * (1.0 - F_int) / (1.0 - F_int * jnp.minimum(mean, 1.0)), reflect=F_o)

    def _eval(self, it: Interaction, wi: V3, terms):
        ior, cos_o, F_o, F_int, rho, P = terms
        cos_i = dot(wi, it.srf.normal)
        ok = (cos_i > 0) & (cos_o > 0)
        F_i = optics.fresnel_dielectric(jnp.clip(cos_i, 0.0, 1.0), 1.0 / ior).r
        s = jnp.where(ok, (1.0 - F_o) * (1.0 - F_i) / (ior * ior) * cos_i / jnp.pi, 0.0)
        f = V3(*(r / (1.0 - F_int * r) * s for r in rho))
        return f, jnp.where(ok, (1.0 - P) * cos_i / jnp.pi, 0.0)

    def eval(self, it: Interaction, wi: V3) -> V3:
        return self._eval(it, wi, self._terms(it))[0]

    def pdf(self, it: Interaction, wi: V3):
        return self._eval(it, wi, self._terms(it))[1]

    def smooth_share(self, it: Interaction):
        return 1.0 - self._terms(it)[5]  # the coat is chosen with probability P

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        terms = self._terms(it)
        _, _, F_o, _, _, P = terms
        coat = u1 < P
        u = jnp.clip((u1 - P) / jnp.where(P < 1, 1.0 - P, 1.0), 0.0, 1.0 - 2.0**-24)
        wd, _ = cosine_hemisphere(it.srf.normal, u, u2)
        f, pdf = self._eval(it, wd, terms)
        wd_weight = f * jnp.where(pdf > 0, 1.0 / jnp.where(pdf > 0, pdf, 1.0), 0.0)
        spec = F_o / jnp.where(P > 0, P, 1.0)
        mirror = optics.reflect(it.d, it.srf.normal)
        return BSDFSample(where(coat, mirror, wd), where(coat, V3(spec, spec, spec), wd_weight),
                          jnp.where(coat, 0.0, pdf), coat)
