"""Input checks shared by the dense stages: arrays in, validated JAX arrays out.

Stages accept NumPy or JAX arrays (``StageArray``) and return JAX arrays. Shapes and dtypes
are checked in Python at trace time, so a wrong input fails with its shape in
the message instead of deep inside XLA.
"""

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

StageArray = Array | np.ndarray
"""What a stage accepts for an array argument."""


def point_cloud(points: StageArray, valid: StageArray) -> tuple[jax.Array, jax.Array]:
    """``(points (N, 3) float32, valid (N,) bool)`` as JAX arrays, or a ``ValueError``.

    >>> p, v = point_cloud(np.zeros((4, 3)), np.ones(4, bool))
    >>> p.dtype, v.shape
    (dtype('float32'), (4,))
    """
    p = jnp.asarray(points, dtype=jnp.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points: expected (N, 3), got {p.shape}")
    v = jnp.asarray(valid)
    if v.dtype != jnp.bool_ or v.shape != p.shape[:1]:
        raise ValueError(f"valid: expected bool {p.shape[:1]}, got {v.dtype} {v.shape}")
    return p, v
