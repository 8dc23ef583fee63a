"""Bounded Whitted recursion (report §7, §8, §10) as a loop over bounce depth.

The report's recursive ``trace(ray)`` becomes a loop whose state is a fixed
number of weighted ray *slots* per pixel (:class:`Paths`). Each iteration
intersects every live slot, adds ``weight * local colour`` to its pixel, and
replaces the slot by its children (reflected and/or refracted rays) with the
weights of the report's equations:

* mirror (§7): reflection, weight ``w``;
* glass (§8): refraction, weight ``w (1 - absorption)`` on entering (5 %
  smoked glass); total internal reflection reflects with weight ``w``;
* glass_fresnel (§10, eq. 12): refraction ``w T`` and reflection
  ``w (1 - T)``, ``T = cos2_theta`` of eq. 8 (``model="report"``) or one minus
  the exact Fresnel reflectance (``model="physical"``);
* semi_specular (eq. 13 as printed): ``r`` of the local colour plus a
  reflection of weight ``w (1 - r)``;
* diffuse, emitter and misses end the path.

Glass splits a ray in two, so the recursion is a tree. ``branching="tree"``
keeps the ``slots`` heaviest children per pixel (exact while the tree has at
most ``slots`` live branches at every depth); ``"stochastic"`` follows one
child, chosen with probability proportional to its weight and reweighted so
the estimate is unbiased, and averages ``spp`` such paths.

Children lighter than ``min_weight`` are not spawned (§12.3). A path still
alive after ``max_bounces`` bounces returns the void colour, as the report
returns its default value. Each chunk's loop stops as soon as all its slots
have ended, and only live paths are traced after the first bounce: they are
gathered into batches of static size (``settings.compact`` paths), as many
batches as needed, each looping until its own rays end, so dead rays cost
almost nothing and no live ray is ever dropped.

With the fast kernel and a point light a bounce is shaded on component
arrays (:func:`_shade_components`, three ``(B,)`` arrays per vector, the
formulas of :func:`_shade_split`); docs/performance.md has why and how much.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import optics, sampling
from .._compact import compact
from .._types import Array
from ..lights import RandomContext
from ..shading import SPAWN_EPS, spawn, surface
from . import report
from .report import ABSORPTION, ALBEDO, IOR, REFLECTANCE, _dot3, local_colour

#: Kinds that make a ray continue; a scene with none of them compiles no loop.
SPECULAR_KINDS = ("mirror", "glass", "glass_fresnel", "semi_specular")
REFRACTIVE_KINDS = ("glass", "glass_fresnel")


def needs_bounces(scene) -> bool:
    """Whether the scene has any material that continues a ray (a static fact)."""
    return scene.materials.has(*SPECULAR_KINDS)


class Paths(NamedTuple):
    """Named per-slot state of the bounce loop, all ``(M, ...)``."""

    origin: Array  # (M, 3)
    direction: Array  # (M, 3) unit
    weight: Array  # (M,) in [0, 1]: the share of the pixel this ray carries
    inside: Array  # (M,) bool: the ray travels inside a glass medium
    alive: Array  # (M,) bool
    stream: Array  # (M,) uint32: random stream of the ray's pixel sample (light jitter)


class Children(NamedTuple):
    """Up to two children per ray: index 0 reflected, 1 refracted. ``(M, 2, ...)``."""

    origin: Array
    direction: Array
    weight: Array
    inside: Array


class Stats(NamedTuple):
    """Per-pixel diagnostics: deepest bounce reached and ray segments traced."""

    depth: Array  # (N,) int32
    segments: Array  # (N,) int32


class Child(NamedTuple):
    """One child per ray (the reflected or the refracted one), ``(M, ...)``."""

    origin: Array
    direction: Array
    weight: Array
    inside: Array


def _shade(scene, p: Paths, settings, intersector, seed=0, depth=0):
    """One bounce for rays ``p`` (all treated as live): ``(contribution (M, 3), Children)``."""
    contribution, refl, refr = _shade_split(scene, p, settings, intersector, seed, depth)
    return contribution, Children(*(jnp.stack([a, b], 1) for a, b in zip(refl, refr)))


def _shade_split(scene, p: Paths, settings, intersector, seed=0, depth=0):
    """:func:`_shade` with the two children apart: ``(contribution, reflected, refracted)``.

    (Stacked into ``(M, 2, 3)``, XLA:CPU assembles the children in an
    unvectorised concatenation that recomputes each component's arithmetic.)
    """
    mats = scene.materials
    srf = surface(scene, p.origin, p.direction, intersector.closest(scene, p.origin, p.direction))
    m = srf.material
    kind = lambda *k: mats.is_kind(*k)[m] & srf.hit  # noqa: E731
    w = jnp.where(p.alive, p.weight, 0.0)

    # What this hit gives its pixel now.
    local_weight = jnp.where(kind("diffuse"), 1.0, 0.0)
    if mats.has("semi_specular"):
        local_weight = jnp.where(kind("semi_specular"), mats.reflectance[m], local_weight)
    if mats.has("diffuse", "semi_specular"):
        rng = RandomContext(seed, p.stream, 0, depth)
        colour = local_weight[:, None] * local_colour(scene, srf, settings, intersector, rng)
    else:
        colour = jnp.zeros_like(srf.point)
    if mats.has("emitter"):
        colour = jnp.where(kind("emitter")[:, None], scene.light.power, colour)
    colour = jnp.where(srf.hit[:, None], colour, scene.void)
    contribution = w[:, None] * colour

    # Reflected child.
    refl_w = jnp.where(kind("mirror"), 1.0, 0.0)
    if mats.has("semi_specular"):
        refl_w = jnp.where(kind("semi_specular"), 1.0 - mats.reflectance[m], refl_w)
    refl_dir = optics.reflect(p.direction, srf.normal)
    refl_org = spawn(srf.point, srf.normal, srf.t, +1, srf.extent)
    zero = jnp.zeros_like(w)
    if not mats.has(*REFRACTIVE_KINDS):  # static: no refraction code at all
        refl = Child(refl_org, refl_dir, w * refl_w, p.inside)
        return contribution, refl, Child(refl_org, refl_dir, zero, p.inside)

    with jax.named_scope("refraction"):
        ori = optics.orient(p.direction, srf.geometric_normal, mats.ior[m])
        refr_dir, tir = optics.refract(p.direction, ori.normal, ori.eta)
        refr_org = spawn(srf.point, ori.normal, srf.t, -1, srf.extent)
        loss = jnp.where(ori.entering, mats.absorption[m], 0.0)
        # glass (§8): all light refracts, or all reflects under TIR
        is_glass = kind("glass")
        refr_w = jnp.where(is_glass & ~tir, 1.0 - loss, 0.0)
        refl_w = jnp.where(is_glass & tir, 1.0, refl_w)
        if mats.has("glass_fresnel"):
            if settings.model == "physical":
                T = 1.0 - optics.fresnel_dielectric(ori.cos_i, ori.eta).r
            else:  # the report's eq. 8 number used as a transmittance (eq. 12)
                T = jnp.clip(optics.cos2_transmitted(ori.cos_i, ori.eta), 0.0, 1.0)
            T = jnp.where(tir, 0.0, T)
            is_fresnel = kind("glass_fresnel")
            refr_w = jnp.where(is_fresnel, T * (1.0 - loss), refr_w)
            refl_w = jnp.where(is_fresnel, 1.0 - T, refl_w)
        inside_after = jnp.where(is_glass | kind("glass_fresnel"), ori.entering, p.inside)
    return contribution, Child(refl_org, refl_dir, w * refl_w, p.inside), Child(refr_org, refr_dir, w * refr_w, inside_after)


# --------------------------------------------------------------------------
# One bounce on component arrays (the fast kernel with a point light)
# --------------------------------------------------------------------------
#
# What integrators/report.py does for the direct-light frame, for a bounce:
# every vector is three ``(B,)`` arrays, from the ray to its two children,
# with the formulas of :func:`_shade_split` (and of ``shading.surface``,
# ``optics`` and ``report.local_colour`` behind it) in the same order, so the
# two agree to float32 rounding. On ``(B, 3)`` arrays XLA:CPU recomputes a
# whole vector producer in each consumer of one of its components (the spawn
# offset, the facing normal, the refraction's dot products); here each
# component is computed once. docs/performance.md has the measurements.


def _components(scene, settings, intersector) -> bool:
    """Whether a bounce is shaded by :func:`_shade_components` (static): the fast kernel's
    intersector, which takes rays as components, and a point light."""
    return report.components_supported(scene, settings) and getattr(intersector, "name", None) == "fast"


def _shade_components(scene, o, d, weight, inside, alive, settings, intersector):
    """:func:`_shade_split` for rays ``o + t d`` given as components: ``d`` three ``(B,)``
    arrays, ``o`` three ``(B,)`` arrays or one ``(3,)`` origin shared by all.

    Returns ``(contribution, reflected, refracted)``, the contribution as three
    ``(B,)`` components and the children as
    :class:`Child` with component tuples for ``origin`` and ``direction``.
    Shadow rays are not culled (``accel.shadow_keep``): on fig. 29 culling them
    at depth 0 or in the bounce loop gave bit-identical images and no speed-up.
    """
    mats = scene.materials
    hit = intersector.closest(scene, o, d)
    found = jnp.isfinite(hit.t)
    t = jnp.where(found, hit.t, 0.0)
    prim = jnp.maximum(hit.prim, 0)
    table = report.hit_table(scene)

    def column(k):
        return jnp.take(table[:, k], prim, mode="clip")

    point, geometric = report.surface_components(scene, o, d, t, prim, column)
    flip = _dot3(geometric, d) > 0
    facing = tuple(jnp.where(flip, -c, c) for c in geometric)
    extent = jnp.where(found, column(5), 0.0)
    material = jnp.where(found, column(3).astype(jnp.int32), 0)

    def kind(*names):  # a static test of the material id, False on a miss
        rows = [i for i, k in enumerate(mats.kinds) if k in names]
        out = jnp.zeros(material.shape, bool)
        for i in rows:
            out = out | (material == i)
        return out & found

    def offset(toward):  # shading.spawn's origin offset along a normal
        p_max = jnp.maximum(jnp.maximum(jnp.abs(point[0]), jnp.abs(point[1])), jnp.abs(point[2]))
        return toward * jnp.maximum(jnp.maximum(p_max, t), extent) * SPAWN_EPS

    w = jnp.where(alive, weight, 0.0)

    # What this hit gives its pixel now.
    local_weight = jnp.where(kind("diffuse"), 1.0, 0.0)
    if mats.has("semi_specular"):
        local_weight = jnp.where(kind("semi_specular"), column(REFLECTANCE), local_weight)
    if mats.has("diffuse", "semi_specular"):
        rho = [column(ALBEDO + k) for k in range(3)]
        if settings.shading == "flat":
            colour = rho
        else:
            with jax.named_scope("direct_light"):  # the scopes shading.direct_light traces under
                g = report._irradiance_factor(scene, point, facing, t, found, column, settings, intersector, None)
            ambient = scene.ambient
            colour = []
            for k in range(3):
                D = scene.light.power[k] * g
                colour.append(rho[k] * (D / jnp.pi + ambient[k]) if settings.model == "physical"
                              else rho[k] * (D + ambient[k]))
        colour = [local_weight * c for c in colour]
    else:
        colour = [jnp.zeros_like(t)] * 3
    if mats.has("emitter"):
        emits = kind("emitter")
        colour = [jnp.where(emits, scene.light.power[k], colour[k]) for k in range(3)]
    # Three arrays, not one (B, 3): stacked, XLA:CPU would assemble them in an
    # unvectorised concatenation that recomputes all of this per element.
    contribution = tuple(w * jnp.where(found, colour[k], scene.void[k]) for k in range(3))

    # Reflected child (eq. 7 about the facing normal).
    refl_w = jnp.where(kind("mirror"), 1.0, 0.0)
    if mats.has("semi_specular"):
        refl_w = jnp.where(kind("semi_specular"), 1.0 - column(REFLECTANCE), refl_w)
    nd = _dot3(facing, d)
    refl_dir = tuple(d[k] - 2.0 * nd * facing[k] for k in range(3))
    up = offset(+1)
    refl_org = tuple(point[k] + up * facing[k] for k in range(3))
    zero = jnp.zeros_like(w)
    if not mats.has(*REFRACTIVE_KINDS):  # static: no refraction code at all
        return contribution, Child(refl_org, refl_dir, w * refl_w, inside), Child(refl_org, refl_dir, zero, inside)

    with jax.named_scope("refraction"):
        ior = column(IOR)
        d_n = _dot3(d, geometric)  # optics.orient
        entering = d_n < 0
        ori_n = tuple(jnp.where(entering, n_k, -n_k) for n_k in geometric)
        eta = jnp.where(entering, 1.0 / ior, ior / 1.0)
        cos_o = jnp.abs(d_n)
        cos_i = jnp.clip(-_dot3(d, ori_n), 0.0, 1.0)  # optics.refract
        k2 = optics.cos2_transmitted(cos_i, eta)
        tir = k2 < 0
        a = eta * cos_i - jnp.sqrt(jnp.maximum(k2, 0.0))
        dn = _dot3(ori_n, d)
        refr_dir = tuple(jnp.where(tir, d[k] - 2.0 * dn * ori_n[k], eta * d[k] + a * ori_n[k]) for k in range(3))
        down = offset(-1)
        refr_org = tuple(point[k] + down * ori_n[k] for k in range(3))
        loss = jnp.where(entering, column(ABSORPTION), 0.0)
        is_glass = kind("glass")
        refr_w = jnp.where(is_glass & ~tir, 1.0 - loss, 0.0)
        refl_w = jnp.where(is_glass & tir, 1.0, refl_w)
        if mats.has("glass_fresnel"):
            if settings.model == "physical":
                T = 1.0 - optics.fresnel_dielectric(cos_o, eta).r
            else:
                T = jnp.clip(optics.cos2_transmitted(cos_o, eta), 0.0, 1.0)
            T = jnp.where(tir, 0.0, T)
            is_fresnel = kind("glass_fresnel")
            refr_w = jnp.where(is_fresnel, T * (1.0 - loss), refr_w)
            refl_w = jnp.where(is_fresnel, 1.0 - T, refl_w)
        inside_after = jnp.where(is_glass | kind("glass_fresnel"), entering, inside)
    return contribution, Child(refl_org, refl_dir, w * refl_w, inside), Child(refr_org, refr_dir, w * refr_w, inside_after)


def _shade_live(scene, p: Paths, settings, intersector, seed, depth, capacity: int):
    """``_shade`` on the live slots of ``p`` only, ``capacity`` at a time (as many
    passes as needed, so none is dropped); dead slots get zero contribution
    and no children."""
    M = p.alive.shape[0]
    order = jnp.nonzero(p.alive, size=M, fill_value=M)[0]  # live slots first
    contribution = jnp.zeros((M, 3), jnp.float32)
    children = Children(jnp.zeros((M, 2, 3)), jnp.zeros((M, 2, 3)), jnp.zeros((M, 2)), jnp.zeros((M, 2), bool))

    def one_pass(k, acc):
        contribution, children = acc
        idx = jax.lax.dynamic_slice_in_dim(order, k * capacity, capacity)
        sub = jax.tree.map(lambda a: a[jnp.minimum(idx, M - 1)], p)
        sub = sub._replace(alive=sub.alive & (idx < M))
        c, ch = _shade(scene, sub, settings, intersector, seed, depth)
        contribution = contribution.at[idx].set(c, mode="drop")
        children = jax.tree.map(lambda full, part: full.at[idx].set(part, mode="drop"), children, ch)
        return contribution, children

    passes = (jnp.sum(p.alive) + capacity - 1) // capacity
    return jax.lax.fori_loop(0, passes, one_pass, (contribution, children))


def _select(children: Children, stream, min_weight, n_rows: int, slots: int, u=None) -> Paths:
    """The next slots from ``(M, 2)`` children.

    Tree mode (``u is None``): per row (pixel), the ``slots`` heaviest of its
    children. Stochastic (``slots == 1``, uniforms ``u (M,)``): one child per
    ray, drawn with probability proportional to its weight and given the sum
    of both weights, so the expected contribution is unchanged.
    """
    if u is not None:
        w = children.weight
        total = w[:, 0] + w[:, 1]
        pick = jnp.where(u * total < w[:, 0], 0, 1)
        take = lambda a: jnp.take_along_axis(a, pick.reshape((-1, 1) + (1,) * (a.ndim - 2)), 1)[:, 0]  # noqa: E731
        return Paths(
            take(children.origin), take(children.direction), total, take(children.inside),
            total >= jnp.maximum(min_weight, 1e-30), stream,
        )
    per_row = jax.tree.map(lambda a: a.reshape((n_rows, -1) + a.shape[2:]), children)
    candidates = per_row.weight.shape[1]
    if candidates < slots:  # first bounce: 2 children into `slots` slots
        pad = lambda a: jnp.pad(a, [(0, 0), (0, slots - candidates)] + [(0, 0)] * (a.ndim - 2))  # noqa: E731
        per_row = jax.tree.map(pad, per_row)
    elif candidates > slots:
        _, which = jax.lax.top_k(per_row.weight, slots)
        pick = lambda a: jnp.take_along_axis(a, which.reshape(which.shape + (1,) * (a.ndim - 2)), 1)  # noqa: E731
        per_row = jax.tree.map(pick, per_row)
    flat = jax.tree.map(lambda a: a.reshape((n_rows * slots,) + a.shape[2:]), per_row)
    return Paths(
        flat.origin, flat.direction, flat.weight, flat.inside, flat.weight >= jnp.maximum(min_weight, 1e-30),
        jnp.repeat(stream, slots),
    )


def _single_child(children: Children) -> Children:
    """Without glass_fresnel a ray has at most one child: fold the pair into slot 0."""
    pick = jnp.where(children.weight[:, 0] > 0, 0, 1)
    take = lambda a: jnp.take_along_axis(a, pick.reshape((-1, 1) + (1,) * (a.ndim - 2)), 1)  # noqa: E731
    one = Children(*(take(a) for a in children))
    return one._replace(weight=children.weight.sum(1, keepdims=True))


def _bounces(scene, paths: Paths, settings, intersector, seed, rows: Array, k: int, select):
    """Depths 1..max_bounces for ``R = rows.shape[0]`` path rows of ``k`` slots each.

    ``paths`` holds ``R * k`` rays (row-major), ``rows (R,)`` the path-row ids
    that key the random branch choices. Stops when every slot has ended.
    Returns ``(accum (R, 3), segments (R,), depth (R,))``, the void already
    added for slots still alive after the last bounce.
    """
    R = rows.shape[0]

    def body(carry):
        depth, paths, accum, segments, depth_reached = carry
        live = paths.alive.reshape(R, k)
        segments = segments + live.sum(1).astype(jnp.int32)
        depth_reached = jnp.where(live.any(1), depth, depth_reached)
        if k > 1:  # most slots of a path are empty: trace the live ones only
            contribution, ch = _shade_live(scene, paths, settings, intersector, seed, depth, max(R, 1))
        else:
            contribution, ch = _shade(scene, paths, settings, intersector, seed, depth)
        accum = accum + contribution.reshape(R, k, 3).sum(1)
        return depth + 1, select(ch, depth, rows, paths.stream.reshape(R, k)[:, 0]), accum, segments, depth_reached

    def cond(carry):
        return (carry[0] <= settings.max_bounces) & jnp.any(carry[1].alive)

    carry = (jnp.int32(1), paths, jnp.zeros((R, 3)), jnp.zeros((R,), jnp.int32), jnp.zeros((R,), jnp.int32))
    if settings.early_exit:
        carry = jax.lax.while_loop(cond, body, carry)
    else:  # a fixed number of iterations: differentiable in reverse mode
        carry = jax.lax.fori_loop(1, settings.max_bounces + 1, lambda i, c: body(c), carry)
    _, paths, accum, segments, depth_reached = carry
    leftover = jnp.where(paths.alive, paths.weight, 0.0).reshape(R, k).sum(1)  # past max_bounces: void
    return accum + leftover[:, None] * scene.void, segments, depth_reached


#: Rays traced together in the bounce loop (a static batch; the last of a
#: depth is padded). Large enough that XLA's per-op costs are amortised.
TRACE_BATCH = 4096


def _aligned_take(rows_window: Array, avail, size: int) -> Array:
    """How many of the next ``avail`` entries of a path-ordered list to take: all
    of them if ``avail <= size``, else at most ``size`` ending at a path boundary.
    ``rows_window (size + 1,)``: the path ids of the next ``size + 1`` entries.
    (A path has at most ``slots <= size`` entries, so this always makes progress.)"""
    j = jnp.arange(1, size + 1)
    ends = rows_window[1:] != rows_window[:-1]  # entry j - 1 ends its path
    return jnp.where(avail <= size, avail, jnp.max(jnp.where(ends, j, 0)))


def _next_rays(pair, rows, valid, depth, mode: str, k: int, min_weight, branch_u):
    """A batch's children as next-depth candidates: ``(chosen, keep)``.

    ``pair = (reflected, refracted)`` :class:`Child` of the batch's ``B`` rays
    (vectors as component tuples, every leaf ``(B,)``).
    ``mode``: ``"single"`` (no glass_fresnel: at most one child), ``"stochastic"``
    (one child drawn by weight, ``branch_u(rows, depth)`` its uniforms, given
    the sum of both weights), ``"tree"`` (both children; per path the ``k``
    heaviest of its children are kept). ``chosen`` is a :class:`Child` of
    ``c * B`` children in path order (``c = 2`` for ``"tree"``: child ``2 i + b``
    is ray ``i``'s ``b``-th) given as ``(fields, c)`` for :func:`_take`,
    ``keep (c * B,)`` says which go on.
    """
    refl, refr = pair
    if mode == "single":
        one = refl.weight > 0
        chosen = jax.tree.map(lambda a, b: jnp.where(one, a, b), refl, refr)._replace(weight=refl.weight + refr.weight)
        c = 1
    elif mode == "stochastic":
        total = refl.weight + refr.weight
        one = branch_u(rows, depth) * total < refl.weight
        chosen = jax.tree.map(lambda a, b: jnp.where(one, a, b), refl, refr)._replace(weight=total)
        c = 1
    else:
        chosen = pair
        c = 2
    weight = chosen.weight if c == 1 else jnp.stack([refl.weight, refr.weight], 1).reshape(-1)
    row = jnp.repeat(jnp.where(valid, rows, -1), c)  # -1: no path
    alive = (weight >= jnp.maximum(min_weight, 1e-30)) & (row >= 0)
    if mode != "tree":
        return (chosen, c), alive
    # More than k children in a path needs a choice: only a path with more
    # than k // 2 rays can have that many, i.e. one whose id repeats k // 2
    # entries on. Then rank each child among its path's (window of 2k - 1 on
    # each side: a path has at most 2k children): the heaviest k stay, ties
    # to the earlier child, as top_k would choose.
    m = k // 2
    need = jnp.any((rows[m:] == rows[: rows.shape[0] - m]) & valid[m:] & valid[: rows.shape[0] - m]) if m else True

    def ranked(_):
        w = jnp.where(alive, weight, -1.0)
        D = 2 * k - 1
        pad_r = jnp.concatenate([jnp.full((D,), -2, row.dtype), row, jnp.full((D,), -2, row.dtype)])
        pad_w = jnp.concatenate([jnp.full((D,), -1.0), w, jnp.full((D,), -1.0)])
        n = row.shape[0]
        rank = jnp.zeros(n, jnp.int32)
        for delta in range(1, D + 1):
            before_r, before_w = pad_r[D - delta : D - delta + n], pad_w[D - delta : D - delta + n]
            after_r, after_w = pad_r[D + delta : D + delta + n], pad_w[D + delta : D + delta + n]
            rank += ((before_r == row) & (before_w >= w)).astype(jnp.int32)
            rank += ((after_r == row) & (after_w > w)).astype(jnp.int32)
        return alive & (rank < k)

    return (chosen, c), jax.lax.cond(need, ranked, lambda _: alive, None)


def _take(chosen, rows, stream, order) -> "_Pool":
    """The candidates ``order`` (indices into :func:`_next_rays`' path order) as pool rays."""
    fields, c = chosen
    order = order.astype(jnp.uint32)  # non-negative: shifts, not signed division
    i = order >> (c - 1)
    if c == 1:
        child = jax.tree.map(lambda a: a[i], fields)
    else:
        refl, refr = fields
        second = (order & 1) == 1
        child = jax.tree.map(lambda a, b: jnp.where(second, b[i], a[i]), refl, refr)
    return _Pool(child.origin, child.direction, child.weight, child.inside, stream[i], rows[i])


class _Pool(NamedTuple):
    """Rays of the bounce loop, flat and ordered by path (a path's rays are contiguous)."""

    origin: tuple  # three (C,) components
    direction: tuple  # three (C,) components, unit
    weight: Array  # (C,)
    inside: Array  # (C,) bool
    stream: Array  # (C,) uint32
    row: Array  # (C,) int32: the path (row of accum) the ray belongs to; -1 none


def _pool_slice(buf: _Pool, start, size: int) -> _Pool:
    """Entries ``[start, start + size)`` of a pool buffer (each component its own array)."""
    return jax.tree.map(lambda a: jax.lax.dynamic_slice_in_dim(a, start, size), buf)


def _pool_store(buf: _Pool, part: _Pool, start) -> _Pool:
    """``buf`` with ``part`` written from entry ``start`` on (in place: one update per array)."""
    return jax.tree.map(lambda a, b: jax.lax.dynamic_update_slice_in_dim(a, b, start, 0), buf, part)


def _split3(v: Array) -> tuple[Array, Array, Array]:
    return v[:, 0], v[:, 1], v[:, 2]


def _as_components(ch: Child) -> Child:
    """A :class:`Child` of ``(B, 3)`` vectors as one of component tuples."""
    return ch._replace(origin=_split3(ch.origin), direction=_split3(ch.direction))


def _compaction(keep: Array) -> tuple[Array, Array]:
    """``(order, count)``: the indices of the ``True`` entries of ``keep`` first, in order (then 0)."""
    return compact(keep, keep.shape[0], fill=0), jnp.sum(keep, dtype=jnp.int32)


def _wavefront(scene, ch0, stream0, settings, intersector, seed, k: int, mode: str, branch_u,
               accum, segments, depth_reached, stats: bool = True):
    """Depths 1..max_bounces for the ``R`` paths of the chunk, one depth at a time.

    ``ch0``: the camera rays' children, ``(reflected, refracted)``. The live rays of a depth form a
    flat list ordered by path; each depth traces that list ``TRACE_BATCH``
    rays at a time (a batch ends at a path boundary, so a path's children are
    chosen within one batch), adds the contributions to their paths, and
    appends the children that stay (per path the ``k`` heaviest, see
    :func:`_next_rays`) to the next depth's list. The lists of two depths
    share one buffer (two halves, by depth parity), updated in place. For a
    bounded buffer, paths go in groups of ``settings.compact`` paths
    (``compact * k`` rays at most), each running the depths on its own.

    Work per depth follows the live rays, in large batches; nothing depends
    on the batching: a ray's arithmetic is the same in any batch, a path's
    children are chosen from its own rays only, and its contributions are
    added in the same order (depth, then ray order). Returns ``accum,
    segments, depth_reached`` updated (the last two only if ``stats``: XLA
    keeps a loop's scatters even when nothing reads their result), the void
    already added for rays still alive after the last bounce.
    """
    R = accum[0].shape[0]  # accum: three (R,) components
    c = 1 if mode != "tree" else 2  # children per ray

    def shade(rays: _Pool, valid, depth):
        """``(contribution, reflected, refracted)`` of a batch, all as components."""
        if _components(scene, settings, intersector):
            return _shade_components(scene, rays.origin, rays.direction, rays.weight, rays.inside, valid,
                                     settings, intersector)
        paths = Paths(jnp.stack(rays.origin, 1), jnp.stack(rays.direction, 1), rays.weight, rays.inside, valid,
                      rays.stream)
        contribution, refl, refr = _shade_split(scene, paths, settings, intersector, seed, depth)
        return (_split3(contribution), *(_as_components(ch) for ch in (refl, refr)))

    P_g = min(settings.compact, R)  # paths per group
    W = P_g * min(c, k)  # the group's depth-1 rays at most
    B = max(2 * k, min(TRACE_BATCH, P_g * k))  # rays per trace batch
    C = P_g * k + c * B  # one half of the buffer: a group's rays at any depth, and a batch's writes past them
    # Depth 1's rays for the whole chunk: the camera rays' children, chosen.
    rows0 = jnp.arange(R, dtype=jnp.int32)
    first, keep = _next_rays(ch0, rows0, jnp.ones(R, bool), 0, mode, k, settings.min_weight, branch_u)
    order, n_first = _compaction(keep)
    order = jnp.concatenate([order, jnp.zeros((W + 1,), order.dtype)])
    first_row = jnp.where(jnp.arange(order.shape[0]) < n_first, order // first[1], -1)
    z = jnp.zeros(2 * C)
    buf = _Pool((z, z, z), (z, z, z), z, jnp.zeros(2 * C, bool), jnp.zeros(2 * C, jnp.uint32),
                jnp.zeros(2 * C, jnp.int32))

    def fetch(buf, read, start, n):
        """The next batch of the list in ``buf`` at ``read``: ``(rays, how many to take)``."""
        rays = _pool_slice(buf, read + start, B + 1)
        return rays, _aligned_take(rays.row, n - start, B)

    def one_depth(carry):
        depth, n, buf, accum, segments, depth_reached = carry
        read = (depth % 2) * C
        write_at = C - read

        def write(buf, accum, contribution, drop, nxt, rows, stream, order, offset, kept):
            """Add a batch's contributions to its paths; store its kept children (compacted)."""
            accum = tuple(a.at[drop].add(v, mode="drop") for a, v in zip(accum, contribution))

            def piece(j, buf):  # B of the kept children: most batches keep fewer than B of their c B
                part = _take((nxt, c), rows, stream, jax.lax.dynamic_slice_in_dim(order, j * B, B))
                return _pool_store(buf, part, write_at + offset + j * B)

            buf = jax.lax.fori_loop(0, (kept + B - 1) // B, piece, buf)
            return buf, accum

        def one_batch(carry):
            start, n_next, buf, accum, segments, depth_reached, rays, take = carry
            rays = jax.tree.map(lambda a: a[:B], rays)
            valid = jnp.arange(B) < take
            contribution, refl, refr = shade(rays, valid, depth)
            drop = jnp.where(valid, rays.row, R)  # invalid entries are dropped by the scatters
            if stats:
                segments = segments.at[drop].add(1, mode="drop")
                depth_reached = depth_reached.at[drop].max(depth, mode="drop")
            nxt, keep = _next_rays((refl, refr), rays.row, valid, depth, mode, k, settings.min_weight, branch_u)
            order, kept = _compaction(keep)
            # Written in the step that computes them: carried to the next step
            # instead, XLA copied them into the loop's state (about 6 % of the
            # frame; with (B, 3) arrays the reverse held, see performance.md).
            buf, accum = write(buf, accum, contribution, drop, nxt[0], rays.row, rays.stream, order, n_next, kept)
            start = start + take
            # The next batch is read after this step's write (from the other
            # half), and carried to the next step: read at the top of the step,
            # before the write, XLA copies the buffer (275 against 131 ms).
            rays, take = fetch(buf, read, start, n)
            return start, n_next + kept, buf, accum, segments, depth_reached, rays, take

        c0 = (jnp.int32(0), jnp.int32(0), buf, accum, segments, depth_reached, *fetch(buf, read, 0, n))
        _, n_next, buf, accum, segments, depth_reached, _, _ = jax.lax.while_loop(lambda c: c[0] < n, one_batch, c0)
        return depth + 1, n_next, buf, accum, segments, depth_reached

    def one_group(carry):
        g_start, buf, accum, segments, depth_reached = carry
        # The next P_g paths: up to the entry where path P_g + 1 starts.
        rows_window = jax.lax.dynamic_slice_in_dim(first_row, g_start, W + 1)
        starts = (rows_window[1:] != rows_window[:-1]).astype(jnp.int32)
        avail = n_first - g_start
        paths_before = 1 + jax.lax.associative_scan(jnp.add, starts)  # paths in entries [0, j]
        take = jnp.where(avail <= W, avail, 1 + jnp.argmax(paths_before > P_g)).astype(jnp.int32)
        # ``first`` is an operand of the loop, so XLA stores it; gathered here
        # (next to the shading, the gather recomputed the children per column).
        group = _take(first, rows0, stream0, jax.lax.dynamic_slice_in_dim(order, g_start, W))
        buf = _pool_store(buf, group, C)  # depth 1 reads half 1
        carry = (jnp.int32(1), take, buf, accum, segments, depth_reached)
        if settings.early_exit:
            carry = jax.lax.while_loop(lambda c: (c[0] <= settings.max_bounces) & (c[1] > 0), one_depth, carry)
        else:
            carry = jax.lax.fori_loop(1, settings.max_bounces + 1, lambda i, c: one_depth(c), carry)
        depth, n, buf, accum, segments, depth_reached = carry
        # Past max_bounces: the void, weighted by what is still alive, a
        # batch at a time (the buffer's other rows hold nothing of this depth).
        read = (depth % 2) * C

        def void(j, accum):
            left = _pool_slice(buf, read + j * B, B)
            drop = jnp.where(j * B + jnp.arange(B) < n, left.row, R)
            return tuple(a.at[drop].add(left.weight * v, mode="drop") for a, v in zip(accum, scene.void))

        accum = jax.lax.fori_loop(0, (n + B - 1) // B, void, accum)
        return g_start + take, buf, accum, segments, depth_reached

    carry = (jnp.int32(0), buf, accum, segments, depth_reached)
    _, _, accum, segments, depth_reached = jax.lax.while_loop(lambda c: c[0] < n_first, one_group, carry)
    return accum, segments, depth_reached


def radiance(
    scene, o: Array, d: Array, settings, intersector, pixel: Array, seed, return_stats=False, sample_base=0
):
    """Colour ``(N, 3)`` of camera rays ``o (3,) | (N, 3)``, ``d (N, 3)`` through pixels ``pixel (N,)``.

    Random streams are keyed by pixel and sample; samples of this call are
    numbered from ``sample_base * spp`` (anti-aliasing passes its sample index).

    Depth 0 is traced for every path at once. From the first bounce on, only
    paths with a live slot are traced (most camera rays end on a diffuse
    surface): they are gathered in batches of ``settings.compact`` paths, and
    each batch loops over depth until its own rays have ended, so a batch of
    short paths stops early and dead paths cost nothing. Every path is
    computed the same way in any batch, so the image does not depend on it.
    """
    N = d.shape[0]
    splits = scene.materials.has("glass_fresnel")
    stochastic = settings.branching == "stochastic" and splits
    S = settings.spp if stochastic else 1
    K = 1 if (stochastic or not splits) else settings.slots
    # Depth 0 on components when the wavefront follows (max_bounces=0 alone is
    # faster on (N, 3) arrays: the final stack of three arrays would pull the
    # whole shading into XLA:CPU's unvectorised concatenation, 23.5 against 13.2 ms).
    components = _components(scene, settings, intersector) and settings.max_bounces > 0 and settings.compact
    camera_o = o

    o = jnp.broadcast_to(o, d.shape)
    pix = jnp.repeat(pixel, S)  # (N*S,) pixel of each sample
    sample = jnp.tile(jnp.arange(S), N) + jnp.repeat(jnp.broadcast_to(jnp.asarray(sample_base) * S, (N,)), S)
    stream = sampling.hash_ints(pix, sample)  # (N*S,) one stream per pixel sample
    start = Paths(
        jnp.repeat(o, S, 0), jnp.repeat(d, S, 0), jnp.ones((N * S,)), jnp.zeros((N * S,), bool),
        jnp.ones((N * S,), bool), stream,
    )
    n_paths = N * S  # tree mode: pixels; stochastic: pixel samples

    def select(ch, depth, rows, row_stream):
        """Children of ``len(rows)`` path rows -> their next slots."""
        n_rows = rows.shape[0]
        if not splits:
            return _select(_single_child(ch), row_stream, settings.min_weight, n_rows, 1)
        if stochastic:
            u = sampling.uniform(seed, pix[rows], sample[rows], depth, sampling.STREAM_BRANCH)
            return _select(ch, row_stream, settings.min_weight, n_rows, 1, u)
        return _select(ch, row_stream, settings.min_weight, n_rows, K)

    # Depth 0: every camera ray is live.
    if components:
        d0 = start.direction
        o0 = camera_o if camera_o.ndim == 1 else _split3(start.origin)  # a shared origin stays (3,)
        contribution, refl, refr = _shade_components(
            scene, o0, _split3(d0), start.weight, start.inside, start.alive, settings, intersector)
    else:
        contribution, refl, refr = _shade_split(scene, start, settings, intersector, seed, 0)
        contribution = _split3(contribution)
    accum = contribution  # three (n_paths,) components
    segments = jnp.ones((n_paths,), jnp.int32)
    depth_reached = jnp.zeros((n_paths,), jnp.int32)
    if settings.max_bounces == 0:  # a continuing ray ends in the void
        left = refl.weight + refr.weight
        accum = tuple(a + left * v for a, v in zip(accum, scene.void))
    else:
        if not settings.compact:  # every path, every bounce
            ch = Children(*(jnp.stack([a, b], 1) for a, b in zip(refl, refr)))
            all_rows = jnp.arange(n_paths)
            paths = select(ch, 0, all_rows, stream)  # (n_paths * K,) slots
            a, sg, dp = _bounces(scene, paths, settings, intersector, seed, all_rows, K, select)
            accum = tuple(accum[k] + a[:, k] for k in range(3))
            segments, depth_reached = segments + sg, jnp.maximum(depth_reached, dp)
        else:
            mode = "single" if not splits else ("stochastic" if stochastic else "tree")

            def branch_u(rows, depth):
                r = jnp.maximum(rows, 0)
                return sampling.uniform(seed, pix[r], sample[r], depth, sampling.STREAM_BRANCH)

            if not components:
                refl, refr = _as_components(refl), _as_components(refr)
            accum, segments, depth_reached = _wavefront(
                scene, (refl, refr), stream, settings, intersector, seed, K, mode, branch_u, accum, segments,
                depth_reached, return_stats
            )

    colour = jnp.stack(accum, 1).reshape(N, S, 3).mean(1)
    if return_stats:
        return colour, Stats(depth_reached.reshape(N, S).max(1), segments.reshape(N, S).sum(1))
    return colour
