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
        return jax.device_put(np.uint32(h))
    if hasattr(seed, "dtype") and jnp.issubdtype(seed.dtype, jnp.signedinteger) and not isinstance(seed, jax.core.Tracer):
        import numpy as np

        if np.any(np.asarray(seed) < 0):
            raise ValueError(f"seed: {seed!r} is negative; use a non-negative whole number")
    if isinstance(seed, int):  # on the host: jnp.asarray would compile (or load) a conversion program
        import numpy as np

        return jax.device_put(np.uint32(seed))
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


# --------------------------------------------------------------------------
# Samplers for Monte Carlo integrators: 2D points per (seed, pixel, sample, dimension)
# --------------------------------------------------------------------------

#: ``Settings.sampler`` names: independent hashed numbers, or Owen-scrambled Sobol points.
SAMPLERS = ("independent", "sobol")
#: Streams of :func:`sample_2d`'s independent numbers (distinct from the streams above).
_STREAM_2D = 8


def reverse_bits(x: Array) -> Array:
    """The 32 bits of ``uint32`` ``x`` in reverse order (five swap steps)."""
    x = x.astype(jnp.uint32)
    x = ((x >> 1) & jnp.uint32(0x55555555)) | ((x & jnp.uint32(0x55555555)) << 1)
    x = ((x >> 2) & jnp.uint32(0x33333333)) | ((x & jnp.uint32(0x33333333)) << 2)
    x = ((x >> 4) & jnp.uint32(0x0F0F0F0F)) | ((x & jnp.uint32(0x0F0F0F0F)) << 4)
    x = ((x >> 8) & jnp.uint32(0x00FF00FF)) | ((x & jnp.uint32(0x00FF00FF)) << 8)
    return (x >> 16) | (x << 16)


def _laine_karras(x: Array, seed: Array) -> Array:
    """Burley's improved Laine-Karras hash: a permutation of bit-reversed ``x`` in which each
    bit depends only on the bits below it (so, reversed back, a nested uniform scramble)."""
    x = x + seed
    x ^= x * jnp.uint32(0x6C50B47C)
    x ^= x * jnp.uint32(0xB82F1E52)
    x ^= x * jnp.uint32(0xC7AFE638)
    x ^= x * jnp.uint32(0x8D22F6E6)
    return x


def owen_scramble(x: Array, seed: Array) -> Array:
    """Nested uniform (Owen) scrambling of the 32-bit fraction ``x`` keyed by ``seed``
    (B. Burley, "Practical Hash-based Owen Scrambling", JCGT 2020)."""
    return reverse_bits(_laine_karras(reverse_bits(x), seed))


def sobol_2d(i: Array) -> tuple[Array, Array]:
    """The first two Sobol dimensions of index ``i`` as 32-bit fractions (``uint32``):
    the van der Corput radical inverse, and the sequence of direction numbers
    ``v_{k+1} = v_k ^ (v_k >> 1)`` (primitive polynomial ``x + 1``)."""
    i = i.astype(jnp.uint32)
    x = reverse_bits(i)
    y = jnp.zeros_like(i)
    v = jnp.uint32(1 << 31)
    for k in range(32):
        y = y ^ jnp.where((i >> k) & 1 == 1, v, jnp.uint32(0))
        v = v ^ (v >> 1)
    return x, y


def _unit(bits: Array) -> Array:
    """A ``uint32`` as a float32 in ``[0, 1)`` from its top 24 bits (exact)."""
    top = jax.lax.bitcast_convert_type((bits >> 8).astype(jnp.uint32), jnp.int32)
    return top.astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))


def sample_2d(sampler: str, seed, pixel, sample, dim) -> tuple[Array, Array]:
    """Two float32 in ``[0, 1)``: dimension pair ``dim`` of sample ``sample`` of ``pixel``.

    A pure function of ``(seed, pixel, sample, dim)``, so an image does not
    depend on chunks, tiles or devices. ``"independent"``: two hashed
    uniforms. ``"sobol"``: the 2D Sobol (0, 2)-sequence, its index shuffled
    and each coordinate Owen-scrambled per ``(seed, pixel, dim)`` (Burley
    2020): each pixel's first ``2^k`` samples of a pair are stratified in
    every elementary interval of area ``2^-k``, and pairs of different
    ``dim`` are decorrelated by their independent scrambles ("padding").
    """
    if sampler == "independent":
        return (uniform(seed, pixel, sample, dim, _STREAM_2D), uniform(seed, pixel, sample, dim, _STREAM_2D + 1))
    if sampler != "sobol":
        raise ValueError(f"sampler: unknown sampler {sampler!r}; use one of {', '.join(SAMPLERS)}")
    key = hash_ints(seed, pixel, dim)
    index = owen_scramble(jnp.asarray(sample).astype(jnp.uint32), lowbias32(key ^ jnp.uint32(0xA511E9B3)))
    x, y = sobol_2d(index)
    return (_unit(owen_scramble(x, lowbias32(key ^ jnp.uint32(0x63D83595)))),
            _unit(owen_scramble(y, lowbias32(key ^ jnp.uint32(0x8E1F52C7)))))


def uniform_sphere(u1: Array, u2: Array):
    """A unit direction uniform on the sphere (density ``1 / (4 pi)``) from ``u1, u2`` in ``[0, 1)``."""
    from .vec import V3

    z = 1.0 - 2.0 * u1
    r = jnp.sqrt(jnp.maximum(1.0 - z * z, 0.0))
    phi = 2.0 * jnp.pi * u2
    return V3(r * jnp.cos(phi), r * jnp.sin(phi), z)
