"""Anti-aliasing as a post-process on edge pixels (report §9).

The report renders the frame, finds the pixels that sit on an edge, and
traces more rays inside those pixels only. The steps, each a pure function:

1. :func:`grayscale`, eq. 10: the CCIR 601 luma weights ``(0.2989, 0.5870,
   0.1140)``.
2. :func:`sobel`, eq. 11: ``|Gy| + |Gx|`` over each pixel's 3x3 neighbourhood.
3. :func:`edge_mask`: the pixels whose Sobel value exceeds the threshold
   (0.5), fig. 19; :func:`edge_image` makes it a picture.
4. :func:`supersample`: new rays inside the selected pixels, by one of the
   patterns below, averaged with the pixel's own ray.

Patterns (:class:`AntiAliasing` names them; ``str(spec)`` is the text form
the CLI's ``--aa`` takes):

* ``uniform`` (§9.2, fig. 20): 8 rays on the pixel's border, at its corners
  and edge midpoints; with the pixel's own ray each weighs 1/9.
* ``jittered:N`` (§9.3, fig. 21): the pixel cut into a ``rows x cols`` grid
  of ``N`` cells, one ray at a random point of each cell, each weighing
  ``1 / (N + 1)`` with the pixel's own ray. The grid is ``cols`` = the
  smallest divisor of ``N`` that is at least ``sqrt(N)``, so ``16`` is 4x4,
  ``64`` 8x8, and the two non-square counts of the report are ``2`` = two
  cells side by side (1 row, 2 columns) and ``8`` = 2 rows of 4 columns.
  With more columns than rows the cells are narrower than tall, which pins
  down the position of the box's many vertical edges best.
* ``adaptive:D`` (the method §9.4 describes but the report did not build):
  rays at the pixel's corners; a cell whose corner intensities differ by more
  than ``contrast`` is cut into 4 and each quarter is treated the same way,
  down to ``D`` levels. A cell's value is the mean of its corners, or of its
  quarters' values if it was cut. Points are on a ``(2^D + 1)^2`` lattice per
  pixel, so a corner shared by neighbouring cells is traced once; the
  pixel's own ray is the lattice centre and joins the first decision. At
  most ``(2^D + 1)^2 - 1`` new rays per pixel: 8 for D = 1 (the uniform
  points), 24 for D = 2, 80 for D = 3, 288 for D = 4.
* a ``:all`` suffix (``jittered:1024:all``) skips the edge mask and
  supersamples every pixel (the reference the benchmark compares against).

Which intensities the threshold applies to. Eq. 10 speaks of a 0..255
grayscale but §9.1 thresholds eq. 11 at 0.5. On a 0..255 scale a 0.5
threshold selects any change at all (one 8-bit step across a vertical edge
gives a Sobel value of 4, and smooth shading changes by about a step per
pixel), so most of a lit frame would count as edges and anti-aliasing would
cost several full frames, against §9.1's reason for the mask. jaxrt reads
the threshold on intensities in ``[0, 1]``: the linear frame (what the
renderer stores, as the report's matrix does) clipped to ``[0, 1]`` (what
its screen shows). A step of ``h`` across a straight edge gives ``4 h``, so
0.5 selects steps brighter than 1/8 of full scale.

Work on the selected pixels is bounded: the flat indices of the selected
pixels are listed in front of a frame-sized array (:func:`compact`, a
``jnp.nonzero`` with a static size), and a loop takes them in batches of a static size (``P``
pixels, about :data:`BATCH_RAYS` rays), as many batches as there are selected
pixels; the rest of the frame is never traced again and no selected pixel is
dropped, whatever their number. Random positions come from the counter hash
of :mod:`jaxrt.sampling` keyed by ``(seed, pixel, sample)``, so the image
does not depend on the batch size, the chunk size or the device count.

This module does not trace rays itself: :func:`supersample` takes a
``trace(px, py, pixel, sample) -> (N, 3)`` function (``jaxrt.render``
passes :func:`jaxrt.render.render_points`), so it sits below the renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import sampling
from ._compact import compact
from ._types import Array, Image
from .scene import SceneError

#: Eq. 10: CCIR 601 luma weights of R, G, B.
CCIR_601 = (0.2989, 0.5870, 0.1140)
#: §9.1's Sobel threshold, on intensities in [0, 1] (see the module docstring).
EDGE_THRESHOLD = 0.5
#: Adaptive sampling: corner intensities differing by more than this cut a cell.
#: 1/16 of full scale, half the smallest step the Sobel threshold selects.
ADAPTIVE_CONTRAST = 1.0 / 16.0
SCHEMES = ("none", "uniform", "jittered", "adaptive")
MAX_JITTERED = 4096
MAX_DEPTH = 4
#: The most rays one supersampling batch traces. The last batch of a pass is
#: partly padding, and a batch's cost hardly depends on its size (65536 edge
#: rays of fig. 17 took 47 ms in batches of 4096 and 49 ms in one batch), so
#: small batches waste less.
BATCH_RAYS = 4096

#: ``trace(px, py, pixel, sample) -> (N, 3)``: colours of camera rays through
#: continuous image positions ``px, py (N,)`` of pixels ``pixel (N,)``, with
#: random streams keyed by ``sample (N,)`` (see :func:`jaxrt.render.render_points`).
Tracer = Callable[[Array, Array, Array, Array], Array]


# --------------------------------------------------------------------------
# The scheme, a static setting
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class AntiAliasing:
    """Which anti-aliasing to apply: static and hashable (a :class:`jaxrt.Settings` field).

    Attributes:
      scheme: ``"none"``, ``"uniform"``, ``"jittered"`` or ``"adaptive"``.
      samples: jittered: rays per pixel ``N`` (the cells of the grid).
      depth: adaptive: the largest number of subdivisions ``D``.
      edges_only: supersample only the pixels of :func:`edge_mask`
        (``False``: every pixel, the ``:all`` suffix).
      threshold: the Sobel threshold of eq. 11 on ``[0, 1]`` intensities.
      contrast: adaptive: the corner-intensity difference that cuts a cell.
    """

    scheme: str = "none"
    samples: int = 0
    depth: int = 0
    edges_only: bool = True
    threshold: float = EDGE_THRESHOLD
    contrast: float = ADAPTIVE_CONTRAST

    def __post_init__(self):
        if self.scheme not in SCHEMES:
            raise SceneError(f"aa: unknown scheme {self.scheme!r}; {_AA_HELP}")
        ok = lambda v, lo, hi: not isinstance(v, bool) and isinstance(v, int) and lo <= v <= hi  # noqa: E731
        if self.scheme == "jittered" and not ok(self.samples, 1, MAX_JITTERED):
            raise SceneError(f"aa: jittered needs 1..{MAX_JITTERED} samples, got {self.samples!r}; e.g. jittered:16")
        if self.scheme == "adaptive" and not ok(self.depth, 1, MAX_DEPTH):
            raise SceneError(f"aa: adaptive needs a depth of 1..{MAX_DEPTH}, got {self.depth!r}; e.g. adaptive:3")
        for name in ("threshold", "contrast"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < math.inf:
                raise SceneError(f"aa: {name} {v!r} is not a non-negative number")

    @property
    def enabled(self) -> bool:
        """Whether any supersampling happens (``scheme != "none"``)."""
        return self.scheme != "none"

    @property
    def rays_per_pixel(self) -> int:
        """New rays per supersampled pixel (adaptive: the most it can trace)."""
        if self.scheme == "uniform":
            return 8
        if self.scheme == "jittered":
            return self.samples
        if self.scheme == "adaptive":
            return (2**self.depth + 1) ** 2 - 1
        return 0

    def __str__(self) -> str:
        text = {"jittered": f"jittered:{self.samples}", "adaptive": f"adaptive:{self.depth}"}.get(self.scheme, self.scheme)
        return text + ("" if self.edges_only or not self.enabled else ":all")


_AA_HELP = "use none, uniform, jittered:N (N rays per pixel, e.g. jittered:16) or adaptive:D (D levels, e.g. adaptive:3)"


def parse_aa(spec) -> AntiAliasing:
    """``"none" | "uniform" | "jittered:N" | "adaptive:D"`` (optionally ``":all"``) -> :class:`AntiAliasing`.

    An :class:`AntiAliasing` passes through; ``None`` is ``"none"``. Raises
    :class:`SceneError` naming the ``aa`` field.
    """
    if isinstance(spec, AntiAliasing):
        return spec
    if spec is None:
        return AntiAliasing()
    if not isinstance(spec, str):
        raise SceneError(f"aa: {spec!r} is not an anti-aliasing scheme; {_AA_HELP}")
    parts = spec.strip().lower().split(":")
    edges_only = True
    if len(parts) > 1 and parts[-1] == "all":
        parts, edges_only = parts[:-1], False
    scheme, args = parts[0], parts[1:]
    if scheme not in SCHEMES:
        raise SceneError(f"aa: unknown scheme {scheme!r}; {_AA_HELP}")
    wants = {"none": 0, "uniform": 0, "jittered": 1, "adaptive": 1}[scheme]
    if len(args) != wants or (scheme == "none" and not edges_only):
        raise SceneError(f"aa: {spec!r} is not an anti-aliasing scheme; {_AA_HELP}")
    number = 0
    if wants:
        try:
            number = int(args[0])
        except ValueError:
            raise SceneError(f"aa: {args[0]!r} in {spec!r} is not a whole number; {_AA_HELP}") from None
    if scheme == "jittered":
        return AntiAliasing("jittered", samples=number, edges_only=edges_only)
    if scheme == "adaptive":
        return AntiAliasing("adaptive", depth=number, edges_only=edges_only)
    return AntiAliasing(scheme, edges_only=edges_only)


# --------------------------------------------------------------------------
# Edge detection (§9.1)
# --------------------------------------------------------------------------


def grayscale(image: Array) -> Array:
    """Eq. 10: intensity ``I = rho . (0.2989, 0.5870, 0.1140)`` of RGB ``(..., 3)`` -> ``(...)``.

    The weights are CCIR 601's; the values keep the image's scale (pass
    values in ``[0, 1]`` for the threshold of :func:`edge_mask`).
    """
    w = jnp.asarray(CCIR_601, jnp.float32)
    image = jnp.asarray(image, jnp.float32)
    return image[..., 0] * w[0] + image[..., 1] * w[1] + image[..., 2] * w[2]


def sobel(intensity: Array) -> Array:
    """Eq. 11: ``|(p1 + 2 p2 + p3) - (p7 + 2 p8 + p9)| + |(p3 + 2 p6 + p9) - (p1 + 2 p4 + p7)|``.

    ``intensity (..., H, W)``; ``p1`` is above left of the pixel, ``p5`` the
    pixel, ``p9`` below right. Borders: the image is extended by repeating its
    outermost rows and columns, so an edge is found where the picture has one
    and never along the frame itself (scikit-image's default ``mode="reflect"``
    does the same for a 3x3 kernel). scikit-image's ``sobel(axis=k)`` divides
    each term by 4 (its smoothing weights sum to 1): eq. 11 is
    ``4 (|sobel(I, axis=0)| + |sobel(I, axis=1)|)``.
    """
    I = jnp.asarray(intensity, jnp.float32)
    H, W = I.shape[-2:]
    pad = [(0, 0)] * (I.ndim - 2) + [(1, 1), (1, 1)]
    p = jnp.pad(I, pad, mode="edge")
    at = lambda dy, dx: p[..., 1 + dy : 1 + dy + H, 1 + dx : 1 + dx + W]  # noqa: E731
    p1, p2, p3 = at(-1, -1), at(-1, 0), at(-1, 1)
    p4, p6 = at(0, -1), at(0, 1)
    p7, p8, p9 = at(1, -1), at(1, 0), at(1, 1)
    gy = (p1 + 2 * p2 + p3) - (p7 + 2 * p8 + p9)
    gx = (p3 + 2 * p6 + p9) - (p1 + 2 * p4 + p7)
    return jnp.abs(gy) + jnp.abs(gx)


def display_intensity(image: Array) -> Array:
    """Eq. 10 of the linear image clipped to ``[0, 1]`` (what the screen shows)."""
    return grayscale(jnp.clip(image, 0.0, 1.0))


def edge_mask(image: Image, threshold: float = EDGE_THRESHOLD) -> Array:
    """§9.1: ``(H, W)`` bool, True where eq. 11 of eq. 10 exceeds ``threshold`` (fig. 19).

    ``image (H, W, 3)`` is a linear render; intensities are taken in
    ``[0, 1]`` (:func:`display_intensity`), so 0.5 is the report's threshold.
    """
    return sobel(display_intensity(image)) > threshold


def edge_image(mask: Array) -> Image:
    """A mask as a picture: selected pixels white, the rest black, ``(H, W, 3)`` float32 (fig. 19)."""
    return jnp.repeat(jnp.asarray(mask, jnp.float32)[..., None], 3, axis=-1)


# --------------------------------------------------------------------------
# Sample patterns (offsets inside a pixel, in [0, 1]^2; (0, 0) its top left)
# --------------------------------------------------------------------------


def uniform_offsets() -> tuple[np.ndarray, np.ndarray]:
    """§9.2, fig. 20: the 8 border points (corners and edge midpoints), ``(8,)`` each, row by row."""
    pts = [(x, y) for y in (0.0, 0.5, 1.0) for x in (0.0, 0.5, 1.0) if (x, y) != (0.5, 0.5)]
    ox, oy = zip(*pts)
    return np.asarray(ox, np.float32), np.asarray(oy, np.float32)


def grid_shape(n: int) -> tuple[int, int]:
    """``(rows, cols)`` of the jittered grid for ``n`` samples: ``cols`` the smallest divisor >= sqrt(n).

    16 -> (4, 4), 64 -> (8, 8), 2 -> (1, 2), 8 -> (2, 4), 32 -> (4, 8).
    """
    cols = next(c for c in range(1, n + 1) if n % c == 0 and c * c >= n)
    return n // cols, cols


def jittered_offsets(n: int, seed, pixel: Array) -> tuple[Array, Array]:
    """§9.3, fig. 21: one random point in each cell of the ``rows x cols`` grid, ``(P, n)`` each.

    Sample ``k`` lies in row ``k // cols``, column ``k % cols``; its position
    comes from :func:`jaxrt.sampling.uniform_pair` with ``sample = k + 1`` (sample
    0 is the pixel's own ray), so it depends only
    on ``(seed, pixel, k)``. Each offset is kept inside its float32 cell
    ``[c / cols, (c + 1) / cols)`` (rounding ``(c + u) / cols`` could land on
    the next cell's edge).
    """
    return jittered_offset(n, seed, jnp.asarray(pixel)[..., None], jnp.arange(n, dtype=jnp.int32))


def jittered_offset(n: int, seed, pixel: Array, k) -> tuple[Array, Array]:
    """Sample ``k`` (an int32 array broadcasting with ``pixel``) of :func:`jittered_offsets`."""
    rows, cols = grid_shape(n)
    ux, uy = sampling.uniform_pair(seed, pixel, k + 1)

    def axis(cell, u, count):
        cell = cell.astype(jnp.float32)
        below = jnp.nextafter((cell + 1) / count, jnp.float32(0))  # last float32 inside the cell
        # A multiply, not a division, per sample: the clip keeps the rounding in the cell.
        return jnp.clip((cell + u) * jnp.float32(1.0 / count), cell / count, below)

    return axis(k % cols, ux, cols), axis(k // cols, uy, rows)


def sample_offset(spec: AntiAliasing, seed, pixel: Array, k) -> tuple[Array, Array]:
    """Offset in the pixel of new ray ``k`` (traced; broadcast with ``pixel``) of uniform or jittered ``spec``."""
    if spec.scheme == "uniform":
        shape = jnp.broadcast_shapes(jnp.shape(pixel), jnp.shape(k))
        ox, oy = (jnp.asarray(o)[k] for o in uniform_offsets())
        return jnp.broadcast_to(ox, shape), jnp.broadcast_to(oy, shape)
    return jittered_offset(spec.samples, seed, pixel, k)


def supersample_dense(spec: AntiAliasing, trace: Tracer, pixel: Array, own: Array, width: int, seed) -> Array:
    """:func:`supersample_pixels` for uniform and jittered, one pass over all of ``pixel`` per sample.

    For supersampling every pixel (``:all``): the ``n`` new rays of a pixel
    are traced in ``n`` passes, each over the whole batch ``pixel (P,)``
    (sample ``k`` of every pixel), so each pass is as large and as cheap as
    the frame's own. The rays are those of :func:`supersample_pixels`; only
    the order of the sum differs (float32 rounding).
    """
    x0, y0 = _pixel_corners(pixel, width)

    def one(k, total):
        ox, oy = sample_offset(spec, seed, pixel, k)
        colour = trace(x0 + ox, y0 + oy, pixel, jnp.broadcast_to(k + 1, pixel.shape))
        return total + (colour - own)

    total = jax.lax.fori_loop(0, spec.rays_per_pixel, one, jnp.zeros_like(own))
    return own + total / jnp.float32(spec.rays_per_pixel + 1)


# --------------------------------------------------------------------------
# Supersampling
# --------------------------------------------------------------------------


class Stats(NamedTuple):
    """What a supersampling pass did: pixels selected and new rays traced (int32 scalars)."""

    pixels: Array
    rays: Array


def batch_rays(chunk_size: int) -> int:
    """Rays traced together by the supersampling pass: ``chunk_size``, at most :data:`BATCH_RAYS`."""
    return max(1, min(chunk_size, BATCH_RAYS))


def batch_pixels(spec: AntiAliasing, chunk_size: int) -> int:
    """Pixels per batch ``P``: :func:`batch_rays` new rays for uniform and jittered.

    Adaptive holds a lattice of ``(2^D + 1)^2`` points per pixel and traces
    only the points it needs, compacted into batches of :func:`batch_rays`
    rays; every level's last batch is partly padding, so it takes many pixels
    at a time (lattices of 64 ray batches' worth of points, 262144 points or
    4 MB by default), but not so many that the bookkeeping of a batch's
    padding pixels costs more than the padding rays saved.
    """
    if spec.scheme == "adaptive":
        return max(1, 64 * batch_rays(chunk_size) // (2**spec.depth + 1) ** 2)
    return max(1, batch_rays(chunk_size) // max(spec.rays_per_pixel, 1))


def _pixel_corners(pixel: Array, width: int) -> tuple[Array, Array]:
    """Top-left image position ``(x, y)`` of flat pixel ids, float32."""
    return (pixel % width).astype(jnp.float32), (pixel // width).astype(jnp.float32)


def _average(own: Array, samples: Array) -> Array:
    """``(own + sum(samples)) / (n + 1)`` written as ``own + sum(samples - own) / (n + 1)``.

    ``own (P, 3)``, ``samples (P, n, 3)``. The same number in exact arithmetic;
    written this way, a pixel whose samples all equal its own ray keeps its
    value bit for bit.
    """
    n = samples.shape[1]
    return own + jnp.sum(samples - own[:, None], axis=1) / jnp.float32(n + 1)


def supersample_pixels(
    spec: AntiAliasing, trace: Tracer, pixel: Array, own: Array, width: int, seed, chunk_size: int,
    valid: Array | None = None,
) -> tuple[Array, Array]:
    """New colours ``(P, 3)`` of pixels ``pixel (P,)`` whose own ray gave ``own (P, 3)``; and rays traced.

    Uniform and jittered trace ``P x n`` rays in one call; adaptive traces
    level by level, only the lattice points its decisions need. ``valid
    (P,)`` marks the pixels that count (a batch's padding does not): the ray
    count is theirs, and adaptive traces nothing for the others.
    """
    valid = jnp.ones(pixel.shape, bool) if valid is None else valid
    if spec.scheme == "adaptive":
        return _adaptive(spec, trace, pixel, own, width, chunk_size, valid)
    P = pixel.shape[0]
    n = spec.rays_per_pixel
    ox, oy = sample_offset(spec, seed, pixel[:, None], jnp.arange(n, dtype=jnp.int32))
    x0, y0 = _pixel_corners(pixel, width)
    px, py = x0[:, None] + ox, y0[:, None] + oy
    sample = jnp.broadcast_to(jnp.arange(1, n + 1, dtype=jnp.int32), (P, n))
    colours = trace(px.reshape(-1), py.reshape(-1), jnp.repeat(pixel, n), sample.reshape(-1))
    return _average(own, colours.reshape(P, n, 3)), jnp.sum(valid, dtype=jnp.int32) * n


class _Level(NamedTuple):
    """Static index tables (NumPy) of one step of adaptive sampling on a ``(2^D + 1)^2`` lattice.

    Lattice point ``(i, j)``, flat ``f = i N + j``, is at offset ``(j, i) / 2^D``
    in the pixel. Step ``t`` traces the points that the cells cut at step
    ``t - 1`` add (step 0: the 4 corners, which the pixel itself adds), then
    decides which of the ``4^t`` cells of level ``t`` to cut. Cells are
    indexed row by row; index ``C`` of a cut array is a padding cell that is
    never cut.
    """

    points: np.ndarray  # (K,) flat lattice ids of the points new at this step
    owners: np.ndarray  # (K, 2): the cells of step t - 1 that add each point (a midpoint has two)
    corners: np.ndarray  # (4^t, 4): each cell's corners (empty at t = D)
    parent: np.ndarray  # (4^t,): the cell of level t - 1 that holds it


def _levels(D: int) -> list[_Level]:
    N, C = 2**D + 1, 4 ** (D - 1)
    f = lambda i, j: i * N + j  # noqa: E731
    centre = f(N // 2, N // 2)  # the pixel's own ray: known before step 0
    added = [{f(0, 0): [0], f(0, N - 1): [0], f(N - 1, 0): [0], f(N - 1, N - 1): [0]}]
    cells = []
    for level in range(D + 1):
        s, h, n = 2 ** max(D - level, 0), 2 ** max(D - level - 1, 0), 2**level
        corners, parent, new = [], [], {}
        if level < D:
            for a in range(n):
                for b in range(n):
                    c, i, j = a * n + b, a * s, b * s
                    corners.append((f(i, j), f(i, j + s), f(i + s, j), f(i + s, j + s)))
                    parent.append((a // 2) * (n // 2) + b // 2 if level else 0)
                    for point in (f(i + h, j + h), f(i, j + h), f(i + s, j + h), f(i + h, j), f(i + h, j + s)):
                        if point != centre:
                            new.setdefault(point, []).append(c)
        cells.append((np.asarray(corners, np.int32).reshape(-1, 4), np.asarray(parent, np.int32)))
        added.append(new)
    levels = []
    for t in range(D + 1):
        points = sorted(added[t])
        owners = np.full((len(points), 2), C, np.int32)
        for k, point in enumerate(points):
            owners[k, : len(added[t][point])] = added[t][point]
        levels.append(_Level(np.asarray(points, np.int32), owners, *cells[t]))
    return levels


def _adaptive(spec: AntiAliasing, trace: Tracer, pixel, own, width, chunk_size, valid):
    """Adaptive subdivision on a ``(2^D + 1)^2`` lattice per pixel (see the module docstring).

    A ``fori_loop`` over the ``D + 1`` steps with one call of ``trace``
    inside, so the tracer is compiled once whatever the depth; the
    bookkeeping of each step (which points to trace, which cells to cut) is a
    ``lax.switch`` branch with that step's own static shapes, so it costs
    in proportion to the points and cells of that level, not the lattice.
    """
    D = spec.depth
    N, C = 2**D + 1, 4 ** (D - 1)
    levels = _levels(D)
    P = pixel.shape[0]
    x0, y0 = _pixel_corners(pixel, width)
    own_intensity = display_intensity(own)
    total = P * N * N  # flat lattice entries; `total` marks "no point"
    R = min(batch_rays(chunk_size), P * max(len(lv.points) for lv in levels))
    Q = max(P * len(lv.points) for lv in levels)
    Q += -Q % R  # the ray list of any step, padded to whole batches

    def to_trace(level: _Level):
        def branch(cut):  # cut (P, C + 1) of the previous step -> flat lattice ids of the new points
            K = len(level.points)
            need = cut[:, level.owners[:, 0]] | cut[:, level.owners[:, 1]]  # (P, K)
            m = compact(need.reshape(-1), Q)
            p, k = m // K, m % K
            ids = jnp.where(m < P * K, p * (N * N) + jnp.asarray(level.points)[jnp.minimum(k, K - 1)], total)
            return ids, jnp.sum(need, dtype=jnp.int32)

        return branch

    def to_cut(level: _Level, first: bool):
        def branch(intensity, cut):  # which cells of this level to cut: (P, C + 1)
            if not len(level.corners):
                return jnp.zeros_like(cut)
            g = intensity.reshape(P, N * N)[:, level.corners]  # (P, 4^t, 4)
            hi, lo = g.max(-1), g.min(-1)
            if first:  # the pixel's own ray is free: it joins the first decision
                hi, lo = jnp.maximum(hi, own_intensity[:, None]), jnp.minimum(lo, own_intensity[:, None])
            new = cut[:, level.parent] & (hi - lo > spec.contrast)
            return jnp.pad(new, ((0, 0), (0, C + 1 - new.shape[1])))

        return branch

    trace_branches = [to_trace(lv) for lv in levels]
    cut_branches = [to_cut(lv, t == 0) for t, lv in enumerate(levels)]

    def step(t, state):
        value, intensity, cut, cuts, rays = state
        ids, count = jax.lax.switch(t, trace_branches, cut)

        def batch(k, state):
            value, intensity = state
            idx = jax.lax.dynamic_slice_in_dim(ids, k * R, R)
            q = jnp.minimum(idx, total - 1)
            p, point = q // (N * N), q % (N * N)
            i, j = (point // N).astype(jnp.float32), (point % N).astype(jnp.float32)
            colour = trace(x0[p] + j / (N - 1), y0[p] + i / (N - 1), pixel[p], 1 + point)
            idx = jnp.where(idx < total, idx, total)  # padding: out of range, dropped by the scatters
            # Colours are held as differences from the pixel's own ray, so a
            # pixel whose points all agree with it keeps its value exactly.
            value = value.at[idx].set(colour - own[p], mode="drop")
            intensity = intensity.at[idx].set(display_intensity(colour), mode="drop")
            return value, intensity

        value, intensity = jax.lax.fori_loop(0, (count + R - 1) // R, batch, (value, intensity))
        cut = jax.lax.switch(t, cut_branches, intensity, cut)
        return value, intensity, cut, cuts.at[t].set(cut), rays + count

    centre = (N // 2) * N + N // 2
    value = jnp.zeros((total, 3), jnp.float32)
    intensity = jnp.zeros((P, N * N), jnp.float32).at[:, centre].set(own_intensity).reshape(-1)
    start = jnp.zeros((P, C + 1), bool).at[:, 0].set(valid)  # step 0: the pixel "cuts" itself
    cuts = jnp.zeros((D + 1, P, C + 1), bool)
    value, _, _, cuts, rays = jax.lax.fori_loop(0, D + 1, step, (value, intensity, start, cuts, jnp.int32(0)))

    # A cell's value: the mean of its quarters if it was cut, else of its corners.
    value = value.reshape(P, N, N, 3)

    def corner_mean(v):  # (P, m+1, m+1, 3) -> (P, m, m, 3)
        return (v[:, :-1, :-1] + v[:, :-1, 1:] + v[:, 1:, :-1] + v[:, 1:, 1:]) * 0.25

    cell = corner_mean(value)  # the finest cells
    for level in reversed(range(D)):
        s, n = 2 ** (D - level), 2**level
        q = cell.reshape(P, n, 2, n, 2, 3)
        quarters = (q[:, :, 0, :, 0] + q[:, :, 0, :, 1] + q[:, :, 1, :, 0] + q[:, :, 1, :, 1]) * 0.25
        was_cut = cuts[level, :, : n * n].reshape(P, n, n, 1)
        cell = jnp.where(was_cut, quarters, corner_mean(value[:, ::s, ::s]))
    return own + cell[:, 0, 0], rays


def select_pixels(image: Image, spec: AntiAliasing) -> Array:
    """The ``(H, W)`` bool mask of pixels ``spec`` supersamples: :func:`edge_mask`, or all."""
    if spec.edges_only:
        return edge_mask(image, spec.threshold)
    return jnp.ones(image.shape[:2], bool)


def supersample(
    image: Image, spec: AntiAliasing, trace: Tracer, seed=0, *, chunk_size: int = 1 << 16,
    mask: Array | None = None, return_stats: bool = False,
):
    """Anti-alias a rendered frame ``image (H, W, 3)``: new rays in the selected pixels only.

    ``mask (H, W)`` defaults to :func:`select_pixels`. The selected pixels'
    flat ids are put first in a frame-sized list (a static size, one int32
    per pixel); a ``fori_loop`` runs over as many batches of
    :func:`batch_pixels` ids as there are selected pixels, so the work is the
    selected pixels' (rounded up to one batch), never a full frame, and no
    pixel is dropped however many are selected. Returns the new image, and
    :class:`Stats` with ``return_stats``.
    """
    H, W = image.shape[:2]
    n = H * W
    flat = image.reshape(n, 3)
    if not spec.enabled:
        return (image, Stats(jnp.int32(0), jnp.int32(0))) if return_stats else image
    mask = select_pixels(image, spec) if mask is None else mask
    P = min(batch_pixels(spec, chunk_size), n)
    order = compact(mask.reshape(-1), n + -n % P)  # padded to whole batches
    count = jnp.sum(mask, dtype=jnp.int32)

    def batch(k, state):
        out, rays = state
        ids = jax.lax.dynamic_slice_in_dim(order, k * P, P)
        pixel = jnp.minimum(ids, n - 1)  # padding repeats the last pixel; its result is dropped
        colour, traced = supersample_pixels(spec, trace, pixel, flat[pixel], W, seed, chunk_size, ids < n)
        return out.at[ids].set(colour, mode="drop"), rays + traced

    out, rays = jax.lax.fori_loop(0, (count + P - 1) // P, batch, (flat, jnp.int32(0)))
    out = out.reshape(H, W, 3)
    return (out, Stats(count, rays)) if return_stats else out
