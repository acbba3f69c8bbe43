"""python -m train.segnet --config train/configs/camera_512.py --workdir runs/cam512

The paper's input size (512 x 512; the simulator's 16:9 frames are squeezed, as resizing does)
for any of the three networks (add ``--model unet|pidnet|vit_adapter``), the rest as
camera_default.py. Used to compare the architectures as the paper's Table 2 does.

Expected runtime: ~1.8x camera_default.py per step (512 x 512 = 1.78x the pixels). Expected
metric: not measured yet; see the run's MODEL_CARD.md.
"""

import dataclasses

from train.configs import camera_default


def get_config():
    cfg = camera_default.get_config()
    return dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, image_height=512))
