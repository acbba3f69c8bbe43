"""irujax: vectorized HD semantic maps of intersections from intelligent roadside units.

A roadside unit (a pole-mounted camera + LiDAR pair) looks into an intersection; irujax turns
what it sees over many frames into a vector map of lane dividers, stop lines and pedestrian
crossings. The dense per-frame work (projection, mask lookup, gridding, outlier statistics,
neighbour queries) runs as jitted JAX programs and Warp kernels on CPU or GPU.
"""

__version__ = "0.1.0"

__all__ = ["CLASS_NAMES", "MapClass", "__version__"]


def __getattr__(name: str):
    """``CLASS_NAMES`` and ``MapClass`` come from ``irujax.types`` on first use.

    ``import irujax`` stays light (no JAX): the ``irujax`` command installs its SIGINT/SIGTERM
    handling before JAX is imported, so an early Ctrl-C can no longer land in JAX's
    garbage-collector callback, where Python prints it as "Exception ignored" and drops it.
    """
    if name in ("CLASS_NAMES", "MapClass"):
        from irujax import types

        return getattr(types, name)
    raise AttributeError(f"module 'irujax' has no attribute {name!r}")
