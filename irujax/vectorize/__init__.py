"""Vectorization, on the host: labelled ground points -> the elements of a vector map.

One module per part, in the order ``vectorize`` uses them (its module docstring,
``irujax.vectorize.vector_map``, gives the steps and every threshold):

- ``params``: ``VectorizeParams``, the thresholds;
- ``clusters``: Euclidean clustering of one class's points (``euclidean_clusters``);
- ``dividers``: lane dividers and stop lines, clusters -> pieces -> chains -> polylines;
- ``crossings``: pedestrian crossings, bar clusters -> groups -> polygons;
- ``lines``: orthogonal least-squares lines and polylines, joining dashes into chains;
- ``shapes``: alpha shapes, grouping crossing bars, crossing outlines;
- ``structure``: the road-structure rules (zebra periodicity, road directions, kerbs,
  extension to the stop line);
- ``vector_map``: ``vectorize``, which composes them per class into a ``VectorMap``.

One call::

    from irujax.vectorize import VectorizeParams, vectorize
    vmap = vectorize(points_xy, classes_N, params=VectorizeParams())
"""

from irujax.vectorize.clusters import euclidean_clusters
from irujax.vectorize.params import VectorizeParams
from irujax.vectorize.vector_map import vectorize

__all__ = ["VectorizeParams", "euclidean_clusters", "vectorize"]
