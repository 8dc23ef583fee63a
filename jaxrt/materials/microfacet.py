"""The GGX (Trowbridge-Reitz) microfacet distribution, its Smith shadowing and visible-normal sampling.

Everything here works in a *local frame*: a :class:`jaxrt.vec.V3` whose
``z`` is the cosine to the shading normal. :func:`frame`, :func:`to_local`
and :func:`to_world` move between that frame and world space. The rough
kinds (:mod:`~jaxrt.materials.conductor`, :mod:`~jaxrt.materials.dielectric`)
build on these functions and nothing else:

* :func:`ggx_d`: ``D(m) = alpha^2 / (pi (cos^2 (alpha^2 - 1) + 1)^2)``, normalised
  so that ``int D(m) cos theta_m dm = 1`` (Walter et al., "Microfacet Models for
  Refraction through Rough Surfaces", EGSR 2007, eq. 33);
* :func:`smith_g1`, :func:`smith_g2`: Smith's masking ``G1 = 1 / (1 + Lambda)`` and the
  height-correlated masking-shadowing ``G2 = 1 / (1 + Lambda(wo) + Lambda(wi))``,
  ``Lambda = (sqrt(1 + alpha^2 tan^2) - 1) / 2`` (Heitz, "Understanding the
  Masking-Shadowing Function", JCGT 2014);
* :func:`sample_visible_normal`: a normal drawn from the distribution of
  normals visible from ``wo``, ``D_wo(m) = G1(wo) max(0, wo.m) D(m) / cos theta_o``
  (Heitz, "Sampling the GGX Distribution of Visible Normals", JCGT 2018), with
  density :func:`visible_normal_pdf`.

``alpha`` below :data:`SMOOTH_ALPHA` is treated as a smooth (delta) surface
by the kinds, as pbrt-v4's ``TrowbridgeReitzDistribution::EffectivelySmooth``
does: in float32 the lobe of a smaller ``alpha`` is narrower than the
directions can resolve.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array
from ..optics import sqrt_positive
from ..sampling import orthonormal_basis
from ..vec import V3, dot

#: Below this GGX ``alpha`` a rough kind answers as its smooth counterpart (pbrt-v4's threshold).
SMOOTH_ALPHA = 1e-3


def frame(n: V3) -> tuple[V3, V3, V3]:
    """``(s, t, n)``: a right-handed orthonormal frame about unit ``n`` (:func:`jaxrt.sampling.orthonormal_basis`)."""
    s, t = orthonormal_basis(n)
    return s, t, n


def to_local(v: V3, f: tuple[V3, V3, V3]) -> V3:
    """World direction ``v`` in the frame ``f`` (``z`` along its normal)."""
    s, t, n = f
    return V3(dot(v, s), dot(v, t), dot(v, n))


def to_world(v: V3, f: tuple[V3, V3, V3]) -> V3:
    """Local direction ``v`` back in world space."""
    s, t, n = f
    return s * v.x + t * v.y + n * v.z


def normalize(v: V3) -> V3:
    """``v / |v|`` (zero stays zero)."""
    n2 = dot(v, v)
    return v * jnp.where(n2 > 0, 1.0 / jnp.sqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)


def ggx_d(m: V3, alpha: Array) -> Array:
    """GGX normal distribution ``D(m)`` of local unit half-vector ``m`` (0 below the surface)."""
    a2 = alpha * alpha
    c2 = m.z * m.z
    den = c2 * (a2 - 1.0) + 1.0
    return jnp.where(m.z > 0, a2 / (jnp.pi * den * den), 0.0)


def _root(w: V3, alpha: Array) -> Array:
    """``sqrt(cos^2 + alpha^2 sin^2)`` of local ``w``: ``|cos| sqrt(1 + alpha^2 tan^2)`` without dividing."""
    return sqrt_positive(w.z * w.z + alpha * alpha * (w.x * w.x + w.y * w.y))  # 0 for a zero w, finite slope


def smith_g1(w: V3, alpha: Array) -> Array:
    """Smith masking ``1 / (1 + Lambda(w))`` of local unit ``w`` (either hemisphere: ``|cos|``)."""
    c = jnp.abs(w.z)
    den = c + _root(w, alpha)
    return jnp.where(den > 0, 2.0 * c / jnp.where(den > 0, den, 1.0), 0.0)


def smith_g2(wo: V3, wi: V3, alpha: Array) -> Array:
    """Height-correlated masking-shadowing ``1 / (1 + Lambda(wo) + Lambda(wi))`` of local unit directions.

    Written as ``2 |co| |ci| / (|ci| r_o + |co| r_i)`` with ``r = sqrt(cos^2 + alpha^2 sin^2)``,
    which is the same number and finite at grazing angles.
    """
    co, ci = jnp.abs(wo.z), jnp.abs(wi.z)
    den = ci * _root(wo, alpha) + co * _root(wi, alpha)
    return jnp.where(den > 0, 2.0 * co * ci / jnp.where(den > 0, den, 1.0), 0.0)


def sample_visible_normal(wo: V3, alpha: Array, u1: Array, u2: Array) -> V3:
    """A local microfacet normal from ``D_wo`` for local unit ``wo`` with ``wo.z > 0`` (Heitz 2018, listing 1).

    Stretch ``wo`` to the hemisphere configuration, sample the projected disk
    of the unit hemisphere (a disk warped toward the visible half), and
    unstretch the normal.
    """
    vh = normalize(V3(alpha * wo.x, alpha * wo.y, wo.z))
    lensq = vh.x * vh.x + vh.y * vh.y
    inv = jnp.where(lensq > 0, 1.0 / jnp.sqrt(jnp.where(lensq > 0, lensq, 1.0)), 0.0)
    one, zero = jnp.ones_like(lensq), jnp.zeros_like(lensq)
    t1 = V3(jnp.where(lensq > 0, -vh.y * inv, one), jnp.where(lensq > 0, vh.x * inv, zero), zero)
    t2 = V3(vh.y * t1.z - vh.z * t1.y, vh.z * t1.x - vh.x * t1.z, vh.x * t1.y - vh.y * t1.x)  # vh x t1
    r = jnp.sqrt(u1)
    phi = 2.0 * jnp.pi * u2
    p1, p2 = r * jnp.cos(phi), r * jnp.sin(phi)
    s = 0.5 * (1.0 + vh.z)
    p2 = (1.0 - s) * sqrt_positive(1.0 - p1 * p1) + s * p2
    nh = t1 * p1 + t2 * p2 + vh * sqrt_positive(1.0 - p1 * p1 - p2 * p2)
    return normalize(V3(alpha * nh.x, alpha * nh.y, jnp.maximum(nh.z, 0.0)))


def visible_normal_pdf(wo: V3, m: V3, alpha: Array) -> Array:
    """Density of :func:`sample_visible_normal` at local ``m``: ``G1(wo) max(0, wo.m) D(m) / cos theta_o``."""
    c = jnp.where(wo.z > 0, wo.z, 1.0)
    return jnp.where(wo.z > 0, smith_g1(wo, alpha) * jnp.maximum(dot(wo, m), 0.0) * ggx_d(m, alpha) / c, 0.0)
