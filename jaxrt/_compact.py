"""Stream compaction with a static size: ``jnp.nonzero`` at about half its cost on XLA:CPU."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._types import Array


def compact(mask: Array, size: int, fill: int | None = None) -> Array:
    """Indices of the True entries of ``mask (n,)`` in order, then ``fill`` up to a static ``size >= n``.

    ``jnp.nonzero(mask, size=size, fill_value=fill)`` (``fill`` defaults to
    ``n``) written as one prefix sum (an associative scan, which compiles to
    far fewer passes than ``cumsum``'s on XLA:CPU) and one scatter.
    """
    n = mask.shape[0]
    slot = jax.lax.associative_scan(jnp.add, mask.astype(jnp.int32)) - 1
    slot = jnp.where(mask, slot, size)  # out of range: dropped
    start = jnp.full(size, n if fill is None else fill, jnp.int32)
    return start.at[slot].set(jnp.arange(n, dtype=jnp.int32), mode="drop")
