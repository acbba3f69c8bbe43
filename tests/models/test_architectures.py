"""U-Net, PIDNet and ViT-Adapter: structure against published sizes, resolution handling,
batch independence, jit/eager agreement, training heads, determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from irujax import models
from irujax.errors import ConfigError
from tests.models.conftest import TINY_SIZES

NAMES = list(TINY_SIZES)


def _params_without(model, skip):
    flat = nnx.to_flat_state(nnx.state(model, nnx.Param))
    return int(sum(np.prod(v.shape) for k, v in flat if k[0] not in skip))


def test_pidnet_s_has_the_published_parameter_count():
    """PIDNet-S (m=2, n=3, planes 32, PAPPM 96, head 128), 19 classes, inference heads only:
    7.62M parameters as published (GroupNorm has BatchNorm's two parameters per channel)."""
    m = nnx.eval_shape(lambda: models.build(
        "pidnet", in_channels=3, num_classes=19, rngs=nnx.Rngs(0),
        planes=32, ppm_planes=96, head_planes=128))
    n = _params_without(m, skip={"head_p", "head_d"})
    assert abs(n - 7.62e6) / 7.62e6 < 0.003, n


def test_unet_with_paper_widths_has_the_usual_parameter_count():
    """Ronneberger's widths 64..1024, RGB in, 2 classes: the usual 31.04M."""
    m = nnx.eval_shape(lambda: models.build(
        "unet", in_channels=3, num_classes=2, rngs=nnx.Rngs(0), base=64, depth=4,
        max_width=1024))
    n = models.count_params(m)
    assert abs(n - 31.04e6) / 31.04e6 < 0.002, n


def _padding_cases():
    """Every network at (33, 47); (7, 70) for the convolutional ones; the ViT-Adapter's
    (7, 70) and the unpadded (16, 16) under -m slow (20-25 s of CI each)."""
    for name in NAMES:
        for hw in ((33, 47), (16, 16), (7, 70)):
            slow = hw == (16, 16) or (hw == (7, 70) and name == "vit_adapter")
            yield pytest.param(name, hw, marks=pytest.mark.slow) if slow else (name, hw)


@pytest.mark.parametrize("name,hw", list(_padding_cases()))
def test_logits_at_input_resolution_equal_explicit_padding(tiny_forward, name, hw, rng):
    """Any size works: the logits have the input's size and equal the logits of the input
    zero-padded by hand to the network's multiple, cropped (the internal pad/crop is exact)."""
    fwd = tiny_forward[name]
    x = jnp.asarray(rng.normal(size=(1, *hw, 3)).astype(np.float32))
    y = fwd(x)[0]
    assert y.shape == (1, *hw, 4)
    multiple = {"unet": 4, "pidnet": 8, "vit_adapter": 32}[name]
    H = -(-hw[0] // multiple) * multiple
    W = -(-hw[1] // multiple) * multiple
    xp = jnp.pad(x, ((0, 0), (0, H - hw[0]), (0, W - hw[1]), (0, 0)))
    yp = fwd(xp)[0]
    np.testing.assert_allclose(np.asarray(y), np.asarray(yp[:, : hw[0], : hw[1]]), atol=1e-5)
    assert np.isfinite(np.asarray(y)).all()


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow)
                                  if n == "vit_adapter" else n for n in NAMES])  # fmt: skip
def test_batch_elements_are_independent(tiny_forward, name, rng):
    """GroupNorm and attention never mix images of a batch."""
    fwd = tiny_forward[name]
    x = jnp.asarray(rng.normal(size=(3, 32, 32, 3)).astype(np.float32))
    batch = np.asarray(fwd(x)[0])
    singles = np.concatenate([np.asarray(fwd(x[i : i + 1])[0]) for i in range(3)])
    np.testing.assert_allclose(batch, singles, atol=1e-5)
    # and the output depends on the input (not a constant map)
    assert np.abs(batch[0] - batch[1]).max() > 1e-4


def test_pidnet_training_heads(tiny_models, tiny_forward, rng):
    """train=True adds the P and D heads at the input size; the main logits are unchanged."""
    x = jnp.asarray(rng.normal(size=(2, 24, 40, 3)).astype(np.float32))
    logits, aux, boundary = tiny_forward["pidnet"](x)
    assert aux.shape == (2, 24, 40, 4)
    assert boundary.shape == (2, 24, 40, 1)
    graphdef, state = nnx.split(tiny_models["pidnet"])
    infer = jax.jit(lambda s, x: nnx.merge(graphdef, s)(x))(state, x)
    np.testing.assert_allclose(np.asarray(logits), np.asarray(infer), atol=1e-6)
    assert not np.allclose(np.asarray(aux), np.asarray(logits))


@pytest.mark.parametrize("name", ["unet", "vit_adapter"])
def test_single_head_models_have_no_training_heads(tiny_forward, name, rng):
    x = jnp.asarray(rng.normal(size=(1, 32, 32, 3)).astype(np.float32))
    _, aux, boundary = tiny_forward[name](x)
    assert aux is None and boundary is None


@pytest.mark.parametrize("name", NAMES)
def test_init_is_deterministic_for_a_seed(tiny_models, name):
    again = models.build(name, in_channels=3, num_classes=4, rngs=nnx.Rngs(0),
                         **TINY_SIZES[name])
    other = models.build(name, in_channels=3, num_classes=4, rngs=nnx.Rngs(1),
                         **TINY_SIZES[name])
    a = jax.tree.leaves(nnx.state(tiny_models[name], nnx.Param))
    b = jax.tree.leaves(nnx.state(again, nnx.Param))
    c = jax.tree.leaves(nnx.state(other, nnx.Param))
    assert all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))
    assert any(not np.array_equal(u, v) for u, v in zip(a, c, strict=True))


def test_vit_adapter_position_embedding_resizes(tiny_models, rng):
    """The stored 4x4 grid is used as is for a 64x64 input and resized for others."""
    model = tiny_models["vit_adapter"]
    pe = model._pos_embed(4, 4)
    np.testing.assert_array_equal(np.asarray(pe), np.asarray(model.pos_embed[...]))
    assert model._pos_embed(2, 6).shape == (1, 12, 16)


def test_build_rejects_unknown_names_and_sizes():
    with pytest.raises(ConfigError, match="unknown architecture"):
        models.build("deeplab", in_channels=3, rngs=nnx.Rngs(0))
    with pytest.raises(ConfigError, match="model_size"):
        models.build("unet", in_channels=3, rngs=nnx.Rngs(0), planes=3)
    with pytest.raises(ConfigError, match="model_size"):
        models.build("vit_adapter", in_channels=3, rngs=nnx.Rngs(0), depth=3)
