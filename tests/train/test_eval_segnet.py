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
