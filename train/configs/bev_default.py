"""python -m train.segnet --config train/configs/bev_default.py --workdir runs/bev

The BEV (LiDAR intensity image) network shipped as ``irujax/checkpoints/bev``: PIDNet (small
topology, planes 16, 1.94M parameters) on ``irujax.bev.bev_image`` of the default 600 x 600
grid (0.1 m cells), from 10 or 30 accumulated LiDAR frames (alternating by shard), 24 shards
x 8 = 192 maps of distinct training scenes (2 windows per scene). Cells without a LiDAR
return are ignored by the loss and the validation mIoU (``data.bev_ignore_empty``): the
pipeline takes the network's class only where there are returns, and a 30-frame roadside
scan returns from only about a third of the grid's cells.

Expected runtime on the 2-core CPU: generation ~1-2 s per simulated LiDAR frame (once;
cached; ``--set data.workers=N`` generates N shards at once), then ~1.5 s per batch-4 step
alone on the machine, so 4000 steps ~ 1.7 h; a GPU is much faster.

Measured: the shipped network is this config run with ``--time-budget 3000``, which on this
CPU fitted 1598 steps (2553 s): validation mIoU 0.398 on the cells with returns; on the 7
benchmark intersections see ``python -m eval.segnet``; its MODEL_CARD.md has the exact
command. The full 4000 steps have not been run.

The learning rate is 1e-3 rather than the paper's 1e-4 (no pretrained weights; see
camera_default.py).
"""

import dataclasses

from train.config import DataConfig, SegNetConfig


def get_config() -> SegNetConfig:
    return SegNetConfig(
        model="pidnet",
        modality="bev",
        steps=4000,
        batch_size=4,
        lr=1e-3,
        eval_every=1000,
        checkpoint_every=500,
        data=dataclasses.replace(DataConfig(), train_shards=24, samples_per_shard=8,
                                 bev_views_per_scene=2, bev_frames=(10, 30), val_shards=2,
                                 val_samples_per_shard=4, bev_ignore_empty=True),
    )
