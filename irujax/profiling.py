"""Frame count vs time: per-stage timings of the mapping pipeline (the paper's Table 4).

For each frame count F the first F frames of a sequence are mapped several times after a
warm-up, and the median wall-clock seconds of each stage are reported. The frames are those
of the LiDAR path of ``irujax map`` (``lidar_path_records``: every frame the modality can use
that has a point cloud, with its image when paired, in time order); image-only frames, which
``irujax map`` adds by inverse perspective mapping, are not profiled (a warning counts them).

- ``read``: decoding JPEG + PCD into padded chunks on the host (worker threads);
- ``camera_net``, ``ground``, ``projection+lookup``, ``gridding``: the per-chunk stages, each
  run as its own jitted program and blocked on, summed over the chunks;
- ``bev_net``, ``fusion``, ``outliers``, ``clustering``: once per map, on the device;
- ``vectorization`` (host, NumPy/shapely) and ``export`` (GeoJSON + MapTR JSON to a
  temporary directory);
- ``fused``: the production path (``pipeline.map_chunks``: one jitted program per chunk and
  one for SOR + clustering) on chunks already in memory, vectorization included;
- ``from_files``: ``read`` + ``fused``, the two run one after the other;
- ``streamed``: the production path from the files (``pipeline.map_chunks`` fed by the
  prefetching reader, as ``irujax map`` runs it): decoding overlaps the device's work, so
  this is normally less than ``from_files``; vectorization included, export not.

Compilation is measured separately (the first call of each program, ``compile_seconds``)
and is cached across runs by JAX's persistent compilation cache; the ``cache`` column says
whether the warm-up found its programs there (``warm``: loaded, ``cold``: compiled by XLA,
with the counts loaded/compiled; ``none``: already compiled in this process, ``off``: no
cache). ``compile s`` of a warm row is tracing, lowering and loading: what a fresh process
still pays with a warm cache. The NumPy/SciPy reference
of the geometric path (``irujax.reference_pipeline``) runs on the same chunks and class maps,
and the speed-up of irujax's geometric path over it is reported in the same run.
"""

import dataclasses
import functools
import logging
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from irujax import pipeline, runtime
from irujax.stages import bev
from irujax.mapping import Networks, SequenceMap, ground_truth, usable_records
from irujax.io.reader import ReadStats, iter_chunks
from irujax.timing import block
from irujax.types import NUM_CLASSES, FrameRecord, Sequence

log = logging.getLogger(__name__)

PAPER_TABLE4 = {
    "frames": [1, 10, 20, 50, 100],
    "mIoU": [0.268, 0.324, 0.423, 0.475, 0.498],
    "seconds": [0.321, 3.124, 5.432, 15.378, 33.459],
    "device": "NVIDIA RTX 3090 (paper)",
}
"""The paper's Table 4 (multimodal mapping), printed beside our numbers."""

STAGES = ("read", "camera_net", "ground", "projection+lookup", "gridding", "bev_net", "fusion",
          "outliers", "clustering", "vectorization", "export")  # fmt: skip
GEOMETRIC = ("ground", "projection+lookup", "gridding", "fusion", "outliers", "clustering")
"""Stages of the geometric path (everything but the networks, reading and the host steps)."""

# The per-stage rows need each stage as a program of its own, blocked on before the next one
# starts: the pipeline's entries (``pipeline.chunk_update_jit``, ``finish_jit``,
# ``denoise_and_cluster_jit``) compile several stages into one program, where XLA overlaps and
# fuses them, so their time cannot be split by stage. These jits wrap the pipeline's own stage
# functions (the same code, nothing re-implemented); the ``fused``, ``from_files`` and
# ``streamed`` rows run the pipeline's jitted entries themselves (``pipeline.map_chunks``).
_camera_jit = jax.jit(pipeline.camera_stage, static_argnames=("cfg",))
_ground_jit = jax.jit(pipeline.ground_stage, static_argnames=("cfg",))
_lookup_jit = jax.jit(pipeline.lookup_stage, static_argnames=("cfg",))
_grid_jit = jax.jit(pipeline.grid_stage, static_argnames=("cfg",))
_lidar_jit = jax.jit(pipeline.lidar_stage, static_argnames=("cfg",))
_fuse_jit = jax.jit(pipeline.fuse_stage, static_argnames=("cfg",))
_select_jit = jax.jit(pipeline.select_points, static_argnames=("capacity",))
_outlier_jit = jax.jit(pipeline.outlier_stage, static_argnames=("cfg",))
_cluster_jit = jax.jit(pipeline.cluster_stage, static_argnames=("cfg",))


def _timed(seconds: dict[str, float], name: str, fn: Callable, *args, **kw):
    t = time.perf_counter()
    out = block(fn(*args, **kw))
    seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t
    return out


def staged_run(chunks, cfg: pipeline.PipelineConfig, nets: Networks, *, out_dir: Path):
    """One mapping of in-memory ``chunks`` stage by stage; returns (seconds, map, class maps,
    lidar classes) — the class maps feed the NumPy reference."""
    from irujax import export

    secs: dict[str, float] = {}
    state = bev.init(cfg.grid, NUM_CLASSES)
    class_maps = []
    for chunk, _ in chunks:
        cmap = None
        if cfg.uses_camera and nets.camera is not None:
            cmap = _timed(secs, "camera_net", _camera_jit, chunk, nets.camera, cfg=cfg)
        class_maps.append(cmap)
        planes, is_ground = _timed(secs, "ground", _ground_jit, chunk, cfg=cfg)
        if cmap is not None:
            cam = _timed(secs, "projection+lookup", _lookup_jit, chunk, is_ground, cmap, cfg=cfg)
        else:
            cam = jax.numpy.full(is_ground.shape, -1, jax.numpy.int32)
        state = _timed(secs, "gridding", _grid_jit, state, chunk, is_ground, cam, cfg=cfg)
    lidar = None
    if cfg.uses_lidar and nets.bev is not None:
        lidar = _timed(secs, "bev_net", _lidar_jit, state, nets.bev, cfg=cfg)
    labels = _timed(secs, "fusion", _fuse_jit, state, lidar, cfg=cfg)
    capacity = pipeline.labelled_capacity(np.asarray(labels.counts), cfg)
    pts, valid, support = _timed(secs, "fusion", _select_jit, labels, capacity=capacity)
    keep = _timed(secs, "outliers", _outlier_jit, pts, valid, cfg=cfg)
    lab = _timed(secs, "clustering", _cluster_jit, pts, keep, cfg=cfg)
    lp = pipeline.LabelledPoints(pts, keep, support, lab)
    frames = sum(real for _, real in chunks)
    t = time.perf_counter()
    vmap = pipeline._vectorize_points(lp, cfg=cfg, source=cfg.modality, frames_used=frames,
                                      obs=pipeline.observation(labels, cfg.grid,
                                                               paint=cfg.uses_lidar))
    secs["vectorization"] = time.perf_counter() - t
    t = time.perf_counter()
    export.write_geojson(out_dir / "map.geojson", vmap)
    g = cfg.grid
    export.write_maptr_json(out_dir / "map_maptr.json", vmap, patch_center=g.center,
                            patch_size=(g.x_max - g.x_min, g.y_max - g.y_min))  # fmt: skip
    secs["export"] = time.perf_counter() - t
    return secs, vmap, class_maps, None if lidar is None else np.asarray(lidar)


def _median(runs: list[dict[str, float]]) -> dict[str, float]:
    keys = sorted({k for r in runs for k in r})
    return {k: statistics.median(r.get(k, 0.0) for r in runs) for k in keys}


@dataclasses.dataclass(frozen=True)
class ProfileRow:
    frames: int
    seconds: dict[str, float]  # median per stage (+ fused, from_files, geometric)
    compile_seconds: float
    reference_geometric: float | None
    miou: float | None
    per_class_iou: dict[str, float | None]
    compile_cache: dict | None = None  # runtime.CompileCounts.to_json() of the warm-up


def lidar_path_records(seq: Sequence, modality: str) -> tuple[FrameRecord, ...]:
    """The frames profiled: those ``modality`` can use (``mapping.usable_records``) that have
    a point cloud, in time order."""
    return tuple(r for r in usable_records(seq, modality) if r.pointcloud_path is not None)


def profile_sequence(
    seq: Sequence,
    cfg: pipeline.PipelineConfig,
    nets: Networks,
    frame_counts: list[int],
    *,
    repeats: int = 3,
    reference: bool = True,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[ProfileRow]:
    """Profiles mapping the first F frames of ``lidar_path_records`` for each F in
    ``frame_counts``."""
    from irujax import reference_pipeline
    from irujax.metrics import evaluation as metrics

    usable = lidar_path_records(seq, cfg.modality)
    image_only = len(usable_records(seq, cfg.modality)) - len(usable)
    if image_only:
        log.warning("%d image-only frame(s) not profiled (irujax map adds them by inverse "
                    "perspective mapping)", image_only)
    rows = []
    size = pipeline.camera_image_size(cfg, nets.camera)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for F in frame_counts:
            records = usable[:F]
            if len(records) < F:
                log.warning("sequence has only %d frames; profiling %d", len(records), len(records))
            if progress:
                progress(f"{F} frames")
            cfg_f = dataclasses.replace(cfg, max_frames=len(records))
            read = functools.partial(iter_chunks, records, chunk_size=cfg.chunk_size,
                                     point_bucket=cfg.point_bucket, image_size=size,
                                     workers=workers, load_images=size is not None)  # fmt: skip
            reads, chunks = [], None
            for _ in range(repeats):
                t = time.perf_counter()
                chunks = list(read())
                reads.append(time.perf_counter() - t)
            chunks = [(jax.device_put(c), real) for c, real in chunks]
            # warm-up: compiles every program (cached across processes)
            t = time.perf_counter()
            with runtime.count_compiles() as compiles:
                staged_run(chunks, cfg_f, nets, out_dir=tmp)
                pipeline.map_chunks(iter(chunks), cfg=cfg_f, camera=nets.camera,
                                    bev_net=nets.bev)  # fmt: skip
            compile_s = time.perf_counter() - t
            staged, fused, vmap, class_maps, lidar = [], [], None, None, None
            for _ in range(repeats):
                secs, vmap, class_maps, lidar = staged_run(chunks, cfg_f, nets, out_dir=tmp)
                staged.append(secs)
                t = time.perf_counter()
                res = pipeline.map_chunks(iter(chunks), cfg=cfg_f, camera=nets.camera,
                                          bev_net=nets.bev)  # fmt: skip
                fused.append(time.perf_counter() - t)
            streamed = []
            for _ in range(repeats):
                t = time.perf_counter()
                pipeline.map_chunks(read(), cfg=cfg_f, camera=nets.camera, bev_net=nets.bev)
                streamed.append(time.perf_counter() - t)
            med = _median(staged)
            med["read"] = statistics.median(reads)
            med["fused"] = statistics.median(fused)
            med["from_files"] = med["read"] + med["fused"]
            med["streamed"] = statistics.median(streamed)
            med["geometric"] = sum(med.get(k, 0.0) for k in GEOMETRIC)
            ref_s = None
            if reference:
                host = [(jax.device_get(c), real) for c, real in chunks]
                cmaps = [None if m is None else np.asarray(m) for m in class_maps]
                _, rsecs = reference_pipeline.reference_geometry(host, cmaps, lidar, cfg_f)
                ref_s = sum(rsecs.values())
            miou, per_class = None, {}
            smap = SequenceMap(seq, res, ReadStats(), cfg_f, cfg_f.modality, (), 0.0)
            gt = ground_truth(smap)
            if gt is not None:
                ev = metrics.evaluate([res.vector_map], [gt])
                miou = ev["mean"]["mIoU"]
                per_class = {c: v["iou"] for c, v in ev["per_class"].items()}
            rows.append(ProfileRow(len(records), med, compile_s, ref_s, miou, per_class,
                                   compiles.to_json()))  # fmt: skip
    return rows


def device_description() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{d.platform}: {kind} ({len(jax.devices())} device(s)), jax {jax.__version__}"


def rows_to_json(rows: list[ProfileRow], cfg: pipeline.PipelineConfig, extra: dict[str, Any]) -> dict:
    from irujax.config import to_dict

    return {
        "device": device_description(),
        "paper_table4": PAPER_TABLE4,
        "what_timings_include": __doc__.split("\n\n", 1)[1].strip(),
        "rows": [dataclasses.asdict(r) for r in rows],
        "config": to_dict(cfg),
        **extra,
    }


def _cache_cell(cc: dict | None) -> str:
    """The ``cache`` column: how the warm-up found its programs, e.g. ``warm 14/0`` (loaded
    from the persistent cache / compiled), ``cold 0/14``, ``off`` or ``none`` (already in
    this process: an earlier frame count compiled them)."""
    if cc is None:
        return "-"
    if cc["state"] in ("off", "none"):
        return cc["state"]
    return f"{cc['state']} {cc['hits']}/{cc['misses']}"


def format_table(rows: list[ProfileRow]) -> str:
    """The Markdown table of a profile (our numbers, then the paper's Table 4)."""
    cols = ["frames", "mIoU", "from files s", "streamed s", "fused s", "read", "camera_net", "ground",
            "proj+lookup", "gridding", "bev_net", "fusion", "SOR", "cluster", "vector", "export",
            "compile s", "cache", "geometric s", "NumPy geometric s", "speed-up"]  # fmt: skip
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]

    def f(v, p=3):
        return "-" if v is None else f"{v:.{p}f}"

    for r in rows:
        s = r.seconds
        sp = None if not r.reference_geometric or not s["geometric"] else r.reference_geometric / s["geometric"]
        vals = [str(r.frames), f(r.miou), f(s["from_files"]), f(s["streamed"]), f(s["fused"])] + [
            f(s.get(k)) for k in ("read", "camera_net", "ground", "projection+lookup", "gridding",
                                  "bev_net", "fusion", "outliers", "clustering", "vectorization",
                                  "export")  # fmt: skip
        ] + [f(r.compile_seconds, 2), _cache_cell(r.compile_cache), f(s["geometric"]),
             f(r.reference_geometric), f(sp, 1)]  # fmt: skip
        lines.append("| " + " | ".join(vals) + " |")
    p = PAPER_TABLE4
    lines.append("")
    lines.append(f"Paper Table 4 ({p['device']}): " + "; ".join(
        f"{n} frames: mIoU {m:.3f}, {t:.3f} s" for n, m, t in zip(p["frames"], p["mIoU"], p["seconds"])))  # fmt: skip
    return "\n".join(lines)


def plot(rows: list[ProfileRow], path: Path) -> None:
    """PNG: time (ours from files, ours fused, paper) and mIoU against frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from irujax import atomic

    fr = [r.frames for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    ax[0].plot(fr, [r.seconds["from_files"] for r in rows], "o-", label="irujax, read then mapped")
    ax[0].plot(fr, [r.seconds["streamed"] for r in rows], "d-", label="irujax, streamed from files")
    ax[0].plot(fr, [r.seconds["fused"] for r in rows], "s-", label="irujax, in memory")
    ax[0].plot(PAPER_TABLE4["frames"], PAPER_TABLE4["seconds"], "^--", label="paper (RTX 3090)")
    ax[0].set_xlabel("frames")
    ax[0].set_ylabel("seconds")
    ax[0].set_yscale("log")
    ax[0].legend()
    ax[0].set_title(device_description(), fontsize=8)
    if any(r.miou is not None for r in rows):
        ax[1].plot(fr, [r.miou for r in rows], "o-", label="irujax")
    ax[1].plot(PAPER_TABLE4["frames"], PAPER_TABLE4["mIoU"], "^--", label="paper")
    ax[1].set_xlabel("frames")
    ax[1].set_ylabel("mIoU")
    ax[1].set_ylim(0, 1)
    ax[1].legend()
    fig.tight_layout()
    import io as _io

    buf = _io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    plt.close(fig)
    atomic.write_bytes(path, buf.getvalue())
