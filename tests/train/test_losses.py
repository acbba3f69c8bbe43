"""Losses and metrics against float64 NumPy references; the LR schedule inside the optimizer."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from irujax.training import steps as training_steps
from irujax.models import SegOutputs
from tests.reference import segnet as ref
from irujax.training import losses
from irujax.training.config import LossConfig, SegNetConfig


def _batch(rng, b=2, h=9, w=11, c=4, ignore_frac=0.1):
    logits = rng.normal(0, 2, size=(b, h, w, c)).astype(np.float32)
    labels = rng.integers(0, c, size=(b, h, w)).astype(np.int32)
    labels[rng.uniform(size=labels.shape) < ignore_frac] = 255
    return logits, labels


@pytest.mark.parametrize("jit", [False, True])
def test_confusion_and_miou_match_numpy(rng, jit):
    logits, labels = _batch(rng)
    fn = jax.jit(losses.confusion_matrix) if jit else losses.confusion_matrix
    cm = np.asarray(fn(jnp.asarray(logits), jnp.asarray(labels)))
    want = ref.confusion(labels, logits.argmax(-1), 4)
    np.testing.assert_array_equal(cm, want)
    got = losses.map_class_miou(cm)
    iou = ref.iou_from_confusion(want)
    assert got["iou"]["lane_divider"] == pytest.approx(iou[1])
    assert got["iou"]["ped_crossing"] == pytest.approx(iou[3])
    assert got["miou"] == pytest.approx(np.mean(iou[1:]))


def test_miou_leaves_undefined_classes_out():
    cm = np.zeros((4, 4), np.int64)
    cm[0, 0], cm[1, 1], cm[1, 0] = 10, 3, 1  # stop_line and ped_crossing never occur
    got = losses.map_class_miou(cm)
    assert got["iou"]["stop_line"] is None and got["iou"]["ped_crossing"] is None
    assert got["miou"] == pytest.approx(0.75)
    assert losses.map_class_miou(np.zeros((4, 4)))["miou"] is None


@pytest.mark.parametrize("weights", [(1.0, 1.0, 1.0, 1.0), (0.2, 1.0, 3.0, 2.0)])
def test_cross_entropy_and_dice_match_numpy(rng, weights):
    logits, labels = _batch(rng)
    ce = losses.cross_entropy(jnp.asarray(logits), jnp.asarray(labels), jnp.asarray(weights))
    assert float(ce) == pytest.approx(ref.cross_entropy(logits, labels, weights), rel=1e-5)
    dice = losses.soft_dice_loss(jnp.asarray(logits), jnp.asarray(labels))
    assert float(dice) == pytest.approx(ref.soft_dice_loss(logits, labels, (1, 2, 3)), rel=1e-5)


def test_ignored_pixels_change_nothing(rng):
    logits, labels = _batch(rng, ignore_frac=0.3)
    other = logits.copy()
    other[labels == 255] = rng.normal(0, 5, size=other[labels == 255].shape)
    cfg = LossConfig()
    a = losses.segmentation_loss(SegOutputs(jnp.asarray(logits)), jnp.asarray(labels), cfg=cfg)
    b = losses.segmentation_loss(SegOutputs(jnp.asarray(other)), jnp.asarray(labels), cfg=cfg)
    assert float(a[0]) == pytest.approx(float(b[0]), rel=1e-6)


def test_boundary_targets_match_a_loop(rng):
    labels = rng.integers(0, 3, size=(1, 6, 7)).astype(np.int32)
    labels[0, 2, 3] = 255
    edge, valid = (np.asarray(a) for a in losses.boundary_targets(jnp.asarray(labels),
                                                                   dilate=1))
    thin = np.zeros((6, 7), bool)
    for i in range(6):
        for j in range(7):
            v = labels[0, i, j]
            nbs = [labels[0, i + di, j + dj] for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1))
                   if 0 <= i + di < 6 and 0 <= j + dj < 7]
            thin[i, j] = v != 255 and any(n != v and n != 255 for n in nbs)
            assert edge[0, i, j] == float(thin[i, j]), (i, j)
            assert valid[0, i, j] == float(v != 255)
    # the default widens the band by a 3 x 3 dilation (on labelled pixels)
    wide, _ = (np.asarray(a) for a in losses.boundary_targets(jnp.asarray(labels)))
    from scipy.ndimage import binary_dilation

    want = binary_dilation(thin, np.ones((3, 3), bool)) & (labels[0] != 255)
    np.testing.assert_array_equal(wide[0], want.astype(np.float32))


def test_pidnet_terms_appear_with_the_heads(rng):
    logits, labels = _batch(rng)
    outs = SegOutputs(jnp.asarray(logits), jnp.asarray(logits * 0.5),
                      jnp.asarray(logits[..., :1]))
    cfg = LossConfig()
    total, terms = losses.segmentation_loss(outs, jnp.asarray(labels), cfg=cfg)
    assert set(terms) == {"ce", "dice", "aux_ce", "boundary", "bas_ce", "loss"}
    want = (terms["ce"] + cfg.dice_weight * terms["dice"] + cfg.aux_weight * terms["aux_ce"]
            + cfg.boundary_weight * terms["boundary"] + cfg.bas_weight * terms["bas_ce"])
    assert float(total) == pytest.approx(float(want), rel=1e-6)


def test_lr_schedule_has_the_paper_steps():
    cfg = SegNetConfig(steps=100, lr=1e-4)
    sched = training_steps.lr_schedule(cfg)
    got = {k: float(sched(k)) for k in (0, 59, 60, 89, 90, 99)}
    assert got[0] == pytest.approx(1e-4) and got[59] == pytest.approx(1e-4)
    assert got[60] == pytest.approx(1e-5) and got[89] == pytest.approx(1e-5)
    assert got[90] == pytest.approx(1e-6) and got[99] == pytest.approx(1e-6)


def test_optimizer_applies_the_schedule_and_decoupled_weight_decay():
    """A constant gradient: Adam's normalised step is ~1, so update k = -lr(k) (1 + wd p)."""
    cfg = SegNetConfig(steps=10, lr=1e-2, weight_decay=0.01)
    tx = training_steps.make_optimizer(cfg)
    p = jnp.ones((), jnp.float32)
    state = tx.init(p)
    deltas = []
    for _ in range(10):
        with jax.numpy_dtype_promotion("standard"):  # optax: float ** int32 step count
            upd, state = tx.update(jnp.ones((), jnp.float32), state, p)
        deltas.append(float(upd))
        p = optax.apply_updates(p, upd)
    lr = [1e-2] * 6 + [1e-3] * 3 + [1e-4]
    # p stays within 0.1 of 1, so the decay term is 0.01 * p ~ 0.01
    for d, a in zip(deltas, lr, strict=True):
        assert d == pytest.approx(-a * 1.01, rel=2e-3)
