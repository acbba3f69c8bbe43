"""Statistical outlier removal (SOR) with Open3D's exact rules, as a keep mask.

Matches Open3D's ``PointCloud::remove_statistical_outlier(nb_neighbors, std_ratio)``
(``cpp/open3d/geometry/PointCloud.cpp``, ``RemoveStatisticalOutliers``; k-NN by
``KDTreeFlann::SearchKNN``) on the cloud made of the valid points. With ``n`` valid points and
``k = min(nb_neighbors, n)``:

1. ``m_i`` = mean Euclidean distance from point i to its k nearest points of the cloud, **the
   point itself included** (it is its own nearest neighbour, at distance 0). With fewer valid
   points than ``nb_neighbors``, all ``n`` are used (nanoflann returns ``min(k, n)``).
2. ``mu = sum_{m_i > 0} m_i / n`` (every point has a neighbour, so Open3D's ``valid_distances``
   is ``n``; points with ``m_i == 0`` add nothing to the sum but count in ``n``).
3. ``sigma = sqrt(sum_{m_i > 0} (m_i - mu)^2 / (n - 1))``: Bessel's correction; points with
   ``m_i == 0`` are left out of the sum. With ``n == 1``, ``0 / 0`` makes sigma NaN and nothing
   is kept, as in Open3D.
4. keep ``i`` iff ``m_i > 0`` **and** ``m_i < mu + std_ratio * sigma`` (strict). So points whose
   k nearest are all duplicates of themselves (``m_i == 0``, e.g. ``nb_neighbors == 1``) are
   removed.

Invalid points are not part of the cloud and are never kept; no valid point -> nothing kept.
Coordinates should be finite: a valid NaN/inf point has no neighbours in either backend (mean
distance 0), so it is removed.
The statistics run in float32; a point whose ``m_i`` is within about 1e-5 relative of the
threshold may be decided differently from a float64 computation.

k-NN backends (``OutlierParams.backend``):

- ``"warp"``: exact k-NN on a Warp ``HashGrid`` (``kernels.neighbors.knn_mean_distance``,
  through ``wp.jax_callable``). A first query radius ``search_radius``; points with fewer than
  k neighbours inside it are re-queried with the radius doubled until none is left, so the
  result is exact for any density. Fast on CPU and GPU.
- ``"jnp"``: brute force, ``lax.top_k`` over blocks of ``block_size`` queries against all
  points: O(N^2) work, fine on a GPU for tens of thousands of points, slow on CPU (about 40 s
  for 100k points on 2 cores).

>>> import jax.numpy as jnp, numpy as np
>>> grid = np.stack(np.meshgrid(np.arange(10.0), np.arange(10.0)), -1).reshape(-1, 2)
>>> pts = np.c_[grid, np.zeros(100)].astype(np.float32)
>>> pts[0] = (30.0, 30.0, 5.0)  # one far outlier
>>> keep = remove_statistical_outliers(jnp.asarray(pts), jnp.ones(100, bool),
...                                    params=OutlierParams(nb_neighbors=8, std_ratio=2.0))
>>> bool(keep[0]), int(keep.sum())
(False, 99)
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from irujax.arrays import point_cloud


def _knb():
    """``kernels.neighbors``, imported on first use: importing irujax needs no Warp (the training
    code and the jnp backends run without it), the Warp backends do."""
    from kernels import neighbors

    return neighbors


BACKENDS = ("warp", "jnp")

_In = Array | np.ndarray


@dataclasses.dataclass(frozen=True)
class OutlierParams:
    """Parameters of statistical outlier removal (Open3D names).

    Attributes:
      nb_neighbors: k, neighbours per point, the point itself included (Open3D's rule).
      std_ratio: the threshold is ``mean + std_ratio * std`` of the per-point mean distances.
      backend: ``"warp"`` (hash-grid k-NN) or ``"jnp"`` (blocked brute force).
      search_radius: first query radius of the ``"warp"`` k-NN, metres (doubled for the points
        that have fewer than k neighbours inside it; it only affects speed, never the result).
        1 m suits one raw roadside frame (k = 20) and 0.1 m BEV cell centroids alike.
      block_size: queries per block of the ``"jnp"`` brute force.
    """

    nb_neighbors: int = 20
    std_ratio: float = 2.0
    backend: str = "warp"
    search_radius: float = 1.0
    block_size: int = 256

    def __post_init__(self):
        if self.nb_neighbors < 1:
            raise ValueError(f"OutlierParams.nb_neighbors must be >= 1, got {self.nb_neighbors}")
        if not self.std_ratio > 0:
            raise ValueError(f"OutlierParams.std_ratio must be > 0, got {self.std_ratio}")
        if self.backend not in BACKENDS:
            raise ValueError(
                f"OutlierParams.backend must be one of {BACKENDS}, got {self.backend!r}"
            )
        if not self.search_radius > 0:
            raise ValueError(f"OutlierParams.search_radius must be > 0, got {self.search_radius}")
        if self.block_size < 1:
            raise ValueError(f"OutlierParams.block_size must be >= 1, got {self.block_size}")


def compact(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"]
) -> tuple[Float[Array, "n 3"], Array, Array]:
    """Valid points moved to the front in order: ``(packed, pos, num_valid)``.

    ``packed[pos[i]] == points[i]`` for valid ``i`` (``pos`` is the exclusive rank of i among
    the valid points); rows past ``num_valid`` are zero. ``num_valid`` has shape (1,) int32.
    """
    p, v = point_cloud(points, valid)
    n = p.shape[0]
    pos = jnp.cumsum(v, dtype=jnp.int32) - 1
    packed = jnp.zeros_like(p).at[jnp.where(v, pos, n)].set(p, mode="drop")
    return packed, pos, jnp.sum(v, dtype=jnp.int32)[None]


def _knn_mean_jnp(p: jax.Array, v: jax.Array, k: int, block: int) -> jax.Array:
    n = p.shape[0]
    kk = min(k, n)
    b = min(block, n)
    pad = (-n) % b
    queries = jnp.concatenate([p, jnp.zeros((pad, 3), jnp.float32)]).reshape(-1, b, 3)
    inf = jnp.float32(jnp.inf)

    def one_block(q: jax.Array) -> jax.Array:
        d2 = (
            (q[:, None, 0] - p[None, :, 0]) ** 2
            + (q[:, None, 1] - p[None, :, 1]) ** 2
            + (q[:, None, 2] - p[None, :, 2]) ** 2
        )
        d2 = jnp.where(v[None, :] & jnp.isfinite(d2), d2, inf)  # NaN rows: no neighbours
        neg, _ = jax.lax.top_k(-d2, kk)  # the kk smallest squared distances, ascending
        d2k = -neg
        finite = d2k < inf
        total = jnp.sum(jnp.where(finite, jnp.sqrt(jnp.where(finite, d2k, 0.0)), 0.0), axis=1)
        return total / jnp.maximum(jnp.sum(finite, axis=1), 1).astype(jnp.float32)

    return jax.lax.map(one_block, queries).reshape(-1)[:n]


def knn_mean_distances(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"], *, params: OutlierParams
) -> Float[Array, " n"]:
    """Step 1: the mean distance of every valid point to its ``min(k, n)`` nearest (self included).

    Returns (N,) float32, 0 for invalid points.
    """
    p, v = point_cloud(points, valid)
    n = p.shape[0]
    if n == 0:
        return jnp.zeros((0,), jnp.float32)
    if params.backend == "jnp":
        return jnp.where(v, _knn_mean_jnp(p, v, params.nb_neighbors, params.block_size), 0.0)
    packed, pos, num_valid = compact(p, v)
    mean_packed, _ = _knb().knn_mean_distance(
        packed, num_valid, int(params.nb_neighbors), float(params.search_radius)
    )
    return jnp.where(v, mean_packed[jnp.clip(pos, 0, n - 1)], 0.0)


def sor_keep_mask(
    mean_distance: Float[_In, " n"], valid: Bool[_In, " n"], *, std_ratio: float
) -> Bool[Array, " n"]:
    """Steps 2-4 (Open3D's statistics) from per-point mean distances."""
    m = jnp.asarray(mean_distance, dtype=jnp.float32)
    v = jnp.asarray(valid)
    n = jnp.sum(v, dtype=jnp.int32).astype(jnp.float32)
    positive = v & (m > 0)
    mu = jnp.sum(jnp.where(positive, m, 0.0)) / n
    sq = jnp.sum(jnp.where(positive, (m - mu) ** 2, 0.0))
    sigma = jnp.sqrt(sq / (n - 1.0))
    return positive & (m < mu + jnp.float32(std_ratio) * sigma)


def remove_statistical_outliers(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"], *, params: OutlierParams
) -> Bool[Array, " n"]:
    """The keep mask of statistical outlier removal, Open3D's rules (module docstring).

    Args:
      points: (N, 3) float32, metres.
      valid: (N,) bool; the cloud is the valid points.
      params: ``nb_neighbors``, ``std_ratio`` and the k-NN backend.

    Returns:
      (N,) bool: True for valid inliers (Open3D's returned indices), False otherwise.
    """
    p, v = point_cloud(points, valid)
    if p.shape[0] == 0:
        return jnp.zeros((0,), bool)
    m = knn_mean_distances(p, v, params=params)
    return sor_keep_mask(m, v, std_ratio=params.std_ratio)
