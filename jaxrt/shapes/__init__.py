"""Primitive kinds: per-primitive tables and batched ray tests (report §1, §5, §6).

Each kind's module turns its table of the scene (``Triangles``, ``Spheres``)
into a ``(count, K)`` float32 table of the numbers its per-ray test needs,
once per primitive and outside the ray loop, and tests *all* rays of a
:class:`Rays` batch against one row. An acceleration structure
(:mod:`jaxrt.accel`) decides which rows meet which rays. The one-ray
versions of the same tests, written for reading, are in
:mod:`jaxrt.geometry`; tests hold the two together.
"""

from __future__ import annotations

from typing import NamedTuple

from .._types import Array
from ..vec import V3


class Rays(NamedTuple):
    """A batch of rays as structure of arrays: ``d`` three ``(N,)`` arrays; ``o`` three
    ``(N,)`` arrays or three scalars (shared by every ray: camera and shadow rays).

    ``inv_dd`` is ``1 / |d|^2``, computed once per ray before a sphere loop.
    A shared origin stays three scalars: XLA then folds it into the
    per-primitive constants instead of streaming three more arrays through
    every step.
    """

    ox: Array
    oy: Array
    oz: Array
    dx: Array
    dy: Array
    dz: Array
    inv_dd: Array | None = None

    @classmethod
    def of(cls, o: V3, d: V3) -> tuple["Rays", bool]:
        """``(rays, shared)`` from origins and directions as :class:`V3`."""
        return cls(o.x, o.y, o.z, d.x, d.y, d.z), o.x.ndim == 0

    @property
    def d(self) -> V3:
        """The directions as a :class:`V3`."""
        return V3(self.dx, self.dy, self.dz)


def row3(row: Array, k: int) -> V3:
    """Entries ``k, k + 1, k + 2`` of a table row as a :class:`V3` of scalars."""
    return V3(row[k], row[k + 1], row[k + 2])
