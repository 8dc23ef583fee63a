"""Differentiable rendering: derivatives through hits, and through visibility (edge sampling).

Two parts, both opt-in, so the forward renderer's program is unchanged:

* ``Settings(gradients="interior")`` wraps the intersector in
  :class:`Differentiable`: the search for the closest primitive runs as
  before (in float32, its answer a constant for autodiff), then the winner's
  distance is re-evaluated as a differentiable function of the ray and the
  primitive (the plane of a triangle, the quadratic of a sphere). Every
  sample's value is then exactly differentiable with respect to everything
  smooth (colours, light, camera, IOR through glass, and geometry *inside*
  the image of a primitive). This is the *interior* term of Li et al. (2018)
  and what Mitsuba 3's ``prb`` computes.
* :func:`render_image` adds the *boundary* term for primary visibility by
  edge sampling (Li, Aittala, Durand and Lehtinen, "Differentiable Monte
  Carlo Ray Tracing through Edge Sampling", SIGGRAPH Asia 2018): the image is
  the pixel-area integral (box filter), estimated with jittered samples, and
  its derivative gets, for points sampled on the screen-space silhouettes of
  triangle edges and spheres, the jump of radiance across the silhouette
  times the silhouette's normal velocity. Unbiased up to the finite offset
  at which the jump is measured (``EDGE_OFFSET`` pixels); shadow boundaries
  are not covered (``docs/gradients.md``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import antialias, geometry
from ._types import Array, Image
from .camera import Camera
from .render import chunked, render_points
from .sampling import seed_word, uniform
from .scene import Scene, SceneError
from .settings import Settings
from .vec import V3, as_v3, cross, dot


def _search_copy(tree):
    """``tree`` detached and in float32: what the (non-differentiable) closest-hit search reads."""
    def leaf(a):
        a = jax.lax.stop_gradient(a)
        return a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a
    return jax.tree.map(leaf, tree)


def winner_distance(scene, o: V3, d: V3, hit: geometry.Hit) -> Array:
    """``(N,)`` the distance along ``o + t d`` to the plane or sphere of each ray's winning primitive.

    Differentiable in the rays and the primitives; where the winner was
    missed (``hit.prim < 0``) it is ``hit.t`` (``inf``). A triangle's ``t`` is
    the ray-plane distance ``(v0 - o) . n / (d . n)``, the number Möller-Trumbore
    (§6) computes for a hit; a sphere's is the root of §5's quadratic that
    the search found (near from outside, far from inside), with the
    discriminant from the centre's distance to the line as in
    :func:`jaxrt.geometry.intersect_sphere`.
    """
    o, d = as_v3(o), as_v3(d)
    n_tri = scene.triangles.count
    prim = jnp.maximum(hit.prim, 0)
    found = hit.prim >= 0
    t = jnp.zeros_like(d.x)
    if n_tri:
        v = scene.triangles.vertices[jnp.minimum(prim, n_tri - 1)]  # (N, 3, 3)
        v0, e1, e2 = V3.of(v[:, 0]), V3.of(v[:, 1] - v[:, 0]), V3.of(v[:, 2] - v[:, 0])
        n = cross(e1, e2)
        dn = dot(d, n)
        t_tri = dot(v0 - o, n) / jnp.where(dn == 0, 1.0, dn)
        t = t_tri
    if scene.has_spheres:
        s = jnp.clip(prim - n_tri, 0, scene.spheres.count - 1)
        c, r = V3.of(scene.spheres.center[s]), scene.spheres.radius[s]
        oc = o - c
        a = dot(d, d)
        b = dot(oc, d)
        perp = oc - (b / a) * d
        h = r * r - dot(perp, perp)
        # A hit has h >= 0; the floor keeps sqrt's derivative finite at a grazing ray.
        root = jnp.sqrt(jnp.maximum(a * h, jnp.finfo(d.x.dtype).tiny))
        outside = dot(oc, oc) > r * r
        t_sph = (-b + jnp.where(outside, -root, root)) / a
        t = t_sph if not n_tri else jnp.where(prim < n_tri, t, t_sph)
    return jnp.where(found, t, hit.t)


class Differentiable:
    """An intersector whose closest hits are differentiable (``Settings(gradients="interior")``).

    Wraps another intersector (``inner``): the search, shadow rays and bundles
    run on a detached float32 copy of the scene and rays (which primitive a
    ray meets is piecewise constant: it has no derivative), then the
    winner's distance is re-evaluated differentiably
    (:func:`winner_distance`) in the rays' own precision. The hit point
    ``o + t d``, its normal and everything shaded from it then carry exact
    derivatives; moving geometry changes *which* primitive a ray meets only
    through the boundary term of :func:`render_image`.
    """

    name = "differentiable"

    def __init__(self, inner):
        self.inner = inner
        self.capabilities = inner.capabilities
        self.method = getattr(inner, "method", "moller-trumbore")

    def closest(self, scene, o: V3, d: V3, rows=None) -> geometry.Hit:
        """Closest hits ``Hit(t, prim)``, ``t`` differentiable in the rays and the winner."""
        o, d = as_v3(o), as_v3(d)
        hit = self.inner.closest(_search_copy(scene), _search_copy(o), _search_copy(d),
                                 rows=None if rows is None else _search_copy(rows))
        return geometry.Hit(winner_distance(scene, o, d, hit), hit.prim)

    def occluded(self, scene, o: V3, d: V3, t_max, viewer=None) -> Array:
        """Shadow segments, as ``inner`` answers them (a boolean: no derivative)."""
        return self.inner.occluded(_search_copy(scene), _search_copy(as_v3(o)), _search_copy(as_v3(d)),
                                   _search_copy(t_max), viewer=None if viewer is None else _search_copy(viewer))

    def rect_candidates(self, scene, o, rect):
        """``inner``'s bundle candidates on detached float32 inputs."""
        return self.inner.rect_candidates(_search_copy(scene), _search_copy(o), _search_copy(rect))

    def occluded_to_rect(self, scene, o, rect, u, v, candidates=None):
        """``inner``'s bundled shadow segments on detached float32 inputs."""
        return self.inner.occluded_to_rect(_search_copy(scene), _search_copy(o), _search_copy(rect),
                                           _search_copy(u), _search_copy(v), candidates)


# --------------------------------------------------------------------------
# The boundary term of primary visibility: edge sampling (Li et al. 2018)
# --------------------------------------------------------------------------

#: How far (in pixels) on either side of a silhouette the radiance jump is
#: measured. The estimate is unbiased as this goes to 0; at 1e-3 pixels the
#: jump is that of the two surfaces at the edge up to their shading's change
#: over a thousandth of a pixel, far below the estimator's noise.
EDGE_OFFSET = 1e-3
#: Camera-space depth (world units) in front of which edge points count:
#: parts of edges behind the camera have no image.
NEAR = 1e-4
#: Random streams of the edge samples (apart from the integrators' streams).
STREAM_CURVE, STREAM_ALONG = 8, 9


class Edges(NamedTuple):
    """The triangle edges whose image can be a discontinuity: ``a, b (E,)`` rows of
    ``scene.triangles.points`` (see :func:`edge_table`)."""

    a: Array
    b: Array


def edge_table(scene: Scene) -> Edges:
    """The scene's triangle edges that may be silhouettes, each once (host side, NumPy).

    Edges are merged by their endpoints' coordinates (a wall's edge and the
    floor's edge along the same corner are one edge, so its jump is counted
    once). An edge shared by exactly two coplanar faces of one material is
    left out: radiance is continuous across it. Needs a concrete scene: build
    it once, outside ``jit`` and ``grad``, and pass it to :func:`render_image`.
    """
    try:
        points = np.asarray(scene.triangles.points, np.float64)
        faces = np.asarray(scene.triangles.faces)
        material = np.asarray(scene.triangles.material)
    except jax.errors.TracerArrayConversionError:
        raise SceneError("edges: the scene is traced (inside jit or grad); build jaxrt.diff.edge_table(scene) "
                         "outside and pass it as edges=") from None
    v = points[faces]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    seen: dict[tuple, list] = {}
    for f, face in enumerate(faces):
        for i, j in ((0, 1), (1, 2), (2, 0)):
            a, b = int(face[i]), int(face[j])
            key = tuple(sorted((tuple(points[a]), tuple(points[b]))))
            seen.setdefault(key, [a, b, []])[2].append(f)
    a_rows, b_rows = [], []
    for a, b, fs in seen.values():
        if len(fs) == 2 and material[fs[0]] == material[fs[1]] and abs(n[fs[0]] @ n[fs[1]]) > 1 - 1e-6:
            continue
        a_rows.append(a)
        b_rows.append(b)
    return Edges(jnp.asarray(np.asarray(a_rows, np.int32).reshape(-1)), jnp.asarray(np.asarray(b_rows, np.int32).reshape(-1)))


def project(camera: Camera, p: V3) -> tuple[Array, Array, Array]:
    """Image position ``(px, py)`` in continuous pixels and camera-space depth of world points ``p``
    (the inverse of :func:`jaxrt.camera.camera_rays`: ``R^T (p - o)`` scaled by ``f / z``)."""
    R, o = camera.rotation, camera.position
    q = p - V3.of(o)
    lx, ly, lz = (R[0, k] * q.x + R[1, k] * q.y + R[2, k] * q.z for k in range(3))
    z = jnp.where(lz > NEAR, lz, NEAR)  # points behind are dropped by the caller
    return camera.width / 2 + camera.focal * lx / z, camera.height / 2 + camera.focal * ly / z, lz


def _curves(scene: Scene, camera: Camera, edges: Edges):
    """Every curve whose image may be a silhouette, as ``point(k, s) -> V3`` for ``s`` in ``[0, 1)``
    and the number of curves: the triangle edges (clipped to the part in front
    of the camera), then each sphere's silhouette circle as seen from the camera."""
    n_e = edges.a.shape[0]
    pa, pb = V3.of(scene.triangles.points[edges.a]), V3.of(scene.triangles.points[edges.b])
    # The part in front of the camera, as a detached parameter range [s0, s1].
    _, _, za = project(camera, jax.lax.stop_gradient(pa))
    _, _, zb = project(camera, jax.lax.stop_gradient(pb))
    dz = jnp.where(za == zb, 1.0, zb - za)
    cut = jnp.clip((NEAR - za) / dz, 0.0, 1.0)
    s0 = jnp.where(za < NEAR, cut, 0.0)
    s1 = jnp.where(zb < NEAR, cut, 1.0)
    s0, s1 = jax.lax.stop_gradient(s0), jax.lax.stop_gradient(s1)
    sph = scene.spheres
    if scene.has_spheres:
        v = V3.of(camera.position - sph.center)  # centre to eye
        d2 = dot(v, v)
        r2 = sph.radius**2
        k = jnp.where(d2 > r2, r2 / d2, 0.0)
        centre = V3.of(sph.center) + v * k  # the silhouette circle's centre and radius
        radius = sph.radius * jnp.sqrt(1.0 - k)
        vhat = v * jax.lax.rsqrt(d2)
        axis = V3(jnp.where(jnp.abs(vhat.x) < 0.9, 1.0, 0.0), jnp.where(jnp.abs(vhat.x) < 0.9, 0.0, 1.0), 0.0 * vhat.z)
        u = cross(vhat, axis)
        u = u * jax.lax.rsqrt(dot(u, u))
        w = cross(vhat, u)

    def point(k, s):
        if not scene.has_spheres:
            e = jnp.minimum(k, n_e - 1)
        else:
            e = jnp.clip(k, 0, max(n_e - 1, 0))
        if n_e:
            sig = s0[e] + s * (s1[e] - s0[e])
            on_edge = V3(*(a[e] + sig * (b[e] - a[e]) for a, b in zip(pa, pb)))
        if not scene.has_spheres:
            return on_edge
        j = jnp.clip(k - n_e, 0, sph.count - 1)
        phi = 2 * jnp.pi * s
        cos, sin = jnp.cos(phi), jnp.sin(phi)
        on_circle = V3(*(c[j] + radius[j] * (cos * uu[j] + sin * ww[j]) for c, uu, ww in zip(centre, u, w)))
        if not n_e:
            return on_circle
        return V3(*(jnp.where(k < n_e, a, b) for a, b in zip(on_edge, on_circle)))

    return point, n_e + sph.count


def boundary_image(scene: Scene, camera: Camera, settings: Settings, seed, edges: Edges, samples: int) -> Image:
    """``(H, W, 3)`` zeros whose derivative is the boundary term of the pixel-area image.

    ``samples`` points are drawn on the silhouette curves (:func:`_curves`),
    a curve with probability proportional to its image's length, a point
    uniformly in its parameter; at each, the radiance just on either side,
    ``f(x - eps n) - f(x + eps n)`` (``n`` the image normal of the curve,
    ``eps`` = :data:`EDGE_OFFSET`), is the jump that moves with the curve.
    Each sample adds ``stop_gradient(jump * weight) * n . (x(theta) - stop_gradient(x))``
    to its pixel: zero, with the derivative ``jump * weight * (n . dx/dtheta)``,
    the sample's share of ``integral over the silhouette of jump * normal velocity``
    (Li et al. 2018, eq. 7), ``weight`` being ``|dx/ds| / (pdf of the curve * samples)``.
    Points hidden behind other surfaces see the same surface on both sides: zero jump.
    """
    seed = seed_word(seed)
    W, H = camera.width, camera.height
    still = jax.lax.stop_gradient
    point, n_curves = _curves(scene, camera, edges)
    scene_d, camera_d = still(scene), still(camera)
    point_d, _ = _curves(scene_d, camera_d, edges)
    dtype = jnp.result_type(camera.focal, scene.light.power)

    def image_of(k, s):
        px, py, z = project(camera_d, point_d(k, s))
        return px, py, z

    # Each curve's image length from 16 chords (detached): it sets the curve's probability only.
    grid = jnp.linspace(0.0, 1.0, 17, dtype=dtype)
    ks = jnp.arange(n_curves)
    gx, gy, gz = jax.vmap(lambda s: image_of(ks, s))(grid)  # (17, C)
    length = jnp.sum(jnp.hypot(jnp.diff(gx, axis=0), jnp.diff(gy, axis=0)) * ((gz[1:] > NEAR) & (gz[:-1] > NEAR)), 0)
    cdf = jnp.cumsum(length)
    total = cdf[-1]

    i = jnp.arange(samples, dtype=jnp.int32)
    u_curve = uniform(seed, i, 0, 0, STREAM_CURVE).astype(dtype)
    u_along = uniform(seed, i, 0, 0, STREAM_ALONG).astype(dtype)
    k = jnp.minimum(jnp.searchsorted(cdf, u_curve * total, side="right"), n_curves - 1)
    (px, py, z), (dx, dy, _) = jax.jvp(lambda s: image_of(k, s), (u_along,), (jnp.ones_like(u_along),))
    speed = jnp.hypot(dx, dy)
    nx, ny = -dy / jnp.where(speed > 0, speed, 1.0), dx / jnp.where(speed > 0, speed, 1.0)
    prob = length[k] / jnp.where(total > 0, total, 1.0)
    weight = jnp.where((prob > 0) & (z > NEAR) & (speed > 0), speed / jnp.where(prob > 0, prob, 1.0) / samples, 0.0)

    # The jump, from rays just either side (random streams keyed by the sample).
    side_x = jnp.concatenate([px - EDGE_OFFSET * nx, px + EDGE_OFFSET * nx])
    side_y = jnp.concatenate([py - EDGE_OFFSET * ny, py + EDGE_OFFSET * ny])
    col, row = jnp.floor(side_x), jnp.floor(side_y)
    inside = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    pix = jnp.where(inside, row * W + col, 0).astype(jnp.int32)
    f = render_points(scene_d, camera_d, settings, side_x, side_y, pix, seed, sample=(1 << 20) + jnp.concatenate([i, i]))
    f = jnp.where(inside[:, None], f, scene_d.void)  # outside the frame: what the image does not show
    jump = still((f[:samples] - f[samples:]) * weight[:, None])  # (samples, 3)

    # Which pixel the sample lies in, and its image position as a function of the parameters.
    cx, cy = jnp.floor(px), jnp.floor(py)
    valid = (weight > 0) & (cx >= 0) & (cx < W) & (cy >= 0) & (cy < H)
    target = jnp.where(valid, cy * W + cx, W * H).astype(jnp.int32)
    qx, qy, _ = project(camera, point(k, u_along))
    normal_shift = nx * (qx - still(qx)) + ny * (qy - still(qy))  # 0, with derivative n . dx/dtheta
    out = jnp.zeros((W * H, 3), dtype).at[target].add(jump * normal_shift[:, None], mode="drop")
    return out.reshape(H, W, 3)


def pixel_area_image(scene: Scene, camera: Camera, settings: Settings, seed, samples: int) -> Image:
    """``(H, W, 3)``: each pixel's mean over its area (a box filter), from ``samples`` jittered
    points per pixel (:func:`jaxrt.antialias.jittered_offset`, one per cell of a grid).

    Differentiated with ``Settings(gradients="interior")`` this gives the
    *interior* term: the derivative of each sample's value, the samples held
    at their image positions.
    """
    seed = seed_word(seed)
    W, H = camera.width, camera.height
    dtype = jnp.result_type(camera.focal, scene.light.power)

    def pixels(ids):
        x0 = (ids % W).astype(jnp.float32)
        y0 = (ids // W).astype(jnp.float32)

        def one(k, total):
            ox, oy = antialias.jittered_offset(samples, seed, ids, k)
            return total + render_points(scene, camera, settings, x0 + ox, y0 + oy, ids, seed, k + 1, in_pixel=True)

        return jax.lax.fori_loop(0, samples, one, jnp.zeros((ids.shape[0], 3), dtype)) / samples

    return chunked(pixels, W * H, settings.chunk_size).reshape(H, W, 3)


def render_image(scene: Scene, camera: Camera, settings: Settings = Settings(), seed=0, *, edges: Edges | None = None,
                 pixel_samples: int = 4, edge_samples: int | None = None) -> Image:
    """The pixel-area image ``(H, W, 3)`` with derivatives through primary visibility.

    Its value is :func:`pixel_area_image` (``pixel_samples`` jittered rays
    per pixel); its derivative adds :func:`boundary_image` (``edge_samples``
    points on silhouettes, default four per pixel of the frame; 0: interior
    term only, what plain autodiff gives). ``settings.gradients`` is taken
    as ``"interior"``. ``edges``: :func:`edge_table` of the scene (built here
    when the scene is concrete; pass it when differentiating with respect to
    the scene). Shadow boundaries and visibility after the first bounce
    contribute only their interior term (``docs/gradients.md``).
    """
    settings = settings.replace(gradients="interior", aa="none")
    if edges is None:
        edges = edge_table(scene)
    image = pixel_area_image(scene, camera, settings, seed, pixel_samples)
    if edge_samples is None:
        edge_samples = 4 * camera.width * camera.height
    if edge_samples:
        image = image + boundary_image(scene, camera, settings, seed, edges, edge_samples)
    return image


#: :func:`render_image` compiled (settings, sample counts static).
render = jax.jit(render_image, static_argnames=("settings", "pixel_samples", "edge_samples"))
