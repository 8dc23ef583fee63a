"""Host memory a frame needs, checked before any work (``jaxrt render``).

A frame is assembled on the host: :func:`jaxrt.render.render_tiles` keeps a
float32 ``(H, W, 3)`` image and a ``(H, W)`` bool mask of finished pixels,
and :func:`jaxrt.io.save_image` adds the encoded file's buffers. At the
largest size allowed (32768 x 32768) the image alone is 12 GiB, which died
with ``MemoryError`` after the render had started; :func:`check_fits` refuses
such a size up front, with the estimate and the fix.

The estimate counts the frame's own buffers only; JAX, the compiled programs
and the per-tile buffers need a few hundred MiB more whatever the size.
"""

from __future__ import annotations

import math
import os

from .scene import SceneError

#: float32 RGB: the image render_tiles fills.
IMAGE_BYTES_PER_PIXEL = 12
#: bool: render_tiles' mask of finished pixels.
DONE_BYTES_PER_PIXEL = 1
#: Buffers the encoder adds per pixel: PNG and GIF hold 8-bit RGB (3) and
#: Pillow's 4-byte-per-pixel copy of it; EXR a float32 copy (12, an upper
#: bound); NPY is written from the image itself.
ENCODED_BYTES_PER_PIXEL = {".png": 7, ".gif": 7, ".exr": 12, ".npy": 0}
#: Pixels per batch of ``--frames`` (as in ``cli._render_frames``).
FRAME_BATCH_PIXELS = 1 << 20


def estimate_frame_bytes(width: int, height: int, *, fmt: str = ".png", frames: int = 1,
                         channels: int = 0) -> int:
    """Bytes of host memory the frame's buffers need (see the module docstring).

    Args:
      width, height: image size in pixels.
      fmt: the output suffix (``.png``, ``.exr``, ``.npy``, ``.gif``).
      frames: ``> 1`` for a fly-through: every frame is kept until all are
        written, and each batch is held twice (on the device, then copied).
      channels: float32 channels of auxiliary outputs (AOVs) per pixel; each
        is kept and encoded (as EXR).
    """
    n = int(width) * int(height)
    encoded = ENCODED_BYTES_PER_PIXEL.get(fmt.lower(), IMAGE_BYTES_PER_PIXEL) * n
    aovs = 2 * 4 * int(channels) * n
    if frames <= 1:
        return (IMAGE_BYTES_PER_PIXEL + DONE_BYTES_PER_PIXEL) * n + encoded + aovs
    batch = max(1, min(frames, FRAME_BATCH_PIXELS // max(n, 1)))
    kept = frames * IMAGE_BYTES_PER_PIXEL * n
    in_flight = 2 * batch * IMAGE_BYTES_PER_PIXEL * n
    return kept + in_flight + (frames * encoded if fmt.lower() == ".gif" else encoded)


def _meminfo_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        pass
    return None


def _cgroup_room() -> int | None:
    """Room left under a cgroup v2 memory limit (a container), or ``None`` if unlimited."""
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        if limit == "max":
            return None
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read().strip())
        return max(0, int(limit) - used)
    except (OSError, ValueError):
        return None


def available_bytes() -> int | None:
    """Host memory available to this process: ``MemAvailable`` from ``/proc/meminfo``,
    else ``os.sysconf``'s available pages, capped by a cgroup v2 limit; ``None`` if unknown."""
    avail = _meminfo_available()
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    room = _cgroup_room()
    if room is not None:
        avail = room if avail is None else min(avail, room)
    return avail


def _gib(n: int) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**30 else f"{n / 2**20:.0f} MiB"


def check_fits(width: int, height: int, **options) -> int:
    """Refuse a frame whose buffers exceed the available host memory.

    ``options`` are :func:`estimate_frame_bytes`'s. Returns the estimate;
    raises :class:`jaxrt.scene.SceneError` naming ``--width/--height``, the
    estimate, what is available and a size that fits. Passes when the
    available memory cannot be read.
    """
    need = estimate_frame_bytes(width, height, **options)
    avail = available_bytes()
    if avail is None or need <= avail:
        return need
    shrink = math.sqrt(avail / need) * 0.9  # both sides by the same factor, with a margin
    w, h = max(1, int(width * shrink)), max(1, int(height * shrink))
    what = "frames" if options.get("frames", 1) > 1 else "frame"
    raise SceneError(
        f"--width/--height: a {width}x{height} {what} needs about {_gib(need)} of host memory "
        f"(float32 image, done mask, encoded file) but {_gib(avail)} is available; "
        f"use a smaller --width/--height (about {w}x{h} fits)"
    )
