"""Integrator ``photon``: stochastic progressive photon mapping (Hachisuka and Jensen 2009).

Caustics from a point light through glass onto a diffuse floor are paths a
path tracer with next-event estimation cannot find. SPPM finds them from the
light's side (docs/photon-mapping.md). Each *pass* has two halves:

* **camera pass**: each pixel's ray (through a uniformly drawn point of the
  pixel) follows delta (mirror, smooth glass) lobes until a sampled lobe is
  not a delta: that hit is the pixel's *visible point* (position, surface,
  incoming direction, throughput ``beta``). Emission found along the delta
  chain and next-event estimation at every vertex of it
  (:func:`jaxrt.integrators.path.next_event`, light sampling alone) give the
  direct light, so photons carry only indirect light and caustics;
* **photon pass**: :data:`Settings.photons` photons leave the emitters
  (the point light, area emitters, the environment; chosen by power from
  :func:`jaxrt.emitters.light_table`), scatter through any material by
  :meth:`jaxrt.materials.Material.sample` (flux, not radiance: the
  ``1 / eta^2`` of a refraction is undone) with Russian roulette, and are
  stored at every hit after the first whose material has a non-delta part.
  They are sorted by a hash of their grid cell (cells of the initial
  radius, :func:`photon_map`); each visible point gathers the photons of its
  3 x 3 x 3 neighbouring cells closer than its radius ``r`` (:func:`gather`).

Per pixel the radius ``r``, the photon count ``N`` and the flux ``tau``
carry over from pass to pass: with ``M`` photons found this pass,
``N' = N + alpha M``, ``r'^2 = r^2 N' / (N + M)`` and
``tau' = (tau + beta Phi) r'^2 / r^2``. After ``k`` passes of ``n`` photons
the pixel's radiance is ``direct / k + tau / (k n pi r^2)``, which converges
to the solution as ``k`` grows for any ``alpha`` in ``(0, 1)``.

Everything is fixed-size: photon paths of at most ``max_depth`` segments
(10 when ``max_depth`` is ``-1``), camera chains as long, pixels in batches of
:data:`BATCH`. A pixel's numbers depend only on ``(seed, pixel, pass)`` and a
photon's on ``(seed, photon, pass)``, never on the chunk, so the image is
the same for any chunk size.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import emitters, materials
from .._compact import compact
from .._types import Array
from ..camera import camera_rays
from ..sampling import hash_ints, orthonormal_basis, sample_2d, uniform_sphere
from ..shading import hit_table, spawn, surface
from ..vec import V3, dot
from . import Context, Stats
from .local import interaction, kind_mask
from .path import bsdf_eval, bsdf_sample, dimension, max_component, next_event, physical_support, present_kinds

#: Pixels whose camera pass and gather run together (a static batch, as ``path.TRACE_BATCH``).
BATCH = 1024
#: Path length (segments) of photons and camera chains when ``max_depth`` is ``-1``.
DEFAULT_DEPTH = 10
#: The photon streams' seed is the image seed xor this (decorrelated from the camera's).
PHOTON_SEED = 0x5EED_F07
#: Photons traced together in a bounce of the photon wavefront (:func:`trace_photons`).
PHOTON_BATCH = 4096
#: Photons looked at together by :func:`gather` (its work items, whatever cells they sit in).
GATHER_CHUNK = 4096
#: Cell offsets of the 3 x 3 x 3 neighbourhood.
_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], np.int32)


def depth_bound(settings) -> int:
    """Segments of a photon path and of a camera chain (static)."""
    return settings.max_depth if settings.max_depth > 0 else DEFAULT_DEPTH


class PhotonMap(NamedTuple):
    """Stored photons sorted by hashed cell (every leaf ``(S,)``, vectors :class:`V3`).

    ``position``; ``direction`` the unit direction the photon travelled;
    ``flux`` its RGB power (not yet divided by the photon count); ``cell``
    ``(S, 3)`` its integer grid cell; ``key`` the sorted hash of the cell
    (``table`` for empty slots); ``size`` the grid's cell size (the initial
    radius); ``table`` the (static) hash table size.
    """

    position: V3
    direction: V3
    flux: V3
    cell: Array
    key: Array
    size: Array
    table: int


class PixelState(NamedTuple):
    """What each pixel carries from pass to pass (all ``(N,)``, ``V3`` for colours)."""

    radius: Array
    count: Array  # N, Hachisuka and Jensen's accumulated photon count
    tau: V3  # accumulated flux times f, scaled with the radius
    direct: V3  # sum over passes of the direct light (emission and next-event estimation)


def initial_radius(scene, settings, lt) -> Array:
    """``settings.photon_radius``, or (``0``) a hundredth of the scene's bounding radius."""
    if settings.photon_radius > 0:
        return jnp.float32(settings.photon_radius)
    return lt.radius * 0.01


def init_state(scene, settings, n: int, lt=None) -> PixelState:
    """The state of ``n`` pixels before the first pass."""
    if lt is None:
        lt = emitters.light_table(scene, hit_table(scene))
    z = jnp.zeros((n,), jnp.float32)
    return PixelState(jnp.full((n,), initial_radius(scene, settings, lt), jnp.float32), z, V3(z, z, z), V3(z, z, z))


# --------------------------------------------------------------------------
# Photon emission and tracing
# --------------------------------------------------------------------------


def _cosine_about(n: V3, u1, u2) -> V3:
    """A cosine-distributed unit direction about the unit normal ``n``."""
    r = jnp.sqrt(u1)
    phi = 2.0 * jnp.pi * u2
    s, t = orthonormal_basis(n)
    return s * (r * jnp.cos(phi)) + t * (r * jnp.sin(phi)) + n * jnp.sqrt(jnp.maximum(1.0 - u1, 0.0))


def emit(scene, table, lt, u_pick, u_side, u1, u2, u3, u4):
    """Photons leaving the lights: ``(origin V3, direction V3, flux V3, normal V3)`` of ``(P,)``.

    A light is chosen by power (probability ``p``); the point light emits
    uniformly over the sphere (flux ``P / p``), an area emitter from a point
    uniform by area, cosine-distributed about its normal (``pi A L_e / p``,
    twice that from a random side when two-sided), the environment from a
    disk of the bounding radius ``R`` across a uniform direction
    (``4 pi^2 R^2 L / p``). ``normal`` is where the origin sits on a surface
    (spawned off it), zero for the point light and the environment.
    """
    K = lt.cdf.shape[0]
    total = lt.cdf[-1]
    slot = jnp.clip(jnp.searchsorted(lt.cdf, u_pick * total, side="right"), 0, K - 1)
    inv_p = 1.0 / jnp.where(lt.pmf[slot] > 0, lt.pmf[slot], 1.0)
    zero = jnp.zeros_like(u1)
    z3 = V3(zero, zero, zero)
    origin, direction, flux, normal = z3, z3, z3, z3

    def merge(mask, new, old):
        return V3(*(jnp.where(mask, a, b) for a, b in zip(new, old)))

    for kind, (first, count) in lt.slots.items():
        mine = (slot >= first) & (slot < first + count)
        if kind == "point":
            pos = V3(*(jnp.broadcast_to(c, u1.shape) for c in V3.of(scene.light.position)))
            o, d, n = pos, uniform_sphere(u1, u2), z3
            phi = V3(*(scene.light.power[k] * inv_p for k in range(3)))
        elif kind == "environment":
            w = uniform_sphere(u1, u2)  # towards the environment; the photon travels along -w
            s, t = orthonormal_basis(w)
            rad, ang = lt.radius * jnp.sqrt(u3), 2.0 * jnp.pi * u4
            o = w * lt.radius + s * (rad * jnp.cos(ang)) + t * (rad * jnp.sin(ang))
            d, n = -w, z3
            c = 4.0 * jnp.pi * jnp.pi * lt.radius * lt.radius * inv_p
            phi = V3(*(scene.void[k] * c for k in range(3)))
        else:  # area emitters
            prim = jnp.clip(slot - first, 0, count - 1)
            le, two = emitters.emission_params(scene, table, prim)
            n_tri = scene.triangles.count
            o, n = z3, z3
            if n_tri:
                o, n = emitters.triangle_point(scene, prim, u3, u4)
            if scene.has_spheres:
                j = jnp.clip(prim - n_tri, 0, scene.spheres.count - 1)
                c, r = V3.of(scene.spheres.center[j]), scene.spheres.radius[j]
                ns = uniform_sphere(u3, u4)
                is_sph = prim >= n_tri
                o, n = merge(is_sph, c + ns * r, o), merge(is_sph, ns, n)
            n = n * jnp.where((u_side < 0.5) | (two < 0.5), 1.0, -1.0)  # two-sided: either side
            d = _cosine_about(n, u1, u2)
            c = jnp.pi * jnp.take(lt.area, prim, mode="clip") * inv_p * jnp.where(two > 0.5, 2.0, 1.0)
            phi = le * c
        origin, direction = merge(mine, o, origin), merge(mine, d, direction)
        flux, normal = merge(mine, phi, flux), merge(mine, n, normal)
    ok = total > 0
    flux = V3(*(jnp.where(ok, f, 0.0) for f in flux))
    return origin, direction, flux, normal


def _cell(p: V3, size) -> Array:
    return jnp.stack([jnp.floor(c / size).astype(jnp.int32) for c in p], -1)


def _hash(cell: Array, table: int) -> Array:
    h = hash_ints(cell[..., 0].astype(jnp.uint32), cell[..., 1].astype(jnp.uint32), cell[..., 2].astype(jnp.uint32))
    return (h & jnp.uint32(table - 1)).astype(jnp.int32)


def trace_photons(scene, settings, intersector, table, lt, seed, index, pid=None):
    """Trace pass ``index``'s photons: ``(position, direction, flux, stored)``, each ``(D - 1, P)``
    (``D`` = :func:`depth_bound`): photon ``p``'s hit after its ``j + 1``-th bounce.

    A wavefront: each bounce compacts the live photons to the front
    (:func:`jaxrt._compact.compact`) and traces them :data:`PHOTON_BATCH` at a
    time, so a photon that died (absorbed, escaped, rouletted) costs nothing at
    later bounces, and the bounces stop when none is left. A photon's numbers
    depend only on ``(seed, photon id, pass)``, never on where it sits in the
    wavefront.

    ``pid`` ``(P,)`` uint32: the photons to trace (default all ``settings.photons`` of them);
    ids from ``settings.photons`` on are padding, never traced or stored."""
    D = depth_bound(settings)
    pid = jnp.arange(settings.photons, dtype=jnp.uint32) if pid is None else pid
    P = pid.shape[0]
    B = min(PHOTON_BATCH, P)
    key = jnp.asarray(seed, jnp.uint32) ^ jnp.uint32(PHOTON_SEED)

    def u(ids, dim):
        return sample_2d("independent", key, ids, jnp.broadcast_to(jnp.asarray(index, jnp.uint32), ids.shape), dim)

    # every photon leaves its light at once (a cheap vector step), then the wavefront bounces them
    (u_pick, u_side), (u1, u2), (u3, u4) = u(pid, 0), u(pid, 1), u(pid, 2)
    o, d, beta, n = emit(scene, table, lt, u_pick, u_side, u1, u2, u3, u4)
    o = o + n * (1e-4 * (1.0 + jnp.maximum(jnp.maximum(jnp.abs(o.x), jnp.abs(o.y)), jnp.abs(o.z))))
    rays = (o, d, beta, (max_component(beta) > 0) & (pid < settings.photons))

    third = "rough_dielectric" in present_kinds(scene)

    def step(j, ids, o, d, beta, alive):
        """Bounce ``j`` of ``B`` photons: their next ray, flux and liveness, and what they store."""
        srf = surface(scene, o, d, intersector.closest(scene, o, d), table)
        it = interaction(scene, srf, d, "physical")
        alive = alive & srf.hit
        # the first hit (j = 0) is direct light, which next-event estimation gives: not stored
        store = alive & (j >= 1) & (max_component(bsdf_eval(scene, it, srf.normal)) > 0)  # a non-delta part
        here = (srf.point, d, beta, store)
        v1, v2 = u(ids, 3 + 3 * j)
        v3 = u(ids, 4 + 3 * j)[0] if third else None
        bs = bsdf_sample(scene, it, v1, v2, v3)
        w = bs.weight * (bs.eta * bs.eta)  # flux: undo the radiance scaling of a refraction
        new = beta * w
        # Russian roulette keeping the flux about constant (pbrt-v4's SPPM)
        q = jnp.minimum(max_component(new) / jnp.maximum(max_component(beta), 1e-30), 1.0)
        u_rr = u(ids, 5 + 3 * j)[1]
        alive = alive & (u_rr < q) & (max_component(new) > 0) & (j + 1 < D)
        beta = new * (1.0 / jnp.where(q > 0, q, 1.0))
        side = jnp.where(dot(bs.direction, srf.spawn_normal) >= 0, 1.0, -1.0)
        o = spawn(srf.point, srf.spawn_normal, srf.t, side, srf.extent)
        return (o, bs.direction, beta, alive), here

    zeros = jnp.zeros((max(D - 1, 1), P), jnp.float32)
    out = (V3(zeros, zeros, zeros), V3(zeros, zeros, zeros), V3(zeros, zeros, zeros), jnp.zeros(zeros.shape, bool))

    def bounce(carry):
        j, rays, out = carry
        order = compact(rays[3], P + B, fill=P)
        n = jnp.sum(rays[3], dtype=jnp.int32)

        def batch(b, c):
            rays, out = c
            idx = jax.lax.dynamic_slice_in_dim(order, b * B, B)
            lane = jnp.minimum(idx, P - 1)
            ids = pid[lane]
            o, d, beta, alive = jax.tree.map(lambda a: a[lane], rays)
            alive = alive & (idx < P)
            new, (pos, dirs, flux, store) = step(j, ids, o, d, beta, alive)
            rays = jax.tree.map(lambda full, part: full.at[idx].set(part, mode="drop"), rays, new)
            slot = jnp.maximum(j - 1, 0)
            at = jnp.where(store, idx, P)  # not stored: dropped
            put = lambda full, part: full.at[slot, at].set(part, mode="drop")  # noqa: E731
            out = jax.tree.map(put, out, (pos, dirs, flux, store))
            return rays, out

        rays, out = jax.lax.fori_loop(0, (n + B - 1) // B, batch, (rays, out))
        return j + 1, rays, out

    # a loop, not an unrolled chain: the compiled program does not grow with max_depth
    _, _, out = jax.lax.while_loop(lambda c: (c[0] < D) & jnp.any(c[1][3]), bounce,
                                   (jnp.int32(0), rays, out))
    return out


def photon_map(scene, settings, intersector, table, lt, seed, index, size=None, axis: str | None = None
               ) -> PhotonMap:
    """Pass ``index``'s photons in a hashed uniform grid of cells of side ``size`` (at least the
    largest gather radius; default the initial radius).

    ``axis``: inside ``jax.shard_map`` over a mesh axis of that name, each device traces
    its share of the photons (ids ``i * ceil(P / n) ..``) and all devices gather them all,
    in photon order: the same map as one device builds."""
    if axis is None:
        traced = trace_photons(scene, settings, intersector, table, lt, seed, index)
    else:
        n_dev = jax.lax.axis_size(axis)
        share = -(-settings.photons // n_dev)
        first = jax.lax.axis_index(axis).astype(jnp.uint32) * jnp.uint32(share)
        mine = trace_photons(scene, settings, intersector, table, lt, seed, index,
                             first + jnp.arange(share, dtype=jnp.uint32))
        every = jax.tree.map(lambda a: jax.lax.all_gather(a, axis, axis=1, tiled=True), mine)
        traced = jax.tree.map(lambda a: a[:, :settings.photons], every)  # the last device's padding off
    pos, dirs, flux, stored = traced
    flat = lambda v: V3(*(c.reshape(-1) for c in v))  # noqa: E731
    pos, dirs, flux, stored = flat(pos), flat(dirs), flat(flux), stored.reshape(-1)
    S = stored.shape[0]
    T = 1 << max(int(S - 1).bit_length(), 4)
    size = initial_radius(scene, settings, lt) if size is None else size
    cell = _cell(pos, size)
    key = jnp.where(stored, _hash(cell, T), T)
    # Sorting all S = (D - 1) P slots costs ~10x sorting the few stored ones (0.6 per photon in
    # fig29_caustics): the stored slots, compacted in slot order, are sorted when they fit in
    # C = P, else (a scene that stores more: high albedo, many bounces) all S slots are. Both
    # sorts are stable over the slots in the same order: the same map, whichever runs.
    C = min(settings.photons, S)

    n = jnp.sum(stored, dtype=jnp.int32)

    def few():
        front = compact(stored, C, fill=S - 1)
        # the fill after the n stored slots sorts last (as an empty slot's key does)
        order = front[jnp.argsort(jnp.where(jnp.arange(C) < n, key[front], T), stable=True)]
        return jnp.concatenate([order, jnp.full((S - C,), S - 1, jnp.int32)]) if S > C else order

    def every():
        return jnp.argsort(key, stable=True).astype(jnp.int32)

    order = jax.lax.cond(n <= C, few, every)
    skey = jnp.where(jnp.arange(S) < n, key[order], T)
    take = lambda v: V3(*(c[order] for c in v))  # noqa: E731
    return PhotonMap(take(pos), take(dirs), take(flux), cell[order], skey, size, T)


def gather(scene, pm: PhotonMap, srf, it, radius) -> tuple[Array, V3]:
    """Photons within ``radius (B,)`` of the visible points ``srf``: ``(M (B,), sum f flux V3)``
    (``f`` the BSDF at the visible point toward where each photon came from).

    The work is the photons of each point's neighbouring cells that its
    sphere reaches (a cell whose box is farther than ``radius`` holds no
    photon within it: skipped), laid end to end: item ``w`` is photon
    ``w - start[c]`` of (point, cell) pair ``c``. They run :data:`GATHER_CHUNK`
    at a time, so the cost is the photons looked at, not the batch's fullest
    cell times every pair."""
    B = radius.shape[0]
    cells = _cell(srf.point, pm.size)[:, None, :] + _OFFSETS[None]  # (B, 27, 3)
    h = _hash(cells, pm.table)
    lo = jnp.searchsorted(pm.key, h, side="left").astype(jnp.int32)
    hi = jnp.searchsorted(pm.key, h, side="right").astype(jnp.int32)
    x = jnp.stack(list(srf.point), -1)[:, None, :]  # (B, 1, 3)
    box = cells.astype(jnp.float32) * pm.size
    gap = jnp.maximum(jnp.maximum(box - x, x - (box + pm.size)), 0.0)
    # a margin of a few ulps: a photon on a cell's face may be floored into either cell
    reach = jnp.sum(gap * gap, -1) <= (radius * radius * 1.0001)[:, None] + 1e-12
    count = jnp.where(srf.hit[:, None] & reach, hi - lo, 0).reshape(-1)  # (B * 27,)
    ends = jnp.cumsum(count)
    total = ends[-1]
    starts = ends - count
    lo, flat_cells = lo.reshape(-1), cells.reshape(B * 27, 3)
    r2 = radius * radius
    S = pm.key.shape[0]
    K = GATHER_CHUNK
    bare = srf._replace(table=None, textures=None)

    def chunk(k, carry):
        m, phi = carry
        w = k * K + jnp.arange(K, dtype=jnp.int32)
        c = jnp.minimum(jnp.searchsorted(ends, w, side="right").astype(jnp.int32), B * 27 - 1)
        b = c // 27
        i = jnp.clip(lo[c] + (w - starts[c]), 0, S - 1)
        valid = (w < total) & jnp.all(pm.cell[i] == flat_cells[c], -1)
        take = lambda a: a[b]  # noqa: E731
        sk = jax.tree.map(take, bare)._replace(table=srf.table, textures=srf.textures)
        ik = it._replace(srf=sk, d=it.d.map(take),
                         refraction=None if it.refraction is None else jax.tree.map(take, it.refraction))
        p = V3(pm.position.x[i], pm.position.y[i], pm.position.z[i])
        dp = p - sk.point
        near = valid & (dot(dp, dp) < r2[b])
        wi = V3(-pm.direction.x[i], -pm.direction.y[i], -pm.direction.z[i])
        fcos = bsdf_eval(scene, ik, wi)
        cos = jnp.maximum(jnp.abs(dot(sk.normal, wi)), 1e-6)
        at = jnp.where(near, b, B)  # not near: dropped
        m = m.at[at].add(1, mode="drop")
        phi = V3(*(a.at[at].add(f / cos * pm.flux[n][i], mode="drop") for n, (a, f) in enumerate(zip(phi, fcos))))
        return m, phi

    z = jnp.zeros((B,), jnp.float32)
    return jax.lax.fori_loop(0, (total + K - 1) // K, chunk, (jnp.zeros((B,), jnp.int32), V3(z, z, z)))


# --------------------------------------------------------------------------
# Camera pass and the per-pixel update
# --------------------------------------------------------------------------


def smooth_share(scene, it) -> Array:
    """Every present kind's :meth:`Material.smooth_share`, merged by material row ``(B,)``."""
    out = None
    for kind in present_kinds(scene):
        p = materials.get(kind).smooth_share(it)
        out = p if out is None else jnp.where(kind_mask(scene, it.srf, kind), p, out)
    return out


def visible_points(scene, table, lt, o: V3, d: V3, pixel, sample, ctx: Context):
    """Follow delta lobes from rays ``o + t d`` ``(B,)``: ``(srf, it, beta, direct V3, depth)``
    of the visible points (``srf.hit`` False where the chain ended without one)."""
    settings, intersector = ctx.settings, ctx.intersector
    D = depth_bound(settings)
    third = "rough_dielectric" in present_kinds(scene)
    B = d.x.shape[0]
    one, zero = jnp.ones((B,)), jnp.zeros((B,))

    def vertex(depth, o, d, beta, direct, active):
        srf = surface(scene, o, d, intersector.closest(scene, o, d), table)
        it = interaction(scene, srf, d, "physical")
        env = V3(*(jnp.where(srf.hit, 0.0, scene.void[k]) for k in range(3)))
        found = emitters.emitted(scene, table, srf, d) + env
        direct = direct + beta * V3(*(jnp.where(active, c, 0.0) for c in found))
        active = active & srf.hit
        u_pick, _ = sample_2d(settings.sampler, ctx.seed, pixel, sample, dimension(depth, 2))
        u1, u2 = sample_2d(settings.sampler, ctx.seed, pixel, sample, dimension(depth, 1))
        direct = next_event(scene, table, lt, srf, it, beta, active, u_pick, u1, u2, intersector, False) + direct
        v1, v2 = sample_2d(settings.sampler, ctx.seed, pixel, sample, dimension(depth, 0))
        v3 = sample_2d(settings.sampler, ctx.seed, pixel, sample, dimension(depth, 3))[0] if third else None
        bs = bsdf_sample(scene, it, v1, v2, v3)
        here = active & ~bs.delta  # the visible point
        # made only when a non-delta lobe is drawn: its photon term is divided by that chance
        share = smooth_share(scene, it)
        vbeta = beta * (1.0 / jnp.where(here & (share > 0), share, 1.0))
        go = active & bs.delta & (depth + 1 < D)
        side = jnp.where(dot(bs.direction, srf.spawn_normal) >= 0, 1.0, -1.0)
        o2 = spawn(srf.point, srf.spawn_normal, srf.t, side, srf.extent)
        beta2 = beta * bs.weight
        go = go & (max_component(beta2) > 0)
        return srf, it, here, o2, bs.direction, beta2, direct, go, vbeta

    o = V3(*(jnp.broadcast_to(c, (B,)) for c in o))
    z3 = V3(zero, zero, zero)
    strip = lambda s: s._replace(table=None, textures=None)  # noqa: E731
    # The visible point's record starts as zeros of the shapes one vertex gives (eval_shape adds
    # nothing to the program): the camera ray's vertex runs inside the loop, one copy of the code.
    shapes = jax.eval_shape(lambda: (lambda r: (strip(r[0]), r[1].d))(
        vertex(0, o, d, V3(one, one, one), z3, jnp.ones((B,), bool))))
    blank = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
    vp = (blank[0], blank[1], V3(one, one, one), jnp.zeros((B,), bool))

    def cond(c):
        return (c[0] < D) & jnp.any(c[5])

    def body(c):
        depth, o, d, beta, direct, active, vp = c
        s, it_, here, o2, d2, beta2, direct, go, vbeta_here = vertex(depth, o, d, beta, direct, active)
        vsrf, vd, vbeta, found = vp
        pick = lambda new, old: jnp.where(jnp.reshape(here, here.shape + (1,) * (new.ndim - 1)), new, old)  # noqa: E731
        vp = (jax.tree.map(pick, strip(s), vsrf), V3(*(jnp.where(here, a, b) for a, b in zip(it_.d, vd))),
              V3(*(jnp.where(here, a, b) for a, b in zip(vbeta_here, vbeta))), found | here)
        return depth + 1, o2, d2, beta2, direct, go, vp

    carry = (jnp.int32(0), o, d, V3(one, one, one), z3, jnp.ones((B,), bool), vp)
    _, _, _, _, direct, _, vp = jax.lax.while_loop(cond, body, carry)
    vsrf, vd, vbeta, found = vp
    vsrf = vsrf._replace(table=table, textures=scene.textures, hit=found)
    vit = interaction(scene, vsrf, vd, "physical")
    return vsrf, vit, vbeta, direct


def update(state: PixelState, m: Array, phi: V3, beta: V3, alpha: float) -> PixelState:
    """Hachisuka and Jensen's progressive update with ``m`` new photons of summed ``f flux`` ``phi``."""
    mf = m.astype(jnp.float32)
    n_new = state.count + alpha * mf
    ratio = jnp.where(m > 0, n_new / jnp.maximum(state.count + mf, 1e-30), 1.0)
    tau = V3(*((t + b * p) * ratio for t, b, p in zip(state.tau, beta, phi)))
    return state._replace(radius=state.radius * jnp.sqrt(ratio), count=jnp.where(m > 0, n_new, state.count),
                          tau=tau)


def estimate(state: PixelState, passes, photons: int) -> V3:
    """The pixels' radiance after ``passes`` passes of ``photons`` photons each."""
    k = jnp.asarray(passes, jnp.float32)
    area = k * photons * jnp.pi * state.radius * state.radius
    return V3(*(dl / k + t / area for dl, t in zip(state.direct, state.tau)))


def pixel_pass(scene, table, lt, pm: PhotonMap, state: PixelState, rays, pixel, sample, ctx: Context):
    """One pass for pixels ``pixel (N,)`` (their rays from ``rays(pixel, sample)``), in batches of
    :data:`BATCH`: the new :class:`PixelState`."""
    N = pixel.shape[0]
    n_b = -(-N // BATCH)
    pad = n_b * BATCH - N
    padded = jax.tree.map(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)]) if pad else a, state)
    pix = jnp.concatenate([pixel, jnp.repeat(pixel[-1:], pad)]) if pad else pixel
    smp = jnp.broadcast_to(jnp.asarray(sample, jnp.uint32), (n_b * BATCH,))

    def batch(b, st):
        sl = lambda a: jax.lax.dynamic_slice_in_dim(a, b * BATCH, BATCH)  # noqa: E731
        sub = jax.tree.map(sl, st)
        p, s = sl(pix), sl(smp)
        o, d = rays(p, s)
        srf, it, beta, direct = visible_points(scene, table, lt, o, d, p, s, ctx)
        m, phi = gather(scene, pm, srf, it, sub.radius)
        new = update(sub, m, phi, beta, ctx.settings.photon_alpha)
        new = new._replace(direct=V3(*(a + c for a, c in zip(new.direct, direct))))
        return jax.tree.map(lambda full, part: jax.lax.dynamic_update_slice_in_dim(full, part, b * BATCH, 0),
                            st, new)

    out = jax.lax.fori_loop(0, n_b, batch, padded)
    return jax.tree.map(lambda a: a[:N], out)


def camera_sampler(ctx: Context):
    """``rays(pixel, sample)``: camera rays through uniformly drawn points of the pixels
    (a box filter, as the path tracer's) of the camera ``ctx.rows`` names."""
    camera = ctx.rows[0]

    def rays(pixel, sample):
        ux, uy = sample_2d(ctx.settings.sampler, ctx.seed, pixel, sample, 0)
        px = (pixel % camera.width).astype(jnp.float32) + ux
        py = (pixel // camera.width).astype(jnp.float32) + uy
        return camera_rays(camera, px, py)

    return rays


def run(scene, o: V3, d: V3, ctx: Context, passes: int | None = None) -> tuple[V3, PixelState]:
    """``passes`` (default ``settings.photon_passes``) SPPM passes for the rays ``o + t d``: the
    radiance ``V3 (N,)`` and the final :class:`PixelState`.

    Pass ``k`` uses camera sample ``ctx.sample * passes + k`` and photon
    pass number ``ctx.sample * passes + k``, so every pixel sees the same
    photons whatever the chunk it is rendered in.
    """
    settings = ctx.settings
    passes = settings.photon_passes if passes is None else passes
    N = ctx.pixel.shape[0]
    table = hit_table(scene)
    lt = emitters.light_table(scene, table)
    rays = camera_sampler(ctx)
    base = jnp.asarray(ctx.sample, jnp.uint32) * jnp.uint32(passes)
    state = init_state(scene, settings, N, lt)

    def one(k, state):
        index = base + k.astype(jnp.uint32)
        pm = photon_map(scene, settings, ctx.intersector, table, lt, ctx.seed, index)
        return pixel_pass(scene, table, lt, pm, state, rays, ctx.pixel, index, ctx)

    state = jax.lax.fori_loop(0, passes, one, state)
    return estimate(state, passes, settings.photons), state


def image_pass(scene, camera, settings, seed, state: PixelState, index, mesh=None) -> PixelState:
    """Pass ``index`` over the whole image (traced): the new per-pixel state ``(H * W,)``.

    The grid's cells are the largest radius of ``state`` (so a state that
    starts from any radii, e.g. :func:`init_state` with ``radius`` replaced,
    runs the same program). ``index`` ``0 .. P - 1`` are the passes that
    ``jaxrt.render`` runs with ``photon_passes = P``.

    ``mesh``: a 1-D :class:`jax.sharding.Mesh` (:func:`jaxrt.parallel.make_mesh`):
    its devices trace a share of the photons each, exchange them (every
    device holds the whole photon map) and run a contiguous share of the
    pixels; ``state`` then has ``H * W`` rounded up to a multiple of the
    device count (:func:`padded_pixels`). The image is the same for any
    device count.
    """
    from ..accel import make_intersector
    from ..sampling import seed_word

    seed = seed_word(seed) if not hasattr(seed, "dtype") else seed
    index = jnp.asarray(index, jnp.uint32)
    size = jnp.max(state.radius)
    intersector = make_intersector(settings.kernel, settings.method, scene)
    axis = None if mesh is None else mesh.axis_names[0]

    def local(scene, state, pixel, seed, index, size):
        ctx = Context(settings, intersector, seed, pixel, 0, (camera, jnp.float32(0), jnp.float32(camera.height)),
                      camera.position)
        table = hit_table(scene)
        lt = emitters.light_table(scene, table)
        pm = photon_map(scene, settings, intersector, table, lt, seed, index, size, axis)
        return pixel_pass(scene, table, lt, pm, state, camera_sampler(ctx), pixel, index, ctx)

    n = state.radius.shape[0]
    pixel = jnp.minimum(jnp.arange(n, dtype=jnp.int32), camera.width * camera.height - 1)
    if mesh is None:
        return local(scene, state, pixel, seed, index, size)
    from jax.sharding import PartitionSpec

    one, split = PartitionSpec(), PartitionSpec(axis)
    fn = jax.shard_map(local, mesh=mesh, in_specs=(one, split, split, one, one, one), out_specs=split,
                       check_vma=False)  # the per-device loops start from zeros not marked as varying
    return fn(scene, state, pixel, seed, index, size)


_image_pass_jit = jax.jit(image_pass, static_argnames=("settings", "mesh"))


def padded_pixels(camera, mesh=None) -> int:
    """Pixel states :func:`image_pass` keeps for ``camera``: ``H * W``, rounded up to a multiple
    of the mesh's device count (the padding repeats the last pixel)."""
    n = camera.width * camera.height
    d = 1 if mesh is None else mesh.devices.size
    return -(-n // d) * d


def passes(scene, camera, settings, seed=0, count: int | None = None, radius: float | None = None, mesh=None):
    """Yield ``(k, image (H, W, 3) NumPy, state)`` after each of ``count`` passes (default
    ``settings.photon_passes``; ``0``: until the caller stops), one compiled pass for any count;
    ``radius`` (traced) replaces the initial radius; ``mesh`` splits each pass over devices
    (:func:`image_pass`; the same image). The image after ``P`` passes is ``jaxrt.render``'s
    with ``photon_passes = P`` (the same photons and camera samples, up to float32 rounding).
    ``jaxrt.progressive`` runs these passes with a time budget."""
    from ..sampling import seed_word

    count = settings.photon_passes if count is None else (count or None)
    n = camera.width * camera.height
    state = init_state(scene, settings, padded_pixels(camera, mesh))
    if radius is not None:
        state = state._replace(radius=jnp.full_like(state.radius, radius))
    seed = seed_word(seed)
    k = 0
    while count is None or k < count:
        state = _image_pass_jit(scene, camera, settings, seed, state, np.uint32(k), mesh)
        k += 1
        mine = state if state.radius.shape[0] == n else jax.tree.map(lambda a: a[:n], state)
        image = estimate(mine, k, settings.photons).stack()
        yield k, np.asarray(image).reshape(camera.height, camera.width, 3), mine


class Photon:
    """Stochastic progressive photon mapping (physical model only): caustics from point lights."""

    name = "photon"
    description = "global illumination and caustics: stochastic progressive photon mapping (physical model)"

    def supports(self, scene, settings) -> str | None:
        """``None``, or why the scene or settings cannot be rendered by this integrator."""
        return physical_support(scene, settings, "photon mapping")

    def frame(self, scene, camera, settings, seed) -> Array:
        """The image ``(H, W, 3)`` after ``settings.photon_passes`` passes (what
        :func:`jaxrt.render.render_image` calls): each pass's photons are traced once for the
        whole frame (:func:`image_pass`), not once per chunk as :meth:`radiance` must."""
        state = init_state(scene, settings, camera.width * camera.height)
        state = jax.lax.fori_loop(0, settings.photon_passes, lambda k, st: image_pass(
            scene, camera, settings, seed, st, k.astype(jnp.uint32)), state)
        return estimate(state, settings.photon_passes, settings.photons).stack().reshape(
            camera.height, camera.width, 3)

    def radiance(self, scene, o: V3, d: V3, ctx: Context, return_stats: bool = False):
        """Colour of camera rays per component ``(N,)`` after ``settings.photon_passes`` passes
        (each call traces its own photons: :meth:`frame` shares them across a whole frame)."""
        if ctx.rows is None:
            raise NotImplementedError("the photon integrator renders camera rays only (ctx.rows names the camera)")
        with jax.named_scope("photons"):
            colour, _ = run(scene, o, d, ctx)
        if return_stats:
            n = ctx.pixel.shape[0]
            return colour, Stats(jnp.zeros((n,), jnp.int32), jnp.zeros((n,), jnp.int32))
        return colour


__all__ = ["Photon", "PhotonMap", "PixelState", "estimate", "gather", "image_pass", "padded_pixels", "passes",
           "photon_map", "run", "update", "visible_points"]
