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
it, ``init_from="default"``, at lr 2e-4) run on an H200 with ``--set batch_size=16 --steps
40000 --time-budget 465`` on 106 shards of 8 images of the widened distribution (corner poles
among them; generated on the GPU host first with ``--data-only``): 5332 steps, 365 s in all.
Validation mIoU 0.540 on the randomized validation scenes, 0.631 on the 7 benchmark
intersections (``python -m eval.segnet``), 0.158 against the independent scene's camera masks;
its MODEL_CARD.md has the exact command. The two networks before it scored 0.625 on the
benchmark, and 0.005 (fixed-look simulator) and 0.020 (randomized, approach poles only)
against the independent masks.

Departures from the paper's recipe, on purpose: no ImageNet-pretrained backbone exists here.
From scratch (``init_from=""``) use lr 1e-3 and more shards; fine-tuning a trained irujax
network uses the lower 2e-4 (the paper fine-tunes pretrained nets at 1e-4), with the paper's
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
        lr=2e-4,
        eval_every=1000,
        checkpoint_every=500,
        # the shipped network was fine-tuned from the one shipped before it (which was
        # fine-tuned from the first, trained from scratch on the fixed-look simulator); from
        # scratch, set init_from="" lr=1e-3 and more shards
        init_from="default",
        data=dataclasses.replace(DataConfig(), train_shards=106, samples_per_shard=8),
    )
