"""Emitters of the physical model: what a path tracer samples for next-event estimation.

Three kinds, one small registry (:data:`REGISTRY`), each a run of *slots* in
one discrete distribution over every light of the scene:

* ``area``: every primitive whose material is an ``emitter``
  (:mod:`jaxrt.materials.emitter`), triangles then spheres in the hit
  table's order. A triangle is sampled uniformly by area; a sphere seen from
  outside by the cone it subtends (spherical-cap sampling, pbrt-v4
  ``Sphere::Sample(ctx)``), from inside uniformly by area. One-sided unless
  the material says ``two_sided``, as in Mitsuba 3.
* ``point``: the report's isotropic point light of power ``P`` (intensity
  ``P / 4 pi``), a delta light. It is a light of the physical model only when
  the scene has no ``emitter`` material: the course box with its ceiling
  opening puts its power into the opening (``docs/scenes.md``).
* ``environment``: the scene's ``void`` colour as constant radiance from
  every direction, sampled uniformly over the sphere.

A light is chosen with probability proportional to an estimate of its power
(``pi A L`` for an area light, ``P`` for the point light, ``pi L 4 pi R^2``
for the environment, ``R`` the scene's bounding radius), so a dark light is
never chosen. Everything here is traced: moving or recolouring a light never
recompiles; which kinds are present is static.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from . import materials
from ._types import Array
from .sampling import orthonormal_basis, uniform_sphere
from .shading import FIRST_PARAM, primitive_materials
from .vec import V3, cross, dot

#: Shadow segments to a sampled light point stop this share short of it, so the
#: light's own surface (at t = 1, up to float32 rounding) does not block it.
SHADOW_END = 1.0 - 2.0**-12


class LightTable(NamedTuple):
    """The scene's lights as one discrete distribution (built by :func:`light_table`).

    ``cdf (K,)``: cumulative power over the slots (area emitters, then the
    point light, then the environment, where present); ``pmf (K,)`` each
    slot's probability; ``area (P,)`` every primitive's area; ``radius``
    the scene's bounding radius (for environment shadow rays); ``slots``
    static ``{kind: (first slot, count)}``.
    """

    cdf: Array
    pmf: Array
    area: Array
    radius: Array
    slots: dict


class LightSample(NamedTuple):
    """A light sample seen from points ``x`` (all leaves ``(B,)``).

    ``direction``: unit, from ``x`` to the light; ``end``: the point the
    shadow ray runs to (on the light, or past the scene for the environment),
    traced as ``o + t (end - o)`` with ``t`` in ``(0, t_max)``; ``radiance``: the light arriving along ``direction`` (``L_e``, or
    ``I / r^2`` for the point light); ``pdf``: solid-angle density including
    the choice of the light (for the point light, the choice alone);
    ``delta``: a delta light (no BSDF sampling can find it).
    """

    direction: V3
    end: V3
    t_max: Array
    radiance: V3
    pdf: Array
    delta: Array


def _mean(c) -> Array:
    return (c[0] + c[1] + c[2]) / 3.0


def emission_params(scene, table: Array, prim: Array) -> tuple[V3, Array]:
    """``(radiance, two_sided)`` of the primitives ``prim (B,)`` from the hit table."""
    k, _ = materials.column("radiance")
    ks, _ = materials.column("two_sided")
    col = lambda j: jnp.take(table[:, FIRST_PARAM + j], prim, mode="clip")  # noqa: E731
    return V3(col(k), col(k + 1), col(k + 2)), col(ks)


def _has_area(scene) -> bool:
    return scene.materials.has("emitter")


def _bounding_radius(scene) -> Array:
    pts = [jnp.max(jnp.abs(scene.triangles.points))] if scene.triangles.count else []
    if scene.has_spheres:
        pts.append(jnp.max(jnp.max(jnp.abs(scene.spheres.center), 1) + scene.spheres.radius))
    return jnp.sqrt(3.0) * jnp.max(jnp.stack(pts)) + 1.0


def light_table(scene, table: Array) -> LightTable:
    """The scene's lights as one distribution by power (see the module docstring)."""
    n_tri, n_sph = scene.triangles.count, scene.spheres.count
    areas = []
    if n_tri:
        v = scene.triangles.vertices
        areas.append(0.5 * jnp.linalg.norm(jnp.cross(v[:, 2] - v[:, 0], v[:, 1] - v[:, 0]), axis=-1))
    if n_sph:
        areas.append(4.0 * jnp.pi * scene.spheres.radius**2)
    area = jnp.concatenate(areas)
    radius = _bounding_radius(scene)
    weights, slots = [], {}
    if _has_area(scene):
        emits = scene.materials.is_kind("emitter")[primitive_materials(scene)]
        prim = jnp.arange(n_tri + n_sph)
        le, two = emission_params(scene, table, prim)
        slots["area"] = (0, n_tri + n_sph)
        weights.append(jnp.where(emits, jnp.pi * area * _mean(le) * (1.0 + two), 0.0))
    else:
        slots["point"] = (sum(len(w) for w in weights), 1)
        weights.append(_mean(scene.light.power)[None])
    slots["environment"] = (sum(len(w) for w in weights), 1)
    weights.append((jnp.pi * _mean(scene.void) * 4.0 * jnp.pi * radius**2)[None])
    w = jnp.concatenate(weights)
    cdf = jnp.cumsum(w)
    total = cdf[-1]
    pmf = jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0), 0.0)
    return LightTable(cdf, pmf, area, radius, slots)


def _sphere_cap(x: V3, c: V3, r: Array, u1, u2):
    """Spherical-cap sampling of spheres ``(c, r)`` seen from ``x``: ``(direction, distance, pdf, outside)``
    (from inside, ``outside`` is False and the caller samples by area)."""
    wc = c - x
    dc2 = dot(wc, wc)
    dc = jnp.sqrt(dc2)
    wc = wc * (1.0 / jnp.maximum(dc, 1e-30))
    sin2max = jnp.minimum(r * r / jnp.maximum(dc2, 1e-30), 1.0)
    cosmax = jnp.sqrt(1.0 - sin2max)
    one_minus = sin2max / (1.0 + cosmax)  # 1 - cos(theta_max), without cancellation
    cos = 1.0 - u1 * one_minus
    sin2 = jnp.maximum(1.0 - cos * cos, 0.0)
    # for tiny cones, (1 - cos)(1 + cos) loses everything: use u1 (1 - cosmax)(2 - u1 (1 - cosmax))
    sin2 = jnp.where(sin2max < 1e-4, u1 * one_minus * (2.0 - u1 * one_minus), sin2)
    sin = jnp.sqrt(sin2)
    phi = 2.0 * jnp.pi * u2
    s, t = orthonormal_basis(wc)
    w = s * (sin * jnp.cos(phi)) + t * (sin * jnp.sin(phi)) + wc * cos
    dist = dc * cos - jnp.sqrt(jnp.maximum(r * r - dc2 * sin2, 0.0))
    pdf = 1.0 / (2.0 * jnp.pi * jnp.maximum(one_minus, 1e-30))
    return w, dist, pdf, dc2 > r * r * (1.0 + 1e-4)


def cap_pdf(x: V3, c: V3, r: Array) -> tuple[Array, Array]:
    """``(pdf, outside)``: the solid-angle density of :func:`_sphere_cap` from ``x``."""
    wc = c - x
    dc2 = dot(wc, wc)
    sin2max = jnp.minimum(r * r / jnp.maximum(dc2, 1e-30), 1.0)
    one_minus = sin2max / (1.0 + jnp.sqrt(1.0 - sin2max))
    return 1.0 / (2.0 * jnp.pi * jnp.maximum(one_minus, 1e-30)), dc2 > r * r * (1.0 + 1e-4)


def sample_light(scene, table: Array, lt: LightTable, x: V3, u_pick, u1, u2) -> LightSample:
    """Choose a light by power with ``u_pick`` and sample it with ``u1, u2`` from points ``x (B,)``."""
    K = lt.cdf.shape[0]
    total = lt.cdf[-1]
    slot = jnp.clip(jnp.searchsorted(lt.cdf, u_pick * total, side="right"), 0, K - 1)
    p_pick = lt.pmf[slot]
    zero = jnp.zeros_like(u1)
    z3 = V3(zero, zero, zero)
    out = LightSample(z3, z3, jnp.ones_like(u1), z3, zero, jnp.zeros_like(u1, bool))
    for kind, (first, count) in lt.slots.items():
        mine = (slot >= first) & (slot < first + count)
        s = REGISTRY[kind].sample(scene, table, lt, jnp.clip(slot - first, 0, count - 1), x, u1, u2)
        out = LightSample(*(
            (V3(*(jnp.where(mine, a, b) for a, b in zip(new, old))) if isinstance(new, V3)
             else jnp.where(mine, new, old)) for new, old in zip(s, out)))
    ok = (p_pick > 0) & (total > 0)
    return out._replace(pdf=jnp.where(ok, out.pdf * p_pick, 0.0),
                        radiance=V3(*(jnp.where(ok & (out.pdf > 0), c, 0.0) for c in out.radiance)))


class AreaEmitters:
    """Emitting triangles (by area) and spheres (by subtended cone): the ``area`` slots."""

    name = "area"

    def sample(self, scene, table, lt, prim, x, u1, u2):
        """A point on primitive ``prim (B,)`` seen from ``x``: a :class:`LightSample` (pdf not yet
        multiplied by the choice)."""
        n_tri = scene.triangles.count
        le, two = emission_params(scene, table, prim)
        zero = jnp.zeros_like(u1)
        p, n_light, pdf = V3(zero, zero, zero), V3(zero, zero, zero), zero
        if n_tri:
            p, n_light = triangle_point(scene, prim, u1, u2)
            pdf = 1.0 / jnp.maximum(jnp.take(lt.area, prim, mode="clip"), 1e-30)  # per area, converted below
        area_pdf = jnp.ones_like(u1, bool)  # the pdf is per area (else per solid angle)
        if scene.has_spheres:
            j = jnp.clip(prim - n_tri, 0, scene.spheres.count - 1)
            c = V3.of(scene.spheres.center[j])
            r = scene.spheres.radius[j]
            w, dist, cpdf, outside = _sphere_cap(x, c, r, u1, u2)
            p_cap = x + w * dist
            p_in = c + uniform_sphere(u1, u2) * r  # from inside: uniform by area
            is_sph = prim >= n_tri
            use_cap = is_sph & outside
            p = V3(*(jnp.where(use_cap, a, jnp.where(is_sph, b, q)) for a, b, q in zip(p_cap, p_in, p)))
            ns = (p - c) * (1.0 / r)
            n_light = V3(*(jnp.where(is_sph, a, b) for a, b in zip(ns, n_light)))
            pdf = jnp.where(use_cap, cpdf, jnp.where(is_sph, 1.0 / (4.0 * jnp.pi * r * r), pdf))
            area_pdf = ~use_cap
        to = p - x
        d2 = dot(to, to)
        wi = to * jax_rsqrt(d2)
        cos_l = -dot(n_light, wi)
        front = (cos_l > 0) | (two > 0.5)
        pdf = jnp.where(area_pdf, pdf * d2 / jnp.maximum(jnp.abs(cos_l), 1e-30), pdf)
        pdf = jnp.where(front & (d2 > 0), pdf, 0.0)
        return LightSample(wi, p, jnp.full_like(u1, SHADOW_END), le, pdf, jnp.zeros_like(u1, bool))

    def pdf(self, scene, lt, x: V3, srf) -> Array:
        """Solid-angle density with which :func:`sample_light` picks the hit ``srf`` seen from ``x``
        (choice included)."""
        n_tri = scene.triangles.count
        to = srf.point - x
        d2 = dot(to, to)
        cos_l = jnp.abs(dot(srf.geometric_normal, to)) * jax_rsqrt(d2)
        pdf = d2 / jnp.maximum(cos_l * jnp.take(lt.area, srf.prim, mode="clip"), 1e-30)
        if scene.has_spheres:
            j = jnp.clip(srf.prim - n_tri, 0, scene.spheres.count - 1)
            cpdf, outside = cap_pdf(x, V3.of(scene.spheres.center[j]), scene.spheres.radius[j])
            pdf = jnp.where((srf.prim >= n_tri) & outside, cpdf, pdf)
        first, _ = lt.slots["area"]
        return pdf * jnp.take(lt.pmf, first + srf.prim, mode="clip")


def jax_rsqrt(x):
    """``1 / sqrt(x)``, 0 for ``x = 0``."""
    return jnp.where(x > 0, 1.0 / jnp.sqrt(jnp.where(x > 0, x, 1.0)), 0.0)


class PointEmitter:
    """The report's point light of power ``P``: intensity ``P / 4 pi``, a delta light."""

    name = "point"

    def sample(self, scene, table, lt, index, x, u1, u2):
        """The direction to the light and ``I / r^2``."""
        pos = V3.of(scene.light.position)
        to = pos - x
        d2 = dot(to, to)
        inv = jnp.where(d2 > 0, 1.0 / jnp.where(d2 > 0, d2, 1.0), 0.0)
        P = scene.light.power
        e = V3(*(P[k] / (4.0 * jnp.pi) * inv for k in range(3)))
        one = jnp.ones_like(u1)
        return LightSample(to * jax_rsqrt(d2), V3(*(jnp.broadcast_to(c, u1.shape) for c in pos)), jnp.full_like(u1, SHADOW_END), e, one,
                           jnp.ones_like(u1, bool))


class Environment:
    """Constant radiance ``void`` from every direction, sampled uniformly over the sphere."""

    name = "environment"

    def sample(self, scene, table, lt, index, x, u1, u2):
        """A uniform direction; the shadow ray runs past the scene's bounding sphere."""
        w = uniform_sphere(u1, u2)
        far = 2.0 * lt.radius + 2.0 * jnp.sqrt(dot(x, x))
        one = jnp.ones_like(u1)
        L = V3(*(scene.void[k] * one for k in range(3)))
        return LightSample(w, x + w * far, one, L, one / (4.0 * jnp.pi), jnp.zeros_like(u1, bool))

    def pdf(self, lt) -> Array:
        """The solid-angle density of a direction (choice included)."""
        first, _ = lt.slots["environment"]
        return lt.pmf[first] / (4.0 * jnp.pi)


#: Emitter kinds by name, in slot order.
REGISTRY = {e.name: e for e in (AreaEmitters(), PointEmitter(), Environment())}


def emitted(scene, table: Array, srf, d: V3) -> V3:
    """``L_e`` leaving the hits of ``srf`` towards the rays ``d`` came from (0 where nothing emits)."""
    zero = jnp.zeros_like(srf.t)
    if not _has_area(scene):
        return V3(zero, zero, zero)
    le, two = emission_params(scene, table, srf.prim)
    emits = scene.materials.is_kind("emitter")[srf.material] & srf.hit
    front = (dot(srf.geometric_normal, d) < 0) | (two > 0.5)
    return V3(*(jnp.where(emits & front, c, 0.0) for c in le))


def hit_pdf(scene, lt: LightTable, x: V3, srf) -> Array:
    """Light-sampling density of the hits of ``srf`` from ``x`` (0 where nothing emits)."""
    if not _has_area(scene):
        return jnp.zeros_like(srf.t)
    return REGISTRY["area"].pdf(scene, lt, x, srf)


def environment_pdf(lt: LightTable) -> Array:
    """Light-sampling density of any direction of the environment (a scalar)."""
    return REGISTRY["environment"].pdf(lt)


def triangle_point(scene, prim, u1, u2):
    """A point uniform by area on triangle ``prim (B,)`` from ``u1, u2``, its unit normal on the
    emitting side (``cross(v2 - v0, v1 - v0)``); the one sampler of area lights and photon emission."""
    n_tri = scene.triangles.count
    faces = scene.triangles.faces[jnp.minimum(prim, n_tri - 1)]
    pts = scene.triangles.points
    v0, v1, v2 = (V3.of(pts[faces[:, k]]) for k in range(3))
    su = jnp.sqrt(u1)
    b0, b1 = 1.0 - su, u2 * su
    p = v0 * b0 + v1 * b1 + v2 * (1.0 - b0 - b1)
    ng = cross(v2 - v0, v1 - v0)
    return p, ng * (1.0 / jnp.sqrt(jnp.maximum(dot(ng, ng), 1e-37)))
