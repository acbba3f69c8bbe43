"""Parameters and forward time of the three networks at their default sizes, or the time of
a training step.

  python -m train.bench_models                       # camera 512 x 288 and BEV 600 x 600, CPU
  python -m train.bench_models --modality camera --batch 4 --repeat 10
  python -m train.bench_models --train --batch 16    # s/step of train.segnet's jitted step

Forward: weights are random (drawn on the host into ``nnx.eval_shape`` shapes, so no Flax
init cost); the time is the median of ``--repeat`` jitted forward passes after one warm-up
call (compile excluded), per image, on JAX's default device.

Training (``--train``): the jitted step of ``irujax.training.steps.make_steps`` (augmentation,
forward, loss, backward, AdamW update, on all visible devices) of the modality's default config
(``train/configs/<modality>_default.py``) with the architecture and batch size replaced, on
random inputs and labels of the stored dtypes; the median of ``--repeat`` steps after two
warm-up steps (the first compiles; compile time reported separately), each blocked on.

One JSON line per (architecture, modality).
"""

import argparse
import json
import sys
import time


def bench(name: str, modality: str, *, batch: int, repeat: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from flax import nnx

    from irujax import models

    cin = 3 if modality == "camera" else 2
    h, w = (288, 512) if modality == "camera" else (600, 600)
    abstract = nnx.eval_shape(lambda: models.build(name, in_channels=cin, rngs=nnx.Rngs(0)))
    graphdef, shapes = nnx.split(abstract)
    rng = np.random.default_rng(0)
    state = jax.tree.map(lambda s: jnp.asarray(rng.normal(0, 0.05, s.shape).astype(s.dtype)),
                         shapes)
    fwd = jax.jit(lambda s, x: nnx.merge(graphdef, s)(x))
    x = jnp.asarray(rng.normal(size=(batch, h, w, cin)).astype(np.float32))
    jax.block_until_ready(fwd(state, x))
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        jax.block_until_ready(fwd(state, x))
        times.append((time.perf_counter() - t) / batch)
    return {"architecture": name, "modality": modality, "input": [h, w, cin], "batch": batch,
            "params": models.count_params(nnx.merge(graphdef, state)),
            "ms_per_image_median": round(1000 * float(np.median(times)), 1),
            "ms_per_image_min": round(1000 * float(np.min(times)), 1),
            "device": str(jax.devices()[0])}


def bench_train(name: str, modality: str, *, batch: int, repeat: int) -> dict:
    import dataclasses
    from pathlib import Path

    import jax
    import numpy as np
    from flax import nnx

    from irujax import models
    from irujax.training import steps as training_steps
    from train import segnet

    config = Path(__file__).parent / "configs" / f"{modality}_default.py"
    cfg = dataclasses.replace(segnet.load_config_file(str(config)), model=name,
                              batch_size=batch)
    devices = jax.devices()
    model = training_steps.make_model(cfg)
    opt = nnx.Optimizer(model, training_steps.make_optimizer(cfg), wrt=nnx.Param)
    model_def, model_state = nnx.split(model)
    opt_def, opt_state = nnx.split(opt)
    steps = training_steps.make_steps(cfg, model_def, opt_def, devices)
    model_state = jax.device_put(model_state, steps.replicated)
    opt_state = jax.device_put(opt_state, steps.replicated)
    d, rng = cfg.data, np.random.default_rng(0)
    if modality == "camera":
        shape = (batch, d.image_height, d.image_width)
        inputs = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    else:
        shape = (batch, d.grid.nx, d.grid.ny)
        inputs = rng.random((*shape, 2)).astype(np.float16)
    labels = rng.integers(0, 4, shape, dtype=np.uint8)
    x = jax.device_put(inputs, steps.batch)
    y = jax.device_put(labels, steps.batch)
    times = []
    for k in range(repeat + 2):
        t = time.perf_counter()
        model_state, opt_state, terms = steps.train(model_state, opt_state, x, y,
                                                    np.int32(k))
        jax.block_until_ready(terms)
        times.append(time.perf_counter() - t)
    return {"architecture": name, "modality": modality, "input": list(inputs.shape[1:]),
            "batch": batch, "params": models.count_params(nnx.merge(model_def, model_state)),
            "train_s_per_step_median": round(float(np.median(times[2:])), 4),
            "train_steps_per_s": round(1.0 / float(np.median(times[2:])), 2),
            "first_step_s": round(times[0], 1), "devices": len(devices),
            "device": str(devices[0])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.bench_models", description=__doc__)
    p.add_argument("--modality", choices=["camera", "bev"], action="append")
    p.add_argument("--model", choices=["unet", "pidnet", "vit_adapter"], action="append")
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--train", action="store_true",
                   help="time a training step (train.segnet's) instead of a forward pass")
    args = p.parse_args(argv)
    from irujax.runtime import enable_compilation_cache

    enable_compilation_cache()
    for modality in args.modality or ["camera", "bev"]:
        for name in args.model or ["unet", "pidnet", "vit_adapter"]:
            fn = bench_train if args.train else bench
            print(json.dumps(fn(name, modality, batch=args.batch, repeat=args.repeat)),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
