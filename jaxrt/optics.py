"""Reflection, refraction and Fresnel weights (report §7, §8, §10).

Every function works on any batch shape: directions and normals are
``(..., 3)``, scalars ``(...)``. Conventions: ``d`` is the incident direction
(unit, pointing *towards* the surface) and ``n`` a unit normal facing the
incoming ray (``dot(d, n) <= 0``); :func:`orient` produces that pair from a
stored normal and tells whether the ray is inside the medium.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ._types import Array, Scalar, Vec3
from .vec import dot


def reflect(d: Vec3, n: Vec3) -> Vec3:
    """Eq. 7: ``d - 2 (n.d) n``. Keeps length and the angle to ``n``; an involution."""
    return d - 2.0 * dot(n, d)[..., None] * n


class Oriented(NamedTuple):
    """A normal facing the ray, and the refractive-index ratio for the crossing."""

    normal: Vec3  # faces against d
    cos_i: Scalar  # cos of the incidence angle, >= 0
    eta: Scalar  # n_from / n_to
    entering: Array  # bool: the ray enters the medium (it was outside)


def orient(d: Vec3, n_outward: Vec3, ior: Scalar, ior_outside: Scalar = 1.0) -> Oriented:
    """The report's inside/outside flip (§8): if ``d . n > 0`` the ray is inside the
    medium, so the normal is negated and the indices swap."""
    c = dot(d, n_outward)
    entering = c < 0
    normal = jnp.where(entering[..., None], n_outward, -n_outward)
    eta = jnp.where(entering, ior_outside / ior, ior / ior_outside)
    return Oriented(normal, jnp.abs(c), eta, entering)


def cos2_transmitted(cos_i: Scalar, eta: Scalar) -> Scalar:
    """Eq. 8: ``1 - eta^2 (1 - cos^2 theta_1)``, i.e. ``cos^2`` of the refraction angle.

    Negative past the critical angle (total internal reflection). The report
    also uses this number as "the percentage of light refracted" (eq. 12);
    that is an approximation, not a Fresnel transmittance: see
    :func:`fresnel_dielectric` for the exact value.
    """
    return 1.0 - eta * eta * (1.0 - cos_i * cos_i)


def refract(d: Vec3, n: Vec3, eta: Scalar) -> tuple[Vec3, Array]:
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
    t = eta[..., None] * d + (eta * cos_i - jnp.sqrt(jnp.maximum(k, 0.0)))[..., None] * n
    return jnp.where(tir[..., None], reflect(d, n), t), tir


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
    cos_t = jnp.sqrt(jnp.maximum(k, 0.0))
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
    cos = jnp.where(eta > 1.0, jnp.sqrt(jnp.maximum(k, 0.0)), cos_i)
    return jnp.where(k <= 0, 1.0, r0 + (1.0 - r0) * (1.0 - cos) ** 5)
