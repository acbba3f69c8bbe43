r"""Evaluate a predicted map against a ground-truth map (``irujax.metrics.evaluation``; the paper's
"Evaluation Metrics").

PRED and GT may each be any map irujax reads (recognised by content): GeoJSON (a file that
does not name its frame the irujax way: --pred-frame/--gt-frame), a MapTR results or GTs file
or HDMapNet submission, Lanelet2 OSM (--origin-latlon only for files that do not record their
origin) or a V2X-Seq map JSON. Both are
evaluated in the sensor (virtual-LiDAR) frame on the patch given by --patch:

  - sensor-frame maps (our exports) are used as they are;
  - world-frame maps (a V2X-Seq map JSON, a world-frame GeoJSON) are moved into the sensor
    frame with the pose of the roadside unit: --T-world-lidar FILE (a
    calib/virtuallidar_to_world/*.json, p_world = R p_lidar + t) or --sequence DIR (a dataset
    root or infrastructure-side folder whose frames all share one virtuallidar_to_world);
  - patch-centred MapTR / HDMapNet JSON without irujax frame members (frame "bev_patch") is
    taken as centred on the --patch centre;
  - two MapTR files with several samples are evaluated as a dataset, pairing samples by token.

Reported: semantic IoU and mIoU (pooled over samples); Chamfer distances CD_pred (one-way,
pred -> GT, the paper's CD), CD_label and CD with the 5 m cap; instance AP with the paper's TP
rule (bidirectional-mean CD < 1.0 m AND instance-mask IoU > 0.1, 10 recall levels) or, with
--mode hdmapnet_compat, exactly what HDMapNet's evaluate_json.py computes; MapTR Chamfer AP at
0.5/1.0/1.5 m; IoU per distance band (15-25 ... 55-65 m from the sensor). Rasters are 0.15 m/px
with 5-px OpenCV lines by default; always quote the thickness with the IoU.

examples:
  irujax eval out/map.geojson gt/map.geojson
  irujax eval out/map.geojson V2X-Seq-SPD/maps/yizhuang06.json \
      --T-world-lidar V2X-Seq-SPD/infrastructure-side/calib/virtuallidar_to_world/000000.json
  irujax eval out/map.geojson maps/yizhuang06.json --sequence V2X-Seq-SPD --out results.json
  irujax eval pred_maptr.json gt_maptr.json --mode hdmapnet_compat --sweep 2,4,6
"""

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def _floats(text: str, n: int | None, flag: str) -> list[float]:
    from irujax.errors import ConfigError

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"expected comma-separated numbers, got {text!r}", field=flag) from None
    if n is not None and len(vals) != n:
        raise ConfigError(f"expected {n} comma-separated numbers, got {text!r}", field=flag)
    return vals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "pred", metavar="PRED", help="predicted map (GeoJSON, MapTR JSON, OSM, V2X-Seq JSON)"
    )
    parser.add_argument("gt", metavar="GT", help="ground-truth map (same formats)")
    parser.add_argument(
        "--patch",
        metavar="CX,CY,W,H",
        default="40,0,60,60",
        help="evaluated rectangle of the sensor frame: centre and size in metres "
        "(default 40,0,60,60)",
    )
    parser.add_argument(
        "--resolution",
        type=float,
        default=0.15,
        metavar="M",
        help="metres per pixel (default 0.15; the patch must be whole pixels)",
    )
    parser.add_argument(
        "--thickness",
        type=int,
        default=5,
        metavar="PX",
        help="OpenCV line thickness in pixels (default 5, a 7-px band)",
    )
    parser.add_argument(
        "--mode",
        choices=("default", "hdmapnet_compat"),
        default="default",
        help="default: the adopted spec; hdmapnet_compat: HDMapNet's evaluate_json.py "
        "(shared id raster, greedy matching, ascending confidence, per-sample AP)",
    )
    parser.add_argument(
        "--cd-threshold",
        type=float,
        default=1.0,
        metavar="M",
        help="instance-CD threshold of the headline AP (default 1.0 m)",
    )
    parser.add_argument(
        "--iou-threshold",
        default=None,
        metavar="X",
        help="instance-mask IoU gate of the TP rule, or 'none' (default 0.1)",
    )
    parser.add_argument(
        "--one-way-cd",
        action="store_true",
        help="TP rule with the one-way (pred -> GT) instance CD instead of the bidirectional mean",
    )
    parser.add_argument(
        "--sweep",
        metavar="T1,T2,...",
        default="",
        help="extra AP thresholds in metres, reported with their mean (e.g. 0.5,1.0,1.5)",
    )
    parser.add_argument(
        "--maptr",
        metavar="T1,T2,...",
        default="0.5,1.0,1.5",
        help="MapTR Chamfer-AP thresholds, or 'none' (default 0.5,1.0,1.5)",
    )
    parser.add_argument(
        "--fill-polygons",
        action="store_true",
        help="rasterise crossings filled instead of as outlines",
    )
    pose = parser.add_mutually_exclusive_group()
    pose.add_argument(
        "--T-world-lidar",
        dest="T_world_lidar",
        metavar="FILE",
        help="virtuallidar_to_world calib JSON, for world-frame maps",
    )
    pose.add_argument(
        "--sequence",
        metavar="DIR",
        help="dataset root or infrastructure-side folder to take virtuallidar_to_world from",
    )
    parser.add_argument(
        "--ground-z",
        type=float,
        default=0.0,
        metavar="Z",
        help="ground height in the sensor frame for V2X-Seq maps (default 0; only "
        "matters for a tilted sensor)",
    )
    parser.add_argument(
        "--origin-latlon",
        metavar="LAT,LON",
        help="WGS84 origin of the sensor frame: for a lon/lat GeoJSON from another tool, or a "
        "Lanelet2 OSM map that does not record it (irujax's do)",
    )
    for which in ("pred", "gt"):
        parser.add_argument(
            f"--{which}-frame",
            choices=("virtual_lidar", "world", "wgs84"),
            default=None,
            help=f"what {which.upper()}'s GeoJSON coordinates are, for a file that does not "
            "say it the irujax way (sensor metres, SPD world metres, or lon/lat)",
        )
    parser.add_argument(
        "--out",
        metavar="FILE",
        help="write every number and its parameters as JSON (never over PRED, GT or another "
        "input; checked before the maps are read)",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out file")


def _pose(args: argparse.Namespace):
    """(T_world_lidar or None, a description of where it came from)."""
    import numpy as np

    from irujax.errors import DataFormatError, MissingDataError

    if args.T_world_lidar:
        from irujax.io import read_extrinsic

        return read_extrinsic(args.T_world_lidar).T, str(args.T_world_lidar)
    if args.sequence:
        from irujax.io import open_dataset

        sequences = open_dataset(args.sequence)
        poses = [(s.sequence_id, r.calibration.T_world_lidar) for s in sequences for r in s.records]
        if not poses:
            raise MissingDataError("no frames found", path=args.sequence, field="--sequence")
        if any(T is None for _, T in poses):
            raise MissingDataError(
                "this layout has no virtuallidar_to_world (DAIR-V2X-I?); pass --T-world-lidar",
                path=args.sequence,
                field="--sequence",
            )
        T0 = poses[0][1]
        if any(np.max(np.abs(T - T0)) > 1e-6 for _, T in poses):
            ids = sorted({sid for sid, _ in poses})
            raise DataFormatError(
                f"virtuallidar_to_world differs between frames (sequences {', '.join(ids)}); pass "
                "--T-world-lidar with the pose the map should be evaluated in",
                path=args.sequence,
                field="--sequence",
            )
        return np.asarray(T0), f"{args.sequence} ({len(poses)} frames)"
    return None, None


def _to_sensor_frame(vmap, path: str, center: tuple[float, float], has_pose: bool):
    import numpy as np

    from irujax.errors import DataFormatError
    from irujax.types import FRAME_LIDAR, FRAME_WORLD, VectorMap

    if vmap.frame == FRAME_LIDAR:
        return vmap
    if vmap.frame == "bev_patch":
        T = np.eye(4)
        T[:2, 3] = center
        return VectorMap(
            vmap.transformed(T, FRAME_LIDAR).elements, frame=FRAME_LIDAR, meta=dict(vmap.meta)
        )
    if vmap.frame == "wgs84":
        raise DataFormatError(
            "the map is taken as WGS84 lon/lat (a GeoJSON naming no frame is RFC 7946); if its "
            "coordinates are metres say which with --pred-frame/--gt-frame virtual_lidar|world, "
            "else pass --origin-latlon LAT,LON (the sensor's position; with --T-world-lidar or "
            "--sequence for its heading) to place it in the sensor frame",
            path=path,
            field="frame",
        )
    if vmap.frame == FRAME_WORLD and not has_pose:
        raise DataFormatError(
            "the map is in the world frame; pass --T-world-lidar FILE or --sequence DIR to move it "
            "into the sensor frame",
            path=path,
            field="frame",
        )
    raise DataFormatError(
        f"cannot evaluate a map in frame {vmap.frame!r}; expected the sensor frame "
        "(virtual_lidar), the world frame with a pose, or a patch-centred MapTR file",
        path=path,
        field="frame",
    )


def _read_pairs(args: argparse.Namespace, T, center):
    """[(token, pred VectorMap, gt VectorMap)] in the sensor frame."""
    from irujax.errors import DataFormatError
    from irujax.export import read_map, read_maptr_json, sniff_format

    origin = _floats(args.origin_latlon, 2, "--origin-latlon") if args.origin_latlon else None
    kinds = (sniff_format(args.pred), sniff_format(args.gt))
    if kinds == ("maptr", "maptr"):
        preds, gts = read_maptr_json(args.pred), read_maptr_json(args.gt)
        if len(preds) > 1 or len(gts) > 1:
            if set(preds) != set(gts):
                missing = sorted(set(gts) - set(preds))[:3] or sorted(set(preds) - set(gts))[:3]
                raise DataFormatError(
                    f"PRED and GT hold different samples (e.g. {', '.join(missing)})",
                    path=args.pred,
                    field="results",
                )
            return [
                (
                    tok,
                    _to_sensor_frame(preds[tok], args.pred, center, T is not None),
                    _to_sensor_frame(gts[tok], args.gt, center, T is not None),
                )
                for tok in sorted(gts)
            ]
    out = []
    for path, frame in ((args.pred, args.pred_frame), (args.gt, args.gt_frame)):
        kw = {"T_world_lidar": T, "origin_latlon": origin, "frame": frame}
        if sniff_format(path) == "v2x" and T is not None:
            from irujax.io import read_v2x_map

            vmap = read_v2x_map(path, T_world_lidar=T, ground_z=args.ground_z)
        else:
            vmap = read_map(path, **kw)
        out.append(_to_sensor_frame(vmap, path, center, T is not None))
    return [("", out[0], out[1])]


def _extent_notes(pairs, patch, names: tuple[str, str]) -> list[str]:
    """Notes on maps that miss the patch, or miss each other (different frames?)."""
    import numpy as np

    def bbox(vmap):
        pts = [e.xy for e in vmap.elements]
        if not pts:
            return None
        xy = np.concatenate(pts)
        return (*xy.min(0), *xy.max(0))

    def meets(a, b):
        return a[0] <= b[2] and b[0] <= a[2] and a[1] <= b[3] and b[1] <= a[3]

    hw, hh = patch.width / 2, patch.height / 2
    box = (patch.center_x - hw, patch.center_y - hh, patch.center_x + hw, patch.center_y + hh)
    notes = []
    for tok, *maps in pairs:
        boxes = [bbox(m) for m in maps]
        where = f" (sample {tok})" if tok else ""
        for name, b in zip(names, boxes, strict=True):
            if b is not None and not meets(b, box):
                notes.append(f"{name}{where} lies wholly outside the patch: x {b[0]:.1f}..{b[2]:.1f}"
                             f", y {b[1]:.1f}..{b[3]:.1f} m against x {box[0]:g}..{box[2]:g}, "
                             f"y {box[1]:g}..{box[3]:g} (--patch)")  # fmt: skip
        if None not in boxes and not meets(*boxes):
            notes.append(f"warning: PRED and GT{where} do not overlap at all (their bounding "
                         "boxes are disjoint): the scores are near zero because the maps are "
                         "in different frames? (--T-world-lidar / --sequence, --origin-latlon, "
                         "--pred-frame / --gt-frame)")  # fmt: skip
    for tok, *maps in pairs[:1]:
        for name, m in zip(names, maps, strict=True):
            for c in m.meta.get("absent_classes", ()):
                notes.append(f"{name}'s classes have no {c} (a MapTR file with MapTR's classes; "
                             "write it with --maptr-classes irujax): its scores mean nothing")
    return notes


def _fmt(v, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _table(result: dict) -> str:
    p = result["params"]
    patch = p["patch"]
    thr = f"{p['cd_threshold']}m"
    lines = [
        f"mode {result['mode']}: {result['num_samples']} sample(s), patch {patch['width']:g} x "
        f"{patch['height']:g} m at ({patch['center_x']:g}, {patch['center_y']:g}), "
        f"{p['resolution']:g} m/px, thickness {p['thickness']} px",
        f"TP rule: {result['tp_rule']}",
        "",
        f"{'class':<14}{'IoU':>7}{'CD_pred':>9}{'CD_label':>10}{'CD':>7}{f'AP@{thr}':>9}"
        f"{'TP/pred/GT':>13}",
    ]
    for name, row in result["per_class"].items():
        counts = f"{row.get('num_tp', '-')}/{row['num_pred']}/{row['num_gt']}"
        lines.append(
            f"{name:<14}{_fmt(row['iou']):>7}{_fmt(row['CD_pred']):>9}{_fmt(row['CD_label']):>10}"
            f"{_fmt(row['CD']):>7}{_fmt(row['AP']):>9}{counts:>13}"
        )
    m = result["mean"]
    lines.append(f"{'mean':<14}{_fmt(m['mIoU']):>7}{'':>26}{_fmt(m['mAP']):>9}")
    if len(m["mAP_by_threshold"]) > 1:
        sweep = ", ".join(f"{k} m {_fmt(v)}" for k, v in m["mAP_by_threshold"].items())
        lines.append(f"mAP by CD threshold: {sweep}")
    if "maptr" in result:
        mt = result["maptr"]
        per = ", ".join(
            f"{float(t)} m {_fmt(mt[f'{float(t)}']['mAP_over_classes_with_gt'])}"
            for t in mt["thresholds_m"]
        )
        lines.append(f"MapTR Chamfer mAP: {_fmt(mt['mAP'])} ({per})")
    bands = result["distance_bands"]
    lines.append("")
    lines.append(f"{'range (m)':<14}" + "".join(f"{k:>8}" for k in bands))
    lines.append(f"{'mIoU':<14}" + "".join(f"{_fmt(b['mIoU']):>8}" for b in bands.values()))
    return "\n".join(lines)


def _check_out(out: Path, args: argparse.Namespace) -> None:
    """Refuses an ``--out`` that would overwrite an input, or that cannot be written, before
    any map is read (``irujax eval PRED GT --out PRED --force`` used to replace PRED)."""
    import os

    from irujax import atomic
    from irujax.errors import OutputExistsError

    inputs = [p for p in (args.pred, args.gt, args.T_world_lidar) if p]
    roots = [args.sequence] if args.sequence else []
    atomic.check_outside_inputs(out, inputs=inputs, roots=roots)
    if os.path.lexists(out):
        if not os.path.isfile(out):
            raise OutputExistsError("exists and is not a regular file; refusing to replace it",
                                    path=out, field="--out")  # fmt: skip
        if not args.force:
            raise OutputExistsError("exists; pass --force to replace it", path=out,
                                    field="--out")  # fmt: skip
    atomic.check_writable(out)


def run(args: argparse.Namespace) -> int:
    from irujax.metrics import evaluation as metrics
    from irujax.metrics.rasterize import Patch, canvas_shape
    from irujax import atomic
    from irujax.errors import ConfigError

    cx, cy, w, h = _floats(args.patch, 4, "--patch")
    try:
        patch = Patch(cx, cy, w, h)
        canvas_shape(patch, args.resolution)  # whole pixels, and a bounded canvas
    except ValueError as e:
        raise ConfigError(str(e), field="--patch") from None
    if args.mode == "hdmapnet_compat" and (args.one_way_cd or args.iou_threshold is not None):
        raise ConfigError(
            "HDMapNet's code has no IoU gate and uses the bidirectional CD; drop "
            "--iou-threshold / --one-way-cd or use --mode default",
            field="--mode",
        )
    iou_text = "0.1" if args.iou_threshold is None else args.iou_threshold
    iou = None if iou_text.strip().lower() == "none" else _floats(iou_text, 1, "--iou-threshold")[0]
    maptr = (
        () if args.maptr.strip().lower() == "none" else tuple(_floats(args.maptr, None, "--maptr"))
    )
    try:
        params = metrics.MetricParams(
            patch=patch,
            resolution=args.resolution,
            thickness=args.thickness,
            fill_polygons=args.fill_polygons,
            cd_threshold=args.cd_threshold,
            iou_threshold=iou,
            instance_cd="one_way" if args.one_way_cd else "bidirectional",
            sweep_thresholds=tuple(_floats(args.sweep, None, "--sweep")),
            mode=args.mode,
            maptr_thresholds=maptr,
        )
    except ValueError as e:
        raise ConfigError(str(e), field="options") from None
    out = Path(args.out) if args.out else None
    if out is not None:
        _check_out(out, args)

    T, pose_source = _pose(args)
    pairs = _read_pairs(args, T, (patch.center_x, patch.center_y))
    log.info("evaluating %d sample(s)", len(pairs))
    result = metrics.evaluate([p for _, p, _ in pairs], [g for _, _, g in pairs], params=params)
    notes = list(dict.fromkeys(w for _, p, g in pairs for m in (p, g)
                               for w in m.meta.get("warnings", ())))  # fmt: skip
    notes += _extent_notes(pairs, patch, ("PRED", "GT"))
    result = {
        "inputs": {
            "pred": str(args.pred),
            "gt": str(args.gt),
            "T_world_lidar": pose_source,
            "samples": [tok for tok, _, _ in pairs],
            "notes": notes,
        },
        **result,
    }
    print(_table(result))
    for n in notes:  # what the readers skipped or found odd, one line each
        print(f"note: {n}")
    if out is not None:
        atomic.write_json(out, result)
        print(f"wrote {out}")
    return 0
