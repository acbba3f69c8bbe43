"""Writing a simulated sequence in the SPD infrastructure-side layout, plus ground truth.

```
<out>/
  infrastructure-side/                     irujax.io.SpdWriter (exact)
    image/{frame_id}.jpg  velodyne/{frame_id}.pcd  calib/...  label/camera|virtuallidar/...
    label/camera_seg/{frame_id}.png        per-pixel class ids (uint8 PNG, MapClass values:
                                           map-class paint only; occluders, distractor paint,
                                           objects and sky are 0)
    data_info.json
  maps/<intersection>.json                 V2X-Seq map JSON, world frame (SpdWriter.write_map)
  ground_truth/<intersection>.geojson      the same map in the virtual-LiDAR frame (3-D)
  ground_truth/scene.json                  seed, parameters, sensors, lighting (provenance)
  report.json / report.txt                 with ``report=True``: densities, contrast, occlusion
```

Everything is deterministic: the same scene (seed and parameters), frame count and image size
give byte-identical files.
"""

import dataclasses
import io
import json
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from irujax import atomic
from irujax.sim.lidar import PAPER_TABLE5
from irujax.sim.render import FrameOutput, Renderer
from irujax.sim.scene import Scene, make_scene
from irujax.types import FRAME_WORLD

log = logging.getLogger(__name__)

LABEL_DIR = "label/camera_seg"
"""Where label images go, relative to the side folder: ``label/camera_seg/{frame_id}.png``."""

REPORT_FRAMES = 50


def encode_label_png(label: np.ndarray) -> bytes:
    """Lossless 8-bit PNG of a class-id image (deterministic bytes)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(label, dtype=np.uint8), mode="L").save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (np.floating, float)):
        return round(float(v), 6)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if dataclasses.is_dataclass(v):
        return {f.name: _jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    return v


def scene_summary(scene: Scene) -> dict:
    """Provenance of a scene (JSON-able)."""
    ls = scene.lidar
    lidar = {k: _jsonable(getattr(ls, k)) for k in ("max_range", "fov_deg", "gain", "gamma", "intensity_noise",
                                                      "rho_min", "r_min", "random_drop", "range_sigma0",
                                                      "range_sigma_k", "atmosphere", "divergence_deg", "jitter_deg")}
    lidar.update(origin=_jsonable(ls.origin), num_lines=len(ls.elevations_deg),
                 elevations_deg=_jsonable(np.round(ls.elevations_deg, 4)),
                 azimuth_step_deg=round(float(ls.azimuths_deg[1] - ls.azimuths_deg[0]), 6),
                 num_columns=len(ls.azimuths_deg))
    lt = scene.lighting
    extra = {}
    if scene.domain is not None:  # randomized: every drawn value, and the LiDAR's curve
        from irujax.sim.domain import jsonable

        extra["domain"] = jsonable(scene.domain)
        extra["lidar_curve"] = {"curve": ls.intensity_curve, "params": _jsonable(ls.curve_params),
                                "quantized": ls.quantized, "storage": ls.intensity_storage,
                                "wetness": ls.wetness}
    return extra | {
        "generator": "irujax.sim", "name": scene.name, "seed": scene.seed, "intersection": scene.intersection,
        "kind": scene.layout.kind, "frames": scene.num_frames, "params": _jsonable(scene.params),
        "arms": [{"heading_rad": a.heading, "entry_lanes": len(a.entry_widths), "exit_lanes": len(a.exit_widths),
                  "median": a.median, "crossing": a.has_crossing} for a in scene.layout.arms],
        "ground_coef": _jsonable(scene.ground_coef), "camera": {"K": _jsonable(scene.camera.K),
                                                              "image_size": list(scene.camera.image_size),
                                                              "T_cam_lidar": _jsonable(scene.camera.T_cam_lidar)},
        "lidar": lidar, "lighting": {"weather": lt.weather, "sun_dir": _jsonable(lt.sun_dir),
                                     "haze_distance_m": lt.haze_distance},
        "camera_style": _jsonable(scene.style), "T_world_lidar": _jsonable(scene.T_world_lidar),
        "gt_counts": scene.gt_map.counts(), "agents": len(scene.traffic.agents),
        "frame": "virtual_lidar: x forward, y left, z up; ground at about z = -1.7 m",
    }


def _cached_sector():
    """``irujax.metrics.bands.SectorArea`` (ring ∩ ±50° FOV, no patch) with its band areas memoised (the
    shapely polygons are costly and the same every frame)."""
    import functools

    from irujax.metrics.bands import SectorArea

    class _Cached(SectorArea):
        @functools.lru_cache(maxsize=None)  # noqa: B019 (one object per report)
        def area(self, band):
            return SectorArea.area(self, band)

    return _Cached(patch=None, azimuth_deg=(-50.0, 50.0))


class _Report:
    """Accumulates the ``--report`` statistics over frames."""

    def __init__(self):
        from irujax.metrics.bands import DISTANCE_BANDS

        self.bands = DISTANCE_BANDS
        self.area = _cached_sector()
        self.single = []
        self.pooled = []
        self.cam_occ = []
        self.lid_occ = []
        self.points = []
        self.paint = {b: [] for b in self.bands}
        self.asphalt = {b: [] for b in self.bands}
        self.overflow = 0

    def add(self, i: int, fo: FrameOutput) -> None:
        from irujax.metrics.bands import ground_point_density

        g = fo.point_ground
        pts = fo.points[g]
        self.single.append(ground_point_density(pts, area=self.area, bands=self.bands))
        if i < REPORT_FRAMES:
            self.pooled.append(pts)
        self.cam_occ.append(fo.camera_occlusion)
        self.lid_occ.append(fo.lidar_occlusion)
        self.points.append(len(fo.points))
        self.overflow += fo.overflow
        r = np.hypot(fo.points[:, 0], fo.points[:, 1])
        for b in self.bands:
            m = g & (r >= b[0]) & (r < b[1])
            self.paint[b].append(fo.intensity[m & (fo.point_class > 0)])
            self.asphalt[b].append(fo.intensity[m & fo.point_road & (fo.point_class == 0)])

    def result(self) -> dict:
        from irujax.metrics.bands import band_key, ground_point_density

        pooled = ground_point_density(self.pooled, area=self.area, bands=self.bands, num_frames=1)
        rows = []
        for b in self.bands:
            k = band_key(b)
            single = [s[k]["density_per_m2"] for s in self.single]
            paint = np.concatenate(self.paint[b]) if self.paint[b] else np.zeros(0)
            asph = np.concatenate(self.asphalt[b]) if self.asphalt[b] else np.zeros(0)
            rows.append({
                "band": k, "paper_density": PAPER_TABLE5.get(k),
                "single_frame_density": float(np.mean(single)),
                "single_frame_density_frame0": single[0],
                f"{len(self.pooled)}_frame_density": pooled[k]["density_per_m2"],
                "area_m2": pooled[k]["area_m2"],
                "paint_intensity_mean": float(paint.mean()) if paint.size else None,
                "asphalt_intensity_mean": float(asph.mean()) if asph.size else None,
                "paint_asphalt_contrast": float(paint.mean() / max(asph.mean(), 1e-6)) if paint.size and asph.size else None,
            })
        near, far = rows[0]["single_frame_density"], rows[-1]["single_frame_density"]
        return {
            "density_definition": "ground returns in the band / area of {band ring} ∩ {azimuth within ±50°} "
                                  "(irujax.metrics.bands.ground_point_density with SectorArea(patch=None, azimuth_deg=(-50, 50)))",
            "bands": rows, "near_far_ratio": near / far if far else None,
            "frames": len(self.single), "pooled_frames": len(self.pooled),
            "points_per_frame_mean": float(np.mean(self.points)),
            "camera_road_occlusion_mean": float(np.mean(self.cam_occ)),
            "camera_road_occlusion_max": float(np.max(self.cam_occ)),
            "lidar_road_occlusion_mean": float(np.mean(self.lid_occ)),
            "tile_overflows": int(self.overflow),
        }


def report_text(rep: dict) -> str:
    """A human-readable table of ``report.json``."""
    n = rep["pooled_frames"]
    lines = [f"ground density per distance band (pts/m², {rep['density_definition']})",
             f"{'band':>7} {'paper':>6} {'1 frame':>8} {f'{n} frames':>10} {'paint I':>8} {'asphalt I':>9} {'contrast':>8}"]
    for r in rep["bands"]:
        def f(v, w, p=2):
            return f"{v:>{w}.{p}f}" if isinstance(v, (int, float)) else f"{'-':>{w}}"
        lines.append(f"{r['band']:>7} {f(r['paper_density'], 6, 0)} {f(r['single_frame_density'], 8, 1)} "
                     f"{f(r[f'{n}_frame_density'], 10, 1)} {f(r['paint_intensity_mean'], 8)} "
                     f"{f(r['asphalt_intensity_mean'], 9)} {f(r['paint_asphalt_contrast'], 8, 1)}")
    lines.append(f"near/far (15-25 : 55-65) single-frame ratio: {rep['near_far_ratio']:.1f} (paper 4.9)")
    lines.append(f"points per frame: {rep['points_per_frame_mean']:.0f}")
    lines.append(f"road hidden by traffic: camera {100 * rep['camera_road_occlusion_mean']:.1f} % "
                 f"(max {100 * rep['camera_road_occlusion_max']:.1f} %), LiDAR 15-65 m "
                 f"{100 * rep['lidar_road_occlusion_mean']:.1f} %")
    return "\n".join(lines) + "\n"


def simulate_sequence(
    out_dir: str | Path,
    scene: Scene | None = None,
    *,
    frames: int | None = None,
    image_size: tuple[int, int] = (1920, 1080),
    seed: int | None = None,
    sequence_id: str = "0000",
    first_frame_id: int = 0,
    report: bool = False,
    on_frame: Callable[[int], None] | None = None,
) -> dict:
    """Simulates and writes one sequence (layout in the module docstring).

    Args:
      out_dir: the dataset root to write into (must not hold an ``infrastructure-side``
        folder with files; use ``irujax.atomic.output_directory`` for an all-or-nothing
        output).
      scene: the scene; or None to make one from ``seed`` with ``frames`` and ``image_size``.
      frames: number of frames (default: all of the scene's).
      image_size: (width, height) when the scene is made here; must match a given scene.
      seed: the scene seed when ``scene`` is None.
      sequence_id: 4-digit SPD sequence id.
      first_frame_id: frame id of the first frame.
      report: also write ``report.json`` / ``report.txt``.
      on_frame: called with the frame index after each frame is written (progress).

    Returns:
      A summary dict (paths, counts, and the report when asked for).
    """
    from irujax.export import write_geojson
    from irujax.io import SpdWriter

    if scene is None:
        if seed is None:
            raise ValueError("give a scene or a seed")
        scene = make_scene(seed, frames=frames or 100, image_size=image_size)
    elif tuple(image_size) != tuple(scene.camera.image_size) and image_size != (1920, 1080):
        raise ValueError(f"image_size {image_size} differs from the scene's {scene.camera.image_size}")
    n = scene.num_frames if frames is None else int(frames)
    if not 1 <= n <= scene.num_frames:
        raise ValueError(f"frames must be in [1, {scene.num_frames}] for this scene, got {n}")
    if first_frame_id < 0 or first_frame_id + n > 1_000_000:
        raise ValueError("frame ids must fit in 6 digits")
    root = Path(out_dir)
    renderer = Renderer(scene)
    rep = _Report() if report else None
    calib = scene.calibration
    with SpdWriter(root, jpeg_quality=scene.style.jpeg_quality,
                   pcd_intensity=scene.lidar.intensity_storage) as writer:
        for i in range(n):
            fo = renderer.frame(i)
            fid = f"{first_frame_id + i:06d}"
            t_img, t_pcd = scene.frame_timestamps_us(i)
            writer.add_frame(frame_id=fid, sequence_id=sequence_id, intersection=scene.intersection,
                             image=fo.image, points=fo.points, intensity=fo.intensity, calibration=calib,
                             image_timestamp_us=t_img, pointcloud_timestamp_us=t_pcd,
                             camera_ip="172_18_9_101", camera_id="1", lidar_id="151")
            writer.add_extra(f"{LABEL_DIR}/{fid}.png", encode_label_png(fo.label))
            if rep is not None:
                rep.add(i, fo)
            if fo.overflow:
                log.debug("frame %s: %d tiles had more movers than candidate slots", fid, fo.overflow)
            if on_frame is not None:
                on_frame(i)
        world = scene.gt_map.transformed(scene.T_world_lidar, FRAME_WORLD)
        map_path = writer.write_map(scene.intersection, world)
    gt_dir = root / "ground_truth"
    geo = write_geojson(gt_dir / f"{scene.intersection}.geojson", scene.gt_map)
    atomic.write_json(gt_dir / "scene.json", scene_summary(scene))
    out = {"root": str(root), "frames": n, "intersection": scene.intersection, "map": str(map_path),
           "geojson": str(geo), "gt_counts": scene.gt_map.counts()}
    if rep is not None:
        result = rep.result()
        atomic.write_json(root / "report.json", result)
        atomic.write_text(root / "report.txt", report_text(result))
        out["report"] = result
    return out
