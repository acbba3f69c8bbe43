"""Building blocks shared by irujax's segmentation networks (Flax NNX, NHWC, float32).

Normalisation is GroupNorm everywhere a published network has BatchNorm. The reason: irujax
trains with 2-8 images per device on CPU, where batch statistics are noisy and running averages
disagree with training; GroupNorm has no running state, so ``train=True`` and ``train=False``
normalise identically and a data-parallel step equals a single-device step without a
cross-device statistics all-reduce. Groups: ``gcd(channels, 8)``.
"""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, Float

# He (fan-out) normal init for convolutions, as PIDNet and ViT-Adapter initialise theirs.
conv_init = nnx.initializers.variance_scaling(2.0, "fan_out", "normal")


def num_groups(channels: int) -> int:
    """GroupNorm groups for ``channels`` features: ``gcd(channels, 8)``.

    >>> num_groups(16), num_groups(12), num_groups(3)
    (8, 4, 1)
    """
    return math.gcd(channels, 8)


def norm(channels: int, *, rngs: nnx.Rngs) -> nnx.GroupNorm:
    """GroupNorm over ``channels`` features (the stand-in for BatchNorm; see module doc)."""
    return nnx.GroupNorm(channels, num_groups=num_groups(channels), epsilon=1e-5, rngs=rngs)


def conv(
    cin: int,
    cout: int,
    kernel: int = 3,
    stride: int = 1,
    *,
    groups: int = 1,
    bias: bool = False,
    rngs: nnx.Rngs,
) -> nnx.Conv:
    """A 2-D convolution with symmetric ``kernel // 2`` zero padding (PyTorch-style).

    With stride 2 and an even input size ``n`` the output has ``n // 2`` pixels, whose centres
    sit where PyTorch's would; explicit padding (not ``"SAME"``) keeps that true for odd ``n``.
    """
    p = kernel // 2
    return nnx.Conv(
        cin,
        cout,
        (kernel, kernel),
        strides=(stride, stride),
        padding=((p, p), (p, p)),
        feature_group_count=groups,
        use_bias=bias,
        kernel_init=conv_init,
        rngs=rngs,
    )


class ConvNormAct(nnx.Module):
    """conv -> GroupNorm -> (ReLU unless ``act=False``)."""

    def __init__(
        self,
        cin: int,
        cout: int,
        kernel: int = 3,
        stride: int = 1,
        *,
        act: bool = True,
        groups: int = 1,
        rngs: nnx.Rngs,
    ):
        self.conv = conv(cin, cout, kernel, stride, groups=groups, rngs=rngs)
        self.norm = norm(cout, rngs=rngs)
        self.act = act

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h2 w2 d"]:
        y = self.norm(self.conv(x))
        return jax.nn.relu(y) if self.act else y


class NormActConv(nnx.Module):
    """GroupNorm -> ReLU -> conv: the pre-activation unit of PIDNet's PAPPM and heads."""

    def __init__(
        self, cin: int, cout: int, kernel: int = 1, *, groups: int = 1, bias: bool = False,
        rngs: nnx.Rngs,
    ):
        self.norm = norm(cin, rngs=rngs)
        self.conv = conv(cin, cout, kernel, groups=groups, bias=bias, rngs=rngs)

    def __call__(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h w d"]:
        return self.conv(jax.nn.relu(self.norm(x)))


def resize(x: Float[Array, "b h w c"], hw: tuple[int, int]) -> Float[Array, "b hh ww c"]:
    """Bilinear resize to ``hw`` = (rows, cols), half-pixel centres (PyTorch
    ``align_corners=False``); identity when the size already matches."""
    if x.shape[1:3] == tuple(hw):
        return x
    return jax.image.resize(x, (x.shape[0], hw[0], hw[1], x.shape[3]), method="bilinear")


def pad_to_multiple(
    x: Float[Array, "b h w c"], multiple: int
) -> tuple[Float[Array, "b hp wp c"], tuple[int, int]]:
    """Zero-pads rows and columns at the bottom/right up to a multiple of ``multiple``.

    Returns the padded array and the original ``(rows, cols)`` for ``crop``.
    """
    h, w = x.shape[1], x.shape[2]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph or pw:
        x = jnp.pad(x, ((0, 0), (0, ph), (0, pw), (0, 0)))
    return x, (h, w)


def crop(x: Float[Array, "b h w c"], hw: tuple[int, int]) -> Float[Array, "b hh ww c"]:
    """The top-left ``hw`` = (rows, cols) window: undoes ``pad_to_multiple``."""
    return x[:, : hw[0], : hw[1], :]


def avg_pool(x: Float[Array, "b h w c"], kernel: int, stride: int) -> Float[Array, "b h2 w2 c"]:
    """Average pooling with ``kernel // 2`` zero padding counted in the mean (PyTorch's
    ``AvgPool2d(k, s, k // 2)`` default ``count_include_pad=True``)."""
    p = kernel // 2
    total = jax.lax.reduce_window(
        x, 0.0, jax.lax.add, (1, kernel, kernel, 1), (1, stride, stride, 1),
        ((0, 0), (p, p), (p, p), (0, 0)))
    return total * (1.0 / (kernel * kernel))


def max_pool(x: Float[Array, "b h w c"], kernel: int, stride: int) -> Float[Array, "b h2 w2 c"]:
    """Max pooling with ``kernel // 2`` padding (padded cells never win)."""
    p = kernel // 2
    return nnx.max_pool(x, (kernel, kernel), strides=(stride, stride), padding=((p, p), (p, p)))


class SegOutputs(NamedTuple):
    """Everything a network predicts, at the input resolution.

    Attributes:
      logits: (B, H, W, C) class scores; what ``model(x)`` returns.
      aux_logits: (B, H, W, C) an auxiliary semantic head used only by the training loss
        (PIDNet's P-branch head), or None.
      boundary_logits: (B, H, W, 1) a boundary head used only by the training loss
        (PIDNet's D-branch head), or None.
    """

    logits: Float[Array, "b h w c"]
    aux_logits: Float[Array, "b h w c"] | None = None
    boundary_logits: Float[Array, "b h w 1"] | None = None
