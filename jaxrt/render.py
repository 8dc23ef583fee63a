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
import numpy as np

from . import antialias
from ._types import Array, Image
from .antialias import AntiAliasing, parse_aa
from .camera import Camera, primary_rays
from .integrators import report, whitted
from .lights import RandomContext
from .scene import Scene, SceneError
from .trace import make_intersector

SHADINGS = ("flat", "direct")
METHODS = ("inverse", "moller-trumbore")
KERNELS = ("plain", "fast")
MODELS = ("report", "physical")
BRANCHINGS = ("tree", "stochastic")
MAX_SPP = 1 << 16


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
      chunk_size: pixels traced together (rounded down to a multiple of 64, at least 64); bounds peak memory.
      model: ``"report"`` (the report's formulas, approximations included) or
        ``"physical"`` (Lambert ``rho / pi``, exact Fresnel).
      max_bounces: bounces after the camera ray (§7); a path still going
        after that returns the void colour.
      min_weight: rays carrying less than this share of a pixel stop (§12.3).
      branching: ``"tree"`` (``slots`` heaviest branches per pixel, exact
        while the ray tree fits) or ``"stochastic"`` (one branch drawn by
        weight, unbiased, ``spp`` paths per pixel).
      slots, spp: see ``branching``.
      compact: after the first bounce trace only the live rays, depth by
        depth, in large batches, for groups of at most this many paths (a
        bound on the bounce loop's buffers: ``compact * slots`` rays); 0
        traces every slot of every path at every bounce (the dense reference).
      early_exit: stop a chunk's bounce loop once all its rays have ended
        (``False`` runs all ``max_bounces`` iterations, which reverse-mode
        differentiation needs).
      aa: anti-aliasing of edge pixels (§9), an :class:`AntiAliasing` or its
        text form: ``"none"``, ``"uniform"``, ``"jittered:16"``,
        ``"adaptive:3"`` (``":all"`` appended: every pixel).
    """

    shading: str = "direct"
    shadows: bool = True
    method: str = "moller-trumbore"
    kernel: str = "fast"
    chunk_size: int = 1 << 16
    model: str = "report"
    max_bounces: int = 10
    min_weight: float = 1e-4
    branching: str = "tree"
    slots: int = 8
    spp: int = 1
    compact: int = 16384
    early_exit: bool = True
    aa: AntiAliasing | str = AntiAliasing()

    def __post_init__(self):
        object.__setattr__(self, "aa", parse_aa(self.aa))  # one hashable form for the cache key
        for name, allowed in (
            ("shading", SHADINGS), ("method", METHODS), ("kernel", KERNELS), ("model", MODELS),
            ("branching", BRANCHINGS),
        ):
            value = getattr(self, name)
            if value not in allowed:
                raise SceneError(f"{name}: unknown {name} {value!r}; use one of {', '.join(allowed)}")
        ints = (
            ("chunk_size", 1, 1 << 22), ("max_bounces", 0, 1000), ("slots", 1, 256), ("spp", 1, MAX_SPP),
            ("compact", 0, 1 << 22),
        )
        for name, lo, hi in ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise SceneError(f"{name}: {value!r} is out of range; use a whole number in {lo}..{hi}")
        for name, lo, hi in (("min_weight", 0.0, 1.0),):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not lo <= value <= hi:
                raise SceneError(f"{name}: {value!r} is out of range; use a number in [{lo}, {hi}]")

    def replace(self, **changes) -> "Settings":
        return dataclasses.replace(self, **changes)


def render_pixels(scene: Scene, camera: Camera, settings: Settings, pixel: Array, seed=0) -> Array:
    """Colour ``(N, 3)`` of flat pixel indices ``pixel (N,)`` (row-major, row 0 at the top)."""
    if settings.aa.enabled:  # rather than a frame silently without it
        raise SceneError(f"aa: {settings.aa} needs the whole frame (its edge mask); render_pixels traces "
                         "pixel centres only: use render, render_image or render_tiles")
    if settings.kernel == "fast":
        from . import accel

        px, py = accel.pixel_centres(pixel, camera.width)
    else:
        px = (pixel % camera.width).astype(jnp.float32) + 0.5
        py = (pixel // camera.width).astype(jnp.float32) + 0.5
    return render_points(scene, camera, settings, px, py, pixel, seed, in_pixel=True)


def render_points(scene: Scene, camera: Camera, settings: Settings, px, py, pixel, seed=0, sample=0, *,
                  in_pixel: bool = False) -> Array:
    """Colour ``(N, 3)`` of camera rays through image positions ``px, py (N,)``.

    Positions are continuous pixel coordinates (``x + 0.5`` is the centre of
    column ``x``), so anti-aliasing can trace any point inside a pixel.
    ``pixel (N,)`` and ``sample`` (an integer, scalar or ``(N,)``) key the
    random numbers: each sample of a pixel gets its own streams.
    ``in_pixel=True`` promises that every position lies in its ``pixel``
    (borders included); the fast kernel then skips the triangles whose image
    misses the rows of the batch's pixels.
    """
    intersector = make_intersector(settings.kernel, settings.method)
    bounces = whitted.needs_bounces(scene)  # static: diffuse scenes compile no bounce loop
    if not bounces and report.components_supported(scene, settings):
        rows = None
        if in_pixel:  # two integer reductions over ids, not over positions still to be computed
            rows = ((jnp.min(pixel) // camera.width).astype(jnp.float32),
                    (jnp.max(pixel) // camera.width + 1).astype(jnp.float32))
        return report.radiance_components(scene, camera, px, py, settings, intersector, rows)
    if settings.kernel == "fast":
        from . import accel  # the same rays, generated in one elementwise pass

        o, d = accel.primary_rays(camera, px, py)
    else:
        o, d = primary_rays(camera, px, py)  # o (3,) shared by all camera rays
    if bounces:
        with jax.named_scope("bounces"):  # tests look for it (and for its absence)
            return whitted.radiance(scene, o, d, settings, intersector, pixel, seed, sample_base=sample)
    return report.radiance(scene, o, d, settings, intersector, RandomContext(seed, pixel, sample, 0))


#: Chunk and tile sizes are multiples of this (see :func:`_chunked`).
CHUNK_ALIGN = 64


def _aligned(size: int) -> int:
    return math.ceil(size / CHUNK_ALIGN) * CHUNK_ALIGN


def _chunked(fn: Callable[[Array], Array], n: int, chunk: int) -> Array:
    """``fn`` over ``arange(n)`` in chunks of at most ``chunk``, padded, via ``lax.map``.

    Every chunk is a whole number of :data:`CHUNK_ALIGN` ids (``chunk`` is
    rounded down to one, and to at least one): XLA:CPU runs the elements left
    over by a vector loop in a remainder loop that may round differently (a
    fused multiply-add or not), and a pixel's value must not depend on where
    in its chunk it falls. Within that, the chunks are as equal as possible,
    so the padding is a few ids per chunk, not up to a whole chunk's worth.
    """
    step = max(CHUNK_ALIGN, chunk // CHUNK_ALIGN * CHUNK_ALIGN)
    n_chunks = math.ceil(n / step)
    chunk = _aligned(math.ceil(n / n_chunks))
    ids = jnp.arange(n_chunks * chunk, dtype=jnp.int32)
    ids = jnp.minimum(ids, n - 1)  # padding repeats the last pixel, then is cut off
    if n_chunks == 1:
        return fn(ids)[:n]
    out = jax.lax.map(fn, ids.reshape(n_chunks, chunk))
    return out.reshape(n_chunks * chunk, -1)[:n]


def render_image(scene: Scene, camera: Camera, settings: Settings = Settings(), seed=0) -> Image:
    """Render one frame: ``(H, W, 3)`` linear float32 RGB. Pure; jit and vmap freely.

    ``seed`` (traced: a new seed does not recompile) drives every random
    choice; each pixel's numbers depend only on the seed and the pixel.
    """
    n = camera.width * camera.height
    seed = jnp.asarray(seed, jnp.uint32)
    if settings.aa.enabled and not _dense_aa(settings.aa):
        return render_antialiased(scene, camera, settings, seed)
    out = _chunked(lambda ids: _pixel_colours(scene, camera, settings, ids, seed), n, settings.chunk_size)
    return out.reshape(camera.height, camera.width, 3)


def _dense_aa(aa: AntiAliasing) -> bool:
    """Every pixel supersampled with a fixed pattern (uniform or jittered ``:all``): no mask is
    needed, so the samples are traced as whole-batch passes, one per sample."""
    return aa.enabled and not aa.edges_only and aa.scheme != "adaptive"


def _pixel_colours(scene, camera, settings, ids, seed):
    """Colours ``(N, 3)`` of flat pixel ids: their own rays, and with :func:`_dense_aa` every sample."""
    if not _dense_aa(settings.aa):
        return render_pixels(scene, camera, settings, ids, seed)
    plain = settings.replace(aa=AntiAliasing())
    own = render_pixels(scene, camera, plain, ids, seed)
    trace = _tracer(scene, camera, plain, seed)
    return antialias.supersample_dense(settings.aa, trace, ids, own, camera.width, seed)


def render_antialiased(scene: Scene, camera: Camera, settings: Settings, seed=0, *, return_stats=False):
    """Frame, edge mask and supersampling (§9, ``settings.aa``) as one pure function.

    The frame is rendered without anti-aliasing, then
    :func:`jaxrt.antialias.supersample` traces new rays in the pixels its mask
    selects. ``return_stats`` adds :class:`jaxrt.antialias.Stats` (pixels
    selected, new rays).
    """
    plain = settings.replace(aa=AntiAliasing())
    seed = jnp.asarray(seed, jnp.uint32)
    if _dense_aa(settings.aa):  # every pixel, one pass per sample
        image = render_image(scene, camera, settings, seed)
        n = camera.width * camera.height
        stats = antialias.Stats(jnp.int32(n), jnp.int32(n * settings.aa.rays_per_pixel))
        return (image, stats) if return_stats else image
    frame = render_image(scene, camera, plain, seed)
    trace = _tracer(scene, camera, plain, seed)
    return antialias.supersample(
        frame, settings.aa, trace, seed, chunk_size=settings.chunk_size, return_stats=return_stats
    )


def _tracer(scene, camera, settings, seed):
    """``render_points`` as the ``trace(px, py, pixel, sample)`` that :mod:`jaxrt.antialias` takes."""
    return lambda px, py, pixel, sample: render_points(scene, camera, settings, px, py, pixel, seed, sample,
                                                       in_pixel=True)


_render_jit = jax.jit(render_image, static_argnames="settings")


def render(scene: Scene, camera: Camera, settings: Settings = Settings(), seed=0) -> Image:
    """:func:`render_image` compiled: one executable per (settings, image size, scene shapes).

    The seed is normalised to a ``uint32`` array first, so ``render(s, c, st)``,
    ``render(s, c, st, 3)`` and ``render(s, c, st, seed=3)`` share one executable.
    """
    return _render_jit(scene, camera, settings, jnp.asarray(seed, jnp.uint32))


render._cache_size = _render_jit._cache_size  # compilation counting, as on a jitted function


@jax.jit(static_argnames=("settings", "size"))
def _render_tile(scene, camera, settings, start, stride, size, seed):
    n = camera.width * camera.height
    ids = jnp.minimum(start + stride * jnp.arange(size, dtype=jnp.int32), n - 1)
    seed = jnp.asarray(seed, jnp.uint32)
    return _chunked(lambda i: _pixel_colours(scene, camera, settings, ids[i], seed), size, settings.chunk_size)


class RenderInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`render_tiles`: carries the finished part.

    ``image (H, W, 3)`` holds every finished tile; ``done (H, W)`` is True
    where the pixel was rendered. Stopped during anti-aliasing, every pixel
    is done and ``unsmoothed (H, W)`` marks the edge pixels still waiting
    for their extra samples (they hold their one-ray colour); otherwise it
    is all False.
    """

    def __init__(self, image, done, unsmoothed=None):
        super().__init__("render interrupted")
        self.image, self.done = image, done
        self.unsmoothed = np.zeros(done.shape, bool) if unsmoothed is None else unsmoothed


def render_tiles(
    scene: Scene,
    camera: Camera,
    settings: Settings = Settings(),
    *,
    tile_size: int = 1 << 18,
    progress: bool | None = None,
    seed: int = 0,
    devices=None,
) -> Image:
    """``render_image`` tile by tile from Python: progress, devices, clean interruption.

    Tile ``k`` of ``T`` holds pixels ``k, k + T, k + 2T, ...``: pixels are
    dealt to tiles like cards, so every tile holds its share of the costly
    regions (mirrors, glass) and tiles cost about the same. Tiles have one
    static size (``ceil(n / T)`` rounded up to :data:`CHUNK_ALIGN`, padded),
    so one executable serves them all, and there are at least as many tiles as ``devices`` (default:
    the first device). Each device takes the next tile as soon as it is free
    (:func:`_work_queue`, the report's work queue); since which device ran a
    tile does not change it, the image is bit-identical whatever the device
    count. ``progress=None`` shows a tqdm bar for frames of more than four
    tiles. Ctrl-C raises :class:`RenderInterrupted` with the finished tiles.
    With ``settings.aa`` the frame's edge pixels follow as a second queue of
    fixed-size batches (:func:`_antialias_tiles`); Ctrl-C there gives the
    whole frame, with the edge pixels not yet supersampled marked.
    """
    from tqdm.auto import tqdm

    if settings.aa.enabled and not _dense_aa(settings.aa):  # the frame tile by tile, then its edge pixels
        plain = settings.replace(aa=AntiAliasing())
        frame = render_tiles(scene, camera, plain, tile_size=tile_size, progress=progress, seed=seed, devices=devices)
        return _antialias_tiles(scene, camera, settings, frame, seed, devices, progress)
    devices = list(devices) if devices else jax.devices()[:1]
    n = camera.width * camera.height
    # Tile k holds pixels k, k + T, k + 2T, ... (dealt like cards), so every
    # tile gets its share of the costly regions; at least one tile a device.
    n_tiles = min(n, max(math.ceil(n / min(tile_size, n)), len(devices)))
    tile_size = _aligned(math.ceil(n / n_tiles))  # a whole number of chunk steps, as in _chunked
    show = n_tiles > 4 if progress is None else progress
    out = np.zeros((tile_size, n_tiles, 3), np.float32)  # [j, k]: pixel k + T j
    done = np.zeros((tile_size, n_tiles), bool)
    placed = {d: jax.device_put((scene, camera), d) for d in devices}

    def run(k, device):
        sc, cam = placed[device]
        start, stride = jax.device_put((jnp.int32(k), jnp.int32(n_tiles)), device)
        return _render_tile(sc, cam, settings, start, stride, tile_size, seed)

    def collect(k, result):
        out[:, k] = result
        done[:, k] = True
        return len(range(k, n, n_tiles))

    def image(a):
        return a.reshape((tile_size * n_tiles,) + a.shape[2:])[:n].reshape((camera.height, camera.width) + a.shape[2:])

    with tqdm(total=n, unit="px", unit_scale=True, disable=not show, desc="render") as bar:
        if not _work_queue(n_tiles, devices, run, collect, bar):
            raise RenderInterrupted(image(out), image(done))
    return image(out)


def _work_queue(n_jobs: int, devices, run, collect, bar) -> bool:
    """Jobs ``0 .. n_jobs - 1`` on ``devices``: the report's work queue (§12.2).

    One thread per device takes the next job as soon as it is free (on the
    CPU a call runs in the thread that makes it, so this is what puts two
    host devices to work at once). ``run(k, device)`` returns job ``k``'s
    array, ``collect(k, numpy result)`` stores it in the calling thread and
    returns the progress to add to ``bar``. Which device ran a job does not
    change its result (one executable for all), so neither does the device
    count. Returns ``False`` after Ctrl-C: the jobs in flight are finished
    and collected first (a second Ctrl-C skips them). An error in a job is
    raised here.
    """
    import queue
    import threading

    todo: queue.SimpleQueue = queue.SimpleQueue()
    for k in range(n_jobs):
        todo.put(k)
    results: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()

    def worker(device):
        while not stop.is_set():
            try:
                k = todo.get_nowait()
            except queue.Empty:
                return
            try:
                results.put((k, np.asarray(run(k, device)), None))
            except BaseException as error:  # noqa: BLE001  (handed to the main thread)
                results.put((k, None, error))
                return

    threads = [threading.Thread(target=worker, args=(d,), daemon=True, name=f"jaxrt-{d}") for d in devices]
    for t in threads:
        t.start()

    def take(block: bool):
        k, result, error = results.get(timeout=0.1) if block else results.get_nowait()
        if error is not None:
            raise error
        bar.update(collect(k, result))

    received = 0
    try:
        while received < n_jobs:
            try:
                take(block=True)
                received += 1
            except queue.Empty:
                if not any(t.is_alive() for t in threads) and results.empty():
                    raise RuntimeError("render: the device threads stopped with jobs left") from None
        return True
    except KeyboardInterrupt:
        stop.set()
        try:  # the jobs already running finish and are kept
            for t in threads:
                t.join()
            while True:
                try:
                    take(block=False)
                except (queue.Empty, KeyboardInterrupt):
                    break
        except KeyboardInterrupt:
            pass
        return False
    finally:
        stop.set()


_select_pixels = jax.jit(antialias.select_pixels, static_argnames="spec")


@jax.jit(static_argnames="settings")
def _supersample_tile(scene, camera, settings, ids, own, seed):
    n = camera.width * camera.height
    seed = jnp.asarray(seed, jnp.uint32)
    trace = _tracer(scene, camera, settings.replace(aa=AntiAliasing()), seed)
    return antialias.supersample_pixels(
        settings.aa, trace, jnp.minimum(ids, n - 1), own, camera.width, seed, settings.chunk_size, ids < n
    )[0]


def _antialias_tiles(scene, camera, settings, frame, seed, devices, progress):
    """``render_tiles``' anti-aliasing: the selected pixels in batches, a work queue over ``devices``.

    The report's list of anti-aliasing jobs (§12.2-12.3). Every batch has
    :func:`jaxrt.antialias.batch_pixels` pixels and runs one executable, the
    batch :func:`render_antialiased` runs, so the image is the same for any
    device count.
    """
    from tqdm.auto import tqdm

    devices = list(devices) if devices else jax.devices()[:1]
    n = camera.width * camera.height
    frame_flat = np.asarray(frame, np.float32).reshape(n, 3)  # the workers read the frame's own colours
    flat = frame_flat.copy()  # the result, updated as batches come in
    ids = np.flatnonzero(np.asarray(_select_pixels(jnp.asarray(frame), settings.aa))).astype(np.int32)
    P = min(antialias.batch_pixels(settings.aa, settings.chunk_size), n)
    padded = np.full(-(-ids.size // P) * P, n, np.int32)  # id n: padding, dropped
    padded[: ids.size] = ids
    placed = {d: jax.device_put((scene, camera), d) for d in devices}
    n_batches = padded.size // P
    unsmoothed = np.zeros(n, bool)  # edge pixels whose supersampling is not done yet
    unsmoothed[ids] = True

    def run(k, device):
        sc, cam = placed[device]
        batch = padded[k * P : (k + 1) * P]
        own = frame_flat[np.minimum(batch, n - 1)]
        return _supersample_tile(sc, cam, settings, *jax.device_put((batch, own), device), seed)

    def collect(k, result):
        batch = padded[k * P : (k + 1) * P]
        keep = batch < n
        flat[batch[keep]] = result[keep]
        unsmoothed[batch[keep]] = False
        return int(keep.sum())

    with tqdm(total=ids.size, unit="px", unit_scale=True, desc="anti-alias",
              disable=not (n_batches > 4 if progress is None else progress)) as bar:
        if not _work_queue(n_batches, devices, run, collect, bar):
            shape = (camera.height, camera.width)
            raise RenderInterrupted(flat.reshape(*shape, 3), np.ones(shape, bool), unsmoothed.reshape(shape))
    return flat.reshape(camera.height, camera.width, 3)
