"""Integrator ``whitted``: bounded Whitted recursion (report §7, §8, §10) as a loop over depth.

The report's recursive ``trace(ray)`` becomes a loop over bounce depth. Each
step intersects the live rays, adds ``weight * local colour`` to their pixel,
and replaces each ray by its children (reflected and/or refracted rays), with
the weights its material gives (:meth:`jaxrt.materials.Material.lobes`):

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
returns its default value.

Two loops, one shading step (:func:`shade`, the same material and
intersector calls):

* :func:`bounces_dense`, the teaching version (``Settings(compact=0)``): a
  fixed number of slots per pixel, every slot traced at every depth;
* the wavefront (the default): after the camera rays only live rays are
  traced, gathered into batches of static size, as many batches as needed,
  each depth until its rays end, so dead rays cost almost nothing and no live
  ray is ever dropped.

Every vector is a :class:`jaxrt.vec.V3`; docs/performance.md has why.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import materials, optics, sampling
from .._compact import compact
from .._types import Array
from ..sampling import RandomContext
from ..shading import spawn, surface
from ..vec import V3, where
from . import Context, Stats
from .local import continues, interaction, kind_mask, lobes, shade_local


class Paths(NamedTuple):
    """Named per-slot state of the dense bounce loop, all ``(M,)`` (vectors :class:`V3`)."""

    origin: V3
    direction: V3  # unit
    weight: Array  # in [0, 1]: the share of the pixel this ray carries
    inside: Array  # bool: the ray travels inside a glass medium
    alive: Array  # bool
    stream: Array  # uint32: random stream of the ray's pixel sample (light jitter)


class Child(NamedTuple):
    """A ray's reflected or refracted child, ``(M,)`` leaves; with a trailing axis of 2,
    both children of each ray (index 0 reflected, 1 refracted)."""

    origin: V3
    direction: V3
    weight: Array
    inside: Array


def _pair(refl: Child, refr: Child) -> Child:
    """Both children of each ray, stacked on axis 1: ``(M, 2)`` leaves."""
    return jax.tree.map(lambda a, b: jnp.stack([a, b], 1), refl, refr)


def shade(scene, o, d: V3, weight, inside, alive, stream, depth, ctx: Context):
    """One bounce for rays ``o + t d``: ``(contribution, reflected, refracted)``.

    ``o`` is a :class:`V3` of ``(B,)`` arrays or of three scalars (camera rays
    sharing an origin); ``weight, inside, alive, stream (B,)``. The
    contribution is what the hits give their pixels now (``weight`` times
    the local colour, the light of emitters, the void on a miss); the
    children carry ``weight`` times their lobe's weight.
    """
    settings, intersector = ctx.settings, ctx.intersector
    srf = surface(scene, o, d, intersector.closest(scene, o, d))
    it = interaction(scene, srf, d, settings.model)
    lob, emits = lobes(scene, it)
    w = jnp.where(alive, weight, 0.0)
    rng = RandomContext(ctx.seed, stream, 0, depth)
    contribution = shade_local(scene, it, lob, emits, settings, intersector, rng) * w

    # Reflected child (eq. 7 about the facing normal).
    refl_w = w * (0.0 if lob.reflect is None else lob.reflect)
    refl_dir = optics.reflect(d, srf.normal)  # about the shading normal (textures.bend_normal keeps it above)
    refl_org = spawn(srf.point, srf.spawn_normal, srf.t, +1, srf.extent)
    if it.refraction is None:  # static: no refraction code at all
        zero = jnp.zeros_like(w)
        return contribution, Child(refl_org, refl_dir, refl_w, inside), Child(refl_org, refl_dir, zero, inside)
    with jax.named_scope("refraction"):
        r = it.refraction
        # offset along the geometric normal: with a normal map r.normal is the (bent) shading normal
        offset_normal = r.normal if srf.facing is None else srf.facing
        refr_org = spawn(srf.point, offset_normal, srf.t, -1, srf.extent)
        refr_w = w * (0.0 if lob.refract is None else lob.refract)
        glass = jnp.zeros_like(srf.hit)
        for kind in dict.fromkeys(scene.materials.kinds):
            if materials.get(kind).refracts:
                glass = glass | kind_mask(scene, srf, kind)
        inside_after = jnp.where(glass, r.entering, inside)
    return contribution, Child(refl_org, refl_dir, refl_w, inside), Child(refr_org, r.direction, refr_w, inside_after)


# --------------------------------------------------------------------------
# The dense loop: the teaching version
# --------------------------------------------------------------------------


def _shade_paths(scene, p: Paths, ctx, depth):
    """:func:`shade` on :class:`Paths`, the children stacked: ``(contribution, Child (M, 2))``."""
    contribution, refl, refr = shade(scene, p.origin, p.direction, p.weight, p.inside, p.alive, p.stream,
                                     depth, ctx)
    return contribution, _pair(refl, refr)


def _shade_live(scene, p: Paths, ctx, depth, capacity: int):
    """:func:`_shade_paths` on the live slots of ``p`` only, ``capacity`` at a time (as many
    passes as needed, so none is dropped); dead slots get zero contribution
    and no children."""
    M = p.alive.shape[0]
    order = jnp.nonzero(p.alive, size=M, fill_value=M)[0]  # live slots first
    z = jnp.zeros((M,), p.weight.dtype)
    z2 = jnp.zeros((M, 2), p.weight.dtype)
    contribution = V3(z, z, z)
    children = Child(V3(z2, z2, z2), V3(z2, z2, z2), z2, jnp.zeros((M, 2), bool))

    def one_pass(k, acc):
        contribution, children = acc
        idx = jax.lax.dynamic_slice_in_dim(order, k * capacity, capacity)
        sub = jax.tree.map(lambda a: a[jnp.minimum(idx, M - 1)], p)
        sub = sub._replace(alive=sub.alive & (idx < M))
        c, ch = _shade_paths(scene, sub, ctx, depth)
        contribution = jax.tree.map(lambda full, part: full.at[idx].set(part, mode="drop"), contribution, c)
        children = jax.tree.map(lambda full, part: full.at[idx].set(part, mode="drop"), children, ch)
        return contribution, children

    passes = (jnp.sum(p.alive) + capacity - 1) // capacity
    return jax.lax.fori_loop(0, passes, one_pass, (contribution, children))


def _select(children: Child, stream, min_weight, n_rows: int, slots: int, u=None) -> Paths:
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


def _single_child(children: Child) -> Child:
    """Without glass_fresnel a ray has at most one child: fold the pair into slot 0."""
    pick = jnp.where(children.weight[:, 0] > 0, 0, 1)
    take = lambda a: jnp.take_along_axis(a, pick.reshape((-1, 1) + (1,) * (a.ndim - 2)), 1)  # noqa: E731
    one = jax.tree.map(take, children)
    return one._replace(weight=children.weight.sum(1, keepdims=True))


def bounces_dense(scene, paths: Paths, ctx: Context, rows: Array, k: int, select):
    """Depths 1..max_bounces for ``R = rows.shape[0]`` path rows of ``k`` slots each.

    ``paths`` holds ``R * k`` rays (row-major), ``rows (R,)`` the path-row ids
    that key the random branch choices. Stops when every slot has ended.
    Returns ``(accum, segments (R,), depth (R,))``, ``accum`` a :class:`V3` of
    ``(R,)``, the void already added for slots still alive after the last bounce.
    """
    R = rows.shape[0]
    settings = ctx.settings
    # Reverse mode needs loops of static length (a while loop has no transpose);
    # each depth is checkpointed, so the backward pass keeps one carry per depth
    # and recomputes that depth's shading, rather than keeping every depth's
    # intermediate values (docs/gradients.md has the measured memory).
    differentiable = settings.gradients != "off"

    def body(carry):
        depth, paths, accum, segments, depth_reached = carry
        live = paths.alive.reshape(R, k)
        segments = segments + live.sum(1).astype(jnp.int32)
        depth_reached = jnp.where(live.any(1), depth, depth_reached)
        if k > 1 and not differentiable:  # most slots of a path are empty: trace the live ones only
            contribution, ch = _shade_live(scene, paths, ctx, depth, max(R, 1))
        else:
            contribution, ch = _shade_paths(scene, paths, ctx, depth)
        accum = accum + contribution.map(lambda a: a.reshape(R, k).sum(1))
        return depth + 1, select(ch, depth, rows, paths.stream.reshape(R, k)[:, 0]), accum, segments, depth_reached

    def cond(carry):
        return (carry[0] <= settings.max_bounces) & jnp.any(carry[1].alive)

    z = jnp.zeros((R,), paths.weight.dtype)
    carry = (jnp.int32(1), paths, V3(z, z, z), jnp.zeros((R,), jnp.int32), jnp.zeros((R,), jnp.int32))
    if settings.early_exit and not differentiable:
        carry = jax.lax.while_loop(cond, body, carry)
    elif differentiable:
        step = jax.checkpoint(body) if CHECKPOINT_DEPTHS else body
        carry = jax.lax.fori_loop(1, settings.max_bounces + 1, lambda i, c: step(c), carry)
    else:  # a fixed number of iterations: differentiable in reverse mode
        carry = jax.lax.fori_loop(1, settings.max_bounces + 1, lambda i, c: body(c), carry)
    _, paths, accum, segments, depth_reached = carry
    leftover = jnp.where(paths.alive, paths.weight, 0.0).reshape(R, k).sum(1)  # past max_bounces: void
    return accum + V3(*(leftover * v for v in scene.void)), segments, depth_reached


#: Checkpoint each depth of the dense loop in reverse mode (``Settings(gradients="interior")``);
#: ``benchmarks/gradients.py`` turns it off to measure the memory it saves.
CHECKPOINT_DEPTHS = True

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

    origin: V3  # (C,) components
    direction: V3  # (C,) components, unit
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


def _compaction(keep: Array) -> tuple[Array, Array]:
    """``(order, count)``: the indices of the ``True`` entries of ``keep`` first, in order (then 0)."""
    return compact(keep, keep.shape[0], fill=0), jnp.sum(keep, dtype=jnp.int32)


def _wavefront(scene, ch0, stream0, ctx: Context, k: int, mode: str, branch_u,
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
    R = accum.x.shape[0]  # accum: a V3 of (R,)
    c = 1 if mode != "tree" else 2  # children per ray
    settings = ctx.settings

    def shade_batch(rays: _Pool, valid, depth):
        """``(contribution, reflected, refracted)`` of a batch."""
        return shade(scene, rays.origin, rays.direction, rays.weight, rays.inside, valid, rays.stream, depth, ctx)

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
    buf = _Pool(V3(z, z, z), V3(z, z, z), z, jnp.zeros(2 * C, bool), jnp.zeros(2 * C, jnp.uint32),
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
            accum = V3(*(a.at[drop].add(v, mode="drop") for a, v in zip(accum, contribution)))

            def piece(j, buf):  # B of the kept children: most batches keep fewer than B of their c B
                part = _take((nxt, c), rows, stream, jax.lax.dynamic_slice_in_dim(order, j * B, B))
                return _pool_store(buf, part, write_at + offset + j * B)

            buf = jax.lax.fori_loop(0, (kept + B - 1) // B, piece, buf)
            return buf, accum

        def one_batch(carry):
            start, n_next, buf, accum, segments, depth_reached, rays, take = carry
            rays = jax.tree.map(lambda a: a[:B], rays)
            valid = jnp.arange(B) < take
            contribution, refl, refr = shade_batch(rays, valid, depth)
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
            return V3(*(a.at[drop].add(left.weight * v, mode="drop") for a, v in zip(accum, scene.void)))

        accum = jax.lax.fori_loop(0, (n + B - 1) // B, void, accum)
        return g_start + take, buf, accum, segments, depth_reached

    carry = (jnp.int32(0), buf, accum, segments, depth_reached)
    _, _, accum, segments, depth_reached = jax.lax.while_loop(lambda c: c[0] < n_first, one_group, carry)
    return accum, segments, depth_reached


def radiance(scene, o: V3, d: V3, ctx: Context, return_stats: bool = False):
    """Colour (a :class:`V3` of ``(N,)``) of camera rays ``o + t d`` through pixels ``ctx.pixel (N,)``.

    Random streams are keyed by pixel and sample; samples of this call are
    numbered from ``ctx.sample * spp`` (anti-aliasing passes its sample index).

    Depth 0 is traced for every path at once. From the first bounce on, only
    paths with a live slot are traced (most camera rays end on a diffuse
    surface): they are gathered in batches of ``settings.compact`` paths, and
    each batch loops over depth until its own rays have ended, so a batch of
    short paths stops early and dead paths cost nothing. Every path is
    computed the same way in any batch, so the image does not depend on it.
    """
    settings, seed, pixel = ctx.settings, ctx.seed, ctx.pixel
    N = d.x.shape[0]
    splits = scene.materials.has("glass_fresnel")
    stochastic = settings.branching == "stochastic" and splits
    S = settings.spp if stochastic else 1
    K = 1 if (stochastic or not splits) else settings.slots

    pix = jnp.repeat(pixel, S)  # (N*S,) pixel of each sample
    sample = jnp.tile(jnp.arange(S), N) + jnp.repeat(jnp.broadcast_to(jnp.asarray(ctx.sample) * S, (N,)), S)
    stream = sampling.hash_ints(pix, sample)  # (N*S,) one stream per pixel sample
    n_paths = N * S  # tree mode: pixels; stochastic: pixel samples
    d0 = d.map(lambda a: jnp.repeat(a, S))
    o0 = o if o.x.ndim == 0 else o.map(lambda a: jnp.repeat(a, S))  # a shared origin stays shared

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
    ones = jnp.ones((n_paths,))
    outside = jnp.zeros((n_paths,), bool)
    accum, refl, refr = shade(scene, o0, d0, ones, outside, jnp.ones((n_paths,), bool), stream, 0, ctx)
    segments = jnp.ones((n_paths,), jnp.int32)
    depth_reached = jnp.zeros((n_paths,), jnp.int32)
    if settings.max_bounces == 0:  # a continuing ray ends in the void
        left = refl.weight + refr.weight
        accum = V3(*(a + left * v for a, v in zip(accum, scene.void)))
    elif not settings.compact or settings.gradients != "off":  # the teaching version: every slot, every bounce
        all_rows = jnp.arange(n_paths)
        paths = select(_pair(refl, refr), 0, all_rows, stream)  # (n_paths * K,) slots
        a, sg, dp = bounces_dense(scene, paths, ctx, all_rows, K, select)
        accum = accum + a
        segments, depth_reached = segments + sg, jnp.maximum(depth_reached, dp)
    else:
        mode = "single" if not splits else ("stochastic" if stochastic else "tree")

        def branch_u(rows, depth):
            r = jnp.maximum(rows, 0)
            return sampling.uniform(seed, pix[r], sample[r], depth, sampling.STREAM_BRANCH)

        accum, segments, depth_reached = _wavefront(
            scene, (refl, refr), stream, ctx, K, mode, branch_u, accum, segments, depth_reached, return_stats
        )

    colour = accum.map(lambda a: a.reshape(N, S).mean(1)) if S > 1 else accum
    if return_stats:
        return colour, Stats(depth_reached.reshape(N, S).max(1), segments.reshape(N, S).sum(1))
    return colour


class Whitted:
    """Bounded recursion through mirrors, glass and semi-specular surfaces (§7-§10, §12).

    ``settings.max_bounces`` bounds the depth; ``branching`` chooses the ray tree
    (``tree``: the heaviest ``slots`` branches) or one random branch per path
    (``stochastic``, ``spp`` paths); ``min_weight`` stops faint rays."""

    name = "whitted"
    description = "mirrors, glass and semi-specular surfaces by bounded recursion (report §7-§10, §12)"

    def supports(self, scene, settings) -> str | None:
        """``None``, or why the scene cannot be rendered by this integrator."""
        return None

    def radiance(self, scene, o: V3, d: V3, ctx: Context, return_stats: bool = False):
        """Colour of rays ``o + t d`` per component ``(N,)``, and :class:`Stats` if asked."""
        if not continues(scene):  # static: nothing reflects or refracts, no loop to compile
            from .direct import Direct

            return Direct().radiance(scene, o, d, ctx, return_stats)
        with jax.named_scope("bounces"):  # tests look for it (and for its absence)
            return radiance(scene, o, d, ctx, return_stats)
