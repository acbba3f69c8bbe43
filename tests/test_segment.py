"""``irujax segment``: masks against a float64 NumPy reference, outputs, bad input."""

import json

import numpy as np
import pytest
from PIL import Image

from irujax import segment
from irujax.cli import main
from irujax.export import masks
from irujax.models import CAMERA_MEAN, CAMERA_STD
from irujax.segment import split_network
from tests import pipeline_scene as scene


def _reference_mask(image: np.ndarray, rows: tuple[float, float], min_conf: float):
    """float64 NumPy: the fixed camera net's logits, softmax, argmax, unsure -> 0."""
    thr = (180.0 / 255.0 - CAMERA_MEAN[0]) / CAMERA_STD[0]
    r = (image[..., 0].astype(np.float64) / 255.0 - CAMERA_MEAN[0]) / CAMERA_STD[0]
    paint = 30.0 * (r - thr)
    v = np.arange(image.shape[0])[:, None] + 0.5
    band = np.broadcast_to((v >= rows[0]) & (v <= rows[1]), paint.shape)
    z = np.zeros_like(paint)
    logits = np.stack([z, np.where(band, -10.0, paint), np.where(band, paint, -10.0), z - 10],
                      -1)  # fmt: skip
    e = np.exp(logits - logits.max(-1, keepdims=True))
    p = e / e.sum(-1, keepdims=True)
    mask = p.argmax(-1)
    mask[p.max(-1) < min_conf] = 0
    return mask, p.max(-1)


def test_segment_image_matches_reference():
    cal = scene.calibration(320, 180)
    img = scene.render_image(cal)
    rng = np.random.default_rng(0)
    img = np.clip(img.astype(int) + rng.integers(-60, 60, img.shape), 0, 255).astype(np.uint8)
    rows = scene.stop_line_rows(cal)
    net = split_network(scene.FixedCameraNet(rows), {"input_size": [320, 180]})
    seg = segment.segment_image(net, img, min_confidence=0.7)
    ref_mask, ref_conf = _reference_mask(img, rows, 0.7)
    # float32 vs float64 may flip a pixel right at a class or confidence boundary
    assert np.mean(seg.mask != ref_mask) < 1e-3
    np.testing.assert_allclose(seg.confidence, ref_conf, atol=1e-4)
    assert np.mean(ref_mask == 1) > 0.001  # the dividers are in view (140 pixels)
    fr = seg.class_fractions()
    assert abs(sum(fr.values()) - 1.0) < 1e-5
    assert fr["lane_divider"] == pytest.approx(np.mean(ref_mask == 1), abs=1e-3)


def test_segment_image_at_other_resolution_keeps_input_size():
    cal = scene.calibration(160, 90)
    img = scene.render_image(cal)
    net = split_network(scene.FixedCameraNet((0.0, 0.0)), {"input_size": [80, 45]})
    seg = segment.segment_image(net, img, min_confidence=0.5)
    assert seg.mask.shape == (90, 160) and seg.probabilities.shape == (90, 160, 4)
    np.testing.assert_allclose(seg.probabilities.sum(-1), 1.0, atol=1e-5)
    # the resized decision agrees with the full-resolution one away from the paint's edges
    full = segment.segment_image(
        split_network(scene.FixedCameraNet((0.0, 0.0)), {"input_size": [160, 90]}), img,
        min_confidence=0.5)
    assert np.mean(seg.mask == full.mask) > 0.97


def test_overlay_and_unique_names():
    mask = np.array([[0, 1], [2, 3]], np.uint8)
    base = np.full((2, 2, 3), 100, np.uint8)
    ov = masks.overlay(base, mask, alpha=0.5)
    assert ov[0, 0].tolist() == [100, 100, 100]
    np.testing.assert_array_equal(ov[1, 1], np.rint(0.5 * 100 + 0.5 * np.array([30, 100, 255])))
    assert masks.unique_names(["x", "x", "x"]) == ["x", "x-2", "x-3"]


@pytest.fixture
def tiny_camera(monkeypatch):
    """The fixed camera net at 32 x 24 stands in for the shipped one (no checkpoint I/O)."""
    net = split_network(scene.FixedCameraNet((0.0, 0.0)), {"input_size": [32, 24]})
    monkeypatch.setattr("irujax.mapping.load_network", lambda spec, branch: net)
    return net


def test_cli_segment_writes_masks_at_input_resolution(tmp_path, tiny_camera):
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(1)
    Image.fromarray(rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)).save(photos / "a.png")
    Image.fromarray(rng.integers(0, 255, (20, 24, 3), dtype=np.uint8)).save(photos / "b.jpg")
    (photos / "notes.txt").write_text("not an image")
    out = tmp_path / "seg"
    code = main(["segment", str(photos), str(photos / "a.png"), "--out", str(out), "-q"])
    assert code == 0
    rep = json.loads((out / "segment.json").read_text())
    assert [i["input"].split("/")[-1] for i in rep["inputs"]] == ["a.png", "b.jpg", "a.png"]
    assert (out / ".irujax-output").is_file()
    for name, (w, h) in (("a", (40, 30)), ("b", (24, 20)), ("a-2", (40, 30))):
        mask = np.asarray(Image.open(out / f"{name}.mask.png"))
        assert mask.shape == (h, w) and mask.dtype == np.uint8 and mask.max() <= 3
        assert Image.open(out / f"{name}.overlay.png").size == (w, h)
    # the written mask is the library's decision
    net = tiny_camera
    rgb = np.asarray(Image.open(photos / "a.png").convert("RGB"))
    seg = segment.segment_image(net, rgb, min_confidence=0.5)
    np.testing.assert_array_equal(np.asarray(Image.open(out / "a.mask.png")), seg.mask)
    conf = np.asarray(Image.open(out / "a.confidence.png"))
    np.testing.assert_array_equal(conf, np.rint(255 * seg.confidence).astype(np.uint8))


@pytest.mark.parametrize("case", ["missing", "corrupt", "empty_dir"])
def test_cli_segment_bad_input_one_line(tmp_path, tiny_camera, capsys, case):
    target = tmp_path / "in"
    if case == "corrupt":
        target = tmp_path / "broken.jpg"
        target.write_bytes(b"\xff\xd8\xff\xe0 truncated")
    elif case == "empty_dir":
        target.mkdir()
    out = tmp_path / "seg"
    code = main(["segment", str(target), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and err[0].startswith("irujax: error: ") and str(target) in err[0]
    assert not out.exists()
