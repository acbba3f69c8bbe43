"""python -m eval.segnet: reductions like the simulator's, scores on a benchmark scene."""

import json

import numpy as np
import pytest
from flax import nnx

from eval import segnet as ev
from irujax import models
from tests.models.conftest import TINY_SIZES


def test_reductions_match_the_training_samples(rng):
    training = pytest.importorskip("irujax.sim.training")
    lab = rng.integers(0, 4, size=(12, 18)).astype(np.uint8)
    lab[:4] = 2  # whole blocks of one class
    np.testing.assert_array_equal(ev.reduce_label(lab, 2), training._reduce_label(lab, 2))
    np.testing.assert_array_equal(ev.reduce_label(lab, 3), training._reduce_label(lab, 3))
    img = rng.integers(0, 256, size=(12, 18, 3)).astype(np.uint8)
    np.testing.assert_array_equal(ev.reduce_image(img, 2), training._reduce_image(img, 2))


def test_confusion_counts_labelled_pixels(rng):
    y = rng.integers(0, 4, size=(2, 5, 6))
    y[0, 0] = 255
    p = rng.integers(0, 4, size=(2, 5, 6))
    cm = ev._confusion(y, p)
    assert cm.sum() == (y < 4).sum()
    assert cm[1].sum() == (y == 1).sum() and cm[:, 2].sum() == (p[y < 4] == 2).sum()


def test_bev_scores_count_only_cells_with_returns_and_bound_the_all_cells_score(rng):
    lab = rng.integers(0, 4, size=(3, 16, 12)).astype(np.uint8)
    occ = rng.uniform(size=lab.shape) < 0.4
    x = np.stack([rng.uniform(size=lab.shape) * occ, occ.astype(np.float32)], -1)
    pred = rng.integers(0, 4, size=lab.shape)
    cm = ev.bev_confusions(x, lab, pred)
    assert cm["cells"].sum() == occ.sum() and cm["all"].sum() == lab.size
    want = np.zeros((4, 4), np.int64)  # the reference: count cell by cell
    for t, p, o in zip(lab.ravel(), pred.ravel(), occ.ravel()):
        want[t, p] += o
    np.testing.assert_array_equal(cm["cells"], want)
    # a prediction right on every cell with a return scores 1 there and exactly the bound
    # on all cells; perfect labels beat the bound only by painting cells without returns
    oracle = np.where(occ, lab, 0)
    right = ev.bev_confusions(x, lab, oracle)
    assert ev._scores(right["cells"])["miou"] == 1.0
    np.testing.assert_array_equal(right["all"], right["bound"])
    assert ev._scores(cm["bound"])["miou"] < 1.0
    assert ev._scores(ev.bev_confusions(x, lab, lab)["all"])["miou"] == 1.0


@pytest.mark.slow
def test_camera_checkpoint_on_one_benchmark_scene(tmp_path, capsys):
    pytest.importorskip("irujax.sim.suite")
    model = models.build("unet", in_channels=3, rngs=nnx.Rngs(0), **TINY_SIZES["unet"])
    meta = dict(architecture="unet", sizes=TINY_SIZES["unet"], modality="camera",
                in_channels=3, num_classes=4, class_names=["background", "lane_divider",
                                                           "stop_line", "ped_crossing"],
                input_size=[48, 32])
    models.save(tmp_path / "ck", model, meta)
    out = tmp_path / "r.json"
    rc = ev.main(["--checkpoint", str(tmp_path / "ck"), "--scenes", "cross-2lane-quiet",
                  "--images", "2", "--every", "5", "--out", str(out)])
    assert rc == 0
    r = json.loads(out.read_text())
    cm = np.asarray(r["scenes"]["cross-2lane-quiet"]["confusion"])
    assert cm.sum() == 2 * 48 * 32
    assert "TOTAL" in capsys.readouterr().out
    assert ev.main(["--checkpoint", str(tmp_path / "ck"), "--modality", "bev"]) == 2
    assert ev.main(["--checkpoint", str(tmp_path / "ck"), "--scenes", "nowhere"]) == 2


def _tiny_camera_checkpoint(path):
    model = models.build("unet", in_channels=3, rngs=nnx.Rngs(0), **TINY_SIZES["unet"])
    meta = dict(architecture="unet", sizes=TINY_SIZES["unet"], modality="camera",
                in_channels=3, num_classes=4, class_names=["background", "lane_divider",
                                                           "stop_line", "ped_crossing"],
                input_size=[48, 32])
    models.save(path, model, meta)
    return path


def test_labelled_images_are_scored_pixel_by_pixel(tmp_path, rng, capsys):
    from PIL import Image

    from irujax.mapping import load_network
    from irujax.segment import segment_image

    ck = _tiny_camera_checkpoint(tmp_path / "ck")
    img_dir, lab_dir = tmp_path / "image", tmp_path / "gt_label"
    img_dir.mkdir()
    lab_dir.mkdir()
    labels = {}
    for stem, (w, h) in (("000001", (64, 40)), ("000002", (50, 30))):
        Image.fromarray(rng.integers(0, 256, (h, w, 3)).astype(np.uint8)).save(img_dir / f"{stem}.png")
        lab = rng.integers(0, 4, (h, w)).astype(np.uint8)
        lab[:3] = 255  # ignored
        Image.fromarray(lab).save(lab_dir / f"{stem}.png")
        labels[stem] = lab
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(lab_dir / "no-image.png")  # not a pair
    out = tmp_path / "r.json"
    assert ev.main(["--checkpoint", str(ck), "--images-dir", str(img_dir), "--labels-dir",
                    str(lab_dir), "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert sorted(r["scenes"]) == ["000001", "000002"]
    net = load_network(ck, "camera")
    want = np.zeros((4, 4), np.int64)  # the reference: count pixel by pixel
    for stem, lab in labels.items():
        rgb = np.asarray(Image.open(img_dir / f"{stem}.png"))
        pred = segment_image(net, rgb, min_confidence=0.0).mask
        for t, p in zip(lab.ravel(), pred.ravel()):
            if t != 255:
                want[t, p] += 1
    np.testing.assert_array_equal(np.asarray(r["total"]["confusion"]), want)
    # bad input: one line naming the file, exit 2, nothing written
    lab = labels["000002"].copy()
    lab[5, 5] = 7
    Image.fromarray(lab).save(lab_dir / "000002.png")
    capsys.readouterr()
    assert ev.main(["--checkpoint", str(ck), "--images-dir", str(img_dir), "--labels-dir",
                    str(lab_dir), "--out", str(tmp_path / "bad.json")]) == 2
    # (the tool logs its progress at INFO on stderr too; the error is one line of its own)
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(ev.PROG)]
    assert len(err) == 1 and "000002.png" in err[0] and "[7]" in err[0]
    assert not (tmp_path / "bad.json").exists()
    assert ev.main(["--checkpoint", str(ck), "--images-dir", str(img_dir)]) == 2
    assert ev.main(["--checkpoint", str(ck), "--images-dir", str(tmp_path / "none"),
                    "--labels-dir", str(lab_dir)]) == 2
