"""Reflection, refraction and Fresnel weights (report §7, §8, §10).

Directions and normals are :class:`jaxrt.vec.V3` (three component arrays
of any one shape), scalars arrays of that shape. Conventions: ``d`` is the incident direction
(unit, pointing *towards* the surface) and ``n`` a unit normal facing the
incoming ray (``dot(d, n) <= 0``); :func:`orient` produces that pair from a
stored normal and tells whether the ray is inside the medium.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ._types import Array, Scalar
from .vec import V3, dot, where


def sqrt_positive(k):
    """``sqrt(max(k, 0))`` with a finite derivative everywhere (zero for ``k <= 0``).

    Written ``where(k > 0, sqrt(where(k > 0, k, 1)), 0)``: the same numbers as
    ``sqrt(max(k, 0))``, but reverse mode through ``sqrt(max(k, 0))`` at total
    internal reflection multiplies sqrt's infinite slope at 0 by max's zero
    slope, a NaN that reaches every gradient of the frame.
    """
    positive = k > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, k, 1.0)), 0.0)


def reflect(d: V3, n: V3) -> V3:
    """Eq. 7: ``d - 2 (n.d) n``. Keeps length and the angle to ``n``; an involution."""
    return d - (2.0 * dot(n, d)) * n


class Oriented(NamedTuple):
    """A normal facing the ray, and the refractive-index ratio for the crossing."""

    normal: V3  # faces against d
    cos_i: Scalar  # cos of the incidence angle, >= 0
    eta: Scalar  # n_from / n_to
    entering: Array  # bool: the ray enters the medium (it was outside)


def orient(d: V3, n_outward: V3, ior: Scalar, ior_outside: Scalar = 1.0) -> Oriented:
    """The report's inside/outside flip (§8): if ``d . n > 0`` the ray is inside the
    medium, so the normal is negated and the indices swap."""
    c = dot(d, n_outward)
    entering = c < 0
    normal = where(entering, n_outward, -n_outward)
    eta = jnp.where(entering, ior_outside / ior, ior / ior_outside)
    return Oriented(normal, jnp.abs(c), eta, entering)


class Refraction(NamedTuple):
    """The refraction geometry of a batch of hits (what :func:`refraction` returns)."""

    entering: Array  # bool: the ray enters the medium (it came from outside)
    cos_i: Scalar  # cos of the incidence angle, >= 0
    eta: Scalar  # n_from / n_to
    tir: Array  # bool: total internal reflection
    normal: V3  # the normal facing the incoming ray
    direction: V3  # the refracted direction (the mirror direction under TIR)


def refraction(d: V3, n_outward: V3, ior: Scalar) -> Refraction:
    """:func:`orient` then :func:`refract`: everything a refractive material needs, once."""
    ori = orient(d, n_outward, ior)
    direction, tir = refract(d, ori.normal, ori.eta)
    return Refraction(ori.entering, ori.cos_i, ori.eta, tir, ori.normal, direction)


def cos2_transmitted(cos_i: Scalar, eta: Scalar) -> Scalar:
    """Eq. 8: ``1 - eta^2 (1 - cos^2 theta_1)``, i.e. ``cos^2`` of the refraction angle.

    Negative past the critical angle (total internal reflection). The report
    also uses this number as "the percentage of light refracted" (eq. 12);
    that is an approximation, not a Fresnel transmittance: see
    :func:`fresnel_dielectric` for the exact value.

    Evaluated as ``(1 - eta^2) + eta^2 cos^2``: the same number, but in float32
    ``1 - cos^2`` rounds to 1 for ``cos < 1.7e-4``, which made a grazing ray
    through an ``eta = 1`` boundary (no boundary at all) totally reflected;
    this form gives ``cos^2`` there, exactly as it should.
    """
    e2 = eta * eta
    return (1.0 - e2) + e2 * (cos_i * cos_i)


def refract(d: V3, n: V3, eta: Scalar) -> tuple[V3, Array]:
    """Eq. 9 (Heckbert 1989): ``eta d + (eta cos_i - sqrt(cos2)) n`` for unit ``d``, ``n``
    with ``n`` facing the ray, ``cos_i = -d.n``.

    The report writes ``cos theta_1 = d.n``; with that sign the formula sends a
    normally incident ray backwards, so ``cos_i`` here is ``-d.n`` (Heckbert's
    convention). Returns ``(direction, tir)``: under total internal reflection
    ``tir`` is True and the direction is the mirror reflection instead, so the
    result is always a finite unit vector.
    """
    cos_i = jnp.clip(-dot(d, n), 0.0, 1.0)
    k = cos2_transmitted(cos_i, eta)
    tir = k < 0
    t = eta * d + (eta * cos_i - sqrt_positive(k)) * n
    return where(tir, reflect(d, n), t), tir


class Fresnel(NamedTuple):
    """Reflectances: ``s`` and ``p`` polarised, and their mean (unpolarised)."""

    rs: Scalar
    rp: Scalar
    r: Scalar


def fresnel_dielectric(cos_i: Scalar, eta: Scalar) -> Fresnel:
    """Exact Fresnel reflectance of a smooth dielectric boundary (``eta = n_from / n_to``).

    With ``cos_t = sqrt(1 - eta^2 sin^2 theta_i)``:
    ``rs = ((eta cos_i - cos_t) / (eta cos_i + cos_t))^2``,
    ``rp = ((cos_i - eta cos_t) / (cos_i + eta cos_t))^2`` (Born & Wolf; pbrt-v4
    ``FrDielectric``). Total internal reflection gives 1. Grazing incidence
    (``cos_i = 0``) gives 1 as the limit, without dividing by zero.
    """
    cos_i = jnp.clip(cos_i, 0.0, 1.0)
    k = cos2_transmitted(cos_i, eta)
    tir = k <= 0
    cos_t = sqrt_positive(k)
    def ratio(a, b):
        den = a + b
        return jnp.where(den > 0, (a - b) / jnp.where(den > 0, den, 1.0), 1.0)
    rs = jnp.where(tir, 1.0, jnp.square(ratio(eta * cos_i, cos_t)))
    rp = jnp.where(tir, 1.0, jnp.square(ratio(cos_i, eta * cos_t)))
    return Fresnel(rs, rp, 0.5 * (rs + rp))


def fresnel_schlick(cos_i: Scalar, eta: Scalar) -> Scalar:
    """Schlick's approximation ``R0 + (1 - R0)(1 - cos)^5``, with ``cos`` the angle on the
    less dense side (the incident one going in, the transmitted one coming out),
    and 1 under total internal reflection."""
    cos_i = jnp.clip(cos_i, 0.0, 1.0)
    r0 = jnp.square((eta - 1.0) / (eta + 1.0))
    k = cos2_transmitted(cos_i, eta)
    cos = jnp.where(eta > 1.0, sqrt_positive(k), cos_i)
    return jnp.where(k <= 0, 1.0, r0 + (1.0 - r0) * (1.0 - cos) ** 5)


def fresnel_conductor(cos_i: Scalar, eta: Scalar, k: Scalar) -> Scalar:
    """Exact unpolarised Fresnel reflectance of a smooth conductor of complex index ``eta + i k``
    (relative to the outside medium), for ``cos_i`` in ``[0, 1]``.

    The closed form of pbrt-v3 ``FrConductor`` (after Born & Wolf): with
    ``s2 = 1 - cos^2``, ``t0 = eta^2 - k^2 - s2``, ``a2b2 = sqrt(t0^2 + 4 eta^2 k^2)``,
    ``a = sqrt((a2b2 + t0) / 2)``,
    ``Rs = (a2b2 + cos^2 - 2 a cos) / (a2b2 + cos^2 + 2 a cos)`` and
    ``Rp = Rs (cos^2 a2b2 + s2^2 - 2 a cos s2) / (cos^2 a2b2 + s2^2 + 2 a cos s2)``,
    ``R = (Rs + Rp) / 2``. At normal incidence ``((eta - 1)^2 + k^2) / ((eta + 1)^2 + k^2)``;
    1 at grazing incidence; ``eta = 0, k = 1`` (Mitsuba's ``none``) reflects everything at
    every angle. Broadcasts (an RGB colour is three calls or ``(..., 3)`` arrays).
    """
    c = jnp.clip(cos_i, 0.0, 1.0)
    c2 = c * c
    s2 = 1.0 - c2
    e2, k2 = eta * eta, k * k
    t0 = e2 - k2 - s2
    a2b2 = sqrt_positive(t0 * t0 + 4.0 * e2 * k2)
    a = sqrt_positive(0.5 * (a2b2 + t0))
    t1 = a2b2 + c2
    t2 = 2.0 * a * c
    def ratio(num, den):  # 0/0 only for eta = k = 0 at normal incidence: a perfect reflector
        return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 1.0)
    rs = ratio(t1 - t2, t1 + t2)
    t3 = c2 * a2b2 + s2 * s2
    t4 = t2 * s2
    rp = rs * ratio(t3 - t4, t3 + t4)
    return 0.5 * (rs + rp)


# Gauss-Legendre nodes and weights on [0, 1] for fresnel_diffuse_reflectance: 8 points are
# 6e-8 from the exact integral for indices 1.2-2.4, below float32 rounding.
def _gauss_legendre_01(n: int = 8):
    import numpy as np

    x, w = np.polynomial.legendre.leggauss(n)
    return tuple(float(v) for v in 0.5 * (x + 1.0)), tuple(float(v) for v in 0.5 * w)


_GL_X, _GL_W = _gauss_legendre_01()


def fresnel_diffuse_reflectance(eta: Scalar) -> Scalar:
    """Hemispherical average of the Fresnel reflectance for light arriving from the ``n_from`` side
    (``eta = n_from / n_to``): ``F_dr = int_0^1 F(cos, eta) 2 cos dcos``.

    For ``eta <= 1`` (from the less dense side) the integrand is smooth and a
    8-point Gauss-Legendre rule gives it to 1e-7; for ``eta > 1`` total
    internal reflection makes it kink, so the reciprocity identity
    ``1 - F_dr(eta) = (1 - F_dr(1 / eta)) / eta^2`` (light arriving from inside
    at every angle over what reaches it from outside) is used instead. Used by
    ``plastic``'s coating (Mitsuba's ``fresnel_diffuse_reflectance`` uses
    polynomial fits of the same integral).
    """
    outer = jnp.minimum(eta, 1.0 / eta)  # the ratio seen from the less dense side
    f_out = 0.0
    for x, w in zip(_GL_X, _GL_W):
        f_out = f_out + (2.0 * w * x) * fresnel_dielectric(x, outer).r
    return jnp.where(eta <= 1.0, f_out, 1.0 - (1.0 - f_out) / (eta * eta))
