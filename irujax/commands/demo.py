"""Simulate, map and evaluate one small intersection, offline, with the shipped networks.

Writes into --out (default ./irujax-demo/):
  data/   the simulated roadside sequence in the V2X-Seq-SPD layout, with its ground truth
  map/    the fused vector map (GeoJSON, MapTR JSON, V2X-Seq JSON, Lanelet2 OSM), bev.png
          (intensity image with the map, ground truth beside it), camera.png (the map
          projected into the camera), evaluation.json (IoU, Chamfer, AP vs ground truth),
          config.json, summary.json and view.html (one offline page to inspect the map on
          its BEV intensity image, the ground truth as a second layer: irujax view)

It needs no network and no data: everything comes from irujax's simulator and the
checkpoints shipped with it. About a minute on a 2-core CPU.

examples:
  irujax demo
  irujax demo --out /tmp/demo --scene t-junction-3lane --frames 30 --force
"""

import argparse
from pathlib import Path

DEFAULT_SCENE = "cross-2lane-quiet"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("irujax-demo"),
                   help="output directory (default ./irujax-demo)")  # fmt: skip
    p.add_argument("--scene", default=DEFAULT_SCENE,
                   help=f"benchmark scene to simulate (default {DEFAULT_SCENE}; irujax simulate --list)")  # fmt: skip
    p.add_argument("--frames", type=int, default=20, help="frames to simulate and map (default 20)")
    p.add_argument("--image-size", default="1920x1080", metavar="WxH",
                   help="camera image size (default 1920x1080, DAIR's)")  # fmt: skip
    p.add_argument("--origin", default="39.7916,116.4983", metavar="LAT,LON",
                   help="WGS84 origin of the sensor frame for the lon/lat exports "
                        "(default: Beijing Yizhuang)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing output directory")


def run(args: argparse.Namespace) -> int:
    import time

    from tqdm import tqdm

    from irujax import atomic, io, mapping, runtime
    from irujax.commands.map import parse_origin
    from irujax.commands.simulate import parse_image_size
    from irujax.errors import ConfigError
    from irujax.pipeline import PipelineConfig
    from irujax.sim import scene_by_name
    from irujax.sim.sequence import simulate_sequence
    from irujax.sim.suite import BENCHMARK

    if args.scene not in BENCHMARK:
        raise ConfigError(f"unknown scene {args.scene!r}; see irujax simulate --list", field="--scene")
    if not 1 <= args.frames <= 1000:
        raise ConfigError(f"expected 1..1000 frames, got {args.frames}", field="--frames")
    size = parse_image_size(args.image_size)
    origin = parse_origin(args.origin)
    say = (lambda *a: None) if args.quiet else print
    t0 = time.perf_counter()
    with atomic.output_directory(args.out, force=args.force, marker=True) as tmp:
        runtime.enable_compilation_cache()
        b = BENCHMARK[args.scene]
        scene = scene_by_name(args.scene, frames=args.frames, image_size=size)
        data = tmp / "data"
        with tqdm(total=args.frames, desc=f"simulate {b.name}", unit="frame",
                  disable=args.quiet, leave=False) as bar:  # fmt: skip
            sim = simulate_sequence(data, scene, on_frame=lambda i: bar.update(1))
        t_sim = time.perf_counter() - t0
        (seq,) = io.open_dataset(data)
        cfg = PipelineConfig()
        nets = mapping.load_networks(cfg)
        t1 = time.perf_counter()
        with tqdm(total=len(seq), desc="map", unit="frame", disable=args.quiet, leave=False) as bar:
            smap = mapping.map_sequence(seq, cfg, nets, on_frames=bar.update)
        summ = mapping.write_outputs(tmp / "map", smap, origin_latlon=origin)
        t_map = time.perf_counter() - t1
    out = args.out.absolute()
    say(f"irujax demo: simulated {b.name} ({b.description}), {args.frames} frames at "
        f"{size[0]}x{size[1]}, in {t_sim:.0f} s -> {out / 'data'}")
    say(f"  ground truth: {sim['gt_counts']}")
    say(f"mapped it with the shipped camera + BEV networks (fusion) in {t_map:.0f} s "
        f"(compilation included) -> {out / 'map'}")
    say(mapping.format_summary(summ))
    say(f"pictures: {out / 'map' / 'bev.png'} (map on the BEV intensity image, ground truth "
        f"beside it), {out / 'map' / 'camera.png'} (map projected into the camera)")
    say(f"inspect it in a browser (offline): {out / 'map' / 'view.html'}")
    say(f"done in {time.perf_counter() - t0:.0f} s")
    return 0
