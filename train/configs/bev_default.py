"""python -m train.segnet --config train/configs/bev_default.py --workdir runs/bev

The BEV (LiDAR intensity image) network shipped as ``irujax/checkpoints/bev``: PIDNet (small
topology, planes 16, 1.94M parameters) on ``irujax.bev.bev_image`` of the default 600 x 600
grid (0.1 m cells), from 10 or 30 accumulated LiDAR frames (alternating by shard), 12 shards
x 8 = 96 maps of distinct training scenes (2 windows per scene).

Expected runtime on the 2-core CPU: generation ~1-2 s per simulated LiDAR frame (once;
cached; 96 maps of 10 or 30 frames ~ 1 h), then ~1.5 s per batch-4 step (measured 0.75 s per
batch-2 step), so 4000 steps ~ 1.7 h. Expected metric: not measured yet; the validation mIoU
of the run that produced the shipped checkpoint is in its MODEL_CARD.md.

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
        data=dataclasses.replace(DataConfig(), train_shards=12, samples_per_shard=8,
                                 bev_views_per_scene=2, bev_frames=(10, 30), val_shards=2,
                                 val_samples_per_shard=4),
    )
