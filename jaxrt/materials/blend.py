"""A blend of two kinds: ``r f_1 + (1 - r) f_2`` (Mitsuba 3's ``blendbsdf``), here diffuse and rough conductor.

``blend`` is the physical counterpart of the report's semi-specular surface
(§10, eq. 13 as printed: ``r`` of the local colour plus ``1 - r`` of a mirror
reflection): ``reflectance`` ``r`` of a Lambertian lobe of ``albedo`` plus ``1 - r``
of a :class:`~jaxrt.materials.conductor.RoughConductor` (``eta``, ``k``,
``specular``, ``alpha``, ``metal=``). With its conductor's defaults
(``metal="none"``: reflectance 1 at every angle) and ``alpha=0`` it *is*
``semi_specular`` (the same samples, weights and pdfs; ``tests/test_bsdf.py``
checks it); ``alpha > 0`` blurs the mirror part into a GGX highlight, and a
metal colours it.

Sampling picks the first kind with probability ``r`` (``u1`` rescaled for
the chosen kind, so each gets a full uniform); a smooth (delta) sample keeps
its kind's weight; a rough one is weighted by the whole blend,
``(r f_1 + (1 - r) f_2) cos / (r p_1 + (1 - r) p_2)``, so the two lobes share
directions as a mixture should. Whitted: the two kinds' lobes blended with
the same shares.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..vec import V3, where
from . import BSDFSample, Interaction, Lobes, Material
from .conductor import RoughConductor
from .diffuse import Diffuse
from .semi_specular import REFLECTANCE


def _mix(a, b, r):
    if a is None and b is None:
        return None
    a = 0.0 if a is None else a
    b = 0.0 if b is None else b
    return r * a + (1.0 - r) * b


class Blend(Material):
    """``reflectance`` ``r`` of ``first`` plus ``1 - r`` of ``second`` (default: diffuse and rough conductor)."""

    name = "blend"

    def __init__(self, first: Material | None = None, second: Material | None = None, weight=REFLECTANCE):
        self.first = Diffuse() if first is None else first
        self.second = RoughConductor() if second is None else second
        self.weight = weight
        seen: dict = {}
        for p in (weight, *self.first.params, *self.second.params):
            seen.setdefault(p.name, p)
        self.params = tuple(seen.values())
        self.continues = self.first.continues or self.second.continues
        self.refracts = self.first.refracts or self.second.refracts
        self.presets = {**self.first.presets, **self.second.presets}

    def lobes(self, it: Interaction) -> Lobes:
        r = it.param(self.weight.name)
        a, b = self.first.lobes(it), self.second.lobes(it)
        return Lobes(_mix(a.local, b.local, r), _mix(a.reflect, b.reflect, r), _mix(a.refract, b.refract, r))

    def eval(self, it: Interaction, wi: V3) -> V3:
        r = it.param(self.weight.name)
        return self.first.eval(it, wi) * r + self.second.eval(it, wi) * (1.0 - r)

    def pdf(self, it: Interaction, wi: V3):
        r = it.param(self.weight.name)
        return r * self.first.pdf(it, wi) + (1.0 - r) * self.second.pdf(it, wi)

    def smooth_share(self, it: Interaction):
        r = it.param(self.weight.name)
        return r * self.first.smooth_share(it) + (1.0 - r) * self.second.smooth_share(it)

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        r = it.param(self.weight.name)
        first = u1 < r
        u = jnp.where(first, u1 / jnp.where(r > 0, r, 1.0), (u1 - r) / jnp.where(r < 1, 1.0 - r, 1.0))
        u = jnp.clip(u, 0.0, 1.0 - 2.0**-24)
        a, b = self.first.sample(it, u, u2, u3), self.second.sample(it, u, u2, u3)
        s = BSDFSample(where(first, a.direction, b.direction), where(first, a.weight, b.weight),
                       jnp.where(first, a.pdf, b.pdf), jnp.where(first, a.delta, b.delta))
        f = self.eval(it, s.direction)
        pdf = self.pdf(it, s.direction)
        rough = where(pdf > 0, f * (1.0 / jnp.where(pdf > 0, pdf, 1.0)), V3(*(jnp.zeros_like(pdf),) * 3))
        return BSDFSample(s.direction, where(s.delta, s.weight, rough), jnp.where(s.delta, 0.0, pdf), s.delta)
