"""Host-side orchestration of mapping a sequence: networks, reading, outputs, evaluation.

``irujax.pipeline`` holds the array program; this module feeds it from disk
(``irujax.io.reader``), chooses what a sequence with a missing sensor can still do, and writes
the results (``write_outputs``): vector maps in every export format, pictures, the resolved
config and a summary. ``irujax map``, ``irujax demo``, ``irujax profile``, ``irujax
map-many`` and the benchmarks all map through ``map_sequence``.
"""

import dataclasses
import functools
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irujax import atomic, pipeline, segment
from irujax.config import to_dict
from irujax.errors import ConfigError, IrujaxError
from irujax.io.pairing import UNPAIRED_IMAGE, UNPAIRED_POINTCLOUD, unpaired_sensor
from irujax.io.reader import ReadStats, iter_chunks
from irujax.stages import bev
from irujax.timing import StageTimer
from irujax.types import CLASS_NAMES, NUM_CLASSES, FrameRecord, MapClass, Sequence, VectorMap

log = logging.getLogger(__name__)

DEFAULT_MODEL = "default"
"""The ``--camera-model`` / ``--bev-model`` value that selects the shipped checkpoint."""


@dataclasses.dataclass(frozen=True)
class Networks:
    """The two segmentation networks (either may be None when the modality doesn't use it)."""

    camera: segment.SegNet | None
    bev: segment.SegNet | None


def load_network(spec: str | Path | None, branch: str) -> segment.SegNet | None:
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
    return segment.split_network(model, meta)


def load_networks(cfg: pipeline.PipelineConfig, camera: Any = DEFAULT_MODEL,
                  bev: Any = DEFAULT_MODEL) -> Networks:  # fmt: skip
    """The networks ``cfg.modality`` needs."""
    return Networks(
        camera=load_network(camera, "camera") if cfg.uses_camera else None,
        bev=load_network(bev, "bev") if cfg.uses_lidar else None,
    )


@dataclasses.dataclass(frozen=True)
class SequenceMap:
    """A mapped sequence with what the host knows about it.

    ``read`` adds up both passes over the frames (those with point clouds, then the
    image-only ones); ``frames_usable`` / ``frames_selected`` are the sequence's frames the
    modality can use and, of those, the first ``max_frames`` (``select_records``).
    """

    sequence: Sequence
    result: pipeline.MapResult
    read: ReadStats
    config: pipeline.PipelineConfig
    modality_used: str
    notes: tuple[str, ...]
    seconds_total: float
    frames_usable: int = 0
    frames_selected: int = 0
    images_by_ipm: int = 0
    without_ground: tuple[str, ...] = ()  # frames whose point cloud gave no ground plane
    without_ground_images: int = 0  # how many of those had an image

    @property
    def vector_map(self) -> VectorMap:
        return self.result.vector_map


def usable_records(sequence: Sequence, modality: str) -> tuple[FrameRecord, ...]:
    """The frames of ``sequence`` that ``modality`` can map, in time order.

    ``lidar``: frames with a point cloud (paired or not); ``camera``: frames with an image
    (paired ones project onto their LiDAR ground points, image-only ones by inverse
    perspective mapping; a point cloud without an image gives the camera nothing);
    ``fusion``: every frame with either sensor.
    """
    if modality == "lidar":
        keep = [r for r in sequence.records if r.pointcloud_path is not None]
    elif modality == "camera":
        keep = [r for r in sequence.records if r.image_path is not None]
    else:
        keep = [r for r in sequence.records
                if r.image_path is not None or r.pointcloud_path is not None]
    return tuple(keep)


def select_records(sequence: Sequence, cfg: pipeline.PipelineConfig) -> tuple[FrameRecord, ...]:
    """What ``map_sequence`` reads: the first ``cfg.max_frames`` (all when None) frames, in
    time order, of those ``cfg.modality`` can use (``usable_records``)."""
    usable = usable_records(sequence, cfg.modality)
    return usable[: cfg.max_frames] if cfg.max_frames else usable


def accumulate(records, cfg: pipeline.PipelineConfig) -> tuple[bev.BevState, int]:
    """The BEV grid of ``records``' point clouds (ground, gridding; no camera), and how many
    frames were read."""
    cfg = dataclasses.replace(cfg, modality="lidar", max_frames=None)
    state = bev.init(cfg.grid, NUM_CLASSES)
    stats = ReadStats()
    for chunk, _ in iter_chunks([r for r in records if r.pointcloud_path is not None],
                                chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                                image_size=None, load_images=False, stats=stats):  # fmt: skip
        state, _ = pipeline.chunk_update_jit(state, chunk, None, cfg=cfg)
    return state, stats.frames


def map_sequence(
    sequence: Sequence,
    cfg: pipeline.PipelineConfig,
    nets: Networks,
    *,
    on_frames: Callable[[int], None] | None = None,
    workers: int | None = None,
) -> SequenceMap:
    """Maps one sequence: every frame a branch can use, at most ``cfg.max_frames`` of them.

    The frames are ``select_records``'s: paired frames and unpaired point clouds go through
    the LiDAR path first (ground, data-level fusion of paired images, gridding), then the
    image-only frames (unpaired images, and frames whose point cloud is unreadable) through
    inverse perspective mapping onto the median ground plane of those LiDAR frames
    (``pipeline.ipm_update``; ``cfg.ipm_ground_z`` when there are none). When a sensor is
    missing (no image or no point cloud in every frame read), the modality falls back to
    the other branch and says so in ``notes``.
    """
    t0 = time.perf_counter()
    usable = usable_records(sequence, cfg.modality)
    records = select_records(sequence, cfg)
    if not records:
        what = {"lidar": "point cloud", "camera": "image"}.get(cfg.modality)
        field = {"lidar": "pointcloud_path", "camera": "image_path"}.get(cfg.modality)
        if what is not None and sequence.records:
            raise IrujaxError(f"no frame with a {what}: the {cfg.modality} modality has "
                              "nothing to map", path=sequence.side_root, field=field)  # fmt: skip
        raise IrujaxError("the sequence has no frames", path=sequence.side_root,
                          field="data_info.json")  # fmt: skip
    has_images = any(r.image_path is not None for r in records)
    has_points = any(r.pointcloud_path is not None for r in records)
    notes: list[str] = []
    modality = cfg.modality
    if modality == "fusion" and not has_images:
        modality = "lidar"
        notes.append("no camera images: mapped with the LiDAR branch alone")
    if not has_points:
        if modality == "lidar" or not has_images:
            raise IrujaxError("no point clouds: the LiDAR branch has nothing to map",
                              path=sequence.side_root, field="pointcloud_path")  # fmt: skip
        modality = "camera"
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
    size = pipeline.camera_image_size(cfg, camera)
    read = functools.partial(iter_chunks, chunk_size=cfg.chunk_size, point_bucket=cfg.point_bucket,
                             image_size=size, workers=workers)  # fmt: skip
    # 1. frames with a point cloud; a frame whose cloud is unreadable waits for step 2
    index = {id(r): k for k, r in enumerate(records)}
    lidar_stats, ipm_stats = ReadStats(), ReadStats()
    deferred: list[FrameRecord] = []
    lidar_records = [r for r in records if r.pointcloud_path is not None]
    chunks = read(lidar_records, stats=lidar_stats, load_images=camera is not None,
                  defer=deferred.append if camera is not None else None)  # fmt: skip
    seen: list[tuple[int, bool]] = []  # (valid points, has image) of each LiDAR frame read

    def ipm_chunks():
        # 2. image-only frames, in time order: unpaired images, then the deferred ones
        todo = [(index[id(r)], r) for r in records if r.pointcloud_path is None]
        todo += [(index[id(r)], dataclasses.replace(r, pointcloud_path=None)) for r in deferred]
        return read([r for _, r in sorted(todo, key=lambda kr: kr[0])], stats=ipm_stats)

    timer = StageTimer()
    result = pipeline.map_chunks(
        _seen(chunks, seen), cfg=cfg, camera=camera, bev_net=bev_net, timer=timer,
        on_chunk=on_frames,
        meta={"sequence_id": sequence.sequence_id, "intersection": sequence.intersection},
        ipm_chunks=ipm_chunks if camera is not None else None,
    )  # fmt: skip
    stats = lidar_stats.add(ipm_stats)
    if stats.frames == 0:
        raise IrujaxError("no frame of the sequence could be read", path=sequence.side_root,
                          field="frames")  # fmt: skip
    ipm = bool(result.modality_note)  # the camera alone, by inverse perspective mapping
    if ipm:
        cfg = dataclasses.replace(cfg, modality="camera")
        if has_points:  # every point cloud read was unreadable (or held no ground)
            notes.append("no point cloud could be read: mapped from the camera alone by inverse "
                         f"perspective mapping onto the plane z = {cfg.ipm_ground_z} m "
                         "(ipm_ground_z)")  # fmt: skip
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
    elif ipm_stats.frames:
        plane = result.vector_map.meta["ipm"]["plane_from"]
        notes.append(f"{ipm_stats.frames} image(s) without a point cloud mapped by inverse "
                     f"perspective mapping onto the {plane} (camera votes only)")
    if not result.vector_map.elements:  # irujax map, map-many and profile alike
        g = cfg.grid
        notes.append(f"the map has no elements: nothing was recognised on the grid ({g.nx} x "
                     f"{g.ny} cells of {g.cell:g} m)")
    unreadable = len(stats.skipped)
    flat = without_ground(result, seen)
    no_ground: list[str] = []
    if flat.any():
        n = int(flat.sum())
        if n == len(seen) and not ipm_stats.frames:
            raise IrujaxError(f"no point cloud of the sequence gave a ground plane ({n} read); "
                              "nothing can be mapped", path=sequence.side_root,
                              field="frames")  # fmt: skip
        gone = {id(r) for r in deferred}
        read_ids = [r.frame_id for r in lidar_records if id(r) not in gone]
        if len(read_ids) == len(seen):  # planes[i] is the i-th LiDAR record read
            no_ground = [f"frame {i}" for i, f in zip(read_ids, flat) if f]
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
        frames_usable=len(usable),
        frames_selected=len(records),
        images_by_ipm=ipm_stats.frames,
        without_ground=tuple(no_ground),
        without_ground_images=int(sum(img for (_, img), f in zip(seen, flat) if f)),
    )


def _seen(chunks, seen: list[tuple[int, bool]]):
    """``chunks`` unchanged, recording each real frame's valid points and whether it has an
    image."""
    for chunk, real in chunks:
        valid = np.count_nonzero(np.asarray(chunk.valid)[:real], axis=1)
        seen.extend(zip((int(v) for v in valid), (bool(h) for h in
                                                  np.asarray(chunk.has_image)[:real])))
        yield chunk, real


NO_PLANE = (0.0, 0.0, 1.0, 0.0)
"""What ``irujax.stages.ground.fit_ground_plane`` returns when it finds no plane (fewer than 3 valid
points, or no hypothesis within ``max_tilt_deg`` of level), with no inliers."""


def without_ground(result: pipeline.MapResult, seen: list[tuple[int, bool]]) -> np.ndarray:
    """(L,) bool over the LiDAR frames read (``seen``, in order; they come first in
    ``result.planes``): those with points whose ground fit returned ``NO_PLANE``."""
    planes = np.asarray(result.planes)[: len(seen)]
    if len(planes) != len(seen):
        return np.zeros(len(seen), bool)
    flat = np.all(planes == np.asarray(NO_PLANE, planes.dtype), axis=1)
    return flat & (np.asarray([p for p, _ in seen], int) > 0)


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


def frame_counts(smap: SequenceMap) -> dict[str, Any]:
    """How a map used the sequence's frames (the summary's ``frames``); the counts add up:

    - ``records = paired + unpaired_pointclouds + unpaired_images`` (the sequence's frames);
    - ``records = selected + dropped.not_usable_by_modality + dropped.beyond_max_frames``;
    - ``selected = used + dropped.unreadable + dropped.no_ground_plane`` (frames with nothing
      readable for the map, and frames read whose point cloud gave no ground plane);
    - ``used = pointclouds_used + images_by_ipm``, ``images_used = images_on_lidar_ground +
      images_by_ipm``; ``branches`` gives the frames each branch of the modality took
      (``lidar``: clouds in the BEV branch; ``camera``: images in the camera branch).
    """
    seq, rd = smap.sequence, smap.read
    kinds = [unpaired_sensor(r) for r in seq.records]
    cfg = smap.config
    no_ground = len(smap.without_ground)  # read, but nothing to map: counted as dropped
    clouds = rd.frames - rd.without_points - no_ground
    on_ground = (clouds - (rd.without_image - (no_ground - smap.without_ground_images))
                 if cfg.uses_camera else 0)  # fmt: skip
    images = on_ground + smap.images_by_ipm
    unpaired_ids = len(seq.pairing.dropped_image_ids) + len(seq.pairing.dropped_pointcloud_ids)
    return {
        "records": len(seq.records),
        "paired": kinds.count(None),
        "unpaired_pointclouds": kinds.count(UNPAIRED_POINTCLOUD),
        "unpaired_images": kinds.count(UNPAIRED_IMAGE),
        "selected": smap.frames_selected,
        "used": smap.result.frames_used - no_ground,
        "pointclouds_used": clouds,
        "images_used": images,
        "images_on_lidar_ground": on_ground,
        "images_by_ipm": smap.images_by_ipm,
        "branches": {"lidar": clouds if cfg.uses_lidar else 0,
                     "camera": images if cfg.uses_camera else 0},
        "unpaired_pointclouds_used": rd.unpaired_pointclouds,
        "unpaired_images_used": rd.unpaired_images,
        "without_image": rd.without_image,
        "without_points": rd.without_points,
        "dropped": {
            "not_usable_by_modality": len(seq.records) - smap.frames_usable,
            "beyond_max_frames": smap.frames_usable - smap.frames_selected,
            "unreadable": smap.frames_selected - smap.result.frames_used,
            "no_ground_plane": no_ground,
            # unpaired images / clouds with no record (pairs only, or their file missing)
            "unpaired_left_out": unpaired_ids - (len(kinds) - kinds.count(None)),
        },
        "skipped": list(rd.skipped),
        "repaired": list(rd.repaired),
        "unpaired_image_ids": list(seq.pairing.dropped_image_ids),
        "unpaired_pointcloud_ids": list(seq.pairing.dropped_pointcloud_ids),
    }


def elements_from_paint(vmap: VectorMap) -> dict[str, int]:
    """Per line class, how many of the map's elements vectorization found in the LiDAR's
    paint (``attributes["from_paint"]``; counted from the elements, so a merged or filtered
    map counts what it holds)."""
    return {CLASS_NAMES[c]: sum(1 for e in vmap.elements if e.cls == c and e.attributes.get("from_paint"))
            for c in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE)}  # fmt: skip


def summary(smap: SequenceMap, evaluation: dict | None = None) -> dict:
    """The JSON summary of a mapped sequence: elements, frames, timings, notes, metrics."""
    seq, res = smap.sequence, smap.result
    counts = smap.vector_map.counts()
    out: dict[str, Any] = {
        "sequence_id": seq.sequence_id,
        "intersection": seq.intersection,
        "frame": smap.vector_map.frame,
        "modality": smap.modality_used,
        "fusion_method": smap.config.fusion_method,
        "elements": counts,
        # of those, found by vectorization in the LiDAR's paint (irujax.vectorize.structure)
        "elements_from_paint": elements_from_paint(smap.vector_map),
        "frames": frame_counts(smap),
        "ipm": dict(smap.vector_map.meta.get("ipm", {})),
        "labelled_cells": dict(smap.vector_map.meta.get("labelled_cells", {})),
        "seconds": {k: round(v, 4) for k, v in res.seconds.items()},
        "seconds_total": round(smap.seconds_total, 4),
        "ground_height_m": round(ground_height(res), 4),
        "notes": list(smap.notes) + list(seq.warnings),
    }
    if smap.config.uses_camera and int(np.sum(res.agreement)) > 0:
        from irujax import agreement

        out["agreement"] = agreement.scores(res.agreement)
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
    maptr_classes: str = "maptr",
    view: bool = True,
    startup: dict | None = None,
) -> dict:
    """Writes every export, picture, the resolved config and the summary into ``out_dir``.

    Files (each states its frame): ``map.geojson`` (sensor frame in local metres, or RFC 7946
    lon/lat with ``origin_latlon``), ``map_maptr.json`` (a MapTR results file on the grid as
    ``pc_range``, classes ``maptr_classes``; ``gt_maptr.json``, its MapTR GTs file, when the
    sequence has a ground-truth map),
    ``map_v2x.json`` (V2X-Seq map JSON, world frame; when the sequence has a world pose),
    ``map.osm`` (Lanelet2; with ``origin_latlon`` and the ``lanelet2`` extra installed),
    ``coverage.npz`` (what the map saw: ground samples per cell and each element's support,
    ``irujax.evidence``; ``irujax diff`` reads it), ``bev.png``, ``bev_intensity.png`` (the
    intensity image alone), ``camera.png``, ``config.json``, ``summary.json``, when the sequence has a ground-truth map
    ``evaluation.json``, and with ``view`` ``view.html`` (``irujax.view``: the page to inspect
    the map, with the ground truth as a second layer). ``notes`` are added to the summary's
    notes; ``startup`` (the process's time to its first frame and its compilation cache, from
    ``irujax map``) goes into the summary as it is.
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
    from irujax import evidence

    evidence.write_coverage(out_dir / evidence.COVERAGE_NAME,
                            evidence.from_map_result(smap.result, smap.config.grid,
                                                     smap.modality_used))  # fmt: skip
    written.append(evidence.COVERAGE_NAME)
    grid = smap.config.grid
    maptr_kw = dict(sample_token=smap.sequence.sequence_id or "0", patch_center=grid.center,
                    patch_size=(grid.x_max - grid.x_min, grid.y_max - grid.y_min),
                    classes=maptr_classes)  # fmt: skip
    export.write_maptr_json(out_dir / "map_maptr.json", vmap, **maptr_kw)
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
    if gt is not None:
        export.write_maptr_gts(out_dir / "gt_maptr.json", gt, **maptr_kw)
        written.append("gt_maptr.json")
    evaluation = None
    if gt is not None:
        from irujax.metrics import evaluation as metrics

        evaluation = metrics.evaluate([vmap], [gt])
        atomic.write_json(out_dir / "evaluation.json", evaluation)
        written.append("evaluation.json")
    if pictures:
        image = np.asarray(smap.result.labels.bev_image)[..., 0]
        export.render_bev(out_dir / "bev.png", image, smap.config.grid, vmap, gt,
                          title=f"{smap.sequence.intersection} {smap.sequence.sequence_id} "
                                f"({smap.modality_used}, {smap.result.frames_used} frames)")  # fmt: skip
        written.append("bev.png")
        from irujax import view as view_page

        view_page.write_bev_intensity(out_dir / view_page.BEV_INTENSITY_PNG, image)
        written.append(view_page.BEV_INTENSITY_PNG)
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
    if startup is not None:
        summ["startup"] = startup
    summ["files"] = written + ["config.json", "summary.json"] + (["view.html"] if view else [])
    atomic.write_json(out_dir / "summary.json", summ)
    if view:
        from irujax import view as view_page

        refs = ([view_page.Reference("gt", gt, name=smap.sequence.map_path.name)]
                if gt is not None else [])
        # named after the sequence, not the (temporary) directory: the same map, the same bytes
        from irujax.io.names import sequence_dirname

        view_page.write_view(out_dir / "view.html", out_dir, refs,
                             name=sequence_dirname(smap.sequence) or "map")  # fmt: skip
    return summ


def format_summary(summ: dict) -> str:
    """A few human-readable lines of a summary (the CLI prints them)."""
    f = summ["frames"]
    d = f["dropped"]
    lines = [
        f"{summ['intersection'] or '-'} sequence {summ['sequence_id'] or '-'}: "
        f"{summ['modality']} map from {f['used']} of {f['records']} frames "
        f"({f['pointclouds_used']} point clouds, {f['images_on_lidar_ground']} images on "
        f"LiDAR ground, {f['images_by_ipm']} images by IPM; unpaired used: "
        f"{f['unpaired_pointclouds_used']} clouds, {f['unpaired_images_used']} images; "
        f"not used: {d['not_usable_by_modality']} by the modality, {d['beyond_max_frames']} "
        f"beyond --frames, {d['unreadable']} unreadable)",
        "  elements: " + ", ".join(f"{n} {k}" for k, n in summ["elements"].items()),
        "  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in summ["seconds"].items())
        + f" (total {summ['seconds_total']:.2f})",
    ]
    if "agreement" in summ:
        a = summ["agreement"]
        pct = lambda v: "-" if v is None else f"{100 * v:.1f} %"  # noqa: E731
        lines.append(f"  cross-modal agreement: camera paint on LiDAR paint "
                     f"{pct(a['camera_supported'])}, LiDAR paint the camera calls paint "
                     f"{pct(a['lidar_supported'])}")
    if "evaluation" in summ:
        e = summ["evaluation"]
        iou = ", ".join(f"{k} {v:.3f}" if v is not None else f"{k} -" for k, v in e["IoU"].items())
        miou = "-" if e["mIoU"] is None else f"{e['mIoU']:.3f}"
        lines.append(f"  vs ground truth: mIoU {miou} ({iou})")
    for n in summ["notes"]:
        lines.append(f"  note: {n}")
    return "\n".join(lines)
