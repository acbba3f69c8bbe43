"""Describe a V2X-Seq-SPD / DAIR-V2X infrastructure-side directory and check it.

Lists the layout, sequences and frames, what pairing images with point clouds by timestamp
paired and left unpaired (image - LiDAR offsets; unpaired images and point clouds stay
one-sensor frames that mapping uses with their own branch), calibration sanity (rotation
determinants and orthonormality, P vs cam_K), point counts and intensity range of a few
frames per sequence (first, middle, last; --all reads every frame), and the map layers found
with their element counts. Any problem that stops a reader is reported as one line, exit
status 2, and so are timestamps under which no image pairs with a point cloud (mapping then
goes on with one sensor a frame, and warns).

examples:
  irujax info /data/V2X-Seq-SPD
  irujax info /data/V2X-Seq-SPD/infrastructure-side --json
  irujax info /data/single-infrastructure-side --all --tolerance-ms 80
"""

import argparse
import json
import statistics
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data_dir", metavar="DATA_DIR",
                        help="dataset root, side folder (infrastructure-side/) or its "
                        "data_info.json")
    parser.add_argument("--json", action="store_true", help="machine-readable JSON on stdout")
    parser.add_argument("--all", action="store_true",
                        help="read every frame's point cloud and image (default: a sample)")
    parser.add_argument("--sample", type=int, default=3, metavar="N",
                        help="frames read per sequence without --all "
                        "(default 3: first, middle, last)")
    parser.add_argument("--tolerance-ms", type=float, default=50.0, metavar="MS",
                        help="image <-> point cloud pairing tolerance (default 50 ms)")
    parser.add_argument("--max-points", type=int, default=None, metavar="N",
                        help="most points one point cloud may declare (default 4,194,304)")


def _stats(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {"min": min(values), "median": float(statistics.median(values)), "max": max(values)}


def _sample_indices(n: int, k: int) -> list[int]:
    if k <= 0 or n == 0:
        return []
    if k >= n:
        return list(range(n))
    if k == 1:
        return [0]
    return sorted({round(i * (n - 1) / (k - 1)) for i in range(k)})


def describe(path: str | Path, *, tolerance_ms: float | int = 50.0, sample: int = 3,
             read_all: bool = False) -> dict[str, Any]:
    """What ``irujax info`` reports, as a JSON-able dict."""
    import numpy as np

    from irujax.errors import PairingError
    from irujax.io import calibration_checks, index_dataset, read_image, read_v2x_map
    from irujax.io.pairing import (
        UNPAIRED_IMAGE,
        UNPAIRED_POINTCLOUD,
        closest_offset_us,
        frame_time_us,
        unpaired_sensor,
    )
    from irujax.io.pcd import read_pcd
    from irujax.types import GridSpec

    idx = index_dataset(path, tolerance_ms=tolerance_ms)
    out: dict[str, Any] = {
        "root": str(idx.root), "side_root": str(idx.side_root),
        "data_info": str(idx.data_info_path), "layout": idx.layout,
        "num_entries": idx.num_entries, "num_sequences": len(idx.sequences),
        "num_frames": sum(len(s) for s in idx.sequences),
        "num_paired_frames": sum(s.pairing.num_pairs for s in idx.sequences), "sequences": [],
        "warnings": list(idx.warnings),
    }
    for seq in idx.sequences:
        rep = seq.pairing
        recs = seq.records
        timed = bool(rep.offsets_us) or all(frame_time_us(r) is not None for r in recs)
        if timed and rep.num_pairs == 0:  # mapping goes on with one sensor a frame; info stops
            best = closest_offset_us(
                [(r.frame_id, r.image_timestamp_us) for r in recs if r.image_timestamp_us],
                [(r.frame_id, r.pointcloud_timestamp_us) for r in recs
                 if r.pointcloud_timestamp_us])  # fmt: skip
            raise PairingError(f"no image of sequence {seq.sequence_id!r} has a point cloud "
                               f"within {rep.tolerance_us / 1000:g} ms (closest: "
                               f"{best / 1000:g} ms); check the timestamps or raise "
                               "--tolerance-ms", path=idx.data_info_path,
                               field="image_timestamp/pointcloud_timestamp")  # fmt: skip
        kinds = [unpaired_sensor(r) for r in recs]
        s: dict[str, Any] = {
            "sequence_id": seq.sequence_id, "intersection": seq.intersection,
            "num_frames": len(seq),
            "num_paired": kinds.count(None),
            "num_pointcloud_only": kinds.count(UNPAIRED_POINTCLOUD),
            "num_image_only": kinds.count(UNPAIRED_IMAGE),
            "first_frame": recs[0].frame_id, "last_frame": recs[-1].frame_id,
            "pairing": {
                "paired_by": "timestamp" if timed else "entry",
                "tolerance_ms": rep.tolerance_us / 1000.0,
                "num_images": rep.num_images, "num_pointclouds": rep.num_pointclouds,
                "num_pairs": rep.num_pairs,
                "offset_ms": _stats([o / 1000.0 for o in rep.offsets_us]),
                "dropped_image_ids": list(rep.dropped_image_ids),
                "dropped_pointcloud_ids": list(rep.dropped_pointcloud_ids),
            },
        }
        if timed and len(recs) > 1:
            s["duration_s"] = (frame_time_us(recs[-1]) - frame_time_us(recs[0])) / 1e6
            lidar_t = [r.pointcloud_timestamp_us for r in recs
                       if r.pointcloud_timestamp_us is not None]
            s["lidar_period_ms"] = _stats([(b - a) / 1000.0
                                           for a, b in zip(lidar_t, lidar_t[1:])])
        cals: list = []
        for r in recs:
            if not any(r.calibration is c for c in cals):
                cals.append(r.calibration)
        checks = [calibration_checks(c) for c in cals]
        s["calibration"] = {
            "num_distinct": len(cals),
            "first": checks[0],
            "cam_lidar_det": _stats([c["cam_lidar_det"] for c in checks]),
            "cam_lidar_orthonormality_error_max": max(c["cam_lidar_orthonormality_error"]
                                                      for c in checks),
            "world_lidar_det": _stats([c["world_lidar_det"] for c in checks
                                       if c["world_lidar_det"] is not None]),
            "P_K_max_abs_diff": max((c["P_K_max_abs_diff"] for c in checks
                                     if c["P_K_max_abs_diff"] is not None), default=None),
        }
        picks = range(len(recs)) if read_all else _sample_indices(len(recs), sample)
        counts, lo, hi, scales, modes, nan, far = [], [], [], set(), set(), 0, 0
        sizes = set()
        read_ids = []
        frame_notes: list[str] = []  # what the readers repaired in the frames read
        for k in picks:
            r = recs[k]  # an unpaired frame has one of the two files
            read_ids.append(r.frame_id)
            if r.pointcloud_path is not None:
                pc = read_pcd(r.pointcloud_path)
                frame_notes.extend(pc.warnings)
                counts.append(len(pc))
                if len(pc):
                    lo.append(float(pc.intensity.min()))
                    hi.append(float(pc.intensity.max()))
                scales.add(pc.intensity_scale)
                modes.add(pc.data_mode)
                nan += pc.num_nan_dropped
                far += pc.num_out_of_range_dropped
            if r.image_path is not None:
                image = read_image(r.image_path, expected_size=r.calibration.image_size,
                                   size_source=f"frame {r.frame_id}", notes=frame_notes)
                sizes.add(f"{image.shape[1]}x{image.shape[0]}")
        s["frames_read"] = read_ids
        s["pointclouds"] = {
            "num_read": len(counts),
            "points": _stats([float(c) for c in counts]),
            "intensity_min": min(lo) if lo else None, "intensity_max": max(hi) if hi else None,
            "intensity_scales": sorted(scales), "data_modes": sorted(modes),
            "non_finite_rows_dropped": nan,
            "out_of_range_rows_dropped": far,
        }
        s["images"] = {"sizes": sorted(sizes)}
        if seq.map_path is not None:
            vmap = read_v2x_map(seq.map_path)
            m: dict[str, Any] = {"path": str(seq.map_path), "layers": dict(vmap.meta["layers"]),
                                 "elements": vmap.counts(), "warnings": list(vmap.meta["warnings"])}
            T = recs[0].calibration.T_world_lidar
            if T is not None:
                grid = GridSpec()
                local = read_v2x_map(seq.map_path, T_world_lidar=T)
                inside = {}
                for name in vmap.counts():
                    n = 0
                    for e in local.of_class(name):
                        x, y = e.xy[:, 0], e.xy[:, 1]
                        n += bool(np.any((x >= grid.x_min) & (x < grid.x_max)
                                         & (y >= grid.y_min) & (y < grid.y_max)))
                    inside[name] = n
                m["elements_in_grid"] = inside
            s["map"] = m
        else:
            s["map"] = None
        s["warnings"] = list(seq.warnings) + frame_notes
        out["sequences"].append(s)
    return out


def _ms(st: dict[str, float] | None) -> str:
    if st is None:
        return "-"
    return f"min {st['min']:.1f} / median {st['median']:.1f} / max {st['max']:.1f} ms"


def _ids(ids: list[str], limit: int = 8) -> str:
    return ", ".join(ids[:limit]) + (f" ... (+{len(ids) - limit})" if len(ids) > limit else "")


def format_text(d: dict[str, Any]) -> str:
    """The human-readable report of ``describe``'s dict."""
    lines = [
        f"{d['root']}: {d['layout']}",
        f"  data_info: {d['data_info']} ({d['num_entries']} entries)",
        f"  {d['num_sequences']} sequence(s), {d['num_frames']} frame(s) "
        f"({d['num_paired_frames']} paired)",
    ]
    for s in d["sequences"]:
        name = f"sequence {s['sequence_id']}" if s["sequence_id"] else "frames"
        lines.append(f"{name}: intersection {s['intersection'] or '(unknown)'}, "
                     f"{s['num_frames']} frames ({s['first_frame']} .. {s['last_frame']})"
                     + (f", {s['duration_s']:.1f} s" if "duration_s" in s else ""))
        if s["num_pointcloud_only"] or s["num_image_only"]:
            lines.append(f"  frames: {s['num_paired']} paired, {s['num_pointcloud_only']} point "
                         f"cloud only (LiDAR branch), {s['num_image_only']} image only (camera "
                         "branch by inverse perspective mapping)")
        p = s["pairing"]
        if p["paired_by"] == "entry":
            lines.append(f"  pairing: by data_info entry (no timestamps), {p['num_pairs']} pairs")
        else:
            lines.append(f"  pairing: {p['num_pairs']} pairs of {p['num_images']} images / "
                         f"{p['num_pointclouds']} point clouds within {p['tolerance_ms']:g} ms; "
                         f"image - lidar {_ms(p['offset_ms'])}")
            if "lidar_period_ms" in s:
                lines.append(f"  lidar period: {_ms(s['lidar_period_ms'])}")
        if p["dropped_image_ids"]:
            lines.append(f"  unpaired images: {_ids(p['dropped_image_ids'])}")
        if p["dropped_pointcloud_ids"]:
            lines.append(f"  unpaired point clouds: {_ids(p['dropped_pointcloud_ids'])}")
        c = s["calibration"]
        f = c["first"]
        lines.append(f"  calibration: {c['num_distinct']} distinct; "
                     f"fx {f['fx']:.1f} fy {f['fy']:.1f} "
                     f"cx {f['cx']:.1f} cy {f['cy']:.1f}, {f['width']}x{f['height']}")
        det = c["cam_lidar_det"]
        lines.append(f"    virtuallidar_to_camera det {det['min']:.4f}..{det['max']:.4f}, "
                     f"max |R·Rᵀ - I| {c['cam_lidar_orthonormality_error_max']:.2g}; camera at "
                     f"({', '.join(f'{v:.2f}' for v in f['camera_center_lidar'])}) m in the "
                     "lidar frame")
        if c["world_lidar_det"] is not None:
            w = c["world_lidar_det"]
            lines.append(f"    virtuallidar_to_world det {w['min']:.4f}..{w['max']:.4f}")
        if c["P_K_max_abs_diff"] is not None:
            lines.append(f"    P vs cam_K: max |P[:, :3] - K| {c['P_K_max_abs_diff']:.3g} px")
        pc = s["pointclouds"]
        pts = pc["points"]
        if pts is not None:
            lines.append(
                f"  point clouds ({pc['num_read']} read): "
                f"{int(pts['min'])}..{int(pts['max'])} "
                f"points (median {int(pts['median'])}), intensity "
                + ("-" if pc["intensity_min"] is None else
                   f"{pc['intensity_min']:.3f}..{pc['intensity_max']:.3f}")
                + f" after scale {', '.join(f'{v:.6g}' for v in pc['intensity_scales'])}, "
                f"DATA {', '.join(pc['data_modes'])}, "
                f"{pc['non_finite_rows_dropped']} non-finite rows dropped"
                + (f", {pc['out_of_range_rows_dropped']} out-of-range rows dropped"
                   if pc.get("out_of_range_rows_dropped") else ""))
        if s["images"]["sizes"]:
            lines.append(f"  images: {', '.join(s['images']['sizes'])} (match the calibration)")
        m = s["map"]
        if m is None:
            lines.append("  map: none found (maps/<intersection>.json next to the side folder)")
        else:
            layers = ", ".join(f"{k} {v}" for k, v in m["layers"].items())
            els = ", ".join(f"{k} {v}" for k, v in m["elements"].items())
            lines.append(f"  map: {m['path']}: {layers} -> {els}")
            if "elements_in_grid" in m:
                lines.append("    in the default BEV grid: "
                             + ", ".join(f"{k} {v}" for k, v in m["elements_in_grid"].items()))
            for w in m["warnings"]:
                lines.append(f"    warning: {w}")
        for w in s["warnings"]:
            lines.append(f"  warning: {w}")
    for w in d["warnings"]:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from irujax.errors import ConfigError

    from irujax.io import pcd

    if args.sample < 0:
        raise ConfigError(f"must be >= 0, got {args.sample}", field="--sample")
    if args.max_points is not None and args.max_points < 1:
        raise ConfigError(f"must be >= 1, got {args.max_points}", field="--max-points")
    with pcd.point_limit(args.max_points):
        d = describe(args.data_dir, tolerance_ms=args.tolerance_ms, sample=args.sample,
                     read_all=args.all)
    print(json.dumps(d, indent=2) if args.json else format_text(d))
    return 0
