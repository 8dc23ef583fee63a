"""The path tracer (jaxrt/integrators/path.py), its emitters and samplers, against analytic answers.

Scenes are tiny (16x16) and few settings are compiled: each test module's
programs are the cost (a path tracer's loop compiles to one large program).
"""

import jax
import numpy as np
import pytest

import jaxrt
from jaxrt import emitters, sampling
from jaxrt.progressive import _pass_jit, progressive
from jaxrt.scene import SceneError, make_material, make_scene
from jaxrt.settings import Settings, SettingsError

RHO, POWER, RADIUS = 0.5, 10.0, 1.0
SIZE = 16
PATH = Settings(integrator="path", model="physical", spp=4, max_depth=-1, min_weight=0.0)


def furnace_scene():
    """A closed diffuse sphere of albedo rho with an isotropic point light at its centre."""
    return make_scene(spheres_center=[[0.0, 0.0, 0.0]], spheres_radius=[RADIUS], spheres_material=[0],
                      materials=[make_material("diffuse", (RHO,) * 3)], light_position=(0, 0, 0),
                      light_power=(POWER,) * 3)


def furnace_camera():
    return jaxrt.make_camera(SIZE, SIZE, position=(0.3, 0.1, -0.2))


#: The direct term: Lambert rho / pi times the irradiance P / (4 pi R^2) of the point light.
DIRECT = RHO * POWER / (4 * np.pi**2 * RADIUS**2)
#: Integrating sphere: every bounce sees the same uniform irradiance again, times rho, so
#: L = DIRECT (1 + rho + rho^2 + ...) = DIRECT / (1 - rho).
FURNACE = DIRECT / (1 - RHO)


def passes(scene, camera, settings, n, seed=0):
    """``(n, H, W, 3)``: ``n`` independent passes (their own sample numbers) of one compiled program."""
    return np.stack([np.asarray(_pass_jit(scene, camera, settings, np.uint32(seed), np.uint32(k)))
                     for k in range(n)])


@pytest.fixture(scope="module")
def furnace_passes():
    return passes(furnace_scene(), furnace_camera(), PATH, 16)


def z_score(samples, exact):
    """``(mean - exact) / standard error`` of the image mean, from independent passes ``(n, H, W, 3)``.

    Pixels are independent, their three channels are not (one path carries all three:
    in a grey scene they are the same number), so the channels are averaged first;
    counting them as independent values understated the error by up to sqrt(3).
    """
    values = samples.mean(-1)
    pixel_var = values.var(0, ddof=1)  # per pixel, across passes
    se = np.sqrt(pixel_var.mean() / (values.shape[0] * pixel_var.size))
    return (values.mean() - exact) / se


def test_white_furnace_converges_to_the_integrating_sphere_radiance(furnace_passes):
    # Unbounded depth with Russian roulette and min_weight=0 is unbiased: within
    # 4.5 standard errors of L = E rho / (pi (1 - rho)) (a false alarm once in 10^5).
    assert abs(z_score(furnace_passes, FURNACE)) < 4.5
    # and the error is below 1 % (a bias of one lost bounce would be rho^k ~ 3 % at k = 5)
    assert abs(furnace_passes.mean() / FURNACE - 1) < 0.01


def test_error_falls_as_one_over_sqrt_spp(furnace_passes):
    n = np.array([1, 2, 4, 8, 16])
    rmse = [np.sqrt(np.mean((furnace_passes[:k].mean(0) - FURNACE) ** 2)) for k in n]
    slope = np.polyfit(np.log(n), np.log(rmse), 1)[0]
    # -1/2 for Monte Carlo; each RMSE is over 768 pixel values (a ~4 % error each),
    # which moves the fitted slope by about 0.03: 0.12 is four times that.
    assert abs(slope + 0.5) < 0.12, (slope, rmse)


def test_max_depth_2_is_direct_light_alone():
    # Mitsuba's meaning: 2 is direct light, which for a point light at the centre is
    # the same number at every pixel, with no noise at all (the light is sampled with
    # probability 1): float32 rounding. (max_depth=1, emitters seen directly: see
    # test_emitters_are_one_sided.)
    s = PATH.replace(max_depth=2)
    img = np.asarray(_pass_jit(furnace_scene(), furnace_camera(), s, np.uint32(0), np.uint32(0)))
    np.testing.assert_allclose(img, DIRECT, rtol=1e-5)


def test_same_image_for_any_chunk_size_and_tiling(furnace_passes):
    # Tiles of 64 pixels are chunks of 64 pixels; the pass is one chunk of 256.
    tiled = jaxrt.render_tiles(furnace_scene(), furnace_camera(), PATH, tile_size=64, progress=False)
    np.testing.assert_array_equal(np.asarray(tiled), furnace_passes[0])


def test_progressive_means_are_the_passes_mean(furnace_passes):
    seen = []
    out = list(progressive(furnace_scene(), furnace_camera(), PATH, spp=12, callback=seen.append))
    assert [p.samples for p in out] == [4, 8, 12] and len(seen) == 3
    # Float64 sums of the same float32 passes: equal up to float32's last bit.
    np.testing.assert_allclose(out[-1].image, furnace_passes[:3].mean(0), rtol=1e-6)


# --------------------------------------------------------------------------
# Area lights and MIS
# --------------------------------------------------------------------------


def _quad(x0, x1, y, z0, z1, normal_y):
    tris = [[[x0, y, z0], [x1, y, z0], [x1, y, z1]], [[x0, y, z0], [x1, y, z1], [x0, y, z1]]]
    out = []
    for v0, v1, v2 in np.asarray(tris, float):
        n = np.cross(v2 - v0, v1 - v0)
        out.append([v0, v1, v2] if n[1] * normal_y > 0 else [v0, v2, v1])
    return out


def lit_scene():
    """A floor, a one-sided square light facing down, an emitting sphere and a diffuse sphere."""
    tris = _quad(-2, 2, 1.0, -2, 2, -1) + _quad(-0.4, 0.4, -0.6, -0.1, 0.6, +1)
    return make_scene(
        triangles=tris, triangle_material=[0, 0, 1, 1],
        spheres_center=[[0.55, 0.3, 0.4], [-0.4, 0.6, 0.3]], spheres_radius=[0.15, 0.4], spheres_material=[2, 0],
        materials=[make_material("diffuse", (0.6, 0.5, 0.4)), make_material("emitter", radiance=(3.0, 3.0, 3.0)),
                   make_material("emitter", radiance=(4.0, 2.0, 1.0))],
    )


def test_light_sample_pdf_is_the_pdf_of_hitting_that_point():
    # MIS needs the density of a light point to be the same number whether the
    # point came from light sampling or from a BSDF ray that hit it.
    import jax.numpy as jnp

    from jaxrt.shading import hit_table, surface
    from jaxrt.vec import V3

    scene = lit_scene()
    table = hit_table(scene)
    lt = emitters.light_table(scene, table)
    n = 512
    rng = np.random.default_rng(1)
    x = V3.of(jnp.asarray(np.c_[rng.uniform(-1, 1, n), np.full(n, 0.9), rng.uniform(-1, 1, n)], jnp.float32))
    u = [jnp.asarray(rng.uniform(size=n), jnp.float32) for _ in range(3)]
    ls = emitters.sample_light(scene, table, lt, x, *u)
    hit = jaxrt.make_intersector("plain", scene=scene).closest(scene, x, ls.direction)
    srf = surface(scene, x, ls.direction, hit, table)
    seen = np.asarray(srf.hit) & (np.asarray(ls.pdf) > 0)
    reached = np.abs(np.asarray(srf.point.stack()) - np.asarray(ls.end.stack())).max(1) < 1e-4
    ok = seen & reached  # not shadowed by the diffuse sphere
    assert ok.sum() > n // 3
    # float32 geometry: distances and cosines to ~1e-5 relative, squared
    np.testing.assert_allclose(np.asarray(emitters.hit_pdf(scene, lt, x, srf))[ok], np.asarray(ls.pdf)[ok],
                               rtol=2e-3)


def test_sphere_light_irradiance_by_cap_sampling():
    # A Lambertian sphere of radiance L, radius r, seen at distance d along the
    # normal gives E = pi L (r / d)^2. Estimated from the light samples: mean of
    # L cos / pdf over independent uniforms, within 5 standard errors.
    import jax.numpy as jnp

    from jaxrt.shading import hit_table
    from jaxrt.vec import V3, dot

    scene = make_scene(spheres_center=[[0.0, -1.0, 0.0]], spheres_radius=[0.3], spheres_material=[0],
                       materials=[make_material("emitter", radiance=(2.0, 2.0, 2.0))], void=(0, 0, 0))
    table = hit_table(scene)
    lt = emitters.light_table(scene, table)
    n = 1 << 15
    rng = np.random.default_rng(2)
    x = V3(*(jnp.zeros(n, jnp.float32) for _ in range(3)))
    ls = emitters.sample_light(scene, table, lt, x, *(jnp.asarray(rng.uniform(size=n), jnp.float32) for _ in range(3)))
    cos = np.asarray(-ls.direction.y)  # the normal at x points up, towards the sphere (-y)
    est = np.asarray(ls.radiance.x) * cos / np.asarray(ls.pdf)
    exact = np.pi * 2.0 * (0.3 / 1.0) ** 2
    assert abs(est.mean() - exact) < 5 * est.std() / np.sqrt(n) + 1e-6
    assert np.asarray(dot(ls.direction, ls.direction)).min() > 0.999


@pytest.fixture(scope="module")
def lit_passes():
    scene, camera = lit_scene(), jaxrt.make_camera(SIZE, SIZE)
    base = PATH.replace(max_depth=3, spp=8)
    return {s: passes(scene, camera, base.replace(strategy=s), 6) for s in ("mis", "light", "bsdf")}


def test_light_bsdf_and_mis_estimators_agree(lit_passes):
    mis = lit_passes["mis"]
    assert mis.mean() > 0.05  # the lights do reach the picture
    for other in ("light", "bsdf"):
        a, b = mis, lit_passes[other]
        # Block means (4x4 blocks of 4x4 pixels): pooled per-pixel variances across passes.
        def blocks(x):
            return x.reshape(x.shape[0], 4, 4, 4, 4, 3).mean((2, 4))

        def se2(x):
            v = x.var(0, ddof=1).reshape(4, 4, 4, 4, 3).mean((1, 3))
            return v / (x.shape[0] * 16)

        z = (blocks(a).mean(0) - blocks(b).mean(0)) / np.sqrt(se2(a) + se2(b) + 1e-12)
        # 48 block-channel z-scores each; |z| < 5.5 fails by chance about once in 10^5
        # (the variances are estimated from 80 degrees of freedom per block)
        assert np.abs(z).max() < 5.5, (other, np.abs(z).max())
    # MIS is never much noisier than the better of the two (here, overall)
    var = {k: v.var(0, ddof=1).mean() for k, v in lit_passes.items()}
    assert var["mis"] < 1.3 * min(var["light"], var["bsdf"]), var


def test_emitters_are_one_sided():
    # The square light faces down (+y). Rays from below looking up see its radiance
    # exactly (max_depth=1: emitters seen directly); from above they see its black back.
    import jax.numpy as jnp

    from jaxrt.integrators import Context
    from jaxrt.integrators.path import radiance
    from jaxrt.vec import V3

    scene = lit_scene()
    s = PATH.replace(max_depth=1, spp=1)  # emitters seen directly, nothing else
    o = V3(jnp.asarray([0.1, 0.1, 0.1]), jnp.asarray([0.5, -1.5, 0.5]), jnp.asarray([0.25, 0.25, 0.25]))
    d = V3(jnp.zeros(3), jnp.asarray([-1.0, 1.0, 1.0]), jnp.zeros(3))
    ctx = Context(s, jaxrt.make_intersector("fast", scene=scene), jnp.uint32(0), jnp.arange(3))
    L = np.asarray(jax.jit(lambda o, d: radiance(scene, o, d, ctx).stack())(o, d))
    np.testing.assert_array_equal(L[0], 3.0)
    np.testing.assert_array_equal(L[1], 0.0)
    np.testing.assert_array_equal(L[2], 0.0)  # the lit floor: not an emitter, so black at max_depth=1


# --------------------------------------------------------------------------
# Samplers
# --------------------------------------------------------------------------


def test_sobol_points_are_stratified_in_every_elementary_interval():
    import jax.numpy as jnp

    k = 6
    i = jnp.arange(1 << k, dtype=jnp.uint32)
    for pixel, dim in ((0, 0), (17, 3), (12345, 40)):
        u, v = (np.asarray(a, np.float64) for a in sampling.sample_2d("sobol", jnp.uint32(7), pixel, i, dim))
        assert u.min() >= 0 and u.max() < 1 and v.min() >= 0 and v.max() < 1
        for a in range(k + 1):  # 2^a x 2^(k-a) boxes: one point each, a (0, k, 2)-net
            cells = np.floor(u * 2**a).astype(int) * 2 ** (k - a) + np.floor(v * 2 ** (k - a)).astype(int)
            assert np.array_equal(np.sort(cells), np.arange(1 << k)), (pixel, dim, a)
    # other pixels get other scrambles
    a = np.asarray(sampling.sample_2d("sobol", jnp.uint32(7), 0, i, 0)[0])
    b = np.asarray(sampling.sample_2d("sobol", jnp.uint32(7), 1, i, 0)[0])
    assert np.abs(a - b).max() > 0.1


def test_sobol_furnace_is_unbiased_too():
    s = PATH.replace(sampler="sobol")
    p = passes(furnace_scene(), furnace_camera(), s, 8)
    # passes of one scrambled sequence are not independent (they are better than
    # that), so the pass-to-pass error estimate is conservative
    assert abs(z_score(p, FURNACE)) < 4.5
    assert abs(p.mean() / FURNACE - 1) < 0.01


# --------------------------------------------------------------------------
# Errors at the edge
# --------------------------------------------------------------------------


@pytest.mark.parametrize("changes, message", [
    (dict(max_depth=-2), r"max_depth: -2 is out of range"),
    (dict(rr_depth=0), r"rr_depth: 0 is out of range"),
    (dict(strategy="nee"), r"strategy: unknown strategy 'nee'; use one of mis, light, bsdf"),
    (dict(sampler="halton"), r"sampler: unknown sampler 'halton'; use one of independent, sobol"),
    (dict(early_exit=False), r"max_depth: -1 \(unbounded\) needs early_exit=True"),
    (dict(aa="jittered:4"), r"aa: jittered:4 does not apply to the path tracer.*spp"),
])
def test_bad_path_settings_are_refused_by_name(changes, message):
    with pytest.raises(SettingsError, match=message):
        PATH.replace(**changes)


@pytest.mark.parametrize("changes, message", [
    (dict(model="report"), r"integrator: path cannot render this scene: .*model='physical'"),
])
def test_path_refuses_what_it_cannot_render(changes, message):
    with pytest.raises(SceneError, match=message):
        jaxrt.render(furnace_scene(), furnace_camera(), PATH.replace(**changes))


def test_progressive_refuses_a_bad_budget():
    with pytest.raises(SceneError, match="spp: 0 is not a positive number"):
        next(progressive(furnace_scene(), furnace_camera(), PATH, spp=0))


def test_course_box_agrees_with_mitsuba_per_block():
    # tests/data/path_cornell16.npz: Mitsuba 3.9 `path` (llvm_ad_rgb, max depth 8, rr
    # depth 5, box filter) on the same scene, 16384 spp in 16 runs, with its
    # per-pixel standard error (benchmarks/path.py --write-reference). jaxrt's
    # 256 spp in 16 passes. Per 4x4-pixel block and channel, the difference over the
    # combined standard error (both pooled over the block's pixels, many degrees of
    # freedom): |z| < 4.5 for all 48 (a false alarm about once in 3000 runs).
    ref = np.load(jaxrt_data("path_cornell16.npz"))
    p = jaxrt.get_preset("cornell-path", 16, 16)
    runs = passes(p.scene, p.camera, p.settings.replace(spp=16), 16)

    def block(x):
        return x.reshape(4, 4, 4, 4, 3).mean((1, 3))

    se2 = block(runs.var(0, ddof=1)) / (16 * runs.shape[0]) + block(ref["se"].astype(np.float64) ** 2) / 16
    z = (block(runs.mean(0)) - block(ref["mean"])) / np.sqrt(se2)
    assert np.abs(z).max() < 4.5, np.abs(z).max()


def jaxrt_data(name):
    import pathlib

    return pathlib.Path(__file__).parent / "data" / name
