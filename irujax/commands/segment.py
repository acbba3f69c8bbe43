"""Run the segmentation networks on images and sequences: what the networks see.

Each PATH is an image file (JPEG or PNG, whatever its name), a folder of images (its
*.jpg/*.jpeg/*.png files, not recursive), or a dataset irujax maps (a folder holding a
data_info.json, or its infrastructure side): every sequence of a dataset is accumulated into
its BEV grid (the first --frames point clouds) and the BEV network runs on it. For each
input, OUT gets

  NAME.mask.png        class ids: 0 background, 1 lane_divider, 2 stop_line, 3 ped_crossing,
                       at the input's resolution (BEV: one pixel per grid cell, row = x,
                       column = y, as the grid's arrays); pixels below the branch's
                       min_confidence are 0, as in mapping
  NAME.confidence.png  the top class probability, 0..255
  NAME.overlay.png     the input with the classes in the map's colours

and segment.json lists every input with its kind, size, network and class fractions. NAME is
the image's file stem, or <intersection>_<sequence>.bev for a sequence (made unique).
Any unreadable input stops the run with one line and nothing written. OUT holds the marker
file .irujax-output; --force replaces only such a directory.

examples:
  irujax segment photos/ --out seg/
  irujax segment frame.jpg sim/yizhuang-a --out seg/ --frames 20 --force
  irujax segment photos/ --out seg/ --camera-model runs/adapted/model
"""

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
"""File names a folder's images are recognised by (case-insensitive); given files are read
whatever their name (the format is sniffed from the bytes)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("paths", type=Path, nargs="+", metavar="PATH",
                   help="image files, image folders or datasets")  # fmt: skip
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--camera-model", default="default",
                   help="camera checkpoint directory, or 'default' (shipped)")  # fmt: skip
    p.add_argument("--bev-model", default="default",
                   help="BEV checkpoint directory, or 'default' (shipped)")  # fmt: skip
    p.add_argument("--frames", type=int, default=50,
                   help="point clouds accumulated per sequence, the first N (default 50)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a mapping config field, e.g. --set camera.min_confidence=0.6")
    p.add_argument("--device", choices=("cpu", "gpu"), default=None,
                   help="JAX device (default: JAX's default)")  # fmt: skip
    p.add_argument("--force", action="store_true", help="replace an existing output directory")


def _is_dataset(path: Path) -> bool:
    from irujax.errors import MissingDataError
    from irujax.io import find_side

    try:
        find_side(path)
    except MissingDataError:
        return False
    return True


def resolve_inputs(paths: list[Path]) -> list[tuple[str, Path]]:
    """``("image", file)`` and ``("dataset", folder)`` items, in the order given (a folder's
    images sorted by name).

    Raises:
      MissingDataError: a path that does not exist, or a folder with neither images nor a
        data_info.json.
    """
    from irujax.errors import MissingDataError

    items: list[tuple[str, Path]] = []
    for p in paths:
        if p.is_file():
            items.append(("image", p))
        elif p.is_dir():
            if _is_dataset(p):
                items.append(("dataset", p))
                continue
            images = sorted(f for f in p.iterdir()
                            if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file())  # fmt: skip
            if not images:
                raise MissingDataError("holds no .jpg/.jpeg/.png image and no data_info.json",
                                       path=p, field="PATH")  # fmt: skip
            items += [("image", f) for f in images]
        else:
            raise MissingDataError("no such file or directory", path=p, field="PATH")
    return items


def run(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from irujax import atomic, io, mapping, segment
    from irujax.export import masks
    from irujax.commands.map import check_grid, setup_runtime
    from irujax.config import apply_overrides
    from irujax.errors import ConfigError, IrujaxError
    from irujax.pipeline import PipelineConfig

    if args.frames < 1:
        raise ConfigError(f"must be >= 1, got {args.frames}", field="--frames")
    cfg = apply_overrides(PipelineConfig(), args.set)
    check_grid(cfg.grid)
    atomic.check_writable(args.out)
    items = resolve_inputs(list(args.paths))
    sequences = []  # (dataset path, sequence)
    for kind, p in items:
        if kind == "dataset":
            for seq in io.open_dataset(p, missing_sensor_files="skip"):
                if not any(r.pointcloud_path is not None for r in seq.records):
                    raise IrujaxError("the sequence has no point cloud for the BEV network",
                                      path=seq.side_root, field="pointcloud_path")  # fmt: skip
                sequences.append((p, seq))
    inputs = [p for _, p in items]
    inputs += [Path(m) for m in (args.camera_model, args.bev_model) if m != mapping.DEFAULT_MODEL]
    atomic.check_outside_inputs(args.out, inputs=inputs,
                                roots=[p for k, p in items if k == "dataset"])  # fmt: skip
    images = [p for k, p in items if k == "image"]
    stems = [p.stem for p in images]
    stems += ["_".join(x for x in (s.intersection, s.sequence_id) if x) + ".bev"
              for _, s in sequences]  # fmt: skip
    names = masks.unique_names(stems)
    report: dict = {"camera_model": str(args.camera_model) if images else None,
                    "bev_model": str(args.bev_model) if sequences else None,
                    "camera_scales": list(cfg.camera_scales) if images else None,
                    "camera_scale_fusion": cfg.camera.scale_fusion if images else None,
                    "inputs": []}  # fmt: skip
    with atomic.output_directory(args.out, force=args.force, marker=True) as tmp:
        setup_runtime(args.device)
        camera = mapping.load_network(args.camera_model, "camera") if images else None
        bev_net = mapping.load_network(args.bev_model, "bev") if sequences else None
        for path, name in zip(images, names):
            atomic.raise_if_interrupted()
            rgb = io.read_image(path)
            seg = segment.segment_image(camera, rgb, min_confidence=cfg.camera.min_confidence,
                                        scales=cfg.camera_scales,
                                        fusion=cfg.camera.scale_fusion)  # fmt: skip
            files = masks.write_segmentation(tmp, name, seg, rgb)
            report["inputs"].append({
                "input": str(path), "kind": "image", "size": [rgb.shape[1], rgb.shape[0]],
                "files": files, "class_fractions": seg.class_fractions(),
                "mean_confidence": round(float(seg.confidence.mean()), 4)})  # fmt: skip
            if not args.quiet:
                print(f"{path}: {_fractions_line(seg)}")
        for (path, seq), name in zip(sequences, names[len(images):]):
            atomic.raise_if_interrupted()
            records = [r for r in seq.records if r.pointcloud_path is not None][: args.frames]
            state, frames = mapping.accumulate(records, dataclasses.replace(cfg))
            if frames == 0:
                raise IrujaxError("no point cloud of the sequence could be read",
                                  path=seq.side_root, field="pointcloud_path")  # fmt: skip
            seg = segment.segment_bev_state(bev_net, state, grid=cfg.grid,
                                            min_confidence=cfg.lidar.min_confidence)  # fmt: skip
            files = masks.write_segmentation(tmp, name, seg, masks.bev_picture(state))
            occupied = np.asarray(state.count) > 0
            report["inputs"].append({
                "input": str(path), "kind": "bev", "sequence_id": seq.sequence_id,
                "intersection": seq.intersection, "frames": frames,
                "size": [cfg.grid.ny, cfg.grid.nx], "grid": dataclasses.asdict(cfg.grid),
                "files": files, "class_fractions": seg.class_fractions(),
                "occupied_fraction": round(float(occupied.mean()), 6),
                "mean_confidence_occupied": round(float(seg.confidence[occupied].mean()), 4)
                if occupied.any() else None})  # fmt: skip
            if not args.quiet:
                print(f"{path} sequence {seq.sequence_id or '-'} (BEV, {frames} frames): "
                      f"{_fractions_line(seg)}")
        atomic.write_json(tmp / "segment.json", report)
    if not args.quiet:
        print(f"wrote {args.out}")
    return 0


def _fractions_line(seg) -> str:
    fr = seg.class_fractions()
    return ", ".join(f"{k} {100 * v:.2f} %" for k, v in fr.items() if k != "background")
