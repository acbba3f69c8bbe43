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


def _upsample_reference(p: np.ndarray, H: int, W: int) -> np.ndarray:
    """float64 bilinear resize of (h, w, C) to (H, W): pixel centres kept, edges clamped."""
    def axis(n_out, n_in):
        src = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0, n_in - 1)
        i0 = np.floor(src).astype(int)
        return i0, np.minimum(i0 + 1, n_in - 1), src - i0

    r0, r1, tr = axis(H, p.shape[0])
    c0, c1, tc = axis(W, p.shape[1])
    tc = tc[None, :, None]
    top = p[r0][:, c0] * (1 - tc) + p[r0][:, c1] * tc
    bottom = p[r1][:, c0] * (1 - tc) + p[r1][:, c1] * tc
    return top * (1 - tr)[:, None, None] + bottom * tr[:, None, None]


def _multiscale_reference(net, image, scales, fusion, min_conf):
    """float64 NumPy: each scale's softmax (of the network's logits on that scale's input),
    resized to the largest scale, fused, argmax, unsure -> -1."""
    import jax

    from irujax.models import preprocess_camera

    w0, h0 = net.input_size
    W, H = w0 * max(scales), h0 * max(scales)
    probs = []
    for k in scales:
        x = preprocess_camera(image[None], size=(w0 * k, h0 * k))
        logits = np.asarray(jax.jit(segment._apply)(net, x)[0], np.float64)
        e = np.exp(logits - logits.max(-1, keepdims=True))
        probs.append(_upsample_reference(e / e.sum(-1, keepdims=True), H, W))
    probs = np.stack(probs)
    if fusion == "mean":
        p = probs.mean(0)
    else:
        p = np.concatenate([probs[..., :1].min(0), probs[..., 1:].max(0)], -1)
    p = p / p.sum(-1, keepdims=True)
    cls = p.argmax(-1)
    cls[p.max(-1) < min_conf] = -1
    return cls, p


@pytest.mark.parametrize("scales,fusion", [((1,), "mean"), ((1, 2), "mean"), ((1, 2), "max"),
                                           ((2, 3), "max")])  # fmt: skip
@pytest.mark.parametrize("jit", [True, False], ids=["jit", "eager"])
def test_multiscale_camera_classes_match_reference(scales, fusion, jit):
    import jax

    cal = scene.calibration(192, 108)
    img = scene.render_image(cal)
    rng = np.random.default_rng(2)
    img = np.clip(img.astype(int) + rng.integers(-30, 30, img.shape), 0, 255).astype(np.uint8)
    r0, r1 = scene.stop_line_rows(cal)
    rows = (r0 - 4.0, r1 + 4.0)  # a band of rows several pixels high is class 2
    # paint at red > 120: the thin lines stay paint at the half-size input too
    net = split_network(scene.FixedCameraNet(rows, threshold_rgb=120.0, height=108),
                        {"input_size": [96, 54]})  # fmt: skip
    fn = segment.segment_camera
    prob_fn = segment.camera_probabilities
    if jit:
        fn = jax.jit(fn, static_argnames=("min_confidence", "scales", "fusion"))
        prob_fn = jax.jit(prob_fn, static_argnames=("scales", "fusion", "size"))
    got = np.asarray(fn(net, img[None], min_confidence=0.6, scales=scales, fusion=fusion))[0]
    prob = np.asarray(prob_fn(net, img[None], scales=scales, fusion=fusion))[0]
    ref, ref_p = _multiscale_reference(net, img, scales, fusion, 0.6)
    assert got.shape == (54 * max(scales), 96 * max(scales))
    assert segment.class_map_size(net, scales) == (96 * max(scales), 54 * max(scales))
    np.testing.assert_allclose(prob, ref_p, atol=2e-5)
    # float32 vs float64 may flip a pixel right at a class or confidence boundary
    assert np.mean(got != ref) < 2e-3
    assert np.mean(ref == 1) > 0.001 and np.mean(ref == 2) > 0.0002  # paint in view
    if scales == (1, 2):  # the fusion matters here: the finer scale alone differs from it
        single = np.asarray(segment.segment_camera(net, img[None], min_confidence=0.6,
                                                   scales=(max(scales),)))[0]  # fmt: skip
        assert np.mean(single != ref) > 5 * np.mean(got != ref)


def test_camera_scales_by_modality_unless_given():
    from irujax.pipeline import PipelineConfig

    assert PipelineConfig(modality="camera").camera_scales == (1, 2)
    assert PipelineConfig(modality="fusion").camera_scales == (1,)
    given = segment.CameraParams(inference_scales=(1, 3))
    for m in ("camera", "fusion"):
        assert PipelineConfig(modality=m, camera=given).camera_scales == (1, 3)


def test_camera_params_reject_bad_scales():
    for bad in ((), (0,), (1, 1), (5,)):
        with pytest.raises(ValueError, match="inference_scales"):
            segment.CameraParams(inference_scales=bad)
    with pytest.raises(ValueError, match="scale_fusion"):
        segment.CameraParams(scale_fusion="median")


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
    from irujax.pipeline import PipelineConfig

    cfg = PipelineConfig()
    seg = segment.segment_image(net, rgb, min_confidence=0.5, scales=cfg.camera_scales,
                                fusion=cfg.camera.scale_fusion)  # fmt: skip
    assert rep["camera_scales"] == list(cfg.camera_scales)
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
