"""Lens flare as post-processing of a linear HDR frame: starburst, halo and ghosts.

The report's future work asks for lens flare "by post-processing". Here it is
the optics of an aperture, not a pasted sprite:

1. **Bright light** ``B``: the part of each pixel above a luminance
   ``threshold`` (the light seen directly, specular highlights), keeping the
   pixel's colour: ``B = L max(Y - threshold, 0) / Y``.
2. A fraction ``strength`` of ``B`` is taken out of the frame and put back,
   redistributed, in three shares (``starburst``, ``halo``, ``ghosts``,
   normalised to sum 1):

   * **starburst**: the Fraunhofer diffraction pattern of an ``blades``-sided
     aperture polygon, ``|FFT(aperture)|^2``, rescaled per wavelength band
     (the pattern's size grows with ``lambda``) and summed to linear sRGB
     through the CIE 1931 2-degree colour-matching functions (colour-science);
   * **halo**: a thin ring around each bright pixel, its radius also growing
     with ``lambda`` (so its rim is coloured);
   * **ghosts**: images of the (blurred) bright light reflected through the
     image centre along the optical axis, ``q = c + s (p - c)``, one per
     ``ghost_scales`` entry ``s`` (negative: on the far side of the centre),
     each blurred into a disc of radius ``ghost_radius`` and tinted by ``ghost_tints``.

**Energy.** The flare redistributes light; it never creates or loses any. Each
kernel is normalised *per source pixel* to the part of it that lands inside
the frame (normalised convolution: the source is divided by
``W(p) = sum_{q in frame} K(q - p)``, a summed-area look-up), ghosts are
splatted bilinearly with their targets clamped into the frame (``0 < |s| <= 1``
keeps them inside anyway), and each channel's shares sum to 1. So the total
flux of every channel is unchanged up to float32 rounding (the tests check
it). The float32 FFT leaves rounding noise of about ``1e-7`` of the brightest
source everywhere; it is clipped at zero and the flare rescaled by its
(``1 + O(1e-6)``) lost share, so no pixel is negative and the flux still holds.

The kernels depend only on the static fields of :class:`Flare` and the frame
size; they are built once in float64 NumPy and cached. The pass itself
(:func:`lens_flare`) is a jit-compiled, differentiable function of the image
and of the traced fields (``threshold``, ``strength``, the shares and the
ghost tints): a real FFT forward and back for the starburst and halo, the
ghost maps (gathers of whole rows) and a small FFT pair for the ghosts' discs
on a grid where a disc is 6-12 pixels across (:func:`_ghost_grid`).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._types import Image
from .scene import pytree_dataclass

#: Rec. 709 / sRGB luminance weights of linear RGB (the primaries jaxrt renders in).
LUMINANCE = (0.2126, 0.7152, 0.0722)
#: Reference wavelength (nm): ``airy_radius`` and ``halo_radius`` are given at it.
REFERENCE_NM = 550.0
#: The visible range the bands cover (nm).
VISIBLE_NM = (400.0, 700.0)
#: Aperture diameter over the pupil grid's side: the diffraction pattern is
#: sampled at ``1 / PUPIL_FILL`` bins per ``lambda / D``.
PUPIL_FILL = 0.25
#: First zero of the Airy pattern of a disc of diameter ``D``: ``1.22 lambda / D``.
AIRY_ZERO = 1.2197
#: Default ghost tints (linear RGB), one row per ghost: coatings reflect some colours more.
GHOST_TINTS = ((1.0, 0.55, 0.25), (0.35, 0.65, 1.0), (0.55, 1.0, 0.45), (1.0, 0.75, 0.9))


class FlareError(ValueError):
    """A :class:`Flare` that cannot be applied; the message names the field and the fix."""


@pytree_dataclass(static=("blades", "rotation", "airy_radius", "halo_radius", "halo_width", "ghost_scales",
                          "ghost_radius", "bands", "pupil", "downsample"))
class Flare:
    """Every parameter of the lens flare (traced ones first; the rest are static and shape the kernels).

    Traced (change them freely under ``jit`` and ``grad``):

    * ``threshold``: luminance (linear, the frame's units) above which light is
      bright. Default 1.0: what an 8-bit sRGB file would clip.
    * ``strength``: fraction of the bright light that the flare redistributes,
      in [0, 1]. The rest stays where it was.
    * ``starburst``, ``halo``, ``ghosts``: relative shares of the redistributed
      light (non-negative, normalised to sum 1).
    * ``ghost_tints``: ``(G, 3)`` linear RGB tint of each ghost; per channel the
      tints are normalised over the ghosts, so they move colour between ghosts
      without changing any channel's flux.

    Static (a change builds new kernels and compiles a new pass):

    * ``blades``: number of aperture blades ``N >= 3`` (a regular ``N``-gon);
      the starburst has ``N`` spikes for even ``N`` and ``2N`` for odd ``N``.
    * ``rotation``: the aperture's rotation in degrees (turns the spikes).
    * ``airy_radius``: radius in pixels of the first dark ring of the
      diffraction pattern of the polygon's circumscribed disc at 550 nm; sets
      the starburst's scale (it spans about ``26 airy_radius * 512 / 256``
      pixels at ``pupil=512``).
    * ``halo_radius``, ``halo_width``: radius and Gaussian width of the halo
      ring at 550 nm, as fractions of the frame's larger side.
    * ``ghost_scales``: one ``s`` per ghost, ``0 < |s| <= 1``: the ghost of a
      bright pixel ``p`` lands at ``c + s (p - c)`` (``c`` the image centre).
    * ``ghost_radius``: radius of the disc a ghost of a point is blurred
      into, as a fraction of the frame's larger side.
    * ``bands``: wavelength bands from 400 to 700 nm summed to RGB.
    * ``pupil``: side of the grid the aperture is drawn on (its FFT's size).
    * ``downsample``: the flare is computed on a frame ``downsample`` times
      smaller per side (the bright light box-filtered down, the flare spread
      back up by a tent, both conserving light); 1 for full resolution. The
      flare is smooth but for the starburst's core; at 2 the pass costs about
      half of what it does at 1, for 0.5 % of the flare moved elsewhere
      (``benchmarks/flare.py``).
    """

    threshold: float = 1.0
    strength: float = 0.1
    starburst: float = 0.6
    halo: float = 0.1
    ghosts: float = 0.3
    ghost_tints: tuple = GHOST_TINTS
    blades: int = 6
    rotation: float = 0.0
    airy_radius: float = 2.0
    halo_radius: float = 0.3
    halo_width: float = 0.012
    ghost_scales: tuple = (-0.3, -0.6, -0.95, 0.45)
    ghost_radius: float = 0.06
    bands: int = 16
    pupil: int = 512
    downsample: int = 2


def check_flare(flare: Flare) -> None:
    """Refuse a :class:`Flare` that cannot be applied, with a one-line error naming the field and the fix."""

    def number(name, lo, hi=math.inf, integer=False):
        value = getattr(flare, name)
        if isinstance(value, jax.core.Tracer):
            return  # traced: checked where it was concrete
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise FlareError(f"flare.{name}: expected a number, got {value!r}") from None
        if integer and (v != int(v) or isinstance(value, bool)):
            raise FlareError(f"flare.{name}: expected a whole number, got {value!r}")
        if not (lo <= v <= hi):
            raise FlareError(f"flare.{name}: {value!r} is outside [{lo}, {hi}]; give a value in that range")

    number("threshold", 0.0)
    number("strength", 0.0, 1.0)
    for name in ("starburst", "halo", "ghosts"):
        number(name, 0.0)
    number("blades", 3, 64, integer=True)
    number("rotation", -math.inf)
    number("airy_radius", 0.05, 1000.0)
    number("halo_radius", 0.0, 4.0)
    number("halo_width", 1e-4, 1.0)
    number("ghost_radius", 0.0, 1.0)
    number("bands", 1, 256, integer=True)
    number("pupil", 32, 4096, integer=True)
    number("downsample", 1, 16, integer=True)
    shares = [getattr(flare, n) for n in ("starburst", "halo", "ghosts")]
    if not any(isinstance(s, jax.core.Tracer) for s in shares) and sum(float(s) for s in shares) <= 0:
        raise FlareError("flare: starburst + halo + ghosts is 0; give at least one of them a positive share")
    scales = tuple(flare.ghost_scales)
    if any(not (0.0 < abs(float(s)) <= 1.0) for s in scales):
        raise FlareError(f"flare.ghost_scales: {scales!r} has a scale outside 0 < |s| <= 1; ghosts must land in "
                         "the frame")
    tints = flare.ghost_tints
    if not isinstance(tints, jax.core.Tracer):
        t = np.asarray(tints, np.float64)
        if t.shape != (len(scales), 3):
            raise FlareError(f"flare.ghost_tints: shape {t.shape}, expected ({len(scales)}, 3): one RGB tint per "
                             "ghost scale")
        if not np.all(np.isfinite(t)) or np.any(t < 0) or (len(scales) and np.any(t.sum(0) <= 0)):
            raise FlareError("flare.ghost_tints: tints must be finite, non-negative, and every channel positive "
                             "for some ghost")


# ---------------------------------------------------------------------------------------------
# The aperture and its diffraction pattern (NumPy, float64)


def aperture(blades: int, size: int = 512, rotation: float = 0.0, supersample: int = 4) -> np.ndarray:
    """``(size, size)`` float64 coverage of a regular ``blades``-gon aperture, centred at ``size // 2``.

    The polygon's circumscribed disc has diameter ``PUPIL_FILL * size``; a
    vertex points along ``+x`` turned by ``rotation`` degrees. Each pixel is
    the fraction of ``supersample**2`` sub-samples inside (antialiased edges:
    a staircase edge would diffract its own spikes along the grid axes).
    """
    radius = PUPIL_FILL * size / 2
    sub = (np.arange(supersample) + 0.5) / supersample
    coords = (np.arange(size)[:, None] + sub[None, :]).reshape(-1) - size // 2 - 0.5
    y, x = coords[:, None], coords[None, :]
    inside = np.ones((coords.size, coords.size), bool)
    apothem = radius * math.cos(math.pi / blades)
    for k in range(blades):
        phi = math.radians(rotation) + (2 * k + 1) * math.pi / blades  # the edge normals
        inside &= x * math.cos(phi) + y * math.sin(phi) <= apothem
    return inside.reshape(size, supersample, size, supersample).mean(axis=(1, 3))


def starburst_pattern(blades: int, size: int = 512, rotation: float = 0.0) -> np.ndarray:
    """The Fraunhofer pattern ``|FFT(aperture)|^2`` of :func:`aperture`, centred at ``size // 2``, summing to 1.

    Bin ``k`` from the centre is the spatial frequency ``k / size`` cycles
    per pupil sample, i.e. the angle ``k lambda / (size dx)``: one pattern
    serves every wavelength, stretched in proportion to ``lambda``
    (:func:`flare_kernels`). The first dark ring of the circumscribed disc
    sits at ``AIRY_ZERO / PUPIL_FILL`` bins.
    """
    field = np.fft.fftshift(np.fft.fft2(np.fft.ifftshift(aperture(blades, size, rotation))))
    power = np.abs(field) ** 2
    return power / power.sum()


@functools.lru_cache(maxsize=4)
def _cmf_rgb(bands: int) -> tuple[np.ndarray, np.ndarray]:
    """Band centres (nm) and ``(bands, 3)`` linear sRGB of each band under an equal-energy spectrum."""
    from .io import import_colour

    colour = import_colour()
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    lo, hi = VISIBLE_NM
    nm = lo + (np.arange(bands) + 0.5) * (hi - lo) / bands
    xyz = np.stack([np.interp(nm, cmfs.wavelengths, cmfs.values[:, i]) for i in range(3)], axis=-1)
    rgb = xyz @ np.asarray(colour.RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB).T
    return nm, rgb


def spectral_rgb(bands: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """The wavelength bands the flare sums: centres (nm) ``(bands,)`` and their linear sRGB ``(bands, 3)``.

    Through the CIE 1931 2-degree colour-matching functions and the sRGB
    matrix of colour-science; saturated spectral colours lie outside sRGB, so
    single bands have negative components (the summed kernels are clipped at 0).
    """
    nm, rgb = _cmf_rgb(int(bands))
    return nm.copy(), rgb.copy()


def _resample(pattern: np.ndarray, scale: float, radius: int, supersample: int = 2) -> np.ndarray:
    """``pattern`` (centred bins) on a ``(2 radius + 1)^2`` pixel grid at ``scale`` pixels per bin, pixel-averaged."""
    from scipy.ndimage import map_coordinates

    c = pattern.shape[0] // 2
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    offs = (np.arange(-radius, radius + 1)[:, None] + sub[None, :]).reshape(-1) / scale + c
    yy, xx = np.meshgrid(offs, offs, indexing="ij")
    vals = map_coordinates(pattern, [yy.ravel(), xx.ravel()], order=1, mode="constant", cval=0.0)
    n = 2 * radius + 1
    return vals.reshape(n, supersample, n, supersample).mean(axis=(1, 3))


def _box_normaliser(kernel: np.ndarray, height: int, width: int) -> np.ndarray:
    """``W(p) = sum_{q in frame} K(q - p)`` for each pixel ``p`` of an ``height x width`` frame, ``(H, W, C)``.

    ``kernel`` is ``(2R + 1, 2R + 1, C)`` over offsets ``-R..R``; the sum over
    a box of offsets is four look-ups in its summed-area table (float64)."""
    r = kernel.shape[0] // 2
    sat = np.zeros((kernel.shape[0] + 1, kernel.shape[1] + 1, kernel.shape[2]))
    sat[1:, 1:] = kernel.cumsum(0).cumsum(1)

    def bounds(n):  # offsets d = q - p with q in [0, n): [-p, n - 1 - p] clipped to [-R, R], as SAT indices
        p = np.arange(n)
        lo = np.clip(-p, -r, r + 1) + r
        hi = np.clip(n - 1 - p, -r - 1, r) + r + 1
        return lo, np.maximum(hi, lo)

    y0, y1 = bounds(height)
    x0, x1 = bounds(width)
    return (sat[y1][:, x1] - sat[y0][:, x1] - sat[y1][:, x0] + sat[y0][:, x0])


def _disk(radius: float, supersample: int = 4) -> np.ndarray:
    """``(2R + 1)^2`` antialiased disc of ``radius`` pixels, summing to 1 (a single pixel for radius < 0.5)."""
    r = int(math.ceil(radius))
    sub = (np.arange(supersample) + 0.5) / supersample - 0.5
    offs = (np.arange(-r, r + 1)[:, None] + sub[None, :]).reshape(-1)
    inside = (offs[:, None] ** 2 + offs[None, :] ** 2) <= max(radius, 0.5) ** 2
    n = 2 * r + 1
    disk = inside.reshape(n, supersample, n, supersample).mean(axis=(1, 3))
    return disk / disk.sum()


class Kernels(dict):
    """The static part of a flare for one frame size: FFTs of the kernels and their normalisers (arrays by name)."""


@functools.lru_cache(maxsize=8)
def _kernels(blades, rotation, airy_radius, halo_radius, halo_width, ghost_radius, bands, pupil, height, width):
    from scipy.fft import next_fast_len

    side = max(height, width)
    nm, rgb = _cmf_rgb(bands)
    stretch = nm / REFERENCE_NM
    bin_px = airy_radius * PUPIL_FILL / AIRY_ZERO  # pixels per pattern bin at 550 nm
    halo_px, halo_w = halo_radius * side, max(halo_width * side, 0.5)
    reach = max(pupil / 2 * bin_px * stretch.max(), (halo_px + 3 * halo_w) * stretch.max())
    radius = int(min(math.ceil(reach), side - 1))

    pattern = starburst_pattern(blades, pupil, rotation)
    offs = np.arange(-radius, radius + 1, dtype=np.float64)
    dist = np.hypot(offs[:, None], offs[None, :])
    star = np.zeros((2 * radius + 1,) * 2 + (3,))
    halo = np.zeros_like(star)
    for lam, (s, weight) in enumerate(zip(stretch, rgb)):
        band = _resample(pattern, bin_px * s, radius)
        star += band[..., None] * weight / max(band.sum(), 1e-300)
        ring = np.exp(-0.5 * ((dist - halo_px * s) / (halo_w * s)) ** 2)
        halo += ring[..., None] * weight / ring.sum()
    star, halo = (np.maximum(k, 0.0) for k in (star, halo))  # out-of-gamut band sums
    star /= star.sum((0, 1))
    halo /= halo.sum((0, 1))
    spectrum_shape = (next_fast_len(height + radius, real=True), next_fast_len(width + radius, real=True))
    ghost_grid = _ghost_grid(ghost_radius, height, width)
    disk = _disk(ghost_radius * max(ghost_grid))
    disk = np.broadcast_to(disk[..., None], disk.shape + (3,))
    r_disk = disk.shape[0] // 2
    ghost_shape = (next_fast_len(ghost_grid[0] + r_disk, real=True), next_fast_len(ghost_grid[1] + r_disk, real=True))

    def spectrum(kernel, shape):  # offsets -R..R placed at d mod N: the wrap-free linear convolution of the crop
        r = kernel.shape[0] // 2
        grid = np.zeros((3,) + shape)
        idx_y = np.arange(-r, r + 1) % shape[0]
        idx_x = np.arange(-r, r + 1) % shape[1]
        grid[np.ix_(range(3), idx_y, idx_x)] = np.moveaxis(kernel, -1, 0)
        return np.fft.rfft2(grid, axes=(1, 2)).astype(np.complex64)  # channel first: XLA:CPU's FFT layout

    # Device arrays made eagerly even when the first caller is being traced under jit: this cache
    # outlives the trace, and arrays made inside it would be its tracers (leaked into the next call).
    # Device-resident, they are not copied from the host on every frame.
    with jax.ensure_compile_time_eval():
        f32 = lambda a: jnp.asarray(np.ascontiguousarray(np.moveaxis(a, -1, 0), np.float32))  # noqa: E731
        spectra = dict(star=jnp.asarray(spectrum(star, spectrum_shape)), halo=jnp.asarray(spectrum(halo, spectrum_shape)),
                       disk=jnp.asarray(spectrum(disk, ghost_shape)))
        weights = dict(w_star=f32(_box_normaliser(star, height, width)), w_halo=f32(_box_normaliser(halo, height, width)),
                       w_disk=f32(_box_normaliser(disk, *ghost_grid)))
    return Kernels(
        **spectra, **weights,
        shape=spectrum_shape, radius=radius, ghost_grid=ghost_grid, ghost_shape=ghost_shape,
        star_kernel=star, halo_kernel=halo,
    )


#: A ghost disc larger than this radius (pixels) is blurred on a grid coarser than the flare's, where its
#: radius is 6 to 12 pixels, so the ghosts' pass costs little at any frame size; smaller discs stay on
#: the flare's grid.
GHOST_DISC_PX = 6.0


def _ghost_grid(ghost_radius: float, height: int, width: int) -> tuple[int, int]:
    """The grid the ghosts are mapped and blurred on: the flare's, ``step`` times coarser per side.

    ``step = max(1, floor(r / GHOST_DISC_PX))`` for a disc of ``r`` pixels on the
    flare's grid: a disc of at least 6 pixels keeps a radius of 6 to 12 there (a
    soft edge after the light-keeping tent spreads it back; ghosts are soft
    discs), a smaller one stays on the flare's grid (``step = 1``).
    """
    step = max(1, int(ghost_radius * max(height, width) // GHOST_DISC_PX))
    return -(-int(height) // step), -(-int(width) // step)


def coarse_size(flare: Flare, height: int, width: int) -> tuple[int, int]:
    """The size the flare is computed at for an ``height x width`` frame: ``ceil(side / downsample)``."""
    d = int(flare.downsample)
    return -(-int(height) // d), -(-int(width) // d)


def flare_kernels(flare: Flare, height: int, width: int) -> Kernels:
    """The kernels of ``flare`` for an ``height x width`` frame at the flare's resolution (:func:`coarse_size`) (cached; float64 NumPy, stored as float32).

    Entries: ``star_kernel``, ``halo_kernel`` ``(2R + 1, 2R + 1, 3)`` (each
    channel sums to 1; offset 0 at the centre), their channel-first FFTs on
    the padded grid (``star``, ``halo``: ``(3,) + shape``), the ghosts' disc
    FFT (``disk``, on ``ghost_shape``, for the ``ghost_grid`` the ghosts are
    blurred on), and the normalisers ``w_*`` ``(3, H, W)`` (the share of a
    source's kernel inside the frame; ``w_disk`` on the ghost grid).
    """
    check_flare(flare)
    return _kernels(int(flare.blades), float(flare.rotation), float(flare.airy_radius) / int(flare.downsample),
                    float(flare.halo_radius),
                    float(flare.halo_width), float(flare.ghost_radius), int(flare.bands), int(flare.pupil),
                    int(height), int(width))


# ---------------------------------------------------------------------------------------------
# The pass (JAX)


def bright_light(image: Image, threshold) -> Image:
    """``B = L max(Y - threshold, 0) / Y``: the light above ``threshold`` in luminance, in the pixel's colour."""
    y = image @ jnp.asarray(LUMINANCE, image.dtype)
    over = jnp.maximum(y - threshold, 0.0)
    return image * jnp.where(over > 0, over / jnp.where(over > 0, y, 1.0), 0.0)[..., None]


def _sparse_rows(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A dense ``(n_out, n_in)`` matrix as ``(n_out, K)`` source indices and weights (``K`` its most non-zeros a row)."""
    k = max(int((m > 0).sum(1).max()), 1)
    rows = np.argsort(~(m > 0), axis=1, kind="stable")[:, :k]  # each target's sources first
    return rows.astype(np.int32), np.take_along_axis(m, rows, 1).astype(np.float32)


@functools.lru_cache(maxsize=64)
def _axis_map(n: int, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The map ``x -> c + scale (x - c)`` on ``n`` pixels (``0 < |scale| <= 1``), as :func:`_sparse_rows`.

    Each source pixel is a box of light mapped to a box of length ``|scale|``;
    target pixel ``j`` receives the overlap of ``[j, j + 1)`` with it, over
    ``|scale|``. For a contraction every mapped box lies in ``[0, n]``, so
    each source's weights sum to 1: the map conserves light exactly.
    """
    c = n / 2
    a = c + scale * (np.arange(n) - c)
    lo, hi = np.minimum(a, a + scale), np.maximum(a, a + scale)  # mapped box of each source pixel
    j = np.arange(n)[:, None]
    return _sparse_rows(np.clip(np.minimum(j + 1, hi[None, :]) - np.maximum(j, lo[None, :]), 0.0, None) / abs(scale))


@functools.lru_cache(maxsize=16)
def _axis_resize(n_in: int, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """Resampling ``n_in`` pixels to ``n_out`` that keeps every source pixel's light, as :func:`_sparse_rows`.

    Down (``n_out < n_in``): box filter, each fine pixel split over the coarse
    pixels it overlaps. Up: each coarse pixel spread over the fine pixels by a
    tent of half-width ``n_out / n_in`` (linear interpolation in the interior,
    no blocks), weights integrated over each fine pixel, the part beyond an
    edge given to the edge pixel, normalised to sum 1.
    """
    r = n_out / n_in
    if r <= 1:
        j, i = np.arange(n_out)[:, None], np.arange(n_in)[None, :]
        m = np.clip(np.minimum((j + 1) / r, i + 1) - np.maximum(j / r, i), 0.0, None)
        return _sparse_rows(m)
    edges = np.arange(-int(np.ceil(r)) - 1, n_out + int(np.ceil(r)) + 2, dtype=np.float64)
    centre = (np.arange(n_in) + 0.5) * r

    def tent_cdf(x):  # integral of the unit-area tent of half-width r centred at 0, from -inf to x
        t = np.clip(x / r, -1.0, 1.0)
        return np.where(t < 0, 0.5 * (1 + t) ** 2, 1 - 0.5 * (1 - t) ** 2)

    cdf = tent_cdf(edges[:, None] - centre[None, :])
    mass = np.diff(cdf, axis=0)  # (len(edges) - 1, n_in): light of each coarse pixel in each fine pixel
    target = np.clip(edges[:-1].astype(np.int64), 0, n_out - 1)
    m = np.zeros((n_out, n_in))
    np.add.at(m, target, mass)
    return _sparse_rows(m / m.sum(0, keepdims=True))


def _apply_rows(values, sparse, axis: int):
    """Apply a :func:`_sparse_rows` matrix to ``values`` along ``axis``: a few gathers of whole rows.

    (XLA:CPU scatters and cumulative sums are slow; gathers at static positions are not.)"""
    rows, weights = sparse
    moved = jnp.moveaxis(values, axis, 0)
    shape = (-1,) + (1,) * (moved.ndim - 1)
    out = sum(moved[rows[:, i]] * jnp.asarray(weights[:, i]).reshape(shape) for i in range(rows.shape[1]))
    return jnp.moveaxis(out, 0, axis)


def _map_axis(values, scale: float, axis: int):
    """Map ``values`` along ``axis`` through ``x -> c + scale (x - c)`` (:func:`_axis_map`)."""
    return _apply_rows(values, _axis_map(values.shape[axis], float(scale)), axis)


def _resize_axis(values, n_out: int, axis: int):
    """``values`` resampled along ``axis`` to ``n_out`` pixels by :func:`_axis_resize`, light kept.

    Down by a whole factor ``d`` the box filter's weights are all 1 over
    blocks of ``d``: the same sums as a reshape and a reduction, which XLA:CPU
    runs several times faster than the gathers (and keeps out of an FFT's
    padding loop)."""
    n_in = values.shape[axis]
    if n_in > n_out and n_in % n_out == 0:
        blocks = values.shape[:axis] + (n_out, n_in // n_out) + values.shape[axis + 1:]
        return values.reshape(blocks).sum(axis + 1)
    return _apply_rows(values, _axis_resize(n_in, n_out), axis)


def _resize(values, height: int, width: int, axes: tuple[int, int] = (0, 1)):
    """``values`` resampled along ``axes`` to ``height x width`` (:func:`_resize_axis`), light kept."""
    return _resize_axis(_resize_axis(values, height, axes[0]), width, axes[1])


def _convolve(values, spectrum, shape: tuple[int, int]):
    """``(C, h, w)`` ``values`` linearly convolved by the kernel whose (channel-first) rFFT on ``shape`` is ``spectrum``."""
    h, w = values.shape[1:]
    f = jnp.fft.rfft2(values, s=shape, axes=(1, 2)) * spectrum
    return jnp.fft.irfft2(f, s=shape, axes=(1, 2))[:, :h, :w]


@functools.partial(jax.jit, static_argnames=("scales", "coarse", "shape", "ghost_grid", "ghost_shape"))
def _flare_pass(image, threshold, strength, shares, tints, k, *, scales, coarse, shape, ghost_grid, ghost_shape):
    full = bright_light(image, threshold)
    bright = _resize(full, *coarse) if coarse != full.shape[:2] else full
    bright = jnp.moveaxis(bright, -1, 0)  # (3, h, w) from here: XLA:CPU transforms the last axes
    shares = shares / jnp.sum(shares)
    s_star, s_halo, s_ghost = shares[0], shares[1], shares[2]

    # starburst and halo: one normalised convolution with the share-weighted kernel
    # (the normaliser of a sum of kernels is the sum of theirs; the pair carries s_star + s_halo of the light)
    norm = s_star * k["w_star"] + s_halo * k["w_halo"]
    source = bright * (s_star + s_halo) / jnp.where(norm > 0, norm, 1.0)
    flare = _convolve(source, s_star * k["star"] + s_halo * k["halo"], shape)

    if scales:  # ghosts: the bright light mapped through the centre per ghost, then blurred by a disc, on their grid
        small = _resize(bright, *ghost_grid, axes=(1, 2)) if ghost_grid != coarse else bright
        weights = (tints / jnp.sum(tints, axis=0))[..., None, None]  # (G, 3, 1, 1): every channel's ghosts share s_ghost
        ghosts = sum(_map_axis(_map_axis(small, s, 1), s, 2) * weights[g] for g, s in enumerate(scales))
        ghosts = _convolve(s_ghost * ghosts / k["w_disk"], k["disk"], ghost_shape)
        flare = flare + (_resize(ghosts, *coarse, axes=(1, 2)) if ghost_grid != coarse else ghosts)

    # float32 FFT noise (~1e-7 of the brightest source) clipped, the flux it carried restored
    total = jnp.sum(flare, axis=(1, 2), keepdims=True)
    kept = jnp.maximum(flare, 0.0)
    kept_sum = jnp.sum(kept, axis=(1, 2), keepdims=True)
    flare = jnp.moveaxis(kept * (total / jnp.where(kept_sum > 0, kept_sum, 1.0)), 0, -1)
    if coarse != full.shape[:2]:
        flare = _resize(flare, *full.shape[:2])
    return image + strength * (flare - full)


def lens_flare(image: Image, flare: Flare = Flare()) -> Image:
    """Add the lens flare of ``flare`` to a linear HDR frame ``(H, W, 3)``: starburst, halo and ghosts.

    Returns an image of the same shape whose per-channel sum equals the
    input's (the flare moves light, it adds none), non-negative where the
    input is. Jit-compiled; differentiable in ``image`` and in the traced
    fields of :class:`Flare`. Usable inside ``jax.jit`` (the kernels depend
    only on the frame size and the static fields).
    """
    image = jnp.asarray(image, jnp.float32)
    if image.ndim != 3 or image.shape[-1] != 3:
        raise FlareError(f"image: shape {image.shape}, expected (H, W, 3) linear RGB")
    coarse = coarse_size(flare, image.shape[0], image.shape[1])
    k = flare_kernels(flare, *coarse)
    arrays = {n: k[n] for n in ("star", "halo", "disk", "w_star", "w_halo", "w_disk")}
    shares = jnp.stack([jnp.asarray(getattr(flare, n), jnp.float32) for n in ("starburst", "halo", "ghosts")])
    tints = jnp.asarray(flare.ghost_tints, jnp.float32).reshape(len(flare.ghost_scales), 3)
    return _flare_pass(image, jnp.float32(flare.threshold) if not isinstance(flare.threshold, jax.Array)
                       else flare.threshold, jnp.asarray(flare.strength, jnp.float32), shares, tints, arrays,
                       scales=tuple(float(s) for s in flare.ghost_scales), coarse=coarse, shape=k["shape"],
                       ghost_grid=k["ghost_grid"], ghost_shape=k["ghost_shape"])


def parse_flare(spec: str) -> Flare:
    """A :class:`Flare` from ``"key=value,key=value"`` (``""`` for the defaults); ``ghost_scales`` as ``a:b:c``.

    Raises :class:`FlareError` naming the key for an unknown key or a bad value.
    """
    import dataclasses

    fields = {f.name: f for f in dataclasses.fields(Flare)}
    kwargs = {}
    for item in filter(None, (s.strip() for s in spec.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or key not in fields:
            raise FlareError(f"flare: {item!r} is not KEY=VALUE with KEY one of "
                             f"{', '.join(n for n in fields if n != 'ghost_tints')}")
        try:
            if key == "ghost_scales":
                kwargs[key] = tuple(float(v) for v in value.split(":") if v.strip())
            elif key in ("blades", "bands", "pupil", "downsample"):
                kwargs[key] = int(value)
            elif key == "ghost_tints":
                raise ValueError
            else:
                kwargs[key] = float(value)
        except ValueError:
            raise FlareError(f"flare.{key}: cannot read {value!r}") from None
    if "ghost_scales" in kwargs:
        n = len(kwargs["ghost_scales"])
        kwargs["ghost_tints"] = tuple(GHOST_TINTS[i % len(GHOST_TINTS)] for i in range(n))
    out = Flare(**kwargs)
    check_flare(out)
    return out
