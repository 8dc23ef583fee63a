"""Batched ray queries over a scene: the one interface every kernel answers.

An intersector answers two questions for a batch of ``N`` rays:

* ``closest(scene, o, d) -> Hit`` with ``t (N,)`` and ``prim (N,)``;
* ``occluded(scene, o, d, t_max) -> (N,) bool`` (any hit before ``t_max``).

``d`` is ``(N, 3)``; ``o`` is ``(N, 3)`` or ``(3,)`` for rays sharing one
origin (camera rays), which lets a kernel fold the origin into constants.

``plain`` lifts the one-ray functions of :mod:`jaxrt.geometry` with ``vmap``:
short, obviously right, and the reference the fast kernels in
:mod:`jaxrt.accel` are tested against.
"""

from __future__ import annotations

import jax

from . import geometry
from ._types import Array


class PlainIntersector:
    """``vmap`` over rays of the per-ray reference functions."""

    name = "plain"

    def __init__(self, method: str = "moller-trumbore"):
        self.method = method

    def closest(self, scene, o: Array, d: Array) -> geometry.Hit:
        f = lambda a, b: geometry.closest_hit(scene, a, b, self.method)  # noqa: E731
        return jax.vmap(f, in_axes=(0 if o.ndim == 2 else None, 0))(o, d)

    def occluded(self, scene, o: Array, d: Array, t_max: Array) -> Array:
        f = lambda a, b, m: geometry.any_hit(scene, a, b, m, self.method)  # noqa: E731
        return jax.vmap(f, in_axes=(0 if o.ndim == 2 else None, 0, 0))(o, d, t_max)


def make_intersector(kernel: str, method: str):
    """The intersector named by ``Settings.kernel`` for triangle ``method``."""
    if kernel == "plain":
        return PlainIntersector(method)
    from . import accel  # the fast kernels, tested against the plain ones

    return accel.make(method)
