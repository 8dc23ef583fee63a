"""What every integrator asks of a hit: the material lobes and the local colour (report §4).

:func:`lobes` asks each material kind present in the scene (a static fact)
for its :class:`jaxrt.materials.Lobes` and merges them by material row, so a
scene compiles only the kinds it uses and no integrator names a kind.
:func:`local_colour` is the report's local shading, ``rho (D + N)`` (or
Lambert's ``rho (D / pi + N)`` in the physical model), weighted by the
lobes' local share, with emitters showing their light.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import materials, optics
from .._types import Array
from ..materials import Interaction, Lobes
from ..materials.diffuse import diffuse_colour
from ..shading import Surface, direct_light
from ..vec import V3, dot, where


def kind_mask(scene, srf: Surface, kind: str) -> Array:
    """``(N,)`` bool: the hit's material is of ``kind`` (False on a miss)."""
    out = jnp.zeros(srf.material.shape, bool)
    for i in scene.materials.rows(kind):
        out = out | (srf.material == i)
    return out & srf.hit


def refracts(scene) -> bool:
    """Whether any material of the scene needs the refraction geometry (static)."""
    return any(materials.get(k).refracts for k in set(scene.materials.kinds))


def continues(scene) -> bool:
    """Whether any material of the scene spawns secondary rays (static): a Whitted
    integrator compiles no bounce loop without one."""
    return any(materials.get(k).continues for k in set(scene.materials.kinds))


def interaction(scene, srf: Surface, d: V3, model: str) -> Interaction:
    """The :class:`jaxrt.materials.Interaction` of these hits, with the refraction geometry
    when a material of the scene refracts."""
    refraction = None
    if refracts(scene):
        with jax.named_scope("refraction"):
            if srf.facing is None:
                refraction = optics.refraction(d, srf.geometric_normal, srf.param("ior"))
            else:  # a shading normal: refract about it turned outward, kept below the facet
                from ..textures import refraction_below

                outward = srf.normal * jnp.where(dot(srf.facing, srf.geometric_normal) < 0, -1.0, 1.0)
                refraction = refraction_below(optics.refraction(d, outward, srf.param("ior")), srf.facing)
    return Interaction(srf, d, model, refraction, scene)


def lobes(scene, it: Interaction) -> tuple[Lobes, Array | None]:
    """Every present kind's lobes merged by material row (``None`` where no kind has the
    lobe), and the ``(N,)`` mask of emitting hits (``None`` when no kind emits).

    ``local`` is the Python float ``1.0`` when every kind present has local
    weight one or emits (so a diffuse frame multiplies by nothing).
    """
    local = reflect = refract = emitted = emits = None
    constant_one = True
    for kind in dict.fromkeys(scene.materials.kinds):  # in table order, once each
        own = materials.get(kind).lobes(it)
        mask = kind_mask(scene, it.srf, kind)
        if own.emitted is not None:
            zero = V3(*(jnp.zeros_like(it.srf.t),) * 3)
            emitted = where(mask, own.emitted, zero if emitted is None else emitted)
            emits = mask if emits is None else emits | mask
        elif not (isinstance(own.local, float) and own.local == 1.0):
            constant_one = False
        if own.local is not None:
            local = jnp.where(mask, own.local, 0.0 if local is None else local)
        if own.reflect is not None:
            reflect = jnp.where(mask, own.reflect, 0.0 if reflect is None else reflect)
        if own.refract is not None:
            refract = jnp.where(mask, own.refract, 0.0 if refract is None else refract)
    if constant_one and local is not None:
        local = 1.0
    return Lobes(local, reflect, refract, emitted), emits


def local_colour(scene, it: Interaction, local, settings, intersector, rng=None, viewer=None) -> V3:
    """The local colour of the hits of ``it`` weighted by ``local``: flat albedo
    (``settings.shading == "flat"``, fig. 2) or the report's direct light and ambient
    (eq. 4, eq. 5) with shadows when ``settings.shadows`` (§4.2)."""
    rho = it.param("albedo")
    if settings.shading == "flat":
        colour = rho
    else:
        D = direct_light(scene, it.srf, intersector if settings.shadows else None, rng, viewer)
        colour = diffuse_colour(rho, D, scene.ambient, settings.model)
    if isinstance(local, float) and local == 1.0:
        return colour
    return colour * local


def shade_local(scene, it: Interaction, lob: Lobes, emits, settings, intersector, rng=None, viewer=None) -> V3:
    """What a hit gives its pixel now: the weighted local colour, emitters' light, the void on a miss."""
    if lob.local is not None:
        colour = local_colour(scene, it, lob.local, settings, intersector, rng, viewer)
    else:
        colour = V3(*(jnp.zeros_like(it.srf.t),) * 3)
    if emits is not None:
        colour = where(emits, lob.emitted, colour)
    void = scene.void
    return V3(*(jnp.where(it.srf.hit, c, void[k]) for k, c in enumerate(colour)))
