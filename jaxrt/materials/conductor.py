"""Conductors: a smooth metal (exact conductor Fresnel) and a rough one (GGX microfacets).

``conductor`` reflects about the facing normal with the Fresnel reflectance
of a complex index ``eta + i k`` per RGB channel (:func:`jaxrt.optics.fresnel_conductor`),
times a ``specular`` tint (Mitsuba's ``specular_reflectance``).
``rough_conductor`` is the Cook-Torrance microfacet model with GGX normals
(Walter et al. 2007):

``f(wo, wi) = F(wo.m) D(m) G2(wo, wi) / (4 cos_o cos_i)``, ``m = (wo + wi) / |wo + wi|``,

sampled with visible normals (Heitz 2018), so that the weight of a sample is
``F(wo.m) G2 / G1(wo)`` (:mod:`jaxrt.materials.microfacet`). Named metals
(``metal="gold"``, ``"copper"``, ``"silver"``, ``"aluminium"``, ``"none"``) fill ``eta``
and ``k`` from :data:`jaxrt.materials.metals.METALS`; ``"none"`` (the default
``eta = 0, k = 1``) reflects everything, as Mitsuba's ``material="none"``.

Whitted integrators carry one scalar weight per child ray, so :meth:`lobes`
gives the mirror ray the channel mean of ``specular * F(cos_o)``; a metal's
colour and its rough highlight need the path integrator.
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import optics
from ..vec import V3, dot, where
from . import BSDFSample, Interaction, Lobes, Material, Param
from . import microfacet as mf
from .metals import METALS

ETA = Param("eta", 3, (0.0, 0.0, 0.0), 0.0, float("inf"), "real part of a conductor's complex index, per RGB channel",
            "use the real part of the metal's index (>= 0), e.g. metal=\"gold\" fills it")
K = Param("k", 3, (1.0, 1.0, 1.0), 0.0, float("inf"), "extinction coefficient of a conductor, per RGB channel",
          "use the metal's extinction coefficient (>= 0), e.g. metal=\"gold\" fills it")
SPECULAR = Param("specular", 3, (1.0, 1.0, 1.0), 0.0, 1.0, "tint multiplying a conductor's Fresnel reflectance",
                 "use a colour with components in [0, 1]")
ALPHA = Param("alpha", 1, 0.1, 0.0, 1.0, "GGX roughness alpha (Mitsuba's alpha; below 1e-3 smooth)",
              "use a GGX alpha in [0, 1] (0 is smooth, 0.1 glossy, 0.5 very rough)")

#: ``metal=`` names for scenes: each fills ``eta`` and ``k``.
METAL_PRESETS = {"metal": {name: dict(v) for name, v in METALS.items()}}


def fresnel(it: Interaction, cos: jnp.ndarray) -> V3:
    """``specular * F(cos)`` per channel for the hit's ``eta``, ``k`` (a :class:`V3`)."""
    eta, k, tint = it.param("eta"), it.param("k"), it.param("specular")
    return V3(*(t * optics.fresnel_conductor(cos, e, kk) for e, kk, t in zip(eta, k, tint)))


def _mean(c: V3):
    return (c.x + c.y + c.z) / 3.0


class Conductor(Material):
    """A smooth metal: all light reflected about the facing normal, weighted by the conductor Fresnel."""

    name = "conductor"
    params = (ETA, K, SPECULAR)
    continues = True
    presets = METAL_PRESETS

    def _alpha(self, it: Interaction):
        """GGX alpha per hit, or the Python float 0 for a smooth kind (no microfacet code)."""
        return 0.0

    def lobes(self, it: Interaction) -> Lobes:
        cos_o = jnp.clip(-dot(it.d, it.srf.normal), 0.0, 1.0)
        return Lobes(reflect=_mean(fresnel(it, cos_o)))

    def eval(self, it: Interaction, wi: V3) -> V3:
        alpha = self._alpha(it)
        z = jnp.zeros_like(it.srf.t)
        if isinstance(alpha, float):
            return V3(z, z, z)  # a delta lobe
        f = mf.frame(it.srf.normal)
        wo, wl = mf.to_local(-it.d, f), mf.to_local(wi, f)
        m = mf.normalize(wo + wl)
        ok = (wo.z > 0) & (wl.z > 0) & (alpha >= mf.SMOOTH_ALPHA)
        # f cos_i = F D G2 / (4 cos_o)
        s = mf.ggx_d(m, alpha) * mf.smith_g2(wo, wl, alpha) / (4.0 * jnp.where(wo.z > 0, wo.z, 1.0))
        s = jnp.where(ok, s, 0.0)
        return fresnel(it, jnp.clip(dot(wo, m), 0.0, 1.0)) * s

    def pdf(self, it: Interaction, wi: V3):
        alpha = self._alpha(it)
        if isinstance(alpha, float):
            return jnp.zeros_like(it.srf.t)
        f = mf.frame(it.srf.normal)
        wo, wl = mf.to_local(-it.d, f), mf.to_local(wi, f)
        m = mf.normalize(wo + wl)
        ok = (wo.z > 0) & (wl.z > 0) & (alpha >= mf.SMOOTH_ALPHA)
        # D_wo(m) / (4 wo.m) = G1(wo) D(m) / (4 cos_o)
        p = mf.smith_g1(wo, alpha) * mf.ggx_d(m, alpha) / (4.0 * jnp.where(wo.z > 0, wo.z, 1.0))
        return jnp.where(ok, p, 0.0)

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        alpha = self._alpha(it)
        n = it.srf.normal
        mirror = optics.reflect(it.d, n)
        cos_o = jnp.clip(-dot(it.d, n), 0.0, 1.0)
        if isinstance(alpha, float):
            return BSDFSample(mirror, fresnel(it, cos_o), jnp.zeros_like(cos_o), jnp.ones_like(cos_o, bool))
        f = mf.frame(n)
        wo = mf.to_local(-it.d, f)
        m = mf.sample_visible_normal(wo, jnp.maximum(alpha, mf.SMOOTH_ALPHA), u1, u2)
        wl = m * (2.0 * dot(wo, m)) - wo
        ok = (wo.z > 0) & (wl.z > 0)
        g = mf.smith_g2(wo, wl, alpha) / jnp.maximum(mf.smith_g1(wo, alpha), 1e-30)
        rough_w = fresnel(it, jnp.clip(dot(wo, m), 0.0, 1.0)) * jnp.where(ok, g, 0.0)
        p = jnp.where(ok, mf.smith_g1(wo, alpha) * mf.ggx_d(m, alpha) / (4.0 * jnp.where(wo.z > 0, wo.z, 1.0)), 0.0)
        smooth = alpha < mf.SMOOTH_ALPHA
        return BSDFSample(where(smooth, mirror, mf.to_world(wl, f)), where(smooth, fresnel(it, cos_o), rough_w),
                          jnp.where(smooth, 0.0, p), smooth)


class RoughConductor(Conductor):
    """A rough metal: GGX microfacets of roughness ``alpha`` with the conductor Fresnel (smooth below 1e-3)."""

    name = "rough_conductor"
    params = (ETA, K, SPECULAR, ALPHA)

    def _alpha(self, it: Interaction):
        return it.param("alpha")
