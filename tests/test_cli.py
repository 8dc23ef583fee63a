"""The jaxrt command: every format written and read back; each bad argument its error."""

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jaxrt
from jaxrt import cli
from jaxrt.cli import main
from jaxrt.io import load_image
from jaxrt.parallel import RenderInterrupted

SIZE = ["--width", "12", "--height", "10"]


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_scenes_lists_every_preset_with_a_description(capsys):
    code, out, _ = run(capsys, "scenes")
    assert code == 0
    lines = out.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(jaxrt.PRESETS)
    assert all(len(line.split(maxsplit=1)[1]) > 10 for line in lines)


@pytest.mark.parametrize("suffix", [".png", ".exr", ".npy"])
def test_render_writes_each_format(tmp_path, capsys, suffix):
    out = tmp_path / f"fig14{suffix}"
    code, _, err = run(capsys, "render", "--scene", "fig14", *SIZE, "--out", str(out), "--no-cache")
    assert code == 0, err
    image = load_image(out)
    assert image.shape == (10, 12, 3)
    p = jaxrt.get_preset("fig14", 12, 10)
    expected = np.asarray(jaxrt.render(p.scene, p.camera, p.settings))
    if suffix == ".png":  # 8-bit sRGB: half a step is at most 0.0045 in linear terms
        np.testing.assert_allclose(image, np.clip(expected, 0, 1), atol=0.0045)
    else:
        np.testing.assert_array_equal(image, expected)


def test_method_flag_selects_the_triangle_test(tmp_path, capsys):
    a, b = tmp_path / "a.npy", tmp_path / "b.npy"
    assert run(capsys, "render", "--scene", "fig02", *SIZE, "--out", str(a), "--method", "inverse")[0] == 0
    assert run(capsys, "render", "--scene", "fig02", *SIZE, "--out", str(b), "--method", "moller-trumbore")[0] == 0
    # Flat colours: both methods pick the same triangle away from edges.
    assert (np.abs(np.load(a) - np.load(b)).max(-1) > 0).mean() < 0.05


@pytest.mark.parametrize(
    "args, message",
    [
        (["--scene", "nope"], "unknown scene 'nope'"),
        (["--width", "0"], "--width must be at least 1"),
        (["--height", "ten"], "--height must be a whole number"),
        (["--width", "100000"], "width: 100000 pixels is out of range"),
        (["--method", "cramer"], "invalid choice: 'cramer'"),
        (["--out", "x.jpg"], "unknown image format '.jpg'"),
        (["--out", "/nonexistent-folder/x.png"], "does not exist"),
        (["--max-bounces", "-1"], "--max-bounces must be 0 or more"),
        (["--min-weight", "2"], "--min-weight must be between 0 and 1"),
        (["--branching", "bfs"], "invalid choice: 'bfs'"),
        (["--spp", "100000000"], "spp: 100000000 is out of range"),
        (["--slots", "0"], "--slots must be at least 1"),
        (["--exposure", "nan"], "--exposure must be between -64 and 64 stops"),
        (["--exposure", "bright"], "--exposure must be a number of stops"),
        (["--aov", "depth,colour"], "argument --aov: unknown output 'colour'; give a comma-separated list"),
        (["--photons", "many"], "--photons must be a whole number"),
        (["--photon-passes", "0"], "--photon-passes must be at least 1"),
        (["--photon-radius", "wide"], "--photon-radius must be a number"),
        (["--photon-alpha", "inf"], "--photon-alpha must be a finite number"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(tmp_path, capsys, args, message):
    full = ["render", *SIZE, "--out", str(tmp_path / "x.png"), *args]
    code, out, err = run(capsys, *full)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1 and err.startswith("jaxrt: error: ")
    assert "Traceback" not in err


def test_bounce_flags_reach_the_renderer(tmp_path, capsys):
    a, b = tmp_path / "a.npy", tmp_path / "b.npy"
    base = ["render", "--scene", "fig29", *SIZE, "--no-progress"]
    assert run(capsys, *base, "--out", str(a), "--max-bounces", "0")[0] == 0
    assert run(capsys, *base, "--out", str(b), "--max-bounces", "5", "--branching", "stochastic",
               "--spp", "2", "--seed", "3", "--min-weight", "0.001", "--model", "physical")[0] == 0
    assert np.abs(np.load(a) - np.load(b)).max() > 1e-3


def test_unwritable_folder(tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        code, _, err = run(capsys, "render", *SIZE, "--out", str(folder / "x.png"))
        if os.geteuid() == 0:  # root writes anywhere; the check then rightly passes
            assert code == 0
        else:
            assert code == 2 and "not writable" in err
    finally:
        folder.chmod(0o700)


def test_console_script_runs_as_a_process(tmp_path):
    out = tmp_path / "c.png"
    proc = subprocess.run(
        [sys.executable, "-m", "jaxrt.cli", "render", *SIZE, "--out", str(out), "--no-progress"],
        capture_output=True, text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_size > 0
    bad = subprocess.run([sys.executable, "-m", "jaxrt.cli", "render", "--out", "x.gif"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


def test_frames_write_a_numbered_sequence_and_an_animation(tmp_path, capsys):
    from jaxrt.cli import fly_through

    base = ["render", "--scene", "fig02", "--width", "10", "--height", "8", "--no-progress"]
    assert run(capsys, *base, "--frames", "3", "--out", str(tmp_path / "f.npy"))[0] == 0
    frames = [np.load(tmp_path / f"f_{k:04d}.npy") for k in range(3)]
    p = jaxrt.get_preset("fig02", 10, 8)
    for frame, cam in zip(frames, fly_through(p.camera, 3)):
        np.testing.assert_allclose(frame, np.asarray(jaxrt.render(p.scene, cam, p.settings)), atol=1e-6)
    assert np.abs(frames[0] - frames[2]).max() > 0.1  # the camera moved
    assert run(capsys, *base, "--frames", "4", "--out", str(tmp_path / "f.gif"))[0] == 0
    import imageio.v3 as iio

    assert iio.imread(tmp_path / "f.gif", index=None).shape[:3] == (4, 8, 10)


# --------------------------------------------------------------------------
# Issue 21: bad input, faults and everyday use
# --------------------------------------------------------------------------

@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the command builds the scene or renders: errors must come first."""

    def fail(*args, **kwargs):
        pytest.fail("the command started work before refusing its arguments")

    monkeypatch.setattr(cli, "render_tiles", fail)
    monkeypatch.setattr(cli, "render_batch", fail)
    monkeypatch.setattr(jaxrt.scenes, "get_preset", fail)
    flags = os.environ.get("XLA_FLAGS")
    yield
    assert os.environ.get("XLA_FLAGS") == flags  # no devices requested either


@pytest.fixture
def fake_render(monkeypatch):
    """Replace the renderer by a constant grey frame (linear 0.25): fast, known values."""
    calls = []

    def render(scene, camera, settings, **kwargs):
        calls.append(settings)
        return np.full((camera.height, camera.width, 3), 0.25, np.float32)

    monkeypatch.setattr(cli, "render_tiles", render)
    return calls


def one_error_line(code, err, message):
    assert code == 2, err
    assert err.startswith("jaxrt: error: ") and len(err.strip().splitlines()) == 1, err
    assert message in err, err
    assert "Traceback" not in err


def warnings_of(err):
    return [line for line in err.splitlines() if line.startswith("jaxrt: warning: ")]


@pytest.mark.parametrize("suffix", [".png", ".exr"])
def test_ctrl_c_writes_the_partial_frame_beside_out_and_leaves_out_alone(tmp_path, capsys, monkeypatch, suffix):
    out = tmp_path / f"shot{suffix}"
    out.write_bytes(b"a good image from yesterday")
    done = np.zeros((10, 12), bool)
    done[:4] = True

    def interrupted(scene, camera, settings, **kwargs):
        raise RenderInterrupted(np.full((10, 12, 3), 0.25, np.float32), done)

    monkeypatch.setattr(cli, "render_tiles", interrupted)
    code, _, err = run(capsys, "render", *SIZE, "--out", str(out))
    assert code == 130
    assert out.read_bytes() == b"a good image from yesterday"
    partial = tmp_path / f"shot.partial{suffix}"
    assert f"48 of 120 pixels rendered" in err and str(partial) in err and "is unchanged" in err
    image = load_image(partial)
    atol = 0.0045 if suffix == ".png" else 0.0  # PNG: half an 8-bit step in linear terms; EXR exact
    np.testing.assert_allclose(image[:4], 0.25, atol=atol)
    np.testing.assert_allclose(image[4:], np.broadcast_to(cli.UNFINISHED, (6, 12, 3)), atol=atol)


def test_ctrl_c_during_antialiasing_and_without_an_old_file(tmp_path, capsys, monkeypatch):
    unsmoothed = np.zeros((10, 12), bool)
    unsmoothed[3, 3:6] = True

    def interrupted(scene, camera, settings, **kwargs):
        raise RenderInterrupted(np.full((10, 12, 3), 0.5, np.float32), np.ones((10, 12), bool), unsmoothed)

    monkeypatch.setattr(cli, "render_tiles", interrupted)
    code, _, err = run(capsys, "render", *SIZE, "-o", str(tmp_path / "a.npy"))
    assert code == 130 and "3 edge pixels keep their one-ray colour" in err
    assert not (tmp_path / "a.npy").exists()
    np.testing.assert_array_equal(np.load(tmp_path / "a.partial.npy"), 0.5)


def test_ctrl_c_before_any_tile_writes_nothing(tmp_path, capsys, monkeypatch):
    def interrupted(scene, camera, settings, **kwargs):  # e.g. during the first compile
        raise RenderInterrupted(np.zeros((10, 12, 3), np.float32), np.zeros((10, 12), bool))

    monkeypatch.setattr(cli, "render_tiles", interrupted)
    (tmp_path / "a.png").write_bytes(b"old")
    code, _, err = run(capsys, "render", *SIZE, "-o", str(tmp_path / "a.png"))
    assert code == 130 and "before any tile was finished; nothing written" in err and "is unchanged" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]
    assert (tmp_path / "a.png").read_bytes() == b"old"


def _immutable(path):
    if not shutil.which("chattr") or subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode:
        pytest.skip("chattr +i needs root and a file system with inode flags")


@pytest.mark.parametrize("case", ["proc", "missing folder", "read-only file", "immutable file"])
def test_unwritable_out_is_refused_before_any_work(tmp_path, capsys, no_work, case):
    target = {"proc": "/proc/x.png", "missing folder": str(tmp_path / "nope" / "x.png")}.get(case)
    if target is None:
        path = tmp_path / "x.png"
        path.write_bytes(b"keep")
        path.chmod(0o444) if case == "read-only file" else _immutable(path)
        target = str(path)
    try:
        code, _, err = run(capsys, "render", *SIZE, "--out", target)
        message = {"proc": "cannot create files in folder '/proc'", "missing folder": "does not exist",
                   "read-only file": "is read-only", "immutable file": "immutable"}[case]
        one_error_line(code, err, message)
        if case.endswith("file"):
            assert Path(target).read_bytes() == b"keep"
    finally:
        if case == "immutable file":
            subprocess.run(["chattr", "-i", target], check=True)


def test_numbered_frames_and_aov_files_are_checked_too(tmp_path, capsys, no_work):
    (tmp_path / "f_0001.png").write_bytes(b"keep")
    (tmp_path / "f_0001.png").chmod(0o444)
    code, _, err = run(capsys, "render", *SIZE, "--frames", "3", "--out", str(tmp_path / "f.png"))
    one_error_line(code, err, "f_0001.png' is read-only")
    (tmp_path / "s.depth.exr").mkdir()
    code, _, err = run(capsys, "render", *SIZE, "--aov", "depth", "--out", str(tmp_path / "s.png"))
    one_error_line(code, err, "s.depth.exr' is a folder")


def test_output_file_mode_follows_the_umask(tmp_path, capsys, fake_render):
    old = os.umask(0o077)
    try:
        assert run(capsys, "render", *SIZE, "--out", str(tmp_path / "m.png"))[0] == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "m.png").stat().st_mode) == 0o600  # 0o666 & ~0o077
    assert run(capsys, "render", *SIZE, "--out", str(tmp_path / "n.png"))[0] == 0
    assert stat.S_IMODE((tmp_path / "n.png").stat().st_mode) == 0o666 & ~old


def test_a_frame_larger_than_memory_is_refused_with_the_estimate(tmp_path, capsys, monkeypatch, no_work):
    from jaxrt import _memory

    monkeypatch.setattr(_memory, "available_bytes", lambda: 50 * 2**20)
    code, _, err = run(capsys, "render", "--width", "2000", "--height", "2000", "--out", str(tmp_path / "x.png"))
    # 4e6 pixels x (12 float32 image + 1 done mask + 7 PNG encoding) bytes = 76 MiB
    one_error_line(code, err, "--width/--height: a 2000x2000 frame needs about 76 MiB of host memory")
    assert "but 50 MiB is available; use a smaller --width/--height" in err
    w, h = map(int, err.split("(about ")[1].split()[0].split("x"))
    # The suggestion fits, with a margin (each side 0.9 of the largest that fits: 0.81 of the memory).
    assert 0.8 * 50 * 2**20 <= _memory.estimate_frame_bytes(w, h) <= 50 * 2**20


def test_frame_memory_estimate():
    from jaxrt._memory import available_bytes, check_fits, estimate_frame_bytes

    n = 100 * 50
    assert estimate_frame_bytes(100, 50) == n * (12 + 1 + 7)  # float32 image, done mask, 8-bit + Pillow copy
    assert estimate_frame_bytes(100, 50, fmt=".npy") == n * 13
    assert estimate_frame_bytes(100, 50, fmt=".exr", channels=4) == n * (12 + 1 + 12 + 2 * 4 * 4)
    # 3 frames in one batch: all kept, the batch twice in flight, three GIF frames encoded.
    assert estimate_frame_bytes(100, 50, fmt=".gif", frames=3) == n * (3 * 12 + 2 * 3 * 12 + 3 * 7)
    assert estimate_frame_bytes(32768, 32768) > 12 * 2**30  # the largest size: the image alone is 12 GiB
    meminfo = dict(line.split(":", 1) for line in open("/proc/meminfo"))
    total = int(meminfo["MemTotal"].split()[0]) * 1024
    assert 0 < available_bytes() <= total
    assert check_fits(64, 64) == estimate_frame_bytes(64, 64)


def test_too_many_devices_are_refused_before_jax_starts(tmp_path, capsys, monkeypatch, no_work):
    monkeypatch.setattr(cli.os, "cpu_count", lambda: 2)
    code, _, err = run(capsys, "render", *SIZE, "--devices", "3", "--out", str(tmp_path / "x.png"))
    one_error_line(code, err, "--devices: 3 is more than 2 (this machine has 2 cores)")
    assert "thread pool" in err and "use --devices 2 or fewer" in err
    monkeypatch.setattr(cli.os, "cpu_count", lambda: 512)
    code, _, err = run(capsys, "render", *SIZE, "--devices", "65", "--out", str(tmp_path / "x.png"))
    one_error_line(code, err, "--devices: 65 is more than 64 (the cap)")


def test_devices_with_frames_is_refused(tmp_path, capsys, no_work):
    code, _, err = run(capsys, "render", *SIZE, "--devices", "2", "--frames", "3", "--out", str(tmp_path / "f.png"))
    one_error_line(code, err, "--devices: --frames renders its frames in vmapped batches on one device")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--max-bounces", "5000"], "--max-bounces: 5000 is out of range"),
        (["--spp", "100000000"], "--spp: 100000000 is out of range"),
        (["--slots", "1000"], "--slots: 1000 is out of range"),
        (["--lights", "jittered:4"], "--lights: 'jittered:4' is not a light grid"),
        (["--photons", "10"], "--photons: 10 is out of range; use a whole number in 64..16777216"),
        (["--photon-radius", "-0.1"], "--photon-radius: -0.1 is out of range"),
        (["--photon-alpha", "1"], "--photon-alpha: 1.0 is out of range; use a number in (0, 1)"),
    ],
)
def test_settings_errors_name_the_flag(tmp_path, capsys, fake_render, args, message):
    code, _, err = run(capsys, "render", "--scene", "fig29", *SIZE, "--out", str(tmp_path / "x.png"), *args)
    one_error_line(code, err, message)
    assert err.startswith(f"jaxrt: error: {message}")  # the flag first, not the Python field name
    assert not fake_render


@pytest.mark.parametrize(
    "scene, args, warning",
    [
        ("fig29", ["--spp", "4"], "--spp 4 has no effect with tree branching (the scene's setting"),
        ("fig29", ["--branching", "stochastic", "--slots", "4"], "--slots 4 has no effect with stochastic branching"),
        ("fig17", ["--spp", "4"], "--spp has no effect: scene 'fig17' has no glass_fresnel material"),
        ("cornell", ["--max-bounces", "3", "--spp", "2"], "--max-bounces, --spp have no effect: scene 'cornell' "
                                                          "has no mirror or glass"),
        ("cornell", ["--exposure", "1", "--out", "EXR"], "--exposure has no effect on .exr"),
    ],
)
def test_flags_that_cannot_change_the_image_are_named_in_a_warning(tmp_path, capsys, fake_render, scene, args,
                                                                   warning):
    args = [str(tmp_path / "x.exr") if a == "EXR" else a for a in args]
    code, _, err = run(capsys, "render", "--scene", scene, *SIZE, "--out", str(tmp_path / "x.png"), *args)
    assert code == 0, err
    assert len(warnings_of(err)) == 1 and warning in warnings_of(err)[0], err
    assert len(fake_render) == 1  # rendered all the same


def test_flags_that_matter_give_no_warning(tmp_path, capsys, fake_render):
    base = ["render", "--scene", "fig29", *SIZE, "--out", str(tmp_path / "x.png")]
    assert run(capsys, *base, "--branching", "stochastic", "--spp", "4")[0] == 0
    assert run(capsys, *base, "--slots", "4", "--max-bounces", "3")[0] == 0
    assert warnings_of(capsys.readouterr().err) == []
    assert [(s.branching, s.spp, s.slots, s.max_bounces) for s in fake_render] == [
        ("stochastic", 4, 8, 20), ("tree", 1, 4, 3)]


def test_version(capsys):
    from importlib import metadata

    code, out, _ = run(capsys, "--version")
    assert code == 0
    assert out.startswith(f"jaxrt {metadata.version('jaxrt')} (jax {metadata.version('jax')}")
    assert cli.version() == "0.1.0"


def test_short_out_flag_and_png_exposure(tmp_path, capsys, fake_render):
    assert run(capsys, "render", *SIZE, "-o", str(tmp_path / "a.png"))[0] == 0
    assert run(capsys, "render", *SIZE, "-o", str(tmp_path / "b.png"), "--exposure", "1")[0] == 0
    assert run(capsys, "render", *SIZE, "-o", str(tmp_path / "c.exr"), "--exposure", "1")[0] == 0
    # Half an 8-bit step is at most 0.0045 in linear terms; the EXR keeps the linear 0.25 exactly.
    np.testing.assert_allclose(load_image(tmp_path / "a.png"), 0.25, atol=0.0045)
    np.testing.assert_allclose(load_image(tmp_path / "b.png"), 0.5, atol=0.0045)
    np.testing.assert_array_equal(load_image(tmp_path / "c.exr"), 0.25)


def test_aovs_as_exr_layers_and_as_files_beside_a_png(tmp_path, capsys):
    from jaxrt.aov import render_aovs
    from jaxrt.io import load_layers

    base = ["render", "--scene", "cornell", "--width", "16", "--height", "12", "--no-progress"]
    assert run(capsys, *base, "--aov", "depth,normal", "-o", str(tmp_path / "a.exr"))[0] == 0
    layers = load_layers(tmp_path / "a.exr")
    assert sorted(layers) == ["RGB", "depth", "normal"]
    p = jaxrt.get_preset("cornell", 16, 12)
    want = render_aovs(p.scene, p.camera, ("depth", "normal"))
    np.testing.assert_array_equal(layers["depth"], want["depth"])
    np.testing.assert_array_equal(layers["normal"], want["normal"])
    np.testing.assert_array_equal(layers["RGB"], load_image(tmp_path / "a.exr"))
    assert run(capsys, *base, "--aov", "albedo", "-o", str(tmp_path / "b.png"))[0] == 0
    np.testing.assert_array_equal(load_layers(tmp_path / "b.albedo.exr")["albedo"],
                                  render_aovs(p.scene, p.camera, ("albedo",))["albedo"])


@pytest.fixture
def fake_passes(monkeypatch):
    """Replace jaxrt.progressive.progressive by two passes of known images (0.25, then 0.5),
    then Ctrl-C if ``.interrupt``; ``.calls`` records what the CLI asked for."""
    from types import SimpleNamespace

    from jaxrt import progressive as module

    fake = SimpleNamespace(calls=[], interrupt=False)

    def passes(scene, camera, settings, seed=0, *, spp=None, seconds=None, callback=None, mesh=None):
        fake.calls.append(dict(settings=settings, spp=spp, seconds=seconds, devices=None if mesh is None else mesh.size))
        for k in (1, 2):
            yield module.Progress(np.full((camera.height, camera.width, 3), 0.25 * k, np.float32), k, k, 0.1 * k)
        if fake.interrupt:
            raise KeyboardInterrupt

    monkeypatch.setattr(module, "progressive", passes)
    return fake


def test_photon_flags_reach_the_photon_mapper_and_ctrl_c_keeps_the_estimate(tmp_path, capsys, fake_passes):
    base = ["render", "--scene", "fig29_caustics", *SIZE, "--no-progress"]
    code, _, err = run(capsys, *base, "-o", str(tmp_path / "a.npy"), "--photons", "1024", "--photon-passes", "3",
                       "--photon-radius", "0.02", "--photon-alpha", "0.5", "--time", "5", "--devices", "2")
    assert code == 0, err
    (call,) = fake_passes.calls
    s = call["settings"]
    assert (s.integrator, s.photons, s.photon_passes, s.photon_radius, s.photon_alpha) == (
        "photon", 1024, 3, 0.02, 0.5)
    assert (call["spp"], call["seconds"], call["devices"]) == (3, 5.0, 2)
    assert "2 passes of 1024 photons" in err
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), 0.5)  # the last estimate
    # --time alone: passes until the budget; Ctrl-C writes the estimate of the passes done
    fake_passes.interrupt = True
    code, _, err = run(capsys, *base, "-o", str(tmp_path / "b.npy"), "--time", "5")
    assert code == 130 and "interrupted: the estimate of 2 passes of 65536 photons" in err, err
    assert fake_passes.calls[-1]["spp"] is None and fake_passes.calls[-1]["devices"] is None
    np.testing.assert_array_equal(np.load(tmp_path / "b.npy"), 0.5)


def test_photon_flags_without_the_photon_mapper_are_named(tmp_path, capsys, fake_render, fake_passes):
    code, _, err = run(capsys, "render", "--scene", "fig29", *SIZE, "-o", str(tmp_path / "x.png"), "--photons", "128")
    assert code == 0 and "--photons has no effect with the auto integrator; add --integrator photon" in err, err
    code, _, err = run(capsys, "render", "--scene", "fig29_caustics", *SIZE, "-o", str(tmp_path / "x.png"),
                       "--spp", "4")
    assert code == 0 and "--spp has no effect on the photon mapper" in err, err
    assert len(fake_render) == 1 and len(fake_passes.calls) == 1
