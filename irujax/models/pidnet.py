"""PIDNet (Xu et al., "PIDNet: A Real-time Semantic Segmentation Network Inspired by PID
Controllers", CVPR 2023), the small-variant topology, in Flax NNX.

Three branches share a stem that reaches 1/8 resolution:
- **I** (integral, context): deeper stride-2 residual stages to 1/16, 1/32, 1/64, then the
  parallel aggregation pyramid pooling module **PAPPM** (average pools 5/2, 9/4, 17/8 and
  global, each added to the unpooled projection, one grouped 3x3 conv over all four, a 1x1
  compression plus a 1x1 shortcut);
- **P** (proportional, detail): residual blocks kept at 1/8; after stages 3 and 4 it takes
  context from I through **Pag** (pixel-attention-guided fusion: ``s = sigmoid(<f_x(P),
  up(f_y(I))>)``, ``P <- (1 - s) P + s up(I)``);
- **D** (derivative, boundary): light blocks at 1/8 to which up-sampled I features are added
  (``diff3``/``diff4``).
The **Bag** fusion (the small variant's "light" form) mixes them with boundary attention
``e = sigmoid(D)``: ``conv_p((1 - e) I + P) + conv_i(I + e P)``. A segmentation head on the
fused features gives the logits at 1/8, bilinearly up-sampled to the input resolution.

Training heads (``heads(x, train=True)``): the auxiliary semantic head on P after stage 3 and
the 1-channel boundary head on D after stage 4, both up-sampled to the input resolution; the
loss of ``irujax.training.losses`` uses them as the paper does (``l0`` auxiliary CE, ``l1`` weighted
boundary BCE, ``l3`` boundary-aware CE).

Sizes follow PIDNet-S (``m=2, n=3``, light Bag, PAPPM) with ``planes`` (published 32),
``ppm_planes`` (96) and ``head_planes`` (128) configurable; irujax's defaults are halved for
the CPU. Differences: GroupNorm for BatchNorm (see ``layers``); inputs are zero-padded to a
multiple of 8 and the logits cropped back, so any size works.
"""

import jax
import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, Float

from irujax.models import layers
from irujax.models.layers import ConvNormAct, NormActConv, SegOutputs


class BasicBlock(nnx.Module):
    """ResNet basic block: 3x3 (stride s) -> norm -> ReLU -> 3x3 -> norm, + shortcut, ReLU
    unless ``no_relu``. The shortcut is a 1x1 conv + norm when the shape changes."""

    expansion = 1

    def __init__(self, cin: int, planes: int, stride: int = 1, *, no_relu: bool = False,
                 rngs: nnx.Rngs):
        self.c1 = ConvNormAct(cin, planes, 3, stride, rngs=rngs)
        self.c2 = ConvNormAct(planes, planes, 3, act=False, rngs=rngs)
        self.down = (ConvNormAct(cin, planes, 1, stride, act=False, rngs=rngs)
                     if stride != 1 or cin != planes else None)
        self.no_relu = no_relu

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h2 w2 d"]:
        res = x if self.down is None else self.down(x)
        y = self.c2(self.c1(x)) + res
        return y if self.no_relu else jax.nn.relu(y)


class Bottleneck(nnx.Module):
    """ResNet bottleneck with expansion 2: 1x1 -> 3x3 (stride s) -> 1x1 to ``2 * planes``,
    + shortcut; no output ReLU unless ``no_relu=False`` (PIDNet's default for this block)."""

    expansion = 2

    def __init__(self, cin: int, planes: int, stride: int = 1, *, no_relu: bool = True,
                 rngs: nnx.Rngs):
        cout = planes * self.expansion
        self.c1 = ConvNormAct(cin, planes, 1, rngs=rngs)
        self.c2 = ConvNormAct(planes, planes, 3, stride, rngs=rngs)
        self.c3 = ConvNormAct(planes, cout, 1, act=False, rngs=rngs)
        self.down = (ConvNormAct(cin, cout, 1, stride, act=False, rngs=rngs)
                     if stride != 1 or cin != cout else None)
        self.no_relu = no_relu

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h2 w2 d"]:
        res = x if self.down is None else self.down(x)
        y = self.c3(self.c2(self.c1(x))) + res
        return y if self.no_relu else jax.nn.relu(y)


def _stage(block: type, cin: int, planes: int, blocks: int, stride: int = 1, *,
           rngs: nnx.Rngs):
    """``blocks`` blocks (PIDNet's rule): the first strides and keeps its block's default
    output ReLU; of the others only the last drops the ReLU."""
    out = [block(cin, planes, stride, rngs=rngs)]
    for i in range(1, blocks):
        out.append(block(planes * block.expansion, planes, 1, no_relu=i == blocks - 1, rngs=rngs))
    return nnx.List(out)


def _run(stage, x: Float[Array, "b h w c"]) -> Float[Array, "b h2 w2 d"]:
    for blk in stage:
        x = blk(x)
    return x


class PAPPM(nnx.Module):
    """Parallel aggregation pyramid pooling (PIDNet-S/M context module)."""

    def __init__(self, cin: int, branch: int, cout: int, *, rngs: nnx.Rngs):
        self.scale0 = NormActConv(cin, branch, 1, rngs=rngs)
        self.scales = nnx.List([NormActConv(cin, branch, 1, rngs=rngs) for _ in range(4)])
        self.process = NormActConv(4 * branch, 4 * branch, 3, groups=4, rngs=rngs)
        self.compression = NormActConv(5 * branch, cout, 1, rngs=rngs)
        self.shortcut = NormActConv(cin, cout, 1, rngs=rngs)

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h w d"]:
        hw = x.shape[1:3]
        x0 = self.scale0(x)
        pooled = [
            layers.avg_pool(x, 5, 2),
            layers.avg_pool(x, 9, 4),
            layers.avg_pool(x, 17, 8),
            jnp.mean(x, axis=(1, 2), keepdims=True),
        ]
        branches = [layers.resize(s(p), hw) + x0 for s, p in zip(self.scales, pooled, strict=True)]
        y = self.process(jnp.concatenate(branches, axis=-1))
        return self.compression(jnp.concatenate([x0, y], axis=-1)) + self.shortcut(x)


class PagFM(nnx.Module):
    """Pixel-attention-guided fusion of detail ``x`` (P) with context ``y`` (I)."""

    def __init__(self, cin: int, mid: int, *, rngs: nnx.Rngs):
        self.f_x = ConvNormAct(cin, mid, 1, act=False, rngs=rngs)
        self.f_y = ConvNormAct(cin, mid, 1, act=False, rngs=rngs)

    def __call__(self, x: Float[Array, "b h w c"], y: Float[Array, "b h2 w2 c"]
                 ) -> Float[Array, "b h w c"]:
        hw = x.shape[1:3]
        y_q = layers.resize(self.f_y(y), hw)
        sim = jax.nn.sigmoid(jnp.sum(self.f_x(x) * y_q, axis=-1, keepdims=True))
        return (1.0 - sim) * x + sim * layers.resize(y, hw)


class LightBag(nnx.Module):
    """Boundary-attention-guided fusion, light form: ``conv_p((1-e) i + p) + conv_i(i + e p)``."""

    def __init__(self, cin: int, cout: int, *, rngs: nnx.Rngs):
        self.conv_p = ConvNormAct(cin, cout, 1, act=False, rngs=rngs)
        self.conv_i = ConvNormAct(cin, cout, 1, act=False, rngs=rngs)

    def __call__(self, p: Float[Array, "b h w c"], i: Float[Array, "b h w c"],
                 d: Float[Array, "b h w c"]) -> Float[Array, "b h w d"]:
        e = jax.nn.sigmoid(d)
        return self.conv_p((1.0 - e) * i + p) + self.conv_i(i + e * p)


class SegHead(nnx.Module):
    """norm -> ReLU -> 3x3 conv -> norm -> ReLU -> 1x1 conv (with bias)."""

    def __init__(self, cin: int, mid: int, cout: int, *, rngs: nnx.Rngs):
        self.a = NormActConv(cin, mid, 3, rngs=rngs)
        self.b = NormActConv(mid, cout, 1, bias=True, rngs=rngs)

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h w d"]:
        return self.b(self.a(x))


class PIDNet(nnx.Module):
    """PIDNet, small-variant topology.

    Args:
      in_channels: input channels (3 RGB, 2 BEV).
      num_classes: output classes.
      planes: base width (published PIDNet-S: 32).
      ppm_planes: PAPPM branch width (published: 96).
      head_planes: segmentation-head width (published: 128).
      m: residual blocks per stage in the stem and P branch (published S: 2).
      n: residual blocks per stage in the I branch (published S: 3).
    """

    def __init__(
        self,
        *,
        in_channels: int,
        num_classes: int,
        planes: int = 16,
        ppm_planes: int = 48,
        head_planes: int = 64,
        m: int = 2,
        n: int = 3,
        rngs: nnx.Rngs,
    ):
        if min(planes, ppm_planes, head_planes, m, n) < 1:
            raise ValueError("PIDNet: planes, ppm_planes, head_planes, m and n must be >= 1")
        p = planes
        self.stem = nnx.List([ConvNormAct(in_channels, p, 3, 2, rngs=rngs),
                              ConvNormAct(p, p, 3, 2, rngs=rngs)])
        self.layer1 = _stage(BasicBlock, p, p, m, rngs=rngs)
        self.layer2 = _stage(BasicBlock, p, 2 * p, m, 2, rngs=rngs)
        # I branch
        self.layer3 = _stage(BasicBlock, 2 * p, 4 * p, n, 2, rngs=rngs)
        self.layer4 = _stage(BasicBlock, 4 * p, 8 * p, n, 2, rngs=rngs)
        self.layer5 = _stage(Bottleneck, 8 * p, 8 * p, 2, 2, rngs=rngs)
        self.spp = PAPPM(16 * p, ppm_planes, 4 * p, rngs=rngs)
        # P branch
        self.compression3 = ConvNormAct(4 * p, 2 * p, 1, act=False, rngs=rngs)
        self.compression4 = ConvNormAct(8 * p, 2 * p, 1, act=False, rngs=rngs)
        self.pag3 = PagFM(2 * p, p, rngs=rngs)
        self.pag4 = PagFM(2 * p, p, rngs=rngs)
        self.layer3_p = _stage(BasicBlock, 2 * p, 2 * p, m, rngs=rngs)
        self.layer4_p = _stage(BasicBlock, 2 * p, 2 * p, m, rngs=rngs)
        self.layer5_p = _stage(Bottleneck, 2 * p, 2 * p, 1, rngs=rngs)
        # D branch
        self.layer3_d = BasicBlock(2 * p, p, no_relu=True, rngs=rngs)
        self.layer4_d = _stage(Bottleneck, p, p, 1, rngs=rngs)
        self.diff3 = ConvNormAct(4 * p, p, 3, act=False, rngs=rngs)
        self.diff4 = ConvNormAct(8 * p, 2 * p, 3, act=False, rngs=rngs)
        self.layer5_d = _stage(Bottleneck, 2 * p, 2 * p, 1, rngs=rngs)
        # fusion and heads
        self.bag = LightBag(4 * p, 4 * p, rngs=rngs)
        self.head = SegHead(4 * p, head_planes, num_classes, rngs=rngs)
        self.head_p = SegHead(2 * p, head_planes, num_classes, rngs=rngs)
        self.head_d = SegHead(2 * p, p, 1, rngs=rngs)

    def heads(self, x: Float[Array, "b h w c"], *, train: bool = False) -> SegOutputs:
        """Logits, and with ``train=True`` also the auxiliary P and boundary D heads."""
        x, hw = layers.pad_to_multiple(x, 8)
        full = x.shape[1:3]
        x = _run(self.stem, x)
        x = _run(self.layer1, x)
        x = jax.nn.relu(_run(self.layer2, jax.nn.relu(x)))
        eighth = x.shape[1:3]
        # stage 3
        xp = _run(self.layer3_p, x)
        xd = self.layer3_d(x)
        x = jax.nn.relu(_run(self.layer3, x))
        xp = self.pag3(xp, self.compression3(x))
        xd = xd + layers.resize(self.diff3(x), eighth)
        aux_p = xp
        # stage 4
        x = jax.nn.relu(_run(self.layer4, x))
        xp = _run(self.layer4_p, jax.nn.relu(xp))
        xd = _run(self.layer4_d, jax.nn.relu(xd))
        xp = self.pag4(xp, self.compression4(x))
        xd = xd + layers.resize(self.diff4(x), eighth)
        aux_d = xd
        # stage 5
        xp = _run(self.layer5_p, jax.nn.relu(xp))
        xd = _run(self.layer5_d, jax.nn.relu(xd))
        xi = layers.resize(self.spp(_run(self.layer5, x)), eighth)
        logits = self.head(self.bag(xp, xi, xd))

        def up(t):
            return layers.crop(layers.resize(t, full), hw)

        if not train:
            return SegOutputs(up(logits))
        return SegOutputs(up(logits), up(self.head_p(aux_p)), up(self.head_d(aux_d)))

    def __call__(self, x: Float[Array, "b h w c"], *, train: bool = False
                 ) -> Float[Array, "b h w k"]:
        return self.heads(x, train=False).logits
