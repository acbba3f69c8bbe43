"""``SegNetConfig``: everything a ``python -m train.segnet`` run depends on, as frozen
dataclasses (overridable with ``--set key.sub=value``, saved as ``config.json``).

The architecture size dataclasses (``UNetSize``, ``PIDNetSize``, ``ViTAdapterSize``) are made
from the keyword arguments of the model classes, so the models' defaults are the only source
of truth; only the block of the chosen ``model`` is used.
"""

import dataclasses
import inspect
import typing

from irujax.stages.bev import BEV_INPUTS, input_channels
from irujax.models import ARCHITECTURES
from irujax.types import GridSpec

_NOT_SIZES = {"self", "in_channels", "num_classes", "rngs"}


def _size_dataclass(arch: str, cls_name: str) -> type:
    model_cls = ARCHITECTURES[arch]
    sig = inspect.signature(model_cls.__init__)
    hints = typing.get_type_hints(model_cls.__init__)
    fields = [(n, hints[n], dataclasses.field(default=p.default))
              for n, p in sig.parameters.items() if n not in _NOT_SIZES]
    cls = dataclasses.make_dataclass(cls_name, fields, frozen=True, slots=True)
    cls.__doc__ = f"Size keywords of ``{model_cls.__name__}`` (see its docstring for units)."
    cls.__module__ = __name__
    return cls


UNetSize = _size_dataclass("unet", "UNetSize")
PIDNetSize = _size_dataclass("pidnet", "PIDNetSize")
ViTAdapterSize = _size_dataclass("vit_adapter", "ViTAdapterSize")


@dataclasses.dataclass(frozen=True, slots=True)
class DataConfig:
    """Where training and validation samples come from.

    Samples come in *shards*: shard ``i`` is one call of the simulator's training-sample
    generator with seed ``i`` (``irujax.sim.training``: sample ``j`` of shard ``i`` is drawn
    from scene ``training_seed(i * 2**20 + j // views_per_scene)``), and one cache file.
    Training shards are ``i`` in ``[0, train_shards)``, validation shards ``i`` in
    ``[val_first, val_first + val_shards)``: other scenes of the same generator, held out. No
    shard uses a benchmark intersection (checked for every scene seed).
    """

    source: str = "sim"  # "sim" (irujax.sim.training) or "synthetic" (stripes on noise, tests)
    train_shards: int = 16  # generator calls for training
    samples_per_shard: int = 24  # camera frames / BEV maps per training shard
    val_first: int = 10_000  # first validation shard index
    val_shards: int = 2
    val_samples_per_shard: int = 12
    image_width: int = 512  # camera input, pixels (the paper: 512 x 512; 288 keeps 16:9)
    image_height: int = 288
    camera_views_per_scene: int = 3  # camera samples per simulated scene (new camera each)
    camera_supersample: int = 2  # render at this factor, then reduce (antialiasing)
    bev_frames: tuple[int, ...] = (10, 30)  # LiDAR frames per BEV sample, by shard (cycled)
    bev_views_per_scene: int = 1  # BEV samples per simulated scene
    grid: GridSpec = GridSpec()  # BEV grid (default 600 x 600 at 0.1 m)
    # BEV: cells without a LiDAR return get the ignore label, so the loss and the validation
    # mIoU count only the cells whose class the pipeline takes from the network
    bev_ignore_empty: bool = False
    # BEV: train on random square crops of this many cells (0 = the whole grid). The input is
    # computed on the whole grid first (its range rings need it), then cropped: a CPU can
    # train on 256 x 256 crops several times faster than on the 600 x 600 grid
    bev_train_crop: int = 0
    augment: bool = True  # photometric + geometric augmentation of training batches
    # camera: the scale jitter's range (log-uniform; irujax.training.augment); up to 2 trains
    # the network for inference at twice its input size (CameraParams.inference_scales)
    camera_zoom: tuple[float, float] = (0.8, 1.25)
    cache_dir: str = ""  # sample cache (npz); "" = <workdir>/cache
    workers: int = 1  # processes that generate missing shards at once (1 = in this process)
    # more generating processes whose JAX keeps the default device (the accelerator on a GPU
    # host: the renderer runs there), beside the ``workers`` CPU processes; 0 = none. They do
    # not preallocate device memory; a parent that trains afterwards does (JAX's default), so
    # generate with --data-only first, or set XLA_PYTHON_CLIENT_PREALLOCATE=false
    device_workers: int = 0

    def __post_init__(self):
        if self.source not in ("sim", "synthetic"):
            raise ValueError(f"data.source: expected 'sim' or 'synthetic', got {self.source!r}")
        for name in ("train_shards", "samples_per_shard", "val_shards", "val_samples_per_shard",
                     "image_width", "image_height", "camera_views_per_scene",
                     "camera_supersample", "bev_views_per_scene", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"data.{name} must be >= 1")
        if not (len(self.camera_zoom) == 2 and 0.25 <= self.camera_zoom[0] <= self.camera_zoom[1]
                <= 4.0):  # fmt: skip
            raise ValueError("data.camera_zoom: expected (low, high) with 0.25 <= low <= high "
                             f"<= 4, got {self.camera_zoom!r}")
        if self.device_workers < 0:
            raise ValueError("data.device_workers must be >= 0")
        if self.bev_train_crop < 0 or self.bev_train_crop % 16:
            raise ValueError("data.bev_train_crop: expected 0 or a multiple of 16 cells")
        if self.bev_train_crop > min(self.grid.nx, self.grid.ny):
            raise ValueError("data.bev_train_crop: larger than the grid")
        if not self.bev_frames or min(self.bev_frames) < 1:
            raise ValueError("data.bev_frames: expected one or more frame counts >= 1")
        if self.val_first < self.train_shards:
            raise ValueError(f"data.val_first ({self.val_first}) must be >= data.train_shards "
                             f"({self.train_shards}) so validation shards are held out")

    def frames_of(self, shard: int) -> int:
        """LiDAR frames accumulated in the BEV samples of shard ``shard``."""
        return self.bev_frames[shard % len(self.bev_frames)]


@dataclasses.dataclass(frozen=True, slots=True)
class LossConfig:
    """Loss terms: softmax cross-entropy + soft Dice on the three map classes (thin, rare
    classes: Dice weighs each class equally whatever its pixel count), plus PIDNet's extra
    terms when the model has the heads (paper's l0..l3 weights: 0.4, 20, 1, 1)."""

    dice_weight: float = 1.0  # weight of (1 - mean Dice over lane_divider, stop_line, ped_crossing)
    class_weights: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)  # CE weight per class (bg first)
    aux_weight: float = 0.4  # PIDNet: CE of the P-branch auxiliary head (l0)
    boundary_weight: float = 20.0  # PIDNet: class-balanced BCE of the boundary head (l1)
    bas_weight: float = 1.0  # PIDNet: boundary-awareness CE where sigmoid(D) > bas_threshold (l3)
    bas_threshold: float = 0.8

    def __post_init__(self):
        if len(self.class_weights) != 4 or min(self.class_weights) < 0:
            raise ValueError("loss.class_weights: expected 4 non-negative numbers")


@dataclasses.dataclass(frozen=True, slots=True)
class SegNetConfig:
    """A training run of one segmentation network.

    Defaults follow the paper (Implementation Details): AdamW, lr 1e-4, betas (0.9, 0.999),
    weight decay 0.01, lr x0.1 at 60 % and 90 % of training.
    """

    model: str = "pidnet"  # unet | pidnet | vit_adapter
    modality: str = "camera"  # camera (RGB, 3 channels) | bev (BEV grid, see bev_input)
    # BEV network input (irujax.stages.bev.BEV_INPUTS): "ring_contrast" (contrast against each range
    # ring's asphalt, rank, occupancy, height; 4 channels) or "intensity" (mean intensity and
    # occupancy, 2 channels: the input of networks trained before ring_contrast)
    bev_input: str = "ring_contrast"
    unet: UNetSize = UNetSize()
    pidnet: PIDNetSize = PIDNetSize()
    vit_adapter: ViTAdapterSize = ViTAdapterSize()
    steps: int = 2000  # optimizer steps in total
    batch_size: int = 8  # global batch (split over all devices)
    seed: int = 0  # init, data order and augmentation
    lr: float = 1e-4
    lr_decay_at: tuple[float, ...] = (0.6, 0.9)  # fractions of `steps` where lr *= lr_decay
    lr_decay: float = 0.1
    b1: float = 0.9
    b2: float = 0.999
    weight_decay: float = 0.01
    eval_every: int = 500  # validation mIoU every this many steps (and at the end)
    checkpoint_every: int = 250  # train-state checkpoint every this many steps (and at the end)
    keep_checkpoints: int = 2
    log_every: int = 10  # loss fetched to the host (progress bar, metrics.jsonl) every this many
    eval_batch_size: int = 0  # 0 = batch_size
    export_dtype: str = "float16"  # dtype of the exported model's stored weights
    # fine-tuning: the weights of this exported network (a checkpoint directory, e.g. a run's
    # model/, or "default" for the shipped network of `modality`) start the run instead of a
    # random init; it must be this config's architecture, sizes and input. "" = random init
    init_from: str = ""
    data: DataConfig = DataConfig()
    loss: LossConfig = LossConfig()

    def __post_init__(self):
        if self.model not in ARCHITECTURES:
            raise ValueError(f"model: expected one of {', '.join(ARCHITECTURES)}, "
                             f"got {self.model!r}")
        if self.modality not in ("camera", "bev"):
            raise ValueError(f"modality: expected camera or bev, got {self.modality!r}")
        if self.bev_input not in BEV_INPUTS:
            raise ValueError(f"bev_input: expected one of {', '.join(BEV_INPUTS)}, "
                             f"got {self.bev_input!r}")
        for name in ("steps", "batch_size", "eval_every", "checkpoint_every", "keep_checkpoints",
                     "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")
        if not self.lr > 0:
            raise ValueError("lr must be > 0")
        if any(not 0 < f <= 1 for f in self.lr_decay_at) or list(self.lr_decay_at) != sorted(
                self.lr_decay_at):
            raise ValueError("lr_decay_at: expected increasing fractions in (0, 1]")
        if self.export_dtype not in ("float32", "float16", "bfloat16"):
            raise ValueError("export_dtype: expected float32, float16 or bfloat16")

    @property
    def in_channels(self) -> int:
        return 3 if self.modality == "camera" else input_channels(self.bev_input)

    @property
    def sizes(self) -> dict:
        """The chosen architecture's size keywords."""
        return dataclasses.asdict(getattr(self, self.model))

    @property
    def input_size(self) -> tuple[int, int]:
        """(width, height) of the network input: the camera image, or the BEV grid shown as an
        image of ``ny`` columns and ``nx`` rows (arrays are indexed ``[i, j] = [x, y]``)."""
        if self.modality == "camera":
            return (self.data.image_width, self.data.image_height)
        return (self.data.grid.ny, self.data.grid.nx)
