"""Segmentation networks at inference: the camera and BEV branches' networks and parameters.

The mapping pipeline (``irujax.pipeline``) runs the networks inside its jitted programs:

- ``SegNet``: a Flax NNX network split for jit (``split_network``), the parameters its only
  pytree leaves;
- ``segment_camera``: class maps of a batch of images, -1 where the top class probability is
  below the camera branch's ``min_confidence``; at the network's input size, or with
  multi-scale inference (``CameraParams.inference_scales``) at its largest scale;
- ``segment_bev``: a class per BEV cell from the network's input image (padded to a multiple
  of 32 for the net);
- ``CameraParams`` / ``LidarParams``: the two branches' parameters.

``irujax segment`` and the site checks (``irujax.adapt``) look at single inputs with the same
preprocessing, at the input's resolution (``segment_image``, ``segment_bev_state``):

- a mask of class ids (0 background, 1 lane_divider, 2 stop_line, 3 ped_crossing) at the
  input's resolution (images: their own pixels; BEV: one pixel per grid cell, row ``i`` = cell
  ``i`` along x from ``x_min``, column ``j`` = cell ``j`` along y from ``y_min``, the grid's own
  array order). A pixel whose top class probability is below the branch's ``min_confidence``
  is 0, as the pipeline treats it (unsure = no evidence); BEV cells without a LiDAR return
  are 0;
- the top class probability per pixel (0 in empty BEV cells).

Camera probabilities are computed at the network's input size (and at each further inference
scale) and resized (linear) to the image's size before the argmax, so the mask is the
network's decision interpolated, not a blocky nearest-neighbour enlargement.
``irujax.export.masks`` writes them as PNG files.
"""

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, UInt8

from irujax.errors import ConfigError
from irujax.stages import bev
from irujax.types import CLASS_NAMES, NUM_CLASSES, GridSpec

# --------------------------------------------------------------------------------------------
# The branches' parameters
# --------------------------------------------------------------------------------------------

SCALE_FUSIONS = ("mean", "max")
"""Ways to combine the camera network's class probabilities over inference scales."""


@dataclasses.dataclass(frozen=True)
class CameraParams:
    """The camera branch: per-pixel classes, then votes of projected ground points per cell.

    Attributes:
      min_confidence: pixels whose top softmax probability is below this are "unsure" and
        cast no vote (the branch degrades to no evidence rather than wrong evidence).
      min_votes: a cell needs at least this many votes for its winning map class.
      min_fraction: ... and that class must hold at least this fraction of all the votes
        (background included) the cell received from the camera.
      min_intensity_contrast: the LiDAR intensity gate of data-level fusion (beyond the
        paper): a camera-labelled cell is kept only if its mean LiDAR intensity is at least
        this multiple of the mean intensity of the occupied cells around it
        (``contrast_window`` cells square). Paint returns several times brighter than asphalt,
        so this removes what the camera's coarse ground footprint smears onto asphalt (far
        stop lines and crossing edges span a metre of road in one pixel row). 0 turns the
        gate off (the paper's plain union). Cells without LiDAR neighbours are not gated.
      contrast_window: side of the square window of the local background, cells (odd).
      inference_scales: the network runs on each image at these integer multiples of its
        input size (multi-scale inference, beyond the paper); the class map is at the largest
        (e.g. 512 x 288 and 1024 x 576 for ``(1, 2)``), and ground points are projected into
        that finer map. A far divider one or two pixels wide at the input size is three or
        four at twice it, while a near zebra bar that fills the network's view at twice the
        size is whole at the input size: the scales see different markings. ``(1,)`` is
        single-scale inference at the input size. ``None`` (the default) chooses by modality
        (``PipelineConfig.camera_scales``): ``(1, 2)`` when the camera maps alone, ``(1,)``
        beside the LiDAR branch, whose paint already gives the far markings (measured on
        held-out and benchmark scenes, docs/robust-mapping.md: the second scale raised
        camera-only maps on every set and lowered fused ones on the randomized scenes).
      scale_fusion: how the scales' class probabilities (each resized, linear, to the largest
        scale's map) are combined: ``"max"`` takes each map class's largest probability and
        background's smallest, renormalised (a marking any scale sees is kept; the default:
        on held-out and benchmark scenes its camera-only maps were as good as or better than
        ``"mean"``'s, the average, see docs/robust-mapping.md).
    """

    min_confidence: float = 0.5
    min_votes: int = 1
    min_fraction: float = 0.5
    min_intensity_contrast: float = 1.5
    contrast_window: int = 21
    inference_scales: tuple[int, ...] | None = None
    scale_fusion: str = "max"

    def __post_init__(self):
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"camera.min_confidence must be in [0, 1], got {self.min_confidence}")
        if self.min_votes < 1:
            raise ValueError(f"camera.min_votes must be >= 1, got {self.min_votes}")
        if not 0.0 < self.min_fraction <= 1.0:
            raise ValueError(f"camera.min_fraction must be in (0, 1], got {self.min_fraction}")
        if self.min_intensity_contrast < 0:
            raise ValueError(
                f"camera.min_intensity_contrast must be >= 0, got {self.min_intensity_contrast}"
            )
        if self.contrast_window < 1 or self.contrast_window % 2 == 0:
            raise ValueError(f"camera.contrast_window must be odd, got {self.contrast_window}")
        scales = self.inference_scales
        if scales is not None and (not isinstance(scales, tuple) or not scales
                or not all(isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= 4
                           for k in scales)
                or len(set(scales)) != len(scales)):  # fmt: skip
            raise ValueError("camera.inference_scales must be a tuple of distinct integers "
                             f"in 1..4, got {scales!r}")
        if self.scale_fusion not in SCALE_FUSIONS:
            raise ValueError(f"camera.scale_fusion must be one of {', '.join(SCALE_FUSIONS)}, "
                             f"got {self.scale_fusion!r}")


@dataclasses.dataclass(frozen=True)
class LidarParams:
    """The LiDAR branch: the BEV net's class per occupied cell.

    Attributes:
      min_confidence: cells whose top softmax probability is below this stay background.
    """

    min_confidence: float = 0.5

    def __post_init__(self):
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"lidar.min_confidence must be in [0, 1], got {self.min_confidence}")


# --------------------------------------------------------------------------------------------
# Networks in the pipeline's programs
# --------------------------------------------------------------------------------------------


@jax.tree_util.register_pytree_node_class
class SegNet:
    """A segmentation network split for jit: static graph + parameter state (+ metadata).

    A pytree whose only leaves are the parameters; the graph definition and the input size
    are static (part of the compiled program's cache key), ``meta`` stays on the host.
    """

    def __init__(self, graphdef: Any, state: Any, input_size: tuple[int, int] = (0, 0),
                 meta: dict | None = None, input_kind: str = "intensity"):
        self.graphdef = graphdef
        self.state = state
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.meta = dict(meta or {})
        self.input_kind = str(input_kind)

    def tree_flatten(self):
        return (self.state,), (self.graphdef, self.input_size, self.input_kind)

    @classmethod
    def tree_unflatten(cls, aux, children):
        return cls(aux[0], children[0], aux[1], input_kind=aux[2])


def split_network(model: Any, meta: dict) -> SegNet:
    """A Flax NNX module -> ``SegNet`` (``nnx.split``), ready to pass into jitted programs.

    ``meta["input_size"]`` = (width, height) of a camera net's input; BEV nets take the grid,
    as the input ``meta["bev_input"]`` names (``irujax.stages.bev.BEV_INPUTS``; networks trained
    before that key existed took ``"intensity"``).
    """
    from flax import nnx

    graphdef, state = nnx.split(model)
    size = meta.get("input_size") or (0, 0)
    kind = meta.get("bev_input") or "intensity"
    if meta.get("modality") == "bev":
        try:
            bev.input_parts(kind)
        except ValueError:
            raise ConfigError(f"unknown BEV network input {kind!r}; expected one of "
                              f"{', '.join(bev.BEV_INPUTS)} or several joined by '+'",
                              field="meta.bev_input") from None
    return SegNet(graphdef, state, (int(size[0]), int(size[1])), meta, input_kind=kind)


def _apply(net: SegNet, x: jax.Array) -> jax.Array:
    from flax import nnx

    return nnx.merge(net.graphdef, net.state)(x)


def _top_class(prob: jax.Array, min_confidence: float) -> jax.Array:
    """Argmax class per pixel of class probabilities, -1 where the top one is below the
    threshold."""
    cls = jnp.argmax(prob, axis=-1).astype(jnp.int32)
    return jnp.where(jnp.max(prob, axis=-1) >= jnp.float32(min_confidence), cls, -1)


def class_map_size(net: SegNet, scales: tuple[int, ...] = (1,)) -> tuple[int, int]:
    """(width, height) of the camera class map for ``scales``: the network's input size times
    the largest scale. The mapping pipeline reads its images at this size."""
    k = max(scales)
    return net.input_size[0] * k, net.input_size[1] * k


def camera_probabilities(
    net: SegNet, images: Any, *, scales: tuple[int, ...] = (1,), fusion: str = "max",
    size: tuple[int, int] | None = None,
) -> Float[Array, "b h w 4"]:  # fmt: skip
    """Class probabilities of a batch of images, over inference scales.

    Args:
      net: the camera network.
      images: (B, H, W, 3) uint8 RGB at any size (resized to each scale's input here).
      scales: integer multiples of the network's input size to run it at.
      fusion: ``"mean"`` or ``"max"`` (see ``CameraParams.scale_fusion``).
      size: (width, height) of the result; default ``class_map_size(net, scales)``. Each
        scale's probabilities are resized (linear) to it.

    Returns:
      (B, h, w, 4) float32 probabilities summing to 1 per pixel.
    """
    from irujax.models import preprocess_camera

    if fusion not in SCALE_FUSIONS:
        raise ValueError(f"unknown scale fusion {fusion!r}")
    w, h = size or class_map_size(net, scales)
    probs = []
    for k in scales:
        x = preprocess_camera(images, size=(net.input_size[0] * k, net.input_size[1] * k))
        p = jax.nn.softmax(_apply(net, x).astype(jnp.float32), axis=-1)
        if p.shape[1:3] != (h, w):
            p = jax.image.resize(p, (p.shape[0], h, w, p.shape[-1]), method="linear")
        probs.append(p)
    stack = jnp.stack(probs)
    if fusion == "mean":
        prob = jnp.mean(stack, axis=0)
    else:
        prob = jnp.concatenate([jnp.min(stack[..., :1], axis=0),
                                jnp.max(stack[..., 1:], axis=0)], axis=-1)  # fmt: skip
    return prob / jnp.sum(prob, axis=-1, keepdims=True)


def segment_camera(
    net: SegNet, images: Any, *, min_confidence: float, scales: tuple[int, ...] = (1,),
    fusion: str = "max",
) -> Int[Array, "b h w"]:  # fmt: skip
    """Camera class maps of a batch, -1 where the top class probability is below
    ``min_confidence``, at ``class_map_size(net, scales)``.

    Args:
      net: the camera network.
      images: (B, H, W, 3) uint8 RGB at any size (resized to each scale's input here).
      min_confidence: see ``CameraParams``.
      scales, fusion: multi-scale inference (``CameraParams.inference_scales`` and
        ``scale_fusion``); the default ``(1,)`` is the network at its input size.
    """
    prob = camera_probabilities(net, images, scales=scales, fusion=fusion)
    return _top_class(prob, min_confidence)


def _pad_to(x: jax.Array, multiple: int) -> jax.Array:
    nx, ny = x.shape[-3], x.shape[-2]
    px, py = (-nx) % multiple, (-ny) % multiple
    return jnp.pad(x, ((0, 0), (0, px), (0, py), (0, 0)))


def segment_bev(
    net: SegNet, image: Float[Array, "nx ny c"], *, min_confidence: float
) -> Int[Array, "nx ny"]:
    """BEV class per cell from the network's input image (``irujax.stages.bev.network_input`` of the
    net's ``input_kind``; padded to a multiple of 32 for the net)."""
    nx, ny = image.shape[:2]
    logits = _apply(net, _pad_to(image[None], 32))[0, :nx, :ny]
    prob = jax.nn.softmax(logits.astype(jnp.float32), axis=-1)
    return jnp.maximum(_top_class(prob, min_confidence), 0)


# --------------------------------------------------------------------------------------------
# Single inputs at their own resolution (irujax segment, site checks)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Segmentation:
    """One input's segmentation at the input's resolution.

    Attributes:
      mask: (H, W) uint8 class id, 0 where unsure or unobserved.
      confidence: (H, W) float32 top class probability (0 where unobserved).
      probabilities: (H, W, 4) float32 class probabilities (background where unobserved).
    """

    mask: np.ndarray
    confidence: np.ndarray
    probabilities: np.ndarray

    def class_fractions(self) -> dict[str, float]:
        """Fraction of the input's pixels given to each class."""
        n = max(self.mask.size, 1)
        return {CLASS_NAMES[c]: round(float(np.count_nonzero(self.mask == c)) / n, 6)
                for c in range(NUM_CLASSES)}  # fmt: skip


def _camera_probabilities(net: SegNet, image: jax.Array, height: int, width: int,
                          scales: tuple[int, ...], fusion: str) -> jax.Array:  # fmt: skip
    return camera_probabilities(net, image[None], scales=scales, fusion=fusion,
                                size=(width, height))[0]  # fmt: skip


_camera_probabilities_jit = jax.jit(_camera_probabilities,
                                    static_argnames=("height", "width", "scales", "fusion"))


def decide(prob: np.ndarray, min_confidence: float, observed: np.ndarray | None = None
           ) -> Segmentation:  # fmt: skip
    """Mask and confidence from class probabilities: argmax, 0 below ``min_confidence`` and
    outside ``observed``."""
    prob = np.asarray(prob, np.float32)
    conf = prob.max(axis=-1)
    mask = prob.argmax(axis=-1).astype(np.uint8)
    mask[conf < np.float32(min_confidence)] = 0
    if observed is not None:
        mask[~observed] = 0
        conf = np.where(observed, conf, 0.0).astype(np.float32)
        prob = np.where(observed[..., None], prob, np.eye(NUM_CLASSES, dtype=np.float32)[0])
    return Segmentation(mask, conf, prob)


def segment_image(net: SegNet, image: UInt8[np.ndarray, "h w 3"], *, min_confidence: float,
                  scales: tuple[int, ...] = (1,), fusion: str = "max") -> Segmentation:  # fmt: skip
    """The camera network on one RGB image, at the image's resolution (``scales`` and
    ``fusion``: multi-scale inference, as in ``camera_probabilities``)."""
    h, w = image.shape[:2]
    prob = _camera_probabilities_jit(net, jnp.asarray(image, jnp.uint8), height=h, width=w,
                                     scales=tuple(scales), fusion=fusion)  # fmt: skip
    return decide(np.asarray(prob), min_confidence)


def _bev_probabilities(net: SegNet, state: bev.BevState, grid: GridSpec) -> jax.Array:
    stats = bev.cell_stats(state.sum_intensity, state.count, state.sum_z)
    image = bev.network_input(stats, kind=net.input_kind, grid=grid)
    nx, ny = image.shape[:2]
    logits = _apply(net, _pad_to(image[None], 32))[0, :nx, :ny]
    return jax.nn.softmax(logits.astype(jnp.float32), axis=-1)


_bev_probabilities_jit = jax.jit(_bev_probabilities, static_argnames=("grid",))


def segment_bev_state(net: SegNet, state: bev.BevState, *, grid: GridSpec,
                      min_confidence: float) -> Segmentation:  # fmt: skip
    """The BEV network on an accumulated grid (``irujax.pipeline.lidar_stage``'s input)."""
    prob = np.asarray(_bev_probabilities_jit(net, state, grid=grid))
    return decide(prob, min_confidence, observed=np.asarray(state.count) > 0)
