"""render.py: compilation counting, what a program contains, chunking and tiles."""

import jax
import numpy as np
import pytest

import jaxrt
from jaxrt import Settings, compiled_count, render, render_image
from tests._jaxpr import scopes_of

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("render")

SIZE = 24  # tiny frames: these tests are about programs, not pictures


@pytest.fixture(scope="module")
def fig14():
    return jaxrt.get_preset("fig14", SIZE, SIZE)


def test_moving_light_or_changing_colour_does_not_recompile(fig14):
    p = fig14
    first = np.asarray(render(p.scene, p.camera, p.settings))
    size = compiled_count()
    moved = jaxrt.move_light(p.scene, p.camera, right=0.2, down=0.3)
    recoloured = p.scene.replace(
        materials=p.scene.materials.replace(albedo=p.scene.materials.albedo.at[0].set(0.5))
    )
    turned = jaxrt.rotate_yaw(jaxrt.move(p.camera, forward=0.5), 0.2)
    images = [np.asarray(render(s, c, p.settings)) for s, c in ((moved, p.camera), (recoloured, p.camera), (p.scene, turned))]
    assert compiled_count() == size, "a traced change (light, colour, camera) recompiled the frame"
    for image in images:  # and each change did change the picture
        assert np.abs(image - first).max() > 1e-3


def test_seed_as_default_positional_or_keyword_shares_one_program(fig14):
    p = fig14
    render(p.scene, p.camera, p.settings)
    size = compiled_count()
    render(p.scene, p.camera, p.settings, 3)
    render(p.scene, p.camera, p.settings, seed=4)
    assert compiled_count() == size


def test_changing_static_settings_compiles_a_new_program(fig14):
    p = fig14
    render(p.scene, p.camera, p.settings)
    size = compiled_count()
    render(p.scene, p.camera, p.settings.replace(shadows=not p.settings.shadows))
    assert compiled_count() == size + 1


@pytest.mark.parametrize("kernel", ["plain", "fast"])
def test_scene_without_spheres_compiles_no_sphere_test(kernel):
    with_spheres = jaxrt.get_preset("fig15", 8, 8)
    without = jaxrt.get_preset("fig14", 8, 8)
    settings = without.settings.replace(kernel=kernel)
    assert "sphere_test" in scopes_of(render_image, with_spheres.scene, with_spheres.camera, settings=settings)
    assert "sphere_test" not in scopes_of(render_image, without.scene, without.camera, settings=settings)


def test_flat_shading_compiles_no_light_or_shadow_code():
    p = jaxrt.get_preset("fig02", 8, 8)
    assert "shadow_rays" not in scopes_of(render_image, p.scene, p.camera, settings=p.settings)
    assert "direct_light" not in scopes_of(render_image, p.scene, p.camera, settings=p.settings)
    q = jaxrt.get_preset("fig13", 8, 8)
    names = scopes_of(render_image, q.scene, q.camera, settings=q.settings)
    assert {"shadow_rays", "direct_light"} <= names


@pytest.mark.parametrize("chunk", [7, 100, 1 << 16])
def test_chunk_size_does_not_change_the_image(fig14, chunk):
    # Chunking is a memory layout; every pixel's computation is the same, so
    # the images must be bit-identical, not merely close.
    p = fig14
    reference = np.asarray(render(p.scene, p.camera, p.settings.replace(chunk_size=SIZE * SIZE)))
    image = np.asarray(render(p.scene, p.camera, p.settings.replace(chunk_size=chunk)))
    np.testing.assert_array_equal(image, reference)


def test_tiles_equal_one_frame(fig14):
    p = fig14
    frame = np.asarray(render(p.scene, p.camera, p.settings))
    tiled = jaxrt.render_tiles(p.scene, p.camera, p.settings, tile_size=100, progress=False)
    np.testing.assert_array_equal(tiled, frame)


def test_non_square_image_has_rows_top_to_bottom():
    p = jaxrt.get_preset("fig02", 20, 40)  # f = W = 20: tall view, sees ceiling and floor
    image = np.asarray(render(p.scene, p.camera, p.settings))
    assert image.shape == (40, 20, 3)
    # Down the middle column: void above and below the open box; the first
    # surface from the top is the cyan ceiling, the last the green floor
    # (+y points down). Flat colours are the float32 albedo itself.
    column = image[:, 10]
    seen = column[column.sum(-1) > 0]
    assert len(seen) < len(column)
    np.testing.assert_allclose(seen[0], (0.15, 0.75, 0.75), rtol=1e-6)
    np.testing.assert_allclose(seen[-1], (0.15, 0.75, 0.15), rtol=1e-6)


def test_image_is_finite_float32(fig14):
    image = render(fig14.scene, fig14.camera, fig14.settings)
    assert image.dtype == np.float32 and image.shape == (SIZE, SIZE, 3)
    assert np.isfinite(np.asarray(image)).all()


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("shading", "phong", "shading"),
        ("method", "cramer", "method"),
        ("kernel", "gpu", "kernel"),
        ("chunk_size", 0, "chunk_size"),
    ],
)
def test_bad_settings_name_the_field(field, value, words):
    with pytest.raises(jaxrt.SceneError, match=words):
        Settings(**{field: value})


def test_no_cracks_between_triangles_sharing_an_edge():
    # Rays through the walls' diagonals used to slip between both triangles
    # (e.g. pixel (198, 198) at 256^2). The box fills the whole frame, so a
    # single void pixel is a crack.
    for kernel in ("plain", "fast"):
        for method in ("inverse", "moller-trumbore"):
            p = jaxrt.get_preset("fig02", 256, 256)
            image = np.asarray(render(p.scene, p.camera, p.settings.replace(kernel=kernel, method=method)))
            assert (image.sum(-1) > 0).all(), (kernel, method, np.argwhere(image.sum(-1) == 0)[:5])


def test_secondary_rays_leave_a_huge_triangle_near_the_origin():
    # A ground triangle 2e4 units across, tilted, passing near the origin, hit
    # from 1 unit above: the hit point's float32 error is set by the far
    # vertices (~1e4 * 6e-8), not by |p| or t, so the spawn offset must scale
    # with the primitive's extent (shading.Surface.extent).
    from jaxrt.geometry import intersect_triangle_moller_trumbore as mt
    from jaxrt.shading import spawn
    from jaxrt.vec import V3

    n = np.array([np.sin(0.17), np.cos(0.17), 0.0])
    t1 = np.cross(n, [0, 0, 1.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    v = np.stack([-1e4 * t1 - 1e4 * t2, 1e4 * t1 - 1e4 * t2, 1e4 * t2]).astype(np.float32)
    rng = np.random.default_rng(0)
    o = np.tile(n, (1000, 1)).astype(np.float32)
    d = (-n + 0.3 * rng.normal(size=(1000, 3))).astype(np.float32)
    f = jax.jit(jax.vmap(lambda o, d: mt(o, d, v[0], v[1], v[2]).t))
    t = f(o, d)
    p = o + t[:, None] * d
    up = (n + 0.5 * rng.normal(size=(1000, 3)) * [1, 0, 1]).astype(np.float32)
    normal = np.broadcast_to(n.astype(np.float32), (1000, 3))
    origin = spawn(V3.of(p), V3.of(normal), t, +1, extent=np.abs(v).max()).stack()
    assert np.isfinite(np.asarray(t)).all()
    assert not np.isfinite(np.asarray(f(origin, up))).any()


def test_any_non_negative_seed_renders_and_negative_is_refused():
    """Seeds of 2**31 and more crashed with OverflowError after compiling (issue 21);
    they are folded into the 32-bit word the hashes take, so each gives its own image."""
    import pytest

    p = jaxrt.get_preset("fig37", 16, 16)  # jittered lights: the seed shows
    images = {s: np.asarray(render(p.scene, p.camera, p.settings, s)) for s in (0, 2**31, 2**32, 2**70)}
    assert all(np.isfinite(im).all() for im in images.values())
    assert len({im.tobytes() for im in images.values()}) == 4
    np.testing.assert_array_equal(images[2**70], np.asarray(render(p.scene, p.camera, p.settings, 2**70)))
    with pytest.raises(ValueError, match="seed: -1 is not a non-negative whole number"):
        render(p.scene, p.camera, p.settings, -1)


def test_settings_take_numpy_integers_and_refuse_text_for_switches():
    import pytest

    s = Settings(spp=np.int64(4), max_bounces=np.int32(3), min_weight=np.float32(0.01))
    assert (s.spp, s.max_bounces) == (4, 3) and type(s.spp) is int and s == Settings(spp=4, max_bounces=3,
                                                                                      min_weight=float(np.float32(0.01)))
    with pytest.raises(jaxrt.SettingsError, match=r"shadows: 'no' is not True or False"):
        Settings(shadows="no")
    with pytest.raises(jaxrt.SettingsError, match=r"spp: 2.5 is not a whole number"):
        Settings(spp=2.5)
