"""ViT-Adapter (Chen et al., "Vision Transformer Adapter for Dense Predictions", ICLR 2023)
with a small FPN segmentation head, in Flax NNX.

Structure, as published:
- a plain ViT: 16x16 patch embedding, learned position embedding (stored for a
  ``pos_grid`` token grid and resized bicubically to the input's), pre-norm transformer blocks
  (multi-head self-attention, MLP ratio 4, GELU), split into ``interactions`` equal stages;
- the **spatial prior module** (SPM): a conv stem (3x3 stride 2, two 3x3, 3x3 max-pool stride
  2) to 1/4, then stride-2 3x3 convs to 1/8, 1/16, 1/32, each projected by 1x1 to the ViT width;
  the 1/8, 1/16, 1/32 maps plus learned level embeddings are flattened into the spatial
  tokens ``c``; the 1/4 map is kept for the output;
- per stage an **interaction block**: the **injector** (``x <- x + gamma *
  MSDeformAttn(LN(x) -> LN(c))``, ViT tokens query the three spatial levels, ``gamma``
  initialised to ``init_values``), the stage's ViT blocks, then the **extractor** (``c <- c +
  MSDeformAttn(LN(c) -> LN(x))``, spatial tokens query the ViT tokens, then ``c <- c +
  ConvFFN(LN(c))`` with a depthwise 3x3 conv per level); the last block has two extra
  extractors;
- outputs: the 1/8, 1/16, 1/32 spatial maps, the 1/4 map = stem + 2x2 transposed conv of the
  1/8 map, each plus the matching ViT stage output resampled (x4, x2, x1, x0.5), normalised.

The deformable attention is the real multi-scale deformable attention (``deform_attn``), not an
approximation. Differences from the published model, all deliberate and for a CPU budget and
no pretrained weights:
- sizes are small (the published ViT-Adapter-T uses a DeiT-Ti: width 192, depth 12, 3 heads;
  irujax's default is width 64, depth 4, 2 heads, one block per interaction, 4 deformable
  heads, SPM width 16), and the ViT is trained from scratch (no ImageNet weights can be
  downloaded here);
- no stochastic depth or dropout (so ``train`` changes nothing);
- GroupNorm where the published model has (Sync)BatchNorm (``layers`` explains why);
- the head is a light FPN (lateral 1x1, top-down sum, 3x3 per level, concatenation at 1/4,
  3x3 fuse, 1x1 classifier, bilinear up-sampling) instead of UperNet / Mask2Former;
- inputs are zero-padded bottom/right to a multiple of 32 and the logits cropped back.
"""

import jax
import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, Float

from irujax.models import layers
from irujax.models.deform_attn import MSDeformAttn, reference_points
from irujax.models.layers import ConvNormAct, SegOutputs

_LN_EPS = 1e-6


def _dense(cin: int, cout: int, *, rngs: nnx.Rngs) -> nnx.Linear:
    """Linear layer with timm's ViT init (truncated normal, std 0.02; zero bias)."""
    return nnx.Linear(cin, cout, kernel_init=nnx.initializers.truncated_normal(0.02), rngs=rngs)


class Attention(nnx.Module):
    """Multi-head self-attention (fused qkv projection)."""

    def __init__(self, dim: int, heads: int, *, rngs: nnx.Rngs):
        if dim % heads:
            raise ValueError(f"ViT: width {dim} not divisible by {heads} heads")
        self.heads = heads
        self.qkv = _dense(dim, 3 * dim, rngs=rngs)
        self.proj = _dense(dim, dim, rngs=rngs)

    def __call__(self, x: Float[Array, "b t c"]) -> Float[Array, "b t c"]:
        b, t, c = x.shape
        qkv = self.qkv(x).reshape(b, t, 3, self.heads, c // self.heads)
        y = jax.nn.dot_product_attention(qkv[:, :, 0], qkv[:, :, 1], qkv[:, :, 2])
        return self.proj(y.reshape(b, t, c))


class Block(nnx.Module):
    """Pre-norm transformer block: ``x + Attn(LN(x))``, then ``x + MLP(LN(x))``."""

    def __init__(self, dim: int, heads: int, *, mlp_ratio: float = 4.0, rngs: nnx.Rngs):
        hidden = int(dim * mlp_ratio)
        self.norm1 = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.attn = Attention(dim, heads, rngs=rngs)
        self.norm2 = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.fc1 = _dense(dim, hidden, rngs=rngs)
        self.fc2 = _dense(hidden, dim, rngs=rngs)

    def __call__(self, x: Float[Array, "b t c"]) -> Float[Array, "b t c"]:
        x = x + self.attn(self.norm1(x))
        return x + self.fc2(jax.nn.gelu(self.fc1(self.norm2(x)), approximate=False))


class SpatialPriorModule(nnx.Module):
    """Conv stem giving 1/4, 1/8, 1/16, 1/32 maps, each projected to the ViT width."""

    def __init__(self, in_channels: int, inplanes: int, dim: int, *, rngs: nnx.Rngs):
        c = inplanes
        self.stem = nnx.List([ConvNormAct(in_channels, c, 3, 2, rngs=rngs),
                              ConvNormAct(c, c, 3, rngs=rngs),
                              ConvNormAct(c, c, 3, rngs=rngs)])
        self.conv2 = ConvNormAct(c, 2 * c, 3, 2, rngs=rngs)
        self.conv3 = ConvNormAct(2 * c, 4 * c, 3, 2, rngs=rngs)
        self.conv4 = ConvNormAct(4 * c, 4 * c, 3, 2, rngs=rngs)
        self.fc = nnx.List([layers.conv(w, dim, 1, bias=True, rngs=rngs)
                            for w in (c, 2 * c, 4 * c, 4 * c)])

    def __call__(self, x: Float[Array, "b h w c"]) -> list[Float[Array, "b _ _ d"]]:
        for unit in self.stem:
            x = unit(x)
        c1 = layers.max_pool(x, 3, 2)
        c2 = self.conv2(c1)
        c3 = self.conv3(c2)
        c4 = self.conv4(c3)
        return [fc(c) for fc, c in zip(self.fc, (c1, c2, c3, c4), strict=True)]


class ConvFFN(nnx.Module):
    """fc -> depthwise 3x3 conv on each level's map -> GELU -> fc."""

    def __init__(self, dim: int, hidden: int, *, rngs: nnx.Rngs):
        self.fc1 = _dense(dim, hidden, rngs=rngs)
        self.dw = nnx.Conv(hidden, hidden, (3, 3), padding=((1, 1), (1, 1)),
                           feature_group_count=hidden, kernel_init=layers.conv_init, rngs=rngs)
        self.fc2 = _dense(hidden, dim, rngs=rngs)

    def __call__(self, x: Float[Array, "b t c"], shapes: tuple[tuple[int, int], ...]
                 ) -> Float[Array, "b t c"]:
        y = self.fc1(x)
        b, _, hid = y.shape
        parts, start = [], 0
        for h, w in shapes:
            m = self.dw(y[:, start:start + h * w].reshape(b, h, w, hid))
            parts.append(m.reshape(b, h * w, hid))
            start += h * w
        return self.fc2(jax.nn.gelu(jnp.concatenate(parts, axis=1), approximate=False))


class Injector(nnx.Module):
    """ViT tokens query the spatial tokens: ``x + gamma * MSDeformAttn(LN(x), LN(c))``."""

    def __init__(self, dim: int, *, heads: int, points: int, ratio: float, init_values: float,
                 rngs: nnx.Rngs):
        self.query_norm = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.feat_norm = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.attn = MSDeformAttn(dim, levels=3, heads=heads, points=points, ratio=ratio,
                                 rngs=rngs)
        self.gamma = nnx.Param(jnp.full((dim,), init_values, jnp.float32))

    def __call__(self, x: Float[Array, "b t c"], ref: Float[Array, "t 2"],
                 c: Float[Array, "b s c"], shapes: tuple[tuple[int, int], ...]
                 ) -> Float[Array, "b t c"]:
        attn = self.attn(self.query_norm(x), ref, self.feat_norm(c), shapes)
        return x + self.gamma[...][None, None, :] * attn


class Extractor(nnx.Module):
    """Spatial tokens query the ViT tokens, then a ConvFFN: ``c + MSDeformAttn(LN(c), LN(x))``,
    ``c + ConvFFN(LN(c))``."""

    def __init__(self, dim: int, *, heads: int, points: int, ratio: float, cffn_ratio: float,
                 rngs: nnx.Rngs):
        self.query_norm = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.feat_norm = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.attn = MSDeformAttn(dim, levels=1, heads=heads, points=points, ratio=ratio,
                                 rngs=rngs)
        self.ffn_norm = nnx.LayerNorm(dim, epsilon=_LN_EPS, rngs=rngs)
        self.ffn = ConvFFN(dim, max(1, int(dim * cffn_ratio)), rngs=rngs)

    def __call__(self, c: Float[Array, "b s c"], ref: Float[Array, "s 2"],
                 x: Float[Array, "b t c"], vit_shape: tuple[int, int],
                 shapes: tuple[tuple[int, int], ...]) -> Float[Array, "b s c"]:
        c = c + self.attn(self.query_norm(c), ref, self.feat_norm(x), (vit_shape,))
        return c + self.ffn(self.ffn_norm(c), shapes)


class InteractionBlock(nnx.Module):
    """Injector -> a stage of ViT blocks -> extractor (+ extra extractors on the last one)."""

    def __init__(self, dim: int, vit_heads: int, blocks: int, *, heads: int, points: int,
                 ratio: float, cffn_ratio: float, init_values: float, extra_extractors: int,
                 rngs: nnx.Rngs):
        self.injector = Injector(dim, heads=heads, points=points, ratio=ratio,
                                 init_values=init_values, rngs=rngs)
        self.blocks = nnx.List([Block(dim, vit_heads, rngs=rngs) for _ in range(blocks)])
        self.extractors = nnx.List(
            [Extractor(dim, heads=heads, points=points, ratio=ratio, cffn_ratio=cffn_ratio,
                       rngs=rngs) for _ in range(1 + extra_extractors)])

    def __call__(self, x: Float[Array, "b t c"], c: Float[Array, "b s c"],
                 vit_shape: tuple[int, int], shapes: tuple[tuple[int, int], ...]
                 ) -> tuple[Float[Array, "b t c"], Float[Array, "b s c"]]:
        ref_vit = jnp.asarray(reference_points((vit_shape,)))
        ref_sp = jnp.asarray(reference_points(shapes))
        x = self.injector(x, ref_vit, c, shapes)
        for blk in self.blocks:
            x = blk(x)
        for ext in self.extractors:
            c = ext(c, ref_sp, x, vit_shape, shapes)
        return x, c


class FPNHead(nnx.Module):
    """Light FPN over the four adapter maps (1/4 ... 1/32) -> logits at 1/4."""

    def __init__(self, dim: int, width: int, num_classes: int, *, rngs: nnx.Rngs):
        self.lateral = nnx.List([ConvNormAct(dim, width, 1, rngs=rngs) for _ in range(4)])
        self.smooth = nnx.List([ConvNormAct(width, width, 3, rngs=rngs) for _ in range(4)])
        self.fuse = ConvNormAct(4 * width, width, 3, rngs=rngs)
        self.classifier = nnx.Conv(width, num_classes, (1, 1), rngs=rngs)

    def __call__(self, feats: list[Float[Array, "b _ _ c"]]) -> Float[Array, "b h w k"]:
        lat = [f(x) for f, x in zip(self.lateral, feats, strict=True)]
        for i in range(len(lat) - 2, -1, -1):  # top-down
            lat[i] = lat[i] + layers.resize(lat[i + 1], lat[i].shape[1:3])
        hw = lat[0].shape[1:3]
        outs = [layers.resize(s(x), hw) for s, x in zip(self.smooth, lat, strict=True)]
        return self.classifier(self.fuse(jnp.concatenate(outs, axis=-1)))


class ViTAdapter(nnx.Module):
    """ViT-Adapter segmentation network.

    Args:
      in_channels: input channels (3 RGB, 2 BEV).
      num_classes: output classes.
      dim: ViT width.
      depth: ViT blocks; must be a multiple of ``interactions``.
      vit_heads: ViT attention heads.
      interactions: interaction blocks (the paper: 4).
      conv_inplanes: SPM stem width (the paper: 64).
      deform_heads: deformable-attention heads (the paper: 6).
      points: sampling points per head and level (the paper: 4).
      deform_ratio: value width ratio of the deformable attention (the paper: 1.0).
      cffn_ratio: ConvFFN hidden ratio (the paper: 0.25).
      init_values: injector ``gamma`` initial value (the paper: 0).
      pos_grid: (rows, cols) token grid the position embedding is stored for.
      head_width: FPN head width.
    """

    patch = 16

    def __init__(
        self,
        *,
        in_channels: int,
        num_classes: int,
        dim: int = 64,
        depth: int = 4,
        vit_heads: int = 2,
        interactions: int = 4,
        conv_inplanes: int = 16,
        deform_heads: int = 4,
        points: int = 4,
        deform_ratio: float = 1.0,
        cffn_ratio: float = 0.25,
        init_values: float = 0.0,
        pos_grid: tuple[int, int] = (32, 32),
        head_width: int = 32,
        rngs: nnx.Rngs,
    ):
        if depth % interactions:
            raise ValueError(f"ViTAdapter: depth {depth} must be a multiple of "
                             f"interactions {interactions}")
        self.pos_grid = tuple(int(v) for v in pos_grid)
        self.patch_embed = nnx.Conv(in_channels, dim, (self.patch, self.patch),
                                    strides=(self.patch, self.patch), padding="VALID", rngs=rngs)
        self.pos_embed = nnx.Param(nnx.initializers.truncated_normal(0.02)(
            rngs.params(), (1, self.pos_grid[0] * self.pos_grid[1], dim)))
        self.level_embed = nnx.Param(nnx.initializers.normal(1.0)(rngs.params(), (3, dim)))
        self.spm = SpatialPriorModule(in_channels, conv_inplanes, dim, rngs=rngs)
        per = depth // interactions
        self.interactions = nnx.List([
            InteractionBlock(dim, vit_heads, per, heads=deform_heads, points=points,
                             ratio=deform_ratio, cffn_ratio=cffn_ratio, init_values=init_values,
                             extra_extractors=2 if i == interactions - 1 else 0, rngs=rngs)
            for i in range(interactions)])
        self.up = nnx.ConvTranspose(dim, dim, (2, 2), strides=(2, 2), padding="VALID",
                                    kernel_init=layers.conv_init, rngs=rngs)
        self.norms = nnx.List([layers.norm(dim, rngs=rngs) for _ in range(4)])
        self.head = FPNHead(dim, head_width, num_classes, rngs=rngs)

    def _pos_embed(self, gh: int, gw: int) -> Float[Array, "1 t c"]:
        pe = self.pos_embed[...]
        if (gh, gw) == self.pos_grid:
            return pe
        d = pe.shape[-1]
        grid = pe.reshape(1, self.pos_grid[0], self.pos_grid[1], d)
        return jax.image.resize(grid, (1, gh, gw, d), method="cubic").reshape(1, gh * gw, d)

    def heads(self, x: Float[Array, "b h w c"], *, train: bool = False) -> SegOutputs:
        """Logits (the ViT-Adapter has no auxiliary heads; ``train`` changes nothing)."""
        del train
        x, hw = layers.pad_to_multiple(x, 32)
        b, h, w, _ = x.shape
        gh, gw = h // 16, w // 16
        shapes = ((2 * gh, 2 * gw), (gh, gw), (gh // 2, gw // 2))
        # spatial prior: 1/4 map kept, 1/8..1/32 flattened with level embeddings
        c1, c2, c3, c4 = self.spm(x)
        lvl = self.level_embed[...]
        c = jnp.concatenate(
            [m.reshape(b, -1, m.shape[-1]) + lvl[i][None, None, :]
             for i, m in enumerate((c2, c3, c4))], axis=1)
        # ViT tokens
        t = self.patch_embed(x)
        dim = t.shape[-1]
        t = t.reshape(b, gh * gw, dim) + self._pos_embed(gh, gw)
        vit_outs = []
        for block in self.interactions:
            t, c = block(t, c, (gh, gw), shapes)
            vit_outs.append(t.reshape(b, gh, gw, dim))
        # split the spatial tokens back into maps; 1/4 = stem + up(1/8)
        maps, start = [], 0
        for sh, sw in shapes:
            maps.append(c[:, start:start + sh * sw].reshape(b, sh, sw, dim))
            start += sh * sw
        f2, f3, f4 = maps
        f1 = self.up(f2) + c1
        # ViT stage k of K feeds pyramid level floor(level * K / 4) (the paper: K = 4, one each)
        k = len(vit_outs)
        x1, x2, x3, x4 = (vit_outs[lv * k // 4] for lv in range(4))
        feats = [
            f1 + layers.resize(x1, f1.shape[1:3]),
            f2 + layers.resize(x2, f2.shape[1:3]),
            f3 + x3,
            f4 + layers.resize(x4, f4.shape[1:3]),
        ]
        feats = [n(f) for n, f in zip(self.norms, feats, strict=True)]
        logits = layers.resize(self.head(feats), (h, w))
        return SegOutputs(layers.crop(logits, hw))

    def __call__(self, x: Float[Array, "b h w c"], *, train: bool = False
                 ) -> Float[Array, "b h w k"]:
        return self.heads(x, train=train).logits

