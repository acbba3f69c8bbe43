"""``train_and_evaluate(cfg, workdir)``: the training loop behind ``python -m train.segnet``.

Workdir layout::

    config.json        the resolved SegNetConfig (a resumed run must match it)
    checkpoints/<s>/   orbax CheckpointManager steps: model + optimizer state, step, wall time
    metrics.jsonl      one JSON line per logged step ({"step", "loss", ...}) and per evaluation
    cache/             generated samples (npz), unless data.cache_dir says otherwise
    model/             the exported network (irujax.models.load): meta.json, params/, MODEL_CARD.md

Data parallelism: one ``Mesh`` over all visible devices with axis ``"data"``; each global
batch is sharded on its batch axis, parameters and optimizer state are replicated, and the
step is one ``jax.jit`` whose reductions XLA turns into cross-device all-reduces. The same code
runs on one device. The batch size must divide by the device count.

Determinism: parameters come from ``nnx.Rngs(seed)``, batch ``s`` from
``batch_indices(n, B, seed, s)``, augmentation from ``fold_in(key(seed), s)`` split per
sample of the global batch. Nothing depends on how many steps ran before in this process, so
a run resumed from a checkpoint repeats exactly the computations of an uninterrupted one.
"""

import dataclasses
import functools
import json
import logging
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import nnx

from irujax import models
from irujax import config as cfglib
from irujax.atomic import write_json, write_text
from irujax.errors import ConfigError, MissingDataError, OutputExistsError
from irujax.types import CLASS_NAMES, NUM_CLASSES
from irujax.training import losses
from irujax.training.config import SegNetConfig
from irujax.training.steps import (Steps, batch_indices, checkpoint_manager, init_member,
                                  init_path, initial_model, make_model, make_optimizer,
                                  make_steps, restore_state, save_state)
from train import data

log = logging.getLogger(__name__)


def evaluate_split(steps: Steps, model_state, split: data.SampleArrays, batch_size: int
                   ) -> dict[str, Any]:
    """Confusion matrix over ``split`` and the map-class IoUs (``losses.map_class_miou``)."""
    cm = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    for idx in data.pad_batches(len(split), batch_size):
        real = idx >= 0
        x = split.inputs[np.where(real, idx, 0)]
        y = split.labels[np.where(real, idx, 0)].copy()
        y[~real] = losses.IGNORE
        cm += np.asarray(steps.evaluate(model_state, jax.device_put(x, steps.batch),
                                        jax.device_put(y, steps.batch)), np.int64)
    out = losses.map_class_miou(cm)
    out["confusion"] = cm.tolist()
    out["samples"] = len(split)
    return out


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------


def _check_workdir(cfg: SegNetConfig, workdir: Path, resume: bool) -> None:
    cfg_path = workdir / "config.json"
    has_ckpt = (workdir / "checkpoints").is_dir() and any((workdir / "checkpoints").iterdir())
    if not resume and (has_ckpt or (workdir / "model").exists()):
        raise OutputExistsError("holds a previous run; pass --resume to continue it or choose "
                                "another --workdir", path=workdir)
    if resume and cfg_path.is_file():
        saved = cfglib.from_dict(SegNetConfig, json.loads(cfg_path.read_text()),
                                 where=str(cfg_path))
        if saved != cfg:
            a, b = cfglib.to_dict(saved), cfglib.to_dict(cfg)
            diff = _dict_diff(a, b)
            raise ConfigError(f"differs from the run being resumed: {', '.join(diff)}",
                              path=cfg_path)


def _dict_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _dict_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k} ({va!r} -> {vb!r})")
    return out


def describe_devices(devices) -> str:
    kinds = sorted({d.device_kind for d in devices})
    return f"{len(devices)} x {'/'.join(kinds)} ({devices[0].platform}), jax {jax.__version__}"


def train_and_evaluate(
    cfg: SegNetConfig,
    workdir: str | Path,
    *,
    resume: bool = False,
    stop_at: int | None = None,
    time_limit_s: float | None = None,
    time_budget_s: float | None = None,
    command: str | None = None,
    on_step: Callable[[int, dict | None], None] | None = None,
    on_data: Callable[[str, int, int], None] | None = None,
    devices: list | None = None,
    export_now: bool = False,
) -> dict[str, Any]:
    """Trains ``cfg`` in ``workdir`` (see the module docstring); returns a summary dict.

    Args:
      cfg: the resolved config.
      workdir: run directory (created).
      resume: continue from the latest checkpoint in ``workdir`` (its config.json must equal
        ``cfg``); without it a workdir that holds a run is refused.
      stop_at: stop after this global step (checkpoint saved): a planned interruption.
      time_limit_s: stop (checkpoint saved) once this much wall time has passed in this call.
      time_budget_s: finish *within* this much wall time (data and compilation included):
        after the data is loaded, a few probe steps measure the step time, and ``cfg.steps``
        is lowered to what fits (the learning-rate schedule follows the new count; the
        resolved config records it, so ``--steps N`` reproduces the run). ``eval_every`` and
        ``checkpoint_every`` keep their values, capped at the new count. Fresh runs only.
      command: the command line recorded in the model card.
      on_step: called ``on_step(step_done, metrics_or_None)`` after every step; metrics (host
        floats) come every ``cfg.log_every`` steps and on the last one.
      on_data: called ``on_data(split, scenes_done, scenes_total)`` while samples load.
      devices: devices of the data-parallel mesh (default: all of ``jax.devices()``).
      export_now: with ``resume``: export the latest checkpoint's network as the run's
        ``model/`` without training further (a run ended before ``cfg.steps``; its meta and
        model card give the step and the planned steps). The training split is not loaded
        (nor generated where its cache is gone); its size is the config's.

    Returns:
      ``{"finished", "step", "val", "wall_time_s", "model_dir"}`` (``val`` and ``model_dir``
      only once training has reached ``cfg.steps``).
    """
    from irujax.runtime import enable_compilation_cache

    t_start = time.time()
    if not jax.config.jax_compilation_cache_dir:  # keep a cache the caller set up
        enable_compilation_cache()
    workdir = Path(workdir)
    if export_now and not resume:
        raise ConfigError("exports the latest checkpoint of a run: give --resume too",
                          field="--export-now")
    _check_workdir(cfg, workdir, resume)
    workdir.mkdir(parents=True, exist_ok=True)
    write_json(workdir / "config.json", cfglib.to_dict(cfg))
    log.info("config: %s", json.dumps(cfglib.to_dict(cfg)))

    devices = list(devices if devices is not None else jax.devices())
    if cfg.batch_size % len(devices):
        raise ConfigError(f"{cfg.batch_size} does not divide over {len(devices)} devices",
                          field="batch_size")
    eval_bs = cfg.eval_batch_size or cfg.batch_size
    if eval_bs % len(devices):
        raise ConfigError(f"{eval_bs} does not divide over {len(devices)} devices",
                          field="eval_batch_size")

    cache = Path(cfg.data.cache_dir) if cfg.data.cache_dir else workdir / "cache"
    if export_now:  # nothing is trained: the training samples are neither read nor made
        train_set = None
        n_train = cfg.data.train_shards * cfg.data.samples_per_shard
    else:
        train_set = data.load_split(cfg, "train", cache,
                                    progress=on_data and functools.partial(on_data, "train"))
        n_train = len(train_set)
    val_set = data.load_split(cfg, "val", cache,
                              progress=on_data and functools.partial(on_data, "val"))
    log.info("data: %d training and %d validation samples", n_train, len(val_set))
    data_time = time.time() - t_start

    if time_budget_s is not None and not resume:
        cfg = _fit_steps_to_budget(cfg, devices, time_budget_s - (time.time() - t_start),
                                   train_set)  # fmt: skip
        write_json(workdir / "config.json", cfglib.to_dict(cfg))
    tx = make_optimizer(cfg)
    mngr = checkpoint_manager(workdir, cfg)
    start, wall_before = 0, 0.0
    latest = mngr.latest_step() if resume else None
    if latest is not None:
        abs_model, abs_opt = nnx.eval_shape(
            lambda: (lambda m: (m, nnx.Optimizer(m, tx, wrt=nnx.Param)))(make_model(cfg)))
        model_def, abs_model_state = nnx.split(abs_model)
        opt_def, abs_opt_state = nnx.split(abs_opt)
        steps = make_steps(cfg, model_def, opt_def, devices)
        model_state, opt_state, meta = restore_state(mngr, latest, abs_model_state, abs_opt_state,
                                                steps.replicated)
        start, wall_before = int(meta["step"]), float(meta["wall_time_s"])
        log.info("resumed at step %d", start)
    elif export_now:
        raise MissingDataError("no checkpoint to export", path=workdir / "checkpoints",
                               field="--export-now")
    else:
        model = initial_model(cfg)
        opt = nnx.Optimizer(model, tx, wrt=nnx.Param)
        model_def, model_state = nnx.split(model)
        opt_def, opt_state = nnx.split(opt)
        steps = make_steps(cfg, model_def, opt_def, devices)
        model_state = jax.device_put(model_state, steps.replicated)
        opt_state = jax.device_put(opt_state, steps.replicated)
    _truncate_metrics(workdir / "metrics.jsonl", start)

    def wall() -> float:
        return wall_before + (time.time() - t_start)

    def checkpoint(step: int) -> None:
        save_state(mngr, step, model_state, opt_state, {"step": step, "wall_time_s": wall(),
                                                         "data_position": step, "seed": cfg.seed})

    end = cfg.steps if stop_at is None else min(cfg.steps, stop_at)
    if export_now:
        end = start
    step = start
    last_val = None
    for step in range(start + 1, end + 1):
        idx = batch_indices(len(train_set), cfg.batch_size, cfg.seed, step - 1)
        x = jax.device_put(train_set.inputs[idx], steps.batch)
        y = jax.device_put(train_set.labels[idx], steps.batch)
        model_state, opt_state, terms = steps.train(
            model_state, opt_state, x, y, jax.device_put(jnp.int32(step - 1), steps.replicated))
        metrics = None
        if step % cfg.log_every == 0 or step == end:
            metrics = {k: float(v) for k, v in terms.items()}
            _append(workdir / "metrics.jsonl", {"step": step, **metrics})
        if step % cfg.eval_every == 0 and step != cfg.steps:
            last_val = evaluate_split(steps, model_state, val_set, eval_bs)
            _append(workdir / "metrics.jsonl", {"step": step, "val": _brief(last_val)})
            log.info("step %d: val mIoU %s", step, last_val["miou"])
        if on_step is not None:
            on_step(step, metrics)
        if step % cfg.checkpoint_every == 0 and step != end:
            checkpoint(step)
        if time_limit_s is not None and time.time() - t_start >= time_limit_s:
            end = step
            break
    if step != start:
        checkpoint(step)
    mngr.close()
    summary: dict[str, Any] = {"finished": step >= cfg.steps, "step": step,
                               "wall_time_s": wall()}
    if step < cfg.steps and not export_now:
        log.info("stopped at step %d of %d; continue with --resume", step, cfg.steps)
        return summary

    # Export: round to the stored dtype first, so the reported metrics are the shipped net's.
    store = jnp.dtype(cfg.export_dtype)
    rounded = jax.tree.map(
        lambda a: a.astype(store).astype(a.dtype) if jnp.issubdtype(a.dtype, jnp.floating)
        else a, model_state)
    val = evaluate_split(steps, rounded, val_set, eval_bs)
    _append(workdir / "metrics.jsonl", {"step": step, "val": _brief(val), "final": True})
    model = nnx.merge(model_def, jax.device_get(rounded))
    meta = export_meta(cfg, step=step, wall_time_s=wall(), val=val, devices=devices,
                       command=command, n_train=n_train, data_time_s=data_time,
                       init=init_provenance(cfg))
    model_dir = models.save(workdir / "model", model, meta, store_dtype=cfg.export_dtype,
                            files={"MODEL_CARD.md": model_card(meta)}, force=True)
    write_json(workdir / "metrics.json", {"step": step, "val": val, "wall_time_s": wall()})
    summary.update(val=val, model_dir=str(model_dir))
    return summary


def _fit_steps_to_budget(cfg: SegNetConfig, devices, budget_s: float, train_set,
                         probe_steps: int = 12) -> SegNetConfig:  # fmt: skip
    """``cfg`` with ``steps`` lowered so that training, the evaluations and the export fit in
    ``budget_s`` seconds, from the time of ``probe_steps`` throw-away steps (the first two,
    which compile, are left out of the rate). The real run then compiles once more."""
    t0 = time.time()
    model = make_model(cfg)
    opt = nnx.Optimizer(model, make_optimizer(cfg), wrt=nnx.Param)
    model_def, model_state = nnx.split(model)
    opt_def, opt_state = nnx.split(opt)
    steps = make_steps(cfg, model_def, opt_def, devices)
    model_state = jax.device_put(model_state, steps.replicated)
    opt_state = jax.device_put(opt_state, steps.replicated)
    t_timed = None
    for k in range(probe_steps):
        if k == 2:
            jax.block_until_ready(model_state)
            t_timed = time.time()
        idx = batch_indices(len(train_set), cfg.batch_size, cfg.seed, k)
        x = jax.device_put(train_set.inputs[idx], steps.batch)
        y = jax.device_put(train_set.labels[idx], steps.batch)
        model_state, opt_state, _ = steps.train(
            model_state, opt_state, x, y, jax.device_put(jnp.int32(k), steps.replicated))
    jax.block_until_ready(model_state)
    per_step = (time.time() - t_timed) / (probe_steps - 2)
    compile_s = t_timed - t0
    new = _steps_in_budget(cfg, budget_s, time.time() - t0, compile_s, per_step)
    log.info("time budget: %.3f s/step, compile %.1f s, %d of %d steps fit",
             per_step, compile_s, new, cfg.steps)  # fmt: skip
    if new < min(10, cfg.steps):
        raise ConfigError(f"only {new} steps fit in the time budget ({per_step:.3f} s/step)",
                          field="--time-budget")  # fmt: skip
    return _with_steps(cfg, new)


def _steps_in_budget(cfg: SegNetConfig, budget_s: float, spent_s: float, compile_s: float,
                     per_step: float) -> int:  # fmt: skip
    """How many of ``cfg.steps`` fit in what is left of ``budget_s`` after ``spent_s`` of
    probing, at ``per_step`` seconds a step: the real run compiles again (train and eval
    steps), each evaluation costs about 20 steps, and a tenth of the budget is a margin."""
    left = budget_s - spent_s - 2.0 * compile_s - 0.1 * budget_s
    # the evaluations of the steps that would fit without them: at least as many as the
    # steps that do fit will run, so the fit stays inside the budget
    evals = min(cfg.steps, max(1, int(left / per_step))) // cfg.eval_every
    fit = max(1, int((left - 20.0 * per_step * (evals + 1)) / per_step))
    return min(cfg.steps, fit)


def _with_steps(cfg: SegNetConfig, steps: int) -> SegNetConfig:
    """``cfg`` cut to ``steps``: the intervals keep their meaning in steps (a large --steps
    left for the budget to cut must not turn "evaluate every 1000 steps" into "every 11"),
    at most the whole run."""
    return dataclasses.replace(
        cfg, steps=steps,
        eval_every=min(cfg.eval_every, steps),
        checkpoint_every=min(cfg.checkpoint_every, steps),
    )  # fmt: skip


def _brief(val: dict) -> dict:
    return {"miou": val["miou"], "iou": val["iou"]}


def _append(path: Path, record: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(record) + "\n")


def _truncate_metrics(path: Path, step: int) -> None:
    """Drops records after ``step`` (left by an interrupted run that is being resumed)."""
    if not path.is_file():
        return
    keep = [ln for ln in path.read_text().splitlines()
            if ln.strip() and json.loads(ln)["step"] <= step]
    write_text(path, "".join(k + "\n" for k in keep))


# --------------------------------------------------------------------------------------------
# Export metadata and the model card
# --------------------------------------------------------------------------------------------


def init_provenance(cfg: SegNetConfig) -> dict[str, Any] | None:
    """What ``cfg.init_from`` names, from its meta.json: the path as given, and how that
    network was trained (command, steps, batch size, samples, device; None where its record
    lacks one). None without ``init_from``. Read when the run exports, so a fine-tuned
    network's card says which network it started from even after ``default`` has changed."""
    if not cfg.init_from:
        return None
    try:
        meta = json.loads((init_path(cfg) / "meta.json").read_text())
    except (OSError, ValueError):
        meta = {}
    if meta.get("architecture") == "ensemble":  # initial_model takes the matching member
        i = init_member(cfg, meta)
        meta = meta["member_meta"][i] if i is not None else {}
    tr = meta.get("training", {}) if isinstance(meta, dict) else {}
    return {"from": cfg.init_from, **{k: tr.get(k) for k in
                                      ("command", "steps", "batch_size", "train_samples",
                                       "device")}}


def export_meta(cfg: SegNetConfig, *, step: int, wall_time_s: float, val: dict, devices,
                command: str | None, n_train: int, data_time_s: float = 0.0,
                init: dict[str, Any] | None = None) -> dict[str, Any]:
    """The exported network's meta.json; ``init`` is ``init_provenance(cfg)`` (recorded under
    ``training.init`` when the run started from another network)."""
    early = {"planned_steps": cfg.steps} if step < cfg.steps else {}  # --export-now
    started = {"init": init} if init else {}
    return {
        "architecture": cfg.model,
        "sizes": cfg.sizes,
        "modality": cfg.modality,
        "in_channels": cfg.in_channels,
        "num_classes": NUM_CLASSES,
        "class_names": list(CLASS_NAMES),
        "input_size": list(cfg.input_size),
        "grid": dataclasses.asdict(cfg.data.grid) if cfg.modality == "bev" else None,
        "stored_dtype": cfg.export_dtype,
        "preprocess": ("irujax.models.preprocess_camera" if cfg.modality == "camera"
                       else "irujax.stages.bev.network_input"),
        "bev_input": cfg.bev_input if cfg.modality == "bev" else None,
        "training": {
            "command": command,
            "seed": cfg.seed,
            "steps": step,
            **early,
            "batch_size": cfg.batch_size,
            "train_samples": n_train,
            "device": describe_devices(devices),
            "wall_time_s": round(wall_time_s, 1),
            "data_time_s": round(data_time_s, 1),
            "python": platform.python_version(),
            **started,
            "config": cfglib.to_dict(cfg),
        },
        "metrics": {"split": "validation (held-out training-generator scenes)",
                    "samples": val["samples"], "miou": val["miou"], "iou": val["iou"]},
    }


def model_card(meta: dict[str, Any]) -> str:
    """``MODEL_CARD.md`` text for an exported network (or an ensemble of them:
    ``ensemble_card``)."""
    if meta.get("architecture") == "ensemble":
        return ensemble_card(meta)
    tr, mt = meta["training"], meta["metrics"]
    c = tr["config"]
    d = c["data"]

    def fmt(v):
        return "n/a" if v is None else f"{v:.3f}"

    rows = "\n".join(f"| {k} | {fmt(v)} |" for k, v in mt["iou"].items())
    planned = (f" of {tr['planned_steps']} planned: exported early with --export-now, the "
               "learning-rate schedule as planned up to there" if tr.get("planned_steps") else "")
    origin = ("Produced by irujax's own training command; no pretrained weights were used."
              if not c.get("init_from") else
              f"Fine-tuned by irujax's own training command from `{c['init_from']}` (an irujax "
              "network: `init_from`); no external pretrained weights were used.")
    init = tr.get("init")
    if init and init.get("steps") is not None:
        origin += (f" That network was trained {init['steps']} steps at batch "
                   f"{init.get('batch_size')} on {init.get('train_samples')} samples on "
                   f"{init.get('device')}: `{init.get('command')}`.")
    optimiser = (f"AdamW lr {c['lr']} (x{c['lr_decay']} at {c['lr_decay_at']} of training), "
                 f"betas ({c['b1']}, {c['b2']}), weight decay {c['weight_decay']}")
    wall = (f"{tr['wall_time_s']} s in all runs of the command; {tr.get('data_time_s', 0)} s "
            f"of the last one loaded or generated samples")
    if meta["modality"] == "camera":
        inp = (f"RGB resized to {meta['input_size'][0]} x {meta['input_size'][1]}, "
               f"`irujax.models.preprocess_camera`")
    else:
        g = meta["grid"]
        kind = meta.get("bev_input") or "intensity"
        what = ("`irujax.stages.bev.bev_image`" if kind == "intensity" else
                f"`irujax.stages.bev.network_input` ({kind!r}: `irujax.stages.ring_contrast`)")
        inp = (f"{what} on a {g['nx']} x {g['ny']} grid of {g['cell']} m cells "
               f"(x from {g['x_min']} m, y from {g['y_min']} m)")
    if d["source"] == "sim":
        frames = (f", BEV frames per sample {d['bev_frames']} by shard"
                  if meta["modality"] == "bev" else "")
        if meta["modality"] == "bev" and d.get("bev_ignore_empty"):
            frames += ("; cells without a LiDAR return are ignored (the loss and the "
                       "validation mIoU count only cells with returns)")
        data_line = (f"`irujax.sim.training` shards i in [0, {d['train_shards']}) x "
                     f"{d['samples_per_shard']} samples (scenes `training_seed(i * 2**20 + k)`)"
                     f"{frames}; validation shards i in [{d['val_first']}, "
                     f"{d['val_first'] + d['val_shards']}) x {d['val_samples_per_shard']}. "
                     f"No benchmark intersection was used.")
    else:
        data_line = (f"synthetic stripes-on-noise ({d['train_shards']} x "
                     f"{d['samples_per_shard']} samples); NOT a usable road model.")
    return f"""# {meta['architecture']} — {meta['modality']} segmentation network (irujax)

{origin}

| | |
|---|---|
| command | `{tr['command'] or 'train.trainer.train_and_evaluate'}` |
| seed | {tr['seed']} |
| steps | {tr['steps']}{planned} (batch {tr['batch_size']}, {tr['train_samples']} training samples) |
| optimiser | {optimiser} |
| device | {tr['device']} |
| wall time | {wall} |
| input | {inp} |
| classes | {', '.join(meta['class_names'])} |
| sizes | `{json.dumps(meta['sizes'])}` |
| stored weights | {meta.get('stored_dtype', 'float32')} |

Data: {data_line}

## Validation ({mt['split']}, {mt['samples']} samples)

mIoU over the three map classes: **{fmt(mt['miou'])}**

| class | IoU |
|---|---|
{rows}

Benchmark numbers (the 7 simulated intersections) come from `python -m eval.segnet
--checkpoint <this directory> --modality {meta['modality']}`, which only evaluates.
"""


def _miou(meta: dict[str, Any]) -> str:
    miou = (meta.get("metrics") or {}).get("miou")
    return "n/a" if miou is None else f"{miou:.3f}"


def ensemble_card(meta: dict[str, Any]) -> str:
    """``MODEL_CARD.md`` text for an ensemble checkpoint (``python -m train.ensemble``): how
    it combines, then each member's own card, its headings one level down."""
    members = meta["member_meta"]
    kinds = [m.get("bev_input") or "intensity" for m in members]
    rows = "\n".join(
        f"| {i} | {m['architecture']} | {k} | {m['in_channels']} | "
        f"{_miou(m)} |" for i, (m, k) in enumerate(zip(members, kinds)))

    def member_card(i: int, m: dict[str, Any]) -> str:
        if "training" not in m or "metrics" not in m:
            return (f"## Member {i}: {m['architecture']} — {m['modality']} network\n\n"
                    "Its meta.json records no training run.\n")
        return "\n".join(("#" + line) if line.startswith("#") else line
                         for line in model_card(m).splitlines()).replace(
            "# ", f"# Member {i}: ", 1) + "\n"

    cards = "\n".join(member_card(i, m) for i, m in enumerate(members))
    asm = meta.get("assembled") or {}
    return f"""# ensemble — {meta['modality']} segmentation network (irujax)

{len(members)} networks read one input, each its own channels of it (the members' inputs
concatenated in member order: `{meta.get('bev_input') or 'n/a'}`), and the ensemble's class
probability is the mean of theirs (`irujax.models.ensemble`). Assembled from trained irujax
networks by `{asm.get('command') or 'python -m train.ensemble'}`; no external pretrained
weights were used.

| member | architecture | input | channels | validation mIoU (its own split) |
|---|---|---|---|---|
{rows}

Stored weights: {meta.get('stored_dtype', 'float32')}. The members' validation splits differ
when they were trained on different data; the ensemble itself is evaluated by the map suites
(`python -m eval.benchmark`), not by one split.

{cards}"""
