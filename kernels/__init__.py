"""Warp kernels of irujax and their JAX bridges.

One module per domain (``bev``, ``neighbors``, ``projection``, ``ransac``, ``raycast``, ...),
each holding private ``@wp.kernel``s and the public bridges built from them once at import
(``wp.jax_kernel`` / ``wp.jax_callable``). This package never imports ``irujax``.

``import kernels`` initialises Warp quietly (no banner, no per-module timing lines) and turns
off backward code generation, which the mapping kernels never need.
"""

import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.config.verbose = False
wp.config.enable_backward = False
wp.init()

__all__ = ["wp"]
