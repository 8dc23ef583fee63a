"""Diffuse (report §4): the local colour, direct light and ambient on the albedo."""

from __future__ import annotations

import jax.numpy as jnp

from ..sampling import cosine_hemisphere
from ..vec import V3, dot
from . import BSDFSample, Interaction, Lobes, Material, Param

ALBEDO = Param("albedo", 3, (0.75, 0.75, 0.75), 0.0, float("inf"), "linear RGB reflectance rho")


def diffuse_colour(rho: V3, D: V3, ambient, model: str) -> V3:
    """The local colour of a diffuse point from its direct light ``D``:
    ``rho (D + N)`` (report, eq. 4-5) or ``rho (D / pi + N)`` (physical: Lambert's
    ``rho / pi`` times the irradiance ``D`` of a point light of intensity
    ``P / 4 pi``, plus the ambient constant)."""
    if model == "physical":
        return V3(*(r * (d / jnp.pi + a) for r, d, a in zip(rho, D, ambient)))
    return V3(*(r * (d + a) for r, d, a in zip(rho, D, ambient)))


class Diffuse(Material):
    """A Lambertian surface of albedo ``rho``; the path ends here in a Whitted integrator."""

    name = "diffuse"
    params = (ALBEDO,)

    def lobes(self, it: Interaction) -> Lobes:
        return Lobes(local=1.0)  # a constant: a diffuse-only frame multiplies by nothing

    def eval(self, it: Interaction, wi: V3) -> V3:
        cos = jnp.maximum(dot(wi, it.srf.normal), 0.0)
        return it.param("albedo") * (cos / jnp.pi)

    def pdf(self, it: Interaction, wi: V3) -> jnp.ndarray:
        return jnp.maximum(dot(wi, it.srf.normal), 0.0) / jnp.pi

    def sample(self, it: Interaction, u1, u2, u3=None) -> BSDFSample:
        wi, pdf = cosine_hemisphere(it.srf.normal, u1, u2)
        # f cos / pdf = (rho / pi) cos / (cos / pi) = rho
        return BSDFSample(wi, it.param("albedo"), pdf, jnp.zeros_like(pdf, bool))
