"""Progressive rendering: passes of samples averaged into a running mean (Monte Carlo integrators).

:func:`render_pass` renders pass ``k``: ``settings.spp`` samples per pixel,
numbered ``k * spp .. (k + 1) * spp - 1`` (so passes never repeat a sample,
and a low-discrepancy sampler continues its sequence). :func:`progressive`
yields the running mean after each pass, stopping at a sample count, a time
budget, or when the caller stops iterating (Ctrl-C between passes keeps the
last mean). ``jaxrt render --integrator path --spp N --time S`` uses it.

The photon mapper (``integrator="photon"``) is progressive by nature: each
of its passes is one camera sample per pixel and a photon pass, and its
estimate after ``k`` passes is not a mean of images but a function of the
per-pixel state (:func:`jaxrt.integrators.photon.passes`). :func:`progressive`
runs those passes the same way, with the same bounds: ``spp`` counts passes
(``jaxrt render --integrator photon --photon-passes N --time S``).
"""

from __future__ import annotations

import math
import time
from typing import Callable, Iterator, NamedTuple

import jax
import numpy as np

from .camera import Camera, pixel_centres
from .render import chunked, render_points
from .sampling import seed_word
from .scene import Scene, SceneError
from .settings import Settings


def render_pass(scene: Scene, camera: Camera, settings: Settings, seed, index) -> jax.Array:
    """Pass ``index`` (traced): ``(H, W, 3)``, the mean of samples ``index * spp ..`` of each pixel."""
    n = camera.width * camera.height

    def colours(ids):
        px, py = pixel_centres(ids, camera.width)
        return render_points(scene, camera, settings, px, py, ids, seed, index, in_pixel=True)

    return chunked(colours, n, settings.chunk_size).reshape(camera.height, camera.width, 3)


_pass_jit = jax.jit(render_pass, static_argnames="settings")


class Progress(NamedTuple):
    """The state after a pass: ``image`` the running mean ``(H, W, 3)`` (float32 NumPy),
    ``samples`` per pixel so far, ``passes`` done, ``seconds`` since the start."""

    image: np.ndarray
    samples: int
    passes: int
    seconds: float


def progressive(scene: Scene, camera: Camera, settings: Settings, seed=0, *, spp: int | None = None,
                seconds: float | None = None, callback: Callable[[Progress], None] | None = None,
                mesh=None) -> Iterator[Progress]:
    """Render passes of ``settings.spp`` samples per pixel, yielding the running mean after each.

    Stops after ``spp`` samples per pixel (rounded up to whole passes), or
    once ``seconds`` have passed (the pass running then is finished), or when
    the caller stops; with neither bound it runs until stopped. ``callback``,
    if given, is called with each :class:`Progress` too. The mean of passes
    ``0..k`` is the same image, up to float32 rounding, as one render of
    ``(k + 1) spp`` samples.

    With ``settings.integrator == "photon"`` a pass is the photon mapper's
    (one camera sample per pixel and ``settings.photons`` photons), ``spp``
    counts passes and each image is the estimate so far; ``mesh`` (a
    :func:`jaxrt.parallel.make_mesh`) splits each of its passes over devices.
    """
    for name, v in (("spp", spp), ("seconds", seconds)):
        if v is not None and (isinstance(v, bool) or not v > 0 or not math.isfinite(v)):
            raise SceneError(f"{name}: {v!r} is not a positive number; use e.g. {name}=64")
    photon = settings.integrator == "photon"
    if mesh is not None and not photon:
        raise SceneError("mesh: progressive passes over devices are the photon mapper's only; "
                         "use jaxrt.render_tiles(devices=...) for the path tracer")
    per = 1 if photon else settings.spp
    passes = None if spp is None else -(-int(spp) // per)
    start = time.perf_counter()
    for k, image in enumerate(_photon_images(scene, camera, settings, seed, passes, mesh) if photon
                              else _means(scene, camera, settings, seed, passes), 1):
        state = Progress(image, k * per, k, time.perf_counter() - start)
        if callback is not None:
            callback(state)
        yield state
        if seconds is not None and state.seconds >= seconds:
            return


def _means(scene, camera, settings, seed, passes):
    """The running means of the path tracer's passes (float64 sums of float32 passes)."""
    seed = seed_word(seed)
    total, k = None, 0
    while passes is None or k < passes:
        image = np.asarray(_pass_jit(scene, camera, settings, seed, np.uint32(k)), np.float64)
        total = image if total is None else total + image
        k += 1
        yield (total / k).astype(np.float32)


def _photon_images(scene, camera, settings, seed, passes, mesh):
    """The photon mapper's estimates after each pass."""
    from .integrators import photon

    for _, image, _ in photon.passes(scene, camera, settings, seed, count=passes or 0, mesh=mesh):
        yield image
