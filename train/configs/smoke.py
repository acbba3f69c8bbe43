"""python -m train.segnet --config train/configs/smoke.py --workdir /tmp/irujax-smoke

A 20-step run of a tiny U-Net on synthetic stripes-on-noise images (no simulator): checks
the whole command (data cache, jitted step, checkpoints, export, model card) in about a
minute on the 2-core CPU. The model it writes is NOT a road model. Expected: loss falls;
validation mIoU around 0.2-0.5 (2 x 64 x 48 synthetic images).
"""

from irujax.training.config import DataConfig, SegNetConfig, UNetSize


def get_config() -> SegNetConfig:
    return SegNetConfig(
        model="unet",
        modality="camera",
        unet=UNetSize(base=8, depth=2, max_width=32),
        steps=20,
        batch_size=4,
        lr=5e-3,
        lr_decay_at=(1.0,),
        log_every=5,
        eval_every=1000,
        checkpoint_every=10,
        data=DataConfig(source="synthetic", train_shards=2, samples_per_shard=8, val_first=100,
                        val_shards=1, val_samples_per_shard=2, image_width=64, image_height=48,
                        augment=False),
    )
