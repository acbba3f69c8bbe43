"""Training augmentations for roadside views, in JAX (inside the jitted train step).

Deterministic for a key: the trainer folds the step number and the sample's position in the
global batch into the run's seed, so a resumed run draws exactly what an uninterrupted one
would, on any number of devices.

Camera (image in [0, 1], per sample):
- pose jitter: rotation +-5 deg (a camera's roll), scale log-uniform in ``zoom`` (default
  0.8-1.25: focal lengths beyond the simulator's; ``DataConfig.camera_zoom``, up to 2 for
  networks run at twice their input size too, ``CameraParams.inference_scales``), shift +-4 %
  about the image centre, and a horizontal flip with p = 0.5
  (class ids do not depend on handedness); bilinear image, nearest label; pixels that come
  from outside the frame get the ignore label;
- exposure x 2^U(-1, 1), per-channel colour gains U(0.8, 1.2), contrast U(0.6, 1.4) about the
  image mean, gamma exp(U(log 0.6, log 1.6)), desaturation to grey with p = 0.1;
- Gaussian blur (p = 0.4, sigma U(0.3, 2.0) px, 7-tap separable);
- sensor noise: Gaussian, sigma U(0, 0.05);
- JPEG-like artefacts (p = 0.5): 8x8 block DCT of YCbCr, quantised with the JPEG Annex K
  tables scaled to quality U(20, 95) (libjpeg's scaling), inverse DCT.

BEV (``irujax.stages.bev.cell_stats``: mean intensity, count, mean height; ``[i, j] = [x, y]``
cells), before the network input is computed from it:
- mirror y (p = 0.5; the sensor stays at y = 0, so the view stays physical); yaw +-3 deg about
  the sensor origin and a shift of +-1 m (nearest-cell resampling; cells from outside the grid
  are empty with the ignore label);
- another sensor's intensity response on occupied cells: ``I -> a I^g (r / 30 m)^beta`` with
  gain ``a = exp(U(log 0.5, log 2))``, gamma ``g = exp(U(log 0.5, log 2))``, falloff
  ``beta = U(-0.7, 0.7)`` (``r`` the cell's range); with p = 0.3 saturation at s = U(0.2, 0.8)
  (``min(I, s) / s``: paint that clips); multiplicative noise ``exp(sigma N)``, sigma
  U(0, 0.2), and additive noise sigma U(0, 0.02); clipped to [0, 1];
- height noise sigma U(0, 0.02) m;
- cell dropout: each occupied cell emptied with p = U(0, 0.5) (fewer frames, occlusion).
"""


import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int, Key, UInt8

from irujax.types import GridSpec
from irujax.training.losses import IGNORE

CAMERA_ZOOM = (0.8, 1.25)  # default scale jitter of camera samples (module docstring)
# BEV sensor-response ranges (module docstring)
BEV_LOG_GAIN = (math.log(0.5), math.log(2.0))
BEV_LOG_GAMMA = (math.log(0.5), math.log(2.0))
BEV_FALLOFF = (-0.7, 0.7)
BEV_SATURATION = (0.2, 0.8)
BEV_SATURATION_P = 0.3
BEV_LOG_NOISE = 0.2
BEV_NOISE = 0.02
BEV_Z_NOISE = 0.02
BEV_DROPOUT = 0.5

# JPEG Annex K quantisation tables (luminance, chrominance)
_Q_LUMA = np.array([
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55,
    14, 13, 16, 24, 40, 57, 69, 56, 14, 17, 22, 29, 51, 87, 80, 62,
    18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99], np.float32)
_Q_CHROMA = np.array([
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99,
    24, 26, 56, 99, 99, 99, 99, 99, 47, 66, 99, 99, 99, 99, 99, 99] + [99] * 32, np.float32)


def _dct_matrix() -> np.ndarray:
    """Orthonormal 8-point DCT-II matrix D (rows = frequencies): X = D x D^T."""
    k = np.arange(8)[:, None]
    n = np.arange(8)[None, :]
    d = np.cos(np.pi * (2 * n + 1) * k / 16.0) * np.sqrt(2.0 / 8.0)
    d[0] /= np.sqrt(2.0)
    return d.astype(np.float32)


_DCT = _dct_matrix()


def _sample_bilinear(img: Float[Array, "h w c"], src_r: Float[Array, "h w"],
                     src_c: Float[Array, "h w"]) -> Float[Array, "h w c"]:
    """Bilinear read of ``img`` at (row, col) pixel coordinates, edge-clamped."""
    h, w, c = img.shape
    r = jnp.clip(src_r, 0.0, h - 1.0)
    q = jnp.clip(src_c, 0.0, w - 1.0)
    r0 = jnp.floor(r)
    q0 = jnp.floor(q)
    fr = (r - r0)[..., None]
    fq = (q - q0)[..., None]
    r0 = r0.astype(jnp.int32)
    q0 = q0.astype(jnp.int32)
    r1 = jnp.minimum(r0 + 1, h - 1)
    q1 = jnp.minimum(q0 + 1, w - 1)
    flat = img.reshape(h * w, c)

    def tap(rr, qq):
        return jnp.take(flat, (rr * w + qq).reshape(-1), axis=0).reshape(h, w, c)

    return ((1 - fr) * (1 - fq) * tap(r0, q0) + (1 - fr) * fq * tap(r0, q1)
            + fr * (1 - fq) * tap(r1, q0) + fr * fq * tap(r1, q1))


def _sample_nearest(arr: Array, src_r: Float[Array, "h w"], src_c: Float[Array, "h w"],
                    fill) -> Array:
    """Nearest-cell read of ``arr`` (h, w, ...) at (row, col) coordinates; ``fill`` outside."""
    h, w = arr.shape[:2]
    r = jnp.floor(src_r + 0.5).astype(jnp.int32)
    q = jnp.floor(src_c + 0.5).astype(jnp.int32)
    inside = (r >= 0) & (r < h) & (q >= 0) & (q < w)
    idx = (jnp.clip(r, 0, h - 1) * w + jnp.clip(q, 0, w - 1)).reshape(-1)
    got = jnp.take(arr.reshape(h * w, *arr.shape[2:]), idx, axis=0).reshape(arr.shape)
    inside = inside.reshape(inside.shape + (1,) * (arr.ndim - 2))
    return jnp.where(inside, got, jnp.asarray(fill, arr.dtype))


def _gaussian_blur(img: Float[Array, "h w c"], sigma: Float[Array, ""]) -> Float[Array, "h w c"]:
    taps = jnp.arange(-3, 4, dtype=jnp.float32)
    k = jnp.exp(-0.5 * (taps / sigma) ** 2)
    k = k / jnp.sum(k)
    h, w, _ = img.shape
    p = jnp.pad(img, ((3, 3), (3, 3), (0, 0)), mode="edge")
    rows = sum(k[i] * p[i:i + h] for i in range(7))  # (h, w + 6, c)
    return sum(k[i] * rows[:, i:i + w] for i in range(7))


def _jpeg_like(img: Float[Array, "h w 3"], quality: Float[Array, ""]) -> Float[Array, "h w 3"]:
    """Block-DCT quantisation round trip (no chroma subsampling, no entropy coding)."""
    h, w, _ = img.shape
    ph, pw = (-h) % 8, (-w) % 8
    x = jnp.pad(img, ((0, ph), (0, pw), (0, 0)), mode="edge") * 255.0
    m = jnp.asarray([[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5],
                     [0.5, -0.418688, -0.081312]], jnp.float32)
    ycc = jnp.einsum("hwc,dc->hwd", x, m) - jnp.asarray([128.0, 0.0, 0.0])[None, None, :]
    hh, ww = (h + ph) // 8, (w + pw) // 8
    blocks = ycc.reshape(hh, 8, ww, 8, 3)
    d = jnp.asarray(_DCT)
    coef = jnp.einsum("ki,aibjc,lj->abklc", d, blocks, d)
    # libjpeg quality scaling
    scale = jnp.where(quality < 50, 5000.0 / quality, 200.0 - 2.0 * quality)
    tables = jnp.stack([jnp.asarray(_Q_LUMA), jnp.asarray(_Q_CHROMA), jnp.asarray(_Q_CHROMA)], -1)
    q = jnp.clip(jnp.floor((tables * scale + 50.0) / 100.0), 1.0, 255.0).reshape(8, 8, 3)
    coef = jnp.round(coef / q[None, None]) * q[None, None]
    back = jnp.einsum("ki,abklc,lj->aibjc", d, coef, d).reshape(hh * 8, ww * 8, 3)
    back = back + jnp.asarray([128.0, 0.0, 0.0])[None, None, :]
    inv = jnp.asarray(np.linalg.inv(np.array(
        [[0.299, 0.587, 0.114], [-0.168736, -0.331264, 0.5], [0.5, -0.418688, -0.081312]])),
        jnp.float32)
    rgb = jnp.einsum("hwd,cd->hwc", back, inv) / 255.0
    return rgb[:h, :w]


def augment_camera(key: Key[Array, ""], image: UInt8[Array, "h w 3"], label: Int[Array, "h w"],
                   zoom: tuple[float, float] = CAMERA_ZOOM,
                   ) -> tuple[Float[Array, "h w 3"], Int[Array, "h w"]]:  # fmt: skip
    """One augmented camera sample: image in [0, 1] (normalise it next) and its label
    (``zoom``: the range of the scale jitter, see the module docstring)."""
    ks = jax.random.split(key, 16)
    u = lambda i, lo, hi: jax.random.uniform(ks[i], (), jnp.float32, lo, hi)  # noqa: E731
    h, w, _ = image.shape
    x = image.astype(jnp.float32) * (1.0 / 255.0)
    # pose jitter: dst = R s (src - c) + c + t  (flip first); invert per output pixel
    theta = u(0, -5.0, 5.0) * (math.pi / 180.0)
    s = jnp.exp(u(1, math.log(zoom[0]), math.log(zoom[1])))
    tr, tc = u(2, -0.04, 0.04) * h, u(3, -0.04, 0.04) * w
    flip = jax.random.bernoulli(ks[4])
    cr, cc = (h - 1) / 2.0, (w - 1) / 2.0
    rr, qq = jnp.meshgrid(jnp.arange(h, dtype=jnp.float32), jnp.arange(w, dtype=jnp.float32),
                          indexing="ij")
    dr, dq = rr - cr - tr, qq - cc - tc
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    src_r = (cos * dr + sin * dq) / s + cr
    src_q = (-sin * dr + cos * dq) / s + cc
    src_q = jnp.where(flip, (w - 1) - src_q, src_q)
    x = _sample_bilinear(x, src_r, src_q)
    label = _sample_nearest(label, src_r, src_q, IGNORE)
    # photometric
    x = x * jnp.exp2(u(5, -1.0, 1.0))
    x = x * jax.random.uniform(ks[6], (3,), jnp.float32, 0.8, 1.2)[None, None, :]
    mean = jnp.mean(x)
    x = jnp.clip((x - mean) * u(7, 0.6, 1.4) + mean, 0.0, 1.0)
    x = x ** jnp.exp(u(8, math.log(0.6), math.log(1.6)))
    grey = jnp.mean(x, axis=-1, keepdims=True)
    x = jnp.where(jax.random.bernoulli(ks[15], 0.1), jnp.broadcast_to(grey, x.shape), x)
    x = jnp.where(jax.random.bernoulli(ks[9], 0.4), _gaussian_blur(x, u(10, 0.3, 2.0)), x)
    x = x + u(11, 0.0, 0.05) * jax.random.normal(ks[12], x.shape, jnp.float32)
    x = jnp.clip(x, 0.0, 1.0)
    x = jnp.where(jax.random.bernoulli(ks[13], 0.5), _jpeg_like(x, u(14, 20.0, 95.0)), x)
    return jnp.clip(x, 0.0, 1.0), label


def augment_bev(key: Key[Array, ""], stats: Float[Array, "nx ny 3"], label: Int[Array, "nx ny"],
                *, grid: GridSpec) -> tuple[Float[Array, "nx ny 3"], Int[Array, "nx ny"]]:
    """One augmented BEV sample of ``irujax.stages.bev.cell_stats`` (see the module docstring)."""
    ks = jax.random.split(key, 17)
    u = lambda i, lo, hi: jax.random.uniform(ks[i], (), jnp.float32, lo, hi)  # noqa: E731
    nx, ny, _ = stats.shape
    # cell centres in metres; dst = R src + t (mirror y first); invert per output cell
    xi = grid.x_min + (jnp.arange(nx, dtype=jnp.float32) + 0.5) * grid.cell
    yj = grid.y_min + (jnp.arange(ny, dtype=jnp.float32) + 0.5) * grid.cell
    X, Y = jnp.meshgrid(xi, yj, indexing="ij")
    theta = u(0, -3.0, 3.0) * (math.pi / 180.0)
    dx, dy = X - u(1, -1.0, 1.0), Y - u(2, -1.0, 1.0)
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    sx = cos * dx + sin * dy
    sy = -sin * dx + cos * dy
    sy = jnp.where(jax.random.bernoulli(ks[3]), -sy, sy)
    src_i = (sx - grid.x_min) / grid.cell - 0.5
    src_j = (sy - grid.y_min) / grid.cell - 0.5
    label = _sample_nearest(label, src_i, src_j, IGNORE)
    moved = _sample_nearest(stats, src_i, src_j, 0.0)
    inten, count, z = moved[..., 0], moved[..., 1], moved[..., 2]
    occupied = count > 0
    # the sensor's response: a monotone curve a * I^g, a falloff (r / 30 m)^beta, saturation
    gain = jnp.exp(u(4, *BEV_LOG_GAIN))
    gamma = jnp.exp(u(5, *BEV_LOG_GAMMA))
    rng = jnp.maximum(jnp.hypot(X, Y), 1.0) / 30.0
    inten = gain * jnp.power(jnp.maximum(inten, 1e-6), gamma) * rng ** u(6, *BEV_FALLOFF)
    sat = u(7, *BEV_SATURATION)
    inten = jnp.where(jax.random.bernoulli(ks[8], BEV_SATURATION_P), jnp.minimum(inten, sat) / sat,
                      inten)
    inten = inten * jnp.exp(u(9, 0.0, BEV_LOG_NOISE) * jax.random.normal(ks[10], inten.shape))
    inten = inten + u(11, 0.0, BEV_NOISE) * jax.random.normal(ks[12], inten.shape)
    z = z + u(13, 0.0, BEV_Z_NOISE) * jax.random.normal(ks[14], z.shape)
    # cell dropout: fewer frames, occlusion
    keep = occupied & (jax.random.uniform(ks[15], inten.shape) >= u(16, 0.0, BEV_DROPOUT))
    out = jnp.stack([jnp.clip(inten, 0.0, 1.0), count, z], axis=-1)
    return jnp.where(keep[..., None], out, 0.0), label
