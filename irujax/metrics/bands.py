"""Distance bands: IoU per band of range and ground-point density per band (paper Table 5).

Distance is the planar range from the sensor origin, ``r = sqrt(x^2 + y^2)`` in the sensor
frame; a band ``(lo, hi)`` holds ``lo <= r < hi``. The paper's bands are 15-25, 25-35, 35-45,
45-55 and 55-65 m.

- ``band_index_raster`` assigns every evaluation pixel to the band of its **centre**
  (``x = x_min + (col + 0.5) * res``, ``y = y_min + (row + 0.5) * res``); band IoU counts the
  pred/GT pixels of each band and pools them over the dataset like the semantic IoU.
- ``ground_point_density`` counts points per m^2 of a band's *visible ground area*, which must
  be stated explicitly (``SectorArea`` or ``CellArea``); it takes the points and the area, so
  the simulator's report and the benchmark measure density the same way.
"""

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import shapely

from irujax.metrics.rasterize import Patch
from irujax.types import GridSpec

DISTANCE_BANDS: tuple[tuple[float, float], ...] = (
    (15.0, 25.0),
    (25.0, 35.0),
    (35.0, 45.0),
    (45.0, 55.0),
    (55.0, 65.0),
)
"""The paper's Table 5 bands of planar range from the sensor, metres."""


def band_key(band: tuple[float, float]) -> str:
    """``"15-25"`` for (15.0, 25.0); non-integer ends keep their decimals."""
    return "-".join(f"{v:g}" for v in band)


def validate_bands(bands: Sequence[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    """The bands as float tuples; each must have ``0 <= lo < hi`` and they must not overlap."""
    out = []
    for b in bands:
        if len(b) != 2:
            raise ValueError(f"a distance band is (lo, hi), got {b!r}")
        lo, hi = float(b[0]), float(b[1])
        if not (0.0 <= lo < hi and math.isfinite(hi)):
            raise ValueError(f"a distance band needs 0 <= lo < hi, got {b!r}")
        out.append((lo, hi))
    ordered = sorted(out)
    for (_, hi), (lo, _) in zip(ordered, ordered[1:], strict=False):
        if lo < hi:
            raise ValueError(f"distance bands overlap: {ordered}")
    return tuple(out)


def _band_of(r: np.ndarray, bands: Sequence[tuple[float, float]]) -> np.ndarray:
    idx = np.full(r.shape, -1, np.int64)
    for k, (lo, hi) in enumerate(bands):
        idx[(r >= lo) & (r < hi)] = k
    return idx


def band_index_raster(
    patch: Patch, resolution: float, shape: tuple[int, int], bands: Sequence[tuple[float, float]]
) -> np.ndarray:
    """(Ch, Cw) int64 band index of every pixel centre (-1 outside every band).

    >>> b = band_index_raster(Patch(), 0.15, (400, 400), DISTANCE_BANDS)
    >>> int(b[200, 0]), int(b[200, 399])   # x = 10.075 m and x = 69.925 m on the axis
    (-1, -1)
    >>> int(b[200, 67])                    # x = 20.125 m
    0
    """
    ch, cw = shape
    x_min, y_min, _, _ = patch.bounds
    x = x_min + (np.arange(cw) + 0.5) * resolution
    y = y_min + (np.arange(ch) + 0.5) * resolution
    r = np.hypot(x[None, :], y[:, None])
    return _band_of(r, bands)


# --------------------------------------------------------------------------------------------
# Ground point density
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SectorArea:
    """Visible ground = the band's ring, restricted to a patch and to a horizontal FOV.

    Area of band ``(lo, hi)`` = area of ``{lo <= r < hi} ∩ patch ∩ {az_min <= atan2(y, x) <=
    az_max}``, computed with shapely (the circles are polygons of 4096 vertices whose radii are
    scaled so that a full ring has exactly ``pi (hi^2 - lo^2)``). A point counts when its range
    is in the band, it lies in the patch (``x_min <= x < x_max``, same for y) and its azimuth is
    in the FOV.

    Attributes:
      patch: the patch in the sensor frame, or None for the unrestricted ring.
      azimuth_deg: (az_min, az_max) in degrees from +x, counter-clockwise positive, within
        [-180, 180]; e.g. (-50, 50) for a 100 degree FOV looking along +x. None: all azimuths.
    """

    patch: Patch | None = Patch()
    azimuth_deg: tuple[float, float] | None = None

    def __post_init__(self):
        if self.azimuth_deg is not None:
            a0, a1 = (float(v) for v in self.azimuth_deg)
            if not (-180.0 <= a0 < a1 <= 180.0):
                raise ValueError(
                    f"azimuth_deg needs -180 <= min < max <= 180, got {self.azimuth_deg}"
                )
            object.__setattr__(self, "azimuth_deg", (a0, a1))

    def _region(self, lo: float, hi: float):
        n = 4096
        fix = math.sqrt((2 * math.pi / n) / math.sin(2 * math.pi / n))  # polygon area = circle area
        outer = shapely.Point(0.0, 0.0).buffer(hi * fix, quad_segs=n // 4)
        region = (
            outer.difference(shapely.Point(0.0, 0.0).buffer(lo * fix, quad_segs=n // 4))
            if lo > 0
            else outer
        )
        if self.patch is not None:
            region = region.intersection(shapely.box(*self.patch.bounds))
        if self.azimuth_deg is not None and self.azimuth_deg[1] - self.azimuth_deg[0] < 360.0:
            a0, a1 = np.radians(self.azimuth_deg)
            t = np.linspace(a0, a1, 2048)
            rr = 2.0 * hi
            fan = shapely.Polygon(
                np.concatenate([[[0.0, 0.0]], np.c_[rr * np.cos(t), rr * np.sin(t)]])
            )
            region = region.intersection(fan)
        return region

    def area(self, band: tuple[float, float]) -> float:
        """Visible ground area of the band, m^2."""
        return float(self._region(*band).area)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: points inside the patch and the FOV (the band test is separate)."""
        keep = np.ones(len(xy), bool)
        if self.patch is not None:
            x0, y0, x1, y1 = self.patch.bounds
            keep &= (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)
        if self.azimuth_deg is not None:
            az = np.degrees(np.arctan2(xy[:, 1], xy[:, 0]))
            keep &= (az >= self.azimuth_deg[0]) & (az <= self.azimuth_deg[1])
        return keep

    def range_of(self, xy: np.ndarray) -> np.ndarray:
        return np.hypot(xy[:, 0], xy[:, 1])


@dataclasses.dataclass(frozen=True, eq=False)
class CellArea:
    """Visible ground = the cells of a BEV grid where ``mask`` is True (e.g. road cells).

    A cell belongs to the band of its centre's range; area = number of masked cells of the band
    x ``cell^2``. A point counts when it falls in a masked cell (``GridSpec`` indexing) whose
    centre is in the band, so points and area use one definition.

    Attributes:
      grid: the BEV grid.
      mask: (nx, ny) bool, indexed ``[i, j]`` like the grid.
    """

    grid: GridSpec
    mask: np.ndarray

    def __post_init__(self):
        m = np.asarray(self.mask, bool)
        if m.shape != self.grid.shape:
            raise ValueError(f"CellArea.mask: expected shape {self.grid.shape}, got {m.shape}")
        object.__setattr__(self, "mask", m)

    def _cell_range(self) -> np.ndarray:
        xs, ys = self.grid.cell_centers()
        return np.hypot(xs[:, None], ys[None, :])

    def area(self, band: tuple[float, float]) -> float:
        r = self._cell_range()
        return (
            float(np.count_nonzero(self.mask & (r >= band[0]) & (r < band[1]))) * self.grid.cell**2
        )

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = self.grid
        i = np.floor((xy[:, 0] - g.x_min) / g.cell).astype(np.int64)
        j = np.floor((xy[:, 1] - g.y_min) / g.cell).astype(np.int64)
        ok = (i >= 0) & (i < g.nx) & (j >= 0) & (j < g.ny)
        return i, j, ok

    def contains(self, xy: np.ndarray) -> np.ndarray:
        i, j, ok = self._cells(xy)
        keep = np.zeros(len(xy), bool)
        keep[ok] = self.mask[i[ok], j[ok]]
        return keep

    def range_of(self, xy: np.ndarray) -> np.ndarray:
        i, j, ok = self._cells(xy)
        xs, ys = self.grid.cell_centers()
        r = np.full(len(xy), np.inf)
        r[ok] = np.hypot(xs[i[ok]], ys[j[ok]])
        return r


def ground_point_density(
    points: np.ndarray | Sequence[np.ndarray],
    *,
    area: SectorArea | CellArea,
    bands: Sequence[tuple[float, float]] = DISTANCE_BANDS,
    num_frames: int = 1,
) -> dict[str, dict]:
    """Ground points per m^2 of visible ground, per distance band.

    ``density = count / (area_m2 * num_frames)``: with ``num_frames`` > 1 the points of that many
    frames are pooled and the density is per frame.

    Args:
      points: (N, 2|3) ground points in the sensor frame, or a list of such arrays (pooled).
      area: what "visible ground" means (``SectorArea`` or ``CellArea``).
      bands: the distance bands.
      num_frames: how many frames the points come from.

    Returns:
      ``{band_key: {"points": int, "area_m2": float, "density_per_m2": float | None}}``
      (None when the band's area is 0).

    >>> pts = np.array([[20.0, 0.0], [30.0, 0.0], [30.0, 1.0], [100.0, 0.0]])
    >>> ring = SectorArea(patch=None)
    >>> d = ground_point_density(pts, area=ring, bands=[(15.0, 25.0), (25.0, 35.0)])
    >>> d["15-25"]["points"], d["25-35"]["points"], round(d["15-25"]["area_m2"], 3)
    (1, 2, 1256.637)
    """
    if num_frames < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    if isinstance(points, np.ndarray):
        chunks = [points]
    else:
        chunks = list(points)
    xy = np.concatenate(
        [np.asarray(c, np.float64).reshape(len(c), -1)[:, :2] for c in chunks] or [np.zeros((0, 2))]
    )
    keep = area.contains(xy)
    r = area.range_of(xy[keep])
    bands = validate_bands(bands)
    band_of = _band_of(r, bands)
    out = {}
    for k, band in enumerate(bands):
        a = area.area(band)
        count = int(np.count_nonzero(band_of == k))
        out[band_key(band)] = {
            "points": count,
            "area_m2": a,
            "density_per_m2": count / (a * num_frames) if a > 0 else None,
        }
    return out
