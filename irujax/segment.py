"""What the networks see: class masks, confidence maps and overlays of single inputs.

``irujax segment`` runs the camera network on images and the BEV network on a sequence's
accumulated BEV grid, with the same code the mapping pipeline runs
(``irujax.pipeline.segment_camera``'s preprocessing and ``irujax.pipeline.lidar_stage``'s
network input), and writes per input:

- ``<name>.mask.png``: 8-bit class ids (0 background, 1 lane_divider, 2 stop_line,
  3 ped_crossing) at the input's resolution (images: their own pixels; BEV: one pixel per
  grid cell, row ``i`` = cell ``i`` along x from ``x_min``, column ``j`` = cell ``j`` along y
  from ``y_min``, the grid's own array order). A pixel whose top class probability is below
  the branch's ``min_confidence`` is 0, as the pipeline treats it (unsure = no evidence);
  BEV cells without a LiDAR return are 0.
- ``<name>.confidence.png``: 8-bit top class probability, ``round(255 p)`` (0 in empty BEV
  cells).
- ``<name>.overlay.png``: the input (image, or the BEV intensity image) with the mask in the
  classes' display colours.

Camera probabilities are computed at the network's input size and resized (linear) to the
image's size before the argmax, so the mask is the network's decision interpolated, not a
blocky nearest-neighbour enlargement.
"""

import dataclasses
import io
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, UInt8

from irujax import pipeline
from irujax.stages import bev
from irujax.types import CLASS_COLORS_RGB, CLASS_NAMES, NUM_CLASSES, GridSpec

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
"""File names a folder's images are recognised by (case-insensitive); given files are read
whatever their name (the format is sniffed from the bytes)."""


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


def _camera_probabilities(net: pipeline.SegNet, image: jax.Array, height: int,
                          width: int) -> jax.Array:  # fmt: skip
    from irujax.models import preprocess_camera

    x = preprocess_camera(image[None], size=net.input_size)
    prob = jax.nn.softmax(pipeline._apply(net, x).astype(jnp.float32), axis=-1)[0]
    if prob.shape[:2] != (height, width):
        prob = jax.image.resize(prob, (height, width, prob.shape[-1]), method="linear")
    return prob / jnp.sum(prob, axis=-1, keepdims=True)


_camera_probabilities_jit = jax.jit(_camera_probabilities, static_argnames=("height", "width"))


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


def segment_image(net: pipeline.SegNet, image: UInt8[np.ndarray, "h w 3"], *,
                  min_confidence: float) -> Segmentation:  # fmt: skip
    """The camera network on one RGB image, at the image's resolution."""
    h, w = image.shape[:2]
    prob = _camera_probabilities_jit(net, jnp.asarray(image, jnp.uint8), height=h, width=w)
    return decide(np.asarray(prob), min_confidence)


def _bev_probabilities(net: pipeline.SegNet, state: bev.BevState, grid: GridSpec) -> jax.Array:
    stats = bev.cell_stats(state.sum_intensity, state.count, state.sum_z)
    image = bev.network_input(stats, kind=net.input_kind, grid=grid)
    nx, ny = image.shape[:2]
    logits = pipeline._apply(net, pipeline._pad_to(image[None], 32))[0, :nx, :ny]
    return jax.nn.softmax(logits.astype(jnp.float32), axis=-1)


_bev_probabilities_jit = jax.jit(_bev_probabilities, static_argnames=("grid",))


def segment_bev_state(net: pipeline.SegNet, state: bev.BevState, *, grid: GridSpec,
                      min_confidence: float) -> Segmentation:  # fmt: skip
    """The BEV network on an accumulated grid (``irujax.pipeline.lidar_stage``'s input)."""
    prob = np.asarray(_bev_probabilities_jit(net, state, grid=grid))
    return decide(prob, min_confidence, observed=np.asarray(state.count) > 0)


def accumulate(records, cfg: pipeline.PipelineConfig) -> tuple[bev.BevState, int]:
    """The BEV grid of ``records``' point clouds (ground, gridding; no camera), and how many
    frames were read."""
    from irujax.io.reader import ReadStats, iter_chunks

    cfg = dataclasses.replace(cfg, modality="lidar", max_frames=None)
    state = bev.init(cfg.grid, NUM_CLASSES)
    stats = ReadStats()
    for chunk, _ in iter_chunks([r for r in records if r.pointcloud_path is not None],
                                chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                                image_size=None, load_images=False, stats=stats):  # fmt: skip
        state, _ = pipeline.chunk_update_jit(state, chunk, None, cfg=cfg)
    return state, stats.frames


def colour_mask(mask: np.ndarray) -> np.ndarray:
    """(H, W) class ids -> (H, W, 3) uint8 display colours (background black)."""
    lut = np.array([CLASS_COLORS_RGB[c] for c in range(NUM_CLASSES)], np.uint8)
    return lut[np.clip(mask, 0, NUM_CLASSES - 1)]


def overlay(base_rgb: np.ndarray, mask: np.ndarray, alpha: float = 0.6) -> np.ndarray:
    """``base_rgb`` with the mask's classes blended in at ``alpha`` (background unchanged)."""
    base = np.asarray(base_rgb, np.float32)
    col = colour_mask(mask).astype(np.float32)
    paint = (mask > 0)[..., None]
    out = np.where(paint, (1 - alpha) * base + alpha * col, base)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def bev_picture(state: bev.BevState) -> np.ndarray:
    """The BEV mean intensity as a grey (nx, ny, 3) image, scaled to its 99th percentile."""
    img = np.asarray(bev.bev_image(state.sum_intensity, state.count))
    inten, occ = img[..., 0], img[..., 1] > 0
    top = float(np.percentile(inten[occ], 99)) if occ.any() else 1.0
    grey = np.where(occ, 40 + 215 * np.clip(inten / max(top, 1e-6), 0, 1), 0)
    return np.repeat(np.rint(grey).astype(np.uint8)[..., None], 3, axis=-1)


def png_bytes(array: np.ndarray) -> bytes:
    """A (H, W) uint8 (grey) or (H, W, 3) uint8 (RGB) array as PNG bytes."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(array)).save(buf, format="PNG")
    return buf.getvalue()


def write_segmentation(out_dir: Path, name: str, seg: Segmentation, base_rgb: np.ndarray
                       ) -> list[str]:  # fmt: skip
    """Writes ``name``'s mask, confidence and overlay PNGs into ``out_dir``; their names."""
    files = {
        f"{name}.mask.png": seg.mask,
        f"{name}.confidence.png": np.rint(255 * np.clip(seg.confidence, 0, 1)).astype(np.uint8),
        f"{name}.overlay.png": overlay(base_rgb, seg.mask),
    }
    for fname, arr in files.items():
        (out_dir / fname).write_bytes(png_bytes(arr))
    return list(files)


def unique_names(stems: list[str]) -> list[str]:
    """Output names for the inputs' stems, made portable (``irujax.io.names.safe_component``)
    and unique (a repeated name gets ``-2``, ``-3``, ...).

    >>> unique_names(["a", "b", "a", "a-2"])
    ['a', 'b', 'a-2', 'a-2-2']
    """
    from irujax.io.names import safe_component

    taken: set[str] = set()
    out = []
    for s in stems:
        base = safe_component(s, fallback="input")
        name, k = base, 1
        while name in taken:
            k += 1
            name = f"{base}-{k}"
        taken.add(name)
        out.append(name)
    return out
