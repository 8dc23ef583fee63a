"""Progressive rendering: passes of samples averaged into a running mean (Monte Carlo integrators).

:func:`render_pass` renders pass ``k``: ``settings.spp`` samples per pixel,
numbered ``k * spp .. (k + 1) * spp - 1`` (so passes never repeat a sample,
and a low-discrepancy sampler continues its sequence). :func:`progressive`
yields the running mean after each pass, stopping at a sample count, a time
budget, or when the caller stops iterating (Ctrl-C between passes keeps the
last mean). ``jaxrt render --integrator path --spp N --time S`` uses it.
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
                seconds: float | None = None, callback: Callable[[Progress], None] | None = None
                ) -> Iterator[Progress]:
    """Render passes of ``settings.spp`` samples per pixel, yielding the running mean after each.

    Stops after ``spp`` samples per pixel (rounded up to whole passes), or
    once ``seconds`` have passed (the pass running then is finished), or when
    the caller stops; with neither bound it runs until stopped. ``callback``,
    if given, is called with each :class:`Progress` too. The mean of passes
    ``0..k`` is the same image, up to float32 rounding, as one render of
    ``(k + 1) spp`` samples.
    """
    for name, v in (("spp", spp), ("seconds", seconds)):
        if v is not None and (isinstance(v, bool) or not v > 0 or not math.isfinite(v)):
            raise SceneError(f"{name}: {v!r} is not a positive number; use e.g. {name}=64")
    passes = None if spp is None else -(-int(spp) // settings.spp)
    seed = seed_word(seed)
    start = time.perf_counter()
    total, k = None, 0
    while passes is None or k < passes:
        image = np.asarray(_pass_jit(scene, camera, settings, seed, np.uint32(k)), np.float64)
        total = image if total is None else total + image
        k += 1
        state = Progress((total / k).astype(np.float32), k * settings.spp, k, time.perf_counter() - start)
        if callback is not None:
            callback(state)
        yield state
        if seconds is not None and state.seconds >= seconds:
            return
