"""Image reading: sniffed formats, conversions, corrupt data, size checks."""

import io

import numpy as np
import pytest
from PIL import Image

from irujax.errors import DataFormatError, MissingDataError
from irujax.io import encode_jpeg, image_size, read_image
from tests.io.builders import jpeg


def test_png_under_jpg_name_is_read_losslessly(tmp_path):
    a = np.random.default_rng(3).integers(0, 256, size=(7, 9, 3), dtype=np.uint8)
    p = tmp_path / "000001.jpg"
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    p.write_bytes(buf.getvalue())
    notes = []
    out = read_image(p, expected_size=(9, 7), notes=notes)
    assert np.array_equal(out, a)  # PNG: exact pixels
    assert notes and "PNG data under a .jpg name" in notes[0]


@pytest.mark.parametrize("mode", ["L", "RGBA", "P", "I;16"])
def test_conversions_to_rgb(tmp_path, mode):
    a = np.random.default_rng(4).integers(0, 256, size=(5, 6, 3), dtype=np.uint8)
    im = Image.fromarray(a)
    if mode == "I;16":
        g = np.arange(30, dtype=np.uint16).reshape(5, 6) * 2000
        im = Image.fromarray(g)
        assert im.mode == "I;16"
    else:
        im = im.convert(mode)
    p = tmp_path / "x.png"
    im.save(p)
    notes = []
    out = read_image(p, notes=notes)
    assert out.shape == (5, 6, 3) and out.dtype == np.uint8 and notes
    if mode == "L":
        gray = np.asarray(im)
        assert all(np.array_equal(out[..., c], gray) for c in range(3))
    if mode == "RGBA":
        assert np.array_equal(out, a)
    if mode == "I;16":
        ref = np.round(g.astype(np.float64) * 255.0 / 65535.0).astype(np.uint8)
        assert np.array_equal(out[..., 0], ref)


def test_jpeg_round_trip_and_determinism(tmp_path):
    yy, xx = np.mgrid[0:16, 0:24]
    a = np.stack([xx * 10, yy * 15, 255 - xx * 5], axis=2).astype(np.uint8)  # smooth: JPEG-friendly
    b1, b2 = encode_jpeg(a, quality=90), encode_jpeg(a.copy(), quality=90)
    assert b1 == b2 and b1[:3] == b"\xff\xd8\xff"
    p = tmp_path / "a.jpg"
    p.write_bytes(b1)
    out = read_image(p, expected_size=(24, 16))
    assert out.shape == (16, 24, 3)
    assert np.abs(out.astype(int) - a.astype(int)).mean() < 4  # lossy, but the same picture
    assert image_size(p) == (24, 16)
    with pytest.raises(ValueError):
        encode_jpeg(a[..., 0])


def test_corrupt_and_missing_images(tmp_path):
    good = jpeg(tmp_path / "g.jpg", 32, 24).read_bytes()
    cases = {
        "truncated": good[: len(good) // 2],
        "truncated by two bytes": good[:-2],
        "garbage": b"\xff\xd8\xff" + bytes(range(256)) * 3,
        "not an image": b"hello, world",
        "empty": b"",
    }
    for name, data in cases.items():
        p = tmp_path / f"{name}.jpg"
        p.write_bytes(data)
        with pytest.raises(DataFormatError) as e:
            read_image(p)
        assert e.value.path == p and "\n" not in str(e.value), name
    with pytest.raises(MissingDataError):
        read_image(tmp_path / "none.jpg")


def test_size_must_match_calibration(tmp_path):
    p = jpeg(tmp_path / "000003.jpg", 32, 24)
    with pytest.raises(DataFormatError) as e:
        read_image(p, expected_size=(1920, 1080), size_source="calib/camera_intrinsic/000003.json")
    assert e.value.field == "width/height" and e.value.path == p
    msg = str(e.value)
    assert "000003.jpg" in msg and "32x24" in msg and "width 1920, height 1080" in msg
    assert "calib/camera_intrinsic/000003.json" in msg
