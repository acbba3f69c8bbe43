"""Parameters and forward time of the three networks at their default sizes.

  python -m train.bench_models                       # camera 512 x 288 and BEV 600 x 600, CPU
  python -m train.bench_models --modality camera --batch 4 --repeat 10

Weights are random (drawn on the host into ``nnx.eval_shape`` shapes, so no Flax init cost);
the time is the median of ``--repeat`` jitted forward passes after one warm-up call (compile
excluded), per image, on JAX's default device. One JSON line per (architecture, modality).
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.bench_models", description=__doc__)
    p.add_argument("--modality", choices=["camera", "bev"], action="append")
    p.add_argument("--model", choices=["unet", "pidnet", "vit_adapter"], action="append")
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args(argv)
    from irujax.runtime import enable_compilation_cache

    enable_compilation_cache()
    for modality in args.modality or ["camera", "bev"]:
        for name in args.model or ["unet", "pidnet", "vit_adapter"]:
            print(json.dumps(bench(name, modality, batch=args.batch, repeat=args.repeat)),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
