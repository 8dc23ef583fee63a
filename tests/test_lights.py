"""Area lights (report §11): convergence to the analytic irradiance, exact limits,
noise, blockers and determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import lights, render, render_image
from jaxrt.lights import AreaLight
from jaxrt.sampling import RandomContext
from jaxrt.shading import Surface
from jaxrt.vec import V3
from jaxrt.accel import Reference as PlainIntersector
from tests._jaxpr import scopes_of

H = 0.5  # height of the light above the floor
A, B = 0.4, 0.3  # light rectangle size
POWER = 10.0


def floor_scene(blocker=None):
    """A large floor at y = 1 and optionally a blocking square at height y = 1 - h/2."""
    tris = [[[-10, 1, -10], [10, 1, -10], [10, 1, 10]], [[-10, 1, -10], [10, 1, 10], [-10, 1, 10]]]
    if blocker is not None:
        (x0, x1, z0, z1), y = blocker, 1 - H / 2
        tris += [[[x0, y, z0], [x1, y, z0], [x1, y, z1]], [[x0, y, z0], [x1, y, z1], [x0, y, z1]]]
    return jaxrt.make_scene(
        triangles=tris, materials=[jaxrt.make_material()], light_position=(0, 1 - H, 0),
        light_power=(POWER,) * 3, ambient=(0, 0, 0),
    )


def with_area(scene, nx, ny, jittered, corner=(-A / 2, 1 - H, -B / 2)):
    light = AreaLight(
        jnp.asarray(corner, jnp.float32), jnp.asarray([A, 0, 0], jnp.float32), jnp.asarray([0, 0, B], jnp.float32),
        jnp.full((3,), POWER, jnp.float32), nx, ny, jittered,
    )
    return scene.replace(area_light=light)


def floor_points(xz):
    xz = np.asarray(xz, np.float32)
    n = len(xz)
    point = jnp.asarray(np.stack([xz[:, 0], np.ones(n), xz[:, 1]], -1), jnp.float32)
    up = jnp.broadcast_to(jnp.asarray([0.0, -1.0, 0.0]), (n, 3))  # faces the light (y is down)
    point, up = V3.of(point), V3.of(up)
    return Surface(point, up, up, jnp.zeros(n, jnp.int32), jnp.ones(n, bool), jnp.ones(n), jnp.full((n,), 10.0),
                   jnp.zeros(n, jnp.int32), jnp.zeros((1, 1), jnp.float32))


@jax.jit(static_argnames=("shadows",))
def grid_light(scene, srf, pixel, seed, shadows=True):
    rng = RandomContext(seed, pixel, 0, 0)
    return lights.grid_direct_light(scene, srf, PlainIntersector() if shadows else None, rng).x


def analytic_irradiance(x, z):
    """Sum of eq. 4 over isotropic point lights spread uniformly over the
    rectangle, in the limit L -> inf: (P / 4 pi A) * Omega, because for a
    rectangle parallel to the receiver cos(theta) dA / r^2 = h dA / r^3 is the
    solid angle element. Omega of a rectangle from a point at height h uses
    the corner formula Omega(a, b) = atan(a b / (h sqrt(a^2 + b^2 + h^2)))
    summed with signs over the four corners (R. J. Mathar, "Solid angle of a
    rectangular plate", 2015; the same closed form gives the rectangle's form
    factor in radiometry texts).
    """
    def corner(a, b):
        return np.arctan(a * b / (H * np.sqrt(a * a + b * b + H * H)))

    x0, x1, z0, z1 = -A / 2 - x, A / 2 - x, -B / 2 - z, B / 2 - z
    omega = corner(x1, z1) - corner(x0, z1) - corner(x1, z0) + corner(x0, z0)
    return POWER / (4 * np.pi * A * B) * omega


POINTS = [(0.0, 0.0), (0.15, 0.05), (0.6, -0.3), (-1.0, 0.8)]


def test_uniform_grid_converges_to_the_analytic_irradiance():
    srf = floor_points(POINTS)
    exact = np.array([analytic_irradiance(x, z) for x, z in POINTS])
    errors = []
    for n in (2, 4, 8, 16, 32):
        value = np.asarray(grid_light(with_area(floor_scene(), n, n, False), srf, jnp.arange(4), 0))
        errors.append(np.abs(value / exact - 1).max())
    # The centre-of-cell grid is the midpoint rule: error ~ 1/n^2 for this
    # smooth integrand, so each doubling of n cuts it about 4x (>= 3x here).
    assert all(e1 < e0 / 3 for e0, e1 in zip(errors, errors[1:])), errors
    assert errors[-1] < 2e-4, errors  # 32x32 lights: float32 sums and O(1/n^2)


def test_one_uniform_light_is_exactly_the_point_light_at_the_centre():
    p = jaxrt.get_preset("fig31", 24, 24)
    area = p.scene.replace(area_light=lights.with_grid(p.scene.area_light, 1, 1, False))
    point = area.replace(area_light=None, light=jaxrt.PointLight(area.area_light.centre, area.area_light.power))
    np.testing.assert_array_equal(np.asarray(render(area, p.camera, p.settings)), np.asarray(render(point, p.camera, p.settings)))


def test_point_light_compiles_no_grid():
    p = jaxrt.get_preset("fig14", 8, 8)
    assert "light_grid" not in scopes_of(render_image, p.scene, p.camera, settings=p.settings)
    q = jaxrt.get_preset("fig35", 8, 8)
    assert "light_grid" in scopes_of(render_image, q.scene, q.camera, settings=q.settings)


def test_jittered_grid_is_unbiased_and_its_noise_falls_at_least_like_one_over_sqrt_l():
    # 512 independent estimates at one floor point that sees the whole light:
    # same position, different pixel ids, so different jitter.
    n = 512
    srf = floor_points([(0.1, 0.05)] * n)
    exact = analytic_irradiance(0.1, 0.05)
    spread = {}
    for side in (4, 16):  # L = 16 and 256
        value = np.asarray(grid_light(with_area(floor_scene(), side, side, True), srf, jnp.arange(n), 3))
        spread[side] = value.std()
        # Unbiased: the mean of 512 estimates is within 4 standard errors.
        assert abs(value.mean() - exact) < 4 * value.std() / np.sqrt(n) + 1e-6
    # 16x the lights: 1/sqrt(L) would be 4x less noise; stratification does
    # better for a smooth integrand, so ask for at least ~3x (sampling noise
    # in the std of 512 estimates is about 3 %).
    assert spread[4] / spread[16] > 3.0, spread


@pytest.mark.parametrize("side, jittered", [(1, False), (4, False), (4, True)])
def test_blocker_that_hides_the_whole_light_gives_exact_black(side, jittered):
    blocked = floor_scene(blocker=(-1.0, 1.0, -1.0, 1.0))
    srf = floor_points(POINTS[:2])
    value = np.asarray(grid_light(with_area(blocked, side, side, jittered), srf, jnp.arange(2), 0))
    np.testing.assert_array_equal(value, 0.0)


def test_penumbra_lies_between_black_and_unshadowed():
    # A blocker with its edge under the light: points around the edge's
    # shadow see part of the light.
    blocked = with_area(floor_scene(blocker=(0.0, 2.0, -2.0, 2.0)), 8, 8, True)
    free = with_area(floor_scene(), 8, 8, True)
    xs = np.linspace(-0.6, 0.6, 25)
    srf = floor_points([(x, 0.0) for x in xs])
    shadowed = np.asarray(grid_light(blocked, srf, jnp.arange(25), 1))
    unshadowed = np.asarray(grid_light(free, srf, jnp.arange(25), 1))
    assert (shadowed >= 0).all() and (shadowed <= unshadowed).all()
    partial = (shadowed > 0) & (shadowed < unshadowed)
    assert partial.sum() >= 3  # a real penumbra, not a hard edge
    assert shadowed[0] == unshadowed[0] and shadowed[-1] == 0.0  # fully lit / fully hidden ends


def test_jittered_images_do_not_depend_on_chunks_or_devices():
    # At the notebooks' size (32, as tests/test_scene.py renders fig35): the frame in one
    # chunk is a program the suite compiles anyway.
    p = jaxrt.get_preset("fig35", 32, 32)
    a = np.asarray(render(p.scene, p.camera, p.settings, 4))
    b = np.asarray(render(p.scene, p.camera, p.settings.replace(chunk_size=64), 4))
    np.testing.assert_array_equal(a, b)
    t1 = jaxrt.render_tiles(p.scene, p.camera, p.settings, tile_size=128, progress=False, seed=4)
    t2 = jaxrt.render_tiles(p.scene, p.camera, p.settings, tile_size=128, progress=False, seed=4, devices=jax.devices())
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(t1, a)
    assert np.abs(a - np.asarray(render(p.scene, p.camera, p.settings, 5))).max() > 0  # the seed matters


def test_grid_spec_parsing_and_errors():
    assert lights.parse_grid("jittered:16x8") == (16, 8, True)
    assert lights.parse_grid("uniform:1x1") == (1, 1, False)
    for bad, word in (("16x16", "not a light grid"), ("soft:2x2", "unknown grid kind"), ("uniform:0x4", "out of range")):
        with pytest.raises(jaxrt.SceneError, match=word):
            nx, ny, j = lights.parse_grid(bad)
            lights.with_grid(jaxrt.get_preset("fig31", 4, 4).scene.area_light, nx, ny, j)


def test_total_power_does_not_change_with_the_grid():
    # Far from the light the grid looks like one point of the total power.
    srf = floor_points([(8.0, 8.0)])
    values = [float(grid_light(with_area(floor_scene(), n, n, False), srf, jnp.arange(1), 0)[0]) for n in (1, 4, 16)]
    np.testing.assert_allclose(values, values[0], rtol=1e-3)  # shape effects ~ (size/distance)^2


def test_final_scene_presets_have_the_reports_settings():
    """§12: fig39 is 2000 x 2000, 256 jittered lights, 20 bounces, min weight 1e-4,
    jittered 16x AA on edges; fig38 (§12.1's benchmark) 250 x 250, 1 light, 15 bounces."""
    final = jaxrt.get_preset("fig39")
    light = final.scene.area_light
    assert (final.camera.width, final.camera.height) == (2000, 2000)
    assert (light.nx, light.ny, light.jittered) == (16, 16, True)
    s = final.settings
    assert (s.max_bounces, s.min_weight, str(s.aa)) == (20, 1e-4, "jittered:16")
    assert final.scene.materials.has("semi_specular", "glass_fresnel", "mirror")
    small = jaxrt.get_preset("fig38")
    assert (small.camera.width, small.camera.height) == (250, 250)
    assert (small.scene.area_light.nx, small.scene.area_light.ny) == (1, 1)
    assert (small.settings.max_bounces, str(small.settings.aa)) == (15, "none")
