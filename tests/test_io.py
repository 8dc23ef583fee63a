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
