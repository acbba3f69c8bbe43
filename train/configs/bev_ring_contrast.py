"""python -m train.segnet --config train/configs/bev_ring_contrast.py --workdir runs/bev_rc

The BEV network of issue 18: the U-Net of ``bev_default.py`` on the scale-invariant
``"ring_contrast"`` input (``irujax.stages.ring_contrast``: log contrast against each 2 m range
ring's asphalt level, rank in the ring, occupancy, height above the ground plane; 4
channels), trained on the randomized simulator's scenes with a drawn sensor response per
sample (``irujax.training.augment.augment_bev``: gain, gamma, range fall-off, saturation, noise,
dropout), from 3, 10 or 30 accumulated frames by shard, on 384 x 384 random crops of the
600 x 600 grid (``data.bev_train_crop``; the input is computed on the whole grid first).

Shipped as member 1 of the BEV ensemble in ``irujax/checkpoints/bev`` (member 0:
``bev_default.py``). It was made on an H100 from the 74 shards of this config that 15
processes of the GPU host generated in 443 s (``--data-only --set data.workers=15``), then
``--steps 20000 --time-budget 415`` (9491 steps fitted, 491 s in all, while a second
training process shared the GPU): validation mIoU 0.328 on the randomized validation scenes
(divider 0.117, stop line 0.239, crossing 0.628; the intensity network of ``bev_default.py``
was validated on the fixed-look scenes, so the two numbers are not comparable); its
MODEL_CARD.md has the exact command. The validation mIoU was flat from step 6000 on.

Expected runtime: generation ~1.5 min per shard on the 2-core CPU with 2 workers, 443 s for
all 74 with 15 workers of a 16-core GPU host (once; cached; processes or hosts sharing
``data.cache_dir`` split the shards); then ~0.04 s per batch-8 step on an H100 (~2.6 s on the
2-core CPU on 256-cell crops, where a run on 24 shards reached only 0.165 after 750 steps).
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
