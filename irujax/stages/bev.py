"""BEV gridding of ground points: scatter-mean intensity, counts, centroids and camera votes.

The paper's intensity image (Eqs. 2-3): every ground point falls in the cell
``i = floor((x - x_min) / cell)``, ``j = floor((y - y_min) / cell)`` of an
``irujax.types.GridSpec`` (float32 arithmetic, in exactly this order, in both backends), and a
cell's grey value is the mean intensity of its points, ``G(i, j) = sum_p T_p / N(i, j)``.
Points outside ``[0, nx) x [0, ny)`` or with ``valid = False`` are dropped.

Backends: ``"warp"`` (``kernels.bev``, atomic adds; the reference kernels) and ``"jnp"``
(``jax.ops.segment_sum``). Counts and votes agree exactly; float sums agree up to float32
summation order.

Accumulation over frames is a pure stateful stage (optax style): ``BevState`` holds running
sums, counts and per-class camera votes on the grid, ``init``/``update`` are pure functions,
and memory is independent of the number of frames. ``update`` takes a chunk of frames
``(B, N)`` at once.

>>> import jax.numpy as jnp
>>> from irujax.types import GridSpec
>>> g = GridSpec(x_min=0.0, y_min=0.0, cell=1.0, nx=2, ny=2)
>>> pts = jnp.array([[0.5, 0.5, 0.0], [0.7, 0.2, 0.0], [1.5, 0.5, 0.0], [9.0, 0.0, 0.0]])
>>> s, n = scatter_sum(pts, jnp.array([0.2, 0.4, 1.0, 1.0]), jnp.ones(4, bool), grid=g,
...                    backend="jnp")
>>> n.tolist()
[[2, 0], [1, 0]]
>>> [[round(float(c), 3) for c in row] for row in bev_image(s, n)[..., 0]]
[[0.3, 0.0], [1.0, 0.0]]
"""

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.types import GridSpec


def _kbev():
    """``kernels.bev``, imported on first use: importing irujax needs no Warp (the training
    code and the jnp backends run without it), the Warp backends do."""
    from kernels import bev

    return bev


BACKENDS = ("warp", "jnp")

_In = Array | np.ndarray  # stages accept NumPy or JAX arrays; outputs are JAX arrays


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def _points(points: _In, name: str = "points") -> jax.Array:
    p = jnp.asarray(points, dtype=jnp.float32)
    if p.ndim < 2 or p.shape[-1] != 3:
        raise ValueError(f"{name}: expected (..., N, 3), got shape {p.shape}")
    return p


def _frame_points(points: _In) -> jax.Array:
    """``points`` of one frame, (N, 3) float32 (the per-frame entries take no batch axis)."""
    p = _points(points)
    if p.ndim != 2:
        raise ValueError(f"points: expected (N, 3), got {p.shape}; vmap for batches")
    return p


def _mask(valid: _In, shape: tuple[int, ...], name: str = "valid") -> jax.Array:
    v = jnp.asarray(valid)
    if v.dtype != jnp.bool_:
        raise ValueError(f"{name}: expected a bool mask, got dtype {v.dtype}")
    if v.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {v.shape}")
    return v


def cell_indices(
    points: Float[_In, "*b n 3"], valid: Bool[_In, "*b n"], *, grid: GridSpec
) -> tuple[Int[Array, "*b n 2"], Bool[Array, "*b n"]]:
    """Cell ``(i, j)`` of every point and whether it lies on the grid (paper Eq. 2).

    ``i = floor((x - x_min) / cell)``, ``j = floor((y - y_min) / cell)`` in float32;
    ``inside = valid & 0 <= i < nx & 0 <= j < ny``. Indices of points not inside are ``-1``.

    Args:
      points: (..., N, 3) float32 xyz in the sensor frame, metres.
      valid: (..., N) bool.
      grid: the grid.

    Returns:
      ``(ij, inside)``: (..., N, 2) int32 and (..., N) bool.
    """
    p = _points(points)
    v = _mask(valid, p.shape[:-1])
    fi = jnp.floor((p[..., 0] - jnp.float32(grid.x_min)) / jnp.float32(grid.cell))
    fj = jnp.floor((p[..., 1] - jnp.float32(grid.y_min)) / jnp.float32(grid.cell))
    # compare in float first: huge or NaN coordinates must not overflow the int conversion
    inside = v & (fi >= 0) & (fi < grid.nx) & (fj >= 0) & (fj < grid.ny)
    i = jnp.where(inside, fi, -1.0).astype(jnp.int32)
    j = jnp.where(inside, fj, -1.0).astype(jnp.int32)
    return jnp.stack([i, j], axis=-1), inside


def _flat_cells(points: jax.Array, valid: jax.Array, grid: GridSpec) -> jax.Array:
    """Flat cell id ``i * ny + j``, or ``nx * ny`` (dropped by segment_sum) when not inside."""
    ij, inside = cell_indices(points, valid, grid=grid)
    return jnp.where(inside, ij[..., 0] * grid.ny + ij[..., 1], grid.nx * grid.ny)


def scatter_sum(
    points: Float[_In, "n 3"],
    values: Float[_In, " n"],
    valid: Bool[_In, " n"],
    *,
    grid: GridSpec,
    backend: str = "warp",
) -> tuple[Float[Array, "nx ny"], Int[Array, "nx ny"]]:
    """Per-cell sum of ``values`` and point count.

    Args:
      points: (N, 3) float32, metres.
      values: (N,) float32 (e.g. intensity in [0, 1]).
      valid: (N,) bool; invalid points and points off the grid are not counted.
      grid: the grid.
      backend: ``"warp"`` or ``"jnp"``.

    Returns:
      ``(sum, count)``: (nx, ny) float32 and (nx, ny) int32.
    """
    _check_backend(backend)
    p = _frame_points(points)
    val = jnp.asarray(values, dtype=jnp.float32)
    if val.shape != p.shape[:1]:
        raise ValueError(f"values: expected shape {p.shape[:1]}, got {val.shape}")
    v = _mask(valid, p.shape[:1])
    if backend == "warp":
        s, n = _kbev().scatter_sum_count(
            p[None],
            val[None],
            v[None],
            float(grid.x_min),
            float(grid.y_min),
            float(grid.cell),
            grid.nx,
            grid.ny,
            jnp.zeros((1, grid.nx, grid.ny), jnp.float32),
            jnp.zeros((1, grid.nx, grid.ny), jnp.int32),
        )
        return s[0], n[0]
    cells = _flat_cells(p, v, grid)
    num = grid.nx * grid.ny
    s = jax.ops.segment_sum(val, cells, num_segments=num)
    n = jax.ops.segment_sum(jnp.ones_like(cells), cells, num_segments=num)
    return s.reshape(grid.shape), n.reshape(grid.shape)


def scatter_mean(
    points: Float[_In, "n 3"],
    values: Float[_In, " n"],
    valid: Bool[_In, " n"],
    *,
    grid: GridSpec,
    backend: str = "warp",
) -> tuple[Float[Array, "nx ny"], Int[Array, "nx ny"]]:
    """Per-cell mean of ``values`` (paper Eq. 3) and count; the mean is 0 in empty cells.

    Same arguments as ``scatter_sum``. Returns ``(mean, count)``.
    """
    s, n = scatter_sum(points, values, valid, grid=grid, backend=backend)
    return _safe_mean(s, n), n


def _safe_mean(s: jax.Array, n: jax.Array) -> jax.Array:
    return jnp.where(n > 0, s / jnp.maximum(n, 1).astype(jnp.float32), jnp.float32(0.0))


def bev_image(
    sum_intensity: Float[_In, "nx ny"], count: Int[_In, "nx ny"]
) -> Float[Array, "nx ny 2"]:
    """The BEV network's input: channel 0 mean intensity, channel 1 occupancy.

    Channel 0 is ``sum / count`` clipped to [0, 1] (0 where ``count == 0``); channel 1 is 1.0
    where ``count > 0`` else 0.0. Both are invariant to the number of frames accumulated when
    every frame sees the same points (sums and counts scale together).

    Args:
      sum_intensity: (nx, ny) float32 per-cell intensity sums.
      count: (nx, ny) integer per-cell point counts.

    Returns:
      (nx, ny, 2) float32.
    """
    s = jnp.asarray(sum_intensity, dtype=jnp.float32)
    n = jnp.asarray(count)
    if s.shape != n.shape or s.ndim != 2:
        raise ValueError(f"sum_intensity {s.shape} and count {n.shape} must be equal (nx, ny)")
    mean = jnp.clip(_safe_mean(s, n.astype(jnp.int32)), 0.0, 1.0)
    return jnp.stack([mean, (n > 0).astype(jnp.float32)], axis=-1)


BEV_INPUTS = ("intensity", "ring_contrast")
"""What a BEV network sees (its checkpoint's ``meta["bev_input"]``): ``"intensity"`` is
``bev_image`` (mean intensity, occupancy; networks trained before the sensor-invariant input),
``"ring_contrast"`` is ``irujax.stages.ring_contrast.ring_contrast_features`` (contrast against each
range ring's asphalt, rank, occupancy, height above the ground).
Several kinds joined by ``+`` (``"intensity+ring_contrast"``) are their inputs concatenated
along the channel axis in that order: the input of an ensemble whose members read those kinds
(``irujax.models.ensemble``)."""


def input_parts(kind: str) -> tuple[str, ...]:
    """The ``BEV_INPUTS`` a (possibly ``+``-joined) input ``kind`` is made of, in order.

    Raises:
      ValueError: a part is not one of ``BEV_INPUTS``.
    """
    parts = tuple(str(kind).split("+"))
    for part in parts:
        if part not in BEV_INPUTS:
            raise ValueError(f"BEV input must be one of {BEV_INPUTS} or several joined by '+', "
                             f"got {kind!r}")
    return parts


def input_channels(kind: str) -> int:
    """Channels of the BEV network input ``kind`` (``BEV_INPUTS``, or several joined by
    ``+``: the sum of theirs)."""
    from irujax.stages import ring_contrast

    return sum(2 if part == "intensity" else ring_contrast.CHANNELS
               for part in input_parts(kind))


def cell_stats(
    sum_intensity: Float[_In, "nx ny"], count: Int[_In, "nx ny"], sum_z: Float[_In, "nx ny"]
) -> Float[Array, "nx ny 3"]:
    """Per-cell statistics every BEV network input is computed from: channel 0 the mean
    intensity clipped to [0, 1], channel 1 the point count, channel 2 the mean height (m);
    all 0 in empty cells. Training samples store exactly this (``irujax.sim.training``), so
    the network's input is computed by the same ``network_input`` in training and mapping."""
    s = jnp.asarray(sum_intensity, jnp.float32)
    n = jnp.asarray(count).astype(jnp.int32)
    if s.shape != n.shape or s.ndim != 2:
        raise ValueError(f"sum_intensity {s.shape} and count {n.shape} must be equal (nx, ny)")
    mean = jnp.clip(_safe_mean(s, n), 0.0, 1.0)
    z = _safe_mean(jnp.asarray(sum_z, jnp.float32), n)
    return jnp.stack([mean, n.astype(jnp.float32), z], axis=-1)


def network_input(
    stats: Float[_In, "nx ny 3"], *, kind: str, grid: GridSpec
) -> Float[Array, "nx ny c"]:
    """The BEV network input ``kind`` (``BEV_INPUTS``, or several joined by ``+``: their
    inputs concatenated along the channels) from ``cell_stats`` output."""
    from irujax.stages import ring_contrast

    parts = input_parts(kind)
    st = jnp.asarray(stats, jnp.float32)
    occupied = st[..., 1] > 0
    mean = jnp.where(occupied, st[..., 0], 0.0)
    images = [jnp.stack([mean, occupied.astype(jnp.float32)], axis=-1) if part == "intensity"
              else ring_contrast.ring_contrast_features(mean, occupied, st[..., 2], grid=grid)
              for part in parts]
    return images[0] if len(images) == 1 else jnp.concatenate(images, axis=-1)


def lookup_cells(
    cell_map: Int[_In, "nx ny"],
    points: Float[_In, "n 3"],
    valid: Bool[_In, " n"],
    *,
    grid: GridSpec,
    backend: str = "jnp",
) -> Int[Array, " n"]:
    """Reverse lookup: the value of each point's cell in ``cell_map`` (e.g. the BEV class).

    Args:
      cell_map: (nx, ny) int32 per-cell values (classes), indexed like the grid.
      points: (N, 3) float32, metres.
      valid: (N,) bool.
      grid: the grid ``cell_map`` lives on.
      backend: ``"jnp"`` (a gather) or ``"warp"``.

    Returns:
      (N,) int32: ``cell_map[i, j]`` of the point's cell, -1 for invalid points and points
      off the grid.
    """
    _check_backend(backend)
    m = jnp.asarray(cell_map, dtype=jnp.int32)
    if m.shape != grid.shape:
        raise ValueError(f"cell_map: expected grid shape {grid.shape}, got {m.shape}")
    p = _frame_points(points)
    v = _mask(valid, p.shape[:1])
    if backend == "warp":
        (out,) = _kbev().gather_cells(
            p[None], v[None], m[None], float(grid.x_min), float(grid.y_min), float(grid.cell)
        )
        return out[0]
    ij, inside = cell_indices(p, v, grid=grid)
    got = m[jnp.clip(ij[:, 0], 0, grid.nx - 1), jnp.clip(ij[:, 1], 0, grid.ny - 1)]
    return jnp.where(inside, got, -1)


# --------------------------------------------------------------------------------------------
# Accumulation over frames
# --------------------------------------------------------------------------------------------


class BevState(NamedTuple):
    """Running per-cell statistics of every frame seen so far (memory independent of frames).

    Attributes:
      sum_intensity: (nx, ny) float32, sum of point intensities.
      count: (nx, ny) int32, number of points.
      sum_dx: (nx, ny) float32, sum of ``x - (x_min + i * cell)`` (offset from the cell's
        lower x edge; offsets keep float32 sums precise).
      sum_dy: (nx, ny) float32, sum of ``y - (y_min + j * cell)``.
      sum_z: (nx, ny) float32, sum of z.
      votes: (nx, ny, C) int32, number of points the camera branch saw as class c.
    """

    sum_intensity: Float[Array, "nx ny"]
    count: Int[Array, "nx ny"]
    sum_dx: Float[Array, "nx ny"]
    sum_dy: Float[Array, "nx ny"]
    sum_z: Float[Array, "nx ny"]
    votes: Int[Array, "nx ny c"]


def init(grid: GridSpec, num_classes: int) -> BevState:
    """An empty ``BevState`` on ``grid`` with ``num_classes`` vote channels."""
    if num_classes < 1:
        raise ValueError(f"num_classes must be >= 1, got {num_classes}")
    zf = jnp.zeros(grid.shape, jnp.float32)
    return BevState(
        sum_intensity=zf,
        count=jnp.zeros(grid.shape, jnp.int32),
        sum_dx=zf,
        sum_dy=zf,
        sum_z=zf,
        votes=jnp.zeros((*grid.shape, num_classes), jnp.int32),
    )


def update(
    state: BevState,
    points: Float[_In, "*b n 3"],
    intensity: Float[_In, "*b n"],
    valid: Bool[_In, "*b n"],
    camera_class: Int[_In, "*b n"],
    *,
    grid: GridSpec,
    backend: str = "warp",
) -> BevState:
    """Adds a frame (N points) or a chunk of frames (B, N) to the running statistics.

    Every valid point inside the grid adds its intensity, 1, its offsets and z to its cell, and
    one vote for ``camera_class`` when that is in ``[0, C)`` (-1 = not seen by the camera).
    The result is the same for any split of the frames into chunks (up to float32 summation
    order). Nothing per-frame is kept.

    Args:
      state: the statistics so far (from ``init`` or a previous ``update``).
      points: (N, 3) or (B, N, 3) float32, metres.
      intensity: (N,) or (B, N) float32 in [0, 1].
      valid: (N,) or (B, N) bool.
      camera_class: (N,) or (B, N) int32 class from the camera branch, -1 = not seen.
      grid: the grid ``state`` lives on.
      backend: ``"warp"`` or ``"jnp"``.

    Returns:
      The new ``BevState`` (the input state is not modified).
    """
    _check_backend(backend)
    p = _points(points)
    shape = p.shape[:-1]
    if len(shape) not in (1, 2):
        raise ValueError(f"points: expected (N, 3) or (B, N, 3), got {p.shape}")
    if state.count.shape != grid.shape:
        raise ValueError(f"state is on a {state.count.shape} grid, not {grid.shape}")
    inten = jnp.asarray(intensity, dtype=jnp.float32)
    cls = jnp.asarray(camera_class, dtype=jnp.int32)
    for name, a in (("intensity", inten), ("camera_class", cls)):
        if a.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    v = _mask(valid, shape)
    # frames accumulate into one grid: a chunk is just more points
    p, inten, cls, v = p.reshape(-1, 3), inten.reshape(-1), cls.reshape(-1), v.reshape(-1)
    num_classes = state.votes.shape[-1]
    if backend == "warp":
        out = _kbev().accumulate_bev(
            p[None],
            inten[None],
            cls[None],
            v[None],
            float(grid.x_min),
            float(grid.y_min),
            float(grid.cell),
            grid.nx,
            grid.ny,
            num_classes,
            *(a[None] for a in state),
        )
        return BevState(*(a[0] for a in out))
    ij, inside = cell_indices(p, v, grid=grid)
    num = grid.nx * grid.ny
    cells = jnp.where(inside, ij[:, 0] * grid.ny + ij[:, 1], num)
    x0 = jnp.float32(grid.x_min) + ij[:, 0].astype(jnp.float32) * jnp.float32(grid.cell)
    y0 = jnp.float32(grid.y_min) + ij[:, 1].astype(jnp.float32) * jnp.float32(grid.cell)
    # two scatters instead of six: the four float sums as the rows of one, and the votes with
    # one more slot for "not seen by the camera", whose slots then sum to the count
    sums = jax.ops.segment_sum(
        jnp.stack([inten, p[:, 0] - x0, p[:, 1] - y0, p[:, 2]], axis=-1), cells, num_segments=num
    ).reshape(*grid.shape, 4)
    slot = jnp.where((cls >= 0) & (cls < num_classes), cls, num_classes)
    vote_ids = jnp.where(inside, cells * (num_classes + 1) + slot, num * (num_classes + 1))
    votes = jax.ops.segment_sum(
        jnp.ones_like(vote_ids), vote_ids, num_segments=num * (num_classes + 1)
    ).reshape(*grid.shape, num_classes + 1)
    return BevState(
        sum_intensity=state.sum_intensity + sums[..., 0],
        count=state.count + jnp.sum(votes, axis=-1),
        sum_dx=state.sum_dx + sums[..., 1],
        sum_dy=state.sum_dy + sums[..., 2],
        sum_z=state.sum_z + sums[..., 3],
        votes=state.votes + votes[..., :num_classes],
    )


def cell_centroids(
    state: BevState, *, grid: GridSpec
) -> tuple[Float[Array, "nx ny 3"], Bool[Array, "nx ny"]]:
    """Per-cell centroid of the accumulated points and the occupancy mask.

    Returns ``(centroid, occupied)``: (nx, ny, 3) float32 metres (0 where empty) and
    (nx, ny) bool ``count > 0``.
    """
    n = state.count
    x0, y0 = grid.cell_centers()
    x0 = jnp.asarray(x0 - 0.5 * grid.cell, jnp.float32)[:, None]
    y0 = jnp.asarray(y0 - 0.5 * grid.cell, jnp.float32)[None, :]
    occupied = n > 0
    cx = jnp.where(occupied, x0 + _safe_mean(state.sum_dx, n), 0.0)
    cy = jnp.where(occupied, y0 + _safe_mean(state.sum_dy, n), 0.0)
    cz = _safe_mean(state.sum_z, n)
    return jnp.stack([cx, cy, cz], axis=-1), occupied


class BevAccumulator(NamedTuple):
    """The accumulation stage bound to one grid, class count and backend (optax style).

    ``init() -> BevState``; ``update(state, points, intensity, valid, camera_class) -> BevState``.
    """

    init: Callable[[], BevState]
    update: Callable[..., BevState]


@dataclasses.dataclass(frozen=True)
class _Bound:
    grid: GridSpec
    num_classes: int
    backend: str

    def init(self) -> BevState:
        return init(self.grid, self.num_classes)

    def update(self, state, points, intensity, valid, camera_class) -> BevState:
        return update(
            state, points, intensity, valid, camera_class, grid=self.grid, backend=self.backend
        )


def accumulator(grid: GridSpec, num_classes: int, *, backend: str = "warp") -> BevAccumulator:
    """The accumulation stage bound to ``grid``: ``acc.update(acc.init(), pts, ...)``.

    The bound functions are methods of a frozen, hashable object, so passing
    ``acc.update`` to ``jax.jit`` compiles once per grid and shape.
    """
    _check_backend(backend)
    b = _Bound(grid, int(num_classes), backend)
    return BevAccumulator(init=b.init, update=b.update)
