"""Integrator ``path``: unidirectional path tracing, the physical model's global illumination.

The Monte Carlo estimator of the rendering equation that Mitsuba 3's
``path`` and pbrt-v4's ``PathIntegrator`` compute (docs/path-tracing.md):
from each camera ray a path is extended one vertex at a time; at every
vertex

* light that the path reached by sampling the BSDF is added when it hits an
  emitter (or leaves the scene into the environment), weighted by the power
  heuristic against the light-sampling density of that point;
* next-event estimation: a light is chosen by power and sampled
  (:mod:`jaxrt.emitters`), a shadow ray traced, and its light added with the
  power-heuristic weight against the BSDF's density (1 for delta lights);
* the BSDF is sampled for the next direction (:meth:`jaxrt.materials.Material.sample`),
  the throughput multiplied by ``f cos / pdf``;
* from depth ``rr_depth`` on, Russian roulette continues the path with
  probability ``q = min(max(beta) eta^2, 0.95)`` and divides by ``q``.

``max_depth`` has Mitsuba's meaning (``-1`` unbounded, ``1`` emitters seen
directly, ``2`` direct light). ``strategy="light"`` or ``"bsdf"`` keeps one
of the two estimators of direct light (for tests and teaching: all three
converge to the same image). Paths whose throughput ``max(beta) eta^2``
falls below ``min_weight`` end, as rays lighter than that do in ``whitted``
(a bias of at most ``min_weight`` of the light they would still carry).

The loop is a wavefront over live paths: each depth gathers the live paths
(:func:`jaxrt._compact.compact`) and traces them ``TRACE_BATCH`` at a time,
so a chunk whose paths have mostly ended costs little. A path's numbers
depend only on ``(seed, pixel, sample, dimension)`` (:func:`jaxrt.sampling.sample_2d`),
never on its batch, so the image is the same for any chunk size, tile or
device count.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import emitters, materials
from .._compact import compact
from .._types import Array
from ..camera import camera_rays
from ..lights import pairwise_sum
from ..materials import BSDFSample, Interaction, Material
from ..sampling import sample_2d
from ..shading import hit_table, spawn, surface
from ..vec import V3, dot, where
from . import Context, Stats
from .local import interaction, kind_mask

#: Paths traced together in the wavefront (a static batch; a depth's last batch is padded).
#: The same for every chunk size, so each path is computed by the same program
#: (XLA fuses, and so rounds, a batch of another size differently: 1-ulp changes).
TRACE_BATCH = 1024
#: Russian roulette never continues a path with probability above this (Mitsuba's 0.95).
RR_MAX = 0.95


class PathState(NamedTuple):
    """Named per-path state of the wavefront, all ``(M,)`` (vectors :class:`V3`)."""

    origin: V3
    direction: V3  # unit
    beta: V3  # throughput: product of f cos / pdf (and 1 / q of Russian roulette)
    radiance: V3  # the path's estimate so far
    eta2: Array  # product of eta^2 of the refractions (undoes radiance scaling for RR)
    pdf: Array  # solid-angle pdf of the BSDF sample that made ``direction``
    delta: Array  # bool: ``direction`` comes from a delta lobe (or the camera)
    alive: Array  # bool


# --------------------------------------------------------------------------
# The material interface, merged over the kinds of the scene (static)
# --------------------------------------------------------------------------


def present_kinds(scene) -> dict:
    """The scene's material kinds, each once, in row order (static: a kind not in the scene is not compiled)."""
    return dict.fromkeys(scene.materials.kinds)


def bsdf_sample(scene, it: Interaction, u1, u2, u3=None) -> BSDFSample:
    """Every present kind's :meth:`Material.sample`, merged by material row (``u3``: the third
    uniform of kinds that choose a lobe after a microfacet, see :meth:`Material.sample`)."""
    out = None
    for kind in present_kinds(scene):
        s = materials.get(kind).sample(it, u1, u2, u3)
        s = s._replace(eta=jnp.broadcast_to(jnp.asarray(s.eta, jnp.float32), u1.shape))
        if out is None:
            out = s
            continue
        m = kind_mask(scene, it.srf, kind)
        out = BSDFSample(where(m, s.direction, out.direction), where(m, s.weight, out.weight),
                         jnp.where(m, s.pdf, out.pdf), jnp.where(m, s.delta, out.delta),
                         jnp.where(m, s.eta, out.eta))
    return out


def bsdf_eval(scene, it: Interaction, wi: V3) -> V3:
    """``f cos`` for direction ``wi``, merged by material row."""
    out = None
    for kind in present_kinds(scene):
        f = materials.get(kind).eval(it, wi)
        out = f if out is None else where(kind_mask(scene, it.srf, kind), f, out)
    return out


def bsdf_pdf(scene, it: Interaction, wi: V3) -> Array:
    """The pdf with which :func:`bsdf_sample` picks ``wi``, merged by material row."""
    out = None
    for kind in present_kinds(scene):
        p = materials.get(kind).pdf(it, wi)
        out = p if out is None else jnp.where(kind_mask(scene, it.srf, kind), p, out)
    return out


def power_heuristic(a: Array, b: Array) -> Array:
    """Veach's power heuristic ``a^2 / (a^2 + b^2)`` for densities ``a, b`` (1 where ``b = 0``)."""
    r = b / jnp.where(a > 0, a, 1.0)
    return jnp.where(a > 0, 1.0 / (1.0 + r * r), 0.0)


def max_component(v: V3) -> Array:
    """The largest of the three components, per element (whether a colour is non-zero; a
    throughput's roulette strength)."""
    return jnp.maximum(jnp.maximum(v.x, v.y), v.z)


#: Sample dimensions (pairs) per depth: BSDF, light position, (light choice, roulette),
#: (the BSDF's lobe choice, unused).
DIMS_PER_DEPTH = 4
#: Kinds whose ``sample`` takes a third uniform (the lobe after a sampled microfacet).
THIRD_UNIFORM_KINDS = ("rough_dielectric",)


def dimension(depth, j: int):
    """The 2D sample dimension of use ``j`` at ``depth`` (dimension 0 is the pixel position)."""
    return 1 + DIMS_PER_DEPTH * depth + j


# --------------------------------------------------------------------------
# One vertex of a batch of paths
# --------------------------------------------------------------------------


def next_event(scene, table, lt, srf, it: Interaction, beta: V3, active, u_pick, u1, u2, intersector,
               mis: bool) -> V3:
    """Next-event estimation at the hits ``srf``: a light chosen by power with ``u_pick`` and
    sampled with ``u1, u2``, a shadow ray, and ``beta f cos L_e / p_light`` where unblocked
    (times the power-heuristic weight against the BSDF's density when ``mis``; 0 where not
    ``active``). Also the direct light of :mod:`jaxrt.integrators.photon`'s visible points."""
    with jax.named_scope("next_event"):
        ls = emitters.sample_light(scene, table, lt, srf.point, u_pick, u1, u2)
        side = jnp.where(dot(ls.direction, srf.spawn_normal) >= 0, 1.0, -1.0)  # the facet's side
        origin = spawn(srf.point, srf.spawn_normal, srf.t, side, srf.extent)
        f = bsdf_eval(scene, it, ls.direction)
        useful = active & (ls.pdf > 0) & (max_component(f) > 0)
        with jax.named_scope("shadow_rays"):
            blocked = intersector.occluded(scene, origin, ls.end - origin, ls.t_max)
        w = 1.0 / jnp.where(ls.pdf > 0, ls.pdf, 1.0)
        if mis:
            w = w * jnp.where(ls.delta, 1.0, power_heuristic(ls.pdf, bsdf_pdf(scene, it, ls.direction)))
        w = jnp.where(useful & ~blocked, w, 0.0)
        return beta * f * ls.radiance * w


def extend(scene, table, lt, st: PathState, depth, pixel, sample, ctx: Context):
    """One vertex for a batch of paths ``st`` (``(B,)`` leaves): intersect, add emission (MIS),
    next-event estimation (MIS), sample the BSDF, Russian roulette. Returns the new state."""
    settings, intersector = ctx.settings, ctx.intersector
    strategy, sampler = settings.strategy, settings.sampler
    o, d = st.origin, st.direction
    srf = surface(scene, o, d, intersector.closest(scene, o, d), table)
    it = interaction(scene, srf, d, "physical")

    # Light found by the path itself: an emitter hit, or the environment on a miss.
    env = V3(*(jnp.where(srf.hit, 0.0, scene.void[k]) for k in range(3)))
    found = emitters.emitted(scene, table, srf, d) + env
    if strategy == "bsdf":
        w_found = jnp.ones_like(srf.t)
    else:
        p_light = jnp.where(srf.hit, emitters.hit_pdf(scene, lt, o, srf), emitters.environment_pdf(lt))
        w_found = jnp.where(st.delta, 1.0, 0.0 if strategy == "light" else power_heuristic(st.pdf, p_light))
    w_found = jnp.where(st.alive, w_found, 0.0)
    radiance = st.radiance + st.beta * found * w_found

    active = st.alive & srf.hit
    if settings.max_depth >= 0:
        active = active & (depth + 1 < settings.max_depth)
    u_pick, u_rr = sample_2d(sampler, ctx.seed, pixel, sample, dimension(depth, 2))

    if strategy != "bsdf":  # next-event estimation
        u1, u2 = sample_2d(sampler, ctx.seed, pixel, sample, dimension(depth, 1))
        radiance = radiance + next_event(scene, table, lt, srf, it, st.beta, active, u_pick, u1, u2,
                                         intersector, strategy == "mis")

    u1, u2 = sample_2d(sampler, ctx.seed, pixel, sample, dimension(depth, 0))
    u3 = None
    if any(k in THIRD_UNIFORM_KINDS for k in present_kinds(scene)):  # static
        u3 = sample_2d(sampler, ctx.seed, pixel, sample, dimension(depth, 3))[0]
    bs = bsdf_sample(scene, it, u1, u2, u3)
    beta = st.beta * bs.weight
    eta2 = st.eta2 * bs.eta * bs.eta
    side = jnp.where(dot(bs.direction, srf.spawn_normal) >= 0, 1.0, -1.0)
    origin = spawn(srf.point, srf.spawn_normal, srf.t, side, srf.extent)
    strength = max_component(beta) * eta2
    alive = active & (strength > 0) & (strength >= settings.min_weight)
    if settings.rr_depth <= settings.max_depth or settings.max_depth < 0:
        roulette = depth + 1 >= settings.rr_depth
        q = jnp.where(roulette, jnp.minimum(strength, RR_MAX), 1.0)
        alive = alive & (u_rr < q)
        beta = beta * (1.0 / jnp.where(q > 0, q, 1.0))
    return PathState(origin, bs.direction, beta, radiance, eta2, bs.pdf, bs.delta, alive)


# --------------------------------------------------------------------------
# The wavefront over depth
# --------------------------------------------------------------------------


def trace(scene, st: PathState, pixel: Array, sample: Array, ctx: Context):
    """Extend the ``M`` paths ``st`` until each has ended: ``(radiance V3 (M,), depth (M,), segments (M,))``.

    Each depth compacts the live paths to the front and extends them
    :data:`TRACE_BATCH` at a time (``Settings(compact=0)``: every path, live
    or not, in fixed batches; ``early_exit=False``: all ``max_depth`` depths).
    """
    settings = ctx.settings
    M = st.alive.shape[0]
    B = TRACE_BATCH
    table = hit_table(scene)
    lt = emitters.light_table(scene, table)
    dense = not settings.compact or not settings.early_exit

    def one_depth(carry):
        depth, st, segments, reached = carry
        if dense:
            order, n = jnp.arange(M + B, dtype=jnp.int32), M
        else:
            order, n = compact(st.alive, M + B, fill=M), jnp.sum(st.alive, dtype=jnp.int32)

        def batch(k, c):
            st, segments, reached = c
            idx = jax.lax.dynamic_slice_in_dim(order, k * B, B)
            idx = jnp.where(idx < M, idx, M)  # padding: dropped by the scatters
            j = jnp.minimum(idx, M - 1)
            sub = jax.tree.map(lambda a: a[j], st)
            sub = sub._replace(alive=sub.alive & (idx < M))
            new = extend(scene, table, lt, sub, depth, pixel[j], sample[j], ctx)
            st = jax.tree.map(lambda full, part: full.at[idx].set(part, mode="drop"), st, new)
            traced = jnp.where(sub.alive, idx, M)
            segments = segments.at[traced].add(1, mode="drop")
            reached = reached.at[traced].max(depth, mode="drop")
            return st, segments, reached

        passes = -(-M // B) if dense else (n + B - 1) // B
        st, segments, reached = jax.lax.fori_loop(0, passes, batch, (st, segments, reached))
        return depth + 1, st, segments, reached

    carry = (jnp.int32(0), st, jnp.zeros(M, jnp.int32), jnp.zeros(M, jnp.int32))
    if settings.early_exit:
        def cond(c):
            go = jnp.any(c[1].alive)
            return go & (c[0] < settings.max_depth) if settings.max_depth >= 0 else go

        carry = jax.lax.while_loop(cond, one_depth, carry)
    else:  # a fixed number of depths: differentiable in reverse mode
        carry = jax.lax.fori_loop(0, settings.max_depth, lambda i, c: one_depth(c), carry)
    _, st, segments, reached = carry
    return st.radiance, reached, segments


def radiance(scene, o: V3, d: V3, ctx: Context, return_stats: bool = False):
    """Colour (a :class:`V3` of ``(N,)``) of ``settings.spp`` paths per ray, averaged.

    Sample ``s`` of this call is number ``ctx.sample * spp + s`` of its
    pixel (progressive passes pass their index as ``ctx.sample``). When the
    rays are camera rays through pixels (``ctx.rows`` names the camera),
    each sample goes through its own uniformly drawn point of the pixel (a
    box filter, as Mitsuba's ``box`` reconstruction filter); other rays are
    traced as given.
    """
    settings = ctx.settings
    N = d.x.shape[0]
    S = settings.spp
    M = N * S
    pix = jnp.repeat(ctx.pixel, S)
    sample = (jnp.tile(jnp.arange(S, dtype=jnp.uint32), N)
              + jnp.repeat(jnp.broadcast_to(jnp.asarray(ctx.sample, jnp.uint32) * S, (N,)), S))
    if ctx.rows is not None:
        camera = ctx.rows[0]
        ux, uy = sample_2d(settings.sampler, ctx.seed, pix, sample, 0)
        px = (pix % camera.width).astype(jnp.float32) + ux
        py = (pix // camera.width).astype(jnp.float32) + uy
        o, d = camera_rays(camera, px, py)
    else:
        d = d.map(lambda a: jnp.repeat(a, S))
        if o.x.ndim:
            o = o.map(lambda a: jnp.repeat(a, S))
    o = V3(*(jnp.broadcast_to(c, (M,)) for c in o))
    zero, one = jnp.zeros((M,)), jnp.ones((M,))
    st = PathState(o, d, V3(one, one, one), V3(zero, zero, zero), one, zero, jnp.ones((M,), bool),
                   jnp.ones((M,), bool) if settings.max_depth != 0 else jnp.zeros((M,), bool))
    L, reached, segments = trace(scene, st, pix, sample, ctx)
    # A fixed pairwise order: XLA's reductions sum in an order that depends on N.
    colour = L.map(lambda a: pairwise_sum(a.reshape(N, S)) * (1.0 / S)) if S > 1 else L
    if return_stats:
        return colour, Stats(reached.reshape(N, S).max(1), segments.reshape(N, S).sum(1))
    return colour


def _samples(kind: str) -> bool:
    """Whether material ``kind`` answers the BSDF queries (declares sample, eval and pdf)."""
    m = type(materials.get(kind))
    return all(getattr(m, q) is not getattr(Material, q) for q in ("sample", "eval", "pdf"))


def physical_support(scene, settings, method: str) -> str | None:
    """``None``, or why ``method`` (a radiance integrator: ``path``, ``photon``) cannot render the
    scene: the report's model, or a material without the BSDF queries."""
    if settings.model != "physical":
        return (f"{method} computes radiance, which the report's model does not define; "
                "use model='physical' (--model physical)")
    for kind in present_kinds(scene):
        if not _samples(kind):
            return f"material {kind!r} does not implement sample/eval/pdf; use another material"
    return None


class Path:
    """Unidirectional path tracing with next-event estimation and MIS (physical model only)."""

    name = "path"
    description = "global illumination: path tracing with next-event estimation and MIS (physical model)"

    def supports(self, scene, settings) -> str | None:
        """``None``, or why the scene or settings cannot be rendered by this integrator."""
        return physical_support(scene, settings, "the path tracer")

    def radiance(self, scene, o: V3, d: V3, ctx: Context, return_stats: bool = False):
        """Colour of rays ``o + t d`` per component ``(N,)``, and :class:`Stats` if asked."""
        with jax.named_scope("paths"):
            return radiance(scene, o, d, ctx, return_stats)
