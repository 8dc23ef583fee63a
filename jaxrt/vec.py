"""The renderer's one vector layout: :class:`V3`, three component arrays.

Every vector the renderer computes with (ray origins and directions, hit
points, normals, colours) is a ``V3`` of three arrays of one shape, not an
``(N, 3)`` array. XLA:CPU compiles each fusion to a loop that computes every
output element on its own: on ``(N, 3)`` arrays a consumer of one component
recomputes its whole producer, and each reduction over the last axis starts a
fusion of its own (one more pass over memory). On components every number is
computed once and everything elementwise fuses into one pass
(``docs/performance.md`` has the measurements). So camera rays, surface
records, spawn offsets, optics, shading and materials are written once,
against this type, and both the fast and the reference intersector take it.

``V3`` is a ``NamedTuple`` (a pytree: ``jit``, ``vmap``, ``lax.map`` and
``jax.tree.map`` see three leaves) with elementwise arithmetic: ``a + b``,
``a - b``, ``-a``, ``s * a`` and ``a * s`` for a scalar or an array ``s`` of
the components' shape, ``a * b`` componentwise for two vectors. The one-ray
oracle :mod:`jaxrt.geometry` works on ``(3,)`` arrays on purpose: it is the
independent reference the renderer is tested against.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._types import Array


class V3(NamedTuple):
    """A batch of 3-vectors as three arrays of one shape (or three scalars)."""

    x: Array
    y: Array
    z: Array

    # Tuples add by concatenating and multiply by repeating: vectors do neither.
    def __add__(self, other: "V3") -> "V3":  # type: ignore[override]
        return V3(self.x + other.x, self.y + other.y, self.z + other.z)

    def __sub__(self, other: "V3") -> "V3":
        return V3(self.x - other.x, self.y - other.y, self.z - other.z)

    def __neg__(self) -> "V3":
        return V3(-self.x, -self.y, -self.z)

    def __mul__(self, s) -> "V3":  # type: ignore[override]
        if isinstance(s, V3):
            return V3(self.x * s.x, self.y * s.y, self.z * s.z)
        return V3(self.x * s, self.y * s, self.z * s)

    def __rmul__(self, s) -> "V3":  # type: ignore[override]
        return V3(s * self.x, s * self.y, s * self.z)

    @classmethod
    def of(cls, a) -> "V3":
        """From an ``(..., 3)`` array (or three numbers): the components of its last axis."""
        a = jnp.asarray(a)
        return cls(a[..., 0], a[..., 1], a[..., 2])

    def stack(self) -> Array:
        """The ``(..., 3)`` array (for output, and for code that wants rows).

        Written as three in-place updates of one buffer, not ``jnp.stack``: XLA:CPU
        fuses each component's whole computation into a concatenation and runs it
        unvectorised (the direct-light frame took 1.6x as long, same bits).
        """
        x, y, z = jnp.broadcast_arrays(self.x, self.y, self.z)
        out = jnp.zeros(x.shape + (3,), jnp.result_type(x, y, z))
        return out.at[..., 0].set(x).at[..., 1].set(y).at[..., 2].set(z)

    def map(self, f) -> "V3":
        """``f`` applied to each component."""
        return V3(f(self.x), f(self.y), f(self.z))


def as_v3(a) -> V3:
    """``a`` as a :class:`V3`: a ``V3`` as it is, an ``(..., 3)`` array by its last axis."""
    return a if isinstance(a, V3) else V3.of(a)


def dot(a: V3, b: V3) -> Array:
    """``a . b`` written out (one multiply and two fused multiply-adds per element)."""
    return a.x * b.x + a.y * b.y + a.z * b.z


def cross(a: V3, b: V3) -> V3:
    """``a x b``."""
    return V3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x)


def max_abs(a: V3) -> Array:
    """The largest ``|component|`` (an ``L_inf`` norm)."""
    return jnp.maximum(jnp.maximum(jnp.abs(a.x), jnp.abs(a.y)), jnp.abs(a.z))


def where(cond: Array, a: V3, b: V3) -> V3:
    """``a`` where ``cond``, else ``b``, per component."""
    return V3(jnp.where(cond, a.x, b.x), jnp.where(cond, a.y, b.y), jnp.where(cond, a.z, b.z))


def normalize(a: V3) -> V3:
    """``a / |a|`` with one ``rsqrt``; the zero vector stays zero instead of becoming NaN."""
    n2 = dot(a, a)
    return a * jnp.where(n2 > 0, jax.lax.rsqrt(jnp.where(n2 > 0, n2, 1.0)), 0.0)


def face_forward(n: V3, d: V3) -> V3:
    """``n`` flipped to face against direction ``d``: the report's shading normal, which
    lights a surface seen from behind like its front."""
    return where(dot(n, d) > 0, -n, n)
