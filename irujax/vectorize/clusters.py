"""Host clustering of one class's points: connected components of the ``eps``-neighbour graph
(SciPy), the first step of vectorization when the dense stage's labels are not given.
"""

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from irujax.vectorize.params import ArrayIn


def euclidean_clusters(points: ArrayIn, *, eps: float, min_cluster_size: int = 1) -> np.ndarray:
    """Euclidean clusters: connected components of the graph linking points within ``eps``.

    Equals DBSCAN with ``min_samples=1`` (every point is a core point). Clusters with fewer
    than ``min_cluster_size`` points get label -1.

    Args:
      points: (N, D) coordinates.
      eps: link distance (inclusive), metres.
      min_cluster_size: smallest cluster kept.

    Returns:
      (N,) int64 labels 0..K-1, numbered in order of each cluster's first point; -1 = noise.

    >>> euclidean_clusters([[0.0, 0.0], [0.4, 0.0], [5.0, 0.0]], eps=0.5).tolist()
    [0, 0, 1]
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"points: expected shape (N, D), got {p.shape}")
    n = len(p)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(p).query_pairs(eps, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n)
    )
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    big = sizes[comp] >= min_cluster_size
    # Renumber the kept components in order of first appearance.
    _, first = np.unique(comp, return_index=True)
    kept = np.sort(first[sizes[comp[first]] >= min_cluster_size])
    rank = -np.ones(len(sizes), dtype=np.int64)
    rank[comp[kept]] = np.arange(len(kept))
    labels = np.where(big, rank[comp], -1)
    return labels.astype(np.int64)
