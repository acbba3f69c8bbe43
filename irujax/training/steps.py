"""The core of segmentation training that the library itself uses: the optimizer and its
learning-rate schedule, the networks a run starts from, the jitted train and eval steps, the
order of training batches and the orbax train-state checkpoints.

``python -m train.segnet`` (``train.trainer``) runs the full loop on simulated shards with these
pieces; ``irujax adapt`` (``irujax.adapt``) fine-tunes a network at one site with the same
ones, so a site-adapted network is trained exactly as a shipped one is (``train/`` is the
scripts' package and the library never imports it).

Determinism: parameters come from ``nnx.Rngs(seed)``, batch ``s`` from
``batch_indices(n, B, seed, s)``, augmentation from ``fold_in(key(seed), s)`` split per sample
of the global batch; nothing depends on how many steps ran before in the process.
"""

import dataclasses
import functools
import logging
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from irujax import models
from irujax.errors import ConfigError
from irujax.models import checkpoint, normalize_camera
from irujax.stages import bev
from irujax.training import augment, losses
from irujax.training.config import SegNetConfig
from irujax.types import NUM_CLASSES

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Optimiser
# --------------------------------------------------------------------------------------------


def decay_boundaries(cfg: SegNetConfig) -> list[int]:
    """Update indices at which the learning rate drops: ``round(f * steps)`` per fraction."""
    return [int(round(f * cfg.steps)) for f in cfg.lr_decay_at]


def lr_schedule(cfg: SegNetConfig) -> optax.Schedule:
    """The paper's step schedule: ``lr * lr_decay ** (number of boundaries <= count)``.

    ``count`` is the number of updates already applied, so update ``k`` (0-based) uses
    ``lr(k)``; with 100 steps and decays at 0.6 and 0.9, updates 0-59 use lr, 60-89 lr/10 and
    90-99 lr/100 (the paper's epochs 60 and 90 of 100).
    """
    bounds = decay_boundaries(cfg)

    def schedule(count):
        factor = jnp.ones((), jnp.float32)
        for b in bounds:
            factor = factor * jnp.where(count >= b, jnp.float32(cfg.lr_decay), jnp.float32(1.0))
        return jnp.float32(cfg.lr) * factor

    return schedule


def make_optimizer(cfg: SegNetConfig) -> optax.GradientTransformation:
    """AdamW (decoupled weight decay scaled by the learning rate, as PyTorch's AdamW)."""
    return optax.adamw(lr_schedule(cfg), b1=cfg.b1, b2=cfg.b2, weight_decay=cfg.weight_decay)


def make_model(cfg: SegNetConfig) -> nnx.Module:
    return models.build(cfg.model, in_channels=cfg.in_channels, num_classes=NUM_CLASSES,
                        rngs=nnx.Rngs(cfg.seed), **cfg.sizes)


def init_path(cfg: SegNetConfig) -> Path:
    """The checkpoint directory ``cfg.init_from`` names (``default``: the shipped network of
    the run's modality)."""
    branch = "camera" if cfg.modality == "camera" else "bev"
    return checkpoint.default_path(branch) if cfg.init_from == "default" else Path(cfg.init_from)


def init_member(cfg: SegNetConfig, meta: dict) -> int | None:
    """The member of ensemble checkpoint ``meta`` that a run of ``cfg`` starts from (its
    architecture, sizes and, for BEV, input), or None when it has none."""
    from irujax.models.ensemble import member_index

    return member_index(meta, architecture=cfg.model, sizes=cfg.sizes,
                        bev_input=cfg.bev_input if cfg.modality == "bev" else None)


def initial_model(cfg: SegNetConfig) -> nnx.Module:
    """The network a fresh run starts from: ``make_model``'s random init, or with
    ``cfg.init_from`` the weights (float32) of that exported network.

    An ensemble checkpoint (``irujax.models.ensemble``) gives the member of ``cfg``'s
    architecture, sizes and input.

    Raises:
      ConfigError: ``init_from`` is another architecture, size or input than ``cfg``'s.
      MissingDataError / DataFormatError: it is not a readable checkpoint directory.
    """
    model = make_model(cfg)
    if not cfg.init_from:
        return model
    branch = "camera" if cfg.modality == "camera" else "bev"
    path = init_path(cfg)
    loaded, meta = models.load(path)
    if meta.get("architecture") == "ensemble":  # start from the member this run trains
        i = init_member(cfg, meta)
        if i is None:
            kinds = ", ".join(f"{m.get('architecture')} on {m.get('bev_input') or 'intensity'}"
                              for m in meta.get("member_meta") or ())
            raise ConfigError(f"{path} is an ensemble ({kinds}) with no member of this run's "
                              f"architecture, sizes and input", field="init_from")
        loaded, meta = loaded.members[i], meta["member_meta"][i]
    want = {"architecture": cfg.model, "modality": branch, "sizes": cfg.sizes}
    have = {"architecture": meta.get("architecture"), "modality": meta.get("modality"),
            "sizes": meta.get("sizes")}
    if branch == "bev":  # networks from before the ring-contrast input have no bev_input
        want["bev_input"] = cfg.bev_input
        have["bev_input"] = meta.get("bev_input") or "intensity"
    for key, value in want.items():
        if have[key] != value:
            raise ConfigError(f"{path} is a network with {key} {have[key]!r}; this run needs "
                              f"{value!r}", field="init_from")
    state = nnx.to_pure_dict(nnx.state(loaded))
    shapes = jax.tree.map(lambda a: (a.shape, a.dtype), nnx.to_pure_dict(nnx.state(model)))
    if jax.tree.map(lambda a: (a.shape, a.dtype), state) != shapes:
        raise ConfigError(f"{path}: its variables do not fit this run's network",
                          field="init_from")
    graphdef, target = nnx.split(model)
    nnx.replace_by_pure_dict(target, state)
    log.info("initialised from %s (trained %s steps)", path,
             meta.get("training", {}).get("steps", "?"))
    return nnx.merge(graphdef, target)


# --------------------------------------------------------------------------------------------
# Jitted steps
# --------------------------------------------------------------------------------------------


def prepare_batch(cfg: SegNetConfig, inputs, labels, key, *, train: bool):
    """Stored arrays -> network inputs and int32 labels (augmented when ``train`` and
    ``cfg.data.augment``); inside jit."""
    labels = labels.astype(jnp.int32)
    if cfg.modality == "camera":
        if train and cfg.data.augment:
            keys = jax.random.split(key, inputs.shape[0])
            zoom = tuple(float(z) for z in cfg.data.camera_zoom)
            x01, labels = jax.vmap(functools.partial(augment.augment_camera, zoom=zoom))(
                keys, inputs, labels)  # fmt: skip
        else:
            x01 = inputs.astype(jnp.float32) * (1.0 / 255.0)
        return normalize_camera(x01), labels
    stats = inputs.astype(jnp.float32)  # irujax.stages.bev.cell_stats per sample
    if train and cfg.data.augment:
        keys = jax.random.split(key, inputs.shape[0])
        stats, labels = jax.vmap(functools.partial(augment.augment_bev, grid=cfg.data.grid))(
            keys, stats, labels)
    to_input = functools.partial(bev.network_input, kind=cfg.bev_input, grid=cfg.data.grid)
    x = jax.vmap(to_input)(stats)
    crop = cfg.data.bev_train_crop
    if train and crop:
        keys = jax.random.split(jax.random.fold_in(key, 7), inputs.shape[0])
        x, labels = jax.vmap(functools.partial(_random_crop, size=crop))(keys, x, labels)
    return x, labels


def _random_crop(key, x, labels, *, size: int):
    """A random ``size`` x ``size`` window of a (nx, ny, c) input and its (nx, ny) labels."""
    nx, ny = labels.shape
    ki, kj = jax.random.split(key)
    i = jax.random.randint(ki, (), 0, nx - size + 1)
    j = jax.random.randint(kj, (), 0, ny - size + 1)
    return (jax.lax.dynamic_slice(x, (i, j, 0), (size, size, x.shape[-1])),
            jax.lax.dynamic_slice(labels, (i, j), (size, size)))


@dataclasses.dataclass
class Steps:
    """The jitted train and eval steps of one run, with their shardings."""

    mesh: Mesh
    replicated: NamedSharding
    batch: NamedSharding
    train: Callable
    evaluate: Callable


def make_steps(cfg: SegNetConfig, model_def, opt_def, devices) -> Steps:
    mesh = Mesh(np.asarray(devices), ("data",))
    repl = NamedSharding(mesh, P())
    batch = NamedSharding(mesh, P("data"))
    aug_key = jax.random.fold_in(jax.random.key(cfg.seed), 1)

    def train_fn(model_state, opt_state, inputs, labels, step):
        model = nnx.merge(model_def, model_state)
        opt = nnx.merge(opt_def, opt_state)
        x, y = prepare_batch(cfg, inputs, labels, jax.random.fold_in(aug_key, step), train=True)

        def loss_fn(m):
            return losses.segmentation_loss(m.heads(x, train=True), y, cfg=cfg.loss)

        (_, terms), grads = nnx.value_and_grad(loss_fn, has_aux=True)(model)
        # optax's Adam bias correction computes float ** int32 step; allow that promotion
        # here even where a caller (the test suite) makes promotion strict
        with jax.numpy_dtype_promotion("standard"):
            opt.update(model, grads)
        return nnx.state(model), nnx.state(opt), terms

    def eval_fn(model_state, inputs, labels):
        model = nnx.merge(model_def, model_state)
        x, y = prepare_batch(cfg, inputs, labels, None, train=False)
        return losses.confusion_matrix(model(x), y)

    train = jax.jit(train_fn, in_shardings=(repl, repl, batch, batch, repl),
                    out_shardings=(repl, repl, repl), donate_argnums=(0, 1))
    evaluate = jax.jit(eval_fn, in_shardings=(repl, batch, batch), out_shardings=repl)
    return Steps(mesh, repl, batch, train, evaluate)


def batch_indices(n: int, batch_size: int, seed: int, step: int) -> np.ndarray:
    """Sample indices of training step ``step``: consecutive slices of epoch permutations.

    Epoch ``e`` is ``default_rng([seed, e]).permutation(n)``; step ``s`` takes positions
    ``[s * B, (s + 1) * B)`` of their concatenation. Every sample is seen once per epoch, and
    the result depends only on the arguments (a resumed run reads what an uninterrupted one
    would).
    """
    if n < 1:
        raise ConfigError("the training split is empty", field="data")
    start = step * batch_size
    out = []
    pos = start
    while len(out) < batch_size:
        epoch, off = divmod(pos, n)
        perm = np.random.default_rng([seed, epoch]).permutation(n)
        take = perm[off: off + batch_size - len(out)]
        out.extend(take.tolist())
        pos += len(take)
    return np.asarray(out, np.int64)


# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------


def _target(abs_tree, sharding):
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding),
                        abs_tree)


def checkpoint_manager(workdir: Path, cfg: SegNetConfig):
    """The orbax manager of a run's train states, in ``workdir/checkpoints`` (synchronous)."""
    import orbax.checkpoint as ocp

    return ocp.CheckpointManager(
        (workdir / "checkpoints").absolute(),
        options=ocp.CheckpointManagerOptions(max_to_keep=cfg.keep_checkpoints, create=True,
                                             enable_async_checkpointing=False))


def save_state(mngr, step: int, model_state, opt_state, meta: dict) -> None:
    """Saves step ``step``: model and optimizer state and the JSON ``meta``."""
    import orbax.checkpoint as ocp

    tree = {"model": nnx.to_pure_dict(model_state), "opt": nnx.to_pure_dict(opt_state)}
    mngr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(tree),
                                            meta=ocp.args.JsonSave(meta)), force=True)
    mngr.wait_until_finished()


def restore_state(mngr, step: int, abs_model_state, abs_opt_state, sharding):
    """Restores step ``step`` onto the abstract states (with ``sharding``); returns
    ``(model_state, opt_state, meta)``."""
    import orbax.checkpoint as ocp

    target = {"model": _target(nnx.to_pure_dict(abs_model_state), sharding),
              "opt": _target(nnx.to_pure_dict(abs_opt_state), sharding)}
    r = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target),
                                                   meta=ocp.args.JsonRestore()))
    nnx.replace_by_pure_dict(abs_model_state, r["state"]["model"])
    nnx.replace_by_pure_dict(abs_opt_state, r["state"]["opt"])
    return abs_model_state, abs_opt_state, dict(r["meta"])
