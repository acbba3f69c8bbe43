"""Euclidean clustering: connected components of the ``eps``-neighbour graph, small ones as noise.

The paper clusters each class's points "using the nearest neighbour clustering method" with a
0.5 m threshold: PCL-style Euclidean cluster extraction. Two valid points are linked when
``|p_i - p_j| <= eps`` (non-strict, like ``cKDTree.query_pairs`` and DBSCAN's radius query); a
cluster is a connected component of these links. This equals DBSCAN with ``min_samples = 1``
followed by dropping clusters of fewer than ``min_points`` points (PCL's
``min_cluster_size``; not DBSCAN's core-point rule).

Output (fixed shape): ``labels`` (N,) int32 with -1 for invalid points and for points of
clusters smaller than ``min_points``; the remaining clusters are numbered densely
``0 .. num_clusters - 1`` in the order of their smallest point index (so the result is
deterministic and independent of the kernel's scheduling).

The neighbour queries and the union-find run in Warp on a hash grid with cell size ``eps``
(``kernels.neighbors.connected_components``, through ``wp.jax_callable``); the size filter and
relabelling are jnp. A pair at distance within about 1e-6 m of ``eps`` may be linked
differently from a float64 computation. A valid point with NaN/inf coordinates links to
nothing (a singleton component).

>>> import jax.numpy as jnp
>>> pts = jnp.array([[0.0, 0, 0], [0.4, 0, 0], [0.8, 0, 0], [5.0, 0, 0], [5.3, 0, 0], [9.0, 0, 0]])
>>> labels, num = euclidean_clusters(pts, jnp.ones(6, bool), params=ClusterParams(min_points=2))
>>> labels.tolist(), int(num)
([0, 0, 0, 1, 1, -1], 2)
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.stages.outliers import compact


def _knb():
    """``kernels.neighbors``, imported on first use: importing irujax needs no Warp (the training
    code and the jnp backends run without it), the Warp backends do."""
    from kernels import neighbors

    return neighbors


_In = Array | np.ndarray


@dataclasses.dataclass(frozen=True)
class ClusterParams:
    """Parameters of Euclidean clustering.

    Attributes:
      eps: link distance, metres (``<=``); the paper uses 0.5 m.
      min_points: clusters with fewer points become noise (-1).
    """

    eps: float = 0.5
    min_points: int = 10

    def __post_init__(self):
        if not self.eps > 0:
            raise ValueError(f"ClusterParams.eps must be > 0, got {self.eps}")
        if self.min_points < 1:
            raise ValueError(f"ClusterParams.min_points must be >= 1, got {self.min_points}")


def connected_components(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"], *, eps: float
) -> Int[Array, " n"]:
    """Component id per valid point: the smallest point index of its component; -1 if invalid."""
    packed, pos, num_valid = compact(points, valid)
    n = packed.shape[0]
    v = jnp.asarray(valid)
    if n == 0:
        return jnp.zeros((0,), jnp.int32)
    (root_packed,) = _knb().connected_components(packed, num_valid, float(eps))
    # packed index -> original index: packed row r holds the point whose rank is r
    original = (
        jnp.zeros(n, jnp.int32)
        .at[jnp.where(v, pos, n)]
        .set(jnp.arange(n, dtype=jnp.int32), mode="drop")
    )
    root = root_packed[jnp.clip(pos, 0, n - 1)]
    return jnp.where(v, original[jnp.clip(root, 0, n - 1)], -1)


def euclidean_clusters(
    points: Float[_In, "n 3"], valid: Bool[_In, " n"], *, params: ClusterParams
) -> tuple[Int[Array, " n"], Int[Array, ""]]:
    """Euclidean clusters of the valid points (module docstring for the exact rules).

    Args:
      points: (N, 3) float32, metres (use z = 0 to cluster in the plane).
      valid: (N,) bool.
      params: ``eps`` and ``min_points``.

    Returns:
      ``(labels, num_clusters)``: (N,) int32 in ``[-1, num_clusters)`` and a scalar int32.
    """
    root = connected_components(points, valid, eps=params.eps)
    n = root.shape[0]
    if n == 0:
        return jnp.zeros((0,), jnp.int32), jnp.zeros((), jnp.int32)
    member = root >= 0
    size = jax.ops.segment_sum(member.astype(jnp.int32), jnp.where(member, root, n), num_segments=n)
    big = member & (size[jnp.clip(root, 0, n - 1)] >= params.min_points)
    first = big & (root == jnp.arange(n, dtype=jnp.int32))
    cluster_id = jnp.cumsum(first, dtype=jnp.int32) - 1
    labels = jnp.where(big, cluster_id[jnp.clip(root, 0, n - 1)], -1)
    return labels, jnp.sum(first, dtype=jnp.int32)
