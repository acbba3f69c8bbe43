"""An ensemble of segmentation networks that reads as one network.

``Ensemble`` holds member networks that each see their own channels of one input (the
members' inputs concatenated along the channel axis, in member order) and returns the log of
the mean of their class probabilities. A softmax of that is the members' mean probability, so
everything that takes a network's logits (argmax, confidence threshold, softmax) works on an
ensemble unchanged, and an ensemble checkpoint is an ordinary checkpoint directory
(``architecture`` ``"ensemble"``, ``sizes`` ``{"members": [...]}``, one orbax tree holding
every member's variables).

Why: a BEV network that reads the LiDAR's raw intensity and one that reads the contrast
against each range ring's asphalt fail on different sensors (the first where the intensity
scale differs from its training sensors', the second where a ring's asphalt level is poorly
estimated); averaging their probabilities keeps what each gets right on sensors it has not
seen. ``python -m train.ensemble`` writes such a checkpoint from trained member checkpoints.

Each member is described by ``{"architecture", "sizes", "in_channels"}``; ``member_meta``
gives the member checkpoints' own ``meta.json`` content, kept in the ensemble's meta.
"""

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
from flax import nnx
from jaxtyping import Array, Float

from irujax.models.layers import SegOutputs

_PROB_FLOOR = 1e-12  # log of an exactly-zero mean probability stays finite


class Ensemble(nnx.Module):
    """Members' mean class probability, as log-probabilities (logits of that mean).

    Args:
      in_channels: the input's channels, the sum of the members' ``in_channels``.
      num_classes: classes of every member.
      rngs: parameter RNG streams (members are built in order from them).
      members: per member ``{"architecture": name, "sizes": {...}, "in_channels": c}``.
    """

    def __init__(self, *, in_channels: int, num_classes: int, rngs: nnx.Rngs,
                 members: Sequence[dict[str, Any]]):
        from irujax.models import build

        if len(members) < 2:
            raise ValueError(f"an ensemble needs two or more members, got {len(members)}")
        channels = [int(m["in_channels"]) for m in members]
        if sum(channels) != in_channels:
            raise ValueError(f"the members take {sum(channels)} input channels "
                             f"({'+'.join(map(str, channels))}), the ensemble {in_channels}")
        for m in members:
            if m["architecture"] == "ensemble":
                raise ValueError("an ensemble member cannot itself be an ensemble")
        self.channels = tuple(channels)
        self.num_classes = int(num_classes)
        self.members = nnx.List([
            build(m["architecture"], in_channels=c, num_classes=num_classes, rngs=rngs,
                  **{k: tuple(v) if isinstance(v, list) else v
                     for k, v in dict(m.get("sizes") or {}).items()})
            for m, c in zip(members, channels)
        ])

    def probabilities(self, x: Float[Array, "b h w c"]) -> Float[Array, "b h w k"]:
        """Each member's softmax on its channels of ``x``, averaged (float32)."""
        if x.shape[-1] != sum(self.channels):
            raise ValueError(f"expected {sum(self.channels)} input channels, got {x.shape[-1]}")
        total, start = None, 0
        for net, c in zip(self.members, self.channels):
            p = jax.nn.softmax(net(x[..., start:start + c]).astype(jnp.float32), axis=-1)
            total = p if total is None else total + p
            start += c
        return total / len(self.channels)

    def heads(self, x: Float[Array, "b h w c"], *, train: bool = False) -> SegOutputs:
        return SegOutputs(self(x, train=train), None, None)

    def __call__(self, x: Float[Array, "b h w c"], *, train: bool = False
                 ) -> Float[Array, "b h w k"]:  # fmt: skip
        if train:
            raise ValueError("an ensemble is assembled from trained members, not trained; "
                             "train each member with python -m train.segnet")
        return jnp.log(jnp.maximum(self.probabilities(x), _PROB_FLOOR))


def member_index(meta: dict[str, Any], *, architecture: str, sizes: dict[str, Any],
                 bev_input: str | None = None) -> int | None:
    """Index of the member of an ensemble checkpoint's ``meta`` with this architecture, size
    keywords and (BEV) input, or None."""
    for i, m in enumerate(meta.get("member_meta") or ()):
        if (m.get("architecture") == architecture and m.get("sizes") == sizes
                and (bev_input is None or (m.get("bev_input") or "intensity") == bev_input)):
            return i
    return None
