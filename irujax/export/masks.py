"""Segmentation pictures: class masks, confidence maps and overlays as PNG files.

What ``irujax segment`` writes per input (``irujax.segment``'s ``Segmentation``):

- ``<name>.mask.png``: 8-bit class ids (0 background, 1 lane_divider, 2 stop_line,
  3 ped_crossing) at the input's resolution;
- ``<name>.confidence.png``: 8-bit top class probability, ``round(255 p)`` (0 in empty BEV
  cells);
- ``<name>.overlay.png``: the input (image, or the BEV intensity image) with the mask in the
  classes' display colours.
"""

import io
from pathlib import Path

import numpy as np

from irujax.segment import Segmentation
from irujax.stages import bev
from irujax.types import CLASS_COLORS_RGB, NUM_CLASSES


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
