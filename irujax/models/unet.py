"""U-Net (Ronneberger et al., MICCAI 2015) in Flax NNX.

The published structure: a contracting path of ``depth`` levels, each two 3x3 conv + ReLU
units followed by a 2x2 max pool that halves the resolution and a doubling of the width; a
bottleneck of two more units; an expanding path where each level up-samples with a 2x2
transposed convolution ("up-conv") that halves the width, concatenates the skip connection of
the same level, and applies two 3x3 units; a 1x1 convolution to the class scores.

Differences from the paper, all deliberate:
- "same" zero-padded convolutions instead of "valid" ones, so the output is at the input
  resolution without the paper's overlap-tile cropping;
- GroupNorm after every convolution (``layers`` module doc explains why not BatchNorm);
- widths ``base * 2**level`` capped at ``max_width`` (the paper: 64 ... 1024), so that the
  network can be made small enough for a CPU;
- inputs of any size: they are zero-padded bottom/right to a multiple of ``2**depth`` and the
  logits cropped back.
"""

import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, Float

from irujax.models import layers
from irujax.models.layers import ConvNormAct, SegOutputs


class DoubleConv(nnx.Module):
    """Two 3x3 conv -> GroupNorm -> ReLU units."""

    def __init__(self, cin: int, cout: int, *, rngs: nnx.Rngs):
        self.a = ConvNormAct(cin, cout, 3, rngs=rngs)
        self.b = ConvNormAct(cout, cout, 3, rngs=rngs)

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h w d"]:
        return self.b(self.a(x))


class UNet(nnx.Module):
    """U-Net with ``depth`` down-samplings.

    Args:
      in_channels: input channels (3 for RGB, 2 for the BEV image).
      num_classes: output channels.
      base: width of the first level; level ``i`` has ``min(base * 2**i, max_width)``.
      depth: number of 2x down-samplings (the paper: 4).
      max_width: cap on the width of any level.
    """

    def __init__(
        self,
        *,
        in_channels: int,
        num_classes: int,
        base: int = 8,
        depth: int = 4,
        max_width: int = 256,
        rngs: nnx.Rngs,
    ):
        if base < 1 or depth < 1 or max_width < base:
            raise ValueError(f"UNet: need base >= 1, depth >= 1, max_width >= base; "
                             f"got base={base}, depth={depth}, max_width={max_width}")
        widths = [min(base * 2**i, max_width) for i in range(depth + 1)]
        self.depth = depth
        self.down = nnx.List(
            [DoubleConv(in_channels if i == 0 else widths[i - 1], widths[i], rngs=rngs)
             for i in range(depth)]
        )
        self.bottleneck = DoubleConv(widths[depth - 1], widths[depth], rngs=rngs)
        self.up = nnx.List(
            [nnx.ConvTranspose(widths[i + 1], widths[i], (2, 2), strides=(2, 2),
                               padding="VALID", kernel_init=layers.conv_init, rngs=rngs)
             for i in reversed(range(depth))]
        )
        self.dec = nnx.List(
            [DoubleConv(2 * widths[i], widths[i], rngs=rngs) for i in reversed(range(depth))]
        )
        self.classifier = nnx.Conv(widths[0], num_classes, (1, 1), rngs=rngs)

    def heads(self, x: Float[Array, "b h w c"], *, train: bool = False) -> SegOutputs:
        """All outputs (U-Net has only the main head). ``train`` changes nothing here."""
        del train
        x, hw = layers.pad_to_multiple(x, 2**self.depth)
        skips = []
        for block in self.down:
            x = block(x)
            skips.append(x)
            x = nnx.max_pool(x, (2, 2), strides=(2, 2))
        x = self.bottleneck(x)
        for up, dec, skip in zip(self.up, self.dec, reversed(skips), strict=True):
            x = dec(jnp.concatenate([up(x), skip], axis=-1))
        return SegOutputs(layers.crop(self.classifier(x), hw))

    def __call__(self, x: Float[Array, "b h w c"], *, train: bool = False
                 ) -> Float[Array, "b h w k"]:
        return self.heads(x, train=train).logits

