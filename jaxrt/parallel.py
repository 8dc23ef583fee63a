"""Frames split over devices, and batches of frames (report §12, the JAX way).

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
from .render import Settings, _chunked, render_image, render_pixels
from .scene import Scene, SceneError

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
    colours = _sharded_pixels(scene, camera, settings, jnp.asarray(ids), jnp.asarray(seed, jnp.uint32), mesh)
    # Put pixels back in image order (the padding repeats the last pixel).
    image = jnp.zeros((n, 3), jnp.float32).at[ids].set(colours)
    return image.reshape(camera.height, camera.width, 3)


@jax.jit(static_argnames=("settings", "mesh"))
def _sharded_pixels(scene, camera, settings, ids, seed, mesh):
    def local(scene, camera, ids, seed):  # each device, with its share of the pixel ids
        return _chunked(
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


def stack_cameras(cameras) -> Camera:
    """Stack cameras of one image size into a batched :class:`Camera`."""
    sizes = {(c.width, c.height) for c in cameras}
    if len(sizes) != 1:
        raise SceneError(f"cameras: a batch needs one image size, got {sorted(sizes)}")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *cameras)
