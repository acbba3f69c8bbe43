"""Vectorization, on the host: labelled ground points -> the elements of a vector map.

- ``lines``: orthogonal least-squares lines and polylines, joining dashes into chains;
- ``shapes``: alpha shapes, grouping crossing bars, crossing outlines;
- ``structure``: the road-structure rules (zebra periodicity, road directions, kerbs,
  extension to the stop line);
- ``vector_map``: ``vectorize``, which composes them per class (the steps are in its module
  docstring), with ``VectorizeParams`` and ``euclidean_clusters``.
"""

from irujax.vectorize.vector_map import VectorizeParams, euclidean_clusters, vectorize

__all__ = ["VectorizeParams", "euclidean_clusters", "vectorize"]
