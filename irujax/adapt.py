"""Self-supervised fine-tuning of the camera network at one site, from the LiDAR's paint.

A roadside unit sees one intersection for months; the camera network was trained elsewhere.
The LiDAR labels the site for free: ground returns much brighter than the asphalt of their
range ring are paint (``irujax.agreement.lidar_paint``), ground returns at asphalt level are
background, and returns above the ground are whatever stands between the camera and the road.
Projected into each image (at the network's resolution), they give sparse pseudo-labels
(``pseudo_labels``), per pixel, from the points that land on it:

- an *occluder* (a non-ground point) -> ignored: what the camera sees there is not the road;
- paint points, at least as many as asphalt points -> the paint's class; the class is the
  BEV network's class of the point's grid cell (the LiDAR branch on the accumulated grid,
  which knows dividers from stop lines from crossings by their shape), else the camera's own
  best paint class where it gives paint at least ``CAMERA_CLASS_MIN_PROB``, else ignored;
- asphalt points only (ground points below ``ASPHALT_CONTRAST`` x their ring's median) ->
  background;
- anything else (no point, paint outnumbered by asphalt, a return between the two levels)
  -> ignored (``irujax.training.losses.IGNORE``).

``adapt_site`` (what ``irujax adapt`` and ``irujax map --adapt`` run) then fine-tunes the
network on the site's images and these labels with ``train.trainer``'s jitted step (AdamW via
optax, the training losses, camera augmentation), saving the train state with orbax every
``checkpoint_every`` steps (``--resume`` continues a run exactly); ``write_checkpoint``
writes a checkpoint directory ``irujax map --camera-model`` takes, with a model card naming
the site, frames, steps and the cross-modal agreement before and after.
"""

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from irujax import agreement, pipeline, segment
from irujax.types import NUM_CLASSES

log = logging.getLogger(__name__)

IGNORE = 255
"""The ignore label (``irujax.training.losses.IGNORE``)."""
ASPHALT_CONTRAST = 1.5
CAMERA_CLASS_MIN_PROB = 0.3


def ring_medians(points: np.ndarray, intensity: np.ndarray, ground: np.ndarray) -> np.ndarray:
    """(N,) the median ground intensity of each point's range ring (the lower median, as
    ``irujax.agreement``; inf for rings without ground points)."""
    ring = np.asarray(agreement.ring_of(points))
    med = np.full(agreement.NUM_RINGS, np.inf, np.float32)
    for k in np.unique(ring[ground]):
        v = np.sort(intensity[ground & (ring == k)])
        med[k] = v[(len(v) - 1) // 2]
    return med[ring]


def pseudo_labels(
    points: np.ndarray,
    intensity: np.ndarray,
    ground: np.ndarray,
    P: np.ndarray,
    size: tuple[int, int],
    *,
    point_class: np.ndarray,
    camera_prob: np.ndarray | None = None,
) -> np.ndarray:
    """One frame's (h, w) uint8 pseudo-labels at the network resolution (module docstring).

    Args:
      points: (N, 3) the frame's valid points, sensor frame.
      intensity: (N,) their intensities.
      ground: (N,) bool, the ground points.
      P: (3, 4) projection into the ``size`` = (w, h) label map.
      size: (width, height).
      point_class: (N,) int, the BEV class of each point's cell (0 = none).
      camera_prob: (h, w, 4) the camera's class probabilities, for the class of paint the
        BEV network leaves unclassified (None: such paint is ignored).
    """
    w, h = size
    pts = np.asarray(points, np.float64)
    paint = np.asarray(agreement.lidar_paint(points, intensity, ground))
    asphalt = ground & ~paint & (intensity < ASPHALT_CONTRAST * ring_medians(points, intensity,
                                                                             ground))
    q = np.c_[pts, np.ones(len(pts))] @ np.asarray(P, np.float64).T
    front = q[:, 2] > 0.1
    u = np.where(front, q[:, 0] / np.where(front, q[:, 2], 1), -1)
    v = np.where(front, q[:, 1] / np.where(front, q[:, 2], 1), -1)
    vis = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    pix = np.where(vis, np.floor(v).astype(np.int64) * w + np.floor(u).astype(np.int64), 0)
    n = w * h

    def count(mask):
        return np.bincount(pix[mask & vis], minlength=n)

    occluder = count(~ground)
    n_asphalt = count(asphalt)
    n_paint = count(paint)
    # paint class per pixel: the most frequent BEV class of its paint points
    cls_votes = np.stack([count(paint & (point_class == c)) for c in range(1, NUM_CLASSES)], 1)
    best = np.argmax(cls_votes, axis=1) + 1
    has_bev = cls_votes.max(axis=1) > 0
    paint_cls = np.where(has_bev, best, 0)
    if camera_prob is not None:
        cp = np.asarray(camera_prob, np.float32).reshape(n, NUM_CLASSES)
        cam_best = np.argmax(cp[:, 1:], axis=1) + 1
        cam_ok = (1.0 - cp[:, 0]) >= CAMERA_CLASS_MIN_PROB
        paint_cls = np.where(~has_bev & cam_ok, cam_best, paint_cls)
    lab = np.full(n, IGNORE, np.uint8)
    lab[(n_asphalt > 0) & (n_paint == 0)] = 0
    is_paint = (n_paint > 0) & (n_paint >= n_asphalt)
    lab[is_paint & (paint_cls > 0)] = paint_cls[is_paint & (paint_cls > 0)]
    lab[is_paint & (paint_cls == 0)] = IGNORE
    lab[occluder > 0] = IGNORE
    return lab.reshape(h, w)


@dataclasses.dataclass(frozen=True)
class SiteData:
    """A site's adaptation data at the camera network's resolution.

    Attributes:
      images: (F, h, w, 3) uint8.
      labels: (F, h, w) uint8 pseudo-labels (``IGNORE`` where unknown).
      points: per frame ``(points, intensity, ground, P)``, what ``agreement_of`` scores.
      frames: frame ids used.
    """

    images: np.ndarray
    labels: np.ndarray
    points: list
    frames: tuple[str, ...]


def _camera_prob(net: segment.SegNet, images: jax.Array) -> jax.Array:
    from irujax.models import preprocess_camera

    x = preprocess_camera(images, size=net.input_size)
    return jax.nn.softmax(segment._apply(net, x).astype(jnp.float32), axis=-1)


camera_prob_jit = jax.jit(_camera_prob)


def collect(records, cfg: pipeline.PipelineConfig, camera: segment.SegNet,
            bev_net: segment.SegNet | None, *, frames: int) -> SiteData:  # fmt: skip
    """Reads the first ``frames`` paired frames of ``records`` and builds their pseudo-labels
    (BEV classes from ``bev_net`` on the grid accumulated over those frames)."""
    from irujax.mapping import accumulate
    from irujax.stages import bev
    from irujax.io.reader import iter_chunks

    paired = [r for r in records if r.pointcloud_path is not None and r.image_path is not None]
    paired = paired[:frames]
    cell_class = None
    if bev_net is not None:
        state, _ = accumulate(paired, cfg)
        seg = segment.segment_bev_state(bev_net, state, grid=cfg.grid,
                                        min_confidence=cfg.lidar.min_confidence)  # fmt: skip
        cell_class = seg.mask.astype(np.int32)
    w, h = camera.input_size
    images, labels, pts_list, ids = [], [], [], []
    for chunk, real in iter_chunks(paired, chunk_size=min(cfg.chunk_size, max(frames, 1)),
                                   point_bucket=cfg.point_bucket, image_size=(w, h)):  # fmt: skip
        _, is_ground = pipeline.ground_stage(chunk, cfg=cfg)
        prob = np.asarray(camera_prob_jit(camera, jnp.asarray(chunk.images)))
        g_all = np.asarray(is_ground)
        for b in range(real):
            if not chunk.has_image[b]:
                continue
            v = np.asarray(chunk.valid[b])
            p, inten = np.asarray(chunk.points[b])[v], np.asarray(chunk.intensity[b])[v]
            g = g_all[b][v]
            if cell_class is not None:
                ij, inside = (np.asarray(a) for a in
                              bev.cell_indices(p, np.ones(len(p), bool), grid=cfg.grid))
                ij = np.maximum(ij, 0)
                pc = np.where(inside, cell_class[ij[:, 0], ij[:, 1]], 0)
            else:
                pc = np.zeros(len(p), np.int32)
            labels.append(pseudo_labels(p, inten, g, np.asarray(chunk.P[b]), (w, h),
                                        point_class=pc, camera_prob=prob[b]))  # fmt: skip
            images.append(np.asarray(chunk.images[b]))
            pts_list.append((p, inten, g, np.asarray(chunk.P[b])))
    return SiteData(np.stack(images), np.stack(labels), pts_list,
                    tuple(r.frame_id for r in paired[: len(images)]))


def agreement_of(camera: segment.SegNet, site: SiteData, *, min_confidence: float) -> dict:
    """``irujax.agreement.scores`` of ``camera`` on the site's frames."""
    from irujax.stages import project

    hist = agreement.empty_histogram()
    for k in range(0, len(site.images), 4):
        cmap = segment.segment_camera(camera, jnp.asarray(site.images[k:k + 4]),
                                       min_confidence=min_confidence)  # fmt: skip
        for b, (p, inten, g, P) in enumerate(site.points[k:k + 4]):
            cls, _ = project.camera_classes(p, g, P, cmap[b])
            paint = agreement.lidar_paint(p, inten, g)
            hist += np.asarray(agreement.histogram(p, paint, cls), np.int64)
    return agreement.scores(hist)


def label_stats(labels: np.ndarray) -> dict:
    """Pixels per pseudo-label value over the site's frames."""
    names = {0: "background", 1: "lane_divider", 2: "stop_line", 3: "ped_crossing",
             IGNORE: "ignored"}  # fmt: skip
    return {names[k]: int(np.sum(labels == k)) for k in names}


def segnet_config(meta: dict, *, init_from: str, steps: int, batch_size: int, lr: float,
                  seed: int, paint_weight: float = 1.0) -> Any:  # fmt: skip
    """The ``irujax.training.config.SegNetConfig`` of a fine-tuning run of the network ``meta``
    describes (its own training config when it has one); ``paint_weight`` multiplies the
    cross-entropy weight of the three paint classes (pseudo-labelled paint pixels are few)."""
    from irujax import config as cfglib
    from irujax.training.config import SegNetConfig

    base = (meta.get("training") or {}).get("config")
    if base:
        cfg = cfglib.from_dict(SegNetConfig, base, where="meta.json")
    else:
        w, h = meta["input_size"]
        cfg = cfglib.from_dict(SegNetConfig, {
            "model": meta["architecture"], "modality": "camera", meta["architecture"]: meta["sizes"],
            "data": {"image_width": w, "image_height": h}}, where="meta.json")  # fmt: skip
    w = cfg.loss.class_weights
    loss = dataclasses.replace(cfg.loss, class_weights=(w[0], *(paint_weight * v for v in w[1:])))
    return dataclasses.replace(cfg, init_from=init_from, steps=steps, batch_size=batch_size, loss=loss,
                               lr=lr, seed=seed, lr_decay_at=(0.8,), eval_every=10**9,
                               checkpoint_every=max(1, min(cfg.checkpoint_every, steps)),
                               log_every=max(1, min(10, steps)))  # fmt: skip


def fine_tune(model, cfg, site: SiteData, workdir: Path, *, resume: bool,
              time_budget_s: float | None, on_step=None) -> tuple[Any, int, float]:  # fmt: skip
    """Trains ``model`` (an NNX module) on the site's pseudo-labels for ``cfg.steps`` steps
    (fewer when ``time_budget_s`` runs out: the run then stops with its state saved);
    returns ``(model, steps done, wall seconds)``. Batches are
    ``irujax.training.steps.batch_indices`` of the frames, as in ``python -m train.segnet``; the state is saved by its orbax manager."""
    from flax import nnx

    from irujax.training import steps as training

    t0 = time.time()
    tx = training.make_optimizer(cfg)
    opt = nnx.Optimizer(model, tx, wrt=nnx.Param)
    model_def, model_state = nnx.split(model)
    opt_def, opt_state = nnx.split(opt)
    devices = jax.devices()[:1]
    steps = training.make_steps(cfg, model_def, opt_def, devices)
    mngr = training.checkpoint_manager(workdir, cfg)
    start, wall_before = 0, 0.0
    latest = mngr.latest_step() if resume else None
    if latest is not None:
        model_state, opt_state, meta = training.restore_state(
            mngr, latest, model_state, opt_state, steps.replicated)
        start, wall_before = int(meta["step"]), float(meta["wall_time_s"])
        log.info("resumed at step %d", start)
    model_state = jax.device_put(model_state, steps.replicated)
    opt_state = jax.device_put(opt_state, steps.replicated)
    step = start
    for step in range(start + 1, cfg.steps + 1):
        idx = training.batch_indices(len(site.images), cfg.batch_size, cfg.seed, step - 1)
        x = jax.device_put(site.images[idx], steps.batch)
        y = jax.device_put(site.labels[idx], steps.batch)
        model_state, opt_state, terms = steps.train(
            model_state, opt_state, x, y, jax.device_put(jnp.int32(step - 1), steps.replicated))
        if on_step is not None:
            on_step(step, terms)
        done = step == cfg.steps
        out_of_time = time_budget_s is not None and time.time() - t0 >= time_budget_s
        if step % cfg.checkpoint_every == 0 or done or out_of_time:
            training.save_state(mngr, step, model_state, opt_state,
                          {"step": step, "wall_time_s": wall_before + time.time() - t0,
                           "data_position": step, "seed": cfg.seed})  # fmt: skip
        if out_of_time:
            break
    mngr.close()
    return nnx.merge(model_def, jax.device_get(model_state)), step, wall_before + time.time() - t0


def model_card(meta: dict) -> str:
    """``MODEL_CARD.md`` of an adapted network."""
    a = meta["adaptation"]
    before, after = a["agreement_before"], a["agreement_after"]

    def pct(v):
        return "n/a" if v is None else f"{100 * v:.1f} %"

    return f"""# {meta['architecture']} — camera network adapted to one site (irujax adapt)

Fine-tuned without labels by `{a['command']}` from `{a['init_from']}`, on LiDAR paint
pseudo-labels of the site's own frames (`irujax.adapt`); no external weights or labels.

| | |
|---|---|
| site | {a['intersection'] or '-'} sequence {a['sequence_id'] or '-'} ({a['data_dir']}) |
| frames | {len(a['frames'])} paired frames |
| steps | {a['steps']} of {a['planned_steps']} (batch {a['batch_size']}, lr {a['lr']}) |
| wall time | {a['wall_time_s']} s on {a['device']} |
| pseudo-label pixels | {json.dumps(a['label_pixels'])} |

Cross-modal agreement on those frames (`irujax.agreement`):

| | before | after |
|---|---|---|
| camera paint on LiDAR paint | {pct(before['camera_supported'])} | {pct(after['camera_supported'])} |
| LiDAR paint the camera calls paint | {pct(before['lidar_supported'])} | {pct(after['lidar_supported'])} |

Agreement is measured on the frames it was trained on: it says the camera now sees the
paint where the LiDAR does, not that the map is better. Compare maps with `irujax map
--camera-model <this directory>` against the shipped network before relying on it.
"""


def adapt_site(seq, data_dir: Path, *, camera_model: str, bev_model: str, frames: int,
               steps: int, batch_size: int, lr: float, paint_weight: float, seed: int,
               checkpoint_every: int, time_budget: float | None, workdir: Path, resume: bool,
               command: str, on_step=None) -> tuple[Any, dict]:
    """Fine-tunes the camera network ``camera_model`` on one sequence's LiDAR paint
    pseudo-labels (see the module docstring); returns ``(the tuned NNX model, its meta.json
    content)``, the meta with an ``adaptation`` record (site, frames, steps, agreement before
    and after). The train state is kept in ``workdir``; ``on_step(step, steps, terms)`` is
    called after every optimizer step."""
    from irujax import atomic, mapping, models
    from irujax.config import to_dict
    from irujax.errors import ConfigError, IrujaxError

    cfg = pipeline.PipelineConfig()
    if camera_model == mapping.DEFAULT_MODEL:
        model, meta = models.load_default("camera")
        init_from = "default"
    else:
        model, meta = models.load(camera_model)
        init_from = str(camera_model)
    if meta.get("modality") != "camera":
        raise ConfigError(f"checkpoint is a {meta.get('modality')} network, not a camera one",
                          path=camera_model, field="--camera-model")  # fmt: skip
    camera = segment.split_network(model, meta)
    bev_net = mapping.load_network(bev_model, "bev")
    site = collect(seq.records, cfg, camera, bev_net, frames=frames)
    if len(site.images) == 0:
        raise IrujaxError("no paired frame could be read", path=seq.side_root, field="frames")
    stats = label_stats(site.labels)
    if stats["lane_divider"] + stats["stop_line"] + stats["ped_crossing"] == 0:
        raise IrujaxError("the LiDAR found no paint to learn from (no ground return "
                          "brighter than 4x its range ring's median lands in the images)",
                          path=seq.side_root, field="frames")  # fmt: skip
    log.info("pseudo-labels over %d frames: %s", len(site.images), stats)
    paint_px = stats["lane_divider"] + stats["stop_line"] + stats["ped_crossing"]
    if paint_px < 0.01 * (paint_px + stats["background"]):
        log.warning("only %d of %d pseudo-labelled pixels are paint: the LiDAR sees little "
                    "paint here (its intensity saturates or compresses the contrast), so the "
                    "network will mostly learn background; compare the maps before using it",
                    paint_px, paint_px + stats["background"])  # fmt: skip
    before = agreement_of(camera, site, min_confidence=cfg.camera.min_confidence)
    tcfg = segnet_config(meta, init_from=init_from, steps=steps,
                               batch_size=min(batch_size, len(site.images)), lr=lr,
                               seed=seed, paint_weight=paint_weight)  # fmt: skip
    tcfg = dataclasses.replace(tcfg, checkpoint_every=min(checkpoint_every, steps))
    workdir.mkdir(parents=True, exist_ok=True)
    run_cfg = {"segnet": to_dict(tcfg), "frames": list(site.frames),
               "data_dir": str(data_dir), "sequence_id": seq.sequence_id}  # fmt: skip
    if resume and (workdir / "config.json").exists():
        old = json.loads((workdir / "config.json").read_text())
        if old != run_cfg:
            raise ConfigError("this run's settings differ from the run in --workdir",
                              path=workdir / "config.json", field="--resume")  # fmt: skip
    atomic.write_json(workdir / "config.json", run_cfg)

    def progress(step, terms):
        if on_step is not None:
            on_step(step, tcfg.steps, terms)

    tuned, steps_done, wall = fine_tune(model, tcfg, site, workdir, resume=resume,
                                        time_budget_s=time_budget, on_step=progress)
    after_net = segment.split_network(tuned, meta)
    after = agreement_of(after_net, site, min_confidence=cfg.camera.min_confidence)
    new_meta = {k: v for k, v in meta.items() if k not in ("format", "stored_dtype")}
    new_meta["adaptation"] = {
        "command": command, "init_from": init_from, "data_dir": str(data_dir),
        "intersection": seq.intersection, "sequence_id": seq.sequence_id,
        "frames": list(site.frames), "steps": steps_done, "planned_steps": tcfg.steps,
        "batch_size": tcfg.batch_size, "lr": tcfg.lr, "seed": tcfg.seed,
        "wall_time_s": round(wall, 1), "device": str(jax.devices()[0].platform),
        "label_pixels": stats, "agreement_before": before, "agreement_after": after,
    }  # fmt: skip
    return tuned, new_meta


def write_checkpoint(directory: Path, tuned: Any, meta: dict) -> None:
    """Writes the adapted network as a checkpoint directory's files into ``directory`` (an
    existing, staged output directory), with its model card."""
    import os

    from irujax import models

    staged = models.save(directory / ".checkpoint", tuned, meta, store_dtype="float32",
                         files={"MODEL_CARD.md": model_card(meta)})  # fmt: skip
    for child in staged.iterdir():
        os.replace(child, directory / child.name)
    staged.rmdir()


def describe(meta: dict) -> str:
    """One line: where, how long, and the agreement before and after."""
    a = meta["adaptation"]
    before, after = a["agreement_before"], a["agreement_after"]
    pct = lambda v: "-" if v is None else f"{100 * v:.1f} %"  # noqa: E731
    return (f"adapted at {a['intersection'] or '-'} sequence {a['sequence_id'] or '-'}: "
            f"{a['steps']} steps on {len(a['frames'])} frames in {a['wall_time_s']:.0f} s; "
            f"agreement camera->LiDAR {pct(before['camera_supported'])} -> "
            f"{pct(after['camera_supported'])}, LiDAR->camera "
            f"{pct(before['lidar_supported'])} -> {pct(after['lidar_supported'])}")
