"""Multi-scale deformable attention (Zhu et al., Deformable DETR, ICLR 2021) in pure JAX.

ViT-Adapter's injector and extractor use it. Each query attends to ``P`` sampled points per
head and per feature level, placed at learned offsets around the query's reference point; the
samples are bilinear reads of the level's value map and are mixed by softmax weights (over the
``L * P`` points of a head) predicted from the query:

    out_q = W_o concat_h  sum_{l, p}  a_{qhlp} * bilinear(V_{hl}, ref_q + dp_{qhlp} / (W_l, H_l))

Locations are normalised to [0, 1] per level with ``x`` across columns and ``y`` down rows;
``bilinear`` follows ``torch.nn.functional.grid_sample(align_corners=False,
padding_mode="zeros")``: pixel coordinates ``u = x * W_l - 0.5``, and taps outside the map read
zero. No approximation: the CUDA kernel of the reference implementation computes the same sum;
here the four taps of every point are row gathers (``jnp.take``), which XLA runs on CPU and
GPU alike (the backward pass is a scatter-add).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx
from jaxtyping import Array, Float


def bilinear_sample(
    value: Float[Array, "b h w n d"],
    loc: Float[Array, "b q n p 2"],
    weight: Float[Array, "b q n p"],
) -> Float[Array, "b q n d"]:
    """Weighted sum of bilinear reads of per-head maps at normalised locations.

    ``out[b, q, n] = sum_p weight[b, q, n, p] * bilinear(value[b, :, :, n], loc[b, q, n, p])``
    with zero padding: a tap outside ``[0, W) x [0, H)`` contributes zero.

    Args:
      value: (B, H, W, heads, dh) one level's value map, one slice per head.
      loc: (B, Q, heads, P, 2) locations ``(x, y)`` in [0, 1] (outside is allowed).
      weight: (B, Q, heads, P) mixing weights of the points.

    Returns:
      (B, Q, heads, dh).

    The taps are read with one flat row gather (``jnp.take`` on a (B * heads * H * W, dh)
    table) per tap; on XLA:CPU that is about 40x faster than ``take_along_axis`` with batch
    dimensions (measured: 5 ms against 190 ms for 3024 queries x 6 heads x 4 points).
    """
    b, h, w, nh, dh = value.shape
    u = loc[..., 0] * w - 0.5  # (B, Q, heads, P) pixel coordinates
    v = loc[..., 1] * h - 0.5
    u0 = jnp.floor(u)
    v0 = jnp.floor(v)
    fu = u - u0
    fv = v - v0
    u0 = u0.astype(jnp.int32)
    v0 = v0.astype(jnp.int32)
    table = jnp.transpose(value, (0, 3, 1, 2, 4)).reshape(b * nh * h * w, dh)
    base = (jnp.arange(b, dtype=jnp.int32)[:, None, None, None] * nh
            + jnp.arange(nh, dtype=jnp.int32)[None, None, :, None]) * (h * w)
    out = jnp.zeros((b, loc.shape[1], nh, dh), value.dtype)
    for du, dv, wt in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)),
                       (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
        uu, vv = u0 + du, v0 + dv
        inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        idx = base + jnp.clip(vv, 0, h - 1) * w + jnp.clip(uu, 0, w - 1)
        got = jnp.take(table, idx.reshape(-1), axis=0, mode="clip").reshape(*idx.shape, dh)
        out = out + jnp.einsum("bqnp,bqnpd->bqnd", jnp.where(inside, wt * weight, 0.0), got)
    return out


def ms_deform_attn_core(
    values: list[Float[Array, "b _ _ n d"]],
    loc: Float[Array, "b q n l p 2"],
    weights: Float[Array, "b q n l p"],
) -> Float[Array, "b q nd"]:
    """``sum_{l,p} weights * bilinear(values[l], loc[..., l, p, :])``, heads concatenated.

    Args:
      values: L maps (B, H_l, W_l, heads, dh).
      loc: (B, Q, heads, L, P, 2) normalised sampling locations.
      weights: (B, Q, heads, L, P) mixing weights (softmax over L * P per head, by the caller).

    Returns:
      (B, Q, heads * dh).
    """
    if len(values) != loc.shape[3]:
        raise ValueError(f"{len(values)} value levels but locations for {loc.shape[3]}")
    out = sum(bilinear_sample(v, loc[:, :, :, lvl], weights[:, :, :, lvl])
              for lvl, v in enumerate(values))
    b, q, nh, dh = out.shape
    return out.reshape(b, q, nh * dh)


def reference_points(shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """(sum H_l W_l, 2) pixel-centre locations ``((j + 0.5) / W_l, (i + 0.5) / H_l)`` of every
    cell of every level, row-major, levels concatenated (host constant)."""
    pts = []
    for h, w in shapes:
        yy, xx = np.meshgrid((np.arange(h) + 0.5) / h, (np.arange(w) + 0.5) / w, indexing="ij")
        pts.append(np.stack([xx.ravel(), yy.ravel()], axis=-1))
    return np.concatenate(pts, axis=0).astype(np.float32)


def _offset_bias_init(heads: int, levels: int, points: int):
    """Deformable DETR's offset bias: head ``h`` looks along angle ``2 pi h / heads``, point
    ``p`` at ``p + 1`` cells (direction scaled so its largest component is 1)."""

    def init(key, shape, dtype=jnp.float32):
        del key
        theta = np.arange(heads) * (2.0 * math.pi / heads)
        grid = np.stack([np.cos(theta), np.sin(theta)], -1)
        grid = grid / np.abs(grid).max(-1, keepdims=True)
        grid = np.tile(grid[:, None, None, :], (1, levels, points, 1))
        grid *= np.arange(1, points + 1)[None, None, :, None]
        return jnp.asarray(grid.reshape(shape), dtype)

    return init


class MSDeformAttn(nnx.Module):
    """Multi-scale deformable attention module.

    Args:
      dim: query / feature width.
      levels: number of value levels L.
      heads: attention heads.
      points: sampling points per head and level P.
      ratio: value width = ``dim * ratio`` (ViT-Adapter's ``deform_ratio``).
    """

    def __init__(self, dim: int, *, levels: int, heads: int, points: int, ratio: float = 1.0,
                 rngs: nnx.Rngs):
        vdim = int(dim * ratio)
        if vdim % heads:
            raise ValueError(f"MSDeformAttn: value width {vdim} not divisible by {heads} heads")
        self.levels, self.heads, self.points = levels, heads, points
        xavier = nnx.initializers.xavier_uniform()
        zeros = nnx.initializers.zeros_init()
        self.value_proj = nnx.Linear(dim, vdim, kernel_init=xavier, rngs=rngs)
        self.sampling_offsets = nnx.Linear(
            dim, heads * levels * points * 2, kernel_init=zeros,
            bias_init=_offset_bias_init(heads, levels, points), rngs=rngs)
        self.attention_weights = nnx.Linear(dim, heads * levels * points, kernel_init=zeros,
                                            rngs=rngs)
        self.output_proj = nnx.Linear(vdim, dim, kernel_init=xavier, rngs=rngs)

    def __call__(
        self,
        query: Float[Array, "b q c"],
        ref: Float[Array, "q 2"],
        feat: Float[Array, "b v c"],
        shapes: tuple[tuple[int, int], ...],
    ) -> Float[Array, "b q c"]:
        """Attends from ``query`` (reference points ``ref``, normalised) to ``feat``, the
        row-major concatenation of the levels of ``shapes`` ((H_l, W_l) each)."""
        b, q, _ = query.shape
        nh, nl, npt = self.heads, self.levels, self.points
        if len(shapes) != nl or sum(h * w for h, w in shapes) != feat.shape[1]:
            raise ValueError(f"MSDeformAttn: feature of {feat.shape[1]} tokens does not match "
                             f"level shapes {shapes} (expected {nl} levels)")
        value = self.value_proj(feat)
        dh = value.shape[-1] // nh
        values, start = [], 0
        for h, w in shapes:
            values.append(value[:, start:start + h * w].reshape(b, h, w, nh, dh))
            start += h * w
        off = self.sampling_offsets(query).reshape(b, q, nh, nl, npt, 2)
        norm = jnp.asarray([[w, h] for h, w in shapes], jnp.float32)  # (L, 2) as (x, y)
        loc = ref[None, :, None, None, None, :] + off / norm[None, None, None, :, None, :]
        attn = self.attention_weights(query).reshape(b, q, nh, nl * npt)
        attn = jax.nn.softmax(attn, axis=-1).reshape(b, q, nh, nl, npt)
        return self.output_proj(ms_deform_attn_core(values, loc, attn))
