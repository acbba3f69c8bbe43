"""Process-wide runtime set-up: device choice, compilation caches, quiet Warp.

Called by the CLI and by benchmarks before the first JAX or Warp compile; the library itself
never changes global state at import.
"""

import logging
import os
from pathlib import Path

from irujax.errors import ConfigError

log = logging.getLogger(__name__)

DEFAULT_CACHE_ROOT = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "irujax"


def enable_compilation_cache(cache_dir: str | Path | None = None) -> Path:
    """Turns on JAX's persistent compilation cache (path-independent, survives processes).

    Must run before the first compile of the process to cover it. Returns the directory.
    """
    import jax

    d = Path(cache_dir) if cache_dir is not None else DEFAULT_CACHE_ROOT / "jax-cc"
    d.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return d


def select_device(device: str):
    """Makes ``device`` (``"cpu"`` or ``"gpu"``) JAX's default device and returns it.

    Raises:
      ConfigError: ``"gpu"`` was asked for but JAX sees no GPU.
    """
    import jax

    if device not in ("cpu", "gpu"):
        raise ConfigError(f"expected cpu or gpu, got {device!r}", field="--device")
    try:
        devs = jax.devices(device)
    except RuntimeError:
        devs = []
    if not devs:
        raise ConfigError(
            f"no {device} device is visible to JAX (backend {jax.default_backend()})",
            field="--device",
        )
    jax.config.update("jax_default_device", devs[0])
    return devs[0]


def init_warp(quiet: bool = True):
    """Initialises Warp once (quietly: no banner or per-module timing lines on stdout)."""
    import warp as wp

    if quiet:
        wp.config.log_level = wp.LOG_WARNING
        wp.config.verbose = False
    wp.init()
    return wp
