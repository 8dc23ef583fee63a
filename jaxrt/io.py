"""Images out and back in: PNG (sRGB, 8-bit), EXR (linear float32), NPY (linear, exact).

Files are written to a temporary name beside the target and renamed into
place, so an interrupted write never leaves a corrupt image.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

FORMATS = (".png", ".exr", ".npy")


class ImageIOError(ValueError):
    """An image path that cannot be written or read; the message says why and what to do."""


def image_format(path) -> str:
    """The format implied by ``path``'s suffix; raises :class:`ImageIOError` for others."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ImageIOError(
            f"out: unknown image format {suffix or '(no suffix)'!r} in {str(path)!r}; "
            f"use a name ending in {', '.join(FORMATS)}"
        )
    return suffix


def encode_srgb(image) -> np.ndarray:
    """Linear RGB -> 8-bit sRGB: clip to [0, 1], IEC 61966-2-1 transfer (colour-science), round."""
    import colour

    linear = np.clip(np.nan_to_num(np.asarray(image, np.float64)), 0.0, 1.0)
    return np.round(colour.cctf_encoding(linear, function="sRGB") * 255.0).astype(np.uint8)


def decode_srgb(pixels) -> np.ndarray:
    """8-bit sRGB -> linear float32 (the inverse of :func:`encode_srgb` up to quantisation)."""
    import colour

    return colour.cctf_decoding(np.asarray(pixels, np.float64) / 255.0, function="sRGB").astype(np.float32)


def _check_writable(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ImageIOError(f"out: folder {str(parent)!r} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK):
        raise ImageIOError(f"out: folder {str(parent)!r} is not writable; choose another path")
    if path.is_dir():
        raise ImageIOError(f"out: {str(path)!r} is a folder; give a file name such as {str(path / 'image.png')!r}")


def save_image(path, image) -> Path:
    """Write ``image (H, W, 3)`` linear float to ``path``; the suffix picks the format."""
    path = Path(path)
    fmt = image_format(path)
    _check_writable(path)
    image = np.asarray(image, np.float32)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageIOError(f"image: expected shape (H, W, 3), got {image.shape}")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=fmt, dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        if fmt == ".npy":
            np.save(tmp, image)
        elif fmt == ".png":
            import imageio.v3 as iio

            iio.imwrite(tmp, encode_srgb(image), extension=".png")
        else:
            import OpenEXR

            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            with OpenEXR.File(header, {"RGB": np.ascontiguousarray(image)}) as f:
                f.write(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def frame_paths(path, n: int) -> list[Path]:
    """Numbered file names for ``n`` frames: ``shot.png`` -> ``shot_0000.png``, ..."""
    path = Path(path)
    digits = max(4, len(str(n - 1)))
    return [path.with_name(f"{path.stem}_{k:0{digits}d}{path.suffix}") for k in range(n)]


def save_animation(path, frames, fps: float = 12.0) -> Path:
    """Write linear frames ``(F, H, W, 3)`` as an animated GIF (sRGB, 8-bit), atomically."""
    import imageio.v3 as iio

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ImageIOError(f"out: an animation needs a .gif name, got {str(path)!r}")
    _check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".gif", dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        iio.imwrite(tmp, np.stack([encode_srgb(f) for f in frames]), extension=".gif", duration=1000 / fps, loop=0)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_image(path) -> np.ndarray:
    """Read an image written by :func:`save_image` back as linear float32 ``(H, W, 3)``."""
    path = Path(path)
    fmt = image_format(path)
    if not path.is_file():
        raise ImageIOError(f"{str(path)!r} does not exist")
    if fmt == ".npy":
        return np.load(path)
    if fmt == ".png":
        import imageio.v3 as iio

        return decode_srgb(iio.imread(path)[..., :3])
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        return np.asarray(f.channels()["RGB"].pixels, np.float32)
