"""antialias.py: eq. 10-11, the edge mask, the sample patterns, the supersampling pass (report §9).

Most tests drive :func:`jaxrt.antialias.supersample` with a synthetic
``trace`` (an analytic picture of a disc and a straight edge), so the
patterns and the bookkeeping are checked without compiling a scene; a few
render real presets at small sizes to check the renderer integration.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from skimage import filters

import jaxrt
from jaxrt import antialias as aa
from jaxrt.antialias import AntiAliasing
from jaxrt.render import render_antialiased, render_points

# --------------------------------------------------------------------------
# A synthetic scene: colour as a function of the image position
# --------------------------------------------------------------------------

DISC = (7.3, 8.1, 5.2)  # centre x, y and radius in pixels
EDGE = 14.0  # x + 0.7 y > EDGE is the bright side of a straight edge


def picture(px, py, xp=jnp):
    d = (px - DISC[0]) ** 2 + (py - DISC[1]) ** 2 < DISC[2] ** 2
    e = px + 0.7 * py > EDGE
    rgb = [xp.where(d, 0.9, 0.1), xp.where(e, 0.8, 0.2), xp.where(d & e, 1.0, 0.0)]
    return xp.stack(rgb, -1).astype(xp.float32)


def trace(px, py, pixel, sample):
    return picture(px, py)


def frame(width, height):
    """The synthetic picture sampled at pixel centres, as the renderer's first pass would."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    return jnp.asarray(picture(x + 0.5, y + 0.5, np))


# --------------------------------------------------------------------------
# Eq. 10 and eq. 11
# --------------------------------------------------------------------------


def test_grayscale_weights_are_ccir_601():
    w = np.asarray(aa.grayscale(jnp.eye(3)))
    np.testing.assert_array_equal(w, np.float32(aa.CCIR_601))
    # The report prints BT.601's Kr = 0.299, Kb = 0.114 to four places
    # (0.2989 = 0.299 less a rounding of the green weight): agreement to 1.1e-4.
    import colour

    kr, kb = colour.WEIGHTS_YCBCR["ITU-R BT.601"]
    np.testing.assert_allclose(w, [kr, 1 - kr - kb, kb], atol=1.1e-4)


def test_sobel_of_a_constant_image_is_zero():
    assert np.all(np.asarray(aa.sobel(jnp.full((7, 9), 0.37))) == 0)


def test_sobel_of_a_vertical_step_matches_the_hand_computed_value():
    # Columns 0-3 at 0.2, 4-8 at 0.5: for a pixel in column 3, eq. 11's right
    # column (p3, p6, p9) holds 0.5 and its left column 0.2, so
    # |Gx| = (1 + 2 + 1)(0.5 - 0.2) = 1.2 and Gy = 0; column 4 likewise; every
    # other column sees one value only, borders included (edges repeat).
    image = np.full((6, 9), 0.2, np.float32)
    image[:, 4:] = 0.5
    expected = np.zeros((6, 9), np.float32)
    expected[:, 3:5] = 1.2
    np.testing.assert_allclose(np.asarray(aa.sobel(image)), expected, atol=1e-6)  # float32 sums of 0.2 and 0.5


def test_sobel_of_one_bright_pixel_is_a_ring_of_twos():
    # The 8 neighbours of a single 1 each see it once with weight 2 (the four
    # beside it) or once in each of Gx and Gy with weight 1 (the diagonals);
    # the pixel itself is the centre p5, which eq. 11 does not use.
    image = np.zeros((5, 5), np.float32)
    image[2, 2] = 1
    expected = np.zeros((5, 5), np.float32)
    expected[1:4, 1:4] = 2
    expected[2, 2] = 0
    np.testing.assert_array_equal(np.asarray(aa.sobel(image)), expected)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_grayscale_and_sobel_agree_with_scikit_image(seed):
    rgb = np.random.default_rng(seed).random((23, 31, 3)).astype(np.float32)
    intensity = rgb.astype(np.float64) @ np.asarray(aa.CCIR_601)
    # scikit-image's directional Sobel divides the kernel by 4 (its [1, 2, 1]
    # smoothing sums to 1); its default mode="reflect" repeats the border
    # pixel, as eq. 11's border handling does here. Eq. 11 = 4 (|S0| + |S1|).
    expected = 4 * (np.abs(filters.sobel(intensity, axis=0)) + np.abs(filters.sobel(intensity, axis=1)))
    got = np.asarray(aa.sobel(aa.grayscale(rgb)))
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)  # float32 against float64


def test_threshold_is_on_intensities_in_0_1():
    # A straight vertical step of h gives 4 h: 0.5 selects steps above 1/8.
    def selected(h):
        image = np.zeros((6, 6, 3), np.float32)
        image[:, 3:] = h
        return np.asarray(aa.edge_mask(image)).any()

    assert selected(0.13) and not selected(0.12)
    # Values above 1 are clipped first, as the screen shows them: 1.0 next to 5.0 is no edge.
    image = np.ones((6, 6, 3), np.float32)
    image[:, 3:] = 5.0
    assert not np.asarray(aa.edge_mask(image)).any()


def test_edge_mask_picture_is_white_on_the_edges():
    mask = np.asarray(aa.edge_mask(frame(16, 16)))
    picture_ = np.asarray(aa.edge_image(mask))
    assert picture_.shape == (16, 16, 3)
    np.testing.assert_array_equal(picture_[mask], 1.0)
    np.testing.assert_array_equal(picture_[~mask], 0.0)
    assert 0.1 < mask.mean() < 0.7  # the disc's rim and the straight edge, not the flat parts


# --------------------------------------------------------------------------
# The scheme as a setting
# --------------------------------------------------------------------------


@pytest.mark.parametrize("text", ["none", "uniform", "jittered:2", "jittered:16", "adaptive:3", "jittered:1024:all"])
def test_scheme_text_round_trips(text):
    assert str(aa.parse_aa(text)) == text
    assert jaxrt.Settings(aa=text) == jaxrt.Settings(aa=aa.parse_aa(text))
    assert hash(jaxrt.Settings(aa=text)) == hash(jaxrt.Settings(aa=aa.parse_aa(text)))


@pytest.mark.parametrize("bad", ["jitered:16", "jittered", "jittered:0", "jittered:x", "adaptive:0", "adaptive:9",
                                 "uniform:8", "none:all", 16])
def test_bad_schemes_name_the_field(bad):
    with pytest.raises(jaxrt.SceneError, match=r"^aa: "):
        jaxrt.Settings(aa=bad)


def test_grid_shapes_of_the_report_counts():
    shapes = {n: aa.grid_shape(n) for n in (2, 4, 8, 16, 64)}
    # 2 and 8 are not squares: 1 row of 2 columns and 2 rows of 4 columns.
    assert shapes == {2: (1, 2), 4: (2, 2), 8: (2, 4), 16: (4, 4), 64: (8, 8)}


# --------------------------------------------------------------------------
# Sample patterns
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n", [2, 8, 16, 64, 9])
def test_jittered_samples_fall_in_their_cells_one_per_cell(n):
    rows, cols = aa.grid_shape(n)
    pixel = jnp.arange(2000)
    ox, oy = (np.asarray(o) for o in aa.jittered_offsets(n, 3, pixel))
    assert ox.shape == oy.shape == (2000, n)
    k = np.arange(n)
    # Cells as float32 intervals [c / cols, (c + 1) / cols): they tile [0, 1)
    # exactly, so "inside" needs no tolerance.
    lo_x, hi_x = np.float32(k % cols) / np.float32(cols), np.float32(k % cols + 1) / np.float32(cols)
    lo_y, hi_y = np.float32(k // cols) / np.float32(rows), np.float32(k // cols + 1) / np.float32(rows)
    assert np.all((lo_x <= ox) & (ox < hi_x) & (lo_y <= oy) & (oy < hi_y))
    # Stratification: the cells hit by a pixel's n samples are all n cells.
    col = (ox[..., None] >= np.float32(np.arange(cols)) / cols).sum(-1) - 1
    row = (oy[..., None] >= np.float32(np.arange(rows)) / rows).sum(-1) - 1
    cells = np.sort(row * cols + col, axis=1)
    np.testing.assert_array_equal(cells, np.broadcast_to(k, cells.shape))


def test_jittered_positions_are_uniform_within_cells_and_differ_between_pixels():
    ox, oy = (np.asarray(o) for o in aa.jittered_offsets(16, 0, jnp.arange(4096)))
    u = np.concatenate([(ox * 4) % 1, (oy * 4) % 1]).ravel()  # position inside the cell
    # 131072 draws: the mean of U(0, 1) has standard deviation 0.29 / 362 = 0.0008,
    # and each decile holds 10 % +- 0.08 %; 0.005 and 0.5 % are over 6 sigma.
    assert abs(u.mean() - 0.5) < 0.005
    np.testing.assert_allclose(np.histogram(u, bins=10, range=(0, 1))[0] / u.size, 0.1, atol=0.005)
    assert len({tuple(np.round(r, 6)) for r in ox[:100]}) == 100  # no pattern repeats from pixel to pixel


def test_jittered_positions_depend_on_seed_pixel_and_sample_only():
    pixels = jnp.asarray([5, 17, 123456, 2])
    ox, oy = aa.jittered_offsets(16, 9, pixels)
    alone = aa.jittered_offsets(16, 9, pixels[2:3])  # another batch: the same numbers
    np.testing.assert_array_equal(np.asarray(ox[2:3]), np.asarray(alone[0]))
    np.testing.assert_array_equal(np.asarray(oy[2:3]), np.asarray(alone[1]))
    other = aa.jittered_offsets(16, 10, pixels)[0]
    assert np.all(np.asarray(other) != np.asarray(ox))


def test_uniform_points_are_the_pixel_border():
    ox, oy = aa.uniform_offsets()
    points = set(zip(ox.tolist(), oy.tolist()))
    assert points == {(x, y) for x in (0, 0.5, 1) for y in (0, 0.5, 1)} - {(0.5, 0.5)}


# --------------------------------------------------------------------------
# The supersampling pass, on the synthetic picture
# --------------------------------------------------------------------------


def test_uniform_on_a_vertical_edge_is_the_hand_computed_average():
    # An edge at x = 5.3 in a 10-pixel-wide image, dark (0.1) left, bright (0.9)
    # right. Pixel 5's points: x = 5 (dark, 3 of them), 5.5 (bright: the 2 new
    # ones and the pixel's own ray), 6 (bright, 3): (3 * 0.1 + 6 * 0.9) / 9.
    def edge(px, py, pixel, sample):
        return jnp.repeat(jnp.where(px > 5.3, 0.9, 0.1)[:, None], 3, 1).astype(jnp.float32)

    y, x = np.mgrid[0:4, 0:10].astype(np.float32)
    base = edge(jnp.asarray(x + 0.5).ravel(), None, None, None).reshape(4, 10, 3)
    out = np.asarray(aa.supersample(base, AntiAliasing("uniform"), edge))
    np.testing.assert_allclose(out[:, 5], (3 * 0.1 + 6 * 0.9) / 9, rtol=1e-6)  # float32 sums
    # Pixel 4 is selected (its right neighbour differs) but wholly dark: unchanged.
    np.testing.assert_array_equal(out[:, 4], np.asarray(base)[:, 4])
    np.testing.assert_array_equal(out[:, 6], np.asarray(base)[:, 6])  # wholly bright except x = 6.0 > 5.3


@pytest.mark.parametrize("spec", ["uniform", "jittered:2", "jittered:8", "jittered:16", "jittered:64"])
def test_edge_pixels_are_the_average_of_their_samples(spec):
    spec = aa.parse_aa(spec)
    base = frame(16, 12)
    out, stats = aa.supersample(base, spec, trace, 7, return_stats=True)
    out, mask = np.asarray(out), np.asarray(aa.edge_mask(base))
    pixel = np.flatnonzero(mask)
    x0, y0 = (pixel % 16).astype(np.float32), (pixel // 16).astype(np.float32)
    if spec.scheme == "uniform":
        ox, oy = (np.broadcast_to(o, (pixel.size, 8)) for o in aa.uniform_offsets())
    else:
        ox, oy = (np.asarray(o) for o in aa.jittered_offsets(spec.samples, 7, jnp.asarray(pixel)))
    samples = picture(x0[:, None] + ox, y0[:, None] + oy, np)  # (P, n, 3)
    own = np.asarray(base).reshape(-1, 3)[pixel]
    everything = np.concatenate([own[:, None], samples], 1)
    expected = everything.astype(np.float64).mean(1)
    got = out.reshape(-1, 3)[pixel]
    # float32 sums of up to 65 terms in [0, 1]: each rounding is at most 6e-8.
    np.testing.assert_allclose(got, expected, atol=1e-6)
    # A convex combination: inside the samples' range (up to that rounding).
    assert np.all(got >= everything.min(1) - 1e-6) and np.all(got <= everything.max(1) + 1e-6)
    # Only the selected pixels changed, and each traced exactly its own samples.
    np.testing.assert_array_equal(out[~mask], np.asarray(base)[~mask])
    assert int(stats.pixels) == mask.sum() and int(stats.rays) == mask.sum() * spec.rays_per_pixel


def _adaptive_reference(x, y, own, depth, contrast):
    """Adaptive sampling of one pixel written as the report describes it: recursion on corners."""
    gray = lambda c: float(np.clip(c, 0, 1) @ np.asarray(aa.CCIR_601, np.float32))  # noqa: E731
    traced = set()
    n = 2**depth

    def colour(i, j):  # lattice point i (rows), j (columns), in 1 / n of a pixel
        if (i, j) == (n // 2, n // 2):
            return own  # the pixel's own ray
        traced.add((i, j))
        return picture(np.float32(x + np.float32(j) / n), np.float32(y + np.float32(i) / n), np)

    def cell(i, j, s, level):
        corners = [colour(i, j), colour(i, j + s), colour(i + s, j), colour(i + s, j + s)]
        g = [gray(c) for c in corners] + ([gray(own)] if level == 0 else [])
        if level < depth and max(g) - min(g) > contrast:
            h = s // 2
            return np.mean([cell(a, b, h, level + 1) for a, b in ((i, j), (i, j + h), (i + h, j), (i + h, j + h))], 0)
        return np.mean(corners, 0)

    return cell(0, 0, n, 0), len(traced)


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_adaptive_matches_the_recursive_description(depth):
    spec = AntiAliasing("adaptive", depth=depth)
    base = frame(16, 16)
    out, stats = aa.supersample(base, spec, trace, 0, chunk_size=512, return_stats=True)
    out, mask = np.asarray(out).reshape(-1, 3), np.asarray(aa.edge_mask(base)).ravel()
    own = np.asarray(base).reshape(-1, 3)
    refs = [_adaptive_reference(k % 16, k // 16, own[k], depth, spec.contrast) for k in np.flatnonzero(mask)]
    np.testing.assert_allclose(out[mask], np.stack([r[0] for r in refs]), atol=2e-7)  # float32 rounding
    # Every lattice point traced once per pixel: the recursion's set of distinct points.
    assert int(stats.rays) == sum(r[1] for r in refs)
    assert int(stats.rays) < mask.sum() * spec.rays_per_pixel  # flat cells were not cut
    np.testing.assert_array_equal(out[~mask], own[~mask])


@pytest.mark.parametrize("scheme", ["uniform", "jittered:16", "adaptive:3"])
def test_more_selected_pixels_than_a_batch_are_all_done(scheme):
    # chunk_size 64 makes batches of 4 (jittered:16), 8 (uniform) or 50
    # (adaptive:3) pixels, against 256 selected: several trips through the
    # loop, and the same image as one big batch.
    spec = aa.parse_aa(scheme + ":all")
    base = frame(16, 16)
    small, stats = aa.supersample(base, spec, trace, 4, chunk_size=64, return_stats=True)
    big = aa.supersample(base, spec, trace, 4, chunk_size=1 << 16)
    assert aa.batch_pixels(spec, 64) < 256 <= aa.batch_pixels(spec, 1 << 16)
    assert int(stats.pixels) == 256
    np.testing.assert_array_equal(np.asarray(small), np.asarray(big))
    if spec.scheme != "adaptive":
        assert int(stats.rays) == 256 * spec.rays_per_pixel


def test_supersampling_brings_a_straight_edge_close_to_its_coverage():
    # A vertical edge at x = 5.3: pixel 5 is 70 % bright. Jittered 64 (8 columns,
    # one sample in each column's 1/8 of the pixel) and adaptive:3 (1/8 lattice)
    # both resolve the edge to 1/8 of a pixel, so within 1/16 of the step (0.8).
    def edge(px, py, pixel, sample):
        return jnp.repeat(jnp.where(px > 5.3, 0.9, 0.1)[:, None], 3, 1).astype(jnp.float32)

    y, x = np.mgrid[0:8, 0:10].astype(np.float32)
    base = edge(jnp.asarray(x + 0.5).ravel(), None, None, None).reshape(8, 10, 3)
    exact = 0.1 + 0.7 * 0.8
    for spec in ("jittered:64", "adaptive:3"):
        out = np.asarray(aa.supersample(base, aa.parse_aa(spec), edge, 1))
        assert np.abs(out[:, 5] - exact).max() <= 0.8 / 16, spec
    assert abs(float(base[0, 5, 0]) - exact) > 0.2  # without it: the centre's 0.9


# --------------------------------------------------------------------------
# In the renderer
# --------------------------------------------------------------------------


def _interior(image):
    """Pixels whose 3x3 neighbourhood has one colour: a straight edge crossing the
    pixel would separate two of those nine centres, so these lie wholly inside one surface."""
    pad = np.pad(image, ((1, 1), (1, 1), (0, 0)), mode="edge")
    h, w = image.shape[:2]
    same = np.ones((h, w), bool)
    for dy in range(3):
        for dx in range(3):
            same &= (pad[dy : dy + h, dx : dx + w] == image).all(-1)
    return same


@pytest.mark.parametrize("scheme", ["uniform", "jittered:16", "adaptive:2"])
def test_a_pixel_inside_a_flat_surface_keeps_its_value_exactly(scheme):
    p = jaxrt.get_preset("fig02", 24, 24)  # flat colours: every ray on a surface returns its albedo
    base = np.asarray(jaxrt.render(p.scene, p.camera, p.settings))
    # ":all" supersamples every pixel, interior ones too (the edge mask would skip them).
    out = np.asarray(jaxrt.render(p.scene, p.camera, p.settings.replace(aa=scheme + ":all")))
    inside = _interior(base)
    assert inside.mean() > 0.3
    np.testing.assert_array_equal(out[inside], base[inside])
    assert (out[~inside] != base[~inside]).any()  # and the others did get new rays


def test_render_applies_the_scheme_and_traces_only_the_mask():
    p = jaxrt.get_preset("fig14", 24, 24)
    settings = p.settings.replace(aa="jittered:4")
    base = np.asarray(jaxrt.render(p.scene, p.camera, p.settings))
    out, stats = jax.jit(render_antialiased, static_argnames=("settings", "return_stats"))(
        p.scene, p.camera, settings, 0, return_stats=True
    )
    out, mask = np.asarray(out), np.asarray(aa.edge_mask(base))
    np.testing.assert_array_equal(np.asarray(jaxrt.render(p.scene, p.camera, settings)), out)
    np.testing.assert_array_equal(out[~mask], base[~mask])
    assert 0 < int(stats.pixels) == mask.sum() < mask.size / 2
    # Each selected pixel: its own ray and 4 jittered ones through render_points, averaged.
    pixel = np.flatnonzero(mask)
    ox, oy = aa.jittered_offsets(4, 0, jnp.asarray(pixel))
    px = (pixel % 24)[:, None] + np.asarray(ox)
    py = (pixel // 24)[:, None] + np.asarray(oy)
    sample = np.broadcast_to(np.arange(1, 5), px.shape)
    # Jitted: one program, where calling it op by op compiled some 180 small ones (~20 s cold).
    points = jax.jit(lambda *a: render_points(p.scene, p.camera, p.settings, *a[:3], 0, a[3]))
    colours = points(jnp.asarray(px.ravel(), jnp.float32), jnp.asarray(py.ravel(), jnp.float32),
                     jnp.asarray(np.repeat(pixel, 4)), jnp.asarray(sample.ravel()))
    expected = (base.reshape(-1, 3)[pixel] + np.asarray(colours).reshape(-1, 4, 3).sum(1)) / 5
    # Rays of a different batch shape may round differently (fused multiply-adds): 1e-6 of values near 1.
    np.testing.assert_allclose(out.reshape(-1, 3)[pixel], expected, atol=1e-6)


def test_same_image_for_any_chunk_size_and_device_count():
    # Jittered AA draws random positions per (seed, pixel, sample) only, so
    # chunks, batches, tiles and devices give the image bit for bit.
    # test_pinned's Cornell box at its size: the plain frame below is its program. The
    # tiles on one and on two devices share their device-0 programs (one chunk size);
    # the other chunk size is render()'s.
    p = jaxrt.get_preset("cornell", 48, 48)
    scene, camera = p.scene, p.camera
    settings = p.settings.replace(aa="jittered:16")
    images = {
        "chunk 65536": jaxrt.render(scene, camera, settings.replace(chunk_size=65536), 3),
        "chunk 1024": jaxrt.render(scene, camera, settings.replace(chunk_size=1024), 3),
        "tiles, 1 device": jaxrt.render_tiles(scene, camera, settings, seed=3, tile_size=256, progress=False),
        "tiles, 2 devices": jaxrt.render_tiles(scene, camera, settings, seed=3, tile_size=256, progress=False,
                                               devices=jax.devices()[:2]),
    }
    assert settings.chunk_size == 65536
    first = np.asarray(images.pop("chunk 65536"))
    for name, image in images.items():
        np.testing.assert_array_equal(np.asarray(image), first, err_msg=name)
    assert len(jax.devices()) == 2
    plain = np.asarray(jaxrt.render(scene, camera, p.settings, 3))
    assert (first != plain).any()  # the anti-aliased image is not the plain one


@pytest.mark.parametrize("scheme", ["uniform", "jittered:8"])
def test_every_pixel_in_one_pass_per_sample_equals_the_gathered_batches(scheme):
    """``:all`` traces sample k of every pixel in one pass; the masked path traces a
    batch of pixels' samples together. Same rays, so the same image up to the order
    of the sum (float32 rounding of values <= 1: 1e-6), for any chunking."""
    p = jaxrt.get_preset("fig16", 20, 20)  # a mirror: the samples go through the bounce loop
    spec = aa.parse_aa(scheme + ":all")
    settings = p.settings.replace(aa=spec)
    dense = np.asarray(jaxrt.render(p.scene, p.camera, settings))
    plain = p.settings.replace(aa="none")
    frame = jaxrt.render(p.scene, p.camera, plain)
    trace = lambda px, py, pixel, sample: render_points(p.scene, p.camera, plain, px, py, pixel, 0, sample)  # noqa: E731
    gathered = np.asarray(aa.supersample(frame, spec, trace, jnp.uint32(0), mask=jnp.ones((20, 20), bool)))
    np.testing.assert_allclose(dense, gathered, atol=1e-6)
    assert (dense != np.asarray(frame)).any()
    chunked = np.asarray(jaxrt.render(p.scene, p.camera, settings.replace(chunk_size=96)))
    np.testing.assert_array_equal(chunked, dense)
    tiles = jaxrt.render_tiles(p.scene, p.camera, settings, tile_size=128, progress=False, devices=jax.devices())
    np.testing.assert_array_equal(tiles, dense)


def test_presets_of_section_9():
    views = {name: jaxrt.get_preset(name, 8, 8) for name in ("fig22", "fig23", "fig24", "fig25", "fig27", "fig28")}
    assert {n: str(p.settings.aa) for n, p in views.items()} == {
        "fig22": "none", "fig23": "uniform", "fig24": "jittered:8", "fig25": "jittered:16",
        "fig27": "none", "fig28": "jittered:16",
    }
    fig17 = jaxrt.get_preset("fig17", 8, 8)
    for name in ("fig22", "fig25"):  # the zoomed-in view: moved forward and turned left
        c = views[name].camera
        assert float(c.position[2]) > float(fig17.camera.position[2]) + 1 and float(c.forward[0]) < -0.2
    np.testing.assert_array_equal(views["fig28"].camera.position, fig17.camera.position)
    assert views["fig28"].scene.materials.kinds == fig17.scene.materials.kinds


def test_cli_aa_flag(tmp_path, capsys):
    from jaxrt.cli import DEFAULT_TILE, main

    out = tmp_path / "a.npy"
    assert main(["render", "--scene", "fig14", "--width", "12", "--height", "10", "--out", str(out),
                 "--aa", "jittered:4", "--no-progress"]) == 0
    p = jaxrt.get_preset("fig14", 12, 10)
    # render_tiles at the CLI's tile size, as the CLI renders: its programs, not a third one
    # (render_tiles gives render()'s image bit for bit: test_same_image_for_any_chunk_size_...).
    expected = jaxrt.render_tiles(p.scene, p.camera, p.settings.replace(aa="jittered:4"), progress=False,
                                  tile_size=DEFAULT_TILE)
    np.testing.assert_array_equal(np.load(out), expected)
    capsys.readouterr()
    assert main(["render", "--scene", "fig14", "--out", str(out), "--aa", "jittered:0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--aa" in err and "jittered needs 1..4096 samples" in err


def test_pixel_functions_refuse_a_scheme_they_cannot_apply():
    # render_pixels (and render_sharded, built on it) sees pixels, not the
    # frame: an edge mask needs the frame, so asking for anti-aliasing there is
    # an error rather than an image quietly without it.
    from jaxrt import parallel

    p = jaxrt.get_preset("fig28", 8, 8)
    with pytest.raises(jaxrt.SceneError, match=r"^aa: jittered:16 needs the whole frame"):
        parallel.render_sharded(p.scene, p.camera, p.settings)
