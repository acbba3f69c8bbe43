"""Cross-modal agreement: do the camera's paint pixels and the LiDAR's paint returns coincide?

Road paint is retro-reflective: a LiDAR ground return from paint is several times brighter
than the asphalt at the same range, whatever the sensor's intensity scale. So without any
label the two sensors check each other:

- *LiDAR paint*: a ground point (``irujax.stages.ground``) whose intensity exceeds
  ``PAINT_CONTRAST`` times the median intensity of the ground points of its range ring in the
  same frame (rings ``RING_WIDTH_M`` wide around the sensor, ``r = floor(hypot(x, y) / w)``;
  the median is the lower one, element ``(n - 1) // 2`` of the ring's sorted intensities; a
  ring with fewer than ``MIN_RING_POINTS`` ground points has no paint).
- every ground point the camera sees confidently has a camera class: the class of the pixel
  it projects to (``irujax.stages.project``; -1 = outside the image, behind the camera or unsure).

Over those points, per frame, ``histogram`` counts ``H[p, c, d]``: LiDAR paint or not
(``p``), camera class ``c`` (0 background .. 3), distance band ``d`` (``DISTANCE_BANDS_M``
on ``hypot(x, y)``). From the sums over frames, ``scores`` reports

- ``camera_supported``: of the camera's paint points (``c > 0``), the fraction that are LiDAR
  paint, overall, per class and per band (the camera's precision as the LiDAR sees it);
- ``lidar_supported``: of the LiDAR paint points the camera sees, the fraction the camera
  calls paint, overall and per band, and how they split over the camera's classes.

The points stand for the camera's pixels (each ground point samples the pixel it lands on),
so the fractions are over pixels weighted by the LiDAR's sampling density. Paint lines are
narrower than a far pixel's ground footprint, so ``camera_supported`` is lower than
``lidar_supported`` for a perfect camera; both fall when the calibration is off, which is
what ``irujax.calibcheck`` uses.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.types import CLASS_NAMES, NUM_CLASSES

RING_WIDTH_M = 5.0
PAINT_CONTRAST = 4.0
MIN_RING_POINTS = 20
NUM_RINGS = 64  # rings beyond NUM_RINGS * RING_WIDTH_M (320 m) share the last one
DISTANCE_BANDS_M: tuple[float, ...] = (0.0, 20.0, 40.0, 60.0, math.inf)

_In = Array | np.ndarray


def ring_of(points: Float[_In, "... n 3"], ring_width: float = RING_WIDTH_M) -> Int[Array, "... n"]:
    """Range ring of each point (clipped to the last of ``NUM_RINGS``)."""
    p = jnp.asarray(points, jnp.float32)
    r = jnp.floor(jnp.hypot(p[..., 0], p[..., 1]) / jnp.float32(ring_width))
    return jnp.clip(r, 0, NUM_RINGS - 1).astype(jnp.int32)


def lidar_paint(
    points: Float[_In, "n 3"],
    intensity: Float[_In, " n"],
    ground: Bool[_In, " n"],
    *,
    contrast: float = PAINT_CONTRAST,
    ring_width: float = RING_WIDTH_M,
    min_ring_points: int = MIN_RING_POINTS,
) -> Bool[Array, " n"]:
    """LiDAR paint of one frame (module docstring): ground points brighter than ``contrast``
    times their ring's median ground intensity."""
    ground = jnp.asarray(ground, bool)
    inten = jnp.asarray(intensity, jnp.float32)
    ring = jnp.where(ground, ring_of(points, ring_width), NUM_RINGS)  # non-ground sort last
    order = jnp.lexsort((inten, ring))
    sorted_i = inten[order]
    count = jax.ops.segment_sum(ground.astype(jnp.int32), ring, num_segments=NUM_RINGS + 1)
    start = jnp.cumsum(count) - count
    idx = jnp.clip(start + (count - 1) // 2, 0, inten.shape[0] - 1)
    median = jnp.where(count > 0, sorted_i[idx], jnp.inf)
    enough = count >= min_ring_points
    return ground & enough[ring] & (inten > jnp.float32(contrast) * median[ring])


def band_of(points: Float[_In, "... n 3"]) -> Int[Array, "... n"]:
    """Distance band index of each point (``DISTANCE_BANDS_M``)."""
    p = jnp.asarray(points, jnp.float32)
    d = jnp.hypot(p[..., 0], p[..., 1])
    edges = jnp.asarray(DISTANCE_BANDS_M[1:-1], jnp.float32)
    return jnp.searchsorted(edges, d, side="right").astype(jnp.int32)


def histogram(
    points: Float[_In, "n 3"],
    paint: Bool[_In, " n"],
    camera_class: Int[_In, " n"],
) -> Int[Array, "2 4 d"]:
    """``H[p, c, d]`` over the points with a camera class (``camera_class >= 0``)."""
    bands = len(DISTANCE_BANDS_M) - 1
    seen = jnp.asarray(camera_class) >= 0
    c = jnp.clip(jnp.asarray(camera_class), 0, NUM_CLASSES - 1)
    idx = (jnp.asarray(paint).astype(jnp.int32) * NUM_CLASSES + c) * bands + band_of(points)
    h = jax.ops.segment_sum(seen.astype(jnp.int32), idx, num_segments=2 * NUM_CLASSES * bands)
    return h.reshape(2, NUM_CLASSES, bands)


def chunk_histogram(
    points: Float[_In, "b n 3"],
    intensity: Float[_In, "b n"],
    ground: Bool[_In, "b n"],
    camera_class: Int[_In, "b n"],
) -> Int[Array, "2 4 d"]:
    """``histogram`` summed over a chunk's frames (LiDAR paint found per frame)."""
    paint = jax.vmap(lidar_paint)(points, intensity, ground)
    cls = jnp.where(jnp.asarray(ground), jnp.asarray(camera_class), -1)
    return jnp.sum(jax.vmap(histogram)(points, paint, cls), axis=0)


def empty_histogram() -> np.ndarray:
    """An all-zero ``H`` (int64)."""
    return np.zeros((2, NUM_CLASSES, len(DISTANCE_BANDS_M) - 1), np.int64)


def _frac(num, den) -> float | None:
    return round(float(num) / float(den), 4) if den > 0 else None


def band_names() -> list[str]:
    """``"0-20m"``, ..., ``"60m+"``."""
    e = DISTANCE_BANDS_M
    return [f"{e[i]:g}-{e[i + 1]:g}m" if math.isfinite(e[i + 1]) else f"{e[i]:g}m+"
            for i in range(len(e) - 1)]  # fmt: skip


def scores(hist: np.ndarray | Array) -> dict:
    """The agreement numbers of a histogram summed over frames (module docstring)."""
    h = np.asarray(hist, np.int64)
    bands = band_names()
    cam = h[:, 1:, :]  # camera paint points, by LiDAR paint, class, band
    lid = h[1]  # LiDAR paint points, by camera class, band
    out = {
        "camera_supported": _frac(cam[1].sum(), cam.sum()),
        "lidar_supported": _frac(lid[1:].sum(), lid.sum()),
        "camera_supported_by_class": {CLASS_NAMES[c]: _frac(h[1, c].sum(), h[:, c].sum())
                                      for c in range(1, NUM_CLASSES)},  # fmt: skip
        "camera_supported_by_band": {b: _frac(cam[1, :, i].sum(), cam[:, :, i].sum())
                                     for i, b in enumerate(bands)},  # fmt: skip
        "lidar_supported_by_band": {b: _frac(lid[1:, i].sum(), lid[:, i].sum())
                                    for i, b in enumerate(bands)},  # fmt: skip
        "lidar_paint_camera_class": {CLASS_NAMES[c]: _frac(lid[c].sum(), lid.sum())
                                     for c in range(NUM_CLASSES)},  # fmt: skip
        "points": {"camera_paint": int(cam.sum()), "lidar_paint_seen": int(lid.sum()),
                   "seen": int(h.sum())},
        "definition": (f"ground points seen confidently by the camera; LiDAR paint = intensity "
                       f"> {PAINT_CONTRAST:g} x the median of its {RING_WIDTH_M:g} m range "
                       "ring in its frame"),
    }
    return out
