"""``irujax adapt``: pseudo-labels on a hand-built scene with known paint, fine-tuning raises
the cross-modal agreement and resumes to the same weights, bad input."""

import jax
import numpy as np
import pytest
from flax import nnx

from irujax import adapt, models, segment
from irujax.stages import ground
from irujax.cli import main
from irujax.pipeline import PipelineConfig
from tests import pipeline_scene as scene

W, H = 160, 90


def _frame(seed: int, spacing: float = 0.1):
    rng = np.random.default_rng(seed)
    cal = scene.calibration(W, H)
    pts, inten = scene.lidar_points(rng, spacing=spacing)
    _, g = ground.fit_ground_plane(pts, np.ones(len(pts), bool), params=PipelineConfig().ground)
    return cal, scene.render_image(cal), pts, inten, np.asarray(g)


@pytest.fixture(scope="module")
def frames():
    return [_frame(s) for s in (0, 1)]


def _labels(cal, pts, inten, g):
    cls = scene.paint_class(pts[:, 0], pts[:, 1])  # the BEV classes, known here
    return adapt.pseudo_labels(pts, inten, g, cal.projection, (W, H), point_class=cls)


def test_pseudo_labels_on_known_paint(frames):
    cal, img, pts, inten, g = frames[0]
    lab = _labels(cal, pts, inten, g)
    paint_px = img[..., 0] > 200  # the rendered paint
    near_paint = paint_px.copy()  # a pixel at most one away from rendered paint
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        near_paint |= np.roll(paint_px, (dy, dx), axis=(0, 1))
    div = lab == 1
    assert div.sum() > 30
    assert np.mean(near_paint[div]) > 0.95  # divider labels sit on the paint
    bg = lab == 0
    assert bg.sum() > 500 and np.mean(~paint_px[bg]) > 0.97  # background off the paint
    # the box's pixels (points above the ground) are never labelled
    box = ~g
    q = np.c_[pts[box], np.ones(box.sum())] @ cal.projection.T
    u, v = (q[:, 0] / q[:, 2]).astype(int), (q[:, 1] / q[:, 2]).astype(int)
    inside = (q[:, 2] > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    assert inside.sum() > 100
    assert np.all(lab[v[inside], u[inside]] == adapt.IGNORE)
    # with no BEV class and no camera, paint is ignored rather than guessed
    none = adapt.pseudo_labels(pts, inten, g, cal.projection, (W, H),
                               point_class=np.zeros(len(pts), int))  # fmt: skip
    assert not np.isin(none, [1, 2, 3]).any() and np.array_equal(none == 0, lab == 0)


def _site(frames):
    imgs = np.stack([f[1] for f in frames])
    labs = np.stack([_labels(f[0], f[2], f[3], f[4]) for f in frames])
    pts = [(f[2], f[3], f[4], f[0].projection) for f in frames]
    return adapt.SiteData(imgs, labs, pts, tuple(str(i) for i in range(len(frames))))


def _tiny():
    model = models.build("unet", in_channels=3, rngs=nnx.Rngs(0), base=4, depth=1)
    meta = {"architecture": "unet", "sizes": {"base": 4, "depth": 1, "max_width": 256},
            "modality": "camera", "input_size": [W, H]}  # fmt: skip
    return model, meta


@pytest.mark.slow
def test_fine_tune_raises_agreement_and_resumes_exactly(frames, tmp_path):
    site = _site(frames)
    model, meta = _tiny()
    cfg = adapt.segnet_config(meta, init_from="", steps=20, batch_size=2, lr=2e-2, seed=0,
                              paint_weight=20.0)  # fmt: skip
    before = adapt.agreement_of(segment.split_network(model, meta), site, min_confidence=0.3)
    full, n, _ = adapt.fine_tune(model, cfg, site, tmp_path / "a", resume=False,
                                 time_budget_s=None)  # fmt: skip
    assert n == 20
    after = adapt.agreement_of(segment.split_network(full, meta), site, min_confidence=0.3)
    # the random init calls nearly every pixel paint; the tuned net puts its paint on the
    # LiDAR's paint and still covers most of it
    assert after["camera_supported"] > 2 * before["camera_supported"]
    assert after["lidar_supported"] > 0.5
    # interrupted after its first step (the budget runs out), then resumed
    m2, _ = _tiny()
    part, n1, _ = adapt.fine_tune(m2, cfg, site, tmp_path / "b", resume=False,
                                  time_budget_s=1e-9)  # fmt: skip
    assert n1 == 1
    m3, _ = _tiny()
    resumed, n2, _ = adapt.fine_tune(m3, cfg, site, tmp_path / "b", resume=True,
                                     time_budget_s=None)  # fmt: skip
    assert n2 == 20
    for a, b in zip(jax.tree.leaves(nnx.state(full)), jax.tree.leaves(nnx.state(resumed))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("extra,field", [(["--bev"], "--bev"), (["--frames", "0"], "--frames"),
                                         ([], "data_info.json")])
def test_cli_adapt_bad_input_one_line(tmp_path, capsys, extra, field):
    data = tmp_path / "empty"
    data.mkdir()
    out = tmp_path / "model"
    code = main(["adapt", str(data), "--out", str(out), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("irujax: error: ")
    assert field in err[0]
    assert not out.exists()


def test_cli_check_calib_and_segment_bad_dataset_one_line(tmp_path, capsys):
    missing = tmp_path / "nope"
    assert main(["check-calib", str(missing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0]
