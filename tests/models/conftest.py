"""Tiny instances of every architecture, built once per session (Flax init is slow on CPU)."""

import pytest
from flax import nnx

from irujax import models

TINY_SIZES = {
    "unet": dict(base=4, depth=2, max_width=16),
    "pidnet": dict(planes=4, ppm_planes=4, head_planes=8, m=1, n=1),
    "vit_adapter": dict(dim=16, depth=2, vit_heads=2, interactions=2, conv_inplanes=4,
                        deform_heads=2, points=2, head_width=8, pos_grid=(4, 4)),
}
"""Small but structurally complete sizes (every module of the architecture is present)."""


@pytest.fixture(scope="session")
def tiny_models():
    """name -> tiny 3-channel, 4-class model (seed 0)."""
    return {
        name: models.build(name, in_channels=3, num_classes=4, rngs=nnx.Rngs(0), **size)
        for name, size in TINY_SIZES.items()
    }


@pytest.fixture(scope="session")
def tiny_forward(tiny_models):
    """name -> jitted ``x -> (logits, aux_logits, boundary_logits)`` of the tiny model
    (``heads(x, train=True)``; eager NNX calls compile every op and are far slower)."""
    import jax

    out = {}
    for name, model in tiny_models.items():
        graphdef, state = nnx.split(model)
        fn = jax.jit(lambda s, x, g=graphdef: tuple(nnx.merge(g, s).heads(x, train=True)))
        out[name] = lambda x, fn=fn, s=state: fn(s, x)
    return out
