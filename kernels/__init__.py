"""Warp kernels of irujax and their JAX bridges.

One module per domain (``bev``, ``neighbors``, ``projection``),
each holding private ``@wp.kernel``s and the public bridges built from them once at import
(``wp.jax_kernel`` / ``wp.jax_callable``). This package never imports ``irujax``.

``import kernels`` initialises Warp quietly (no banner, no per-module timing lines) and turns
off backward code generation, which the mapping kernels never need. On a machine without an
NVIDIA driver, Warp's native library prints "Warp CUDA warning: Could not find or load the
NVIDIA CUDA driver..." to the process's stderr, which Python cannot silence; that one
expected line is filtered out at the file-descriptor level during ``wp.init()`` (anything
else Warp prints there is passed through), so a CLI error stays a single line.
"""

import os
import sys
import tempfile

import warp as wp

_EXPECTED_NOISE = (b"Could not find or load the NVIDIA CUDA driver",)


def _init_quietly() -> None:
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (embedded, captured)
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            wp.init()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
        tmp.seek(0)
        for line in tmp.read().splitlines(keepends=True):
            if not any(n in line for n in _EXPECTED_NOISE):
                os.write(fd, line)


wp.config.log_level = wp.LOG_WARNING
wp.config.verbose = False
wp.config.enable_backward = False
_init_quietly()

__all__ = ["wp"]
