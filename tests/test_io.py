"""io.py: every format written and read back; atomic writes; clear errors."""

import numpy as np
import pytest

from jaxrt.io import ImageIOError, decode_srgb, encode_srgb, load_image, save_image


@pytest.fixture
def image():
    rng = np.random.default_rng(0)
    return rng.uniform(0, 1.2, (7, 5, 3)).astype(np.float32)  # > 1 exercises clipping


def test_npy_and_exr_round_trip_exactly(tmp_path, image):
    for suffix in (".npy", ".exr"):  # both store linear float32
        path = save_image(tmp_path / f"a{suffix}", image)
        np.testing.assert_array_equal(load_image(path), image)


def test_exr_is_a_real_openexr_file(tmp_path, image):
    path = save_image(tmp_path / "a.exr", image)
    assert path.read_bytes()[:4] == b"\x76\x2f\x31\x01"  # OpenEXR magic, not TIFF bytes


def test_png_is_srgb_8bit_within_quantisation(tmp_path, image):
    path = save_image(tmp_path / "a.png", image)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    back = load_image(path)
    # Half an 8-bit step (0.5/255 in sRGB) is worth the most linear change
    # at 1.0, where d(linear)/d(sRGB) = 2.4/1.055 = 2.275: 0.00446.
    np.testing.assert_allclose(back, np.clip(image, 0, 1), atol=0.0045)


def test_srgb_transfer_matches_the_standard():
    # IEC 61966-2-1: linear 0.0031308 -> 0.04045, linear 0.5 -> 0.7354, 0.18 -> 0.4613.
    np.testing.assert_array_equal(encode_srgb(np.array([0.0, 0.5, 1.0, 2.0, -1.0])), [0, 188, 255, 255, 0])
    np.testing.assert_allclose(decode_srgb(np.array([188])), [0.5029], atol=1e-4)


def test_srgb_transfer_is_colour_sciences_bit_for_bit():
    """jaxrt's NumPy transfer (no colour-science import per render) gives the
    very bits of colour-science's IEC 61966-2-1 functions, so no PNG changes."""
    from jaxrt.io import import_colour, srgb_eotf, srgb_oetf

    colour = import_colour()
    knee = 0.0031308
    linear = np.concatenate([np.linspace(0.0, 1.0, 200_001), np.nextafter(knee, [0.0, 1.0]), [knee]])
    np.testing.assert_array_equal(srgb_oetf(linear), colour.cctf_encoding(linear, function="sRGB"))
    encoded = np.concatenate([np.arange(256) / 255.0, np.linspace(0.0, 1.0, 200_001), [knee * 12.92]])
    np.testing.assert_array_equal(srgb_eotf(encoded), colour.cctf_decoding(encoded, function="sRGB"))
    # and so every 8-bit code and every encoded float32 image value on the way
    values = np.linspace(-0.5, 1.5, 100_003).astype(np.float32)
    expected = np.round(colour.cctf_encoding(np.clip(values.astype(np.float64), 0, 1), function="sRGB") * 255)
    np.testing.assert_array_equal(encode_srgb(values), expected.astype(np.uint8))


@pytest.mark.parametrize("name, message", [("a.jpg", "unknown image format '.jpg'"), ("a", "no suffix")])
def test_unknown_format(tmp_path, image, name, message):
    with pytest.raises(ImageIOError, match=message):
        save_image(tmp_path / name, image)


def test_missing_folder_and_folder_as_file(tmp_path, image):
    with pytest.raises(ImageIOError, match="does not exist"):
        save_image(tmp_path / "nope" / "a.png", image)
    (tmp_path / "d.png").mkdir()
    with pytest.raises(ImageIOError, match="is a folder"):
        save_image(tmp_path / "d.png", image)


def test_failed_write_leaves_no_partial_file(tmp_path):
    with pytest.raises(ImageIOError):
        save_image(tmp_path / "a.png", np.zeros((4, 4)))  # wrong shape
    assert list(tmp_path.iterdir()) == []


def test_new_files_respect_the_umask_and_replaced_files_keep_their_mode(tmp_path, image):
    import os
    import stat

    old = os.umask(0o027)
    try:
        for suffix in (".png", ".exr", ".npy"):
            path = save_image(tmp_path / f"u{suffix}", image)
            assert stat.S_IMODE(path.stat().st_mode) == 0o640, suffix  # 0o666 & ~0o027, not mkstemp's 0600
        os.umask(0o002)
        path = save_image(tmp_path / "g.png", image)
        assert stat.S_IMODE(path.stat().st_mode) == 0o664
        path.chmod(0o600)
        save_image(path, image)  # replacing a file keeps its mode, as cp does
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    finally:
        os.umask(old)
    from jaxrt.io import save_animation

    gif = save_animation(tmp_path / "a.gif", [image, image])
    assert stat.S_IMODE(gif.stat().st_mode) == 0o666 & ~old


def test_read_only_file_is_refused_and_left_alone(tmp_path, image):
    path = tmp_path / "ro.png"
    path.write_bytes(b"keep me")
    path.chmod(0o444)
    # Refused even for root (whom os.access lets write anywhere), as cp without -f does.
    with pytest.raises(ImageIOError, match="read-only; make it writable"):
        save_image(path, image)
    assert path.read_bytes() == b"keep me"
    assert [p.name for p in tmp_path.iterdir()] == ["ro.png"]  # no temporary left


def test_immutable_file_is_refused_and_left_alone(tmp_path, image):
    import shutil
    import subprocess

    path = tmp_path / "imm.png"
    path.write_bytes(b"keep me")
    if not shutil.which("chattr") or subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode:
        pytest.skip("chattr +i needs root and a file system with inode flags")
    try:
        with pytest.raises(ImageIOError, match="cannot be written"):
            save_image(path, image)
        assert path.read_bytes() == b"keep me"
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


def test_folder_without_room_for_files_is_refused(image):
    # /proc accepts no new files (even for root, for whom os.access says yes).
    with pytest.raises(ImageIOError, match="cannot create files in folder '/proc'"):
        save_image("/proc/x.png", image)


def test_encoding_in_blocks_matches_one_pass(monkeypatch):
    import jaxrt.io as io

    rng = np.random.default_rng(1)
    big = rng.uniform(-0.1, 1.3, (33, 31, 3)).astype(np.float32)
    big[0, 0] = [np.nan, np.inf, -np.inf]
    whole = encode_srgb(big)
    monkeypatch.setattr(io, "_ENCODE_BLOCK", 100)  # not a multiple of 3 or of a row
    np.testing.assert_array_equal(encode_srgb(big), whole)
    np.testing.assert_array_equal(whole[0, 0], [0, 255, 0])
    # Exposure: +1 stop doubles the linear value before encoding.
    np.testing.assert_array_equal(encode_srgb(big, exposure=1.0), encode_srgb(2 * big))


def test_png_exposure_scales_before_encoding_and_exr_stays_linear(tmp_path, image):
    png = load_image(save_image(tmp_path / "e.png", image, exposure=-1.0))
    np.testing.assert_allclose(png, np.clip(image / 2, 0, 1), atol=0.0045)  # half an 8-bit step, as above
    np.testing.assert_array_equal(load_image(save_image(tmp_path / "e.exr", image, exposure=-1.0)), image)


def test_no_colour_science_warning_without_matplotlib(tmp_path):
    """colour-science warns about a missing matplotlib on import; a base install has none."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['matplotlib'] = None\n"  # as on a base install
        "import jaxrt, numpy as np\n"
        f"jaxrt.save_image({str(tmp_path / 'w.png')!r}, np.full((2, 2, 3), 0.5))\n"
        f"print(jaxrt.load_image({str(tmp_path / 'w.png')!r})[0, 0, 0])\n"
    )
    proc = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert abs(float(proc.stdout) - 0.5) < 0.0045


def test_a_fifo_or_device_is_not_replaced(tmp_path, image):
    import os

    fifo = tmp_path / "pipe.png"
    os.mkfifo(fifo)
    with pytest.raises(ImageIOError, match="exists and is not a regular file"):
        save_image(fifo, image)
    assert fifo.is_fifo()
