"""The jaxrt command: every format written and read back; each bad argument its error."""

import subprocess
import sys

import numpy as np
import pytest

import jaxrt
from jaxrt.cli import main
from jaxrt.io import load_image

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
        import os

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
