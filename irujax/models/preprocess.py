"""The camera network's input transform, shared by training and inference.

``preprocess_camera(rgb_uint8, size=None)`` = optional antialiased resize to ``size`` =
(width, height), scale to [0, 1], then per-channel ``(x - mean) / std`` with ImageNet's
constants (fixed; no pretrained weights are used, they are just a well-known normalisation).
Training applies its photometric augmentations in [0, 1] between the two steps, so it calls
``normalize_camera`` directly on the augmented image; the constants live only here.

The BEV network's input needs no transform: ``irujax.stages.bev.bev_image`` is already in [0, 1].
"""

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, UInt8

CAMERA_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
CAMERA_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)


def normalize_camera(rgb01: Float[Array, "*b h w 3"]) -> Float[Array, "*b h w 3"]:
    """``(rgb01 - CAMERA_MEAN) / CAMERA_STD`` per channel; ``rgb01`` in [0, 1].

    >>> import jax.numpy as jnp
    >>> y = normalize_camera(jnp.asarray([[[0.485, 0.456, 0.406]]], jnp.float32))
    >>> bool(jnp.allclose(y, 0.0, atol=1e-6))
    True
    """
    shape = (1,) * (rgb01.ndim - 1) + (3,)
    mean = jnp.asarray(CAMERA_MEAN, jnp.float32).reshape(shape)
    std = jnp.asarray(CAMERA_STD, jnp.float32).reshape(shape)
    return (rgb01 - mean) / std


def preprocess_camera(
    rgb: UInt8[Array, "*b h w 3"] | UInt8[np.ndarray, "*b h w 3"],
    size: tuple[int, int] | None = None,
) -> Float[Array, "*b hh ww 3"]:
    """RGB uint8 images -> the camera network's float32 input.

    Args:
      rgb: (..., H, W, 3) uint8 RGB (one image or a batch).
      size: (width, height) of the network input (the checkpoint's ``input_size``); when it
        differs from (W, H) the image is resized with an antialiased linear filter first.

    Returns:
      (..., height, width, 3) float32, normalised per channel.
    """
    x = jnp.asarray(rgb).astype(jnp.float32) * (1.0 / 255.0)
    if size is not None:
        w, h = int(size[0]), int(size[1])
        if (x.shape[-2], x.shape[-3]) != (w, h):
            x = jax.image.resize(x, (*x.shape[:-3], h, w, 3), method="linear", antialias=True)
    return normalize_camera(x)
