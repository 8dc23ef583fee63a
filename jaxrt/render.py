"""Pure frame functions: pixels, chunks, a frame, anti-aliasing of its edges.

``render_image`` is a pure function of ``(scene, camera, settings, seed)``:
jit it, vmap it over cameras, differentiate it. Pixels are processed in
chunks of ``settings.chunk_size`` with ``lax.map`` so that peak memory is
bounded by the chunk, not the image. ``render`` is its jit-compiled form.
Host-side scheduling (tiles, devices, the work queue, progress, Ctrl-C) is
:mod:`jaxrt.parallel`'s.
"""

from __future__ import annotations

import math
from typing import Callable

import jax
import jax.numpy as jnp

from . import antialias, integrators
from ._types import Array, Image
from .accel import make_intersector
from .antialias import AntiAliasing
from .camera import Camera, camera_rays, pixel_centres
from .integrators import Context
from .sampling import seed_word
from .scene import Scene, SceneError
from .settings import Settings


def render_pixels(scene: Scene, camera: Camera, settings: Settings, pixel: Array, seed=0,
                  return_stats: bool = False):
    """Colour ``(N, 3)`` of flat pixel indices ``pixel (N,)`` (row-major, row 0 at the top).

    ``return_stats=True`` adds the integrator's per-pixel
    :class:`jaxrt.integrators.Stats` (deepest bounce, ray segments).
    """
    if settings.aa.enabled:  # rather than a frame silently without it
        raise SceneError(f"aa: {settings.aa} needs the whole frame (its edge mask); render_pixels traces "
                         "pixel centres only: use render, render_image or render_tiles")
    px, py = pixel_centres(pixel, camera.width)
    return render_points(scene, camera, settings, px, py, pixel, seed, in_pixel=True, return_stats=return_stats)


def render_points(scene: Scene, camera: Camera, settings: Settings, px, py, pixel, seed=0, sample=0, *,
                  in_pixel: bool = False, return_stats: bool = False):
    """Colour ``(N, 3)`` of camera rays through image positions ``px, py (N,)``.

    Positions are continuous pixel coordinates (``x + 0.5`` is the centre of
    column ``x``), so anti-aliasing can trace any point inside a pixel.
    ``pixel (N,)`` and ``sample`` (an integer, scalar or ``(N,)``) key the
    random numbers: each sample of a pixel gets its own streams.
    ``in_pixel=True`` promises that every position lies in its ``pixel``
    (borders included); an intersector that culls may then skip the
    primitives whose image misses the rows of the batch's pixels.
    """
    intersector = make_intersector(settings.kernel, settings.method, scene)
    if settings.gradients != "off":  # static: the forward program is untouched
        from .diff import Differentiable

        intersector = Differentiable(intersector)
    integrator = integrators.choose(scene, settings)  # static: a diffuse scene compiles no bounce loop
    rows = None
    if in_pixel:  # two integer reductions over ids, not over positions still to be computed
        rows = (camera, (jnp.min(pixel) // camera.width).astype(jnp.float32),
                (jnp.max(pixel) // camera.width + 1).astype(jnp.float32))
    o, d = camera_rays(camera, px, py)
    ctx = Context(settings, intersector, seed_word(seed), pixel, sample, rows, camera.position)
    out = integrator.radiance(scene, o, d, ctx, return_stats=return_stats)
    if return_stats:
        return out[0].stack(), out[1]
    return out.stack()  # the one stack of the frame: (N, 3)


#: Chunk and tile sizes are multiples of this (see :func:`chunked`).
CHUNK_ALIGN = 64


def aligned(size: int) -> int:
    """``size`` rounded up to a whole number of :data:`CHUNK_ALIGN`."""
    return math.ceil(size / CHUNK_ALIGN) * CHUNK_ALIGN


def chunk_layout(n: int, chunk: int) -> tuple[int, int]:
    """``(number of chunks, ids per chunk)`` that :func:`chunked` splits ``n`` ids into."""
    step = max(CHUNK_ALIGN, chunk // CHUNK_ALIGN * CHUNK_ALIGN)
    n_chunks = math.ceil(n / step)
    return n_chunks, aligned(math.ceil(n / n_chunks))


def chunked(fn: Callable[[Array], Array], n: int, chunk: int) -> Array:
    """``fn`` over ``arange(n)`` in chunks of at most ``chunk``, padded, via ``lax.map``.

    Every chunk is a whole number of :data:`CHUNK_ALIGN` ids (``chunk`` is
    rounded down to one, and to at least one): XLA:CPU runs the elements left
    over by a vector loop in a remainder loop that may round differently (a
    fused multiply-add or not), and a pixel's value must not depend on where
    in its chunk it falls. Within that, the chunks are as equal as possible,
    so the padding is a few ids per chunk, not up to a whole chunk's worth.
    """
    n_chunks, chunk = chunk_layout(n, chunk)
    ids = jnp.arange(n_chunks * chunk, dtype=jnp.int32)
    ids = jnp.minimum(ids, n - 1)  # padding repeats the last pixel, then is cut off
    # One chunk goes through lax.map too: a loop body is compiled (fused, and so
    # rounded) the same way for any trip count, while the same function at the
    # top level of the program is fused otherwise (the path tracer's images
    # moved by an ulp in a few pixels between one chunk and several).
    out = jax.lax.map(fn, ids.reshape(n_chunks, chunk))
    return out.reshape(n_chunks * chunk, -1)[:n]


def render_image(scene: Scene, camera: Camera, settings: Settings = Settings(), seed=0) -> Image:
    """Render one frame: ``(H, W, 3)`` linear float32 RGB. Pure; jit and vmap freely.

    ``seed`` (traced: a new seed does not recompile) drives every random
    choice; each pixel's numbers depend only on the seed and the pixel.
    """
    n = camera.width * camera.height
    seed = seed_word(seed)
    if settings.aa.enabled and not dense_aa(settings.aa):
        return render_antialiased(scene, camera, settings, seed)
    frame = getattr(integrators.choose(scene, settings), "frame", None)
    if frame is not None and not settings.aa.enabled:  # the integrator's own whole-frame route
        return frame(scene, camera, settings, seed)
    out = chunked(lambda ids: pixel_colours(scene, camera, settings, ids, seed), n, settings.chunk_size)
    return out.reshape(camera.height, camera.width, 3)


def dense_aa(aa: AntiAliasing) -> bool:
    """Every pixel supersampled with a fixed pattern (uniform or jittered ``:all``): no mask is
    needed, so the samples are traced as whole-batch passes, one per sample."""
    return aa.enabled and not aa.edges_only and aa.scheme != "adaptive"


def pixel_colours(scene, camera, settings, ids, seed):
    """Colours ``(N, 3)`` of flat pixel ids: their own rays, and with :func:`_dense_aa` every sample."""
    if not dense_aa(settings.aa):
        return render_pixels(scene, camera, settings, ids, seed)
    plain = settings.replace(aa=AntiAliasing())
    own = render_pixels(scene, camera, plain, ids, seed)
    trace = tracer(scene, camera, plain, seed)
    return antialias.supersample_dense(settings.aa, trace, ids, own, camera.width, seed)


def render_antialiased(scene: Scene, camera: Camera, settings: Settings, seed=0, *, return_stats=False):
    """Frame, edge mask and supersampling (§9, ``settings.aa``) as one pure function.

    The frame is rendered without anti-aliasing, then
    :func:`jaxrt.antialias.supersample` traces new rays in the pixels its mask
    selects. ``return_stats`` adds :class:`jaxrt.antialias.Stats` (pixels
    selected, new rays).
    """
    plain = settings.replace(aa=AntiAliasing())
    seed = seed_word(seed)
    if dense_aa(settings.aa):  # every pixel, one pass per sample
        image = render_image(scene, camera, settings, seed)
        n = camera.width * camera.height
        stats = antialias.Stats(jnp.int32(n), jnp.int32(n * settings.aa.rays_per_pixel))
        return (image, stats) if return_stats else image
    frame = render_image(scene, camera, plain, seed)
    trace = tracer(scene, camera, plain, seed)
    return antialias.supersample(
        frame, settings.aa, trace, seed, chunk_size=settings.chunk_size, return_stats=return_stats
    )


def tracer(scene, camera, settings, seed):
    """``render_points`` as the ``trace(px, py, pixel, sample)`` that :mod:`jaxrt.antialias` takes."""
    return lambda px, py, pixel, sample: render_points(scene, camera, settings, px, py, pixel, seed, sample,
                                                       in_pixel=True)


_render_jit = jax.jit(render_image, static_argnames="settings")


def render(scene: Scene, camera: Camera, settings: Settings = Settings(), seed=0) -> Image:
    """:func:`render_image` compiled: one executable per (settings, image size, scene shapes).

    The seed is normalised to a ``uint32`` array first (:func:`jaxrt.sampling.seed_word`:
    any non-negative integer), so ``render(s, c, st)``, ``render(s, c, st, 3)``
    and ``render(s, c, st, seed=3)`` share one executable.
    """
    return _render_jit(scene, camera, settings, seed_word(seed))


def compiled_count() -> int:
    """How many executables :func:`render` holds (one per settings, image size and scene shapes)."""
    return _render_jit._cache_size()
