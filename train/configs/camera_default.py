"""python -m train.segnet --config train/configs/camera_default.py --workdir runs/camera

The camera network shipped as ``irujax/checkpoints/camera``: PIDNet (small topology, planes
16: 1.94M parameters; forward 37-46 ms per 512 x 288 image on the 2-core CI CPU) on 512 x 288
RGB frames of the simulator's randomized training scenes (``SceneParams(randomize=True)``).

Expected runtime on the 2-core CPU: sample generation ~4-10 s per image once the renderer's
programs are compiled (each process compiles them in its first few scenes; cached in
<workdir>/cache), then ~1.3 s per batch-8 step alone on the machine, so 6000 steps ~ 2.2 h;
a GPU is much faster. On a 16-core GPU host, 14 generating processes and the GPU process wrote
19 shards (17 training shards of 24 images and the 2 validation shards of 12) in 535 s. The
renderer is faster on the accelerator: six processes rendering on one H100 (stop 32; now
``--data-only --set data.device_workers=6 --set data.workers=9`` runs them beside the CPU pool)
wrote 632 images in 540 s, in shards of 8 (``--set data.samples_per_shard=8``: a stopped
generator loses less).

Measured: the shipped network is this config (fine-tuning from the network shipped before
it, ``init_from="default"``) run on an H200 with ``--set batch_size=16 --steps 14000
--time-budget 450`` (8059 steps fitted, 455 s in all): validation mIoU 0.490 on the
randomized validation scenes, 0.625 on the 7 benchmark intersections (``python -m
eval.segnet``); its MODEL_CARD.md has the exact command. The network before it (trained on the
fixed-look simulator: 10034 steps at batch 16 on 576 images, 543 s on an H100) also scored
0.625 on the benchmark, and 0.005 against the independent scene's camera masks, where this
one scores 0.020.

Departures from the paper's recipe, on purpose: no ImageNet-pretrained backbone exists here,
so the learning rate is 1e-3 (the paper fine-tunes pretrained nets at 1e-4), with the paper's
x0.1 steps at 60 % and 90 %.
"""

import dataclasses

from irujax.training.config import DataConfig, SegNetConfig


def get_config() -> SegNetConfig:
    return SegNetConfig(
        model="pidnet",
        modality="camera",
        steps=6000,
        batch_size=8,
        lr=1e-3,
        eval_every=1000,
        checkpoint_every=500,
        # the shipped network was fine-tuned from the one shipped before it (that one: this
        # config with init_from="" and train_shards=24, on the fixed-look simulator); from
        # scratch, set init_from="" and more shards
        init_from="default",
        data=dataclasses.replace(DataConfig(), train_shards=17, samples_per_shard=24),
    )
