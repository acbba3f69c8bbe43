"""The training loop: smoke runs of every model, save/restore, exact resume, determinism,
learning on a trivial problem, the data-parallel step, the CLI."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest
from flax import nnx

from irujax.training import steps as training_steps
from irujax import models
from irujax.errors import ConfigError, MissingDataError
from tests.conftest import REPO_ROOT
from tests.train.conftest import tiny_cfg
from train import data, segnet, trainer
from irujax.training.config import UNetSize


def _checkpoint_params(workdir, cfg, step=None):
    """The model parameters stored in ``workdir``'s train-state checkpoint (float32)."""
    mngr = training_steps.checkpoint_manager(workdir, cfg)
    step = mngr.latest_step() if step is None else step
    tx = training_steps.make_optimizer(cfg)
    abs_model, abs_opt = nnx.eval_shape(
        lambda: (lambda m: (m, nnx.Optimizer(m, tx, wrt=nnx.Param)))(training_steps.make_model(cfg)))
    _, ms = nnx.split(abs_model)
    _, os_ = nnx.split(abs_opt)
    sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    ms, os_, meta = training_steps.restore_state(mngr, step, ms, os_, sharding)
    mngr.close()
    return nnx.to_pure_dict(ms), nnx.to_pure_dict(os_), meta


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.mark.parametrize("model,modality", [
    # the slowest to compile (62 s of CI): the trainer path is the U-Net's, PIDNet's own
    # training heads are test_architectures.py's; the full matrix runs under -m slow
    pytest.param("pidnet", "camera", marks=pytest.mark.slow),
    ("unet", "bev"),
    pytest.param("vit_adapter", "camera", marks=pytest.mark.slow),
])
def test_two_steps_save_restore_export(tmp_path, model, modality):
    """Two steps; the train-state checkpoint restores to the exported network exactly, and
    the exported network reproduces the validation metrics the run reported."""
    cfg = tiny_cfg(model, modality, export_dtype="float32")
    summary = trainer.train_and_evaluate(cfg, tmp_path, command="test")
    assert summary["finished"] and summary["step"] == 2
    params, _, meta = _checkpoint_params(tmp_path, cfg)
    assert meta["step"] == 2
    loaded, lmeta = models.load(tmp_path / "model")
    assert lmeta["architecture"] == model and lmeta["modality"] == modality
    got = _leaves(nnx.to_pure_dict(nnx.state(loaded)))
    want = _leaves(params)
    assert len(got) == len(want)
    assert all(np.array_equal(a, b) for a, b in zip(got, want, strict=True))
    # the exported model gives the metrics reported by the run
    from train import data

    val = data.load_split(cfg, "val", tmp_path / "cache")
    g, s = nnx.split(loaded)
    steps = training_steps.make_steps(cfg, g, None, jax.devices()[:1])
    again = trainer.evaluate_split(steps, s, val, cfg.batch_size)
    assert again["confusion"] == summary["val"]["confusion"]
    card = (tmp_path / "model" / "MODEL_CARD.md").read_text()
    assert "seed | 0" in card and "steps | 2" in card and "mIoU" in card
    assert json.loads((tmp_path / "config.json").read_text())["model"] == model


@pytest.mark.slow  # 42 s of CI; resuming is also exercised by --export-now and the config check
def test_interrupted_run_resumes_to_the_same_result_bitwise(tmp_path):
    """4 steps straight == 2 steps, stop, resume for 2 more: parameters, optimizer state and
    logged losses are bitwise equal (same compiled step, same inputs, same keys)."""
    cache = str(tmp_path / "cache")
    cfg = tiny_cfg("unet", cache_dir=cache, steps=4, checkpoint_every=2)
    trainer.train_and_evaluate(cfg, tmp_path / "a")
    first = trainer.train_and_evaluate(cfg, tmp_path / "b", stop_at=2)
    assert not first["finished"] and first["step"] == 2
    assert not (tmp_path / "b" / "model").exists()
    trainer.train_and_evaluate(cfg, tmp_path / "b", resume=True)
    pa, oa, _ = _checkpoint_params(tmp_path / "a", cfg, 4)
    pb, ob, _ = _checkpoint_params(tmp_path / "b", cfg, 4)
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(pa), _leaves(pb), strict=True))
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(oa), _leaves(ob), strict=True))

    def losses(run):
        text = (tmp_path / run / "metrics.jsonl").read_text()
        recs = [json.loads(ln) for ln in text.splitlines()]
        return [(r["step"], r["loss"]) for r in recs if "loss" in r]

    assert losses("a") == losses("b") and len(losses("a")) == 4
    # a different seed is a different run
    trainer.train_and_evaluate(tiny_cfg("unet", cache_dir=cache, steps=4, seed=1),
                               tmp_path / "c")
    pc, _, _ = _checkpoint_params(tmp_path / "c", cfg, 4)
    assert not all(np.array_equal(a, b) for a, b in zip(_leaves(pa), _leaves(pc), strict=True))


def test_loss_decreases_on_a_trivial_problem(tmp_path):
    cfg = tiny_cfg("unet", steps=40, batch_size=4, lr=5e-3, log_every=1, eval_every=1000,
                   checkpoint_every=1000, lr_decay_at=(1.0,),
                   data={"augment": False, "samples_per_shard": 4},
                   unet=UNetSize(base=8, depth=2, max_width=32))
    summary = trainer.train_and_evaluate(cfg, tmp_path)
    recs = [json.loads(ln) for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    loss = [r["loss"] for r in recs if "loss" in r]
    assert np.mean(loss[-5:]) < 0.6 * np.mean(loss[:5])
    assert summary["val"]["miou"] > 0.2


_SHARDED = textwrap.dedent("""
    import jax, numpy as np
    from flax import nnx
    for k, v in {cache_cfg}.items():
        jax.config.update(k, v)
    jax.config.update("jax_numpy_dtype_promotion", "strict")
    from tests.train.conftest import tiny_cfg
    from train import data, trainer
    assert len(jax.devices()) == 4, jax.devices()
    cfg = tiny_cfg("unet", batch_size=4)
    train = data.load_split(cfg, "train", "{cache}")
    model = training_steps.make_model(cfg)
    opt = nnx.Optimizer(model, training_steps.make_optimizer(cfg), wrt=nnx.Param)
    md, ms0 = nnx.split(model)
    od, os0 = nnx.split(opt)
    ms0, os0 = jax.device_get((ms0, os0))  # host copies: the step donates its inputs
    def run(devices):
        steps = training_steps.make_steps(cfg, md, od, devices)
        ms, os_ = jax.device_put((ms0, os0), steps.replicated)
        losses = []
        for s in range(3):
            idx = training_steps.batch_indices(len(train), cfg.batch_size, cfg.seed, s)
            x = jax.device_put(train.inputs[idx], steps.batch)
            y = jax.device_put(train.labels[idx], steps.batch)
            ms, os_, terms = steps.train(ms, os_, x, y,
                                         jax.device_put(np.int32(s), steps.replicated))
            losses.append(float(terms["loss"]))
        assert len(x.sharding.device_set) == len(devices)
        assert len(jax.tree.leaves(ms)[0].sharding.device_set) == len(devices)
        return [np.asarray(v) for v in jax.tree.leaves(ms)], losses
    p4, l4 = run(jax.devices())
    p1, l1 = run(jax.devices()[:1])
    np.testing.assert_allclose(l4, l1, rtol=1e-5)
    # Adam moves every parameter by ~lr per step whatever the gradient's size, so a gradient
    # that is ~0 may flip its step's sign between summation orders: compare to 10 % of the
    # 3 steps' total movement (3 * lr = 3e-3)
    for a, b in zip(p4, p1):
        np.testing.assert_allclose(a, b, rtol=0, atol=3e-4)
    print("SHARDED_OK", l4)
""")


@pytest.mark.slow
def test_data_parallel_step_equals_single_device(tmp_path):
    """On 4 fake CPU devices the sharded step (batch split 4 ways, parameters replicated)
    matches the 1-device step to float tolerance (reductions are summed in another order)."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", PYTHONPATH=str(REPO_ROOT))
    cache_cfg = {k: getattr(jax.config, k) for k in (
        "jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_min_entry_size_bytes")}
    code = (_SHARDED.replace("{cache}", str(tmp_path / "cache"))
            .replace("{cache_cfg}", repr(cache_cfg)))
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO_ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert "SHARDED_OK" in out.stdout, out.stderr[-3000:]


def test_cli_refuses_to_overwrite_and_checks_resumed_config(tmp_path, capsys):
    base = ["--model", "unet", "--modality", "camera", "--workdir", str(tmp_path / "run"),
            "--steps", "2", "--batch-size", "2", "--no-progress",
            "--set", "data.source=synthetic", "--set", "data.image_width=32",
            "--set", "data.image_height=24", "--set", "data.train_shards=1",
            "--set", "data.samples_per_shard=2", "--set", "data.val_first=9",
            "--set", "data.val_shards=1", "--set", "data.val_samples_per_shard=2",
            "--set", "unet.base=4", "--set", "unet.depth=2", "--stop-at", "1"]
    assert segnet.main(base) == 0
    assert "stopped at step 1" in capsys.readouterr().out
    assert segnet.main(base) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert segnet.main([*base, "--resume", "--set", "lr=0.5"]) == 2
    assert "lr (0.0001 -> 0.5)" in capsys.readouterr().err
    # --resume alone reads the workdir's config and finishes the run
    assert segnet.main(["--workdir", str(tmp_path / "run"), "--resume", "--no-progress"]) == 0
    assert "done: step 2" in capsys.readouterr().out
    assert segnet.main([*base[:-2], "--set", "nonsense=1"]) == 2
    assert "unknown config field" in capsys.readouterr().err


def test_export_now_exports_the_latest_checkpoint_of_an_unfinished_run(tmp_path, capsys):
    """--resume --export-now: the network of the latest checkpoint (step 2 of 4), exactly,
    with the planned steps in its meta and model card; without --resume or a checkpoint it
    is a one-line error."""
    cfg = tiny_cfg("unet", "bev", steps=4, export_dtype="float32")
    run = tmp_path / "run"
    trainer.train_and_evaluate(cfg, run, stop_at=2)
    assert not (run / "model").exists()
    params, _, _ = _checkpoint_params(run, cfg)
    # the export reads the validation split only: the training samples may be gone
    load = data.load_split
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(data, "load_split", lambda cfg, split, *a, **k: (
            load(cfg, split, *a, **k) if split == "val" else pytest.fail("train loaded")))
        summary = trainer.train_and_evaluate(cfg, run, resume=True, export_now=True)
    assert summary["step"] == 2 and not summary["finished"] and "model_dir" in summary
    loaded, meta = models.load(run / "model")
    assert all(np.array_equal(a, b) for a, b in zip(
        _leaves(nnx.to_pure_dict(nnx.state(loaded))), _leaves(params), strict=True))
    assert (meta["training"]["steps"], meta["training"]["planned_steps"]) == (2, 4)
    assert meta["training"]["train_samples"] == (cfg.data.train_shards
                                                 * cfg.data.samples_per_shard)
    assert "2 of 4 planned: exported early" in (run / "model" / "MODEL_CARD.md").read_text()
    assert _checkpoint_params(run, cfg)[2]["step"] == 2  # no step was trained
    with pytest.raises(ConfigError, match="--resume"):
        trainer.train_and_evaluate(cfg, tmp_path / "other", export_now=True)
    with pytest.raises(MissingDataError, match="no checkpoint to export"):
        trainer.train_and_evaluate(cfg, tmp_path / "empty", resume=True, export_now=True)


def test_time_budget_too_small_is_a_clear_error(tmp_path):
    from irujax.errors import ConfigError

    cfg = tiny_cfg("unet", "bev", steps=100_000, eval_every=50_000, checkpoint_every=50_000)
    with pytest.raises(ConfigError, match="time budget"):
        trainer.train_and_evaluate(cfg, tmp_path / "c", command="test", time_budget_s=0.5)


def test_time_budget_keeps_the_intervals_in_steps():
    """Cutting a large --steps to the budget leaves "evaluate every N steps" meaning N steps
    (it once scaled N by the cut: 1000 of 100000 steps became every 11 of 1187). The
    arithmetic is checked on given timings, not on this machine's speed."""
    cfg = tiny_cfg("unet", "bev", steps=100_000, eval_every=40, checkpoint_every=25)
    # 20 s budget, 1 s probing, 1 s compile, 0.05 s/step: 20 - 1 - 2 - 2 = 15 s left; 300
    # steps would fit, so 7 evaluations (8 with the final one) of 20 steps each: 140 steps
    n = trainer._steps_in_budget(cfg, 20.0, 1.0, 1.0, 0.05)
    assert n == int((15.0 - 20 * 0.05 * 8) / 0.05) == 140
    fitted = trainer._with_steps(cfg, n)
    assert (fitted.steps, fitted.eval_every, fitted.checkpoint_every) == (140, 40, 25)
    assert trainer._steps_in_budget(cfg, 1e9, 0.0, 0.0, 0.05) == cfg.steps  # all fit
    short = trainer._with_steps(
        dataclasses.replace(cfg, eval_every=10**9, checkpoint_every=10**9), 30)
    assert short.eval_every == short.checkpoint_every == short.steps == 30  # capped at the run


def test_time_budget_probe_lowers_the_steps(tmp_path):
    """The probe times real steps and cuts a run that cannot fit (any speed: 100000 steps
    never fit in 20 s), keeping the intervals where the cut leaves room for them."""
    cfg = tiny_cfg("unet", "bev", steps=100_000, eval_every=40, checkpoint_every=25)
    train_set = data.load_split(cfg, "train", tmp_path)
    try:
        fitted = trainer._fit_steps_to_budget(cfg, jax.devices(), 20.0, train_set)
    except trainer.ConfigError as e:  # a very slow machine: the clear error, not a crash
        assert "time budget" in str(e)
        return
    assert 10 <= fitted.steps < cfg.steps
    assert fitted.eval_every == min(40, fitted.steps)
    assert fitted.checkpoint_every == min(25, fitted.steps)


@pytest.mark.slow
def test_time_budget_lowers_steps_and_the_schedule_follows(tmp_path):
    """A budget too small for the configured steps gives fewer steps, recorded in the saved
    config (so --steps N reproduces it), and the run still finishes within it and exports; a
    budget that fits leaves the steps alone."""
    import time

    cfg = tiny_cfg("unet", "bev", steps=100_000, eval_every=50_000, checkpoint_every=50_000,
                   log_every=1000)
    t0 = time.time()
    summary = trainer.train_and_evaluate(cfg, tmp_path / "a", command="test", time_budget_s=100.0)
    assert time.time() - t0 < 110.0  # the budget, give or take the timer noise of a shared CPU
    saved = json.loads((tmp_path / "a" / "config.json").read_text())
    assert summary["finished"] and 10 <= saved["steps"] < 100_000 == cfg.steps
    assert summary["step"] == saved["steps"]
    fits = tiny_cfg("unet", "bev")
    summary = trainer.train_and_evaluate(fits, tmp_path / "b", command="test", time_budget_s=600.0)
    assert summary["step"] == fits.steps


def test_bev_crops_are_windows_of_the_whole_grid_input():
    """With data.bev_train_crop the training input is a window of the input computed on the
    whole grid (range rings need the whole grid), with the labels of the same window."""
    cfg = tiny_cfg("unet", "bev")
    cfg = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, augment=False,
                                                            bev_train_crop=16))
    g = cfg.data.grid
    stats, labels = data.synthetic_bev_samples(3, 3, g, 5)
    full, full_y = training_steps.prepare_batch(cfg, stats, labels, None, train=False)
    crop, crop_y = training_steps.prepare_batch(cfg, stats, labels, jax.random.key(0), train=True)
    full, full_y, crop, crop_y = (np.asarray(a) for a in (full, full_y, crop, crop_y))
    assert crop.shape == (3, 16, 16, full.shape[-1]) and full.shape[1:3] == g.shape
    offsets = set()
    for b in range(3):
        hits = [(i, j) for i in range(g.nx - 15) for j in range(g.ny - 15)
                if np.array_equal(full[b, i:i + 16, j:j + 16], crop[b])
                and np.array_equal(full_y[b, i:i + 16, j:j + 16], crop_y[b])]
        assert hits
        offsets.add(hits[0])
    assert len(offsets) > 1  # each sample its own window
    with pytest.raises(ValueError, match="bev_train_crop"):
        dataclasses.replace(cfg.data, bev_train_crop=20)


def test_init_from_starts_a_run_from_an_exported_network(tmp_path):
    """``init_from``: the fresh run's first state is the exported network's (float32), not a
    random init; a network of another architecture, size or input is refused naming the
    field; the run then trains as any other."""
    from irujax.errors import ConfigError

    first = tiny_cfg("unet", "bev", export_dtype="float16", cache_dir=str(tmp_path / "c"))
    trainer.train_and_evaluate(first, tmp_path / "a", command="test")
    exported, _ = models.load(tmp_path / "a" / "model")
    want = _leaves(nnx.to_pure_dict(nnx.state(exported)))
    cfg = dataclasses.replace(first, init_from=str(tmp_path / "a" / "model"), seed=1)
    got = _leaves(nnx.to_pure_dict(nnx.state(training_steps.initial_model(cfg))))
    assert all(np.array_equal(a, b) and a.dtype == np.float32
               for a, b in zip(got, want, strict=True))
    fresh = _leaves(nnx.to_pure_dict(nnx.state(training_steps.make_model(cfg))))
    assert not all(np.array_equal(a, b) for a, b in zip(fresh, want, strict=True))
    for bad in (dataclasses.replace(cfg, unet=UNetSize(**{**dataclasses.asdict(cfg.unet),
                                                         "base": cfg.unet.base * 2})),
                dataclasses.replace(cfg, bev_input="intensity"),
                dataclasses.replace(cfg, model="pidnet",
                                    pidnet=tiny_cfg("pidnet", "bev").pidnet)):  # fmt: skip
        with pytest.raises(ConfigError, match="init_from"):
            training_steps.initial_model(bad)
    summary = trainer.train_and_evaluate(cfg, tmp_path / "b", command="test")
    assert summary["finished"] and summary["step"] == 2
    meta = json.loads((tmp_path / "b" / "model" / "meta.json").read_text())
    assert meta["training"]["config"]["init_from"] == str(tmp_path / "a" / "model")
    first_meta = json.loads((tmp_path / "a" / "model" / "meta.json").read_text())["training"]
    assert meta["training"]["init"] == {"from": str(tmp_path / "a" / "model"),
                                        **{k: first_meta[k] for k in ("command", "steps",
                                           "batch_size", "train_samples", "device")}}
    assert "init" not in first_meta  # a run from scratch records no starting network
    card = (tmp_path / "b" / "model" / "MODEL_CARD.md").read_text()
    assert f"Fine-tuned by irujax's own training command from `{tmp_path / 'a' / 'model'}`" in card
    assert (f"That network was trained {first_meta['steps']} steps at batch "
            f"{first_meta['batch_size']} on {first_meta['train_samples']} samples") in card
    assert "no pretrained weights" in (tmp_path / "a" / "model" / "MODEL_CARD.md").read_text()


@pytest.mark.slow
def test_init_from_default_is_the_shipped_network_of_the_modality():
    from train import segnet as segnet_cli

    cfg = segnet_cli.load_config_file(REPO_ROOT / "train" / "configs" / "camera_default.py")
    model = training_steps.initial_model(dataclasses.replace(cfg, init_from="default"))
    shipped, _ = models.load_default("camera")
    assert all(np.array_equal(a, b) for a, b in zip(
        _leaves(nnx.to_pure_dict(nnx.state(model))),
        _leaves(nnx.to_pure_dict(nnx.state(shipped))), strict=True))
