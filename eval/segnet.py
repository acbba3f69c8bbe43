"""Measure a segmentation checkpoint's IoU on the 7 benchmark intersections (evaluation only).

Examples:
  python -m eval.segnet --checkpoint runs/camera/model
  python -m eval.segnet --checkpoint irujax/checkpoints/bev --frames 30 --out bev_bench.json
  python -m eval.segnet --checkpoint runs/camera/model --scenes cross-wide-4lane,t-skew60-2lane
  python -m eval.segnet --checkpoint irujax/checkpoints/camera \
      --images-dir SEQ/infrastructure-side/image --labels-dir SEQ/infrastructure-side/gt_label

Camera checkpoints are scored on image-space label images: for each scene, ``--images``
frames ``0, every, 2 every, ...`` are rendered at ``supersample`` x the network input size and
reduced as the simulator's training samples are (box-averaged image, majority label), then
segmented. With ``--images-dir`` and ``--labels-dir`` a camera checkpoint is scored instead on
a user's labelled photographs: every label PNG (0 background, 1 lane_divider, 2 stop_line,
3 ped_crossing, 255 ignored) with an image of the same stem, segmented as ``irujax segment``
does (``irujax.segment.segment_image``: the network at its input size, class probabilities
resized back) and compared at the label's resolution. BEV checkpoints are scored on grid label rasters: the ground returns of the first
``--frames`` LiDAR frames are gridded into the network's input (``irujax.stages.bev.network_input``
of the checkpoint's ``bev_input``) on the checkpoint's grid and compared with ``irujax.sim.training.bev_label_raster`` on the cells that hold a return,
the only cells whose class the mapping pipeline takes from the BEV network
(``irujax.pipeline.lidar_stage``). The score on all cells of the grid is reported beside it,
with its bound: the IoU of labels that are right on every cell with a return and background
elsewhere, which no network can exceed without painting cells it has no data for. The
numbers are IoU per map class (pixels or cells pooled over all evaluated samples of a scene,
and over all scenes for the total) and their mean over the three classes. Nothing is trained
here.
"""

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

from irujax.errors import ConfigError, IrujaxError
from train.data import observed_labels
from irujax.training.losses import IGNORE

PROG = "python -m eval.segnet"
log = logging.getLogger(__name__)


def reduce_image(img: np.ndarray, ss: int) -> np.ndarray:
    """Box average over ``ss`` x ``ss`` blocks, rounded to uint8."""
    h, w = img.shape[0] // ss, img.shape[1] // ss
    sub = img[: h * ss, : w * ss].reshape(h, ss, w, ss, -1).astype(np.float32)
    return np.clip(np.round(sub.mean(axis=(1, 3))), 0, 255).astype(np.uint8)


def reduce_label(lab: np.ndarray, ss: int) -> np.ndarray:
    """Per ``ss`` x ``ss`` block the map class covering at least half of it, else 0 (the
    rule of the simulator's training samples; ties go to the lower class id)."""
    h, w = lab.shape[0] // ss, lab.shape[1] // ss
    sub = lab[: h * ss, : w * ss].reshape(h, ss, w, ss)
    counts = np.stack([np.sum(sub == c, axis=(1, 3)) for c in (1, 2, 3)])  # (3, h, w)
    best = np.argmax(counts, axis=0)
    return np.where(2 * counts.max(axis=0) >= ss * ss, best + 1, 0).astype(np.uint8)


def _scene(bench, frames: int, image_size: tuple[int, int]):
    from irujax.sim.scene import make_scene

    return make_scene(bench.seed, frames=frames, image_size=image_size, params=bench.params,
                      name=bench.name, intersection=bench.intersection)


def camera_samples(bench, size: tuple[int, int], *, images: int, every: int,
                   supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``images`` frames of a benchmark scene at ``size`` = (w, h): (uint8 images, labels)."""
    from irujax.sim.render import Renderer

    w, h = size
    scene = _scene(bench, (images - 1) * every + 1, (w * supersample, h * supersample))
    r = Renderer(scene)
    imgs, labs = [], []
    for f in range(0, images * every, every):
        img, lab, _, _ = r.camera_frame(f)
        imgs.append(reduce_image(img, supersample))
        labs.append(reduce_label(lab, supersample))
    return np.stack(imgs), np.stack(labs)


def bev_sample(bench, grid, *, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """``irujax.stages.bev.cell_stats`` of the ground returns of frames ``0..frames-1`` (ground found
    as the pipeline finds it) and the label raster (every cell labelled; see
    ``train.data.observed_labels``)."""
    from irujax.sim.render import Renderer
    from irujax.sim.training import bev_label_raster, lidar_cell_stats

    scene = _scene(bench, frames, (64, 36))
    stats = lidar_cell_stats(Renderer(scene), range(frames), grid)
    return stats[None], bev_label_raster(scene, grid)[None]


def _predictor(model, modality: str, *, bev_input: str = "intensity", grid=None):
    """Class per pixel / cell of a batch: camera images (uint8) or BEV ``cell_stats``."""
    import functools

    import jax
    from flax import nnx

    from irujax.stages import bev
    from irujax.models import preprocess_camera

    graphdef, state = nnx.split(model)
    to_input = functools.partial(bev.network_input, kind=bev_input, grid=grid)

    @jax.jit
    def predict(state, x):
        m = nnx.merge(graphdef, state)
        x = preprocess_camera(x) if modality == "camera" else jax.vmap(to_input)(x)
        return jax.numpy.argmax(m(x), axis=-1).astype(jax.numpy.int32)

    return lambda x: np.asarray(predict(state, x))


def _confusion(labels: np.ndarray, preds: np.ndarray) -> np.ndarray:
    y = labels.astype(np.int64).ravel()
    keep = y < 4
    return np.bincount(4 * y[keep] + preds.ravel()[keep], minlength=16).reshape(4, 4)


def bev_confusions(inputs: np.ndarray, labels: np.ndarray, preds: np.ndarray
                   ) -> dict[str, np.ndarray]:
    """A BEV batch's (4, 4) confusion matrices: ``cells`` on the cells with a LiDAR return,
    ``all`` on every cell, ``bound`` on every cell for the labels of the cells with a return
    and background elsewhere (the best that the input's returns allow)."""
    observed = observed_labels(inputs, labels)
    return {"cells": _confusion(observed, preds), "all": _confusion(labels, preds),
            "bound": _confusion(labels, np.where(observed == IGNORE, 0, observed))}


def _scores(cm: np.ndarray) -> dict[str, Any]:
    from irujax.training.losses import map_class_miou

    out = map_class_miou(cm)
    out["confusion"] = cm.tolist()
    return out


def evaluate_checkpoint(path: str | Path, *, modality: str | None = None, images: int = 8,
                        every: int = 10, frames: int = 30, scenes: list[str] | None = None,
                        batch_size: int = 4) -> dict[str, Any]:
    """IoUs of the checkpoint at ``path`` on the benchmark scenes (see the module docstring).

    Raises:
      ConfigError: ``modality`` disagrees with the checkpoint, or an unknown scene name.
    """
    from irujax import models
    from irujax.sim.suite import BENCHMARK
    from irujax.types import GridSpec

    model, meta = models.load(path)
    if modality is not None and modality != meta["modality"]:
        raise ConfigError(f"the checkpoint is a {meta['modality']} network, not {modality}",
                          field="--modality")
    modality = meta["modality"]
    names = list(BENCHMARK) if not scenes else scenes
    unknown = [s for s in names if s not in BENCHMARK]
    if unknown:
        raise ConfigError(f"unknown benchmark scene(s) {unknown}; known: {', '.join(BENCHMARK)}",
                          field="--scenes")
    grid = GridSpec(**meta["grid"]) if modality == "bev" else None
    predict = _predictor(model, modality, bev_input=meta.get("bev_input") or "intensity",
                         grid=grid)
    # BEV: "cells" = cells with a return (the headline), "all" = every cell, "bound" = all
    # cells scored for labels right where there is a return and background elsewhere
    kinds = ("cells",) if modality == "camera" else ("cells", "all", "bound")
    per_scene = {k: {} for k in kinds}
    total = {k: np.zeros((4, 4), np.int64) for k in kinds}
    for name in names:
        bench = BENCHMARK[name]
        if modality == "camera":
            x, y = camera_samples(bench, tuple(meta["input_size"]), images=images, every=every)
        else:
            x, y = bev_sample(bench, grid, frames=frames)
        cm = {k: np.zeros((4, 4), np.int64) for k in kinds}
        for s in range(0, len(x), batch_size):
            xb, yb = x[s:s + batch_size], y[s:s + batch_size]
            pred = predict(xb)
            if modality == "camera":
                cm["cells"] += _confusion(yb, pred)
                continue
            for k, c in bev_confusions(xb, yb, pred).items():
                cm[k] += c
        for k in kinds:
            total[k] += cm[k]
            per_scene[k][name] = _scores(cm[k])
        log.info("%s: mIoU %s", name, per_scene["cells"][name]["miou"])
    out = {"checkpoint": str(path), "modality": modality, "architecture": meta["architecture"],
           "samples_per_scene": images if modality == "camera" else 1,
           "frames": frames if modality == "bev" else None,
           "every": every if modality == "camera" else None,
           "scored": "pixels" if modality == "camera" else "cells with a LiDAR return",
           "scenes": per_scene["cells"], "total": _scores(total["cells"])}
    if modality == "bev":
        out["all_cells"] = {"scenes": per_scene["all"], "total": _scores(total["all"])}
        out["all_cells_bound"] = {"scenes": per_scene["bound"], "total": _scores(total["bound"])}
    return out


_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def labelled_pairs(image_dir: str | Path, label_dir: str | Path) -> list[tuple[Path, Path]]:
    """(image, label) paths: every ``*.png`` of ``label_dir`` with an image of the same stem
    in ``image_dir`` (sorted by stem). ConfigError when a folder is missing or no pair exists."""
    image_dir, label_dir = Path(image_dir), Path(label_dir)
    for d, flag in ((image_dir, "--images-dir"), (label_dir, "--labels-dir")):
        if not d.is_dir():
            raise ConfigError(f"{d}: not a directory", field=flag)
    images = {p.stem: p for p in sorted(image_dir.iterdir())
              if p.suffix.lower() in _IMAGE_SUFFIXES}
    pairs = [(images[p.stem], p) for p in sorted(label_dir.glob("*.png")) if p.stem in images]
    if not pairs:
        raise ConfigError(f"{label_dir}: no label PNG has an image of the same name in "
                          f"{image_dir}", field="--labels-dir")
    return pairs


def evaluate_labelled_images(path: str | Path, image_dir: str | Path, label_dir: str | Path
                             ) -> dict[str, Any]:  # fmt: skip
    """IoUs of a camera checkpoint on labelled images (see the module docstring); pixels are
    pooled over all images."""
    from PIL import Image

    from irujax.errors import DataFormatError
    from irujax.io.images import read_image
    from irujax.mapping import load_network
    from irujax.segment import segment_image

    net = load_network(path, "camera")
    total = np.zeros((4, 4), np.int64)
    per_image = {}
    for image_path, label_path in labelled_pairs(image_dir, label_dir):
        try:
            label = np.asarray(Image.open(label_path))
        except OSError as e:
            raise DataFormatError(f"cannot read the label image ({e})", path=label_path) from None
        if label.ndim != 2 or (label.dtype != np.uint8):
            raise DataFormatError(f"labels must be one 8-bit channel, got shape {label.shape} "
                             f"{label.dtype}", path=label_path)
        bad = (label > 3) & (label != IGNORE)
        if bad.any():
            raise DataFormatError(f"label values {np.unique(label[bad])[:5].tolist()} are not class "
                             f"ids 0-3 or {IGNORE}", path=label_path)
        rgb = read_image(image_path)
        if rgb.shape[:2] != label.shape:
            raise DataFormatError(f"image is {rgb.shape[1]}x{rgb.shape[0]}, its label "
                             f"{label.shape[1]}x{label.shape[0]}", path=label_path)
        pred = segment_image(net, rgb, min_confidence=0.0).mask
        cm = _confusion(label, pred)
        total += cm
        per_image[label_path.stem] = _scores(cm)
    return {"checkpoint": str(path), "modality": "camera", "images_dir": str(image_dir), "labels_dir": str(label_dir), "scored": "pixels",
            "scenes": per_image, "total": _scores(total)}


def _table(result: dict[str, Any]) -> str:
    def f(v):
        return "   n/a" if v is None else f"{v:6.3f}"

    rows = [f"{'scene':24s}  {'mIoU':>6s}  {'divider':>7s}  {'stop':>6s}  {'cross':>6s}"]
    for name, r in [*result["scenes"].items(), ("TOTAL", result["total"])]:
        i = r["iou"]
        rows.append(f"{name:24s}  {f(r['miou'])}  {f(i['lane_divider']):>7s}  "
                    f"{f(i['stop_line'])}  {f(i['ped_crossing'])}")
    if result["modality"] == "bev":
        rows.insert(0, "scored on the cells with a LiDAR return (those the pipeline takes from "
                       "the BEV network)")
        for label, key in (("all cells", "all_cells"), ("all-cells bound", "all_cells_bound")):
            r = result[key]["total"]
            i = r["iou"]
            rows.append(f"{label.upper():24s}  {f(r['miou'])}  {f(i['lane_divider']):>7s}  "
                        f"{f(i['stop_line'])}  {f(i['ped_crossing'])}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0],
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="a checkpoint directory (meta.json)")
    p.add_argument("--modality", choices=["camera", "bev"],
                   help="what the checkpoint must be (default: what it is)")
    p.add_argument("--images", type=int, default=8, help="camera frames per scene")
    p.add_argument("--every", type=int, default=10, help="camera frame spacing (10 Hz frames)")
    p.add_argument("--frames", type=int, default=30, help="LiDAR frames per BEV image")
    p.add_argument("--scenes", help="comma-separated benchmark scene names (default: all 7)")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--images-dir", help="score on these images (needs --labels-dir)")
    p.add_argument("--labels-dir", help="label PNGs named as the images (0-3, 255 ignored)")
    p.add_argument("--out", help="write the result as JSON here")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s",
                        force=True)
    try:
        for name in ("images", "every", "frames", "batch_size"):
            if getattr(args, name) < 1:
                raise ConfigError("must be >= 1", field=f"--{name.replace('_', '-')}")
        from irujax.runtime import enable_compilation_cache

        enable_compilation_cache()
        if (args.images_dir is None) != (args.labels_dir is None):
            raise ConfigError("--images-dir and --labels-dir go together",
                              field="--labels-dir" if args.images_dir else "--images-dir")
        if args.images_dir is not None:
            result = evaluate_labelled_images(args.checkpoint, args.images_dir,
                                              args.labels_dir)
        else:
            result = evaluate_checkpoint(
                args.checkpoint, modality=args.modality, images=args.images, every=args.every,
                frames=args.frames, scenes=args.scenes.split(",") if args.scenes else None,
                batch_size=args.batch_size)
        if args.out:
            from irujax.atomic import write_json

            write_json(args.out, result)
    except IrujaxError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130
    print(_table(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())

