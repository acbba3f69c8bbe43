"""Procedural noise in JAX: hashed value noise and band-limited fractal sums.

Integer lattice hashing (a 32-bit multiply-xorshift mix) gives a deterministic pseudo-random
value per lattice point and seed; bilinear interpolation with a smoothstep weight gives value
noise in [0, 1). ``fbm`` sums octaves and fades out every octave whose wavelength is below
twice the sampling footprint (so a far, sub-pixel texture tends to its mean instead of
aliasing).
"""

import jax.numpy as jnp
from jaxtyping import Array, Float


def _mix(h):
    h = h ^ (h >> 16)
    h = h * jnp.uint32(0x7FEB352D)
    h = h ^ (h >> 15)
    h = h * jnp.uint32(0x846CA68B)
    h = h ^ (h >> 16)
    return h


def hash2(ix, iy, seed):
    """Pseudo-random float in [0, 1) per integer lattice point (int32 arrays) and seed."""
    h = (ix.astype(jnp.uint32) * jnp.uint32(0x8DA6B343)) ^ (iy.astype(jnp.uint32) * jnp.uint32(0xD8163841))
    h = _mix(h ^ seed.astype(jnp.uint32) * jnp.uint32(0xCB1AB31F))
    return (h >> 8).astype(jnp.float32) * jnp.float32(1.0 / (1 << 24))


def value_noise(
    x: Float[Array, "*s"], y: Float[Array, "*s"], scale: float, seed: Float[Array, "*t"]
) -> Float[Array, "*s"]:
    """Smooth value noise in [0, 1) with lattice spacing ``scale`` metres."""
    u = x / scale
    v = y / scale
    fu = jnp.floor(u)
    fv = jnp.floor(v)
    tu = u - fu
    tv = v - fv
    # keep lattice indices bounded (positions are metres within a few km)
    iu = fu.astype(jnp.int32)
    iv = fv.astype(jnp.int32)
    s = jnp.floor(seed).astype(jnp.int32)
    a = hash2(iu, iv, s)
    b = hash2(iu + 1, iv, s)
    c = hash2(iu, iv + 1, s)
    d = hash2(iu + 1, iv + 1, s)
    wu = tu * tu * (3.0 - 2.0 * tu)
    wv = tv * tv * (3.0 - 2.0 * tv)
    return (a * (1 - wu) + b * wu) * (1 - wv) + (c * (1 - wu) + d * wu) * wv


def fbm(
    x: Float[Array, "*s"],
    y: Float[Array, "*s"],
    base_scale: float,
    octaves: int,
    seed: float,
    footprint: Float[Array, "*s"] | None = None,
    gain: float = 0.5,
) -> Float[Array, "*s"]:
    """Fractal sum of ``octaves`` value-noise octaves (wavelengths ``base_scale / 2**k``),
    normalised to [0, 1) with mean ~0.5. Octaves finer than twice ``footprint`` (metres per
    sample) fade to their mean."""
    total = jnp.zeros_like(x)
    norm = 0.0
    amp = 1.0
    scale = base_scale
    for k in range(octaves):
        n = value_noise(x, y, scale, jnp.float32(seed + 17.0 * k)) - 0.5
        if footprint is not None:
            w = jnp.clip(2.0 - 2.0 * footprint / (0.5 * scale), 0.0, 1.0)
            n = n * w
        total = total + amp * n
        norm += amp
        amp *= gain
        scale *= 0.5
    return 0.5 + total / norm
