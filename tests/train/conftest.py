"""Tiny training configs on the synthetic source (no simulator needed)."""

import dataclasses

from irujax.types import GridSpec
from tests.models.conftest import TINY_SIZES
from irujax.training.config import DataConfig, PIDNetSize, SegNetConfig, UNetSize, ViTAdapterSize

_SIZE_CLS = {"unet": UNetSize, "pidnet": PIDNetSize, "vit_adapter": ViTAdapterSize}


def tiny_cfg(model: str = "unet", modality: str = "camera", *, cache_dir: str = "",
             **kw) -> SegNetConfig:
    """2 steps of batch 2 on 32 x 24 synthetic images (or a 32 x 32 BEV grid)."""
    data_kw = dict(source="synthetic", train_shards=2, samples_per_shard=2, val_first=50,
                   val_shards=1, val_samples_per_shard=2, image_width=32, image_height=24,
                   grid=GridSpec(nx=32, ny=32, cell=1.0, x_min=10.0, y_min=-16.0),
                   bev_frames=(5,), cache_dir=cache_dir)
    data_kw.update(kw.pop("data", {}))
    base = dict(model=model, modality=modality, steps=2, batch_size=2, log_every=1,
                checkpoint_every=1, eval_every=1000, lr=1e-3, data=DataConfig(**data_kw))
    base[model] = _SIZE_CLS[model](**TINY_SIZES[model])
    base.update(kw)
    return dataclasses.replace(SegNetConfig(), **base)
