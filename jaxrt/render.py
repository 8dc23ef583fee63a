"""Putting it together: settings, the pure frame function, chunks and tiles.

``render_image`` is a pure function of ``(scene, camera, settings)``: jit it,
vmap it over cameras, differentiate it. Pixels are processed in chunks of
``settings.chunk_size`` with ``lax.map`` so that peak memory is bounded by the
chunk, not the image. ``render`` is its jit-compiled form; ``render_tiles``
runs the same per-pixel function tile by tile from Python for a progress bar.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp

from ._types import Array, Image
from .camera import Camera, primary_rays
from .integrators import report
from .scene import Scene, SceneError
from .trace import make_intersector

SHADINGS = ("flat", "direct")
METHODS = ("inverse", "moller-trumbore")
KERNELS = ("plain", "fast")


@dataclass(frozen=True)
class Settings:
    """Static render settings: each field changes the compiled program.

    Attributes:
      shading: ``"flat"`` (closest-primitive colour, fig. 2) or ``"direct"``
        (eq. 4-5).
      shadows: trace shadow rays (§4.2).
      method: triangle test, ``"inverse"`` (§1) or ``"moller-trumbore"`` (§6).
      kernel: ``"fast"`` (:mod:`jaxrt.accel`) or ``"plain"`` (vmap of the
        one-ray reference functions).
      chunk_size: pixels traced together; bounds peak memory.
    """

    shading: str = "direct"
    shadows: bool = True
    method: str = "moller-trumbore"
    kernel: str = "plain"
    chunk_size: int = 1 << 16

    def __post_init__(self):
        for name, allowed in (("shading", SHADINGS), ("method", METHODS), ("kernel", KERNELS)):
            value = getattr(self, name)
            if value not in allowed:
                raise SceneError(f"{name}: unknown {name} {value!r}; use one of {', '.join(allowed)}")
        if not isinstance(self.chunk_size, int) or not 1 <= self.chunk_size <= 1 << 22:
            raise SceneError(f"chunk_size: {self.chunk_size!r} is out of range; use 1..{1 << 22}")

    def replace(self, **changes) -> "Settings":
        return dataclasses.replace(self, **changes)


def render_pixels(scene: Scene, camera: Camera, settings: Settings, pixel: Array) -> Array:
    """Colour ``(N, 3)`` of flat pixel indices ``pixel (N,)`` (row-major, row 0 at the top)."""
    px = (pixel % camera.width).astype(jnp.float32) + 0.5
    py = (pixel // camera.width).astype(jnp.float32) + 0.5
    o, d = primary_rays(camera, px, py)  # o (3,) shared by all camera rays
    intersector = make_intersector(settings.kernel, settings.method)
    return report.radiance(scene, o, d, settings, intersector)


def _chunked(fn: Callable[[Array], Array], n: int, chunk: int) -> Array:
    """``fn`` over ``arange(n)`` in chunks of at most ``chunk``, padded, via ``lax.map``."""
    chunk = min(chunk, n)
    n_chunks = math.ceil(n / chunk)
    ids = jnp.arange(n_chunks * chunk, dtype=jnp.int32)
    ids = jnp.minimum(ids, n - 1)  # padding repeats the last pixel, then is cut off
    if n_chunks == 1:
        return fn(ids)[:n]
    out = jax.lax.map(fn, ids.reshape(n_chunks, chunk))
    return out.reshape(n_chunks * chunk, -1)[:n]


def render_image(scene: Scene, camera: Camera, settings: Settings = Settings()) -> Image:
    """Render one frame: ``(H, W, 3)`` linear float32 RGB. Pure; jit and vmap freely."""
    n = camera.width * camera.height
    out = _chunked(lambda ids: render_pixels(scene, camera, settings, ids), n, settings.chunk_size)
    return out.reshape(camera.height, camera.width, 3)


#: ``render_image`` compiled; one executable per (settings, image size, scene shapes).
render = jax.jit(render_image, static_argnames="settings")


@jax.jit(static_argnames=("settings", "size"))
def _render_tile(scene, camera, settings, start, size):
    n = camera.width * camera.height
    ids = jnp.minimum(start + jnp.arange(size, dtype=jnp.int32), n - 1)
    return _chunked(lambda i: render_pixels(scene, camera, settings, ids[i]), size, settings.chunk_size)


def render_tiles(
    scene: Scene,
    camera: Camera,
    settings: Settings = Settings(),
    *,
    tile_size: int = 1 << 18,
    progress: bool | None = None,
) -> Image:
    """``render_image`` tile by tile from Python, with a tqdm progress bar.

    Every tile has the same static size, so one kernel serves them all; the
    last tile is padded. ``progress=None`` shows the bar for frames of more
    than four tiles.
    """
    import numpy as np
    from tqdm.auto import tqdm

    n = camera.width * camera.height
    tile_size = min(tile_size, n)
    n_tiles = math.ceil(n / tile_size)
    show = n_tiles > 4 if progress is None else progress
    out = np.empty((n_tiles * tile_size, 3), np.float32)
    bar = tqdm(total=n, unit="px", unit_scale=True, disable=not show, desc="render")
    for k in range(n_tiles):
        out[k * tile_size : (k + 1) * tile_size] = np.asarray(
            _render_tile(scene, camera, settings, jnp.int32(k * tile_size), tile_size)
        )
        bar.update(min(tile_size, n - k * tile_size))
    bar.close()
    return out[:n].reshape(camera.height, camera.width, 3)
