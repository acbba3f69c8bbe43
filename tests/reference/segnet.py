"""float64 references for the segmentation networks and their training (``irujax.models``,
``train``): loops and plain NumPy, no tricks, no speed."""

import math

import numpy as np


def grid_sample_zeros(img, x, y):
    """Bilinear read of ``img`` (H, W, D) at normalised ``(x, y)`` in the convention of
    ``torch.nn.functional.grid_sample(align_corners=False, padding_mode="zeros")``: pixel
    coordinates ``u = x W - 0.5``, ``v = y H - 0.5``, taps outside the map read zero."""
    h, w, d = img.shape
    u, v = x * w - 0.5, y * h - 0.5
    u0, v0 = math.floor(u), math.floor(v)
    out = np.zeros(d)
    for vv in (v0, v0 + 1):
        for uu in (u0, u0 + 1):
            wt = (1 - abs(u - uu)) * (1 - abs(v - vv))
            if 0 <= uu < w and 0 <= vv < h:
                out += wt * img[vv, uu]
    return out


def ms_deform_attn(values, loc, weights):
    """``out[b, q, n] = sum_{l, p} weights[b,q,n,l,p] * sample(values[l][b, :, :, n],
    loc[b,q,n,l,p])``, heads concatenated: (B, Q, heads * dh)."""
    b, q, nh, nl, npt, _ = loc.shape
    dh = values[0].shape[-1]
    out = np.zeros((b, q, nh, dh))
    for bi in range(b):
        for qi in range(q):
            for n in range(nh):
                for lvl in range(nl):
                    img = np.asarray(values[lvl][bi, :, :, n], np.float64)
                    for p in range(npt):
                        x, y = (float(t) for t in loc[bi, qi, n, lvl, p])
                        out[bi, qi, n] += weights[bi, qi, n, lvl, p] * grid_sample_zeros(img, x, y)
    return out.reshape(b, q, nh * dh)


def confusion(labels, preds, num_classes):
    """(C, C) counts ``[true, predicted]`` over pixels whose label is in [0, C)."""
    cm = np.zeros((num_classes, num_classes), np.int64)
    for t, p in zip(np.ravel(labels), np.ravel(preds), strict=True):
        if 0 <= t < num_classes:
            cm[t, p] += 1
    return cm


def iou_from_confusion(cm):
    """Per-class IoU ``tp / (tp + fp + fn)``; NaN where the union is empty."""
    cm = np.asarray(cm, np.float64)
    tp = np.diag(cm)
    union = cm.sum(0) + cm.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / union, np.nan)


def softmax(z, axis=-1):
    z = np.asarray(z, np.float64)
    e = np.exp(z - z.max(axis=axis, keepdims=True))
    return e / e.sum(axis=axis, keepdims=True)


def cross_entropy(logits, labels, class_weights):
    """Weighted mean CE over pixels with a label in [0, C):
    ``sum_i w[y_i] (-log p_i[y_i]) / sum_i w[y_i]`` (PyTorch's ``reduction="mean"``)."""
    c = logits.shape[-1]
    lp = np.log(softmax(logits))
    num = den = 0.0
    for z, y in zip(lp.reshape(-1, c), np.ravel(labels), strict=True):
        if 0 <= y < c:
            num += class_weights[y] * -z[y]
            den += class_weights[y]
    return num / den


def soft_dice_loss(logits, labels, classes, smooth=1.0):
    """``1 - mean_c (2 sum p_c y_c + s) / (sum p_c + sum y_c + s)`` over the batch, pixels with
    an ignored label (outside [0, C)) left out."""
    c = logits.shape[-1]
    p = softmax(logits).reshape(-1, c)
    y = np.ravel(labels)
    valid = (y >= 0) & (y < c)
    dices = []
    for k in classes:
        pk = p[valid, k]
        yk = (y[valid] == k).astype(np.float64)
        dices.append((2 * (pk * yk).sum() + smooth) / (pk.sum() + yk.sum() + smooth))
    return 1.0 - float(np.mean(dices))
