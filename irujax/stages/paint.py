"""Paint completion: the LiDAR branch's labels carried along the paint they lie on.

A BEV network that transfers poorly to a new site still labels *part* of most markings: some
bars of a zebra, the near dashes of a divider. What does transfer is the paint itself: paint
is retro-reflective and returns several times brighter than the asphalt of its range ring,
whatever the sensor's intensity scale (``irujax.stages.ring_contrast``). Paint completion uses
that to finish what the network started, and to add the thin lines it missed, in one jitted
step after the network (``irujax.pipeline.lidar_stage``):

1. **Paint cells**: occupied cells whose mean intensity is at least ``min_contrast`` times
   their ring's asphalt level (log contrast ``>= log(min_contrast)``) and whose height above
   the fitted ground plane is within ``max_height`` (kerb tops and raised sidewalks are not
   paint).
2. **Bridged paint**: a roadside LiDAR's rings spread apart with range, so the paint of one
   marking far away falls into separate rows of cells. The paint mask is dilated by one cell
   (4-neighbourhood) beyond ``bridge_one_from`` metres from the sensor and by two beyond
   ``bridge_two_from``; its 8-connected components are the *paint regions*. Statistics below
   count paint cells only, never the bridging cells.
3. **Completion**: in each paint region, the network's labels on its paint cells vote per
   class. Where the leading class has at least ``min_seed_cells`` votes and
   ``min_seed_fraction`` of the region's paint cells, and no other class has more than
   ``max_rival_fraction`` of the leading class's votes, every unlabelled paint cell of the
   region takes the leading class. A region the network split between classes is left as it
   is.
4. **Road directions**: the directions the map's labelled markings establish. Zebra bars run
   along the road: each 8-connected component of the paint cells labelled crossing (a bar,
   or the part of one a ring of the LiDAR caught) of at least ``bar_min_cells`` cells, at
   least ``bar_min_length`` long and ``bar_min_elongation`` times longer than wide, gives its
   major axis; so does each 8-connected divider component at least ``direction_min_length``
   long. (A crossing band's own axes would not do: at a skewed junction the band runs along
   the cross road, not across the bars.) They vote into ``direction_bins`` bins over
   [0, 180) degrees.
5. **Missed dividers**: the paint regions of the bridged paint farther than
   ``divider_clearance`` cells (4-neighbourhood) from every labelled cell, whose paint cells
   form a thin line: at least ``divider_min_cells`` cells, principal length (the extent of
   the cells' centres along their major axis) at least ``divider_min_length``, width
   ``4 sqrt(lambda_min)`` (the covariance's smaller eigenvalue; a uniform band of width ``w``
   gives ``1.15 w``) at most ``divider_max_width`` and length at least ``divider_min_elongation``
   times ``max(width, 0.1 m)``. A line is labelled a divider when its major axis lies within
   ``direction_tolerance_deg`` of a road direction, or when no direction was established.
   Stop lines are not added: a stop line is a thin line too, and from the cells alone it
   cannot be told from a divider reliably (vectorization finds them beside the crossings it
   built, ``irujax.vectorize.structure``).

The camera branch's cells are completed too (``PaintParams.camera``; ``irujax.fusion.fuse_cells``,
after the LiDAR gate): steps 1-3 only (``missed_dividers=False``), and crossings only
(``fill_classes``). A camera network that labels part of a zebra's bars (the rest lies
outside the image, or is too thin at its input resolution) then gets the bars' other bright
cells; a divider the camera did not label is never added to the camera branch, so its
camera-only map says what the camera found. Stop lines and dividers are not completed for
the camera: the paint region of a stop line holds the ends of the dividers that meet it,
and with few frames the camera's votes on them are too few to stop the stop line's class
from running up the dividers (the project's benchmark at 1 frame: stop-line IoU 0.48 ->
0.36 when they were).

Components are found by min-label propagation with pointer jumping (``connected_components``)
inside one ``jax.lax.while_loop``; per-component statistics are segment sums over the
component labels. Everything is a pure function of its arrays: same inputs, same labels.

>>> import numpy as np
>>> m = np.zeros((5, 6), bool); m[0, :2] = m[3:, 4] = True
>>> np.asarray(connected_components(m, connectivity=8)).tolist()[3]
[-1, -1, -1, -1, 22, -1]
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from irujax.stages import ring_contrast
from irujax.types import GridSpec, MapClass

_In = Array | np.ndarray


@dataclasses.dataclass(frozen=True)
class PaintParams:
    """Parameters of paint completion (module docstring for the exact rules).

    Attributes:
      enabled: False leaves the BEV network's labels as they are.
      camera: the camera branch's crossing cells are completed along the paint too (steps
        1-3 only: no divider is added to them), wherever a LiDAR observed the ground.
      min_contrast: paint is at least this many times its ring's asphalt level.
      max_height: paint lies within this of the fitted ground plane, metres.
      bridge_one_from / bridge_two_from: ranges from the sensor beyond which paint is bridged
        by one / two cells before its regions are found, metres.
      min_seed_cells / min_seed_fraction / max_rival_fraction: when a region's network labels
        complete it (votes of the leading class, its share of the region's paint cells, the
        largest other class's votes relative to the leading class's).
      bar_min_cells / bar_min_length / bar_min_elongation: a zebra bar giving a road
        direction (cells, metres, length over width).
      direction_min_length: shortest divider component giving a road direction, metres.
      direction_bins: bins of the road-direction histogram over [0, 180) degrees.
      direction_tolerance_deg: a missed divider runs along a road direction within this.
      divider_clearance: missed dividers lie farther than this from any labelled cell, cells.
      divider_min_cells / divider_min_length / divider_max_width / divider_min_elongation:
        the thin-line test of a missed divider (cells, metres, metres, ratio).
    """

    enabled: bool = True
    camera: bool = True
    min_contrast: float = 3.0
    max_height: float = 0.08
    bridge_one_from: float = 20.0
    bridge_two_from: float = 35.0
    min_seed_cells: int = 5
    min_seed_fraction: float = 0.25
    max_rival_fraction: float = 0.2
    bar_min_cells: int = 10
    bar_min_length: float = 1.5
    bar_min_elongation: float = 2.5
    direction_min_length: float = 3.0
    direction_bins: int = 180
    direction_tolerance_deg: float = 10.0
    divider_clearance: int = 3
    divider_min_cells: int = 6
    divider_min_length: float = 1.5
    divider_max_width: float = 0.4
    divider_min_elongation: float = 4.0

    def __post_init__(self):
        if self.min_contrast <= 0 or self.max_height < 0:
            raise ValueError("paint.min_contrast must be > 0 and paint.max_height >= 0")
        if not 0 <= self.bridge_one_from <= self.bridge_two_from:
            raise ValueError("paint.bridge_one_from must be in [0, paint.bridge_two_from]")
        if not (0.0 <= self.min_seed_fraction <= 1.0 and 0.0 <= self.max_rival_fraction <= 1.0):
            raise ValueError("paint.min_seed_fraction and paint.max_rival_fraction must be in [0, 1]")
        if self.direction_bins < 1 or not 0.0 <= self.direction_tolerance_deg <= 90.0:
            raise ValueError("paint.direction_bins must be >= 1, direction_tolerance_deg in [0, 90]")
        if min(self.min_seed_cells, self.bar_min_cells, self.divider_clearance,
               self.divider_min_cells) < 0:  # fmt: skip
            raise ValueError("paint cell counts must be >= 0")


# --------------------------------------------------------------------------------------------
# Connected components and per-component moments
# --------------------------------------------------------------------------------------------


def _segment_ids(labels: jax.Array) -> jax.Array:
    """Flat segment id per cell for ``jax.ops.segment_*``: its component label (0 outside
    every component, whose cells carry zero weight)."""
    return jnp.where(labels >= 0, labels, 0).reshape(-1)


def _neighbour_min(lab: jax.Array, connectivity: int, big: int) -> jax.Array:
    if connectivity == 8:
        return jax.lax.reduce_window(lab, big, jax.lax.min, (3, 3), (1, 1), "SAME")
    p = jnp.pad(lab, 1, constant_values=big)
    return jnp.minimum(jnp.minimum(jnp.minimum(p[:-2, 1:-1], p[2:, 1:-1]),
                                   jnp.minimum(p[1:-1, :-2], p[1:-1, 2:])), lab)  # fmt: skip


def connected_components(mask: Bool[_In, "nx ny"], *, connectivity: int = 8) -> Int[Array, "nx ny"]:
    """Per cell of ``mask``, the smallest flat index (``i * ny + j``) of its connected
    component (``connectivity`` 4 or 8); -1 outside the mask.

    Min-label propagation over the neighbourhood, each pass followed by one pointer jump
    (``label <- label[label]``), until nothing changes. Every label is always a cell of the
    same component and labels only decrease, so the fixed point is each component's smallest
    index.
    """
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    mask = jnp.asarray(mask, bool)
    nx, ny = mask.shape
    n = nx * ny
    big = n
    idx = jnp.arange(n, dtype=jnp.int32).reshape(nx, ny)
    lab0 = jnp.where(mask, idx, big)

    def step(lab):
        m = jnp.where(mask, _neighbour_min(lab, connectivity, big), big)
        flat = jnp.concatenate([m.reshape(-1), jnp.full((1,), big, jnp.int32)])
        return jnp.where(mask, jnp.minimum(m, flat[m]), big)

    def cond(c):
        return c[1]

    def body(c):
        lab, _ = c
        new = step(lab)
        return new, jnp.any(new != lab)

    lab, _ = jax.lax.while_loop(cond, body, (lab0, jnp.bool_(True)))
    return jnp.where(mask, lab, -1)


class Moments:
    """Per-component sums of the weighted cells (arrays of ``nx * ny`` segments, indexed by
    a component's label): count ``n``, mean ``(mx, my)``, covariance ``(cxx, cxy, cyy)``."""

    def __init__(self, labels: jax.Array, weight: jax.Array, x: jax.Array, y: jax.Array):
        n_seg = labels.size
        seg = _segment_ids(labels)
        w = jnp.where(labels >= 0, weight, 0.0).reshape(-1)

        def s(v):
            return jax.ops.segment_sum(w * v.reshape(-1), seg, num_segments=n_seg)

        self.n = jax.ops.segment_sum(w, seg, num_segments=n_seg)
        inv = 1.0 / jnp.maximum(self.n, 1.0)
        self.mx, self.my = s(x) * inv, s(y) * inv
        self.cxx = jnp.maximum(s(x * x) * inv - self.mx**2, 0.0)
        self.cyy = jnp.maximum(s(y * y) * inv - self.my**2, 0.0)
        self.cxy = s(x * y) * inv - self.mx * self.my

    def axes(self) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Per component: the major axis angle in [0, pi), and the larger and smaller
        eigenvalues of the covariance."""
        half_tr = 0.5 * (self.cxx + self.cyy)
        disc = jnp.sqrt(jnp.maximum(0.25 * (self.cxx - self.cyy) ** 2 + self.cxy**2, 0.0))
        theta = 0.5 * jnp.arctan2(2.0 * self.cxy, self.cxx - self.cyy)
        return jnp.mod(theta, jnp.pi), half_tr + disc, jnp.maximum(half_tr - disc, 0.0)


def _major_extent(labels: jax.Array, member: jax.Array, theta: jax.Array, x: jax.Array,
                  y: jax.Array) -> jax.Array:  # fmt: skip
    """Per component, the extent of its member cells' centres along its major axis."""
    n_seg = labels.size
    seg = _segment_ids(labels)
    th = theta[seg]
    t = (x.reshape(-1) * jnp.cos(th) + y.reshape(-1) * jnp.sin(th))
    m = (member & (labels >= 0)).reshape(-1)
    hi = jax.ops.segment_max(jnp.where(m, t, -jnp.inf), seg, num_segments=n_seg)
    lo = jax.ops.segment_min(jnp.where(m, t, jnp.inf), seg, num_segments=n_seg)
    return jnp.where(hi >= lo, hi - lo, 0.0)


def _dilate4(mask: jax.Array, k: int) -> jax.Array:
    for _ in range(k):
        p = jnp.pad(mask, 1)
        mask = mask | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]
    return mask


# --------------------------------------------------------------------------------------------
# Completion
# --------------------------------------------------------------------------------------------


def paint_cells(features: Float[_In, "nx ny 4"], params: PaintParams) -> Bool[Array, "nx ny"]:
    """Paint cells (step 1) from ``ring_contrast.ring_contrast_features`` output."""
    f = jnp.asarray(features, jnp.float32)
    occupied = f[..., 2] > 0
    log_contrast = f[..., 0] * ring_contrast.CONTRAST_SCALE
    height = f[..., 3] * ring_contrast.HEIGHT_SCALE
    return occupied & (log_contrast >= math.log(params.min_contrast)) & (
        jnp.abs(height) <= params.max_height)


def bridged(paint: Bool[_In, "nx ny"], grid: GridSpec, params: PaintParams) -> Bool[Array, "nx ny"]:
    """The paint mask with its far rows bridged (step 2)."""
    paint = jnp.asarray(paint, bool)
    xs, ys = grid.cell_centers()
    r = jnp.asarray(np.hypot(xs[:, None], ys[None, :]), jnp.float32)
    one, two = _dilate4(paint, 1), _dilate4(paint, 2)
    return paint | (one & (r >= params.bridge_one_from)) | (two & (r >= params.bridge_two_from))


def complete(
    classes: Int[_In, "nx ny"],
    features: Float[_In, "nx ny 4"],
    *,
    grid: GridSpec,
    params: PaintParams = PaintParams(),
    missed_dividers: bool = True,
    fill_classes: tuple[int, ...] = (1, 2, 3),
) -> Int[Array, "nx ny"]:
    """The network's class per cell (0 = none) completed along the paint (module docstring).

    Args:
      classes: (nx, ny) int class per cell from a network (the BEV network's, or the camera
        branch's cells), 0 where none.
      features: (nx, ny, 4) ``ring_contrast.ring_contrast_features`` of the same grid.
      missed_dividers: False stops after step 3 (completion only; no divider is added where
        the network labelled nothing).
      fill_classes: the classes a region may be completed with (step 3); regions whose
        leading class is another are left as they are.
    """
    cls = jnp.asarray(classes, jnp.int32)
    if not params.enabled:
        return cls
    nx, ny = cls.shape
    xs, ys = grid.cell_centers()
    X = jnp.broadcast_to(jnp.asarray(xs, jnp.float32)[:, None], (nx, ny))
    Y = jnp.broadcast_to(jnp.asarray(ys, jnp.float32)[None, :], (nx, ny))
    paint = paint_cells(features, params)
    grown = bridged(paint, grid, params)

    # 3. completion of the regions the network labelled with one class
    region = connected_components(grown, connectivity=8)
    seg = _segment_ids(region)
    n_seg = nx * ny
    in_paint = (paint & (region >= 0)).reshape(-1)
    votes = jnp.stack([jax.ops.segment_sum((in_paint & (cls.reshape(-1) == c)).astype(jnp.float32),
                                           seg, num_segments=n_seg)
                       for c in (1, 2, 3)], axis=-1)  # fmt: skip
    total = jax.ops.segment_sum(in_paint.astype(jnp.float32), seg, num_segments=n_seg)
    lead = jnp.max(votes, axis=-1)
    best = jnp.argmax(votes, axis=-1).astype(jnp.int32) + 1
    rival = jnp.sort(votes, axis=-1)[:, -2]
    ok = ((lead >= params.min_seed_cells) & (lead >= params.min_seed_fraction * total)
          & (rival <= params.max_rival_fraction * lead)
          & jnp.isin(best, jnp.asarray(fill_classes, jnp.int32)))  # fmt: skip
    fill = paint & (cls == 0) & ok[seg].reshape(nx, ny)  # paint cells all lie in a region
    cls = jnp.where(fill, best[seg].reshape(nx, ny), cls)
    if not missed_dividers:
        return cls

    # 4. road directions of the labelled markings
    nb = params.direction_bins
    hist = jnp.zeros(nb, jnp.float32)
    for c in (int(MapClass.PED_CROSSING), int(MapClass.LANE_DIVIDER)):
        cells = (cls == c) & paint if c == int(MapClass.PED_CROSSING) else cls == c
        comp = connected_components(cells, connectivity=8)
        mom = Moments(comp, jnp.ones((nx, ny), jnp.float32), X, Y)
        theta, _, lam0 = mom.axes()
        length = _major_extent(comp, cells, theta, X, Y)
        is_root = (comp.reshape(-1) == jnp.arange(n_seg)) & (comp.reshape(-1) >= 0)
        if c == int(MapClass.PED_CROSSING):
            use = is_root & (mom.n >= params.bar_min_cells) & (length >= params.bar_min_length) & (
                length >= params.bar_min_elongation * jnp.maximum(4.0 * jnp.sqrt(lam0), 0.1))
        else:
            use = is_root & (length >= params.direction_min_length)
        b = jnp.clip(jnp.floor(theta / jnp.pi * nb).astype(jnp.int32), 0, nb - 1)
        hist = hist + jax.ops.segment_sum(use.astype(jnp.float32), b, num_segments=nb)
    tol = int(math.ceil(params.direction_tolerance_deg / 180.0 * nb))
    k = jnp.arange(nb)
    near = jnp.abs(jnp.mod(k[:, None] - k[None, :] + nb // 2, nb) - nb // 2) <= tol
    allowed = jnp.any(near & (hist[None, :] > 0), axis=1) | (jnp.sum(hist) == 0)

    # 5. thin lines of paint away from every label: missed dividers
    clear = grown & ~_dilate4(cls > 0, params.divider_clearance)
    line = connected_components(clear, connectivity=8)
    member = paint & (line >= 0)
    mom = Moments(line, member.astype(jnp.float32), X, Y)
    theta, _, lam0 = mom.axes()
    length = _major_extent(line, member, theta, X, Y)
    width = 4.0 * jnp.sqrt(lam0)
    b = jnp.clip(jnp.floor(theta / jnp.pi * nb).astype(jnp.int32), 0, nb - 1)
    thin = ((mom.n >= params.divider_min_cells) & (length >= params.divider_min_length)
            & (width <= params.divider_max_width)
            & (length >= params.divider_min_elongation * jnp.maximum(width, 0.1))
            & allowed[b])  # fmt: skip
    add = member & thin[_segment_ids(line)].reshape(nx, ny)
    return jnp.where(add, int(MapClass.LANE_DIVIDER), cls)
