"""irujax's segmentation networks: U-Net, PIDNet and ViT-Adapter in Flax NNX.

One interface for all three::

    model = build("pidnet", in_channels=3, num_classes=4, rngs=nnx.Rngs(0), planes=16)
    logits_BHWC = model(x_BHWC)                   # float32 in, class scores at the input size
    outs = model.heads(x_BHWC, train=True)        # SegOutputs(logits, aux_logits, boundary_logits)

Inputs: the camera net takes ``preprocess_camera(rgb_uint8)`` (``[0, 1]`` then fixed
per-channel normalisation); the BEV net takes ``irujax.stages.bev.bev_image`` (mean intensity in
[0, 1], occupancy) unchanged. Classes are ``irujax.types.MapClass`` (4, background included).

An ``Ensemble`` of trained networks (``python -m train.ensemble``) reads as one network: its
logits are the log of the members' mean class probability.

Checkpoints: ``load(path) -> (model, meta)`` restores a model written by ``python -m
train.segnet`` or ``python -m train.ensemble``; ``load_default("camera" | "bev")`` the one
shipped in ``irujax/checkpoints/``.
"""

from typing import Any

from flax import nnx

from irujax.errors import ConfigError
from irujax.models.checkpoint import MODALITIES, load, load_default, save
from irujax.models.ensemble import Ensemble
from irujax.models.layers import SegOutputs
from irujax.models.pidnet import PIDNet
from irujax.models.preprocess import (
    CAMERA_MEAN,
    CAMERA_STD,
    normalize_camera,
    preprocess_camera,
)
from irujax.models.unet import UNet
from irujax.models.vit_adapter import ViTAdapter

ARCHITECTURES: dict[str, type] = {"unet": UNet, "pidnet": PIDNet, "vit_adapter": ViTAdapter,
                                  "ensemble": Ensemble}
"""Architecture name -> NNX module class (each takes ``in_channels``, ``num_classes``,
``rngs`` and its own size keywords; ``ensemble``'s is ``members``, see
``irujax.models.ensemble``)."""


def build(name: str, *, in_channels: int, num_classes: int = 4, rngs: nnx.Rngs,
          **size: Any) -> nnx.Module:
    """Builds architecture ``name`` (``unet``, ``pidnet``, ``vit_adapter``, ``ensemble``).

    Args:
      name: architecture name, a key of ``ARCHITECTURES``.
      in_channels: input channels (3 for the camera, 2 for the BEV image).
      num_classes: output channels (``irujax.types.NUM_CLASSES`` = 4).
      rngs: parameter RNG streams.
      **size: the architecture's size keywords (``UNet(base=, depth=, max_width=)``,
        ``PIDNet(planes=, ppm_planes=, head_planes=, m=, n=)``, ``ViTAdapter(dim=, depth=,
        ...)``); omitted ones take the CPU-sized defaults.

    Raises:
      ConfigError: unknown architecture or size keyword.
    """
    if name not in ARCHITECTURES:
        raise ConfigError(f"unknown architecture {name!r}; expected one of "
                          f"{', '.join(ARCHITECTURES)}", field="model")
    cls = ARCHITECTURES[name]
    try:
        return cls(in_channels=in_channels, num_classes=num_classes, rngs=rngs, **size)
    except TypeError as e:
        raise ConfigError(f"bad size keyword for {name}: {e}", field="model_size") from None
    except ValueError as e:
        raise ConfigError(str(e), field="model_size") from None


def count_params(model: nnx.Module) -> int:
    """Number of scalar parameters (``nnx.Param`` leaves) of ``model``."""
    import jax
    import numpy as np

    return int(sum(np.prod(x.shape) for x in jax.tree.leaves(nnx.state(model, nnx.Param))))


__all__ = [
    "ARCHITECTURES",
    "CAMERA_MEAN",
    "CAMERA_STD",
    "Ensemble",
    "MODALITIES",
    "PIDNet",
    "SegOutputs",
    "UNet",
    "ViTAdapter",
    "build",
    "count_params",
    "load",
    "load_default",
    "normalize_camera",
    "preprocess_camera",
    "save",
]
