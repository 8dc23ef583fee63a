"""Area lights as grids of point lights: soft shadows (report §11).

An :class:`AreaLight` is a rectangle (``corner``, ``edge_u``, ``edge_v``)
divided into ``nx x ny`` cells. The report puts one point light in each cell:
at its centre (``jittered=False``, §11.1) or at a random position inside it
drawn anew for every shaded point (``jittered=True``, §11.2). Each light has
``power / L``, so the total never changes with ``L = nx * ny``, and the
direct light is the sum over the lights of eq. 4 with shadows (eq. 14 with
the full-power terms averaged).

The grid's shadow rays are traced together: ``lax.map`` over groups of
lights, ``vmap`` inside a group, so a chunk of pixels traces ``chunk x group``
shadow rays at a time and memory stays bounded for any ``L``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import sampling
from ._types import Array
from .scene import PointLight, SceneError, _pytree

#: Shadow rays traced at once per light group (bounds memory, not results).
SHADOW_RAYS_PER_GROUP = 1 << 18


@_pytree(static=("nx", "ny", "jittered"))
class AreaLight:
    """A rectangular light, sampled by an ``nx x ny`` grid of point lights.

    Attributes:
      corner: ``(3,)`` one corner of the rectangle (world space).
      edge_u, edge_v: ``(3,)`` its two edges from ``corner``.
      power: ``(3,)`` total RGB power, shared equally by the ``nx * ny`` lights.
      nx, ny: static grid size. jittered: static, §11.2 when True.
    """

    corner: Array
    edge_u: Array
    edge_v: Array
    power: Array
    nx: int = 1
    ny: int = 1
    jittered: bool = False

    @property
    def count(self) -> int:
        return self.nx * self.ny

    @property
    def centre(self) -> Array:
        return self.corner + 0.5 * (self.edge_u + self.edge_v)


class RandomContext(NamedTuple):
    """Which random numbers a shaded point uses: they depend on these only."""

    seed: Array
    pixel: Array  # (N,)
    sample: Array  # (N,) or scalar
    depth: Array  # scalar


def with_grid(light: AreaLight, nx: int, ny: int, jittered: bool) -> AreaLight:
    """The same rectangle and power with another grid (``--lights jittered:16x16``)."""
    for name, v in (("nx", nx), ("ny", ny)):
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1024:
            raise SceneError(f"lights: grid {name}={v!r} is out of range; use e.g. uniform:4x4 (1..1024 per side)")
    return AreaLight(light.corner, light.edge_u, light.edge_v, light.power, nx, ny, bool(jittered))


def parse_grid(text: str) -> tuple[int, int, bool]:
    """``"uniform:4x4"`` / ``"jittered:16x16"`` -> ``(nx, ny, jittered)``."""
    try:
        kind, size = text.split(":")
        nx, ny = (int(v) for v in size.lower().split("x"))
    except ValueError:
        raise SceneError(f"lights: {text!r} is not a light grid; write uniform:NxM or jittered:NxM, e.g. jittered:16x16") from None
    if kind not in ("uniform", "jittered"):
        raise SceneError(f"lights: unknown grid kind {kind!r}; use uniform or jittered")
    return nx, ny, kind == "jittered"


def cell_offsets(light: AreaLight, rng: RandomContext | None, n: int) -> tuple[Array, Array]:
    """``(u, v)`` in ``[0, 1)`` of every light: ``(L,)`` at cell centres, or
    ``(N, L)`` jittered inside the cells with one draw per point and light."""
    i = jnp.arange(light.count)
    cx, cy = (i % light.nx).astype(jnp.float32), (i // light.nx).astype(jnp.float32)
    if not light.jittered:
        return (cx + 0.5) / light.nx, (cy + 0.5) / light.ny
    if rng is None:
        raise ValueError("a jittered light grid needs a RandomContext")
    px = jnp.broadcast_to(rng.pixel, (n,))[:, None]
    sample = jnp.broadcast_to(rng.sample, (n,))[:, None]
    # One stream per axis; the light index is folded into the stream number so
    # each (point, light) pair gets independent draws.
    jx = sampling.uniform(rng.seed, px, sample, rng.depth, sampling.STREAM_LIGHT_X + 16 * i[None])
    jy = sampling.uniform(rng.seed, px, sample, rng.depth, sampling.STREAM_LIGHT_Y + 16 * i[None])
    return (cx + jx) / light.nx, (cy + jy) / light.ny


def light_positions(light: AreaLight, rng: RandomContext | None, n: int) -> Array:
    """Positions of the grid's lights: ``(L, 3)`` uniform or ``(N, L, 3)`` jittered."""
    u, v = cell_offsets(light, rng, n)
    return light.corner + u[..., None] * light.edge_u + v[..., None] * light.edge_v


def grid_direct_light(scene, srf, intersector, rng: RandomContext | None, direct_light) -> Array:
    """Sum over the grid of ``direct_light`` (eq. 4 with shadows) for ``(N, 3)`` points.

    ``direct_light(scene, srf, intersector)`` is the point-light function of
    :mod:`jaxrt.shading`; it is applied to the same scene with its point light
    replaced by each grid light in turn (vectorised over a group of lights).
    A 1x1 uniform grid calls it once with the light at the centre, so it is
    exactly the point light there.
    """
    light = scene.area_light
    n = srf.point.shape[0]
    each = light.power / light.count
    if light.count == 1 and not light.jittered:
        return direct_light(scene.replace(light=PointLight(light.centre, light.power)), srf, intersector)
    positions = light_positions(light, rng, n)  # (L, 3) or (N, L, 3)
    positions = positions if positions.ndim == 2 else jnp.moveaxis(positions, 1, 0)  # (L, [N,] 3)

    def one(position):
        return direct_light(scene.replace(light=PointLight(position, each)), srf, intersector)

    group = max(1, min(light.count, SHADOW_RAYS_PER_GROUP // max(n, 1)))
    with jax.named_scope("light_grid"):
        return jax.lax.map(one, positions, batch_size=group).sum(0)
