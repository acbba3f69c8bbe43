"""Sensor-invariant BEV network input: intensity contrast against each range ring's asphalt.

A LiDAR's intensity scale is the sensor's own: 8-bit counts, calibrated reflectivity in [0, 1],
saturated paint, a falloff with range that differs from one model to the next. What all of
them share is that retro-reflective paint returns several times brighter than the asphalt
around it *at the same range*. So the BEV network does not see the raw mean intensity of a cell
(``irujax.stages.bev.bev_image``) but its contrast against the asphalt level of its range ring, its
rank within that ring, whether the cell holds a return, and its height above the ground.

Definitions, for the occupied cells (``count > 0``) of a ``GridSpec``; every channel is 0 in
empty cells:

- range ring of cell ``(i, j)``: ``r = floor(hypot(x_i, y_j) / RING_WIDTH)`` for its centre
  ``(x_i, y_j)`` in the sensor frame (the sensor at the origin);
- log intensity ``L = log(clip(I, INTENSITY_FLOOR, 1))`` of the cell's mean intensity ``I``,
  binned into ``BINS`` equal bins on ``[log(INTENSITY_FLOOR), 0]``;
- each ring's histogram of ``L`` over its occupied cells. A ring with fewer than
  ``MIN_RING_CELLS`` occupied cells borrows its neighbours: the histogram is summed over rings
  ``r - k .. r + k`` for the smallest ``k`` in ``RING_SPREAD`` that reaches that count (the
  largest ``k`` otherwise);
- the ring's *asphalt level* ``A_r``, one of ``LEVELS``:

  - ``"median"`` (the BEV networks' input, ``INPUT_KIND``): the median of that histogram
    (linear inside the median bin). Paint covers far less than half of most rings, so the
    median is the road surface;
  - ``"road"`` (the paint evidence of ``irujax.evidence``): the median of the road surface's
    bins only, in two passes. First the ``SEED_QUANTILE`` quantile ``S_r`` (linear inside its
    bin): asphalt while paint covers less than ``1 - SEED_QUANTILE`` of the ring's cells.
    Then the median (linear inside its bin) of the bins whose centre lies below ``S_r +
    ASPHALT_CUT``: the ring without its paint. Near the sensor a zebra running along a ring,
    with traffic hiding the asphalt between its bars, can cover half of a ring's *observed*
    cells; the plain median then jumps to the paint's level in one remap and not in the
    next, and the zebra's contrast collapses with it. The networks were trained on the
    plain median, so their input keeps it;

- channel 0, log contrast: ``clip(L - A_r, *CONTRAST_RANGE) / CONTRAST_SCALE`` (paint 4x the
  asphalt gives log 4 / 2 = 0.69);
- channel 1, rank: the mid-rank of the cell's bin in its ring's histogram, ``(C(b - 1) +
  H(b) / 2) / N`` with ``C`` the cumulative histogram, in [0, 1]: unchanged by any monotone
  change of the intensity scale;
- channel 2, occupancy: 1.0;
- channel 3, height: ``clip((z - g(x, y)) / HEIGHT_SCALE, -1, 1)`` with ``z`` the cell's mean
  point height and ``g`` the plane fitted to the occupied cells' ``(x, y, z)`` by least squares,
  then refitted three times to the cells whose residual is within ``PLANE_TRIMS`` (0.3, 0.1,
  then 0.05 m).
  Kerbs and raised sidewalks sit above it, gutters below.

Channel 0 changes with a power-law change of the intensity scale (``I -> a I^g`` multiplies
``L - A_r`` by ``g``); channel 1 does not; training randomizes such curves so the network uses
both. The constants are part of the input's definition: a network is trained for one
(``INPUT_KIND``), and its checkpoint says which.

>>> import numpy as np
>>> from irujax.types import GridSpec
>>> g = GridSpec(x_min=10.0, y_min=-5.0, cell=0.5, nx=20, ny=20)
>>> mean = np.full(g.shape, 0.05, np.float32); mean[10, 10] = 0.2   # paint 4x the asphalt
>>> f = ring_contrast_features(mean, np.ones(g.shape, bool), np.zeros(g.shape, np.float32), grid=g)
>>> round(float(f[10, 10, 0]) * CONTRAST_SCALE, 1), abs(float(f[0, 0, 0])) < 0.02
(1.4, True)
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from irujax.types import GridSpec

INPUT_KIND = "ring_contrast"
"""The name a BEV checkpoint's ``meta["bev_input"]`` gives this input (``"intensity"`` is
``irujax.stages.bev.bev_image``, the input of networks trained before it)."""

CHANNELS = 4
RING_WIDTH = 2.0  # metres
BINS = 256
INTENSITY_FLOOR = 1e-3
MIN_RING_CELLS = 256
LEVELS = ("median", "road")  # the asphalt levels a ring may take
SEED_QUANTILE = 0.25  # the first pass of the "road" asphalt level
ASPHALT_CUT = math.log(2.5)  # cells this far (log) above the first pass are not asphalt
RING_SPREAD = (0, 1, 2, 4, 8, 16, 32)  # rings borrowed on each side when a ring is sparse
CONTRAST_RANGE = (-2.0, 4.0)  # natural-log contrast kept: 0.14x .. 55x the asphalt
CONTRAST_SCALE = 2.0
HEIGHT_SCALE = 0.1  # metres
PLANE_TRIMS = (0.3, 0.1, 0.05)  # metres: residuals kept by the successive refits

_LOG_MIN = math.log(INTENSITY_FLOOR)
_BIN = -_LOG_MIN / BINS

_In = Array | np.ndarray


def ring_index(grid: GridSpec) -> tuple[np.ndarray, int]:
    """(nx, ny) int32 range ring of every cell centre, and the number of rings."""
    xs, ys = grid.cell_centers()
    r = np.hypot(xs[:, None], ys[None, :])
    ring = np.floor(r / RING_WIDTH).astype(np.int32)
    return ring, int(ring.max()) + 1


def _log_bins(mean_intensity: jax.Array) -> tuple[jax.Array, jax.Array]:
    log_i = jnp.log(jnp.clip(mean_intensity, INTENSITY_FLOOR, 1.0))
    b = jnp.clip(jnp.floor((log_i - _LOG_MIN) / _BIN), 0, BINS - 1).astype(jnp.int32)
    return log_i, b


def ring_histograms(
    mean_intensity: Float[_In, "nx ny"], occupied: Bool[_In, "nx ny"], *, grid: GridSpec
) -> Float[Array, "r bins"]:
    """Per ring, the histogram of binned log intensity over its occupied cells, widened over
    neighbouring rings where a ring is sparse (see the module docstring)."""
    ring, num_rings = ring_index(grid)
    _, b = _log_bins(jnp.asarray(mean_intensity, jnp.float32))
    occ = jnp.asarray(occupied).astype(jnp.float32)
    ids = jnp.asarray(ring) * BINS + b
    hist = jax.ops.segment_sum(occ.reshape(-1), ids.reshape(-1), num_segments=num_rings * BINS)
    hist = hist.reshape(num_rings, BINS)
    # window sums over rings r-k..r+k from one cumulative sum along the ring axis
    cum = jnp.concatenate([jnp.zeros((1, BINS), jnp.float32), jnp.cumsum(hist, axis=0)])
    r = jnp.arange(num_rings)
    chosen = hist
    done = jnp.sum(hist, axis=1) >= MIN_RING_CELLS
    for k in RING_SPREAD[1:]:
        hi = jnp.minimum(r + k + 1, num_rings)
        lo = jnp.maximum(r - k, 0)
        wide = cum[hi] - cum[lo]
        chosen = jnp.where(done[:, None], chosen, wide)
        done = done | (jnp.sum(wide, axis=1) >= MIN_RING_CELLS)
    return chosen


def _quantile(hist: jax.Array, cdf: jax.Array, target: jax.Array) -> jax.Array:
    """Per row, the log intensity where the cumulative histogram reaches ``target`` (linear
    inside the bin that reaches it)."""
    m = jnp.argmax(cdf >= target[:, None], axis=1)
    below = jnp.where(m > 0, jnp.take_along_axis(cdf, (m - 1)[:, None], 1)[:, 0], 0.0)
    in_bin = jnp.take_along_axis(hist, m[:, None], 1)[:, 0]
    frac = jnp.clip((target - below) / jnp.maximum(in_bin, 1e-9), 0.0, 1.0)
    return _LOG_MIN + (m.astype(jnp.float32) + frac) * _BIN


def ring_levels(
    mean_intensity: Float[_In, "nx ny"], occupied: Bool[_In, "nx ny"], *, grid: GridSpec,
    level: str = "median",
) -> tuple[Float[Array, "nx ny"], Float[Array, "nx ny"]]:
    """Each cell's ring asphalt level ``A_r`` (log units; ``level``, one of ``LEVELS``) and
    mid-rank in its ring."""
    if level not in LEVELS:
        raise ValueError(f"level must be one of {LEVELS}, got {level!r}")
    ring, _ = ring_index(grid)
    hist = ring_histograms(mean_intensity, occupied, grid=grid)
    total = jnp.sum(hist, axis=1)
    cdf = jnp.cumsum(hist, axis=1)
    if level == "median":
        asphalt = _quantile(hist, cdf, 0.5 * total)
    else:
        seed = _quantile(hist, cdf, SEED_QUANTILE * total)
        centres = _LOG_MIN + (jnp.arange(BINS, dtype=jnp.float32) + 0.5) * _BIN
        road = jnp.where(centres[None, :] < (seed + ASPHALT_CUT)[:, None], hist, 0.0)
        asphalt = _quantile(road, jnp.cumsum(road, axis=1), 0.5 * jnp.sum(road, axis=1))
    _, b = _log_bins(jnp.asarray(mean_intensity, jnp.float32))
    rj = jnp.asarray(ring)
    h_cell = hist[rj, b]
    c_cell = cdf[rj, b]
    rank = (c_cell - 0.5 * h_cell) / jnp.maximum(total[rj], 1e-9)
    return asphalt[rj], rank


def ground_residual(
    mean_z: Float[_In, "nx ny"], occupied: Bool[_In, "nx ny"], *, grid: GridSpec
) -> Float[Array, "nx ny"]:
    """Height of each occupied cell above the trimmed least-squares plane (0 where empty)."""
    xs, ys = grid.cell_centers()
    cx, cy = grid.center
    X = jnp.asarray(np.broadcast_to((xs - cx)[:, None], grid.shape), jnp.float32)
    Y = jnp.asarray(np.broadcast_to((ys - cy)[None, :], grid.shape), jnp.float32)
    z = jnp.asarray(mean_z, jnp.float32)
    occ = jnp.asarray(occupied)
    z0 = jnp.sum(jnp.where(occ, z, 0.0)) / jnp.maximum(jnp.sum(occ), 1).astype(jnp.float32)
    dz = jnp.where(occ, z - z0, 0.0)
    basis = jnp.stack([X, Y, jnp.ones_like(X)], axis=-1).reshape(-1, 3)

    def fit(keep):
        w = keep.reshape(-1).astype(jnp.float32)
        a = basis.T @ (basis * w[:, None]) + 1e-6 * jnp.eye(3)
        coef = jnp.linalg.solve(a, basis.T @ (w * dz.reshape(-1)))
        return dz - (basis @ coef).reshape(grid.shape)

    res = fit(occ)
    for trim in PLANE_TRIMS:
        res = fit(occ & (jnp.abs(res) <= trim))
    return jnp.where(occ, res, 0.0)


def ring_contrast_features(
    mean_intensity: Float[_In, "nx ny"],
    occupied: Bool[_In, "nx ny"],
    mean_z: Float[_In, "nx ny"],
    *,
    grid: GridSpec,
    level: str = "median",
) -> Float[Array, "nx ny 4"]:
    """The BEV network's input (log contrast, rank, occupancy, height; module docstring).

    Args:
      mean_intensity: (nx, ny) mean point intensity per cell in [0, 1] (any value where empty).
      occupied: (nx, ny) bool, cells holding at least one ground return.
      mean_z: (nx, ny) mean point height per cell, metres, sensor frame.
      grid: the grid the arrays live on (its cell centres give the ranges).
      level: the rings' asphalt level (``LEVELS``): ``"median"``, the networks' input, or
        ``"road"``, robust to paint filling half a ring.

    Returns:
      (nx, ny, 4) float32, zero in empty cells.
    """
    occ = jnp.asarray(occupied)
    if occ.shape != grid.shape:
        raise ValueError(f"occupied: expected shape {grid.shape}, got {occ.shape}")
    mean = jnp.asarray(mean_intensity, jnp.float32)
    asphalt, rank = ring_levels(mean, occ, grid=grid, level=level)
    c = _contrast(mean, asphalt)
    height = jnp.clip(ground_residual(mean_z, occ, grid=grid) / HEIGHT_SCALE, -1.0, 1.0)
    f = jnp.stack([c, rank, jnp.ones_like(c), height], axis=-1)
    return jnp.where(occ[..., None], f, 0.0)


def _contrast(mean: jax.Array, asphalt: jax.Array) -> jax.Array:
    """Channel 0 from the cells' mean intensity and their rings' asphalt level (log)."""
    log_i, _ = _log_bins(mean)
    return jnp.clip(log_i - asphalt, *CONTRAST_RANGE) / CONTRAST_SCALE


def contrast(
    mean_intensity: Float[_In, "nx ny"], occupied: Bool[_In, "nx ny"], *, grid: GridSpec,
    level: str = "median",
) -> Float[Array, "nx ny"]:  # fmt: skip
    """Channel 0 of ``ring_contrast_features`` alone (the log contrast against the rings'
    asphalt ``level``; 0 in empty cells), without the rank and height channels' cost: the
    other channels do not depend on the level, so features at one level give those at
    another by replacing this channel."""
    occ = jnp.asarray(occupied)
    mean = jnp.asarray(mean_intensity, jnp.float32)
    asphalt, _ = ring_levels(mean, occ, grid=grid, level=level)
    return jnp.where(occ, _contrast(mean, asphalt), 0.0)
