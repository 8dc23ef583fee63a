"""Devices, tiles, batches and interruption (report §12)."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrt
from jaxrt import parallel, render
from jaxrt.parallel import RenderInterrupted

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("parallel")


@pytest.fixture(scope="module")
def fig29():
    return jaxrt.get_preset("fig29", 33, 31)  # odd sizes: padding on every path


def test_two_devices_are_available():
    assert jax.device_count() == 2  # tests/conftest.py sets up two CPU devices


@pytest.mark.parametrize("branching", ["tree", "stochastic"])
def test_tiles_on_one_and_two_devices_are_bit_identical(fig29, branching):
    p = fig29
    s = p.settings.replace(branching=branching, spp=2)
    # Tiles of 256, as test_tiles_deal_pixels_...: the tree ignores spp, so its one-device
    # tile program and its frame are that test's and the shard_map tests' (the same HLO,
    # loaded from the persistent cache); only device 1 compiles anew.
    one = jaxrt.render_tiles(p.scene, p.camera, s, tile_size=256, progress=False, seed=5)
    two = jaxrt.render_tiles(p.scene, p.camera, s, tile_size=256, progress=False, seed=5, devices=jax.devices())
    assert parallel.tile_plan(33 * 31, 256, 2) == (4, 256)  # 1023 pixels: the last tile is padded
    np.testing.assert_array_equal(one, two)
    # Tiles and chunks are whole numbers of vector steps (render.CHUNK_ALIGN),
    # so a pixel rounds the same wherever it falls: equal to render()'s frame too.
    np.testing.assert_array_equal(one, np.asarray(render(p.scene, p.camera, s, 5)))


@pytest.mark.parametrize("order", parallel.ORDERS)
@pytest.mark.parametrize("n_devices", [1, 2])
def test_shard_map_render_matches_the_single_device_frame(fig29, order, n_devices):
    p = fig29
    frame = np.asarray(render(p.scene, p.camera, p.settings))
    sharded = np.asarray(parallel.render_sharded(p.scene, p.camera, p.settings, mesh=parallel.make_mesh(n_devices), order=order))
    # The partitioned program may contract multiply-adds differently from
    # the single-device one; differences stay at float32 rounding of
    # colours of size ~1 accumulated over up to 20 bounces.
    np.testing.assert_allclose(sharded, frame, atol=1e-5)


def test_pixel_order_deals_every_pixel_once():
    ids = parallel.pixel_order(10, 3, "interleaved")
    assert len(ids) == 12 and set(ids) == set(range(10))
    np.testing.assert_array_equal(ids.reshape(3, 4)[0], [0, 3, 6, 9])  # device 0: every third pixel
    np.testing.assert_array_equal(parallel.pixel_order(10, 3, "contiguous")[:4], [0, 1, 2, 3])
    with pytest.raises(jaxrt.SceneError, match="order"):
        parallel.pixel_order(10, 2, "random")


def test_too_many_devices_says_how_to_get_them():
    with pytest.raises(jaxrt.SceneError, match="xla_force_host_platform_device_count=3"):
        parallel.make_mesh(3)


def test_batch_over_cameras_equals_one_frame_each():
    p = jaxrt.get_preset("fig14", 16, 16)
    cameras = [jaxrt.move(p.camera, forward=f) for f in (0.0, 0.7)] + [jaxrt.rotate_yaw(p.camera, 0.3)]
    batch = np.asarray(parallel.render_batch(p.scene, parallel.stack_cameras(cameras), p.settings))
    assert batch.shape == (3, 16, 16, 3)
    for frame, cam in zip(batch, cameras):
        np.testing.assert_allclose(frame, np.asarray(render(p.scene, cam, p.settings)), atol=1e-6)
    with pytest.raises(jaxrt.SceneError, match="one image size"):
        parallel.stack_cameras([p.camera, jaxrt.make_camera(8, 8)])


def test_batch_over_light_positions_with_vmap():
    p = jaxrt.get_preset("fig14", 12, 12)
    moved = jaxrt.move_light(p.scene, p.camera, right=0.3, down=0.3, forward=0.7)
    positions = jax.numpy.stack([p.scene.light.position, moved.light.position])

    def frame(position):
        light = p.scene.light.__class__(position=position, power=p.scene.light.power)
        return jaxrt.render_image(p.scene.replace(light=light), p.camera, p.settings)

    batch = np.asarray(jax.jit(jax.vmap(frame))(positions))
    np.testing.assert_allclose(batch[1], np.asarray(render(moved, p.camera, p.settings)), atol=1e-5)


def _ctrl_c_on_call(monkeypatch, name: str, call: int):
    """Make ``jaxrt.parallel.<name>`` raise KeyboardInterrupt on its ``call``-th call (Ctrl-C then)."""
    render_module = importlib.import_module("jaxrt.parallel")  # where render_tiles and its tile kernels live
    real = getattr(render_module, name)
    calls = []

    def flaky(*args):
        calls.append(1)
        if len(calls) == call:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(render_module, name, flaky)
    return render_module


def test_ctrl_c_returns_the_finished_tiles(monkeypatch):
    p = jaxrt.get_preset("fig14", 16, 16)  # the size of test_batch_over_cameras_...: its frame is compiled there
    render_module = _ctrl_c_on_call(monkeypatch, "render_tile", 3)
    with pytest.raises(RenderInterrupted) as info:
        render_module.render_tiles(p.scene, p.camera, p.settings, tile_size=64, progress=False)
    done = info.value.done
    # Four tiles of 64 pixels, dealt: tile k holds the pixels k, k + 4, ...
    # Tiles 0 and 1 finished before Ctrl-C came with the third call: they
    # are kept, nothing else is marked done.
    assert done.sum() == 128
    np.testing.assert_array_equal(done.reshape(-1), np.arange(256) % 4 < 2)
    full = np.asarray(render(p.scene, p.camera, p.settings))
    np.testing.assert_array_equal(info.value.image[done], full[done])


def test_tiles_deal_pixels_so_each_tile_gets_a_share_of_the_glass(fig29):
    """Tile k holds pixels k, k + T, ...: the costly region spreads over all tiles."""
    render_module = importlib.import_module("jaxrt.parallel")
    p = fig29
    tiles = render_module.render_tiles(p.scene, p.camera, p.settings, tile_size=256, progress=False)
    n = p.camera.width * p.camera.height
    np.testing.assert_array_equal(tiles, np.asarray(render(p.scene, p.camera, p.settings)))
    # Every tile has about the same number of pixels that see glass or a
    # mirror (those whose path goes past depth 0).
    ids = jnp.arange(n, dtype=jnp.int32)
    _, stats = jax.jit(lambda s, c: jaxrt.render_pixels(s, c, p.settings, ids, 0, return_stats=True))(p.scene, p.camera)
    deep = np.asarray(stats.depth) > 0
    n_tiles = -(-n // 256)
    per_tile = np.array([deep[k::n_tiles].sum() for k in range(n_tiles)])
    contiguous = np.array([deep[k * 256:(k + 1) * 256].sum() for k in range(n_tiles)])
    assert per_tile.max() - per_tile.min() <= 0.1 * per_tile.mean() + 2
    assert contiguous.max() - contiguous.min() > per_tile.max() - per_tile.min()


def test_ctrl_c_during_anti_aliasing_keeps_the_whole_frame(monkeypatch):
    # fig28 is fig17's view with anti-aliasing: without it, at 32 x 32 and its own chunk size,
    # its frame is the program test_whitted (smoked glass) and notebooks 08 and 09 compile;
    # frames do not depend on the chunk size (test_antialias, test_whitted).
    p = jaxrt.get_preset("fig28", 32, 32)
    s = p.settings.replace(aa="jittered:4", chunk_size=64)  # small batches: several of them
    render_module = _ctrl_c_on_call(monkeypatch, "supersample_tile", 2)
    plain = np.asarray(render(p.scene, p.camera, p.settings.replace(aa="none")))
    with pytest.raises(RenderInterrupted) as info:
        render_module.render_tiles(p.scene, p.camera, s, progress=False)
    stop = info.value
    assert stop.done.all()  # every pixel has at least its one-ray colour
    assert stop.unsmoothed.any()  # the batches after the interrupted one are still to do
    np.testing.assert_array_equal(stop.image[stop.unsmoothed], plain[stop.unsmoothed])
    smoothed = ~stop.unsmoothed & (stop.image != plain).any(-1)
    assert smoothed.any()  # the first batch was kept


def test_a_frame_of_one_tile_shows_a_progress_bar_when_it_runs_long(monkeypatch, capsys):
    """``progress=None``: any frame still running after PROGRESS_DELAY seconds shows a bar
    that ticks while its one tile runs. The tile is made to take 4 s (twice the delay)."""
    import time

    p = jaxrt.get_preset("fig14", 8, 8)
    real = parallel.render_tile
    monkeypatch.setattr(parallel, "render_tile", lambda *a: (time.sleep(4.0), real(*a))[1])
    parallel.render_tiles(p.scene, p.camera, p.settings)
    err = capsys.readouterr().err
    # Shown at 0 % while the tile runs (the ticker), then at 100 %.
    assert "render:   0%" in err and "render: 100%" in err
