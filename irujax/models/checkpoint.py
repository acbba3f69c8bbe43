"""Inference checkpoints of the segmentation networks: write, read, and the shipped defaults.

A checkpoint is a directory::

    meta.json      what the network is and how it was made (see ``REQUIRED_META``)
    params/        the model's variables, an orbax ``StandardCheckpointer`` tree
    MODEL_CARD.md  human-readable provenance (written by ``python -m train.segnet``)

``meta.json`` holds at least ``format`` (``"irujax-segnet/1"``), ``architecture`` (a key of
``irujax.models.ARCHITECTURES``), ``sizes`` (its size keywords), ``modality`` (``"camera"`` or
``"bev"``), ``in_channels``, ``num_classes``, ``class_names`` and ``input_size`` ((width,
height) the camera net expects, or the BEV grid's (ny, nx) image size as (width, height)),
plus the training provenance (``training``: command, seed, steps, device, wall time;
``metrics``: validation IoU per class). ``load`` restores the variables onto an
``nnx.eval_shape`` model, so nothing is initialised twice, and never touches the network.

Building that abstract model traces the network's construction, which costs seconds for a
PIDNet (about 2.4 s on the 2-core CPU: every random-stream step of flax's ``Rngs`` inside the
trace pays for a JAX error message it never shows). When the process has JAX's persistent
compilation cache on (``irujax.runtime.enable_compilation_cache``: the CLI and benchmarks),
the abstract model's structure (its ``nnx.split`` graph and the variables' shapes and dtypes,
no values) is kept beside the compiled programs, in ``network-structures/`` of that cache
directory, keyed by everything it depends on: architecture, sizes, channels, classes, the
flax and jax versions and the source of ``irujax/models/``. A later process reads it in
milliseconds. A cache entry that cannot be read or written is ignored (the model is traced
as without a cache); the restored variables are checked against it as always.

Restoring the variables with orbax then costs another 1.5-2 s of a new process (importing
orbax, reading the tree's metadata, its asynchronous restore). With the cache on, the restored
network (graph and float32 variables) is also kept in ``networks/`` beside the compilation
cache, keyed by the structure key above and a sha256 of ``meta.json`` and every file under
``params/``: a later load of the same checkpoint reads that one file. A checkpoint changed in
place gets a new key; the orbax checkpoint stays the source of every entry.
"""

import hashlib
import json
import logging
import pickle
from importlib import resources
from pathlib import Path
from typing import Any

from flax import nnx

from irujax.errors import DataFormatError, MissingDataError
from irujax.types import CLASS_NAMES

log = logging.getLogger(__name__)

FORMAT = "irujax-segnet/1"
MODALITIES: tuple[str, ...] = ("camera", "bev")
REQUIRED_META: tuple[str, ...] = (
    "format", "architecture", "sizes", "modality", "in_channels", "num_classes",
    "class_names", "input_size",
)


_MODELS_DIR = Path(__file__).parent


def structure_cache_key(meta: dict[str, Any]) -> str:
    """The structure cache's file stem for the network ``meta`` describes (see the module
    docstring): a digest of what the abstract model depends on."""
    import flax
    import jax

    source = hashlib.sha256()
    for f in sorted(_MODELS_DIR.glob("*.py")):
        source.update(f.name.encode() + b"\0" + f.read_bytes())
    desc = {"architecture": meta["architecture"], "sizes": meta["sizes"],
            "in_channels": int(meta["in_channels"]), "num_classes": int(meta["num_classes"]),
            "flax": flax.__version__, "jax": jax.__version__, "source": source.hexdigest()}
    digest = hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:24]
    return f"{meta['architecture']}-{digest}"


def structure_cache_dir() -> Path | None:
    """``network-structures/`` of the process's persistent compilation cache, or None when
    that cache is off."""
    import jax

    root = jax.config.jax_compilation_cache_dir
    return Path(root) / "network-structures" if root else None


def _read_entry(entry: Path, what: str) -> Any:
    """A pickled cache entry, or None when it is absent or unreadable (then the caller builds
    it as without a cache)."""
    try:
        return pickle.loads(entry.read_bytes())
    except FileNotFoundError:
        return None
    except Exception as e:  # a truncated or foreign file
        log.debug("ignoring the %s cache entry %s (%s)", what, entry, e)
        return None


def _store_entry(entry: Path, obj: Any, what: str) -> None:
    """Pickles ``obj`` into ``entry`` atomically; a read-only or full cache must not stop the
    load, so failing is only logged."""
    from irujax import atomic

    try:
        atomic.write_bytes(entry, pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))
    except Exception as e:
        log.debug("cannot write the %s cache entry %s (%s)", what, entry, e)


def _cached_structure(path: Path) -> nnx.Module | None:
    got = _read_entry(path, "network structure")
    return None if got is None else nnx.merge(*got)


def _store_structure(path: Path, model: nnx.Module) -> None:
    _store_entry(path, nnx.split(model), "network structure")


def _abstract_model(meta: dict[str, Any], where: Path) -> nnx.Module:
    from irujax.models import build  # the package imports this module

    cache = structure_cache_dir()
    entry = cache / f"{structure_cache_key(meta)}.pkl" if cache is not None else None
    if entry is not None and (model := _cached_structure(entry)) is not None:
        return model
    # JSON has no tuples: size keywords such as ViTAdapter's pos_grid come back as lists
    sizes = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["sizes"].items()}
    try:
        model = nnx.eval_shape(lambda: build(
            meta["architecture"], in_channels=int(meta["in_channels"]),
            num_classes=int(meta["num_classes"]), rngs=nnx.Rngs(0), **sizes))
    except Exception as e:  # ConfigError from build, TypeError from odd sizes
        raise DataFormatError(f"cannot build the network it describes: {e}", path=where,
                              field="architecture") from None
    if entry is not None:
        _store_structure(entry, model)
    return model


def check_meta(meta: Any, where: Path) -> dict[str, Any]:
    """Validates a checkpoint's ``meta.json`` content; returns it.

    Raises:
      DataFormatError: a key is missing or has an unusable value (names the key).
    """
    if not isinstance(meta, dict):
        raise DataFormatError("expected a JSON object", path=where)
    for key in REQUIRED_META:
        if key not in meta:
            raise DataFormatError("missing key", path=where, field=key)
    if meta["format"] != FORMAT:
        raise DataFormatError(f"expected {FORMAT!r}, got {meta['format']!r}", path=where,
                              field="format")
    if meta["modality"] not in MODALITIES:
        raise DataFormatError(f"expected one of {MODALITIES}, got {meta['modality']!r}",
                              path=where, field="modality")
    if not isinstance(meta["sizes"], dict):
        raise DataFormatError("expected an object of size keywords", path=where, field="sizes")
    size = meta["input_size"]
    if (not isinstance(size, list) or len(size) != 2
            or not all(isinstance(v, int) and v > 0 for v in size)):
        raise DataFormatError(f"expected [width, height] positive integers, got {size!r}",
                              path=where, field="input_size")
    if list(meta["class_names"]) != list(CLASS_NAMES)[: int(meta["num_classes"])]:
        raise DataFormatError(f"classes {meta['class_names']} differ from irujax's "
                              f"{list(CLASS_NAMES)}", path=where, field="class_names")
    return meta


def save(path: str | Path, model: nnx.Module, meta: dict[str, Any], *,
         store_dtype: str = "float32", files: dict[str, str] | None = None,
         force: bool = False) -> Path:
    """Writes ``model`` and ``meta`` (plus text ``files`` by name) as a checkpoint directory.

    Floating-point variables are stored as ``store_dtype`` ("float32", "float16" or
    "bfloat16"; ``meta["stored_dtype"]``) and restored as float32 by ``load``. The directory
    appears complete or not at all (``irujax.atomic.output_directory``); an existing one is
    replaced only with ``force=True``.
    """
    import jax
    import jax.numpy as jnp
    import orbax.checkpoint as ocp

    from irujax.atomic import output_directory, write_json, write_text

    if store_dtype not in ("float32", "float16", "bfloat16"):
        raise ValueError(f"store_dtype: expected float32, float16 or bfloat16, got {store_dtype!r}")
    path = Path(path).absolute()
    meta = {"format": FORMAT, **meta, "stored_dtype": store_dtype}
    check_meta(meta, path / "meta.json")
    dt = jnp.dtype(store_dtype)
    state = jax.tree.map(
        lambda a: jnp.asarray(a).astype(dt) if jnp.issubdtype(a.dtype, jnp.floating) else a,
        nnx.to_pure_dict(nnx.state(model)))
    with output_directory(path, force=force) as tmp:
        ck = ocp.StandardCheckpointer()
        ck.save(Path(tmp).absolute() / "params", state)
        ck.wait_until_finished()
        ck.close()
        write_json(Path(tmp) / "meta.json", meta)
        for name, text in (files or {}).items():
            write_text(Path(tmp) / name, text)
        Path(tmp).chmod(0o755)  # world-readable: it may ship as package data
        for f in Path(tmp).rglob("*"):
            f.chmod(0o755 if f.is_dir() else 0o644)
    return path


def load(path: str | Path) -> tuple[nnx.Module, dict[str, Any]]:
    """Restores a checkpoint directory written by ``save``; returns ``(model, meta)``.

    Raises:
      MissingDataError: the directory, ``meta.json`` or ``params/`` is missing.
      DataFormatError: ``meta.json`` is malformed or the stored variables do not fit the
        network it describes.
    """
    import jax
    import numpy as np
    import orbax.checkpoint as ocp

    path = Path(path).absolute()
    meta_path = path / "meta.json"
    if not path.is_dir():
        raise MissingDataError("no such checkpoint directory", path=path)
    if not meta_path.is_file():
        raise MissingDataError("missing (not an irujax checkpoint?)", path=meta_path)
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataFormatError(f"not valid JSON: {e}", path=meta_path) from None
    check_meta(meta, meta_path)
    if not (path / "params").is_dir():
        raise MissingDataError("missing", path=path / "params")
    entry = _restored_entry(path, meta)
    if entry is not None and (model := _cached_network(entry)) is not None:
        return model, meta
    abstract = _abstract_model(meta, meta_path)
    graphdef, abs_state = nnx.split(abstract)
    import jax.numpy as jnp

    stored = jnp.dtype(meta.get("stored_dtype", "float32"))
    device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    abs_pure = nnx.to_pure_dict(abs_state)
    target = jax.tree.map(
        lambda s: jax.ShapeDtypeStruct(
            s.shape, stored if jnp.issubdtype(s.dtype, jnp.floating) else s.dtype,
            sharding=device), abs_pure)
    ck = ocp.StandardCheckpointer()
    try:
        stored_tree = ck.metadata(path / "params").item_metadata
        have, want = _shapes(stored_tree), _shapes(target)
        if have != want:
            key = sorted(set(have) ^ set(want)) or sorted(
                k for k in want if have.get(k) != want[k])
            k = key[0]
            raise DataFormatError(
                f"stored variables do not fit the {meta['architecture']} it describes: {k} is "
                f"{have.get(k, 'missing')}, the network needs {want.get(k, 'nothing')}",
                path=path / "params")
        restored = ck.restore(path / "params", target)
    except (ValueError, KeyError, TypeError) as e:
        raise DataFormatError(f"stored variables do not fit the {meta['architecture']} "
                              f"it describes: {e}", path=path / "params") from None
    finally:
        ck.close()
    # to the model's dtypes on the host: a jitted convert per variable shape would be one more
    # compiled program each (dozens per network) in every fresh process
    restored = jax.tree.map(lambda a, s: a if a.dtype == s.dtype else jax.device_put(
        np.asarray(a).astype(s.dtype), a.sharding), restored, abs_pure)
    nnx.replace_by_pure_dict(abs_state, restored)
    model = nnx.merge(graphdef, abs_state)
    if entry is not None:
        _store_network(entry, model)
    return model, meta


def _restored_entry(path: Path, meta: dict[str, Any]) -> Path | None:
    """The restored-network cache entry of checkpoint ``path`` (module docstring), or None
    when the compilation cache is off: keyed by the network's structure key and a digest of
    ``meta.json`` and every file under ``params/``, so a checkpoint rewritten in place gets a
    new entry."""
    cache = structure_cache_dir()
    if cache is None:
        return None
    h = hashlib.sha256(structure_cache_key(meta).encode())
    for f in [path / "meta.json", *sorted(p for p in (path / "params").rglob("*") if p.is_file())]:
        h.update(str(f.relative_to(path)).encode() + b"\0" + f.read_bytes())
    return cache.parent / "networks" / f"{meta['architecture']}-{h.hexdigest()[:32]}.pkl"


def _cached_network(entry: Path) -> nnx.Module | None:
    import jax

    got = _read_entry(entry, "restored-network")
    if got is None:
        return None
    graphdef, state = got
    device = jax.devices()[0]
    return nnx.merge(graphdef, jax.tree.map(lambda a: jax.device_put(a, device), state))


def _store_network(entry: Path, model: nnx.Module) -> None:
    import jax
    import numpy as np

    graphdef, state = nnx.split(model)
    _store_entry(entry, (graphdef, jax.tree.map(np.asarray, state)), "restored-network")


def _shapes(tree) -> dict[str, tuple[int, ...]]:
    """``{"a/b/c": shape}`` of a pytree's leaves (dict keys and indices as strings)."""
    import jax

    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return {"/".join(str(getattr(k, "key", getattr(k, "idx", k))) for k in p): tuple(x.shape)
            for p, x in flat}


def default_path(branch: str) -> Path:
    """Where the shipped default checkpoint of ``branch`` ("camera" or "bev") lives."""
    if branch not in MODALITIES:
        raise ValueError(f"branch: expected one of {MODALITIES}, got {branch!r}")
    return Path(str(resources.files("irujax") / "checkpoints" / branch))


def load_default(branch: str) -> tuple[nnx.Module, dict[str, Any]]:
    """The default network of ``branch`` ("camera" or "bev") shipped with irujax.

    Raises:
      MissingDataError: this installation ships no default for ``branch`` (the message says
        how to train one).
    """
    path = default_path(branch)
    if not (path / "meta.json").is_file():
        raise MissingDataError(
            f"no default {branch} network is shipped; train one with 'python -m train.segnet "
            f"--config train/configs/{branch}_default.py --workdir runs/{branch}' and copy its "
            f"model/ directory here", path=path)
    return load(path)
