"""Small vector helpers on ``(..., 3)`` arrays.

Everything here broadcasts over leading axes, so the same helper serves one
ray inside a ``vmap`` and a whole batch of rays.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._types import Scalar, Vec3


def dot(a: Vec3, b: Vec3) -> Scalar:
    """Dot product over the last axis."""
    return jnp.sum(a * b, axis=-1)


def cross(a: Vec3, b: Vec3) -> Vec3:
    """Cross product over the last axis."""
    return jnp.cross(a, b)


def norm(a: Vec3) -> Scalar:
    """Euclidean length over the last axis."""
    return jnp.sqrt(dot(a, a))


def normalize(a: Vec3) -> Vec3:
    """``a / |a|``; the zero vector stays zero instead of becoming NaN."""
    n = norm(a)[..., None]
    return a / jnp.where(n > 0, n, 1.0)


def face_forward(n: Vec3, d: Vec3) -> Vec3:
    """Flip normal ``n`` so that it faces against direction ``d``.

    The report's shading uses normals that face the incoming ray; a surface
    seen from behind is lit like its front.
    """
    return jnp.where((dot(n, d) > 0)[..., None], -n, n)


def max_abs(a: Vec3) -> Scalar:
    """Largest absolute component over the last axis (an ``L_inf`` norm)."""
    return jnp.max(jnp.abs(a), axis=-1)
