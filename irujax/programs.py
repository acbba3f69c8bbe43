"""Jitted programs kept serialized on disk, so that a new process skips tracing and lowering.

JAX's persistent compilation cache (``irujax.runtime``) spares a new process the XLA compile,
but not the Python work before it: tracing ``chunk_update`` through the camera network and
lowering it to StableHLO costs 1.5-2 s on the 2-core CPU at every start. A ``Program``
wraps a function with static keyword arguments like ``jax.jit`` does, and when the
compilation cache is on it also keeps each specialisation as a ``jax.export`` artefact in
``exported/`` of the cache directory. A later process with the same key deserializes it
(milliseconds) and runs it through ``jax.jit(exported.call)``, whose lowering only embeds the
stored module; the compile then comes from the persistent cache as before.

The key of an entry is a digest of everything the program depends on: the program's name,
the jax, jaxlib and flax versions, the platform and kind of the device the arguments live on
(the export is lowered for that platform, so ``--device cpu`` on a GPU host keeps CPU
programs apart), the static arguments (``repr``), the argument tree (its structure, with the
addresses of functions a network's graph definition holds removed; each leaf's shape and
dtype) and the source of the ``irujax`` and ``kernels`` packages (a code change makes new
entries; old ones are never read again and go with the versioned cache folder). The output
tree's structure is stored beside the module (pickled).

A function that cannot be exported (one holding a Warp FFI call or a host callback, which
``jax.export`` refuses or cannot run in another process) is run as a plain ``jax.jit``, and a
``.jit`` marker with the reason takes the entry's place so that later processes do not try
again; so is everything when the cache is off, the serializer (``flatbuffers``) is missing,
or ``IRUJAX_EXPORTED_PROGRAMS=off``. An entry that cannot be read is ignored and written
again. Results are those of the jitted function bit for bit (the same StableHLO is
compiled; ``tests/test_programs.py``).
"""

import hashlib
import importlib.metadata
import logging
import os
import pickle
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jaxlib

log = logging.getLogger(__name__)

_PACKAGES = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "kernels")
_source_digest: str | None = None


def source_digest() -> str:
    """sha256 of the ``.py`` files of ``irujax/`` and ``kernels/`` (computed once per process)."""
    global _source_digest
    if _source_digest is None:
        h = hashlib.sha256()
        for root in _PACKAGES:
            for f in sorted(root.rglob("*.py")):
                h.update(str(f.relative_to(root.parent)).encode() + b"\0" + f.read_bytes())
        _source_digest = h.hexdigest()
    return _source_digest


def _flax_version() -> str:
    try:
        return importlib.metadata.version("flax")
    except importlib.metadata.PackageNotFoundError:
        return ""


EXPORT_ENV = "IRUJAX_EXPORTED_PROGRAMS"
"""Environment variable: ``off`` (or ``0``, ``false``, ``no``, ``none``) runs every Program as
a plain jit, with the compilation cache still on."""


def exported_dir() -> Path | None:
    """``exported/`` of the process's persistent compilation cache, or None when that cache is
    off or ``IRUJAX_EXPORTED_PROGRAMS`` is ``off``."""
    from irujax.runtime import CACHE_OFF

    if os.environ.get(EXPORT_ENV, "").strip().lower() in CACHE_OFF:
        return None
    root = jax.config.jax_compilation_cache_dir
    return Path(root) / "exported" if root else None


def _device_of(leaves: list) -> Any:
    """The device the program will run on: that of the first JAX array among ``leaves``, else
    the process's default device (``jax_default_device``, set by ``--device``), else the
    first device of the default backend. The export is lowered for its platform."""
    for x in leaves:
        if isinstance(x, jax.Array):
            try:
                return next(iter(x.devices()))
            except Exception:  # an abstract or deleted array: look further
                continue
    default = jax.config.jax_default_device
    if default is not None and not isinstance(default, str):
        return default
    return jax.devices()[0]


def _leaf_spec(x: Any) -> tuple:
    return (tuple(x.shape), str(x.dtype))


class Program:
    """``jax.jit(fn, static_argnames=...)`` that reuses serialized specialisations across
    processes (module docstring). Call it like the jitted function: positional array
    arguments (any pytree), static arguments by keyword.

    Attributes:
      name: the program's name (part of the key; one per function).
      jitted: the plain ``jax.jit`` of ``fn``, used whenever the serialized path is not.
      loaded / exported / fallbacks: counts of specialisations read from disk, exported and
        written, and run as plain jit in this process (for tests and profiling).
    """

    def __init__(self, name: str, fn: Callable, static_argnames: tuple[str, ...]):
        self.name = name
        self.fn = fn
        self.static_argnames = tuple(static_argnames)
        self.jitted = jax.jit(fn, static_argnames=self.static_argnames)
        self._calls: dict[Any, tuple[Callable, Any] | None] = {}
        self.loaded = 0
        self.exported = 0
        self.fallbacks = 0

    def __call__(self, *args: Any, **static: Any) -> Any:
        leaves, tree = jax.tree_util.tree_flatten(args)
        entry = self._specialize(leaves, tree, static)
        if entry is None:
            return self.jitted(*args, **static)
        call, out_tree = entry
        return jax.tree_util.tree_unflatten(out_tree, call(*leaves))

    def compile(self, *args: Any, **static: Any) -> None:
        """Prepares the specialisation for ``args`` without running it (``irujax warmup``):
        exports or loads it and compiles it, into the caches when they are on."""
        leaves, tree = jax.tree_util.tree_flatten(args)
        entry = self._specialize(leaves, tree, static)
        if entry is None:
            self.jitted.lower(*args, **static).compile()
        else:
            entry[0].lower(*leaves).compile()

    def specialize(self, *args: Any, **static: Any) -> tuple[Callable, Any] | None:
        """The serialized specialisation for ``args``: ``(call, out_tree)`` where ``call``
        (a jit of the exported program) takes the flattened ``args`` and returns the output's
        leaves; loaded from disk, or traced and exported now. None where the plain jit runs
        instead (module docstring)."""
        leaves, tree = jax.tree_util.tree_flatten(args)
        return self._specialize(leaves, tree, static)

    def _specialize(self, leaves: list, tree: Any, static: dict
                    ) -> tuple[Callable, Any] | None:  # fmt: skip
        if not all(hasattr(x, "shape") and hasattr(x, "dtype") for x in leaves):
            return None  # Python scalars are weakly typed under jit: leave them to it
        specs = tuple(_leaf_spec(x) for x in leaves)
        dev = _device_of(leaves)
        memo = (tree, specs, tuple(sorted(static.items())), dev)
        try:
            if memo in self._calls:
                return self._calls[memo]
        except TypeError:  # an unhashable static argument: jax.jit refuses it as well
            return None
        entry = self._load_or_export(static, tree, specs, dev)
        self._calls[memo] = entry
        if entry is None:
            self.fallbacks += 1
        return entry

    def _key(self, tree: Any, specs: tuple, static: dict, dev: Any = None) -> str:
        dev = dev if dev is not None else jax.devices()[0]
        # a network's graph definition prints the functions it holds with their addresses
        tree_text = re.sub(r" at 0x[0-9a-fA-F]+", "", str(tree))
        desc = repr((self.name, jax.__version__, jaxlib.__version__, _flax_version(),
                     dev.platform, getattr(dev, "device_kind", ""),
                     sorted((k, repr(v)) for k, v in static.items()), tree_text, specs,
                     source_digest()))
        return f"{self.name}-{hashlib.sha256(desc.encode()).hexdigest()[:32]}"

    def _load_or_export(self, static: dict, tree: Any, specs: tuple, dev: Any
                        ) -> tuple[Callable, Any] | None:  # fmt: skip
        folder = exported_dir()
        if folder is None:
            return None
        try:
            from jax import export
            from jax._src.export import serialization  # noqa: F401  (needs flatbuffers)
        except ImportError as e:
            log.debug("exported programs off: %s", e)
            return None
        path = folder / f"{self._key(tree, specs, static, dev)}.bin"
        refused = path.with_suffix(".jit")
        if refused.exists():  # an earlier process found it cannot be exported
            return None
        try:
            blob = path.read_bytes()
            out_tree, module = pickle.loads(blob)
            exp = export.deserialize(bytearray(module))
            self.loaded += 1
            return jax.jit(exp.call), out_tree
        except FileNotFoundError:
            pass
        except Exception as e:  # a truncated or foreign entry: export again
            log.debug("ignoring exported program %s (%s)", path, e)

        traced_tree = []

        def flat(*leaves):
            out = self.fn(*jax.tree_util.tree_unflatten(tree, leaves), **static)
            out_leaves, out_tree = jax.tree_util.tree_flatten(out)
            traced_tree.append(out_tree)
            return out_leaves

        try:
            avals = [jax.ShapeDtypeStruct(s, d) for s, d in specs]
            exp = export.export(jax.jit(flat), platforms=(lowering_platform(dev),))(*avals)
            out_tree = traced_tree[-1]
            blob = pickle.dumps((out_tree, bytes(exp.serialize())),
                                protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as e:  # custom calls, callbacks, unpicklable trees: plain jit
            log.debug("program %s not exported (%s: %s)", self.name, type(e).__name__, e)
            _write(refused, f"{type(e).__name__}: {e}".encode())
            return None
        _write(path, blob)
        self.exported += 1
        return jax.jit(exp.call), out_tree


def lowering_platform(dev: Any) -> str:
    """The platform name ``jax.export`` lowers for on ``dev``: a device's own platform name,
    except that GPUs report "gpu" where the export needs "cuda" or "rocm"."""
    if dev.platform != "gpu":
        return dev.platform
    version = str(getattr(getattr(dev, "client", None), "platform_version", "")).lower()
    return "rocm" if "rocm" in version else "cuda"


def _write(path: Path, data: bytes) -> None:
    """Writes a cache entry atomically (a reader sees all of it or none); a read-only or full
    cache is logged and otherwise ignored: it must not stop a map."""
    from irujax import atomic

    try:
        atomic.write_bytes(path, data)
    except OSError as e:
        log.debug("cannot write %s (%s)", path, e)
