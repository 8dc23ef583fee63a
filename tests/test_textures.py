"""Textures (jaxrt.textures): bilinear lookups, wrap and clamp, sRGB decoding, the Surface.param hook, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import textures as T
from jaxrt.scene import SceneError

TEXELS = np.arange(4 * 3 * 3, dtype=np.float32).reshape(4, 3, 3) ** 1.5  # (H=4, W=3): distinct, non-linear values


def by_hand(texels, u, v, wrap):
    """Bilinear lookup written out for one point in float64: centres at ((j + .5) / W, 1 - (i + .5) / H)."""
    h, w, _ = texels.shape
    x, y = u * w - 0.5, (1 - v) * h - 0.5
    j0, i0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - j0, y - i0
    fix = (lambda k, n: k % n) if wrap == "repeat" else (lambda k, n: min(max(k, 0), n - 1))
    t = texels.astype(np.float64)
    return ((1 - fy) * ((1 - fx) * t[fix(i0, h), fix(j0, w)] + fx * t[fix(i0, h), fix(j0 + 1, w)])
            + fy * ((1 - fx) * t[fix(i0 + 1, h), fix(j0, w)] + fx * t[fix(i0 + 1, h), fix(j0 + 1, w)]))


@pytest.mark.parametrize("wrap", ["repeat", "clamp"])
def test_bilinear_lookups_match_hand_computed_values(wrap):
    uv = np.array([[0.5, 0.5], [1 / 6, 1 - 1 / 8], [0.01, 0.02], [0.99, 0.97], [0.3, 0.7], [1.3, -0.4]], np.float32)
    got = np.stack(T.bilinear(jnp.asarray(TEXELS), jnp.asarray(uv[:, 0]), jnp.asarray(uv[:, 1]), wrap), -1)
    want = np.stack([by_hand(TEXELS, u, v, wrap) for u, v in uv.astype(np.float64)])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)  # float32 weights on values up to ~230
    # at a texel centre the lookup is that texel: (u, v) = (1/6, 7/8) is row 0, column 0
    np.testing.assert_allclose(got[1], TEXELS[0, 0], rtol=1e-6)


def test_wrap_and_clamp_differ_only_across_the_edge():
    u = jnp.asarray([0.01, 0.5])
    v = jnp.asarray([0.5, 0.5])
    rep = np.stack(T.bilinear(jnp.asarray(TEXELS), u, v, "repeat"), -1)
    cla = np.stack(T.bilinear(jnp.asarray(TEXELS), u, v, "clamp"), -1)
    # u = 0.01 on a 3-wide image: x = -0.47, so repeat blends the last column in (weight 0.47), clamp holds column 0
    rows = 0.5 * (TEXELS[1] + TEXELS[2])  # v = 0.5 sits halfway between rows 1 and 2
    np.testing.assert_allclose(rep[0], 0.47 * rows[2] + 0.53 * rows[0], rtol=1e-5)
    np.testing.assert_allclose(cla[0], rows[0], rtol=1e-5)
    np.testing.assert_allclose(rep[1], cla[1], rtol=1e-6)  # inside, the two agree


def test_png_textures_decode_srgb_for_colours_and_not_for_data(tmp_path):
    import imageio.v3 as iio

    pixels = np.array([[[0, 10, 128], [188, 255, 64]]], np.uint8)
    iio.imwrite(tmp_path / "t.png", pixels)
    colour = np.asarray(T.load_texture(tmp_path / "t.png").texels)
    data = np.asarray(T.load_texture(tmp_path / "t.png", colour=False).texels)
    c = pixels / 255.0
    srgb = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)  # IEC 61966-2-1, written out
    np.testing.assert_allclose(colour, srgb, rtol=1e-6, atol=1e-7)  # float32 of a float64 formula
    np.testing.assert_allclose(data, c, rtol=1e-6)


def test_checkerboard_alternates_by_square():
    tex = T.checkerboard((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), squares=(4, 2))
    u = jnp.asarray([0.1, 0.3, 0.1, 0.3])
    v = jnp.asarray([0.1, 0.1, 0.6, 0.6])
    r = np.asarray(T.evaluate(tex, u, v)[0])
    np.testing.assert_array_equal(r, [1.0, 0.0, 0.0, 1.0])  # squares (0,0) even, (1,0) odd, (0,1) odd, (1,1) even


def test_bad_bindings_name_the_field():
    scene = jaxrt.get_preset("fig02", 8, 8).scene
    with pytest.raises(SceneError, match="material row"):
        T.with_textures(scene, {(99, "albedo"): T.checkerboard(0.1, 0.2)})
    with pytest.raises(SceneError, match="unknown parameter"):
        T.with_textures(scene, {(0, "colour"): T.checkerboard(0.1, 0.2)})
    with pytest.raises(SceneError, match="1-channel texture for a parameter of size 3"):
        T.with_textures(scene, {(0, "albedo"): T.checkerboard(0.1, 0.2)})
    with pytest.raises(SceneError, match="wrap"):
        T.image_texture(TEXELS, wrap="mirror")


def test_textured_albedo_renders_and_gradients_reach_the_texels():
    """fig02 is flat shading: a pixel is its hit's albedo, so a texture on the floor shows exactly its lookups."""
    p = jaxrt.get_preset("fig02", 16, 16)
    base = np.asarray(jaxrt.render(p.scene, p.camera, p.settings))
    floor_colour = np.asarray(p.scene.materials.albedo[0])
    tex = T.image_texture(np.random.default_rng(0).uniform(0.1, 0.9, (4, 6, 3)))
    render = jax.jit(lambda texels: jaxrt.render(
        T.with_textures(p.scene, {(0, "albedo"): T.ImageTexture(texels, tex.uv_scale, "repeat")}),
        p.camera, p.settings))
    # a constant texture equal to the albedo: the same image (bilinear weights sum to 1 up to float32 rounding)
    flat = render(jnp.broadcast_to(jnp.asarray(floor_colour), (4, 6, 3)))
    np.testing.assert_allclose(np.asarray(flat), base, atol=1e-6)

    image = np.asarray(render(tex.texels))
    floor = np.any(image != base, axis=-1)
    assert 10 < floor.sum() < 16 * 16 // 2  # the floor changed colour, and only the floor
    grad = jax.grad(lambda t: render(t).sum())(tex.texels)
    # each floor pixel's channel is a convex blend of texels: d(sum)/d(texels) sums to one per floor pixel and channel
    assert float(grad.sum()) == pytest.approx(3 * floor.sum(), rel=1e-5)
    assert np.count_nonzero(np.asarray(grad)) > 3 * 6  # many texels are seen, not one
