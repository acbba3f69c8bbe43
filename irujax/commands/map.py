"""Build a vector map of an intersection from a roadside sequence.

Reads a V2X-Seq-SPD / DAIR-V2X infrastructure-side directory (or one written by
``irujax simulate``), pairs images with point clouds by timestamp, segments the camera images
and the BEV intensity image with the shipped (or given) networks, fuses them, and writes the
vector map in every export format with pictures, the resolved config and a summary. Every
frame a branch can use is mapped: a point cloud without an image within --tolerance-ms feeds
the LiDAR branch, an image without a point cloud the camera branch, by inverse perspective
mapping onto the ground plane fitted to the sequence's LiDAR frames; summary.json counts each.

examples:
  irujax map data/V2X-Seq-SPD --out maps/0007 --sequence 0007
  irujax map sim/yizhuang-a --out out/a --modality lidar --frames 50
  irujax map sim/yizhuang-a --out out/a --set camera.min_intensity_contrast=0 --force
  irujax map sim/yizhuang-a --out out/a --origin 39.79,116.49   # lon/lat GeoJSON + Lanelet2
  irujax map sim/yizhuang-a --out out/a --adapt --adapt-time-budget 600

--adapt runs 'irujax adapt' (camera network, default settings) on each sequence before
mapping it, writes the adapted network to the sequence's output folder as adapted-camera/ and
maps with it; summary.json notes the agreement before and after. Compare with a map of the
shipped network before relying on it: adaptation raises the cross-modal agreement, not
necessarily the map.

With several sequences in DATA_DIR, each goes to OUT/<intersection>_<sequence>/ unless
--sequence picks one (which then goes to OUT directly); a name that is not a plain portable
folder name is made one (its summary.json keeps the original). OUT holds the marker file
.irujax-output; --force replaces only such a directory, never one irujax did not write, and
never the dataset, a folder holding it or holding any other input of the run.
"""

import argparse
import contextlib
import logging
import time
from pathlib import Path

from irujax.errors import ConfigError

log = logging.getLogger(__name__)

DEFAULT_MAX_POINTS = 4 * 1024 * 1024
"""``irujax.io.pcd.MAX_POINTS``, for ``--help`` without importing the readers."""
MIN_CELL_M = 0.01
"""Finer BEV cells cannot map anything (the LiDAR's ranging noise is about 2 cm)."""
MAX_GRID_CELLS = 4096 * 4096
"""Most BEV cells (``grid.nx * grid.ny``); the default grid has 600 x 600."""


def parse_origin(text: str | None) -> tuple[float, float] | None:
    """``"LAT,LON"`` -> (lat, lon), validated."""
    if text is None:
        return None
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"expected LAT,LON in degrees, got {text!r}", field="--origin") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ConfigError(f"latitude/longitude out of range: {text!r}", field="--origin")
    return lat, lon


def add_network_and_config_arguments(p: argparse.ArgumentParser) -> None:
    """The networks, the config, the device and the pairing tolerance: the flags every
    command that runs the pipeline shares (map, profile, warmup)."""
    p.add_argument("--camera-model", default="default",
                   help="camera checkpoint directory, or 'default' (shipped)")  # fmt: skip
    p.add_argument("--bev-model", default="default",
                   help="BEV checkpoint directory, or 'default' (shipped)")  # fmt: skip
    p.add_argument("--config", type=Path, default=None,
                   help="a Python file whose get_config() returns a PipelineConfig")  # fmt: skip
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set outliers.std_ratio=1.5")  # fmt: skip
    p.add_argument("--device", choices=("cpu", "gpu"), default=None,
                   help="JAX device (default: JAX's default)")  # fmt: skip
    p.add_argument("--tolerance-ms", type=float, default=50.0,
                   help="image/point-cloud pairing tolerance (default 50 ms)")  # fmt: skip


def add_pipeline_arguments(p: argparse.ArgumentParser, *, frames: bool = True) -> None:
    """The flags that choose a ``PipelineConfig`` and the networks (shared with profile,
    which has its own ``--frames`` list)."""
    p.add_argument("--modality", choices=("camera", "lidar", "fusion"), default="fusion",
                   help="which branches map (default: fusion)")  # fmt: skip
    p.add_argument("--fusion", choices=("points", "vectors"), default="points",
                   help="result-level fusion: union of labelled points before clustering "
                        "(default) or union of the two vector maps")  # fmt: skip
    if frames:
        p.add_argument("--frames", type=int, default=None,
                       help="map at most N frames: the first N, in time order, of those the "
                            "modality can use (lidar: with a point cloud; camera: with an "
                            "image; fusion: all)")  # fmt: skip
    add_network_and_config_arguments(p)
    p.add_argument("--unpaired", choices=("keep", "drop"), default="keep",
                   help="images and point clouds with no partner within --tolerance-ms: "
                        "keep them as one-sensor frames (default: a cloud feeds the LiDAR "
                        "branch, an image the camera branch by inverse perspective "
                        "mapping) or drop them")  # fmt: skip
    p.add_argument("--ignore-distortion", action="store_true",
                   help="map although cam_D is non-zero, taking the images as already "
                        "undistorted (default: refuse; irujax projects with cam_K "
                        "alone)")  # fmt: skip
    p.add_argument("--max-points", type=int, default=None, metavar="N",
                   help=f"most points one point cloud may declare (default "
                        f"{DEFAULT_MAX_POINTS:,}); a larger one is skipped as "
                        "unreadable")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data_dir", type=Path, help="dataset root or infrastructure-side folder")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--sequence", default=None, help="map only this sequence id")
    add_pipeline_arguments(p)
    p.add_argument("--origin", default=None, metavar="LAT,LON",
                   help="WGS84 origin of the sensor frame: RFC 7946 GeoJSON and Lanelet2 OSM")  # fmt: skip
    p.add_argument("--no-pictures", action="store_true", help="skip the PNG pictures")
    p.add_argument("--maptr-classes", choices=("maptr", "irujax"), default="maptr",
                   help="classes of map_maptr.json: MapTR's divider/ped_crossing/boundary "
                   "(stop lines dropped; default) or those plus stop_line as class 3")  # fmt: skip
    p.add_argument("--no-view", action="store_true",
                   help="skip view.html (the page to inspect the map: irujax view)")  # fmt: skip
    p.add_argument("--adapt", action="store_true",
                   help="first fine-tune the camera network at each sequence's site from its "
                        "LiDAR paint (irujax adapt), write it to OUT/adapted-camera/ and map "
                        "with it")  # fmt: skip
    p.add_argument("--adapt-frames", type=int, default=20,
                   help="paired frames the adaptation uses (default 20)")
    p.add_argument("--adapt-steps", type=int, default=300,
                   help="adaptation optimizer steps (default 300)")
    p.add_argument("--adapt-time-budget", type=float, default=None, metavar="S",
                   help="stop each adaptation after S seconds")
    p.add_argument("--force", action="store_true", help="replace an existing output directory")


@contextlib.contextmanager
def _user_code(path: Path, what: str):
    """Runs a user's config file: whatever it raises is a one-line ``ConfigError`` naming the
    file, the line and the exception (``SystemExit`` included), not a traceback."""
    import traceback

    try:
        yield
    except (Exception, SystemExit) as e:
        line = getattr(e, "lineno", None) if isinstance(e, SyntaxError) else None
        if line is None:
            here = [f.lineno for f in traceback.extract_tb(e.__traceback__)
                    if Path(f.filename).resolve() == path.resolve()]  # fmt: skip
            line = here[-1] if here else None
        where = f" at line {line}" if line else ""
        reason = (str(e).strip().splitlines() or [""])[0][:200]
        raise ConfigError(f"{what} raised {type(e).__name__}{where}"
                          f"{': ' + reason if reason else ''}", path=path,
                          field="--config") from None


def build_config(args: argparse.Namespace):
    """The resolved ``PipelineConfig`` from ``--config``, the flags and ``--set``."""
    import dataclasses
    import importlib.machinery
    import importlib.util

    from irujax.config import apply_overrides
    from irujax.pipeline import PipelineConfig

    cfg = PipelineConfig()
    if args.config is not None:
        if not args.config.is_file():
            raise ConfigError("no such config file", path=args.config, field="--config")
        loader = importlib.machinery.SourceFileLoader("irujax_user_config", str(args.config))
        spec = importlib.util.spec_from_loader("irujax_user_config", loader)
        module = importlib.util.module_from_spec(spec)
        with _user_code(args.config, "loading it"):
            loader.exec_module(module)
        if not callable(getattr(module, "get_config", None)):
            raise ConfigError("defines no get_config()", path=args.config, field="--config")
        with _user_code(args.config, "get_config()"):
            cfg = module.get_config()
        if not isinstance(cfg, PipelineConfig):
            raise ConfigError("get_config() must return a PipelineConfig", path=args.config,
                              field="--config")  # fmt: skip
    try:
        cfg = dataclasses.replace(cfg, modality=args.modality, fusion_method=args.fusion,
                                  max_frames=getattr(args, "frames", None))  # fmt: skip
    except ValueError as e:
        raise ConfigError(str(e), field="--frames") from None
    cfg = apply_overrides(cfg, args.set)
    check_grid(cfg.grid)
    if getattr(args, "max_points", None) is not None and args.max_points < 1:
        raise ConfigError(f"must be >= 1, got {args.max_points}", field="--max-points")
    return cfg


def check_grid(grid) -> None:
    """Refuses a BEV grid that makes the map empty by construction or cannot be held.

    ``--set grid.cell=1e-9`` gave a 0.6 µm grid that no point falls into, mapped in silence.
    Refused: cells finer than ``MIN_CELL_M``; more than ``MAX_GRID_CELLS`` cells; a grid that
    lies wholly beyond ``irujax.io.pcd.MAX_RANGE_M`` (1 km) of the sensor, where the reader
    keeps no point.

    Raises:
      ConfigError: naming the grid field.
    """
    import math

    if grid.cell < MIN_CELL_M:
        raise ConfigError(f"{grid.cell:g} m cells make a {grid.nx * grid.cell:.3g} m x "
                          f"{grid.ny * grid.cell:.3g} m grid that no map fits in; use cells of "
                          f"at least {MIN_CELL_M} m (the default is 0.1 m)", field="grid.cell")
    if grid.nx * grid.ny > MAX_GRID_CELLS:
        raise ConfigError(f"{grid.nx} x {grid.ny} cells, more than the {MAX_GRID_CELLS:,} a BEV "
                          "grid may have (make it coarser or smaller)", field="grid.nx/grid.ny")
    x_max, y_max = grid.x_min + grid.nx * grid.cell, grid.y_min + grid.ny * grid.cell
    dx = max(grid.x_min, -x_max, 0.0)  # distance from the sensor origin to the rectangle
    dy = max(grid.y_min, -y_max, 0.0)
    if math.hypot(dx, dy) > 1000.0:
        raise ConfigError(f"the grid x {grid.x_min:g}..{x_max:g} m, y {grid.y_min:g}..{y_max:g} "
                          "m lies wholly beyond 1000 m of the sensor, where no point is kept",
                          field="grid.x_min/grid.y_min")


def setup_runtime(device: str | None):
    """Selects ``device`` (None: JAX's default) and turns on the persistent compilation cache
    of its backend (``irujax.runtime``); returns the cache directory, or None when off."""
    from irujax import runtime

    platform = runtime.select_device(device).platform if device is not None else None
    return runtime.enable_compilation_cache(platform=platform)


def open_sequences(data_dir: Path, sequence: str | None, tolerance_ms: float,
                   unpaired: str = "keep", *, ignore_distortion: bool = False):  # fmt: skip
    """(dataset root, the sequences to map) of ``data_dir``; a non-zero ``cam_D`` is refused
    unless ``ignore_distortion`` (then each calibration gets a note)."""
    from irujax import io
    from irujax.errors import MissingDataError

    index = io.index_dataset(data_dir, tolerance_ms=tolerance_ms, missing_sensor_files="skip",
                             unpaired=unpaired,
                             distortion="ignore" if ignore_distortion else "error")  # fmt: skip
    seqs = list(index.sequences)
    if sequence is not None:
        seqs = [s for s in seqs if s.sequence_id == sequence]
        if not seqs:
            raise MissingDataError(f"no sequence {sequence!r}", path=data_dir, field="--sequence")
    if not seqs:
        raise MissingDataError("no sequences found", path=data_dir, field="data_info.json")
    return index.root, seqs


def check_output_outside_inputs(out: Path, dataset_roots: list[Path], inputs: list[Path]) -> None:
    """Refuses an ``--out`` that would replace what the run reads (even with ``--force``).

    ``out`` may not be, contain or lie inside a dataset root, nor be or contain any input
    file or directory (frames, calibrations, maps, checkpoints, config), links resolved:
    replacing it would delete the user's data (``irujax.atomic.check_outside_inputs``).

    Raises:
      OutputExistsError: naming ``--out`` and the input it overlaps.
    """
    from irujax import atomic

    atomic.check_outside_inputs(out, roots=dataset_roots, inputs=inputs)


def run_inputs(args: argparse.Namespace, seqs) -> list[Path]:
    """Every file and directory the run reads besides the dataset root."""
    paths: list[Path] = [args.data_dir] if getattr(args, "data_dir", None) is not None else []
    for name in ("camera_model", "bev_model"):
        v = getattr(args, name, None)
        if v is not None and str(v) != "default":
            paths.append(Path(v))
    if getattr(args, "config", None) is not None:
        paths.append(args.config)
    for seq in seqs:
        paths.append(seq.side_root)
        if seq.map_path is not None:
            paths.append(seq.map_path)
        for r in seq.records:
            paths += [p for p in (r.image_path, r.pointcloud_path) if p is not None]
    return paths


def _adapted_networks(args: argparse.Namespace, seq, target: Path, nets, notes: list[str]):
    """``irujax map --adapt``: the camera network fine-tuned at ``seq``'s site (written to
    ``target/adapted-camera/`` with its model card), in place of ``nets.camera``."""
    import dataclasses
    import tempfile

    from irujax import adapt, atomic, segment

    command = getattr(args, "command_line", "irujax map --adapt")
    target.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".adapt-", dir=target) as work:
        tuned, meta = adapt.adapt_site(
            seq, args.data_dir, camera_model=args.camera_model, bev_model=args.bev_model,
            frames=args.adapt_frames, steps=args.adapt_steps, batch_size=4, lr=5e-5,
            paint_weight=1.0, seed=0, checkpoint_every=max(args.adapt_steps, 1),
            time_budget=args.adapt_time_budget, workdir=Path(work), resume=False,
            command=command, on_step=lambda *_: atomic.raise_if_interrupted())  # fmt: skip
    out = target / "adapted-camera"
    out.mkdir(parents=True)
    adapt.write_checkpoint(out, tuned, meta)
    line = adapt.describe(meta)
    notes.append(f"camera network: {line} (adapted-camera/)")
    if not args.quiet:
        print(line)
    # stored as float32: the network in memory is the one --camera-model would read back
    return dataclasses.replace(nets, camera=segment.split_network(tuned, meta))


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from irujax.io.names import sequence_dirname

    from irujax import atomic, cli, mapping, runtime
    from irujax.io import pcd

    cfg = build_config(args)
    origin = parse_origin(args.origin)
    if args.adapt:
        if not cfg.uses_camera:
            raise ConfigError(f"--modality {cfg.modality} maps without the camera network, "
                              f"so there is nothing to adapt", field="--adapt")  # fmt: skip
        for name in ("adapt_frames", "adapt_steps"):
            if getattr(args, name) < 1:
                raise ConfigError(f"must be >= 1, got {getattr(args, name)}",
                                  field="--" + name.replace("_", "-"))  # fmt: skip
        if args.adapt_time_budget is not None and not args.adapt_time_budget > 0:
            raise ConfigError(f"must be > 0, got {args.adapt_time_budget}",
                              field="--adapt-time-budget")  # fmt: skip
    atomic.check_writable(args.out)  # before the dataset is read
    root, seqs = open_sequences(args.data_dir, args.sequence, args.tolerance_ms, args.unpaired,
                                ignore_distortion=args.ignore_distortion)
    check_output_outside_inputs(args.out, [root, args.data_dir], run_inputs(args, seqs))
    names = [sequence_dirname(s) for s in seqs]
    with pcd.point_limit(args.max_points), \
            atomic.output_directory(args.out, force=args.force, marker=True) as tmp, \
            runtime.count_compiles() as compiles:
        setup_runtime(args.device)
        nets = mapping.load_networks(cfg, args.camera_model, args.bev_model)
        first_frame: list[float] = []  # seconds from the command's start to the first chunk
        for seq, name in zip(seqs, names):
            target = tmp if len(seqs) == 1 else tmp / name
            notes = []
            if args.adapt:
                seq_nets = _adapted_networks(args, seq, target, nets, notes)
            else:
                seq_nets = nets
            raw = "_".join(p for p in (seq.intersection, seq.sequence_id) if p)
            if len(seqs) > 1 and name != raw:
                notes.append(f"written to the folder {name!r}: {raw!r} is not a portable folder "
                             "name (intersection and sequence_id keep the originals)")
            n = len(mapping.select_records(seq, cfg))
            with tqdm(total=n, unit="frame", desc=sequence_dirname(seq),
                      disable=args.quiet, leave=False) as bar:  # fmt: skip
                def progress(k: int, bar=bar) -> None:
                    atomic.raise_if_interrupted()  # a signal whose exception was lost
                    if not first_frame:
                        first_frame.append(time.perf_counter() - cli.STARTED)
                    bar.update(k)

                smap = mapping.map_sequence(seq, cfg, seq_nets, on_frames=progress)
            startup = {"seconds_to_first_frame": round(first_frame[0], 3) if first_frame
                       else None, "compilation_cache": compiles.to_json()}  # fmt: skip
            summ = mapping.write_outputs(target, smap, origin_latlon=origin,
                                         pictures=not args.no_pictures, notes=notes,
                                         maptr_classes=args.maptr_classes,
                                         view=not args.no_view, startup=startup)  # fmt: skip
            if not args.quiet:
                print(mapping.format_summary(summ))
                if first_frame:
                    print(f"  start-up: first frame mapped {first_frame[0]:.1f} s after the "
                          f"command started; compilation cache {compiles.describe()}")
    if not args.quiet:
        print(f"wrote {args.out}")
    return 0
