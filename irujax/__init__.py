"""irujax: vectorized HD semantic maps of intersections from intelligent roadside units.

A roadside unit (a pole-mounted camera + LiDAR pair) looks into an intersection; irujax turns
what it sees over many frames into a vector map of lane dividers, stop lines and pedestrian
crossings. The dense per-frame work (projection, mask lookup, gridding, outlier statistics,
neighbour queries) runs as jitted JAX programs and Warp kernels on CPU or GPU.
"""

from irujax.types import CLASS_NAMES, MapClass

__version__ = "0.1.0"

__all__ = ["CLASS_NAMES", "MapClass", "__version__"]
