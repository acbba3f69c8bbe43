"""Check a sequence's LiDAR-camera extrinsic against the paint both sensors see.

LiDAR ground returns much brighter than the asphalt of their range ring are paint; projected
with the stored virtuallidar_to_camera they should land on the pixels the camera network
calls paint. The check scores small rotations of the extrinsic (yaw about the LiDAR's
vertical axis, pitch, roll; within --range-deg), then small translations (within --range-m)
by how much more camera paint probability the LiDAR's paint points find than its asphalt
points, and reports the best. It warns when that rotation is larger than --threshold-deg or
that translation larger than --threshold-m and agrees clearly better than the stored
calibration (a camera that moved after wind, maintenance or work on its pole), and says
"inconclusive" when too few LiDAR paint points are in view or the camera finds no more paint
under them than under the asphalt.

The rotation R and translation t it prints correct the stored extrinsic as T_cam_lidar @ D,
D = [R | t] (R rotates the LiDAR frame: yaw about z, then pitch about y, then roll about x;
t then moves it, in metres along the LiDAR's axes). For far paint a small translation looks
like a small rotation, so the rotation is searched first and the translation is what the near
paint still asks for; --range-m 0 searches rotations only. With --out FILE the result
(angles, translation, scores, the corrected 4x4 matrix, the agreement before and after) is
written as JSON. The camera network must find the paint for the check to mean anything: a network
that sees no paint gives no evidence and the check says so.

examples:
  irujax check-calib sim/yizhuang-a
  irujax check-calib data/V2X-Seq-SPD --sequence 0007 --frames 10 --out calib_check.json
"""

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", type=Path, help="dataset root or infrastructure-side folder")
    p.add_argument("--sequence", default=None, help="check this sequence (default: each)")
    p.add_argument("--frames", type=int, default=6, help="paired frames used (default 6)")
    p.add_argument("--camera-model", default="default",
                   help="camera checkpoint directory, or 'default' (shipped)")  # fmt: skip
    p.add_argument("--range-deg", type=float, default=2.0,
                   help="largest rotation searched per angle, degrees (default 2)")  # fmt: skip
    p.add_argument("--threshold-deg", type=float, default=0.3,
                   help="warn when the best rotation is larger (default 0.3)")  # fmt: skip
    p.add_argument("--range-m", type=float, default=0.3,
                   help="largest translation searched per axis, metres (default 0.3; 0: "
                        "rotations only)")  # fmt: skip
    p.add_argument("--threshold-m", type=float, default=0.1,
                   help="warn when the best translation is longer (default 0.1)")  # fmt: skip
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="write the result as JSON")  # fmt: skip
    p.add_argument("--device", choices=("cpu", "gpu"), default=None,
                   help="JAX device (default: JAX's default)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing --out file")


def run(args: argparse.Namespace) -> int:
    from irujax import agreement, atomic, calibcheck, mapping
    from irujax.commands.map import open_sequences, setup_runtime
    from irujax.errors import ConfigError, IrujaxError, OutputExistsError
    from irujax.pipeline import PipelineConfig

    if args.frames < 1:
        raise ConfigError(f"must be >= 1, got {args.frames}", field="--frames")
    try:
        params = calibcheck.CheckParams(range_deg=args.range_deg, threshold_deg=args.threshold_deg,
                                        range_m=args.range_m, threshold_m=args.threshold_m)
    except ValueError as e:
        raise ConfigError(str(e), field="--range-deg/--threshold-deg/--range-m/--threshold-m"
                          ) from None
    if args.out is not None:
        if args.out.exists() and not args.force:
            raise OutputExistsError("exists (use --force to replace it)", path=args.out,
                                    field="--out")  # fmt: skip
        if args.out.is_dir():
            raise OutputExistsError("is a directory, not a file", path=args.out, field="--out")
        atomic.check_writable(args.out)
    _, seqs = open_sequences(args.data_dir, args.sequence, 50.0, "drop")
    cfg = PipelineConfig()
    setup_runtime(args.device)
    camera = mapping.load_network(args.camera_model, "camera")
    results = []
    for seq in seqs:
        ev, used = calibcheck.sequence_evidence(seq.records, cfg, camera, frames=args.frames)
        name = "_".join(x for x in (seq.intersection, seq.sequence_id) if x) or "-"
        if ev is None:
            raise IrujaxError("no paired frame with ground points could be read",
                              path=seq.side_root, field="frames")  # fmt: skip
        res = calibcheck.search(ev, params)
        entry = {"sequence_id": seq.sequence_id, "intersection": seq.intersection,
                 "frames": used, **calibcheck.result_dict(res, seq.records[0].calibration, ev)}
        results.append(entry)
        if not res.conclusive:
            log.warning("%s: inconclusive: %d LiDAR paint points in view (ground returns %g x "
                        "brighter than their range ring's median), best score %.4f; the "
                        "calibration cannot be checked on this data", name, res.paint_visible,
                        agreement.PAINT_CONTRAST, res.score_best)  # fmt: skip
        elif res.warn:
            y, p, r = res.best_deg
            tx, ty, tz = res.best_m
            log.warning("%s: the stored virtuallidar_to_camera looks off: rotating it by yaw "
                        "%+.2f, pitch %+.2f, roll %+.2f deg and moving it by (%+.2f, %+.2f, "
                        "%+.2f) m raises the paint agreement from %.3f to %.3f", name, y, p, r,
                        tx, ty, tz, res.score_stored, res.score_best)  # fmt: skip
        if not args.quiet:
            y, p, r = res.best_deg
            tx, ty, tz = res.best_m
            verdict = ("WARNING: off" if res.warn else "ok") if res.conclusive else "inconclusive"
            print(f"{name}: {verdict}; best rotation yaw {y:+.3f}, pitch {p:+.3f}, roll "
                  f"{r:+.3f} deg ({res.offset_deg:.3f} deg), translation ({tx:+.3f}, {ty:+.3f}, "
                  f"{tz:+.3f}) m ({res.offset_m:.3f} m); score {res.score_stored:.4f} "
                  f"stored, {res.score_best:.4f} best; {res.paint_points} paint and "
                  f"{res.asphalt_points} asphalt points over {used} frames, "
                  f"{res.paint_visible} paint points in view")  # fmt: skip
    if args.out is not None:
        atomic.write_json(args.out, {"params": {"range_deg": params.range_deg,
                                                "threshold_deg": params.threshold_deg,
                                                "range_m": params.range_m,
                                                "threshold_m": params.threshold_m},
                                     "sequences": results})  # fmt: skip
    return 0
