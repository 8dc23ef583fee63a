"""Counter-based random numbers: one uniform per (seed, pixel, sample, depth, stream).

A number depends only on those integers, never on how pixels are batched,
chunked or split over devices, so the same seed gives the same image
everywhere. The hash is ``lowbias32`` (C. Wellons, "Hash Prospector", 2018;
bias 0.17 on its avalanche test), chained over the inputs; the notes in
``../shared/notes`` measured an integer hash 2.4x faster than threefry here.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._types import Array

#: Distinct streams so that two uses at the same depth are independent.
STREAM_BRANCH = 1
STREAM_LIGHT_X = 4
STREAM_LIGHT_Y = 5


class RandomContext(NamedTuple):
    """Which random numbers a shaded point uses: they depend on these only."""

    seed: Array
    pixel: Array  # (N,)
    sample: Array  # (N,) or scalar
    depth: Array  # scalar


def seed_word(seed) -> Array:
    """Any non-negative integer seed (or a traced integer array) as the ``uint32`` the hashes take.

    Seeds below ``2**32`` are used as they are (so images of earlier seeds do
    not change); larger Python integers are folded 32 bits at a time through
    :func:`lowbias32` on the host, so every seed a user types gives a
    well-mixed, distinct-in-practice word instead of an ``OverflowError``.
    """
    if isinstance(seed, (bool, float)) or (isinstance(seed, int) and seed < 0):
        raise ValueError(f"seed: {seed!r} is not a non-negative whole number; use e.g. seed=0")
    if isinstance(seed, int) and seed >= 1 << 32:
        import numpy as np

        def mix(x: int) -> int:
            x ^= x >> 16
            x = (x * 0x7FEB352D) & 0xFFFFFFFF
            x ^= x >> 15
            x = (x * 0x846CA68B) & 0xFFFFFFFF
            return x ^ (x >> 16)

        h = 0x9E3779B9
        while seed:
            h = mix(h ^ (seed & 0xFFFFFFFF))
            seed >>= 32
        return jnp.asarray(np.uint32(h))
    if hasattr(seed, "dtype") and jnp.issubdtype(seed.dtype, jnp.signedinteger) and not isinstance(seed, jax.core.Tracer):
        import numpy as np

        if np.any(np.asarray(seed) < 0):
            raise ValueError(f"seed: {seed!r} is negative; use a non-negative whole number")
    return jnp.asarray(seed, jnp.uint32) if not hasattr(seed, "dtype") or seed.dtype != jnp.uint32 else seed


def lowbias32(x: Array) -> Array:
    """A 32-bit integer mixing function with a low avalanche bias."""
    x = x.astype(jnp.uint32)
    x ^= x >> 16
    x *= jnp.uint32(0x7FEB352D)
    x ^= x >> 15
    x *= jnp.uint32(0x846CA68B)
    x ^= x >> 16
    return x


def hash_ints(*values) -> Array:
    """Hash a tuple of integer arrays (broadcast together) to ``uint32``."""
    h = jnp.uint32(0x9E3779B9)
    for v in values:
        h = lowbias32(h ^ jnp.asarray(v).astype(jnp.uint32))
    return h


def uniform(seed, pixel, sample=0, depth=0, stream=0) -> Array:
    """A float32 in ``[0, 1)`` from the top 24 bits of the hash (exactly representable)."""
    bits = hash_ints(seed, pixel, sample, depth, stream) >> 8
    return bits.astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))


def uniform_pair(seed, pixel, sample) -> tuple[Array, Array]:
    """Two float32 in ``[0, 1)`` with 16 random bits each, from one hash of ``(seed, pixel, sample)``.

    For positions inside a pixel (anti-aliasing), where 2**-16 of a pixel is
    far finer than anything an image shows. One hash instead of two chains of
    five: when ``sample`` is the only input that changes (a loop over a
    pixel's samples), XLA hoists the ``(seed, pixel)`` part out of the loop
    and each sample costs one :func:`lowbias32`. The default scene's 16-sample
    frame took 81.0 ms with two chains and 75.6 ms with this
    (``benchmarks/direct_light.py``, docs/performance.md).
    """
    h = hash_ints(seed, pixel, sample)
    # Both halves are < 2**16, so as int32 the same value (XLA:CPU converts
    # int32 to float natively, uint32 in several steps).
    lo = jax.lax.bitcast_convert_type(h & jnp.uint32(0xFFFF), jnp.int32)
    hi = jax.lax.bitcast_convert_type(h >> 16, jnp.int32)
    scale = jnp.float32(1.0 / (1 << 16))
    return lo.astype(jnp.float32) * scale, hi.astype(jnp.float32) * scale


def orthonormal_basis(n):
    """Two unit tangents ``(s, t)`` with ``(s, t, n)`` right-handed, for unit :class:`jaxrt.vec.V3` ``n``.

    The branchless construction of Duff et al., "Building an Orthonormal
    Basis, Revisited" (JCGT 2017): exact for every ``n`` including the poles.
    """
    from .vec import V3

    sign = jnp.where(n.z >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n.z)
    b = n.x * n.y * a
    s = V3(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x)
    t = V3(b, sign + n.y * n.y * a, -n.y)
    return s, t


def cosine_hemisphere(n, u1: Array, u2: Array):
    """A direction about unit normal ``n`` with density ``cos / pi`` (Malley's method):
    ``(direction, pdf)``, from uniforms ``u1, u2`` in ``[0, 1)``."""
    s, t = orthonormal_basis(n)
    r = jnp.sqrt(u1)
    phi = 2.0 * jnp.pi * u2
    x, y = r * jnp.cos(phi), r * jnp.sin(phi)
    z = jnp.sqrt(jnp.maximum(1.0 - u1, 0.0))
    return s * x + t * y + n * z, z / jnp.pi
