"""Exact float64 nearest-neighbour distances between raster pixel clouds.

A mask becomes the point set ``{(row, col) * resolution}`` of its non-zero pixels. Distances
are computed in pixel units with ``scipy.spatial.cKDTree`` (exact Euclidean distances of integer
offsets) and scaled by the resolution; HDMapNet's float32 ``torch.cdist`` instead has a noise
floor of about 1e-3 m (docs/metrics.md).
"""

import numpy as np
from scipy.spatial import cKDTree


def pixel_cloud(flat: np.ndarray, width: int) -> np.ndarray:
    """(N, 2) float64 ``(row, col)`` of flat pixel indices ``row * width + col``."""
    flat = np.asarray(flat, dtype=np.int64)
    return np.stack([flat // width, flat % width], axis=-1).astype(np.float64)


class PixelCloud:
    """A pixel set with its KD-tree and bounding box, built once and queried many times.

    Args:
      flat: sorted flat pixel indices (``row * width + col``).
      width: canvas columns.
    """

    def __init__(self, flat: np.ndarray, width: int):
        self.flat = np.asarray(flat, dtype=np.int64)
        self.points = pixel_cloud(self.flat, width)
        self._tree = None
        if len(self.points):
            self.lo = self.points.min(axis=0)
            self.hi = self.points.max(axis=0)
        else:
            self.lo = self.hi = np.zeros(2)

    def __len__(self) -> int:
        return len(self.flat)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points)
        return self._tree

    def distances_from(self, other: "PixelCloud") -> np.ndarray:
        """(len(other),) distance, in pixels, from each pixel of ``other`` to this set."""
        if len(self) == 0:
            raise ValueError("distance to an empty pixel set is undefined")
        d, _ = self.tree.query(other.points, k=1)
        return np.asarray(d, dtype=np.float64)

    def box_gap(self, other: "PixelCloud") -> float:
        """Distance in pixels between the bounding boxes: a lower bound of every point distance."""
        gap = np.maximum(0.0, np.maximum(self.lo - other.hi, other.lo - self.hi))
        return float(np.hypot(gap[0], gap[1]))


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two sorted flat pixel-index sets; 0.0 when both are empty.

    >>> mask_iou(np.array([1, 2, 3]), np.array([2, 3, 4, 5]))
    0.4
    """
    inter = np.intersect1d(a, b, assume_unique=True).size
    union = a.size + b.size - inter
    return inter / union if union else 0.0


def instance_chamfer(pred: PixelCloud, gt: PixelCloud, resolution: float) -> tuple[float, float]:
    """(mean_a d(a, G), mean_b d(b, P)) in metres for two non-empty instance pixel clouds."""
    d_pg = float(np.mean(gt.distances_from(pred))) * resolution
    d_gp = float(np.mean(pred.distances_from(gt))) * resolution
    return d_pg, d_gp
