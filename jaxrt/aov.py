"""Auxiliary outputs (AOVs) of the camera rays: depth, normal, albedo, position.

What a denoiser or a compositor wants beside the image, from one closest-hit
query per pixel centre (no bounces, no anti-aliasing): the camera rays are
traced once and the surface record is built with the same functions the
renderer uses (:func:`jaxrt.camera.camera_rays`,
:func:`jaxrt.accel.make_intersector`, :func:`jaxrt.shading.surface`).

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
    from .accel import make_intersector
    from .camera import camera_rays, pixel_centres
    from .render import chunked
    from .shading import surface

    width, height = camera.width, camera.height
    intersector = make_intersector("auto", "moller-trumbore", scene)
    sizes = {"depth": 1, "normal": 3, "albedo": 3, "position": 3}

    def one_chunk(ids):
        o, d = camera_rays(camera, *pixel_centres(ids, width))  # pixel centres, as render_pixels traces them
        srf = surface(scene, o, d, intersector.closest(scene, o, d))
        on = srf.hit[:, None]
        values = {
            "depth": jnp.where(srf.hit, srf.t, jnp.inf)[:, None],  # d is unit: t is the distance
            "normal": jnp.where(on, srf.normal.stack(), 0.0),
            "albedo": jnp.where(on, srf.param("albedo").stack(), 0.0),
            "position": jnp.where(on, srf.point.stack(), 0.0),
        }
        return jnp.concatenate([values[k].astype(jnp.float32) for k in names], axis=1)

    out = chunked(one_chunk, width * height, CHUNK)
    parts, at = [], 0
    for k in names:
        v = out[:, at : at + sizes[k]].reshape(height, width, sizes[k])
        parts.append(v[..., 0] if sizes[k] == 1 else v)
        at += sizes[k]
    return tuple(parts)
