"""The evaluation patch, clipping, HDMapNet-exact pixel mapping and OpenCV rasterisation.

Everything here runs on the host (NumPy, shapely, OpenCV): rasterising is not
differentiable, and ``cv2.polylines`` is what makes the rasters bit-identical to HDMapNet's.

Conventions (the patch frame):

- A ``Patch`` is a W x H metre rectangle centred at ``(center_x, center_y)`` of the sensor
  frame. Maps are shifted by ``-center`` first, so that the patch is
  ``[-W/2, W/2] x [-H/2, H/2]`` (the frame the metrics are computed in).
- The canvas has ``Cw = W / resolution`` columns (x) and ``Ch = H / resolution`` rows (y); both
  must be whole numbers. Row 0 is ``y = -H/2``, so a raster is upside-down against a north-up
  plot.
- A vertex maps to ``col = trunc((x + W/2) * (Cw / W))``, ``row = trunc((y + H/2) * (Ch / H))``,
  in float64, multiplying by ``Cw / W`` (not dividing by the resolution), as HDMapNet's
  ``data/rasterize.py`` does. A vertex on the far edge maps to index ``Cw`` (off the canvas);
  OpenCV clips it.
- Polylines are drawn open with ``cv2.polylines(thickness=T)``, 8-connected. A polygon (ped
  crossing) is drawn as its closed exterior ring, i.e. an outline; with ``fill=True`` its clipped
  interior is filled as well.
"""

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from irujax.types import MAP_CLASSES, MapClass, VectorMap

METRIC_CLASSES: tuple[MapClass, ...] = MAP_CLASSES
"""The evaluated classes in evaluation order: metric index ``k`` is ``MAP_CLASSES[k]``."""


@dataclasses.dataclass(frozen=True)
class Patch:
    """The evaluated rectangle of the sensor frame, metres.

    The default is the 60 m x 60 m square in front of the pole, centred at (40, 0): it holds
    the paper's 15-65 m distance bands and equals ``irujax.types.GridSpec()``'s extent.

    Attributes:
      center_x: x of the patch centre in the sensor frame.
      center_y: y of the patch centre in the sensor frame.
      width: extent along x (canvas columns).
      height: extent along y (canvas rows).
    """

    center_x: float = 40.0
    center_y: float = 0.0
    width: float = 60.0
    height: float = 60.0

    def __post_init__(self):
        for name in ("center_x", "center_y", "width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"Patch.{name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not (self.width > 0 and self.height > 0):
            raise ValueError(
                f"Patch width and height must be > 0, got {self.width} x {self.height}"
            )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) in the sensor frame."""
        hw, hh = self.width / 2.0, self.height / 2.0
        return (self.center_x - hw, self.center_y - hh, self.center_x + hw, self.center_y + hh)


MAX_CANVAS_PIXELS = 25_000_000
"""Largest canvas (rows x columns) evaluated: 5000 x 5000 px, a 750 m square at 0.15 m/px.

The evaluation holds about 18 bytes per pixel (class rasters, masks, distance transforms), so
this bounds it near 0.5 GB; a 3 km patch at 0.15 m (4e8 px) took 49 s and 7.3 GB before the
limit. The size is computed and checked before anything is allocated."""


def canvas_shape(patch: Patch, resolution: float) -> tuple[int, int]:
    """(rows Ch, columns Cw) of the canvas; the patch must be a whole number of pixels and
    the canvas at most ``MAX_CANVAS_PIXELS``.

    >>> canvas_shape(Patch(), 0.15)
    (400, 400)
    """
    if not resolution > 0 or not np.isfinite(resolution):
        raise ValueError(f"resolution must be a finite number > 0, got {resolution}")
    rows, cols = patch.height / resolution, patch.width / resolution
    if not rows * cols <= MAX_CANVAS_PIXELS:  # also catches inf and nan
        raise ValueError(
            f"a {patch.width:g} m x {patch.height:g} m patch at {resolution:g} m/px is a "
            f"{cols:.3g} x {rows:.3g} px canvas, more than the {MAX_CANVAS_PIXELS:,} px "
            "evaluated (make the patch smaller or the pixels larger)"
        )
    out = []
    for extent, name in ((patch.height, "height"), (patch.width, "width")):
        n = extent / resolution
        if abs(n - round(n)) > 1e-6 * max(1.0, n) or round(n) < 1:
            raise ValueError(
                f"patch {name} {extent} m is not a whole number of {resolution} m pixels ({n:.6g})"
            )
        out.append(int(round(n)))
    return out[0], out[1]


@dataclasses.dataclass(frozen=True, eq=False)
class ClippedElement:
    """One map element after shifting to the patch frame and clipping to the patch.

    Attributes:
      cls_index: metric class index (0 lane_divider, 1 stop_line, 2 ped_crossing).
      element_index: position of the element in its ``VectorMap.elements``.
      element_id: the element's ``element_id`` (or its index as a string when it has none).
      confidence: the element's confidence.
      is_polygon: whether the element is a polygon (its parts come from the closed ring).
      parts: the clipped pieces, each (P, 2) float64 in the patch frame with P >= 2 and
        positive length. A clip may split an element; it still is one element.
      vertices: the element's unclipped (P, 2) vertices in the patch frame (closed ring for
        polygons).
      areas: for polygons, the exterior rings (closed, (P, 2)) of the element's interior clipped
        to the patch, for ``fill``; empty for polylines.
    """

    cls_index: int
    element_index: int
    element_id: str
    confidence: float
    is_polygon: bool
    parts: tuple[np.ndarray, ...]
    vertices: np.ndarray
    areas: tuple[np.ndarray, ...] = ()


def _line_parts(geom) -> list[np.ndarray]:
    """The LineString pieces of a clip result (points and empty pieces dropped)."""
    if geom is None or geom.is_empty:
        return []
    t = geom.geom_type
    if t in ("LineString", "LinearRing"):
        xy = np.asarray(geom.coords, dtype=np.float64)[:, :2]
        return [xy] if len(xy) >= 2 and geom.length > 0 else []
    if t in ("MultiLineString", "GeometryCollection"):
        out = []
        for g in geom.geoms:
            out.extend(_line_parts(g))
        return out
    return []  # Point / MultiPoint: the line only touches the patch


def _area_rings(geom) -> list[np.ndarray]:
    if geom is None or geom.is_empty:
        return []
    t = geom.geom_type
    if t == "Polygon":
        return [np.asarray(geom.exterior.coords, dtype=np.float64)[:, :2]] if geom.area > 0 else []
    if t in ("MultiPolygon", "GeometryCollection"):
        out = []
        for g in geom.geoms:
            out.extend(_area_rings(g))
        return out
    return []


def closed_ring(xy: np.ndarray) -> np.ndarray:
    """The ring closed by repeating its first vertex (unchanged when already closed)."""
    if len(xy) and not np.array_equal(xy[0], xy[-1]):
        return np.concatenate([xy, xy[:1]], axis=0)
    return xy


def clip_map(vmap: VectorMap, patch: Patch, *, with_areas: bool = False) -> list[ClippedElement]:
    """Shifts a sensor-frame map to the patch frame and clips every element to the patch.

    Rules: polylines with fewer than 2 vertices and polygons with fewer
    than 3 distinct vertices are dropped; a polygon is its exterior ring, closed by repeating
    the first vertex when needed; vertices are not resampled. Elements lying wholly inside the
    closed patch keep their vertices exactly; others are intersected with the patch by shapely
    and keep every piece of positive length. Elements with no such piece are dropped (they are
    outside the patch). Only x and y are used.

    Args:
      vmap: the map, in the sensor frame.
      patch: the patch.
      with_areas: also clip polygon interiors (for ``fill``).

    Returns:
      The elements in the patch, in map order.
    """
    hw, hh = patch.width / 2.0, patch.height / 2.0
    clip_box = box(-hw, -hh, hw, hh)
    shift = np.array([patch.center_x, patch.center_y])
    out = []
    for index, e in enumerate(vmap.elements):
        xy = e.xy - shift
        if e.is_polygon:
            if len(np.unique(xy, axis=0)) < 3:
                continue
            xy = closed_ring(xy)
        elif len(xy) < 2:
            continue
        inside = bool(
            np.all(xy[:, 0] >= -hw)
            and np.all(xy[:, 0] <= hw)
            and np.all(xy[:, 1] >= -hh)
            and np.all(xy[:, 1] <= hh)
        )
        if inside:
            length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
            parts = [xy] if length > 0 else []
        else:
            parts = _line_parts(shapely.intersection(LineString(xy), clip_box))
        if not parts:
            continue
        areas: list[np.ndarray] = []
        if with_areas and e.is_polygon:
            poly = shapely.make_valid(Polygon(xy))
            areas = _area_rings(poly if inside else shapely.intersection(poly, clip_box))
        cls_index = METRIC_CLASSES.index(e.cls)
        out.append(
            ClippedElement(
                cls_index=cls_index,
                element_index=index,
                element_id=e.element_id or str(index),
                confidence=float(e.confidence),
                is_polygon=e.is_polygon,
                parts=tuple(parts),
                vertices=xy,
                areas=tuple(areas),
            )
        )
    return out


def pixel_coords(xy: np.ndarray, patch: Patch, shape: tuple[int, int]) -> np.ndarray:
    """(P, 2) int32 ``(col, row)`` OpenCV vertices of patch-frame (P, 2) points.

    ``col = trunc((x + W/2) * (Cw/W))``, ``row = trunc((y + H/2) * (Ch/H))`` in float64.

    >>> pixel_coords(np.array([[-30.0, -30.0], [0.0, 0.0], [30.0, 29.99]]), Patch(), (400, 400))
    array([[  0,   0],
           [200, 200],
           [400, 399]], dtype=int32)
    """
    ch, cw = shape
    sx = cw / patch.width
    sy = ch / patch.height
    col = (xy[:, 0] + patch.width / 2.0) * sx
    row = (xy[:, 1] + patch.height / 2.0) * sy
    return np.stack([col, row], axis=-1).astype(np.int32)  # astype truncates toward zero


def draw_element(
    canvas: np.ndarray,
    element: ClippedElement,
    patch: Patch,
    *,
    thickness: int,
    color: int = 1,
    fill: bool = False,
) -> None:
    """Draws one element into ``canvas`` (uint8, (Ch, Cw)) in place with ``color``.

    Every clipped piece is drawn as an open ``cv2.polylines`` of the given thickness (a closed
    ring's pieces together make its outline). With ``fill``, a polygon's clipped interior is
    also filled (``cv2.fillPoly``).
    """
    shape = canvas.shape
    pts = [pixel_coords(p, patch, shape) for p in element.parts]
    cv2.polylines(canvas, pts, False, color=int(color), thickness=int(thickness))
    if fill and element.areas:
        cv2.fillPoly(canvas, [pixel_coords(a, patch, shape) for a in element.areas], int(color))


def rasterize_instances(
    elements: Sequence[ClippedElement],
    patch: Patch,
    shape: tuple[int, int],
    *,
    thickness: int,
    fill: bool = False,
) -> list[np.ndarray]:
    """Each element rasterised alone: its pixels as sorted flat indices (``row * Cw + col``).

    Instance masks are drawn one element at a time, so overlapping elements
    of one class keep all their pixels (HDMapNet's shared id raster would overwrite them).
    """
    scratch = np.zeros(shape, np.uint8)
    out = []
    for e in elements:
        draw_element(scratch, e, patch, thickness=thickness, fill=fill)
        flat = np.flatnonzero(scratch)
        out.append(flat.astype(np.int64))
        scratch.reshape(-1)[flat] = 0
    return out


def semantic_masks(
    instance_pixels: Sequence[np.ndarray],
    cls_index: Sequence[int],
    shape: tuple[int, int],
    num_classes: int = len(METRIC_CLASSES),
) -> np.ndarray:
    """(C, Ch, Cw) bool class masks: the union of each class's instance pixels.

    Equal to drawing every element of the class into one binary mask (classes are drawn
    independently and may overlap; no overlap filter).
    """
    masks = np.zeros((num_classes, shape[0] * shape[1]), bool)
    for px, c in zip(instance_pixels, cls_index, strict=True):
        masks[c, px] = True
    return masks.reshape(num_classes, *shape)


def hdmapnet_id_rasters(
    elements: Sequence[ClippedElement],
    patch: Patch,
    shape: tuple[int, int],
    *,
    thickness: int,
) -> tuple[np.ndarray, list[float], list[int]]:
    """HDMapNet's ``rasterize_map``: one uint8 id raster per class and the confidence list.

    Elements are drawn class by class (evaluation order) in map order, into one uint8 mask per
    class, with ``color = id``; ids start at 1 and run on across classes. Each clipped piece
    takes its own id (HDMapNet iterates a MultiLineString's parts, as with shapely 1.8), while
    the element's confidence is appended to the list only once, after the ``-1`` placeholder
    for id 0: ids and confidences drift apart after a split (docs/metrics.md), as in HDMapNet.
    Later ids overwrite earlier ones where they overlap; ids above 255 saturate to 255 in
    OpenCV. One difference remains: an element that only touches the patch (its
    clip is a point) is dropped here, while HDMapNet would append its confidence without an id.

    Returns:
      ``(masks (C, Ch, Cw) uint8, confidence_levels, owners)``: ``confidence_levels[0] == -1``;
      ``owners[id]`` is the position in ``elements`` of the element drawn with that id
      (``owners[0] == -1``).
    """
    masks = np.zeros((len(METRIC_CLASSES), *shape), np.uint8)
    confidences: list[float] = [-1.0]
    owners: list[int] = [-1]
    idx = 1
    for c in range(len(METRIC_CLASSES)):
        for k, e in enumerate(elements):
            if e.cls_index != c:
                continue
            confidences.append(e.confidence)
            for part in e.parts:
                cv2.polylines(
                    masks[c],
                    [pixel_coords(part, patch, shape)],
                    False,
                    color=idx,
                    thickness=int(thickness),
                )
                owners.append(k)
                idx += 1
    return masks, confidences, owners
