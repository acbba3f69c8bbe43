"""Process-wide runtime set-up: device choice, compilation caches, quiet Warp.

Called by the CLI and by benchmarks before the first JAX or Warp compile; the library itself
never changes global state at import.

JAX's persistent compilation cache keeps every compiled program on disk, so that a new process
loads it instead of compiling again (on this project's CPU, 18-32 s of XLA compilation before
the first frame otherwise). Where it lives (``compilation_cache_dir``):

- ``$IRUJAX_COMPILATION_CACHE`` when set: a directory, or ``off`` (also ``0``, ``false``,
  ``no``, ``none``) to compile in every process and write nothing;
- else ``$XDG_CACHE_HOME/irujax/jax-cc`` (``~/.cache/irujax/jax-cc`` without
  ``XDG_CACHE_HOME``): the user's cache directory, never the checkout or the data.

Under that root each jax/jaxlib version and backend has a folder of its own
(``jax-0.10.2-jaxlib-0.10.2-cpu``): programs compiled by another version can never load, and
an upgrade leaves the old folder to delete as a whole.
"""

import contextlib
import dataclasses
import logging
import os
from pathlib import Path

from irujax.errors import ConfigError

log = logging.getLogger(__name__)

CACHE_ENV = "IRUJAX_COMPILATION_CACHE"
"""Environment variable: the compilation cache's root directory, or ``off``."""
CACHE_OFF = ("off", "0", "false", "no", "none")
"""Values of ``CACHE_ENV`` (any case) that turn the persistent compilation cache off."""


def user_cache_root() -> Path:
    """``$XDG_CACHE_HOME/irujax`` (``~/.cache/irujax`` without it), read when called."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "irujax"


def cache_key(platform: str | None = None) -> str:
    """The per-version folder name: ``jax-<version>-jaxlib-<version>-<platform>``.

    ``platform`` is the backend the programs are compiled for (default: JAX's default
    backend, which initialises the backends).
    """
    import jax
    import jaxlib

    platform = platform or jax.default_backend()
    return f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}-{platform}"


def compilation_cache_dir(platform: str | None = None) -> Path | None:
    """Where this process's compiled programs go (see the module docstring); None = off.

    Raises:
      ConfigError: ``IRUJAX_COMPILATION_CACHE`` is set to an empty or relative path.
    """
    value = os.environ.get(CACHE_ENV)
    if value is None:
        root = user_cache_root() / "jax-cc"
    elif value.strip().lower() in CACHE_OFF:
        return None
    else:
        root = Path(value).expanduser()
        if not value.strip() or not root.is_absolute():
            raise ConfigError(f"expected an absolute directory or 'off', got {value!r}",
                              field=CACHE_ENV)  # fmt: skip
    return root / cache_key(platform)


def enable_compilation_cache(cache_dir: str | Path | None = None, *,
                             platform: str | None = None) -> Path | None:  # fmt: skip
    """Turns on JAX's persistent compilation cache (path-independent, survives processes).

    ``cache_dir`` is used as given; without it, ``compilation_cache_dir(platform)``, unless
    the process already has a cache directory configured (then that one is kept). Every
    program is cached however short its compile (the CPU's many small ones add up). Must run
    before the first compile of the process to cover it (JAX opens the cache once). A
    directory that cannot be created leaves the cache off with a warning: the run goes on,
    compiling. Returns the directory, or None when the cache is off.
    """
    import jax

    d = Path(cache_dir) if cache_dir is not None else compilation_cache_dir(platform)
    configured = jax.config.jax_compilation_cache_dir
    if cache_dir is None and d is not None and configured:
        return Path(configured)  # the caller's own cache (a test suite's, say) stays
    if d is None:
        log.debug("persistent compilation cache off (%s)", CACHE_ENV)
        return None
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        log.warning("compilation cache off: cannot create %s (%s); every program compiles "
                    "in this process", d, e.strerror or e)  # fmt: skip
        return None
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return d


@dataclasses.dataclass
class CompileCounts:
    """What JAX compiled while ``count_compiles`` was open.

    Attributes:
      hits: programs loaded from the persistent cache.
      misses: programs compiled by XLA (and written to the cache, when it is on).
      seconds: time in JAX's compile path (tracing, lowering, XLA compilation or the cache
        load) summed over programs.
      cache_dir: the persistent cache the compiles went to, or None when it is off.
    """

    hits: int = 0
    misses: int = 0
    seconds: float = 0.0
    cache_dir: str | None = None

    @property
    def state(self) -> str:
        """``off`` (no persistent cache), ``cold`` (every program compiled), ``warm`` (all
        loaded from the cache), ``partly warm`` (some of each) or ``none`` (nothing
        compiled: every program was already in this process's memory)."""
        if self.cache_dir is None:
            return "off"
        if self.hits + self.misses == 0:
            return "none"
        if self.misses == 0:
            return "warm"
        return "cold" if self.hits == 0 else "partly warm"

    def describe(self) -> str:
        """One line, e.g. ``warm (12 programs from the cache, 0 compiled)``."""
        if self.cache_dir is None:
            return f"off ({self.misses} programs compiled)"
        return f"{self.state} ({self.hits} programs from the cache, {self.misses} compiled)"

    def to_json(self) -> dict:
        return {"state": self.state, "hits": self.hits, "misses": self.misses,
                "seconds": round(self.seconds, 3), "dir": self.cache_dir}  # fmt: skip


_HIT = "/jax/compilation_cache/cache_hits"
_MISS = "/jax/compilation_cache/cache_misses"
_COMPILE_SPANS = ("/jax/core/compile/jaxpr_trace_duration",
                  "/jax/core/compile/jaxpr_to_mlir_module_duration",
                  "/jax/core/compile/backend_compile_duration")  # fmt: skip


@contextlib.contextmanager
def count_compiles():
    """Counts persistent-cache hits and misses (``CompileCounts``) of the programs compiled
    inside the block, from JAX's monitoring events. With the cache off, every backend compile
    counts as a miss. ``cache_dir`` follows the cache in use at each compile and when the
    block ends (the cache may be turned on inside it)."""
    import jax
    from jax import monitoring

    counts = CompileCounts()

    def on_event(event: str, **_):
        counts.cache_dir = jax.config.jax_compilation_cache_dir or None
        if event == _HIT:
            counts.hits += 1
        elif event == _MISS:
            counts.misses += 1

    def on_duration(event: str, seconds: float, **_):
        if event in _COMPILE_SPANS:
            counts.cache_dir = jax.config.jax_compilation_cache_dir or None
            counts.seconds += seconds
            if event == _COMPILE_SPANS[-1] and not jax.config.jax_compilation_cache_dir:
                counts.misses += 1

    monitoring.register_event_listener(on_event)
    monitoring.register_event_duration_secs_listener(on_duration)
    try:
        yield counts
    finally:
        counts.cache_dir = jax.config.jax_compilation_cache_dir or None
        monitoring.unregister_event_listener(on_event)
        monitoring.unregister_event_duration_listener(on_duration)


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
