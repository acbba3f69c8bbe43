"""The dense stages of the pipeline, in the order the data passes them (jitted JAX, Warp
kernels where they pay):

- ``ground``: the RANSAC ground plane of each LiDAR frame and its ground points;
- ``project``: ground points into the camera image, the camera class per point (data-level
  fusion);
- ``bev``: the points scattered onto the BEV grid (intensity sums, counts, centroids, camera
  votes) and the BEV network's input;
- ``ring_contrast``: the sensor-invariant BEV network input (intensity against each range
  ring's asphalt), computed from ``bev``'s cell statistics;
- ``paint``: the BEV network's labels completed along the bright paint they lie on, missed
  thin lines along the road directions added as dividers;
- ``outliers``: statistical outlier removal per class, as a keep mask;
- ``cluster``: Euclidean clustering of the kept points.

``irujax.pipeline`` composes them into the jitted chunk programs; the host then vectorizes the
result (``irujax.vectorize``). Each module holds its stage's parameters (a frozen dataclass)
and its functions; importing this package imports none of them.
"""
