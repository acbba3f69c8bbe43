"""Write synthetic roadside sequences (camera JPEG + LiDAR PCD + calibration) in the SPD layout.

A simulated intersection (4-way cross or T, straight or skewed, 1-4 lanes per approach) seen by
a pole-mounted DAIR-like camera + 300-line LiDAR, with moving and queued traffic, written as a
V2X-Seq-SPD infrastructure side plus the ground-truth map (V2X-Seq JSON in the world frame,
GeoJSON in the sensor frame) and per-pixel label images (label/camera_seg/{frame_id}.png).

examples:
  irujax simulate --list
  irujax simulate --out data/bench01 --scene cross-wide-4lane --frames 100 --report
  irujax simulate --out /tmp/tiny --seed 7 --frames 5 --image-size 640x360
  irujax simulate --out /tmp/wide --seed 7 --randomize --frames 5 --image-size 640x360

--randomize draws the scene from the wide domain-randomization distribution the training
data uses (rig, junction shape, markings, rendering, LiDAR; ranges in docs/simulator.md);
without it a seed gives the default DAIR-like scene, as the benchmark scenes are.

--change KIND writes a known change instead of one sequence: OUT/before/ and OUT/after/ (two
datasets of the same intersection, rig and traffic model; the after traffic redrawn, as on
another day) and OUT/change.json, the ground truth of the change (its kind, the map change it
makes, one sentence, the changed marking's points and ids before and after):

  repaint           a crossing burnt off, a stop line painted across its entry half
                    (changed_class)
  remove-crossing   a crossing burnt off (removed)
  move-stop-line    a stop line moved 1.5 m back, away from the junction (moved)
  add-lane          the widest entry lane split by a new solid divider (added)

  irujax simulate --out /tmp/chg --seed 7 --change move-stop-line --frames 10 --image-size 480x270
  irujax map /tmp/chg/before --out /tmp/chg-maps/before; irujax map /tmp/chg/after --out /tmp/chg-maps/after
  irujax diff /tmp/chg-maps/before/map.geojson /tmp/chg-maps/after/map.geojson
"""

import argparse
import time

from irujax.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--list", action="store_true", help="list the benchmark scenes and exit")
    parser.add_argument("--out", metavar="DIR", help="output dataset root (built atomically)")
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--scene", metavar="NAME", help="a benchmark scene (see --list)")
    g.add_argument("--seed", type=int, metavar="N", help="any non-negative seed")
    parser.add_argument("--frames", type=int, default=100, help="frames at 10 Hz (default 100)")
    parser.add_argument("--image-size", default="1920x1080", metavar="WxH",
                        help="camera image size (default 1920x1080, DAIR's)")
    parser.add_argument("--report", action="store_true",
                        help="write report.json/report.txt: density per distance band, paint contrast, "
                             "occlusion")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    parser.add_argument("--lidar-jitter", action="store_true",
                        help="per-frame angular jitter of the LiDAR beams (non-repeating pattern)")
    parser.add_argument("--busy", type=float, metavar="X", help="traffic density in [0, 1] (default: random)")
    parser.add_argument("--change", default=None, metavar="KIND",
                        help="write before/ and after/ versions with this change and change.json: "
                             "repaint, remove-crossing, move-stop-line or add-lane")
    parser.add_argument("--randomize", action="store_true",
                        help="draw the scene from the wide domain-randomization distribution (with "
                             "--seed; see docs/simulator.md)")


def parse_image_size(text: str) -> tuple[int, int]:
    """``"WxH"`` -> (width, height), validated (``ConfigError`` naming ``--image-size``)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ConfigError(f"expected WIDTHxHEIGHT such as 1920x1080, got {text!r}", field="--image-size") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ConfigError(f"width and height must be in [16, 8192], got {w}x{h}", field="--image-size")
    return w, h


def run(args: argparse.Namespace) -> int:
    from irujax.sim.suite import BENCHMARK, TRAINING_SEED_BASE

    if args.list:
        print(f"{'name':<22} {'seed':>9}  {'kind':<5} {'angle':>5} {'lanes':>5} {'busy':>4}  description")
        for b in BENCHMARK.values():
            lp = b.params.layout
            print(f"{b.name:<22} {b.seed:>9}  {lp.kind:<5} {lp.crossing_angle_deg:>5.0f} {lp.through_lanes:>5} "
                  f"{b.params.busy:>4.1f}  {b.description}")
        print(f"training scenes use seeds >= {TRAINING_SEED_BASE} (irujax.sim.suite.training_seed)")
        return 0
    if not args.out:
        raise ConfigError("required (or use --list)", field="--out")
    if args.scene is None and args.seed is None:
        raise ConfigError("give --scene NAME or --seed N", field="--scene")
    if args.frames < 1 or args.frames > 100_000:
        raise ConfigError(f"must be in [1, 100000], got {args.frames}", field="--frames")
    if args.busy is not None and not 0.0 <= args.busy <= 1.0:
        raise ConfigError(f"must be in [0, 1], got {args.busy}", field="--busy")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"must be >= 0, got {args.seed}", field="--seed")
    if args.randomize and args.scene is not None:
        raise ConfigError("benchmark scenes are fixed; use --randomize with --seed",
                          field="--randomize")
    size = parse_image_size(args.image_size)
    from irujax.sim.edits import CHANGES

    if args.change is not None and args.change not in CHANGES:
        raise ConfigError(f"unknown change {args.change!r}; one of {', '.join(CHANGES)}",
                          field="--change")
    if args.change is not None and args.report:
        raise ConfigError("not with --change", field="--report")

    import dataclasses

    from tqdm import tqdm

    from irujax import atomic, runtime
    from irujax.sim.scene import SceneParams, make_scene
    from irujax.sim.sequence import report_text, simulate_sequence

    runtime.enable_compilation_cache()
    if args.scene is not None:
        if args.scene not in BENCHMARK:
            raise ConfigError(f"unknown scene {args.scene!r}; see irujax simulate --list", field="--scene")
        b = BENCHMARK[args.scene]
        params, seed, name, loc = b.params, b.seed, b.name, b.intersection
    else:
        params, seed, name, loc = SceneParams(randomize=args.randomize), args.seed, None, None
    if args.lidar_jitter:
        params = dataclasses.replace(params, lidar_jitter=True)
    if args.busy is not None:
        params = dataclasses.replace(params, busy=args.busy)
    t0 = time.perf_counter()
    if args.change is not None:
        return _write_change(args, seed, size, params, name, loc, t0)
    with atomic.output_directory(args.out, force=args.force, marker=True) as tmp:
        scene = make_scene(seed, frames=args.frames, image_size=size, params=params, name=name, intersection=loc)
        with tqdm(total=args.frames, desc=f"simulate {scene.name}", unit="frame") as bar:
            summary = simulate_sequence(tmp, scene, report=args.report, on_frame=lambda i: bar.update(1))
    dt = time.perf_counter() - t0
    print(f"wrote {args.frames} frames of {scene.name} ({scene.layout.kind}, intersection_loc "
          f"{scene.intersection}) to {args.out} in {dt:.1f} s")
    print(f"ground truth: {summary['gt_counts']}")
    if args.report:
        print(report_text(summary["report"]), end="")
    return 0


def _write_change(args, seed: int, size, params, name, loc, t0: float) -> int:
    """``--change``: OUT/before/, OUT/after/ and OUT/change.json."""
    import numpy as np
    from tqdm import tqdm

    from irujax import atomic
    from irujax.sim import edits
    from irujax.sim.scene import make_scene
    from irujax.sim.sequence import simulate_sequence

    with atomic.output_directory(args.out, force=args.force, marker=True) as tmp:
        before = make_scene(seed, frames=args.frames, image_size=size, params=params, name=name,
                            intersection=loc)  # fmt: skip
        try:
            after, truth = edits.change_scene(before, args.change,
                                              np.random.default_rng([seed, 25]))  # fmt: skip
        except ValueError as e:
            raise ConfigError(str(e), field="--change") from None
        for side, scene in (("before", before), ("after", after)):
            with tqdm(total=args.frames, desc=f"simulate {scene.name} ({side})",
                      unit="frame") as bar:  # fmt: skip
                simulate_sequence(tmp / side, scene, on_frame=lambda i: bar.update(1))
        atomic.write_json(tmp / "change.json", {"seed": seed, "scene": before.name,
                                                "frames": args.frames, **truth.to_dict()})
    dt = time.perf_counter() - t0
    print(f"wrote {args.frames} frames before and after of {before.name} to {args.out} in "
          f"{dt:.1f} s")
    print(f"change: {truth.description} ({truth.map_change}); see {args.out}/change.json")
    return 0
