"""python -m train.segnet --config train/configs/bev_ring_contrast.py --workdir runs/bev_rc

The BEV network of issue 18: the U-Net of ``bev_default.py`` on the scale-invariant
``"ring_contrast"`` input (``irujax.stages.ring_contrast``: log contrast against each 2 m range
ring's asphalt level, rank in the ring, occupancy, height above the ground plane; 4
channels), trained on the randomized simulator's scenes with a drawn sensor response per
sample (``irujax.training.augment.augment_bev``: gain, gamma, range fall-off, saturation, noise,
dropout), from 3, 10 or 30 accumulated frames by shard, on 384 x 384 random crops of the
600 x 600 grid (``data.bev_train_crop``; the input is computed on the whole grid first).

Not shipped: it needs a GPU. On the 2-core CPU, generation took ~1.5 min per shard with 2
workers (once; cached), then ~2.6 s per batch-8 step on 256-cell crops; a CPU run on 24
shards (``--set data.train_shards=24 --set data.bev_train_crop=256``) reached validation mIoU
0.165 after 750 steps, far from usable (BENCHMARKS.md). Expected runtime on an H100 is not
measured (the shipped network's full-grid step took 0.165 s there); give ``--time-budget``
and generate the shards first (``--data-only``; processes or hosts sharing
``data.cache_dir`` split the shards).
"""

import dataclasses

from irujax.training.config import DataConfig, SegNetConfig


def get_config() -> SegNetConfig:
    return SegNetConfig(
        model="unet",
        modality="bev",
        bev_input="ring_contrast",
        steps=6000,
        batch_size=8,
        lr=1e-3,
        eval_every=500,
        checkpoint_every=500,
        data=dataclasses.replace(DataConfig(), train_shards=72, samples_per_shard=8,
                                 bev_views_per_scene=2, bev_frames=(3, 10, 30), val_shards=2,
                                 val_samples_per_shard=4, bev_ignore_empty=True,
                                 bev_train_crop=384),
    )
