"""Area lights as grids of point lights: soft shadows (report §11).

An :class:`AreaLight` is a rectangle (``corner``, ``edge_u``, ``edge_v``)
divided into ``nx x ny`` cells. The report puts one point light in each cell:
at its centre (``jittered=False``, §11.1) or at a random position inside it
drawn anew for every shaded point (``jittered=True``, §11.2). Each light has
``power / L``, so the total never changes with ``L = nx * ny``, and the
direct light is the sum over the lights of eq. 4 with shadows (eq. 14 with
the full-power terms averaged).

The grid's shadow rays are traced per shaded point, all ``L`` at once (a
bundle sharing the point as origin), a batch of points at a time, so memory
stays bounded for any ``L`` (see :func:`grid_direct_light`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from . import sampling
from ._types import Array
from .sampling import RandomContext
from .scene import PointLight, SceneError, pytree_dataclass
from .shading import irradiance_factor, point_light_factor, spawn
from .vec import V3

#: Shadow rays traced at once: points per pass times ``L`` (bounds memory, not results).
SHADOW_RAYS_PER_GROUP = 1 << 18


@pytree_dataclass(static=("nx", "ny", "jittered"))
class AreaLight:
    """A rectangular light, sampled by an ``nx x ny`` grid of point lights.

    Attributes:
      corner: ``(3,)`` one corner of the rectangle (world space).
      edge_u: ``(3,)`` one edge from ``corner``.
      edge_v: ``(3,)`` the other edge from ``corner``.
      power: ``(3,)`` total RGB power, shared equally by the ``nx * ny`` lights.
      nx: static grid size along ``edge_u``.
      ny: static grid size along ``edge_v``.
      jittered: static; one random point per cell (§11.2) when True, cell centres (§11.1) when False.
    """

    corner: Array
    edge_u: Array
    edge_v: Array
    power: Array
    nx: int = 1
    ny: int = 1
    jittered: bool = False

    @property
    def count(self) -> int:
        """Number of point lights in the grid, ``nx * ny`` (static)."""
        return self.nx * self.ny

    @property
    def centre(self) -> Array:
        """``(3,)`` the centre of the rectangle."""
        return self.corner + 0.5 * (self.edge_u + self.edge_v)


def with_grid(light: AreaLight, nx: int, ny: int, jittered: bool) -> AreaLight:
    """The same rectangle and power with another grid (``--lights jittered:16x16``)."""
    for name, v in (("nx", nx), ("ny", ny)):
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1024:
            raise SceneError(f"lights: grid {name}={v!r} is out of range; use e.g. uniform:4x4 (1..1024 per side)")
    return AreaLight(light.corner, light.edge_u, light.edge_v, light.power, nx, ny, bool(jittered))


def parse_grid(text: str) -> tuple[int, int, bool]:
    """``"uniform:4x4"`` / ``"jittered:16x16"`` -> ``(nx, ny, jittered)``."""
    try:
        kind, size = text.split(":")
        nx, ny = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise SceneError(f"lights: {text!r} is not a light grid; write uniform:NxM or jittered:NxM, e.g. jittered:16x16") from None
    if kind not in ("uniform", "jittered"):
        raise SceneError(f"lights: unknown grid kind {kind!r}; use uniform or jittered")
    return nx, ny, kind == "jittered"


def jitter_prefix(rng: RandomContext, n: int) -> Array:
    """``(n,)`` uint32: the part of each point's light-jitter hash that does not depend on the light.

    ``sampling.uniform(seed, pixel, sample, depth, stream)`` hashes its
    arguments in turn; the first four are the point's, so that part is hashed
    once per point and only the stream (the light) once per ray.
    """
    return sampling.hash_ints(rng.seed, jnp.broadcast_to(rng.pixel, (n,)), jnp.broadcast_to(rng.sample, (n,)),
                              rng.depth)


def offsets(light: AreaLight, prefix: Array | None = None) -> tuple[Array, Array]:
    """``(u, v)`` in ``[0, 1)`` of every light on the rectangle: ``(L,)`` at the cell centres
    (uniform grids, ``prefix`` unused), or ``(P, L)`` jittered inside the cells, one draw
    per point and light, from the points' :func:`jitter_prefix` ``(P,)``.

    The draw is ``sampling.uniform(seed, pixel, sample, depth, stream)`` with
    one stream per axis and light (the light index folded into the stream
    number, so each (point, light) pair gets independent draws)."""
    i = jnp.arange(light.count)
    cx, cy = (i % light.nx).astype(jnp.float32), (i // light.nx).astype(jnp.float32)
    if not light.jittered:
        return (cx + 0.5) / light.nx, (cy + 0.5) / light.ny
    if prefix is None:
        raise ValueError("a jittered light grid needs a RandomContext")
    i = i[None]

    def draw(stream):  # == sampling.uniform(seed, pixel, sample, depth, stream), from the prefix
        bits = sampling.lowbias32(prefix[:, None] ^ stream.astype(jnp.uint32)) >> 8
        # < 2**24, so as int32 the same value (XLA:CPU converts int32 to
        # float natively, uint32 in several steps).
        bits = jax.lax.bitcast_convert_type(bits, jnp.int32)
        return bits.astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))

    return ((cx + draw(sampling.STREAM_LIGHT_X + 16 * i)) / light.nx,
            (cy + draw(sampling.STREAM_LIGHT_Y + 16 * i)) / light.ny)


def cell_offsets(light: AreaLight, rng: RandomContext | None, n: int) -> tuple[Array, Array]:
    """:func:`offsets` for ``n`` points keyed by ``rng``: ``(L,)`` uniform, ``(n, L)`` jittered."""
    return offsets(light, jitter_prefix(rng, n) if light.jittered and rng is not None else None)


def light_positions(light: AreaLight, rng: RandomContext | None, n: int) -> Array:
    """Positions of the grid's lights: ``(L, 3)`` uniform or ``(N, L, 3)`` jittered."""
    u, v = cell_offsets(light, rng, n)
    return light.corner + u[..., None] * light.edge_u + v[..., None] * light.edge_v


def grid_direct_light(scene, srf, intersector, rng: RandomContext | None) -> V3:
    """Sum over the grid of eq. 4 with shadows for the points of ``srf`` (a
    :class:`jaxrt.shading.Surface`): ``D`` per component, ``(N,)`` each.

    A 1x1 uniform grid is the point light at the rectangle's centre
    (:func:`jaxrt.shading.point_light_factor`). Larger grids add, per point
    and light, the same term (``P_l max(r_hat . n, 0) / (4 pi r^2)``,
    ``P_l = power / L``), 0 when the light's shadow segment is blocked; the
    segment starts where the point light's does (:func:`jaxrt.shading.spawn`)
    and ends on the light.

    The ``L`` segments of a point share their origin and end on the light's
    rectangle, so an intersector that declares the ``bundles`` capability
    (:mod:`jaxrt.accel`) traces them as one bundle, and only against the
    primitives that may block that point (points with no candidates are
    batched together and trace nothing); another intersector traces them as
    ``N * L`` separate segments, the same ones. Points go
    ``SHADOW_RAYS_PER_GROUP // L`` at a time (``lax.map``), so memory stays
    bounded for any ``N`` and ``L``. A point's terms are summed in a fixed
    pairwise order, the same with and without shadows and in any batch, so
    images do not depend on chunking or batching, and a shadowed point is
    never brighter than unshadowed.
    """
    light = scene.area_light
    n = srf.t.shape[0]
    if light.count == 1 and not light.jittered:
        g = point_light_factor(scene.replace(light=PointLight(light.centre, light.power)), srf, intersector)
        return V3(*(light.power[k] * g for k in range(3)))
    L = light.count
    P = max(1, min(n, SHADOW_RAYS_PER_GROUP // L))  # points per pass
    n_pass = -(-n // P)
    pad = n_pass * P - n

    def padded(a):  # (N, ...) -> (n_pass * P, ...), repeating the last point
        a = jnp.broadcast_to(a, (n,) + jnp.shape(a)[1:])
        return jnp.concatenate([a, jnp.repeat(a[-1:], pad, 0)]) if pad else a

    def passes(a):
        return a.reshape((n_pass, P) + a.shape[1:])

    if light.jittered:
        if rng is None:
            raise ValueError("a jittered light grid needs a RandomContext")
        prefix = jitter_prefix(rng, n)
    else:
        prefix = jnp.zeros((n,), jnp.uint32)
    # The shadow segments start where the point light's start.
    origin = spawn(srf.point, srf.spawn_normal, srf.t, extent=srf.extent)
    point, normal, prefix, origin = (padded(a) for a in (srf.point.stack(), srf.normal.stack(), prefix,
                                                         origin.stack()))
    rect = (light.corner, light.edge_u, light.edge_v)
    bundled = intersector is not None and "bundles" in intersector.capabilities
    if bundled:
        # Which primitives may shadow each point. Points with none go first,
        # so most passes trace no shadow ray at all (a point's answer depends
        # on the point alone, not on its pass).
        cand = jax.lax.map(lambda o: intersector.rect_candidates(scene, o, rect), passes(origin))
        cand = jnp.moveaxis(cand, 0, 1).reshape(cand.shape[1], n_pass * P)  # (W, N)
        perm = _partition(jnp.any(cand != 0, 0))
        point, normal, prefix, origin = (a[perm] for a in (point, normal, prefix, origin))
        cand = cand[:, perm]
    else:
        cand = jnp.zeros((1, n_pass * P), jnp.uint32)

    def one_pass(args):
        point, normal, h, o, cand = args
        u, v = offsets(light, h)
        u, v = (jnp.broadcast_to(a, (P, L)) for a in (u, v))
        c, eu, ev = rect
        lx, ly, lz = (c[k] + u * eu[k] + v * ev[k] for k in range(3))  # as light_positions
        # Eq. 4 for every (point, light) pair: (P, L) arrays, a point's numbers (P, 1).
        g = irradiance_factor(V3(lx, ly, lz) - V3.of(point[:, None]), V3.of(normal[:, None]))
        if intersector is not None:
            with jax.named_scope("shadow_rays"):
                if bundled:
                    blocked = intersector.occluded_to_rect(scene, o, rect, u, v, cand)
                else:  # the same segments one by one
                    d = V3(*(e - o[:, k : k + 1] for k, e in enumerate((lx, ly, lz)))).map(lambda a: a.reshape(-1))
                    oo = V3.of(jnp.broadcast_to(o[:, None], (P, L, 3)).reshape(P * L, 3))
                    blocked = intersector.occluded(scene, oo, d, jnp.ones((P * L,), jnp.float32)).reshape(P, L)
            g = jnp.where(blocked, 0.0, g)
        return pairwise_sum(g)

    with jax.named_scope("light_grid"):
        out = jax.lax.map(one_pass, tuple(passes(a) for a in (point, normal, prefix, origin)) + (
            jnp.moveaxis(cand.reshape(cand.shape[0], n_pass, P), 1, 0),))
    out = out.reshape(n_pass * P)
    if bundled:
        out = jnp.zeros_like(out).at[perm].set(out, unique_indices=True)
    out = out[:n]
    return V3(*((light.power[k] / L) * out for k in range(3)))


def _partition(flag: Array) -> Array:
    """A permutation putting the ``False`` entries of ``flag (N,)`` first, each side in order."""
    n = flag.shape[0]
    f = flag.astype(jnp.int32)
    before = jnp.cumsum(f) - f  # True entries before each
    n_false = n - jnp.sum(f)
    i = jnp.arange(n, dtype=jnp.int32)
    dest = jnp.where(flag, n_false + before, i - before)
    return jnp.zeros((n,), jnp.int32).at[dest].set(i, unique_indices=True)


def pairwise_sum(x: Array) -> Array:
    """Sum over axis 1 in a fixed pairwise order (independent of the other axes' sizes)."""
    while x.shape[1] > 1:
        if x.shape[1] % 2:
            x = jnp.concatenate([x, jnp.zeros_like(x[:, :1])], 1)
        h = x.shape[1] // 2
        x = x[:, :h] + x[:, h:]
    return x[:, 0]


#: Vertices within this distance of the light's plane, relative to the light's
#: larger side, belong to the ceiling around its opening or to the fixture
#: hanging under it (the fixture is 0.06 deep for a side of 1/3: 0.18 sides).
_OPENING_BAND = 0.25
#: Relative tolerance of "this vertex lies on an edge line of the opening".
_EDGE_TOL = 1e-4


def move_area_light(scene, step: Array):
    """Move ``scene.area_light`` by the world vector ``step (3,)``, and the geometry built around it.

    What moves (see :func:`jaxrt.scenes.cornell_scene` for how the opening is
    built):

    * the light grid's rectangle and ``scene.light`` (at its centre) by the whole ``step``;
    * the light surface (the ``emitter`` triangles) by the whole ``step``;
    * the opening, by the part of ``step`` along the light's plane: every
      vertex near the plane (the ceiling round the hole, the fixture) that
      lies on one of the opening's edge lines slides with that edge, so the
      hole and the fixture stay above the light and the ceiling stays closed
      round them. That part is clamped so the opening stays inside the
      ceiling (the outermost in-plane vertices); the light and its surface
      then move by the clamped part too.

    The part of ``step`` across the plane (the report's "down") moves only the
    light and its surface. Pure ``jnp``: traced, so moving a light never
    recompiles a kernel, and ``vmap``/``jit`` apply. A scene without an area
    light is returned unchanged.
    """
    light = scene.area_light
    if light is None:
        return scene
    step = jnp.asarray(step, jnp.float32)
    eu, ev = light.edge_u, light.edge_v
    lu2, lv2 = jnp.dot(eu, eu), jnp.dot(ev, ev)
    n = jnp.cross(eu, ev)
    n = n / jnp.linalg.norm(n)
    side = jnp.sqrt(jnp.maximum(lu2, lv2))
    tri = scene.triangles
    rel = tri.points - light.corner  # (V, 3): vertices are shared, so each moves once
    a, b, h = rel @ eu / lu2, rel @ ev / lv2, rel @ n  # (V,) each, the opening is [0, 1]^2
    near = jnp.abs(h) <= _OPENING_BAND * side
    emits_tri = scene.materials.is_kind("emitter")[tri.material]  # (T,)
    # A vertex of an emitting triangle moves with the light (its fixture).
    emits = jax.ops.segment_max(jnp.repeat(emits_tri, 3).astype(jnp.int32), tri.faces.reshape(-1),
                                num_segments=tri.points.shape[0]) > 0
    plane = near & ~emits
    on_u = plane & ((jnp.abs(a) <= _EDGE_TOL) | (jnp.abs(a - 1) <= _EDGE_TOL))  # slide along edge_u
    on_v = plane & ((jnp.abs(b) <= _EDGE_TOL) | (jnp.abs(b - 1) <= _EDGE_TOL))

    def clamp(d, coord, on):
        # The triangles that touch the opening's edge lines (the ceiling
        # round the hole, the fixture) bound how far those lines may slide.
        corner_plane = near[tri.faces] & ~emits_tri[:, None]  # (T, 3)
        touch = corner_plane & jnp.any(on[tri.faces], axis=1)[:, None]
        c = coord[tri.faces]
        lo = jnp.min(jnp.where(touch, c, jnp.inf))
        hi = jnp.max(jnp.where(touch, c, -jnp.inf)) - 1
        return jnp.where(jnp.any(touch), jnp.clip(d, lo, hi), d)

    # The in-plane step in units of the edges, clamped.
    da = clamp(jnp.dot(step, eu) / lu2, a, on_u)
    db = clamp(jnp.dot(step, ev) / lv2, b, on_v)
    move = da * eu + db * ev + jnp.dot(step, n) * n  # what the light and its surface do
    shift = (on_u[:, None] * (da * eu) + on_v[:, None] * (db * ev) + emits[:, None] * move)
    triangles = dataclasses.replace(tri, points=tri.points + shift)
    moved = AreaLight(light.corner + move, eu, ev, light.power, light.nx, light.ny, light.jittered)
    bvh = scene.bvh
    if bvh is not None:  # same tree, boxes round the moved vertices
        from .accel.bvh import refit

        bvh = refit(bvh, triangles.vertices)
    return scene.replace(triangles=triangles, area_light=moved, bvh=bvh,
                         light=PointLight(moved.centre, scene.light.power))
