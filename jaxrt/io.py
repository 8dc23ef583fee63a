"""Images out and back in: PNG (sRGB, 8-bit), EXR (linear float32), NPY (linear, exact).

Files are written to a temporary name beside the target and renamed into
place, so an interrupted write never leaves a corrupt image. A new file gets
the mode ``0o666 & ~umask`` (as ``cp`` would give it); a replaced file keeps
its mode. A target that cannot be written (read-only or immutable file, a
folder one cannot create files in) is refused before any work by
:func:`check_writable`, rather than silently replaced by the rename.
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
import warnings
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


def import_colour():
    """colour-science, imported without its warning about a missing matplotlib.

    ``import colour`` imports ``colour.plotting``, which warns on every run of
    a base install (no matplotlib) although jaxrt only uses its colour-matching
    functions and colourspace matrices (the flare's spectra; the sRGB transfer
    of a PNG is :func:`srgb_oetf`, no import); exactly that warning is
    silenced, here and nowhere else.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message='"Matplotlib" related API features are not available')
        import colour
    return colour


#: IEC 61966-2-1 (sRGB): the linear segment below this linear value, the power law above.
_SRGB_KNEE = 0.0031308


def srgb_oetf(linear: np.ndarray) -> np.ndarray:
    """The IEC 61966-2-1 sRGB transfer, linear [0, 1] float64 -> encoded [0, 1].

    ``12.92 L`` up to ``L = 0.0031308``, ``1.055 L^(1/2.4) - 0.055`` above. In
    NumPy rather than colour-science's ``cctf_encoding`` (which it matches bit
    for bit, tests/test_io.py): ``import colour`` alone took 1-3 s of every
    ``jaxrt render`` (it imports its plotting, scipy and matplotlib).
    """
    return np.where(linear <= _SRGB_KNEE, linear * 12.92, 1.055 * linear ** (1 / 2.4) - 0.055)


def srgb_eotf(encoded: np.ndarray) -> np.ndarray:
    """The inverse of :func:`srgb_oetf`, encoded [0, 1] float64 -> linear (``cctf_decoding``'s formula)."""
    return np.where(encoded <= _SRGB_KNEE * 12.92, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4)


#: Values encoded per step: bounds encode_srgb's float64 temporaries (~32 MiB each).
_ENCODE_BLOCK = 1 << 22


def encode_srgb(image, exposure: float = 0.0) -> np.ndarray:
    """Linear RGB -> 8-bit sRGB: scale by ``2**exposure``, clip to [0, 1], IEC 61966-2-1
    transfer (:func:`srgb_oetf`), round.

    Works through the image in blocks, so a large frame needs its 8-bit output
    and a few small float64 temporaries, not several float64 copies of itself.
    """
    image = np.asarray(image)
    out = np.empty(image.shape, np.uint8)
    src, dst = image.reshape(-1), out.reshape(-1)
    scale = 2.0 ** float(exposure)
    for k in range(0, src.size, _ENCODE_BLOCK):
        linear = np.asarray(src[k : k + _ENCODE_BLOCK], np.float64)
        if scale != 1.0:
            linear = linear * scale
        linear = np.clip(np.nan_to_num(linear), 0.0, 1.0)
        dst[k : k + _ENCODE_BLOCK] = np.round(srgb_oetf(linear) * 255.0)
    return out


def decode_srgb(pixels) -> np.ndarray:
    """8-bit sRGB -> linear float32 (the inverse of :func:`encode_srgb` up to quantisation)."""
    return srgb_eotf(np.asarray(pixels, np.float64) / 255.0).astype(np.float32)


def _umask() -> int:
    """The process umask, read without changing it where Linux tells it (``/proc/self/status``)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # elsewhere: set and restore (not thread-safe, but only the fallback)
    os.umask(mask)
    return mask


def check_writable(path, field: str = "out") -> None:
    """Refuse a ``path`` an image cannot be written to, before any work is done.

    Raises :class:`ImageIOError` (its message starts with ``field``) when the
    folder does not exist or no file can be created in it (``/proc``, a
    read-only mount), when ``path`` is a folder or not a regular file, or when
    it is an existing file that cannot be written: read-only (no write bit, as
    ``cp`` without ``-f`` refuses it, even for root) or immutable/append-only.
    The rename of an atomic write would otherwise replace such a file.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ImageIOError(f"{field}: folder {str(parent)!r} does not exist; create it or choose another path")
    if not os.access(parent, os.W_OK):
        raise ImageIOError(f"{field}: folder {str(parent)!r} is not writable; choose another path")
    if path.is_dir():
        raise ImageIOError(
            f"{field}: {str(path)!r} is a folder; give a file name such as {str(path / 'image.png')!r}"
        )
    if os.path.lexists(path):
        st = os.stat(path) if path.exists() else os.lstat(path)
        if not stat.S_ISREG(st.st_mode):
            raise ImageIOError(f"{field}: {str(path)!r} exists and is not a regular file; choose another path")
        if not st.st_mode & 0o222:
            raise ImageIOError(
                f"{field}: {str(path)!r} is read-only; make it writable (chmod u+w) or choose another path"
            )
        try:  # what an owner without the right, or an immutable (chattr +i) file, refuses; it changes nothing
            os.close(os.open(path, os.O_WRONLY))
        except OSError as e:
            why = "immutable or append-only, see lsattr" if e.errno == errno.EPERM else e.strerror
            raise ImageIOError(f"{field}: {str(path)!r} cannot be written ({why}); choose another path") from None
    try:  # what the write will do: create a file beside the target
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise ImageIOError(
            f"{field}: cannot create files in folder {str(parent)!r} ({e.strerror}); choose another path"
        ) from None


def _write_atomic(path: Path, suffix: str, write) -> Path:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it into place.

    The result has ``path``'s old mode when it replaces a file, else
    ``0o666 & ~umask`` (``mkstemp`` alone would leave 0600).
    """
    parent = path.parent if str(path.parent) else Path(".")
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=parent)
    except OSError as e:
        raise ImageIOError(f"out: cannot create files in folder {str(parent)!r} ({e.strerror}); "
                           "choose another path") from None
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise ImageIOError(f"out: writing {str(path)!r} failed ({e.strerror or e}); "
                           "free some space or choose another path") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_image(path, image, *, exposure: float = 0.0) -> Path:
    """Write ``image (H, W, 3)`` linear float to ``path``; the suffix picks the format.

    ``exposure`` (stops) scales a PNG by ``2**exposure`` before sRGB encoding;
    EXR and NPY always hold the linear values as rendered.
    """
    path = Path(path)
    fmt = image_format(path)
    check_writable(path)
    image = np.asarray(image, np.float32)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageIOError(f"image: expected shape (H, W, 3), got {image.shape}")

    def write(tmp):
        if fmt == ".npy":
            np.save(tmp, image)
        elif fmt == ".png":
            import imageio.v3 as iio

            iio.imwrite(tmp, encode_srgb(image, exposure), extension=".png")
        else:
            write_exr(tmp, {"RGB": image})

    return _write_atomic(path, fmt, write)


def save_layers(path, layers: dict) -> Path:
    """Write named float32 layers, each ``(H, W)`` or ``(H, W, 3)``, to one EXR file, atomically.

    ``"RGB"`` is the image (what :func:`load_image` reads back); another
    3-channel layer ``name`` is stored as channels ``name.R``, ``name.G``,
    ``name.B`` (x, y, z for normals and positions); read them with
    :func:`load_layers`.
    """
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise ImageIOError(f"out: layers need an .exr name, got {str(path)!r}")
    check_writable(path)
    shapes = {np.shape(v)[:2] for v in layers.values()}
    if len(shapes) != 1:
        raise ImageIOError(f"layers: one image size for all layers, got {sorted(shapes)}")
    return _write_atomic(path, ".exr", lambda tmp: write_exr(tmp, layers))


def load_layers(path) -> dict[str, np.ndarray]:
    """Every layer of an EXR file as float32 arrays (``(H, W)`` or ``(H, W, C)``), by name."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise ImageIOError(f"{str(path)!r} does not exist")
    with OpenEXR.File(str(path)) as f:
        return {k: np.asarray(v.pixels, np.float32) for k, v in f.channels().items()}


def write_exr(path, channels: dict) -> None:
    """Write an OpenEXR file (ZIP, scanlines) of named float32 layers, each ``(H, W)`` or ``(H, W, C)``."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    layers = {k: np.ascontiguousarray(v, np.float32) for k, v in channels.items()}
    with OpenEXR.File(header, layers) as f:
        f.write(str(path))


def frame_paths(path, n: int) -> list[Path]:
    """Numbered file names for ``n`` frames: ``shot.png`` -> ``shot_0000.png``, ..."""
    path = Path(path)
    digits = max(4, len(str(n - 1)))
    return [path.with_name(f"{path.stem}_{k:0{digits}d}{path.suffix}") for k in range(n)]


def save_animation(path, frames, fps: float = 12.0, *, exposure: float = 0.0) -> Path:
    """Write linear frames ``(F, H, W, 3)`` as an animated GIF (sRGB, 8-bit), atomically."""
    import imageio.v3 as iio

    path = Path(path)
    if path.suffix.lower() != ".gif":
        raise ImageIOError(f"out: an animation needs a .gif name, got {str(path)!r}")
    check_writable(path)

    def write(tmp):
        pixels = np.stack([encode_srgb(f, exposure) for f in frames])
        iio.imwrite(tmp, pixels, extension=".gif", duration=1000 / fps, loop=0)

    return _write_atomic(path, ".gif", write)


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
