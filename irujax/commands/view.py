"""One self-contained HTML file to inspect a map, offline: the map on its BEV intensity image.

OUT is a map directory written by irujax map (map.geojson; summary.json, config.json,
bev_intensity.png and camera.png when present). The page holds its script, style and
pictures inline and loads nothing from the network: the elements by class in the paper's
colours with a toggle per class, hover and click for an element's id, class, confidence,
frames seen, length or area and source branch, distance rings (15 ... 65 m), pan and zoom,
the camera picture with the map projected beside it, a legend and the summary's numbers.

--gt MAP and --diff OLD add the ground truth and an older map of the intersection (any map
irujax reads, as irujax diff takes them) as further layers, with the element-level changes
of irujax diff highlighted: relative to the ground truth, "removed" elements are missed and
"added" ones are not in the ground truth. irujax map and irujax demo write OUT/view.html
(with the sequence's ground truth, if it has one) by default.

examples:
  irujax view maps/0007 --html maps/0007/view-gt.html --gt V2X-Seq-SPD/maps/yizhuang06.json \\
      --T-world-lidar V2X-Seq-SPD/infrastructure-side/calib/virtuallidar_to_world/000000.json
  irujax view maps/2026-07/0007 --diff maps/2026-06/0007/map.geojson --html changes.html
"""

import argparse
import os
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("map_dir", type=Path, metavar="OUT", help="a map directory (irujax map --out)")
    p.add_argument("--html", type=Path, required=True, metavar="FILE",
                   help="the HTML file to write")  # fmt: skip
    p.add_argument("--gt", type=Path, default=None, metavar="MAP",
                   help="ground-truth map to show and compare against")  # fmt: skip
    p.add_argument("--diff", type=Path, default=None, metavar="OLD",
                   help="an older map of the intersection to show and compare against")
    p.add_argument("--T-world-lidar", dest="T_world_lidar", type=Path, default=None,
                   metavar="FILE", help="virtuallidar_to_world calib JSON, for world-frame maps")
    p.add_argument("--origin-latlon", default=None, metavar="LAT,LON",
                   help="origin a Lanelet2 OSM --gt / --diff map was written with")  # fmt: skip
    p.add_argument("--title", default=None, help="the page's title")
    p.add_argument("--force", action="store_true", help="replace an existing --html file")


def check_html_out(out: Path, inputs: list[Path], force: bool) -> None:
    """Refuses an --html that is an input or a folder, or exists without --force, before any
    map is read.

    Raises:
      OutputExistsError: naming --html.
    """
    from irujax import atomic
    from irujax.errors import OutputExistsError

    atomic.check_outside_inputs(out, inputs=inputs, field="--html")
    if os.path.lexists(out):
        if not os.path.isfile(out):
            raise OutputExistsError("exists and is not a regular file; refusing to replace it",
                                    path=out, field="--html")  # fmt: skip
        if not force:
            raise OutputExistsError("exists; pass --force to replace it", path=out,
                                    field="--html")  # fmt: skip
    atomic.check_writable(out, field="--html")


def run(args: argparse.Namespace) -> int:
    from irujax import view
    from irujax.commands.diff import _floats, read_sensor_map
    from irujax.errors import MissingDataError

    if not args.map_dir.is_dir():
        raise MissingDataError("no such map directory", path=args.map_dir, field="OUT")
    inputs = [args.map_dir / "map.geojson", args.map_dir / "summary.json",
              args.map_dir / "config.json", args.map_dir / view.BEV_INTENSITY_PNG,
              args.map_dir / "camera.png"]  # fmt: skip
    inputs += [p for p in (args.gt, args.diff, args.T_world_lidar) if p is not None]
    check_html_out(args.html, inputs, args.force)
    origin = _floats(args.origin_latlon, 2, "--origin-latlon") if args.origin_latlon else None
    T = None
    if args.T_world_lidar is not None:
        from irujax.io import read_extrinsic

        T = read_extrinsic(args.T_world_lidar).T
    from irujax import evidence

    refs = []
    for kind, path in (("gt", args.gt), ("old", args.diff)):
        if path is not None:
            vmap = read_sensor_map(path, T_world_lidar=T, origin_latlon=origin)
            coverage = None
            if kind == "old" and (path.parent / evidence.COVERAGE_NAME).is_file():
                # an older irujax map: what it observed, so that absence needs evidence
                coverage = evidence.read_coverage(path.parent / evidence.COVERAGE_NAME)
            refs.append(view.Reference(kind, vmap, name=path.name, coverage=coverage))
    view.write_view(args.html, args.map_dir, refs, title=args.title)
    if not args.quiet:
        print(f"wrote {args.html}")
    return 0
