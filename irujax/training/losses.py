"""Training losses and segmentation metrics (pure JAX, jit- and sharding-friendly).

Labels are int class ids in [0, C); any other value (255 by convention) is *ignored*: it
contributes to no loss term and no confusion-matrix cell. Cross-entropy uses one-hot labels
(``optax.softmax_cross_entropy``), which avoids the integer-label scatter that makes XLA:CPU's
constant folder print warnings; reductions are plain sums, so a data-parallel batch sharded over
devices gives the single-device result (up to float summation order).
"""

import jax
import jax.numpy as jnp
import optax
from jaxtyping import Array, Float, Int

from irujax.models import SegOutputs
from irujax.types import MAP_CLASSES
from irujax.training.config import LossConfig

IGNORE = 255


def _valid_onehot(labels: Int[Array, "b h w"], c: int):
    valid = (labels >= 0) & (labels < c)
    onehot = jax.nn.one_hot(jnp.where(valid, labels, 0), c)
    return valid, onehot * valid[..., None].astype(onehot.dtype)


def cross_entropy(logits: Float[Array, "b h w c"], labels: Int[Array, "b h w"],
                  class_weights: Float[Array, "c"], mask: Float[Array, "b h w"] | None = None
                  ) -> Float[Array, ""]:
    """Class-weighted mean softmax CE over labelled (and ``mask``-ed) pixels:
    ``sum w[y] ce / sum w[y]`` (PyTorch's weighted ``reduction="mean"``); 0 when none."""
    c = logits.shape[-1]
    valid, onehot = _valid_onehot(labels, c)
    w = jnp.sum(onehot * class_weights[None, None, None, :], axis=-1)
    if mask is not None:
        w = w * mask
    ce = optax.softmax_cross_entropy(logits, onehot)
    return jnp.sum(w * ce) / jnp.maximum(jnp.sum(w), 1e-6)


def soft_dice_loss(logits: Float[Array, "b h w c"], labels: Int[Array, "b h w"],
                   classes: tuple[int, ...] = tuple(int(k) for k in MAP_CLASSES),
                   smooth: float = 1.0) -> Float[Array, ""]:
    """``1 - mean_k (2 sum p_k y_k + s) / (sum p_k + sum y_k + s)`` over the whole batch for the
    classes ``classes`` (default: the three map classes), ignored pixels left out."""
    c = logits.shape[-1]
    valid, onehot = _valid_onehot(labels, c)
    p = jax.nn.softmax(logits, axis=-1) * valid[..., None].astype(logits.dtype)
    idx = jnp.asarray(classes)
    inter = jnp.sum(p * onehot, axis=(0, 1, 2))[idx]
    denom = (jnp.sum(p, axis=(0, 1, 2)) + jnp.sum(onehot, axis=(0, 1, 2)))[idx]
    return 1.0 - jnp.mean((2.0 * inter + smooth) / (denom + smooth))


def boundary_targets(labels: Int[Array, "b h w"], dilate: int = 3
                     ) -> tuple[Float[Array, "b h w"], Float[Array, "b h w"]]:
    """PIDNet's boundary ground truth from a label map: a pixel is on a class boundary when a
    4-neighbour has another (non-ignored) class; the boundary is then dilated by a ``dilate``
    x ``dilate`` window (PIDNet: Canny edges of the label map dilated by 4 x 4, a band about
    4 px wide; here 1-px edges on both sides of a change widened by 3 x 3 give the same width).
    Ignored pixels are masked out.

    Returns:
      (edge, valid): float 0/1 maps.
    """
    c_valid = (labels >= 0) & (labels < IGNORE)
    pad = jnp.pad(labels, ((0, 0), (1, 1), (1, 1)), mode="edge")
    h, w = labels.shape[1:]
    edge = jnp.zeros(labels.shape, bool)
    for di, dj in ((0, 1), (2, 1), (1, 0), (1, 2)):
        nb = pad[:, di:di + h, dj:dj + w]
        edge = edge | ((nb != labels) & (nb != IGNORE))
    edge = (edge & c_valid).astype(jnp.float32)
    if dilate > 1:
        p = dilate // 2
        edge = jax.lax.reduce_window(edge, -jnp.inf, jax.lax.max, (1, dilate, dilate),
                                     (1, 1, 1), ((0, 0), (p, dilate - 1 - p), (p, dilate - 1 - p)))
    valid = c_valid.astype(jnp.float32)
    return edge * valid, valid


def boundary_bce(boundary_logits: Float[Array, "b h w 1"], edge: Float[Array, "b h w"],
                 valid: Float[Array, "b h w"]) -> Float[Array, ""]:
    """Class-balanced BCE (PIDNet's boundary loss): edge pixels weighted by the fraction of
    non-edge pixels and vice versa, mean over valid pixels."""
    z = boundary_logits[..., 0]
    n = jnp.maximum(jnp.sum(valid), 1.0)
    pos = jnp.sum(edge * valid) / n
    weight = valid * jnp.where(edge > 0, 1.0 - pos, pos)
    bce = optax.sigmoid_binary_cross_entropy(z, edge)
    return jnp.sum(weight * bce) / n


def segmentation_loss(outs: SegOutputs, labels: Int[Array, "b h w"], *, cfg: LossConfig
                      ) -> tuple[Float[Array, ""], dict[str, Float[Array, ""]]]:
    """The training loss of any of the three networks; returns ``(total, terms)``.

    ``total = CE + dice_weight * Dice`` on the main logits, plus for PIDNet (when the heads
    are present) ``aux_weight * CE(aux) + boundary_weight * BCE(boundary) + bas_weight *
    CE(main | sigmoid(boundary) > bas_threshold)``.
    """
    weights = jnp.asarray(cfg.class_weights, jnp.float32)
    ce = cross_entropy(outs.logits, labels, weights)
    dice = soft_dice_loss(outs.logits, labels)
    terms = {"ce": ce, "dice": dice}
    total = ce + cfg.dice_weight * dice
    if outs.aux_logits is not None:
        terms["aux_ce"] = cross_entropy(outs.aux_logits, labels, weights)
        total = total + cfg.aux_weight * terms["aux_ce"]
    if outs.boundary_logits is not None:
        edge, valid = boundary_targets(labels)
        terms["boundary"] = boundary_bce(outs.boundary_logits, edge, valid)
        sel = (jax.nn.sigmoid(outs.boundary_logits[..., 0]) > cfg.bas_threshold)
        terms["bas_ce"] = cross_entropy(outs.logits, labels, weights,
                                        mask=jax.lax.stop_gradient(sel.astype(jnp.float32)))
        total = total + cfg.boundary_weight * terms["boundary"] + cfg.bas_weight * terms["bas_ce"]
    terms["loss"] = total
    return total, terms


def confusion_matrix(logits: Float[Array, "b h w c"], labels: Int[Array, "b h w"]
                     ) -> Int[Array, "c c"]:
    """(C, C) pixel counts ``[true, predicted]`` (argmax prediction), ignored pixels left out.

    Dense one-hot products (no scatter), so it shards and runs fast on CPU and GPU.
    """
    c = logits.shape[-1]
    _, y = _valid_onehot(labels, c)
    p = jax.nn.one_hot(jnp.argmax(logits, axis=-1), c)
    return jnp.einsum("bhwi,bhwj->ij", y, p, preferred_element_type=jnp.float32).astype(jnp.int32)


def iou_per_class(confusion) -> list[float | None]:
    """Host-side IoU ``tp / (tp + fp + fn)`` per class from a confusion matrix; None where the
    class occurs neither in labels nor in predictions (undefined, left out of means)."""
    import numpy as np

    cm = np.asarray(confusion, np.float64)
    tp = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - tp
    return [float(t / u) if u > 0 else None for t, u in zip(tp, union, strict=True)]


def map_class_miou(confusion) -> dict:
    """``{"miou": mean IoU over the three map classes (defined ones), "iou": {name: IoU}}``."""
    from irujax.types import CLASS_NAMES

    ious = iou_per_class(confusion)
    per = {CLASS_NAMES[int(k)]: ious[int(k)] for k in MAP_CLASSES}
    defined = [v for v in per.values() if v is not None]
    return {"miou": (sum(defined) / len(defined)) if defined else None, "iou": per}
