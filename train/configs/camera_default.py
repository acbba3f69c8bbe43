"""python -m train.segnet --config train/configs/camera_default.py --workdir runs/camera

The camera network shipped as ``irujax/checkpoints/camera``: PIDNet (small topology, planes
16: 1.94M parameters; forward 37-46 ms per 512 x 288 image on the 2-core CI CPU) on 512 x 288
RGB frames of the simulator's training scenes, 24 shards x 24 = 576 images.

Expected runtime on the 2-core CPU: sample generation ~3-5 s per image (once; cached in
<workdir>/cache; 11 shards took 10 minutes with ``--set data.workers=2``), then ~1.3 s per
batch-8 step alone on the machine, so 6000 steps ~ 2.2 h; a GPU is much faster.

Measured: the shipped network is this config run on an H100 with ``--batch-size 16 --steps
12000 --time-budget 480``, which fitted 10034 steps (543 s in all, at 0.027 s/step):
validation mIoU 0.574 over the 3 map classes, 0.625 on the 7 benchmark intersections
(``python -m eval.segnet``); its MODEL_CARD.md has the exact command. The same config with
``--time-budget 4500`` on this CPU fitted 2950 steps at batch 8 (validation 0.533, benchmark
0.578).

Departures from the paper's recipe, on purpose: no ImageNet-pretrained backbone exists here,
so the learning rate is 1e-3 (the paper fine-tunes pretrained nets at 1e-4), with the paper's
x0.1 steps at 60 % and 90 %.
"""

import dataclasses

from train.config import DataConfig, SegNetConfig


def get_config() -> SegNetConfig:
    return SegNetConfig(
        model="pidnet",
        modality="camera",
        steps=6000,
        batch_size=8,
        lr=1e-3,
        eval_every=1000,
        checkpoint_every=500,
        data=dataclasses.replace(DataConfig(), train_shards=24, samples_per_shard=24),
    )
