"""Host-side orchestration of mapping a sequence: networks, reading, outputs, evaluation.

``irujax.pipeline`` holds the array program; this module feeds it from disk
(``irujax.reader``), chooses what a sequence with a missing sensor can still do, and writes
the results (``write_outputs``): vector maps in every export format, pictures, the resolved
config and a summary. ``irujax map``, ``irujax demo``, ``irujax profile``, ``irujax
map-many`` and the benchmarks all map through ``map_sequence``.
"""

import dataclasses
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irujax import atomic, pipeline
from irujax.config import to_dict
from irujax.errors import ConfigError, IrujaxError
from irujax.reader import ReadStats, iter_chunks
from irujax.timing import StageTimer
from irujax.types import Sequence, VectorMap

log = logging.getLogger(__name__)

DEFAULT_MODEL = "default"
"""The ``--camera-model`` / ``--bev-model`` value that selects the shipped checkpoint."""


@dataclasses.dataclass(frozen=True)
class Networks:
    """The two segmentation networks (either may be None when the modality doesn't use it)."""

    camera: pipeline.SegNet | None
    bev: pipeline.SegNet | None


def load_network(spec: str | Path | None, branch: str) -> pipeline.SegNet | None:
    """``"default"`` (the shipped checkpoint), a checkpoint directory, or None."""
    if spec is None:
        return None
    from irujax import models

    if str(spec) == DEFAULT_MODEL:
        model, meta = models.load_default(branch)
    else:
        model, meta = models.load(spec)
    if meta.get("modality") not in (None, branch):
        raise ConfigError(
            f"checkpoint is a {meta.get('modality')} network, not a {branch} one",
            path=spec, field=f"--{branch}-model",
        )  # fmt: skip
    return pipeline.split_network(model, meta)


def load_networks(cfg: pipeline.PipelineConfig, camera: Any = DEFAULT_MODEL,
                  bev: Any = DEFAULT_MODEL) -> Networks:  # fmt: skip
    """The networks ``cfg.modality`` needs."""
    return Networks(
        camera=load_network(camera, "camera") if cfg.uses_camera else None,
        bev=load_network(bev, "bev") if cfg.uses_lidar else None,
    )


@dataclasses.dataclass(frozen=True)
class SequenceMap:
    """A mapped sequence with what the host knows about it."""

    sequence: Sequence
    result: pipeline.MapResult
    read: ReadStats
    config: pipeline.PipelineConfig
    modality_used: str
    notes: tuple[str, ...]
    seconds_total: float
    without_ground: tuple[str, ...] = ()  # frames whose point cloud gave no ground plane

    @property
    def vector_map(self) -> VectorMap:
        return self.result.vector_map


def map_sequence(
    sequence: Sequence,
    cfg: pipeline.PipelineConfig,
    nets: Networks,
    *,
    on_frames: Callable[[int], None] | None = None,
    workers: int | None = None,
) -> SequenceMap:
    """Maps one sequence (at most ``cfg.max_frames`` frames, the first ones).

    When a sensor is missing (no image or no point cloud in every frame read), the
    modality falls back to the other branch and says so in ``notes``.
    """
    t0 = time.perf_counter()
    records = sequence.records[: cfg.max_frames] if cfg.max_frames else sequence.records
    if not records:
        raise IrujaxError("the sequence has no paired frames", path=sequence.side_root,
                          field="data_info.json")  # fmt: skip
    has_images = any(r.image_path is not None for r in records)
    has_points = any(r.pointcloud_path is not None for r in records)
    notes: list[str] = []
    modality = cfg.modality
    if modality == "camera" and not has_images:
        raise IrujaxError("no camera images: the camera modality has nothing to map",
                          path=sequence.side_root, field="image_path")  # fmt: skip
    if modality == "fusion" and not has_images:
        modality = "lidar"
        notes.append("no camera images: mapped with the LiDAR branch alone")
    ipm = False
    if not has_points:
        if modality == "lidar" or not has_images:
            raise IrujaxError("no point clouds: the LiDAR branch has nothing to map",
                              path=sequence.side_root, field="pointcloud_path")  # fmt: skip
        modality, ipm = "camera", True
        notes.append("no point clouds: mapped from the camera alone by inverse perspective "
                     f"mapping onto the plane z = {cfg.ipm_ground_z} m (ipm_ground_z)")
    if modality != cfg.modality:
        cfg = dataclasses.replace(cfg, modality=modality)
    camera = nets.camera if cfg.uses_camera else None
    bev_net = nets.bev if cfg.uses_lidar else None
    if cfg.uses_camera and camera is None:
        raise ConfigError(f"the {cfg.modality} modality needs a camera network",
                          field="--camera-model")  # fmt: skip
    if cfg.uses_lidar and bev_net is None:
        raise ConfigError(f"the {cfg.modality} modality needs a BEV network", field="--bev-model")
    stats = ReadStats()
    size = camera.input_size if camera is not None else None
    timer = StageTimer()
    chunks = iter_chunks(records, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                         image_size=size, workers=workers, stats=stats,
                         load_images=camera is not None)  # fmt: skip
    points: list[int] = []  # valid points of each frame read, in order
    result = pipeline.map_chunks(
        _counting(chunks, points), cfg=cfg, camera=camera, bev_net=bev_net, timer=timer,
        on_chunk=on_frames,
        meta={"sequence_id": sequence.sequence_id, "intersection": sequence.intersection},
        ipm=ipm,
    )  # fmt: skip
    if stats.frames == 0:
        raise IrujaxError("no frame of the sequence could be read", path=sequence.side_root,
                          field="frames")  # fmt: skip
    if not ipm and stats.without_points == stats.frames:
        # every point cloud was unreadable: the camera alone, by inverse perspective mapping
        if camera is None or stats.without_image == stats.frames:
            raise IrujaxError("no point cloud and no image of the sequence could be read",
                              path=sequence.side_root, field="frames")  # fmt: skip
        cfg = dataclasses.replace(cfg, modality="camera")
        notes.append("no point cloud could be read: mapped from the camera alone by inverse "
                     f"perspective mapping onto the plane z = {cfg.ipm_ground_z} m (ipm_ground_z)")
        ipm, stats, timer = True, ReadStats(), StageTimer()
        chunks = iter_chunks(records, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                             image_size=size, workers=workers, stats=stats)  # fmt: skip
        result = pipeline.map_chunks(
            chunks, cfg=cfg, camera=camera, bev_net=None, timer=timer,
            meta={"sequence_id": sequence.sequence_id, "intersection": sequence.intersection},
            ipm=True,
        )  # fmt: skip
    elif camera is not None and stats.without_image == stats.frames:
        if bev_net is None:  # the camera modality: nothing else to map with
            raise IrujaxError("no camera image could be read: the camera modality has nothing "
                              "to map", path=sequence.side_root, field="frames")  # fmt: skip
        notes.append("no camera image could be read: mapped with the LiDAR branch alone")
        cfg = dataclasses.replace(cfg, modality="lidar")
        # the camera branch saw nothing, so the map is the LiDAR branch's: label it so
        vm = result.vector_map
        elements = tuple(dataclasses.replace(e, source="lidar") if e.source == "fusion" else e
                         for e in vm.elements)  # fmt: skip
        vm = VectorMap(elements, frame=vm.frame,
                       meta={**dict(vm.meta), "source": "lidar", "modality": "lidar",
                             "config": to_dict(cfg)})  # fmt: skip
        result = dataclasses.replace(result, vector_map=vm)
    unreadable = len(stats.skipped)
    flat = without_ground(result, points, ipm=ipm)
    no_ground: list[str] = []
    if flat.any():
        n = int(flat.sum())
        if n == sum(p > 0 for p in points):
            raise IrujaxError(f"no point cloud of the sequence gave a ground plane ({n} read); "
                              "nothing can be mapped", path=sequence.side_root,
                              field="frames")  # fmt: skip
        if stats.frames == len(records):  # every record was read: planes[i] is records[i]'s
            no_ground = [f"frame {r.frame_id}" for r, f in zip(records, flat) if f]
        else:
            no_ground = [f"frame {k + 1} of those read" for k in np.flatnonzero(flat)]
        which = ", ".join(x.removeprefix("frame ") for x in no_ground[:10])
        notes.append(f"{n} frame(s) gave no ground plane ({which}{' ...' if n > 10 else ''}; "
                     "fewer than 3 usable points, or none within ground.max_tilt_deg of level): "
                     "they add nothing to the map; counted as skipped")
        stats.skipped.extend(f"{x}: no ground plane found" for x in no_ground)
    if unreadable:
        notes.append(f"{unreadable} frame(s) or sensor files skipped as unreadable")
    if stats.repaired:
        notes.append(f"{len(stats.repaired)} repair(s) while reading (see frames.repaired)")
    return SequenceMap(
        sequence=sequence,
        result=result,
        read=stats,
        config=cfg,
        modality_used="camera (inverse perspective mapping)" if ipm else cfg.modality,
        notes=tuple(notes),
        seconds_total=time.perf_counter() - t0,
        without_ground=tuple(no_ground),
    )


def _counting(chunks, points: list[int]):
    """``chunks`` unchanged, recording each real frame's number of valid points."""
    for chunk, real in chunks:
        points.extend(int(v) for v in np.count_nonzero(np.asarray(chunk.valid)[:real], axis=1))
        yield chunk, real


NO_PLANE = (0.0, 0.0, 1.0, 0.0)
"""What ``irujax.ground.fit_ground_plane`` returns when it finds no plane (fewer than 3 valid
points, or no hypothesis within ``max_tilt_deg`` of level), with no inliers."""


def without_ground(result: pipeline.MapResult, points: list[int], *, ipm: bool) -> np.ndarray:
    """(F,) bool: the frames read that had points but gave no ground plane (``NO_PLANE``).

    ``points``: each frame's valid points, in read order (frames without a cloud get
    ``NO_PLANE`` too, and are counted as frames without points already). Inverse
    perspective mapping fits no plane: all False.
    """
    planes = np.asarray(result.planes)
    if ipm or len(planes) == 0 or len(points) != len(planes):
        return np.zeros(len(planes), bool)
    flat = np.all(planes == np.asarray(NO_PLANE, planes.dtype), axis=1)
    return flat & (np.asarray(points) > 0)


def ground_height(result: pipeline.MapResult) -> float:
    """Median height of the fitted ground planes below the sensor origin (z at x = y = 0)."""
    planes = result.planes
    if len(planes) == 0:
        return 0.0
    z = -planes[:, 3] / np.where(np.abs(planes[:, 2]) > 1e-6, planes[:, 2], 1.0)
    return float(np.median(z))


def median_plane(result: pipeline.MapResult) -> np.ndarray:
    """The median ground plane over frames, renormalised (for pictures)."""
    if len(result.planes) == 0:
        return np.array([0.0, 0.0, 1.0, 0.0])
    p = np.median(result.planes.astype(np.float64), axis=0)
    return p / np.linalg.norm(p[:3])


def ground_truth(smap: SequenceMap) -> VectorMap | None:
    """The sequence's V2X-Seq map in the sensor frame, if the sequence has one and a pose."""
    seq = smap.sequence
    if seq.map_path is None:
        return None
    cal = seq.records[0].calibration
    if cal.T_world_lidar is None:
        log.warning("%s: the sequence has a map but no virtuallidar_to_world pose; "
                    "not evaluated", seq.map_path)  # fmt: skip
        return None
    from irujax import io

    return io.read_v2x_map(seq.map_path, T_world_lidar=cal.T_world_lidar,
                           ground_z=ground_height(smap.result))  # fmt: skip


def summary(smap: SequenceMap, evaluation: dict | None = None) -> dict:
    """The JSON summary of a mapped sequence: elements, frames, timings, notes, metrics."""
    seq, res = smap.sequence, smap.result
    counts = smap.vector_map.counts()
    no_ground = len(smap.without_ground)
    out: dict[str, Any] = {
        "sequence_id": seq.sequence_id,
        "intersection": seq.intersection,
        "frame": smap.vector_map.frame,
        "modality": smap.modality_used,
        "fusion_method": smap.config.fusion_method,
        "elements": counts,
        "frames": {
            "paired": len(seq.records),
            "used": res.frames_used - no_ground,
            "no_ground_plane": no_ground,
            "without_image": smap.read.without_image,
            "without_points": smap.read.without_points,
            "skipped": list(smap.read.skipped),
            "repaired": list(smap.read.repaired),
            "pairing_dropped_images": list(seq.pairing.dropped_image_ids),
            "pairing_dropped_pointclouds": list(seq.pairing.dropped_pointcloud_ids),
        },
        "labelled_cells": dict(smap.vector_map.meta.get("labelled_cells", {})),
        "seconds": {k: round(v, 4) for k, v in res.seconds.items()},
        "seconds_total": round(smap.seconds_total, 4),
        "ground_height_m": round(ground_height(res), 4),
        "notes": list(smap.notes) + list(seq.warnings),
    }
    if evaluation is not None:
        out["evaluation"] = {
            "mIoU": evaluation["mean"].get("mIoU"),
            "mAP": evaluation["mean"].get("mAP"),
            "IoU": {c: evaluation["per_class"][c]["iou"] for c in evaluation["per_class"]},
        }
    return out


def write_outputs(
    out_dir: Path,
    smap: SequenceMap,
    *,
    origin_latlon: tuple[float, float] | None = None,
    pictures: bool = True,
    evaluate: bool = True,
    notes: tuple[str, ...] | list[str] = (),
) -> dict:
    """Writes every export, picture, the resolved config and the summary into ``out_dir``.

    Files (each states its frame): ``map.geojson`` (sensor frame in local metres, or RFC 7946
    lon/lat with ``origin_latlon``), ``map_maptr.json`` (MapTR/HDMapNet vector JSON),
    ``map_v2x.json`` (V2X-Seq map JSON, world frame; when the sequence has a world pose),
    ``map.osm`` (Lanelet2; with ``origin_latlon`` and the ``lanelet2`` extra installed),
    ``bev.png``, ``camera.png``, ``config.json``, ``summary.json`` and, when the sequence has a
    ground-truth map, ``evaluation.json``. ``notes`` are added to the summary's notes.
    """
    from irujax import export, io

    out_dir.mkdir(parents=True, exist_ok=True)
    vmap = smap.vector_map
    cal = smap.sequence.records[0].calibration
    T_world = cal.T_world_lidar
    written: list[str] = []
    export.write_geojson(out_dir / "map.geojson", vmap, origin_latlon=origin_latlon,
                         T_world_lidar=T_world if origin_latlon is not None else None)  # fmt: skip
    written.append("map.geojson")
    export.write_maptr_json(out_dir / "map_maptr.json", vmap,
                            sample_token=smap.sequence.sequence_id or "0",
                            patch_center=smap.config.grid.center)  # fmt: skip
    written.append("map_maptr.json")
    if T_world is not None:
        io.write_v2x_map(out_dir / "map_v2x.json",
                         vmap.transformed(cal.T_world_lidar_rigid, "world"))  # fmt: skip
        written.append("map_v2x.json")
    if origin_latlon is not None:
        try:
            export.write_lanelet2_osm(out_dir / "map.osm", vmap, origin_latlon=origin_latlon,
                                      T_world_lidar=T_world)  # fmt: skip
            written.append("map.osm")
        except IrujaxError as e:
            log.warning("Lanelet2 export skipped: %s", e)
    gt = ground_truth(smap) if evaluate else None
    evaluation = None
    if gt is not None:
        from eval import metrics

        evaluation = metrics.evaluate([vmap], [gt])
        atomic.write_json(out_dir / "evaluation.json", evaluation)
        written.append("evaluation.json")
    if pictures:
        image = np.asarray(smap.result.labels.bev_image)[..., 0]
        export.render_bev(out_dir / "bev.png", image, smap.config.grid, vmap, gt,
                          title=f"{smap.sequence.intersection} {smap.sequence.sequence_id} "
                                f"({smap.modality_used}, {smap.result.frames_used} frames)")  # fmt: skip
        written.append("bev.png")
        rec = next((r for r in smap.sequence.records if r.image_path is not None), None)
        if rec is not None:
            try:
                img = io.read_image(rec.image_path, expected_size=rec.calibration.image_size)
                export.render_camera_overlay(out_dir / "camera.png", img, rec.calibration, vmap,
                                             median_plane(smap.result))  # fmt: skip
                written.append("camera.png")
            except IrujaxError as e:
                log.warning("camera picture skipped: %s", e)
    atomic.write_json(out_dir / "config.json", to_dict(smap.config))
    summ = summary(smap, evaluation)
    summ["notes"] += list(notes)
    summ["files"] = written + ["config.json", "summary.json"]
    atomic.write_json(out_dir / "summary.json", summ)
    return summ


def format_summary(summ: dict) -> str:
    """A few human-readable lines of a summary (the CLI prints them)."""
    f = summ["frames"]
    lines = [
        f"{summ['intersection'] or '-'} sequence {summ['sequence_id'] or '-'}: "
        f"{summ['modality']} map from {f['used']} frames "
        f"({f['without_image']} without image, {f['without_points']} without points, "
        f"{len(f['skipped'])} skipped, {len(f['pairing_dropped_images'])} images and "
        f"{len(f['pairing_dropped_pointclouds'])} clouds unpaired)",
        "  elements: " + ", ".join(f"{n} {k}" for k, n in summ["elements"].items()),
        "  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in summ["seconds"].items())
        + f" (total {summ['seconds_total']:.2f})",
    ]
    if "evaluation" in summ:
        e = summ["evaluation"]
        iou = ", ".join(f"{k} {v:.3f}" if v is not None else f"{k} -" for k, v in e["IoU"].items())
        miou = "-" if e["mIoU"] is None else f"{e['mIoU']:.3f}"
        lines.append(f"  vs ground truth: mIoU {miou} ({iou})")
    for n in summ["notes"]:
        lines.append(f"  note: {n}")
    return "\n".join(lines)
