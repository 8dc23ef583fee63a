"""The fast kernel's shadow segments to an area light (``accel.occluded_to_rect``):
same answers as the plain kernel, exact culling, no dependence on batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import accel, lights, shading
from jaxrt.sampling import RandomContext
from jaxrt.accel import Reference as PlainIntersector
from tests.test_lights import POINTS, floor_points, floor_scene, with_area

FAST = accel.BruteForce("moller-trumbore")


def _segments(name, size, seed=0):
    """Shaded points of preset ``name`` and their jittered light offsets."""
    p = jaxrt.get_preset(name, size, size)
    ids = jnp.arange(size * size)
    px, py = jaxrt.camera.pixel_centres(ids, size)
    o, d = jaxrt.camera_rays(p.camera, px, py)
    srf = shading.surface(p.scene, o, d, FAST.closest(p.scene, o, d))
    origin = shading.spawn(srf.point, srf.normal, srf.t, extent=srf.extent).stack()
    light = p.scene.area_light
    prefix = jaxrt.sampling.hash_ints(jnp.uint32(seed), ids, jnp.zeros_like(ids), 0)
    u, v = lights.offsets(light, prefix)
    return p.scene, origin, (light.corner, light.edge_u, light.edge_v), u, v


@pytest.mark.parametrize("name", ["fig37", "fig39"])  # fig39: spheres, the closed room's fixture
def test_rect_segments_match_the_plain_kernel(name):
    scene, o, rect, u, v = _segments(name, 20)
    fast = np.asarray(jax.jit(lambda o, u, v: FAST.occluded_to_rect(scene, o, rect, u, v))(o, u, v))
    c, eu, ev = rect
    end = c + u[..., None] * eu + v[..., None] * ev  # (P, L, 3)
    P, L = u.shape
    plain = np.asarray(jax.jit(lambda o, d: PlainIntersector().occluded(scene, o, d, jnp.ones(P * L)))(
        jnp.repeat(o, L, 0), (end - o[:, None]).reshape(-1, 3))).reshape(P, L)
    assert 0.01 < plain.mean() < 0.99  # both light and shadow
    # Another arrangement of the same test: only rounding ties may differ.
    assert (plain != fast).mean() < 1e-3


def test_culling_is_exact_and_batching_does_not_matter():
    scene, o, rect, u, v = _segments("fig39", 16)
    run = jax.jit(lambda o, u, v, cand: FAST.occluded_to_rect(scene, o, rect, u, v, cand))
    cand = FAST.rect_candidates(scene, o, rect)
    culled = np.asarray(run(o, u, v, cand))
    everything = np.asarray(run(o, u, v, jnp.full_like(cand, 0xFFFFFFFF)))
    np.testing.assert_array_equal(culled, everything)
    assert (np.asarray(cand) == 0).mean() > 0.3  # many points have nothing that could shadow them
    # A point's answer is its own: the same in any batch.
    some = jnp.asarray([3, 40, 41, 100, 200])
    np.testing.assert_array_equal(np.asarray(run(o[some], u[some], v[some], cand[:, some])), culled[some])


@pytest.mark.parametrize("side, jittered", [(4, False), (4, True)])
def test_blocker_gives_exact_black_and_penumbra_is_bounded(side, jittered):
    srf = floor_points(POINTS[:2])

    @jax.jit(static_argnames="shadows")
    def grid(scene, srf, shadows):
        rng = RandomContext(0, jnp.arange(srf.t.shape[0]), 0, 0)
        return lights.grid_direct_light(scene, srf, FAST if shadows else None, rng).x

    hidden = with_area(floor_scene(blocker=(-1.0, 1.0, -1.0, 1.0)), side, side, jittered)
    np.testing.assert_array_equal(np.asarray(grid(hidden, srf, True)), 0.0)
    xs = np.linspace(-0.6, 0.6, 25)
    srf = floor_points([(x, 0.0) for x in xs])
    edge = with_area(floor_scene(blocker=(0.0, 2.0, -2.0, 2.0)), 8, 8, True)
    shadowed, free = np.asarray(grid(edge, srf, True)), np.asarray(grid(edge, srf, False))
    assert (shadowed >= 0).all() and (shadowed <= free).all()
    assert ((shadowed > 0) & (shadowed < free)).sum() >= 3
    assert shadowed[0] == free[0] and shadowed[-1] == 0.0
