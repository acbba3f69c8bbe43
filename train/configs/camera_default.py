"""python -m train.segnet --config train/configs/camera_default.py --workdir runs/camera

The camera network shipped as ``irujax/checkpoints/camera``: PIDNet (small topology, planes
16: 1.94M parameters; forward 37-46 ms per 512 x 288 image on the 2-core CI CPU) on 512 x 288
RGB frames of the simulator's training scenes, 16 shards x 24 = 384 images.

Expected runtime on the 2-core CPU: sample generation ~3-5 s per image (once; cached in
<workdir>/cache, ~30 min), then ~2.8 s per batch-8 step (measured 1.4 s per batch-4 step),
so 6000 steps ~ 5 h; a GPU is much faster. Expected metric: not measured yet (this recipe
has not been run to the end); the validation mIoU over the 3 map classes of the run that
produced the shipped checkpoint is in its MODEL_CARD.md.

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
        data=dataclasses.replace(DataConfig(), train_shards=16, samples_per_shard=24),
    )
