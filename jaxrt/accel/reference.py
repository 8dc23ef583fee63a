"""The reference intersector: the one-ray functions of :mod:`jaxrt.geometry`, lifted by ``vmap``.

Short, obviously right, and the oracle the brute-force kernel (and any
acceleration structure) is tested against. It takes the renderer's rays
(:class:`jaxrt.vec.V3`) and stacks them into the ``(N, 3)`` rows the one-ray
functions read; culling hints (``rows=``, ``viewer=``) are accepted and
ignored, as the protocol allows.
"""

from __future__ import annotations

import jax

from .. import geometry
from .._types import Array
from ..vec import V3, as_v3


class Reference:
    """``vmap`` over rays of the per-ray reference functions."""

    name = "plain"
    capabilities = frozenset({"closest", "occluded"})

    def __init__(self, method: str = "moller-trumbore"):
        if method not in geometry.TRIANGLE_METHODS:
            raise ValueError(f"method: unknown triangle method {method!r}; use one of "
                             f"{', '.join(geometry.TRIANGLE_METHODS)}")
        self.method = method

    @staticmethod
    def _rows(o: V3, d: V3):
        origin = as_v3(o).stack()
        return origin, as_v3(d).stack(), (0 if origin.ndim == 2 else None)

    def closest(self, scene, o: V3, d: V3, rows=None) -> geometry.Hit:
        """The closest hit: :func:`jaxrt.geometry.closest_hit` ``vmap``-ed over the rays."""
        origin, direction, axis = self._rows(o, d)
        f = lambda a, b: geometry.closest_hit(scene, a, b, self.method)  # noqa: E731
        return jax.vmap(f, in_axes=(axis, 0))(origin, direction)

    def occluded(self, scene, o: V3, d: V3, t_max: Array, viewer=None) -> Array:
        """Shadow segments: :func:`jaxrt.geometry.any_hit` ``vmap``-ed over the rays."""
        origin, direction, axis = self._rows(o, d)
        f = lambda a, b, m: geometry.any_hit(scene, a, b, m, self.method)  # noqa: E731
        return jax.vmap(f, in_axes=(axis, 0, 0))(origin, direction, t_max)
