"""Auxiliary outputs (AOVs) of the camera rays: depth, normal, albedo, position.

What a denoiser or a compositor wants beside the image, from one closest-hit
query per pixel centre (no bounces, no anti-aliasing): the camera rays are
traced once and the surface record is built with the same functions the
renderer uses (:func:`jaxrt.camera.primary_rays`,
:func:`jaxrt.trace.make_intersector`, :func:`jaxrt.shading.surface`).

* ``depth (H, W)``: distance along the unit ray direction to the first hit,
  in world units; ``inf`` on a miss (as :class:`jaxrt.geometry.Hit` does).
* ``normal (H, W, 3)``: the unit shading normal, facing the camera; 0 on a miss.
* ``albedo (H, W, 3)``: the hit material's ``albedo`` row; 0 on a miss.
* ``position (H, W, 3)``: the world-space hit point; 0 on a miss.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .scene import SceneError

#: The outputs :func:`render_aovs` knows, in the order they are written.
AOVS = ("depth", "normal", "albedo", "position")
#: Pixels traced together (bounds peak memory, as ``Settings.chunk_size`` does).
CHUNK = 1 << 16


def render_aovs(scene, camera, names=AOVS) -> dict[str, np.ndarray]:
    """The auxiliary outputs ``names`` (see the module docstring) as float32 host arrays.

    Raises :class:`SceneError` for an unknown name.
    """
    names = tuple(dict.fromkeys(names))
    unknown = [n for n in names if n not in AOVS]
    if unknown or not names:
        bad = unknown[0] if unknown else names
        raise SceneError(f"aov: unknown output {bad!r}; use some of {', '.join(AOVS)}")
    out = _render_aovs(scene, camera, names)
    return {n: np.asarray(v) for n, v in zip(names, out)}


@functools.partial(jax.jit, static_argnames="names")
def _render_aovs(scene, camera, names):
    from .camera import primary_rays
    from .shading import surface
    from .trace import make_intersector

    width, height = camera.width, camera.height
    n = width * height
    chunk = min(CHUNK, n)
    n_chunks = -(-n // chunk)
    pixel = jnp.minimum(jnp.arange(n_chunks * chunk, dtype=jnp.int32), n - 1).reshape(n_chunks, chunk)
    intersector = make_intersector("fast", "moller-trumbore")

    def one_chunk(ids):
        px = (ids % width).astype(jnp.float32) + 0.5  # pixel centres, as render_pixels traces them
        py = (ids // width).astype(jnp.float32) + 0.5
        o, d = primary_rays(camera, px, py)
        hit = intersector.closest(scene, o, d)
        srf = surface(scene, o, d, hit)
        on = srf.hit[:, None]
        values = {
            "depth": jnp.where(srf.hit, srf.t, jnp.inf),  # d is unit: t is the distance
            "normal": jnp.where(on, srf.normal, 0.0),
            "albedo": jnp.where(on, scene.materials.albedo[srf.material], 0.0),
            "position": jnp.where(on, srf.point, 0.0),
        }
        return tuple(values[k].astype(jnp.float32) for k in names)

    out = jax.lax.map(one_chunk, pixel)
    flat = (v.reshape((n_chunks * chunk,) + v.shape[2:])[:n] for v in out)  # drop the padding
    return tuple(v.reshape((height, width) + v.shape[1:]) for v in flat)
