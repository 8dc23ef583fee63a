"""Spheres (report §5): the stable ray/sphere test, arranged for batches.

The one-ray version is :func:`jaxrt.geometry.intersect_sphere`.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._types import Array
from . import Rays

def sphere_table(spheres, origin: Array | None) -> Array:
    """``(S, 4)`` per-sphere numbers for the batched test: centre (or ``origin - centre`` when
    all rays share ``origin``) and the squared radius."""
    c, rad = spheres.center, spheres.radius[:, None]
    # With a shared origin the table holds o - c instead of c.
    return jnp.concatenate([c if origin is None else origin - c, rad * rad], axis=-1)


def sphere_test(row, r: Rays, shared: bool):
    """:func:`jaxrt.geometry.intersect_sphere`'s numbers, arranged to fuse.

    The same stable form: the discriminant from the centre's distance to the
    ray's line (no cancellation for far origins), ``c`` from the same rounded
    ``h``, roots as ``c / q`` and ``q / a``. Two changes of arrangement, both
    because XLA:CPU splits a division or square root with several users into
    a fusion of its own (a stored array and one more pass over the rays, per
    sphere): ``1 / a`` comes precomputed per ray (``r.inv_dd``), so ``b / a``
    and ``q / a`` are products; and the nearest positive root is chosen from
    the signs of ``b`` and ``c`` rather than by comparing both roots, so
    ``c / q`` has one user. With ``q = -(b + sign(b) sqrt(disc))``, ``b < 0``
    (centre ahead) makes ``c / q`` the near root and ``q / a`` the far one,
    ``b >= 0`` the reverse; the near root is positive only when ``c > 0``
    (origin outside). So: ``q / a`` if ``b < 0`` and ``c <= 0``, else ``c / q``
    (negative or zero when the sphere is behind: the caller's ``t > 0``
    drops it). Returns ``(t, disc >= 0)``.
    """
    if shared:
        ocx, ocy, ocz = row[0], row[1], row[2]
    else:
        ocx, ocy, ocz = r.ox - row[0], r.oy - row[1], r.oz - row[2]
    r2 = row[3]
    b = ocx * r.dx + ocy * r.dy + ocz * r.dz
    k = b * r.inv_dd
    px, py, pz = ocx - k * r.dx, ocy - k * r.dy, ocz - k * r.dz
    h = r2 - (px * px + py * py + pz * pz)
    c = b * k - h
    a = r.dx * r.dx + r.dy * r.dy + r.dz * r.dz
    q = -(b + jnp.where(b >= 0, 1.0, -1.0) * jnp.sqrt(jnp.maximum(a * h, 0.0)))  # sqrt(disc)
    far_ahead = (b < 0) & (c <= 0)  # inside, or on, the sphere with its centre ahead
    t = jnp.where(far_ahead, q * r.inv_dd, c / jnp.where(q == 0, 1.0, q))
    return t, h >= 0
