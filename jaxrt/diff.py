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
from .sampling import seed_word, uniform_pair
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
