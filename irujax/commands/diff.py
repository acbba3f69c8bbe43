"""Element-level changes between two maps of one intersection: added, removed, moved, repainted.

OLD_MAP and NEW_MAP may each be any map irujax reads (recognised by content): our GeoJSON,
MapTR / HDMapNet vector JSON, Lanelet2 OSM (with --origin-latlon) or a V2X-Seq map JSON (with
--T-world-lidar, to move it into the sensor frame). Both are compared in the sensor frame on
the patch given by --patch, with the instance distance of the metrics: the
bidirectional mean Chamfer distance of the elements' pixel clouds (1-px lines, so that it
reads in metres of displacement) and the IoU of their 5-px masks.

  moved          same class, matched (closer than --match-radius-m, or overlapping with a
                 mask IoU > 0.1), but the distance is >= --threshold-m (moved or reshaped)
  changed_class  an unmatched element overlapping an unmatched element of another class in
                 the other map (more than half of the smaller one): repainted as that class
  removed/added  unmatched elements of the old / new map
  unobserved     a difference where the map lacking the marking did not see the place well
                 enough to tell (candidate: what it would be)

Every difference is weighed by what both maps saw there: the coverage.npz irujax writes beside
each map.geojson (ground samples per 0.5 m cell; --old-coverage / --new-coverage name other
files). Where the map that lacks a marking has fewer than half the ground samples of the map
that has it (or fewer than 8 per cell), the difference is unobserved; each change gets a
confidence in [0, 1], and only changes with confidence >= --min-confidence (0.8) are
confident. The LiDAR's paint testifies too (coverage.npz's paint returns, whatever a network
labelled): a marking whose paint the other map still sees is a network's miss, not a change;
a class change needs different paint under the new marking; a marking found off the paint
where the LiDAR looked is unconfirmed. A map without a coverage file is taken as having
observed the whole patch.

With --out DIR: DIR/changes.json (every change with its kind, class(es), element ids and
distance; the parameters) and DIR/changes.png (old and new side by side, changes highlighted).
DIR is checked before the maps are read: it may not be or hold OLD_MAP, NEW_MAP or the
--T-world-lidar file, and --force replaces only a directory irujax wrote (.irujax-output).

examples:
  irujax diff maps/2026-06/yizhuang06_0007/map.geojson maps/2026-07/yizhuang06_0007/map.geojson
  irujax diff old.geojson new.geojson --out diff/ --threshold-m 0.3
  irujax diff V2X-Seq-SPD/maps/yizhuang06.json out/map.geojson \\
      --T-world-lidar V2X-Seq-SPD/infrastructure-side/calib/virtuallidar_to_world/000000.json
"""

import argparse
import contextlib
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("old", type=Path, metavar="OLD_MAP", help="the earlier map")
    p.add_argument("new", type=Path, metavar="NEW_MAP", help="the later map")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write changes.json and changes.png here")  # fmt: skip
    p.add_argument("--threshold-m", type=float, default=0.5,
                   help="a matched element moved by at least this much has moved (default 0.5)")
    p.add_argument("--match-radius-m", type=float, default=2.0,
                   help="same-class elements farther apart are removed + added, not moved "
                        "(default 2.0)")  # fmt: skip
    p.add_argument("--patch", default="40,0,60,60", metavar="CX,CY,W,H",
                   help="compared rectangle of the sensor frame: centre and size in metres "
                        "(default 40,0,60,60)")  # fmt: skip
    p.add_argument("--resolution", type=float, default=0.15, metavar="M",
                   help="metres per pixel (default 0.15)")  # fmt: skip
    p.add_argument("--T-world-lidar", dest="T_world_lidar", type=Path, default=None,
                   metavar="FILE", help="virtuallidar_to_world calib JSON, for world-frame maps")
    p.add_argument("--origin-latlon", default=None, metavar="LAT,LON",
                   help="origin a Lanelet2 OSM map was written with")  # fmt: skip
    p.add_argument("--old-coverage", type=Path, default=None, metavar="FILE",
                   help="the old map's evidence (default: coverage.npz beside OLD_MAP, if any)")
    p.add_argument("--new-coverage", type=Path, default=None, metavar="FILE",
                   help="the new map's evidence (default: coverage.npz beside NEW_MAP, if any)")
    p.add_argument("--min-confidence", type=float, default=0.8, metavar="C",
                   help="a change at least this confident is confident (default 0.8)")
    p.add_argument("--no-picture", action="store_true", help="skip changes.png")
    p.add_argument("--force", action="store_true", help="replace an existing --out directory")


def _floats(text: str, n: int, flag: str) -> list[float]:
    from irujax.errors import ConfigError

    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"expected {n} comma-separated numbers, got {text!r}",
                          field=flag) from None
    if len(vals) != n:
        raise ConfigError(f"expected {n} comma-separated numbers, got {text!r}", field=flag)
    return vals


def read_sensor_map(path: Path, *, T_world_lidar=None, origin_latlon=None,
                    center: tuple[float, float] = (40.0, 0.0)):  # fmt: skip
    """Any map irujax reads, in the sensor frame (or a one-line error saying what is missing)."""
    import numpy as np

    from irujax.errors import DataFormatError
    from irujax.export import read_map
    from irujax.types import FRAME_LIDAR, FRAME_WORLD, VectorMap

    vmap = read_map(path, T_world_lidar=T_world_lidar, origin_latlon=origin_latlon)
    if vmap.frame == FRAME_LIDAR:
        return vmap
    if vmap.frame == "bev_patch":  # patch-centred MapTR JSON without irujax's frame members
        T = np.eye(4)
        T[:2, 3] = center
        return VectorMap(vmap.transformed(T, FRAME_LIDAR).elements, frame=FRAME_LIDAR,
                         meta=dict(vmap.meta))  # fmt: skip
    if vmap.frame == FRAME_WORLD:
        raise DataFormatError("the map is in the world frame; pass --T-world-lidar FILE to move "
                              "it into the sensor frame", path=path, field="frame")  # fmt: skip
    raise DataFormatError(f"cannot compare a map in frame {vmap.frame!r}; expected the sensor "
                          "frame (virtual_lidar)", path=path, field="frame")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from irujax.metrics.rasterize import Patch, canvas_shape
    from irujax import atomic, changes
    from irujax.errors import ConfigError

    cx, cy, w, h = _floats(args.patch, 4, "--patch")
    try:
        canvas_shape(Patch(cx, cy, w, h), args.resolution)  # whole pixels, a bounded canvas
    except ValueError as e:
        raise ConfigError(str(e), field="--patch") from None
    try:
        params = changes.DiffParams(threshold_m=args.threshold_m,
                                    match_radius_m=args.match_radius_m,
                                    patch=Patch(cx, cy, w, h), resolution=args.resolution,
                                    min_confidence=args.min_confidence,
                                    min_observed=min(0.5, args.min_confidence))  # fmt: skip
    except ValueError as e:
        raise ConfigError(str(e), field="options") from None
    origin = _floats(args.origin_latlon, 2, "--origin-latlon") if args.origin_latlon else None
    from irujax import evidence

    cov_paths = []
    for given, map_path, flag in ((args.old_coverage, args.old, "--old-coverage"),
                                  (args.new_coverage, args.new, "--new-coverage")):
        if given is not None and not given.is_file():
            from irujax.errors import MissingDataError

            raise MissingDataError("no such file", path=given, field=flag)
        beside = evidence.beside(map_path)
        cov_paths.append(given if given is not None else beside if beside.is_file() else None)
    if args.out is not None:
        inputs = [p for p in (args.old, args.new, args.T_world_lidar, *cov_paths)
                  if p is not None]  # fmt: skip
        atomic.check_outside_inputs(args.out, inputs=inputs)
    # the output directory is made (or refused) before the work, not after it
    with (atomic.output_directory(args.out, force=args.force, marker=True)
          if args.out is not None else contextlib.nullcontext()) as tmp:  # fmt: skip
        T = None
        if args.T_world_lidar is not None:
            from irujax.io import read_extrinsic

            T = read_extrinsic(args.T_world_lidar).T
        old, new = (read_sensor_map(p, T_world_lidar=T, origin_latlon=origin, center=(cx, cy))
                    for p in (args.old, args.new))  # fmt: skip
        old_cov, new_cov = (None if p is None else evidence.read_coverage(p) for p in cov_paths)
        diff = changes.diff_maps(old, new, params=params, old_coverage=old_cov,
                                 new_coverage=new_cov)  # fmt: skip
        if not args.quiet:
            print(changes.format_diff(diff))
            for m in (old, new):  # what the readers skipped or found odd, one line each
                for n in m.meta.get("warnings", ()):
                    print(f"note: {n}")
        if tmp is not None:
            changes.write_diff(tmp, old, new, diff, old_path=args.old.absolute(),
                               new_path=args.new.absolute(), picture=not args.no_picture,
                               title=f"{args.old.name} -> {args.new.name}")  # fmt: skip
    if args.out is not None and not args.quiet:
        print(f"wrote {args.out}")
    return 0
