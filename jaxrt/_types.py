"""Array shape aliases used in docstrings and signatures.

Shapes are written as in jaxtyping (``Float[Array, "... 3"]``) but kept as
plain aliases so the package has no runtime dependency on jaxtyping.
"""

from __future__ import annotations

import jax

Array = jax.Array
#: ``(..., 3)`` float32: a point or direction in world space.
Vec3 = jax.Array
#: ``(...,)`` float32: a scalar per ray.
Scalar = jax.Array
#: ``(H, W, 3)`` float32 linear RGB.
Image = jax.Array
