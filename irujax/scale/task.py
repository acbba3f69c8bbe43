"""The work of one task: the networks a worker loads (once per process) and ``map_one``,
which maps one sequence exactly as ``irujax map`` does, into ``OUT/<name>/`` atomically, and
reports the result instead of raising.
"""

import dataclasses
import logging
import os
import shutil
import socket
import time
from collections.abc import Hashable
from pathlib import Path
from typing import Any, Protocol

from irujax import atomic, mapping
from irujax.errors import IrujaxError
from irujax.io import pcd
from irujax.pipeline import PipelineConfig
from irujax.scale.inputs import SequenceTask

log = logging.getLogger(__name__)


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


def one_line(e: BaseException) -> str:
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
        res.update(error=one_line(e))
    except Exception as e:  # anything else may be transient (memory, a device, a file system)
        log.warning("%s: %s", task.name, e, exc_info=log.isEnabledFor(logging.DEBUG))
        res.update(error=one_line(e), retryable=True)
    res["seconds"] = round(time.perf_counter() - t0, 3)
    return res
