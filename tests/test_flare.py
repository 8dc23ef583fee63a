"""Lens flare (jaxrt.flare): the starburst is the aperture's diffraction pattern, the pass moves light and makes none."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from jaxrt import flare as F
from jaxrt.flare import AIRY_ZERO, PUPIL_FILL, Flare, FlareError, lens_flare, parse_flare, starburst_pattern

#: Small kernels keep the tests cheap: a 128 pupil and 4 bands build in well under a second.
SMALL = dict(pupil=128, bands=4)


def spike_angles(blades: int, rotation: float, size: int = 256) -> np.ndarray:
    """Angles (radians, [0, 2 pi)) of the starburst's angular maxima, from the log-intensity averaged over radii.

    Radii from 3 Airy zeros (past the central lobe) to 0.4 of the grid;
    a maximum is the largest value within +-1/8 of the spike spacing and
    stands out by more than half the profile's range above its median (the
    rings and the grid's own faint streaks stay below that)."""
    p = starburst_pattern(blades, size, rotation)
    c = size // 2
    th = np.linspace(0, 2 * np.pi, 2880, endpoint=False)
    r = np.arange(3 * AIRY_ZERO / PUPIL_FILL, 0.4 * size)
    yy, xx = c + r[:, None] * np.sin(th)[None], c + r[:, None] * np.cos(th)[None]
    prof = np.log(map_coordinates(p, [yy.ravel(), xx.ravel()], order=1).reshape(yy.shape) + 1e-30).mean(0)
    w = len(th) // (8 * blades)
    neighbours = np.stack([np.roll(prof, s) for s in range(-w, w + 1)])
    med = np.median(prof)
    return th[(prof >= neighbours.max(0)) & (prof > med + 0.5 * (prof.max() - med))]


@pytest.mark.parametrize("blades", [3, 4, 5, 6, 7, 8])
def test_starburst_has_n_spikes_for_even_n_and_2n_for_odd(blades):
    rotation = 11.0
    found = spike_angles(blades, rotation)
    # spikes run along the edge normals rot + (2k + 1) pi / N and their opposites (the pattern is centrosymmetric);
    # for even N opposite edges are parallel, so the 2N directions coincide in pairs
    normals = math.radians(rotation) + (2 * np.arange(blades) + 1) * np.pi / blades
    expected = np.unique(np.round(np.mod(np.concatenate([normals, normals + np.pi]), 2 * np.pi), 6))
    assert len(found) == (blades if blades % 2 == 0 else 2 * blades)
    assert len(expected) == len(found)
    gap = np.abs(np.angle(np.exp(1j * (found[:, None] - expected[None, :])))).min(1)
    assert gap.max() < math.radians(1.0)  # the 2880-step angle grid resolves 0.125 degrees; 1 degree is a clear match


def hdr_frame(h=40, w=48, seed=0):
    """A dim frame with bright sources, two at the edges and one in a corner (where kernels leave the frame)."""
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.0, 0.8, (h, w, 3)).astype(np.float32)
    img[5, 7] = (300.0, 200.0, 80.0)
    img[h - 1, w // 2] = (40.0, 60.0, 90.0)
    img[0, w - 1] = 500.0
    img[h // 2 : h // 2 + 3, w // 3 : w // 3 + 4] = 5.0
    return img


@pytest.mark.parametrize("downsample, ghost_radius", [(1, 0.06), (2, 0.06), (1, 0.3)])
def test_flare_conserves_every_channels_flux(downsample, ghost_radius):
    img = hdr_frame()
    flare = Flare(strength=0.8, downsample=downsample, ghost_radius=ghost_radius, **SMALL)
    if ghost_radius == 0.3:  # a 14-pixel disc: the ghosts are blurred on a grid twice coarser, and resized back
        assert F.flare_kernels(flare, *img.shape[:2])["ghost_grid"] == (20, 24)
    out = np.asarray(lens_flare(img, flare), np.float64)
    before, after = img.astype(np.float64).sum((0, 1)), out.sum((0, 1))
    # float32 FFTs and sums over ~2000 pixels of values up to 500: ~1e-7 relative each; 2e-6 leaves a margin
    np.testing.assert_allclose(after, before, rtol=2e-6)
    assert np.all(np.isfinite(out)) and out.min() >= 0.0
    moved = np.abs(out - img).sum()
    assert moved > 0.1 * 0.8 * F.bright_light(jnp.asarray(img), 1.0).sum()  # it did move light, far from nothing


def test_starburst_and_halo_are_the_normalised_convolution_computed_directly():
    # the FFT pass against the sum written out in float64: out(q) = sum_p B(p) K(q - p) / W(p), W(p) the
    # kernel's share inside the frame (threshold 0: all light is bright; strength 1: all of it moves)
    img = hdr_frame(h=20, w=24)
    flare = Flare(threshold=0.0, strength=1.0, starburst=0.7, halo=0.3, ghosts=0.0, downsample=1, **SMALL)
    k = F.flare_kernels(flare, 20, 24)
    kernel = 0.7 * k["star_kernel"] + 0.3 * k["halo_kernel"]
    r = kernel.shape[0] // 2
    assert r >= 23  # the kernels reach across the whole 20 x 24 frame, so every window below is in range
    b = img.astype(np.float64)
    expected = np.zeros_like(b)
    for y, x in np.ndindex(20, 24):
        window = kernel[r - y : r - y + 20, r - x : r - x + 24]  # K(q - p) for q in the frame
        expected += b[y, x] * window / window.sum((0, 1))
    out = np.asarray(lens_flare(img, flare), np.float64)
    # float32 FFTs of values up to 500 leave ~1e-7 of the brightest source; 1e-5 of it is a wide margin
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-5 * b.max())


def test_flare_below_threshold_leaves_the_frame_unchanged():
    img = hdr_frame()
    out = lens_flare(img, Flare(threshold=float(img.max()) * 2, **SMALL))
    np.testing.assert_array_equal(np.asarray(out), img)  # nothing bright: B = 0 exactly, so image + 0


def test_each_share_alone_conserves_flux_and_ghosts_land_through_the_centre():
    h, w = 40, 48
    img = np.zeros((h, w, 3), np.float32)
    img[8, 10] = 100.0
    for shares in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
        f = Flare(threshold=0.0, strength=1.0, starburst=shares[0], halo=shares[1], ghosts=shares[2],
                  ghost_scales=(-1.0,), ghost_tints=((1.0, 1.0, 1.0),), ghost_radius=0.0, downsample=1, **SMALL)
        out = np.asarray(lens_flare(img, f), np.float64)
        np.testing.assert_allclose(out.sum((0, 1)), 100.0 * h * w / (h * w), rtol=2e-6)  # as above
    # s = -1, no blur: the point source lands on its mirror image through the centre (48 - 1 - 10, 40 - 1 - 8)
    assert np.unravel_index(out[..., 1].argmax(), (h, w)) == (h - 1 - 8, w - 1 - 10)
    np.testing.assert_allclose(out[h - 1 - 8, w - 1 - 10], 100.0, rtol=1e-5)  # a one-pixel disc: all of it


@pytest.mark.parametrize("scale", [-1.0, -0.37, 0.5, 1.0])
def test_axis_maps_and_resizes_keep_every_pixels_light(scale):
    for n in (7, 40):
        rows, weights = F._axis_map(n, scale)
        dense = np.zeros((n, n))
        np.add.at(dense, (np.repeat(np.arange(n), rows.shape[1]), rows.ravel()), weights.ravel())
        np.testing.assert_allclose(dense.sum(0), 1.0, rtol=1e-6)  # float32 weights
    for n_in, n_out in ((40, 20), (41, 21), (20, 40), (21, 41)):
        rows, weights = F._axis_resize(n_in, n_out)
        dense = np.zeros((n_out, n_in))
        np.add.at(dense, (np.repeat(np.arange(n_out), rows.shape[1]), rows.ravel()), weights.ravel())
        np.testing.assert_allclose(dense.sum(0), 1.0, rtol=1e-6)
    # a whole-factor reduction takes the reshape path: the same sums as the box filter's rows
    x = np.random.default_rng(1).uniform(size=(40, 48, 3)).astype(np.float32)
    rows_path = F._apply_rows(F._apply_rows(jnp.asarray(x), F._axis_resize(40, 20), 0), F._axis_resize(48, 12), 1)
    np.testing.assert_allclose(np.asarray(F._resize(jnp.asarray(x), 20, 12)), np.asarray(rows_path), rtol=1e-6)


def test_flare_is_differentiable_with_finite_gradients():
    img = jnp.asarray(hdr_frame())

    def loss(image, threshold, strength):
        g = Flare(threshold=threshold, strength=strength, **SMALL)
        return jnp.sum(jnp.sqrt(lens_flare(image, g) + 1e-3))

    g_img, g_thr, g_str = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(img, 1.0, 0.3)
    assert bool(jnp.all(jnp.isfinite(g_img))) and np.isfinite(g_thr) and np.isfinite(g_str)
    # the output is affine in strength: d/ds equals the central difference exactly (up to float32 sums)
    h = 0.05
    fd = (loss(img, 1.0, 0.3 + h) - loss(img, 1.0, 0.3 - h)) / (2 * h)
    assert float(g_str) == pytest.approx(float(fd), rel=2e-2)  # the sqrt bends a little over +-h: 2 %


def test_flare_runs_under_an_outer_jit():
    img = jnp.asarray(hdr_frame())
    eager = lens_flare(img, Flare(**SMALL))
    jitted = jax.jit(lambda x, t: lens_flare(x, Flare(threshold=t, **SMALL)))(img, 1.0)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=1e-6, atol=1e-6)  # same program


def test_bad_flare_parameters_name_the_field():
    with pytest.raises(FlareError, match=r"flare\.blades"):
        lens_flare(np.zeros((8, 8, 3), np.float32), Flare(blades=2))
    with pytest.raises(FlareError, match=r"flare\.ghost_scales"):
        parse_flare("ghost_scales=-1.5:0.3")
    with pytest.raises(FlareError, match=r"flare\.strength"):
        parse_flare("strength=2")
    with pytest.raises(FlareError, match="KEY=VALUE"):
        parse_flare("spikes=6")
    assert parse_flare("blades=5,threshold=2").blades == 5
    assert len(parse_flare("ghost_scales=-0.5:0.3").ghost_tints) == 2
