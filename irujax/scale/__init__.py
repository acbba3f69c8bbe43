"""Mapping many sequences: in this process or on a Ray cluster (``irujax map-many``).

An operator re-maps hundreds of roadside units and wants every intersection's map, a record
of what was done, and which intersections' markings changed. This module is the library side
of ``irujax map-many``:

1. ``read_inputs(path)``: a folder of dataset directories (or one dataset), or a manifest
   listing them (JSON or text) -> ``DatasetEntry`` s.
2. ``plan(entries)``: opens every dataset (``irujax.io.open_dataset``) and makes one
   ``SequenceTask`` per sequence, named like ``irujax map`` names its per-sequence folders
   (``<intersection>_<sequence>``); datasets that cannot be opened become failures.
3. ``map_many(tasks, job, executor=...)``: maps every task with exactly what ``irujax map``
   runs (``mapping.map_sequence`` + ``mapping.write_outputs`` with the same config), each into
   ``OUT/<name>/`` atomically (``atomic.output_directory``), and keeps ``OUT/manifest.json``
   up to date. Finished sequences (a complete ``OUT/<name>/`` with its ``summary.json``,
   mapped with the same config) are skipped, so a rerun resumes. With ``previous`` each map is
   compared with ``previous/<name>/map.geojson`` (``irujax.changes``), the report written to
   ``OUT/changes/<name>/`` and the manifest says whether the markings changed: ``changed`` is
   true only for confident changes, those both maps' evidence (the ``coverage.npz`` beside
   each ``map.geojson``) stands behind; differences one map did not see are ``unobserved``.

Executors:

- ``local``: a plain loop in this process; the networks are loaded once.
- ``ray``: a pool of Ray actors, each holding the networks (loaded once per actor process),
  mapping one sequence per actor task. Each actor asks for ``num_gpus_per_task`` GPUs (by
  default 1 when the cluster has GPUs, else none) and ``num_cpus_per_task`` CPUs; the pool
  has as many actors as the cluster fits at the start. An actor whose process dies (a crash,
  an out-of-memory kill) is restarted by Ray and its task retried (``max_task_retries``);
  Ray is imported only here.

Retries: a task that fails with an unexpected exception is resubmitted up to ``retries``
times (application-level retry); a task that fails with an ``IrujaxError`` (bad data, an
existing output) is not, because it would fail again. Failed tasks are reported in the
manifest (``failures``, one line each) without stopping the others.

Test hook: when the environment variable ``IRUJAX_TEST_CRASH_DIR`` names a folder, a Ray
actor about to map sequence ``NAME`` that finds the file ``NAME.crash`` there kills its own
process (``os._exit``), as a crashed worker would. The file holds how many times to crash
(empty: once); it counts down and is renamed to ``NAME.crashed`` at the last crash. Nothing
happens unless such a file exists.
"""

import collections
import contextlib
import dataclasses
import json
import logging
import os
import re
import shutil
import socket
import time
import warnings
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any, Protocol

from irujax import atomic, mapping
from irujax.config import to_dict
from irujax.errors import (
    ConfigError,
    DataFormatError,
    IrujaxError,
    MissingDataError,
    OutputExistsError,
)
from irujax.io import pcd
from irujax.io.names import MAX_NAME_CHARS, safe_component
from irujax.pipeline import PipelineConfig
from irujax.types import Sequence

log = logging.getLogger(__name__)

MANIFEST_NAME = "manifest.json"
"""The record of a run, in ``OUT``."""
CHANGES_DIR = "changes"
"""``OUT/changes/<name>/``: the change reports against ``previous``."""
EXECUTORS: tuple[str, ...] = ("local", "ray")
CRASH_DIR_ENV = "IRUJAX_TEST_CRASH_DIR"
MANIFEST_VERSION = 1

_SIDE_NAMES = ("infrastructure-side", "single-infrastructure-side")
_SAFE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*")
_RESERVED = {MANIFEST_NAME, CHANGES_DIR}


# --------------------------------------------------------------------------------------------
# Inputs and tasks
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DatasetEntry:
    """One dataset to map.

    Attributes:
      path: the dataset directory (an SPD / DAIR-V2X root or side folder).
      sequences: the sequence ids to map, or None for all of them.
      name: the output folder name; only for an entry that maps exactly one sequence.
    """

    path: Path
    sequences: tuple[str, ...] | None = None
    name: str | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class SequenceTask:
    """One sequence to map into ``OUT/<name>/``."""

    name: str
    dataset: Path
    sequence: Sequence


def _is_dataset(path: Path) -> bool:
    """Whether ``path`` itself is a dataset (its data_info.json here or in a side folder)."""
    return (path / "data_info.json").is_file() or any(
        (path / s / "data_info.json").is_file() for s in _SIDE_NAMES
    )


def _manifest_entry(item: Any, i: int, where: Path) -> DatasetEntry:
    field = f"[{i}]"
    if isinstance(item, str):
        item = {"path": item}
    if not isinstance(item, dict):
        raise DataFormatError("expected a path or an object with 'path'", path=where, field=field)
    unknown = sorted(set(item) - {"path", "sequence", "sequences", "name"})
    if unknown:
        raise DataFormatError(f"unknown keys {unknown}; expected path, sequence(s), name",
                              path=where, field=field)  # fmt: skip
    path = item.get("path")
    if not isinstance(path, str) or not path:
        raise DataFormatError("expected a non-empty string", path=where, field=f"{field}.path")
    if "sequence" in item and "sequences" in item:
        raise DataFormatError("give 'sequence' or 'sequences', not both", path=where, field=field)
    seqs = item.get("sequences", [item["sequence"]] if "sequence" in item else None)
    if seqs is not None and (
        not isinstance(seqs, list) or not seqs or not all(isinstance(s, str) and s for s in seqs)
    ):
        raise DataFormatError("expected a non-empty list of sequence id strings", path=where,
                              field=f"{field}.sequences")  # fmt: skip
    name = item.get("name")
    if name is not None:
        if not isinstance(name, str):
            raise DataFormatError("expected a string", path=where, field=f"{field}.name")
        check_name(name, where=where, field=f"{field}.name")
        if seqs is not None and len(seqs) != 1:
            raise DataFormatError("'name' needs exactly one sequence", path=where,
                                  field=f"{field}.name")  # fmt: skip
    p = Path(path).expanduser()
    return DatasetEntry(
        path=(p if p.is_absolute() else where.parent / p).absolute(),
        sequences=None if seqs is None else tuple(seqs),
        name=name,
    )


def read_manifest(path: str | Path) -> list[DatasetEntry]:
    """Reads a manifest of datasets: JSON or text; relative paths are relative to its folder.

    JSON: a list (or ``{"datasets": [...]}``) whose items are a path string or an object
    ``{"path": ..., "sequences": [ids] | "sequence": id, "name": folder}``. Text: one dataset
    per line, ``PATH [SEQUENCE_ID ...]`` separated by whitespace; ``#`` starts a comment.

    Raises:
      MissingDataError: no such file.
      DataFormatError: malformed (names the item and key).
    """
    path = Path(path).absolute()
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissingDataError("no such file", path=path, field="ROOT_OR_MANIFEST") from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataFormatError(f"cannot read: {e}", path=path, field="ROOT_OR_MANIFEST") from None
    if text.lstrip().startswith(("[", "{")):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as e:
            raise DataFormatError(f"invalid JSON at line {e.lineno} column {e.colno}: {e.msg}",
                                  path=path) from None  # fmt: skip
        if isinstance(obj, dict):
            if "datasets" not in obj:
                raise DataFormatError("expected a list or an object with 'datasets'", path=path,
                                      field="datasets")  # fmt: skip
            obj = obj["datasets"]
        if not isinstance(obj, list):
            raise DataFormatError("expected a list of datasets", path=path, field="datasets")
        entries = [_manifest_entry(item, i, path) for i, item in enumerate(obj)]
    else:
        entries = []
        for lineno, line in enumerate(text.splitlines(), 1):
            words = line.split("#", 1)[0].split()
            if not words:
                continue
            item: dict[str, Any] = {"path": words[0]}
            if len(words) > 1:
                item["sequences"] = words[1:]
            entries.append(_manifest_entry(item, lineno, path))
    if not entries:
        raise DataFormatError("lists no datasets", path=path, field="datasets")
    return entries


def read_inputs(path: str | Path) -> list[DatasetEntry]:
    """``ROOT_OR_MANIFEST`` -> datasets: a manifest file, one dataset, or a folder of them.

    A folder that is itself a dataset (``data_info.json`` in it or in its
    ``infrastructure-side/``) is one entry; otherwise each of its visible sub-folders is one
    (sorted by name), whether or not it turns out to be readable.

    Raises:
      MissingDataError: no such path, or a folder without sub-folders.
    """
    path = Path(path).expanduser().absolute()
    if not path.exists():
        raise MissingDataError("no such file or directory", path=path, field="ROOT_OR_MANIFEST")
    if path.is_file():
        return read_manifest(path)
    if _is_dataset(path):
        return [DatasetEntry(path)]
    subs = sorted(p for p in path.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not subs:
        raise MissingDataError("no dataset directories in this folder", path=path,
                               field="ROOT_OR_MANIFEST")  # fmt: skip
    return [DatasetEntry(p) for p in subs]


def check_name(name: str, *, where: Path | None = None, field: str = "name") -> str:
    """``name`` if it is a usable output folder name (letters, digits, ``_ . -``)."""
    if not _SAFE.fullmatch(name) or name in _RESERVED or len(name) > MAX_NAME_CHARS:
        raise ConfigError(f"{name!r} is not a usable folder name (letters, digits, '_', '.', "
                          f"'-'; at most {MAX_NAME_CHARS} characters; not "
                          f"{sorted(_RESERVED)})", path=where, field=field)  # fmt: skip
    return name


def task_name(seq: Sequence) -> str:
    """The output folder of a sequence: ``irujax map``'s ``<intersection>_<sequence>``, with
    characters outside letters, digits, ``_ . -`` replaced by ``_``."""
    from irujax.io.names import sequence_dirname

    name = sequence_dirname(seq)  # portable and at most MAX_NAME_CHARS (io.names)
    if not name[0].isalnum() or name in _RESERVED:
        name = safe_component("seq_" + name)
    return name


def plan(entries: list[DatasetEntry], *, tolerance_ms: float = 50.0,
         on_dataset: Callable[[DatasetEntry], None] | None = None,
         ignore_distortion: bool = False, unpaired: str = "keep",
         ) -> tuple[list[SequenceTask], list[dict]]:  # fmt: skip
    """Opens every dataset and makes one task per sequence.

    A dataset whose calibration has a non-zero ``cam_D`` fails (as in ``irujax map``) unless
    ``ignore_distortion``. ``unpaired``: what becomes of images and point clouds that no
    partner paired with (``io.index_dataset``: ``"keep"`` them as one-sensor frames, or
    ``"drop"`` them).

    Returns:
      ``(tasks, failures)``: the tasks in input order; failures are manifest records (status
      ``failed``) of datasets that could not be opened or sequence ids that are not there.

    Raises:
      ConfigError: two sequences would write to the same output folder (give them names in a
        JSON manifest), or a manifest ``name`` on a dataset with several sequences.
    """
    from irujax import io

    tasks: list[SequenceTask] = []
    failures: list[dict] = []
    for entry in entries:
        label = entry.name or entry.path.name
        try:
            seqs = io.open_dataset(entry.path, tolerance_ms=tolerance_ms,
                                   missing_sensor_files="skip", unpaired=unpaired,
                                   distortion="ignore" if ignore_distortion else "error")
            if not seqs:
                raise MissingDataError("no sequences found", path=entry.path,
                                       field="data_info.json")  # fmt: skip
        except IrujaxError as e:
            failures.append(_failed_record(label, entry.path, str(e)))
            if on_dataset is not None:
                on_dataset(entry)
            continue
        if entry.sequences is not None:
            by_id = {s.sequence_id: s for s in seqs}
            chosen = []
            for sid in entry.sequences:
                if sid in by_id:
                    chosen.append(by_id[sid])
                else:
                    failures.append(_failed_record(
                        entry.name or f"{entry.path.name}_{sid}", entry.path,
                        str(MissingDataError(f"no sequence {sid!r}", path=entry.path,
                                             field="sequence")),
                        sequence_id=sid))  # fmt: skip
            seqs = chosen
        if entry.name is not None and len(seqs) > 1:
            raise ConfigError(f"'name' {entry.name!r} given for a dataset with {len(seqs)} "
                              "sequences; pick one with 'sequence'", path=entry.path,
                              field="name")  # fmt: skip
        for s in seqs:
            tasks.append(SequenceTask(entry.name or task_name(s), entry.path, s))
        if on_dataset is not None:
            on_dataset(entry)
    seen: dict[str, SequenceTask] = {}
    for t in tasks:
        if t.name in seen:
            raise ConfigError(
                f"two sequences map into {t.name!r} ({seen[t.name].dataset} and {t.dataset}); "
                "give them distinct names in a JSON manifest", path=t.dataset, field="name")
        seen[t.name] = t
    return tasks, failures


# --------------------------------------------------------------------------------------------
# Networks and the work of one task
# --------------------------------------------------------------------------------------------


class NetworkSource(Protocol, Hashable):
    """Something a worker can load the networks from (once per process): hashable, picklable."""

    def load(self, cfg: PipelineConfig) -> mapping.Networks: ...


@dataclasses.dataclass(frozen=True)
class NetworkSpec:
    """The networks ``irujax map`` would load: ``"default"`` or checkpoint directories."""

    camera: str = mapping.DEFAULT_MODEL
    bev: str = mapping.DEFAULT_MODEL

    def load(self, cfg: PipelineConfig) -> mapping.Networks:
        return mapping.load_networks(cfg, self.camera, self.bev)


@dataclasses.dataclass(frozen=True, eq=False)
class MapJob:
    """What every task of a run shares.

    Attributes:
      out: the output root; task ``name`` writes ``out/<name>/``.
      cfg: the resolved pipeline config (``irujax.commands.map.build_config``).
      networks: a ``NetworkSource`` (``NetworkSpec``), or, for the local executor only, the
        loaded ``mapping.Networks``.
      origin_latlon: ``irujax map --origin``.
      pictures: write the PNG pictures (``irujax map`` without ``--no-pictures``).
      force: remap and replace finished outputs.
      device: ``"cpu"`` / ``"gpu"`` for the workers of the Ray executor (None: JAX's default).
      compilation_cache: JAX persistent compilation cache directory of Ray workers (None:
        ``irujax.runtime``'s default).
      max_points: most points one point cloud may declare (``--max-points``; None:
        ``irujax.io.pcd.MAX_POINTS``), set in every worker while it maps.
    """

    out: Path
    cfg: PipelineConfig
    networks: Any
    origin_latlon: tuple[float, float] | None = None
    pictures: bool = True
    force: bool = False
    device: str | None = None
    compilation_cache: Path | None = None
    max_points: int | None = None


_WORKER_NETWORKS: dict[Any, mapping.Networks] = {}


class _NetworkLoadError(Exception):
    """Loading the networks failed with a user error: every task would fail the same way."""


def _networks(source: Any, cfg: PipelineConfig) -> mapping.Networks:
    """The networks of ``source``, loaded once per process and cached."""
    if isinstance(source, mapping.Networks):
        return source
    key = (source, cfg.uses_camera, cfg.uses_lidar)
    if key not in _WORKER_NETWORKS:
        try:
            _WORKER_NETWORKS[key] = source.load(cfg)
        except IrujaxError as e:
            raise _NetworkLoadError(str(e)) from e
        log.info("loaded networks %r in process %d", source, os.getpid())
    return _WORKER_NETWORKS[key]


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    first = text[0] if text else ""
    return first if isinstance(e, IrujaxError) else f"{type(e).__name__}: {first}".rstrip(": ")


def _remove_partials(out: Path, name: str) -> None:
    """Removes temporary folders a killed attempt at ``name`` left behind."""
    for p in out.glob(f".{name}.*.partial"):
        shutil.rmtree(p, ignore_errors=True)


def map_one(task: SequenceTask, job: MapJob) -> dict:
    """Maps one task into ``job.out/<name>/`` exactly as ``irujax map`` would; never raises.

    Returns:
      A result: ``status`` (``done`` / ``failed``), ``elements``, ``seconds``, ``modality``,
      ``notes``, ``error`` (one line), ``retryable`` (False for ``IrujaxError``), ``fatal``
      (the networks could not be loaded), ``host``.
    """
    t0 = time.perf_counter()
    res: dict[str, Any] = {"status": "failed", "elements": None, "seconds": None,
                           "modality": None, "notes": [], "error": None, "retryable": False,
                           "fatal": False, "host": socket.gethostname()}  # fmt: skip
    try:
        nets = _networks(job.networks, job.cfg)
        _remove_partials(job.out, task.name)
        with pcd.point_limit(job.max_points), \
                atomic.output_directory(job.out / task.name, force=job.force, marker=True) as tmp:
            smap = mapping.map_sequence(task.sequence, job.cfg, nets)
            summ = mapping.write_outputs(tmp, smap, origin_latlon=job.origin_latlon,
                                         pictures=job.pictures)  # fmt: skip
        res.update(status="done", elements=summ["elements"], modality=summ["modality"],
                   notes=summ["notes"])  # fmt: skip
    except _NetworkLoadError as e:
        res.update(error=f"cannot load the networks: {e}", fatal=True)
    except IrujaxError as e:
        res.update(error=_one_line(e))
    except Exception as e:  # anything else may be transient (memory, a device, a file system)
        log.warning("%s: %s", task.name, e, exc_info=log.isEnabledFor(logging.DEBUG))
        res.update(error=_one_line(e), retryable=True)
    res["seconds"] = round(time.perf_counter() - t0, 3)
    return res


# --------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------


def _run_local(tasks: list[SequenceTask], job: MapJob, retries: int):
    for task in tasks:
        for attempt in range(1, retries + 2):
            res = map_one(task, job)
            res["attempts"] = attempt
            if res["status"] == "done" or not res["retryable"] or res["fatal"]:
                break
            log.info("%s: attempt %d failed (%s); retrying", task.name, attempt, res["error"])
        yield task, res


def import_ray():
    """``ray``, or a one-line ``IrujaxError`` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("Ray is not installed; pip install 'irujax[ray]' (or ray>=2.40), or "
                          "use --executor local", field="--executor") from None  # fmt: skip
    return ray


@dataclasses.dataclass(frozen=True)
class ActorPlan:
    """How many mapping actors a cluster gets and what each asks for."""

    actors: int
    num_cpus: float
    num_gpus: float
    env_vars: dict


def actor_plan(resources: dict, num_tasks: int, *, num_gpus_per_task: float | None = None,
               num_cpus_per_task: float = 1.0) -> ActorPlan:  # fmt: skip
    """The actor pool for ``resources`` (``ray.cluster_resources()``) and ``num_tasks`` tasks.

    GPUs are asked for when the cluster has them: ``num_gpus_per_task`` defaults to 1 there
    and 0 elsewhere. The pool has ``floor(GPU / num_gpus)`` actors (or ``floor(CPU /
    num_cpus)`` without GPUs), at least 1 and at most ``num_tasks``. Actors sharing a GPU
    (``0 < num_gpus < 1``) get ``XLA_PYTHON_CLIENT_PREALLOCATE=false`` so that JAX does not
    grab most of the card for each of them.

    >>> actor_plan({"CPU": 16.0, "GPU": 2.0}, 10)
    ActorPlan(actors=2, num_cpus=1.0, num_gpus=1.0, env_vars={})
    >>> actor_plan({"CPU": 2.0}, 10).actors
    2

    Raises:
      ConfigError: GPUs asked for on a cluster without any, or a non-positive CPU request.
    """
    gpus = float(resources.get("GPU", 0.0))
    cpus = float(resources.get("CPU", 0.0))
    if not num_cpus_per_task > 0:
        raise ConfigError(f"must be > 0, got {num_cpus_per_task}", field="--num-cpus-per-task")
    per_gpu = (1.0 if gpus > 0 else 0.0) if num_gpus_per_task is None else float(num_gpus_per_task)
    if per_gpu < 0:
        raise ConfigError(f"must be >= 0, got {per_gpu}", field="--num-gpus-per-task")
    if per_gpu > 0 and gpus == 0:
        raise ConfigError(f"{per_gpu:g} GPU(s) per task asked for, but the Ray cluster has no "
                          "GPU", field="--num-gpus-per-task")  # fmt: skip
    slots = int(gpus // per_gpu) if per_gpu > 0 else int(cpus // num_cpus_per_task)
    env = {"XLA_PYTHON_CLIENT_PREALLOCATE": "false"} if 0 < per_gpu < 1 else {}
    return ActorPlan(actors=max(1, min(num_tasks, slots)), num_cpus=float(num_cpus_per_task),
                     num_gpus=per_gpu, env_vars=env)  # fmt: skip


def _maybe_crash(name: str) -> None:
    """The test hook of the module docstring (``IRUJAX_TEST_CRASH_DIR``)."""
    folder = os.environ.get(CRASH_DIR_ENV)
    if not folder:
        return
    marker = Path(folder) / f"{name}.crash"
    try:
        text = marker.read_text().strip()
    except FileNotFoundError:
        return
    left = (int(text) if text else 1) - 1
    if left > 0:
        marker.write_text(str(left))
    else:
        os.replace(marker, marker.with_suffix(".crashed"))
    os._exit(17)


class MapperActor:
    """A Ray actor: holds the networks of its process and maps one sequence per call."""

    def __init__(self, job: MapJob):
        from irujax import runtime

        self.job = job
        self.error: str | None = None
        try:
            runtime.enable_compilation_cache(job.compilation_cache)
            if job.device is not None:
                runtime.select_device(job.device)
        except IrujaxError as e:  # reported by map(): an actor that raises here just dies
            self.error = f"worker set-up failed on {socket.gethostname()}: {e}"

    def map(self, task: SequenceTask) -> dict:
        if self.error is not None:
            return {"status": "failed", "elements": None, "seconds": 0.0, "modality": None,
                    "notes": [], "error": self.error, "retryable": False, "fatal": True,
                    "host": socket.gethostname()}  # fmt: skip
        _maybe_crash(task.name)
        return map_one(task, self.job)


def _ray_failure(e: BaseException, retries: int) -> dict:
    """The result of a task Ray could not run (its worker died ``retries + 1`` times)."""
    return {"status": "failed", "elements": None, "seconds": None, "modality": None,
            "notes": [], "error": f"{_one_line(e)} (Ray retried it {retries} time(s))",
            "retryable": False, "fatal": False, "host": None}  # fmt: skip


def _run_ray(tasks: list[SequenceTask], job: MapJob, retries: int, *, address: str | None,
             num_gpus_per_task: float | None, num_cpus_per_task: float):  # fmt: skip
    ray = import_ray()
    if isinstance(job.networks, mapping.Networks):
        raise ConfigError("the Ray executor loads networks in its workers: pass a NetworkSpec "
                          "(or another NetworkSource), not loaded Networks", field="networks")
    started = False
    if not ray.is_initialized():
        with warnings.catch_warnings():  # Ray's fork + exec of its daemons is safe with JAX
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                    category=RuntimeWarning)  # fmt: skip
            ray.init(address=address, include_dashboard=False, logging_level=logging.WARNING)
        started = True
    try:
        ap = actor_plan(ray.cluster_resources(), len(tasks), num_gpus_per_task=num_gpus_per_task,
                        num_cpus_per_task=num_cpus_per_task)  # fmt: skip
        log.info("Ray: %d mapping actor(s), %g CPU + %g GPU each", ap.actors, ap.num_cpus,
                 ap.num_gpus)  # fmt: skip
        # An actor process that dies is restarted and its task retried, up to `retries`
        # times in the actor's life; an actor Ray gave up on is replaced by a fresh one
        # (at most once per task), so a sequence that kills every worker fails alone.
        options: dict[str, Any] = {"num_cpus": ap.num_cpus, "num_gpus": ap.num_gpus,
                                   "max_restarts": retries, "max_task_retries": retries}  # fmt: skip
        if ap.env_vars:
            options["runtime_env"] = {"env_vars": ap.env_vars}
        Actor = ray.remote(MapperActor)
        idle = [Actor.options(**options).remote(job) for _ in range(ap.actors)]
        spare = len(tasks)
        queue = collections.deque((t, 1) for t in tasks)
        pending: dict[Any, tuple[SequenceTask, Any, int]] = {}

        def submit():
            while idle and queue:
                task, attempt = queue.popleft()
                actor = idle.pop()
                pending[actor.map.remote(task)] = (task, actor, attempt)

        submit()
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            task, actor, attempt = pending.pop(ref)
            try:
                res = ray.get(ref)
                idle.append(actor)
            except ray.exceptions.RayError as e:
                res = _ray_failure(e, retries)
                if isinstance(e, ray.exceptions.RayActorError):
                    ray.kill(actor, no_restart=True)
                    if spare > 0:
                        spare -= 1
                        idle.append(Actor.options(**options).remote(job))
                else:
                    idle.append(actor)
            if res["status"] != "done" and res["retryable"] and attempt <= retries:
                log.info("%s: attempt %d failed (%s); retrying", task.name, attempt, res["error"])
                queue.appendleft((task, attempt + 1))
            else:
                res["attempts"] = attempt
                yield task, res
                if res["fatal"]:
                    return
            submit()
        for task, attempt in queue:  # only when every actor was lost
            res = _ray_failure(RuntimeError("no Ray worker left to map it"), retries)
            res["attempts"] = attempt - 1
            yield task, res
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------------------------
# The run and its manifest
# --------------------------------------------------------------------------------------------


def _failed_record(name: str, dataset: Path, error: str, *, sequence_id: str | None = None) -> dict:
    return {"name": name, "dataset": str(dataset), "sequence_id": sequence_id,
            "intersection": None, "status": "failed", "output": None, "elements": None,
            "seconds": None, "attempts": 0, "error": error}  # fmt: skip


def _record(task: SequenceTask) -> dict:
    return {"name": task.name, "dataset": str(task.dataset),
            "sequence_id": task.sequence.sequence_id, "intersection": task.sequence.intersection,
            "status": "pending", "output": None, "elements": None, "seconds": None,
            "attempts": 0, "error": None}  # fmt: skip


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: d}


def finished(out_dir: Path, cfg: PipelineConfig) -> dict | None:
    """The summary of a complete output in ``out_dir`` mapped with ``cfg``, or None if there is
    no complete output.

    A complete output has its ``summary.json`` (written last, inside an atomic directory).

    Raises:
      ConfigError: the output was mapped with another configuration (names the fields).
    """
    summary_path = out_dir / "summary.json"
    if not summary_path.is_file():
        return None
    try:
        summary = json.loads(summary_path.read_text())
        stored = json.loads((out_dir / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataFormatError(f"unreadable finished output ({e}); pass --force to remap",
                              path=out_dir) from None  # fmt: skip
    want = json.loads(json.dumps(to_dict(cfg)))
    if stored != want and cfg.modality == "fusion" and stored.get("modality") != "fusion":
        # map_sequence falls back to one branch when a sensor is missing: that is the same run
        fallback = dataclasses.replace(cfg, modality=stored["modality"])
        want = json.loads(json.dumps(to_dict(fallback)))
    if stored != want:
        a, b = _flat(stored), _flat(want)
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise ConfigError(f"mapped with another configuration (differs in {', '.join(diff[:5])}); "
                          "pass --force to remap", path=out_dir / "config.json", field="config")
    return summary


def _diff_previous(name: str, out: Path, previous: Path, params) -> dict:
    """Compares ``out/<name>/map.geojson`` with ``previous/<name>/map.geojson``, each weighed
    by the ``coverage.npz`` beside it (a map without one counts as having seen everything)."""
    from irujax import changes
    from irujax.export import read_map

    old_path = previous / name / "map.geojson"
    new_path = out / name / "map.geojson"
    if not old_path.is_file():
        return {"changed": None, "changes_error": f"{old_path}: no previous map"}
    try:
        from irujax import evidence

        old, new = read_map(old_path), read_map(new_path)
        d = changes.diff_maps(old, new, params=params, old_coverage=evidence.read_beside(old_path),
                              new_coverage=evidence.read_beside(new_path))  # fmt: skip
        target = out / CHANGES_DIR / name
        with atomic.output_directory(target, force=True, marker=True) as tmp:
            changes.write_diff(tmp, old, new, d, old_path=old_path, new_path=new_path,
                               title=name)  # fmt: skip
    except (IrujaxError, ValueError) as e:
        return {"changed": None, "changes_error": _one_line(e)}
    return {"changed": d.changed, "changes": d.counts(), "changes_report": str(target)}


def map_many(
    tasks: list[SequenceTask],
    job: MapJob,
    *,
    executor: str = "local",
    retries: int = 2,
    address: str | None = None,
    num_gpus_per_task: float | None = None,
    num_cpus_per_task: float = 1.0,
    previous: str | Path | None = None,
    diff_params: Any = None,
    planned_failures: list[dict] | tuple = (),
    on_result: Callable[[dict], None] | None = None,
) -> dict:
    """Maps every task (skipping finished ones) and writes ``job.out/manifest.json``.

    Args:
      tasks: from ``plan``.
      job: what the tasks share (output root, config, networks, export options).
      executor: ``"local"`` (this process) or ``"ray"`` (a Ray cluster: the one this process
        is connected to, else ``address``, else ``RAY_ADDRESS`` or a new local one).
      retries: resubmissions of a task that failed with an unexpected exception, and Ray's
        ``max_task_retries`` for a task whose worker process died.
      address: Ray cluster address (``"auto"``, ``"ray://head:10001"``, ``"head:6379"``).
      num_gpus_per_task: GPUs per Ray actor (default: 1 when the cluster has GPUs, else 0).
      num_cpus_per_task: CPUs per Ray actor.
      previous: a former ``map-many`` output: compare each map with ``previous/<name>/``.
      diff_params: ``irujax.changes.DiffParams`` for the comparison.
      planned_failures: failure records from ``plan``; they go into the manifest as they are.
      on_result: called with each sequence's manifest record when it is final.

    Returns:
      The manifest: ``sequences`` (per sequence: ``name``, ``dataset``, ``sequence_id``,
      ``intersection``, ``status`` done / skipped / failed, ``output``, ``elements``,
      ``seconds``, ``attempts``, ``error``, and with ``previous`` ``changed`` + ``changes``),
      ``failures`` (name, dataset, error), ``counts``, ``config``, ``executor``.

    Raises:
      OutputExistsError: ``job.out`` holds other files and no manifest (without ``force``).
      ConfigError: a bad executor option, Ray missing, or networks that cannot be loaded.
    """
    if executor not in EXECUTORS:
        raise ConfigError(f"expected one of {EXECUTORS}, got {executor!r}", field="--executor")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"must be an integer >= 0, got {retries!r}", field="--retries")
    out = Path(job.out).absolute()
    if out.exists() and not out.is_dir():
        raise OutputExistsError("exists and is not a directory", path=out, field="--out")
    foreign = out.is_dir() and any(out.iterdir()) and not (out / MANIFEST_NAME).is_file()
    if foreign and not job.force:
        raise OutputExistsError("exists and holds no map-many manifest; pass --force to map "
                                "into it", path=out, field="--out")  # fmt: skip
    previous = None if previous is None else Path(previous).absolute()
    if previous is not None and not previous.is_dir():
        raise MissingDataError("no such directory", path=previous, field="--previous")
    if previous is not None and previous.resolve() == out.resolve():
        raise ConfigError("must be an earlier output, not --out itself", path=previous,
                          field="--previous")  # fmt: skip
    if diff_params is None and previous is not None:
        from irujax.changes import DiffParams

        diff_params = DiffParams()
    job = dataclasses.replace(job, out=out)
    try:
        fresh = not out.exists() or not any(out.iterdir())
        out.mkdir(parents=True, exist_ok=True)
        if fresh:  # only a root map-many made is marked as irujax's (not a user's folder)
            atomic.write_text(out / atomic.MARKER, "written by irujax map-many\n")
    except OSError as e:
        raise IrujaxError(f"cannot create the output root ({e.strerror or e})", path=out,
                          field="--out") from None

    records = {t.name: _record(t) for t in tasks}
    failed_early = [dict(f) for f in planned_failures]
    manifest: dict[str, Any] = {
        "version": MANIFEST_VERSION,
        "executor": executor,
        "out": str(out),
        "previous": None if previous is None else str(previous),
        "config": to_dict(job.cfg),
        "sequences": [],
        "failures": [],
        "counts": {},
    }

    def save():
        seqs = list(records.values()) + failed_early
        manifest["sequences"] = seqs
        manifest["failures"] = [{"name": r["name"], "dataset": r["dataset"], "error": r["error"]}
                                for r in seqs if r["status"] == "failed"]  # fmt: skip
        counts = collections.Counter(r["status"] for r in seqs)
        manifest["counts"] = {k: counts.get(k, 0) for k in ("done", "skipped", "failed", "pending")}
        if previous is not None:
            manifest["counts"]["changed"] = sum(r.get("changed") is True for r in seqs)
        atomic.write_json(out / MANIFEST_NAME, manifest)

    def finish(rec: dict) -> None:
        if previous is not None and rec["status"] in ("done", "skipped"):
            rec.update(_diff_previous(rec["name"], out, previous, diff_params))
        elif previous is not None:
            rec.update(changed=None, changes_error="not mapped")
        save()
        if on_result is not None:
            on_result(rec)

    todo: list[SequenceTask] = []
    save()
    for rec in failed_early:
        finish(rec)
    for t in tasks:
        rec = records[t.name]
        if job.force:
            todo.append(t)
            continue
        try:
            summary = finished(out / t.name, job.cfg)
        except IrujaxError as e:
            rec.update(status="failed", error=_one_line(e))
            finish(rec)
            continue
        if summary is None:
            todo.append(t)
            continue
        rec.update(status="skipped", output=str(out / t.name), elements=summary.get("elements"),
                   seconds=summary.get("seconds_total"))  # fmt: skip
        finish(rec)

    if not todo:
        results = _run_local([], job, retries)
    elif executor == "local":
        results = _run_local(todo, job, retries)
    else:
        results = _run_ray(todo, job, retries, address=address,
                           num_gpus_per_task=num_gpus_per_task,
                           num_cpus_per_task=num_cpus_per_task)  # fmt: skip
    try:
        with contextlib.closing(results):
            for task, res in results:
                rec = records[task.name]
                rec.update(status=res["status"], elements=res["elements"],
                           seconds=res["seconds"], attempts=res["attempts"], error=res["error"],
                           output=str(out / task.name) if res["status"] == "done" else None)
                if res["status"] == "done":
                    rec["modality"] = res["modality"]
                    rec["host"] = res["host"]
                finish(rec)
                if res["fatal"]:
                    raise ConfigError(f"{res['error']} (every task would fail alike; "
                                      "stopped)")  # fmt: skip
    finally:
        save()
    return manifest
