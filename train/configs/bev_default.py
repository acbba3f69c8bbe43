"""python -m train.segnet --config train/configs/bev_default.py --workdir runs/bev

The BEV (LiDAR intensity image) network shipped as member 0 of the ensemble in
``irujax/checkpoints/bev`` (member 1: ``bev_ring_contrast.py``; ``python -m train.ensemble``
assembles them): U-Net (base 8, depth 4, 0.49M parameters) on
``irujax.stages.bev.bev_image`` (``bev_input="intensity"``: mean intensity and occupancy) of the
default 600 x 600 grid (0.1 m cells), from 10 or 30
accumulated LiDAR frames (alternating by shard), 72 shards x 8 = 576 maps of distinct
training scenes (2 windows per scene). The samples are now drawn from the randomized
simulator, so rerunning this config gives a network of the same recipe on wider data; the
scale-invariant input of issue 18 is ``bev_ring_contrast.py``. Cells without a LiDAR return are
ignored by the loss and the validation mIoU (``data.bev_ignore_empty``): the pipeline takes
the network's class only where there are returns, and a 30-frame roadside scan returns from
only about a third of the grid's cells.

Why U-Net and not PIDNet, as for the camera: the BEV network must label at the grid's own
0.1 m resolution. PIDNet's output is at 1/8 of its input, 0.8 m cells here, and a zebra
crossing's 40 cm bars with 60 cm gaps repeat every 1.0 m, finer than 0.8 m cells can
represent (two samples per period would need 0.5 m); 10-15 cm lane dividers are an eighth of
such a cell. The U-Net's decoder returns to full resolution. The PIDNet shipped before it
(24 shards, 1598 batch-4 steps on the CPU) reached 0.398 validation mIoU; a U-Net on the same
CPU, on these 72 shards, was at 0.672 by step 452 (no PIDNet was trained on 72 shards, so the
two differ in data as well as architecture; BENCHMARKS.md).

Expected runtime: generation ~40 s per shard on the 2-core CPU with 2 workers (once; cached;
``--set data.workers=N``), then ~4 s per batch-4 step on that CPU, 0.165 s per batch-8 step
on an H100. The shipped member is this config run on an H100 with ``--time-budget 630``
(3052 steps, 542 s): validation mIoU 0.827; its MODEL_CARD.md has the exact command. On a
CPU, give ``--time-budget`` (the steps are fitted to it, and the lr schedule with them).

The learning rate is 1e-3 rather than the paper's 1e-4 (no pretrained weights; see
camera_default.py).
"""

import dataclasses

from irujax.training.config import DataConfig, SegNetConfig


def get_config() -> SegNetConfig:
    return SegNetConfig(
        model="unet",
        modality="bev",
        bev_input="intensity",  # the shipped network's input (bev_ring_contrast.py: the new one)
        steps=6000,
        batch_size=8,
        lr=1e-3,
        eval_every=1000,
        checkpoint_every=500,
        data=dataclasses.replace(DataConfig(), train_shards=72, samples_per_shard=8,
                                 bev_views_per_scene=2, bev_frames=(10, 30), val_shards=2,
                                 val_samples_per_shard=4, bev_ignore_empty=True),
    )
