"""Dielectrics for radiance transport: a smooth one (exact Fresnel) and a rough one (GGX, Walter et al. 2007).

Both read ``ior`` (the inside's index; the outside is 1) and the refraction
geometry of the hit (:class:`jaxrt.optics.Refraction`: ``eta = n_from / n_to``
seen from the incoming ray's side).

**Radiance scaling.** Radiance divided by ``n^2`` is what is conserved along
a ray crossing a boundary (the ``n^2`` law: a solid angle shrinks by
``(n_from / n_to)^2`` on refraction), so the transmitted part of a path
carries ``eta^2 = (n_from / n_to)^2`` besides the Fresnel transmittance,
as pbrt-v4 (``TransportMode::Radiance``) and Mitsuba 3 do. A camera path
entering glass of index 1.52 is weighted ``(1 / 1.52)^2 = 0.43``, one leaving
it ``2.31``, so a path that goes in and comes out again is unscaled. The
scaling lives in :meth:`~jaxrt.materials.Material.sample` and ``eval`` (the
BSDF queries of a path tracer); :meth:`lobes` (Whitted) gives the plain
Fresnel shares ``R``, ``1 - R``, as the report's ``glass_fresnel`` does.

Smooth: reflection with probability ``R = F(cos_i, eta)`` and weight 1,
refraction with probability ``1 - R`` and weight ``eta^2``.

Rough: ``m`` from the visible normals of ``wo``; reflection with probability
``F(wo.m)`` (weight ``G2 / G1``), refraction about ``m`` otherwise (weight
``eta^2 G2 / G1``); in general

``f_r = F D G2 / (4 |cos_o| |cos_i|)``,
``f_t = eta^2 (1 - F) D G2 |wi.m| |wo.m| / (|cos_o| |cos_i| (wi.m + eta wo.m)^2)``

with ``m`` the half vector (``wo + wi`` for reflection, ``-(wo + wi / eta)``
made to face ``wo`` for refraction), Walter et al. eq. 20 and 21 in pbrt-v4's
form. The lobe choice needs a third uniform after the microfacet: ``u3``
(:func:`jaxrt.materials.third_uniform` when an integrator gives two).
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import optics
from ..vec import V3, dot, where
from . import BSDFSample, Interaction, Lobes, Material, third_uniform
from . import microfacet as mf
from .conductor import ALPHA
from .glass import IOR


def _one(x):
    return V3(x, x, x)


class Dielectric(Material):
    """A smooth dielectric boundary of index ``ior``: exact Fresnel split, ``eta^2`` on refraction."""

    name = "dielectric"
    params = (IOR,)
    continues = True
    refracts = True

    def _alpha(self, it: Interaction):
        return 0.0

    def lobes(self, it: Interaction) -> Lobes:
        R = optics.fresnel_dielectric(it.refraction.cos_i, it.refraction.eta).r
        return Lobes(reflect=R, refract=1.0 - R)

    def _geometry(self, it: Interaction, wi: V3):
        """Local ``wo``, ``wi``, the half vector ``m`` facing ``wo``, and whether ``wi`` is reflected."""
        f = mf.frame(it.refraction.normal)
        wo, wl = mf.to_local(-it.d, f), mf.to_local(wi, f)
        eta = it.refraction.eta
        reflected = wl.z > 0
        h = where(reflected, wo + wl, wo + wl * (1.0 / eta))  # 1 / eta = n_to / n_from
        m = mf.normalize(h)
        m = where(m.z < 0, -m, m)
        return wo, wl, m, reflected

    def _eval_pdf(self, it: Interaction, wi: V3):
        alpha = self._alpha(it)
        eta = it.refraction.eta
        wo, wl, m, reflected = self._geometry(it, wi)
        om, im = dot(wo, m), dot(wl, m)
        # The half vector must see both directions from their own sides (pbrt-v4's backfacing test).
        ok = (wo.z > 0) & (wl.z != 0) & (om > 0) & jnp.where(reflected, im > 0, im < 0) & (alpha >= mf.SMOOTH_ALPHA)
        F = optics.fresnel_dielectric(om, eta).r
        D, G2, G1 = mf.ggx_d(m, alpha), mf.smith_g2(wo, wl, alpha), mf.smith_g1(wo, alpha)
        cos_o = jnp.where(wo.z > 0, wo.z, 1.0)
        den = im + om * eta  # (wi.m + wo.m / etap) with etap = 1 / eta
        den2 = jnp.where(den != 0, den * den, 1.0)
        fr = F * D * G2 / (4.0 * cos_o)
        ft = (eta * eta) * (1.0 - F) * D * G2 * jnp.abs(im) * om / (cos_o * den2)
        pr = F * G1 * D / (4.0 * cos_o)
        pt = (1.0 - F) * G1 * om * D / cos_o * jnp.abs(im) / den2
        fcos = jnp.where(ok, jnp.where(reflected, fr, ft), 0.0)
        pdf = jnp.where(ok, jnp.where(reflected, pr, pt), 0.0)
        return fcos, pdf

    def eval(self, it: Interaction, wi: V3) -> V3:
        if isinstance(self._alpha(it), float):
            z = jnp.zeros_like(it.srf.t)
            return V3(z, z, z)
        return _one(self._eval_pdf(it, wi)[0])

    def pdf(self, it: Interaction, wi: V3):
        if isinstance(self._alpha(it), float):
            return jnp.zeros_like(it.srf.t)
        return self._eval_pdf(it, wi)[1]

    def _smooth(self, it: Interaction, u1):
        r = it.refraction
        R = optics.fresnel_dielectric(r.cos_i, r.eta).r
        pick = u1 < R
        d = where(pick, optics.reflect(it.d, r.normal), r.direction)
        w = jnp.where(pick, 1.0, r.eta * r.eta)
        # eta of the sample: n_to / n_from of a refraction, 1 of a reflection (BSDFSample.eta)
        return BSDFSample(d, _one(w), jnp.zeros_like(w), jnp.ones_like(w, bool), jnp.where(pick, 1.0, 1.0 / r.eta))

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        alpha = self._alpha(it)
        smooth = self._smooth(it, u1)
        if isinstance(alpha, float):
            return smooth
        if u3 is None:
            u3 = third_uniform(u1, u2)
        eta = it.refraction.eta
        f = mf.frame(it.refraction.normal)
        wo = mf.to_local(-it.d, f)
        m = mf.sample_visible_normal(wo, jnp.maximum(alpha, mf.SMOOTH_ALPHA), u1, u2)
        om = dot(wo, m)
        F = optics.fresnel_dielectric(om, eta).r
        refl = m * (2.0 * om) - wo
        refr, tir = optics.refract(-wo, m, eta)
        pick = (u3 < F) | tir
        wl = where(pick, refl, refr)
        ok = jnp.where(pick, wl.z > 0, wl.z < 0) & (wo.z > 0)
        g = mf.smith_g2(wo, wl, alpha) / jnp.maximum(mf.smith_g1(wo, alpha), 1e-30)
        w = jnp.where(ok, g * jnp.where(pick, 1.0, eta * eta), 0.0)
        wi = mf.to_world(wl, f)
        pdf = self._eval_pdf(it, wi)[1]
        is_smooth = alpha < mf.SMOOTH_ALPHA
        return BSDFSample(where(is_smooth, smooth.direction, wi), where(is_smooth, smooth.weight, _one(w)),
                          jnp.where(is_smooth, 0.0, jnp.where(ok, pdf, 0.0)), is_smooth,
                          jnp.where(is_smooth, smooth.eta, jnp.where(pick, 1.0, 1.0 / eta)))


class RoughDielectric(Dielectric):
    """A rough dielectric boundary: GGX microfacets of roughness ``alpha`` (smooth below 1e-3)."""

    name = "rough_dielectric"
    params = (IOR, ALPHA)

    def _alpha(self, it: Interaction):
        return it.param("alpha")
