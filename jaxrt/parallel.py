"""Report §12: frames over devices and tiles, the work queue, progress, Ctrl-C; batches of frames.

The report splits the screen into equal blocks, one per thread, then finds
that the blocks holding the mirrors and the glass take far longer, and moves
to a work queue. Two ways to do that here:

* :func:`jaxrt.render_tiles` with ``devices=``: tiles of one static size,
  tile ``k`` of ``T`` holding pixels ``k, k + T, ...`` (so each tile gets its
  share of every region), taken from a shared queue by one thread per device
  (the report's work queue; on the CPU a call runs in the thread that makes
  it, so the threads are what run two host devices at once). Every tile runs
  the same executable, so the image is **bit-identical** for any device
  count. This is what ``jaxrt render --devices N`` uses.
* :func:`render_sharded`: one SPMD program over a 1-D ``Mesh`` with
  ``jax.shard_map``; pixels are *dealt* to devices like cards
  (``order="interleaved"``: device ``k`` gets pixels ``k, k + D, k + 2D``...)
  so every device gets a fair share of every region. XLA compiles the
  partitioned program separately from the single-device one and may contract
  multiply-adds differently, so images agree to float32 rounding (measured:
  at most 2.4e-6 on fig29), not bit for bit.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from .camera import Camera
from .render import aligned, chunked, dense_aa, pixel_colours, render_image, render_pixels, tracer
from .antialias import AntiAliasing
from .sampling import seed_word
from .scene import Scene, SceneError
from .settings import Settings
from . import antialias

ORDERS = ("interleaved", "contiguous")


def make_mesh(n_devices: int | None = None) -> Mesh:
    """A 1-D mesh named ``"pixels"`` over the first ``n_devices`` devices (all by default)."""
    devices = jax.devices()
    n = len(devices) if n_devices is None else n_devices
    if not 1 <= n <= len(devices):
        raise SceneError(
            f"devices: {n} requested but {len(devices)} available; on the CPU start Python with "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={n} (jaxrt render --devices {n} does this)"
        )
    return Mesh(np.asarray(devices[:n]), ("pixels",))


def pixel_order(n_pixels: int, n_devices: int, order: str = "interleaved") -> np.ndarray:
    """Flat pixel ids laid out so device ``k`` owns the ``k``-th equal block of the result.

    Padded with the last pixel to a multiple of ``n_devices``; the padding is
    dropped when the image is put back together.
    """
    if order not in ORDERS:
        raise SceneError(f"order: unknown order {order!r}; use one of {', '.join(ORDERS)}")
    per_device = math.ceil(n_pixels / n_devices)
    ids = np.minimum(np.arange(per_device * n_devices), n_pixels - 1)
    if order == "interleaved":
        ids = ids.reshape(per_device, n_devices).T.reshape(-1)
    return ids.astype(np.int32)


def render_sharded(
    scene: Scene,
    camera: Camera,
    settings: Settings = Settings(),
    seed=0,
    *,
    mesh: Mesh | None = None,
    order: str = "interleaved",
) -> jax.Array:
    """``render_image`` split over the devices of ``mesh`` along the pixel axis."""
    mesh = mesh or make_mesh()
    n_dev = mesh.devices.size
    n = camera.width * camera.height
    ids = pixel_order(n, n_dev, order)
    colours = _sharded_pixels(scene, camera, settings, jnp.asarray(ids), seed_word(seed), mesh)
    # Put pixels back in image order (the padding repeats the last pixel).
    image = jnp.zeros((n, 3), jnp.float32).at[ids].set(colours)
    return image.reshape(camera.height, camera.width, 3)


@jax.jit(static_argnames=("settings", "mesh"))
def _sharded_pixels(scene, camera, settings, ids, seed, mesh):
    def local(scene, camera, ids, seed):  # each device, with its share of the pixel ids
        return chunked(
            lambda i: render_pixels(scene, camera, settings, ids[i], seed), ids.shape[0], settings.chunk_size
        )

    replicated, split = PartitionSpec(), PartitionSpec("pixels")
    fn = jax.shard_map(
        local, mesh=mesh, in_specs=(replicated, replicated, split, replicated), out_specs=split,
        check_vma=False,  # per-device loops start from zeros that are not marked as varying
    )
    return fn(scene, camera, ids, seed)


def render_batch(scene: Scene, cameras: Camera, settings: Settings = Settings(), seed=0) -> jax.Array:
    """Frames for a batch of cameras (a fly-through): ``(B, H, W, 3)`` in one vmapped call.

    ``cameras`` is one :class:`Camera` whose array fields have a leading batch
    axis (see :func:`stack_cameras`). For a batch over scene parameters
    (light positions, colours), ``jax.vmap(render_image, in_axes=...)`` works
    the same way.
    """
    return _render_batch(scene, cameras, settings, seed)


@jax.jit(static_argnames="settings")
def _render_batch(scene, cameras, settings, seed):
    return jax.vmap(lambda c: render_image(scene, c, settings, seed))(cameras)


def render_times(scene: Scene, camera: Camera, settings: Settings, times, seed=0) -> jax.Array:
    """Frames of a scene with waves at each of ``times`` (s): ``(T, H, W, 3)`` in one vmapped call
    (:func:`jaxrt.scenes.at_time` sets the waves' time, a traced number, so every frame is one program)."""
    return _render_times(scene, camera, settings, jnp.asarray(times, jnp.float32), seed)


@jax.jit(static_argnames="settings")
def _render_times(scene, camera, settings, times, seed):
    from .scenes import at_time

    return jax.vmap(lambda t: render_image(at_time(scene, t), camera, settings, seed))(times)


def stack_cameras(cameras) -> Camera:
    """Stack cameras of one image size into a batched :class:`Camera`."""
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise SceneError(f"cameras: a batch needs one image size, got {sorted(sizes)}")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *cameras)


@jax.jit(static_argnames=("settings", "size"))
def render_tile(scene, camera, settings, start, stride, size, seed):
    """Tile ``start`` of ``stride``: the colours of pixels ``start, start + stride, ...`` (``size`` of them,
    the last repeated past the frame's end), one compiled program per tile size."""
    n = camera.width * camera.height
    ids = jnp.minimum(start + stride * jnp.arange(size, dtype=jnp.int32), n - 1)
    seed = seed_word(seed)
    return chunked(lambda i: pixel_colours(scene, camera, settings, ids[i], seed), size, settings.chunk_size)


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
    (:func:`work_queue`, the report's work queue); since which device ran a
    tile does not change it, the image is bit-identical whatever the device
    count. ``progress=None`` shows a tqdm bar for any frame still running
    after :data:`PROGRESS_DELAY` seconds (it ticks while a tile runs, so a
    one-tile frame shows its time too); ``True`` always, ``False`` never.
    Ctrl-C raises :class:`RenderInterrupted` with the finished tiles.
    With ``settings.aa`` the frame's edge pixels follow as a second queue of
    fixed-size batches (:func:`_antialias_tiles`); Ctrl-C there gives the
    whole frame, with the edge pixels not yet supersampled marked.
    """
    from tqdm.auto import tqdm

    seed = seed_word(seed)  # any non-negative integer, checked before any work
    if settings.aa.enabled and not dense_aa(settings.aa):  # the frame tile by tile, then its edge pixels
        plain = settings.replace(aa=AntiAliasing())
        frame = render_tiles(scene, camera, plain, tile_size=tile_size, progress=progress, seed=seed, devices=devices)
        return _antialias_tiles(scene, camera, settings, frame, seed, devices, progress)
    devices = list(devices) if devices else jax.devices()[:1]
    n = camera.width * camera.height
    n_tiles, tile_size = tile_plan(n, tile_size, len(devices))
    show = True if progress is None else progress
    out = np.zeros((tile_size, n_tiles, 3), np.float32)  # [j, k]: pixel k + T j
    done = np.zeros((tile_size, n_tiles), bool)
    placed = {d: jax.device_put((scene, camera), d) for d in devices}

    def run(k, device):
        sc, cam = placed[device]
        start, stride = jax.device_put((np.int32(k), np.int32(n_tiles)), device)
        return render_tile(sc, cam, settings, start, stride, tile_size, seed)

    def collect(k, result):
        out[:, k] = result
        done[:, k] = True
        return len(range(k, n, n_tiles))

    def image(a):
        return a.reshape((tile_size * n_tiles,) + a.shape[2:])[:n].reshape((camera.height, camera.width) + a.shape[2:])

    with _progress(tqdm(total=n, unit="px", unit_scale=True, disable=not show, desc="render",
                        delay=0.0 if progress else PROGRESS_DELAY)) as bar:
        if not work_queue(n_tiles, devices, run, collect, bar):
            raise RenderInterrupted(image(out), image(done))
    return image(out)


def tile_plan(n: int, tile_size: int, n_devices: int) -> tuple[int, int]:
    """``(n_tiles, tile_size)`` for ``n`` pixels: tile ``k`` of ``T`` holds pixels ``k, k + T, ...``
    (dealt like cards, so every tile gets its share of the costly regions), at
    least one tile a device, each a whole number of chunk steps (as in
    ``chunked``), so a pixel's colour never depends on its tile."""
    n_tiles = min(n, max(math.ceil(n / min(tile_size, n)), n_devices))
    return n_tiles, aligned(math.ceil(n / n_tiles))


#: ``progress=None`` shows a bar only for work still running after this many seconds.
PROGRESS_DELAY = 2.0


class _progress:
    """A tqdm bar that, once shown, ticks every half second even between updates, so a
    frame of one tile (compiling, then tracing) still shows that it is alive."""

    def __init__(self, bar):
        import threading

        self.bar, self.stop = bar, threading.Event()
        self.thread = threading.Thread(target=self._tick, daemon=True, name="jaxrt-progress")

    def _tick(self):
        import time

        start = time.monotonic()
        while not self.stop.wait(0.5):
            if time.monotonic() - start >= self.bar.delay and not self.bar.disable:
                self.bar.refresh()

    def __enter__(self):
        if not self.bar.disable:
            self.thread.start()
        return self.bar

    def __exit__(self, *exc):
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join()
        self.bar.close()
        return False


def work_queue(n_jobs: int, devices, run, collect, bar, jobs=None) -> bool:
    """Jobs ``0 .. n_jobs - 1`` on ``devices``: the report's work queue (§12.2).

    One thread per device takes the next job as soon as it is free (on the
    CPU a call runs in the thread that makes it, so this is what puts two
    host devices to work at once). ``run(k, device)`` returns job ``k``'s
    array, ``collect(k, numpy result)`` stores it in the calling thread and
    returns the progress to add to ``bar``. Which device ran a job does not
    change its result (one executable for all), so neither does the device
    count. Returns ``False`` after Ctrl-C: the jobs in flight are finished
    and collected first (a second Ctrl-C skips them). An error in a job is
    raised here. ``jobs``, if given, are the job numbers to run instead of
    ``range(n_jobs)`` (a process's share of a frame dealt over several,
    :mod:`jaxrt.distributed`).
    """
    import queue
    import threading

    jobs = range(n_jobs) if jobs is None else list(jobs)
    n_jobs = len(jobs)
    todo: queue.SimpleQueue = queue.SimpleQueue()
    for k in jobs:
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


#: :func:`jaxrt.antialias.select_pixels` compiled once: the pixels a frame's anti-aliasing pass supersamples.
select_edge_pixels = jax.jit(antialias.select_pixels, static_argnames="spec")


@jax.jit(static_argnames="settings")
def supersample_tile(scene, camera, settings, ids, own, seed):
    """The anti-aliased colours of the edge pixels ``ids`` this tile owns (``own``), one compiled program."""
    n = camera.width * camera.height
    seed = seed_word(seed)
    trace = tracer(scene, camera, settings.replace(aa=AntiAliasing()), seed)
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
    ids = np.flatnonzero(np.asarray(select_edge_pixels(jnp.asarray(frame), settings.aa))).astype(np.int32)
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
        return supersample_tile(sc, cam, settings, *jax.device_put((batch, own), device), seed)

    def collect(k, result):
        batch = padded[k * P : (k + 1) * P]
        keep = batch < n
        flat[batch[keep]] = result[keep]
        unsmoothed[batch[keep]] = False
        return int(keep.sum())

    with _progress(tqdm(total=ids.size, unit="px", unit_scale=True, desc="anti-alias",
                        disable=progress is False, delay=0.0 if progress else PROGRESS_DELAY)) as bar:
        if not work_queue(n_batches, devices, run, collect, bar):
            shape = (camera.height, camera.width)
            raise RenderInterrupted(flat.reshape(*shape, 3), np.ones(shape, bool), unsmoothed.reshape(shape))
    return flat.reshape(camera.height, camera.width, 3)
